"""The Leap service's v6 WebSocket: handshake, frames checked like UDP, reconnects, leap-serve.

Every server here is local (127.0.0.1, a free port) and closed by the test.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sparsectl import GestureEvent
from sparsectl.plugins.inputs.leap.frame import LeapFrame
from sparsectl.plugins.inputs.leap.plugin import LeapInput
from sparsectl.plugins.inputs.leap.synth import Segment, SynthConfig, SyntheticLeap
from sparsectl.plugins.inputs.leap.udp import encode_frame
from sparsectl.plugins.inputs.leap.ws import LeapServer, WebSocketReceiver

from .test_leap_input import FAST

pytest.importorskip("websockets")


def _frames(gesture: str = "G4", seconds: float = 1.0, rate: float = 60.0) -> list[LeapFrame]:
    cfg = SynthConfig(
        rate_hz=rate, drop_prob=0.0, script=[Segment(gesture=gesture, duration_s=seconds)]
    )
    return [s.frame for s in SyntheticLeap(cfg, np.random.default_rng(1)).samples() if s.frame]


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


def _poll_until(leap: LeapInput, cond: Callable[[], bool], timeout: float = 10.0) -> list:
    events: list = []
    start = time.perf_counter()
    while not cond() and time.perf_counter() - start < timeout:
        events += leap.poll(time.perf_counter() - start)
        time.sleep(0.005)
    return events


@contextmanager
def raw_server(handler: Callable[[Any], None], port: int = 0) -> Iterator[int]:
    """A bare websockets server running ``handler`` per connection; yields its port."""
    from websockets.sync.server import serve

    server = serve(handler, "127.0.0.1", port)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield int(server.socket.getsockname()[1])
    finally:
        server.shutdown()
        thread.join(5)


def test_handshake_and_frames_through_the_input(capsys: pytest.CaptureFixture[str]) -> None:
    frames = _frames("G4", 1.0)
    with LeapServer(lambda: frames, port=0) as server:
        cfg = {"source": "websocket", "url": server.url, **FAST}
        with LeapInput(cfg, rng=np.random.default_rng(0)) as leap:
            assert f"leap: listening on {server.url}" in capsys.readouterr().err
            events = _poll_until(leap, server.finished)
            time.sleep(0.1)
            # the frames still in flight when the server finished sending, then none: the
            # next poll is past timeout_s after the last frame
            events += leap.poll(50.0)
            events += leap.poll(100.0)
            m = leap.metrics()
    # the client's v6 hello, in order, before any frame (the server closes a stream that has
    # ended, and the client tries again: a second connection may have started)
    hello = [{"enableGestures": False}, {"background": True}, {"focused": True}]
    assert server.client_messages[:3] == hello and m["websocket"]["connections"] >= 1
    assert m["websocket"]["service_version"] == "sparsectl-leap-serve"
    # the version message is not a frame and not malformed; every frame sent was used (the
    # client joins the stream's clock when it has connected, as with a device)
    assert m["frames"] == server.counts["sent"] > len(frames) // 2
    assert m["malformed"] == 0
    gestures = [e.gesture for e in events if isinstance(e, GestureEvent)]
    assert gestures.count("G4") > len(gestures) // 2  # the shipped model knows the open hand
    assert gestures[-1] == "G21"  # the stream ended: after timeout_s, no hand (hold)


def test_malformed_messages_are_counted_and_dropped() -> None:
    good = encode_frame(_frames("G2", 0.2)[0]).decode()
    bad = [
        "not json",
        '{"id": 1}',
        '{"id": 1, "timestamp": 5, "hands": [{"id": 1, "palmPosition": [NaN, 0, 0]}]}',
        '{"id": 1, "timestamp": 5, "hands": "x"}',
        "[" * 5000,
        json.dumps({"id": 1, "timestamp": 5, "hands": [], "pad": "x" * 40000}),  # oversized
        b"\xff\xfe binary, not UTF-8",
    ]
    events = [json.dumps({"event": {"type": "deviceEvent", "state": {"streaming": True}}})]

    def handler(conn: Any) -> None:
        conn.send(json.dumps({"serviceVersion": "2.3.1+33747", "version": 6}))
        for _ in range(3):
            conn.recv()  # the client's hello
        for msg in [*bad, *events, good]:
            conn.send(msg)
        conn.recv()  # until the client leaves

    with raw_server(handler) as port:
        cfg = {"source": "websocket", "url": f"ws://127.0.0.1:{port}/v6.json"}
        with LeapInput(cfg, rng=np.random.default_rng(0)) as leap:
            _poll_until(leap, lambda: leap.counts["frames"] >= 1)
            m = leap.metrics()
    assert m["malformed"] == len(bad)
    assert m["malformed_by_reason"] == {
        "bad_json": 2,
        "missing": 1,
        "not_finite": 1,
        "wrong_type": 1,
        "oversized": 1,
        "not_utf8": 1,
    }
    assert m["protocol_messages"] == 1 and m["frames"] == 1


def test_reconnects_with_back_off_when_the_service_restarts() -> None:
    port = _free_port()
    frames = _frames("G1", 0.5)
    rx = WebSocketReceiver(f"ws://127.0.0.1:{port}/v6.json", backoff_s=(0.05, 0.4)).open()
    try:
        time.sleep(1.0)  # nothing listens: attempts back off 0.05, 0.1, 0.2, 0.4, 0.4, ...
        assert not rx.connected and rx.counts["connection_errors"] >= 3
        waits = list(rx.waits)
        assert waits[:4] == [0.05, 0.1, 0.2, 0.4] and max(waits) == 0.4
        with LeapServer(lambda: frames, port=port) as server:
            assert rx.wait_connected(3.0)
            n_waits = len(rx.waits)
            time.sleep(0.3)
            first = len(rx.drain())
        assert first > 0
        deadline = time.perf_counter() + 3
        while rx.connected and time.perf_counter() < deadline:
            time.sleep(0.02)
        assert not rx.connected and rx.counts["disconnects"] == 1
        with LeapServer(lambda: frames, port=port, loop=True):  # the service is back
            assert rx.wait_connected(3.0)
            # after a good handshake the back-off starts again from the shortest wait
            assert rx.waits[n_waits] == 0.05
            time.sleep(0.3)
            assert len(rx.drain()) > 0
        assert rx.counts["connections"] == 2 and server.counts["connections"] == 1
    finally:
        rx.close()


def test_a_server_that_does_not_speak_v6_is_refused() -> None:
    def old(conn: Any) -> None:
        conn.send(json.dumps({"version": 2}))
        conn.recv()

    def rude(conn: Any) -> None:
        conn.send("hello")
        conn.recv()

    for handler, reason in ((old, "protocol version 2"), (rude, "not a version")):
        with raw_server(handler) as port:
            rx = WebSocketReceiver(f"ws://127.0.0.1:{port}/v6.json", (0.05, 0.1)).open()
            try:
                deadline = time.perf_counter() + 3
                while rx.counts["bad_handshake"] < 2 and time.perf_counter() < deadline:
                    time.sleep(0.02)
                assert rx.counts["bad_handshake"] >= 2 and rx.counts["connections"] == 0
                assert reason in rx.last_error
            finally:
                rx.close()


def test_an_unfocused_client_without_background_gets_no_frames() -> None:
    from websockets.sync.client import connect

    frames = _frames("G4", 2.0)
    with LeapServer(lambda: frames, port=0) as server:
        with connect(server.url) as conn:
            assert json.loads(conn.recv(timeout=2))["version"] == 6
            assert "hands" in json.loads(conn.recv(timeout=2))  # focused by default
            conn.send(json.dumps({"focused": False}))
            time.sleep(0.3)
            while True:  # what was in flight before the server read the message
                try:
                    conn.recv(timeout=0.05)
                except TimeoutError:
                    break
            with pytest.raises(TimeoutError):
                conn.recv(timeout=0.3)
            assert server.counts["withheld"] > 0
            conn.send(json.dumps({"background": True}))
            assert "hands" in json.loads(conn.recv(timeout=2))


def test_websocket_url_is_checked() -> None:
    with pytest.raises(ValueError, match="ws://"):
        LeapInput.Config(source="websocket", url="http://127.0.0.1:6437")
    with pytest.raises(ValueError, match="reconnect_s"):
        LeapInput.Config(source="websocket", reconnect_s=(2.0, 1.0))


def test_leap_serve_command(tmp_path: Path) -> None:
    from sparsectl.cli import main

    frames = _frames("G3", 0.5)
    a, b = tmp_path / "a.jsonl", tmp_path / "b.json"
    a.write_text("".join(encode_frame(f).decode() + "\n" for f in frames))
    b.write_text(json.dumps({"frames": [json.loads(encode_frame(f)) for f in frames]}))
    port = _free_port()
    done: dict[str, int] = {}
    th = threading.Thread(
        target=lambda: done.update(
            rc=main(["leap-serve", str(a), str(b), "--port", str(port), "--duration", "5"])
        )
    )
    th.start()
    try:
        rx = WebSocketReceiver(f"ws://127.0.0.1:{port}/v6.json", (0.05, 0.2)).open()
        assert rx.wait_connected(5.0)
        got: list = []
        deadline = time.perf_counter() + 5
        while rx.connected and time.perf_counter() < deadline:
            got += rx.drain()
            time.sleep(0.05)
        got += rx.drain()
        rx.close()
    finally:
        th.join(10)
    assert done == {"rc": 0}
    ids = [json.loads(m)["id"] for m in got]
    # the two files one after the other, renumbered, timestamps increasing
    assert ids == sorted(ids) and ids[-1] == 2 * len(frames) - 1
    assert main(["leap-serve", str(tmp_path / "missing.jsonl")]) == 2


def test_a_looping_server_goes_on_in_ids_and_timestamps() -> None:
    """leap-serve --loop: a client that stays through several passes of a short recording
    sees every pass, its ids and timestamps going on from the last, as from a device (and the
    input, which drops frames that go back in time, takes them all)."""
    frames = _frames("G4", 0.2)
    with LeapServer(lambda: frames, port=0, loop=True) as server:
        cfg = {"source": "websocket", "url": server.url, **FAST}
        with LeapInput(cfg, rng=np.random.default_rng(0)) as leap:
            _poll_until(leap, lambda: leap.metrics()["frames"] >= 3 * len(frames))
            m = leap.metrics()
        rx = WebSocketReceiver(server.url).open()
        try:
            assert rx.wait_connected(5.0)
            got: list = []
            deadline = time.perf_counter() + 10
            while len(got) < 3 * len(frames) and time.perf_counter() < deadline:
                rx.wait(0.1)
                got += [json.loads(msg) for msg in rx.drain()]
        finally:
            rx.close()
    assert m["frames"] >= 3 * len(frames) and m["stale_frames"] == 0, m
    ids = [g["id"] for g in got]
    stamps = [g["timestamp"] for g in got]
    assert len(ids) >= 3 * len(frames) and ids == sorted(set(ids)) and stamps == sorted(stamps)
    assert ids[-1] - ids[0] == len(ids) - 1  # no id left out at a pass's end


def test_leap_record_from_the_service(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A Leap owner records their own hands from the service (here leap-serve's protocol, with
    a device event among the frames): every frame as the service sent it, in order, to a file
    that leap-train and replay read; without a service, one line and exit 2."""
    from sparsectl.cli import main
    from sparsectl.plugins.inputs.leap.recordings import read_recording

    frames = _frames("G2", 1.0)
    sent = [encode_frame(f).decode() for f in frames]
    device = json.dumps({"event": {"type": "deviceEvent", "state": {"streaming": True}}})

    def handler(conn: Any) -> None:
        conn.send(json.dumps({"serviceVersion": "5.7.2", "version": 6}))
        for _ in range(3):
            conn.recv()  # the client's hello
        for i, msg in enumerate(sent):
            conn.send(msg)
            if i == 10:
                conn.send(device)
        conn.recv()  # until the client leaves

    out = tmp_path / "mine.jsonl"
    with raw_server(handler) as port:
        url = f"ws://127.0.0.1:{port}/v6.json"
        args = ["leap-record", str(out), "--url", url, "--frames", str(len(frames))]
        assert main([*args, "--duration", "20"]) == 0
    printed = capsys.readouterr().out
    assert f"recording from {url}" in printed
    assert f"recorded {len(frames)} frames" in printed and "1 service messages" in printed
    back = read_recording(out)
    assert [f.id for f in back] == [f.id for f in frames]
    np.testing.assert_allclose(back[-1].hands[0].joints, frames[-1].hands[0].joints, atol=1e-6)
    # an existing recording is not replaced unless asked
    assert main(["leap-record", str(out), "--url", url, "--duration", "0.5"]) == 2
    assert "--overwrite" in capsys.readouterr().err and len(read_recording(out)) == len(frames)
    # nothing listens on the port any more: one line, exit 2, no empty file left behind
    none = tmp_path / "none.jsonl"
    assert main(["leap-record", str(none), "--url", url, "--duration", "0.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"no connection to {url}" in err[0], err
    assert not none.exists()


def test_a_guided_recording_session(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """leap-record FOLDER --shapes: each shape after a prompt, to FOLDER/<shape>.jsonl, which
    leap-eval reads person by person with the shipped model's class map; without names, that
    class map's 16 shapes."""
    from sparsectl.cli import main
    from sparsectl.plugins.inputs.leap.cli import _shipped_shapes
    from sparsectl.plugins.inputs.leap.recordings import read_recording

    me = tmp_path / "people" / "me"
    with LeapServer(lambda: _frames("G1", 0.5), port=0, loop=True) as server:
        args = ["leap-record", str(me), "--url", server.url, "--shapes", "index", "two"]
        assert main([*args, "--duration", "0.4", "--countdown", "0.1"]) == 0
    out = capsys.readouterr().out
    assert out.index("index: show it now") < out.index("two: show it now"), out
    for shape in ("index", "two"):
        assert len(read_recording(me / f"{shape}.jsonl")) > 5
    assert main(["leap-eval", str(tmp_path / "people"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["people"] == ["me"] and {"G1", "G3"} <= set(res["per_class"])
    shapes = _shipped_shapes()
    assert len(shapes) == 16 and shapes[:3] == ["index", "fist_moved", "two"]
    # no service: the session says so at once instead of going through its shapes
    args = ["leap-record", str(tmp_path / "none"), "--url", server.url, "--shapes"]
    assert main(args) == 2
    assert "no connection" in capsys.readouterr().err
    assert not (tmp_path / "none").exists() or not any((tmp_path / "none").iterdir())


def test_the_input_says_where_it_listens_when_it_opens(capsys: pytest.CaptureFixture[str]) -> None:
    with LeapInput({"source": "udp"}, rng=np.random.default_rng(0)) as leap:
        err = capsys.readouterr().err
        # bound at open, before any poll (tick): a datagram sent now is not lost
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.sendto(encode_frame(_frames("G4", 0.1)[0]), ("127.0.0.1", leap.port))
        tx.close()
        assert leap._rx.wait(2.0)
        leap.poll(0.0)
        assert leap.metrics()["frames"] == 1
    assert f"leap: listening on udp://127.0.0.1:{leap.port}" in err
    assert "external senders need loop.realtime: true" in err
