"""Grasp planner ``hybrid-motion-force`` (seed 003, section VI).

Reach the object with the motion QP (:class:`~.arm.ArmMotion`), wait for a grasp decision (an
sEMG ``DecisionEvent``, or at once with ``auto_grasp``), close the hand until the fingers touch,
then hold with the optimised contact forces of the object's weight, and release on a release
decision or after the hold time. Each phase is one method; the run's state is set by ``open()``.

Commands are joint position targets (the only actuation that
:class:`~sparsectl.types.RobotCommand` carries); finger forces are applied through a joint
stiffness model, ``q_target = q_contact + tau / k`` with ``tau = J_hand^T f`` (see
docs/optimisation.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Literal, Protocol, cast, runtime_checkable

import numpy as np
from pydantic import Field

from sparsectl.capabilities import ArmAndHand, ContactSensing, ProximitySensing, SceneAware
from sparsectl.geometry import quat_to_matrix
from sparsectl.plugin import GraspPlanner, Robot, Tick
from sparsectl.plugins.grasp.optim.arm import ArmConfig, ArmMotion, IntArray, arm_capabilities
from sparsectl.plugins.grasp.optim.grasp_force import (
    BIONIC_ARM_REFERENCE_GRASP,
    GraspForceProblem,
    GraspForceResult,
    contact_frames,
    contact_jacobian,
    gravity_wrench,
)
from sparsectl.plugins.grasp.roadmap.clearance import ClearanceGovernor
from sparsectl.types import DecisionEvent, Event, FloatArray, RobotCommand

__all__ = ["HybridMotionForcePlanner", "Phase", "friction_cone_strips"]

Phase = Literal["reach", "ready", "close", "lift", "hold", "done", "refused"]

MU_SEARCH_MAX = 3.0
"""The largest friction coefficient a refused grasp's reason looks for (rubber on most
household surfaces is below it)."""


class _MeasuredContacts(ContactSensing, SceneAware, Protocol):
    """What the measured contact model calls on the robot: its contacts with the scene's
    objects (the ``contacts`` and ``scene`` capabilities, declared when the config names the
    object), its base pose (``kinematics``), and the link poses and point Jacobians that every
    PyBullet robot has but no capability names."""

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]: ...

    def link_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]: ...

    def jacobian(self, link: str, q: Any, point: Any = None) -> np.ndarray: ...


@runtime_checkable
class _RatedTorques(Protocol):
    """A robot that publishes its joints' rated torques (n,), which bound ``J^T f`` (eq. 15).
    Optional: without them the force problem has no torque limits."""

    torque_limits: Any


class _GraspOutcome(Protocol):
    def metrics(self) -> dict[str, Any]: ...


@runtime_checkable
class _GraspMonitoring(Protocol):
    """A robot with a grasp monitor (every PyBullet robot): started for the object at the
    grasp unless one runs already, its outcome reported in the planner's metrics. Optional."""

    @property
    def grasp(self) -> _GraspOutcome | None: ...

    def monitor_grasp(self, label: str) -> Any: ...


