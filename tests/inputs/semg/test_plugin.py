"""The `semg` input plugin: decisions from a replayed stream, the UDP bridge, model files,
bad input, recording to Rerun, and the `sparsectl emg fit|eval` commands."""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest
import yaml

from sparsectl import build
from sparsectl.plugins.inputs.semg.decoder import ModelMismatchError
from sparsectl.plugins.inputs.semg.plugin import SemgInput
from sparsectl.plugins.inputs.semg.sources import SyntheticSourceConfig, encode_packet, synthesize
from sparsectl.types import DecisionEvent

FAST = {"max_train_windows": 800}
TRAIN = {"kind": "synthetic", "repetitions": 2, "seed_offset": 5}


def run_stream(plugin, seconds, rate=100.0):
    events = []
    for i in range(int(seconds * rate)):
        events += plugin.poll(i / rate)
        if plugin.done():
            break
    return events


def test_replayed_synthetic_stream_drives_close_open_pinch():
    cfg = {
        "source": {"kind": "synthetic", "repetitions": 1, "hold_s": 3.0, "rest_s": 2.0},
        "train_source": TRAIN,
        "decoder": FAST,
    }
    with build("inputs", {"type": "semg", **cfg}) as plugin:
        events = run_stream(plugin, 30.0)
        assert plugin.done()  # the replay ended (17 s of protocol)
        m = plugin.metrics()
    assert all(isinstance(e, DecisionEvent) for e in events)
    assert all(e.onset <= e.t for e in events)
    # the commands that lasted (a ramp-up may pass through another class for a few windows)
    ends = [e.onset for e in events[1:]] + [17.0]
    held = [(e.label, e.onset) for e, end in zip(events, ends, strict=True) if end - e.onset > 0.5]
    assert [lab for lab, _ in held] == [
        "hold",
        "power",
        "hold",
        "open",
        "hold",
        "precision",
        "hold",
    ]
    # cues at 2 s (close), 7 s (open), 12 s (pinch): each decided within 0.5 s
    for (_, onset), cue in zip(held[1::2], (2.0, 7.0, 12.0), strict=True):
        assert cue < onset < cue + 0.5
    assert m["windows"] > 1000 and m["events"] == len(events)
    assert m["online_window_accuracy"] > 0.9
    assert m["decision_delay_s"]["mean"] <= 0.3
    assert m["compute_ms"]["p50"] < 5.0
    assert "window accuracy" in plugin.summary()
    json.dumps(m)  # JSON-serialisable for metrics.json


def test_model_is_saved_then_loaded_and_mismatches_refused(tmp_path):
    path = tmp_path / "semg.npz"
    cfg = {"source": {"kind": "synthetic", "repetitions": 1}, "train_source": TRAIN}
    cfg |= {"decoder": FAST, "model_path": str(path)}
    p = SemgInput(cfg).open()
    assert path.exists() and p.metrics()["model"].startswith("trained")
    p.close()
    p = SemgInput(cfg).open()
    assert p.metrics()["model"] == f"loaded {path}"
    p.close()
    other = {**cfg, "decoder": {**FAST, "features": ["mav", "rms"]}}
    with pytest.raises(ModelMismatchError, match="features"):
        SemgInput(other).open()
    eight = {**cfg, "source": {"kind": "synthetic", "n_channels": 8, "repetitions": 1}}
    with pytest.raises(ModelMismatchError, match="8 channels.*trained on 4"):
        SemgInput(eight).open()
    udp = {**cfg, "source": {"kind": "udp", "n_channels": 6}}
    with pytest.raises(ModelMismatchError, match="n_channels is 6"):
        SemgInput(udp).open()


