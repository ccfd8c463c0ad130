"""``sparsectl leap-send`` and ``sparsectl leap-record``: the bridge for recordings and tests.

- ``sparsectl leap-send FILE|synthetic --port P [--rate HZ] [--loop]`` streams frames (a JSON-lines
  or ``.lmr`` recording, or the seeded synthetic stream) to a loopback UDP port, one LeapJS JSON
  frame per datagram, paced by the frames' timestamps or by ``--rate``.
- ``sparsectl leap-record --port P FILE`` writes the valid frames arriving on a port to a
  JSON-lines file (malformed datagrams are counted and skipped).
- ``sparsectl leap-train FOLDER --out model.npz`` trains the gesture MLP on the LeapGesture
  recordings of the nine gestures' finger patterns (for ``features: bending+geometry``).

Registered through the ``sparsectl.commands`` entry point (``register(subparsers)``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["register", "send_main", "record_main", "train_main"]


def _port(text: str) -> int:
    p = int(text)
    if not 1 <= p <= 65535:
        raise argparse.ArgumentTypeError(f"port must be in 1..65535, got {p}")
    return p


def register(sub: Any) -> None:
    """Add the two subcommands to the ``sparsectl`` parser."""
    p = sub.add_parser("leap-send", help="stream Leap frames (file or synthetic) to a UDP port")
    p.add_argument("source", help="a .jsonl/.lmr recording, or 'synthetic'")
    p.add_argument("--port", type=_port, required=True, help="destination port on 127.0.0.1")
    p.add_argument("--host", default="127.0.0.1", help="destination address (loopback)")
    p.add_argument("--rate", type=float, metavar="HZ", help="fixed rate (default: timestamps)")
    p.add_argument("--loop", action="store_true", help="start again at the end")
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic stream")
    p.add_argument("--segments", type=int, default=24, help="synthetic: random segments")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.set_defaults(func=send_main)

    p = sub.add_parser("leap-record", help="record Leap frames arriving on a UDP port")
    p.add_argument("file", help="JSON-lines file to write")
    p.add_argument("--port", type=_port, required=True, help="port to listen on (127.0.0.1)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (loopback)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--frames", type=int, metavar="N", help="stop after N frames")
    p.add_argument(
        "--idle-timeout", type=float, metavar="S", help="stop after S seconds without data"
    )
    p.set_defaults(func=record_main)

    p = sub.add_parser(
        "leap-train",
        help="train the gesture MLP on LeapGesture recordings (rABCDE.lmr of the nine gestures)",
    )
    p.add_argument("folder", help="folder with the r<pattern>.lmr recordings")
    p.add_argument("--out", required=True, help="where to write the model (.npz)")
    p.add_argument("--stride", type=int, default=3, help="use every n-th frame")
    p.add_argument("--seed", type=int, default=0, help="seed of the weight initialisation")
    p.set_defaults(func=train_main)


def _frames(args: argparse.Namespace) -> Any:
    from sparsectl.errors import UserError
    from sparsectl.plugins.inputs.leap.frame import MalformedFrame, read_recording

    if args.source == "synthetic":
        import numpy as np

        from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap

        cfg = SynthConfig(n_segments=args.segments, **({"rate_hz": args.rate} if args.rate else {}))

        def synth() -> Any:
            gen = SyntheticLeap(cfg, np.random.default_rng(args.seed))
            return (s.frame for s in (gen.sample(i) for i in range(len(gen))) if s.frame)

        return synth
    path = Path(args.source)
    if not path.is_file():
        raise UserError(f"{path}: no such recording (give a .jsonl or .lmr file, or 'synthetic')")
    try:
        frames = read_recording(path)
    except (MalformedFrame, ValueError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: not a Leap recording: {exc}") from None
    return lambda: iter(frames)


def send_main(args: argparse.Namespace) -> int:
    """Run ``leap-send``; returns the exit code."""
    import threading

    from sparsectl.plugins.inputs.leap.udp import LeapSender

    sender = LeapSender(_frames(args), args.port, args.host, rate_hz=args.rate, loop=args.loop)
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


def record_main(args: argparse.Namespace) -> int:
    """Run ``leap-record``; returns the exit code."""
    from sparsectl.plugins.inputs.leap.udp import record_stream

    counts = record_stream(
        args.port,
        args.file,
        host=args.host,
        duration_s=args.duration,
        max_frames=args.frames,
        idle_timeout_s=args.idle_timeout,
    )
    print(f"recorded {counts['frames']} frames to {args.file} ({counts['malformed']} malformed)")
    return 0


def train_main(args: argparse.Namespace) -> int:
    """Run ``leap-train``; returns the exit code."""
    from sparsectl.errors import UserError
    from sparsectl.plugins.inputs.leap.gesture_eval import (
        load_gesture_recordings,
        train_on_recordings,
    )

    folder = Path(args.folder)
    if not folder.is_dir():
        raise UserError(f"{folder}: no such folder")
    recs = load_gesture_recordings(folder)
    if len({r.label for r in recs}) < 2:
        raise UserError(
            f"{folder}: needs r<pattern>.lmr recordings of at least two of the nine gestures "
            "(e.g. r01000.lmr for G1)"
        )
    model = train_on_recordings(recs, train_stride=max(1, args.stride), seed=args.seed)
    model.save(args.out)
    n = sum(len(r.X) for r in recs)
    print(f"trained on {len(recs)} recordings ({n} frames) -> {args.out}")
    return 0
