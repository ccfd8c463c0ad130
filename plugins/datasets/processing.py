"""Cleaning marker data: time ranges, dropout policies, resampling, labels, and the assembly of
a :class:`~sparsectl.types.PoseSequence` from a feature.

The order is fixed (and documented in docs/datasets.md): select markers -> time ranges ->
dropout policy -> resample -> labels -> feature. Interpolating before resampling means a gap
is bridged at the source rate, where its length in frames is what the user configured.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from sparsectl.errors import UserError
from sparsectl.plugin import PluginConfig
from sparsectl.plugins.datasets import features as feat
from sparsectl.plugins.datasets.markers import (
    HandFrameSpec,
    MarkerData,
    MarkerMap,
    builtin_map,
    concat,
    hand_frame,
)
from sparsectl.types import PoseSequence

BoolArray = NDArray[np.bool_]

DropoutPolicy = Literal["mask", "fill-default", "interpolate", "drop-frames"]
FeatureName = Literal["markers", "fingertips", "central-moments", "windowed", "joint-angles"]


class LabelRange(BaseModel):
    """Frames with ``start_s <= t < end_s`` get ``label``."""

    model_config = ConfigDict(extra="forbid")

    start_s: float = Field(description="Start of the range (s, inclusive).")
    end_s: float = Field(description="End of the range (s, exclusive).")
    label: str = Field(min_length=1, description="Motion name for these frames.")

    @model_validator(mode="after")
    def _ordered(self) -> LabelRange:
        if self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be after start_s ({self.start_s})")
        return self


class TimeRange(BaseModel):
    """A time window to keep, in seconds of the recording's own clock."""

    model_config = ConfigDict(extra="forbid")

    start_s: float = Field(description="First time kept (s, inclusive).")
    end_s: float = Field(description="Last time kept (s, exclusive).")

    @model_validator(mode="after")
    def _ordered(self) -> TimeRange:
        if self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be after start_s ({self.start_s})")
        return self


class MocapOptions(PluginConfig):
    """Processing options shared by every dataset of this family (loaders and generator)."""

    marker_map: str | MarkerMap | None = Field(
        default=None,
        description="Which marker is which: a built-in map name ('seed25', 'pillow21'), a "
        "YAML file holding a map, an inline map, or null to pick the built-in map whose "
        "markers the data has.",
    )
    feature: FeatureName | None = Field(
        default=None,
        description="Pose feature: 'markers' (3 per marker), 'fingertips' (tips in the hand "
        "frame, seed 000), 'central-moments' (seed 001), 'windowed' (w frames of "
        "window_of), 'joint-angles' (only where the source has them); null: 'joint-angles' "
        "for data with joint angles and no markers, else 'fingertips'.",
    )
    fingertip_digits: list[Literal["thumb", "index", "middle", "ring", "little"]] = Field(
        default_factory=lambda: ["thumb", "index", "middle", "ring"],  # type: ignore[arg-type]
        min_length=1,
        description="Digits of the fingertip feature (seed 000: thumb and three fingers).",
    )
    hand_frame: Literal["markers", "rigid-fit"] = Field(
        default="markers",
        description="Fingertips: the hand frame from the map's frame markers (all must be "
        "seen), or fitted to any 3+ seen rigid palm markers ('rigid-fit', robust to dropout).",
    )
    moment_order: int = Field(
        default=16,
        ge=1,
        le=32,
        description="Central moments: exponents 0..order-1 per axis (order**3 features).",
    )
    moment_normalize: Literal["root", "none"] = Field(
        default="root", description="Central moments: 'root' turns each into a length (m)."
    )
    min_visible: int = Field(
        default=3, ge=1, description="Central moments: fewest seen markers for a valid frame."
    )
    window: int = Field(default=10, ge=1, le=1000, description="Windowed: frames per window.")
    window_of: Literal["markers", "fingertips", "central-moments", "joint-angles"] = Field(
        default="fingertips", description="Windowed: the per-frame feature that is windowed."
    )
    dropout: DropoutPolicy = Field(
        default="mask",
        description="Missing markers: 'mask' (frame marked invalid), 'fill-default' (seed 001: "
        "a default location while occluded), 'interpolate' (gaps up to max_gap frames), "
        "'drop-frames' (remove frames with a missing marker).",
    )
    fill_default: Literal["mean", "hand", "origin"] = Field(
        default="mean",
        description="fill-default: the marker's mean seen position ('mean'), its mean place "
        "in the hand frame carried by the current hand pose ('hand'), or the lab origin.",
    )
    max_gap: int = Field(
        default=10, ge=1, description="interpolate: longest gap (frames) that is bridged."
    )
    resample_hz: float | None = Field(
        default=None, gt=0, le=10000, description="Resample to this rate (Hz); null keeps it."
    )
    every: int = Field(
        default=1,
        ge=1,
        le=10000,
        description="Keep every N-th frame of each segment (after resampling; 1 keeps all).",
    )
    expected_rate_hz: float | None = Field(
        default=None,
        gt=0,
        description="The rate the data must have (Hz): a mismatch is an error, not a guess.",
    )
    time_ranges: list[TimeRange] = Field(
        default_factory=list, description="Keep only frames inside these ranges (none: all)."
    )
    labels: list[LabelRange] = Field(
        default_factory=list,
        description="Per-frame labels from time ranges (override labels from the file).",
    )

    def resolved_feature(self, data: MarkerData) -> str:
        """The feature to compute: the configured one, or the default that fits the data."""
        if self.feature is not None:
            return self.feature
        if data.positions.shape[1] == 0 and "joint_angles" in data.frame_arrays:
            return "joint-angles"
        return "fingertips"

    def resolved_map(self, data: MarkerData, base_dir: str | Path | None = None) -> MarkerMap:
        """The marker map to use for this data (an error lists what the file has).

        A map file's relative path starts at ``base_dir`` (the run's) when given.
        """
        m = self.marker_map
        if isinstance(m, str) and m.lower().endswith((".yaml", ".yml")):
            path = Path(m).expanduser()
            if not path.is_absolute() and base_dir is not None:
                path = Path(base_dir) / path
            return load_map_file(str(path))
        if isinstance(m, str):
            return builtin_map(m)
        if isinstance(m, MarkerMap):
            return m
        from sparsectl.plugins.datasets.markers import guess_map

        guessed = guess_map(data.names)
        if guessed is None:
            raise UserError(
                f"{data.source}: no built-in marker map fits its markers ({', '.join(data.names)});"
                " give marker_map in the config"
            )
        return guessed


