"""The ``prm`` planner: collision-free arm motions to a tool pose, planned with a roadmap.

:class:`ArmMotion` wraps :mod:`.prm_core` for a PyBullet arm of ``sparsectl.robots`` (the
``aubo-i5`` and anything with ``urdf()``, ``base_pose()``, ``kinematics`` and a tool link): a
planning world built from the robot's URDF and the obstacles, goal inverse kinematics with
restarts (collision-free solutions only, the nearest to the current joints), the roadmap in the
end-effector variant of seed 004 or in joint space, shortcutting and timing.

The ``prm`` plugin moves the tool to a goal: a fixed position in the config, or ``approach_m``
above the object perception reports (``target``). It plans once, then streams joint targets
along the timed path each tick, and holds (returns None, the robot keeps its last targets) with
the reason in ``metrics()`` when the goal is unreachable, in collision, or no path is found.
Obstacles come from perception (the boxes the ``rgbd``/``object-pose`` plugins fit) or, for
planning benchmarks with known scenes, from the robot's scene.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sparsectl.plugin import GraspPlanner, PluginConfig, Tick
from sparsectl.types import Event, RobotCommand

__all__ = ["PRMSettings", "ArmMotion", "PRMPlanner", "down_rotation"]


def down_rotation(yaw: float) -> np.ndarray:
    """Tool orientation pointing straight down (tool z = -world z), turned by yaw about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rz @ np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


class PRMSettings(BaseModel):
    """Roadmap, collision and timing parameters (shared by ``prm`` and ``gesture-pick-place``)."""

    model_config = ConfigDict(extra="forbid")

    variant: Literal["ee", "joint"] = Field(
        "ee",
        description="Sample the tool's space and solve IK (seed 004) or sample joint space.",
    )
    k: int = Field(10, ge=2, le=50, description="Neighbours each roadmap node is joined to.")
    batch: int = Field(40, ge=5, le=2000, description="Nodes added each time the roadmap grows.")
    max_nodes: int = Field(800, ge=10, le=20000, description="Largest roadmap.")
    resolution: float = Field(
        0.04, gt=0, le=0.5, description="Largest joint step between checked configurations (rad)."
    )
    margin: float = Field(0.01, ge=0, le=0.1, description="Clearance from obstacles (m).")
    time_budget: float | None = Field(
        None,
        gt=0,
        le=120,
        description="Wall-clock planning limit (s) for real-time use; a plan it cuts short "
        "reports 'time budget exceeded'. None (default): planning is bounded by max_nodes only, "
        "so a headless run gives the same plan on any machine.",
    )
    shortcut_iters: int = Field(60, ge=0, le=10000, description="Shortcutting attempts.")
    velocity_scale: float = Field(
        0.5, gt=0, le=1, description="Fraction of each joint's velocity limit used."
    )
    acceleration: float = Field(2.0, gt=0, le=50, description="Joint acceleration limit (rad/s^2).")
    workspace: tuple[float, float, float, float, float, float] = Field(
        (-0.35, 0.45, -0.55, 0.55, 0.76, 1.25),
        description="Box the tool's roadmap nodes are sampled in (m, world; ee variant).",
    )
    ik_restarts: int = Field(8, ge=1, le=100, description="Random restarts of the goal's IK.")


