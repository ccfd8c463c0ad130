"""Grasp planners built on the motion QP and the grasp force optimisation (seed 003).

``motion-qp``: the arm's positioning joints follow a Cartesian target (from the config, a
closed circular path, or perception) through the joint-limited motion QP, one QP per tick.

``hybrid-motion-force``: reach the object with the motion QP, wait for a grasp decision (an
sEMG ``DecisionEvent``, or at once with ``auto_grasp``), close the hand until the fingers touch,
then hold with the optimised contact forces of the object's weight, and release on a release
decision or after the hold time.

Kinematics come from the robot in the context when it has the PyBullet robots' API
(``forward_kinematics(link, q)`` -> 4 x 4 and ``jacobian(link, q)`` -> 6 x n in the robot's
base frame, ``base_pose()``, ``hand_link``), otherwise from the seed's closed-form arm model
(:mod:`.kinematics`) with the configured link lengths and base position. Commands are joint
position targets (the only actuation that :class:`~sparsectl.types.RobotCommand` carries);
finger forces are applied through a joint stiffness model, ``q_target = q_contact + tau / k``
with ``tau = J_hand^T f`` (see docs/optimisation.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator

from sparsectl.geometry import tangent_basis
from sparsectl.plugin import GraspPlanner, PluginConfig, Tick
from sparsectl.types import DecisionEvent, Event, FloatArray, RobotCommand

__all__ = ["HybridMotionForcePlanner", "MotionQPPlanner"]

_SEED_LIMITS_DEG = [[-150.0, 150.0], [-90.0, 90.0], [-90.0, 90.0], [-120.0, 120.0], [-150.0, 150.0]]


class _ArmConfig(PluginConfig):
    """Fields shared by the planners that move the arm with the motion QP."""

    arm_joints: list[str] | None = Field(
        None,
        description="Names of the arm's positioning joints in the robot's joint order "
        "(4 or 5: shoulder abd-add, shoulder flx-ext, elbow, wrist flx-ext, [wrist pron-sup]); "
        "default: the robot's first n_arm joints.",
    )
    kinematics: Literal["robot", "built-in"] = Field(
        "robot",
        description="Whose kinematics the motion QP uses: the robot's (it must have "
        "forward_kinematics, jacobian and base_pose, checked at validation) or the planner's "
        "built-in model of seed 003's 4/5-DOF arm (link_lengths, base_position), for a robot "
        "without kinematics of its own.",
    )
    n_arm: int = Field(4, ge=4, le=5, description="Arm joints used when arm_joints is not set.")
    link_lengths: tuple[float, float, float] = Field(
        (0.265, 0.335, 0.150),
        description="Upper arm, forearm and hand link lengths (m) of the built-in kinematics "
        "(seed 003: 26.5, 33.5, 15.0 cm); used with kinematics: built-in.",
    )
    base_position: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0),
        description="The arm base's world position (m) for the built-in kinematics.",
    )
    ee_link: str | None = Field(
        None,
        description="End-effector link of a robot with its own kinematics (default: the "
        "robot's hand_link); the palm centre is its origin.",
    )
    max_joint_speed: float = Field(
        1.5, gt=0, le=20, description="Symmetric joint velocity limit of the motion QP (rad/s)."
    )
    perceived_offset: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0),
        description="Added to a perceived object position (world, m) to get the end-effector "
        "target, e.g. the palm centre beside a bottle rather than at its axis.",
    )
    joint_weights: list[float] | None = Field(
        None,
        description="Diagonal of the QP's Q over the arm joints (> 0; default all 1): a "
        "heavier joint moves less, e.g. to keep the wrist's orientation while reaching.",
    )
    drift_gain: float = Field(
        3.0, ge=0, le=100, description="lambda of the drift-free term lambda (q - q0) (seed: 3)."
    )
    position_gain: float = Field(
        5.0, ge=0, le=100, description="Task-space feedback gain k in chi_dot = v_d + k e (1/s)."
    )
    max_task_speed: float = Field(
        0.3, gt=0, le=5, description="Speed limit of the reaching velocity command (m/s)."
    )
    solver: Literal["clarabel", "qpsolvers", "neurodynamic"] = Field(
        "clarabel", description="Motion QP solver."
    )
    palm_axis: tuple[float, float, float] | None = Field(
        None,
        description="An axis of the end-effector link (its own frame) to point along "
        "palm_axis_world: two more task rows (m = 5) of the same QP. Needs a robot with its "
        "own kinematics (angular Jacobian rows).",
    )
    palm_axis_world: tuple[float, float, float] = Field(
        (0.0, 0.0, -1.0), description="World direction that palm_axis should point along."
    )
    orientation_gain: float = Field(
        3.0, ge=0, le=100, description="Feedback gain of the axis alignment (1/s)."
    )

    @field_validator("joint_weights")
    @classmethod
    def _positive_weights(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and not all(np.isfinite(x) and x > 0 for x in v):
            raise ValueError("joint weights must be finite and > 0")
        return v

    @field_validator("palm_axis", "palm_axis_world")
    @classmethod
    def _nonzero(cls, v: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        if v is not None and not (np.all(np.isfinite(v)) and np.linalg.norm(v) > 1e-9):
            raise ValueError("axes must be finite and non-zero")
        return v

    @field_validator("link_lengths")
    @classmethod
    def _positive(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(not (x > 0) for x in v):
            raise ValueError("link lengths must be > 0")
        return v


class _ArmMixin:
    """Motion-QP machinery over a robot from the context (or the built-in model)."""

    config: Any
    context: dict[str, Any]

    @classmethod
    def robot_capabilities(cls, config: Any) -> tuple[str, ...]:
        """The robot's kinematics, unless the config asks for the built-in model."""
        return () if config.kinematics == "built-in" else ("kinematics",)

    def _setup_arm(self) -> None:

        robot = self.context.get("robot")
        cfg = self.config
        names: tuple[str, ...] = tuple(getattr(robot, "joint_names", ()) or ())
        limits: FloatArray | None = None
        if robot is not None:
            try:
                limits = np.asarray(robot.joint_limits, dtype=np.float64)
            except (NotImplementedError, AttributeError):
                limits = None
        link = cfg.ee_link or getattr(robot, "hand_link", "") or None
        self._ee_link = link
        # the built-in model only where the config asks for it (validation checked the robot's
        # kinematics otherwise); a robot without a hand_link needs ee_link
        self._own_kin = cfg.kinematics == "built-in"
        if not self._own_kin and not link:
            raise ValueError(
                "the robot has no hand_link: set ee_link to the end-effector link (or "
                "kinematics: built-in)"
            )
        robot_arm = getattr(robot, "arm_joints", None)
        if cfg.arm_joints is not None:
            missing = [j for j in cfg.arm_joints if j not in names]
            if missing:
                raise ValueError(
                    f"arm_joints {missing} are not joints of the robot ({', '.join(names)})"
                )
            idx = [names.index(j) for j in cfg.arm_joints]
        elif not self._own_kin and isinstance(robot_arm, slice):
            idx = list(range(len(names)))[robot_arm]  # the robot says which joints are its arm
        else:
            idx = list(range(cfg.n_arm))
        self._arm_idx = np.asarray(idx, dtype=np.intp)
        n = len(idx)
        if self._own_kin and n not in (4, 5):
            raise ValueError(f"the built-in arm kinematics has 4 or 5 joints, got {n}")
        if n < 1:
            raise ValueError("the motion QP planners need at least one arm joint")
        if limits is not None and limits.shape[0] > max(idx):
            qlim = limits[self._arm_idx]
        else:
            qlim = np.deg2rad(np.asarray(_SEED_LIMITS_DEG[:n]))
        vmax = cfg.max_joint_speed
        if cfg.joint_weights is not None and len(cfg.joint_weights) != n:
            raise ValueError(
                f"joint_weights has {len(cfg.joint_weights)} values for {n} arm joints"
            )
        self._qlim = qlim
        if cfg.palm_axis is not None and self._own_kin:
            raise ValueError(
                "palm_axis needs a robot with its own kinematics (forward_kinematics, jacobian)"
            )
        self._axis_task = cfg.palm_axis is not None
        self._base: tuple[FloatArray, FloatArray] | None = None
        self._all_lim = limits if limits is not None and limits.shape == (len(names), 2) else None
        self._robot: Any = robot
        self._qp: Any = None
        self._qp_args: dict[str, Any] = dict(
            q_limits=qlim, qd_limits=np.tile([-vmax, vmax], (n, 1))
        )
        self._q0: FloatArray | None = None
        self._statuses: dict[str, int] = {}
        self._solve_times: list[float] = []
        self._errors: list[float] = []

    def _ensure_qp(self, dt: float, m: int = 3) -> Any:
        from sparsectl.plugins.grasp.optim.motion_qp import MotionQP

        if self._qp is None or abs(self._qp.dt - dt) > 1e-12 or self._qp.m != m:
            self._qp = MotionQP(
                **self._qp_args,
                dt=dt,
                m=m,
                drift_gain=self.config.drift_gain,
                solver=self.config.solver,
                weights=None
                if self.config.joint_weights is None
                else np.asarray(self.config.joint_weights, dtype=np.float64),
            )
        return self._qp

    def _base_frame(self) -> tuple[FloatArray, FloatArray]:
        """World position and rotation of the arm's base (read once: the base is fixed)."""
        if self._base is None:
            if self._own_kin or not callable(getattr(self._robot, "base_pose", None)):
                self._base = (np.asarray(self.config.base_position, dtype=np.float64), np.eye(3))
            else:
                pos, rot = self._robot.base_pose()
                self._base = (np.asarray(pos, dtype=np.float64), np.asarray(rot, dtype=np.float64))
        return self._base

    def _fk(self, q: FloatArray) -> FloatArray:
        """End-effector world position for the full joint vector q."""
        from sparsectl.plugins.grasp.optim.kinematics import bionic_arm_fk

        pos, rot = self._base_frame()
        if self._own_kin:
            local = bionic_arm_fk(q[self._arm_idx], self.config.link_lengths)
        else:
            local = np.asarray(self._robot.forward_kinematics(self._ee_link, q))[:3, 3]
        return np.asarray(rot @ local + pos, dtype=np.float64)

    def _jac(self, q: FloatArray) -> FloatArray:
        """World-frame position Jacobian (3, n_arm) of the end effector over the arm joints."""
        from sparsectl.plugins.grasp.optim.kinematics import bionic_arm_jacobian

        _, rot = self._base_frame()
        if self._own_kin:
            J = bionic_arm_jacobian(q[self._arm_idx], self.config.link_lengths)
        else:
            J = np.asarray(self._robot.jacobian(self._ee_link, q))[:3, self._arm_idx]
        return np.asarray(rot @ J, dtype=np.float64)

    def _axis_rows(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Two task rows turning the end-effector axis a toward a_d (world frame).

        With a = R a_local, a_dot = omega x a: only the angular velocity perpendicular to a
        turns it. The rows are ``B J_w`` with B the two unit vectors perpendicular to a, the
        desired rate ``B (k a x a_d)`` (the rotation taking a to a_d, scaled by the gain).
        """
        _, rot = self._base_frame()
        T = np.asarray(self._robot.forward_kinematics(self._ee_link, q))
        a_loc = np.asarray(self.config.palm_axis, dtype=np.float64)
        a = rot @ T[:3, :3] @ (a_loc / np.linalg.norm(a_loc))
        override = getattr(self, "_axis_hold", None)
        ad = np.asarray(
            self.config.palm_axis_world if override is None else override, dtype=np.float64
        )
        ad = ad / np.linalg.norm(ad)
        # any basis of the plane perpendicular to a serves; the continuous one keeps the
        # QP's rows from flipping when a crosses a coordinate tie
        B = np.vstack(tangent_basis(a))
        Jw = rot @ np.asarray(self._robot.jacobian(self._ee_link, q))[3:6, self._arm_idx]
        w_d = self.config.orientation_gain * np.cross(a, ad)
        self._axis_error = float(np.arccos(np.clip(a @ ad, -1.0, 1.0)))
        return B @ Jw, B @ w_d

    def _axis_now(self, q: FloatArray) -> FloatArray | None:
        """The end-effector axis ``palm_axis`` in the world frame now (None: no axis task)."""
        if not self._axis_task:
            return None
        _, rot = self._base_frame()
        T = np.asarray(self._robot.forward_kinematics(self._ee_link, q))
        a_loc = np.asarray(self.config.palm_axis, dtype=np.float64)
        return np.asarray(rot @ T[:3, :3] @ (a_loc / np.linalg.norm(a_loc)), dtype=np.float64)

    def _arm_step(
        self,
        tick: Tick,
        target: FloatArray,
        v_ff: FloatArray | None = None,
        use_axis: bool = True,
    ) -> tuple[FloatArray, FloatArray, Any]:
        """One motion-QP period toward ``target``: new full joint targets, EE position, step.

        ``use_axis``: add the palm-axis rows when configured (the hybrid planner chooses per
        phase).
        """
        assert tick.state is not None
        q = np.asarray(tick.state.q, dtype=np.float64)
        qa = q[self._arm_idx]
        if self._q0 is None:
            self._q0 = qa.copy()
        dt = tick.dt if tick.dt > 0 else 0.05
        axis = self._axis_task and use_axis
        qp = self._ensure_qp(dt, 5 if axis else 3)
        chi = self._fk(q)
        v = self.config.position_gain * (target - chi)
        if v_ff is not None:
            v = v + v_ff
        sp = float(np.linalg.norm(v))
        if sp > self.config.max_task_speed:
            v = v * (self.config.max_task_speed / sp)
        J = self._jac(q)
        if axis:
            Ja, va = self._axis_rows(q)
            J, v = np.vstack([J, Ja]), np.concatenate([v, va])
        s = qp.step(qa, J, v, self._q0)
        self._statuses[s.status] = self._statuses.get(s.status, 0) + 1
        self._solve_times.append(s.solve_time)
        self._errors.append(float(np.linalg.norm(target - chi)))
        qt = self._last_command(q)
        qt[self._arm_idx] = qa + s.qdot * dt
        self._log_arm(chi, target, s)
        return qt, chi, s

    def _last_command(self, q: FloatArray) -> FloatArray:
        """The last full command sent (a copy), or the clipped measured state before any.

        Joints a phase does not move keep their *commanded* positions: commanding the
        measured ones each tick would let weak joints (fingers at 0.13 N m) sag under gravity
        a little more every tick.
        """
        last = getattr(self, "_cmd", None)
        if last is None or last.shape != q.shape:
            last = q.copy()
            if self._all_lim is not None:
                # measured positions sit a hair outside the limits at times: never command that
                last = np.clip(last, self._all_lim[:, 0], self._all_lim[:, 1])
        return np.array(last, dtype=np.float64, copy=True)

    def _command(self, qt: FloatArray) -> RobotCommand:
        """Remember and send a full joint-target command."""
        self._cmd = np.array(qt, dtype=np.float64, copy=True)
        return RobotCommand(joint_targets=qt)

    def _log_arm(self, chi: FloatArray, target: FloatArray, s: Any) -> None:
        rec = getattr(self, "recorder", None)
        if rec is None or not rec.enabled:
            return
        import rerun as rr

        rec.log("ee/actual", rr.Points3D([chi], radii=0.01, colors=[[40, 120, 255]]))
        rec.log("ee/target", rr.Points3D([target], radii=0.012, colors=[[255, 80, 40]]))
        for k, axis in enumerate("xyz"):
            rec.scalar(f"ee/{axis}", float(chi[k]))
            rec.scalar(f"ee/{axis}_target", float(target[k]))
        rec.scalar("motion_qp/solve_time_us", s.solve_time * 1e6)
        rec.scalar("motion_qp/tracking_error", float(np.linalg.norm(target - chi)))
        if s.status != "optimal":
            rec.text("motion_qp/log", f"{s.status}: {s.message}", level="WARN")

    def _perceived(self, tick: Tick) -> FloatArray | None:
        """The latest position of ``object_name`` from perception (kept between estimates,
        which may come slower than the control loop)."""
        name = self.config.object_name
        if name is None:
            return None
        for est in tick.estimates:
            if est.name == name and np.all(np.isfinite(est.pose.position)):
                self._last_seen = np.asarray(est.pose.position, dtype=np.float64) + np.asarray(
                    self.config.perceived_offset, dtype=np.float64
                )
        return getattr(self, "_last_seen", None)

    def _bad_state(self) -> None:
        """A non-finite joint state: send nothing (the robot keeps its last command)."""
        self._statuses["hold"] = self._statuses.get("hold", 0) + 1
        rec = getattr(self, "recorder", None)
        if rec is not None:
            rec.text("motion_qp/log", "non-finite joint state: keeping the last command", "WARN")

    def _arm_metrics(self) -> dict[str, Any]:
        st = np.asarray(self._solve_times) if getattr(self, "_solve_times", None) else None
        out: dict[str, Any] = {"motion_qp_status": dict(getattr(self, "_statuses", {}))}
        if st is not None and st.size:
            out["motion_qp_median_us"] = round(float(np.median(st)) * 1e6, 2)
            out["final_ee_error_m"] = round(float(self._errors[-1]), 6)
        if getattr(self, "_axis_error", None) is not None:
            out["final_axis_error_rad"] = round(float(self._axis_error), 6)
        return out


# --------------------------------------------------------------------------- motion-qp


class MotionQPPlanner(_ArmMixin, GraspPlanner[Any]):
    """Move the arm's end effector with the joint-limited motion QP (seed 003, eqs. 4-13).

    The target is, in order of precedence: a perception estimate named ``object_name``, the
    configured ``target`` point, or (``path: circle``) a closed circle of ``radius`` through
    the start position, traversed once in ``period`` seconds (the seed's experiment style).
    """

    requires: ClassVar[tuple[str, ...]] = ("robot",)
    consumes: ClassVar[tuple[type[Event], ...]] = ()

    class Config(_ArmConfig):
        type: Literal["motion-qp"] = "motion-qp"
        target: tuple[float, float, float] | None = Field(
            None, description="Fixed Cartesian target of the end effector, world frame (m)."
        )
        path: Literal["target", "circle"] = Field(
            "target", description="Follow the target point, or a circle through the start."
        )
        radius: float = Field(0.1, gt=0, le=1.0, description="Circle radius (m).")
        period: float = Field(6.0, gt=0, le=600, description="Time for one circle (s).")
        object_name: str | None = Field(
            None, description="Follow this perception estimate when it is present."
        )

    def open(self) -> MotionQPPlanner:
        super().open()
        self._setup_arm()
        self._path: Any = None
        return self

    def _target(self, tick: Tick, chi: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        from sparsectl.plugins.grasp.optim.motion_qp import circle_task

        cfg = self.config
        seen = self._perceived(tick)
        if seen is not None:
            return seen, None
        if cfg.path == "circle":
            if self._path is None:
                self._path = circle_task(chi, cfg.radius, cfg.period)
            p, v = self._path(tick.t)
            return p, v
        if cfg.target is not None:
            return np.asarray(cfg.target, dtype=np.float64), None
        return chi, None

    def step(self, tick: Tick) -> RobotCommand | None:
        if tick.state is None:
            return None
        if not hasattr(self, "_arm_idx"):
            self._setup_arm()
            self._path = None
        q = np.asarray(tick.state.q, dtype=np.float64)
        if not np.all(np.isfinite(q)):
            self._bad_state()
            return None
        chi = self._fk(q)
        target, v_ff = self._target(tick, chi)
        qt, _, _ = self._arm_step(tick, target, v_ff)
        return self._command(qt)

    def metrics(self) -> dict[str, Any]:
        return self._arm_metrics() if hasattr(self, "_arm_idx") else {}

    def summary(self) -> str | None:
        m = self.metrics()
        if "final_ee_error_m" not in m:
            return None
        return (
            f"motion-qp: final end-effector error {m['final_ee_error_m'] * 1e3:.1f} mm, "
            f"median QP {m['motion_qp_median_us']:.0f} us, steps {m['motion_qp_status']}"
        )


# --------------------------------------------------------------------------- hybrid


class HybridMotionForcePlanner(_ArmMixin, GraspPlanner[Any]):
    """Reach with the motion QP, close the hand on a grasp decision, hold with optimal forces.

    Phases: ``reach`` -> ``ready`` (at the target, waiting for a grasp decision) -> ``close``
    (fingers move toward ``close_targets`` until ``contacts_needed`` fingers touch or the
    closing time runs out) -> ``lift`` (the grasp force optimisation of the object's weight
    gives the contact forces, applied through the finger stiffness model, while the motion QP
    raises the hand by ``lift_height``) -> ``hold`` for ``hold_time`` -> ``done`` (also on a
    release decision).

    The contact model for the force optimisation is, in order: the robot's measured contacts
    with the object (a robot with ``contacts()``, ``jacobian``, ``link_pose`` and a scene with
    ``pose``: real points, normals and the hand Jacobian at the contacts), else the seed's
    three-finger grasp with a lever-arm Jacobian (``finger_lever``).
    """

    requires: ClassVar[tuple[str, ...]] = ("robot",)
    consumes: ClassVar[tuple[type[Event], ...]] = (DecisionEvent,)

    class Config(_ArmConfig):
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

    def open(self) -> HybridMotionForcePlanner:
        super().open()
        self._setup_arm()
        self._setup_hand()
        return self

    def _setup_hand(self) -> None:
        robot = self._robot
        cfg = self.config
        names: tuple[str, ...] = tuple(getattr(robot, "joint_names", ()) or ())
        if cfg.hand_joints is not None:
            missing = [j for j in cfg.hand_joints if j not in names]
            if missing:
                raise ValueError(f"hand_joints {missing} are not joints of the robot")
            hidx = [names.index(j) for j in cfg.hand_joints]
        elif isinstance(getattr(robot, "hand_joints", None), slice):
            hidx = list(range(len(names)))[robot.hand_joints]
        else:
            arm = set(self._arm_idx.tolist())
            hidx = [i for i in range(len(names)) if i not in arm]
        self._hand_idx = np.asarray(hidx, dtype=np.intp)
        lim = None
        try:
            lim = np.asarray(robot.joint_limits, dtype=np.float64) if robot is not None else None
        except (NotImplementedError, AttributeError):
            lim = None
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
        self._q_contact: FloatArray | None = None
        self._hold_cmd: FloatArray | None = None
        self._forces: Any = None
        self._gfo: Any = None
        self._contact_source = ""
        self._lift_target: FloatArray | None = None
        self._held_for = 0.0
        self._events: list[str] = []
        self._force_statuses: dict[str, int] = {}

    # ------------------------------------------------------------------ helpers

    def _decision(self, events: Sequence[Event], labels: list[str]) -> bool:
        return any(
            isinstance(e, DecisionEvent)
            and e.label in labels
            and e.confidence >= self.config.min_confidence
            for e in events
        )

    def _goto(self, phase: str, t: float) -> None:
        self._events.append(f"{t:.3f}s {self.phase}->{phase}")
        self.recorder.text("log", f"{self.phase} -> {phase} at t={t:.3f} s")
        self.phase = phase
        self._phase_t = t

    def _target(self, tick: Tick, chi: FloatArray) -> FloatArray:
        cfg = self.config
        seen = self._perceived(tick)
        if seen is not None:
            return seen
        if cfg.target is not None:
            return np.asarray(cfg.target, dtype=np.float64)
        return chi

    def _finger_touching(self, tick: Tick) -> int:
        if tick.state is None:
            return 0
        return sum(1 for v in tick.state.contacts.values() if v > 0)

    def _measured_grasp(self, q: FloatArray) -> tuple[Any, FloatArray] | None:
        """The force problem from the robot's contacts with the object, or None.

        Contact points and inward normals come from PyBullet (world frame) and are expressed
        in the object's frame; the hand Jacobian at each contact is the robot's point
        Jacobian, rotated into the contact frame: ``J_i = R_i^T R_obj^T R_base J_base``.
        """
        from sparsectl.geometry import quat_to_matrix
        from sparsectl.plugins.grasp.optim.grasp_force import (
            GraspForceProblem,
            contact_frames,
            contact_jacobian,
        )

        robot, label = self._robot, self.config.object_name
        needed = ("contacts", "jacobian", "link_pose", "base_pose")
        if label is None or not all(callable(getattr(robot, a, None)) for a in needed):
            return None
        scene = getattr(robot, "scene", None)
        if scene is None or not callable(getattr(scene, "pose", None)):
            return None
        contacts = [c for c in robot.contacts() if c.get("other") == label]
        if len(contacts) < 2:
            return None
        opos, oquat = scene.pose(label)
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
        rated = getattr(robot, "torque_limits", None)
        if rated is not None:
            rated = np.asarray(rated, dtype=np.float64)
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

    def _seed_grasp(self) -> tuple[Any, FloatArray]:
        """The seed's three-finger grasp with a lever-arm hand Jacobian (normal force only)."""
        from sparsectl.plugins.grasp.optim.grasp_force import (
            BIONIC_ARM_REFERENCE_GRASP,
            GraspForceProblem,
        )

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

    def _hold_targets(self, q: FloatArray) -> FloatArray:
        """Finger targets that press with the optimised forces (stiffness model)."""
        from sparsectl.plugins.grasp.optim.grasp_force import gravity_wrench

        measured = self._measured_grasp(q)
        if measured is not None:
            self._gfo, down = measured
            self._contact_source = "robot contacts"
        else:
            self._gfo, down = self._seed_grasp()
            self._contact_source = "seed grasp model"
        cfg = self.config
        res = self._gfo.solve(gravity_wrench(cfg.mass * cfg.force_margin, down))
        self._forces = res
        self._log_forces(res)
        qc = self._q_contact if self._q_contact is not None else q[self._hand_idx]
        if not res.ok or res.torques is None:
            self.recorder.text("log", f"grasp force optimisation {res.status}", level="WARN")
            # no usable forces: keep squeezing toward the closed posture
            return np.asarray(self._close, dtype=np.float64)
        qt = qc + res.torques / cfg.finger_stiffness
        if self._hand_lim is not None:
            qt = np.clip(qt, self._hand_lim[:, 0], self._hand_lim[:, 1])
        return np.asarray(qt, dtype=np.float64)

    def _update_forces(self, q: FloatArray) -> None:
        """Re-solve on the contacts as they are now; press with the forces when feasible.

        When the problem is infeasible the command stays (the last feasible forces, or the
        fully closed posture), so a grasp is never loosened on a bad contact snapshot.
        """
        from sparsectl.plugins.grasp.optim.grasp_force import gravity_wrench

        measured = self._measured_grasp(q)
        if measured is None:
            return
        prob, down = measured
        cfg = self.config
        res = prob.solve(gravity_wrench(cfg.mass * cfg.force_margin, down))
        self._force_statuses[res.status] = self._force_statuses.get(res.status, 0) + 1
        self._gfo, self._forces, self._contact_source = prob, res, "robot contacts"
        if res.ok:
            self._last_feasible = res
        self._log_forces(res)
        if res.ok and res.torques is not None and self._q_contact is not None:
            qt = self._q_contact + res.torques / cfg.finger_stiffness
            if self._hand_lim is not None:
                qt = np.clip(qt, self._hand_lim[:, 0], self._hand_lim[:, 1])
            self._hold_cmd = qt

    def _log_forces(self, res: Any) -> None:
        rec = self.recorder
        if not rec.enabled:
            return
        import rerun as rr

        rec.scalar("force/solve_time_us", res.solve_time * 1e6)
        rec.text("force/status", f"{res.status} ({self._contact_source})")
        pose = getattr(self, "_object_pose", None)
        if self._contact_source == "robot contacts" and pose is not None:
            # the contacts are in the object's frame: place that frame in the world
            rec.log(
                "force",
                rr.Transform3D(translation=pose[0], rotation=rr.Quaternion(xyzw=pose[1])),
            )
        rec.log("force/cones", rr.LineStrips3D(friction_cone_strips(self._gfo, 0.03)))
        if not res.ok:
            rec.log("force/contacts", rr.Clear(recursive=False))
            return
        pts = self._gfo.points
        scale = 0.01  # 1 cm per newton
        rec.log(
            "force/contacts",
            rr.Arrows3D(origins=pts, vectors=res.forces_object * scale, colors=[[255, 200, 0]]),
        )
        for i, f in enumerate(res.forces_local):
            rec.scalar(f"force/contact{i}/normal", float(f[2]))
            rec.scalar(f"force/contact{i}/tangential", float(np.hypot(f[0], f[1])))

    # ------------------------------------------------------------------ the policy

    def step(self, tick: Tick) -> RobotCommand | None:
        if tick.state is None:
            return None
        if not hasattr(self, "_hand_idx"):
            self._setup_arm()
            self._setup_hand()
        cfg = self.config
        q = np.asarray(tick.state.q, dtype=np.float64)
        if not np.all(np.isfinite(q)):
            self._bad_state()
            return None
        chi = self._fk(q)
        dt = tick.dt if tick.dt > 0 else 0.05
        if self.phase in ("reach", "ready"):
            target = self._target(tick, chi)
            qt, chi, _ = self._arm_step(tick, target, use_axis="reach" in cfg.axis_phases)
            err = float(np.linalg.norm(target - chi))
            if self.phase == "reach" and err <= cfg.reach_tolerance:
                self._goto("ready", tick.t)
            if self.phase == "ready" and (
                cfg.auto_grasp or self._decision(tick.events, cfg.grasp_labels)
            ):
                self._goto("close", tick.t)
            return self._command(qt)
        if self.phase == "close":
            # the arm keeps its last command; the fingers' targets ramp toward closed
            qt = self._last_command(q)
            if cfg.preshape is not None and tick.t - self._phase_t < cfg.preshape_time:
                qt[self._hand_idx] = np.asarray(cfg.preshape, dtype=np.float64)
                if self._hand_lim is not None:
                    qt[self._hand_idx] = np.clip(qt[self._hand_idx], *self._hand_lim.T)
                return self._command(qt)
            qh = qt[self._hand_idx]
            step = np.clip(self._close - qh, -cfg.close_speed * dt, cfg.close_speed * dt)
            qt[self._hand_idx] = qh + step
            touching = self._finger_touching(tick)
            # closed: targets reached and the fingers have stopped (blocked or arrived)
            commanded = bool(np.all(np.abs(self._close - qt[self._hand_idx]) < 1e-9))
            qd = np.asarray(tick.state.qd, dtype=np.float64)[self._hand_idx]
            settled = commanded and float(np.max(np.abs(qd), initial=0.0)) < 0.05
            # go on once the fingers have stopped (on the object, or fully closed), so that
            # the lift does not start with a finger still on its way
            if settled or tick.t - self._phase_t >= cfg.close_timeout:
                self._touching = touching
                if touching < cfg.contacts_needed:
                    self.recorder.text(
                        "log",
                        f"only {touching} fingers touch (wanted {cfg.contacts_needed})",
                        level="WARN",
                    )
                self._q_contact = q[self._hand_idx].copy()
                self._hold_cmd = self._hold_targets(q)
                self._lift_target = chi + np.array([0.0, 0.0, cfg.lift_height])
                # lift with the palm axis held as grasped (correcting it now would turn the
                # object in the hand)
                self._axis_hold = self._axis_now(q)
                if cfg.object_name and callable(getattr(self._robot, "monitor_grasp", None)):
                    if getattr(self._robot, "grasp", None) is None:
                        self._robot.monitor_grasp(cfg.object_name)
                self._goto("lift", tick.t)
                qt[self._hand_idx] = self._hold_cmd
            return self._command(qt)
        if self.phase in ("lift", "hold"):
            assert self._hold_cmd is not None and self._lift_target is not None
            self._ticks_holding = getattr(self, "_ticks_holding", 0) + 1
            every = cfg.force_update_every
            if every and self._ticks_holding % every == 0:
                self._update_forces(q)
            qt, chi, _ = self._arm_step(tick, self._lift_target, use_axis="lift" in cfg.axis_phases)
            qt[self._hand_idx] = self._hold_cmd
            lifted = float(np.linalg.norm(self._lift_target - chi)) <= cfg.reach_tolerance
            # an unreachable lift target must not stall the grasp: hold where the arm got to
            if self.phase == "lift" and (lifted or tick.t - self._phase_t >= cfg.close_timeout):
                self._goto("hold", tick.t)
            if self.phase == "hold":
                self._held_for = tick.t - self._phase_t
                if self._held_for >= cfg.hold_time:
                    self._goto("done", tick.t)
            if self._decision(tick.events, cfg.release_labels):
                self._goto("done", tick.t)
            return self._command(qt)
        return None

    def done(self) -> bool:
        return getattr(self, "phase", "") == "done"

    def summary(self) -> str | None:
        if not hasattr(self, "_hand_idx"):
            return None
        m = self.metrics()
        parts = [f"hybrid-motion-force: phase {m['phase']}, held {m['held_s']:.2f} s"]
        if "force_status" in m:
            parts.append(f"forces {m['force_status']} ({m['force_contacts_from']})")
        outcome = m.get("grasp_outcome")
        if outcome is not None:
            parts.append(f"object held: {outcome.get('success')}")
        return ", ".join(parts)

    def metrics(self) -> dict[str, Any]:
        if not hasattr(self, "_hand_idx"):
            return {}
        out = self._arm_metrics()
        out.update(
            phase=self.phase, transitions=list(self._events), held_s=round(self._held_for, 4)
        )
        if getattr(self, "_touching", None) is not None:
            out["fingers_touching_at_close"] = int(self._touching)
        if self._force_statuses:
            out["force_status_updates"] = dict(self._force_statuses)
        last_ok = getattr(self, "_last_feasible", None)
        if last_ok is not None:
            out["last_feasible_contact_forces_N"] = np.round(last_ok.forces_local, 5).tolist()
        r = self._forces
        if r is not None:
            out["force_status"] = r.status
            out["force_contacts_from"] = self._contact_source
            out["force_solve_us"] = round(r.solve_time * 1e6, 2)
            if r.ok:
                out["contact_forces_N"] = np.round(r.forces_local, 5).tolist()
        grasp = getattr(self._robot, "grasp", None)
        if grasp is not None and callable(getattr(grasp, "metrics", None)):
            out["grasp_outcome"] = grasp.metrics()
        return out


def friction_cone_strips(problem: Any, height: float, segments: int = 16) -> list[FloatArray]:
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
