"""Reviewing runs: ``sparsectl view`` and the run folder's ``summary.md`` and plots.

``sparsectl view RUN_DIR|RRD ...`` opens runs in one viewer: the native viewer where a
display exists, otherwise (or with ``--web``) the web viewer bundled in rerun-sdk, served on
127.0.0.1 only, printing its URL; the runs' headline metrics are printed side by side.

- One run opens on its layout (:mod:`sparsectl.blueprint`). The native viewer reads the run's
  own file; the web viewer is served a copy with the layout first (:func:`write_review`).
- Several runs (two seeds, two embedders, a sweep's folder) open side by side in one
  recording: Rerun shows one recording per viewport, so their data is copied into one, each
  run's under ``/runs/<id>/``, on a layout with a column per run: its metrics summary as text
  over the same views as its own layout (:class:`sparsectl.blueprint.Comparison`).

Every run folder with a recording also gets ``summary.md`` (the headline metrics) and
``signals.png`` (each time-series view of the layout as a plot), readable without a viewer.
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sparsectl.errors import UserError

RECORDING = "recording.rrd"
PLOT_POINTS = 2000


@dataclass
class Run:
    """One run to review: a name, its recording and its metrics (None without metrics.json)."""

    name: str
    rrd: Path
    metrics: dict[str, Any] | None


def find_runs(paths: list[str]) -> list[Run]:
    """Runs from run folders, ``.rrd`` files, or folders of run folders (a sweep)."""
    import json

    runs: list[Run] = []
    for arg in paths:
        p = Path(arg)
        if p.is_file() and p.suffix == ".rrd":
            rrds = [p]
        elif p.is_dir() and (p / RECORDING).is_file():
            rrds = [p / RECORDING]
        elif p.is_dir():
            rrds = sorted(p.glob(f"*/{RECORDING}")) or sorted(p.glob(f"*/*/{RECORDING}"))
            if not rrds:
                raise UserError(f"{arg}: no {RECORDING} in this folder or its run folders")
        else:
            raise UserError(f"{arg}: not a run folder nor an .rrd file")
        for rrd in rrds:
            mpath = rrd.parent / "metrics.json"
            metrics = json.loads(mpath.read_text(encoding="utf-8")) if mpath.is_file() else None
            name = rrd.parent.name if rrd.name == RECORDING else rrd.stem
            runs.append(Run(name, rrd, metrics))
    return runs


# ---------------------------------------------------------------- headline metrics


def headline(metrics: dict[str, Any]) -> dict[str, str]:
    """The figures a reviewer looks at first: outcome, length, loop latency, and each
    plugin's top-level numbers and summary line."""
    out: dict[str, str] = {}
    for key in ("status", "ended_by", "ticks", "sim_time_s", "wall_time_s", "error"):
        if key in metrics:
            out[key] = _fmt(metrics[key])
    tick = metrics.get("latency_ms", {}).get("tick")
    if tick:
        out["tick p50 / p99 (ms)"] = f"{_fmt(tick['p50'])} / {_fmt(tick['p99'])}"
    for slot in ("dataset", "embedder", "input", "robot", "perception", "grasp"):
        facts = metrics.get(slot)
        if not isinstance(facts, dict):
            continue
        for k, v in facts.items():
            if isinstance(v, (int, float, str)) and not isinstance(v, bool):
                out[f"{slot}.{k}"] = _fmt(v)
    for slot, text in metrics.get("summary", {}).items():
        out[f"{slot} summary"] = str(text).replace("\n", " ")
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v).replace("|", "\\|")


def compare_table(runs: list[Run]) -> str:
    """The runs' headline metrics as one markdown table, a column per run."""
    heads = [headline(r.metrics or {}) for r in runs]
    keys: list[str] = []
    for h in heads:
        keys += [k for k in h if k not in keys]
    lines = ["| | " + " | ".join(r.name for r in runs) + " |"]
    lines.append("|---" * (len(runs) + 1) + "|")
    for k in keys:
        lines.append(f"| {k} | " + " | ".join(h.get(k, "") for h in heads) + " |")
    return "\n".join(lines)


def summary_markdown(run: Run) -> str:
    """A run's headline metrics as markdown, for the top of its column in a comparison: the
    figures run on in one paragraph (a short view shows most of them), then each plugin's
    summary as it prints it (its lines kept: some are tables)."""
    if run.metrics is None:
        return f"no metrics.json beside `{run.rrd}`"
    head = headline(run.metrics)
    figures = " · ".join(f"**{k}** {v}" for k, v in head.items() if not k.endswith(" summary"))
    texts = [
        f"**{slot}**\n```\n{text}\n```" for slot, text in run.metrics.get("summary", {}).items()
    ]
    return "\n\n".join([figures, *texts])


