# cython: boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled belief-propagation kernel for seed 000's neighbourhood denoiser.

The same computations as the NumPy reference in ``sparsectl.plugins.embedders.bp_inference``
(:class:`NumpyBackend`): the compatibility tables, one asynchronous sweep in a given order, one
synchronous sweep. Messages are log-probabilities normalised to sum 1; S[e] is the sum of the
log messages into edge e. Directed message k belongs to MRF edge p = k >> 1; even k go
a[p] -> b[p] (a function of x_b, summing psi_p over its rows), odd k the other way.

Typed memoryviews, no Python objects inside the loops (nogil); the table build and the
synchronous sweep run over messages with OpenMP ``prange`` when the build has OpenMP (setup.py
falls back to a serial build otherwise: prange then runs as a plain loop).
"""

from cython.parallel cimport parallel, prange
from libc.math cimport exp, fabs, log, sqrt
from libc.stdint cimport int64_t
from libc.stdlib cimport free, malloc


def openmp_threads():
    """How many threads prange uses (1 for a serial build)."""
    cdef int n = 0
    cdef int i
    for i in prange(1, nogil=True):
        n = _num_threads()
    return max(n, 1)


cdef extern from *:
    """
    #ifdef _OPENMP
    #include <omp.h>
    static int _num_threads(void) { return omp_get_num_threads(); }
    #else
    static int _num_threads(void) { return 1; }
    #endif
    """
    int _num_threads() noexcept nogil


cdef extern from *:
    """
    #if defined(__GNUC__) || defined(__clang__)
    #define SPARSECTL_PREFETCH(p) __builtin_prefetch((const void*)(p), 0, 1)
    #else
    #define SPARSECTL_PREFETCH(p) ((void)0)
    #endif
    """
    void SPARSECTL_PREFETCH(const void* p) noexcept nogil


def build_psi(
    const double[::1] grid,
    const double[::1] cos,
    const double[::1] y_third,
    const unsigned char[::1] gaussian,
    double sigma,
    double slope,
    double ratio,
    double floor,
    double[:, :, ::1] psi,
):
    """Fill psi[p, u, v] = psi(x_a = grid[u], x_b = grid[v]) of eq. 6 (floored)."""
    cdef Py_ssize_t P = psi.shape[0]
    cdef Py_ssize_t L = grid.shape[0]
    cdef Py_ssize_t p, u, v
    cdef double d2, d, yt, c, val, inv2s2 = 1.0 / (2.0 * sigma * sigma)
    if psi.shape[1] != L or psi.shape[2] != L or cos.shape[0] != P:
        raise ValueError("build_psi: inconsistent shapes")
    for p in prange(P, nogil=True, schedule="static"):
        c = cos[p]
        yt = y_third[p]
        for u in range(L):
            for v in range(L):
                d2 = (grid[u] * grid[u] + grid[v] * grid[v]) - (2.0 * grid[u] * grid[v]) * c
                if d2 < 0.0:
                    d2 = 0.0
                d = sqrt(d2)
                if gaussian[p] == 1:
                    val = exp(-((d - yt) * (d - yt)) * inv2s2)
                else:
                    val = 1.0 / (1.0 + exp(-slope * (d - ratio * yt)))
                if val < floor:
                    val = floor
                psi[p, u, v] = val


cdef inline double _message(
    Py_ssize_t k,
    Py_ssize_t L,
    const double* psi_p,
    const double* logphi_s,
    const double* S_s,
    const double* logm_r,
    const double* pm_k,
    double damping,
    double* h,
    double* out,
    double* pout,
) noexcept nogil:
    """Message k (psi_p: its MRF edge's L x L table, the source edge's evidence and incoming
    sum, the reverse message, the current message) into out (log) and pout (probability);
    returns the largest change of a message probability."""
    cdef Py_ssize_t u, v
    cdef double mx = -1e308, acc, tot, delta = 0.0, pnew
    cdef const double* row
    for u in range(L):
        h[u] = (logphi_s[u] + S_s[u]) - logm_r[u]
        if h[u] > mx:
            mx = h[u]
    for u in range(L):
        h[u] = exp(h[u] - mx)
    if (k & 1) == 0:
        # out[v] = sum_u psi[u, v] h[u]
        for v in range(L):
            out[v] = 0.0
        for u in range(L):
            acc = h[u]
            row = psi_p + u * L
            for v in range(L):
                out[v] += row[v] * acc
    else:
        for u in range(L):
            acc = 0.0
            row = psi_p + u * L
            for v in range(L):
                acc += row[v] * h[v]
            out[u] = acc
    tot = 0.0
    for v in range(L):
        tot += out[v]
    for v in range(L):
        pnew = out[v] / tot
        if damping > 0.0:
            pnew = (1.0 - damping) * pnew + damping * pm_k[v]
        pout[v] = pnew
        out[v] = log(pnew)
        acc = fabs(pnew - pm_k[v])
        if acc > delta:
            delta = acc
    return delta


def sweep_async(
    const double[:, :, ::1] psi,
    const double[:, ::1] logphi,
    double[:, ::1] logm,
    double[:, ::1] pm,
    double[:, ::1] S,
    const int64_t[::1] src,
    const int64_t[::1] dst,
    const int64_t[::1] order,
    double damping,
):
    """Update messages one at a time in ``order``, each from the newest state (in place).

    Returns the largest change of any message probability.
    """
    cdef Py_ssize_t L = logphi.shape[1]
    cdef Py_ssize_t n = order.shape[0]
    cdef Py_ssize_t t, k, d, v, kn, c
    cdef Py_ssize_t line = 8  # doubles per 64-byte cache line
    cdef double delta = 0.0, dk
    cdef double* h = <double*> malloc(3 * L * sizeof(double))
    cdef double* out
    cdef double* pout
    if h == NULL:
        raise MemoryError()
    out = h + L
    pout = h + 2 * L
    with nogil:
        for t in range(n):
            k = order[t]
            if t + 1 < n:
                # the schedule is random: fetch the next message's table and rows early, so the
                # memory latency overlaps this message's arithmetic (results are unchanged)
                kn = order[t + 1]
                c = 0
                while c < L * L:
                    SPARSECTL_PREFETCH(&psi[kn >> 1, 0, 0] + c)
                    c += line
                SPARSECTL_PREFETCH(&logm[kn ^ 1, 0])
                SPARSECTL_PREFETCH(&pm[kn, 0])
                SPARSECTL_PREFETCH(&S[src[kn], 0])
                SPARSECTL_PREFETCH(&logphi[src[kn], 0])
            dk = _message(
                k, L, &psi[k >> 1, 0, 0], &logphi[src[k], 0], &S[src[k], 0],
                &logm[k ^ 1, 0], &pm[k, 0], damping, h, out, pout,
            )
            if dk > delta:
                delta = dk
            d = dst[k]
            for v in range(L):
                S[d, v] = S[d, v] + (out[v] - logm[k, v])
                logm[k, v] = out[v]
                pm[k, v] = pout[v]
    free(h)
    return delta


def sweep_sync(
    const double[:, :, ::1] psi,
    const double[:, ::1] logphi,
    double[:, ::1] logm,
    double[:, ::1] pm,
    double[:, ::1] S,
    const int64_t[::1] src,
    const int64_t[::1] in_ptr,
    const int64_t[::1] in_msg,
    double damping,
):
    """Update every message from the previous state (parallel over messages), then recompute S.

    Returns the largest change of any message probability.
    """
    import numpy as np

    cdef Py_ssize_t L = logphi.shape[1]
    cdef Py_ssize_t n = logm.shape[0]
    cdef Py_ssize_t M = S.shape[0]
    cdef Py_ssize_t k, e, t, v
    new_arr = np.empty((n, L))
    pnew_arr = np.empty((n, L))
    deltas_arr = np.zeros(max(n, 1))
    cdef double[:, ::1] new = new_arr
    cdef double[:, ::1] pnew = pnew_arr
    cdef double[::1] deltas = deltas_arr
    cdef double* h
    cdef double delta = 0.0
    if n == 0:
        return 0.0
    with nogil, parallel():
        h = <double*> malloc(L * sizeof(double))
        if h != NULL:
            for k in prange(n, schedule="static"):
                deltas[k] = _message(
                    k, L, &psi[k >> 1, 0, 0], &logphi[src[k], 0], &S[src[k], 0],
                    &logm[k ^ 1, 0], &pm[k, 0], damping, h, &new[k, 0], &pnew[k, 0],
                )
            free(h)
        else:
            deltas[0] = -1.0
    if deltas[0] < 0.0:
        raise MemoryError()
    with nogil:
        for k in range(n):
            if deltas[k] > delta:
                delta = deltas[k]
            for v in range(L):
                logm[k, v] = new[k, v]
                pm[k, v] = pnew[k, v]
    for e in prange(M, nogil=True, schedule="static"):
        for v in range(L):
            S[e, v] = 0.0
        for t in range(in_ptr[e], in_ptr[e + 1]):
            for v in range(L):
                S[e, v] = S[e, v] + logm[in_msg[t], v]
    return delta
