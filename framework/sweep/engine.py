"""Running a sweep's runs as Ray tasks: a local instance on this machine, or a cluster.

Each run is one task (``num_cpus`` / ``memory`` from the sweep's ``resources``) that calls
:func:`sparsectl.pipeline.execute` on the run's validated config, writing its ordinary run folder
``<sweep folder>/<run id>/``, and returns what ``metrics.json`` says. A run that fails is a
``status: error`` in its own folder; a worker that dies (a crash, the OOM killer) is reported
with Ray's error and the others go on (tasks are not retried: a run that crashed once would
crash again, and a retry would hide it).

The driver keeps at most twice as many tasks in flight as can run at once (Ray's pattern for
limiting pending tasks with ``ray.wait``): one queued per worker, so a worker that frees up
starts the next run without waiting for a round trip to the driver, but little is queued inside
Ray for a Ctrl-C to chase, and runs that share a fit can wait for the first of them (see
:func:`fit_groups`). Queued tasks wait inside Ray only because the instance has no CPU free
for them; on an instance with more CPUs than the sweep's slots (``--workers`` below a cluster's
size, or the instance a process is already connected to) Ray would start them at once, so
there the driver keeps only ``slots`` tasks in flight. Ctrl-C cancels the runs in flight (Ray
raises KeyboardInterrupt in the task: the pipeline's own stop, so each writes
``status: interrupted``), submits nothing more, and keeps every finished run.

:func:`execute_serial` runs the same runs one after another in this process, without Ray
(a benchmark's loop, a debugger). A run is :func:`pipeline_run` (``sparsectl run``) unless the
caller brings its own :data:`Runner`: a benchmark whose trials seed their plugins its own way
still gets the plan, the run folders, the table and the engine.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import socket
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sparsectl.config import RunConfig
from sparsectl.errors import UserError
from sparsectl.sweep.spec import RunSpec

__all__ = [
    "Progress",
    "RunOutcome",
    "Runner",
    "execute_runs",
    "execute_serial",
    "fit_groups",
    "pipeline_run",
    "ray_session",
    "start_local",
]

CANCEL_GRACE_S = 15.0
"""How long, after Ctrl-C, the runs in flight have to write ``status: interrupted``."""

QUEUED_PER_SLOT = 2
"""Tasks in flight per run that can go at once: the one running and the next, queued in Ray."""

OBJECT_STORE_MB = 128
"""The local instance's object store: runs return only their metrics (a few kB each)."""


@dataclass
class RunOutcome:
    """What one run of a sweep left: its status, metrics.json, where and how long it ran."""

    spec: RunSpec
    status: str
    """As metrics.json says (``ok``, ``error``, ``interrupted``), or ``cancelled`` (never
    started)."""
    metrics: dict[str, Any] = field(default_factory=dict)
    wall_s: float | None = None
    node: str | None = None
    worker: int | None = None
    """The process id that ran it (a Ray worker, or this process)."""
    cpu_s: float | None = None
    """CPU time of that process during the run, all its threads: about ``wall_s`` for a run
    on one core, more when its libraries used several."""


Runner = Callable[[RunConfig, Path, bool], dict[str, Any] | None]
"""One run: (its validated config, its run folder, whether to use the model cache) -> None when
it wrote the folder's ``config.yaml`` and ``metrics.json`` itself (:func:`pipeline_run`), else
its metrics, which the engine writes there (``status`` defaults to ``ok``, ``wall_time_s`` to
the runner's time). A runner that raises is a run with ``status: error``. Under Ray it is sent
to the workers, so it must pickle (a module's function, or an object whose fields do)."""


def pipeline_run(run: RunConfig, run_dir: Path, use_cache: bool) -> None:
    """The default :data:`Runner`: ``sparsectl run`` of the config into the folder."""
    from sparsectl.pipeline import execute

    execute(run, run_dir, use_cache=use_cache)


