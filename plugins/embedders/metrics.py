"""Embedding-quality measures of the seeds, plus the standard ones.

- :func:`consistency_error`, :func:`continuity_error`: seed 000, section IV-B (Table II), as
  fractions.
- :func:`ground_truth_error`: seed 000's Table I (squared differences between Euclidean distances
  in the embedding and the true manifold distances, summed over all pairs);
  :func:`ground_truth_report`: that error, and the short circuits a denoiser removed, for a fit
  on data that brings its intrinsic coordinates (``swiss-roll``).
- :func:`trustworthiness_continuity`, :func:`residual_variance`: the usual manifold-learning
  figures (scikit-learn's trustworthiness; continuity is trustworthiness with the spaces swapped).
- :func:`edge_precision_recall`: removed edges against injected short circuits.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sparsectl.types import FloatArray, PoseSequence

__all__ = [
    "knn_sets",
    "consistency_error",
    "continuity_error",
    "ground_truth_error",
    "ground_truth_report",
    "trustworthiness_continuity",
    "residual_variance",
    "edge_precision_recall",
    "embedding_report",
]


def knn_sets(P: FloatArray, k: int) -> np.ndarray:
    """(N, k) indices of the k nearest other points of each row of P (Euclidean)."""
    from scipy.spatial import cKDTree

    n = P.shape[0]
    if not 1 <= k < n:
        raise ValueError(f"k={k} must be in [1, n_samples - 1] = [1, {n - 1}]")
    _, idx = cKDTree(P).query(P, k=k + 1)
    idx = np.asarray(idx)
    # drop self; with duplicates "self" may not come first, so remove it explicitly
    out = np.empty((n, k), dtype=np.int64)
    for i in range(n):
        row = idx[i][idx[i] != i]
        out[i] = row[:k]
    return out


def consistency_error(Y: FloatArray, X: FloatArray, k: int = 8) -> float:
    """Seed 000's consistency error as a fraction.

    E = sum_i sum_{j not in N(y_i)} [j in N(x_i)], divided by N k: the share of embedding
    neighbours (k nearest in X, the 2D control space) that are not among the k nearest
    neighbours in the pose space Y. 0 means every embedding neighbour is a pose neighbour.
    """
    Ny = knn_sets(Y, k)
    Nx = knn_sets(X, k)
    n = Y.shape[0]
    bad = 0
    for i in range(n):
        bad += k - np.intersect1d(Ny[i], Nx[i], assume_unique=False).size
    return float(bad) / float(n * k)


def continuity_error(X: FloatArray, k: int = 8, segments: np.ndarray | None = None) -> float:
    """Seed 000's continuity error as a fraction.

    E = sum_i [x_{i+1} not in N(x_i)] over temporally adjacent frames, divided by the number of
    adjacent pairs: how often the next frame is not among the k nearest neighbours of a frame
    in the embedding. ``segments`` (N,) labels motion segments; pairs across segments are skipped.
    (The seed prints the condition as ``j not in N(x_j)``, a typo for ``N(x_i)``.)
    """
    n = X.shape[0]
    Nx = knn_sets(X, k)
    pairs = np.arange(n - 1)
    if segments is not None:
        seg = np.asarray(segments)
        pairs = pairs[seg[:-1] == seg[1:]]
    if pairs.size == 0:
        return 0.0
    miss = sum(1 for i in pairs if (i + 1) not in Nx[i])
    return float(miss) / float(pairs.size)


def ground_truth_error(X: FloatArray, true_dist: FloatArray) -> float:
    """Seed 000 Table I: sum over pairs i < j of (||x_i - x_j|| - D_true_ij)^2."""
    from scipy.spatial.distance import pdist, squareform

    dx = pdist(X)
    dt = true_dist if true_dist.ndim == 1 else squareform(true_dist, checks=False)
    if dt.shape != dx.shape:
        raise ValueError(f"true distances have {dt.shape[0]} pairs, embedding {dx.shape[0]}")
    return float(np.sum((dx - dt) ** 2))


def ground_truth_report(
    embedding: FloatArray, data: PoseSequence, removed: Any = None
) -> dict[str, Any]:
    """Seed 000's Table I figures of a fit on ``data`` (the embedding of its valid frames), when
    the data knows its manifold: ``meta['intrinsic']`` (N, 2) coordinates whose Euclidean
    distances are the true geodesic distances (``swiss-roll``), else nothing.

    ``ground_truth_error``: :func:`ground_truth_error` against those distances. With
    ``meta['short_circuits']`` (injected edges, frame indices) and the edges the fit removed
    (``removed``, indices of the valid frames; a denoising embedder's ``removed_edges_``):
    how many short circuits there were, how many were removed, how many genuine edges were.
    """
    intrinsic = data.meta.get("intrinsic")
    if intrinsic is None:
        return {}
    from scipy.spatial.distance import pdist

    valid = np.flatnonzero(np.asarray(data.mask, bool))
    out: dict[str, Any] = {
        "ground_truth_error": ground_truth_error(embedding, pdist(np.asarray(intrinsic)[valid]))
    }
    injected = data.meta.get("short_circuits")
    if injected is not None and removed is not None:
        gone = valid[np.asarray(removed, dtype=np.int64).reshape(-1, 2)]  # as frame indices
        pr = edge_precision_recall(gone, injected)
        out["short_circuits"] = int(np.asarray(injected).reshape(-1, 2).shape[0])
        out["short_circuits_removed"] = int(pr["true_positives"])
        out["genuine_edges_removed"] = int(gone.shape[0] - pr["true_positives"])
    return out


def trustworthiness_continuity(Y: FloatArray, X: FloatArray, k: int = 8) -> tuple[float, float]:
    """scikit-learn's trustworthiness of X (embedding) for Y (poses), and the continuity
    (trustworthiness with the roles of the spaces swapped). Both in [0, 1], 1 is best."""
    from sklearn.manifold import trustworthiness

    k = min(k, (Y.shape[0] - 1) // 2)  # sklearn requires k < n/2
    if k < 1:
        return 1.0, 1.0
    return float(trustworthiness(Y, X, n_neighbors=k)), float(trustworthiness(X, Y, n_neighbors=k))


def residual_variance(D_high: FloatArray, X: FloatArray) -> float:
    """1 - R^2 between the target distances (full matrix or condensed) and embedding distances."""
    from scipy.spatial.distance import pdist, squareform

    dh = D_high if D_high.ndim == 1 else squareform(D_high, checks=False)
    dx = pdist(X)
    ok = np.isfinite(dh)
    if ok.sum() < 2 or np.std(dh[ok]) == 0 or np.std(dx[ok]) == 0:
        return 0.0
    r = float(np.corrcoef(dh[ok], dx[ok])[0, 1])
    return 1.0 - r * r


def edge_precision_recall(removed: Any, injected: Any) -> dict[str, float]:
    """Precision and recall of removed edges (pairs, any order) against injected bad edges."""
    rem = {tuple(sorted(map(int, e))) for e in np.asarray(removed).reshape(-1, 2)}
    inj = {tuple(sorted(map(int, e))) for e in np.asarray(injected).reshape(-1, 2)}
    tp = len(rem & inj)
    precision = tp / len(rem) if rem else 1.0
    recall = tp / len(inj) if inj else 1.0
    return {"precision": precision, "recall": recall, "true_positives": float(tp)}


def embedding_report(Y: FloatArray, X: FloatArray, k: int = 8) -> dict[str, Any]:
    """The figures an embedder puts in a run's metrics.json (on its training data)."""
    from scipy.spatial.distance import pdist

    n = Y.shape[0]
    if n < 4 or k < 1:
        return {}
    k = min(k, n - 2)
    tw, ct = trustworthiness_continuity(Y, X, k)
    out: dict[str, Any] = {
        "k": int(k),
        "consistency_error": consistency_error(Y, X, k),
        "continuity_error": continuity_error(X, k),
        "trustworthiness": tw,
        "continuity": ct,
    }
    if n <= 4000:  # O(N^2) memory; skip on very large fits
        out["residual_variance_euclidean"] = residual_variance(pdist(Y), X)
    return out
