"""The cursor inputs: scripted, simulated user, replay (CSV and .rrd), udp-cursor."""

from __future__ import annotations

import json
import math
import socket

import numpy as np
import pytest
from pydantic import ValidationError

from sparsectl.errors import UserError
from sparsectl.plugin import Tick
from sparsectl.plugins.grasp.subspace.tasks import named_control_point
from sparsectl.plugins.inputs.cursor.replay import ReplayCursor
from sparsectl.plugins.inputs.cursor.scripted import ScriptedCursor
from sparsectl.plugins.inputs.cursor.simulated_user import SimulatedUser, fitts_time
from sparsectl.plugins.inputs.cursor.udp import UdpCursor, parse_datagram


def _run(device, seconds, rate=60.0):
    out = []
    for i in range(int(round(seconds * rate)) + 1):
        out += list(device.poll(i / rate))
    return out


# --------------------------------------------------------------------------- scripted


def test_scripted_waypoints_timing_and_interpolation():
    cfg = {
        "waypoints": [
            {"to": [0.0, 0.0], "move_s": 0.0, "hold_s": 0.5},
            {"to": [1.0, 2.0], "move_s": 1.0, "hold_s": 0.5, "click": True},
        ],
        "interpolation": "linear",
    }
    with ScriptedCursor(cfg) as dev:
        np.testing.assert_allclose(dev.position(0.25)[0], [0, 0])
        np.testing.assert_allclose(dev.position(1.0)[0], [0.5, 1.0])  # halfway, linear
        np.testing.assert_allclose(dev.position(1.6)[0], [1.0, 2.0])
        events = _run(dev, 2.1)
        assert dev.done()
        assert sum(e.click for e in events) == 1  # one click, on arrival
        first_click = next(e for e in events if e.click)
        assert first_click.t == pytest.approx(1.5, abs=1 / 60)
    with ScriptedCursor({**cfg, "interpolation": "min-jerk"}) as dev:
        # min-jerk: slow start (at 10 % of the move it has covered under 1 %), symmetric middle
        assert np.linalg.norm(dev.position(0.6)[0]) < 0.01 * math.hypot(1, 2)
        np.testing.assert_allclose(dev.position(1.0)[0], [0.5, 1.0], atol=1e-12)
    with ScriptedCursor({**cfg, "interpolation": "step"}) as dev:
        np.testing.assert_allclose(dev.position(1.4)[0], [0.0, 0.0])


def test_scripted_repeat_never_ends():
    cfg = {
        "waypoints": [{"to": [0, 0], "move_s": 0}, {"to": [1, 0], "move_s": 0.5}],
        "repeat": True,
    }
    with ScriptedCursor(cfg) as dev:
        _run(dev, 3.0)
        assert not dev.done()
        np.testing.assert_allclose(dev.position(0.25)[0], dev.position(0.25)[0])


def test_scripted_pose_names_resolve_to_the_embedding(hand_space):
    data, emb = hand_space
    cfg = {"waypoints": [{"to": "idle", "move_s": 0}, {"to": "power/hold", "move_s": 1.0}]}
    with ScriptedCursor(cfg, embedder=emb, data=data) as dev:
        np.testing.assert_allclose(dev.points[1], named_control_point(emb, data, "power/hold"))
        # the medoid is one of the embedded frames of that name
        assert np.min(np.linalg.norm(emb.embedding_ - dev.points[1], axis=1)) < 1e-12


def test_scripted_unknown_pose_name_lists_the_known_ones(hand_space):
    data, emb = hand_space
    cfg = {"waypoints": [{"to": "power_grasp/closed"}]}
    with pytest.raises(
        ValueError, match=r"no training frames are named 'power_grasp/closed'.*power/hold"
    ):
        ScriptedCursor(cfg, embedder=emb, data=data).open()
    with pytest.raises(ValueError, match="needs a dataset and a fitted embedder"):
        ScriptedCursor(cfg).open()


def test_scripted_config_rejects_bad_values():
    with pytest.raises(ValidationError):
        ScriptedCursor({"waypoints": []})
    with pytest.raises(ValidationError):
        ScriptedCursor({"waypoints": [{"to": [0, 0], "move_s": -1}]})


# --------------------------------------------------------------------------- simulated user


def test_fitts_time_known_values():
    # ID = log2(D/W + 1): D = 7 W -> 3 bits; at 12 bits/s plus a 0.1 s intercept
    assert fitts_time(7.0, 1.0, 12.0, 0.1) == pytest.approx(0.1 + 3 / 12)
    assert fitts_time(0.0, 1.0, 12.0, 0.0) == 0.0


