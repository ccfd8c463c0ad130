"""Seed 004's mode state machine (Fig. 9) and the gesture-mapping planner."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sparsectl import GestureEvent, HandFrameEvent, Pose, Tick
from sparsectl.plugins.grasp.gestures.fsm import ModeFSM, Selection
from sparsectl.plugins.grasp.gestures.mapping import GestureMapping
from sparsectl.plugins.robots.bullet.proximity import ApproachLimit


def run(fsm: ModeFSM, script: list[tuple[str, float, Any]], dt: float = 0.05) -> list[str]:
    """Feed (gesture, duration, pointed) pieces; return the states visited (deduplicated)."""
    t = getattr(fsm, "_t_test", 0.0)  # continue the clock across calls
    states = [fsm.state]
    for gesture, dur, pointed in script:
        for _ in range(round(dur / dt)):
            fsm.step(t, gesture, None if pointed is None else np.asarray(pointed, float))
            if fsm.state != states[-1]:
                states.append(fsm.state)
            t += dt
    fsm._t_test = t  # type: ignore[attr-defined]
    return states


def test_recognition_to_mapping_and_back() -> None:
    fsm = ModeFSM()
    assert run(
        fsm, [("G5", 0.5, None), ("G2", 0.5, None), ("G1", 0.5, None), ("G3", 0.5, None)]
    ) == ["recognition", "mapping", "recognition"]
    kinds = [(t.source, t.target, t.gesture) for t in fsm.transitions]
    assert kinds == [("recognition", "mapping", "G2"), ("mapping", "recognition", "G3")]


def test_indication_object_then_target_with_dwell() -> None:
    got: list[Selection] = []
    fsm = ModeFSM(dwell_s=1.0, dwell_radius=0.03)
    fsm.on_selection.append(got.append)
    obj, target = [0.3, 0.1, 0.72], [0.5, -0.2, 0.72]
    states = run(
        fsm,
        [
            ("G1", 0.5, [0.0, 0.0, 0.72]),
            ("G1", 0.6, [0.1, 0.0, 0.72]),
            ("G1", 1.2, obj),
            ("G1", 1.2, target),
            ("G5", 0.2, None),
        ],
    )
    assert states == ["indicative", "recognition"] or states[:2] == ["recognition", "indicative"]
    assert len(got) == 1
    np.testing.assert_allclose(got[0].object_point, obj)
    np.testing.assert_allclose(got[0].target_point, target)
    actions = [t.target for t in fsm.transitions if t.kind == "action"]
    assert actions == ["confirm_object", "confirm_target"]
    assert fsm.state == "recognition"


def test_dwell_needs_a_still_spot() -> None:
    fsm = ModeFSM(dwell_s=1.0, dwell_radius=0.03)
    # the spot wanders 5 cm every 0.5 s: never confirmed
    t = 0.0
    for i in range(80):
        fsm.step(t, "G1", np.array([0.05 * (i // 10), 0.0, 0.72]))
        t += 0.05
    assert fsm.object_point is None
    # a pause with another gesture restarts the dwell
    fsm2 = ModeFSM(dwell_s=1.0)
    run(fsm2, [("G1", 0.8, [0.3, 0, 0.72]), ("G7", 0.1, None), ("G1", 0.8, [0.3, 0, 0.72])])
    assert fsm2.object_point is None
    run(fsm2, [("G1", 0.5, [0.3, 0, 0.72])])
    assert fsm2.object_point is not None


def test_no_hand_holds_and_resumes() -> None:
    fsm = ModeFSM()
    run(fsm, [("G2", 0.2, None)])
    assert fsm.state == "mapping"
    fsm.reanchor = False
    run(fsm, [("G21", 0.5, None)])
    assert fsm.state == "hold"
    run(fsm, [("G7", 0.1, None)])
    assert fsm.state == "mapping" and fsm.reanchor  # back, with the hand re-anchored


def test_time_in_hold_does_not_count_towards_a_dwell() -> None:
    fsm = ModeFSM(dwell_s=1.0)
    run(fsm, [("G1", 0.6, [0.3, 0, 0.72]), ("G21", 2.0, None), ("G1", 0.2, [0.3, 0, 0.72])])
    assert fsm.state == "indicative" and fsm.object_point is None
    run(fsm, [("G1", 1.0, [0.3, 0, 0.72])])
    assert fsm.object_point is not None


def test_g4_opens_gripper_as_an_action() -> None:
    fsm = ModeFSM()
    acts = fsm.step(0.0, "G4")
    assert acts == ["open_gripper"] and fsm.state == "recognition"
    assert fsm.step(0.05, "G4") == []  # once per showing
    fsm.step(0.1, "G5")
    assert fsm.step(0.15, "G4") == ["open_gripper"]
    fsm.step(0.1, "G21")
    assert fsm.step(0.2, "G21") == []  # not in hold


def test_g3_cancels_indication() -> None:
    fsm = ModeFSM(dwell_s=0.2)
    run(fsm, [("G1", 0.5, [0.3, 0, 0.72])])
    assert fsm.object_point is not None
    run(fsm, [("G3", 0.1, None)])
    assert fsm.state == "recognition" and fsm.object_point is None


# --------------------------------------------------------------------------- the planner


class FakeArm:
    """An end effector that follows commanded wrist poses exactly, one tick late, above a
    table plane it knows (its clearance is the height above it)."""

    approach = ApproachLimit()

    def __init__(self, lag: float = 0.0, table_z: float = 0.72) -> None:
        self.lag = lag  # first-order lag: the arm covers (1 - lag) of the way each tick
        self.pos = np.array([0.4, 0.0, 0.9])
        self.quat = np.array([1.0, 0, 0, 0])
        self.force = 0.0
        self.table_z = table_z

    def clearance(self) -> list[dict[str, Any]]:
        d = float(self.pos[2] - self.table_z)
        if d > self.approach.radius:
            return []
        where = self.pos.copy()
        return [
            {
                "distance": d,
                "normal": np.array([0, 0, 1.0]),
                "position": where,
                "link": "tool",
                "other": "table",
            }
        ]

    def tcp_pose(self) -> Pose:
        return Pose(self.pos.copy(), self.quat.copy())

    def contacts(self) -> list[dict[str, Any]]:
        if self.force <= 0:
            return []
        return [{"link": "finger", "force": self.force, "normal": np.array([0, 0, 1.0])}]

    def apply(self, cmd: Any) -> None:
        if cmd is not None and cmd.wrist is not None:
            self.pos = self.lag * self.pos + (1 - self.lag) * cmd.wrist.position
            self.quat = cmd.wrist.orientation.copy()


def hand(t: float, palm: list[float], tip_dir: list[float] | None = None) -> HandFrameEvent:
    tips = np.full((5, 3), np.nan)
    joints = np.full((5, 4, 3), np.nan)
    p = np.asarray(palm, float)
    if tip_dir is not None:
        d = np.asarray(tip_dir, float) / np.linalg.norm(tip_dir)
        joints[1, 1] = p + np.array([0, 0, -0.04])  # mcp
        joints[1, 3] = joints[1, 1] + 0.06 * d  # dip
        tips[1] = joints[1, 3] + 0.02 * d
    return HandFrameEvent(
        t=t,
        palm_position=p,
        palm_normal=np.array([0, -1.0, 0]),
        direction=np.array([0, 0, -1.0]),
        fingertips=tips,
        joints=joints,
    )


def drive(
    planner: GestureMapping,
    arm: FakeArm,
    frames: list[tuple[str, list[float]]],
    dt: float = 1 / 60,
    tip_dir: list[float] | None = None,
) -> list[Any]:
    cmds = []
    for i, (g, palm) in enumerate(frames):
        t = i * dt
        tick = Tick(i, t, dt, events=[hand(t, palm, tip_dir), GestureEvent(t=t, gesture=g)])
        cmd = planner.step(tick)
        arm.apply(cmd)
        cmds.append(cmd)
    return cmds


@pytest.mark.parametrize("lag", [0.0, 0.5])
def test_planner_maps_a_circle_and_reports_tracking(lag: float) -> None:
    arm = FakeArm(lag)
    planner = GestureMapping({"k": 1.5, "limits": {"max_speed": 2.0}}, robot=arm).open()
    n = 240
    circle = [
        [0.04 * np.cos(2 * np.pi * i / n), 0.2, 0.04 * np.sin(2 * np.pi * i / n)]
        for i in range(n + 1)
    ]
    drive(planner, arm, [("G2", circle[0])] * 5 + [("G2", p) for p in circle])
    m = planner.metrics()
    assert m["state"] == "mapping"
    assert m["tracking_command_rms_m"] < 1e-9  # nothing clipped: exactly the scaled hand path
    step = 1.5 * 2 * np.pi * 0.04 / n  # the scaled path's advance per tick
    if lag == 0.0:
        assert m["tracking_arm_max_m"] < 1e-9
        # the arm closed the circle (radius 6 cm in the world's y-x plane)
        assert np.linalg.norm(arm.pos - np.array([0.4, 0.0, 0.9])) < 1e-9
    else:
        # a first-order lag of 0.5 trails the path by lag / (1 - lag) steps in steady state
        assert m["tracking_arm_rms_m"] == pytest.approx(step, rel=0.1)


def test_planner_holds_last_command_without_hand() -> None:
    arm = FakeArm()
    planner = GestureMapping(robot=arm).open()
    cmds = drive(planner, arm, [("G2", [0, 0.2, 0]), ("G2", [0.02, 0.2, 0])])
    held = planner.step(Tick(2, 0.05, 1 / 60, events=[GestureEvent(t=0.05, gesture="G21")]))
    assert planner.fsm.state == "hold"
    assert held is cmds[-1]
    # the hand comes back 10 cm away: no jump
    cmds = drive(planner, arm, [("G2", [0.12, 0.2, 0]), ("G2", [0.12, 0.2, 0])])
    np.testing.assert_allclose(cmds[-1].wrist.position, held.wrist.position, atol=1e-12)


def test_planner_open_gripper_and_force_limit() -> None:
    arm = FakeArm()
    planner = GestureMapping(robot=arm).open()
    cmds = drive(planner, arm, [("G4", [0, 0.2, 0])])
    assert cmds[-1].gripper == pytest.approx(0.085)
    drive(planner, arm, [("G2", [0, 0.2, 0])])
    arm.force = 12.0  # pressing on the table
    z0 = arm.pos[2]
    drive(planner, arm, [("G2", [0, 0.2 - 0.005 * i, 0]) for i in range(10)])
    # the hand pressed 4.5 cm further; the tool backed off 3 mm from where it touched, once
    assert arm.pos[2] == pytest.approx(z0 + 0.003)
    assert planner.metrics()["force_limited_steps"] >= 9
    # the hand lifts: released, and the tool follows it up
    drive(planner, arm, [("G2", [0, 0.155 + 0.005 * i, 0]) for i in range(1, 5)])
    assert arm.pos[2] > z0 + 0.003


def test_planner_indicates_object_and_target() -> None:
    arm = FakeArm()
    planner = GestureMapping({"dwell_s": 0.5, "table_z": 0.72}, robot=arm).open()
    # the finger points down-forward: Leap (0, -1, -1) -> world (-1, 0, -1)/sqrt2
    frames = [("G1", [0.0, 0.2, 0.0])] * 60 + [("G1", [0.1, 0.2, 0.0])] * 60
    drive(planner, arm, frames, tip_dir=[0, -1, -1])
    (sel,) = planner.reported
    # palm (0, .2, 0) -> world (.55, 0, .92); mcp 4 cm ahead (Leap -z = world -x), the finger
    # 8 cm long along (-1, 0, -1)/sqrt2: the ray from the tip meets z = .72 as far ahead as down
    tip_w = np.array([0.55 - 0.04 - 0.08 / np.sqrt(2), 0.0, 0.92 - 0.08 / np.sqrt(2)])
    expect = tip_w + (tip_w[2] - 0.72) * np.array([-1, 0, -1])
    np.testing.assert_allclose(sel["object"], expect, atol=1e-4)
    np.testing.assert_allclose(sel["target"], expect + [0, 0.1, 0], atol=1e-4)
    assert planner.fsm.state == "recognition"
    # both confirmations are shown (the flashing red ring of Fig. 10b)
    assert [k for _, _, k in planner._flash] == ["confirm_object", "confirm_target"]


def test_dropped_frames_do_not_restart_the_dwell() -> None:
    arm = FakeArm()
    planner = GestureMapping({"dwell_s": 0.5, "table_z": 0.72}, robot=arm).open()
    dt = 1 / 60
    for i in range(60):  # every third tick has no new frame (a dropped frame)
        t = i * dt
        events = [GestureEvent(t=t, gesture="G1")]
        if i % 3:
            events.append(hand(t, [0.0, 0.2, 0.0], [0, -1, -1]))
        planner.step(Tick(i, t, dt, events=events))
    assert planner.fsm.object_point is not None
    # a frame that stays away longer than reuse_hand_s does restart it
    planner2 = GestureMapping(
        {"dwell_s": 0.5, "table_z": 0.72, "reuse_hand_s": 0.0}, robot=arm
    ).open()
    for i in range(60):
        t = i * dt
        events = [GestureEvent(t=t, gesture="G1")]
        if i % 3:
            events.append(hand(t, [0.0, 0.2, 0.0], [0, -1, -1]))
        planner2.step(Tick(i, t, dt, events=events))
    assert planner2.fsm.object_point is None


def test_contact_normals_of_either_sign_block_the_way_in() -> None:
    class IntoSurface(FakeArm):
        """Reports the table's normal pointing into the table (as the aubo-i5 does)."""

        def contacts(self) -> list[dict[str, Any]]:
            below = self.pos - np.array([0, 0, 0.08])  # the jaw tips on the table
            return [
                {
                    "link": "jaw",
                    "force": self.force,
                    "normal": np.array([0, 0, -1.0]),
                    "position": below,
                }
            ]

    arm = IntoSurface()
    planner = GestureMapping(robot=arm).open()
    drive(planner, arm, [("G2", [0, 0.2, 0])])
    arm.force = 12.0
    z0 = arm.pos[2]
    drive(planner, arm, [("G2", [0, 0.2 - 0.005 * i, 0]) for i in range(10)])
    assert arm.pos[2] == pytest.approx(z0 + 0.003)  # not pushed in, nor dragged down
    drive(planner, arm, [("G2", [0, 0.155 + 0.005 * i, 0]) for i in range(1, 5)])
    assert arm.pos[2] > z0 + 0.003  # the way out stays free


