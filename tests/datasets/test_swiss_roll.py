"""The ``swiss-roll`` data set (seed 000's Table I): the roll and its short circuits drawn from
the run's seed, the rules the short circuits follow, and the Table I figures of a fit on it."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from sparsectl.plugins.datasets.swiss_roll import (
    LAYER_GAP,
    TABLE1_K,
    SwissRollDataset,
    short_circuited_roll,
    swiss_roll,
)
from sparsectl.plugins.embedders._graph import graph_edges
from sparsectl.plugins.embedders.isomap import BPIsomapEmbedder, IsomapEmbedder
from sparsectl.plugins.embedders.metrics import ground_truth_error, ground_truth_report
from sparsectl.plugins.embedders.pca import PCAEmbedder
from sparsectl.testing import run_config


def _same_graph(a, b) -> bool:
    ea, la = graph_edges(a)
    eb, lb = graph_edges(b)
    return bool(np.array_equal(ea, eb) and np.array_equal(la, lb))


def test_the_run_seed_draws_the_benchmark_roll() -> None:
    """Seed s of a run is the roll and the short circuits of Table I's seed s (the generator the
    benchmark's table1_setting uses), and the seeds differ."""
    rolls = {}
    for seed in (0, 3):
        seq = SwissRollDataset({}, seed=seed).load()
        X, U, _, Gb, bad = short_circuited_roll(seed)
        assert np.array_equal(seq.poses, X) and np.array_equal(seq.meta["intrinsic"], U)
        assert np.array_equal(seq.meta["short_circuits"], bad) and bad.shape == (3, 2)
        assert _same_graph(seq.meta["neighbourhood_graph"], Gb)
        assert seq.mask.all() and seq.feature_names == ("x", "y", "z")
        rolls[seed] = seq
    assert rolls[0].content_hash() != rolls[3].content_hash()
    again = SwissRollDataset({}, seed=3).load()
    assert again.content_hash() == rolls[3].content_hash()


def test_short_circuits_follow_table1s_rules() -> None:
    X, U, G, Gb, bad = short_circuited_roll(5)
    extent = float(np.hypot(np.ptp(U[:, 0]), np.ptp(U[:, 1])))
    geo = np.linalg.norm(U[bad[:, 0]] - U[bad[:, 1]], axis=1)
    euc = np.linalg.norm(X[bad[:, 0]] - X[bad[:, 1]], axis=1)
    assert (geo >= 0.5 * extent).all() and (euc <= 1.5 * LAYER_GAP).all()
    clean = {tuple(e) for e in graph_edges(G)[0].tolist()}
    noisy, lengths = graph_edges(Gb)
    added = {tuple(e) for e in noisy.tolist()} - clean
    assert added == {tuple(e) for e in bad.tolist()}  # only the short circuits were added
    by_edge = dict(zip(map(tuple, noisy.tolist()), lengths, strict=True))
    assert [by_edge[tuple(e)] for e in bad.tolist()] == pytest.approx(euc)
    # non-adjacent: no shared vertex, no shared neighbour in the clean graph
    ends = [set(e) | set(G[e[0]].indices) | set(G[e[1]].indices) for e in bad.tolist()]
    assert all(not (ends[a] & ends[b]) for a in range(3) for b in range(a + 1, 3))
    # the sheet coordinates are distances along the roll: neighbours on the sheet are as far
    # apart in space (to second order), across the roll's gap they are not
    edges, length = graph_edges(G)
    along = np.linalg.norm(U[edges[:, 0]] - U[edges[:, 1]], axis=1)
    assert np.max(along / length) < 1.05
    clean_run = SwissRollDataset({"short_circuits": 0}, seed=5).load()
    assert clean_run.meta["short_circuits"].shape == (0, 2)
    assert _same_graph(clean_run.meta["neighbourhood_graph"], G)


def test_parameter_sampling_and_noise_are_the_rolls_of_swiss_roll() -> None:
    seq = SwissRollDataset({"points": 300, "sampling": "parameter", "noise": 0.1}, seed=2).load()
    X, U = swiss_roll(300, seed=2, noise=0.1, sampling="parameter")
    assert np.array_equal(seq.poses, X) and np.array_equal(seq.meta["intrinsic"], U)


