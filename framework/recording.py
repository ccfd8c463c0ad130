"""The Rerun recorder of a run: one recording, two timelines, one entity root per plugin.

Conventions
-----------
- Timelines: ``tick`` (sequence, the loop iteration) and ``sim_time`` (duration, seconds).
- Entity roots: ``/input``, ``/embedding``, ``/robot``, ``/grasp``, ``/perception``, ``/dataset``,
  ``/metrics``. A plugin gets a :class:`Recorder` scoped to its root and logs relative paths
  (a robot logs the objects of its scene under ``/scene``).
- Layout: the file's blueprint is composed from the plugins' views (:mod:`sparsectl.blueprint`)
  and written on close, from what was recorded.
- The file sink is finalised by :meth:`RunRecorder.close` (``disconnect``), also when the run is
  interrupted, so that ``rerun rrd verify`` passes on every run folder.

Cost per tick
-------------
A run's recorder (:class:`RunRecorder`) does not hand each ``log`` call to Rerun: it buffers
the rows of every entity (with their ``tick``, ``sim_time`` and ``log_time``) and sends each
entity's rows as one chunk with ``send_columns`` (rerun-sdk 0.41: a ``ComponentColumn`` per
component, partitioned into one sub-batch per row): when an entity has ``max_rows`` rows, when
``flush_s`` of wall time have passed (checked as the loop moves the clock), on
:meth:`Recorder.flush` and always on :meth:`RunRecorder.close`. What lands in the file is
what ``rr.log`` per row would have written (same entities, rows, components, timelines); a
row costs a few microseconds instead of tens. :meth:`Recorder.row` is the cheapest way in: it
takes an archetype's raw field values and builds the Arrow arrays once per chunk, not per row.

Order is kept where Rerun can see it: rows of one entity at the same time stay in logging order
(an entity switching archetype within a tick is flushed first), a recursive ``Clear`` flushes
everything before it is logged. A plain :class:`Recorder` on a stream (tests, one-shot
commands) logs directly, as before. Time is set lazily: the loop moves the clock each tick for
free.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sparsectl.blueprint import Layout, Recorded, sparse_style

SLOT_ENTITY = {
    "dataset": "/dataset",
    "embedder": "/embedding",
    "input": "/input",
    "robot": "/robot",
    "grasp": "/grasp",
    "perception": "/perception",
}
"""Config slot -> entity-path root of the plugin in that slot."""

METRICS_ENTITY = "/metrics"


class _Combined:
    """Several archetypes as one Rerun entity (``as_component_batches``): one log call, one
    message."""

    def __init__(self, parts: tuple[Any, ...]) -> None:
        self._parts = parts

    def as_component_batches(self) -> list[Any]:
        return [b for part in self._parts for b in part.as_component_batches()]


def label_colour(k: int, n: int) -> list[int]:
    """The RGB colour (0-255) of label ``k`` of ``n``, evenly spaced on the hue wheel: every
    view of one run (the recording, the mouse window) colours a label alike."""
    import colorsys

    r, g, b = colorsys.hsv_to_rgb(k / max(n, 1), 0.75, 0.95)
    return [int(255 * r), int(255 * g), int(255 * b)]


def _join(prefix: str, path: str) -> str:
    if path.startswith("/"):
        return path
    return prefix.rstrip("/") + "/" + path if path else prefix


@dataclass
class _Clock:
    tick: int = 0
    sim_time: float = 0.0
    generation: int = 0
    applied: int = -1


class RecordingWarning(UserWarning):
    """Rows that could not be sent to the recording (the run goes on; see ``errors``)."""


class _Arrow:
    """A ready Arrow array in the shape ``rr.ComponentColumn`` expects of a component batch."""

    __slots__ = ("array",)

    def __init__(self, array: Any) -> None:
        self.array = array

    def as_arrow_array(self) -> Any:
        return self.array


class _Group:
    """Buffered rows of one entity and one kind (archetype component set or raw fields)."""

    __slots__ = ("path", "cls", "names", "ticks", "sim", "wall", "values", "lengths")

    def __init__(self, path: str, cls: Any, names: tuple[Any, ...]) -> None:
        self.path = path
        self.cls = cls  # an archetype class for raw-field rows, None for component batches
        self.names = names  # field names, or component descriptors
        self.ticks: list[int] = []
        self.sim: list[float] = []
        self.wall: list[int] = []
        self.values: list[list[Any]] = [[] for _ in names]
        self.lengths: list[list[int]] = [[] for _ in names]


_FIELDS: dict[type, frozenset[str]] = {}


def _archetype_fields(cls: type) -> frozenset[str]:
    names = _FIELDS.get(cls)
    if names is None:
        import attrs

        names = _FIELDS[cls] = frozenset(
            f.name for f in attrs.fields(cls) if "component" in f.metadata
        )
    return names


class _Batcher:
    """The row buffers of one run's stream (shared by all its scoped recorders)."""

    def __init__(self, stream: Any, clock: _Clock, max_rows: int, flush_s: float) -> None:
        self.stream = stream
        self.clock = clock
        self.max_rows = max_rows
        self.flush_s = flush_s
        self.groups: dict[tuple[Any, ...], _Group] = {}
        self.last: dict[str, tuple[Any, int, float]] = {}
        self.checked: set[tuple[Any, ...]] = set()
        self.lock = threading.RLock()
        self.last_flush = time.perf_counter()
        self.rows = 0
        self.chunks = 0
        self.errors: list[str] = []
        self.recorded = Recorded()
        self.statics: dict[str, str] = {}  # path -> digest of what was last logged there statically

    def repeats_static(self, path: str, batches: list[Any]) -> bool:
        """Whether ``batches`` are what was last logged statically at ``path`` (a robot that
        resets for each task logs its shapes again; the same static data twice is a message
        the viewer reads for nothing). Remembers them otherwise."""
        h = hashlib.blake2b(digest_size=16)
        for b in batches:
            arr = b.as_arrow_array()
            # the array's type, extent and raw buffers: equal digests are equal data (a static
            # point cloud hashed as Python lists took longer than it took to log)
            h.update(f"{b.component_descriptor()}|{arr.type}|{arr.offset}|{len(arr)}".encode())
            for buf in arr.buffers():  # each with its length: no two lists hash alike
                if buf is None:
                    h.update(b"none;")
                else:
                    h.update(b"%d;" % buf.size)
                    h.update(buf)
        digest = h.hexdigest()
        if self.statics.get(path) == digest:
            return True
        self.statics[path] = digest
        return False

    def observe(self, path: str, batches: Any) -> None:
        """Tell the layout what reached ``path`` (component batches or columns)."""
        rec = self.recorded
        for b in batches:
            comp = b.component_descriptor().component
            rec.add(path, comp, b.as_arrow_array() if rec.wants(comp) else None)

    # -- adding rows

    def _group(self, path: str, key: tuple[Any, ...], cls: Any, names: tuple[Any, ...]) -> _Group:
        c = self.clock
        last = self.last.get(path)
        if last is not None and last[0] != key and last[1] == c.tick and last[2] == c.sim_time:
            # a second kind of row for this entity at the same time: what came first must
            # reach Rerun first (a later row at the same time wins in latest-at queries)
            self.flush_path(path)
        self.last[path] = (key, c.tick, c.sim_time)
        g = self.groups.get(key)
        if g is None:
            g = self.groups[key] = _Group(path, cls, names)
        g.ticks.append(c.tick)
        g.sim.append(c.sim_time)
        g.wall.append(time.time_ns())
        return g

    def add_fields(self, path: str, cls: type, fields: dict[str, Any]) -> None:
        names = tuple(fields)
        key = (path, cls, names)
        if key not in self.checked:  # field names are checked once per entity and kind
            known = _archetype_fields(cls)
            unknown = [n for n in names if n not in known]
            if unknown:
                raise TypeError(
                    f"{cls.__name__} has no field {unknown[0]!r} "
                    f"(fields: {', '.join(sorted(known))})"
                )
            self.checked.add(key)
        with self.lock:
            g = self._group(path, key, cls, names)
            for vals, lens, v in zip(g.values, g.lengths, fields.values(), strict=True):
                a = np.asarray(v)
                if a.ndim == 0:
                    a = a.reshape(1)
                vals.append(a)
                lens.append(len(a))
            if len(g.ticks) >= self.max_rows:
                self._send(self.groups.pop(key))

    def add_batches(self, path: str, batches: list[Any]) -> None:
        descriptors = []
        arrays = []
        for b in batches:
            arr = b.as_arrow_array()
            if arr is None:  # rr.log skips a component whose conversion failed, so do we
                continue
            descriptors.append(b.component_descriptor())
            arrays.append(arr)
        names = tuple(descriptors)
        with self.lock:
            g = self._group(path, (path, None, names), None, names)
            for k, a in enumerate(arrays):
                g.values[k].append(a)
                g.lengths[k].append(len(a))
            if len(g.ticks) >= self.max_rows:
                self._send(self.groups.pop(_key_of(g)))

    # -- sending

    def maybe_flush(self) -> None:
        if self.groups and time.perf_counter() - self.last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        with self.lock:
            groups = list(self.groups.values())
            self.groups.clear()
            self.last.clear()
            for g in groups:
                self._send(g)
            self.last_flush = time.perf_counter()

    def flush_path(self, path: str) -> None:
        with self.lock:
            for key in [k for k, g in self.groups.items() if g.path == path]:
                self._send(self.groups.pop(key))

    def _send(self, g: _Group) -> None:
        import rerun as rr

        n = len(g.ticks)
        if not n:
            return
        try:
            indexes = [
                *_run_time_columns(g.ticks, g.sim),
                rr.TimeColumn(
                    "log_time", timestamp=np.asarray(g.wall, np.int64).astype("datetime64[ns]")
                ),
            ]
            columns = self._columns(g)
            self.stream.send_columns(g.path, indexes=indexes, columns=columns)
            self.rows += n
            self.chunks += 1
            self.observe(g.path, columns)
        except Exception as exc:  # noqa: BLE001 - a bad row must not take the run down
            msg = f"{g.path}: {n} rows not recorded ({type(exc).__name__}: {exc})"
            self.errors.append(msg)
            warnings.warn(msg, RecordingWarning, stacklevel=2)

    @staticmethod
    def _columns(g: _Group) -> list[Any]:
        import pyarrow as pa
        import rerun as rr

        if g.cls is None:  # component batches of logged archetypes: concatenate the arrays
            return [
                rr.ComponentColumn(desc, _Arrow(pa.concat_arrays(vals)), lengths=lens)
                for desc, vals, lens in zip(g.names, g.values, g.lengths, strict=True)
            ]
        cat = {name: np.concatenate(vals) for name, vals in zip(g.names, g.values, strict=True)}
        inst = g.cls.from_fields(**cat)
        lengths = dict(zip(g.names, g.lengths, strict=True))
        columns = []
        for batch in inst.as_component_batches():
            desc = batch.component_descriptor()
            name = desc.component.split(":", 1)[-1]
            lens = lengths.pop(name)
            total = len(batch.as_arrow_array())
            if total != sum(lens):
                raise ValueError(
                    f"{g.cls.__name__}.{name}: {total} values for rows of {sum(lens)} "
                    "(give each field with its instances along the first axis)"
                )
            columns.append(rr.ComponentColumn(desc, batch, lengths=lens))
        if lengths:
            raise ValueError(f"{g.cls.__name__}: could not convert {', '.join(lengths)}")
        return columns


