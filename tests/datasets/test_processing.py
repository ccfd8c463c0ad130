"""Dropout policies, resampling, time ranges, labels, and the features against known answers."""

from __future__ import annotations

import numpy as np
import pytest

from sparsectl.errors import UserError
from sparsectl.plugins.datasets import features as feat
from sparsectl.plugins.datasets import processing as proc
from sparsectl.plugins.datasets.markers import MarkerData, builtin_map
from sparsectl.plugins.datasets.synthetic import SyntheticHand


def _line_data(n: int = 50, rate: float = 100.0, m: int = 2) -> MarkerData:
    """Markers moving on straight lines (so linear interpolation/resampling is exact)."""
    t = np.arange(n) / rate
    pos = np.zeros((n, m, 3))
    for k in range(m):
        pos[:, k] = np.stack([t + k, 2 * t, -t + 0.5 * k], axis=1)
    return MarkerData(
        times=t, positions=pos, names=tuple(f"m{k}" for k in range(m)), rate_hz=rate, source="lines"
    )


def test_gaps_and_longest_gap() -> None:
    valid = np.array([1, 0, 0, 1, 1, 0, 1, 0, 0, 0], bool)
    assert proc.gaps(valid) == [(1, 3), (5, 6), (7, 10)]
    assert proc.longest_gap(valid) == 3
    assert proc.longest_gap(np.ones(5, bool)) == 0


def test_interpolate_bridges_short_interior_gaps_only() -> None:
    data = _line_data()
    pos = data.positions.copy()
    truth = pos.copy()
    pos[10:13, 0] = np.nan  # 3 frames: bridged
    pos[20:40, 0] = np.nan  # 20 frames: too long
    pos[0:2, 1] = np.nan  # at the start: nothing to interpolate from
    d = MarkerData(times=data.times, positions=pos, names=data.names, rate_hz=100.0)
    out = proc.interpolate_gaps(d, max_gap=5)
    np.testing.assert_allclose(out.positions[10:13, 0], truth[10:13, 0], atol=1e-12)
    assert np.isnan(out.positions[20:40, 0]).all()
    assert np.isnan(out.positions[0:2, 1]).all()
    assert out.meta["interpolated_samples"] == 3


def test_fill_default_uses_the_marker_mean() -> None:
    data = _line_data()
    pos = data.positions.copy()
    pos[5:8, 1] = np.nan
    d = MarkerData(times=data.times, positions=pos, names=data.names, rate_hz=100.0)
    out = proc.fill_default(d, "mean")
    mean = np.nanmean(pos[:, 1], axis=0)
    np.testing.assert_allclose(out.positions[5:8, 1], np.tile(mean, (3, 1)))
    assert out.valid.all()
    assert np.all(proc.fill_default(d, "origin").positions[5:8, 1] == 0)


def test_resample_linear_is_exact_and_propagates_missing() -> None:
    data = _line_data(n=101, rate=100.0)
    pos = data.positions.copy()
    pos[50, 0] = np.nan
    pos[53, 0] = np.nan
    d = MarkerData(
        times=data.times,
        positions=pos,
        names=data.names,
        rate_hz=100.0,
        labels=np.where(data.times < 0.5, "a", "b"),
    )
    out = proc.resample(d, 40.0)
    assert out.rate_hz == 40.0
    np.testing.assert_allclose(np.diff(out.times), 0.025)
    assert out.n_frames == 41  # 0 .. 1.0 s inclusive
    expected = np.stack([out.times, 2 * out.times, -out.times], axis=1)
    ok = out.valid[:, 0]
    np.testing.assert_allclose(out.positions[ok, 0], expected[ok], atol=1e-12)
    # 0.5 s sits exactly on a missing sample, 0.525 s between 0.52 and the missing 0.53;
    # 0.475 s lies between seen samples 0.47 and 0.48 and stays
    missing_t = out.times[~ok]
    np.testing.assert_allclose(missing_t, [0.5, 0.525])
    assert out.labels[out.times < 0.5 - 1e-9].tolist() == ["a"] * 20
    # the last sample sits exactly on the last original one, whose neighbour is missing
    pos[99, 1] = np.nan
    d2 = MarkerData(times=data.times, positions=pos, names=data.names, rate_hz=100.0)
    last = proc.resample(d2, 40.0)
    assert last.valid[-1, 1]  # 1.0 s: on sample 100, between the missing 0.99 and itself
    np.testing.assert_allclose(last.positions[-1, 1], pos[100, 1])
    assert set(out.labels[out.times >= 0.5].tolist()) == {"b"}


