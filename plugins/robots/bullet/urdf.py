"""A small URDF model description written in code, and its XML.

Every robot of ``sparsectl.robots`` is described once as a :class:`Model` (links with primitive
shapes, joints with origins, axes and limits, and the couplings between joints). The same
description produces the URDF that PyBullet loads (:meth:`Model.to_urdf`) and the numpy
kinematics of :mod:`sparsectl.plugins.robots.bullet.kinematics`, so the two cannot disagree.

Only primitive shapes are used (box, cylinder, capsule, sphere): no vendor mesh or URDF is copied.
Inertias are those of the solid primitive with the link's mass, about its centre of mass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

__all__ = [
    "Shape",
    "Link",
    "Joint",
    "Coupling",
    "Model",
    "shape_inertia",
]

ShapeKind = Literal["box", "cylinder", "capsule", "sphere"]


def quoteattr(value: str) -> str:
    """An XML attribute value in double quotes (xml.sax.saxutils would import urllib and ssl,
    a fifth of `sparsectl validate`'s start-up)."""
    escaped = (
        value.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
    )
    return f'"{escaped}"'


@dataclass(frozen=True)
class Shape:
    """A primitive collision/visual shape in its link's frame.

    Attributes
    ----------
    kind : ``box`` (size = full extents x, y, z), ``cylinder``/``capsule`` (radius, length of the
        cylindrical part, along the shape's local z), ``sphere`` (radius).
    size : the dimensions in metres, as above.
    xyz, rpy : the shape's origin in the link frame (metres; radians, URDF roll-pitch-yaw).
    rgba : colour for the GUI and the Rerun recording.
    """

    kind: ShapeKind
    size: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)

    def __post_init__(self) -> None:
        need = {"box": 3, "cylinder": 2, "capsule": 2, "sphere": 1}[self.kind]
        if len(self.size) != need or any(s <= 0 for s in self.size):
            raise ValueError(f"{self.kind} needs {need} positive sizes, got {self.size}")

    def geometry_xml(self) -> str:
        s = self.size
        if self.kind == "box":
            return f'<box size="{s[0]:.6g} {s[1]:.6g} {s[2]:.6g}"/>'
        if self.kind == "sphere":
            return f'<sphere radius="{s[0]:.6g}"/>'
        return f'<{self.kind} radius="{s[0]:.6g}" length="{s[1]:.6g}"/>'

    def volume(self) -> float:
        s = self.size
        if self.kind == "box":
            return s[0] * s[1] * s[2]
        if self.kind == "sphere":
            return 4.0 / 3.0 * math.pi * s[0] ** 3
        if self.kind == "cylinder":
            return math.pi * s[0] ** 2 * s[1]
        return math.pi * s[0] ** 2 * s[1] + 4.0 / 3.0 * math.pi * s[0] ** 3


def shape_inertia(shape: Shape, mass: float) -> np.ndarray:
    """Principal inertia (3,) of a solid primitive of ``mass`` kg about its centre, local axes.

    A capsule is approximated by a cylinder of the capsule's full length (its caps included),
    which overestimates the axial-perpendicular inertia by a few percent: good enough for a
    simulator's stability and much better than the unit inertias tools often default to.
    """
    s = shape.size
    if shape.kind == "box":
        x, y, z = s
        return mass / 12.0 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])
    if shape.kind == "sphere":
        return np.full(3, 0.4 * mass * s[0] ** 2)
    r, h = s[0], s[1] + (2 * s[0] if shape.kind == "capsule" else 0.0)
    ixx = mass / 12.0 * (3 * r * r + h * h)
    return np.array([ixx, ixx, 0.5 * mass * r * r])


