"""sEMG signal processing: sliding windows, filters, and the Hudgins time-domain features.

Seed 003, section IV.B: a sliding window (64 ms) that advances by an increment (16 ms), and per
channel the features of its Table 2: mean absolute value (MAV), waveform length (WL), zero
crossings (ZC) and slope sign changes (SSC), ZC and SSC counted only above a threshold epsilon
so that electrode noise around zero does not count. RMS and autoregressive (AR) coefficients are
optional extras (common in the myoelectric literature the seed cites).

Shapes: a recording is ``(n_samples, n_channels)``; windows are ``(n_windows, window, n_channels)``;
a feature matrix is ``(n_windows, n_channels * n_features_per_channel)`` ordered channel-major
(``ch0_mav, ch0_wl, ch0_zc, ch0_ssc, ch1_mav, ...``).

Only numpy is imported at module level; scipy.signal is imported by the filter builder.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

FeatureName = Literal["mav", "wl", "zc", "ssc", "rms", "ar", "ls", "mfl", "msr", "wamp", "tdpsd"]

FEATURES: tuple[FeatureName, ...] = (
    "mav",
    "wl",
    "zc",
    "ssc",
    "rms",
    "ar",
    "ls",
    "mfl",
    "msr",
    "wamp",
    "tdpsd",
)
"""Feature names understood by :func:`extract_features` (``ar`` gives ``ar_order`` columns,
``tdpsd`` six)."""

HUDGINS: tuple[FeatureName, ...] = ("mav", "wl", "zc", "ssc")
"""Seed 003's Table 2 feature set."""

FEATURE_SETS: dict[str, tuple[FeatureName, ...]] = {
    "hudgins": HUDGINS,
    "hudgins-ar": (*HUDGINS, "ar"),
    "ls4": ("ls", "mfl", "msr", "wamp"),
    "tdpsd": ("tdpsd",),
}
"""The standard sets: seed 003's (Hudgins), Hudgins with AR(ar_order), Phinyomark et al.'s LS4
(2018) and Al-Timemy / Khushaba's TD-PSD (2016); docs/semg.md gives each formula."""

TDPSD_NAMES = ("m0", "m2", "m4", "sparsi", "irf", "wlf")
"""The six TD-PSD columns per channel."""


def ms_to_samples(ms: float, fs: float) -> int:
    """A duration in milliseconds as a whole number of samples at ``fs`` Hz (at least 1)."""
    return max(1, int(round(ms * fs / 1000.0)))


def window_starts(n_samples: int, window: int, step: int) -> NDArray[np.int64]:
    """Start indices of every complete window of ``window`` samples advancing by ``step``."""
    if window < 1 or step < 1:
        raise ValueError(f"window and step must be >= 1 sample, got {window} and {step}")
    if n_samples < window:
        return np.zeros(0, dtype=np.int64)
    return np.arange(0, n_samples - window + 1, step, dtype=np.int64)


def sliding_windows(x: FloatArray, window: int, step: int) -> FloatArray:
    """All complete windows of a recording as a read-only view ``(n_windows, window, channels)``.

    Parameters
    ----------
    x : (n_samples, n_channels) samples.
    window, step : window length and increment in samples.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"samples must be 2-D (samples x channels), got shape {x.shape}")
    starts = window_starts(x.shape[0], window, step)
    if starts.size == 0:
        return np.zeros((0, window, x.shape[1]))
    view = np.lib.stride_tricks.sliding_window_view(x, window, axis=0)  # (n-w+1, C, w)
    return np.swapaxes(view[starts], 1, 2)


def feature_names(features: Sequence[str], n_channels: int, ar_order: int = 4) -> tuple[str, ...]:
    """Column names of :func:`extract_features`' output, channel-major."""
    per: list[str] = []
    for f in features:
        if f == "ar":
            per.extend(f"ar{k + 1}" for k in range(ar_order))
        elif f == "tdpsd":
            per.extend(f"tdpsd_{m}" for m in TDPSD_NAMES)
        else:
            per.append(f)
    return tuple(f"ch{c}_{name}" for c in range(n_channels) for name in per)


