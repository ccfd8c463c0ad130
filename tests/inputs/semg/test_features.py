"""Hudgins features, windows and filters against hand-computed values and analytic signals."""

from __future__ import annotations

import numpy as np
import pytest

from sparsectl.plugins.inputs.semg.features import (
    FEATURE_SETS,
    CausalFilter,
    ar_coefficients,
    auto_thresholds,
    extract_features,
    feature_names,
    l_scale,
    mav,
    max_fractal_length,
    mean_square_root,
    ms_to_samples,
    rms,
    sliding_windows,
    slope_sign_changes,
    td_psd,
    waveform_length,
    willison_amplitude,
    window_starts,
    zero_crossings,
)


def one(x):
    """A single-channel window (1, N, 1)."""
    return np.asarray(x, dtype=float)[None, :, None]


# x = [1, -1, 2, -2, 0.5]; differences -2, 3, -4, 2.5
HAND = one([1.0, -1.0, 2.0, -2.0, 0.5])


def test_mav_and_wl_by_hand():
    assert mav(HAND)[0, 0] == pytest.approx((1 + 1 + 2 + 2 + 0.5) / 5)
    assert waveform_length(HAND)[0, 0] == pytest.approx(2 + 3 + 4 + 2.5)


def test_zero_crossings_with_threshold_by_hand():
    # every neighbouring pair changes sign: 4 crossings; |steps| are 2, 3, 4, 2.5
    assert zero_crossings(HAND, 0.0)[0, 0] == 4
    assert zero_crossings(HAND, 2.5)[0, 0] == 3  # the step of 2 is below the threshold
    assert zero_crossings(HAND, 3.5)[0, 0] == 1  # only the step of 4
    # touching zero is not a crossing (the product must be negative)
    assert zero_crossings(one([1.0, 0.0, -1.0]), 0.0)[0, 0] == 0


def test_slope_sign_changes_with_threshold_by_hand():
    # interior samples -1 (min: -2, -3), 2 (max: 3, 4), -2 (min: -4, -2.5) are all extrema
    assert slope_sign_changes(HAND, 0.0)[0, 0] == 3
    # both sides must reach epsilon: only the peak at 2 (3 and 4) clears 2.6
    assert slope_sign_changes(HAND, 2.6)[0, 0] == 1
    assert slope_sign_changes(HAND, 4.1)[0, 0] == 0
    # a monotonic ramp has none
    assert slope_sign_changes(one(np.arange(10.0)), 0.0)[0, 0] == 0


def test_features_of_a_sinusoid_match_the_analytic_values():
    fs, f, amp, periods = 1000.0, 10.0, 0.5, 5
    t = np.arange(int(periods * fs / f)) / fs
    x = amp * np.sin(2 * np.pi * f * t + 0.3)  # phase keeps samples off zero
    w = one(x)
    assert mav(w)[0, 0] == pytest.approx(2 * amp / np.pi, rel=1e-3)
    assert rms(w)[0, 0] == pytest.approx(amp / np.sqrt(2), rel=1e-3)
    # the path of a sinusoid is 4 amplitudes per period (finely sampled)
    assert waveform_length(w)[0, 0] == pytest.approx(4 * amp * periods, rel=1e-2)
    assert zero_crossings(w, 0.0)[0, 0] == 2 * periods
    assert slope_sign_changes(w, 0.0)[0, 0] == 2 * periods


def test_thresholds_reject_small_noise_around_zero():
    rng = np.random.default_rng(0)
    noise = one(1e-3 * rng.standard_normal(1000))
    assert zero_crossings(noise, 0.0)[0, 0] > 300  # white noise crosses half the time
    assert zero_crossings(noise, 0.1)[0, 0] == 0
    assert slope_sign_changes(noise, 0.1)[0, 0] == 0


def test_per_channel_thresholds_broadcast():
    w = np.concatenate([HAND, HAND], axis=2)
    zc = zero_crossings(w, np.array([0.0, 3.5]))
    assert zc.tolist() == [[4.0, 1.0]]


def test_ar_coefficients_recover_a_known_process():
    rng = np.random.default_rng(1)
    a1, a2 = 1.2, -0.5  # a stable AR(2)
    e = rng.standard_normal(20000)
    x = np.zeros_like(e)
    for i in range(2, len(x)):
        x[i] = a1 * x[i - 1] + a2 * x[i - 2] + e[i]
    coef = ar_coefficients(one(x), order=2)[0, 0]
    assert coef == pytest.approx([a1, a2], abs=0.03)
    assert np.all(ar_coefficients(one(np.zeros(50)), order=3) == 0)  # no energy: zeros
    with pytest.raises(ValueError, match="AR order"):
        ar_coefficients(one(np.ones(3)), order=4)


def test_windows_follow_window_and_increment():
    assert ms_to_samples(64, 1000) == 64 and ms_to_samples(16, 1000) == 16
    assert ms_to_samples(64, 200) == 13  # the Myo's 200 Hz
    assert window_starts(100, 64, 16).tolist() == [0, 16, 32]
    x = np.arange(200.0).reshape(100, 2)
    w = sliding_windows(x, 64, 16)
    assert w.shape == (3, 64, 2)
    np.testing.assert_array_equal(w[1], x[16:80])
    assert sliding_windows(x[:10], 64, 16).shape == (0, 64, 2)
    with pytest.raises(ValueError, match="samples x channels"):
        sliding_windows(np.zeros(5), 2, 1)


