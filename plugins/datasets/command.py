"""``sparsectl data PATH_OR_CONFIG [--json] [--plot out.png]``: what is in a recording.

PATH_OR_CONFIG is a motion-capture file (.c3d, .tsv, .npz, or .csv with a ``time`` column and
``<marker>.x``-style columns), a YAML file holding one dataset section (``type: c3d``,
``path: ...``), or a whole run config (its ``dataset:`` section is used, seeded as in a run).

Prints frames, rate, duration, markers, the missing fraction and longest gap per marker (and,
for a config, the pose feature it yields); ``--json`` prints the same as one JSON object;
``--plot`` writes a PNG of the marker trajectories and dropout.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from sparsectl.errors import UserError
from sparsectl.plugins.datasets.markers import MarkerData


def register(subparsers: Any) -> None:
    """Add the ``data`` subcommand (the ``sparsectl.commands`` entry point)."""
    p = subparsers.add_parser(
        "data",
        help="summarise a motion-capture file or a config's dataset (frames, rate, dropout)",
        description=(
            "Summarise a motion-capture file (.c3d, .tsv, .npz, or .csv with a 'time' column "
            "and '<marker>.x' columns), a YAML holding one dataset section (type: c3d, path: "
            "...), or a run config (its dataset: section, seeded as in a run): frames, rate, "
            "duration, markers, missing fraction and longest gap per marker."
        ),
    )
    p.add_argument("source", metavar="PATH_OR_CONFIG", help="a .c3d/.tsv/.csv/.npz file or a YAML")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="write marker trajectories and dropout")
    p.set_defaults(func=run)


def summarize(data: MarkerData) -> dict[str, Any]:
    """Frames, rate, duration, segments; per marker the missing fraction and longest gap;
    per joint (joint-angle data) its range and non-finite cells; per file what it holds."""
    from sparsectl.plugins.datasets.processing import longest_gap

    valid = data.valid
    bounds = data.segment_bounds()
    # a gap never runs across a segment boundary
    gaps = {
        n: max((longest_gap(valid[a:b, m]) for a, b in bounds), default=0)
        for m, n in enumerate(data.names)
    }
    out: dict[str, Any] = {
        "source": data.source,
        "format": data.meta.get("format", ""),
        "frames": data.n_frames,
        "rate_hz": data.rate_hz,
        "duration_s": round(data.duration_s, 6),
        "segments": len(bounds),
        "markers": list(data.names),
        "missing_fraction": {
            n: round(float(1.0 - valid[:, m].mean()), 6) for m, n in enumerate(data.names)
        },
        "longest_gap_frames": gaps,
        "longest_gap_s": {n: round(g / data.rate_hz, 6) for n, g in gaps.items()},
        "frames_with_missing": round(float((~valid).any(axis=1).mean()), 6) if valid.size else 0.0,
        "max_missing_at_once": int((~valid).sum(axis=1).max()) if valid.size else 0,
    }
    q = data.frame_arrays.get("joint_angles")
    if q is not None and np.asarray(q).ndim == 2:
        q = np.asarray(q, dtype=np.float64)
        names = tuple(data.meta.get("joint_names", ())) or tuple(f"q{j}" for j in range(q.shape[1]))
        ok = np.isfinite(q)
        # column ranges over the finite cells (+-inf for a column without any, not shown)
        lo = np.where(ok, q, np.inf).min(axis=0)
        hi = np.where(ok, q, -np.inf).max(axis=0)
        out["joints"] = {
            n: {
                "min": round(float(lo[j]), 6) if ok[:, j].any() else None,
                "max": round(float(hi[j]), 6) if ok[:, j].any() else None,
                "nonfinite": int((~ok[:, j]).sum()),
            }
            for j, n in enumerate(names)
        }
        out["frames_with_nonfinite_joint"] = round(float((~ok).any(axis=1).mean()), 6)
    files = data.meta.get("files")
    if files:
        out["files"] = files
    elif data.meta.get("nonfinite"):
        out["files"] = [{"file": data.source, "nonfinite": dict(data.meta["nonfinite"])}]
    assert data.labels is not None
    names_, counts = np.unique(data.labels, return_counts=True)
    labels = {str(k): int(c) for k, c in zip(names_, counts, strict=True) if k}
    if labels:
        out["labels"] = labels
    return out


def _load_yaml(path: Path) -> dict[str, Any]:
    import yaml

    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise UserError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise UserError(f"{path}: expected a mapping (a dataset section or a run config)")
    return doc


def _dataset_from_config(path: Path) -> Any:
    """Build the dataset plugin a YAML describes (seeded exactly as `sparsectl run` does).

    Relative file paths start at the config's ``base_dir`` (relative to the YAML's folder), by
    default the working directory, as in ``sparsectl run``.
    """
    from sparsectl.registry import registry

    doc = _load_yaml(path)
    if "dataset" in doc:
        from sparsectl import config as cfg
        from sparsectl.pipeline import slot_rng

        try:
            run_cfg = cfg.load(path)
        except cfg.ConfigError as exc:
            raise UserError(str(exc).splitlines()[0]) from None
        if run_cfg.dataset is None:
            raise UserError(f"{path}: the config has no dataset section")
        cls = registry.get("dataset", run_cfg.dataset.type)
        return cls.from_config(
            run_cfg.dataset,
            rng=slot_rng(run_cfg.seed, "dataset"),
            base_dir=Path(run_cfg.base_dir) if run_cfg.base_dir else None,
        )
    if "type" not in doc:
        raise UserError(f"{path}: neither a run config (no 'dataset:') nor a dataset ('type:')")
    from pydantic import ValidationError

    from sparsectl.pipeline import slot_rng
    from sparsectl.registry import PluginError

    try:
        cls = registry.get("dataset", str(doc["type"]))
    except PluginError as exc:
        raise UserError(f"{path}: {exc}") from None
    base = doc.pop("base_dir", None)
    base_dir = path.resolve().parent / str(base) if base is not None else Path.cwd().resolve()
    try:
        config = cls.Config.model_validate(doc)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(x) for x in err["loc"])
        raise UserError(f"{path}: {where}: {err['msg']}") from None
    return cls.from_config(config, rng=slot_rng(0, "dataset"), base_dir=base_dir)


def _raw(dataset: Any) -> MarkerData:
    for attr in ("read", "markers"):
        fn = getattr(dataset, attr, None)
        if callable(fn):
            return fn()
    raise UserError(f"dataset {dataset.name()!r} has no marker data to summarise")


def run(args: argparse.Namespace) -> int:
    """Summarise ``args.source``; returns the exit code."""
    from sparsectl.plugins.datasets.readers import read_any

    src = Path(args.source)
    if not src.exists():
        raise UserError(f"{src}: no such file")
    summary: dict[str, Any]
    if src.suffix.lower() in (".yaml", ".yml"):
        dataset = _dataset_from_config(src)
        with dataset:
            data = _raw(dataset)
            seq = dataset.load()
        summary = summarize(data)
        summary["config"] = str(src)
        summary["dataset"] = dataset.name()
        summary["sequence"] = {
            "feature": str(seq.meta.get("feature", "")),
            "frames": len(seq),
            "dims": int(seq.poses.shape[1]),
            "valid_fraction": round(float(np.mean(seq.mask)), 6) if len(seq) else 0.0,
            "rate_hz": float(seq.meta.get("rate_hz", data.rate_hz)),
            "segments": seq.n_segments,
        }
    else:
        data = read_any(src)
        summary = summarize(data)
    if args.plot:
        from sparsectl.plugins.datasets.plot import plot_markers

        plot_markers(data, args.plot)
        summary["plot"] = str(args.plot)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
    return 0


def format_summary(s: dict[str, Any]) -> str:
    """The human-readable table of a summary: markers and/or joints, whichever the data has."""
    lines = [
        f"source    {s['source']}",
        f"frames    {s['frames']}" + (f" in {s['segments']} segments" if s["segments"] > 1 else ""),
        f"rate      {s['rate_hz']:g} Hz",
        f"duration  {s['duration_s']:.3f} s",
    ]
    if s["markers"]:
        lines += [
            f"markers   {len(s['markers'])}",
            f"frames with a marker missing: {100 * s['frames_with_missing']:.2f} %  "
            f"(at most {s['max_missing_at_once']} at once)",
            "",
            f"{'marker':<22}{'missing %':>10}{'longest gap':>13}",
        ]
        for name in s["markers"]:
            gap = s["longest_gap_frames"][name]
            gap_txt = f"{gap} fr / {s['longest_gap_s'][name]:.2f} s" if gap else "-"
            lines.append(f"{name:<22}{100 * s['missing_fraction'][name]:>10.2f}{gap_txt:>19}")
    if "joints" in s:
        lines += [
            f"joints    {len(s['joints'])}",
            f"frames with a non-finite joint: {100 * s['frames_with_nonfinite_joint']:.2f} %",
            "",
            f"{'joint':<22}{'min (rad)':>11}{'max (rad)':>11}{'range (deg)':>13}{'non-finite':>12}",
        ]
        for name, j in s["joints"].items():
            if j["min"] is None:
                lines.append(f"{name:<22}{'-':>11}{'-':>11}{'-':>13}{j['nonfinite']:>12}")
                continue
            deg = np.degrees(j["max"] - j["min"])
            lines.append(
                f"{name:<22}{j['min']:>11.3f}{j['max']:>11.3f}{deg:>13.1f}{j['nonfinite']:>12}"
            )
    if not s["markers"] and "joints" not in s:
        lines.append("channels  none (no marker or joint columns)")
    bad = [f for f in s.get("files", []) if f.get("nonfinite")]
    if bad:
        lines += ["", "non-finite cells (masked):"]
        for f in bad:
            cells = ", ".join(f"{c} {n}" for c, n in f["nonfinite"].items())
            lines.append(f"  {f['file']}: {cells}")
    if len(s.get("files", [])) > 1:
        lines.append(f"files     {len(s['files'])}")
    if "labels" in s:
        lines += ["", "labels    " + ", ".join(f"{k} ({v})" for k, v in s["labels"].items())]
    if "sequence" in s:
        q = s["sequence"]
        lines += [
            "",
            f"dataset   {s['dataset']} -> feature {q['feature']}: {q['frames']} x {q['dims']}, "
            f"{100 * q['valid_fraction']:.1f} % valid, {q['rate_hz']:g} Hz, "
            f"{q['segments']} segment(s)",
        ]
    if "plot" in s:
        lines.append(f"plot      {s['plot']}")
    return "\n".join(lines)
