"""``sparsectl sweep SWEEP.yaml [--address ADDR] [--workers N] [--dry-run] [--resume [DIR]]``.

Registered through the ``sparsectl.commands`` entry-point group (see :mod:`sparsectl.cli`).
A sweep folder ``<out>/<name>/<YYYYmmdd-HHMMSS>/`` holds ``sweep.yaml`` (the sweep file as
run), ``plan.json`` (every run: id, point, seed, overrides), one ordinary run folder per run
named by its run id, ``fits/`` (the fits the runs share), ``results.csv`` /
``results.parquet``, ``summary.csv`` and ``plots/``.
Exit codes: 0 every run ok, 1 a run failed, 2 the sweep file or a generated config is wrong
(nothing ran), 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sparsectl.config import _display
from sparsectl.errors import UserError
from sparsectl.sweep.engine import (
    Progress,
    Runner,
    RunOutcome,
    execute_runs,
    execute_serial,
    ray_session,
)
from sparsectl.sweep.spec import Sweep, load_sweep

__all__ = ["SweepResult", "register", "run_sweep", "sweep_folder"]


@dataclass
class SweepResult:
    """What a sweep left: its folder, every run's outcome, the summary, and the figures."""

    folder: Path
    outcomes: list[RunOutcome]
    summary: list[dict[str, Any]] = field(default_factory=list)
    plots: list[Path] = field(default_factory=list)
    interrupted: bool = False
    startup_s: float = 0.0
    wall_s: float = 0.0
    notes: list[str] = field(default_factory=list)

    def count(self, *statuses: str) -> int:
        return sum(o.status in statuses for o in self.outcomes)

    @property
    def exit_code(self) -> int:
        if self.interrupted:
            return 130
        return 0 if all(o.status == "ok" for o in self.outcomes) else 1


def sweep_folder(sweep: Sweep, root: Path, resume: str | None) -> Path:
    """A new ``<root>/<name>/<timestamp>/``, or with ``resume`` the folder to continue: the
    given one, or (``latest``) the newest of this sweep's."""
    from sparsectl.config import RunConfig
    from sparsectl.pipeline import default_run_dir

    if resume is None:
        return default_run_dir(RunConfig(name=sweep.name), root)
    if resume != "latest":
        folder = Path(resume)
        if not (folder / "plan.json").is_file():
            raise UserError(f"--resume {resume}: not a sweep folder (no plan.json)")
        return folder
    earlier = sorted(p.parent for p in (root / sweep.name).glob("*/plan.json"))
    if not earlier:
        raise UserError(f"--resume: no earlier sweep {sweep.name!r} in {root / sweep.name}")
    return earlier[-1]


def _done(folder: Path, sweep: Sweep) -> dict[str, dict[str, Any]]:
    """Run id -> metrics.json of the runs already finished ok in ``folder``."""
    out = {}
    for spec in sweep.runs:
        path = folder / spec.run_id / "metrics.json"
        try:
            metrics = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if isinstance(metrics, dict) and metrics.get("status") == "ok":
            out[spec.run_id] = metrics
    return out


