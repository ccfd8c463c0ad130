"""Loopy belief propagation on the edge MRF of :mod:`sparsectl.plugins.embedders.bp`.

One job: given an :class:`~sparsectl.plugins.embedders.bp.MRF`, the candidate lengths and the
constants, run the message sweeps (eq. 8) from uniform messages and return the beliefs (eq. 7).
Two implementations of the same sweeps live here: the compiled kernel ``_bp_kernel`` and the
NumPy reference (:class:`NumpyBackend`); for one seed and schedule they agree to 1e-9.
"""

from __future__ import annotations

import typing
from typing import TYPE_CHECKING, Any

import numpy as np

from sparsectl.types import FloatArray

if TYPE_CHECKING:
    from sparsectl.plugins.embedders.bp import MRF

__all__ = ["PSI_FLOOR", "NumpyBackend", "incoming_sum", "infer_beliefs", "kernel_backend"]

PSI_FLOOR = 1e-12


class NumpyBackend:
    """The reference implementation of the psi tables and the two sweep schedules."""

    name = "numpy"

    @staticmethod
    def build_psi(
        mrf: MRF, grid: FloatArray, sigma: float, slope: float, ratio: float
    ) -> FloatArray:
        """(P, L, L) compatibilities psi_p[u, v] = psi(x_a = grid[u], x_b = grid[v])."""
        P, L = mrf.a.size, grid.size
        psi = np.empty((P, L, L))
        g2 = grid[:, None] ** 2 + grid[None, :] ** 2
        gg = 2.0 * grid[:, None] * grid[None, :]
        for lo in range(0, P, 4096):
            hi = min(P, lo + 4096)
            d2 = g2[None] - gg[None] * mrf.cos[lo:hi, None, None]
            d = np.sqrt(np.maximum(d2, 0.0))
            yt = mrf.y_third[lo:hi, None, None]
            gauss = np.exp(-((d - yt) ** 2) / (2.0 * sigma * sigma))
            logsig = 1.0 / (1.0 + np.exp(-slope * (d - ratio * yt)))
            block = np.where(mrf.gaussian[lo:hi, None, None] == 1, gauss, logsig)
            psi[lo:hi] = np.maximum(block, PSI_FLOOR)
        return psi

    @staticmethod
    def _update(
        k: int,
        psi: FloatArray,
        logphi: FloatArray,
        logm: FloatArray,
        pm: FloatArray,
        S: FloatArray,
        src: np.ndarray,
        damping: float,
    ) -> FloatArray:
        """The new normalised message k (probabilities) from the current state (eq. 8)."""
        s = src[k]
        logh = logphi[s] + S[s] - logm[k ^ 1]  # product over incoming except the reverse one
        h = np.exp(logh - logh.max())
        p = k >> 1
        new = psi[p].T @ h if (k & 1) == 0 else psi[p] @ h
        new = new / new.sum()
        if damping > 0.0:
            new = (1.0 - damping) * new + damping * pm[k]
        return typing.cast(FloatArray, new)

    def sweep_async(
        self,
        psi: FloatArray,
        logphi: FloatArray,
        logm: FloatArray,
        pm: FloatArray,
        S: FloatArray,
        mrf: MRF,
        order: np.ndarray,
        damping: float,
    ) -> float:
        """Update the messages one by one in ``order`` (in place); the largest change."""
        delta = 0.0
        for k in order:
            k = int(k)
            pnew = self._update(k, psi, logphi, logm, pm, S, mrf.src, damping)
            new = np.log(pnew)
            d = mrf.dst[k]
            S[d] = S[d] + (new - logm[k])
            delta = max(delta, float(np.max(np.abs(pnew - pm[k]))))
            logm[k] = new
            pm[k] = pnew
        return delta

    def sweep_sync(
        self,
        psi: FloatArray,
        logphi: FloatArray,
        logm: FloatArray,
        pm: FloatArray,
        S: FloatArray,
        mrf: MRF,
        damping: float,
    ) -> float:
        """Update every message from the previous sweep's messages (in place)."""
        src = mrf.src
        if src.size == 0:
            return 0.0
        logh = logphi[src] + S[src] - logm[np.arange(src.size) ^ 1]
        h = np.exp(logh - logh.max(axis=1, keepdims=True))
        new = np.empty_like(logm)
        new[0::2] = np.einsum("puv,pu->pv", psi, h[0::2])
        new[1::2] = np.einsum("puv,pv->pu", psi, h[1::2])
        new /= new.sum(axis=1, keepdims=True)
        if damping > 0.0:
            new = (1.0 - damping) * new + damping * pm
        delta = float(np.max(np.abs(new - pm)))
        logm[:] = np.log(new)
        pm[:] = new
        S[:] = incoming_sum(logm, mrf)
        return delta


