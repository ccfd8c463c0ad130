"""The leap input end to end: synthetic stream, loopback UDP, malformed floods, replays."""

from __future__ import annotations

import itertools
import json
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sparsectl import GestureEvent, HandFrameEvent, Tick
from sparsectl.plugins.grasp.gestures.mapping import GestureMapping
from sparsectl.plugins.inputs.leap import gesture_eval
from sparsectl.plugins.inputs.leap.frame import frame_to_json
from sparsectl.plugins.inputs.leap.gesture_eval import load_gesture_recordings, time_block_accuracy
from sparsectl.plugins.inputs.leap.plugin import LeapInput
from sparsectl.plugins.inputs.leap.recordings import read_recording, record_stream
from sparsectl.plugins.inputs.leap.synth import Segment, SynthConfig, SyntheticLeap
from sparsectl.plugins.inputs.leap.udp import LeapSender, UdpReceiver, encode_frame

SYNTH = {"n_segments": 30}
# the decision before v2: a change within 4 frames at >= 0.6. The shipped rule (5 frames at
# >= 0.85, chosen on real hands for reject safety) leaves some of the synthetic stream's frames
# unsure, which the accuracy below counts (docs/leap.md, "Measured")
FAST = {
    "debounce_frames": 4,
    "smooth_s": 0.0,
    "hold_s": 0.0,
    "min_confidence": 0.6,
    "sure_frames": 0,
}


_RECORDINGS: dict[Path, list[gesture_eval.Recording]] = {}


def real_recordings(folder: Path) -> list[gesture_eval.Recording]:
    """``load_gesture_recordings(folder)``, parsed once per process: two tests (the time split
    and ``leap-train``) read the same nine real recordings, and parsing them takes seconds."""
    key = Path(folder).resolve()
    if key not in _RECORDINGS:
        _RECORDINGS[key] = load_gesture_recordings(folder)
    return _RECORDINGS[key]


def run_input(plugin: LeapInput, dt: float = 1 / 60, t_max: float = 120.0) -> list:
    out = []
    t = 0.0
    while not plugin.done() and t < t_max:
        out.append((t, plugin.poll(t)))
        t += dt
    return out


def test_the_old_kalman_choice_is_accepted_with_a_deprecation_warning() -> None:
    leap = LeapInput({"synthetic": SYNTH, "kalman": "filterpy"}, rng=np.random.default_rng(0))
    with pytest.warns(DeprecationWarning, match="`kalman` is deprecated"), leap:
        assert leap.poll(0.0) is not None


def test_open_inputs_keep_the_long_lived_objects_out_of_the_collector() -> None:
    """``gc.freeze`` at open: a full collection (46-62 ms in the latency benchmark) then does not
    walk the imports, the model or anything else alive before the first tick; the last input
    to close gives them back, so cyclic garbage among them is freed after all."""
    import gc
    import weakref

    class Cycle:
        pass

    before = gc.get_freeze_count()
    cycle = Cycle()
    cycle.me = cycle  # type: ignore[attr-defined]
    alive = weakref.ref(cycle)
    a = LeapInput({"synthetic": SYNTH}, rng=np.random.default_rng(0)).open()
    b = LeapInput({"synthetic": SYNTH}, rng=np.random.default_rng(1))
    try:
        assert gc.get_freeze_count() > before
        assert not any(o is cycle for o in gc.get_objects())  # not walked by collections
        del cycle
        gc.collect()
        assert alive() is not None  # frozen garbage stays while frozen
        b.open()
        a.close()  # b is still open: still frozen
        gc.collect()
        assert alive() is not None and gc.get_freeze_count() > before
    finally:
        a.close()
        b.close()
    if before == 0:  # no input was open before this test: all given back
        assert gc.get_freeze_count() == 0
        gc.collect()
        assert alive() is None


