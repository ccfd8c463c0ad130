"""Grasp force optimisation: the seed's grasp map, solver agreement, infeasibility, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from sparsectl.plugins.grasp.optim.grasp_force import (
    BIONIC_ARM_REFERENCE_GRASP,
    GraspForceProblem,
    bionic_arm_reference_problem,
    contact_frames,
    grasp_matrix,
    gravity_wrench,
    optimize_grasp_forces,
)

G3 = BIONIC_ARM_REFERENCE_GRASP


def test_seed_frames_reproduce_the_printed_grasp_matrix():
    G = grasp_matrix(G3["points"], G3["normals"], G3["tangents"])
    assert G.shape == (6, 9)
    np.testing.assert_allclose(G.T, G3["G_T_printed"], atol=1e-12)


def test_contact_frames_are_right_handed_rotations(rng):
    n = rng.normal(size=(6, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    R = contact_frames(n)
    for Ri, ni in zip(R, n, strict=True):
        np.testing.assert_allclose(Ri.T @ Ri, np.eye(3), atol=1e-12)
        assert np.linalg.det(Ri) == pytest.approx(1.0)
        np.testing.assert_allclose(Ri[:, 2], ni)


def test_default_frames_are_continuous_in_the_normal():
    # the tie: (0, 1, 2.6e-17) against (0, 1, 0) once picked different first tangents
    a = contact_frames(np.array([[0.0, 1.0, 2.6e-17], [0.6, 0.8, 0.0]]))
    b = contact_frames(np.array([[0.0, 1.0, 0.0], [0.6, 0.8, -1e-17]]))
    np.testing.assert_allclose(a, b, atol=1e-15)
    # and a small move of the normal moves the frame by as little, everywhere but at n = -z
    rng = np.random.default_rng(5)
    n = rng.normal(size=(2000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n = n[n[:, 2] > -0.99]
    m = n + 1e-7 * rng.normal(size=n.shape)
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    jump = np.abs(contact_frames(n) - contact_frames(m)).max(axis=(1, 2))
    assert jump.max() < 1e-4
    # the convention: z's frame is (x, y, z); -z is the one singular normal, with t1 = -x
    np.testing.assert_allclose(contact_frames(np.array([[0, 0, 1.0]]))[0], np.eye(3), atol=0)
    np.testing.assert_allclose(
        contact_frames(np.array([[0, 0, -1.0]]))[0], np.diag([-1.0, 1.0, -1.0]), atol=0
    )


def test_grasp_matrix_torque_is_p_cross_force(rng):
    p = rng.normal(size=(4, 3)) * 0.05
    n = rng.normal(size=(4, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    G = grasp_matrix(p, n)
    f = rng.normal(size=12)
    R = contact_frames(n)
    fo = np.einsum("lij,lj->li", R, f.reshape(4, 3))
    np.testing.assert_allclose(G @ f, np.r_[fo.sum(0), np.cross(p, fo).sum(0)], atol=1e-12)


def _kkt_two_finger(mass: float, mu: float) -> np.ndarray:
    """Closed form of a symmetric two-finger pinch holding a weight along the tangent.

    Contacts at (+-a, 0, 0) pushing inward along x, gravity -z. Minimum-norm balanced forces:
    each carries m g / 2 upward; the squeeze must satisfy (m g / 2) <= mu f_n, and the cost
    f_n^2 + (m g / 2)^2 per finger is smallest at f_n = m g / (2 mu) (cone active).
    """
    w = mass * 9.81 / 2
    return np.array([w / mu, w])


@pytest.mark.parametrize("solver", ["socp", "neurodynamic"])
def test_two_finger_pinch_matches_closed_form(solver):
    a = 0.03
    pts = np.array([[a, 0, 0], [-a, 0, 0]])
    nrm = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    tan = np.array([[0, 0, 1.0], [0, 0, 1.0]])
    r = optimize_grasp_forces(pts, nrm, 0.5, gravity_wrench(0.4), solver=solver, tangents=tan)
    assert r.status == "optimal"
    fn, ft = _kkt_two_finger(0.4, 0.5)
    np.testing.assert_allclose(r.forces_local[:, 2], [fn, fn], rtol=1e-5)
    np.testing.assert_allclose(r.forces_local[:, 0], [ft, ft], rtol=1e-5)
    np.testing.assert_allclose(r.forces_local[:, 1], [0, 0], atol=1e-5)


def test_seed_grasp_all_solvers_agree():
    w = gravity_wrench(G3["mass"])
    socp = bionic_arm_reference_problem("socp").solve(w)
    neuro = bionic_arm_reference_problem("neurodynamic").solve(w)
    assert socp.status == neuro.status == "optimal"
    assert neuro.objective == pytest.approx(socp.objective, rel=1e-4)
    scale = np.max(np.abs(socp.forces_local))
    np.testing.assert_allclose(neuro.forces_local, socp.forces_local, atol=1e-4 * scale)
    # balance and friction at the optimum
    assert socp.residual < 1e-7
    assert np.all(socp.friction_margin(G3["mu"]) > -1e-7)


@pytest.mark.parametrize("k", [4, 8, 16])
def test_pyramid_is_bracketed_by_the_two_cones(k):
    """Inscribed pyramid P_k with C(mu cos(pi/k)) in P_k in C(mu): optimum between the two."""
    w = gravity_wrench(G3["mass"])
    pyr = bionic_arm_reference_problem("qp", pyramid_facets=k).solve(w)
    outer = bionic_arm_reference_problem("socp").solve(w)
    inner = GraspForceProblem(
        G3["points"], G3["normals"], G3["mu"] * np.cos(np.pi / k), tangents=G3["tangents"]
    ).solve(w)
    assert pyr.status == "optimal"
    assert outer.objective - 1e-6 <= pyr.objective <= inner.objective + 1e-6
    assert np.all(pyr.friction_margin(G3["mu"]) > -1e-7)  # pyramid forces lie in the true cone
    assert pyr.residual < 1e-7


def test_pyramid_converges_to_cone_as_facets_grow():
    w = gravity_wrench(G3["mass"])
    exact = bionic_arm_reference_problem("socp").solve(w).objective
    gaps = [
        bionic_arm_reference_problem("qp", pyramid_facets=k).solve(w).objective - exact
        for k in (4, 8, 32)
    ]
    assert gaps[0] > gaps[1] > gaps[2] >= -1e-7
    assert gaps[2] < 1e-2 * exact


@pytest.mark.parametrize("solver", ["socp", "qp", "neurodynamic"])
def test_too_heavy_for_the_torque_limits_is_infeasible(solver):
    # J = I: each "joint" drives one force component directly, limited to +-3 N.
    lim = np.tile([-3.0, 3.0], (9, 1))
    prob = bionic_arm_reference_problem(solver, jacobian=np.eye(9), torque_limits=lim)
    light = prob.solve(gravity_wrench(0.2))
    assert light.status == "optimal"
    assert np.all(np.abs(light.torques) <= 3.0 + 1e-6)
    heavy = prob.solve(gravity_wrench(2.0))
    assert heavy.status == "infeasible"
    assert np.all(np.isnan(heavy.forces_local))


@pytest.mark.parametrize("solver", ["socp", "qp", "neurodynamic"])
def test_pulling_a_supported_object_off_is_infeasible(solver):
    pts = np.array([[0.01, 0, 0], [-0.01, 0.01, 0], [0, -0.01, 0]])
    nrm = np.tile([0, 0, 1.0], (3, 1))  # fingers below the object, pushing up
    r = optimize_grasp_forces(pts, nrm, 0.5, np.array([0, 0, 5.0, 0, 0, 0]), solver=solver)
    assert r.status == "infeasible"


# Two contacts side by side with opposed normals, found by a random search where clarabel
# stopped with NumericalError on the exact cones (about one in ten such pairs).
SIDE_BY_SIDE = (
    [[-0.0235, -0.0077, 0.0002], [-0.0262, -0.0096, 0.0001]],
    [[-0.8226797417607857, -0.18199551841553785, -0.5385867374648828]],
)


@pytest.mark.parametrize("solver", ["socp", "qp", "neurodynamic"])
def test_an_uncertified_infeasible_grasp_is_reported_infeasible(solver):
    pts, (n0,) = SIDE_BY_SIDE
    nrm = np.array([n0, np.negative(n0)])
    w = np.array([0, 0, -50.0, 0, 0, 0])
    prob = GraspForceProblem(pts, nrm, 0.05, solver=solver)
    r = prob.solve(w)
    assert r.status == "infeasible", r.info
    assert np.all(np.isnan(r.forces_local))
    assert "balance the wrench" in r.info["why"]
    gap, status = prob.feasibility_gap(w)
    assert status == "Solved" and gap > 1.0  # tens of newtons short, not a rounding matter


def test_the_feasibility_check_finds_the_balancing_forces_of_a_feasible_grasp():
    gap, status = bionic_arm_reference_problem("socp").feasibility_gap(gravity_wrench(G3["mass"]))
    assert status == "Solved" and gap < 1e-6


def test_torque_limits_bind_and_are_respected():
    J = np.eye(9)
    w = gravity_wrench(G3["mass"])
    free = bionic_arm_reference_problem("socp").solve(w)
    # With three contacts the moment balance fixes every finger's share of the weight, so the
    # freedom is in the squeeze: ask the thumb's joint for at least 1.5 x its free normal force
    cap = 1.5 * float(free.forces[2])
    lim = np.tile([-np.inf, np.inf], (9, 1))
    lim[2, 0] = cap
    rs = [
        bionic_arm_reference_problem(s, jacobian=J, torque_limits=lim).solve(w)
        for s in ("socp", "neurodynamic")
    ]
    assert all(r.status == "optimal" for r in rs)
    assert rs[0].objective > free.objective  # the limit is active
    assert rs[1].objective == pytest.approx(rs[0].objective, rel=1e-4)
    assert rs[0].torques[2] >= cap - 1e-6
    assert rs[0].torques[2] == pytest.approx(cap, rel=1e-5)


def test_problem_is_reused_for_new_wrenches():
    prob = bionic_arm_reference_problem("socp")
    a = prob.solve(gravity_wrench(0.51))
    b = prob.solve(gravity_wrench(1.02))
    # the problem is positively homogeneous: twice the weight, twice the forces
    np.testing.assert_allclose(b.forces_local, 2 * a.forces_local, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"points": np.zeros((3, 2))}, "points must have shape"),
        ({"normals": np.tile([0, 0, 1.0], (2, 1))}, "normals must have the shape"),
        ({"normals": np.array([[0, 1.0, 0], [0, 0, 0], [0, -1.0, 0]])}, "normals\\[1\\] is zero"),
        ({"normals": np.array([[0, 2.0, 0], [0, -1.0, 0], [0, -1.0, 0]])}, "unit vectors"),
        ({"mu": 0.0}, "mu must be finite and > 0"),
        ({"mu": -0.3}, "mu must be finite and > 0"),
        ({"wrench": np.array([0, 0, np.nan, 0, 0, 0])}, "wrench must be finite"),
        ({"wrench": np.zeros(3)}, "wrench must have shape"),
        ({"jacobian": np.eye(4)}, "jacobian must have shape"),
        ({"torque_limits": np.ones((9, 2))}, "torque_limits need a jacobian"),
        ({"solver": "cvx"}, "is not one of socp, qp, neurodynamic"),
    ],
)
def test_bad_input_is_rejected_with_a_clear_message(kwargs, message):
    args = {
        "points": G3["points"],
        "normals": G3["normals"],
        "mu": 0.8,
        "wrench": gravity_wrench(0.51),
        "tangents": None,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        optimize_grasp_forces(**args)


def test_compiled_network_steps_equal_the_numpy_steps():
    from sparsectl.plugins.grasp.optim.neurodynamic import _kernel

    if _kernel() is None:
        pytest.skip("the _neuro_kernel extension is not built (pip install -e . builds it)")
    w = gravity_wrench(G3["mass"])
    out = []
    for compiled in (True, False):
        prob = bionic_arm_reference_problem(
            "neurodynamic", jacobian=np.eye(9), torque_limits=np.tile([-5.0, 5.0], (9, 1))
        )
        prob._built = prob._build_neuro()
        prob._built["net"].use_kernel = compiled
        out.append(prob.solve(w))
    assert out[0].iterations == out[1].iterations
    np.testing.assert_allclose(out[0].forces_local, out[1].forces_local, rtol=1e-9, atol=1e-12)


def test_the_old_names_work_for_one_release_with_a_warning():
    import sparsectl.plugins.grasp.optim as optim

    with pytest.warns(DeprecationWarning, match="is now .*BIONIC_ARM_REFERENCE_GRASP"):
        assert optim.SEED003_GRASP is BIONIC_ARM_REFERENCE_GRASP
    with pytest.warns(DeprecationWarning, match="is now .*BIONIC_ARM_Q0"):
        assert optim.SEED003_Q0 is optim.BIONIC_ARM_Q0
    with pytest.raises(AttributeError):
        optim.NO_SUCH_NAME  # noqa: B018