def test_time_ranges_and_labels_from_config() -> None:
    ds = SyntheticHand(
        {
            "preset": "rss2007",
            "feature": "markers",
            "time_ranges": [{"start_s": 1.0, "end_s": 2.0}, {"start_s": 5.0, "end_s": 5.5}],
            "labels": [
                {"start_s": 1.0, "end_s": 1.5, "label": "first"},
                {"start_s": 5.0, "end_s": 6.0, "label": "second"},
            ],
        },
        rng=np.random.default_rng(0),
    )
    seq = ds.load()
    t = seq.times
    assert np.all(((t >= 1.0) & (t < 2.0)) | ((t >= 5.0) & (t < 5.5)))
    assert len(seq) == 40 + 20  # 40 Hz
    assert set(seq.labels[t < 1.5].tolist()) == {"first"}
    assert set(seq.labels[t >= 5.0].tolist()) == {"second"}
    # the rest keeps the generator's own motion labels
    assert "first" not in seq.labels[(t >= 1.5) & (t < 2.0)].tolist()
    with pytest.raises(UserError, match="no frames in time_ranges"):
        SyntheticHand({"time_ranges": [{"start_s": 100, "end_s": 101}]}).load()
    with pytest.raises(ValueError, match="must be after"):
        SyntheticHand({"labels": [{"start_s": 2, "end_s": 1, "label": "x"}]})


@pytest.fixture(scope="module")
def gappy() -> SyntheticHand:
    return SyntheticHand(
        {
            "preset": "jenkins2008",
            "motions": ["idle", "power", "precision-index"],
            "feature": "markers",
        },
        rng=np.random.default_rng(2),
    )


def test_dropout_policies_on_generated_dropout(gappy: SyntheticHand) -> None:
    raw = gappy.markers()
    assert (~raw.valid).any()
    masked = SyntheticHand(
        gappy.config.model_copy(update={"dropout": "mask"}), rng=np.random.default_rng(2)
    ).load()
    # mask: frame valid exactly when all 25 markers were seen
    np.testing.assert_array_equal(masked.mask, raw.valid.all(axis=1))
    dropped = SyntheticHand(
        gappy.config.model_copy(update={"dropout": "drop-frames"}), rng=np.random.default_rng(2)
    ).load()
    assert len(dropped) == int(raw.valid.all(axis=1).sum())
    assert dropped.mask.all()
    np.testing.assert_array_equal(dropped.times, raw.times[raw.valid.all(axis=1)])
    filled = SyntheticHand(
        gappy.config.model_copy(update={"dropout": "fill-default"}), rng=np.random.default_rng(2)
    ).load()
    assert filled.mask.all() and len(filled) == raw.n_frames
    interp = SyntheticHand(
        gappy.config.model_copy(update={"dropout": "interpolate", "max_gap": 1000}),
        rng=np.random.default_rng(2),
    ).load()
    # long max_gap: only gaps touching the ends can stay
    assert interp.mask.mean() > masked.mask.mean()
    # interpolated samples are near the truth (the motion is smooth), less so across long gaps
    truth = raw.frame_arrays["markers_true"].reshape(raw.n_frames, -1)
    holes = np.isnan(masked.poses) & np.isfinite(interp.poses)
    assert holes.any()
    err = np.abs(interp.poses[holes] - truth[holes])
    assert np.median(err) < 0.003 and np.percentile(err, 95) < 0.03, (np.median(err), err.max())


def test_fingertips_are_invariant_to_a_rigid_motion_of_the_lab() -> None:
    data = SyntheticHand({"noise_mm": 0.0}, rng=np.random.default_rng(1)).markers()
    m = builtin_map("seed25")
    tips = {d: m.tip(d) for d in ("thumb", "index", "middle", "ring")}
    a, va, _ = feat.fingertip_features(data.positions, data.names, tips, m.frame)
    from scipy.spatial.transform import Rotation

    r = Rotation.from_euler("xyz", [30, -70, 110], degrees=True).as_matrix()
    moved = data.positions @ r.T + np.array([1.0, -2.0, 0.5])
    b, vb, _ = feat.fingertip_features(moved, data.names, tips, m.frame)
    np.testing.assert_array_equal(va, vb)
    np.testing.assert_allclose(a[va], b[vb], atol=1e-12)


