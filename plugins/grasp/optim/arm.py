"""The arm motion shared by the motion-QP planners (seed 003, eqs. 4-13).

:class:`ArmConfig` holds the fields of every planner that moves the arm with the joint-limited
motion QP; :class:`ArmMotion` is that machinery for one run: which joints are the arm's, whose
kinematics (the robot's, or the seed's closed-form arm of :mod:`.kinematics` when the config
says ``kinematics: built-in``), one QP per control period toward a Cartesian target, the last
command sent, and the QP's statistics for ``metrics.json``.

The robot's kinematics (:class:`~sparsectl.capabilities.Kinematic`) are declared through
:func:`arm_capabilities` and checked at validation, so they are called without probing. A few
members are optional (a robot may or may not name its hand or its arm's joints); each is one
documented protocol below.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal, Protocol, cast, runtime_checkable

import numpy as np
import numpy.typing as npt
from pydantic import Field, field_validator

from sparsectl.capabilities import ArmAndHand, Kinematic
from sparsectl.geometry import tangent_basis
from sparsectl.plugin import PluginConfig, Robot, Tick
from sparsectl.plugins.grasp.optim.kinematics import bionic_arm_fk, bionic_arm_jacobian
from sparsectl.plugins.grasp.optim.motion_qp import MotionQP, MotionStep
from sparsectl.types import FloatArray, RobotCommand, RobotState

if TYPE_CHECKING:
    from sparsectl.recording import Recorder

__all__ = ["ArmConfig", "ArmMotion", "HandFrame", "IntArray", "arm_capabilities"]

IntArray = npt.NDArray[np.intp]

_SEED_LIMITS_DEG = [[-150.0, 150.0], [-90.0, 90.0], [-90.0, 90.0], [-120.0, 120.0], [-150.0, 150.0]]


class ArmConfig(PluginConfig):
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


def arm_capabilities(config: ArmConfig) -> tuple[str, ...]:
    """The robot's kinematics, unless the config asks for the built-in model."""
    return () if config.kinematics == "built-in" else ("kinematics",)


@runtime_checkable
class HandFrame(Protocol):
    """A robot that names its hand's frame: the default end effector when ``ee_link`` is not
    set. It is :class:`~sparsectl.capabilities.ArmAndHand`'s ``hand_link`` alone, which every
    PyBullet robot has; the planners do not require the rest of ArmAndHand."""

    hand_link: str


def _reported_limits(robot: Robot[Any] | None) -> FloatArray | None:
    """The robot's (n, 2) joint limits, or None for a robot that cannot say (its
    ``joint_limits`` raises NotImplementedError): then the seed's limits bound the arm."""
    if robot is None:
        return None
    try:
        return np.asarray(robot.joint_limits, dtype=np.float64)
    except NotImplementedError:
        return None


