"""Repeated BP denoising rounds (the slides' second iteration): a later round re-examines only
the edges parallel to a short circuit the previous round removed."""

from __future__ import annotations

import numpy as np
import pytest
from embedders_data import add_adjacent_bad_links, swiss_roll

from sparsectl.plugins.embedders._graph import edges_to_graph, knn_graph
from sparsectl.plugins.embedders.bp import REEXAMINE_RADIUS, BPDenoiser, _parallel_edges
from sparsectl.plugins.embedders.metrics import edge_precision_recall


def _ladder():
    """Two triangulated 6 x 3 unit grids (x 0..5 and 10..15, y 0..2; edges to the right, up and
    up-right) and three long links between them: (5,0)-(10,0) (length 5), (5,1)-(10,1) beside
    it, (0,2)-(15,2) far off. The links close no triangle."""
    pts = [(x, y) for x in range(6) for y in range(3)]
    pts += [(x + 10, y) for x, y in pts]
    X = np.array(pts, float)
    idx = {p: i for i, p in enumerate(pts)}
    edges = set()
    for x, y in pts:
        for nb in ((x + 1, y), (x, y + 1), (x + 1, y + 1)):
            if nb in idx:
                edges.add(tuple(sorted((idx[(x, y)], idx[nb]))))
    links = [
        tuple(sorted((idx[(5, 0)], idx[(10, 0)]))),
        tuple(sorted((idx[(5, 1)], idx[(10, 1)]))),
        tuple(sorted((idx[(0, 2)], idx[(15, 2)]))),
    ]
    E = np.array(sorted(edges | set(links)))
    return X, idx, E, links


def _lengths(X, E):
    return np.linalg.norm(X[E[:, 0]] - X[E[:, 1]], axis=1)


def test_parallel_edges_join_the_two_ends_neighbourhoods():
    X, idx, E, links = _ladder()
    pos = {tuple(e): k for k, e in enumerate(E.tolist())}
    alive = np.ones(len(E), bool)
    first = pos[links[0]]
    alive[first] = False  # round 1 removed the link (5,0)-(10,0), of length 5
    par = _parallel_edges(E, _lengths(X, E), alive, np.array([first]), len(X))
    # balls of radius 1.0 x 5 along the triangulated grid around (5,0) and (10,0): (5,1) and
    # (10,1) are 1 away, so that link is parallel; (0,2) is 7 away from (5,0) (no diagonal
    # runs up-left), so the far link is not; no grid edge joins the two patches, and the
    # removed link is not a candidate again
    assert REEXAMINE_RADIUS == 1.0
    assert {tuple(e) for e in E[par].tolist()} == {links[1]}


def test_a_removed_edge_whose_ends_share_a_neighbour_starts_no_reexamination():
    """The same removal as above, but a vertex (7.5, -3) is joined to both of the link's ends:
    i and j are related (a common neighbour, the seed's eq. 6 test), so the removed edge is
    not treated as a short circuit and nothing is re-examined, although a parallel exists."""
    X, idx, E, links = _ladder()
    n = len(X)
    X2 = np.vstack([X, [[7.5, -3.0]]])
    hub = [tuple(sorted((n, idx[(5, 0)]))), tuple(sorted((n, idx[(10, 0)])))]
    E2 = np.array(sorted({tuple(e) for e in E.tolist()} | set(hub)))
    pos = {tuple(e): k for k, e in enumerate(E2.tolist())}
    alive = np.ones(len(E2), bool)
    first = pos[links[0]]
    alive[first] = False
    par = _parallel_edges(E2, _lengths(X2, E2), alive, np.array([first]), n + 1)
    assert not par.any()


def test_neighbourhoods_do_not_cross_over_the_other_links():
    """Balls are measured along triangle-closing edges only: with a ball radius of 2 lengths,
    the full graph would reach over the parallel link into the far patch and make genuine grid
    edges there candidates; along triangle-closing edges only the parallel link is."""
    import sparsectl.plugins.embedders.bp as bp

    X, idx, E, links = _ladder()
    pos = {tuple(e): k for k, e in enumerate(E.tolist())}
    alive = np.ones(len(E), bool)
    first = pos[links[0]]
    alive[first] = False
    old = bp.REEXAMINE_RADIUS
    try:
        bp.REEXAMINE_RADIUS = 2.0  # radius 10: over the 5-long parallel link there is room
        par = _parallel_edges(E, _lengths(X, E), alive, np.array([first]), len(X))
    finally:
        bp.REEXAMINE_RADIUS = old
    got = {tuple(e) for e in E[par].tolist()}
    assert links[1] in got
    # every candidate joins the two patches (x <= 5 and x >= 10): no grid edge
    assert all((X[i, 0] <= 5) != (X[j, 0] <= 5) for i, j in got)


def test_second_round_catches_adjacent_bad_links():
    """The slides' harder case (k = 5, three adjacent bad links side by side on the sheet).
    Seed 4: one round removes two of the three links; the second round re-examines only the
    parallels of the removed ones and catches the third."""
    X, U = swiss_roll(1000, seed=4, sampling="area")
    Gb, bad = add_adjacent_bad_links(X, U, knn_graph(X, 5), np.random.default_rng(4))
    one = BPDenoiser({"seed": 0, "rounds": 1}).fit(X, Gb)
    assert edge_precision_recall(one.removed_edges_, bad)["recall"] == pytest.approx(2 / 3)
    many = BPDenoiser({"seed": 0, "rounds": 5}).fit(X, Gb)
    pr = edge_precision_recall(many.removed_edges_, bad)
    assert pr["precision"] == 1.0 and pr["recall"] == 1.0
    assert sorted(many.removed_round_.tolist()) == [0, 0, 1]
    # round 1 examines every edge, the later ones only the parallels of the removed link
    assert many.examined_[0] == one.edges_.shape[0]
    assert all(0 < v <= 3 for v in many.examined_[1:])


