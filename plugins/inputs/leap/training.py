"""Training the gesture classifier on labelled recordings and synthetic frames (``leap-train``).

Recordings come in any layout of :mod:`.recordings`. Each file's frames get a *recorded* label:
the file's name without its suffixes (``label: file``; ``index.jsonl.gz`` -> ``index``), its
folder's name (``label: folder``), or a field of each frame or of the document
(``label: field:NAME``). The class map (``classes:`` in the training config) says which
recorded labels are G1..G9 and which are ``none`` (the reject output); a recorded label that is
itself G1..G9 or ``none``, or an extension pattern such as ``01000`` / ``r01000`` (the
LeapGesture files), needs no entry. Labels the map does not know are skipped and listed.

The person is the first folder under the path given (``person: top``; ``user_01/...``): the
evaluation leaves whole people out (:func:`leave_people_out`), never frames, and chooses the
decision rule (:class:`DecisionRule`) for a test person on the others only (nested). Files
of the same person and recorded label are one sequence in time order, duplicate frames (same
id and time) once: the shared data's ``train_pose`` and ``test_pose`` folders are interleaved
parts of one recording.

Training is deterministic: a fixed order (sorted paths, frames by time), fixed seeds, float64,
one BLAS thread (:meth:`GestureMLP.fit`). The synthetic part (seeded :class:`SyntheticLeap`
streams of the nine gestures and of shapes that are none of them) is the same for a seed.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from sparsectl.cache import Cache
from sparsectl.errors import UserError
from sparsectl.plugins.inputs.leap.frame import LeapFrame, MalformedFrame, pick_hand
from sparsectl.plugins.inputs.leap.gesture_eval import Recording
from sparsectl.plugins.inputs.leap.gesture_features import (
    FEATURE_SETS,
    GESTURES,
    N_SHAPE_FEATURES,
    NO_HAND,
    REJECT,
    gesture_of_pattern,
    skeleton_fingers,
    tracking_failure,
)
from sparsectl.plugins.inputs.leap.gesture_mlp import (
    DecisionRule,
    GestureMLP,
    ProbabilitySmoother,
)
from sparsectl.plugins.inputs.leap.model_store import load_model, report_path, training_report
from sparsectl.plugins.inputs.leap.recordings import RECORDING_SUFFIXES, load_recording

__all__ = [
    "DecisionConfig",
    "DecisionGrid",
    "SyntheticTraining",
    "TrainConfig",
    "collect_recordings",
    "fit_model",
    "decided_labels",
    "evaluate_model",
    "evaluate_on_recordings",
    "issue_goals",
    "label_audit",
    "leave_people_out",
    "load_train_config",
    "select_decision",
    "synthetic_recordings",
    "train",
]

TARGETS = (*GESTURES, REJECT)
SYNTHETIC_PERSON = "synthetic"


class SyntheticTraining(BaseModel):
    """The synthetic part of the training set (always trained on, never a test person)."""

    model_config = ConfigDict(extra="forbid")

    segments: int = Field(120, ge=0, le=5000, description="Random segments of the nine.")
    offset_segments: int = Field(
        60, ge=0, le=5000, description="Random segments of shapes that are none of the nine."
    )
    pose_range_deg: float = Field(
        30.0, ge=0, le=90, description="The hand pitched and rolled by up to this much."
    )
    stride: int = Field(6, ge=1, le=100, description="Use every n-th synthetic frame.")
    seed: int = Field(0, ge=0, description="Seed of the synthetic streams.")


class DecisionConfig(BaseModel):
    """The shipped model's decision rule (:class:`DecisionRule`, written into the model file)."""

    model_config = ConfigDict(extra="forbid")

    smooth_s: float = Field(0.0, ge=0, le=2, description="Probability averaging window (s).")
    hold_s: float = Field(0.0, ge=0, le=5, description="A new gesture must hold this long (s).")
    frames: int = Field(4, ge=1, le=120, description="... and for this many frames.")
    min_confidence: float = Field(0.6, ge=0, le=1, description="Lowest top probability.")
    reject_margin: float = Field(
        0.0, ge=0, le=1, description="How far the top probability must exceed the reject one."
    )
    skip_tracking_failures: bool = Field(
        True, description="Frames of Leap's occlusion failure (tracking_failure) decide nothing."
    )
    reject_needs_confidence: bool = Field(
        False, description="The reject output, too, needs min_confidence to be a candidate."
    )
    inert_min_confidence: float | None = Field(
        None,
        ge=0,
        le=1,
        description="The floor for G5..G9, which no state acts on (null: min_confidence).",
    )
    sure_frames: int = Field(
        0, ge=0, le=120, description="... or this many at sure_confidence (0: frames only)."
    )
    sure_confidence: float = Field(1.0, ge=0, le=1, description="The floor of a sure frame.")

    def rule(self) -> DecisionRule:
        return DecisionRule(**self.model_dump())


