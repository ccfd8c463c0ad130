"""The DLR/HIT hand: model, limits, kinematics against analytic chains, coupling, IK, lifecycle."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from sparsectl.plugins.robots.bullet.kinematics import Kinematics
from sparsectl.plugins.robots.dlr_hit_hand import FINGERS, DlrHitHand, FingertipIK, hand_limits
from sparsectl.types import RobotCommand

DEG = math.pi / 180


def test_joint_count_and_limits_match_the_published_hand() -> None:
    hand = DlrHitHand()
    assert len(hand.joint_names) == 13
    lim = hand.joint_limits
    assert lim.shape == (13, 2)
    by_name = dict(zip(hand.joint_names, lim, strict=False))
    np.testing.assert_allclose(by_name["thumb_opp"], [0, 90 * DEG])
    for f in FINGERS:
        np.testing.assert_allclose(by_name[f"{f}_abd"], [-15 * DEG, 15 * DEG])
        np.testing.assert_allclose(by_name[f"{f}_prox"], [0, 85 * DEG])
        np.testing.assert_allclose(by_name[f"{f}_mid"], [0, 65 * DEG])
    # the distal joints exist in the URDF but are passive (coupled), not commands
    assert "index_dist" in hand.kinematics.movable_names
    assert "index_dist" not in hand.joint_names


def test_finger_forward_kinematics_matches_a_planar_chain() -> None:
    """Index tip by hand: knuckle + Rz(abd) [sum l_i cos(phi_i), 0, -sum l_i sin(phi_i)]."""
    hand = DlrHitHand()
    l1, l2, l3 = 1.5 * 0.055, 1.5 * 0.025, 1.5 * 0.025
    q = np.zeros(13)
    i = hand.joint_names.index("index_abd")
    abd, t1, t2 = 10 * DEG, 30 * DEG, 40 * DEG
    q[i : i + 3] = abd, t1, t2
    phis = [t1, t1 + t2, t1 + 2 * t2]  # the distal joint follows the middle one 1:1
    reach = l1 * math.cos(phis[0]) + l2 * math.cos(phis[1]) + l3 * math.cos(phis[2])
    depth = l1 * math.sin(phis[0]) + l2 * math.sin(phis[1]) + l3 * math.sin(phis[2])
    knuckle = hand.kinematics.forward("index_knuckle", np.zeros(13))[:3, 3]
    expected = knuckle + [reach * math.cos(abd), reach * math.sin(abd), -depth]
    np.testing.assert_allclose(hand.forward_kinematics("index_tip", q)[:3, 3], expected, atol=1e-12)
    np.testing.assert_allclose(hand.ik.forward(q)[1], expected, atol=1e-12)
    # straight finger: the tip is exactly the phalanx sum ahead of the knuckle
    np.testing.assert_allclose(
        hand.kinematics.forward("middle_tip", np.zeros(13))[:3, 3]
        - hand.kinematics.forward("middle_knuckle", np.zeros(13))[:3, 3],
        [l1 + l2 + l3, 0, 0],
        atol=1e-12,
    )


def test_jacobian_matches_finite_differences(rng: np.random.Generator) -> None:
    hand = DlrHitHand()
    kin: Kinematics = hand.kinematics
    lim = hand.joint_limits
    q = rng.uniform(lim[:, 0], lim[:, 1])
    jac = kin.jacobian("thumb_tip", q)
    eps = 1e-6
    num = np.zeros((3, 13))
    for j in range(13):
        dq = np.zeros(13)
        dq[j] = eps
        num[:, j] = (
            kin.forward("thumb_tip", q + dq)[:3, 3] - kin.forward("thumb_tip", q - dq)[:3, 3]
        ) / (2 * eps)
    np.testing.assert_allclose(jac[:3], num, atol=1e-7)


def test_fingertip_ik_reaches_reachable_targets_within_limits(rng: np.random.Generator) -> None:
    ik = FingertipIK()
    lim = hand_limits()
    worst = 0.0
    for _ in range(300):
        q = rng.uniform(lim[:, 0], lim[:, 1])
        targets = ik.forward(q)
        q_sol, err = ik.solve(targets)  # no warm start: the thumb search must find it alone
        assert np.all(q_sol >= lim[:, 0] - 1e-12) and np.all(q_sol <= lim[:, 1] + 1e-12)
        np.testing.assert_allclose(
            np.linalg.norm(ik.forward(q_sol) - targets, axis=1), err, atol=1e-12
        )
        worst = max(worst, float(err.max()))
    assert worst < 1e-3  # the issue asks for under 1 mm on reachable targets


def test_fingertip_ik_unreachable_target_stays_in_limits_and_reports_error() -> None:
    ik = FingertipIK()
    targets = ik.forward(np.zeros(13))
    targets[1] += [0.5, 0.0, 0.0]  # 50 cm beyond the index fingertip
    q, err = ik.solve(targets)
    lim = hand_limits()
    assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
    assert err[1] == pytest.approx(0.5, abs=1e-6)  # straight finger is the closest pose
    with pytest.raises(ValueError, match="finite"):
        ik.solve(np.full((4, 3), np.nan))


def test_retarget_scales_human_offsets_from_the_knuckles() -> None:
    ik = FingertipIK()
    q_true = np.zeros(13)
    q_true[5:7] = 40 * DEG, 30 * DEG  # index flexed
    robot_tips = ik.forward(q_true)
    human_knuckles = np.zeros((4, 3))
    human_tips = human_knuckles + (robot_tips - ik.knuckles) / 1.5
    q, err = ik.retarget(human_tips, human_knuckles, factor=1.5)
    assert err.max() < 1e-9
    np.testing.assert_allclose(ik.forward(q), robot_tips, atol=1e-9)


def test_pybullet_matches_numpy_kinematics_and_coupling_holds() -> None:
    with DlrHitHand() as hand:
        q = np.zeros(13)
        for f in FINGERS:
            i = hand.joint_names.index(f"{f}_prox")
            q[i : i + 2] = 30 * DEG, 40 * DEG
        q[0] = 60 * DEG
        hand.set_joint_targets(q)
        hand.step(1.0)
        qn = hand.joint_positions()
        np.testing.assert_allclose(qn, q, atol=5e-3)
        allq = hand.all_joint_positions()
        for f in FINGERS:
            assert allq[f"{f}_dist"] == pytest.approx(allq[f"{f}_mid"], abs=2e-3)
        base_pos, base_rot = hand.base_pose()
        for k, f in enumerate(FINGERS):
            pos, _ = hand.link_pose(f"{f}_tip")
            np.testing.assert_allclose(
                base_rot.T @ (pos - base_pos), hand.fingertips(qn)[k], atol=1e-4
            )


def test_coupling_holds_under_load() -> None:
    """A 3 N push on the index distal phalanx must not break the 1:1 middle-distal coupling."""
    with DlrHitHand() as hand:
        q = np.zeros(13)
        i = hand.joint_names.index("index_prox")
        q[i : i + 2] = 20 * DEG, 30 * DEG
        hand.set_joint_targets(q)
        hand.step(0.5)
        lid = hand._link_ids["index_distal"]
        for _ in range(240):
            pos, _ = hand.link_pose("index_tip")
            hand.sim.applyExternalForce(
                hand.body, lid, [0, 0, 3.0], pos.tolist(), hand.sim.WORLD_FRAME
            )
            hand.step()
        allq = hand.all_joint_positions()
        assert allq["index_dist"] == pytest.approx(allq["index_mid"], abs=5e-3)


def test_out_of_limit_targets_are_clipped_and_counted_nan_rejected() -> None:
    with DlrHitHand() as hand:
        q = np.full(13, 5.0)
        sent = hand.set_joint_targets(q)
        np.testing.assert_allclose(sent, hand.joint_limits[:, 1])
        np.testing.assert_allclose(hand.targets, hand.joint_limits[:, 1])
        assert hand.metrics()["clipped_commands"] == 1
        hand.apply(RobotCommand(joint_targets=np.zeros(13)))
        assert hand.metrics()["clipped_commands"] == 1
        bad = np.zeros(13)
        bad[3] = np.nan
        with pytest.raises(ValueError, match="finite"):
            hand.apply(RobotCommand(joint_targets=bad))
        np.testing.assert_allclose(hand.targets, 0.0)  # the NaN command was not passed on
        hand.step(0.5)
        lim = hand.joint_limits
        qn = hand.joint_positions()
        assert np.all(qn >= lim[:, 0] - 0.02) and np.all(qn <= lim[:, 1] + 0.02)
        with pytest.raises(ValueError, match="shape"):
            hand.set_joint_targets(np.zeros(12))


def test_close_disconnects_and_is_idempotent() -> None:
    hand = DlrHitHand()
    hand.close()  # before open: fine
    hand.open()
    cid = hand.client_id
    assert pybullet.isConnected(cid)
    hand.close()
    assert not pybullet.isConnected(cid)
    hand.close()


def test_urdf_is_generated_and_loads(tmp_path) -> None:
    hand = DlrHitHand()
    text = hand.urdf()
    assert "<robot" in text and "mesh" not in text
    path = tmp_path / "hand.urdf"
    path.write_text(text)
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(path), physicsClientId=cid)
        n_movable = sum(
            pybullet.getJointInfo(body, j, physicsClientId=cid)[2] != pybullet.JOINT_FIXED
            for j in range(pybullet.getNumJoints(body, physicsClientId=cid))
        )
        assert n_movable == 17  # 13 actuated + 4 coupled distal joints
    finally:
        pybullet.disconnect(cid)


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="phalanx_scale"):
        DlrHitHand({"phalanx_scale": -1})
    with pytest.raises(ValueError, match="time_step"):
        DlrHitHand({"time_step": 0})
