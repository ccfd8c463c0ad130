"""The wrist of the ``subspace`` planner: where the hand goes in each task.

The user controls only the fingers; the task places the wrist. When a task starts,
:class:`WristMotion` plans its :class:`WristPath` from where the wrist is: a minimum-jerk transit
up to ``clearance`` above the grasp pose, across and down to the approach pose, a straight
approach to the grasp pose, and, once grasped, a wait of ``grip_s`` and a lift.

On its way to the grasp pose (transit and approach) the command is governed by the hand's
clearance (a :class:`~sparsectl.plugins.grasp.roadmap.clearance.ClearanceGovernor` on the robot's
``proximity``): towards every surface the hand knows, the wrist approaches no faster than the
hand's limit curve allows and stops ``standoff`` off it, so the wrist never presses the palm or
a finger into the object it comes to grasp; the fingers close the last gap. From the grasp
phase on (the fingers touch the object on purpose, then the hand carries it) the plan is
commanded as it is.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sparsectl.capabilities import Kinematic, SceneAware
from sparsectl.geometry import quat_from_rpy, quat_to_matrix
from sparsectl.plugins.grasp.roadmap.clearance import ClearanceGovernor
from sparsectl.plugins.grasp.subspace.extras import RobotExtras
from sparsectl.plugins.grasp.subspace.tasks import FINGER_NAMES, Task, enclosure_point
from sparsectl.types import FloatArray, Pose

__all__ = ["WristMotion", "WristPath", "min_jerk", "slerp"]

GOVERNED = ("transit", "approach")
"""The phases whose wrist commands the clearance governs: the way to the grasp pose."""


def min_jerk(s: float) -> float:
    """Minimum-jerk time scaling on [0, 1]: 10 s^3 - 15 s^4 + 6 s^5."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def slerp(q0: FloatArray, q1: FloatArray, s: float) -> FloatArray:
    """Spherical interpolation of unit quaternions (x, y, z, w), shortest way round."""
    a = np.asarray(q0, float)
    b = np.asarray(q1, float)
    d = float(a @ b)
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        out = a + s * (b - a)
        return np.asarray(out / np.linalg.norm(out), float)
    th = math.acos(min(d, 1.0))
    out = (math.sin((1 - s) * th) * a + math.sin(s * th) * b) / math.sin(th)
    return np.asarray(out, float)


def _along(points: FloatArray, cum: FloatArray, s: float) -> FloatArray:
    """The point at fraction ``s`` of the arc length of a polyline."""
    total = float(cum[-1])
    if total <= 0:
        return np.asarray(points[-1], float)
    d = s * total
    i = min(int(np.searchsorted(cum, d, side="right")) - 1, len(points) - 2)
    seg = max(float(cum[i + 1] - cum[i]), 1e-12)
    return np.asarray(points[i] + (d - cum[i]) / seg * (points[i + 1] - points[i]), float)


@dataclass(frozen=True)
class WristPath:
    """One task's wrist poses in the world (positions of the hand frame's origin)."""

    points: FloatArray  # the transit: start, up to its height, across, down to the approach
    cum: FloatArray  # arc length at each of the points
    start_q: FloatArray  # orientation at the start
    approach: FloatArray
    grasp: FloatArray
    quat: FloatArray  # the task's hand orientation

    def pose(self, task: Task, phase: str, el: float) -> Pose:
        """The wrist pose ``el`` seconds into ``phase``."""
        if phase == "transit":
            s = min_jerk(el / task.wrist.transit_s)
            return Pose(_along(self.points, self.cum, s), slerp(self.start_q, self.quat, s))
        if phase == "approach":
            s = min_jerk(el / task.wrist.approach_s)
            return Pose(self.approach + s * (self.grasp - self.approach), self.quat)
        if phase in ("lift", "hold"):
            grip = task.success.grip_s  # the grip reflex closes before the wrist rises
            s = min_jerk(max(el - grip, 0.0) / task.success.lift_s) if phase == "lift" else 1.0
            up = np.array([0.0, 0.0, task.success.lift_height * s])
            return Pose(self.grasp + up, self.quat)
        return Pose(self.grasp, self.quat)


