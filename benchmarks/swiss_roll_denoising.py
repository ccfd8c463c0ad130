"""Reproduce seed 000's experiments with the built-in embedders; prints JSON with --json.

- Table I: 1000-point Swiss roll sampled uniformly on its sheet, k = 10 (--k), three
  non-adjacent short circuits between disparate points (on the manifold at least half the
  sheet's diagonal apart, in space at most 1.5 layer gaps: across the roll's gap); PCA,
  FastMVU, Isomap, BP-FastMVU, BP-Isomap on the corrupted graph (and Isomap on the clean one);
  each method's Table I error and the edges BP removed, over --seeds seeds, with the issue's
  criteria. The criteria's error is against the exact geodesics (distances on the sheet); the
  same against the sheet's own k-NN geodesics, and the squared-distance forms, are reported
  alongside (docs/embedders.md).
- The slides' harder case: k = 5 and three adjacent bad links (side by side on the sheet),
  1 round versus the multi-round rule (5 rounds at most), and what both remove from the
  clean graph; --harder-seeds seeds.
- Table II-style figures (consistency / continuity errors, k = 8) on the synthetic rss2007 hand
  data and on the real Qualisys recording (when ../shared/data is present).

usage: python benchmarks/swiss_roll_denoising.py [--json] [--seeds 20] [--mvu-seeds 20]
       [--harder-seeds 20] [--k 10] [--bp '{"sigma": 1.5}'] [--plot DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "embedders"))  # the seeded manifold generators

from embedders_data import (  # noqa: E402
    TABLE1_K,
    add_adjacent_bad_links,
    pillow_fingertip_poses,
    swiss_roll,
    table1_setting,
)

from sparsectl.plugins.embedders._graph import knn_graph  # noqa: E402
from sparsectl.plugins.embedders.bp import BPDenoiser  # noqa: E402
from sparsectl.plugins.embedders.isomap import BPIsomapEmbedder, IsomapEmbedder  # noqa: E402
from sparsectl.plugins.embedders.metrics import (  # noqa: E402
    consistency_error,
    continuity_error,
    edge_precision_recall,
    ground_truth_error,
)
from sparsectl.plugins.embedders.mvu import BPMVUEmbedder, MVUEmbedder  # noqa: E402
from sparsectl.plugins.embedders.pca import PCAEmbedder  # noqa: E402

HARDER_ROUNDS = 5  # the multi-round denoiser's rounds (at most) in both experiments


def squared_distance_error(X: np.ndarray, true_dist: np.ndarray) -> float:
    """sum_{i<j} (||x_i - x_j||^2 - D_ij^2)^2: the form whose magnitudes match seed 000's Table I
    (reported for comparison only; the criteria use ground_truth_error)."""
    from scipy.spatial.distance import pdist

    return float(np.sum((pdist(X) ** 2 - true_dist**2) ** 2))


# Table I error forms: key suffix -> (ground truth of table1_setting, error). The first is the
# criteria's (the form against the true manifold distances); the others are reported.
ERROR_FORMS = {
    "": ("exact", ground_truth_error),
    "_graph_geodesics": ("graph", ground_truth_error),
    "_squared_distances": ("exact", squared_distance_error),
    "_squared_graph_geodesics": ("graph", squared_distance_error),
}


def table1(
    seed: int,
    with_mvu: bool,
    k: int = TABLE1_K,
    bp: dict | None = None,
    figure: str | None = None,
) -> dict:
    """One Table I seed: every method's errors, BP's removed edges, the criteria's ratios; with
    ``figure``, seed 000's Fig. 5 for this seed as a PNG."""
    bp = bp or {}
    bp_params = {f"bp_{name}": v for name, v in bp.items()}
    X, U, G, Gb, bad, truth = table1_setting(seed, k=k)
    from sparsectl.plugins.embedders._graph import graph_edges

    ce, cl = graph_edges(G)
    euc = np.linalg.norm(X[bad[:, 0]] - X[bad[:, 1]], axis=1)
    geo = np.linalg.norm(U[bad[:, 0]] - U[bad[:, 1]], axis=1)
    out: dict = {
        "seed": seed,
        "injected": bad.tolist(),
        "injected_euclidean": np.round(euc, 2).tolist(),
        "injected_geodesic": np.round(geo, 1).tolist(),
        # a clean k-NN graph is faithful when no edge is much longer on the sheet than in space
        "clean_graph_max_geodesic_over_euclidean": round(
            float((np.linalg.norm(U[ce[:, 0]] - U[ce[:, 1]], axis=1) / cl).max()), 3
        ),
        "seconds": {},
        **{"errors" + tag: {} for tag in ERROR_FORMS},
    }
    methods = {
        "PCA": (PCAEmbedder(), None),
        "Isomap (clean graph)": (IsomapEmbedder(n_neighbors=k), None),
        "Isomap": (IsomapEmbedder(n_neighbors=k), Gb),
        "BP-Isomap": (BPIsomapEmbedder(n_neighbors=k, bp_seed=seed, **bp_params), Gb),
    }
    if with_mvu:
        methods["FastMVU"] = (MVUEmbedder(n_neighbors=k), Gb)
        methods["BP-FastMVU"] = (BPMVUEmbedder(n_neighbors=k, bp_seed=seed, **bp_params), Gb)
    for name, (est, graph) in methods.items():
        t = time.perf_counter()
        try:
            est.fit(X, graph=graph) if graph is not None else est.fit(X)
        except RuntimeError as exc:  # FastMVU's SDP can fail numerically: report, go on
            out.setdefault("failed", {})[name] = str(exc)
            continue
        out["seconds"][name] = round(time.perf_counter() - t, 3)
        for tag, (truth_name, error) in ERROR_FORMS.items():
            out["errors" + tag][name] = error(est.embedding_, truth[truth_name])
        if name == "BP-Isomap":
            out["removed"] = est.removed_edges_.tolist()
            out["removed_pr"] = edge_precision_recall(est.removed_edges_, bad)
            out["genuine_removed"] = int(
                est.removed_edges_.shape[0] - out["removed_pr"]["true_positives"]
            )
    # the multi-round denoiser on the same graph: must remove the same edges, all in round 1
    d = BPDenoiser({**bp, "seed": seed, "rounds": HARDER_ROUNDS}).fit(X, Gb)
    out[f"bp_rounds_{HARDER_ROUNDS}"] = {
        **edge_precision_recall(d.removed_edges_, bad),
        "removed": int(d.removed_edges_.shape[0]),
        "removed_per_round": np.bincount(d.removed_round_, minlength=len(d.taus_)).tolist(),
        "examined_per_round": d.examined_,
    }
    # and on the clean graph (what the denoiser costs when there is nothing to remove)
    for rounds in (1, HARDER_ROUNDS):
        c = BPDenoiser({**bp, "seed": seed, "rounds": rounds}).fit(X, G)
        out[f"clean_graph_removed_rounds_{rounds}"] = int(c.removed_edges_.shape[0])
    for tag in ERROR_FORMS:
        e = out["errors" + tag]
        out["bp_over_clean_isomap" + tag] = e["BP-Isomap"] / e["Isomap (clean graph)"]
        out["noisy_isomap_over_bp" + tag] = e["Isomap"] / e["BP-Isomap"]
    if figure:
        fitted = {n: est.embedding_ for n, (est, _) in methods.items() if n in out["seconds"]}
        removed = np.asarray(out["removed"], dtype=np.int64).reshape(-1, 2)
        plot_table1(figure, X, U, Gb, bad, removed, fitted, out["errors"], seed)
    return out


