"""Seed 003's bionic arm and hand: Table 1 limits and torques, kinematics, coupling, reaching."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from sparsectl.plugins.robots.bionic_arm import FINGERS, BionicArm
from sparsectl.types import RobotCommand

DEG = math.pi / 180


def test_joint_counts_ranges_and_torques_follow_table_1() -> None:
    arm = BionicArm()
    assert len(arm.joint_names) == 5 + 6  # 5 arm + thumb roll + 5 active finger joints
    lim = dict(zip(arm.joint_names, arm.joint_limits, strict=True))
    tau = dict(zip(arm.joint_names, arm.torque_limits, strict=True))
    np.testing.assert_allclose(lim["shoulder_flex"], [-90 * DEG, 90 * DEG])
    np.testing.assert_allclose(lim["shoulder_abd"], [-150 * DEG, 150 * DEG])
    np.testing.assert_allclose(lim["elbow"], [-90 * DEG, 90 * DEG])
    np.testing.assert_allclose(lim["wrist_pron"], [-150 * DEG, 150 * DEG])
    np.testing.assert_allclose(lim["wrist_flex"], [-120 * DEG, 120 * DEG])
    np.testing.assert_allclose(lim["thumb_flex"], [0, 56 * DEG])
    for f in FINGERS[1:]:
        np.testing.assert_allclose(lim[f"{f}_flex"], [0, 66 * DEG])
        assert tau[f"{f}_flex"] == 0.13
    assert (tau["shoulder_flex"], tau["shoulder_abd"], tau["elbow"]) == (44.4, 2.46, 8.27)
    # every passive upper joint follows its active joint
    assert {c.follower for c in arm.model.couplings} == {f"{f}_upper_joint" for f in FINGERS}


def test_end_effector_matches_the_planar_three_link_chain() -> None:
    """Seed 003's links 26.5, 33.5, 15.0 cm in the sagittal plane (abduction, pronation 0)."""
    arm = BionicArm()
    t2, t3, t5 = 0.1 * math.pi, 0.1 * math.pi, 0.3  # the seed's q(0) = 0.1 pi for the first two
    q = np.zeros(11)
    q[[1, 2, 4]] = t2, t3, t5
    x = 0.265 * math.sin(t2) + 0.335 * math.sin(t2 + t3) + 0.15 * math.sin(t2 + t3 + t5)
    z = -(0.265 * math.cos(t2) + 0.335 * math.cos(t2 + t3) + 0.15 * math.cos(t2 + t3 + t5))
    np.testing.assert_allclose(arm.end_effector(q)[:3, 3], [x, 0, z], atol=1e-12)
    # abduction turns the hanging arm about the forward axis, towards +y for positive angles
    q = np.zeros(11)
    q[0] = 0.4
    np.testing.assert_allclose(
        arm.end_effector(q)[:3, 3], [0, 0.75 * math.sin(0.4), -0.75 * math.cos(0.4)], atol=1e-12
    )


def test_finger_chain_and_linkage_coupling() -> None:
    arm = BionicArm()
    q = np.zeros(11)
    i = arm.joint_names.index("index_flex")
    q[i] = 0.5
    lo, up = 0.045, 0.045
    base = arm.forward_kinematics("index_lower", np.zeros(11))[:3, 3]
    tip = arm.fingertip("index", q)
    # flexion turns the finger from -z towards +x (the palm side); the upper joint turns as much
    expected = base + [
        lo * math.sin(0.5) + up * math.sin(1.0),
        0,
        -(lo * math.cos(0.5) + up * math.cos(1.0)),
    ]
    np.testing.assert_allclose(tip, expected, atol=1e-12)


def test_hand_jacobian_matches_finite_differences(rng: np.random.Generator) -> None:
    arm = BionicArm()
    lim = arm.joint_limits
    q = rng.uniform(lim[:, 0], lim[:, 1])
    points = {"thumb": np.array([0.0, 0.005, 0.0]), "index": np.zeros(3), "middle": np.zeros(3)}
    jac = arm.hand_jacobian(points, q)
    assert jac.shape == (9, 11)
    eps = 1e-6
    for j in range(11):
        dq = np.zeros(11)
        dq[j] = eps
        num = []
        for f, p in points.items():
            a = arm.forward_kinematics(f"{f}_tip", q + dq, p)
            b = arm.forward_kinematics(f"{f}_tip", q - dq, p)
            num.append((a - b) / (2 * eps))
        np.testing.assert_allclose(jac[:, j], np.concatenate(num), atol=1e-7)


def test_simulated_arm_tracks_and_matches_kinematics() -> None:
    with BionicArm({"scene": {"table": False}}) as arm:
        q = np.zeros(11)
        q[:5] = 0.2, 0.6, 0.5, 0.4, -0.3
        arm.apply(RobotCommand(joint_targets=q))
        arm.apply(RobotCommand(gripper=0.5))  # half closure of all fingers
        arm.step(2.0)
        qn = arm.joint_positions()
        np.testing.assert_allclose(qn[:5], q[:5], atol=5e-3)
        lim = arm.joint_limits
        np.testing.assert_allclose(qn[6:], (lim[6:, 0] + lim[6:, 1]) / 2, atol=5e-3)
        allq = arm.all_joint_positions()
        for f in FINGERS:
            # the linkage is a gear constraint: measured within 3.3 mrad here (little finger)
            assert allq[f"{f}_upper_joint"] == pytest.approx(allq[f"{f}_flex"], abs=5e-3)
        pos, _ = arm.link_pose("palm_center")
        base, rot = arm.base_pose()
        np.testing.assert_allclose(rot.T @ (pos - base), arm.end_effector(qn)[:3, 3], atol=1e-4)


