"""PRM planning benchmark (issue 10): 20 seeded scenes, 1-3 obstacles between start and goal.

Each scene: the ``aubo-i5`` on its table, the tool (pointing down) starting 12 cm above the table
on one side (y ~ -0.3 m) and sent to the other side (y ~ +0.3 m); 1-3 static 6 x 6 x 25 cm
obstacles stand near the straight line between the two. The planner must find a collision-free
path (the goal is 'success'); the path is then re-checked at 4x finer resolution in a fresh
planning world with no margin, and (``--execute``) run on the robot in the physics simulation,
counting contacts with the obstacles.

    .venv/bin/python benchmarks/planning.py --json [--scenes 20] [--variant ee|joint] [--execute]

Prints JSON: success rate, median/p90 planning time (s), path lengths, and per-scene rows.
Goal of the issue: success >= 95 %, median planning time < 0.5 s.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # BLAS threads spin on a shared machine

import numpy as np

from sparsectl.plugins.robots.bullet.client import c_stdout_to_stderr


def scene(seed: int) -> tuple[dict, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1000 + seed)
    n_obs = 1 + seed % 3
    start = np.array([rng.uniform(0.2, 0.4), rng.uniform(-0.35, -0.25), 0.72 + 0.12])
    goal = np.array([rng.uniform(0.2, 0.4), rng.uniform(0.25, 0.35), 0.72 + 0.12])
    objs = []
    fracs = np.sort(rng.uniform(0.3, 0.7, n_obs))
    for k, f in enumerate(fracs):
        p = start + f * (goal - start)
        x = float(p[0] + rng.uniform(-0.05, 0.05))
        y = float(p[1] + (k - (n_obs - 1) / 2) * 0.02)
        objs.append(
            {
                "name": "obstacle",
                "label": f"obstacle_{k}",
                "position": [x, y],
                "yaw": float(rng.uniform(-1, 1)),
            }
        )
    return {"objects": objs}, start, goal


def run(seed: int, variant: str, execute: bool) -> dict:
    from sparsectl.geometry import matrix_to_quat
    from sparsectl.plugins.grasp.roadmap.core import PlanningWorld, obstacles_from_scene
    from sparsectl.plugins.grasp.roadmap.planner import ArmMotion, PRMSettings, down_rotation
    from sparsectl.plugins.robots.aubo_i5 import AuboI5

    sc, start, goal = scene(seed)
    robot = AuboI5({"scene": sc}, rng=np.random.default_rng(seed)).open()
    rng = np.random.default_rng(seed)
    row: dict = {"seed": seed, "obstacles": len(sc["objects"])}
    try:
        obstacles = obstacles_from_scene(robot.scene)
        settings = PRMSettings(variant=variant)
        motion = ArmMotion(robot, settings, obstacles, rng)
        q_start, why = motion.goal_ik(
            start, down_rotation(0.0), robot.joint_positions()[motion.idx]
        )
        if q_start is None:
            row["status"] = f"start {why}"
            return row
        robot.reset_joints(motion.full(q_start, robot.targets))
        t0 = time.perf_counter()
        res, traj = motion.plan_to(goal, down_rotation(0.0), q_start)
        row["planning_s"] = time.perf_counter() - t0
        row.update(res.summary())
        row["planning_s"] = round(time.perf_counter() - t0, 5)
        if traj is None:
            return row
        row["duration_s"] = round(traj.duration, 3)
        # independent re-check: fresh world, no margin, 4x finer steps
        pos, rot = robot.base_pose()
        fixed = {n: v for n, v in robot.all_joint_positions().items() if n not in motion.joints}
        with PlanningWorld(
            robot.urdf(),
            pos,
            matrix_to_quat(rot),
            motion.joints,
            obstacles,
            margin=0.0,
            fixed=fixed,
        ) as check:
            free = all(
                check.segment_free(a, b, settings.resolution / 4)
                for a, b in zip(res.path, res.path[1:], strict=False)
            )
        row["recheck_free"] = bool(free)
        tool, _ = motion.tool_pose(res.path[-1])
        row["goal_error_m"] = round(float(np.linalg.norm(tool - goal)), 5)
        if execute:
            labels = {o.label for o in obstacles if o.label.startswith("obstacle")}
            hits, dt, t = 0, 1 / 240, 0.0
            while t < traj.duration + 1.0:
                robot.set_joint_targets(motion.full(traj(t), robot.targets))
                robot.step(dt)
                hits += sum(1 for c in robot.contacts() if c["other"] in labels)
                t += dt
            row["executed_obstacle_contacts"] = hits
            row["executed_goal_error_m"] = round(
                float(np.linalg.norm(robot.link_pose("tcp")[0] - goal)), 4
            )
        motion.close()
    finally:
        robot.close()
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON only")
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--variant", choices=("ee", "joint"), default="ee")
    ap.add_argument("--execute", action="store_true", help="also run each path in the physics")
    a = ap.parse_args(argv)
    cpu0 = time.process_time()
    with c_stdout_to_stderr():
        rows = [run(s, a.variant, a.execute) for s in range(a.scenes)]
    ok = [r for r in rows if r.get("status") == "ok" and r.get("recheck_free", False)]
    times = [r["planning_s"] for r in rows if "planning_s" in r]
    out = {
        "benchmark": "planning",
        "variant": a.variant,
        "scenes": a.scenes,
        "success_rate": len(ok) / max(1, a.scenes),
        "median_planning_s": round(float(np.median(times)), 4) if times else None,
        "p90_planning_s": round(float(np.percentile(times, 90)), 4) if times else None,
        "median_path_length_rad": round(float(np.median([r["path_length_rad"] for r in ok])), 4)
        if ok
        else None,
        "direct_paths": sum(1 for r in ok if r.get("nodes", 0) == 0),
        "cpu_s": round(time.process_time() - cpu0, 2),
        "goal": {"success_rate": 0.95, "median_planning_s": 0.5},
        "rows": rows,
    }
    if a.execute:
        out["executed_obstacle_contacts"] = sum(
            r.get("executed_obstacle_contacts", 0) for r in rows
        )
    json.dump(out, sys.stdout, indent=None if a.json else 2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
