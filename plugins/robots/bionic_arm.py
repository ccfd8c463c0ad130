"""``bionic-arm``: the 5-DOF bionic arm of seed 003 with its 5-finger hand, in PyBullet.

Arm (seed 003, Sec. II and Table 1): shoulder abduction-adduction, shoulder flexion-extension,
elbow flexion-extension, wrist pronation-supination and wrist flexion-extension; links of
26.5 cm (upper arm), 33.5 cm (forearm) and 15.0 cm (wrist to the palm centre, which the seed
takes as the end effector). Ranges and rated torques from Table 1, matched by the table's row
labels: shoulder flexion-extension +-90 deg / 44.4 N m, shoulder abduction-adduction +-150 deg /
2.46 N m, elbow +-90 deg / 8.27 N m, wrist pronation-supination +-150 deg / 2.46 N m, wrist
flexion-extension +-120 deg / 2.46 N m.

Hand (Sec. II, Fig. 2): five fingers about human size; each finger has an active lower joint and
a passive upper joint driven through a linkage (here ``q_upper = PASSIVE_RATIO * q_lower``); the
thumb has an extra roll DOF that turns it into opposition. Ranges: thumb 0-56 deg, fingers
0-66 deg (Table 1); 0.13 N m per finger. The linkage is a gear constraint (one motor drives both
phalanges within its 0.13 N m), and the DLR/HIT hand's grip (:mod:`.bullet.grip`) limits each
finger motor by what it touches, so that every phalanx stays within the force Table 1's torque
presses with at its far end (:meth:`BionicArm.link_contact_limits`; docs/robots.md).

Frames: at q = 0 the arm hangs straight down (-z) from the shoulder, the palm faces +x and
every flexion joint (shoulder, elbow, wrist, fingers) turns about -y, so positive angles move
forward (+x). Exposes joint limits, torque limits, forward kinematics and Jacobians of any link or
contact point in the base (shoulder) frame for force optimisation (issue 9): see
:meth:`BionicArm.hand_jacobian` and :meth:`BionicArm.end_effector`.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugins.robots.bullet.grip import FingerGrip, GripLimit
from sparsectl.plugins.robots.bullet.proximity import ApproachLimit, SolidClearance
from sparsectl.plugins.robots.bullet.robot import BulletRobot, BulletRobotConfig
from sparsectl.plugins.robots.bullet.urdf import Coupling, Joint, Link, Model, Shape

__all__ = [
    "BionicArm",
    "BionicGripLimit",
    "ResetOverlapWarning",
    "bionic_model",
    "ARM_JOINTS",
    "HAND_JOINTS",
    "FINGERS",
]

DEG = math.pi / 180
L_UPPER, L_FORE, L_HAND = 0.265, 0.335, 0.150
ARM_JOINTS = ("shoulder_abd", "shoulder_flex", "elbow", "wrist_pron", "wrist_flex")
# (range in rad, rated torque in N m) per arm joint, from seed 003's Table 1 by label
ARM_SPEC = {
    "shoulder_abd": ((-150 * DEG, 150 * DEG), 2.46),
    "shoulder_flex": ((-90 * DEG, 90 * DEG), 44.4),
    "elbow": ((-90 * DEG, 90 * DEG), 8.27),
    "wrist_pron": ((-150 * DEG, 150 * DEG), 2.46),
    "wrist_flex": ((-120 * DEG, 120 * DEG), 2.46),
}
FINGERS = ("thumb", "index", "middle", "ring", "little")
HAND_JOINTS = ("thumb_roll", "thumb_flex", "index_flex", "middle_flex", "ring_flex", "little_flex")
FINGER_TORQUE = 0.13
THUMB_RANGE = (0.0, 56 * DEG)
FINGER_RANGE = (0.0, 66 * DEG)
THUMB_ROLL_RANGE = (0.0, 90 * DEG)  # not in the paper: a quarter turn into opposition
PASSIVE_RATIO = 1.0  # linkage: the passive upper joint turns as much as the active lower one
# Phalanx lengths (m): lower (active) and upper (passive) segment, about a human hand.
PHALANX = {
    "thumb": (0.045, 0.040),
    "index": (0.045, 0.045),
    "middle": (0.050, 0.048),
    "ring": (0.045, 0.045),
    "little": (0.038, 0.036),
}
FINGER_Y = {"index": 0.03, "middle": 0.01, "ring": -0.01, "little": -0.03}
PALM = (0.025, 0.08, 0.09)  # thickness (x), width (y), length (z) of the palm (m)
FLEX_AXIS = (0.0, -1.0, 0.0)


def bionic_model(name: str = "bionic_arm") -> Model:
    """Arm + hand :class:`Model`: 5 arm joints, 6 hand joints, 5 coupled passive joints."""
    grey, dark, skin = (0.7, 0.7, 0.72, 1.0), (0.3, 0.3, 0.35, 1.0), (0.9, 0.8, 0.7, 1.0)
    links = [
        Link(
            "base",
            3.0,
            [Shape("box", (0.1, 0.14, 0.1), xyz=(0, 0, 0.03), rgba=dark)],
            com=(0, 0, 0),
        ),
        Link("shoulder_link", 0.2, [Shape("sphere", (0.04,), rgba=grey)]),
        Link(
            "upper_arm",
            0.35,
            [Shape("capsule", (0.03, L_UPPER - 0.08), xyz=(0, 0, -L_UPPER / 2), rgba=grey)],
        ),
        Link(
            "forearm",
            0.25,
            [Shape("capsule", (0.025, L_FORE - 0.1), xyz=(0, 0, -L_FORE / 2), rgba=grey)],
        ),
        Link("wrist_link", 0.05, [Shape("sphere", (0.02,), rgba=dark)]),
        Link(
            "palm",
            0.3,
            [
                Shape("box", PALM, xyz=(0, 0, -L_HAND), rgba=skin),
                Shape(
                    "cylinder",
                    (0.02, L_HAND - PALM[2] / 2 - 0.02),
                    xyz=(0, 0, -(L_HAND - PALM[2] / 2) / 2 - 0.01),
                    rgba=dark,
                ),
            ],
            com=(0, 0, -0.12),
        ),
        Link("palm_center", 0.001, [], com=(0, 0, 0)),
    ]
    joints = [
        Joint("shoulder_abd", "revolute", "base", "shoulder_link", axis=(1, 0, 0)),
        Joint("shoulder_flex", "revolute", "shoulder_link", "upper_arm", axis=FLEX_AXIS),
        Joint("elbow", "revolute", "upper_arm", "forearm", xyz=(0, 0, -L_UPPER), axis=FLEX_AXIS),
        Joint(
            "wrist_pron", "revolute", "forearm", "wrist_link", xyz=(0, 0, -L_FORE), axis=(0, 0, 1)
        ),
        Joint("wrist_flex", "revolute", "wrist_link", "palm", axis=FLEX_AXIS),
        Joint("palm_center_fixed", "fixed", "palm", "palm_center", xyz=(0, 0, -L_HAND)),
    ]
    for j in joints:
        if j.name in ARM_SPEC:
            (j.lower, j.upper), j.effort = ARM_SPEC[j.name]
            j.velocity, j.damping = 2.0, 0.2
    couplings = []
    palm_end = -(L_HAND + PALM[2] / 2)
    for finger in FINGERS:
        lo, up = PHALANX[finger]
        r = 0.008 if finger != "little" else 0.007
        if finger == "thumb":
            links.append(Link("thumb_base", 0.01, [], com=(0, 0, 0)))
            joints.append(
                Joint(
                    "thumb_roll",
                    "revolute",
                    "palm",
                    "thumb_base",
                    xyz=(PALM[0] / 2, PALM[1] / 2, -(L_HAND - 0.02)),
                    rpy=(30 * DEG, 0.0, 0.0),
                    axis=(0, 0, 1),
                    lower=THUMB_ROLL_RANGE[0],
                    upper=THUMB_ROLL_RANGE[1],
                    effort=FINGER_TORQUE,
                    velocity=3.0,
                    damping=0.002,
                )
            )
            parent, xyz, axis, rng = "thumb_base", (0.0, 0.0, 0.0), (-1.0, 0.0, 0.0), THUMB_RANGE
        else:
            parent, xyz, axis, rng = (
                "palm",
                (0.0, FINGER_Y[finger], palm_end),
                FLEX_AXIS,
                FINGER_RANGE,
            )
        links += [
            Link(
                f"{finger}_lower",
                0.015,
                [Shape("capsule", (r, lo - 2 * r), xyz=(0, 0, -lo / 2), rgba=skin)],
            ),
            Link(
                f"{finger}_upper",
                0.012,
                [Shape("capsule", (r, up - 2 * r), xyz=(0, 0, -up / 2), rgba=skin)],
            ),
            Link(f"{finger}_tip", 0.001, [], com=(0, 0, 0)),
        ]
        joints += [
            Joint(
                f"{finger}_flex",
                "revolute",
                parent,
                f"{finger}_lower",
                xyz=xyz,
                axis=axis,
                lower=rng[0],
                upper=rng[1],
                effort=FINGER_TORQUE,
                velocity=3.0,
                damping=0.002,
            ),
            Joint(
                f"{finger}_upper_joint",
                "revolute",
                f"{finger}_lower",
                f"{finger}_upper",
                xyz=(0, 0, -lo),
                axis=axis,
                lower=rng[0] * PASSIVE_RATIO,
                upper=rng[1] * PASSIVE_RATIO,
                effort=FINGER_TORQUE,
                velocity=3.0,
                damping=0.002,
                actuated=False,
            ),
            Joint(
                f"{finger}_tip_fixed", "fixed", f"{finger}_upper", f"{finger}_tip", xyz=(0, 0, -up)
            ),
        ]
        couplings.append(Coupling(f"{finger}_flex", f"{finger}_upper_joint", PASSIVE_RATIO))
    model = Model(name, "base", links, joints, couplings, min_inertia=2e-5)
    order = {n: i for i, n in enumerate(ARM_JOINTS + HAND_JOINTS)}
    # command order: the arm's five joints, then thumb roll, thumb and the four fingers
    model.joints.sort(key=lambda j: order.get(j.name, len(order)))
    return model


class ResetOverlapWarning(UserWarning):
    """A scene body overlaps the robot at reset (:meth:`BionicArm.overlaps`)."""


class BionicGripLimit(GripLimit):
    """The grip of the bionic hand: :class:`GripLimit` with this hand's forces as defaults, so
    that a config naming some fields keeps the others (docs/robots.md, bionic-arm). Each link
    carries its own push and the reaction to the other side's, within its Table-1 limit (upper
    phalanges 1.33-1.76 N, lower 2.60-3.42 N, ``BionicArm.link_contact_limits``)."""

    force: float = Field(
        0.5,
        gt=0,
        le=100,
        description="The most a finger motor may press any near point with (N): its torque "
        "limit is this times its smallest lever there (never above Table 1's 0.13 N m).",
    )
    opposing: dict[str, float] = Field(
        default_factory=lambda: {"thumb": 0.8},
        description="Fingers that oppose the others (the thumb), each with its most force "
        "(N): it presses a body with its `force` times the number of other fingers near it.",
    )
    floor: float = Field(
        0.01,
        ge=0,
        le=1,
        description="The least torque limit (N m): about a finger's own weight at its "
        "knuckle (0.01 N m), so that a contact next to the joint is not pressed harder.",
    )


class BionicArm(SolidClearance, BulletRobot["BionicArm.Config"]):
    """Seed 003's bionic arm and hand (see the module docstring).

    Commands: ``joint_targets`` (11,) = 5 arm joints then thumb roll, thumb, index, middle, ring,
    little (active joints; the passive ones follow through the linkage); ``gripper`` a hand
    closure in [0, 1] mapped onto all active finger joints (0 open, 1 fully flexed).
    """

    class Config(BulletRobotConfig):
        type: Literal["bionic-arm"] = "bionic-arm"
        base_position: tuple[float, float, float] = Field(
            (-0.47, 0.0, 1.12),
            description="Shoulder position (m, world): beside the table edge, 0.4 m above its top.",
        )
        finger_position_gain: float = Field(
            0.3, gt=0, le=2, description="PD position gain of the finger motors."
        )
        approach: ApproachLimit = Field(
            default_factory=ApproachLimit,
            description="How fast the arm and hand may approach a known surface, by its "
            "distance (the limit curve the planners apply; docs/robots.md).",
        )
        grip: BionicGripLimit = Field(
            default_factory=BionicGripLimit,
            description="The finger motors by what they touch: torque limits from the contact "
            "levers (never above Table 1's 0.13 N m), speed from the distance "
            "(docs/robots.md, bionic-arm).",
        )
        arm_force_limit: float = Field(
            10.0,
            gt=0,
            le=200,
            description="Contact-force limit (N) of the arm's links and the palm, which seed 003 "
            "does not rate: seed 004's protective 10 N. The phalanges have their own, from "
            "Table 1 (link_contact_limits_n in metrics).",
        )

    hand_link = "palm_center"
    # one motor per finger drives both phalanges through the linkage (Sec. II): a gear
    # constraint, so the passive joint adds no torque of its own and the grip's limit on the
    # active motor is the finger's (a follower servo had its own 0.13 N m, docs/robots.md)
    coupled_by = "gear"
    grip_joints = HAND_JOINTS
    """The joints the grip limits: every finger motor and the thumb's roll, which swings the
    thumb onto what the fingers press against it."""
    _grip: FingerGrip | None = None
    _reset_overlaps: tuple[dict[str, Any], ...] = ()
    finger_groups: dict[str, tuple[str, ...]] = {
        **{f: (f"{f}_",) for f in FINGERS},
        "palm": ("palm",),
    }

    def build_model(self) -> Model:
        return bionic_model()

    def contact_limit(self) -> float:
        """The arm's links and the palm (``arm_force_limit``): pressing the table with the
        wrist counts as above the limit, as a phalanx over its own does."""
        return float(self.config.arm_force_limit)

    def link_contact_limits(self) -> dict[str, float]:
        """Each phalanx's contact-force limit (N) from Table 1's 0.13 N m per finger: the force
        that torque presses with at the phalanx's far end, the finger stretched (lever: the
        lower phalanx, or lower plus upper, from the active joint). The other links are held to
        :meth:`contact_limit`."""
        out = {}
        for finger, (lower, upper) in PHALANX.items():
            out[f"{finger}_lower"] = FINGER_TORQUE / lower
            out[f"{finger}_upper"] = FINGER_TORQUE / (lower + upper)
        return out

    def _base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.config.base_position), np.array([0.0, 0.0, 0.0, 1.0])

    def _after_reset(self) -> None:
        self._track_clearance()  # the arm's links, the palm and every phalanx
        self._grip = FingerGrip.attach(self, self.config.grip, self.grip_joints)
        self._reset_overlaps = tuple(self.overlaps())
        if self._reset_overlaps:
            # reported, not refused: the first physics step pushes the bodies apart with an
            # unbounded force (configs/semg_bionic_arm.yaml's bottle, 57.5 mm inside the
            # forearm, was knocked off the table), so a scene built like that is a config error
            # that every metric after it inherits
            worst = min(self._reset_overlaps, key=lambda o: o["distance_m"])
            msg = (
                f"{self.name()}: at reset {len(self._reset_overlaps)} link(s) overlap scene "
                f"bodies, deepest {worst['link']} {-worst['distance_m'] * 1000:.1f} mm inside "
                f"{worst['other']!r}: move the object or the initial_joints"
            )
            warnings.warn(msg, ResetOverlapWarning, stacklevel=2)
            self.recorder.text("log", msg, level="WARN")

    def _after_substep(self, dt: float) -> None:
        if self._grip is not None:
            self._grip.follow(self)

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        out["reset_overlaps"] = list(self._reset_overlaps)
        if self._grip is not None:
            out.update(self._grip.metrics(list(self.joint_names)))
        return out

    # ------------------------------------------------------------------ kinematics API

    @property
    def torque_limits(self) -> np.ndarray:
        """(n,) rated torque of each actuated joint (N m), from seed 003's Table 1."""
        return np.array([j.effort for j in self.model.actuated_joints])

    @property
    def arm_joints(self) -> slice:
        """Index range of the five arm joints in ``q``."""
        return slice(0, 5)

    @property
    def hand_joints(self) -> slice:
        """Index range of the six active hand joints in ``q``."""
        return slice(5, 11)

    def end_effector(self, q: np.ndarray | None = None) -> np.ndarray:
        """4 x 4 frame of the palm centre (seed 003's end effector) in the shoulder frame."""
        return self.forward_kinematics("palm_center", q)

    def fingertip(self, finger: str, q: np.ndarray | None = None) -> np.ndarray:
        """Position (3,) of a fingertip in the shoulder frame."""
        if finger not in FINGERS:
            raise KeyError(f"no finger {finger!r} (fingers: {', '.join(FINGERS)})")
        return self.forward_kinematics(f"{finger}_tip", q)[:3, 3]

    def hand_jacobian(
        self, points: dict[str, np.ndarray] | None = None, q: np.ndarray | None = None
    ) -> np.ndarray:
        """Stacked contact Jacobian (3k x n) of contact points on the fingers.

        ``points`` maps finger name -> contact point (3,) in its fingertip frame (default: the
        tips of thumb, index and middle, the three fingers of seed 003's experiment). Rows are
        the linear velocities of the points in the shoulder frame, k fingers in the given order.
        """
        if points is None:
            points = {f: np.zeros(3) for f in ("thumb", "index", "middle")}
        q = self.joint_positions() if q is None else np.asarray(q, float)
        rows = [self.jacobian(f"{f}_tip", q, np.asarray(p, float))[:3] for f, p in points.items()]
        return np.vstack(rows)

    def solve_ik(
        self, position: np.ndarray, q0: np.ndarray | None = None, iterations: int = 100
    ) -> tuple[np.ndarray, float]:
        """Arm joints that put the palm centre at ``position`` (3,) in the shoulder frame.

        Position only (5 DOF cannot also fix a full orientation); damped least squares within
        the limits, hand joints unchanged. Returns ``(q, error in m)``.
        """
        start = self.targets if q0 is None and self._sim is not None else q0
        start = np.zeros(self.kinematics.n) if start is None else np.asarray(start, float)
        mask = np.zeros(self.kinematics.n, bool)
        mask[self.arm_joints] = True
        return self.kinematics.inverse_position(
            "palm_center", np.asarray(position, float), start, joints=mask, iterations=iterations
        )

    def _on_apply(self, command: Any) -> None:
        if command.wrist is not None:
            raise ValueError("bionic-arm takes joint targets (its end effector has 5 DOF)")
        if command.gripper is not None:
            c = float(command.gripper)
            if not math.isfinite(c):
                raise ValueError("bionic-arm: hand closure must be finite")
            c = min(max(c, 0.0), 1.0)
            q = self.targets
            lim = self.joint_limits
            q[6:11] = lim[6:11, 0] + c * (lim[6:11, 1] - lim[6:11, 0])
            self.set_joint_targets(q)
