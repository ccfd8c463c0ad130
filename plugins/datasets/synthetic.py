"""``synthetic-hand``: seeded motion capture of a kinematic hand doing what the seeds recorded.

A script of motions (finger tapping, power grasps around a 1.5 in = 38.1 mm cylinder, precision
grasps with the thumb meeting each finger, idle) is played on :mod:`hand_model` with
minimum-jerk transitions between key poses (Flash & Hogan 1985: s = 10 t^3 - 15 t^4 + 6 t^5),
at several forearm orientations, sampled at 100-120 Hz. Key poses come from inverse kinematics:
a power grasp puts every digit's pad on the cylinder and its inner segments tangent to it; a
precision grasp brings the thumb pad onto the finger pad with the pads facing each other.

The 25 markers (seed layout) then get Vicon-like measurement noise (Gaussian, 0.5 mm per axis
by default) and occlusion dropout: each marker drops out as a Poisson process whose rate grows
when its digit is flexed (fingertips hide inside a fist) and when the back of the hand turns
away from the overhead cameras, gaps last a geometric number of frames, and never more than
``max_missing`` markers are missing at once (seed 000 selected data with at most one; seed
001's had up to eight).

Presets: ``rss2007`` (seed 000: tapping with each digit, 2 power grasps, 3 precision grasps, one
orientation, about 500 frames, at most one marker missing) and ``jenkins2008`` (seed 001: about
3000 frames, power and precision grasps at three orientations with more variety, up to eight
markers missing).

Ground truth travels with the data (``PoseSequence.meta``): ``joint_angles`` (N, 24) with
``joint_names``, ``fingertips_hand`` (N, 5, 3) in the model's hand frame, ``fingertips_lab``
(N, 5, 3), ``markers_true`` (N, 25, 3) before noise and dropout, and ``phase`` (N,).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, field_validator

from sparsectl.plugin import Dataset
from sparsectl.plugins.datasets import hand_model as hm
from sparsectl.plugins.datasets.markers import MarkerData, concat
from sparsectl.plugins.datasets.processing import MocapOptions, to_sequence
from sparsectl.types import PoseSequence

FloatArray = NDArray[np.float64]

CYLINDER_DIAMETER_M = 1.5 * 0.0254  # seed 001: "a hypothetical cylindrical object ... 1.5in"

MOTIONS = (
    "idle",
    *(f"tap-{d}" for d in hm.DIGITS),
    "power",
    *(f"precision-{f}" for f in hm.FINGERS),
)

# Forearm orientations in the lab (z up, x forward): (roll about the forearm, pitch) in degrees.
ORIENTATIONS: tuple[tuple[float, float], ...] = (
    (0.0, 0.0),  # palm down
    (90.0, 0.0),  # thumb up (mid-supination)
    (150.0, 10.0),  # palm up-ish: the markers on the back face away from the cameras
    (45.0, -20.0),  # half turned, fingers raised
)
FOREARM_POSITION = np.array([0.35, 0.0, 0.95])  # wrist centre above a table, metres


def min_jerk(tau: FloatArray) -> FloatArray:
    """Minimum-jerk time scaling s(tau) on [0, 1] (zero velocity and acceleration at ends)."""
    t = np.clip(tau, 0.0, 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


# --------------------------------------------------------------------------- key poses


def _q(**angles: float) -> FloatArray:
    q = np.zeros(len(hm.JOINT_NAMES))
    for name, value in angles.items():
        q[hm.joint_index(name)] = value
    return q


def rest_pose() -> FloatArray:
    """The relaxed hand: slight flexion everywhere, thumb beside the index."""
    q = np.zeros(len(hm.JOINT_NAMES))
    for f, (mcp, pip, dip) in {
        "index": (0.20, 0.30, 0.15),
        "middle": (0.25, 0.35, 0.18),
        "ring": (0.30, 0.40, 0.20),
        "little": (0.35, 0.45, 0.22),
    }.items():
        q[hm.joint_index(f"{f}_mcp_flex")] = mcp
        q[hm.joint_index(f"{f}_pip_flex")] = pip
        q[hm.joint_index(f"{f}_dip_flex")] = dip
    q[hm.joint_index("thumb_cmc_abd")] = 0.15
    q[hm.joint_index("thumb_cmc_flex")] = -0.10
    q[hm.joint_index("thumb_mcp_flex")] = 0.15
    q[hm.joint_index("thumb_ip_flex")] = 0.15
    return q


def open_pose() -> FloatArray:
    """Preshape of a power grasp: fingers extended and spread, thumb abducted."""
    q = _q(
        thumb_cmc_abd=0.5,
        thumb_cmc_flex=-0.35,
        thumb_mcp_flex=0.05,
        thumb_ip_flex=0.05,
        index_mcp_abd=0.15,
        ring_mcp_abd=-0.12,
        little_mcp_abd=-0.25,
    )
    for f in hm.FINGERS:
        q[hm.joint_index(f"{f}_mcp_flex")] = -0.05
        q[hm.joint_index(f"{f}_pip_flex")] = 0.05
        q[hm.joint_index(f"{f}_dip_flex")] = 0.05
    return q


def tap_pose(digit: str) -> FloatArray:
    """The down position of a tap: the digit flexed at its base joint, the rest relaxed."""
    q = rest_pose()
    if digit == "thumb":
        q[hm.joint_index("thumb_cmc_flex")] += 0.45
        q[hm.joint_index("thumb_mcp_flex")] += 0.35
    else:
        q[hm.joint_index(f"{digit}_mcp_flex")] += 0.75
        q[hm.joint_index(f"{digit}_pip_flex")] += 0.30
    return hm.clip_to_limits(q)


@dataclass(frozen=True)
class Cylinder:
    """A cylinder in the hand frame: a point on its axis, the axis direction, the radius."""

    centre: tuple[float, float, float]
    axis: tuple[float, float, float]
    radius: float = CYLINDER_DIAMETER_M / 2

    def distance(self, points: FloatArray) -> FloatArray:
        """Distance of points (..., 3) from the axis."""
        a = np.asarray(self.axis) / np.linalg.norm(self.axis)
        v = np.asarray(points) - np.asarray(self.centre)
        return np.asarray(np.linalg.norm(v - (v @ a)[..., None] * a, axis=-1))


# The axis runs obliquely across the palm, from the hypothenar (proximal, ulnar) towards the
# index base (distal, radial), as in a human power grip; the palm's skin just touches it.
DEFAULT_CYLINDER = Cylinder(centre=(0.085, 0.0, -0.036), axis=(0.35, 1.0, 0.0))


def _solve(residual: Any, x0: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Bounded least squares where ``residual`` maps a batch (K, n) to (K, R).

    The Jacobian is forward differences evaluated in one batched call (the kinematics are
    vectorised over frames), which is ~10x faster than scipy's column-by-column default.
    """
    from scipy.optimize import least_squares

    step = 1e-6

    def fun(x: FloatArray) -> FloatArray:
        return np.asarray(residual(x[None])[0])

    def jac(x: FloatArray) -> FloatArray:
        h = np.where(x + step <= hi, step, -step)
        batch = np.vstack([x[None], x[None] + np.diag(h)])
        r = residual(batch)
        return np.asarray(((r[1:] - r[0]) / h[:, None]).T)

    start = np.clip(x0, lo + 1e-6, hi - 1e-6)
    return np.asarray(least_squares(fun, start, jac=jac, bounds=(lo, hi), xtol=1e-10).x)


