"""Sweep engine (issue 19): start-up of the local Ray instance, overhead per run, and the
speed-up of two workers over one on independent one-core runs.

    .venv/bin/python benchmarks/sweep.py --json

- ``startup_s``: ``ray.init`` of the local instance the sweep starts (2 CPUs, loopback).
- ``trivial``: ``--trivial`` runs of a config without plugins (1 tick) on the warm instance
  (both workers have run a run before), with one worker and with two (the default here):
  ``overhead_per_run_ms_*`` is the sweep's wall time per run minus the run's own
  ``wall_time_s`` (divided by the workers): submitting, scheduling, the worker writing and
  returning metrics.json, the driver's bookkeeping. Goal: < 50 ms.
- ``one_core_runs``: the same ``--runs`` runs of configs/quickstart.yaml (PCA embedder, seeds
  0-7, no cache, no recording: each a fit and a PyBullet loop) three ways, ``--reps`` times in
  a rotating order (the machine's other work changes while it runs): on Ray one after another
  (``--workers 1``), on Ray two at once (``--workers 2``), and one after another in this
  process (the engine's serial path: ``sparsectl run`` of each, without process start-ups).
  The runs are one-core in all three: the BLAS/OpenMP pools are limited to one thread by the
  environment set before numpy or Ray load (this process's and, through it, the workers'), and
  each run reports its pools' sizes and its process's CPU time over its wall time. Ray's
  start-up is not timed, and every timed run runs on a warm process: each Ray worker and this
  process have run a short quickstart run first (imports, PyBullet's start-up, the first fit),
  and the workers' process ids are checked against the warm ones. All run at this process's
  priority (the sweep's local instance does not renice its workers: Ray's niceness 15 would
  give the Ray runs only the CPU the machine's other work leaves). Goal: two workers take
  <= 0.6x the time of one after another, the median over the repetitions, against the faster
  of the two serial ways. The load average (1 min) before and after each measurement is
  reported beside it, and the cores the runs got together (their processes' CPU time over the
  wall time): the machine's other work shares its two cores, and Linux with
  ``kernel.sched_autogroup_enabled = 1`` (this machine) shares the CPU between sessions before
  processes, so a second worker speeds a sweep up only as far as the other sessions leave a
  second core idle.

The results tables, summaries and plots are not timed (they are written once per sweep).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# One thread per BLAS/OpenMP pool, set before numpy (imported with sparsectl, in main) and Ray
# (whose workers inherit this environment) load: the serial runs must not use the second core
# through their libraries while the parallel ones are held to one (Ray sets OMP_NUM_THREADS=1
# only in its workers, and only when the environment has none).
ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
for _name in ONE_THREAD:
    os.environ[_name] = "1"

ROOT = Path(__file__).resolve().parents[1]

TRIVIAL = "loop: {rate_hz: 100, duration_s: 0.01}\nrecord: {rrd: false}\n"

MODES = ("serial_ray", "two_workers", "serial_in_process")
"""The three ways of running the same runs; each repetition starts one later."""


@dataclass(frozen=True)
class PoolsReported:
    """The sweep's own run (``sparsectl run``), plus the sizes of the thread pools (BLAS,
    OpenMP) loaded in the process once the run is over (one each, for a one-core run) and the
    process's niceness (the same in the three ways, or one way gets less of the CPU)."""

    def __call__(self, run: Any, run_dir: Path, use_cache: bool) -> dict[str, Any]:
        from threadpoolctl import threadpool_info

        from sparsectl.sweep.engine import pipeline_run

        pipeline_run(run, run_dir, use_cache)
        metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
        metrics["thread_pools"] = {
            f"{p['internal_api']}:{Path(p['filepath']).name}": p["num_threads"]
            for p in threadpool_info()
        }
        metrics["niceness"] = os.nice(0)
        return metrics


def _sweep(folder: Path, name: str, text: str) -> Any:
    from sparsectl.sweep import load_sweep

    path = folder / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")
    return load_sweep(path)


