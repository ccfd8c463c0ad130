"""``sparsectl emg fit|eval CONFIG``: train and save the sEMG decoder, evaluate it held out.

Registered through the ``sparsectl.commands`` entry-point group (``register(subparsers)``).
Both commands read the ``input`` section (which must be ``type: semg``) of a run config.

- ``sparsectl emg fit CONFIG [--out MODEL.npz]`` trains on ``input.train_source`` (or the source)
  and writes ``input.model_path`` (or ``--out``).
- ``sparsectl emg send CONFIG --port N [--fast] [--loop]`` replays the config's file or synthetic
  source as UDP datagrams (what an amplifier bridge sends), for a run with a ``udp`` source.
- ``sparsectl emg eval CONFIG [--json] [--classifiers a,b] [--window-ms 64,200] [--png DIR]``
  splits the training recording by ``input.evaluation`` (selectors such as train {session: 1},
  test {session: 2}; leave one subject out; trial, repetition, session or time), per subject
  where there are several, trains on one part and reports per fold and on average: window
  accuracy, per-class precision/recall, confusion matrices (PNG), the decision delay at gesture
  onsets and the offline throughput, for each classifier x window length asked for.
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
    from sparsectl.plugins.inputs.semg.evaluation import confusion_png, evaluate_folds, folds

    plugin = _input(args)
    cfg = plugin.config
    try:
        rec = plugin.load_recording(plugin._train_config())
        names = [name for name, _train, _test in folds(rec, cfg.evaluation)]
    except (OSError, ValueError) as exc:
        raise UserError(str(exc)) from exc
    for note in rec.meta.get("notes", []):
        print(f"data: {note}", file=sys.stderr)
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
            try:
                res = evaluate_folds(dcfg, rec, cfg.evaluation, rng=plugin.rng)
            except ValueError as exc:
                raise UserError(f"{args.config}: {exc}") from exc
            # one figure for the whole evaluation: the mean over folds (or the one fold)
            res["window_accuracy"] = res["mean_accuracy"]
            if args.png:
                _pngs(res, args.png, confusion_png)
            results.append(res)
    out = {
        "config": args.config,
        "split": cfg.evaluation.model_dump(),
        "folds": names,
        "data": {"notes": rec.meta.get("notes", []), "samples": int(rec.data.shape[0])},
        "results": results,
    }
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    _print_table(out)
    return 0


def _pngs(res: dict[str, Any], folder: str, confusion_png: Any) -> None:
    """The pooled confusion matrix, and one per fold when there are several."""
    stem = f"confusion_{res['classifier']}_{int(res['window_ms'])}ms"
    title = f"{res['classifier']}, {res['window_ms']:g} ms: mean {res['mean_accuracy']:.3f}"
    res["confusion_png"] = str(
        confusion_png(res["confusion"], res["classes"], f"{folder}/{stem}.png", title)
    )
    if len(res["folds"]) > 1:
        for f in res["folds"]:
            tag = f["fold"].replace(" ", "_")
            f["confusion_png"] = str(
                confusion_png(
                    f["confusion"],
                    f["classes"],
                    f"{folder}/{stem}_{tag}.png",
                    f"{res['classifier']}, {f['fold']}: {f['window_accuracy']:.3f}",
                )
            )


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
    w(f"folds: {', '.join(out['folds'])} ({_describe_split(s)})\n")
    w(
        f"{'classifier':<14}{'window':>8}{'fold':>14}{'accuracy':>10}{'delay p50':>11}"
        f"{'p99 ms':>8}{'win/s':>9}{'fit s':>7}\n"
    )
    for r in out["results"]:
        for f in r["folds"]:
            d = f["decision_delay_s"]["p50"]
            delay = f"{d * 1e3:.0f} ms" if d is not None else "-"
            w(
                f"{r['classifier']:<14}{r['window_ms']:>6g}ms{f['fold']:>14}"
                f"{f['window_accuracy']:>10.4f}{delay:>11}"
                f"{f['increment_compute_ms']['p99'] or 0:>8.3f}"
                f"{f['offline_windows_per_s'] or 0:>9.0f}{f['fit_s']:>7.1f}\n"
            )
        if len(r["folds"]) > 1:
            w(
                f"{r['classifier']:<14}{r['window_ms']:>6g}ms{'mean':>14}"
                f"{r['mean_accuracy']:>10.4f}   (worst {r['min_accuracy']:.4f})\n"
            )
    for r in out["results"]:
        w(f"\n{r['classifier']} {r['window_ms']:g} ms, all folds: precision / recall per class\n")
        for name, pr in r["per_class"].items():
            w(f"  {name:<18}{pr['precision']:>7.3f}{pr['recall']:>8.3f}  (n={pr['support']})\n")
        w("  confusion (rows true, columns predicted):\n")
        for name, row in zip(r["classes"], r["confusion"], strict=True):
            w(f"  {name:<18}" + "".join(f"{v:>7d}" for v in row) + "\n")
        if "confusion_png" in r:
            w(f"  {r['confusion_png']}\n")


def _describe_split(s: dict[str, Any]) -> str:
    if isinstance(s["test"], dict):
        return f"train {s['train'] or 'the rest'}, test {s['test']}"
    if s["by"] == "time":
        return f"test the last {s['test_fraction']:.0%}"
    if s["by"] == "subject":
        return "leave one subject out"
    return f"by {s['by']}, test {s['test'] if s['test'] is not None else 'default'}"
