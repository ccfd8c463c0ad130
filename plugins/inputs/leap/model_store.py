"""The shipped gesture model: a versioned data file, loaded (once per process), never retrained.

``models/gestures-v5.json`` is the MLP and its decision rule that ``sparsectl leap-train``
wrote from the shared real recordings (12 people) and seeded synthetic frames;
``models/gestures-v5.report.json`` is its training report (data hash, config, frames per class
and person, weights hash). The command that reproduces it bit for bit is in docs/leap.md and
in :data:`REPRODUCE`. A new training is a new version (a new file name), so a run's metrics
name the model it used.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sparsectl.plugins.inputs.leap.gesture_mlp import GestureMLP

__all__ = ["DEFAULT_MODEL", "REPRODUCE", "load_model", "report_path", "training_report"]

MODELS = Path(__file__).resolve().parent / "models"
DEFAULT_MODEL = MODELS / "gestures-v5.json"
REPRODUCE = (
    "sparsectl leap-train ../shared/data/leap_multimodal_users01-12 "
    "--config configs/leap_train.yaml --out plugins/inputs/leap/models/gestures-v5.json"
)

_LOADED: dict[tuple[str, int, int], GestureMLP] = {}


def load_model(path: str | Path | None = None) -> GestureMLP:
    """A saved gesture model (None: the shipped one), read once per process and file version.

    Raises ValueError naming the file when it is missing or not a gesture model.
    """
    p = Path(path) if path is not None else DEFAULT_MODEL
    try:
        st = p.stat()
    except OSError as exc:
        raise ValueError(f"{p}: {exc.strerror or exc}") from None
    key = (str(p.resolve()), st.st_mtime_ns, st.st_size)
    model = _LOADED.get(key)
    if model is None:
        model = _LOADED[key] = GestureMLP.load(p)
        model.provenance.setdefault("file", p.name)
    return model


def report_path(path: str | Path | None = None) -> Path:
    """Where a saved model's training report is (None: the shipped model's)."""
    return Path(path if path is not None else DEFAULT_MODEL).with_suffix(".report.json")


def training_report(path: str | Path | None = None) -> dict[str, Any]:
    """A saved model's training report (None: the shipped model's); {} when it has none."""
    import json

    p = report_path(path)
    return json.loads(p.read_text("utf-8")) if p.is_file() else {}
