"""Fingertip retargeting for the ``subspace`` planner: human fingertips -> robot joint angles.

Seed 000 computes the DLR/HIT hand's joint angles "using an inverse kinematics procedure that
minimized the distance between each finger's endpoint position with respect to the knuckle of
the finger". :class:`HandRetargeter` does that with the robot's closed-form fingertip IK
(``robot.ik``, :class:`sparsectl.plugins.robots.dlr_hit_hand.FingertipIK`), on the human tips
scaled by the hand-size ratio (``factor``, 1.5 for seed 000's hand), plus one correction the
paper does not need to spell out but its precision grasp depends on:

*Pinch preservation.* The robot's fingers are longer than a human's and flex less (middle and
distal joints to 65 deg), so a human pinch (thumb pad on index pad) scaled and solved finger by
finger leaves the robot's thumb and index several centimetres apart: the scaled meeting point
lies where the robot's index cannot reach. When the human thumb-index distance ``g`` is small,
both robot targets are therefore moved to the robot's own pinch point ``P``: of the points both
robot digits can reach (precomputed once: index tips over a joint grid within 4 mm of a thumb
tip over its grid, no deeper than ``pinch_depth`` below the palm) the one nearest to
``pinch_centre``. The thumb goes to ``P - u g_r / 2`` and the index to ``P + u g_r / 2``, with
``u`` the hand's x axis (the direction in which this hand's thumb and index oppose) and
``g_r = factor * max(g - contact_gap, 0)`` (the tip markers sit on the nails, so touching pads
leave ``contact_gap`` between them): the person controls how far the pinch is closed, the hand's
geometry where it closes. The blend weight rises linearly from 0 at ``g = pinch_open`` to 1 at
``g = pinch_closed``, so the map stays continuous. Only the index: with the published thumb
geometry the thumb cannot reach the middle or ring fingertips at all.

A robot without ``ik`` gets the pose as joint angles when their numbers match (test doubles and
joint-angle datasets), else an error that says so.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sparsectl.types import FloatArray

__all__ = ["HandRetargeter", "JointPassthrough", "make_retargeter"]


class HandRetargeter:
    """Human fingertips (12,) thumb..ring in the hand frame -> robot joint angles (13,).

    Parameters
    ----------
    ik : the robot's fingertip IK (``solve(targets (4, 3), q0) -> (q, err)``, ``forward``,
        ``knuckles``, ``l1..l3``, ``_planar``/``_local_tips`` of the DLR/HIT hand).
    factor : robot / human hand size.
    pinch_closed, pinch_open : human thumb-index tip distances (m) of full / no pinch blending.
    contact_gap : human tip distance when the pads touch (m).
    opposition : range of the thumb's opposition angle the IK searches (rad), see
        :meth:`solve`.
    pinch_centre : where in the hand frame (m) the pinch point is chosen near.
    opp_softness : tip error (m) over which thumb opposition candidates are averaged.
    abduction_softening : reach (m) below which a digit's abduction is eased towards 0 where
        its tip passes under the knuckle (see ``FingertipIK._planar``): there the exact azimuth
        flips between the joint limits for tips a millimetre apart, and the abduction joints
        made most of the largest joint-space jumps over the control space.
    pinch_depth : deepest pinch point below the palm plane (m). Deeper, the index curls so far
        that its tip presses a small object down onto the table instead of squeezing it from
        the side: in simulated eraser pinches the pinch held at 90 and 105 mm and slipped at
        110 and 116 mm.
    """

    def __init__(
        self,
        ik: Any,
        factor: float = 1.5,
        pinch_closed: float = 0.042,
        pinch_open: float = 0.065,
        contact_gap: float = 0.034,
        opposition: tuple[float, float] = (math.radians(60), math.radians(90)),
        pinch_depth: float = 0.105,
        pinch_centre: tuple[float, float, float] = (0.175, 0.047, -0.1),
        opp_softness: float = 0.003,
        abduction_softening: float = 0.02,
    ) -> None:
        if not pinch_open > pinch_closed:
            raise ValueError("pinch_open must be larger than pinch_closed")
        self.ik = ik
        self.factor = float(factor)
        self.pinch_closed = float(pinch_closed)
        self.pinch_open = float(pinch_open)
        self.contact_gap = float(contact_gap)
        self.pinch_depth = float(pinch_depth)
        self.pinch_centre = np.asarray(pinch_centre, float)
        if not opp_softness > 0:
            raise ValueError("opp_softness must be positive")
        self.opp_softness = float(opp_softness)
        if not abduction_softening >= 0:
            raise ValueError("abduction_softening must be >= 0")
        self.abduction_softening = float(abduction_softening)
        self._pinch_points: FloatArray | None = None
        self.human_knuckles: FloatArray | None = None
        # columns: the human hand's x (open fingers), y (flexion axis), z in the data's frame
        self.human_rotation: FloatArray = np.eye(3)
        self._curl_linear = False  # reach by the robot's curl angle (calibrate with lengths)
        self._mid_max = math.acos(getattr(ik, "_c_min", math.cos(65 * math.pi / 180)))
        self._range: FloatArray | None = None
        self._tree: Any = None
        self.last_error: FloatArray = np.zeros(4)
        self.last_pinch_weight = 0.0
        lo, hi = float(opposition[0]), float(opposition[1])
        if not hi >= lo:
            raise ValueError("the opposition range must be (low, high)")
        self._opp_grid = np.linspace(lo, hi, max(2, int(round(math.degrees(hi - lo) / 1.5)) + 1))

    @property
    def n_features(self) -> int:
        return 12

    def pinch_points(self) -> FloatArray:
        """(M, 3) points in the hand frame both the thumb and the index tip can reach."""
        if self._pinch_points is None:
            from scipy.spatial import cKDTree

            ik = self.ik
            deg = math.pi / 180

            def grid(na: int, n1: int, n2: int) -> FloatArray:
                a, b, c = np.meshgrid(
                    np.linspace(-15, 15, na) * deg,
                    np.linspace(0, 85, n1) * deg,
                    np.linspace(0, 65, n2) * deg,
                    indexing="ij",
                )
                return np.stack([a.ravel(), b.ravel(), c.ravel()], axis=1)

            local = ik._local_tips(grid(7, 30, 24))
            thumb = np.concatenate(
                [
                    ik.knuckles[0] + local @ ik.knuckle_rotations(o)[0].T
                    for o in np.linspace(0, 90, 19) * deg
                ]
            )
            index = ik.knuckles[1] + ik._local_tips(grid(7, 35, 27))
            dist, _ = cKDTree(thumb).query(index)
            pts = index[(dist < 0.004) & (index[:, 2] >= -self.pinch_depth)]
            if len(pts) == 0:  # a hand whose thumb cannot meet its index: no correction
                pts = np.empty((0, 3))
            self._pinch_points = pts
            self._tree = cKDTree(pts) if len(pts) else None
        return self._pinch_points

    def calibrate(
        self,
        poses: FloatArray,
        knuckles: FloatArray,
        percentile: float = 1.0,
        rotation: FloatArray | None = None,
        lengths: FloatArray | None = None,
    ) -> None:
        """Map each finger's human reach range (in ``poses``) onto the robot finger's range.

        With human ``knuckles`` (4, 3), a robot tip target keeps the human tip's direction from
        its knuckle (turned by ``rotation``, the human hand's axes in the data's frame, onto
        the robot's), and its distance is the human distance rescaled to the robot finger's
        [fully curled, straight] range: from the data's [p, 100 - p] percentile range, or, with
        the human straight ``lengths`` (4,), in proportion to them (a finger at 80 % of its
        length is at 80 % of the robot's, within the robot's curl limit).
        """
        P = np.asarray(poses, float).reshape(-1, 4, 3)
        kn = np.asarray(knuckles, float).reshape(4, 3)
        d = np.linalg.norm(P - kn, axis=2)
        lo = np.percentile(d, percentile, axis=0)
        hi = np.percentile(d, 100 - percentile, axis=0)
        self.human_rotation = np.eye(3) if rotation is None else np.asarray(rotation, float)
        ik = self.ik
        c = math.cos(65 * math.pi / 180)
        l1, l2, l3 = ik.l1, ik.l2, ik.l3
        rmin = math.sqrt(
            l1 * l1 + l2 * l2 + l3 * l3 + 2 * l2 * (l1 + l3) * c + 2 * l1 * l3 * (2 * c * c - 1)
        )
        rmax = 0.995 * (l1 + l2 + l3)
        self._curl_linear = lengths is not None
        if lengths is not None:
            hi = np.asarray(lengths, float).reshape(4)
            lo = hi * (rmin / rmax)
        self.human_knuckles = kn
        self._range = np.array([lo, np.maximum(hi, lo + 1e-6), [rmin] * 4, [rmax] * 4])

    def _reach_at(self, theta2: FloatArray) -> FloatArray:
        """Knuckle-to-tip distance of a robot finger curled ``theta2`` (middle = distal)."""
        l1, l2, l3 = self.ik.l1, self.ik.l2, self.ik.l3
        c = np.cos(theta2)
        return np.sqrt(
            l1 * l1 + l2 * l2 + l3 * l3 + 2 * l2 * (l1 + l3) * c + 2 * l1 * l3 * (2 * c * c - 1)
        )

    def targets(self, pose: FloatArray, pinch_weight: float | None = None) -> FloatArray:
        """Robot fingertip targets (4, 3) in the hand frame for a human pose (12,).

        ``pinch_weight`` holds the pinch blend at that weight instead of deriving it from the
        thumb-index distance: 1 keeps the thumb and index on the pinch line whatever the rest of
        the pose (a pinch task's grasp, see :class:`~sparsectl.plugins.grasp.subspace.tasks.Task`).
        """
        h = np.asarray(pose, float).reshape(4, 3)
        if self._range is not None and self.human_knuckles is not None:
            v = (h - self.human_knuckles) @ self.human_rotation
            d = np.maximum(np.linalg.norm(v, axis=1), 1e-9)
            lo, hi, rlo, rhi = self._range
            s = np.clip((d - lo) / (hi - lo), 0.0, 1.0)
            if self._curl_linear:
                # the robot's curl (middle = distal joint) linear in the human reach fraction:
                # a reach linear in it would need the curl's inverse, whose slope is infinite
                # at a straight finger, and a nearly straight human finger's millimetre of
                # noise then swung the robot's middle joints through half their range
                r = np.minimum(self._reach_at((1.0 - s) * self._mid_max), rhi)
            else:
                r = rlo + s * (rhi - rlo)
            t = self.ik.knuckles + (v / d[:, None]) * r[:, None]
        else:
            t = self.factor * h
        g = float(np.linalg.norm(h[1] - h[0]))
        w = (self.pinch_open - g) / (self.pinch_open - self.pinch_closed)
        w = min(max(w if pinch_weight is None else pinch_weight, 0.0), 1.0)
        self.last_pinch_weight = w
        if w > 0.0:
            self.pinch_points()
            if self._tree is not None:
                _, i = self._tree.query(self.pinch_centre)
                p = self._pinch_points[i]  # type: ignore[index]
                u = np.array([1.0, 0.0, 0.0])  # the robot's thumb-index opposition axis
                half = 0.5 * self.factor * max(g - self.contact_gap, 0.0)
                t[1] = (1 - w) * t[1] + w * (p + u * half)
                t[0] = (1 - w) * t[0] + w * (p - u * half)
        return t

    def solve(self, targets: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Joint angles (13,) and tip errors (4,) for robot tip targets (4, 3).

        The thumb has four joints for three coordinates; over its full opposition range the
        least-error solution flips between far-apart angles (a thumb folded across the palm
        versus one opposed below it) for nearly equal targets. The search is therefore kept
        to ``opposition`` (rad, default 60-90 deg: an opposed thumb, what every grasp of the
        DLR/HIT hand uses), on a 1.5-degree grid; the angle is the soft minimum over the grid
        (weights ``exp(-(err - err_min) / opp_softness)``), a continuous function of the target
        (a hard arg-min still jumped between the ends of the range: the thumb's joints made
        most of the joint-space jumps over a dense grid of the control space).
        """
        ik = self.ik
        p = np.asarray(targets, float)
        rel = p - ik.knuckles
        opps = self._opp_grid
        thumb_local = ik._thumb_local(opps, rel[0])
        soft = self.abduction_softening
        angles = ik._planar(np.vstack([thumb_local, rel[1:]]), soft)
        tips = ik._local_tips(angles)
        k = len(opps)
        err_t = np.linalg.norm(tips[:k] - thumb_local, axis=1)
        # soft minimum over the candidates: the opposition angle is a continuous function of the
        # target even where two far-apart angles fit about equally well
        w = np.exp(-(err_t - err_t.min()) / self.opp_softness)
        opp = float((w * opps).sum() / w.sum())
        local = ik._thumb_local(np.array([opp]), rel[0])
        ang_t = ik._planar(local, soft)
        q = np.empty(13)
        q[0] = opp
        q[1:4] = ang_t[0]
        q[4:] = angles[k:].reshape(-1)
        err = np.empty(4)
        err[0] = float(np.linalg.norm(ik._local_tips(ang_t)[0] - local[0]))
        err[1:] = np.linalg.norm(tips[k:] - rel[1:], axis=1)
        return q, err

    def __call__(
        self, pose: FloatArray, q0: FloatArray | None = None, pinch_weight: float | None = None
    ) -> FloatArray:
        """Joint angles (13,) for a human fingertip pose (12,) (``q0`` is not needed;
        ``pinch_weight`` as in :meth:`targets`)."""
        q, err = self.solve(self.targets(pose, pinch_weight))
        self.last_error = err
        return q


class JointPassthrough:
    """A pose that already is joint angles (as many features as the robot has joints)."""

    def __init__(self, limits: FloatArray) -> None:
        self.limits = np.asarray(limits, float)
        self.last_error = np.zeros(0)
        self.last_pinch_weight = 0.0

    @property
    def n_features(self) -> int:
        return int(self.limits.shape[0])

    def __call__(
        self, pose: FloatArray, q0: FloatArray | None = None, pinch_weight: float | None = None
    ) -> FloatArray:
        return np.clip(np.asarray(pose, float), self.limits[:, 0], self.limits[:, 1])


def make_retargeter(
    robot: Any, ik: Any, n_features: int, **options: Any
) -> HandRetargeter | JointPassthrough:
    """The retargeting for ``robot`` and poses of ``n_features`` features: a
    :class:`HandRetargeter` (given ``options``) for fingertip poses and a robot with fingertip
    IK ``ik`` (None: it has none), else joint angles passed through.

    Raises ValueError (one line, says what would fit) when neither applies.
    """
    if ik is not None and n_features == 12:
        return HandRetargeter(ik, **options)
    limits = np.asarray(robot.joint_limits, float)
    if n_features == limits.shape[0]:
        return JointPassthrough(limits)
    raise ValueError(
        f"cannot retarget {n_features}-feature poses to {type(robot).__name__} "
        f"({limits.shape[0]} joints): use the 'fingertips' feature (12 values, thumb..ring) "
        "with a robot that has fingertip IK, or joint-angle poses with one value per joint"
    )
