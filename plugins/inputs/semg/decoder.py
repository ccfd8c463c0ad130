"""The offline sEMG decoder model: windows -> features -> normalisation -> classifier.

:class:`EmgDecoder` is trained offline on an :class:`~.sources.EmgRecording` and saved as an
``.npz`` of plain arrays with a JSON header (no pickle). The streaming side (blocks of samples in,
post-processed decisions out) is :mod:`.online`; held-out evaluation is :mod:`.evaluation`.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from sparsectl.errors import UserError
from sparsectl.plugins import deprecated_names
from sparsectl.plugins.inputs.semg.classifiers import CompiledSVC, KernelEnsemble
from sparsectl.plugins.inputs.semg.features import (
    FEATURE_SETS,
    FEATURES,
    CausalFilter,
    FeatureName,
    auto_thresholds,
    extract_features,
    feature_names,
    ms_to_samples,
    sliding_windows,
    window_starts,
)
from sparsectl.plugins.inputs.semg.sources import EmgRecording

FloatArray = NDArray[np.float64]

DEFAULT_FEATURE_SET = "ls4"
"""With LDA, the shipped default: the best mean across sessions on the six shared people, and
the choice of leave-one-subject-out selection for every one of them (docs/semg.md)."""

MODEL_FORMAT = "sparsectl-semg-decoder"
MODEL_VERSION = 2
"""Bump when the saved layout or the meaning of a saved array changes; older files are refused."""


class DecoderConfig(BaseModel):
    """Processing and classifier settings of the decoder (saved with the model)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    window_ms: float = Field(
        64.0, gt=0, le=2000, description="Sliding window length, ms (seed 003: 64 ms)."
    )
    increment_ms: float = Field(
        16.0, gt=0, le=2000, description="Window increment, ms (seed 003: 16 ms)."
    )
    band_hz: tuple[float, float] | None = Field(
        None, description="Optional causal Butterworth band-pass (lo, hi) Hz, e.g. [20, 450]."
    )
    notch_hz: float | None = Field(
        None, gt=0, description="Optional mains notch frequency, Hz (50 or 60)."
    )
    filter_order: int = Field(4, ge=1, le=8, description="Butterworth order of the band-pass.")
    features: list[FeatureName] = Field(
        default_factory=lambda: list(FEATURE_SETS[DEFAULT_FEATURE_SET]),
        description="Features per channel (default LS4: ls, mfl, msr, wamp, chosen across "
        "sessions; seed 003 Table 2: mav, wl, zc, ssc; also rms, ar, tdpsd).",
    )
    feature_set: Literal["hudgins", "hudgins-ar", "ls4", "tdpsd"] | None = Field(
        None,
        description="A standard feature set instead of `features`: hudgins (seed 003), "
        "hudgins-ar (+ AR(ar_order)), ls4 (ls, mfl, msr, wamp), tdpsd.",
    )
    normalise: Literal["training", "session"] = Field(
        "training",
        description="Feature standardisation: by the training set's mean and std, or per "
        "session (each training session by its own; a new session by its calibration part).",
    )
    ar_order: int = Field(4, ge=1, le=12, description="AR coefficients when 'ar' is a feature.")
    threshold: float | None = Field(
        None,
        ge=0,
        description="ZC/SSC threshold epsilon in signal units (None: threshold_factor x the "
        "per-channel noise floor learnt in training).",
    )
    threshold_factor: float = Field(
        1.0, ge=0, description="Auto threshold: multiple of the training noise floor (std)."
    )
    wamp_threshold: float | None = Field(
        None,
        ge=0,
        description="WAMP threshold in signal units, also MFL's floor (None: like threshold).",
    )
    transient_ms: float = Field(
        500.0,
        ge=0,
        description="Windows starting less than this after a label change are transitions: "
        "left out of training and of steady-state accuracy (seed 003 classifies steady states).",
    )
    classifier: Literal["adaboost-svm", "svm", "lda"] = Field(
        "lda",
        description="Classifier: LDA (the default, chosen across sessions), seed 003's "
        "AdaBoost-SVM, or an RBF SVM.",
    )
    sigma_ini: float = Field(
        4.0, gt=0, description="AdaBoost-SVM: initial RBF sigma (x sqrt(n_features))."
    )
    sigma_min: float = Field(0.25, gt=0, description="AdaBoost-SVM: smallest RBF sigma.")
    sigma_step: float = Field(0.5, gt=0, description="AdaBoost-SVM: sigma decrement.")
    n_estimators: int = Field(10, ge=1, le=200, description="AdaBoost-SVM: most components.")
    svm_c: float = Field(10.0, gt=0, description="SVM soft-margin penalty C.")
    max_train_windows: int = Field(
        2000, ge=50, description="Stratified subsample of training windows (SVM cost is O(n^2))."
    )
    vote_n: int = Field(
        5, ge=1, le=100, description="Majority vote over the last n window decisions."
    )
    reject_below: float = Field(
        0.5, ge=0, le=1, description="Window decisions less confident than this mean no motion."
    )
    flat_ratio: float = Field(
        0.05,
        ge=0,
        lt=1,
        description="A channel whose window std is below this x its training "
        "noise floor is flat (electrode off).",
    )
    saturation_level: float | None = Field(
        None,
        gt=0,
        description="|x| at the amplifier rail (None: unknown; a channel is clipped when many "
        "samples sit exactly on a large window peak).",
    )
    saturation_fraction: float = Field(
        0.2,
        gt=0,
        le=1,
        description="A window with this share of a channel's samples at the rail is saturated.",
    )

    @model_validator(mode="after")
    def _check(self) -> DecoderConfig:
        if self.increment_ms > self.window_ms:
            raise ValueError(
                f"increment_ms ({self.increment_ms}) must not exceed window_ms ({self.window_ms})"
            )
        if self.sigma_ini <= self.sigma_min:
            raise ValueError(
                f"sigma_ini ({self.sigma_ini}) must exceed sigma_min ({self.sigma_min})"
            )
        if self.band_hz is not None and not 0 <= self.band_hz[0] < self.band_hz[1]:
            raise ValueError(f"band_hz must be (lo, hi) with 0 <= lo < hi, got {self.band_hz}")
        if self.feature_set is not None:
            if "features" in self.model_fields_set and self.features != list(
                FEATURE_SETS[self.feature_set]
            ):
                raise ValueError("give features or feature_set, not both")
            # bypass validate_assignment: this validator would run again on assignment
            object.__setattr__(self, "features", list(FEATURE_SETS[self.feature_set]))
        if not self.features:
            raise ValueError("features must not be empty")
        unknown = set(self.features) - set(FEATURES)
        if unknown:
            raise ValueError(f"unknown features {sorted(unknown)}")
        return self

    def processing_key(self) -> dict[str, Any]:
        """What a saved model must agree on with a config that loads it."""
        return self.model_dump(
            mode="json",
            include={
                "window_ms",
                "increment_ms",
                "band_hz",
                "notch_hz",
                "filter_order",
                "features",
                "ar_order",
                "classifier",
                "normalise",
            },
        )