def test_udp_bridge_decisions_and_bad_datagrams(tmp_path):
    path = tmp_path / "m.npz"
    SemgInput({"train_source": TRAIN, "decoder": FAST}).fit(path)
    plugin = SemgInput(
        {"source": {"kind": "udp", "n_channels": 4, "fs": 1000.0}, "model_path": str(path)}
    ).open()
    rec = synthesize(SyntheticSourceConfig(repetitions=1), np.random.default_rng(3))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        addr = plugin.address
        events = []
        seq = 0
        # 4 s of rest then 3 s of closing, in 20-sample datagrams; one is lost on the way
        span = rec.data[1000:8000]
        for k, start in enumerate(range(0, len(span), 20)):
            if k != 50:
                tx.sendto(encode_packet(seq, start / 1000, span[start : start + 20]), addr)
            seq += 1
            if k % 10 == 0:
                time.sleep(0.002)  # let the receiver keep up (loopback buffer)
                events += plugin.poll(k * 0.02)
        tx.sendto(b"\x00" * 7, addr)
        tx.sendto(encode_packet(seq, 0.0, np.zeros((20, 3))), addr)  # 3 channels
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            events += plugin.poll(8.0)
            m = plugin.metrics()
            if m["udp"]["malformed"] >= 2 and m["udp"]["received"] >= len(span) // 20 - 1:
                break
            time.sleep(0.01)
    finally:
        tx.close()
        plugin.close()
        plugin.close()
    m = plugin.metrics()
    assert m["udp"]["gaps"] == 1
    assert m["udp"]["malformed_by_reason"] == {"short": 1, "channels": 1}
    assert m["issues"].get("channels") == 1
    labels = [e.label for e in events]
    assert "power" in labels  # the closing was decided from the live stream
    assert labels[-1] == "hold" or m["issues"]["channels"] == 1


def test_rerun_recording_has_raw_features_scores_and_decisions(tmp_path):
    import rerun as rr

    from sparsectl.recording import Recorder
    from sparsectl.testing import recorded_rows

    path = tmp_path / "semg.rrd"
    stream = rr.RecordingStream("semg-test")
    stream.set_sinks(rr.FileSink(str(path)))
    rec = Recorder(stream).scoped("/input")
    cfg = {
        "source": {"kind": "synthetic", "repetitions": 1, "hold_s": 2.0, "rest_s": 1.0},
        "train_source": TRAIN,
        "decoder": FAST,
    }
    with SemgInput(cfg, recorder=rec) as plugin:
        for i in range(400):
            rec.set_time(i, i / 100)
            plugin.poll(i / 100)
    stream.disconnect()
    entities = recorded_rows(path)
    assert "/input/raw/extensor_digitorum" in entities
    assert "/input/features" in entities
    assert "/input/proba/close" in entities
    assert "/input/decisions" in entities and "/input/decision" in entities


def _write_config(tmp_path, extra=None):
    cfg = {
        "name": "semg-cli",
        "seed": 1,
        "input": {
            "type": "semg",
            "source": {"kind": "synthetic", "repetitions": 2, "hold_s": 3.0, "rest_s": 2.0},
            "train_source": {"kind": "synthetic", "repetitions": 2, "hold_s": 3.0, "rest_s": 2.0},
            "decoder": {**FAST, "classifier": "lda"},
            "model_path": str(tmp_path / "model.npz"),
            "evaluation": {"by": "repetition", "test": [1]},
            **(extra or {}),
        },
    }
    path = tmp_path / "semg.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_cli_fit_and_eval(tmp_path, capsys):
    from sparsectl.cli import main

    path = _write_config(tmp_path)
    assert main(["emg", "fit", str(path)]) == 0
    assert (tmp_path / "model.npz").exists()
    assert "trained lda" in capsys.readouterr().out
    code = main(
        ["emg", "eval", str(path), "--json", "--classifiers", "lda,svm", "--png", str(tmp_path)]
    )
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["classifier"] for r in out["results"]] == ["lda", "svm"]
    for r in out["results"]:
        assert r["window_accuracy"] > 0.9 and len(r["confusion"]) == 4
        assert (tmp_path / f"confusion_{r['classifier']}_64ms.png").exists()
    assert main(["emg", "eval", str(path), "--classifiers", "lda"]) == 0
    assert "accuracy" in capsys.readouterr().out


def test_cli_user_errors_exit_2(tmp_path, capsys):
    from sparsectl.cli import main

    no_input = tmp_path / "x.yaml"
    no_input.write_text("name: x\n")
    assert main(["emg", "fit", str(no_input)]) == 2
    assert "type: semg" in capsys.readouterr().err
    bad_split = _write_config(tmp_path, {"evaluation": {"by": "trial", "test": [7]}})
    assert main(["emg", "eval", str(bad_split)]) == 2
    assert "no trial [7]" in capsys.readouterr().err


