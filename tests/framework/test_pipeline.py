"""Runs end to end with the doubles: run folder, metrics, recording, cache, errors, signals."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
import yaml

from sparsectl import config
from sparsectl.cli import main
from sparsectl.pipeline import execute, slot_rng
from sparsectl.testing import recorded_rows
from sparsectl.testing.doubles import CursorToJoints, PointRobot, doubles_registry


def rerun_verify(rrd: Path) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("rerun", path=os.path.dirname(sys.executable)) or shutil.which("rerun")
    if exe is None:
        pytest.skip("the rerun CLI is not installed next to this Python")
    return subprocess.run([exe, "rrd", "verify", str(rrd)], capture_output=True, text=True)


def run_cli(*args: str) -> int:
    return main(["run", *args])


def test_full_run_leaves_config_metrics_and_recording(doubles_dist, full_config, tmp_path, capsys):
    out = tmp_path / "run"
    assert run_cli(str(full_config), "--out", str(out)) == 0
    printed = capsys.readouterr().out
    assert f"rerun {out / 'recording.rrd'}" in printed
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["summary"]["robot"].startswith("point-robot: |q| = ")
    assert metrics["summary"]["robot"] in printed
    assert metrics["status"] == "ok" and metrics["ticks"] == 100 and metrics["sim_time_s"] == 1.0
    assert metrics["ended_by"] == "duration" and metrics["wall_time_s"] > 0
    for stage in ("input", "perception", "grasp", "robot", "tick"):
        assert 0 <= metrics["latency_ms"][stage]["p50"] <= metrics["latency_ms"][stage]["p99"]
    assert metrics["input"]["polls"] == 100 and len(metrics["robot"]["final_q"]) == 4
    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["seed"] == 3 and resolved["robot"] == {
        "type": "point-robot",
        "n_joints": 4,
        "limit": 1.0,
        "tau": 0.05,
    }
    assert config.validate(resolved).robot == config.load(full_config).robot  # re-runnable
    rows = recorded_rows(out / "recording.rrd")
    assert rows["/metrics/tick_ms"] == 100
    assert rows["/robot/joints/q0"] == 100
    assert rows["/embedding/points"] == 1 and rows["/dataset/summary"] == 1
    assert rerun_verify(out / "recording.rrd").returncode == 0


def test_headless_runs_are_deterministic_for_a_seed(doubles_dist, full_config, tmp_path):
    finals = []
    for name, seed in (("a", "5"), ("b", "5"), ("c", "6")):
        assert run_cli(str(full_config), "--out", str(tmp_path / name), "--seed", seed) == 0
        finals.append(json.loads((tmp_path / name / "metrics.json").read_text())["robot"])
    assert finals[0] == finals[1]
    assert finals[0] != finals[2]


def test_slot_generators_are_independent_of_other_slots():
    a = slot_rng(1, "input").random(3)
    assert np.array_equal(a, slot_rng(1, "input").random(3))
    assert not np.array_equal(a, slot_rng(1, "robot").random(3))
    assert not np.array_equal(a, slot_rng(2, "input").random(3))


def test_fits_are_cached_by_content(doubles_dist, full_config, tmp_path):
    def fit(name: str, *extra: str) -> dict:
        assert run_cli(str(full_config), "--out", str(tmp_path / name), *extra) == 0
        return json.loads((tmp_path / name / "metrics.json").read_text())["fit"]

    first = fit("1")
    assert first["cached"] is False and first["frames"] == 150
    second = fit("2")
    assert second["cached"] is True and second["key"] == first["key"]
    assert fit("3", "--no-cache")["cached"] is False
    other = fit("4", "--set", "dataset.frames=160")  # other data: another key
    assert other["cached"] is False and other["key"] != first["key"]
    assert fit("5", "--set", "embedder.whiten=true")["key"] != first["key"]


def test_plugin_exception_gives_error_status_and_valid_recording(
    doubles_dist, full_config, tmp_path, capsys
):
    out = tmp_path / "run"
    code = run_cli(str(full_config), "--out", str(out), "--set", "input.fail_at_tick=7")
    assert code == 1
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "error" and metrics["ended_by"] == "exception"
    assert metrics["ticks"] == 7
    assert "failed on purpose at tick 7" in metrics["error"] and "Traceback" in metrics["traceback"]
    assert recorded_rows(out / "recording.rrd")["/metrics/tick_ms"] == 7
    assert rerun_verify(out / "recording.rrd").returncode == 0


def test_every_plugin_is_closed_even_after_an_error(tmp_path):
    reg = doubles_registry()
    closed: list[str] = []
    run = config.validate(
        {
            "loop": {"rate_hz": 10, "duration_s": 1},
            "input": {"type": "sweep-cursor", "fail_at_tick": 2},
            "robot": {"type": "point-robot"},
            "grasp": {"type": "cursor-to-joints"},
        },
        registry=reg,
    )
    from sparsectl.pipeline import Pipeline

    original = Pipeline.close

    def spy(self: Pipeline) -> list[str]:
        closed.extend(self.plugins)
        return original(self)

    Pipeline.close = spy  # type: ignore[method-assign]
    try:
        result = execute(run, tmp_path / "r", registry=reg)
    finally:
        Pipeline.close = original  # type: ignore[method-assign]
    assert result.exit_code == 1 and sorted(closed) == ["grasp", "input", "robot"]


def test_done_input_ends_the_run_early(doubles_dist, full_config, tmp_path):
    out = tmp_path / "run"
    assert run_cli(str(full_config), "--out", str(out), "--set", "input.stop_after_s=0.25") == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ended_by"] == "input done" and metrics["ticks"] == 26


def test_realtime_paces_to_the_wall_clock(tmp_path):
    reg = doubles_registry()
    run = config.validate(
        {
            "loop": {"rate_hz": 50, "duration_s": 0.4, "realtime": True},
            "robot": {"type": "point-robot"},
        },
        registry=reg,
    )
    result = execute(run, None, registry=reg)
    assert result.status == "ok" and result.metrics["ticks"] == 20
    assert result.metrics["loop_wall_s"] >= 0.39  # never faster than the wall clock


def test_no_record_writes_no_rrd(doubles_dist, full_config, tmp_path):
    out = tmp_path / "run"
    assert run_cli(str(full_config), "--out", str(out), "--no-record") == 0
    assert not (out / "recording.rrd").exists() and (out / "metrics.json").exists()


def test_default_run_folder(doubles_dist, full_config, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run_cli(str(full_config), "--duration", "0.1") == 0
    (folder,) = (tmp_path / "runs" / "full").iterdir()
    assert json.loads((folder / "metrics.json").read_text())["ticks"] == 10


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_cleanly(doubles_dist, full_config, tmp_path, sig):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sparsectl",
            "run",
            str(full_config),
            "--out",
            str(out),
            "--set",
            "loop.realtime=true",
            "--duration",
            "60",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not (out / "recording.rrd").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # let the loop run some ticks
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and metrics["ended_by"] == sig.name
    assert 0 < metrics["ticks"] < 6000
    assert rerun_verify(out / "recording.rrd").returncode == 0
    assert recorded_rows(out / "recording.rrd")["/metrics/tick_ms"] == metrics["ticks"]


def test_spawn_without_a_viewer_never_blocks(doubles_dist, full_config, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "run"
    assert run_cli(str(full_config), "--out", str(out), "--spawn") == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["recording"]["viewer"].startswith("not spawned: no display")
    assert recorded_rows(out / "recording.rrd")["/metrics/tick_ms"] == 100


def test_relative_paths_resolve_against_base_dir(doubles_dist, tmp_path, monkeypatch):
    from sparsectl.pipeline import Pipeline

    folder = tmp_path / "experiments"
    folder.mkdir()
    cfg = folder / "x.yaml"
    cfg.write_text("loop: {rate_hz: 10, duration_s: 0.1}\n")
    monkeypatch.chdir(tmp_path)
    run = config.load(cfg)
    assert run.base_dir == str(tmp_path.resolve())  # default: where sparsectl runs
    # the run folder's config.yaml keeps it, so a re-run from elsewhere finds the same files
    out = tmp_path / "run"
    assert run_cli(str(cfg), "--out", str(out)) == 0
    monkeypatch.chdir(folder)
    assert config.load(out / "config.yaml").base_dir == str(tmp_path.resolve())
    cfg.write_text("base_dir: data\nloop: {rate_hz: 10, duration_s: 0.1}\n")
    assert config.load(cfg).base_dir == str(folder.resolve() / "data")  # relative to the file
    pipe = Pipeline(config.load(cfg), None, registry=doubles_registry())
    pipe.run.robot = config.validate(
        {"robot": {"type": "point-robot"}}, registry=doubles_registry()
    ).robot
    pipe.build()
    assert pipe.plugins["robot"].context["base_dir"] == folder.resolve() / "data"
    pipe.close()


def test_a_plugin_whose_open_fails_is_still_closed(tmp_path):
    closed: list[str] = []

    class HalfOpen(PointRobot):  # a whole robot whose open() fails half-way
        class Config(PointRobot.Config):
            type: Literal["half-open"] = "half-open"  # type: ignore[assignment]

        def open(self):
            super().open()
            self.port = "acquired"
            raise RuntimeError("device not answering")

        def close(self):
            closed.append(getattr(self, "port", "never opened"))

    reg = doubles_registry(HalfOpen)
    run = config.validate({"robot": {"type": "half-open"}}, registry=reg)
    result = execute(run, tmp_path / "r", registry=reg)
    assert result.exit_code == 1 and "device not answering" in result.metrics["error"]
    assert closed == ["acquired"]


def blueprint_views(rrd: Path) -> dict[str, str]:
    """Display name -> view class of the blueprint stored in a recording."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(rrd))
    (store,) = reader.blueprints()
    views = {}
    for chunk in reader.stream(store=store).to_chunks():
        path = str(chunk.entity_path)
        if path.startswith("/view/") and path.count("/") == 2:
            batch = chunk.to_record_batch()
            name = batch.column("ViewBlueprint:display_name").to_pylist()[0][0]
            views[name] = batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
    return views


