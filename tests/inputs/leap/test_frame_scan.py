"""The compiled scan of plain frames (``_frame_scan``) against the general parser.

Whatever the message, :func:`scan_datagram` either declines (None) or gives exactly the frame
:func:`parse_frame` gives, every array to the bit; it never accepts a message the general path
refuses. Checked on the shared real recordings, on synthetic frames written in every way JSON
allows (ints, ``-0``, exponents, whitespace, unknown keys), and on thousands of mutated ones.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sparsectl.plugins.inputs.leap.frame import (
    LeapFrame,
    LeapHand,
    MalformedFrame,
    decode_message,
    parse_datagram,
    parse_frame,
    scan_datagram,
)
from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap
from sparsectl.plugins.inputs.leap.udp import encode_frame

SCALARS = ("id", "type", "grab_strength", "pinch_strength")
ARRAYS = tuple(f.name for f in dataclasses.fields(LeapHand) if f.name not in SCALARS)


def general(data: bytes | str) -> LeapFrame | str:
    """The general path's frame, or the reason it refuses the message."""
    try:
        return parse_frame(decode_message(data))
    except MalformedFrame as exc:
        return exc.reason


def assert_same(a: LeapFrame, b: LeapFrame) -> None:
    assert (a.id, a.timestamp, len(a.hands)) == (b.id, b.timestamp, len(b.hands))
    assert type(a.id) is int and type(a.timestamp) is float
    for x, y in zip(a.hands, b.hands, strict=True):
        assert [getattr(x, n) for n in SCALARS] == [getattr(y, n) for n in SCALARS]
        assert math.copysign(1, x.grab_strength) == math.copysign(1, y.grab_strength)
        for name in ARRAYS:
            u, v = getattr(x, name), getattr(y, name)
            assert (u.dtype, u.shape) == (v.dtype, v.shape), name
            assert u.tobytes() == v.tobytes(), name  # NaN where absent, -0.0 kept


def check(data: bytes | str) -> bool:
    """Scan and general path agree on ``data``; True when the scan took it."""
    fast = scan_datagram(data)
    slow = general(data)
    if fast is None:
        return False
    assert isinstance(slow, LeapFrame), f"the scan accepted what the general path refuses: {slow}"
    assert_same(fast, slow)
    return True


def synthetic(seed: int, n: int) -> list[bytes]:
    gen = SyntheticLeap(SynthConfig(rate_hz=120, n_segments=8), np.random.default_rng(seed))
    return [encode_frame(s.frame) for s in gen.samples() if s.frame is not None][:n]


def test_synthetic_frames_take_the_scan_and_match() -> None:
    msgs = synthetic(0, 1500)
    assert sum(check(m) for m in msgs) == len(msgs)
    # and through parse_datagram, str messages (a WebSocket's text frames) included
    for m in msgs[:200]:
        assert_same(parse_datagram(m.decode()), parse_datagram(m))


def test_real_recordings_take_the_scan_and_match(shared_data: Path) -> None:
    paths = sorted((shared_data / "leap_multimodal_users01-12").glob("user_*/test_pose/*.jsonl.gz"))
    assert paths
    taken = total = 0
    for path in paths[::4]:  # a quarter of the files: every person, most shapes
        with gzip.open(path, "rb") as fh:
            for line in fh:
                if line.strip():
                    total += 1
                    taken += check(line.strip())
    assert total > 1000
    assert taken == total  # a real device's frames are plain frames


def _rewritten(obj: Any, rng: np.random.Generator) -> str:
    """``obj`` as JSON written another valid way: whitespace, key order within the limits of
    the scan (hands before pointables), numbers as ints, -0, exponents."""

    def num(x: float) -> str:
        r = rng.random()
        if isinstance(x, int):  # ids, finger types, timestamps: "-0" is the integer 0
            return "-0" if x == 0 and r < 0.5 else str(x)
        if x == 0 and r < 0.3:
            return str(rng.choice(["0.0", "-0.0", "0e0", "0E-3"]))
        if x.is_integer() and r < 0.5 and 2 <= abs(x) < 1e6:  # an int coordinate
            return str(int(x))
        if r < 0.7:
            return f"{x:.6e}"
        return repr(x)

    def write(v: Any) -> str:
        sp = str(rng.choice(["", " ", "\n  ", "\t"]))
        if isinstance(v, dict):
            items = (json.dumps(k) + sp + ":" + sp + write(x) for k, x in v.items())
            return "{" + sp + ("," + sp).join(items) + sp + "}"
        if isinstance(v, list):
            return "[" + sp + ("," + sp).join(write(x) for x in v) + sp + "]"
        if isinstance(v, bool) or v is None or isinstance(v, str):
            return json.dumps(v)
        return num(v)

    return write(obj)


