"""leap-train on labelled recordings in every layout, the shipped model, and its reject output."""

from __future__ import annotations

import gzip
import json
import re
from pathlib import Path

import numpy as np
import pytest

from sparsectl import GestureEvent, Tick
from sparsectl.plugins.grasp.gestures.mapping import GestureMapping
from sparsectl.plugins.inputs.leap.frame import LeapFrame, LeapHand, frame_to_json
from sparsectl.plugins.inputs.leap.gesture_eval import Recording
from sparsectl.plugins.inputs.leap.gesture_features import (
    GESTURE_NAMES,
    INERT_GESTURES,
    REJECT,
    shape_features,
    skeleton_fingers,
    tracking_failure,
)
from sparsectl.plugins.inputs.leap.gesture_mlp import Debouncer, DecisionRule, GestureMLP
from sparsectl.plugins.inputs.leap.model_store import DEFAULT_MODEL, load_model
from sparsectl.plugins.inputs.leap.plugin import LeapInput
from sparsectl.plugins.inputs.leap.synth import Segment, SynthConfig, SyntheticLeap
from sparsectl.plugins.inputs.leap.training import (
    DecisionGrid,
    TrainConfig,
    collect_recordings,
    decided_labels,
    label_audit,
    leave_people_out,
    load_train_config,
    select_decision,
    synthetic_recordings,
)

REPO = Path(__file__).resolve().parents[3]
SMALL = {"hidden": [8, 8], "max_iter": 60, "synthetic": None}


def _frames(gesture: str, seconds: float, seed: int) -> list[LeapFrame]:
    cfg = SynthConfig(drop_prob=0.0, script=[Segment(gesture=gesture, duration_s=seconds)])
    return [s.frame for s in SyntheticLeap(cfg, np.random.default_rng(seed)).samples() if s.frame]


def _write(path: Path, frames: list[LeapFrame], how: str, label: str | None = None) -> None:
    objs = [frame_to_json(f) for f in frames]
    if label is not None:
        for o in objs:
            o["shape"] = label
    path.parent.mkdir(parents=True, exist_ok=True)
    if how == "jsonl.gz":
        path.write_bytes(gzip.compress("".join(json.dumps(o) + "\n" for o in objs).encode(), 0))
    elif how == "doc":
        path.write_text(json.dumps({"frames": objs}))
    else:
        path.write_text(json.dumps(objs))


def _people(root: Path) -> None:
    """Two people, three shapes each, in three layouts; one shape the class map omits."""
    for k, person in enumerate(("anna", "ben")):
        _write(root / person / "a" / "point.jsonl.gz", _frames("G1", 0.5, k), "jsonl.gz")
        later = [
            LeapFrame(id=1000 + f.id, timestamp=10.0 + f.timestamp, hands=f.hands)
            for f in _frames("G1", 0.5, 10 + k)
        ]
        _write(root / person / "b" / "point.json", later, "doc")
        _write(root / person / "a" / "fist.json", _frames("G2", 0.5, 20 + k), "array")
        _write(root / person / "a" / "claw.json", _frames("claw", 0.5, 30 + k), "array")
        _write(root / person / "a" / "wave.json", _frames("G4", 0.3, 40 + k), "array")


def test_labels_per_file_folder_or_field_with_a_class_map(tmp_path: Path) -> None:
    _people(tmp_path)
    cfg = TrainConfig(classes={"G1": ["point"], "G2": ["fist"], "none": ["claw"]}, **SMALL)
    recs, info = collect_recordings([tmp_path], cfg)
    assert info["features"] == "shape" and info["files"] == 10
    assert info["skipped_labels"] == {"wave": 2 * 18}  # not in the map: listed, not trained
    got = {(r.person, r.source, r.label, len(r.X)) for r in recs}
    # the two files of "point" are one sequence per person (30 + 30 frames)
    assert got == {
        (p, s, g, n)
        for p in ("anna", "ben")
        for s, g, n in (("point", "G1", 60), ("fist", "G2", 30), ("claw", REJECT, 30))
    }
    # the same frames given twice (a train/test copy) are one frame
    _write(tmp_path / "anna" / "c" / "point.json", _frames("G1", 0.5, 0), "array")
    recs, _ = collect_recordings([tmp_path], cfg)
    assert {len(r.X) for r in recs if r.source == "point"} == {60}

    by_folder = tmp_path / "folders"
    _write(by_folder / "carl" / "G3" / "take1.json", _frames("G3", 0.3, 1), "array")
    _write(by_folder / "carl" / "none" / "take1.json", _frames("pinch", 0.3, 2), "array")
    recs, _ = collect_recordings([by_folder], TrainConfig(label="folder", **SMALL))
    assert sorted((r.person, r.label) for r in recs) == [("carl", "G3"), ("carl", REJECT)]

    by_field = tmp_path / "field"
    frames = _frames("G5", 0.3, 3) + [
        LeapFrame(id=100 + f.id, timestamp=1.0 + f.timestamp, hands=f.hands)
        for f in _frames("G6", 0.3, 4)
    ]
    _write(by_field / "mixed.json", frames[:18], "array", label="thumb")
    _write(by_field / "mixed2.json", frames[18:], "array", label="three")
    cfg = TrainConfig(label="field:shape", classes={"G5": ["thumb"], "G6": ["three"]}, **SMALL)
    recs, _ = collect_recordings([by_field], cfg)
    assert sorted((r.label, len(r.X)) for r in recs) == [("G5", 18), ("G6", 18)]