def test_the_recording_opens_on_the_default_layout(doubles_dist, full_config, tmp_path):
    out = tmp_path / "run"
    assert run_cli(str(full_config), "--out", str(out)) == 0
    # the doubles' runs record the data summary, the control space, the point robot's joints and
    # the loop's tick time: one view each (views with nothing recorded are left out)
    assert blueprint_views(out / "recording.rrd") == {
        "Dataset": "TextDocument",
        "Control space": "2D",
        "robot: joints": "TimeSeries",
        "Loop tick (ms)": "TimeSeries",
    }


def test_an_exception_inside_a_plugin_names_the_plugin_and_its_call(tmp_path):
    run = config.validate(
        {
            "loop": {"rate_hz": 10, "duration_s": 1},
            "input": {"type": "sweep-cursor", "fail_at_tick": 2},
            "robot": {"type": "point-robot"},
            "grasp": {"type": "cursor-to-joints"},
        },
        registry=doubles_registry(),
    )
    m = execute(run, tmp_path / "r", registry=doubles_registry()).metrics
    assert m["failed_in"] == "input 'sweep-cursor' poll()"
    assert m["error"].startswith("in input 'sweep-cursor' poll(): RuntimeError: ")


def test_a_planner_that_returns_something_else_than_a_command_is_named(tmp_path):
    """A numpy array instead of a RobotCommand is the planner's fault, not the robot's."""

    class ArrayPlanner(CursorToJoints):
        class Config(CursorToJoints.Config):
            type: Literal["array-planner"] = "array-planner"  # type: ignore[assignment]

        def step(self, tick):
            return np.zeros(3)

    reg = doubles_registry(ArrayPlanner)
    run = config.validate(
        {
            "loop": {"rate_hz": 10, "duration_s": 1},
            "input": {"type": "sweep-cursor"},
            "robot": {"type": "point-robot"},
            "grasp": {"type": "array-planner"},
        },
        registry=reg,
    )
    result = execute(run, tmp_path / "r", registry=reg)
    assert result.exit_code == 1
    assert result.metrics["error"] == (
        "in grasp 'array-planner' step(): TypeError: returned a ndarray; a planner's step() "
        "returns a sparsectl.types.RobotCommand or None"
    )
