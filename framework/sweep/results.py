"""A sweep's results: one row per run, a summary over seeds per point, and plots.

``results.csv`` (and ``results.parquet`` when pyarrow is installed) has, per run: ``run_id``,
``point``, ``seed``, the swept values (one column per axis, named by its dotted path; a labelled
value shows its label), ``status``, ``wall_time_s``, ``node``, ``error``, then every scalar of
its metrics.json under its dotted name (``grasp.success_rate``, ``latency_ms.tick.p99``; a list
of records is keyed by each record's ``task`` or ``name``: ``grasp.tasks.power-bottle.success``).
Lists of numbers, the traceback and the summary texts are not columns.

    import pandas as pd
    df = pd.read_parquet("sweeps/grasp/20261224-101500/results.parquet")
    ok = df[df.status == "ok"]
    ok.groupby(["embedder", "embedder.to_pose_method"])["grasp.success_rate"].agg(["mean", "std"])
"""

from __future__ import annotations

import csv
import fnmatch
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from sparsectl.sweep.engine import RunOutcome
from sparsectl.sweep.spec import Sweep

__all__ = ["flatten", "plot", "rows", "summarise", "write_table"]

FIXED = ("run_id", "point", "seed")
RUN_COLUMNS = ("status", "wall_time_s", "node", "error")
NOT_COLUMNS = ("traceback", "summary", "status", "wall_time_s", "error", "node")
"""metrics.json keys that are not metric columns (texts, or already a column of their own)."""


def _record_key(item: Mapping[str, Any], index: int, names: set[str]) -> str:
    for key in ("task", "name"):
        value = item.get(key)
        if isinstance(value, str) and value and value not in names:
            names.add(value)
            return value
    return str(index)


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Scalars of a nested metrics mapping under dotted names (lists of records keyed by their
    ``task``/``name``, else by index; lists of plain values are left out)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, list):
            if value and all(isinstance(v, Mapping) for v in value):
                names: set[str] = set()
                for i, item in enumerate(value):
                    out.update(flatten(item, f"{name}.{_record_key(item, i, names)}."))
        elif value is None or isinstance(value, bool | int | float | str):
            out[name] = value
    return out


def rows(sweep: Sweep, outcomes: Iterable[RunOutcome]) -> list[dict[str, Any]]:
    """One row per run: ids, swept values, status, wall time, node, error, metric scalars."""
    table = []
    for o in outcomes:
        spec = o.spec
        row: dict[str, Any] = {"run_id": spec.run_id, "point": spec.point, "seed": spec.seed}
        row.update(spec.labels())
        row.update(
            status=o.status,
            wall_time_s=o.wall_s,
            node=o.node or o.metrics.get("node"),
            error=o.metrics.get("error"),
        )
        metrics = {k: v for k, v in o.metrics.items() if k not in NOT_COLUMNS}
        for key, value in flatten(metrics).items():
            row[f"metrics.{key}" if key in row else key] = value
        table.append(row)
    return table


def _columns(table: Sequence[Mapping[str, Any]]) -> list[str]:
    return list(dict.fromkeys(k for row in table for k in row))


def _uniform(values: list[Any]) -> list[Any]:
    """One type per column (parquet needs it): ints among floats become floats, a column of
    mixed kinds becomes text."""
    present = [v for v in values if v is not None]
    if all(isinstance(v, bool) for v in present) or all(isinstance(v, str) for v in present):
        return values
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        if any(isinstance(v, float) for v in present):
            return [None if v is None else float(v) for v in values]
        return values
    return [None if v is None else str(v) for v in values]