@functools.lru_cache(maxsize=64)
def power_pose(cylinder: Cylinder = DEFAULT_CYLINDER) -> FloatArray:
    """Every digit wrapped around ``cylinder``: pads on its surface, inner segments tangent.

    Per digit, least squares on the joint angles within their limits: the pad at distance
    ``r`` from the axis, the middle and distal segments' bone axes at ``r + thickness/2``, the
    proximal segment not inside the cylinder, and a weak pull to a natural grip (abduction
    near zero) so the solution is unique.
    """
    q = rest_pose()
    for name in hm.DIGITS:
        digit = hm.HAND_DIGITS[name]
        sl = hm.digit_slice(name)
        if name == "thumb":
            nominal = np.array([0.3, 0.6, 0.0, 0.3, 0.0, 0.3])
            # axial rotation and MCP abduction pulled harder: a power grip closes the thumb by
            # flexion and abduction
            reg = np.array([0.02, 0.02, 0.3, 0.02, 0.3, 0.02])
        else:
            nominal = np.array([0.0, 1.0, 1.0, 0.5])
            reg = np.array([0.3, 0.02, 0.02, 0.02])
        bone_r = cylinder.radius + digit.thickness / 2

        def residual(
            x: FloatArray,
            name: str = name,
            nominal: Any = nominal,
            reg: Any = reg,
            bone_r: float = bone_r,
        ) -> FloatArray:
            joints, _, pads = hm.digit_forward(name, x)
            mids = (joints[:, 1:] + joints[:, :-1]) / 2
            on = np.concatenate([mids[:, 1:], joints[:, 2:3]], axis=1)
            return np.concatenate(
                [
                    (cylinder.distance(on) - bone_r) * 100,
                    (cylinder.distance(pads)[:, None] - cylinder.radius) * 100,
                    np.minimum(0.0, cylinder.distance(mids[:, 0]) - bone_r)[:, None] * 100,
                    reg * (x - nominal),
                ],
                axis=1,
            )

        q[sl] = _solve(residual, nominal, hm.JOINT_LIMITS[sl, 0], hm.JOINT_LIMITS[sl, 1])
    return q