def _user(hand_space, **cfg):
    data, emb = hand_space
    return SimulatedUser(
        {"follow_planner": False, "targets": ["power/hold"], "dwell_s": 0.5, **cfg},
        embedder=emb,
        data=data,
        rng=np.random.default_rng(3),
    )


def test_simulated_user_reaches_a_named_pose_and_finishes(hand_space):
    data, emb = hand_space
    goal = named_control_point(emb, data, "power/hold")
    with _user(hand_space) as user:
        events = _run(user, 10.0)
        assert user.done()
        m = user.metrics()
    width = user.width
    # ends within the target (tremor is tiny), took at least one aimed stroke
    assert np.linalg.norm(events[-1].z - goal) < width
    assert m["strokes"] >= 1 and m["reach_times_s"]
    # the first reach takes at least Fitts' time of the first stroke
    d0 = np.linalg.norm(events[0].z - goal)
    assert m["reach_times_s"][0] >= fitts_time(d0, width, 12.0, 0.1) - 1e-9


def test_simulated_user_without_noise_reaches_in_one_stroke_in_fitts_time(hand_space):
    data, emb = hand_space
    goal = named_control_point(emb, data, "power/hold")
    with _user(hand_space, noise=0.0, tremor=0.0) as user:
        events = _run(user, 3.0)
        m = user.metrics()
    assert m["strokes"] == 1 and m["corrections"] == 0
    d0 = np.linalg.norm(events[0].z - goal)
    # the stroke takes Fitts' time; the person sees it has arrived after the reaction time
    expected = fitts_time(d0, user.width, 12.0, 0.1) + user.config.reaction_s
    assert m["reach_times_s"][0] == pytest.approx(expected, abs=2 / 60)
    np.testing.assert_allclose(events[-1].z, goal, atol=1e-12)


def test_simulated_user_bandwidth_and_determinism(hand_space):
    def reach(throughput, seed=3):
        data, emb = hand_space
        with SimulatedUser(
            {
                "follow_planner": False,
                "targets": ["precision-index/hold"],
                "throughput": throughput,
            },
            embedder=emb,
            data=data,
            rng=np.random.default_rng(seed),
        ) as user:
            ev = _run(user, 8.0)
            return user.metrics()["reach_times_s"][0], np.array([e.z for e in ev])

    slow, a = reach(4.0)
    fast, b = reach(40.0)
    assert fast < slow
    _, a2 = reach(4.0)
    np.testing.assert_array_equal(a, a2)  # same seed, same trail
    _, a3 = reach(4.0, seed=4)
    assert not np.array_equal(a, a3)


def test_simulated_user_follows_the_planner_status(hand_space):
    data, emb = hand_space
    with SimulatedUser({}, embedder=emb, data=data, rng=np.random.default_rng(0)) as user:
        tick = Tick(0, 0.0, 1 / 60)
        tick.info["grasp"] = {"phase": "approach", "preshape": "idle", "target": "power/hold"}
        user.feedback(tick)
        user.poll(0.0)
        assert user.goal_name == "idle"
        tick.info["grasp"] = {"phase": "grasp", "preshape": "idle", "target": "power/hold"}
        user.feedback(tick)
        user.poll(1 / 60)
        assert user.goal_name == "power/hold"
        tick.info["grasp"] = {"phase": "over", "target": None}
        user.feedback(tick)
        user.poll(2 / 60)
        assert user.goal is None


# --------------------------------------------------------------------------- replay


def test_replay_csv(tmp_path):
    path = tmp_path / "cursor.csv"
    path.write_text("t,x,y,click\n0.0,0,0,0\n0.5,1,1,1\n1.0,2,0,0\n", encoding="utf-8")
    with ReplayCursor({"path": str(path)}) as dev:
        assert [len(dev.poll(t)) for t in (0.0, 0.25, 0.5, 0.75)] == [1, 0, 1, 0]
        assert not dev.done()
        (last,) = dev.poll(1.0)
        np.testing.assert_allclose(last.z, [2, 0])
        assert dev.done()
    with ReplayCursor({"path": str(path), "speed": 2.0}) as dev:
        assert len(dev.poll(0.5)) == 3  # everything within half the time


def test_replay_csv_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x\n0,1\n", encoding="utf-8")
    with pytest.raises(UserError, match="needs the columns t, x, y"):
        ReplayCursor({"path": str(bad)}).open()
    bad.write_text("t,x,y\n0,1,oops\n", encoding="utf-8")
    with pytest.raises(UserError, match=r"bad.csv:2: not a number"):
        ReplayCursor({"path": str(bad)}).open()
    with pytest.raises(UserError, match="no such file"):
        ReplayCursor({"path": str(tmp_path / "missing.rrd")}).open()