def harder_case(
    seed: int, sampling: str = "area", bp: dict | None = None, figure: str | None = None
) -> dict:
    """The slides' harder case: k = 5, three adjacent bad links; 1 round versus up to
    HARDER_ROUNDS rounds; and what the same denoiser removes from the clean graph. With
    ``figure``, the links on the sheet coloured by the round that removed them, as a PNG."""
    X, U = swiss_roll(1000, seed=seed, sampling=sampling)
    G = knn_graph(X, 5)
    Gb, bad = add_adjacent_bad_links(X, U, G, np.random.default_rng(seed))
    res: dict = {
        "seed": seed,
        "injected": bad.tolist(),
        "injected_euclidean": np.round(
            np.linalg.norm(X[bad[:, 0]] - X[bad[:, 1]], axis=1), 2
        ).tolist(),
    }
    for rounds in (1, HARDER_ROUNDS):
        d = BPDenoiser({**(bp or {}), "seed": 0, "rounds": rounds}).fit(X, Gb)
        pr = edge_precision_recall(d.removed_edges_, bad)
        res[f"rounds_{rounds}"] = {
            **pr,
            "removed": int(d.removed_edges_.shape[0]),
            "genuine_removed": int(d.removed_edges_.shape[0] - pr["true_positives"]),
            "removed_per_round": np.bincount(d.removed_round_, minlength=len(d.taus_)).tolist(),
            "examined_per_round": d.examined_,
            "tau_per_round": [round(t, 3) for t in d.taus_],
        }
        c = BPDenoiser({**(bp or {}), "seed": 0, "rounds": rounds}).fit(X, G)
        res[f"clean_graph_removed_rounds_{rounds}"] = int(c.removed_edges_.shape[0])
    if figure:
        plot_harder_case(figure, X, U, Gb, bad, d, seed)  # d: the multi-round denoiser
    return res


