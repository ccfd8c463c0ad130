"""The nine gestures of seed 004 and the features the classifier reads from a hand.

Seed 004 (Fig. 4) classifies nine static gestures G1..G9 from the bending angles of the fingers;
``G21`` is its label for "no hand seen". The paper's text fixes G1 (index pointing, indicates),
G2 (fist, enters mapping), G3 (ends mapping) and G4 (open hand, opens the gripper); the figure
is not legible in the text we have, so G3 and G5..G9 are chosen here as distinct extension
patterns of the counting/sign gestures its references use (see docs/leap.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sparsectl.plugins.inputs.leap.frame import LeapHand

__all__ = [
    "GESTURES",
    "GESTURE_NAMES",
    "INERT_GESTURES",
    "FEATURE_SETS",
    "skeleton_fingers",
    "NO_HAND",
    "REJECT",
    "N_SHAPE_FEATURES",
    "hand_axes",
    "shape_features",
    "tracking_failure",
    "row_tracking_failure",
    "Gesture",
    "N_FEATURES",
    "bending_angles",
    "hand_features",
    "sparse_hand_features",
    "N_SPARSE_FEATURES",
    "gesture_of_pattern",
]

NO_HAND = "G21"
"""Seed 004's label for frames without a hand (the robot holds its pose)."""

REJECT = "none"
"""The classifier's output for a hand shape that is none of the nine: the state machine has no
transition for it, so an unknown shape never changes the robot's mode."""


@dataclass(frozen=True)
class Gesture:
    """A static hand shape: name, what it means, and which fingers are extended (thumb first)."""

    name: str
    description: str
    extended: tuple[bool, bool, bool, bool, bool]

    @property
    def pattern(self) -> str:
        """The extension pattern as '01000' (thumb first), as the LeapGesture file names."""
        return "".join("1" if e else "0" for e in self.extended)


def _g(name: str, description: str, pattern: str) -> Gesture:
    return Gesture(name, description, tuple(c == "1" for c in pattern))  # type: ignore[arg-type]


GESTURES: dict[str, Gesture] = {
    g.name: g
    for g in (
        _g("G1", "index pointing: indicates the object, then the target", "01000"),
        _g("G2", "fist: enters the mapping state", "00000"),
        _g("G3", "victory (index + middle): leaves the mapping state", "01100"),
        _g("G4", "open hand: opens the gripper", "11111"),
        _g("G5", "thumb up", "10000"),
        _g("G6", "three fingers (index, middle, ring)", "01110"),
        _g("G7", "four fingers, thumb folded", "01111"),
        _g("G8", "L shape (thumb + index)", "11000"),
        _g("G9", "call sign (thumb + pinky)", "10001"),
    )
}
"""The nine gestures in label order."""

GESTURE_NAMES: tuple[str, ...] = tuple(GESTURES)

INERT_GESTURES: tuple[str, ...] = ("G5", "G6", "G7", "G8", "G9")
"""The gestures that no state of seed 004's machine acts on ("other gestures caused the robot
to remain in the recognition state", its section 2.3.1): G1 indicates, G2 maps, G3 ends, G4
opens the gripper. A decision rule may ask less evidence of these (``inert_min_confidence``)."""

N_FEATURES = 10
"""Five bending angles (rad) then five extension flags (0/1), thumb first."""

# An unseen finger of the old SDKs is one it could not see, which in practice is a curled one.
_UNSEEN_BEND = math.pi


def gesture_of_pattern(pattern: str) -> str | None:
    """The gesture whose extension pattern is ``pattern`` ('01000' -> 'G1'), or None."""
    for g in GESTURES.values():
        if g.pattern == pattern:
            return g.name
    return None


def _angle(u: NDArray[np.float64], v: NDArray[np.float64]) -> float:
    nu = float(np.linalg.norm(u))
    nv = float(np.linalg.norm(v))
    if nu < 1e-9 or nv < 1e-9:
        return 0.0
    c = float(np.dot(u, v)) / (nu * nv)
    return math.acos(min(1.0, max(-1.0, c)))


