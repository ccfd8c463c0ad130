"""The motion QP against closed-form KKT solutions, across solvers, at limits and singularities."""

from __future__ import annotations

import numpy as np
import pytest

from sparsectl.plugins.grasp.optim.kinematics import (
    BIONIC_ARM_LINKS,
    BIONIC_ARM_Q0,
    bionic_arm_fk,
    bionic_arm_jacobian,
)
from sparsectl.plugins.grasp.optim.motion_qp import MotionQP, circle_task, track_trajectory

SOLVERS = ["clarabel", "qpsolvers", "neurodynamic"]
WIDE = np.tile([-10.0, 10.0], (4, 1))
LIMITS = np.deg2rad([[-150, 150], [-90, 90], [-90, 90], [-120, 120]])


def _kkt(Q, c, J, v):
    """Equality-constrained QP: [[Q, J^T], [J, 0]] [x; -y] = [-c; v]."""
    n, m = Q.shape[0], J.shape[0]
    K = np.block([[Q, J.T], [J, np.zeros((m, m))]])
    return np.linalg.solve(K, np.r_[-c, v])[:n]


def test_jacobian_matches_finite_differences(rng):
    for _ in range(5):
        q = rng.uniform(-1, 1, size=5)
        J = bionic_arm_jacobian(q)
        h = 1e-6
        Jn = np.column_stack(
            [(bionic_arm_fk(q + h * e) - bionic_arm_fk(q - h * e)) / (2 * h) for e in np.eye(5)]
        )
        np.testing.assert_allclose(J, Jn, atol=1e-8)
        np.testing.assert_allclose(J[:, 4], 0.0)  # pronation does not move the palm centre


def test_planar_reach_is_the_sum_of_links():
    np.testing.assert_allclose(bionic_arm_fk(np.zeros(4)), [sum(BIONIC_ARM_LINKS), 0, 0])
    # all pitch joints at +90 deg in sum: the arm points up after the first link
    p = bionic_arm_fk([0.0, np.pi / 2, 0.0, 0.0])
    np.testing.assert_allclose(p, [0, 0, sum(BIONIC_ARM_LINKS)], atol=1e-12)


@pytest.mark.parametrize("solver", SOLVERS)
def test_unconstrained_step_is_the_kkt_solution(solver, rng):
    q = BIONIC_ARM_Q0.copy()
    J = bionic_arm_jacobian(q)
    v = np.array([0.02, -0.01, 0.03])
    Q = np.diag([1.0, 2.0, 1.5, 0.5])
    qp = MotionQP(WIDE, WIDE, dt=0.05, weights=Q, drift_gain=3.0, solver=solver)
    q0 = q - np.array([0.01, -0.02, 0.0, 0.03])
    s = qp.step(q, J, v, q0)
    assert s.status == "optimal"
    np.testing.assert_allclose(s.qdot, _kkt(Q, 3.0 * (q - q0), J, v), rtol=1e-6, atol=1e-8)
    assert s.tracking_error < 1e-7


def test_no_drift_term_gives_the_pseudo_inverse():
    q = BIONIC_ARM_Q0.copy()
    J = bionic_arm_jacobian(q)
    v = np.array([0.05, 0.02, -0.04])
    s = MotionQP(WIDE, WIDE, dt=0.05).step(q, J, v)
    np.testing.assert_allclose(s.qdot, np.linalg.pinv(J) @ v, atol=1e-8)


def test_solvers_agree_with_active_bounds():
    q = BIONIC_ARM_Q0.copy()
    J = bionic_arm_jacobian(q)
    # J @ [0.064, 0.511, -0.598, -0.405]: feasible, but the minimum-norm answer needs
    # 0.66 rad/s at the elbow, so the 0.6 rad/s bound is active at the optimum
    v = J @ np.array([0.06446958, 0.511157, -0.59753179, -0.4052552])
    vl = np.tile([-0.6, 0.6], (4, 1))
    # the elbow-bound problem is ill-conditioned (sigma_min(J) = 0.04): the network needs
    # ~5e4 Euler steps to settle, more than the online default budget
    out = [
        MotionQP(LIMITS, vl, dt=0.05, solver=s, net_max_iter=200_000).step(q, J, v) for s in SOLVERS
    ]
    assert [s.status for s in out] == ["optimal"] * 3
    assert np.any(np.isclose(np.abs(out[0].qdot), 0.6, atol=1e-6))  # a bound is active
    for s in out[1:]:
        np.testing.assert_allclose(s.qdot, out[0].qdot, atol=1e-5)
    assert out[0].tracking_error < 1e-6


def test_position_limit_becomes_a_velocity_bound():
    q = np.array([0.0, np.deg2rad(89.5), -0.3, 0.2])  # shoulder 0.5 deg below its limit
    qp = MotionQP(LIMITS, np.tile([-2.0, 2.0], (4, 1)), dt=0.05)
    lo, hi = qp.bounds(q)
    assert hi[1] == pytest.approx(np.deg2rad(0.5) / 0.05)
    s = qp.step(q, bionic_arm_jacobian(q), np.array([0.0, 0.0, 0.5]))
    assert q[1] + s.qdot[1] * 0.05 <= LIMITS[1, 1] + 1e-9


