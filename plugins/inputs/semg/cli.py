"""``sparsectl emg fit|eval CONFIG``: train and save the sEMG decoder, evaluate it held out.

Registered through the ``sparsectl.commands`` entry-point group (``register(subparsers)``).
Both commands read the ``input`` section (which must be ``type: semg``) of a run config.

- ``sparsectl emg fit CONFIG [--out MODEL.npz]`` trains on ``input.train_source`` (or the source)
  and writes ``input.model_path`` (or ``--out``).
- ``sparsectl emg send CONFIG --port N [--fast] [--loop]`` replays the config's file or synthetic
  source as UDP datagrams (what an amplifier bridge sends), for a run with a ``udp`` source.
- ``sparsectl emg eval CONFIG [--json] [--classifiers a,b] [--window-ms 64,200] [--png DIR]``
  splits the training recording by ``input.evaluation`` (trial, repetition or time), trains on one
  part, and reports window accuracy, per-class precision/recall, the confusion matrix (PNG), the
  decision delay, and the offline throughput, for each classifier x window length asked for.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from sparsectl.errors import UserError


def register(subparsers: Any) -> None:
    """Add ``emg`` with its ``fit`` and ``eval`` subcommands to the sparsectl CLI."""
    p = subparsers.add_parser("emg", help="sEMG decoder: train (fit), evaluate (eval), send")
    sub = p.add_subparsers(dest="emg_command", metavar="{fit,eval,send}")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    f = sub.add_parser("fit", help="train the decoder of CONFIG's semg input and save it")
    f.add_argument("config", help="run config (YAML) with an `input: {type: semg}` section")
    f.add_argument("--out", help="model file to write (default: input.model_path)")
    f.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config value")
    f.set_defaults(func=_fit)

    e = sub.add_parser("eval", help="held-out evaluation of CONFIG's semg decoder")
    e.add_argument("config", help="run config (YAML) with an `input: {type: semg}` section")
    e.add_argument("--json", action="store_true", help="print the results as JSON")
    e.add_argument(
        "--classifiers",
        help="comma-separated classifiers to compare (default: input.decoder.classifier)",
    )
    e.add_argument("--window-ms", help="comma-separated window lengths, ms (default: config)")
    e.add_argument("--png", metavar="DIR", help="write one confusion-matrix PNG per result here")
    e.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config value")
    e.set_defaults(func=_eval)

    s = sub.add_parser(
        "send", help="replay CONFIG's semg source (file or synthetic) as UDP datagrams"
    )
    s.add_argument("config", help="run config (YAML) with an `input: {type: semg}` section")
    s.add_argument("--port", type=int, required=True, help="UDP port of the receiving run")
    s.add_argument("--host", default="127.0.0.1", choices=["127.0.0.1", "localhost", "::1"])
    s.add_argument("--block", type=int, default=20, help="samples per datagram (default 20)")
    s.add_argument("--fast", action="store_true", help="do not pace to real time")
    s.add_argument("--loop", action="store_true", help="start again at the end (Ctrl-C stops)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config value")
    s.set_defaults(func=_send)


def _input(args: argparse.Namespace) -> Any:
    from sparsectl import config as cfg
    from sparsectl.pipeline import slot_rng
    from sparsectl.plugins.inputs.semg.plugin import SemgInput

    run = cfg.load(args.config, list(args.set or []))
    section = run.input
    if section is None or section.type != "semg":
        raise UserError(f"{args.config}: needs an `input:` section with `type: semg`")
    return SemgInput.from_config(section, rng=slot_rng(run.seed, "input"), seed=run.seed)


def _fit(args: argparse.Namespace) -> int:
    from sparsectl.plugins.inputs.semg.decoder import ModelMismatchError

    plugin = _input(args)
    target = args.out or plugin.config.model_path
    if target is None:
        raise UserError(f"{args.config}: set input.model_path or pass --out to save the model")
    try:
        dec = plugin.fit(target)
    except (OSError, ValueError, ModelMismatchError) as exc:
        raise UserError(str(exc)) from exc
    info = dec.train_info_
    print(
        f"trained {dec.config.classifier} on {info['windows']} windows of "
        f"{len(dec.classes_)} classes {list(dec.classes_)} in {info['fit_s']:.1f} s -> {target}"
    )
    return 0


def _eval(args: argparse.Namespace) -> int:
    from sparsectl.plugins.inputs.semg.evaluation import confusion_png, evaluate, split

    plugin = _input(args)
    cfg = plugin.config
    try:
        rec = plugin.load_recording(plugin._train_config())
        train, test = split(rec, cfg.evaluation)
    except (OSError, ValueError) as exc:
        raise UserError(str(exc)) from exc
    classifiers = (args.classifiers or cfg.decoder.classifier).split(",")
    windows = [float(w) for w in args.window_ms.split(",")] if args.window_ms else [None]
    results: list[dict[str, Any]] = []
    for w in windows:
        for clf in classifiers:
            update: dict[str, Any] = {"classifier": clf.strip()}
            if w is not None:
                update["window_ms"] = w
                update["increment_ms"] = min(cfg.decoder.increment_ms, w)
            try:
                dcfg = type(cfg.decoder).model_validate({**cfg.decoder.model_dump(), **update})
            except ValueError as exc:
                raise UserError(f"--classifiers/--window-ms: {exc}") from exc
            res = evaluate(dcfg, train, test, rng=plugin.rng)
            if args.png:
                name = f"confusion_{res['classifier']}_{int(res['window_ms'])}ms.png"
                title = (
                    f"{res['classifier']}, {res['window_ms']:g} ms: {res['window_accuracy']:.3f}"
                )
                res["confusion_png"] = str(
                    confusion_png(res["confusion"], res["classes"], f"{args.png}/{name}", title)
                )
            results.append(res)
    out = {
        "config": args.config,
        "split": cfg.evaluation.model_dump(),
        "train_samples": int(train.data.shape[0]),
        "test_samples": int(test.data.shape[0]),
        "results": results,
    }
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    _print_table(out)
    return 0


def _send(args: argparse.Namespace) -> int:
    from sparsectl.plugins.inputs.semg.bridge import send_recording
    from sparsectl.plugins.inputs.semg.sources import UdpSourceConfig

    plugin = _input(args)
    src = plugin.config.source
    if isinstance(src, UdpSourceConfig):
        raise UserError(f"{args.config}: input.source is udp; give a file or synthetic source")
    if not 0 < args.port < 65536:
        raise UserError(f"--port must be 1..65535, got {args.port}")
    try:
        rec = plugin.load_recording(src)
        print(
            f"sending {rec.data.shape[0] / rec.fs:.1f} s of {rec.n_channels} channels at "
            f"{rec.fs:g} Hz to {args.host}:{args.port}",
            file=sys.stderr,
        )
        sent = send_recording(
            rec, (args.host, args.port), block=args.block, realtime=not args.fast, loop=args.loop
        )
    except (OSError, ValueError) as exc:
        raise UserError(str(exc)) from exc
    print(f"sent {sent} datagrams")
    return 0


def _print_table(out: dict[str, Any]) -> None:
    w = sys.stdout.write
    s = out["split"]
    held = f"{s['by']} {s['test']}" if s["by"] != "time" else f"last {s['test_fraction']:.0%}"
    w(
        f"held out: {held} ({out['test_samples']} of "
        f"{out['test_samples'] + out['train_samples']} samples)\n"
    )
    w(
        f"{'classifier':<14}{'window':>8}{'accuracy':>10}{'delay p50':>11}{'p99 ms':>8}"
        f"{'win/s':>9}{'fit s':>7}\n"
    )
    for r in out["results"]:
        d = r["decision_delay_s"]["p50"]
        delay = f"{d * 1e3:.0f} ms" if d is not None else "-"
        w(
            f"{r['classifier']:<14}{r['window_ms']:>6g}ms{r['window_accuracy']:>10.4f}"
            f"{delay:>11}{r['increment_compute_ms']['p99'] or 0:>8.3f}"
            f"{r['offline_windows_per_s'] or 0:>9.0f}{r['fit_s']:>7.1f}\n"
        )
    for r in out["results"]:
        w(f"\n{r['classifier']} {r['window_ms']:g} ms: precision / recall per class\n")
        for name, pr in r["per_class"].items():
            w(f"  {name:<18}{pr['precision']:>7.3f}{pr['recall']:>8.3f}  (n={pr['support']})\n")
        w("  confusion (rows true, columns predicted):\n")
        for name, row in zip(r["classes"], r["confusion"], strict=True):
            w(f"  {name:<18}" + "".join(f"{v:>7d}" for v in row) + "\n")
        if "confusion_png" in r:
            w(f"  {r['confusion_png']}\n")
