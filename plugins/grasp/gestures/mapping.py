"""The ``gesture-mapping`` planner: seed 004's mode state machine driving an arm's end effector.

Reads the ``leap`` input's :class:`HandFrameEvent` and :class:`GestureEvent` each tick, runs the
:class:`~sparsectl.plugins.grasp.gestures.fsm.ModeFSM` (recognition, indicative, mapping, hold),
and commands the end effector with :class:`RobotCommand.wrist` poses:

- indicative: the index finger's ray meets the table plane (Eqs. 5-7) through the calibrated
  Leap-to-world transform; a dwell confirms the object, then the target, shown as a red circle
  flashing three times (seed 004 Fig. 10b). The confirmed pair goes to :meth:`on_selection`,
  the hook for the pick-and-place planner (issue 10); here it is reported.
- mapping: the hand's motion moves the end effector incrementally (Eqs. 11-17) within the
  workspace box and the speed limits; while the contact force reaches ``force_limit_n``
  (10 N in seed 004) the part of a step that pushes further into the contact is removed.
- G4 opens the gripper; no hand holds the last safe command.

What the robot must have is declared and checked at validation (``robot_capabilities``): its
contacts (``contacts()``, for the force limit), its end-effector pose (``tcp_pose()``, the
aubo-i5's, or ``link_pose(ee_link)``) and, unless ``table_z`` is given, its scene's table. A
planner built by hand without a robot (tests) uses the commanded pose as the reference.
"""

from __future__ import annotations

import math
import typing
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from sparsectl import GestureEvent, GraspPlanner, HandFrameEvent, PluginConfig, Pose, Tick
from sparsectl.capabilities import ContactSensing, LinkPoses, SceneAware, ToolPose
from sparsectl.geometry import matrix_to_quat
from sparsectl.plugins.grasp.gestures.fsm import STATES, ModeFSM, Selection
from sparsectl.plugins.grasp.gestures.geometry import (
    LeapCalibration,
    MappingLimits,
    MotionMapper,
    point_on_plane,
)
from sparsectl.plugins.grasp.roadmap.clearance import ClearanceGovernor
from sparsectl.types import Event, RobotCommand

__all__ = ["GestureMapping"]

FloatArray = NDArray[np.float64]

_UP = np.array([0.0, 0.0, 1.0])  # the table's normal (read only: point_on_plane copies nothing)
_UP.flags.writeable = False


