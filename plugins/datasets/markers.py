"""Marker trajectories in memory, and the marker maps that say which marker is which.

:class:`MarkerData` is what every loader produces and every processing step consumes: times
(N,), positions (N, M, 3) in metres with NaN where a marker is missing, marker names, the rate,
optional per-frame labels, and per-frame side arrays (ground truth of the synthetic generator)
that resampling and selection carry along.

:class:`MarkerMap` names the roles of the markers: per digit its ``tip``, ``middle`` and
``knuckle`` markers (plus extra ones), the back of the hand, the forearm, and which markers span
the hand's local frame. Two maps ship: ``seed25`` (the 25-marker layout of seeds 000/001, also
what ``synthetic-hand`` writes) and ``pillow21`` (the Qualisys recording in
``shared/data/hand_mocap_pillow_grasp``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from sparsectl.errors import UserError

FloatArray = NDArray[np.float64]
DigitName = Literal["thumb", "index", "middle", "ring", "little"]
DIGIT_ORDER: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")


@dataclass(frozen=True)
class MarkerData:
    """Marker trajectories.

    Attributes
    ----------
    times : (N,) seconds, increasing within each segment (each segment keeps its own clock:
        a trial's or file's times may restart).
    positions : (N, M, 3) metres; NaN where the marker is missing.
    names : M marker names.
    rate_hz : nominal sampling rate.
    source : where the data came from (a path or a generator name), for error messages.
    labels : (N,) str motion labels ('' where unknown).
    frame_arrays : per-frame side arrays (first axis N) carried through selection/resampling.
    meta : anything else known about the source.
    segments : (N,) int segment (trial, file) ids, one contiguous run per segment; None: one.
        ``meta["segment_info"]`` may map a segment id to facts about it (file, trial values).
    """

    times: FloatArray
    positions: FloatArray
    names: tuple[str, ...]
    rate_hz: float
    source: str = ""
    labels: NDArray[np.str_] | None = None
    frame_arrays: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    segments: NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float64)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise ValueError(
                f"{self.source}: positions must be (frames, markers, 3), got {pos.shape}"
            )
        n = pos.shape[0]
        times = np.asarray(self.times, dtype=np.float64)
        if times.shape != (n,):
            raise ValueError(f"{self.source}: {times.shape[0]} times for {n} frames")
        if len(self.names) != pos.shape[1]:
            raise ValueError(f"{self.source}: {len(self.names)} names for {pos.shape[1]} markers")
        labels = np.full(n, "", dtype="<U1") if self.labels is None else np.asarray(self.labels)
        if labels.shape != (n,):
            raise ValueError(f"{self.source}: labels must have one entry per frame")
        for key, arr in self.frame_arrays.items():
            if np.asarray(arr).shape[:1] != (n,):
                raise ValueError(f"{self.source}: frame array {key!r} does not have {n} rows")
        seg = np.zeros(n, np.int64) if self.segments is None else np.asarray(self.segments)
        if seg.shape != (n,):
            raise ValueError(f"{self.source}: segments must have one entry per frame")
        object.__setattr__(self, "segments", seg.astype(np.int64))
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "labels", labels.astype(str))
        object.__setattr__(self, "names", tuple(self.names))

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def valid(self) -> NDArray[np.bool_]:
        """(N, M) True where the marker was seen."""
        return np.asarray(~np.isnan(self.positions).any(axis=2))

    @property
    def duration_s(self) -> float:
        """Recorded time: the sum of every segment's duration."""
        return float(sum(self.times[b - 1] - self.times[a] for a, b in self.segment_bounds()))

    def segment_bounds(self) -> list[tuple[int, int]]:
        """(start, stop) frame indices of each segment, in order."""
        assert self.segments is not None
        cut = np.flatnonzero(np.diff(self.segments)) + 1
        edges = [0, *cut.tolist(), self.n_frames]
        return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]

    def split(self) -> list[MarkerData]:
        """One MarkerData per segment (for steps that must not cross a segment boundary)."""
        return [self.take(np.arange(a, b)) for a, b in self.segment_bounds()]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def require(self, names: list[str] | tuple[str, ...], what: str = "marker map") -> None:
        """Raise a UserError naming the file, the missing markers and the ones it has."""
        missing = [n for n in names if n not in self.names]
        if missing:
            raise UserError(
                f"{self.source}: {what} names marker(s) {', '.join(missing)} that the file lacks; "
                f"it has: {', '.join(self.names)}"
            )

    def select_markers(self, names: list[str] | tuple[str, ...]) -> MarkerData:
        """A copy with only the named markers, in that order."""
        self.require(names)
        idx = [self.index(n) for n in names]
        return replace(self, positions=self.positions[:, idx], names=tuple(names))

    def take(self, frames: NDArray[np.intp] | NDArray[np.bool_]) -> MarkerData:
        """A copy with only the given frames (indices or a boolean mask)."""
        assert self.labels is not None
        return replace(
            self,
            times=self.times[frames],
            positions=self.positions[frames],
            labels=self.labels[frames],
            frame_arrays={k: np.asarray(v)[frames] for k, v in self.frame_arrays.items()},
            segments=np.asarray(self.segments)[frames],
        )


