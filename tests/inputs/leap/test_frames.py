"""LeapJS frame parsing: valid frames round-trip, malformed ones are rejected with a reason."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from sparsectl.plugins.inputs.leap.frame import (
    JITTER_MM,
    JOINTS,
    MalformedFrame,
    frame_to_json,
    parse_datagram,
    parse_frame,
)


def leapjs_frame() -> dict:
    """A frame as the Leap WebSocket service sends it (subset of its many fields + extras)."""
    return {
        "currentFrameRate": 110.5,
        "id": 4242,
        "timestamp": 123456789,
        "hands": [
            {
                "id": 7,
                "type": "right",
                "palmPosition": [10.0, 200.0, -5.0],
                "palmNormal": [0.0, -1.0, 0.0],
                "palmVelocity": [100.0, 0.0, 0.0],
                "direction": [0.0, 0.0, -1.0],
                "grabStrength": 0.25,
                "pinchStrength": 0.0,
                "confidence": 0.9,
                "sphereRadius": 80.0,
            }
        ],
        "pointables": [
            {
                "id": 71,
                "handId": 7,
                "type": 1,
                "tipPosition": [0.0, 210.0, -90.0],
                "direction": [0.0, 0.0, -1.0],
                "extended": True,
                "carpPosition": [5.0, 200.0, -30.0],
                "mcpPosition": [2.0, 205.0, 30.0],
                "pipPosition": [1.0, 208.0, -60.0],
                "dipPosition": [0.5, 209.0, -80.0],
                "btipPosition": [0.0, 210.0, -92.0],
                "width": 17.0,
            },
            {"id": 99, "handId": 12, "type": 2, "tipPosition": [0, 0, 0]},
        ],
        "interactionBox": {"center": [0, 200, 0]},
    }


def test_parse_converts_to_si_and_ignores_unknown_fields() -> None:
    f = parse_frame(leapjs_frame())
    assert f.id == 4242 and f.timestamp == pytest.approx(123.456789)
    (h,) = f.hands
    np.testing.assert_allclose(h.palm_position, [0.010, 0.200, -0.005])
    np.testing.assert_allclose(h.palm_velocity, [0.1, 0.0, 0.0])
    assert h.present.tolist() == [False, True, False, False, False]
    np.testing.assert_allclose(h.joints[1, 4], [0.0, 0.210, -0.092])
    assert np.isnan(h.tips[0]).all()  # thumb not reported
    assert h.grab_strength == 0.25


def test_roundtrip_json() -> None:
    f = parse_frame(leapjs_frame())
    g = parse_frame(json.loads(json.dumps(frame_to_json(f))))
    np.testing.assert_allclose(g.hands[0].joints, f.hands[0].joints, equal_nan=True)
    assert g.id == f.id and g.timestamp == pytest.approx(f.timestamp)


def test_optional_fields_may_be_missing() -> None:
    obj = {
        "id": 1,
        "timestamp": 0,
        "hands": [
            {
                "id": 1,
                "palmPosition": [0, 150, 0],
                "palmNormal": [0, -1, 0],
                "direction": [0, 0, -1],
            }
        ],
    }
    f = parse_frame(obj)
    assert f.hands[0].type == "unknown" and f.hands[0].grab_strength == 0.0
    assert parse_frame({"id": 2, "timestamp": 10, "hands": []}).hands == []


def _mutate(path: list, value: object) -> dict:
    obj = leapjs_frame()
    cur = obj
    for k in path[:-1]:
        cur = cur[k]
    if value is KeyError:
        del cur[path[-1]]
    else:
        cur[path[-1]] = value
    return obj


@pytest.mark.parametrize(
    ("path", "value", "reason"),
    [
        (["id"], KeyError, "missing"),
        (["hands"], "none", "wrong_type"),
        (["id"], "7", "wrong_type"),
        (["id"], True, "wrong_type"),
        (["timestamp"], -5, "out_of_range"),
        (["hands", 0, "palmPosition"], [1, 2], "wrong_type"),
        (["hands", 0, "palmPosition"], [1, "x", 3], "wrong_type"),
        (["hands", 0, "palmPosition"], [1, math.nan, 3], "not_finite"),
        (["hands", 0, "palmPosition"], [1e300, 0, 0], "out_of_range"),
        (["hands", 0, "palmNormal"], [0, 0, 0], "out_of_range"),
        (["hands", 0, "grabStrength"], 3.0, "out_of_range"),
        (["hands", 0, "type"], "middle", "wrong_type"),
        (["pointables", 0, "type"], 5, "out_of_range"),
        (["pointables", 0, "extended"], "yes", "wrong_type"),
        (["pointables", 0, "tipPosition"], KeyError, "missing"),
    ],
)
def test_malformed_objects_name_the_reason(path: list, value: object, reason: str) -> None:
    with pytest.raises(MalformedFrame) as info:
        parse_frame(_mutate(path, value))
    assert info.value.reason == reason


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"\xff\xfe\x00garbage", "not_utf8"),
        (b'{"id": 1, "timestamp": 2, "hands": [', "bad_json"),
        (b'{"id": 1, "timestamp": NaN, "hands": []}', "not_finite"),
        (b"[1, 2, 3]", "not_object"),
        (b" " * 40000, "oversized"),
        (b"[" * 100000, "oversized"),
    ],
)
def test_malformed_datagrams(data: bytes, reason: str) -> None:
    with pytest.raises(MalformedFrame) as info:
        parse_datagram(data, max_bytes=32768)
    assert info.value.reason == reason


def test_deeply_nested_json_is_bad_json_not_a_crash() -> None:
    with pytest.raises(MalformedFrame) as info:
        parse_datagram(b"[" * 20000, max_bytes=65507)
    assert info.value.reason in ("bad_json", "not_object")


def _random_frame(rng: np.random.Generator, fid: int) -> dict:
    """A LeapJS frame with random contents: ints and floats, optional vectors left out, the
    fingers in random order, one hand or two, sometimes a tool (a pointable of no hand)."""

    def num(scale: float) -> float | int:
        x = float(rng.normal(0.0, scale))
        return int(round(x)) if rng.random() < 0.2 else round(x, int(rng.integers(0, 8)))

    def vec(scale: float = 100.0) -> list:
        return [num(scale) for _ in range(3)]

    def unit() -> list:
        v = rng.normal(size=3)
        v *= rng.uniform(0.6, 1.4) / np.linalg.norm(v)
        return [round(float(x), int(rng.integers(2, 18))) for x in v]

    hands, pointables = [], []
    for hid in range(1, 1 + int(rng.integers(1, 3))):
        h = {
            "id": hid,
            "type": ["left", "right"][hid % 2],
            "palmPosition": vec(),
            "palmNormal": unit(),
            "direction": unit(),
        }
        if rng.random() < 0.8:
            h["palmVelocity"] = vec(300.0)
        hands.append(h)
        for f in rng.permutation(5)[: int(rng.integers(3, 6))]:
            p = {"handId": hid, "type": int(f), "tipPosition": vec(), "extended": bool(f % 2)}
            if rng.random() < 0.9:
                p["direction"] = unit()
            p.update({key: vec() for key in JOINTS if rng.random() < 0.9})
            pointables.append(p)
    if rng.random() < 0.2:
        pointables.append({"handId": 99, "type": 1, "tipPosition": vec(), "direction": unit()})
    return {"id": fid, "timestamp": fid * 8333, "hands": hands, "pointables": pointables}


def test_parse_gives_the_plain_conversion_to_the_bit() -> None:
    """Positions in mm times 1e-3, unit vectors over their norm as numpy computes it (the
    formulas the shipped model's recordings were parsed with), absent vectors NaN, no velocity
    0: exactly, for random frames and the synthetic stream's."""
    from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap
    from sparsectl.plugins.inputs.leap.udp import encode_frame

    rng = np.random.default_rng(7)
    objs = [_random_frame(rng, i) for i in range(400)]
    gen = SyntheticLeap(SynthConfig(n_segments=4, drop_prob=0.0), np.random.default_rng(7))
    objs += [json.loads(encode_frame(s.frame)) for s in gen.samples() if s.frame is not None]

    def positions(rows: list) -> NDArray[np.float64]:
        return np.array(
            [np.full(3, np.nan) if r is None else np.array(r, float) * 1e-3 for r in rows]
        )

    def units(rows: list) -> NDArray[np.float64]:
        u = np.array([np.full(3, np.nan) if r is None else r for r in rows], float)
        return u / np.sqrt(np.einsum("ij,ij->i", u, u))[:, None]

    def same(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
        return a.shape == b.shape and a.tobytes() == b.tobytes()

    for obj in objs:
        frame = parse_frame(obj)
        assert [h.id for h in frame.hands] == [h["id"] for h in obj["hands"]]
        for hand, h in zip(frame.hands, obj["hands"], strict=True):
            mine = {p["type"]: p for p in obj["pointables"] if p["handId"] == h["id"]}
            fingers = [mine.get(f, {}) for f in range(5)]
            assert same(hand.palm_position, positions([h["palmPosition"]])[0])
            assert same(hand.palm_velocity, positions([h.get("palmVelocity", [0, 0, 0])])[0])
            assert same(hand.palm_normal, units([h["palmNormal"]])[0])
            assert same(hand.direction, units([h["direction"]])[0])
            assert same(hand.tips, positions([p.get("tipPosition") for p in fingers]))
            assert same(hand.tip_directions, units([p.get("direction") for p in fingers]))
            joints = [[p.get(key) for key in JOINTS] for p in fingers]
            assert same(hand.joints, positions(sum(joints, [])).reshape(5, 5, 3))
            assert hand.present.tolist() == [bool(p) for p in fingers]
            assert hand.extended.tolist() == [bool(p.get("extended", False)) for p in fingers]


def test_a_finger_listed_twice_is_the_last_pointable_all_of_it() -> None:
    obj = leapjs_frame()
    again = {"id": 72, "handId": 7, "type": 1, "tipPosition": [1.0, 2.0, 3.0]}
    obj["pointables"].append(again)
    (h,) = parse_frame(obj).hands
    np.testing.assert_allclose(h.tips[1], [0.001, 0.002, 0.003])
    assert np.isnan(h.joints[1]).all() and np.isnan(h.tip_directions[1]).all()
    # the earlier pointable's vectors are still checked
    obj["pointables"][0]["mcpPosition"] = [1.0, math.inf, 2.0]
    with pytest.raises(MalformedFrame, match=r"pointables\[0\]\.mcpPosition\[1\]"):
        parse_frame(obj)


@pytest.mark.parametrize(
    ("path", "value"),
    [
        (["timestamp"], 10**400),
        (["hands", 0, "grabStrength"], 10**400),
        (["hands", 0, "palmPosition"], [10**400, 0, 0]),
        (["hands", 0, "palmNormal"], [10**400, 0, 0]),
        (["pointables", 0, "dipPosition"], [0, -(10**400), 0]),
    ],
)
def test_huge_integers_are_out_of_range_not_a_crash(path: list, value: object) -> None:
    """JSON integers have no size limit; one beyond float range is out_of_range (it used to
    escape as an OverflowError, which would have ended the run)."""
    with pytest.raises(MalformedFrame) as info:
        parse_frame(_mutate(path, value))
    assert info.value.reason == "out_of_range"


def test_the_first_problem_of_a_frame_is_the_one_named() -> None:
    """With a bad number early and a bad structure later, the error names the number."""
    obj = _mutate(["hands", 0, "palmPosition"], [1, "x", 3])
    obj["pointables"][0]["type"] = 9
    with pytest.raises(MalformedFrame, match=r"hands\[0\]\.palmPosition\[1\] is not a number"):
        parse_frame(obj)


def test_decode_gives_the_json_values_to_the_bit() -> None:
    """decode_message's fast parser agrees with json.loads on every value (floats to the bit)
    and on what is refused, and refused NaN/Infinity stay not_finite."""
    import struct

    from sparsectl.plugins.inputs.leap.frame import decode_message
    from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap
    from sparsectl.plugins.inputs.leap.udp import encode_frame

    def same(a: Any, b: Any) -> bool:
        if type(a) is not type(b):
            return False
        if isinstance(a, dict):
            return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
        if isinstance(a, list):
            return len(a) == len(b) and all(map(same, a, b))
        if isinstance(a, float):
            return struct.pack("<d", a) == struct.pack("<d", b)
        return bool(a == b)

    rng = np.random.default_rng(3)
    gen = SyntheticLeap(SynthConfig(n_segments=2, drop_prob=0.0), np.random.default_rng(3))
    messages = [encode_frame(s.frame) for s in gen.samples() if s.frame is not None]
    messages += [json.dumps(_random_frame(rng, i)).encode() for i in range(100)]
    for fmt in ("%r", "%.4f", "%.17g", "%.3e", "%.12g"):
        for x in (rng.normal(size=300) * 10.0 ** rng.integers(-30, 30, 300)).tolist():
            messages.append(
                b'{"v": [' + (fmt % x).encode() + b", -0.0, 1E2, 12345678901234567890]}"
            )
    for m in messages:
        assert same(decode_message(m), json.loads(m)), m
        assert same(decode_message(m.decode()), json.loads(m)), m
    assert decode_message(b'{"a": "\\ud800"}') == json.loads(b'{"a": "\\ud800"}')  # as json does
    for bad, reason in (
        (b'{"a": NaN}', "not_finite"),
        (b'{"a": -Infinity}', "not_finite"),
        (b'{"a": 1,}', "bad_json"),
        (b'{"a": "\xff"}', "not_utf8"),
        (b"[" * 5000, "bad_json"),
    ):
        with pytest.raises(MalformedFrame) as info:
            decode_message(bad)
        assert info.value.reason == reason


@pytest.mark.parametrize(
    "bad",
    [
        b'{"a": "\xff"}',
        b'{"a": "\xc3"}',  # a truncated sequence
        b'{"a\xff": 1}',  # in a key
        b'{"a": 1}\xff',  # after the value
        b"\xff{}",  # before it
        b'{"a": 1} \x80',
        b'{"a": "\xed\xa0\x80"}',  # an encoded surrogate
        b'{"a": "\xed\xb2\x80"}',
        b'{"a": "\xf4\x90\x80\x80"}',  # beyond U+10FFFF
        b'{"a": "\xc0\xaf"}',  # overlong
    ],
)
def test_bytes_that_are_not_utf8_are_not_utf8_wherever_they_stand(bad: bytes) -> None:
    """decode_message decodes the text only when the fast parser refuses the bytes: that
    parser must refuse every datagram that is not UTF-8, so the reason stays ``not_utf8``."""
    from sparsectl.plugins.inputs.leap.frame import decode_message

    with pytest.raises(UnicodeDecodeError):
        bad.decode("utf-8")
    with pytest.raises(MalformedFrame) as info:
        decode_message(bad)
    assert info.value.reason == "not_utf8"


# --------------------------------------------------------------------------- the reference:
# the same filter written with six filterpy KalmanFilter objects (the product runs it in floats)

_POS = np.array([0, 2, 4])
_VEL = np.array([1, 3, 5])


class PointKalman:
    """A constant-velocity Kalman filter of one 3-D point (filterpy ``KalmanFilter``).

    Parameters
    ----------
    jitter_m : (3,) measurement std per axis (m).
    accel_std : process acceleration std (m/s^2).
    coast_s : how long a missed point is predicted before its track is dropped (s).
    """

    def __init__(self, jitter_m: NDArray[np.float64], accel_std: float, coast_s: float) -> None:
        from filterpy.kalman import KalmanFilter

        self.kf = KalmanFilter(dim_x=6, dim_z=3)
        self.kf.H = np.zeros((3, 6))
        self.kf.H[np.arange(3), _POS] = 1.0
        self.kf.R = np.diag(np.asarray(jitter_m, float) ** 2)
        self.q = float(accel_std) ** 2
        self.coast_s = float(coast_s)
        self.t_last: float | None = None  # time of the last measurement
        self.t_state: float | None = None  # time the state refers to
        self._F = np.eye(6)
        self._Q = np.zeros((6, 6))

    @property
    def active(self) -> bool:
        return self.t_state is not None

    def _matrices(self, dt: float) -> None:
        # closed-form discrete white-noise acceleration model, per axis block [[dt^4/4, dt^3/2],
        # [dt^3/2, dt^2]] * q; written directly, as filterpy's helper is slow per frame
        F, Q = self._F, self._Q
        q = self.q
        for i in range(3):
            F[2 * i, 2 * i + 1] = dt
            Q[2 * i, 2 * i] = 0.25 * dt**4 * q
            Q[2 * i, 2 * i + 1] = Q[2 * i + 1, 2 * i] = 0.5 * dt**3 * q
            Q[2 * i + 1, 2 * i + 1] = dt**2 * q

    def reset(self, z: NDArray[np.float64], t: float) -> None:
        x = np.zeros(6)
        x[_POS] = z
        self.kf.x = x.reshape(6, 1)
        P = np.zeros((6, 6))
        P[_POS, _POS] = np.diag(self.kf.R)
        P[_VEL, _VEL] = 0.5**2  # a hand entering view moves at up to ~1 m/s
        self.kf.P = P
        self.t_last = self.t_state = t

    def step(self, z: NDArray[np.float64] | None, t: float) -> NDArray[np.float64] | None:
        """Advance to time t with measurement z (3,) m or None; the filtered position or None."""
        if self.t_state is None:
            if z is None:
                return None
            self.reset(z, t)
            return np.asarray(z, float).copy()
        if z is None and self.t_last is not None and t - self.t_last > self.coast_s:
            self.t_last = self.t_state = None
            return None
        dt = t - self.t_state
        if dt < 0 or dt > 1.0:  # time went back (a replay restart) or a long gap: start over
            if z is None:
                self.t_last = self.t_state = None
                return None
            self.reset(z, t)
            return np.asarray(z, float).copy()
        if dt > 0:
            self._matrices(dt)
            self.kf.predict(F=self._F, Q=self._Q)
            self.t_state = t
        if z is not None:
            self.kf.update(np.asarray(z, float).reshape(3, 1))
            self.t_last = t
        return np.asarray(self.kf.x[_POS, 0], dtype=np.float64)

    @property
    def velocity(self) -> NDArray[np.float64]:
        return np.asarray(self.kf.x[_VEL, 0], dtype=np.float64)


class FilterpyHandFilter:
    """The filter of :class:`HandFilter` as six filterpy ``KalmanFilter`` objects.

    Slower (six predict/update calls per frame) but literally filterpy: the test's reference.
    """

    def __init__(
        self,
        jitter_mm: tuple[float, float, float] = JITTER_MM,
        accel_std: float = 1.0,
        coast_s: float = 0.1,
    ) -> None:
        jit = np.asarray(jitter_mm, float) * 1e-3
        self.points = [PointKalman(jit, accel_std, coast_s) for _ in range(6)]

    def reset(self) -> None:
        for kf in self.points:
            kf.t_last = kf.t_state = None

    def step(
        self,
        t: float,
        palm: NDArray[np.float64] | None,
        tips: NDArray[np.float64] | None,
    ) -> tuple[NDArray[np.float64] | None, NDArray[np.float64], NDArray[np.bool_]]:
        """See :meth:`HandFilter.step`."""
        p = self.points[0].step(palm, t)
        out = np.full((5, 3), np.nan)
        live = np.zeros(5, bool)
        for f, kf in enumerate(self.points[1:]):
            z = None
            if tips is not None and np.all(np.isfinite(tips[f])):
                z = tips[f]
            est = kf.step(z, t)
            if est is not None:
                out[f] = est
                live[f] = True
        return p, out, live


def test_hand_filter_equals_filterpy_per_point() -> None:
    """The filter gives filterpy's numbers (one KalmanFilter per point)."""
    from sparsectl.plugins.inputs.leap.filter import HandFilter
    from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap

    gen = SyntheticLeap(SynthConfig(n_segments=6, drop_prob=0.05), np.random.default_rng(1))
    hf = HandFilter(coast_s=0.1)
    ref = FilterpyHandFilter(coast_s=0.1)
    worst, n = 0.0, 0
    for s in gen.samples():
        if s.frame is None:
            continue
        if not s.frame.hands:
            hf.reset()
            ref.reset()
            continue
        h = s.frame.hands[0]
        tips = h.tips.copy()
        if n % 7 < 3:  # the middle fingertip goes missing for 3 of every 7 frames
            tips[2] = np.nan
        n += 1
        palm, ftips, live = hf.step(s.t, h.palm_position, tips)
        rpalm, rtips, rlive = ref.step(s.t, h.palm_position, tips)
        assert (live == rlive).all()
        worst = max(worst, float(np.abs(palm - rpalm).max()))
        worst = max(worst, float(np.nanmax(np.abs(ftips - rtips))))
        assert (np.isnan(ftips) == np.isnan(rtips)).all()
    assert n > 300 and worst < 1e-12


def test_hand_filter_coasts_then_drops_a_track() -> None:
    from sparsectl.plugins.inputs.leap.filter import HandFilter

    hf = HandFilter(coast_s=0.1)
    tips = np.zeros((5, 3))
    for i in range(10):
        hf.step(i / 60, np.zeros(3), tips)
    gone = tips.copy()
    gone[1] = np.nan
    _, out, live = hf.step(10 / 60, np.zeros(3), gone)
    assert live[1] and np.isfinite(out[1]).all()  # predicted
    for i in range(11, 20):
        _, out, live = hf.step(i / 60, np.zeros(3), gone)
    assert not live[1] and np.isnan(out[1]).all()  # 0.15 s > coast_s: dropped