class GestureMapping(GraspPlanner["GestureMapping.Config"]):
    """Seed 004's gesture state machine and hand-to-arm motion mapping (section 2.3)."""

    @classmethod
    def views(cls, config: Any) -> list[Any]:
        """The mapped pose and pointing in the Scene, the FSM state over time and its changes."""
        from sparsectl.blueprint import scene, series, state

        return [scene("**"), series("FSM state", "state", unit="state index"), state("FSM", "fsm")]

    consumes: ClassVar[tuple[type[Event], ...]] = (HandFrameEvent, GestureEvent)
    requires: ClassVar[tuple[str, ...]] = ("robot",)

    @classmethod
    def robot_capabilities(cls, config: Any) -> tuple[str, ...]:
        """Contacts for the force limit, the end effector's pose (the robot's TCP, or the link
        ``ee_link`` names), and the robot's table unless ``table_z`` is given."""
        pose = "link-poses" if config.ee_link else "tool-pose"
        near = ("proximity",) if config.clearance == "robot" else ()
        return ("contacts", pose, *near) + (("scene",) if config.table_z is None else ())

    class Config(PluginConfig):
        type: Literal["gesture-mapping"] = "gesture-mapping"
        k: float = Field(1.0, gt=0, le=20, description="Translation gain k of Eq. 11.")
        k_rot: float = Field(1.0, ge=0, le=5, description="Rotation angle gain of Eq. 16.")
        rotation: Literal["full", "yaw", "off"] = Field(
            "yaw",
            description="Which hand rotation to map: all, the turn about the vertical "
            "(seed 004's placing), or none.",
        )
        limits: MappingLimits = Field(
            default_factory=MappingLimits, description="Workspace box and speed limits."
        )
        calibration: LeapCalibration = Field(
            default_factory=LeapCalibration, description="Leap frame -> world transform."
        )
        table_z: float | None = Field(
            None,
            description="Height of the table plane pointed at (m); None: the robot "
            "scene's surface (the robot must have a scene; without a robot, the default "
            "scene's 0.72 m).",
        )
        max_point_range: float = Field(
            3.0, gt=0, le=20, description="Farthest table point a finger ray may indicate (m)."
        )
        dwell_s: float = Field(1.0, gt=0, le=10, description="Pointing dwell that confirms (s).")
        dwell_radius: float = Field(
            0.03, gt=0, le=0.5, description="How far the pointed spot may wander in a dwell (m)."
        )
        home_position: tuple[float, float, float] = Field(
            (0.45, 0.0, 1.0),
            description="Start pose of the end effector when the robot cannot "
            "report one (m, world).",
        )
        home_orientation: tuple[float, float, float, float] = Field(
            (1.0, 0.0, 0.0, 0.0), description="Start orientation (x, y, z, w): tool down."
        )
        start_from_robot: bool = Field(
            True, description="Start from the robot's end-effector pose when it reports one."
        )
        ee_link: str | None = Field(
            None, description="Robot link whose pose is the end effector (for link_pose)."
        )
        gripper_open: float = Field(
            0.085, ge=0, le=0.3, description="Gripper opening commanded by G4 (m)."
        )
        force_limit_n: float = Field(
            10.0, gt=0, le=500, description="Contact force at which pushing on stops (N)."
        )
        reuse_hand_s: float = Field(
            0.1,
            ge=0,
            le=1,
            description="A tick without a new hand frame (a dropped frame, loop and stream "
            "drifting) points with the last one if it is this recent (s), so the dwell goes on.",
        )
        clearance: Literal["robot", "off"] = Field(
            "robot",
            description="Speed that knows the distance: limit the tool's approach to every "
            "surface the robot knows by the robot's limit curve and stop commands at its "
            "stand-off (the robot's 'proximity' capability), or 'off' (force limit only).",
        )
        backoff: float = Field(
            0.003,
            ge=0,
            le=0.05,
            description="At the force limit the command goes back to this far off the surface "
            "from the tool (m), so the arm rests without pressing.",
        )
        max_ticks: int | None = Field(
            None, ge=1, description="End the run after this many ticks (None: never)."
        )

    def __init__(self, config: Any = None, **context: Any) -> None:
        super().__init__(config, **context)
        self._setup()

    def _setup(self) -> None:
        cfg = self.config
        self.fsm = ModeFSM(dwell_s=cfg.dwell_s, dwell_radius=cfg.dwell_radius)
        self.fsm.on_selection.append(self.on_selection)
        self.mapper = MotionMapper(
            position=np.asarray(cfg.home_position, float),
            orientation=np.asarray(cfg.home_orientation, float)
            / np.linalg.norm(cfg.home_orientation),
            calibration=cfg.calibration,
            limits=cfg.limits,
            k=cfg.k,
            k_rot=cfg.k_rot,
            rotation=cfg.rotation,
        )
        self.gesture = "G21"
        self.gripper: float | None = None
        self.last_command: RobotCommand | None = None
        self._command_key: tuple[bytes, bytes, float | None] | None = None  # of last_command
        self.reported: list[dict[str, Any]] = []
        self._started = False
        self._ticks = 0
        self._hand_t: float | None = None
        self._ref: tuple[FloatArray, FloatArray] | None = None  # (robot origin, hand origin)
        self._err_cmd: list[float] = []
        self._err_act: list[float] = []
        self._pending_ref: FloatArray | None = None
        self._force_blocks = 0
        self._max_force = 0.0
        self._flash: list[tuple[float, FloatArray, str]] = []
        self._table_z = cfg.table_z
        self._recent_hand: HandFrameEvent | None = None
        self._floors: list[tuple[FloatArray, float]] = []
        self._governor: ClearanceGovernor | None = None
        self._rejected = 0

    def open(self) -> GestureMapping:
        super().open()
        self._setup()
        # the base's recorder property builds a NullRecorder on every access when standalone
        self._rec = self.recorder
        robot = self._robot()
        if self.config.clearance == "robot" and robot is not None:
            self._governor = ClearanceGovernor(robot)
        return self

    # ------------------------------------------------------------------ robot adapter

    def _robot(self) -> Any:
        return self.context.get("robot")

    def ee_pose(self) -> tuple[FloatArray, FloatArray] | None:
        """The robot's end-effector position and orientation (x, y, z, w) now, if it says."""
        robot = self._robot()
        if robot is None:
            return None
        try:
            if self.config.ee_link:
                pos, rot = typing.cast(LinkPoses, robot).link_pose(self.config.ee_link)
                return np.asarray(pos, float), matrix_to_quat(np.asarray(rot, float))
            tcp = typing.cast(ToolPose, robot).tcp_pose()
        except (RuntimeError, KeyError):  # not opened / no such link
            return None
        return np.asarray(tcp.position, float), np.asarray(tcp.orientation, float)

    def _blocked_normals(self) -> list[FloatArray]:
        robot = self._robot()
        if robot is None:
            return []
        try:
            contacts = typing.cast(ContactSensing, robot).contacts()
        except RuntimeError:  # not opened
            return []
        total = float(sum(float(c.get("force", 0.0)) for c in contacts))
        self._max_force = max(self._max_force, total)
        if total < self.config.force_limit_n:
            return []
        self._force_blocks += 1
        out = []
        for c in contacts:
            n = np.asarray(c.get("normal", (0.0, 0.0, 1.0)), float)
            if float(c.get("force", 0.0)) > 0 and np.linalg.norm(n) > 0:
                out.append(n / np.linalg.norm(n))
        return out

    def _orient(self, normals: list[FloatArray]) -> list[FloatArray]:
        """Point each blocked normal from the touched surface towards the tool.

        Robots differ in the sign of their contact normals (the aubo-i5 reports them pointing
        into the touched body), and a wrong sign would block the way out. A normal that matches
        one of the robot's contacts (either sign) is flipped if it points from the tool towards
        that contact's point; others (e.g. a planner's own force-sensor normal) are kept.
        """
        robot = self._robot()
        pose = self.ee_pose()
        if not normals or robot is None or pose is None:
            return normals
        try:
            contacts = typing.cast(ContactSensing, robot).contacts()
        except RuntimeError:  # not opened
            return normals
        out = []
        for n in normals:
            for c in contacts:
                cn = np.asarray(c.get("normal", (0.0, 0.0, 0.0)), float)
                where = c.get("position")
                norm = float(np.linalg.norm(cn))
                if where is None or norm == 0 or abs(float(cn @ n)) / norm < 0.99:
                    continue
                if float(n @ (pose[0] - np.asarray(where, float))) < 0:
                    n = -n
                break
            out.append(n)
        return out

    def _apply_floors(self, blocked: list[FloatArray]) -> None:
        """At the force limit the command may not run ahead of the tool into the surface: servo
        lag would turn that gap into force. The first time a normal is blocked, a floor is set
        ``backoff`` off the surface from the tool's position; while the normal stays latched
        the command is kept above it."""
        pose = self.ee_pose()
        if pose is not None:
            for n in blocked:
                if not any(float(n @ m) > 0.99 for m, _ in self._floors):
                    self._floors.append((n, float(pose[0] @ n) + self.config.backoff))
        for n, level in self._floors:
            gap = level - float(self.mapper.position @ n)
            if gap > 0:
                self.mapper.position = self.mapper.position + gap * n

    def table_height(self) -> float:
        if self._table_z is None:
            robot = self._robot()
            if robot is None:  # built by hand without a robot: the default scene's table
                from sparsectl.plugins.robots.bullet.scene import SceneConfig

                self._table_z = float(SceneConfig().table_height)
            else:  # validation made sure the robot has a scene
                self._table_z = float(typing.cast(SceneAware, robot).scene.surface_z)
        return self._table_z

    # ------------------------------------------------------------------ the loop

    def pointed_spot(self, hand: HandFrameEvent) -> FloatArray | None:
        """Where the index finger points on the table (world), Eqs. 5-7, or None."""
        # Runs for every pointing frame: the finiteness checks are on floats and the norm is
        # np.linalg.norm's own arithmetic (sqrt of the vector's dot with itself), without the
        # array calls around them that cost more than the arithmetic for a frame at a time.
        cal = self.config.calibration
        tip = np.asarray(hand.fingertips[1], float)  # no copy of the input's arrays
        if not all(map(math.isfinite, tip.tolist())):
            return None
        direction = np.asarray(hand.direction, float)
        if hand.joints is not None:
            # the finger's direction from mcp to dip: both raw positions, so the hand's common
            # jitter cancels, over a baseline four times the distal bone's
            for a, b in ((1, 3), (3, None)):
                start = hand.joints[1, a]
                end = hand.joints[1, b] if b is not None else tip
                d = end - start
                if all(map(math.isfinite, d.tolist())) and math.sqrt(d.dot(d)) > 1e-3:
                    direction = d
                    break
        return point_on_plane(
            cal.point(tip),
            cal.vector(direction),
            _UP,
            self.table_height(),
            self.config.max_point_range,
        )

    def step(self, tick: Tick) -> RobotCommand | None:
        self._ticks += 1
        if not self._started:
            self._started = True
            if self.config.start_from_robot:
                pose = self.ee_pose()
                if pose is not None:
                    self.mapper.position, self.mapper.orientation = pose
        hand: HandFrameEvent | None = None
        for ev in tick.events:
            if isinstance(ev, GestureEvent):
                self.gesture = ev.gesture
            elif isinstance(ev, HandFrameEvent):
                hand = ev
        if hand is not None:
            self._recent_hand = hand
        pointer = hand
        recent = self._recent_hand
        if pointer is None and recent is not None and tick.t - recent.t <= self.config.reuse_hand_s:
            pointer = recent
        pointed = None
        if pointer is not None and self.gesture == "G1" and self.fsm.state != "mapping":
            pointed = self.pointed_spot(pointer)
        prev_state = self.fsm.state
        n_tr = len(self.fsm.transitions)
        actions = self.fsm.step(tick.t, self.gesture, pointed)
        for tr in self.fsm.transitions[n_tr:]:
            self.recorder.text("fsm", f"{tr.source} -> {tr.target} ({tr.gesture})")
        if "open_gripper" in actions:
            self.gripper = self.config.gripper_open
        for a in actions:
            spot = None
            if a == "confirm_object":
                spot = self.fsm.object_point
            elif a == "confirm_target" and self.fsm.selections:
                spot = self.fsm.selections[-1].target_point
            if spot is not None:
                self._flash.append((tick.t, np.asarray(spot), a))
        if self.fsm.reanchor:
            self.fsm.reanchor = False
            self.mapper.anchor()
            self._ref = None
            self._floors = []
        if self.fsm.state == "mapping" and hand is not None:
            dt = tick.dt if self._hand_t is None else max(hand.t - self._hand_t, 1e-6)
            p_world = self.config.calibration.point(hand.palm_position)
            if self._ref is None:
                self._ref = (self.mapper.position.copy(), p_world)
            blocked = self._orient(self._blocked_normals())
            self._apply_floors(blocked)
            before = (self.mapper.position.copy(), self.mapper.orientation.copy())
            self.mapper.step(
                hand.palm_position,
                hand.direction,
                hand.palm_normal,
                dt,
                blocked,
            )
            self._govern(before, dt)
            # floors whose normal the mapper released (the hand moved back out) go too
            self._floors = [
                (n, lv)
                for n, lv in self._floors
                if any(float(n @ m) > 0.99 for m in self.mapper.latched)
            ]
            ref = self._ref[0] + self.config.k * (p_world - self._ref[1])
            err = self.mapper.position - ref
            self._err_cmd.append(math.sqrt(err.dot(err)))  # np.linalg.norm's arithmetic
            self._score_actual()
            self._pending_ref = ref
        else:
            self._score_actual()
            self._pending_ref = None
        if hand is not None:
            self._hand_t = hand.t
        self._log(tick, prev_state, pointed)
        if self.fsm.state == "hold" and self.last_command is not None:
            return self.last_command  # keep the last safe command
        # Outside mapping the pose rarely changes: the last command is given again when the
        # pose is the same to the bit and the gripper the same (a Pose checks and normalises
        # its arrays, several array operations for every frame). Commands are frozen, and
        # their arrays are copies that nothing here writes to.
        mp = self.mapper
        key = (mp.position.tobytes(), mp.orientation.tobytes(), self.gripper)
        last = self.last_command
        if last is not None and key == self._command_key:
            return last
        cmd = RobotCommand(
            wrist=Pose(mp.position.copy(), mp.orientation.copy()), gripper=self.gripper
        )
        self.last_command, self._command_key = cmd, key
        return cmd

    def _govern(self, before: tuple[FloatArray, FloatArray], dt: float) -> None:
        """A non-finite step never reaches the robot (counted; the command stays where it
        was); a finite one is limited by the clearance to what the robot knows is there."""
        mp = self.mapper
        # on floats: np.all(np.isfinite(...)) twice was more than the step's arithmetic
        if not all(map(math.isfinite, mp.position.tolist() + mp.orientation.tolist())):
            self._rejected += 1
            mp.position, mp.orientation = before
            mp.anchor()  # the next finite hand sample starts a new increment
            return
        pose = self.ee_pose()
        if self._governor is not None and pose is not None:
            mp.position = self._governor.limit_step(before[0], mp.position, pose[0], dt)

    def _score_actual(self) -> None:
        # the robot's pose now results from the previous tick's command: compare it with the
        # reference of that tick (seed 004 Fig. 14 compares the arm's path with the hand's)
        if self._pending_ref is None:
            return
        pose = self.ee_pose()
        if pose is not None:
            self._err_act.append(float(np.linalg.norm(pose[0] - self._pending_ref)))

    def on_selection(self, selection: Selection) -> None:
        """A confirmed object + target pair. Override (or wrap) to plan a pick and place; this
        planner reports the points (metrics and recording)."""
        self.reported.append(
            {
                "object": [round(float(x), 4) for x in selection.object_point],
                "target": [round(float(x), 4) for x in selection.target_point],
                "t_object": round(selection.t_object, 4),
                "t_target": round(selection.t_target, 4),
            }
        )

    def _log(self, tick: Tick, prev_state: str, pointed: FloatArray | None) -> None:
        rec = self.__dict__.get("_rec") or self.recorder
        if not rec.enabled:
            return
        import rerun as rr

        rec.scalar("state", float(STATES.index(self.fsm.state)))  # transitions: /grasp/fsm
        rec.log(
            "ee_target", rr.Points3D([self.mapper.position], radii=0.01, colors=[[40, 120, 255]])
        )
        if pointed is not None:
            rec.log("pointed", rr.Points3D([pointed], radii=0.008, colors=[[255, 0, 0]]))
        # a confirmed spot: a red circle that flashes three times over 1.5 s
        keep = []
        for t0, spot, kind in self._flash:
            phase = tick.t - t0
            if phase > 1.5:
                rec.log(f"confirm/{kind}", rr.Clear(recursive=False))
                continue
            keep.append((t0, spot, kind))
            on = int(phase / 0.25) % 2 == 0
            ring = spot + 0.03 * np.column_stack(
                [
                    np.cos(np.linspace(0, 2 * np.pi, 33)),
                    np.sin(np.linspace(0, 2 * np.pi, 33)),
                    np.zeros(33),
                ]
            )
            if on:
                rec.log(f"confirm/{kind}", rr.LineStrips3D([ring], colors=[[255, 0, 0]]))
            else:
                rec.log(f"confirm/{kind}", rr.Clear(recursive=False))
        self._flash = keep

    def done(self) -> bool:
        return self.config.max_ticks is not None and self._ticks >= self.config.max_ticks

    def metrics(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "state": self.fsm.state,
            "transitions": [t.as_dict() for t in self.fsm.transitions[:500]],
            "n_transitions": sum(1 for t in self.fsm.transitions if t.kind == "state"),
            "selections": self.reported,
            "clipped_steps": self.mapper.clipped_steps,
            "force_limited_steps": self._force_blocks,
            "max_contact_force_n": self._max_force,
            "rejected_commands": self._rejected,
        }
        if self._governor is not None:
            out.update(self._governor.metrics())
        for name, errs in (("command", self._err_cmd), ("arm", self._err_act)):
            if errs:
                e = np.asarray(errs)
                out[f"tracking_{name}_rms_m"] = float(np.sqrt(np.mean(e**2)))
                out[f"tracking_{name}_max_m"] = float(e.max())
                out[f"tracking_{name}_samples"] = int(len(e))
        return out
