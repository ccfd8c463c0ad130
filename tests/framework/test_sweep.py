"""Sweeps: the file format and its validation (no Ray), then small sweeps on a real local Ray
instance with two workers: a failing run among them, a resumed sweep, and Ctrl-C."""

from __future__ import annotations

import csv
import json
import os
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from sparsectl import cli
from sparsectl.config import ConfigError, load
from sparsectl.registry import registry
from sparsectl.sweep import load_sweep, run_id, run_sweep
from sparsectl.testing.doubles import DOUBLES
from sparsectl.testing.pytest_plugin import write_distribution

BASE = """\
name: tiny
loop: {rate_hz: 100, duration_s: 0.2}
record: {rrd: false}
dataset: {type: curve-dataset, frames: 60}
embedder: {type: pca-2d}
input: {type: sweep-cursor}
robot: {type: point-robot}
grasp: {type: cursor-to-joints}
"""

SWEEP = """\
base: base.yaml
grid:
  input.noise: [0.0, 0.05]
  input.fail_at_tick: {never: null, tick3: 3}
seeds: 2
metrics: [ticks, "robot.*", fit.fit_s]
"""


@pytest.fixture(scope="module")
def doubles_site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The doubles installed as a distribution, seen by this process and (through PYTHONPATH,
    set before Ray starts) by the Ray workers."""
    site = tmp_path_factory.mktemp("site")
    eps: dict[str, dict[str, str]] = {}
    for cls in DOUBLES:
        eps.setdefault(cls.group, {})[cls.name()] = f"{cls.__module__}:{cls.__qualname__}"
    write_distribution(site, "sparsectl-sweep-doubles", "9.9", entry_points=eps)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(
            "PYTHONPATH", os.pathsep.join(p for p in (str(site), os.environ.get("PYTHONPATH")) if p)
        )
        mp.setenv("SPARSECTL_PROGRESS", "0")
        mp.syspath_prepend(str(site))
        registry.refresh()
        yield site
    registry.refresh()


@pytest.fixture(scope="module")
def ray_instance(doubles_site: Path) -> Iterator[None]:
    """One local Ray instance (two CPUs, loopback) for the module's sweeps."""
    from sparsectl.sweep.engine import start_local

    start_local(2)
    import ray

    yield
    ray.shutdown()


def _files(folder: Path, sweep: str = SWEEP) -> Path:
    (folder / "base.yaml").write_text(BASE, encoding="utf-8")
    path = folder / "tiny.yaml"
    path.write_text(sweep, encoding="utf-8")
    return path


# --------------------------------------------------------------------------- format, no Ray


def test_runs_are_validated_configs_named_by_content(doubles_site: Path, tmp_path: Path) -> None:
    sweep = load_sweep(_files(tmp_path))
    assert len(sweep.runs) == 8 and sweep.points == 4
    assert sweep.axes == {"input.noise": "grid", "input.fail_at_tick": "grid"}
    one = sweep.runs[2]
    assert one.labels() == {"input.noise": 0.0, "input.fail_at_tick": "tick3"}
    assert one.config.input.fail_at_tick == 3 and one.seed == 0
    # the run is `sparsectl run base.yaml --set ...`: the same config, the same id
    again = load(tmp_path / "base.yaml", list(one.overrides))
    assert again == one.config and run_id(again) == one.run_id
    assert len({r.run_id for r in sweep.runs}) == 8