def load_map_file(path: str) -> MarkerMap:
    """A marker map from a YAML file (the same keys as an inline map)."""
    from sparsectl.config import ConfigError, load_settings

    p = Path(path).expanduser()
    if not p.is_file():
        raise UserError(f"{p}: no such marker map file")
    try:
        return load_settings(p, MarkerMap)
    except ConfigError as exc:  # one line: the file, line and field
        raise UserError(f"marker map {str(exc).splitlines()[0]}") from None


# --------------------------------------------------------------------------- steps


def select_time(data: MarkerData, ranges: list[TimeRange]) -> MarkerData:
    """Keep the frames inside any of the ranges."""
    if not ranges:
        return data
    keep = np.zeros(data.n_frames, bool)
    for r in ranges:
        keep |= (data.times >= r.start_s) & (data.times < r.end_s)
    if not keep.any():
        raise UserError(
            f"{data.source}: no frames in time_ranges (the data spans "
            f"{data.times[0]:.3f}-{data.times[-1]:.3f} s)"
        )
    return data.take(keep)


def gaps(valid: BoolArray) -> list[tuple[int, int]]:
    """Runs of False in a 1-D bool array as (start, stop) index pairs."""
    v = np.concatenate([[True], np.asarray(valid, bool), [True]])
    d = np.diff(v.astype(np.int8))
    starts = np.flatnonzero(d == -1)
    stops = np.flatnonzero(d == 1)
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


def longest_gap(valid: BoolArray) -> int:
    """Length in frames of the longest run of missing samples."""
    return max((b - a for a, b in gaps(valid)), default=0)


