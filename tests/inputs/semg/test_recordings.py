"""Recordings with metadata (issue 16): several files, metadata from paths, columns and sidecars,
the sampling rate from the time column, delimiter sniffing, classes kept or dropped by name, and
every bad input refused with one line naming the file, row and column (exit 2 from the CLI)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from sparsectl.plugins.inputs.semg.decoder import DecoderConfig, EmgDecoder
from sparsectl.plugins.inputs.semg.evaluation import SplitConfig, evaluate, folds, split
from sparsectl.plugins.inputs.semg.sources import FileSourceConfig, RecordingError, load_file

HEADER = ["time", "channel1", "channel2", "class"]
REPO = Path(__file__).resolve().parents[3]


def _session(rng, n=3000, fs=1000.0, classes=(1, 2, 3), hold=500, gain=1.0):
    """A labelled 2-channel recording: each class a hold of `hold` samples with its own
    amplitude pattern, separated by unmarked (0) samples; time in ms."""
    amp = {0: (0.1, 0.1), 1: (0.2, 0.2), 2: (1.0, 0.3), 3: (0.3, 1.0)}
    lab = np.zeros(n, dtype=int)
    pos = 100
    while pos + hold < n:
        for c in classes:
            if pos + hold >= n:
                break
            lab[pos : pos + hold] = c
            pos += hold + 100
    x = rng.standard_normal((n, 2)) * np.asarray([amp[c] for c in lab]) * gain * 1e-3
    t = np.arange(n) * (1000.0 / fs)
    return t, x, lab


def _write(path, t, x, lab, delim="\t", header=HEADER):
    rows = [delim.join(header)] if header else []
    rows += [
        delim.join([f"{ti:g}", f"{a:.6g}", f"{b:.6g}", str(c)])
        for ti, (a, b), c in zip(t, x, lab, strict=True)
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture
def two_people(tmp_path):
    rng = np.random.default_rng(5)
    for subject in ("01", "02"):
        for session in (1, 2):
            t, x, lab = _session(rng, gain=1.0 if session == 1 else 1.2)
            _write(tmp_path / subject / f"{session}_raw.txt", t, x, lab)
    return tmp_path


def _cfg(root, **kw):
    base = {
        "path": str(root / "*" / "*_raw.txt"),
        "file_pattern": r"(?P<subject>\d+)/(?P<session>\d)_raw",
        "time_column": "time",
        "time_scale": 0.001,
        "label_column": "class",
        "class_names": {"0": "unmarked", "1": "rest", "2": "fist", "3": "flex"},
        "classes": {"drop": ["unmarked"]},
    }
    return FileSourceConfig(**{**base, **kw})


def test_files_with_metadata_from_the_path_and_fs_from_time(two_people):
    rec = load_file(_cfg(two_people))
    assert rec.fs == 1000.0  # from the ms time column, not a default
    assert rec.meta["fs_from"] == "time column"
    assert sorted(set(rec.subject.tolist())) == ["1", "2"]
    assert sorted(set(rec.session.tolist())) == ["1", "2"]
    assert rec.classes == ("fist", "flex", "rest")  # 'unmarked' dropped, samples kept
    assert rec.data.shape == (4 * 3000, 2) and np.sum(rec.labels == "") > 0
    # every file is its own segment: time restarts per file without an error
    assert len(set(rec.segment.tolist())) == 4
    assert rec.meta["notes"][0] == "4 file(s), 12000 samples at 1000 Hz (time column)"
    # the same files as a list, keeping only two classes
    listed = [str(two_people / "01" / "1_raw.txt"), str(two_people / "02" / "2_raw.txt")]
    rec2 = load_file(_cfg(two_people, path=listed, classes={"keep": ["fist", "rest"]}))
    assert rec2.classes == ("fist", "rest") and rec2.data.shape[0] == 6000


def test_metadata_from_a_sidecar_and_from_columns(tmp_path):
    rng = np.random.default_rng(1)
    t, x, lab = _session(rng)
    f = _write(tmp_path / "a.csv", t, x, lab, delim=",")
    (tmp_path / "a.json").write_text(json.dumps({"subject": "s7", "session": 3, "site": "lab"}))
    rec = load_file(
        FileSourceConfig(
            path=str(f), sidecar=True, time_column="time", time_scale=1e-3, label_column="class"
        )
    )
    assert set(rec.subject.tolist()) == {"s7"} and set(rec.session.tolist()) == {"3"}
    assert rec.meta["files"][0]["site"] == "lab"  # other sidecar keys kept as file metadata
    # subject and session as columns of one table; a new segment where they change
    body = ["t,a,b,subject,session,label"]
    body += [
        f"{i},{i % 7},{-(i % 5)},p{i // 50},1,{'x' if i % 50 < 25 else 'y'}" for i in range(100)
    ]
    g = tmp_path / "b.csv"
    g.write_text("\n".join(body) + "\n")
    rec = load_file(
        FileSourceConfig(
            path=str(g),
            time_column="t",
            time_scale=1e-3,
            label_column="label",
            subject_column="subject",
            session_column="session",
        )
    )
    assert rec.channel_names == ("a", "b") and sorted(set(rec.subject.tolist())) == ["p0", "p1"]
    assert len(set(rec.segment.tolist())) == 2 and rec.classes == ("x", "y")
    # the same field from two places is an error
    (tmp_path / "b.json").write_text(json.dumps({"subject": "q"}))
    with pytest.raises(RecordingError, match="subject is given by both the sidecar and a column"):
        load_file(
            FileSourceConfig(
                path=str(g),
                sidecar=True,
                time_column="t",
                time_scale=1e-3,
                label_column="label",
                subject_column="subject",
                session_column="session",
            )
        )


def test_delimiters_are_sniffed(tmp_path):
    rng = np.random.default_rng(2)
    t, x, lab = _session(rng, n=400)
    for delim in (",", ";", "\t", " "):
        f = _write(tmp_path / f"r{ord(delim)}.txt", t, x, lab, delim=delim)
        rec = load_file(
            FileSourceConfig(path=str(f), time_column="time", time_scale=1e-3, label_column="class")
        )
        assert rec.data.shape == (400, 2) and rec.channel_names == ("channel1", "channel2")
        np.testing.assert_allclose(rec.data[:, 0], [float(f"{v:.6g}") for v in x[:, 0]])


def test_timing_is_estimated_and_irregularities_reported(tmp_path):
    rng = np.random.default_rng(3)
    t, x, lab = _session(rng, n=2000)
    t = t.copy()
    t[1000:] += 9.0  # one 10 ms gap
    x[1:200:2] = x[0:199:2]  # repeated samples
    f = _write(tmp_path / "r.tsv", t, x, lab)
    rec = load_file(
        FileSourceConfig(path=str(f), time_column="time", time_scale=1e-3, label_column="class")
    )
    timing = rec.meta["files"][0]["timing"]
    assert timing["fs_estimate"] == 1000.0 and timing["irregular_intervals"] == 1
    assert timing["longest_interval_s"] == pytest.approx(0.010)
    assert rec.meta["files"][0]["repeated_samples"] == pytest.approx(100 / 1999)
    assert any("irregular timing: 1 of 1999" in n for n in rec.meta["notes"])
    assert any("repeat the previous sample" in n for n in rec.meta["notes"])
    # a given fs that agrees is kept; one that contradicts the time column is an error
    given = {"time_column": "time", "time_scale": 1e-3, "label_column": "class"}
    ok = FileSourceConfig(path=str(f), fs=1000.0, **given)
    assert load_file(ok).meta["fs_from"] == "time column"
    with pytest.raises(RecordingError, match=r"r\.tsv: source\.fs is 200 Hz but the time column"):
        load_file(FileSourceConfig(path=str(f), fs=200.0, **given))
    # time that goes back is refused at its row
    t2 = t.copy()
    t2[50] = t2[48]
    g = _write(tmp_path / "back.tsv", t2, x, lab)
    with pytest.raises(RecordingError, match=r"back\.tsv: row 52: time goes back"):
        load_file(FileSourceConfig(path=str(g), **given))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda rows: rows[:1], r"bad\.tsv: a header and no samples"),
        (
            lambda rows: rows[:5] + ["\t".join(["4", "", "1", "1"])] + rows[6:],
            r"row 6, column 'channel1': an empty field",
        ),
        (
            lambda rows: rows[:3] + ["\t".join(["2", "x1", "1", "1"])] + rows[4:],
            r"row 4, column 'channel1': 'x1' is not a number",
        ),
        (
            lambda rows: rows[:7] + ["\t".join(["6", "1", "1", "NaN"])] + rows[8:],
            r"row 8, column 'class': 'NaN'",
        ),
        (
            lambda rows: rows[:9] + ["\t".join(["8", "1", "1"])] + rows[10:],
            r"row 10 has 3 fields, not 4",
        ),
        (lambda rows: [], r"bad\.tsv: empty file"),
    ],
)
def test_bad_tables_name_file_row_and_column(tmp_path, edit, message):
    rng = np.random.default_rng(4)
    t, x, lab = _session(rng, n=50)
    f = _write(tmp_path / "bad.tsv", t, x, lab)
    f.write_text("\n".join(edit(f.read_text().splitlines())) + "\n")
    with pytest.raises(RecordingError, match=message):
        load_file(
            FileSourceConfig(path=str(f), time_column="time", time_scale=1e-3, label_column="class")
        )


def test_columns_that_look_like_roles_are_not_read_as_channels(tmp_path):
    rng = np.random.default_rng(6)
    t, x, lab = _session(rng, n=800)
    f = _write(tmp_path / "r.tsv", t, x, lab)
    with pytest.raises(RecordingError, match="column 'time' would be read as a channel"):
        load_file(FileSourceConfig(path=str(f), fs=1000.0))
    with pytest.raises(RecordingError, match="column 'class' would be read as a channel"):
        load_file(FileSourceConfig(path=str(f), time_column="time", time_scale=1e-3))
    # a folder of such tables reads the label column too (it used to become a 9th channel)
    _write(tmp_path / "d" / "trial_1" / "R_0_C_0.csv", t, x, lab, delim=",")
    given = {"time_column": "time", "time_scale": 1e-3, "label_column": "class"}
    rec = load_file(
        FileSourceConfig(path=str(tmp_path / "d"), file_pattern=r"trial_(?P<trial>\d+)/", **given)
    )
    assert rec.n_channels == 2 and set(rec.trial.tolist()) == {1}
    assert rec.classes == ("0", "1")
    # the default folder pattern takes the class from the file name: not from both
    with pytest.raises(RecordingError, match="the class is given by both file_pattern and a col"):
        load_file(FileSourceConfig(path=str(tmp_path / "d"), **given))


def test_config_refuses_options_a_layout_ignores_and_bad_patterns():
    with pytest.raises(ValidationError, match="the npz layout does not use label_column"):
        FileSourceConfig(path="x.npz", label_column="class")
    with pytest.raises(ValidationError, match="npz_keys: only the npz layout uses it"):
        FileSourceConfig(path="x.csv", npz_keys={"data": "emg"})
    with pytest.raises(ValidationError, match="unknown groups"):
        FileSourceConfig(path="x.csv", file_pattern=r"(?P<person>\d+)")
    with pytest.raises(ValidationError, match="classes.keep or classes.drop"):
        FileSourceConfig(path="x.csv", classes={"keep": ["a"], "drop": ["b"]})


def test_unknown_class_names_in_keep_or_drop_are_errors(two_people):
    with pytest.raises(RecordingError, match=r"source\.classes\.drop: no class \['fsit'\]"):
        load_file(_cfg(two_people, classes={"drop": ["fsit"]}))


def test_nan_windows_are_skipped_and_counted_in_training_and_test(two_people):
    rec = load_file(_cfg(two_people))
    # one bad sample in the middle of a hold (samples 100-599) of each session of subject 1
    rec.data[300, 0] = np.nan
    rec.data[3300, 1] = np.inf
    (name, train, test), *_ = folds(rec, SplitConfig(train={"session": 1}, test={"session": 2}))
    assert name == "subject 1"
    cfg = DecoderConfig(
        window_ms=200, increment_ms=50, transient_ms=0, classifier="lda", feature_set="ls4"
    )
    res = evaluate(cfg, train, test, rng=np.random.default_rng(0))
    # the steady windows (inside 100-599) holding sample 300 start at 150, 200, 250 and 300
    assert res["skipped_nonfinite"] == {"train": 4, "test": 4}
    assert res["window_accuracy"] > 0.9


def test_selectors_leave_one_subject_out_and_cross_session(two_people):
    rec = load_file(_cfg(two_people))
    # default (auto): across sessions within each subject
    fs = folds(rec, SplitConfig())
    assert [f[0] for f in fs] == ["subject 1", "subject 2"]
    for _name, train, test in fs:
        assert set(train.session.tolist()) == {"1"} and set(test.session.tolist()) == {"2"}
        assert len(set(train.subject.tolist()) | set(test.subject.tolist())) == 1
    # leave one subject out, training on session 1 only
    fs = folds(rec, SplitConfig(by="subject", train={"session": 1}))
    (_n, train, test) = fs[0]
    assert set(test.subject.tolist()) == {"1"} and set(train.subject.tolist()) == {"2"}
    assert set(train.session.tolist()) == {"1"} and set(test.session.tolist()) == {"1", "2"}
    with pytest.raises(ValueError, match=r"no session \[3\] in the data \(has \['1', '2'\]\)"):
        folds(rec, SplitConfig(train={"session": 1}, test={"session": 3}))
    with pytest.raises(ValueError, match="overlap"):
        split(rec, SplitConfig(train={"session": [1, 2]}, test={"session": 2}))
    with pytest.raises(ValidationError, match="give test as one too"):
        SplitConfig(train={"session": 1})


def _cli_config(tmp_path, source, extra=None):
    cfg = {
        "name": "semg-files",
        "seed": 0,
        "input": {
            "type": "semg",
            "source": {"kind": "file", **source},
            "decoder": {
                "window_ms": 200.0,
                "increment_ms": 50.0,
                "transient_ms": 0.0,
                "classifier": "lda",
                "feature_set": "ls4",
            },
            **(extra or {}),
        },
    }
    path = tmp_path / "semg.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_cli_eval_per_subject_cross_session_with_pngs(two_people, tmp_path, capsys):
    from sparsectl.cli import main

    src = _cfg(two_people).model_dump(mode="json", exclude_defaults=True)
    path = _cli_config(tmp_path, src)
    out_dir = tmp_path / "png"
    assert main(["emg", "eval", str(path), "--json", "--png", str(out_dir)]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert "data: 4 file(s), 12000 samples at 1000 Hz (time column)" in captured.err
    assert out["folds"] == ["subject 1", "subject 2"]
    (res,) = out["results"]
    assert [f["fold"] for f in res["folds"]] == ["subject 1", "subject 2"]
    accs = [f["window_accuracy"] for f in res["folds"]]
    assert res["mean_accuracy"] == pytest.approx(np.mean(accs)) and min(accs) > 0.9
    assert (out_dir / "confusion_lda_200ms.png").exists()
    assert (out_dir / "confusion_lda_200ms_subject_1.png").exists()
    assert main(["emg", "eval", str(path)]) == 0
    text = capsys.readouterr().out
    assert "subject 2" in text and "mean" in text


@pytest.mark.parametrize(
    ("content", "source", "message"),
    [
        ("time\tchannel1\tchannel2\tclass\n", {}, "a header and no samples"),
        (
            "time\tchannel1\tchannel2\tclass\n0\t1\t\t1\n1\t1\t2\t1\n",
            {},
            "row 2, column 'channel2': an empty field",
        ),
        ("time\ta\tb\n0\t1\t2\n1\t2\t3\n2\t3\t1\n", {"label_column": None}, "has no labels"),
    ],
)
def test_cli_bad_recordings_exit_2_with_one_line(tmp_path, capsys, content, source, message):
    from sparsectl.cli import main

    f = tmp_path / "rec.tsv"
    f.write_text(content)
    src = {"path": str(f), "time_column": "time", "time_scale": 0.001, "label_column": "class"}
    src.update(source)
    src = {k: v for k, v in src.items() if v is not None}
    path = _cli_config(tmp_path, src, {"evaluation": {"by": "time"}})
    assert main(["emg", "eval", str(path)]) == 2
    err = [e for e in capsys.readouterr().err.splitlines() if not e.startswith("data: ")]
    assert len(err) == 1 and message in err[0]
    if "header" in message or "row" in message:
        assert "rec.tsv" in err[0]


def test_cli_config_error_names_file_line_and_field(tmp_path, capsys):
    from sparsectl.cli import main

    path = _cli_config(tmp_path, {"path": "x.npz", "label_column": "class"})
    assert main(["emg", "eval", str(path)]) == 2
    err = capsys.readouterr().err
    assert "semg.yaml:" in err and "input.source" in err and "label_column" in err


def test_calibration_parts_and_per_session_normalisation(two_people):
    rec = load_file(_cfg(two_people))
    (_n, train, test), *_ = folds(rec, SplitConfig())
    base = {"window_ms": 200, "increment_ms": 50, "transient_ms": 0, "feature_set": "ls4"}
    cal = SplitConfig(calibration_s=1.0, calibration="retrain")
    res = evaluate(DecoderConfig(**base), train, test, split_cfg=cal)
    # the first second of session 2 (1000 samples) is added to training, the rest is scored
    assert res["calibration"]["samples"] == 1000
    assert res["calibration"]["classes"] == ["fist", "rest"]  # holds at 100-599, 700-1199
    plain = evaluate(DecoderConfig(**base), train, test)
    assert res["test_windows"] < plain["test_windows"]
    # the baseline on the same scored windows: the calibration part left out, unused
    none = evaluate(
        DecoderConfig(**base), train, test, split_cfg=cal.model_copy(update={"calibration": "none"})
    )
    assert (
        none["test_windows"] == res["test_windows"] and none["train_windows"] < res["train_windows"]
    )
    # normalisation from the calibration part needs per-session normalisation
    with pytest.raises(ValueError, match="needs decoder.normalise: session"):
        evaluate(
            DecoderConfig(**base),
            train,
            test,
            split_cfg=cal.model_copy(update={"calibration": "normalise"}),
        )
    per = DecoderConfig(**base, normalise="session")
    dec = EmgDecoder(per).fit(train)
    calibrated = dec.calibrated(test.select(np.arange(test.data.shape[0]) < 1000))
    assert not np.allclose(calibrated.mean_, dec.mean_)  # session 2 is 1.2 x louder
    assert np.array_equal(dec.mean_, EmgDecoder(per).fit(train).mean_)  # the original is kept
    # session 2 is 1.2 x louder (same protocol): the mean of MSR (sqrt of |x|) over a whole
    # session is sqrt(1.2) = 1.095 x session 1's
    msr = [i for i, n in enumerate(dec.feature_names_) if n.endswith("msr")]
    ratio = dec.calibrated(test).mean_[msr] / dec.calibrated(train).mean_[msr]
    np.testing.assert_allclose(ratio, np.sqrt(1.2), rtol=0.03)


def test_feature_sets_and_an_ls4_model_round_trip(two_people, tmp_path):
    with pytest.raises(ValidationError, match="give features or feature_set"):
        DecoderConfig(features=["mav"], feature_set="ls4")
    assert DecoderConfig(feature_set="hudgins-ar").features == ["mav", "wl", "zc", "ssc", "ar"]
    assert DecoderConfig().features == ["ls", "mfl", "msr", "wamp"]  # the shipped default
    assert DecoderConfig().classifier == "lda"
    rec = load_file(_cfg(two_people))
    cfg = DecoderConfig(window_ms=200, increment_ms=50, transient_ms=0, wamp_threshold=2e-4)
    dec = EmgDecoder(cfg).fit(rec)
    assert np.all(dec.wamp_eps_ == 2e-4) and not np.all(dec.zc_eps_ == 2e-4)
    dec.save(tmp_path / "m.npz")
    again = EmgDecoder.load(tmp_path / "m.npz", expect=cfg)
    np.testing.assert_array_equal(again.wamp_eps_, dec.wamp_eps_)
    p1, _ = dec.predict_proba(rec)
    p2, _ = again.predict_proba(rec)
    np.testing.assert_array_equal(p1, p2)


def test_uci_two_sessions_cross_session_with_the_shipped_default(shared_data):
    """configs/semg_uci_cross_session.yaml on the six shared people: the files' metadata, the
    rate from the time column, and the default decoder across sessions (docs/semg.md)."""
    from sparsectl import config
    from sparsectl.plugins.inputs.semg.evaluation import evaluate_folds

    run = config.load(str(REPO / "configs" / "semg_uci_cross_session.yaml"))
    src = run.input.source.model_copy(
        update={"path": str(shared_data / "emg_uci_gestures_two_sessions" / "*" / "*_raw_data_*")}
    )
    rec = load_file(src)
    assert rec.fs == 1000.0 and rec.n_channels == 8
    assert sorted(set(rec.subject.tolist()), key=int) == ["4", "5", "6", "7", "8", "9"]
    assert rec.classes == (
        "fist",
        "radial_deviation",
        "rest",
        "ulnar_deviation",
        "wrist_extension",
        "wrist_flexion",
    )
    assert any("irregular timing" in n for n in rec.meta["notes"])
    dec = run.input.decoder.model_copy(update={"classifier": "lda"})
    assert dec.features == ["ls", "mfl", "msr", "wamp"]
    res = evaluate_folds(dec, rec, run.input.evaluation, rng=np.random.default_rng(0))
    assert [f["fold"] for f in res["folds"]] == [f"subject {s}" for s in range(4, 10)]
    # measured 0.9708 (0.910 .. 0.998); the goal is >= 0.95
    assert res["mean_accuracy"] >= 0.95 and res["min_accuracy"] >= 0.9
