"""``dlr-hit-hand``: the four-finger, 13-DOF DLR/HIT-style hand of seed 000, in PyBullet.

Kinematics (generated here from published facts, no vendor files): a thumb and three fingers of
identical modular design, each with a base abduction joint (+-15 deg) and a proximal flexion joint
(0-85 deg) whose axes meet at the knuckle, a middle joint (0-65 deg) and a distal joint coupled
1:1 to the middle one (a servo on the follower, as PyBullet has no mimic joints), plus one joint
that swings the thumb from the palm plane into opposition (0-90 deg): 4 x 3 + 1 = 13 DOF.
Phalanges 55, 25 and 25 mm, scaled by ``phalanx_scale`` (default 1.5: seed 000's hand is about
1.5 times a human hand); the palm is scaled with them.

Hand frame (the root link ``palm``, placed by the wrist constraint): origin at the wrist, x towards
the fingers, y towards the thumb, z out of the back of the hand; fingers flex towards -z.

Retargeting (:class:`FingertipIK`) is seed 000's inverse kinematics: each finger's joint angles are
chosen to bring its endpoint to a target given relative to its knuckle. With the axes meeting at
the knuckle and the distal joint coupled, this has a closed form (a quadratic in cos of the middle
angle), so a whole hand solves in about 0.1 ms (the thumb's redundant opposition angle is a small
vectorised search); limits are respected by clamping.
"""

from __future__ import annotations

import math
import typing
from functools import cached_property
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.geometry import axis_angle_matrix, quat_from_rpy, quat_to_matrix
from sparsectl.plugins.robots.bullet.grip import FingerGrip, GripLimit
from sparsectl.plugins.robots.bullet.proximity import ApproachLimit, SolidClearance
from sparsectl.plugins.robots.bullet.robot import BulletRobot, BulletRobotConfig, finite_pose
from sparsectl.plugins.robots.bullet.urdf import Coupling, Joint, Link, Model, Shape
from sparsectl.types import Pose, RobotCommand

__all__ = ["DlrHitHand", "FingertipIK", "hand_model", "FINGERS"]

FINGERS = ("thumb", "index", "middle", "ring")
DEG = math.pi / 180

# Published DLR/HIT facts (issue 5 / seed 000): phalanges in metres at scale 1, ranges in rad.
PHALANGES = (0.055, 0.025, 0.025)
ABD_RANGE = (-15 * DEG, 15 * DEG)
PROX_RANGE = (0.0, 85 * DEG)
MID_RANGE = (0.0, 65 * DEG)
OPP_RANGE = (0.0, 90 * DEG)
# Thumb mount: the thumb lies in the palm plane pointing 65 deg outwards at opposition 0 and
# swings about the hand's x axis under the palm at 90 deg.
THUMB_YAW = 65 * DEG
# Every link's principal inertias are at least this (kg m^2): the reflected inertia of the
# geared motors (an armature; the DLR hands drive every joint through a 100:1 Harmonic Drive,
# so even a 1e-7 kg m^2 rotor reflects about 1e-3 kg m^2). Below it PyBullet does not hold the
# joint limits: with the motors off the phalanges (5e-6 to 5e-5 kg m^2) and the shapeless
# knuckle frames (1e-6) passed their limits by up to 0.3 rad, the opposition joint spun freely,
# and a finger with a weak motor chattered on a contact with 50-270 N impulses; at 1e-5 the
# limits still gave 0.1-0.25 rad, at 1e-4 none (docs/robots.md).
ARMATURE = 1e-4


def _geometry(scale: float) -> dict[str, Any]:
    """Dimensions (m) of the hand at a scale of the published phalanx lengths."""
    l1, l2, l3 = (scale * v for v in PHALANGES)
    palm_len, palm_w, palm_t = 0.085 * scale, 0.075 * scale, 0.025 * scale
    radius = 0.0075 * scale
    knuckles = {
        "index": (palm_len, palm_w / 3, 0.0),
        "middle": (palm_len + 0.004 * scale, 0.0, 0.0),
        "ring": (palm_len, -palm_w / 3, 0.0),
    }
    thumb_mount = (0.30 * palm_len, palm_w / 2 + radius, -0.25 * palm_t)
    return {
        "l": (l1, l2, l3),
        "palm": (palm_len, palm_w, palm_t),
        "radius": radius,
        "knuckles": knuckles,
        "thumb_mount": thumb_mount,
    }