@functools.lru_cache(maxsize=16)
def precision_pose(finger: str, aperture: float = 0.6) -> FloatArray:
    """The thumb pad on ``finger``'s pad, pads turned towards each other (a pinch).

    Thumb and finger joints are solved together by bounded least squares: the pads coincide,
    their palmar normals oppose (weakly weighted: the pads of a real pinch meet at an angle),
    the finger's DIP follows its PIP (DIP ~ 2/3 PIP, the tendon coupling of a free finger), and
    a weak pull to a start posture whose finger flexion is ``aperture`` (rad) picks one of the
    many solutions; side-to-side joints are pulled harder since a pinch barely uses them.
    """
    q = rest_pose()
    q[hm.joint_index(f"{finger}_mcp_flex")] = aperture
    q[hm.joint_index(f"{finger}_pip_flex")] = aperture
    q[hm.joint_index(f"{finger}_dip_flex")] = aperture / 2
    q[hm.joint_index("thumb_cmc_flex")] = 0.5
    q[hm.joint_index("thumb_cmc_abd")] = 0.4
    ts, fs = hm.digit_slice("thumb"), hm.digit_slice(finger)
    cols = np.r_[ts.start : ts.stop, fs.start : fs.stop]
    nominal = q[cols].copy()
    n_thumb = ts.stop - ts.start
    reg = np.full(len(cols), 0.1)
    reg[hm.joint_index("thumb_mcp_abd") - ts.start] = 0.3
    reg[n_thumb + hm.joint_index(f"{finger}_mcp_abd") - fs.start] = 0.5
    pip = n_thumb + hm.joint_index(f"{finger}_pip_flex") - fs.start
    dip = n_thumb + hm.joint_index(f"{finger}_dip_flex") - fs.start

    def residual(x: FloatArray) -> FloatArray:
        _, rot_t, pad_t = hm.digit_forward("thumb", x[:, :n_thumb])
        _, rot_f, pad_f = hm.digit_forward(finger, x[:, n_thumb:])
        gap = (pad_t - pad_f) * 100
        # pad normals (palmar = -z of the distal segment) should be opposite
        facing = -(rot_t[:, 2, :, 2] + rot_f[:, 2, :, 2]) * 0.1
        coupling = 0.3 * (x[:, dip : dip + 1] - 0.67 * x[:, pip : pip + 1])
        return np.concatenate([gap, facing, reg * (x - nominal), coupling], axis=1)

    q[cols] = _solve(residual, nominal, hm.JOINT_LIMITS[cols, 0], hm.JOINT_LIMITS[cols, 1])
    return q


# --------------------------------------------------------------------------- the script


@dataclass(frozen=True)
class Segment:
    """Move to ``target`` (joint angles) and ``orientation`` over ``duration`` seconds."""

    duration: float
    target: FloatArray
    orientation: int
    label: str
    phase: str


def _rot_lab(roll_deg: float, pitch_deg: float) -> FloatArray:
    return (
        hm.rot("y", np.array([np.deg2rad(pitch_deg)]))[0]
        @ hm.rot("x", np.array([np.deg2rad(roll_deg)]))[0]
    )


