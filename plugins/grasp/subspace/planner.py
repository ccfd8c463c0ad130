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

The planner composes one collaborator per job: :class:`~.fingers.FingerTargets` and
:class:`~.fingers.JointFilter` (cursor -> joint targets), :class:`~.phases.TaskRunner` (the task
state machine), :class:`~.wrist.WristMotion` (the wrist) and :class:`~.drawing.ControlSpaceDrawing`
(Rerun); :mod:`~.extras` looks up what it uses of the robot and the embedder without declaring it.
"""

from __future__ import annotations

import time
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from sparsectl.plugin import GraspPlanner, PluginConfig, Tick
from sparsectl.plugins.grasp.roadmap.clearance import ClearanceGovernor
from sparsectl.plugins.grasp.subspace.drawing import ControlSpaceDrawing
from sparsectl.plugins.grasp.subspace.extras import FittedEmbedding, RobotExtras
from sparsectl.plugins.grasp.subspace.fingers import FingerTargets, JointFilter
from sparsectl.plugins.grasp.subspace.phases import PHASES, TaskRunner
from sparsectl.plugins.grasp.subspace.tasks import DEFAULT_TASKS, Task
from sparsectl.plugins.grasp.subspace.wrist import WristMotion, min_jerk, slerp
from sparsectl.types import CursorEvent, FloatArray, RobotCommand

# min_jerk, slerp and PHASES live with the wrist and the task state machine; they are served
# from here too, the planner's public module (and the old package path forwards its names)
__all__ = ["SubspacePlanner", "min_jerk", "slerp", "PHASES"]


class SubspacePlanner(GraspPlanner["SubspacePlanner.Config"]):
    """Cursor in a learned 2D subspace -> hand joint targets; tasks place the wrist."""

    @classmethod
    def views(cls, config: Any) -> list[Any]:
        """Its points in the control space drawn small (labels once at their centre, trails),
        the phase, the tasks' success and the phase changes."""
        from sparsectl.blueprint import Style, control_space, series, state

        return [
            control_space(
                "/embedding/**",
                styles=[
                    Style("/embedding/cursor", "Points2D", trail_s=3.0),
                    Style("/embedding/robot", "Points2D", trail_s=3.0),
                ],
            ),
            series("Grasp phase", "phase_index", unit="phase index"),
            series("Task success", "success/**", unit="1 = held"),
            state("Phases", "phase"),
        ]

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
            "frame (m), for calibrating each finger's reach: an override of human_hand (the "
            "data's frame is then taken as the hand's); null: see human_hand.",
        )
        human_hand: Literal["auto", "fit", "model"] = Field(
            "auto",
            description="Where the retargeting's human hand comes from: 'fit' calibrates it "
            "from the training recording's markers (hand frame turned onto the open fingers "
            "and their flexion axis, knuckles and finger lengths fitted over all frames, "
            "docs/sparse-control.md); 'model' takes the data's frame as the hand's and the "
            "synthetic hand model's knuckles; 'auto' fits recorded marker data and uses the "
            "model for the model's own synthetic data. human_knuckles overrides both.",
        )
        reach: Literal["auto", "range", "length"] = Field(
            "auto",
            description="How a human knuckle-to-tip distance becomes the robot finger's: "
            "'range' rescales the training data's 1-99 % range onto the robot finger's "
            "[curled, straight]; 'length' (needs a fitted hand) takes the distance's fraction "
            "of the finger's fitted straight length and curls the robot's middle joints in "
            "proportion; 'auto': 'length' with a fitted hand, else 'range'.",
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
        clearance: Literal["robot", "off"] = Field(
            "robot",
            description="Speed that knows the distance: on its way to the grasp pose the wrist "
            "approaches every surface the hand knows no faster than the hand's limit curve and "
            "stops at its stand-off (the robot's 'proximity' capability), or 'off'.",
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

    @classmethod
    def robot_capabilities(cls, config: Any) -> tuple[str, ...]:
        """Tasks need the robot's contacts (the grasp condition), its scene (the objects) and,
        with ``clearance: robot``, its proximity (the wrist's approach); fingers only
        (``tasks: []``) needs none."""
        if not config.tasks:
            return ()
        return ("contacts", "scene") + (("proximity",) if config.clearance == "robot" else ())

    # True once open() has built the collaborators that metrics(), summary() and done() read
    _ready = False

    # ------------------------------------------------------------------ lifecycle

    def open(self) -> SubspacePlanner:
        super().open()
        self._ready = False
        cfg = self.config
        robot, embedder = self.context.get("robot"), self.context.get("embedder")
        if robot is None or embedder is None:
            raise ValueError("the subspace planner needs a robot and a fitted embedder")
        data = self.context.get("data")
        extras = RobotExtras(robot)
        fit = FittedEmbedding(embedder)
        self.embedder: Any = embedder
        self.fingers = FingerTargets(cfg, robot, embedder, data, extras.ik, fit)
        self.filter = JointFilter(
            cfg.smoothing_s, cfg.max_joint_speed, lambda: np.asarray(robot.state().q, float)
        )
        governed = cfg.tasks and cfg.clearance == "robot"
        self.governor = ClearanceGovernor(robot) if governed else None
        self.wrist = WristMotion(robot, extras, self.fingers.target_joints, self.governor)
        self.runner = TaskRunner(
            cfg.tasks,
            robot,
            extras.monitor_grasp,
            self.recorder,
            data,
            reset_between_tasks=cfg.reset_between_tasks,
            on_start=self._task_started,
        )
        self.drawing = ControlSpaceDrawing(
            self.recorder,
            embedder,
            data,
            fit,
            extras.ik,
            retarget_factor=cfg.retarget_factor,
            record_every=cfg.record_every,
        )
        self._latency: list[float] = []  # event -> joint targets (s), per cursor event used
        self._events = 0
        self._z: FloatArray | None = None  # the latest cursor point used
        self._ready = True
        self.drawing.control_space(cfg.tasks)
        self.runner.start(0, 0.0)
        return self

    def _task_started(self, task: Task, reset: bool) -> None:
        if reset:
            self.filter.reset()  # the robot's joints were reset: filter from there
        self.wrist.start(task)

    # ------------------------------------------------------------------ the loop

    def joint_targets_for(self, z: FloatArray) -> FloatArray:
        """The unfiltered joint targets of one control point for the running task (see
        :meth:`FingerTargets.for_point`)."""
        return self.fingers.for_point(z, self.runner.task)

    def step(self, tick: Tick) -> RobotCommand | None:
        runner = self.runner
        z_new: CursorEvent | None = None
        for ev in tick.events:
            if not isinstance(ev, CursorEvent):
                continue
            if ev.reset and runner.task is not None:
                runner.restart(tick.t)  # the person starts the trial over (the mouse's r key)
            if self.config.mode == "continuous" or ev.click:
                z_new = ev
        if z_new is not None:
            t0 = time.perf_counter()
            self._z = z_new.z
            self.fingers.follow(z_new.z, runner.task)
            self._events += 1
        q = self.filter(self.fingers.wanted(runner.task, runner.phase), tick.dt)
        if z_new is not None:
            self._latency.append(time.perf_counter() - t0)
        runner.advance(tick)
        wrist = self.wrist.command(runner.task, runner.phase, tick.t - runner.phase_t0, tick.dt)
        tick.info["grasp"] = runner.status()
        self.drawing.tick(tick.index, runner.phase, self._z, self.filter.command)
        if q is None and wrist is None:
            return None
        return RobotCommand(joint_targets=q, wrist=wrist)

    def done(self) -> bool:
        """True after the last task (never when there are no tasks: fingers only)."""
        return self._ready and self.runner.all_done and bool(self.config.tasks)

    # ------------------------------------------------------------------ reports

    def metrics(self) -> dict[str, Any]:
        if not self._ready:
            return {}
        results = self.runner.results
        lat = np.asarray(self._latency) * 1e3
        out: dict[str, Any] = {
            "tasks": list(results),
            "success_rate": (
                round(sum(r["success"] for r in results) / len(results), 4) if results else None
            ),
            "cursor_events": self._events,
            "mode": self.config.mode,
            "restarts": self.runner.restarts,
        }
        if self.governor is not None:
            out.update(self.governor.metrics())
        if lat.size:
            out["event_to_targets_ms"] = {
                "p50": round(float(np.percentile(lat, 50)), 5),
                "p99": round(float(np.percentile(lat, 99)), 5),
                "max": round(float(lat.max()), 5),
            }
        if self.filter.jumps:
            out["max_joint_step_rad"] = round(float(max(self.filter.jumps)), 6)
        if self.fingers.hand is not None:
            out["human_hand"] = {"fitted": True, **self.fingers.hand.report()}
        elif self.fingers.hand_not_fitted is not None:
            out["human_hand"] = {"fitted": False, "reason": self.fingers.hand_not_fitted}
        return out

    def summary(self) -> str | None:
        if not self._ready:
            return None
        results = self.runner.results
        lines = ["sparse control (subspace planner)"]
        head = f"  {'task':<20} {'object':<14} {'success':<8} {'time to grasp':>13} {'lift':>8}"
        lines.append(head)
        for r in results:
            ttg = "-" if r["time_to_grasp_s"] is None else f"{r['time_to_grasp_s']:.2f} s"
            lift = "-" if r["max_lift_m"] is None else f"{100 * r['max_lift_m']:.1f} cm"
            ok = "yes" if r["success"] else f"no ({r['outcome']})"
            lines.append(f"  {r['task']:<20} {r['object']:<14} {ok:<8} {ttg:>13} {lift:>8}")
        for task in self.config.tasks[len(results) :]:
            lines.append(f"  {task.name:<20} {task.object:<14} {'not run':<8}")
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
        hand = self.fingers.hand
        if self.fingers.hand_not_fitted is not None:
            lines.append(
                "  human hand not fitted from the recording, the hand model's is used: "
                + self.fingers.hand_not_fitted
            )
        if hand is not None:
            rep = hand.report()
            lines.append(
                f"  human hand fitted from the recording: frame turned {rep['frame_turn_deg']} "
                f"deg, scale {rep['scale']}, knuckle fit RMS {rep['residual_mm'][1:]} mm"
            )
        m = self.metrics()
        if "event_to_targets_ms" in m:
            lines.append(f"  cursor -> joint targets: p99 {m['event_to_targets_ms']['p99']:.3f} ms")
        return "\n".join(lines)
