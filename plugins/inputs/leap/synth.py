"""A seeded synthetic Leap stream: a kinematic right hand making seed 004's gestures.

The hand is a palm with five three-bone fingers (plus metacarpals) of adult proportions. Each
gesture sets flexion angles at the mcp, pip and dip joints (extended: a few degrees; curled:
about 80, 95 and 60 degrees; the thumb folds across the palm). A script of segments holds a
gesture (or no hand) for a while, moves the palm (still, a circle in the horizontal plane as in
seed 004's Fig. 14, or a line), and blends the joint angles into the next gesture over a
transition time. Measurement jitter is seed 004's (per-axis standard deviation 1.23 mm in x,
0.38 mm in y, 8.18 mm in z), applied as a common shift of the whole hand each frame, plus a small
independent noise per point. Frames are dropped at random. Everything comes from the caller's
numpy Generator, so a seed gives the same stream.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from sparsectl.plugins.inputs.leap.frame import JITTER_MM, LeapFrame, LeapHand
from sparsectl.plugins.inputs.leap.gesture_features import (
    GESTURE_NAMES,
    GESTURES,
    NO_HAND,
    REJECT,
)

__all__ = [
    "OFFSET_SHAPES",
    "Segment",
    "SynthConfig",
    "SyntheticLeap",
    "SynthSample",
    "hand_pose",
    "random_script",
]

MM = 1e-3

# bone lengths (metacarpal, proximal, intermediate, distal), mm; the thumb's metacarpal is the
# anatomical one (Leap reports a zero-length thumb metacarpal; a real one is kept here)
_BONES = np.array(
    [
        [40.0, 32.0, 0.0, 24.0],  # thumb: no intermediate phalanx
        [68.0, 39.0, 22.0, 16.0],
        [65.0, 44.0, 26.0, 17.0],
        [58.0, 41.0, 25.0, 17.0],
        [53.0, 32.0, 18.0, 15.0],
    ]
)
# carpal bases in the hand frame (towards thumb s, along the hand d), mm, palm centre at 0
_CARP = np.array([[20.0, -35.0], [14.0, -30.0], [2.0, -32.0], [-10.0, -30.0], [-20.0, -28.0]])
# direction of each finger in the (s, d) plane when straight, deg from d towards the thumb
_SPLAY = np.array([50.0, 8.0, 0.0, -7.0, -15.0])

# joint flexion (mcp, pip, dip) in degrees
_EXT = np.array([[5.0, 5.0, 5.0]] * 5)
_CURL = np.array([[40.0, 0.0, 40.0]] + [[80.0, 95.0, 60.0]] * 4)
_EXT[0] = [0.0, 0.0, 5.0]


def _pattern_flex(pattern: str) -> NDArray[np.float64]:
    ext = np.array([c == "1" for c in pattern])
    return np.where(ext[:, None], _EXT, _CURL)


def _offset_shapes() -> dict[str, NDArray[np.float64]]:
    """Hand shapes that are none of the nine, for training the reject output: every other
    extension pattern (``x<pattern>``) and shapes between extended and curled that people make
    without meaning a gesture (a claw, a relaxed hand, a pinch, the ok sign, a tap)."""
    nine = {g.pattern for g in GESTURES.values()}
    shapes = {
        f"x{p}": _pattern_flex(p) for p in (format(i, "05b") for i in range(32)) if p not in nine
    }
    half = np.array([[20.0, 10.0, 20.0]] + [[35.0, 55.0, 35.0]] * 4)
    shapes["claw"] = half
    shapes["relaxed"] = np.array([[10.0, 5.0, 15.0]] + [[25.0, 35.0, 20.0]] * 4)
    pinch = _pattern_flex("00000")
    pinch[0] = [25.0, 10.0, 25.0]
    pinch[1] = [45.0, 55.0, 30.0]
    shapes["pinch"] = pinch
    ok = _pattern_flex("00111")
    ok[:2] = pinch[:2]
    shapes["ok"] = ok
    tap = _pattern_flex("00000")
    tap[1] = [45.0, 10.0, 5.0]  # the index lowered from the mcp, straight: a key press
    shapes["tap"] = tap
    return shapes


OFFSET_SHAPES: dict[str, NDArray[np.float64]] = _offset_shapes()
"""Flexion (mcp, pip, dip in degrees, thumb first) of the shapes labelled :data:`REJECT`."""


def hand_pose(
    flex_deg: NDArray[np.float64],
    palm: NDArray[np.float64],
    rotation: NDArray[np.float64],
    scale: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Joint positions of the hand model (device frame, mm).

    Parameters
    ----------
    flex_deg : (5, 3) flexion at mcp, pip, dip per finger (thumb first), degrees.
    palm : (3,) palm centre, mm.
    rotation : (3, 3) columns are the hand's thumb side s, direction d and palm normal n.
    scale : hand size factor.

    Returns
    -------
    joints : (5, 5, 3) carp, mcp, pip, dip, btip; directions : (5, 3) distal bone directions.
    """
    s, d, n = rotation[:, 0], rotation[:, 1], rotation[:, 2]
    joints = np.empty((5, 5, 3))
    dirs = np.empty((5, 3))
    for f in range(5):
        a = math.radians(_SPLAY[f])
        u0 = math.cos(a) * d + math.sin(a) * s
        # fingers curl towards the palm normal; the thumb also sweeps across the palm
        b = n if f else (0.6 * n - 0.8 * s)
        b = b - np.dot(b, u0) * u0
        b /= np.linalg.norm(b)
        p = palm + scale * (_CARP[f, 0] * s + _CARP[f, 1] * d)
        joints[f, 0] = p
        p = p + scale * _BONES[f, 0] * u0
        joints[f, 1] = p
        phi = 0.0
        k = 2
        for bone in range(1, 4):
            phi += math.radians(flex_deg[f, bone - 1])
            u = math.cos(phi) * u0 + math.sin(phi) * b
            p = p + scale * _BONES[f, bone] * u
            if _BONES[f, bone] == 0.0:
                continue
            joints[f, k] = p
            k += 1
            dirs[f] = u
        if k == 4:  # the thumb: Leap's convention of a zero-length metacarpal
            joints[f, 1:] = np.vstack([joints[f, 0], joints[f, 1], joints[f, 2], joints[f, 3]])
    return joints, dirs