@pytest.mark.parametrize("solver", SOLVERS)
def test_infeasible_task_degrades_to_least_squares_within_limits(solver):
    q = BIONIC_ARM_Q0.copy()
    J = bionic_arm_jacobian(q)
    vl = np.tile([-0.05, 0.05], (4, 1))
    v = np.array([1.0, 1.0, 1.0])  # far beyond what 0.05 rad/s can give
    s = MotionQP(LIMITS, vl, dt=0.05, solver=solver).step(q, J, v)
    assert s.status == "degraded"
    assert "infeasible" in s.message
    assert np.all(np.abs(s.qdot) <= 0.05 + 1e-12)
    # least squares within the box: no feasible point tracks better
    from scipy.optimize import lsq_linear

    best = lsq_linear(J, v, bounds=(-0.05, 0.05)).x
    assert s.tracking_error <= np.linalg.norm(J @ best - v) + 1e-6


def test_singular_jacobian_degrades_and_stays_in_limits():
    q = np.zeros(4)  # stretched out: the radial direction is singular
    J = bionic_arm_jacobian(q)
    assert np.linalg.svd(J, compute_uv=False)[-1] < 1e-12
    qp = MotionQP(LIMITS, np.tile([-1.0, 1.0], (4, 1)), dt=0.05)
    s = qp.step(q, J, np.array([0.1, 0.0, 0.05]))
    assert s.status == "degraded"
    assert "singular" in s.message
    assert np.all(s.qdot >= s.lower) and np.all(s.qdot <= s.upper)
    assert abs((J @ s.qdot)[2] - 0.05) < 1e-3  # the reachable part is still tracked


def test_non_finite_input_holds():
    qp = MotionQP(LIMITS, np.tile([-1.0, 1.0], (4, 1)), dt=0.05)
    J = bionic_arm_jacobian(BIONIC_ARM_Q0)
    s = qp.step(BIONIC_ARM_Q0, J, np.array([np.nan, 0.0, 0.0]))
    assert s.status == "hold" and np.all(s.qdot == 0)
    s = qp.step(np.array([np.nan, 0, 0, 0]), J, np.zeros(3))
    assert s.status == "hold"


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"q_limits": np.zeros((4, 3))}, "q_limits must have shape"),
        ({"qd_limits": np.tile([-1.0, 1.0], (3, 1))}, "qd_limits must have shape"),
        ({"qd_limits": np.tile([0.0, 1.0], (4, 1))}, "lower < 0 < upper"),
        ({"q_limits": np.tile([1.0, -1.0], (4, 1))}, "lower < upper"),
        ({"dt": 0.0}, "dt must be > 0"),
        ({"drift_gain": -1.0}, "drift_gain must be >= 0"),
        ({"solver": "osqp-ish"}, "is not one of"),
        ({"weights": -np.ones(4)}, "positive definite"),
    ],
)
def test_bad_construction_is_rejected(kwargs, message):
    args = {"q_limits": LIMITS, "qd_limits": np.tile([-1.0, 1.0], (4, 1)), "dt": 0.05}
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        MotionQP(**args)


def test_wrong_shapes_in_step_are_rejected():
    qp = MotionQP(LIMITS, np.tile([-1.0, 1.0], (4, 1)), dt=0.05)
    with pytest.raises(ValueError, match="J must have shape"):
        qp.step(BIONIC_ARM_Q0, np.zeros((3, 5)), np.zeros(3))
    with pytest.raises(ValueError, match="chi_dot must have shape"):
        qp.step(BIONIC_ARM_Q0, np.zeros((3, 4)), np.zeros(2))


def test_seed_experiment_tracks_and_the_drift_term_removes_joint_drift():
    """Seed 003 section VI: 4 joints, 3-D task, q(0) = [0.1 pi]*3 + [0], 6 s at 50 ms."""
    path = circle_task(bionic_arm_fk(BIONIC_ARM_Q0), 0.2, 6.0)
    vl = np.tile([-1.5, 1.5], (4, 1))
    runs = {}
    for lam in (0.0, 3.0):
        qp = MotionQP(LIMITS, vl, dt=0.05, drift_gain=lam)
        runs[lam] = track_trajectory(
            qp, bionic_arm_fk, bionic_arm_jacobian, BIONIC_ARM_Q0, path, 6.0
        )
    r = runs[3.0]
    assert r["t"][-1] == pytest.approx(6.0) and len(r["t"]) == 121
    assert set(r["status"]) == {"optimal"}
    assert np.max(r["error"]) < 0.005  # within 5 mm all along
    assert np.all(r["q"] >= LIMITS[:, 0]) and np.all(r["q"] <= LIMITS[:, 1])
    drift = {lam: np.linalg.norm(runs[lam]["q"][-1] - BIONIC_ARM_Q0) for lam in runs}
    # the closed path returns the hand; lambda = 3 also returns the joints (repetitive motion)
    assert drift[3.0] < 0.2 * drift[0.0]


def test_circle_task_is_closed_and_its_velocity_is_the_derivative():
    path = circle_task(np.array([0.5, 0.1, 0.2]), 0.1, 6.0)
    p0, _ = path(0.0)
    p6, _ = path(6.0)
    np.testing.assert_allclose(p0, [0.5, 0.1, 0.2])
    np.testing.assert_allclose(p6, p0, atol=1e-12)
    for t in (0.3, 2.0, 4.7):
        h = 1e-6
        num = (path(t + h)[0] - path(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(path(t)[1], num, atol=1e-7)
        # every point within the reach of the start (centre toward the base)
        assert np.linalg.norm(path(t)[0]) <= np.linalg.norm(p0) + 1e-12
