"""Leap Motion frames in the LeapJS / WebSocket JSON schema: parse, validate, write, read files.

The Leap service's WebSocket (and the LeapJS library on top of it) sends one JSON object per
frame::

    {"id": 1234, "timestamp": 16000000,              # microseconds
     "hands": [{"id": 7, "type": "right",
                "palmPosition": [x, y, z], "palmNormal": [...], "palmVelocity": [...],
                "direction": [...], "grabStrength": 0.0, "pinchStrength": 0.0, ...}],
     "pointables": [{"id": 70, "handId": 7, "type": 1,    # 0 thumb .. 4 pinky
                     "tipPosition": [...], "direction": [...], "extended": true,
                     "carpPosition": [...], "mcpPosition": [...], "pipPosition": [...],
                     "dipPosition": [...], "btipPosition": [...], ...}]}

Positions are millimetres in the device frame (x right, y up, z towards the user), velocities
mm/s. :func:`parse_frame` converts to SI (metres, m/s) at this edge and rejects anything a
downstream filter could choke on (wrong types, NaN, huge numbers) with :class:`MalformedFrame`,
whose ``reason`` is a short stable key for the drop counters. Unknown fields are ignored; missing
optional fields get documented defaults.

Also here: a line of the old LeapGesture ``.lmr`` text format (only visible fingers, no finger
types); reading whole recordings in every layout is :mod:`.recordings`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import chain
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FINGERS",
    "JITTER_MM",
    "JOINTS",
    "LeapFrame",
    "LeapHand",
    "MalformedFrame",
    "decode_message",
    "frame_to_json",
    "parse_datagram",
    "parse_frame",
    "parse_lmr_line",
    "pick_hand",
    "reject_json_constant",
]

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
"""Finger order everywhere (LeapJS ``type`` 0..4)."""

JOINTS = ("carpPosition", "mcpPosition", "pipPosition", "dipPosition", "btipPosition")
"""The LeapJS joint keys of a pointable, wrist side first."""

JITTER_MM = (1.23, 0.38, 8.18)
"""Seed 004's measured per-axis standard deviation of the Leap's estimate, x, y, z (mm): a
property of the device, which the filter's measurement noise and the simulator's jitter share."""

MM = 1e-3
MAX_ABS_MM = 5000.0
"""Any coordinate beyond 5 m from the sensor is not a hand (the device sees about 0.6 m)."""

MAX_HANDS = 4
_ZERO3 = np.zeros(3)
MAX_POINTABLES = 40


class MalformedFrame(ValueError):
    """A datagram or JSON object that is not a usable frame; ``reason`` keys the drop counter."""

    def __init__(self, reason: str, detail: str = "", where: str = "") -> None:
        text = f"{reason}: {detail}" if detail else reason
        super().__init__(f"{where}: {text}" if where else text)
        self.reason, self.detail = reason, detail

    def at(self, where: str) -> MalformedFrame:
        """The same error, located (``file:line``, ``file: frames[3]``)."""
        return MalformedFrame(self.reason, self.detail, where)


@dataclass(slots=True, eq=False)
class LeapHand:
    """One hand of a frame, in SI units in the device frame.

    Attributes
    ----------
    id : tracking id; type : 'left' | 'right' | 'unknown'.
    palm_position, palm_velocity, palm_normal, direction : (3,) m, m/s, unit, unit.
    grab_strength, pinch_strength : in [0, 1].
    present : (5,) bool, which fingers were reported.
    tips : (5, 3) fingertip positions (NaN where absent).
    tip_directions : (5, 3) unit pointing directions (NaN where absent).
    extended : (5,) bool, the device's extension flags (False where absent).
    joints : (5, 5, 3) carp, mcp, pip, dip, btip positions (NaN where not reported).
    """

    id: int
    type: str
    palm_position: NDArray[np.float64]
    palm_normal: NDArray[np.float64]
    direction: NDArray[np.float64]
    palm_velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    grab_strength: float = 0.0
    pinch_strength: float = 0.0
    present: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(5, bool))
    tips: NDArray[np.float64] = field(default_factory=lambda: np.full((5, 3), np.nan))
    tip_directions: NDArray[np.float64] = field(default_factory=lambda: np.full((5, 3), np.nan))
    extended: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(5, bool))
    joints: NDArray[np.float64] = field(default_factory=lambda: np.full((5, 5, 3), np.nan))


@dataclass(slots=True, eq=False)
class LeapFrame:
    """A parsed frame: id, device timestamp (s) and its hands (possibly none)."""

    id: int
    timestamp: float
    hands: list[LeapHand] = field(default_factory=list)


def pick_hand(hands: Sequence[LeapHand]) -> LeapHand | None:
    """The hand to follow: the first right hand, else the first hand."""
    for h in hands:
        if h.type == "right":
            return h
    return hands[0] if hands else None


# --------------------------------------------------------------------------- validation


def _int(obj: Mapping[str, Any], key: str, where: str) -> int:
    v = obj.get(key)
    # bool is an int subclass in Python but never a valid id
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer() and abs(v) < 2**53:
            return int(v)
        raise MalformedFrame("wrong_type", f"{where}.{key} must be an integer, got {v!r:.40}")
    if abs(v) > 2**63:
        raise MalformedFrame("out_of_range", f"{where}.{key} too large")
    return v


_NUMBER = (int, float)  # exact types: bool is an int subclass but never a coordinate
_NUMBER_SET = frozenset(_NUMBER)


def _vec(obj: Mapping[str, Any], key: str, where: str, scale: float = MM) -> NDArray[np.float64]:
    v = obj.get(key)
    if type(v) is not list or len(v) != 3:
        raise MalformedFrame("wrong_type", f"{where}.{key} must be a list of 3 numbers")
    a, b, c = v
    if type(a) in _NUMBER and type(b) in _NUMBER and type(c) in _NUMBER:
        # the fast path of every valid frame: three finite numbers of sane size
        if (
            math.isfinite(a)
            and math.isfinite(b)
            and math.isfinite(c)
            and abs(a) <= MAX_ABS_MM
            and abs(b) <= MAX_ABS_MM
            and abs(c) <= MAX_ABS_MM
        ):
            return np.array((a * scale, b * scale, c * scale))
    for i, x in enumerate(v):
        if type(x) not in _NUMBER:
            raise MalformedFrame("wrong_type", f"{where}.{key}[{i}] is not a number")
        if type(x) is float and not math.isfinite(x):
            raise MalformedFrame("not_finite", f"{where}.{key}[{i}] = {x}")
        if abs(x) > MAX_ABS_MM:  # ints beyond float range end up here too
            raise MalformedFrame("out_of_range", f"{where}.{key}[{i}] is too large")
    raise AssertionError("unreachable")  # pragma: no cover


class _Retry(Exception):
    """A vector failed the batch check: parse again one vector at a time to name it."""


class _Vectors:
    """Collects a frame's vectors, then checks and converts them all at once.

    Valid frames have about 40 vectors; checking them one by one in Python was most of the
    parsing time. The structure (a list of three) is checked on collection; types, finiteness,
    size and unit length on the whole array. When that finds a problem, :func:`parse_frame`
    parses the frame again with ``slow=True``, which checks every vector as it is collected
    and so names the culprit in the error.
    """

    __slots__ = ("raw", "units", "slow")

    def __init__(self, slow: bool = False) -> None:
        self.raw: list[list[Any]] = []
        self.units: list[bool] = []
        self.slow = slow

    def add(self, obj: Mapping[str, Any], key: str, where: str, unit: bool = False) -> int:
        v = obj.get(key)
        if type(v) is not list or len(v) != 3:
            raise MalformedFrame("wrong_type", f"{where}.{key} must be a list of 3 numbers")
        if self.slow:
            (_unit if unit else _vec)(obj, key, where)
        self.raw.append(v)
        self.units.append(unit)
        return len(self.raw) - 1

    def finish(self) -> NDArray[np.float64]:
        if not self.raw:
            return np.zeros((0, 3))
        types = set(map(type, chain.from_iterable(self.raw)))
        if not types <= _NUMBER_SET:
            raise _Retry
        try:
            arr = np.array(self.raw, dtype=np.float64)
        except OverflowError:
            raise _Retry from None
        if not np.isfinite(arr).all() or np.abs(arr).max() > MAX_ABS_MM:
            raise _Retry
        units = np.array(self.units)
        u = arr[units]
        norms = np.sqrt(np.einsum("ij,ij->i", u, u))
        if ((norms <= 0.5) | (norms >= 1.5)).any():
            raise _Retry
        arr[units] = u / norms[:, None]
        arr[~units] *= MM
        return arr


def _unit(obj: Mapping[str, Any], key: str, where: str) -> NDArray[np.float64]:
    v = _vec(obj, key, where, scale=1.0)
    n = float(np.linalg.norm(v))
    # the device normalises these; a zero or wildly off vector means a broken sender
    if not 0.5 < n < 1.5:
        raise MalformedFrame("out_of_range", f"{where}.{key} is not a unit vector (|v| = {n:.3g})")
    return v / n


def _unit_interval(obj: Mapping[str, Any], key: str, where: str) -> float:
    v = obj.get(key, 0.0)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MalformedFrame("wrong_type", f"{where}.{key} must be a finite number")
    if not -1e-6 <= v <= 1.0 + 1e-6:
        raise MalformedFrame("out_of_range", f"{where}.{key} = {v} is outside [0, 1]")
    return float(min(max(v, 0.0), 1.0))


def parse_frame(obj: Any) -> LeapFrame:
    """Validate a decoded LeapJS frame object and convert it to SI units.

    Required: ``id``, ``timestamp`` (µs), ``hands`` (list; may be empty); per hand ``id``,
    ``palmPosition``, ``palmNormal``, ``direction``; per pointable ``handId``, ``type`` (0..4),
    ``tipPosition``. Optional with defaults: ``palmVelocity`` (0), ``grabStrength`` and
    ``pinchStrength`` (0), hand ``type`` ('unknown'), pointable ``direction`` (NaN),
    ``extended`` (True, as the old SDKs only reported visible fingers), the joint positions
    (NaN). ``pointables`` may be missing. Pointables of an unknown hand are ignored.

    Raises
    ------
    MalformedFrame
        with a ``reason`` of ``not_object``, ``missing``, ``wrong_type``, ``not_finite``,
        ``out_of_range`` or ``too_many``.
    """
    try:
        return _parse_frame(obj, slow=False)
    except _Retry:
        pass
    try:
        return _parse_frame(obj, slow=True)
    except _Retry:  # the one-by-one checks found nothing the batch check objected to
        raise MalformedFrame("wrong_type", "a vector is not three finite numbers") from None


def _parse_frame(obj: Any, slow: bool) -> LeapFrame:
    if not isinstance(obj, dict):
        raise MalformedFrame("not_object", f"frame is a {type(obj).__name__}")
    for key in ("id", "timestamp", "hands"):
        if key not in obj:
            raise MalformedFrame("missing", f"frame.{key}")
    fid = _int(obj, "id", "frame")
    ts = obj["timestamp"]
    if isinstance(ts, bool) or not isinstance(ts, (int, float)) or not math.isfinite(ts):
        raise MalformedFrame("wrong_type", "frame.timestamp must be a finite number (µs)")
    if not 0 <= ts < 1e17:
        raise MalformedFrame("out_of_range", f"frame.timestamp = {ts:.3g}")
    raw_hands = obj["hands"]
    if not isinstance(raw_hands, list):
        raise MalformedFrame("wrong_type", "frame.hands must be a list")
    if len(raw_hands) > MAX_HANDS:
        raise MalformedFrame("too_many", f"{len(raw_hands)} hands")
    vecs = _Vectors(slow)
    hands: dict[int, LeapHand] = {}
    hand_vecs: list[tuple[LeapHand, int, int, int, int]] = []
    for i, h in enumerate(raw_hands):
        where = f"hands[{i}]"
        if type(h) is not dict:
            raise MalformedFrame("wrong_type", f"{where} is not an object")
        for key in ("id", "palmPosition", "palmNormal", "direction"):
            if key not in h:
                raise MalformedFrame("missing", f"{where}.{key}")
        htype = h.get("type", "unknown")
        if htype not in ("left", "right", "unknown"):
            raise MalformedFrame("wrong_type", f"{where}.type must be 'left' or 'right'")
        hand = LeapHand(
            id=_int(h, "id", where),
            type=str(htype),
            palm_position=_ZERO3,
            palm_normal=_ZERO3,
            direction=_ZERO3,
            grab_strength=_unit_interval(h, "grabStrength", where),
            pinch_strength=_unit_interval(h, "pinchStrength", where),
        )
        vel = vecs.add(h, "palmVelocity", where) if "palmVelocity" in h else -1
        hand_vecs.append(
            (
                hand,
                vecs.add(h, "palmPosition", where),
                vecs.add(h, "palmNormal", where, unit=True),
                vecs.add(h, "direction", where, unit=True),
                vel,
            )
        )
        hands[hand.id] = hand
    raw_pointables = obj.get("pointables", [])
    if type(raw_pointables) is not list:
        raise MalformedFrame("wrong_type", "frame.pointables must be a list")
    if len(raw_pointables) > MAX_POINTABLES:
        raise MalformedFrame("too_many", f"{len(raw_pointables)} pointables")
    # per hand: finger types and the row of each finger's vectors in the batch (-1: absent),
    # in the order tip, direction, carp, mcp, pip, dip, btip
    fingers: dict[int, tuple[list[int], list[list[int]]]] = {hid: ([], []) for hid in hands}
    add = vecs.add
    for i, p in enumerate(raw_pointables):
        where = f"pointables[{i}]"
        if type(p) is not dict:
            raise MalformedFrame("wrong_type", f"{where} is not an object")
        for key in ("handId", "type", "tipPosition"):
            if key not in p:
                raise MalformedFrame("missing", f"{where}.{key}")
        hand_id = _int(p, "handId", where)
        ftype = _int(p, "type", where)
        if not 0 <= ftype <= 4:
            raise MalformedFrame("out_of_range", f"{where}.type = {ftype} (0 thumb .. 4 pinky)")
        ext = p.get("extended", True)
        if type(ext) is not bool:
            raise MalformedFrame("wrong_type", f"{where}.extended must be true or false")
        rows = [
            add(p, "tipPosition", where),
            add(p, "direction", where, unit=True) if "direction" in p else -1,
        ]
        rows += [add(p, key, where) if key in p else -1 for key in JOINTS]
        hand_or_none = hands.get(hand_id)
        if hand_or_none is None:  # a tool, or a finger of a hand this frame does not list
            continue
        hand_or_none.extended[ftype] = ext
        types_, rows_ = fingers[hand_id]
        types_.append(ftype)
        rows_.append(rows)
    arr = vecs.finish()
    for hand, pos, normal, direction_i, vel in hand_vecs:
        hand.palm_position = arr[pos]
        hand.palm_normal = arr[normal]
        hand.direction = arr[direction_i]
        if vel >= 0:
            hand.palm_velocity = arr[vel]
        ftypes, frows = fingers[hand.id]
        if not ftypes:
            continue
        # one fancy-indexed copy per array instead of one per finger and joint; row -1 of the
        # padded batch is NaN (an absent vector)
        padded = np.vstack([arr, np.full((1, 3), np.nan)])
        idx = np.asarray(frows)
        f = np.asarray(ftypes)
        hand.present[f] = True
        hand.tips[f] = padded[idx[:, 0]]
        hand.tip_directions[f] = padded[idx[:, 1]]
        hand.joints[f] = padded[idx[:, 2:]]
    return LeapFrame(id=fid, timestamp=float(ts) * 1e-6, hands=list(hands.values()))


def decode_message(data: bytes | str, max_bytes: int = 65507) -> Any:
    """The JSON value of one datagram or WebSocket message (UTF-8 JSON), not yet validated.

    Raises
    ------
    MalformedFrame
        reasons ``oversized``, ``not_utf8``, ``bad_json``, ``not_finite``.
    """
    if len(data) > max_bytes:
        raise MalformedFrame("oversized", f"{len(data)} bytes > {max_bytes}")
    if isinstance(data, bytes):
        try:
            data = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise MalformedFrame("not_utf8", str(exc)) from None
    try:
        # NaN/Infinity are not JSON; Python accepts them, so reject them at the constant hook
        return json.loads(data, parse_constant=reject_json_constant)
    except MalformedFrame:
        raise
    except (ValueError, RecursionError) as exc:
        raise MalformedFrame("bad_json", str(exc)[:80]) from None


def parse_datagram(data: bytes | str, max_bytes: int = 65507) -> LeapFrame:
    """Decode one UDP datagram (UTF-8 JSON of one frame) and validate it.

    Raises
    ------
    MalformedFrame
        reasons of :func:`decode_message` and of :func:`parse_frame`.
    """
    return parse_frame(decode_message(data, max_bytes))


def reject_json_constant(name: str) -> float:
    """``json.loads``'s ``parse_constant`` hook: NaN and Infinity are not JSON."""
    raise MalformedFrame("not_finite", f"JSON constant {name}")


