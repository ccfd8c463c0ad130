"""Robot speed and accuracy (issue 5 goals). Prints JSON.

- physics: the DLR/HIT hand with two objects (water bottle, eraser) on the table at 240 Hz,
  headless; goal >= 5x real time. Also the other robots' real-time factors.
- fingertip IK: whole-hand closed-form solve, warm-started, on random reachable targets
  (fingertips of random joint angles within the limits); goal < 0.2 ms and < 1 mm.
- arm IK: AUBO-i5 TCP pose (position + orientation) from a warm start 0.1 rad away, on random
  reachable poses; bionic arm palm-centre position.

    .venv/bin/python benchmarks/robots.py [--json] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from typing import Any

import numpy as np


def _realtime(
    cls: Any, cfg: dict[str, Any], sim_seconds: float, repeats: int
) -> tuple[float, float]:
    """Median real-time factors by wall clock and by this process's CPU time.

    On the shared 2-core machine the wall clock mostly measures the other users' load; CPU time
    is what one idle core would need (PyBullet DIRECT is single-threaded).
    """
    wall, cpu = [], []
    robot = cls(cfg)
    with robot:
        for _ in range(repeats):
            robot.reset(0)
            t, c = time.perf_counter(), time.process_time()
            robot.step(sim_seconds)
            wall.append(sim_seconds / (time.perf_counter() - t))
            cpu.append(sim_seconds / max(time.process_time() - c, 1e-9))
    return statistics.median(wall), statistics.median(cpu)


def bench_physics(quick: bool) -> dict[str, Any]:
    from sparsectl.plugins.robots.aubo_i5 import AuboI5
    from sparsectl.plugins.robots.bionic_arm import BionicArm
    from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand
    from sparsectl.plugins.robots.marker_hand import MarkerHand

    seconds, reps = (2.0, 1) if quick else (5.0, 3)
    objects = [
        {"name": "water_bottle", "position": (0.3, 0.0)},
        {"name": "eraser", "position": (0.1, 0.25)},
    ]
    hand_cfg = {"scene": {"objects": objects}, "monitor": "water_bottle"}
    runs = {
        "dlr_hand_two_objects_240hz": _realtime(DlrHitHand, hand_cfg, seconds, reps),
        "aubo_i5_240hz": _realtime(AuboI5, {}, seconds, reps),
        "bionic_arm_240hz": _realtime(BionicArm, {}, seconds, reps),
        "marker_hand_960hz": _realtime(MarkerHand, {}, seconds / 2, reps),
    }
    out: dict[str, Any] = {}
    for name, (wall, cpu) in runs.items():
        out[f"{name}_realtime_factor_wall"] = wall
        out[f"{name}_realtime_factor_cpu"] = cpu
    out["load_average_1min"] = os.getloadavg()[0]
    out["dlr_hand_goal_5x_met_wall"] = runs["dlr_hand_two_objects_240hz"][0] >= 5.0
    out["dlr_hand_goal_5x_met_cpu"] = runs["dlr_hand_two_objects_240hz"][1] >= 5.0
    return out


def bench_fingertip_ik(quick: bool) -> dict[str, Any]:
    from sparsectl.plugins.robots.dlr_hit_hand import FingertipIK, hand_limits

    ik = FingertipIK()
    lim = hand_limits()
    rng = np.random.default_rng(0)
    n = 300 if quick else 3000
    qs = rng.uniform(lim[:, 0], lim[:, 1], size=(n, 13))
    targets = [ik.forward(q) for q in qs]
    # warm start: the previous solution, as in a control loop following a moving target
    errors, times = [], []
    warm = qs[0]
    for q, tgt in zip(qs, targets, strict=True):
        t = time.perf_counter()
        sol, err = ik.solve(tgt, warm)
        times.append(time.perf_counter() - t)
        errors.append(float(err.max()))
        warm = q
    return {
        "fingertip_ik_solves": n,
        "fingertip_ik_median_ms": 1e3 * statistics.median(times),
        "fingertip_ik_p95_ms": 1e3 * float(np.percentile(times, 95)),
        "fingertip_ik_max_error_mm": 1e3 * max(errors),
        "fingertip_ik_goal_met": 1e3 * statistics.median(times) < 0.2 and max(errors) < 1e-3,
    }


def bench_arm_ik(quick: bool) -> dict[str, Any]:
    from sparsectl.plugins.robots.aubo_i5 import AuboI5
    from sparsectl.plugins.robots.bionic_arm import BionicArm
    from sparsectl.plugins.robots.bullet.kinematics import _log_so3

    rng = np.random.default_rng(1)
    n = 50 if quick else 300
    arm = AuboI5()
    kin = arm.kinematics
    mask = np.array([True] * 6 + [False])
    times, pos_err, rot_err = [], [], []
    for _ in range(n):
        q = np.zeros(7)
        q[:6] = rng.uniform(-2.5, 2.5, 6)
        goal = kin.forward("tcp", q)
        start = q + np.concatenate([rng.normal(0, 0.1, 6), [0.0]])
        t = time.perf_counter()
        sol, _ = kin.inverse_position(
            "tcp", goal[:3, 3], start, joints=mask, target_rot=goal[:3, :3], iterations=60
        )
        times.append(time.perf_counter() - t)
        got = kin.forward("tcp", sol)
        pos_err.append(float(np.linalg.norm(got[:3, 3] - goal[:3, 3])))
        rot_err.append(float(np.linalg.norm(_log_so3(goal[:3, :3] @ got[:3, :3].T))))
    bionic = BionicArm()
    btimes, berr = [], []
    lim = bionic.joint_limits
    for _ in range(n):
        q = np.zeros(11)
        q[:5] = rng.uniform(lim[:5, 0] * 0.8, lim[:5, 1] * 0.8)
        goal = bionic.end_effector(q)[:3, 3]
        start = q.copy()
        start[:5] += rng.normal(0, 0.1, 5)
        t = time.perf_counter()
        _, err = bionic.solve_ik(goal, start)
        btimes.append(time.perf_counter() - t)
        berr.append(err)
    return {
        "aubo_pose_ik_solves": n,
        "aubo_pose_ik_median_ms": 1e3 * statistics.median(times),
        "aubo_pose_ik_median_position_error_mm": 1e3 * statistics.median(pos_err),
        "aubo_pose_ik_success_rate_1mm_1deg": float(
            np.mean((np.array(pos_err) < 1e-3) & (np.degrees(rot_err) < 1.0))
        ),
        "bionic_position_ik_median_ms": 1e3 * statistics.median(btimes),
        "bionic_position_ik_success_rate_1mm": float(np.mean(np.array(berr) < 1e-3)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="JSON only (the default output anyway)")
    ap.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    args = ap.parse_args()
    result = {
        **bench_fingertip_ik(args.quick),
        **bench_arm_ik(args.quick),
        **bench_physics(args.quick),
    }
    print(
        json.dumps(
            {k: round(v, 4) if isinstance(v, float) else v for k, v in result.items()}, indent=2
        )
    )


if __name__ == "__main__":
    main()
