"""Segments in the embedders, bridging by a minimum spanning forest, BP's stopping rule and the
`sparsectl embed` options (--set, --out, --no-metrics, the bridge report)."""

from __future__ import annotations

import argparse
import csv
import json

import numpy as np
import pytest
from embedders_data import add_adjacent_bad_links, embed_config, swiss_roll

from sparsectl.plugins.embedders._base import temporal_runs
from sparsectl.plugins.embedders._graph import connect_components, knn_graph
from sparsectl.plugins.embedders.bp import BPDenoiser
from sparsectl.plugins.embedders.command import _strips, run
from sparsectl.plugins.embedders.isomap import IsomapEmbedder, WindowedIsomapEmbedder


def _reference_bridges(X: np.ndarray, labels: np.ndarray) -> tuple[float, set]:
    """Brute force: closest pair of every pair of components, then scipy's minimum spanning
    tree over the components."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import minimum_spanning_tree
    from scipy.spatial.distance import cdist

    c = int(labels.max()) + 1
    W = np.zeros((c, c))
    pair = {}
    for a in range(c):
        for b in range(a + 1, c):
            ia, ib = np.flatnonzero(labels == a), np.flatnonzero(labels == b)
            D = cdist(X[ia], X[ib])
            r, s = np.unravel_index(np.argmin(D), D.shape)
            W[a, b] = D[r, s]
            i, j = int(ia[r]), int(ib[s])
            pair[(a, b)] = (min(i, j), max(i, j))
    T = minimum_spanning_tree(csr_matrix(W)).tocoo()
    return float(T.data.sum()), {
        pair[(min(a, b), max(a, b))] for a, b in zip(T.row, T.col, strict=True)
    }


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bridges_are_the_minimum_spanning_forest_over_components(seed):
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(seed)
    centres = rng.uniform(-50, 50, size=(7, 3))
    X = np.vstack([c + rng.normal(0, 1.0, size=(30, 3)) for c in centres])
    G = knn_graph(X, 4)
    n0, labels = connected_components(G, directed=False)
    assert n0 == 7
    G2, added, ncomp = connect_components(G, X)
    assert ncomp == 7 and added.shape == (6, 2)
    assert connected_components(G2, directed=False)[0] == 1
    total, pairs = _reference_bridges(X, labels)
    got = np.linalg.norm(X[added[:, 0]] - X[added[:, 1]], axis=1)
    assert got.sum() == pytest.approx(total, rel=1e-12)
    assert {tuple(e) for e in added.tolist()} == pairs
    assert np.all(np.diff(got) >= 0)  # Kruskal adds them shortest first


def test_isomap_reports_bridge_lengths_in_median_edges():
    X1, _ = swiss_roll(150, seed=13)
    X2 = X1 + np.array([200.0, 0.0, 0.0])
    e = IsomapEmbedder(n_neighbors=6).fit(np.vstack([X1, X2]))
    m = e.metrics(quality=False)
    assert "consistency_error" not in m and m["graph_components_before_bridging"] == 2
    ((i, j),) = e.bridge_edges_.tolist()
    G = knn_graph(np.vstack([X1, X2]), 6)
    want = np.linalg.norm(np.vstack([X1, X2])[i] - np.vstack([X1, X2])[j]) / np.median(G.data)
    assert m["bridge_lengths_over_median_edge"] == [pytest.approx(want, rel=1e-6)]


def test_temporal_runs_break_at_segments_and_gaps():
    t = np.r_[0.0, 0.1, 0.2, 0.0, 0.1, 0.2, 1.0, 1.1]
    seg = np.r_[0, 0, 0, 1, 1, 1, 1, 1]
    np.testing.assert_array_equal(temporal_runs(t, seg), [0, 0, 0, 1, 1, 1, 2, 2])
    with pytest.raises(ValueError, match="non-decreasing within a segment"):
        temporal_runs(t, np.zeros(8, np.int64))
    strips = _strips(np.arange(16.0).reshape(8, 2), temporal_runs(t, seg))
    assert [len(s) for s in strips] == [3, 3, 2]


def test_windows_never_cross_a_segment_even_without_a_time_gap():
    """Two trials back to back at a regular clock: only the segment ids tell them apart."""
    X = np.r_[np.zeros((10, 2)), np.ones((10, 2))] + np.arange(20)[:, None] * 1e-3
    times = np.arange(20) * 0.1
    seg = np.r_[np.zeros(10), np.ones(10)].astype(np.int64)
    e = WindowedIsomapEmbedder(n_neighbors=3, window=4).fit(X, times=times, segments=seg)
    np.testing.assert_array_equal(e.segments_, seg)
    # frame 8's window repeats frame 9 (its segment's last) instead of reaching frame 10
    F = e.features_.reshape(20, 4, 2) * 2.0  # window_features divides by sqrt(w)
    np.testing.assert_allclose(F[8], X[[8, 9, 9, 9]])
    plain = WindowedIsomapEmbedder(n_neighbors=3, window=4).fit(X, times=times)
    assert plain.segments_.max() == 0  # without the ids it is one run


def test_patience_keeps_the_removals_with_fewer_sweeps():
    """The stopping rule (decisions held for 3 sweeps) removes exactly what running to
    convergence or max_sweeps removes, on the slides' case with adjacent bad links."""
    for seed in (0, 4):
        X, U = swiss_roll(1000, seed=seed, sampling="area")
        Gb, bad = add_adjacent_bad_links(X, U, knn_graph(X, 5), np.random.default_rng(seed))
        full = BPDenoiser({"seed": 0, "rounds": 5, "patience": 0}).fit(X, Gb)
        quick = BPDenoiser({"seed": 0, "rounds": 5, "patience": 3}).fit(X, Gb)
        assert quick.removed_edges_.tolist() == full.removed_edges_.tolist()
        assert {tuple(e) for e in bad.tolist()} <= {tuple(e) for e in quick.removed_edges_.tolist()}
        assert sum(quick.sweeps_) < sum(full.sweeps_)
        assert all(s >= 4 for s in quick.sweeps_)  # patience 3 after a first sweep