def start_local(num_cpus: int) -> Any:
    """Start a Ray instance for this process only, on loopback, without dashboard or usage
    statistics; returns Ray's context (``ray.shutdown()`` ends it)."""
    # Read by Ray at import: no usage report leaves the machine, and the node takes the
    # loopback address (Ray's single-machine mode), so every Ray server listens on 127.0.0.1.
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    already = "ray" in sys.modules
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    # Read by the raylet it starts: Ray runs its workers at niceness 15, so beside any other
    # busy process of the same priority group (the user's session, or the whole machine
    # without autogroups) a run got a fraction of what `sparsectl run` gets (12.7 s against
    # 5.7 s beside one busy process, docs/sweeps.md). The runs are ordinary runs, at the
    # priority of the command that started the sweep.
    os.environ.setdefault("RAY_worker_niceness", "0")
    import ray
    from ray._private import ray_constants

    if already and ray_constants.ENABLE_RAY_CLUSTER:
        raise UserError(
            "ray was imported before the sweep could keep its local instance on loopback; "
            "set RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 before importing ray"
        )
    return ray.init(
        address="local",
        num_cpus=num_cpus,
        include_dashboard=False,
        object_store_memory=OBJECT_STORE_MB * 1024 * 1024,
        # run output stays in Ray's session logs: the sweep prints its own progress, and each
        # run's error is in its metrics.json
        log_to_driver=False,
        logging_level=logging.WARNING,
    )


