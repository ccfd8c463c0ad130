"""The sending side of the ``udp`` source: stream a recording as datagrams on loopback.

An amplifier bridge reads its device and calls :func:`send_block` per block; for development,
:func:`send_recording` replays a recorded or synthetic session at its own pace (real time by
default), which is what ``sparsectl emg send CONFIG --port N`` does for a config's source.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

import numpy as np

from sparsectl.plugins.inputs.semg.sources import EmgRecording, encode_packet


def send_block(
    sock: socket.socket, address: tuple[str, int], seq: int, t0: float, block: np.ndarray
) -> None:
    """Send one block ``(n_samples, n_channels)`` as datagram ``seq`` (first sample at t0 s)."""
    sock.sendto(encode_packet(seq, t0, block), address)


def send_recording(
    rec: EmgRecording,
    address: tuple[str, int],
    *,
    block: int = 20,
    realtime: bool = True,
    loop: bool = False,
    should_stop: Callable[[], bool] | None = None,
) -> int:
    """Replay ``rec`` to ``address`` in blocks of ``block`` samples; returns datagrams sent.

    With ``realtime`` each block leaves when its last sample would have been measured, so the
    receiver sees the stream an amplifier would produce; without it blocks go as fast as the
    socket takes them (the receiver may then drop some: UDP has no flow control).
    """
    if block < 1 or block > 65000 // (4 * max(rec.n_channels, 1)):
        raise ValueError(f"block must be 1..{65000 // (4 * rec.n_channels)} samples, got {block}")
    n = rec.data.shape[0]
    sent = 0
    seq = 0
    with socket.socket(
        socket.AF_INET6 if ":" in address[0] else socket.AF_INET, socket.SOCK_DGRAM
    ) as sock:
        start = time.monotonic()
        while True:
            for first in range(0, n, block):
                if should_stop is not None and should_stop():
                    return sent
                chunk = rec.data[first : first + block]
                t_first = (seq * block) / rec.fs
                if realtime:
                    ahead = start + t_first + len(chunk) / rec.fs - time.monotonic()
                    if ahead > 0:
                        time.sleep(ahead)
                send_block(sock, address, seq, t_first, chunk)
                seq += 1
                sent += 1
            if not loop:
                return sent
