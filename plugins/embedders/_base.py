"""Shared machinery of the built-in embedders: parameters, input checks, maps between the spaces.

Every built-in embedder is a :class:`BaseEmbedder`. Its nested pydantic ``Config`` is the single
source of truth for its parameters: :func:`sparsectl.config_init` turns the config's fields into
an ``__init__`` with an explicit keyword signature (what scikit-learn's ``get_params``/``clone``
inspect), so the names, defaults and documentation are written once.

Maps between the spaces
-----------------------
``to_pose(z)`` (control -> pose, what a cursor drives):

- ``nearest``: the pose of the nearest embedded training point (the seeds' choice).
- ``barycentric``: piecewise linear over a Delaunay triangulation of the embedding; continuous.
- ``kernel``: Nadaraya-Watson regression with a Gaussian kernel.

A control point outside the convex hull of the embedding is first clamped to the nearest point of
the hull, so a cursor that leaves the data never produces an extrapolated pose.

``to_control(pose)`` (pose -> control): kernel regression from the training poses by default; the
Isomap family overrides it with the geodesic out-of-sample extension, PCA with its linear map.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import Field, ValidationError

from sparsectl import Embedder, PluginConfig
from sparsectl.types import FloatArray, PoseSequence

if typing.TYPE_CHECKING:
    from typing import Self

__all__ = [
    "BaseEmbedder",
    "MappingConfig",
    "arpack_start",
    "check_poses",
    "classical_mds",
    "temporal_runs",
]


class MappingConfig(PluginConfig):
    """Parameters every built-in embedder shares: how control points map back to poses."""

    to_pose_method: Literal["nearest", "barycentric", "kernel"] = Field(
        "nearest",
        description="Control -> pose map: the nearest training pose (the seeds' choice), "
        "piecewise-linear over a Delaunay triangulation of the embedding, or Gaussian kernel "
        "regression. Points outside the embedding's hull are clamped to the hull first.",
    )
    kernel_bandwidth: float = Field(
        1.0,
        gt=0.0,
        le=100.0,
        description="Bandwidth of the kernel regressions (to_pose 'kernel' and the default "
        "to_control), as a multiple of the median nearest-neighbour spacing of the space the "
        "kernel lives in.",
    )
    kernel_neighbors: int = Field(
        16,
        ge=1,
        le=1000,
        description="How many nearest training points a kernel regression averages over.",
    )


def check_poses(X: Any, *, min_samples: int = 2, name: str = "X") -> FloatArray:
    """Validate an (N, D) pose array: real, finite, 2-D, at least ``min_samples`` rows.

    Raises
    ------
    ValueError
        With one line that says what is wrong (NaN/inf rows are counted and the first is named).
    """
    from sklearn.utils import check_array

    arr = check_array(
        X, dtype=np.float64, ensure_all_finite=False, ensure_min_samples=1, input_name=name
    )
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{name} contains NaN or infinity in {int(bad.sum())} of {arr.shape[0]} rows "
            f"(first: row {first}); mask those frames out (PoseSequence.mask) before fitting"
        )
    if arr.shape[0] < min_samples:
        raise ValueError(
            f"{name} has {arr.shape[0]} sample(s); this embedder needs at least {min_samples}"
        )
    return typing.cast(FloatArray, arr)


def arpack_start(n: int) -> FloatArray:
    """ARPACK's start vector (n,) for every embedder's sparse eigensolve.

    Without ``v0`` ARPACK draws one from its own unseeded generator, so two fits of one config
    differ. The vector is a fixed function of ``n`` (not of the run's seed): the fit is then a
    function of the data and config alone, which is what the fit cache keys on.
    """
    return np.random.default_rng(0).uniform(-1.0, 1.0, n)


def classical_mds(
    D: FloatArray, n_components: int = 2
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Torgerson's classical MDS of a full distance matrix.

    Returns
    -------
    Y : (N, n_components) coordinates (principal axes of the double-centred squared distances)
    eigvals : (n_components,) the eigenvalues used (clipped at 0)
    eigvecs : (N, n_components) the unit eigenvectors
    """
    from scipy.linalg import eigh

    n = D.shape[0]
    D2 = D * D
    # double centring B = -1/2 J D^2 J without forming J
    row = D2.mean(axis=1)
    B = -0.5 * (D2 - row[:, None] - row[None, :] + row.mean())
    k = min(n_components, n)
    if n > 200:
        # ARPACK for the top few eigenpairs (LAPACK's full solver is O(N^3)); a fixed start
        # vector keeps it deterministic, tol=0 asks for machine precision
        from scipy.sparse.linalg import eigsh

        w, V = eigsh(B, k=k, which="LA", v0=arpack_start(n), tol=0.0)
    else:
        w, V = eigh(B, subset_by_index=[n - k, n - 1])
    order = np.argsort(w)[::-1]
    w, V = w[order], V[:, order]
    # a deterministic sign for each axis (largest |component| positive), for reproducible output
    signs = np.sign(V[np.argmax(np.abs(V), axis=0), np.arange(k)])
    signs[signs == 0] = 1.0
    V = V * signs
    w = np.clip(w, 0.0, None)
    Y = V * np.sqrt(w)
    if k < n_components:
        Y = np.hstack([Y, np.zeros((n, n_components - k))])
        w = np.concatenate([w, np.zeros(n_components - k)])
        V = np.hstack([V, np.zeros((n, n_components - k))])
    return Y, w, V


def temporal_runs(times: Any, segments: Any = None, gap: float = 3.0) -> np.ndarray:
    """(N,) ids of the runs of temporally adjacent frames: a new run starts at a segment
    boundary or where the time step exceeds ``gap`` x the median step (frames masked out or
    time ranges left out in between). Without times every frame belongs to one run."""
    if times is None:
        n = 0 if segments is None else len(segments)
        seg = np.zeros(n, np.int64) if segments is None else np.asarray(segments)
        return np.concatenate([[0], np.cumsum(np.diff(seg) != 0)]).astype(np.int64)
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    n = t.shape[0]
    if not np.isfinite(t).all():
        raise ValueError("times must be finite")
    seg = np.zeros(n, np.int64) if segments is None else np.asarray(segments).reshape(-1)
    if seg.shape != (n,):
        raise ValueError(f"segments has {seg.shape[0]} entries, times {n}")
    if n < 2:
        return np.zeros(n, dtype=np.int64)
    dt = np.diff(t)
    cross = seg[1:] != seg[:-1]
    if (dt[~cross] < 0).any():
        raise ValueError("times must be non-decreasing within a segment (frames in temporal order)")
    pos = dt[(dt > 0) & ~cross]
    med = float(np.median(pos)) if pos.size else 0.0
    breaks = cross | ((dt > gap * med) if med > 0 else np.zeros_like(cross))
    return np.concatenate([[0], np.cumsum(breaks)]).astype(np.int64)


def _median_nn_spacing(P: FloatArray) -> float:
    """Median distance from each point to its nearest other point (a natural length unit)."""
    from scipy.spatial import cKDTree

    if P.shape[0] < 2:
        return 1.0
    d, _ = cKDTree(P).query(P, k=2)
    med = float(np.median(d[:, 1]))
    if med <= 0.0:  # many duplicates: fall back to the mean of the non-zero spacings
        nz = d[:, 1][d[:, 1] > 0]
        med = float(nz.mean()) if nz.size else 1.0
    return med


MappingConfigT = TypeVar("MappingConfigT", bound=MappingConfig)


class BaseEmbedder(Embedder[MappingConfigT]):
    """Common behaviour of the built-in embedders (see the module docstring).

    Subclasses implement ``_fit(X, times, graph)`` which sets ``embedding_`` (N, 2) and may set
    more fitted attributes; this class validates parameters and input, and provides the maps.
    """

    Config = MappingConfig
    embedding_: FloatArray
    X_fit_: FloatArray
    n_features_in_: int
    #: whether fit accepts a precomputed neighbourhood graph
    uses_graph: typing.ClassVar[bool] = False

    if typing.TYPE_CHECKING:
        # The parameters are instance attributes set by the __init__ that @config_init writes
        # from the Config fields; mypy cannot see them, so tell it they exist.
        def __getattr__(self, name: str) -> Any: ...

    #: smallest number of samples the method can embed
    min_samples: typing.ClassVar[int] = 3

    # ---------------------------------------------------------------- fitting

    def _checked_config(self) -> MappingConfigT:
        try:
            return self.config
        except ValidationError as exc:
            # pydantic's ValidationError is a ValueError; make the message one clear line
            errs = "; ".join(
                f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()
            )
            raise ValueError(f"invalid {self.name()} parameters: {errs}") from None

    def fit(self, X: Any, times: Any = None, graph: Any = None, segments: Any = None) -> Self:
        """Learn the 2D control space from poses.

        Parameters
        ----------
        X : (N, D) array of poses (finite; mask bad frames out first).
        times : optional (N,) timestamps in seconds (used by the temporal embedders; a gap
            longer than 3 median steps separates motion segments). Ignored by the others.
        graph : optional (N, N) scipy sparse matrix of neighbourhood distances, used instead of
            the k-nearest-neighbour graph by the graph-based embedders (symmetrised).
        segments : optional (N,) ids of the recording segments (trials) of the frames
            (``PoseSequence.segments``): no temporal window or edge joins two segments.

        Returns
        -------
        self
        """
        cfg = self._checked_config()
        Xc = check_poses(X, min_samples=self.min_samples)
        if graph is not None and not self.uses_graph:
            raise ValueError(f"{self.name()} does not use a neighbourhood graph; pass graph=None")
        self.n_features_in_ = Xc.shape[1]
        self._clear_cache()
        if segments is not None:
            seg = np.asarray(segments).reshape(-1)
            if seg.shape != (Xc.shape[0],):
                raise ValueError(f"segments has {seg.shape[0]} entries, X has {Xc.shape[0]} rows")
        self._fit_segments = segments  # read by the temporal embedders during _fit
        try:
            self._fit(Xc, times, graph, cfg)
        finally:
            del self._fit_segments
        emb = np.asarray(self.embedding_, dtype=np.float64)
        if emb.shape != (Xc.shape[0], 2) or not np.isfinite(emb).all():
            # a solver failure must never come out as a silent NaN embedding
            raise RuntimeError(f"{self.name()} produced an invalid embedding {emb.shape}")
        self.embedding_ = emb
        self.X_fit_ = Xc
        return self

    def _fit(self, X: FloatArray, times: Any, graph: Any, cfg: Any) -> None:
        raise NotImplementedError

    def fit_sequence(self, data: PoseSequence) -> Self:
        """Fit on the valid frames of a dataset; ``n_masked_`` counts the frames left out."""
        mask = np.asarray(data.mask, bool)
        segments = None if data.segments is None else np.asarray(data.segments)[mask]
        # a data set that brings its own neighbourhood graph (swiss-roll's short circuits)
        graph = data.meta.get("neighbourhood_graph") if self.uses_graph else None
        if graph is not None:
            graph = graph[mask][:, mask]
        self.fit(data.poses[mask], times=data.times[mask], graph=graph, segments=segments)
        self.n_masked_ = int((~mask).sum())
        return self

    def log_fitted(self, data: PoseSequence) -> None:
        """The seeds' figure in the run's recording: points by motion label and the temporal
        line (the pipeline calls it after fitting or loading the cached fit)."""
        if not self.recorder.enabled:
            return
        from sparsectl.plugins.embedders.command import log_embedding

        mask = np.asarray(data.mask, bool)
        log_embedding(
            self.recorder,
            self.embedding_,
            np.asarray(data.labels)[mask],
            runs=temporal_runs(data.times[mask], np.asarray(data.segments)[mask]),
        )
        masked = getattr(self, "n_masked_", int((~mask).sum()))
        self.recorder.text("log", f"{self.name()}: {masked} masked frames excluded")

    def fit_transform(self, X: Any, y: Any = None, **fit_params: Any) -> FloatArray:
        """Fit and return ``embedding_`` (N, 2). ``y`` is ignored (scikit-learn convention)."""
        return self.fit(X, **fit_params).embedding_

    def transform(self, X: Any) -> FloatArray:
        """scikit-learn alias of :meth:`to_control` for a batch of poses."""
        self._check_fitted()
        Xc = check_poses(X, min_samples=1)
        if Xc.shape[1] != self.n_features_in_:
            raise ValueError(
                f"X has {Xc.shape[1]} features, but {type(self).__name__} is expecting "
                f"{self.n_features_in_} features as input"
            )
        return self.to_control(Xc)

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "embedding_")

    def _check_fitted(self) -> None:
        if not hasattr(self, "embedding_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError(
                f"This {type(self).__name__} instance is not fitted yet. Call 'fit' first."
            )

    # ---------------------------------------------------------------- caches (not saved)

    def _clear_cache(self) -> None:
        self._cache: dict[str, Any] = {}

    def _cached(self, key: str, build: Any) -> Any:
        cache = self.__dict__.setdefault("_cache", {})
        if key not in cache:
            cache[key] = build()
        return cache[key]

    def _restore_state(self, state: Mapping[str, Any]) -> None:
        super()._restore_state(state)
        self._clear_cache()

    # ---------------------------------------------------------------- control -> pose

    def to_pose(self, z: Any, values: Any = None) -> FloatArray:
        """Control point(s) (2,) or (M, 2) -> pose(s) (D,) or (M, D).

        Uses ``to_pose_method``; points outside the embedding's convex hull are clamped to it.
        ``values`` (N, K), one row per training pose, are mapped instead of the poses with the
        same weights (e.g. the robot joint angles retargeted from each training pose): every
        method is a weighted sum of training rows (one-hot, barycentric or kernel weights).
        """
        if (
            self.to_pose_method == "barycentric"
            and isinstance(z, np.ndarray)
            and z.shape == (2,)
            and "embedding_" in self.__dict__
            and (
                values is None
                or (
                    isinstance(values, np.ndarray)
                    and values.ndim == 2
                    and values.shape[0] == self.embedding_.shape[0]
                )
            )
        ):
            # the cursor's hot path: one point, no array bookkeeping
            zx, zy = float(z[0]), float(z[1])
            if math.isfinite(zx) and math.isfinite(zy):
                return self._barycentric_single(zx, zy, self.X_fit_ if values is None else values)
        self._check_fitted()
        V: FloatArray
        if values is not None:
            V = np.asarray(values, dtype=np.float64)
            if V.ndim != 2 or V.shape[0] != self.embedding_.shape[0]:
                raise ValueError(
                    f"values must have one row per training pose ({self.embedding_.shape[0]}), "
                    f"got shape {V.shape}"
                )
        else:
            V = self.X_fit_
        Z = np.asarray(z, dtype=np.float64)
        single = Z.ndim == 1
        Z2 = np.atleast_2d(Z)
        if Z2.ndim != 2 or Z2.shape[1] != 2:
            raise ValueError(f"control points must have shape (2,) or (M, 2), got {Z.shape}")
        if not np.isfinite(Z2).all():
            raise ValueError("control points must be finite")
        method = self.to_pose_method
        if single and method == "barycentric":
            return self._barycentric_single(float(Z2[0, 0]), float(Z2[0, 1]), V)
        Zc = self._clamp_to_hull(Z2)
        if method == "nearest":
            _, idx = self._cached("emb_tree", self._build_emb_tree).query(Zc, k=1)
            out = V[idx]
        elif method == "barycentric":
            out = self._barycentric(Zc, V)
        else:
            out = self._kernel(Zc, self.embedding_, V, "emb")
        return typing.cast(FloatArray, out[0] if single else out)

    def _build_emb_tree(self) -> Any:
        from scipy.spatial import cKDTree

        return cKDTree(self.embedding_)

    def _hull(self) -> dict[str, Any]:
        """Delaunay triangulation of the embedding and its hull edges (for clamping)."""
        from scipy.spatial import Delaunay, QhullError

        E = self.embedding_
        try:
            tri = Delaunay(E)
        except (QhullError, ValueError):
            return {"tri": None}
        hull_edges = tri.convex_hull  # (H, 2) vertex pairs
        a = E[hull_edges[:, 0]]
        b = E[hull_edges[:, 1]]
        ab = b - a
        # a uniform bucket grid over the triangles' bounding boxes: a single query tests only
        # the few triangles of its cell, in plain floats (no array overhead per cursor tick)
        lo = E.min(axis=0)
        span = np.maximum(E.max(axis=0) - lo, 1e-300)
        g = max(1, int(np.sqrt(2.0 * tri.simplices.shape[0])))
        cells: list[list[tuple[float, ...]]] = [[] for _ in range(g * g)]
        T = tri.transform
        P = E[tri.simplices]  # (S, 3, 2)
        c0 = np.clip(((P.min(axis=1) - lo) / span * g).astype(int), 0, g - 1)
        c1 = np.clip(((P.max(axis=1) - lo) / span * g).astype(int), 0, g - 1)
        for sidx in range(tri.simplices.shape[0]):
            v = tri.simplices[sidx]
            rec = (
                float(T[sidx, 0, 0]),
                float(T[sidx, 0, 1]),
                float(T[sidx, 1, 0]),
                float(T[sidx, 1, 1]),
                float(T[sidx, 2, 0]),
                float(T[sidx, 2, 1]),
                int(v[0]),
                int(v[1]),
                int(v[2]),
            )
            for cx in range(c0[sidx, 0], c1[sidx, 0] + 1):
                for cy in range(c0[sidx, 1], c1[sidx, 1] + 1):
                    cells[cx * g + cy].append(rec)
        return {
            "grid": (float(lo[0]), float(lo[1]), g / float(span[0]), g / float(span[1]), g),
            "cells": cells,
            "tri": tri,
            "a": a,
            "ab": ab,
            "ab2": np.maximum((ab * ab).sum(axis=1), 1e-300),
            "T": tri.transform,  # (S, 3, 2) affine maps to barycentric coordinates
            "simplices": tri.simplices,
        }

    def _clamp_to_hull(self, Z: FloatArray) -> FloatArray:
        h = self._cached("hull", self._hull)
        if h["tri"] is None:  # degenerate (collinear) embedding: nothing to clamp against
            return Z
        inside = h["tri"].find_simplex(Z) >= 0
        if inside.all():
            return Z
        out = Z.copy()
        P = Z[~inside]
        # nearest point on each hull segment, then the closest of those
        t = np.clip(((P[:, None, :] - h["a"][None]) * h["ab"][None]).sum(-1) / h["ab2"], 0, 1)
        Q = h["a"][None] + t[..., None] * h["ab"][None]
        best = np.argmin(((Q - P[:, None, :]) ** 2).sum(-1), axis=1)
        out[~inside] = Q[np.arange(P.shape[0]), best]
        return out

    def _barycentric(self, Z: FloatArray, V: FloatArray) -> FloatArray:
        h = self._cached("hull", self._hull)
        if h["tri"] is None:
            return typing.cast(FloatArray, self._kernel(Z, self.embedding_, V, "emb"))
        s = h["tri"].find_simplex(Z)
        # clamped points sit on the hull boundary; rounding may put them a hair outside
        miss = s < 0
        if miss.any():
            _, idx = self._cached("emb_tree", self._build_emb_tree).query(Z[miss], k=1)
            # use a simplex that contains the nearest vertex; barycentric weights then clip
            s[miss] = h["tri"].vertex_to_simplex[idx]
        T = h["T"][s]
        b2 = np.einsum("mij,mj->mi", T[:, :2, :], Z - T[:, 2, :])
        w = np.column_stack([b2, 1.0 - b2.sum(axis=1)])
        w = np.clip(w, 0.0, None)
        w /= w.sum(axis=1, keepdims=True)
        verts = h["simplices"][s]
        return typing.cast(FloatArray, np.einsum("mk,mkd->md", w, V[verts]))

    def _barycentric_single(self, zx: float, zy: float, V: FloatArray) -> FloatArray:
        """One query without batch overhead (a cursor calls this every tick)."""
        h = self._cached("hull", self._hull)
        if h["tri"] is None:
            return self.to_pose(np.array([[zx, zy]]), V)[0]
        x0, y0, sx, sy, g = h["grid"]
        cx = int((zx - x0) * sx)
        cy = int((zy - y0) * sy)
        if 0 <= cx < g and 0 <= cy < g:
            eps = -1e-12
            for t00, t01, t10, t11, r0, r1, v0, v1, v2 in h["cells"][cx * g + cy]:
                dx = zx - r0
                dy = zy - r1
                b0 = t00 * dx + t01 * dy
                b1 = t10 * dx + t11 * dy
                b2 = 1.0 - b0 - b1
                if b0 >= eps and b1 >= eps and b2 >= eps:
                    return typing.cast(FloatArray, b0 * V[v0] + b1 * V[v1] + b2 * V[v2])
        # outside the hull (or on its rim): clamp, then the batch path
        return self._barycentric(self._clamp_to_hull(np.array([[zx, zy]])), V)[0]

    # ---------------------------------------------------------------- kernel regression

    def _kernel(self, Q: FloatArray, src: FloatArray, dst: FloatArray, key: str) -> FloatArray:
        """Nadaraya-Watson regression src -> dst at queries Q with a Gaussian kernel."""
        from scipy.spatial import cKDTree

        tree, h = self._cached(
            f"kernel_{key}",
            lambda: (cKDTree(src), self.kernel_bandwidth * _median_nn_spacing(src)),
        )
        k = min(int(self.kernel_neighbors), src.shape[0])
        d, idx = tree.query(Q, k=k)
        d = np.asarray(d).reshape(Q.shape[0], k)
        idx = np.asarray(idx).reshape(Q.shape[0], k)
        # subtract the nearest distance so far-away queries do not underflow to 0/0
        logw = -((d * d) - (d[:, :1] ** 2)) / (2.0 * h * h)
        w = np.exp(logw)
        w /= w.sum(axis=1, keepdims=True)
        out = np.einsum("mk,mkd->md", w, dst[idx])
        # a query on a training point returns that point's value exactly (interpolating), so
        # to_control(training poses) == embedding_ and to_pose(embedding_) == training poses
        exact = d[:, 0] <= 1e-12 * h
        out[exact] = dst[idx[exact, 0]]
        return typing.cast(FloatArray, out)

    # ---------------------------------------------------------------- pose -> control

    def to_control(self, pose: Any) -> FloatArray:
        """Pose(s) (D,) or (M, D) -> control point(s) (2,) or (M, 2) (kernel regression)."""
        self._check_fitted()
        P, single = self._poses_in(pose)
        out = self._to_control(P)
        return typing.cast(FloatArray, out[0] if single else out)

    def _poses_in(self, pose: Any) -> tuple[FloatArray, bool]:
        P = np.asarray(pose, dtype=np.float64)
        single = P.ndim == 1
        P2 = np.atleast_2d(P)
        if P2.ndim != 2 or P2.shape[1] != self.n_features_in_:
            raise ValueError(
                f"poses must have shape ({self.n_features_in_},) or (M, {self.n_features_in_}), "
                f"got {P.shape}"
            )
        if not np.isfinite(P2).all():
            raise ValueError("poses must be finite")
        return P2, single

    def _to_control(self, P: FloatArray) -> FloatArray:
        return self._kernel(P, self.X_fit_, self.embedding_, "pose")

    # ---------------------------------------------------------------- metrics

    def metrics(self, quality: bool = True) -> dict[str, Any]:
        """Embedding-quality figures on the training data (seed 000's Table II and more).

        ``quality=False`` leaves out the neighbourhood figures (O(N^2) in time for the
        trustworthiness and continuity) and keeps the facts of the fit (graph, BP).
        """
        if not hasattr(self, "embedding_"):
            return {"fitted": False}
        if not quality:
            return {
                "fitted": True,
                "n_samples": int(self.embedding_.shape[0]),
                **self._extra_metrics(),
            }

        def build() -> dict[str, Any]:
            from sparsectl.plugins.embedders.metrics import embedding_report, ground_truth_report

            k = int(getattr(self, "n_neighbors", 8))
            report = embedding_report(
                self.X_fit_, self.embedding_, k=min(k, self.X_fit_.shape[0] - 2)
            )
            data = self.context.get("data")
            if data is not None:  # data that knows its manifold: seed 000's Table I figures
                removed = getattr(self, "removed_edges_", None)
                report.update(ground_truth_report(self.embedding_, data, removed))
            return report

        out = {"fitted": True, "n_samples": int(self.embedding_.shape[0])}
        out.update(self._cached("metrics", build))
        out.update(self._extra_metrics())
        return out

    def _extra_metrics(self) -> dict[str, Any]:
        return {}

    def __sklearn_tags__(self) -> Any:
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64"]
        tags.requires_fit = True
        return tags