def test_list_random_and_whole_sections(doubles_site: Path, tmp_path: Path) -> None:
    text = """\
base: base.yaml
list:
  robot: {three: {type: point-robot, n_joints: 3}, five: {type: point-robot, n_joints: 5}}
  loop.rate_hz: [50, 100]
random:
  n: 3
  seed: 7
  axes:
    input.noise: {uniform: [0.0, 0.1]}
    robot.tau: {log_uniform: [0.01, 0.1]}
    input.hz: {integer: [1, 3]}
"""
    a = load_sweep(_files(tmp_path, text))
    b = load_sweep(_files(tmp_path, text))
    assert [r.run_id for r in a.runs] == [r.run_id for r in b.runs]  # seeded draws
    assert len(a.runs) == 6
    assert {r.config.robot.n_joints for r in a.runs} == {3, 5}
    # a whole section first, then the key inside it (robot.tau is applied after robot)
    assert all(0.01 <= r.config.robot.tau <= 0.1 for r in a.runs)
    assert a.numeric_axes() == ["loop.rate_hz", "input.noise", "robot.tau", "input.hz"]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "base: base.yaml\ngrid:\n  robot.n_joints: [3,\n    0]\n",
            "tiny.yaml:4 grid.robot.n_joints: value 0: robot.n_joints: Input should be greater "
            "than or equal to 1 (got 0)",
        ),
        (
            "base: base.yaml\ngrid:\n  input.type: [sweep-cursor, moose]\n",
            "tiny.yaml:3 grid.input.type: value 'moose': input.type: 'moose' is not a known input",
        ),
        (
            "base: base.yaml\nlist:\n  input.noise: [0, 1]\n  robot.tau: [0.1]\n",
            "tiny.yaml:4 list.robot.tau: has 1 values but list axis 'input.noise' has 2",
        ),
        (
            "base: base.yaml\nseed: 3\n",
            "tiny.yaml:2 seed: unknown key 'seed'; did you mean 'seeds'?",
        ),
        ("base: base.yaml\ngrid:\n  seed: [1, 2]\n", "tiny.yaml:3 grid.seed: cannot be swept"),
        ("base: nothere.yaml\n", "tiny.yaml:1 base: run config 'nothere.yaml' not found"),
    ],
)
def test_problems_are_one_line_at_the_axis_value(
    doubles_site: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    text: str,
    expected: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    path = _files(tmp_path, text)
    with pytest.raises(ConfigError):
        load_sweep(path)
    monkeypatch.chdir(tmp_path)  # file names are shown relative to the working folder
    assert cli.main(["sweep", str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(expected), err


def test_dry_run_prints_the_runs(
    doubles_site: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _files(tmp_path)
    assert cli.main(["sweep", str(path), "--dry-run", "-v", "--out", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == "8 runs: 4 points x 2 seed(s); 1 CPU each"
    assert "input.noise=0.05, input.fail_at_tick=tick3, seed=1" in out[-3]
    assert "--set input.fail_at_tick=3 --set seed=1" in out[-2]
    assert not (tmp_path / "s").exists()  # nothing ran, nothing written


# --------------------------------------------------------------------------- on Ray


def _table(folder: Path, name: str = "results.csv") -> list[dict[str, str]]:
    with open(folder / name, encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_sweep_runs_on_ray_fails_one_point_and_resumes(
    ray_instance: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _files(tmp_path)
    out_root = tmp_path / "sweeps"
    assert cli.main(["sweep", str(path), "--out", str(out_root)]) == 1  # a point fails
    printed = capsys.readouterr().out
    (folder,) = (out_root / "tiny").iterdir()
    rows = _table(folder)
    assert len(rows) == 8
    status = {(r["input.fail_at_tick"], r["seed"]): r["status"] for r in rows}
    assert set(status.values()) == {"ok", "error"}
    assert all(s == ("error" if k[0] == "tick3" else "ok") for k, s in status.items())
    for r in rows:  # ordinary run folders, named by the run id
        metrics = json.loads((folder / r["run_id"] / "metrics.json").read_text())
        assert metrics["status"] == r["status"]
        assert (folder / r["run_id"] / "config.yaml").is_file()
        assert float(r["wall_time_s"]) > 0
    failed = [r for r in rows if r["status"] == "error"]
    assert all("failed on purpose at tick 3" in r["error"] for r in failed)
    assert {r["ticks"] for r in rows if r["status"] == "ok"} == {"20"}
    # one fit per distinct data + embedder config (the data is drawn from the seed): seed 0's
    # by the fit task before its runs, seed 1's by its first run
    (fit_dir,) = (folder / "fits").iterdir()
    fitted = json.loads((fit_dir / "metrics.json").read_text())["fit"]
    assert fitted["cached"] is False
    for seed, fitting_runs in (("0", 0), ("1", 1)):
        fits = [r for r in rows if r["seed"] == seed]
        assert len({r["fit.key"] for r in fits}) == 1
        assert sum(r["fit.cached"] == "False" for r in fits) == fitting_runs
    assert {r["fit.key"] for r in rows if r["seed"] == "0"} == {fitted["key"]}
    import pyarrow.parquet as pq

    assert pq.read_table(folder / "results.parquet").num_rows == 8
    assert "ticks" in printed and "4 ok, 4 failed, 0 not run, of 8 runs" in printed
    assert "20 ± 0" in printed  # the summary: mean ± std over the two seeds
    assert sorted(p.name for p in (folder / "plots").iterdir()) == [
        "fit.fit_s__input.noise.png",
        "ticks__input.noise.png",
    ]
    summary = _table(folder, "summary.csv")
    assert [s["ok"] for s in summary] == ["2", "0", "2", "0"]

    done = {r["run_id"]: (folder / r["run_id"] / "metrics.json").stat().st_mtime_ns for r in rows}
    assert cli.main(["sweep", str(path), "--out", str(out_root), "--resume"]) == 1
    captured = capsys.readouterr()
    assert "4 done before, skipped" in captured.err
    again = _table(folder)
    assert [r["run_id"] for r in again] == [r["run_id"] for r in rows]
    for r in again:
        mtime = (folder / r["run_id"] / "metrics.json").stat().st_mtime_ns
        assert (mtime == done[r["run_id"]]) == (r["status"] == "ok")  # only failures re-ran


def test_ctrl_c_cancels_pending_and_keeps_finished(ray_instance: None, tmp_path: Path) -> None:
    import _thread

    text = """\
base: base.yaml
set: {loop.realtime: true}
list:
  loop.duration_s: [0.1, 60, 61, 62, 63]
"""
    sweep = load_sweep(_files(tmp_path, text))
    out = tmp_path / "sweeps"
    stop = threading.Event()

    def ctrl_c_when_running() -> None:
        # Ctrl-C once the short run is done and two long ones have started (waiting for that,
        # not a fixed delay: on a loaded machine the runs' workers start late)
        deadline = time.monotonic() + 50
        while not stop.is_set() and time.monotonic() < deadline:
            done = list(out.glob("*/*/*/metrics.json"))
            started = [d for d in out.glob("*/*/*") if d.is_dir()] if out.is_dir() else []
            if done and len(started) >= 3:
                time.sleep(1.0)
                _thread.interrupt_main()
                return
            time.sleep(0.1)

    watcher = threading.Thread(target=ctrl_c_when_running, daemon=True)
    watcher.start()
    try:
        res = run_sweep(sweep, out, show=False)
    finally:
        stop.set()
        watcher.join()
    assert res.interrupted and res.exit_code == 130
    statuses = [o.status for o in res.outcomes]
    assert statuses[0] == "ok"
    assert statuses.count("interrupted") >= 1 and statuses[-1] == "cancelled"
    for o in res.outcomes:
        folder = res.folder / o.spec.run_id
        if o.status == "cancelled":
            assert not folder.exists()
        else:
            assert json.loads((folder / "metrics.json").read_text())["status"] == o.status
    assert len(_table(res.folder)) == 5


def test_one_slot_runs_one_at_a_time_on_a_bigger_instance(
    ray_instance: None, tmp_path: Path
) -> None:
    """The module's instance has two CPUs: with one slot the sweep still runs one run at a
    time (a queued task would start at once on the free CPU), with two it runs two."""
    from sparsectl.sweep.engine import execute_runs

    text = "base: base.yaml\nset: {loop.realtime: true, loop.duration_s: 0.6}\nseeds: 3\n"
    sweep = load_sweep(_files(tmp_path, text))
    spans = {}
    for slots in (1, 2):
        folder = tmp_path / f"slots{slots}"
        outcomes, _ = execute_runs(
            sweep.runs, folder, slots=slots, resources={"num_cpus": 1}, use_cache=False
        )
        assert [o.status for o in outcomes] == ["ok"] * 3
        # a run writes config.yaml when it starts and metrics.json when it ends
        spans[slots] = sorted(
            (
                (folder / o.spec.run_id / "config.yaml").stat().st_mtime,
                (folder / o.spec.run_id / "metrics.json").stat().st_mtime,
            )
            for o in outcomes
        )
    one, two = spans[1], spans[2]
    assert all(one[i][1] <= one[i + 1][0] for i in range(2)), one
    assert two[1][0] < two[0][1], two  # the second run started before the first ended


def test_the_seeds_experiments_validate() -> None:
    """configs/sweeps/: every run of every file validates (swiss-roll registered as its entry
    point would), and Table I pairs each embedder with its roll: Isomap once on the clean one,
    the graph-based embedders at the graph's k."""
    from sparsectl.plugins.datasets.swiss_roll import SwissRollDataset
    from sparsectl.testing.doubles import registry_with

    reg = registry_with(SwissRollDataset)
    root = Path(__file__).resolve().parents[2] / "configs" / "sweeps"
    sweeps = {p.stem: load_sweep(p, registry=reg) for p in sorted(root.glob("*.yaml"))}
    assert {name: len(s.runs) for name, s in sweeps.items()} == {
        "embedders_hand_quality": 160,
        "grasp_embedders_users": 80,
        "semg_decoders": 45,
        "table1_swiss_roll": 180,
    }
    table1 = sweeps["table1_swiss_roll"]
    assert {r.seed for r in table1.runs} == set(range(20))
    clean = {r.labels()["embedder"] for r in table1.runs if r.config.dataset.short_circuits == 0}
    assert clean == {"clean-isomap"}
    for r in table1.runs:
        k = getattr(r.config.embedder, "n_neighbors", None)
        assert k in (None, r.config.dataset.n_neighbors), r.labels()


# --------------------------------------------------------------------------- runners, serial


@dataclass(frozen=True)
class Echo:
    """A runner of its own (no pipeline): its metrics are the run's noise times ``factor``;
    seed 1 raises, and with ``interrupt_at`` that seed is a Ctrl-C."""

    factor: float
    interrupt_at: int | None = None

    def __call__(self, run: Any, run_dir: Path, use_cache: bool) -> dict[str, Any]:
        if run.seed == self.interrupt_at:
            raise KeyboardInterrupt
        if run.seed == 1:
            raise ValueError("seed 1 fails on purpose")
        return {"echo": run.input.noise * self.factor, "seed_seen": run.seed, "nice": os.nice(0)}


ECHO_SWEEP = "base: base.yaml\ngrid:\n  input.noise: [0.01, 0.02]\nseeds: 3\n"


def _check_echo(outcomes: list[Any], folder: Path) -> None:
    assert [(o.spec.point, o.spec.seed) for o in outcomes] == [
        (p, s) for p in (0, 1) for s in (0, 1, 2)
    ]
    for o in outcomes:
        written = json.loads((folder / o.spec.run_id / "metrics.json").read_text())
        assert written["status"] == o.status
        assert (folder / o.spec.run_id / "config.yaml").is_file()
        if o.spec.seed == 1:
            assert o.status == "error" and "ValueError: seed 1 fails on purpose" in written["error"]
        else:
            assert o.status == "ok" and written["seed_seen"] == o.spec.seed
            assert written["echo"] == pytest.approx(o.spec.config.input.noise * 3.0)
            assert written["wall_time_s"] >= 0 and o.cpu_s is not None and o.cpu_s >= 0
    assert not (folder / "fits").exists()  # the pipeline's shared fits are not another runner's


def test_a_runner_of_its_own_on_ray(ray_instance: None, tmp_path: Path) -> None:
    import ray.cloudpickle

    from sparsectl.sweep.engine import execute_runs

    # the workers cannot import this test module: send the runner's class by value
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        sweep = load_sweep(_files(tmp_path, ECHO_SWEEP))
        outcomes, interrupted = execute_runs(
            sweep.runs, tmp_path / "out", slots=2, resources={"num_cpus": 1}, runner=Echo(3.0)
        )
    finally:
        ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert not interrupted
    _check_echo(outcomes, tmp_path / "out")
    assert all(o.worker != os.getpid() for o in outcomes if o.status == "ok")
    # the workers run at this process's priority, not Ray's niceness 15 for workers
    assert {o.metrics["nice"] for o in outcomes if o.status == "ok"} == {os.nice(0)}


def test_the_serial_path_runs_here_without_ray(
    doubles_site: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sparsectl.sweep import command

    def no_ray(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("the serial path started Ray")

    monkeypatch.setattr(command, "ray_session", no_ray)
    sweep = load_sweep(_files(tmp_path, ECHO_SWEEP))
    res = run_sweep(sweep, tmp_path / "sweeps", in_process=True, runner=Echo(3.0), show=False)
    _check_echo(res.outcomes, res.folder)
    assert res.exit_code == 1
    assert all(o.worker == os.getpid() for o in res.outcomes if o.status == "ok")
    rows = _table(res.folder)
    assert [r["status"] for r in rows] == ["ok", "error", "ok"] * 2
    assert {r["echo"] for r in rows if r["status"] == "ok"} == {"0.03", "0.06"}
    # the pipeline's own runs, resumed in this process: only the failed ones run again
    first = {o.spec.run_id: o.status for o in res.outcomes}
    again = run_sweep(sweep, tmp_path / "sweeps", in_process=True, resume="latest", show=False)
    assert again.folder == res.folder
    assert [o.status for o in again.outcomes] == ["ok"] * 6
    for o in again.outcomes:
        ran = o.worker is not None  # kept runs are read back from their folders
        assert ran == (first[o.spec.run_id] == "error")
        metrics = json.loads((res.folder / o.spec.run_id / "metrics.json").read_text())
        assert ("ticks" in metrics) == ran and metrics.get("ticks", 20) == 20


def test_ctrl_c_in_the_serial_path_keeps_the_finished_runs(
    doubles_site: Path, tmp_path: Path
) -> None:
    from sparsectl.sweep.engine import execute_serial

    sweep = load_sweep(_files(tmp_path, ECHO_SWEEP))
    outcomes, interrupted = execute_serial(
        sweep.runs, tmp_path / "out", runner=Echo(3.0, interrupt_at=2)
    )
    assert interrupted
    assert [o.status for o in outcomes] == ["ok", "error", "interrupted", *["cancelled"] * 3]
    stopped = json.loads((tmp_path / "out" / outcomes[2].spec.run_id / "metrics.json").read_text())
    assert stopped["status"] == "interrupted"
    assert not any((tmp_path / "out" / o.spec.run_id).exists() for o in outcomes[3:])