class ArmMotion:
    """Planning for one robot: world, goal IK, roadmap, timing (see the module docstring).

    Parameters
    ----------
    robot : an open PyBullet arm of ``sparsectl.robots``.
    settings : roadmap, collision and timing parameters.
    obstacles : the obstacles (:class:`.prm_core.Obstacle`).
    rng : the seeded generator (sampling, restarts, shortcutting).
    tool_link : the controlled link.
    joints : the planned joints (default: every actuated joint not named ``gripper*``).
    """

    def __init__(
        self,
        robot: Any,
        settings: PRMSettings,
        obstacles: list[Any],
        rng: np.random.Generator,
        tool_link: str = "tcp",
        joints: Sequence[str] | None = None,
        attached: Any = None,
    ) -> None:
        from sparsectl.geometry import matrix_to_quat
        from sparsectl.plugins.grasp.roadmap.core import PRM, PlanningWorld

        self.robot = robot
        self.settings = settings
        self.rng = rng
        self.tool = tool_link
        names = tuple(robot.joint_names)
        self.joints = (
            tuple(joints) if joints else tuple(n for n in names if not n.startswith("gripper"))
        )
        self.mask = np.array([n in self.joints for n in names])
        self.idx = np.flatnonzero(self.mask)
        pos, rot = robot.base_pose()
        self.base_pos, self.base_rot = np.asarray(pos), np.asarray(rot)
        q = robot.joint_positions()
        fixed = {
            n: float(v) for n, v in robot.all_joint_positions().items() if n not in self.joints
        }
        self.world = PlanningWorld(
            robot.urdf(),
            self.base_pos,
            matrix_to_quat(self.base_rot),
            self.joints,
            obstacles,
            margin=settings.margin,
            fixed=fixed,
            rng=rng,
        )
        self.q_ref = q.copy()
        sampler = self._ee_sampler if settings.variant == "ee" else None
        self.prm = PRM(
            self.world,
            rng,
            k=settings.k,
            batch=settings.batch,
            max_nodes=settings.max_nodes,
            resolution=settings.resolution,
            time_budget=settings.time_budget,
            sampler=sampler,
        )
        lim = robot.model.actuated_joints
        self.vmax = np.array([j.velocity for j in lim])[self.idx] * settings.velocity_scale
        self.amax = np.full(len(self.idx), settings.acceleration)
        self.ik_solves = 0
        self._ee_nodes: list[tuple[np.ndarray, np.ndarray]] = []

    def close(self) -> None:
        self.world.close()

    # ------------------------------------------------------------------ kinematics

    def full(self, q_arm: np.ndarray, q_ref: np.ndarray | None = None) -> np.ndarray:
        """The robot's full joint vector with the planned joints set to ``q_arm``."""
        q = (self.q_ref if q_ref is None else q_ref).copy()
        q[self.idx] = q_arm
        return q

    def tool_pose(self, q_arm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of the tool for planned joints ``q_arm``."""
        t = self.robot.kinematics.forward(self.tool, self.full(q_arm))
        return self.base_rot @ t[:3, 3] + self.base_pos, self.base_rot @ t[:3, :3]

    def paced_clock(
        self, traj: Any, clock: float, dt: float, governor: Any, tool: np.ndarray
    ) -> float:
        """A trajectory's clock after a tick of ``dt``: slowed by ``governor`` (a
        :class:`.clearance.ClearanceGovernor`, None: real time) so that the tool, now at
        ``tool`` (world), approaches no surface faster than the robot's limit curve."""
        if governor is None:
            return clock + dt
        here = self.tool_pose(traj(clock))[0]
        ahead = self.tool_pose(traj(clock + dt))[0]
        return clock + dt * governor.time_scale(tool, here, (ahead - here) / dt)

    def ik(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        seed: np.ndarray,
        iterations: int = 150,
        tol: float = 2e-3,
    ) -> np.ndarray | None:
        """Planned joints putting the tool at a world pose, or None (IK did not converge)."""
        self.ik_solves += 1
        kin = self.robot.kinematics
        target = self.base_rot.T @ (np.asarray(position, float) - self.base_pos)
        rot = self.base_rot.T @ rotation
        q, err = kin.inverse_position(
            self.tool,
            target,
            self.full(seed),
            joints=self.mask,
            target_rot=rot,
            iterations=iterations,
        )
        if err > tol:
            return None
        got = kin.forward(self.tool, q)[:3, :3]
        ang = math.acos(max(-1.0, min(1.0, (float(np.trace(got.T @ rot)) - 1) / 2)))
        if ang > math.radians(2.0):
            return None
        return np.asarray(q[self.idx])

    def goal_ik(
        self, position: np.ndarray, rotation: np.ndarray, current: np.ndarray
    ) -> tuple[np.ndarray | None, str]:
        """A collision-free IK solution nearest ``current``, with restarts; (None, why) if none."""
        lim = self.world.limits
        found: list[np.ndarray] = []
        in_collision = 0
        # the current and the reference postures first (nearest, usually enough); random
        # restarts only when both fail
        for k in range(2 + self.settings.ik_restarts):
            if k == 2 and found:
                break
            if k == 0:
                s = current
            elif k == 1:
                s = self.q_ref[self.idx]
            else:
                s = self.rng.uniform(lim[:, 0], lim[:, 1])
            q = self.ik(position, rotation, s)
            if q is None:
                continue
            if self.world.collides(q):
                in_collision += 1
                continue
            found.append(q)
        if not found:
            return None, "target in collision" if in_collision else "target unreachable"
        return min(found, key=lambda q: float(np.linalg.norm(q - current))), "ok"

    def _ee_sampler(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Seed 004's nodes: random tool positions (gripper down, random yaw), joints by IK
        warm-started from the nearest node so far (or the reference posture)."""
        x0, x1, y0, y1, z0, z1 = self.settings.workspace
        out = []
        for _ in range(n):
            p = rng.uniform([x0, y0, z0], [x1, y1, z1])
            rot = down_rotation(float(rng.uniform(-math.pi, math.pi)))
            seed = self.q_ref[self.idx]
            if self._ee_nodes:
                d = [float(np.linalg.norm(p - e[0])) for e in self._ee_nodes]
                seed = self._ee_nodes[int(np.argmin(d))][1]
            q = self.ik(p, rot, seed, iterations=30)
            if q is not None:
                out.append(q)
                self._ee_nodes.append((p, q))
        return np.array(out).reshape(-1, len(self.idx))

    # ------------------------------------------------------------------ planning

    def plan_to(
        self, position: np.ndarray, rotation: np.ndarray, current: np.ndarray
    ) -> tuple[Any, Any]:
        """Plan from joints ``current`` (planned joints) to a tool pose.

        Returns (PlanResult, Trajectory or None). The result's status says why it failed.
        """
        from sparsectl.plugins.grasp.roadmap.core import PlanResult, Trajectory

        t0 = time.perf_counter()
        goal, why = self.goal_ik(position, rotation, current)
        if goal is None:
            return PlanResult(why, planning_s=time.perf_counter() - t0), None
        res = self.prm.plan(current, goal, self.settings.shortcut_iters)
        res.planning_s = time.perf_counter() - t0
        if not res.ok:
            return res, None
        assert res.path is not None
        return res, Trajectory(res.path, self.vmax, self.amax)

    def plan_joints(self, current: np.ndarray, goal: np.ndarray) -> tuple[Any, Any]:
        """Plan between two joint configurations of the planned joints."""
        from sparsectl.plugins.grasp.roadmap.core import Trajectory

        res = self.prm.plan(current, goal, self.settings.shortcut_iters)
        if not res.ok or res.path is None:
            return res, None
        return res, Trajectory(res.path, self.vmax, self.amax)


def perceived_obstacles(perception: Any, ignore_near: np.ndarray | None = None) -> list[Any]:
    """Obstacles from a perception plugin's last fitted boxes (``rgbd``/``object-pose``) and
    its table plane, skipping the box whose centre is within 3 cm of ``ignore_near``."""
    from sparsectl.geometry import matrix_to_quat
    from sparsectl.plugins.grasp.roadmap.core import Obstacle

    out = []
    for box in getattr(perception, "boxes", lambda: [])():
        if ignore_near is not None and np.linalg.norm(box.center - ignore_near) < 0.03:
            continue
        out.append(
            Obstacle(
                "box",
                tuple(box.extents.tolist()),
                tuple(box.center.tolist()),
                tuple(matrix_to_quat(box.rotation).tolist()),
                "perceived",
            )
        )
    return out


class PRMPlanner(GraspPlanner["PRMPlanner.Config"]):
    """Moves the tool to a goal along a collision-free roadmap path (see the module docstring)."""

    consumes: ClassVar[tuple[type[Event], ...]] = ()
    requires: ClassVar[tuple[str, ...]] = ("robot", "kinematics", "scene")

    @classmethod
    def robot_capabilities(cls, config: Any) -> tuple[str, ...]:
        """Kinematics and the scene; the robot's clearance unless ``clearance: off``."""
        return ("kinematics", "scene") + (("proximity",) if config.clearance == "robot" else ())

    class Config(PluginConfig):
        type: Literal["prm"] = "prm"
        goal: tuple[float, float, float] | None = Field(
            None, description="Tool goal position (m, world); None: above the perceived target."
        )
        goal_yaw: float = Field(
            0.0, ge=-math.pi, le=math.pi, description="Tool yaw at the goal (rad)."
        )
        target: str | None = Field(
            None, description="Perception estimate to approach (name); None: the first one."
        )
        approach_m: float = Field(
            0.10, ge=0, le=0.5, description="Height of the goal above the perceived target (m)."
        )
        obstacles: Literal["perception", "scene"] = Field(
            "scene",
            description="Where obstacles come from: perception's fitted boxes, or the robot's "
            "scene (known geometry, for planning benchmarks).",
        )
        tool_link: str = Field("tcp", description="The robot link moved to the goal.")
        settle_s: float = Field(1.0, ge=0, le=10, description="Time allowed to settle at the end.")
        clearance: Literal["robot", "off"] = Field(
            "robot",
            description="Slow the path down near every surface the robot knows by the robot's "
            "approach limit curve (its 'proximity' capability), or 'off'.",
        )
        planning: PRMSettings = Field(default_factory=PRMSettings, description="Roadmap settings.")

    def open(self) -> Any:
        super().open()
        self._motion: ArmMotion | None = None
        self._traj: Any = None
        self._status = "waiting for a goal"
        self._result: Any = None
        self._done = False
        self._clock = 0.0
        self._governor: Any = None
        if self.config.clearance == "robot" and self.context.get("robot") is not None:
            from sparsectl.plugins.grasp.roadmap.clearance import ClearanceGovernor

            self._governor = ClearanceGovernor(self.context["robot"])
        return self

    def close(self) -> None:
        motion = self.__dict__.pop("_motion", None)
        if motion is not None:
            motion.close()

    def _goal(self, tick: Tick) -> np.ndarray | None:
        if self.config.goal is not None:
            return np.array(self.config.goal, float)
        for est in tick.estimates:
            if self.config.target is None or est.name == self.config.target:
                return np.asarray(est.pose.position) + [0.0, 0.0, self.config.approach_m]
        return None

    def _obstacles(self, target: np.ndarray | None) -> list[Any]:
        from sparsectl.plugins.grasp.roadmap.core import obstacles_from_scene

        robot = self.context["robot"]
        if self.config.obstacles == "scene":
            return obstacles_from_scene(robot.scene)
        perception = self.context.get("perception")
        below = None if target is None else target - [0.0, 0.0, self.config.approach_m]
        obs = perceived_obstacles(perception, below) if perception is not None else []
        table = [o for o in obstacles_from_scene(robot.scene) if o.label == "table"]
        return table + obs

    def step(self, tick: Tick) -> RobotCommand | None:
        if self._done or tick.state is None:
            return None
        robot = self.context.get("robot")
        if robot is None:
            raise ValueError(f"{self.name()} needs a robot in the context")
        if self._traj is None:
            if self._result is not None and not self._result.ok:
                return None  # failed: hold (the reason is in the metrics)
            goal = self._goal(tick)
            if goal is None:
                self._status = "waiting for a goal (no target perceived)"
                return None
            motion = ArmMotion(
                robot, self.config.planning, self._obstacles(goal), self.rng, self.config.tool_link
            )
            self._motion = motion
            current = np.asarray(tick.state.q)[motion.idx]
            self._result, self._traj = motion.plan_to(
                goal, down_rotation(self.config.goal_yaw), current
            )
            self._clock = 0.0
            self._status = self._result.status
            self.recorder.text("log", f"plan: {self._result.summary()}")
            self._log_path()
            if self._traj is None:
                return None
        moving = self._motion
        assert moving is not None
        tau = self._clock
        q = moving.full(self._traj(tau), np.asarray(robot.targets))
        tool = np.asarray(robot.link_pose(self.config.tool_link)[0])
        self._clock = moving.paced_clock(self._traj, tau, tick.dt, self._governor, tool)
        if tau > self._traj.duration + self.config.settle_s:
            self._status = "arrived"
            self._done = True
        return RobotCommand(joint_targets=q)

    def done(self) -> bool:
        return bool(self.__dict__.get("_done", False))

    def _log_path(self) -> None:
        if not self.recorder.enabled or self._motion is None:
            return
        import rerun as rr

        motion = self._motion
        nodes = [n for n in motion.prm.nodes if np.all(np.isfinite(n))]
        if nodes:
            pts = np.array([motion.tool_pose(n)[0] for n in nodes])
            self.recorder.log(
                "roadmap/nodes", rr.Points3D(pts, radii=0.004, colors=[150, 150, 255])
            )
        res = self._result
        if res is not None and res.path is not None:
            dense = []
            for a, b in zip(res.path, res.path[1:], strict=False):
                for s in np.linspace(0, 1, 10):
                    dense.append(motion.tool_pose(a + s * (b - a))[0])
            self.recorder.log(
                "roadmap/path", rr.LineStrips3D([dense], colors=[255, 0, 0], radii=0.003)
            )

    def metrics(self) -> dict[str, Any]:
        out: dict[str, Any] = {"status": self.__dict__.get("_status", "not opened")}
        res = self.__dict__.get("_result")
        if res is not None:
            out["plan"] = res.summary()
        traj = self.__dict__.get("_traj")
        if traj is not None:
            out["duration_s"] = round(traj.duration, 4)
        governor = self.__dict__.get("_governor")
        if governor is not None:
            out.update(governor.metrics())
        return out
