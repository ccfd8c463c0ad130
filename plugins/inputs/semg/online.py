"""The streaming sEMG decoder: a trained :class:`~.decoder.EmgDecoder` on a live stream.

Samples arrive in blocks of any size; every increment the last window is classified, and a
:class:`PostProcessor` turns the stream of window decisions into stable decisions (majority vote
over the last n, rejection below a confidence threshold -> no motion).

Electrode problems are checked on the raw samples of each window before anything else: a
non-finite sample, a flat channel (far below the noise floor seen in training) or a saturated one
(many samples at the rail) makes that window's decision ``hold`` and is counted by kind.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sparsectl.plugins.inputs.semg.decoder import EmgDecoder
from sparsectl.plugins.inputs.semg.features import CausalFilter

FloatArray = NDArray[np.float64]

HOLD = "hold"
"""The decision label of an increment whose window was not usable (electrode problems)."""


@dataclass(frozen=True)
class WindowDecision:
    """The decoder's output for one increment.

    t : stream time of the window's last sample, s; proba : (K,) class scores or None when the
    window was not classified; raw : the window's own class (or None); label : the
    post-processed decision (a class name, or None for no motion / hold); confidence : in [0, 1];
    issue : why the window was not usable ('nonfinite', 'flat', 'saturated', 'channels') or None;
    features : (D,) raw features or None; compute_s : time spent on this increment, s.
    """

    t: float
    proba: FloatArray | None
    raw: str | None
    label: str | None
    confidence: float
    issue: str | None
    features: FloatArray | None
    compute_s: float


class PostProcessor:
    """Majority vote over the last ``n`` window decisions with rejection (-> no motion).

    A window whose best score is below ``reject_below`` votes for no motion (None), as does an
    unusable window. The decision is the most common vote of the last n (ties: the most recent
    of the tied); its confidence is the mean score of that class over the voting windows.
    """

    def __init__(self, n: int, reject_below: float) -> None:
        self.n = n
        self.reject_below = reject_below
        self._votes: deque[tuple[str | None, float]] = deque(maxlen=n)

    def reset(self) -> None:
        self._votes.clear()

    def update(self, label: str | None, score: float) -> tuple[str | None, float]:
        vote = label if (label is not None and score >= self.reject_below) else None
        self._votes.append((vote, score if vote is not None else 0.0))
        counts: dict[str | None, int] = {}
        for v, _ in self._votes:
            counts[v] = counts.get(v, 0) + 1
        best = max(counts.values())
        tied = {v for v, c in counts.items() if c == best}
        winner = next(v for v, _ in reversed(self._votes) if v in tied)
        scores = [s for v, s in self._votes if v == winner]
        conf = float(np.mean(scores)) if winner is not None else 0.0
        return winner, conf


class OnlineDecoder:
    """Runs a trained decoder on a stream of sample blocks.

    ``push(block, t_end)`` accepts any number of samples ``(n, C)`` whose last sample is at
    stream time ``t_end`` (s) and returns one :class:`WindowDecision` per completed increment.
    """

    def __init__(self, decoder: EmgDecoder) -> None:
        if not decoder.fitted:
            raise RuntimeError("the decoder is not trained: call fit() or load()")
        self.decoder = decoder
        cfg = decoder.config
        fs = decoder.fs_
        self.fs = fs
        self.n = decoder.window_samples(fs)
        self.step = decoder.increment_samples(fs)
        self.c = decoder.n_channels_
        self.filter = CausalFilter.design(
            fs, self.c, cfg.band_hz, cfg.notch_hz, order=cfg.filter_order
        )
        self.post = PostProcessor(cfg.vote_n, cfg.reject_below)
        self.issues: dict[str, int] = {}
        self.reset()

    def reset(self) -> None:
        self._raw = np.zeros((self.n, self.c))
        self._filt = np.zeros((self.n, self.c))
        self._filled = 0
        self._since = 0  # samples since the last classified window
        self._bad_left = 0  # samples until a non-finite sample has left the window
        if self.filter is not None:
            self.filter.reset()
        self.post.reset()

    def _issue(self, kind: str) -> None:
        self.issues[kind] = self.issues.get(kind, 0) + 1

    def report_issue(self, kind: str, t: float) -> WindowDecision:
        """Record a stream problem found outside the samples (e.g. datagrams with another
        channel count): it votes for no motion like an unusable window."""
        self._issue(kind)
        label, conf = self.post.update(None, 0.0)
        return WindowDecision(t, None, None, label, conf, kind, None, 0.0)

    def push(self, block: NDArray[Any], t_end: float) -> list[WindowDecision]:
        x = np.asarray(block, dtype=np.float64)
        if x.ndim != 2 or x.shape[0] == 0:
            return []
        if x.shape[1] != self.c:
            return [self.report_issue("channels", t_end)]
        out: list[WindowDecision] = []
        n_new = x.shape[0]
        t_first = t_end - (n_new - 1) / self.fs
        pos = 0
        while pos < n_new:
            need = self.step - self._since if self._filled >= self.n else self.n - self._filled
            need = max(1, need)
            chunk = x[pos : pos + need]
            pos += len(chunk)
            self._ingest(chunk)
            if self._filled >= self.n and self._since >= self.step:
                self._since = 0
                out.append(self._classify(t_first + (pos - 1) / self.fs))
        return out

    def _ingest(self, chunk: FloatArray) -> None:
        m = len(chunk)
        bad = ~np.isfinite(chunk)
        if np.any(bad):
            last_bad = int(np.flatnonzero(bad.any(axis=1))[-1])
            self._bad_left = max(self._bad_left - m, 0)
            self._bad_left = max(self._bad_left, self.n - (m - 1 - last_bad))
            chunk = np.where(bad, 0.0, chunk)  # keep the filter state finite
        else:
            self._bad_left = max(self._bad_left - m, 0)
        filt = self.filter(chunk) if self.filter is not None else chunk
        if m >= self.n:
            self._raw[:] = chunk[-self.n :]
            self._filt[:] = filt[-self.n :]
        else:
            # shift in place (numpy copies overlapping slices correctly), no allocation
            self._raw[:-m] = self._raw[m:]
            self._filt[:-m] = self._filt[m:]
            self._raw[-m:] = chunk
            self._filt[-m:] = filt
        self._filled = min(self.n, self._filled + m)
        self._since += m

    def _quality(self) -> str | None:
        d = self.decoder
        if self._bad_left > 0:
            return "nonfinite"
        raw = self._raw
        sd = raw.std(axis=0)
        if np.any(sd < d.config.flat_ratio * d.noise_floor_) or np.any(sd == 0.0):
            return "flat"
        mag = np.abs(raw)
        if d.config.saturation_level is not None:
            # a known amplifier rail: samples at it
            at_rail = np.mean(mag >= d.config.saturation_level * (1 - 1e-6), axis=0)
            clipped = at_rail >= d.config.saturation_fraction
        else:
            # unknown rail: a clipped channel sits on its extreme value, so many samples share
            # the window's peak exactly, and that peak is large (at least half the largest
            # training |x|; quantised rest signals also repeat their small peak). A stronger
            # contraction than any in training is not saturation by itself.
            peak = mag.max(axis=0)
            at_peak = np.mean(mag >= peak * (1 - 1e-9), axis=0)
            clipped = (at_peak >= d.config.saturation_fraction) & (peak >= 0.5 * d.rail_)
        if np.any(clipped):
            return "saturated"
        return None

    def _classify(self, t: float) -> WindowDecision:
        t0 = time.perf_counter()
        issue = self._quality()
        if issue is not None:
            self._issue(issue)
            label, conf = self.post.update(None, 0.0)
            return WindowDecision(t, None, None, label, conf, issue, None, time.perf_counter() - t0)
        F = self.decoder.features(self._filt[None])
        p = self.decoder.predict_proba_features(F)[0]
        k = int(np.argmax(p))
        raw = self.decoder.classes_[k]
        label, conf = self.post.update(raw, float(p[k]))
        return WindowDecision(t, p, raw, label, conf, None, F[0], time.perf_counter() - t0)
