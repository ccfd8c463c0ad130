"""Reviewing runs: summary.md and signals.png in the run folder, `sparsectl view` (bad input,
the web viewer on 127.0.0.1, several runs served side by side), and the quickstart's
recording checked in headless Chromium."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from sparsectl import config
from sparsectl.cli import main
from sparsectl.pipeline import execute
from sparsectl.view import compare_table, find_runs, serve_web

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def quickstart_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The quickstart, headless, as a user runs it (the real plugins)."""
    out = tmp_path_factory.mktemp("review") / "quickstart"
    run = config.load(ROOT / "configs" / "quickstart.yaml")
    assert execute(run, out).exit_code == 0
    return out


def test_a_run_folder_gets_a_summary_and_plots_that_need_no_viewer(quickstart_run):
    from PIL import Image

    text = (quickstart_run / "summary.md").read_text()
    metrics = json.loads((quickstart_run / "metrics.json").read_text())
    assert text.startswith("# quickstart: ok\n")
    assert f"- **ticks**: {metrics['ticks']}" in text
    assert f"- **grasp summary**: {metrics['summary']['grasp'].splitlines()[0]}" in text
    assert "![signals](signals.png)" in text
    img = np.asarray(Image.open(quickstart_run / "signals.png").convert("RGB"))
    # one plot per time-series view (joints, contact force, phase, success, loop tick): tall,
    # and with coloured lines drawn, not an empty figure
    assert img.shape[0] > 5 * 100
    coloured = (img.max(axis=2).astype(int) - img.min(axis=2)) > 80
    assert coloured.mean() > 0.005


