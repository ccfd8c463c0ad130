"""The PyBullet side shared by every robot of ``sparsectl.robots``.

:class:`BulletRobot` loads a generated URDF (see :mod:`.urdf`) into its own PyBullet client
(DIRECT by default, the GUI when ``gui: true``), builds the scene, and gives the common API:
joint positions/velocities, clipped joint targets with PyBullet's PD motor (an implicit PD law,
``positionGain``/``velocityGain``, capped at each joint's torque limit), couplings enforced by a
follower servo, forward kinematics and Jacobians (numpy, :mod:`.kinematics`). What it touches
(contacts per link or finger, the grasp outcome) is :mod:`.contacts`; its Rerun drawing (links,
joints, targets and contacts) is :mod:`.drawing`.

Subclasses provide :meth:`BulletRobot.build_model` and may override :meth:`BulletRobot._base_pose`,
:meth:`BulletRobot._on_apply` (wrist/gripper commands) and :meth:`BulletRobot._before_substep`.
"""

from __future__ import annotations

import abc
import math
import os
import shutil
import sys
import tempfile
from functools import cached_property
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import Field

from sparsectl.geometry import quat_to_matrix
from sparsectl.plugin import PluginConfig, Robot
from sparsectl.plugins.robots.bullet.contacts import BodyContacts, ContactMeter, GraspWatch
from sparsectl.plugins.robots.bullet.drawing import RobotDrawing
from sparsectl.plugins.robots.bullet.kinematics import Kinematics
from sparsectl.plugins.robots.bullet.scene import GraspMonitor, Scene, SceneConfig
from sparsectl.plugins.robots.bullet.urdf import Model
from sparsectl.types import Pose, RobotCommand, RobotState

__all__ = ["BulletRobotConfig", "BulletRobot"]


class BulletRobotConfig(PluginConfig):
    """Fields every PyBullet robot has (subclasses add theirs and narrow ``type``)."""

    gui: bool = Field(False, description="Open the PyBullet GUI instead of headless DIRECT mode.")
    time_step: float = Field(1 / 240, gt=0, le=0.02, description="Physics time step (s).")
    gravity: float = Field(9.81, ge=0, description="Gravity magnitude (m/s^2), along -z.")
    position_gain: float = Field(
        0.3, gt=0, le=2.0, description="PyBullet motor position gain (the PD law's Kp term)."
    )
    velocity_gain: float = Field(
        1.0, gt=0, le=2.0, description="PyBullet motor velocity gain (the PD law's Kd term)."
    )
    friction: float = Field(1.0, ge=0, le=3, description="Lateral friction of the robot's links.")
    spinning_friction: float = Field(
        0.02,
        ge=0,
        le=1,
        description="Torsional (spinning) friction of the robot's links: soft fingertips resist "
        "an object turning about the contact normal, which keeps two-finger pinches stable.",
    )
    solver_iterations: int = Field(
        100,
        ge=5,
        le=500,
        description="Constraint solver iterations per physics step (contacts, motors, limits); "
        "50 runs the hand scene 1.5x faster but makes fingertip pinches less reliable.",
    )
    scene: SceneConfig = Field(default_factory=SceneConfig, description="Table and objects.")
    monitor: str | None = Field(
        None, description="Scene object whose grasp outcome is tracked in the metrics."
    )
    initial_joints: dict[str, float] = Field(
        default_factory=dict,
        description="Joint positions after reset by name (rad or m); unnamed joints start at 0 "
        "clipped to their limits.",
    )
    record_every: int = Field(
        1, ge=1, description="Log the robot to Rerun every this many step() calls."
    )


BulletConfigT = TypeVar("BulletConfigT", bound="BulletRobotConfig")


