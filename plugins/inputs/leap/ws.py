"""The Leap service's WebSocket protocol (v6): a reconnecting client and a local server.

The Leap service (and Ultraleap's Tracking WebSocket bridge since Gemini V5) serves
``ws://127.0.0.1:6437/v6.json``. On connecting, the server sends its version,
``{"serviceVersion": "...", "version": 6}``; the client may then send ``{"enableGestures":
false}``, ``{"background": true}`` (frames also while it is not the focused application) and
``{"focused": true|false}``; after that every message is one LeapJS frame (the schema of
:mod:`.frame`). The service also sends ``{"event": ...}`` messages (a device plugged in or
out), which are not frames.

:class:`WebSocketReceiver` runs the client in a thread: it connects, checks the version
message, says it is focused and wants frames in the background and without gestures, and
queues every other message for the input's poll, which parses and counts them exactly like UDP
datagrams. When the connection fails or drops (the service restarted) it reconnects after a
back-off that doubles from ``backoff_s[0]`` up to ``backoff_s[1]`` and starts again from the
shortest after a successful handshake.

:class:`LeapServer` speaks the same protocol from recorded or synthetic frames (``sparsectl
leap-serve``, and the tests), paced by the frames' timestamps like ``leap-send``. Like the
service, it stops streaming to a client that said ``{"focused": false}`` unless that client
asked for ``{"background": true}``. Both bind or connect to 127.0.0.1 by default; the library
is ``websockets`` (its threaded ``sync`` API: the input's poll is synchronous).
"""

from __future__ import annotations

import bisect
import json
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from typing import Any

from sparsectl.plugins.inputs.leap.frame import LeapFrame
from sparsectl.plugins.inputs.leap.udp import LOOPBACK, encode_frame, looped, pass_period, schedule

__all__ = [
    "LEAP_WS_URL",
    "PROTOCOL_VERSION",
    "LeapServer",
    "WebSocketReceiver",
    "client_hello",
]

LEAP_WS_URL = "ws://127.0.0.1:6437/v6.json"
"""The Leap service's endpoint for protocol v6."""

PROTOCOL_VERSION = 6
SERVICE_VERSION = "sparsectl-leap-serve"
MAX_MESSAGE_BYTES = 1 << 20
"""The library's own limit (a larger message closes the connection); the input's
``max_datagram_bytes`` below it counts and drops oversized frames like UDP ones."""


def client_hello(background: bool = True) -> list[dict[str, bool]]:
    """What the client says after the version message: no gestures, background, focus."""
    return [{"enableGestures": False}, {"background": background}, {"focused": True}]