def write_table(table: Sequence[Mapping[str, Any]], folder: Path) -> list[str]:
    """results.csv, and results.parquet when pyarrow is installed; returns notes to print."""
    columns = _columns(table)
    with open(folder / "results.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        writer.writerows(table)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return ["pyarrow is not installed: results.parquet not written (results.csv is)"]
    data = {c: _uniform([row.get(c) for row in table]) for c in columns}
    pq.write_table(pa.table(data), folder / "results.parquet")
    return []


def _numbers(values: Iterable[Any]) -> list[float]:
    """The finite numbers among ``values``; a bool counts as 0 or 1 (its mean is a rate)."""
    return [float(v) for v in values if isinstance(v, int | float) and math.isfinite(v)]


def selected_metrics(sweep: Sweep, table: Sequence[Mapping[str, Any]]) -> list[str]:
    """The numeric columns the sweep file's ``metrics`` patterns name (default: wall time)."""
    patterns = list(sweep.metrics) or ["wall_time_s"]
    skip = {*FIXED, *sweep.axes}
    columns = [c for c in _columns(table) if c not in skip]
    chosen = [c for c in columns if any(fnmatch.fnmatchcase(c, p) for p in patterns)]
    return [c for c in chosen if _numbers(row.get(c) for row in table)]


def _stats(values: Sequence[float]) -> tuple[float, float]:
    n = len(values)
    mean = sum(values) / n
    spread = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return mean, spread


def summarise(sweep: Sweep, table: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per point: the swept values, runs ok / all, and each selected metric's mean and sample
    standard deviation over the point's ok runs (its seeds)."""
    metrics = selected_metrics(sweep, table)
    out = []
    for point in sorted({row["point"] for row in table}):
        group = [row for row in table if row["point"] == point]
        ok = [row for row in group if row["status"] == "ok"]
        entry: dict[str, Any] = {a: group[0].get(a) for a in sweep.axes}
        entry.update(point=point, runs=len(group), ok=len(ok))
        for m in metrics:
            values = _numbers(row.get(m) for row in ok)
            entry[f"{m}.mean"], entry[f"{m}.std"] = _stats(values) if values else (None, None)
        out.append(entry)
    return out


def format_summary(sweep: Sweep, summary: Sequence[Mapping[str, Any]]) -> str:
    """The summary as a text table: swept values, ok/runs, then ``mean ± std`` per metric."""
    metrics = [
        k.removesuffix(".mean") for k in (summary[0] if summary else {}) if k.endswith(".mean")
    ]
    head = [*sweep.axes, "ok/runs", *metrics]
    body = []
    for entry in summary:
        cells = [str(entry.get(a)) for a in sweep.axes] + [f"{entry['ok']}/{entry['runs']}"]
        for m in metrics:
            mean, std = entry[f"{m}.mean"], entry[f"{m}.std"]
            cells.append("-" if mean is None else f"{mean:.4g} ± {std:.2g}")
        body.append(cells)
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in [head, *body]
    )


def write_summary(summary: Sequence[Mapping[str, Any]], folder: Path) -> None:
    with open(folder / "summary.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=_columns(summary))
        writer.writeheader()
        writer.writerows(summary)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")


def plot(sweep: Sweep, summary: Sequence[Mapping[str, Any]], folder: Path) -> list[Path]:
    """PNG per selected metric and numeric axis: the metric's mean against the axis, one line
    per combination of the other axes' values, error bars = std over seeds. A sweep without a
    numeric axis gets one bar chart per metric over its points."""
    if not summary:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    metrics = [k.removesuffix(".mean") for k in summary[0] if k.endswith(".mean")]
    x_axes: list[str | None] = [*sweep.numeric_axes()] or [None]
    written = []
    for m in metrics:
        for x_axis in x_axes:
            others = [a for a in sweep.axes if a != x_axis]
            fig, ax = plt.subplots(figsize=(6.4, 4.2))
            if x_axis is None:
                entries = [e for e in summary if e[f"{m}.mean"] is not None]
                labels = [", ".join(str(e[a]) for a in others) or str(e["point"]) for e in entries]
                ax.bar(
                    range(len(entries)),
                    [e[f"{m}.mean"] for e in entries],
                    yerr=[e[f"{m}.std"] for e in entries],
                    capsize=3,
                )
                ax.set_xticks(range(len(entries)), labels, rotation=45, ha="right", fontsize=7)
                ax.set_xlabel(", ".join(others) or "point")
            else:
                lines: dict[str, list[Mapping[str, Any]]] = {}
                for e in summary:
                    key = ", ".join(f"{a}={e[a]}" for a in others)
                    lines.setdefault(key, []).append(e)
                for key, entries in lines.items():
                    entries = sorted(
                        (e for e in entries if e[f"{m}.mean"] is not None), key=lambda e: e[x_axis]
                    )
                    ax.errorbar(
                        [e[x_axis] for e in entries],
                        [e[f"{m}.mean"] for e in entries],
                        yerr=[e[f"{m}.std"] for e in entries],
                        marker="o",
                        capsize=3,
                        label=key or None,
                    )
                ax.set_xlabel(x_axis)
                if len(lines) > 1:
                    ax.legend(fontsize=7)
            ax.set_ylabel(m)
            ax.set_title(f"{sweep.name}: {m} (mean ± std over seeds)", fontsize=9)
            fig.tight_layout()
            path = folder / f"{_slug(m)}__{_slug(x_axis or 'points')}.png"
            fig.savefig(path, dpi=100)
            plt.close(fig)
            written.append(path)
    return written
