"""`sparsectl data` run through argparse, the PNG writer, and the Rerun logging."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from sparsectl.errors import UserError
from sparsectl.plugins.datasets import command, readers
from sparsectl.plugins.datasets.synthetic import SyntheticHand


def _run(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="sparsectl")
    command.register(parser.add_subparsers())
    args = parser.parse_args(["data", *argv])
    return int(args.func(args))


def test_summary_of_the_real_recording_as_json(shared_data: Path, capsys) -> None:
    path = shared_data / "hand_mocap_pillow_grasp" / "recording.tsv"
    assert _run(str(path), "--json") == 0
    s = json.loads(capsys.readouterr().out)
    assert s["frames"] == 6000 and s["rate_hz"] == 100.0
    assert s["duration_s"] == pytest.approx(59.99)
    assert len(s["markers"]) == 21
    assert s["missing_fraction"]["thumb_tip"] == pytest.approx(493 / 6000, abs=1e-6)
    assert s["missing_fraction"]["hand_top"] == 0.0
    assert s["longest_gap_frames"]["thumb_tip"] == 57
    assert s["longest_gap_s"]["thumb_tip"] == pytest.approx(0.57)


def test_text_summary_and_plot(tmp_path: Path, capsys) -> None:
    data = SyntheticHand(
        {"preset": "jenkins2008", "motions": ["idle", "power"]}, rng=np.random.default_rng(0)
    ).markers()
    src = tmp_path / "s.c3d"
    readers.write_c3d(data, src)
    out = tmp_path / "plot.png"
    assert _run(str(src), "--plot", str(out)) == 0
    text = capsys.readouterr().out
    assert f"frames    {data.n_frames}" in text and "rate      100 Hz" in text
    assert "thumb_tip" in text and "labels    idle" in text
    import matplotlib.image

    img = (matplotlib.image.imread(str(out))[:, :, :3] * 255).round().astype(np.uint8)
    assert img.shape == (900, 1200, 3)
    # trajectories drawn (coloured pixels) and dropout shown in red where markers were missing
    red = (img[:, :, 0] == 230) & (img[:, :, 1] == 0) & (img[:, :, 2] == 0)
    assert (~data.valid).any() and red.sum() > 50
    # the label band shows both motions in their legend colours
    from sparsectl.plugins.datasets.plot import LABEL_PALETTE, render

    for colour in LABEL_PALETTE[:2]:
        assert (img == colour).all(axis=2).sum() > 100
    clean = SyntheticHand({"motions": ["idle"], "dropout_rate_hz": 0.0}).markers()
    img2 = render(clean)
    assert img2.shape == (900, 1200, 3)
    assert not ((img2[:, :, 0] == 230) & (img2[:, :, 1] == 0) & (img2[:, :, 2] == 0)).any()
    assert (img != 255).any(axis=2).mean() > 0.1


def test_dataset_yaml_and_run_config(tmp_path: Path, capsys) -> None:
    ds = tmp_path / "ds.yaml"
    ds.write_text(
        "type: synthetic-hand\npreset: rss2007\nfeature: central-moments\nmoment_order: 4\n"
    )
    assert _run(str(ds), "--json") == 0
    s = json.loads(capsys.readouterr().out)
    assert s["dataset"] == "synthetic-hand"
    assert s["sequence"]["dims"] == 64 and s["sequence"]["feature"] == "central-moments"
    assert s["max_missing_at_once"] == 1
    run_cfg = tmp_path / "run.yaml"
    run_cfg.write_text("name: t\nseed: 3\ndataset: {type: synthetic-hand}\n")
    assert _run(str(run_cfg), "--json") == 0
    s2 = json.loads(capsys.readouterr().out)
    assert s2["sequence"]["dims"] == 12 and s2["frames"] == s["frames"]


def test_bad_inputs_are_one_line_user_errors(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="no such file"):
        _run(str(tmp_path / "none.c3d"))
    bad = tmp_path / "bad.yaml"
    bad.write_text("type: synthetic-hand\nnoise_mm: -3\n")
    with pytest.raises(UserError) as exc:
        _run(str(bad))
    assert "noise_mm" in str(exc.value) and "\n" not in str(exc.value)
    other = tmp_path / "x.yaml"
    other.write_text("type: no-such-dataset\n")
    with pytest.raises(UserError, match="no-such-dataset"):
        _run(str(other))
    unknown = tmp_path / "x.mp4"
    unknown.write_bytes(b"1234")
    with pytest.raises(UserError, match="unknown motion-capture format"):
        _run(str(unknown))


@pytest.mark.parametrize(
    "name",
    [
        "datasets_pillow.yaml",
        "datasets_synthetic_rss2007.yaml",
        "datasets_synthetic_jenkins2008.yaml",
    ],
)
def test_shipped_configs_summarise(name: str, request, monkeypatch, capsys) -> None:
    if name == "datasets_pillow.yaml":
        request.getfixturevalue("shared_data")  # skips without the real recordings
    repo = Path(__file__).resolve().parents[2]
    monkeypatch.chdir(repo)  # the pillow config's path is relative to the project root
    assert _run(str(repo / "configs" / name), "--json") == 0
    s = json.loads(capsys.readouterr().out)
    assert s["sequence"]["frames"] > 400
    if name == "datasets_pillow.yaml":
        assert s["frames"] == 6000 and s["sequence"]["dims"] == 12
        # max_gap 20 bridges the 16-19 frame thumb gaps: more frames valid than with the mask
        assert s["sequence"]["valid_fraction"] > 1 - (493 + 42 + 78) / 6000


def test_markers_go_to_rerun_on_their_own_timeline(tmp_path: Path) -> None:
    import rerun as rr
    from rerun.chunk import RrdReader

    from sparsectl.recording import Recorder

    path = tmp_path / "data.rrd"
    stream = rr.RecordingStream("sparsectl-datasets-test")
    stream.save(str(path))
    ds = SyntheticHand({"motions": ["idle", "power"]}, recorder=Recorder(stream, "/dataset"))
    data = ds.markers()
    ds.load()
    stream.disconnect()
    chunks = {c.entity_path: c for c in RrdReader(str(path)).stream().to_chunks()}
    markers = chunks["/dataset/markers"]
    assert markers.num_rows == data.n_frames
    batch = markers.to_record_batch()
    assert "mocap_time" in batch.schema.names
    # each frame holds exactly the markers that were seen
    counts = [len(v) for v in batch.column("Points3D:positions").to_pylist()]
    assert counts == data.valid.sum(axis=1).tolist()
    assert "/dataset/log" in chunks  # the one-line summary
