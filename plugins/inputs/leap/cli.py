"""The Leap commands: the bridges for recordings and tests, and training.

- ``sparsectl leap-send FILE|synthetic --port P [--rate HZ] [--loop]`` streams frames (a
  recording in any layout of :mod:`.recordings`, or the seeded synthetic stream) to a loopback
  UDP port, one LeapJS JSON frame per datagram, paced by the frames' timestamps or ``--rate``.
- ``sparsectl leap-serve FILE... [--port 6437]`` serves recordings (one after the other) as
  the Leap service's v6 WebSocket does (:mod:`.ws`), for demos and tests.
- ``sparsectl leap-record FILE (--port P | --url [URL])`` writes the valid frames arriving on
  a loopback UDP port, or from the Leap service's WebSocket (a real device; ``--url`` alone:
  ``ws://127.0.0.1:6437/v6.json``), to a JSON-lines file as they come (malformed messages are
  counted and skipped; Ctrl-C ends it and keeps what came); with ``--shapes`` a guided session
  records one file per shape into the folder FILE.
- ``sparsectl leap-train PATH... --out model.json [--config FILE]`` trains the gesture
  classifier on labelled recordings in any layout (see :mod:`.training`) and writes the model
  and its training report.
- ``sparsectl leap-eval PATH... [--model FILE] [--config FILE] [--json]`` gives a model's
  figures (issue 17's, by person and class, with its decision rule) on labelled recordings,
  e.g. of people it was not trained on.

Registered through the ``sparsectl.commands`` entry point (``register(subparsers)``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["register", "send_main", "serve_main", "record_main", "train_main", "eval_main"]


def _port(text: str) -> int:
    p = int(text)
    if not 1 <= p <= 65535:
        raise argparse.ArgumentTypeError(f"port must be in 1..65535, got {p}")
    return p


def _pacing_options(p: argparse.ArgumentParser) -> None:
    """The options of a command that plays recordings or a synthetic stream (send and serve)."""
    p.add_argument("--rate", type=float, metavar="HZ", help="fixed rate (default: timestamps)")
    p.add_argument("--loop", action="store_true", help="start again at the end")
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic stream")
    p.add_argument("--segments", type=int, default=24, help="synthetic: random segments")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")


def register(sub: Any) -> None:
    """Add the Leap subcommands to the ``sparsectl`` parser."""
    p = sub.add_parser("leap-send", help="stream Leap frames (file or synthetic) to a UDP port")
    p.add_argument("source", help="a recording (LeapJS JSON or lines, .gz, .lmr) or 'synthetic'")
    p.add_argument("--port", type=_port, required=True, help="destination port on 127.0.0.1")
    p.add_argument("--host", default="127.0.0.1", help="destination address (loopback)")
    _pacing_options(p)
    p.set_defaults(func=send_main)

    p = sub.add_parser("leap-serve", help="serve recordings as the Leap service's WebSocket (v6)")
    p.add_argument("sources", nargs="+", metavar="FILE", help="recordings, or 'synthetic'")
    p.add_argument("--port", type=_port, default=6437, help="port on 127.0.0.1 (the service's)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (loopback)")
    _pacing_options(p)
    p.set_defaults(func=serve_main)

    p = sub.add_parser(
        "leap-record", help="record Leap frames from a UDP port or the Leap service (WebSocket)"
    )
    p.add_argument("file", help="JSON-lines file to write (with --shapes: a folder)")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", type=_port, help="UDP port to listen on (127.0.0.1)")
    where.add_argument(
        "--url",
        nargs="?",
        const="",  # the service's own endpoint (ws.LEAP_WS_URL), resolved when recording
        metavar="URL",
        help="the Leap service's WebSocket (without URL: its v6 endpoint on 127.0.0.1, a real "
        "device)",
    )
    p.add_argument("--host", default="127.0.0.1", help="UDP: address to listen on (loopback)")
    p.add_argument("--overwrite", action="store_true", help="replace FILE if it exists")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--frames", type=int, metavar="N", help="stop after N frames")
    p.add_argument(
        "--idle-timeout", type=float, metavar="S", help="stop after S seconds without a frame"
    )
    p.add_argument(
        "--shapes",
        nargs="*",
        metavar="SHAPE",
        help="a guided session: each shape in turn, after a prompt and --countdown, for "
        "--duration seconds (default 10), to FILE/<shape>.jsonl; without names the shapes of "
        "the shipped model's class map (the shared data's: leap-eval and leap-train read them)",
    )
    p.add_argument(
        "--countdown", type=float, default=3.0, metavar="S", help="--shapes: seconds to get ready"
    )
    p.set_defaults(func=record_main)

    p = sub.add_parser(
        "leap-train", help="train the gesture classifier on labelled recordings (any layout)"
    )
    p.add_argument("paths", nargs="+", metavar="PATH", help="recordings or folders of them")
    p.add_argument("--out", required=True, help="the model to write (.json, or .npz)")
    p.add_argument("--config", help="training config (YAML: class map, labels, network)")
    p.add_argument("--report", help="training report to write (default: OUT's .report.json)")
    p.add_argument("--stride", type=int, help="use every n-th recorded frame (overrides)")
    p.add_argument("--seed", type=int, help="seed of the weight initialisation (overrides)")
    p.set_defaults(func=train_main)

    p = sub.add_parser(
        "leap-eval",
        help="a gesture model's figures on labelled recordings of people (by person and class)",
    )
    p.add_argument("paths", nargs="+", metavar="PATH", help="recordings or folders of them")
    p.add_argument("--model", help="the model (default: the shipped one)")
    p.add_argument(
        "--config", help="class map and labels (YAML; default: the model's training config)"
    )
    p.add_argument("--json", action="store_true", help="print the whole result as JSON")
    p.set_defaults(func=eval_main)


def _frames(args: argparse.Namespace, source: str) -> Any:
    """A callable returning a fresh iterator of the frames of ``source`` (a file or
    'synthetic'); UserError naming the file when it is not a readable recording."""
    from sparsectl.errors import UserError
    from sparsectl.plugins.inputs.leap.frame import MalformedFrame
    from sparsectl.plugins.inputs.leap.recordings import read_recording

    if source == "synthetic":
        import numpy as np

        from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap

        cfg = SynthConfig(n_segments=args.segments, **({"rate_hz": args.rate} if args.rate else {}))

        def synth() -> Any:
            gen = SyntheticLeap(cfg, np.random.default_rng(args.seed))
            return (s.frame for s in (gen.sample(i) for i in range(len(gen))) if s.frame)

        return synth
    path = Path(source)
    if not path.is_file():
        raise UserError(f"{path}: no such recording (give a recording file, or 'synthetic')")
    try:
        frames = read_recording(path)
    except MalformedFrame as exc:  # it names the file and the entry
        raise UserError(f"not a Leap recording: {exc}") from None
    except (UnicodeDecodeError, OSError) as exc:
        raise UserError(f"{path}: not a Leap recording: {exc}") from None
    if not frames:
        raise UserError(f"{path}: no frames in the recording")
    return lambda: iter(frames)


def _chained(args: argparse.Namespace, sources: list[str]) -> Any:
    """Several recordings one after the other, each retimed to follow the previous one."""
    from sparsectl.plugins.inputs.leap.frame import LeapFrame

    parts = [_frames(args, s) for s in sources]
    if len(parts) == 1:
        return parts[0]

    def chain() -> Any:
        offset, n = 0.0, 0
        for part in parts:
            frames = list(part())
            t0 = frames[0].timestamp
            for f in frames:
                yield LeapFrame(id=n, timestamp=offset + f.timestamp - t0, hands=f.hands)
                n += 1
            offset += frames[-1].timestamp - t0 + 1.0 / (args.rate or 60.0)

    return chain


def send_main(args: argparse.Namespace) -> int:
    """Run ``leap-send``; returns the exit code."""
    import threading

    from sparsectl.plugins.inputs.leap.udp import LeapSender

    sender = LeapSender(
        _frames(args, args.source), args.port, args.host, rate_hz=args.rate, loop=args.loop
    )
    if args.duration is not None:
        timer = threading.Timer(args.duration, sender.request_stop)
        timer.daemon = True
        timer.start()
    try:
        sender.run()
    except KeyboardInterrupt:
        sender.request_stop()
    if sender.error is not None:
        print(f"sparsectl leap-send: error: {sender.error}", file=sys.stderr)
        return 1
    print(f"sent {sender.sent} frames to {args.host}:{args.port}")
    return 0


def serve_main(args: argparse.Namespace) -> int:
    """Run ``leap-serve``; returns the exit code."""
    import time

    from sparsectl.errors import UserError
    from sparsectl.plugins.inputs.leap.ws import LeapServer

    frames = _chained(args, args.sources)
    try:
        server = LeapServer(frames, args.port, args.host, rate_hz=args.rate, loop=args.loop)
        server.start()
    except OSError as exc:
        raise UserError(f"leap-serve: cannot listen on {args.host}:{args.port}: {exc}") from None
    looped = ", looped" if args.loop else ""
    print(
        f"listening on {server.url} ({server.n_frames} frames, {server.period:.1f} s{looped})",
        flush=True,
    )
    try:
        end = None if args.duration is None else time.monotonic() + args.duration
        while end is None or time.monotonic() < end:
            if server.finished():
                break  # everything was sent to whoever was connected
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    print(f"served {server.counts['sent']} frames to {server.counts['connections']} client(s)")
    return 0


def record_main(args: argparse.Namespace) -> int:
    """Run ``leap-record``; returns the exit code (2: the service could not be reached)."""
    from sparsectl.errors import UserError
    from sparsectl.plugins.inputs.leap.udp import UdpReceiver
    from sparsectl.plugins.inputs.leap.ws import LEAP_WS_URL, WebSocketReceiver

    takes: list[tuple[str | None, Path]]
    if args.shapes is None:
        takes = [(None, Path(args.file))]
    else:
        shapes = args.shapes or _shipped_shapes()
        takes = [(shape, Path(args.file) / f"{shape}.jsonl") for shape in shapes]
    existing = [str(out) for _, out in takes if out.exists()]
    if existing and not args.overwrite:
        names = ", ".join(existing)
        raise UserError(f"{names} exists: give another name, or --overwrite to replace it")
    rx: UdpReceiver | WebSocketReceiver
    if args.url is None:
        rx = UdpReceiver(args.host, args.port).open()
        where = f"udp://{args.host}:{rx.port}"
    else:
        where = args.url or LEAP_WS_URL
        rx = WebSocketReceiver(where).open()
    try:
        # a session does not start without the service: 16 shapes would wait in vain
        session_ready = (
            args.shapes is None or not isinstance(rx, WebSocketReceiver) or rx.wait_connected(5.0)
        )
        for shape, out in takes if session_ready else ():
            if not _record_take(rx, where, shape, out, args):
                break
    finally:
        rx.close()
    if isinstance(rx, WebSocketReceiver) and not rx.counts["connections"]:
        for _, out in takes:
            out.unlink(missing_ok=True)  # empty: they would only stand in the way of a retry
        print(
            f"leap-record: error: no connection to {where} ({rx.last_error or 'no answer'}): "
            "is the Leap service (or leap-serve) running?",
            file=sys.stderr,
        )
        return 2
    return 0


def _record_take(rx: Any, where: str, shape: str | None, out: Path, args: Any) -> bool:
    """One recording of ``leap-record`` (one shape of a guided session); False when Ctrl-C
    ended it, which ends the session too."""
    import time

    from sparsectl.plugins.inputs.leap.recordings import record_stream

    duration = args.duration
    if shape is not None:
        duration = 10.0 if duration is None else duration
        out.parent.mkdir(parents=True, exist_ok=True)
        print(f"{shape}: show it now, recording in {args.countdown:g} s", flush=True)
        try:
            time.sleep(args.countdown)
        except KeyboardInterrupt:
            return False
        rx.drain()  # what came while the hand took the shape is not the shape
    print(f"recording from {where} to {out} (Ctrl-C ends it)", flush=True)
    stopped: list[bool] = []  # Ctrl-C
    counts = record_stream(
        rx,
        out,
        duration_s=duration,
        max_frames=args.frames,
        idle_timeout_s=args.idle_timeout,
        on_interrupt=lambda: stopped.append(True),
    )
    print(
        f"recorded {counts['frames']} frames to {out} ({counts['malformed']} malformed, "
        f"{counts['protocol_messages']} service messages)",
        flush=True,
    )
    return not stopped


def _shipped_shapes() -> list[str]:
    """The recorded shapes of the shipped model's class map, gestures first."""
    from sparsectl.plugins.inputs.leap.model_store import training_report

    classes: dict[str, list[str]] = training_report()["config"]["classes"]
    return [shape for target in sorted(classes) for shape in classes[target]]


