"""The fingers of the ``subspace`` planner: control points -> filtered joint targets.

:class:`FingerTargets` is the cursor-to-posture retargeting: the embedder's blend of the
retargeted training poses (or the retargeted blend of the poses, ``interpolate``), and the
postures a task holds instead of the user's (the open hand on the way to the object, the grip
reflex once grasped). :class:`JointFilter` smooths and rate-limits what comes out. The fingertip
retargeting itself is :mod:`sparsectl.plugins.grasp.subspace.retarget`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from sparsectl.plugins.grasp.subspace.calibration import (
    HandCalibration,
    fit_hand,
    recorded_hand_points,
)
from sparsectl.plugins.grasp.subspace.extras import FittedEmbedding
from sparsectl.plugins.grasp.subspace.retarget import HandRetargeter, make_retargeter
from sparsectl.plugins.grasp.subspace.tasks import FINGER_NAMES, Task, named_pose
from sparsectl.types import FloatArray, PoseSequence

if TYPE_CHECKING:
    from sparsectl.plugin import Robot
    from sparsectl.plugins.grasp.subspace.planner import SubspacePlanner

__all__ = ["FingerTargets", "JointFilter", "pinch_weight"]


def pinch_weight(task: Task | None) -> float | None:
    """The retargeting's pinch weight a task holds (None: from the pose itself)."""
    return 1.0 if task is not None and task.pinch else None


def recorded_hand(
    config: SubspacePlanner.Config, data: PoseSequence | None
) -> tuple[HandCalibration | None, str | None]:
    """The human hand calibrated from the training recording's markers, and why not where it
    is not. None where the retargeting takes the data's frame as the hand's and the knuckles
    from ``human_knuckles`` or the synthetic hand model: ``human_hand: model``, knuckles given
    in the config, data the hand model generated itself (its frame and knuckles are the
    model's, exactly), or data without the recording's markers (``auto``; ``fit`` then is an
    error). ``auto`` on a recording the fit cannot take (a marker map without proximal-phalanx
    markers, a finger that never flexes) falls back to the model's hand, with the reason: the
    run goes on and says so; ``fit`` raises it."""
    if config.human_hand == "model" or config.human_knuckles is not None or data is None:
        return None, None
    meta = data.meta
    recorded = (
        meta.get("markers") is not None
        and meta.get("feature") == "fingertips"
        and meta.get("source") != "synthetic-hand"
    )
    if config.human_hand == "auto" and not recorded:
        return None, None
    try:
        tips, middles = recorded_hand_points(data)
        mask = np.asarray(data.mask, bool)
        return fit_hand(tips[mask], middles[mask]), None
    except ValueError as exc:
        if config.human_hand == "fit":
            raise
        return None, str(exc)


def human_knuckles(points: list[tuple[float, float, float]] | None) -> FloatArray:
    """The human knuckles (thumb CMC, index/middle/ring MCP) the reach calibration measures
    from: the config's, else the synthetic hand model's."""
    if points is not None:
        if len(points) != 4:
            raise ValueError("human_knuckles needs 4 points: thumb, index, middle, ring")
        return np.asarray(points, float)
    # imported here: only this default needs the datasets package
    from sparsectl.plugins.datasets.hand_model import HAND_DIGITS

    return np.array([HAND_DIGITS[d].base for d in FINGER_NAMES], float)