def hand_model(scale: float = 1.5, name: str = "dlr_hit_hand") -> Model:
    """The hand's :class:`Model` (links, joints, the four 1:1 distal couplings).

    Masses: palm 1.2 kg at scale 1.5 (the DLR/HIT hands carry their motors in the palm and
    fingers; about 2 kg in all), phalanges 80/40/30 g, all scaled by mass ~ scale^3; every
    inertia at least :data:`ARMATURE`.
    """
    g = _geometry(scale)
    l1, l2, l3 = g["l"]
    r = g["radius"]
    pl, pw, pt = g["palm"]
    mscale = (scale / 1.5) ** 3
    links = [
        Link(
            "palm",
            1.2 * mscale,
            [Shape("box", (pl, pw, pt), xyz=(pl / 2, 0, 0), rgba=(0.3, 0.3, 0.35, 1))],
            com=(0.0, 0.0, 0.0),
        ),
    ]
    joints: list[Joint] = []
    couplings = []
    along_x = (0.0, math.pi / 2, 0.0)  # rotates a shape's z axis onto the link's x axis

    def phalanx(
        prefix: str, length: float, mass: float, colour: tuple[float, float, float, float]
    ) -> Link:
        return Link(
            prefix,
            mass * mscale,
            [
                Shape(
                    "capsule",
                    (r, max(length - 2 * r, 1e-3)),
                    xyz=(length / 2, 0, 0),
                    rpy=along_x,
                    rgba=colour,
                )
            ],
        )

    for finger in FINGERS:
        colour = (0.85, 0.85, 0.8, 1.0) if finger != "thumb" else (0.8, 0.75, 0.6, 1.0)
        parent = "palm"
        if finger == "thumb":
            links.append(Link("thumb_base", 0.05 * mscale, [], com=(0, 0, 0)))
            joints.append(
                Joint(
                    "thumb_opp",
                    "revolute",
                    "palm",
                    "thumb_base",
                    xyz=g["thumb_mount"],
                    axis=(-1, 0, 0),
                    lower=OPP_RANGE[0],
                    upper=OPP_RANGE[1],
                    effort=2.5,
                    velocity=3.0,
                    damping=0.05,
                )
            )
            parent = "thumb_base"
            knuckle_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
            knuckle_rpy = (-math.pi / 2, 0.0, THUMB_YAW)
        else:
            knuckle_xyz = g["knuckles"][finger]
            knuckle_rpy = (0.0, 0.0, 0.0)
        links += [
            Link(f"{finger}_knuckle", 0.02 * mscale, [], com=(0, 0, 0)),
            phalanx(f"{finger}_proximal", l1, 0.08, colour),
            phalanx(f"{finger}_middle", l2, 0.04, colour),
            phalanx(f"{finger}_distal", l3, 0.03, colour),
            Link(f"{finger}_tip", 0.002 * mscale, [], com=(0, 0, 0)),
        ]
        joints += [
            Joint(
                f"{finger}_abd",
                "revolute",
                parent,
                f"{finger}_knuckle",
                xyz=knuckle_xyz,
                rpy=knuckle_rpy,
                axis=(0, 0, 1),
                lower=ABD_RANGE[0],
                upper=ABD_RANGE[1],
                effort=1.0,
                velocity=3.0,
                damping=0.02,
            ),
            Joint(
                f"{finger}_prox",
                "revolute",
                f"{finger}_knuckle",
                f"{finger}_proximal",
                axis=(0, 1, 0),
                lower=PROX_RANGE[0],
                upper=PROX_RANGE[1],
                effort=2.5,
                velocity=3.0,
                damping=0.02,
            ),
            Joint(
                f"{finger}_mid",
                "revolute",
                f"{finger}_proximal",
                f"{finger}_middle",
                xyz=(l1, 0, 0),
                axis=(0, 1, 0),
                lower=MID_RANGE[0],
                upper=MID_RANGE[1],
                effort=1.2,
                velocity=3.0,
                damping=0.02,
            ),
            Joint(
                f"{finger}_dist",
                "revolute",
                f"{finger}_middle",
                f"{finger}_distal",
                xyz=(l2, 0, 0),
                axis=(0, 1, 0),
                lower=MID_RANGE[0],
                upper=MID_RANGE[1],
                effort=1.2,
                velocity=3.0,
                damping=0.02,
                actuated=False,
            ),
            Joint(
                f"{finger}_tip_fixed", "fixed", f"{finger}_distal", f"{finger}_tip", xyz=(l3, 0, 0)
            ),
        ]
        couplings.append(Coupling(f"{finger}_mid", f"{finger}_dist", 1.0))
    return Model(name, "palm", links, joints, couplings, min_inertia=ARMATURE)