def test_synthetic_gestures_accuracy_and_jitter() -> None:
    cfg = {"synthetic": SYNTH, **FAST}
    with LeapInput(cfg, rng=np.random.default_rng(0)) as leap:
        ticks = run_input(leap)
        m = leap.metrics()
    assert m["gesture_accuracy"] >= 0.97, m
    # seed 004's z jitter (8.18 mm) dominates; the filter at least halves the palm's error
    assert m["palm_rms_error_filtered_mm"] < 0.6 * m["palm_rms_error_raw_mm"]
    kinds = {type(e) for _, evs in ticks for e in evs}
    assert kinds == {HandFrameEvent, GestureEvent}
    assert m["gesture_changes"] >= 20 and m["frame_gaps"] > 0  # dropped frames were seen


def test_udp_lockstep_matches_the_direct_stream() -> None:
    def gestures(cfg: dict) -> list[tuple[float, str]]:
        with LeapInput(cfg, rng=np.random.default_rng(0)) as leap:
            got = [
                (round(t, 6), e.gesture)
                for t, evs in run_input(leap)
                for e in evs
                if isinstance(e, GestureEvent)
            ]
            metrics = leap.metrics()
        return got, metrics

    direct, _ = gestures({"synthetic": {"n_segments": 8}})
    via_udp, m = gestures({"source": "udp", "send": "synthetic", "synthetic": {"n_segments": 8}})
    assert via_udp == direct
    assert m["port"] > 0 and m["datagrams"] == m["frames"] and m["malformed"] == 0


def _malformed(rng: np.random.Generator, good: bytes, n: int) -> list[bytes]:
    frame = json.loads(good)
    kinds = []
    for i in range(n):
        k = i % 8
        if k == 0:
            kinds.append(rng.bytes(int(rng.integers(1, 400))))
        elif k == 1:
            kinds.append(good[: int(rng.integers(1, len(good) - 1))])
        elif k == 2:
            f = json.loads(good)
            f["hands"][0]["palmPosition"] = "up"
            kinds.append(json.dumps(f).encode())
        elif k == 3:
            kinds.append(good.replace(b'"palmPosition":[', b'"palmPosition":[NaN,', 1))
        elif k == 4:
            f = json.loads(good)
            f["hands"][0]["palmPosition"] = [1e308, 0, 0]
            kinds.append(json.dumps(f).encode())
        elif k == 5:
            f = dict(frame)
            del f["hands"]
            kinds.append(json.dumps(f).encode())
        elif k == 6:
            kinds.append(b"{" + b" " * 40000 + b"}")  # oversized
        else:
            f = json.loads(good)
            f["pointables"][0]["type"] = 7
            kinds.append(json.dumps(f).encode())
    return kinds


def test_ten_thousand_malformed_datagrams_are_counted_and_dropped() -> None:
    rng = np.random.default_rng(1)
    # the loop below sends frames[0] to frames[90]: 3 s of the fist (180 frames less the
    # dropped ones) are plenty (60 s took 2 s to generate for 3,500 frames never sent)
    gen = SyntheticLeap(SynthConfig(script=[Segment(gesture="G2", duration_s=3)]), rng)
    frames = [s.frame for s in gen.samples() if s.frame is not None]
    assert len(frames) > 100
    good = encode_frame(frames[0])
    bad = _malformed(rng, good, 10_000)
    arm_cmds = []
    planner = GestureMapping().open()
    with LeapInput({"source": "udp", "timeout_s": 5.0}, rng=np.random.default_rng(0)) as leap:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            n_good = 0
            for i in range(100):  # 100 ticks: 100 malformed + 1 valid frame each
                for data in bad[i * 100 : (i + 1) * 100]:
                    tx.sendto(data, ("127.0.0.1", leap.port))
                if i % 10 == 0:
                    tx.sendto(encode_frame(frames[i]), ("127.0.0.1", leap.port))
                    n_good += 1
                t = i / 60
                leap._rx.wait(0.05)
                evs = leap.poll(t)
                arm_cmds.append(planner.step(Tick(i, t, 1 / 60, events=evs)))
            for _ in range(20):  # let the last datagrams arrive
                if not leap._rx.wait(0.02):
                    break
                leap.poll(2.0)
        finally:
            tx.close()
        m = leap.metrics()
    assert m["malformed"] == 10_000
    assert m["frames"] == n_good
    assert set(m["malformed_by_reason"]) >= {
        "bad_json",
        "wrong_type",
        "not_finite",
        "out_of_range",
        "missing",
        "oversized",
    }
    # the planner never saw anything but valid events and mapped a hand that did not move
    assert planner.fsm.state == "mapping"
    positions = np.array([c.wrist.position for c in arm_cmds])
    assert np.all(np.isfinite(positions)) and np.ptp(positions, axis=0).max() < 0.03