# --------------------------------------------------------------------------- writing


def _mm(v: NDArray[np.float64]) -> list[float]:
    return [round(float(x) / MM, 4) for x in v]


def frame_to_json(frame: LeapFrame) -> dict[str, Any]:
    """The LeapJS JSON object of a frame (millimetres, microseconds); inverse of parse_frame."""
    hands: list[dict[str, Any]] = []
    pointables: list[dict[str, Any]] = []
    for hand in frame.hands:
        hands.append(
            {
                "id": hand.id,
                "type": hand.type,
                "palmPosition": _mm(hand.palm_position),
                "palmNormal": [round(float(x), 6) for x in hand.palm_normal],
                "palmVelocity": _mm(hand.palm_velocity),
                "direction": [round(float(x), 6) for x in hand.direction],
                "grabStrength": round(hand.grab_strength, 4),
                "pinchStrength": round(hand.pinch_strength, 4),
            }
        )
        for f in range(5):
            if not hand.present[f]:
                continue
            p: dict[str, Any] = {
                "id": hand.id * 10 + f,
                "handId": hand.id,
                "type": f,
                "tipPosition": _mm(hand.tips[f]),
                "extended": bool(hand.extended[f]),
            }
            if np.all(np.isfinite(hand.tip_directions[f])):
                p["direction"] = [round(float(x), 6) for x in hand.tip_directions[f]]
            for j, key in enumerate(JOINTS):
                if np.all(np.isfinite(hand.joints[f, j])):
                    p[key] = _mm(hand.joints[f, j])
            pointables.append(p)
    return {
        "id": frame.id,
        "timestamp": int(round(frame.timestamp * 1e6)),
        "hands": hands,
        "pointables": pointables,
    }