class BulletRobot(Robot[BulletConfigT]):
    """Base of the PyBullet robots: see the module docstring.

    Subclasses set ``hand_link`` (the frame a grasp monitor measures slip against) and
    ``finger_groups`` (finger name -> link-name prefix, for contacts per finger), and implement
    :meth:`build_model`.
    """

    @classmethod
    def views(cls, config: Any) -> list[Any]:
        """Geometry, contacts and scene objects in the framed Scene; joints (rad); contact
        force (N)."""
        from sparsectl.blueprint import scene, series

        return [
            scene("**", "/scene/**", frame=("**", "/scene/**")),
            series("Joint angles", "joints/**", unit="rad"),
            series("Contact force", "contact_force", unit="N"),
        ]

    hand_link: str = ""
    coupled_by: Literal["servo", "gear"] = "servo"
    """How the model's couplings are enforced: ``servo``, a position servo on each follower
    aimed at ratio x its leader's angle and velocity before every physics step, with the
    follower's own torque limit; ``gear``, a PyBullet ``JOINT_GEAR`` constraint between leader
    and follower with position correction (``erp`` 1), so that the leader's motor drives both
    joints through the coupling as a linkage does, within its one torque limit."""
    scene: Scene
    """The table and objects (built in ``open()``)."""
    finger_groups: dict[str, tuple[str, ...]] = {}
    fixed_base: bool = True

    # The run's counters, zero before the first open() so that metrics() always answers; reset()
    # sets the instance's own.
    _t: float = 0.0
    _steps: int = 0
    _ticks: int = 0
    _commands: int = 0
    _clipped: int = 0
    _sim: Any = None
    _tmp: Path | None = None
    _monitor: GraspWatch | None = None
    _meter: ContactMeter | None = None

    # Per loaded body (set by reset()): PyBullet ids, the PD and servo arrays, the collaborators.
    _body: int
    _targets: np.ndarray
    _efforts: np.ndarray
    _vmax: np.ndarray
    _follow: list[tuple[int, int, float, float]]
    _servo_plan: tuple[list[int], list[int], list[float], list[float], list[float]]
    _act_ids: list[int]
    _mov_ids: list[int]
    _link_ids: dict[str, int]
    _link_names: dict[int, str]
    _base_local: np.ndarray | None
    _contacts: BodyContacts
    drawing: RobotDrawing | None = None
    """The Rerun drawing of the loaded body (None when the run records nothing)."""

    # ------------------------------------------------------------------ description

    @abc.abstractmethod
    def build_model(self) -> Model:
        """The robot's description (from the config); no I/O."""

    @cached_property
    def model(self) -> Model:
        return self.build_model()

    @cached_property
    def kinematics(self) -> Kinematics:
        """The numpy kinematics of the model (no physics needed)."""
        return Kinematics(self.model)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.kinematics.joint_names

    @property
    def joint_limits(self) -> np.ndarray:
        return self.kinematics.limits.copy()

    def urdf(self) -> str:
        """The generated URDF text."""
        return self.model.to_urdf()

    def _base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Initial world position and quaternion of the root link."""
        return np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])

    def initial_q(self) -> np.ndarray:
        """Joint positions after reset: ``initial_joints`` from the config, else 0, clipped."""
        q = np.zeros(self.kinematics.n)
        for name, value in self.config.initial_joints.items():
            if name not in self.joint_names:
                raise ValueError(
                    f"{self.name()}: initial_joints names unknown joint {name!r} "
                    f"(joints: {', '.join(self.joint_names)})"
                )
            q[self.joint_names.index(name)] = value
        return self.kinematics.clip(q)

    # ------------------------------------------------------------------ lifecycle

    def open(self) -> Any:
        super().open()
        from sparsectl.plugins.robots.bullet.client import connect

        cfg = self.config
        if cfg.gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            # PyBullet's GUI would abort the process without an X display; say so instead
            from sparsectl.errors import UserError

            raise UserError(
                f"{self.name()}: gui: true needs an X display (DISPLAY is unset); "
                "run headless or under Xvfb"
            )
        self._sim = connect(gui=cfg.gui)
        self._tmp = Path(tempfile.mkdtemp(prefix="sparsectl-robot-"))
        self._urdf_path = self._tmp / f"{self.model.name}.urdf"
        self._urdf_path.write_text(self.urdf(), encoding="utf-8")
        self.reset()
        return self

    @property
    def sim(self) -> Any:
        """The PyBullet client (``pybullet_utils.bullet_client.BulletClient``); open() first."""
        if self._sim is None:
            raise RuntimeError(f"{type(self).__name__} is not open: call open() first")
        return self._sim

    @property
    def client_id(self) -> int:
        """PyBullet physics client id (for ``pybullet.isConnected``, cameras)."""
        return int(self.sim._client)

    @property
    def body(self) -> int:
        """The robot's PyBullet body id."""
        return int(self._body)

    def close(self) -> None:
        sim, self._sim = self._sim, None
        if sim is not None:
            try:
                if sim.isConnected():
                    sim.disconnect()
            finally:
                sim._client = -1  # the BulletClient destructor must not disconnect again
        tmp, self._tmp = self._tmp, None
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)

    def reset(self, seed: int | None = None) -> None:
        """Rebuild the world: robot at its initial pose and joint positions, a fresh scene.

        ``seed`` reseeds the scene's random placement; None uses the plugin's generator.
        """
        cfg = self.config
        sim = self.sim
        gui = bool(cfg.gui)
        if gui:  # the GUI redraws after every body created: build the world unseen
            sim.configureDebugVisualizer(sim.COV_ENABLE_RENDERING, 0)
        sim.resetSimulation()
        sim.setGravity(0, 0, -cfg.gravity)
        sim.setPhysicsEngineParameter(
            fixedTimeStep=cfg.time_step, numSolverIterations=cfg.solver_iterations
        )
        rng = np.random.default_rng(seed) if seed is not None else self.rng
        self.scene = Scene(sim, cfg.scene).build(rng)
        pos, orn = self._base_pose()
        self._body = sim.loadURDF(
            str(self._urdf_path),
            pos.tolist(),
            orn.tolist(),
            useFixedBase=self.fixed_base,
            flags=sim.URDF_USE_INERTIA_FROM_FILE,
        )
        names = {
            sim.getJointInfo(self._body, j)[1].decode(): j
            for j in range(sim.getNumJoints(self._body))
        }
        self._link_ids = {
            sim.getJointInfo(self._body, j)[12].decode(): j
            for j in range(sim.getNumJoints(self._body))
        }
        self._link_ids[self.model.root] = -1
        self._base_local = None
        self._link_names = {v: k for k, v in self._link_ids.items()}
        self._contacts = BodyContacts(
            self.client_id, self._body, self._link_names, self.scene, self.finger_groups
        )
        self._meter = ContactMeter(
            self.client_id,
            self._body,
            self.contact_limit(),
            cfg.time_step,
            {self._link_ids[n]: f for n, f in self.link_contact_limits().items()},
            self._link_names,
        )
        self._act_ids = [names[n] for n in self.joint_names]
        self._mov_ids = [names[n] for n in self.kinematics.movable_names]
        kin = self.kinematics
        q0 = self.initial_q()
        for jid, qv in zip(self._mov_ids, kin.full_q(q0), strict=False):
            sim.resetJointState(self._body, jid, float(qv))
        # PyBullet puts a velocity motor on every joint; passive joints must be free
        for joint in self.model.movable_joints:
            if not joint.actuated:
                sim.setJointMotorControl2(
                    self._body, names[joint.name], sim.VELOCITY_CONTROL, force=0
                )
        # Couplings (see ``coupled_by``): a follower servo before every physics step, or gear
        # constraints. (A gear constraint without position correction drifted 0.1-1.3 deg
        # under gravity; with erp 1 and link inertias above the floor the DLR/HIT hand's holds
        # within 2 mrad, tests/robots/test_dlr_hit_hand.py.)
        follow = [
            (names[c.leader], names[c.follower], c.ratio, self.model.joint(c.follower).effort)
            for c in self.model.couplings
        ]
        if self.coupled_by == "gear":
            for leader, follower, ratio, _ in follow:
                gear = sim.createConstraint(
                    self._body, leader, self._body, follower, sim.JOINT_GEAR,
                    [0, 1, 0], [0, 0, 0], [0, 0, 0],
                )  # fmt: skip
                # PyBullet's gear keeps v_leader + gearRatio v_follower = 0
                sim.changeConstraint(gear, gearRatio=-1.0 / ratio, maxForce=1e4, erp=1.0)
            follow = []
        self._set_followers(follow)
        self._efforts = np.array([j.effort for j in self.model.actuated_joints])
        self._vmax = np.array(
            [j.velocity if j.velocity > 0 else 1e3 for j in self.model.actuated_joints]
        )
        for link_id in range(-1, sim.getNumJoints(self._body)):
            sim.changeDynamics(
                self._body,
                link_id,
                lateralFriction=cfg.friction,
                spinningFriction=cfg.spinning_friction,
            )
        self._t = 0.0
        self._steps = 0
        self._ticks = 0
        self._targets = q0.copy()
        self.set_joint_targets(q0)
        self._clipped = 0
        self._commands = 0
        self._monitor = None
        if cfg.monitor is not None:
            self.monitor_grasp(cfg.monitor)
        self._after_reset()
        if gui:
            sim.configureDebugVisualizer(sim.COV_ENABLE_RENDERING, 1)
        self.drawing = None
        if self.recorder.enabled:
            self.drawing = RobotDrawing(
                self.recorder,
                self.model,
                self.scene,
                self.client_id,
                self._body,
                self._link_ids,
                self._act_ids,
                self.base_pose,
                self.joint_names,
                self._meter.limit,
            )
            self.drawing.log_static(self._targets)

    def _after_reset(self) -> None:
        """Hook for subclasses (wrist constraints, sensors)."""

    def contact_limit(self) -> float:
        """The largest contact force (N) this robot may put on anything but itself: the limit
        its :class:`ContactMeter` counts the substeps above. Robots without a documented limit
        measure against infinity (the peak is still reported)."""
        return math.inf

    def link_contact_limits(self) -> dict[str, float]:
        """Links held to a contact-force limit (N) of their own instead of
        :meth:`contact_limit` (a finger's phalanges to what the finger is rated for)."""
        return {}

    def _set_followers(self, follow: list[tuple[int, int, float, float]]) -> None:
        """The coupled joints: (leader id, follower id, ratio, follower force) each."""
        self._follow = follow
        self._servo_plan = (
            [f[0] for f in follow],
            [f[1] for f in follow],
            [f[2] for f in follow],
            [f[3] for f in follow],
            [1.0] * len(follow),
        )

    # ------------------------------------------------------------------ state and commands

    @property
    def _pb(self) -> tuple[Any, int, int]:
        """The pybullet module, this robot's client id and body id, for the per-step calls:
        calling pybullet directly skips the BulletClient wrapper's per-access partial."""
        import pybullet

        return pybullet, int(self.sim._client), int(self._body)

    def joint_positions(self) -> np.ndarray:
        """Actuated joint positions (rad or m), in ``joint_names`` order."""
        states = self.sim.getJointStates(self.body, self._act_ids)
        return np.array([s[0] for s in states])

    def joint_velocities(self) -> np.ndarray:
        """Actuated joint velocities (rad/s or m/s)."""
        states = self.sim.getJointStates(self.body, self._act_ids)
        return np.array([s[1] for s in states])

    def all_joint_positions(self) -> dict[str, float]:
        """Positions of every movable joint, passive ones included."""
        states = self.sim.getJointStates(self.body, self._mov_ids)
        return {n: float(s[0]) for n, s in zip(self.kinematics.movable_names, states, strict=False)}

    def reset_joints(self, q: np.ndarray) -> None:
        """Teleport the actuated joints (and their followers) to ``q`` and hold them there."""
        q = self.kinematics.clip(np.asarray(q, float))
        for jid, qv in zip(self._mov_ids, self.kinematics.full_q(q), strict=True):
            self.sim.resetJointState(self.body, jid, float(qv))
        self.set_joint_targets(q)

    @property
    def targets(self) -> np.ndarray:
        """The current (clipped) joint targets."""
        return self._targets.copy()

    def set_joint_targets(self, q: np.ndarray) -> np.ndarray:
        """Command joint position targets; returns them clipped to the limits.

        Raises ValueError for a wrong shape or a non-finite value (never passed to the motors).
        A target outside the limits is clipped and counted in ``metrics()['clipped_commands']``.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.kinematics.n,):
            raise ValueError(
                f"{self.name()}: joint targets must have shape ({self.kinematics.n},), "
                f"got {q.shape}"
            )
        if not np.all(np.isfinite(q)):
            raise ValueError(f"{self.name()}: joint targets must be finite (got NaN or inf)")
        clipped = self.kinematics.clip(q)
        self._commands += 1
        if np.any(np.abs(clipped - q) > 1e-12):
            self._clipped += 1
        self._targets = clipped
        self._drive(range(len(clipped)))
        return clipped.copy()

    def _drive(self, joints: Any) -> None:
        """Send the position motors of the actuated ``joints`` (indices) their current target,
        torque limit (``_efforts``) and velocity limit (``_vmax``)."""
        cfg = self.config
        pb, cid, body = self._pb
        control, mode = pb.setJointMotorControl2, pb.POSITION_CONTROL
        kp, kd = cfg.position_gain, cfg.velocity_gain
        ids, targets = self._act_ids, self._targets
        efforts, vmax = self._efforts, self._vmax
        # one call per joint: only setJointMotorControl2 takes maxVelocity, which is how the
        # URDF's velocity limits are respected (the array call ignores them)
        for k in joints:
            control(
                body,
                ids[k],
                mode,
                targetPosition=float(targets[k]),
                targetVelocity=0.0,
                force=float(efforts[k]),
                positionGain=kp,
                velocityGain=kd,
                maxVelocity=float(vmax[k]),
                physicsClientId=cid,
            )

    def apply(self, command: RobotCommand) -> None:
        """Joint targets go to :meth:`set_joint_targets`; wrist/gripper to the subclass."""
        if command.joint_targets is not None:
            self.set_joint_targets(command.joint_targets)
        self._on_apply(command)

    def _on_apply(self, command: RobotCommand) -> None:
        if command.wrist is not None or command.gripper is not None:
            raise ValueError(f"{self.name()} takes no wrist pose or gripper command")

    def step(self, dt: float | None = None) -> None:
        """Advance by ``dt`` seconds (rounded to whole physics steps; default one step)."""
        cfg = self.config
        h = cfg.time_step
        n = 1 if dt is None else max(1, int(round(dt / h)))
        pb, cid, _ = self._pb
        step_simulation = pb.stepSimulation
        before, after = self._before_substep, self._after_substep
        meter = self._meter
        assert meter is not None  # reset() made it
        for _ in range(n):
            if self._follow:
                self._servo_followers()
            before(h)
            step_simulation(physicsClientId=cid)
            self._t += h
            self._steps += 1
            # every substep: an impact lasts a step or two, a per-tick sample would miss it
            meter.measure()
            after(h)
        # the grasp monitor samples once per step() call (a control tick): its hold time and
        # slip need no finer resolution than the commands, and it reads two poses per sample
        if self._monitor is not None:
            self._monitor.update(n * h)
        self._ticks += 1
        if self.drawing is not None and self._ticks % cfg.record_every == 0:
            self.drawing.log_dynamic(self._targets, meter.take_tick())

    def _servo_followers(self) -> None:
        pb, cid, body = self._pb
        leader_ids, follower_ids, ratios, forces, ones = self._servo_plan
        leaders = pb.getJointStates(body, leader_ids, physicsClientId=cid)
        pb.setJointMotorControlArray(
            body,
            follower_ids,
            pb.POSITION_CONTROL,
            targetPositions=[r * s[0] for r, s in zip(ratios, leaders, strict=True)],
            targetVelocities=[r * s[1] for r, s in zip(ratios, leaders, strict=True)],
            forces=forces,
            positionGains=ones,
            velocityGains=ones,
            physicsClientId=cid,
        )

    def _before_substep(self, dt: float) -> None:
        """Hook before each physics step (spring controllers)."""

    def _after_substep(self, dt: float) -> None:
        """Hook after each physics step, its contacts measured (``self._meter``): force limits."""

    @property
    def time(self) -> float:
        """Simulated time since reset (s)."""
        return float(self._t)

    def state(self) -> RobotState:
        counts = self._contacts.counts()
        pb, cid, body = self._pb
        cls = type(self)
        if (
            cls.joint_positions is BulletRobot.joint_positions
            and cls.joint_velocities is BulletRobot.joint_velocities
        ):  # one joint-state query for both
            states = pb.getJointStates(body, self._act_ids, physicsClientId=cid)
            q, qd = np.array([s[0] for s in states]), np.array([s[1] for s in states])
        else:
            q, qd = self.joint_positions(), self.joint_velocities()
        return RobotState(t=self._t, q=q, qd=qd, contacts=counts)

    # ------------------------------------------------------------------ kinematics

    def forward_kinematics(
        self, link: str, q: np.ndarray | None = None, point: np.ndarray | None = None
    ) -> np.ndarray:
        """4 x 4 frame of ``link`` (or position of ``point`` on it) in the robot's base frame.

        ``q`` defaults to the current actuated joint positions (analytic numpy kinematics).
        """
        q = self.joint_positions() if q is None else q
        return self.kinematics.forward(link, q, point)

    def jacobian(
        self, link: str, q: np.ndarray | None = None, point: np.ndarray | None = None
    ) -> np.ndarray:
        """6 x n geometric Jacobian of a point on ``link`` in the base frame (couplings in)."""
        q = self.joint_positions() if q is None else q
        return self.kinematics.jacobian(link, q, point)

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation matrix of the root link frame (from PyBullet)."""
        pb, cid, body = self._pb
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
        if self._base_local is None:  # the root's inertial frame in its link frame (fixed)
            self._base_local = np.array(pb.getDynamicsInfo(body, -1, physicsClientId=cid)[3])
        rot = quat_to_matrix(np.array(orn))
        return np.array(pos) - rot @ self._base_local, rot

    def link_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3 x 3) of a link frame, as PyBullet has it now."""
        if link not in self._link_ids:
            raise KeyError(f"{self.name()} has no link {link!r}")
        lid = self._link_ids[link]
        if lid < 0:
            return self.base_pose()
        st = self.sim.getLinkState(self.body, lid, computeForwardKinematics=True)
        return np.array(st[4]), quat_to_matrix(np.array(st[5]))

    def to_world(self, t_base: np.ndarray) -> np.ndarray:
        """A 4 x 4 transform in the base frame expressed in the world frame."""
        pos, rot = self.base_pose()
        out = np.eye(4)
        out[:3, :3] = rot @ t_base[:3, :3]
        out[:3, 3] = rot @ t_base[:3, 3] + pos
        return out

    # ------------------------------------------------------------------ contacts and grasps

    def contacts(self) -> list[dict[str, Any]]:
        """Contact points of the robot with other bodies now (see :meth:`BodyContacts.points`):
        ``link``, ``other`` (scene label or body id), ``position``, ``normal`` (from the robot
        into the other body), ``force`` (N)."""
        return self._contacts.points()

    def contact_forces(self, other: str | None = None) -> dict[str, float]:
        """Total normal force (N) per robot link, optionally only against scene object ``other``."""
        return self._contacts.forces(other)

    def finger_of(self, link: str) -> str | None:
        """The finger of ``finger_groups`` that a link belongs to (None: no finger)."""
        return self._contacts.finger_of(link)

    def monitor_grasp(self, label: str) -> GraspMonitor:
        """Start tracking the grasp outcome of scene object ``label`` (see GraspMonitor)."""
        pos, _ = self.scene.pose(label)  # raises the KeyError naming an unknown object
        spec = self.scene.specs[label]
        hand = self.hand_link or self.model.root
        self.link_pose(hand)  # raises the KeyError naming an unknown link
        monitor = GraspMonitor(label, rest_z=self.scene.surface_z + spec.half_height())
        if pos[2] > monitor.rest_z + 0.02:  # not resting on the table: measure from here
            monitor.rest_z = float(pos[2])
        self._monitor = GraspWatch(
            monitor,
            self.client_id,
            self._body,
            self.scene.bodies[label],
            self._link_ids[hand],
            self.base_pose,
        )
        return monitor

    @property
    def grasp(self) -> GraspMonitor | None:
        """The active grasp monitor, if any."""
        return None if self._monitor is None else self._monitor.monitor

    def metrics(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "robot": self.name(),
            "dof": self.kinematics.n,
            "sim_time_s": round(self._t, 6),
            "physics_steps": int(self._steps),
            "commands": int(self._commands),
            "clipped_commands": int(self._clipped),
        }
        if self._sim is not None:
            out["contacts"] = self.state().contacts
        if self._meter is not None:
            out.update(self._meter.metrics())
        mon = self.grasp
        if mon is not None:
            out["grasp"] = mon.metrics()
        return out


def finite_pose(pose: Pose, what: str) -> None:
    """Reject a pose with non-finite numbers (one clear error instead of a physics explosion)."""
    if not (np.all(np.isfinite(pose.position)) and np.all(np.isfinite(pose.orientation))):
        raise ValueError(f"{what} must be finite (got NaN or inf)")
