"""Composes the plugins of a validated config and runs the control loop.

One run: build every slot (each with its own seeded generator and a recorder scoped to its
entity path) -> load the data and fit the embedder (cached on disk by a content hash of the
data and the embedder's config) -> loop at ``loop.rate_hz`` in simulated time -> close every
plugin, always -> write ``metrics.json`` next to ``config.yaml`` and ``recording.rrd``.

Each tick, in this order::

    events    = input.poll(t)
    estimates = perception.estimate(t)          (at perception.rate_hz, else every tick)
    state     = robot.state()
    command   = grasp.step(Tick(i, t, dt, events, state, estimates))
    robot.apply(command); robot.step(dt)
    input.feedback(tick)

The loop ends at ``loop.duration_s``, when the input or the planner says it is done, on
SIGINT/SIGTERM (``status: interrupted``) or on an exception in a plugin (``status: error``).
"""

from __future__ import annotations

import contextlib
import datetime as dt_
import hashlib
import json
import os
import signal
import threading
import time
import traceback
import typing
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sparsectl.config import RunConfig
from sparsectl.errors import UserError
from sparsectl.plugin import (
    Dataset,
    Embedder,
    GraspPlanner,
    InputDevice,
    Perception,
    Plugin,
    Robot,
    Tick,
)
from sparsectl.recording import METRICS_ENTITY, SLOT_ENTITY, NullRecorder, Recorder
from sparsectl.registry import GROUPS, Registry
from sparsectl.registry import registry as default_registry
from sparsectl.types import PoseSequence, RobotCommand

BUILD_ORDER = ("dataset", "embedder", "robot", "perception", "input", "grasp")
"""Slots in the order they are built: each plugin's context holds those built before it."""

STAGES = ("input", "perception", "grasp", "robot", "feedback", "tick")
"""Loop stages whose latency is measured (``tick`` is the whole iteration)."""

TICK_LOG_BATCH = 256
"""The loop's own time series go to the recording in batches of this many ticks."""

EXIT_OK, EXIT_ERROR, EXIT_USER, EXIT_INTERRUPTED = 0, 1, 2, 130


def slot_rng(seed: int, slot: str) -> np.random.Generator:
    """The generator of one slot: independent per slot, the same whichever slots are present."""
    key = int.from_bytes(hashlib.sha256(slot.encode()).digest()[:4], "little")
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key,)))


def fit_key(data: PoseSequence, embedder: Embedder) -> str:
    """Cache key of a fit: the data's content, the embedder's class, config and code, and
    the seed's generator state when the fit draws from it (see :mod:`sparsectl.cache`)."""
    from sparsectl.cache import Cache, code_fingerprint

    cls = type(embedder)
    extra: dict[str, Any] = {"class": f"{cls.__module__}.{cls.__qualname__}"}
    if embedder.fit_draws_from_rng():
        extra["rng"] = embedder.rng.bit_generator.state
    return Cache.key(
        data=data.content_hash(),
        config=embedder.config.model_dump(mode="json"),
        code=code_fingerprint(cls),
        **extra,
    )


def default_run_dir(run: RunConfig, root: Path = Path("runs"), suffix: str = "") -> Path:
    """``runs/<name>/<YYYYmmdd-HHMMSS><suffix>``, numbered when that folder exists."""
    stamp = dt_.datetime.now().strftime("%Y%m%d-%H%M%S") + suffix
    path = root / run.name / stamp
    n = 1
    while path.exists():
        n += 1
        path = root / run.name / f"{stamp}-{n}"
    return path


@dataclass
class RunResult:
    """What a run left behind."""

    status: str
    exit_code: int
    run_dir: Path
    metrics: dict[str, Any] = field(default_factory=dict)


class _StopSignals:
    """SIGINT/SIGTERM: inside the loop they set a flag checked each tick (the tick finishes
    cleanly); outside it (building, fitting) and on a second Ctrl-C they raise
    KeyboardInterrupt at once. Installed only from the main thread, restored afterwards.
    """

    def __init__(self) -> None:
        self.received: str | None = None
        self.soft = False
        self._old: dict[int, Any] = {}

    def _handle(self, signum: int, _frame: object) -> None:
        again = self.received is not None
        self.received = signal.Signals(signum).name
        if not self.soft or again:
            raise KeyboardInterrupt

    def __enter__(self) -> _StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