# --------------------------------------------------------------------------- files


# Typical extended fingers of the LeapGesture recordings in the hand frame: the angle of the
# finger's direction towards the thumb side (deg) and the finger's length (mm). Used only to name
# the anonymous fingers of .lmr files; measured as medians over five-finger frames of r11111.
_LMR_TEMPLATE_ANGLE = np.array([63.0, 15.0, -1.0, -11.0, -25.0])
_LMR_TEMPLATE_LENGTH = np.array([43.0, 64.0, 73.0, 69.0, 54.0])


def _assign_fingers(angle: Sequence[float], length: Sequence[float]) -> list[int]:
    """Name k anonymous fingers (thumb..pinky) preserving their angular order, least cost.

    The old SDK reports only visible fingers, without types. Fingers keep their order around
    the hand, so the k visible ones are an increasing choice of k of the 5 slots; the choice
    minimises the squared distance to a template of direction angle (deg) and length (mm).
    A single visible index, middle or ring finger cannot be told apart reliably this way; the
    classifier sees the same assignment in training and use, so it learns the real pattern.
    """
    from itertools import combinations

    k = len(angle)
    order = np.argsort(-np.asarray(angle))  # thumb side first
    ang = np.asarray(angle)[order]
    ln = np.asarray(length)[order]
    best: tuple[float, tuple[int, ...]] = (math.inf, tuple(range(min(k, 5))))
    for slots in combinations(range(5), min(k, 5)):
        s = np.asarray(slots)
        cost = float(
            np.sum((ang[: len(s)] - _LMR_TEMPLATE_ANGLE[s]) ** 2)
            + np.sum((ln[: len(s)] - _LMR_TEMPLATE_LENGTH[s]) ** 2)
        )
        if cost < best[0]:
            best = (cost, slots)
    out = [-1] * k  # a sixth finger (a tracking ghost) stays unassigned
    for rank, idx in enumerate(order[: len(best[1])]):
        out[int(idx)] = best[1][rank]
    return out


