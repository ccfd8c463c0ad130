"""Hand calibration from markers: known answers on the synthetic hand model, the real recording."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from sparsectl.plugins.datasets import hand_model as hm
from sparsectl.plugins.grasp.subspace.calibration import fit_hand, recorded_hand_points
from sparsectl.plugins.grasp.subspace.retarget import HandRetargeter
from sparsectl.plugins.robots.dlr_hit_hand import FingertipIK
from sparsectl.types import PoseSequence

DIGITS = ("thumb", "index", "middle", "ring")
RECORDING = (
    Path(__file__).resolve().parents[4] / "shared/data/hand_mocap_pillow_grasp/recording.tsv"
)


def _rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    r = [
        hm.rot(a, np.array([math.radians(v)]))[0] for a, v in zip("xyz", (rx, ry, rz), strict=True)
    ]
    return r[2] @ r[1] @ r[0]


def _synthetic_hand(rng, n=1500, scale=1.0, noise=0.0):
    """Tip and proximal-phalanx markers (N, 4, 3) of the hand model in the model frame.

    Fingers flex at all three joints with some abduction; 5 % of the frames are the open hand
    (all joints 0). The proximal-phalanx marker is rigid on the segment (half-way along it, on
    its back), as the pillow21 map's ``middle`` marker is.
    """
    q = np.zeros((n, len(hm.JOINT_NAMES)))
    for f in ("index", "middle", "ring", "little"):
        sl = hm.digit_slice(f)
        q[:, sl.start] = rng.uniform(-0.15, 0.15, n)  # abduction
        q[:, sl.start + 1] = rng.uniform(0.0, 1.3, n)  # MCP
        pip = rng.uniform(0.0, 1.2, n)
        q[:, sl.start + 2] = pip
        q[:, sl.start + 3] = 0.6 * pip
    sl = hm.digit_slice("thumb")
    q[:, sl] = rng.uniform(-0.2, 0.6, (n, sl.stop - sl.start))
    q[rng.random(n) < 0.05] = 0.0
    pts = hm.forward(q)
    tips = np.empty((n, 4, 3))
    mids = np.empty((n, 4, 3))
    for k, d in enumerate(DIGITS):
        tips[:, k] = pts.markers[:, hm.SEED_MARKERS.index(hm.DIGIT_MARKERS[d][3])]
        digit = hm.HAND_DIGITS[d]
        origins, rots, _ = hm.digit_forward(d, q[:, hm.digit_slice(d)])
        local = np.array([0.5 * digit.lengths[0], 0.0, digit.thickness / 2 + hm.MARKER_RADIUS])
        mids[:, k] = origins[:, 0] + rots[:, 0] @ local
    tips, mids = scale * tips, scale * mids
    if noise:
        tips = tips + rng.normal(0, noise, tips.shape)
        mids = mids + rng.normal(0, noise, mids.shape)
    return tips, mids


def _expected_axes():
    """The calibrated frame of the model, worked out by hand: y the fingers' flexion axis
    (their splays are +4, 0, -4 deg, so the mean is the model's y), x the open finger's
    knuckle-to-tip-marker direction, raised above the model's x by the nail marker's height."""
    rise = []
    for d in ("index", "middle", "ring"):
        digit = hm.HAND_DIGITS[d]
        length = digit.lengths[0] + digit.lengths[1] + 0.7 * digit.lengths[2]
        rise.append(math.atan2(digit.thickness / 2 + hm.MARKER_RADIUS, length))
    a = float(np.mean(rise))
    return np.array([math.cos(a), 0.0, math.sin(a)]), np.array([0.0, 1.0, 0.0])


def _angle(u, v):
    return math.degrees(
        math.acos(min(1.0, abs(float(u @ v)) / np.linalg.norm(u) / np.linalg.norm(v)))
    )


@pytest.mark.parametrize("scale", [1.0, 1.2])
def test_a_moved_synthetic_hand_is_recovered(scale):
    rng = np.random.default_rng(3)
    tips, mids = _synthetic_hand(rng, scale=scale)
    # the data's frame: turned 25 deg about x (as the pillow recording's), 10 about z, offset
    R0 = _rotation(25.0, -5.0, 10.0)
    offset = np.array([0.02, -0.015, 0.03])
    to_data = lambda p: (p - offset) @ R0  # noqa: E731 - p_data = R0^T (p - offset)
    cal = fit_hand(to_data(tips), to_data(mids))

    x, y = _expected_axes()
    assert _angle(cal.rotation[:, 0], R0.T @ x) < 0.5
    assert _angle(cal.rotation[:, 1], R0.T @ y) < 0.5
    assert cal.rotation[:, 1] @ (R0.T @ y) > 0  # radial, not ulnar
    np.testing.assert_allclose(cal.rotation.T @ cal.rotation, np.eye(3), atol=1e-12)

    base = scale * np.array([hm.HAND_DIGITS[d].base for d in DIGITS])
    # finger knuckles from the markers (sub-millimetre), the thumb's from the scaled model
    np.testing.assert_allclose(cal.knuckles[1:], to_data(base[1:]), atol=5e-4)
    np.testing.assert_allclose(cal.knuckles[0], to_data(base[0]), atol=1.5e-3)
    # the nail marker is farthest from the knuckle with the finger slightly bent (its dorsal
    # offset then tilts distally): the longest reach is up to 3 % beyond the straight finger's
    assert cal.scale == pytest.approx(scale, rel=0.03)
    true_reach = np.percentile(np.linalg.norm(tips - base, axis=2), 99, axis=0)
    np.testing.assert_allclose(cal.lengths[1:], true_reach[1:], atol=5e-4)
    for k, d in enumerate(("index", "middle", "ring"), start=1):
        digit = hm.HAND_DIGITS[d]
        straight = math.hypot(
            digit.lengths[0] + digit.lengths[1] + 0.7 * digit.lengths[2],
            digit.thickness / 2 + hm.MARKER_RADIUS,
        )
        assert scale * straight <= cal.lengths[k] + 1e-4 <= 1.03 * scale * straight
        radius = math.hypot(0.5 * digit.lengths[0], digit.thickness / 2 + hm.MARKER_RADIUS)
        assert cal.marker_radius[k] == pytest.approx(scale * radius, abs=2e-4)
    assert cal.frame_angle_deg() > 20  # it did turn the data's frame


def test_marker_noise_costs_little():
    rng = np.random.default_rng(4)
    tips, mids = _synthetic_hand(rng, noise=0.0005)  # Vicon-like 0.5 mm per axis
    cal = fit_hand(tips, mids)
    base = np.array([hm.HAND_DIGITS[d].base for d in DIGITS])
    assert np.linalg.norm(cal.knuckles[1:] - base[1:], axis=1).max() < 3e-3
    x, y = _expected_axes()
    assert _angle(cal.rotation[:, 0], x) < 2 and _angle(cal.rotation[:, 1], y) < 2


def test_a_finger_that_does_not_flex_cannot_be_fitted():
    rng = np.random.default_rng(5)
    tips, mids = _synthetic_hand(rng)
    still = tips[:1, 2] + rng.normal(0, 1e-4, tips[:, 2].shape)  # the middle finger held still
    tips[:, 2] = still
    mids[:, 2] = mids[:1, 2] + rng.normal(0, 1e-4, mids[:, 2].shape)
    with pytest.raises(ValueError, match="middle flexes only"):
        fit_hand(tips, mids)


def test_a_marker_not_on_the_proximal_phalanx_is_refused():
    rng = np.random.default_rng(6)
    tips, mids = _synthetic_hand(rng)
    mids[:, 1] = tips[:, 1]  # a map whose index 'middle' is its tip: its distance curls in
    with pytest.raises(ValueError, match="index's proximal-phalanx marker"):
        fit_hand(tips, mids)


def test_recorded_points_are_brought_into_the_feature_frame():
    rng = np.random.default_rng(7)
    tips, mids = _synthetic_hand(rng, n=60)
    names = ("thumb_middle", "thumb_tip", "index_middle", "index_tip", "middle_middle")
    names += ("middle_tip", "ring_middle", "ring_tip")
    local = np.stack([mids[:, 0], tips[:, 0], mids[:, 1], tips[:, 1]], axis=1)
    local = np.concatenate(
        [local, np.stack([mids[:, 2], tips[:, 2], mids[:, 3], tips[:, 3]], 1)], 1
    )
    # every frame its own rigid motion into the lab
    R = np.stack([_rotation(*rng.uniform(-180, 180, 3)) for _ in range(60)])
    o = rng.normal(0, 0.5, (60, 3))
    lab = np.einsum("nij,nmj->nmi", R, local) + o[:, None]
    lab[5, 3] = np.nan  # an unseen tip
    seq = PoseSequence(
        poses=np.where(
            np.isnan(lab[:, [3]]).any(axis=(1, 2))[:, None], np.nan, tips.reshape(60, 12)
        ),
        times=np.arange(60) / 100.0,
        meta={
            "markers": lab,
            "marker_names": names,
            "marker_map": "pillow21",
            "feature": "fingertips",
        },
    )
    t, m = recorded_hand_points(seq)
    ok = np.ones(60, bool)
    ok[5] = False
    np.testing.assert_allclose(m[ok], mids[ok], atol=1e-9)
    assert np.isnan(m[5]).all()
    seq.meta["marker_map"] = "custom"
    with pytest.raises(ValueError, match="built-in marker maps"):
        recorded_hand_points(seq)


def test_length_reach_curls_the_robot_in_proportion():
    """With fitted lengths the robot's middle joint is linear in the human reach fraction: no
    infinite slope at a straight finger (the inverse of a reach is one there)."""
    ik = FingertipIK(1.5)
    rt = HandRetargeter(ik)
    kn = np.array([[0.0, 0.03, 0.0], [0.08, 0.02, 0.0], [0.08, 0.0, 0.0], [0.08, -0.02, 0.0]])
    lengths = np.array([0.1, 0.09, 0.1, 0.095])
    rt.calibrate(np.zeros((5, 12)), kn, lengths=lengths)
    fractions = np.linspace(0.45, 1.0, 12)
    mids = []
    for s in fractions:
        pose = kn.copy()
        pose[2] += lengths[2] * s * np.array([math.cos(0.6), 0.0, -math.sin(0.6)])
        q, _ = rt.solve(rt.targets(pose.ravel()))
        mids.append(q[9])  # middle_mid
    mids = np.array(mids)
    top = math.acos(ik._c_min)
    lo = ik.l1 + ik.l2 + ik.l3
    straight = float(rt._reach_at(np.array([0.0]))[0])
    assert straight == pytest.approx(lo)
    rmin = float(rt._reach_at(np.array([top]))[0])
    want = (1 - np.clip((fractions - rmin / (0.995 * lo)) / (1 - rmin / (0.995 * lo)), 0, 1)) * top
    # within the cap at a straight finger (0.995 of the length), the curl is the linear one
    inside = want > 0.15
    np.testing.assert_allclose(mids[inside], want[inside], atol=2e-3)
    assert np.all(np.diff(mids) <= 1e-9)


@pytest.mark.skipif(not RECORDING.exists(), reason="the shared pillow recording is not here")
def test_the_pillow_recording_calibrates():
    from sparsectl import build

    seq = build(
        "datasets",
        {
            "type": "qualisys-tsv",
            "path": str(RECORDING),
            "marker_map": "pillow21",
            "feature": "fingertips",
            "dropout": "interpolate",
            "max_gap": 20,
            "resample_hz": 20,
        },
        rng=np.random.default_rng(0),
    ).load()
    tips, mids = recorded_hand_points(seq)
    cal = fit_hand(tips[seq.mask], mids[seq.mask])
    # its frame markers sit about 25 deg off the fingers (issue 22's analysis)
    assert 15 < cal.frame_angle_deg() < 35
    assert np.nanmax(cal.residual) < 1.5e-3
    assert np.all((cal.lengths > 0.07) & (cal.lengths < 0.13))
    assert 0.9 < cal.scale < 1.4
    assert np.all(cal.flexion_range_deg[1:] > 40)
    # in the calibrated frame the knuckles lie across the hand, index radial of ring
    kc = cal.knuckles_calibrated()
    assert kc[1, 1] > kc[2, 1] > kc[3, 1]
    assert np.ptp(kc[1:, 0]) < 0.015


def test_which_data_get_a_fitted_hand():
    """auto fits recorded markers only; the model's own data, an override and 'model' do not;
    'fit' on data without markers is an error."""
    from sparsectl import build
    from sparsectl.plugins.grasp.subspace.fingers import recorded_hand
    from sparsectl.plugins.grasp.subspace.planner import SubspacePlanner

    synthetic = build("datasets", {"type": "synthetic-hand"}, rng=np.random.default_rng(0)).load()
    assert recorded_hand(SubspacePlanner.Config(), synthetic) == (None, None)
    with pytest.raises(ValueError, match="fingertip features with the recording's markers"):
        recorded_hand(
            SubspacePlanner.Config(human_hand="fit"),
            synthetic.__class__(poses=synthetic.poses, times=synthetic.times, mask=synthetic.mask),
        )
    if not RECORDING.exists():
        pytest.skip("the shared pillow recording is not here")
    from sparsectl import config

    run = config.load(Path(__file__).resolve().parents[3] / "configs/dlr_hand_real_mocap.yaml")
    assert run.grasp.human_knuckles is None  # the shipped config calibrates from the data
    data = build(
        "datasets",
        run.dataset.model_copy(update={"path": str(RECORDING)}),
        rng=np.random.default_rng(0),
    ).load()
    hand, why_not = recorded_hand(run.grasp, data)
    assert hand is not None and why_not is None
    knuckles = [
        (0.03, 0.06, -0.03),
        (0.066, 0.081, -0.005),
        (0.084, 0.048, -0.01),
        (0.086, 0.022, -0.015),
    ]
    given = run.grasp.model_copy(update={"human_knuckles": knuckles})
    assert recorded_hand(given, data) == (None, None)
    assert recorded_hand(run.grasp.model_copy(update={"human_hand": "model"}), data) == (None, None)
    # a recording the fit cannot take: 'auto' runs on the model's hand and says why, 'fit' fails
    other = dataclasses.replace(data, meta={**data.meta, "marker_map": "acme-glove"})
    hand, why_not = recorded_hand(run.grasp, other)
    assert hand is None and why_not is not None and "built-in marker maps" in why_not
    with pytest.raises(ValueError, match="built-in marker maps"):
        recorded_hand(run.grasp.model_copy(update={"human_hand": "fit"}), other)