class DecisionGrid(BaseModel):
    """The decision rules that nested leave-people-out chooses from (every combination)."""

    model_config = ConfigDict(extra="forbid")

    smooth_s: list[float] = Field([0.0, 0.3], min_length=1)
    hold_s: list[float] = Field([0.1, 0.3, 0.5], min_length=1)
    frames: list[int] = Field([2], min_length=1)
    min_confidence: list[float] = Field([0.5, 0.7, 0.85], min_length=1)
    reject_margin: list[float] = Field([0.0, 0.3], min_length=1)
    reject_needs_confidence: list[bool] = Field([False], min_length=1)
    inert_min_confidence: list[float | None] = Field([None], min_length=1)
    sure: list[tuple[int, float]] = Field(
        [(0, 1.0)],
        min_length=1,
        description="(sure_frames, sure_confidence) pairs: a pair, as the two go together.",
    )

    def rules(self, skip_tracking_failures: bool) -> list[DecisionRule]:
        names = (
            "smooth_s",
            "hold_s",
            "frames",
            "min_confidence",
            "reject_margin",
            "reject_needs_confidence",
            "inert_min_confidence",
        )
        return [
            DecisionRule(
                **dict(zip(names, v, strict=True)),
                sure_frames=sure_frames,
                sure_confidence=sure_confidence,
                skip_tracking_failures=skip_tracking_failures,
            )
            for v in itertools.product(*(getattr(self, n) for n in names))
            for sure_frames, sure_confidence in self.sure
        ]


class TrainConfig(BaseModel):
    """``leap-train``'s configuration (``--config FILE``, YAML)."""

    model_config = ConfigDict(extra="forbid")

    classes: dict[str, list[str]] = Field(
        default_factory=dict,
        description="Recorded labels per output: G1..G9 and none (the reject output).",
    )
    label: str = Field("file", description="file | folder | field:NAME")
    person: Literal["top", "none"] = Field(
        "top", description="top: the first folder under each path is the person."
    )
    features: Literal["auto", "shape", "bending+geometry", "bending"] = Field(
        "auto",
        description="auto: 'shape' when every frame has joints (LeapJS), else "
        "'bending+geometry' (old SDKs, .lmr).",
    )
    hidden: tuple[int, int] = Field(
        (20, 20), description="Hidden layer sizes (configs/leap_train.yaml: 32, 32)."
    )
    alpha: float = Field(
        1e-3, ge=0, le=100, description="L2 penalty (configs/leap_train.yaml: 10, by people)."
    )
    max_iter: int = Field(200, ge=1, le=5000, description="L-BFGS iterations.")
    class_weight: Literal["none", "balanced"] = Field(
        "none",
        description="balanced: every output class weighs the same in the loss, however many "
        "frames and recorded shapes it has (configs/leap_train.yaml: balanced).",
    )
    seed: int = Field(0, ge=0, description="Seed of the weight initialisation.")
    stride: int = Field(3, ge=1, le=100, description="Use every n-th recorded frame.")
    synthetic: SyntheticTraining | None = Field(
        default_factory=SyntheticTraining,
        description="Synthetic frames added to training (null: none).",
    )
    decision: DecisionConfig = Field(
        default_factory=DecisionConfig,
        description="The decision rule shipped in the model (configs/leap_train.yaml: chosen "
        "by leave-people-out over decision_grid, benchmarks/leap.py).",
    )
    decision_grid: DecisionGrid = Field(
        default_factory=DecisionGrid,
        description="Evaluation: the rules nested leave-people-out chooses from.",
    )

    @field_validator("classes")
    @classmethod
    def _targets(cls, v: dict[str, list[str]]) -> dict[str, list[str]]:
        bad = sorted(set(v) - set(TARGETS))
        if bad:
            raise ValueError(f"unknown outputs {bad}: use {', '.join(TARGETS)}")
        seen: dict[str, str] = {}
        for target, labels in v.items():
            for lab in labels:
                if lab in seen and seen[lab] != target:
                    raise ValueError(f"{lab!r} is in both {seen[lab]} and {target}")
                seen[lab] = target
        return v

    @field_validator("label")
    @classmethod
    def _label(cls, v: str) -> str:
        if v not in ("file", "folder") and not (v.startswith("field:") and len(v) > 6):
            raise ValueError("label must be file, folder or field:NAME")
        return v

    def target_of(self, label: str) -> str | None:
        """The output (G1..G9 or none) of a recorded label, or None when unknown."""
        for target, labels in self.classes.items():
            if label in labels:
                return target
        if label in TARGETS:
            return label
        return gesture_of_pattern(label.removeprefix("r"))

    def fingerprint(self) -> str:
        return hashlib.sha256(self.model_dump_json().encode()).hexdigest()[:16]


