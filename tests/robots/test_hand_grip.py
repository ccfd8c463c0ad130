"""The DLR/HIT hand's grip within its 10 N link limit (issue 18): joint limits that hold, and
finger motors whose torque and speed follow the levers and distances of what they touch."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest

from sparsectl.geometry import quat_from_rpy
from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand
from sparsectl.types import Pose

DEG = math.pi / 180


def test_the_joint_limits_hold_with_the_motors_off() -> None:
    """Palm up under gravity with every motor off, each joint rests within its limits (before
    the armature the opposition joint spun to tens of radians and the phalanges passed their
    limits by up to 0.3 rad)."""
    with DlrHitHand({"wrist_rpy": (math.pi, 0.0, 0.0)}) as hand:
        for jid in hand._act_ids:
            pb.setJointMotorControl2(
                hand.body, jid, pb.VELOCITY_CONTROL, force=0, physicsClientId=hand.client_id
            )
        hand.step(2.0)
        q = hand.joint_positions()
        lim = hand.joint_limits
        assert np.all(q >= lim[:, 0] - 0.01) and np.all(q <= lim[:, 1] + 0.01), q
        moved = np.abs(q).max()
        assert moved > 0.2  # gravity really moved them (onto their limits)


def _index_onto_the_obstacle(config: dict) -> tuple[dict, float, float]:
    """Palm down, the index flexing from straight towards a static box under its middle
    phalanx, the target far beyond the touch; gravity off, so the only force is the grip's.
    Returns the metrics, the contact force after 1 s and the proximal joint's peak speed."""
    cfg = {
        "gravity": 0.0,
        "scene": {"objects": [{"name": "obstacle", "position": [0.3, -0.15]}]},
        **config,
    }
    with DlrHitHand(cfg) as hand:
        quat = quat_from_rpy((0.0, 0.0, 0.0))
        # the box top (0.97 m) 5 cm below the knuckles, under the index's middle phalanx
        origin = np.array([0.3 - 0.12, -0.15 - 0.0375, 0.97 + 0.05])
        hand.sim.resetBasePositionAndOrientation(hand.body, origin.tolist(), quat.tolist())
        hand.set_wrist_pose(Pose(origin, quat))
        hand.reset_joints(np.zeros(13))
        hand.step(0.2)
        i = hand.joint_names.index("index_prox")
        target = np.zeros(13)
        target[i] = 1.2
        hand.set_joint_targets(target)
        top = 0.0
        for _ in range(int(round(1.0 / hand.config.time_step))):
            hand.step()
            top = max(top, abs(hand.joint_velocities()[i]))
        force = sum(hand.contact_forces("obstacle").values())
        return hand.metrics(), force, top


@pytest.mark.parametrize("time_step", [1 / 120, 1 / 240])
def test_a_finger_closing_onto_a_box_touches_and_presses_within_its_limit(
    time_step: float,
) -> None:
    """With the grip, the touch and the press stay under 10 N (the press about the grip's
    3 N); without it the rated 2.5 N m presses the same box with more than 10 N."""
    m, force, top = _index_onto_the_obstacle({"time_step": time_step})
    assert m["time_above_limit_ms"] == 0, m["link_contact_peaks_n"]
    assert 0.5 * 3.0 <= force <= 1.5 * 3.0  # the proximal joint alone presses its 3 N
    assert m["grip_torque_limited_steps"] > 0 and m["grip_speed_limited_steps"] > 0
    assert top > 2.5  # it closed at its rated speed until the last millimetres
    assert m["grip_min_torque_nm"]["index_prox"] < 0.3
    m, force, _ = _index_onto_the_obstacle({"time_step": time_step, "grip": {"enabled": False}})
    assert m["max_contact_force_n"] > 10.0 and force > 10.0
    assert "grip_force_n" not in m


def test_the_grip_forces_are_per_finger_and_in_the_metrics() -> None:
    hand = DlrHitHand({})
    grip = hand.config.grip
    assert grip.force == 3.0 and grip.finger_force == {"thumb": 4.0}
    assert grip.opposing == {"thumb": 5.0}
    with hand:
        m = hand.metrics()
        assert m["grip_force_n"]["thumb_prox"] == 4.0 and m["grip_force_n"]["ring_mid"] == 3.0
        assert set(m["grip_force_n"]) == set(hand.grip_joints)
        # nothing near: every motor at its rating
        np.testing.assert_array_equal(hand._efforts, [j.effort for j in hand.model.actuated_joints])


def test_the_thumb_presses_as_hard_as_the_fingers_it_opposes() -> None:
    """An opposing finger (the thumb) presses a body with its 4 N per other finger near it, at
    most 5 N: balanced against the index alone (a pinch), up to its most against two or more
    (a wrap). The fingers' own joints keep their 3 N. Checked on the grip's torque limits for
    the same touching points, with one and with two other fingers near the body."""
    with DlrHitHand({}) as hand:
        grip = hand._grip
        assert grip is not None
        names = list(hand.joint_names)

        def touch(link: str) -> tuple:
            # a point on the link's tip end, touching (distance 0) a body pressed along -z of
            # the hand (PyBullet's row: contactNormalOnB points from the body to the robot)
            pos, rot = hand.link_pose(link)
            return (0, hand.body, 7, hand._link_ids[link], -1, tuple(pos), tuple(pos),
                    tuple(rot[:, 2]), 0.0)  # fmt: skip

        def limits(links: list[str]) -> list[float]:
            efforts = [float(e) for e in hand._efforts]
            speeds = [float(v) for v in hand._vmax]
            q = hand.joint_positions().tolist()
            grip._limit([touch(n) for n in links], q, q, efforts, speeds)
            return efforts

        pinch = limits(["thumb_distal", "index_distal"])
        wrap = limits(["thumb_distal", "index_distal", "middle_distal"])
        for j in ("thumb_prox", "thumb_mid", "thumb_opp"):
            k = names.index(j)
            # limited by its lever here, and above the floor a joint keeps whatever its lever
            if grip.config.floor < pinch[k] < hand._efforts[k]:
                assert wrap[k] == pytest.approx(pinch[k] * 5.0 / 4.0, abs=1e-9), j
        k = names.index("index_mid")
        assert wrap[k] == pinch[k] < hand._efforts[k]
        assert any(
            wrap[names.index(j)] > pinch[names.index(j)] for j in ("thumb_prox", "thumb_mid")
        )