class WristMotion:
    """Plans each task's :class:`WristPath` when it starts and gives the pose along it.

    ``target_joints(task)``: the task's target pose retargeted (None without data), which the
    grasp points 'pinch' and 'enclosure' are computed from. ``governor``: the clearance limit
    of :meth:`command` (None: the plan is commanded as it is).
    """

    def __init__(
        self,
        robot: SceneAware,
        extras: RobotExtras,
        target_joints: Callable[[Task], FloatArray | None],
        governor: ClearanceGovernor | None = None,
    ) -> None:
        self._robot = robot
        self._extras = extras
        self._target_joints = target_joints
        self._governor = governor
        self._points: dict[str, FloatArray] = {}  # task name -> its computed grasp point
        self.path: WristPath | None = None  # the running task's
        self._last: FloatArray | None = None  # the wrist position last commanded

    def start(self, task: Task) -> None:
        """Plan ``task``'s path from where the wrist is now (none for a robot without a
        commanded wrist: fingers only)."""
        start = self._extras.wrist_target()
        self.path = None if start is None else self._plan(task, start)
        self._last = None if start is None else np.asarray(start.position, float)

    def pose(self, task: Task | None, phase: str, el: float) -> Pose | None:
        """The wrist pose ``el`` seconds into ``phase`` of ``task`` (None: no wrist to move,
        or no task running)."""
        if self.path is None or task is None:
            return None
        return self.path.pose(task, phase, el)

    def command(self, task: Task | None, phase: str, el: float, dt: float) -> Pose | None:
        """The wrist pose to command now: :meth:`pose`, limited in the :data:`GOVERNED` phases
        by the hand's clearance (see the module docstring)."""
        planned = self.pose(task, phase, el)
        if planned is None:
            return None
        position = np.asarray(planned.position, float)
        if self._governor is not None and self._last is not None and phase in GOVERNED:
            # the wrist command places the hand frame, the floating base's origin
            wrist = typing.cast(Kinematic, self._robot).base_pose()[0]
            position = self._governor.limit_step(self._last, position, wrist, dt)
        self._last = position
        return Pose(position, planned.orientation)

    def grasp_point(self, task: Task) -> FloatArray:
        """The hand-frame point the task puts on the object's centre (before ``offset``)."""
        wp = task.wrist.grasp_point
        if not isinstance(wp, str):
            return np.asarray(wp, float)
        if task.name not in self._points:
            self._points[task.name] = self._computed_point(task, wp)
        return self._points[task.name]

    def _computed_point(self, task: Task, wp: str) -> FloatArray:
        ik: Any = self._extras.ik
        q = None if ik is None else self._target_joints(task)
        if q is None:
            raise ValueError(
                f"task {task.name!r}: grasp_point {wp!r} needs a robot with fingertip IK and data"
            )
        if wp == "pinch":
            tips = ik.forward(q)
            rows = [FINGER_NAMES.index(f) for f in task.success.fingers]
            return np.asarray(tips[rows].mean(axis=0), float)
        point, _ = enclosure_point(self._robot, q)
        return point

    def _plan(self, task: Task, start: Pose) -> WristPath:
        obj_pos, _ = self._robot.scene.pose(task.object)
        quat = quat_from_rpy(task.wrist.rpy)
        rot = quat_to_matrix(quat)
        point = self.grasp_point(task) + np.asarray(task.wrist.offset, float)
        grasp = obj_pos - rot @ point
        approach = grasp + np.asarray(task.wrist.approach, float)
        p0 = np.asarray(start.position, float)
        height = max(p0[2], approach[2], grasp[2] + task.wrist.clearance)
        pts = np.array([p0, [p0[0], p0[1], height], [approach[0], approach[1], height], approach])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        return WristPath(
            points=pts,
            cum=np.concatenate([[0.0], np.cumsum(seg)]),
            start_q=np.asarray(start.orientation, float),
            approach=approach,
            grasp=grasp,
            quat=quat,
        )
