"""Hessian LLE (Donoho and Grimes 2003), one of seed 001's five embedders.

For every point, a local tangent basis comes from an SVD of its centred neighbourhood; the
orthonormalised quadratic terms of the tangent coordinates estimate the Hessian of a function on
the neighbourhood. The embedding spans the (near-)null space of the summed Hessian functional,
without the constant vector, scaled to unit variance per axis.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugin import config_init
from sparsectl.plugins.embedders._base import arpack_start
from sparsectl.plugins.embedders._graph import GraphConfig, GraphEmbedder
from sparsectl.types import FloatArray

__all__ = ["HLLEEmbedder", "hessian_functional"]

_D = 2  # the control space is 2D
_NQ = _D * (_D + 1) // 2  # quadratic terms
_MIN_NB = 1 + _D + _NQ  # constant + linear + quadratic columns


def hessian_functional(X: FloatArray, neighbourhoods: list[np.ndarray]) -> Any:
    """The sparse (N, N) Hessian functional H = sum_i W_i^T W_i of Donoho and Grimes."""
    from scipy.sparse import coo_matrix

    rows, cols, vals = [], [], []
    for i, nb in enumerate(neighbourhoods):
        if nb.size < _MIN_NB:
            raise ValueError(
                f"point {i} has {nb.size} neighbours; Hessian LLE needs at least {_MIN_NB} "
                "(raise n_neighbors)"
            )
        Z = X[nb] - X[nb].mean(axis=0)
        U, _, _ = np.linalg.svd(Z, full_matrices=False)
        T = U[:, :_D]  # tangent coordinates of the neighbours
        cols_q = [T[:, a] * T[:, b] for a in range(_D) for b in range(a, _D)]
        Yi = np.column_stack([np.ones(nb.size), T, *cols_q])
        Q, _ = np.linalg.qr(Yi)
        W = Q[:, 1 + _D :]  # (k, _NQ): orthonormal, orthogonal to constant and linear terms
        # normalise each Hessian column to unit sum where possible (a well-conditioned scale)
        s = W.sum(axis=0)
        s[np.abs(s) < 1e-4] = 1.0
        W = W / s
        Hi = W @ W.T
        r, c = np.meshgrid(nb, nb, indexing="ij")
        rows.append(r.ravel())
        cols.append(c.ravel())
        vals.append(Hi.ravel())
    n = X.shape[0]
    H = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), (n, n))
    return H.tocsr()


@config_init
class HLLEEmbedder(GraphEmbedder["HLLEEmbedder.Config"]):
    """Hessian locally linear embedding.

    Neighbourhoods are each point's ``n_neighbors`` nearest neighbours in the (optionally given
    or denoised) graph; at least 6 are needed for a 2D embedding (1 + 2 + 3 columns), so
    seed 001's k = 5 is not possible and the default is 10.
    Fitted: ``embedding_`` (N, 2) with unit variance per axis, ``eigenvalues_`` (2,) of the
    Hessian functional (near 0 for a well-sampled manifold).
    """

    class Config(GraphConfig):
        type: Literal["hlle"] = "hlle"
        n_neighbors: int = Field(
            10, ge=_MIN_NB, le=1000, description="Neighbourhood size (at least 6 for 2D)."
        )

    min_samples = _MIN_NB + 1

    def _fit(self, X: FloatArray, times: Any, graph: Any, cfg: Any) -> None:
        from scipy.linalg import eigh

        if X.shape[1] < _D:
            raise ValueError(
                f"Hessian LLE to 2D needs at least 2 input dimensions, got {X.shape[1]} "
                "feature(s) (n_features = 1 has no 2D tangent space)"
            )
        G = self._prepare_graph(X, times, graph)
        k = int(self.n_neighbors)
        nbs: list[np.ndarray] = []
        for i in range(X.shape[0]):
            lo, hi = G.indptr[i], G.indptr[i + 1]
            idx, d = G.indices[lo:hi], G.data[lo:hi]
            order = np.argsort(d, kind="stable")[:k]
            nbs.append(np.concatenate([[i], idx[order]]))  # the point itself is in its patch
        H = hessian_functional(X, nbs)
        n = X.shape[0]
        if n <= 2500:
            w, V = eigh(H.toarray(), subset_by_index=[0, _D])
        else:
            from scipy.sparse.linalg import eigsh

            w, V = eigsh(H, k=_D + 1, sigma=-1e-6, which="LM", v0=arpack_start(n))
            order = np.argsort(w)
            w, V = w[order], V[:, order]
        # drop the constant vector (smallest eigenvalue); make the rest orthonormal, then unit
        # variance per axis with deterministic signs
        Y = V[:, 1 : _D + 1]
        Y = Y - Y.mean(axis=0)
        Qy, _ = np.linalg.qr(Y)
        Y = Qy * np.sqrt(n)
        signs = np.sign(Y[np.argmax(np.abs(Y), axis=0), np.arange(_D)])
        signs[signs == 0] = 1.0
        self.embedding_ = Y * signs
        self.eigenvalues_ = w[1 : _D + 1]