class ray_session:  # noqa: N801 - used as a context manager, like open()
    """Connect for a sweep: to ``address`` (an existing cluster), else to the instance this
    process already has (tests, benchmarks), else a local instance started here (and shut down
    on exit). ``slots`` is how many runs can go at once."""

    def __init__(self, address: str | None, workers: int | None, cpus_per_run: float) -> None:
        self.address = address
        self.workers = workers
        self.cpus = cpus_per_run
        self.started = False
        self.startup_s = 0.0
        self.slots = 1

    def __enter__(self) -> ray_session:
        t0 = time.perf_counter()
        loaded = sys.modules.get("ray")  # not imported yet: start_local must import it first
        if self.address:
            os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
            import ray

            ray.init(address=self.address, log_to_driver=False, logging_level=logging.WARNING)
            self.started = True  # our connection: disconnect at the end (the cluster stays)
        elif loaded is None or not loaded.is_initialized():
            workers = self.workers or max(1, int((os.cpu_count() or 1) // self.cpus))
            start_local(math.ceil(workers * self.cpus))
            self.started = True
        self.startup_s = time.perf_counter() - t0
        import ray

        total = float(ray.cluster_resources().get("CPU", 1.0))
        self.slots = max(1, int(total // self.cpus))
        if self.workers:
            self.slots = min(self.slots, self.workers) if self.address else self.workers
        return self

    def __exit__(self, *exc: object) -> None:
        if self.started:
            import ray

            ray.shutdown()


def fit_groups(run: RunConfig) -> tuple[str, ...]:
    """Keys of the runs that share this run's cached fit: the same data and embedder sections
    (whatever the seed: data read from a file does not depend on it), and the same with the
    same seed (a generated data set is drawn from it). The first run of the first key is fitted
    alone (a fit task) and its runs wait for that fit; another seed's first run fits that
    seed's data and the runs of its second key wait for it. So each distinct data + embedder
    config is fitted once, and found in the cache by the others. Empty for runs that fit
    nothing.

    Whether the data depends on the seed is known only once it is loaded, so a worker that has
    nothing else to do does not wait for the first key's fit: it starts another seed's first
    run (see :func:`execute_runs`), which fits its seed's data itself."""
    if run.embedder is None or run.dataset is None:
        return ()
    key = json.dumps(
        [run.dataset.model_dump(mode="json"), run.embedder.model_dump(mode="json"), run.base_dir],
        sort_keys=True,
    )
    group = hashlib.sha256(key.encode()).hexdigest()
    return group, f"{group}/{run.seed}"


def fit_config(run: RunConfig) -> RunConfig:
    """What a fit task builds: the run's data set and embedder only. The embedder is built
    right after the data set, from the data, its own config and its slot's generator (none of
    them depends on the slots built later), so its fit and cache key are the run's; building
    the robot, the input and the planner too (a PyBullet world, trained decoders) would only
    keep the waiting runs waiting longer."""
    return run.model_copy(update={"robot": None, "perception": None, "input": None, "grasp": None})


def _fit_task(run: RunConfig, fit_dir: str, use_cache: bool) -> str:
    """A Ray task that fits what ``run`` fits (``sparsectl fit`` of :func:`fit_config`: the
    data set loaded, the embedder fitted, no loop), storing the model in the cache; returns
    its status."""
    from sparsectl.pipeline import execute

    return execute(fit_config(run), Path(fit_dir), use_cache=use_cache, fit_only=True).status


def _run_task(
    run: RunConfig, run_dir: str, use_cache: bool, runner: Runner | None = None
) -> dict[str, Any]:
    """The body of one Ray task (and of each run of :func:`execute_serial`): one run; returns
    its metrics.json, its node, the process and its CPU time."""
    from sparsectl.pipeline import _write_json

    folder = Path(run_dir)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    metrics = (runner or pipeline_run)(run, folder, use_cache)
    cpu = time.process_time() - cpu0
    if metrics is not None:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "config.yaml").write_text(run.to_yaml(), encoding="utf-8")
        metrics = {"status": "ok", "wall_time_s": time.perf_counter() - wall0, **metrics}
        _write_json(folder / "metrics.json", metrics)
    # read back: what the table gets is what the folder says, in JSON's types
    metrics = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    return {"metrics": metrics, "node": socket.gethostname(), "worker": os.getpid(), "cpu_s": cpu}


class Progress:
    """Runs done / failed / running and the time left: a bar on a terminal (tqdm), one line
    per finished run in a log."""

    def __init__(self, total: int, name: str, skipped: int = 0) -> None:
        from sparsectl.progress import enabled, progress

        self.total, self.name = total, name
        self.done = self.failed = self.running = 0
        self.skipped = skipped
        self.t0 = time.perf_counter()
        self.bar = (
            progress(total=total, desc=f"sweep {name}", initial=skipped) if enabled() else None
        )

    def eta_s(self) -> float | None:
        """Time left at this session's pace (runs finished per second, all workers together)."""
        finished = self.done + self.failed
        left = self.total - self.skipped - finished
        if not finished:
            return None
        return left * (time.perf_counter() - self.t0) / finished

    def line(self) -> str:
        eta = self.eta_s()
        left = "?" if eta is None else _clock(eta)
        done = self.done + self.skipped
        return (
            f"sweep {self.name}: {done + self.failed}/{self.total} "
            f"(done {done}, failed {self.failed}, running {self.running}) "
            f"elapsed {_clock(time.perf_counter() - self.t0)}, ETA {left}"
        )

    def update(self, outcome: RunOutcome | None = None) -> None:
        if outcome is not None:
            if outcome.status == "ok":
                self.done += 1
            else:
                self.failed += 1
        if self.bar is not None:
            if outcome is not None:
                self.bar.update(1)
            self.bar.set_postfix_str(f"failed {self.failed}, running {self.running}")
        elif outcome is not None:
            what = f"{outcome.spec.run_id} {outcome.status}"
            if outcome.wall_s is not None:
                what += f" in {outcome.wall_s:.1f} s"
            print(f"{self.line()}  [{what}]", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _clock(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def _read_metrics(run_dir: Path) -> dict[str, Any]:
    try:
        data = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _finish(
    spec: RunSpec, run_dir: Path, result: dict[str, Any] | None, error: str | None, wall: float
) -> RunOutcome:
    """The outcome of a task; the run folder is completed here when the run could not do it
    (its worker died, or it ran on another node: the folder there keeps the recording)."""
    from sparsectl.pipeline import _write_json

    worker = cpu = None
    if result is not None:
        metrics = result["metrics"]
        node, worker, cpu = result.get("node"), result.get("worker"), result.get("cpu_s")
    else:
        metrics = _read_metrics(run_dir)  # a cancelled run wrote `interrupted` before it ended
        node = None
        if not metrics:
            metrics = {"status": "error", "error": error or "the run returned nothing"}
    if not (run_dir / "metrics.json").is_file():
        run_dir.mkdir(parents=True, exist_ok=True)
        if not (run_dir / "config.yaml").is_file():
            (run_dir / "config.yaml").write_text(spec.config.to_yaml(), encoding="utf-8")
        _write_json(run_dir / "metrics.json", {**metrics, "node": node})
    status = str(metrics.get("status", "error"))
    return RunOutcome(spec, status, metrics, metrics.get("wall_time_s", wall), node, worker, cpu)


def _error_text(exc: BaseException) -> str:
    """An exception as one line of a run's ``error``."""
    return " ".join(f"{type(exc).__name__}: {exc}".split())[:2000]


def _fresh(folder: Path, spec: RunSpec) -> Path:
    """The run's folder, without a resumed run's old metrics.json: it must not stand for this
    attempt if the attempt crashes."""
    run_dir = folder / spec.run_id
    (run_dir / "metrics.json").unlink(missing_ok=True)
    return run_dir


def execute_runs(
    runs: Sequence[RunSpec],
    folder: Path,
    *,
    slots: int,
    resources: dict[str, Any],
    use_cache: bool = True,
    progress: Progress | None = None,
    runner: Runner | None = None,
) -> tuple[list[RunOutcome], bool]:
    """Run ``runs`` as Ray tasks (``slots`` at once, as many queued when the instance has no
    more CPUs than that) on the connected instance; returns their outcomes in plan order and
    whether the sweep was interrupted (Ctrl-C). ``runner``: what a run is (default
    :func:`pipeline_run`)."""
    import ray
    from ray.exceptions import RayError, TaskCancelledError

    task = ray.remote(max_retries=0, **resources)(_run_task)
    fit = ray.remote(max_retries=0, **resources)(_fit_task)
    # sent to the object store once, not with every task (a runner may carry fitted models)
    body = None if runner is None else ray.put(runner)
    # nothing is shared without the cache, so nothing waits for a fit then; the fit tasks fit
    # what the pipeline would, so another runner's runs do not wait for them either
    shared = use_cache and runner is None
    pending = [(spec, fit_groups(spec.config) if shared else ()) for spec in runs]
    led: set[str] = set()  # keys whose fit (or first run) was submitted
    settled: set[str] = set()  # keys whose fit (or first run) has finished: it is in the cache
    in_flight: dict[Any, tuple[RunSpec, tuple[str, ...], float]] = {}
    fitting: dict[Any, tuple[str, ...]] = {}  # fit tasks -> the keys they settle
    outcomes: dict[int, RunOutcome] = {}
    interrupted = False

    cpus = float(resources.get("num_cpus", 1.0))
    capacity = int(float(ray.cluster_resources().get("CPU", 0.0)) // cpus)
    # a task waits queued in Ray only when no CPU is free for it: with more CPUs than slots,
    # a second task per slot would run at once (the sweep would not keep to its --workers)
    limit = QUEUED_PER_SLOT * slots if capacity <= slots else slots

    def start(i: int) -> None:
        spec, keys = pending.pop(i)
        run_dir = _fresh(folder, spec)
        leads = tuple(k for k in keys if k not in led)
        led.update(leads)
        ref = task.remote(spec.config, str(run_dir), use_cache, body)
        in_flight[ref] = (spec, leads, time.perf_counter())

    def submit() -> None:
        i = 0
        while len(in_flight) + len(fitting) < limit and i < len(pending):
            spec, keys = pending[i]
            if keys and keys[0] not in led:
                # the first run of a data + embedder config: fit it once (`sparsectl fit`),
                # and its runs wait for the fit only, not for one another
                led.update(keys)
                fit_dir = str(folder / "fits" / keys[0][:12])
                fitting[fit.remote(spec.config, fit_dir, use_cache)] = keys
                continue
            if any(k in led and k not in settled for k in keys):
                i += 1  # waits for the fit of its data (another seed's data is fitted by the
                continue  # first run of that seed)
            start(i)
        # A worker left with nothing to run does not wait for the first seed's fit, which
        # serves another seed only when the data do not depend on the seed (known only once
        # loaded): it starts another seed's first run, which fits that seed's data. Data that
        # are the same for every seed get one fit more, on a worker that was idle.
        i = 0
        while len(in_flight) + len(fitting) < slots and i < len(pending):
            keys = pending[i][1]
            if keys and keys[1] not in led:
                start(i)
            else:
                i += 1

    def collect(ref: Any) -> None:
        spec, leads, t0 = in_flight.pop(ref)
        result, error, cancelled = None, None, False
        try:
            result = ray.get(ref)
        except TaskCancelledError:
            error, cancelled = "cancelled (Ctrl-C)", True
        except RayError as exc:  # the worker died, or the task raised outside the pipeline
            error = _error_text(exc)
        run_dir = folder / spec.run_id
        if cancelled and not (run_dir / "metrics.json").is_file():
            out = RunOutcome(spec, "cancelled")  # cancelled before it started: nothing to keep
        else:
            out = _finish(spec, run_dir, result, error, time.perf_counter() - t0)
        settled.update(leads)
        outcomes[spec.index] = out
        finished.append(out)

    def report() -> None:
        if progress is not None:
            progress.running = min(len(in_flight), slots)
            for out in finished:
                progress.update(out)
            progress.update()
        finished.clear()

    finished: list[RunOutcome] = []  # collected since the last report
    try:
        submit()
        report()
        while in_flight or fitting:
            ready, _ = ray.wait([*in_flight, *fitting], num_returns=1, timeout=0.5)
            for ref in ready:
                if ref in fitting:  # a failed fit is the runs' to report: they fit again
                    settled.update(fitting.pop(ref))
                else:
                    collect(ref)
            submit()  # before reporting: "running" counts the runs that replaced them
            report()
    except KeyboardInterrupt:
        interrupted = True
        print(
            f"\nsweep: interrupted: cancelling {len(in_flight)} run(s) in flight, "
            f"{len(pending)} not started",
            file=sys.stderr,
        )
        for ref in [*in_flight, *fitting]:
            ray.cancel(ref)
        deadline = time.perf_counter() + CANCEL_GRACE_S
        try:
            while in_flight and time.perf_counter() < deadline:
                ready, _ = ray.wait(list(in_flight), num_returns=len(in_flight), timeout=0.5)
                for ref in ready:
                    collect(ref)
        except KeyboardInterrupt:  # a second Ctrl-C: stop waiting for them
            pass
        for ref in list(in_flight):
            ray.cancel(ref, force=True)
            collect(ref)
        report()
    finally:
        if progress is not None:
            progress.close()
    for spec, _ in pending:
        outcomes[spec.index] = RunOutcome(spec, "cancelled")
    return [outcomes[s.index] for s in runs if s.index in outcomes], interrupted


def execute_serial(
    runs: Sequence[RunSpec],
    folder: Path,
    *,
    use_cache: bool = True,
    progress: Progress | None = None,
    runner: Runner | None = None,
) -> tuple[list[RunOutcome], bool]:
    """Run ``runs`` one after another in this process, without Ray; returns their outcomes
    in plan order and whether the sweep was interrupted. A run that raises is ``status:
    error`` and the others go on, as on Ray. Ctrl-C stops the run in progress (the pipeline
    finishes its tick and writes ``status: interrupted``) and starts no more. The runs share
    this process's thread pools (BLAS, OpenMP), which a Ray task limits to its CPUs."""
    outcomes: list[RunOutcome] = []
    interrupted = False
    try:
        for spec in runs:
            if progress is not None:
                progress.running = 1
                progress.update()
            run_dir = _fresh(folder, spec)
            t0 = time.perf_counter()
            result, error = None, None
            try:
                result = _run_task(spec.config, str(run_dir), use_cache, runner)
            except KeyboardInterrupt:  # a runner of its own, without the pipeline's stop
                interrupted = True
                result = {"metrics": _read_metrics(run_dir) or {"status": "interrupted"}}
            except Exception as exc:  # noqa: BLE001 - one run's failure, as a task's on Ray
                error = _error_text(exc)
            out = _finish(spec, run_dir, result, error, time.perf_counter() - t0)
            outcomes.append(out)
            if progress is not None:
                progress.running = 0
                progress.update(out)
            if interrupted or out.status == "interrupted":
                interrupted = True
                break
    except KeyboardInterrupt:  # between two runs
        interrupted = True
    finally:
        if progress is not None:
            progress.close()
    ran = {o.spec.index for o in outcomes}
    outcomes += [RunOutcome(s, "cancelled") for s in runs if s.index not in ran]
    order = {s.index: i for i, s in enumerate(runs)}
    return sorted(outcomes, key=lambda o: order[o.spec.index]), interrupted
