"""What a PyBullet robot touches: its contact points per link or finger, and the grasp outcome.

Both read PyBullet's own tuples straight from the module functions (``getContactPoints``,
``getLinkState``) rather than through the client wrapper: they run every control tick.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sparsectl.geometry import quat_to_matrix
from sparsectl.plugins.robots.bullet.scene import GraspMonitor, Scene

__all__ = ["BodyContacts", "ContactMeter", "GraspWatch", "contact_points"]


def contact_points(client_id: int, body: int) -> list[Any]:
    """PyBullet's contact point tuples of ``body`` with the other bodies of its client now
    (self-contacts are the robot's own business)."""
    import pybullet as pb

    return [c for c in pb.getContactPoints(bodyA=body, physicsClientId=client_id) if c[2] != body]


class BodyContacts:
    """The contacts of one robot body with the other bodies of its client.

    ``link_names`` maps PyBullet link indices to link names (the root is -1); ``finger_groups``
    (finger name -> link-name prefixes) makes :meth:`counts` count per finger instead of per link.
    """

    def __init__(
        self,
        client_id: int,
        body: int,
        link_names: dict[int, str],
        scene: Scene,
        finger_groups: dict[str, tuple[str, ...]],
    ) -> None:
        self._cid = client_id
        self._body = body
        self._link_names = link_names
        self.scene = scene
        self.finger_groups = finger_groups
        self._keys: dict[int, str | None] = {}  # link index -> counting key, filled on first use
        self._labels: dict[int, str] = {}
        self._labelled = -1  # how many scene bodies _labels was built from

    def finger_of(self, link: str) -> str | None:
        """The finger a link belongs to, by the prefixes of ``finger_groups`` (None: no finger)."""
        for finger, prefixes in self.finger_groups.items():
            if link.startswith(prefixes):
                return finger
        return None

    def points(self) -> list[dict[str, Any]]:
        """Contact points now: ``link`` (robot link), ``other`` (scene label or body id),
        ``position`` (on the robot, world), ``normal`` (unit, from the robot into the other
        body: PyBullet's normal on B, which points from B to the robot, negated), ``force`` (N).
        """
        if self._labelled != len(self.scene.bodies):  # objects may be added after the build
            self._labels = {}
            for label, b in self.scene.bodies.items():  # the first label of a body, as label_of()
                self._labels.setdefault(b, label)
            self._labelled = len(self.scene.bodies)
        labels, names = self._labels, self._link_names
        return [
            {
                "link": names.get(c[3], str(c[3])),
                "other": labels.get(c[2], c[2]),
                "position": np.array(c[5]),
                "normal": -np.array(c[7]),
                "force": float(c[9]),
            }
            for c in contact_points(self._cid, self._body)
        ]

    def forces(self, other: str | None = None) -> dict[str, float]:
        """Total normal force (N) per robot link, optionally only against scene object ``other``."""
        out: dict[str, float] = {}
        for c in self.points():
            if other is None or c["other"] == other:
                out[c["link"]] = out.get(c["link"], 0.0) + c["force"]
        return out

    def counts(self) -> dict[str, int]:
        """Number of contact points per finger (every finger listed, 0 included) or, without
        finger groups, per link; counted from the raw tuples without building :meth:`points`."""
        counts = dict.fromkeys(self.finger_groups, 0)
        keys = self._keys
        for c in contact_points(self._cid, self._body):
            link = c[3]
            if link not in keys:
                name = self._link_names.get(link, str(link))
                keys[link] = self.finger_of(name) if self.finger_groups else name
            key = keys[link]
            if key is not None:
                counts[key] = counts.get(key, 0) + 1
        return counts


class ContactMeter:
    """The contact force of a robot against everything but itself, measured in every physics
    substep (after ``stepSimulation``, from PyBullet's contact points of that step).

    The force of a contact is the sum of the normal forces of all points between one robot link
    and one other body: PyBullet splits a face-on touch into up to four points whose shares
    depend on the solver, their sum is the force that link puts on that body. A jaw squeezing a
    held object is one contact per jaw (the squeeze force), not twice the squeeze; a gripper
    pressing the table with both jaws is two contacts. ``peak`` is the largest contact of the
    substep; the meter keeps the run's maximum, the substeps above the limit (their simulated
    time), each link's largest contact, and the largest contact since the last
    :meth:`take_tick` (the Rerun series). A link of ``link_limits`` (link index -> N) is held to
    its own limit instead of ``limit`` (a finger's phalanges to the finger's rating).
    """

    def __init__(
        self,
        client_id: int,
        body: int,
        limit: float,
        h: float,
        link_limits: dict[int, float] | None = None,
        link_names: dict[int, str] | None = None,
    ) -> None:
        self._cid = client_id
        self._body = body
        self.limit = float(limit)
        self.link_limits = dict(link_limits or {})
        self._names = dict(link_names or {})
        self.link_peaks: dict[int, float] = {}
        """Each robot link's largest contact of the run (N), links that touched something."""
        self.h = float(h)
        self.max_force = 0.0
        self.substeps = 0
        self.above = 0
        self.peak = 0.0
        """The largest contact of the last substep (N)."""
        self.peak_normal = np.zeros(3)
        """Unit normal of that contact's strongest point, from the robot into the other body."""
        self.contacts: dict[tuple[int, int], float] = {}
        """The last substep's contacts: (robot link index, other body id) -> force (N)."""
        self._tick_max = 0.0

    def measure(self) -> float:
        """Read the contacts of the step just taken; returns its peak contact force (N)."""
        sums: dict[tuple[int, int], float] = {}
        strongest: dict[tuple[int, int], tuple[float, Any]] = {}
        for c in contact_points(self._cid, self._body):
            key, f = (c[3], c[2]), float(c[9])
            sums[key] = sums.get(key, 0.0) + f
            if f > strongest.get(key, (-1.0, None))[0]:
                strongest[key] = (f, c[7])
        peak = 0.0
        if sums:
            key = max(sums, key=lambda k: sums[k])
            peak = sums[key]
            self.peak_normal = -np.asarray(strongest[key][1], float)  # PyBullet's is B to A
        self.peak = peak
        self.contacts = sums
        self.substeps += 1
        peaks, limits = self.link_peaks, self.link_limits
        for (link, _), f in sums.items():
            if f > peaks.get(link, 0.0):
                peaks[link] = f
        if limits:  # each contact against its link's own limit
            over = any(f > limits.get(k[0], self.limit) for k, f in sums.items())
        else:
            over = peak > self.limit
        if over:
            self.above += 1
        if peak > self.max_force:
            self.max_force = peak
        if peak > self._tick_max:
            self._tick_max = peak
        return peak

    def take_tick(self) -> float:
        """The largest contact since the previous call (N), for a per-tick series."""
        out, self._tick_max = self._tick_max, 0.0
        return out

    def metrics(self) -> dict[str, Any]:
        """The limit, the run's peak, the substeps above the limit and their time, and each
        link's peak (``link_contact_peaks_n``) with its limit where it has its own."""
        name = self._names.get
        out: dict[str, Any] = {
            "contact_limit_n": self.limit,
            "max_contact_force_n": round(self.max_force, 4),
            "substeps_above_limit": int(self.above),
            "time_above_limit_ms": round(self.above * self.h * 1e3, 4),
            "metered_substeps": int(self.substeps),
            "link_contact_peaks_n": {
                name(k, str(k)): round(v, 4) for k, v in sorted(self.link_peaks.items())
            },
        }
        if self.link_limits:
            out["link_contact_limits_n"] = {
                name(k, str(k)): round(v, 4) for k, v in sorted(self.link_limits.items())
            }
        return out


class GraspWatch:
    """Feeds a :class:`GraspMonitor` the object's position and the hand frame's pose each tick.

    ``hand_id`` is the PyBullet link index of the hand frame (-1: the root, whose pose comes
    from ``base_pose()``, position and rotation matrix).
    """

    def __init__(
        self,
        monitor: GraspMonitor,
        client_id: int,
        body: int,
        object_body: int,
        hand_id: int,
        base_pose: Callable[[], tuple[np.ndarray, np.ndarray]],
    ) -> None:
        self.monitor = monitor
        self._cid = client_id
        self._body = body
        self._object = object_body
        self._hand = hand_id
        self._base_pose = base_pose

    def update(self, dt: float) -> None:
        """One sample, ``dt`` seconds after the previous one."""
        import pybullet as pb

        cid = self._cid
        # the same numbers as scene.pose() and link_pose(), read without the wrappers
        obj = np.array(pb.getBasePositionAndOrientation(self._object, physicsClientId=cid)[0])
        if self._hand < 0:
            hand_pos, hand_rot = self._base_pose()
        else:
            st = pb.getLinkState(
                self._body, self._hand, computeForwardKinematics=True, physicsClientId=cid
            )
            hand_pos, hand_rot = np.array(st[4]), quat_to_matrix(np.array(st[5]))
        self.monitor.update(dt, obj, hand_pos, hand_rot)
