"""Held-out evaluation of sEMG decoders: splits, window accuracy, per-class precision and recall,
the confusion matrix (also as PNG), the decision delay of the streaming decoder, throughput.

Window accuracy is over the steady windows of the test part (whole windows inside one label, at
least ``transient_ms`` after it began; seed 003 recognises steady postures). The decision delay
is measured on the whole test stream fed to :class:`~.online.OnlineDecoder` an increment at a
time: for every change of the true label, the time until the post-processed decision first
equals it (the window length, the vote and the muscles' own onset are all inside it).
"""

from __future__ import annotations

import time
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from sparsectl.plugins.inputs.semg.decoder import DecoderConfig, EmgDecoder, WindowSet
from sparsectl.plugins.inputs.semg.online import OnlineDecoder
from sparsectl.plugins.inputs.semg.sources import EmgRecording

Selector = dict[Literal["subject", "session", "trial", "repetition"], int | str | list[int | str]]
"""Metadata field -> the value or values a part keeps, e.g. ``{session: 1}``."""

DEFAULT_REST = ["relax", "rest", "No_Motion"]
"""Class names that mean "no gesture" (seed 003's relax, the UCI set's rest, the Myo set's
No_Motion): a gesture onset is a change from one of these straight to another class."""


class SplitConfig(BaseModel):
    """Which data trains and which tests (``sparsectl emg eval``).

    - ``train`` / ``test`` selectors (``{session: 1}`` / ``{session: 2}``): explicit parts;
    - ``by: subject``: leave one subject out (each in turn, or those in ``test``);
    - ``by: trial | repetition | session`` with ``test`` ids, ``by: time``: as held out;
    - ``by: auto`` (default): across sessions where the data has several (train on the first,
      test on the others), else repetition ``test`` (default [3]).

    Unless the parts name subjects (or ``by: subject``), the split is made within each subject
    and the results are reported per subject and on average.
    """

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    by: Literal["auto", "trial", "repetition", "time", "session", "subject"] = Field(
        "auto",
        description="Hold out by trial, repetition, session or subject ids, the end in time, or "
        "auto (across sessions where there are several, else repetition).",
    )
    test: list[int | str] | Selector | None = Field(
        None,
        description="Ids of `by` to test on (auto/repetition: [3]; subject: each in turn), or a "
        "selector such as {session: 2}.",
    )
    train: Selector | None = Field(
        None, description="Selector of the training part (None: everything not tested on)."
    )
    test_fraction: float = Field(
        0.3, gt=0, lt=1, description="Share of the samples at the end used for testing (time)."
    )
    calibration_s: float = Field(
        0.0,
        ge=0,
        description="The first seconds of each test session calibrate the decoder and are not "
        "scored (0: none).",
    )
    calibration: Literal["none", "normalise", "retrain"] = Field(
        "retrain",
        description="What the calibration part is for: nothing (left out: the baseline on the "
        "same scored windows), per-session normalisation (labels unused; needs "
        "decoder.normalise: session), or also added, labelled, to training.",
    )
    rest_classes: list[str] = Field(
        default_factory=lambda: list(DEFAULT_REST),
        description="Classes meaning no gesture: decision delays are measured at onsets from "
        "one of these straight to a gesture.",
    )

    @model_validator(mode="after")
    def _check(self) -> SplitConfig:
        if isinstance(self.test, dict):
            if self.by not in ("auto", "subject"):
                raise ValueError(f"test is a selector: `by: {self.by}` does not apply")
        elif self.train is not None and self.by != "subject":
            raise ValueError("train is a selector: give test as one too (e.g. {session: 2})")
        if self.by == "time" and self.test is not None:
            raise ValueError("by: time holds out the end (test_fraction), not ids")
        if self.by in ("trial", "repetition") and self.test is None:
            raise ValueError(f"by: {self.by} needs the test ids, e.g. test: [3]")
        return self


Fold = tuple[str, EmgRecording, EmgRecording]
"""(name, train part, test part)."""


def _same(a: Any, b: Any) -> bool:
    """Ids compare as numbers when both are ("01" is session 1), else as text."""
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == str(b)