class ModelMismatchError(UserError, ValueError):
    """A saved model cannot be used with this config or stream (the message says why).

    A :class:`sparsectl.errors.UserError`: the CLI prints it as one line and exits with 2.
    """


# --------------------------------------------------------------------------- classifier state


@dataclass
class _Classifier:
    """A fitted classifier reduced to arrays: 'adaboost-svm', 'svm' or 'lda'."""

    kind: str
    n_classes: int
    ensemble: KernelEnsemble | None = None
    svc: CompiledSVC | None = None
    coef: FloatArray | None = None
    intercept: FloatArray | None = None

    @property
    def n_components(self) -> int:
        return len(self.ensemble.components) if self.ensemble is not None else 0

    def proba(self, F: FloatArray) -> FloatArray:
        """Class scores in [0, 1]: AdaBoost-SVM alpha-weighted vote shares and LDA softmax
        (both sum to 1 per row); SVM the share of pairwise contests won."""
        if self.kind == "lda":
            assert self.coef is not None and self.intercept is not None
            d = F @ self.coef.T + self.intercept
            if d.shape[1] == 1:  # scikit-learn's binary LDA keeps one row: logits [0, d]
                d = np.hstack([np.zeros_like(d), d])
            d -= d.max(axis=1, keepdims=True)
            e = np.exp(d)
            return np.asarray(e / e.sum(axis=1, keepdims=True))
        if self.kind == "svm":
            # one-vs-one: a class's score is the share of its K-1 contests it won (the winner
            # of every contest scores 1); these scores do not sum to 1
            assert self.svc is not None
            v = np.zeros((F.shape[0], self.n_classes))
            v[:, self.svc.classes] = self.svc.votes(F)
            return np.asarray(v / max(len(self.svc.classes) - 1, 1))
        assert self.ensemble is not None
        v = self.ensemble.votes(F)
        return np.asarray(v / v.sum(axis=1, keepdims=True))

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        if self.kind == "lda":
            assert self.coef is not None and self.intercept is not None
            return {"clf_coef": self.coef, "clf_intercept": self.intercept}
        if self.kind == "svm":
            assert self.svc is not None
            return self.svc.to_arrays("clf_svc_")
        assert self.ensemble is not None
        return self.ensemble.to_arrays()

    @classmethod
    def from_arrays(
        cls, kind: str, n_classes: int, n_comp: int, a: dict[str, NDArray[Any]]
    ) -> _Classifier:
        if kind == "lda":
            return cls(kind, n_classes, coef=a["clf_coef"], intercept=a["clf_intercept"])
        if kind == "svm":
            return cls(kind, n_classes, svc=CompiledSVC.from_arrays(a, "clf_svc_"))
        if kind == "adaboost-svm":
            return cls(kind, n_classes, ensemble=KernelEnsemble.from_arrays(a, n_comp, n_classes))
        raise ModelMismatchError(f"unknown classifier {kind!r} in the model file")