# ---------------------------------------------------------------- what the viewer opens


def run_layout(run: Run, registry: Any = None) -> tuple[Any, Any]:
    """A run's layout and what its recording holds (:class:`sparsectl.blueprint.Recorded`).

    The layout is that of the run's ``config.yaml`` (each configured plugin's views), as the
    recorder wrote it; a recording without one (or naming a plugin not installed here) gets
    every family's default views, those with nothing recorded left out."""
    from sparsectl import config as cfg
    from sparsectl.blueprint import Layout
    from sparsectl.plugin import FAMILIES

    recorded, _ = read_recorded(run.rrd)
    try:
        return Layout.for_run(cfg.load(run.rrd.parent / "config.yaml"), registry), recorded
    except (cfg.ConfigError, UserError):  # no config.yaml beside the recording, or unusable
        return Layout.for_slots(FAMILIES), recorded


REVIEW_CHUNK_BYTES = 64 * 2**20
"""The review's chunks grow to this size (Rerun's object-store profile stops at 2 MB): the web
viewer takes in one message whatever its size before it checks its 10 ms budget, so a run's
camera images in a few large messages arrive in fewer frames than in many small ones."""


def write_review(
    runs: list[Run], path: Path, registry: Any = None, *, compact: bool = True
) -> list[dict[str, Any]]:
    """Write the recording `sparsectl view` serves to ``path``; return where its views land
    (:meth:`sparsectl.blueprint.Layout.regions`).

    The blueprint comes first, then the data: the web viewer applies a blueprint once it has
    arrived whole, and in a run's own file the final one follows all the data (it is built
    when the run ends), so the reviewer would watch the data stream in on a provisional
    layout. One run: its recording (same ids) on its layout. Several: one recording with each
    run's data under ``/runs/<id>/`` and its metrics summary at ``/runs/<id>/summary``, on a
    :class:`sparsectl.blueprint.Comparison` layout; the runs' chunks are interleaved so that
    every column fills as the data arrives.

    ``compact`` merges each entity's rows into chunks of up to :data:`REVIEW_CHUNK_BYTES`
    (Rerun's object-store thresholds otherwise, without its split of an entity's archetypes
    by size, which made two messages of an entity's points and its annotation context)
    first: the web viewer takes in messages for at most 10 ms a frame (then draws the next
    one), and under software rendering a frame costs over half a second, so a recording
    arrives in about as many frames as it has chunks once each takes 10 ms; the recorder
    flushes every entity every second of wall time (the pick-and-place run: 530 chunks, 87
    compacted at 2 MB, 54 at 64 MB). docs/review.md has what it measured.
    """
    import rerun as rr
    from rerun.chunk import OptimizationProfile, RrdReader

    from sparsectl.blueprint import SUMMARY_LEAF, Comparison

    store = OptimizationProfile.OBJECT_STORE
    review_chunks = OptimizationProfile(
        max_bytes=REVIEW_CHUNK_BYTES,
        max_rows=store.max_rows,
        max_rows_if_unsorted=store.max_rows_if_unsorted,
        extra_passes=store.extra_passes,
        gop_batching=store.gop_batching,
        split_size_ratio=None,  # every message costs the viewer time; none split off
    )

    readers = [RrdReader(str(r.rrd)) for r in runs]
    stores = []
    for run, reader in zip(runs, readers, strict=True):
        found = reader.recordings()
        if not found:
            raise UserError(f"{run.rrd}: no recording in this file")
        stores.append(found[0])

    def chunks(k: int) -> Iterable[Any]:
        stream = readers[k].stream(store=stores[k])
        if compact:
            return stream.collect(optimize=review_chunks).stream()
        return stream

    if len(runs) == 1:
        layout, recorded = run_layout(runs[0], registry)
        blueprint, regions = layout.blueprint(recorded), layout.regions(recorded)
        app, rec_id = stores[0].application_id, stores[0].recording_id
        streams: list[Iterable[Any]] = [chunks(0)]
        summaries: list[tuple[str, str]] = []
    else:
        comparison = Comparison([(r.name, *run_layout(r, registry)) for r in runs])
        blueprint, regions = comparison.blueprint(), comparison.regions()
        app, rec_id = stores[0].application_id, "compare-" + "-".join(comparison.ids)
        prefixes = [comparison.prefix(rid) for rid in comparison.ids]
        streams = [_moved(chunks(k), prefix) for k, prefix in enumerate(prefixes)]
        summaries = [
            (f"{prefix}/{SUMMARY_LEAF}", summary_markdown(run))
            for run, prefix in zip(runs, prefixes, strict=True)
        ]
    # one run keeps its own recording properties (start time, name), a comparison gets its own
    stream = rr.RecordingStream(app, recording_id=rec_id, send_properties=len(runs) > 1)
    stream.set_sinks(rr.FileSink(str(path)))
    stream.send_blueprint(blueprint, make_active=True, make_default=True)
    stream.flush()  # in the file before any data (the data below would overtake it)
    for entity, text in summaries:
        doc = rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN)
        stream.log(entity, doc, static=True)
    rr.send_chunks(_interleaved(streams), recording=stream)
    stream.disconnect()
    return regions