def _run_time_columns(ticks: Any, sim_times: Any) -> list[Any]:
    """The run's ``tick`` and ``sim_time`` timelines as ``rr.TimeColumn`` s for send_columns."""
    import rerun as rr

    # the same nanoseconds as RecordingStream.set_time(duration=s): round(1e9 * s)
    sim_ns = np.round(np.asarray(sim_times, float) * 1e9).astype(np.int64)
    return [
        rr.TimeColumn("tick", sequence=np.asarray(ticks, np.int64)),
        rr.TimeColumn("sim_time", duration=sim_ns.astype("timedelta64[ns]")),
    ]


def _key_of(g: _Group) -> tuple[Any, ...]:
    """The buffer key of a group (entity, archetype class or None, names)."""
    return (g.path, g.cls, g.names)


class Recorder:
    """Logs to Rerun under an entity prefix. Use :meth:`scoped` to hand a plugin its root."""

    enabled = True

    def __init__(
        self,
        stream: Any,
        prefix: str = "/",
        clock: _Clock | None = None,
        batcher: _Batcher | None = None,
    ) -> None:
        self._stream = stream
        self.prefix = prefix
        self._clock = clock or _Clock()
        self._batcher = batcher

    def scoped(self, prefix: str) -> Recorder:
        """A recorder for a sub-tree (``prefix`` relative to this one, or absolute)."""
        return Recorder(self._stream, _join(self.prefix, prefix), self._clock, self._batcher)

    def entity(self, path: str = "") -> str:
        """The absolute entity path of ``path`` under this recorder."""
        return _join(self.prefix, path)

    def set_time(self, tick: int, sim_time: float) -> None:
        """Move the run's clock (cheap: applied to the stream on the next log)."""
        c = self._clock
        c.tick, c.sim_time, c.generation = tick, sim_time, c.generation + 1
        b = self._batcher
        if b is not None and b.groups:
            b.maybe_flush()

    def _apply_time(self) -> None:
        c = self._clock
        if c.applied != c.generation:
            self._stream.set_time("tick", sequence=c.tick)
            self._stream.set_time("sim_time", duration=c.sim_time)
            c.applied = c.generation

    def log(self, path: str, entity: Any, *extra: Any, static: bool = False) -> None:
        """Log a Rerun archetype at ``path`` (relative to the prefix) at the current time;
        ``extra`` archetypes go in the same message (each message costs a viewer opening the
        recording time, docs/review.md)."""
        if extra:
            entity = _Combined((entity, *extra))
        b = self._batcher
        full = self.entity(path)
        batches = getattr(entity, "as_component_batches", None)
        parts = batches() if b is not None and batches is not None else None  # built once
        if b is not None and parts is not None:
            if static:
                if b.repeats_static(full, parts):
                    return
            elif not _recursive_clear(parts):
                b.add_batches(full, parts)
                return
            else:
                b.flush()  # a recursive Clear acts on children: everything before goes first
        elif b is not None and not static:
            b.flush_path(full)
        if not static:
            self._apply_time()
        self._stream.log(full, entity, static=static)
        if b is not None and parts is not None:
            b.observe(full, parts)

    def row(self, path: str, archetype: Any, **fields: Any) -> None:
        """Log one row of ``archetype`` from its raw field values, at the current time.

        The same data as ``log(path, archetype.from_fields(**fields))``, but a run's recorder
        only buffers the values and builds the archetype once per chunk of rows: use it for
        what is logged every tick. Give each field with its instances along the first axis
        (``positions=[[x, y]]``, ``colors=[[r, g, b]]``, ``scalars=q``); a scalar is one instance.
        ``archetype`` is a rerun archetype class or its name (``"Points2D"``): with the name a
        plugin needs no rerun import of its own, and a run that records nothing imports none.
        """
        if isinstance(archetype, str):
            archetype = _archetype(archetype)
        b = self._batcher
        if b is None or archetype.__name__ == "Clear":
            self.log(path, archetype.from_fields(**fields))
            return
        b.add_fields(self.entity(path), archetype, fields)

    def flush(self) -> None:
        """Send the buffered rows to the stream now (a run's recorder also does it on its own)."""
        if self._batcher is not None:
            self._batcher.flush()

    def scalar(self, path: str, value: float) -> None:
        """Log one scalar time series sample."""
        import rerun as rr

        self.row(path, rr.Scalars, scalars=float(value))

    def text(self, path: str, message: str, level: str = "INFO") -> None:
        """Log a line of text (events, state transitions)."""
        import rerun as rr

        self.row(path, rr.TextLog, text=str(message), level=str(level))

    def send_columns(self, path: str, indexes: Any, columns: Any) -> None:
        """Bulk-log many rows at once (e.g. a whole dataset), see ``rr.send_columns``."""
        full = self.entity(path)
        self._stream.send_columns(full, indexes=indexes, columns=columns)
        if self._batcher is not None:
            self._batcher.observe(full, columns)

    def scalar_series(self, path: str, ticks: Any, sim_times: Any, values: Any) -> None:
        """Many samples of one scalar series at once, on both timelines (cheaper than a
        :meth:`scalar` call per sample: one chunk instead of one row each)."""
        import rerun as rr

        self.send_columns(
            path,
            indexes=_run_time_columns(ticks, sim_times),
            columns=rr.Scalars.columns(scalars=values),
        )


