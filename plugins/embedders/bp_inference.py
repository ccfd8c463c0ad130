"""Loopy belief propagation on the edge MRF of :mod:`sparsectl.plugins.embedders.bp`.

One job: given an :class:`~sparsectl.plugins.embedders.bp.MRF`, the candidate lengths and the
constants, run the message sweeps (eq. 8) from uniform messages and return the beliefs (eq. 7).
Two implementations of the same sweeps live here: the compiled kernel ``_bp_kernel`` and the
NumPy reference (:class:`NumpyBackend`); for one seed and schedule they agree to 1e-9.

Representation (shared by both implementations)
-----------------------------------------------
- Messages are probabilities normalised to sum 1 (double precision). The evidence of an edge
  times the messages into it, ``S[e]``, is kept up to a positive factor per edge (only ratios
  matter): it is formed afresh (rescaled by its largest entry after every ``GROUP`` factors) at
  the start of every synchronous sweep and of every ``REFRESH``-th asynchronous one; the
  asynchronous schedule updates it in place, ``S[d] *= new / old`` (exact up to rounding:
  about 1e-16 relative per update), rescaling whenever its largest entry leaves [S_LO, S_HI].
  Nothing underflows that matters: a message entry is at least ``PSI_FLOOR / L`` (the tables
  are floored and at most 1), so GROUP factors cannot push the largest entry of a product
  below (PSI_FLOOR / L) ** GROUP ~ 1e-210; an entry of a product more than ~1e-180 below its
  edge's largest is kept only approximately until the next fresh product, and it contributes
  less than 1e-160 (relative) to any message. A level whose evidence is more than 745 nats
  below the edge's best (phi underflows to 0) carries no weight in that edge's outgoing
  messages. The beliefs at the end are formed in the log domain from the messages and the
  unscaled log evidence.
- The compatibility tables psi[p] (L x L) are symmetric, so both messages of an MRF edge use
  ``psi[p] @ h``. Their values are rounded to single precision (about 7 significant digits,
  relative error at most 6e-8: far below the model's own approximations) because one table is
  read per message at random and that memory traffic is what bounds the random schedule. The
  kernel stores the upper triangle row by row (``L (L + 1) / 2`` floats per MRF edge) with the
  MRF edge's two graph edges in one cache-line-aligned record (576 bytes at 16 levels); the
  reference keeps full tables holding the same values (widened to float64, so its per-message
  products need no conversion).
"""

from __future__ import annotations

import typing
from typing import TYPE_CHECKING, Any

import numpy as np

from sparsectl.types import FloatArray

if TYPE_CHECKING:
    from sparsectl.plugins.embedders.bp import MRF

__all__ = [
    "GROUP",
    "PSI_FLOOR",
    "NumpyBackend",
    "incoming_product",
    "incoming_sum",
    "infer_beliefs",
    "kernel_backend",
]

PSI_FLOOR = 1e-12
#: factors multiplied into a fresh incoming product between two rescalings
GROUP = 16
#: an incrementally updated product is rescaled when its largest entry leaves [S_LO, S_HI]
S_LO, S_HI = 1e-100, 1e100
#: the asynchronous schedule forms the incoming products afresh every REFRESH sweeps (and
#: carries the in-place products over in between)
REFRESH = 4


def psi_values(mrf: MRF, grid: FloatArray, sigma: float, slope: float, ratio: float) -> FloatArray:
    """(P, L, L) compatibilities psi_p[u, v] = psi(x_a = grid[u], x_b = grid[v]) (eq. 6), in
    double precision and floored; symmetric in u, v."""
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


def incoming_product(phi: FloatArray, m: FloatArray, mrf: MRF) -> FloatArray:
    """S[e] = phi[e] times the messages into edge e (up to a positive factor per edge).

    Multiplied in CSR order and divided by the row's largest entry after every GROUP factors,
    exactly as the kernel does.
    """
    M = mrf.in_ptr.size - 1
    S = np.array(phi, dtype=np.float64, copy=True)
    deg = np.diff(mrf.in_ptr)
    for t in range(int(deg.max()) if M else 0):
        rows = np.flatnonzero(deg > t)
        block = S[rows] * m[mrf.in_msg[mrf.in_ptr[rows] + t]]
        if (t + 1) % GROUP == 0:
            block /= block.max(axis=1, keepdims=True)
        S[rows] = block
    return S


