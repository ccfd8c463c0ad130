"""sEMG signal sources: recordings on disk, a seeded synthetic generator, a loopback UDP stream.

All sources give :class:`EmgRecording` (offline) or blocks of samples (live). Samples are
``(n_samples, n_channels)`` float64 in the source's units (volts for the synthetic generator,
amplifier counts for the Myo files; ``scale`` converts at the edge when asked).

- ``file``: tables (CSV/TSV/TXT, delimiter sniffed) or NPZ archives, one file, a folder, a glob or
  a list; per-file metadata (subject, session, trial, repetition, class) from the path
  (``file_pattern``), a sidecar JSON or columns; the rate from the time column (the layout of
  ``../shared/data/emg_myo_one_subject/`` is a folder's default).
- ``synthetic``: band-limited (20-450 Hz) noise whose amplitude follows muscle activation
  envelopes per posture (seed 003: relax, hand closing, hand opening, finger pinching; 7 s holds
  with 5 s rests), with onset delays, co-contraction, slow drift, electrode noise and mains hum.
- ``udp``: datagrams from an amplifier bridge on loopback (:data:`PACKET_HEADER`); gaps in the
  sequence numbers and malformed datagrams are counted, never fatal.
"""

from __future__ import annotations

import csv
import glob
import json
import re
import socket
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from sparsectl.errors import UserError

FloatArray = NDArray[np.float64]

MUSCLES = (
    "extensor_digitorum",
    "flexor_digitorum_superficialis",
    "extensor_carpi_radialis",
    "flexor_carpi_ulnaris",
)
"""Seed 003's four electrode sites, in channel order."""

# Activation (fraction of maximal voluntary contraction) of the four muscles in each posture.
# Closing is flexor-driven, opening extensor-driven, pinching a weaker flexor pattern with the
# wrist extensor stabilising; rest keeps a little tone. Chosen from the muscles' anatomy (the
# seed gives only the electrode sites), documented in docs/semg.md.
ACTIVATION = {
    "relax": (0.02, 0.02, 0.02, 0.02),
    "close": (0.25, 0.85, 0.30, 0.60),
    "open": (0.85, 0.15, 0.55, 0.15),
    "pinch": (0.35, 0.60, 0.15, 0.40),
}


Posture = Literal["close", "open", "pinch"]
POSTURES: tuple[Posture, ...] = ("close", "open", "pinch")


@dataclass
class EmgRecording:
    """A multi-channel recording with per-sample labels and bookkeeping.

    Attributes
    ----------
    data : (N, C) samples.
    fs : sampling rate in Hz.
    labels : (N,) class names per sample ('' where unknown).
    trial, repetition : (N,) integer ids (-1 where unknown), used for held-out splits.
    segment : (N,) id of the contiguous piece a sample belongs to (one file is one segment);
        windows never straddle segments and filters restart at each.
    channel_names : C names.
    subject, session : (N,) ids as text ('' where unknown), for per-subject and cross-session
        evaluation.
    """

    data: FloatArray
    fs: float
    labels: NDArray[np.str_]
    trial: NDArray[np.int64]
    repetition: NDArray[np.int64]
    segment: NDArray[np.int64]
    channel_names: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)
    subject: NDArray[np.str_] = field(default_factory=lambda: np.zeros(0, dtype=str))
    session: NDArray[np.str_] = field(default_factory=lambda: np.zeros(0, dtype=str))

    def __post_init__(self) -> None:
        self.data = np.asarray(self.data, dtype=np.float64)
        if self.data.ndim != 2:
            raise ValueError(f"EMG data must be samples x channels, got shape {self.data.shape}")
        n = self.data.shape[0]
        for name in ("subject", "session"):
            if len(getattr(self, name)) == 0:
                setattr(self, name, np.full(n, "", dtype=str))
        for name in ("labels", "trial", "repetition", "segment", "subject", "session"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"EmgRecording.{name} must have one entry per sample ({n})")
        if not self.channel_names:
            self.channel_names = tuple(f"ch{c}" for c in range(self.n_channels))

    @property
    def n_channels(self) -> int:
        return int(self.data.shape[1])

    @property
    def times(self) -> FloatArray:
        """Sample times in seconds from the start (uniform at ``fs``)."""
        return np.arange(self.data.shape[0]) / self.fs

    def select(self, mask: NDArray[np.bool_]) -> EmgRecording:
        """The samples where mask is True (segments keep their ids)."""
        return EmgRecording(
            self.data[mask],
            self.fs,
            self.labels[mask],
            self.trial[mask],
            self.repetition[mask],
            self.segment[mask],
            self.channel_names,
            dict(self.meta),
            self.subject[mask],
            self.session[mask],
        )

    def ids(self, name: str) -> NDArray[Any]:
        """The per-sample ids a selector names: subject, session, trial or repetition."""
        if name not in ("subject", "session", "trial", "repetition"):
            raise ValueError(f"no id {name!r} (known: subject, session, trial, repetition)")
        return np.asarray(getattr(self, name))

    @property
    def classes(self) -> tuple[str, ...]:
        return tuple(sorted({str(lab) for lab in self.labels if lab}))


# --------------------------------------------------------------------------- configs


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


META_GROUPS = ("subject", "session", "trial", "rep", "cls")
"""Named groups a ``file_pattern`` may have: per-file metadata taken from the path."""

MYO_FOLDER_PATTERN = r"trial_(?P<trial>\d+)/R_(?P<rep>\d+)_C_(?P<cls>\d+)\.csv$"
"""The folder layout of ``../shared/data/emg_myo_one_subject/`` (the default of a folder)."""

FS_TOLERANCE = 0.02
"""A given ``fs`` may differ this much (relative) from the time column's estimate."""