@dataclass
class Link:
    """A rigid body: mass (kg), shapes (collision = visual), centre of mass in the link frame.

    ``inertia`` defaults to that of the first shape (or a small sphere when there is none).
    """

    name: str
    mass: float
    shapes: list[Shape] = field(default_factory=list)
    com: tuple[float, float, float] | None = None
    inertia: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.mass <= 0:
            raise ValueError(
                f"link {self.name}: mass must be positive (PyBullet treats 0 as static)"
            )

    def inertial(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(centre of mass, principal inertia) in the link frame."""
        if self.shapes:
            main = self.shapes[0]
            com = self.com if self.com is not None else main.xyz
            inertia = self.inertia
            if inertia is None:
                # The main shape's inertia in its own axes, rotated into the link frame's axes
                # (diagonal kept: shapes here are aligned with the link axes up to 90-degree turns).
                from sparsectl.geometry import quat_from_rpy, quat_to_matrix

                principal = shape_inertia(main, self.mass)
                rot = quat_to_matrix(quat_from_rpy(main.rpy))
                full = rot @ np.diag(principal) @ rot.T
                inertia = (float(full[0, 0]), float(full[1, 1]), float(full[2, 2]))
        else:
            com = self.com if self.com is not None else (0.0, 0.0, 0.0)
            inertia = self.inertia or tuple(shape_inertia(Shape("sphere", (0.01,)), self.mass))
        return tuple(com), tuple(max(float(i), 1e-9) for i in inertia)  # type: ignore[return-value]

    def to_xml(self, min_inertia: float = 0.0) -> str:
        com, inertia = self.inertial()
        inertia = tuple(max(i, min_inertia) for i in inertia)  # type: ignore[assignment]
        parts = [f"  <link name={quoteattr(self.name)}>"]
        parts.append(
            f'    <inertial><origin xyz="{_fmt(com)}"/><mass value="{self.mass:.6g}"/>'
            f'<inertia ixx="{inertia[0]:.6g}" iyy="{inertia[1]:.6g}" izz="{inertia[2]:.6g}" '
            'ixy="0" ixz="0" iyz="0"/></inertial>'
        )
        for shape in self.shapes:
            origin = f'<origin xyz="{_fmt(shape.xyz)}" rpy="{_fmt(shape.rpy)}"/>'
            rgba = _fmt(shape.rgba)
            parts.append(
                f"    <visual>{origin}<geometry>{shape.geometry_xml()}</geometry>"
                f'<material name="c{abs(hash(shape.rgba)) % 10**8}"><color rgba="{rgba}"/>'
                "</material></visual>"
            )
            parts.append(
                f"    <collision>{origin}<geometry>{shape.geometry_xml()}</geometry></collision>"
            )
        parts.append("  </link>")
        return "\n".join(parts)


JointKind = Literal["revolute", "prismatic", "fixed"]


@dataclass
class Joint:
    """A joint between two links; ``xyz``/``rpy`` place the child frame in the parent frame.

    Limits are in rad (revolute) or m (prismatic); ``effort`` in N m or N; ``velocity`` in rad/s
    or m/s. ``actuated`` False marks a passive joint driven by a :class:`Coupling`.
    """

    name: str
    kind: JointKind
    parent: str
    child: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    lower: float = 0.0
    upper: float = 0.0
    effort: float = 0.0
    velocity: float = 0.0
    damping: float = 0.0
    actuated: bool = True

    def __post_init__(self) -> None:
        if self.kind != "fixed" and not self.lower <= self.upper:
            raise ValueError(f"joint {self.name}: lower limit above upper")

    def to_xml(self) -> str:
        parts = [f"  <joint name={quoteattr(self.name)} type={quoteattr(self.kind)}>"]
        parts.append(
            f"    <parent link={quoteattr(self.parent)}/><child link={quoteattr(self.child)}/>"
        )
        parts.append(f'    <origin xyz="{_fmt(self.xyz)}" rpy="{_fmt(self.rpy)}"/>')
        if self.kind != "fixed":
            parts.append(f'    <axis xyz="{_fmt(self.axis)}"/>')
            parts.append(
                f'    <limit lower="{self.lower:.6g}" upper="{self.upper:.6g}" '
                f'effort="{self.effort:.6g}" velocity="{self.velocity:.6g}"/>'
            )
            parts.append(f'    <dynamics damping="{self.damping:.6g}" friction="0"/>')
        parts.append("  </joint>")
        return "\n".join(parts)


@dataclass(frozen=True)
class Coupling:
    """A passive joint that follows an actuated one: ``q_follower = ratio * q_leader``.

    PyBullet has no URDF mimic joints; the robot enforces this with a follower servo or a gear
    constraint (``BulletRobot.coupled_by``), and the numpy kinematics apply it when mapping
    actuated coordinates to all joints.
    """

    leader: str
    follower: str
    ratio: float = 1.0


@dataclass
class Model:
    """A whole robot: links, joints (tree from ``root``), couplings and named frames."""

    name: str
    root: str
    links: list[Link]
    joints: list[Joint]
    couplings: list[Coupling] = field(default_factory=list)
    min_inertia: float = 0.0
    """Floor of every principal inertia in the URDF (kg m^2): the reflected rotor inertia of
    geared joints. PyBullet's motor constraints stop converging (steady errors, saturated motors)
    when links of ~1e-6 kg m^2 hang off links a thousand times heavier."""

    def __post_init__(self) -> None:
        names = [link.name for link in self.links]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: duplicate link names")
        known = set(names)
        children = set()
        for joint in self.joints:
            if joint.parent not in known or joint.child not in known:
                raise ValueError(f"{self.name}: joint {joint.name} names an unknown link")
            if joint.child in children:
                raise ValueError(f"{self.name}: link {joint.child} has two parents")
            children.add(joint.child)
        if self.root in children or self.root not in known:
            raise ValueError(f"{self.name}: root {self.root!r} must be a link without a parent")
        joint_names = {j.name for j in self.joints}
        for c in self.couplings:
            if c.leader not in joint_names or c.follower not in joint_names:
                raise ValueError(f"{self.name}: coupling {c} names an unknown joint")

    @property
    def actuated_joints(self) -> list[Joint]:
        """Movable joints with their own actuator, in declaration order (the command order)."""
        return [j for j in self.joints if j.kind != "fixed" and j.actuated]

    @property
    def movable_joints(self) -> list[Joint]:
        return [j for j in self.joints if j.kind != "fixed"]

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"{self.name} has no joint {name!r}")

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(f"{self.name} has no link {name!r}")

    def ordered_joints(self) -> list[Joint]:
        """Joints in breadth-first order from the root (parents before children)."""
        by_parent: dict[str, list[Joint]] = {}
        for j in self.joints:
            by_parent.setdefault(j.parent, []).append(j)
        order: list[Joint] = []
        frontier = [self.root]
        while frontier:
            nxt: list[str] = []
            for link in frontier:
                for j in by_parent.get(link, []):
                    order.append(j)
                    nxt.append(j.child)
            frontier = nxt
        return order

    def total_mass(self) -> float:
        return float(sum(link.mass for link in self.links))

    def to_urdf(self) -> str:
        """The URDF XML text of the model (links in declaration order, the root first)."""
        root = self.link(self.root)
        links = [root] + [link for link in self.links if link.name != self.root]
        body = "\n".join(
            [link.to_xml(self.min_inertia) for link in links]
            + [j.to_xml() for j in self.ordered_joints()]
        )
        header = (
            f'<?xml version="1.0"?>\n<!-- generated by sparsectl.robots from published '
            f"dimensions; no vendor files -->\n<robot name={quoteattr(self.name)}>"
        )
        return f"{header}\n{body}\n</robot>\n"


def _fmt(values: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)
