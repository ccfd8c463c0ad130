"""The decoder: held-out accuracy (synthetic and the real Myo recording), saving and refusing
models, electrode problems -> hold, voting and rejection, decision delay."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydantic import ValidationError

from sparsectl.plugins.inputs.semg.decoder import DecoderConfig, EmgDecoder, ModelMismatchError
from sparsectl.plugins.inputs.semg.evaluation import (
    SplitConfig,
    confusion,
    decision_delays,
    evaluate,
    per_class,
    split,
)
from sparsectl.plugins.inputs.semg.features import HUDGINS
from sparsectl.plugins.inputs.semg.online import OnlineDecoder, PostProcessor
from sparsectl.plugins.inputs.semg.sources import (
    FileSourceConfig,
    SyntheticSourceConfig,
    load_file,
    synthesize,
)

SEED = DecoderConfig(classifier="adaboost-svm", features=list(HUDGINS), max_train_windows=2000)
"""Seed 003's decoder (Hudgins features, AdaBoost-SVM): what these tests are about."""


@pytest.fixture(scope="module")
def sessions():
    """Two synthetic sessions (different seeds: other drift, mixes and variability)."""
    train = synthesize(SyntheticSourceConfig(repetitions=3), np.random.default_rng(11))
    test = synthesize(SyntheticSourceConfig(repetitions=2), np.random.default_rng(12))
    return train, test


@pytest.fixture(scope="module")
def trained(sessions):
    cfg = DecoderConfig(classifier="adaboost-svm", features=list(HUDGINS), max_train_windows=2000)
    return EmgDecoder(cfg).fit(sessions[0], rng=np.random.default_rng(0))


def steady_accuracy(dec, rec):
    proba, ws = dec.predict_proba(rec)
    pred = np.asarray(dec.classes_)[proba.argmax(axis=1)]
    return float(np.mean(pred[ws.steady] == ws.labels[ws.steady]))


def test_adaboost_svm_on_a_held_out_synthetic_repetition():
    # the issue's protocol on synthetic data: one session, the last repetition held out, 200 ms
    # windows. Over seeds 300-309 this gives mean 99.1 %, min 97.5 % (docs/semg.md); seed 302:
    rec = synthesize(SyntheticSourceConfig(repetitions=4), np.random.default_rng(302))
    train, test = split(rec, SplitConfig(by="repetition", test=[3]))
    cfg = SEED.model_copy(update={"window_ms": 200.0})
    dec = EmgDecoder(cfg).fit(train, rng=np.random.default_rng(0))
    assert dec.classes_ == ("close", "open", "pinch", "relax")
    assert steady_accuracy(dec, test) >= 0.98


def test_adaboost_svm_on_another_synthetic_session(trained, sessions):
    # across sessions (other drift, mixes and levels) at 64 ms the task is harder: over ten
    # session pairs the mean is 98.3 %, the worst 94.9 % (docs/semg.md)
    assert trained.train_info_["n_components"] >= 1
    assert steady_accuracy(trained, sessions[1]) >= 0.95


def test_baselines_train_and_are_reported(sessions):
    for clf in ("lda", "svm"):
        cfg = DecoderConfig(classifier=clf, features=list(HUDGINS), max_train_windows=1500)
        dec = EmgDecoder(cfg).fit(sessions[0])
        # both are reasonable on this data; the issue asks for them beside AdaBoost-SVM
        assert steady_accuracy(dec, sessions[1]) > 0.9


def test_real_myo_recording_train_trials_1_4_test_5_6(shared_data):
    rec = load_file(FileSourceConfig(path=str(shared_data / "emg_myo_one_subject"), fs=200.0))
    train, test = split(rec, SplitConfig(by="trial", test=[5, 6]))
    assert set(test.trial.tolist()) == {5, 6} and set(train.trial.tolist()) == {1, 2, 3, 4}
    cfg = SEED.model_copy(update={"window_ms": 200.0, "increment_ms": 16.0, "transient_ms": 0.0})
    res = evaluate(cfg, train, test, rng=np.random.default_rng(0))
    assert res["classes"] == [
        "Hand_Close",
        "Hand_Open",
        "No_Motion",
        "Wrist_Extension",
        "Wrist_Flexion",
    ]
    assert res["window_accuracy"] >= 0.97  # the issue's goal at 200 ms windows
    assert all(pr["recall"] > 0.9 for pr in res["per_class"].values())
    assert res["decision_delay_s"]["n"] > 0


def test_confusion_and_per_class_by_hand():
    truth = np.array(["a", "a", "b", "b", "b"])
    pred = np.array(["a", "b", "b", "b", "a"])
    cm = confusion(truth, pred, ("a", "b"))
    assert cm.tolist() == [[1, 1], [1, 2]]
    pr = per_class(cm, ("a", "b"))
    assert pr["a"] == {"precision": 0.5, "recall": 0.5, "support": 2}
    assert pr["b"]["precision"] == pytest.approx(2 / 3) and pr["b"]["recall"] == pytest.approx(
        2 / 3
    )