class WebSocketReceiver:
    """A reconnecting v6 client; :meth:`drain` returns the messages received since.

    Parameters
    ----------
    url : the service's endpoint.
    backoff_s : (first, longest) wait between connection attempts (s).
    background : ask for frames while not focused (a robot controller rarely has focus).
    max_queue : messages kept when nobody drains (the oldest are dropped and counted).
    """

    def __init__(
        self,
        url: str = LEAP_WS_URL,
        backoff_s: tuple[float, float] = (0.1, 2.0),
        background: bool = True,
        max_queue: int = 10_000,
    ) -> None:
        self.url, self.backoff_s, self.background = url, backoff_s, background
        self.counts: Counter[str] = Counter()
        self.service_version: str | None = None
        self.last_error = ""
        self.waits: list[float] = []  # the back-off waits, in order (for the tests and metrics)
        self._queue: deque[bytes | str] = deque(maxlen=max_queue)
        self._ready = threading.Event()  # set when a message was queued since the last drain
        self._connected = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ws: Any = None
        self._lock = threading.Lock()

    def open(self) -> WebSocketReceiver:
        self._thread = threading.Thread(target=self._run, name="leap-websocket", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            conn = self._ws
        if conn is not None:
            conn.close()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def wait_connected(self, timeout: float) -> bool:
        """Block until a handshake succeeded (or ``timeout`` s passed)."""
        return self._connected.wait(timeout)

    def drain(self) -> list[bytes | str]:
        """Every message waiting now, oldest first, without blocking."""
        out: list[bytes | str] = []
        self._ready.clear()
        q = self._queue
        while q:
            out.append(q.popleft())
        return out

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s until a message is waiting."""
        if self._queue:
            return True
        self._ready.wait(max(0.0, timeout))
        return bool(self._queue)

    # ------------------------------------------------------------------ the thread

    def _run(self) -> None:
        from websockets.sync.client import connect

        delay = self.backoff_s[0]
        while not self._stop.is_set():
            try:
                with connect(
                    self.url, open_timeout=2.0, max_size=MAX_MESSAGE_BYTES, compression=None
                ) as conn:
                    with self._lock:
                        self._ws = conn
                    if self._stop.is_set():
                        return
                    self._handshake(conn)
                    delay = self.backoff_s[0]
                    self.counts["connections"] += 1
                    self._connected.set()
                    for msg in conn:
                        if len(self._queue) == self._queue.maxlen:
                            self.counts["queue_overflow"] += 1
                        self._queue.append(msg)
                        self._ready.set()
            except Exception as exc:  # any failure of the link: remember it, back off, retry
                self.last_error = f"{type(exc).__name__}: {exc}"[:200]
                self.counts["connection_errors"] += 1
            finally:
                with self._lock:
                    self._ws = None
                if self._connected.is_set():
                    self.counts["disconnects"] += 1
                self._connected.clear()
            self.waits.append(delay)
            if self._stop.wait(delay):
                return
            delay = min(delay * 2.0, self.backoff_s[1])

    def _handshake(self, conn: Any) -> None:
        """Read the version message, then say what we want."""
        first = conn.recv(timeout=2.0)
        try:
            hello = json.loads(first)
        except (ValueError, TypeError):
            hello = None
        if not isinstance(hello, dict) or type(hello.get("version")) is not int:
            self.counts["bad_handshake"] += 1
            raise ConnectionError(f"{self.url}: the first message is not a version: {first!r:.60}")
        if hello["version"] < PROTOCOL_VERSION:
            self.counts["bad_handshake"] += 1
            raise ConnectionError(
                f"{self.url}: protocol version {hello['version']}, need {PROTOCOL_VERSION}"
            )
        self.service_version = str(hello.get("serviceVersion", ""))
        for msg in client_hello(self.background):
            conn.send(json.dumps(msg))


class LeapServer:
    """A local v6 service streaming frames to every client (``sparsectl leap-serve``).

    Every client gets the same stream on one clock, as from a device: a client that connects
    late joins at the current frame. With ``loop`` the stream plays again, its ids and
    timestamps going on from the last pass; otherwise the server closes each connection (code
    1000) after the last frame.

    Parameters
    ----------
    frames : a callable returning an iterable of frames (or encoded messages), read once.
    port, host : where to listen (port 0 picks a free one: read :attr:`port`).
    rate_hz : fixed rate; None paces by the frames' timestamps.
    loop : start again at the end.
    """

    def __init__(
        self,
        frames: Callable[[], Iterable[LeapFrame | bytes]],
        port: int = 6437,
        host: str = LOOPBACK,
        rate_hz: float | None = None,
        loop: bool = False,
    ) -> None:
        self.host, self.requested_port, self.loop = host, int(port), loop
        # the first pass encoded once (every client gets the same messages, and joining late
        # is a bisection in the pass of the moment); the next ones as they are sent (_pass)
        self._items = list(frames())
        if not self._items:
            raise ValueError("leap-serve: no frames to serve")
        sched = list(schedule(lambda: self._items, rate_hz, loop=False))
        self._due = [due for due, _ in sched]
        self._data = [data.decode("utf-8") for _, data in sched]
        self._passes: dict[int, list[LeapFrame | bytes]] = {}
        self.period = pass_period(self._items, rate_hz)
        self.port = 0
        self.counts: Counter[str] = Counter()
        self.client_messages: list[Any] = []
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._start = 0.0
        self._lock = threading.Lock()

    def _pass(self, k: int) -> Callable[[int], str]:
        """Message ``i`` of pass ``k`` of a looped stream: its ids and timestamps go on from
        the last pass's, as a device's do (:func:`~.udp.looped`). Encoded as it is sent:
        encoding a long recording's pass at once would stall the stream at every pass."""
        if k == 0:
            return self._data.__getitem__
        with self._lock:
            if k not in self._passes:  # kept while clients are in it
                kept = {j: p for j, p in self._passes.items() if j >= k - 1}
                self._passes = {**kept, k: looped(self._items, k)}
            items = self._passes[k]

        def message(i: int) -> str:
            item = items[i]
            return (encode_frame(item) if isinstance(item, LeapFrame) else item).decode("utf-8")

        return message

    @property
    def n_frames(self) -> int:
        return len(self._data)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}/v6.json"

    def finished(self) -> bool:
        """True once a stream that does not loop has played to its end."""
        return not self.loop and time.perf_counter() - self._start > self.period

    def start(self) -> LeapServer:
        """Bind and serve in a thread (returns once bound)."""
        from websockets.sync.server import serve

        self._server = serve(
            self._handle, self.host, self.requested_port, compression=None, max_size=1 << 16
        )
        self.port = int(self._server.socket.getsockname()[1])
        self._start = time.perf_counter()
        self._thread = threading.Thread(
            target=self._server.serve_forever, name="leap-serve", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server = None
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def __enter__(self) -> LeapServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _handle(self, conn: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        self.counts["connections"] += 1
        focused: bool | None = None
        background = False
        elapsed = time.perf_counter() - self._start
        n_pass = int(elapsed // self.period) if self.loop else 0
        i = bisect.bisect_left(self._due, elapsed - n_pass * self.period)
        try:
            conn.send(json.dumps({"serviceVersion": SERVICE_VERSION, "version": PROTOCOL_VERSION}))
            message = self._pass(n_pass)
            while True:
                if i == len(self._data):
                    if not self.loop:
                        break
                    n_pass, i = n_pass + 1, 0
                    message = self._pass(n_pass)
                due = n_pass * self.period + self._due[i]
                while True:  # answer the client's messages until the frame is due
                    wait = self._start + due - time.perf_counter()
                    if wait <= 0:
                        break
                    try:
                        msg = json.loads(conn.recv(timeout=wait))
                    except TimeoutError:
                        break
                    except ValueError:
                        self.counts["bad_client_messages"] += 1
                        continue
                    with self._lock:
                        self.client_messages.append(msg)
                    if isinstance(msg, dict):
                        focused = msg.get("focused", focused)
                        background = bool(msg.get("background", background))
                i += 1
                if focused is False and not background:
                    self.counts["withheld"] += 1
                    continue
                conn.send(message(i - 1))
                self.counts["sent"] += 1
        except ConnectionClosed:
            return
        conn.close()
