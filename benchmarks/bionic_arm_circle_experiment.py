"""Seed 003, section VI, reproduced: the arm's tracking experiment and the three-finger grasp.

    .venv/bin/python benchmarks/bionic_arm_circle_experiment.py --out runs/circle [--json]

Motion: the 4-joint arm (links 26.5, 33.5, 15.0 cm) from q(0) = [0.1 pi, 0.1 pi, 0.1 pi, 0]
tracks a closed circle (radius 0.2 m, through the start, centre toward the base) for 6 s at a
50 ms period with the motion QP (lambda = 3), with each solver. Writes the joint-angle plots
(the seed's Figs. 13-15) and the task-space plots (Figs. 16-18) as PNG, and a Rerun recording
of joint and end-effector trajectories against their targets (``bionic_arm_motion.rrd``).

Grasp: the seed's contact points, mu = 0.8, m = 0.51 kg; forces from all three solvers, and
the PyBullet hold check (:mod:`sparsectl.plugins.grasp.optim.bullet_hold`): the object pressed
by fingertips with the optimised normal forces (x 0.9, 1.0, 1.02 and the pyramid QP's) for 5 s.

Prints JSON: tracking errors, joint drift with and without the drift term, solve times, and
the optimised contact forces.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sparsectl.plugins.grasp.optim.grasp_force import (
    BIONIC_ARM_REFERENCE_GRASP,
    bionic_arm_reference_problem,
    gravity_wrench,
)
from sparsectl.plugins.grasp.optim.kinematics import (
    BIONIC_ARM_Q0,
    bionic_arm_fk,
    bionic_arm_jacobian,
)
from sparsectl.plugins.grasp.optim.motion_qp import MotionQP, circle_task, track_trajectory

LIMITS = np.deg2rad([[-150, 150], [-90, 90], [-90, 90], [-120, 120]])  # seed Table 1
JOINTS = ["shoulder abd-add", "shoulder flx-ext", "elbow flx-ext", "wrist flx-ext"]


def ik_reference(path, t: np.ndarray) -> np.ndarray:
    """The desired joint trajectory of the plots: the minimum-norm motion integrated finely.

    The paper plots a 'desired' joint curve beside the real one; for a redundant arm that curve
    is itself a choice. Ours is the lambda = 3 QP solution integrated at 1 ms with exact
    task feedback, the best the same criterion can do without the 50 ms sampling.
    """
    qp = MotionQP(LIMITS, np.tile([-1.5, 1.5], (4, 1)), dt=0.001, drift_gain=3.0)
    r = track_trajectory(
        qp, bionic_arm_fk, bionic_arm_jacobian, BIONIC_ARM_Q0, path, float(t[-1]), 20.0
    )
    return np.array([np.interp(t, r["t"], r["q"][:, j]) for j in range(4)]).T


def plots(out: Path, r: dict, q_ref: np.ndarray) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for j, ax in enumerate(axes.flat):
        ax.plot(r["t"], q_ref[:, j], "k--", label="desired (1 ms reference)")
        ax.plot(r["t"], r["q"][:, j], "b-", label="real (50 ms QP)")
        ax.set_title(f"joint {j + 1}: {JOINTS[j]}")
        ax.set_ylabel("rad")
        ax.ticklabel_format(useOffset=False)
        lo, hi = float(np.min(r["q"][:, j])), float(np.max(r["q"][:, j]))
        if hi - lo < 0.05:  # a joint that barely moves: show it on a readable scale
            ax.set_ylim(lo - 0.05, hi + 0.05)
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    axes[0, 0].legend()
    fig.tight_layout()
    f = out / "bionic_arm_joints.png"
    fig.savefig(f, dpi=110)
    files.append(str(f))
    plt.close(fig)
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.6))
    for k, axis in enumerate("xyz"):
        axes[k].plot(r["t"], r["chi_d"][:, k], "k--", label="desired")
        axes[k].plot(r["t"], r["chi"][:, k], "b-", label="real")
        axes[k].set_title(f"end effector {axis}")
        axes[k].set_xlabel("t (s)")
        axes[k].set_ylabel("m")
    axes[0].legend()
    axes[3].plot(r["t"], r["error"] * 1e3)
    axes[3].set_title("tracking error")
    axes[3].set_xlabel("t (s)")
    axes[3].set_ylabel("mm")
    fig.tight_layout()
    f = out / "bionic_arm_task.png"
    fig.savefig(f, dpi=110)
    files.append(str(f))
    plt.close(fig)
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*r["chi_d"].T, "k--", label="desired")
    ax.plot(*r["chi"].T, "b-", label="real")
    ax.set_title("end-effector path")
    ax.legend()
    f = out / "bionic_arm_path3d.png"
    fig.savefig(f, dpi=110)
    files.append(str(f))
    plt.close(fig)
    return files


def record(out: Path, r: dict, q_ref: np.ndarray) -> str:
    import rerun as rr

    from sparsectl.recording import Recorder

    stream = rr.RecordingStream("sparsectl-seed003")
    path = out / "bionic_arm_motion.rrd"
    stream.save(str(path))
    rec = Recorder(stream, "/grasp")
    rec.log("ee/desired_path", rr.LineStrips3D([r["chi_d"]], colors=[[0, 0, 0]]), static=True)
    for k, t in enumerate(r["t"]):
        rec.set_time(k, float(t))
        rec.log("ee/actual", rr.Points3D([r["chi"][k]], radii=0.008))
        rec.log("ee/trail", rr.LineStrips3D([r["chi"][: k + 1]], colors=[[40, 120, 255]]))
        for j in range(4):
            rec.scalar(f"joints/q{j + 1}", float(r["q"][k, j]))
            rec.scalar(f"joints/q{j + 1}_desired", float(q_ref[k, j]))
        for i, axis in enumerate("xyz"):
            rec.scalar(f"ee/{axis}", float(r["chi"][k, i]))
            rec.scalar(f"ee/{axis}_desired", float(r["chi_d"][k, i]))
        rec.scalar("ee/error_mm", float(r["error"][k] * 1e3))
    stream.disconnect()
    return str(path)


def bionic_hand_capacity() -> dict[str, object]:
    """Eq. (15) with the bionic-arm robot's hand: what can a fingertip tripod hold?

    The hand (robot plugin ``bionic-arm``) in a tripod posture (thumb roll 1.0 rad, fingers
    at 90 % closure); the object is the sphere through the three fingertips (normals toward
    their centroid); the hand Jacobian at the tips comes from the robot, rotated into the
    contact frames; the joint torques are bounded by the robot's rated 0.13 N m (Table 1).
    Bisection on the mass gives the heaviest object the torque-limited grasp can hold.
    """
    from sparsectl.plugins.grasp.optim.grasp_force import (
        GraspForceProblem,
        GraspForceResult,
        Solver,
        tripod_grasp,
    )
    from sparsectl.plugins.robots.bionic_arm import BionicArm

    robot = BionicArm({})  # kinematics only: no physics is opened
    pts, nrm, J, limits = tripod_grasp(robot)
    rated = limits[:, 1]

    def solve(mass: float, solver: Solver = "socp") -> GraspForceResult:
        prob = GraspForceProblem(
            pts,
            nrm,
            BIONIC_ARM_REFERENCE_GRASP["mu"],
            solver=solver,
            jacobian=J,
            torque_limits=limits,
        )
        return prob.solve(gravity_wrench(mass))

    lo, hi = 0.0, 2.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if solve(mid).ok:
            lo = mid
        else:
            hi = mid
    seed = solve(BIONIC_ARM_REFERENCE_GRASP["mass"])
    return {
        "object_radius_m": np.round(np.linalg.norm(pts, axis=1), 4).tolist(),
        "rated_finger_torque_Nm": rated.tolist(),
        "max_mass_kg": round(lo, 4),
        "status_at_0.51kg_socp": seed.status,
        "status_at_0.51kg_qp": solve(BIONIC_ARM_REFERENCE_GRASP["mass"], "qp").status,
        "status_at_0.51kg_neurodynamic": solve(
            BIONIC_ARM_REFERENCE_GRASP["mass"], "neurodynamic"
        ).status,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="runs/bionic_arm_circle", help="folder for PNG and .rrd files")
    ap.add_argument("--json", action="store_true", help="print JSON (the only output format)")
    ap.add_argument("--radius", type=float, default=0.2, help="circle radius (m)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = circle_task(bionic_arm_fk(BIONIC_ARM_Q0), args.radius, 6.0)
    vl = np.tile([-1.5, 1.5], (4, 1))
    motion: dict[str, object] = {}
    runs = {}
    for solver in ("clarabel", "qpsolvers", "neurodynamic"):
        for lam in (3.0, 0.0):
            if solver != "clarabel" and lam == 0.0:
                continue
            qp = MotionQP(LIMITS, vl, dt=0.05, drift_gain=lam, solver=solver)
            r = track_trajectory(qp, bionic_arm_fk, bionic_arm_jacobian, BIONIC_ARM_Q0, path, 6.0)
            runs[(solver, lam)] = r
            st = r["status"]
            motion[f"{solver}_lambda{lam:g}"] = {
                "max_error_mm": round(float(np.max(r["error"])) * 1e3, 4),
                "rms_error_mm": round(float(np.sqrt(np.mean(r["error"] ** 2))) * 1e3, 4),
                "final_error_mm": round(float(r["error"][-1]) * 1e3, 4),
                "joint_drift_rad": round(float(np.linalg.norm(r["q"][-1] - BIONIC_ARM_Q0)), 5),
                "median_solve_us": round(float(np.median(r["solve_time"])) * 1e6, 1),
                "statuses": {s: st.count(s) for s in sorted(set(st))},
            }
    ref = runs[("clarabel", 3.0)]
    motion["max_joint_diff_neurodynamic_vs_clarabel_rad"] = float(
        np.max(np.abs(runs[("neurodynamic", 3.0)]["q"] - ref["q"]))
    )
    q_ref = ik_reference(path, ref["t"])
    files = plots(out, ref, q_ref)
    rrd = record(out, ref, q_ref)

    g = BIONIC_ARM_REFERENCE_GRASP
    w = gravity_wrench(g["mass"])
    grasp: dict[str, object] = {"wrench": w.round(6).tolist()}
    grasp_forces: dict[str, list[float]] = {}
    for solver in ("socp", "qp", "neurodynamic"):
        res = bionic_arm_reference_problem(solver).solve(w)
        grasp_forces[solver] = res.forces_local[:, 2].tolist()
        grasp[solver] = {
            "status": res.status,
            "objective": round(res.objective, 7),
            "forces_local_N (t1, t2, n) thumb/index/middle": np.round(res.forces_local, 5).tolist(),
            "forces_object_N": np.round(res.forces_object, 5).tolist(),
            "friction_margin_N": np.round(res.friction_margin(g["mu"]), 6).tolist(),
            "solve_time_us": round(res.solve_time * 1e6, 1),
        }
    from sparsectl.plugins.grasp.optim.bullet_hold import hold_test

    hold: dict[str, object] = {}
    fn = np.array(grasp_forces["socp"])
    for label, forces in (
        ("socp_x0.90", 0.9 * fn),
        ("socp_x1.00", fn),
        ("socp_x1.02", 1.02 * fn),
        ("qp_pyramid8", np.array(grasp_forces["qp"])),
    ):
        h = hold_test(g["points"], g["normals"], forces, g["mass"], g["mu"])
        hold[label] = {
            "normal_forces_N": np.round(forces, 4).tolist(),
            "held_5s": h["held"],
            "max_slip_mm": round(h["max_slip_m"] * 1e3, 4),
            "measured_normal_forces_N": np.round(h["measured_normal_forces_N"], 4).tolist(),
        }
    grasp["pybullet_hold"] = hold
    grasp["bionic_hand_tripod"] = bionic_hand_capacity()
    print(json.dumps({"motion": motion, "grasp": grasp, "files": files + [rrd]}, indent=2))


if __name__ == "__main__":
    main()
