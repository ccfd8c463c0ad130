# cython: boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled belief-propagation kernel for seed 000's neighbourhood denoiser.

The same computations as the NumPy reference in ``sparsectl.plugins.embedders.bp_inference``
(:class:`NumpyBackend`): the compatibility tables, the products of incoming messages, one
asynchronous sweep in a given order, one synchronous sweep.

Representation (the same in both implementations)
-------------------------------------------------
- Directed message k belongs to MRF edge p = k >> 1; even k go a[p] -> b[p], odd k the other
  way. Messages are probabilities (double precision) normalised to sum 1.
- psi[p] is an L x L table, symmetric (psi depends on x_a and x_b only through
  d^2 = x_a^2 + x_b^2 - 2 x_a x_b cos, which is symmetric in floating point too), so both
  directions of an MRF edge use the same product ``psi[p] @ h``. The kernel stores only its
  upper triangle, row by row, in single precision, followed by the MRF edge's two graph edges
  (int32), in one 64-byte-aligned record per MRF edge (576 bytes, 9 cache lines at 16 levels,
  instead of a 2 KB table plus two index arrays): reading one table per message at random is
  the cost that bounds the random schedule. The arithmetic on messages stays in double
  precision.
- S[e] is the evidence phi[e] (scaled to a largest entry of 1) times the messages into edge e,
  up to a positive factor per edge (only ratios matter, every message is normalised). It is
  formed afresh when the caller asks (every synchronous sweep; every few asynchronous ones),
  rescaled by its largest entry every 16 factors so that the largest entry can never underflow
  (a message entry is at least PSI_FLOOR / L), and the asynchronous sweep updates it in place
  as messages change, S[d] *= new / old, rescaled when its largest entry leaves
  [1e-100, 1e100]. No exp or log in the inner loops.

