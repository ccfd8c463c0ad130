"""The conformance kit on every built-in plugin, because the registry lists it.

No file names the classes: a new entry point of the `sparsectl` distribution is checked by the
next test run. A plugin whose default config cannot build here (a loader needs a file) gets
its config in CONFIGS, a planner the robot it is written for in CONTEXTS; a check that cannot
apply here is declared in EXPECTED with the reason.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from sparsectl.registry import GROUPS, registry
from sparsectl.testing import PluginCase, parametrize_with_checks

# parametrize_with_checks needs the files at collection time, before fixtures exist
_FILES = Path(tempfile.mkdtemp(prefix="sparsectl-conformance-"))
atexit.register(shutil.rmtree, _FILES, ignore_errors=True)


def _dataset_files() -> dict[str, str]:
    """One small recording in each file format the loaders read."""
    from sparsectl.plugins.datasets import readers
    from sparsectl.plugins.datasets.synthetic import SyntheticHand

    data = SyntheticHand(
        {"motions": ["idle", "tap-index"], "keep_every": 4}, rng=np.random.default_rng(5)
    ).markers()
    paths = {k: str(_FILES / f"small.{k}") for k in ("c3d", "tsv", "npz", "csv")}
    readers.write_c3d(data, paths["c3d"])
    readers.write_qualisys_tsv(data, paths["tsv"])
    readers.write_npz(data, paths["npz"])
    head = ["time"] + [f"{n}.{a}" for n in data.names for a in "xyz"]
    rows = [",".join(head)] + [
        ",".join([f"{t:.6f}"] + ["" if np.isnan(v) else f"{v:.6f}" for v in p.ravel()])
        for t, p in zip(data.times, data.positions, strict=True)
    ]
    Path(paths["csv"]).write_text("\n".join(rows) + "\n")
    return paths


FILES = _dataset_files()


def test_the_small_files_agree_across_formats() -> None:
    from sparsectl.plugins.datasets import readers

    a = readers.read_c3d(FILES["c3d"])
    b = readers.read_qualisys_tsv(FILES["tsv"])
    c = readers.read_npz(FILES["npz"])
    for other in (b, c):
        assert other.names == a.names
        np.testing.assert_array_equal(other.labels, a.labels)  # C3D/TSV events, npz array
        np.testing.assert_array_equal(other.valid, a.valid)
        np.testing.assert_allclose(other.positions, a.positions, atol=1e-6, equal_nan=True)


CONFIGS: dict[str, list[dict[str, Any]]] = {
    # the first config is the plugin's case; more give it further cases
    "synthetic-hand": [
        {},
        {"preset": "jenkins2008", "motions": ["power"], "feature": "windowed"},
    ],
    "c3d": [{"path": FILES["c3d"]}],
    "qualisys-tsv": [{"path": FILES["tsv"], "dropout": "interpolate"}],
    "npz": [{"path": FILES["npz"], "feature": "central-moments", "moment_order": 6}],
    "csv": [{"path": FILES["csv"], "time_column": "time", "dropout": "drop-frames"}],
    # a short synthetic session: the checks open the input (and train its decoder) many times
    "semg": [{"source": {"kind": "synthetic", "repetitions": 2, "hold_s": 2.0, "rest_s": 1.0}}],
    # a goal beyond the straight line's reach around the scene's objects: planned, then driven
    "prm": [{"goal": [0.3, 0.3, 0.84], "obstacles": "scene"}],
}


def _robot(name: str, **config: Any) -> Any:
    from sparsectl import build

    return build("robots", {"type": name, **config}, rng=np.random.default_rng(0))


def _hand_space() -> dict[str, Any]:
    from sparsectl import build

    ds = build("datasets", {"type": "synthetic-hand"}, rng=np.random.default_rng(7))
    with ds:
        data = ds.load()
    emb = build("embedders", {"type": "pca"})
    emb.fit_sequence(data)
    return {"data": data, "embedder": emb}


_SPACE: dict[str, Any] = {}


def _space(key: str) -> Any:
    if not _SPACE:  # fitted once per session: the checks only read it
        _SPACE.update(_hand_space())
    return _SPACE[key]


QUICKSTART_SCENE = {
    "objects": [
        {"name": "water_bottle", "position": [0.3, -0.15]},
        {"name": "eraser", "position": [0.3, 0.15], "yaw": 1.5707963, "stand": "side"},
    ]
}

CONTEXTS: dict[str, dict[str, Any]] = {
    # what the driving checks hand a planner: the robot it is written for (and its inputs)
    "subspace": {
        "robot": lambda: _robot("dlr-hit-hand", scene=QUICKSTART_SCENE),
        "embedder": lambda: _space("embedder"),
        "data": lambda: _space("data"),
    },
    "posture": {"robot": lambda: _robot("dlr-hit-hand")},
    "motion-qp": {"robot": lambda: _robot("bionic-arm")},
    "hybrid-motion-force": {"robot": lambda: _robot("bionic-arm")},
    "gesture-mapping": {"robot": lambda: _robot("aubo-i5")},
    "gesture-pick-place": {"robot": lambda: _robot("aubo-i5")},
    "prm": {"robot": lambda: _robot("aubo-i5")},
}

EXPECTED: dict[str, dict[str, str]] = {
    "mouse": {"check_input_same_seed_same_events": "a Tk window: needs a display"},
    "replay": {"check_input_same_seed_same_events": "needs a recording file"},
    "gesture-pick-place": {
        "check_planner_same_seed_same_commands": "acts only after a pointing gesture at a "
        "perceived object; tests/framework/test_same_seed_runs.py runs its shipped config "
        "(Leap, RGB-D, PRM) twice with one seed"
    },
}


def builtin_infos() -> list[Any]:
    return sorted(
        (i for g in GROUPS.values() for i in registry.discover(g) if i.distribution == "sparsectl"),
        key=lambda i: (i.group, i.name),
    )


def builtin_cases() -> list[PluginCase]:
    cases = []
    for info in builtin_infos():
        if not info.ok:  # test_builtin_plugins reports it with the error
            continue
        for config in CONFIGS.get(info.name, [{}]):
            cases.append(PluginCase(info.cls, config, CONTEXTS.get(info.name, {})))
    return cases


def test_every_builtin_plugin_has_a_case():
    names = {c.name for c in builtin_cases()}
    assert names == {i.name for i in builtin_infos()}
    assert not (set(CONFIGS) | set(EXPECTED) | set(CONTEXTS)) - names  # no stale entries


@parametrize_with_checks(
    builtin_cases(), expected_failed_checks=lambda cls: EXPECTED.get(cls.name(), {})
)
def test_conformance(plugin, check):
    check(plugin)
