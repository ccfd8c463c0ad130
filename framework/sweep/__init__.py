"""Sweeps: many runs of one config, on Ray, with a results table, a summary and plots.

``sparsectl sweep SWEEP.yaml`` (:mod:`sparsectl.sweep.command`); the file format is in
:mod:`sparsectl.sweep.spec`, the execution in :mod:`sparsectl.sweep.engine`, the table, summary
and plots in :mod:`sparsectl.sweep.results`. From Python::

    from sparsectl.sweep import load_sweep, run_sweep
    result = run_sweep(load_sweep("configs/sweeps/grasp_users.yaml"), workers=2)
    print(result.folder / "results.parquet")

Ray is imported only when runs start (listing and validating stay light).
"""

from __future__ import annotations

from sparsectl.sweep.command import SweepResult, register, run_sweep
from sparsectl.sweep.spec import RunSpec, Sweep, load_sweep, run_id

__all__ = ["RunSpec", "Sweep", "SweepResult", "load_sweep", "register", "run_id", "run_sweep"]