def test_feature_matrix_layout_is_channel_major():
    rng = np.random.default_rng(2)
    w = rng.standard_normal((5, 64, 3))
    F = extract_features(w, ["mav", "wl", "zc", "ssc"])
    assert F.shape == (5, 12)
    names = feature_names(["mav", "wl", "zc", "ssc"], 3)
    assert names[:5] == ("ch0_mav", "ch0_wl", "ch0_zc", "ch0_ssc", "ch1_mav")
    np.testing.assert_allclose(F[:, 4], mav(w)[:, 1])
    np.testing.assert_allclose(F[:, 11], slope_sign_changes(w)[:, 2])
    Far = extract_features(w, ["rms", "ar"], ar_order=3)
    assert Far.shape == (5, 12) and feature_names(["rms", "ar"], 1, 3)[-1] == "ch0_ar3"
    with pytest.raises(ValueError, match="unknown feature"):
        extract_features(w, ["mav", "bogus"])


def test_auto_threshold_is_a_multiple_of_the_quiet_windows_std():
    rng = np.random.default_rng(3)
    quiet = 0.01 * rng.standard_normal((50, 64, 1))
    loud = 1.0 * rng.standard_normal((50, 64, 1))
    eps = auto_thresholds(np.concatenate([quiet, loud]), 2.0)
    assert eps[0] == pytest.approx(0.02, rel=0.2)


def test_notch_removes_mains_and_band_pass_keeps_emg_band():
    fs = 1000.0
    t = np.arange(4000) / fs
    hum = np.sin(2 * np.pi * 50 * t)[:, None]
    filt = CausalFilter.design(fs, 1, band=None, notch_hz=50.0)
    assert filt is not None
    y = filt(hum)
    assert np.std(y[2000:]) < 0.05 * np.std(hum)  # after the transient, the hum is gone
    bp = CausalFilter.design(fs, 1, band=(20.0, 450.0))
    assert bp is not None
    tone = np.sin(2 * np.pi * 100 * t)[:, None]
    drift = np.sin(2 * np.pi * 1 * t)[:, None]
    assert np.std(bp(tone)[1000:]) == pytest.approx(np.std(tone), rel=0.05)
    bp.reset()
    assert np.std(bp(drift)[1000:]) < 0.01
    # block-wise filtering equals filtering all at once (the state carries over)
    bp.reset()
    whole = bp(tone + drift)
    bp.reset()
    parts = np.vstack([bp((tone + drift)[i : i + 16]) for i in range(0, 4000, 16)])
    np.testing.assert_allclose(parts, whole, atol=1e-12)
    # at 200 Hz (Myo), 20-450 Hz becomes a 20 Hz high-pass; a 50 Hz notch still fits
    assert CausalFilter.design(200.0, 8, band=(20.0, 450.0), notch_hz=50.0) is not None
    assert CausalFilter.design(200.0, 8, band=None, notch_hz=None) is None


def test_ls4_features_by_hand():
    # L-scale is half the mean absolute difference of all pairs (Gini): for 4, 1, 3, 2 the six
    # differences sum to 10, so 10 / 6 / 2
    assert l_scale(one([4, 1, 3, 2]))[0, 0] == pytest.approx(10 / 12)
    # MFL: differences 3 and 4, root 5
    assert max_fractal_length(one([0, 3, 7]))[0, 0] == pytest.approx(np.log10(5.0))
    # a flat window stays finite: the root is floored at the threshold (here 1e-3)
    assert max_fractal_length(one([2, 2, 2]), 1e-3)[0, 0] == pytest.approx(-3.0)
    assert mean_square_root(one([-4, 1, 9]))[0, 0] == pytest.approx(2.0)
    # WAMP: |differences| 1, 2, 0.5 against 1
    assert willison_amplitude(one([0, 1, 3, 2.5]), 1.0)[0, 0] == 2
    F = extract_features(one([0, 1, 3, 2.5]), FEATURE_SETS["ls4"], wamp_eps=1.0)
    assert F.shape == (1, 4) and F[0, 3] == 2
    assert feature_names(FEATURE_SETS["tdpsd"], 1)[:2] == ("ch0_tdpsd_m0", "ch0_tdpsd_m2")


def test_td_psd_by_its_definition():
    x = np.random.default_rng(3).normal(size=(2, 64, 3)) * 1e-3
    f = td_psd(x)
    assert f.shape == (2, 3, 6) and np.all(np.abs(f) <= 1.0)

    def log_m0(w):
        return np.log((np.sqrt(np.sum(w**2)) / 63) ** 0.1 / 0.1)

    w = x[1, :, 2]
    a, b = log_m0(w), log_m0(np.log(w**2 + np.spacing(1.0)))
    assert f[1, 2, 0] == pytest.approx(-2 * a * b / (a * a + b * b))
    # scaling the signal changes the power-normalised moments: TD-PSD is not scale-free
    assert not np.allclose(td_psd(10 * x)[..., 0], f[..., 0])
    # a flat window has no spectrum: zeros, not NaN
    assert np.all(td_psd(np.zeros((1, 16, 1))) == 0.0)
