"""``udp-cursor``: 2D control points from an external decoder (a BCI) as JSON datagrams.

The gateway the seeds anticipate for neural decoding: any program sends one JSON object per UDP
datagram to a loopback port, ``{"x": 0.1, "y": -0.2}`` or ``{"z": [0.1, -0.2]}``, optionally
with ``"click": true`` and ``"reset": true`` (start the current trial over, as the mouse
window's r key). Coordinates are in control-space units (those of the embedding). Each
poll drains the socket without blocking; a malformed datagram (not UTF-8 JSON, not an object,
no finite x/y, too large) is counted by reason and dropped, never raised. Only loopback
addresses are accepted: the decoder runs on the same machine.

``port: 0`` picks a free port; the bound port is in ``metrics()['port']`` and ``.port``.
"""

from __future__ import annotations

import ipaddress
import json
import math
import socket
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator

from sparsectl.plugin import PluginConfig
from sparsectl.plugins.inputs.cursor.base import CursorDevice
from sparsectl.types import Event

__all__ = ["UdpCursor", "parse_datagram"]

MAX_DATAGRAM = 4096


def parse_datagram(data: bytes) -> tuple[tuple[float, float], bool, bool] | str:
    """A datagram's point, click and reset flags, or the reason it is malformed."""
    if len(data) > MAX_DATAGRAM:
        return "too large"
    try:
        msg = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return "not json"
    if not isinstance(msg, dict):
        return "not an object"
    if "z" in msg:
        z = msg["z"]
        if not (isinstance(z, (list, tuple)) and len(z) == 2):
            return "bad z"
        x, y = z
    elif "x" in msg and "y" in msg:
        x, y = msg["x"], msg["y"]
    else:
        return "no x/y"
    if isinstance(x, bool) or isinstance(y, bool):
        return "not a number"
    if not (isinstance(x, (int, float)) and isinstance(y, (int, float))):
        return "not a number"
    if not (math.isfinite(x) and math.isfinite(y)):
        return "not finite"
    click = msg.get("click", False)
    if not isinstance(click, bool):
        return "bad click"
    reset = msg.get("reset", False)
    if not isinstance(reset, bool):
        return "bad reset"
    return (float(x), float(y)), click, reset


class UdpCursor(CursorDevice["UdpCursor.Config"]):
    """Cursor events from JSON datagrams on a loopback UDP port."""

    class Config(PluginConfig):
        type: Literal["udp-cursor"] = "udp-cursor"
        host: str = Field("127.0.0.1", description="Loopback address to listen on.")
        port: int = Field(0, ge=0, le=65535, description="UDP port; 0 picks a free one.")
        max_per_poll: int = Field(
            1000, ge=1, le=100000, description="Most datagrams read in one poll (the rest wait)."
        )
        idle_timeout_s: float | None = Field(
            None,
            gt=0,
            description="Report done() after this long (simulated time) without a valid datagram "
            "once one has arrived; null: never.",
        )

        @field_validator("host")
        @classmethod
        def _loopback(cls, value: str) -> str:
            try:
                ok = ipaddress.ip_address(value).is_loopback
            except ValueError:
                ok = value == "localhost"
            if not ok:
                raise ValueError(f"host must be a loopback address (127.0.0.1, ::1), got {value!r}")
            return value

    def open(self) -> UdpCursor:
        super().open()
        cfg = self.config
        family = socket.AF_INET6 if ":" in cfg.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.bind((cfg.host, cfg.port))
        except OSError as exc:
            sock.close()
            from sparsectl.errors import UserError

            raise UserError(f"udp-cursor: cannot listen on {cfg.host}:{cfg.port}: {exc}") from exc
        sock.setblocking(False)
        self._sock: socket.socket | None = sock
        self.port = int(sock.getsockname()[1])
        self.received = 0
        self.malformed: dict[str, int] = {}
        self._last_valid: float | None = None
        self._t = 0.0
        return self

    def poll(self, t: float) -> Sequence[Event]:
        sock = self.__dict__.get("_sock")
        self._t = t
        if sock is None:
            return []
        out: list[Event] = []
        for _ in range(self.config.max_per_poll):
            try:
                data = sock.recv(MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            parsed = parse_datagram(data)
            if isinstance(parsed, str):
                self.malformed[parsed] = self.malformed.get(parsed, 0) + 1
                continue
            (x, y), click, reset = parsed
            self.received += 1
            self._last_valid = t
            out.append(self._emit(t, np.array([x, y]), click, reset))
        return out

    def done(self) -> bool:
        timeout = self.config.idle_timeout_s
        last = self.__dict__.get("_last_valid")
        return timeout is not None and last is not None and self._t - last > timeout

    def close(self) -> None:
        sock = self.__dict__.pop("_sock", None)
        if sock is not None:
            sock.close()

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        if "received" in self.__dict__:
            out.update(
                port=self.port,
                received=self.received,
                malformed=sum(self.malformed.values()),
                malformed_by_reason=dict(self.malformed),
            )
        return out