def load_train_config(path: str | Path | None) -> TrainConfig:
    """The training config of a YAML file (None: the defaults); the UserError is one line
    naming the file, line and field."""
    if path is None:
        return TrainConfig()
    from sparsectl.config import ConfigError, load_settings

    try:
        return load_settings(path, TrainConfig)
    except ConfigError as exc:
        raise UserError(str(exc).splitlines()[0]) from None


def _recording_files(path: Path) -> list[tuple[Path, Path]]:
    """(root, file) of every recording under a path (a file is its own root's child)."""
    if path.is_file():
        return [(path.parent, path)]
    if not path.is_dir():
        raise UserError(f"{path}: no such file or folder")
    out = []
    # os.walk, not rglob: a data folder is often a tree of symbolic links to the recordings
    for folder, _, names in os.walk(path, followlinks=True):
        for n in names:
            f = Path(folder) / n
            if f.is_file() and n.lower().removesuffix(".gz").endswith(RECORDING_SUFFIXES):
                out.append((path, f))
    return sorted(out)


def _strip_suffixes(name: str) -> str:
    name = name.removesuffix(".gz")
    for suffix in RECORDING_SUFFIXES:
        name = name.removesuffix(suffix)
    return name


def collect_recordings(
    paths: Iterable[str | Path], cfg: TrainConfig
) -> tuple[list[Recording], dict[str, Any]]:
    """The labelled sequences of the recordings under ``paths`` (one per person and recorded
    label) and what was read: files, their hashes, skipped labels, the features used."""
    files = [rf for p in paths for rf in _recording_files(Path(p))]
    if not files:
        raise UserError(
            f"no recordings under {', '.join(map(str, paths))} "
            f"(looked for {', '.join(RECORDING_SUFFIXES)}, optionally .gz)"
        )
    field = cfg.label.removeprefix("field:") if cfg.label.startswith("field:") else None
    frames: dict[tuple[str, str], dict[tuple[int, float], LeapFrame]] = defaultdict(dict)
    names: dict[tuple[str, str], list[str]] = defaultdict(list)
    skipped: Counter[str] = Counter()
    digest = hashlib.sha256()
    owners: dict[str, str] = {}  # each file's SHA-256 -> its person: known under any path
    for root, f in files:
        rel = f.relative_to(root)
        person = rel.parts[0] if cfg.person == "top" and len(rel.parts) > 1 else "all"
        try:
            rec = load_recording(f, label_field=field)
        except MalformedFrame as exc:  # it names the file and the entry
            raise UserError(f"not a Leap recording: {exc}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise UserError(f"{f}: {exc}") from None
        content = f.read_bytes()
        digest.update(rel.as_posix().encode() + b"\0" + content)
        owners[hashlib.sha256(content).hexdigest()] = person
        for k, frame in enumerate(rec.frames):
            if field is not None:
                source = rec.labels[k]
                if source is None:
                    raise UserError(f"{f}: frame {frame.id} has no {field!r} field")
            else:
                source = _strip_suffixes(f.name) if cfg.label == "file" else f.parent.name
            if cfg.target_of(source) is None:
                skipped[source] += 1
                continue
            frames[(person, source)][(frame.id, frame.timestamp)] = frame
            if str(rel) not in names[(person, source)]:
                names[(person, source)].append(str(rel))
    features = cfg.features
    if features == "auto":
        joints = all(
            np.isfinite(h.joints[:, 1:]).all()
            for seq in frames.values()
            for fr in seq.values()
            for h in fr.hands[:1]
        )
        features = "shape" if joints else "bending+geometry"
    featurize = FEATURE_SETS[features]
    out = []
    for (person, source), seq in sorted(frames.items()):
        ordered = [seq[k] for k in sorted(seq, key=lambda k: (k[1], k[0]))]
        hands = [(fr.timestamp, pick_hand(fr.hands)) for fr in ordered]
        X = [featurize(h) for _, h in hands if h is not None]
        ts = [t for t, h in hands if h is not None]
        target = cfg.target_of(source)
        assert target is not None
        out.append(
            Recording(
                name=",".join(names[(person, source)]),
                label=target,
                X=np.asarray(X, dtype=np.float64).reshape(len(X), -1),
                times=np.asarray(ts, dtype=np.float64),
                n_frames=len(ordered),
                person=person,
                source=source,
            )
        )
    info = {
        "files": len(files),
        "data_sha256": digest.hexdigest(),
        "file_sha256": dict(sorted(owners.items())),
        "features": features,
        "skipped_labels": dict(sorted(skipped.items())),
    }
    return out, info


AUDIT_MIN_SHARE = 0.6
"""A sequence's skeleton contradicts its label when it shows another set of straight fingers
in at least this share of its frames."""


def label_audit(
    recordings: Sequence[Recording], features: str, min_share: float = AUDIT_MIN_SHARE
) -> list[dict[str, Any]]:
    """The gesture sequences whose skeleton contradicts their label: in at least
    ``min_share`` of the frames the device's skeleton has other index..little fingers straight
    and curled than the gesture (:func:`skeleton_fingers` against :data:`GESTURES`' pattern;
    the thumb is not judged), e.g. a V sign recorded with the ring finger straight, which is
    three fingers to the device. Such a label asks a classifier for a shape that the device did
    not report. They are listed (in the training report, and in the evaluation, which gives
    the figures on the other sequences beside those on all), never dropped: which sequences
    to learn from is not chosen by how well they fit. Needs the joints (``shape`` features);
    for other feature sets the list is empty."""
    if features != "shape":
        return []
    out = []
    for r in recordings:
        if r.label not in GESTURES or not len(r.X):
            continue
        fingers = skeleton_fingers(r.X)
        seen = fingers[(fingers >= 0).all(axis=1)]
        if not len(seen):
            continue
        patterns = Counter("".join(map(str, row)) for row in seen.tolist())
        pattern, n = patterns.most_common(1)[0]
        expected = GESTURES[r.label].pattern[1:]
        if pattern != expected and n >= min_share * len(r.X):
            out.append(
                {
                    "person": r.person,
                    "recorded": r.source,
                    "label": r.label,
                    "fingers": expected,  # index..little, 1 straight
                    "skeleton": pattern,
                    "share": round(n / len(r.X), 3),
                    "frames": len(r.X),
                }
            )
    return out


def synthetic_recordings(cfg: SyntheticTraining, features: str) -> list[Recording]:
    """Labelled synthetic frames: the nine gestures, and shapes that are none of them."""
    from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap

    featurize = FEATURE_SETS[features]
    out = []
    for k, (segments, offset) in enumerate(((cfg.segments, 0.0), (cfg.offset_segments, 1.0))):
        if segments == 0:
            continue
        synth_cfg = SynthConfig(
            n_segments=segments,
            no_hand_prob=0.0,
            offset_prob=offset,
            pose_range_deg=cfg.pose_range_deg,
        )
        gen = SyntheticLeap(synth_cfg, np.random.default_rng([cfg.seed, k]))
        by_label: dict[str, list[Any]] = defaultdict(list)
        for s in gen.samples()[:: cfg.stride]:
            if s.frame is None or s.label in ("", NO_HAND):
                continue
            by_label[s.label].append((s.t, featurize(s.frame.hands[0])))
        for label, rows in sorted(by_label.items()):
            out.append(
                Recording(
                    name=f"synthetic:{'offset' if offset else 'gestures'}",
                    label=label,
                    X=np.asarray([x for _, x in rows]),
                    times=np.asarray([t for t, _ in rows]),
                    n_frames=len(rows),
                    person=SYNTHETIC_PERSON,
                    source=label,
                )
            )
    return out


def fit_model(
    recordings: Sequence[Recording],
    cfg: TrainConfig,
    features: str,
    cache: Cache | None = None,
) -> GestureMLP:
    """The MLP trained on the sequences (recorded ones every ``cfg.stride``-th frame).

    With a ``cache`` the fit is looked up under the exact training matrix, labels and network
    settings (and the fitting code), so re-running an evaluation refits nothing.
    """
    parts = [
        r.X if r.person == SYNTHETIC_PERSON else r.X[:: cfg.stride] for r in recordings if len(r.X)
    ]
    labels = [r.label for r in recordings if len(r.X)]
    y = np.concatenate([[lab] * len(p) for lab, p in zip(labels, parts, strict=True)])
    X = np.vstack(parts)
    model = GestureMLP(
        hidden=cfg.hidden, alpha=cfg.alpha, max_iter=cfg.max_iter, seed=cfg.seed, features=features
    )
    weight = _class_weights(y) if cfg.class_weight == "balanced" else None
    if cache is None:
        return model.fit(X, y, weight)
    from sparsectl.cache import code_fingerprint

    digest = hashlib.sha256(np.ascontiguousarray(X, dtype="<f8").tobytes())
    digest.update("\0".join(y.tolist()).encode())
    settings = {
        "hidden": cfg.hidden,
        "alpha": cfg.alpha,
        "max_iter": cfg.max_iter,
        "class_weight": cfg.class_weight,
    }
    key = Cache.key(
        data=digest.hexdigest(),
        config={**settings, "seed": cfg.seed, "features": features},
        code=code_fingerprint(GestureMLP.__module__),
    )
    path = cache.path("fold-mlp", key)
    cached, _ = cache.load(path, GestureMLP.load)
    if cached is not None:
        return cached
    model.fit(X, y, weight)
    cache.store(path, model.save, plugin="leap", frames=len(X))
    return model


def _class_weights(y: NDArray[np.str_]) -> NDArray[np.float64]:
    """Row weights that give every class the same total (the mean weight is 1).

    The training set's class frequencies are the recording's, not the use's: the open hand
    has four recorded shapes (five, palm, palm_m, palm_u) and so four times the frames of a
    sign, which biases an unweighted fit towards it (and towards reading unknown shapes as it).
    """
    classes, inverse, counts = np.unique(y, return_inverse=True, return_counts=True)
    return np.asarray(len(y) / (len(classes) * counts[inverse]), dtype=np.float64)


def train(
    paths: Sequence[str | Path], cfg: TrainConfig
) -> tuple[GestureMLP, dict[str, Any], list[Recording]]:
    """Train on the recordings under ``paths`` plus the synthetic frames.

    Returns the model (its ``provenance`` says what it was trained on), the training report
    and the recorded sequences (for an evaluation).
    """
    recs, info = collect_recordings(paths, cfg)
    if len({r.label for r in recs}) < 2:
        raise UserError(
            "the recordings hold fewer than two known classes: give a class map "
            "(classes: in --config) for their labels "
            f"{sorted(info['skipped_labels']) or sorted({r.source for r in recs})}"
        )
    features = info["features"]
    synth = (
        synthetic_recordings(cfg.synthetic, features)
        if cfg.synthetic is not None and features == "shape"  # the synthetic hand has joints
        else []
    )
    model = fit_model(recs + synth, cfg, features)
    model.decision = cfg.decision.rule()
    weights = hashlib.sha256()
    for a in (model.mean_, model.scale_, *model.weights_, *model.biases_):
        weights.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    counts: dict[str, dict[str, int]] = defaultdict(dict)
    for r in recs + synth:
        counts[r.label][r.person] = counts[r.label].get(r.person, 0) + len(r.X)
    model.provenance = {
        "data_sha256": info["data_sha256"],
        "config_sha256": cfg.fingerprint(),
        "frames": int(sum(len(r.X) for r in recs)),
        "synthetic_frames": int(sum(len(r.X) for r in synth)),
    }
    report = {
        "format": "sparsectl-leap-train-report/1",
        **info,
        "config": json.loads(cfg.model_dump_json()),
        "people": sorted({r.person for r in recs}),
        "frames_by_class_and_person": {
            k: dict(sorted(v.items())) for k, v in sorted(counts.items())
        },
        "training_accuracy_raw": _raw_accuracy(model, recs + synth),
        "label_audit": label_audit(recs, features),
        "weights_sha256": weights.hexdigest(),
        "classes": list(model.classes_),
    }
    return model, report, recs


def _raw_accuracy(model: GestureMLP, recs: Sequence[Recording]) -> float:
    ok = n = 0
    for r in recs:
        if len(r.X):
            ok += int(np.sum(model.predict(r.X) == r.label))
            n += len(r.X)
    return round(ok / max(n, 1), 6)


def decided_labels(
    P: NDArray[np.float64],
    rec: Recording,
    classes: Sequence[str],
    rule: DecisionRule,
    start: str | None = None,
    memo: dict[Any, Any] | None = None,
) -> tuple[list[str | None], NDArray[np.bool_]]:
    """The input's output after each frame of a sequence with class probabilities ``P`` (as
    :meth:`LeapInput.process`): smoothing, candidates, debouncer, starting from ``start``; and
    which frames gave no decision (tracking failures, when the rule skips them). ``memo``
    keeps the smoothed probabilities for other rules with the same smoothing (a selection
    tries many), under the array's identity: the caller keeps ``P`` alive meanwhile."""
    key = (id(P), rule.smooth_s, rule.skip_tracking_failures)
    if memo is not None and key in memo:
        S, skipped = memo[key]
    else:
        skipped = (
            tracking_failure(rec.X)
            if rule.skip_tracking_failures and rec.X.shape[1:] == (N_SHAPE_FEATURES,)
            else np.zeros(len(P), dtype=bool)
        )
        smooth = ProbabilitySmoother(rule.smooth_s)
        S = np.asarray(P, dtype=np.float64).copy()
        for i in np.flatnonzero(~skipped):
            S[i] = smooth.update(float(rec.times[i]), P[i])
        if memo is not None:
            memo[key] = (S, skipped)
    cand, conf = rule.candidates(S, classes)
    deb = rule.debouncer()
    deb.current = start
    out: list[str | None] = []
    for k, c, t, skip in zip(
        cand.tolist(), conf.tolist(), rec.times.tolist(), skipped.tolist(), strict=True
    ):
        if not skip:  # a skipped frame is as one not received: it neither breaks nor extends a run
            deb.update(classes[k] if k >= 0 else None, c, t)
        out.append(deb.current)
    return out, skipped


Predictions = list[tuple[Recording, NDArray[np.float64], tuple[str, ...]]]
"""Held-out class probabilities: (sequence, P (N, C), the model's classes) per sequence."""


def _score(
    preds: Predictions, rule: DecisionRule, memo: dict[Any, Any] | None = None
) -> dict[str, Any]:
    """:func:`_class_counts` and :func:`_reject_transitions` of held-out predictions."""
    return {
        "counts": _class_counts(preds, rule, memo),
        "transitions": _reject_transitions(preds, rule, memo),
    }


def _class_counts(
    preds: Predictions, rule: DecisionRule, memo: dict[Any, Any] | None = None
) -> dict[str, Counter[str]]:
    """Per output class: frames, raw and decided hits, frames without a decision.

    Frames before the first accepted label count as wrong for a gesture and as rejected for a
    reject shape (no gesture was emitted)."""
    counts: dict[str, Counter[str]] = defaultdict(Counter)
    for rec, P, classes in preds:
        if not len(P):
            continue
        labels, skipped = decided_labels(P, rec, classes, rule, memo=memo)
        c = counts[rec.label]
        c["frames"] += len(P)
        c["raw"] += int(np.sum(np.asarray(classes)[np.argmax(P, axis=1)] == rec.label))
        c["no_decision"] += int(skipped.sum())
        right = (None, REJECT) if rec.label == REJECT else (rec.label,)
        c["ok"] += sum(lab in right for lab, s in zip(labels, skipped, strict=True) if not s)
    return counts


def _reject_transitions(
    preds: Predictions, rule: DecisionRule, memo: dict[Any, Any] | None = None
) -> list[dict[str, Any]]:
    """Every state-machine transition or action that replaying each person's reject shapes
    causes, through seed 004's machine from each of its states (entered by G1, G2 or nothing
    held before)."""
    from sparsectl.plugins.grasp.gestures.fsm import ModeFSM

    transitions: list[dict[str, Any]] = []
    by_person: dict[str, Predictions] = defaultdict(list)
    for item in preds:
        if item[0].label == REJECT:
            by_person[item[0].person].append(item)
    for person, items in sorted(by_person.items()):
        for start in (None, "G1", "G2"):
            fsm = ModeFSM()
            if start is not None:
                fsm.step(0.0, start)
            n0 = len(fsm.transitions)
            t = 0.0
            for rec, P, classes in items:
                for lab in decided_labels(P, rec, classes, rule, start, memo)[0]:
                    t += 1 / 60
                    if lab is not None:
                        fsm.step(t, lab)
            for tr in fsm.transitions[n0:]:
                transitions.append({"person": person, "start": start or "", **tr.as_dict()})
    return transitions


def _accuracy(c: Counter[str]) -> float:
    """Share of the frames with a decision that were right."""
    return c["ok"] / max(c["frames"] - c["no_decision"], 1)


def select_decision(preds: Predictions, rules: Sequence[DecisionRule]) -> DecisionRule:
    """The rule that does best on held-out predictions, safety first: the fewest transitions
    caused by reject shapes, then reject shapes >= 0.95 rejected, then the highest accuracy
    of the worst gesture (the goals of issue 17); ties go to the earlier rule."""

    memo: dict[Any, Any] = {}

    def key(rule: DecisionRule) -> tuple[int, bool, float]:
        res = _score(preds, rule, memo)
        counts = res["counts"]
        worst = min((_accuracy(c) for lab, c in counts.items() if lab != REJECT), default=0.0)
        reject_ok = REJECT not in counts or _accuracy(counts[REJECT]) >= 0.95
        return len(res["transitions"]), not reject_ok, -worst

    return min(rules, key=key)


def _figures(
    counts: dict[str, Counter[str]],
    agreeing: dict[str, Counter[str]],
    per_person: dict[str, dict[str, Any]],
    transitions: list[dict[str, Any]],
) -> dict[str, Any]:
    """An evaluation's figures from its counts (:func:`_score`): per class on all sequences and
    on those the label audit does not list, per person, and the reject shapes' transitions."""
    return {
        "per_class": {
            lab: {
                "frames": c["frames"],
                "no_decision": c["no_decision"],
                "raw": round(c["raw"] / c["frames"], 4),
                "debounced": round(_accuracy(c), 4),
            }
            for lab, c in sorted(counts.items())
        },
        "device_agrees": {
            lab: {"frames": c["frames"], "debounced": round(_accuracy(c), 4)}
            for lab, c in sorted(agreeing.items())
        },
        "per_person": per_person,
        "fsm_transitions_from_reject_shapes": len(transitions),
        "fsm_transitions_by_person": dict(Counter(t["person"] for t in transitions)),
        "fsm_transition_examples": transitions[:10],
    }


def _summed_figures(
    folds: Iterable[tuple[str, Predictions, DecisionRule]], audit: Sequence[dict[str, Any]]
) -> dict[str, Any]:
    """:func:`_figures` of people scored one by one, each with its own rule, and summed: a
    sequence's counts are its own, so the whole is the sum of its people and nothing is
    replayed twice. ``folds``: (person, their held-out predictions, the rule) each."""
    counts: dict[str, Counter[str]] = defaultdict(Counter)
    agreeing: dict[str, Counter[str]] = defaultdict(Counter)  # label_audit's others
    transitions: list[dict[str, Any]] = []
    per_person: dict[str, dict[str, Any]] = {}
    for person, preds, rule in folds:
        res = _score(preds, rule)
        for lab, c in res["counts"].items():
            counts[lab].update(c)
        for lab, c in _class_counts(_uncontradicted(preds, audit), rule).items():
            agreeing[lab].update(c)
        transitions += res["transitions"]
        per_person[person] = {
            "rule": rule.as_dict(),
            **{lab: round(_accuracy(c), 4) for lab, c in sorted(res["counts"].items())},
        }
    return _figures(counts, agreeing, per_person, transitions)


def _uncontradicted(preds: Predictions, audit: Sequence[dict[str, Any]]) -> Predictions:
    """``preds`` without the sequences that the label audit lists."""
    listed = {(a["person"], a["recorded"]) for a in audit}
    return [it for it in preds if (it[0].person, it[0].source) not in listed]


def issue_goals(figures: dict[str, Any]) -> dict[str, bool]:
    """Issue 17's goals on an evaluation's figures: every gesture >= 0.90 of its frames after
    the decision, reject shapes >= 0.95 rejected, and no state-machine transition caused by
    one. A class without frames is not judged."""
    per = figures["per_class"]
    gestures = [v["debounced"] for k, v in per.items() if k != REJECT]
    return {
        "every_gesture_ge_0.90": bool(gestures) and min(gestures) >= 0.9,
        "reject_ge_0.95": per.get(REJECT, {}).get("debounced", 0.0) >= 0.95,
        "no_fsm_transition_from_reject": figures["fsm_transitions_from_reject_shapes"] == 0,
    }


def evaluate_model(
    model: GestureMLP,
    recordings: Sequence[Recording],
    rule: DecisionRule | None = None,
) -> dict[str, Any]:
    """A trained model's figures on labelled recordings, by person and class, with its own
    decision rule (``rule``: another; a model without one: :class:`DecisionRule`'s
    defaults), scored as :func:`leave_people_out` scores a fold. On people the model was
    not trained on, this is the estimate for new users; on its own training people, it is
    optimistic. The recordings must have the model's features (:func:`collect_recordings`
    with ``features: <model.features>``)."""
    rule = rule or model.decision or DecisionRule()
    preds: Predictions = [
        (r, model.predict_proba(r.X), model.classes_) for r in recordings if len(r.X)
    ]
    audit = label_audit(recordings, model.features)
    people = sorted({r.person for r, _, _ in preds})
    figures = _summed_figures(
        ((p, [it for it in preds if it[0].person == p], rule) for p in people), audit
    )
    return {
        "model": model.provenance.get("file", ""),
        "features": model.features,
        "decision": rule.as_dict(),
        "people": people,
        "label_audit": audit,
        **figures,
        "goals": issue_goals(figures),
    }


def evaluate_on_recordings(
    paths: Sequence[str | Path], config: str | Path | None = None, model: str | Path | None = None
) -> dict[str, Any]:
    """``leap-eval``: :func:`evaluate_model` of a saved model (None: the shipped one) on the
    labelled recordings under ``paths``, read with the class map and labels of ``config``
    (None: the config in the model's training report, so the shipped model reads recordings
    laid out as the data it was trained on). Says which of the recordings' people the model
    was trained on (from that report): their figures are not those of new users."""
    try:
        m = load_model(model)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    report = training_report(model)
    if config is not None:
        cfg = load_train_config(config)
    elif "config" in report:
        try:
            cfg = TrainConfig.model_validate(report["config"])
        except ValidationError:
            raise UserError(
                f"{report_path(model)}: its training config is not one this version reads: give "
                "the class map with --config"
            ) from None
    else:
        cfg = TrainConfig()
    recs, info = collect_recordings(paths, cfg.model_copy(update={"features": m.features}))
    if not any(len(r.X) for r in recs):
        raise UserError(
            "no labelled frames in the recordings: give the class map (--config) for their "
            f"labels {sorted(info['skipped_labels'])}"
        )
    res = evaluate_model(m, recs)
    # trained on: a person of the same name, or files with the same bytes under any path (a
    # person's own folder given, a copy renamed)
    known: dict[str, str] = report.get("file_sha256", {})
    seen = {h: person for h, person in info["file_sha256"].items() if h in known}
    by_name = set(report.get("people", ())) & set(res["people"])
    return {
        **res,
        "files": info["files"],
        "data_sha256": info["data_sha256"],
        "skipped_labels": info["skipped_labels"],
        "people_trained_on": sorted(by_name | set(seen.values())),
        "files_trained_on": len(seen),
        "trained_as": sorted(by_name | {known[h] for h in seen}),
    }


def leave_people_out(
    recordings: Sequence[Recording],
    cfg: TrainConfig,
    features: str,
    synthetic: Sequence[Recording] = (),
    people: Sequence[str] | None = None,
    nested: bool = True,
    cache: Cache | None = None,
) -> dict[str, Any]:
    """Train on all people but one (plus ``synthetic``), test on that one; every person once.

    The decision rule is chosen for each test person by an inner leave-people-out on the
    others (``nested``; the models trained without the test person and one more, from
    ``cfg.decision_grid``), never on the test person; ``nested=False`` uses ``cfg.decision``.
    Both with Leap's tracking failures counted (``without_check``: the frames are decided as
    any other) and as no decision (``with_check``: left out of the accuracies, counted).
    With all people tested, ``selected_on_all`` is the rule the same selection makes on every
    person's held-out predictions: the one to ship (``cfg.decision``). ``device_agrees`` gives
    the same figures without the sequences :func:`label_audit` lists (``label_audit``), to
    tell a classifier's misses from labels the device did not see. ``cache`` keeps the fold
    models (:func:`fit_model`).
    """
    from sparsectl.progress import progress

    all_people = sorted({r.person for r in recordings})
    people = all_people if people is None else list(people)
    models: dict[frozenset[str], GestureMLP] = {}
    pairs = {frozenset((p, q)) for p in people for q in all_people if q != p} if nested else ()
    audit = label_audit(recordings, features)
    out: dict[str, Any] = {
        "people": people,
        "folds": len(people),
        "nested": nested,
        "label_audit": audit,
    }
    with progress(total=len(people) + len(pairs), desc="leave-people-out fold models") as bar:

        def held_out(excluded: frozenset[str]) -> Predictions:
            if excluded not in models:
                train_set = [r for r in recordings if r.person not in excluded]
                models[excluded] = fit_model(train_set + list(synthetic), cfg, features, cache)
                bar.update()
            m = models[excluded]
            return [
                (r, m.predict_proba(r.X), m.classes_)
                for r in recordings
                if r.person in excluded and len(r.X)
            ]

        def rule_for(person: str, check: bool) -> DecisionRule:
            if not nested:
                return replace(cfg.decision.rule(), skip_tracking_failures=check)
            inner = [
                item
                for q in all_people
                if q != person
                for item in held_out(frozenset([person, q]))
                if item[0].person == q
            ]
            return select_decision(inner, cfg.decision_grid.rules(check))

        outer = {p: held_out(frozenset([p])) for p in people}
        for name, check in {"without_check": False, "with_check": True}.items():
            out[name] = _summed_figures(((p, outer[p], rule_for(p, check)) for p in people), audit)
            if people == all_people:
                every = [item for p in people for item in outer[p]]
                out[name]["selected_on_all"] = select_decision(
                    every, cfg.decision_grid.rules(check)
                ).as_dict()
    return out
