"""The human hand of a recording, calibrated from its markers: hand frame, knuckles, lengths.

The retargeting (:mod:`~sparsectl.plugins.grasp.subspace.retarget`) measures every human tip
from its digit's knuckle, in a frame whose x axis is the direction of the open fingers and whose
y axis is their flexion axis (the synthetic hand model's and the robot's convention). A
recording gives neither: its hand frame is spanned by whichever back-of-hand markers were
stuck on (the pillow recording's lies about 25 deg off its fingers), and no marker sits on a
joint centre. :func:`fit_hand` finds both from the recording's own frames, with the tip marker
and one marker on the proximal phalanx of each finger (the marker map's ``middle``):

1. *Flexion axis (y).* A finger flexes about a fixed axis through its knuckle, so its tip and
   proximal-phalanx markers stay in one plane (the flexion plane; abduction only thickens it).
   The plane of each of index, middle and ring is fitted (least squares, all frames); y is the
   mean of their normals, signed towards the thumb (radial, the data frame's +y side).
2. *Knuckles.* The proximal-phalanx marker is rigid on a segment that turns about the knuckle:
   it moves on a sphere about it. A free sphere fit is ill-posed when the finger mostly flexes
   (the marker then draws an arc of a circle, and every point of the circle's axis fits), so
   the centre is held in the finger's flexion plane: a linear (Kasa) fit of centre and radius
   with the centre on the plane.
3. *Distal axis (x).* The open hand: per finger the flexion angle of its knuckle-to-tip
   direction about y, its ``open_percentile`` (1 %: the most open frames, not the single most
   open one) taken as that finger's zero, and x the data frame's x turned about y by the mean
   of those zeros. The open hand is thus the robot's open hand; a recording must contain it.
4. *Lengths.* Each digit's straight reach: the ``length_percentile`` (99 %) of its
   knuckle-to-tip distance over the frames.
5. *Thumb.* Its carpometacarpal joint is neither marked nor moved enough to be fitted (the
   pillow recording's thumb marker moves 10 mm): it is the synthetic hand model's, placed
   relative to the fitted finger knuckles in the calibrated frame and scaled by the fitted
   finger lengths over the model's.

Nothing is tuned to one recording: the only constants are the two percentiles and the fit's
sanity limits (a finger must flex through ``min_flexion_deg``, the fit's residual must stay
below ``max_residual``), and a recording that breaks them is refused with a message that says
why (``human_knuckles`` in the planner config is the way out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from sparsectl.types import FloatArray, PoseSequence

__all__ = ["HandCalibration", "fit_hand", "recorded_hand_points", "model_reference"]

DIGITS = ("thumb", "index", "middle", "ring")
"""The calibrated digits, in the order of the fingertip features."""
_FINGERS = (1, 2, 3)  # index, middle, ring: the fingers whose geometry spans the frame


@dataclass(frozen=True)
class HandCalibration:
    """A recording's hand, in the data's own hand frame (metres).

    Attributes
    ----------
    rotation : (3, 3) columns: the calibrated x (open fingers), y (flexion axis, radial) and z
        (dorsal) axes in the data's hand frame.
    knuckles : (4, 3) thumb CMC and index, middle, ring MCP joint centres in the data's frame.
    lengths : (4,) straight reach of each digit, knuckle to tip marker.
    marker_radius : (4,) knuckle to proximal-phalanx marker (thumb: NaN, not fitted).
    residual : (4,) RMS distance of the proximal-phalanx marker from its sphere (thumb: NaN).
    flexion_range_deg : (4,) 1st to 99th percentile of each finger's flexion (thumb: NaN).
    scale : the fitted finger lengths over the synthetic hand model's (median).
    """

    rotation: FloatArray
    knuckles: FloatArray
    lengths: FloatArray
    marker_radius: FloatArray
    residual: FloatArray
    flexion_range_deg: FloatArray
    scale: float

    def to_calibrated(self, points: FloatArray) -> FloatArray:
        """Points (..., 3) in the data frame -> the calibrated frame (origin unchanged)."""
        return np.asarray(points, float) @ self.rotation

    def knuckles_calibrated(self) -> FloatArray:
        """(4, 3) knuckles in the calibrated frame (origin: the data frame's)."""
        return self.to_calibrated(self.knuckles)

    def frame_angle_deg(self) -> float:
        """How far (deg) the calibrated frame is turned from the data's."""
        c = (float(np.trace(self.rotation)) - 1.0) / 2.0
        return math.degrees(math.acos(min(max(c, -1.0), 1.0)))

    def report(self) -> dict[str, Any]:
        """The fit as plain numbers (mm, deg) for metrics and logs."""

        def mm(a: FloatArray) -> list[Any]:
            return np.round(np.asarray(a) * 1e3, 1).tolist()

        return {
            "frame_turn_deg": round(self.frame_angle_deg(), 2),
            "knuckles_mm": mm(self.knuckles_calibrated()),
            "lengths_mm": mm(self.lengths),
            "marker_radius_mm": mm(self.marker_radius),
            "residual_mm": np.round(self.residual * 1e3, 2).tolist(),
            "flexion_range_deg": np.round(self.flexion_range_deg, 1).tolist(),
            "scale": round(self.scale, 3),
        }


def _plane(points: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Least-squares plane: centroid, unit normal and two in-plane unit vectors."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt[2], vt[0], vt[1]


def _sphere_in_plane(
    points: FloatArray, c0: FloatArray, u: FloatArray, v: FloatArray
) -> tuple[FloatArray, float, float]:
    """Sphere through ``points`` with its centre on the plane ``c0 + a u + b v``.

    ``|p|^2 = 2 p.c + k`` with ``c = c0 + a u + b v`` is linear in (a, b, k) (Kasa's fit).
    Returns the centre, the radius and the RMS radial residual.
    """
    A = np.c_[2 * points @ u, 2 * points @ v, np.ones(len(points))]
    b = (points * points).sum(axis=1) - 2 * points @ c0
    (a, bb, _), *_ = np.linalg.lstsq(A, b, rcond=None)
    centre = c0 + a * u + bb * v
    d = np.linalg.norm(points - centre, axis=1)
    r = float(d.mean())
    return centre, r, float(np.sqrt(np.mean((d - r) ** 2)))


def _flexion(w: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
    """Flexion angles (rad, + towards the palm) of directions ``w`` (N, 3) about axis ``y``,
    measured from ``x`` (both unit, orthogonal; dorsal = x cross y)."""
    z = np.cross(x, y)
    return np.arctan2(-(w @ z), w @ x)


def _frame_and_knuckles(
    tips: FloatArray, middles: FloatArray, open_percentile: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Steps 1-3 of the module's method on (N, 4, 3) points: rotation (3, 3), finger
    knuckles (4, 3) (thumb row NaN), marker radii, residuals and flexion ranges (deg)."""
    knuckles = np.full((4, 3), np.nan)
    radius = np.full(4, np.nan)
    resid = np.full(4, np.nan)
    span = np.full(4, np.nan)
    normals = []
    planes = {}
    for f in _FINGERS:
        c, n, u, v = _plane(np.concatenate([middles[:, f], tips[:, f]]))
        # the data frame's +y is radial (its frame markers say so): the normals point that way
        normals.append(n if n[1] >= 0 else -n)
        planes[f] = (c, u, v)
    y = np.mean(normals, axis=0)
    y /= np.linalg.norm(y)
    x0 = np.array([1.0, 0.0, 0.0]) - y[0] * y  # the data frame's x, made orthogonal to y
    x0 /= np.linalg.norm(x0)
    zero = []
    for f in _FINGERS:
        knuckles[f], radius[f], resid[f] = _sphere_in_plane(middles[:, f], *planes[f])
        w = tips[:, f] - knuckles[f]
        flex = _flexion(w, x0, y)
        lo, hi = np.percentile(flex, [open_percentile, 100 - open_percentile])
        zero.append(lo)
        span[f] = math.degrees(hi - lo)
    a = float(np.mean(zero))
    z0 = np.cross(x0, y)
    x = math.cos(a) * x0 - math.sin(a) * z0  # x0 turned about y by the open hand's flexion
    return np.stack([x, y, np.cross(x, y)], axis=1), knuckles, radius, resid, span


@lru_cache(maxsize=1)
def model_reference() -> tuple[FloatArray, FloatArray]:
    """The synthetic hand model calibrated the same way, in its own calibrated frame: knuckles
    (4, 3) relative to the mean of the index, middle and ring knuckles, and straight lengths
    (4,) from knuckle to tip marker (all joints at 0, so the fingers are open and straight)."""
    from sparsectl.plugins.datasets import hand_model as hm

    pts = hm.forward(np.zeros((1, len(hm.JOINT_NAMES)))).markers[0]
    tips = np.array([pts[hm.SEED_MARKERS.index(hm.DIGIT_MARKERS[d][3])] for d in DIGITS])
    base = np.array([hm.HAND_DIGITS[d].base for d in DIGITS], float)
    # the flexion axes: each finger's base frame's y (its splay turns it about z)
    y = np.mean([np.array(hm.HAND_DIGITS[DIGITS[f]].base_rotation)[:, 1] for f in _FINGERS], 0)
    y /= np.linalg.norm(y)
    w = (tips - base)[list(_FINGERS)]
    w = w - np.outer(w @ y, y)
    x = w.mean(axis=0)
    x /= np.linalg.norm(x)
    rot = np.stack([x, y, np.cross(x, y)], axis=1)
    rel = (base - base[list(_FINGERS)].mean(axis=0)) @ rot
    return rel, np.linalg.norm(tips - base, axis=1)


def fit_hand(
    tips: FloatArray,
    middles: FloatArray,
    open_percentile: float = 1.0,
    length_percentile: float = 99.0,
    min_flexion_deg: float = 15.0,
    max_residual: float = 0.0025,
) -> HandCalibration:
    """Calibrate a recording's hand (the module's method) from its markers over all frames.

    Parameters
    ----------
    tips, middles : (N, 4, 3) tip and proximal-phalanx markers of thumb, index, middle, ring
        in the data's hand frame (m), frames where all are seen (the thumb's middle marker is
        not used).
    open_percentile : percentile of each finger's flexion taken as open (its zero).
    length_percentile : percentile of the knuckle-to-tip distance taken as the straight reach.
    min_flexion_deg : a finger must flex at least this much (1st to 99th percentile) for its
        knuckle to be fitted.
    max_residual : largest RMS distance (m) of a proximal-phalanx marker from its fitted sphere
        (skin motion keeps a marker on a segment within 1-2 mm of it; the pillow recording's
        are 0.5-1.1 mm, a tip marker mistaken for one is 3.5 mm off, test_calibration.py).

    Raises ValueError (one line: which finger and why) when the recording cannot be calibrated.
    """
    T = np.asarray(tips, float)
    Mi = np.asarray(middles, float)
    if T.shape != Mi.shape or T.ndim != 3 or T.shape[1:] != (4, 3):
        raise ValueError(f"tips and middles must both be (N, 4, 3), got {T.shape}, {Mi.shape}")
    ok = np.isfinite(T).all(axis=(1, 2)) & np.isfinite(Mi[:, 1:]).all(axis=(1, 2))
    T, Mi = T[ok], Mi[ok]
    if len(T) < 20:
        raise ValueError(
            f"hand calibration needs at least 20 frames with every marker, got {len(T)}"
        )
    rot, kn, radius, resid, span = _frame_and_knuckles(T, Mi, open_percentile)
    for f in _FINGERS:
        if span[f] < min_flexion_deg:
            raise ValueError(
                f"hand calibration: the {DIGITS[f]} flexes only {span[f]:.1f} deg in the "
                f"recording (needs {min_flexion_deg:g}) to fit its knuckle; give human_knuckles"
            )
        if resid[f] > max_residual:
            raise ValueError(
                f"hand calibration: the {DIGITS[f]}'s proximal-phalanx marker is "
                f"{1e3 * resid[f]:.1f} mm off a sphere about its knuckle (limit "
                f"{1e3 * max_residual:g} mm): is the map's 'middle' marker on the proximal "
                "phalanx? give human_knuckles"
            )
    ref, ref_len = model_reference()
    fingers = list(_FINGERS)
    lengths = np.full(4, np.nan)
    lengths[fingers] = np.percentile(
        np.linalg.norm(T[:, fingers] - kn[fingers], axis=2), length_percentile, axis=0
    )
    scale = float(np.median(lengths[fingers] / ref_len[fingers]))
    # the thumb's CMC: the model's, relative to the fitted finger knuckles, scaled
    kn[0] = kn[fingers].mean(axis=0) + rot @ (scale * ref[0])
    lengths[0] = np.percentile(np.linalg.norm(T[:, 0] - kn[0], axis=1), length_percentile)
    return HandCalibration(rot, kn, lengths, radius, resid, span, scale)


def recorded_hand_points(data: PoseSequence) -> tuple[FloatArray, FloatArray]:
    """Tips and proximal-phalanx markers (N, 4, 3) of thumb..ring in the data's hand frame.

    The tips are the fingertip features; the other markers come from the raw markers the
    dataset keeps (``meta['markers']``, lab frame), moved into each frame's hand frame by the
    rigid motion that maps the lab tips onto the feature tips (four points, Kabsch): that is
    the data's own frame whichever way it was built (frame markers or a rigid fit). Frames
    where a marker is missing are NaN.

    Raises ValueError when the data has no raw markers or its marker map is not a built-in
    one with a ``middle`` marker on each finger.
    """
    from sparsectl.errors import UserError
    from sparsectl.plugins.datasets.markers import builtin_map

    meta = data.meta
    names = tuple(meta.get("marker_names") or ())
    lab = meta.get("markers")
    if lab is None or not names or meta.get("feature") != "fingertips":
        raise ValueError(
            "hand calibration needs fingertip features with the recording's markers "
            "(a marker dataset with feature: fingertips); give human_knuckles"
        )
    try:
        mmap = builtin_map(str(meta.get("marker_map")))
    except UserError:
        raise ValueError(
            f"hand calibration knows the built-in marker maps only, not "
            f"{meta.get('marker_map')!r}; give human_knuckles"
        ) from None
    tips_lab, mids_lab = [], []
    for d in DIGITS:
        dm = mmap.digits.get(d)  # type: ignore[call-overload]
        if dm is None or dm.tip is None or dm.middle is None:
            raise ValueError(f"marker map {mmap.name!r} has no tip and middle marker on the {d}")
        tips_lab.append(names.index(dm.tip))
        mids_lab.append(names.index(dm.middle))
    lab = np.asarray(lab, float)
    n = len(data.poses)
    local_tips = np.asarray(data.poses, float).reshape(n, 4, 3)
    P = lab[:n, tips_lab]
    # rigid motion lab -> hand per frame: local = R (p - cp) + cl, from the four tips
    cp = P.mean(axis=1, keepdims=True)
    cl = local_tips.mean(axis=1, keepdims=True)
    H = np.einsum("nki,nkj->nij", P - cp, local_tips - cl)
    U, _, Vt = np.linalg.svd(np.nan_to_num(H))
    s = np.sign(np.linalg.det(np.einsum("nij,njk->nik", U, Vt)))
    D = np.zeros((n, 3, 3))
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = s
    R = np.einsum("nji,njk,nlk->nil", Vt, D, U)  # V D U^T
    mids = np.einsum("nij,nkj->nki", R, lab[:n, mids_lab] - cp) + cl
    bad = ~(np.isfinite(local_tips).all(axis=(1, 2)) & np.isfinite(P).all(axis=(1, 2)))
    mids[bad] = np.nan
    return local_tips, mids