def _moments_brute(pos: np.ndarray, order: int) -> np.ndarray:
    out = np.full((len(pos), order**3), np.nan)
    for i, frame in enumerate(pos):
        seen = frame[~np.isnan(frame).any(axis=1)]
        d = seen - seen.mean(axis=0)
        k = 0
        for p in range(order):
            for q in range(order):
                for r in range(order):
                    out[i, k] = np.mean(d[:, 0] ** p * d[:, 1] ** q * d[:, 2] ** r)
                    k += 1
    return out


def test_central_moments_match_a_brute_force_reference(rng: np.random.Generator) -> None:
    pos = rng.normal(0, 0.05, size=(6, 9, 3)) + np.array([0.3, -0.2, 1.0])
    pos[1, 3] = np.nan
    pos[4, [0, 5, 7]] = np.nan
    raw, valid, names = feat.central_moments(pos, order=5, normalize="none")
    assert raw.shape == (6, 125) and valid.all()
    assert names[:3] == ("mu_0_0_0", "mu_0_0_1", "mu_0_0_2")
    np.testing.assert_allclose(raw, _moments_brute(pos, 5), rtol=1e-10, atol=1e-18)
    # order 0 is 1, order 1 vanishes (centralized)
    assert np.allclose(raw[:, 0], 1.0) and np.allclose(raw[:, [1, 5, 25]], 0.0, atol=1e-15)
    # root normalisation: translation-invariant, and scales like a length
    root, _, _ = feat.central_moments(pos, order=5)
    root2, _, _ = feat.central_moments(3.0 * pos + 7.0, order=5)
    np.testing.assert_allclose(root2[:, 1:], 3.0 * root[:, 1:], rtol=1e-8, atol=1e-12)
    # the seed's setting: 16 -> 4096 dimensions
    full, _, _ = feat.central_moments(pos, order=16)
    assert full.shape == (6, 4096) and np.isfinite(full).all()


def test_central_moments_validity_needs_enough_markers() -> None:
    pos = np.zeros((2, 4, 3))
    pos[:, :, 0] = [0.0, 0.1, 0.2, 0.3]
    pos[0, 1:] = np.nan
    _, valid, _ = feat.central_moments(pos, order=3, min_visible=3)
    assert valid.tolist() == [False, True]


def test_windowed_concatenates_consecutive_frames() -> None:
    x = np.arange(12, dtype=float).reshape(6, 2)
    ok = np.array([1, 1, 1, 0, 1, 1], bool)
    w, wv, names = feat.windowed(x, ok, ("a", "b"), 3)
    assert w.shape == (4, 6)
    np.testing.assert_array_equal(w[1], [2, 3, 4, 5, 6, 7])
    assert wv.tolist() == [True, False, False, False]
    assert names[:3] == ("t0:a", "t0:b", "t1:a")


def test_windowed_feature_of_a_dataset_keeps_times_and_labels() -> None:
    seq = SyntheticHand({"feature": "windowed", "window": 10}, rng=np.random.default_rng(0)).load()
    base = SyntheticHand({}, rng=np.random.default_rng(0)).load()
    assert seq.poses.shape == (len(base) - 9, 120)
    np.testing.assert_array_equal(seq.times, base.times[: len(seq)])
    np.testing.assert_array_equal(seq.labels, base.labels[: len(seq)])
    np.testing.assert_array_equal(seq.poses[5, 12:24], base.poses[6])


def test_joint_angles_feature_of_the_generator() -> None:
    seq = SyntheticHand({"feature": "joint-angles"}, rng=np.random.default_rng(0)).load()
    assert seq.poses.shape[1] == 24 and seq.mask.all()
    assert seq.feature_names[-1] == "wrist_dev"
    with pytest.raises(UserError, match="needs joint angles"):
        proc.compute_feature(_line_data(), None, proc.MocapOptions(type="x"), "joint-angles")


