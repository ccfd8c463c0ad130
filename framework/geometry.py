"""Geometry shared by every family: rotations, quaternions and tangent frames.

One home for the conventions that more than one plugin needs, so that two code paths never build
different frames for the same vector. Quaternions are ``(x, y, z, w)`` (scalar last: PyBullet's,
Rerun's and scipy's order) and Hamilton products; rotation matrices act on column vectors. The
rotations are scipy's :class:`scipy.spatial.transform.Rotation`; this module only fixes the
conventions around it (the sign of a quaternion, URDF's roll-pitch-yaw, axis-angle ranges).

A single rotation (a (4,) quaternion, a (3, 3) matrix) is converted with plain floats instead:
building a ``Rotation`` and converting it back costs 10-60 µs per call, and the gesture planner
does several conversions for every 120 Hz hand frame (issue 17: the whole per-frame chain has
1 ms at p99). The float kernels below are scipy's own formulas in scipy's order of operations
(``scipy/spatial/transform/_rotation_cy.pyx``: ``from_quat``'s normalisation, ``as_matrix``,
``from_matrix``, ``compose_quat``, ``as_rotvec``, the canonical sign), so a single rotation gives
what the batched scipy path gives, to the last bit or within rounding
(``tests/framework/test_geometry.py`` compares them). Batches still go through scipy.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sparsectl.types import FloatArray

__all__ = [
    "SINGULAR_AXIS",
    "axis_angle_matrix",
    "canonical_quat",
    "matrix_to_quat",
    "quat_from_axis_angle",
    "quat_from_rpy",
    "quat_inverse",
    "quat_multiply",
    "quat_to_axis_angle",
    "quat_to_matrix",
    "rotate",
    "skew",
    "tangent_basis",
]

SINGULAR_AXIS = np.array([0.0, 0.0, -1.0])
"""The one direction where :func:`tangent_basis` is not continuous (any tangent field on the
sphere vanishes somewhere, by the hairy-ball theorem)."""

# Below this, 1 + n_z has lost every significant digit of the tangents; the fixed frame of the
# singular axis is used instead (a cap of about 1.4e-6 rad around it).
_CAP = 1e-12


def tangent_basis(vectors: Any) -> tuple[FloatArray, FloatArray]:
    """Unit tangents ``(t1, t2)`` of unit vectors ``n`` with ``[t1 t2 n]`` a right-handed frame.

    The convention (Frisvad 2012, "Building an orthonormal basis from a 3D unit vector without
    normalization"): the frame is the rotation that takes the z axis to ``n`` along the great
    circle between them, applied to ``(x, y, z)``. Hence it is a smooth function of ``n``
    everywhere except at ``n = -z`` (:data:`SINGULAR_AXIS`), where it is defined as
    ``t1 = -x, t2 = y``; in particular ``n = z`` gives ``(x, y)``. No component comparison is
    involved, so rounding in the last bit of ``n`` moves the frame by rounding in its last bits,
    never by a quarter turn.

    Parameters
    ----------
    vectors : (3,) or (l, 3) non-zero vectors; they are normalised first.

    Returns
    -------
    t1, t2 : arrays of the input's shape.
    """
    n = np.asarray(vectors, dtype=np.float64)
    single = n.ndim == 1
    n = np.atleast_2d(n)
    if n.shape[-1] != 3 or n.ndim != 2:
        raise ValueError(f"vectors must have shape (3,) or (l, 3), got {np.shape(vectors)}")
    norm = np.linalg.norm(n, axis=1)
    if not np.all(np.isfinite(norm)) or np.any(norm == 0):
        raise ValueError("vectors must be finite and non-zero")
    n = n / norm[:, None]
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    one_plus_z = 1.0 + z
    cap = one_plus_z < _CAP
    a = 1.0 / np.where(cap, 1.0, one_plus_z)
    b = -x * y * a
    t1 = np.stack([1.0 - x * x * a, b, -x], axis=1)
    t2 = np.stack([b, 1.0 - y * y * a, -y], axis=1)
    t1[cap] = (-1.0, 0.0, 0.0)
    t2[cap] = (0.0, 1.0, 0.0)
    if single:
        return t1[0], t2[0]
    return t1, t2


def _rotation(q: Any) -> Any:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q, dtype=np.float64))  # normalises


# --------------------------------------------------------------------------- one rotation, floats

_Quat = tuple[float, float, float, float]


def _unit(x: float, y: float, z: float, w: float) -> _Quat:
    # scipy's _normalize4: the same sum order, and a zero or NaN norm is an error
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not norm > 0.0:
        raise ValueError(f"quaternion ({x}, {y}, {z}, {w}) has a zero or NaN norm")
    return (x / norm, y / norm, z / norm, w / norm)


def _single_quat(q: Any) -> _Quat | None:
    """The normalised floats of one quaternion (4,), or None for any other shape (a batch)."""
    a = np.asarray(q, dtype=np.float64)
    if a.shape != (4,):
        return None
    x, y, z, w = a.tolist()
    return _unit(x, y, z, w)


def _canonical(q: _Quat) -> _Quat:
    # scipy's _quat_canonical_single: w >= 0, ties broken by x, then y, then z
    x, y, z, w = q
    if (
        w < 0
        or (w == 0 and x < 0)
        or (w == 0 and x == 0 and y < 0)
        or (w == 0 and x == 0 and y == 0 and z < 0)
    ):
        return (-x, -y, -z, -w)
    return q


def _compose(p: _Quat, q: _Quat) -> _Quat:
    # scipy's _compose_quat_single: p * q = (p_w q_v + q_w p_v + p_v x q_v, p_w q_w - p_v . q_v)
    px, py, pz, pw = p
    qx, qy, qz, qw = q
    cx = py * qz - pz * qy
    cy = pz * qx - px * qz
    cz = px * qy - py * qx
    return (
        pw * qx + qw * px + cx,
        pw * qy + qw * py + cy,
        pw * qz + qw * pz + cz,
        pw * qw - px * qx - py * qy - pz * qz,
    )


def _matrix_rows(q: _Quat) -> list[list[float]]:
    # scipy's as_matrix of a unit quaternion
    x, y, z, w = q
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return [
        [x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)],
        [2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)],
        [2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2],
    ]


def _orthonormal_quat(m: list[list[float]]) -> _Quat | None:
    """scipy's ``from_matrix`` for one matrix that needs neither its determinant error nor its
    SVD (a proper rotation to 1e-12); None otherwise, and the caller asks scipy."""
    (a, b, c), (d, e, f), (g, h, i) = m
    # scipy's test: the Gramian M M^T is np.isclose (atol 1e-12, rtol 1e-5) to the identity
    off = (a * d + b * e + c * f, a * g + b * h + c * i, d * g + e * h + f * i)
    diag = (a * a + b * b + c * c, d * d + e * e + f * f, g * g + h * h + i * i)
    tol = 1e-12 + 1e-5
    if not (all(abs(v) <= 1e-12 for v in off) and all(abs(v - 1.0) <= tol for v in diag)):
        return None  # also NaN: scipy raises or orthogonalises
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) <= 0:
        return None  # a reflection: scipy's error message
    trace = a + e + i
    decision = (a, e, i, trace)
    choice = 0
    for k in (1, 2, 3):  # scipy's _argmax4: the first maximum
        if decision[k] > decision[choice]:
            choice = k
    if choice == 3:
        q = [h - f, c - g, d - b, 1 + trace]
    else:
        j = (choice + 1) % 3
        k = (j + 1) % 3
        q = [0.0, 0.0, 0.0, 0.0]
        q[choice] = 1 - trace + 2 * m[choice][choice]
        q[j] = m[j][choice] + m[choice][j]
        q[k] = m[k][choice] + m[choice][k]
        q[3] = m[k][j] - m[j][k]
    return _canonical(_unit(q[0], q[1], q[2], q[3]))


# --------------------------------------------------------------------------- public


def quat_to_matrix(q: Any) -> FloatArray:
    """Rotation matrix (3, 3) or (N, 3, 3) of quaternion(s) (4,) or (N, 4); normalises them."""
    single = _single_quat(q)
    if single is not None:
        return np.array(_matrix_rows(single))
    return np.asarray(_rotation(q).as_matrix(), dtype=np.float64)


def matrix_to_quat(m: Any) -> FloatArray:
    """The unit quaternion (4,) or (N, 4) of rotation matrix(es), with ``w >= 0``.

    A matrix that is not orthonormal to 1e-12 is orthogonalised first (the nearest rotation, by
    SVD); one with a determinant <= 0 is a ValueError.
    """
    a = np.asarray(m, dtype=np.float64)
    if a.shape == (3, 3):
        q = _orthonormal_quat(a.tolist())
        if q is not None:
            return np.array(q)
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(a).as_quat(canonical=True))


def canonical_quat(q: Any) -> FloatArray:
    """Quaternion(s) with ``w >= 0`` (q and -q are one rotation; this is the sign
    :func:`matrix_to_quat` gives)."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_multiply(a: Any, b: Any) -> FloatArray:
    """The Hamilton product ``a * b`` (rotate by b, then by a) of normalised a and b,
    normalised; (4,) or broadcast (N, 4)."""
    qa, qb = _single_quat(a), _single_quat(b)
    if qa is not None and qb is not None:
        return np.array(_unit(*_compose(qa, qb)))
    return np.asarray((_rotation(a) * _rotation(b)).as_quat(), dtype=np.float64)


def quat_inverse(q: Any) -> FloatArray:
    """The inverse rotation of unit quaternion(s) (the conjugate)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_from_axis_angle(axis: Any, angle: float) -> FloatArray:
    """``(axis sin(angle/2), cos(angle/2))`` for a non-zero axis (normalised); identity for a
    zero axis or angle."""
    x, y, z = np.asarray(axis, dtype=np.float64).tolist()
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12 or angle == 0.0:
        return np.array([0.0, 0.0, 0.0, 1.0])
    s = math.sin(angle / 2.0)
    return np.array([x / n * s, y / n * s, z / n * s, math.cos(angle / 2.0)])


def quat_to_axis_angle(q: Any) -> tuple[FloatArray, float]:
    """The unit axis and the angle in [0, pi] of one quaternion (4,) (the shorter of q and -q;
    normalised first); the axis is z for the identity."""
    single = _single_quat(q)
    if single is None:
        raise ValueError(f"quat_to_axis_angle takes one quaternion (4,), got {np.shape(q)}")
    # scipy's as_rotvec, then the rotation vector's length and direction
    x, y, z, w = _canonical(single)
    angle = 2 * math.atan2(math.sqrt(x * x + y * y + z * z), w)
    if angle <= 1e-3:  # scipy's Taylor series of angle / sin(angle / 2)
        angle2 = angle * angle
        scale = 2 + angle2 / 12 + 7 * angle2 * angle2 / 2880
    else:
        scale = angle / math.sin(angle / 2)
    rx, ry, rz = scale * x, scale * y, scale * z
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-9:
        return np.array([0.0, 0.0, 1.0]), 0.0
    return np.array([rx / angle, ry / angle, rz / angle]), angle


def axis_angle_matrix(axis: Any, angle: float) -> FloatArray:
    """3 x 3 rotation by ``angle`` rad about ``axis`` (normalised)."""
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis, dtype=np.float64)
    return np.asarray(Rotation.from_rotvec(a / np.linalg.norm(a) * angle).as_matrix())


def quat_from_rpy(rpy: Any) -> FloatArray:
    """Quaternion of URDF roll-pitch-yaw: fixed axes, ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_euler("xyz", np.asarray(rpy, dtype=np.float64)).as_quat())


def rotate(q: Any, v: Any) -> FloatArray:
    """Vector(s) ``v`` (3,) or (N, 3) rotated by quaternion(s) ``q`` (4,) or (N, 4)."""
    return np.asarray(_rotation(q).apply(np.asarray(v, dtype=np.float64)), dtype=np.float64)


def skew(p: Any) -> FloatArray:
    """The cross-product matrix ``[p]_x`` (3, 3): ``skew(p) @ v == p x v``."""
    x, y, z = np.asarray(p, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
