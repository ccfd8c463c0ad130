"""``subspace``: seed 000's sparse control, a 2D cursor driving a many-jointed hand.

Each cursor event ``z`` (control-space coordinates) becomes joint targets::

    Q    = [retarget(x) for x in X_fit]     # once: fingertip IK of every training pose
    q    = embedder.to_pose(z, values=Q)    # the embedder's blend of them (interpolate: joints)
    #  or  retarget(embedder.to_pose(z))    # the blended pose retargeted (interpolate: poses,
    #                                       # and always in a pinch task)
    q_s  = low_pass(q, smoothing_s)         # first-order filter: no step from a jittery cursor
    q_c  = rate_limit(q_s, max_joint_speed) # no violent pose change from a small cursor move

The user controls only the fingers. The wrist is placed by the current :class:`Task`: a
minimum-jerk transit to the approach pose, a straight approach to the grasp pose, and, once the
grasp condition holds (enough fingers touching the object with enough force for ``settle_s``),
a lift and a hold; the robot's grasp monitor decides success (lifted, held, no slip). Tasks run
one after the other, each in a freshly reset scene; the planner is done after the last.

Click mode (``mode: click``, the seed's interface): only clicked cursor events set the target.

What the person sees goes out through ``tick.info['grasp']`` (task, phase, the named poses to
aim for), which the input device receives in ``feedback(tick)``: the simulated user reads its
instructions there, the mouse window shows them.
"""

from __future__ import annotations

import math
import time
from typing import Any, Literal, cast

import numpy as np
from pydantic import Field, model_validator

from sparsectl.geometry import quat_from_rpy, quat_to_matrix
from sparsectl.plugin import GraspPlanner, PluginConfig, Tick
from sparsectl.plugins.grasp.subspace.retarget import make_retargeter
from sparsectl.plugins.grasp.subspace.tasks import (
    DEFAULT_TASKS,
    Task,
    enclosure_point,
    named_control_point,
    named_frames,
    named_pose,
)
from sparsectl.recording import label_colour
from sparsectl.types import CursorEvent, FloatArray, Pose, RobotCommand

__all__ = ["SubspacePlanner", "min_jerk", "slerp", "PHASES"]

PHASES = ("transit", "approach", "grasp", "lift", "hold", "over")
_PLANNER_CURSOR_RGB = np.array([[255, 0, 0]], np.uint8)
_ROBOT_RGB = np.array([[0, 160, 255]], np.uint8)
FINGER_NAMES = ("thumb", "index", "middle", "ring")


