"""What the ``subspace`` planner uses of its robot and embedder beyond what it declares.

Declared, and called directly: the Robot family's members (``joint_names``, ``joint_limits``,
``state``, ``reset``) and, for a config with tasks, the ``contacts`` and ``scene`` capabilities
(:meth:`~sparsectl.plugins.grasp.subspace.planner.SubspacePlanner.robot_capabilities`, checked
when a config is validated). The members here are optional for this planner: neither a family
base nor a capability of :mod:`sparsectl.capabilities` declares them, and without them the
planner does less instead of failing. Each is looked up here, once, when the planner opens,
rather than probed where it is used.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from sparsectl.types import FloatArray, Pose

__all__ = ["GraspMonitor", "RobotExtras", "FittedEmbedding"]


class GraspMonitor(Protocol):
    """What the planner reads and sets of the monitor ``robot.monitor_grasp(label)`` returns
    (:class:`sparsectl.plugins.robots.bullet.scene.GraspMonitor`)."""

    lift_m: float
    hold_s: float
    slip_m: float
    rest_z: float
    max_lift: float
    slip: float
    success: bool

    def metrics(self) -> dict[str, Any]: ...


class RobotExtras:
    """The robot's optional members.

    ``ik``: fingertip IK (the DLR/HIT hand's ``FingertipIK``). It retargets fingertip poses,
    computes the 'pinch' and 'enclosure' grasp points and draws the robot in the control space;
    without it the poses must be joint angles and those three are unavailable.

    ``monitor_grasp(label)``: a grasp outcome monitor for a scene object (the bullet robots);
    without one a task that reaches its hold phase counts as 'held' after ``hold_s``.

    :meth:`wrist_target`: where the robot's commanded wrist is; without one the planner moves
    the fingers only and places no wrist.
    """

    def __init__(self, robot: Any) -> None:
        self.ik: Any = getattr(robot, "ik", None)
        self.monitor_grasp: Callable[[str], GraspMonitor] | None = getattr(
            robot, "monitor_grasp", None
        )
        # the robot itself, not the pose: a reset moves the wrist back, so it is read anew
        # whenever a task starts
        self._wrist_robot = robot if hasattr(robot, "wrist_target") else None

    def wrist_target(self) -> Pose | None:
        """The commanded wrist pose now (None: a robot without a commanded wrist)."""
        return None if self._wrist_robot is None else self._wrist_robot.wrist_target


class FittedEmbedding:
    """The fitted embedder's optional attributes (fitted attributes end in ``_``, the
    scikit-learn convention the built-in embedders follow; the Embedder base declares none).

    ``poses`` (``X_fit_``): the training poses it was fitted on. Without them the feature count
    comes from ``to_pose``, named poses from the data's valid frames, no reach calibration is
    made, and ``interpolate: joints`` has no training poses to retarget (it blends poses).

    ``embedding`` (``embedding_``): their control points (N, 2), for warming the embedder up
    before the loop and for drawing the control space.
    """

    def __init__(self, embedder: Any) -> None:
        X = getattr(embedder, "X_fit_", None)
        self.poses: FloatArray | None = None if X is None else np.asarray(X, float)
        emb = getattr(embedder, "embedding_", None)
        self.embedding: FloatArray | None = None if emb is None else np.asarray(emb, float)
