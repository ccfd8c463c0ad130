"""``sparsectl embed CONFIG [--set KEY=VALUE] [--out DIR] [--plot out.png] [--json] [--rrd out.rrd]
[--no-metrics]``: fit a config's embedder.

Builds the config's dataset and embedder exactly as ``sparsectl run`` seeds them (``--set``
overrides config values as in ``sparsectl run``; relative paths start at the config's
``base_dir``), fits the embedder on the valid frames, reports the neighbourhood graph
(components before bridging, the bridges added and their lengths) and prints its metrics (seed
000's consistency and continuity errors, trustworthiness, continuity, BP's removed edges;
``--no-metrics`` skips these O(N^2) figures). ``--out DIR`` saves the 2-D coordinates with
their frame, time, segment and label as ``embedding.npz`` and ``embedding.csv``, and the plot
as ``embedding.png``. ``--plot`` writes the embedding as the seeds draw it: points coloured by
motion label, a line between temporally adjacent frames (never across a segment boundary or a
gap); ``--rrd`` writes the same to a Rerun recording.
"""

from __future__ import annotations

import argparse
import json
import typing
from pathlib import Path
from typing import Any

import numpy as np

from sparsectl.errors import UserError
from sparsectl.plugin import Dataset


def register(subparsers: Any) -> None:
    """Add the ``embed`` subcommand (the ``sparsectl.commands`` entry point)."""
    p = subparsers.add_parser(
        "embed",
        help="fit a config's embedder on its dataset; print metrics, plot the embedding",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument("config", metavar="CONFIG", help="a run config with dataset and embedder")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set embedder.n_neighbors=12 (repeatable)",
    )
    p.add_argument(
        "--out", metavar="DIR", help="write embedding.npz, embedding.csv and embedding.png here"
    )
    p.add_argument("--plot", metavar="OUT.png", help="write the embedding as a PNG")
    p.add_argument("--rrd", metavar="OUT.rrd", help="write the embedding to a Rerun recording")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument(
        "--metrics",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="compute the embedding-quality metrics (O(N^2); --no-metrics skips them)",
    )
    p.set_defaults(func=run)


def label_colors(labels: np.ndarray) -> tuple[list[str], np.ndarray]:
    """Distinct labels (sorted) and an (N, 3) uint8 colour per frame: label k of n gets
    :func:`sparsectl.recording.label_colour` (k, n), as in the recording and the mouse window."""
    from sparsectl.recording import label_colour

    names = sorted(set(labels.tolist()))
    palette = np.array([label_colour(k, len(names)) for k in range(len(names))], np.uint8)
    return names, palette[np.searchsorted(names, labels)].reshape(-1, 3)


def _strips(emb: np.ndarray, runs: np.ndarray | None) -> list[np.ndarray]:
    """The embedding split into runs of temporally adjacent frames (one line each)."""
    if runs is None or len(runs) == 0:
        return [emb]
    cut = np.flatnonzero(np.diff(runs)) + 1
    return [part for part in np.split(emb, cut) if len(part)]