def incoming_sum(logm: FloatArray, mrf: MRF) -> FloatArray:
    """S[e] = sum of the log messages into edge e (for the beliefs, eq. 7)."""
    M = mrf.in_ptr.size - 1
    S = np.zeros((M, logm.shape[1]))
    deg = np.diff(mrf.in_ptr)
    for t in range(int(deg.max()) if M else 0):
        rows = np.flatnonzero(deg > t)
        S[rows] = S[rows] + logm[mrf.in_msg[mrf.in_ptr[rows] + t]]
    return S


class NumpyBackend:
    """The reference implementation of the psi tables and the two sweep schedules."""

    name = "numpy"

    @staticmethod
    def build_psi(
        mrf: MRF, grid: FloatArray, sigma: float, slope: float, ratio: float
    ) -> FloatArray:
        """(P, L, L) tables of the single-precision values (see the module notes), widened to
        float64 so that NumPy's per-message products need no conversion."""
        psi = psi_values(mrf, grid, sigma, slope, ratio).astype(np.float32)
        return psi.astype(np.float64)

    def sweep_async(
        self,
        psi: FloatArray,
        phi: FloatArray,
        m: FloatArray,
        mrf: MRF,
        order: np.ndarray,
        damping: float,
        S: FloatArray | None = None,
        fresh: bool = True,
    ) -> float:
        """Update the messages one by one in ``order`` (m in place); the largest change.

        ``S`` (M, L), when given, holds the incoming products and is updated in place; it is
        formed afresh first when ``fresh`` (or when not given).
        """
        if S is None:
            S = incoming_product(phi, m, mrf)
        elif fresh:
            S[:] = incoming_product(phi, m, mrf)
        src, dst = mrf.src, mrf.dst
        delta = 0.0
        for k in order.tolist():
            s = src[k]
            h = S[s] / m[k ^ 1]  # evidence times the incoming messages except the reverse one
            new = psi[k >> 1] @ h
            new *= 1.0 / new.sum()
            old = m[k]
            if damping > 0.0:
                new = (1.0 - damping) * new + damping * old
            dk = float(np.abs(new - old).max())
            if dk > delta:
                delta = dk
            Sd = S[dst[k]]  # a view: updated in place
            Sd *= new / old
            mx = Sd.max()
            if not S_LO <= mx <= S_HI:
                Sd /= mx
            m[k] = new
        return delta

    def sweep_sync(
        self,
        psi: FloatArray,
        phi: FloatArray,
        m: FloatArray,
        mrf: MRF,
        damping: float,
    ) -> float:
        """Update every message from the previous sweep's messages (m in place)."""
        src = mrf.src
        if src.size == 0:
            return 0.0
        S = incoming_product(phi, m, mrf)
        h = S[src] / m[np.arange(src.size) ^ 1]
        P, L = psi.shape[0], m.shape[1]
        # message 2p + j is psi[p] @ h[2p + j]; psi[p] is symmetric, so h2 @ psi gives both
        new = np.matmul(h.reshape(P, 2, L), psi).reshape(2 * P, L)
        new *= 1.0 / new.sum(axis=1, keepdims=True)
        if damping > 0.0:
            new = (1.0 - damping) * new + damping * m
        delta = float(np.abs(new - m).max())
        m[:] = new
        return delta