class Pipeline:
    """The plugins of one run and the loop that drives them.

    Parameters
    ----------
    run : a validated config (:func:`sparsectl.config.load`).
    run_dir : the run folder (created); ``None`` for no folder (no files at all).
    use_cache : reuse fitted models from the model cache (:mod:`sparsectl.cache`).
    registry : where plugin classes come from (default: the installed distributions).
    """

    def __init__(
        self,
        run: RunConfig,
        run_dir: Path | None = None,
        *,
        use_cache: bool = True,
        registry: Registry | None = None,
    ) -> None:
        self.run = run
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.use_cache = use_cache
        self.registry = registry or default_registry
        self.plugins: dict[str, Plugin[Any]] = {}
        self.recorder: Recorder = NullRecorder()
        self.data: PoseSequence | None = None
        self.fit_info: dict[str, Any] = {}
        self.loop_facts: dict[str, Any] = {}
        self.running = ""
        """Which plugin call runs now ("grasp 'subspace' step()"), for naming a failure."""

    # ------------------------------------------------------------------ build and fit

    def _in(self, slot: str, call: str) -> None:
        """Say which plugin's code runs now: an exception from it is reported under its name."""
        section = self.run.slots().get(slot)
        self.running = f"{slot} {section.type!r} {call}" if section is not None else call

    def build(self) -> None:
        """Instantiate every configured slot, in :data:`BUILD_ORDER`, and open it."""
        sections = self.run.slots()
        for slot in BUILD_ORDER:
            section = sections.get(slot)
            if section is None:
                continue
            self._in(slot, "construction")
            cls = self.registry.get(GROUPS[slot], section.type)
            context: dict[str, Any] = dict(self.plugins)
            context.update(
                rng=slot_rng(self.run.seed, slot),
                recorder=self.recorder.scoped(SLOT_ENTITY[slot]),
                run_dir=self.run_dir,
                seed=self.run.seed,
                base_dir=Path(self.run.base_dir) if self.run.base_dir else None,
                use_cache=self.use_cache,
            )
            if slot == "dataset":
                plugin = cls.from_config(section, **context)
                self.plugins[slot] = plugin  # registered first: closed even if open() fails
                self._in(slot, "open()")
                plugin.open()
                self._in(slot, "load()")
                self.data = typing.cast(Dataset[Any], plugin).load()
                self._log_data(self.data)
                continue
            if self.data is not None:
                context["data"] = self.data
            plugin = cls.from_config(section, **context)
            if slot == "embedder":
                assert isinstance(plugin, Embedder)
                self._in(slot, "fit()")
                plugin = self._fit(plugin, context)
            self.plugins[slot] = plugin  # registered first: closed even if open() fails
            self._in(slot, "open()")
            plugin.open()
        self.running = ""

    def _fit(self, embedder: Embedder, context: dict[str, Any]) -> Embedder:
        from sparsectl.progress import stage

        if self.data is None:
            raise UserError("the embedder needs a `dataset` section to fit from")
        from sparsectl.cache import Cache

        cache = Cache("embedders", enabled=self.use_cache)
        key = fit_key(self.data, embedder)
        path = cache.path(embedder.name(), key)
        frames = int(np.count_nonzero(np.asarray(self.data.mask, bool)))  # always set
        self.fit_info = {"key": key, "frames": frames, "cached": False}
        fitted, miss = cache.load(path, lambda p: type(embedder).load(str(p), **context))
        if fitted is not None:
            self.fit_info.update(cached=True, path=str(path))
            fitted.log_fitted(self.data)
            return fitted
        if miss is not None and miss.reason == "unreadable":
            self.fit_info["cache_error"] = miss.message
        rng_before = embedder.rng.bit_generator.state
        start = time.perf_counter()
        with stage(f"fitting {embedder.name()} on {frames} frames"):
            embedder.fit_sequence(self.data)
        self.fit_info["fit_s"] = round(time.perf_counter() - start, 4)
        if embedder.rng.bit_generator.state != rng_before and not embedder.fit_draws_from_rng():
            # the key has no seed in it, so this fit must not serve another seed's run
            self.fit_info["cache_error"] = (
                f"not cached: {embedder.name()}'s fit drew from its rng but "
                "fit_draws_from_rng() says it does not"
            )
        else:
            error = cache.store(
                path,
                lambda p: embedder.save(str(p)),
                plugin=embedder.name(),
                frames=frames,
                data=self.data.content_hash(),
            )
            if error:
                self.fit_info["cache_error"] = error
            elif self.use_cache:
                self.fit_info["path"] = str(path)
        embedder.log_fitted(self.data)
        return embedder

    def _log_data(self, data: PoseSequence) -> None:
        if not self.recorder.enabled:
            return
        import rerun as rr

        self.recorder.log(
            "/dataset/summary",
            rr.TextDocument(
                f"{data.poses.shape[0]} frames x {data.poses.shape[1]} features, "
                f"{data.times[-1] - data.times[0]:.2f} s"
                if len(data.times)
                else "empty"
            ),
            static=True,
        )

    # ------------------------------------------------------------------ the loop

    def loop(self, stop: _StopSignals | None = None) -> dict[str, Any]:
        """Run ticks until the duration, a done() or a stop signal. Returns loop facts."""
        cfg = self.run.loop
        rate = cfg.rate_hz
        dt = 1.0 / rate
        n_max = max(1, int(round(cfg.duration_s * rate)))
        get = self.plugins.get
        source = typing.cast("InputDevice[Any] | None", get("input"))
        planner = typing.cast("GraspPlanner[Any] | None", get("grasp"))
        robot = typing.cast("Robot[Any] | None", get("robot"))
        seer = typing.cast("Perception[Any] | None", get("perception"))
        every = 1
        if seer is not None and seer.rate_hz:
            every = max(1, int(round(rate / seer.rate_hz)))
        lat = np.zeros((len(STAGES), n_max))
        rec = self.recorder
        log_ticks = rec.enabled
        clock = time.perf_counter
        wall0 = clock()
        estimates: Any = ()
        command: RobotCommand | None
        ended_by = "exception"  # until the loop finishes or breaks
        done = flushed = 0
        present = {
            "input": source,
            "perception": seer,
            "grasp": planner,
            "robot": robot,
            "feedback": source,
            "tick": True,
        }
        # what each stage calls, for naming the plugin whose code raised (a string per stage,
        # built once: the loop only assigns them)
        where = {slot: "" for slot in ("input", "perception", "grasp", "robot")}
        for slot, call in (("input", "poll()"), ("perception", "estimate()"), ("grasp", "step()")):
            self._in(slot, call)
            where[slot] = self.running
        self._in("robot", "state()")
        in_state = self.running
        self._in("robot", "apply()/step()")
        in_robot = self.running
        self._in("input", "feedback()")
        in_feedback = self.running
        try:
            for i in range(n_max):
                t = i * dt
                rec.set_time(i, t)
                t0 = clock()
                self.running = where["input"]
                events = source.poll(t) if source is not None else ()
                t1 = clock()
                if seer is not None and i % every == 0:
                    self.running = where["perception"]
                    estimates = seer.estimate(t)
                t2 = clock()
                self.running = in_state
                state = robot.state() if robot is not None else None
                tick = Tick(i, t, dt, events, state, estimates)
                self.running = where["grasp"]
                command = planner.step(tick) if planner is not None else None
                if command is not None and not isinstance(command, RobotCommand):
                    raise TypeError(
                        f"returned a {type(command).__name__}; a planner's step() returns a "
                        "sparsectl.types.RobotCommand or None"
                    )
                t3 = clock()
                if robot is not None:
                    self.running = in_robot
                    if command is not None:
                        robot.apply(command)
                    robot.step(dt)
                t4 = clock()
                if source is not None:
                    self.running = in_feedback
                    source.feedback(tick)
                t5 = clock()
                lat[:, i] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t5 - t0)
                done = i + 1
                self.running = ""
                if log_ticks and done - flushed >= TICK_LOG_BATCH:
                    self._log_tick_ms(lat, flushed, done, dt)
                    flushed = done
                if cfg.realtime:
                    ahead = wall0 + (i + 1) * dt - clock()
                    if ahead > 0:
                        time.sleep(ahead)
                if stop is not None and stop.received:
                    ended_by = stop.received
                    break
                if source is not None and source.done():
                    ended_by = "input done"
                    break
                if planner is not None and planner.done():
                    ended_by = "grasp done"
                    break
            else:
                ended_by = "duration"
        finally:
            # Also on an exception: the recording and the metrics say how far the loop got.
            if log_ticks and done > flushed:
                self._log_tick_ms(lat, flushed, done, dt)
            self.loop_facts = _loop_facts(lat[:, :done] * 1e3, present, dt, clock() - wall0)
            if ended_by == "exception" and stop is not None and stop.received:
                ended_by = stop.received  # a second Ctrl-C raised KeyboardInterrupt mid-tick
            self.loop_facts["ended_by"] = ended_by
        return self.loop_facts

    def _log_tick_ms(self, lat: np.ndarray, start: int, stop: int, dt: float) -> None:
        ticks = np.arange(start, stop)
        k = STAGES.index("tick")
        self.recorder.scalar_series(
            f"{METRICS_ENTITY}/tick_ms", ticks, ticks * dt, lat[k, start:stop] * 1e3
        )

    # ------------------------------------------------------------------ teardown

    def close(self) -> list[str]:
        """Close every plugin (reverse build order), whatever happens; returns close errors."""
        errors = []
        for slot in reversed(list(self.plugins)):
            try:
                self.plugins[slot].close()
            except Exception as exc:  # noqa: BLE001 - every plugin gets closed regardless
                errors.append(f"{slot}: {type(exc).__name__}: {exc}")
        return errors

    def plugin_metrics(self) -> dict[str, Any]:
        """Each plugin's ``metrics()`` under its slot, and their ``summary()`` texts."""
        out: dict[str, Any] = {}
        summaries: dict[str, str] = {}
        for slot, plugin in self.plugins.items():
            try:
                facts = plugin.metrics()
                text = plugin.summary()
            except Exception as exc:  # noqa: BLE001 - metrics must not hide the run's outcome
                facts, text = {"metrics_error": f"{type(exc).__name__}: {exc}"}, None
            if facts:
                out[slot] = facts
            if text:
                summaries[slot] = text
        if summaries:
            out["summary"] = summaries
        return out