def motion_segments(
    motion: str, orientation: int, rng: np.random.Generator, variety: float, tempo: float
) -> list[Segment]:
    """The segments of one motion, starting and ending at rest."""
    rest = rest_pose()

    def jitter(q: FloatArray) -> FloatArray:
        # repetition-to-repetition variety of a person's key poses
        noise = rng.normal(0.0, variety, size=q.shape)
        noise[hm.N_HAND_JOINTS :] = 0.0
        return hm.clip_to_limits(q + noise)

    def seg(duration: float, q: FloatArray, label: str, phase: str) -> Segment:
        return Segment(duration / tempo, q, orientation, label, phase)

    if motion == "idle":
        return [seg(0.6, rest, "idle", "rest")]
    if motion.startswith("tap-"):
        digit = motion[4:]
        down = jitter(tap_pose(digit))
        return [
            seg(0.15, rest, motion, "rest"),
            seg(0.22, down, motion, "down"),
            seg(0.22, rest, motion, "up"),
            seg(0.22, jitter(tap_pose(digit)), motion, "down"),
            seg(0.22, rest, motion, "up"),
        ]
    if motion == "power":
        c = DEFAULT_CYLINDER
        if variety > 0:
            # each grasp meets the cylinder a little differently (rounded so that the IK cache
            # hits for repeated seeds)
            dc = np.round(rng.normal(0.0, 0.003, 3) * [1, 1, 0.5], 4)
            tilt = round(float(rng.normal(0.0, 0.08)), 3)
            c = Cylinder(
                centre=tuple(np.add(c.centre, dc).tolist()),
                axis=(c.axis[0] + tilt, c.axis[1], c.axis[2]),
            )
        grasp = power_pose(c)
        return [
            seg(0.35, jitter(open_pose()), "power", "preshape"),
            seg(0.45, grasp, "power", "close"),
            seg(0.30, grasp, "power", "hold"),
            seg(0.40, jitter(open_pose()), "power", "open"),
            seg(0.30, rest, "power", "rest"),
        ]
    if motion.startswith("precision-"):
        finger = motion[len("precision-") :]
        aperture = 0.6 if variety == 0 else round(float(0.6 + rng.normal(0.0, 0.05)), 2)
        pinch = precision_pose(finger, aperture)
        return [
            seg(0.50, pinch, motion, "approach"),
            seg(0.25, pinch, motion, "hold"),
            seg(0.45, rest, motion, "release"),
        ]
    raise ValueError(f"unknown motion {motion!r} (known: {', '.join(MOTIONS)})")


PRESETS: dict[str, dict[str, Any]] = {
    "rss2007": dict(
        motions=[
            "idle",
            *(f"tap-{d}" for d in hm.DIGITS),
            "power",
            "power",
            "precision-index",
            "precision-middle",
            "precision-ring",
            "idle",
        ],
        orientations=1,
        rate_hz=120.0,
        keep_every=3,
        max_missing=1,
        dropout_rate_hz=0.01,
        mean_gap_s=0.15,
        variety_rad=0.02,
    ),
    "jenkins2008": dict(
        motions=[
            "idle",
            *(f"tap-{d}" for d in hm.DIGITS),
            *(
                ["power", "precision-index", "precision-middle", "power", "precision-ring", "idle"]
                * 3
            ),
        ],
        orientations=3,
        rate_hz=100.0,
        keep_every=1,
        max_missing=8,
        dropout_rate_hz=0.1,
        mean_gap_s=0.25,
        variety_rad=0.05,
    ),
}