def _matches(rec: EmgRecording, field: str, values: Any) -> NDArray[np.bool_]:
    ids = rec.ids(field)
    want = values if isinstance(values, list) else [values]
    uniq = np.unique(ids)
    hit = [u for u in uniq if any(_same(u, w) for w in want)]
    missing = [w for w in want if not any(_same(u, w) for u in uniq)]
    if missing:
        have = sorted(str(u) for u in uniq)
        raise ValueError(f"evaluation: no {field} {missing} in the data (has {have})")
    return np.isin(ids, hit)


def _select(rec: EmgRecording, sel: Selector) -> NDArray[np.bool_]:
    mask = np.ones(rec.data.shape[0], dtype=bool)
    for field, values in sel.items():
        mask &= _matches(rec, field, values)
    return mask


def _known(ids: NDArray[Any]) -> list[Any]:
    return sorted({x for x in ids.tolist() if x not in ("", -1)}, key=_sort_key)


def _sort_key(x: Any) -> tuple[int, float, str]:
    try:
        return (0, float(x), "")
    except (TypeError, ValueError):
        return (1, 0.0, str(x))


def _parts(
    rec: EmgRecording, test: NDArray[np.bool_], train: NDArray[np.bool_], what: str
) -> tuple[EmgRecording, EmgRecording]:
    if not test.any():
        raise ValueError(f"split by {what} leaves nothing to test")
    if not train.any():
        raise ValueError(f"split by {what} leaves nothing to train")
    return rec.select(train), rec.select(test)


def split(rec: EmgRecording, cfg: SplitConfig) -> tuple[EmgRecording, EmgRecording]:
    """(train, test) parts of one subject's (or a whole) recording; ValueError naming the ids
    that exist when one is missing."""
    n = rec.data.shape[0]
    if isinstance(cfg.test, dict):
        test = _select(rec, cfg.test)
        train = _select(rec, cfg.train) if cfg.train is not None else ~test
        if np.any(train & test):
            raise ValueError("evaluation: the train and test selectors overlap")
        return _parts(rec, test, train, "selector")
    by = cfg.by
    ids_test = cfg.test
    if by == "auto":
        sessions = _known(rec.session)
        if len(sessions) > 1:
            by, ids_test = "session", [s for s in sessions[1:]]
        else:
            by, ids_test = "repetition", ids_test if ids_test is not None else [3]
    if by == "time":
        cut = int(round(n * (1 - cfg.test_fraction)))
        test = np.arange(n) >= cut
        train_part, test_part = _parts(rec, test, ~test, "time")
        # a time split cuts a segment in two: the test part is a new segment
        test_part.segment = test_part.segment + int(rec.segment.max()) + 1
        return train_part, test_part
    if by == "session" and ids_test is None:
        ids_test = _known(rec.session)[1:]
    ids = rec.ids(by)
    have = _known(ids) if by in ("session", "subject") else sorted(set(ids.tolist()))
    assert ids_test is not None
    missing = [w for w in ids_test if not any(_same(h, w) for h in have)]
    if missing:
        raise ValueError(f"split by {by}: no {by} {missing} in the data (has {have})")
    test = np.isin(ids, [h for h in have if any(_same(h, w) for w in ids_test)])
    return _parts(rec, test, ~test, by)


def folds(rec: EmgRecording, cfg: SplitConfig) -> list[Fold]:
    """The (name, train, test) folds of an evaluation: one per subject (within-subject splits,
    or leave-one-subject-out with ``by: subject``), or one for data without subjects."""
    subjects = _known(rec.subject)
    if cfg.by == "subject":
        if len(subjects) < 2:
            raise ValueError(f"by: subject needs several subjects, the data has {subjects}")
        held = subjects if not isinstance(cfg.test, list) else cfg.test
        out: list[Fold] = []
        for s in held:
            test = _matches(rec, "subject", s)
            if isinstance(cfg.test, dict):
                test &= _select(rec, cfg.test)
            train = ~_matches(rec, "subject", s)
            if cfg.train is not None:
                train &= _select(rec, cfg.train)
            out.append((f"subject {s}", *_parts(rec, test, train, "subject")))
        return out
    names_subject = isinstance(cfg.test, dict) and (
        "subject" in cfg.test or (cfg.train is not None and "subject" in cfg.train)
    )
    if len(subjects) < 2 or names_subject:
        return [("all", *split(rec, cfg))]
    out = []
    for s in subjects:
        try:
            out.append((f"subject {s}", *split(rec.select(_matches(rec, "subject", s)), cfg)))
        except ValueError as exc:
            raise ValueError(f"subject {s}: {exc}") from None
    return out


