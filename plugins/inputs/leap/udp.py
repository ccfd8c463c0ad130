"""Loopback UDP transport of LeapJS frames: a non-blocking receiver and a sender.

One JSON frame per datagram (what Leap WebSocket-to-UDP bridges and seed 004's Unity program
send). Everything binds to 127.0.0.1 only: nothing here broadcasts or leaves the machine.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from sparsectl.plugins.inputs.leap.frame import LeapFrame, frame_to_json

__all__ = ["UdpReceiver", "LeapSender", "encode_frame", "looped", "pass_period", "schedule"]

LOOPBACK = "127.0.0.1"
MAX_UDP = 65535


def encode_frame(frame: LeapFrame) -> bytes:
    """The datagram of a frame: compact UTF-8 JSON in the LeapJS schema."""
    return json.dumps(frame_to_json(frame), separators=(",", ":")).encode("utf-8")


class UdpReceiver:
    """A non-blocking UDP socket on the loopback interface.

    Parameters
    ----------
    host : address to bind (loopback only by default).
    port : port to bind; 0 picks a free one (read :attr:`port` after :meth:`open`).
    rcvbuf : requested kernel receive buffer (bytes), so bursts are not lost.
    """

    def __init__(self, host: str = LOOPBACK, port: int = 0, rcvbuf: int = 4 << 20) -> None:
        self.host, self.requested_port, self.rcvbuf = host, int(port), int(rcvbuf)
        self.sock: socket.socket | None = None
        self.port = 0

    def open(self) -> UdpReceiver:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.rcvbuf)
            sock.bind((self.host, self.requested_port))
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        self.sock = sock
        self.port = int(sock.getsockname()[1])
        return self

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def drain(self, limit: int = 100000) -> list[bytes]:
        """All datagrams waiting now (at most ``limit``), without blocking."""
        out: list[bytes] = []
        if self.sock is None:
            return out
        while len(out) < limit:
            try:
                data = self.sock.recv(MAX_UDP)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP errors surfacing on Linux: not data, keep going
                continue
            out.append(data)
        return out

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s until a datagram is readable."""
        import select

        if self.sock is None:
            return False
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        return bool(r)


def schedule(
    frames: Callable[[], Iterable[LeapFrame | bytes]],
    rate_hz: float | None = None,
    loop: bool = False,
) -> Iterator[tuple[float, bytes]]:
    """(due time in s from the start, encoded frame) of a stream, for every sender.

    Paced by the frames' own timestamps, or at ``rate_hz`` (also for pre-encoded payloads,
    which carry no time: 60 Hz when no rate is given). ``loop`` plays the stream again at the
    end, one frame interval after its last frame: frames as passes that go on from the last
    in ids and timestamps (:func:`looped`; the first pass is read as it comes, and kept),
    pre-encoded payloads by calling ``frames`` again.
    """
    from sparsectl.plugins.inputs.leap.recordings import loop_pass

    kept: list[LeapFrame | bytes] = []
    yield from _paced(frames(), rate_hz, 0.0, kept)
    if not loop or not kept:
        return
    recorded = _recorded(kept)  # frames go on from pass to pass; payloads come again
    period = pass_period(kept, rate_hz)
    k = 1
    while True:
        items = list(frames()) if recorded is None else loop_pass(recorded, k)
        if not items:
            return
        yield from _paced(items, rate_hz, k * period, [])
        k += 1


def pass_period(items: Sequence[LeapFrame | bytes], rate_hz: float | None) -> float:
    """How long a pass of a looped stream lasts (s): by the frames' timestamps (``loop_period``)
    or at ``rate_hz`` (pre-encoded payloads: 60 Hz without one)."""
    from sparsectl.plugins.inputs.leap.recordings import loop_period

    recorded = _recorded(items)
    if rate_hz is None and recorded is not None:
        return loop_period(recorded)
    return len(items) / (rate_hz or 60.0)


def looped(items: Sequence[LeapFrame | bytes], k: int) -> list[LeapFrame | bytes]:
    """Pass ``k`` of a looped stream: frames going on in ids and timestamps (``loop_pass``);
    pre-encoded payloads, which carry neither, as they are."""
    from sparsectl.plugins.inputs.leap.recordings import loop_pass

    recorded = _recorded(items)
    return list(items) if recorded is None else [*loop_pass(recorded, k)]


def _recorded(items: Sequence[LeapFrame | bytes]) -> list[LeapFrame] | None:
    """The items as frames, or None when any is a pre-encoded payload."""
    frames = [f for f in items if isinstance(f, LeapFrame)]
    return frames if len(frames) == len(items) else None


def _paced(
    items: Iterable[LeapFrame | bytes], rate_hz: float | None, offset: float, kept: list[Any]
) -> Iterator[tuple[float, bytes]]:
    """One pass of :func:`schedule`, from ``offset`` s; every item is appended to ``kept``."""
    t0: float | None = None
    for i, item in enumerate(items):
        kept.append(item)
        due = i / (rate_hz or 60.0)
        if isinstance(item, LeapFrame):
            t0 = item.timestamp if t0 is None else t0
            if rate_hz is None:
                due = item.timestamp - t0
            yield offset + due, encode_frame(item)
        else:
            yield offset + due, item


class LeapSender:
    """Sends frames to a loopback port, paced by their timestamps or a fixed rate.

    Parameters
    ----------
    frames : a callable returning a fresh iterator of frames (called again for ``loop``).
    port, host : destination.
    rate_hz : fixed send rate; None paces by the frames' own timestamps.
    loop : start again at the end.
    """

    def __init__(
        self,
        frames: Callable[[], Iterable[LeapFrame | bytes]],
        port: int,
        host: str = LOOPBACK,
        rate_hz: float | None = None,
        loop: bool = False,
    ) -> None:
        self.frames, self.port, self.host = frames, int(port), host
        self.rate_hz, self.loop = rate_hz, loop
        self.sent = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def run(self) -> int:
        """Send everything in the calling thread (until done or :meth:`stop`); frames sent."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            start = time.perf_counter()
            for due, data in schedule(self.frames, self.rate_hz, self.loop):
                delay = start + due - time.perf_counter()
                if delay > 0 and self._stop.wait(delay):
                    break
                if self._stop.is_set():
                    break
                sock.sendto(data, (self.host, self.port))
                self.sent += 1
        except BaseException as exc:  # reported by stop(); a sender must not kill the run
            self.error = exc
        finally:
            sock.close()
        return self.sent

    @property
    def finished(self) -> bool:
        """True once a started sender thread has sent everything (or was stopped)."""
        return self._thread is not None and not self._thread.is_alive()

    def request_stop(self) -> None:
        """Ask :meth:`run` to return (thread-safe; used by timers and signal handlers)."""
        self._stop.set()

    def start(self) -> LeapSender:
        self._thread = threading.Thread(target=self.run, name="leap-sender", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
