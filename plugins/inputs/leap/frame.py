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
from pydantic_core import from_json

from sparsectl.plugins.inputs.leap._frame_scan import LAYOUT as _SCAN_LAYOUT  # type: ignore[import-not-found,unused-ignore]
from sparsectl.plugins.inputs.leap._frame_scan import scan_frame  # type: ignore[import-not-found,unused-ignore]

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
    if type(v) is int and -(2**63) <= v <= 2**63:  # every valid frame's case, first
        return v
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
        # (NaN and inf compare false; an int of any size compares exactly, where
        # math.isfinite would raise OverflowError converting a huge one)
        if abs(a) <= MAX_ABS_MM and abs(b) <= MAX_ABS_MM and abs(c) <= MAX_ABS_MM:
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
    """The fast path found a problem: parse again checking one vector at a time, to name it."""


# Each hand's vectors are rows of one block, so that after one conversion of the whole frame
# every array of a hand is a view of its block: first the unit vectors (palm normal, direction,
# five tip directions), then the positions (palm position, palm velocity, five tips, 25 joints,
# finger-major in JOINTS order). An absent vector is a NaN row (the documented default), the
# velocity 0.
_NORMAL, _DIRECTION, _TIP_DIRS, _PALM, _VELOCITY, _TIPS, _JOINTS = 0, 1, 2, 7, 8, 9, 14
_UNIT_ROWS = 7
_HAND_ROWS = 39
_FINGER_ROWS = tuple(
    (_TIPS + f, _TIP_DIRS + f, *range(_JOINTS + 5 * f, _JOINTS + 5 * f + 5)) for f in range(5)
)
_NAN_ROW = [math.nan] * 3  # an absent vector (told from given ones by identity)
_NAN_JOINTS = (_NAN_ROW,) * len(JOINTS)
_ZERO_ROW = [0.0] * 3
_EMPTY_BLOCK = [_NAN_ROW] * _HAND_ROWS
_EMPTY_BLOCK[_VELOCITY] = _ZERO_ROW
# the compiled scan fills the same blocks with the same limits
assert _SCAN_LAYOUT == (
    *(_NORMAL, _DIRECTION, _TIP_DIRS, _PALM, _VELOCITY, _TIPS, _JOINTS, _UNIT_ROWS, _HAND_ROWS),
    *(MAX_HANDS, MAX_POINTABLES, MAX_ABS_MM, MM),
)


def _spare_block(
    blocks: list[list[Any]],
    present: list[list[bool]],
    extended: list[list[bool]],
    info: list[Any],
) -> int:
    """A new, empty block for vectors that are checked but belong to no hand; its index."""
    blocks.append(_EMPTY_BLOCK.copy())
    present.append([False] * 5)
    extended.append([False] * 5)
    info.append(None)
    return len(blocks) - 1


def _take(obj: Mapping[str, Any], key: str, where: str, unit: bool = False) -> Any:
    """``obj[key]`` checked on its own (the slow path): a list of three finite numbers of sane
    size (and near unit length), else the MalformedFrame naming it; NaN row when absent."""
    if key not in obj:
        return _NAN_ROW
    v = obj[key]
    if type(v) is not list or len(v) != 3:
        raise MalformedFrame("wrong_type", f"{where}.{key} must be a list of 3 numbers")
    (_unit if unit else _vec)(obj, key, where)
    return v


def _unit(obj: Mapping[str, Any], key: str, where: str) -> NDArray[np.float64]:
    v = _vec(obj, key, where, scale=1.0)
    n = float(np.linalg.norm(v))
    # the device normalises these; a zero or wildly off vector means a broken sender
    if not 0.5 < n < 1.5:
        raise MalformedFrame("out_of_range", f"{where}.{key} is not a unit vector (|v| = {n:.3g})")
    return v / n


def _finite_number(v: Any) -> bool:
    """An int or a finite float, not a bool. An int is finite whatever its size (JSON allows
    400 digits; ``math.isfinite`` would raise OverflowError converting it): the range checks
    after this reject it as ``out_of_range``."""
    if isinstance(v, float):
        return math.isfinite(v)
    return isinstance(v, int) and not isinstance(v, bool)


