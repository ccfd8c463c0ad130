"""The Isomap family: Isomap, windowed Isomap, ST-Isomap and BP-Isomap.

Isomap (seed 000 eqs. 1-2, seed 001 eq. 3): shortest paths through the neighbourhood graph
approximate geodesic distances; classical (Torgerson) MDS embeds them in 2D.

- ``windowed-isomap`` (seed 001, 2.1): each frame is replaced by the window of the next w frames,
  so local distances compare short trajectories rather than single poses.
- ``st-isomap`` (Jenkins and Mataric 2004; seed 001 uses k = 3 and a factor of 10): on windowed
  distances, the edges to each frame's k best-matching spatio-temporal correspondences are
  shortened by ``c_cts`` and the edges to its temporal neighbours by ``c_atn``.
- ``bp-isomap`` (seed 000, Algorithm 1): Isomap on the graph denoised by belief propagation.

``to_control`` is the geodesic out-of-sample extension: a new pose is attached to its k nearest
training frames, its geodesic distances to all frames are the shortest detours through them, and
the resulting distance profile is projected with the MDS eigenvectors (de Silva and Tenenbaum's
landmark formula with every frame a landmark).
"""

from __future__ import annotations

import typing
from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import Field

from sparsectl.plugin import config_init
from sparsectl.plugins.embedders._base import classical_mds, temporal_runs
from sparsectl.plugins.embedders._graph import GraphConfig, GraphConfigT, GraphEmbedder, knn_graph
from sparsectl.types import FloatArray

__all__ = ["IsomapEmbedder", "WindowedIsomapEmbedder", "STIsomapEmbedder", "BPIsomapEmbedder"]


def segments_from_times(times: Any, n: int, gap: float = 3.0, segments: Any = None) -> np.ndarray:
    """(N,) segment ids: a new segment starts at a recording segment boundary (``segments``,
    e.g. ``PoseSequence.segments``) or where the time step exceeds ``gap`` x the median.

    Without times or segments every frame belongs to one sequence.
    """
    if times is not None and np.asarray(times).reshape(-1).shape[0] != n:
        raise ValueError(
            f"times has {np.asarray(times).reshape(-1).shape[0]} entries, X has {n} rows"
        )
    if times is None and segments is None:
        return np.zeros(n, dtype=np.int64)
    return temporal_runs(times, segments, gap)


def window_features(X: FloatArray, w: int, segments: np.ndarray) -> FloatArray:
    """Each row -> its next w frames concatenated (within its segment; the segment's last frame
    repeats at the end), divided by sqrt(w) so distances stay in pose units (RMS per frame)."""
    n, d = X.shape
    out = np.empty((n, d * w))
    # index of the last frame of each row's segment
    last = np.empty(n, dtype=np.int64)
    ends = np.flatnonzero(np.diff(segments) != 0)
    seg_last = np.concatenate([ends, [n - 1]])
    last = seg_last[np.searchsorted(seg_last, np.arange(n))]
    for s in range(w):
        idx = np.minimum(np.arange(n) + s, last)
        out[:, s * d : (s + 1) * d] = X[idx]
    return typing.cast(FloatArray, out / np.sqrt(w))


@config_init
class IsomapEmbedder(GraphEmbedder[GraphConfigT]):
    """Isomap: geodesic distances on the kNN graph, embedded by classical MDS.

    Fitted attributes (besides the graph ones of :class:`GraphEmbedder`): ``embedding_``
    (N, 2), ``dist_matrix_`` (N, N) geodesic distances, ``eigenvalues_`` (2,),
    ``eigenvectors_`` (N, 2), ``features_`` (N, F) the space the graph lives in.
    """

    class Config(GraphConfig):
        type: Literal["isomap"] = "isomap"

    def _fit(self, X: FloatArray, times: Any, graph: Any, cfg: Any) -> None:
        from scipy.sparse.csgraph import shortest_path

        F = self._features(X, times)
        G = self._prepare_graph(F, times, graph)
        D = shortest_path(G, method="D", directed=False)
        if not np.isfinite(D).all():  # cannot happen after bridging; guard anyway
            raise RuntimeError("geodesic distances are infinite: graph not connected")
        Y, w, V = classical_mds(D, 2)
        self.features_ = F
        self.dist_matrix_ = D
        self.eigenvalues_ = w
        self.eigenvectors_ = V
        self.embedding_ = Y

    def _pose_features(self, P: FloatArray) -> FloatArray:
        """A new pose in the graph's feature space (windowed embedders hold it still)."""
        return P

    def _to_control(self, P: FloatArray) -> FloatArray:
        from scipy.spatial import cKDTree

        F = self._pose_features(P)
        tree = self._cached("feat_tree", lambda: cKDTree(self.features_))
        k = min(int(self.n_neighbors), self.features_.shape[0])
        d, idx = tree.query(F, k=k)
        d = np.asarray(d).reshape(F.shape[0], k)
        idx = np.asarray(idx).reshape(F.shape[0], k)
        D = self.dist_matrix_
        D2mean = self._cached("d2mean", lambda: (D * D).mean(axis=0))
        grand = float(D2mean.mean())
        out = np.empty((F.shape[0], 2))
        lam = self.eigenvalues_
        inv = np.where(lam > 1e-12, 1.0 / np.sqrt(np.where(lam > 1e-12, lam, 1.0)), 0.0)
        for r in range(F.shape[0]):
            g = np.min(d[r][:, None] + D[idx[r]], axis=0)  # geodesic detour through neighbours
            g2 = g * g
            kvec = -0.5 * (g2 - D2mean - g2.mean() + grand)
            out[r] = (kvec @ self.eigenvectors_) * inv
        return out