def test_split_by_repetition_and_time(sessions):
    rec = sessions[0]
    tr, te = split(rec, SplitConfig(by="repetition", test=[2]))
    assert set(te.repetition.tolist()) == {2} and 2 not in set(tr.repetition.tolist())
    tr, te = split(rec, SplitConfig(by="time", test_fraction=0.25))
    assert te.data.shape[0] == pytest.approx(0.25 * rec.data.shape[0], abs=1)
    assert set(te.segment.tolist()).isdisjoint(tr.segment.tolist())
    with pytest.raises(ValueError, match=r"no trial \[9\]"):
        split(rec, SplitConfig(by="trial", test=[9]))


def test_save_load_round_trip_and_refusals(trained, sessions, tmp_path):
    path = tmp_path / "m.npz"
    trained.save(path)
    again = EmgDecoder.load(path, expect=trained.config)
    probe = sessions[1].select(np.arange(sessions[1].data.shape[0]) < 20000)
    p1, _ = trained.predict_proba(probe)
    p2, _ = again.predict_proba(probe)
    np.testing.assert_allclose(p1, p2)
    # another feature set in the config than in the model: refused, saying what differs
    other = DecoderConfig(features=["mav", "wl", "rms"])
    with pytest.raises(ModelMismatchError, match="features"):
        EmgDecoder.load(path, expect=other)
    # post-processing may change without retraining
    looser = trained.config.model_copy(update={"vote_n": 9, "reject_below": 0.2})
    assert EmgDecoder.load(path, expect=looser).config.vote_n == 9
    # a file from another format version is refused with a clear message
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(str(arrays.pop("__meta__")))
    meta["format_version"] = 99
    bad = tmp_path / "future.npz"
    np.savez(bad, __meta__=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ModelMismatchError, match="format version 99.*retrain"):
        EmgDecoder.load(bad)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ModelMismatchError, match="not a sparsectl sEMG decoder"):
        EmgDecoder.load(junk)


def test_stream_with_other_channel_count_or_rate_is_refused(trained):
    rec = synthesize(SyntheticSourceConfig(n_channels=6, repetitions=1), np.random.default_rng(0))
    with pytest.raises(ModelMismatchError, match="6 channels.*trained on 4"):
        trained.predict_proba(rec)


def _online_on(trained, sessions, seconds=12.0):
    rec = sessions[1]
    n = int(seconds * rec.fs)
    return OnlineDecoder(trained), rec.data[:n].copy(), rec.fs


def _run(online, x, fs, step=16):
    out = []
    for s in range(0, len(x), step):
        out += online.push(x[s : s + step], (s + min(step, len(x) - s) - 1) / fs)
    return out


def test_nan_flat_and_saturated_channels_mean_hold(trained, sessions):
    online, x, fs = _online_on(trained, sessions)
    a, b = int(6.0 * fs), int(7.0 * fs)  # inside the first hold (close)
    clean = _run(online, x, fs)
    assert all(r.issue is None for r in clean)
    bad = x.copy()
    bad[a:b, 1] = np.nan
    bad[a + 100, 2] = np.inf
    online.reset()
    res = _run(online, bad, fs)
    hit = [r for r in res if a / fs <= r.t < b / fs]
    assert hit and all(r.issue == "nonfinite" and r.label is None for r in hit[4:])
    after = [r for r in res if r.t > b / fs + 0.5]
    assert after and all(r.issue is None for r in after)  # recovers once the NaNs are gone
    flat = x.copy()
    flat[a:b, 0] = 0.0  # electrode off
    online.reset()
    res = _run(online, flat, fs)
    assert {r.issue for r in res if a / fs + 0.07 <= r.t < b / fs} == {"flat"}
    sat = x.copy()
    sat[a:b, 1] = np.sign(sat[a:b, 1]) * trained.rail_[1]  # clipped at the rail
    online.reset()
    res = _run(online, sat, fs)
    assert {r.issue for r in res if a / fs + 0.07 <= r.t < b / fs} == {"saturated"}
    assert online.issues["saturated"] > 0
    # a contraction stronger than any in training is not saturation by itself
    loud = x.copy()
    loud[a:b] *= 3.0
    online.reset()
    assert all(r.issue is None for r in _run(online, loud, fs))
    online.reset()
    (r,) = online.push(np.zeros((16, 3)), 0.0)
    assert r.issue == "channels" and r.label is None