TABLE_OPTIONS = (
    "delimiter",
    "time_column",
    "time_scale",
    "channel_columns",
    "label_column",
    "trial_column",
    "subject_column",
    "session_column",
)
"""Options of the table and folder layouts (the npz layout refuses them)."""


class ClassSelection(_Model):
    """Which classes a recording keeps (by name, after ``class_names``); the others' samples
    stay in the stream, unlabelled (neither trained on nor scored)."""

    keep: list[str] | None = Field(None, description="Keep only these classes (None: all).")
    drop: list[str] = Field(default_factory=list, description="Leave these classes unlabelled.")

    @model_validator(mode="after")
    def _check(self) -> ClassSelection:
        if self.keep is not None and self.drop:
            raise ValueError("give classes.keep or classes.drop, not both")
        return self


class FileSourceConfig(_Model):
    """Recorded sEMG on disk: tables (one or many files, a folder, a glob) or NPZ archives.

    Per-file metadata (subject, session, trial, repetition, class) comes from named groups of
    ``file_pattern`` on the path, from a sidecar JSON next to each file, or from columns.
    """

    kind: Literal["file"] = Field("file", description="Source kind: recordings on disk.")
    path: str | list[str] = Field(
        "../shared/data/emg_myo_one_subject",
        description="A file, a folder (its files matching file_pattern), a glob, or a list "
        "of them.",
    )
    layout: Literal["auto", "table", "folder", "npz"] = Field(
        "auto",
        description="auto: npz for .npz files, else tables (a folder's files are tables too).",
    )
    fs: float | None = Field(
        None,
        gt=0,
        description="Sampling rate in Hz (None: from the time column, an NPZ 'fs' or a sidecar; "
        f"given with a time column it must agree within {FS_TOLERANCE:.0%}).",
    )
    scale: float = Field(1.0, gt=0, description="Multiply samples by this (counts -> volts).")
    delimiter: str | None = Field(
        None, description="Column separator of tables (None: sniffed: tab, comma, ';', '|', space)."
    )
    time_column: str | int | None = Field(
        None, description="Table column with the time (x time_scale = seconds), name or index."
    )
    time_scale: float = Field(1.0, gt=0, description="Seconds per unit of the time column.")
    channel_columns: list[str | int] | None = Field(
        None, description="Table columns with channels (None: every column not otherwise used)."
    )
    label_column: str | int | None = Field(None, description="Table column with class labels.")
    trial_column: str | int | None = Field(None, description="Table column with trial ids.")
    subject_column: str | int | None = Field(None, description="Table column with subject ids.")
    session_column: str | int | None = Field(None, description="Table column with session ids.")
    file_pattern: str | None = Field(
        None,
        description="Regex searched in each file's path (relative to a folder given as path); "
        "named groups subject, session, trial, rep, cls give per-file metadata. A folder keeps "
        "only the files it matches (None there: the emg_myo_one_subject layout "
        "trial_<n>/R_<rep>_C_<class>.csv); a file or glob that does not match is an error.",
    )
    metadata_name: str | None = Field(
        "metadata.json",
        description="JSON beside the files mapping class ids to names (entries with "
        "class_idx and class_name, as in emg_myo_one_subject).",
    )
    sidecar: bool = Field(
        False,
        description="Read <file stem>.json beside each file: keys subject, session, trial, "
        "repetition, class, fs (others are kept as file metadata).",
    )
    class_names: dict[str, str] = Field(
        default_factory=dict, description="Class id -> name overrides (e.g. {'0': 'Hand_Close'})."
    )
    classes: ClassSelection | None = Field(
        None, description="Keep or drop classes by name, e.g. {drop: [unmarked]}."
    )
    npz_keys: dict[str, str] = Field(
        default_factory=lambda: {"data": "data", "labels": "labels", "fs": "fs", "trial": "trial"},
        description="NPZ layout: which arrays hold data, labels, fs and trial ids.",
    )
    trials: list[int] | None = Field(None, description="Use only these trials (None: all).")

    @model_validator(mode="after")
    def _check(self) -> FileSourceConfig:
        if self.file_pattern is not None:
            try:
                groups = set(re.compile(self.file_pattern).groupindex)
            except re.error as exc:
                raise ValueError(f"file_pattern is not a regex: {exc}") from None
            unknown = groups - set(META_GROUPS)
            if unknown:
                known = ", ".join(META_GROUPS)
                raise ValueError(f"file_pattern: unknown groups {sorted(unknown)} (known: {known})")
        paths = [self.path] if isinstance(self.path, str) else self.path
        if not paths:
            raise ValueError("path: give at least one file, folder or glob")
        npz = self.layout == "npz" or (
            self.layout == "auto" and all(p.endswith(".npz") for p in paths)
        )
        if npz:
            ignored = sorted(set(TABLE_OPTIONS) & self.model_fields_set)
            if ignored:
                raise ValueError(f"the npz layout does not use {', '.join(ignored)}")
        elif "npz_keys" in self.model_fields_set:
            raise ValueError(f"npz_keys: only the npz layout uses it (layout {self.layout})")
        if self.layout == "auto" and not npz and any(p.endswith(".npz") for p in paths):
            raise ValueError("path mixes .npz archives and tables: give one layout")
        return self


