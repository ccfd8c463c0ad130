"""A hand's grip within its contact-force limit: torque and speed of the finger joints by the
levers and distances of what the fingers touch or are about to touch.

A position servo blocked by an object presses with its whole torque limit, so the force at a
contact is the joint's torque over its lever there: PyBullet's motor (an implicit PD law, stiff
within its ``force``) presses a finger that closes onto a bottle with the rated torque however
little it is commanded past the surface. And a rigid contact stops the finger within one
physics step, so the first touch adds the finger's momentum over that step. :class:`FingerGrip`
therefore sets, after every physics step, each grip joint's motor from the points of the
finger's links near a scene body (PyBullet's ``getClosestPoints``). A joint's lever at a point
is ``s = n . (a x (p - o))`` (m/rad: how far the point moves along the surface normal ``n``, into
the surface, per radian of the joint, whose axis ``a`` passes through ``o``; a coupled joint
adds its follower's term times the ratio).

- **Torque**: for the points within ``near`` of a surface (touching or about to), the joint's
  torque limit becomes ``clip(force x min |s|, floor, rated)``: the joint alone cannot press
  any of them with more than ``force``.
- **Speed**: a point moving towards a surface within ``brake`` of it (the joint's target on the
  side that brings it closer) may arrive at a speed whose impact stays within the rest of the
  link's limit: stopping the joint (effective inertia ``I``, from PyBullet's mass matrix at the
  straight hand, where it is largest) within one step ``h`` at the lever ``s`` presses
  ``I qdot / (|s| h)``, so the joint's velocity limit becomes ``(limit - force) h |s| / (m I)``
  (``m``: the grip joints that move the point, which share the budget). Farther off the joint
  keeps its rated speed; between ``brake`` and ``near`` its rated torque brakes it.

The reaction to another finger's push (an object pressed by the fingers against the thumb) is
not what a joint commands and may add to ``force``: the robot's limit is the meter's
(``ContactMeter``), ``force`` the part of it the grip presses with; docs/robots.md has the
measured margin. Links of one finger are never each other's surfaces (self-collision is off).

A hand uses it through :meth:`FingerGrip.attach` (after each reset: the bodies change) and
:meth:`FingerGrip.follow` (after each physics step), which read the robot's own arrays (its
actuated joints, their targets, torque and velocity limits) and re-send the motors whose limits
changed: the DLR/HIT hand and the bionic arm's hand share that code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sparsectl.plugins.robots.bullet.urdf import Model

__all__ = ["GripLimit", "FingerGrip", "GrippingRobot"]


class GripLimit(BaseModel):
    """How a hand's fingers touch what they grasp (see the module docstring)."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(
        True, description="Limit the finger joints' torque and speed by their contacts."
    )
    force: float = Field(
        3.0,
        gt=0,
        le=100,
        description="The most a grip joint may press any near point with (N): its torque "
        "limit is this times its smallest lever there. Below the links' contact limit, which "
        "also has to take the reactions to the other fingers' pushes.",
    )
    finger_force: dict[str, float] = Field(
        default_factory=dict, description="`force` of some fingers by name (N)."
    )
    opposing: dict[str, float] = Field(
        default_factory=dict,
        description="Fingers that oppose the others (a thumb), each with its most force (N): "
        "such a finger presses a body with its `force` times the number of other fingers near "
        "the same body (at least one), at most this: a pinch is balanced finger against "
        "thumb, a wrap three fingers against it.",
    )
    near: float = Field(
        0.003,
        ge=0,
        le=0.02,
        description="Points this close to a surface (m) already count as contacts for the "
        "torque limit, so that a finger touches with it, not with its rated torque (at most "
        "brake: farther off, the rated torque brakes the finger).",
    )
    floor: float = Field(
        0.02,
        ge=0,
        le=1,
        description="The least torque limit (N m): a joint whose lever at a contact is nearly "
        "zero (a point next to its axis) still holds its own link.",
    )
    brake: float = Field(
        0.005,
        ge=0,
        le=0.05,
        description="A joint closing a link onto a surface this close (m) is held to the speed "
        "at which its touch stays within the link's limit.",
    )