def _write_plan(sweep: Sweep, folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(sweep.path, folder / "sweep.yaml")
    plan = {
        "name": sweep.name,
        "sweep_file": str(sweep.path),
        "base": str(sweep.base),
        "axes": sweep.axes,
        "runs": [
            {
                "run_id": r.run_id,
                "point": r.point,
                "seed": r.seed,
                "values": r.labels(),
                "overrides": list(r.overrides),
            }
            for r in sweep.runs
        ],
    }
    (folder / "plan.json").write_text(json.dumps(plan, indent=1) + "\n", encoding="utf-8")


def run_sweep(
    sweep: Sweep,
    root: Path = Path("sweeps"),
    *,
    address: str | None = None,
    workers: int | None = None,
    resume: str | None = None,
    use_cache: bool = True,
    show: bool = True,
    in_process: bool = False,
    runner: Runner | None = None,
) -> SweepResult:
    """Run a loaded sweep on Ray and write its results (see the module's docstring).

    ``resume``: a sweep folder, or ``latest``; its runs that finished ok are kept, the others
    run (again). ``show``: print the progress and the summary. ``in_process``: the runs one
    after another in this process, without Ray (``address`` and ``workers`` do not apply).
    ``runner``: what one run is (default: ``sparsectl run``, see
    :data:`sparsectl.sweep.engine.Runner`).
    """
    import time

    from sparsectl.sweep import results

    t0 = time.perf_counter()
    folder = sweep_folder(sweep, root, resume).resolve()
    done = _done(folder, sweep) if resume else {}
    _write_plan(sweep, folder)
    kept = [
        RunOutcome(r, "ok", done[r.run_id], done[r.run_id].get("wall_time_s"))
        for r in sweep.runs
        if r.run_id in done
    ]
    todo = [r for r in sweep.runs if r.run_id not in done]
    res = sweep.resources
    resources: dict[str, Any] = {"num_cpus": res.num_cpus}
    if res.memory_mb:
        resources["memory"] = res.memory_mb * 1024 * 1024
    if show:
        print(
            f"sweep {sweep.name!r}: {len(sweep.runs)} runs ({sweep.points} points) -> {folder}"
            + (f"; {len(kept)} done before, skipped" if kept else ""),
            file=sys.stderr,
        )
    startup = 0.0
    interrupted = False
    ran: list[RunOutcome] = []

    def progress() -> Progress | None:  # made when the runs start: its ETA is their pace
        return Progress(len(sweep.runs), sweep.name, skipped=len(kept)) if show else None

    if todo and in_process:
        ran, interrupted = execute_serial(
            todo, folder, use_cache=use_cache, progress=progress(), runner=runner
        )
    elif todo:
        with ray_session(address, workers, res.num_cpus) as session:
            startup = session.startup_s
            ran, interrupted = execute_runs(
                todo,
                folder,
                slots=session.slots,
                resources=resources,
                use_cache=use_cache,
                progress=progress(),
                runner=runner,
            )
    by_index = {o.spec.index: o for o in [*kept, *ran]}
    outcomes = [by_index[r.index] for r in sweep.runs if r.index in by_index]
    table = results.rows(sweep, outcomes)
    notes = results.write_table(table, folder)
    summary = results.summarise(sweep, table)
    results.write_summary(summary, folder)
    plots = results.plot(sweep, summary, folder / "plots")
    out = SweepResult(
        folder, outcomes, summary, plots, interrupted, startup, time.perf_counter() - t0, notes
    )
    if show:
        _report(sweep, out, results.format_summary(sweep, summary))
    return out


def _report(sweep: Sweep, res: SweepResult, summary_text: str) -> None:
    print(summary_text)
    failed = [o for o in res.outcomes if o.status not in ("ok", "cancelled")]
    for o in failed:
        error = str(o.metrics.get("error", "")).splitlines()[0:1]
        print(f"{o.status}: {o.spec.run_id} ({_point(o.spec)}): {error[0] if error else ''}")
    print(
        f"{res.count('ok')} ok, {len(failed)} failed, {res.count('cancelled')} not run, "
        f"of {len(sweep.runs)} runs in {res.wall_s:.1f} s"
    )
    for note in res.notes:
        print(note, file=sys.stderr)
    print(f"results: {res.folder / 'results.csv'}")
    if res.plots:
        print(f"plots:   {res.folder / 'plots'} ({len(res.plots)} PNG)")


def _point(spec: Any) -> str:
    """``axis=value, ..., seed=s``: a run's place in the sweep."""
    return ", ".join([*(f"{a}={v}" for a, v in spec.labels().items()), f"seed={spec.seed}"])


def _dry_run(sweep: Sweep, root: Path, resume: str | None, verbose: bool) -> int:
    done = _done(sweep_folder(sweep, root, resume), sweep) if resume else {}
    for r in sweep.runs:
        mark = "done" if r.run_id in done else "    "
        print(f"{r.run_id} {mark} point {r.point:>3}  {_point(r)}")
        if verbose:
            print(f"    {r.command(_display(sweep.base))}")
    seeds = len({r.seed for r in sweep.runs})
    line = f"{len(sweep.runs)} runs: {sweep.points} points x {seeds} seed(s)"
    if sweep.duplicates:
        line += f", {sweep.duplicates} duplicate run(s) merged"
    line += f"; {sweep.resources.num_cpus:g} CPU each"
    if resume:
        line += f"; {len(done)} done before"
    print(line)
    return 0


def _run(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: must be at least 1")
    sweep = load_sweep(args.sweep, args.set or [])
    root = Path(args.out)
    if args.dry_run:
        return _dry_run(sweep, root, args.resume, args.verbose)
    res = run_sweep(
        sweep,
        root,
        address=args.address,
        workers=args.workers,
        resume=args.resume,
        use_cache=not args.no_cache,
    )
    return res.exit_code


def register(subparsers: Any) -> None:
    """Add ``sweep`` to the ``sparsectl`` command (the ``sparsectl.commands`` entry point)."""
    p = subparsers.add_parser(
        "sweep",
        help="run many variants of one config on Ray, with a results table and plots",
        description="Expand a sweep file (a base config and axes: grid, list, random, seeds) "
        "into runs, validate them all, run them as Ray tasks, and write results.csv/.parquet, "
        "a summary over seeds and plots. See docs/sweeps.md.",
    )
    p.add_argument("sweep", help="the sweep's YAML file")
    p.add_argument(
        "--address",
        metavar="ADDR",
        help="an existing Ray cluster (HOST:PORT of its head, or 'auto'); default: a local "
        "instance started for the sweep",
    )
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="runs at once (default: as many as the CPUs allow, given resources.num_cpus)",
    )
    p.add_argument("--dry-run", action="store_true", help="print the runs, run nothing")
    p.add_argument(
        "-v", "--verbose", action="store_true", help="with --dry-run: each run's command"
    )
    p.add_argument(
        "--resume",
        nargs="?",
        const="latest",
        metavar="DIR",
        help="continue a sweep folder (default: this sweep's newest): runs done ok are kept",
    )
    p.add_argument("--out", default="sweeps", metavar="ROOT", help="where sweep folders go")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a field of every run, value parsed as YAML (repeatable)",
    )
    p.add_argument("--no-cache", action="store_true", help="refit instead of using cached fits")
    p.set_defaults(func=_run)
