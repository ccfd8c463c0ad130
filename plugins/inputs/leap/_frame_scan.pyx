# cython: boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
# cython: infer_types=False
"""One pass over the bytes of a plain, valid LeapJS frame: its numbers, checked and converted.

Why: a frame that arrives alone, 8 ms after the last one, finds the CPU caches cold, and the
general path (pydantic-core's JSON parser builds some 300 Python objects, then
:func:`sparsectl.plugins.inputs.leap.frame.parse_frame` walks them) then costs about ten times
its back-to-back time, a third of the input's whole budget per frame. This scan touches the
message's bytes and one output array, and builds no object but the hands' few.

It is a fast path and nothing more: it accepts only what the general path accepts, and gives
the same numbers to the bit (tests/inputs/leap/test_frame_scan.py compares the two on recorded,
synthetic and mutated messages). Anything it is not sure of (non-ASCII bytes, escapes in a key,
a key given twice, a pointable of an unlisted hand or a finger listed twice, a number it does
not convert exactly as Python does, too deep a nesting, ...) returns None, and the caller takes
the general path, which also names the problem of a malformed frame.

Numbers: an integer token converts exactly (up to 2**53) and, as in Python, ``-0`` is the
integer 0; a token with a fraction or an exponent is read by ``PyOS_string_to_double``, the
correctly rounded conversion behind Python's ``float()`` (pydantic-core's and json's parsers
round correctly too). The arithmetic is the general path's, in its order: unit vectors
normalised by sqrt((x^2 + z^2) + y^2), positions times 1e-3.
"""

from libc.math cimport sqrt, isfinite, NAN, fabs
from libc.string cimport memcpy

import numpy as np

cimport numpy as cnp

cnp.import_array()

cdef extern from "Python.h":
    double PyOS_string_to_double(const char *s, char **endptr, object overflow_exception) except? -1.0

# row layout of a hand's block: frame.py's _NORMAL, _DIRECTION, _TIP_DIRS, _PALM, _VELOCITY,
# _TIPS, _JOINTS (checked against them at import in frame.py)
cdef enum:
    NORMAL = 0, DIRECTION = 1, TIP_DIRS = 2, PALM = 7, VELOCITY = 8, TIPS = 9, JOINTS = 14
    UNIT_ROWS = 7, HAND_ROWS = 39, MAX_HANDS = 4, MAX_POINTABLES = 40, MAX_DEPTH = 32
cdef double MAX_ABS_MM = 5000.0, MM = 1e-3

LAYOUT = (NORMAL, DIRECTION, TIP_DIRS, PALM, VELOCITY, TIPS, JOINTS, UNIT_ROWS, HAND_ROWS,
          MAX_HANDS, MAX_POINTABLES, MAX_ABS_MM, MM)


cdef struct Scan:
    const unsigned char *p
    const unsigned char *end
    bint bad                # give up: the general path decides


cdef struct Hand:
    long long id
    int type                # 0 left, 1 right, 2 unknown
    double grab
    double pinch
    int present[5]
    int extended[5]
    double rows[HAND_ROWS][3]


cdef inline void ws(Scan *s) noexcept nogil:
    while s.p < s.end and (s.p[0] == 32 or s.p[0] == 10 or s.p[0] == 13 or s.p[0] == 9):
        s.p += 1


cdef inline bint expect(Scan *s, unsigned char c) noexcept nogil:
    ws(s)
    if s.p < s.end and s.p[0] == c:
        s.p += 1
        return True
    s.bad = True
    return False


cdef inline bint peek(Scan *s, unsigned char c) noexcept nogil:
    ws(s)
    return s.p < s.end and s.p[0] == c


cdef int key(Scan *s, const unsigned char **start) noexcept nogil:
    """A key's length (its bytes from ``start``), -1 on anything but plain printable ASCII."""
    cdef unsigned char c
    cdef Py_ssize_t n
    ws(s)
    if s.p >= s.end or s.p[0] != 34:
        s.bad = True
        return -1
    s.p += 1
    start[0] = s.p
    while s.p < s.end:
        c = s.p[0]
        if c == 34:
            n = s.p - start[0]
            s.p += 1
            if not expect(s, 58):  # ':'
                return -1
            return <int>n
        if c == 92 or c < 32 or c > 126:  # an escape could spell a known key: general path
            s.bad = True
            return -1
        s.p += 1
    s.bad = True
    return -1


