"""Segments (trials, files), several files per dataset, `every`, the non-finite policy, the
feature default and base_dir: the loaders end to end on seeded synthetic glove trials."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sparsectl.errors import UserError
from sparsectl.plugins.datasets import command, readers
from sparsectl.plugins.datasets.loaders import CSVDataset, NPZDataset
from sparsectl.plugins.datasets.markers import MarkerData
from sparsectl.plugins.datasets.processing import SEGMENT_GAP_STEPS, MocapOptions, to_sequence
from sparsectl.plugins.datasets.synthetic import glove_trials
from sparsectl.types import PoseSequence

JOINTS = ["index_mcp_flex", "index_pip_flex", "thumb_cmc_abd"]


@pytest.fixture(scope="module")
def glove() -> MarkerData:
    """2 people x 2 objects x 2 trials of joint angles with held (duplicate) sensor rows."""
    return glove_trials(
        np.random.default_rng(5), people=2, objects=("power", "tap-index"), trials=2, rate_hz=25.0
    )


def _per_person(glove: MarkerData, folder: Path) -> list[Path]:
    """One CSV per person (person, object, trial, time restarting per trial, label, joints)."""
    paths = []
    info = glove.meta["segment_info"]
    for person in ("p1", "p2"):
        ids = [s for s, f in info.items() if f["person"] == person]
        part = glove.take(np.flatnonzero(np.isin(glove.segments, ids)))
        part = replace(part, meta={**part.meta, "segment_info": {s: info[s] for s in ids}})
        path = folder / f"{person}.csv"
        readers.write_joint_csv(part, path)
        paths.append(path)
    return paths


def _run_data(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="sparsectl")
    command.register(parser.add_subparsers())
    args = parser.parse_args(["data", *argv])
    return int(args.func(args))


def test_glove_trials_are_seeded_trials_with_duplicates(glove: MarkerData) -> None:
    again = glove_trials(
        np.random.default_rng(5), people=2, objects=("power", "tap-index"), trials=2, rate_hz=25.0
    )
    np.testing.assert_array_equal(
        glove.frame_arrays["joint_angles"], again.frame_arrays["joint_angles"]
    )
    bounds = glove.segment_bounds()
    assert len(bounds) == 8
    for a, b in bounds:  # every trial's clock starts at 0 and steps at the rate
        np.testing.assert_allclose(glove.times[a:b], np.arange(b - a) / 25.0)
    q = glove.frame_arrays["joint_angles"]
    held = (np.diff(q, axis=0) == 0).all(axis=1)
    assert 0.1 < held.mean() < 0.5  # repeat_p 0.2 plus still rests


def test_time_restarts_and_trial_columns_make_segments(glove: MarkerData, tmp_path: Path) -> None:
    path = _per_person(glove, tmp_path)[0]
    by_time = CSVDataset({"path": str(path), "time_column": "time", "joint_columns": JOINTS}).load()
    assert by_time.n_segments == 4  # p1: 2 objects x 2 trials, each restarting at 0 s
    assert by_time.meta["feature"] == "joint-angles"  # the default for joint-only data
    # times increase over the whole sequence; each segment keeps its own clock in meta
    assert np.all(np.diff(by_time.times) > 0)
    starts = np.flatnonzero(np.diff(by_time.segments)) + 1
    assert (np.diff(by_time.times)[starts - 1] >= SEGMENT_GAP_STEPS / 25.0 - 1e-9).all()
    assert (by_time.meta["segment_time"][starts] == 0).all()
    by_col = CSVDataset(
        {
            "path": str(path),
            "time_column": "time",
            "segment_column": ["person", "object", "trial"],
            "joint_columns": JOINTS,
            "label_column": "label",
        }
    ).load()
    np.testing.assert_array_equal(by_col.segments, by_time.segments)
    table = by_col.meta["segments"]
    assert [(r["object"], r["trial"]) for r in table] == [
        ("power", "1"),
        ("power", "2"),
        ("tap-index", "1"),
        ("tap-index", "2"),
    ]
    assert all(r["file"] == str(path) and r["person"] == "p1" for r in table)
    assert sum(r["frames"] for r in table) == len(by_col)
    with pytest.raises(UserError, match=r"p1\.csv: time does not increase at frame \d+ .*restart"):
        CSVDataset(
            {
                "path": str(path),
                "time_column": "time",
                "joint_columns": JOINTS,
                "time_restarts": "error",
            }
        ).load()


def test_equal_times_are_an_error_naming_the_frame(tmp_path: Path) -> None:
    p = tmp_path / "t.csv"
    p.write_text("time,a\n0.0,1\n0.1,2\n0.1,3\n")
    with pytest.raises(
        UserError, match=r"t\.csv: time does not increase at frame 2 \(0\.1 -> 0\.1 s\)$"
    ):
        readers.read_csv(p, time_column="time", joint_columns=["a"])


def test_several_files_glob_list_and_entries(glove: MarkerData, tmp_path: Path) -> None:
    p1, p2 = _per_person(glove, tmp_path)
    common = {"time_column": "time", "joint_columns": JOINTS, "label_column": "label"}
    by_glob = CSVDataset({"path": str(tmp_path / "p*.csv"), **common}).load()
    by_list = CSVDataset({"path": [str(p1), str(p2)], **common}).load()
    np.testing.assert_array_equal(by_glob.poses, by_list.poses)
    assert by_glob.n_segments == 8 and len(by_glob) == glove.n_frames
    np.testing.assert_array_equal(by_glob.poses, glove.frame_arrays["joint_angles"][:, [7, 8, 0]])
    ds = CSVDataset(
        {
            "files": [
                {"path": str(p1), "meta": {"person": "anna", "hand": "right"}},
                {"path": str(p2), "label": "unused", "meta": {"person": "ben"}},
            ],
            **common,
        }
    )
    seq = ds.load()
    people = {r["person"] for r in seq.meta["segments"]}
    assert people == {"anna", "ben"}
    assert ds.metrics()["files"] == 2 and ds.metrics()["segments"] == 8
    with pytest.raises(UserError, match=r"nothing\*\.csv: no file matches"):
        CSVDataset({"path": str(tmp_path / "nothing*.csv"), **common}).load()
    with pytest.raises(ValueError, match="either path"):
        CSVDataset.Config(path=str(p1), files=[{"path": str(p2)}], **common)


def test_files_must_agree_on_their_columns(glove: MarkerData, tmp_path: Path) -> None:
    p1, p2 = _per_person(glove, tmp_path)
    data = readers.read_csv(p2, time_column="time", joint_columns=JOINTS[:2])
    other = tmp_path / "other.npz"
    readers.write_npz(data, other)
    a = tmp_path / "a.npz"
    readers.write_npz(readers.read_csv(p1, time_column="time", joint_columns=JOINTS), a)
    with pytest.raises(UserError, match=r"other\.npz: its joints \(index_mcp_flex, index_pip_"):
        NPZDataset({"path": [str(a), str(other)], "feature": "joint-angles"}).load()


def test_every_n_keeps_every_nth_frame_of_each_segment(glove: MarkerData) -> None:
    opts = MocapOptions(type="csv", every=3)
    seq = to_sequence(glove, opts)
    assert seq.meta["rate_hz"] == pytest.approx(25.0 / 3)
    q = glove.frame_arrays["joint_angles"]
    want = np.concatenate([q[a:b:3] for a, b in glove.segment_bounds()])
    np.testing.assert_array_equal(seq.poses, want)
    assert seq.n_segments == 8


def test_nonfinite_policy_error_names_file_row_and_column(tmp_path: Path) -> None:
    p = tmp_path / "g.csv"
    p.write_text("time,a,b\n0.0,1,2\n0.1,,3\n0.2,inf,4\n0.3,5,nan\n")
    cfg = {"path": str(p), "time_column": "time", "joint_columns": ["a", "b"]}
    with pytest.raises(UserError) as exc:
        CSVDataset(cfg).load()
    msg = str(exc.value)
    assert msg.startswith(f"{p}: row 3, column 'a': empty or NaN") and "3 non-finite" in msg
    assert "\n" not in msg
    ds = CSVDataset({**cfg, "nonfinite": "mask"})
    seq = ds.load()
    np.testing.assert_array_equal(seq.mask, [True, False, False, False])
    assert ds.metrics()["nonfinite"] == {str(p): {"a": 2, "b": 1}}
    assert np.isnan(seq.poses[2, 0])  # inf became NaN: masked, never a made-up number


def test_infinite_marker_is_an_error_and_empty_marker_a_gap(tmp_path: Path) -> None:
    p = tmp_path / "m.csv"
    p.write_text("time,m.x,m.y,m.z\n0.0,1,1,1\n0.1,,,\n0.2,1,-inf,1\n")
    with pytest.raises(UserError, match=r"m\.csv: row 4, column 'm\.y': -inf"):
        readers.read_csv(p, time_column="time")
    data = readers.read_csv(p, time_column="time", nonfinite="mask")
    np.testing.assert_array_equal(data.valid[:, 0], [True, False, False])
    assert data.meta["nonfinite"] == {"m.y": 1}


def test_no_step_crosses_a_segment_boundary() -> None:
    """Interpolation, resampling and windows stay inside their segment: two trials held at
    different constant poses give only those two values, whatever the step."""
    n = 6
    pos = np.concatenate([np.full((n, 1, 3), 1.0), np.full((n, 1, 3), 5.0)])
    pos[n - 1] = np.nan  # a gap at the end of trial 0 ...
    pos[n] = np.nan  # ... and at the start of trial 1: nothing to interpolate between
    times = np.r_[np.arange(n), np.arange(n)] * 0.1
    data = MarkerData(
        times=times,
        positions=pos,
        names=("m",),
        rate_hz=10.0,
        source="two-trials",
        frame_arrays={"joint_angles": np.r_[np.zeros((n, 2)), np.ones((n, 2))]},
        segments=np.r_[np.zeros(n), np.ones(n)].astype(np.int64),
    )
    from sparsectl.plugins.datasets.processing import interpolate_gaps, resample

    filled = interpolate_gaps(data, max_gap=5)
    assert np.isnan(filled.positions[[n - 1, n]]).all()
    fine = resample(data, 35.0)
    vals = np.unique(fine.positions[np.isfinite(fine.positions)])
    np.testing.assert_array_equal(vals, [1.0, 5.0])
    for a, b in fine.segment_bounds():
        assert fine.times[a] == 0.0 and np.all(np.diff(fine.times[a:b]) > 0)
    opts = MocapOptions(
        type="csv", marker_map=None, feature="windowed", window_of="joint-angles", window=3
    )
    seq = to_sequence(replace(data, positions=np.zeros((2 * n, 0, 3)), names=()), opts)
    # windows starting at frames n-2, n-1 would reach into trial 1
    ok = np.asarray(seq.mask)
    assert not ok[n - 2] and not ok[n - 1] and ok[n] and ok[0]


def test_pose_sequence_segments_field() -> None:
    poses, times = np.zeros((4, 2)), np.arange(4.0)
    one = PoseSequence(poses, times)
    same = PoseSequence(poses, times, segments=np.zeros(4, np.int64))
    assert one.n_segments == 1 and one.content_hash() == same.content_hash()
    two = PoseSequence(poses, times, segments=np.array([0, 0, 1, 1]))
    assert two.n_segments == 2 and two.content_hash() != one.content_hash()
    with pytest.raises(ValueError, match="contiguous"):
        PoseSequence(poses, times, segments=np.array([0, 1, 0, 1]))
    with pytest.raises(ValueError, match="one integer id per frame"):
        PoseSequence(poses, times, segments=np.zeros(3, np.int64))


def test_joint_angle_feature_error_names_the_sources() -> None:
    from sparsectl.plugins.datasets.synthetic import SyntheticHand

    data = SyntheticHand({"motions": ["idle"]}, rng=np.random.default_rng(0)).markers()
    data = replace(data, frame_arrays={})
    with pytest.raises(UserError, match="a CSV's joint_columns, or an npz"):
        to_sequence(data, MocapOptions(type="csv", feature="joint-angles"))
    # with markers the default feature stays the seeds' fingertips
    assert to_sequence(data, MocapOptions(type="csv")).meta["feature"] == "fingertips"


def test_data_command_summarises_joint_angles(glove: MarkerData, tmp_path: Path, capsys) -> None:
    _per_person(glove, tmp_path)
    lines = (tmp_path / "p1.csv").read_text().splitlines()
    col = lines[0].split(",").index("index_mcp_flex")
    row = lines[5].split(",")
    row[col] = ""  # one empty joint cell, data row 5
    lines[5] = ",".join(row)
    (tmp_path / "p1.csv").write_text("\n".join(lines) + "\n")
    ds = tmp_path / "glove.yaml"
    ds.write_text(
        "type: csv\npath: p*.csv\ntime_column: time\nlabel_column: label\nnonfinite: mask\n"
        "segment_column: [person, object, trial]\n"
        f"joint_columns: [{', '.join(JOINTS)}]\nbase_dir: .\n"
    )
    png = tmp_path / "g.png"
    assert _run_data(str(ds), "--json", "--plot", str(png)) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["markers"] == [] and s["segments"] == 8 and len(s["files"]) == 2
    q = glove.frame_arrays["joint_angles"]
    j = s["joints"]["index_pip_flex"]
    assert j["min"] == pytest.approx(q[:, 8].min(), abs=1e-6)
    assert j["max"] == pytest.approx(q[:, 8].max(), abs=1e-6)
    bad = [f for f in s["files"] if f["nonfinite"]]
    assert len(bad) == 1 and bad[0]["file"].endswith("p1.csv")
    assert sum(bad[0]["nonfinite"].values()) == 1
    assert s["sequence"]["feature"] == "joint-angles" and s["sequence"]["segments"] == 8
    assert s["sequence"]["valid_fraction"] == pytest.approx(1 - 1 / glove.n_frames, abs=1e-6)
    assert _run_data(str(ds)) == 0
    text = capsys.readouterr().out
    assert "markers" not in text.split("joints")[0]  # no empty marker table
    assert "index_pip_flex" in text and "in 8 segments" in text and "non-finite cells" in text
    import matplotlib.image

    img = (matplotlib.image.imread(str(png))[:, :, :3] * 255).round().astype(np.uint8)
    red = (img[:, :, 0] == 230) & (img[:, :, 1] == 0) & (img[:, :, 2] == 0)
    assert red.any()  # the empty cell shows in the non-finite raster
    assert (img != 255).any(axis=2).mean() > 0.1


def test_base_dir_applies_to_data_and_embed(
    glove: MarkerData, tmp_path: Path, monkeypatch, capsys
) -> None:
    data_dir = tmp_path / "study" / "data"
    data_dir.mkdir(parents=True)
    _per_person(glove, data_dir)
    cfg_dir = tmp_path / "study" / "configs"
    cfg_dir.mkdir()
    run_cfg = cfg_dir / "run.yaml"
    run_cfg.write_text(
        "name: g\nseed: 0\nbase_dir: ..\n"
        "dataset: {type: csv, path: 'data/p*.csv', time_column: time, label_column: label,"
        f" joint_columns: [{', '.join(JOINTS)}]}}\n"
        "embedder: {type: pca}\n"
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert _run_data(str(run_cfg), "--json") == 0
    assert json.loads(capsys.readouterr().out)["sequence"]["segments"] == 8
    from sparsectl.plugins.embedders.command import run

    args = argparse.Namespace(
        config=str(run_cfg), set=[], out=None, plot=None, rrd=None, json=True, metrics=False
    )
    assert run(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_samples"] == glove.n_frames and out["segments"] == 8


def test_joint_only_data_logs_its_summary_and_no_markers(glove: MarkerData, tmp_path: Path) -> None:
    import rerun as rr
    from rerun.chunk import RrdReader

    from sparsectl.recording import Recorder

    path = _per_person(glove, tmp_path)[0]
    rrd = tmp_path / "d.rrd"
    stream = rr.RecordingStream("sparsectl-segments-test")
    stream.save(str(rrd))
    CSVDataset(
        {"path": str(path), "time_column": "time", "joint_columns": JOINTS},
        recorder=Recorder(stream, "/dataset"),
    ).load()
    stream.disconnect()
    chunks = {c.entity_path: c for c in RrdReader(str(rrd)).stream().to_chunks()}
    assert "/dataset/log" in chunks and "/dataset/markers" not in chunks


def test_segments_follow_one_another_on_the_mocap_timeline(tmp_path: Path) -> None:
    import rerun as rr
    from rerun.chunk import RrdReader

    from sparsectl.plugins.datasets.rr_log import log_markers
    from sparsectl.recording import Recorder

    n = 5
    data = MarkerData(
        times=np.r_[np.arange(n), np.arange(n)] * 0.1,
        positions=np.ones((2 * n, 1, 3)),
        names=("m",),
        rate_hz=10.0,
        segments=np.r_[np.zeros(n), np.ones(n)].astype(np.int64),
    )
    rrd = tmp_path / "m.rrd"
    stream = rr.RecordingStream("sparsectl-segments-timeline")
    stream.save(str(rrd))
    assert log_markers(Recorder(stream, "/dataset"), data)
    stream.disconnect()
    chunk = next(
        c for c in RrdReader(str(rrd)).stream().to_chunks() if c.entity_path == "/dataset/markers"
    )
    ns = chunk.to_record_batch().column("mocap_time").cast("int64").to_numpy()
    secs = np.sort(np.asarray(ns, dtype=np.float64) / 1e9)
    assert np.all(np.diff(secs) > 0)
    # trial 1 starts SEGMENT_GAP_STEPS frame steps after trial 0 ends (at 0.4 s)
    assert secs[n] == pytest.approx(0.4 + SEGMENT_GAP_STEPS * 0.1, abs=1e-6)
