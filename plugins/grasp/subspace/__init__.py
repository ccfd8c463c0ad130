"""The subspace planner of sparse control (seed 000): tasks, retargeting, the planner.

``sparsectl.plugins.grasp.subspace`` was one module in sparsectl 0.1; its names still import from
here for one release (with a DeprecationWarning): use ``sparsectl.plugins.grasp.subspace.planner``.
"""

from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:
    if name.startswith("__"):
        raise AttributeError(name)
    import importlib
    import warnings

    module = importlib.import_module(f"{__name__}.planner")
    if not hasattr(module, name):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"{__name__}.{name} moved to {__name__}.planner.{name} (the old path goes in 0.3)",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(module, name)