def interpolate_gaps(data: MarkerData, max_gap: int) -> MarkerData:
    """Linearly bridge interior gaps of at most ``max_gap`` frames, per marker.

    Gaps at the start or the end of a segment, and longer gaps, stay missing (nothing to
    interpolate between, or too long to trust a straight line): no line crosses a segment
    boundary.
    """
    pos = data.positions.copy()
    valid = data.valid
    t = data.times
    seg = np.asarray(data.segments)
    filled = 0
    for m in range(pos.shape[1]):
        for a, b in gaps(valid[:, m]):
            if a == 0 or b == len(t) or b - a > max_gap or seg[a - 1] != seg[b]:
                continue
            w = ((t[a:b] - t[a - 1]) / (t[b] - t[a - 1]))[:, None]
            pos[a:b, m] = (1 - w) * pos[a - 1, m] + w * pos[b, m]
            filled += b - a
    meta = {**data.meta, "interpolated_samples": filled}
    return replace(data, positions=pos, meta=meta)


def fill_default(data: MarkerData, how: str, frame: HandFrameSpec | None = None) -> MarkerData:
    """Put each missing sample at a default location (seed 001).

    ``how``: ``"mean"`` the marker's mean seen position in the lab; ``"origin"`` the lab
    origin; ``"hand"`` the marker's mean position in the hand frame, placed by the hand frame
    of the current frame (so the default moves with the hand), falling back to ``"mean"``
    where the frame markers are missing too.
    """
    pos = data.positions.copy()
    missing = ~data.valid
    origin = rot = None
    if how == "hand":
        if frame is None:
            raise ValueError("fill_default 'hand' needs the marker map's hand frame")
        origin, rot = hand_frame(data.positions, data.names, frame)
    for m in range(pos.shape[1]):
        gone = missing[:, m]
        if not gone.any():
            continue
        if how == "origin" or gone.all():
            pos[gone, m] = 0.0
            continue
        mean = np.nanmean(pos[~gone, m], axis=0)
        pos[gone, m] = mean
        if how == "hand" and origin is not None and rot is not None:
            local = np.einsum("nji,nj->ni", rot, data.positions[:, m] - origin)
            ok_local = np.isfinite(local).all(axis=1)
            if not ok_local.any():
                continue
            mean_local = local[ok_local].mean(axis=0)
            placed = origin + np.einsum("nij,j->ni", rot, mean_local)
            use = gone & np.isfinite(placed).all(axis=1)
            pos[use, m] = placed[use]
    meta = {**data.meta, "filled_samples": int(missing.sum())}
    return replace(data, positions=pos, meta=meta)


def resample(data: MarkerData, rate_hz: float) -> MarkerData:
    """Linear resampling to ``rate_hz`` on [t0, t_end] of every segment (its own clock).

    A new sample is missing when either original neighbour is missing; labels and string side
    arrays take the previous original frame's value. Nothing is interpolated across segments.
    """
    if len(data.segment_bounds()) > 1:
        return concat([_resample_one(part, rate_hz) for part in data.split()])
    return _resample_one(data, rate_hz)


def _resample_one(data: MarkerData, rate_hz: float) -> MarkerData:
    if data.n_frames < 2:
        return replace(data, rate_hz=rate_hz)
    t = data.times
    new_t = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1) / rate_hz
    hi = np.clip(np.searchsorted(t, new_t, side="right"), 1, len(t) - 1)
    lo = hi - 1
    span = t[hi] - t[lo]
    w = np.where(span > 0, (new_t - t[lo]) / np.where(span > 0, span, 1.0), 0.0)
    exact_lo = w <= 1e-12
    exact_hi = w >= 1.0 - 1e-12

    def lerp(arr: np.ndarray) -> np.ndarray:
        shape = (-1,) + (1,) * (arr.ndim - 1)
        ww = w.reshape(shape)
        a, b = arr[lo], arr[hi]
        # NaN at a neighbour makes the sample NaN (missing) unless it sits exactly on one
        out = (1 - ww) * a + ww * b
        out = np.where(exact_hi.reshape(shape), b, out)
        return np.where(exact_lo.reshape(shape), a, out)

    pos = lerp(data.positions)
    assert data.labels is not None
    frames: dict[str, np.ndarray] = {}
    for key, arr in data.frame_arrays.items():
        arr = np.asarray(arr)
        frames[key] = lerp(arr.astype(np.float64)) if arr.dtype.kind in "fiu" else arr[lo]
    meta = {**data.meta, "resampled_from_hz": data.rate_hz}
    return replace(
        data,
        times=new_t,
        positions=pos,
        rate_hz=float(rate_hz),
        labels=data.labels[lo],
        frame_arrays=frames,
        meta=meta,
        segments=np.asarray(data.segments)[lo],
    )


