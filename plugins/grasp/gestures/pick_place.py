"""``gesture-pick-place``: seed 004's gesture-driven pick and place (its Fig. 10b).

The person indicates, the robot does the long motions, the person fine-tunes the placing:

1. G1 points at the object, then at the target (dwell-confirmed by the ``gesture-mapping``
   state machine this planner extends). The object is the perceived one (``rgbd`` or
   ``object-pose`` estimates) nearest the pointed spot; its pose - never the simulator's truth -
   sets the grasp: the tool pointing down, turned so the jaws close across the object's box.
2. The arm plans to ``approach_m`` above it with the PRM (:mod:`.prm`; obstacles from
   perception's boxes and the table), descends in a straight line, closes the gripper, lifts.
3. It plans to ``carry_height_m`` (10 cm in the seed) above the target, the object attached to
   the tool in the planning world so that it too keeps clear of the obstacles.
4. The person's fist (G2) enters mapping: the hand's motion moves the tool (Eqs. 11-17, the
   10 N contact-force limit) for the final placement; the open hand (G4) releases.
5. The arm retreats straight up by ``retreat_m``; the run ends.

No hand (G21) pauses an autonomous motion (the arm holds) until the hand is back. An object not
found at the pointed spot, an unreachable target or no collision-free path are reported (the
arm holds and the person can indicate again). ``metrics()`` has the phases, each plan, the
share of the tool's path the robot did by itself and the share the person mapped, and - scored
against the simulator's truth only there - whether the object ended within 2 cm of the target,
upright.
"""

from __future__ import annotations

import math
import typing
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugin import Tick
from sparsectl.plugins.grasp.gestures.fsm import Selection
from sparsectl.plugins.grasp.gestures.mapping import GestureMapping
from sparsectl.plugins.grasp.roadmap.planner import (
    ArmMotion,
    PRMSettings,
    down_rotation,
    perceived_obstacles,
)
from sparsectl.types import HandFrameEvent, RobotCommand

__all__ = ["GesturePickPlace", "pointing_offset", "yaw_of"]

PHASES = (
    "idle",
    "to_pregrasp",
    "approach",
    "close",
    "lift",
    "carry",
    "await_mapping",
    "mapping",
    "release",
    "retreat",
    "done",
)


def yaw_of(rot: np.ndarray) -> float:
    """Rotation about the vertical of a frame's x axis (rad)."""
    return float(math.atan2(rot[1, 0], rot[0, 0]))


def pointing_offset(
    world_xy: tuple[float, float],
    pitch_deg: float = -30.0,
    calibration: Any = None,
    table_z: float = 0.72,
) -> tuple[float, float, float]:
    """The palm offset (mm, Leap frame) of a synthetic G1 segment that points at a table spot.

    The synthetic hand (:mod:`sparsectl.plugins.inputs.leap.synth`, no noise) at ``pitch_deg``
    points at some spot; the ray's direction does not depend on the palm position, so shifting
    the palm in the horizontal Leap plane by the spot's error moves the spot onto the target.
    """
    from sparsectl.plugins.grasp.gestures.geometry import LeapCalibration, point_on_plane
    from sparsectl.plugins.inputs.leap.synth import Segment, SynthConfig, SyntheticLeap

    cal = calibration or LeapCalibration()
    cfg = SynthConfig(
        script=[Segment(gesture="G1", duration_s=1.0, pitch_deg=pitch_deg)],
        jitter_mm=(0.0, 0.0, 0.0),
        point_noise_mm=0.0,
        drop_prob=0.0,
        angle_noise_deg=0.0,
        transition_s=0.0,
    )
    sample = SyntheticLeap(cfg, np.random.default_rng(0)).sample(0)
    assert sample.frame is not None
    hand = sample.frame.hands[0]
    tip, dip = np.asarray(hand.joints[1, 4]), np.asarray(hand.joints[1, 3])
    spot = point_on_plane(cal.point(tip), cal.vector(tip - dip), np.array([0, 0, 1.0]), table_z, 10)
    if spot is None:
        raise ValueError(f"a hand pitched {pitch_deg} deg does not point at the table")
    err_world = np.array([world_xy[0] - spot[0], world_xy[1] - spot[1], 0.0])
    shift = cal.R.T @ err_world / cal.scale  # back into the Leap frame
    return (round(float(shift[0] * 1e3), 1), 0.0, round(float(shift[2] * 1e3), 1))