class FingertipIK:
    """Closed-form fingertip inverse kinematics of the hand (seed 000's retargeting).

    Parameters
    ----------
    scale : the hand's ``phalanx_scale``.

    Notes
    -----
    Each finger is an abduction rotation about the knuckle's z axis followed by a planar chain
    l1, l2, l3 with angles theta1, theta1 + theta2, theta1 + 2 theta2 (the distal joint equals the
    middle one). The distance d from knuckle to tip depends only on theta2:
    ``d^2 = l1^2 + l2^2 + l3^2 + 2 l2 (l1 + l3) c + 2 l1 l3 (2 c^2 - 1)`` with c = cos(theta2),
    a quadratic in c. Then theta1 is the angle between the target direction and the bent chain,
    and the abduction is the target's azimuth. For the thumb, the opposition angle is chosen so
    that the target lies in the thumb's flexion plane (no abduction needed); when that angle is
    beyond its range it is clamped and the abduction takes the rest. Unreachable targets give the
    closest pose the clamping allows; the residual is returned.
    """

    def __init__(self, scale: float = 1.5) -> None:
        g = _geometry(scale)
        self.l1, self.l2, self.l3 = g["l"]
        self.knuckles = np.array([g["thumb_mount"]] + [g["knuckles"][f] for f in FINGERS[1:]])
        self._thumb_fixed = quat_to_matrix(quat_from_rpy((-math.pi / 2, 0.0, THUMB_YAW)))
        self.limits = hand_limits()
        self._c_min = math.cos(MID_RANGE[1])
        self._grid = np.linspace(OPP_RANGE[0], OPP_RANGE[1], 19)

    def knuckle_rotations(self, opp: float) -> np.ndarray:
        """(4, 3, 3) knuckle frames in the hand frame at thumb opposition ``opp``."""
        rots = np.repeat(np.eye(3)[None], 4, axis=0)
        rots[0] = axis_angle_matrix(np.array([-1.0, 0.0, 0.0]), opp) @ self._thumb_fixed
        return rots

    def forward(self, q: np.ndarray) -> np.ndarray:
        """(4, 3) fingertip positions in the hand frame at the 13 actuated angles ``q``."""
        q = np.asarray(q, float)
        if q.shape != (13,):
            raise ValueError(f"hand joint angles must have shape (13,), got {q.shape}")
        rots = self.knuckle_rotations(q[0])
        local = self._local_tips(q[1:].reshape(4, 3))
        return self.knuckles + np.einsum("kij,kj->ki", rots, local)

    def _planar(self, local: np.ndarray, soft: float = 0.0) -> np.ndarray:
        """Abduction, theta1, theta2 (k, 3) for tips ``local`` (k, 3) in knuckle frames.

        The abduction is the tip's azimuth atan(y / x) (a tip curled back behind the knuckle
        has a negative reach x, so its plane is the opposite azimuth). Where the tip passes
        under the knuckle (x = 0) that flips sign although the abduction hardly moves the tip
        there; ``soft`` > 0 (m) takes atan(x y / (x^2 + soft^2)) instead, which is continuous
        and differs from the exact azimuth only for reaches of about ``soft`` or less.
        """
        x, y = local[:, 0], local[:, 1]
        if soft > 0.0:
            azim = np.arctan(x * y / (x * x + soft * soft))
        else:
            azim = np.arctan2(y, x)
            azim = np.where(azim > math.pi / 2, azim - math.pi, azim)
            azim = np.where(azim < -math.pi / 2, azim + math.pi, azim)
        abd = np.clip(azim, ABD_RANGE[0], ABD_RANGE[1])
        # planar target in the abducted finger plane: reach along x', depth towards -z
        reach = local[:, 0] * np.cos(abd) + local[:, 1] * np.sin(abd)
        depth = -local[:, 2]
        l1, l2, l3 = self.l1, self.l2, self.l3
        a = 4 * l1 * l3
        b = 2 * l2 * (l1 + l3)
        c0 = l1 * l1 + l2 * l2 + l3 * l3 - 2 * l1 * l3 - (reach * reach + depth * depth)
        disc = np.maximum(b * b - 4 * a * c0, 0.0)
        cos2 = np.clip((np.sqrt(disc) - b) / (2 * a), self._c_min, 1.0)
        t2 = np.arccos(cos2)
        vx = l1 + l2 * cos2 + l3 * (2 * cos2 * cos2 - 1)
        sin2 = np.sqrt(1 - cos2 * cos2)
        vz = l2 * sin2 + 2 * l3 * sin2 * cos2
        t1 = np.arctan2(depth, reach) - np.arctan2(vz, vx)
        t1 = (t1 + math.pi) % (2 * math.pi) - math.pi  # wrap: the difference can pass +-pi
        t1 = np.clip(t1, PROX_RANGE[0], PROX_RANGE[1])
        return np.stack([abd, t1, t2], axis=1)

    def _local_tips(self, angles: np.ndarray) -> np.ndarray:
        """Tips (k, 3) in knuckle frames of finger angles (k, 3) (abd, theta1, theta2)."""
        abd, t1, t2 = angles[:, 0], angles[:, 1], angles[:, 2]
        l1, l2, l3 = self.l1, self.l2, self.l3
        reach = l1 * np.cos(t1) + l2 * np.cos(t1 + t2) + l3 * np.cos(t1 + 2 * t2)
        depth = l1 * np.sin(t1) + l2 * np.sin(t1 + t2) + l3 * np.sin(t1 + 2 * t2)
        return np.stack([reach * np.cos(abd), reach * np.sin(abd), -depth], axis=1)

    def solve(
        self, targets: np.ndarray, q0: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles (13,) that put the fingertips at ``targets`` (4, 3) in the hand frame.

        Returns ``(q, err)`` with ``err`` (4,) the remaining distance of each tip (m).
        Rows are thumb, index, middle, ring. ``q0`` (a warm start) only breaks ties of the
        thumb's redundant opposition angle. Raises ValueError on a non-finite target.

        The thumb has 4 joints for 3 coordinates: candidates for the opposition angle are the
        one that puts the target in the thumb's flexion plane, the warm start, and a 5-degree
        grid; each is solved in closed form (all in one vectorised pass) and the best kept,
        then refined twice on a finer grid around it, each followed by a parabola step.
        """
        p = np.asarray(targets, float)
        if p.shape != (4, 3):
            raise ValueError(f"fingertip targets must have shape (4, 3), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("fingertip targets must be finite")
        rel = p - self.knuckles
        ty, tz = rel[0, 1], rel[0, 2]
        # the flexion axis y_t(opp) = (0, -sin opp, -cos opp) is normal to the target here
        plane = min(max(math.atan2(-tz, ty), OPP_RANGE[0]), OPP_RANGE[1])
        extra = [plane] if q0 is None else [plane, float(np.clip(q0[0], *OPP_RANGE))]
        opps = np.concatenate([self._grid, extra])
        thumb_local = self._thumb_local(opps, rel[0])
        rows = np.vstack([thumb_local, rel[1:]])
        angles = self._planar(rows)
        tips = self._local_tips(angles)
        k = len(opps)
        err_t = np.linalg.norm(tips[:k] - thumb_local, axis=1)
        best = int(np.argmin(err_t + 1e-9 * np.abs(opps - extra[-1])))
        best_opp, best_angles, best_err = float(opps[best]), angles[best], float(err_t[best])
        step = float(self._grid[1] - self._grid[0])
        # two zoom levels: a 9-point grid across the best point's neighbourhood, each time
        # followed by a parabola through the best three (error is smooth in the angle)
        for _ in range(2):
            if best_err <= 1e-9:
                break
            local = np.clip(best_opp + np.linspace(-step, step, 9), *OPP_RANGE)
            cl = self._thumb_local(local, rel[0])
            ca = self._planar(cl)
            ce = np.linalg.norm(self._local_tips(ca) - cl, axis=1)
            i = int(np.argmin(ce))
            if ce[i] < best_err:
                best_opp, best_angles, best_err = float(local[i]), ca[i], float(ce[i])
            step = step / 4
            if 0 < i < 8:
                e0, e1, e2 = ce[i - 1], ce[i], ce[i + 1]
                denom = e0 - 2 * e1 + e2
                if denom > 0:
                    cand = np.clip(
                        [local[i] + 0.5 * (local[1] - local[0]) * (e0 - e2) / denom], *OPP_RANGE
                    )
                    pl = self._thumb_local(cand, rel[0])
                    pa = self._planar(pl)
                    pe = float(np.linalg.norm(self._local_tips(pa)[0] - pl[0]))
                    if pe < best_err:
                        best_opp, best_angles, best_err = float(cand[0]), pa[0], pe
        q = np.empty(13)
        q[0] = best_opp
        q[1:4] = best_angles
        q[4:] = angles[k:].reshape(-1)
        err = np.empty(4)
        err[0] = best_err
        err[1:] = np.linalg.norm(tips[k:] - rel[1:], axis=1)
        return q, err

    def _thumb_local(self, opps: np.ndarray, rel: np.ndarray) -> np.ndarray:
        """The thumb target ``rel`` (3,) in the thumb knuckle frame at each opposition (k,)."""
        c, s = np.cos(opps), np.sin(opps)
        # Rx(-opp)^T rel = Rx(opp) rel, then the fixed mount rotation transposed
        v = np.stack(
            [np.full_like(opps, rel[0]), c * rel[1] - s * rel[2], s * rel[1] + c * rel[2]], 1
        )
        return v @ self._thumb_fixed

    def retarget(
        self,
        tips: np.ndarray,
        knuckles: np.ndarray | None = None,
        factor: float = 1.5,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Seed 000's retargeting: human fingertips (4, 3), thumb..ring, in a hand frame.

        With human ``knuckles`` (4, 3), each robot fingertip target is its knuckle plus ``factor``
        times the human tip relative to the human knuckle; without, the tips relative to the
        wrist are scaled. Returns ``(q, err)`` as :meth:`solve`.
        """
        tips = np.asarray(tips, float)
        if knuckles is None:
            return self.solve(factor * tips)
        return self.solve(self.knuckles + factor * (tips - np.asarray(knuckles, float)))


def hand_limits() -> np.ndarray:
    """(13, 2) limits in command order: thumb_opp, then abd/prox/mid of thumb..ring."""
    rows = [OPP_RANGE] + [ABD_RANGE, PROX_RANGE, MID_RANGE] * 4
    return np.array(rows, float)


_POSTURE_FINGERS = ("index", "middle", "ring")

_POSTURES: dict[str, dict[str, float]] = {
    # every joint of the hand at 0: fingers straight, thumb beside the palm
    "open": {
        "thumb_opp": 0.0,
        "thumb_abd": 0.0,
        "thumb_prox": 0.0,
        "thumb_mid": 0.0,
        **{f"{f}_{j}": 0.0 for f in _POSTURE_FINGERS for j in ("abd", "prox", "mid")},
    },
    # the fingers wrap and the opposed thumb closes over them (a 38 mm cylinder's grip)
    "power": {
        "thumb_opp": 1.2,
        "thumb_abd": 0.0,
        "thumb_prox": 0.7,
        "thumb_mid": 0.6,
        **{f"{f}_abd": 0.0 for f in _POSTURE_FINGERS},
        **{f"{f}_prox": 1.1 for f in _POSTURE_FINGERS},
        **{f"{f}_mid": 0.9 for f in _POSTURE_FINGERS},
    },
    # thumb tip meets index tip; middle and ring stay out of the way
    "precision": {
        "thumb_opp": 1.4,
        "thumb_abd": 0.0,
        "thumb_prox": 0.5,
        "thumb_mid": 0.4,
        "index_abd": 0.0,
        "index_prox": 0.8,
        "index_mid": 0.6,
        "middle_prox": 0.0,
        "middle_mid": 0.0,
        "ring_prox": 0.0,
        "ring_mid": 0.0,
    },
}


class DlrHitHand(SolidClearance, BulletRobot["DlrHitHand.Config"]):
    """The 13-DOF DLR/HIT-style hand on a commanded wrist (see the module docstring).

    Commands: ``joint_targets`` (13,) in ``joint_names`` order; ``wrist`` a world pose of the
    hand frame (the palm follows through a fixed constraint of bounded force).
    """

    class Config(BulletRobotConfig):
        type: Literal["dlr-hit-hand"] = "dlr-hit-hand"
        phalanx_scale: float = Field(
            1.5,
            gt=0.5,
            le=3.0,
            description="Scale of the published 55/25/25 mm phalanges (1.5: seed 000's hand).",
        )
        wrist_position: tuple[float, float, float] = Field(
            (0.0, 0.0, 1.0), description="Initial wrist (hand frame origin) position (m, world)."
        )
        wrist_rpy: tuple[float, float, float] = Field(
            (0.0, 0.0, 0.0), description="Initial hand orientation, roll-pitch-yaw (rad)."
        )
        wrist_max_force: float = Field(
            800.0, gt=0, description="Force limit of the wrist constraint (N)."
        )
        retarget_factor: float = Field(
            1.5, gt=0, le=5, description="Human fingertip offsets are scaled by this in retarget()."
        )
        link_force_limit: float = Field(
            10.0,
            gt=0,
            le=200,
            description="Contact-force limit of every finger link (N): the DLR/HIT hand's "
            "rated fingertip force (10 N, docs/robots.md).",
        )
        palm_force_limit: float = Field(
            10.0,
            gt=0,
            le=200,
            description="Contact-force limit of the palm (N), pressed by the wrist and by the "
            "fingers' squeeze through the object: seed 004's protective 10 N (the hand's rating "
            "is its fingertips').",
        )
        approach: ApproachLimit = Field(
            default_factory=ApproachLimit,
            description="How fast the hand may approach a known surface, by its distance (the "
            "limit curve the planners apply to the wrist and the fingertips; docs/robots.md).",
        )
        grip: GripLimit = Field(
            # each link carries its own push and the reaction to the other side's: a finger
            # link up to 3 N + the thumb's, which presses 3 N per opposing finger up to 5 N
            # (docs/robots.md, the grip)
            default_factory=lambda: GripLimit(
                force=3.0, finger_force={"thumb": 4.0}, opposing={"thumb": 5.0}
            ),
            description="The fingers' flexion motors by what they touch: torque limits from "
            "the contact levers, speed from the distance (docs/robots.md, the grip).",
        )

    hand_link = "palm"
    fixed_base = False
    # the distal joints follow the middle ones through gear constraints: the middle motor
    # drives both within its one torque limit, as the hand's coupling linkage does
    coupled_by = "gear"
    grip_joints = ("thumb_opp", "thumb_abd") + tuple(
        f"{f}_{j}" for f in FINGERS for j in ("prox", "mid")
    )
    """The joints the grip limits: the flexion motors, which press the fingers onto what they
    hold, and the thumb's opposition and abduction, which swing it onto the object the fingers
    press against it. The fingers' abductions only spread them and keep their rating (limited
    too, a finger pushed sideways gave way: more force on its neighbours, docs/robots.md)."""
    _grip: FingerGrip | None = None
    finger_groups = {f: (f"{f}_",) for f in FINGERS}
    POSTURES: typing.ClassVar[dict[str, dict[str, float]]] = _POSTURES

    @property
    def postures(self) -> dict[str, dict[str, float]]:
        """Named postures: open (all joints 0), power (a 38 mm cylinder's wrap) and precision
        (thumb tip to index tip), each {joint name: target (rad)}."""
        return {name: dict(joints) for name, joints in self.POSTURES.items()}

    def build_model(self) -> Model:
        return hand_model(self.config.phalanx_scale)

    def _base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.config.wrist_position), quat_from_rpy(self.config.wrist_rpy)

    @cached_property
    def ik(self) -> FingertipIK:
        """The closed-form fingertip IK of this hand's geometry."""
        return FingertipIK(self.config.phalanx_scale)

    def contact_limit(self) -> float:
        """The palm's limit (``palm_force_limit``): the links without one of their own."""
        return float(self.config.palm_force_limit)

    def link_contact_limits(self) -> dict[str, float]:
        """Every finger link at ``link_force_limit``; the palm is held to
        :meth:`contact_limit`."""
        limit = self.config.link_force_limit
        return {
            link.name: limit
            for link in self.model.links
            if any(link.name.startswith(f"{f}_") for f in FINGERS)
        }

    def _after_reset(self) -> None:
        self._track_clearance()  # the palm and every phalanx
        pos, orn = self._base_pose()
        self._wrist = self.sim.createConstraint(
            self.body,
            -1,
            -1,
            -1,
            self.sim.JOINT_FIXED,
            [0, 0, 0],
            [0, 0, 0],
            pos.tolist(),
            childFrameOrientation=orn.tolist(),
        )
        self.sim.changeConstraint(self._wrist, maxForce=self.config.wrist_max_force)
        self._wrist_target = Pose(pos, orn)
        self._grip = FingerGrip.attach(self, self.config.grip, self.grip_joints)

    def _after_substep(self, dt: float) -> None:
        if self._grip is not None:
            self._grip.follow(self)

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        if self._grip is not None:
            out.update(self._grip.metrics(list(self.joint_names)))
        return out

    def set_wrist_pose(self, pose: Pose) -> None:
        """Move the wrist constraint's target to a world pose of the hand frame."""
        finite_pose(pose, "wrist pose")
        self._wrist_target = pose
        self.sim.changeConstraint(
            self._wrist,
            jointChildPivot=pose.position.tolist(),
            jointChildFrameOrientation=pose.orientation.tolist(),
            maxForce=self.config.wrist_max_force,
        )

    @property
    def wrist_target(self) -> Pose:
        return self._wrist_target

    def _on_apply(self, command: RobotCommand) -> None:
        if command.gripper is not None:
            raise ValueError("dlr-hit-hand has no gripper command; send joint_targets")
        if command.wrist is not None:
            self.set_wrist_pose(command.wrist)

    def fingertips(self, q: np.ndarray | None = None) -> np.ndarray:
        """(4, 3) fingertip positions in the hand frame (current q by default)."""
        return self.ik.forward(self.joint_positions() if q is None else q)

    def retarget(self, tips: np.ndarray, knuckles: np.ndarray | None = None) -> np.ndarray:
        """Joint targets for human fingertips (see :meth:`FingertipIK.retarget`), not applied."""
        q, _ = self.ik.retarget(tips, knuckles, self.config.retarget_factor)
        return q
