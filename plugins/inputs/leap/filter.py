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

The 18 (point, axis) two-state filters are independent, so :class:`HandFilter` runs them in
closed form (filterpy's predict and Joseph-form update); the tests check it against filterpy's
``KalmanFilter``, one per point, to 1e-12.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sparsectl.plugins.inputs.leap.frame import JITTER_MM

__all__ = ["HandFilter"]

_NAN3 = [math.nan] * 3  # the estimate of a point without a track


class HandFilter:
    """Filters one hand: palm centre and five fingertips, 18 independent axis filters.

    Each of the six points has a constant-velocity model (the state above), and the three
    axes of a point do not interact (diagonal R, per-axis process noise), so the
    6-state filter of a point splits exactly into three 2-state (position, velocity) filters.
    This class runs those 18 two-state filters in closed form on plain floats: the same
    numbers as filterpy's (the tests compare them to six filterpy ``KalmanFilter`` objects).
    Floats, not arrays: for 2 x 2 problems the per-call cost of array operations (some 40 of
    them per frame, however the 18 filters were grouped) was the filter's whole cost, and a
    point that is not tracked costs nothing here.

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
        std = [float(j) * 1e-3 for j in jitter_mm]
        self.r = [v * v for v in std]  # measurement variance per axis
        self.q = float(accel_std) ** 2
        self.coast_s = float(coast_s)
        # per point: position, velocity and the symmetric 2 x 2 covariance (p00, p01, p11),
        # each per axis; the time its state refers to and the time of its last measurement
        self.pos = [[0.0] * 3 for _ in range(self.N)]
        self.vel = [[0.0] * 3 for _ in range(self.N)]
        self.p00 = [[0.0] * 3 for _ in range(self.N)]
        self.p01 = [[0.0] * 3 for _ in range(self.N)]
        self.p11 = [[0.0] * 3 for _ in range(self.N)]
        self.t_state = [0.0] * self.N
        self.t_last = [-math.inf] * self.N
        self.live = [False] * self.N

    def reset(self) -> None:
        self.live = [False] * self.N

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
        est = self.step_floats(
            t, None if palm is None else palm.tolist(), None if tips is None else tips.tolist()
        )
        return (
            np.array(est[0]) if self.live[0] else None,
            np.array(est[1:]),
            np.array(self.live[1:]),
        )

    def step_floats(
        self, t: float, palm: list[float] | None, tips: list[list[float]] | None
    ) -> list[list[float]]:
        """:meth:`step` on floats: palm [x, y, z] or None, tips five [x, y, z] (NaN: missing)
        or None; returns the six estimates, palm first ([NaN] * 3 where no track; ``live``
        says which points have one). For a caller that reads the numbers as floats anyway
        (the input's per-frame path), the arrays of :meth:`step` would be three array
        operations more for each frame. The lists returned are the filter's own state (and a
        shared NaN row): read them, do not change them."""
        t = float(t)
        points: list[list[float] | None] = [palm]
        points += [None] * 5 if tips is None else tips
        q, r, est = self.q, self.r, []
        for i, point in enumerate(points):
            z = _NAN3 if point is None else point
            seen = all(map(math.isfinite, z))
            dt = t - self.t_state[i]
            # a track ends after coasting too long, or when time jumps back / more than 1 s ahead
            live = (
                self.live[i] and (seen or t - self.t_last[i] <= self.coast_s) and 0.0 <= dt <= 1.0
            )
            pos, vel = self.pos[i], self.vel[i]
            if live:
                p00, p01, p11 = self.p00[i], self.p01[i], self.p11[i]
                d2 = dt * dt
                # P <- F P F^T + Q, F = [[1, dt], [0, 1]], Q = q [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]
                for a in range(3):
                    a00 = p00[a] + 2 * dt * p01[a] + d2 * p11[a] + 0.25 * d2 * d2 * q
                    a01 = p01[a] + dt * p11[a] + 0.5 * d2 * dt * q
                    a11 = p11[a] + d2 * q
                    x = pos[a] + dt * vel[a]
                    if seen:
                        ra = r[a]
                        s = a00 + ra  # innovation variance
                        k0, k1 = a00 / s, a01 / s
                        y = z[a] - x
                        x = x + k0 * y
                        vel[a] = vel[a] + k1 * y
                        # Joseph form, as filterpy: P <- (I - K H) P (I - K H)^T + K R K^T
                        c = 1 - k0
                        p00[a] = c * c * a00 + k0 * k0 * ra
                        p01[a] = c * (a01 - k1 * a00) + k0 * k1 * ra
                        p11[a] = a11 - 2 * k1 * a01 + k1 * k1 * (a00 + ra)
                    else:
                        p00[a], p01[a], p11[a] = a00, a01, a11
                    pos[a] = x
            elif seen:
                # a new track: position measured, velocity unknown (a hand moves at up to ~1 m/s)
                self.pos[i], self.vel[i] = list(z), [0.0] * 3
                self.p00[i], self.p01[i], self.p11[i] = list(r), [0.0] * 3, [0.25] * 3
                live = True
            self.live[i] = live
            if live:
                self.t_state[i] = t
            if seen:
                self.t_last[i] = t
            est.append(self.pos[i] if live else _NAN3)
        return est

    def state(self) -> dict[str, Any]:
        return {"palm_velocity": list(self.vel[0]) if self.live[0] else None}
