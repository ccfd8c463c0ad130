"""Hessian LLE against scikit-learn's method='hessian'; FastMVU's SDP against its constraints."""

from __future__ import annotations

import numpy as np
import pytest
from embedders_data import s_curve, swiss_roll

from sparsectl.plugins.embedders.hlle import HLLEEmbedder
from sparsectl.plugins.embedders.mvu import BPMVUEmbedder, MVUEmbedder, svec_index


def _affine_residual(Y, U):
    A = np.column_stack([Y, np.ones(len(Y))])
    M, *_ = np.linalg.lstsq(A, U, rcond=None)
    return float(np.linalg.norm(A @ M - U) / np.linalg.norm(U - U.mean(0)))


def test_hlle_spans_the_same_subspace_as_sklearn():
    from scipy.linalg import subspace_angles
    from sklearn.manifold import LocallyLinearEmbedding

    X, U = s_curve(600, seed=0)
    ours = HLLEEmbedder(n_neighbors=10).fit(X)
    ref = LocallyLinearEmbedding(
        n_neighbors=10, n_components=2, method="hessian", eigen_solver="dense"
    ).fit_transform(X)
    # the same null space of the Hessian functional (normalisations differ)
    assert np.max(subspace_angles(ours.embedding_, ref)) < 0.02
    # and it recovers the S-curve's intrinsic coordinates up to an affine map
    assert _affine_residual(ours.embedding_, U) < 0.05
    np.testing.assert_allclose(ours.embedding_.var(axis=0), [1.0, 1.0], rtol=1e-8)
    assert np.all(ours.eigenvalues_ < 1e-3)


def test_hlle_needs_six_neighbours():
    X, _ = s_curve(100, seed=1)
    with pytest.raises(ValueError, match="n_neighbors"):
        HLLEEmbedder(n_neighbors=5).fit(X)


def test_svec_order_is_clarabels_upper_triangle_by_columns():
    r, c = svec_index(3)
    assert list(zip(r.tolist(), c.tolist(), strict=True)) == [
        (0, 0),
        (0, 1),
        (1, 1),
        (0, 2),
        (1, 2),
        (2, 2),
    ]


def _plane(n=300, seed=2):
    rng = np.random.default_rng(seed)
    U = rng.uniform(0, 1, (n, 2)) * [3.0, 1.0]
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return np.column_stack([U, np.zeros(n)]) @ Q, U


def test_mvu_satisfies_its_constraints_and_maximises_variance():
    X, U = _plane()
    e = MVUEmbedder(n_neighbors=8, n_eigenvectors=8).fit(X)
    assert e.solver_status_ in ("Solved", "AlmostSolved")
    # no graph edge is stretched (the SDP's constraints), P is PSD
    assert e.max_stretch_ <= 1.0 + 1e-4
    ev = np.linalg.eigvalsh(e.gram_factor_)
    assert ev.min() > -1e-6 * ev.max()
    # K = Q P Q^T is centred because Q is orthogonal to the constant vector
    assert np.abs(e.basis_.sum(axis=0)).max() < 1e-8
    # the optimum: inflating P by any factor > 1 violates an edge constraint, so tr(P) is the
    # largest variance the constraints allow within span(Q)
    from sparsectl.plugins.embedders._graph import graph_edges

    edges, lengths = graph_edges(e.graph_)
    diff = e.basis_[edges[:, 0]] - e.basis_[edges[:, 1]]
    unit = np.median(lengths)
    stretch2 = np.einsum("ea,ab,eb->e", diff, e.gram_factor_, diff) / (lengths / unit) ** 2
    assert stretch2.max() == pytest.approx(1.0, abs=1e-3)
    # a flat 3 x 1 sheet: the leading axis is its long side (the smooth Laplacian basis
    # represents the short side only coarsely: FastMVU's approximation, seen in seed 000 too)
    assert abs(np.corrcoef(e.embedding_[:, 0], U[:, 0])[0, 1]) > 0.95


def test_mvu_sdp_is_solved_on_table1_roll_that_needed_rescaling():
    """Table I's seed-1 roll (8-NN graph with three short circuits): with Q's entries ~1/sqrt(N)
    unscaled, clarabel stopped with NumericalError; over sqrt(N) Q it is solved, and P comes
    back in Q's own scale (no edge stretched)."""
    from embedders_data import table1_setting

    X, _, _, Gb, _, _ = table1_setting(1, k=8)
    e = MVUEmbedder(n_neighbors=8).fit(X, graph=Gb)
    assert e.solver_status_ in ("Solved", "AlmostSolved")
    assert e.max_stretch_ <= 1.0 + 1e-3
    assert np.isfinite(e.embedding_).all()


def test_bp_mvu_denoises_first():
    from embedders_data import add_short_circuits

    from sparsectl.plugins.embedders._graph import knn_graph

    X, U = swiss_roll(500, seed=3)
    G = knn_graph(X, 8)
    Gb, bad = add_short_circuits(
        X, U, G, 2, np.random.default_rng(3), min_geodesic=30.0, min_euclid=9.0, max_euclid=13.0
    )
    e = BPMVUEmbedder(n_neighbors=8, n_eigenvectors=8, bp_seed=0).fit(X, graph=Gb)
    assert {tuple(r) for r in e.removed_edges_.tolist()} >= {tuple(r) for r in bad.tolist()}
    assert e.embedding_.shape == (500, 2)


def test_the_sparse_eigensolvers_are_deterministic_above_their_thresholds():
    # HLLE and MVU switch to ARPACK above 2,500 and 1,500 frames; without a fixed start vector
    # every fit there gave another embedding (issue "Same results on any machine")
    import scipy.sparse as sp

    from sparsectl.plugins.embedders._graph import knn_graph
    from sparsectl.plugins.embedders.mvu import laplacian_basis

    rng = np.random.default_rng(3)
    u = rng.random((2600, 2))
    X = np.c_[u, 0.2 * np.sin(3 * u[:, 0])] + 1e-3 * rng.standard_normal((2600, 3))
    a, b = (HLLEEmbedder().fit(X).embedding_ for _ in range(2))
    np.testing.assert_array_equal(a, b)
    G = knn_graph(X[:1600], 8)
    assert sp.issparse(G)
    np.testing.assert_array_equal(laplacian_basis(G, 6), laplacian_basis(G, 6))
