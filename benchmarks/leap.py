"""The measured goals of the Leap gesture stream (seed 004, sections 2.1 and 2.3; issues 8, 17).

Prints JSON with:

- ``people``: nested leave-people-out on the shared multi-modal recordings (12 people, 16
  shapes; configs/leap_train.yaml's class map): train on 11 plus the synthetic frames, test on
  the 12th, all 12 folds (``--quick``: two), the decision rule chosen per test person on the
  other 11 (``training.leave_people_out``). Per output class, with Leap's tracking failures
  decided as any frame (``without_check``) and as no decision (``with_check``): frames, frames
  without a decision, raw and decided accuracy (goal: every gesture >= 0.90, reject shapes
  >= 0.95 rejected); the state machine's transitions and actions caused by replaying all
  reject shapes (goal: none); the rule chosen on all 12 (``selected_on_all``: the shipped one).
  The fold models are cached (``--no-cache``: refit all 78).
- ``seeds``: how much the figures depend on the network's initialisation: the same
  leave-people-out (not nested: the shipped decision rule, tracking failures as no decision)
  with the network trained from seeds 0..4 (``--seeds``; ``--quick``: two folds). Per seed the
  decided accuracy per class and the reject shapes' transitions, and per class the spread
  over the seeds (``seeds_no_reject_transitions_every_seed``: whether the safety goal holds
  for every seed, not for the shipped one only). The fold models are cached as ``people``'s.
- ``unseen``: the shipped model (``--model``: another), with its decision rule, on labelled
  recordings of people it was not trained on (``--unseen PATH...``, laid out as the shared
  data, whose class map it reads from the model's training report; ``sparsectl leap-eval``
  gives the same): the same figures and goals as ``people``, by person and class, and the
  label audit. Skipped without ``--unseen``.
- ``synthetic``: gesture accuracy on a long seeded synthetic stream (9 gestures, transitions,
  no-hand periods, seed 004's jitter, dropped frames) with the shipped model: per frame on
  steady frames, and the leap input's debounced output (goal: at least 98% of frames).
- ``filter``: how much of the jitter the Kalman filter removes: palm and index fingertip RMS
  error against the true path, raw and filtered, per axis (mm).
- ``real``: the LeapGesture recordings of the nine gestures' finger combinations, split by time
  block (5-fold leave-one-block-out; goal: at least 90% of frames).
- ``latency``: per frame at 120 Hz, parse (JSON datagram) + filter + classify + state machine
  and mapping, p50/p99/max in ms (goal: p99 under 1 ms, judged in wall-clock time and in the
  thread's CPU time, which leaves out the scheduler's preemption by other processes: on a
  shared machine that is most of the wall-clock tail); ``latency_websocket``: the same chain
  on the messages a WebSocket client receives from a ``leap-serve`` process at 120 Hz on
  127.0.0.1; ``latency_paced``: the chain on datagrams handed over at 120 Hz without a socket
  (the control: ``latency`` runs frames back to back, with warm caches). The timed span is one
  frame's work in the loop's thread; a garbage collection that starts in it is part of it
  (``gc_during_frames`` counts them and says what a full collection costs after the input's
  ``gc.freeze``); the WebSocket client's thread is not timed.
- ``malformed``: 10,000 malformed datagrams over loopback UDP, counted and dropped.

    .venv/bin/python benchmarks/leap.py --json [--quick] [--only latency latency_websocket ...]
    .venv/bin/python benchmarks/leap.py --json --only unseen --unseen DATA/users13-25
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED_PEOPLE = "leap_multimodal_users01-12"  # the folder under --data


def _shared_people(data: Path) -> tuple[Any, list[Any], dict[str, Any], list[Any]] | None:
    """configs/leap_train.yaml, the shared 12 people's recordings (with what was read) and the
    synthetic frames; None without the shared data."""
    from sparsectl.plugins.inputs.leap.training import (
        collect_recordings,
        load_train_config,
        synthetic_recordings,
    )

    folder = data / SHARED_PEOPLE
    if not folder.is_dir():
        return None
    cfg = load_train_config(REPO / "configs" / "leap_train.yaml")
    recs, info = collect_recordings([folder], cfg)
    assert cfg.synthetic is not None
    return cfg, recs, info, synthetic_recordings(cfg.synthetic, info["features"])


def people_out(data: Path, quick: bool, use_cache: bool) -> dict[str, Any]:
    from sparsectl.cache import Cache
    from sparsectl.plugins.inputs.leap.training import leave_people_out

    shared = _shared_people(data)
    if shared is None:
        return {"skipped": f"{data / SHARED_PEOPLE} not found"}
    cfg, recs, info, synth = shared
    people = sorted({r.person for r in recs})
    res = leave_people_out(
        recs,
        cfg,
        info["features"],
        synth,
        people[:2] if quick else None,
        cache=Cache("leap-folds", enabled=use_cache),
    )
    res["config"] = "configs/leap_train.yaml"
    res["shipped_decision"] = cfg.decision.model_dump()
    res["synthetic_frames"] = int(sum(len(r.X) for r in synth))
    return res


def seed_spread(data: Path, quick: bool, use_cache: bool, seeds: list[int]) -> dict[str, Any]:
    """Non-nested leave-people-out with the shipped rule, the network trained from each of
    ``seeds``: what of the figures is the initialisation's rather than the method's."""
    from sparsectl.cache import Cache
    from sparsectl.plugins.inputs.leap.training import leave_people_out

    shared = _shared_people(data)
    if shared is None:
        return {"skipped": f"{data / SHARED_PEOPLE} not found"}
    cfg, recs, info, synth = shared
    people = sorted({r.person for r in recs})
    by_seed: dict[str, Any] = {}
    for seed in seeds:
        res = leave_people_out(
            recs,
            cfg.model_copy(update={"seed": seed}),
            info["features"],
            synth,
            people[:2] if quick else None,
            nested=False,
            cache=Cache("leap-folds", enabled=use_cache),
        )["with_check"]
        by_seed[str(seed)] = {
            "debounced": {k: v["debounced"] for k, v in res["per_class"].items()},
            "fsm_transitions_from_reject_shapes": res["fsm_transitions_from_reject_shapes"],
            "fsm_transitions_by_person": res["fsm_transitions_by_person"],
        }
    classes = sorted({k for r in by_seed.values() for k in r["debounced"]})
    safe = [s for s, r in by_seed.items() if r["fsm_transitions_from_reject_shapes"] == 0]
    return {
        "folds": 2 if quick else len(people),
        "rule": cfg.decision.model_dump(),
        "by_seed": by_seed,
        "spread": {
            k: round(
                max(r["debounced"][k] for r in by_seed.values())
                - min(r["debounced"][k] for r in by_seed.values()),
                4,
            )
            for k in classes
        },
        "seeds_without_reject_transitions": safe,
        "every_seed_without_reject_transitions": len(safe) == len(by_seed),
    }


def unseen_people(paths: list[str], model: str | None) -> dict[str, Any]:
    """The shipped model (or ``model``) with its decision rule on labelled recordings of
    people it was not trained on (``leap-eval``'s figures)."""
    from sparsectl.plugins.inputs.leap.training import evaluate_on_recordings

    if not paths:
        return {"skipped": "no --unseen PATH: recordings of people the model was not trained on"}
    return evaluate_on_recordings(paths, None, model)


def synthetic_accuracy(segments: int, seed: int) -> dict[str, Any]:
    from sparsectl.plugins.inputs.leap.gesture_features import FEATURE_SETS, NO_HAND
    from sparsectl.plugins.inputs.leap.model_store import load_model
    from sparsectl.plugins.inputs.leap.plugin import LeapInput
    from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap

    model = load_model()
    featurize = FEATURE_SETS[model.features]
    gen = SyntheticLeap(SynthConfig(n_segments=segments), np.random.default_rng(seed))
    ok = n = 0
    for s in gen.samples():
        if s.frame is None or s.label in ("", NO_HAND):
            continue
        n += 1
        ok += int(model.predict(featurize(s.frame.hands[0]))[0] == s.label)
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


def _stream_120hz(seed: int, n: int) -> list[bytes]:
    from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap
    from sparsectl.plugins.inputs.leap.udp import encode_frame

    gen = SyntheticLeap(
        SynthConfig(rate_hz=120, n_segments=max(8, n // 150), drop_prob=0.0),
        np.random.default_rng(seed),
    )
    return [encode_frame(s.frame) for s in gen.samples() if s.frame is not None][:n]


def _chain(messages: Any) -> dict[str, Any]:
    """Time parse + filter + classify + debounce + FSM/mapping for each message (bytes or str)
    that ``messages`` yields (the time spent waiting for it is not counted).

    Also what the percentiles are made of: the garbage collector's runs during timed frames
    (a full collection of this process takes hundreds of ms, so one of them is the max), and
    the CPU time by the state the planner was in (mapping moves the arm every frame)."""
    import gc

    from sparsectl import GestureEvent, Tick
    from sparsectl.plugins.grasp.gestures.mapping import GestureMapping
    from sparsectl.plugins.inputs.leap.frame import parse_datagram
    from sparsectl.plugins.inputs.leap.plugin import LeapInput

    leap = LeapInput(rng=np.random.default_rng(0))
    leap.open()
    planner = GestureMapping().open()
    times, cpu, sizes, states = [], [], [], []
    collections: list[tuple[int, int, float]] = []  # (frame, generation, pause in s)
    started = [0.0]
    timing = [False]  # within a frame's timed span

    def on_gc(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            started[0] = time.perf_counter()
        elif timing[0]:
            collections.append((len(times), info["generation"], time.perf_counter() - started[0]))

    gc.callbacks.append(on_gc)
    try:
        for i, d in enumerate(messages):
            timing[0] = True
            c0 = time.thread_time()
            t0 = time.perf_counter()
            frame = parse_datagram(d)
            ev = leap.process(frame, frame.timestamp)
            events: list[Any] = [ev] if ev is not None else []
            events.append(GestureEvent(t=frame.timestamp, gesture=leap.current))
            planner.step(Tick(i, frame.timestamp, 1 / 120, events=events))
            times.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
            timing[0] = False
            sizes.append(len(d))
            states.append(planner.fsm.state)
    finally:
        gc.callbacks.remove(on_gc)
    # what a full collection would cost a frame now, with the input's gc.freeze in effect (the
    # objects alive at open are not walked), and how many objects the collector still tracks
    tracked, frozen = len(gc.get_objects()), gc.get_freeze_count()
    c0 = time.perf_counter()
    gc.collect()
    full_collection_ms = (time.perf_counter() - c0) * 1e3
    leap.close()
    ms = np.asarray(times[50:]) * 1e3  # skip warm-up
    cpu_ms = np.asarray(cpu[50:]) * 1e3
    state = np.asarray(states[50:])
    timed = [(g, pause) for f, g, pause in collections if f >= 50]
    # the frames a collection ran in (the collector runs in the thread that allocates, inside
    # the timed span, so these pauses are part of the percentiles above)
    gc_frames = sorted({f - 50 for f, _, _ in collections if f >= 50})
    without_gc = np.delete(cpu_ms, gc_frames)
    return {
        "frames": int(len(ms)),
        "rate_hz": 120,
        "bytes_per_frame": int(np.mean(sizes)),
        "p50_ms": round(float(np.percentile(ms, 50)), 4),
        "p99_ms": round(float(np.percentile(ms, 99)), 4),
        "max_ms": round(float(ms.max()), 4),
        "cpu_p50_ms": round(float(np.percentile(cpu_ms, 50)), 4),
        "cpu_p99_ms": round(float(np.percentile(cpu_ms, 99)), 4),
        "cpu_ms_by_planner_state": {
            str(k): {
                "frames": int((state == k).sum()),
                "p50": round(float(np.percentile(cpu_ms[state == k], 50)), 4),
                "p99": round(float(np.percentile(cpu_ms[state == k], 99)), 4),
            }
            for k in sorted(set(state.tolist()))
        },
        "gc_during_frames": {
            "collections_by_generation": {
                str(g): sum(1 for x, _ in timed if x == g) for g in range(3)
            },
            "longest_pause_ms": round(max((p for _, p in timed), default=0.0) * 1e3, 3),
            "frames_with_a_collection": len(gc_frames),
            "cpu_p99_ms_of_the_other_frames": round(float(np.percentile(without_gc, 99)), 4),
            "full_collection_after_run_ms": round(full_collection_ms, 3),
            "tracked_objects": tracked,
            "frozen_objects": frozen,
        },
        "note": "wall-clock percentiles include time the process was preempted; on a shared, "
        "overloaded machine compare cpu_* (thread CPU time) and the load average below",
        "chain": "parse_datagram + LeapInput.process (Kalman, features, MLP, debounce) + "
        "GestureMapping.step (FSM, pointing, mapping)",
    }


def latency(seed: int, n: int) -> dict[str, Any]:
    return _chain(_stream_120hz(seed, n))


def latency_paced(seed: int, n: int) -> dict[str, Any]:
    """The chain on the same datagrams handed over every 1/120 s, no socket: the control for
    ``latency_websocket``. Frames that arrive one at a time find caches cold on a busy machine
    (``latency`` runs them back to back), which costs more than the transport."""

    def paced() -> Any:
        for d in _stream_120hz(seed, n):
            time.sleep(1 / 120)
            yield d

    out = _chain(paced())
    out["transport"] = "none: datagrams handed over at 120 Hz in this process"
    return out


def latency_websocket(seed: int, n: int) -> dict[str, Any]:
    """The chain on the messages of a live 120 Hz ``sparsectl leap-serve`` on 127.0.0.1.

    The server is its own process, as the Leap service is: in this process its sending would
    hold the interpreter lock while the chain runs and be counted in the chain's time.
    """
    import subprocess
    import sys
    import tempfile

    from sparsectl.plugins.inputs.leap.ws import WebSocketReceiver

    data = _stream_120hz(seed, n)
    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "stream.jsonl"
        rec.write_bytes(b"".join(d + b"\n" for d in data))
        probe = socket.socket()
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
        probe.close()
        cmd = [sys.executable, "-m", "sparsectl", "leap-serve", str(rec), "--port", str(port)]
        server = subprocess.Popen(
            [*cmd, "--rate", "120", "--loop"], stdout=subprocess.PIPE, text=True
        )
        try:
            assert server.stdout is not None
            line = server.stdout.readline()  # "listening on ws://...": bound
            if "listening on" not in line:
                return {"failed": f"leap-serve did not start: {line!r}"}
            rx = WebSocketReceiver(f"ws://127.0.0.1:{port}/v6.json").open()
            try:
                if not rx.wait_connected(10.0):
                    return {"failed": f"no connection to port {port}: {rx.last_error}"}

                def received() -> Any:
                    got = 0
                    while got < n and rx.wait(2.0):
                        for msg in rx.drain():
                            got += 1
                            yield msg

                out = _chain(received())
            finally:
                rx.close()
        finally:
            server.terminate()
            server.wait(10)
    out["transport"] = "WebSocket from a `sparsectl leap-serve` process at 120 Hz, 127.0.0.1"
    return out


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


VARIANTS = ("without_check", "with_check")

PARTS = (
    "people",
    "seeds",
    "unseen",
    "synthetic",
    "filter",
    "latency",
    "latency_paced",
    "latency_websocket",
    "malformed",
    "real",
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    ap.add_argument("--quick", action="store_true", help="smaller runs (one real-data fold)")
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--no-cache",
        action="store_true",
        help="refit every leave-people-out model (else they are kept in the model cache, "
        "under their exact training data and settings)",
    )
    ap.add_argument(
        "--unseen",
        nargs="+",
        default=[],
        metavar="PATH",
        help="labelled recordings of people the model was not trained on (the first folder "
        "under each PATH is the person; the class map is the model's training config's)",
    )
    ap.add_argument("--model", help="the model for --unseen (default: the shipped one)")
    ap.add_argument(
        "--seeds",
        nargs="+",
        type=int,
        default=[0, 1, 2, 3, 4],
        metavar="SEED",
        help="the network's training seeds for the seeds part (default: 0 1 2 3 4)",
    )
    ap.add_argument(
        "--only",
        nargs="+",
        choices=PARTS,
        default=list(PARTS),
        help="run only these parts (default: all); the goals of the parts not run are left out",
    )
    args = ap.parse_args()
    n = 2000 if args.quick else 6000
    runs = {
        "people": lambda: people_out(Path(args.data), args.quick, not args.no_cache),
        "seeds": lambda: seed_spread(Path(args.data), args.quick, not args.no_cache, args.seeds),
        "unseen": lambda: unseen_people(args.unseen, args.model),
        "synthetic": lambda: synthetic_accuracy(40 if args.quick else 200, args.seed),
        "filter": lambda: filter_jitter(args.seed),
        "latency": lambda: latency(args.seed, n),
        "latency_paced": lambda: latency_paced(args.seed, n),
        "latency_websocket": lambda: latency_websocket(args.seed, n),
        "malformed": lambda: malformed(args.seed),
        "real": lambda: real_accuracy(Path(args.data), args.quick),
    }
    out: dict[str, Any] = {}
    t0 = time.perf_counter()
    from sparsectl.errors import UserError

    for part in PARTS:  # in this order whatever the command line's
        if part in args.only:
            try:
                out[part] = runs[part]()
            except UserError as exc:  # data given on the command line that cannot be read
                print(f"leap.py: error: {exc}", file=sys.stderr)
                raise SystemExit(2) from None
    goals: dict[str, bool] = {}
    from sparsectl.plugins.inputs.leap.training import issue_goals

    judged = {f"people_{{}}_{v}": out.get("people", {}).get(v) for v in VARIANTS}
    judged["unseen_{}"] = out.get("unseen")
    for pattern, figures in judged.items():
        if figures and "per_class" in figures:  # a part skipped (no data) is not judged
            goals.update({pattern.format(k): v for k, v in issue_goals(figures).items()})
    checks = {
        "websocket_p99_lt_1ms": ("latency_websocket", lambda r: r.get("p99_ms", 99) < 1.0),
        # the chain's own time, without the scheduler's preemption by other processes
        "websocket_cpu_p99_lt_1ms": (
            "latency_websocket",
            lambda r: r.get("cpu_p99_ms", 99) < 1.0,
        ),
        "synthetic_accuracy_ge_0.98": (
            "synthetic",
            lambda r: r["input_debounced_accuracy"] >= 0.98,
        ),
        "real_accuracy_ge_0.90": ("real", lambda r: r.get("accuracy_smoothed_debounced", 0) >= 0.9),
        "p99_lt_1ms": ("latency", lambda r: r["p99_ms"] < 1.0),
        "cpu_p99_lt_1ms": ("latency", lambda r: r["cpu_p99_ms"] < 1.0),
        "malformed_all_counted": ("malformed", lambda r: r["counted_malformed"] == 10_000),
        # the unseen figures are new users' only if none of them (by name or bytes) was trained on
        "unseen_not_in_training": ("unseen", lambda r: not r["people_trained_on"]),
        # not an issue goal: whether "no reject-caused transition" is the method's or a seed's
        "seeds_no_reject_transitions_every_seed": (
            "seeds",
            lambda r: r["every_seed_without_reject_transitions"],
        ),
    }
    out["goals"] = {
        **goals,
        **{
            name: check(out[part])
            for name, (part, check) in checks.items()
            if part in out and "skipped" not in out[part]  # no data: not judged ("failed" is)
        },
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