def calibration_split(test: EmgRecording, seconds: float) -> tuple[EmgRecording, EmgRecording]:
    """(calibration, rest): the first ``seconds`` of each session of the test part (in sample
    order), and everything after them, which alone is scored."""
    first = np.zeros(test.data.shape[0], dtype=bool)
    per = int(round(seconds * test.fs))
    for s in np.unique(test.session):
        where = np.flatnonzero(test.session == s)
        first[where[:per]] = True
    if first.all():
        raise ValueError(f"calibration_s={seconds} takes the whole test part")
    return test.select(first), test.select(~first)


def confusion(
    truth: NDArray[np.str_], pred: NDArray[np.str_], classes: tuple[str, ...]
) -> NDArray[np.int64]:
    """Counts (K, K): row = true class, column = predicted class, in ``classes`` order."""
    index = {c: i for i, c in enumerate(classes)}
    cm = np.zeros((len(classes), len(classes)), dtype=np.int64)
    for t, p in zip(truth, pred, strict=True):
        if t in index and p in index:
            cm[index[t], index[p]] += 1
    return cm


def per_class(cm: NDArray[np.int64], classes: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """Precision and recall per class from a confusion matrix (NaN-free: 0 when undefined)."""
    out: dict[str, dict[str, float]] = {}
    for k, name in enumerate(classes):
        tp = float(cm[k, k])
        col, row = float(cm[:, k].sum()), float(cm[k, :].sum())
        out[name] = {
            "precision": tp / col if col else 0.0,
            "recall": tp / row if row else 0.0,
            "support": int(row),
        }
    return out


def decision_delays(
    t: NDArray[np.float64],
    decided: Sequence[str | None],
    truth_t: NDArray[np.float64],
    truth: Sequence[str],
    min_hold_s: float = 0.5,
    rest: Collection[str] | None = None,
) -> list[float]:
    """Delay from each change of the true label to the first decision that equals it, s.

    Changes into unlabelled samples ('') never count (there is nothing to decide); with
    ``rest`` given only gesture onsets do: a change from a rest class straight to another
    class (not from unlabelled samples: where a gap hides the movement, the label's start is
    not the muscles'). Only changes followed by at least ``min_hold_s`` of the new label count (a
    decoder is not expected to follow a blip); a change never matched before the next one is
    not counted.
    """
    true = np.asarray(truth)
    change = np.flatnonzero(true[1:] != true[:-1]) + 1
    bounds = list(change) + [len(true)]
    decided_arr = np.asarray([("" if d is None else d) for d in decided], dtype=object)
    rest_set = set(rest or ())
    out: list[float] = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=False):
        if true[a] == "" or (
            rest is not None and (true[a] in rest_set or true[a - 1] not in rest_set)
        ):
            continue
        t_on, t_off = truth_t[a], truth_t[b - 1]
        if t_off - t_on < min_hold_s:
            continue
        sel = np.flatnonzero((t >= t_on) & (t <= t_off) & (decided_arr == true[a]))
        if sel.size:
            out.append(float(t[sel[0]] - t_on))
    return out


def delay_summary(delays: Sequence[float]) -> dict[str, Any]:
    """mean, p50, max (s) and count of decision delays (None without any)."""
    if not delays:
        return {"mean": None, "p50": None, "max": None, "n": 0}
    return {
        "mean": float(np.mean(delays)),
        "p50": float(np.median(delays)),
        "max": float(np.max(delays)),
        "n": len(delays),
    }