def _args(config: str, **kw) -> argparse.Namespace:
    base = dict(config=config, set=[], out=None, plot=None, rrd=None, json=False, metrics=True)
    return argparse.Namespace(**{**base, **kw})


def test_embed_out_set_and_no_metrics(tmp_path, capsys):
    out = tmp_path / "out"
    args = _args(
        embed_config(tmp_path),
        out=str(out),
        json=True,
        metrics=False,
        set=["embedder.n_neighbors=5"],
    )
    assert run(args) == 0
    res = json.loads(capsys.readouterr().out)
    assert "consistency_error" not in res and "trustworthiness" not in res
    assert res["graph_components_before_bridging"] >= 1
    npz = np.load(out / "embedding.npz")
    emb, frame = npz["embedding"], npz["frame"]
    assert emb.shape == (res["n_samples"], 2) and frame.shape == (res["n_samples"],)
    with open(out / "embedding.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(emb) and list(rows[0])[:3] == ["frame", "time", "segment"]
    np.testing.assert_array_equal([float(r["x"]) for r in rows], emb[:, 0])
    assert [int(r["frame"]) for r in rows] == frame.tolist()
    assert (out / "embedding.png").read_bytes()[:4] == b"\x89PNG"
    # --set reached the embedder: k = 5 gives another graph than the config's k = 8
    args8 = _args(embed_config(tmp_path), out=str(tmp_path / "o8"), json=True, metrics=False)
    assert run(args8) == 0
    res8 = json.loads(capsys.readouterr().out)
    assert res8["graph_edges"] > res["graph_edges"]


def test_embed_text_reports_components_and_bridges(tmp_path, capsys):
    assert run(_args(embed_config(tmp_path))) == 0
    text = capsys.readouterr().out
    assert "fit " in text and "consistency_error" in text
    assert "graph connected" in text or "bridge edge(s)" in text
