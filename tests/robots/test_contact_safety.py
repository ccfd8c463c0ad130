"""Contact safety of the AUBO i5 (issue 18): the contact force measured in every substep, the
tool's clearance to the scene, the approach limit curve, the closed-loop grip, bad configs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sparsectl.geometry import matrix_to_quat
from sparsectl.plugins.robots.aubo_i5 import AuboI5
from sparsectl.plugins.robots.bullet.proximity import ApproachLimit
from sparsectl.types import Pose, RobotCommand

DOWN = matrix_to_quat(AuboI5.DOWN)
TABLE_Z = 0.72
TIP_BELOW_TCP = 0.015  # the TCP is 15 mm above the jaw tips


def _lower(arm: AuboI5, tcp_z: float, speed: float = 0.05) -> None:
    """The TCP straight down (or up) to ``tcp_z`` at ``speed``, commanded at 60 Hz."""
    p = arm.tcp_pose().position.copy()
    n = max(1, int(abs(p[2] - tcp_z) / speed * 60))
    for k in range(n):
        z = p[2] + (tcp_z - p[2]) * (k + 1) / n
        arm.apply(RobotCommand(wrist=Pose(np.array([p[0], p[1], z]), DOWN)))
        arm.step(1 / 60)


def test_the_meter_reads_every_substep_as_pybullet_reports_it() -> None:
    """Pressed into the table (commanded 2 mm below it, no planner to stop it): every substep's
    peak is the largest per-(link, body) sum of PyBullet's normal forces, and the time above the
    limit is the count of such substeps times the physics step."""
    with AuboI5({"stop_margin": 1.0}) as arm:
        arm.set_gripper(0.0)
        arm.step(1.0)
        _lower(arm, TABLE_Z + TIP_BELOW_TCP + 0.01)
        arm.step(0.5)
        assert arm.metrics()["max_contact_force_n"] == 0.0  # 1 cm above: nothing touched
        p = arm.tcp_pose().position
        arm.apply(RobotCommand(wrist=Pose(p - [0, 0, 0.012], DOWN)))
        above = 0
        for _ in range(240):
            arm.step()  # one substep
            sums: dict = {}
            for c in arm.sim.getContactPoints(bodyA=arm.body):
                if c[2] != arm.body:
                    sums[(c[3], c[2])] = sums.get((c[3], c[2]), 0.0) + c[9]
            want = max(sums.values(), default=0.0)
            assert arm._meter.peak == pytest.approx(want, abs=1e-9)
            above += want > 10.0
        m = arm.metrics()
    assert above > 0  # a position servo commanded into the table presses far past 10 N
    assert m["substeps_above_limit"] == above
    assert m["time_above_limit_ms"] == pytest.approx(above / 240 * 1e3, abs=1e-3)
    assert m["contact_limit_n"] == 10.0 and m["max_contact_force_n"] > 10.0


def test_clearance_is_the_jaw_tips_height_above_the_table() -> None:
    with AuboI5({"scene": {"objects": [{"name": "drink_can", "position": [0.3, 0.3]}]}}) as arm:
        arm.step(0.5)
        tips = arm.tcp_pose().position[2] - TIP_BELOW_TCP
        table = [c for c in arm.clearance() if c["other"] == "table"]
        assert {c["link"] for c in table} == {"jaw_left", "jaw_right"}
        for c in table:
            assert c["distance"] == pytest.approx(tips - TABLE_Z, abs=1e-4)
            np.testing.assert_allclose(c["normal"], [0, 0, 1], atol=1e-6)
        # the can is 0.3 m away: beyond the 0.25 m radius the curve looks
        assert all(c["other"] != "drink_can" for c in arm.clearance())


def test_the_approach_curve() -> None:
    curve = ApproachLimit(contact_speed=0.005, deceleration=1.0, standoff=0.002, max_speed=0.5)
    assert curve.speed(0.0) == curve.speed(0.002) == 0.005
    assert curve.speed(0.052) == pytest.approx(math.sqrt(0.005**2 + 2 * 1.0 * 0.05))
    assert curve.speed(1.0) == 0.5
    # a point braking at the curve's deceleration from speed(d) arrives at the contact speed
    d, v, h = 0.1, curve.speed(0.1), 1e-5
    while d > 0.002:
        v = max(0.0, v - 1.0 * h)
        d -= v * h
        assert v <= curve.speed(d) + 1e-3


def test_the_grip_force_is_closed_loop_and_a_held_can_is_not_a_surface() -> None:
    cfg = {
        "scene": {"objects": [{"name": "drink_can", "position": (0.15, 0.0)}]},
        "monitor": "drink_can",
        "grip_force": 6.0,
    }
    with AuboI5(cfg) as arm:
        can = arm.scene.pose("drink_can")[0]
        _lower(arm, arm.tcp_pose().position[2])  # settle
        p = arm.tcp_pose().position
        for k in range(100):  # over the can, then down around its upper 42 mm
            arm.apply(RobotCommand(wrist=Pose(p + (can + [0, 0, 0.15] - p) * (k + 1) / 100, DOWN)))
            arm.step(1 / 50)
        _lower(arm, can[2] + 0.03)
        arm.set_gripper(0.0)
        arm.step(1.5)
        jaws = arm.contact_forces("drink_can")
        held = arm.clearance()
        _lower(arm, can[2] + 0.12)
        arm.step(2.0)
        m = arm.metrics()
    assert m["grasp"]["success"], m["grasp"]
    # each jaw squeezes with the 6 N asked for, measured, not the 10 N drive cap
    assert set(jaws) == {"jaw_left", "jaw_right"}
    for f in jaws.values():
        assert f == pytest.approx(6.0, abs=0.6)
    assert m["max_contact_force_n"] <= 6.0 * 1.15 and m["time_above_limit_ms"] == 0
    # held between both jaws, the can is part of the tool: its own clearance is reported
    assert all(c["other"] != "drink_can" for c in held)
    assert any(c["link"] == "held:drink_can" and c["other"] == "table" for c in held)


@pytest.mark.parametrize(
    "robot, message",
    [
        ({"type": "aubo-i5", "force_limit": 0}, "force_limit"),
        ({"type": "aubo-i5", "force_limit": -5}, "force_limit"),
        ({"type": "aubo-i5", "grip_force": 12}, "grip_force 12.0 N exceeds force_limit 10.0 N"),
        ({"type": "aubo-i5", "approach": {"contact_speed": 0}}, "contact_speed"),
        ({"type": "bionic-arm", "arm_force_limit": 0}, "arm_force_limit"),
        ({"type": "dlr-hit-hand", "palm_force_limit": -1}, "palm_force_limit"),
        ({"type": "dlr-hit-hand", "link_force_limit": 0}, "link_force_limit"),
    ],
)
def test_a_bad_force_limit_is_a_one_line_config_error(robot: dict, message: str) -> None:
    from sparsectl import config
    from sparsectl.config import ConfigError

    grasp = {"type": "prm", "goal": [0.2, 0.0, 1.0]} if robot["type"] == "aubo-i5" else None
    doc = {"robot": robot, "grasp": grasp or {"type": "posture"}}
    with pytest.raises(ConfigError) as info:
        config.validate(doc, source="c.yaml")
    problems = info.value.problems
    assert len(problems) == 1, problems
    assert message in str(problems[0]) and "\n" not in problems[0].message


@pytest.mark.parametrize("compliant", [True, False])
def test_a_box_pushed_into_the_tool_is_yielded_to(compliant: bool) -> None:
    """A carton pushed sideways into the still tool through a 200 N/m spring whose far end moves
    at 1 cm/s (a person pushing it): with the admittance the commanded pose yields along the F/T
    sensor's force and the contact stays under 10 N in every substep, no protective stop; stiff,
    the push builds past the limit and only the protective stop answers."""
    scene = {"objects": [{"name": "carton", "position": [0.10, 0.25]}]}
    with AuboI5({"admittance": {"enabled": compliant}, "scene": scene}) as arm:
        arm.set_gripper(0.0)
        arm.step(1.0)
        tool = np.array([0.10, 0.15, TABLE_Z + 0.05])
        start = arm.tcp_pose().position.copy()
        for k in range(120):
            arm.apply(RobotCommand(wrist=Pose(start + (tool - start) * (k + 1) / 120, DOWN)))
            arm.step(1 / 60)
        arm.step(1.0)
        assert arm.metrics()["max_contact_force_n"] == 0.0
        box = arm.scene.bodies["carton"]
        hand = arm.sim.getBasePositionAndOrientation(box)[0][1]
        for _ in range(12 * 60):  # 12 s: the spring's end goes 7 cm past the first touch
            arm.apply(RobotCommand(wrist=Pose(tool, DOWN)))
            for _ in range(4):
                hand -= 0.01 / 240
                pos = arm.sim.getBasePositionAndOrientation(box)[0]
                push = max(0.0, 200.0 * (pos[1] - hand))
                arm.sim.applyExternalForce(box, -1, [0, -push, 0], pos, arm.sim.WORLD_FRAME)
                arm.step()
        m = arm.metrics()
        moved = tool[1] - arm.tcp_pose().position[1]
    if compliant:
        assert m["max_contact_force_n"] <= 10.0 and m["time_above_limit_ms"] == 0, m
        assert m["force_stops"] == 0 and moved > 0.01  # it gave way along the push
    else:
        assert m["max_contact_force_n"] > 10.0 and m["force_stops"] > 0, m