@pytest.mark.parametrize(
    "fields, needs",
    [
        ({}, ("contacts", "tool-pose", "proximity", "scene")),
        ({"ee_link": "flange"}, ("contacts", "link-poses", "proximity", "scene")),
        ({"table_z": 0.7}, ("contacts", "tool-pose", "proximity")),
        ({"table_z": 0.7, "clearance": "off"}, ("contacts", "tool-pose")),
    ],
)
def test_the_config_declares_what_it_needs_of_the_robot(fields, needs):
    cfg = GestureMapping.Config.model_validate({"type": "gesture-mapping", **fields})
    assert GestureMapping.robot_capabilities(cfg) == needs


def test_a_robot_without_contacts_or_a_tool_pose_is_refused_at_validation():
    """The force limit needs the robot's contacts: a robot without them is refused, not run
    without the limit."""
    from sparsectl import config
    from sparsectl.config import ConfigError
    from sparsectl.plugins.inputs.leap.plugin import LeapInput
    from sparsectl.testing.doubles import doubles_registry

    reg = doubles_registry(GestureMapping, LeapInput)
    doc = {
        "input": {"type": "leap"},
        "robot": {"type": "point-robot"},
        "grasp": {"type": "gesture-mapping", "table_z": 0.7},
    }
    with pytest.raises(ConfigError) as info:
        config.validate(doc, source="c.yaml", registry=reg)
    messages = sorted(p.message for p in info.value.problems)
    assert len(messages) == 3, messages
    assert "needs a robot with contacts (contact_forces, contacts)" in messages[0]
    assert "needs a robot with proximity (approach, clearance)" in messages[1]
    assert "needs a robot with tool-pose (tcp_pose)" in messages[2]