Typed memoryviews, no Python objects inside the loops (nogil); the table build, the incoming
products of the synchronous schedule and the synchronous sweep run with OpenMP ``prange`` when
the build has OpenMP (setup.py falls back to a serial build otherwise: prange then runs as a
plain loop). The asynchronous sweep is sequential by definition.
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
    /* into all cache levels (measured 5-10 % faster than into L2 only, and than NTA) */
    #define SPARSECTL_PREFETCH(p) __builtin_prefetch((const void*)(p), 0, 3)
    #else
    #define SPARSECTL_PREFETCH(p) ((void)0)
    #endif
    """
    void SPARSECTL_PREFETCH(const void* p) noexcept nogil


cdef extern from *:
    """
    #if defined(__SSE2__)
    #include <emmintrin.h>
    /* out = psi @ h for one packed 16-level table (row u holds columns u..15, single
       precision), in double precision with SSE2 (part of every x86-64 target): the 16
       outputs live in 8 register pairs; row u adds r[c-u] h[u] to out[c] (c > u) in aligned
       pairs and sums r[c-u] h[c] into out[u]. Same products as the scalar loop, summed in
       another order (rounding-level differences). */
    #define SPARSECTL_HAVE_MATVEC16 1
    static inline __m128d sparsectl_load2f(const float* p) {
        return _mm_cvtps_pd(_mm_castsi128_ps(_mm_loadl_epi64((const __m128i*)p)));
    }
    static inline void sparsectl_matvec16(const float* r, const double* h, double* out) {
        __m128d o[8];
        double od[16];
        int q, u, c;
        for (q = 0; q < 8; ++q) o[q] = _mm_setzero_pd();
    #pragma GCC unroll 16
        for (u = 0; u < 16; ++u) {
            const double hu = h[u];
            const __m128d vhu = _mm_set1_pd(hu);
            __m128d acc = _mm_setzero_pd();
            double a = (double)r[0] * hu;
            c = u + 1;
            if ((c & 1) && c < 16) {
                const double rc = (double)r[1];
                o[c >> 1] = _mm_add_pd(o[c >> 1], _mm_set_pd(rc * hu, 0.0));
                a += rc * h[c];
                ++c;
            }
    #pragma GCC unroll 8
            for (; c < 16; c += 2) {
                const __m128d rd = sparsectl_load2f(r + (c - u));
                o[c >> 1] = _mm_add_pd(o[c >> 1], _mm_mul_pd(rd, vhu));
                acc = _mm_add_pd(acc, _mm_mul_pd(rd, _mm_loadu_pd(h + c)));
            }
            od[u] = a + (_mm_cvtsd_f64(acc) + _mm_cvtsd_f64(_mm_unpackhi_pd(acc, acc)));
            r += 16 - u;
        }
        for (q = 0; q < 8; ++q) {
            _mm_storeu_pd(out + 2 * q, _mm_add_pd(o[q], _mm_loadu_pd(od + 2 * q)));
        }
    }
    #else
    #define SPARSECTL_HAVE_MATVEC16 0
    static inline void sparsectl_matvec16(const float* r, const double* h, double* out) {}
    #endif
    """
    bint SPARSECTL_HAVE_MATVEC16
    void sparsectl_matvec16(const float* r, const double* h, double* out) noexcept nogil


cdef enum:
    # the largest number of levels the fixed-size scratch buffers hold (BPConfig allows 256)
    LMAX = 256
    # factors multiplied into a fresh product between two rescalings
    GROUP = 16
    # how many messages ahead the asynchronous sweep prefetches (measured: 1-4 within noise,
    # 4 slightly best at N = 1000 and 3000)
    AHEAD = 4

# rescale an incremental product when its largest entry leaves [S_LO, S_HI]
cdef double S_LO = 1e-100
cdef double S_HI = 1e100


def build_psi(
    const double[::1] grid,
    const double[::1] cos,
    const double[::1] y_third,
    const unsigned char[::1] gaussian,
    const int64_t[::1] a,
    const int64_t[::1] b,
    double sigma,
    double slope,
    double ratio,
    double floor,
    float[:, ::1] psi,
):
    """Fill the record psi[p] of every MRF edge: the upper triangle of
    psi(x_a = grid[u], x_b = grid[v]) of eq. 6, row by row (u = 0..L-1, v = u..L-1),
    T = L (L + 1) / 2 floats, then the edge's graph edges a[p], b[p] as two int32 (the
    asynchronous sweep reads a message's source and target from the record it reads anyway;
    the caller makes sure they fit, and that psi has at least T + 2 columns).

    Each value is computed in double precision, floored, then rounded once to single precision.
    Where the value is certainly below the floor (its exponent beyond -log(floor) - 1, so
    exp() would give at most floor / e), the floor is written without calling exp(): the
    same table, a third to half of the exp() calls saved on real graphs.
    """
    cdef Py_ssize_t P = psi.shape[0]
    cdef Py_ssize_t L = grid.shape[0]
    cdef Py_ssize_t T = L * (L + 1) // 2
    cdef Py_ssize_t p, u, v, t
    cdef double d2, d, yt, c, val, z, inv2s2 = 1.0 / (2.0 * sigma * sigma)
    cdef double skip = -log(floor) + 1.0
    cdef int* ends
    if psi.shape[1] < T + 2 or cos.shape[0] != P or a.shape[0] != P or b.shape[0] != P:
        raise ValueError("build_psi: inconsistent shapes")
    for p in prange(P, nogil=True, schedule="static"):
        ends = <int*> &psi[p, T]
        ends[0] = <int> a[p]
        ends[1] = <int> b[p]
        c = cos[p]
        yt = y_third[p]
        t = 0
        for u in range(L):
            for v in range(u, L):
                d2 = (grid[u] * grid[u] + grid[v] * grid[v]) - (2.0 * grid[u] * grid[v]) * c
                if d2 < 0.0:
                    d2 = 0.0
                d = sqrt(d2)
                if gaussian[p] == 1:
                    z = ((d - yt) * (d - yt)) * inv2s2
                    val = floor if z > skip else exp(-z)
                else:
                    # 1 / (1 + e^z) < e^-z: below the floor once z > skip
                    z = -slope * (d - ratio * yt)
                    val = floor if z > skip else 1.0 / (1.0 + exp(z))
                if val < floor:
                    val = floor
                psi[p, t] = <float> val
                t = t + 1


cdef inline void _product_into(
    const double[:, ::1] phi,
    const double[:, ::1] m,
    const int64_t[::1] in_ptr,
    const int64_t[::1] in_msg,
    double* out,
    Py_ssize_t e,
    Py_ssize_t L,
) noexcept nogil:
    """out = phi[e] times the messages into edge e, in CSR order, rescaled every GROUP factors."""
    cdef Py_ssize_t t, v, c = 0
    cdef double mx
    cdef const double* row
    for v in range(L):
        out[v] = phi[e, v]
    for t in range(in_ptr[e], in_ptr[e + 1]):
        row = &m[in_msg[t], 0]
        for v in range(L):
            out[v] = out[v] * row[v]
        c = c + 1
        if c == GROUP:
            c = 0
            mx = out[0]
            for v in range(1, L):
                mx = out[v] if out[v] > mx else mx
            for v in range(L):
                out[v] = out[v] / mx


def incoming_product(
    const double[:, ::1] phi,
    const double[:, ::1] m,
    const int64_t[::1] in_ptr,
    const int64_t[::1] in_msg,
    double[:, ::1] S,
):
    """S[e] = phi[e] times the messages into edge e (up to a positive factor per edge)."""
    cdef Py_ssize_t M = S.shape[0]
    cdef Py_ssize_t L = S.shape[1]
    cdef Py_ssize_t e
    if in_ptr.shape[0] != M + 1 or m.shape[1] != L or phi.shape[0] != M:
        raise ValueError("incoming_product: inconsistent shapes")
    for e in prange(M, nogil=True, schedule="static"):
        _product_into(phi, m, in_ptr, in_msg, &S[e, 0], e, L)


cdef inline void _matvec(const float* r, const double* h, double* out, Py_ssize_t L) noexcept nogil:
    """out = psi @ h for one packed symmetric table (row u holds columns u..L-1).

    Each stored entry psi[u, v] (v > u) is used twice, as psi[u, v] h[v] into out[u] and as
    psi[v, u] h[u] into out[v]; the row sums run in two interleaved partial sums."""
    cdef Py_ssize_t u, j, n
    cdef double hu, a0, a1, r0, r1
    if L == 16 and SPARSECTL_HAVE_MATVEC16:  # the default levels, vectorised (x86-64)
        sparsectl_matvec16(r, h, out)
        return
    for j in range(L):
        out[j] = 0.0
    for u in range(L):
        hu = h[u]
        n = L - u
        a0 = 0.0
        a1 = 0.0
        out[u] = out[u] + r[0] * hu
        j = 1
        while j + 1 < n:
            r0 = r[j]
            r1 = r[j + 1]
            out[u + j] = out[u + j] + r0 * hu
            out[u + j + 1] = out[u + j + 1] + r1 * hu
            a0 = a0 + r0 * h[u + j]
            a1 = a1 + r1 * h[u + j + 1]
            j = j + 2
        if j < n:
            r0 = r[j]
            out[u + j] = out[u + j] + r0 * hu
            a0 = a0 + r0 * h[u + j]
        out[u] = out[u] + (a0 + a1)
        r = r + n


cdef inline double _message(
    Py_ssize_t L,
    const float* ps,
    const double* S_s,
    const double* m_rev,
    const double* m_old,
    double damping,
    double* h,
    double* out,
) noexcept nogil:
    """The new message (eq. 8) into out: S_s / m_rev (S_s holds the source edge's evidence times
    its incoming messages) through the table ps, normalised and damped against m_old. Returns
    the largest change of a message entry."""
    cdef Py_ssize_t u, v
    cdef double tot = 0.0, inv, delta = 0.0, x
    for u in range(L):
        # evidence times the incoming messages except the reverse one
        h[u] = S_s[u] / m_rev[u]
    _matvec(ps, h, out, L)
    for v in range(L):
        tot = tot + out[v]
    inv = 1.0 / tot
    if damping > 0.0:
        for v in range(L):
            out[v] = (1.0 - damping) * (out[v] * inv) + damping * m_old[v]
    else:
        for v in range(L):
            out[v] = out[v] * inv
    for v in range(L):
        x = fabs(out[v] - m_old[v])
        delta = x if x > delta else delta
    return delta


def sweep_async(
    const float[:, ::1] psi,
    const double[:, ::1] phi,
    double[:, ::1] m,
    double[:, ::1] S,
    const int64_t[::1] in_ptr,
    const int64_t[::1] in_msg,
    const int64_t[::1] order,
    double damping,
    bint fresh=True,
):
    """Update messages one at a time in ``order``, each from the newest state (m in place).

    psi holds the records written by :func:`build_psi` (a message's ends come from there).

    S (M, L) holds the incoming products: formed afresh first when ``fresh``, otherwise taken
    as they are (the in-place state of the previous sweep). Returns the largest change of any
    message entry.
    """
    cdef Py_ssize_t L = phi.shape[1]
    cdef Py_ssize_t n = order.shape[0]
    cdef Py_ssize_t M = S.shape[0]
    cdef Py_ssize_t t, k, kn, c, v, e
    cdef Py_ssize_t T = L * (L + 1) // 2
    cdef Py_ssize_t R = psi.shape[1]
    cdef Py_ssize_t p, s_, d_
    cdef const int* ends
    cdef double delta = 0.0, dk, mx, inv
    cdef double h[LMAX]
    cdef double out[LMAX]
    cdef double* Sd
    cdef double* mk
    if L > LMAX or S.shape[1] != L or m.shape[1] != L or R < T + 2:
        raise ValueError("sweep_async: inconsistent shapes")
    with nogil:
        if fresh:
            for e in range(M):
                _product_into(phi, m, in_ptr, in_msg, &S[e, 0], e, L)
        for t in range(n):
            k = order[t]
            if t + AHEAD < n:
                # the schedule is random: fetch what later messages need early, so memory
                # latency overlaps the arithmetic (results are unchanged): the record (table
                # and ends) of the message 2 AHEAD places later, and the message rows and
                # incoming products of the one AHEAD places later, whose ends are in its
                # record, fetched AHEAD messages ago
                if t + 2 * AHEAD < n:
                    kn = order[t + 2 * AHEAD]
                    c = 0
                    while c < R:
                        SPARSECTL_PREFETCH(&psi[kn >> 1, 0] + c)
                        c = c + 16  # floats per 64-byte cache line
                kn = order[t + AHEAD]
                c = 0
                while c < 2 * L:  # messages kn and kn ^ 1 are adjacent rows
                    SPARSECTL_PREFETCH(&m[kn & ~1, 0] + c)
                    c = c + 8
                ends = <const int*> &psi[kn >> 1, T]
                s_ = ends[kn & 1]
                d_ = ends[(kn & 1) ^ 1]
                SPARSECTL_PREFETCH(&S[s_, 0])
                SPARSECTL_PREFETCH(&S[s_, 0] + 8)
                SPARSECTL_PREFETCH(&S[d_, 0])
                SPARSECTL_PREFETCH(&S[d_, 0] + 8)
            p = k >> 1
            ends = <const int*> &psi[p, T]
            s_ = ends[k & 1]  # even k: a[p] -> b[p]; odd k: b[p] -> a[p]
            d_ = ends[(k & 1) ^ 1]
            mk = &m[k, 0]
            dk = _message(L, &psi[p, 0], &S[s_, 0], &m[k ^ 1, 0], mk, damping, h, out)
            delta = dk if dk > delta else delta
            Sd = &S[d_, 0]
            mx = 0.0
            for v in range(L):
                Sd[v] = Sd[v] * (out[v] / mk[v])
                mx = Sd[v] if Sd[v] > mx else mx
                mk[v] = out[v]
            if mx < S_LO or mx > S_HI:
                for v in range(L):
                    Sd[v] = Sd[v] / mx
    return delta


def sweep_sync(
    const float[:, ::1] psi,
    const double[:, ::1] phi,
    double[:, ::1] m,
    double[:, ::1] S,
    double[:, ::1] new,
    const int64_t[::1] src,
    const int64_t[::1] in_ptr,
    const int64_t[::1] in_msg,
    double damping,
):
    """Update every message from the previous state (parallel over messages; m in place).

    S (M, L) and new (2P, L) are scratch. Returns the largest change of any message entry.
    """
    import numpy as np

    cdef Py_ssize_t L = phi.shape[1]
    cdef Py_ssize_t n = m.shape[0]
    cdef Py_ssize_t M = S.shape[0]
    cdef Py_ssize_t k, e, v
    deltas_arr = np.zeros(max(n, 1))
    cdef double[::1] deltas = deltas_arr
    cdef double* h
    cdef double delta = 0.0
    if (
        L > LMAX or S.shape[1] != L or m.shape[1] != L or new.shape[0] != n
        or psi.shape[1] < L * (L + 1) // 2 + 2
    ):
        raise ValueError("sweep_sync: inconsistent shapes")
    if n == 0:
        return 0.0
    for e in prange(M, nogil=True, schedule="static"):
        _product_into(phi, m, in_ptr, in_msg, &S[e, 0], e, L)
    with nogil, parallel():
        h = <double*> malloc(L * sizeof(double))
        if h != NULL:
            for k in prange(n, schedule="static"):
                deltas[k] = _message(
                    L, &psi[k >> 1, 0], &S[src[k], 0], &m[k ^ 1, 0], &m[k, 0], damping, h,
                    &new[k, 0],
                )
            free(h)
        else:
            deltas[0] = -1.0
    if deltas[0] < 0.0:
        raise MemoryError()
    with nogil:
        for k in range(n):
            delta = deltas[k] if deltas[k] > delta else delta
            for v in range(L):
                m[k, v] = new[k, v]
    return delta