def _unit_interval(obj: Mapping[str, Any], key: str, where: str) -> float:
    v = obj.get(key, 0.0)
    if type(v) is float and 0.0 <= v <= 1.0:  # every valid frame's case, first
        return v
    if not _finite_number(v):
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
    (NaN). ``pointables`` may be missing. Pointables of an unknown hand are ignored, and so
    are tools (``"tool": true``, which SDK v2 sends for a pen or stick in view, with or without
    a ``type``).

    Raises
    ------
    MalformedFrame
        with a ``reason`` of ``not_object``, ``missing``, ``wrong_type``, ``not_finite``,
        ``out_of_range`` or ``too_many``: the frame's first problem, in document order.
    """
    try:
        return _parse_frame(obj, slow=False)
    except (_Retry, MalformedFrame):
        pass
    try:
        return _parse_frame(obj, slow=True)
    except _Retry:  # the one-by-one checks found nothing the batch check objected to
        raise MalformedFrame("wrong_type", "a vector is not three finite numbers") from None


def _parse_frame(obj: Any, slow: bool) -> LeapFrame:
    """Two passes share this code. The fast one (``slow`` False) checks everything but the
    vectors as it goes and collects the vectors unchecked into their hands' blocks; then it
    checks all of them at once, their types in C-level passes, their numbers in one loop that
    also converts them (a valid frame has about 40 vectors: checking them one at a time was
    most of the parsing time). Any problem there raises :class:`_Retry`, and a MalformedFrame
    of the fast pass may not be the first problem of the document (an unchecked vector can
    come before it), so :func:`parse_frame` parses again with ``slow``, which checks each
    vector where it stands and so raises the first problem, naming it."""
    if not isinstance(obj, dict):
        raise MalformedFrame("not_object", f"frame is a {type(obj).__name__}")
    for key in ("id", "timestamp", "hands"):
        if key not in obj:
            raise MalformedFrame("missing", f"frame.{key}")
    fid = _int(obj, "id", "frame")
    ts = obj["timestamp"]
    if not _finite_number(ts):
        raise MalformedFrame("wrong_type", "frame.timestamp must be a finite number (µs)")
    if not 0 <= ts < 1e17:
        shown = f"{ts:.3g}" if isinstance(ts, float) or abs(ts) < 1e300 else "beyond float range"
        raise MalformedFrame("out_of_range", f"frame.timestamp = {shown}")
    raw_hands = obj["hands"]
    if not isinstance(raw_hands, list):
        raise MalformedFrame("wrong_type", "frame.hands must be a list")
    if len(raw_hands) > MAX_HANDS:
        raise MalformedFrame("too_many", f"{len(raw_hands)} hands")
    # per block: its rows (see _HAND_ROWS), which fingers are present and extended, and the
    # hand's (id, type, grab, pinch), None for a spare block
    blocks: list[list[Any]] = []
    present: list[list[bool]] = []
    extended: list[list[bool]] = []
    info: list[tuple[int, str, float, float] | None] = []
    hands: dict[int, int] = {}  # hand id -> its block (of the last hand listed with that id)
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
        hid = _int(h, "id", where)
        info.append(
            (
                hid,
                str(htype),
                _unit_interval(h, "grabStrength", where),
                _unit_interval(h, "pinchStrength", where),
            )
        )
        rows = _EMPTY_BLOCK.copy()
        if slow:
            if "palmVelocity" in h:
                rows[_VELOCITY] = _take(h, "palmVelocity", where)
            rows[_PALM] = _take(h, "palmPosition", where)
            rows[_NORMAL] = _take(h, "palmNormal", where, unit=True)
            rows[_DIRECTION] = _take(h, "direction", where, unit=True)
        else:
            rows[_VELOCITY] = h.get("palmVelocity", _ZERO_ROW)
            rows[_PALM] = h["palmPosition"]
            rows[_NORMAL] = h["palmNormal"]
            rows[_DIRECTION] = h["direction"]
        hands[hid] = len(blocks)
        blocks.append(rows)
        present.append([False] * 5)
        extended.append([False] * 5)
    raw_pointables = obj.get("pointables", [])
    if type(raw_pointables) is not list:
        raise MalformedFrame("wrong_type", "frame.pointables must be a list")
    if len(raw_pointables) > MAX_POINTABLES:
        raise MalformedFrame("too_many", f"{len(raw_pointables)} pointables")
    for i, p in enumerate(raw_pointables):
        if type(p) is dict and p.get("tool") is True:  # SDK v2 tracks a pen held in view: no finger
            continue
        # A valid pointable's checks first, without naming it (about 40 pointables a second
        # per finger: the name is made only for an error, or on the slow pass)
        if (
            not slow
            and type(p) is dict
            and "tipPosition" in p
            and type(hand_id := p.get("handId")) is int
            and type(ftype := p.get("type")) is int
            and -(2**63) <= hand_id <= 2**63
            and 0 <= ftype <= 4
            and type(ext := p.get("extended", True)) is bool
        ):
            where = ""
        else:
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
        if slow:
            tip = _take(p, "tipPosition", where)
            direction = _take(p, "direction", where, unit=True)
            joints = [_take(p, key, where) for key in JOINTS]
        else:
            tip = p["tipPosition"]
            direction = p.get("direction", _NAN_ROW)
            joints = list(map(p.get, JOINTS, _NAN_JOINTS))
        k = hands.get(hand_id)
        if k is None:  # a tool, or a finger of a hand this frame does not list
            k = _spare_block(blocks, present, extended, info)
        elif present[k][ftype]:
            # the finger listed again: the last pointable counts, all of it; the earlier one's
            # vectors move to a block of their own, to be checked all the same
            old = blocks[k]
            spare = blocks[_spare_block(blocks, present, extended, info)]
            for row in _FINGER_ROWS[ftype]:
                spare[row], old[row] = old[row], _NAN_ROW
        rows = blocks[k]
        rows[_TIPS + ftype] = tip
        rows[_TIP_DIRS + ftype] = direction
        base = _JOINTS + 5 * ftype
        rows[base : base + 5] = joints
        present[k][ftype] = True
        extended[k][ftype] = ext
    if not blocks:
        return LeapFrame(id=fid, timestamp=float(ts) * 1e-6)
    # the checks of the fast pass: every vector a list of three numbers (not bools), each C-level
    vectors = list(chain.from_iterable(blocks))
    if set(map(type, vectors)) != {list} or set(map(len, vectors)) != {3}:
        raise _Retry
    if not set(map(type, chain.from_iterable(vectors))) <= _NUMBER_SET:
        raise _Retry
    # Then the numbers, in floats (array operations cost several times as much for a frame that
    # comes alone, 8 ms after the last one, their fixed cost dominating). The unit vectors are
    # normalised, their squares summed as numpy's einsum summed them when the shipped model's
    # recordings were parsed, (x^2 + z^2) + y^2 (the model depends on these bits;
    # tests/inputs/leap/test_frames.py compares them with einsum's); every position is finite
    # and of sane size (NaN and inf compare false), and is scaled to SI.
    # The converted numbers go straight into one flat list, the array's contents in order.
    flat: list[float] = []
    try:
        for start in range(0, len(vectors), _HAND_ROWS):
            for v in vectors[start : start + _UNIT_ROWS]:
                if v is _NAN_ROW:
                    flat += _NAN_ROW
                    continue
                x, y, z = v
                n = math.sqrt((x * x + z * z) + y * y)
                if not 0.5 < n < 1.5:  # also NaN and inf
                    raise _Retry
                flat += (x / n, y / n, z / n)
            for v in vectors[start + _UNIT_ROWS : start + _HAND_ROWS]:
                if v is _NAN_ROW:
                    flat += _NAN_ROW
                    continue
                x, y, z = v
                if not (abs(x) <= MAX_ABS_MM and abs(y) <= MAX_ABS_MM and abs(z) <= MAX_ABS_MM):
                    raise _Retry
                flat += (x * MM, y * MM, z * MM)
    except OverflowError:  # an int too large for a float
        raise _Retry from None
    arr = np.array(flat).reshape(len(blocks), _HAND_ROWS, 3)
    out = []
    for k in hands.values():
        hid, htype, grab, pinch = info[k]  # type: ignore[misc]
        out.append(_hand(arr[k], hid, htype, grab, pinch, present[k], extended[k]))
    return LeapFrame(id=fid, timestamp=float(ts) * 1e-6, hands=out)


def _hand(
    b: NDArray[np.float64],
    hid: int,
    htype: str,
    grab: float,
    pinch: float,
    present: list[bool],
    extended: list[bool],
) -> LeapHand:
    """A hand whose arrays are views of its block ``b`` (rows as in _HAND_ROWS)."""
    return LeapHand(
        id=hid,
        type=htype,
        palm_position=b[_PALM],
        palm_normal=b[_NORMAL],
        direction=b[_DIRECTION],
        palm_velocity=b[_VELOCITY],
        grab_strength=grab,
        pinch_strength=pinch,
        present=np.array(present),
        tips=b[_TIPS:_JOINTS],
        tip_directions=b[_TIP_DIRS:_PALM],
        extended=np.array(extended),
        joints=b[_JOINTS:].reshape(5, 5, 3),
    )


def decode_message(data: bytes | str, max_bytes: int = 65507) -> Any:
    """The JSON value of one datagram or WebSocket message (UTF-8 JSON), not yet validated.

    Raises
    ------
    MalformedFrame
        reasons ``oversized``, ``not_utf8``, ``bad_json``, ``not_finite``.
    """
    if len(data) > max_bytes:
        raise MalformedFrame("oversized", f"{len(data)} bytes > {max_bytes}")
    # First pydantic-core's parser (pydantic's own dependency): the same values as json's, floats
    # to the bit (tests/inputs/leap/test_frames.py), in about half the time. Whatever it refuses
    # (NaN and Infinity among them, lone surrogates, deep nesting) goes to json for the verdict.
    # It reads the bytes and refuses any that are not UTF-8 (outside strings they are not JSON,
    # inside them it checks), so what it accepts needs no decoding first: the text is made only
    # for json's verdict, and bytes that are not UTF-8 are still `not_utf8` (test_frames.py).
    try:
        return from_json(data, allow_inf_nan=False)
    except ValueError:
        pass
    if isinstance(data, bytes):
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise MalformedFrame("not_utf8", str(exc)) from None
    else:
        text = data
    try:
        return _DECODER.decode(text)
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
    frame = scan_datagram(data, max_bytes)
    if frame is not None:
        return frame
    return parse_frame(decode_message(data, max_bytes))


def scan_datagram(data: bytes | str, max_bytes: int = 65507) -> LeapFrame | None:
    """The frame of a message that is a plain valid frame, read in one compiled pass
    (``_frame_scan``: the same frame as :func:`parse_frame` gives, to the bit, at a fraction of
    its cost when the caches are cold); None for anything else (a protocol message, a frame
    it is not sure of, a malformed one), which :func:`decode_message` and :func:`parse_frame`
    then decide."""
    if len(data) > max_bytes:
        return None
    if isinstance(data, str):
        if not data.isascii():
            return None
        data = data.encode("ascii")
    scanned = scan_frame(data)
    if scanned is None:
        return None
    fid, ts, info, arr = scanned
    hands = [_hand(b, *h) for b, h in zip(arr, info, strict=True)]
    return LeapFrame(id=fid, timestamp=float(ts) * 1e-6, hands=hands)


def reject_json_constant(name: str) -> float:
    """``json.loads``'s ``parse_constant`` hook: NaN and Infinity are not JSON."""
    raise MalformedFrame("not_finite", f"JSON constant {name}")


# NaN/Infinity are not JSON; Python accepts them, so they are rejected at the constant hook. One
# decoder for all messages: json.loads with a hook builds a new one (and its scanner) per call.
_DECODER = json.JSONDecoder(parse_constant=reject_json_constant)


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