def _rotation(yaw: float, pitch: float, roll: float) -> NDArray[np.float64]:
    """Hand axes (s, d, n) for a right hand, palm down, fingers away from the user, then rotated."""
    # rest: thumb side -x, direction -z, normal -y
    base = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]).T
    cy, sy, cp, sp, cr, sr = (
        math.cos(yaw),
        math.sin(yaw),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(roll),
        math.sin(roll),
    )
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])  # about the vertical y axis
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return np.asarray(ry @ rx @ rz @ base, dtype=np.float64)


class Segment(BaseModel):
    """One piece of a synthetic script."""

    model_config = ConfigDict(extra="forbid")

    gesture: str = Field(
        description="G1..G9, G21 for no hand in view, or a shape that is none of the nine "
        "(a key of OFFSET_SHAPES: claw, relaxed, pinch, ok, tap, x<pattern>)."
    )
    duration_s: float = Field(gt=0, le=600, description="How long the segment lasts (s).")
    motion: Literal["still", "circle", "line", "down"] = Field(
        "still",
        description="Palm path during the segment: circle (seed 004 Fig. 14), line (back and "
        "forth), down (lowered by radius_mm over period_s, then still).",
    )
    radius_mm: float = Field(
        40.0, ge=0, le=500, description="Circle radius, half line length, or descent (mm)."
    )
    period_s: float = Field(4.0, gt=0, le=60, description="Time of one circle / back-and-forth.")
    yaw_rate_dps: float = Field(
        0.0, ge=-90, le=90, description="Hand rotation about the vertical axis (deg/s)."
    )
    pitch_deg: float = Field(
        0.0, ge=-80, le=80, description="Hand pitch (negative: fingers down, to point at a table)."
    )
    roll_deg: float = Field(
        0.0, ge=-90, le=90, description="Hand roll about its direction (positive: thumb up)."
    )
    offset_mm: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Constant palm offset during this segment (mm, device frame)."
    )


