"""``swiss-roll``: seed 000's Table I data, a Swiss roll whose neighbourhood graph has short
circuits, drawn from the run's seed; and the generators the embedder tests and
``benchmarks/swiss_roll_denoising.py`` build Table I from.

Seed 000 (IV-A): "a 3D Swiss Roll dataset by transforming data parameterized by a planar 2D
bordered manifold ... The neighborhood graph of this data was corrupted by adding three
non-adjacent noisy edges between disparate datapairs", the error of each embedding measured
against "the ground truth geodesic distances ... known based on the 2D coordinates". The
setting's choices (sampling on the sheet, k = 10, where the short circuits go) are written down
in docs/embedders.md ("Seed 000's Table I: setting and error").

The short circuits are edges of the graph, not points of the data (three edges between points
far apart on the sheet, as a neighbour search misled by noise would add), so what an embedder
fits on travels with the data (``PoseSequence.meta``):

- ``neighbourhood_graph``: the corrupted k-NN graph (scipy CSR distances, over all frames), for
  the graph-based embedders to fit on instead of their own k-NN graph;
- ``intrinsic``: (N, 2) the sheet coordinates (arc length along the spiral, height): their
  Euclidean distances are the true geodesic distances on the roll;
- ``short_circuits``: (M, 2) the injected edges (i < j).

:func:`sparsectl.plugins.embedders.metrics.ground_truth_report` turns them into the run's
Table I figures.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugin import Dataset, PluginConfig
from sparsectl.types import FloatArray, PoseSequence

__all__ = [
    "LAYER_GAP",
    "TABLE1_K",
    "SwissRollDataset",
    "add_short_circuits",
    "graph_geodesics",
    "short_circuited_roll",
    "swiss_roll",
    "table1_setting",
]

# Seed 000's Table I: the seed gives no k for its roll (k = 8 is for hand data). With k = 8 on
# 1000 points the clean graph's own discretisation keeps clean Isomap ~2e6 from the exact
# geodesics, which caps noisy / BP-Isomap below 100x on 12 of 20 seeds (docs/embedders.md).
TABLE1_K = 10
LAYER_GAP = 2.0 * np.pi  # radial distance between turns of the roll r = t


def _spiral_arc(t: Any) -> Any:
    """Arc length of the spiral r = t from 0 to t: (t sqrt(1 + t^2) + asinh t) / 2."""
    return 0.5 * (t * np.sqrt(1.0 + t * t) + np.arcsinh(t))


def swiss_roll(
    n: int, seed: int, noise: float = 0.0, height: float = 21.0, sampling: str = "parameter"
) -> tuple[FloatArray, FloatArray]:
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


def graph_geodesics(U: FloatArray, k: int) -> FloatArray:
    """Condensed (pdist-order) shortest-path distances of the symmetrised k-NN graph of the
    intrinsic coordinates U: the geodesic distances a k-NN graph measures on the manifold, free
    of any short circuit (seed 000's Table I ground truth, see docs/embedders.md)."""
    from scipy.sparse.csgraph import shortest_path
    from scipy.spatial.distance import squareform

    from sparsectl.plugins.embedders._graph import knn_graph

    D = shortest_path(knn_graph(np.asarray(U, dtype=np.float64), k), directed=False)
    if not np.isfinite(D).all():
        raise ValueError("the k-NN graph of the intrinsic coordinates is not connected")
    return np.asarray(squareform(D, checks=False))


def add_short_circuits(
    X: FloatArray,
    U: FloatArray,
    G: Any,
    n_bad: int,
    rng: np.random.Generator,
    min_geodesic: float,
    max_euclid: float | None = None,
    min_euclid: float = 0.0,
) -> tuple[Any, np.ndarray]:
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
    return sp.csr_matrix(G), np.array(sorted(added), dtype=np.int64).reshape(-1, 2)


def short_circuited_roll(
    seed: int,
    n: int = 1000,
    k: int = TABLE1_K,
    n_bad: int = 3,
    *,
    noise: float = 0.0,
    height: float = 21.0,
    sampling: str = "area",
    min_geodesic_fraction: float = 0.5,
    max_euclid_gaps: float = 1.5,
) -> tuple[FloatArray, FloatArray, Any, Any, np.ndarray]:
    """Seed 000's Table I roll: X (n, 3), its sheet coordinates U (n, 2), the clean k-NN graph
    G, the graph Gb with ``n_bad`` short circuits and the injected edges (n_bad, 2).

    Short circuits ("three noisy non-adjacent edges added between disparate points"): each
    joins two points at least ``min_geodesic_fraction`` of the sheet's diagonal apart on the
    manifold whose Euclidean distance is at most ``max_euclid_gaps`` layer gaps (so the edge
    jumps across the roll's gap to the next turn, as a k-NN mistake would); the edge's length
    is that Euclidean distance. The roll and the short circuits are each drawn from their own
    generator seeded with ``seed``.
    """
    from sparsectl.plugins.embedders._graph import knn_graph

    X, U = swiss_roll(n, seed=seed, noise=noise, height=height, sampling=sampling)
    G = knn_graph(X, k)
    extent = float(np.hypot(np.ptp(U[:, 0]), np.ptp(U[:, 1])))
    Gb, bad = add_short_circuits(
        X,
        U,
        G,
        n_bad,
        np.random.default_rng(seed),
        min_geodesic=min_geodesic_fraction * extent,
        max_euclid=max_euclid_gaps * LAYER_GAP,
    )
    return X, U, G, Gb, bad


def table1_setting(
    seed: int, n: int = 1000, k: int = TABLE1_K
) -> tuple[FloatArray, FloatArray, Any, Any, np.ndarray, dict[str, FloatArray]]:
    """Seed 000's Table I data (:func:`short_circuited_roll` with three short circuits) and two
    ground truths: ``exact`` (distances on the sheet, "along the manifold") and ``graph``
    (shortest paths over the sheet's own k-NN graph), both condensed (docs/embedders.md)."""
    from scipy.spatial.distance import pdist

    X, U, G, Gb, bad = short_circuited_roll(seed, n, k)
    truth = {"exact": pdist(U), "graph": graph_geodesics(U, k)}
    return X, U, G, Gb, bad, truth


class SwissRollDataset(Dataset["SwissRollDataset.Config"]):
    """Seed 000's Table I roll with its short circuits, drawn from the run's seed (the same
    roll and edges as ``benchmarks/swiss_roll_denoising.py`` for that seed); the graph, the
    sheet coordinates and the injected edges travel in ``meta`` (see the module's docstring).
    Frames have no temporal order (times count them at 1 Hz)."""

    class Config(PluginConfig):
        type: Literal["swiss-roll"] = "swiss-roll"
        points: int = Field(1000, ge=20, le=20000, description="Points on the roll (seed: 1000).")
        sampling: Literal["area", "parameter"] = Field(
            "area",
            description="'area': uniform on the sheet, then rolled up (Table I); 'parameter': "
            "uniform in the spiral's angle (scikit-learn's; the outer turn sparser).",
        )
        height: float = Field(21.0, gt=0.0, description="Height of the roll (roll units).")
        noise: float = Field(
            0.0, ge=0.0, description="Std of Gaussian noise added to the 3-D points (Table I: 0)."
        )
        n_neighbors: int = Field(
            TABLE1_K,
            ge=1,
            le=1000,
            description="k of the k-NN graph the short circuits are added to (give the "
            "graph-based embedders the same k).",
        )
        short_circuits: int = Field(
            3, ge=0, le=100, description="Short-circuit edges injected (Table I: 3; 0: clean)."
        )
        min_geodesic_fraction: float = Field(
            0.5,
            gt=0.0,
            le=1.0,
            description="A short circuit joins points at least this fraction of the sheet's "
            "diagonal apart on the manifold.",
        )
        max_euclid_gaps: float = Field(
            1.5,
            gt=0.0,
            description="... and at most this many layer gaps (2 pi) apart in space.",
        )

    def _seed(self) -> int:
        # the run's seed itself, not a draw from the slot's generator: seed s is the
        # benchmark's (and the tests') roll s
        return int(self.context.get("seed", 0))

    def load(self) -> PoseSequence:
        c = self.config
        X, U, _, Gb, bad = short_circuited_roll(
            self._seed(),
            c.points,
            c.n_neighbors,
            c.short_circuits,
            noise=c.noise,
            height=c.height,
            sampling=c.sampling,
            min_geodesic_fraction=c.min_geodesic_fraction,
            max_euclid_gaps=c.max_euclid_gaps,
        )
        self._last = {
            "frames": int(X.shape[0]),
            "short_circuits": bad.tolist(),
            "short_circuit_euclidean": np.round(
                np.linalg.norm(X[bad[:, 0]] - X[bad[:, 1]], axis=1), 6
            ).tolist(),
            "short_circuit_geodesic": np.round(
                np.linalg.norm(U[bad[:, 0]] - U[bad[:, 1]], axis=1), 6
            ).tolist(),
        }
        self.recorder.text(
            "log",
            f"{self.name()}: {X.shape[0]} points, {c.n_neighbors}-NN graph with "
            f"{bad.shape[0]} short circuit(s) {bad.tolist()}",
        )
        return PoseSequence(
            poses=X,
            times=np.arange(X.shape[0], dtype=np.float64),
            feature_names=("x", "y", "z"),
            meta={
                "source": self.name(),
                "intrinsic": U,
                "neighbourhood_graph": Gb,
                "short_circuits": bad,
            },
        )

    def metrics(self) -> dict[str, Any]:
        return dict(self.__dict__.get("_last", {}))
