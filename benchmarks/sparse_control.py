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

The training data is the synthetic rss2007 set for run seed 0 (what the quickstart uses); the
embedder is fitted once per kind, the user's generator is seeded per trial.

    .venv/bin/python benchmarks/sparse_control.py --json            # 10 seeds, everything
    .venv/bin/python benchmarks/sparse_control.py --seeds 2 --embedders bp-isomap --json
    .venv/bin/python benchmarks/sparse_control.py --embedders bp-isomap \
        --user '{"target_width": 0.006}' --json                     # a more precise person
    .venv/bin/python benchmarks/sparse_control.py --config configs/dlr_hand_real_mocap.yaml

``--config RUN.yaml`` takes the dataset, embedder (with its ``to_pose_method``), robot (with
its scene), the simulated user's and the grasp planner's settings (tasks, knuckles) from a run
config instead (``--robot`` and ``--user`` still override); ``--embedders``/``--mappings`` do
not apply then.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

EMBEDDERS: dict[str, dict[str, Any]] = {
    "pca": {"type": "pca"},
    "isomap": {"type": "isomap", "n_neighbors": 8},
    "windowed-isomap": {"type": "windowed-isomap", "n_neighbors": 8},
    "bp-isomap": {"type": "bp-isomap", "n_neighbors": 8},
}
# the quickstart's robot settings (physics at 120 Hz); --robot overrides them
ROBOT: dict[str, Any] = {"time_step": 1.0 / 120.0}
SCENE = {
    "objects": [
        {"name": "water_bottle", "position": [0.3, -0.15]},
        {"name": "eraser", "position": [0.3, 0.15], "yaw": 1.5707963, "stand": "side"},
    ]
}


def load_data() -> Any:
    from sparsectl import build
    from sparsectl.pipeline import slot_rng

    ds = build(
        "datasets", {"type": "synthetic-hand", "preset": "rss2007"}, rng=slot_rng(0, "dataset")
    )
    with ds:
        return ds.load()


def fit(kind: str, data: Any) -> tuple[Any, float]:
    from sparsectl import build

    emb = build("embedders", {**EMBEDDERS[kind], "to_pose_method": "nearest"})
    t0 = time.perf_counter()
    emb.fit_sequence(data)
    return emb, time.perf_counter() - t0