def n_feature_columns(features: Sequence[str], ar_order: int = 4) -> int:
    """Columns per channel for a feature list."""
    return sum(ar_order if f == "ar" else len(TDPSD_NAMES) if f == "tdpsd" else 1 for f in features)


def mav(w: FloatArray) -> FloatArray:
    """Mean absolute value per window and channel: (1/N) sum |x_i|."""
    return np.mean(np.abs(w), axis=1)


def waveform_length(w: FloatArray) -> FloatArray:
    """Waveform length: sum over the window of |x_i - x_{i-1}| (cumulative signal path)."""
    return np.sum(np.abs(np.diff(w, axis=1)), axis=1)


def zero_crossings(w: FloatArray, eps: FloatArray | float = 0.0) -> FloatArray:
    """Zero crossings: pairs with x_i * x_{i+1} < 0 and |x_i - x_{i+1}| >= eps.

    ``eps`` is a scalar or one threshold per channel ``(n_channels,)``.
    """
    a, b = w[:, :-1, :], w[:, 1:, :]
    hit = (a * b < 0) & (np.abs(a - b) >= np.asarray(eps, dtype=np.float64))
    return np.sum(hit, axis=1).astype(np.float64)


def slope_sign_changes(w: FloatArray, eps: FloatArray | float = 0.0) -> FloatArray:
    """Slope sign changes: interior samples that are a local extremum by at least eps.

    Counts i in 1..N-2 with (x_i - x_{i-1}) (x_i - x_{i+1}) > 0 and both |x_i - x_{i-1}| >= eps
    and |x_i - x_{i+1}| >= eps (seed 003 Table 2, read with absolute values so that minima count
    like maxima).
    """
    d1 = w[:, 1:-1, :] - w[:, :-2, :]
    d2 = w[:, 1:-1, :] - w[:, 2:, :]
    e = np.asarray(eps, dtype=np.float64)
    hit = (d1 * d2 > 0) & (np.abs(d1) >= e) & (np.abs(d2) >= e)
    return np.sum(hit, axis=1).astype(np.float64)


def rms(w: FloatArray) -> FloatArray:
    """Root mean square per window and channel."""
    return np.sqrt(np.mean(w * w, axis=1))


def ar_coefficients(w: FloatArray, order: int = 4) -> FloatArray:
    """Autoregressive coefficients a_1..a_p per window and channel (Yule-Walker).

    The model is x_i = sum_k a_k x_{i-k} + e_i; returns ``(n_windows, n_channels, order)``.
    A window with no energy gives zeros (the system is singular there).
    """
    n_win, n, n_ch = w.shape
    if order >= n:
        raise ValueError(f"AR order {order} needs windows longer than {order} samples, got {n}")
    x = w - w.mean(axis=1, keepdims=True)
    # biased autocorrelation r_0..r_p keeps the Toeplitz matrix positive semi-definite
    r = np.stack([np.sum(x[:, k:, :] * x[:, : n - k, :], axis=1) for k in range(order + 1)], -1)
    r = r.reshape(n_win * n_ch, order + 1)
    idx = np.abs(np.subtract.outer(np.arange(order), np.arange(order)))
    R = r[:, idx]  # (M, p, p)
    rhs = r[:, 1:]
    ok = r[:, 0] > 1e-300
    coef = np.zeros((n_win * n_ch, order))
    if np.any(ok):
        # a tiny ridge keeps near-deterministic windows (pure sinusoids) solvable
        ridge = 1e-9 * r[ok, 0][:, None, None] * np.eye(order)
        coef[ok] = np.linalg.solve(R[ok] + ridge, rhs[ok][..., None])[..., 0]
    return coef.reshape(n_win, n_ch, order)


def l_scale(w: FloatArray) -> FloatArray:
    """L-scale, the second sample L-moment: 2 b1 - b0 with b0 the mean and
    b1 = (1/N) sum_i (i-1)/(N-1) x_(i) over the sorted window (Hosking 1990)."""
    s = np.sort(w, axis=1)
    n = w.shape[1]
    rank = (np.arange(n, dtype=np.float64) / (n - 1))[None, :, None]
    return np.asarray(2.0 * np.mean(rank * s, axis=1) - np.mean(s, axis=1))