class SynthConfig(BaseModel):
    """Parameters of the synthetic stream (a nested part of the leap plugin's config)."""

    model_config = ConfigDict(extra="forbid")

    rate_hz: float = Field(60.0, gt=0, le=1000, description="Frame rate (seed 004: 60 Hz).")
    script: list[Segment] | None = Field(
        None, description="Segments in order; None: a random script (see n_segments)."
    )
    n_segments: int = Field(24, ge=1, le=10000, description="Segments of a random script.")
    hold_s: tuple[float, float] = Field(
        (0.8, 2.0), description="Range of a random segment's duration (s)."
    )
    no_hand_prob: float = Field(
        0.1, ge=0, le=1, description="Chance a random segment is a no-hand period."
    )
    offset_prob: float = Field(
        0.0, ge=0, le=1, description="Chance a random segment is a shape of none of the nine."
    )
    pose_range_deg: float = Field(
        0.0,
        ge=0,
        le=90,
        description="Random segments: the hand pitched and rolled by up to this much.",
    )
    transition_s: float = Field(
        0.25, ge=0, le=5, description="Joint angles blend into the next gesture over this time."
    )
    jitter_mm: tuple[float, float, float] = Field(
        JITTER_MM, description="Per-axis std of the common hand jitter, x y z (mm; seed 004)."
    )
    point_noise_mm: float = Field(
        0.5, ge=0, le=20, description="Independent noise std of every point (mm)."
    )
    drop_prob: float = Field(0.02, ge=0, lt=1, description="Chance a frame is dropped.")
    angle_noise_deg: float = Field(
        6.0, ge=0, le=30, description="Per-segment variation of each joint angle (deg, std)."
    )
    palm_mm: tuple[float, float, float] = Field(
        (0.0, 200.0, 0.0), description="Mean palm position in the device frame (mm)."
    )
    repeat: bool = Field(False, description="Start the script again when it ends.")


@dataclass
class SynthSample:
    """A generated frame with its ground truth (None frame: dropped)."""

    t: float
    label: str  # gesture name, NO_HAND, or '' in a transition
    frame: LeapFrame | None
    true_palm: NDArray[np.float64] | None = None  # (3,) m
    true_tips: NDArray[np.float64] | None = None  # (5, 3) m
    true_yaw: float = 0.0
    meta: dict[str, float] = field(default_factory=dict)


def random_script(cfg: SynthConfig, rng: np.random.Generator) -> list[Segment]:
    """A random sequence of gestures (no immediate repeats) with no-hand periods mixed in."""
    out: list[Segment] = []
    prev = ""
    for _ in range(cfg.n_segments):
        if rng.random() < cfg.no_hand_prob and prev != NO_HAND:
            name = NO_HAND
        elif cfg.offset_prob and rng.random() < cfg.offset_prob:
            shapes = sorted(OFFSET_SHAPES)
            name = shapes[int(rng.integers(len(shapes)))]
        else:
            choices = [g for g in GESTURE_NAMES if g != prev]
            name = str(choices[int(rng.integers(len(choices)))])
        motion = ("still", "circle", "line")[int(rng.integers(3))]
        # drawn only when asked for, so the streams of existing seeds stay as they were
        pose = rng.uniform(-1, 1, 2) * cfg.pose_range_deg if cfg.pose_range_deg else (0.0, 0.0)
        out.append(
            Segment(
                gesture=name,
                duration_s=float(rng.uniform(*cfg.hold_s)),
                motion=motion,
                radius_mm=float(rng.uniform(10, 50)),
                period_s=float(rng.uniform(2, 6)),
                yaw_rate_dps=float(rng.uniform(-20, 20)),
                pitch_deg=float(pose[0]),
                roll_deg=float(pose[1]),
            )
        )
        prev = name
    return out