def _lmr_vec(text: str) -> NDArray[np.float64]:
    parts = text.split(";")
    if len(parts) != 3:
        raise ValueError(f"not an x;y;z vector: {text!r}")
    return np.array([float(p) for p in parts])


def parse_lmr_line(line: str, frame_id: int = 0, handedness: str = "right") -> LeapFrame:
    """One frame of the LeapGesture ``.lmr`` text format.

    ``time_ms`` then, per hand, ``#id palmPos palmVel palmNormal direction`` and per visible
    finger ``f<id> tipPos tipVel direction length width`` (vectors ``x;y;z``, mm). Finger types
    are not in the file: they are assigned by :func:`_assign_fingers`; every listed finger is
    marked extended (the SDK lists the fingers it sees, which are the extended ones).
    """
    head, *hand_parts = line.strip().split("#")
    t_ms = float(head)
    hands: list[LeapHand] = []
    for part in hand_parts:
        first, *fingers = part.split("f")
        tok = first.split()
        hid = int(tok[0])
        pos, vel, normal, direction = (_lmr_vec(x) for x in tok[1:5])
        hand = LeapHand(
            id=hid,
            type=handedness,
            palm_position=pos * MM,
            palm_normal=normal / np.linalg.norm(normal),
            direction=direction / np.linalg.norm(direction),
            palm_velocity=vel * MM,
        )
        tips, dirs, angles, lengths = [], [], [], []
        side = np.cross(hand.direction, hand.palm_normal)
        if handedness == "left":
            side = -side
        for fp in fingers:
            ft = fp.split()
            tip = _lmr_vec(ft[1])
            tips.append(tip * MM)
            dirs.append(_lmr_vec(ft[3]))
            fdir = dirs[-1]
            lengths.append(float(ft[4]))
            angles.append(
                math.degrees(math.atan2(float(fdir @ side), float(fdir @ hand.direction)))
            )
        if tips:
            for i, slot in enumerate(_assign_fingers(angles, lengths)):
                if slot < 0:
                    continue
                hand.present[slot] = True
                hand.extended[slot] = True
                hand.tips[slot] = tips[i]
                hand.tip_directions[slot] = dirs[i] / np.linalg.norm(dirs[i])
        hands.append(hand)
    return LeapFrame(id=frame_id, timestamp=t_ms * 1e-3, hands=hands)
