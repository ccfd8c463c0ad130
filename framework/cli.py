"""The ``sparsectl`` command: run, validate, plugins, schema, and plugin-provided subcommands.

Exit codes: 0 ok, 1 internal error (a bug: a traceback is printed), 2 user error (one line per
problem, no traceback), 130 interrupted.

Third-party distributions add subcommands through the ``sparsectl.commands`` entry-point group:
the entry point is a function ``register(subparsers)`` that calls ``subparsers.add_parser(...)``
and sets ``parser.set_defaults(func=run)``, where ``run(args) -> int`` returns the exit code.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sparsectl.errors import UserError

COMMANDS_GROUP = "sparsectl.commands"


def _run(args: argparse.Namespace) -> int:
    from sparsectl import config as cfg
    from sparsectl.pipeline import default_run_dir, execute

    overrides = list(args.set or [])
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.duration is not None:
        overrides.append(f"loop.duration_s={args.duration}")
    if args.gui:
        overrides += ["loop.realtime=true", "record.spawn=true"]
    if args.spawn:
        overrides.append("record.spawn=true")
    if args.no_record:
        overrides.append("record.rrd=false")
    run = cfg.load(args.config, overrides)
    if args.gui:
        run = cfg.with_gui(run)
    run_dir = Path(args.out) if args.out else default_run_dir(run)
    print(f"run {run.name!r} -> {run_dir}", file=sys.stderr)
    result = execute(run, run_dir, use_cache=not args.no_cache)
    m = result.metrics
    summary = f"{result.status}: {m.get('ticks', 0)} ticks, {m.get('sim_time_s', 0)} s simulated"
    summary += f" in {m.get('wall_time_s', 0):.2f} s"
    if "error" in m:
        summary += f"; {m['error']}"
    for text in m.get("summary", {}).values():
        print(text)
    print(summary)
    print(f"metrics:   {run_dir / 'metrics.json'}")
    rrd = m.get("recording", {}).get("rrd")
    if rrd:
        print(f"recording: {rrd}")
        print(f"open it:   rerun {rrd}")
    if "viewer" in m.get("recording", {}):
        print(f"viewer {m['recording']['viewer']}", file=sys.stderr)
    if "traceback" in m:
        print(m["traceback"], file=sys.stderr)
    return result.exit_code


def _fit(args: argparse.Namespace) -> int:
    from sparsectl import config as cfg
    from sparsectl.pipeline import default_run_dir, execute

    run = cfg.load(args.config, args.set or [])
    run_dir = Path(args.out) if args.out else default_run_dir(run, suffix="-fit")
    print(f"fit {run.name!r} -> {run_dir}", file=sys.stderr)
    result = execute(run, run_dir, use_cache=not args.no_cache, fit_only=True)
    m = result.metrics
    if "fit" in m:
        f = m["fit"]
        how = "from the cache" if f.get("cached") else f"in {f.get('fit_s', 0):.2f} s"
        print(f"embedder {run.embedder.type if run.embedder else '?'}: {f['frames']} frames, {how}")
    for text in m.get("summary", {}).values():
        print(text)
    models = sorted(p.name for p in run_dir.iterdir() if p.suffix in (".npz", ".joblib"))
    print(f"{result.status}: models in {run_dir}" + (f" ({', '.join(models)})" if models else ""))
    if "error" in m:
        print(f"sparsectl: error: {m['error']}", file=sys.stderr)
    return result.exit_code


def _validate(args: argparse.Namespace) -> int:
    from sparsectl import config as cfg

    run = cfg.load(args.config, args.set or [])
    parts = ", ".join(f"{slot}={section.type}" for slot, section in run.slots().items())
    print(f"ok: {args.config} ({parts or 'no plugins'})")
    return 0


def _plugins(args: argparse.Namespace) -> int:
    from sparsectl.registry import registry

    infos = registry.all()
    # --check: a plugin that failed to load fails the command (for CI and install scripts)
    code = 2 if args.check and not all(i.ok for i in infos) else 0
    if args.json:
        print(json.dumps([i.as_json() for i in infos], indent=2))
        return code
    if not infos:
        print("no plugins installed")
    group = None
    for info in infos:
        if info.group != group:
            group = info.group
            print(f"{group}:")
        where = f"{info.distribution} {info.version}"
        if info.ok:
            print(f"  {info.name:<22} {where}")
        else:
            print(f"  {info.name:<22} {where}  FAILED: {info.error}")
    if code:
        failed = sum(not i.ok for i in infos)
        print(f"{failed} plugin(s) failed to load", file=sys.stderr)
    return code


def _schema(args: argparse.Namespace) -> int:
    from sparsectl.config import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    if args.output in (None, "-"):
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text, encoding="utf-8")
        print(f"wrote {args.output}", file=sys.stderr)
    return 0


def _cache(args: argparse.Namespace) -> int:
    import time

    from sparsectl.cache import cache_root, clear, entries

    root = cache_root()
    if args.action == "clear":
        n, size = clear(kind=args.kind)
        print(f"removed {n} cached model(s), {size / 1e6:.1f} MB, from {root}")
        return 0
    found = entries(kind=args.kind)
    if args.json:
        print(json.dumps([e.as_json() for e in found], indent=2))
        return 0
    if not found:
        print(f"no cached models in {root}")
        return 0
    now = time.time()
    for e in found:
        age = now - e.created
        when = f"{age / 86400:.1f} d" if age > 86400 else f"{age / 3600:.1f} h"
        what = e.meta.get("plugin", "")
        print(f"{e.kind:<11} {what:<16} {e.size / 1e3:>9.1f} kB  {when:>7} ago  {e.path.name}")
    total = sum(e.size for e in found)
    print(f"{len(found)} model(s), {total / 1e6:.1f} MB in {root}")
    return 0


def _view(args: argparse.Namespace) -> int:
    from sparsectl.view import view

    return view(args.runs, web=args.web, port=args.port)


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config field, value parsed as YAML (repeatable): "
        "--set embedder.n_neighbors=12",
    )


BUILTIN_COMMANDS = ("run", "fit", "validate", "plugins", "schema", "cache", "view")


def build_parser(plugin_commands: bool = True) -> argparse.ArgumentParser:
    """The argument parser, with the plugin-provided subcommands registered (unless not asked:
    a built-in command does not need to import every plugin command's module)."""
    from sparsectl import __version__

    parser = argparse.ArgumentParser(
        prog="sparsectl",
        description="Control high-DOF robots from low-bandwidth human input.",
    )
    parser.add_argument("--version", action="version", version=f"sparsectl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("run", help="run an experiment config and record it")
    p.add_argument("config", help="the experiment's YAML file")
    p.add_argument("--out", metavar="DIR", help="run folder (default runs/<name>/<timestamp>)")
    _add_set(p)
    p.add_argument("--seed", type=int, help="override the config's seed")
    p.add_argument("--duration", type=float, metavar="S", help="override loop.duration_s")
    p.add_argument(
        "--gui",
        action="store_true",
        help="interactive: pace to the wall clock, open the viewer, and switch on the `gui` "
        "field of every plugin that has one (robot window, mouse window)",
    )
    p.add_argument(
        "--spawn",
        action="store_true",
        help="open a live Rerun viewer too (only when one can run; never blocks a headless run)",
    )
    p.add_argument("--no-cache", action="store_true", help="refit instead of using cached fits")
    p.add_argument("--no-record", action="store_true", help="do not write recording.rrd")
    p.set_defaults(func=_run)

    p = sub.add_parser(
        "fit",
        help="fit and train what a config learns (embedder, decoders), save the models, no loop",
    )
    p.add_argument("config")
    p.add_argument("--out", metavar="DIR", help="folder for the models (default runs/<name>/...)")
    _add_set(p)
    p.add_argument("--no-cache", action="store_true", help="refit instead of using cached fits")
    p.set_defaults(func=_fit)

    p = sub.add_parser("validate", help="check a config without running it")
    p.add_argument("config")
    _add_set(p)
    p.set_defaults(func=_validate)

    p = sub.add_parser("plugins", help="list installed plugins, failures included")
    p.add_argument("--json", action="store_true", help="machine-readable list")
    p.add_argument("--check", action="store_true", help="exit 2 when any plugin failed to load")
    p.set_defaults(func=_plugins)

    p = sub.add_parser("schema", help="write the JSON Schema of configs (for editors)")
    p.add_argument("-o", "--output", metavar="FILE", help="file to write (default stdout)")
    p.set_defaults(func=_schema)

    p = sub.add_parser("cache", help="list or empty the cache of fitted models")
    p.add_argument("action", choices=("list", "clear"), help="list the entries, or delete them")
    p.add_argument("--kind", help="only this kind (embedders, decoders, gestures, ...)")
    p.add_argument("--json", action="store_true", help="machine-readable list")
    p.set_defaults(func=_cache)

    p = sub.add_parser(
        "view",
        help="open runs in the Rerun viewer (web viewer on 127.0.0.1 when there is no display)",
    )
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folder, .rrd file, or sweep folder")
    p.add_argument("--web", action="store_true", help="the web viewer even where a display exists")
    p.add_argument("--port", type=int, metavar="P", help="web viewer port (default: a free one)")
    p.set_defaults(func=_view)

    if plugin_commands:
        _register_plugin_commands(sub)
    return parser


def _register_plugin_commands(sub: Any) -> None:
    import importlib.metadata as md

    for ep in sorted(md.entry_points(group=COMMANDS_GROUP), key=lambda e: e.name):
        try:
            ep.load()(sub)
        except Exception as exc:  # noqa: BLE001 - one broken command must not break the CLI
            dist = ep.dist.name if ep.dist is not None else "<unknown>"
            print(
                f"sparsectl: warning: command {ep.name!r} from {dist} failed to load: "
                f"{type(exc).__name__}: {exc}",
                file=sys.stderr,
            )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sparsectl`` script; returns the exit code."""
    from sparsectl.config import ConfigError
    from sparsectl.registry import PluginError

    words = list(sys.argv[1:] if argv is None else argv)
    first = next((w for w in words if not w.startswith("-")), None)
    parser = build_parser(plugin_commands=first not in BUILTIN_COMMANDS)
    args = parser.parse_args(words)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except ConfigError as exc:
        for problem in exc.problems:
            print(problem, file=sys.stderr)
        return 2
    except (UserError, PluginError) as exc:
        print(f"sparsectl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sparsectl: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `sparsectl plugins | head`
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
