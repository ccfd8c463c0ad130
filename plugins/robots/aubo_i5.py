"""``aubo-i5``: the 6-DOF arm of seed 004 (AUBO-i5-style) with a parallel-jaw gripper.

Generated from the AUBO i5's published dimensions (no vendor URDF or meshes): base to shoulder
0.122 m, shoulder offset 0.1215 m, upper arm 0.408 m, forearm 0.376 m, wrist offsets 0.1025 m and
0.094 m (the 0.886 m reach of the datasheet is 0.408 + 0.376 + 0.1025). All six joints +-3.04 rad.
The layout follows the UR-style topology the i5 shares: pan about z, then shoulder, elbow and
wrist-1 about parallel horizontal axes, wrist-2 about the forearm, wrist-3 about the tool axis.
At q = 0 the arm stands straight up.

The gripper is a parallel jaw with 0-85 mm opening (two prismatic fingers, the second coupled to
the first), behind a 6-axis force/torque sensor (PyBullet's joint force/torque sensor on the fixed
joint between the wrist flange and the gripper). Seed 004 set the maximum contact pressure to
10 N "to play a protective role": here the gripper's grip is closed-loop under that limit, in
contact the commanded pose yields along the F/T sensor's force (:class:`Admittance`), and, the
last line, the arm stops (holds its position) as soon as any contact on the arm or gripper
exceeds it.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from sparsectl.geometry import matrix_to_quat, quat_to_matrix
from sparsectl.plugins.robots.bullet.proximity import ApproachLimit, Proximity
from sparsectl.plugins.robots.bullet.robot import BulletRobot, BulletRobotConfig, finite_pose
from sparsectl.plugins.robots.bullet.urdf import Coupling, Joint, Link, Model, Shape
from sparsectl.types import Pose, RobotCommand

__all__ = ["AuboI5", "arm_model", "ARM_JOINTS"]

ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist1", "wrist2", "wrist3")
D1, D2, A2, A3, D5, D6 = 0.122, 0.1215, 0.408, 0.376, 0.1025, 0.094
LIMIT = 3.04
# Joint speed limits: 150 deg/s for joints 1-3 and 180 deg/s for joints 4-6, as we remember the
# AUBO-i5 product datasheet (aubo-robotics.com, "AUBO-i5 specifications"); we could not re-check
# it offline. The mechanical range there is +-175 deg (the aubo_description README lists
# "ID1-6 +-175" for the standard i5); the +-3.04 rad (174.2 deg) used here is the issue's.
VELOCITY = tuple(math.radians(v) for v in (150, 150, 150, 180, 180, 180))
# Rated joint torques (N m): large joints (1-3) and small joints (4-6) of a 5 kg payload arm.
EFFORT = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
GRIPPER_STROKE = 0.0425  # each jaw: 0-42.5 mm, so the opening is 0-85 mm
GRIP_BODY = 0.07  # gripper housing length along the tool axis (m)
JAW_LEN = 0.05
TCP_OFFSET = GRIP_BODY + JAW_LEN - 0.015  # tool centre point: between the pads, 15 mm from the tips


def arm_model(name: str = "aubo_i5") -> Model:
    """The arm + gripper :class:`Model`: 6 arm joints, 1 gripper joint, 1 coupled jaw."""
    grey, blue = (0.75, 0.75, 0.78, 1.0), (0.25, 0.45, 0.8, 1.0)
    cyl = (0.0, 0.0, 0.0)
    lying_y = (math.pi / 2, 0.0, 0.0)  # a shape's z onto the link's y axis
    links = [
        Link(
            "base",
            4.5,
            [Shape("cylinder", (0.075, D1), xyz=(0, 0, D1 / 2), rgba=grey)],
            com=(0, 0, 0),
        ),
        Link(
            "shoulder",
            4.0,
            [Shape("cylinder", (0.065, 0.14), xyz=(0, D2 / 2, 0), rpy=lying_y, rgba=blue)],
        ),
        Link(
            "upper_arm",
            7.0,
            [Shape("capsule", (0.055, A2 - 0.11), xyz=(0, 0, A2 / 2), rpy=cyl, rgba=grey)],
        ),
        Link(
            "forearm",
            3.5,
            [Shape("capsule", (0.045, A3 - 0.09), xyz=(0, 0, A3 / 2), rpy=cyl, rgba=grey)],
        ),
        Link("wrist1_link", 1.2, [Shape("cylinder", (0.045, 0.1), xyz=(0, 0, D5 / 2), rgba=blue)]),
        Link(
            "wrist2_link",
            1.2,
            [Shape("cylinder", (0.045, 0.09), xyz=(0, D6 / 2, 0), rpy=lying_y, rgba=blue)],
        ),
        Link(
            "wrist3_link",
            0.5,
            [Shape("cylinder", (0.04, 0.02), xyz=(0, 0, 0.01), rgba=grey)],
            com=(0, 0, 0.01),
        ),
        Link(
            "gripper_body",
            0.6,
            [
                Shape(
                    "box",
                    (0.10, 0.05, GRIP_BODY),
                    xyz=(0, 0, GRIP_BODY / 2),
                    rgba=(0.2, 0.2, 0.2, 1),
                )
            ],
        ),
        Link(
            "jaw_left",
            0.08,
            [
                Shape(
                    "box",
                    (0.012, 0.03, JAW_LEN),
                    xyz=(0.006, 0, JAW_LEN / 2),
                    rgba=(0.15, 0.15, 0.15, 1),
                )
            ],
        ),
        Link(
            "jaw_right",
            0.08,
            [
                Shape(
                    "box",
                    (0.012, 0.03, JAW_LEN),
                    xyz=(-0.006, 0, JAW_LEN / 2),
                    rgba=(0.15, 0.15, 0.15, 1),
                )
            ],
        ),
        Link("tcp", 0.001, [], com=(0, 0, 0)),
    ]

    def rev(
        n: str,
        parent: str,
        child: str,
        xyz: tuple[float, float, float],
        axis: tuple[float, float, float],
        k: int,
    ) -> Joint:
        return Joint(
            n,
            "revolute",
            parent,
            child,
            xyz=xyz,
            axis=axis,
            lower=-LIMIT,
            upper=LIMIT,
            effort=EFFORT[k],
            velocity=VELOCITY[k],
            damping=0.5,
        )

    joints = [
        rev("shoulder_pan", "base", "shoulder", (0, 0, D1), (0, 0, 1), 0),
        rev("shoulder_lift", "shoulder", "upper_arm", (0, D2, 0), (0, 1, 0), 1),
        rev("elbow", "upper_arm", "forearm", (0, 0, A2), (0, 1, 0), 2),
        rev("wrist1", "forearm", "wrist1_link", (0, 0, A3), (0, 1, 0), 3),
        rev("wrist2", "wrist1_link", "wrist2_link", (0, 0, D5), (0, 0, 1), 4),
        # the tool axis is wrist2_link's +y; the flange frame turns it into its own +z
        Joint(
            "wrist3",
            "revolute",
            "wrist2_link",
            "wrist3_link",
            xyz=(0, D6, 0),
            rpy=(-math.pi / 2, 0, 0),
            axis=(0, 0, 1),
            lower=-LIMIT,
            upper=LIMIT,
            effort=EFFORT[5],
            velocity=VELOCITY[5],
            damping=0.5,
        ),
        Joint("ft_sensor", "fixed", "wrist3_link", "gripper_body", xyz=(0, 0, 0.02)),
        Joint(
            "gripper",
            "prismatic",
            "gripper_body",
            "jaw_left",
            xyz=(0.0, 0, GRIP_BODY),
            axis=(1, 0, 0),
            lower=0.0,
            upper=GRIPPER_STROKE,
            effort=10.0,
            velocity=0.1,
            damping=1.0,
        ),
        Joint(
            "gripper_mimic",
            "prismatic",
            "gripper_body",
            "jaw_right",
            xyz=(0.0, 0, GRIP_BODY),
            axis=(-1, 0, 0),
            lower=0.0,
            upper=GRIPPER_STROKE,
            effort=10.0,
            velocity=0.1,
            damping=1.0,
            actuated=False,
        ),
        Joint("tcp_fixed", "fixed", "gripper_body", "tcp", xyz=(0, 0, TCP_OFFSET)),
    ]
    return Model(name, "base", links, joints, [Coupling("gripper", "gripper_mimic", 1.0)])


class Admittance(BaseModel):
    """Compliance in contact: the commanded TCP position yields along the external force the
    wrist's F/T sensor measures, ``damping * dy/dt = F_ext - stiffness * y`` (``y``: the
    yield added to every commanded TCP position, world).

    It acts while the tool touches something it does not hold (a contact of a tool link with a
    body not between both jaws); free, the yield springs back at the same law with no force.
    ``F_ext`` is the sensor's reading less the tool's own weight, with a ``deadband`` (the
    tool's inertia and a carried object's weight are not a push). Derivation of the defaults in
    docs/robots.md ("Compliance")."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="Yield to the F/T sensor in contact (False: stiff).")
    damping: float = Field(
        1000.0,
        gt=0,
        le=1e6,
        description="N s/m: a push of F moves the command at F / damping (10 N: 1 cm/s). "
        "Lower yields faster but the loop through the stiff contact rings (400 went above "
        "10 N in docs/robots.md's push test, 800-1500 did not).",
    )
    stiffness: float = Field(
        200.0,
        ge=0,
        le=1e5,
        description="N/m: the force the tool keeps on a surface the command goes into (per m "
        "of the command's depth), and the spring that returns the yield when free.",
    )
    deadband: float = Field(
        1.5,
        ge=0,
        le=50,
        description="External force (N) below which nothing yields: the tool's inertia in fast "
        "free motion and the sensor's noise.",
    )
    max_yield: float = Field(
        0.1, gt=0, le=0.5, description="The yield's largest distance from the command (m)."
    )


