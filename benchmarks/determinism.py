"""Same seed, same numbers: every installed embedder fitted twice on one data set.

Issue "Same results on any machine": HLLE and MVU gave different embeddings on every fit above
about 2,500 and 1,500 frames (ARPACK's random start vector). This fits every embedder the
registry lists twice, in one process, on ``--frames`` frames of a noisy swiss roll (3,000 by
default, above both thresholds), each fit from a freshly built plugin with the same seed, and
prints JSON per embedder: whether the embeddings and both maps are bit-identical, the largest
difference, and the fit times.

    python benchmarks/determinism.py [--frames 3000] [--only hlle,mvu] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np


def swiss_roll(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = 1.5 * np.pi * (1 + 2 * rng.random(n))
    h = 21 * rng.random(n)
    X = np.c_[t * np.cos(t), h, t * np.sin(t)] + 0.05 * rng.standard_normal((n, 3))
    order = np.argsort(t, kind="stable")
    return X[order], np.arange(n) / 100.0


def fit_twice(name: str, X: np.ndarray, times: np.ndarray) -> dict[str, Any]:
    from sparsectl.recording import NullRecorder
    from sparsectl.registry import registry

    info = next(i for i in registry.discover("sparsectl.embedders") if i.name == name)
    outs, secs = [], []
    for _ in range(2):
        config = info.cls.Config(type=name)
        emb = info.cls.from_config(config, rng=np.random.default_rng(0), recorder=NullRecorder())
        t0 = time.perf_counter()
        emb.fit(X, times=times)
        secs.append(round(time.perf_counter() - t0, 3))
        E = np.asarray(emb.embedding_)
        outs.append((E, np.asarray(emb.to_control(X[::10])), np.asarray(emb.to_pose(E[::10]))))
    same = all(np.array_equal(a, b) for a, b in zip(outs[0], outs[1], strict=True))
    diff = max(float(np.max(np.abs(a - b))) for a, b in zip(outs[0], outs[1], strict=True))
    return {"identical": same, "max_abs_difference": diff, "fit_s": secs}


def main(argv: list[str] | None = None) -> int:
    from sparsectl.registry import registry

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--only", help="comma-separated embedder names (default: all installed)")
    ap.add_argument("--json", action="store_true", help="JSON only (the default prints it too)")
    args = ap.parse_args(argv)
    names = sorted(i.name for i in registry.discover("sparsectl.embedders") if i.ok)
    if args.only:
        names = [n for n in names if n in args.only.split(",")]
    X, times = swiss_roll(args.frames)
    results = {}
    for name in names:
        results[name] = fit_twice(name, X, times)
        if not args.json:
            print(name, results[name], file=sys.stderr)
    out = {
        "frames": args.frames,
        "embedders": results,
        "all_identical": all(r["identical"] for r in results.values()),
    }
    print(json.dumps(out, indent=2))
    return 0 if out["all_identical"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