def trial(
    emb: Any,
    data: Any,
    seed: int,
    rate: float = 60.0,
    max_s: float = 40.0,
    user_cfg: dict[str, Any] | None = None,
    robot_cfg: dict[str, Any] | None = None,
    grasp_cfg: dict[str, Any] | None = None,
    robot_base: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One simulated user doing the tasks; the loop of the pipeline, without a recording.

    ``robot_base`` (default: the quickstart's robot and scene) and ``grasp_cfg`` (default: the
    subspace planner's defaults, both tasks) come from ``--config``.
    """
    from sparsectl import build
    from sparsectl.plugin import Tick

    base = robot_base if robot_base is not None else {"scene": SCENE, **ROBOT}
    robot = build(
        "robots",
        {"type": "dlr-hit-hand", **base, **(robot_cfg or {})},
        rng=np.random.default_rng(seed),
    )
    robot.open()
    user = build(
        "inputs",
        {"type": "simulated-user", **(user_cfg or {})},
        embedder=emb,
        data=data,
        rng=np.random.default_rng(seed),
    )
    planner = build(
        "grasp",
        {"type": "subspace", **(grasp_cfg or {})},
        embedder=emb,
        data=data,
        robot=robot,
        rng=np.random.default_rng(seed),
    )
    try:
        user.open()
        planner.open()
        dt = 1.0 / rate
        wall = time.perf_counter()
        for i in range(int(max_s * rate)):
            t = i * dt
            events = user.poll(t)
            tick = Tick(i, t, dt, events, robot.state(), ())
            cmd = planner.step(tick)
            if cmd is not None:
                robot.apply(cmd)
            robot.step(dt)
            user.feedback(tick)
            if planner.done():
                break
        wall = time.perf_counter() - wall
        m = planner.metrics()
        return {
            "tasks": m["tasks"],
            "path_length": user.metrics()["path_length"] / user.extent,
            "sim_s": (i + 1) * dt,
            "wall_s": wall,
            "event_to_targets_ms": m.get("event_to_targets_ms"),
        }
    finally:
        planner.close()
        user.close()
        robot.close()


def smoothness(
    emb: Any,
    data: Any,
    n: int = 120,
    interpolate: str = "joints",
    grasp_cfg: dict[str, Any] | None = None,
) -> dict[str, float]:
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


def summarise(trials: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    names = [r["task"] for r in trials[0]["tasks"]] if trials and trials[0]["tasks"] else []
    for name in names:
        rows = [
            next(r for r in t["tasks"] if r["task"] == name)
            for t in trials
            if any(r["task"] == name for r in t["tasks"])
        ]
        ok = [r for r in rows if r["success"]]
        ttg = [r["time_to_grasp_s"] for r in ok if r["time_to_grasp_s"] is not None]
        out[name] = {
            "trials": len(rows),
            "success_rate": round(len(ok) / len(rows), 4) if rows else None,
            "time_to_grasp_s_mean": round(float(np.mean(ttg)), 3) if ttg else None,
            "outcomes": {
                o: sum(r["outcome"] == o for r in rows)
                for o in sorted({r["outcome"] for r in rows})
            },
        }
    out["path_length_per_extent_mean"] = round(
        float(np.mean([t["path_length"] for t in trials])), 3
    )
    lat = [t["event_to_targets_ms"]["p99"] for t in trials if t.get("event_to_targets_ms")]
    out["event_to_targets_p99_ms_median_over_trials"] = (
        round(float(np.median(lat)), 4) if lat else None
    )
    sim = sum(t["sim_s"] for t in trials)
    wall = sum(t["wall_s"] for t in trials)
    out["realtime_factor"] = round(sim / wall, 2) if wall else None
    return out


def _section(section: Any) -> dict[str, Any]:
    """A validated plugin section as the dict ``build`` takes (without its type)."""
    return {} if section is None else section.model_dump(exclude={"type"})


def config_run(args: argparse.Namespace) -> int:
    """``--config``: the run config's own data, embedder, robot, user and tasks."""
    from pathlib import Path

    from sparsectl import build
    from sparsectl import config as cfg
    from sparsectl.pipeline import slot_rng

    run = cfg.load(args.config)
    if run.dataset is None or run.embedder is None:
        raise SystemExit(f"{args.config}: needs a dataset and an embedder section")
    base_dir = Path(run.base_dir) if run.base_dir else None
    ds = build(
        "datasets",
        {"type": run.dataset.type, **_section(run.dataset)},
        rng=slot_rng(run.seed, "dataset"),
        base_dir=base_dir,
    )
    with ds:
        data = ds.load()
    emb = build(
        "embedders",
        {"type": run.embedder.type, **_section(run.embedder)},
        rng=slot_rng(run.seed, "embedder"),
    )
    t0 = time.perf_counter()
    emb.fit_sequence(data)
    fit_s = time.perf_counter() - t0
    robot_base = _section(run.robot)
    grasp_cfg = _section(run.grasp)
    user_cfg = {**_section(run.input), **args.user}
    trials = [
        trial(
            emb,
            data,
            seed,
            max_s=run.loop.duration_s,
            user_cfg=user_cfg,
            robot_cfg=args.robot,
            grasp_cfg=grasp_cfg,
            robot_base=robot_base,
        )
        for seed in range(args.seeds)
    ]
    key = f"{run.name}: {run.embedder.type}/{emb.to_pose_method}"
    summary = summarise(trials)
    tasks = {k: v for k, v in summary.items() if isinstance(v, dict) and "success_rate" in v}
    results = {
        "config": args.config,
        "seeds": args.seeds,
        "frames": int(np.count_nonzero(data.mask)),
        "runs": {
            key: {
                "fit_s": round(fit_s, 3),
                **summary,
                "smoothness": smoothness(emb, data, args.grid, grasp_cfg=grasp_cfg),
                "per_user": [{r["task"]: r["outcome"] for r in t["tasks"]} for t in trials],
            }
        },
        "goals": {
            "success_ge_95pct": all((v["success_rate"] or 0) >= 0.95 for v in tasks.values())
        },
    }
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        s = ", ".join(f"{k} {v['success_rate']:.0%} {v['outcomes']}" for k, v in tasks.items())
        r = results["runs"][key]
        print(f"{key}: {s}  p99 jump {r['smoothness']['jump_p99_rad_per_extent']}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10, help="simulated users per combination")
    ap.add_argument("--embedders", nargs="*", default=list(EMBEDDERS), choices=list(EMBEDDERS))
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
    args = ap.parse_args(argv)
    if args.config:
        return config_run(args)
    data = load_data()
    results: dict[str, Any] = {
        "user": args.user,
        "robot": args.robot,
        "seeds": args.seeds,
        "frames": int(np.count_nonzero(data.mask)),
        "runs": {},
    }
    for kind in args.embedders:
        emb, fit_s = fit(kind, data)
        for mapping in args.mappings:
            emb.set_params(to_pose_method=mapping)
            emb._clear_cache()
            key = f"{kind}/{mapping}"
            trials = [
                trial(emb, data, seed, user_cfg=args.user, robot_cfg=args.robot)
                for seed in range(args.seeds)
            ]
            results["runs"][key] = {
                "fit_s": round(fit_s, 3),
                **summarise(trials),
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
