"""Dataset plugins that read recorded motion capture: ``c3d``, ``qualisys-tsv``, ``csv``, ``npz``.

Each reads its files in :meth:`load` (never in ``__init__``): one path, a glob, a list, or
``files`` entries with per-file labels and facts; every file is a segment of its own (a time
restart or a trial column splits it further). It converts to metres, applies the shared
processing options (marker map, time ranges, dropout policy, resampling, every, labels) and
returns the configured pose feature as a :class:`~sparsectl.types.PoseSequence`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from sparsectl.errors import UserError
from sparsectl.plugin import Dataset
from sparsectl.plugins.datasets.markers import MarkerData, concat
from sparsectl.plugins.datasets.processing import MocapOptions, to_sequence
from sparsectl.types import PoseSequence


class FileEntry(BaseModel):
    """One file of a dataset with facts about it (who, what object, ...)."""

    model_config = ConfigDict(extra="forbid")

    path: str = Field(description="The file, or a glob matching several (relative: base_dir).")
    label: str | None = Field(
        default=None, description="Motion label of the file's frames that have none."
    )
    meta: dict[str, str | int | float] = Field(
        default_factory=dict,
        description="Facts kept with every segment of the file (e.g. person: s3, object: cup).",
    )


class _FileOptions(MocapOptions):
    path: str | list[str] | None = Field(
        default=None,
        description="The file, a glob, or a list of files/globs (relative paths start at the "
        "run's base_dir; globs are sorted). Each file is a segment of its own (or several).",
    )
    files: list[FileEntry] = Field(
        default_factory=list,
        description="Instead of path: files with per-file labels and facts.",
    )
    time_restarts: Literal["segment", "error"] = Field(
        default="segment",
        description="A time column that goes back starts a new segment (a trial with its own "
        "clock) or is an error.",
    )
    nonfinite: Literal["error", "mask"] = Field(
        default="error",
        description="Empty, NaN or infinite joint cells (and infinite marker cells): an error "
        "naming file, row and column, or masked frames (counted per file and column).",
    )

    @model_validator(mode="after")
    def _one_source(self) -> _FileOptions:
        if (self.path is None) == (not self.files):
            raise ValueError("give either path (a file, glob or list) or files, not both")
        return self


FileConfigT = TypeVar("FileConfigT", bound=_FileOptions)

_GLOB_CHARS = set("*?[")


class _FileDataset(Dataset[FileConfigT]):
    """Shared behaviour: read the files, process, remember a summary for metrics()."""

    _summary: dict[str, Any] | None = None  # of the last load()

    def read_file(self, path: Path) -> MarkerData:
        """The raw marker data of one file (metres, NaN where missing)."""
        raise NotImplementedError

    def _base(self) -> Path | None:
        base = self.context.get("base_dir")
        return Path(base) if base is not None else None

    def _resolve(self, pattern: str) -> list[Path]:
        path = Path(pattern).expanduser()
        base = self._base()
        if not path.is_absolute() and base is not None:
            path = base / path
        if not _GLOB_CHARS & set(pattern):
            return [path]
        anchor = Path(path.anchor) if path.is_absolute() else Path()
        found = sorted(p for p in anchor.glob(str(path.relative_to(anchor))) if p.is_file())
        if not found:
            raise UserError(f"{path}: no file matches this pattern")
        return found

    def entries(self) -> list[tuple[Path, FileEntry | None]]:
        """Every file of the dataset, in order, with its entry (None for plain paths)."""
        c = self.config
        if c.files:
            return [(p, e) for e in c.files for p in self._resolve(e.path)]
        paths = [c.path] if isinstance(c.path, str) else list(c.path or [])
        return [(p, None) for pat in paths for p in self._resolve(pat)]

    def read(self) -> MarkerData:
        """All files' raw data, one after another; each file's segments are its own.

        ``meta["files"]`` lists per file its frames, segments and non-finite cells per column.
        """
        parts: list[MarkerData] = []
        files: list[dict[str, Any]] = []
        for path, entry in self.entries():
            data = self.read_file(path)
            facts: dict[str, Any] = {"file": str(path), **(entry.meta if entry else {})}
            info = data.meta.get("segment_info", {})
            seg_ids = [int(data.segments[a]) for a, _ in data.segment_bounds()]  # type: ignore[index]
            labels = data.labels
            if entry is not None and entry.label is not None:
                assert labels is not None
                labels = np.where(labels == "", entry.label, labels)
            data = replace(
                data,
                labels=labels,
                meta={
                    **data.meta,
                    "segment_info": {s: {**facts, **info.get(s, {})} for s in seg_ids},
                },
            )
            parts.append(data)
            files.append(
                {
                    "file": str(path),
                    "frames": data.n_frames,
                    "segments": len(seg_ids),
                    "nonfinite": dict(data.meta.get("nonfinite", {})),
                    **(entry.meta if entry else {}),
                }
            )
        source = (
            parts[0].source if len(parts) == 1 else f"{parts[0].source} (+{len(parts) - 1} files)"
        )
        out = concat(parts, source=source) if len(parts) > 1 else parts[0]
        return replace(out, meta={**out.meta, "files": files})

    def load(self) -> PoseSequence:
        from sparsectl.plugins.datasets.rr_log import log_markers

        raw = self.read()
        log_markers(self.recorder, raw)
        seq = to_sequence(raw, self.config, self._base())
        self._summary = {
            "frames": len(seq),
            "rate_hz": float(seq.meta["rate_hz"]),
            "valid_fraction": float(np.mean(np.asarray(seq.mask))) if len(seq) else 0.0,
            "segments": seq.n_segments,
            "files": len(raw.meta["files"]),
            "nonfinite": {f["file"]: f["nonfinite"] for f in raw.meta["files"] if f["nonfinite"]},
        }
        self.recorder.text(
            "log",
            f"{seq.meta['source']}: {len(seq)} frames x {seq.poses.shape[1]} "
            f"({seq.meta['feature']}), {seq.n_segments} segment(s), "
            f"{100 * self._summary['valid_fraction']:.1f} % valid",
        )
        return seq

    def metrics(self) -> dict[str, Any]:
        return dict(self._summary or {})


class C3DDataset(_FileDataset["C3DDataset.Config"]):
    """A C3D file (Vicon, Qualisys, ... exchange format), read with ezc3d."""

    class Config(_FileOptions):
        type: Literal["c3d"] = "c3d"

    def read_file(self, path: Path) -> MarkerData:
        from sparsectl.plugins.datasets.readers import read_c3d

        return read_c3d(path, nonfinite=self.config.nonfinite)


class QualisysTSVDataset(_FileDataset["QualisysTSVDataset.Config"]):
    """A Qualisys Track Manager 3-D TSV export (mm, 0 or empty for missing)."""

    class Config(_FileOptions):
        type: Literal["qualisys-tsv"] = "qualisys-tsv"

    def read_file(self, path: Path) -> MarkerData:
        from sparsectl.plugins.datasets.readers import read_qualisys_tsv

        c = self.config
        return read_qualisys_tsv(path, time_restarts=c.time_restarts, nonfinite=c.nonfinite)


class CSVDataset(_FileDataset["CSVDataset.Config"]):
    """A CSV with a header row: a column mapping says which columns are time, markers, joints."""

    class Config(_FileOptions):
        type: Literal["csv"] = "csv"
        time_column: str | None = Field(
            default=None, description="Column of times in seconds (none: use rate_hz)."
        )
        rate_hz: float | None = Field(
            default=None,
            gt=0,
            le=100000,
            description="Sampling rate (Hz); required without time_column, checked with it.",
        )
        markers: dict[str, list[str]] | None = Field(
            default=None,
            description="Marker name -> its [x, y, z] columns; null: find '<name>.x', "
            "'<name>_x' or '<name> X' triples.",
        )
        joint_columns: list[str] = Field(
            default_factory=list, description="Columns of joint angles (rad) for 'joint-angles'."
        )
        label_column: str | None = Field(
            default=None, description="Column of per-row motion labels."
        )
        segment_column: str | list[str] | None = Field(
            default=None,
            description="Column(s) naming the trial (e.g. [person, object, trial]): a new "
            "segment starts where one of their values changes.",
        )
        units: Literal["m", "cm", "mm"] = Field(
            default="m", description="Length unit of the marker columns."
        )
        delimiter: str = Field(
            default=",", min_length=1, max_length=1, description="Field separator."
        )

    def read_file(self, path: Path) -> MarkerData:
        from sparsectl.plugins.datasets.readers import read_csv

        c = self.config
        seg = [c.segment_column] if isinstance(c.segment_column, str) else c.segment_column
        return read_csv(
            path,
            markers=c.markers,
            time_column=c.time_column,
            rate_hz=c.rate_hz,
            units=c.units,
            joint_columns=c.joint_columns or None,
            label_column=c.label_column,
            segment_columns=seg,
            delimiter=c.delimiter,
            time_restarts=c.time_restarts,
            nonfinite=c.nonfinite,
        )


class NPZDataset(_FileDataset["NPZDataset.Config"]):
    """A NumPy ``.npz`` with positions (N, M, 3), names, times or rate_hz (see readers)."""

    class Config(_FileOptions):
        type: Literal["npz"] = "npz"

    def read_file(self, path: Path) -> MarkerData:
        from sparsectl.plugins.datasets.readers import read_npz

        c = self.config
        return read_npz(path, time_restarts=c.time_restarts, nonfinite=c.nonfinite)