def _timed(
    sweep: Any, folder: Path, slots: int, use_cache: bool = True, runner: Any = None
) -> tuple[float, list]:
    """Wall time of the sweep's runs on Ray (``slots`` at once, or ``0``: one after another
    in this process) and their outcomes."""
    from sparsectl.sweep.engine import execute_runs, execute_serial

    t0 = time.perf_counter()
    if slots:
        outcomes, _ = execute_runs(
            sweep.runs,
            folder,
            slots=slots,
            resources={"num_cpus": 1},
            use_cache=use_cache,
            runner=runner,
        )
    else:
        outcomes, _ = execute_serial(sweep.runs, folder, use_cache=use_cache, runner=runner)
    wall = time.perf_counter() - t0
    bad = [o for o in outcomes if o.status != "ok"]
    if bad:
        raise SystemExit(f"{len(bad)} run(s) failed: {bad[0].metrics.get('error')}")
    return wall, outcomes


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def one_core_runs(work: Path, runs: int, reps: int) -> dict[str, Any]:
    """The speed-up measurement (see the module's docstring)."""
    heavy = (
        f"base: {ROOT / 'configs' / 'quickstart.yaml'}\n"
        "set: {record.rrd: false, embedder: {type: pca, to_pose_method: barycentric}}\n"
    )
    sweep = _sweep(work, "heavy", heavy + f"seeds: {runs}\n")
    # one short run per worker (two at once on the two CPUs), and one in this process: each
    # has imported PyBullet and the plugins and fitted once before anything is timed
    short = _sweep(work, "heavy-warm", heavy + "list: {loop.duration_s: [0.5, 0.6]}\n")
    runner = PoolsReported()
    _, warm = _timed(short, work / "heavy-warm", slots=2, use_cache=False, runner=runner)
    _timed(short, work / "heavy-warm-here", slots=0, use_cache=False, runner=runner)
    warm_workers = {o.worker for o in warm}
    slots = {"serial_ray": 1, "two_workers": 2, "serial_in_process": 0}
    measured: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    for rep in range(reps):
        for mode in MODES[rep % len(MODES) :] + MODES[: rep % len(MODES)]:
            before = _load()
            wall, outcomes = _timed(
                sweep, work / f"{mode}-{rep}", slots[mode], use_cache=False, runner=runner
            )
            pools = {n for o in outcomes for n in o.metrics["thread_pools"].values()}
            measured[mode].append(
                {
                    "wall_s": round(wall, 2),
                    "load_before": before,
                    "load_after": _load(),
                    "run_wall_s": [round(o.wall_s, 2) for o in outcomes],
                    # about 1 for a run on one core; less when it waited for a core
                    "run_cpu_per_wall": [round(o.cpu_s / o.wall_s, 2) for o in outcomes],
                    # the cores the runs got together: two workers can only be twice as fast
                    # when the scheduler gives this session twice the CPU
                    "cores_used": round(sum(o.cpu_s for o in outcomes) / wall, 2),
                    "threads_per_pool": sorted(pools),
                    "niceness": sorted({o.metrics["niceness"] for o in outcomes}),
                }
            )
            if slots[mode]:  # this process warmed itself; Ray's workers must be those warmed
                measured[mode][-1]["warm_workers_only"] = all(
                    o.worker in warm_workers for o in outcomes
                )
    median = {m: round(statistics.median(r["wall_s"] for r in measured[m]), 2) for m in MODES}
    two = median["two_workers"]
    per_rep = [
        round(p["wall_s"] / s["wall_s"], 3)
        for p, s in zip(measured["two_workers"], measured["serial_ray"], strict=True)
    ]
    return {
        "runs": runs,
        "reps": reps,
        "config": f"configs/quickstart.yaml, embedder pca, seeds 0-{runs - 1}, no cache, no rrd",
        "thread_env": {n: os.environ[n] for n in ONE_THREAD},
        "median_s": median,
        "ratio_vs_serial_ray": round(two / median["serial_ray"], 3),
        "ratio_vs_serial_in_process": round(two / median["serial_in_process"], 3),
        "ratio": round(two / min(median["serial_ray"], median["serial_in_process"]), 3),
        "ratio_vs_serial_ray_per_rep": per_rep,
        "order": [
            list(MODES[rep % len(MODES) :] + MODES[: rep % len(MODES)]) for rep in range(reps)
        ],
        "measured": measured,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON only")
    ap.add_argument("--trivial", type=int, default=40, help="trivial runs for the overhead")
    ap.add_argument("--runs", type=int, default=8, help="one-core runs for the speed-up")
    ap.add_argument("--reps", type=int, default=3, help="repetitions of the speed-up")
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
            out["one_core_runs"] = one_core_runs(work, args.runs, args.reps)
        finally:
            ray.shutdown()
    out["load_average_after"] = os.getloadavg()
    runs = out["one_core_runs"]
    out["goals"] = {
        "overhead_under_50ms_one_worker": out["trivial"]["overhead_per_run_ms_one_worker"] < 50,
        "overhead_under_50ms_two_workers": out["trivial"]["overhead_per_run_ms_two_workers"] < 50,
        "two_workers_at_most_0.6x_serial": runs["ratio"] <= 0.6,
        "runs_on_one_thread_per_pool": all(
            r["threads_per_pool"] == [1] for m in MODES for r in runs["measured"][m]
        ),
        "runs_at_one_priority": len(
            {n for m in MODES for r in runs["measured"][m] for n in r["niceness"]}
        )
        == 1,
        "timed_ray_runs_on_warm_workers": all(
            r["warm_workers_only"] for m in MODES for r in runs["measured"][m] if m != MODES[2]
        ),
    }
    print(json.dumps(out, indent=None if args.json else 1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