class SyntheticLeap:
    """Generates :class:`SynthSample` frames at ``cfg.rate_hz`` from a script.

    Parameters
    ----------
    cfg : the stream's parameters.
    rng : the seeded generator everything random comes from.
    """

    def __init__(self, cfg: SynthConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.script: Sequence[Segment] = cfg.script or random_script(cfg, rng)
        for seg in self.script:
            if seg.gesture not in GESTURES and seg.gesture not in OFFSET_SHAPES:
                if seg.gesture != NO_HAND:
                    raise ValueError(
                        f"unknown gesture {seg.gesture!r} in the script (use G1..G9, "
                        f"{NO_HAND} or a shape of OFFSET_SHAPES)"
                    )
        self._starts = np.cumsum([0.0] + [s.duration_s for s in self.script])
        self.duration = float(self._starts[-1])
        self._flex = [self._segment_flex(s) for s in self.script]
        self._index = 0
        self._hand_id = 1
        # the palm path is continuous across segments: integrate each segment's displacement
        self._palm_offset = np.zeros(3)
        self._yaw = 0.0

    def _segment_flex(self, seg: Segment) -> NDArray[np.float64]:
        if seg.gesture == NO_HAND:
            return _CURL.copy()
        if seg.gesture in OFFSET_SHAPES:
            base = OFFSET_SHAPES[seg.gesture]
        else:
            base = _pattern_flex(GESTURES[seg.gesture].pattern)
        noise = self.rng.normal(0.0, self.cfg.angle_noise_deg, size=(5, 3))
        return np.clip(base + noise, -5.0, 110.0)

    def __len__(self) -> int:
        return int(math.floor(self.duration * self.cfg.rate_hz))

    def _segment_at(self, t: float) -> int:
        k = int(np.searchsorted(self._starts, t, side="right")) - 1
        return min(k, len(self.script) - 1)

    @staticmethod
    def _path(seg: Segment, tau: float) -> NDArray[np.float64]:
        """Palm displacement (mm) at time tau into a segment (zero at tau = 0)."""
        if seg.motion == "circle":
            w = 2 * math.pi / seg.period_s
            return seg.radius_mm * np.array([math.cos(w * tau) - 1.0, 0.0, math.sin(w * tau)])
        if seg.motion == "line":
            w = 2 * math.pi / seg.period_s
            return seg.radius_mm * np.array([math.sin(w * tau), 0.0, 0.0])
        if seg.motion == "down":
            return np.array([0.0, -seg.radius_mm * min(tau / seg.period_s, 1.0), 0.0])
        return np.zeros(3)

    def sample(self, i: int) -> SynthSample:
        """Frame number i (time i / rate). Samples must be requested in increasing order."""
        cfg = self.cfg
        t = i / cfg.rate_hz
        k = self._segment_at(t)
        while self._index < k:  # carry the palm's end position into the next segment
            seg = self.script[self._index]
            self._palm_offset = self._palm_offset + self._path(seg, seg.duration_s)
            self._yaw += math.radians(seg.yaw_rate_dps) * seg.duration_s
            self._index += 1
        seg = self.script[k]
        tau = t - self._starts[k]
        palm_mm = (
            np.asarray(cfg.palm_mm)
            + self._palm_offset
            + self._path(seg, tau)
            + np.asarray(seg.offset_mm)
        )
        yaw = self._yaw + math.radians(seg.yaw_rate_dps) * tau
        # blend from the previous gesture's angles at the start of the segment
        flex = self._flex[k]
        label = REJECT if seg.gesture in OFFSET_SHAPES else seg.gesture
        if k > 0 and cfg.transition_s > 0 and tau < cfg.transition_s:
            prev = self.script[k - 1]
            if prev.gesture != NO_HAND and seg.gesture != NO_HAND:
                a = tau / cfg.transition_s
                flex = (1 - a) * self._flex[k - 1] + a * flex
                label = ""
        drop = self.rng.random() < cfg.drop_prob
        jitter = self.rng.normal(0.0, 1.0, 3) * np.asarray(cfg.jitter_mm)
        if seg.gesture == NO_HAND:
            frame = LeapFrame(id=i, timestamp=t, hands=[])
            return SynthSample(t, NO_HAND, None if drop else frame, true_yaw=yaw)
        rot = _rotation(yaw, math.radians(seg.pitch_deg), math.radians(seg.roll_deg))
        joints, dirs = hand_pose(flex, palm_mm, rot)
        noisy = joints + jitter + self.rng.normal(0.0, cfg.point_noise_mm, joints.shape)
        palm_noisy = palm_mm + jitter + self.rng.normal(0.0, cfg.point_noise_mm, 3)
        ext = np.asarray(flex.sum(axis=1) < np.array([40.0, 90.0, 90.0, 90.0, 90.0]))
        hand = LeapHand(
            id=self._hand_id,
            type="right",
            palm_position=palm_noisy * MM,
            palm_normal=rot[:, 2].copy(),
            direction=rot[:, 1].copy(),
            grab_strength=float(np.clip(flex[1:].sum() / (4 * 235.0), 0, 1)),
            present=np.ones(5, bool),
            tips=noisy[:, 4] * MM,
            tip_directions=dirs,
            extended=ext,
            joints=noisy * MM,
        )
        frame = LeapFrame(id=i, timestamp=t, hands=[hand])
        return SynthSample(
            t,
            label,
            None if drop else frame,
            true_palm=palm_mm * MM,
            true_tips=joints[:, 4] * MM,
            true_yaw=yaw,
        )

    def samples(self) -> list[SynthSample]:
        """All frames of the script, in order (dropped ones with frame None)."""
        return [self.sample(i) for i in range(len(self))]