def generate(
    motions: list[str],
    *,
    rng: np.random.Generator,
    orientations: int = 1,
    rate_hz: float = 120.0,
    keep_every: int = 1,
    noise_m: float = 0.0005,
    max_missing: int = 1,
    dropout_rate_hz: float = 0.15,
    mean_gap_s: float = 0.15,
    variety_rad: float = 0.02,
    tempo: float = 1.0,
    sway_rad: float = 0.01,
) -> MarkerData:
    """Play a motion script on the hand model and 'capture' its 25 markers.

    Returns :class:`MarkerData` (metres, NaN where dropped out) with the ground truth in
    ``frame_arrays``.
    """
    from scipy.spatial.transform import Rotation

    # motion i is performed at orientation (i * n // len) so that each orientation gets a
    # contiguous block of the script, as a performer would turn the hand between blocks
    segments: list[Segment] = []
    for i, motion in enumerate(motions):
        o = (i * orientations) // max(len(motions), 1)
        segments.extend(motion_segments(motion, o, rng, variety_rad, tempo))

    dt = 1.0 / rate_hz
    total = sum(s.duration for s in segments)
    n = int(np.floor(total * rate_hz)) + 1
    t = np.arange(n, dtype=np.float64) * dt
    q = np.zeros((n, len(hm.JOINT_NAMES)))
    rots = np.zeros((n, 3, 3))
    labels = np.empty(n, dtype=object)
    phase = np.empty(n, dtype=object)
    lab_rots = [_rot_lab(*ORIENTATIONS[k % len(ORIENTATIONS)]) for k in range(orientations)]

    prev_q, prev_o = rest_pose(), 0
    start = 0.0
    for s in segments:
        end = start + s.duration
        idx = np.flatnonzero((t >= start - 1e-12) & (t < end - 1e-12))
        if s is segments[-1]:
            idx = np.flatnonzero(t >= start - 1e-12)
        tau = (t[idx] - start) / s.duration
        sv = min_jerk(np.asarray(tau, dtype=np.float64))[:, None]
        q[idx] = prev_q + sv * (s.target - prev_q)
        r0, r1 = lab_rots[prev_o], lab_rots[s.orientation]
        rel = Rotation.from_matrix(r0.T @ r1).as_rotvec()
        rots[idx] = r0 @ Rotation.from_rotvec(sv * rel).as_matrix()
        labels[idx] = s.label
        phase[idx] = s.phase
        prev_q, prev_o, start = s.target, s.orientation, end

    # physiological variability on top of the script: slow, smooth sway of every hand joint
    # and the wrist (sums of sines with random phases, 0.3-1.5 Hz)
    j = len(hm.JOINT_NAMES)
    freqs = rng.uniform(0.3, 1.5, size=(3, j))
    phases = rng.uniform(0, 2 * np.pi, size=(3, j))
    sway = np.sin(2 * np.pi * freqs[None] * t[:, None, None] + phases[None]).sum(axis=1) / 3
    q = hm.clip_to_limits(q + sway_rad * sway)

    pos = np.broadcast_to(FOREARM_POSITION, (n, 3))
    true = hm.markers_world(q, rots, pos)
    fk = hm.forward(q)
    tips_hand = fk.joints[:, :, 3]
    r_hand = rots @ hm.wrist_rotation(q)
    tips_lab = np.einsum("nij,nmj->nmi", r_hand, tips_hand) + pos[:, None, :]

    measured = true + rng.normal(0.0, noise_m, size=true.shape)
    missing = _dropout(q, r_hand, rng, rate_hz, max_missing, dropout_rate_hz, mean_gap_s)
    measured[missing] = np.nan

    data = MarkerData(
        times=t,
        positions=measured,
        names=hm.SEED_MARKERS,
        rate_hz=rate_hz,
        source="synthetic-hand",
        labels=labels.astype(str),
        frame_arrays={
            "joint_angles": q,
            "fingertips_hand": tips_hand,
            "fingertips_lab": tips_lab,
            "markers_true": true,
            "phase": phase.astype(str),
        },
        meta={"joint_names": hm.JOINT_NAMES, "cylinder_diameter_m": CYLINDER_DIAMETER_M},
    )
    if keep_every > 1:
        data = data.take(np.arange(0, n, keep_every))
        object.__setattr__(data, "rate_hz", rate_hz / keep_every)
    return data


GLOVE_OBJECTS = ("power", "precision-index", "precision-middle", "tap-index", "tap-thumb")
"""The five "objects" of :func:`glove_trials`: one grasp or motion of the model per object."""