def test_interpolation_error_on_the_real_thumb(shared_data) -> None:
    # hide 10-frame windows where thumb_tip was seen; linear bridging stays within a few mm
    # (measured: 0.6 mm median, 1.7 mm p95; benchmarks/datasets_interpolation.py)
    from dataclasses import replace

    from sparsectl.plugins.datasets import readers

    data = readers.read_qualisys_tsv(shared_data / "hand_mocap_pillow_grasp" / "recording.tsv")
    k = data.index("thumb_tip")
    pos = data.positions.copy()
    starts = [s for s in range(100, 5900, 250) if np.isfinite(pos[s - 1 : s + 11, k]).all()]
    assert len(starts) > 15
    for s in starts:
        pos[s : s + 10, k] = np.nan
    out = proc.interpolate_gaps(replace(data, positions=pos), max_gap=10)
    err = np.concatenate(
        [
            np.linalg.norm(out.positions[s : s + 10, k] - data.positions[s : s + 10, k], axis=1)
            for s in starts
        ]
    )
    assert np.percentile(err, 95) < 0.004
    # the hidden windows are bridged, but the recording's own gaps are all 16-57 frames long:
    # a 10-frame limit bridges none of them
    assert np.array_equal(out.valid[:, k], data.valid[:, k])


def test_fill_default_hand_follows_the_hand() -> None:
    ds = SyntheticHand(
        {
            "preset": "jenkins2008",
            "noise_mm": 0.0,
            "sway_rad": 0.0,
            "motions": ["idle", "power", "idle", "power", "idle", "power"],
        },
        rng=np.random.default_rng(4),
    )
    raw = ds.markers()
    m = builtin_map("seed25")
    data = raw.select_markers(m.required())
    truth = data.frame_arrays["markers_true"]
    order = [raw.names.index(n) for n in data.names]
    truth = truth[:, order]
    by_hand = proc.fill_default(data, "hand", m.frame)
    by_mean = proc.fill_default(data, "mean")
    gone = ~data.valid
    assert gone.sum() > 100
    err_hand = np.linalg.norm(by_hand.positions - truth, axis=2)[gone]
    err_mean = np.linalg.norm(by_mean.positions - truth, axis=2)[gone]
    # most dropouts are fingertips, which also move by flexion: the gain is moderate there
    # (measured 29 vs 40 mm median)
    assert np.median(err_hand) < 0.8 * np.median(err_mean)
    # markers rigid with the palm land exactly where they were, wherever the hand has turned
    from sparsectl.plugins.datasets.markers import hand_frame

    o, r = hand_frame(data.positions, data.names, m.frame)
    frame_seen = np.isfinite(o).all(axis=1) & np.isfinite(r).all(axis=(1, 2))
    for name in ("middle_mcp", "ring_mcp", "thumb_cmc", "hand_ulnar"):
        k = data.names.index(name)
        rows = gone[:, k] & frame_seen
        if rows.any():
            np.testing.assert_allclose(by_hand.positions[rows, k], truth[rows, k], atol=1e-9)
    with pytest.raises(ValueError, match="hand frame"):
        proc.fill_default(data, "hand")


def test_inline_marker_map_from_a_config(shared_data) -> None:
    from sparsectl.plugins.datasets.loaders import QualisysTSVDataset

    inline = {
        "name": "tips-only",
        "digits": {"thumb": {"tip": "thumb_tip"}, "index": {"tip": "index_tip"}},
        "back_of_hand": ["hand_top", "hand_left", "hand_right"],
        "frame": {
            "origin": ["hand_left", "hand_right"],
            "distal": ["hand_top"],
            "radial": ["hand_left"],
        },
    }
    ds = QualisysTSVDataset(
        {
            "path": str(shared_data / "hand_mocap_pillow_grasp" / "recording.tsv"),
            "marker_map": inline,
            "feature": "markers",
        }
    )
    seq = ds.load()
    assert seq.poses.shape == (6000, 15)
    assert seq.feature_names[0] == "thumb_tip.x"
    assert seq.mask.mean() == pytest.approx(1 - 493 / 6000)
    with pytest.raises(ValueError, match="more than once"):
        QualisysTSVDataset({"path": "x.tsv", "marker_map": {**inline, "forearm": ["hand_top"]}})
    with pytest.raises(UserError) as exc:
        QualisysTSVDataset(
            {
                "path": str(shared_data / "hand_mocap_pillow_grasp" / "recording.tsv"),
                "marker_map": inline,
            }
        ).load()
    msg = str(exc.value)
    assert "recording.tsv: marker map 'tips-only' has no tip marker for the middle" in msg