def concat(parts: list[MarkerData], source: str | None = None) -> MarkerData:
    """Frames of several MarkerData one after another (same markers, rate and side arrays).

    Segment ids are kept as they are when they already differ between parts; parts whose ids
    collide (e.g. two files that each start at segment 0) are renumbered so that every part's
    segments stay their own.
    """
    if not parts:
        raise ValueError("concat needs at least one part")
    first = parts[0]
    src = source if source is not None else first.source
    for p in parts[1:]:
        if p.names != first.names:
            raise UserError(
                f"{p.source}: its markers ({', '.join(p.names) or 'none'}) differ from "
                f"{first.source}'s ({', '.join(first.names) or 'none'})"
            )
        if abs(p.rate_hz - first.rate_hz) > 1e-9 * first.rate_hz:
            raise UserError(
                f"{p.source}: rate {p.rate_hz:g} Hz differs from {first.source}'s "
                f"{first.rate_hz:g} Hz (set resample_hz to bring the files to one rate)"
            )
        if tuple(p.meta.get("joint_names", ())) != tuple(first.meta.get("joint_names", ())):
            raise UserError(
                f"{p.source}: its joints ({', '.join(p.meta.get('joint_names', ())) or 'none'}) "
                f"differ from {first.source}'s "
                f"({', '.join(first.meta.get('joint_names', ())) or 'none'})"
            )
        if set(p.frame_arrays) != set(first.frame_arrays):
            raise UserError(
                f"{p.source}: its per-frame arrays ({', '.join(sorted(p.frame_arrays))}) differ "
                f"from {first.source}'s ({', '.join(sorted(first.frame_arrays))})"
            )
        for k, arr in p.frame_arrays.items():
            if np.shape(arr)[1:] != np.shape(first.frame_arrays[k])[1:]:
                raise UserError(
                    f"{p.source}: its {k!r} is {np.shape(arr)[1:]} per frame, "
                    f"{first.source}'s {np.shape(first.frame_arrays[k])[1:]}"
                )
    segs: list[np.ndarray] = []
    info: dict[int, dict[str, Any]] = {}
    nxt = 0
    for p in parts:
        s = np.asarray(p.segments)
        shift = nxt - int(s.min()) if s.size and s.min() < nxt else 0
        for old, facts in p.meta.get("segment_info", {}).items():
            info[int(old) + shift] = facts
        if s.size:
            s = s + shift
            nxt = int(s.max()) + 1
        segs.append(s)
    assert all(p.labels is not None for p in parts)
    return MarkerData(
        times=np.concatenate([p.times for p in parts]),
        positions=np.concatenate([p.positions for p in parts]),
        names=first.names,
        rate_hz=first.rate_hz,
        source=src,
        labels=np.concatenate([np.asarray(p.labels, dtype=str) for p in parts]),
        frame_arrays={
            k: np.concatenate([np.asarray(p.frame_arrays[k]) for p in parts])
            for k in first.frame_arrays
        },
        meta={**first.meta, "segment_info": info},
        segments=np.concatenate(segs) if segs else None,
    )


# --------------------------------------------------------------------------- marker maps


class DigitMarkers(BaseModel):
    """The markers on one digit (names as in the file)."""

    model_config = ConfigDict(extra="forbid")

    tip: str | None = Field(default=None, description="Marker nearest the fingertip (nail).")
    middle: str | None = Field(default=None, description="Marker on a middle joint of the digit.")
    knuckle: str | None = Field(default=None, description="Marker on the digit's base joint.")
    extra: list[str] = Field(default_factory=list, description="Further markers on the digit.")

    def all(self) -> list[str]:
        return [m for m in (self.knuckle, self.middle, *self.extra, self.tip) if m]