class _KernelBackend:
    """The compiled kernel behind the same interface."""

    name = "cython"

    def __init__(self, mod: Any) -> None:
        self.mod = mod

    def build_psi(
        self, mrf: MRF, grid: FloatArray, sigma: float, slope: float, ratio: float
    ) -> np.ndarray:
        L, P = grid.size, mrf.a.size
        if P and int(max(mrf.a.max(), mrf.b.max())) >= 2**31:
            raise ValueError("more than 2**31 graph edges: the kernel indexes them with int32")
        # one record per MRF edge: the upper triangle, row by row, in single precision, then
        # its two graph edges as int32; records padded to whole 64-byte cache lines and the
        # array aligned to one, so a record is exactly its cache lines
        T = L * (L + 1) // 2
        R = -(-(T + 2) // 16) * 16
        buf = np.empty(P * R + 16, dtype=np.float32)
        off = (-buf.ctypes.data % 64) // 4
        psi = buf[off : off + P * R].reshape(P, R)
        psi[:, T + 2 :] = 0.0
        self.mod.build_psi(
            grid,
            mrf.cos,
            mrf.y_third,
            mrf.gaussian,
            np.ascontiguousarray(mrf.a, dtype=np.int64),
            np.ascontiguousarray(mrf.b, dtype=np.int64),
            sigma,
            slope,
            ratio,
            PSI_FLOOR,
            psi,
        )
        return psi

    def sweep_async(
        self,
        psi: np.ndarray,
        phi: FloatArray,
        m: FloatArray,
        mrf: MRF,
        order: np.ndarray,
        damping: float,
        S: FloatArray | None = None,
        fresh: bool = True,
    ) -> float:
        if S is None:
            S, fresh = np.empty((mrf.in_ptr.size - 1, m.shape[1])), True
        return float(
            self.mod.sweep_async(psi, phi, m, S, mrf.in_ptr, mrf.in_msg, order, damping, fresh)
        )

    def sweep_sync(
        self,
        psi: np.ndarray,
        phi: FloatArray,
        m: FloatArray,
        mrf: MRF,
        damping: float,
    ) -> float:
        S = np.empty((mrf.in_ptr.size - 1, m.shape[1]))
        new = np.empty_like(m)
        return float(
            self.mod.sweep_sync(psi, phi, m, S, new, mrf.src, mrf.in_ptr, mrf.in_msg, damping)
        )


def kernel_backend() -> _KernelBackend:
    """The compiled kernel (ImportError with the fix when the extension was not built)."""
    try:
        from sparsectl.plugins.embedders import _bp_kernel  # type: ignore[attr-defined,unused-ignore]
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "the compiled BP kernel sparsectl.plugins.embedders._bp_kernel is missing; "
            "re-install the package (pip install -e .) or use bp_backend='numpy'"
        ) from exc
    return _KernelBackend(_bp_kernel)


def evidence(mrf: MRF, grid: FloatArray, sigma: float) -> tuple[FloatArray, FloatArray]:
    """log phi (eq. 3) and phi scaled to a largest entry of 1 per edge, (M, L) each."""
    logphi = -((grid[None, :] - mrf.y[:, None]) ** 2) / (2.0 * sigma * sigma)
    phi = np.exp(logphi - logphi.max(axis=1, keepdims=True))
    return typing.cast(FloatArray, logphi), typing.cast(FloatArray, phi)


def beliefs_from_messages(logphi: FloatArray, m: FloatArray, mrf: MRF) -> FloatArray:
    """Eq. 7 in the log domain: b_e proportional to phi_e times the messages into e."""
    logb = logphi + incoming_sum(np.log(m), mrf)
    b = np.exp(logb - logb.max(axis=1, keepdims=True))
    b /= b.sum(axis=1, keepdims=True)
    return typing.cast(FloatArray, b)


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
    patience: int = 0,
    threshold: float = np.inf,
) -> tuple[FloatArray, int, bool]:
    """Beliefs (M, L) over ``grid`` for every graph edge, the sweeps run and convergence.

    ``schedule`` "random" draws a fresh order of all directed messages from ``rng`` for each
    sweep (asynchronous updates); "synchronous" updates every message from the previous sweep.
    Sweeps stop when no message entry changed by ``tol`` (converged), after ``max_sweeps``, or,
    with ``patience`` > 0, once the removal decision of every edge (belief mode above
    ``threshold``) has stayed the same for ``patience`` consecutive sweeps: loopy BP on real
    graphs keeps some messages (and modes far below the threshold) changing by ~1e-3 long after
    every decision is settled (docs/embedders.md, "Stopping rule").
    """
    L = grid.size
    psi = backend.build_psi(mrf, grid, sigma, slope, ratio=ratio)
    logphi, phi = evidence(mrf, grid, sigma)
    m = np.full((mrf.src.size, L), 1.0 / L)
    S = np.empty((mrf.in_ptr.size - 1, L))
    done = False
    n_sw = 0
    flagged: np.ndarray | None = None
    stable = 0
    for i in range(max_sweeps):
        n_sw += 1
        if schedule == "random":
            order = rng.permutation(mrf.src.size).astype(np.int64)
            fresh = i % REFRESH == 0
            delta = backend.sweep_async(psi, phi, m, mrf, order, damping, S=S, fresh=fresh)
        else:
            delta = backend.sweep_sync(psi, phi, m, mrf, damping)
        if delta < tol:
            done = True
            break
        if patience > 0:
            # the belief of an edge is its incoming product S up to a positive factor: the
            # asynchronous sweep keeps S current, the synchronous one is formed here
            prod = S if schedule == "random" else incoming_product(phi, m, mrf)
            now = grid[np.argmax(prod, axis=1)] > threshold
            stable = stable + 1 if flagged is not None and np.array_equal(now, flagged) else 0
            flagged = now
            if stable >= patience:
                break
    del psi
    return beliefs_from_messages(logphi, m, mrf), n_sw, done