class GesturePickPlace(GestureMapping):
    """Seed 004's pick and place: indicate, autonomous PRM motions, mapped placing."""

    @classmethod
    def views(cls, config: Any) -> list[Any]:
        """The mapping's views, the planned paths in the Scene and the procedure's phases."""
        from sparsectl.blueprint import scene, state

        return [*super().views(config), scene("plan/**"), state("Phases", "phase")]

    requires: ClassVar[tuple[str, ...]] = ("robot", "perception", "kinematics", "scene")
    _max_force: float
    _force_blocks: int

    class Config(GestureMapping.Config):
        type: Literal["gesture-pick-place"] = "gesture-pick-place"  # type: ignore[assignment]
        planning: PRMSettings = Field(default_factory=PRMSettings, description="Roadmap settings.")
        approach_m: float = Field(0.10, ge=0.02, le=0.4, description="Pre-grasp height (m).")
        carry_height_m: float = Field(
            0.10, ge=0.0, le=0.4, description="Object bottom above the target when carried (m)."
        )
        lift_m: float = Field(0.10, ge=0.0, le=0.4, description="Lift after grasping (m).")
        retreat_m: float = Field(0.10, ge=0.0, le=0.4, description="Retreat after release (m).")
        select_radius: float = Field(
            0.08, gt=0, le=0.5, description="Largest distance of a perceived object to the spot."
        )
        grasp_wait_s: float = Field(1.2, gt=0, le=10, description="Time the jaws get to close.")
        release_wait_s: float = Field(0.8, gt=0, le=10, description="Time the jaws get to open.")
        body_clearance: float = Field(
            0.025,
            ge=0,
            le=0.2,
            description="The tool centre stays at most this far below the object's top (the "
            "at most at its centre (the gripper body must clear the top).",
        )
        obstacles: Literal["perception", "scene"] = Field(
            "perception", description="Obstacles from perception's boxes, or the known scene."
        )
        tool_link: str = Field("tcp", description="The robot's tool link.")
        hand_hold_s: float = Field(
            0.1,
            ge=0,
            le=1,
            description="A tick without a new hand frame reuses the last one this long (s).",
        )
        intended_target: tuple[float, float] | None = Field(
            None, description="Where the script meant to point (m, world x y); scoring only."
        )

    @property
    def pick_config(self) -> GesturePickPlace.Config:
        """``self.config`` typed as this subclass's config (the base class types it as its own)."""
        return typing.cast(GesturePickPlace.Config, self.config)

    def _setup(self) -> None:
        super()._setup()
        self.phase = "idle"
        self.phases: list[dict[str, Any]] = []
        self.plans: list[dict[str, Any]] = []
        self.failures: list[str] = []
        self._pending: Selection | None = None
        self._motion: ArmMotion | None = None
        self._traj: Any = None
        self._clock = 0.0
        self._phase_t = 0.0
        self._stroke = 0.0425
        self._auto_m = 0.0
        self._mapped_m = 0.0
        self._prev_tcp: np.ndarray | None = None
        self._object: dict[str, Any] | None = None
        self._label: str | None = None
        self._target: np.ndarray | None = None
        self._hold_ticks = 0
        self._last_hand: HandFrameEvent | None = None
        self._wrench0: np.ndarray | None = None

    def close(self) -> None:
        # the outcome needs the robot's scene: score it now (the robot closes after us)
        if self.__dict__.get("_label") is not None:
            try:
                self._outcome = self.outcome()
            except Exception:  # noqa: BLE001 - a closed physics client: keep the last outcome
                pass
        motion = self.__dict__.pop("_motion", None)
        if motion is not None:
            motion.close()

    # ------------------------------------------------------------------ helpers

    def on_selection(self, selection: Selection) -> None:
        super().on_selection(selection)
        if self.phase in ("idle",):
            self._pending = selection

    def _go(self, t: float, phase: str, why: str = "") -> None:
        self.phases.append({"t": round(t, 4), "from": self.phase, "to": phase, "why": why})
        self.recorder.text("phase", f"{self.phase} -> {phase}" + (f" ({why})" if why else ""))
        self.phase = phase
        self._phase_t = t
        self._traj = None
        self._clock = 0.0

    def _fail(self, t: float, why: str) -> None:
        self.failures.append(why)
        self._sync_mapper()
        self._go(t, "idle", why)

    def _tcp(self) -> tuple[np.ndarray, np.ndarray]:
        pos, rot = self.context["robot"].link_pose(self.pick_config.tool_link)
        return np.asarray(pos), np.asarray(rot)

    def _sync_mapper(self) -> None:
        from sparsectl.geometry import matrix_to_quat

        pos, rot = self._tcp()
        self.mapper.position = pos.copy()
        self.mapper.orientation = matrix_to_quat(rot)
        self.mapper.anchor()
        self._ref = None

    def _q_now(self) -> np.ndarray:
        return np.asarray(self.context["robot"].targets, float)

    def _command(self, q_arm: np.ndarray) -> RobotCommand:
        assert self._motion is not None
        q = self._motion.full(q_arm, self._q_now())
        q[-1] = self._stroke
        return RobotCommand(joint_targets=q)

    def _start_traj(self, t: float, res: Any, traj: Any, what: str) -> bool:
        self.plans.append({"what": what, **res.summary()})
        self.recorder.text("plan", f"{what}: {res.summary()}")
        if traj is None:
            self._fail(t, f"{what}: {res.status}")
            return False
        self._traj = traj
        self._clock = 0.0
        self._log_plan(res)
        return True

    def _line(
        self, t: float, start: np.ndarray, end: np.ndarray, rot: np.ndarray, what: str
    ) -> bool:
        """A straight tool motion (IK along the line, collision-checked), timed."""
        from sparsectl.plugins.grasp.roadmap.core import PlanResult, Trajectory

        motion = self._motion
        assert motion is not None
        n = max(2, int(math.ceil(float(np.linalg.norm(end - start)) / 0.01)))
        q = np.asarray(self._q_now())[motion.idx]
        path = [q]
        for s in np.linspace(0, 1, n + 1)[1:]:
            qs = motion.ik(start + s * (end - start), rot, path[-1], iterations=60)
            if qs is None:
                return self._start_traj(t, PlanResult("line unreachable"), None, what)
            path.append(qs)
        arr = np.array(path)
        for a, b in zip(arr, arr[1:], strict=False):
            if not motion.world.segment_free(a, b, motion.settings.resolution):
                return self._start_traj(t, PlanResult("line in collision"), None, what)
        res = PlanResult("ok", path=arr, raw_path=arr)
        return self._start_traj(t, res, Trajectory(arr, motion.vmax, motion.amax), what)

    # ------------------------------------------------------------------ the pick

    def _choose_object(self, tick: Tick, spot: np.ndarray) -> dict[str, Any] | None:
        best, best_d = None, self.pick_config.select_radius
        for est in tick.estimates:
            d = float(np.linalg.norm(np.asarray(est.pose.position)[:2] - spot[:2]))
            if d <= best_d:
                best, best_d = est, d
        if best is None:
            return None
        from sparsectl.geometry import quat_to_matrix

        center = np.asarray(best.pose.position, float)
        rot = quat_to_matrix(best.pose.orientation)
        extents = None
        perception = self.context.get("perception")
        for box in getattr(perception, "boxes", lambda: [])():
            if np.linalg.norm(box.center - center) < 0.01:
                extents, rot = np.asarray(box.extents), np.asarray(box.rotation)
        if extents is None:  # no box: a 5 cm cube standing on the table
            extents = np.array([0.05, 0.05, 2 * (center[2] - self.table_height())])
        return {"name": best.name, "center": center, "rotation": rot, "extents": extents}

    def _start_pick(self, tick: Tick, sel: Selection) -> None:
        robot = self.context["robot"]
        obj = self._choose_object(tick, np.asarray(sel.object_point))
        if obj is None:
            self._fail(tick.t, "no object perceived at the pointed spot")
            return
        self._object = obj
        self._target = np.asarray(sel.target_point, float)
        # scoring only: which true scene object is it (nearest to the perceived centre)
        labels = [k for k in robot.scene.bodies if k not in ("floor", "table")]
        if labels:
            dist = [float(np.linalg.norm(robot.scene.pose(k)[0] - obj["center"])) for k in labels]
            self._label = labels[int(np.argmin(dist))]
        from sparsectl.plugins.grasp.roadmap.core import obstacles_from_scene

        if self._motion is not None:
            self._motion.close()
        table = [o for o in obstacles_from_scene(robot.scene) if o.label == "table"]
        if self.pick_config.obstacles == "scene":
            obstacles = [
                o for o in obstacles_from_scene(robot.scene) if o.label not in (self._label,)
            ]
        else:
            obstacles = table + perceived_obstacles(self.context.get("perception"), obj["center"])
        self._motion = ArmMotion(
            robot, self.pick_config.planning, obstacles, self.rng, self.pick_config.tool_link
        )
        ext, rot, center = obj["extents"], obj["rotation"], obj["center"]
        # the jaws (tool x) close across the narrower horizontal side of the box
        axis = rot[:, 0] if ext[0] <= ext[1] else rot[:, 1]
        yaw = math.atan2(axis[1], axis[0])
        # of the two equivalent yaws (a half turn apart) the one nearest the tool's now
        _, tool_rot = self._tcp()
        now = yaw_of(tool_rot)
        yaw = min((yaw, yaw + math.pi), key=lambda a: abs(math.remainder(a - now, 2 * math.pi)))
        yaw = math.remainder(yaw, 2 * math.pi)
        top, bottom = center[2] + ext[2] / 2, center[2] - ext[2] / 2
        # as low as possible (the centre) while the gripper body clears the top, and the jaw tips
        # (1.5 cm below the tool centre) stay above the table
        self._grasp_z = float(max(center[2], top - self.pick_config.body_clearance, bottom + 0.02))
        self._grasp_rot = down_rotation(yaw)
        self._grasp = np.array([center[0], center[1], self._grasp_z])
        self._pregrasp = self._grasp + [0.0, 0.0, self.pick_config.approach_m]
        self._go(tick.t, "to_pregrasp", f"object {obj['name']} at {np.round(center, 3).tolist()}")
        q = self._q_now()[self._motion.idx]
        res, traj = self._motion.plan_to(self._pregrasp, self._grasp_rot, q)
        self._start_traj(tick.t, res, traj, "to object")

    # ------------------------------------------------------------------ the loop

    def step(self, tick: Tick) -> RobotCommand | None:
        # A loop tick without a new hand frame (the 60 Hz stream and loop drift, frames drop)
        # repeats the last frame for up to ``hand_hold_s``: gesture-mapping would otherwise
        # see no pointed spot that tick and restart the dwell, so a confirmation needed 60
        # consecutive ticks with a frame each.
        hands = [e for e in tick.events if isinstance(e, HandFrameEvent)]
        if hands:
            self._last_hand = hands[-1]
        elif (
            self._last_hand is not None
            and tick.t - self._last_hand.t <= self.pick_config.hand_hold_s
        ):
            tick = Tick(
                tick.index,
                tick.t,
                tick.dt,
                [*tick.events, self._last_hand],
                tick.state,
                tick.estimates,
                tick.info,
            )
        mapped = super().step(tick)  # gestures, the mode FSM, selections, the mapping itself
        robot = self.context.get("robot")
        if robot is None or tick.state is None:
            return mapped
        tcp, _ = self._tcp()
        if self._prev_tcp is not None:
            d = float(np.linalg.norm(tcp - self._prev_tcp))
            if self.phase == "mapping":
                self._mapped_m += d
            elif self.phase != "idle":
                self._auto_m += d
        self._prev_tcp = tcp
        if self.phase == "idle":
            if self._pending is not None:
                sel, self._pending = self._pending, None
                self._start_pick(tick, sel)
            if self.phase == "idle":
                return mapped if self.fsm.state == "mapping" or self.gripper is not None else None
        paused = self.fsm.state == "hold"
        self._hold_ticks += int(paused)
        return self._advance(tick, paused, mapped)

    def _advance(
        self, tick: Tick, paused: bool, mapped: RobotCommand | None
    ) -> RobotCommand | None:
        cfg = self.pick_config
        t = tick.t
        motion = self._motion
        if self._traj is not None:
            assert motion is not None
            if not paused:
                self._clock = motion.paced_clock(
                    self._traj, self._clock, tick.dt, self._governor, self._tcp()[0]
                )
            cmd = self._command(self._traj(self._clock))
            if self._clock < self._traj.duration + 0.3:
                return cmd
            self._traj = None
            self._next(t)
            return cmd
        if self.phase == "close":
            q = self._hold_q.copy()
            q[-1] = self._stroke  # the jaws close (the gripper caps the squeeze at 10 N)
            if t - self._phase_t < cfg.grasp_wait_s:
                return RobotCommand(joint_targets=q)
            contacts = tick.state.contacts if tick.state is not None else {}
            if not (contacts.get("jaw_left", 0) and contacts.get("jaw_right", 0)):
                self._stroke = 0.0425
                self._fail(t, "grasp failed: the jaws hold nothing")
                q[-1] = self._stroke  # open again and hold there
                return RobotCommand(joint_targets=q)
            self._attach()
            self._go(t, "lift")
            self._line(t, self._grasp, self._grasp + [0, 0, cfg.lift_m], self._grasp_rot, "lift")
            return RobotCommand(joint_targets=q)
        if self.phase == "await_mapping":
            if self.fsm.state == "mapping":
                self._sync_mapper()
                self.gripper = None
                wrench = getattr(self._robot(), "wrench", None)
                self._wrench0 = np.asarray(wrench())[:3] if callable(wrench) else None
                self._go(t, "mapping", "G2")
            return None
        if self.phase == "mapping":
            if self.gripper is not None and self.gripper > 0.01:  # G4: release
                self._stroke = self.gripper / 2
                self._go(t, "release", "G4")
                assert motion is not None
                if motion.world.attached is not None:
                    motion.world.detach()
                q = self._q_now()
                q[-1] = self._stroke
                return RobotCommand(joint_targets=q)
            return mapped if mapped is not None and mapped.wrist is not None else None
        if self.phase == "release":
            if t - self._phase_t >= cfg.release_wait_s:
                pos, rot = self._tcp()
                self._go(t, "retreat")
                self._line(t, pos, pos + [0, 0, cfg.retreat_m], rot, "retreat")
            return None
        return None

    def _next(self, t: float) -> None:
        """The phase after a finished trajectory."""
        cfg = self.pick_config
        motion = self._motion
        assert motion is not None
        if self.phase == "to_pregrasp":
            self._go(t, "approach")
            self._line(t, self._pregrasp, self._grasp, self._grasp_rot, "approach")
        elif self.phase == "approach":
            self._stroke = 0.0
            self._go(t, "close")
            self._hold_q = self._q_now()
        elif self.phase == "lift":
            assert self._target is not None and self._object is not None
            bottom_to_tcp = self._grasp_z - (
                self._object["center"][2] - self._object["extents"][2] / 2
            )
            goal = np.array(
                [
                    self._target[0],
                    self._target[1],
                    self._target[2] + bottom_to_tcp + cfg.carry_height_m,
                ]
            )
            self._carry_goal = goal
            self._go(t, "carry")
            q = self._q_now()[motion.idx]
            res, traj = motion.plan_to(goal, self._grasp_rot, q)
            self._start_traj(t, res, traj, "to target")
        elif self.phase == "carry":
            self._go(t, "await_mapping", "10 cm above the target: waiting for G2")
        elif self.phase == "retreat":
            self._go(t, "done")

    def _attach(self) -> None:
        from sparsectl.geometry import matrix_to_quat
        from sparsectl.plugins.grasp.roadmap.core import Obstacle

        assert self._motion is not None and self._object is not None
        obj = self._object
        ex, ce, qu = obj["extents"], obj["center"], matrix_to_quat(obj["rotation"])
        ob = Obstacle(
            "box",
            (float(ex[0]), float(ex[1]), float(ex[2])),
            (float(ce[0]), float(ce[1]), float(ce[2])),
            (float(qu[0]), float(qu[1]), float(qu[2]), float(qu[3])),
            "carried",
        )
        self._motion.world.attach(ob, self.pick_config.tool_link, self._q_now()[self._motion.idx])

    def _blocked_normals(self) -> list[np.ndarray]:
        """Contact-force limit while placing (seed 004: 10 N, sensed by the force sensor).

        The jaws' own squeeze on the held object is not a contact to stop at (it is at the
        limit by design); the arm's other contacts are. The held object pressing on the table
        shows as a change of the wrist force/torque sensor's force since the lift: at the limit,
        further motion down is removed.
        """
        if self.phase not in ("mapping",):
            return super()._blocked_normals()
        robot = self._robot()
        contacts = [c for c in robot.contacts() if not str(c["link"]).startswith("jaw")]
        total = float(sum(float(c["force"]) for c in contacts))
        out = [
            np.asarray(c["normal"], float) / max(1e-9, float(np.linalg.norm(c["normal"])))
            for c in contacts
            if total >= self.pick_config.force_limit_n and float(c["force"]) > 0
        ]
        wrench = getattr(robot, "wrench", None)
        if callable(wrench) and self._wrench0 is not None:
            change = float(np.linalg.norm(np.asarray(wrench())[:3] - self._wrench0))
            self._max_force = max(self._max_force, change)
            if change >= self.pick_config.force_limit_n:
                out.append(np.array([0.0, 0.0, 1.0]))
        else:
            self._max_force = max(self._max_force, total)
        self._force_blocks += int(bool(out))
        return out

    def done(self) -> bool:
        return self.phase == "done" or super().done()

    # ------------------------------------------------------------------ outcome

    def outcome(self) -> dict[str, Any]:
        """Scoring against the simulator's truth: where the object ended, upright or not."""
        robot = self.context.get("robot")
        if robot is None or self._label is None or self._target is None:
            return {}
        pos, quat = robot.scene.pose(self._label)
        from sparsectl.geometry import quat_to_matrix

        z_axis = quat_to_matrix(np.asarray(quat))[:, 2]
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, abs(float(z_axis[2]))))))
        err = float(np.linalg.norm(np.asarray(pos)[:2] - self._target[:2]))
        spec = robot.scene.specs[self._label]
        resting = abs(float(pos[2]) - (robot.scene.surface_z + spec.half_height())) < 0.01
        out: dict[str, Any] = {
            "object": self._label,
            "final_position": [round(float(x), 4) for x in pos],
            "target": [round(float(x), 4) for x in self._target],
            "error_to_indicated_m": round(err, 4),
            "tilt_deg": round(tilt, 2),
            "resting_on_table": bool(resting),
            "released": self.phase in ("release", "retreat", "done"),
        }
        if self.pick_config.intended_target is not None:
            out["error_to_intended_m"] = round(
                float(
                    np.linalg.norm(
                        np.asarray(pos)[:2] - np.asarray(self.pick_config.intended_target)
                    )
                ),
                4,
            )
        out["success"] = bool(err <= 0.02 and tilt <= 10.0 and resting and out["released"])
        return out

    def _safe_outcome(self) -> dict[str, Any]:
        try:
            return self.outcome()
        except Exception:  # noqa: BLE001 - the robot is closed: the outcome scored at close()
            return dict(self.__dict__.get("_outcome", {}))

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        total = self._auto_m + self._mapped_m
        out.update(
            phase=self.phase,
            phases=self.phases,
            plans=self.plans,
            failures=self.failures,
            autonomous_path_m=round(self._auto_m, 4),
            mapped_path_m=round(self._mapped_m, 4),
            autonomous_fraction=round(self._auto_m / total, 4) if total > 0 else None,
            paused_ticks=self._hold_ticks,
            outcome=self._safe_outcome(),
        )
        return out

    def _log_plan(self, res: Any) -> None:
        if not self.recorder.enabled or self._motion is None or res.path is None:
            return
        import rerun as rr

        motion = self._motion
        dense = []
        for a, b in zip(res.path, res.path[1:], strict=False):
            for s in np.linspace(0, 1, 8):
                dense.append(motion.tool_pose(a + s * (b - a))[0])
        self.recorder.log("plan/path", rr.LineStrips3D([dense], colors=[255, 0, 0], radii=0.003))
        nodes = [n for n in motion.prm.nodes if np.all(np.isfinite(n))]
        if nodes:
            pts = np.array([motion.tool_pose(n)[0] for n in nodes])
            self.recorder.log("plan/roadmap", rr.Points3D(pts, radii=0.004, colors=[150, 150, 255]))