def test_leap_train_is_reproducible_and_writes_a_report(tmp_path: Path) -> None:
    from sparsectl.cli import main

    _people(tmp_path / "data")
    conf = tmp_path / "train.yaml"
    conf.write_text(
        "classes: {G1: [point], G2: [fist], none: [claw]}\nhidden: [8, 8]\nmax_iter: 60\n"
        "synthetic: {segments: 12, offset_segments: 6, stride: 10}\n"
    )
    outs = []
    for k in range(2):
        out = tmp_path / f"m{k}.json"
        args = ["leap-train", str(tmp_path / "data"), "--config", str(conf), "--out", str(out)]
        assert main(args) == 0
        outs.append(out)
    assert outs[0].read_bytes() == outs[1].read_bytes()  # bit for bit
    report = json.loads((tmp_path / "m0.report.json").read_text())
    assert report["people"] == ["anna", "ben"] and report["skipped_labels"] == {"wave": 36}
    assert report["frames_by_class_and_person"]["G1"] == {
        "anna": 60,
        "ben": 60,
        "synthetic": report["frames_by_class_and_person"]["G1"]["synthetic"],
    }
    model = GestureMLP.load(outs[0])
    assert {"G1", "G2", REJECT} <= set(model.classes_)  # and the synthetic frames' gestures
    assert model.provenance["data_sha256"] == report["data_sha256"]
    assert report["label_audit"] == []  # every sequence's skeleton is its label's shape


