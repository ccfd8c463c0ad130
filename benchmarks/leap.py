"""Issue 8's measured goals for the Leap gesture stream (seed 004, sections 2.1 and 2.3).

Prints JSON with:

- ``synthetic``: gesture accuracy on a long seeded synthetic stream (9 gestures, transitions,
  no-hand periods, seed 004's jitter, dropped frames): the raw MLP per frame on steady frames,
  and the leap input's debounced output (goal: at least 98% of frames).
- ``filter``: how much of the jitter the Kalman filter removes: palm and index fingertip RMS
  error against the true path, raw and filtered, per axis (mm).
- ``real``: the LeapGesture recordings of the nine gestures' finger combinations, split by time
  block (5-fold leave-one-block-out; goal: at least 90% of frames).
- ``latency``: per frame at 120 Hz, parse (JSON datagram) + filter + classify + state machine
  and mapping, p50/p99/max in ms (goal: p99 under 1 ms).
- ``malformed``: 10,000 malformed datagrams over loopback UDP, counted and dropped.

    .venv/bin/python benchmarks/leap.py --json [--quick]
"""

from __future__ import annotations

import argparse
import json
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def synthetic_accuracy(segments: int, seed: int) -> dict[str, Any]:
    from sparsectl.plugins.inputs.leap.gesture_features import NO_HAND, hand_features
    from sparsectl.plugins.inputs.leap.plugin import LeapInput, train_default_classifier
    from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap

    model = train_default_classifier(seed + 1000)
    gen = SyntheticLeap(SynthConfig(n_segments=segments), np.random.default_rng(seed))
    ok = n = 0
    for s in gen.samples():
        if s.frame is None or s.label in ("", NO_HAND):
            continue
        n += 1
        ok += int(model.predict(hand_features(s.frame.hands[0]))[0] == s.label)
    leap = LeapInput({"synthetic": {"n_segments": segments}}, rng=np.random.default_rng(seed))
    with leap:
        t = 0.0
        while not leap.done():
            leap.poll(t)
            t += 1 / 60
        m = leap.metrics()
    return {
        "segments": segments,
        "steady_frames": n,
        "mlp_accuracy_steady_frames": ok / n,
        "input_debounced_accuracy": m["gesture_accuracy"],
        "note": "debounced accuracy counts every frame with a known label (steady gestures and "
        "no-hand), including the debounce delay after each change",
    }


def filter_jitter(seed: int) -> dict[str, Any]:
    from sparsectl.plugins.inputs.leap.filter import HandFilter
    from sparsectl.plugins.inputs.leap.synth import Segment, SynthConfig, SyntheticLeap

    out: dict[str, Any] = {}
    for motion in ("still", "circle"):
        cfg = SynthConfig(
            script=[Segment(gesture="G4", duration_s=60, motion=motion, radius_mm=40, period_s=4)]
        )
        hf = HandFilter()
        raw_p, flt_p, raw_t, flt_t = [], [], [], []
        for i, s in enumerate(SyntheticLeap(cfg, np.random.default_rng(seed)).samples()):
            if s.frame is None:
                continue
            h = s.frame.hands[0]
            p, tips, _ = hf.step(s.t, h.palm_position, h.tips)
            if i < 60:  # the first second: the filter settling
                continue
            raw_p.append(h.palm_position - s.true_palm)
            flt_p.append(p - s.true_palm)
            raw_t.append(h.tips[1] - s.true_tips[1])
            flt_t.append(tips[1] - s.true_tips[1])

        def rms(a: list) -> list[float]:
            return [round(float(x), 3) for x in np.sqrt(np.mean(np.square(a), axis=0)) * 1e3]

        out[motion] = {
            "palm_raw_rms_mm_xyz": rms(raw_p),
            "palm_filtered_rms_mm_xyz": rms(flt_p),
            "index_tip_raw_rms_mm_xyz": rms(raw_t),
            "index_tip_filtered_rms_mm_xyz": rms(flt_t),
        }
        rp, fp = np.linalg.norm(rms(raw_p)), np.linalg.norm(rms(flt_p))
        out[motion]["palm_error_removed_fraction"] = round(float(1 - fp / rp), 3)
    out["model"] = "constant velocity, accel_std 1.0 m/s^2, R from seed 004's jitter"
    return out


def real_accuracy(data: Path, quick: bool) -> dict[str, Any]:
    from sparsectl.plugins.inputs.leap.gesture_eval import (
        load_gesture_recordings,
        time_block_accuracy,
    )

    folder = data / "leap_fingers_extended"
    if not folder.is_dir():
        return {"skipped": f"{folder} not found"}
    recs = load_gesture_recordings(folder)
    res = time_block_accuracy(recs, folds=[4] if quick else None, train_stride=3)
    res["features"] = "bending+geometry (20)"
    return res