def test_replay_reads_back_the_cursor_of_a_recorded_run(tmp_path):
    from sparsectl import config
    from sparsectl.pipeline import execute
    from sparsectl.testing.doubles import doubles_registry

    reg = doubles_registry(ScriptedCursor, ReplayCursor)
    script = {
        "type": "scripted",
        "waypoints": [
            {"to": [0.1, 0.2], "move_s": 0},
            {"to": [0.7, -0.3], "move_s": 0.5, "click": True},
            {"to": [-0.2, 0.4], "move_s": 0.4},
        ],
    }
    base = {
        "seed": 1,
        "loop": {"rate_hz": 50, "duration_s": 2.0},
        "robot": {"type": "point-robot"},
        "grasp": {"type": "cursor-to-joints"},
    }
    run = config.validate({"name": "rec", **base, "input": script}, registry=reg)
    res = execute(run, tmp_path / "a", registry=reg)
    assert res.status == "ok", res.metrics.get("error")
    rrd = tmp_path / "a" / "recording.rrd"
    with ScriptedCursor(script) as original:
        expected = np.array([original.position(i / 50)[0] for i in range(int(0.9 * 50) + 1)])
    with ReplayCursor({"path": str(tmp_path / "a")}) as dev:
        assert len(dev.times) == len(expected)
        np.testing.assert_allclose(dev.times, np.arange(len(expected)) / 50, atol=1e-9)
        np.testing.assert_allclose(dev.points, expected, rtol=1e-6, atol=1e-6)  # float32 storage
        assert dev.clicks.sum() == 1 and dev.times[dev.clicks][0] == pytest.approx(0.5)
    # and it drives a run of its own
    run2 = config.validate(
        {"name": "replayed", **base, "input": {"type": "replay", "path": str(rrd)}}, registry=reg
    )
    res2 = execute(run2, tmp_path / "b", registry=reg)
    assert res2.status == "ok" and res2.metrics["ended_by"] == "input done"
    assert res2.metrics["input"]["events"] == len(expected)


# --------------------------------------------------------------------------- udp-cursor


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"\xff\xfe", "not json"),
        (b"{not json", "not json"),
        (b"[1, 2]", "not an object"),
        (b'{"x": 1}', "no x/y"),
        (b'{"x": "a", "y": 1}', "not a number"),
        (b'{"x": true, "y": 1}', "not a number"),
        (b'{"x": NaN, "y": 1}', "not finite"),
        (b'{"z": [1]}', "bad z"),
        (b'{"x": 1, "y": 2, "click": "yes"}', "bad click"),
        (b'{"x": 1, "y": 2, "reset": 1}', "bad reset"),
        (b" " * 5000, "too large"),
    ],
)
def test_udp_malformed_datagrams_are_named(data, reason):
    assert parse_datagram(data) == reason


def test_udp_cursor_receives_and_drops(tmp_path):
    with UdpCursor({}) as dev:
        assert dev.port > 0
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for msg in (
                b'{"x": 0.5, "y": -0.25}',
                b"garbage",
                b'{"z": [1, 2], "click": true}',
                b'{"x": 1}',
                b'{"x": 0, "y": 0, "reset": true}',
            ):
                tx.sendto(msg, ("127.0.0.1", dev.port))
            events = []
            for k in range(200):  # loopback delivery is quick but not instantaneous
                events += dev.poll(k / 60)
                if len(events) == 3 and sum(dev.malformed.values()) == 2:
                    break
        finally:
            tx.close()
        assert [e.z.tolist() for e in events] == [[0.5, -0.25], [1.0, 2.0], [0.0, 0.0]]
        assert [e.click for e in events] == [False, True, False]
        assert [e.reset for e in events] == [False, False, True]
        m = dev.metrics()
        assert m["received"] == 3 and m["malformed"] == 2
        assert m["malformed_by_reason"] == {"not json": 1, "no x/y": 1}
    assert dev.poll(1.0) == []  # closed: nothing, no error


def test_udp_cursor_only_listens_on_loopback():
    with pytest.raises(ValidationError, match="loopback"):
        UdpCursor({"host": "0.0.0.0"})
    UdpCursor({"host": "::1"})  # accepted (not opened)


def test_udp_cursor_idle_timeout():
    with UdpCursor({"idle_timeout_s": 0.5}) as dev:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.sendto(json.dumps({"x": 0, "y": 0}).encode(), ("127.0.0.1", dev.port))
        tx.close()
        for k in range(100):
            if dev.poll(k * 0.01):
                break
        assert not dev.done()
        dev.poll(5.0)
        assert dev.done()