class HandFrameSpec(BaseModel):
    """How the hand's local frame is built from markers (each entry: the mean of those markers).

    Origin at ``origin``; x towards ``distal``; y towards ``radial`` (the thumb side), made
    orthogonal to x; z = x cross y (out of the back of a right hand).
    """

    model_config = ConfigDict(extra="forbid")

    origin: list[str] = Field(min_length=1, description="Markers whose mean is the origin.")
    distal: list[str] = Field(min_length=1, description="Markers whose mean gives +x (distal).")
    radial: list[str] = Field(min_length=1, description="Markers whose mean gives +y (radial).")

    def markers(self) -> list[str]:
        return list(dict.fromkeys(self.origin + self.distal + self.radial))


class MarkerMap(BaseModel):
    """Which marker is which: digits, back of the hand, forearm, and the hand frame."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(default="custom", description="A name for the map (for messages).")
    digits: dict[DigitName, DigitMarkers] = Field(description="Markers per digit.")
    back_of_hand: list[str] = Field(default_factory=list, description="Markers on the back.")
    forearm: list[str] = Field(default_factory=list, description="Markers on the forearm.")
    frame: HandFrameSpec = Field(description="Markers spanning the hand's local frame.")
    rigid: list[str] = Field(
        default_factory=list,
        description="Markers fixed to the palm's rigid body (back of hand, finger knuckles): "
        "with hand_frame 'rigid-fit' the frame is fitted to any 3 or more of them that are "
        "seen (empty: the frame markers and the back of the hand).",
    )

    @model_validator(mode="after")
    def _unique(self) -> MarkerMap:
        names = self.hand_markers()
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"marker(s) {', '.join(dup)} appear in the map more than once")
        return self

    def hand_markers(self) -> list[str]:
        """Every marker of the map, digits (thumb..little) then back of hand then forearm."""
        out: list[str] = []
        for d in DIGIT_ORDER:
            if d in self.digits:
                out.extend(self.digits[d].all())
        return out + list(self.back_of_hand) + list(self.forearm)

    def required(self) -> list[str]:
        """Markers the file must have: the map's markers plus the frame's and rigid ones."""
        return list(
            dict.fromkeys(self.hand_markers() + self.frame.markers() + self.rigid_markers())
        )

    def rigid_markers(self) -> list[str]:
        """The markers on the palm's rigid body (default: frame + back-of-hand markers)."""
        if self.rigid:
            return list(self.rigid)
        return list(dict.fromkeys(self.frame.markers() + list(self.back_of_hand)))

    def tip(self, digit: str) -> str:
        d = self.digits.get(digit)  # type: ignore[call-overload]
        if d is None or d.tip is None:
            raise UserError(f"marker map {self.name!r} has no tip marker for the {digit}")
        return str(d.tip)


def _seed25() -> MarkerMap:
    from sparsectl.plugins.datasets import hand_model as hm

    digits = {}
    for d in DIGIT_ORDER:
        base, mid, inner, tip = hm.DIGIT_MARKERS[d]
        digits[d] = DigitMarkers(tip=tip, middle=mid, knuckle=base, extra=[inner])
    return MarkerMap(
        name="seed25",
        digits=digits,
        back_of_hand=list(hm.HAND_MARKERS),
        forearm=list(hm.FOREARM_MARKERS),
        # The two base-of-hand markers and the index/little knuckles sit on the rigid
        # metacarpals, so the frame does not move with finger flexion.
        frame=HandFrameSpec(
            origin=["hand_radial", "hand_ulnar"],
            distal=["index_mcp", "little_mcp"],
            radial=["hand_radial", "index_mcp"],
        ),
        rigid=["hand_radial", "hand_ulnar", "index_mcp", "middle_mcp", "ring_mcp", "little_mcp"],
    )


def _pillow21() -> MarkerMap:
    # hand_top sits near the knuckles (about 76 mm from index_middle and little_middle);
    # hand_left and hand_right are 32 mm apart at the wrist, hand_left on the thumb side
    # (96 mm from thumb_middle against 117 mm for hand_right): measured on the recording.
    digits = {d: DigitMarkers(tip=f"{d}_tip", middle=f"{d}_middle") for d in DIGIT_ORDER}
    return MarkerMap(
        name="pillow21",
        digits=digits,
        back_of_hand=["hand_top", "hand_left", "hand_right"],
        forearm=["right_elbow"],
        frame=HandFrameSpec(
            origin=["hand_left", "hand_right"], distal=["hand_top"], radial=["hand_left"]
        ),
    )


BUILTIN_MAPS = {"seed25": _seed25, "pillow21": _pillow21}


