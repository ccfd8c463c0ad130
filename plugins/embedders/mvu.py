"""FastMVU (Weinberger, Sha, Zhu and Saul 2006) and BP-FastMVU (seed 000, Table I).

Maximum variance unfolding looks for the centred Gram matrix K of largest trace whose local
distances do not exceed the neighbourhood graph's: K_ii - 2 K_ij + K_jj <= D_ij^2 for every edge.
FastMVU restricts K to the span of the m bottom non-constant eigenvectors Q (N, m) of the graph
Laplacian, K = Q P Q^T with P (m, m) positive semidefinite, which leaves a small SDP::

    maximise tr(P)   subject to   (q_i - q_j)^T P (q_i - q_j) <= D_ij^2 (edges),  P >= 0

solved with clarabel's PSD cone. The smooth Laplacian eigenvectors are orthogonal to the constant
vector, so K is centred for free. The 2D embedding is Q V sqrt(Lambda) from the top two
eigenpairs of P. ``bp-mvu`` is the same on the BP-denoised graph.

The seed does not say whether its FastMVU used equalities with a penalty or inequalities; we use
the inequality (distance non-expansion) form, which is a pure SDP with a unique optimum. The
original's gradient refinement of the SDP solution is not done (the SDP solution is returned).
"""

from __future__ import annotations

from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import Field

from sparsectl.plugin import config_init
from sparsectl.plugins.embedders._base import arpack_start
from sparsectl.plugins.embedders._graph import GraphConfig, GraphEmbedder, graph_edges
from sparsectl.types import FloatArray

__all__ = ["MVUEmbedder", "BPMVUEmbedder", "laplacian_basis", "svec_index"]


def laplacian_basis(G: Any, m: int) -> FloatArray:
    """The m bottom non-constant eigenvectors (N, m) of the (unweighted) graph Laplacian."""
    import scipy.sparse as sp
    from scipy.linalg import eigh

    n = G.shape[0]
    W = (G > 0).astype(np.float64)
    deg = np.asarray(W.sum(axis=1)).ravel()
    Lap = sp.diags(deg) - W
    m = min(m, n - 1)
    if n <= 1500:
        w, V = eigh(Lap.toarray(), subset_by_index=[0, m])
    else:
        from scipy.sparse.linalg import eigsh

        shift = -1e-3 * max(float(deg.mean()), 1.0)
        w, V = eigsh(Lap.tocsc(), k=m + 1, sigma=shift, which="LM", v0=arpack_start(n))
        order = np.argsort(w)
        w, V = w[order], V[:, order]
    return np.asarray(V[:, 1 : m + 1])


