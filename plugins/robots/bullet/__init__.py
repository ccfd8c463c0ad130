"""The PyBullet core every robot of this family shares: connection, URDF model, kinematics,
scene, the robot.

``sparsectl.plugins.robots.bullet`` was one module in sparsectl 0.1; its names still import from
here for one release (with a DeprecationWarning): use ``sparsectl.plugins.robots.bullet.client``.
"""

from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:
    if name.startswith("__"):
        raise AttributeError(name)
    import importlib
    import warnings

    module = importlib.import_module(f"{__name__}.client")
    if not hasattr(module, name):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"{__name__}.{name} moved to {__name__}.client.{name} (the old path goes in 0.3)",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(module, name)