class SyntheticSourceConfig(_Model):
    """A seeded synthetic multi-channel sEMG generator following seed 003's protocol."""

    kind: Literal["synthetic"] = Field("synthetic", description="Source kind: generated sEMG.")
    fs: float = Field(1000.0, gt=0, description="Sampling rate in Hz (seed 003: 1 kHz).")
    n_channels: int = Field(
        4, ge=1, le=64, description="Channels; the first 4 are seed 003's muscles, more are mixes."
    )
    postures: list[Posture] = Field(
        default_factory=lambda: list(POSTURES),
        description="Postures held in each repetition (relax is the rest between them).",
    )
    repetitions: int = Field(4, ge=1, le=100, description="Repetitions of the posture sequence.")
    hold_s: float = Field(7.0, gt=0, description="Seconds each posture is held (seed 003: 7 s).")
    rest_s: float = Field(5.0, ge=0, description="Seconds of rest before each hold (seed: 5 s).")
    amplitude_v: float = Field(
        1e-3, gt=0, description="RMS amplitude in volts at full activation (surface EMG ~1 mV)."
    )
    onset_delay_s: tuple[float, float] = Field(
        (0.05, 0.2), description="Range of the delay from cue to muscle onset, seconds."
    )
    rise_s: float = Field(0.08, gt=0, description="Time constant of activation rise/fall, s.")
    cocontraction: float = Field(
        0.1, ge=0, le=1, description="Share of the mean activation added to every muscle."
    )
    variability: float = Field(
        0.25, ge=0, le=1, description="Relative spread of a hold's activation across repetitions."
    )
    drift: float = Field(0.1, ge=0, le=1, description="Relative amplitude of the slow gain drift.")
    drift_period_s: float = Field(60.0, gt=0, description="Period of the slow gain drift, s.")
    noise_v: float = Field(5e-6, ge=0, description="Electrode/amplifier white noise RMS, volts.")
    mains_hz: float = Field(50.0, gt=0, description="Mains frequency, Hz.")
    mains_v: float = Field(2e-5, ge=0, description="Mains hum amplitude, volts.")
    band: tuple[float, float] = Field(
        (20.0, 450.0), description="Band of the muscle noise, Hz (clipped below Nyquist)."
    )
    seed_offset: int = Field(
        0, ge=0, description="Added to the run's seed for the generator (another 'session')."
    )

    @model_validator(mode="after")
    def _check(self) -> SyntheticSourceConfig:
        lo, hi = self.onset_delay_s
        if not 0 <= lo <= hi:
            raise ValueError(f"onset_delay_s must be (lo, hi) with 0 <= lo <= hi, got {lo}, {hi}")
        if not 0 < self.band[0] < self.band[1]:
            raise ValueError(f"band must be (lo, hi) with 0 < lo < hi, got {self.band}")
        return self


class UdpSourceConfig(_Model):
    """Live samples from an amplifier bridge as UDP datagrams on loopback."""

    kind: Literal["udp"] = Field("udp", description="Source kind: live datagrams.")
    host: Literal["127.0.0.1", "localhost", "::1"] = Field(
        "127.0.0.1", description="Address to bind: loopback only."
    )
    port: int = Field(0, ge=0, le=65535, description="UDP port to bind (0: any free port).")
    fs: float = Field(1000.0, gt=0, description="Sampling rate the bridge sends, Hz.")
    n_channels: int = Field(4, ge=1, le=255, description="Channels per sample the bridge sends.")
    max_datagrams_per_poll: int = Field(
        1000, ge=1, description="Read at most this many datagrams per poll (bounded work)."
    )


SourceConfig = Annotated[
    FileSourceConfig | SyntheticSourceConfig | UdpSourceConfig, Field(discriminator="kind")
]


# --------------------------------------------------------------------------- file source


class RecordingError(UserError, ValueError):
    """A recording that cannot be read as configured. ``str()`` is one line naming the file
    (and the row and column where it applies); the CLI prints it and exits with 2."""


_ROLE_NAMES = {
    "time",
    "timestamp",
    "t",
    "class",
    "label",
    "labels",
    "gesture",
    "trial",
    "subject",
    "session",
    "rep",
    "repetition",
}
"""Header names that are almost surely not channels: read as one without a role is an error."""

_DELIMITERS = ("\t", ";", ",", "|", " ")
"""Sniffing order: ';' before ',' so that decimal commas do not pass for separators."""


@dataclass
class _FileData:
    """One file's samples and per-row metadata (None: not given per row)."""

    data: FloatArray
    names: tuple[str, ...]
    label: NDArray[np.str_] | None
    trial: NDArray[np.int64] | None
    subject: NDArray[np.str_] | None
    session: NDArray[np.str_] | None
    time: FloatArray | None
    fs: float | None  # given by the file itself (an NPZ 'fs' array)
    lines: NDArray[np.int64]  # line number of each sample row in the file (1-based)


def _id(s: str) -> str:
    """An id or class as text: '1.0' and '1' are the same class, ' a ' is 'a'."""
    s = s.strip()
    try:
        v = float(s)
    except ValueError:
        return s
    return str(int(v)) if v.is_integer() else s


def _ids(path: Path, values: NDArray[Any], lines: NDArray[np.int64], col: str) -> NDArray[np.str_]:
    uniq, inv = np.unique(np.asarray(values, dtype=str), return_inverse=True)
    norm = np.asarray([_id(u) for u in uniq], dtype=object)
    for k, v in enumerate(norm):
        if v == "" or v.lower() == "nan":
            row = int(lines[np.flatnonzero(inv == k)[0]])
            what = "an empty field" if v == "" else "'NaN'"
            raise RecordingError(
                f"{path}: row {row}, column {col!r}: {what} (unlabelled samples: give them a "
                "class and leave it out with source.classes.drop)"
            )
    return np.asarray(norm[inv], dtype=str)


def _numbers(path: Path, values: list[str], lines: NDArray[np.int64], col: str) -> FloatArray:
    try:
        return np.asarray(values, dtype=np.float64)
    except ValueError:
        for i, s in enumerate(values):
            try:
                float(s)
            except ValueError:
                what = "an empty field" if not s.strip() else f"{s.strip()!r} is not a number"
                raise RecordingError(f"{path}: row {lines[i]}, column {col!r}: {what}") from None
        raise


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _sniff(path: Path, lines: list[str]) -> str:
    """The separator that splits the first lines into one and the same number of fields."""
    for d in _DELIMITERS:
        counts = {len(line.split() if d == " " else line.split(d)) for line in lines}
        if len(counts) == 1 and counts.pop() > 1:
            return d
    if all(len(line.split()) == 1 for line in lines):
        return "\t"  # one column: any separator reads it
    raise RecordingError(
        f"{path}: cannot tell the column separator (tried tab, ';', ',', '|', space): set "
        "source.delimiter"
    )


