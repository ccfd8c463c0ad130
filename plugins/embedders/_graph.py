"""Neighbourhood graphs for the graph-based embedders, and the optional BP denoising step.

A graph is a symmetric scipy CSR matrix of distances (an entry is an edge). Zero distances
(duplicate poses) are stored as a tiny positive length, because sparse graph routines drop
explicit zeros: duplicates stay connected and land on (almost) the same embedding point.
"""

from __future__ import annotations

import typing
from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import Field

from sparsectl.plugins.embedders._base import BaseEmbedder, MappingConfig
from sparsectl.types import FloatArray

__all__ = [
    "GraphConfig",
    "GraphEmbedder",
    "knn_graph",
    "check_graph",
    "graph_edges",
    "edges_to_graph",
    "connect_components",
    "bridge_report",
]

_EPS_LEN = 1e-9  # relative length given to zero-length edges


def knn_graph(X: FloatArray, k: int) -> Any:
    """Symmetrised k-nearest-neighbour graph (union of the directed kNN relations)."""
    from scipy.sparse import csr_matrix
    from scipy.spatial import cKDTree

    n = X.shape[0]
    if not 1 <= k < n:
        raise ValueError(f"n_neighbors={k} must be smaller than n_samples={n} (and at least 1)")
    d, idx = cKDTree(X).query(X, k=k + 1)
    rows = np.repeat(np.arange(n), k + 1)
    cols = idx.ravel()
    vals = d.ravel()
    keep = rows != cols
    rows, cols, vals = rows[keep], cols[keep], vals[keep]
    scale = float(np.max(vals)) if vals.size else 1.0
    vals = np.maximum(vals, _EPS_LEN * max(scale, 1e-300))
    G = csr_matrix((vals, (rows, cols)), shape=(n, n))
    return G.maximum(G.T).tocsr()


def check_graph(graph: Any, n: int) -> Any:
    """Validate a user-supplied neighbourhood graph and return it symmetric CSR."""
    import scipy.sparse as sp

    if not sp.issparse(graph):
        raise TypeError(
            f"graph must be a scipy sparse (N, N) distance matrix, got {type(graph).__name__}"
        )
    G = sp.csr_matrix(graph, dtype=np.float64)
    if G.shape != (n, n):
        raise ValueError(f"graph has shape {G.shape}, expected ({n}, {n}) for {n} samples")
    G.eliminate_zeros()
    if not np.isfinite(G.data).all() or (G.data < 0).any():
        raise ValueError("graph distances must be finite and non-negative")
    G.setdiag(0)
    G.eliminate_zeros()
    if G.nnz == 0:
        raise ValueError("graph has no edges")
    return G.maximum(G.T).tocsr()


def graph_edges(G: Any) -> tuple[np.ndarray, FloatArray]:
    """Undirected edges (i < j) of a symmetric graph, sorted, and their lengths."""
    import scipy.sparse as sp

    U = sp.triu(G, k=1).tocoo()
    order = np.lexsort((U.col, U.row))
    edges = np.column_stack([U.row[order], U.col[order]]).astype(np.int64)
    return edges, np.asarray(U.data[order], dtype=np.float64)


def edges_to_graph(edges: np.ndarray, weights: FloatArray, n: int) -> Any:
    """Symmetric CSR graph from undirected edges."""
    from scipy.sparse import csr_matrix

    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.asarray(weights, dtype=np.float64)
    G = csr_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n))
    return G.maximum(G.T).tocsr()