def test_known_rail_level(trained, sessions, tmp_path):
    trained.save(tmp_path / "m.npz")
    rail = 2e-3  # volts
    cfg = trained.config.model_copy(update={"saturation_level": rail})
    dec = EmgDecoder.load(tmp_path / "m.npz", expect=cfg)
    online, x, fs = _online_on(dec, sessions)
    a, b = int(6.0 * fs), int(7.0 * fs)
    x[a:b, 3] = np.clip(20 * x[a:b, 3], -rail, rail)  # an amplifier clipping at +/- 2 mV
    res = _run(online, x, fs)
    assert {r.issue for r in res if a / fs + 0.07 <= r.t < b / fs} == {"saturated"}


def test_post_processor_votes_and_rejects():
    pp = PostProcessor(n=3, reject_below=0.6)
    assert pp.update("close", 0.9) == ("close", 0.9)
    assert pp.update("open", 0.8)[0] == "open"  # tie 1:1, the most recent wins
    assert pp.update("close", 0.7) == ("close", pytest.approx(0.8))  # 2 of 3, mean score
    # too unsure: a vote for no motion; open, close, none tie and the most recent wins
    assert pp.update("close", 0.5) == (None, 0.0)
    assert pp.update("close", 0.95) == ("close", pytest.approx(0.825))  # close .7 and .95
    pp.reset()
    assert pp.update("open", 0.55) == (None, 0.0)


def test_decision_delay_within_the_seeds_300_ms(trained):
    # The seed's budget is the recogniser's own delay: with muscles that switch at the cue
    # (no onset delay, 5 ms rise) what is left is the window filling and the vote.
    cfg = SyntheticSourceConfig(repetitions=1, onset_delay_s=(0.0, 0.0), rise_s=0.005)
    rec = synthesize(cfg, np.random.default_rng(21))
    online = OnlineDecoder(trained)
    res = _run(online, rec.data, rec.fs)
    t = np.array([r.t for r in res])
    truth = rec.labels[np.round(t * rec.fs).astype(int)]
    delays = decision_delays(t, [r.label for r in res], t, list(truth))
    assert len(delays) == 6  # close, relax, open, relax, pinch, relax
    # at least the window must fill past the change (about half of a 64 ms window)
    assert 0.02 < np.mean(delays) <= 0.3 and np.max(delays) <= 0.3


def test_decision_delay_with_simulated_muscle_onset(trained, sessions):
    # from the cue, the simulated muscles add 50-230 ms onset and an 80 ms rise or fall
    online, x, fs = _online_on(trained, sessions, seconds=17.0)
    res = _run(online, x, fs)
    t = np.array([r.t for r in res])
    truth = sessions[1].labels[np.round(t * fs).astype(int)]
    delays = decision_delays(t, [r.label for r in res], t, list(truth))
    assert len(delays) == 2  # cue changes at 5 s (close) and 12 s (relax)
    assert 0.1 < np.mean(delays) < 0.6


def test_decision_delays_by_hand():
    t = np.arange(10) * 0.1
    truth = ["a"] * 5 + ["b"] * 5
    decided = ["a", "a", "a", "a", "a", "a", None, "b", "b", "b"]
    # only changes count (the first label is no change): b starts at 0.5 s, decided at 0.7 s
    assert decision_delays(t, decided, t, truth, min_hold_s=0.2) == pytest.approx([0.2])
    assert decision_delays(t, decided, t, truth, min_hold_s=0.6) == []  # b lasts 0.4 s


def test_config_rejects_bad_values():
    with pytest.raises(ValidationError, match="increment_ms"):
        DecoderConfig(window_ms=10, increment_ms=20)
    with pytest.raises(ValidationError):
        DecoderConfig(features=["mav", "fft"])
    with pytest.raises(ValidationError, match="sigma_ini"):
        DecoderConfig(sigma_ini=0.1, sigma_min=0.2)
    with pytest.raises(ValidationError):
        DecoderConfig(reject_below=1.5)


def test_online_equals_offline_with_filters_and_odd_block_sizes(sessions):
    # the same causal band-pass + notch offline (whole recording) and online (blocks of 7
    # samples): the same windows, the same features, the same decisions
    rec = sessions[0].select(np.arange(sessions[0].data.shape[0]) < 15000)
    cfg = DecoderConfig(band_hz=(20.0, 450.0), notch_hz=50.0, classifier="lda")
    dec = EmgDecoder(cfg).fit(rec)
    proba, ws = dec.predict_proba(rec)
    online = OnlineDecoder(dec)
    res = []
    for s in range(0, rec.data.shape[0], 7):
        block = rec.data[s : s + 7]
        res += online.push(block, (s + len(block) - 1) / rec.fs)
    assert len(res) == len(ws.t_end)
    np.testing.assert_allclose([r.t for r in res], ws.t_end)
    np.testing.assert_allclose(
        np.array([r.features for r in res]), ws.features, rtol=1e-9, atol=1e-12
    )
    np.testing.assert_allclose(np.array([r.proba for r in res]), proba, rtol=1e-9, atol=1e-12)
