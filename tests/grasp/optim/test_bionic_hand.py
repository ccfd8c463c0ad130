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


def test_torque_scale_is_the_margin_to_the_rated_finger_torques(tripod):
    """torque_scale s: the load times 1/s is the heaviest object the contacts hold within
    the rating (feasible just below it, infeasible just above), and s is linear in the load."""
    pts, nrm, J, lim = tripod
    prob = GraspForceProblem(pts, nrm, 0.8, jacobian=J, torque_limits=lim)
    s, status = prob.torque_scale(gravity_wrench(0.51))
    assert status == "Solved" and s > 1  # the seed's object is too heavy (test above)
    heaviest = 0.51 / s
    assert prob.solve(gravity_wrench(0.99 * heaviest)).status == "optimal"
    assert prob.solve(gravity_wrench(1.01 * heaviest)).status == "infeasible"
    s2, _ = prob.torque_scale(gravity_wrench(0.255))
    assert s2 == pytest.approx(s / 2, rel=1e-5)
    # at the least scale the forces' torques reach s times the rating at some joint
    scaled = GraspForceProblem(pts, nrm, 0.8, jacobian=J, torque_limits=lim * s * (1 + 1e-6))
    res = scaled.solve(gravity_wrench(0.51))
    assert res.ok and np.max(np.abs(res.torques) / lim[:, 1]) <= s * (1 + 1e-5)
    with pytest.raises(ValueError, match="jacobian"):
        GraspForceProblem(pts, nrm, 0.8).torque_scale(gravity_wrench(0.1))


def test_torque_scale_is_infinite_when_no_force_balances_the_load():
    """One finger pushing on the object's side: it cannot press without pushing the object
    away, so no torque holds it (the decision is bounded by max_normal_force)."""
    lim = np.array([[-0.13, 0.13]] * 3)
    prob = GraspForceProblem(
        [[0.02, 0.0, 0.0]], [[-1.0, 0.0, 0.0]], 0.8, jacobian=np.eye(3), torque_limits=lim
    )
    s, _ = prob.torque_scale(gravity_wrench(0.1))
    assert s == float("inf")


def _bionic_run(tmp_path, **grasp):
    """configs/bionic_arm_grasp.yaml with a scripted 'power' decision instead of the sEMG
    decoder (and ``grasp`` overrides); the run's metrics."""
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
    # the decision after the reach (its last centimetres are slowed by the clearance)
    doc["input"] = {"type": "scripted-decisions", "script": [[3.0, "power"]]}
    doc["record"] = {"rrd": False}
    doc["loop"]["duration_s"] = 15.0
    doc["grasp"].update(grasp)
    run = config.validate(doc, registry=reg)
    result = execute(run, tmp_path / "run", registry=reg)
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert result.exit_code == 0, m.get("error")
    return m


def test_bionic_arm_bottle_is_refused_at_planning_time_with_what_would_hold_it(tmp_path):
    """The 0.5 kg bottle cannot be held on the contacts the close makes within Table 1's
    0.13 N m: the planner refuses when the close ends, says what torque (or how light an
    object, or how much friction) would hold, opens the hand and lifts nothing (it used to
    squeeze it closed). The whole run keeps every phalanx within its Table-1 force in every
    physics substep: the reach stops the thumb at the stand-off, the hand's grip closes."""
    m = _bionic_run(tmp_path)
    g = m["grasp"]
    assert [t.split(" ")[1] for t in g["transitions"]] == [
        "reach->ready",
        "ready->close",
        "close->refused",
        "refused->done",  # the hand has opened again
    ]
    # the target puts the palm where the unopposed thumb would be inside the bottle: the
    # reach ends held at the stand-off, short of it
    assert g["reach_blocked"]["surface"] == "water_bottle"
    assert g["reach_blocked"]["error_m"] > g.get("reach_tolerance", 0.005)
    assert g["fingers_touching_at_close"] == 5
    refused = g["refused"]
    assert refused["rated_torque_Nm"] == pytest.approx(0.13)
    assert refused["torque_scale"] > 1 and g["torque_scale_at_grasp"] > 1
    if np.isfinite(refused["torque_scale"]):  # a torque would hold it: which, and how light
        assert refused["needed_torque_Nm"] == pytest.approx(0.13 * refused["torque_scale"], 1e-3)
        assert refused["max_mass_kg"] == pytest.approx(0.5 / refused["torque_scale"], abs=5e-5)
        assert refused["max_mass_kg"] < 0.5
    else:  # no torque would: the reason says so, with the rating
        assert "no finger torque holds" in refused["reason"] and "0.130 N m" in refused["reason"]
    assert "grasp refused" in refused["reason"]
    assert refused["mu_needed"] > 0.8  # more friction than the config's mu would hold it
    assert f"mu >= {refused['mu_needed']:.2f}" in refused["reason"]
    assert "grasp refused" in m["summary"]["grasp"]
    robot = m["robot"]
    outcome = robot["grasp"]
    assert not outcome["success"] and outcome["max_lift_m"] < 0.01
    limits = robot["link_contact_limits_n"]
    assert robot["substeps_above_limit"] == 0, robot["link_contact_peaks_n"]
    assert all(f <= limits.get(k, 10.0) for k, f in robot["link_contact_peaks_n"].items())
    assert robot["max_contact_force_n"] <= 10.0


