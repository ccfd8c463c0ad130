"""Framework overhead of the control loop with trivial plugins (goal: >= 20,000 ticks/s), and
the real-time factor of a real config (``--quickstart``: issue 6's "headless, the quickstart loop
runs at least 10x real time").

Default mode: the plugins do nothing (an input with no events, a planner with no command, a
robot whose step is empty), so the figure is the pipeline's own cost per tick: polling, the
Tick, latency bookkeeping, done() checks. Prints JSON with the median over ``--repeats`` runs,
without and with the Rerun recording (which logs one scalar per tick).

``--quickstart``: runs ``--config`` (default ``configs/quickstart.yaml``) ``--repeats`` times with
the recording as configured and with ``record.rrd=false``, alternating, and prints per variant
the real-time factor ``sim_time_s / loop_wall_s`` of metrics.json (best and median: the best
is the least disturbed by other processes on a shared machine), the process CPU time of the
loop (all threads, so Rerun's own are counted), the per-stage latency p99 (ms), the planner's
event -> joint targets p99 and the task outcomes. ``--set`` overrides go to both variants
(e.g. ``--set robot.time_step=0.0083333333``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np

from sparsectl import GraspPlanner, InputDevice, PluginConfig, Robot
from sparsectl.config import validate
from sparsectl.pipeline import execute
from sparsectl.testing.doubles import doubles_registry
from sparsectl.types import CursorEvent, RobotState


class IdleInput(InputDevice[Any]):
    produces = (CursorEvent,)

    class Config(PluginConfig):
        type: Literal["idle-input"] = "idle-input"

    def poll(self, t: float) -> tuple[()]:
        return ()


class IdlePlanner(GraspPlanner[Any]):
    consumes = (CursorEvent,)

    class Config(PluginConfig):
        type: Literal["idle-planner"] = "idle-planner"

    def step(self, tick: Any) -> None:
        return None


class IdleRobot(Robot[Any]):
    class Config(PluginConfig):
        type: Literal["idle-robot"] = "idle-robot"

    _state = RobotState(t=0.0, q=np.zeros(1), qd=np.zeros(1))

    def state(self) -> RobotState:
        return self._state

    def step(self, dt: float) -> None:
        pass


def ticks_per_s(ticks: int, record: bool, registry: Any, out: Path) -> float:
    run = validate(
        {
            "loop": {"rate_hz": 1000, "duration_s": ticks / 1000},
            "record": {"rrd": record},
            "input": {"type": "idle-input"},
            "grasp": {"type": "idle-planner"},
            "robot": {"type": "idle-robot"},
        },
        registry=registry,
    )
    result = execute(run, out if record else None, registry=registry)
    assert result.status == "ok" and result.metrics["ticks"] == ticks, result.metrics
    return float(result.metrics["ticks_per_s"])


def quickstart(config: Path, repeats: int, overrides: list[str]) -> dict[str, Any]:
    """Real-time factor of a config with and without its recording (see the module doc)."""
    from sparsectl import pipeline
    from sparsectl.config import load

    cpu: dict[str, float] = {}
    loop = pipeline.Pipeline.loop

    def timed_loop(self: Any, *a: Any, **k: Any) -> Any:
        start = time.process_time()
        try:
            return loop(self, *a, **k)
        finally:
            cpu["loop"] = time.process_time() - start

    variants: dict[str, list[dict[str, Any]]] = {"recorded": [], "no_record": []}
    pipeline.Pipeline.loop = timed_loop
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(repeats):
                for name, extra in (("recorded", []), ("no_record", ["record.rrd=false"])):
                    run = load(config, [*overrides, *extra])
                    result = pipeline.execute(run, Path(tmp) / f"{name}-{k}")
                    m = result.metrics
                    tasks = m.get("grasp", {}).get("tasks") or []
                    variants[name].append(
                        {
                            "status": result.status,
                            "rtf": m["sim_time_s"] / m["loop_wall_s"],
                            "loop_wall_s": m["loop_wall_s"],
                            "loop_cpu_s": cpu["loop"],
                            "p99_ms": {st: v["p99"] for st, v in m["latency_ms"].items()},
                            "event_to_targets_p99_ms": m.get("grasp", {})
                            .get("event_to_targets_ms", {})
                            .get("p99"),
                            "success": [t.get("success") for t in tasks],
                        }
                    )
    finally:
        pipeline.Pipeline.loop = loop
    out: dict[str, Any] = {
        "benchmark": "quickstart_real_time",
        "config": str(config),
        "overrides": overrides,
        "repeats": repeats,
        "goal_rtf": 10.0,
    }
    for name, rows in variants.items():
        best = max(rows, key=lambda r: r["rtf"])
        out[name] = {
            "rtf_best": round(best["rtf"], 2),
            "rtf_median": round(statistics.median(r["rtf"] for r in rows), 2),
            "loop_wall_s": [round(r["loop_wall_s"], 3) for r in rows],
            "loop_cpu_s_best": round(min(r["loop_cpu_s"] for r in rows), 3),
            "p99_ms_of_best": best["p99_ms"],
            "event_to_targets_p99_ms_of_best": best["event_to_targets_p99_ms"],
            "success": [r["success"] for r in rows],
            "status": sorted({r["status"] for r in rows}),
        }
    out["ok"] = out["recorded"]["rtf_best"] >= 10.0
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ticks", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quickstart", action="store_true", help="Real-time factor of --config.")
    ap.add_argument("--config", type=Path, default=Path("configs/quickstart.yaml"))
    ap.add_argument("--set", action="append", default=[], help="Config override key=value.")
    args = ap.parse_args()
    if args.quickstart:
        print(json.dumps(quickstart(args.config, args.repeats, args.set), indent=2))
        return 0
    registry = doubles_registry(IdleInput, IdlePlanner, IdleRobot)
    with tempfile.TemporaryDirectory() as tmp:
        bare = [ticks_per_s(args.ticks, False, registry, Path(tmp)) for _ in range(args.repeats)]
        recorded = [
            ticks_per_s(args.ticks, True, registry, Path(tmp) / f"r{i}")
            for i in range(args.repeats)
        ]
    median = statistics.median(bare)
    print(
        json.dumps(
            {
                "benchmark": "loop_overhead",
                "ticks": args.ticks,
                "repeats": args.repeats,
                "ticks_per_s_median": round(median),
                "ticks_per_s_all": [round(x) for x in bare],
                "recorded_ticks_per_s_median": round(statistics.median(recorded)),
                "goal_ticks_per_s": 20_000,
                "ok": median >= 20_000,
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
