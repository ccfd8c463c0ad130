"""The joint-space clearance governor of the hybrid planner's reach
(:meth:`ClearanceGovernor.joint_velocity`) on a case whose answer is known in closed form: a
point robot over the plane z = 0, then on the bionic arm's reach (its thumb stops at the
stand-off, tests/grasp/optim/test_bionic_hand.py has the run)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sparsectl.plugins.grasp.roadmap.clearance import ClearanceGovernor
from sparsectl.plugins.robots.bullet.proximity import ApproachLimit

CURVE = ApproachLimit(contact_speed=0.005, deceleration=1.0, standoff=0.002, max_speed=0.5)
DT = 0.05


class PointOverPlane:
    """A point at ``(q0, q1, q2 + q3)`` (two joints lift it) above the plane z = 0; base at the
    origin. Its clearance is its height, the normal +z."""

    approach = CURVE

    def __init__(self, q: np.ndarray) -> None:
        self.q = np.asarray(q, float)

    def _p(self, q: np.ndarray) -> np.ndarray:
        return np.array([q[0], q[1], q[2] + q[3]])

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(3), np.eye(3)

    def forward_kinematics(self, link: str, q: Any) -> np.ndarray:
        out = np.eye(4)
        out[:3, 3] = self._p(np.asarray(q, float))
        return out

    def jacobian(self, link: str, q: Any) -> np.ndarray:
        jac = np.zeros((6, 4))
        jac[0, 0] = jac[1, 1] = jac[2, 2] = jac[2, 3] = 1.0
        return jac

    def clearance(self) -> list[dict[str, Any]]:
        p = self._p(self.q)
        return [
            {
                "distance": float(p[2]),
                "normal": np.array([0.0, 0.0, 1.0]),
                "position": p,
                "link": "tip",
                "other": "table",
            }
        ]


def test_far_from_the_surface_and_moving_away_the_velocity_is_unchanged() -> None:
    robot = PointOverPlane([0.0, 0.0, 0.2, 0.0])
    gov = ClearanceGovernor(robot)
    qdot = np.array([0.1, -0.2, -0.3, 0.0])  # 0.3 m/s down, under the curve at 0.2 m
    np.testing.assert_array_equal(gov.joint_velocity(robot.q, qdot, DT), qdot)
    robot.q[2] = 0.001  # inside the stand-off, leaving
    up = np.array([0.1, 0.0, 0.2, 0.0])
    np.testing.assert_array_equal(gov.joint_velocity(robot.q, up, DT), up)
    assert gov.limited == 0 and gov.stopped == []


def test_the_approach_is_cut_to_the_curve_and_sideways_stays_free() -> None:
    """At 10 mm the curve allows sqrt(0.005^2 + 2 * 1.0 * 0.008) = 0.1266 m/s, and a tick of
    0.05 s may not bring it past the stand-off: (0.010 - 0.002) / 0.05 = 0.16 m/s."""
    robot = PointOverPlane([0.0, 0.0, 0.010, 0.0])
    gov = ClearanceGovernor(robot)
    joints = np.array([0, 1, 2])  # one joint per axis: the change is the normal component
    out = gov.joint_velocity(robot.q, np.array([0.3, 0.1, -0.5, 0.0]), DT, joints=joints)
    np.testing.assert_allclose(out, [0.3, 0.1, -np.sqrt(0.005**2 + 0.016), 0.0], atol=1e-9)
    assert gov.limited == 1 and gov.stopped == []  # the curve, not the stand-off


def test_a_point_stops_at_the_stand_off_and_never_passes_it() -> None:
    """Driven straight into the plane at 0.2 m/s with a perfect servo (q += qdot dt): the point
    comes down along the curve, reaches the stand-off and stays there, while its sideways
    motion goes on; the old joint_scale kept approaching at the contact speed."""
    robot = PointOverPlane([0.0, 0.0, 0.05, 0.0])
    gov = ClearanceGovernor(robot)
    qdot = np.array([0.02, 0.0, -0.2, 0.0])
    heights = []
    for _ in range(200):
        out = gov.joint_velocity(robot.q, qdot, DT)
        robot.q = robot.q + out * DT
        heights.append(robot.q[2] + robot.q[3])
    assert min(heights) >= CURVE.standoff - 1e-12
    assert heights[-1] == pytest.approx(CURVE.standoff, abs=1e-12)
    assert robot.q[0] == pytest.approx(200 * 0.02 * DT)  # sideways, free throughout
    assert gov.stopped == [("tip", "table")] and gov.clamped > 0
    # at the stand-off the approach is zero, whatever is asked; what slowing alone did:
    at = gov.joint_velocity(robot.q, np.array([0.3, 0.0, -1.0, 0.0]), DT)
    assert at[2] + at[3] == pytest.approx(0.0, abs=1e-12) and at[0] == 0.3
    scaled = gov.joint_scale(robot.q, np.array([0.0, 0.0, -1.0, 0.0]))
    assert scaled == pytest.approx(CURVE.contact_speed)  # 5 mm/s on into the surface


def test_the_correction_goes_to_the_cheap_joints_and_only_to_the_free_ones() -> None:
    """Two joints lift the point: with weights (1, 100) the stop is taken (almost) entirely
    by the cheap one (the W^-1 split: 100/101 and 1/101), and a joint outside ``joints`` is
    never changed."""
    robot = PointOverPlane([0.0, 0.0, 0.002, 0.0])  # at the stand-off
    gov = ClearanceGovernor(robot)
    qdot = np.array([0.0, 0.0, -0.1, -0.1])
    out = gov.joint_velocity(robot.q, qdot, DT, weights=np.array([1.0, 1.0, 1.0, 100.0]))
    assert out[2] + out[3] == pytest.approx(0.0, abs=1e-12)
    # the least W-norm change: delta = -M a (a.qdot - 0) / (a M a), M = diag(1, 1/100)
    np.testing.assert_allclose(out[2:], [-0.1 + 0.2 * 100 / 101, -0.1 + 0.2 / 101], atol=1e-12)
    only = gov.joint_velocity(robot.q, qdot, DT, joints=np.array([2]))
    assert only[3] == -0.1 and only[2] == pytest.approx(0.1, abs=1e-12)
    with pytest.raises(ValueError, match="positive"):
        gov.joint_velocity(robot.q, qdot, DT, weights=np.zeros(4))


def test_the_bionic_arm_reach_stops_its_thumb_at_the_stand_off() -> None:
    """configs/bionic_arm_grasp.yaml's reach: the target puts the palm where the thumb (not
    yet opposed) would be inside the bottle. Governed, the thumb stops at the stand-off and
    the reach ends there, held (no push: every phalanx within its Table-1 force)."""
    from pathlib import Path

    import yaml

    from sparsectl.plugin import Tick
    from sparsectl.plugins.grasp.optim.hybrid import HybridMotionForcePlanner
    from sparsectl.plugins.robots.bionic_arm import BionicArm

    path = Path(__file__).resolve().parents[3] / "configs" / "bionic_arm_grasp.yaml"
    doc = yaml.safe_load(path.read_text())
    robot_cfg = {k: v for k, v in doc["robot"].items() if k != "type"}
    grasp = {k: v for k, v in doc["grasp"].items() if k != "type"}
    with BionicArm(robot_cfg) as arm:
        planner = HybridMotionForcePlanner(grasp, robot=arm).open()
        gaps = []
        for i in range(60):
            cmd = planner.step(Tick(i, i * DT, DT, [], arm.state()))
            assert cmd is not None
            arm.apply(cmd)
            arm.step(DT)
            gaps.append(min(c["distance"] for c in arm.clearance() if c["link"] == "thumb_upper"))
        m, g = arm.metrics(), planner.metrics()
        planner.close()
    assert planner.phase == "ready" and g["reach_blocked"]["link"].startswith("thumb")
    assert g["reach_blocked"]["error_m"] > grasp["reach_tolerance"]
    assert min(gaps) > -1e-3  # touching at most (the servo's overshoot), never pushed in
    assert m["substeps_above_limit"] == 0, m["link_contact_peaks_n"]
    assert (
        m["link_contact_peaks_n"].get("thumb_upper", 0.0)
        < m["link_contact_limits_n"]["thumb_upper"]
    )