def _figure(ncols: int, nrows: int = 1, three_d: tuple[int, ...] = ()) -> tuple:
    """A matplotlib figure (Agg, no display needed) with 3D axes at the panel indices given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(4.2 * ncols, 4.0 * nrows))
    axes = [
        fig.add_subplot(nrows, ncols, i + 1, projection="3d" if i in three_d else None)
        for i in range(nrows * ncols)
    ]
    return plt, fig, axes


def _draw_edges(ax, P: np.ndarray, edges: np.ndarray, **style) -> None:
    """Edges (E, 2) between points P (N, 2 or 3) as one line collection."""
    from matplotlib.collections import LineCollection

    if edges.size == 0:
        return
    if P.shape[1] == 3:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        ax.add_collection3d(Line3DCollection(P[edges], **style))
    else:
        ax.add_collection(LineCollection(P[edges], **style))


def plot_table1(path, X, U, Gb, bad, removed, embeddings, errors, seed) -> None:
    """Seed 000's Fig. 5: the corrupted k-NN graph on the roll and on its sheet (injected short
    circuits red, what BP removed circled by a thick black line), then every embedding coloured
    by the arc length along the roll, with its Table I error against the exact geodesics."""
    from sparsectl.plugins.embedders._graph import graph_edges

    edges, _ = graph_edges(Gb)
    names = [n for n in ("PCA", "FastMVU", "Isomap", "BP-FastMVU", "BP-Isomap") if n in embeddings]
    plt, fig, axes = _figure(4, 2, three_d=(0,))
    colour = U[:, 0]
    for ax, P, title in ((axes[0], X, "corrupted k-NN graph (roll)"), (axes[1], U, "on the sheet")):
        _draw_edges(ax, P, edges, colors="0.75", linewidths=0.3)
        _draw_edges(ax, P, removed, colors="black", linewidths=3.0)
        _draw_edges(ax, P, bad, colors="red", linewidths=1.2)
        ax.scatter(*P.T, c=colour, s=2, cmap="viridis")
        ax.set_title(title, fontsize=9)
    axes[1].set_aspect("equal", adjustable="datalim")
    for ax, name in zip(axes[2:], names, strict=False):
        Y = embeddings[name]
        ax.scatter(Y[:, 0], Y[:, 1], c=colour, s=2, cmap="viridis")
        ax.set_title(f"{name}: error {errors[name]:.3g}", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
    for ax in axes[2 + len(names) :]:
        ax.axis("off")
    fig.suptitle(
        f"Table I, seed {seed}: {len(bad)} short circuits (red), BP removed {len(removed)} (black)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_harder_case(path, X, U, Gb, bad, denoiser, seed) -> None:
    """The slides' harder case: the bad links on the roll and on the sheet, each coloured by the
    denoising round that removed it (grey: kept)."""
    from sparsectl.plugins.embedders._graph import graph_edges

    edges, _ = graph_edges(Gb)
    removed = {
        tuple(e): int(r)
        for e, r in zip(denoiser.removed_edges_.tolist(), denoiser.removed_round_, strict=True)
    }
    palette = ["tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink"]
    plt, fig, axes = _figure(2, three_d=(0,))
    for ax, P in ((axes[0], X), (axes[1], U)):
        _draw_edges(ax, P, edges, colors="0.75", linewidths=0.3)
        ax.scatter(*P.T, c=U[:, 0], s=2, cmap="viridis")
        for e in bad:
            rnd = removed.get(tuple(e.tolist()))
            c = "0.3" if rnd is None else palette[rnd % len(palette)]
            label = "kept" if rnd is None else f"removed in round {rnd + 1}"
            _draw_edges(ax, P, e[None, :], colors=c, linewidths=2.0, label=label)
    axes[1].set_aspect("equal", adjustable="datalim")
    handles, labels = axes[1].get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    axes[1].legend(unique.values(), unique.keys(), fontsize=8, loc="upper right")
    fig.suptitle(f"slides' harder case, seed {seed}: k = 5, three adjacent bad links")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table2(name: str, poses: np.ndarray, k: int = 8) -> dict:
    out: dict = {"data": name, "frames": int(poses.shape[0]), "k": k}
    iso = IsomapEmbedder(n_neighbors=k).fit(poses)
    bp = BPIsomapEmbedder(n_neighbors=k, bp_seed=0).fit(poses)
    for label, est in (
        ("PCA", PCAEmbedder().fit(poses)),
        ("Isomap", iso),
        ("BP-Isomap", bp),
    ):
        out[label] = {
            "consistency_error": round(consistency_error(poses, est.embedding_, k), 4),
            "continuity_error": round(continuity_error(est.embedding_, k), 4),
        }
    out["bp_removed_edges"] = int(bp.removed_edges_.shape[0])
    out["bp_equals_isomap"] = bool(
        np.allclose(np.abs(bp.embedding_), np.abs(iso.embedding_), atol=1e-8)
    )
    return out


def hand_tables() -> list[dict]:
    from sparsectl.plugins.datasets.synthetic import SyntheticHand

    seq = SyntheticHand().load()
    rows = [table2("synthetic-hand rss2007 (fingertips, 12-D)", seq.poses[seq.mask])]
    tsv = HERE.parent.parent / "shared" / "data" / "hand_mocap_pillow_grasp" / "recording.tsv"
    if tsv.is_file():
        P = pillow_fingertip_poses(tsv)
        rows.append(table2(f"real Qualisys pillow grasp ({P.shape[1]}-D, every 10th frame)", P))
    else:
        rows.append({"data": "real recording", "skipped": f"{tsv} not found"})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument(
        "--mvu-seeds", type=int, default=20, help="FastMVU/BP-FastMVU on the first N seeds only"
    )
    ap.add_argument("--harder-seeds", type=int, default=20, help="seeds of the slides' case")
    ap.add_argument(
        "--k", type=int, default=TABLE1_K, help="Table I's k-NN graph (the seed does not give it)"
    )
    ap.add_argument(
        "--bp",
        default="{}",
        help="BP denoiser overrides as JSON, e.g. '{\"sigma\": 1.5}' (bp_* without the prefix)",
    )
    ap.add_argument(
        "--plot",
        metavar="DIR",
        help="write table1_seed0.png (seed 000's Fig. 5) and harder_case_seed0.png into DIR",
    )
    a = ap.parse_args()
    if a.plot:
        Path(a.plot).mkdir(parents=True, exist_ok=True)
    try:
        bp = json.loads(a.bp)
        BPDenoiser(bp)  # unknown or invalid fields are refused before any work
    except (ValueError, TypeError) as exc:  # JSONDecodeError and pydantic's ValidationError
        ap.error(f"--bp: {' '.join(str(exc).split())}")
    runs = []
    for s in range(a.seeds):
        fig = str(Path(a.plot) / f"table1_seed{s}.png") if a.plot and s == 0 else None
        runs.append(table1(s, with_mvu=s < a.mvu_seeds, k=a.k, bp=bp, figure=fig))
        print(json.dumps({"table1_run": runs[-1]}), file=sys.stderr, flush=True)
    crit: dict = {
        "all_injected_removed": all(r["removed_pr"]["recall"] == 1.0 for r in runs),
        "no_genuine_removed": all(r["genuine_removed"] == 0 for r in runs),
        "bp_within_1.1x_clean_isomap": all(r["bp_over_clean_isomap"] <= 1.1 for r in runs),
        "bp_100x_below_noisy_isomap": all(r["noisy_isomap_over_bp"] >= 100 for r in runs),
        "injected_removed_total": int(sum(r["removed_pr"]["true_positives"] for r in runs)),
        "genuine_removed_total": int(sum(r["genuine_removed"] for r in runs)),
        "bp_over_clean_isomap_max": max(r["bp_over_clean_isomap"] for r in runs),
        f"rounds_{HARDER_ROUNDS}_same_removal_all_in_round_1": all(
            r[f"bp_rounds_{HARDER_ROUNDS}"]["removed_per_round"][0]
            == r[f"bp_rounds_{HARDER_ROUNDS}"]["removed"]
            and sorted(map(tuple, r["removed"])) == sorted(map(tuple, r["injected"]))
            and r[f"bp_rounds_{HARDER_ROUNDS}"]["precision"] == 1.0
            and r[f"bp_rounds_{HARDER_ROUNDS}"]["recall"] == 1.0
            for r in runs
        ),
    }
    # the ratio under the criterion's ground truth and, for comparison, under the two others
    for rounds in (1, HARDER_ROUNDS):
        crit[f"clean_graph_removed_rounds_{rounds}_per_seed"] = [
            r[f"clean_graph_removed_rounds_{rounds}"] for r in runs
        ]
    for tag in ERROR_FORMS:
        ratios = [r["noisy_isomap_over_bp" + tag] for r in runs]
        crit["noisy_isomap_over_bp" + tag] = {
            "min": min(ratios),
            "median": float(np.median(ratios)),
            "max": max(ratios),
            "seeds_at_least_100x": int(sum(v >= 100 for v in ratios)),
            "per_seed": [round(v, 1) for v in ratios],
        }
    names = ["PCA", "FastMVU", "Isomap", "BP-FastMVU", "BP-Isomap", "Isomap (clean graph)"]
    median_errors = {
        key: {
            m: float(np.median([r[key][m] for r in runs if m in r[key]]))
            for m in names
            if any(m in r[key] for r in runs)
        }
        for key in ("errors" + tag for tag in ERROR_FORMS)
    }
    crit["fastmvu_failed"] = {str(r["seed"]): r["failed"] for r in runs if "failed" in r}
    t2 = hand_tables()
    print("table2 done", file=sys.stderr, flush=True)
    hard = [
        harder_case(
            s,
            bp=bp,
            figure=str(Path(a.plot) / "harder_case_seed0.png") if a.plot and s == 0 else None,
        )
        for s in range(a.harder_seeds)
    ]
    hard_summary = {
        f"rounds_{r}": {
            "recall_per_seed": [round(h[f"rounds_{r}"]["recall"], 3) for h in hard],
            "precision_per_seed": [round(h[f"rounds_{r}"]["precision"], 3) for h in hard],
            "genuine_removed_per_seed": [h[f"rounds_{r}"]["genuine_removed"] for h in hard],
            "clean_graph_removed_per_seed": [h[f"clean_graph_removed_rounds_{r}"] for h in hard],
            "all_recall_1": all(h[f"rounds_{r}"]["recall"] == 1.0 for h in hard),
            "no_genuine_removed": all(h[f"rounds_{r}"]["genuine_removed"] == 0 for h in hard),
        }
        for r in (1, HARDER_ROUNDS)
    }
    report = {
        "bp_overrides": bp,
        "table1": {"k": a.k, "criteria": crit, "median_errors": median_errors, "runs": runs},
        "harder_case": {"summary": hard_summary, "runs": hard},
        "table2": t2,
    }
    if a.json:
        print(json.dumps(report, indent=1))
    else:
        print(json.dumps({"table1": {"criteria": crit, "median_errors": median_errors}}, indent=1))


if __name__ == "__main__":
    main()
