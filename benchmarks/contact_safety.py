"""Issue 18's goals: the AUBO i5 under ``gesture-mapping`` keeps seed 004's 10 N limit from the
first touch, in every physics substep.

The operator's fist (a noise-free hand in mapping, G2, 60 Hz) drives the tool:

- ``table_8cm_s``, ``table_20cm_s``: straight down 32 cm at 8 and 20 cm/s (the jaws meet the
  table after about 23 cm), then held 1.5 s;
- ``box_side``: jaws closed (open, they would straddle the 55 mm carton), down 19 cm, then
  sideways at 8 cm/s 20 cm towards a carton standing 15 cm to the side (the jaws meet its face
  after about 11 cm), then held;
- ``free_circle``: seed 004's 40 mm circle of 4 s period, twice, far from everything, with the
  clearance limit on and off (the RMS of the tool against the scaled hand path);
- ``box_pushed``: the still tool, a carton pushed sideways into it through a 200 N/m spring whose
  far end moves at 1 cm/s, with the F/T admittance on and off (stiff position control).

Goals: peak contact force <= 10 N in every substep and 0 ms above it; the tool ends within
5 mm of the surface it was driven into; free-space RMS not worse than with the limit off (and
than docs/leap.md's 2.7 mm, measured there on the noisy synthetic stream).

``hands``: each hand link's peak contact force against its robot's documented limit in the
quickstart's two grasps (DLR/HIT hand, with the wrist's clearance governor's counts; goal: both
held with 0 ms above the limit, the hand's grip, docs/robots.md) and the bionic-arm bottle in
``configs/bionic_arm_grasp.yaml`` and ``configs/semg_bionic_arm.yaml`` (the same scene, the
latter with its own sEMG decoder settings; goal: nothing overlapping the arm at reset, every
link within its Table-1 limit with 0 ms above, and the planner's refusal with its reason,
docs/optimisation.md: 0.13 N m per finger cannot hold the 0.5 kg bottle).

    .venv/bin/python benchmarks/contact_safety.py --json [--quick] [--hands-only]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

RATE = 60.0


def _hand(t: float, palm: np.ndarray) -> Any:
    from sparsectl.types import HandFrameEvent

    return HandFrameEvent(
        t=t,
        palm_position=palm,
        palm_normal=np.array([0.0, -1.0, 0.0]),
        direction=np.array([0.0, 0.0, -1.0]),
        fingertips=np.full((5, 3), np.nan),
        joints=None,
    )


def drive(
    path: list[np.ndarray], scene: dict[str, Any], clearance: str = "robot", closed: bool = False
) -> dict[str, Any]:
    """The AUBO and ``gesture-mapping`` fed the fist's palm ``path`` (Leap frame, m, 60 Hz);
    ``closed``: the jaws closed first (1 s)."""
    from sparsectl import GestureEvent, Tick
    from sparsectl.plugins.grasp.gestures.mapping import GestureMapping
    from sparsectl.plugins.robots.aubo_i5 import AuboI5

    with AuboI5({"scene": scene}) as arm:
        if closed:
            arm.set_gripper(0.0)
            arm.step(1.0)
        planner = GestureMapping(
            {"clearance": clearance, "limits": {"workspace_min": [-0.8, -0.8, 0.6]}}, robot=arm
        ).open()
        wall = time.perf_counter()
        for i, palm in enumerate(path):
            t = i / RATE
            events = [_hand(t, palm), GestureEvent(t=t, gesture="G2")]
            cmd = planner.step(Tick(i, t, 1 / RATE, events=events, state=arm.state()))
            if cmd is not None:
                arm.apply(cmd)
            arm.step(1 / RATE)
        wall = time.perf_counter() - wall
        gaps: dict[str, float] = {}
        for c in arm.clearance():
            key = str(c["other"])
            gaps[key] = min(gaps.get(key, math.inf), float(c["distance"]))
        robot, grasp = arm.metrics(), planner.metrics()
    return {
        "max_contact_force_n": robot["max_contact_force_n"],
        "time_above_limit_ms": robot["time_above_limit_ms"],
        "substeps": robot["metered_substeps"],
        "force_stops": robot["force_stops"],
        "final_gap_m": {k: round(v, 5) for k, v in sorted(gaps.items())},
        "clearance_limited_steps": grasp.get("clearance_limited_steps"),
        "clearance_clamped_steps": grasp.get("clearance_clamped_steps"),
        "tracking_arm_rms_m": grasp.get("tracking_arm_rms_m"),
        "tracking_arm_max_m": grasp.get("tracking_arm_max_m"),
        "wall_s": round(wall, 2),
    }


def press(speed: float, depth: float = 0.32, hold_s: float = 1.5) -> list[np.ndarray]:
    """Still 1 s, then down ``depth`` at ``speed`` (Leap +y is world up), then held."""
    start = np.array([0.0, 0.2, 0.0])
    path = [start] * int(RATE)
    n = int(round(depth / speed * RATE))
    path += [start - [0.0, depth * (k + 1) / n, 0.0] for k in range(n)]
    return path + [path[-1]] * int(hold_s * RATE)


def side(speed: float = 0.08) -> list[np.ndarray]:
    """Down 19 cm at 8 cm/s, then 20 cm towards world +y (Leap +x) at ``speed``, held."""
    path = press(0.08, depth=0.19, hold_s=0.5)
    low = path[-1]
    n = int(round(0.20 / speed * RATE))
    path += [low + [0.20 * (k + 1) / n, 0.0, 0.0] for k in range(n)]
    return path + [path[-1]] * int(1.5 * RATE)


def circle(turns: int = 2, radius: float = 0.04, period: float = 4.0) -> list[np.ndarray]:
    centre = np.array([0.0, 0.2, 0.0])
    path = [centre + [radius, 0.0, 0.0]] * int(RATE)
    n = int(turns * period * RATE)
    for k in range(n):
        a = 2 * math.pi * k / (period * RATE)
        path.append(centre + [radius * math.cos(a), 0.0, radius * math.sin(a)])
    return path


def servo_probe(speed: float, stop_above: float) -> dict[str, Any]:
    """The limit curve's derivation: the closed gripper lowered onto the table at ``speed`` by
    raw TCP commands (no planner), the command stopping ``stop_above`` over the surface (m,
    negative: into it), held 1 s. The peak shows the servo's stiffness against the table."""
    from sparsectl.geometry import matrix_to_quat
    from sparsectl.plugins.robots.aubo_i5 import AuboI5
    from sparsectl.types import Pose, RobotCommand

    down = matrix_to_quat(AuboI5.DOWN)
    with AuboI5({"admittance": {"enabled": False}}) as arm:  # the stiff servo's own stiffness
        arm.set_gripper(0.0)
        arm.step(1.0)
        p = arm.tcp_pose().position.copy()
        touch = 0.72 + 0.015  # the TCP height at which the jaw tips meet the table
        z, end = touch + 0.03, touch + stop_above
        for k in range(100):  # to 3 cm above, slowly, then still
            arm.apply(RobotCommand(wrist=Pose(p + ([p[0], p[1], z] - p) * (k + 1) / 100, down)))
            arm.step(1 / RATE)
        arm.step(1.0)
        while z > end:
            z = max(end, z - speed / RATE)
            arm.apply(RobotCommand(wrist=Pose(np.array([p[0], p[1], z]), down)))
            arm.step(1 / RATE)
        arm.step(1.0)
        m = arm.metrics()
    return {
        "speed_m_s": speed,
        "command_stops_above_m": stop_above,
        "max_contact_force_n": m["max_contact_force_n"],
    }


