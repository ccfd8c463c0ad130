"""gesture-pick-place: seed 004's procedure on a simulated AUBO-i5 with the rgbd camera.

The person is scripted at the event level (gesture labels and hand frames), so the run is fast
and exact; configs/leap_aubo_pick_place.yaml runs the same procedure with the Leap stream over
UDP and the gesture classifier.
"""

from __future__ import annotations

import numpy as np
import pytest

from sparsectl.plugin import Tick
from sparsectl.plugins.grasp.gestures.fsm import Selection
from sparsectl.plugins.grasp.gestures.pick_place import GesturePickPlace, pointing_offset
from sparsectl.types import GestureEvent, HandFrameEvent

SCENE = {
    "objects": [
        {"name": "carton", "position": [0.30, -0.15], "yaw": 0.3},
        {"name": "obstacle", "position": [0.30, 0.02]},
    ]
}
TARGET = np.array([0.28, 0.18, 0.72])
DT = 1 / 30


def test_pointing_offset_aims_the_synthetic_hand() -> None:
    from sparsectl.plugins.grasp.gestures.geometry import LeapCalibration, point_on_plane
    from sparsectl.plugins.inputs.leap.synth import Segment, SynthConfig, SyntheticLeap

    cal = LeapCalibration()
    for xy in [(0.3, -0.15), (0.2, 0.25)]:
        off = pointing_offset(xy)
        cfg = SynthConfig(
            script=[Segment(gesture="G1", duration_s=1.0, pitch_deg=-30, offset_mm=off)],
            jitter_mm=(0, 0, 0),
            point_noise_mm=0,
            drop_prob=0,
            angle_noise_deg=0,
        )
        hand = SyntheticLeap(cfg, np.random.default_rng(0)).sample(0).frame.hands[0]  # type: ignore[union-attr]
        tip, dip = hand.joints[1, 4], hand.joints[1, 3]
        spot = point_on_plane(
            cal.point(tip), cal.vector(tip - dip), np.array([0, 0, 1.0]), 0.72, 10
        )
        assert spot is not None
        np.testing.assert_allclose(spot[:2], xy, atol=1e-3)
    with pytest.raises(ValueError, match="does not point at the table"):
        pointing_offset((0.3, 0.0), pitch_deg=20)


def _hand(t: float, down_m: float) -> HandFrameEvent:
    """A fist 20 cm above the Leap, lowered by down_m (device frame: y up)."""
    palm = np.array([0.0, 0.2 - down_m, 0.0])
    tips = palm + np.array([[0.03, 0.0, -0.03]] * 5)
    return HandFrameEvent(t, palm, np.array([0, -1.0, 0]), np.array([0, 0, -1.0]), tips, 1.0, 0.0)


@pytest.fixture(scope="module")
def episode():
    """Selection -> autonomous pick and carry -> mapped lowering -> release -> retreat."""
    from sparsectl.plugins.perception.rgbd import RGBD
    from sparsectl.plugins.robots.aubo_i5 import AuboI5

    robot = AuboI5({"scene": SCENE, "monitor": "carton"}, rng=np.random.default_rng(0)).open()
    seer = RGBD({}, robot=robot, rng=np.random.default_rng(1)).open()
    planner = GesturePickPlace(
        {
            "k": 0.5,
            "limits": {"workspace_min": [-0.3, -0.5, 0.74], "workspace_max": [0.55, 0.5, 1.3]},
        },
        robot=robot,
        perception=seer,
        rng=np.random.default_rng(2),
    ).open()
    est = seer.estimate(0.0)
    log: dict = {"obstacle_contacts": 0, "phases_at": {}, "paused_clock": None}
    gesture, lowered, t_map = "G8", 0.0, None
    t = 0.0
    for i in range(int(40 / DT)):
        t = i * DT
        events: list = []
        if i == 0:
            events.append(GestureEvent(t, "G8"))
        if i == 1:
            planner.on_selection(Selection(np.array([0.31, -0.14, 0.72]), TARGET, 0.0, 0.0))
        if planner.phase == "carry" and log["paused_clock"] is None:
            # the hand leaves view for 0.5 s mid-carry: the arm must hold
            events.append(GestureEvent(t, "G21"))
            clock = planner._clock
            for _ in range(int(0.5 / DT)):
                planner.step(Tick(i, t, DT, events, robot.state(), est))
                robot.step(DT)
                events = []
            log["paused_clock"] = (clock, planner._clock)
            events.append(GestureEvent(t, "G8"))
        if planner.phase == "await_mapping" and gesture == "G8":
            gesture, t_map = "G2", t
            events.append(GestureEvent(t, "G2"))
        if gesture == "G2":
            if t - t_map > 0.5:
                lowered = min(0.21, lowered + 0.1 * DT)  # 10 cm/s hand speed
            events.append(_hand(t, lowered))
            if lowered >= 0.21 and t - t_map > 3.5:
                gesture = "G4"
                events.append(GestureEvent(t, "G4"))
        cmd = planner.step(Tick(i, t, DT, events, robot.state(), est))
        if cmd is not None:
            robot.apply(cmd)
        robot.step(DT)
        log["obstacle_contacts"] += sum(1 for c in robot.contacts() if c["other"] == "obstacle")
        log["phases_at"].setdefault(planner.phase, t)
        if planner.done():
            break
    log["metrics"] = planner.metrics()
    log["robot"] = robot.metrics()
    yield log
    planner.close()
    seer.close()
    robot.close()


