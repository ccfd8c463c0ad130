"""Kalman filtering of the palm and the fingertips, tuned to seed 004's jitter.

Each tracked point (the palm centre and the five fingertips) has its own constant-velocity
Kalman filter with state (x, vx, y, vy, z, vz) in metres and m/s in the device frame. The
measurement noise is the jitter seed 004 measured (per-axis std 1.23, 0.38, 8.18 mm), so the
filter trusts the precise y axis and smooths the noisy depth axis hardest. Process noise is a
piecewise-constant white acceleration with spectral density ``accel_std``^2 (m/s^2): how quickly
a hand may change its velocity. Frames come at uneven intervals (dropped frames), so the
transition matrices are rebuilt from the actual dt of every frame.

A point that is not measured in a frame is predicted ("coasted") for at most ``coast_s``; after
that its track is dropped and restarted from the next measurement.

The 18 (point, axis) two-state filters are independent, so :class:`HandFilter` runs them as
arrays in closed form (filterpy's predict and Joseph-form update); the tests check it against
filterpy's ``KalmanFilter``, one per point, to 1e-12.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from sparsectl.plugins.inputs.leap.frame import JITTER_MM

__all__ = ["HandFilter"]

# state order (x, vx, y, vy, z, vz): filterpy's order_by_dim convention
_POS = np.array([0, 2, 4])
_VEL = np.array([1, 3, 5])


class HandFilter:
    """Filters one hand: palm centre and five fingertips, 18 independent axis filters at once.

    Each of the six points has a constant-velocity model (the state above), and the three
    axes of a point do not interact (diagonal R, per-axis process noise), so the
    6-state filter of a point splits exactly into three 2-state (position, velocity) filters.
    This class runs those 18 two-state filters as arrays in closed form: the same numbers as
    filterpy's (the tests compare them to six filterpy ``KalmanFilter`` objects), in a few
    microseconds per frame instead of six filterpy predict/update calls.

    Parameters
    ----------
    jitter_mm : (3,) per-axis measurement std, mm (default: seed 004's).
    accel_std : process acceleration std (m/s^2).
    coast_s : prediction horizon for a missed point (s).
    """

    N = 6  # palm + five tips

    def __init__(
        self,
        jitter_mm: tuple[float, float, float] = JITTER_MM,
        accel_std: float = 1.0,
        coast_s: float = 0.1,
    ) -> None:
        n = self.N
        self.r = np.tile((np.asarray(jitter_mm, float) * 1e-3) ** 2, (n, 1))  # (6, 3)
        self.q = float(accel_std) ** 2
        self.coast_s = float(coast_s)
        # per point and axis: position, velocity and the symmetric 2 x 2 covariance
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.p00 = np.zeros((n, 3))
        self.p01 = np.zeros((n, 3))
        self.p11 = np.zeros((n, 3))
        self.t_state = np.zeros(n)  # time each point's state refers to
        self.t_last = np.full(n, -np.inf)  # time of each point's last measurement
        self.live = np.zeros(n, bool)

    def reset(self) -> None:
        self.live[:] = False

    def step(
        self,
        t: float,
        palm: NDArray[np.float64] | None,
        tips: NDArray[np.float64] | None,
    ) -> tuple[NDArray[np.float64] | None, NDArray[np.float64], NDArray[np.bool_]]:
        """Filter one frame at time t (s): palm (3,) m or None, tips (5, 3) m (NaN rows missing).

        Returns the filtered palm (or None), the filtered tips (5, 3) (NaN where no track) and
        which tips have a live track (measured now or coasting).
        """
        z = np.empty((self.N, 3))
        z[0] = np.nan if palm is None else palm
        z[1:] = np.nan if tips is None else tips
        seen = np.isfinite(z).all(axis=1)
        # a track ends after coasting too long, or when time jumps back / more than 1 s ahead
        dt = t - self.t_state
        live = self.live & (seen | (t - self.t_last <= self.coast_s)) & (dt >= 0) & (dt <= 1.0)
        # masked updates on whole arrays: a zero dt or a zero gain leaves a state unchanged
        d = np.where(live, dt, 0.0)[:, None]
        q = self.q
        p00, p01, p11 = self.p00, self.p01, self.p11
        # P <- F P F^T + Q with F = [[1, dt], [0, 1]], Q = q [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]
        d2 = d * d
        p00 = p00 + 2 * d * p01 + d2 * p11 + 0.25 * d2 * d2 * q
        p01 = p01 + d * p11 + 0.5 * d2 * d * q
        p11 = p11 + d2 * q
        pos = self.pos + d * self.vel
        upd = (seen & live)[:, None]
        r = self.r
        s = p00 + r  # innovation variance per axis
        k0 = np.where(upd, p00 / s, 0.0)
        k1 = np.where(upd, p01 / s, 0.0)
        y = np.where(upd, z - pos, 0.0)
        pos = pos + k0 * y
        vel = self.vel + k1 * y
        # Joseph form, as filterpy: P <- (I - K H) P (I - K H)^T + K R K^T
        c = 1 - k0
        m00 = c * c * p00 + k0 * k0 * r
        m01 = c * (p01 - k1 * p00) + k0 * k1 * r
        m11 = p11 - 2 * k1 * p01 + k1 * k1 * (p00 + r)
        # start tracks: position measured, velocity unknown (a hand moves at up to ~1 m/s)
        new = (seen & ~live)[:, None]
        self.pos = np.where(new, z, pos)
        self.vel = np.where(new, 0.0, vel)
        self.p00 = np.where(new, r, m00)
        self.p01 = np.where(new, 0.0, m01)
        self.p11 = np.where(new, 0.25, m11)
        live |= seen
        self.live = live
        self.t_state = np.where(live, t, self.t_state)
        self.t_last = np.where(seen, t, self.t_last)
        est = np.where(live[:, None], self.pos, np.nan)
        return (est[0] if live[0] else None), est[1:], live[1:].copy()

    def state(self) -> dict[str, Any]:
        return {"palm_velocity": self.vel[0].tolist() if self.live[0] else None}