def test_pipeline_run_caches_the_trained_decoder(tmp_path, monkeypatch):
    from sparsectl import config
    from sparsectl.pipeline import execute

    monkeypatch.setenv("SPARSECTL_CACHE_DIR", str(tmp_path / "cache"))
    doc = {
        "name": "semg-cache",
        "seed": 3,
        "loop": {"rate_hz": 50, "duration_s": 3.0},
        "input": {
            "type": "semg",
            "source": {"kind": "synthetic", "repetitions": 1, "hold_s": 1.0, "rest_s": 1.0},
            "train_source": TRAIN,
            "decoder": FAST,
        },
        "record": {"rrd": False},
    }
    run = config.validate(doc)
    first = execute(run, tmp_path / "run1")
    second = execute(run, tmp_path / "run2")
    assert first.exit_code == 0 and second.exit_code == 0, first.metrics.get("error")
    assert first.metrics["input"]["model"].startswith("trained")
    assert second.metrics["input"]["model"].startswith("cached")
    assert (tmp_path / "run1" / "semg_model.npz").exists()
    # a model from another feature set is a user error (exit 2, one line), not a traceback
    bad = config.validate(
        {
            **doc,
            "input": {
                **doc["input"],
                "model_path": str(tmp_path / "run1" / "semg_model.npz"),
                "decoder": {**FAST, "features": ["rms"]},
            },
        }
    )
    res = execute(bad, tmp_path / "run3")
    assert res.exit_code == 2 and "features" in res.metrics["error"]


def test_bridge_replays_a_recording_into_a_udp_run(tmp_path):
    from sparsectl.plugins.inputs.semg.bridge import send_recording

    path = tmp_path / "m.npz"
    SemgInput({"train_source": TRAIN, "decoder": FAST}).fit(path)
    plugin = SemgInput({"source": {"kind": "udp", "n_channels": 4}, "model_path": str(path)})
    plugin.open()
    try:
        rec = synthesize(SyntheticSourceConfig(repetitions=1), np.random.default_rng(4))
        part = rec.select(np.arange(rec.data.shape[0]) < 2000)  # 2 s = 100 datagrams
        t0 = time.monotonic()
        assert send_recording(part, plugin.address, block=20, realtime=True) == 100
        assert time.monotonic() - t0 >= 1.9  # paced to the recording's own clock
        deadline = time.monotonic() + 2.0
        while plugin.metrics().get("udp", {}).get("samples", 0) < 2000:
            plugin.poll(2.0)
            assert time.monotonic() < deadline
        m = plugin.metrics()
        assert m["udp"]["gaps"] == 0 and m["udp"]["malformed"] == 0
        assert m["windows"] == (2000 - 64) // 16 + 1
    finally:
        plugin.close()
    with pytest.raises(ValueError, match="block must be"):
        send_recording(part, ("127.0.0.1", 9), block=0)


def test_loop_replay_and_emit_every():
    cfg = {
        "source": {
            "kind": "synthetic",
            "repetitions": 1,
            "hold_s": 1.0,
            "rest_s": 1.0,
            "postures": ["close"],
        },
        "train_source": TRAIN,
        "decoder": FAST,
        "loop_replay": True,
        "emit": "every",
    }
    with SemgInput(cfg) as plugin:
        n = plugin._rec.data.shape[0]  # 1 s rest + 1 s close + 1 s rest = 3000 samples
        assert n == 3000
        events = run_stream(plugin, 7.0)
        assert not plugin.done()  # looping never ends
        m = plugin.metrics()
    # one event per increment, ~ (7 s - 64 ms) / 16 ms of them, through two replays
    assert m["windows"] == len(events) and 420 <= len(events) <= 440
    powers = [e.onset for e in events if e.label == "power"]
    # "power" is decided in each replay: its cue is at 1 s, and again at 4 s in the second
    assert min(powers) < 1.5 and any(4.0 < p < 4.6 for p in powers)
