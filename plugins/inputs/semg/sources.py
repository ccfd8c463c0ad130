"""sEMG signal sources: recordings on disk, a seeded synthetic generator, a loopback UDP stream.

All sources give :class:`EmgRecording` (offline) or blocks of samples (live). Samples are
``(n_samples, n_channels)`` float64 in the source's units (volts for the synthetic generator,
amplifier counts for the Myo files; ``scale`` converts at the edge when asked).

- ``file``: a CSV/TSV table (time, channel and label columns named in the config), a folder of one
  file per (trial, repetition, class) with the label from the file name or a metadata JSON (the
  layout of ``../shared/data/emg_myo_one_subject/``), or an NPZ archive.
- ``synthetic``: band-limited (20-450 Hz) noise whose amplitude follows muscle activation
  envelopes per posture (seed 003: relax, hand closing, hand opening, finger pinching; 7 s holds
  with 5 s rests), with onset delays, co-contraction, slow drift, electrode noise and mains hum.
- ``udp``: datagrams from an amplifier bridge on loopback (:data:`PACKET_HEADER`); gaps in the
  sequence numbers and malformed datagrams are counted, never fatal.
"""

from __future__ import annotations

import csv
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
    """

    data: FloatArray
    fs: float
    labels: NDArray[np.str_]
    trial: NDArray[np.int64]
    repetition: NDArray[np.int64]
    segment: NDArray[np.int64]
    channel_names: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.data = np.asarray(self.data, dtype=np.float64)
        if self.data.ndim != 2:
            raise ValueError(f"EMG data must be samples x channels, got shape {self.data.shape}")
        n = self.data.shape[0]
        for name in ("labels", "trial", "repetition", "segment"):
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
        )

    @property
    def classes(self) -> tuple[str, ...]:
        return tuple(sorted({str(lab) for lab in self.labels if lab}))


# --------------------------------------------------------------------------- configs


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class FileSourceConfig(_Model):
    """Recorded sEMG on disk: a table, a folder of one file per trial/class, or an NPZ."""

    kind: Literal["file"] = Field("file", description="Source kind: recordings on disk.")
    path: str = Field(
        "../shared/data/emg_myo_one_subject",
        description="A CSV/TSV/NPZ file or a folder of per-(trial, class) files.",
    )
    layout: Literal["auto", "table", "folder", "npz"] = Field(
        "auto", description="How the data is laid out; auto: folder if a directory, else by suffix."
    )
    fs: float | None = Field(
        200.0, gt=0, description="Sampling rate in Hz (None: from the time column or NPZ 'fs')."
    )
    scale: float = Field(1.0, gt=0, description="Multiply samples by this (counts -> volts).")
    delimiter: str | None = Field(
        None, description="Column separator of tables (None: ',' for .csv, tab for .tsv/.txt)."
    )
    time_column: str | int | None = Field(
        None, description="Table column with the time (seconds x time_scale), name or index."
    )
    time_scale: float = Field(1.0, gt=0, description="Seconds per unit of the time column.")
    channel_columns: list[str | int] | None = Field(
        None, description="Table columns with channels (None: every column not otherwise used)."
    )
    label_column: str | int | None = Field(None, description="Table column with class labels.")
    trial_column: str | int | None = Field(None, description="Table column with trial ids.")
    file_pattern: str = Field(
        r"trial_(?P<trial>\d+)/R_(?P<rep>\d+)_C_(?P<cls>\d+)\.csv$",
        description="Folder layout: regex on the path relative to the folder, with named "
        "groups 'cls' (class id or name), optional 'trial' and 'rep'.",
    )
    metadata_name: str | None = Field(
        "metadata.json",
        description="Folder layout: JSON next to the files mapping file names to class_name.",
    )
    class_names: dict[str, str] = Field(
        default_factory=dict, description="Class id -> name overrides (e.g. {'0': 'Hand_Close'})."
    )
    npz_keys: dict[str, str] = Field(
        default_factory=lambda: {"data": "data", "labels": "labels", "fs": "fs", "trial": "trial"},
        description="NPZ layout: which arrays hold data, labels, fs and trial ids.",
    )
    trials: list[int] | None = Field(None, description="Use only these trials (None: all).")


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


def load_file(cfg: FileSourceConfig, base: Path | None = None) -> EmgRecording:
    """Read a recording described by a :class:`FileSourceConfig`.

    Raises FileNotFoundError or ValueError with the path and what is wrong.
    """
    path = Path(cfg.path).expanduser()
    if not path.is_absolute() and base is not None:
        path = base / path
    if not path.exists():
        raise FileNotFoundError(f"sEMG recording not found: {path}")
    layout = cfg.layout
    if layout == "auto":
        layout = "folder" if path.is_dir() else ("npz" if path.suffix == ".npz" else "table")
    if layout == "folder":
        rec = _load_folder(path, cfg)
    elif layout == "npz":
        rec = _load_npz(path, cfg)
    else:
        rec = _load_table(path, cfg)
    if cfg.scale != 1.0:
        rec.data = rec.data * cfg.scale
    if cfg.trials is not None:
        rec = rec.select(np.isin(rec.trial, cfg.trials))
        if rec.data.shape[0] == 0:
            raise ValueError(f"{path}: no samples in trials {cfg.trials}")
    rec.meta["path"] = str(path)
    return rec


def _read_rows(path: Path, delimiter: str) -> list[list[str]]:
    with open(path, newline="") as fh:
        return [row for row in csv.reader(fh, delimiter=delimiter) if row and any(row)]


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _load_folder(folder: Path, cfg: FileSourceConfig) -> EmgRecording:
    if cfg.fs is None:
        raise ValueError(f"{folder}: a folder of sample files has no time column; set source.fs")
    pattern = re.compile(cfg.file_pattern)
    names: dict[str, str] = {}
    if cfg.metadata_name:
        for meta_path in sorted(folder.rglob(cfg.metadata_name)):
            meta = json.loads(meta_path.read_text())
            for _key, val in meta.items():
                if isinstance(val, dict) and "class_idx" in val and "class_name" in val:
                    names[str(val["class_idx"])] = str(val["class_name"])
    names.update(cfg.class_names)
    matches = []
    for f in sorted(folder.rglob("*")):
        if not f.is_file():
            continue
        m = pattern.search(f.relative_to(folder).as_posix())
        if m:
            g = m.groupdict()
            matches.append((int(g.get("trial") or -1), int(g.get("rep") or -1), g["cls"], f))
    if not matches:
        raise ValueError(f"{folder}: no file matches file_pattern {cfg.file_pattern!r}")
    matches.sort(key=lambda m: (m[0], m[1], m[2]))
    blocks, labels, trials, reps, segs = [], [], [], [], []
    n_ch = None
    for seg, (trial, rep, cls, f) in enumerate(matches):
        delim = cfg.delimiter or ("\t" if f.suffix in (".tsv", ".txt") else ",")
        rows = _read_rows(f, delim)
        if rows and not all(_is_number(x) for x in rows[0]):
            rows = rows[1:]  # a header line
        arr = np.asarray(rows, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[0] == 0:
            raise ValueError(f"{f}: no samples")
        if n_ch is None:
            n_ch = arr.shape[1]
        elif arr.shape[1] != n_ch:
            raise ValueError(f"{f}: {arr.shape[1]} channels, the other files have {n_ch}")
        n = arr.shape[0]
        blocks.append(arr)
        labels.append(np.full(n, names.get(cls, cls), dtype=object))
        trials.append(np.full(n, trial))
        reps.append(np.full(n, rep))
        segs.append(np.full(n, seg))
    return EmgRecording(
        np.vstack(blocks),
        float(cfg.fs),
        np.concatenate(labels).astype(str),
        np.concatenate(trials).astype(np.int64),
        np.concatenate(reps).astype(np.int64),
        np.concatenate(segs).astype(np.int64),
        meta={"layout": "folder", "files": len(matches)},
    )


def _column(header: list[str] | None, col: str | int, path: Path) -> int:
    if isinstance(col, int):
        return col
    if header is None or col not in header:
        raise ValueError(f"{path}: no column {col!r} (columns: {header})")
    return header.index(col)


def _load_table(path: Path, cfg: FileSourceConfig) -> EmgRecording:
    delim = cfg.delimiter or ("\t" if path.suffix in (".tsv", ".txt") else ",")
    rows = _read_rows(path, delim)
    if not rows:
        raise ValueError(f"{path}: empty table")
    header = None
    if not all(_is_number(x) for x in rows[0]):
        header, rows = [h.strip() for h in rows[0]], rows[1:]
    width = len(rows[0])
    used: dict[str, int | None] = {
        k: (None if c is None else _column(header, c, path))
        for k, c in (
            ("time", cfg.time_column),
            ("label", cfg.label_column),
            ("trial", cfg.trial_column),
        )
    }
    if cfg.channel_columns is not None:
        chans = [_column(header, c, path) for c in cfg.channel_columns]
    else:
        chans = [i for i in range(width) if i not in used.values()]
    bad = [i for i, r in enumerate(rows) if len(r) != width]
    if bad:
        raise ValueError(f"{path}: row {bad[0] + 2} has {len(rows[bad[0]])} fields, not {width}")
    cols = list(zip(*rows, strict=False))
    data = np.asarray([cols[c] for c in chans], dtype=np.float64).T
    n = data.shape[0]
    fs = cfg.fs
    if used["time"] is not None:
        t = np.asarray(cols[used["time"]], dtype=np.float64) * cfg.time_scale
        dt = np.diff(t)
        if n < 2 or not np.all(dt > 0):
            raise ValueError(f"{path}: the time column must increase strictly")
        fs = float(1.0 / np.median(dt)) if cfg.fs is None else cfg.fs
    if fs is None:
        raise ValueError(f"{path}: no time column and no source.fs; set one of them")
    labels = (
        np.asarray(cols[used["label"]], dtype=str)
        if used["label"] is not None
        else np.full(n, "", dtype=str)
    )
    trial = (
        np.asarray(np.asarray(cols[used["trial"]], dtype=np.float64), dtype=np.int64)
        if used["trial"] is not None
        else np.full(n, -1, dtype=np.int64)
    )
    labels = np.asarray([cfg.class_names.get(str(lab), str(lab)) for lab in labels], dtype=str)
    names = (
        tuple(header[c] for c in chans) if header else tuple(f"ch{i}" for i in range(len(chans)))
    )
    # a new segment wherever the trial changes, so windows never join two trials
    segment = np.concatenate([[0], np.cumsum(trial[1:] != trial[:-1])]).astype(np.int64)
    return EmgRecording(
        data,
        float(fs),
        labels,
        trial,
        np.full(n, -1, np.int64),
        segment,
        names,
        {"layout": "table"},
    )


def _load_npz(path: Path, cfg: FileSourceConfig) -> EmgRecording:
    keys = {"data": "data", "labels": "labels", "fs": "fs", "trial": "trial", **cfg.npz_keys}
    with np.load(path, allow_pickle=False) as npz:
        if keys["data"] not in npz.files:
            raise ValueError(f"{path}: no array {keys['data']!r} (arrays: {npz.files})")
        data = np.asarray(npz[keys["data"]], dtype=np.float64)
        n = data.shape[0]
        labels = (
            np.asarray(npz[keys["labels"]]).astype(str)
            if keys["labels"] in npz.files
            else np.full(n, "", dtype=str)
        )
        fs = float(npz[keys["fs"]]) if keys["fs"] in npz.files else cfg.fs
        trial = (
            np.asarray(npz[keys["trial"]], dtype=np.int64)
            if keys["trial"] in npz.files
            else np.full(n, -1, np.int64)
        )
    if cfg.fs is not None and keys["fs"] not in cfg.npz_keys:
        fs = cfg.fs
    if fs is None:
        raise ValueError(f"{path}: no 'fs' array and no source.fs")
    labels = np.asarray([cfg.class_names.get(str(lab), str(lab)) for lab in labels], dtype=str)
    segment = np.concatenate([[0], np.cumsum(trial[1:] != trial[:-1])]).astype(np.int64)
    return EmgRecording(
        data, fs, labels, trial, np.full(n, -1, np.int64), segment, meta={"layout": "npz"}
    )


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