def train_main(args: argparse.Namespace) -> int:
    """Run ``leap-train``; returns the exit code."""
    import json

    from sparsectl.plugins.inputs.leap.training import load_train_config, train

    cfg = load_train_config(args.config)
    overrides = {k: v for k, v in (("stride", args.stride), ("seed", args.seed)) if v is not None}
    if overrides:
        cfg = cfg.model_copy(update=overrides)
    model, report, recs = train(args.paths, cfg)
    out = Path(args.out)
    model.save(out)
    report_path = Path(args.report) if args.report else out.with_suffix(".report.json")
    report_path.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    n = sum(len(r.X) for r in recs)
    skipped = report["skipped_labels"]
    print(
        f"trained {report['features']} model on {len(recs)} sequences ({n} frames, "
        f"{len(report['people'])} people) + {model.provenance['synthetic_frames']} synthetic "
        f"frames -> {out} (report {report_path})"
        + (f"; skipped labels not in the class map: {', '.join(skipped)}" if skipped else "")
    )
    audit = report["label_audit"]
    if audit:
        # Trained on as given, but a user should know which labels the device did not see.
        print(
            f"{len(audit)} sequences' skeletons contradict their labels (index..little "
            "straight, label vs skeleton, share of frames; the report's label_audit): "
            + ", ".join(
                f"{a['person']}/{a['recorded']} ({a['label']} {a['fingers']} vs "
                f"{a['skeleton']}, {a['share']:.0%})"
                for a in audit
            )
        )
    return 0