def stream(
    decoder: EmgDecoder, rec: EmgRecording
) -> tuple[NDArray[np.float64], list[str | None], list[str | None], NDArray[np.str_], list[float]]:
    """Feed a recording to an online decoder an increment at a time.

    Returns decision times (s), post-processed labels, raw window labels, the true label at
    each decision, and the compute time of each increment (s).
    """
    online = OnlineDecoder(decoder)
    step = online.step
    n = rec.data.shape[0]
    t: list[float] = []
    decided: list[str | None] = []
    raw: list[str | None] = []
    compute: list[float] = []
    for start in range(0, n, step):
        block = rec.data[start : start + step]
        for r in online.push(block, (start + len(block) - 1) / rec.fs):
            t.append(r.t)
            decided.append(r.label)
            raw.append(r.raw)
            compute.append(r.compute_s)
    tt = np.asarray(t)
    idx = np.clip(np.round(tt * rec.fs).astype(np.int64), 0, n - 1)
    return tt, decided, raw, rec.labels[idx], compute


def offline_throughput(dec: EmgDecoder, rec: EmgRecording) -> tuple[int, float, float]:
    """Features + classification of every window of ``rec``: (windows, best wall s, best CPU s)
    over 3 passes. CPU time is the process's (all its threads): unaffected by other users."""
    W, _R, _ws = dec.windows(rec)
    best = best_cpu = np.inf
    for _ in range(3):
        s, c = time.perf_counter(), time.process_time()
        dec.predict_proba_features(dec.features(W))
        best = min(best, time.perf_counter() - s)
        best_cpu = min(best_cpu, time.process_time() - c)
    return len(W), best, best_cpu


def score(dec: EmgDecoder, test: EmgRecording) -> tuple[float, NDArray[np.str_], WindowSet]:
    """Window accuracy over the steady windows with finite samples, the predicted class of
    every window ('' where not finite) and the windows' bookkeeping."""
    proba, ws = dec.predict_proba(test)
    scored = ws.steady & ws.finite
    pred = np.asarray(dec.classes_)[np.argmax(np.nan_to_num(proba, nan=-1.0), axis=1)]
    pred[~ws.finite] = ""
    acc = float(np.mean(pred[scored] == ws.labels[scored])) if scored.any() else float("nan")
    return acc, pred, ws


def evaluate(
    cfg: DecoderConfig,
    train: EmgRecording,
    test: EmgRecording,
    rng: np.random.Generator | None = None,
    decoder: EmgDecoder | None = None,
    split_cfg: SplitConfig | None = None,
) -> dict[str, Any]:
    """Train (unless a trained ``decoder`` is given) and evaluate on the held-out part.

    With ``split_cfg.calibration_s`` the first seconds of each test session calibrate the
    decoder (normalisation, and with ``calibration: retrain`` training too) and only the rest
    is scored. Windows with a non-finite sample are skipped and counted.
    """
    sc = split_cfg or SplitConfig()
    calib_info: dict[str, Any] | None = None
    if sc.calibration_s > 0:
        if decoder is not None:
            raise ValueError("calibration retrains: give no trained decoder")
        if sc.calibration == "normalise" and cfg.normalise != "session":
            raise ValueError("calibration: normalise needs decoder.normalise: session")
        calib, test = calibration_split(test, sc.calibration_s)
        calib_info = {
            "seconds": sc.calibration_s,
            "mode": sc.calibration,
            "samples": int(calib.data.shape[0]),
            "classes": list(calib.classes),
        }
        if sc.calibration == "retrain":
            train = concatenate([train, calib])
    t0 = time.perf_counter()
    dec = decoder if decoder is not None else EmgDecoder(cfg).fit(train, rng=rng)
    fit_s = time.perf_counter() - t0
    if calib_info is not None and sc.calibration != "none" and cfg.normalise == "session":
        dec = dec.calibrated(calib)
    acc, pred, ws = score(dec, test)
    scored = ws.steady & ws.finite
    classes = dec.classes_
    truth = ws.labels[scored]
    cm = confusion(truth, pred[scored], classes)
    n_windows, best, best_cpu = offline_throughput(dec, test)
    t, decided, _raw, true_at, compute = stream(dec, test)
    delays = decision_delays(t, decided, t, list(true_at), rest=sc.rest_classes)
    return {
        **_decoder_facts(cfg),
        "train_windows": dec.train_info_.get("windows"),
        "test_windows": int(scored.sum()),
        "skipped_nonfinite": {
            "train": int(dec.train_info_.get("skipped_nonfinite", 0)),
            "test": int(np.sum(ws.steady & ~ws.finite)),
        },
        "unknown_test_classes": sorted(set(truth.tolist()) - set(classes)),
        "window_accuracy": acc,
        "classes": list(classes),
        "per_class": per_class(cm, classes),
        "confusion": cm.tolist(),
        "calibration": calib_info,
        "decision_delay_s": delay_summary(delays),
        "increment_compute_ms": {
            "p50": float(np.percentile(compute, 50) * 1e3) if compute else None,
            "p99": float(np.percentile(compute, 99) * 1e3) if compute else None,
        },
        "offline_windows_per_s": float(n_windows / best) if best > 0 else None,
        "offline_windows_per_cpu_s": float(n_windows / best_cpu) if best_cpu > 0 else None,
        "fit_s": fit_s,
        "train_info": {k: v for k, v in dec.train_info_.items() if k != "classes"},
    }