def box_pushed(compliant: bool, seconds: float = 12.0) -> dict[str, Any]:
    """The closed gripper held 5 cm over the table; a carton 10 cm to its side pushed towards it
    through a 200 N/m spring whose far end moves at 1 cm/s (touch after about 5 s)."""
    from sparsectl.geometry import matrix_to_quat
    from sparsectl.plugins.robots.aubo_i5 import AuboI5
    from sparsectl.types import Pose, RobotCommand

    down = matrix_to_quat(AuboI5.DOWN)
    scene = {"objects": [{"name": "carton", "position": [0.10, 0.25]}]}
    with AuboI5({"admittance": {"enabled": compliant}, "scene": scene}) as arm:
        arm.set_gripper(0.0)
        arm.step(1.0)
        tool = np.array([0.10, 0.15, 0.72 + 0.05])
        start = arm.tcp_pose().position.copy()
        for k in range(120):
            arm.apply(RobotCommand(wrist=Pose(start + (tool - start) * (k + 1) / 120, down)))
            arm.step(1 / RATE)
        arm.step(1.0)
        box = arm.scene.bodies["carton"]
        hand = arm.sim.getBasePositionAndOrientation(box)[0][1]
        h = arm.config.time_step
        for _ in range(int(seconds * RATE)):
            arm.apply(RobotCommand(wrist=Pose(tool, down)))
            for _ in range(int(round(1 / (RATE * h)))):
                hand -= 0.01 * h
                pos = arm.sim.getBasePositionAndOrientation(box)[0]
                push = max(0.0, 200.0 * (pos[1] - hand))
                arm.sim.applyExternalForce(box, -1, [0, -push, 0], pos, arm.sim.WORLD_FRAME)
                arm.step()
        m = arm.metrics()
        gave_way = float(tool[1] - arm.tcp_pose().position[1])
    return {
        "max_contact_force_n": m["max_contact_force_n"],
        "time_above_limit_ms": m["time_above_limit_ms"],
        "force_stops": m["force_stops"],
        "tool_gave_way_m": round(gave_way, 4),
    }


