"""Per-link contact-force limits (issue 18, the hands): the meter holds each link to its own
limit and reports each link's peak; the DLR/HIT hand and the bionic hand document theirs."""

from __future__ import annotations

import numpy as np
import pytest

from sparsectl.plugins.robots.bullet.contacts import ContactMeter

G = 9.81


@pytest.fixture
def two_weights():
    """A 'robot' of two boxes resting on a static floor: a 1 kg base and a 2 kg link on a free
    vertical prismatic joint, so each carries exactly its own weight (9.81 N and 19.62 N)."""
    import pybullet as pb

    cid = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0, 0, -G, physicsClientId=cid)
        pb.setTimeStep(1 / 240, physicsClientId=cid)
        floor = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[1, 1, 0.05], physicsClientId=cid)
        pb.createMultiBody(0, floor, basePosition=[0, 0, -0.05], physicsClientId=cid)
        box = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=[0.05, 0.05, 0.05], physicsClientId=cid
        )
        body = pb.createMultiBody(
            1.0,
            box,
            basePosition=[0, 0, 0.05],
            linkMasses=[2.0],
            linkCollisionShapeIndices=[box],
            linkVisualShapeIndices=[-1],
            linkPositions=[[0.3, 0, 0]],
            linkOrientations=[[0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0]],
            linkInertialFrameOrientations=[[0, 0, 0, 1]],
            linkParentIndices=[0],
            linkJointTypes=[pb.JOINT_PRISMATIC],
            linkJointAxis=[[0, 0, 1]],
            physicsClientId=cid,
        )
        pb.setJointMotorControl2(body, 0, pb.VELOCITY_CONTROL, force=0, physicsClientId=cid)
        for _ in range(240):  # settle
            pb.stepSimulation(physicsClientId=cid)
        yield cid, body
    finally:
        pb.disconnect(cid)


def _meter_run(cid, body, limit, link_limits=None, steps=60):
    import pybullet as pb

    meter = ContactMeter(cid, body, limit, 1 / 240, link_limits, {-1: "base", 0: "weight"})
    for _ in range(steps):
        pb.stepSimulation(physicsClientId=cid)
        meter.measure()
    return meter.metrics()


def test_each_link_has_its_peak_and_is_held_to_its_own_limit(two_weights):
    cid, body = two_weights
    m = _meter_run(cid, body, 5.0)
    peaks = m["link_contact_peaks_n"]
    assert peaks["base"] == pytest.approx(G, rel=0.02)
    assert peaks["weight"] == pytest.approx(2 * G, rel=0.02)
    assert m["substeps_above_limit"] == 60 and "link_contact_limits_n" not in m
    # the 2 kg link allowed 25 N, the rest 12 N: nothing is above its limit
    m = _meter_run(cid, body, 12.0, {0: 25.0})
    assert m["substeps_above_limit"] == 0 and m["link_contact_limits_n"] == {"weight": 25.0}
    # the link allowed 15 N: above its own limit in every substep, though under the 25 N
    # that would pass the run's peak against the robot's limit
    m = _meter_run(cid, body, 25.0, {0: 15.0})
    assert m["substeps_above_limit"] == 60 and m["time_above_limit_ms"] == pytest.approx(250.0)
    # the base held to a limit of its own (9.81 N is above 9 N), the link under the 25 N
    m = _meter_run(cid, body, 25.0, {-1: 9.0})
    assert m["substeps_above_limit"] == 60


def test_the_dlr_hit_hand_holds_every_finger_link_to_its_fingertip_rating():
    from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand

    hand = DlrHitHand({})
    limits = hand.link_contact_limits()
    assert set(limits.values()) == {10.0}
    assert "palm" not in limits
    for finger in ("thumb", "index", "middle", "ring"):
        for part in ("proximal", "middle", "distal"):
            assert f"{finger}_{part}" in limits
    assert DlrHitHand({"link_force_limit": 6.0}).link_contact_limits()["index_distal"] == 6.0
    with pytest.raises(Exception, match="greater than 0"):
        DlrHitHand({"link_force_limit": 0})


def test_the_bionic_hand_limits_are_table_1s_torque_over_the_lever():
    """0.13 N m per finger (seed 003, Table 1) presses with 0.13 / r at a phalanx's far end."""
    from sparsectl.plugins.robots.bionic_arm import PHALANX, BionicArm

    limits = BionicArm({}).link_contact_limits()
    lower, upper = PHALANX["index"]
    assert limits["index_lower"] == pytest.approx(0.13 / lower)
    assert limits["index_upper"] == pytest.approx(0.13 / (lower + upper))
    assert limits["index_upper"] == pytest.approx(1.4444, abs=1e-4)  # 0.13 / 0.09 m
    assert "palm" not in limits and len(limits) == 10


def test_the_robot_reports_its_links_against_their_limits():
    """A DLR/HIT hand resting its fingertips on the table: the metrics carry each touching
    link's peak and each finger link's limit."""
    from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand

    # palm down, 6 cm above the table top (0.72 m): the stretched fingers stay clear
    with DlrHitHand({"wrist_position": [0.0, 0.0, 0.78], "wrist_rpy": [np.pi, 0, 0]}) as hand:
        hand.step(0.5)
        m = hand.metrics()
        assert m["link_contact_limits_n"]["index_distal"] == 10.0
        assert m["link_contact_peaks_n"] == {}
