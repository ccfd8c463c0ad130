"""The clearance governor against a plane whose distance is known exactly, then end to end: the
AUBO i5 driven into the table by ``gesture-mapping`` and along a ``prm`` path."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from sparsectl.plugins.grasp.roadmap.clearance import ClearanceGovernor
from sparsectl.plugins.robots.bullet.proximity import ApproachLimit

CURVE = ApproachLimit(contact_speed=0.005, deceleration=1.0, standoff=0.002, max_speed=0.5)


class Plane:
    """A robot point at ``tool`` above the plane z = 0 (the clearance is its height)."""

    approach = CURVE

    def __init__(self, tool: np.ndarray) -> None:
        self.tool = np.asarray(tool, float)

    def clearance(self) -> list[dict[str, Any]]:
        return [
            {
                "distance": float(self.tool[2]),
                "normal": np.array([0.0, 0.0, 1.0]),
                "position": self.tool.copy(),
                "link": "tool",
                "other": "table",
            }
        ]


def test_the_approach_step_is_cut_to_the_curve_and_sideways_stays_free() -> None:
    tool = np.array([0.0, 0.0, 0.05])
    gov = ClearanceGovernor(Plane(tool))
    dt = 1 / 60
    # 5 cm above, 1 m/s down and 1 m/s sideways asked: down only speed(5 cm) * dt
    out = gov.limit_step(tool, tool + [dt, 0.0, -dt], tool, dt)
    assert out[0] == pytest.approx(dt)  # sideways untouched
    assert out[2] == pytest.approx(0.05 - CURVE.speed(0.05) * dt)
    assert gov.limited == 1 and gov.clamped == 0
    # moving away is free
    out = gov.limit_step(tool, tool + [0.0, 0.0, 0.3], tool, dt)
    assert out[2] == pytest.approx(0.35)


def test_a_command_inside_the_surface_goes_back_to_the_standoff() -> None:
    tool = np.array([0.0, 0.0, 0.003])
    gov = ClearanceGovernor(Plane(tool))
    # a 0.1 s tick: the curve alone would allow 4.5 mm of the 10 cm asked, 1 mm is left
    out = gov.limit_step(tool, np.array([0.0, 0.0, -0.1]), tool, 0.1)
    assert out[2] == pytest.approx(CURVE.standoff)
    assert gov.clamped == 1 and gov.limited == 1
    assert gov.metrics()["min_clearance_m"] == pytest.approx(0.003)


def test_a_command_ahead_of_a_lagging_tool_is_judged_by_its_own_clearance() -> None:
    """The tool lags 1 cm behind (above) the previous command: that command's clearance is
    1 cm less than the tool's, and the curve applies at it."""
    tool = np.array([0.0, 0.0, 0.03])
    previous = tool - [0.0, 0.0, 0.01]
    gov = ClearanceGovernor(Plane(tool))
    out = gov.limit_step(previous, previous - [0.0, 0.0, 0.5], tool, 1 / 60)
    assert out[2] == pytest.approx(0.02 - CURVE.speed(0.02) / 60)


def test_a_trajectory_clock_slows_to_the_approach_speed() -> None:
    tool = np.array([0.0, 0.0, 0.01])
    gov = ClearanceGovernor(Plane(tool))
    assert gov.time_scale(tool, tool, np.array([0.0, 0.0, -0.2])) == pytest.approx(
        CURVE.speed(0.01) / 0.2
    )
    assert gov.time_scale(tool, tool, np.array([0.3, 0.0, 0.2])) == 1.0  # sideways, away


def _press(speed: float, clearance: str) -> dict[str, Any]:
    """The fist down 30 cm at ``speed`` (the jaws meet the table after about 23 cm), held 1 s."""
    from sparsectl import GestureEvent, HandFrameEvent, Tick
    from sparsectl.plugins.grasp.gestures.mapping import GestureMapping
    from sparsectl.plugins.robots.aubo_i5 import AuboI5

    n = int(0.30 / speed * 60)
    palms = [np.array([0.0, 0.2, 0.0])] * 30
    palms += [np.array([0.0, 0.2 - 0.30 * (k + 1) / n, 0.0]) for k in range(n)]
    palms += [palms[-1]] * 60
    with AuboI5() as arm:
        planner = GestureMapping(
            {"clearance": clearance, "limits": {"workspace_min": [-0.8, -0.8, 0.6]}}, robot=arm
        ).open()
        for i, palm in enumerate(palms):
            t = i / 60
            hand = HandFrameEvent(
                t, palm, np.array([0, -1.0, 0]), np.array([0, 0, -1.0]), np.full((5, 3), np.nan)
            )
            tick = Tick(i, t, 1 / 60, [hand, GestureEvent(t, "G2")], arm.state())
            arm.apply(planner.step(tick))
            arm.step(1 / 60)
        gap = min(c["distance"] for c in arm.clearance() if c["other"] == "table")
        return {
            "gap": gap,
            **arm.metrics(),
            **{f"grasp_{k}": v for k, v in planner.metrics().items()},
        }


def test_the_fist_drives_the_tool_onto_the_table_without_a_hard_touch() -> None:
    safe = _press(0.20, "robot")
    assert safe["max_contact_force_n"] <= 10.0 and safe["time_above_limit_ms"] == 0
    assert safe["force_stops"] == 0
    assert 0.0 <= safe["gap"] <= 0.005  # it followed the hand down to the surface
    assert safe["grasp_clearance_clamped_steps"] > 0
    # the same run without the clearance limit hits the table hard (the test can fail)
    raw = _press(0.20, "off")
    assert raw["max_contact_force_n"] > 10.0 and raw["time_above_limit_ms"] > 0


def test_prm_execution_slows_near_the_table() -> None:
    """A fast PRM path down to 2 cm above the table (its margin is 1 cm): slowed (the clock
    runs behind real time), no contact, and the goal reached."""
    from sparsectl import Tick
    from sparsectl.plugins.grasp.roadmap.planner import PRMPlanner
    from sparsectl.plugins.robots.aubo_i5 import AuboI5

    with AuboI5() as arm:
        goal = arm.tcp_pose().position.copy()
        goal[2] = 0.72 + 0.015 + 0.02
        plans = {}
        for clearance in ("robot", "off"):
            arm.reset(0)
            prm = PRMPlanner(
                {
                    "goal": goal.tolist(),
                    "clearance": clearance,
                    "settle_s": 0.5,
                    # full joint speed, hard braking: fast enough near the table to be slowed
                    "planning": {"velocity_scale": 1.0, "acceleration": 40.0},
                },
                robot=arm,
                rng=np.random.default_rng(0),
            ).open()
            i = 0
            while not prm.done() and i < 1200:
                cmd = prm.step(Tick(i, i / 60, 1 / 60, [], arm.state()))
                if cmd is not None:
                    arm.apply(cmd)
                arm.step(1 / 60)
                i += 1
            plans[clearance] = {"ticks": i, **prm.metrics(), **arm.metrics()}
            reached = float(np.linalg.norm(arm.tcp_pose().position - goal))
            assert reached < 3e-3, (clearance, reached, prm.metrics())
            prm.close()
    slow, fast = plans["robot"], plans["off"]
    assert slow["status"] == fast["status"] == "arrived"
    assert slow["ticks"] > fast["ticks"] and slow["clearance_limited_steps"] > 0
    assert slow["max_contact_force_n"] == 0.0
    assert not math.isnan(slow["min_clearance_m"])