class FingerTargets:
    """Control points -> the robot hand's joint targets, before filtering.

    Everything that costs time is done here, when the planner opens, not in the loop: the
    retargeting's reach calibration and pinch points, the retargeted training poses, and one
    blend to warm the embedder's lazy structures (hull, trees) up.
    """

    def __init__(
        self,
        config: SubspacePlanner.Config,
        robot: Robot[Any],
        embedder: Any,  # the embedders package's to_pose(z, values=...), beyond the family's
        data: PoseSequence | None,
        ik: Any,
        fit: FittedEmbedding,
    ) -> None:
        self._robot = robot
        self._embedder = embedder
        self._data = data
        self._fit = fit
        self._squeeze_rad = config.squeeze_rad
        n_feat = int(
            fit.poses.shape[1]
            if fit.poses is not None
            else np.asarray(embedder.to_pose(np.zeros(2))).shape[-1]
        )
        self.retarget = make_retargeter(
            robot,
            ik,
            n_feat,
            factor=config.retarget_factor,
            pinch_closed=config.pinch_closed,
            pinch_open=config.pinch_open,
            contact_gap=config.contact_gap,
        )
        self.hand: HandCalibration | None = None  # the recording's hand, when calibrated
        self.hand_not_fitted: str | None = None  # why 'auto' fell back to the model's hand
        if isinstance(self.retarget, HandRetargeter):
            if config.calibrate and fit.poses is not None:
                self.hand, self.hand_not_fitted = recorded_hand(config, data)
                if self.hand is None and config.reach == "length":
                    raise ValueError(
                        "reach 'length' needs the hand fitted from the recording (human_hand "
                        "fit or auto on recorded markers, no human_knuckles)"
                    )
                if self.hand is None:
                    self.retarget.calibrate(fit.poses, human_knuckles(config.human_knuckles))
                else:
                    self.retarget.calibrate(
                        fit.poses,
                        self.hand.knuckles,
                        rotation=self.hand.rotation,
                        lengths=None if config.reach == "range" else self.hand.lengths,
                    )
            self.retarget.pinch_points()
        # interpolate: joints blends these; None: the blended pose is retargeted
        self._table: FloatArray | None = (
            np.array([self.retarget(x) for x in fit.poses])
            if config.interpolate == "joints" and fit.poses is not None
            else None
        )
        self._held: dict[str, FloatArray] = {}  # task name -> its open hand, made on first use
        self.user_q: FloatArray | None = None  # the targets of the user's latest control point
        if fit.embedding is not None and len(fit.embedding):
            self.for_point(fit.embedding.mean(axis=0), None)

    def for_point(self, z: FloatArray, task: Task | None) -> FloatArray:
        """The unfiltered joint targets of one control point while ``task`` runs (a pinch task
        keeps the thumb and index on the pinch line): the embedder's blend of the retargeted
        training poses, or the retargeted blend of the poses (``interpolate``)."""
        z = np.asarray(z, float)
        w = pinch_weight(task)
        # a pinch task retargets the blended pose: only that keeps its thumb and index on the
        # pinch line (a blend of joint angles leaves it, and in simulated eraser pinches it
        # slipped or dropped 2 of 10 times instead of 0)
        if self._table is not None and w is None:
            return cast(FloatArray, self._embedder.to_pose(z, values=self._table))
        return self.retarget(self._embedder.to_pose(z), pinch_weight=w)

    def follow(self, z: FloatArray, task: Task | None) -> None:
        """The user moved the cursor to ``z``: their targets are that point's."""
        self.user_q = self.for_point(z, task)

    def wanted(self, task: Task | None, phase: str) -> FloatArray | None:
        """The targets the hand goes to now (None: no cursor event yet): the user's, or what
        the task holds instead (the open hand until the grasp pose, the squeezed grip once
        the grasp condition held)."""
        if task is None:
            return self.user_q
        if task.approach.hand in ("open", "pinch-open") and phase in ("transit", "approach"):
            return self.open_hand(task)
        if self.user_q is not None and self._squeeze(task) > 0 and phase in ("lift", "hold"):
            return self.squeezed(task, self.user_q)
        return self.user_q

    def target_joints(self, task: Task) -> FloatArray | None:
        """The task's target pose retargeted as the task holds it (None: no data to name
        poses in)."""
        if self._data is None:
            return None
        return self.retarget(self._named_pose(task.target), pinch_weight=pinch_weight(task))

    def open_hand(self, task: Task) -> FloatArray:
        """The hand held while the wrist moves to the object (``approach.hand``)."""
        if task.name not in self._held:
            self._held[task.name] = (
                self._pinch_open(task) if task.approach.hand == "pinch-open" else self._open(task)
            )
        return self._held[task.name].copy()

    def squeezed(self, task: Task, q: FloatArray) -> FloatArray:
        """The user's joint targets with the task's fingers flexed ``squeeze_rad`` further."""
        out = q.copy()
        for k, name in enumerate(self._robot.joint_names):
            finger, _, joint = name.partition("_")
            if finger in task.success.fingers and joint in ("prox", "mid"):
                out[k] += self._squeeze(task)
        return self._clip(out)

    def _squeeze(self, task: Task) -> float:
        return self._squeeze_rad if task.squeeze_rad is None else task.squeeze_rad

    def _named_pose(self, name: str) -> FloatArray:
        assert self._data is not None  # callers check: poses are named in the data
        return named_pose(self._data, name, self._fit.poses)

    def _clip(self, q: FloatArray) -> FloatArray:
        lim = np.asarray(self._robot.joint_limits, float)
        return np.clip(q, lim[:, 0], lim[:, 1])

    def _open(self, task: Task) -> FloatArray:
        """``open_joints`` (others 0), the thumb where the target pose puts it if asked."""
        names = list(self._robot.joint_names)
        q = np.zeros(len(names))
        for name, value in task.approach.open_joints.items():
            if name not in names:
                raise ValueError(f"task {task.name!r}: open_joints names unknown joint {name!r}")
            q[names.index(name)] = value
        if task.approach.thumb == "target" and self._data is not None:
            qt = self.retarget(self._named_pose(task.target))
            thumb = [i for i, n in enumerate(names) if n.startswith("thumb")]
            q[thumb] = qt[thumb]
        return self._clip(q)

    def _pinch_open(self, task: Task) -> FloatArray:
        """The task's target pose with the thumb and index tips ``open_gap`` apart."""
        rt = self.retarget
        if self._data is None or not isinstance(rt, HandRetargeter):
            raise ValueError(
                f"task {task.name!r}: hand 'pinch-open' needs data and fingertip retargeting"
            )
        t = rt.targets(self._named_pose(task.target))
        mid = 0.5 * (t[0] + t[1])
        axis = np.array([1.0, 0.0, 0.0])  # the hand's thumb-index opposition axis
        half = 0.5 * task.approach.open_gap
        t[0], t[1] = mid - axis * half, mid + axis * half
        q, _ = rt.solve(t)
        return q


