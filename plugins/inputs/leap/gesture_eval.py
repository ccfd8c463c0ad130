"""Evaluating the gesture classifier on real Leap recordings, split by time segment.

The LeapGesture recordings (``../shared/data/leap_fingers_extended/rABCDE.lmr``) hold one hand
in one extended-finger combination each. Nine of the 32 combinations are the patterns of seed
004's gestures G1..G9 (see :mod:`gesture_features`). Frames next to each other are nearly
identical, so a random frame split would test on the training set's neighbours; here every
recording is cut into consecutive time blocks and whole blocks go to training or testing
(leave-one-block-out over ``n_blocks`` folds, every frame tested once).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sparsectl.plugins.inputs.leap.gesture_features import GESTURES, sparse_hand_features
from sparsectl.plugins.inputs.leap.gesture_mlp import Debouncer, GestureMLP, ProbabilitySmoother
from sparsectl.plugins.inputs.leap.recordings import read_recording

__all__ = ["Recording", "load_gesture_recordings", "time_block_accuracy", "train_on_recordings"]


@dataclass
class Recording:
    """Features of one recorded sequence: X (N, F) for frames with a hand, their times (s), the
    output label (G1..G9 or none), and for training by person (:mod:`.training`) whose hand
    it is and the label it was recorded under."""

    name: str
    label: str
    X: NDArray[np.float64]
    times: NDArray[np.float64]
    n_frames: int  # including frames without a hand
    person: str = ""
    source: str = ""


def load_gesture_recordings(folder: str | Path) -> list[Recording]:
    """The recordings of the nine gestures' extension patterns found in ``folder``."""
    out = []
    for g in GESTURES.values():
        path = Path(folder) / f"r{g.pattern}.lmr"
        if not path.is_file():
            continue
        X, ts, n = [], [], 0
        for frame in read_recording(path):
            n += 1
            if frame.hands:
                X.append(sparse_hand_features(frame.hands[0]))
                ts.append(frame.timestamp)
        out.append(Recording(path.name, g.name, np.asarray(X), np.asarray(ts), n))
    return out


def time_block_accuracy(
    recordings: Sequence[Recording],
    n_blocks: int = 5,
    debounce_frames: int = 4,
    smooth_s: float = 0.25,
    train_stride: int = 3,
    seed: int = 0,
    hidden: Sequence[int] = (20, 20),
    folds: Sequence[int] | None = None,
) -> dict[str, Any]:
    """Leave-one-time-block-out accuracy of the MLP on the recordings.

    Each recording is cut into ``n_blocks`` consecutive blocks of equal duration; fold k trains on
    blocks != k of every recording and tests on block k. Frames without a hand count as errors
    (the classifier's answer there is 'no hand'). Training uses every ``train_stride``-th frame
    (neighbours are near duplicates). Returns the per-frame accuracy of the raw classifier and
    after probability smoothing over ``smooth_s`` and the n-frame debouncer, overall and per
    gesture. ``folds`` limits the evaluation to some of the folds (then only their blocks are
    tested and counted).
    """
    if not recordings:
        raise ValueError("no recordings to evaluate")
    blocks = []
    for r in recordings:
        t0, t1 = r.times.min(), r.times.max() + 1e-9
        blocks.append(np.minimum(((r.times - t0) / (t1 - t0) * n_blocks).astype(int), n_blocks - 1))
    raw_ok = {r.label: 0 for r in recordings}
    deb_ok = {r.label: 0 for r in recordings}
    folds = list(range(n_blocks)) if folds is None else list(folds)
    for k in folds:
        parts = [r.X[b != k][::train_stride] for r, b in zip(recordings, blocks, strict=True)]
        X = np.vstack(parts)
        y = np.concatenate([[r.label] * len(p) for r, p in zip(recordings, parts, strict=True)])
        model = GestureMLP(hidden=hidden, seed=seed + k).fit(X, y)
        for r, b in zip(recordings, blocks, strict=True):
            Xt = r.X[b == k]
            if len(Xt) == 0:
                continue
            P = model.predict_proba(Xt)
            pred = np.asarray(model.classes_)[np.argmax(P, axis=1)]
            raw_ok[r.label] += int(np.sum(pred == r.label))
            deb = Debouncer(debounce_frames, 0.0)
            smooth = ProbabilitySmoother(smooth_s)
            classes = np.asarray(model.classes_)
            for t, p in zip(r.times[b == k], P, strict=True):
                ps = smooth.update(float(t), p)
                j = int(np.argmax(ps))
                cur, _ = deb.update(str(classes[j]), float(ps[j]))
                deb_ok[r.label] += int(cur == r.label)
    # frames without a hand are errors: spread them over the blocks by their share of frames
    tested = {
        r.label: int(round(np.isin(b, folds).sum() * r.n_frames / max(len(r.X), 1)))
        for r, b in zip(recordings, blocks, strict=True)
    }
    total = sum(tested.values())
    per = {
        r.label: {
            "file": r.name,
            "frames": tested[r.label],
            "raw": raw_ok[r.label] / max(tested[r.label], 1),
            "smoothed_debounced": deb_ok[r.label] / max(tested[r.label], 1),
        }
        for r in recordings
    }
    return {
        "frames": total,
        "blocks": n_blocks,
        "folds": folds,
        "smooth_s": smooth_s,
        "debounce_frames": debounce_frames,
        "accuracy_raw": sum(raw_ok.values()) / total,
        "accuracy_smoothed_debounced": sum(deb_ok.values()) / total,
        "per_gesture": per,
    }


def train_on_recordings(
    recordings: Sequence[Recording],
    train_stride: int = 3,
    seed: int = 0,
    hidden: Sequence[int] = (20, 20),
) -> GestureMLP:
    """The MLP trained on all frames of the recordings (every ``train_stride``-th), for use with
    the leap input's ``features: bending+geometry`` and ``model:``."""
    if not recordings:
        raise ValueError("no recordings to train on")
    parts = [r.X[::train_stride] for r in recordings]
    y = np.concatenate([[r.label] * len(p) for r, p in zip(recordings, parts, strict=True)])
    return GestureMLP(hidden=hidden, seed=seed).fit(np.vstack(parts), y)