def svec_index(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of each entry of clarabel's PSD-triangle vector: the upper triangle,
    column by column (off-diagonal entries scaled by sqrt(2))."""
    rows, cols = [], []
    for j in range(m):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    return np.array(rows), np.array(cols)


def fast_mvu_sdp(
    Q: FloatArray, edges: np.ndarray, d2: FloatArray, max_iter: int = 200
) -> tuple[FloatArray, str]:
    """Solve the FastMVU SDP; returns P (m, m) and clarabel's status string."""
    import clarabel
    import scipy.sparse as sp

    m = Q.shape[1]
    r, c = svec_index(m)
    nv = r.size
    off = r != c
    # Q's columns are orthonormal, so its entries are ~1/sqrt(N) and the constraint rows ~1/N:
    # solving for P' = P / N over sqrt(N) Q keeps both O(1) (unscaled, clarabel stopped with
    # NumericalError on a Table I roll)
    scale = float(Q.shape[0])
    diff = (Q[edges[:, 0]] - Q[edges[:, 1]]) * np.sqrt(scale)  # (E, m)
    A_edges = diff[:, r] * diff[:, c] * np.where(off, np.sqrt(2.0), 1.0)[None, :]
    q = -np.where(off, 0.0, 1.0)  # minimise -tr(P)
    A = sp.vstack([sp.csc_matrix(A_edges), -sp.identity(nv, format="csc")]).tocsc()
    b = np.concatenate([d2, np.zeros(nv)])
    cones = [clarabel.NonnegativeConeT(edges.shape[0]), clarabel.PSDTriangleConeT(m)]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = max_iter
    solver = clarabel.DefaultSolver(sp.csc_matrix((nv, nv)), q, A, b, cones, settings)
    sol = solver.solve()
    x = np.asarray(sol.x)
    P = np.zeros((m, m))
    vals = np.where(off, x / np.sqrt(2.0), x) * scale
    P[r, c] = vals
    P[c, r] = vals
    return P, str(sol.status)


class _MVUConfig(GraphConfig):
    n_eigenvectors: int = Field(
        10,
        ge=2,
        le=200,
        description="m: bottom Laplacian eigenvectors spanning the Gram matrix (FastMVU).",
    )
    max_iter: int = Field(200, ge=10, le=10000, description="Interior-point iterations at most.")


MVUConfigT = TypeVar("MVUConfigT", bound=_MVUConfig)


@config_init
class MVUEmbedder(GraphEmbedder[MVUConfigT]):
    """FastMVU. Fitted: ``embedding_`` (N, 2), ``gram_factor_`` P (m, m), ``basis_`` Q (N, m),
    ``solver_status_`` (clarabel's), ``max_stretch_`` the largest ratio of embedded (full
    rank-m Gram matrix) to graph edge length over all edges (<= 1 up to solver tolerance),
    ``variance_`` tr(K) (the maximised objective), ``explained_`` the share of tr(K) in the
    two axes kept."""

    class Config(_MVUConfig):
        type: Literal["mvu"] = "mvu"

    min_samples = 4

    def _fit(self, X: FloatArray, times: Any, graph: Any, cfg: Any) -> None:
        G = self._prepare_graph(X, times, graph)
        edges, lengths = graph_edges(G)
        # unit median edge for a well-conditioned SDP; the embedding is scaled back afterwards
        unit = float(np.median(lengths)) or 1.0
        d2 = (lengths / unit) ** 2
        Q = laplacian_basis(G, int(self.n_eigenvectors))
        P, status = fast_mvu_sdp(Q, edges, d2, max_iter=int(self.max_iter))
        if status not in ("Solved", "AlmostSolved"):
            raise RuntimeError(f"FastMVU SDP not solved (clarabel status {status})")
        w, V = np.linalg.eigh(P)
        order = np.argsort(w)[::-1][:2]
        w2 = np.clip(w[order], 0.0, None)
        Y = (Q @ V[:, order]) * np.sqrt(w2) * unit
        signs = np.sign(Y[np.argmax(np.abs(Y), axis=0), np.arange(2)])
        signs[signs == 0] = 1.0
        self.embedding_ = Y * signs
        self.gram_factor_ = P
        self.variance_ = float(np.trace(P)) * unit * unit
        self.explained_ = float(w2.sum() / max(np.clip(w, 0, None).sum(), 1e-300))
        self.basis_ = Q
        self.solver_status_ = status
        K = Q @ P @ Q.T
        dk = np.sqrt(
            np.clip(
                K[edges[:, 0], edges[:, 0]]
                + K[edges[:, 1], edges[:, 1]]
                - 2 * K[edges[:, 0], edges[:, 1]],
                0.0,
                None,
            )
        )
        self.max_stretch_ = float(np.max(dk * unit / np.maximum(lengths, 1e-300)))


@config_init
class BPMVUEmbedder(MVUEmbedder["BPMVUEmbedder.Config"]):
    """BP-FastMVU (seed 000, Table I): FastMVU on the BP-denoised neighbourhood graph."""

    class Config(_MVUConfig):
        type: Literal["bp-mvu"] = "bp-mvu"
        denoise: Literal["none", "bp"] = Field(
            "bp", description="Neighbourhood denoising (BP-FastMVU denoises by default)."
        )
