"""``marker-hand``: seed 001's physically simulated human hand, driven by its markers.

Seed 001: "The simulated hand consisted of 27 DOFs: 4 DOFs per finger, 7 thumb DOFs, and 6 wrist
DOFs for position and orientation ... The kinematics of the hand were created manually using the
marker positions from a single frame ... Springs of critical damping are attached between each
desired marker location and corresponding location on the hand." (Zordan and van der Horst's
motion-capture controller.)

Its arithmetic does not add up (4 x 4 + 7 + 6 = 29). We keep the stated total of 27 and the
stated 4 DOF per finger and 6 wrist DOF, which leaves 5 for the thumb (CMC flexion and
abduction, MCP flexion and abduction, IP flexion) - the usual anatomical count.

Model from one frame of markers (names as in ``hand_mocap_pillow_grasp``: ``hand_top``,
``hand_left``, ``hand_right`` on the back of the hand, ``<finger>_middle`` and ``<finger>_tip``):

- palm frame: origin between ``hand_left`` and ``hand_right``, x towards ``hand_top``, z the
  back-of-hand normal, signed so that the fingertips of the frame lie on the palm side (-z);
- finger joint centres lie ``SKIN`` (10 mm) under their dorsal markers, and the model carries
  each finger marker that far above its phalanx; each knuckle (MCP) is 5 mm distal of
  ``hand_top`` (which sits over the metacarpal heads), level with its middle marker across the
  hand; the proximal phalanx reaches the joint under the middle marker (taken as the PIP), and
  the rest to the tip is split 58:42 into middle and distal phalanges (human proportions);
- the thumb's CMC joint 10 mm under the wrist marker nearer the thumb, its metacarpal reaching
  the thumb's middle marker (taken as the MCP joint), the rest split 55:45.

At q = 0 the fingers are straight along the palm x axis (the thumb 45 deg outwards); the frame's
own pose is reached by the springs. The hand floats (a free base = the 6 wrist DOF) without
gravity by default, as a kinematic stand-in for an arm; the joints have no motors, only damping
and limits, so the marker springs are the whole controller.

Command: marker positions, through :meth:`MarkerHand.set_markers` or ``RobotCommand.joint_targets``
holding the flattened (M x 3) marker array (the message has no marker field yet); a joint-angle
command of the 21 joints is turned into marker targets by forward kinematics at the current
wrist pose.
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.geometry import matrix_to_quat, quat_to_matrix
from sparsectl.plugins.robots.bullet.robot import BulletRobot, BulletRobotConfig
from sparsectl.plugins.robots.bullet.scene import SceneConfig
from sparsectl.plugins.robots.bullet.urdf import Joint, Link, Model, Shape
from sparsectl.types import RobotCommand

__all__ = ["MarkerHand", "marker_hand_model", "HandGeometry", "DEFAULT_FRAME", "FINGERS"]

DEG = math.pi / 180
FINGERS = ("thumb", "index", "middle", "ring", "little")
HAND_MARKERS = ("hand_top", "hand_left", "hand_right")
SKIN = 0.01  # depth of the finger joint centres under the dorsal skin markers (m)
# A synthetic right hand, back up, in metres, from typical adult proportions (palm about 90 mm,
# index finger about 100 mm), slightly flexed: lets the plugin build without any recording.
DEFAULT_FRAME: dict[str, tuple[float, float, float]] = {
    "hand_top": (0.050, 0.0, 0.005),
    "hand_left": (0.0, 0.020, 0.0),
    "hand_right": (0.0, -0.020, 0.0),
    "thumb_middle": (0.050, 0.070, -0.025),
    "thumb_tip": (0.085, 0.095, -0.035),
    "index_middle": (0.125, 0.030, -0.005),
    "index_tip": (0.180, 0.033, -0.020),
    "middle_middle": (0.130, 0.010, -0.005),
    "middle_tip": (0.190, 0.010, -0.020),
    "ring_middle": (0.125, -0.010, -0.005),
    "ring_tip": (0.180, -0.012, -0.020),
    "little_middle": (0.115, -0.030, -0.008),
    "little_tip": (0.160, -0.034, -0.020),
}
# joint ranges (rad): fingers MCP abd/flex, PIP, DIP; thumb CMC flex/abd, MCP flex/abd, IP
FINGER_LIMITS = (
    (-25 * DEG, 25 * DEG),
    (-35 * DEG, 90 * DEG),
    (-10 * DEG, 110 * DEG),
    (-20 * DEG, 80 * DEG),
)
THUMB_LIMITS = (
    (-20 * DEG, 60 * DEG),
    (-30 * DEG, 60 * DEG),
    (-10 * DEG, 70 * DEG),
    (-15 * DEG, 15 * DEG),
    (-10 * DEG, 80 * DEG),
)


class HandGeometry:
    """Segment lengths and frames of a hand, measured from one frame of markers.

    Parameters
    ----------
    frame : marker name -> position (3,), metres, any world frame.

    Attributes
    ----------
    palm_rot, palm_origin : the palm frame in the markers' frame.
    knuckles : finger -> knuckle position in the palm frame.
    lengths : finger -> segment lengths (3 for the thumb and the fingers).
    markers : marker name -> its position in the palm frame in the measured frame.
    """

    def __init__(self, frame: dict[str, Any]) -> None:
        need = set(HAND_MARKERS) | {f"{f}_{k}" for f in FINGERS for k in ("middle", "tip")}
        missing = sorted(need - set(frame))
        if missing:
            raise ValueError(f"marker-hand: the frame lacks markers {', '.join(missing)}")
        pts = {k: np.asarray(frame[k], float) for k in need}
        for k, v in pts.items():
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"marker-hand: marker {k} must be 3 finite numbers (got {v})")
        origin = (pts["hand_left"] + pts["hand_right"]) / 2
        x = pts["hand_top"] - origin
        if np.linalg.norm(x) < 1e-3:
            raise ValueError("marker-hand: hand_top coincides with the wrist markers")
        x /= np.linalg.norm(x)
        y = pts["hand_left"] - pts["hand_right"]
        y -= x * (x @ y)
        y /= np.linalg.norm(y)
        z = np.cross(x, y)
        tips = np.mean([pts[f"{f}_tip"] for f in FINGERS[1:]], axis=0) - origin
        if tips @ z > 0:  # the fingertips must be on the palm side: flip to keep it right-handed
            y, z = -y, -z
        self.palm_rot = np.stack([x, y, z], axis=1)
        self.palm_origin = origin
        local = {k: self.palm_rot.T @ (v - origin) for k, v in pts.items()}
        self.markers = local
        top = local["hand_top"]
        self.knuckles: dict[str, np.ndarray] = {}
        self.lengths: dict[str, tuple[float, float, float]] = {}
        skin = np.array([0.0, 0.0, SKIN])
        for f in FINGERS[1:]:
            # joint centres lie SKIN below the back-of-hand markers (the model carries each
            # marker SKIN above its phalanx); the knuckle row is just distal of hand_top, which
            # sits over the metacarpal heads
            mid, tip = local[f"{f}_middle"] - skin, local[f"{f}_tip"] - skin
            knuckle = np.array([top[0] + 0.005, mid[1], top[2] - SKIN])
            rest = float(np.linalg.norm(tip - mid))
            self.knuckles[f] = knuckle
            self.lengths[f] = (
                max(float(np.linalg.norm(mid - knuckle)), 0.02),
                0.58 * rest,
                0.42 * rest,
            )

        side = "hand_left" if local["hand_left"][1] * local["thumb_middle"][1] > 0 else "hand_right"
        cmc = local[side] - np.array([0.0, 0.0, 0.01])
        mid, tip = local["thumb_middle"], local["thumb_tip"]
        rest = float(np.linalg.norm(tip - mid))
        self.knuckles["thumb"] = cmc
        self.thumb_side = 1.0 if local["thumb_middle"][1] > 0 else -1.0
        self.lengths["thumb"] = (
            max(float(np.linalg.norm(mid - cmc)), 0.02),
            0.55 * rest,
            0.45 * rest,
        )


def marker_hand_model(geom: HandGeometry, name: str = "marker_hand") -> Model:
    """The 21-joint hand on a floating palm (27 DOF with the 6 of the free base)."""
    skin = (0.95, 0.8, 0.7, 1.0)
    top = geom.markers["hand_top"]
    palm_len = top[0] + 0.02
    half_w = max(abs(k[1]) for f, k in geom.knuckles.items() if f != "thumb") + 0.01
    links = [
        Link(
            "palm",
            0.4,
            [
                Shape(
                    "box", (palm_len, 2 * half_w, 0.025), xyz=(palm_len / 2, 0, -0.0125), rgba=skin
                )
            ],
            com=(0.0, 0.0, 0.0),
        ),
    ]
    joints: list[Joint] = []
    along_x = (0.0, math.pi / 2, 0.0)
    for f in FINGERS:
        l1, l2, l3 = geom.lengths[f]
        r = 0.009 if f in ("thumb", "index", "middle") else 0.008
        names = (
            ("cmc_flex", "cmc_abd", "mcp_flex", "mcp_abd", "ip")
            if f == "thumb"
            else ("mcp_abd", "mcp_flex", "pip", "dip")
        )
        limits = THUMB_LIMITS if f == "thumb" else FINGER_LIMITS
        axes = (
            ((0, 1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1), (0, 1, 0))
            if f == "thumb"
            else ((0, 0, 1), (0, 1, 0), (0, 1, 0), (0, 1, 0))
        )
        # where each joint sits along the chain (in the previous link's frame)
        offsets = (
            ((0, 0, 0), (0, 0, 0), (l1, 0, 0), (0, 0, 0), (l2, 0, 0))
            if f == "thumb"
            else ((0, 0, 0), (0, 0, 0), (l1, 0, 0), (l2, 0, 0))
        )
        segment = (
            {1: l1, 3: l2, 4: l3} if f == "thumb" else {1: l1, 2: l2, 3: l3}
        )  # joint index -> length of the phalanx that follows it
        parent = "palm"
        for k, (jn, lim, axis, off) in enumerate(zip(names, limits, axes, offsets, strict=True)):
            child = f"{f}_{jn}_link"
            length = segment.get(k)
            shapes = (
                [
                    Shape(
                        "capsule",
                        (r, max(length - 2 * r, 1e-3)),
                        xyz=(length / 2, 0, 0),
                        rpy=along_x,
                        rgba=skin,
                    )
                ]
                if length
                else []
            )
            mass = 0.015 if length else 0.005
            links.append(Link(child, mass, shapes, com=(length / 2, 0, 0) if length else (0, 0, 0)))
            rpy = (0.0, 0.0, 0.0)
            xyz = off
            if k == 0:
                xyz = tuple(geom.knuckles[f])
                if f == "thumb":
                    rpy = (0.0, 0.0, geom.thumb_side * 45 * DEG)
            joints.append(
                Joint(
                    f"{f}_{jn}",
                    "revolute",
                    parent,
                    child,
                    xyz=xyz,
                    rpy=rpy,
                    axis=axis,
                    lower=lim[0],
                    upper=lim[1],
                    effort=0.0,
                    velocity=20.0,
                    damping=0.005,
                )
            )
            parent = child
        links.append(Link(f"{f}_tip", 0.001, [], com=(0, 0, 0)))
        joints.append(Joint(f"{f}_tip_fixed", "fixed", parent, f"{f}_tip", xyz=(l3, 0, 0)))
    return Model(name, "palm", links, joints, min_inertia=2e-6)


class MarkerHand(BulletRobot["MarkerHand.Config"]):
    """Seed 001's marker-driven simulated hand (see the module docstring)."""

    class Config(BulletRobotConfig):
        type: Literal["marker-hand"] = "marker-hand"
        frame: dict[str, tuple[float, float, float]] = Field(
            default_factory=lambda: dict(DEFAULT_FRAME),
            description="One frame of markers (name -> x, y, z in m) the hand is built from.",
        )
        position: tuple[float, float, float] = Field(
            (0.0, 0.0, 1.0), description="Where the frame's palm origin is put in the world (m)."
        )
        gravity: float = Field(
            0.0, ge=0, description="Gravity (m/s^2); 0: the hand floats as if held by an arm."
        )
        stiffness: float = Field(
            100.0, gt=0, le=1000, description="Spring constant of every marker spring (N/m)."
        )
        time_step: float = Field(
            1 / 960,
            gt=0,
            le=0.02,
            description="Physics step (s). The springs are explicit forces on light phalanges "
            "whose effective mass at the marker is a few grams: c dt / m must stay below 1.",
        )
        joint_friction: float = Field(
            0.01, ge=0, le=1, description="Dry friction torque of every joint (N m)."
        )
        palm_stiffness: float = Field(
            2000.0,
            gt=0,
            le=20000,
            description="Spring constant of the three palm markers (N/m): the palm is heavy, so "
            "its springs can be stiff and the wrist follows fast motion closely.",
        )
        damping_ratio: float = Field(
            1.0, gt=0, le=5, description="Spring damping relative to critical (1: seed 001)."
        )
        scene: SceneConfig = Field(
            default_factory=lambda: SceneConfig(table=False),
            description="Scene around the hand (default: empty, no table).",
        )

    hand_link = "palm"
    fixed_base = False
    finger_groups = {f: (f"{f}_",) for f in FINGERS}
    # the springs' state: the current marker targets (world, NaN rows: missing markers), when
    # and how fast they moved, the mass each spring pulls (built by reset())
    _marker_targets: np.ndarray | None = None
    _marker_time: float | None = None
    _marker_vel: np.ndarray | None = None
    _link_mass: dict[str, float] | None = None

    @cached_property
    def geometry(self) -> HandGeometry:
        return HandGeometry(self.config.frame)

    def build_model(self) -> Model:
        return marker_hand_model(self.geometry)

    def _base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.config.position), matrix_to_quat(self.geometry.palm_rot)

    @property
    def marker_names(self) -> tuple[str, ...]:
        """The markers that drive the hand, in command order."""
        return tuple(self._attach)

    @cached_property
    def _attach(self) -> dict[str, tuple[str, np.ndarray]]:
        """marker -> (link, point in the link frame) on the model at q = 0."""
        g = self.geometry
        a = {k: ("palm", g.markers[k].copy()) for k in HAND_MARKERS}
        for f in FINGERS:
            l1, _, l3 = g.lengths[f]
            # on the ends of the phalanges (not on the massless tip frames: the springs are
            # explicit forces and need a link with mass to act on)
            if f == "thumb":
                a[f"{f}_middle"] = (f"{f}_cmc_abd_link", np.array([l1, 0.0, 0.0]))
                a[f"{f}_tip"] = (f"{f}_ip_link", np.array([l3, 0.0, 0.0]))
            else:
                # the markers sit on the back of the finger, SKIN above the bone axis
                a[f"{f}_middle"] = (f"{f}_mcp_flex_link", np.array([l1, 0.0, SKIN]))
                a[f"{f}_tip"] = (f"{f}_dip_link", np.array([l3, 0.0, SKIN]))
        return a

    def _after_reset(self) -> None:
        sim = self.sim
        # no motors, the springs are the controller; each joint has a little dry friction (a
        # zero-velocity motor of bounded force), which damps the modes the two markers per
        # finger leave free (abduction, the distal joints) stably, unlike explicit damping
        for jid in self._mov_ids:
            sim.setJointMotorControl2(
                self.body,
                jid,
                sim.VELOCITY_CONTROL,
                targetVelocity=0.0,
                force=self.config.joint_friction,
            )
        self._marker_targets = None
        # Critical damping is computed for the mass of the link a spring pulls (a third of the
        # palm for each palm marker). The forces are explicit, so c dt / m_eff must stay below
        # 1, where m_eff at a phalanx end is about a third of its mass: with the defaults
        # (100 N/m, 15 g phalanges, 960 Hz) it is about 0.5.
        self._link_mass = {
            name: sim.getDynamicsInfo(self.body, lid)[0] / (len(HAND_MARKERS) if lid < 0 else 1)
            for name, lid in self._link_ids.items()
        }

    def set_joint_targets(self, q: np.ndarray) -> np.ndarray:
        """Joint angles -> marker targets by forward kinematics at the current wrist pose."""
        q = np.asarray(q, float)
        if q.shape != (self.kinematics.n,):
            raise ValueError(
                f"marker-hand: joint targets must have shape ({self.kinematics.n},), got {q.shape}"
            )
        if not np.all(np.isfinite(q)):
            raise ValueError("marker-hand: joint targets must be finite (got NaN or inf)")
        clipped = self.kinematics.clip(q)
        self._commands += 1
        self._clipped += int(np.any(np.abs(clipped - q) > 1e-12))
        self._targets = clipped
        if self._link_mass is not None:  # reset() has built the springs
            pos, rot = self.base_pose()
            frames = self.kinematics.link_transforms(clipped)
            world = []
            for link, point in self._attach.values():
                t = frames[link]
                world.append(rot @ (t[:3, :3] @ point + t[:3, 3]) + pos)
            self._marker_targets = np.array(world)
            self._marker_vel = np.zeros_like(self._marker_targets)
        return clipped.copy()

    def set_markers(self, positions: np.ndarray) -> None:
        """Desired world positions (M, 3) of ``marker_names``; NaN rows release that spring."""
        p = np.asarray(positions, float)
        if p.shape != (len(self._attach), 3):
            raise ValueError(
                f"marker-hand: marker targets must have shape ({len(self._attach)}, 3), "
                f"got {p.shape}"
            )
        if np.all(np.isnan(p)) or np.any(np.isinf(p)):
            raise ValueError("marker-hand: marker targets must be finite (NaN marks a missing one)")
        # the desired marker velocities, from successive targets (a moving capture stream): the
        # dampers act on the velocity error, so the springs track without a steady lag
        prev, prev_t = self._marker_targets, self._marker_time
        vel = np.zeros_like(p)
        if prev is not None and prev_t is not None and self._t > prev_t:
            vel = np.nan_to_num((p - prev) / (self._t - prev_t))
        self._marker_vel = vel
        self._marker_time = self._t
        self._marker_targets = p.copy()

    def frame_targets(self, frame: dict[str, Any]) -> np.ndarray:
        """Marker targets (M, 3) from a frame in the markers' own coordinates (as ``config.frame``)
        placed like the build frame: the palm origin of the build frame goes to ``position``."""
        g = self.geometry
        out = np.full((len(self._attach), 3), np.nan)
        for i, name in enumerate(self._attach):
            if name in frame and np.all(np.isfinite(frame[name])):
                out[i] = (
                    np.asarray(frame[name], float) - g.palm_origin + np.array(self.config.position)
                )
        return out

    def apply(self, command: RobotCommand) -> None:
        """Marker targets as flattened ``joint_targets`` (3 M,), or joint angles (21,)."""
        if command.wrist is not None or command.gripper is not None:
            raise ValueError("marker-hand is driven by markers; send marker positions")
        jt = command.joint_targets
        if jt is None:
            return
        jt = np.asarray(jt, float)
        if jt.shape == (3 * len(self._attach),):
            self.set_markers(jt.reshape(-1, 3))
        else:
            self.set_joint_targets(jt)

    def marker_positions(self) -> np.ndarray:
        """Where the hand's marker points are now (M, 3), world frame."""
        out = []
        for link, point in self._attach.values():
            pos, rot = self.link_pose(link)
            out.append(rot @ point + pos)
        return np.array(out)

    def _before_substep(self, dt: float) -> None:
        targets, link_mass = self._marker_targets, self._link_mass
        if targets is None or link_mass is None:
            return
        sim = self.sim
        states = {
            lid: sim.getLinkState(
                self.body, lid, computeLinkVelocity=True, computeForwardKinematics=True
            )
            for lid in {
                self._link_ids[link]
                for link, _ in self._attach.values()
                if self._link_ids[link] >= 0
            }
        }
        base_pos, base_rot = self.base_pose()
        base_v, base_w = (np.array(v) for v in sim.getBaseVelocity(self.body))
        com_pos = np.array(sim.getBasePositionAndOrientation(self.body)[0])
        target_vel = self._marker_vel
        if target_vel is None or target_vel.shape != targets.shape:
            target_vel = np.zeros_like(targets)
        for (link, point), target, vd in zip(
            self._attach.values(), targets, target_vel, strict=True
        ):
            if not np.all(np.isfinite(target)):
                continue
            lid = self._link_ids[link]
            k = self.config.palm_stiffness if lid < 0 else self.config.stiffness
            if lid < 0:
                x = base_rot @ point + base_pos
                v = base_v + np.cross(base_w, x - com_pos)
                mass = link_mass[link]
            else:
                st = states[lid]
                x = quat_to_matrix(np.array(st[5])) @ point + np.array(st[4])
                v = np.array(st[6]) + np.cross(np.array(st[7]), x - np.array(st[0]))
                mass = link_mass[link]
            # critically damped: c = 2 zeta sqrt(k m) for the mass the spring acts on
            c = 2.0 * self.config.damping_ratio * math.sqrt(k * max(mass, 1e-3))
            force = k * (target - x) + c * (vd - v)
            sim.applyExternalForce(self.body, lid, force.tolist(), x.tolist(), sim.WORLD_FRAME)

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        targets = self._marker_targets
        if targets is not None and self._sim is not None:
            ok = np.all(np.isfinite(targets), axis=1)
            err = np.linalg.norm(self.marker_positions()[ok] - targets[ok], axis=1)
            out["marker_rms_error_m"] = float(np.sqrt(np.mean(err**2))) if err.size else 0.0
        return out