def plot_embedding(
    path: str, emb: np.ndarray, labels: np.ndarray, title: str, runs: np.ndarray | None = None
) -> None:
    """The seeds' figure: points by label, black lines between consecutive frames of a run
    (``runs``: :func:`~sparsectl.plugins.embedders._base.temporal_runs`; no line joins two)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names, colors = label_colors(labels)
    fig, ax = plt.subplots(figsize=(7, 6))
    for part in _strips(emb, runs):
        ax.plot(part[:, 0], part[:, 1], "-", color="black", lw=0.4, alpha=0.6, zorder=1)
    for n in names:
        sel = labels == n
        ax.scatter(
            emb[sel, 0], emb[sel, 1], s=10, color=colors[sel][0] / 255.0, label=n or "-", zorder=2
        )
    ax.set_title(title)
    ax.set_aspect("equal", adjustable="datalim")
    if len(names) <= 20:
        ax.legend(fontsize=7, markerscale=1.5, loc="best")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=120)
    except OSError as exc:
        raise UserError(f"{path}: cannot write the plot ({exc.strerror})") from None
    finally:
        plt.close(fig)


def log_embedding(
    recorder: Any,
    emb: np.ndarray,
    labels: np.ndarray,
    path: str = "",
    runs: np.ndarray | None = None,
) -> None:
    """Log the embedding to a sparsectl recorder: the points coloured by label, each label's
    name once at its points' centre, and the temporal lines (one strip per run of adjacent
    frames).

    Three entities whatever the number of labels: the points carry class ids, resolved by an
    annotation context on the same entity. An entity per label (and the blueprint override
    each then needs) made the web viewer take most of a minute to open a recording of 44
    labels (docs/review.md)."""
    if not getattr(recorder, "enabled", False):
        return
    import rerun as rr

    names, colors = label_colors(labels)
    ids = np.searchsorted(names, labels)
    shown = [n or "unlabelled" for n in names]
    prefix = f"{path}/" if path else ""
    context = rr.AnnotationContext(
        [rr.AnnotationInfo(id=k, label=n, color=colors[ids == k][0]) for k, n in enumerate(shown)]
    )
    # sizes in UI points (negative radii: constant on screen whatever the zoom) and no label
    # per point, in the data rather than as blueprint overrides; the context and the points in
    # one log call, one message: every message delays the web viewer's first frame
    # (docs/review.md)
    points = rr.Points2D(emb, class_ids=ids, radii=-2.0, show_labels=False)
    recorder.log(f"{prefix}points", context, points, static=True)
    centres = np.array([emb[ids == k].mean(axis=0) for k in range(len(names))]).reshape(-1, 2)
    recorder.log(
        f"{prefix}label_names",
        rr.Points2D(centres, class_ids=np.arange(len(names)), labels=shown, radii=0.0),
        static=True,
    )
    recorder.log(
        f"{prefix}trajectory",
        rr.LineStrips2D(_strips(emb, runs), colors=[[0, 0, 0]], radii=-0.5),
        static=True,
    )


def save_embedding(out_dir: Path, seq: Any, emb: np.ndarray) -> list[Path]:
    """``embedding.npz`` and ``embedding.csv``: per fitted frame its index in the dataset,
    time, segment, label and (x, y); the segments' facts (file, person, ...) as columns
    (``segment_<fact>`` arrays in the npz)."""
    mask = np.asarray(seq.mask, bool)
    frame = np.flatnonzero(mask)
    times = np.asarray(seq.times)[mask]
    seg = np.asarray(seq.segments)[mask]
    labels = np.asarray(seq.labels)[mask].astype(str)
    table = {int(r["id"]): r for r in seq.meta.get("segments", [])}
    skip = {"id", "start", "frames", "valid"}
    keys = list(dict.fromkeys(k for r in table.values() for k in r if k not in skip))
    facts = {k: np.array([str(table.get(int(g), {}).get(k, "")) for g in seg]) for k in keys}
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        npz, csv_path = out_dir / "embedding.npz", out_dir / "embedding.csv"
        arrays: dict[str, Any] = {
            "embedding": emb,
            "frame": frame,
            "time": times,
            "segment": seg,
            "label": labels,
            # prefixed: a fact named like savez's own arguments (file) must not collide
            **{f"segment_{k}": v for k, v in facts.items()},
        }
        with open(npz, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        import csv

        with open(csv_path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["frame", "time", "segment", *keys, "label", "x", "y"])
            for r in range(len(frame)):
                w.writerow(
                    [
                        int(frame[r]),
                        f"{times[r]:.6f}",
                        int(seg[r]),
                        *(facts[k][r] for k in keys),
                        labels[r],
                        repr(float(emb[r, 0])),
                        repr(float(emb[r, 1])),
                    ]
                )
    except OSError as exc:
        raise UserError(f"{out_dir}: cannot write the embedding ({exc.strerror})") from None
    return [npz, csv_path]


def run(args: argparse.Namespace) -> int:
    import time

    from sparsectl import config as cfg
    from sparsectl.pipeline import slot_rng
    from sparsectl.plugins.embedders._base import temporal_runs
    from sparsectl.plugins.embedders._graph import bridge_report
    from sparsectl.registry import registry

    src = Path(args.config)
    if not src.is_file():
        raise UserError(f"{src}: no such file")
    try:
        run_cfg = cfg.load(src, getattr(args, "set", None) or ())
    except cfg.ConfigError as exc:
        raise UserError(str(exc).splitlines()[0]) from None
    if run_cfg.dataset is None or run_cfg.embedder is None:
        raise UserError(f"{src}: `sparsectl embed` needs both a dataset and an embedder section")
    base_dir = Path(run_cfg.base_dir) if run_cfg.base_dir else None
    dcls = registry.get("dataset", run_cfg.dataset.type)
    dataset = typing.cast(
        Dataset[Any],
        dcls.from_config(run_cfg.dataset, rng=slot_rng(run_cfg.seed, "dataset"), base_dir=base_dir),
    )
    with dataset:
        seq = dataset.load()
    ecls = registry.get("embedder", run_cfg.embedder.type)
    embedder = typing.cast(
        Any,
        ecls.from_config(
            run_cfg.embedder, rng=slot_rng(run_cfg.seed, "embedder"), base_dir=base_dir
        ),
    )
    # the input check's first call imports scikit-learn (seconds on a loaded machine): not
    # part of the fit time reported
    import sklearn.utils.validation  # noqa: F401

    t0 = time.perf_counter()
    try:
        embedder.fit_sequence(seq)
    except ValueError as exc:
        raise UserError(f"{src}: embedder.{run_cfg.embedder.type}: {exc}") from None
    fit_s = time.perf_counter() - t0
    mask = np.asarray(seq.mask, bool)
    labels = np.asarray(seq.labels)[mask]
    runs = temporal_runs(np.asarray(seq.times)[mask], np.asarray(seq.segments)[mask])
    want_metrics = getattr(args, "metrics", True)
    metrics = {
        "config": str(src),
        "embedder": embedder.name(),
        "fit_s": round(fit_s, 4),
        "segments": seq.n_segments,
        **embedder.metrics(quality=want_metrics),
    }
    emb = embedder.embedding_
    title = f"{embedder.name()}: {src.name}"
    plots = [args.plot] if args.plot else []
    if getattr(args, "out", None):
        out_dir = Path(args.out)
        written = save_embedding(out_dir, seq, emb)
        plots.append(str(out_dir / "embedding.png"))
        metrics["out"] = [str(p) for p in written] + [str(out_dir / "embedding.png")]
    for path in plots:
        plot_embedding(path, emb, labels, title, runs)
    if args.plot:
        metrics["plot"] = args.plot
    if args.rrd:
        import rerun as rr

        from sparsectl.recording import Recorder

        stream = rr.RecordingStream("sparsectl-embed")
        stream.save(args.rrd)
        log_embedding(Recorder(stream, "/embedding"), emb, labels, runs=runs)
        stream.disconnect()
        metrics["rrd"] = args.rrd
    if args.json:
        print(json.dumps(metrics, indent=1, default=str))
        return 0
    n_seg = f", {seq.n_segments} segments" if seq.n_segments > 1 else ""
    print(
        f"{embedder.name()} on {int(mask.sum())} frames ({int((~mask).sum())} masked{n_seg}), "
        f"fit {fit_s:.2f} s"
    )
    if "graph_components_before_bridging" in metrics:
        ncomp = int(metrics["graph_components_before_bridging"])
        lengths = np.asarray(metrics.get("bridge_lengths_over_median_edge", []), dtype=float)
        print(f"  {bridge_report(lengths, ncomp)}")
    for k in ("consistency_error", "continuity_error", "trustworthiness", "continuity"):
        if k in metrics:
            print(f"  {k:18s} {metrics[k]:.4f}")
    if "removed_edges" in metrics:
        print(f"  removed_edges      {len(metrics['removed_edges'])}")
    for path in [*metrics.get("out", []), *(metrics[k] for k in ("plot", "rrd") if k in metrics)]:
        print(f"  wrote {path}")
    return 0