def keep_every(data: MarkerData, every: int) -> MarkerData:
    """Every ``every``-th frame of each segment, counted from the segment's first frame."""
    if every == 1:
        return data
    parts = [np.arange(a, b, every) for a, b in data.segment_bounds()]
    out = data.take(np.concatenate(parts) if parts else np.zeros(0, np.intp))
    return replace(
        out,
        rate_hz=data.rate_hz / every,
        meta={**data.meta, "every": every, "rate_before_every_hz": data.rate_hz},
    )


def apply_labels(data: MarkerData, ranges: list[LabelRange]) -> MarkerData:
    """Labels from time ranges (later ranges win where they overlap)."""
    if not ranges:
        return data
    assert data.labels is not None
    labels = np.asarray(data.labels, dtype=object).copy()
    for r in ranges:
        labels[(data.times >= r.start_s) & (data.times < r.end_s)] = r.label
    return replace(data, labels=labels.astype(str))


def check_rate(data: MarkerData, expected: float | None) -> None:
    """UserError when the data's rate differs from the configured one by more than 0.5 %."""
    if expected is None:
        return
    if abs(data.rate_hz - expected) > 0.005 * expected:
        raise UserError(
            f"{data.source}: rate mismatch: the data is at {data.rate_hz:g} Hz but the config "
            f"expects {expected:g} Hz (set resample_hz to convert, or fix expected_rate_hz)"
        )


def _uses_joints_only(feature: str, options: MocapOptions) -> bool:
    return feature == "joint-angles" or (
        feature == "windowed" and options.window_of == "joint-angles"
    )


def prepare(
    data: MarkerData, options: MocapOptions, base_dir: str | Path | None = None
) -> tuple[MarkerData, MarkerMap | None]:
    """Markers of the map -> time ranges -> dropout policy -> resampling -> every -> labels.

    Data without markers (a joint-angle CSV) has no map; only joint-angle features apply.
    Every step works within segments (each keeps its own clock).
    """
    check_rate(data, options.expected_rate_hz)
    mmap: MarkerMap | None = None
    if data.positions.shape[1] == 0:
        if not _uses_joints_only(options.resolved_feature(data), options):
            raise UserError(
                f"{data.source}: the data has no marker columns; use feature: joint-angles "
                "(with joint_columns) or name the marker columns"
            )
    else:
        mmap = options.resolved_map(data, base_dir)
        data.require(mmap.required(), what=f"marker map {mmap.name!r}")
        data = data.select_markers(mmap.required())
    data = select_time(data, options.time_ranges)
    if options.dropout == "interpolate":
        data = interpolate_gaps(data, options.max_gap)
    elif options.dropout == "fill-default":
        data = fill_default(data, options.fill_default, mmap.frame if mmap else None)
    if options.resample_hz is not None:
        data = resample(data, options.resample_hz)
    data = keep_every(data, options.every)
    data = apply_labels(data, options.labels)
    if options.dropout == "drop-frames":
        data = data.take(np.asarray(data.valid.all(axis=1), dtype=bool))
        if data.n_frames == 0:
            raise UserError(f"{data.source}: drop-frames left no frame (every frame misses one)")
    return data, mmap


