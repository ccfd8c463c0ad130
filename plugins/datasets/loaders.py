"""Dataset plugins that read recorded motion capture: ``c3d``, ``qualisys-tsv``, ``csv``, ``npz``.

Each reads its file in :meth:`load` (never in ``__init__``), converts to metres, applies the
shared processing options (marker map, time ranges, dropout policy, resampling, labels) and
returns the configured pose feature as a :class:`~sparsectl.types.PoseSequence`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import Field

from sparsectl.plugin import Dataset
from sparsectl.plugins.datasets.markers import MarkerData
from sparsectl.plugins.datasets.processing import MocapOptions, to_sequence
from sparsectl.types import PoseSequence


class _FileOptions(MocapOptions):
    path: str = Field(description="The file (relative to the working directory).")


FileConfigT = TypeVar("FileConfigT", bound=_FileOptions)


class _FileDataset(Dataset[FileConfigT]):
    """Shared behaviour: read the file, process, remember a summary for metrics()."""

    _summary: dict[str, float] | None = None  # of the last load()

    def read(self) -> MarkerData:
        """The raw marker data of the file (metres, NaN where missing)."""
        raise NotImplementedError

    def _path(self) -> Path:
        path = Path(self.config.path).expanduser()
        base = self.context.get("base_dir")
        if not path.is_absolute() and base is not None:
            path = Path(base) / path
        return path

    def load(self) -> PoseSequence:
        from sparsectl.plugins.datasets.rr_log import log_markers

        raw = self.read()
        log_markers(self.recorder, raw)
        seq = to_sequence(raw, self.config)
        self._summary = {
            "frames": len(seq),
            "rate_hz": float(seq.meta["rate_hz"]),
            "valid_fraction": float(np.mean(np.asarray(seq.mask))) if len(seq) else 0.0,
        }
        self.recorder.text(
            "log",
            f"{seq.meta['source']}: {len(seq)} frames x {seq.poses.shape[1]} "
            f"({seq.meta['feature']}), {100 * self._summary['valid_fraction']:.1f} % valid",
        )
        return seq

    def metrics(self) -> dict[str, Any]:
        return dict(self._summary or {})


class C3DDataset(_FileDataset["C3DDataset.Config"]):
    """A C3D file (Vicon, Qualisys, ... exchange format), read with ezc3d."""

    class Config(_FileOptions):
        type: Literal["c3d"] = "c3d"
        path: str = Field(description="The .c3d file (relative to the working directory).")

    def read(self) -> MarkerData:
        from sparsectl.plugins.datasets.readers import read_c3d

        return read_c3d(self._path())


class QualisysTSVDataset(_FileDataset["QualisysTSVDataset.Config"]):
    """A Qualisys Track Manager 3-D TSV export (mm, 0 or empty for missing)."""

    class Config(_FileOptions):
        type: Literal["qualisys-tsv"] = "qualisys-tsv"
        path: str = Field(description="The .tsv file (relative to the working directory).")

    def read(self) -> MarkerData:
        from sparsectl.plugins.datasets.readers import read_qualisys_tsv

        return read_qualisys_tsv(self._path())


class CSVDataset(_FileDataset["CSVDataset.Config"]):
    """A CSV with a header row: a column mapping says which columns are time, markers, joints."""

    class Config(_FileOptions):
        type: Literal["csv"] = "csv"
        path: str = Field(description="The .csv file (relative to the working directory).")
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
        units: Literal["m", "cm", "mm"] = Field(
            default="m", description="Length unit of the marker columns."
        )
        delimiter: str = Field(
            default=",", min_length=1, max_length=1, description="Field separator."
        )

    def read(self) -> MarkerData:
        from sparsectl.plugins.datasets.readers import read_csv

        c = self.config
        return read_csv(
            self._path(),
            markers=c.markers,
            time_column=c.time_column,
            rate_hz=c.rate_hz,
            units=c.units,
            joint_columns=c.joint_columns or None,
            label_column=c.label_column,
            delimiter=c.delimiter,
        )


class NPZDataset(_FileDataset["NPZDataset.Config"]):
    """A NumPy ``.npz`` with positions (N, M, 3), names, times or rate_hz (see readers)."""

    class Config(_FileOptions):
        type: Literal["npz"] = "npz"
        path: str = Field(description="The .npz file (relative to the working directory).")

    def read(self) -> MarkerData:
        from sparsectl.plugins.datasets.readers import read_npz

        return read_npz(self._path())