def test_view_refuses_what_is_not_a_run_in_one_line(tmp_path, capsys):
    assert main(["view", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"sparsectl: error: {tmp_path / 'missing'}: not a run folder nor an .rrd file"
    (tmp_path / "empty").mkdir()
    assert main(["view", str(tmp_path / "empty")]) == 2
    assert "no recording.rrd in this folder" in capsys.readouterr().err


def test_runs_of_a_sweep_are_found_and_compared_side_by_side(quickstart_run, tmp_path):
    sweep = tmp_path / "sweep"
    for name in ("seed-0", "seed-1"):
        shutil.copytree(quickstart_run, sweep / name)
    m = json.loads((sweep / "seed-1" / "metrics.json").read_text())
    m["ticks"] = 7
    (sweep / "seed-1" / "metrics.json").write_text(json.dumps(m))
    runs = find_runs([str(sweep)])
    assert [r.name for r in runs] == ["seed-0", "seed-1"]
    table = compare_table(runs).splitlines()
    assert table[0] == "| | seed-0 | seed-1 |"
    ticks = next(line for line in table if line.startswith("| ticks |"))
    assert (
        ticks
        == f"| ticks | {json.loads((sweep / 'seed-0' / 'metrics.json').read_text())['ticks']} | 7 |"
    )


def test_the_web_viewer_serves_on_loopback_only(quickstart_run):
    from urllib.parse import unquote

    viewer = serve_web([quickstart_run / "recording.rrd"])
    try:
        web = viewer.url.split("/?")[0]
        grpc = unquote(viewer.url.split("url=")[1]).split("/proxy")[0]
        assert web.startswith("http://127.0.0.1:") and grpc.startswith("rerun+http://127.0.0.1:")
        assert b"<html" in urllib.request.urlopen(web, timeout=10).read().lower()
        listening = subprocess.run(["ss", "-ltn"], capture_output=True, text=True).stdout.split()
        for port in (web.rsplit(":", 1)[1], grpc.rsplit(":", 1)[1]):
            bound = [a for a in listening if a.endswith(f":{port}")]
            assert bound == [f"127.0.0.1:{port}"], bound
    finally:
        viewer.stop()
    assert viewer.process.poll() is not None


def _start_view(args: list[str], **env: str) -> subprocess.Popen[str]:
    """`sparsectl view ARGS` in a process of its own, stdout piped, without a display (the web
    viewer, whatever the machine)."""
    import os

    env = {k: v for k, v in {**os.environ, **env}.items() if k != "DISPLAY"}
    return subprocess.Popen(
        [sys.executable, "-m", "sparsectl", "view", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
    )


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal")
def test_the_web_viewer_ends_when_view_is_killed(quickstart_run, tmp_path):
    """`sparsectl view --web` killed outright (SIGKILL, a closed terminal): no cleanup of ours
    runs, and the viewer, in a session of its own, must not go on serving."""
    import signal

    from sparsectl.view import _accepts

    proc = _start_view([str(quickstart_run), "--web"])
    try:
        assert proc.stdout is not None
        url = next(line for line in proc.stdout if line.startswith("web viewer: "))
        port = int(url.split("http://127.0.0.1:")[1].split("/")[0])
        assert _accepts(port)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    deadline = time.monotonic() + 20
    while _accepts(port) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _accepts(port), "the viewer outlived `sparsectl view`"


def test_view_serves_several_runs_side_by_side_until_interrupted(quickstart_run, tmp_path):
    """`sparsectl view A B --web`: the metrics table, the URL of a web viewer on 127.0.0.1
    serving the comparison recording; Ctrl-C stops the viewer and removes that recording."""
    import signal

    for name in ("seed-1", "seed-2"):
        shutil.copytree(quickstart_run, tmp_path / name)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    proc = _start_view([str(tmp_path / "seed-1"), str(tmp_path / "seed-2")], TMPDIR=str(scratch))
    try:
        assert proc.stdout is not None
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("web viewer: "):
                break
        assert lines[0].strip() == "| | seed-1 | seed-2 |"
        url = lines[-1].split(": ", 1)[1].strip()
        assert url.startswith("http://127.0.0.1:")
        assert b"<html" in urllib.request.urlopen(url, timeout=10).read().lower()
        (work,) = scratch.iterdir()  # the comparison recording, while it is served
        assert [p.name for p in work.iterdir()] == ["compare.rrd"]
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
    assert code == 0
    # the viewer stopped with it (it runs in a session of its own), its recording removed
    from sparsectl.view import _accepts

    assert not _accepts(int(url.split(":")[2].split("/")[0]))
    assert list(scratch.iterdir()) == []


def _screenshots_module():
    spec = importlib.util.spec_from_file_location(
        "screenshots", ROOT / "benchmarks" / "screenshots.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["screenshots"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.skipif(
    shutil.which("chromium") is None, reason="no chromium (apt-get install chromium)"
)
def test_the_quickstart_opens_filled_and_framed_in_headless_chromium(quickstart_run, tmp_path):
    shots = _screenshots_module()
    browser = shots.Browser(shutil.which("chromium"))
    try:
        result = shots.shoot(browser, quickstart_run, tmp_path / "quickstart.png", timeout_s=180)
    finally:
        browser.stop()
    failed = [v for v in result["views"] if not v["ok"]]
    assert not failed, failed
    kinds = {v["kind"] for v in result["views"]}
    assert {"3d", "2d", "series", "log"} <= kinds
    (scene,) = [v for v in result["views"] if v["kind"] == "3d"]
    assert scene["framed"] and min(scene["margins"]) > 0.01
    # the opening's stages, in the order they happen, the first full frame among them
    (opening,) = result["openings"]
    stages = [opening[k] for k in ("page_s", "wasm_s", "viewer_s", "first_frame_s", "loaded_s")]
    assert None not in stages and stages == sorted(stages), opening
    assert result["first_frame_s"] == opening["first_frame_s"]


def test_a_series_view_with_only_its_legend_fails_the_pixel_check():
    shots = _screenshots_module()
    h, w = 800, 1280
    region = {"title": "Joint angles", "kind": "series", "box": (0.0, 0.0, 1.0, 1.0)}
    img = np.full((h, w, 3), 30, np.uint8)  # the viewer's dark panel
    top, bottom = shots.TOP_PX, h - shots.BOTTOM_PX
    # a legend: coloured swatches and text in the top-right corner
    img[top + 60 : top + 140, w - 260 : w - 40] = (220, 60, 60)
    (legend_only,) = shots.view_checks(img, [region])
    assert legend_only["coloured"] > 0.0005 and not legend_only["ok"], legend_only
    # a plotted line across the time axis, in the lower half
    y = (top + bottom) // 2 + 100
    img[y : y + 3, 60 : w - 60] = (60, 200, 90)
    (plotted,) = shots.view_checks(img, [region])
    assert plotted["ok"] and plotted["plotted"] > legend_only["plotted"], plotted
