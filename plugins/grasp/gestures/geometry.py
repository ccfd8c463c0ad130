"""Geometry of seed 004's gesture control: the Leap-to-world calibration, pointing at the table
(Eqs. 5-7) and the incremental hand-to-robot motion mapping (Eqs. 11-17).

Quaternions are (x, y, z, w) like :class:`sparsectl.types.Pose`; everything is SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

from sparsectl.geometry import (
    matrix_to_quat,
    quat_from_axis_angle,
    quat_inverse,
    quat_multiply,
    quat_to_axis_angle,
    quat_to_matrix,
)

__all__ = [
    "LeapCalibration",
    "MotionMapper",
    "MappingLimits",
    "hand_quaternion",
    "point_on_plane",
]

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- quaternions


def _norm(v: FloatArray) -> float:
    # np.linalg.norm's generality costs microseconds per call on 3-vectors, every frame
    return math.sqrt(float(np.dot(v, v)))


def hand_quaternion(direction: FloatArray, palm_normal: FloatArray) -> FloatArray:
    """Orientation of a hand from its direction and palm normal (frame [s, d, n], s = d x n)."""
    # plain floats: this runs for every mapped frame, and numpy's per-call overhead on 3-vectors
    # was most of its cost (issue 17's 1 ms per frame)
    dx, dy, dz = np.asarray(direction, float).tolist()
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    if not r > 0:
        raise ValueError(f"hand direction {direction} has a zero or NaN length")
    dx, dy, dz = dx / r, dy / r, dz / r
    nx, ny, nz = np.asarray(palm_normal, float).tolist()
    along = nx * dx + ny * dy + nz * dz  # the device's vectors are only nearly orthogonal
    nx, ny, nz = nx - along * dx, ny - along * dy, nz - along * dz
    r = math.sqrt(nx * nx + ny * ny + nz * nz)
    if not r > 0:
        raise ValueError(f"palm normal {palm_normal} is parallel to the direction, or NaN")
    nx, ny, nz = nx / r, ny / r, nz / r
    sx, sy, sz = dy * nz - dz * ny, dz * nx - dx * nz, dx * ny - dy * nx
    return matrix_to_quat(((sx, dx, nx), (sy, dy, ny), (sz, dz, nz)))


# --------------------------------------------------------------------------- calibration


class LeapCalibration(BaseModel):
    """The calibrated transform from the Leap device frame to the robot's world frame.

    ``p_world = scale * R @ p_leap + translation``, R from the quaternion ``rotation_xyzw``.
    The default is a virtual placement of the device on the table top at (0.55, 0, 0.72), the
    operator on the far side (+x) facing the robot's base: Leap x (the operator's right) is world
    +y, Leap y (up) is world +z, Leap z (towards the operator) is world +x.
    """

    model_config = ConfigDict(extra="forbid")

    translation: tuple[float, float, float] = Field(
        (0.55, 0.0, 0.72), description="World position of the Leap origin (m)."
    )
    rotation_xyzw: tuple[float, float, float, float] = Field(
        (0.5, 0.5, 0.5, 0.5),
        description="Rotation of the Leap frame in the world (x, y, z, w); default: Leap x -> "
        "world +y, Leap y -> world +z, Leap z -> world +x.",
    )
    scale: float = Field(1.0, gt=0, le=100, description="Scale from Leap metres to world metres.")

    @field_validator("rotation_xyzw")
    @classmethod
    def _unit(cls, v: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        n = math.sqrt(sum(x * x for x in v))
        if not math.isfinite(n) or n < 1e-6:
            raise ValueError("rotation_xyzw must be a non-zero quaternion")
        return (v[0] / n, v[1] / n, v[2] / n, v[3] / n)

    @property
    def R(self) -> FloatArray:
        # cached per rotation value: this runs for every frame
        key = self.rotation_xyzw
        cached = self.__dict__.get("_R_cache")
        if cached is None or cached[0] != key:
            cached = (key, quat_to_matrix(np.asarray(key)))
            object.__setattr__(self, "_R_cache", cached)
        return cached[1]

    def point(self, p: FloatArray) -> FloatArray:
        """A position in the Leap frame (m) -> world (m)."""
        return self.scale * (self.R @ np.asarray(p, float)) + np.asarray(self.translation)

    def vector(self, v: FloatArray) -> FloatArray:
        """A direction or displacement in the Leap frame -> world (rotated, not translated)."""
        return self.R @ np.asarray(v, float)

    def quaternion(self, q_leap: FloatArray) -> FloatArray:
        """An orientation in the Leap frame -> world."""
        return quat_multiply(np.asarray(self.rotation_xyzw), q_leap)


def point_on_plane(
    origin: FloatArray,
    direction: FloatArray,
    normal: FloatArray | None = None,
    offset: float = 0.0,
    max_range: float = 5.0,
) -> FloatArray | None:
    """Eqs. 5-7: where the ray P_i + s L (s > 0) meets the plane N . P = D, or None.

    ``normal`` defaults to the world's vertical. None when the ray is parallel to the plane,
    points away from it, or meets it farther than
    ``max_range``.
    """
    L = np.asarray(direction, float)
    L = L / np.linalg.norm(L)
    N = np.array([0.0, 0.0, 1.0]) if normal is None else np.asarray(normal, float)
    denom = float(N @ L)
    if abs(denom) < 1e-6:
        return None
    s = (offset - float(N @ origin)) / denom
    if s <= 0 or s > max_range:
        return None
    return np.asarray(origin, float) + s * L


# --------------------------------------------------------------------------- mapping


class MappingLimits(BaseModel):
    """Limits of the mapped motion: a workspace box and speed limits."""

    model_config = ConfigDict(extra="forbid")

    workspace_min: tuple[float, float, float] = Field(
        (-0.8, -0.8, 0.74), description="Lower corner of the end effector's box (m, world)."
    )
    workspace_max: tuple[float, float, float] = Field(
        (0.8, 0.8, 1.6), description="Upper corner of the end effector's box (m, world)."
    )
    max_speed: float = Field(0.5, gt=0, le=5, description="End-effector speed limit (m/s).")
    max_angular_speed: float = Field(
        1.5, gt=0, le=20, description="End-effector angular speed limit (rad/s)."
    )


@dataclass
class MotionMapper:
    """Seed 004's incremental mapping of hand motion onto the end effector.

    Translation (Eq. 11): ``P_r(n+1) = P_r(n) + k (P_h(n+1) - P_h(n))`` with the hand's displacement
    expressed in the world. Rotation (Eqs. 12-17): the hand's rotation between frames
    ``dQ_h = Q_h(n+1) Q_h(n)^-1`` has angle ``theta = 2 arccos(dQ_h.w)`` about its axis; the robot
    turns about the same axis by ``theta_m = k_theta theta``: ``Q_m(n+1) = dQ_m Q_m(n)``.
    ``rotation = 'yaw'`` keeps only the turn about the world's vertical (what the paper mapped in
    its placing experiment), ``'off'`` none. The step is then limited by the speeds and the box.

    Attributes ``position``, ``orientation`` are the commanded end-effector pose.
    """

    position: FloatArray
    orientation: FloatArray
    calibration: LeapCalibration
    limits: MappingLimits
    k: float = 1.0
    k_rot: float = 1.0
    rotation: Literal["full", "yaw", "off"] = "yaw"
    _hand_p: FloatArray | None = field(default=None, repr=False)
    _hand_q: FloatArray | None = field(default=None, repr=False)
    clipped_steps: int = 0
    latched: list[FloatArray] = field(default_factory=list, repr=False)

    def anchor(self) -> None:
        """Forget the previous hand sample (after a hold or on entering mapping): no jump."""
        self._hand_p = None
        self._hand_q = None
        self.latched = []

    def step(
        self,
        palm: FloatArray,
        direction: FloatArray,
        palm_normal: FloatArray,
        dt: float,
        blocked_normals: list[FloatArray] | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """One mapping step from the hand's new sample (Leap frame); returns the new pose.

        ``blocked_normals``: unit contact normals (pointing out of the touched surfaces, towards
        the robot) while the contact force is at its limit. They stay latched: the part of every
        later step that would push further into any of them is removed until the hand moves
        back out along that normal (a controller that lets go when the force dips for a tick
        would hammer the surface).
        """
        cal = self.calibration
        p_h = cal.point(palm)
        q_h = cal.quaternion(hand_quaternion(direction, palm_normal))
        if self._hand_p is None or self._hand_q is None:
            self._hand_p, self._hand_q = p_h, q_h
            return self.position, self.orientation
        delta = self.k * (p_h - self._hand_p)
        dq = quat_multiply(q_h, quat_inverse(self._hand_q))  # Eq. 12
        self._hand_p, self._hand_q = p_h, q_h
        clipped = False
        for n in blocked_normals or []:
            if not any(float(n @ m) > 0.99 for m in self.latched):
                self.latched.append(np.asarray(n, float))
        keep = []
        for n in self.latched:
            push = float(delta @ n)
            if push < 0:
                delta = delta - push * n
                clipped = True
                keep.append(n)
            elif push <= 1e-4:  # not moving away (by 0.1 mm a step): still pressing
                keep.append(n)
        self.latched = keep
        vmax = self.limits.max_speed * max(dt, 1e-6)
        dn = _norm(delta)
        if dn > vmax:
            delta *= vmax / dn
            clipped = True
        new_p = self.position + delta
        lo, hi = np.asarray(self.limits.workspace_min), np.asarray(self.limits.workspace_max)
        boxed = np.clip(new_p, lo, hi)
        clipped |= bool((boxed != new_p).any())
        self.position = boxed
        if self.rotation != "off":
            if self.rotation == "yaw":
                # twist of dq about the vertical: angle of its z-projection
                theta = 2.0 * math.atan2(float(dq[2]), float(dq[3]))
                theta = (theta + math.pi) % (2 * math.pi) - math.pi
                axis = np.array([0.0, 0.0, 1.0])
            else:
                axis, theta = quat_to_axis_angle(dq)  # Eqs. 14-15
            theta_m = self.k_rot * theta  # Eq. 16
            wmax = self.limits.max_angular_speed * max(dt, 1e-6)
            if abs(theta_m) > wmax:
                theta_m = math.copysign(wmax, theta_m)
                clipped = True
            dq_m = quat_from_axis_angle(axis, theta_m)
            q = quat_multiply(dq_m, self.orientation)  # Eq. 17
            self.orientation = q / _norm(q)
        self.clipped_steps += int(clipped)
        return self.position, self.orientation