def incoming_sum(logm: FloatArray, mrf: MRF) -> FloatArray:
    """S[e] = sum of the log messages into edge e, accumulated in CSR order (as the kernel)."""
    m = mrf.in_ptr.size - 1
    S = np.zeros((m, logm.shape[1]))
    deg = np.diff(mrf.in_ptr)
    for t in range(int(deg.max()) if m else 0):
        rows = np.flatnonzero(deg > t)
        S[rows] = S[rows] + logm[mrf.in_msg[mrf.in_ptr[rows] + t]]
    return S


class _KernelBackend:
    """The compiled kernel behind the same interface."""

    name = "cython"

    def __init__(self, mod: Any) -> None:
        self.mod = mod

    def build_psi(
        self, mrf: MRF, grid: FloatArray, sigma: float, slope: float, ratio: float
    ) -> FloatArray:
        psi = np.empty((mrf.a.size, grid.size, grid.size))
        self.mod.build_psi(
            grid, mrf.cos, mrf.y_third, mrf.gaussian, sigma, slope, ratio, PSI_FLOOR, psi
        )
        return psi

    def sweep_async(
        self,
        psi: FloatArray,
        logphi: FloatArray,
        logm: FloatArray,
        pm: FloatArray,
        S: FloatArray,
        mrf: MRF,
        order: np.ndarray,
        damping: float,
    ) -> float:
        return float(
            self.mod.sweep_async(psi, logphi, logm, pm, S, mrf.src, mrf.dst, order, damping)
        )

    def sweep_sync(
        self,
        psi: FloatArray,
        logphi: FloatArray,
        logm: FloatArray,
        pm: FloatArray,
        S: FloatArray,
        mrf: MRF,
        damping: float,
    ) -> float:
        return float(
            self.mod.sweep_sync(psi, logphi, logm, pm, S, mrf.src, mrf.in_ptr, mrf.in_msg, damping)
        )


def kernel_backend() -> _KernelBackend:
    """The compiled kernel (ImportError with the fix when the extension was not built)."""
    try:
        from sparsectl.plugins.embedders import _bp_kernel  # type: ignore[attr-defined]
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "the compiled BP kernel sparsectl.plugins.embedders._bp_kernel is missing; "
            "re-install the package (pip install -e .) or use bp_backend='numpy'"
        ) from exc
    return _KernelBackend(_bp_kernel)


def infer_beliefs(
    backend: Any,
    mrf: MRF,
    grid: FloatArray,
    *,
    sigma: float,
    slope: float,
    ratio: float,
    schedule: str,
    damping: float,
    tol: float,
    max_sweeps: int,
    rng: np.random.Generator,
) -> tuple[FloatArray, int, bool]:
    """Beliefs (M, L) over ``grid`` for every graph edge, the sweeps run and convergence.

    ``schedule`` "random" draws a fresh order of all directed messages from ``rng`` for each
    sweep (asynchronous updates); "synchronous" updates every message from the previous sweep.
    """
    L = grid.size
    psi = backend.build_psi(mrf, grid, sigma, slope, ratio=ratio)
    logphi = -((grid[None, :] - mrf.y[:, None]) ** 2) / (2.0 * sigma * sigma)
    logm = np.full((mrf.src.size, L), -np.log(L))
    pm = np.full((mrf.src.size, L), 1.0 / L)
    S = incoming_sum(logm, mrf)
    done = False
    n_sw = 0
    for _ in range(max_sweeps):
        n_sw += 1
        if schedule == "random":
            order = rng.permutation(mrf.src.size).astype(np.int64)
            delta = backend.sweep_async(psi, logphi, logm, pm, S, mrf, order, damping)
        else:
            delta = backend.sweep_sync(psi, logphi, logm, pm, S, mrf, damping)
        if delta < tol:
            done = True
            break
    del psi
    S = incoming_sum(logm, mrf)
    logb = logphi + S
    b = np.exp(logb - logb.max(axis=1, keepdims=True))
    b /= b.sum(axis=1, keepdims=True)
    return b, n_sw, done
