"""The PyBullet side shared by every robot of ``sparsectl.robots``.

:class:`BulletRobot` loads a generated URDF (see :mod:`.urdf`) into its own PyBullet client
(DIRECT by default, the GUI when ``gui: true``), builds the scene, and gives the common API:
joint positions/velocities, clipped joint targets with PyBullet's PD motor (an implicit PD law,
``positionGain``/``velocityGain``, capped at each joint's torque limit), couplings enforced by a
follower servo, forward kinematics and Jacobians (numpy, :mod:`.kinematics`), contacts per link,
grasp outcome monitoring, and a Rerun recording of links, joints, targets and contacts.

Subclasses provide :meth:`BulletRobot.build_model` and may override :meth:`BulletRobot._base_pose`,
:meth:`BulletRobot._on_apply` (wrist/gripper commands) and :meth:`BulletRobot._before_substep`.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import typing
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from pydantic import Field

from sparsectl.geometry import canonical_quat, quat_from_rpy, quat_to_matrix, rotate
from sparsectl.plugin import PluginConfig, Robot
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
    ``finger_groups`` (finger name -> link-name prefix, for contacts per finger).
    """

    hand_link: str = ""
    scene: Scene
    """The table and objects (built in ``open()``)."""
    finger_groups: dict[str, tuple[str, ...]] = {}
    fixed_base: bool = True

    _targets: np.ndarray
    _efforts: np.ndarray
    _vmax: np.ndarray
    _follow: list[tuple[int, int, float, float]]
    _act_ids: list[int]
    _mov_ids: list[int]

    # ------------------------------------------------------------------ description

    def build_model(self) -> Model:
        """The robot's description (from the config); no I/O."""
        raise NotImplementedError

    @property
    def model(self) -> Model:
        m = self.__dict__.get("_model")
        if m is None:
            m = self.__dict__["_model"] = self.build_model()
        return m

    @property
    def kinematics(self) -> Kinematics:
        """The numpy kinematics of the model (no physics needed)."""
        k = self.__dict__.get("_kin")
        if k is None:
            k = self.__dict__["_kin"] = Kinematics(self.model)
        return k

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

        cfg: BulletRobotConfig = self.config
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
        sim = self.__dict__.get("_sim")
        if sim is None:
            raise RuntimeError(f"{type(self).__name__} is not open: call open() first")
        return sim

    @property
    def client_id(self) -> int:
        """PyBullet physics client id (for ``pybullet.isConnected``, cameras)."""
        return int(self.sim._client)

    @property
    def body(self) -> int:
        """The robot's PyBullet body id."""
        return int(self.__dict__["_body"])

    def close(self) -> None:
        sim = self.__dict__.pop("_sim", None)
        if sim is not None:
            try:
                if sim.isConnected():
                    sim.disconnect()
            finally:
                sim._client = -1  # the BulletClient destructor must not disconnect again
        tmp = self.__dict__.pop("_tmp", None)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)

    def reset(self, seed: int | None = None) -> None:
        """Rebuild the world: robot at its initial pose and joint positions, a fresh scene.

        ``seed`` reseeds the scene's random placement; None uses the plugin's generator.
        """
        cfg: BulletRobotConfig = self.config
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
        self.__dict__.pop("_base_local", None)
        for key in ("_servo_plan", "_monitor_plan", "_geom_plan", "_contact_keys"):
            self.__dict__.pop(key, None)  # per-body lookups, rebuilt on first use
        self._link_names = {v: k for k, v in self._link_ids.items()}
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
        # Couplings are enforced by the controller: before every physics step each follower is
        # servoed to ratio x its leader's angle and velocity. (PyBullet's JOINT_GEAR constraint
        # alone drifted 0.1-1.3 deg under gravity, and combined with this servo it went unstable.)
        self._follow = [
            (names[c.leader], names[c.follower], c.ratio, self.model.joint(c.follower).effort)
            for c in self.model.couplings
        ]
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
        self._clipped = 0
        self._commands = 0
        self._targets = q0.copy()
        self.set_joint_targets(q0)
        self._clipped = 0
        self._commands = 0
        self._monitor: GraspMonitor | None = None
        if cfg.monitor is not None:
            self.monitor_grasp(cfg.monitor)
        self._after_reset()
        if gui:
            sim.configureDebugVisualizer(sim.COV_ENABLE_RENDERING, 1)
        self._log_static()

    def _after_reset(self) -> None:
        """Hook for subclasses (wrist constraints, sensors)."""

    # ------------------------------------------------------------------ state and commands

    @property
    def _pb(self) -> tuple[Any, int, int]:
        """The pybullet module, this robot's client id and body id, for the per-step calls:
        calling pybullet directly skips the BulletClient wrapper's per-access partial."""
        import pybullet

        sim = self.sim
        return pybullet, int(sim._client), int(self.__dict__["_body"])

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
        cfg: BulletRobotConfig = self.config
        pb, cid, body = self._pb
        control, mode = pb.setJointMotorControl2, pb.POSITION_CONTROL
        kp, kd = cfg.position_gain, cfg.velocity_gain
        # one call per joint: only setJointMotorControl2 takes maxVelocity, which is how the
        # URDF's velocity limits are respected (the array call ignores them)
        for jid, target, effort, vmax in zip(
            self._act_ids,
            clipped.tolist(),
            self._efforts.tolist(),
            self._vmax.tolist(),
            strict=True,
        ):
            control(
                body,
                jid,
                mode,
                targetPosition=target,
                targetVelocity=0.0,
                force=effort,
                positionGain=kp,
                velocityGain=kd,
                maxVelocity=vmax,
                physicsClientId=cid,
            )
        return clipped.copy()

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
        cfg: BulletRobotConfig = self.config
        h = cfg.time_step
        n = 1 if dt is None else max(1, int(round(dt / h)))
        pb, cid, _ = self._pb
        step_simulation = pb.stepSimulation
        before = self._before_substep
        for _ in range(n):
            if self._follow:
                self._servo_followers()
            before(h)
            step_simulation(physicsClientId=cid)
            self._t += h
            self._steps += 1
        # the grasp monitor samples once per step() call (a control tick): its hold time and
        # slip need no finer resolution than the commands, and it reads two poses per sample
        if self._monitor is not None:
            self._update_monitor(n * h)
        self._ticks += 1
        if self._ticks % cfg.record_every == 0 and self.recorder.enabled:
            self._log_dynamic()

    def _servo_followers(self) -> None:
        follow = self._follow
        pb, cid, body = self._pb
        plan = self.__dict__.get("_servo_plan")
        if plan is None or plan[0] is not follow:  # subclasses may swap the list after reset
            n = len(follow)
            plan = self.__dict__["_servo_plan"] = (
                follow,
                [f[0] for f in follow],
                [f[1] for f in follow],
                [f[2] for f in follow],
                [f[3] for f in follow],
                [1.0] * n,
            )
        _, leader_ids, follower_ids, ratios, forces, ones = plan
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
        """Hook before each physics step (force limits, spring controllers)."""

    @property
    def time(self) -> float:
        """Simulated time since reset (s)."""
        return float(self._t)

    def state(self) -> RobotState:
        counts = {name: 0 for name in self.finger_groups} if self.finger_groups else {}
        pb, cid, body = self._pb
        # contacts counted straight from PyBullet's tuples (what contacts() reports, without
        # building its dicts), keyed by finger or link name, cached per link index
        keys: dict[int, str | None] = self.__dict__.setdefault("_contact_keys", {})
        for c in pb.getContactPoints(bodyA=body, physicsClientId=cid):
            if c[2] == body:
                continue
            link = c[3]
            if link not in keys:
                name = self._link_names.get(link, str(link))
                keys[link] = self._finger_of(name) if self.finger_groups else name
            key = keys[link]
            if key is not None:
                counts[key] = counts.get(key, 0) + 1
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

    def _finger_of(self, link: str) -> str | None:
        for finger, prefixes in self.finger_groups.items():
            if link.startswith(prefixes):
                return finger
        return None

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
        local = self.__dict__.get("_base_local")
        if local is None:  # the root's inertial frame in its link frame (fixed per body)
            local = self.__dict__["_base_local"] = np.array(
                pb.getDynamicsInfo(body, -1, physicsClientId=cid)[3]
            )
        rot = quat_to_matrix(np.array(orn))
        return np.array(pos) - rot @ local, rot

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
        """Contact points of the robot with other bodies now.

        Each: ``link`` (robot link), ``other`` (scene label or body id), ``position`` (on the
        robot, world), ``normal`` (unit, from the robot into the other body: PyBullet's
        normal on B, which points from B to the robot, negated), ``force`` (N).
        """
        pb, cid, body = self._pb
        scene = self.scene
        cached = self.__dict__.get("_body_labels")
        if cached is None or cached[0] is not scene or cached[1] != len(scene.bodies):
            labels: dict[int, str] = {}
            for label, b in scene.bodies.items():  # the first label of a body, as label_of()
                labels.setdefault(b, label)
            cached = self.__dict__["_body_labels"] = (scene, len(scene.bodies), labels)
        labels = cached[2]
        names = self._link_names
        out = []
        for c in pb.getContactPoints(bodyA=body, physicsClientId=cid):
            if c[2] == body:
                continue
            out.append(
                {
                    "link": names.get(c[3], str(c[3])),
                    "other": labels.get(c[2], c[2]),
                    "position": np.array(c[5]),
                    "normal": -np.array(c[7]),
                    "force": float(c[9]),
                }
            )
        return out

    def contact_forces(self, other: str | None = None) -> dict[str, float]:
        """Total normal force (N) per robot link, optionally only against scene object ``other``."""
        out: dict[str, float] = {}
        for c in self.contacts():
            if other is None or c["other"] == other:
                out[c["link"]] = out.get(c["link"], 0.0) + c["force"]
        return out

    def monitor_grasp(self, label: str) -> GraspMonitor:
        """Start tracking the grasp outcome of scene object ``label`` (see GraspMonitor)."""
        pos, _ = self.scene.pose(label)
        spec = self.scene.specs[label]
        self._monitor = GraspMonitor(label, rest_z=self.scene.surface_z + spec.half_height())
        if pos[2] > self._monitor.rest_z + 0.02:  # not resting on the table: measure from here
            self._monitor.rest_z = float(pos[2])
        return self._monitor

    def _update_monitor(self, dt: float) -> None:
        mon = self._monitor
        assert mon is not None
        pb, cid, body = self._pb
        plan = self.__dict__.get("_monitor_plan")
        if plan is None or plan[0] is not mon:
            hand = self.hand_link or self.model.root
            if hand not in self._link_ids:
                self.link_pose(hand)  # raises the KeyError naming the link
            if mon.label not in self.scene.bodies:
                self.scene.pose(mon.label)  # raises the KeyError naming the object
            plan = self.__dict__["_monitor_plan"] = (
                mon,
                self.scene.bodies[mon.label],
                self._link_ids[hand],
            )
        _, obj_body, hand_id = plan
        # the same numbers as scene.pose() and link_pose(), read without the wrappers: this
        # runs every control tick
        obj = np.array(pb.getBasePositionAndOrientation(obj_body, physicsClientId=cid)[0])
        if hand_id < 0:
            hand_pos, hand_rot = self.base_pose()
        else:
            st = pb.getLinkState(body, hand_id, computeForwardKinematics=True, physicsClientId=cid)
            hand_pos, hand_rot = np.array(st[4]), quat_to_matrix(np.array(st[5]))
        mon.update(dt, obj, hand_pos, hand_rot)

    @property
    def grasp(self) -> GraspMonitor | None:
        """The active grasp monitor, if any."""
        return self.__dict__.get("_monitor")

    def metrics(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "robot": self.name(),
            "dof": self.kinematics.n,
            "sim_time_s": round(self.__dict__.get("_t", 0.0), 6),
            "physics_steps": int(self.__dict__.get("_steps", 0)),
            "commands": int(self.__dict__.get("_commands", 0)),
            "clipped_commands": int(self.__dict__.get("_clipped", 0)),
        }
        if "_sim" in self.__dict__:
            out["contacts"] = self.state().contacts
        mon = self.grasp
        if mon is not None:
            out["grasp"] = mon.metrics()
        return out

    # ------------------------------------------------------------------ recording

    def _log_static(self) -> None:
        if not self.recorder.enabled:
            return
        import rerun as rr

        from sparsectl.plugins.robots.bullet.urdf import Shape

        # The robot's collision geometry is drawn as one batch per primitive kind (a few log
        # calls per tick instead of one per link: Rerun costs ~0.3 ms per call); sizes, colours
        # and labels are static, the per-tick updates carry only poses (partial updates).
        groups: dict[str, list[tuple[str, Shape]]] = {}
        for link in self.model.links:
            for shape in link.shapes:
                groups.setdefault(shape.kind, []).append((link.name, shape))
        self._geometry = groups
        for kind, items in groups.items():
            arch: Any
            colors = [[int(255 * c) for c in sh.rgba] for _, sh in items]
            labels = [name for name, _ in items]
            if kind == "box":
                arch = rr.Boxes3D(
                    half_sizes=[[v / 2 for v in sh.size] for _, sh in items],
                    colors=colors,
                    labels=labels,
                    fill_mode="solid",
                    show_labels=False,
                )
            elif kind == "sphere":
                arch = rr.Ellipsoids3D(
                    half_sizes=[[sh.size[0]] * 3 for _, sh in items],
                    colors=colors,
                    labels=labels,
                    fill_mode="solid",
                    show_labels=False,
                )
            elif kind == "cylinder":
                arch = rr.Cylinders3D(
                    lengths=[sh.size[1] for _, sh in items],
                    radii=[sh.size[0] for _, sh in items],
                    colors=colors,
                    labels=labels,
                    fill_mode="solid",
                    show_labels=False,
                )
            else:
                arch = rr.Capsules3D(
                    lengths=[sh.size[1] for _, sh in items],
                    radii=[sh.size[0] for _, sh in items],
                    colors=colors,
                    labels=labels,
                    fill_mode="solid",
                    show_labels=False,
                )
            self.recorder.log(f"geometry/{_PLURAL[kind]}", arch, static=True)
        names = list(self.joint_names)
        self.recorder.log("joints/q", rr.SeriesLines(names=names), static=True)
        self.recorder.log(
            "joints/target", rr.SeriesLines(names=[f"{n} target" for n in names]), static=True
        )
        for label, spec in self.scene.specs.items():
            if spec.shape == "box":
                assert spec.size is not None
                shape = Shape("box", tuple(spec.size), rgba=spec.rgba)
            elif spec.shape == "cylinder":
                assert spec.radius is not None and spec.height is not None
                shape = Shape("cylinder", (spec.radius, spec.height), rgba=spec.rgba)
            else:
                assert spec.radius is not None
                shape = Shape("sphere", (spec.radius,), rgba=spec.rgba)
            self.recorder.log(f"/scene/{label}/shape", _rr_shape(rr, shape), static=True)
            if spec.mass == 0:  # static bodies: one pose for the whole recording
                pos, orn = self.scene.pose(label)
                self.recorder.log(
                    f"/scene/{label}",
                    rr.Transform3D(translation=pos, quaternion=rr.Quaternion(xyzw=orn)),
                    static=True,
                )
        self._log_dynamic()

    def _link_world_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World position and rotation of every link frame (one batched PyBullet call)."""
        ids = [i for i in self._link_ids.values() if i >= 0]
        out = {self.model.root: self.base_pose()}
        states = self.sim.getLinkStates(self.body, ids, computeForwardKinematics=True)
        for lid, st in zip(ids, states, strict=True):
            out[self._link_names[lid]] = (np.array(st[4]), quat_to_matrix(np.array(st[5])))
        return out

    def _geometry_plan(self) -> tuple[Any, ...]:
        """What the per-tick recording reads, fixed per body: the link ids to query; for every
        shape (all kinds in one array) the row of its link and its pose in that link frame,
        with each kind's slice; the movable scene bodies."""
        plan = self.__dict__.get("_geom_plan")
        if plan is None:
            ids = [i for i in self._link_ids.values() if i >= 0]
            row = {self.model.root: 0}
            row.update({self._link_names[lid]: k + 1 for k, lid in enumerate(ids)})
            rows: list[int] = []
            xyz: list[Any] = []
            local: list[Any] = []
            shift: list[Any] = []
            kinds = []
            for kind, items in self.__dict__.get("_geometry", {}).items():
                kinds.append((kind, slice(len(rows), len(rows) + len(items))))
                for name, sh in items:
                    rows.append(row[name])
                    xyz.append(sh.xyz)
                    local.append(quat_from_rpy(sh.rpy))
                    # Rerun's capsule starts at its origin and runs along +z
                    shift.append((0.0, 0.0, sh.size[1] / 2 if kind == "capsule" else 0.0))
            shapes = (
                np.array(rows, int),
                np.array(xyz, float).reshape(-1, 3),
                np.array(local, float).reshape(-1, 4),
                np.array(shift, float).reshape(-1, 3),
            )
            movable = [
                (label, self.scene.bodies[label])
                for label, spec in self.scene.specs.items()
                if spec.mass > 0
            ]
            plan = self.__dict__["_geom_plan"] = (ids, shapes, kinds, movable)
        return typing.cast("tuple[Any, ...]", plan)

    def _log_dynamic(self) -> None:
        import rerun as rr

        rec = self.recorder
        pb, cid, body = self._pb
        ids, (rows, xyz, local, shift), kinds, movable = self._geometry_plan()
        # every link frame at once: positions (L, 3) and unit quaternions (L, 4), root first
        root_pos, _ = self.base_pose()
        root_orn = pb.getBasePositionAndOrientation(body, physicsClientId=cid)[1]
        states = pb.getLinkStates(body, ids, computeForwardKinematics=True, physicsClientId=cid)
        pos = np.array([root_pos, *(st[4] for st in states)])
        quat = np.array([root_orn, *(st[5] for st in states)])
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        rec.row(
            f"links/{self.model.root}",
            rr.Transform3D,
            translation=pos[:1],
            quaternion=canonical_quat(quat[:1]),
        )
        # every shape of every kind at once: its world rotation and (capsule: start) point
        link_q = quat[rows]
        q = _qmul(link_q, local)
        q = canonical_quat(q / np.linalg.norm(q, axis=1, keepdims=True))
        centers = rotate(link_q, xyz) + pos[rows] - rotate(q, shift)
        for kind, part in kinds:
            # a capsule is placed by its start point (translations), the others by their centre
            arch, where = {
                "capsule": (rr.Capsules3D, "translations"),
                "box": (rr.Boxes3D, "centers"),
                "cylinder": (rr.Cylinders3D, "centers"),
            }.get(kind, (rr.Ellipsoids3D, "centers"))
            rec.row(
                f"geometry/{_PLURAL[kind]}", arch, **{where: centers[part]}, quaternions=q[part]
            )
        for label, obj in movable:
            p, o = pb.getBasePositionAndOrientation(obj, physicsClientId=cid)
            rec.row(f"/scene/{label}", rr.Transform3D, translation=[p], quaternion=[o])
        joints = pb.getJointStates(body, self._act_ids, physicsClientId=cid)
        rec.row("joints/q", rr.Scalars, scalars=np.array([s[0] for s in joints]))
        rec.row("joints/target", rr.Scalars, scalars=self._targets)
        pts = [c for c in pb.getContactPoints(bodyA=body, physicsClientId=cid) if c[2] != body]
        if pts:
            normals = -np.array([c[7] for c in pts])  # from the robot into the object
            force = np.minimum(np.array([float(c[9]) for c in pts]), 50.0)
            rec.row(
                "contacts",
                rr.Arrows3D,
                origins=np.array([c[5] for c in pts]),
                vectors=normals * force[:, None] * 0.005,
                colors=[[255, 80, 0]],
            )
        else:
            clear = self.__dict__.get("_rr_clear")
            if clear is None:  # one archetype for every tick without contacts
                clear = self.__dict__["_rr_clear"] = rr.Clear(recursive=False)
            rec.log("contacts", clear)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of quaternion rows (x, y, z, w): the rotation ``a`` after ``b``."""
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=1,
    )


_PLURAL = {"box": "boxes", "capsule": "capsules", "cylinder": "cylinders", "sphere": "spheres"}


def _rr_shape(rr: Any, shape: Any) -> Any:
    """A Rerun archetype drawing a primitive :class:`Shape` in its link frame."""
    rgba = [int(255 * c) for c in shape.rgba]
    quat = rr.Quaternion(xyzw=quat_from_rpy(shape.rpy))
    if shape.kind == "box":
        return rr.Boxes3D(
            half_sizes=[[s / 2 for s in shape.size]],
            centers=[shape.xyz],
            quaternions=[quat],
            colors=[rgba],
            fill_mode="solid",
        )
    if shape.kind == "sphere":
        return rr.Ellipsoids3D(
            half_sizes=[[shape.size[0]] * 3], centers=[shape.xyz], colors=[rgba], fill_mode="solid"
        )
    if shape.kind == "cylinder":
        return rr.Cylinders3D(
            lengths=[shape.size[1]],
            radii=[shape.size[0]],
            centers=[shape.xyz],
            quaternions=[quat],
            colors=[rgba],
            fill_mode="solid",
        )
    # Rerun's capsule starts at its origin and runs along +z; URDF's is centred on it
    r = quat_to_matrix(quat_from_rpy(shape.rpy))
    start = np.asarray(shape.xyz) - r[:, 2] * shape.size[1] / 2
    return rr.Capsules3D(
        lengths=[shape.size[1]],
        radii=[shape.size[0]],
        translations=[start],
        quaternions=[quat],
        colors=[rgba],
        fill_mode="solid",
    )


def finite_pose(pose: Pose, what: str) -> None:
    """Reject a pose with non-finite numbers (one clear error instead of a physics explosion)."""
    if not (np.all(np.isfinite(pose.position)) and np.all(np.isfinite(pose.orientation))):
        raise ValueError(f"{what} must be finite (got NaN or inf)")