def test_other_valid_spellings_match() -> None:
    rng = np.random.default_rng(3)
    taken = 0
    for m in synthetic(1, 400):
        obj = json.loads(m)
        if rng.random() < 0.3:  # unknown keys of every kind are skipped
            obj["interactionBox"] = {"center": [0, 200, 0], "size": [235.2, 235.2, 147.7]}
            obj["gestures"] = []
            obj["r"] = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
            obj["note"] = 'a "quoted" \\ string \u00e9'.encode("ascii", "backslashreplace").decode()
            for h in obj["hands"]:
                h["sphereRadius"] = 55.1
                h["armBasis"] = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
                h["confidence"] = None
        taken += check(_rewritten(obj, rng))
    assert taken > 350  # all but the few a spelling sends to the general path (ints in strengths)


def test_two_hands_and_empty_frames() -> None:
    m = json.loads(synthetic(2, 50)[10])
    assert m["hands"]
    left = json.loads(json.dumps(m))
    left["hands"][0]["id"] = 99
    left["hands"][0]["type"] = "left"
    for p in left["pointables"]:
        p["handId"] = 99
    both = dict(m, hands=m["hands"] + left["hands"])
    both["pointables"] = m["pointables"] + left["pointables"]
    assert check(json.dumps(both))
    frame = scan_datagram(json.dumps(both))
    assert frame is not None and [h.type for h in frame.hands] == ["right", "left"]
    assert check('{"id": 7, "timestamp": 1000, "hands": []}')
    assert check('{"id": 7, "timestamp": 1000.5, "hands": [], "pointables": []}')


@pytest.mark.parametrize(
    "edit",
    [
        lambda o: o.update(hands=o["hands"] * 2),  # a hand id twice
        lambda o: o.update(pointables=o["pointables"][:1] * 2),  # a finger twice
        lambda o: o["pointables"][0].update(handId=12345),  # an unlisted hand
        lambda o: o["hands"][0].update(grabStrength=1),  # an int strength (clipped there)
        lambda o: o["hands"][0].update(grabStrength=1.0000001),
        lambda o: o.update(id=2.0),  # an integral float id
        lambda o: o.update(timestamp=2**60),
        lambda o: o["hands"][0].update(palmPosition=[1e400, 0, 0]),
        lambda o: o["hands"][0].update(palmNormal=[0, 0, 0]),
        lambda o: o["hands"][0].update(palmPosition=[9000, 0, 0]),
        lambda o: o["hands"][0].update(palmPosition=[1, 2]),
        lambda o: o["hands"][0].update(palmPosition=[True, 0, 0]),
        lambda o: o["hands"][0].update(palmPosition=None),
        lambda o: o["hands"][0].update(type="middle"),
        lambda o: o["hands"][0].pop("direction"),
        lambda o: o["pointables"][0].update(type=5),
        lambda o: o["pointables"][0].update(extended=1),
        lambda o: o["pointables"][0].pop("tipPosition"),
        lambda o: o.update(hands={}),
        lambda o: o.update(pointables=None),
        lambda o: o.update(deep=json.loads("[" * 40 + "]" * 40)),  # nested past the scan's 32
        lambda o: o.pop("id"),
    ],
)
def test_frames_the_scan_declines(edit: Any) -> None:
    obj = json.loads(synthetic(4, 30)[20])
    assert obj["hands"] and obj["pointables"]
    edit(obj)
    msg = json.dumps(obj)
    assert scan_datagram(msg) is None
    general(msg)  # whatever the general path says (a frame or its reason) stands