@dataclass(frozen=True)
class _Mover:
    """One joint axis that moves a finger link: the actuated joint ``k`` whose motor turns it,
    the PyBullet link whose frame carries it, its axis in that frame, and the coupling ratio."""

    k: int
    frame: int
    axis: tuple[float, float, float]
    ratio: float


def _movers(model: Model, link_ids: dict[str, int], act_names: list[str], grip: set[str]):
    """For every link with shapes, the axes of the grip joints on its path from the root
    (a coupled follower counts for its leader, times the ratio)."""
    by_child = {j.child: j for j in model.joints}
    leader = {c.follower: (c.leader, c.ratio) for c in model.couplings}
    out: dict[int, list[_Mover]] = {}
    for link in model.links:
        if not link.shapes:
            continue
        movers = []
        name = link.name
        while name in by_child:
            j = by_child[name]
            lead, ratio = leader.get(j.name, (j.name, 1.0))
            if j.kind == "revolute" and lead in grip:
                movers.append(_Mover(act_names.index(lead), link_ids[j.child], j.axis, ratio))
            name = j.parent
        if movers:
            out[link_ids[link.name]] = movers
    return out


def _rotate(
    quat: tuple[float, float, float, float], v: tuple[float, float, float]
) -> tuple[float, float, float]:
    """``v`` rotated by the unit quaternion ``quat`` (x, y, z, w)."""
    x, y, z, w = quat
    vx, vy, vz = v
    # t = 2 u x v; v' = v + w t + u x t
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


class GrippingRobot(Protocol):
    """What :meth:`FingerGrip.attach` and :meth:`FingerGrip.follow` use of a
    :class:`~sparsectl.plugins.robots.bullet.robot.BulletRobot` (its per-body arrays, set by
    each reset)."""

    config: Any
    _link_ids: dict[str, int]
    _act_ids: list[int]
    _targets: np.ndarray
    _efforts: np.ndarray
    _vmax: np.ndarray

    @property
    def model(self) -> Model: ...

    @property
    def joint_names(self) -> tuple[str, ...]: ...

    @property
    def client_id(self) -> int: ...

    @property
    def body(self) -> int: ...

    @property
    def scene(self) -> Any: ...

    def finger_of(self, link: str) -> str | None: ...

    def link_contact_limits(self) -> dict[str, float]: ...

    def _drive(self, joints: Any) -> None: ...