def test_a_refusal_with_a_finite_torque_says_what_torque_and_what_mass_would_hold():
    """The reason's numbers for contacts that a larger torque would make hold (the seed's
    tripod on the robot's hand with 0.51 kg): the torque is s x 0.13 N m and the heaviest
    object within the rating mass / s, and the problem at that torque does hold the load."""
    from sparsectl.plugins.grasp.optim.hybrid import HybridMotionForcePlanner

    pts, nrm, J, lim = tripod_grasp(bionic.BionicArm({}))
    prob = GraspForceProblem(pts, nrm, 0.8, jacobian=J, torque_limits=lim)
    planner = HybridMotionForcePlanner(
        {"mass": 0.51, "force_margin": 1.0, "mu": 0.8, "kinematics": "built-in"}
    )
    planner._start()
    planner._contact_source = "seed tripod"
    planner._load_direction = np.array([0.0, 0.0, -1.0])
    wrench = gravity_wrench(0.51)
    planner._torque_scale, _ = prob.torque_scale(wrench)
    out = planner._refusal_reason(prob, prob.solve(wrench))
    s = out["torque_scale"]
    assert 1 < s < np.inf and out["status"] == "infeasible"
    assert out["needed_torque_Nm"] == pytest.approx(0.13 * s, abs=1e-4)
    assert out["max_mass_kg"] == pytest.approx(0.51 / s, abs=1e-4)
    assert f"needs {0.13 * s:.3f} N m" in out["reason"] and "0.130 N m" in out["reason"]
    held = GraspForceProblem(pts, nrm, 0.8, jacobian=J, torque_limits=lim * s * 1.001)
    assert held.solve(wrench).ok
    light = prob.solve(gravity_wrench(0.99 * out["max_mass_kg"]))
    assert light.ok  # the heaviest object it names is held within the rating


@pytest.mark.parametrize("clearance", ["robot", "off"])
def test_the_reach_approaches_the_object_no_faster_than_the_limit_curve(clearance):
    """configs/bionic_arm_grasp.yaml's arm, its reach aimed at the bottle's centre (the palm
    would be driven into it): governed by the arm's clearance, the hand's nearest point never
    approaches the bottle faster than the arm's limit curve allows at its distance, and the
    touch stays light; ungoverned the motion QP presses the palm into the bottle."""
    from pathlib import Path

    import yaml

    from sparsectl.plugin import Tick
    from sparsectl.plugins.grasp.optim.hybrid import HybridMotionForcePlanner

    path = Path(__file__).resolve().parents[3] / "configs" / "bionic_arm_grasp.yaml"
    doc = yaml.safe_load(path.read_text())
    robot_cfg = {k: v for k, v in doc["robot"].items() if k != "type"}
    grasp = {k: v for k, v in doc["grasp"].items() if k != "type"}
    with bionic.BionicArm(robot_cfg) as arm:
        bottle = arm.scene.pose("water_bottle")[0]
        cfg = {**grasp, "clearance": clearance, "target": bottle.tolist(), "max_task_speed": 0.05}
        planner = HybridMotionForcePlanner(cfg, robot=arm).open()
        dt, prev, excess = 0.05, None, 0.0
        for i in range(80):
            cmd = planner.step(Tick(i, i * dt, dt, [], arm.state()))
            assert cmd is not None and planner.phase in ("reach", "ready")
            arm.apply(cmd)
            arm.step(dt)
            gap = min(c["distance"] for c in arm.clearance() if c["other"] == "water_bottle")
            if prev is not None:  # this tick's approach against what the curve allowed
                excess = max(excess, (prev - gap) / dt - arm.approach.speed(prev))
            prev = gap
        peak = arm.metrics()["max_contact_force_n"]
        m = planner.metrics()
        planner.close()
    if clearance == "robot":
        assert excess <= 1e-3 and peak < 5.0, (excess, peak)
        assert m["clearance_limited_steps"] > 0 and m["min_clearance_m"] < 0.002
    else:
        assert excess > 0.01 and peak > 10.0, (excess, peak)
        assert "clearance_limited_steps" not in m


def test_a_close_that_misses_the_object_is_refused_not_lifted_on_the_seed_model():
    """The hand closes in the air beside the bottle (auto_grasp at a target 25 cm off it): with
    the robot's contacts asked for and none with the bottle, no forces hold it, so the grasp
    is refused (it used to plan on the seed's three-finger model and 'lift')."""
    from sparsectl.plugin import Tick
    from sparsectl.plugins.grasp.optim.hybrid import HybridMotionForcePlanner

    cfg = {"scene": {"objects": [{"name": "water_bottle", "position": [-0.05, 0.35]}]}}
    with bionic.BionicArm(cfg) as arm:
        palm = arm.to_world(arm.end_effector())[:3, 3]
        planner = HybridMotionForcePlanner(
            {
                "object_name": "water_bottle",
                "target": (palm + [0.0, 0.0, 0.02]).tolist(),
                "reach_tolerance": 0.01,
                "auto_grasp": True,
                "close_timeout": 1.0,
            },
            robot=arm,
        ).open()
        dt = 0.05
        for i in range(120):
            cmd = planner.step(Tick(i, i * dt, dt, [], arm.state()))
            if cmd is None:
                break
            arm.apply(cmd)
            arm.step(dt)
        m = planner.metrics()
        planner.close()
    phases = [t.split(" ")[1] for t in m["transitions"]]
    assert phases[-2:] == ["close->refused", "refused->done"], phases
    refused = m["refused"]
    assert refused["status"] == "too_few_contacts" and refused["contacts"] == 0
    assert "grasp refused: 0 contact(s) with water_bottle" in refused["reason"]
    assert "force_status" not in m  # no forces were planned