def max_fractal_length(w: FloatArray, floor: FloatArray | float = 0.0) -> FloatArray:
    """Maximum fractal length: log10 sqrt(sum (x_{i+1} - x_i)^2) (Phinyomark et al. 2018).

    The root is floored at ``floor`` (signal units, per channel) so that a flat window gives a
    finite value, the one of a window at the noise level, not -inf.
    """
    root = np.sqrt(np.sum(np.diff(w, axis=1) ** 2, axis=1))
    low = np.maximum(np.asarray(floor, dtype=np.float64), np.finfo(np.float64).tiny)
    return np.asarray(np.log10(np.maximum(root, low)))


def mean_square_root(w: FloatArray) -> FloatArray:
    """Mean of the square root of |x|: (1/N) sum sqrt(|x_i|)."""
    return np.mean(np.sqrt(np.abs(w)), axis=1)


def willison_amplitude(w: FloatArray, eps: FloatArray | float = 0.0) -> FloatArray:
    """Willison amplitude: #{i : |x_i - x_{i+1}| >= eps} (eps scalar or per channel)."""
    hit = np.abs(np.diff(w, axis=1)) >= np.asarray(eps, dtype=np.float64)
    return np.sum(hit, axis=1).astype(np.float64)


def td_psd(w: FloatArray) -> FloatArray:
    """Time-domain power-spectral descriptors, ``(n_windows, n_channels, 6)``.

    Al-Timemy et al. 2016 as LibEMG computes them: with m0 = sqrt(sum x^2) / (N-1),
    m2 = sqrt(sum (dx)^2 / (N-1)), m4 = sqrt(sum (d2x)^2 / (N-1)), each power-normalised
    m -> m^0.1 / 0.1, the raw descriptors are log m0, log(m0 - m2), log(m0 - m4),
    log(sqrt((m0 - m2)(m0 - m4)) / m0) (sparseness), log(m2 / sqrt(m0 m4)) (irregularity) and
    log(sqrt(sum |dx| / sum |d2x|)) (waveform-length ratio), all of |.|. Each is computed on the
    window (a) and on log(x^2 + 2.2e-16) (b), and the feature is the orientation
    -2 a b / (a^2 + b^2), in [-1, 1] and unitless.
    """

    def raw(x: FloatArray) -> list[FloatArray]:
        n = x.shape[1]
        d1 = np.diff(x, axis=1)
        d2 = np.diff(d1, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            m0 = (np.sqrt(np.sum(x**2, axis=1)) / (n - 1)) ** 0.1 / 0.1
            m2 = np.sqrt(np.sum(d1**2, axis=1) / (n - 1)) ** 0.1 / 0.1
            m4 = np.sqrt(np.sum(d2**2, axis=1) / (n - 1)) ** 0.1 / 0.1
            sparsi = np.sqrt(np.abs((m0 - m2) * (m0 - m4))) / m0
            irf = m2 / np.sqrt(m0 * m4)
            wlf = np.sqrt(np.sum(np.abs(d1), axis=1) / np.sum(np.abs(d2), axis=1))
            return [np.log(np.abs(v)) for v in (m0, m0 - m2, m0 - m4, sparsi, irf, wlf)]

    a = raw(w)
    b = raw(np.log(w**2 + np.spacing(1.0)))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.stack([-2.0 * x * y / (x * x + y * y) for x, y in zip(b, a, strict=True)], -1)
    # a flat window has no spectrum: its descriptors are 0 (neither orientation), not NaN
    return np.asarray(np.where(np.isfinite(out), out, 0.0))


def extract_features(
    windows: FloatArray,
    features: Sequence[str] = HUDGINS,
    zc_eps: FloatArray | float = 0.0,
    ssc_eps: FloatArray | float = 0.0,
    ar_order: int = 4,
    wamp_eps: FloatArray | float = 0.0,
) -> FloatArray:
    """Feature matrix ``(n_windows, n_channels * per_channel)`` of windows, channel-major.

    Parameters
    ----------
    windows : (n_windows, window, n_channels).
    features : names from :data:`FEATURES`, in output order.
    zc_eps, ssc_eps : ZC and SSC thresholds in signal units, scalar or per channel.
    ar_order : number of AR coefficients when ``"ar"`` is requested.
    wamp_eps : WAMP threshold in signal units, also the floor of MFL's root.
    """
    w = np.asarray(windows, dtype=np.float64)
    if w.ndim != 3:
        raise ValueError(f"windows must be 3-D (windows x samples x channels), got {w.shape}")
    blocks: list[FloatArray] = []
    for name in features:
        if name == "mav":
            blocks.append(mav(w)[..., None])
        elif name == "wl":
            blocks.append(waveform_length(w)[..., None])
        elif name == "zc":
            blocks.append(zero_crossings(w, zc_eps)[..., None])
        elif name == "ssc":
            blocks.append(slope_sign_changes(w, ssc_eps)[..., None])
        elif name == "rms":
            blocks.append(rms(w)[..., None])
        elif name == "ar":
            blocks.append(ar_coefficients(w, ar_order))
        elif name == "ls":
            blocks.append(l_scale(w)[..., None])
        elif name == "mfl":
            blocks.append(max_fractal_length(w, wamp_eps)[..., None])
        elif name == "msr":
            blocks.append(mean_square_root(w)[..., None])
        elif name == "wamp":
            blocks.append(willison_amplitude(w, wamp_eps)[..., None])
        elif name == "tdpsd":
            blocks.append(td_psd(w))
        else:
            raise ValueError(f"unknown feature {name!r} (known: {', '.join(FEATURES)})")
    out = np.concatenate(blocks, axis=2)  # (n_windows, n_channels, per_channel)
    return out.reshape(w.shape[0], -1)


# --------------------------------------------------------------------------- filters


@dataclass
class CausalFilter:
    """Optional band-pass and mains notch as one causal SOS cascade with streaming state.

    The same causal filter is used offline and online, so that a decoder trained on recordings
    sees the features it will see live. ``reset`` clears the state; ``__call__`` filters a block
    ``(n_samples, n_channels)`` continuing from the previous block.
    """

    sos: FloatArray
    n_channels: int
    _zi: FloatArray | None = None

    @classmethod
    def design(
        cls,
        fs: float,
        n_channels: int,
        band: tuple[float, float] | None = None,
        notch_hz: float | None = None,
        order: int = 4,
        notch_q: float = 30.0,
    ) -> CausalFilter | None:
        """Design the cascade; None when neither filter is asked for.

        Band edges above Nyquist are clipped (the Myo samples at 200 Hz, so a 20-450 Hz band
        becomes a 20 Hz high-pass there); a notch at or above Nyquist is skipped.
        """
        from scipy import signal

        sections: list[FloatArray] = []
        nyq = fs / 2.0
        if band is not None:
            lo, hi = float(band[0]), float(band[1])
            if hi >= 0.99 * nyq:
                if lo > 0:
                    sections.append(signal.butter(order, lo, "highpass", fs=fs, output="sos"))
            elif lo <= 0:
                sections.append(signal.butter(order, hi, "lowpass", fs=fs, output="sos"))
            else:
                sections.append(signal.butter(order, [lo, hi], "bandpass", fs=fs, output="sos"))
        if notch_hz is not None and notch_hz < 0.99 * nyq:
            b, a = signal.iirnotch(notch_hz, notch_q, fs=fs)
            sections.append(signal.tf2sos(b, a))
        if not sections:
            return None
        return cls(np.vstack(sections), n_channels)

    def reset(self) -> None:
        self._zi = None

    def __call__(self, x: FloatArray) -> FloatArray:
        from scipy import signal

        if self._zi is None:
            self._zi = np.zeros((self.sos.shape[0], 2, self.n_channels))
        y, self._zi = signal.sosfilt(self.sos, x, axis=0, zi=self._zi)
        return np.asarray(y)


def auto_thresholds(windows: FloatArray, factor: float) -> FloatArray:
    """Per-channel ZC/SSC threshold from the noise floor of training windows.

    The noise floor is the 5th percentile of the per-window standard deviation of each channel
    (the quietest windows are rest, where only electrode noise is left); the threshold is
    ``factor`` times that. Scale-free, so it works for volts and for Myo counts alike.
    """
    sd = np.std(windows, axis=1)  # (n_windows, n_channels)
    return np.asarray(factor * np.percentile(sd, 5, axis=0), dtype=np.float64)
