"""Geometry shared by every family: tangent frames of unit vectors.

One home for the conventions that more than one plugin needs, so that two code paths never build
different frames for the same vector.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sparsectl.types import FloatArray

__all__ = ["SINGULAR_AXIS", "tangent_basis"]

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
