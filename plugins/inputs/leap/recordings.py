"""Leap recordings in the layouts people have them, read the same way everywhere.

One reader serves ``leap-send``, ``leap-serve``, ``source: replay``, ``send: file`` and
``leap-train``. The layout is found from the content, not the name, so a renamed file works:

- gzip of any of the below (recognised by its magic bytes, whatever the suffix);
- a JSON document: an array of LeapJS frames, an object with the frames under a key (``frames``,
  ``data`` or any key holding a list of frame objects, the shape LeapJS-based tools save), or a
  single frame;
- JSON lines: one frame object per line (what ``leap-record`` writes: :func:`record_stream`);
- the LeapGesture ``.lmr`` text format (by its suffix, before any ``.gz``: it is not JSON).

Protocol messages that a WebSocket capture contains (the service's ``{"serviceVersion": ...,
"version": 6}`` and ``{"event": ...}``) are skipped; any other entry that is not a valid frame
is an error naming the file and the line or index. A frame may carry a label field (for
``leap-train``'s ``label: field:NAME``); the document's top level may too.
"""

from __future__ import annotations

import gzip
import io
import json
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from sparsectl.plugins.inputs.leap.frame import (
    LeapFrame,
    MalformedFrame,
    decode_message,
    frame_to_json,
    parse_frame,
    parse_lmr_line,
    reject_json_constant,
    scan_datagram,
)

__all__ = [
    "FRAME_KEYS",
    "RECORDING_SUFFIXES",
    "Recording",
    "is_protocol_message",
    "load_recording",
    "loop_pass",
    "loop_period",
    "parse_message",
    "read_recording",
    "record_stream",
]

FRAME_KEYS = ("frames", "data")
"""Keys under which a JSON document keeps its frames, tried first (then any list of frames)."""

RECORDING_SUFFIXES = (".jsonl", ".json", ".ndjson", ".lmr")
"""Suffixes (before an optional ``.gz``) that ``leap-train`` picks up when it walks a folder."""

GZIP_MAGIC = b"\x1f\x8b"


@dataclass
class Recording:
    """The frames of one file, with a per-frame label (a frame's label field) where present and
    the document's top-level fields other than the frames (``meta``)."""

    path: Path
    frames: list[LeapFrame]
    labels: list[str | None] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)


def is_protocol_message(obj: Any) -> bool:
    """The Leap service's version or event messages: not frames, not errors."""
    return (
        isinstance(obj, dict) and "hands" not in obj and ("serviceVersion" in obj or "event" in obj)
    )


def loop_period(frames: Sequence[LeapFrame]) -> float:
    """How long one pass of a looped recording lasts in its own time (s): from its first frame
    to one mean frame interval after its last (1/60 s for a single frame)."""
    if len(frames) < 2:
        return 1 / 60
    span = frames[-1].timestamp - frames[0].timestamp
    return span + span / (len(frames) - 1) if span > 0 else len(frames) / 60


def loop_pass(frames: Sequence[LeapFrame], k: int) -> list[LeapFrame]:
    """Pass ``k`` (0: as recorded) of a recording played in a loop: ids and timestamps go on
    from the previous pass, as a device's do. Played again as recorded, a pass would go back
    in time, and a receiver drops frames that go back by less than a second as stale (a
    recording shorter than that would be heard once) or reads a restarted stream."""
    if k == 0 or not frames:
        return list(frames)
    dt = k * loop_period(frames)
    di = k * (max(f.id for f in frames) - min(f.id for f in frames) + 1)
    return [LeapFrame(id=f.id + di, timestamp=f.timestamp + dt, hands=f.hands) for f in frames]


def parse_message(data: bytes | str, max_bytes: int) -> LeapFrame | None:
    """One live message (a UDP datagram, a WebSocket message) as a frame; None for the
    service's own messages (its version, device events), which are not frames.

    Plain valid frames take the compiled scan; anything else the general path, which raises
    :class:`MalformedFrame` naming what is wrong."""
    frame = scan_datagram(data, max_bytes)
    if frame is not None:
        return frame
    obj = decode_message(data, max_bytes)
    return None if is_protocol_message(obj) else parse_frame(obj)


class MessageSource(Protocol):
    """What :func:`record_stream` reads: ``UdpReceiver`` or ``WebSocketReceiver``."""

    def wait(self, timeout: float) -> bool: ...

    def drain(self) -> list[bytes] | list[bytes | str]: ...


def record_stream(
    rx: MessageSource,
    path: str | Path,
    duration_s: float | None = None,
    max_frames: int | None = None,
    stop: threading.Event | None = None,
    idle_timeout_s: float | None = None,
    max_bytes: int = 1 << 20,
    on_interrupt: Callable[[], None] | None = None,
) -> dict[str, int]:
    """Write the valid frames an opened receiver gets to a JSON-lines file, as they come.

    Malformed messages are counted and skipped, the service's own messages counted. Stops
    after ``duration_s``, ``max_frames`` frames, ``idle_timeout_s`` without a frame, when
    ``stop`` is set, or on Ctrl-C (then ``on_interrupt()`` is called): what was recorded
    stays, line by line. Returns counts ``{"frames", "malformed", "protocol_messages"}``.
    """
    counts = {"frames": 0, "malformed": 0, "protocol_messages": 0}
    start = last = time.monotonic()
    with open(path, "w", encoding="utf-8") as fh:
        try:
            while True:
                now = time.monotonic()
                if duration_s is not None and now - start >= duration_s:
                    break
                if idle_timeout_s is not None and now - last >= idle_timeout_s:
                    break
                if stop is not None and stop.is_set():
                    break
                if not rx.wait(0.05):
                    continue
                for data in rx.drain():
                    try:
                        frame = parse_message(data, max_bytes)
                    except MalformedFrame:
                        counts["malformed"] += 1
                        continue
                    if frame is None:
                        counts["protocol_messages"] += 1
                        continue
                    last = time.monotonic()
                    fh.write(json.dumps(frame_to_json(frame), separators=(",", ":")) + "\n")
                    counts["frames"] += 1
                    if max_frames is not None and counts["frames"] >= max_frames:
                        return counts
        except KeyboardInterrupt:  # the user's way to end a recording: keep what came
            if on_interrupt is not None:
                on_interrupt()
    return counts


