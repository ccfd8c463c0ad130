"""sEMG decoder speed (issue 7): per-increment latency, offline throughput, decision delay.

    .venv/bin/python benchmarks/semg.py --json

Trains each classifier on a seeded synthetic 8-channel recording at 1 kHz (64 ms windows, 16 ms
increments, seed 003), then measures on a held-out synthetic session:

- ``increment_ms``: feature extraction + classification + voting for one increment through
  :class:`OnlineDecoder.push` (16 new samples x 8 channels), p50 / p99 / max over all increments;
- ``offline_windows_per_s``: features + classification of every held-out window in one batch;
- ``decision_delay_s``: from each cue change to the first post-processed decision equal to it
  (includes the muscles' simulated onset delay, 50-230 ms, and rise, 80 ms);
- ``decoder_delay_s``: the same on a session whose muscles switch at the cue: the recogniser's
  own delay (window filling + vote + compute), what seed 003's 300 ms budget is about.
Goals: p99 < 1 ms, >= 10,000 windows/s, delay within 300 ms.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from sparsectl.plugins.inputs.semg.decoder import DecoderConfig, EmgDecoder
from sparsectl.plugins.inputs.semg.evaluation import decision_delays, offline_throughput, stream
from sparsectl.plugins.inputs.semg.online import OnlineDecoder
from sparsectl.plugins.inputs.semg.sources import SyntheticSourceConfig, synthesize


def run(classifier: str, n_channels: int, seed: int) -> dict[str, object]:
    train = synthesize(
        SyntheticSourceConfig(n_channels=n_channels, repetitions=3), np.random.default_rng(seed)
    )
    test = synthesize(
        SyntheticSourceConfig(n_channels=n_channels, repetitions=2),
        np.random.default_rng(seed + 1),
    )
    cfg = DecoderConfig(classifier=classifier)
    t0 = time.perf_counter()
    dec = EmgDecoder(cfg).fit(train, rng=np.random.default_rng(seed))
    fit_s = time.perf_counter() - t0
    # per increment, as the live plugin calls it: push one increment of new samples
    online = OnlineDecoder(dec)
    step = online.step
    lat = []
    cpu = []
    x = test.data
    for start in range(0, x.shape[0] - step, step):
        s, c = time.perf_counter(), time.thread_time()
        online.push(x[start : start + step], (start + step - 1) / test.fs)
        lat.append(time.perf_counter() - s)
        cpu.append(time.thread_time() - c)
    lat_ms = np.asarray(lat[10:]) * 1e3  # the first pushes only fill the window
    cpu_ms = np.asarray(cpu[10:]) * 1e3
    n_windows, best, best_cpu = offline_throughput(dec, test)
    t, decided, _raw, truth, _c = stream(dec, test)
    delays = decision_delays(t, decided, t, list(truth))
    # the recogniser's own delay: muscles that switch at the cue (no onset delay, 5 ms rise)
    abrupt = synthesize(
        SyntheticSourceConfig(
            n_channels=n_channels, repetitions=2, onset_delay_s=(0.0, 0.0), rise_s=0.005
        ),
        np.random.default_rng(seed + 2),
    )
    ta, da, _r, tra, _c = stream(dec, abrupt)
    own = decision_delays(ta, da, ta, list(tra))
    return {
        "classifier": classifier,
        "n_channels": n_channels,
        "fit_s": round(fit_s, 3),
        "train_info": {
            k: v
            for k, v in dec.train_info_.items()
            if k in ("windows", "n_components", "n_rejected", "n_support_rows", "n_support")
        },
        "increment_ms": {
            "p50": float(np.percentile(lat_ms, 50)),
            "p99": float(np.percentile(lat_ms, 99)),
            "max": float(lat_ms.max()),
            "n": int(lat_ms.size),
        },
        # CPU time of this thread: what the increment costs without other processes' preemption
        "increment_cpu_ms": {
            "p50": float(np.percentile(cpu_ms, 50)),
            "p99": float(np.percentile(cpu_ms, 99)),
            "max": float(cpu_ms.max()),
        },
        "offline_windows_per_s": float(n_windows / best),
        "offline_windows_per_cpu_s": float(n_windows / max(best_cpu, 1e-9)),
        "decision_delay_s": {
            "mean": float(np.mean(delays)),
            "p50": float(np.median(delays)),
            "max": float(np.max(delays)),
            "n": len(delays),
        },
        "decoder_delay_s": {
            "mean": float(np.mean(own)),
            "p50": float(np.median(own)),
            "max": float(np.max(own)),
            "n": len(own),
        },
        "goals": {
            "increment_p99_under_1ms": bool(np.percentile(lat_ms, 99) < 1.0),
            "increment_cpu_p99_under_1ms": bool(np.percentile(cpu_ms, 99) < 1.0),
            "throughput_10k": bool(n_windows / best >= 10_000),
            "throughput_10k_cpu": bool(n_windows / max(best_cpu, 1e-9) >= 10_000),
            "delay_mean_within_300ms": bool(np.mean(delays) <= 0.3),
            "decoder_delay_max_within_300ms": bool(np.max(own) <= 0.3),
        },
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print JSON only")
    p.add_argument("--channels", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--classifiers", default="adaboost-svm,svm,lda")
    args = p.parse_args()
    results = [run(c, args.channels, args.seed) for c in args.classifiers.split(",")]
    import os

    out = {"benchmark": "semg", "load_average": os.getloadavg(), "results": results}
    print(json.dumps(out, indent=None if args.json else 1))


if __name__ == "__main__":
    main()
