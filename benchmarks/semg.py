"""sEMG decoder speed (issue 7): per-increment latency, offline throughput, decision delay.

    .venv/bin/python benchmarks/semg.py --json

Trains each classifier on a seeded synthetic 8-channel recording at 1 kHz (64 ms windows, 16 ms
increments, seed 003), then measures on a held-out synthetic session:

- ``increment_ms``: feature extraction + classification + voting for one increment through
  :class:`OnlineDecoder.push` (16 new samples x 8 channels), p50 / p99 / max over all increments;
- ``offline_windows_per_s``: features + classification of every held-out window in one batch;
- ``decision_delay_s``: from each cue change to the first post-processed decision equal to it
  (includes the muscles' simulated onset delay, 50-230 ms, and rise, 80 ms);
- ``decoder_delay_s``: the same on a session whose muscles switch at the cue: the recogniser's
  own delay (window filling + vote + compute), what seed 003's 300 ms budget is about.
Goals: p99 < 1 ms, >= 10,000 windows/s, delay within 300 ms.

``cross_session`` (issue 16; skipped with a reason when ../shared/data or LibEMG is absent):
train on session 1, test on session 2 for each of the six people of
``../shared/data/emg_uci_gestures_two_sessions`` (configs/semg_uci_cross_session.yaml: 200 ms
windows, 50 ms increments), for every candidate decoder (LDA, SVM, AdaBoost-SVM x Hudgins,
Hudgins+AR, LS4, TD-PSD); the leave-one-subject-out choice (for each person, the candidate best
on the other five); LibEMG's standard feature groups x classifiers on the same windows. Goals:
the shipped default >= 0.95 and >= LibEMG's best; AdaBoost-SVM >= LDA.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from sparsectl.plugins.inputs.semg.decoder import DecoderConfig, EmgDecoder
from sparsectl.plugins.inputs.semg.evaluation import decision_delays, offline_throughput, stream
from sparsectl.plugins.inputs.semg.features import FEATURE_SETS, auto_thresholds
from sparsectl.plugins.inputs.semg.online import OnlineDecoder
from sparsectl.plugins.inputs.semg.sources import SyntheticSourceConfig, load_file, synthesize


def run(classifier: str, n_channels: int, seed: int) -> dict[str, object]:
    train = synthesize(
        SyntheticSourceConfig(n_channels=n_channels, repetitions=3), np.random.default_rng(seed)
    )
    test = synthesize(
        SyntheticSourceConfig(n_channels=n_channels, repetitions=2),
        np.random.default_rng(seed + 1),
    )
    cfg = DecoderConfig(classifier=classifier)
    t0 = time.perf_counter()
    dec = EmgDecoder(cfg).fit(train, rng=np.random.default_rng(seed))
    fit_s = time.perf_counter() - t0
    # per increment, as the live plugin calls it: push one increment of new samples
    online = OnlineDecoder(dec)
    step = online.step
    lat = []
    cpu = []
    x = test.data
    for start in range(0, x.shape[0] - step, step):
        s, c = time.perf_counter(), time.thread_time()
        online.push(x[start : start + step], (start + step - 1) / test.fs)
        lat.append(time.perf_counter() - s)
        cpu.append(time.thread_time() - c)
    lat_ms = np.asarray(lat[10:]) * 1e3  # the first pushes only fill the window
    cpu_ms = np.asarray(cpu[10:]) * 1e3
    n_windows, best, best_cpu = offline_throughput(dec, test)
    t, decided, _raw, truth, _c = stream(dec, test)
    delays = decision_delays(t, decided, t, list(truth))
    # the recogniser's own delay: muscles that switch at the cue (no onset delay, 5 ms rise)
    abrupt = synthesize(
        SyntheticSourceConfig(
            n_channels=n_channels, repetitions=2, onset_delay_s=(0.0, 0.0), rise_s=0.005
        ),
        np.random.default_rng(seed + 2),
    )
    ta, da, _r, tra, _c = stream(dec, abrupt)
    own = decision_delays(ta, da, ta, list(tra))
    return {
        "classifier": classifier,
        "n_channels": n_channels,
        "fit_s": round(fit_s, 3),
        "train_info": {
            k: v
            for k, v in dec.train_info_.items()
            if k in ("windows", "n_components", "n_rejected", "n_support_rows", "n_support")
        },
        "increment_ms": {
            "p50": float(np.percentile(lat_ms, 50)),
            "p99": float(np.percentile(lat_ms, 99)),
            "max": float(lat_ms.max()),
            "n": int(lat_ms.size),
        },
        # CPU time of this thread: what the increment costs without other processes' preemption
        "increment_cpu_ms": {
            "p50": float(np.percentile(cpu_ms, 50)),
            "p99": float(np.percentile(cpu_ms, 99)),
            "max": float(cpu_ms.max()),
        },
        "offline_windows_per_s": float(n_windows / best),
        "offline_windows_per_cpu_s": float(n_windows / max(best_cpu, 1e-9)),
        "decision_delay_s": {
            "mean": float(np.mean(delays)),
            "p50": float(np.median(delays)),
            "max": float(np.max(delays)),
            "n": len(delays),
        },
        "decoder_delay_s": {
            "mean": float(np.mean(own)),
            "p50": float(np.median(own)),
            "max": float(np.max(own)),
            "n": len(own),
        },
        "goals": {
            "increment_p99_under_1ms": bool(np.percentile(lat_ms, 99) < 1.0),
            "increment_cpu_p99_under_1ms": bool(np.percentile(cpu_ms, 99) < 1.0),
            "throughput_10k": bool(n_windows / best >= 10_000),
            "throughput_10k_cpu": bool(n_windows / max(best_cpu, 1e-9) >= 10_000),
            "delay_mean_within_300ms": bool(np.mean(delays) <= 0.3),
            "decoder_delay_max_within_300ms": bool(np.max(own) <= 0.3),
        },
    }


# ----------------------------------------------------------------------------- cross-session

UCI_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "semg_uci_cross_session.yaml"
"""The source, windows (200 ms / 50 ms) and split (train session 1, test session 2) measured."""

CANDIDATES = [
    (clf, fset)
    for fset in ("hudgins", "hudgins-ar", "ls4", "tdpsd")
    for clf in ("lda", "svm", "adaboost-svm")
]
"""Decoders the shipped default is chosen from (leave one subject out)."""

LIBEMG_GROUPS = ("HTD", "LS4", "LS9", "TDPSD", "TDAR")
LIBEMG_MODELS = ("LDA", "SVM", "KNN", "RF")


def _uci_recording() -> tuple[Any, Any, Any]:
    from sparsectl import config as cfgmod

    run = cfgmod.load(str(UCI_CONFIG))
    section = run.input
    return load_file(section.source), section.decoder, section.evaluation


def _decoder_config(base: DecoderConfig, clf: str, fset: str) -> DecoderConfig:
    data = base.model_dump(exclude={"features"})
    return DecoderConfig.model_validate({**data, "classifier": clf, "feature_set": fset})


def _loso_choice(table: dict[str, list[float]], subjects: list[str]) -> list[dict[str, Any]]:
    """For each subject: the candidate with the best mean over the *other* subjects, and what
    it scores on this one (the honest estimate of choosing a default for a new person)."""
    out = []
    for k, s in enumerate(subjects):
        others = {
            name: np.mean([a for j, a in enumerate(v) if j != k]) for name, v in table.items()
        }
        best = max(sorted(others), key=lambda name: others[name])
        out.append({"subject": s, "chosen": best, "accuracy": table[best][k]})
    return out


def libemg_side(folds: list[Any], base: DecoderConfig) -> dict[str, Any]:
    """LibEMG's standard feature groups x classifiers on the same windows (its own feature code,
    StandardScaler fitted on training, scikit-learn models as LibEMG's EMGClassifier makes
    them). HTD with SSC_threshold = eps^2, eps the noise threshold our decoder learns (the
    textbook Hudgins SSC; LibEMG's default 0 counts every held sample)."""
    fe_mod = _libemg_feature_extractor()
    if isinstance(fe_mod, str):
        return {"skipped": fe_mod}
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    models = {
        "LDA": lambda: LinearDiscriminantAnalysis(),
        "SVM": lambda: SVC(kernel="linear", probability=True, random_state=0),
        "KNN": lambda: KNeighborsClassifier(n_neighbors=5),
        "RF": lambda: RandomForestClassifier(random_state=0),
    }
    fe = fe_mod.FeatureExtractor()
    acc: dict[str, list[float]] = {}
    for _name, train, test in folds:
        dec = EmgDecoder(base)
        Wtr, _r, wtr = dec.windows(train)
        Wte, _r, wte = dec.windows(test)
        ktr, kte = wtr.steady & wtr.finite, wte.steady & wte.finite
        eps = auto_thresholds(Wtr[ktr], base.threshold_factor)
        params = {"SSC_threshold": float(np.mean(eps) ** 2)}
        # LibEMG windows are (windows, channels, samples)
        Ltr, Lte = np.swapaxes(Wtr[ktr], 1, 2), np.swapaxes(Wte[kte], 1, 2)
        for group in LIBEMG_GROUPS:
            feats = fe.get_feature_groups()[group]
            Ftr = fe.extract_features(feats, Ltr, params, array=True)
            Fte = fe.extract_features(feats, Lte, params, array=True)
            Ftr, Fte = np.nan_to_num(Ftr), np.nan_to_num(Fte)
            scaler = StandardScaler().fit(Ftr)
            for m, make in models.items():
                clf = make().fit(scaler.transform(Ftr), wtr.labels[ktr])
                a = float(np.mean(clf.predict(scaler.transform(Fte)) == wte.labels[kte]))
                acc.setdefault(f"{group}+{m}", []).append(a)
    means = {k: float(np.mean(v)) for k, v in acc.items()}
    best = max(sorted(means), key=lambda k: means[k])
    return {
        "version": fe_mod.__libemg_version__,
        "per_subject": acc,
        "mean": means,
        "best": {"pipeline": best, "mean_accuracy": means[best]},
    }


def _libemg_feature_extractor() -> Any:
    """LibEMG's feature module, or why it is not available. Its package __init__ imports the
    GUI and device streamers (dearpygui, pygame, bleak, ...); only the feature code is needed,
    so that one module is loaded from the installed package."""
    import importlib.metadata
    import importlib.util

    spec = importlib.util.find_spec("libemg")
    if spec is None or not spec.submodule_search_locations:
        return "LibEMG is not installed (pip install libemg): its side is skipped"
    path = Path(list(spec.submodule_search_locations)[0]) / "feature_extractor.py"
    mod_spec = importlib.util.spec_from_file_location("libemg_feature_extractor", path)
    if mod_spec is None or mod_spec.loader is None:
        return f"LibEMG's {path} cannot be loaded: its side is skipped"
    mod = importlib.util.module_from_spec(mod_spec)
    try:
        mod_spec.loader.exec_module(mod)
    except ImportError as exc:
        return f"LibEMG's feature code needs {exc.name} ({exc}): its side is skipped"
    mod.__libemg_version__ = importlib.metadata.version("libemg")
    return mod


def cross_session() -> dict[str, Any]:
    """Train session 1, test session 2 for each of the six shared people: every candidate,
    the leave-one-subject-out choice of the default, AdaBoost-SVM vs LDA, LibEMG alongside."""
    from sparsectl.plugins.inputs.semg.evaluation import folds, score

    if not UCI_CONFIG.is_file():
        return {"skipped": f"{UCI_CONFIG} not found"}
    try:
        rec, base, split_cfg = _uci_recording()
    except (OSError, ValueError) as exc:
        return {"skipped": f"the two-session data cannot be read: {exc}"}
    fold_list = folds(rec, split_cfg)
    subjects = [name for name, _tr, _te in fold_list]
    table: dict[str, list[float]] = {}
    for clf, fset in CANDIDATES:
        cfg = _decoder_config(base, clf, fset)
        accs = []
        for _name, train, test in fold_list:
            dec = EmgDecoder(cfg).fit(train, rng=np.random.default_rng(0))
            accs.append(score(dec, test)[0])
        table[f"{clf}+{fset}"] = accs
    default = DecoderConfig()
    fset = next(k for k, v in FEATURE_SETS.items() if list(v) == default.features)
    default_name = f"{default.classifier}+{fset}"
    means = {k: float(np.mean(v)) for k, v in table.items()}
    loso = _loso_choice(table, subjects)
    lib = libemg_side(fold_list, base)
    goals = {
        "default_mean_at_least_0.95": means.get(default_name, 0.0) >= 0.95,
        # on the seed's features (the comparison) and on the default's
        "adaboost_svm_at_least_lda_hudgins": means["adaboost-svm+hudgins"] >= means["lda+hudgins"],
        f"adaboost_svm_at_least_lda_{fset}": means[f"adaboost-svm+{fset}"] >= means[f"lda+{fset}"],
    }
    if "best" in lib:
        goals["default_at_least_libemg_best"] = (
            means.get(default_name, 0.0) >= lib["best"]["mean_accuracy"]
        )
    return {
        "data": rec.meta["notes"],
        "subjects": subjects,
        "windows_ms": [base.window_ms, base.increment_ms],
        "per_subject": table,
        "mean": means,
        "loso_choice": loso,
        "loso_mean": float(np.mean([c["accuracy"] for c in loso])),
        "default": {"decoder": default_name, "mean_accuracy": means.get(default_name)},
        "libemg": lib,
        "goals": goals,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print JSON only")
    p.add_argument("--channels", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--classifiers", default="adaboost-svm,svm,lda")
    p.add_argument("--no-speed", action="store_true", help="skip the speed measurements")
    p.add_argument(
        "--no-cross-session", action="store_true", help="skip the two-session accuracy part"
    )
    args = p.parse_args()
    out: dict[str, Any] = {"benchmark": "semg", "load_average": os.getloadavg()}
    if not args.no_speed:
        out["results"] = [run(c, args.channels, args.seed) for c in args.classifiers.split(",")]
    if not args.no_cross_session:
        out["cross_session"] = cross_session()
    print(json.dumps(out, indent=None if args.json else 1))


if __name__ == "__main__":
    main()