def test_arm_reaches_targets_by_inverse_kinematics() -> None:
    with BionicArm({"scene": {"table": False}}) as arm:
        for target in ([0.35, 0.1, -0.4], [0.45, -0.1, -0.1], [0.2, 0.2, -0.55]):
            q, err = arm.solve_ik(np.array(target))
            assert err < 1e-4
            lim = arm.joint_limits
            assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
            arm.set_joint_targets(q)
            arm.step(2.0)
            pos, _ = arm.link_pose("palm_center")
            base, rot = arm.base_pose()
            assert np.linalg.norm(rot.T @ (pos - base) - target) < 5e-3


def test_limits_clip_nan_rejected_and_close() -> None:
    arm = BionicArm()
    arm.open()
    cid = arm.client_id
    sent = arm.set_joint_targets(np.full(11, 10.0))
    np.testing.assert_allclose(sent, arm.joint_limits[:, 1])
    assert arm.metrics()["clipped_commands"] == 1
    with pytest.raises(ValueError, match="finite"):
        arm.apply(RobotCommand(joint_targets=np.full(11, np.nan)))
    with pytest.raises(ValueError, match="joint targets"):
        arm.apply(RobotCommand(wrist=None, gripper=None, joint_targets=np.zeros(3)))
    arm.close()
    assert not pybullet.isConnected(cid)
    arm.close()


def _close_on_the_bottle(grip: dict | None = None) -> tuple[dict, dict, dict]:
    """Forearm level, hand turned (pronation -90 deg) so the palm faces the bottle sideways,
    thumb rolled into opposition; the hand closed (all finger motors to their upper limits)
    and the palm centre lifted 10 cm by inverse kinematics. The fingers touching after the
    close, the robot's metrics after the close and at the end."""
    q = np.zeros(11)
    q[1], q[2], q[3], q[5] = 30 * DEG, 60 * DEG, -90 * DEG, 90 * DEG
    probe = BionicArm()
    ee = probe.end_effector(q)
    palm = ee[:3, 3] + np.array(probe.config.base_position)
    normal, along = ee[:3, 0], -ee[:3, 2]  # palm normal, finger direction
    bottle = palm + normal * (0.0125 + 0.0325 + 0.002) + along * 0.03
    cfg = {
        "initial_joints": dict(zip(probe.joint_names, q.tolist(), strict=True)),
        "monitor": "water_bottle",
        "scene": {"objects": [{"name": "water_bottle", "position": (bottle[0], bottle[1])}]},
    }
    if grip is not None:
        cfg["grip"] = grip
    with BionicArm(cfg) as arm:
        arm.step(0.5)
        for k in range(20):
            arm.apply(RobotCommand(gripper=(k + 1) / 20))
            arm.step(0.05)
        arm.step(0.5)
        touching, closed = arm.state().contacts, arm.metrics()
        q_now, start = arm.targets, arm.end_effector()[:3, 3]
        for k in range(40):
            q_now, err = arm.solve_ik(start + [0, 0, 0.1 * (k + 1) / 40], q_now)
            assert err < 1e-3
            arm.set_joint_targets(q_now)
            arm.step(0.025)
        arm.step(2.2)
        return touching, closed, arm.metrics()


def test_the_grip_closes_the_hand_on_the_bottle_within_table_1_in_every_substep() -> None:
    """The fingers close on seed 003's 0.5 kg bottle and touch it, each phalanx within the
    force Table 1's 0.13 N m presses with at its far end (1.3-3.4 N) in every physics substep,
    through the close and the attempted lift; the motors' torque limits never exceed
    0.13 N m. Within those forces the bottle is not lifted: the hand cannot hold it (what the
    hybrid planner refuses at planning time, tests/grasp/optim/test_bionic_hand.py)."""
    touching, closed, end = _close_on_the_bottle()
    assert sum(touching[f] > 0 for f in ("index", "middle", "ring", "little")) >= 3
    limits = end["link_contact_limits_n"]
    assert closed["substeps_above_limit"] == 0 and end["substeps_above_limit"] == 0
    assert end["time_above_limit_ms"] == 0
    touched = {k: f for k, f in end["link_contact_peaks_n"].items() if k in limits}
    assert len(touched) >= 3 and all(f <= limits[k] for k, f in touched.items()), touched
    assert end["grip_torque_limited_steps"] > 0
    assert all(0 < t <= 0.13 for t in end["grip_min_torque_nm"].values())
    assert end["grasp"]["max_lift_m"] < 0.01


def test_without_the_grip_the_rated_torques_press_past_the_phalanx_limits() -> None:
    """The same close with the grip off: every finger motor at its rated 0.13 N m presses the
    phalanges that touch nearer their joints than the far end, above their limits (and with
    one motor per finger through the linkage it still does not lift the bottle)."""
    _, closed, end = _close_on_the_bottle({"enabled": False})
    assert closed["substeps_above_limit"] > 0
    limits = end["link_contact_limits_n"]
    over = [k for k, f in end["link_contact_peaks_n"].items() if f > limits.get(k, np.inf)]
    assert len(over) >= 2, end["link_contact_peaks_n"]
    assert "grip_torque_limited_steps" not in end