def _loop_facts(
    lat_ms: np.ndarray, present: dict[str, Any], dt: float, wall: float
) -> dict[str, Any]:
    ticks = lat_ms.shape[1]
    latency = {}
    if ticks:
        latency = {
            stage: {
                "p50": round(float(np.percentile(lat_ms[k], 50)), 6),
                "p99": round(float(np.percentile(lat_ms[k], 99)), 6),
                "max": round(float(lat_ms[k].max()), 6),
            }
            for k, stage in enumerate(STAGES)
            if present[stage] is not None
        }
    return {
        "ticks": ticks,
        "sim_time_s": round(ticks * dt, 9),
        "loop_wall_s": round(wall, 6),
        "ticks_per_s": round(ticks / wall, 1) if wall > 0 and ticks else None,
        "latency_ms": latency,
    }


@contextlib.contextmanager
def _recording(pipe: Pipeline) -> Iterator[dict[str, Any]]:
    """Open the run's recorder (file sink, optional viewer) and always finalise it."""
    info: dict[str, Any] = {}
    run, run_dir = pipe.run, pipe.run_dir
    recorder = None
    if run_dir is not None and (run.record.rrd or run.record.spawn):
        from sparsectl.blueprint import Layout
        from sparsectl.recording import RunRecorder

        path = run_dir / "recording.rrd"
        recorder = RunRecorder(
            path,
            application_id="sparsectl",
            recording_id=f"{run.name}-{run_dir.name}",
            spawn=run.record.spawn,
            layout=Layout.for_run(run, pipe.registry),
        )
        pipe.recorder = recorder
        info["rrd"] = str(path)
        if recorder.spawn_skipped:
            info["viewer"] = f"not spawned: {recorder.spawn_skipped}"
    try:
        yield info
    finally:
        if recorder is not None:
            recorder.close()  # sends the buffered rows, then writes the file's footer
            info.update(recorder.stats())