def test_silent_stream_goes_to_hold_after_timeout() -> None:
    rng = np.random.default_rng(2)
    gen = SyntheticLeap(SynthConfig(script=[Segment(gesture="G2", duration_s=5)]), rng)
    frames = [s.frame for s in gen.samples() if s.frame is not None]
    planner = GestureMapping().open()
    cfg = {"source": "udp", "timeout_s": 0.25, **FAST}
    with LeapInput(cfg, rng=np.random.default_rng(0)) as leap:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            states = []
            for i in range(60):
                t = i / 60
                if i < 30:  # half a second of frames, then silence
                    tx.sendto(encode_frame(frames[i]), ("127.0.0.1", leap.port))
                    leap._rx.wait(0.05)
                evs = leap.poll(t)
                planner.step(Tick(i, t, 1 / 60, events=evs))
                states.append(planner.fsm.state)
        finally:
            tx.close()
        m = leap.metrics()
    assert m["timeouts"] == 1
    # no hand before the first frames: hold; then the fist maps
    assert states[0] == "hold" and states[25] == "mapping" and states[-1] == "hold"
    # hold comes 0.25 s (15 ticks) after the last frame, not before
    assert states.index("hold", 25) in range(29 + 15, 29 + 18)


def test_sender_recorder_and_jsonl_replay(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    gen = SyntheticLeap(SynthConfig(n_segments=3, drop_prob=0.0), rng)
    frames = [s.frame for s in gen.samples() if s.frame is not None][:120]
    rx = UdpReceiver().open()  # on a free port, bound before the sender starts
    out = tmp_path / "rec.jsonl"
    result: dict = {}
    rec = threading.Thread(
        target=lambda: result.update(
            record_stream(rx, out, max_frames=len(frames), idle_timeout_s=3.0)
        )
    )
    rec.start()
    try:
        LeapSender(lambda: iter(frames), rx.port, rate_hz=600).run()
        rec.join(10)
    finally:
        rx.close()
    assert result == {"frames": len(frames), "malformed": 0, "protocol_messages": 0}
    back = read_recording(out)
    assert [f.id for f in back] == [f.id for f in frames]
    np.testing.assert_allclose(back[-1].hands[0].joints, frames[-1].hands[0].joints, atol=1e-6)
    with LeapInput({"source": "replay", "file": str(out)}, rng=np.random.default_rng(0)) as leap:
        run_input(leap)
        assert leap.metrics()["frames"] == len(frames)


def test_replay_needs_a_file() -> None:
    with pytest.raises(ValueError, match="file is required"):
        LeapInput.Config(source="replay")
    with pytest.raises(ValueError, match="send applies to source 'udp'"):
        LeapInput.Config(send="synthetic")


def test_lmr_replay_of_a_real_recording(shared_data: Path) -> None:
    path = shared_data / "leap_fingers_extended" / "r11111.lmr"
    frames = read_recording(path)
    assert len(frames) == 2037
    five = sum(int(f.hands[0].present.sum() == 5) for f in frames)
    assert five / len(frames) > 0.7  # the README: the old SDK drops fingers
    # frames of the old SDK survive the LeapJS writer and parser
    assert json.loads(json.dumps(frame_to_json(frames[0])))["hands"][0]["id"] == 2  # "#2"
    with LeapInput(
        {"source": "replay", "file": str(path), "replay_speed": 4.0}, rng=np.random.default_rng(0)
    ) as leap:
        run_input(leap, dt=1 / 30)
        m = leap.metrics()
    assert m["frames"] == 2037 and m["malformed"] == 0


def test_real_recordings_time_split_accuracy(shared_data: Path) -> None:
    recs = real_recordings(shared_data / "leap_fingers_extended")
    assert sorted(r.label for r in recs) == [f"G{i}" for i in range(1, 10)]
    # one fold (the last fifth of every recording, in time) to keep the suite fast; the
    # benchmark runs all five
    res = time_block_accuracy(recs, folds=[4], train_stride=10)
    assert res["accuracy_smoothed_debounced"] >= 0.9, res


def test_the_aubo_mapping_config_runs(tmp_path: Path) -> None:
    """configs/leap_aubo_mapping.yaml, shortened: UDP stream -> FSM -> aubo-i5, recorded."""
    pytest.importorskip("pybullet")
    from sparsectl import config
    from sparsectl.pipeline import execute

    path = Path(__file__).resolve().parents[3] / "configs" / "leap_aubo_mapping.yaml"
    run = config.load(path, ["loop.duration_s=6.0"])
    result = execute(run, tmp_path)
    m = result.metrics
    assert m["status"] == "ok", m.get("error")
    assert m["input"]["malformed"] == 0 and m["input"]["datagrams"] == m["input"]["frames"]
    states = [t["to"] for t in m["grasp"]["transitions"] if t["kind"] == "state"]
    assert states[:3] == ["hold", "recognition", "mapping"]  # no hand, G4, then the fist
    # the arm follows the hand's circle: a few millimetres at most (PD servo lag)
    assert m["grasp"]["tracking_arm_rms_m"] < 0.01
    from sparsectl.testing import recorded_rows

    paths = set(recorded_rows(tmp_path / "recording.rrd"))
    assert {"/grasp/fsm", "/grasp/state", "/input/gesture", "/input/hand/palm"} <= paths


def test_thread_sender_at_wall_clock_rate() -> None:
    import time

    cfg = {
        "source": "udp",
        "send": "synthetic",
        "send_mode": "thread",
        "synthetic": {"script": [{"gesture": "G4", "duration_s": 0.5}], "drop_prob": 0.0},
        **FAST,
    }
    with LeapInput(cfg, rng=np.random.default_rng(0)) as leap:
        start = time.perf_counter()
        gestures = []
        while not leap.done() and time.perf_counter() - start < 5.0:
            for e in leap.poll(time.perf_counter() - start):
                if isinstance(e, GestureEvent):
                    gestures.append(e.gesture)
            time.sleep(0.01)
        elapsed = time.perf_counter() - start
        m = leap.metrics()
    assert elapsed < 5.0  # the loop ended because done() said so
    assert m["frames"] == 30 and m["malformed"] == 0  # 0.5 s at 60 Hz
    assert elapsed >= 0.45  # paced by the frames' timestamps, not sent in a burst
    assert gestures[-1] == "G4"


def test_a_loop_goes_on_in_ids_and_timestamps_and_every_pass_is_heard(tmp_path: Path) -> None:
    """A recording shorter than a second played in a loop, by leap-send, by the input's own
    replay and sender, and the synthetic stream: each pass goes on from the last (as a
    device's frames do), so the receiver takes every frame instead of dropping the passes
    after the first as stale (or, for the synthetic stream, hanging on a clock that went
    back)."""
    from sparsectl.plugins.inputs.leap.udp import looped, pass_period, schedule

    gen = SyntheticLeap(
        SynthConfig(drop_prob=0.0, script=[Segment(gesture="G4", duration_s=0.5)]),
        np.random.default_rng(1),
    )
    frames = [s.frame for s in gen.samples() if s.frame is not None]
    n = len(frames)
    sched = list(itertools.islice(schedule(lambda: iter(frames), loop=True), 3 * n))
    sent = [json.loads(data) for _, data in sched]
    assert [f["id"] for f in sent] == list(range(3 * n))  # ids 0..n-1, then on
    assert all(b["timestamp"] > a["timestamp"] for a, b in zip(sent, sent[1:], strict=False))
    dues = [due for due, _ in sched]
    period = pass_period(frames, None)
    assert period == pytest.approx(n / 60) and dues[n] == pytest.approx(period)
    assert dues == sorted(dues) and dues[2 * n + 5] == pytest.approx(2 * period + dues[5])
    payloads = [b"a", b"b"]  # pre-encoded messages carry no time: the same, pass after pass
    assert [d for _, d in itertools.islice(schedule(lambda: payloads, loop=True), 5)] == [
        b"a",
        b"b",
        b"a",
        b"b",
        b"a",
    ]
    assert looped(payloads, 3) == payloads
    # over UDP from a sender, and from the input's own replay and sender
    rec = tmp_path / "short.jsonl"
    rec.write_text("".join(json.dumps(frame_to_json(f)) + "\n" for f in frames))
    with LeapInput({"source": "udp"}, rng=np.random.default_rng(0)) as leap:
        sender = LeapSender(lambda: iter(frames), leap.port, rate_hz=600, loop=True)
        thread = threading.Thread(target=lambda: sender.run(), daemon=True)
        thread.start()
        deadline = time.monotonic() + 10
        while leap.metrics()["frames"] < 3 * n and time.monotonic() < deadline:
            leap._rx.wait(0.05)
            leap.poll(0.0)
        sender.request_stop()
        thread.join(5)
        m = leap.metrics()
    assert m["frames"] >= 3 * n and m["stale_frames"] == 0, m
    for cfg in ({"source": "replay"}, {"source": "udp", "send": "file"}, {"source": "synthetic"}):
        short = {"script": [{"gesture": "G4", "duration_s": 0.5}], "drop_prob": 0.0}
        extra = {"synthetic": short} if cfg["source"] == "synthetic" else {"file": str(rec)}
        leap = LeapInput({**cfg, **extra, "loop": True, **FAST}, rng=np.random.default_rng(0))
        result: dict = {}

        def drive(leap: LeapInput = leap, result: dict = result) -> None:
            with leap:
                for i in range(int(2.0 * 60)):  # 2 s: four passes
                    leap.poll(i / 60)
                result.update(leap.metrics())

        worker = threading.Thread(target=drive, daemon=True)
        worker.start()
        worker.join(30)
        assert not worker.is_alive(), f"{cfg}: the loop hangs"
        assert result["frames"] >= 3 * n and result["stale_frames"] == 0, (cfg, result)


def test_cli_send_and_record(tmp_path: Path) -> None:
    from sparsectl.cli import main

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    out = tmp_path / "cli.jsonl"
    rec = threading.Thread(
        target=main,
        args=(
            [
                "leap-record",
                str(out),
                "--port",
                str(port),
                "--idle-timeout",
                "2",
                "--duration",
                "8",
            ],
        ),
    )
    rec.start()
    import time

    time.sleep(0.3)
    assert (
        main(
            [
                "leap-send",
                "synthetic",
                "--port",
                str(port),
                "--rate",
                "400",
                "--segments",
                "2",
                "--duration",
                "0.5",
            ]
        )
        == 0
    )
    rec.join(10)
    frames = read_recording(out)
    # about 200 in 0.5 s at 400 Hz (a busy machine may stop the sender late or start it slow)
    assert len(frames) > 20
    ids = [f.id for f in frames]
    assert ids == sorted(ids)
    assert main(["leap-send", str(tmp_path / "missing.jsonl"), "--port", str(port)]) == 2


def test_duplicated_and_reordered_datagrams_are_dropped_as_stale() -> None:
    gen = SyntheticLeap(
        SynthConfig(script=[Segment(gesture="G2", duration_s=2)], drop_prob=0.0),
        np.random.default_rng(3),
    )
    frames = [s.frame for s in gen.samples()]
    order = [0, 1, 2, 2, 4, 3, 5, 6, 6, 7]  # a duplicate, a swap, another duplicate
    with LeapInput({"source": "udp"}, rng=np.random.default_rng(0)) as leap:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for i in order:
                tx.sendto(encode_frame(frames[i]), ("127.0.0.1", leap.port))
            leap._rx.wait(0.2)
            leap.poll(0.1)
        finally:
            tx.close()
        m = leap.metrics()
    assert m["datagrams"] == 10 and m["malformed"] == 0
    assert m["stale_frames"] == 3 and m["frames"] == 7


def test_trained_model_replays_a_real_recording(shared_data: Path, tmp_path: Path) -> None:
    """leap-train on the old SDK's recordings (labels from the r<pattern> file names), then
    the leap input replays one with that model."""
    from sparsectl.cli import main

    folder = shared_data / "leap_fingers_extended"
    model = tmp_path / "lmr.npz"
    assert main(["leap-train", str(folder), "--out", str(model), "--stride", "12"]) == 0
    cfg = {
        "source": "replay",
        "file": str(folder / "r10001.lmr"),
        "replay_speed": 4.0,
        "features": "bending+geometry",
        "model": str(model),
        "smooth_s": 0.25,
    }
    with LeapInput(cfg, rng=np.random.default_rng(0)) as leap:
        labels = [
            e.gesture
            for _, evs in run_input(leap, dt=1 / 60)
            for e in evs
            if isinstance(e, GestureEvent)
        ]
        m = leap.metrics()
    assert m["frames"] == 1132
    # mostly G9 (thumb + pinky); this is the training data, so this checks the plumbing
    assert labels.count("G9") / len(labels) > 0.8
    assert main(["leap-train", str(tmp_path), "--out", str(model)]) == 2  # no recordings


def test_mapping_into_the_table_stops_at_the_force_limit(tmp_path: Path) -> None:
    """The hand presses 32 cm down; the arm's jaws meet the table after about 25 cm."""
    pytest.importorskip("pybullet")
    from sparsectl import config
    from sparsectl.pipeline import execute

    doc = {
        "name": "press",
        "seed": 0,
        "loop": {"rate_hz": 60, "duration_s": 8.0},
        "input": {
            "type": "leap",
            "source": "udp",
            "send": "synthetic",
            "synthetic": {
                "drop_prob": 0.0,
                "script": [
                    {"gesture": "G2", "duration_s": 1.0},
                    {
                        "gesture": "G2",
                        "duration_s": 7.0,
                        "motion": "down",
                        "radius_mm": 320,
                        "period_s": 4.0,
                    },
                ],
            },
        },
        "robot": {"type": "aubo-i5"},
        "grasp": {"type": "gesture-mapping", "limits": {"workspace_min": [-0.8, -0.8, 0.6]}},
        "record": {"rrd": False},
    }
    m = execute(config.validate(doc), tmp_path).metrics
    assert m["status"] == "ok", m.get("error")
    g, robot = m["grasp"], m["robot"]
    # the command stopped following the hand down (it would be 7 cm below the table top)
    assert g["tracking_command_max_m"] > 0.05
    # before the clearance limit (issue 18) the first touch peaked at 804 N; now the tool slows
    # by its distance to the table and stops off it: the 10 N limit holds in every substep
    assert robot["max_contact_force_n"] <= 10.0 and robot["time_above_limit_ms"] == 0
    assert robot["force_stops"] == 0
