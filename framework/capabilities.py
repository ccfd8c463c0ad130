"""What a planner may need of a robot, declared as protocols and checked at validation.

A planner lists the capabilities it needs in ``requires`` next to the slots
(``requires = ("robot", "kinematics")``); a config whose robot class lacks one is refused before
anything is built, in one line naming the capability and the missing members. The protocols
are the contract a third-party robot implements to work with the built-in planners.
"""

from __future__ import annotations

import typing
from typing import Any, Protocol, runtime_checkable

import numpy as np

from sparsectl.types import Pose

__all__ = [
    "CAPABILITIES",
    "ArmAndHand",
    "ContactSensing",
    "ForceTorqueSensing",
    "Kinematic",
    "LinkPoses",
    "ProximitySensing",
    "SceneAware",
    "ToolPose",
    "capability_members",
    "missing_members",
]


@runtime_checkable
class Kinematic(Protocol):
    """Forward kinematics and Jacobians in the robot's own base frame, plus where that is."""

    joint_names: tuple[str, ...]

    def forward_kinematics(self, link: str, q: Any) -> np.ndarray:
        """4 x 4 pose of ``link`` in the base frame at joint positions ``q`` (n_joints,)."""
        ...

    def jacobian(self, link: str, q: Any) -> np.ndarray:
        """6 x n_joints geometric Jacobian (linear rows first) of ``link`` in the base frame."""
        ...

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) and rotation matrix (3, 3) of the base in the world."""
        ...


@runtime_checkable
class ContactSensing(Protocol):
    """The robot's measured contacts with the scene."""

    def contacts(self) -> list[dict[str, Any]]:
        """Current contact points: link, other body, position, normal, normal force (N)."""
        ...

    def contact_forces(self, other: str | None = None) -> dict[str, float]:
        """Total normal force (N) per robot link, against ``other`` (a scene label) or all."""
        ...


@runtime_checkable
class SceneAware(Protocol):
    """A scene with named objects (``scene.pose(label)``, ``scene.specs[label]``)."""

    scene: Any


@runtime_checkable
class ArmAndHand(Protocol):
    """Which joints move the arm and which the hand, and the hand's frame."""

    hand_link: str
    arm_joints: Any
    hand_joints: Any


@runtime_checkable
class ToolPose(Protocol):
    """Where the tool centre point is now, in the world."""

    def tcp_pose(self) -> Pose:
        """World pose of the tool centre point (orientation x, y, z, w)."""
        ...


@runtime_checkable
class LinkPoses(Protocol):
    """Where any named link is now, in the world."""

    def link_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation matrix (3, 3) of ``link``; KeyError if unknown."""
        ...


@runtime_checkable
class ForceTorqueSensing(Protocol):
    """A wrist force/torque sensor."""

    def wrench(self) -> np.ndarray:
        """(6,) force (N) and torque (N m) the sensor measures, in the sensor's frame."""
        ...


@runtime_checkable
class ProximitySensing(Protocol):
    """How close the robot's moving links are to the surfaces it knows, and how fast it may
    approach them (its documented limit curve)."""

    approach: Any
    """The limit curve: ``speed(distance)`` (m/s), ``standoff`` and ``radius`` (m)."""

    def clearance(self) -> list[dict[str, Any]]:
        """Nearest points to each surface within ``approach.radius``: ``distance`` (m),
        ``normal`` (unit, from the surface towards the robot), ``position``, ``link``,
        ``other``."""
        ...


CAPABILITIES: dict[str, type] = {
    "kinematics": Kinematic,
    "contacts": ContactSensing,
    "scene": SceneAware,
    "arm-and-hand": ArmAndHand,
    "tool-pose": ToolPose,
    "link-poses": LinkPoses,
    "force-torque": ForceTorqueSensing,
    "proximity": ProximitySensing,
}
"""Capability names a planner's ``requires`` may use, and their protocols."""


def capability_members(protocol: type) -> tuple[str, ...]:
    """The attributes and methods a protocol asks for."""
    names = set(typing.get_type_hints(protocol)) | {
        n for n, v in vars(protocol).items() if callable(v) and not n.startswith("_")
    }
    return tuple(sorted(names))


def missing_members(cls: type, capability: str) -> list[str]:
    """The members of ``capability`` that the class ``cls`` does not have (declared on the class:
    a method, a property, or an annotated or assigned attribute)."""
    declared: set[str] = set()
    for klass in cls.__mro__:
        declared |= set(vars(klass)) | set(getattr(klass, "__annotations__", {}))
    return [m for m in capability_members(CAPABILITIES[capability]) if m not in declared]
