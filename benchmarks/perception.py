"""Perception benchmark (issue 10): per-frame processing time without rendering, and accuracy.

For each plugin (rgbd, color-segment, stereo bm/sgbm, object-pose) on seeded table scenes
(seed 004's objects and the red cube at random poses, camera noise 2 mm at 1 m and 1% flying
pixels for the RGB-D plugins): frames are rendered once, then processed ``--repeat`` times;
the time of ``process()`` alone is reported (wall and CPU, p50/p90), and the accuracy against the
simulator's truth (object-pose: seed 004 Table 1 metrics; stereo: depth error against the
depth buffer).

    .venv/bin/python benchmarks/perception.py --json [--scenes 10] [--width 320 --height 240]

Goal of the issue: under 30 ms per frame at 320x240, excluding rendering.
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

OBJECTS = ["carton", "drink_can", "wooden_block", "red_target"]


def scene(seed: int) -> dict:
    rng = np.random.default_rng(500 + seed)
    objs, placed = [], []
    for name in OBJECTS:
        for _ in range(100):
            xy = rng.uniform([-0.05, -0.25], [0.3, 0.25])
            if all(np.linalg.norm(xy - p) > 0.1 for p in placed):
                break
        placed.append(xy)
        objs.append({"name": name, "position": xy.tolist(), "yaw": float(rng.uniform(-1.5, 1.5))})
    return {"objects": objs}


def bench(cls: type, cfg: dict, scenes: int, repeat: int) -> dict:
    wall, cpu, scores, empty = [], [], [], 0
    for s in range(scenes):
        p = cls({**cfg, "scene": scene(s), "record_images": False}, rng=np.random.default_rng(s))
        with p:
            frames = [p.render(cam) for cam in p.cameras]
            for _ in range(repeat):
                w0, c0 = time.perf_counter(), time.process_time()
                est = p.process(frames)
                wall.append(time.perf_counter() - w0)
                cpu.append(time.process_time() - c0)
            if est:
                p._score(est, frames[0])
                scores.append(p._scores[-1])
            else:
                empty += 1
            extra = p.metrics()
    out: dict = {
        "process_wall_ms": {
            "p50": round(float(np.median(wall)) * 1e3, 2),
            "p90": round(float(np.percentile(wall, 90)) * 1e3, 2),
        },
        "process_cpu_ms_p50": round(float(np.median(cpu)) * 1e3, 2),
        "frames": len(wall),
        "empty": empty,
    }
    if scores:
        out["score_mean"] = {
            k: round(float(np.mean([sc[k] for sc in scores if k in sc])), 5) for k in scores[0]
        }
    if "disparity" in extra:
        out["disparity_last_scene"] = extra["disparity"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    a = ap.parse_args(argv)
    from sparsectl.plugins.perception.color_segment import ColorSegment
    from sparsectl.plugins.perception.object_pose import ObjectPose
    from sparsectl.plugins.perception.rgbd import RGBD
    from sparsectl.plugins.perception.stereo import Stereo

    cam = {"width": a.width, "height": a.height}
    noisy = {**cam, "depth_noise": 0.002, "flying_pixels": 0.01}
    cases = {
        "rgbd": (RGBD, {"camera": noisy}),
        "color-segment": (ColorSegment, {"camera": noisy, "target": "red_target"}),
        "stereo-bm": (Stereo, {"camera": cam, "method": "bm", "target": "red_target"}),
        "stereo-sgbm": (Stereo, {"camera": cam, "method": "sgbm", "target": "red_target"}),
        "object-pose-box": (
            ObjectPose,
            {"camera": noisy, "model": "carton", "target": "carton"},
        ),
        "object-pose-can": (
            ObjectPose,
            {"camera": noisy, "model": "drink_can", "target": "drink_can"},
        ),
    }
    with c_stdout_to_stderr():
        results = {n: bench(cls, cfg, a.scenes, a.repeat) for n, (cls, cfg) in cases.items()}
    out = {
        "benchmark": "perception",
        "resolution": [a.width, a.height],
        "scenes": a.scenes,
        "goal_ms": 30.0,
        "results": results,
    }
    json.dump(out, sys.stdout, indent=None if a.json else 2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
