"""Scripted grasps of seed 000's two tasks with the DLR/HIT hand: they must really hold.

Power grasp of the water bottle (65 mm x 200 mm, 0.5 kg) standing on the table, and a thumb-index
pinch of the eraser (40 x 20 x 10 mm, 20 g) standing on its long side. Each: close, lift the wrist
10 cm, hold 2.2 s; the grasp monitor must report success (lifted >= 5 cm, held 2 s, slip < 1 cm),
with no finger link above its 10 N contact limit in any physics step (the hand's grip).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sparsectl.geometry import quat_from_rpy
from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand
from sparsectl.types import Pose, RobotCommand

DEG = math.pi / 180


def _close_lift_hold(hand: DlrHitHand, q_open: np.ndarray, q_closed: np.ndarray) -> dict:
    hand.set_joint_targets(q_open)
    hand.step(0.3)
    for k in range(30):  # close over 1 s
        a = (k + 1) / 30
        hand.apply(RobotCommand(joint_targets=(1 - a) * q_open + a * q_closed))
        hand.step(1 / 30)
    hand.step(0.3)
    contacts = hand.state().contacts
    start = hand.wrist_target
    for k in range(60):  # lift 10 cm over 1 s, minimum-jerk as the planners do
        s = (k + 1) / 60
        up = start.position + [0.0, 0.0, 0.1 * s * s * s * (10 - 15 * s + 6 * s * s)]
        hand.apply(RobotCommand(wrist=Pose(up, start.orientation)))
        hand.step(1 / 60)
    hand.step(2.2)
    return {"contacts": contacts, **hand.metrics()}


def _power_grasp() -> tuple[dict, np.ndarray]:
    # bottle centre 115 mm along the hand's x and 53 mm in front of the palm; palm vertical
    bottle = np.array([0.3, 0.0])
    wrist = (bottle[0] - 0.115, bottle[1] - 0.053, 0.80)
    q_open = np.zeros(13)
    q_open[0] = 90 * DEG  # thumb in opposition before the hand closes
    cfg = {
        "wrist_position": wrist,
        "wrist_rpy": (math.pi / 2, 0.0, 0.0),
        "initial_joints": {"thumb_opp": 90 * DEG},
        "scene": {"objects": [{"name": "water_bottle", "position": tuple(bottle)}]},
        "monitor": "water_bottle",
    }
    hand = DlrHitHand(cfg)
    with hand:
        q_closed = q_open.copy()
        for f in range(4):  # every finger to full flexion; the torque limits squeeze
            q_closed[2 + 3 * f] = 85 * DEG
            q_closed[3 + 3 * f] = 65 * DEG
        out = _close_lift_hold(hand, q_open, q_closed)
        final = hand.scene.pose("water_bottle")[0]
    return out, final


def test_power_grasp_lifts_and_holds_the_bottle() -> None:
    out, final = _power_grasp()
    grasp = out["grasp"]
    assert grasp["success"], grasp
    assert grasp["max_lift_m"] > 0.09 and grasp["slip_m"] < 0.01
    assert final[2] > 0.72 + 0.1 + 0.05  # still up in the air, not on the table
    # a power grasp: the thumb and at least two fingers touch
    assert out["contacts"]["thumb"] > 0
    assert sum(out["contacts"][f] > 0 for f in ("index", "middle", "ring")) >= 2
    assert out["clipped_commands"] == 0
    # every flexion joint is driven to its limit, yet no finger link presses above its 10 N
    assert out["time_above_limit_ms"] == 0, out["link_contact_peaks_n"]


def test_simulation_is_deterministic_for_a_seed() -> None:
    """Same seed: the same random scene and bit-identical contact dynamics; another seed differs."""
    cfg = {
        "wrist_position": (0.185, -0.053, 0.80),
        "wrist_rpy": (math.pi / 2, 0.0, 0.0),
        "initial_joints": {"thumb_opp": 90 * DEG},
        "scene": {
            "objects": [{"name": "water_bottle", "position": (0.3, 0.0)}],
            "random_objects": ["eraser", "wooden_block"],
        },
    }

    def run(seed: int) -> tuple[np.ndarray, np.ndarray]:
        with DlrHitHand(cfg) as hand:
            hand.reset(seed)
            q = np.zeros(13)
            q[0] = 90 * DEG
            q[2::3] = 85 * DEG
            hand.set_joint_targets(q)
            hand.step(0.5)
            objects = np.concatenate([hand.scene.pose(k)[0] for k in sorted(hand.scene.bodies)])
            return hand.joint_positions(), objects

    (qa, oa), (qb, ob), (_, oc) = run(3), run(3), run(4)
    np.testing.assert_array_equal(qa, qb)
    np.testing.assert_array_equal(oa, ob)
    assert np.abs(oa - oc).max() > 1e-3


@pytest.mark.parametrize("squeeze", [-0.002, 0.001])
def test_pinch_lifts_the_eraser(squeeze: float) -> None:
    """The eraser standing on its long side (20 mm tall, 10 mm across the pinch, as in the
    sparse-control configs); thumb and index targets ``squeeze`` m from the pinch point, i.e.
    4-7 mm inside its faces. The pinch point is 2 mm above the eraser's centre: the fingertip
    capsules (11 mm radius) then clear the table by 1 mm. Lying flat (10 mm tall) the eraser
    was held only by squeezing its top edges with 20-56 N per fingertip; within the 10 N limit
    it slips out (docs/robots.md)."""
    eraser = np.array([0.3, 0.0, 0.73 + 0.002])  # 2 mm above the standing eraser's centre
    pinch = np.array([0.183, 0.05, -0.09])  # a pinch point the thumb and index share (hand frame)
    hand = DlrHitHand(
        {
            "wrist_position": tuple(eraser - pinch),
            "initial_joints": {"thumb_opp": 90 * DEG},
            "scene": {
                "objects": [
                    {"name": "eraser", "position": (0.3, 0.0), "yaw": math.pi / 2, "stand": "side"}
                ]
            },
            "monitor": "eraser",
        }
    )
    with hand:
        tips = hand.ik.forward(np.zeros(13))
        warm = np.zeros(13)
        warm[0] = 90 * DEG

        def pinch_q(half_gap: float) -> np.ndarray:
            targets = tips.copy()
            targets[1] = pinch + [half_gap, 0, 0]  # index beyond the eraser
            targets[0] = pinch - [half_gap, 0, 0]  # thumb before it
            q, err = hand.ik.solve(targets, warm)
            assert err[2:].max() < 1e-9
            return q

        q_open, q_closed = pinch_q(0.025), pinch_q(squeeze)
        hand.reset_joints(q_open)  # pre-shaped around the eraser
        out = _close_lift_hold(hand, q_open, q_closed)
        forces = hand.contact_forces("eraser")
    grasp = out["grasp"]
    assert grasp["success"], grasp
    assert {"thumb_distal", "index_distal"} <= set(forces)
    assert out["contacts"]["middle"] == 0 and out["contacts"]["ring"] == 0
    assert out["time_above_limit_ms"] == 0, out["link_contact_peaks_n"]


def test_wrist_follows_commanded_pose() -> None:
    with DlrHitHand({"scene": {"table": False}}) as hand:
        target = Pose(np.array([0.1, -0.2, 0.9]), quat_from_rpy((0.3, -0.2, 0.5)))
        hand.apply(RobotCommand(wrist=target))
        hand.step(1.0)
        pos, rot = hand.base_pose()
        np.testing.assert_allclose(pos, target.position, atol=2e-3)
        from sparsectl.geometry import quat_to_matrix

        assert np.abs(rot - quat_to_matrix(target.orientation)).max() < 1e-2
