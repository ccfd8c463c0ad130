"""The Leap Motion input (seed 004): frames, transport, filtering, gesture features and
network, recordings.

``sparsectl.plugins.inputs.leap`` was one module in sparsectl 0.1; its names still import from
here for one release (with a DeprecationWarning): use ``sparsectl.plugins.inputs.leap.plugin``.
"""

from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:
    if name.startswith("__"):
        raise AttributeError(name)
    import importlib
    import warnings

    module = importlib.import_module(f"{__name__}.plugin")
    if not hasattr(module, name):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"{__name__}.{name} moved to {__name__}.plugin.{name} (the old path goes in 0.3)",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(module, name)