def _decoder_facts(cfg: DecoderConfig) -> dict[str, Any]:
    """What an evaluation's result says of the decoder it scored."""
    return {
        "classifier": cfg.classifier,
        "features": list(cfg.features),
        "normalise": cfg.normalise,
        "window_ms": cfg.window_ms,
        "increment_ms": cfg.increment_ms,
    }


def evaluate_folds(
    cfg: DecoderConfig,
    rec: EmgRecording,
    split_cfg: SplitConfig,
    rng: np.random.Generator | None = None,
) -> dict[str, Any]:
    """:func:`evaluate` on every fold of :func:`folds`: per fold, and the mean and worst over
    folds; the pooled confusion matrix. Delays are pooled over folds."""
    per: list[dict[str, Any]] = []
    for name, train, test in folds(rec, split_cfg):
        res = evaluate(cfg, train, test, rng=rng, split_cfg=split_cfg)
        res["fold"] = name
        res["train_samples"] = int(train.data.shape[0])
        res["test_samples"] = int(test.data.shape[0])
        per.append(res)
    classes = sorted({c for r in per for c in r["classes"]})
    pooled = np.zeros((len(classes), len(classes)), dtype=np.int64)
    for r in per:
        idx = [classes.index(c) for c in r["classes"]]
        pooled[np.ix_(idx, idx)] += np.asarray(r["confusion"], dtype=np.int64)
    accs = [r["window_accuracy"] for r in per]
    return {
        **_decoder_facts(cfg),
        "folds": per,
        "mean_accuracy": float(np.mean(accs)),
        "min_accuracy": float(np.min(accs)),
        "classes": classes,
        "confusion": pooled.tolist(),
        "per_class": per_class(pooled, tuple(classes)),
    }


def concatenate(parts: Sequence[EmgRecording]) -> EmgRecording:
    """One recording of several with the same rate and channels (segments kept apart)."""
    first = parts[0]
    segs, offset = [], 0
    for p in parts:
        segs.append(p.segment - p.segment.min() + offset if len(p.segment) else p.segment)
        offset = int(segs[-1].max()) + 1 if len(p.segment) else offset
    return EmgRecording(
        np.vstack([p.data for p in parts]),
        first.fs,
        np.concatenate([p.labels for p in parts]),
        np.concatenate([p.trial for p in parts]),
        np.concatenate([p.repetition for p in parts]),
        np.concatenate(segs),
        first.channel_names,
        dict(first.meta),
        np.concatenate([p.subject for p in parts]),
        np.concatenate([p.session for p in parts]),
    )


def confusion_png(
    cm: NDArray[np.int64] | list[list[int]], classes: list[str], path: str | Path, title: str
) -> Path:
    """Write the confusion matrix (row-normalised colours, counts written) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = np.asarray(cm, dtype=np.float64)
    share = m / np.maximum(m.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(1.2 * len(classes) + 2.5, 1.0 * len(classes) + 2))
    ax.imshow(share, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(classes)), classes, rotation=40, ha="right")
    ax.set_yticks(range(len(classes)), classes)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title, fontsize=9)
    for i in range(len(classes)):
        for j in range(len(classes)):
            ax.text(
                j,
                i,
                str(int(m[i, j])),
                ha="center",
                va="center",
                color="white" if share[i, j] > 0.5 else "black",
                fontsize=8,
            )
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
