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
       [--harder-seeds 20] [--k 10] [--bp '{"sigma": 1.5}']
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


def table1(seed: int, with_mvu: bool, k: int = TABLE1_K, bp: dict | None = None) -> dict:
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
    return out


def harder_case(seed: int, sampling: str = "area", bp: dict | None = None) -> dict:
    """The slides' harder case: k = 5, three adjacent bad links; 1 round versus up to
    HARDER_ROUNDS rounds; and what the same denoiser removes from the clean graph."""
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
    return res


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
        from sparsectl.plugins.datasets.loaders import QualisysTSVDataset

        # as configs/datasets_pillow.yaml: seed 000's 12-D fingertip feature, short gaps bridged
        real = QualisysTSVDataset(
            {
                "path": str(tsv),
                "marker_map": "pillow21",
                "feature": "fingertips",
                "dropout": "interpolate",
                "max_gap": 20,
            }
        ).load()
        P = real.poses[real.mask][::10]  # 100 Hz -> 10 Hz: about 600 frames, as the seed's ~500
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
    a = ap.parse_args()
    try:
        bp = json.loads(a.bp)
        BPDenoiser(bp)  # unknown or invalid fields are refused before any work
    except (ValueError, TypeError) as exc:  # JSONDecodeError and pydantic's ValidationError
        ap.error(f"--bp: {' '.join(str(exc).split())}")
    runs = []
    for s in range(a.seeds):
        runs.append(table1(s, with_mvu=s < a.mvu_seeds, k=a.k, bp=bp))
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
    hard = [harder_case(s, bp=bp) for s in range(a.harder_seeds)]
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
