"""Readers and writers of motion-capture files: C3D, Qualisys TSV, CSV, NPZ.

Every reader returns :class:`~sparsectl.plugins.datasets.markers.MarkerData` in metres with NaN
where a marker is missing (a sample that is NaN, empty, or exactly 0 on all three axes, which is
how Qualisys and many C3D writers mark gaps). Every problem a user can cause (a missing,
truncated or corrupt file, a bad column, a rate mismatch) raises
:class:`sparsectl.errors.UserError` whose one-line message names the file and the problem.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sparsectl.errors import UserError
from sparsectl.plugins.datasets.markers import MarkerData

FloatArray = NDArray[np.float64]

UNIT_SCALE = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}


def _unit_scale(units: str, source: str) -> float:
    key = units.strip().lower()
    if key not in UNIT_SCALE:
        raise UserError(f"{source}: unknown length unit {units!r} (known: m, cm, mm)")
    return UNIT_SCALE[key]


def _existing(path: str | Path) -> Path:
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{p}: no such file")
    return p


def mark_missing(positions: FloatArray) -> FloatArray:
    """NaN for samples that are non-finite on any axis or exactly zero on all three."""
    pos = np.array(positions, dtype=np.float64)
    bad = ~np.isfinite(pos).all(axis=-1) | (pos == 0.0).all(axis=-1)
    pos[bad] = np.nan
    return pos


def _rate_from_times(times: FloatArray) -> float:
    """The rate of the median positive time step (a restart between segments is no step)."""
    dt = np.diff(times)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if len(dt) else 0.0


def time_segments(times: FloatArray, source: str, restarts: str = "segment") -> np.ndarray:
    """(N,) segment ids from a time column: a new segment starts where time goes back.

    ``restarts="segment"``: a time that is smaller than the previous one starts a new segment
    (trials recorded one after another, each from its own zero); ``"error"``: it is an error.
    Equal consecutive times and non-finite times are always errors (one line naming the row).
    """
    t = np.asarray(times, dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise UserError(f"{source}: time is not a finite number at frame {int(bad[0]) + 1}")
    dt = np.diff(t)
    back = dt < 0 if restarts == "segment" else np.zeros(dt.shape, bool)
    stuck = (dt <= 0) & ~back
    if stuck.any():
        i = int(np.flatnonzero(stuck)[0])
        hint = " (time_restarts: segment makes each restart a new segment)" if dt[i] < 0 else ""
        raise UserError(
            f"{source}: time does not increase at frame {i + 1} ({t[i]:g} -> {t[i + 1]:g} s){hint}"
        )
    return np.concatenate([[0], np.cumsum(back)]).astype(np.int64)


def _check_rate(times: FloatArray, rate: float, source: str, what: str) -> float:
    """The rate measured from the times; a mismatch with ``rate`` (when given) is an error."""
    measured = _rate_from_times(times)
    if rate and len(times) > 2 and abs(measured - rate) > 0.005 * rate:
        raise UserError(f"{source}: rate mismatch: {what.format(rate=rate, measured=measured)}")
    return rate or measured


def nonfinite_cells(
    values: FloatArray,
    columns: list[str],
    source: str,
    policy: str,
    *,
    infinite_only: bool = False,
    row_name: str = "row",
    first_row: int = 1,
) -> dict[str, int]:
    """Count the non-finite cells of an (N, C) table per column, or raise under ``error``.

    ``infinite_only``: only +-inf counts (marker columns, where NaN/empty marks an occluded
    marker, the dropout policy's business). The error names the file, the row (numbered from
    ``first_row``) and the column of the first bad cell; under ``mask`` the caller turns the
    cells into NaN, which makes their frames invalid.
    """
    v = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    bad = np.isinf(v) if infinite_only else ~np.isfinite(v)
    if not bad.any():
        return {}
    if policy == "error":
        r, c = (int(x[0]) for x in np.nonzero(bad))
        what = "empty or NaN" if np.isnan(v[r, c]) else f"{v[r, c]:g}"
        raise UserError(
            f"{source}: {row_name} {r + first_row}, column {columns[c]!r}: {what} "
            f"({int(bad.sum())} non-finite cell(s); nonfinite: mask masks their frames)"
        )
    counts = bad.sum(axis=0)
    return {columns[c]: int(counts[c]) for c in np.flatnonzero(counts)}


def _marker_columns(names: tuple[str, ...] | list[str]) -> list[str]:
    return [f"{n}.{a}" for n in names for a in "xyz"]


def _labels_from_events(
    times: FloatArray, events: list[tuple[float, str]], rate_hz: float
) -> NDArray[np.str_] | None:
    """Per-frame labels: each event's label holds from its time until the next event.

    Event times are float32 in C3D, so they are matched to frames within half a frame.
    """
    if not events:
        return None
    labels = np.full(len(times), "", dtype=object)
    tol = 0.5 / rate_hz
    ordered = sorted(events)
    for k, (t0, label) in enumerate(ordered):
        t1 = ordered[k + 1][0] if k + 1 < len(ordered) else np.inf
        labels[(times >= t0 - tol) & (times < t1 - tol)] = label
    return labels.astype(str)


# --------------------------------------------------------------------------- C3D


def _c3d_header_frames(path: Path) -> int | None:
    """Frame count declared by a C3D file's own header (first/last frame words), or None.

    ezc3d quietly shortens a truncated file's frame count to what it could read, so the
    declared count is read from the raw header to detect truncation.
    """
    with path.open("rb") as fh:
        raw = fh.read(64 * 1024)
    if len(raw) < 512 or raw[1] != 0x50:
        return None
    param_block = raw[0]
    off = (param_block - 1) * 512
    if off + 4 > len(raw):
        return None
    processor = raw[off + 3]  # 84 Intel, 85 DEC (little-endian), 86 MIPS (big-endian)
    endian = ">" if processor == 86 else "<"
    first, last = struct.unpack(endian + "HH", raw[6:10])
    return int(last) - int(first) + 1 if last >= first else None


def read_c3d(path: str | Path, *, nonfinite: str = "error") -> MarkerData:
    """Read the 3-D points of a C3D file with ezc3d (units from POINT:UNITS, usually mm).

    Labels come from the EVENT group when present (each event's label holds until the next).
    An infinite coordinate is an error, or with ``nonfinite="mask"`` a missing sample (counted
    in ``meta["nonfinite"]``).
    """
    p = _existing(path)
    import ezc3d

    try:
        c3d = ezc3d.c3d(str(p))
    except Exception as exc:  # ezc3d raises OSError/RuntimeError with C++ messages
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f"{p}: not a readable C3D file ({msg})") from None
    params = c3d["parameters"]["POINT"]
    labels = [str(s).strip() for s in params["LABELS"]["value"]]
    pts = np.asarray(c3d["data"]["points"], dtype=np.float64)  # (4, M, N)
    n = pts.shape[2]
    declared = _c3d_header_frames(p)
    if declared is not None and n < declared:
        raise UserError(f"{p}: truncated C3D file: header declares {declared} frames, found {n}")
    if n == 0:
        raise UserError(f"{p}: C3D file has no frames")
    names = labels[: pts.shape[1]]
    if len(names) < pts.shape[1]:
        names += [f"marker{i}" for i in range(len(names), pts.shape[1])]
    rate = float(np.asarray(params["RATE"]["value"]).ravel()[0])
    header_rate = float(c3d["header"]["points"]["frame_rate"])
    if header_rate > 0 and abs(rate - header_rate) > 1e-3 * rate:
        raise UserError(
            f"{p}: rate mismatch inside the file: POINT:RATE {rate:g} Hz, header {header_rate:g} Hz"
        )
    if rate <= 0:
        raise UserError(f"{p}: C3D file has no valid point rate ({rate:g} Hz)")
    unit_values = list(params.get("UNITS", {}).get("value", []) or ["mm"])
    scale = _unit_scale(str(unit_values[0]) or "mm", str(p))
    raw = np.transpose(pts[:3], (2, 1, 0))
    bad = nonfinite_cells(
        raw.reshape(n, -1),
        _marker_columns(names),
        str(p),
        nonfinite,
        infinite_only=True,
        row_name="frame",
    )
    positions = mark_missing(raw) * scale
    # times start at 0 s like a Qualisys TSV's Time column; the file's first frame number is
    # kept in meta
    first = int(c3d["header"]["points"]["first_frame"])
    times = np.arange(n) / rate
    file_labels = None
    ev = c3d["parameters"].get("EVENT")
    if ev and "LABELS" in ev and "TIMES" in ev:
        ev_labels = [str(s).strip() for s in ev["LABELS"]["value"]]
        ev_times = np.asarray(ev["TIMES"]["value"], dtype=np.float64)
        if ev_times.ndim == 2 and ev_times.shape[1] == len(ev_labels):
            # C3D stores (minutes, seconds) rows
            secs = ev_times[0] * 60.0 + ev_times[1]
            file_labels = _labels_from_events(
                times, list(zip(secs.tolist(), ev_labels, strict=True)), rate
            )
    return MarkerData(
        times=times,
        positions=positions,
        names=tuple(names),
        rate_hz=rate,
        source=str(p),
        labels=file_labels,
        meta={
            "format": "c3d",
            "units": str(unit_values[0]),
            "first_frame": first,
            "nonfinite": bad,
        },
    )


def write_c3d(data: MarkerData, path: str | Path) -> None:
    """Write marker data as a C3D file (mm, float, missing samples flagged by residual -1).

    Labels become EVENT entries at each label change, which :func:`read_c3d` reads back.
    """
    import ezc3d

    c3d = ezc3d.c3d()
    point = c3d["parameters"]["POINT"]
    point["RATE"]["value"] = [float(data.rate_hz)]
    point["LABELS"]["value"] = list(data.names)
    point["UNITS"]["value"] = ["mm"]
    pts = np.ones((4, len(data.names), data.n_frames))
    pts[:3] = np.transpose(data.positions * 1000.0, (2, 1, 0))
    c3d["data"]["points"] = pts
    assert data.labels is not None
    labels = data.labels
    change = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
    change = np.array([i for i in change if labels[i] != ""], dtype=int)
    if len(change):
        secs = data.times[change] - data.times[0]
        c3d.add_parameter("EVENT", "USED", [len(change)])
        c3d.add_parameter("EVENT", "LABELS", [str(labels[i]) for i in change])
        c3d.add_parameter("EVENT", "TIMES", np.vstack([np.zeros_like(secs), secs]))
    c3d.write(str(path))


# --------------------------------------------------------------------------- Qualisys TSV


def read_qualisys_tsv(
    path: str | Path, *, time_restarts: str = "segment", nonfinite: str = "error"
) -> MarkerData:
    """Read a Qualisys Track Manager 3-D TSV export (header lines, then one frame per row).

    Header keys used: NO_OF_FRAMES, NO_OF_MARKERS, FREQUENCY, MARKER_NAMES. Data rows are
    ``Frame Time X Y Z ...`` (newer exports, with a column-title row) or just ``X Y Z ...``
    (older ones); values in mm, empty or 0 for missing. A Time column that goes back starts
    a new segment (``time_restarts``, see :func:`time_segments`); an infinite value is an error
    or, with ``nonfinite="mask"``, a missing sample.
    """
    p = _existing(path)
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError:
        raise UserError(f"{p}: not a Qualisys TSV file (not UTF-8 text)") from None
    lines = text.splitlines()
    header: dict[str, list[str]] = {}
    events: list[tuple[float, str]] = []
    i = 0
    while i < len(lines):
        parts = lines[i].rstrip("\r").split("\t")
        key = parts[0].strip()
        if key and key.replace("_", "").isalpha() and key.isupper():
            if key == "EVENT" and len(parts) >= 4:
                # QTM writes one line per event: EVENT <label> <frame> <time s>
                try:
                    events.append((float(parts[3]), parts[1].strip()))
                except ValueError:
                    raise UserError(f"{p}: corrupt EVENT line {i + 1}: {lines[i]!r}") from None
            header[key] = parts[1:]
            i += 1
            continue
        break
    for key in ("NO_OF_FRAMES", "NO_OF_MARKERS", "FREQUENCY", "MARKER_NAMES"):
        if key not in header:
            raise UserError(f"{p}: not a Qualisys TSV file (header key {key} missing)")
    try:
        n_declared = int(header["NO_OF_FRAMES"][0])
        n_markers = int(header["NO_OF_MARKERS"][0])
        rate = float(header["FREQUENCY"][0])
    except (ValueError, IndexError):
        raise UserError(f"{p}: corrupt Qualisys TSV header (NO_OF_FRAMES/FREQUENCY)") from None
    names = [s.strip() for s in header["MARKER_NAMES"] if s.strip()]
    if len(names) != n_markers:
        raise UserError(
            f"{p}: header lists {len(names)} marker names but NO_OF_MARKERS is {n_markers}"
        )
    has_frame_col = False
    if i < len(lines) and lines[i].split("\t", 1)[0].strip().lower() == "frame":
        has_frame_col = True
        i += 1
    rows = [ln for ln in lines[i:] if ln.strip()]
    width = 3 * n_markers + (2 if has_frame_col else 0)
    if not has_frame_col and rows and len(rows[0].rstrip("\t").split("\t")) == 3 * n_markers + 2:
        has_frame_col, width = True, 3 * n_markers + 2
    # Fast path: count the fields of every row first (a wrong count names the row), then let
    # numpy parse all numbers at once; empty fields become NaN.
    counts = [row.count("\t") + 1 for row in rows]
    for k, (row, count) in enumerate(zip(rows, counts, strict=True)):
        if count == width:
            continue
        fields = row.rstrip("\r\n").split("\t")
        if len(fields) > width and not any(f.strip() for f in fields[width:]):
            continue  # trailing empty fields
        if k == len(rows) - 1:
            raise UserError(
                f"{p}: truncated Qualisys TSV file: last row has {len(fields)} of {width} "
                f"columns (header declares {n_declared} frames)"
            )
        raise UserError(
            f"{p}: corrupt Qualisys TSV file: data row {k + 1} has {len(fields)} columns, "
            f"expected {width}"
        )
    if len(rows) != n_declared:
        what = "truncated" if len(rows) < n_declared else "corrupt"
        raise UserError(
            f"{p}: {what} Qualisys TSV file: header declares {n_declared} frames, found {len(rows)}"
        )
    if all(c == width for c in counts):
        # "\t\t" -> "\tnan\t" needs two passes for runs of empties; a leading or trailing
        # empty field is padded by the surrounding tabs
        block = "\t" + "\t\n\t".join(rows) + "\t"
        block = block.replace("\t\t", "\tnan\t").replace("\t\t", "\tnan\t")
        tokens = block.split()
    else:
        tokens = [f if f.strip() else "nan" for row in rows for f in row.split("\t")[:width]]
    try:
        arr = np.array(tokens, dtype=np.float64)
        arr = arr.reshape(len(rows), width)
    except ValueError as exc:
        raise UserError(
            f"{p}: corrupt Qualisys TSV file: a value is not a number ({exc})"
        ) from None
    table = arr
    segments = None
    if has_frame_col:
        times = arr[:, 1]
        coords = arr[:, 2:]
        segments = time_segments(times, str(p), time_restarts)
        _check_rate(
            times,
            rate,
            str(p),
            "FREQUENCY says {rate:g} Hz but the Time column is at {measured:g} Hz",
        )
    else:
        times = np.arange(len(table)) / rate
        coords = arr
    bad = nonfinite_cells(
        coords,
        _marker_columns(names),
        str(p),
        nonfinite,
        infinite_only=True,
        row_name="data row",
    )
    positions = mark_missing(coords.reshape(len(table), n_markers, 3)) * 1e-3
    return MarkerData(
        times=times,
        positions=positions,
        names=tuple(names),
        rate_hz=rate,
        source=str(p),
        labels=_labels_from_events(times - times[0], events, rate),
        meta={"format": "qualisys-tsv", "units": "mm", "nonfinite": bad},
        segments=segments,
    )


def _tsv_events(data: MarkerData) -> list[str]:
    """EVENT header lines at each label change (what :func:`read_qualisys_tsv` reads back)."""
    assert data.labels is not None
    labels = data.labels
    change = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
    return [
        f"EVENT\t{labels[i]}\t{i + 1}\t{data.times[i] - data.times[0]:.5f}"
        for i in change
        if labels[i] != ""
    ]


def write_qualisys_tsv(data: MarkerData, path: str | Path) -> None:
    """Write marker data as a Qualisys-style 3-D TSV (mm, empty fields for missing samples,
    labels as EVENT lines)."""
    names = "\t".join(data.names)
    head = [
        f"NO_OF_FRAMES\t{data.n_frames}",
        "NO_OF_CAMERAS\t0",
        f"NO_OF_MARKERS\t{len(data.names)}",
        f"FREQUENCY\t{data.rate_hz:g}",
        "NO_OF_ANALOG\t0",
        "ANALOG_FREQUENCY\t0",
        "DESCRIPTION\t--",
        "DATA_INCLUDED\t3D",
        f"MARKER_NAMES\t{names}",
        *_tsv_events(data),
        "\t".join(["Frame", "Time", *(f"{n} {a}" for n in data.names for a in "XYZ")]),
    ]
    mm = data.positions * 1000.0
    rows = []
    for i in range(data.n_frames):
        vals = ["" if not np.isfinite(v) else f"{v:.3f}" for v in mm[i].ravel()]
        rows.append("\t".join([str(i + 1), f"{data.times[i] - data.times[0]:.5f}", *vals]))
    Path(path).write_text("\n".join(head + rows) + "\n", encoding="utf-8")


# --------------------------------------------------------------------------- CSV


def read_csv(
    path: str | Path,
    *,
    markers: dict[str, list[str]] | None = None,
    time_column: str | None = None,
    rate_hz: float | None = None,
    units: str = "m",
    joint_columns: list[str] | None = None,
    label_column: str | None = None,
    segment_columns: list[str] | None = None,
    delimiter: str = ",",
    time_restarts: str = "segment",
    nonfinite: str = "error",
) -> MarkerData:
    """Read marker and/or joint columns of a CSV with a header row.

    Parameters
    ----------
    markers : marker name -> its [x, y, z] column names; None: find ``<name>.x``,
        ``<name>_x`` or ``<name> X`` column triples automatically.
    time_column : seconds per row; without it the rows are 1/rate_hz apart. A time that goes
        back starts a new segment (``time_restarts="segment"``) or is an error (``"error"``).
    rate_hz : the rate; with a time column too, they must agree (else a rate mismatch).
    units : length unit of the marker columns (m, cm, mm).
    joint_columns : columns holding joint angles (rad), kept as the ``joint_angles`` array.
    label_column : a column of per-row motion labels.
    segment_columns : columns naming the trial (e.g. person, object, trial): a new segment
        starts wherever one of their values changes; ``meta["segment_info"]`` keeps the values.
    nonfinite : empty, NaN or infinite joint cells (and infinite marker cells) are an error
        naming row and column (``"error"``) or mask their frames (``"mask"``), counted per
        column in ``meta["nonfinite"]``. Empty or NaN marker cells are occlusions (the dropout
        policy's business), as in every motion-capture format.
    """
    import csv

    p = _existing(path)
    try:
        with p.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh, delimiter=delimiter))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"{p}: not a readable CSV file ({exc})") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if len(rows) < 2:
        raise UserError(f"{p}: CSV file has no data rows")
    head = [h.strip() for h in rows[0]]
    body = rows[1:]
    for k, r in enumerate(body):
        if len(r) != len(head):
            what = "truncated" if k == len(body) - 1 else "corrupt"
            raise UserError(
                f"{p}: {what} CSV file: row {k + 2} has {len(r)} fields, the header {len(head)}"
            )
    col = {h: j for j, h in enumerate(head)}

    def need(name: str, what: str) -> int:
        if name not in col:
            raise UserError(
                f"{p}: {what} column {name!r} not in the file; it has: {', '.join(head)}"
            )
        return col[name]

    def numbers(j: int) -> FloatArray:
        raw = [r[j].strip() for r in body]
        try:
            return np.array([v if v else "nan" for v in raw], dtype=np.float64)
        except ValueError:
            pass
        for k, v in enumerate(raw):  # find the culprit for the message
            try:
                float(v) if v else None
            except ValueError:
                raise UserError(
                    f"{p}: corrupt CSV file: row {k + 2}, column {head[j]!r}: {v!r} is not a number"
                ) from None
        raise UserError(f"{p}: corrupt CSV file: column {head[j]!r} is not numeric")

    if markers is None:
        markers = {}
    if not markers and not joint_columns:
        for h in head:
            for sx, sy, sz in ((".x", ".y", ".z"), ("_x", "_y", "_z"), (" X", " Y", " Z")):
                if h.endswith(sx) and h[: -len(sx)] + sy in col and h[: -len(sx)] + sz in col:
                    markers[h[: -len(sx)]] = [h, h[: -len(sx)] + sy, h[: -len(sx)] + sz]
    for name, cols in markers.items():
        if len(cols) != 3:
            raise UserError(f"{p}: marker {name!r} needs three columns (x, y, z), got {cols}")
    scale = _unit_scale(units, str(p))
    n = len(body)
    positions = np.zeros((n, len(markers), 3))
    for m, cols in enumerate(markers.values()):
        for a, c in enumerate(cols):
            positions[:, m, a] = numbers(need(c, f"marker {list(markers)[m]!r}"))
    bad = nonfinite_cells(
        positions.reshape(n, -1),
        [c for cols in markers.values() for c in cols],
        str(p),
        nonfinite,
        infinite_only=True,
        first_row=2,
    )
    positions = mark_missing(positions) * scale if markers else positions
    segments = np.zeros(n, np.int64)
    if time_column is not None:
        times = numbers(need(time_column, "time"))
        segments = time_segments(times, str(p), time_restarts)
        what = (
            "the config says {rate:g} Hz but column "
            + repr(time_column).replace("{", "{{").replace("}", "}}")
            + " is at {measured:g} Hz"
        )
        rate = _check_rate(times, rate_hz or 0.0, str(p), what)
    else:
        if rate_hz is None:
            raise UserError(f"{p}: give time_column or rate_hz for a CSV file")
        rate = rate_hz
        times = np.arange(n) / rate
    frame_arrays: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {"format": "csv", "units": units}
    if joint_columns:
        q = np.stack([numbers(need(c, "joint")) for c in joint_columns], axis=1)
        bad.update(nonfinite_cells(q, list(joint_columns), str(p), nonfinite, first_row=2))
        frame_arrays["joint_angles"] = np.where(np.isfinite(q), q, np.nan)
        meta["joint_names"] = tuple(joint_columns)
    meta["nonfinite"] = bad
    labels = None
    if label_column is not None:
        j = need(label_column, "label")
        labels = np.array([r[j].strip() for r in body], dtype=str)
    if segment_columns:
        idx = [need(c, "segment") for c in segment_columns]
        keys = [tuple(r[j].strip() for j in idx) for r in body]
        change = np.array([keys[k] != keys[k - 1] for k in range(1, n)], dtype=bool)
        # a trial change or a time restart starts a segment
        starts = np.r_[False, change] | np.r_[False, np.diff(segments) != 0]
        segments = np.cumsum(starts).astype(np.int64)
        first = np.flatnonzero(np.r_[True, starts[1:]])
        meta["segment_info"] = {
            int(segments[k]): dict(zip(segment_columns, keys[k], strict=True)) for k in first
        }
    return MarkerData(
        times=times,
        positions=positions,
        names=tuple(markers),
        rate_hz=float(rate),
        source=str(p),
        labels=labels,
        frame_arrays=frame_arrays,
        meta=meta,
        segments=segments,
    )


def write_joint_csv(data: MarkerData, path: str | Path) -> None:
    """Write joint-angle data as a CSV like a glove study's: the segment facts (e.g. person,
    object, trial), ``time`` (each segment's own clock), ``label``, one column per joint."""
    q = np.asarray(data.frame_arrays["joint_angles"], dtype=np.float64)
    names = list(data.meta.get("joint_names", [f"q{j}" for j in range(q.shape[1])]))
    info = data.meta.get("segment_info", {})
    keys = list(dict.fromkeys(k for facts in info.values() for k in facts))
    seg = np.asarray(data.segments)
    assert data.labels is not None
    lines = [",".join([*keys, "time", "label", *names])]
    for i in range(data.n_frames):
        facts = info.get(int(seg[i]), {})
        vals = ["" if not np.isfinite(v) else repr(float(v)) for v in q[i]]
        row = [str(facts.get(k, "")) for k in keys]
        lines.append(",".join([*row, f"{data.times[i]:.6f}", str(data.labels[i]), *vals]))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


# --------------------------------------------------------------------------- NPZ


def read_npz(
    path: str | Path, *, time_restarts: str = "segment", nonfinite: str = "error"
) -> MarkerData:
    """Read an ``.npz`` written by :func:`write_npz` (or by hand with the same keys).

    Keys: ``positions`` (N, M, 3), ``names`` (M,), ``times`` (N,) and/or ``rate_hz``; optional
    ``units`` (default m), ``labels`` (N,), ``segments`` (N,) trial ids, ``joint_angles``
    (N, J) with ``joint_names``. ``time_restarts`` and ``nonfinite`` as for :func:`read_csv`
    (rows are numbered from 0 here, as numpy indexes them).
    """
    import zipfile

    p = _existing(path)
    try:
        with np.load(p, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise UserError(f"{p}: not a readable .npz file ({exc})") from None
    for key in ("positions", "names"):
        if key not in arrays:
            raise UserError(f"{p}: .npz lacks {key!r} (it has: {', '.join(sorted(arrays))})")
    pos = np.asarray(arrays["positions"], dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise UserError(f"{p}: 'positions' must be (frames, markers, 3), got {pos.shape}")
    names = tuple(str(s) for s in arrays["names"].tolist())
    if len(names) != pos.shape[1]:
        raise UserError(f"{p}: {len(names)} names for {pos.shape[1]} markers")
    n = pos.shape[0]
    rate = float(arrays["rate_hz"]) if "rate_hz" in arrays else None
    if "times" in arrays:
        times = np.asarray(arrays["times"], dtype=np.float64)
        if times.shape != (n,):
            raise UserError(f"{p}: 'times' has {times.shape[0]} entries for {n} frames")
        segments = time_segments(times, str(p), time_restarts)
        rate = _check_rate(
            times, rate or 0.0, str(p), "rate_hz is {rate:g} Hz but 'times' are at {measured:g} Hz"
        )
    elif rate is not None:
        times = np.arange(n) / rate
        segments = np.zeros(n, np.int64)
    else:
        raise UserError(f"{p}: .npz needs 'times' or 'rate_hz'")
    if "segments" in arrays:  # explicit trial ids (a time restart still starts a segment too)
        ids = np.asarray(arrays["segments"])
        if ids.shape != (n,) or ids.dtype.kind not in "iu":
            raise UserError(f"{p}: 'segments' must be {n} integer ids, got {ids.shape} {ids.dtype}")
        starts = np.r_[False, np.diff(ids) != 0] | np.r_[False, np.diff(segments) != 0]
        segments = np.cumsum(starts).astype(np.int64)
    units = str(arrays["units"]) if "units" in arrays else "m"
    bad = nonfinite_cells(
        pos.reshape(n, -1),
        _marker_columns(names),
        str(p),
        nonfinite,
        infinite_only=True,
        first_row=0,
    )
    positions = mark_missing(pos) * _unit_scale(units, str(p))
    frame_arrays: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {"format": "npz", "units": units}
    if "joint_angles" in arrays:
        q = np.asarray(arrays["joint_angles"], dtype=np.float64)
        jn = [str(s) for s in arrays["joint_names"].tolist()] if "joint_names" in arrays else []
        if q.ndim != 2 or q.shape[0] != n:
            raise UserError(f"{p}: 'joint_angles' must be ({n}, joints), got {q.shape}")
        cols = jn if len(jn) == q.shape[1] else [f"joint_angles[{j}]" for j in range(q.shape[1])]
        bad.update(nonfinite_cells(q, cols, str(p), nonfinite, first_row=0))
        frame_arrays["joint_angles"] = np.where(np.isfinite(q), q, np.nan)
        if jn:
            meta["joint_names"] = tuple(jn)
    meta["nonfinite"] = bad
    if "meta" in arrays:
        meta.update(json.loads(str(arrays["meta"])))
    labels = np.asarray(arrays["labels"]).astype(str) if "labels" in arrays else None
    try:
        return MarkerData(
            times=times,
            positions=positions,
            names=names,
            rate_hz=float(rate),
            source=str(p),
            labels=labels,
            frame_arrays=frame_arrays,
            meta=meta,
            segments=segments,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None


def write_npz(data: MarkerData, path: str | Path) -> None:
    """Write marker data (metres) with times, labels and joint angles when present."""
    arrays: dict[str, Any] = {
        "positions": data.positions,
        "names": np.array(data.names, dtype=str),
        "times": data.times,
        "rate_hz": np.float64(data.rate_hz),
        "units": np.array("m"),
        "labels": np.asarray(data.labels, dtype=str),
        "segments": np.asarray(data.segments, dtype=np.int64),
    }
    if "joint_angles" in data.frame_arrays:
        arrays["joint_angles"] = np.asarray(data.frame_arrays["joint_angles"])
        names = data.meta.get("joint_names")
        if names is not None:
            arrays["joint_names"] = np.array(list(names), dtype=str)
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


READERS = {
    ".c3d": read_c3d,
    ".tsv": read_qualisys_tsv,
    ".npz": read_npz,
}


def read_any(path: str | Path) -> MarkerData:
    """Read a file by its extension (.c3d, .tsv, .npz; .csv with automatic marker columns)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        with _existing(p).open(encoding="utf-8", errors="replace") as fh:
            head = [h.strip() for h in fh.readline().split(",")]
        time_col = next((h for h in head if h.lower() in ("time", "t", "time_s", "seconds")), None)
        if time_col is None:
            raise UserError(
                f"{p}: a CSV file without a 'time' column needs a config naming its columns "
                "(type: csv, path, time_column or rate_hz, markers)"
            )
        return read_csv(p, time_column=time_col)
    reader = READERS.get(suffix)
    if reader is None:
        raise UserError(
            f"{p}: unknown motion-capture format {suffix!r} (known: .c3d, .tsv, .csv, .npz)"
        )
    return reader(p)
