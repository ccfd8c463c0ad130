"""Seeded synthetic manifolds with known intrinsic coordinates (shared by the embedder tests)."""

from __future__ import annotations

import numpy as np


def _spiral_arc(t):
    """Arc length of the spiral r = t from 0 to t: (t sqrt(1 + t^2) + asinh t) / 2."""
    return 0.5 * (t * np.sqrt(1.0 + t * t) + np.arcsinh(t))


def swiss_roll(n: int, seed: int, noise: float = 0.0, height: float = 21.0, sampling="parameter"):
    """A Swiss roll (Tenenbaum's / sklearn's roll: t in [1.5 pi, 4.5 pi], X = (t cos t, h,
    t sin t)) with its intrinsic 2D coordinates.

    ``sampling="parameter"`` draws t uniformly (sklearn's sampling: the outer turns are about
    3x sparser than the inner ones). ``sampling="area"`` draws the points uniformly on the
    planar 2D sheet (arc length s, height h) and then rolls the sheet up, so the density is the
    same everywhere on the manifold (seed 000's "data parameterized by a planar 2D bordered
    manifold", transformed into the roll).

    Returns X (n, 3), U (n, 2) = (arc length along the spiral, height): Euclidean distances in
    U are the true geodesic distances on the roll.
    """
    rng = np.random.default_rng(seed)
    t0, t1 = 1.5 * np.pi, 4.5 * np.pi
    if sampling == "parameter":
        t = t0 + (t1 - t0) * rng.random(n)
        s = _spiral_arc(t)
    elif sampling == "area":
        s = _spiral_arc(t0) + (_spiral_arc(t1) - _spiral_arc(t0)) * rng.random(n)
        t = np.sqrt(2.0 * s)  # s ~ t^2 / 2; Newton on s(t) = s (ds/dt = sqrt(1 + t^2))
        for _ in range(30):
            t -= (_spiral_arc(t) - s) / np.sqrt(1.0 + t * t)
    else:
        raise ValueError(f"sampling must be 'parameter' or 'area', got {sampling!r}")
    h = height * rng.random(n)
    X = np.column_stack([t * np.cos(t), h, t * np.sin(t)])
    X += noise * rng.standard_normal(X.shape)
    return X, np.column_stack([s, h])


def graph_geodesics(U: np.ndarray, k: int) -> np.ndarray:
    """Condensed (pdist-order) shortest-path distances of the symmetrised k-NN graph of the
    intrinsic coordinates U: the geodesic distances a k-NN graph measures on the manifold, free
    of any short circuit (seed 000's Table I ground truth, see docs/embedders.md)."""
    from scipy.sparse.csgraph import shortest_path
    from scipy.spatial.distance import squareform

    from sparsectl.plugins.embedders._graph import knn_graph

    D = shortest_path(knn_graph(np.asarray(U, dtype=np.float64), k), directed=False)
    if not np.isfinite(D).all():
        raise ValueError("the k-NN graph of the intrinsic coordinates is not connected")
    return squareform(D, checks=False)


def s_curve(n: int, seed: int):
    """An S-curve with intrinsic coordinates (arc length, height)."""
    rng = np.random.default_rng(seed)
    a = 3.0 * np.pi * (rng.random(n) - 0.5)
    h = 2.0 * rng.random(n)
    X = np.column_stack([np.sin(a), h, np.sign(a) * (np.cos(a) - 1.0)])
    return X, np.column_stack([np.abs(a) * np.sign(a), h])  # unit circles: arc length = angle


def procrustes_error(A: np.ndarray, B: np.ndarray) -> float:
    """Relative residual after the best similarity transform (rotation, reflection, scale,
    translation) of A onto B: 0 means the same configuration up to such a transform."""
    A0 = A - A.mean(0)
    B0 = B - B.mean(0)
    U, s, Vt = np.linalg.svd(A0.T @ B0)
    R = U @ Vt
    scale = s.sum() / (A0 * A0).sum()
    return float(np.linalg.norm(scale * A0 @ R - B0) / np.linalg.norm(B0))


def isometry_error(A: np.ndarray, B: np.ndarray) -> float:
    """Relative residual after the best rigid motion (no scaling) of A onto B."""
    A0 = A - A.mean(0)
    B0 = B - B.mean(0)
    U, _, Vt = np.linalg.svd(A0.T @ B0)
    return float(np.linalg.norm(A0 @ (U @ Vt) - B0) / np.linalg.norm(B0))


def knn_pairs(X: np.ndarray, k: int) -> set[tuple[int, int]]:
    from scipy.spatial import cKDTree

    _, idx = cKDTree(X).query(X, k=k + 1)
    return {(min(i, int(j)), max(i, int(j))) for i in range(len(X)) for j in idx[i, 1:]}


