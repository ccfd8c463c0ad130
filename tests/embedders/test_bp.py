"""The BP neighbourhood denoiser: exact answers on trees, kernel == NumPy reference,
short circuits on a Swiss roll removed while genuine edges stay (rounds: test_bp_rounds.py)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from embedders_data import add_short_circuits, isometry_error, swiss_roll

from sparsectl.plugins.embedders._graph import edges_to_graph, knn_graph
from sparsectl.plugins.embedders.bp import BPConfig, BPDenoiser, build_mrf
from sparsectl.plugins.embedders.bp_inference import (
    PSI_FLOOR,
    NumpyBackend,
    evidence,
    incoming_product,
    kernel_backend,
    psi_values,
)
from sparsectl.plugins.embedders.isomap import BPIsomapEmbedder, IsomapEmbedder


def test_mrf_structure_on_a_small_graph():
    # a unit square 0-1-2-3 with the diagonal 0-2, plus a pendant 3-4 going straight out
    X = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [-1, 1]], float)
    edges = np.array([[0, 1], [1, 2], [2, 3], [0, 3], [0, 2], [3, 4]])
    mrf = build_mrf(X, edges)
    pairs = {(int(a), int(b)): p for p, (a, b) in enumerate(zip(mrf.a, mrf.b, strict=True))}
    # every pair of edges sharing a vertex is an MRF edge: deg 3,2,3,3,1 -> 3+1+3+3+0 = 10
    assert len(pairs) == 10
    e = {tuple(v): i for i, v in enumerate(edges.tolist())}
    # edges 0-1 and 0-3 meet at 0 at a right angle; 1 and 3 share neighbour 2 -> Gaussian case
    p = pairs[tuple(sorted((e[(0, 1)], e[(0, 3)])))]
    assert mrf.cos[p] == pytest.approx(0.0, abs=1e-12)
    assert mrf.y_third[p] == pytest.approx(np.sqrt(2))
    assert mrf.gaussian[p] == 1
    # edges 2-3 and 3-4 meet at 3 (straight line: cos = -1); 2 and 4 are not adjacent and
    # their only common neighbour is 3 itself -> the logistic case
    p = pairs[tuple(sorted((e[(2, 3)], e[(3, 4)])))]
    assert mrf.cos[p] == pytest.approx(-1.0)
    assert mrf.y_third[p] == pytest.approx(2.0)
    assert mrf.gaussian[p] == 0
    # every message's reverse is k ^ 1 and the CSR lists each message once under its target
    assert sorted(mrf.in_msg.tolist()) == list(range(2 * len(pairs)))
    for t in range(len(edges)):
        ks = mrf.in_msg[mrf.in_ptr[t] : mrf.in_ptr[t + 1]]
        assert (mrf.dst[ks] == t).all()


def _grid_patch(x0: int, idx: dict, pts: list) -> set:
    """A triangulated 3 x 3 unit grid at x0..x0+2, y 0..2 (edges right, up, up-right)."""
    cells = [(x0 + x, y) for x in range(3) for y in range(3)]
    for c in cells:
        idx[c] = len(pts)
        pts.append(c)
    return {
        tuple(sorted((idx[(x, y)], idx[nb])))
        for x, y in cells
        for nb in ((x + 1, y), (x, y + 1), (x + 1, y + 1))
        if nb in idx and nb in cells
    }


def test_two_side_by_side_links_do_not_relate_each_others_triangles():
    """Two patches joined by two parallel long links a-b, a'-b' (a-a' and b-b' grid edges):
    the links close no triangle, so neither vouches for the other's triangles. Edges a-b and
    a-a' meet at a; b and a' are not adjacent and their only common neighbour b' needs the link
    a'-b': eq. 6's logistic case (it was Gaussian when every edge counted). A triangle inside a
    patch keeps its Gaussian relation through grid edges that close triangles."""
    idx: dict = {}
    pts: list = []
    edges = _grid_patch(0, idx, pts) | _grid_patch(10, idx, pts)
    a, a2, b, b2 = idx[(2, 0)], idx[(2, 1)], idx[(10, 0)], idx[(10, 1)]
    links = {tuple(sorted((a, b))), tuple(sorted((a2, b2)))}
    E = np.array(sorted(edges | links))
    X = np.array(pts, float)
    mrf = build_mrf(X, E)
    pos = {tuple(v): i for i, v in enumerate(E.tolist())}
    pairs = {(int(u), int(v)): p for p, (u, v) in enumerate(zip(mrf.a, mrf.b, strict=True))}

    def case(e1, e2):
        return int(mrf.gaussian[pairs[tuple(sorted((pos[e1], pos[e2])))]])

    ab, aa2 = tuple(sorted((a, b))), tuple(sorted((a, a2)))
    assert case(ab, aa2) == 0
    # the same at b: a-b and b-b' meet at b; a and b' share only a', reached through the link
    assert case(ab, tuple(sorted((b, b2)))) == 0
    # inside the left patch: (0,0)-(1,0) and (0,0)-(0,1) meet at (0,0); (1,0) and (0,1) share
    # the neighbour (1,1) through triangle-closing grid edges: Gaussian
    o, r, u = idx[(0, 0)], idx[(1, 0)], idx[(0, 1)]
    assert case(tuple(sorted((o, r))), tuple(sorted((o, u)))) == 1


def _psi_value(x1, x2, cos, y3, gauss, sigma, slope, ratio):
    d = np.sqrt(max(x1 * x1 + x2 * x2 - 2 * x1 * x2 * cos, 0.0))
    if gauss:
        v = np.exp(-((d - y3) ** 2) / (2 * sigma * sigma))
    else:
        v = 1.0 / (1.0 + np.exp(-slope * (d - ratio * y3)))
    return max(v, PSI_FLOOR)


@pytest.mark.parametrize("backend", ["numpy", "cython"])
@pytest.mark.parametrize("schedule", ["random", "synchronous"])
def test_beliefs_are_exact_marginals_on_a_tree(backend, schedule):
    """On a path graph the MRF is a chain, where BP is exact: eq. 7's beliefs must equal the
    marginals of phi * psi computed by enumerating every joint state."""
    X = np.array([[0.0, 0.0], [1.0, 0.2], [2.1, 0.0], [2.9, 0.7]])
    edges = np.array([[0, 1], [1, 2], [2, 3]])
    G = edges_to_graph(edges, np.linalg.norm(X[edges[:, 0]] - X[edges[:, 1]], axis=1), 4)
    cfg = BPConfig(
        levels=8,
        sigma=0.4,
        scale=1.0,
        schedule=schedule,
        backend=backend,
        tol=1e-13,
        max_sweeps=200,
        seed=3,
        tau=100.0,
    )
    den = BPDenoiser(cfg).fit(X, G)
    grid, sigma, slope = den.support_, den.sigma_, den.slope_
    mrf = build_mrf(X, edges)
    y = mrf.y
    joint = np.zeros((8, 8, 8))
    for s in itertools.product(range(8), repeat=3):
        val = np.prod([np.exp(-((grid[s[t]] - y[t]) ** 2) / (2 * sigma**2)) for t in range(3)])
        for p in range(mrf.a.size):
            a, b = int(mrf.a[p]), int(mrf.b[p])
            val *= _psi_value(
                grid[s[a]],
                grid[s[b]],
                mrf.cos[p],
                mrf.y_third[p],
                mrf.gaussian[p],
                sigma,
                slope,
                1.8,
            )
        joint[s] = val
    joint /= joint.sum()
    marg = [joint.sum(axis=(1, 2)), joint.sum(axis=(0, 2)), joint.sum(axis=(0, 1))]
    for t in range(3):
        np.testing.assert_allclose(den.beliefs_[t], marg[t], atol=1e-9)
    assert all(den.converged_)


def _small_mrf(n=120, k=6, seed=11):
    from sparsectl.plugins.embedders._graph import graph_edges

    X, _ = swiss_roll(n, seed=seed)
    e, _ = graph_edges(knn_graph(X, k))
    return build_mrf(X, e)


def test_kernel_psi_matches_reference():
    """Both tables hold eq. 6 rounded once to single precision; the kernel stores the upper
    triangle row by row, the reference the full symmetric table."""
    mrf = _small_mrf()
    grid = np.linspace(0, 12, 16)
    a = NumpyBackend.build_psi(mrf, grid, 0.7, 0.15, 1.8)
    b = kernel_backend().build_psi(mrf, grid, 0.7, 0.15, 1.8)
    assert (mrf.gaussian == 0).any() and (mrf.gaussian == 1).any()
    # one 64-byte-aligned record per MRF edge: 136 values, the two graph edges, padding
    assert b.dtype == np.float32 and b.shape == (mrf.a.size, 144) and b.ctypes.data % 64 == 0
    np.testing.assert_array_equal(a, a.transpose(0, 2, 1))  # symmetric, exactly
    iu = np.triu_indices(16)
    np.testing.assert_array_equal(b[:, :136].astype(np.float64), a[:, iu[0], iu[1]])
    np.testing.assert_array_equal(b.view(np.int32)[:, 136], mrf.a)
    np.testing.assert_array_equal(b.view(np.int32)[:, 137], mrf.b)
    exact = psi_values(mrf, grid, 0.7, 0.15, 1.8)
    np.testing.assert_array_equal(a, exact.astype(np.float32).astype(np.float64))
    assert np.abs(a / exact - 1.0).max() < 2.0**-24  # one rounding to single precision
    for p in (0, 7, mrf.a.size - 1):
        for u, v in ((0, 0), (3, 11), (15, 2)):
            want = _psi_value(
                grid[u], grid[v], mrf.cos[p], mrf.y_third[p], mrf.gaussian[p], 0.7, 0.15, 1.8
            )
            assert exact[p, u, v] == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("levels", [16, 9])
@pytest.mark.parametrize("damping", [0.0, 0.4])
def test_one_sweep_kernel_equals_reference(levels, damping):
    """The same state, the same order: every message after a sweep of either schedule agrees
    to rounding, and so does the largest change (16 levels use the kernel's specialised path,
    9 the general one)."""
    mrf = _small_mrf()
    grid = np.linspace(0, 2.5 * float(mrf.y.max()), levels)
    sigma, slope = 1.0, 0.2
    kb, nb = kernel_backend(), NumpyBackend()
    pk, pn = kb.build_psi(mrf, grid, sigma, slope, 1.8), nb.build_psi(mrf, grid, sigma, slope, 1.8)
    _, phi = evidence(mrf, grid, sigma)
    rng = np.random.default_rng(4)
    start = rng.dirichlet(np.ones(levels), mrf.src.size)  # a non-uniform state
    order = rng.permutation(mrf.src.size).astype(np.int64)
    mk, mn = start.copy(), start.copy()
    Sk, Sn = np.empty((mrf.in_ptr.size - 1, levels)), np.empty((mrf.in_ptr.size - 1, levels))
    dk = kb.sweep_async(pk, phi, mk, mrf, order, damping, S=Sk, fresh=True)
    dn = nb.sweep_async(pn, phi, mn, mrf, order, damping, S=Sn, fresh=True)
    np.testing.assert_allclose(mk, mn, rtol=1e-11, atol=0)
    assert dk == pytest.approx(dn, rel=1e-9)
    # a second sweep on the products carried over in place (what REFRESH - 1 of REFRESH
    # sweeps do)
    order2 = rng.permutation(mrf.src.size).astype(np.int64)
    dk = kb.sweep_async(pk, phi, mk, mrf, order2, damping, S=Sk, fresh=False)
    dn = nb.sweep_async(pn, phi, mn, mrf, order2, damping, S=Sn, fresh=False)
    np.testing.assert_allclose(mk, mn, rtol=1e-11, atol=0)
    assert dk == pytest.approx(dn, rel=1e-9)
    mk, mn = start.copy(), start.copy()
    dk = kb.sweep_sync(pk, phi, mk, mrf, damping)
    dn = nb.sweep_sync(pn, phi, mn, mrf, damping)
    np.testing.assert_allclose(mk, mn, rtol=1e-11, atol=0)
    assert dk == pytest.approx(dn, rel=1e-9)
    np.testing.assert_allclose(mk.sum(axis=1), 1.0, rtol=1e-13)


def test_incremental_products_stay_exact():
    """After an asynchronous sweep, the kernel's in-place products S[d] *= new / old equal the
    products (evidence times incoming messages) formed afresh from the final messages, up to
    one positive factor per edge."""
    mrf = _small_mrf()
    grid = np.linspace(0, 2.5 * float(mrf.y.max()), 16)
    sigma = 0.5 * float(np.median(mrf.y))  # peaked evidence
    kb = kernel_backend()
    psi = kb.build_psi(mrf, grid, sigma, 0.2, 1.8)
    _, phi = evidence(mrf, grid, sigma)
    m = np.full((mrf.src.size, 16), 1.0 / 16)
    S = np.empty((mrf.in_ptr.size - 1, 16))
    rng = np.random.default_rng(5)
    for i in range(3):  # formed afresh in the first sweep only
        order = rng.permutation(mrf.src.size).astype(np.int64)
        kb.mod.sweep_async(psi, phi, m, S, mrf.in_ptr, mrf.in_msg, order, 0.0, i == 0)
    fresh = incoming_product(phi, m, mrf)
    # a level whose evidence underflowed (phi = 0: more than 745 nats below the edge's best)
    # stays exactly 0 in both
    zero = fresh == 0.0
    assert (S[zero] == 0.0).all() and (S[~zero] > 0.0).all()
    ratio = np.where(zero, 0.0, S / np.where(zero, 1.0, fresh))
    best = np.argmax(fresh, axis=1)
    scale = np.broadcast_to(ratio[np.arange(ratio.shape[0]), best][:, None], ratio.shape)
    # entries more than 1e-150 below their row's largest are kept only approximately (the
    # module notes: they carry no weight in any message)
    big = fresh > 1e-150 * fresh.max(axis=1, keepdims=True)
    assert big.mean() > 0.8
    np.testing.assert_allclose(ratio[big], scale[big], rtol=1e-12)


def test_products_of_many_peaked_messages_do_not_underflow():
    """An edge with 200 incoming messages, each as peaked as the floor allows (entries down to
    PSI_FLOOR / L): the plain product would underflow to 0 (1e-2600); the rescaled product,
    in the kernel and in the reference, equals the log-domain product to rounding."""
    from sparsectl.plugins.embedders.bp import MRF

    L, deg = 16, 200
    rng = np.random.default_rng(6)
    m = np.full((deg, L), PSI_FLOOR / L)
    m[np.arange(deg), rng.integers(0, L, deg)] = 1.0
    m[:, 5] = np.where(m[:, 5] < 1.0, 1e-3, 1.0)  # one level is only mildly unlikely everywhere
    m /= m.sum(axis=1, keepdims=True)
    z = np.zeros(0, np.int64)
    mrf = MRF(
        np.zeros(1),
        z,
        z,
        np.zeros(0),
        np.zeros(0),
        z.astype(np.uint8),
        z,
        z,
        np.array([0, deg], np.int64),
        np.arange(deg, dtype=np.int64),
    )
    assert np.prod(m, axis=0).max() == 0.0  # what an unscaled product gives
    logs = np.log(m).sum(axis=0)
    want = np.exp(logs - logs.max())
    phi = np.ones((1, L))
    ref = incoming_product(phi, m, mrf)[0]
    S = np.empty((1, L))
    kernel_backend().mod.incoming_product(phi, m, mrf.in_ptr, mrf.in_msg, S)
    for got in (ref, S[0]):
        got = got / got.max()
        big = want > 1e-280
        np.testing.assert_allclose(got[big], want[big], rtol=1e-11)
        assert int(np.argmax(got)) == 5


@pytest.mark.parametrize(
    "schedule,damping,levels",
    [("random", 0.0, 16), ("random", 0.3, 12), ("synchronous", 0.3, 16), ("synchronous", 0.0, 9)],
)
def test_kernel_matches_numpy_reference(schedule, damping, levels):
    X, U = swiss_roll(110, seed=12)
    G = knn_graph(X, 6)
    Gb, bad = add_short_circuits(
        X, U, G, 2, np.random.default_rng(0), min_geodesic=20.0, min_euclid=8.0, max_euclid=12.0
    )
    common = dict(seed=7, schedule=schedule, damping=damping, max_sweeps=4, rounds=2, levels=levels)
    ref = BPDenoiser(BPConfig(backend="numpy", **common)).fit(X, Gb)
    ker = BPDenoiser(BPConfig(backend="cython", **common)).fit(X, Gb)
    assert ref.sweeps_ == ker.sweeps_
    np.testing.assert_allclose(ker.beliefs_, ref.beliefs_, atol=1e-9, rtol=0)
    assert ker.removed_edges_.tolist() == ref.removed_edges_.tolist()


def test_random_schedule_is_seeded():
    X, _ = swiss_roll(200, seed=13)
    G = knn_graph(X, 6)
    a = BPDenoiser({"seed": 5, "max_sweeps": 3}).fit(X, G).beliefs_
    b = BPDenoiser({"seed": 5, "max_sweeps": 3}).fit(X, G).beliefs_
    c = BPDenoiser({"seed": 6, "max_sweeps": 3}).fit(X, G).beliefs_
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-12  # another order, another (unconverged) state


def test_short_circuits_removed_and_isomap_repaired():
    """Seed 000 Table I setting: 1000-point roll, k = 8, three non-adjacent short circuits."""
    from scipy.spatial.distance import pdist

    from sparsectl.plugins.embedders.metrics import edge_precision_recall, ground_truth_error

    X, U = swiss_roll(1000, seed=1)
    G = knn_graph(X, 8)
    Gb, bad = add_short_circuits(
        X, U, G, 3, np.random.default_rng(1), min_geodesic=30.0, min_euclid=10.0, max_euclid=14.0
    )
    clean = IsomapEmbedder(n_neighbors=8).fit(X)
    noisy = IsomapEmbedder(n_neighbors=8).fit(X, graph=Gb)
    bp = BPIsomapEmbedder(n_neighbors=8, bp_seed=0).fit(X, graph=Gb)
    pr = edge_precision_recall(bp.removed_edges_, bad)
    assert pr["precision"] == 1.0 and pr["recall"] == 1.0
    assert isometry_error(clean.embedding_, U) < 0.1
    assert isometry_error(noisy.embedding_, U) > 0.3  # the short circuits break Isomap
    assert isometry_error(bp.embedding_, U) < 0.1
    truth = pdist(U)
    e_clean = ground_truth_error(clean.embedding_, truth)
    e_noisy = ground_truth_error(noisy.embedding_, truth)
    e_bp = ground_truth_error(bp.embedding_, truth)
    assert e_bp <= 1.1 * e_clean
    # measured 55-97x on seeds 0-2 (benchmarks/swiss_roll_denoising.py reports 20
    # seeds); the ratio is bounded by plain Isomap's own error on the clean graph
    assert e_bp * 30 < e_noisy
    # (BP on the clean graph: benchmarks/swiss_roll_denoising.py, table2/clean runs)


def test_all_edges_removed_is_a_clear_error():
    X, _ = swiss_roll(100, seed=14)
    with pytest.raises(ValueError, match="removed every edge"):
        BPIsomapEmbedder(n_neighbors=5, bp_tau=1e-6, bp_max_sweeps=2).fit(X)


def test_bp_config_mirrors_embedder_parameters():
    from sparsectl.plugins.embedders._graph import GraphConfig

    fields = {k[3:]: v for k, v in GraphConfig.model_fields.items() if k.startswith("bp_")}
    assert set(fields) == set(BPConfig.model_fields)
    for name, info in fields.items():
        assert BPConfig.model_fields[name].default == info.default, name