def bending_angles(hand: LeapHand) -> NDArray[np.float64]:
    """Total bending angle of each finger (rad): the sum of its joint angles.

    With joint positions (carp, mcp, pip, dip, btip), the bending of a finger is the sum of the
    angles between consecutive bone directions at mcp, pip and dip (0 for a straight finger,
    about 4 rad for a fist); bones of zero length (the Leap thumb's metacarpal) are skipped.
    Without joints, the angle between the finger's pointing direction and the hand's direction
    stands in (what the old SDKs allow). Unseen fingers get pi.
    """
    out = np.full(5, _UNSEEN_BEND)
    joints = hand.joints
    full = hand.present & np.isfinite(joints).all(axis=(1, 2))
    if full.any():
        bones = np.diff(joints[full], axis=1)  # (k, 4, 3): metacarpal, proximal, ...
        norm = np.linalg.norm(bones, axis=2)
        ok = norm > 1e-6
        unit = bones / np.where(ok, norm, 1.0)[..., None]
        cos = np.clip(np.einsum("kij,kij->ki", unit[:, :-1], unit[:, 1:]), -1.0, 1.0)
        # a zero-length bone (the Leap thumb's metacarpal) adds no angle
        ang = np.where(ok[:, :-1] & ok[:, 1:], np.arccos(cos), 0.0)
        out[full] = ang.sum(axis=1)
    for f in np.flatnonzero(hand.present & ~full):
        pts = joints[f]
        good = np.all(np.isfinite(pts), axis=1)
        if good.sum() >= 3:
            bones = np.diff(pts[good], axis=0)
            bones = bones[np.linalg.norm(bones, axis=1) > 1e-6]
            out[f] = sum(_angle(bones[i], bones[i + 1]) for i in range(len(bones) - 1))
        elif np.all(np.isfinite(hand.tip_directions[f])):
            out[f] = _angle(hand.tip_directions[f], hand.direction)
        else:
            out[f] = 0.0 if hand.extended[f] else _UNSEEN_BEND
    return out


def hand_features(hand: LeapHand) -> NDArray[np.float64]:
    """The classifier's input for one hand: (10,) bending angles (rad) then extension flags."""
    flags = (hand.present & hand.extended).astype(np.float64)
    return np.concatenate([bending_angles(hand), flags])


N_SPARSE_FEATURES = 20


def sparse_hand_features(hand: LeapHand) -> NDArray[np.float64]:
    """Features for old-SDK frames that list only the visible fingers, without joints: (20,).

    Those frames carry no joints and no finger identity, so the bending angles of
    :func:`hand_features` are proxies and the naming of fingers is a guess. Ten features that do
    not depend on which finger is which are appended: the number of visible fingers, the largest
    and smallest angle between two visible fingers' directions (rad), the largest angle between
    two fingertips seen from the palm centre in the palm plane (rad), the two largest deviations
    of a finger from the fingers' mean direction (rad), and the four largest fingertip distances
    from the palm centre, sorted, zero-padded (m).
    """
    vis = np.flatnonzero(hand.present)
    k = len(vis)
    extra = np.zeros(10)
    extra[0] = k
    if k:
        dirs = hand.tip_directions[vis]
        dirs = np.where(np.isfinite(dirs), dirs, hand.direction)
        n = hand.palm_normal
        rel = hand.tips[vis] - hand.palm_position
        rel = rel - np.outer(rel @ n, n)
        pair = [_angle(dirs[i], dirs[j]) for i in range(k) for j in range(i + 1, k)]
        if pair:
            extra[1], extra[2] = max(pair), min(pair)
            extra[3] = max(_angle(rel[i], rel[j]) for i in range(k) for j in range(i + 1, k))
        mean = dirs.mean(axis=0)
        dev = sorted((_angle(d, mean) for d in dirs), reverse=True) + [0.0]
        extra[4], extra[5] = dev[0], dev[1]
        dist = np.sort(np.linalg.norm(rel, axis=1))[::-1][:4]
        extra[6 : 6 + len(dist)] = dist
    return np.concatenate([hand_features(hand), extra])


# The directions of the index..little metacarpals (carp -> mcp) in the hand frame, as
# (direction, palm normal, thumb side) components: Leap's hand model keeps them rigid, so a
# frame without carp joints loses nothing. Measured on LeapJS recordings by the shared data's
# converter (../shared/data/leap_multimodal_users01-12/README.md); the thumb's metacarpal is
# its own (Leap's has zero length, its "mcp" is the thumb's base).
_METACARPALS = np.array(
    [
        [0.975, 0.148, 0.166],
        [0.988, 0.148, 0.030],
        [0.981, 0.148, -0.121],
        [0.960, 0.106, -0.259],
    ]
)
_METACARPALS = _METACARPALS / np.linalg.norm(_METACARPALS, axis=1, keepdims=True)
N_SHAPE_FEATURES = 67


def _axes(hand: LeapHand) -> tuple[list[float], list[float], list[float]]:
    """The rows of :func:`hand_axes` as floats."""
    d0, d1, d2 = d = hand.direction.tolist()
    n0, n1, n2 = n = hand.palm_normal.tolist()
    # np.cross's arithmetic: each component one product minus another, each rounded
    s = [d1 * n2 - d2 * n1, d2 * n0 - d0 * n2, d0 * n1 - d1 * n0]
    if hand.type == "left":
        s = [-s[0], -s[1], -s[2]]
    return d, n, s


