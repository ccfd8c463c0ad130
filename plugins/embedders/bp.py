"""Neighbourhood denoising by loopy belief propagation (seed 000, section III, Algorithm 1 step 2).

The model
---------
Every edge ij of the neighbourhood graph carries a latent length x_ij on a shared discrete set of
candidate lengths ``support_`` (``bp_levels`` values spanning [0, bp_span x the largest observed
edge]) and the observed length y_ij = ||y_i - y_j||.

- Evidence (eq. 3): phi(x_ij) = N(x_ij; y_ij, sigma^2).
- The MRF joins two graph edges ij, jm that share a vertex j. Their compatibility (eqs. 4-6)
  looks at the third side of the triangle i, j, m::

      v_mi = -x_ij (y_i - y_j)/||y_i - y_j|| + x_jm (y_m - y_j)/||y_m - y_j||,   d_mi = ||v_mi||

  so d_mi^2 = x_ij^2 + x_jm^2 - 2 x_ij x_jm cos(angle at j). psi = N(d_mi; y_mi, sigma^2) when i
  and m are adjacent or share a neighbour k != j, and logsig(slope (d_mi - ratio y_mi))
  otherwise (the seed's 0.2 and 1.8). A common neighbour k counts only through edges i-k and
  k-m that close a triangle themselves (their ends share a neighbour; see "Choices").
- Messages (eq. 8) and beliefs (eq. 7) of loopy BP (Yedidia et al.), from uniform messages.

Choices where the seed is silent (also in docs/embedders.md)
------------------------------------------------------------
- Relations through trusted edges: eq. 6's Gaussian case rests on i and m being related, and a
  common neighbour k is that evidence only if the edges i-k and k-m are themselves neighbourhood
  edges. An edge whose ends share no neighbour is the seed's own mark of a possibly noisy edge
  (its case 2), so it cannot vouch for a relation: otherwise two short circuits side by side
  (a-b and a'-b' with a-a', b-b' genuine) make each other's triangles Gaussian, the 4-cycle
  a, b, b', a' holding both at their observed lengths (the slides' harder case, seeds 3 and 16:
  no link above tau in round 1, so no later round starts). Adjacency of i and m still counts
  whatever the edge.
- Scale-free constants: sigma and the logistic slope are in units of ``bp_scale``, by default the
  median edge length, so the denoiser behaves the same whatever the units of the poses
  (``bp_scale=1`` takes the seed's constants literally). sigma is never below one step of the
  candidate grid, so the discrete Gaussians stay resolved.
- Messages are probabilities normalised to sum 1; the products of incoming messages are kept
  rescaled per edge so that nothing underflows (the representation, shared by the kernel and
  the NumPy reference, is described in :mod:`sparsectl.plugins.embedders.bp_inference`).
  Compatibilities are floored at 1e-12 (a robust potential): a message can never become all
  zeros.
- Random schedule: a sweep updates every directed message once, in a fresh random order drawn
  from the seeded generator, each update using the newest messages (asynchronous). The
  synchronous schedule updates all messages from the previous sweep's (parallel, deterministic).
- Convergence: the largest change of any message probability in a sweep is below ``bp_tol``.
- Rounds (the slides' second denoising iteration, which catches adjacent bad links that
  support each other so that the first round removes only the longest): round 1 is the seed's
  step on the whole graph. A further round re-runs BP on the denoised graph, with the seed's
  tau applied to that graph (1.2 x its largest remaining edge), but may remove only edges
  *parallel* to a short circuit the previous round removed: edges joining the neighbourhoods
  of its two endpoints (within ``REEXAMINE_RADIUS`` x its length along edges that close a
  triangle, i.e. on the manifold). A removed
  edge counts as a short circuit when its endpoints have no common neighbour in the denoised
  graph (the seed's own test of unrelated vertices, eq. 6); a removed edge whose endpoints
  still share a neighbour was locally redundant and starts no re-examination. Rounds stop
  when there is nothing to re-examine or nothing was removed. So a clean graph never loses
  more than the first round removes, and a later round cannot drift to 1.2 x a genuine edge
  over the whole graph (the previous rule, tau per round over all edges, removed 12-62
  genuine edges once the graph was clean).

The message sweeps themselves (the compiled kernel and the NumPy reference) are in
:mod:`sparsectl.plugins.embedders.bp_inference`.
"""