def glove_trials(
    rng: np.random.Generator,
    *,
    people: int = 7,
    objects: tuple[str, ...] = GLOVE_OBJECTS,
    trials: int = 3,
    rate_hz: float = 50.0,
    person_sd_rad: float = 0.05,
    resolution_rad: float = float(np.radians(0.5)),
    repeat_p: float = 0.2,
) -> MarkerData:
    """A data-glove study: joint angles of several people grasping several objects, trials
    recorded one after another, each trial's clock starting at 0.

    Each trial plays the object's motion on the hand model (``generate``, no markers kept) at a
    random tempo (0.8-1.25); a person is the model with a per-person offset of every hand joint
    (``person_sd_rad``: calibration and anatomy); the sensor quantises to ``resolution_rad``
    (a glove's encoder step) and repeats its previous row with probability ``repeat_p`` (a
    sensor slower than the stream), so the data has the exact duplicate frames of a real glove.
    Returns MarkerData without markers: ``joint_angles`` (N, 24) with ``joint_names``, labels
    = the object, one segment per trial, ``meta["segment_info"]`` = person, object, trial.
    """
    parts: list[MarkerData] = []
    info: dict[int, dict[str, Any]] = {}
    for person in range(people):
        offset = rng.normal(0.0, person_sd_rad, len(hm.JOINT_NAMES))
        offset[hm.N_HAND_JOINTS :] = 0.0
        for obj in objects:
            for trial in range(trials):
                tempo = float(rng.uniform(0.8, 1.25))
                d = generate(
                    [obj],
                    rng=rng,
                    rate_hz=rate_hz,
                    dropout_rate_hz=0.0,
                    variety_rad=0.0,
                    tempo=tempo,
                    noise_m=0.0,
                )
                q = hm.clip_to_limits(d.frame_arrays["joint_angles"] + offset)
                q = np.round(q / resolution_rad) * resolution_rad
                hold = rng.random(len(q)) < repeat_p
                hold[0] = False
                src = np.maximum.accumulate(np.where(hold, 0, np.arange(len(q))))
                seg = len(parts)
                info[seg] = {"person": f"p{person + 1}", "object": obj, "trial": trial + 1}
                parts.append(
                    MarkerData(
                        times=np.arange(len(q)) / rate_hz,
                        positions=np.zeros((len(q), 0, 3)),
                        names=(),
                        rate_hz=rate_hz,
                        source="glove-trials",
                        labels=np.full(len(q), obj),
                        frame_arrays={"joint_angles": q[src]},
                        meta={"joint_names": tuple(hm.JOINT_NAMES)},
                        segments=np.full(len(q), seg, np.int64),
                    )
                )
    out = concat(parts)
    return replace(out, meta={**out.meta, "segment_info": info})


def _dropout(
    q: FloatArray,
    r_hand: FloatArray,
    rng: np.random.Generator,
    rate_hz: float,
    max_missing: int,
    dropout_rate_hz: float,
    mean_gap_s: float,
) -> NDArray[np.bool_]:
    """Occlusion: (N, 25) True where a marker is missing."""
    n = q.shape[0]
    m = len(hm.SEED_MARKERS)
    # how exposed each marker is: tips and distal joints hide most, the hand/forearm least
    base = np.array([1.0, 1.5, 2.0, 3.0] * 5 + [0.3] * 2 + [0.3] * 3)
    flex = np.zeros((n, m))
    for d, name in enumerate(hm.DIGITS):
        sl = hm.digit_slice(name)
        lim = hm.JOINT_LIMITS[sl, 1]
        frac = np.clip(np.abs(q[:, sl]).sum(axis=1) / np.abs(lim).sum(), 0, 1)
        flex[:, 4 * d : 4 * d + 4] = frac[:, None]
    # cameras look down from above: markers on the back of a hand turned palm-up face away
    # from them, so occlusions come in bursts when the hand turns
    away = np.clip(-r_hand[:, 2, 2], 0.0, 1.0)[:, None]
    hazard = dropout_rate_hz / rate_hz * base[None, :] * (1.0 + 3.0 * flex) * (1.0 + 4.0 * away)
    p_end = 1.0 / max(mean_gap_s * rate_hz, 1.0)
    missing = np.zeros((n, m), bool)
    remaining = np.zeros(m, int)
    u_start = rng.random((n, m))
    lengths = rng.geometric(p_end, size=(n, m))
    order = rng.permuted(np.tile(np.arange(m), (n, 1)), axis=1)
    for i in range(n):
        active = remaining > 0
        budget = max_missing - int(active.sum())
        if budget > 0:
            for k in order[i]:
                if budget == 0:
                    break
                if not active[k] and u_start[i, k] < hazard[i, k]:
                    remaining[k] = lengths[i, k]
                    budget -= 1
        missing[i] = remaining > 0
        remaining = np.maximum(remaining - 1, 0)
    return missing