def _train_classifier(
    cfg: DecoderConfig, F: FloatArray, y: NDArray[np.int64], n_classes: int
) -> tuple[_Classifier, dict[str, Any]]:
    if cfg.classifier == "lda":
        from sklearn.discriminant_analysis import LinearDiscriminantAnalysis

        lda = LinearDiscriminantAnalysis().fit(F, y)
        return _Classifier("lda", n_classes, coef=lda.coef_, intercept=lda.intercept_), {}
    if cfg.classifier == "svm":
        from sklearn.svm import SVC

        # the plain baseline: one RBF-SVM with scikit-learn's default width on standardised data
        svc = SVC(kernel="rbf", gamma="scale", C=cfg.svm_c).fit(F, y)
        comp = CompiledSVC.from_sklearn(svc, svc.classes_.astype(np.int64))
        return _Classifier("svm", n_classes, svc=comp), {"n_support": int(len(comp.sv))}
    from sparsectl.plugins.inputs.semg.classifiers import make_adaboost_svm

    est = make_adaboost_svm(
        sigma_ini=cfg.sigma_ini,
        sigma_min=cfg.sigma_min,
        sigma_step=cfg.sigma_step,
        C=cfg.svm_c,
        n_estimators=cfg.n_estimators,
    ).fit(F, y)
    info = {
        "n_components": len(est.components_),
        "n_rejected": int(est.n_rejected_),
        "sigmas": [float(s) for s in est.sigmas_],
        "alphas": [float(a) for a in est.estimator_weights_],
        "errors": [float(e) for e in est.estimator_errors_],
        "n_support_rows": int(len(est.ensemble_.ref)),
    }
    ens = est.ensemble_
    # y is a class index 0..K-1; est.classes_ maps the estimator's classes back to it (a class
    # with no training window at all would otherwise shift every index)
    for c in ens.components:
        c.classes = np.asarray(est.classes_[c.classes], dtype=np.int64)
    ens = KernelEnsemble(ens.ref, ens.components, ens.alphas, n_classes)
    return _Classifier("adaboost-svm", n_classes, ensemble=ens), info


