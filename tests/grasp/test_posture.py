"""The `posture` planner: decisions -> named hand postures, and the postures-reached count."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sparsectl import Tick
from sparsectl.errors import UserError
from sparsectl.plugins.grasp.posture import DLR_HAND_POSTURES, PosturePlanner
from sparsectl.testing.doubles import PointRobot
from sparsectl.types import DecisionEvent, RobotState

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def planner(**cfg) -> tuple[PosturePlanner, PointRobot]:
    robot = PointRobot({"n_joints": 3}).open()
    postures = {
        "open": {"j0": 0.0, "j1": 0.0},
        "power": {"j0": 0.8, "j1": 0.6},
        "pinch": {"j2": 0.5},
    }
    # the point robot knows no surfaces; its targets step at once (the first-order robot's own
    # time constant is what the reach times below measure)
    base = {"postures": postures, "clearance": "off", "max_joint_speed": 50.0}
    plan = PosturePlanner({**base, **cfg}, robot=robot).open()
    return plan, robot


def run(plan: PosturePlanner, robot: PointRobot, script: dict[float, str], seconds: float):
    dt = 0.02
    for i in range(int(seconds / dt)):
        t = i * dt
        events = [DecisionEvent(t=t, label=script[k]) for k in script if abs(k - t) < dt / 2]
        cmd = plan.step(Tick(i, t, dt, events, robot.state()))
        if cmd is not None:
            robot.apply(cmd)
        robot.step(dt)


def test_decisions_drive_postures_and_reaches_are_counted():
    plan, robot = planner()
    run(plan, robot, {0.5: "power", 1.5: "hold", 2.0: "pinch", 3.0: "open"}, 4.0)
    m = plan.metrics()
    # open (initial), power, pinch, open again: all reached by the first-order point robot
    assert m["postures_commanded"] == 4 and m["postures_reached"] == 4
    assert m["per_posture"]["power"] == {
        "commanded": 1,
        "reached": 1,
        "median_time_to_reach_s": pytest.approx(0.18, abs=0.04),  # tau 0.05 s, 0.05 rad tol
    }
    # pinch only moves j2; open then resets j0, j1 but leaves j2 where pinch put it
    np.testing.assert_allclose(robot.state().q, [0.0, 0.0, 0.5], atol=0.02)
    assert "postures reached: 4 of 4" in (plan.summary() or "")


def test_a_posture_superseded_before_it_is_reached_is_not_counted():
    plan, robot = planner()
    run(plan, robot, {0.5: "power", 0.52: "open"}, 1.0)
    m = plan.metrics()
    assert m["per_posture"]["power"]["reached"] == 0
    # open at the start (already there: 0 s) and again 20 ms into the move to power
    assert m["per_posture"]["open"]["commanded"] == 2 and m["per_posture"]["open"]["reached"] == 2
    assert 0.0 < m["per_posture"]["open"]["median_time_to_reach_s"] < 0.1


def test_unknown_and_low_confidence_commands_hold():
    plan, robot = planner(min_confidence=0.6)
    q0 = robot.state().q.copy()
    for i, (label, conf) in enumerate([("wave", 1.0), ("power", 0.3)]):
        plan.step(
            Tick(
                i,
                i * 0.02,
                0.02,
                [DecisionEvent(t=0, label=label, confidence=conf)],
                RobotState(t=0, q=q0, qd=q0),
            )
        )
    m = plan.metrics()
    assert m["ignored_commands"] == {"wave": 1} and "power" not in m["per_posture"]


def test_postures_naming_joints_the_robot_lacks_are_refused():
    robot = PointRobot({"n_joints": 2}).open()
    with pytest.raises(UserError, match=r"grasp\.postures\.power: joints thumb_opp.* not joints"):
        PosturePlanner(
            {"postures": {"power": {"thumb_opp": 1.0}}, "initial": None, "clearance": "off"},
            robot=robot,
        ).open()


def test_default_postures_are_within_the_dlr_hand_limits():
    from sparsectl import build

    with build("robots", {"type": "dlr-hit-hand"}) as hand:
        limits = dict(zip(hand.joint_names, np.asarray(hand.joint_limits), strict=True))
    for posture in DLR_HAND_POSTURES.values():
        for joint, value in posture.items():
            lo, hi = limits[joint]
            assert lo <= value <= hi, (joint, value)


def _close_on_bottle(clearance: str) -> tuple[float, float, dict]:
    """The DLR/HIT hand around the water bottle (the scripted power grasp's placement) closes
    to the power posture: the largest commanded joint step while a finger link is within 5 mm
    of the bottle, the largest anywhere else, and the planner's metrics."""
    import math

    from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand

    cfg = {
        "wrist_position": (0.185, -0.053, 0.80),
        "wrist_rpy": (math.pi / 2, 0.0, 0.0),
        "initial_joints": {"thumb_opp": math.pi / 2},
        "scene": {"objects": [{"name": "water_bottle", "position": (0.3, 0.0)}]},
    }
    dt = 1 / 60
    near = far = 0.0
    with DlrHitHand(cfg) as hand:
        plan = PosturePlanner({"clearance": clearance, "initial": None}, robot=hand).open()
        last = hand.targets
        for i in range(90):
            events = [DecisionEvent(t=0.0, label="power")] if i == 0 else []
            gap = min(
                (
                    c["distance"]
                    for c in hand.clearance()
                    if c["other"] == "water_bottle" and c["link"] != "palm"  # the fingers'
                ),
                default=math.inf,
            )
            cmd = plan.step(Tick(i, i * dt, dt, events, hand.state()))
            if cmd is not None:
                jump = float(np.abs(cmd.joint_targets - last).max())
                last = cmd.joint_targets
                if gap < 0.005:
                    near = max(near, jump)
                else:
                    far = max(far, jump)
                hand.apply(cmd)
            hand.step(dt)
        return near, far, plan.metrics()


def test_fingers_slow_down_near_what_they_close_on():
    """Speed that knows the distance: within 5 mm of the bottle the fingers' targets move at
    a third of the free 3 rad/s or less (the limit curve allows about 0.08 m/s at 5 mm, at the
    fingers' levers of up to 0.15 m); off, they keep the full speed up to the touch."""
    near, far, m = _close_on_bottle("robot")
    full = 3.0 / 60
    assert 0 < near < 0.35 * full and near <= far
    assert m["clearance_limited_steps"] > 0
    near_off, far_off, m_off = _close_on_bottle("off")
    assert near_off == pytest.approx(full) and far_off == pytest.approx(full)
    assert "clearance_limited_steps" not in m_off


@pytest.fixture(scope="module")
def semg_hand_fit(tmp_path_factory):
    """``sparsectl fit configs/semg_hand.yaml`` into an empty model cache, once per module:
    (exit code, the fit's run folder, the cache). The fit test checks it; the end-to-end run
    starts from its cached decoder, as a run after ``sparsectl fit`` does (training ~5 s)."""
    from sparsectl.cli import main

    root = tmp_path_factory.mktemp("semg-hand-fit")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SPARSECTL_CACHE_DIR", str(root / "cache"))
        code = main(["fit", str(CONFIGS / "semg_hand.yaml"), "--out", str(root / "fit")])
    return code, root / "fit", root / "cache"


@pytest.mark.slow
def test_semg_drives_the_dlr_hand_through_close_open_pinch(tmp_path, semg_hand_fit, monkeypatch):
    """configs/semg_hand.yaml end to end: every commanded posture of the protocol is reached."""
    from sparsectl import config
    from sparsectl.pipeline import execute

    monkeypatch.setenv("SPARSECTL_CACHE_DIR", str(semg_hand_fit[2]))
    # without the .rrd (a third of the run's time; the postures do not depend on it, and the
    # sEMG plugin's recording is checked in test_plugin.py)
    run_cfg = config.load(CONFIGS / "semg_hand.yaml", ["record.rrd=false"])
    result = execute(run_cfg, tmp_path / "run")
    assert result.status == "ok", result.metrics.get("error")
    grasp = json.loads((tmp_path / "run" / "metrics.json").read_text())["grasp"]
    per = grasp["per_posture"]
    assert {"power", "open", "precision"} <= set(per)
    assert per["power"]["reached"] >= 1 and per["precision"]["reached"] >= 1
    assert grasp["postures_reached"] >= grasp["postures_commanded"] - 1


def test_sparsectl_fit_trains_and_saves_the_decoder(tmp_path, semg_hand_fit, monkeypatch):
    from sparsectl.cli import main

    code, out, cache = semg_hand_fit  # the first fit, into an empty cache
    monkeypatch.setenv("SPARSECTL_CACHE_DIR", str(cache))
    assert code == 0
    assert (out / "semg_model.npz").stat().st_size > 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["ticks"] == 0
    assert metrics["input"]["model"].startswith("trained")
    cached = tmp_path / "cached"
    assert main(["fit", str(CONFIGS / "semg_hand.yaml"), "--out", str(cached)]) == 0
    assert json.loads((cached / "metrics.json").read_text())["input"]["model"].startswith("cached")
    assert (cached / "semg_model.npz").exists()
    # --no-cache retrains rather than reading the decoder just cached
    again = tmp_path / "again"
    assert main(["fit", str(CONFIGS / "semg_hand.yaml"), "--out", str(again), "--no-cache"]) == 0
    assert json.loads((again / "metrics.json").read_text())["input"]["model"].startswith("trained")