class SyntheticHand(Dataset["SyntheticHand.Config"]):
    """Seeded synthetic hand motion capture (25 markers), with ground truth.

    The default gives seed 000's training set: the ``rss2007`` script as the 12-D fingertip
    feature (thumb, index, middle, ring tips in the hand frame), mask and motion labels.
    """

    class Config(MocapOptions):
        type: Literal["synthetic-hand"] = "synthetic-hand"
        preset: Literal["rss2007", "jenkins2008"] = Field(
            default="rss2007",
            description="Seed data set to imitate: 'rss2007' (seed 000, ~500 frames, at most "
            "one marker missing) or 'jenkins2008' (seed 001, ~3000 frames, up to 8 missing).",
        )
        motions: list[str] | None = Field(
            default=None,
            description="Motion script overriding the preset's: idle, tap-<digit>, power, "
            "precision-<finger>.",
        )
        orientations: int | None = Field(
            default=None,
            ge=1,
            le=len(ORIENTATIONS),
            description="Number of forearm orientations the script cycles through.",
        )
        rate_hz: float | None = Field(
            default=None, ge=30, le=1000, description="Capture rate (Hz); preset: 120."
        )
        keep_every: int | None = Field(
            default=None,
            ge=1,
            le=100,
            description="Keep every k-th captured frame (the seed selected ~500 frames).",
        )
        noise_mm: float = Field(
            default=0.5, ge=0, le=20, description="Measurement noise std per axis (mm)."
        )
        max_missing: int | None = Field(
            default=None, ge=0, le=25, description="Most markers missing at once; preset's."
        )
        dropout_rate_hz: float | None = Field(
            default=None,
            ge=0,
            le=100,
            description="Occlusion onsets per marker per second at rest (grows with flexion).",
        )
        mean_gap_s: float | None = Field(
            default=None, gt=0, le=10, description="Mean length of an occlusion (s)."
        )
        variety_rad: float | None = Field(
            default=None, ge=0, le=0.5, description="Std of key-pose variation between repeats."
        )
        tempo: float = Field(
            default=1.0, gt=0.1, le=10, description="Speed factor of the whole script."
        )
        sway_rad: float = Field(
            default=0.01, ge=0, le=0.2, description="Amplitude of slow joint sway (rad)."
        )
        label_phases: bool = Field(
            default=False,
            description="Labels 'motion/phase' (e.g. 'power/close') instead of the motion "
            "alone; the phase is always in meta['phase'].",
        )

        @field_validator("motions")
        @classmethod
        def _known(cls, value: list[str] | None) -> list[str] | None:
            if value is not None:
                if not value:
                    raise ValueError("motions must not be empty")
                bad = [m for m in value if m not in MOTIONS]
                if bad:
                    raise ValueError(
                        f"unknown motion(s) {', '.join(bad)} (known: {', '.join(MOTIONS)})"
                    )
            return value

    def settings(self) -> dict[str, Any]:
        """The generator's arguments: the preset overlaid with the config's explicit values."""
        c = self.config
        out = dict(PRESETS[c.preset])
        for key in (
            "motions",
            "orientations",
            "rate_hz",
            "keep_every",
            "max_missing",
            "dropout_rate_hz",
            "mean_gap_s",
            "variety_rad",
        ):
            value = getattr(c, key)
            if value is not None:
                out[key] = value
        out["noise_m"] = c.noise_mm / 1000.0
        out["tempo"] = c.tempo
        out["sway_rad"] = c.sway_rad
        return out

    def _seed(self) -> int:
        # one draw from the run's generator, kept: load() twice gives the same data
        if "_data_seed" not in self.__dict__:
            self.__dict__["_data_seed"] = int(self.rng.integers(2**63 - 1))
        return int(self.__dict__["_data_seed"])

    def markers(self) -> MarkerData:
        """The raw synthetic capture (before the dropout policy and the feature)."""
        return generate(rng=np.random.default_rng(self._seed()), **self.settings())

    def load(self) -> PoseSequence:
        from sparsectl.plugins.datasets.rr_log import log_markers

        raw = self.markers()
        log_markers(self.recorder, raw)
        if self.config.label_phases:
            assert raw.labels is not None
            phase = raw.frame_arrays["phase"]
            combined = np.char.add(np.char.add(raw.labels.astype(str), "/"), phase.astype(str))
            raw = replace(raw, labels=combined)
        seq = to_sequence(raw, self.config)
        self._last = {"frames": len(seq), "valid_fraction": float(np.mean(np.asarray(seq.mask)))}
        self.recorder.text(
            "log",
            f"synthetic-hand {self.config.preset}: {len(seq)} frames x {seq.poses.shape[1]} "
            f"({seq.meta['feature']}), {100 * self._last['valid_fraction']:.1f} % valid",
        )
        return seq

    def metrics(self) -> dict[str, Any]:
        return dict(self.__dict__.get("_last", {}))