class JointFilter:
    """A first-order low-pass (time constant ``smoothing_s``) and then a rate limit
    (``max_joint_speed``) of the joint targets: no step from a jittery cursor, no violent pose
    change from a small cursor move, whatever the map does.

    It starts from the robot's joints (``start()``) at the first targets and after
    :meth:`reset`.
    """

    def __init__(
        self, smoothing_s: float, max_joint_speed: float, start: Callable[[], FloatArray]
    ) -> None:
        self._tau = smoothing_s
        self._speed = max_joint_speed
        self._start = start
        self._smooth: FloatArray | None = None
        self.command: FloatArray | None = None  # the targets last sent
        self.jumps: list[float] = []  # the largest joint step of every filtered tick

    def reset(self) -> None:
        """Start over from the robot's joints (they were reset)."""
        self._smooth = self.command = None

    def __call__(self, raw: FloatArray | None, dt: float) -> FloatArray | None:
        if raw is None:
            return None
        if self._smooth is None or self.command is None:
            start = self._start()
            self._smooth = start.copy()
            self.command = start.copy()
        a = 1.0 if self._tau <= 0 else 1.0 - math.exp(-dt / self._tau)
        self._smooth = self._smooth + a * (raw - self._smooth)
        lim = self._speed * dt
        step = np.clip(self._smooth - self.command, -lim, lim)
        self.command = self.command + step
        self.jumps.append(float(np.abs(step).max()))
        return self.command.copy()
