"""Two runs of a shipped config with one seed give the same numbers.

The first run fits and trains (into an empty cache), the second loads what the first cached,
so this also checks that a cached model behaves like a fresh one. Only what measures the wall
clock (latencies, solve and fit times, ticks per second), the port the OS picked, where the
model came from, and free-text summaries (which quote those timings) are left out.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from sparsectl.cli import main

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

MEASURED = re.compile(
    r"(latency_ms|_ms(_|\.|$)|_us$|wall|ticks_per_s|fit_s|solve_s|\.port$|^fit\.cached$"
    r"|^fit\.path$|^input\.model$|^summary\.)"
)


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: json.dumps(d, sort_keys=True) if isinstance(d, list) else d}


@pytest.mark.parametrize(
    "config",
    [
        # (the kit drives every planner and perception plugin twice on its own; these add the
        # models a run trains and caches, and the planners' real contacts)
        "semg_hand.yaml",  # posture planner, sEMG decoder trained then cached
        "bionic_arm_grasp.yaml",  # hybrid motion/force on the robot's measured contacts
        "leap_aubo_mapping.yaml",  # gesture mapping, leap over UDP, gesture MLP then cached
        "leap_aubo_pick_place.yaml",  # gesture pick-and-place, PRM, RGB-D, object pose
    ],
)
def test_a_shipped_config_gives_the_same_numbers_twice(config, tmp_path, monkeypatch):
    monkeypatch.setenv("SPARSECTL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("SPARSECTL_PROGRESS", "0")
    runs = []
    for i in range(2):
        out = tmp_path / f"run{i}"
        args = ["run", str(CONFIGS / config), "--out", str(out), "--no-record"]
        assert main([*args, "--duration", "0.6"]) == 0
        runs.append(_flat(json.loads((out / "metrics.json").read_text())))
    a, b = ({k: v for k, v in r.items() if not MEASURED.search(k)} for r in runs)
    differ = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    assert not differ, f"{config}: {[(k, a.get(k), b.get(k)) for k in differ[:5]]}"
    assert len(a) > 20  # the comparison is not vacuous
