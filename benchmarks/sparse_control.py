"""Sparse control evaluation: embedders x to_pose mappings x simulated users, and smoothness.

For each embedder (PCA, Isomap, windowed Isomap, BP-Isomap) and each ``to_pose`` mapping
(nearest, barycentric), the simulated user performs seed 000's two tasks (power grasp of the
bottle, precision grasp of the eraser) with the DLR/HIT hand, once per user seed. Reported per
task: success rate, time to grasp (mean over the successes), cursor path length (in units of
the embedding's extent, so embedders compare). Control smoothness: over a dense grid of the
control space (points inside the embedding's hull), the joint-space jump between neighbouring
grid points per unit of cursor movement (max-norm over the 13 joints, radians per extent):
max and p99; the seeds' "violent changes in the hand pose from a small mouse movement". The
joint targets are the subspace planner's (default ``interpolate: joints``: the embedder's blend
of the retargeted training poses); ``smoothness_pose_blend`` is the same for ``interpolate:
poses`` (the blended pose retargeted).

The trials are a sweep (docs/sweeps.md): configs/sweeps/grasp_embedders_users.yaml (the
quickstart's hand, scene, physics, loop and user with the four embedders, k = 8, and the two
mappings) narrowed to ``--embedders``, ``--mappings`` and ``--seeds`` users, or with ``--config``
that run config over ``--seeds`` users. The sweep engine runs them (one after another in this
process; ``--workers N``: N at once on a local Ray instance) and its results table, one row per
user, is what the figures are computed from. A run is one simulated user, the run's seed: the
hand, the user and the planner each draw from ``default_rng(seed)``. The training data is the
base config's (the quickstart's: the synthetic rss2007 set), drawn once from the base config's
own seed (0) and shared by every user; each embedder is fitted on it once, as ``sparsectl run``
fits it (``to_pose`` only maps after the fit, so the mappings share the fit). ``sparsectl sweep``
of the same file instead draws each user's data from the user's seed.

    .venv/bin/python benchmarks/sparse_control.py --json            # 10 seeds, everything
    .venv/bin/python benchmarks/sparse_control.py --seeds 2 --embedders bp-isomap --json
    .venv/bin/python benchmarks/sparse_control.py --embedders bp-isomap \
        --user '{"target_width": 0.006}' --json                     # a more precise person
    .venv/bin/python benchmarks/sparse_control.py --config configs/dlr_hand_real_mocap.yaml
    .venv/bin/python benchmarks/sparse_control.py --workers 2 --out sweeps   # on Ray, kept

``--config RUN.yaml`` takes the dataset, embedder (with its ``to_pose_method``), robot (with
its scene), loop, the simulated user's and the grasp planner's settings (tasks, knuckles) from
a run config instead (``--robot`` and ``--user`` still override, as ``--set robot.KEY=...`` and
``input.KEY=...`` of every run); ``--embedders``/``--mappings`` do not apply then. ``--out
ROOT`` keeps the sweep folder (plan, run folders, results.csv) under ROOT (default: a
temporary folder, removed).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ROOT / "configs" / "sweeps" / "grasp_embedders_users.yaml"


def sweep_file() -> dict[str, Any]:
    """The grasp sweep's file: its embedder axis is this benchmark's embedders."""
    return yaml.safe_load(SWEEP.read_text(encoding="utf-8"))


EMBEDDERS: list[str] = list(sweep_file()["grid"]["embedder"])


def user_sweep(args: argparse.Namespace, folder: Path) -> Any:
    """The runs: the grasp sweep narrowed to the options (or a sweep of ``--config``), users
    0..seeds-1, ``--user`` and ``--robot`` as overrides of every run. The sweep file is written
    to ``folder`` (the sweep folder keeps a copy, as of any sweep)."""
    from sparsectl.sweep import load_sweep

    if args.config:
        doc: dict[str, Any] = {"name": "sparse_control", "base": str(Path(args.config).resolve())}
    else:
        doc = sweep_file()
        doc.update(name="sparse_control", base=str((SWEEP.parent / doc["base"]).resolve()))
        axis = doc["grid"]["embedder"]
        doc["grid"]["embedder"] = {kind: axis[kind] for kind in args.embedders}
        doc["grid"]["embedder.to_pose_method"] = list(args.mappings)
    doc["seeds"] = args.seeds
    path = folder / "sparse_control.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    overrides = [f"input.{k}={json.dumps(v)}" for k, v in args.user.items()]
    overrides += [f"robot.{k}={json.dumps(v)}" for k, v in args.robot.items()]
    return load_sweep(path, overrides)


def fit_key(run: Any) -> str:
    """Runs with the same data and embedder share one fit; ``to_pose_method`` maps after it."""
    embedder = run.embedder.model_dump(mode="json", exclude={"to_pose_method"})
    return json.dumps([run.dataset.model_dump(mode="json"), embedder, run.base_dir], sort_keys=True)


def fit_all(sweep: Any, data_seed: int) -> dict[str, tuple[Any, Any, float]]:
    """fit_key -> (data, fitted embedder, fit seconds): each distinct data + embedder of the
    sweep's runs loaded and fitted once, as ``sparsectl run`` would for seed ``data_seed``
    (the model cache is not used: the fit is timed)."""
    from sparsectl.pipeline import Pipeline
    from sparsectl.sweep.engine import fit_config

    fitted: dict[str, tuple[Any, Any, float]] = {}
    for spec in sweep.runs:
        key = fit_key(spec.config)
        if key in fitted:
            continue
        run = fit_config(spec.config).model_copy(update={"seed": data_seed})
        pipe = Pipeline(run, use_cache=False)
        try:
            pipe.build()
        finally:
            pipe.close()
        fitted[key] = (pipe.data, pipe.plugins["embedder"], pipe.fit_info["fit_s"])
    return fitted


def trial(emb: Any, data: Any, run: Any) -> dict[str, Any]:
    """One simulated user (the run's seed) doing the run's tasks with a fitted embedder: the
    pipeline's loop and plugin metrics, without a recording; the hand, the user and the
    planner each seeded with ``default_rng(seed)``. Returns the run's metrics."""
    from sparsectl import build
    from sparsectl.pipeline import Pipeline

    pipe = Pipeline(run)  # no run folder: no recording
    rng = np.random.default_rng
    robot = pipe.plugins["robot"] = build("robots", run.robot, rng=rng(run.seed))
    try:
        robot.open()
        user = pipe.plugins["input"] = build(
            "inputs", run.input, embedder=emb, data=data, rng=rng(run.seed)
        )
        planner = pipe.plugins["grasp"] = build(
            "grasp", run.grasp, embedder=emb, data=data, robot=robot, rng=rng(run.seed)
        )
        user.open()
        planner.open()
        metrics: dict[str, Any] = dict(pipe.loop())
        metrics.update(pipe.plugin_metrics())
        metrics["input"]["path_length_per_extent"] = metrics["input"]["path_length"] / user.extent
    finally:
        errors = pipe.close()
    if errors:
        raise RuntimeError(f"closing the plugins: {errors}")
    return metrics


@dataclass
class UserTrials:
    """The sweep's runner (:data:`sparsectl.sweep.engine.Runner`): each run is :func:`trial`
    with the run's embedder, fitted once by :func:`fit_all`, set to the run's mapping."""

    fitted: dict[str, tuple[Any, Any, float]]

    def __call__(self, run: Any, run_dir: Path, use_cache: bool) -> dict[str, Any]:
        data, emb, _ = mapped(self.fitted, run)
        return trial(emb, data, run)


def mapped(fitted: dict[str, tuple[Any, Any, float]], run: Any) -> tuple[Any, Any, float]:
    """The run's (data, fitted embedder, fit seconds), the embedder set to the run's mapping."""
    data, emb, fit_s = fitted[fit_key(run)]
    if emb.to_pose_method != run.embedder.to_pose_method:
        emb.set_params(to_pose_method=run.embedder.to_pose_method)
        emb._clear_cache()  # as after any set_params: nothing built for the old one is reused
    return data, emb, fit_s


def smoothness(
    emb: Any,
    data: Any,
    n: int = 120,
    interpolate: str = "joints",
    grasp_cfg: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Joint-space jumps per unit of cursor movement over an n x n grid inside the hull.

    The joint targets are the subspace planner's own (``joint_targets_for``, before its
    smoothing and rate limit) with no task running, for its ``interpolate`` mode.
    """
    from scipy.spatial import Delaunay

    from sparsectl import build

    robot = build("robots", {"type": "dlr-hit-hand"})
    robot.open()
    planner = build(
        "grasp",
        {"type": "subspace", **(grasp_cfg or {}), "tasks": [], "interpolate": interpolate},
        embedder=emb,
        data=data,
        robot=robot,
        rng=np.random.default_rng(0),
    )
    try:
        planner.open()
        E = np.asarray(emb.embedding_)
        lo, hi = E.min(axis=0), E.max(axis=0)
        extent = float(np.linalg.norm(hi - lo))
        xs = np.linspace(lo[0], hi[0], n)
        ys = np.linspace(lo[1], hi[1], n)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        G = np.c_[gx.ravel(), gy.ravel()]
        inside = (Delaunay(E).find_simplex(G) >= 0).reshape(n, n)
        Q = np.array([planner.joint_targets_for(z) for z in G]).reshape(n, n, -1)
        P = emb.to_pose(G).reshape(n, n, -1)
    finally:
        planner.close()
        robot.close()
    jumps, pose_jumps = [], []
    for axis, step in ((0, xs[1] - xs[0]), (1, ys[1] - ys[0])):
        dq = np.abs(np.diff(Q, axis=axis)).max(axis=2)
        dp = np.abs(np.diff(P, axis=axis)).max(axis=2)
        ok = inside[1:, :] & inside[:-1, :] if axis == 0 else inside[:, 1:] & inside[:, :-1]
        jumps.append(dq[ok] / (step / extent))
        pose_jumps.append(dp[ok] / (step / extent))
    J = np.concatenate(jumps)
    PJ = np.concatenate(pose_jumps)
    return {
        "grid": n,
        "interpolate": interpolate,
        "pairs": int(J.size),
        "jump_max_rad_per_extent": round(float(J.max()), 3),
        "jump_p99_rad_per_extent": round(float(np.percentile(J, 99)), 3),
        "jump_median_rad_per_extent": round(float(np.median(J)), 3),
        # the same in the pose space (human fingertips, m per extent): the mapping alone
        "pose_jump_max_m_per_extent": round(float(PJ.max()), 4),
        "pose_jump_p99_m_per_extent": round(float(np.percentile(PJ, 99)), 4),
    }


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures of one embedder/mapping from its users' rows of the results table."""
    out: dict[str, Any] = {}
    tasks = [
        k.removeprefix("grasp.tasks.").removesuffix(".outcome")
        for k in (rows[0] if rows else {})
        if k.startswith("grasp.tasks.") and k.endswith(".outcome")
    ]
    for name in tasks:
        col = f"grasp.tasks.{name}."
        done = [r for r in rows if r.get(col + "outcome") is not None]
        ok = [r for r in done if r[col + "success"]]
        ttg = [r[col + "time_to_grasp_s"] for r in ok if r[col + "time_to_grasp_s"] is not None]
        out[name] = {
            "trials": len(done),
            "success_rate": round(len(ok) / len(done), 4) if done else None,
            "time_to_grasp_s_mean": round(float(np.mean(ttg)), 3) if ttg else None,
            "outcomes": {
                o: sum(r[col + "outcome"] == o for r in done)
                for o in sorted({r[col + "outcome"] for r in done})
            },
        }
    out["path_length_per_extent_mean"] = round(
        float(np.mean([r["input.path_length_per_extent"] for r in rows])), 3
    )
    lat = [r["grasp.event_to_targets_ms.p99"] for r in rows]
    lat = [v for v in lat if v is not None]
    out["event_to_targets_p99_ms_median_over_trials"] = (
        round(float(np.median(lat)), 4) if lat else None
    )
    sim = sum(r["sim_time_s"] for r in rows)
    wall = sum(r["loop_wall_s"] for r in rows)
    out["realtime_factor"] = round(sim / wall, 2) if wall else None
    return out


def run_users(args: argparse.Namespace) -> tuple[Any, dict[str, Any], dict[int, list]]:
    """Fit, run the sweep, read its table: (sweep, fits, point -> its rows in seed order)."""
    from sparsectl import config as cfg
    from sparsectl.sweep import results, run_sweep

    with tempfile.TemporaryDirectory(prefix="sparse-control-") as tmp:
        sweep = user_sweep(args, Path(tmp))
        fitted = fit_all(sweep, data_seed=cfg.load(sweep.base).seed)
        # the sweep's progress and summary on stderr: stdout is the benchmark's JSON
        with contextlib.redirect_stdout(sys.stderr):
            res = run_sweep(
                sweep,
                Path(args.out) if args.out else Path(tmp) / "sweeps",
                workers=args.workers,
                in_process=args.workers == 1,
                runner=UserTrials(fitted),
                use_cache=False,
            )
    bad = [o for o in res.outcomes if o.status != "ok"]
    if bad:
        raise SystemExit(f"{len(bad)} run(s) failed: {bad[0].metrics.get('error')}")
    points: dict[int, list] = {}
    for row in results.rows(sweep, res.outcomes):
        points.setdefault(row["point"], []).append(row)
    return sweep, fitted, points


def _first(sweep: Any, point: int) -> Any:
    return next(r for r in sweep.runs if r.point == point).config


def config_run(args: argparse.Namespace) -> int:
    """``--config``: the run config's own data, embedder, robot, loop, user and tasks."""
    sweep, fitted, points = run_users(args)
    (rows,) = points.values()
    run = _first(sweep, 0)
    data, emb, fit_s = mapped(fitted, run)
    key = f"{run.name}: {run.embedder.type}/{run.embedder.to_pose_method}"
    summary = summarise(rows)
    tasks = {k: v for k, v in summary.items() if isinstance(v, dict) and "success_rate" in v}
    grasp_cfg = _section(run.grasp)
    smooth = smoothness(emb, data, args.grid, grasp_cfg=grasp_cfg)
    goals: dict[str, Any] = {
        "success_ge_95pct": all((v["success_rate"] or 0) >= 0.95 for v in tasks.values())
    }
    if run.embedder.to_pose_method != "nearest":
        # the smoothness goal compares the config's mapping with nearest-neighbour mapping
        near_run = run.model_copy(deep=True)
        near_run.embedder.to_pose_method = "nearest"
        _, near_emb, _ = mapped(fitted, near_run)
        near = smoothness(near_emb, data, args.grid, grasp_cfg=grasp_cfg)
        mapped(fitted, run)  # back to the config's mapping
        ratio = near["jump_p99_rad_per_extent"] / max(smooth["jump_p99_rad_per_extent"], 1e-12)
        goals["p99_jump_nearest"] = near["jump_p99_rad_per_extent"]
        goals["p99_jump_nearest_over_config"] = round(ratio, 2)
        goals["p99_jump_3x_smaller"] = ratio >= 3.0
    results = {
        "config": args.config,
        "seeds": args.seeds,
        "frames": int(np.count_nonzero(data.mask)),
        "runs": {
            key: {
                "fit_s": round(fit_s, 3),
                **summary,
                "smoothness": smooth,
                "per_user": [{t: r[f"grasp.tasks.{t}.outcome"] for t in tasks} for r in rows],
            }
        },
        "goals": goals,
    }
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        s = ", ".join(f"{k} {v['success_rate']:.0%} {v['outcomes']}" for k, v in tasks.items())
        r = results["runs"][key]
        print(f"{key}: {s}  p99 jump {r['smoothness']['jump_p99_rad_per_extent']}")
    return 0


def _section(section: Any) -> dict[str, Any]:
    """A validated plugin section as the dict ``build`` takes (without its type)."""
    return {} if section is None else section.model_dump(exclude={"type"})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10, help="simulated users per combination")
    ap.add_argument("--embedders", nargs="*", default=EMBEDDERS, choices=EMBEDDERS)
    ap.add_argument("--mappings", nargs="*", default=["nearest", "barycentric"])
    ap.add_argument("--grid", type=int, default=120, help="smoothness grid size per axis")
    ap.add_argument(
        "--user",
        type=json.loads,
        default={},
        help="simulated-user config overrides as JSON, e.g. '{\"target_width\": 0.006}'",
    )
    ap.add_argument(
        "--robot",
        type=json.loads,
        default={},
        help="dlr-hit-hand config overrides as JSON (default: the quickstart's 120 Hz "
        "physics), e.g. '{\"time_step\": 0.0041666}' for PyBullet's 240 Hz",
    )
    ap.add_argument("--json", action="store_true", help="print JSON (else a table)")
    ap.add_argument(
        "--config", metavar="RUN.yaml", help="dataset, embedder, robot, user and tasks from here"
    )
    ap.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="users at once: 1 (default) one after another in this process, else N on a local "
        "Ray instance",
    )
    ap.add_argument("--out", metavar="ROOT", help="keep the sweep folder under ROOT")
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers {args.workers}: must be at least 1")
    if args.config:
        return config_run(args)
    sweep, fitted, points = run_users(args)
    data = next(iter(fitted.values()))[0]
    results: dict[str, Any] = {
        "user": args.user,
        "robot": args.robot,
        "seeds": args.seeds,
        "frames": int(np.count_nonzero(data.mask)),
        "runs": {},
    }
    for point, rows in points.items():
        run = _first(sweep, point)
        data, emb, fit_s = mapped(fitted, run)
        labels = next(r for r in sweep.runs if r.point == point).labels()
        key = f"{labels['embedder']}/{labels['embedder.to_pose_method']}"
        results["runs"][key] = {
            "fit_s": round(fit_s, 3),
            **summarise(rows),
            "smoothness": smoothness(emb, data, args.grid),
            # the alternative: retargeting the blended pose (planner interpolate: poses)
            "smoothness_pose_blend": smoothness(emb, data, args.grid, "poses"),
        }
        print(f"{key}: done", file=sys.stderr)
    runs = results["runs"]
    goals: dict[str, Any] = {}
    bp = runs.get("bp-isomap/barycentric")
    if bp is not None:
        goals["bp_isomap_barycentric_success_ge_95pct"] = all(
            (v.get("success_rate") or 0) >= 0.95
            for k, v in bp.items()
            if isinstance(v, dict) and "success_rate" in v
        )
        near = runs.get("bp-isomap/nearest")
        if near is not None:
            ratio = near["smoothness"]["jump_p99_rad_per_extent"] / max(
                bp["smoothness"]["jump_p99_rad_per_extent"], 1e-12
            )
            goals["p99_jump_nearest_over_barycentric"] = round(ratio, 2)
            goals["p99_jump_3x_smaller"] = ratio >= 3.0
    results["goals"] = goals
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for key, r in runs.items():
            tasks = {k: v for k, v in r.items() if isinstance(v, dict) and "success_rate" in v}
            s = ", ".join(f"{k} {v['success_rate']:.0%}" for k, v in tasks.items())
            print(f"{key:30s} {s}  p99 jump {r['smoothness']['jump_p99_rad_per_extent']}")
        print(goals)
    return 0


if __name__ == "__main__":
    sys.exit(main())