class FingerGrip:
    """The torque and velocity limits of a hand's grip joints (see the module docstring).

    ``grip_joints``: the actuated joints it limits, each with its finger and ``force``
    (name -> (finger, N): the config's, per finger); ``link_fingers``: the finger of each
    finger link (PyBullet link index -> name); ``rated``, ``rated_speed``: their
    motors' own limits for every actuated joint (N m, rad/s), what a free finger keeps;
    ``link_limits``: the contact-force limit of each link (PyBullet link index -> N; a link
    without one has no impact budget and its joints keep their speed); ``time_step``: the
    physics step (s). Torque limits are kept to 0.001 N m and speeds to 0.001 rad/s steps, so
    that motors are re-sent only when a limit really changes and last-bit differences in the
    geometry do not reach the physics.
    """

    def __init__(
        self,
        config: GripLimit,
        client_id: int,
        body: int,
        model: Model,
        link_ids: dict[str, int],
        act_names: list[str],
        grip_joints: dict[str, tuple[str, float]],
        link_fingers: dict[int, str],
        rated: np.ndarray,
        rated_speed: np.ndarray,
        link_limits: dict[int, float],
        time_step: float,
        surfaces: list[int],
    ) -> None:
        self.config = config
        self._cid, self._body = client_id, body
        self._movers = _movers(model, link_ids, act_names, set(grip_joints))
        self._force = [float(grip_joints.get(name, ("", 0.0))[1]) for name in act_names]
        self._link_fingers = dict(link_fingers)
        self._rated = [float(v) for v in rated]
        self._rated_speed = [float(v) for v in rated_speed]
        self._limits = dict(link_limits)
        self._h = float(time_step)
        self._surfaces = list(surfaces)
        self.inertia = _joint_inertia(client_id, body, model, act_names)
        """Each actuated joint's effective inertia at the straight hand (kg m^2)."""
        self.efforts = list(self._rated)
        """Every actuated joint's torque limit after the last update (N m)."""
        self.speeds = list(self._rated_speed)
        """Every actuated joint's velocity limit after the last update (rad/s)."""
        self.torque_limited = 0
        """Physics steps after which some grip joint's torque was limited."""
        self.speed_limited = 0
        """Physics steps after which some grip joint's speed was limited."""
        self.min_torque: dict[int, float] = {}
        """The least torque limit each grip joint had (N m), joints that were limited."""

    @classmethod
    def attach(
        cls, robot: GrippingRobot, config: GripLimit, grip_joints: tuple[str, ...]
    ) -> FingerGrip | None:
        """The grip of ``robot``'s ``grip_joints`` for the world just reset (None when
        ``config`` is disabled): each joint's finger and force from ``config``, the finger of
        every finger link, the motors' rated limits as the robot has them now (the model's), the
        links' contact limits (``link_contact_limits``) and every scene body as a surface."""
        if not config.enabled:
            return None
        names = list(robot.joint_names)
        unknown = [j for j in grip_joints if j not in names]
        if unknown:
            raise KeyError(f"grip joints {unknown} are not actuated joints of the robot")
        ids = robot._link_ids
        return cls(
            config,
            robot.client_id,
            robot.body,
            robot.model,
            ids,
            names,
            {
                j: (finger, config.finger_force.get(finger, config.force))
                for j in grip_joints
                for finger in [robot.finger_of(j) or ""]
            },
            {lid: f for name, lid in ids.items() if (f := robot.finger_of(name)) is not None},
            robot._efforts,
            robot._vmax,
            {ids[n]: f for n, f in robot.link_contact_limits().items()},
            robot.config.time_step,
            list(dict.fromkeys(robot.scene.bodies.values())),
        )

    def follow(self, robot: GrippingRobot) -> None:
        """After a physics step of ``robot``: recompute the limits at its joint positions and
        targets, and re-send the motors whose limits changed."""
        import pybullet as pb

        states = pb.getJointStates(robot.body, robot._act_ids, physicsClientId=robot.client_id)
        changed = self.update(np.array([s[0] for s in states]), robot._targets)
        if changed:
            for k in changed:
                robot._efforts[k] = self.efforts[k]
                robot._vmax[k] = self.speeds[k]
            robot._drive(changed)

    def update(self, q: np.ndarray, targets: np.ndarray) -> list[int]:
        """Recompute the limits after a physics step at joint positions ``q`` with motor
        ``targets``; returns the joints whose limits changed (their motors need re-sending).
        ``efforts`` and ``speeds`` then hold every actuated joint's limits."""
        import pybullet as pb

        reach = max(self.config.near, self.config.brake)
        rows = []
        for b in self._surfaces:
            for c in pb.getClosestPoints(
                bodyA=self._body, bodyB=b, distance=reach, physicsClientId=self._cid
            ):
                if c[3] in self._movers:
                    rows.append(c)
        if not rows and self.efforts == self._rated and self.speeds == self._rated_speed:
            return []  # nothing near, nothing limited: the common case of a free hand
        efforts, speeds = list(self._rated), list(self._rated_speed)
        if rows:
            self._limit(rows, q.tolist(), targets.tolist(), efforts, speeds)
        efforts = [round(v, 3) for v in efforts]
        speeds = [round(v, 3) for v in speeds]
        old = zip(self.efforts, self.speeds, strict=True)
        changed = [
            k
            for k, (e, v, (e0, v0)) in enumerate(zip(efforts, speeds, old, strict=True))
            if e != e0 or v != v0
        ]
        self.efforts, self.speeds = efforts, speeds
        limited = False
        for k, (e, rated) in enumerate(zip(efforts, self._rated, strict=True)):
            if e < rated:
                limited = True
                self.min_torque[k] = min(self.min_torque.get(k, math.inf), e)
        self.torque_limited += limited
        self.speed_limited += any(v < r for v, r in zip(speeds, self._rated_speed, strict=True))
        return changed

    def _limit(
        self,
        rows: list[Any],
        q: list[float],
        targets: list[float],
        efforts: list[float],
        speeds: list[float],
    ) -> None:
        import pybullet as pb

        # plain Python: a few dozen (point, axis) pairs, where numpy's per-call cost would be
        # most of the time
        cfg = self.config
        movers = self._movers
        frames = sorted({m.frame for c in rows for m in movers[c[3]]})
        states = pb.getLinkStates(
            self._body, frames, computeForwardKinematics=True, physicsClientId=self._cid
        )
        pose = {f: (st[4], st[5]) for f, st in zip(frames, states, strict=True)}
        axes: dict[tuple[int, tuple[float, float, float]], tuple[float, ...]] = {}
        inertia, floor, h, near, brake = self.inertia, cfg.floor, self._h, cfg.near, cfg.brake
        fingers = self._link_fingers
        # which fingers are near each body: an opposing finger balances the others there
        close: dict[int, set[str]] = {}
        for c in rows:
            if c[8] <= near:
                close.setdefault(c[2], set()).add(fingers.get(c[3], ""))
        for c in rows:
            link, d = c[3], float(c[8])
            px, py, pz = c[5]
            nx, ny, nz = (-v for v in c[7])  # PyBullet's normal points from B to A
            levers: dict[int, float] = {}
            for m in movers[link]:
                key = (m.frame, m.axis)
                if key not in axes:  # the axis and its origin in the world, once per update
                    origin, quat = pose[m.frame]
                    axes[key] = (*origin, *_rotate(quat, m.axis))
                ox, oy, oz, ax, ay, az = axes[key]
                rx, ry, rz = px - ox, py - oy, pz - oz
                s = m.ratio * (
                    nx * (ay * rz - az * ry) + ny * (az * rx - ax * rz) + nz * (ax * ry - ay * rx)
                )
                levers[m.k] = levers.get(m.k, 0.0) + s  # a coupled joint turns two axes
            force = self._force
            top = cfg.opposing.get(fingers.get(link, ""))
            if top is not None:
                others = len(close.get(c[2], set()) - {fingers[link]})
                force = [min(top, f * max(1, others)) for f in force]
            limit = self._limits.get(link, math.inf)
            for k, s in levers.items():
                size = abs(s)
                if size < 1e-9:
                    continue
                if d <= near:
                    efforts[k] = min(efforts[k], max(floor, force[k] * size))
                # the motor turns the joint towards its target: towards the surface when the
                # target lies on the side where the point's lever is positive
                if 0.0 < d <= brake and s * (targets[k] - q[k]) > 0.0 and limit < math.inf:
                    budget = max(limit - force[k], 0.0)
                    touch = budget * h * size / (len(levers) * inertia[k])
                    speeds[k] = min(speeds[k], max(touch, 1e-3))

    def metrics(self, names: list[str]) -> dict[str, Any]:
        """Counts of the limited steps and each limited joint's least torque limit."""
        return {
            "grip_force_n": {names[k]: f for k, f in enumerate(self._force) if f > 0},
            "grip_torque_limited_steps": int(self.torque_limited),
            "grip_speed_limited_steps": int(self.speed_limited),
            "grip_min_torque_nm": {
                names[k]: round(v, 4) for k, v in sorted(self.min_torque.items())
            },
        }


def _joint_inertia(client_id: int, body: int, model: Model, act_names: list[str]) -> list[float]:
    """Each actuated joint's effective inertia (kg m^2) with the other joints held, at every
    joint 0: the diagonal of PyBullet's joint-space mass matrix, a coupled leader's with its
    followers moving at their ratios (``M_ll + 2 r M_lf + r^2 M_ff``)."""
    import pybullet as pb

    n = pb.getNumJoints(body, physicsClientId=client_id)
    dofs = [
        pb.getJointInfo(body, j, physicsClientId=client_id)[1].decode()
        for j in range(n)
        if pb.getJointInfo(body, j, physicsClientId=client_id)[2] != pb.JOINT_FIXED
    ]
    mass = np.array(pb.calculateMassMatrix(body, [0.0] * len(dofs), physicsClientId=client_id))
    base = mass.shape[0] - len(dofs)  # a floating base's 6 come first
    at = {name: base + i for i, name in enumerate(dofs)}
    out = [float(mass[at[a], at[a]]) for a in act_names]
    for c in model.couplings:
        k, lead, fol = act_names.index(c.leader), at[c.leader], at[c.follower]
        out[k] += float(2 * c.ratio * mass[lead, fol] + c.ratio**2 * mass[fol, fol])
    return out