def _moved(chunks: Iterable[Any], prefix: str) -> Iterator[Any]:
    """A run's chunks under ``prefix``; its recording properties (``/__properties``: start
    time, ids) stay behind, the comparison has its own."""
    for chunk in chunks:
        path = str(chunk.entity_path)
        if not path.startswith("/__properties"):
            yield chunk.with_entity_path(prefix.rstrip("/") + path)


def _interleaved(streams: list[Iterable[Any]]) -> Iterator[Any]:
    """One chunk of each stream in turn (deterministic, unlike a concurrent merge)."""
    sentinel = object()
    for batch in itertools.zip_longest(*streams, fillvalue=sentinel):
        yield from (c for c in batch if c is not sentinel)


# ---------------------------------------------------------------- the run folder's summary


def read_recorded(rrd: Path) -> tuple[Any, dict[str, list[tuple[np.ndarray, np.ndarray]]]]:
    """What a recording holds for its layout (:class:`sparsectl.blueprint.Recorded`) and its
    scalar series: entity -> [(sim_time s, values rows x channels)] per chunk."""
    from rerun.chunk import RrdReader

    from sparsectl.blueprint import Recorded

    recorded = Recorded()
    scalars: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in RrdReader(str(rrd)).stream().to_chunks():
        path = str(chunk.entity_path)
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" not in name:
                continue
            col = batch.column(name)
            recorded.add(path, name, col if recorded.wants(name) else None)
            if name == "Scalars:scalars" and "sim_time" in batch.schema.names:
                t = np.asarray(batch.column("sim_time").cast("int64"), float) / 1e9
                lens = np.asarray(col.value_lengths().fill_null(0))
                width = int(lens.max()) if lens.size else 0
                vals = np.full((len(t), width), np.nan)
                flat = np.asarray(col.flatten(), float)
                rows = np.repeat(np.arange(len(t)), lens)
                cols = np.concatenate([np.arange(n) for n in lens]) if lens.size else rows
                vals[rows, cols] = flat
                scalars.setdefault(path, []).append((t, vals))
    return recorded, scalars


