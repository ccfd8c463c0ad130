"""Geometry shared by every family: rotations, quaternions and tangent frames.

One home for the conventions that more than one plugin needs, so that two code paths never build
different frames for the same vector. Quaternions are ``(x, y, z, w)`` (scalar last: PyBullet's,
Rerun's and scipy's order) and Hamilton products; rotation matrices act on column vectors. The
rotations are scipy's :class:`scipy.spatial.transform.Rotation`; this module only fixes the
conventions around it (the sign of a quaternion, URDF's roll-pitch-yaw, axis-angle ranges).
"""

from __future__ import annotations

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


def quat_to_matrix(q: Any) -> FloatArray:
    """Rotation matrix (3, 3) or (N, 3, 3) of quaternion(s) (4,) or (N, 4); normalises them."""
    return np.asarray(_rotation(q).as_matrix(), dtype=np.float64)


def matrix_to_quat(m: Any) -> FloatArray:
    """The unit quaternion (4,) or (N, 4) of rotation matrix(es), with ``w >= 0``."""
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(np.asarray(m, dtype=np.float64)).as_quat(canonical=True))


def canonical_quat(q: Any) -> FloatArray:
    """Quaternion(s) with ``w >= 0`` (q and -q are one rotation; this is the sign
    :func:`matrix_to_quat` gives)."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_multiply(a: Any, b: Any) -> FloatArray:
    """The Hamilton product ``a * b`` (rotate by b, then by a), normalised."""
    return np.asarray((_rotation(a) * _rotation(b)).as_quat(), dtype=np.float64)


def quat_inverse(q: Any) -> FloatArray:
    """The inverse rotation of unit quaternion(s) (the conjugate)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_from_axis_angle(axis: Any, angle: float) -> FloatArray:
    """``(axis sin(angle/2), cos(angle/2))`` for a non-zero axis (normalised); identity for a
    zero axis or angle."""
    a = np.asarray(axis, dtype=np.float64)
    n = float(np.linalg.norm(a))
    if n < 1e-12 or angle == 0.0:
        return np.array([0.0, 0.0, 0.0, 1.0])
    return np.append(a / n * np.sin(angle / 2.0), np.cos(angle / 2.0))


def quat_to_axis_angle(q: Any) -> tuple[FloatArray, float]:
    """The unit axis and the angle in [0, pi] of a quaternion (the shorter of q and -q);
    the axis is z for the identity."""
    rotvec = np.asarray(_rotation(q).as_rotvec(), dtype=np.float64)
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-9:
        return np.array([0.0, 0.0, 1.0]), 0.0
    return rotvec / angle, angle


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
