"""``replay``: the cursor events of an earlier run, from its ``.rrd`` or from a CSV file.

From a recording: every cursor input logs each event it emits to ``/input/cursor`` (and clicks
to ``/input/click``) on the ``sim_time`` timeline, so the events come back with their times.
Rerun stores the points as 32-bit floats: a replayed cursor matches the original to about 1e-7
of its magnitude. From a CSV: a header with ``t``, ``x``, ``y`` and optionally ``click``
(0/1 or true/false), one event per row, times in seconds.

Each poll returns the events whose (shifted, scaled) time has come, in order; the device is done
after the last one.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.errors import UserError
from sparsectl.plugin import PluginConfig
from sparsectl.plugins.inputs.cursor.base import CursorDevice
from sparsectl.types import Event, FloatArray

__all__ = ["ReplayCursor", "read_rrd_cursor", "read_csv_cursor"]


def read_rrd_cursor(
    path: str | Path, entity: str = "/input/cursor", click_entity: str = "/input/click"
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Times (N,), points (N, 2) and click flags (N,) of the cursor events in a recording."""
    from rerun.chunk import RrdReader

    times: list[np.ndarray] = []
    points: list[np.ndarray] = []
    clicks: list[np.ndarray] = []
    for chunk in RrdReader(str(path)).stream().to_chunks():
        ent = str(chunk.entity_path)
        if ent not in (entity, click_entity):
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "sim_time" not in names or "Points2D:positions" not in names:
            continue
        t = batch.column("sim_time").cast("int64").to_numpy(zero_copy_only=False) * 1e-9
        pos = batch.column("Points2D:positions").to_pylist()
        keep = [k for k, p in enumerate(pos) if p]
        if ent == entity:
            times.append(t[keep])
            points.append(np.array([pos[k][0] for k in keep], float).reshape(-1, 2))
        else:
            clicks.append(t[keep])
    if not times:
        raise UserError(f"{path}: no cursor events at {entity} (was it recorded with rrd: true?)")
    T = np.concatenate(times)
    P = np.concatenate(points)
    order = np.argsort(T, kind="stable")
    T, P = T[order], P[order]
    C = np.zeros(len(T), bool)
    if clicks:
        ct = np.concatenate(clicks)
        C = np.isin(np.round(T, 9), np.round(ct, 9))
    return T, P, C


def read_csv_cursor(path: str | Path) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Times, points and click flags from a CSV with columns t, x, y[, click]."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        fields = [f.strip() for f in reader.fieldnames or []]
        missing = {"t", "x", "y"} - set(fields)
        if missing:
            raise UserError(
                f"{path}: a cursor CSV needs the columns t, x, y (missing: "
                f"{', '.join(sorted(missing))}; has: {', '.join(fields) or 'none'})"
            )
        T, P, C = [], [], []
        for line, row in enumerate(reader, start=2):
            row = {k.strip(): (v or "").strip() for k, v in row.items() if k is not None}
            try:
                T.append(float(row["t"]))
                P.append((float(row["x"]), float(row["y"])))
            except ValueError as exc:
                raise UserError(f"{path}:{line}: not a number ({exc})") from exc
            C.append(row.get("click", "0").lower() in ("1", "true", "yes"))
    if not T:
        raise UserError(f"{path}: no rows")
    t = np.array(T)
    if np.any(np.diff(t) < 0):
        raise UserError(f"{path}: times must not decrease")
    p = np.array(P, float)
    if not np.all(np.isfinite(p)) or not np.all(np.isfinite(t)):
        raise UserError(f"{path}: times and points must be finite")
    return t, p, np.array(C, bool)


class ReplayCursor(CursorDevice["ReplayCursor.Config"]):
    """Cursor events of an earlier run (its recording.rrd) or of a CSV file."""

    class Config(PluginConfig):
        type: Literal["replay"] = "replay"
        path: str = Field(
            "recording.rrd",
            min_length=1,
            description="A run's recording.rrd (or its run folder), or a CSV with columns t, x, "
            "y[, click].",
        )
        format: Literal["auto", "rrd", "csv"] = Field(
            "auto", description="File format; 'auto' goes by the file name."
        )
        entity: str = Field("/input/cursor", description="Entity path of the cursor in an .rrd.")
        offset_s: float = Field(
            0.0, description="Shift: an event recorded at t is replayed at (t - offset_s) / speed."
        )
        speed: float = Field(1.0, gt=0.0, le=100.0, description="Playback speed factor.")

    def open(self) -> ReplayCursor:
        super().open()
        cfg = self.config
        path = Path(cfg.path)
        if path.is_dir():
            path = path / "recording.rrd"
        if not path.exists():
            raise UserError(f"replay: no such file {path}")
        fmt = cfg.format
        if fmt == "auto":
            fmt = "csv" if path.suffix.lower() in (".csv", ".txt") else "rrd"
        if fmt == "rrd":
            t, p, c = read_rrd_cursor(path, cfg.entity)
        else:
            t, p, c = read_csv_cursor(path)
        self.times = (t - cfg.offset_s) / cfg.speed
        self.points = p
        self.clicks = c
        self._next = 0
        return self

    def poll(self, t: float) -> Sequence[Event]:
        out: list[Event] = []
        n = len(self.times)
        while self._next < n and self.times[self._next] <= t + 1e-9:
            k = self._next
            out.append(self._emit(max(float(self.times[k]), 0.0), self.points[k], self.clicks[k]))
            self._next += 1
        return out

    def done(self) -> bool:
        return "times" in self.__dict__ and self._next >= len(self.times)

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        if "times" in self.__dict__:
            out["recorded_events"] = int(len(self.times))
        return out