def compute_feature(
    data: MarkerData, mmap: MarkerMap | None, options: MocapOptions, which: str | None = None
) -> tuple[np.ndarray, BoolArray, tuple[str, ...]]:
    """The configured feature of prepared data: (N', D) values, (N',) validity, names."""
    which = which or options.resolved_feature(data)
    if mmap is None and which not in ("joint-angles", "windowed"):
        raise UserError(f"{data.source}: feature {which!r} needs markers")
    if which == "markers":
        assert mmap is not None
        names = tuple(mmap.hand_markers())
        sub = data.select_markers(names)
        return feat.marker_features(sub.positions, sub.names)
    if which == "fingertips":
        assert mmap is not None
        try:
            tips = {d: mmap.tip(d) for d in options.fingertip_digits}
        except UserError as exc:
            raise UserError(f"{data.source}: {exc} (fingertip_digits asks for it)") from None
        rigid = mmap.rigid_markers() if options.hand_frame == "rigid-fit" else None
        return feat.fingertip_features(
            data.positions, data.names, {str(k): v for k, v in tips.items()}, mmap.frame, rigid
        )
    if which == "central-moments":
        assert mmap is not None
        sub = data.select_markers(tuple(mmap.hand_markers()))
        return feat.central_moments(
            sub.positions, options.moment_order, options.min_visible, options.moment_normalize
        )
    if which == "joint-angles":
        q = data.frame_arrays.get("joint_angles")
        if q is None:
            raise UserError(
                f"{data.source}: feature 'joint-angles' needs joint angles in the data "
                "(synthetic-hand, a CSV's joint_columns, or an npz 'joint_angles' array)"
            )
        names = tuple(str(n) for n in data.meta.get("joint_names", ()))
        q = np.asarray(q, dtype=np.float64)
        if len(names) != q.shape[1]:
            names = tuple(f"q{i}" for i in range(q.shape[1]))
        return q, np.isfinite(q).all(axis=1), names
    if which == "windowed":
        base, ok, names = compute_feature(data, mmap, options, options.window_of)
        values, valid, cols = feat.windowed(base, ok, names, options.window)
        if options.window > 1 and len(values):
            # a window must cover consecutive frames: after drop-frames or time_ranges a jump
            # in time inside it would glue unrelated poses together
            # (and never across a segment boundary, where the clock may restart)
            seg = np.asarray(data.segments)
            dt = np.diff(data.times)
            step = (dt > 0) & (dt < 1.5 / data.rate_hz) & (seg[1:] == seg[:-1])
            from numpy.lib.stride_tricks import sliding_window_view

            valid = valid & sliding_window_view(step, options.window - 1).all(axis=1)
        return values, valid, cols
    raise UserError(f"unknown feature {which!r}")  # pragma: no cover - Literal guards it


SEGMENT_GAP_STEPS = 10
"""A sequence's times increase across segments: each segment after the first is shifted to
start this many frame steps after the previous one ends (each keeps its own clock in
``meta["segment_time"]``), so a time-gap test (a step over 3 median steps) also sees it."""


def sequence_times(data: MarkerData) -> NDArray[np.float64]:
    """Strictly increasing times over all segments (later segments shifted, see above)."""
    times = np.array(data.times, dtype=np.float64)
    gap = SEGMENT_GAP_STEPS / data.rate_hz
    for k, (a, b) in enumerate(data.segment_bounds()):
        if k:
            times[a:b] += max(0.0, times[a - 1] + gap - float(data.times[a]))
    return times


def segment_table(data: MarkerData, valid: BoolArray) -> list[dict[str, Any]]:
    """Per segment: id, first frame, frames, valid frames and the facts known about it."""
    info = data.meta.get("segment_info", {})
    return [
        {
            "id": int(data.segments[a]),  # type: ignore[index]
            "start": a,
            "frames": b - a,
            "valid": int(np.count_nonzero(valid[a:b])),
            **info.get(int(data.segments[a]), {}),  # type: ignore[index]
        }
        for a, b in data.segment_bounds()
    ]


def to_sequence(
    data: MarkerData, options: MocapOptions, base_dir: str | Path | None = None
) -> PoseSequence:
    """Prepare the data and compute the feature: the PoseSequence an embedder fits."""
    data, mmap = prepare(data, options, base_dir)
    values, valid, names = compute_feature(data, mmap, options)
    n = len(values)
    # windowed features start at frame i and cover i..i+w-1: keep frame i's time and label
    full = data
    data = data.take(np.arange(n))
    times = sequence_times(data)
    assert data.labels is not None
    labels = data.labels
    # values stay NaN where a marker they need was missing: a consumer that ignores the mask
    # fails loudly instead of fitting made-up numbers
    meta: dict[str, Any] = {
        **data.meta,
        "source": data.source,
        "rate_hz": data.rate_hz,
        "marker_names": data.names,
        "marker_map": mmap.name if mmap is not None else None,
        "feature": options.resolved_feature(data),
        "dropout": options.dropout,
        "segments": segment_table(data, valid),
        "segment_time": data.times,
        "markers": full.positions,
        "marker_valid": full.valid,
    }
    for key, arr in data.frame_arrays.items():
        meta[key] = np.asarray(arr)[:n]
    meta.pop("segment_info", None)  # now in meta["segments"]
    return PoseSequence(
        poses=values,
        times=times,
        mask=valid,
        labels=labels,
        feature_names=names,
        meta=meta,
        segments=data.segments,
    )
