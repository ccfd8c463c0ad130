"""Speed of the grasp force optimisation and the motion QP, side by side in one run.

    .venv/bin/python benchmarks/grasp_force.py --json [--repeats 300]

Prints one JSON object:

- ``gfo``: for the seed's 3-contact grasp and a 5-contact cylinder grasp, per solver, the median
  and 90th percentile wall time per solve (problem built once, the wrench changed every solve),
  the objective, and for the neurodynamic network its Euler steps and its settling time in
  network time (for the seed's gamma) to the same tolerance.
- ``motion_qp``: per solver, the median time per step of the 5-DOF bionic arm tracking the
  seed's circular task and of a 6-DOF arm with a random (seeded) Jacobian.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from sparsectl.plugins.grasp.optim.grasp_force import (
    BIONIC_ARM_REFERENCE_GRASP,
    GraspForceProblem,
    gravity_wrench,
)
from sparsectl.plugins.grasp.optim.kinematics import (
    BIONIC_ARM_Q0,
    bionic_arm_fk,
    bionic_arm_jacobian,
)
from sparsectl.plugins.grasp.optim.motion_qp import MotionQP, circle_task


def five_finger_cylinder() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thumb opposite four fingers around a 3 cm radius cylinder, axis z (metres)."""
    r = 0.03
    ang = np.deg2rad([180.0, -30.0, -10.0, 10.0, 30.0])
    z = np.array([0.0, 0.02, 0.0, -0.02, -0.04])
    pts = np.column_stack([r * np.cos(ang), r * np.sin(ang), z])
    nrm = -np.column_stack([np.cos(ang), np.sin(ang), np.zeros(5)])
    tan = np.tile([0.0, 0.0, 1.0], (5, 1))
    return pts, nrm, tan


def time_gfo(make, wrenches: np.ndarray) -> tuple[dict[str, object], list[float]]:
    """Median/p90 time per solve of one built problem over the wrenches; also the objectives."""
    prob = make()
    prob.solve(wrenches[0])  # build once
    times, iters, net_t, objs, statuses = [], [], [], [], set()
    for w in wrenches:
        t0 = time.perf_counter()
        res = prob.solve(w)
        times.append(time.perf_counter() - t0)
        iters.append(res.iterations)
        objs.append(res.objective)
        statuses.add(res.status)
        if "network_time" in res.info:
            net_t.append(res.info["network_time"])
    t = np.array(times) * 1e6
    out: dict[str, object] = {
        "solves": len(wrenches),
        "median_us": round(float(np.median(t)), 2),
        "p90_us": round(float(np.percentile(t, 90)), 2),
        "statuses": sorted(statuses),
        "median_iterations": float(np.median(iters)),
    }
    if net_t:
        out["median_network_time_s_at_gamma_1e6"] = float(np.median(net_t))
    return out, objs


def bench_gfo(repeats: int, rng: np.random.Generator) -> dict[str, object]:
    g = BIONIC_ARM_REFERENCE_GRASP
    pts5, nrm5, tan5 = five_finger_cylinder()
    cases = {
        "3_contacts_seed": (g["points"], g["normals"], g["tangents"], g["mu"], g["mass"]),
        "5_contacts_cylinder": (pts5, nrm5, tan5, 0.6, 0.51),
    }
    out: dict[str, object] = {}
    for name, (p, n, t, mu, mass) in cases.items():
        # the object's weight in slightly varying directions (a hand that tilts)
        dirs = np.array([0.0, 0.0, -1.0]) + 0.1 * rng.normal(size=(repeats, 3))
        wrenches = np.array([gravity_wrench(mass, d) for d in dirs])
        n_net = max(5, repeats // 20)  # the network is slow in simulation: fewer solves
        row: dict[str, object] = {}
        objs: dict[str, list[float]] = {}
        for solver, kw in (("socp", {}), ("qp", {"pyramid_facets": 8}), ("neurodynamic", {})):
            reps = wrenches if solver != "neurodynamic" else wrenches[:n_net]

            def make(solver=solver, kw=kw, p=p, n=n, t=t, mu=mu):
                return GraspForceProblem(p, n, mu, tangents=t, solver=solver, **kw)

            row[solver], objs[solver] = time_gfo(make, reps)
        ref = np.array(objs["socp"][:n_net])
        row["neurodynamic_vs_socp_max_rel_objective"] = float(
            np.max(np.abs(np.array(objs["neurodynamic"]) - ref) / np.abs(ref))
        )
        row["qp8_over_socp_median_objective_ratio"] = float(
            np.median(np.array(objs["qp"]) / np.array(objs["socp"]))
        )
        out[name] = row
    return out


def bench_motion(repeats: int, rng: np.random.Generator) -> dict[str, object]:
    out: dict[str, object] = {}
    lim5 = np.deg2rad([[-150, 150], [-90, 90], [-90, 90], [-120, 120], [-150, 150]])
    q5 = np.r_[BIONIC_ARM_Q0, 0.0]
    path = circle_task(bionic_arm_fk(q5), 0.1, 6.0)
    for solver in ("clarabel", "qpsolvers", "neurodynamic"):
        qp = MotionQP(lim5, np.tile([-1.5, 1.5], (5, 1)), dt=0.05, drift_gain=3.0, solver=solver)
        q = q5.copy()
        times = []
        steps = 120 if solver != "neurodynamic" else 40
        for k in range(steps):
            chi_d, v_d = path(k * 0.05)
            s = qp.step(q, bionic_arm_jacobian(q), v_d + 5.0 * (chi_d - bionic_arm_fk(q)), q5)
            times.append(s.solve_time)
            q = q + s.qdot * 0.05
        t = np.array(times[1:]) * 1e6
        row = {
            "median_us": round(float(np.median(t)), 2),
            "p90_us": round(float(np.percentile(t, 90)), 2),
        }
        # 6 DOF, 3-D task, random well-posed Jacobians (seeded)
        qp6 = MotionQP(
            np.tile([-3.0, 3.0], (6, 1)), np.tile([-1.0, 1.0], (6, 1)), dt=0.05, solver=solver
        )
        t6 = []
        for _ in range(repeats if solver != "neurodynamic" else 20):
            J = rng.normal(size=(3, 6)) * 0.3
            s = qp6.step(np.zeros(6), J, rng.normal(size=3) * 0.1)
            t6.append(s.solve_time)
        t6a = np.array(t6[1:]) * 1e6
        out[solver] = {
            "bionic_5dof_circle": row,
            "random_6dof": {
                "median_us": round(float(np.median(t6a)), 2),
                "p90_us": round(float(np.percentile(t6a, 90)), 2),
            },
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    ap.add_argument("--repeats", type=int, default=300, help="solves per timed case")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    import clarabel
    import qpsolvers

    result = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "clarabel": clarabel.__version__,
        "qpsolvers": qpsolvers.__version__,
        "qpsolvers_backends": list(qpsolvers.available_solvers),
        "gfo": bench_gfo(args.repeats, rng),
        "motion_qp": bench_motion(args.repeats, rng),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