def write_summary(run_dir: Path, run: Any, metrics: dict[str, Any], registry: Any = None) -> None:
    """``summary.md`` with the headline metrics and, when the run has a recording,
    ``signals.png``: the layout's time-series views, one plot each, over ``sim_time``."""
    from sparsectl.blueprint import Layout, selected

    lines = [f"# {getattr(run, 'name', run_dir.name)}: {metrics.get('status', '?')}", ""]
    lines += [f"- **{k}**: {v}" for k, v in headline(metrics).items()]
    rrd = run_dir / RECORDING
    if rrd.is_file() and metrics.get("recording", {}).get("rrd"):
        recorded, scalars = read_recorded(rrd)
        views = [v for v in Layout.for_run(run, registry).resolved(recorded) if v.kind == "series"]
        if views and scalars:
            _plot(run_dir / "signals.png", views, scalars, selected)
            lines += ["", "![signals](signals.png)"]
        lines += ["", f"Open the recording: `sparsectl view {run_dir}`"]
    (run_dir / "summary.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def _plot(path: Path, views: list[Any], scalars: dict[str, Any], selected: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        len(views), 1, figsize=(9, 1.8 * len(views) + 0.6), sharex=True, squeeze=False
    )
    for ax, v in zip(axes[:, 0], views, strict=True):
        for entity in sorted(p for p in scalars if selected(v.contents, p)):
            t = np.concatenate([c[0] for c in scalars[entity]])
            width = max(c[1].shape[1] for c in scalars[entity])
            vals = np.concatenate(
                [
                    np.pad(c[1], ((0, 0), (0, width - c[1].shape[1])), constant_values=np.nan)
                    for c in scalars[entity]
                ]
            )
            order = np.argsort(t, kind="stable")
            # a summary plot: at most PLOT_POINTS samples a line (a marker for lone samples)
            order = order[:: max(1, len(order) // PLOT_POINTS)]
            marker = "o" if len(order) < 3 else None
            for k in range(width):
                label = entity if width == 1 else f"{entity}[{k}]"
                ax.plot(
                    t[order], vals[order, k], lw=0.8, marker=marker, label=label if k < 8 else None
                )
        ax.set_title(v.title, fontsize=9, loc="left")
        ax.tick_params(labelsize=7)
        if len(ax.lines) <= 8:
            ax.legend(fontsize=6, loc="upper right")
    axes[-1, 0].set_xlabel("sim_time (s)")
    # fixed margins: tight_layout draws the figure twice, the most of a summary's cost
    h = fig.get_figheight()
    fig.subplots_adjust(left=0.07, right=0.98, top=1 - 0.3 / h, bottom=0.5 / h, hspace=0.5)
    fig.savefig(path, dpi=80)
    plt.close(fig)


# ---------------------------------------------------------------- the viewer


def free_port() -> int:
    """A free TCP port on 127.0.0.1 (for the web viewer and its gRPC server)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rerun_exe() -> str:
    exe = shutil.which("rerun", path=os.path.dirname(sys.executable)) or shutil.which("rerun")
    if exe is None:
        raise UserError("the `rerun` viewer is not installed (pip install rerun-sdk)")
    return exe


@dataclass
class WebViewer:
    """The web viewer bundled in rerun-sdk serving recordings on 127.0.0.1."""

    process: subprocess.Popen[bytes]
    url: str

    def stop(self) -> None:
        """End the viewer and anything it started (its process group)."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait()


def _viewer_binary() -> str:
    """The viewer's binary itself, not the `rerun` script that starts it as a child (as that
    script finds it: ``RERUN_CLI_PATH``, else next to the ``rerun_cli`` package), so that the
    process we start is the one that serves; the script when the binary is not found."""
    if "RERUN_CLI_PATH" in os.environ:
        return os.environ["RERUN_CLI_PATH"]
    try:
        import rerun_cli
    except ImportError:
        return rerun_exe()
    binary = Path(rerun_cli.__file__).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    return str(binary) if binary.is_file() else rerun_exe()


def _die_with_parent() -> None:
    """In the viewer's process before it runs (Linux): a SIGTERM when its parent dies, even by
    SIGKILL or a closed terminal's SIGHUP, where no cleanup of ours runs; in a session of its
    own, it would go on serving (and drawing a core) with nobody to stop it."""
    import ctypes

    parent = os.getppid()
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before the prctl
        os._exit(1)


def serve_web(rrds: list[Path], port: int | None = None, timeout_s: float = 30.0) -> WebViewer:
    """Serve ``rrds`` with the web viewer on 127.0.0.1:``port`` (gRPC on a free port)."""
    from urllib.parse import quote

    web = port or free_port()
    grpc = free_port()
    cmd = [_viewer_binary(), "--serve-web", "--bind", "127.0.0.1"]
    cmd += ["--web-viewer-port", str(web), "--port", str(grpc), *map(str, rrds)]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # a Ctrl-C is ours to handle: we stop it, then clean up
        preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
    )
    url = f"http://127.0.0.1:{web}/?url=" + quote(f"rerun+http://127.0.0.1:{grpc}/proxy", "")
    viewer = WebViewer(proc, url)
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end:  # up when both ports accept connections
            if proc.poll() is not None:
                raise UserError(f"the web viewer exited with code {proc.returncode}")
            if all(_accepts(p) for p in (web, grpc)):
                return viewer
            time.sleep(0.1)
        raise UserError(f"the web viewer did not start within {timeout_s:.0f} s")
    except BaseException:  # Ctrl-C included: the viewer is in a session of its own
        viewer.stop()
        raise


def _accepts(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def view(paths: list[str], *, web: bool = False, port: int | None = None) -> int:
    """``sparsectl view``: print the runs' headline metrics, open them, wait for the viewer."""
    from sparsectl.recording import viewer_available

    runs = find_runs(paths)
    print(compare_table(runs))
    native = not web and viewer_available() is None
    if native and len(runs) == 1:
        return subprocess.call([rerun_exe(), str(runs[0].rrd)])
    work = Path(tempfile.mkdtemp(prefix="sparsectl-view-"))
    try:
        rrd = work / ("compare.rrd" if len(runs) > 1 else RECORDING)
        write_review(runs, rrd)
        if native:
            return subprocess.call([rerun_exe(), str(rrd)])
        viewer = serve_web([rrd], port)
        try:  # from here a Ctrl-C, whenever it comes, stops the viewer (its own session)
            print(f"web viewer: {viewer.url}", flush=True)
            print("(Ctrl-C to stop)", file=sys.stderr, flush=True)
            viewer.process.wait()
        except KeyboardInterrupt:
            pass
        finally:
            viewer.stop()
        return 0
    finally:
        shutil.rmtree(work, ignore_errors=True)