def _links_against_limits(peaks: dict[str, float], limits: dict[str, float]) -> dict[str, Any]:
    """Each link's peak (N), its limit, and the links above theirs."""
    return {
        "link_peaks_n": peaks,
        "link_limits_n": {k: limits[k] for k in peaks if k in limits},
        "links_above_limit": sorted(k for k, f in peaks.items() if f > limits.get(k, math.inf)),
    }


def hands() -> dict[str, Any]:
    """The hands' contact forces per link against each robot's documented limits (docs/robots.md):
    the DLR/HIT hand in the quickstart's two seed-000 grasps (per task: the robot resets between
    them) and the bionic arm's bottle (configs/bionic_arm_grasp.yaml, the grasp refused at
    planning time). Runs the shipped configs as ``sparsectl run`` does, without recordings."""
    import tempfile
    from pathlib import Path

    from sparsectl import config
    from sparsectl.pipeline import execute

    configs = Path(__file__).resolve().parents[1] / "configs"
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        run = config.load(configs / "quickstart.yaml", ["record.rrd=false"])
        m = execute(run, Path(tmp) / "quickstart").metrics
        limits = m["robot"].get("link_contact_limits_n", {})
        out["wrist_clearance"] = {
            k: m["grasp"].get(k)
            for k in ("clearance_limited_steps", "clearance_clamped_steps", "min_clearance_m")
        }
        for task in m["grasp"]["tasks"]:
            out[task["task"]] = {
                "success": task["success"],
                "substeps_above_limit": task.get("substeps_above_limit"),
                "time_above_limit_ms": task.get("time_above_limit_ms"),
                **_links_against_limits(task.get("link_contact_peaks_n", {}), limits),
            }
        for key, name in BIONIC_RUNS.items():
            run = config.load(configs / f"{name}.yaml", ["record.rrd=false"])
            m = execute(run, Path(tmp) / name).metrics
            robot, grasp = m["robot"], m["grasp"]
            limits = robot.get("link_contact_limits_n", {})
            out[key] = {
                "config": f"configs/{name}.yaml",
                "success": robot.get("grasp", {}).get("success"),
                "refused": grasp.get("refused"),
                "transitions": grasp.get("transitions"),
                "reset_overlaps": robot.get("reset_overlaps"),
                "max_contact_force_n": robot["max_contact_force_n"],
                "substeps_above_limit": robot["substeps_above_limit"],
                "time_above_limit_ms": robot["time_above_limit_ms"],
                # the arm's links and the palm have no limit of their own: a wrist resting on
                # the table (the old semg_bionic_arm scene, 129 N) shows up only here
                "links_without_limit_touching": sorted(
                    k for k in robot["link_contact_peaks_n"] if k not in limits
                ),
                **_links_against_limits(robot["link_contact_peaks_n"], limits),
            }
    return out