class ArmMotion:
    """The motion QP over a robot's arm joints and the state of one run.

    Parameters
    ----------
    config : the planner's config.
    robot : the robot in the context (None: only with ``kinematics: built-in``).
    recorder : where the planner logs.

    Raises ValueError for a config that does not fit the robot (unknown joints, a missing end
    effector, the wrong number of weights).
    """

    def __init__(self, config: ArmConfig, robot: Robot[Any] | None, recorder: Recorder) -> None:
        self.config = config
        self.recorder = recorder
        cfg = config
        names: tuple[str, ...] = () if robot is None else tuple(robot.joint_names)
        self.joint_names = names
        limits = _reported_limits(robot)
        self.joint_limits = limits
        """The robot's joint limits as it reports them (None: it has none)."""
        link = cfg.ee_link or (robot.hand_link if isinstance(robot, HandFrame) else "") or None
        self.ee_link = link
        # the built-in model only where the config asks for it (validation checked the robot's
        # kinematics otherwise); a robot without a hand_link needs ee_link
        self.own_kinematics = cfg.kinematics == "built-in"
        self._kin: Kinematic | None = None if self.own_kinematics else cast(Kinematic, robot)
        if not self.own_kinematics and not link:
            raise ValueError(
                "the robot has no hand_link: set ee_link to the end-effector link (or "
                "kinematics: built-in)"
            )
        if cfg.arm_joints is not None:
            missing = [j for j in cfg.arm_joints if j not in names]
            if missing:
                raise ValueError(
                    f"arm_joints {missing} are not joints of the robot ({', '.join(names)})"
                )
            idx = [names.index(j) for j in cfg.arm_joints]
        elif (
            not self.own_kinematics
            and isinstance(robot, ArmAndHand)
            and isinstance(robot.arm_joints, slice)
        ):
            idx = list(range(len(names)))[robot.arm_joints]  # the robot says which are its arm
        else:
            idx = list(range(cfg.n_arm))
        self.arm_idx: IntArray = np.asarray(idx, dtype=np.intp)
        n = len(idx)
        if self.own_kinematics and n not in (4, 5):
            raise ValueError(f"the built-in arm kinematics has 4 or 5 joints, got {n}")
        if n < 1:
            raise ValueError("the motion QP planners need at least one arm joint")
        if limits is not None and limits.shape[0] > max(idx):
            qlim = limits[self.arm_idx]
        else:
            qlim = np.deg2rad(np.asarray(_SEED_LIMITS_DEG[:n]))
        vmax = cfg.max_joint_speed
        if cfg.joint_weights is not None and len(cfg.joint_weights) != n:
            raise ValueError(
                f"joint_weights has {len(cfg.joint_weights)} values for {n} arm joints"
            )
        if cfg.palm_axis is not None and self.own_kinematics:
            raise ValueError(
                "palm_axis needs a robot with its own kinematics (forward_kinematics, jacobian)"
            )
        self.axis_task = cfg.palm_axis is not None
        self._all_lim = limits if limits is not None and limits.shape == (len(names), 2) else None
        self._q_limits = qlim
        self._qd_limits = np.tile([-vmax, vmax], (n, 1))
        self._qp: MotionQP | None = None
        self._base: tuple[FloatArray, FloatArray] | None = None
        self._q0: FloatArray | None = None
        self._cmd: FloatArray | None = None
        self.axis_hold: FloatArray | None = None
        """World direction the palm axis keeps instead of ``palm_axis_world`` (None: that)."""
        self.last_seen: FloatArray | None = None
        """The latest perceived target (perception may report slower than the loop runs)."""
        self.statuses: dict[str, int] = {}
        self.solve_times: list[float] = []
        self.errors: list[float] = []
        self.axis_error: float | None = None

    # ------------------------------------------------------------------ kinematics

    def _ensure_qp(self, dt: float, m: int) -> MotionQP:
        if self._qp is None or abs(self._qp.dt - dt) > 1e-12 or self._qp.m != m:
            w = self.config.joint_weights
            self._qp = MotionQP(
                q_limits=self._q_limits,
                qd_limits=self._qd_limits,
                dt=dt,
                m=m,
                drift_gain=self.config.drift_gain,
                solver=self.config.solver,
                weights=None if w is None else np.asarray(w, dtype=np.float64),
            )
        return self._qp

    def _robot_kinematics(self) -> tuple[Kinematic, str]:
        """The robot's kinematics and end-effector link (only without the built-in model)."""
        assert self._kin is not None and self.ee_link is not None
        return self._kin, self.ee_link

    def base_frame(self) -> tuple[FloatArray, FloatArray]:
        """World position and rotation of the arm's base (read once: the base is fixed)."""
        if self._base is None:
            if self._kin is None:
                self._base = (np.asarray(self.config.base_position, dtype=np.float64), np.eye(3))
            else:
                pos, rot = self._kin.base_pose()
                self._base = (np.asarray(pos, dtype=np.float64), np.asarray(rot, dtype=np.float64))
        return self._base

    def fk(self, q: FloatArray) -> FloatArray:
        """End-effector world position for the full joint vector q."""
        pos, rot = self.base_frame()
        if self._kin is None:
            local = bionic_arm_fk(q[self.arm_idx], self.config.link_lengths)
        else:
            kin, link = self._robot_kinematics()
            local = np.asarray(kin.forward_kinematics(link, q))[:3, 3]
        return np.asarray(rot @ local + pos, dtype=np.float64)

    def _jac(self, q: FloatArray) -> FloatArray:
        """World-frame position Jacobian (3, n_arm) of the end effector over the arm joints."""
        _, rot = self.base_frame()
        if self._kin is None:
            J = bionic_arm_jacobian(q[self.arm_idx], self.config.link_lengths)
        else:
            kin, link = self._robot_kinematics()
            J = np.asarray(kin.jacobian(link, q))[:3, self.arm_idx]
        return np.asarray(rot @ J, dtype=np.float64)

    def _axis_world(self, q: FloatArray) -> FloatArray:
        """The end-effector axis ``palm_axis`` in the world frame at q."""
        _, rot = self.base_frame()
        kin, link = self._robot_kinematics()
        T = np.asarray(kin.forward_kinematics(link, q))
        a_loc = np.asarray(self.config.palm_axis, dtype=np.float64)
        return np.asarray(rot @ T[:3, :3] @ (a_loc / np.linalg.norm(a_loc)), dtype=np.float64)

    def _axis_rows(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Two task rows turning the end-effector axis a toward a_d (world frame).

        With a = R a_local, a_dot = omega x a: only the angular velocity perpendicular to a
        turns it. The rows are ``B J_w`` with B the two unit vectors perpendicular to a, the
        desired rate ``B (k a x a_d)`` (the rotation taking a to a_d, scaled by the gain).
        """
        _, rot = self.base_frame()
        kin, link = self._robot_kinematics()
        a = self._axis_world(q)
        held = self.axis_hold
        ad = np.asarray(self.config.palm_axis_world if held is None else held, dtype=np.float64)
        ad = ad / np.linalg.norm(ad)
        # any basis of the plane perpendicular to a serves; the continuous one keeps the
        # QP's rows from flipping when a crosses a coordinate tie
        B = np.vstack(tangent_basis(a))
        Jw = rot @ np.asarray(kin.jacobian(link, q))[3:6, self.arm_idx]
        w_d = self.config.orientation_gain * np.cross(a, ad)
        self.axis_error = float(np.arccos(np.clip(a @ ad, -1.0, 1.0)))
        return B @ Jw, B @ w_d

    def axis_now(self, q: FloatArray) -> FloatArray | None:
        """The end-effector axis ``palm_axis`` in the world frame now (None: no axis task)."""
        return self._axis_world(q) if self.axis_task else None

    # ------------------------------------------------------------------ one period

    def step(
        self,
        tick: Tick,
        target: FloatArray,
        v_ff: FloatArray | None = None,
        use_axis: bool = True,
    ) -> tuple[FloatArray, FloatArray]:
        """One motion-QP period toward ``target``: new full joint targets and the EE position.

        ``use_axis``: add the palm-axis rows when configured (the hybrid planner chooses per
        phase).
        """
        assert tick.state is not None
        cfg = self.config
        q = np.asarray(tick.state.q, dtype=np.float64)
        qa = q[self.arm_idx]
        if self._q0 is None:
            self._q0 = qa.copy()
        dt = tick.dt if tick.dt > 0 else 0.05
        axis = self.axis_task and use_axis
        qp = self._ensure_qp(dt, 5 if axis else 3)
        chi = self.fk(q)
        v = cfg.position_gain * (target - chi)
        if v_ff is not None:
            v = v + v_ff
        sp = float(np.linalg.norm(v))
        if sp > cfg.max_task_speed:
            v = v * (cfg.max_task_speed / sp)
        J = self._jac(q)
        if axis:
            Ja, va = self._axis_rows(q)
            J, v = np.vstack([J, Ja]), np.concatenate([v, va])
        s = qp.step(qa, J, v, self._q0)
        self.statuses[s.status] = self.statuses.get(s.status, 0) + 1
        self.solve_times.append(s.solve_time)
        self.errors.append(float(np.linalg.norm(target - chi)))
        qt = self.last_command(q)
        qt[self.arm_idx] = qa + s.qdot * dt
        self._log(chi, target, s)
        return qt, chi

    def last_command(self, q: FloatArray) -> FloatArray:
        """The last full command sent (a copy), or the clipped measured state before any.

        Joints a phase does not move keep their *commanded* positions: commanding the
        measured ones each tick would let weak joints (fingers at 0.13 N m) sag under gravity
        a little more every tick.
        """
        last = self._cmd
        if last is None or last.shape != q.shape:
            last = q.copy()
            if self._all_lim is not None:
                # measured positions sit a hair outside the limits at times: never command that
                last = np.clip(last, self._all_lim[:, 0], self._all_lim[:, 1])
        return np.array(last, dtype=np.float64, copy=True)

    def command(self, qt: FloatArray) -> RobotCommand:
        """Remember and send a full joint-target command."""
        self._cmd = np.array(qt, dtype=np.float64, copy=True)
        return RobotCommand(joint_targets=qt)

    def perceived(self, tick: Tick, name: str | None) -> FloatArray | None:
        """The latest position of the object ``name`` from perception plus ``perceived_offset``
        (kept between estimates, which may come slower than the control loop)."""
        if name is None:
            return None
        for est in tick.estimates:
            if est.name == name and np.all(np.isfinite(est.pose.position)):
                self.last_seen = np.asarray(est.pose.position, dtype=np.float64) + np.asarray(
                    self.config.perceived_offset, dtype=np.float64
                )
        return self.last_seen

    def measured_q(self, state: RobotState) -> FloatArray | None:
        """The state's joint positions, or None for a non-finite state: then nothing is sent
        (the robot keeps its last command), and the hold is counted and logged."""
        q = np.asarray(state.q, dtype=np.float64)
        if np.all(np.isfinite(q)):
            return q
        self.statuses["hold"] = self.statuses.get("hold", 0) + 1
        self.recorder.text(
            "motion_qp/log", "non-finite joint state: keeping the last command", "WARN"
        )
        return None

    # ------------------------------------------------------------------ reporting

    def _log(self, chi: FloatArray, target: FloatArray, s: MotionStep) -> None:
        rec = self.recorder
        if not rec.enabled:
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

    def metrics(self) -> dict[str, Any]:
        """The QP's step statuses, median solve time, final tracking and axis errors."""
        out: dict[str, Any] = {"motion_qp_status": dict(self.statuses)}
        if self.solve_times:
            out["motion_qp_median_us"] = round(float(np.median(self.solve_times)) * 1e6, 2)
            out["final_ee_error_m"] = round(float(self.errors[-1]), 6)
        if self.axis_error is not None:
            out["final_axis_error_rad"] = round(float(self.axis_error), 6)
        return out
