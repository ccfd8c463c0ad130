"""The messages that pass between plugins.

Small frozen dataclasses with documented numpy shapes, SI units (metres, radians, seconds,
newtons). Events flow from input devices to grasp planners; commands from planners to robots;
estimates from perception to planners. `PoseSequence` is what datasets hand to embedders.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def _array(value: object, shape: tuple[int | None, ...], name: str) -> FloatArray:
    """Convert to a float64 array and check its shape (None matches any length)."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != len(shape) or any(
        s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)
    ):
        want = "x".join("N" if s is None else str(s) for s in shape) or "scalar"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    return arr


# --------------------------------------------------------------------------- geometry


@dataclass(frozen=True, eq=False, slots=True)
class Pose:
    """A rigid pose: position (3,) in metres and orientation as a unit quaternion (x, y, z, w)."""

    position: FloatArray
    orientation: FloatArray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _array(self.position, (3,), "Pose.position"))
        q = _array(self.orientation, (4,), "Pose.orientation")
        n = float(np.linalg.norm(q))
        if not np.isfinite(n) or n < 1e-9:
            raise ValueError("Pose.orientation must be a non-zero finite quaternion")
        object.__setattr__(self, "orientation", q / n)


# --------------------------------------------------------------------------- input events


@dataclass(frozen=True, eq=False, slots=True)
class Event:
    """Base of everything an input device emits; `t` is simulated time in seconds."""

    t: float


@dataclass(frozen=True, eq=False, slots=True)
class CursorEvent(Event):
    """A point in the 2D control space (embedding coordinates), e.g. from a mouse or a decoder.

    `z` has shape (2,). `click` marks a discrete target selection (seed 000's click mode).
    `reset` is the person's request to start the current trial over (the mouse window's r
    key): a planner with trials restarts the one running, the others may ignore it.
    """

    z: FloatArray
    click: bool = False
    reset: bool = False

    def __post_init__(self) -> None:
        z = _array(self.z, (2,), "CursorEvent.z")
        if not np.all(np.isfinite(z)):
            raise ValueError("CursorEvent.z must be finite")
        object.__setattr__(self, "z", z)


@dataclass(frozen=True, eq=False, slots=True)
class HandFrameEvent(Event):
    """One tracked hand (Leap-style), converted to metres in the device frame.

    palm_position, palm_normal, direction: (3,); fingertips: (5, 3) thumb..little (NaN when not
    seen); grab and pinch strengths in [0, 1].
    """

    palm_position: FloatArray
    palm_normal: FloatArray
    direction: FloatArray
    fingertips: FloatArray
    grab_strength: float = 0.0
    pinch_strength: float = 0.0
    joints: FloatArray | None = None  # (5, 4, 3) carp/mcp/pip/dip positions when known


@dataclass(frozen=True, eq=False, slots=True)
class GestureEvent(Event):
    """A classified gesture label (e.g. 'G1') with the classifier's confidence in [0, 1]."""

    gesture: str
    confidence: float = 1.0


@dataclass(frozen=True, eq=False, slots=True)
class DecisionEvent(Event):
    """A discrete motion decision (e.g. from an sEMG decoder): label, confidence, onset time."""

    label: str
    confidence: float = 1.0
    onset: float | None = None


# --------------------------------------------------------------------------- robot side


@dataclass(frozen=True, eq=False, slots=True)
class RobotCommand:
    """What a planner asks of a robot for one tick; every part is optional.

    joint_targets: (n_joints,) position targets; wrist: a pose for a floating base / end effector;
    gripper: opening in metres.
    """

    joint_targets: FloatArray | None = None
    wrist: Pose | None = None
    gripper: float | None = None


@dataclass(frozen=True, eq=False, slots=True)
class RobotState:
    """A robot's state at time t: joint positions and velocities (n_joints,), contacts per link."""

    t: float
    q: FloatArray
    qd: FloatArray
    contacts: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True, eq=False, slots=True)
class ObjectEstimate:
    """An object found by perception: name, pose in the world frame, confidence in [0, 1]."""

    name: str
    pose: Pose
    confidence: float = 1.0


# --------------------------------------------------------------------------- datasets


@dataclass(frozen=True, eq=False)
class PoseSequence:
    """Hand-pose data for fitting an embedder.

    Attributes
    ----------
    poses : (N, D) float array of features per frame (metres where they are positions).
    times : (N,) seconds, non-decreasing.
    mask : (N,) bool, True where the frame is valid (e.g. no marker missing).
    labels : (N,) str array of motion labels ('' where unknown).
    feature_names : D names, one per column.
    meta : free-form facts about the source (file, rate, marker names, ...).
    segments : (N,) int ids of the recording segments (trials, files) the frames belong to;
        each segment is one contiguous run of frames. Consecutive frames of different segments
        are not temporally adjacent: no temporal edge, window or line joins them. None: one
        segment (all zeros).
    """

    poses: FloatArray
    times: FloatArray
    mask: NDArray[np.bool_] | None = None
    labels: NDArray[np.str_] | None = None
    feature_names: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)
    segments: NDArray[np.int64] | None = None

    kind: ClassVar[str] = "pose-sequence"

    def __post_init__(self) -> None:
        poses = np.asarray(self.poses, dtype=np.float64)
        if poses.ndim != 2:
            raise ValueError(
                f"PoseSequence.poses must be 2-D (frames x features), got {poses.shape}"
            )
        n = poses.shape[0]
        times = _array(self.times, (n,), "PoseSequence.times")
        mask = np.ones(n, bool) if self.mask is None else np.asarray(self.mask, bool)
        labels = np.full(n, "", dtype=object) if self.labels is None else np.asarray(self.labels)
        if mask.shape != (n,) or labels.shape != (n,):
            raise ValueError("PoseSequence.mask and labels must have one entry per frame")
        segments = np.zeros(n, np.int64) if self.segments is None else np.asarray(self.segments)
        if segments.shape != (n,) or (n and segments.dtype.kind not in "iu"):
            raise ValueError("PoseSequence.segments must be one integer id per frame")
        segments = segments.astype(np.int64)
        if n and len(np.unique(segments)) != int(np.count_nonzero(np.diff(segments))) + 1:
            raise ValueError("PoseSequence.segments: each segment must be one contiguous run")
        object.__setattr__(self, "segments", segments)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "labels", labels.astype(str))

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    @property
    def n_segments(self) -> int:
        """How many segments (trials, files) the frames come from."""
        assert self.segments is not None
        return int(np.count_nonzero(np.diff(self.segments))) + 1 if len(self) else 0

    def content_hash(self) -> str:
        """A hash of the numbers and labels (what the fit cache keys on)."""
        import hashlib

        h = hashlib.sha256()
        for arr in (self.poses, self.times, self.mask):
            a = np.ascontiguousarray(arr)
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
        if self.labels is not None:
            h.update("\x00".join(self.labels.tolist()).encode())
        h.update("\x00".join(self.feature_names).encode())
        graph = self.meta.get("neighbourhood_graph")
        if graph is not None:  # graph-based embedders fit on it: part of the data
            g = graph.tocsr()
            h.update(b"graph" + str(g.shape).encode())
            for a in (g.indptr, g.indices, g.data):
                h.update(np.ascontiguousarray(a).tobytes())
        if self.n_segments > 1:  # one segment hashes as before segments existed
            assert self.segments is not None
            h.update(b"segments")
            h.update(np.ascontiguousarray(self.segments).tobytes())
        return h.hexdigest()
