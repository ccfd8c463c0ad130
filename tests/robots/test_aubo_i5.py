"""The AUBO-i5-style arm: model, limits, kinematics, reaching, gripper, F/T sensor, force limit."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from sparsectl.geometry import axis_angle_matrix, matrix_to_quat
from sparsectl.plugins.robots.aubo_i5 import ARM_JOINTS, AuboI5
from sparsectl.types import Pose, RobotCommand


def _move(
    arm: AuboI5, position: np.ndarray, seconds: float = 2.0, rot: np.ndarray | None = None
) -> None:
    """Straight-line, slerped TCP motion at 50 Hz (what a planner would send), settle 0.5 s."""
    from scipy.spatial.transform import Rotation, Slerp

    here = arm.tcp_pose()
    start = here.position
    goal = matrix_to_quat(AuboI5.DOWN if rot is None else rot)
    slerp = Slerp([0.0, 1.0], Rotation.from_quat([here.orientation, goal]))
    n = int(seconds * 50)
    for k in range(n):
        s = (k + 1) / n
        quat = slerp([s]).as_quat()[0]
        arm.apply(RobotCommand(wrist=Pose(start + (position - start) * s, quat)))
        arm.step(0.02)
    arm.step(0.5)


def test_joints_limits_and_published_dimensions() -> None:
    arm = AuboI5()
    assert arm.joint_names == (*ARM_JOINTS, "gripper")  # 6 + gripper
    lim = arm.joint_limits
    np.testing.assert_allclose(lim[:6], [[-3.04, 3.04]] * 6)
    np.testing.assert_allclose(lim[6], [0.0, 0.0425])  # each jaw: half the 85 mm opening
    kin = arm.kinematics
    q = np.zeros(7)
    # upright: flange height = 0.122 + 0.408 + 0.376 + 0.1025, lateral offset 0.1215 + 0.094
    flange = kin.forward("wrist3_link", q)[:3, 3]
    np.testing.assert_allclose(
        flange, [0, 0.1215 + 0.094, 0.122 + 0.408 + 0.376 + 0.1025], atol=1e-12
    )


def test_forward_kinematics_against_planar_analytic_chain() -> None:
    """Pan 0: shoulder, elbow, wrist-1 form a planar 2R(+1) chain in the x-z plane."""
    kin = AuboI5().kinematics
    t2, t3, t4 = 0.4, 0.7, -0.3
    q = np.array([0.0, t2, t3, t4, 0.0, 0.0, 0.0])
    # rotation about +y by t moves z towards +x
    x = 0.408 * math.sin(t2) + 0.376 * math.sin(t2 + t3) + 0.1025 * math.sin(t2 + t3 + t4)
    z = 0.122 + 0.408 * math.cos(t2) + 0.376 * math.cos(t2 + t3) + 0.1025 * math.cos(t2 + t3 + t4)
    np.testing.assert_allclose(kin.forward("wrist2_link", q)[:3, 3], [x, 0.1215, z], atol=1e-12)
    # pan rotates everything about z
    q[0] = 0.5
    p = kin.forward("wrist2_link", q)[:3, 3]
    c, s = math.cos(0.5), math.sin(0.5)
    np.testing.assert_allclose(p, [c * x - s * 0.1215, s * x + c * 0.1215, z], atol=1e-12)


def test_arm_reaches_targets_with_orientation() -> None:
    with AuboI5() as arm:
        base = np.array(arm.config.base_position)
        # tool tilted 30 deg about world x and turned 40 deg about its own axis
        tilted = axis_angle_matrix(np.array([1.0, 0, 0]), math.radians(30)) @ AuboI5.DOWN
        tilted = tilted @ axis_angle_matrix(np.array([0, 0, 1.0]), math.radians(40))
        for target, rot in [
            ((0.3, 0.2, 0.15), None),
            ((0.5, -0.15, 0.1), None),
            ((0.35, 0.0, 0.4), tilted),
        ]:
            goal = base + target
            _move(arm, goal, rot=rot)
            pos, r = arm.link_pose("tcp")
            assert np.linalg.norm(pos - goal) < 2e-3
            want = AuboI5.DOWN if rot is None else rot
            assert np.degrees(np.arccos(np.clip((np.trace(want.T @ r) - 1) / 2, -1, 1))) < 1.0
        m = arm.metrics()
        assert m["ik_max_error_m"] < 1e-4 and m["force_stops"] == 0
        assert m["ik_max_rotation_error_deg"] < 0.1


def test_gripper_opening_clipped_and_wrench_reads_the_gripper_weight() -> None:
    with AuboI5() as arm:
        arm.set_gripper(0.04)
        arm.step(1.0)
        q = arm.all_joint_positions()
        assert q["gripper"] + q["gripper_mimic"] == pytest.approx(0.04, abs=1e-3)
        arm.set_gripper(0.5)  # beyond 85 mm: clipped
        assert arm.targets[6] == pytest.approx(0.0425)
        assert arm.metrics()["clipped_commands"] == 1
        arm.step(1.0)
        # gripper pointing down, at rest: the sensor carries the gripper's weight (0.76 kg)
        fz = arm.wrench()[2]
        assert abs(fz) == pytest.approx(0.761 * 9.81, rel=0.05)
        with pytest.raises(ValueError, match="finite"):
            arm.apply(RobotCommand(gripper=float("nan")))
        with pytest.raises(ValueError, match="finite"):
            arm.apply(RobotCommand(wrist=Pose(np.array([np.nan, 0, 0]))))


def test_gripper_picks_the_can_within_the_force_limit() -> None:
    cfg = {
        "scene": {"objects": [{"name": "drink_can", "position": (0.15, 0.0)}]},
        "monitor": "drink_can",
    }
    with AuboI5(cfg) as arm:
        can = arm.scene.pose("drink_can")[0]
        above = can + [0, 0, 0.15]
        _move(arm, above)
        _move(arm, can + [0, 0, 0.03], seconds=1.5)  # jaws around the can's upper 42 mm
        arm.set_gripper(0.0)
        arm.step(1.0)
        forces = arm.contact_forces("drink_can")
        assert {"jaw_left", "jaw_right"} <= set(forces)
        _move(arm, can + [0, 0, 0.12], seconds=1.0)
        arm.step(2.0)
        m = arm.metrics()
    assert m["grasp"]["success"], m["grasp"]
    # the jaws squeeze with the 10 N limit and nothing else touches the can
    assert set(forces) == {"jaw_left", "jaw_right"}
    assert max(forces.values()) <= 10.0 * 1.05
    assert m["force_stops"] == 0


def test_force_limit_stops_the_arm_on_contact() -> None:
    with AuboI5({"force_limit": 10.0}) as arm:
        base = np.array(arm.config.base_position)
        _move(arm, base + [0.35, 0.0, 0.05])
        # drive the closed gripper into the table: the arm must stop instead of pushing on
        arm.set_gripper(0.0)
        _move(arm, base + [0.35, 0.0, -0.05], seconds=1.0)
        m = arm.metrics()
        assert m["force_stops"] >= 1
        pos = arm.tcp_pose().position
        assert pos[2] > base[2] - 0.005 + 0.0  # did not go through the table top
        # after the stop the arm holds: no further force build-up on the table
        arm.step(0.5)
        assert sum(arm.contact_forces("table").values()) < arm.config.force_limit


def test_close_disconnects() -> None:
    arm = AuboI5()
    arm.open()
    cid = arm.client_id
    arm.close()
    assert not pybullet.isConnected(cid)
    arm.close()


def test_joint_speed_limits_are_respected() -> None:
    """A 2 rad jump of every arm joint: no joint moves faster than its datasheet speed."""
    from sparsectl.plugins.robots.aubo_i5 import VELOCITY

    with AuboI5({"scene": {"table": False}}) as arm:
        q = arm.targets
        q[:6] += np.array([2.0, -0.5, -0.8, 1.0, 2.0, -2.0])
        arm.set_joint_targets(q)
        peak = np.zeros(6)
        for _ in range(240):
            arm.step()
            peak = np.maximum(peak, np.abs(arm.joint_velocities()[:6]))
        assert np.all(peak <= np.array(VELOCITY) * 1.02)
        assert np.all(peak >= np.array(VELOCITY) * 0.9)  # and they do run at that speed
