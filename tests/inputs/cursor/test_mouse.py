"""The Tk mouse window, for real: Xvfb as the X server, xdotool as the hand on the mouse.

Skipped (with the reason) when Xvfb or xdotool is missing or no display can be started.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time

import numpy as np
import pytest

from sparsectl.plugin import Tick
from sparsectl.plugins.grasp.subspace.planner import SubspacePlanner
from sparsectl.plugins.inputs.cursor.mouse import CanvasMap, MouseWindow
from sparsectl.testing.doubles import PCA2D, CurveDataset, PointRobot


@pytest.fixture(scope="module")
def display(xvfb_server):
    if shutil.which("xdotool") is None:
        pytest.skip("xdotool is needed (apt-get install xdotool)")
    env = {**os.environ, "DISPLAY": xvfb_server}
    for _ in range(100):  # the server listens; wait until it answers clients too
        if subprocess.run(["xdotool", "getmouselocation"], env=env, capture_output=True).returncode:
            time.sleep(0.05)
            continue
        old = os.environ.get("DISPLAY")
        os.environ["DISPLAY"] = xvfb_server
        try:
            yield xvfb_server
        finally:
            if old is None:
                os.environ.pop("DISPLAY", None)
            else:
                os.environ["DISPLAY"] = old
        return
    pytest.fail(f"xdotool could not reach the X server {xvfb_server}")
    pytest.skip("no X server could be started with Xvfb")


def _space():
    ds = CurveDataset({"frames": 120})
    data = ds.load()
    emb = PCA2D().fit(data.poses)
    return data, emb


def _window_id(title: str) -> str:
    for _ in range(100):
        out = subprocess.run(
            ["xdotool", "search", "--onlyvisible", "--name", title], capture_output=True, text=True
        )
        ids = out.stdout.split()
        if ids:
            return ids[-1]
        time.sleep(0.05)
    raise AssertionError(f"no window named {title!r}")


def _xdo(*args: str) -> None:
    subprocess.run(["xdotool", *args], check=True)


def _settle(dev, t0: float, polls: int = 30) -> list:
    out = []
    for k in range(polls):
        out += dev.poll(t0 + k / 60)
        time.sleep(0.005)
    return out


def test_canvas_map_round_trip():
    pts = np.array([[0.0, 0.0], [2.0, 1.0], [1.0, -1.0]])
    m = CanvasMap(pts, 400, 300)
    for z in pts:
        px = m.to_canvas(z)
        assert 0 <= px[0] <= 400 and 0 <= px[1] <= 300
        np.testing.assert_allclose(m.to_control(*px), z, atol=1e-12)
    # y points up on the screen: a larger y is higher (smaller pixel row)
    assert m.to_canvas(np.array([0.0, 1.0]))[1] < m.to_canvas(np.array([0.0, 0.0]))[1]


def test_pointer_moves_drive_the_cursor_and_keys_work(display):
    data, emb = _space()
    title = "sparsectl-test-pointer"
    with MouseWindow({"title": title, "width": 400, "height": 300}, embedder=emb, data=data) as dev:
        wid = _window_id(title)
        _settle(dev, 0.0, 5)
        for x, y in ((100, 80), (300, 200)):
            _xdo("mousemove", "--window", wid, str(x), str(y))
            events = _settle(dev, 1.0)
            assert events, "no cursor event after the pointer moved"
            np.testing.assert_allclose(
                events[-1].z, dev.map.to_control(x, y), atol=1.5 / dev.map.scale
            )
        _xdo("click", "1")  # the pointer is over the canvas
        events = _settle(dev, 2.0)
        assert any(e.click for e in events)
        # space freezes: moving the pointer then changes nothing
        _xdo("windowfocus", "--sync", wid)
        _xdo("key", "space")
        _settle(dev, 3.0, 10)
        frozen_z = dev.z.copy()
        _xdo("mousemove", "--window", wid, "50", "50")
        _settle(dev, 3.5)
        np.testing.assert_array_equal(dev.z, frozen_z)
        assert dev.frozen
        # r resets to the start point and unfreezes
        _xdo("key", "r")
        events = _settle(dev, 4.0, 10)
        assert [e.reset for e in events].count(True) == 1  # asks to start the trial over
        assert not dev.frozen
        np.testing.assert_allclose(dev.z, dev.start)
        assert dev.metrics()["resets"] == 1


def test_the_robot_follows_the_mouse(display):
    """Pointer -> window -> cursor events -> subspace planner -> joint targets -> robot."""
    data, emb = _space()
    robot = PointRobot({"n_joints": 3, "limit": 10.0, "tau": 0.02}).open()
    planner = SubspacePlanner(
        {"tasks": [], "smoothing_s": 0.02, "max_joint_speed": 20.0},
        robot=robot,
        embedder=emb,
        data=data,
    ).open()
    title = "sparsectl-test-follow"
    dev = MouseWindow({"title": title, "width": 400, "height": 300}, embedder=emb, data=data)
    dev.open()
    try:
        wid = _window_id(title)
        i = 0
        for x, y in ((120, 90), (320, 220)):
            _xdo("mousemove", "--window", wid, str(x), str(y))
            for _ in range(90):  # 1.5 s at 60 Hz
                t = i / 60
                events = dev.poll(t)
                tick = Tick(i, t, 1 / 60, events, robot.state())
                cmd = planner.step(tick)
                if cmd is not None:
                    robot.apply(cmd)
                robot.step(1 / 60)
                dev.feedback(tick)
                i += 1
                time.sleep(0.002)
            want = emb.to_pose(dev.map.to_control(x, y))
            np.testing.assert_allclose(robot.state().q, want, atol=0.02 * np.abs(want).max() + 1e-3)
        assert planner.metrics()["cursor_events"] >= 2
    finally:
        dev.close()
        planner.close()
        robot.close()


def test_no_display_is_one_clear_error(monkeypatch):
    data, emb = _space()
    monkeypatch.setenv("DISPLAY", ":1999")
    from sparsectl.errors import UserError

    with pytest.raises(UserError, match=r"cannot open a window .*DISPLAY"):
        MouseWindow({}, embedder=emb, data=data).open()