def latency(seed: int, n: int) -> dict[str, Any]:
    from sparsectl import GestureEvent, Tick
    from sparsectl.plugins.grasp.gestures.mapping import GestureMapping
    from sparsectl.plugins.inputs.leap.frame import parse_datagram
    from sparsectl.plugins.inputs.leap.plugin import LeapInput
    from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap
    from sparsectl.plugins.inputs.leap.udp import encode_frame

    gen = SyntheticLeap(
        SynthConfig(rate_hz=120, n_segments=max(8, n // 150), drop_prob=0.0),
        np.random.default_rng(seed),
    )
    data = [encode_frame(s.frame) for s in gen.samples() if s.frame is not None][:n]
    leap = LeapInput(rng=np.random.default_rng(0))
    leap.open()
    planner = GestureMapping().open()
    times, cpu = [], []
    for i, d in enumerate(data):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        frame = parse_datagram(d)
        ev = leap.process(frame, frame.timestamp)
        events: list[Any] = [ev] if ev is not None else []
        events.append(GestureEvent(t=frame.timestamp, gesture=leap.current))
        planner.step(Tick(i, frame.timestamp, 1 / 120, events=events))
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    leap.close()
    ms = np.asarray(times[50:]) * 1e3  # skip warm-up
    cpu_ms = np.asarray(cpu[50:]) * 1e3
    return {
        "frames": int(len(ms)),
        "rate_hz": 120,
        "bytes_per_frame": int(np.mean([len(d) for d in data])),
        "p50_ms": round(float(np.percentile(ms, 50)), 4),
        "p99_ms": round(float(np.percentile(ms, 99)), 4),
        "max_ms": round(float(ms.max()), 4),
        "cpu_p50_ms": round(float(np.percentile(cpu_ms, 50)), 4),
        "cpu_p99_ms": round(float(np.percentile(cpu_ms, 99)), 4),
        "note": "wall-clock percentiles include time the process was preempted; on a shared, "
        "overloaded machine compare cpu_* (thread CPU time) and the load average below",
        "chain": "parse_datagram + LeapInput.process (Kalman, features, MLP, debounce) + "
        "GestureMapping.step (FSM, pointing, mapping)",
    }


def malformed(seed: int, n: int = 10_000) -> dict[str, Any]:
    from sparsectl.plugins.inputs.leap.plugin import LeapInput

    rng = np.random.default_rng(seed)
    payloads = []
    for i in range(n):
        k = i % 5
        if k == 0:
            payloads.append(rng.bytes(int(rng.integers(1, 500))))
        elif k == 1:
            payloads.append(b'{"id": 1, "timestamp": 5, "hands": [{"id": ')
        elif k == 2:
            payloads.append(
                b'{"id": 1, "timestamp": 5, "hands": [{"id": 1, "palmPosition": '
                b'[NaN, 0, 0], "palmNormal": [0,-1,0], "direction": [0,0,-1]}]}'
            )
        elif k == 3:
            payloads.append(b'{"id": "x", "timestamp": 5, "hands": []}')
        else:
            payloads.append(b"[" * 40000)
    with LeapInput({"source": "udp"}, rng=np.random.default_rng(0)) as leap:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.perf_counter()
        try:
            for i in range(0, n, 200):
                for p in payloads[i : i + 200]:
                    tx.sendto(p, ("127.0.0.1", leap.port))
                leap._rx.wait(0.05)
                leap.poll(i / 1000)
            while leap._rx.wait(0.1):
                leap.poll(n / 1000)
        finally:
            tx.close()
        wall = time.perf_counter() - t0
        m = leap.metrics()
    return {
        "sent": n,
        "counted_malformed": m["malformed"],
        "valid_frames": m["frames"],
        "by_reason": m["malformed_by_reason"],
        "wall_s": round(wall, 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    ap.add_argument("--quick", action="store_true", help="smaller runs (one real-data fold)")
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    out: dict[str, Any] = {}
    t0 = time.perf_counter()
    out["synthetic"] = synthetic_accuracy(40 if args.quick else 200, args.seed)
    out["filter"] = filter_jitter(args.seed)
    out["latency"] = latency(args.seed, 2000 if args.quick else 6000)
    out["malformed"] = malformed(args.seed)
    out["real"] = real_accuracy(Path(args.data), args.quick)
    out["goals"] = {
        "synthetic_accuracy_ge_0.98": out["synthetic"]["input_debounced_accuracy"] >= 0.98,
        "real_accuracy_ge_0.90": out["real"].get("accuracy_smoothed_debounced", 0) >= 0.90,
        "p99_lt_1ms": out["latency"]["p99_ms"] < 1.0,
        "cpu_p99_lt_1ms": out["latency"]["cpu_p99_ms"] < 1.0,
        "malformed_all_counted": out["malformed"]["counted_malformed"] == 10_000,
    }
    import os

    out["machine"] = {
        "cpus": os.cpu_count(),
        "loadavg_1min": os.getloadavg()[0],
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
