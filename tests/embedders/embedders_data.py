"""Seeded synthetic manifolds with known intrinsic coordinates (shared by the embedder tests)."""

from __future__ import annotations

import numpy as np

# the Table I rolls live with the swiss-roll dataset plugin; the tests and the benchmark import
# them from here as before
from sparsectl.plugins.datasets.swiss_roll import (  # noqa: F401
    LAYER_GAP,
    TABLE1_K,
    add_short_circuits,
    graph_geodesics,
    swiss_roll,
    table1_setting,
)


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


def embed_config(tmp_path, embedder: str = "isomap") -> str:
    """A run config for `sparsectl embed`: seed 000's synthetic hand data and ``embedder``."""
    p = tmp_path / "embed.yaml"
    p.write_text(
        "name: embed-test\nseed: 0\nloop: {rate_hz: 30, duration_s: 1.0}\n"
        "dataset: {type: synthetic-hand, preset: rss2007}\n"
        f"embedder: {{type: {embedder}, n_neighbors: 8}}\n"
    )
    return str(p)