def hand_axes(hand: LeapHand) -> NDArray[np.float64]:
    """(3, 3) rows: the hand's direction d, palm normal n and thumb side s (d x n for a right
    hand, mirrored for a left one, so both hands give the same features)."""
    return np.array(_axes(hand))


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    """A 3-vector dot product summed as numpy's einsum sums it here, (x + z) + y."""
    return (a[0] * b[0] + a[2] * b[2]) + a[1] * b[1]


def _floor(x: float, lo: float) -> float:
    """``np.maximum(x, lo)`` of one float (NaN stays NaN, as there)."""
    return lo if x < lo else x


def shape_features(hand: LeapHand) -> NDArray[np.float64]:
    """The hand's shape, independent of where it is and how it is turned: (67,).

    Needs mcp, pip, dip and tip per finger (the LeapJS joints). The carp joints are not used:
    the index..little metacarpals' directions follow from the hand's axes (Leap's metacarpals
    are rigid in the hand), and the thumb's metacarpal is its mcp -> pip bone (Leap's thumb
    "mcp" is its base). Angles, the hand frame (d, n, s) and lengths divided by the hand's
    size (the middle finger's length), so position, orientation and hand size drop out:

    - 0..3: bending at the index..little mcp (against the derived metacarpal, rad);
    - 4..13: bending at the next two joints of each finger, thumb first (rad);
    - 14..18: each fingertip's offset from its base along the palm normal (curl into the palm);
    - 19..22: thumb tip to the index..little tips (a pinch, the ok sign, fingers held down);
    - 23..25: angles between neighbouring index..little proximal bones in the palm plane (the
      spread of an open hand against a flat one, rad);
    - 26..34: the thumb's three bones in the hand frame (across the palm or out);
    - 35..39: the device's extension flags (0/1), thumb first;
    - 40..51: the index..little proximal bones in the hand frame, 52..66: the five fingertips
      relative to the palm centre in the hand frame (the hand's pose as a whole, which the
      angles above leave out: with them, leave-people-out accuracy rose by 1-4 points for six
      of the nine gestures, docs/leap.md).

    Missing values (a finger not reported) become 0: the LeapJS service always reports five
    fingers; old SDKs do not, and need :func:`sparse_hand_features`.
    """
    # The shipped model was trained on these numbers, so they stay the same to the last bit:
    # tests/inputs/leap/test_training.py compares them with the plain array formulas. Hence
    # floats, with the arithmetic of those formulas (elementwise steps are exact in either; the
    # squared norms of np.sum (x + y) + z, the dot products of np.einsum (x + z) + y), and
    # numpy where floats cannot give its bits: the matrix products (BLAS, with fused
    # multiply-adds) and arccos (numpy's own). Floats, not arrays: the arrays' per-call cost was
    # the whole cost of this 5 x 3 problem, several times over when a frame comes alone.
    d, n, s = _axes(hand)
    joints = hand.joints.tolist()
    tips = hand.tips.tolist()
    px, py, pz = hand.palm_position.tolist()
    units: list[list[tuple[float, float, float]]] = []  # per finger its three bones, unit
    to_tip: list[tuple[float, float, float]] = []  # per finger the tip from its mcp
    from_palm: list[tuple[float, float, float]] = []  # per finger the tip from the palm centre
    size = math.nan
    for f in range(5):
        mcp, pip, dip, btip = joints[f][1:]
        t = tips[f]
        tip = t if math.isfinite(t[0]) else btip  # the tip position where it is given
        pts = (mcp, pip, dip, tip)
        bones = []
        lengths = []
        for b in range(3):
            u, v = pts[b], pts[b + 1]
            x, y, z = v[0] - u[0], v[1] - u[1], v[2] - u[2]
            length = math.sqrt((x * x + z * z) + y * y)
            lengths.append(length)
            m = 1e-9 if length < 1e-9 else length  # _floor(length, 1e-9), inlined (15 a frame)
            bones.append((x / m, y / m, z / m))
        if f == 2:
            size = (lengths[0] + lengths[1]) + lengths[2]
        units.append(bones)
        to_tip.append((tip[0] - mcp[0], tip[1] - mcp[1], tip[2] - mcp[2]))
        from_palm.append((tip[0] - px, tip[1] - py, tip[2] - pz))
    if not size > 1e-3:  # also NaN: no usable middle finger
        return np.zeros(N_SHAPE_FEATURES)
    prox = [units[f][0] for f in range(1, 5)]
    axes = np.array((d, n, s))
    rows = np.array(to_tip + prox + units[0] + prox + from_palm)
    along_n = (rows[:9] @ axes[1]).tolist()  # the curl, and the proximal bones' part along n
    local = (rows[9:] @ axes.T).tolist()  # thumb bones, proximal bones, tips: hand frame
    metacarpals = (_METACARPALS @ axes).tolist()
    flat = []  # the proximal bones in the palm plane
    for (x, y, z), a in zip(prox, along_n[5:], strict=True):
        x, y, z = x - a * n[0], y - a * n[1], z - a * n[2]
        m = _floor(math.sqrt((x * x + y * y) + z * z), 1e-9)
        flat.append((x / m, y / m, z / m))
    # the 17 angles: mcp (proximal bone against its metacarpal), pip and dip, spread
    # _dot's sums, inlined: 17 calls a frame
    cos = [
        (p[0] * m[0] + p[2] * m[2]) + p[1] * m[1] for p, m in zip(prox, metacarpals, strict=True)
    ]
    for u, v, w in units:
        cos += (
            (u[0] * v[0] + u[2] * v[2]) + u[1] * v[1],
            (v[0] * w[0] + v[2] * w[2]) + v[1] * w[1],
        )
    cos += [
        (u[0] * v[0] + u[2] * v[2]) + u[1] * v[1] for u, v in zip(flat[:-1], flat[1:], strict=True)
    ]
    angle = np.arccos([-1.0 if c < -1.0 else 1.0 if c > 1.0 else c for c in cos]).tolist()
    t0 = tips[0]
    thumb_d = []  # thumb tip to the other tips (NaN where a tip is not given)
    for t in tips[1:]:
        x, y, z = t[0] - t0[0], t[1] - t0[1], t[2] - t0[2]
        thumb_d.append(math.sqrt((x * x + y * y) + z * z) / size)
    out = angle[:14] + [c / size for c in along_n[:5]] + thumb_d + angle[14:]
    out += local[0] + local[1] + local[2]
    out += [float(f) for f in (hand.present & hand.extended).tolist()]
    for row in local[3:7]:
        out += row
    for row in local[7:]:
        out += [v / size for v in row]
    return np.array([v if math.isfinite(v) else 0.0 for v in out])


