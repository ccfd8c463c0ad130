"""The force optimisation with the bionic-arm robot's own hand Jacobian and Table 1 torques."""

from __future__ import annotations

import numpy as np
import pytest

from sparsectl.plugins.grasp.optim.grasp_force import (
    GraspForceProblem,
    contact_frames,
    gravity_wrench,
    tripod_grasp,
)

bionic = pytest.importorskip("sparsectl.plugins.robots.bionic_arm")


@pytest.fixture(scope="module")
def tripod():
    """Thumb, index and middle tips of the robot's hand in a tripod, as a spherical object."""
    return tripod_grasp(bionic.BionicArm({}))


def test_contact_jacobian_maps_joint_rates_to_contact_frame_velocities(tripod, rng):
    pts, nrm, J, _ = tripod
    R = contact_frames(nrm)
    Jp = np.vstack([R[i] @ J[3 * i : 3 * i + 3] for i in range(3)])  # back to object frame
    qd = rng.normal(size=J.shape[1])
    v_local = J @ qd
    np.testing.assert_allclose(
        np.einsum("lij,lj->li", R, v_local.reshape(3, 3)).ravel(), Jp @ qd, atol=1e-12
    )


@pytest.mark.parametrize("solver", ["socp", "neurodynamic"])
def test_light_object_feasible_within_the_rated_finger_torques(tripod, solver):
    pts, nrm, J, lim = tripod
    res = GraspForceProblem(pts, nrm, 0.8, solver=solver, jacobian=J, torque_limits=lim).solve(
        gravity_wrench(0.1)
    )
    assert res.status == "optimal"
    assert np.all(np.abs(res.torques) <= lim[:, 1] + 1e-7)
    assert res.residual < 1e-6


@pytest.mark.parametrize("solver", ["socp", "qp", "neurodynamic"])
def test_the_seeds_object_is_too_heavy_for_table_1_finger_torques(tripod, solver):
    """0.13 N m per finger cannot press a 0.51 kg tripod grasp hard enough (eq. 15)."""
    pts, nrm, J, lim = tripod
    prob = GraspForceProblem(pts, nrm, 0.8, solver=solver, jacobian=J, torque_limits=lim)
    assert prob.solve(gravity_wrench(0.51)).status == "infeasible"


def test_planner_points_the_bionic_palm_while_reaching():
    """Position (3 rows) plus a palm axis (2 rows) on the bionic-arm robot's own kinematics."""
    from sparsectl.plugin import Tick
    from sparsectl.plugins.grasp.optim.motion_planner import MotionQPPlanner
    from sparsectl.types import RobotState

    robot = bionic.BionicArm({"scene": {"table": False}}).open()
    try:
        base, _ = robot.base_pose()
        # a reachable goal: the palm pose of a known posture
        q_goal = np.zeros(11)
        q_goal[:5] = [0.4, 0.5, 0.9, -0.6, 0.4]
        T_goal = robot.forward_kinematics("palm_center", q_goal)
        target = T_goal[:3, 3] + base
        axis = T_goal[:3, 0]  # the palm normal there
        q = np.zeros(11)
        q[1], q[2] = 0.3, 1.2
        planner = MotionQPPlanner(
            {
                "target": target.tolist(),
                "palm_axis": [1.0, 0.0, 0.0],
                "palm_axis_world": axis.tolist(),
            },
            robot=robot,
        ).open()
        for k in range(250):
            cmd = planner.step(Tick(k, k * 0.05, 0.05, state=RobotState(t=0.0, q=q, qd=0 * q)))
            q = cmd.joint_targets  # a perfect servo: the kinematics, not the PD motors
        T = robot.forward_kinematics("palm_center", q)
        np.testing.assert_allclose(T[:3, 3] + base, target, atol=2e-3)
        assert T[:3, :3][:, 0] @ axis > np.cos(0.02)
        m = planner.metrics()
        assert m["final_axis_error_rad"] < 0.02 and m["motion_qp_status"]["optimal"] > 200
        planner.close()
    finally:
        robot.close()


def test_bionic_arm_run_grasps_lifts_and_holds_the_bottle(tmp_path):
    """configs/bionic_arm_grasp.yaml with a scripted 'power' decision instead of the
    sEMG decoder: the robot's grasp monitor must report the 0.5 kg bottle lifted and held."""
    import json
    from pathlib import Path

    import yaml

    from sparsectl import config
    from sparsectl.pipeline import execute
    from sparsectl.plugins.grasp.optim.hybrid import HybridMotionForcePlanner
    from sparsectl.testing.doubles import doubles_registry

    from .test_planners import ScriptedDecisions

    reg = doubles_registry(HybridMotionForcePlanner, ScriptedDecisions, bionic.BionicArm)
    path = Path(__file__).resolve().parents[3] / "configs" / "bionic_arm_grasp.yaml"
    doc = yaml.safe_load(path.read_text())
    doc["input"] = {"type": "scripted-decisions", "script": [[1.5, "power"]]}
    doc["record"] = {"rrd": False}
    doc["loop"]["duration_s"] = 15.0
    run = config.validate(doc, registry=reg)
    result = execute(run, tmp_path / "run", registry=reg)
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert result.exit_code == 0, m.get("error")
    g = m["grasp"]
    assert [t.split(" ")[1] for t in g["transitions"]] == [
        "reach->ready",
        "ready->close",
        "close->lift",
        "lift->hold",
        "hold->done",
    ]
    assert g["fingers_touching_at_close"] == 5
    outcome = m["robot"]["grasp"]
    assert outcome["success"], outcome
    assert outcome["max_lift_m"] > 0.06 and outcome["slip_m"] < 0.005
    assert g["held_s"] >= 5.0
