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
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from sparsectl.plugins.inputs.semg.decoder import DecoderConfig, EmgDecoder
from sparsectl.plugins.inputs.semg.online import OnlineDecoder
from sparsectl.plugins.inputs.semg.sources import EmgRecording


class SplitConfig(BaseModel):
    """Which part of a recording is held out for testing."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    by: Literal["trial", "repetition", "time"] = Field(
        "repetition", description="Hold out whole trials, whole repetitions, or the end in time."
    )
    test: list[int] = Field(
        default_factory=lambda: [3], description="Trial or repetition ids to test on (trial/rep)."
    )
    test_fraction: float = Field(
        0.3, gt=0, lt=1, description="Share of the samples at the end used for testing (time)."
    )


def split(rec: EmgRecording, cfg: SplitConfig) -> tuple[EmgRecording, EmgRecording]:
    """(train, test) parts of a recording; ValueError naming the ids that exist when one is
    missing."""
    if cfg.by == "time":
        n = rec.data.shape[0]
        cut = int(round(n * (1 - cfg.test_fraction)))
        test = np.arange(n) >= cut
    else:
        ids = rec.trial if cfg.by == "trial" else rec.repetition
        have = sorted(set(ids.tolist()))
        missing = sorted(set(cfg.test) - set(have))
        if missing:
            raise ValueError(f"split by {cfg.by}: no {cfg.by} {missing} in the data (has {have})")
        test = np.isin(ids, cfg.test)
    if test.all() or not test.any():
        raise ValueError(f"split by {cfg.by} leaves nothing to {'train' if test.all() else 'test'}")
    train_part = rec.select(~test)
    test_part = rec.select(test)
    # a time split cuts a segment in two: the test part is a new segment
    if cfg.by == "time":
        test_part.segment = test_part.segment + int(rec.segment.max()) + 1
    return train_part, test_part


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
) -> list[float]:
    """Delay from each change of the true label to the first decision that equals it, s.

    Only changes followed by at least ``min_hold_s`` of the new label count (a decoder is not
    expected to follow a blip); a change never matched before the next one is not counted.
    """
    true = np.asarray(truth)
    change = np.flatnonzero(true[1:] != true[:-1]) + 1
    bounds = list(change) + [len(true)]
    decided_arr = np.asarray([("" if d is None else d) for d in decided], dtype=object)
    out: list[float] = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=False):
        t_on, t_off = truth_t[a], truth_t[b - 1]
        if t_off - t_on < min_hold_s:
            continue
        sel = np.flatnonzero((t >= t_on) & (t <= t_off) & (decided_arr == true[a]))
        if sel.size:
            out.append(float(t[sel[0]] - t_on))
    return out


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


def evaluate(
    cfg: DecoderConfig,
    train: EmgRecording,
    test: EmgRecording,
    rng: np.random.Generator | None = None,
    decoder: EmgDecoder | None = None,
) -> dict[str, Any]:
    """Train (unless a trained ``decoder`` is given) and evaluate on the held-out part."""
    t0 = time.perf_counter()
    dec = decoder if decoder is not None else EmgDecoder(cfg).fit(train, rng=rng)
    fit_s = time.perf_counter() - t0
    proba, ws = dec.predict_proba(test)
    steady = ws.steady
    classes = dec.classes_
    pred = np.asarray(classes)[np.argmax(proba, axis=1)]
    truth = ws.labels[steady]
    cm = confusion(truth, pred[steady], classes)
    acc = float(np.mean(pred[steady] == truth)) if steady.any() else float("nan")
    n_windows, best, best_cpu = offline_throughput(dec, test)
    t, decided, _raw, true_at, compute = stream(dec, test)
    delays = decision_delays(t, decided, t, list(true_at))
    return {
        "classifier": cfg.classifier,
        "window_ms": cfg.window_ms,
        "increment_ms": cfg.increment_ms,
        "train_windows": dec.train_info_.get("windows"),
        "test_windows": int(steady.sum()),
        "window_accuracy": acc,
        "classes": list(classes),
        "per_class": per_class(cm, classes),
        "confusion": cm.tolist(),
        "decision_delay_s": {
            "mean": float(np.mean(delays)) if delays else None,
            "p50": float(np.median(delays)) if delays else None,
            "max": float(np.max(delays)) if delays else None,
            "n": len(delays),
        },
        "increment_compute_ms": {
            "p50": float(np.percentile(compute, 50) * 1e3) if compute else None,
            "p99": float(np.percentile(compute, 99) * 1e3) if compute else None,
        },
        "offline_windows_per_s": float(n_windows / best) if best > 0 else None,
        "offline_windows_per_cpu_s": float(n_windows / best_cpu) if best_cpu > 0 else None,
        "fit_s": fit_s,
        "train_info": {k: v for k, v in dec.train_info_.items() if k != "classes"},
    }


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
