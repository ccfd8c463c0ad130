"""Maps between the spaces (to_pose / to_control), persistence, metrics, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from embedders_data import swiss_roll

from sparsectl.plugins.embedders.isomap import BPIsomapEmbedder, IsomapEmbedder
from sparsectl.plugins.embedders.metrics import (
    consistency_error,
    continuity_error,
    edge_precision_recall,
    ground_truth_error,
)
from sparsectl.plugins.embedders.mvu import MVUEmbedder
from sparsectl.plugins.embedders.pca import PCAEmbedder
from sparsectl.types import PoseSequence


def _plane(n=200, seed=0):
    rng = np.random.default_rng(seed)
    U = rng.uniform(-1, 1, (n, 2))
    A = rng.standard_normal((2, 5))
    return U @ A + 0.5, U, A


def test_barycentric_is_exact_for_a_linear_map():
    """PCA of a plane: the pose is an affine function of the control point, which piecewise
    linear interpolation reproduces exactly inside the hull."""
    X, _, _ = _plane()
    e = PCAEmbedder(to_pose_method="barycentric").fit(X)
    rng = np.random.default_rng(1)
    Z = rng.uniform(-0.5, 0.5, (50, 2)) * np.ptp(e.embedding_, axis=0) * 0.5
    Z += e.embedding_.mean(0)
    P = e.to_pose(Z)
    exact = Z @ e.components_ + e.mean_  # the inverse of the linear projection on the plane
    np.testing.assert_allclose(P, exact, atol=1e-9)
    # single queries give the same as batches
    np.testing.assert_allclose(e.to_pose(Z[3]), P[3], atol=1e-12)


def test_barycentric_is_continuous_and_nearest_is_not():
    X, _ = swiss_roll(400, seed=2)
    e = IsomapEmbedder().fit(X)
    a, b = e.embedding_[0], e.embedding_[1]
    path = a + np.linspace(0, 1, 400)[:, None] * (b - a)
    e.set_params(to_pose_method="barycentric")
    jumps_b = np.linalg.norm(np.diff(e.to_pose(path), axis=0), axis=1).max()
    e.set_params(to_pose_method="nearest")
    jumps_n = np.linalg.norm(np.diff(e.to_pose(path), axis=0), axis=1).max()
    assert jumps_b < 0.2 * jumps_n


@pytest.mark.parametrize("method", ["nearest", "barycentric", "kernel"])
def test_to_pose_maps_other_values_with_the_same_weights(method):
    """Every to_pose method is a weighted sum of training rows, so mapping values that are a
    linear function of the poses gives that function of the mapped pose; single == batch."""
    X, _, _ = _plane()
    emb = PCAEmbedder(to_pose_method=method).fit(X)
    A = np.random.default_rng(1).standard_normal((5, 3))
    Z = np.random.default_rng(2).uniform(-1.5, 1.5, (40, 2)) * emb.embedding_.std(axis=0)
    np.testing.assert_allclose(emb.to_pose(Z, values=X @ A), emb.to_pose(Z) @ A, atol=1e-10)
    for z in Z[:5]:
        np.testing.assert_allclose(emb.to_pose(z, values=X @ A), emb.to_pose(z) @ A, atol=1e-10)
    with pytest.raises(ValueError, match="one row per training pose"):
        emb.to_pose(Z, values=(X @ A)[:-1])


def test_points_outside_the_hull_are_clamped():
    X, _, _ = _plane()
    for method in ("nearest", "barycentric", "kernel"):
        e = PCAEmbedder(to_pose_method=method).fit(X)
        far = e.embedding_.mean(0) + np.array([1e3, 0.0])
        # the clamped point is the hull's extreme in +x: the pose equals that of the hull point
        hull_pt = e._clamp_to_hull(far[None])[0]
        assert hull_pt[0] <= e.embedding_[:, 0].max() + 1e-9
        np.testing.assert_allclose(e.to_pose(far), e.to_pose(hull_pt), atol=1e-9)
        assert np.isfinite(e.to_pose(far)).all()


def test_kernel_maps_interpolate_training_points():
    X, _ = swiss_roll(300, seed=3)
    e = MVUEmbedder(n_eigenvectors=6, to_pose_method="kernel").fit(X)
    np.testing.assert_allclose(e.to_control(X), e.embedding_, atol=1e-12)
    np.testing.assert_allclose(e.to_pose(e.embedding_), X, atol=1e-12)
    # between training points the kernel map is smooth and stays within the data's range
    mid = 0.5 * (e.embedding_[0] + e.embedding_[1])
    p = e.to_pose(mid)
    assert np.all(p >= X.min(0) - 1e-9) and np.all(p <= X.max(0) + 1e-9)


def test_save_load_round_trip(tmp_path):
    from embedders_data import add_short_circuits

    from sparsectl.plugins.embedders._graph import knn_graph

    X, U = swiss_roll(400, seed=4)
    G = knn_graph(X, 8)
    Gb, _ = add_short_circuits(
        X, U, G, 1, np.random.default_rng(4), min_geodesic=30.0, min_euclid=9.0, max_euclid=13.0
    )
    e = BPIsomapEmbedder(bp_seed=1, to_pose_method="barycentric").fit(X, graph=Gb)
    path = tmp_path / "model.npz"
    e.save(str(path))
    f = BPIsomapEmbedder.load(str(path))
    assert f.get_params() == e.get_params()
    np.testing.assert_array_equal(f.embedding_, e.embedding_)
    np.testing.assert_array_equal(f.removed_edges_, e.removed_edges_)
    np.testing.assert_array_equal(f.beliefs_, e.denoiser_.beliefs_)
    np.testing.assert_array_equal(f.bp_edges_, e.denoiser_.edges_)
    Xn, _ = swiss_roll(20, seed=5)
    np.testing.assert_allclose(f.to_control(Xn), e.to_control(Xn))
    np.testing.assert_allclose(f.to_pose(e.embedding_[:7] + 0.1), e.to_pose(e.embedding_[:7] + 0.1))
    with pytest.raises(ValueError, match="not a saved 'isomap'"):
        IsomapEmbedder.load(str(path))


def test_metrics_known_answers():
    # an embedding identical to the poses has no consistency error
    rng = np.random.default_rng(6)
    Y = rng.standard_normal((100, 2))
    assert consistency_error(Y, Y, k=5) == 0.0
    # a random embedding shares almost no neighbours: error close to 1 - k/(N-1)
    Xr = rng.standard_normal((100, 2))
    assert consistency_error(Y, Xr, k=5) > 0.85
    # a straight line sampled in order: the next frame is always a neighbour
    line = np.column_stack([np.arange(50.0), np.zeros(50)])
    assert continuity_error(line, k=2) == 0.0
    # shuffled frames break continuity
    assert continuity_error(line[rng.permutation(50)], k=2) > 0.5
    # Table I error: zero for the truth, (N choose 2) * c^2 for a uniform scaling mismatch
    from scipy.spatial.distance import pdist

    assert ground_truth_error(Y, pdist(Y)) == pytest.approx(0.0, abs=1e-18)
    d = pdist(Y)
    assert ground_truth_error(2 * Y, d) == pytest.approx(float(np.sum(d**2)))
    pr = edge_precision_recall([[1, 2], [5, 3]], [[2, 1], [7, 8]])
    assert pr == {"precision": 0.5, "recall": 0.5, "true_positives": 1.0}


def test_run_metrics_are_json():
    import json

    X, _ = swiss_roll(300, seed=7)
    m = BPIsomapEmbedder(bp_seed=0).fit(X).metrics()
    json.dumps(m)
    for key in (
        "consistency_error",
        "continuity_error",
        "trustworthiness",
        "continuity",
        "removed_edges",
        "bp",
    ):
        assert key in m


# ------------------------------------------------------------------ bad input


def test_nan_rows_are_counted():
    X, _ = swiss_roll(100, seed=8)
    X[[3, 7, 9]] = np.nan
    X[11, 0] = np.inf
    with pytest.raises(ValueError, match=r"NaN or infinity in 4 of 100 rows \(first: row 3\)"):
        IsomapEmbedder().fit(X)


def test_masked_frames_are_excluded_with_a_count():
    X, _ = swiss_roll(120, seed=9)
    mask = np.ones(120, bool)
    mask[[0, 50, 51]] = False
    X[50] = np.nan  # a masked frame may hold NaN: it is never seen
    seq = PoseSequence(poses=X, times=np.arange(120) * 0.01, mask=mask)
    e = IsomapEmbedder().fit_sequence(seq)
    assert e.n_masked_ == 3
    assert e.embedding_.shape == (117, 2)


def test_k_not_below_n_is_rejected():
    X, _ = swiss_roll(8, seed=10)
    with pytest.raises(ValueError, match="n_neighbors=8 must be smaller than n_samples=8"):
        IsomapEmbedder(n_neighbors=8).fit(X)


def test_bad_parameters_are_one_line_errors():
    X, _ = swiss_roll(50, seed=11)
    with pytest.raises(ValueError, match="invalid isomap parameters: n_neighbors"):
        IsomapEmbedder(n_neighbors=0).fit(X)
    with pytest.raises(ValueError, match="bp_schedule"):
        BPIsomapEmbedder(bp_schedule="sideways").fit(X)


def test_duplicate_points_are_embedded_together():
    X, _ = swiss_roll(200, seed=12)
    X = np.vstack([X, X[:10]])  # ten exact duplicates
    for cls in (IsomapEmbedder, BPIsomapEmbedder):
        e = cls(n_neighbors=8).fit(X)
        assert np.isfinite(e.embedding_).all()
        np.testing.assert_allclose(e.embedding_[200:], e.embedding_[:10], atol=1e-6)


def test_disconnected_graph_is_bridged_and_reported():
    X1, _ = swiss_roll(150, seed=13)
    X2 = X1 + np.array([200.0, 0.0, 0.0])  # a second, far-away copy: two components
    e = IsomapEmbedder(n_neighbors=6).fit(np.vstack([X1, X2]))
    assert e.n_graph_components_ == 2
    assert e.bridge_edges_.shape == (1, 2)
    i, j = e.bridge_edges_[0]
    assert (i < 150) != (j < 150)  # the bridge joins the two copies
    assert np.isfinite(e.dist_matrix_).all()
    assert e.metrics()["graph_components_before_bridging"] == 2


def test_graph_argument_is_validated():
    import scipy.sparse as sp

    X, _ = swiss_roll(30, seed=14)
    with pytest.raises(ValueError, match=r"graph has shape \(5, 5\), expected \(30, 30\)"):
        IsomapEmbedder().fit(X, graph=sp.identity(5, format="csr"))
    with pytest.raises(TypeError, match="scipy sparse"):
        IsomapEmbedder().fit(X, graph=np.eye(30))
    with pytest.raises(ValueError, match="does not use a neighbourhood graph"):
        PCAEmbedder().fit(X, graph=sp.identity(30, format="csr"))
    g = sp.csr_matrix((30, 30))
    with pytest.raises(ValueError, match="graph has no edges"):
        IsomapEmbedder().fit(X, graph=g)


def test_real_recording_bp_isomap_equals_isomap(shared_data):
    """Seed 000, section IV-B: on clean hand data BP removes nothing, so BP-Isomap and Isomap
    are identical, and Isomap keeps consecutive frames closer than PCA (Table II's ordering)."""
    from embedders_data import pillow_fingertip_poses

    P = pillow_fingertip_poses(shared_data / "hand_mocap_pillow_grasp" / "recording.tsv")
    assert P.shape[1] == 12
    iso = IsomapEmbedder(n_neighbors=8).fit(P)
    bp = BPIsomapEmbedder(n_neighbors=8, bp_seed=0).fit(P)
    assert bp.removed_edges_.shape == (0, 2)
    np.testing.assert_allclose(np.abs(bp.embedding_), np.abs(iso.embedding_), atol=1e-8)
    pca = PCAEmbedder().fit(P)
    assert continuity_error(iso.embedding_, 8) < continuity_error(pca.embedding_, 8)