def eval_main(args: argparse.Namespace) -> int:
    """Run ``leap-eval``; returns the exit code (0: the figures were made, met or not)."""
    import json

    from sparsectl.plugins.inputs.leap.training import evaluate_on_recordings

    res = evaluate_on_recordings(args.paths, args.config, args.model)
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    people = res["people"]
    print(
        f"{res['model'] or args.model}: {len(people)} people, {res['files']} files, rule "
        + ", ".join(f"{k} {v}" for k, v in res["decision"].items())
    )
    if res["people_trained_on"]:
        named = ", ".join(res["people_trained_on"])
        if res["trained_as"] != res["people_trained_on"]:
            named += f" (in training: {', '.join(res['trained_as'])})"
        print(
            f"trained on {named} ({res['files_trained_on']} of these {res['files']} files were "
            "in its training data): not figures of new users"
        )
    print(f"{'class':6} {'frames':>7} {'no dec.':>7} {'raw':>6} {'decided':>7}  worst person")
    for lab, v in res["per_class"].items():
        worst = min(((p[lab], q) for q, p in res["per_person"].items() if lab in p), default=None)
        print(
            f"{lab:6} {v['frames']:7d} {v['no_decision']:7d} {v['raw']:6.3f} "
            f"{v['debounced']:7.3f}  " + (f"{worst[1]} {worst[0]:.3f}" if worst else "")
        )
    for a in res["label_audit"]:
        print(
            f"label audit: {a['person']}/{a['recorded']} ({a['label']}): index..little "
            f"{a['skeleton']} in {a['share']:.0%} of frames, the label's {a['fingers']}"
        )
    print(
        f"reject shapes' state-machine transitions: {res['fsm_transitions_from_reject_shapes']}; "
        + "goals: "
        + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in res["goals"].items())
    )
    return 0