class HybridMotionForcePlanner(GraspPlanner["HybridMotionForcePlanner.Config"]):
    """Reach with the motion QP, close the hand on a grasp decision, hold with optimal forces.

    Phases: ``reach`` -> ``ready`` (at the target, waiting for a grasp decision) -> ``close``
    (fingers move toward ``close_targets`` until ``contacts_needed`` fingers touch or the
    closing time runs out) -> ``lift`` (the grasp force optimisation of the object's weight
    gives the contact forces, applied through the finger stiffness model, while the motion QP
    raises the hand by ``lift_height``) -> ``hold`` for ``hold_time`` -> ``done`` (also on a
    release decision). A grasp whose contacts cannot hold the object's weight (x
    ``force_margin``) within the robot's rated finger torques is ``refused`` when the close
    ends, before anything is lifted: the hand opens again (then ``done``), and the run's log,
    metrics (``refused``) and summary say what it would take (the torque, or the heaviest
    object those contacts hold within the rating). It is never squeezed past the rating.

    The contact model for the force optimisation is the robot's measured contacts with the
    object when the config names it (``object_name``) and the robot's kinematics are used
    (``contacts()``, ``jacobian``, ``link_pose`` and a scene with ``pose``: real points,
    normals and the hand Jacobian at the contacts; validation checks that the robot has
    them), else the seed's three-finger grasp with a lever-arm Jacobian (``finger_lever``).
    With the measured model a close that leaves fewer than two contacts with the object is
    refused too: no forces hold it there (the seed's model, which has no torque limits, used to
    stand in and "lift" an object no finger touched).
    """

    @classmethod
    def views(cls, config: Any) -> list[Any]:
        """The end effector and the contact forces and cones in the Scene; the forces (N), the
        solvers' times (us) and the tracking error (m) over time."""
        from sparsectl.blueprint import scene, series

        return [
            scene("ee/**", "force/cones", "force/contacts"),
            series("End effector", "ee/**", unit="m"),
            series("Contact forces", "force/**", "- force/solve_time_us", unit="N"),
            series("Solver time", "force/solve_time_us", "motion_qp/solve_time_us", unit="us"),
            series("Tracking error", "motion_qp/tracking_error", unit="m"),
        ]

    requires: ClassVar[tuple[str, ...]] = ("robot",)
    consumes: ClassVar[tuple[type[Event], ...]] = (DecisionEvent,)

    class Config(ArmConfig):
        type: Literal["hybrid-motion-force"] = "hybrid-motion-force"
        target: tuple[float, float, float] | None = Field(
            None, description="The object's grasp position, world frame (m), if not perceived."
        )
        object_name: str | None = Field(
            None,
            description="The object: its perception estimate gives the target, and its "
            "scene label selects the robot's contacts and the grasp monitor.",
        )
        reach_tolerance: float = Field(
            0.01, gt=0, le=0.5, description="End-effector error at which reaching is done (m)."
        )
        grasp_labels: list[str] = Field(
            ["power", "precision", "grasp", "HC"],
            description="DecisionEvent labels that trigger the grasp (the semg input's "
            "'power'/'precision' commands; the seed's hand closing, HC).",
        )
        release_labels: list[str] = Field(
            ["open", "HO"],
            description="DecisionEvent labels that release the object (semg 'open', seed HO).",
        )
        min_confidence: float = Field(
            0.5, ge=0, le=1, description="Decisions below this confidence are ignored."
        )
        auto_grasp: bool = Field(
            False, description="Grasp as soon as the target is reached (no decision needed)."
        )
        hand_joints: list[str] | None = Field(
            None, description="Finger joints to close (default: every joint after the arm's)."
        )
        close_targets: list[float] | None = Field(
            None,
            description="Closed finger joint angles (rad), one per hand joint "
            "(default: each joint's upper limit).",
        )
        preshape: list[float] | None = Field(
            None,
            description="Hand joint targets (rad, one per hand joint) commanded first when the "
            "grasp starts, e.g. the thumb turned into opposition; then the fingers close.",
        )
        preshape_time: float = Field(
            0.5, ge=0, le=10, description="How long the preshape is held before closing (s)."
        )
        close_speed: float = Field(1.0, gt=0, le=20, description="Finger closing speed (rad/s).")
        close_timeout: float = Field(3.0, gt=0, le=60, description="Longest closing time (s).")
        contacts_needed: int = Field(
            3,
            ge=1,
            le=10,
            description="Fingers expected to touch when the hand has closed "
            "(fewer: a warning in the log and in the metrics).",
        )
        mass: float = Field(0.51, gt=0, le=50, description="Object mass (kg) (seed: 0.51).")
        mu: float = Field(0.8, gt=0, le=5, description="Friction coefficient (seed: 0.8).")
        force_solver: Literal["socp", "qp", "neurodynamic"] = Field(
            "socp", description="Grasp force optimisation solver."
        )
        force_margin: float = Field(
            1.5,
            ge=1.0,
            le=10,
            description="Safety factor on the object's weight for the "
            "optimised forces (model error in mu, mass and the stiffness model).",
        )
        finger_stiffness: float = Field(
            2.0,
            gt=0,
            le=1e4,
            description="Finger joint stiffness k (N m/rad) of the force model "
            "q_target = q_contact + tau / k.",
        )
        finger_lever: float = Field(
            0.05,
            gt=0,
            le=0.5,
            description="Moment arm from a finger joint to its contact (m) when the robot "
            "gives no Jacobian at the contacts.",
        )
        axis_phases: list[Literal["reach", "lift"]] = Field(
            ["reach", "lift"],
            description="Phases in which the palm-axis task (palm_axis) is on; in the lift the "
            "axis is held where it was at the grasp. A square task (m = n = 5) leaves no room "
            "for joint_weights, so a weighted reach may leave it off.",
        )
        lift_height: float = Field(
            0.08, ge=0, le=0.5, description="How far to raise the hand once grasped (m)."
        )
        hold_time: float = Field(5.0, gt=0, le=600, description="How long to hold (s).")
        force_update_every: int = Field(
            10,
            ge=0,
            le=10_000,
            description="In lift and hold, re-solve the force problem on the robot's current "
            "contacts every this many ticks and, when feasible, press with those forces "
            "(0: only once, at the grasp).",
        )
        blocked_time: float = Field(
            0.5,
            gt=0,
            le=10,
            description="A governed reach held at the stand-off (a link stopped 'standoff' off "
            "a surface) that has come no closer to its target for this long (s) has arrived: "
            "the object is in the way, and pushing on would only press it.",
        )
        clearance: Literal["robot", "off"] = Field(
            "robot",
            description="Speed that knows the distance: in the reach (and while ready), no "
            "link of the arm or hand approaches a surface the robot knows faster than its "
            "limit curve allows (the robot's 'proximity' capability; the arm's joint "
            "velocities are scaled down together), or 'off'. With kinematics: built-in there "
            "is no robot model to move, and it is off. The close is the hand's: its fingers "
            "touch by their own limits.",
        )

    # The run's state, all set by _start() (open() calls it).
    _robot: Robot[Any] | None
    _arm: ArmMotion
    _hand_idx: IntArray
    _close: FloatArray
    """The closed hand posture the fingers move toward."""
    _hand_lim: FloatArray | None
    phase: Phase
    _phase_t: float
    """When the current phase began (s)."""
    _events: list[str]
    """The phase transitions, for the metrics."""
    _touching: int | None
    """Fingers touching when the close ended."""
    _q_contact: FloatArray | None
    """The hand joints' positions when the close ended: the stiffness model's zero."""
    _hold_cmd: FloatArray | None
    """The hand joints' targets in lift and hold."""
    _lift_target: FloatArray | None
    _ticks_holding: int
    _held_for: float
    _forces: GraspForceResult | None
    """The latest force solve, feasible or not."""
    _governor: ClearanceGovernor | None
    """The reach's and close's clearance limit (None: ``clearance: off``)."""
    _last_feasible: GraspForceResult | None
    _contact_source: str
    """Where the latest force problem's contacts came from."""
    _object_pose: tuple[FloatArray, FloatArray] | None
    """The object's position and quaternion (xyzw) at the latest measured contacts."""
    _force_statuses: dict[str, int]
    """Statuses of the re-solves in lift and hold."""
    _open_hand: FloatArray | None
    """The hand joints' targets when the close began: where a refused grasp opens to."""
    _refusal: dict[str, Any] | None
    """Why the grasp was refused at the close, and what would hold the object."""
    _load_direction: FloatArray
    """Gravity in the object frame of the grasp plan."""
    _torque_scale: float | None
    """The grasp plan's least factor on the rated torques that holds the load (<= 1: within)."""
    _closest: tuple[float, float]
    """The reach's smallest error to its target so far (m) and when it was last improved (s)."""
    _blocked: dict[str, Any] | None
    """Where the reach was held at the stand-off short of its target, and by what."""

    @classmethod
    def robot_capabilities(cls, config: Any) -> tuple[str, ...]:
        """The arm's needs, and for the measured contact model (the config names the object
        and uses the robot's kinematics) a robot that senses contacts and knows its scene."""
        needs = arm_capabilities(config)
        if config.object_name is not None and config.kinematics == "robot":
            needs += ("contacts", "scene")
        if cls._governed(config):
            needs += ("proximity",)
        return needs

    @staticmethod
    def _governed(config: Any) -> bool:
        """The reach is limited by the robot's clearance."""
        return bool(config.clearance == "robot" and config.kinematics == "robot")

    def __init__(self, config: Any = None, **context: Any) -> None:
        super().__init__(config, **context)
        self._started = False
        self._phase_steps: dict[Phase, Callable[[Tick, FloatArray], RobotCommand | None]] = {
            "reach": self._step_reach,
            "ready": self._step_ready,
            "close": self._step_close,
            "lift": self._step_lift,
            "hold": self._step_hold,
            "done": self._step_done,
            "refused": self._step_refused,
        }

    def open(self) -> HybridMotionForcePlanner:
        super().open()
        self._start()
        return self

    def _start(self) -> None:
        """A fresh run: open() starts one; a planner stepped without open() starts it then."""
        cfg = self.config
        self._robot = robot = self.context.get("robot")
        self._arm = arm = ArmMotion(cfg, robot, self.recorder)
        self._governor = None
        if self._governed(cfg):
            if not isinstance(robot, ProximitySensing):
                raise ValueError(
                    "clearance: robot needs a robot with the 'proximity' capability "
                    "(clearance(), approach); set clearance: off for one without"
                )
            self._governor = ClearanceGovernor(robot)
        names = arm.joint_names
        if cfg.hand_joints is not None:
            missing = [j for j in cfg.hand_joints if j not in names]
            if missing:
                raise ValueError(f"hand_joints {missing} are not joints of the robot")
            hidx = [names.index(j) for j in cfg.hand_joints]
        elif isinstance(robot, ArmAndHand) and isinstance(robot.hand_joints, slice):
            hidx = list(range(len(names)))[robot.hand_joints]
        else:
            in_arm = set(arm.arm_idx.tolist())
            hidx = [i for i in range(len(names)) if i not in in_arm]
        self._hand_idx = np.asarray(hidx, dtype=np.intp)
        lim = arm.joint_limits
        if cfg.close_targets is not None:
            if len(cfg.close_targets) != len(hidx):
                raise ValueError(
                    f"close_targets has {len(cfg.close_targets)} values for {len(hidx)} hand joints"
                )
            self._close = np.asarray(cfg.close_targets, dtype=np.float64)
        elif lim is not None and len(hidx):
            self._close = lim[self._hand_idx, 1].copy()
        else:
            self._close = np.zeros(len(hidx))
        self._hand_lim = lim[self._hand_idx] if lim is not None and len(hidx) else None
        if cfg.preshape is not None and len(cfg.preshape) != len(hidx):
            raise ValueError(f"preshape has {len(cfg.preshape)} values for {len(hidx)} hand joints")
        self.phase = "reach"
        self._phase_t = 0.0
        self._events = []
        self._touching = None
        self._q_contact = None
        self._hold_cmd = None
        self._lift_target = None
        self._ticks_holding = 0
        self._held_for = 0.0
        self._forces = None
        self._last_feasible = None
        self._contact_source = ""
        self._object_pose = None
        self._force_statuses = {}
        self._open_hand = None
        self._refusal = None
        self._torque_scale = None
        self._closest = (np.inf, 0.0)
        self._blocked = None
        self._started = True

    # ------------------------------------------------------------------ helpers

    def _decision(self, events: Sequence[Event], labels: list[str]) -> bool:
        return any(
            isinstance(e, DecisionEvent)
            and e.label in labels
            and e.confidence >= self.config.min_confidence
            for e in events
        )

    def _goto(self, phase: Phase, t: float) -> None:
        self._events.append(f"{t:.3f}s {self.phase}->{phase}")
        self.recorder.text("log", f"{self.phase} -> {phase} at t={t:.3f} s")
        self.phase = phase
        self._phase_t = t

    def _target(self, tick: Tick, chi: FloatArray) -> FloatArray:
        cfg = self.config
        seen = self._arm.perceived(tick, cfg.object_name)
        if seen is not None:
            return seen
        if cfg.target is not None:
            return np.asarray(cfg.target, dtype=np.float64)
        return chi

    def _measured_grasp(self, q: FloatArray) -> tuple[GraspForceProblem, FloatArray] | None:
        """The force problem from the robot's contacts with the object, or None (no object
        named, the built-in kinematics, or fewer than two contacts with the object).

        Contact points and inward normals come from PyBullet (world frame) and are expressed
        in the object's frame; the hand Jacobian at each contact is the robot's point
        Jacobian, rotated into the contact frame: ``J_i = R_i^T R_obj^T R_base J_base``.
        """
        label = self.config.object_name
        if label is None or self.config.kinematics == "built-in":
            return None
        # robot_capabilities declared contacts, scene and kinematics for this config
        robot = cast(_MeasuredContacts, self._robot)
        contacts = [c for c in robot.contacts() if c.get("other") == label]
        if len(contacts) < 2:
            return None
        opos, oquat = robot.scene.pose(label)
        self._object_pose = (np.asarray(opos, dtype=np.float64), np.asarray(oquat, dtype=float))
        R_obj = quat_to_matrix(np.asarray(oquat, dtype=np.float64))
        _, R_base = robot.base_pose()
        pts, nrm, jac = [], [], []
        for c in contacts:
            p_w = np.asarray(c["position"], dtype=np.float64)
            n_in = np.asarray(c["normal"], dtype=np.float64)
            n_in = n_in / np.linalg.norm(n_in)
            # Inward: toward the object's centre. contacts() gives the normal from the robot
            # into the object already; orienting it geometrically as well keeps this right
            # for any robot plugin's convention (convex objects).
            if float(n_in @ (np.asarray(opos, dtype=np.float64) - p_w)) < 0.0:
                n_in = -n_in
            pts.append(R_obj.T @ (p_w - opos))
            nrm.append(R_obj.T @ n_in)
            lpos, lrot = robot.link_pose(c["link"])
            local = lrot.T @ (p_w - lpos)
            Jb = np.asarray(robot.jacobian(c["link"], q, local))[:3, self._hand_idx]
            jac.append(R_obj.T @ R_base @ Jb)
        J = contact_jacobian(contact_frames(np.array(nrm)), np.vstack(jac))
        # eq. (15): the fingers' rated torques bound J^T f (a robot that publishes them)
        limits = None
        if isinstance(robot, _RatedTorques):
            rated = np.asarray(robot.torque_limits, dtype=np.float64)
            if rated.shape == (len(q),):
                r = rated[self._hand_idx]
                limits = np.column_stack([-r, r])
        prob = GraspForceProblem(
            np.array(pts),
            np.array(nrm),
            self.config.mu,
            solver=self.config.force_solver,
            jacobian=J,
            torque_limits=limits,
        )
        gravity_obj = R_obj.T @ np.array([0.0, 0.0, -1.0])
        return prob, gravity_obj

    def _seed_grasp(self) -> tuple[GraspForceProblem, FloatArray]:
        """The seed's three-finger grasp with a lever-arm hand Jacobian (normal force only)."""
        g = BIONIC_ARM_REFERENCE_GRASP
        p = len(self._hand_idx)
        J = np.zeros((9, p))
        for j in range(p):  # finger joints round-robin onto thumb, index, middle
            J[3 * (j % 3) + 2, j] = self.config.finger_lever
        prob = GraspForceProblem(
            g["points"],
            g["normals"],
            self.config.mu,
            tangents=g["tangents"],
            solver=self.config.force_solver,
            jacobian=J if p else None,
        )
        return prob, np.array([0.0, 0.0, -1.0])

    def _pressing(self, q_contact: FloatArray, torques: FloatArray) -> FloatArray:
        """Finger targets that apply ``torques`` from ``q_contact`` through the stiffness model,
        within the hand's limits."""
        qt = q_contact + torques / self.config.finger_stiffness
        if self._hand_lim is not None:
            qt = np.clip(qt, self._hand_lim[:, 0], self._hand_lim[:, 1])
        return np.asarray(qt, dtype=np.float64)

    def _hold_targets(self, q: FloatArray) -> FloatArray | None:
        """Finger targets that press with the optimised forces (stiffness model); None when
        the contacts cannot hold the load within the rated torques (``_refusal`` says why)."""
        measured = self._measured_grasp(q)
        cfg = self.config
        if measured is not None:
            prob, down = measured
            self._contact_source = "robot contacts"
        elif cfg.object_name is not None and cfg.kinematics == "robot":
            # the robot's contacts were asked for and there are not two: the seed's model
            # (no torque limits) would plan forces that no finger applies to the object
            self._refusal = self._too_few_contacts()
            return None
        else:
            prob, down = self._seed_grasp()
            self._contact_source = "seed grasp model"
        self._load_direction = down
        wrench = gravity_wrench(cfg.mass * cfg.force_margin, down)
        res = prob.solve(wrench)
        self._forces = res
        self._log_forces(prob, res)
        if prob.n_torque_rows:
            self._torque_scale, _ = prob.torque_scale(wrench)
        if not res.ok or res.torques is None:
            self._refusal = self._refusal_reason(prob, res)
            return None
        qc = self._q_contact if self._q_contact is not None else q[self._hand_idx]
        return self._pressing(qc, res.torques)

    def _too_few_contacts(self) -> dict[str, Any]:
        """The refusal of a close that left fewer than two contacts with the object: no forces
        balance its weight there, at any torque."""
        cfg = self.config
        robot = cast(_MeasuredContacts, self._robot)
        n = sum(1 for c in robot.contacts() if c.get("other") == cfg.object_name)
        return {
            "status": "too_few_contacts",
            "contacts": n,
            "reason": (
                f"grasp refused: {n} contact(s) with {cfg.object_name} when the close ended; "
                f"no forces hold {cfg.mass:g} kg on fewer than two (the hand has to close on "
                "it: aim the reach so that the fingers reach it)"
            ),
        }

    def _refusal_reason(self, prob: GraspForceProblem, res: GraspForceResult) -> dict[str, Any]:
        """Why the planned contacts cannot hold the load, and what would: the torque the
        fingers would need (the least factor ``s`` on the rating, :meth:`torque_scale`) and the
        heaviest object the contacts hold within the rating (``mass / s``, forces being linear
        in the load)."""
        cfg = self.config
        load = f"{cfg.mass:g} kg (x force_margin {cfg.force_margin:g})"
        where = f"the {prob.l} contacts at the grasp ({self._contact_source})"
        out: dict[str, Any] = {"status": res.status, "contacts": prob.l}
        s = self._torque_scale
        if s is None:  # no rated torques: only friction and geometry can fail
            out["reason"] = (
                f"grasp refused: no forces on {where} hold {load}: {res.info.get('why', '')}"
            )
            return out
        rated = float(np.max(prob.tau_hi[np.isfinite(prob.tau_hi)]))
        out.update(torque_scale=s, rated_torque_Nm=rated)
        mu = self._friction_needed(prob)
        out["mu_needed"] = None if mu is None else round(mu, 3)
        grip = (
            f"no friction up to mu {MU_SEARCH_MAX:g} holds it there"
            if mu is None
            else f"friction mu >= {mu:.2f} would hold it there within the rating"
        )
        if not np.isfinite(s):
            out["reason"] = (
                f"grasp refused: no finger torque holds {load} on {where} with mu "
                f"{cfg.mu:g}, neither the rated {rated:.3f} N m nor any more (friction alone "
                f"fails); {grip}"
            )
            return out
        need = s * rated
        most = cfg.mass / s
        out.update(needed_torque_Nm=round(need, 4), max_mass_kg=round(most, 4))
        out["reason"] = (
            f"grasp refused: holding {load} on {where} needs {need:.3f} N m at a finger joint, "
            f"the rating is {rated:.3f} N m; it would hold with {need:.3f} N m per finger, or "
            f"an object of at most {most:.3f} kg on these contacts; {grip}"
        )
        return out

    def _friction_needed(self, prob: GraspForceProblem) -> float | None:
        """The least friction coefficient (to 0.01) with which ``prob``'s contacts hold the
        load within the rated torques (bisection on :meth:`torque_scale`; feasibility only
        grows with mu); None when not even ``MU_SEARCH_MAX`` does."""
        cfg = self.config
        wrench = gravity_wrench(cfg.mass * cfg.force_margin, self._load_direction)

        def holds(mu: float) -> bool:
            trial = GraspForceProblem(
                prob.points,
                prob.frames[:, :, 2],
                mu,
                tangents=prob.frames[:, :, 0],
                jacobian=prob.J,
                torque_limits=np.column_stack([prob.tau_lo, prob.tau_hi]),
            )
            return trial.torque_scale(wrench)[0] <= 1.0

        lo, hi = cfg.mu, MU_SEARCH_MAX
        if not holds(hi):
            return None
        while hi - lo > 0.01:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if holds(mid) else (mid, hi)
        return hi

    def _update_forces(self, q: FloatArray) -> None:
        """Re-solve on the contacts as they are now; press with the forces when feasible.

        When the problem is infeasible the command stays (the last feasible forces, or the
        fully closed posture), so a grasp is never loosened on a bad contact snapshot.
        """
        measured = self._measured_grasp(q)
        if measured is None:
            return
        prob, down = measured
        cfg = self.config
        res = prob.solve(gravity_wrench(cfg.mass * cfg.force_margin, down))
        self._force_statuses[res.status] = self._force_statuses.get(res.status, 0) + 1
        self._forces, self._contact_source = res, "robot contacts"
        if res.ok:
            self._last_feasible = res
        self._log_forces(prob, res)
        if res.ok and res.torques is not None and self._q_contact is not None:
            self._hold_cmd = self._pressing(self._q_contact, res.torques)

    def _log_forces(self, prob: GraspForceProblem, res: GraspForceResult) -> None:
        rec = self.recorder
        if not rec.enabled:
            return
        import rerun as rr

        rec.scalar("force/solve_time_us", res.solve_time * 1e6)
        rec.text("force/status", f"{res.status} ({self._contact_source})")
        pose = self._object_pose
        if self._contact_source == "robot contacts" and pose is not None:
            # the contacts are in the object's frame: place that frame in the world
            rec.log(
                "force",
                rr.Transform3D(translation=pose[0], rotation=rr.Quaternion(xyzw=pose[1])),
            )
        rec.log("force/cones", rr.LineStrips3D(friction_cone_strips(prob, 0.03)))
        if not res.ok:
            rec.log("force/contacts", rr.Clear(recursive=False))
            return
        scale = 0.01  # 1 cm per newton
        rec.log(
            "force/contacts",
            rr.Arrows3D(
                origins=prob.points, vectors=res.forces_object * scale, colors=[[255, 200, 0]]
            ),
        )
        for i, f in enumerate(res.forces_local):
            rec.scalar(f"force/contact{i}/normal", float(f[2]))
            rec.scalar(f"force/contact{i}/tangential", float(np.hypot(f[0], f[1])))

    # ------------------------------------------------------------------ the phases

    def step(self, tick: Tick) -> RobotCommand | None:
        if tick.state is None:
            return None
        if not self._started:
            self._start()
        q = self._arm.measured_q(tick.state)
        if q is None:
            return None
        return self._phase_steps[self.phase](tick, q)

    def _track_target(self, tick: Tick, q: FloatArray) -> tuple[FloatArray, float]:
        """Reach and ready: one motion-QP period toward the object (slowed by the clearance);
        joint targets, EE error."""
        target = self._target(tick, self._arm.fk(q))
        qt, chi = self._arm.step(tick, target, use_axis="reach" in self.config.axis_phases)
        arm = self._arm.arm_idx
        qt[arm] = self._governed_step(tick, q, arm, q[arm], qt[arm])
        return qt, float(np.linalg.norm(target - chi))

    def _governed_step(
        self, tick: Tick, q: FloatArray, joints: IntArray, start: FloatArray, goal: FloatArray
    ) -> FloatArray:
        """``goal`` for ``joints`` (from ``start`` this tick), the step changed by the
        clearance governor (:meth:`ClearanceGovernor.joint_velocity`, in the motion QP's joint
        metric ``joint_weights``) so that no link approaches a surface faster than the robot's
        curve allows at its distance and none passes the stand-off: a link at the stand-off
        stops there while the rest of the reach goes on. ``start`` is the measured position,
        so a blocked reach does not wind its command up against the surface (the commanded
        step is the links' motion: the servo follows it within a tick or two)."""
        gov = self._governor
        if gov is None or tick.dt <= 0:
            return goal
        qdot = np.zeros_like(q)
        qdot[joints] = (goal - start) / tick.dt
        w = self.config.joint_weights
        weights = None
        if w is not None:
            weights = np.ones_like(q)
            weights[joints] = w
        governed = gov.joint_velocity(q, qdot, tick.dt, joints=joints, weights=weights)
        return np.asarray(start + governed[joints] * tick.dt, dtype=np.float64)

    def _grasp_on_decision(self, tick: Tick) -> None:
        cfg = self.config
        if cfg.auto_grasp or self._decision(tick.events, cfg.grasp_labels):
            self._goto("close", tick.t)

    def _step_reach(self, tick: Tick, q: FloatArray) -> RobotCommand:
        qt, err = self._track_target(tick, q)
        if err <= self.config.reach_tolerance or self._reach_blocked(tick, err):
            self._goto("ready", tick.t)
            self._grasp_on_decision(tick)  # a decision of this very tick closes at once
        return self._arm.command(qt)

    def _reach_blocked(self, tick: Tick, err: float) -> bool:
        """The governor holds a link at the stand-off and the reach has come no closer to its
        target (by a tenth of ``reach_tolerance``) for ``blocked_time``: the object is in the
        way of the target, so the hand is as close as it may go without pressing."""
        cfg = self.config
        best, since = self._closest
        if err < best - 0.1 * cfg.reach_tolerance:
            self._closest = (err, tick.t)
            return False
        gov = self._governor
        if gov is None or not gov.stopped or tick.t - since < cfg.blocked_time:
            return False
        link, other = gov.stopped[0]
        self._blocked = {
            "link": link,
            "surface": other,
            "error_m": round(err, 5),
            "t_s": round(tick.t, 3),
        }
        self.recorder.text(
            "log",
            f"reach held at the stand-off by {link} on {other}, {err * 1e3:.1f} mm from the "
            "target: the hand is as close as it goes without pressing",
        )
        return True

    def _step_ready(self, tick: Tick, q: FloatArray) -> RobotCommand:
        qt, _ = self._track_target(tick, q)
        self._grasp_on_decision(tick)
        return self._arm.command(qt)

    def _step_close(self, tick: Tick, q: FloatArray) -> RobotCommand:
        """The arm keeps its last command; the fingers' targets ramp toward closed (after the
        preshape), and once they have stopped the grasp is made and the lift begins."""
        assert tick.state is not None
        cfg = self.config
        hand = self._hand_idx
        qt = self._arm.last_command(q)
        if self._open_hand is None:
            self._open_hand = qt[hand].copy()
        if cfg.preshape is not None and tick.t - self._phase_t < cfg.preshape_time:
            qt[hand] = np.asarray(cfg.preshape, dtype=np.float64)
            if self._hand_lim is not None:
                qt[hand] = np.clip(qt[hand], *self._hand_lim.T)
            return self._arm.command(qt)
        dt = tick.dt if tick.dt > 0 else 0.05
        qh = qt[hand]
        qt[hand] = qh + np.clip(self._close - qh, -cfg.close_speed * dt, cfg.close_speed * dt)
        # closed: targets reached and the fingers have stopped (blocked or arrived)
        commanded = bool(np.all(np.abs(self._close - qt[hand]) < 1e-9))
        qd = np.asarray(tick.state.qd, dtype=np.float64)[hand]
        settled = commanded and float(np.max(np.abs(qd), initial=0.0)) < 0.05
        # go on once the fingers have stopped (on the object, or fully closed), so that
        # the lift does not start with a finger still on its way
        if settled or tick.t - self._phase_t >= cfg.close_timeout:
            qt[hand] = self._grasp(tick, q)
        return self._arm.command(qt)

    def _grasp(self, tick: Tick, q: FloatArray) -> FloatArray:
        """The close has ended: press with the optimised forces, aim the lift, go to lift.

        Returns the hand's targets for the lift and hold, or, when the grasp is refused, the
        open hand it began the close with."""
        assert tick.state is not None
        cfg = self.config
        self._touching = sum(1 for v in tick.state.contacts.values() if v > 0)
        if self._touching < cfg.contacts_needed:
            self.recorder.text(
                "log",
                f"only {self._touching} fingers touch (wanted {cfg.contacts_needed})",
                level="WARN",
            )
        self._q_contact = q[self._hand_idx].copy()
        robot = self._robot
        # the monitor records the object's outcome whether or not the grasp goes ahead
        if cfg.object_name and isinstance(robot, _GraspMonitoring) and robot.grasp is None:
            robot.monitor_grasp(cfg.object_name)
        hold = self._hold_targets(q)
        if hold is None:
            assert self._refusal is not None and self._open_hand is not None
            reason = self._refusal["reason"]
            self.recorder.text("log", reason, level="WARN")
            self.recorder.text("grasp/refused", reason, level="WARN")
            self._goto("refused", tick.t)
            return self._open_hand
        self._hold_cmd = hold
        self._lift_target = self._arm.fk(q) + np.array([0.0, 0.0, cfg.lift_height])
        # lift with the palm axis held as grasped (correcting it now would turn the object in
        # the hand)
        self._arm.axis_hold = self._arm.axis_now(q)
        self._goto("lift", tick.t)
        return hold

    def _carry(self, tick: Tick, q: FloatArray) -> tuple[FloatArray, float]:
        """Lift and hold: the arm toward the lift target, the fingers pressing (the forces
        re-solved every ``force_update_every`` ticks); joint targets, EE error."""
        assert self._hold_cmd is not None and self._lift_target is not None
        cfg = self.config
        self._ticks_holding += 1
        every = cfg.force_update_every
        if every and self._ticks_holding % every == 0:
            self._update_forces(q)
        qt, chi = self._arm.step(tick, self._lift_target, use_axis="lift" in cfg.axis_phases)
        qt[self._hand_idx] = self._hold_cmd
        return qt, float(np.linalg.norm(self._lift_target - chi))

    def _count_hold(self, tick: Tick) -> None:
        self._held_for = tick.t - self._phase_t
        if self._held_for >= self.config.hold_time:
            self._goto("done", tick.t)

    def _release_on_decision(self, tick: Tick) -> None:
        if self._decision(tick.events, self.config.release_labels):
            self._goto("done", tick.t)

    def _step_lift(self, tick: Tick, q: FloatArray) -> RobotCommand:
        qt, err = self._carry(tick, q)
        # an unreachable lift target must not stall the grasp: hold where the arm got to
        if (
            err <= self.config.reach_tolerance
            or tick.t - self._phase_t >= self.config.close_timeout
        ):
            self._goto("hold", tick.t)
            self._count_hold(tick)
        self._release_on_decision(tick)
        return self._arm.command(qt)

    def _step_hold(self, tick: Tick, q: FloatArray) -> RobotCommand:
        qt, _ = self._carry(tick, q)
        self._count_hold(tick)
        self._release_on_decision(tick)
        return self._arm.command(qt)

    def _step_refused(self, tick: Tick, q: FloatArray) -> RobotCommand:
        """The grasp was refused: the arm holds, the hand opens; done once it has opened (or
        after ``close_timeout``)."""
        assert self._open_hand is not None
        qt = self._arm.last_command(q)
        qt[self._hand_idx] = self._open_hand
        opened = float(np.max(np.abs(q[self._hand_idx] - self._open_hand), initial=0.0)) < 0.05
        if opened or tick.t - self._phase_t >= self.config.close_timeout:
            self._goto("done", tick.t)
        return self._arm.command(qt)

    def _step_done(self, tick: Tick, q: FloatArray) -> None:
        return None

    # ------------------------------------------------------------------ outcome

    def done(self) -> bool:
        return self._started and self.phase == "done"

    def summary(self) -> str | None:
        if not self._started:
            return None
        m = self.metrics()
        parts = [f"hybrid-motion-force: phase {m['phase']}, held {m['held_s']:.2f} s"]
        if self._refusal is not None:
            parts.append(self._refusal["reason"])
        if "force_status" in m:
            parts.append(f"forces {m['force_status']} ({m['force_contacts_from']})")
        outcome = m.get("grasp_outcome")
        if outcome is not None:
            parts.append(f"object held: {outcome.get('success')}")
        return ", ".join(parts)

    def metrics(self) -> dict[str, Any]:
        if not self._started:
            return {}
        out = self._arm.metrics()
        out.update(
            phase=self.phase, transitions=list(self._events), held_s=round(self._held_for, 4)
        )
        if self._governor is not None:
            out.update(self._governor.metrics())
        if self._blocked is not None:
            out["reach_blocked"] = dict(self._blocked)
        if self._touching is not None:
            out["fingers_touching_at_close"] = int(self._touching)
        if self._force_statuses:
            out["force_status_updates"] = dict(self._force_statuses)
        if self._torque_scale is not None:
            out["torque_scale_at_grasp"] = round(self._torque_scale, 4)
        if self._refusal is not None:
            out["refused"] = dict(self._refusal)
        if self._last_feasible is not None:
            out["last_feasible_contact_forces_N"] = np.round(
                self._last_feasible.forces_local, 5
            ).tolist()
        r = self._forces
        if r is not None:
            out["force_status"] = r.status
            out["force_contacts_from"] = self._contact_source
            out["force_solve_us"] = round(r.solve_time * 1e6, 2)
            if r.ok:
                out["contact_forces_N"] = np.round(r.forces_local, 5).tolist()
        robot = self._robot
        if isinstance(robot, _GraspMonitoring) and robot.grasp is not None:
            out["grasp_outcome"] = robot.grasp.metrics()
        return out


def friction_cone_strips(
    problem: GraspForceProblem, height: float, segments: int = 16
) -> list[FloatArray]:
    """Line strips drawing each contact's friction cone (apex at the contact, axis along -n).

    The cone of forces the finger may apply opens into the object along +n; it is drawn on
    the finger's side (apex at the contact, widening outward along -n) so that it does not
    hide inside the object, with a rim circle and four generator lines per contact.
    """
    strips: list[FloatArray] = []
    th = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    for i, p in enumerate(problem.points):
        R = problem.frames[i]
        t1, t2, n = R[:, 0], R[:, 1], R[:, 2]
        r = problem.mu[i] * height
        centre = p - height * n
        rim = centre + r * (np.outer(np.cos(th), t1) + np.outer(np.sin(th), t2))
        strips.append(rim)
        for k in range(0, segments, segments // 4):
            strips.append(np.vstack([p, rim[k]]))
    return strips
