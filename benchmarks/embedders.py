"""Speed and memory of the embedders, measured side by side; prints JSON with --json.

- BP-Isomap fit versus scikit-learn's Isomap fit on the same Swiss roll, N = 1000 and 3000, k = 8,
  each fit in a fresh child process so its peak resident memory is its own (after one small
  warm-up fit, so that first-call imports are not timed on either side).
- The BP kernel's throughput (messages and message entries per second, one asynchronous sweep)
  and its speed ratio to the NumPy reference on the same messages, on the k = 8 graph of the
  N = 1000 roll (``kernel``) and of the N = 3000 roll (``kernel_n3000``).
- ``to_pose`` barycentric: time per single query.
- ``real``: BP-Isomap's fit time over our own Isomap's on real-style data (issue 22's goal:
  at most 1.5x): the shared pillow recording as configs/dlr_hand_real_mocap.yaml reads it
  (when ../shared/data is present) and a seeded synthetic glove study (7 people x 5 objects x
  2 trials of joint angles at 25 Hz, with held sensor rows, i.e. exact duplicate frames); both
  fits in one process, interleaved, --real-reps times, medians of wall and CPU time.

usage: python benchmarks/embedders.py [--json] [--sizes 1000 3000] [--reps 1]
       [--sections fits kernel to_pose real] [--real-reps 5]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from typing import Any

import numpy as np


def _roll(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = 1.5 * np.pi * (1.0 + 2.0 * rng.random(n))
    h = 21.0 * rng.random(n)
    return np.column_stack([t * np.cos(t), h, t * np.sin(t)])


def child(kind: str, n: int) -> None:
    """Fit once and print {seconds, peak_rss_mb} (run in a fresh process)."""
    import resource

    X = _roll(n)
    if kind == "sklearn-isomap":
        from sklearn.manifold import Isomap

        def make() -> Any:
            return Isomap(n_neighbors=8, n_components=2)
    else:
        from sparsectl.plugins.embedders.isomap import BPIsomapEmbedder

        def make() -> Any:
            return BPIsomapEmbedder(n_neighbors=8, bp_seed=0)

    # one small warm-up fit each, so that neither side's timing includes importing the modules
    # its fit uses on first call (sklearn's validation, scipy.sparse.csgraph, ...)
    make().fit(_roll(300, seed=1))
    est = make()
    t, c = time.perf_counter(), time.process_time()
    est.fit(X)
    dt = time.perf_counter() - t
    cpu = time.process_time() - c
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    extra = {}
    if kind == "bp-isomap":
        extra = {"sweeps": est.denoiser_.sweeps_, "removed": int(est.removed_edges_.shape[0])}
    print(json.dumps({"seconds": dt, "cpu_seconds": cpu, "peak_rss_mb": peak, **extra}))


def run_child(kind: str, n: int) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--child", kind, str(n)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def kernel_throughput(n: int = 1000, numpy_messages: int = 4000, reps: int = 5) -> dict:
    """Asynchronous sweeps of the kernel versus the NumPy reference on the same messages.

    Both start from uniform messages and follow the same random orders, as infer_beliefs runs
    them (see the comments below for what is timed). CPU time (process time) is what is robust
    on a shared machine; wall time is reported too.
    """
    from sparsectl.plugins.embedders._bp_kernel import openmp_threads
    from sparsectl.plugins.embedders._graph import graph_edges, knn_graph
    from sparsectl.plugins.embedders.bp import build_mrf
    from sparsectl.plugins.embedders.bp_inference import (
        REFRESH,
        NumpyBackend,
        evidence,
        incoming_product,
        kernel_backend,
    )

    def nb_fresh(phi: np.ndarray, m: np.ndarray, mrf: Any, S: np.ndarray) -> None:
        S[:] = incoming_product(phi, m, mrf)

    X = _roll(n)
    edges, _ = graph_edges(knn_graph(X, 8))
    t = time.perf_counter()
    mrf = build_mrf(X, edges)
    t_mrf = time.perf_counter() - t
    L = 16
    grid = np.linspace(0, 2.5 * float(mrf.y.max()), L)
    sigma, slope = 1.5, 0.1
    kb, nb = kernel_backend(), NumpyBackend()
    t, c = time.perf_counter(), time.process_time()
    psi_k = kb.build_psi(mrf, grid, sigma, slope, 1.8)
    t_psi_kernel, c_psi_kernel = time.perf_counter() - t, time.process_time() - c
    t, c = time.perf_counter(), time.process_time()
    psi_n = nb.build_psi(mrf, grid, sigma, slope, 1.8)
    t_psi_numpy, c_psi_numpy = time.perf_counter() - t, time.process_time() - c
    _, phi = evidence(mrf, grid, sigma)
    msgs = int(mrf.src.size)
    rng = np.random.default_rng(0)

    def uniform() -> np.ndarray:
        return np.full((msgs, L), 1.0 / L)

    def timed(f: Any, *args: Any) -> tuple[float, float]:
        t, c = time.perf_counter(), time.process_time()
        f(*args)
        return time.perf_counter() - t, time.process_time() - c

    # asynchronous sweeps as infer_beliefs runs them: back to back from uniform messages, the
    # products formed afresh every REFRESH sweeps and carried over in place otherwise.
    # Kernel: 2 * REFRESH whole sweeps (fresh products included), the mean per sweep.
    # Reference: per sweep order, its first numpy_messages messages on carried products and,
    # timed on their own, its fresh products; a sweep costs messages x the median time per
    # message + 1/REFRESH of the fresh products.
    M = mrf.in_ptr.size - 1
    orders = [rng.permutation(msgs).astype(np.int64) for _ in range(2 * REFRESH)]
    mk, Sk = uniform(), np.empty((M, L))
    kern = [
        timed(kb.sweep_async, psi_k, phi, mk, mrf, o, 0.0, Sk, i % REFRESH == 0)
        for i, o in enumerate(orders)
    ]
    mn, Sn = uniform(), np.empty((M, L))
    fresh_n, ref = [], []
    for o in orders[:reps]:
        fresh_n.append(timed(nb_fresh, phi, mn, mrf, Sn))
        ref.append(timed(nb.sweep_async, psi_n, phi, mn, mrf, o[:numpy_messages], 0.0, Sn, False))
    sync_k = [timed(kb.sweep_sync, psi_k, phi, uniform(), mrf, 0.0) for _ in range(reps)]
    sync_n = [timed(nb.sweep_sync, psi_n, phi, uniform(), mrf, 0.0) for _ in range(reps)]
    med = {
        "nf": np.median(np.array(fresh_n), axis=0),
        "n": np.median(np.array(ref), axis=0),
        "ks": np.median(np.array(sync_k), axis=0),
        "ns": np.median(np.array(sync_n), axis=0),
    }
    k_wall, k_cpu = np.mean(np.array(kern), axis=0)
    scale = msgs / min(numpy_messages, msgs)
    n_wall, n_cpu = med["n"] * scale + med["nf"] / REFRESH
    return {
        "n": n,
        "levels": L,
        "messages_per_sweep": msgs,
        "openmp_threads": int(openmp_threads()),
        "reps": reps,
        "refresh_every_sweeps": REFRESH,
        "kernel_sweeps_timed": len(kern),
        "kernel_sweep_seconds_each": [float(w) for w, _ in kern],
        "numpy_fresh_products_seconds": float(med["nf"][0]),
        "async_sweep_seconds": float(k_wall),
        "async_sweep_cpu_seconds": float(k_cpu),
        "async_messages_per_second": msgs / float(k_wall),
        "async_messages_per_cpu_second": msgs / float(k_cpu),
        "async_message_entries_per_second": msgs * L / float(k_wall),
        "async_message_entries_per_cpu_second": msgs * L / float(k_cpu),
        "numpy_async_sweep_seconds_extrapolated": float(n_wall),
        "numpy_async_sweep_cpu_seconds_extrapolated": float(n_cpu),
        "numpy_async_messages_timed": int(min(numpy_messages, msgs)),
        "async_speedup_vs_numpy": float(n_wall / k_wall),
        "async_speedup_vs_numpy_cpu": float(n_cpu / k_cpu),
        "sync_sweep_seconds": float(med["ks"][0]),
        "sync_sweep_cpu_seconds": float(med["ks"][1]),
        "numpy_sync_sweep_seconds": float(med["ns"][0]),
        "numpy_sync_sweep_cpu_seconds": float(med["ns"][1]),
        "sync_speedup_vs_numpy": float(med["ns"][0] / med["ks"][0]),
        "psi_build_seconds": t_psi_kernel,
        "psi_build_cpu_seconds": c_psi_kernel,
        "numpy_psi_build_seconds": t_psi_numpy,
        "numpy_psi_build_cpu_seconds": c_psi_numpy,
        "psi_table_mb": psi_k.nbytes / 2**20,
        "build_mrf_seconds": t_mrf,
    }


def to_pose_speed(n: int = 1000, queries: int = 2000) -> dict:
    from sparsectl.plugins.embedders.isomap import IsomapEmbedder

    e = IsomapEmbedder(to_pose_method="barycentric").fit(_roll(n))
    rng = np.random.default_rng(1)
    idx = rng.integers(0, n, (queries, 3))
    w = rng.dirichlet(np.ones(3), queries)
    Z = np.einsum("qk,qkd->qd", w, e.embedding_[idx])  # inside the hull
    e.to_pose(Z[0])  # build the triangulation once
    out = {}
    for method in ("barycentric", "nearest", "kernel"):
        e.set_params(to_pose_method=method)
        e.to_pose(Z[0])
        t, c = time.perf_counter(), time.process_time()
        for z in Z:
            e.to_pose(z)
        out[f"{method}_single_query_us"] = (time.perf_counter() - t) / queries * 1e6
        # CPU time excludes waiting for a core on a shared, loaded machine
        out[f"{method}_single_query_cpu_us"] = (time.process_time() - c) / queries * 1e6
        t = time.perf_counter()
        e.to_pose(Z)
        out[f"{method}_batch_per_query_us"] = (time.perf_counter() - t) / queries * 1e6
    return out


def real_data(reps: int = 5) -> dict:
    """BP-Isomap / Isomap fit times on the pillow recording and a synthetic glove study."""
    from pathlib import Path

    from sparsectl.plugins.datasets.processing import MocapOptions, to_sequence
    from sparsectl.plugins.datasets.synthetic import glove_trials
    from sparsectl.plugins.embedders.isomap import BPIsomapEmbedder, IsomapEmbedder

    sets = {}
    root = Path(__file__).resolve().parents[1]
    if (root.parent / "shared" / "data" / "hand_mocap_pillow_grasp").is_dir():
        from sparsectl import config as cfg
        from sparsectl.pipeline import slot_rng
        from sparsectl.registry import registry

        run = cfg.load(root / "configs" / "dlr_hand_real_mocap.yaml")
        assert run.dataset is not None
        ds = registry.get("dataset", run.dataset.type).from_config(
            run.dataset, rng=slot_rng(run.seed, "dataset"), base_dir=root
        )
        sets["pillow"] = ds.load()
    glove = glove_trials(np.random.default_rng(0), trials=2, rate_hz=25.0)
    sets["glove"] = to_sequence(glove, MocapOptions(type="csv"))
    out = {}
    for name, seq in sets.items():
        X = np.asarray(seq.poses)[np.asarray(seq.mask)]
        rows: dict[str, list] = {"isomap": [], "bp-isomap": []}
        for rep in range(reps + 1):  # the first round warms up (imports, caches)
            for kind, cls in (("isomap", IsomapEmbedder), ("bp-isomap", BPIsomapEmbedder)):
                est = cls(n_neighbors=8, bp_seed=0)
                t, c = time.perf_counter(), time.process_time()
                est.fit_sequence(seq)
                if rep:
                    rows[kind].append((time.perf_counter() - t, time.process_time() - c))
        med = {k: np.median(np.array(v), axis=0) for k, v in rows.items()}
        ratios = [b[0] / a[0] for a, b in zip(rows["isomap"], rows["bp-isomap"], strict=True)]
        out[name] = {
            "frames": int(X.shape[0]),
            "unique_frames": int(np.unique(X, axis=0).shape[0]),
            "segments": seq.n_segments,
            "isomap_s_median": round(float(med["isomap"][0]), 4),
            "bp_isomap_s_median": round(float(med["bp-isomap"][0]), 4),
            "bp_over_isomap_median_of_ratios": round(float(np.median(ratios)), 3),
            "bp_over_isomap_cpu": round(float(med["bp-isomap"][1] / med["isomap"][1]), 3),
            "bp_sweeps": est.denoiser_.sweeps_,
            "bp_removed": int(est.removed_edges_.shape[0]),
            "graph_components_before_bridging": int(est.n_graph_components_),
        }
    return out


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], int(sys.argv[3]))
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 3000])
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument(
        "--sections",
        nargs="+",
        default=["fits", "kernel", "to_pose", "real"],
        choices=["fits", "kernel", "to_pose", "real"],
    )
    ap.add_argument("--real-reps", type=int, default=5)
    a = ap.parse_args()
    fits = []
    for n in a.sizes if "fits" in a.sections else []:
        row: dict = {"n": n}
        for kind in ("sklearn-isomap", "bp-isomap"):
            runs = [run_child(kind, n) for _ in range(a.reps)]
            row[kind] = {
                "seconds_median": float(np.median([r["seconds"] for r in runs])),
                "cpu_seconds_median": float(np.median([r["cpu_seconds"] for r in runs])),
                "peak_rss_mb_max": max(r["peak_rss_mb"] for r in runs),
                "runs": runs,
            }
        row["bp_over_sklearn_time"] = (
            row["bp-isomap"]["seconds_median"] / row["sklearn-isomap"]["seconds_median"]
        )
        row["bp_over_sklearn_cpu_time"] = (
            row["bp-isomap"]["cpu_seconds_median"] / row["sklearn-isomap"]["cpu_seconds_median"]
        )
        fits.append(row)
    import os

    report: dict = {"machine": {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}}
    if fits:
        report["fits"] = fits
    if "kernel" in a.sections:
        report["kernel"] = kernel_throughput(1000)
        report["kernel_n3000"] = kernel_throughput(3000)
    if "to_pose" in a.sections:
        report["to_pose"] = to_pose_speed()
    if "real" in a.sections:
        report["real"] = real_data(a.real_reps)
    print(json.dumps(report, indent=1 if a.json else None))


if __name__ == "__main__":
    main()