from __future__ import annotations

import typing
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sparsectl.plugins.embedders.bp_inference import NumpyBackend, infer_beliefs, kernel_backend
from sparsectl.types import FloatArray

__all__ = ["BPConfig", "BPDenoiser", "MRF", "build_mrf"]


# relative margin of the removal test modes > tau (rounding-level: a candidate length that
# equals tau in exact arithmetic is not above it)
TAU_MARGIN = 1e-9


class BPConfig(BaseModel):
    """Parameters of the BP denoiser (an embedder's ``bp_*`` parameters without the prefix)."""

    model_config = ConfigDict(extra="forbid")

    levels: int = Field(16, ge=4, le=256, description="Number of candidate latent distances.")
    span: float = Field(2.5, gt=1.0, le=20.0, description="Candidates span [0, span x max edge].")
    sigma: float = Field(1.4, gt=0.0, description="sigma of eqs. 3 and 6, in units of scale.")
    slope: float = Field(0.2, gt=0.0, description="Logistic slope of eq. 6, per unit of scale.")
    ratio: float = Field(1.8, gt=0.0, description="Logistic centre d_mi = ratio y_mi (eq. 6).")
    scale: float | None = Field(None, gt=0.0, description="Length unit; None: median edge.")
    tau: float = Field(1.2, gt=0.0, description="Remove edges with mode > tau x max edge.")
    schedule: Literal["random", "synchronous"] = Field("random", description="Message schedule.")
    damping: float = Field(0.0, ge=0.0, lt=1.0, description="Message damping.")
    tol: float = Field(1e-4, gt=0.0, description="Convergence tolerance on message entries.")
    max_sweeps: int = Field(30, ge=1, le=10000, description="Sweeps per round at most.")
    patience: int = Field(
        3,
        ge=0,
        le=10000,
        description="Stop a round once every edge's removal decision held for this many "
        "sweeps (0: only convergence or max_sweeps stop it).",
    )
    rounds: int = Field(5, ge=1, le=20, description="Denoising rounds at most.")
    backend: Literal["cython", "numpy"] = Field("cython", description="Implementation.")
    seed: int | None = Field(None, ge=0, description="Seed of the random schedule.")


# --------------------------------------------------------------------------- the MRF


class MRF(typing.NamedTuple):
    """The pairwise MRF over the edges of a neighbourhood graph.

    P MRF edges join graph edges ``a[p] < b[p]`` that share a vertex. Directed message
    ``2p`` goes a[p] -> b[p] (a function of x_b), ``2p + 1`` goes b[p] -> a[p].
    """

    y: FloatArray  # (M,) observed edge lengths
    a: np.ndarray  # (P,) int64
    b: np.ndarray  # (P,) int64
    cos: FloatArray  # (P,) cosine of the angle at the shared vertex
    y_third: FloatArray  # (P,) observed length of the triangle's third side
    gaussian: np.ndarray  # (P,) uint8: 1 for the common-neighbour (Gaussian) case
    src: np.ndarray  # (2P,) int64 source edge of each message
    dst: np.ndarray  # (2P,) int64 target edge of each message
    in_ptr: np.ndarray  # (M+1,) int64 CSR of the messages into each edge
    in_msg: np.ndarray  # (2P,) int64


def _adjacency(edges: np.ndarray, n: int) -> Any:
    """The symmetric 0/1 CSR adjacency of the undirected ``edges`` (E, 2) over n vertices."""
    import scipy.sparse as sp

    rows, cols = np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]]
    A = sp.csr_matrix((np.ones(rows.size), (rows, cols)), (n, n))
    A.data[:] = 1.0  # a repeated edge is still one edge
    return A