def test_a_non_finite_hand_sample_never_reaches_the_robot() -> None:
    arm = FakeArm()
    planner = GestureMapping({}, robot=arm).open()
    still = [0.0, 0.2, 0.0]
    frames = [("G2", still)] * 5 + [("G2", [np.nan, 0.2, 0.0])] + [("G2", still)] * 5
    cmds = drive(planner, arm, frames)
    assert planner.metrics()["rejected_commands"] == 1
    for c in cmds:
        assert np.all(np.isfinite(c.wrist.position)) and np.all(np.isfinite(c.wrist.orientation))
    np.testing.assert_allclose(cmds[5].wrist.position, cmds[4].wrist.position)  # the arm holds
    np.testing.assert_allclose(arm.pos, [0.4, 0.0, 0.9])


def test_the_hand_cannot_drive_the_tool_into_a_known_table() -> None:
    """The fist goes down 40 cm at 30 cm/s; the table is 18 cm below the tool: the command
    slows by the curve and stops at the stand-off, then follows the hand back up at once."""
    arm = FakeArm()
    planner = GestureMapping({"limits": {"workspace_min": [-1, -1, 0.0]}}, robot=arm).open()
    n = 80
    down = [[0.0, 0.2 - 0.4 * (k + 1) / n, 0.0] for k in range(n)]
    up = [[0.0, -0.2 + 0.001 * (k + 1), 0.0] for k in range(3)]
    frames = [("G2", [0.0, 0.2, 0.0])] * 3 + [("G2", p) for p in down + up]
    cmds = drive(planner, arm, frames)
    z = np.array([c.wrist.position[2] for c in cmds[:-3]])
    assert z.min() == pytest.approx(0.72 + arm.approach.standoff)
    # the approach speed never exceeded the curve at the clearance before the step
    for a, b in zip(z, z[1:], strict=False):
        assert a - b <= arm.approach.speed(a - 0.72) / 60 + 1e-12
    m = planner.metrics()
    assert m["clearance_clamped_steps"] > 0 and m["clearance_limited_steps"] > 0
    assert cmds[-1].wrist.position[2] == pytest.approx(z.min() + 0.003)  # 3 mm up: free


def test_without_a_robot_the_table_is_the_default_scenes():
    assert GestureMapping().open().table_height() == 0.72
    assert GestureMapping({"table_z": 0.8}).open().table_height() == 0.8