BIONIC_RUNS = {"bionic_arm_bottle": "bionic_arm_grasp", "semg_bionic_arm_bottle": "semg_bionic_arm"}
"""The bionic-arm configs of ``hands()``: result key -> config name."""


def bionic_goal(r: dict[str, Any]) -> bool:
    """A bionic-arm bottle run within its limits: nothing overlapping at reset, no link above
    its limit in any substep (0 ms above) and the grasp refused with the planner's reason on
    the contacts the close made (a close that missed the bottle, ``too_few_contacts``, is the
    broken scene's outcome, not this one)."""
    refused = r.get("refused") or {}
    return (
        r["reset_overlaps"] == []
        and not r["links_above_limit"]
        and r["substeps_above_limit"] == 0
        and r["time_above_limit_ms"] == 0
        and refused.get("status") not in (None, "too_few_contacts")
        and str(refused.get("reason", "")).startswith("grasp refused")
    )


def hand_goals(h: dict[str, Any]) -> dict[str, bool]:
    """The hands' goals from :func:`hands`' results."""
    dlr = [h[t] for t in ("power-bottle", "precision-eraser")]
    return {
        "dlr_grasps_held_within_limits": all(
            t["success"] and t["time_above_limit_ms"] == 0 for t in dlr
        ),
        "bionic_bottle_refused_within_limits": all(bionic_goal(h[k]) for k in BIONIC_RUNS),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="JSON only (the default output anyway)")
    ap.add_argument("--quick", action="store_true", help="one circle turn instead of two")
    ap.add_argument("--hands-only", action="store_true", help="only the hands' part")
    args = ap.parse_args()
    if args.hands_only:
        h = hands()
        print(json.dumps({"hands": h, "goals": hand_goals(h)}, indent=2))
        return
    table = {"table": True}
    box = {"objects": [{"name": "carton", "position": [0.10, 0.15]}]}
    out: dict[str, Any] = {
        "table_8cm_s": drive(press(0.08), table),
        "table_20cm_s": drive(press(0.20), table),
        "box_side": drive(side(), box, closed=True),
    }
    turns = 1 if args.quick else 2
    out["free_circle"] = {
        "clearance_robot": drive(circle(turns), table),
        "clearance_off": drive(circle(turns), table, clearance="off"),
    }
    out["box_pushed"] = {"admittance": box_pushed(True), "stiff": box_pushed(False)}
    out["derivation"] = [
        servo_probe(v, above) for v in (0.005, 0.08) for above in (0.002, 0.0, -0.002)
    ]
    contact = [out[k] for k in ("table_8cm_s", "table_20cm_s", "box_side")]
    out["goals"] = {
        "peak_at_most_10_n": all(r["max_contact_force_n"] <= 10.0 for r in contact),
        "zero_ms_above": all(r["time_above_limit_ms"] == 0 for r in contact),
        "within_5_mm": all(
            min(r["final_gap_m"].get(s, math.inf) for s in ("table", "carton")) <= 0.005
            for r in contact
        ),
        "free_rms_not_worse": out["free_circle"]["clearance_robot"]["tracking_arm_rms_m"]
        <= out["free_circle"]["clearance_off"]["tracking_arm_rms_m"] + 1e-6,
        "pushed_box_at_most_10_n": out["box_pushed"]["admittance"]["max_contact_force_n"] <= 10.0
        and out["box_pushed"]["admittance"]["force_stops"] == 0,
    }
    out["hands"] = hands()
    out["goals"].update(hand_goals(out["hands"]))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
