"""How close a robot is to what it might touch, and how fast it may approach it.

:class:`ApproachLimit` is the limit curve, a config field of the robots that have one; its
derivation is in ``docs/robots.md`` (section "Contact safety"). :class:`Proximity` asks
PyBullet's ``getClosestPoints`` for the nearest point of each of the robot's moving links (and
of each object it holds) to each scene body, within the curve's ``radius``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sparsectl.plugins.robots.bullet.contacts import contact_points
from sparsectl.plugins.robots.bullet.scene import Scene

__all__ = ["ApproachLimit", "Proximity", "SolidClearance"]


class ApproachLimit(BaseModel):
    """The speed at which a robot point may approach a surface, by its distance to it.

    ``v(d) = min(max_speed, sqrt(contact_speed^2 + 2 deceleration (d - standoff)))`` for
    ``d > standoff`` and ``contact_speed`` below: a point at this speed that brakes at
    ``deceleration`` reaches the stand-off at no more than ``contact_speed``. A command is
    never placed closer than ``standoff`` to a known surface.
    """

    model_config = ConfigDict(extra="forbid")

    contact_speed: float = Field(
        0.005,
        gt=0,
        le=0.5,
        description="Approach speed allowed at the stand-off (m/s): the speed of an unexpected "
        "first touch that stays under the force limit within one physics step.",
    )
    deceleration: float = Field(
        1.0, gt=0, le=20, description="Braking deceleration the curve assumes (m/s^2)."
    )
    standoff: float = Field(
        0.002,
        ge=0,
        le=0.05,
        description="Commands stop this far off a known surface (m): a position servo "
        "commanded into a surface presses with its full torque.",
    )
    max_speed: float = Field(
        2.0, gt=0, le=10, description="The curve's ceiling (m/s); planners have their own."
    )
    radius: float = Field(
        0.25,
        gt=0,
        le=2,
        description="Surfaces farther than this are not looked for (m); the curve must allow "
        "the planners' speeds there.",
    )

    def speed(self, distance: float) -> float:
        """The largest approach speed (m/s) at ``distance`` (m) from a surface."""
        over = max(0.0, float(distance) - self.standoff)
        return min(self.max_speed, math.sqrt(self.contact_speed**2 + 2 * self.deceleration * over))


class Proximity:
    """Closest points between a robot's ``links`` (names) and the scene's bodies.

    A body in contact with every link of ``holders`` (the two jaws of a gripper) is held: it is
    not a surface to keep clear of, and its own closest points to the other bodies count as the
    robot's (what it carries must not hit the table either).
    """

    def __init__(
        self,
        client_id: int,
        body: int,
        link_ids: dict[str, int],
        scene: Scene,
        links: tuple[str, ...],
        holders: tuple[str, ...] = (),
    ) -> None:
        unknown = [n for n in (*links, *holders) if n not in link_ids]
        if unknown:
            raise KeyError(f"no links {unknown} on this robot")
        self._cid = client_id
        self._body = body
        self._links = [link_ids[n] for n in links]
        self._names = {link_ids[n]: n for n in links}
        self._holders = [link_ids[n] for n in holders]
        self.scene = scene

    def held(self) -> set[int]:
        """Scene bodies touched by every holder link now."""
        if not self._holders:
            return set()
        touching: dict[int, set[int]] = {}
        for c in contact_points(self._cid, self._body):
            if c[3] in self._holders:
                touching.setdefault(c[2], set()).add(c[3])
        return {b for b, who in touching.items() if len(who) == len(self._holders)}

    def points(self, radius: float) -> list[dict[str, Any]]:
        """One entry per (robot link or held object, scene body) pair closer than ``radius``:
        ``distance`` (m, negative: penetrating), ``normal`` (unit, from the surface towards the
        robot), ``position`` (on the robot), ``link`` (or ``held:<label>``), ``other`` (label)."""
        import pybullet as pb

        cid = self._cid
        held = self.held()
        labels = {b: label for label, b in reversed(list(self.scene.bodies.items()))}
        others = [b for b in labels if b not in held]
        out: list[dict[str, Any]] = []
        sources = [(self._body, lid, self._names[lid]) for lid in self._links]
        sources += [(b, -1, f"held:{labels[b]}") for b in held]
        for a, lid, name in sources:
            for b in others:
                pts = pb.getClosestPoints(
                    bodyA=a, bodyB=b, distance=radius, linkIndexA=lid, physicsClientId=cid
                )
                if not pts:
                    continue
                c = min(pts, key=lambda p: p[8])
                n = np.asarray(c[7], float)  # PyBullet's normal on B points from B to A
                norm = float(np.linalg.norm(n))
                if norm < 1e-9:
                    continue
                out.append(
                    {
                        "distance": float(c[8]),
                        "normal": n / norm,
                        "position": np.asarray(c[5], float),
                        "link": name,
                        "other": labels[b],
                    }
                )
        return out


class SolidClearance:
    """The ``proximity`` capability of a robot all of whose solid links move with the hand (a
    hand on a commanded wrist, an arm carrying its hand): :attr:`approach` is the config's limit
    curve, :meth:`clearance` the nearest points of every link with shapes. A PyBullet robot
    mixes it in before :class:`~sparsectl.plugins.robots.bullet.robot.BulletRobot` and calls
    :meth:`_track_clearance` after each reset (the bodies change)."""

    config: Any
    scene: Scene
    model: Any
    client_id: int
    body: int
    _link_ids: dict[str, int]
    _proximity: Proximity

    @property
    def approach(self) -> ApproachLimit:
        """The limit curve of the robot's approach speed (config ``approach``)."""
        return self.config.approach

    def clearance(self) -> list[dict[str, Any]]:
        """Every solid link's nearest points to each scene body within ``approach.radius``
        (see :meth:`Proximity.points`)."""
        return self._proximity.points(self.config.approach.radius)

    def overlaps(self) -> list[dict[str, Any]]:
        """Every (link, scene body) pair that interpenetrates now (PyBullet's closest points
        at a negative distance): ``link``, ``other`` (label) and ``distance_m`` (< 0, the
        depth), deepest first. The bionic arm checks it after each reset
        (``metrics()["reset_overlaps"]``)."""
        found = [p for p in self._proximity.points(0.0) if p["distance"] < 0.0]
        found.sort(key=lambda p: p["distance"])
        return [
            {"link": p["link"], "other": p["other"], "distance_m": round(p["distance"], 5)}
            for p in found
        ]

    def _track_clearance(self) -> None:
        # what moves: every link with shapes (not shapeless frames such as knuckles and tips)
        solid = tuple(link.name for link in self.model.links if link.shapes)
        self._proximity = Proximity(self.client_id, self.body, self._link_ids, self.scene, solid)