def builtin_map(name: str) -> MarkerMap:
    """A ready marker map by name (``seed25`` or ``pillow21``)."""
    try:
        return BUILTIN_MAPS[name]()
    except KeyError:
        raise UserError(
            f"unknown marker map {name!r} (built-in: {', '.join(BUILTIN_MAPS)})"
        ) from None


def guess_map(names: tuple[str, ...] | list[str]) -> MarkerMap | None:
    """The built-in map whose markers the file has, or None."""
    for key in BUILTIN_MAPS:
        m = builtin_map(key)
        if all(n in names for n in m.required()):
            return m
    return None


def hand_frame(
    positions: FloatArray, names: tuple[str, ...], spec: HandFrameSpec
) -> tuple[FloatArray, FloatArray]:
    """Per-frame hand frame from marker positions (N, M, 3).

    Returns
    -------
    origin : (N, 3)
    rotation : (N, 3, 3) whose columns are the hand's x, y, z axes in the lab frame
        (NaN where a frame marker is missing or the markers are collinear).
    """
    idx = {n: i for i, n in enumerate(names)}

    def mean(group: list[str]) -> FloatArray:
        return positions[:, [idx[n] for n in group]].mean(axis=1)

    o = mean(spec.origin)
    x = mean(spec.distal) - o
    y = mean(spec.radial) - o
    with np.errstate(invalid="ignore", divide="ignore"):
        x = x / np.linalg.norm(x, axis=1, keepdims=True)
        y = y - np.sum(y * x, axis=1, keepdims=True) * x
        ny = np.linalg.norm(y, axis=1, keepdims=True)
        y = np.where(ny > 1e-9, y / ny, np.nan)
    z = np.cross(x, y)
    return o, np.stack([x, y, z], axis=2)


def rigid_hand_frame(
    positions: FloatArray,
    names: tuple[str, ...],
    spec: HandFrameSpec,
    rigid: list[str],
    min_markers: int = 3,
) -> tuple[FloatArray, FloatArray]:
    """The hand frame fitted to whichever rigid palm markers are seen (Kabsch, per frame).

    The rigid markers' layout in the hand frame is learned from the frames where
    :func:`hand_frame` works (median local position of each); then every frame with at least
    ``min_markers`` of them seen gets the least-squares rotation and origin mapping that layout
    onto the seen markers. Where the plain frame is defined and noise-free the result equals it;
    where a frame marker is missing it still gives a frame.

    Returns origin (N, 3) and rotation (N, 3, 3) like :func:`hand_frame` (NaN where fewer than
    ``min_markers`` rigid markers are seen or the layout cannot be learned).
    """
    n = positions.shape[0]
    o, r = hand_frame(positions, names, spec)
    idx = [names.index(m) for m in rigid]
    pts = positions[:, idx]  # (N, K, 3)
    ok_frame = np.isfinite(o).all(axis=1) & np.isfinite(r).all(axis=(1, 2))
    local = np.einsum("nji,nkj->nki", r[ok_frame], pts[ok_frame] - o[ok_frame, None, :])
    if not ok_frame.any():
        return np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan)
    with np.errstate(invalid="ignore"):
        layout = np.nanmedian(local, axis=0)  # (K, 3)
    seen = np.isfinite(pts).all(axis=2) & np.isfinite(layout).all(axis=1)[None, :]
    w = seen.astype(np.float64)
    count = w.sum(axis=1)
    good = count >= min_markers
    p = np.where(seen[..., None], pts, 0.0)
    lay = np.where(np.isfinite(layout), layout, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        pc = (p * w[..., None]).sum(axis=1) / count[:, None]
        lc = (w @ lay) / count[:, None]
    a = (lay[None] - lc[:, None, :]) * w[..., None]
    b = np.where(seen[..., None], p - pc[:, None, :], 0.0)
    h = np.einsum("nki,nkj->nij", a, b)  # covariance layout -> lab
    rot = np.full((n, 3, 3), np.nan)
    origin = np.full((n, 3), np.nan)
    if good.any():
        u, _, vt = np.linalg.svd(h[good])
        d = np.sign(np.linalg.det(np.transpose(vt, (0, 2, 1)) @ np.transpose(u, (0, 2, 1))))
        fix = np.broadcast_to(np.eye(3), (len(d), 3, 3)).copy()
        fix[:, 2, 2] = d
        # lab = R layout + t with R = V diag(1, 1, d) U^T: its columns are the hand axes
        rr = np.transpose(vt, (0, 2, 1)) @ fix @ np.transpose(u, (0, 2, 1))
        rot[good] = rr
        origin[good] = pc[good] - np.einsum("nij,nj->ni", rr, lc[good])
    return origin, rot