def _closes_triangle(A: Any, edges: np.ndarray) -> np.ndarray:
    """Mask over ``edges``: the ends share a neighbour in the graph of adjacency A (eq. 6's
    test of related vertices, applied to the edge's own ends)."""
    if edges.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    return np.asarray((A @ A)[edges[:, 0], edges[:, 1]]).ravel() > 0


def build_mrf(X: FloatArray, edges: np.ndarray) -> MRF:
    """Build seed 000's MRF for the undirected graph ``edges`` (M, 2) over points X (N, D)."""

    n = X.shape[0]
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    m = e.shape[0]
    y = np.linalg.norm(X[e[:, 0]] - X[e[:, 1]], axis=1)
    # incidence slots sorted by (vertex, edge); every pair of slots of one vertex is an MRF
    # edge, in the order (vertex, first edge, second edge)
    slot_v = np.concatenate([e[:, 0], e[:, 1]])
    slot_e = np.tile(np.arange(m, dtype=np.int64), 2)
    order = np.lexsort((slot_e, slot_v))
    slot_v, slot_e = slot_v[order], slot_e[order]
    deg = np.bincount(slot_v, minlength=n)
    start = np.concatenate([[0], np.cumsum(deg)[:-1]])
    pos = np.arange(slot_v.size) - start[slot_v]
    partners = deg[slot_v] - 1 - pos  # later slots of the same vertex
    first = np.repeat(np.arange(slot_v.size), partners)
    ends = np.cumsum(partners)
    second = first + 1 + (np.arange(first.size) - np.repeat(ends - partners, partners))
    a, b, v = slot_e[first], slot_e[second], slot_v[first]
    # the other endpoints: i of edge a, m of edge b
    ia = np.where(e[a, 0] == v, e[a, 1], e[a, 0])
    mb = np.where(e[b, 0] == v, e[b, 1], e[b, 0])
    ua = X[ia] - X[v]
    ub = X[mb] - X[v]
    na = np.linalg.norm(ua, axis=1)
    nb = np.linalg.norm(ub, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.einsum("pd,pd->p", ua, ub) / (na * nb)
    # a duplicate point has no direction: treat the angle as a right angle (documented)
    cos = np.where((na > 0) & (nb > 0), np.clip(cos, -1.0, 1.0), 0.0)
    y_third = np.linalg.norm(X[ia] - X[mb], axis=1)
    A = _adjacency(e, n)
    if a.size:
        adj = np.asarray(A[ia, mb]).ravel() > 0
        # common neighbours k != j through edges that close a triangle (module notes): j
        # itself is counted when both of the MRF edge's graph edges close one
        tri = _closes_triangle(A, e)
        T = _adjacency(e[tri], n)
        via = np.asarray((T @ T)[ia, mb]).ravel() - (tri[a] & tri[b])
        gaussian = (adj | (via >= 1)).astype(np.uint8)
    else:
        gaussian = np.zeros(0, dtype=np.uint8)
    P = a.size
    src = np.empty(2 * P, dtype=np.int64)
    dst = np.empty(2 * P, dtype=np.int64)
    src[0::2], dst[0::2] = a, b
    src[1::2], dst[1::2] = b, a
    order = np.argsort(dst, kind="stable")
    counts = np.bincount(dst, minlength=m)
    in_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return MRF(y, a, b, cos, y_third, gaussian, src, dst, in_ptr, order.astype(np.int64))


# --------------------------------------------------------------------------- rounds

REEXAMINE_RADIUS = 1.0
"""A later round re-examines edges joining the neighbourhoods of the two ends of a short circuit
removed in the previous round: the points within REEXAMINE_RADIUS x its length of each end,
measured along the denoised graph's edges that close a triangle (whose ends share a
neighbour), so the neighbourhoods stay on the manifold rather than crossing over the other bad
links, which close no triangle."""


def _parallel_edges(
    edges: np.ndarray, lengths: FloatArray, alive: np.ndarray, removed: np.ndarray, n: int
) -> np.ndarray:
    """Mask over ``edges``: alive edges parallel to a removed short circuit.

    A removed edge (i, j) is a short circuit when i and j have no common neighbour in the
    denoised graph (``alive`` edges): the seed's test of unrelated vertices (eq. 6). Its
    parallels join the ball of radius REEXAMINE_RADIUS x y_ij around i to the one around j,
    distances measured along the alive edges that close a triangle.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    out = np.zeros(edges.shape[0], dtype=bool)
    if not alive.any():  # nothing left to re-examine
        return out
    e = edges[alive]
    # duplicate points give zero lengths: keep them as (tiny) edges of the weighted graph
    w = np.maximum(lengths[alive], 1e-12 * max(float(lengths.max()), 1e-300))
    B = _adjacency(e, n)
    # the balls are measured along edges that close a triangle (their ends share a neighbour):
    # they stay on the manifold instead of crossing over the other bad links themselves
    tri = _closes_triangle(B, e)
    et, wt = e[tri], w[tri]
    T = sp.csr_matrix(
        (np.r_[wt, wt], (np.r_[et[:, 0], et[:, 1]], np.r_[et[:, 1], et[:, 0]])), (n, n)
    )
    u, v = edges[:, 0], edges[:, 1]
    for r in removed:
        i, j = int(edges[r, 0]), int(edges[r, 1])
        if B[i].multiply(B[j]).nnz:  # a common neighbour: locally redundant, not a short circuit
            continue
        radius = REEXAMINE_RADIUS * float(lengths[r])
        D = dijkstra(T, directed=False, indices=[i, j], limit=radius)
        ni, nj = np.isfinite(D[0]), np.isfinite(D[1])
        out |= (ni[u] & nj[v]) | (nj[u] & ni[v])
    return out & alive


# --------------------------------------------------------------------------- the denoiser


class BPDenoiser:
    """Seed 000's neighbourhood denoiser as a component of its own.

    Parameters
    ----------
    config : :class:`BPConfig` or a mapping of its fields (defaults: the seed's choices).
    rng : numpy Generator for the random schedule when ``config.seed`` is None.

    Fitted attributes
    -----------------
    edges_ : (M, 2) edges of the input graph (i < j); lengths_ : (M,) observed lengths
    support_ : (L,) candidate latent lengths; beliefs_ : (M, L) final beliefs (eq. 7)
    modes_ : (M,) belief modes; tau_ : the first round's removal threshold (absolute),
    taus_ : every round's
    removed_edges_ : (R, 2) removed edges; removed_round_ : (R,) the round that removed each
    graph_ : the denoised symmetric CSR graph
    sweeps_ : sweeps run per round; converged_ : per round; examined_ : edges each round could
    remove (all in round 1, the parallels of removed short circuits later); sigma_, slope_,
    scale_: the absolute constants used
    """

    def __init__(
        self,
        config: BPConfig | Mapping[str, Any] | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.cfg = config if isinstance(config, BPConfig) else BPConfig(**dict(config or {}))
        self.rng = rng if rng is not None else np.random.default_rng(0)

    @classmethod
    def from_embedder_params(
        cls, params: Mapping[str, Any], rng: np.random.Generator | None = None
    ) -> BPDenoiser:
        """Build from an embedder's ``bp_*`` parameters."""
        cfg = {k[3:]: v for k, v in params.items() if k.startswith("bp_")}
        return cls(BPConfig(**cfg), rng=rng)

    def _backend(self) -> Any:
        return NumpyBackend() if self.cfg.backend == "numpy" else kernel_backend()

    def fit(self, X: FloatArray, graph: Any) -> BPDenoiser:
        """Denoise ``graph`` (symmetric sparse distances) over the points X (N, D)."""
        from sparsectl.plugins.embedders._graph import edges_to_graph, graph_edges

        cfg = self.cfg
        X = np.asarray(X, dtype=np.float64)
        edges, weights = graph_edges(graph)
        if edges.shape[0] == 0:
            raise ValueError("BP denoising needs a graph with at least one edge")
        lengths = np.linalg.norm(X[edges[:, 0]] - X[edges[:, 1]], axis=1)
        ymax = float(lengths.max())
        if ymax <= 0:
            raise ValueError("every edge of the graph has length 0 (all points identical)")
        scale = float(cfg.scale) if cfg.scale is not None else float(np.median(lengths))
        if scale <= 0:
            scale = float(lengths[lengths > 0].mean())
        grid = np.linspace(0.0, cfg.span * ymax, cfg.levels)
        sigma = max(cfg.sigma * scale, float(grid[1] - grid[0]))
        slope = cfg.slope / scale
        taus: list[float] = []
        seed = cfg.seed if cfg.seed is not None else int(self.rng.integers(0, 2**31 - 1))
        order_rng = np.random.default_rng(seed)
        backend = self._backend()

        L = grid.size
        beliefs = np.full((edges.shape[0], L), 1.0 / L)
        alive = np.ones(edges.shape[0], dtype=bool)
        removed_round = np.full(edges.shape[0], -1, dtype=np.int64)
        sweeps: list[int] = []
        converged: list[bool] = []
        candidates = np.ones(edges.shape[0], dtype=bool)  # round 1 examines every edge
        examined: list[int] = []
        for rnd in range(cfg.rounds):
            idx = np.flatnonzero(alive)
            # the seed's tau applied to the graph this round starts from: 1.2 x its largest edge
            tau = cfg.tau * float(lengths[idx].max())
            taus.append(tau)
            examined.append(int(candidates[idx].sum()))
            mrf = build_mrf(X, edges[idx])
            b, n_sw, done = infer_beliefs(
                backend,
                mrf,
                grid,
                sigma=sigma,
                slope=slope,
                ratio=cfg.ratio,
                schedule=cfg.schedule,
                damping=cfg.damping,
                tol=cfg.tol,
                max_sweeps=cfg.max_sweeps,
                rng=order_rng,
                patience=cfg.patience,
                threshold=tau * (1.0 + TAU_MARGIN),
            )
            beliefs[idx] = b
            sweeps.append(n_sw)
            converged.append(done)
            modes = grid[np.argmax(b, axis=1)]
            # "exceeds": a level equal to tau in exact arithmetic (span x i / (levels - 1) =
            # tau, e.g. span 3 with 16 levels) must not count, whatever the rounding of the two
            bad = (modes > tau * (1.0 + TAU_MARGIN)) & candidates[idx]
            if not bad.any():
                break
            alive[idx[bad]] = False
            removed_round[idx[bad]] = rnd
            if rnd + 1 < cfg.rounds:
                candidates = _parallel_edges(edges, lengths, alive, idx[bad], X.shape[0])
                if not candidates[alive].any():
                    break
        self.edges_ = edges
        self.lengths_ = lengths
        self.support_ = grid
        self.beliefs_ = beliefs
        self.modes_ = grid[np.argmax(beliefs, axis=1)]
        self.tau_ = taus[0]
        self.taus_ = taus
        self.scale_ = scale
        self.sigma_ = sigma
        self.slope_ = slope
        self.seed_ = seed
        gone = ~alive
        self.removed_edges_ = edges[gone]
        self.removed_round_ = removed_round[gone]
        self.sweeps_ = sweeps
        self.converged_ = converged
        self.examined_ = examined
        # the graph's own weights (zero-length duplicates keep their tiny positive length)
        self.graph_ = edges_to_graph(edges[alive], weights[alive], X.shape[0])
        if not alive.any():
            self.graph_ = edges_to_graph(np.zeros((0, 2), np.int64), np.zeros(0), X.shape[0])
        return self

    def metrics(self) -> dict[str, Any]:
        """Facts about the last fit (JSON-serialisable)."""
        return {
            "backend": self.cfg.backend,
            "schedule": self.cfg.schedule,
            "seed": int(self.seed_),
            "sweeps_per_round": [int(s) for s in self.sweeps_],
            "converged_per_round": [bool(c) for c in self.converged_],
            "tau_per_round": [float(t) for t in self.taus_],
            "examined_per_round": [int(v) for v in self.examined_],
            "removed_per_round": np.bincount(
                self.removed_round_, minlength=len(self.taus_)
            ).tolist(),
            "scale": float(self.scale_),
            "removed_edges": self.removed_edges_.tolist(),
        }