def test_every_phase_in_order(episode) -> None:  # type: ignore[no-untyped-def]
    m = episode["metrics"]
    order = [p["to"] for p in m["phases"]]
    assert order == [
        "to_pregrasp",
        "approach",
        "close",
        "lift",
        "carry",
        "await_mapping",
        "mapping",
        "release",
        "retreat",
        "done",
    ], m["failures"]
    assert all(p["status"] == "ok" for p in m["plans"])


def test_object_placed_at_the_target_upright(episode) -> None:  # type: ignore[no-untyped-def]
    out = episode["metrics"]["outcome"]
    assert out["success"], out
    assert out["error_to_indicated_m"] < 0.02 and out["tilt_deg"] < 5
    assert episode["robot"]["grasp"]["success"]  # lifted and held by the gripper (monitor)
    assert episode["obstacle_contacts"] == 0


def test_no_contact_above_the_limit_in_any_substep(episode) -> None:  # type: ignore[no-untyped-def]
    """The grip squeezes at its closed-loop 8 N, the placing stops the carton at the stand-off:
    nothing the arm touches feels more than 10 N in any physics substep."""
    robot, m = episode["robot"], episode["metrics"]
    assert robot["max_contact_force_n"] <= 10.0 and robot["time_above_limit_ms"] == 0
    assert robot["max_contact_force_n"] > 5.0  # the grip was measured
    assert robot["force_stops"] == 0
    assert m["clearance_limited_steps"] > 0  # the carried carton slowed down near the table


def test_path_shares_and_the_pause(episode) -> None:  # type: ignore[no-untyped-def]
    m = episode["metrics"]
    assert 0.6 < m["autonomous_fraction"] < 1.0
    assert m["mapped_path_m"] == pytest.approx(0.1, abs=0.03)  # the mapped lowering
    before, after = episode["paused_clock"]
    assert after == pytest.approx(before)  # no hand: the carry did not advance
    assert m["paused_ticks"] > 0


def test_no_object_at_the_spot_is_reported_and_held() -> None:
    from sparsectl.plugins.perception.rgbd import RGBD
    from sparsectl.plugins.robots.aubo_i5 import AuboI5

    with AuboI5({"scene": SCENE}, rng=np.random.default_rng(0)) as robot:
        with (
            RGBD({}, robot=robot) as seer,
            GesturePickPlace({}, robot=robot, perception=seer) as planner,
        ):
            est = seer.estimate(0.0)
            q0 = robot.joint_positions()
            planner.step(Tick(0, 0.0, DT, [GestureEvent(0.0, "G8")], robot.state(), est))
            planner.on_selection(Selection(np.array([0.0, 0.4, 0.72]), TARGET, 0.0, 0.0))
            for i in range(1, 10):
                cmd = planner.step(Tick(i, i * DT, DT, [], robot.state(), est))
                assert cmd is None
                robot.step(DT)
            assert planner.phase == "idle"
            assert planner.metrics()["failures"] == ["no object perceived at the pointed spot"]
            np.testing.assert_allclose(robot.joint_positions(), q0, atol=2e-3)
