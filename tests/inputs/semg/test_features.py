"""Hudgins features, windows and filters against hand-computed values and analytic signals."""

from __future__ import annotations

import numpy as np
import pytest

from sparsectl.plugins.inputs.semg.features import (
    CausalFilter,
    ar_coefficients,
    auto_thresholds,
    extract_features,
    feature_names,
    mav,
    ms_to_samples,
    rms,
    sliding_windows,
    slope_sign_changes,
    waveform_length,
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