cdef inline bint is_key(const unsigned char *k, int n, const char *name) noexcept nogil:
    cdef int i = 0
    while i < n:
        if name[i] == 0 or <unsigned char>name[i] != k[i]:
            return False
        i += 1
    return name[n] == 0


cdef inline bint hex4(const unsigned char *p) noexcept nogil:
    cdef int i
    for i in range(4):
        if not (48 <= p[i] <= 57 or 65 <= p[i] <= 70 or 97 <= p[i] <= 102):
            return False
    return True


cdef void skip_string(Scan *s) noexcept nogil:
    cdef unsigned char c, n
    s.p += 1  # the opening quote
    while s.p < s.end:
        c = s.p[0]
        if c == 34:
            s.p += 1
            return
        if c == 92:  # an escape: its next byte is part of it (\uXXXX's digits are plain)
            if s.p + 1 >= s.end:
                break
            n = s.p[1]
            if n == 117:  # \uXXXX
                if s.end - s.p < 6 or not hex4(s.p + 2):
                    break
                s.p += 6
                continue
            if not (n == 34 or n == 92 or n == 47 or n == 98 or n == 102 or n == 110
                    or n == 114 or n == 116):
                break
            s.p += 2
            continue
        if c < 32 or c > 126:  # raw control bytes are not JSON; non-ASCII: general path
            break
        s.p += 1
    s.bad = True


cdef int number(Scan *s, double *out, bint *is_int, long long *as_int) noexcept:
    """A JSON number token: 0 and its value in ``out`` (and ``as_int`` for an integer), or -1."""
    cdef const unsigned char *start
    cdef char buf[64]
    cdef char *endp
    cdef Py_ssize_t n
    cdef long long v = 0
    cdef bint neg = False, frac = False, digits = False
    ws(s)
    start = s.p
    if s.p < s.end and s.p[0] == 45:  # '-'
        neg = True
        s.p += 1
    if s.p < s.end and s.p[0] == 48:  # a leading 0 stands alone
        s.p += 1
        digits = True
    else:
        while s.p < s.end and 48 <= s.p[0] <= 57:
            if v > 100000000000000000:  # 1e17: past 2**53 anyway
                s.bad = True
                return -1
            v = v * 10 + (s.p[0] - 48)
            s.p += 1
            digits = True
    if not digits:
        s.bad = True
        return -1
    if s.p < s.end and s.p[0] == 46:  # '.'
        frac = True
        s.p += 1
        if not (s.p < s.end and 48 <= s.p[0] <= 57):
            s.bad = True
            return -1
        while s.p < s.end and 48 <= s.p[0] <= 57:
            s.p += 1
    if s.p < s.end and (s.p[0] == 101 or s.p[0] == 69):  # 'e' 'E'
        frac = True
        s.p += 1
        if s.p < s.end and (s.p[0] == 43 or s.p[0] == 45):
            s.p += 1
        if not (s.p < s.end and 48 <= s.p[0] <= 57):
            s.bad = True
            return -1
        while s.p < s.end and 48 <= s.p[0] <= 57:
            s.p += 1
    if not frac:
        if v > 9007199254740992:
            s.bad = True
            return -1
        is_int[0] = True
        as_int[0] = -v if neg else v
        out[0] = <double>as_int[0]  # exact; "-0" is the integer 0, as in Python
        return 0
    n = s.p - start
    if n >= 63:
        s.bad = True
        return -1
    memcpy(buf, start, n)
    buf[n] = 0
    try:
        out[0] = PyOS_string_to_double(buf, &endp, None)
    except Exception:
        s.bad = True
        return -1
    if endp != buf + n or not isfinite(out[0]):
        s.bad = True
        return -1
    is_int[0] = False
    return 0