class AuboI5(BulletRobot["AuboI5.Config"]):
    """The AUBO-i5-style arm with gripper, F/T sensor and contact-force limit.

    Commands: ``joint_targets`` (7,) = six arm joints + the gripper jaw stroke (m); ``wrist`` a
    world pose of the tool centre point (solved by inverse kinematics, warm-started from the
    current joints); ``gripper`` the jaw opening in metres (0-0.085).
    """

    class Config(BulletRobotConfig):
        type: Literal["aubo-i5"] = "aubo-i5"
        base_position: tuple[float, float, float] = Field(
            (-0.25, 0.0, 0.72), description="Arm base position (m, world): on the table's edge."
        )
        force_limit: float = Field(
            10.0,
            gt=0,
            le=200,
            description="Contact-force limit (N, seed 004: 10 N): gripper force cap and arm stop.",
        )
        grip_force: float = Field(
            8.0,
            gt=0,
            le=200,
            description="Contact force each jaw holds (N), closed-loop on the measured jaw "
            "contact force; at most force_limit (80% of it by default: the squeeze's "
            "fluctuation stays under the limit).",
        )
        stop_margin: float = Field(
            0.1,
            ge=0,
            le=1,
            description="Fraction above force_limit a contact may reach before the arm stops "
            "(the jaws squeeze at the limit itself; solver noise must not stop the arm).",
        )
        stop_backoff: float = Field(
            0.005, ge=0, le=0.05, description="How far a protective stop backs the TCP off (m)."
        )
        approach: ApproachLimit = Field(
            default_factory=ApproachLimit,
            description="How fast the tool may approach a known surface, by its distance "
            "(the limit curve planners apply; derivation in docs/robots.md).",
        )
        admittance: Admittance = Field(
            default_factory=Admittance,
            description="Compliance in contact on the F/T sensor (the protective stop stays the "
            "last line).",
        )
        jaw_speed: float = Field(0.03, gt=0, le=0.2, description="Maximum speed of each jaw (m/s).")
        position_gain: float = Field(0.1, gt=0, le=2.0, description="PD motor position gain.")
        ik_iterations: int = Field(60, ge=1, le=1000, description="Max IK iterations per pose.")
        home_tcp: tuple[float, float, float] = Field(
            (0.35, 0.0, 0.25),
            description="TCP position at reset relative to the base (m), gripper pointing down.",
        )

        @model_validator(mode="after")
        def _grip_within_limit(self) -> AuboI5.Config:
            if self.grip_force > self.force_limit:
                raise ValueError(
                    f"grip_force {self.grip_force} N exceeds force_limit {self.force_limit} N"
                )
            return self

    hand_link = "tcp"
    # the protective stop's counters and the IK's errors, per reset (zero before the first)
    _force_stops: int = 0
    # the jaws' speed limit now, the grip loop's drive force and the jaw link ids (per reset)
    _jaw_vmax: float
    _grip_drive: float
    _jaw_links: tuple[int, int]
    _halted: bool = False
    # the admittance's yield (world, m), the TCP position last commanded (world; None: none
    # since the reset), the tool's weight (N) and its link ids (per reset)
    _yield: np.ndarray
    _commanded: np.ndarray | None = None
    _tool_weight: float
    _tool_ids: frozenset[int]

    def __init__(self, config: Any = None, **context: Any) -> None:
        super().__init__(config, **context)
        self._ik_errors: list[float] = []  # solve_ik works before open() too
        self._ik_rot_errors: list[float] = []

    finger_groups = {
        "jaw_left": ("jaw_left",),
        "jaw_right": ("jaw_right",),
        "arm": ("base", "shoulder", "upper_arm", "forearm", "wrist", "gripper_body"),
    }

    def build_model(self) -> Model:
        return arm_model()

    def _base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.config.base_position), np.array([0.0, 0.0, 0.0, 1.0])

    DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    """Tool orientation with the gripper pointing straight down (tool z = -world z)."""

    def home_q(self) -> np.ndarray:
        """Joints with the TCP at ``home_tcp`` pointing down, gripper open (no physics)."""
        seed = np.array([0.0, -0.6, 2.0, 0.2, -math.pi / 2, 0.0, GRIPPER_STROKE])
        q, err = self.kinematics.inverse_position(
            "tcp", np.array(self.config.home_tcp), seed, target_rot=self.DOWN, iterations=300
        )
        if err > 1e-3:
            raise ValueError(f"aubo-i5: home_tcp {self.config.home_tcp} is out of reach")
        return q

    def initial_q(self) -> np.ndarray:
        if self.config.initial_joints:
            return super().initial_q()
        return self.home_q()

    def _after_reset(self) -> None:
        self._ft_joint = [
            j
            for j in range(self.sim.getNumJoints(self.body))
            if self.sim.getJointInfo(self.body, j)[1].decode() == "ft_sensor"
        ][0]
        self.sim.enableJointForceTorqueSensor(self.body, self._ft_joint, True)
        self._proximity = Proximity(
            self.client_id,
            self.body,
            self._link_ids,
            self.scene,
            self.TOOL_LINKS,
            holders=("jaw_left", "jaw_right"),
        )
        # the jaws' own approach: what they close on is a surface to them
        self._jaw_proximity = Proximity(
            self.client_id, self.body, self._link_ids, self.scene, ("jaw_left", "jaw_right")
        )
        self._force_stops = 0
        self._halted = False
        self._yield = np.zeros(3)
        self._commanded = None
        tool = {"gripper_body", "jaw_left", "jaw_right", "tcp"}  # what hangs on the sensor
        self._tool_weight = self.config.gravity * sum(
            link.mass for link in self.model.links if link.name in tool
        )
        self._tool_ids = frozenset(self._link_ids[n] for n in self.TOOL_LINKS)
        self._ik_errors = []
        self._ik_rot_errors = []

    # ------------------------------------------------------------------ commands

    def _on_apply(self, command: RobotCommand) -> None:
        q = self.targets
        if command.wrist is not None:
            self._commanded = np.asarray(command.wrist.position, float)
            yielded = Pose(command.wrist.position + self._yield, command.wrist.orientation)
            q[:6] = self.solve_ik(yielded)[:6]
        if command.gripper is not None:
            g = float(command.gripper)
            if not math.isfinite(g):
                raise ValueError("aubo-i5: gripper opening must be finite")
            q[6] = g / 2
        if command.wrist is not None or command.gripper is not None:
            self.set_joint_targets(q)

    def set_joint_targets(self, q: np.ndarray) -> np.ndarray:
        out = super().set_joint_targets(q)
        # the jaws close at a bounded speed, so the impact stays near the squeeze force
        self._drive_jaws()
        self._halted = False
        return out

    def step(self, dt: float | None = None) -> None:
        """Advance (see :meth:`BulletRobot.step`); closing jaws slow down by their clearance
        (the ``approach`` curve, once per call: a tick), so they touch at ``contact_speed``."""
        q = self.sim.getJointState(self.body, self._act_ids[6])[0]
        vmax = self.config.jaw_speed
        if self._targets[6] < q - 1e-6:  # closing
            curve = self.config.approach
            near = self._jaw_proximity.points(curve.radius)
            if near:
                vmax = min(vmax, curve.speed(min(c["distance"] for c in near)))
        if vmax != self._jaw_vmax:
            self._jaw_vmax = vmax
            self._drive_jaws()
        super().step(dt)

    def _drive_jaws(self) -> None:
        """The jaw motor at its target with the current drive force and speed limit."""
        self.sim.setJointMotorControl2(
            self.body,
            self._act_ids[6],
            self.sim.POSITION_CONTROL,
            targetPosition=float(self._targets[6]),
            force=float(self._efforts[6]),
            positionGain=self.config.position_gain,
            velocityGain=1.0,
            maxVelocity=self._jaw_vmax,
        )

    def set_gripper(self, opening: float) -> None:
        """Command the jaw opening (m, 0-0.085; clipped)."""
        self.apply(RobotCommand(gripper=opening))

    def solve_ik(self, pose: Pose, q0: np.ndarray | None = None) -> np.ndarray:
        """Joint targets (7,) putting the TCP at a world ``pose`` (gripper joint unchanged).

        Damped least squares on position and orientation, within the joint limits, from ``q0``
        (default: the current targets). The remaining position error is in ``metrics()``.
        """
        finite_pose(pose, "aubo-i5 TCP pose")
        base = np.array(self.config.base_position)
        start = self.targets if q0 is None else np.asarray(q0, float)
        mask = np.array([True] * 6 + [False])
        q, err = self.kinematics.inverse_position(
            "tcp",
            pose.position - base,
            start,
            joints=mask,
            target_rot=quat_to_matrix(pose.orientation),
            iterations=self.config.ik_iterations,
        )
        self._ik_errors.append(err)
        got = self.kinematics.forward("tcp", q)[:3, :3]
        want = quat_to_matrix(pose.orientation)
        cos = float(np.clip((np.trace(want.T @ got) - 1) / 2, -1.0, 1.0))
        self._ik_rot_errors.append(math.degrees(math.acos(cos)))
        return q

    def tcp_pose(self) -> Pose:
        """The TCP's world pose now (from PyBullet)."""
        pos, rot = self.link_pose("tcp")
        return Pose(pos, matrix_to_quat(rot))

    # ------------------------------------------------------------------ sensing and limits

    def wrench(self) -> np.ndarray:
        """Force/torque sensor reading (6,) at the flange: Fx, Fy, Fz (N), Mx, My, Mz (N m)."""
        return np.array(self.sim.getJointState(self.body, self._ft_joint)[2])

    TOOL_LINKS = ("wrist3_link", "gripper_body", "jaw_left", "jaw_right")
    """The links whose clearance :meth:`clearance` reports: what moves with the tool."""

    @property
    def approach(self) -> ApproachLimit:
        """The limit curve of the tool's approach speed (config ``approach``)."""
        return self.config.approach

    def clearance(self) -> list[dict[str, Any]]:
        """The tool's and its held object's nearest points to each scene body within
        ``approach.radius`` (see :meth:`Proximity.points`); an object between both jaws is
        held, not a surface."""
        return self._proximity.points(self.config.approach.radius)

    def contact_limit(self) -> float:
        return float(self.config.force_limit)

    GRIP_GAIN = 0.2
    """Integral gain of the grip force loop (N of drive per N of error per substep): the jaws'
    squeeze follows their drive force within a few substeps, so 0.2 settles in about 20
    substeps (80 ms) without overshoot."""

    def _grip(self, contacts: dict[tuple[int, int], float]) -> None:
        """Closed-loop grip: while a jaw touches something, the jaws' drive force integrates the
        error between ``grip_force`` and the larger measured jaw contact force, between 0 and
        ``grip_force`` (a held object's contacts flicker while it is carried: a drive allowed
        above the target winds up during a flicker and then squeezes past the limit); free
        jaws are driven at ``grip_force``."""
        jaws = self._jaw_links
        measured = max(
            (sum(f for (link, _), f in contacts.items() if link == j) for j in jaws), default=0.0
        )
        cfg = self.config
        if measured > 0:
            drive = self._grip_drive + self.GRIP_GAIN * (cfg.grip_force - measured)
            drive = min(cfg.grip_force, max(0.0, drive))
        else:
            drive = cfg.grip_force
        if drive == self._grip_drive:
            return
        self._grip_drive = drive
        self._efforts[6] = drive
        self._servo_plan[3][0] = drive  # the coupled jaw's servo pushes as hard
        self._drive_jaws()

    def external_force(self) -> np.ndarray:
        """The force (N, world) the tool feels from outside: the F/T reading turned into the
        world and less the tool's weight (at rest it is 0; a push of F on the tool reads F)."""
        _, rot = self.link_pose("gripper_body")
        return np.array([0.0, 0.0, self._tool_weight]) - rot @ self.wrench()[:3]

    def _admit(self, contacts: dict[tuple[int, int], float], h: float) -> None:
        """One substep of the admittance (see :class:`Admittance`): the yield moves by the
        law, and the arm's joint targets follow it through the Jacobian (the next wrist
        command solves its IK with it)."""
        cfg = self.config.admittance
        held = {b for (link, b) in contacts if link == self._jaw_links[0]} & {
            b for (link, b) in contacts if link == self._jaw_links[1]
        }
        touching = any(link in self._tool_ids and b not in held for link, b in contacts)
        force = np.zeros(3)
        if touching:
            f = self.external_force()
            mag = float(np.linalg.norm(f))
            if mag > cfg.deadband:
                force = f * (1.0 - cfg.deadband / mag)
        elif not self._yield.any():
            return
        step = h * (force - cfg.stiffness * self._yield) / cfg.damping
        new = self._clip_yield(self._yield + step)
        if not touching and float(np.linalg.norm(new)) < 1e-7:
            new = np.zeros(3)
        moved = new - self._yield
        self._yield = new
        if self._halted or not moved.any():
            return
        q = self.targets
        jac = self.kinematics.jacobian("tcp", q)[:3, :6]
        local = self.base_pose()[1].T @ moved
        q[:6] += jac.T @ np.linalg.solve(jac @ jac.T + 1e-9 * np.eye(3), local)
        held_q = self.kinematics.clip(q)
        self._targets = held_q
        self.sim.setJointMotorControlArray(
            self.body,
            self._act_ids[:6],
            self.sim.POSITION_CONTROL,
            targetPositions=held_q[:6].tolist(),
            forces=self._efforts[:6].tolist(),
            positionGains=[self.config.position_gain] * 6,
            velocityGains=[1.0] * 6,
        )

    def _clip_yield(self, y: np.ndarray) -> np.ndarray:
        """``y`` shortened to the admittance's ``max_yield``."""
        norm = float(np.linalg.norm(y))
        limit = self.config.admittance.max_yield
        return y * (limit / norm) if norm > limit else y

    def _after_substep(self, dt: float) -> None:
        meter = self._meter
        assert meter is not None
        self._grip(meter.contacts)
        if self.config.admittance.enabled:
            self._admit(meter.contacts, dt)
        if (
            meter.peak > self.config.force_limit * (1 + self.config.stop_margin)
            and not self._halted
        ):
            self._protective_stop(meter.peak_normal)

    def _protective_stop(self, normal: np.ndarray) -> None:
        """Stop the arm where it is and back the TCP off 5 mm along the contact normal. With
        the admittance on, the yield takes the commanded TCP there too: the next commands start
        from the backed-off pose instead of pressing in again."""
        q = self.joint_positions()
        if self.config.admittance.enabled and self._commanded is not None:
            backed = self.tcp_pose().position - normal * self.config.stop_backoff
            self._yield = self._clip_yield(backed - self._commanded)
        jac = self.kinematics.jacobian("tcp", q)[:3, :6]
        base_rot = self.base_pose()[1]
        away = base_rot.T @ (-normal * self.config.stop_backoff)
        dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-6 * np.eye(3), away)
        target = q.copy()
        target[:6] += dq
        target[6] = self.targets[6]
        held = self.kinematics.clip(target)
        self._targets = held
        self.sim.setJointMotorControlArray(
            self.body,
            self._act_ids[:6],
            self.sim.POSITION_CONTROL,
            targetPositions=held[:6].tolist(),
            forces=self._efforts[:6].tolist(),
            positionGains=[self.config.position_gain] * 6,
            velocityGains=[1.0] * 6,
        )
        self._halted = True
        self._force_stops += 1

    def reset(self, seed: int | None = None) -> None:
        self._jaw_vmax = self.config.jaw_speed  # the base's reset already drives the jaws
        super().reset(seed)
        # the jaws are driven at the grip force; _grip() closes the loop on their contacts
        self._efforts[6] = self.config.grip_force
        self._grip_drive = self.config.grip_force
        self._jaw_links = (self._link_ids["jaw_left"], self._link_ids["jaw_right"])
        self._set_followers([(a, b, r, self.config.grip_force) for a, b, r, _ in self._follow])
        self.set_joint_targets(self.targets)
        self._commands = 0

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        errs = self._ik_errors
        out.update(
            force_limit_n=self.config.force_limit,
            force_stops=int(self._force_stops),
            admittance_yield_m=round(float(np.linalg.norm(self._yield)), 6),
            ik_solves=len(errs),
            ik_max_error_m=float(max(errs)) if errs else 0.0,
            ik_max_rotation_error_deg=float(max(self._ik_rot_errors or [0.0])),
        )
        return out