def test_ground_truth_report_gives_table1s_figures() -> None:
    """Seed 0 of Table I: the short circuits make Isomap's error far above the clean graph's,
    BP-Isomap removes exactly them and is back at clean Isomap's (benchmark: 178x on seed 0)."""
    data = SwissRollDataset({}, seed=0).load()
    clean = SwissRollDataset({"short_circuits": 0}, seed=0).load()
    graph = data.meta["neighbourhood_graph"]
    truth = pdist(data.meta["intrinsic"])
    fits = {
        "noisy": (IsomapEmbedder(n_neighbors=TABLE1_K).fit(data.poses, graph=graph), data),
        "clean": (
            IsomapEmbedder(n_neighbors=TABLE1_K).fit(
                clean.poses, graph=clean.meta["neighbourhood_graph"]
            ),
            clean,
        ),
        "bp": (
            BPIsomapEmbedder(n_neighbors=TABLE1_K, bp_seed=0).fit(data.poses, graph=graph),
            data,
        ),
    }
    reports = {
        name: ground_truth_report(est.embedding_, seq, est.removed_edges_)
        for name, (est, seq) in fits.items()
    }
    for name, (est, _) in fits.items():
        assert reports[name]["ground_truth_error"] == ground_truth_error(est.embedding_, truth)
    assert reports["noisy"]["ground_truth_error"] > 100 * reports["clean"]["ground_truth_error"]
    assert reports["bp"]["ground_truth_error"] == pytest.approx(
        reports["clean"]["ground_truth_error"], rel=1e-6
    )
    assert reports["bp"] | {"ground_truth_error": 0} == {
        "ground_truth_error": 0,
        "short_circuits": 3,
        "short_circuits_removed": 3,
        "genuine_edges_removed": 0,
    }
    assert reports["noisy"]["short_circuits_removed"] == 0
    # masked frames: the embedding covers the valid frames, the removed edges index them
    keep = np.ones(len(data), bool)
    keep[:10] = False
    masked = type(data)(data.poses, data.times, mask=keep, meta=data.meta)
    pca = PCAEmbedder().fit(data.poses[keep])
    report = ground_truth_report(pca.embedding_, masked)
    assert report == {
        "ground_truth_error": ground_truth_error(
            pca.embedding_, pdist(data.meta["intrinsic"][keep])
        )
    }
    assert ground_truth_report(pca.embedding_, type(data)(data.poses, data.times)) == {}


def test_a_run_on_the_roll_reports_its_short_circuits() -> None:
    result = run_config(
        {
            "loop": {"duration_s": 0.1},
            "dataset": {"type": "swiss-roll", "points": 400},
            "embedder": {"type": "pca"},
            "seed": 4,
        },
        SwissRollDataset,
    )
    assert result.status == "ok", result.metrics.get("error")
    _, _, _, _, bad = short_circuited_roll(4, n=400)
    assert result.metrics["dataset"]["short_circuits"] == bad.tolist()
    assert result.metrics["dataset"]["frames"] == 400


def test_a_table1_run_reports_the_benchmarks_error() -> None:
    """A run of the Table I sweep's point 'isomap' on seed 1 reports what the benchmark computes
    for that seed: the error of Isomap on the corrupted graph against the true geodesics."""
    result = run_config(
        {
            "loop": {"duration_s": 0.1},
            "dataset": {"type": "swiss-roll"},
            "embedder": {"type": "isomap", "n_neighbors": TABLE1_K},
            "seed": 1,
        },
        SwissRollDataset,
    )
    assert result.status == "ok", result.metrics.get("error")
    data = SwissRollDataset({}, seed=1).load()
    est = IsomapEmbedder(n_neighbors=TABLE1_K).fit(
        data.poses, graph=data.meta["neighbourhood_graph"]
    )
    expected = ground_truth_error(est.embedding_, pdist(data.meta["intrinsic"]))
    assert result.metrics["embedder"]["ground_truth_error"] == pytest.approx(expected, rel=1e-9)
    assert result.metrics["embedder"]["short_circuits_removed"] == 0