cdef inline bint literal(Scan *s, const char *word) noexcept nogil:
    """``word`` next (after whitespace): past it, True; else nothing consumed, False."""
    cdef Py_ssize_t i = 0
    ws(s)
    while word[i] != 0:
        if s.p + i >= s.end or s.p[i] != <unsigned char>word[i]:
            return False
        i += 1
    s.p += i
    return True


cdef inline bint opened(Scan *s, unsigned char open_, unsigned char close) noexcept nogil:
    """``open_`` next: True when members follow, False when ``close`` follows at once (past
    both) or ``open_`` is not there (bad)."""
    if not expect(s, open_):
        return False
    if peek(s, close):
        s.p += 1
        return False
    return True


cdef inline bint more(Scan *s, unsigned char close) noexcept nogil:
    """After a member: True at a comma (another member follows), False at ``close`` (past it)
    or on anything else (bad)."""
    if s.bad:
        return False
    if peek(s, 44):
        s.p += 1
        return True
    expect(s, close)
    return False


cdef inline void once(Scan *s, unsigned int *seen, unsigned int bit) noexcept nogil:
    """A known key, once: a key given twice is the general path's (JSON's last one wins)."""
    if seen[0] & bit:
        s.bad = True
    seen[0] |= bit


cdef void skip_value(Scan *s, int depth) noexcept:
    cdef double d
    cdef bint i
    cdef long long v
    cdef const unsigned char *k
    if depth > MAX_DEPTH:
        s.bad = True
        return
    if peek(s, 34):
        skip_string(s)
    elif peek(s, 123):
        if opened(s, 123, 125):
            while key(s, &k) >= 0:
                skip_value(s, depth + 1)
                if not more(s, 125):
                    break
    elif peek(s, 91):
        if opened(s, 91, 93):
            while True:
                skip_value(s, depth + 1)
                if not more(s, 93):
                    break
    elif not (literal(s, b"true") or literal(s, b"false") or literal(s, b"null")):
        number(s, &d, &i, &v)


cdef bint boolean(Scan *s, int *out) noexcept nogil:
    if literal(s, b"true"):
        out[0] = 1
    elif literal(s, b"false"):
        out[0] = 0
    else:
        s.bad = True
    return not s.bad


cdef bint integer(Scan *s, long long *out) noexcept:
    cdef double d
    cdef bint is_int = False
    if number(s, &d, &is_int, out) < 0 or not is_int:
        s.bad = True
        return False
    return True


cdef bint vector(Scan *s, double *row, bint unit) noexcept:
    """[x, y, z]: a unit vector normalised, a position checked and in metres."""
    cdef double v[3]
    cdef double n
    cdef bint is_int
    cdef long long iv
    cdef int i
    if not expect(s, 91):
        return False
    for i in range(3):
        if i and not expect(s, 44):
            return False
        if number(s, &v[i], &is_int, &iv) < 0:
            return False
    if not expect(s, 93):
        return False
    if unit:
        n = sqrt((v[0] * v[0] + v[2] * v[2]) + v[1] * v[1])
        if not (0.5 < n < 1.5):
            s.bad = True
            return False
        for i in range(3):
            row[i] = v[i] / n
    else:
        for i in range(3):
            if not fabs(v[i]) <= MAX_ABS_MM:
                s.bad = True
                return False
            row[i] = v[i] * MM
    return True


cdef bint strength(Scan *s, double *out) noexcept:
    """grab/pinch strength: a float in [0, 1] (the general path clips others: its business)."""
    cdef bint is_int = False
    cdef long long iv
    if number(s, out, &is_int, &iv) < 0:
        return False
    if is_int or not (0.0 <= out[0] <= 1.0):
        s.bad = True
        return False
    return True


