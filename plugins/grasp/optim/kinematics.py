"""Closed-form kinematics of the seed-003 bionic arm's positioning chain.

The model (seed 003, section VI: n = 4 joints, m = 3 task coordinates, links 26.5, 33.5 and
15.0 cm): joint 1 (shoulder abduction-adduction) turns the arm's plane about the base's
vertical z axis; joints 2-4 (shoulder, elbow and wrist flexion-extension) are parallel axes
perpendicular to that plane, their angles summed from the horizontal. The end effector is the
palm centre at the end of the third link. An optional fifth joint (wrist pronation-supination)
turns about the last link's own axis and so does not move the palm centre: its Jacobian column
is zero, which the motion QP must (and does) cope with.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sparsectl.plugins import deprecated_names
from sparsectl.types import FloatArray

__all__ = ["BIONIC_ARM_LINKS", "BIONIC_ARM_Q0", "bionic_arm_fk", "bionic_arm_jacobian"]

BIONIC_ARM_LINKS = (0.265, 0.335, 0.150)
"""Link lengths of the seed's arm (m): upper arm, forearm, hand to palm centre."""

BIONIC_ARM_Q0 = np.array([0.1 * np.pi, 0.1 * np.pi, 0.1 * np.pi, 0.0])
"""The seed's initial joint angles q(0) (rad)."""


def _check(q: Any, lengths: Any) -> tuple[FloatArray, FloatArray]:
    q = np.asarray(q, dtype=np.float64)
    L = np.asarray(lengths, dtype=np.float64)
    if L.shape != (3,) or np.any(L <= 0):
        raise ValueError(f"lengths must be three positive link lengths, got {L}")
    if q.shape not in ((4,), (5,)):
        raise ValueError(f"q must have 4 or 5 joint angles, got shape {q.shape}")
    return q, L


def bionic_arm_fk(q: Any, lengths: Any = BIONIC_ARM_LINKS) -> FloatArray:
    """Palm-centre position (3,) in metres for joint angles q (4,) or (5,) in radians."""
    q, L = _check(q, lengths)
    phi = np.cumsum(q[1:4])
    r = float(np.sum(L * np.cos(phi)))
    z = float(np.sum(L * np.sin(phi)))
    return np.array([r * np.cos(q[0]), r * np.sin(q[0]), z])


def bionic_arm_jacobian(q: Any, lengths: Any = BIONIC_ARM_LINKS) -> FloatArray:
    """Position Jacobian (3, n) of :func:`bionic_arm_fk` (n = len(q)); column 5 is zero."""
    q, L = _check(q, lengths)
    phi = np.cumsum(q[1:4])
    r = float(np.sum(L * np.cos(phi)))
    c0, s0 = np.cos(q[0]), np.sin(q[0])
    J = np.zeros((3, q.shape[0]))
    J[:, 0] = [-r * s0, r * c0, 0.0]
    for k in range(3):
        # joint k+2 moves links k..2: d r / d q = -sum L sin(phi), d z / d q = sum L cos(phi)
        dr = -float(np.sum(L[k:] * np.sin(phi[k:])))
        dz = float(np.sum(L[k:] * np.cos(phi[k:])))
        J[:, k + 1] = [dr * c0, dr * s0, dz]
    return J


# the names of sparsectl 0.1, served for one release
_DEPRECATED = {"SEED003_LINKS": "BIONIC_ARM_LINKS", "SEED003_Q0": "BIONIC_ARM_Q0"}


__getattr__ = deprecated_names(__name__, _DEPRECATED)
