"""Recordings in every layout people have them, read the same way by every reader."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from sparsectl.plugins.inputs.leap.frame import MalformedFrame, frame_to_json, parse_frame
from sparsectl.plugins.inputs.leap.plugin import LeapInput
from sparsectl.plugins.inputs.leap.recordings import load_recording, read_recording
from sparsectl.plugins.inputs.leap.synth import SynthConfig, SyntheticLeap


def _frames(n: int = 40) -> list[dict]:
    gen = SyntheticLeap(
        SynthConfig(n_segments=2, drop_prob=0.0, no_hand_prob=0.0), np.random.default_rng(3)
    )
    return [frame_to_json(s.frame) for s in gen.samples() if s.frame is not None][:n]


def _layouts(frames: list[dict]) -> dict[str, bytes]:
    lines = "".join(json.dumps(f) + "\n" for f in frames).encode()
    return {
        "array.json": json.dumps(frames).encode(),
        "frames_key.json": json.dumps({"metadata": {"v": 1}, "frames": frames}).encode(),
        "data_key.json": json.dumps({"data": frames, "label": "x"}).encode(),
        "any_key.json": json.dumps({"recorded": frames, "device": "leap"}).encode(),
        "lines.jsonl": lines,
        "bom.jsonl": b"\xef\xbb\xbf" + lines,
        "capture.jsonl": (
            json.dumps({"serviceVersion": "2.3.1", "version": 6})
            + "\n"
            + json.dumps({"event": {"type": "deviceEvent"}})
            + "\n"
        ).encode()
        + lines,
        "array.json.gz": gzip.compress(json.dumps(frames).encode(), mtime=0),
        "lines.jsonl.gz": gzip.compress(lines, mtime=0),
        "no_suffix": gzip.compress(lines, mtime=0),  # found from the magic bytes
    }


def test_every_layout_gives_the_same_frames(tmp_path: Path) -> None:
    frames = _frames()
    ids = [f["id"] for f in frames]
    last = parse_frame(frames[-1])
    for name, data in _layouts(frames).items():
        path = tmp_path / name
        path.write_bytes(data)
        got = read_recording(path)
        assert [f.id for f in got] == ids, name
        np.testing.assert_array_equal(got[-1].hands[0].joints, last.hands[0].joints)
    single = tmp_path / "one.json"
    single.write_text(json.dumps(frames[0]))
    assert [f.id for f in read_recording(single)] == ids[:1]


def test_labels_from_frames_or_the_document(tmp_path: Path) -> None:
    frames = _frames(6)
    for k, f in enumerate(frames):
        if k % 2:
            f["label"] = "pinch"
    path = tmp_path / "labelled.json"
    path.write_text(json.dumps({"label": "index", "frames": frames}))
    rec = load_recording(path, label_field="label")
    assert rec.labels == ["index", "pinch"] * 3
    assert rec.meta == {"label": "index"}


@pytest.mark.parametrize(
    ("content", "reason", "where"),
    [
        (b"[1, 2]", "not_object", ":[][0]: not_object"),
        (b'{"frames": [{"id": 1}]}', "missing", ":frames[0]: missing"),
        (b'{"something": 3}', "missing", "without frames"),
        (
            b'{"id": 1, "timestamp": 5, "hands": []}\n{"id": 2, "timestamp": NaN, "hands": []}\n',
            "not_finite",
            ":2",
        ),
        (b'{"id": 1, "timestamp": 5, "hands": []}\n{"id": 2,\n', "bad_json", ":2: bad_json"),
        (b'[{"id": 1, "timestamp": 5, "hands": []},', "bad_json", ":1:"),
        (b"\xff\xfe\x00", "not_utf8", ""),
        (b"\x1f\x8b\x08\x00garbage", "bad_gzip", ""),
    ],
)
def test_bad_recordings_name_the_file_and_the_entry(
    tmp_path: Path, content: bytes, reason: str, where: str
) -> None:
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(MalformedFrame) as info:
        read_recording(path)
    assert info.value.reason == reason
    assert str(path) in str(info.value) and where in str(info.value)


def test_lmr_gzipped_and_bad_lmr(tmp_path: Path) -> None:
    line = "1000.0 #2 1;200;3 0;0;0 0;-1;0 0;0;-1 f1 10;220;-60 0;0;0 0;0;-1 60.0 18.0\n"
    plain = tmp_path / "r01000.lmr"
    plain.write_text(line * 3)
    packed = tmp_path / "r01000.lmr.gz"
    packed.write_bytes(gzip.compress(plain.read_bytes(), mtime=0))
    a, b = read_recording(plain), read_recording(packed)
    assert len(a) == len(b) == 3 and a[0].hands[0].present.sum() == 1
    (tmp_path / "bad.lmr").write_text(line + "1000.0 #2 1;2 x\n")
    with pytest.raises(MalformedFrame, match=r"bad\.lmr:2"):
        read_recording(tmp_path / "bad.lmr")


def test_replay_and_send_file_read_documents(tmp_path: Path) -> None:
    frames = _frames()
    path = tmp_path / "doc.json.gz"
    path.write_bytes(gzip.compress(json.dumps({"frames": frames}).encode(), mtime=0))
    for cfg in ({"source": "replay"}, {"source": "udp", "send": "file"}):
        with LeapInput({**cfg, "file": str(path)}, rng=np.random.default_rng(0)) as leap:
            t = 0.0
            while not leap.done() and t < 10:
                leap.poll(t)
                t += 1 / 60
            m = leap.metrics()
        assert m["frames"] == len(frames) and m["malformed"] == 0, cfg


def test_a_bad_file_is_a_user_error_naming_it(tmp_path: Path) -> None:
    from sparsectl.errors import UserError

    path = tmp_path / "bad.json"
    path.write_text('{"frames": [{"id": 1, "timestamp": 0, "hands": "x"}]}')
    with pytest.raises(
        UserError, match=r"input\.file: not a Leap recording: .*bad\.json:frames\[0\]: wrong_type"
    ):
        LeapInput({"source": "replay", "file": str(path)}).open()


def test_leap_send_reads_a_document_and_fails_cleanly(tmp_path: Path, capsys) -> None:
    from sparsectl.cli import main
    from sparsectl.plugins.inputs.leap.udp import UdpReceiver

    frames = _frames(30)
    doc = tmp_path / "rec.json"
    doc.write_text(json.dumps(frames))  # one document larger than any datagram
    rx = UdpReceiver().open()
    try:
        assert main(["leap-send", str(doc), "--port", str(rx.port), "--rate", "600"]) == 0
        got = []
        while rx.wait(0.5):
            got += rx.drain()
    finally:
        rx.close()
    assert [json.loads(d)["id"] for d in got] == [f["id"] for f in frames]
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"id": 1, "timestamp": 0, "hands": []}\n{"id": 2}\n')
    capsys.readouterr()
    assert main(["leap-send", str(bad), "--port", "5005"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("bad.jsonl:2: missing: frame.timestamp")
    # an empty file (a recording that got no frame) is a recording of no frames, not bad JSON
    empty = tmp_path / "empty.jsonl"
    for text in ("", "\n \n"):
        empty.write_text(text)
        assert read_recording(empty) == []
        assert main(["leap-send", str(empty), "--port", "5005"]) == 2
        assert capsys.readouterr().err.strip().endswith("empty.jsonl: no frames in the recording")