@pytest.mark.parametrize("seed", [3, 16])
def test_side_by_side_links_that_support_each_other_are_all_removed(seed):
    """The slides' harder case on the seeds where two of the links form a 4-cycle with two grid
    edges (each link's triangles at its ends had a common neighbour only through the other
    link): round 1 removed nothing before relations had to go through triangle-closing edges.
    Now exactly the three links go (measured: one per round, rounds 1-3)."""
    X, U = swiss_roll(1000, seed=seed, sampling="area")
    Gb, bad = add_adjacent_bad_links(X, U, knn_graph(X, 5), np.random.default_rng(seed))
    d = BPDenoiser({"seed": 0, "rounds": 5}).fit(X, Gb)
    assert sorted(map(tuple, d.removed_edges_.tolist())) == sorted(map(tuple, bad.tolist()))


def test_extra_rounds_remove_nothing_more_from_a_clean_graph():
    """Once the graph is clean, a later round has nothing to re-examine: five rounds remove
    exactly what one round removes (the old rule, tau per round over all edges, removed dozens
    of genuine edges here)."""
    X, _ = swiss_roll(1000, seed=1, sampling="area")
    G = knn_graph(X, 5)
    one = BPDenoiser({"seed": 0, "rounds": 1}).fit(X, G)
    many = BPDenoiser({"seed": 0, "rounds": 5}).fit(X, G)
    assert one.removed_edges_.shape[0] > 0  # the first round does remove stretched edges
    assert many.removed_edges_.tolist() == one.removed_edges_.tolist()
    assert len(many.taus_) <= 2  # stopped after round 1 or an empty re-examination


@pytest.mark.parametrize("seed", [2, 7])
def test_table1_short_circuits_all_go_in_round_one(seed):
    """Seed 000's Table I setting (embedders_data.table1_setting, as the benchmark) with the
    multi-round rule: exactly the injected short circuits are removed, all in the first round;
    BP-Isomap equals clean Isomap and its error against the exact geodesics is more than 100x
    below noisy Isomap's (measured 147x and 125x on these seeds, k = 10). Seed 7 has a genuine
    edge whose ends share no neighbour (every triangle through it is eq. 6's logistic case);
    with sigma = 1.5 its belief mode crossed tau."""
    from embedders_data import TABLE1_K, table1_setting

    from sparsectl.plugins.embedders.isomap import BPIsomapEmbedder, IsomapEmbedder
    from sparsectl.plugins.embedders.metrics import ground_truth_error

    X, _, _, Gb, bad, truth = table1_setting(seed)
    d = BPDenoiser({"seed": seed, "rounds": 5}).fit(X, Gb)
    assert sorted(map(tuple, d.removed_edges_.tolist())) == sorted(map(tuple, bad.tolist()))
    assert (d.removed_round_ == 0).all()
    # the denoised graph is the clean graph, so BP-Isomap is clean Isomap (the 1.1x criterion)
    noisy = IsomapEmbedder(n_neighbors=TABLE1_K).fit(X, graph=Gb).embedding_
    bp = BPIsomapEmbedder(n_neighbors=TABLE1_K, bp_seed=seed, bp_rounds=5).fit(X, graph=Gb)
    assert bp.removed_edges_.tolist() == d.removed_edges_.tolist()
    exact = truth["exact"]
    assert ground_truth_error(noisy, exact) >= 100 * ground_truth_error(bp.embedding_, exact)


def test_rounds_stop_when_a_round_removes_nothing():
    X = np.array([[0.0, 0.0], [1.0, 0.1], [2.0, 0.0], [3.0, 0.2]])
    e = np.array([[0, 1], [1, 2], [2, 3]])
    G = edges_to_graph(e, np.linalg.norm(X[e[:, 0]] - X[e[:, 1]], axis=1), 4)
    d = BPDenoiser({"seed": 0, "rounds": 4, "tau": 10.0}).fit(X, G)
    assert d.removed_edges_.shape == (0, 2) and len(d.taus_) == 1


def test_a_candidate_length_equal_to_tau_is_not_above_it():
    """span 3 with 16 levels puts grid level 6 at 6 x 3 / 15 = 1.2 x the largest edge, which is
    tau: an edge whose mode sits there does not exceed tau, however the two round (measured on
    the slides' harder case seed 16: every link's mode was one ulp above tau)."""
    X, U = swiss_roll(1000, seed=16, sampling="area")
    Gb, bad = add_adjacent_bad_links(X, U, knn_graph(X, 5), np.random.default_rng(16))
    # one round: modes_ and tau_ then belong to the same test (later rounds have their own tau)
    d = BPDenoiser({"seed": 0, "rounds": 1, "span": 3.0}).fit(X, Gb)
    at_tau = np.isclose(d.modes_, d.tau_, rtol=1e-12, atol=0.0)
    assert at_tau.any()
    removed = {tuple(e) for e in d.removed_edges_.tolist()}
    assert not any(tuple(e) in removed for e in d.edges_[at_tau].tolist())