@config_init
class BPIsomapEmbedder(IsomapEmbedder["BPIsomapEmbedder.Config"]):
    """BP-Isomap (seed 000, Algorithm 1): Isomap on the BP-denoised neighbourhood graph.

    The same as ``isomap`` with ``denoise='bp'``; ``removed_edges_`` lists what BP removed and
    ``denoiser_`` holds the beliefs.
    """

    class Config(GraphConfig):
        type: Literal["bp-isomap"] = "bp-isomap"
        denoise: Literal["none", "bp"] = Field(
            "bp", description="Neighbourhood denoising (BP-Isomap denoises by default)."
        )


class _WindowedConfig(GraphConfig):
    window: int = Field(
        10, ge=1, le=1000, description="Window length w in frames (seed 001: a 10-frame horizon)."
    )


WindowedConfigT = TypeVar("WindowedConfigT", bound=_WindowedConfig)


@config_init
class WindowedIsomapEmbedder(IsomapEmbedder[WindowedConfigT]):
    """Isomap on temporally windowed poses (seed 001): x~_i = (x_i, ..., x_{i+w-1}).

    ``times`` (optional) split the data into segments at gaps, and ``segments`` (optional, the
    recording's trials) at their boundaries; windows never cross a segment end.
    """

    class Config(_WindowedConfig):
        type: Literal["windowed-isomap"] = "windowed-isomap"

    def _features(self, X: FloatArray, times: Any) -> FloatArray:
        self.segments_ = segments_from_times(
            times, X.shape[0], segments=getattr(self, "_fit_segments", None)
        )
        return window_features(X, int(self.window), self.segments_)

    def _pose_features(self, P: FloatArray) -> FloatArray:
        return typing.cast(FloatArray, np.tile(P, (1, int(self.window))) / np.sqrt(self.window))


@config_init
class STIsomapEmbedder(WindowedIsomapEmbedder["STIsomapEmbedder.Config"]):
    """Spatio-temporal Isomap (Jenkins and Mataric 2004) on windowed distances.

    For each frame i, its k_cts best-matching spatio-temporal correspondences are its nearest
    frames (windowed distance) outside its own time window (|i - j| > w), at most one per
    window-long run of frames (distinct trajectories); when ``times`` split the data into
    several trials, they come from the other trials. Edges to them (added when missing) are
    divided by ``c_cts``. The
    edges to the adjacent temporal neighbours i-1, i+1 (added when missing) are divided by
    ``c_atn``. Shortest paths then propagate these correspondences into global ones.
    Fitted: ``correspondences_`` (C, 2) the shortened correspondence edges.
    """

    class Config(_WindowedConfig):
        type: Literal["st-isomap"] = "st-isomap"
        k_cts: int = Field(
            3, ge=1, le=100, description="Spatio-temporal correspondences per frame (seed 001: 3)."
        )
        c_cts: float = Field(
            10.0, ge=1.0, description="Distances to correspondences are divided by this (10)."
        )
        c_atn: float = Field(
            10.0,
            ge=1.0,
            description="Distances to adjacent temporal neighbours are divided by this.",
        )

    def _build_graph(self, F: FloatArray, times: Any, graph: Any) -> Any:
        from scipy.sparse import lil_matrix
        from scipy.spatial import cKDTree

        G0 = super()._build_graph(F, times, graph)
        n = F.shape[0]
        seg = self.segments_
        multi = bool(seg.max() > 0)
        w = max(1, int(self.window))
        kc = int(self.k_cts)
        G = lil_matrix(G0)
        tree = cKDTree(F)
        # enough candidates to find k_cts distinct trajectories outside the own window
        q = min(n, kc * (2 * w + 1) + 2 * w + int(self.n_neighbors) + 2)
        dist, idx = tree.query(F, k=q)
        corr: dict[tuple[int, int], float] = {}
        for i in range(n):
            chosen: list[int] = []
            for d, j in zip(dist[i], idx[i], strict=True):
                j = int(j)
                if j == i:
                    continue
                if multi and seg[j] == seg[i]:
                    continue  # several trials: correspondences come from the other trials
                if seg[j] == seg[i] and abs(j - i) <= w:
                    continue  # inside i's own time window: a temporal neighbour, not a match
                if any(seg[j] == seg[c] and abs(j - c) <= w for c in chosen):
                    continue  # the same trajectory as a correspondence already chosen
                chosen.append(j)
                corr[(min(i, j), max(i, j))] = max(float(d), 1e-12)
                if len(chosen) == kc:
                    break
        for (i, j), d in sorted(corr.items()):
            G[i, j] = d / self.c_cts
            G[j, i] = d / self.c_cts
        for i in range(n - 1):
            if seg[i] == seg[i + 1]:
                v = max(float(np.linalg.norm(F[i] - F[i + 1])), 1e-12) / self.c_atn
                G[i, i + 1] = v
                G[i + 1, i] = v
        self.correspondences_ = np.array(sorted(corr), dtype=np.int64).reshape(-1, 2)
        return G.tocsr()


# used by tests and benchmarks
__all__ += ["segments_from_times", "window_features", "knn_graph"]