def connect_components(G: Any, X: FloatArray) -> tuple[Any, np.ndarray, int]:
    """Join a graph's connected components by a minimum spanning forest over them.

    Every pair of components is linked by its closest pair of points (Euclidean); Kruskal's
    algorithm keeps the shortest of these links that join components not yet joined, so C
    components get C - 1 bridges of the least total length (single linkage, the standard
    repair of a disconnected neighbourhood graph). Ties break by vertex index.

    Returns
    -------
    G : the connected graph
    added : (C - 1, 2) the bridge edges that were added (i < j), shortest first
    n_components : how many components the input graph had
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n_comp, labels = connected_components(G, directed=False)
    if n_comp == 1:
        return G, np.zeros((0, 2), dtype=np.int64), 1
    # the closest pair between component c and every other component (each pair found twice)
    cand: list[tuple[float, int, int, int, int]] = []
    for c in range(n_comp):
        inside = np.flatnonzero(labels == c)
        outside = np.flatnonzero(labels != c)
        d, j = cKDTree(X[inside]).query(X[outside], k=1)
        other = labels[outside]
        order = np.lexsort((outside, d, other))  # per other component: nearest, lowest index
        first = order[np.r_[True, other[order][1:] != other[order][:-1]]]
        for f in first.tolist():
            i, m = int(inside[j[f]]), int(outside[f])
            cand.append((float(d[f]), min(i, m), max(i, m), c, int(other[f])))
    cand.sort()
    parent = list(range(n_comp))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    added: list[tuple[int, int]] = []
    lengths: list[float] = []
    for dist, i, m, ca, cb in cand:
        ra, rb = root(ca), root(cb)
        if ra == rb:
            continue
        parent[ra] = rb
        added.append((i, m))
        lengths.append(dist)
        if len(added) == n_comp - 1:
            break
    e = np.array(added, dtype=np.int64).reshape(-1, 2)
    scale = float(G.data.max()) if G.nnz else 1.0
    w = np.maximum(np.array(lengths), _EPS_LEN * max(scale, 1e-300))
    B = csr_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), G.shape)
    return (G + B).tocsr(), e, int(n_comp)


def bridge_report(lengths: FloatArray, n_components: int) -> str:
    """One line on the bridging: how many components, bridges and how long they are."""
    if n_components <= 1:
        return "graph connected (1 component, no bridges)"
    return (
        f"graph had {n_components} components; added {len(lengths)} bridge edge(s) "
        f"(minimum spanning forest over the components), length {np.min(lengths):.2f}-"
        f"{np.max(lengths):.2f} (median {np.median(lengths):.2f}) x the median graph edge"
    )


class GraphConfig(MappingConfig):
    """Parameters of the graph-based embedders: the neighbourhood graph and its denoising."""

    n_neighbors: int = Field(8, ge=1, le=1000, description="k of the k-nearest-neighbour graph.")
    denoise: Literal["none", "bp"] = Field(
        "none",
        description="Neighbourhood denoising before embedding: 'bp' runs seed 000's "
        "belief-propagation denoiser (the bp_* parameters) and removes the edges it flags.",
    )
    bp_levels: int = Field(
        16, ge=4, le=256, description="Number of candidate latent distances per edge."
    )
    bp_span: float = Field(
        2.5,
        gt=1.0,
        le=20.0,
        description="Candidate distances span [0, bp_span x the largest observed edge].",
    )
    bp_sigma: float = Field(
        1.4,
        gt=0.0,
        description="sigma of the evidence phi and of the Gaussian compatibility (eqs. 3, 6), "
        "in units of bp_scale.",
    )
    bp_slope: float = Field(
        0.2, gt=0.0, description="Slope of the logistic compatibility (eq. 6), per bp_scale."
    )
    bp_ratio: float = Field(
        1.8, gt=0.0, description="The logistic compatibility prefers d_mi > bp_ratio y_mi (eq. 6)."
    )
    bp_scale: float | None = Field(
        None,
        gt=0.0,
        description="Length unit of bp_sigma and bp_slope; None: the median edge length of the "
        "graph (scale-free constants). 1.0 takes the seed's constants literally.",
    )
    bp_tau: float = Field(
        1.2,
        gt=0.0,
        description="Remove edges whose belief mode exceeds bp_tau x the largest edge of the "
        "graph the round starts from (seed 000: 1.2 x the initial graph's).",
    )
    bp_schedule: Literal["random", "synchronous"] = Field(
        "random",
        description="Message schedule: seeded random asynchronous sweeps (the seed's) or "
        "deterministic synchronous (parallel) sweeps.",
    )
    bp_damping: float = Field(
        0.0, ge=0.0, lt=1.0, description="Message damping: new = (1-d) update + d old."
    )
    bp_tol: float = Field(
        1e-4, gt=0.0, description="Converged when no message entry changes by more than this."
    )
    bp_max_sweeps: int = Field(
        30, ge=1, le=10000, description="At most this many sweeps over all messages per round."
    )
    bp_patience: int = Field(
        3,
        ge=0,
        le=10000,
        description="Stop a round's sweeps once every edge's removal decision (belief mode above "
        "tau) held for this many sweeps; 0: only convergence (bp_tol) or bp_max_sweeps.",
    )
    bp_rounds: int = Field(
        5,
        ge=1,
        le=20,
        description="Denoising rounds at most: later rounds re-run BP on the denoised graph but "
        "remove only edges parallel to a short circuit the previous round removed (the slides' "
        "second iteration); stops early when a round removes nothing.",
    )
    bp_backend: Literal["cython", "numpy"] = Field(
        "cython",
        description="Message-passing implementation: the compiled kernel or the NumPy reference.",
    )
    bp_seed: int | None = Field(
        None,
        ge=0,
        description="Seed of the random schedule; None: drawn from the plugin's rng.",
    )


GraphConfigT = TypeVar("GraphConfigT", bound=GraphConfig)


class GraphEmbedder(BaseEmbedder[GraphConfigT]):
    """Base of the graph-based embedders: builds, optionally denoises and connects the graph.

    Fitted attributes: ``graph_edges_`` (M, 2) and ``graph_weights_`` (M,) of the graph that was
    embedded, ``removed_edges_`` (R, 2) what denoising removed, ``bridge_edges_`` (A, 2) what
    was added to reconnect a graph that fell apart, ``n_graph_components_`` the number of
    components before reconnecting, ``denoiser_`` (the fitted :class:`BPDenoiser` or None) and,
    when denoising, ``beliefs_`` (M0, L) over ``bp_edges_`` (M0, 2) on ``bp_support_`` (L,).
    """

    Config = GraphConfig
    uses_graph = True

    def fit_draws_from_rng(self) -> bool:
        """BP's random message schedule is drawn from the rng unless ``bp_seed`` fixes it."""
        return self.denoise == "bp" and self.bp_seed is None

    def _features(self, X: FloatArray, times: Any) -> FloatArray:
        """The space the graph is built in (windowed embedders override)."""
        return X

    def _build_graph(self, F: FloatArray, times: Any, graph: Any) -> Any:
        if graph is not None:
            return check_graph(graph, F.shape[0])
        return knn_graph(F, int(self.n_neighbors))

    def _prepare_graph(self, F: FloatArray, times: Any, graph: Any) -> Any:
        """kNN (or given) graph -> denoised -> connected. Sets the graph attributes."""
        G = self._build_graph(F, times, graph)
        self.removed_edges_ = np.zeros((0, 2), dtype=np.int64)
        self.denoiser_ = None
        # BP's report of the fit, saved with the model so a cached fit reports it too
        self.bp_report_: dict[str, Any] | None = None
        if self.denoise == "bp":
            from sparsectl.plugins.embedders.bp import BPDenoiser

            den = BPDenoiser.from_embedder_params(self.get_params(), rng=self.rng)
            den.fit(F, graph=G)
            self.denoiser_ = den
            self.bp_report_ = den.metrics()
            self.removed_edges_ = den.removed_edges_
            # the beliefs over the initial graph's edges (bp_edges_), on the support bp_support_
            self.beliefs_ = den.beliefs_
            self.bp_support_ = den.support_
            self.bp_edges_ = den.edges_
            G = den.graph_
            if G.nnz == 0:
                raise ValueError(
                    "BP denoising removed every edge of the neighbourhood graph; raise bp_tau "
                    "or n_neighbors"
                )
        median_edge = float(np.median(G.data)) if G.nnz else 0.0
        G, bridges, ncomp = connect_components(G, F)
        self.bridge_edges_ = bridges
        self.n_graph_components_ = ncomp
        self.graph_edges_, self.graph_weights_ = graph_edges(G)
        # bridge lengths in units of the median edge of the graph before bridging
        lengths = np.linalg.norm(F[bridges[:, 0]] - F[bridges[:, 1]], axis=1)
        self.bridge_lengths_ = lengths / median_edge if median_edge > 0 else lengths
        if ncomp > 1:
            self.recorder.text(
                "log", f"{self.name()}: {bridge_report(self.bridge_lengths_, ncomp)}"
            )
        return G

    @property
    def graph_(self) -> Any:
        """The embedded graph as a symmetric scipy CSR distance matrix."""
        self._check_fitted()
        return edges_to_graph(self.graph_edges_, self.graph_weights_, self.embedding_.shape[0])

    def _fitted_state(self) -> dict[str, Any]:
        state = super()._fitted_state()
        state.pop("denoiser_", None)  # its products (beliefs_, removed_edges_) are saved
        return state

    def _restore_state(self, state: Any) -> None:
        super()._restore_state(state)
        self.denoiser_ = None

    def _extra_metrics(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "graph_edges": int(self.graph_edges_.shape[0]),
            "removed_edges": typing.cast(list[Any], self.removed_edges_.tolist()),
            "bridge_edges": typing.cast(list[Any], self.bridge_edges_.tolist()),
            "graph_components_before_bridging": int(self.n_graph_components_),
        }
        lengths = getattr(self, "bridge_lengths_", None)  # absent in models saved before it was
        if lengths is not None:
            out["bridge_lengths_over_median_edge"] = [round(float(v), 6) for v in lengths]
        report = getattr(self, "bp_report_", None)  # absent in models saved before it was
        if report is not None:
            out["bp"] = report
        return out