# the vectors of a hand and of a pointable: key, row (in the hand's block; a pointable's in
# its own rows: tip, direction, then the joints as frame.py's JOINTS), unit vector or position
cdef const char *HAND_KEYS[4]
cdef int HAND_ROW[4]
cdef bint HAND_UNIT[4]
cdef const char *POINTABLE_KEYS[7]
cdef bint POINTABLE_UNIT[7]
# module-level tuples: their bytes, which the C pointers point into, live as long as the module
_HAND_VECTORS = (
    (b"palmPosition", PALM, 0), (b"palmNormal", NORMAL, 1), (b"direction", DIRECTION, 1),
    (b"palmVelocity", VELOCITY, 0),
)
_POINTABLE_VECTORS = (
    (b"tipPosition", 0), (b"direction", 1), (b"carpPosition", 0), (b"mcpPosition", 0),
    (b"pipPosition", 0), (b"dipPosition", 0), (b"btipPosition", 0),
)
for _i, (_key, _row, _unit) in enumerate(_HAND_VECTORS):
    HAND_KEYS[_i], HAND_ROW[_i], HAND_UNIT[_i] = _key, _row, _unit
for _i, (_key, _unit) in enumerate(_POINTABLE_VECTORS):
    POINTABLE_KEYS[_i], POINTABLE_UNIT[_i] = _key, _unit


cdef bint hand(Scan *s, Hand *h) noexcept:
    cdef const unsigned char *k
    cdef int n, r, j
    cdef unsigned int seen = 0
    for r in range(HAND_ROWS):
        h.rows[r][0] = NAN
        h.rows[r][1] = NAN
        h.rows[r][2] = NAN
    h.rows[VELOCITY][0] = 0.0
    h.rows[VELOCITY][1] = 0.0
    h.rows[VELOCITY][2] = 0.0
    for j in range(5):
        h.present[j] = 0
        h.extended[j] = 0
    h.type = 2
    h.grab = 0.0
    h.pinch = 0.0
    if not opened(s, 123, 125):
        s.bad = True  # not an object, or one without an id: the general path names it
        return False
    while True:
        n = key(s, &k)
        if n < 0:
            return False
        if is_key(k, n, b"id"):
            once(s, &seen, 1)
            integer(s, &h.id)
        elif is_key(k, n, b"type"):
            once(s, &seen, 2)
            if literal(s, b'"left"'):
                h.type = 0
            elif literal(s, b'"right"'):
                h.type = 1
            elif literal(s, b'"unknown"'):
                h.type = 2
            else:
                s.bad = True
        elif is_key(k, n, b"grabStrength"):
            once(s, &seen, 64)
            strength(s, &h.grab)
        elif is_key(k, n, b"pinchStrength"):
            once(s, &seen, 128)
            strength(s, &h.pinch)
        else:
            for j in range(4):
                if is_key(k, n, HAND_KEYS[j]):
                    once(s, &seen, (<unsigned int>4) << j)
                    vector(s, h.rows[HAND_ROW[j]], HAND_UNIT[j])
                    break
            else:
                skip_value(s, 2)
        if not more(s, 125):
            break
    if (seen & 29) != 29:  # id, palmPosition, palmNormal, direction
        s.bad = True
    return not s.bad


cdef bint pointable(Scan *s, Hand *hands, int n_hands) noexcept:
    cdef const unsigned char *k
    cdef int n, i, f, ext = 1, tool = 0
    cdef long long hand_id = 0, ftype = 0
    cdef unsigned int seen = 0
    cdef double rows[7][3]   # in POINTABLE_KEYS order
    cdef int given[7]
    cdef Hand *h
    for i in range(7):
        given[i] = 0
    if not opened(s, 123, 125):
        s.bad = True
        return False
    while True:
        n = key(s, &k)
        if n < 0:
            return False
        if is_key(k, n, b"handId"):
            once(s, &seen, 1)
            integer(s, &hand_id)
        elif is_key(k, n, b"type"):
            once(s, &seen, 2)
            integer(s, &ftype)
        elif is_key(k, n, b"extended"):
            once(s, &seen, 4)
            boolean(s, &ext)
        elif is_key(k, n, b"tool"):  # a tool is no finger: the general path leaves it out
            boolean(s, &tool)
            s.bad = s.bad or tool
        else:
            for i in range(7):
                if is_key(k, n, POINTABLE_KEYS[i]):
                    once(s, &seen, (<unsigned int>8) << i)
                    given[i] = vector(s, rows[i], POINTABLE_UNIT[i])
                    break
            else:
                skip_value(s, 2)
        if not more(s, 125):
            break
    if s.bad or (seen & 11) != 11 or not (0 <= ftype <= 4):  # handId, type, tipPosition
        s.bad = True
        return False
    for i in range(n_hands):
        if hands[i].id == hand_id:
            break
    else:  # a tool, or a finger of an unlisted hand: general path
        s.bad = True
        return False
    h = &hands[i]
    f = <int>ftype
    if h.present[f]:  # the finger listed again: general path
        s.bad = True
        return False
    h.present[f] = 1
    h.extended[f] = ext
    _put(h, TIPS + f, rows[0], given[0])
    _put(h, TIP_DIRS + f, rows[1], given[1])
    for i in range(5):
        _put(h, JOINTS + 5 * f + i, rows[2 + i], given[2 + i])
    return True