def add_short_circuits(X, U, G, n_bad, rng, min_geodesic, max_euclid=None, min_euclid=0.0):
    """Add n_bad edges between points far apart on the manifold (intrinsic distance >
    min_geodesic) whose Euclidean length lies in [min_euclid, max_euclid].

    Returns the corrupted graph (csr) and the (n_bad, 2) injected edges (i < j).
    """
    import scipy.sparse as sp

    G = G.tolil()
    n = X.shape[0]
    added: list[tuple[int, int]] = []
    used: set[int] = set()
    tries = 0
    while len(added) < n_bad:
        tries += 1
        if tries > 200000:
            raise RuntimeError("could not place short circuits")
        i, j = (int(v) for v in rng.integers(0, n, 2))
        if i == j or i in used or j in used or G[i, j] != 0:
            continue
        geo = float(np.linalg.norm(U[i] - U[j]))
        euc = float(np.linalg.norm(X[i] - X[j]))
        if geo < min_geodesic or euc < min_euclid or (max_euclid is not None and euc > max_euclid):
            continue
        G[i, j] = euc
        G[j, i] = euc
        added.append((min(i, j), max(i, j)))
        # keep short circuits non-adjacent: no shared vertex and no shared neighbours
        used.update({i, j})
        used.update(int(v) for v in G.rows[i])
        used.update(int(v) for v in G.rows[j])
    return sp.csr_matrix(G), np.array(sorted(added), dtype=np.int64)


# Seed 000's Table I: the seed gives no k for its roll (k = 8 is for hand data). With k = 8 on
# 1000 points the clean graph's own discretisation keeps clean Isomap ~2e6 from the exact
# geodesics, which caps noisy / BP-Isomap below 100x on 12 of 20 seeds (docs/embedders.md).
TABLE1_K = 10
LAYER_GAP = 2.0 * np.pi  # radial distance between turns of the roll r = t


def table1_setting(seed: int, n: int = 1000, k: int = TABLE1_K):
    """Seed 000's Table I data: the roll sampled on its sheet, its clean k-NN graph, the graph
    with three short circuits, the injected edges, and two ground truths: ``exact`` (distances
    on the sheet, "along the manifold") and ``graph`` (shortest paths over the sheet's own k-NN
    graph), both condensed (docs/embedders.md).

    Short circuits ("three noisy non-adjacent edges added between disparate points"): each
    joins two points at least half the sheet's diagonal apart on the manifold whose Euclidean
    distance is at most 1.5 layer gaps (so the edge jumps across the roll's gap to the next
    turn, as a k-NN mistake would); the edge's length is that Euclidean distance.
    """
    from scipy.spatial.distance import pdist

    from sparsectl.plugins.embedders._graph import knn_graph

    X, U = swiss_roll(n, seed=seed, sampling="area")
    G = knn_graph(X, k)
    extent = float(np.hypot(np.ptp(U[:, 0]), np.ptp(U[:, 1])))
    Gb, bad = add_short_circuits(
        X,
        U,
        G,
        3,
        np.random.default_rng(seed),
        min_geodesic=0.5 * extent,
        max_euclid=1.5 * LAYER_GAP,
    )
    truth = {"exact": pdist(U), "graph": graph_geodesics(U, k)}
    return X, U, G, Gb, bad, truth


def add_adjacent_bad_links(X, U, G, rng, min_geodesic=40.0, span=13, step=6):
    """The slides' harder case: three bad links side by side (a "ribbon") between two far-apart
    patches: link the 0th, step-th and 2 step-th nearest neighbours of a point a to those of a
    far point b (geodesic > min_geodesic, Euclidean 9-14). Neighbours are taken on the manifold
    (in the intrinsic coordinates U), so the links are side by side on the sheet, not merely
    close in 3D (a 3D neighbour may lie on the next turn of the roll).

    Returns the corrupted graph (csr) and the (3, 2) injected edges.
    """
    from scipy.spatial import cKDTree

    n = len(X)
    tree = cKDTree(U)
    while True:
        a = int(rng.integers(n))
        geo = np.linalg.norm(U - U[a], axis=1)
        euc = np.linalg.norm(X - X[a], axis=1)
        far = np.flatnonzero((geo > min_geodesic) & (euc > 9.0) & (euc < 14.0))
        if far.size:
            break
    b = int(rng.choice(far))
    na = tree.query(U[a], k=span)[1][::step][:3]
    nb = tree.query(U[b], k=span)[1][::step][:3]
    G = G.tolil()
    bad = []
    for i, j in zip(na, nb, strict=True):
        i, j = int(i), int(j)
        d = float(np.linalg.norm(X[i] - X[j]))
        G[i, j] = d
        G[j, i] = d
        bad.append((min(i, j), max(i, j)))
    return G.tocsr(), np.array(sorted(bad), dtype=np.int64)


def pillow_fingertip_poses(tsv) -> np.ndarray:
    """The real Qualisys pillow grasp as configs/datasets_pillow.yaml reads it (seed 000's 12-D
    fingertip feature, short gaps bridged), every 10th valid frame: 100 Hz -> 10 Hz, about 600
    frames, as the seed's ~500 (the Table II data of the benchmark and the tests)."""
    from sparsectl.plugins.datasets.loaders import QualisysTSVDataset

    seq = QualisysTSVDataset(
        {
            "path": str(tsv),
            "marker_map": "pillow21",
            "feature": "fingertips",
            "dropout": "interpolate",
            "max_gap": 20,
        }
    ).load()
    return seq.poses[seq.mask][::10]