class NullRecorder(Recorder):
    """A recorder that drops everything (recording off, or a plugin used standalone)."""

    enabled = False

    def __init__(self, prefix: str = "/") -> None:
        super().__init__(None, prefix)

    def scoped(self, prefix: str) -> Recorder:
        return NullRecorder(_join(self.prefix, prefix))

    def set_time(self, tick: int, sim_time: float) -> None:
        pass

    def log(self, path: str, entity: Any, *extra: Any, static: bool = False) -> None:
        pass

    def scalar(self, path: str, value: float) -> None:
        pass

    def text(self, path: str, message: str, level: str = "INFO") -> None:
        pass

    def send_columns(self, path: str, indexes: Any, columns: Any) -> None:
        pass

    def row(self, path: str, archetype: Any, **fields: Any) -> None:
        pass

    def flush(self) -> None:
        pass

    def scalar_series(self, path: str, ticks: Any, sim_times: Any, values: Any) -> None:
        pass


def _archetype(name: str) -> Any:
    """The rerun archetype class called ``name`` (``"Points2D"``, ``"Scalars"``, ...)."""
    import rerun as rr

    cls = getattr(rr, name, None)
    if not (isinstance(cls, type) and hasattr(cls, "from_fields")):
        raise ValueError(f"rerun has no archetype {name!r} (e.g. 'Points2D', 'Scalars')")
    return cls