@pytest.mark.parametrize(
    "text",
    [
        b'{"id": 1, "timestamp": 5, "hands": [], "id": 2}',  # a key twice: JSON's last wins
        b'{"pointables": [], "id": 1, "timestamp": 5, "hands": []}',  # pointables first
        b'{"\\u0069d": 1, "timestamp": 5, "hands": []}',  # an escaped key
        b'{"id": 1, "timestamp": 5, "hands": []} x',  # trailing bytes
        b'{"id": 1, "timestamp": 5, "hands": [], "n": "\\uZZZZ"}',  # a bad escape
        b'{"id": 1, "timestamp": 5, "hands": [], "n": "\xc3\xa9"}',  # non-ASCII
        b'{"id": 1, "timestamp": 5, "hands": [], "n": 01}',  # a leading zero
        b'{"id": 1, "timestamp": 5, "hands": [], "n": NaN}',
        b'{"id": 1, "timestamp": -5, "hands": []}',
        b'{"id": 1, "timestamp": 5, "hands": [],}',
        b"",
        b"[]",
        b'{"serviceVersion": "4.1.0", "version": 6}',  # a protocol message
    ],
)
def test_texts_the_scan_declines(text: bytes) -> None:
    assert scan_datagram(text) is None


def test_mutated_messages_never_disagree() -> None:
    """Random edits of valid frames (bytes changed, cut, doubled, inserted): the scan takes a
    message only when the general path gives the same frame."""
    rng = np.random.default_rng(11)
    alphabet = list(b'{}[]",:-+.eE0123456789 \\tfnlu') + [0x80, 0xFF, 0x00, 0x0A]
    msgs = synthetic(5, 200)
    taken = 0
    for i in range(6000):
        m = bytearray(msgs[i % len(msgs)])
        for _ in range(int(rng.integers(1, 4))):
            k = int(rng.integers(0, len(m)))
            op = rng.integers(0, 4)
            if op == 0:
                m[k] = int(rng.choice(alphabet))
            elif op == 1:
                del m[k : k + int(rng.integers(1, 8))]
            elif op == 2:
                m[k:k] = m[k : k + int(rng.integers(1, 8))]
            else:
                m.insert(k, int(rng.choice(alphabet)))
        taken += check(bytes(m))
    # most edits break the frame; those that do not (a digit changed) take the scan
    assert 100 < taken < 6000


def test_tools_are_no_fingers() -> None:
    """SDK v2 sends a pen or stick in view as a pointable with ``"tool": true`` (with or
    without a finger type, held by a listed hand or by none): the frame is the frame without
    it, on the scan and the general path alike, not a malformed one."""
    base = next(f for f in map(json.loads, synthetic(3, 300)) if f["hands"])
    hand_id = base["hands"][0]["id"]
    tool = {"id": 99, "tool": True, "tipPosition": [5.0, 150.0, -20.0], "direction": [0, 0, -1]}
    tool.update(length=80.0, width=6.0, touchZone="none", timeVisible=0.5)
    variants = [
        {**tool, "handId": -1},
        {**tool, "handId": hand_id},
        {**tool, "handId": hand_id, "type": 1, "extended": True},
    ]
    want = general(json.dumps(base))
    assert isinstance(want, LeapFrame)
    for extra in variants:
        for where in (0, len(base["pointables"])):  # first or last
            frame = dict(base, pointables=[*base["pointables"]])
            frame["pointables"].insert(where, extra)
            data = json.dumps(frame)
            assert scan_datagram(data) is None  # declined: the general path leaves it out
            got = parse_datagram(data)
            assert_same(got, want)
    # held by the hand in the place of a finger the hand lacks: still no finger
    ringless = dict(base, pointables=[p for p in base["pointables"] if p["type"] != 3])
    want = general(json.dumps(ringless))
    assert isinstance(want, LeapFrame) and scan_datagram(json.dumps(ringless)) is not None
    frame = dict(ringless, pointables=[*ringless["pointables"], {**variants[2], "type": 3}])
    assert scan_datagram(json.dumps(frame)) is None
    assert_same(parse_datagram(json.dumps(frame)), want)
    # a pointable that says it is no tool is a finger as before, and needs its type
    no_type = {**tool, "tool": False, "handId": hand_id}
    frame = dict(base, pointables=[*base["pointables"], no_type])
    assert general(json.dumps(frame)) == "missing"