def min_jerk(s: float) -> float:
    """Minimum-jerk time scaling on [0, 1]: 10 s^3 - 15 s^4 + 6 s^5."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def slerp(q0: FloatArray, q1: FloatArray, s: float) -> FloatArray:
    """Spherical interpolation of unit quaternions (x, y, z, w), shortest way round."""
    a = np.asarray(q0, float)
    b = np.asarray(q1, float)
    d = float(a @ b)
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        out = a + s * (b - a)
        return np.asarray(out / np.linalg.norm(out), float)
    th = math.acos(min(d, 1.0))
    out = (math.sin((1 - s) * th) * a + math.sin(s * th) * b) / math.sin(th)
    return np.asarray(out, float)


class SubspacePlanner(GraspPlanner[Any]):
    """Cursor in a learned 2D subspace -> hand joint targets; tasks place the wrist."""

    consumes = (CursorEvent,)
    requires = ("robot", "embedder")

    class Config(PluginConfig):
        type: Literal["subspace"] = "subspace"
        mode: Literal["continuous", "click"] = Field(
            "continuous",
            description="'continuous': every cursor move drives the hand; 'click': only clicks "
            "set the target (seed 000's interface).",
        )
        tasks: list[Task] = Field(
            default_factory=lambda: [t.model_copy(deep=True) for t in DEFAULT_TASKS],
            description="Trials in order (default: seed 000's bottle power grasp and eraser "
            "precision grasp).",
        )
        interpolate: Literal["joints", "poses"] = Field(
            "joints",
            description="'joints': every training pose is retargeted once, and a cursor point "
            "gets the embedder's to_pose blend (nearest, barycentric or kernel weights) of "
            "those joint angles; 'poses': the blend of the training poses is retargeted (the "
            "IK's curvature then steepens a blend between unlike poses: its p99 joint jump "
            "over the control space was 1.4x the 'joints' one).",
        )
        smoothing_s: float = Field(
            0.06, ge=0.0, le=2.0, description="Time constant of the joint-target low-pass (s)."
        )
        max_joint_speed: float = Field(
            2.5, gt=0.0, le=50.0, description="Rate limit of every joint target (rad/s)."
        )
        retarget_factor: float = Field(
            1.5, gt=0.1, le=5.0, description="Robot / human hand size (seed 000: about 1.5)."
        )
        pinch_closed: float = Field(
            0.042,
            gt=0,
            le=0.2,
            description="Human thumb-index tip distance (m) at which the pinch is fully kept.",
        )
        pinch_open: float = Field(
            0.065, gt=0, le=0.3, description="Distance (m) above which no pinch is kept."
        )
        contact_gap: float = Field(
            0.034,
            ge=0,
            le=0.1,
            description="Human tip distance when the pads touch (m): the markers sit on nails.",
        )
        human_knuckles: list[tuple[float, float, float]] | None = Field(
            None,
            description="Human knuckles (thumb CMC, index/middle/ring MCP) in the data's hand "
            "frame (m), for calibrating each finger's reach; null: the synthetic hand model's. "
            "Set calibrate false for data in another frame without knowing them.",
        )
        calibrate: bool = Field(
            True,
            description="Rescale each finger's reach from the training data's range onto the "
            "robot finger's (else the tips are only scaled by retarget_factor).",
        )
        squeeze_rad: float = Field(
            0.45,
            ge=0.0,
            le=1.0,
            description="Grip reflex: once the grasp condition holds (lift and hold), the "
            "flexion targets of the task's fingers go this much (rad) beyond the user's pose, "
            "as prosthetic hands' automatic grip control does; 0 turns it off.",
        )
        reset_between_tasks: bool = Field(
            True, description="Reset the robot and its scene before every task but the first."
        )
        record_every: int = Field(
            4, ge=1, le=1000, description="Log the cursor/pose trail every this many ticks."
        )

        @model_validator(mode="after")
        def _check(self) -> SubspacePlanner.Config:
            if self.pinch_open <= self.pinch_closed:
                raise ValueError(
                    f"pinch_open ({self.pinch_open}) must be larger than pinch_closed "
                    f"({self.pinch_closed})"
                )
            names = [t.name for t in self.tasks]
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise ValueError(f"task names must be unique, repeated: {', '.join(dup)}")
            return self

    # ------------------------------------------------------------------ lifecycle

    def open(self) -> SubspacePlanner:
        super().open()
        cfg = self.config
        robot, embedder = self.context.get("robot"), self.context.get("embedder")
        if robot is None or embedder is None:
            raise ValueError("the subspace planner needs a robot and a fitted embedder")
        # Any: plugins of other families, used through their duck-typed extras (ik, monitors)
        self.robot: Any = robot
        self.embedder: Any = embedder
        self.data = self.context.get("data")
        X = getattr(self.embedder, "X_fit_", None)
        if X is not None:
            n_feat = int(np.asarray(X).shape[1])
        else:
            n_feat = int(np.asarray(self.embedder.to_pose(np.zeros(2))).shape[-1])
        self.retarget: Any = make_retargeter(
            self.robot,
            n_feat,
            **(
                {
                    "factor": cfg.retarget_factor,
                    "pinch_closed": cfg.pinch_closed,
                    "pinch_open": cfg.pinch_open,
                    "contact_gap": cfg.contact_gap,
                }
                if n_feat == 12 and getattr(self.robot, "ik", None) is not None
                else {}
            ),
        )
        if cfg.calibrate and hasattr(self.retarget, "calibrate") and X is not None:
            self.retarget.calibrate(np.asarray(X, float), self._human_knuckles())
        if hasattr(self.retarget, "pinch_points"):
            self.retarget.pinch_points()  # now, not on the first pinch inside the loop
        self._k = -1  # no task yet
        self._joints_of_poses: FloatArray | None = None
        self._joint_table()  # now, not inside the loop
        self._logged_ticks = 0
        self._q_logged: FloatArray | None = None
        emb_pts = getattr(self.embedder, "embedding_", None)
        if emb_pts is not None and len(emb_pts):
            # warm the embedder's lazy structures (hull, trees) before the loop measures latency
            self.joint_targets_for(np.asarray(emb_pts, float).mean(axis=0))
        self._grasp_points: dict[tuple[str, str], FloatArray] = {}
        self._enclosed: dict[str, float] = {}
        self._check_tasks()
        self._lat: list[float] = []
        self._q_raw: FloatArray | None = None
        self._q_smooth: FloatArray | None = None
        self._q_cmd: FloatArray | None = None
        self._z: FloatArray | None = None
        self._events = 0
        self._resets = 0
        self._jumps: list[float] = []
        self.results: list[dict[str, Any]] = []
        self._all_done = False
        self._wrist_path: dict[str, Any] | None = None
        self.monitor: Any = None
        self._log_embedding()
        self._start_task(0, 0.0)
        return self

    def _human_knuckles(self) -> FloatArray:
        kn = self.config.human_knuckles
        if kn is not None:
            if len(kn) != 4:
                raise ValueError("human_knuckles needs 4 points: thumb, index, middle, ring")
            return np.asarray(kn, float)
        from sparsectl.plugins.datasets.hand_model import HAND_DIGITS

        return np.array([HAND_DIGITS[d].base for d in FINGER_NAMES], float)

    def _open_q(self, task: Task) -> FloatArray:
        if task.approach.hand == "pinch-open":
            return self._pinch_open_q(task)
        names = list(getattr(self.robot, "joint_names", ()))
        q = np.zeros(len(names))
        for name, value in task.approach.open_joints.items():
            if name not in names:
                raise ValueError(f"task {task.name!r}: open_joints names unknown joint {name!r}")
            q[names.index(name)] = value
        if task.approach.thumb == "target" and self.data is not None:
            key = (task.name, "open")
            if key not in self._grasp_points:
                qt = self.retarget(named_pose(self.embedder, self.data, task.target))
                thumb = [i for i, n in enumerate(names) if n.startswith("thumb")]
                q[thumb] = qt[thumb]
                self._grasp_points[key] = q.copy()
            q = self._grasp_points[key].copy()
        lim = np.asarray(self.robot.joint_limits, float)
        return np.clip(q, lim[:, 0], lim[:, 1])

    def _squeeze(self, task: Task) -> float:
        return self.config.squeeze_rad if task.squeeze_rad is None else task.squeeze_rad

    def _squeezed(self, task: Task, q: FloatArray) -> FloatArray:
        """The user's joint targets with the task's fingers flexed ``squeeze_rad`` further."""
        names = list(getattr(self.robot, "joint_names", ()))
        out = q.copy()
        for k, name in enumerate(names):
            finger, _, joint = name.partition("_")
            if finger in task.success.fingers and joint in ("prox", "mid"):
                out[k] += self._squeeze(task)
        lim = np.asarray(self.robot.joint_limits, float)
        return np.clip(out, lim[:, 0], lim[:, 1])

    def _pinch_open_q(self, task: Task) -> FloatArray:
        """The task's target pose with the thumb and index tips ``open_gap`` apart."""
        key = (task.name, "pinch-open")
        if key not in self._grasp_points:
            rt = self.retarget
            if self.data is None or not hasattr(rt, "targets"):
                raise ValueError(
                    f"task {task.name!r}: hand 'pinch-open' needs data and fingertip retargeting"
                )
            t = rt.targets(named_pose(self.embedder, self.data, task.target))
            mid = 0.5 * (t[0] + t[1])
            axis = np.array([1.0, 0.0, 0.0])  # the hand's thumb-index opposition axis
            half = 0.5 * task.approach.open_gap
            t[0], t[1] = mid - axis * half, mid + axis * half
            q, _ = rt.solve(t)
            self._grasp_points[key] = q
        return self._grasp_points[key].copy()

    def _check_tasks(self) -> None:
        """Fail before the loop when a task names an unknown object or pose."""
        scene = getattr(self.robot, "scene", None)
        bodies = getattr(scene, "bodies", None)
        for task in self.config.tasks:
            if bodies is not None and task.object not in bodies:
                raise ValueError(
                    f"task {task.name!r}: the robot's scene has no object {task.object!r} "
                    f"(has: {', '.join(b for b in bodies if b not in ('floor', 'table'))}); "
                    "add it under robot.scene.objects"
                )
            if self.data is not None:
                for name in (task.preshape, task.target):
                    if name is not None:
                        named_frames(self.data, name)

    # ------------------------------------------------------------------ tasks

    @property
    def task(self) -> Task | None:
        """The current task (None when every task is over)."""
        tasks = self.config.tasks
        return tasks[self._k] if 0 <= self._k < len(tasks) else None

    def _grasp_point(self, task: Task) -> FloatArray:
        wp = task.wrist.grasp_point
        if not isinstance(wp, str):
            return np.asarray(wp, float)
        key = (task.name, wp)
        if key in self._grasp_points:
            return self._grasp_points[key]
        ik = getattr(self.robot, "ik", None)
        if ik is None or self.data is None:
            raise ValueError(
                f"task {task.name!r}: grasp_point {wp!r} needs a robot with fingertip IK and data"
            )
        q = self.retarget(
            named_pose(self.embedder, self.data, task.target), pinch_weight=self._pinch_weight(task)
        )
        if wp == "pinch":
            tips = ik.forward(q)
            rows = [FINGER_NAMES.index(f) for f in task.success.fingers]
            point = np.asarray(tips[rows].mean(axis=0), float)
        else:
            point, free = enclosure_point(self.robot, q)
            self._enclosed[task.name] = free
        self._grasp_points[key] = point
        return point

    def _start_task(self, k: int, t: float, *, again: bool = False) -> None:
        """Start task ``k`` at ``t``; ``again``: the same task over, at the person's request
        (the robot and its scene are reset whatever ``reset_between_tasks`` says)."""
        tasks = self.config.tasks
        self._k = k
        if k >= len(tasks):
            self._all_done = True
            self._phase = "over"
            return
        task = tasks[k]
        robot = self.robot
        if again or (k > 0 and self.config.reset_between_tasks):
            if hasattr(robot, "reset"):
                robot.reset()
            self._q_cmd = self._q_smooth = None
        self._t0 = t
        self._phase_t0 = t
        self._phase = "transit"
        self._settle = 0.0
        self._grasp_t: float | None = None
        self._lifted_z: float | None = None
        self._forces_max = 0.0
        self.monitor = None
        if hasattr(robot, "monitor_grasp"):
            mon = robot.monitor_grasp(task.object)
            mon.lift_m, mon.hold_s, mon.slip_m = (
                task.success.lift_m,
                task.success.hold_s,
                task.success.slip_m,
            )
            self.monitor = mon
        self._wrist_path = self._plan_wrist(task)
        self.recorder.text("log", f"task {task.name}: grasp {task.object} ({task.target})")

    def _plan_wrist(self, task: Task) -> dict[str, Any] | None:
        robot = self.robot
        start = getattr(robot, "wrist_target", None)
        scene = getattr(robot, "scene", None)
        if start is None or scene is None:
            return None  # a robot without a commanded wrist: fingers only
        obj_pos, _ = scene.pose(task.object)
        quat = quat_from_rpy(task.wrist.rpy)
        rot = quat_to_matrix(quat)
        point = self._grasp_point(task) + np.asarray(task.wrist.offset, float)
        grasp = obj_pos - rot @ point
        approach = grasp + np.asarray(task.wrist.approach, float)
        p0 = np.asarray(start.position, float)
        height = max(p0[2], approach[2], grasp[2] + task.wrist.clearance)
        pts = np.array([p0, [p0[0], p0[1], height], [approach[0], approach[1], height], approach])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        return {
            "points": pts,
            "cum": np.concatenate([[0.0], np.cumsum(seg)]),
            "start": p0,
            "start_q": np.asarray(start.orientation, float),
            "approach": approach,
            "grasp": grasp,
            "quat": quat,
        }

    def _wrist(self, t: float) -> Pose | None:
        path = self._wrist_path
        task = self.task
        if path is None or task is None:
            return None
        el = t - self._phase_t0
        if self._phase == "transit":
            s = min_jerk(el / task.wrist.transit_s)
            return Pose(
                _along(path["points"], path["cum"], s), slerp(path["start_q"], path["quat"], s)
            )
        if self._phase == "approach":
            s = min_jerk(el / task.wrist.approach_s)
            return Pose(path["approach"] + s * (path["grasp"] - path["approach"]), path["quat"])
        if self._phase in ("lift", "hold"):
            grip = task.success.grip_s  # the grip reflex closes before the wrist rises
            s = (
                min_jerk(max(el - grip, 0.0) / task.success.lift_s)
                if self._phase == "lift"
                else 1.0
            )
            up = np.array([0.0, 0.0, task.success.lift_height * s])
            return Pose(path["grasp"] + up, path["quat"])
        return Pose(path["grasp"], path["quat"])

    def _object_contacts(self, label: str) -> tuple[set[str], float]:
        contacts = getattr(self.robot, "contacts", None)
        if contacts is None:
            return set(), 0.0
        fingers: set[str] = set()
        force = 0.0
        for c in contacts():
            if c["other"] != label:
                continue
            finger = str(c["link"]).split("_")[0]
            if finger in FINGER_NAMES:
                fingers.add(finger)
            force += float(c["force"])
        return fingers, force

    def _advance(self, tick: Tick) -> None:
        """Move the task's phase machine on by one tick."""
        task = self.task
        if task is None:
            return
        t = tick.t
        el = t - self._phase_t0
        outcome: str | None = None
        if self._phase == "transit" and el >= task.wrist.transit_s:
            self._set_phase("approach", t)
        elif self._phase == "approach" and el >= task.wrist.approach_s:
            self._set_phase("grasp", t)
        elif self._phase == "grasp":
            fingers, force = self._object_contacts(task.object)
            touching = len(fingers & set(task.success.fingers))
            self._forces_max = max(self._forces_max, force)
            # contacts flicker from one physics step to the next: a tick without the condition
            # takes back one tick's worth instead of starting over
            if touching >= task.success.min_fingers and force >= task.success.min_force_n:
                self._settle += tick.dt
            else:
                self._settle = max(0.0, self._settle - tick.dt)
            if self._settle >= task.success.settle_s:
                self._grasp_t = t - self._t0
                self._set_phase("lift", t)
        elif self._phase == "lift" and el >= task.success.grip_s + task.success.lift_s:
            self._set_phase("hold", t)
        elif self._phase == "hold":
            mon = self.monitor
            if mon is not None and mon.success:
                outcome = "success"
            elif mon is not None and el > 0.5 and mon.max_lift > 0 and self._dropped(task):
                outcome = "dropped"
            elif mon is not None and mon.slip > mon.slip_m:
                outcome = "slipped"  # moved in the hand more than allowed: cannot succeed now
            elif mon is None and el >= task.success.hold_s:
                outcome = "held"
        if outcome is None and t - self._t0 >= task.timeout_s:
            outcome = "timeout"
        if outcome is not None:
            self._finish(task, outcome, t)

    def _dropped(self, task: Task) -> bool:
        """The object is back down and nothing holds it: the trial cannot succeed any more."""
        scene = getattr(self.robot, "scene", None)
        if scene is None or self.monitor is None:
            return False
        z = float(scene.pose(task.object)[0][2])
        fingers, _ = self._object_contacts(task.object)
        return z - self.monitor.rest_z < 0.01 and not fingers

    def _set_phase(self, phase: str, t: float) -> None:
        self._phase = phase
        self._phase_t0 = t
        if self.recorder.enabled:
            self.recorder.text("phase", f"{self.task.name if self.task else ''}: {phase}")

    def _finish(self, task: Task, outcome: str, t: float) -> None:
        mon = self.monitor.metrics() if self.monitor is not None else {}
        result = {
            "task": task.name,
            "object": task.object,
            "success": outcome in ("success", "held"),
            "outcome": outcome,
            "time_to_grasp_s": None if self._grasp_t is None else round(self._grasp_t, 4),
            "duration_s": round(t - self._t0, 4),
            "max_lift_m": mon.get("max_lift_m"),
            "slip_m": mon.get("slip_m"),
            "max_grip_force_n": round(self._forces_max, 3),
        }
        self.results.append(result)
        if self.recorder.enabled:
            self.recorder.text(
                "outcome",
                f"{task.name}: {outcome}"
                + (f" (grasped after {self._grasp_t:.2f} s)" if self._grasp_t is not None else ""),
                level="INFO" if result["success"] else "WARN",
            )
            self.recorder.scalar(f"success/{task.name}", 1.0 if result["success"] else 0.0)
        self._start_task(self._k + 1, t)

    # ------------------------------------------------------------------ the loop

    @staticmethod
    def _pinch_weight(task: Task | None) -> float | None:
        """The retargeting's pinch weight a task holds (None: from the pose itself)."""
        return 1.0 if task is not None and task.pinch else None

    def _joint_table(self) -> FloatArray | None:
        """Joint angles retargeted from every training pose (``interpolate: joints``; None for
        ``poses`` or an embedder without training poses)."""
        X = getattr(self.embedder, "X_fit_", None)
        if self.config.interpolate != "joints" or X is None:
            return None
        if self._joints_of_poses is None:
            self._joints_of_poses = np.array([self.retarget(x) for x in np.asarray(X, float)])
        return self._joints_of_poses

    def joint_targets_for(self, z: FloatArray, q0: FloatArray | None = None) -> FloatArray:
        """The unfiltered joint targets of one control point for the current task (a pinch
        task keeps the thumb and index on the pinch line): the embedder's blend of the
        retargeted training poses, or the retargeted blend of the poses (``interpolate``)."""
        z = np.asarray(z, float)
        w = self._pinch_weight(self.task)
        # a pinch task retargets the blended pose: only that keeps its thumb and index on the
        # pinch line (a blend of joint angles leaves it, and in simulated eraser pinches it
        # slipped or dropped 2 of 10 times instead of 0)
        table = self._joint_table() if w is None else None
        if table is not None:
            return cast(FloatArray, self.embedder.to_pose(z, values=table))
        return self.retarget(self.embedder.to_pose(z), q0, pinch_weight=w)

    def step(self, tick: Tick) -> RobotCommand | None:
        cfg = self.config
        z_new: CursorEvent | None = None
        for ev in tick.events:
            if isinstance(ev, CursorEvent) and ev.reset and self.task is not None:
                # the person starts the trial over (the mouse's r key)
                self._resets += 1
                self.recorder.text("log", f"task {self.task.name}: started over by the person")
                self._start_task(self._k, tick.t, again=True)
            if isinstance(ev, CursorEvent) and (cfg.mode == "continuous" or ev.click):
                z_new = ev
        if z_new is not None:
            t0 = time.perf_counter()
            self._z = z_new.z
            self._q_raw = self.joint_targets_for(z_new.z)
            self._events += 1
        task = self.task
        hold_open = (
            task is not None
            and task.approach.hand in ("open", "pinch-open")
            and self._phase in ("transit", "approach")
        )
        override = self._open_q(task) if hold_open and task else None
        if (
            override is None
            and task is not None
            and self._squeeze(task) > 0
            and self._phase in ("lift", "hold")
            and self._q_raw is not None
        ):
            override = self._squeezed(task, self._q_raw)
        q = self._filter(tick.dt, override)
        if z_new is not None:
            self._lat.append(time.perf_counter() - t0)
        self._advance(tick)
        wrist = self._wrist(tick.t)
        self._status(tick)
        if q is None and wrist is None:
            return None
        return RobotCommand(joint_targets=q, wrist=wrist)

    def _filter(self, dt: float, override: FloatArray | None = None) -> FloatArray | None:
        raw = self._q_raw if override is None else override
        if raw is None:
            return None
        if self._q_smooth is None or self._q_cmd is None:
            state = getattr(self.robot, "state", None)
            start = np.asarray(state().q, float) if state is not None else raw.copy()
            self._q_smooth = start.copy()
            self._q_cmd = start.copy()
        tau = self.config.smoothing_s
        a = 1.0 if tau <= 0 else 1.0 - math.exp(-dt / tau)
        self._q_smooth = self._q_smooth + a * (raw - self._q_smooth)
        lim = self.config.max_joint_speed * dt
        step = np.clip(self._q_smooth - self._q_cmd, -lim, lim)
        self._q_cmd = self._q_cmd + step
        self._jumps.append(float(np.abs(step).max()))
        return self._q_cmd.copy()

    def _status(self, tick: Tick) -> None:
        task = self.task
        status = {
            "task": task.name if task else None,
            "object": task.object if task else None,
            "phase": self._phase,
            "preshape": task.preshape if task else None,
            "target": task.target if task else None,
            "task_index": self._k,
            "tasks": len(self.config.tasks),
            "results": list(self.results),
        }
        tick.info["grasp"] = status
        rec = self.recorder
        if rec.enabled and tick.index % self.config.record_every == 0:
            rec.scalar("phase_index", float(PHASES.index(self._phase)))
            if self._z is not None:
                import rerun as rr

                # row(): buffered raw values, no archetype built per tick
                rec.row(
                    "/embedding/cursor",
                    rr.Points2D,
                    positions=self._z.reshape(1, 2),
                    radii=0.03,
                    colors=_PLANNER_CURSOR_RGB,
                )
                self._log_robot_in_space(rec, rr)

    def _log_robot_in_space(self, rec: Any, rr: Any) -> None:
        """The robot's pose seen from the control space (its tips as human tips), on every
        third logged tick and only when it moved since (``to_control`` is the costly part of a
        logged tick: about 0.17 ms for Isomap's out-of-sample extension)."""
        q = self._q_cmd
        self._logged_ticks += 1
        if q is None or getattr(self.robot, "ik", None) is None or self._logged_ticks % 3 != 1:
            return
        last = self._q_logged
        if last is not None and float(np.abs(q - last).max()) < 1e-3:
            return
        self._q_logged = q.copy()
        tips = self.robot.ik.forward(q) / self.config.retarget_factor
        try:
            zr = self.embedder.to_control(tips.reshape(-1))
        except ValueError:
            return
        rec.row(
            "/embedding/robot",
            rr.Points2D,
            positions=np.reshape(zr, (1, 2)),
            radii=0.025,
            colors=_ROBOT_RGB,
        )

    def done(self) -> bool:
        """True after the last task (never when there are no tasks: fingers only)."""
        return bool(self.__dict__.get("_all_done")) and bool(self.config.tasks)

    # ------------------------------------------------------------------ reports

    def _log_embedding(self) -> None:
        rec = self.recorder
        emb = getattr(self.embedder, "embedding_", None)
        if not rec.enabled or emb is None or self.data is None:
            return
        import rerun as rr

        labels = np.asarray(self.data.labels).astype(str)[np.asarray(self.data.mask, bool)]
        emb = np.asarray(emb)
        if len(labels) != len(emb):
            return
        names = sorted(set(labels.tolist()))
        for k, name in enumerate(names):
            colour = label_colour(k, len(names))
            pts = emb[labels == name]
            rec.log(
                f"/embedding/by_label/{name or 'unlabelled'}",
                rr.Points2D(pts, radii=0.012, colors=[colour]),
                static=True,
            )
        rec.log(
            "/embedding/sequence",
            rr.LineStrips2D([emb], colors=[[160, 160, 160]], radii=0.002),
            static=True,
        )
        for task in self.config.tasks:
            for name in (task.preshape, task.target):
                if name is None:
                    continue
                z = named_control_point(self.embedder, self.data, name)
                rec.log(
                    f"/embedding/targets/{name.replace('/', '_')}",
                    rr.Points2D([z], radii=0.04, labels=[name], colors=[[255, 200, 0]]),
                    static=True,
                )

    def metrics(self) -> dict[str, Any]:
        if "_lat" not in self.__dict__:
            return {}
        lat = np.asarray(self._lat) * 1e3
        out: dict[str, Any] = {
            "tasks": list(self.results),
            "success_rate": (
                round(sum(r["success"] for r in self.results) / len(self.results), 4)
                if self.results
                else None
            ),
            "cursor_events": self._events,
            "mode": self.config.mode,
            "restarts": self._resets,
        }
        if lat.size:
            out["event_to_targets_ms"] = {
                "p50": round(float(np.percentile(lat, 50)), 5),
                "p99": round(float(np.percentile(lat, 99)), 5),
                "max": round(float(lat.max()), 5),
            }
        if self._jumps:
            out["max_joint_step_rad"] = round(float(max(self._jumps)), 6)
        return out

    def summary(self) -> str | None:
        if "_lat" not in self.__dict__:
            return None
        lines = ["sparse control (subspace planner)"]
        head = f"  {'task':<20} {'object':<14} {'success':<8} {'time to grasp':>13} {'lift':>8}"
        lines.append(head)
        for r in self.results:
            ttg = "-" if r["time_to_grasp_s"] is None else f"{r['time_to_grasp_s']:.2f} s"
            lift = "-" if r["max_lift_m"] is None else f"{100 * r['max_lift_m']:.1f} cm"
            ok = "yes" if r["success"] else f"no ({r['outcome']})"
            lines.append(f"  {r['task']:<20} {r['object']:<14} {ok:<8} {ttg:>13} {lift:>8}")
        for task in self.config.tasks[len(self.results) :]:
            lines.append(f"  {task.name:<20} {task.object:<14} {'not run':<8}")
        em = {}
        try:
            em = self.embedder.metrics()
        except Exception:  # noqa: BLE001 - a report must not fail the run
            em = {}
        if em:
            facts = [
                f"{k.replace('_', ' ')} {em[k]:.4f}"
                for k in ("consistency_error", "continuity_error", "trustworthiness")
                if isinstance(em.get(k), (int, float))
            ]
            lines.append(f"  embedder {self.embedder.name()}: " + ", ".join(facts))
        m = self.metrics()
        if "event_to_targets_ms" in m:
            lines.append(f"  cursor -> joint targets: p99 {m['event_to_targets_ms']['p99']:.3f} ms")
        return "\n".join(lines)


def _along(points: FloatArray, cum: FloatArray, s: float) -> FloatArray:
    """The point at fraction ``s`` of the arc length of a polyline."""
    total = float(cum[-1])
    if total <= 0:
        return np.asarray(points[-1], float)
    d = s * total
    i = min(int(np.searchsorted(cum, d, side="right")) - 1, len(points) - 2)
    seg = max(float(cum[i + 1] - cum[i]), 1e-12)
    return np.asarray(points[i] + (d - cum[i]) / seg * (points[i + 1] - points[i]), float)