def test_leap_eval_scores_a_model_on_people_it_was_not_trained_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sparsectl.cli import main

    _people(tmp_path / "data")
    conf = tmp_path / "train.yaml"
    conf.write_text("classes: {G1: [point], G2: [fist], none: [claw]}\n" + "max_iter: 100\n")
    model = tmp_path / "m.json"
    assert (
        main(["leap-train", str(tmp_path / "data"), "--config", str(conf), "--out", str(model)])
        == 0
    )
    new = tmp_path / "new"  # another person, recorded under the same labels
    _write(new / "carl" / "point.json", _frames("G1", 1.0, 50), "array")
    _write(new / "carl" / "fist.json", _frames("G2", 1.0, 51), "array")
    _write(new / "carl" / "claw.json", _frames("claw", 1.0, 52), "array")
    capsys.readouterr()
    # the class map comes from the model's training report
    assert main(["leap-eval", str(new), "--model", str(model), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["people"] == ["carl"] and res["people_trained_on"] == []
    per = res["per_class"]
    assert set(per) == {"G1", "G2", REJECT} and per["G1"]["frames"] == 60, per
    assert per["G1"]["debounced"] > 0.8 and per["G2"]["debounced"] > 0.8, per
    assert res["per_person"]["carl"]["G1"] == per["G1"]["debounced"]
    assert res["decision"] == TrainConfig().decision.rule().as_dict()  # the model's own rule
    assert set(res["goals"]) == {
        "every_gesture_ge_0.90",
        "reject_ge_0.95",
        "no_fsm_transition_from_reject",
    }
    # on its own training people it says so, in the table too
    assert main(["leap-eval", str(tmp_path / "data"), "--model", str(model)]) == 0
    out = capsys.readouterr().out
    assert "trained on anna, ben (10 of these 10 files were in its training data)" in out
    assert "not figures of new users" in out and "G2" in out
    # a training person's files under another name are known by their bytes
    import shutil

    shutil.copytree(tmp_path / "data" / "anna", tmp_path / "copy" / "zed")
    assert main(["leap-eval", str(tmp_path / "copy"), "--model", str(model), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["people_trained_on"] == ["zed"] and res["trained_as"] == ["anna"]
    assert res["files_trained_on"] == res["files"] == 5  # wave.json too: it was read
    # recordings whose labels the class map does not know: one line, exit 2
    _write(tmp_path / "odd" / "dan" / "wave.json", _frames("G4", 0.3, 53), "array")
    assert main(["leap-eval", str(tmp_path / "odd"), "--model", str(model)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no labelled frames" in err[0] and "wave" in err[0], err
    assert main(["leap-eval", str(new), "--model", str(tmp_path / "none.json")]) == 2
    assert "none.json" in capsys.readouterr().err


def test_recordings_are_found_through_linked_folders(tmp_path: Path) -> None:
    _write(tmp_path / "real" / "G1.json", _frames("G1", 0.5, 60), "array")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "erin").symlink_to(tmp_path / "real", target_is_directory=True)
    recs, info = collect_recordings([tmp_path / "data"], TrainConfig(**SMALL))
    assert info["files"] == 1
    assert [(r.person, r.label, len(r.X)) for r in recs] == [("erin", "G1", 30)]


def _recording(label: str, frames: list[LeapFrame], source: str) -> Recording:
    X = np.stack([shape_features(f.hands[0]) for f in frames])
    return Recording("r", label, X, np.arange(len(X)) / 60, len(X), "p", source)


def test_the_skeleton_says_which_fingers_are_straight() -> None:
    for gesture, fingers in (("G1", [1, 0, 0, 0]), ("G2", [0, 0, 0, 0]), ("G6", [1, 1, 1, 0])):
        X = np.stack([shape_features(f.hands[0]) for f in _frames(gesture, 0.3, 5)])
        got = skeleton_fingers(X)
        assert (got == fingers).all(axis=1).mean() > 0.9, (gesture, got)


def test_the_label_audit_lists_sequences_whose_skeleton_is_another_shape() -> None:
    three, two = _frames("G6", 0.5, 1), _frames("G3", 0.5, 2)
    recs = [
        _recording("G3", three, "two"),  # a "V sign" held with the ring finger straight
        _recording("G3", two, "two_ok"),
        _recording(REJECT, three, "ok"),  # reject shapes have no pattern to contradict
        # three fingers in 9 of 20 frames, the most of any shape but under 0.6
        _recording("G3", three[:9] + two[:7] + _frames("G1", 0.1, 3)[:4], "mixed"),
    ]
    audit = label_audit(recs, "shape")
    assert [(a["recorded"], a["fingers"], a["skeleton"]) for a in audit] == [
        ("two", "1100", "1110")
    ]
    assert audit[0]["share"] > 0.9 and audit[0]["frames"] == len(three)
    assert [a["recorded"] for a in label_audit(recs, "shape", min_share=0.4)] == ["two", "mixed"]
    assert label_audit(recs, "bending+geometry") == []  # no joints: nothing to judge by


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("classes: {G10: [x]}", "classes: Value error, unknown outputs ['G10']"),
        ("classes: {G1: [x], G2: [x]}", "'x' is in both G1 and G2"),
        ("label: stem", "label: Value error, label must be file, folder or field:NAME"),
        ("hiden: [3, 3]", "hiden: unknown key 'hiden'; did you mean 'hidden'?"),
        ("alpha: -1", "alpha: Input should be greater than or equal to 0"),
        ("stride: 2\nalpha: -1", ":2 alpha: Input should be greater than or equal to 0"),
        ("[1, 2", ":1 YAML syntax error"),
    ],
)
def test_config_errors_are_one_line_naming_the_file_line_and_field(
    tmp_path: Path, text: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from sparsectl.cli import main

    conf = tmp_path / "bad.yaml"
    conf.write_text(text)
    _write(tmp_path / "d" / "p" / "G1.json", _frames("G1", 0.2, 0), "array")
    capsys.readouterr()
    assert main(["leap-train", str(tmp_path / "d"), "--config", str(conf), "--out", "x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert re.search(rf"{re.escape(str(conf))}:[12] ", err[0]), err  # the file and line


def test_shape_features_need_no_carp_joints_and_mirror_left_hands() -> None:
    hand = _frames("G8", 0.1, 5)[0].hands[0]
    f = shape_features(hand)
    hand.joints[:, 0] = np.nan  # no carp joints
    np.testing.assert_array_equal(shape_features(hand), f)
    # the same hand mirrored (x -> -x) and called a left hand gives the same shape
    m = np.array([-1.0, 1.0, 1.0])
    hand.joints, hand.tips = hand.joints * m, hand.tips * m
    hand.direction, hand.palm_normal = hand.direction * m, hand.palm_normal * m
    hand.palm_position = hand.palm_position * m
    hand.type = "left"
    np.testing.assert_allclose(shape_features(hand), f, atol=1e-12)


def test_the_shipped_model_is_loaded_not_trained(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_training(*args: object, **kw: object) -> None:
        raise AssertionError("the input trained a model when it opened")

    monkeypatch.setattr(GestureMLP, "fit", no_training)
    with LeapInput({"synthetic": {"n_segments": 2}}, rng=np.random.default_rng(0)) as a:
        pass
    with LeapInput(rng=np.random.default_rng(1)) as b:
        pass
    assert a.model is b.model is load_model()  # read once per process
    model = load_model()
    assert model.features == "shape" and model.classes_ == (*GESTURE_NAMES, REJECT)
    report = json.loads(DEFAULT_MODEL.with_suffix(".report.json").read_text())
    assert model.provenance["data_sha256"] == report["data_sha256"]
    assert a.metrics()["model"]["file"] == DEFAULT_MODEL.name
    # the input decides with the rule shipped in the model unless the config says otherwise
    assert model.decision is not None
    assert a.metrics()["decision"] == model.decision.as_dict()
    with LeapInput({"synthetic": {"n_segments": 2}, "hold_s": 0.7}) as c:
        assert c.metrics()["decision"] == {**model.decision.as_dict(), "hold_s": 0.7}


def test_unknown_shapes_never_change_the_state_machine() -> None:
    """Synthetic shapes that are none of the nine, replayed through the input and the FSM
    from each of its states: the reject output holds it where it is."""
    shapes = ["claw", "relaxed", "pinch", "ok", "tap", "x01001", "x00111", "x11110"]
    for lead in ("G5", "G1", "G2"):  # recognition, indicative, mapping
        # long enough for the shipped rule to accept the lead
        script = [{"gesture": lead, "duration_s": 1.5}] + [
            {"gesture": s, "duration_s": 1.0, "motion": "circle", "yaw_rate_dps": 10}
            for s in shapes
        ]
        cfg = {"synthetic": {"script": script, "transition_s": 0.0}}
        planner = GestureMapping().open()
        with LeapInput(cfg, rng=np.random.default_rng(0)) as leap:
            t, i = 0.0, 0
            n0 = None
            labels = []
            while not leap.done():
                events = list(leap.poll(t))
                planner.step(Tick(i, t, 1 / 60, events=events))
                if t >= 1.5 and n0 is None:
                    n0 = len(planner.fsm.transitions)
                if t >= 1.5:
                    labels += [e.gesture for e in events if isinstance(e, GestureEvent)]
                t, i = t + 1 / 60, i + 1
        caused = planner.fsm.transitions[n0:]
        assert caused == [], (lead, caused)
        assert labels.count(REJECT) > 0.8 * len(labels), lead


def test_reproduces_the_shipped_model_bit_for_bit(shared_data: Path, tmp_path: Path) -> None:
    from sparsectl.cli import main

    out = tmp_path / "gestures-v5.json"
    args = [
        "leap-train",
        str(shared_data / "leap_multimodal_users01-12"),
        "--config",
        str(REPO / "configs" / "leap_train.yaml"),
        "--out",
        str(out),
    ]
    assert main(args) == 0
    assert out.read_bytes() == DEFAULT_MODEL.read_bytes()
    assert (
        out.with_suffix(".report.json").read_bytes()
        == DEFAULT_MODEL.with_suffix(".report.json").read_bytes()
    )


def test_one_person_left_out(shared_data: Path) -> None:
    """One fold of the benchmark's leave-people-out (all 12: benchmarks/leap.py)."""
    cfg = load_train_config(REPO / "configs" / "leap_train.yaml")
    recs, info = collect_recordings([shared_data / "leap_multimodal_users01-12"], cfg)
    assert len({r.person for r in recs}) == 12
    assert cfg.synthetic is not None
    synth = synthetic_recordings(cfg.synthetic, info["features"])
    res = leave_people_out(recs, cfg, info["features"], synth, ["user_03"], nested=False)
    per = res["without_check"]["per_class"]
    assert set(per) == {*GESTURE_NAMES, REJECT}
    assert all(v["debounced"] > 0.6 for v in per.values()), per
    # user_06's V sign has the ring finger straight in every frame (three fingers to the
    # device), user_10's "four" is curled and its "three" has four fingers straight
    audit = {(a["person"], a["recorded"]): a["skeleton"] for a in res["label_audit"]}
    assert {
        ("user_06", "two"): "1110",
        ("user_10", "four"): "0000",
        ("user_10", "three"): "1111",
    }.items() <= audit.items()
    # user_03 has no such sequence: the figures without them are the figures
    agrees = res["without_check"]["device_agrees"]
    assert {k: v["debounced"] for k, v in agrees.items()} == {
        k: v["debounced"] for k, v in per.items()
    }


def test_leap_eval_of_the_shipped_model_on_its_own_people(shared_data: Path) -> None:
    from sparsectl.plugins.inputs.leap.training import evaluate_on_recordings

    res = evaluate_on_recordings([shared_data / "leap_multimodal_users01-12"])
    assert res["people_trained_on"] == res["people"] and len(res["people"]) == 12
    assert res["per_class"][REJECT]["frames"] == 5404 and res["goals"]["reject_ge_0.95"]
    assert res["fsm_transitions_from_reject_shapes"] == 0
    assert ("user_06", "two") in {(a["person"], a["recorded"]) for a in res["label_audit"]}


def _seq(label: str, P: list[list[float]], person: str = "p") -> Recording:
    n = len(P)
    return Recording("s", label, np.zeros((n, 67)), np.arange(n) * 0.1, n, person, label)


def test_the_decision_rule_holds_confident_non_reject_candidates() -> None:
    classes = ("G1", "G2", REJECT)
    rule = DecisionRule(hold_s=0.2, frames=2, min_confidence=0.6, reject_margin=0.3)
    # confident, but the reject output is too close: no candidate
    assert rule.candidate(np.array([0.62, 0.0, 0.38]), classes) == (None, 0.62)
    assert rule.candidate(np.array([0.7, 0.1, 0.2]), classes)[0] == "G1"
    assert rule.candidate(np.array([0.2, 0.3, 0.5]), classes)[0] == REJECT  # always
    P = np.array([[0.7, 0.1, 0.2]] * 2 + [[0.5, 0.4, 0.1]] + [[0.7, 0.1, 0.2]] * 4)
    labels, skipped = decided_labels(P, _seq("G1", P.tolist()), classes, rule)
    # the unsure third frame breaks the run; G1 after three frames spanning 0.2 s
    assert labels == [None, None, None, None, None, "G1", "G1"] and not skipped.any()
    strict = DecisionRule(min_confidence=0.6, reject_margin=0.3, reject_needs_confidence=True)
    assert strict.candidate(np.array([0.2, 0.3, 0.5]), classes) == (None, 0.5)
    # sure of none of the nine: a candidate (the margin is a gesture's over the reject output)
    assert strict.candidate(np.array([0.1, 0.1, 0.8]), classes)[0] == REJECT


def test_gestures_no_state_acts_on_may_need_less_evidence() -> None:
    classes = ("G1", "G5", REJECT)
    rule = DecisionRule(min_confidence=0.85, inert_min_confidence=0.6)
    assert rule.candidate(np.array([0.1, 0.7, 0.2]), classes)[0] == "G5"
    assert rule.candidate(np.array([0.7, 0.1, 0.2]), classes)[0] is None  # G1 acts: 0.85
    k, _ = rule.candidates(np.array([[0.1, 0.7, 0.2], [0.7, 0.1, 0.2]]), classes)
    assert k.tolist() == [1, -1]


def test_sure_frames_accept_a_clear_gesture_sooner() -> None:
    """Five frames at 0.85, or two at 0.97: a clear run is accepted on its second frame, an
    unclear one on its fifth; a frame of the run's label under 0.97 restarts only the count of
    sure frames, and an unsure frame breaks both."""
    classes = ("G1", "G2", REJECT)
    rule = DecisionRule(frames=5, min_confidence=0.85, sure_frames=2, sure_confidence=0.97)
    clear, unclear, unsure = [0.98, 0.01, 0.01], [0.9, 0.05, 0.05], [0.5, 0.3, 0.2]

    def decided(*rows: list[float]) -> list[str | None]:
        P = np.array(rows)
        return decided_labels(P, _seq("G1", P.tolist()), classes, rule)[0]

    assert decided(clear, clear) == [None, "G1"]
    assert decided(*[unclear] * 5) == [None] * 4 + ["G1"]
    # clear, unclear, clear: the sure count restarts; the run is 4 frames, the 4th sure again
    assert decided(clear, unclear, clear, clear) == [None, None, None, "G1"]
    assert decided(clear, unsure, clear) == [None, None, None]  # the unsure frame breaks it
    assert decided(*[unclear] * 4, clear) == [None] * 4 + ["G1"]  # 5 frames at 0.85
    # off (0): frames only, as before
    off = DecisionRule(frames=5, min_confidence=0.85)
    P = np.array([clear] * 4)
    assert decided_labels(P, _seq("G1", P.tolist()), classes, off)[0] == [None] * 4


def test_the_debouncer_reports_a_sure_run_and_rejects_a_negative_count() -> None:
    deb = Debouncer(5, 0.0, 0.0, sure_n=2, sure_confidence=0.97)
    assert deb.update("G2", 0.98) == (None, False)
    assert deb.update("G2", 0.99) == ("G2", True)
    assert deb.confidence == pytest.approx(0.985)
    assert deb.update("G2", 0.9) == ("G2", False)  # held: no new change
    with pytest.raises(ValueError, match="sure_n >= 0"):
        Debouncer(5, sure_n=-1)


def test_the_grid_pairs_sure_frames_with_their_floor() -> None:
    grid = DecisionGrid(
        smooth_s=[0.0],
        hold_s=[0.0],
        frames=[5],
        min_confidence=[0.85],
        reject_margin=[0.0],
        sure=[(0, 1.0), (2, 0.97)],
    )
    rules = grid.rules(True)
    assert [(r.sure_frames, r.sure_confidence) for r in rules] == [(0, 1.0), (2, 0.97)]
    assert all(r.skip_tracking_failures for r in rules)


def test_the_inert_gestures_change_nothing_in_the_state_machine() -> None:
    from sparsectl.plugins.grasp.gestures.fsm import ModeFSM

    for lead in (None, "G1", "G2"):  # recognition, indicative, mapping
        fsm = ModeFSM()
        if lead:
            fsm.step(0.0, lead)
        n0 = len(fsm.transitions)
        for i, g in enumerate(INERT_GESTURES * 3):
            assert fsm.step(0.1 * (i + 1), g) == []
        assert fsm.transitions[n0:] == [], lead


def test_tracking_failures_decide_nothing() -> None:
    fist = _frames("G2", 0.1, 3)[0].hands[0]
    x = shape_features(fist)
    assert not tracking_failure(x)
    bad = x.copy()
    bad[0:4] = 1.2  # bent at the knuckles ...
    bad[6:14] = 0.1  # ... and straight beyond: Leap's occlusion failure
    assert tracking_failure(bad) and tracking_failure(np.stack([x, bad])).tolist() == [0, 1]
    rec = _seq("G1", [[0.9, 0.05, 0.05]] * 4)
    rec.X[:] = x
    rec.X[1] = bad
    P = np.array([[0.9, 0.05, 0.05]] * 4)
    rule = DecisionRule(frames=3, skip_tracking_failures=True)
    labels, skipped = decided_labels(P, rec, ("G1", "G2", REJECT), rule)
    # the failed frame is as one not received: the run goes on over it
    assert skipped.tolist() == [False, True, False, False] and labels[-1] == "G1"
    assert decided_labels(P, rec, ("G1", "G2", REJECT), DecisionRule(frames=4))[0][-1] == "G1"


def test_the_selection_puts_reject_safety_first() -> None:
    """A reject shape that flickers to G2 for two frames: a lax rule is more accurate on the
    gesture but lets the flicker into the state machine; the selection takes the strict one."""
    classes = ("G1", "G2", REJECT)
    g1, g2, none = [0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.8]
    preds = [
        (_seq(label, P), np.array(P), classes)
        for label, P in (("G1", [g1] * 10), (REJECT, [none] * 3 + [g2] * 2 + [none] * 3))
    ]
    lax, strict = DecisionRule(frames=2), DecisionRule(frames=3)
    assert select_decision(preds, [lax, strict]) == strict
    assert select_decision(preds[:1], [lax, strict]) == lax  # without reject shapes: accuracy


def test_balanced_class_weights_move_the_boundary_off_the_frequent_class() -> None:
    """Two overlapping classes, one ten times as frequent: unweighted, the fit reads the
    overlap as the frequent class; balanced, each class weighs the same and the boundary sits
    between the means."""
    from sparsectl.plugins.inputs.leap.training import _class_weights

    rng = np.random.default_rng(0)
    X = np.concatenate([rng.normal(-1, 1, (2000, 1)), rng.normal(1, 1, (200, 1))])
    y = np.array(["G4"] * 2000 + ["G1"] * 200)
    w = _class_weights(y)
    assert w[y == "G4"].sum() == pytest.approx(w[y == "G1"].sum())
    assert w.mean() == pytest.approx(1.0)
    middle = np.array([[0.3]])  # nearer the rare class's mean than the frequent one's
    plain = GestureMLP(hidden=(4, 4), alpha=1e-3, max_iter=300).fit(X, y)
    balanced = GestureMLP(hidden=(4, 4), alpha=1e-3, max_iter=300).fit(X, y, w)
    assert plain.predict(middle)[0] == "G4"
    assert balanced.predict(middle)[0] == "G1"


# ------------------------------------------------------------------ the run-time path, exactly


def _reference_shape_features(hand: LeapHand) -> np.ndarray:
    """shape_features as plain array formulas (what the shipped model was trained on)."""
    from sparsectl.plugins.inputs.leap.gesture_features import _METACARPALS

    def angles(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.arccos(np.clip(np.einsum("ik,ik->i", u, v), -1.0, 1.0))

    s = np.cross(hand.direction, hand.palm_normal)
    axes = np.stack([hand.direction, hand.palm_normal, -s if hand.type == "left" else s])
    j = hand.joints[:, 1:].copy()
    tips = hand.tips
    ok = np.isfinite(tips[:, 0])
    j[ok, 3] = tips[ok]
    bones = j[:, 1:] - j[:, :-1]
    length = np.sqrt(np.einsum("fbk,fbk->fb", bones, bones))
    size = float(length[2].sum())
    if not size > 1e-3:
        return np.zeros(67)
    unit = bones / np.maximum(length, 1e-9)[..., None]
    prox = unit[1:, 0]
    mcp = angles(prox, _METACARPALS @ axes)
    pip_dip = angles(unit[:, :2].reshape(-1, 3), unit[:, 1:].reshape(-1, 3))
    curl = (j[:, 3] - j[:, 0]) @ axes[1] / size
    thumb_d = np.sqrt(((tips[1:] - tips[0]) ** 2).sum(axis=1)) / size
    flat = prox - np.outer(prox @ axes[1], axes[1])
    flat /= np.maximum(np.sqrt((flat * flat).sum(axis=1)), 1e-9)[:, None]
    spread = angles(flat[:-1], flat[1:])
    thumb = (unit[0] @ axes.T).ravel()
    flags = (hand.present & hand.extended).astype(np.float64)
    local_prox = (prox @ axes.T).ravel()
    local_tips = ((j[:, 3] - hand.palm_position) @ axes.T).ravel() / size
    out = np.concatenate(
        [mcp, pip_dip, curl, thumb_d, spread, thumb, flags, local_prox, local_tips]
    )
    return np.where(np.isfinite(out), out, 0.0)


def _varied_hands(seed: int) -> list[LeapHand]:
    """Synthetic hands of every gesture and off-set shape, turned, and spoilt the ways real
    frames are: left hands, a finger or a tip or a joint missing, zero-length bones, no
    middle finger, joints anywhere."""
    rng = np.random.default_rng(seed)
    cfg = SynthConfig(
        n_segments=30, offset_prob=0.3, pose_range_deg=60, no_hand_prob=0.0, drop_prob=0.0
    )
    hands = []
    for s in SyntheticLeap(cfg, rng).samples()[::2]:
        assert s.frame is not None
        h = s.frame.hands[0]
        k, f = rng.integers(8), rng.integers(5)
        if k == 0:
            h.type = "left"
        elif k == 1:
            h.present[f] = h.extended[f] = False
            h.tips[f] = h.joints[f] = np.nan
        elif k == 2:
            h.tips[f] = np.nan
        elif k == 3:
            h.joints[f, rng.integers(1, 5)] = np.nan
        elif k == 4:
            h.joints = rng.normal(0.0, 0.05, (5, 5, 3))
            h.tips = rng.normal(0.0, 0.05, (5, 3))
        elif k == 5:
            h.joints[:, 1:] = h.joints[:, 1:2]
        elif k == 6:
            h.joints[2] = np.nan
        hands.append(h)
    return hands


def test_shape_features_equal_the_plain_formulas_to_the_bit() -> None:
    """The run-time features are the plain formulas' to the last bit (the shipped model is
    trained on those; test_reproduces_the_shipped_model_bit_for_bit retrains it)."""
    hands = _varied_hands(11)
    assert len(hands) > 1000
    for h in hands:
        got, want = shape_features(h), _reference_shape_features(h)
        assert np.array_equal(got, want) and got.tobytes() == want.tobytes()


def _reference_predict_proba(model: GestureMLP, X: np.ndarray) -> np.ndarray:
    """Eqs. 1-4 as plain array formulas."""

    def sigmoid(x: np.ndarray) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-np.clip(x, -60.0, 60.0)))

    h = (np.asarray(X, float) - model.mean_) / model.scale_
    for w, b in zip(model.weights_[:-1], model.biases_[:-1], strict=True):
        h = sigmoid(h @ w + b)
    z = h @ model.weights_[-1] + model.biases_[-1]
    if z.shape[-1] == 1:
        p1 = sigmoid(z)
        return np.concatenate([1 - p1, p1], axis=-1)
    e = np.exp(z - z.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def test_forward_pass_is_the_plain_formulas_to_the_bit_and_scikit_learns() -> None:
    rng = np.random.default_rng(5)
    model = load_model()
    X = model.mean_ + model.scale_ * rng.normal(0.0, 3.0, (300, len(model.mean_)))
    for row in X:
        assert model.predict_proba(row).tobytes() == _reference_predict_proba(model, row).tobytes()
    assert model.predict_proba(X).tobytes() == _reference_predict_proba(model, X).tobytes()
    # and it is scikit-learn's network: three classes (softmax) and two (one logistic output)
    Xs = rng.normal(size=(400, 6))
    for y in (np.array(["a", "b", "c"])[rng.integers(0, 3, 400)], np.where(Xs[:, 0] > 0, "a", "b")):
        m = GestureMLP(hidden=(5, 4), max_iter=80).fit(Xs, y)
        np.testing.assert_allclose(
            m.predict_proba(Xs), m._sk.predict_proba((Xs - m.mean_) / m.scale_), atol=1e-12
        )
        for row in Xs[:20]:
            assert m.predict_proba(row).tobytes() == _reference_predict_proba(m, row).tobytes()


def test_one_frames_decision_is_the_rows_rule() -> None:
    """DecisionRule.candidate (the input's, once a frame) gives candidates' answer."""
    rng = np.random.default_rng(2)
    rules = (
        DecisionRule(),
        DecisionRule(min_confidence=0.85, reject_margin=0.3),
        DecisionRule(min_confidence=0.85, reject_needs_confidence=True, inert_min_confidence=0.5),
    )
    for classes in (("G1", "G2", REJECT), ("G1", "G2", "G3"), ("G5", "G1", REJECT)):
        for rule in rules:
            P = rng.dirichlet(np.ones(3) * 0.7, 500)
            P[:5] = 1 / 3  # ties
            k, conf = rule.candidates(P, classes)
            for p, kk, c in zip(P, k, conf, strict=True):
                assert rule.candidate(p, classes) == ((classes[kk] if kk >= 0 else None), c)


def test_tracking_failure_of_one_row_is_its_row_of_many() -> None:
    rng = np.random.default_rng(4)
    X = rng.uniform(0.0, 1.5, (3000, 67))
    X[:, 6:14] *= 0.4
    many = tracking_failure(X)
    assert 10 < many.sum() < 2990
    assert [bool(tracking_failure(x)) for x in X] == many.tolist()
    assert tracking_failure(X.reshape(30, 100, 67)).shape == (30, 100)


def test_leave_people_out_counts_its_fold_models_on_a_bar(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Nested, three people need 3 models without one person and 3 without two: a bar (shown
    on a terminal) counts them as they are fitted (the benchmark refits 78, minutes without a
    word otherwise), and is closed at the end, also when a fit fails."""
    import sparsectl.plugins.inputs.leap.training as training
    import sparsectl.progress

    bars: list[dict] = []

    class Bar:
        def __init__(self, total: int, desc: str) -> None:
            bars.append({"total": total, "desc": desc, "done": 0, "closed": False})

        def update(self, n: int = 1) -> None:
            bars[-1]["done"] += n

        def close(self) -> None:
            bars[-1]["closed"] = True

        def __enter__(self) -> Bar:
            return self

        def __exit__(self, *exc: object) -> None:
            self.close()

    for k, person in enumerate(("anna", "ben", "cleo")):
        _write(tmp_path / person / "point.json", _frames("G1", 0.4, k), "array")
        _write(tmp_path / person / "fist.json", _frames("G2", 0.4, 10 + k), "array")
    cfg = TrainConfig.model_validate({**SMALL, "classes": {"G1": ["point"], "G2": ["fist"]}})
    recs, info = collect_recordings([tmp_path], cfg)
    monkeypatch.setattr(sparsectl.progress, "progress", lambda total, desc: Bar(total, desc))
    res = leave_people_out(recs, cfg, info["features"])
    assert res["folds"] == 3
    assert bars == [{"total": 6, "desc": "leave-people-out fold models", "done": 6, "closed": True}]

    def interrupted(*args: object, **kw: object) -> GestureMLP:
        raise KeyboardInterrupt

    monkeypatch.setattr(training, "fit_model", interrupted)
    with pytest.raises(KeyboardInterrupt):
        leave_people_out(recs, cfg, info["features"])
    assert bars[-1]["closed"] and bars[-1]["done"] == 0