def _raw_bytes(path: Path) -> bytes:
    data = path.read_bytes()
    if data[:2] == GZIP_MAGIC:
        try:
            return gzip.decompress(data)
        except (OSError, EOFError) as exc:
            raise MalformedFrame("bad_gzip", str(exc), str(path)) from None
    return data


def _logical_suffix(path: Path) -> str:
    """``x.jsonl.gz`` -> ``.jsonl``; ``x.lmr`` -> ``.lmr``."""
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    return suffixes[-1] if suffixes else ""


def _frames_of_document(doc: Any, path: Path) -> tuple[list[Any], dict[str, Any], str]:
    """The frame entries of a decoded JSON document, its metadata and where they were found."""
    if isinstance(doc, list):
        return doc, {}, "[]"
    if not isinstance(doc, dict):
        raise MalformedFrame("not_object", f"a JSON {type(doc).__name__}, not frames", str(path))
    if "hands" in doc:
        return [doc], {}, "frame"
    keys = [k for k in FRAME_KEYS if isinstance(doc.get(k), list)]
    keys += [
        k
        for k, v in doc.items()
        if k not in keys
        and isinstance(v, list)
        and v
        and isinstance(v[0], dict)
        and "hands" in v[0]
    ]
    if not keys:
        raise MalformedFrame(
            "missing",
            f"a JSON object without frames (expected a list under one of "
            f"{', '.join(FRAME_KEYS)} or any key)",
            str(path),
        )
    return doc[keys[0]], {k: v for k, v in doc.items() if k != keys[0]}, keys[0]


def _entries(path: Path) -> tuple[Iterator[tuple[str, Any]], dict[str, Any]]:
    """(where, decoded object) of every entry of a JSON recording, and the document's meta."""
    raw = _raw_bytes(path)
    try:
        text = raw.decode("utf-8-sig")  # tools on Windows write a BOM
    except UnicodeDecodeError as exc:
        raise MalformedFrame("not_utf8", str(exc), str(path)) from None
    if not text.strip():  # JSON lines with no line yet: a recording of no frames
        return iter(()), {}
    try:
        doc = json.loads(text, parse_constant=reject_json_constant)
    except json.JSONDecodeError as exc:
        if exc.msg != "Extra data":
            raise MalformedFrame("bad_json", exc.msg, f"{path}:{exc.lineno}:{exc.colno}") from None
        return _lines(path, text), {}
    except MalformedFrame as exc:
        raise exc.at(str(path)) from None
    except RecursionError:
        raise MalformedFrame("bad_json", "nested too deeply", str(path)) from None
    entries, meta, where = _frames_of_document(doc, path)
    return ((f"{where}[{i}]", e) for i, e in enumerate(entries)), meta


def _lines(path: Path, text: str) -> Iterator[tuple[str, Any]]:
    for n, line in enumerate(io.StringIO(text), 1):
        if not line.strip():
            continue
        try:
            yield str(n), json.loads(line, parse_constant=reject_json_constant)
        except MalformedFrame as exc:
            raise exc.at(f"{path}:{n}") from None
        except (ValueError, RecursionError) as exc:
            raise MalformedFrame("bad_json", str(exc)[:80], f"{path}:{n}") from None


def load_recording(path: str | Path, label_field: str | None = None) -> Recording:
    """Read a recording in any supported layout (see the module docstring).

    ``label_field``: the per-frame field holding a label (kept in :attr:`Recording.labels`; a
    frame without it falls back to the document's top-level field of that name).

    Raises
    ------
    MalformedFrame
        naming the file and the entry (``path:line`` or ``path: frames[i]``).
    OSError
        when the file cannot be read.
    """
    p = Path(path)
    if _logical_suffix(p) == ".lmr":
        text = _raw_bytes(p).decode("utf-8", errors="strict")
        frames = []
        for n, line in enumerate(io.StringIO(text)):
            if not line.strip():
                continue
            try:
                frames.append(parse_lmr_line(line, frame_id=n))
            except (ValueError, IndexError) as exc:
                raise MalformedFrame("bad_lmr", str(exc), f"{p}:{n + 1}") from None
        return Recording(p, frames, [None] * len(frames))
    entries, meta = _entries(p)
    default = meta.get(label_field) if label_field else None
    rec = Recording(p, [], [], meta)
    for where, obj in entries:
        if is_protocol_message(obj):
            continue
        try:
            rec.frames.append(parse_frame(obj))
        except MalformedFrame as exc:
            raise exc.at(f"{p}:{where}") from None
        label = obj.get(label_field, default) if label_field else None
        rec.labels.append(None if label is None else str(label))
    return rec


def read_recording(path: str | Path) -> list[LeapFrame]:
    """The frames of a recording in any supported layout (see :func:`load_recording`)."""
    return load_recording(path).frames