def _read_table(path: Path, cfg: FileSourceConfig) -> _FileData:
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{path}: not a text table ({exc.reason})") from None
    numbered = [(i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip()]
    if not numbered:
        raise RecordingError(f"{path}: empty file")
    # the header and the first row: a ragged row further down is reported as such
    delim = cfg.delimiter or _sniff(path, [line for _, line in numbered[:2]])
    if delim == " ":
        rows = [line.split() for _, line in numbered]
    else:
        rows = list(csv.reader([line for _, line in numbered], delimiter=delim))
    lines = np.asarray([n for n, _ in numbered], dtype=np.int64)
    header: list[str] | None = None
    if not all(_is_number(x) for x in rows[0]):
        header, rows, lines = [h.strip() for h in rows[0]], rows[1:], lines[1:]
    if not rows:
        raise RecordingError(f"{path}: a header and no samples")
    width = len(header) if header is not None else len(rows[0])
    for r, row in zip(lines, rows, strict=True):
        if len(row) != width:
            raise RecordingError(f"{path}: row {r} has {len(row)} fields, not {width}")

    def column(col: str | int, option: str) -> int:
        if isinstance(col, int):
            if not 0 <= col < width:
                raise RecordingError(f"{path}: source.{option}: no column {col} ({width} columns)")
            return col
        if header is None or col not in header:
            raise RecordingError(f"{path}: source.{option}: no column {col!r} (columns: {header})")
        return header.index(col)

    roles: dict[str, int | None] = {}
    for opt in ("time_column", "label_column", "trial_column", "subject_column", "session_column"):
        col = getattr(cfg, opt)
        roles[opt] = None if col is None else column(col, opt)
    taken = {c for c in roles.values() if c is not None}
    if cfg.channel_columns is not None:
        chans = [column(c, "channel_columns") for c in cfg.channel_columns]
        clash = sorted(set(chans) & taken)
        if clash:
            raise RecordingError(f"{path}: column {clash[0]} is a channel and has another role")
    else:
        chans = [i for i in range(width) if i not in taken]
        for c in chans:
            if header is not None and header[c].lower() in _ROLE_NAMES:
                raise RecordingError(
                    f"{path}: column {header[c]!r} would be read as a channel: set source."
                    f"{'time_column' if header[c].lower().startswith('t') else 'label_column'} "
                    "(or channel_columns)"
                )
    if not chans:
        raise RecordingError(f"{path}: no channel columns left")
    cols = list(zip(*rows, strict=True))

    def name(c: int) -> str:
        return header[c] if header is not None else f"column {c}"

    data = np.stack([_numbers(path, list(cols[c]), lines, name(c)) for c in chans], axis=1)

    def text_ids(opt: str) -> NDArray[np.str_] | None:
        c = roles[opt]
        return None if c is None else _ids(path, np.asarray(cols[c]), lines, name(c))

    trial = None
    if roles["trial_column"] is not None:
        c = roles["trial_column"]
        tv = _numbers(path, list(cols[c]), lines, name(c))
        bad = np.flatnonzero(~np.isfinite(tv) | (tv != np.round(tv)))
        if bad.size:
            raise RecordingError(
                f"{path}: row {lines[bad[0]]}, column {name(c)!r}: trial ids are whole numbers"
            )
        trial = tv.astype(np.int64)
    time_s = None
    if roles["time_column"] is not None:
        c = roles["time_column"]
        time_s = _numbers(path, list(cols[c]), lines, name(c)) * cfg.time_scale
        bad = np.flatnonzero(~np.isfinite(time_s))
        if bad.size:
            raise RecordingError(f"{path}: row {lines[bad[0]]}, column {name(c)!r}: not a time")
    names = tuple(name(c) for c in chans) if header else ()
    return _FileData(
        data,
        names,
        text_ids("label_column"),
        trial,
        text_ids("subject_column"),
        text_ids("session_column"),
        time_s,
        None,
        lines,
    )


def _read_npz(path: Path, cfg: FileSourceConfig) -> _FileData:
    keys = {"data": "data", "labels": "labels", "fs": "fs", "trial": "trial", **cfg.npz_keys}
    try:
        npz = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise RecordingError(f"{path}: not an NPZ archive ({exc})") from None
    with npz:
        if keys["data"] not in npz.files:
            raise RecordingError(f"{path}: no array {keys['data']!r} (arrays: {npz.files})")
        data = np.asarray(npz[keys["data"]], dtype=np.float64)
        if data.ndim != 2 or data.shape[0] == 0:
            raise RecordingError(
                f"{path}: {keys['data']!r} must be samples x channels, got shape {data.shape}"
            )
        n = data.shape[0]
        rows = np.arange(n, dtype=np.int64)  # 'rows' of an archive: sample indices
        labels = (
            _ids(path, np.asarray(npz[keys["labels"]]), rows, keys["labels"])
            if keys["labels"] in npz.files
            else None
        )
        fs = float(npz[keys["fs"]]) if keys["fs"] in npz.files else None
        trial = (
            np.asarray(npz[keys["trial"]], dtype=np.int64) if keys["trial"] in npz.files else None
        )
    for what, arr in (("labels", labels), ("trial", trial)):
        if arr is not None and arr.shape != (n,):
            raise RecordingError(
                f"{path}: {keys[what]!r} has {arr.shape}, not one per sample ({n})"
            )
    return _FileData(data, (), labels, trial, None, None, None, fs, rows)


def _files(cfg: FileSourceConfig, base: Path | None) -> list[tuple[Path, dict[str, str]]]:
    """Every file of the source with the groups of ``file_pattern`` it matched."""
    entries = [cfg.path] if isinstance(cfg.path, str) else list(cfg.path)
    pattern = re.compile(cfg.file_pattern) if cfg.file_pattern else None
    out: list[tuple[Path, dict[str, str]]] = []
    for entry in entries:
        p = Path(entry).expanduser()
        if not p.is_absolute() and base is not None:
            p = base / p
        if p.is_dir():
            folder_pattern = pattern or re.compile(MYO_FOLDER_PATTERN)
            found = []
            for f in sorted(p.rglob("*")):
                m = folder_pattern.search(f.relative_to(p).as_posix()) if f.is_file() else None
                if m:
                    found.append((f, {k: v for k, v in m.groupdict().items() if v is not None}))
            if not found:
                raise RecordingError(
                    f"{p}: no file matches file_pattern {folder_pattern.pattern!r}"
                )
            out += found
            continue
        if glob.has_magic(str(p)):
            matched = sorted(Path(x) for x in glob.glob(str(p), recursive=True))
            matched = [m for m in matched if m.is_file()]
            if not matched:
                raise RecordingError(f"{p}: no file matches this glob")
        elif p.is_file():
            matched = [p]
        else:
            raise RecordingError(f"sEMG recording not found: {p}")
        for f in matched:
            groups: dict[str, str] = {}
            if pattern is not None:
                m = pattern.search(f.as_posix())
                if m is None:
                    raise RecordingError(f"{f}: does not match file_pattern {pattern.pattern!r}")
                groups = {k: v for k, v in m.groupdict().items() if v is not None}
            out.append((f, groups))
    seen: set[Path] = set()
    unique = []
    for f, g in out:
        if f.resolve() not in seen:
            seen.add(f.resolve())
            unique.append((f, g))
    return unique


def _class_names(
    folder: Path, name: str | None, cache: dict[Path, dict[str, str]]
) -> dict[str, str]:
    """Class id -> name from a metadata JSON in the file's folder (emg_myo_one_subject)."""
    if name is None:
        return {}
    if folder not in cache:
        names: dict[str, str] = {}
        meta_path = folder / name
        if meta_path.is_file():
            try:
                meta = json.loads(meta_path.read_text())
            except json.JSONDecodeError as exc:
                raise RecordingError(f"{meta_path}: not JSON ({exc})") from None
            for val in meta.values() if isinstance(meta, dict) else ():
                if isinstance(val, dict) and "class_idx" in val and "class_name" in val:
                    names[_id(str(val["class_idx"]))] = str(val["class_name"])
        cache[folder] = names
    return cache[folder]


def _sidecar(path: Path) -> dict[str, Any]:
    side = path.with_suffix(".json")
    if not side.is_file():
        raise RecordingError(f"{path}: no sidecar {side.name} (source.sidecar is true)")
    try:
        meta = json.loads(side.read_text())
    except json.JSONDecodeError as exc:
        raise RecordingError(f"{side}: not JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise RecordingError(f"{side}: must be a JSON object")
    return meta


def _timing(path: Path, t: FloatArray, lines: NDArray[np.int64]) -> dict[str, Any]:
    """The sampling rate a time column implies, and how regular it is."""
    if t.size < 2:
        raise RecordingError(f"{path}: one sample: the time column gives no sampling rate")
    dt = np.diff(t)
    back = np.flatnonzero(dt < 0)
    if back.size:
        i = int(back[0])
        raise RecordingError(
            f"{path}: row {lines[i + 1]}: time goes back ({t[i + 1]:g} s after {t[i]:g} s)"
        )
    pos = dt[dt > 0]
    if pos.size == 0:
        raise RecordingError(f"{path}: every sample has the same time")
    med = float(np.median(pos))
    # 6 significant digits: the estimate must not depend on the last bits of the division
    fs = float(f"{1.0 / med:.6g}")
    return {
        "fs_estimate": fs,
        "median_interval_s": med,
        "irregular_intervals": int(np.sum(np.abs(dt - med) > 0.1 * med)),
        "longest_interval_s": float(dt.max()),
        "repeated_times": int(np.sum(dt == 0)),
        "intervals": int(dt.size),
    }


def _one_of(path: Path, what: str, given: dict[str, Any]) -> Any:
    """The value of a metadata field given by at most one place (pattern, sidecar, column)."""
    have = {k: v for k, v in given.items() if v is not None}
    if len(have) > 1:
        raise RecordingError(f"{path}: {what} is given by both {' and '.join(have)}: keep one")
    return next(iter(have.values()), None)


def _file_ids(
    path: Path,
    groups: dict[str, str],
    side: dict[str, Any],
    fd: _FileData,
    names: dict[str, str],
) -> dict[str, NDArray[Any]]:
    """Per-sample class, trial, repetition, subject and session of one file, each from the one
    place that gives it (file_pattern, sidecar or column)."""
    n = fd.data.shape[0]
    given = {
        "label": ("the class", "cls", "class", fd.label, "", str),
        "trial": ("the trial", "trial", "trial", fd.trial, -1, np.int64),
        "rep": ("the repetition", "rep", "repetition", None, -1, np.int64),
        "subj": ("the subject", "subject", "subject", fd.subject, "", str),
        "sess": ("the session", "session", "session", fd.session, "", str),
    }
    out: dict[str, NDArray[Any]] = {}
    for key, (what, group, side_key, column, fill, dtype) in given.items():
        s = side.get(side_key)
        v = _one_of(
            path,
            what,
            {
                "file_pattern": groups.get(group),
                "the sidecar": None if s is None else str(s),
                "a column": column,
            },
        )
        arr: NDArray[Any]
        if v is None:
            arr = np.full(n, fill, dtype=dtype)
        elif isinstance(v, np.ndarray):
            arr = v.astype(dtype)
        elif dtype is str:
            arr = np.full(n, _id(v), dtype=object).astype(str)
        else:
            try:
                arr = np.full(n, int(v), dtype=dtype)
            except ValueError:
                raise RecordingError(f"{path}: {what} {v!r} is not a whole number") from None
        out[key] = arr
    if names:
        out["label"] = np.asarray([names.get(x, x) for x in out["label"].tolist()], dtype=str)
    return out


def _file_rate(
    path: Path, cfg: FileSourceConfig, fd: _FileData, side: dict[str, Any], report: dict[str, Any]
) -> tuple[float, str]:
    """One file's sampling rate and where it came from: the time column's estimate (a given
    rate must agree with it), else the file's own (NPZ, sidecar), else ``source.fs``."""
    fs_file: float | None = fd.fs
    side_fs = side.get("fs")
    if side_fs is not None:
        if fs_file is not None:
            raise RecordingError(f"{path}: fs is given by both the archive and the sidecar")
        fs_file = float(side_fs)
    if fd.time is not None:
        timing = _timing(path, fd.time, fd.lines)
        report["timing"] = timing
        est = timing["fs_estimate"]
        for who, val in (("source.fs", cfg.fs), ("the file's fs", fs_file)):
            if val is not None and abs(val - est) > FS_TOLERANCE * est:
                raise RecordingError(
                    f"{path}: {who} is {val:g} Hz but the time column gives {est:g} Hz "
                    f"(median interval {timing['median_interval_s']:g} s): remove it or fix "
                    "time_scale"
                )
        return (cfg.fs or est, "time column")
    if fs_file is not None:
        if cfg.fs is not None and abs(cfg.fs - fs_file) > FS_TOLERANCE * fs_file:
            raise RecordingError(
                f"{path}: source.fs is {cfg.fs:g} Hz, the file says {fs_file:g} Hz"
            )
        return (fs_file, "file")
    if cfg.fs is not None:
        return (cfg.fs, "source.fs")
    raise RecordingError(
        f"{path}: no time column and no sampling rate: set source.fs or source.time_column"
    )


def load_file(cfg: FileSourceConfig, base: Path | None = None) -> EmgRecording:
    """Read every file of a :class:`FileSourceConfig` into one recording.

    Each file is a segment (windows never straddle two, filters restart at each; a file's time
    may restart), with per-file metadata from the path, a sidecar or columns. ``meta['files']``
    reports each file (samples, rate estimate, irregular timing, repeated samples, non-finite
    values) and ``meta['notes']`` says in words what a user should know.

    Raises :class:`RecordingError` naming the file, and the row and column where it applies.
    """
    files = _files(cfg, base)
    npz_layout = cfg.layout == "npz" or (
        cfg.layout == "auto" and all(f.suffix == ".npz" for f, _ in files)
    )
    names_cache: dict[Path, dict[str, str]] = {}
    blocks: list[FloatArray] = []
    cols: dict[str, list[NDArray[Any]]] = {
        k: [] for k in ("label", "trial", "rep", "subj", "sess", "seg")
    }
    reports: list[dict[str, Any]] = []
    fs_all: list[tuple[Path, float, str]] = []
    channel_names: tuple[str, ...] = ()
    n_ch: int | None = None
    seg0 = 0
    for path, groups in files:
        fd = _read_npz(path, cfg) if npz_layout else _read_table(path, cfg)
        n = fd.data.shape[0]
        if n_ch is None:
            n_ch, channel_names = fd.data.shape[1], fd.names
        elif fd.data.shape[1] != n_ch:
            raise RecordingError(f"{path}: {fd.data.shape[1]} channels, the first file has {n_ch}")
        side = _sidecar(path) if cfg.sidecar else {}
        report: dict[str, Any] = {"path": str(path), "samples": n}
        report.update({k: v for k, v in side.items() if k not in ("class", "fs")})
        names = {**_class_names(path.parent, cfg.metadata_name, names_cache), **cfg.class_names}
        meta = _file_ids(path, groups, side, fd, names)
        for k, v in meta.items():
            cols[k].append(v)
        # a new segment wherever the trial, subject or session changes inside the file
        tr, subj, sess = meta["trial"], meta["subj"], meta["sess"]
        change = (tr[1:] != tr[:-1]) | (subj[1:] != subj[:-1]) | (sess[1:] != sess[:-1])
        seg = seg0 + np.concatenate([[0], np.cumsum(change)]).astype(np.int64)
        cols["seg"].append(seg)
        seg0 = int(seg[-1]) + 1
        fs_all.append((path, *_file_rate(path, cfg, fd, side, report)))
        finite = np.isfinite(fd.data)
        report["nonfinite_samples"] = int(np.sum(~finite.all(axis=1)))
        report["repeated_samples"] = (
            float(np.mean(np.all(fd.data[1:] == fd.data[:-1], axis=1))) if n > 1 else 0.0
        )
        reports.append(report)
        blocks.append(fd.data)
    assert n_ch is not None
    fs = fs_all[0][1]
    for path, f, _ in fs_all[1:]:
        if abs(f - fs) > FS_TOLERANCE * fs:
            raise RecordingError(f"{path}: sampled at {f:g} Hz, {fs_all[0][0]} at {fs:g} Hz")
    labels = np.concatenate(cols["label"])
    labels = _select_classes(cfg, labels, files[0][0] if len(files) == 1 else None)
    rec = EmgRecording(
        np.vstack(blocks),
        float(fs),
        labels,
        np.concatenate(cols["trial"]),
        np.concatenate(cols["rep"]),
        np.concatenate(cols["seg"]),
        channel_names,
        {
            "layout": "npz" if npz_layout else "table",
            "files": reports,
            "fs_from": fs_all[0][2],
            "notes": _notes(reports, fs, fs_all[0][2]),
        },
        subject=np.concatenate(cols["subj"]),
        session=np.concatenate(cols["sess"]),
    )
    if cfg.scale != 1.0:
        rec.data = rec.data * cfg.scale
    if cfg.trials is not None:
        rec = rec.select(np.isin(rec.trial, cfg.trials))
        if rec.data.shape[0] == 0:
            raise RecordingError(f"{cfg.path}: no samples in trials {cfg.trials}")
    rec.meta["path"] = str(cfg.path)
    return rec


def _select_classes(
    cfg: FileSourceConfig, labels: NDArray[np.str_], one: Path | None
) -> NDArray[np.str_]:
    sel = cfg.classes
    if sel is None:
        return labels
    have = sorted(set(labels.tolist()) - {""})
    where = one if one is not None else cfg.path
    asked = sel.keep if sel.keep is not None else sel.drop
    unknown = sorted(set(asked) - set(have))
    if unknown:
        key = "keep" if sel.keep is not None else "drop"
        raise RecordingError(f"{where}: source.classes.{key}: no class {unknown} (classes: {have})")
    out = labels.copy()
    if sel.keep is not None:
        out[~np.isin(labels, sel.keep)] = ""
    else:
        out[np.isin(labels, sel.drop)] = ""
    return out


def _notes(reports: list[dict[str, Any]], fs: float, fs_from: str) -> list[str]:
    """What a user should know about the files, in words (printed by ``emg fit|eval``)."""
    total = sum(r["samples"] for r in reports)
    notes = [f"{len(reports)} file(s), {total} samples at {fs:g} Hz ({fs_from})"]
    timed = [r["timing"] for r in reports if "timing" in r]
    if timed:
        irregular = sum(t["irregular_intervals"] for t in timed)
        total = sum(t["intervals"] for t in timed)
        if irregular:
            longest = max(t["longest_interval_s"] for t in timed)
            notes.append(
                f"irregular timing: {irregular} of {total} intervals ({irregular / total:.1%}) "
                f"differ from the median by more than 10% (longest {longest * 1e3:g} ms); samples "
                "are taken as evenly spaced"
            )
        repeated_t = sum(t["repeated_times"] for t in timed)
        if repeated_t:
            notes.append(f"{repeated_t} samples repeat the previous time stamp")
    rep = float(np.mean([r["repeated_samples"] for r in reports]))
    if rep >= 0.05:
        notes.append(
            f"{rep:.0%} of samples repeat the previous sample on every channel (a device "
            f"slower than {fs:g} Hz, held): features see steps"
        )
    bad = sum(r["nonfinite_samples"] for r in reports)
    if bad:
        notes.append(f"{bad} samples have non-finite values: windows with them are skipped")
    return notes


# --------------------------------------------------------------------------- synthetic


def _activation_matrix(n_channels: int, rng: np.random.Generator) -> dict[str, FloatArray]:
    """Per-posture activation of every channel: the 4 muscles, then mixtures (crosstalk)."""
    base = {k: np.asarray(v, dtype=np.float64) for k, v in ACTIVATION.items()}
    if n_channels <= 4:
        return {k: v[:n_channels] for k, v in base.items()}
    extra = n_channels - 4
    mix = rng.dirichlet(np.ones(4) * 0.7, size=extra)  # each extra electrode sees a muscle mix
    return {k: np.concatenate([v, mix @ v]) for k, v in base.items()}


def synthesize(cfg: SyntheticSourceConfig, rng: np.random.Generator) -> EmgRecording:
    """Generate a labelled recording: per repetition, for each posture rest_s then hold_s.

    Deterministic for the generator's state. Labels are the cue: 'relax' during rests and the
    posture from the start of its hold (the muscles follow after their onset delay), so a
    decoder's measured delay includes the physiological one.
    """
    from scipy import signal

    fs = cfg.fs
    n_ch = cfg.n_channels
    act = _activation_matrix(n_ch, rng)
    seq: list[tuple[str, float]] = []
    for _ in range(cfg.repetitions):
        for posture in cfg.postures:
            if cfg.rest_s > 0:
                seq.append(("relax", cfg.rest_s))
            seq.append((posture, cfg.hold_s))
    seq.append(("relax", max(cfg.rest_s, 1.0)))
    lengths = [int(round(d * fs)) for _, d in seq]
    n = int(sum(lengths))
    labels = np.empty(n, dtype=object)
    rep = np.empty(n, dtype=np.int64)
    target = np.zeros((n, n_ch))
    i = 0
    per_rep = len(cfg.postures) * (2 if cfg.rest_s > 0 else 1)
    lo, hi = cfg.onset_delay_s
    for k, ((label, _), m) in enumerate(zip(seq, lengths, strict=True)):
        labels[i : i + m] = label
        rep[i : i + m] = min(k // per_rep, cfg.repetitions - 1)
        level = act[label] * (1.0 + cfg.variability * rng.uniform(-1, 1, n_ch))
        level = np.clip(level, 0.0, 1.0)
        level = level + cfg.cocontraction * level.mean()
        # each muscle starts after its own delay; the level before it is the previous one
        delays = (rng.uniform(lo, hi) + rng.uniform(0, 0.03, n_ch)) * fs
        for c in range(n_ch):
            d = min(int(delays[c]), m)
            prev = target[i - 1, c] if i > 0 else level[c]
            target[i : i + d, c] = prev
            target[i + d : i + m, c] = level[c]
        i += m
    # first-order muscle dynamics smooth the steps (rise and fall time constant rise_s)
    a = np.exp(-1.0 / (cfg.rise_s * fs))
    envelope = signal.lfilter([1 - a], [1, -a], target, axis=0, zi=target[:1] * a)[0]
    t = np.arange(n) / fs
    # a slow 1-3 Hz fluctuation of force around the target, like a person holding a posture
    wobble = signal.lfilter(*signal.butter(2, 2.0, fs=fs), rng.standard_normal((n, n_ch)), axis=0)
    wobble *= 0.1 / max(float(np.std(wobble)), 1e-12)
    phase = rng.uniform(0, 2 * np.pi, n_ch)
    gain = 1.0 + cfg.drift * np.sin(2 * np.pi * t[:, None] / cfg.drift_period_s + phase)
    nyq = fs / 2
    band_hi = min(cfg.band[1], 0.95 * nyq)
    sos = signal.butter(4, [cfg.band[0], band_hi], "bandpass", fs=fs, output="sos")
    carrier = signal.sosfilt(sos, rng.standard_normal((n, n_ch)), axis=0)
    carrier /= np.std(carrier, axis=0, keepdims=True)
    x = cfg.amplitude_v * np.clip(envelope * (1 + wobble), 0, None) * gain * carrier
    x += cfg.noise_v * rng.standard_normal((n, n_ch))
    hum_phase = rng.uniform(0, 2 * np.pi)
    hum = np.sin(2 * np.pi * cfg.mains_hz * t + hum_phase)
    hum += 0.3 * np.sin(2 * np.pi * 3 * cfg.mains_hz * t + 2 * hum_phase)  # 3rd harmonic
    x += cfg.mains_v * hum[:, None] * rng.uniform(0.5, 1.5, n_ch)[None, :]
    names = tuple(MUSCLES[c] if c < 4 else f"mix{c - 4}" for c in range(n_ch))
    segment = np.zeros(n, dtype=np.int64)
    return EmgRecording(
        x,
        fs,
        labels.astype(str),
        rep.copy(),
        rep,
        segment,
        names,
        {"layout": "synthetic", "schedule": [(p, d) for p, d in seq]},
    )


# --------------------------------------------------------------------------- UDP


PACKET_HEADER = struct.Struct("<4sBBHId")
"""Datagram header: magic b'SEMG', version 1, n_channels (u8), n_samples (u16), sequence number
(u32), device time of the first sample (f64 seconds); then n_samples x n_channels float32 samples,
little-endian, sample-major."""
MAGIC = b"SEMG"
VERSION = 1


def encode_packet(seq: int, t0: float, samples: NDArray[Any]) -> bytes:
    """One datagram for a block of samples ``(n_samples, n_channels)`` (what a bridge sends)."""
    block = np.ascontiguousarray(samples, dtype="<f4")
    if block.ndim != 2:
        raise ValueError("samples must be (n_samples, n_channels)")
    head = PACKET_HEADER.pack(MAGIC, VERSION, block.shape[1], block.shape[0], seq & 0xFFFFFFFF, t0)
    return head + block.tobytes()


class UdpReceiver:
    """Non-blocking receiver of :func:`encode_packet` datagrams on a loopback port.

    Counters: ``received`` (accepted datagrams), ``malformed`` (dropped: bad size, magic,
    version or channel count), ``gaps`` (datagrams missing by sequence number), ``late``
    (dropped: older than one already seen), ``samples``.
    """

    def __init__(self, cfg: UdpSourceConfig) -> None:
        self.cfg = cfg
        self.sock: socket.socket | None = None
        self.expected: int | None = None
        self.received = self.malformed = self.gaps = self.late = self.samples = 0
        self.errors: dict[str, int] = {}

    def open(self) -> None:
        family = socket.AF_INET6 if self.cfg.host == "::1" else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.bind((self.cfg.host, self.cfg.port))
        self.sock.setblocking(False)

    @property
    def address(self) -> tuple[str, int]:
        if self.sock is None:
            raise RuntimeError("UdpReceiver is not open")
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def _drop(self, why: str) -> None:
        self.malformed += 1
        self.errors[why] = self.errors.get(why, 0) + 1

    def parse(self, data: bytes) -> NDArray[np.float64] | None:
        """Validate one datagram; the samples, or None (counted) when it is dropped."""
        if len(data) < PACKET_HEADER.size:
            self._drop("short")
            return None
        magic, version, n_ch, n_s, seq, _t0 = PACKET_HEADER.unpack_from(data)
        if magic != MAGIC:
            self._drop("magic")
            return None
        if version != VERSION:
            self._drop("version")
            return None
        if n_ch != self.cfg.n_channels:
            self._drop("channels")
            return None
        if n_s == 0 or len(data) != PACKET_HEADER.size + 4 * n_ch * n_s:
            self._drop("size")
            return None
        if self.expected is not None:
            if seq < self.expected:
                self.late += 1
                return None
            self.gaps += seq - self.expected
        self.expected = seq + 1
        self.received += 1
        self.samples += n_s
        block = np.frombuffer(data, dtype="<f4", offset=PACKET_HEADER.size)
        return block.reshape(n_s, n_ch).astype(np.float64)

    def read(self) -> NDArray[np.float64]:
        """Every valid sample that arrived since the last read, ``(n, n_channels)``."""
        blocks: list[NDArray[np.float64]] = []
        if self.sock is None:
            return np.zeros((0, self.cfg.n_channels))
        for _ in range(self.cfg.max_datagrams_per_poll):
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            block = self.parse(data)
            if block is not None:
                blocks.append(block)
        if not blocks:
            return np.zeros((0, self.cfg.n_channels))
        return np.vstack(blocks)

    def counters(self) -> dict[str, Any]:
        return {
            "received": self.received,
            "malformed": self.malformed,
            "malformed_by_reason": dict(self.errors),
            "gaps": self.gaps,
            "late": self.late,
            "samples": self.samples,
        }