def tracking_failure(x: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether :func:`shape_features` rows (N, 67) or one row show Leap's occlusion failure.

    When the fingers point at the device or hide each other, Leap rebuilds them bent at the
    knuckle and straight beyond it (the "table-top" skeleton; in the shared data, e.g., a
    pointing hand with the palm reported up and no finger extended). Three or more of the
    index..little fingers bent over 0.9 rad at the mcp with less than 0.6 rad at pip + dip:
    a real fist curls pip and dip too, and none of the nine gestures has that shape, so the
    frame gives no decision instead of a guess (the input and the evaluation skip it).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        return np.asarray(row_tracking_failure(x))
    v = np.moveaxis(x[..., :14], -1, 0)  # the features it reads, a column of N rows each
    return np.asarray(_occluded_fingers(v) >= 3)


def row_tracking_failure(x: NDArray[np.float64]) -> bool:
    """:func:`tracking_failure` of one row (67,), as a bool: the same test on the row's
    floats (the input asks once a frame, where arrays of one element cost more than the
    arithmetic)."""
    return bool(_occluded_fingers(x[:14].tolist()) >= 3)


STRAIGHT_RAD = 0.9
CURLED_RAD = 1.75


def skeleton_fingers(x: NDArray[np.float64]) -> NDArray[np.int8]:
    """Per :func:`shape_features` row (N, 67), whether the skeleton's index..little fingers are
    straight (1), curled (0) or neither (-1): their bending summed over mcp, pip and dip below
    :data:`STRAIGHT_RAD` (about 50 degrees; an extended finger of the shared data bends 15-47)
    or above :data:`CURLED_RAD` (100 degrees; a folded one 120-205). The device's extension
    flags are its own guess from the same skeleton and flip more (the shared data's README); the
    thumb is left out, as its model varies most between people and poses."""
    x = np.asarray(x, dtype=np.float64)
    bend = np.stack([x[:, i] + x[:, 6 + 2 * i] + x[:, 7 + 2 * i] for i in range(4)], axis=1)
    return np.where(bend < STRAIGHT_RAD, 1, np.where(bend > CURLED_RAD, 0, -1)).astype(np.int8)


def _occluded_fingers(v: Any) -> Any:
    """How many of index..little are bent at the mcp (features 0..3) and nearly straight at
    pip + dip (6..13, in pairs): one count from a row's floats, or per row from columns."""
    return sum((v[i] > 0.9) & (v[6 + 2 * i] + v[7 + 2 * i] < 0.6) for i in range(4))


FEATURE_SETS: dict[str, Callable[[LeapHand], NDArray[np.float64]]] = {
    "bending": hand_features,
    "bending+geometry": sparse_hand_features,
    "shape": shape_features,
}
"""The classifier inputs by name (a model file names the one it was trained on)."""