cdef inline void _put(Hand *h, int r, double *v, int given) noexcept nogil:
    if given:
        h.rows[r][0] = v[0]
        h.rows[r][1] = v[1]
        h.rows[r][2] = v[2]


def scan_frame(const unsigned char[::1] data not None):
    """``(id, timestamp_us, hands, rows)`` of a plain valid frame, else None (see the module
    docstring). ``hands``: per hand (id, type, grab, pinch, present, extended) with ``type``
    'left' | 'right' | 'unknown'; ``rows``: a (hands, 39, 3) float64 array of their blocks."""
    cdef Scan s
    cdef Hand hands[MAX_HANDS]
    cdef int n_hands = 0, n_pointables = 0, n, i, j, r
    cdef const unsigned char *k
    cdef unsigned int seen = 0
    cdef long long fid = 0, ts_int = 0
    cdef double ts = 0.0
    cdef bint ts_is_int = False
    cdef cnp.ndarray rows_arr
    cdef double *out
    if data.shape[0] == 0:
        return None
    s.p = &data[0]
    s.end = s.p + data.shape[0]
    s.bad = False
    if not opened(&s, 123, 125):
        return None
    while True:
        n = key(&s, &k)
        if n < 0:
            return None
        if is_key(k, n, b"id"):
            once(&s, &seen, 1)
            integer(&s, &fid)
        elif is_key(k, n, b"timestamp"):
            once(&s, &seen, 2)
            number(&s, &ts, &ts_is_int, &ts_int)
        elif is_key(k, n, b"hands"):
            once(&s, &seen, 4)
            if opened(&s, 91, 93):
                while n_hands < MAX_HANDS and hand(&s, &hands[n_hands]):
                    for j in range(n_hands):
                        if hands[j].id == hands[n_hands].id:
                            s.bad = True  # a hand id twice: general path
                    n_hands += 1
                    if not more(&s, 93):
                        break
                else:  # more hands than a frame has, or a bad one
                    s.bad = True
        elif is_key(k, n, b"pointables"):
            if not (seen & 4):  # before the hands: general path
                s.bad = True
            once(&s, &seen, 8)
            if not s.bad and opened(&s, 91, 93):
                while n_pointables < MAX_POINTABLES and pointable(&s, hands, n_hands):
                    n_pointables += 1
                    if not more(&s, 93):
                        break
                else:
                    s.bad = True
        else:
            skip_value(&s, 1)
        if not more(&s, 125):
            break
    if s.bad or (seen & 7) != 7:
        return None
    ws(&s)
    if s.p != s.end:  # anything after the frame: general path
        return None
    if not (0.0 <= ts < 1e17):
        return None
    rows_arr = np.empty((n_hands, HAND_ROWS, 3))
    out = <double *>cnp.PyArray_DATA(rows_arr)
    info = []
    for i in range(n_hands):
        for r in range(HAND_ROWS):
            for j in range(3):
                out[(i * HAND_ROWS + r) * 3 + j] = hands[i].rows[r][j]
        info.append(
            (
                hands[i].id,
                ("left", "right", "unknown")[hands[i].type],
                hands[i].grab,
                hands[i].pinch,
                [bool(hands[i].present[j]) for j in range(5)],
                [bool(hands[i].extended[j]) for j in range(5)],
            )
        )
    return fid, (ts_int if ts_is_int else ts), info, rows_arr