def test_marker_map_from_a_yaml_file(tmp_path, shared_data) -> None:
    from sparsectl.plugins.datasets.loaders import C3DDataset

    good = tmp_path / "lab.yaml"
    good.write_text(
        "name: lab\n"
        "digits:\n  thumb: {tip: thumb_tip, middle: thumb_middle}\n"
        "  index: {tip: index_tip}\n  middle: {tip: middle_tip}\n  ring: {tip: ring_tip}\n"
        "back_of_hand: [hand_top, hand_left, hand_right]\n"
        "frame: {origin: [hand_left, hand_right], distal: [hand_top], radial: [hand_left]}\n"
    )
    path = str(shared_data / "hand_mocap_pillow_grasp" / "recording_pillow_grasp.c3d")
    seq = C3DDataset({"path": path, "marker_map": str(good)}).load()
    assert seq.meta["marker_map"] == "lab" and seq.poses.shape == (6000, 12)
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: lab\ndigits: {}\nframe: {origin: [], distal: [a], radial: [b]}\n")
    with pytest.raises(UserError) as exc:
        C3DDataset({"path": path, "marker_map": str(bad)}).load()
    assert f"{bad}:3 frame.origin" in str(exc.value), exc.value  # the file, line and field
    with pytest.raises(UserError, match="no such marker map file"):
        C3DDataset({"path": path, "marker_map": str(tmp_path / "none.yaml")}).load()


def test_windows_do_not_span_dropped_frames_or_range_gaps() -> None:
    ds = SyntheticHand(
        {
            "feature": "windowed",
            "window": 4,
            "window_of": "joint-angles",
            "time_ranges": [{"start_s": 1.0, "end_s": 2.0}, {"start_s": 3.0, "end_s": 4.0}],
        },
        rng=np.random.default_rng(0),
    )
    seq = ds.load()
    # 40 + 40 frames at 40 Hz -> 77 windows; the 3 that straddle the jump are invalid
    assert len(seq) == 77
    assert (~seq.mask).sum() == 3
    np.testing.assert_array_equal(np.flatnonzero(~seq.mask), [37, 38, 39])


def test_rigid_fit_hand_frame_survives_frame_marker_dropout() -> None:
    from sparsectl.plugins.datasets.markers import hand_frame, rigid_hand_frame

    m = builtin_map("seed25")
    tips = {d: m.tip(d) for d in ("thumb", "index", "middle", "ring")}
    raw = SyntheticHand({"preset": "jenkins2008"}, rng=np.random.default_rng(1)).markers()
    true_pos = raw.frame_arrays["markers_true"]
    truth, _, _ = feat.fingertip_features(true_pos, raw.names, tips, m.frame)
    # noise-free: the fitted frame is the marker-built frame
    o1, r1 = hand_frame(true_pos, raw.names, m.frame)
    o2, r2 = rigid_hand_frame(true_pos, raw.names, m.frame, m.rigid_markers())
    np.testing.assert_allclose(o2, o1, atol=1e-12)
    np.testing.assert_allclose(r2, r1, atol=1e-12)
    # noisy with dropout: more frames usable, and closer to the truth (6 markers average noise)
    plain, vp, _ = feat.fingertip_features(raw.positions, raw.names, tips, m.frame)
    fit, vf, _ = feat.fingertip_features(raw.positions, raw.names, tips, m.frame, m.rigid_markers())
    assert np.all(vf[vp]) and vf.sum() > vp.sum() + 100
    both = vp & vf
    err_plain = np.linalg.norm((plain - truth).reshape(-1, 4, 3), axis=2)[both]
    err_fit = np.linalg.norm((fit - truth).reshape(-1, 4, 3), axis=2)[both]
    assert np.median(err_fit) < np.median(err_plain)
    extra = np.linalg.norm((fit - truth).reshape(-1, 4, 3), axis=2)[vf & ~vp]
    assert np.median(extra) < 0.003
    # through the config
    seq = SyntheticHand(
        {"preset": "jenkins2008", "hand_frame": "rigid-fit"}, rng=np.random.default_rng(1)
    ).load()
    np.testing.assert_array_equal(seq.mask, vf)