def execute(
    run: RunConfig,
    run_dir: Path | None,
    *,
    use_cache: bool = True,
    registry: Registry | None = None,
    fit_only: bool = False,
) -> RunResult:
    """Build, fit, loop and close; always write metrics.json (when there is a run folder).

    ``fit_only``: build and open every plugin (which fits the embedder and trains what trains
    in ``open()``, saving models to the run folder and the cache), then close without a loop.

    Never raises for what plugins do: the outcome is in ``RunResult.status`` and ``exit_code``
    (0 ok, 1 internal error, 2 user error, 130 interrupted).
    """
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.yaml").write_text(run.to_yaml(), encoding="utf-8")
    pipe = Pipeline(run, run_dir, use_cache=use_cache, registry=registry)
    metrics: dict[str, Any] = {"status": "error", "ticks": 0, "sim_time_s": 0.0}
    status, code = "error", EXIT_ERROR
    wall0 = time.perf_counter()
    with _StopSignals() as stop:
        try:
            with _recording(pipe) as rec_info:
                metrics["recording"] = rec_info
                try:
                    pipe.build()
                    if pipe.fit_info:
                        metrics["fit"] = pipe.fit_info
                    stop.soft = True
                    if not fit_only:
                        pipe.loop(stop)
                    status, code = "ok", EXIT_OK
                    if stop.received:
                        status, code = "interrupted", EXIT_INTERRUPTED
                        metrics["stopped_by"] = stop.received
                except KeyboardInterrupt:
                    status, code = "interrupted", EXIT_INTERRUPTED
                    metrics["stopped_by"] = stop.received or "SIGINT"
                except UserError as exc:
                    status, code = "error", EXIT_USER
                    metrics["error"] = str(exc)
                    if pipe.running:
                        metrics["failed_in"] = pipe.running
                except Exception as exc:  # noqa: BLE001 - report it; the run folder stays valid
                    status, code = "error", EXIT_ERROR
                    # the plugin whose code raised, first: the traceback may end in another's
                    where = f"in {pipe.running}: " if pipe.running else ""
                    metrics["error"] = f"{where}{type(exc).__name__}: {exc}"
                    if pipe.running:
                        metrics["failed_in"] = pipe.running
                    metrics["traceback"] = traceback.format_exc()
                finally:
                    stop.soft = False
                    metrics.update(pipe.loop_facts)
                    close_errors = pipe.close()
                    if close_errors:
                        metrics["close_errors"] = close_errors
                    metrics.update(pipe.plugin_metrics())
        finally:
            metrics["status"] = status
            metrics["wall_time_s"] = round(time.perf_counter() - wall0, 6)
            metrics.setdefault("latency_ms", {})
            if run_dir is not None:
                _write_json(run_dir / "metrics.json", metrics)
                _write_summary(run_dir, run, metrics, registry)
    return RunResult(status, code, run_dir or Path(), metrics)


def _write_summary(run_dir: Path, run: RunConfig, metrics: dict[str, Any], reg: Any) -> None:
    from sparsectl.view import write_summary

    try:
        write_summary(run_dir, run, metrics, reg)
    except Exception as exc:  # noqa: BLE001 - the run's outcome is in metrics.json already
        (run_dir / "summary.md").write_text(
            f"summary not written: {type(exc).__name__}: {exc}\n", encoding="utf-8"
        )


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_jsonable) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    return repr(value)