# --------------------------------------------------------------------------- decoder


def _standardiser(F: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Mean and std of feature rows; a constant feature gets scale 1 (stays 0, not NaN)."""
    sd = F.std(axis=0)
    return F.mean(axis=0), np.where(sd > 1e-12, sd, 1.0)


@dataclass
class WindowSet:
    """Features of every complete window of a recording.

    features : (W, D); labels : (W,) class name at each window's last sample; steady : (W,) True
    where the window lies wholly in one label, at least ``transient_ms`` after it began;
    t_end : (W,) time of each window's last sample, s; segment, trial, repetition, subject,
    session : (W,) ids; raw_std, raw_max : (W, C) std and largest |x| of the unfiltered windows;
    finite : (W,) False where a raw sample of the window is not finite (never classified).
    """

    features: FloatArray
    labels: NDArray[np.str_]
    steady: NDArray[np.bool_]
    t_end: FloatArray
    segment: NDArray[np.int64]
    trial: NDArray[np.int64]
    repetition: NDArray[np.int64]
    raw_std: FloatArray
    raw_max: FloatArray
    subject: NDArray[np.str_]
    session: NDArray[np.str_]
    finite: NDArray[np.bool_]


class EmgDecoder:
    """A trainable, savable sEMG decoder (windows, features, normaliser, classifier).

    Parameters
    ----------
    config : processing and classifier settings.

    Attributes (after :meth:`fit` or :meth:`load`)
    ----------
    classes_ : class names in classifier order.
    fs_, n_channels_ : the stream the model was trained for.
    zc_eps_, ssc_eps_ : (C,) ZC/SSC thresholds.
    mean_, scale_ : (D,) feature normalisation.
    noise_floor_ : (C,) 5th percentile of raw window std in training (flat detection).
    rail_ : (C,) |x| regarded as saturation.
    train_info_ : facts about training (windows, components, seconds).
    """

    def __init__(self, config: DecoderConfig | None = None) -> None:
        self.config = config or DecoderConfig()
        self._clf: _Classifier | None = None

    # ---- geometry
    def window_samples(self, fs: float) -> int:
        return max(2, ms_to_samples(self.config.window_ms, fs))

    def increment_samples(self, fs: float) -> int:
        return ms_to_samples(self.config.increment_ms, fs)

    @property
    def fitted(self) -> bool:
        return self._clf is not None

    # ---- offline
    def windows(self, rec: EmgRecording) -> tuple[FloatArray, FloatArray, WindowSet]:
        """Filtered windows (W, n, C) and their bookkeeping; windows stay inside segments."""
        cfg = self.config
        n = self.window_samples(rec.fs)
        step = self.increment_samples(rec.fs)
        filt = CausalFilter.design(
            rec.fs, rec.n_channels, cfg.band_hz, cfg.notch_hz, order=cfg.filter_order
        )
        wins: list[FloatArray] = []
        raws: list[FloatArray] = []
        idx_end: list[NDArray[np.int64]] = []
        labels: list[NDArray[np.str_]] = []
        steady: list[NDArray[np.bool_]] = []
        guard = (n - 1) + int(round(cfg.transient_ms * rec.fs / 1000.0))
        for seg in np.unique(rec.segment):
            where = np.flatnonzero(rec.segment == seg)
            x = rec.data[where]
            # non-finite samples reach the filter as zeros (its state stays finite, as online);
            # the windows holding them are marked and never classified
            x0 = np.where(np.isfinite(x), x, 0.0)
            if filt is not None:
                filt.reset()  # every recording starts with a fresh filter, as a live session
                xf = filt(x0)
            else:
                xf = x0
            starts = window_starts(len(x), n, step)
            if starts.size == 0:
                continue
            wins.append(sliding_windows(xf, n, step))
            raws.append(sliding_windows(x, n, step))
            lab = rec.labels[where]
            # samples since the label last changed inside this segment (the start is no change)
            change = np.concatenate([[True], lab[1:] != lab[:-1]])
            run_start = np.maximum.accumulate(np.where(change, np.arange(len(lab)), 0))
            since = np.arange(len(lab)) - run_start
            since[run_start == 0] = len(lab)  # the first run: no change seen, treat as steady
            ends = starts + n - 1
            labels.append(lab[ends])
            steady.append((since[ends] >= guard) & (lab[ends] != ""))
            idx_end.append(where[ends])
        if not wins:
            raise ValueError(
                f"no complete {cfg.window_ms} ms window ({n} samples at {rec.fs} Hz) in the data"
            )
        W = np.concatenate(wins)
        R = np.concatenate(raws)
        ends = np.concatenate(idx_end)
        finite = np.asarray(np.isfinite(R).all(axis=(1, 2)), dtype=bool)
        with np.errstate(invalid="ignore"):
            raw_std, raw_max = np.std(R, axis=1), np.max(np.abs(R), axis=1)
        ws = WindowSet(
            np.zeros((len(W), 0)),
            np.concatenate(labels).astype(str),
            np.concatenate(steady),
            ends / rec.fs,
            rec.segment[ends],
            rec.trial[ends],
            rec.repetition[ends],
            raw_std,
            raw_max,
            rec.subject[ends],
            rec.session[ends],
            finite,
        )
        return W, R, ws

    def features(self, W: FloatArray) -> FloatArray:
        """Raw (unnormalised) feature matrix of filtered windows."""
        cfg = self.config
        return extract_features(
            W, cfg.features, self.zc_eps_, self.ssc_eps_, cfg.ar_order, self.wamp_eps_
        )

    def fit(self, rec: EmgRecording, rng: np.random.Generator | None = None) -> EmgDecoder:
        """Train on the steady labelled windows of ``rec`` (transitions are left out).

        ``rng`` draws the stratified subsample when there are more than ``max_train_windows``.
        Windows with a non-finite sample are skipped and counted (``train_info_``).
        """
        cfg = self.config
        t0 = time.perf_counter()
        rng = rng if rng is not None else np.random.default_rng(0)
        if not np.any(rec.labels != ""):
            raise ValueError(
                "the training data has no labels: set source.label_column, a (?P<cls>...) group "
                "in file_pattern or a sidecar 'class' (or source.classes keeps none)"
            )
        W, _R, ws = self.windows(rec)
        keep = ws.steady & ws.finite
        if not np.any(keep):
            raise ValueError(
                "no steady labelled training windows with finite samples (labels change too "
                f"often for transient_ms={cfg.transient_ms}, or every window has NaN/inf)"
            )
        classes = sorted(set(ws.labels[keep].tolist()))
        if len(classes) < 2:
            raise ValueError(f"training needs at least two classes, got {classes}")
        self.classes_ = tuple(classes)
        self.fs_ = float(rec.fs)
        self.n_channels_ = int(rec.n_channels)
        self.channel_names_ = tuple(rec.channel_names)
        auto = auto_thresholds(W[keep], cfg.threshold_factor)
        eps = np.full(rec.n_channels, cfg.threshold) if cfg.threshold is not None else auto
        self.zc_eps_ = eps
        self.ssc_eps_ = eps.copy()
        self.wamp_eps_ = (
            np.full(rec.n_channels, cfg.wamp_threshold) if cfg.wamp_threshold is not None else eps
        )
        self.noise_floor_ = np.percentile(ws.raw_std[keep], 5, axis=0)
        self.rail_ = (
            np.full(rec.n_channels, cfg.saturation_level)
            if cfg.saturation_level is not None
            else np.max(np.abs(np.where(np.isfinite(rec.data), rec.data, 0.0)), axis=0)
        )
        idx = np.flatnonzero(keep)
        y_all = np.searchsorted(np.asarray(classes), ws.labels[idx])
        if len(idx) > cfg.max_train_windows:
            # stratified: every class keeps its share, so rare classes are not lost
            chosen: list[NDArray[np.int64]] = []
            for k in range(len(classes)):
                members = idx[y_all == k]
                m = max(1, int(round(cfg.max_train_windows * len(members) / len(idx))))
                chosen.append(rng.choice(members, size=min(m, len(members)), replace=False))
            idx = np.sort(np.concatenate(chosen))
        F = self.features(W[idx])
        y = np.searchsorted(np.asarray(classes), ws.labels[idx]).astype(np.int64)
        self.mean_, self.scale_ = _standardiser(F)
        if cfg.normalise == "session":
            # each training session by its own statistics over all its usable windows
            # (labelled or not), as a new session is by its calibration part
            Z = np.empty_like(F)
            usable = np.flatnonzero(ws.finite)
            for s in np.unique(ws.session[idx]):
                mu, sd = _standardiser(self.features(W[usable[ws.session[usable] == s]]))
                rows = ws.session[idx] == s
                Z[rows] = (F[rows] - mu) / sd
        else:
            Z = (F - self.mean_) / self.scale_
        self._clf, info = _train_classifier(cfg, Z, y, len(classes))
        self.train_info_ = {
            "windows": int(len(idx)),
            "windows_available": int(keep.sum()),
            "skipped_nonfinite": int(np.sum(ws.steady & ~ws.finite)),
            "classes": list(classes),
            "fit_s": time.perf_counter() - t0,
            **info,
        }
        return self

    def calibrated(self, rec: EmgRecording) -> EmgDecoder:
        """A copy normalising features by ``rec``'s usable windows (labels unused): per-session
        normalisation for a new session, from its calibration part."""
        self._check_stream(rec.fs, rec.n_channels)
        W, _R, ws = self.windows(rec)
        if not np.any(ws.finite):
            raise ValueError("the calibration part has no window with finite samples")
        out = copy.copy(self)
        out.mean_, out.scale_ = _standardiser(self.features(W[ws.finite]))
        return out

    def predict_proba_features(self, F: FloatArray) -> FloatArray:
        """Class scores (M, K) of raw feature rows."""
        if self._clf is None:
            raise RuntimeError("the decoder is not trained: call fit() or load()")
        return self._clf.proba((F - self.mean_) / self.scale_)

    def predict_proba(self, rec: EmgRecording) -> tuple[FloatArray, WindowSet]:
        """Class scores of every window of a recording, with the windows' bookkeeping; rows of
        windows with a non-finite sample (``ws.finite`` False) are NaN."""
        self._check_stream(rec.fs, rec.n_channels)
        W, _R, ws = self.windows(rec)
        F = self.features(W)
        ws.features = F
        proba = self.predict_proba_features(F)
        proba[~ws.finite] = np.nan
        return proba, ws

    def _check_stream(self, fs: float, n_channels: int) -> None:
        if not self.fitted:
            raise RuntimeError("the decoder is not trained: call fit() or load()")
        if n_channels != self.n_channels_:
            raise ModelMismatchError(
                f"the stream has {n_channels} channels, the model was trained on {self.n_channels_}"
            )
        if abs(fs - self.fs_) > 1e-6 * self.fs_:
            raise ModelMismatchError(
                f"the stream is sampled at {fs} Hz, the model was trained at {self.fs_} Hz"
            )

    @property
    def feature_names_(self) -> tuple[str, ...]:
        return feature_names(self.config.features, self.n_channels_, self.config.ar_order)

    # ---- persistence
    def save(self, path: str | Path) -> None:
        """Write the model as .npz (arrays + a JSON header); no pickle."""
        from sparsectl import __version__

        if self._clf is None:
            raise RuntimeError("cannot save an untrained decoder")
        meta = {
            "format": MODEL_FORMAT,
            "format_version": MODEL_VERSION,
            "sparsectl_version": __version__,
            "config": self.config.model_dump(mode="json"),
            "classes": list(self.classes_),
            "fs": self.fs_,
            "n_channels": self.n_channels_,
            "channel_names": list(self.channel_names_),
            "feature_names": list(self.feature_names_),
            "classifier": self._clf.kind,
            "n_components": self._clf.n_components,
            "train_info": self.train_info_,
        }
        arrays: dict[str, NDArray[Any]] = {
            "zc_eps": self.zc_eps_,
            "ssc_eps": self.ssc_eps_,
            "wamp_eps": self.wamp_eps_,
            "mean": self.mean_,
            "scale": self.scale_,
            "noise_floor": self.noise_floor_,
            "rail": self.rail_,
            **self._clf.to_arrays(),
        }
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            np.savez(fh, allow_pickle=False, __meta__=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: str | Path, expect: DecoderConfig | None = None) -> EmgDecoder:
        """Read a model written by :meth:`save`.

        Raises ModelMismatchError when the file is not a decoder, was written by another format
        version, or (given ``expect``) was trained with other windows, filters, features or
        classifier than the config asks for.
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as npz:
                meta = json.loads(str(npz["__meta__"]))
                arrays = {k: npz[k] for k in npz.files if k != "__meta__"}
        except (OSError, ValueError, KeyError) as exc:
            raise ModelMismatchError(f"{path}: not a sparsectl sEMG decoder model ({exc})") from exc
        if meta.get("format") != MODEL_FORMAT:
            raise ModelMismatchError(
                f"{path}: not a sparsectl sEMG decoder model (format {meta.get('format')!r})"
            )
        if meta.get("format_version") != MODEL_VERSION:
            raise ModelMismatchError(
                f"{path}: model format version {meta.get('format_version')} (written by sparsectl "
                f"{meta.get('sparsectl_version')}), this sparsectl reads version {MODEL_VERSION}; "
                "retrain it with `sparsectl fit`"
            )
        cfg = DecoderConfig.model_validate(meta["config"])
        if expect is not None and expect.processing_key() != cfg.processing_key():
            want, have = expect.processing_key(), cfg.processing_key()
            diff = ", ".join(
                f"{k}: model {have[k]!r} vs config {want[k]!r}" for k in want if want[k] != have[k]
            )
            raise ModelMismatchError(
                f"{path}: the model was trained with other settings ({diff}); retrain it or "
                "change the config"
            )
        if expect is not None:
            # post-processing and quality settings may change without retraining
            keep = cfg.processing_key()
            cfg = expect.model_copy(update=keep)
        obj = cls(cfg)
        obj.classes_ = tuple(meta["classes"])
        obj.fs_ = float(meta["fs"])
        obj.n_channels_ = int(meta["n_channels"])
        obj.channel_names_ = tuple(meta["channel_names"])
        obj.train_info_ = dict(meta.get("train_info", {}))
        obj.zc_eps_ = arrays["zc_eps"]
        obj.ssc_eps_ = arrays["ssc_eps"]
        obj.wamp_eps_ = arrays["wamp_eps"]
        obj.mean_ = arrays["mean"]
        obj.scale_ = arrays["scale"]
        obj.noise_floor_ = arrays["noise_floor"]
        obj.rail_ = arrays["rail"]
        if len(obj.mean_) != len(obj.feature_names_):
            raise ModelMismatchError(
                f"{path}: {len(obj.mean_)} feature columns, the feature set "
                f"{cfg.features} needs {len(obj.feature_names_)}"
            )
        obj._clf = _Classifier.from_arrays(
            meta["classifier"], len(obj.classes_), int(meta["n_components"]), arrays
        )
        return obj


_ONLINE = "sparsectl.plugins.inputs.semg.online"
# the streaming decoder and the delay measure had this module as their home in sparsectl 0.1
__getattr__ = deprecated_names(
    __name__,
    {
        "HOLD": f"{_ONLINE}:HOLD",
        "OnlineDecoder": f"{_ONLINE}:OnlineDecoder",
        "PostProcessor": f"{_ONLINE}:PostProcessor",
        "WindowDecision": f"{_ONLINE}:WindowDecision",
        "decision_delays": "sparsectl.plugins.inputs.semg.evaluation:decision_delays",
    },
)
