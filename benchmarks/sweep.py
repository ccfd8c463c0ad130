"""Sweep engine (issue 19): start-up of the local Ray instance, overhead per run, and the
speed-up of two workers over one on independent one-core runs.

    .venv/bin/python benchmarks/sweep.py --json

- ``startup_s``: ``ray.init`` of the local instance the sweep starts (2 CPUs, loopback).
- ``trivial``: ``--trivial`` runs of a config without plugins (1 tick) on the warm instance
  (both workers have run a run before), with one worker and with two (the default here):
  ``overhead_per_run_ms_*`` is the sweep's wall time per run minus the run's own
  ``wall_time_s`` (divided by the workers): submitting, scheduling, the worker writing and
  returning metrics.json, the driver's bookkeeping. Goal: < 50 ms.
- ``one_core_runs``: the same 8 runs of configs/quickstart.yaml (PCA embedder, seeds 0-7, no
  cache, no recording: each a fit and a PyBullet loop on one core) one after another (one
  worker) and with two workers, on the same warm instance: both workers have run a short
  quickstart run before (imports, PyBullet's start-up and the first fit are not timed). Goal:
  ratio <= 0.6. The load average (1 min) before and after is reported beside it: the
  machine's other work shares its two cores.

The results tables, summaries and plots are not timed (they are written once per sweep).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

TRIVIAL = "loop: {rate_hz: 100, duration_s: 0.01}\nrecord: {rrd: false}\n"


def _sweep(folder: Path, name: str, text: str) -> Any:
    from sparsectl.sweep import load_sweep

    path = folder / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")
    return load_sweep(path)


def _timed(sweep: Any, folder: Path, slots: int, use_cache: bool = True) -> tuple[float, list]:
    from sparsectl.sweep.engine import execute_runs

    t0 = time.perf_counter()
    outcomes, _ = execute_runs(
        sweep.runs, folder, slots=slots, resources={"num_cpus": 1}, use_cache=use_cache
    )
    wall = time.perf_counter() - t0
    bad = [o for o in outcomes if o.status != "ok"]
    if bad:
        raise SystemExit(f"{len(bad)} run(s) failed: {bad[0].metrics.get('error')}")
    return wall, outcomes


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON only")
    ap.add_argument("--trivial", type=int, default=40, help="trivial runs for the overhead")
    ap.add_argument("--runs", type=int, default=8, help="one-core runs for the speed-up")
    args = ap.parse_args()
    os.environ.setdefault("SPARSECTL_PROGRESS", "0")
    from sparsectl.sweep.engine import start_local

    out: dict[str, Any] = {"benchmark": "sweep", "load_average_before": os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix="sparsectl-sweep-bench-") as tmp:
        work = Path(tmp)
        (work / "trivial.yaml").write_text(TRIVIAL, encoding="utf-8")
        t0 = time.perf_counter()
        start_local(2)
        out["startup_s"] = round(time.perf_counter() - t0, 3)
        import ray

        out["ray"] = ray.__version__
        try:
            warm = _sweep(work, "warm", "base: trivial.yaml\nseeds: 4\n")
            _timed(warm, work / "warm", slots=2)
            trivial = _sweep(work, "overhead", f"base: trivial.yaml\nseeds: {args.trivial}\n")
            wall, outcomes = _timed(trivial, work / "overhead", slots=1)
            own = sum(o.metrics["wall_time_s"] for o in outcomes) / len(outcomes)
            wall2, _ = _timed(trivial, work / "overhead-two-workers", slots=2)
            out["trivial"] = {
                "runs": len(outcomes),
                "sweep_wall_s_one_worker": round(wall, 3),
                "run_wall_ms_mean": round(own * 1e3, 3),
                "overhead_per_run_ms_one_worker": round((wall / len(outcomes) - own) * 1e3, 2),
                "sweep_wall_s_two_workers": round(wall2, 3),
                # the default on this machine: two runs at once, so the work is own / 2 per run
                "overhead_per_run_ms_two_workers": round(
                    (wall2 / len(outcomes) - own / 2) * 1e3, 2
                ),
            }
            heavy = (
                f"base: {ROOT / 'configs' / 'quickstart.yaml'}\n"
                "set: {record.rrd: false, embedder: {type: pca, to_pose_method: barycentric}}\n"
            )
            sweep = _sweep(work, "heavy", heavy + f"seeds: {args.runs}\n")
            # one short run per worker (two at once on the two CPUs): each worker has imported
            # PyBullet and the plugins and fitted once before anything is timed
            short = _sweep(work, "heavy-warm", heavy + "list: {loop.duration_s: [0.5, 0.6]}\n")
            _timed(short, work / "heavy-warm", slots=2, use_cache=False)
            serial, one = _timed(sweep, work / "serial", slots=1, use_cache=False)
            parallel, _ = _timed(sweep, work / "parallel", slots=2, use_cache=False)
            out["one_core_runs"] = {
                "runs": len(one),
                "config": "configs/quickstart.yaml, embedder pca, seeds 0-7, no cache, no rrd",
                "run_wall_s": [round(o.metrics["wall_time_s"], 2) for o in one],
                "serial_s": round(serial, 2),
                "two_workers_s": round(parallel, 2),
                "ratio": round(parallel / serial, 3),
            }
        finally:
            ray.shutdown()
    out["load_average_after"] = os.getloadavg()
    out["goals"] = {
        "overhead_under_50ms_one_worker": out["trivial"]["overhead_per_run_ms_one_worker"] < 50,
        "overhead_under_50ms_two_workers": out["trivial"]["overhead_per_run_ms_two_workers"] < 50,
        "two_workers_at_most_0.6x_serial": out["one_core_runs"]["ratio"] <= 0.6,
    }
    print(json.dumps(out, indent=None if args.json else 1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