def _recursive_clear(batches: list[Any]) -> bool:
    for b in batches:
        if b.component_descriptor().component == "Clear:is_recursive":
            return bool(any(b.as_arrow_array().to_pylist()))
    return False


def viewer_available() -> str | None:
    """Why a live viewer cannot be spawned here, or None when it can."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display (DISPLAY/WAYLAND_DISPLAY unset)"
    if shutil.which("rerun") is None:
        return "the `rerun` viewer is not on PATH"
    return None


class RunRecorder(Recorder):
    """The root recorder of a run: owns the stream, its ``.rrd`` file sink and the row buffers.

    Rows are sent in chunks of at most ``max_rows`` per entity, at least every ``flush_s``
    seconds of wall time (default: 1 s to a file, 0.1 s when a live viewer is spawned), and on
    :meth:`close`.

    The file's blueprint is ``layout`` (default: the family views of ``slots``), written on
    :meth:`close`: by then it is known which views have content and where the 3-D scene is,
    so the file opens on filled views and a framed scene. A live viewer gets the layout
    without these at the start, then the final one.
    """

    def __init__(
        self,
        path: Path,
        *,
        application_id: str = "sparsectl",
        recording_id: str | None = None,
        spawn: bool = False,
        slots: list[str] | None = None,
        layout: Layout | None = None,
        max_rows: int = 512,
        flush_s: float | None = None,
    ) -> None:
        import rerun as rr

        if max_rows < 1:
            raise ValueError(f"max_rows must be at least 1, got {max_rows}")
        stream = rr.RecordingStream(application_id, recording_id=recording_id)
        clock = _Clock()
        live = spawn and viewer_available() is None
        batcher = _Batcher(
            stream, clock, max_rows, flush_s if flush_s is not None else (0.1 if live else 1.0)
        )
        super().__init__(stream, "/", clock, batcher)
        self.path = Path(path)
        self.spawn_skipped: str | None = None
        self.layout = layout if layout is not None else Layout.for_slots(slots or [])
        self.recorded = batcher.recorded
        sinks: list[Any] = [rr.FileSink(str(self.path))]
        if spawn:
            reason = viewer_available()
            if reason is None:
                stream.spawn(connect=False)
                sinks.append(rr.GrpcSink())
            else:
                self.spawn_skipped = reason
        stream.set_sinks(*sinks)
        if live:
            stream.send_blueprint(self.layout.blueprint(), make_active=True, make_default=True)
        self._closed = False

    def close(self) -> None:
        """Flush and finalise the file (writes the RRD footer). Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._batcher is not None:
                self._batcher.flush()
            self._style_sparse_series()
            self._send_blueprint()
        finally:
            self._stream.flush()
            self._stream.disconnect()

    def _style_sparse_series(self) -> None:
        """The points style for each series of one or two samples, in the data: one message
        an entity, where a blueprint override is three, and every message delays the web
        viewer's first frame (docs/review.md)."""
        for path in self.recorded.sparse_series():
            self.log(path, sparse_style(), static=True)

    def _send_blueprint(self) -> None:
        try:
            blueprint = self.layout.blueprint(self.recorded)
            self._stream.send_blueprint(blueprint, make_active=True, make_default=True)
        except Exception as exc:  # noqa: BLE001 - the data is recorded; the viewer lays it out
            msg = f"blueprint not recorded ({type(exc).__name__}: {exc})"
            if self._batcher is not None:
                self._batcher.errors.append(msg)
            warnings.warn(msg, RecordingWarning, stacklevel=2)

    def stats(self) -> dict[str, Any]:
        """Rows and chunks sent through the buffers, and rows that could not be recorded."""
        b = self._batcher
        if b is None:
            return {}
        out: dict[str, Any] = {"batched_rows": b.rows, "chunks": b.chunks}
        if b.errors:
            out["errors"] = list(b.errors)
        return out
