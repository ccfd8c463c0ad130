"""The built-in plugins of sparsectl, registered through entry points like a third party's.

Module paths of sparsectl 0.1 that moved when the families got one sub-package per plugin keep
importing for one release: :data:`MOVED_MODULES` maps each to its new home, and importing an old
path gives the new module with a DeprecationWarning.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType
from typing import Any

MOVED_MODULES: dict[str, str] = {
    "grasp.gesture_fsm": "grasp.gestures.fsm",
    "grasp.gesture_mapping": "grasp.gestures.mapping",
    "grasp.mapping": "grasp.gestures.geometry",
    "grasp.pick_place": "grasp.gestures.pick_place",
    "grasp.prm": "grasp.roadmap.planner",
    "grasp.prm_core": "grasp.roadmap.core",
    "grasp.subspace_retarget": "grasp.subspace.retarget",
    "grasp.tasks": "grasp.subspace.tasks",
    "inputs.emg_bridge": "inputs.semg.bridge",
    "inputs.emg_classifiers": "inputs.semg.classifiers",
    "inputs.emg_cli": "inputs.semg.cli",
    "inputs.emg_decoder": "inputs.semg.decoder",
    "inputs.emg_eval": "inputs.semg.evaluation",
    "inputs.emg_features": "inputs.semg.features",
    "inputs.emg_sources": "inputs.semg.sources",
    "inputs.gesture_eval": "inputs.leap.gesture_eval",
    "inputs.gesture_features": "inputs.leap.gesture_features",
    "inputs.gesture_mlp": "inputs.leap.gesture_mlp",
    "inputs.leap_cli": "inputs.leap.cli",
    "inputs.leap_filter": "inputs.leap.filter",
    "inputs.leap_frame": "inputs.leap.frame",
    "inputs.leap_synth": "inputs.leap.synth",
    "inputs.leap_udp": "inputs.leap.udp",
    "inputs.mouse": "inputs.cursor.mouse",
    "inputs.replay": "inputs.cursor.replay",
    "inputs.scripted": "inputs.cursor.scripted",
    "inputs.scripted_base": "inputs.cursor.base",
    "inputs.simulated_user": "inputs.cursor.simulated_user",
    "inputs.udp_cursor": "inputs.cursor.udp",
    "robots.base": "robots.bullet.robot",
    "robots.kinematics": "robots.bullet.kinematics",
    "robots.scene": "robots.bullet.scene",
    "robots.urdf": "robots.bullet.urdf",
}
"""Old module path -> new module path (both under ``sparsectl.plugins``)."""


def deprecated_names(
    module: str, names: dict[str, str] | None = None, into: str | None = None
) -> Any:
    """A module ``__getattr__`` that serves the names of sparsectl 0.1 for one release, with a
    DeprecationWarning: ``names`` maps an old name to its new name, in the same module or, written
    ``"other.module:name"``, in another one; ``into`` forwards every name to a submodule (a
    package that replaced a module of its name)."""

    def __getattr__(name: str) -> Any:
        if names is not None and name in names:
            home, _, new = names[name].rpartition(":")
            home = home or module
            target, where = importlib.import_module(home), f"{home}.{new}"
        elif into is not None and not name.startswith("__"):
            target, new = importlib.import_module(f"{module}.{into}"), name
            where = f"{module}.{into}.{name}"
            if not hasattr(target, name):
                raise AttributeError(f"module {module!r} has no attribute {name!r}")
        else:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        warnings.warn(
            f"{module}.{name} is now {where} (the old name goes in sparsectl 0.3)",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(target, new)

    return __getattr__


class _MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old module path as its new module (the same object, not a copy)."""

    _prefix = __name__ + "."

    def __init__(self) -> None:
        self._specs: dict[str, Any] = {}

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        if (
            not fullname.startswith(self._prefix)
            or fullname[len(self._prefix) :] not in MOVED_MODULES
        ):
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec: Any) -> ModuleType:
        new = self._prefix + MOVED_MODULES[spec.name[len(self._prefix) :]]
        warnings.warn(
            f"{spec.name} moved to {new} (the old path goes in sparsectl 0.3)",
            DeprecationWarning,
            stacklevel=2,
        )
        module = importlib.import_module(new)
        self._specs[module.__name__] = module.__spec__  # the import system overwrites it
        return module

    def exec_module(self, module: ModuleType) -> None:
        module.__spec__ = self._specs.pop(module.__name__)  # keep the module's own spec


if not any(isinstance(f, _MovedModuleFinder) for f in sys.meta_path):
    sys.meta_path.append(_MovedModuleFinder())
