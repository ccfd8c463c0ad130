"""sparsectl: control high-DOF robots from low-bandwidth human input.

The authoring API for plugins is exported here: the family base classes, ``PluginConfig``, the
messages, and :func:`build` to instantiate any installed plugin from a config.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from sparsectl.plugin import (
    Dataset,
    Embedder,
    GraspPlanner,
    InputDevice,
    Perception,
    Plugin,
    PluginConfig,
    Robot,
    Tick,
    config_init,
)
from sparsectl.registry import PluginError, build, registry
from sparsectl.types import (
    CursorEvent,
    DecisionEvent,
    Event,
    GestureEvent,
    HandFrameEvent,
    ObjectEstimate,
    Pose,
    PoseSequence,
    RobotCommand,
    RobotState,
)

try:
    __version__ = version("sparsectl")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0+unknown"

__all__ = [
    "Dataset",
    "Embedder",
    "GraspPlanner",
    "InputDevice",
    "Perception",
    "Plugin",
    "PluginConfig",
    "Robot",
    "Tick",
    "config_init",
    "PluginError",
    "build",
    "registry",
    "CursorEvent",
    "DecisionEvent",
    "Event",
    "GestureEvent",
    "HandFrameEvent",
    "ObjectEstimate",
    "Pose",
    "PoseSequence",
    "RobotCommand",
    "RobotState",
    "__version__",
]
