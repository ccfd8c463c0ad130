"""The task state machine of the ``subspace`` planner: which task runs, in which phase, and how
it ended.

Tasks run one after the other, each but the first in a freshly reset scene
(``reset_between_tasks``). A task goes ``transit`` -> ``approach`` (timed: the wrist's way to
the grasp pose) -> ``grasp`` (until the grasp condition holds: enough of the task's fingers
touch the object with enough force for ``settle_s``) -> ``lift`` -> ``hold``; the robot's grasp
monitor then decides the outcome (lifted, held, no slip), and ``timeout_s`` ends it in any
phase. After the last task the phase is ``over``.
"""

from __future__ import annotations

import typing
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal, Protocol

from sparsectl.capabilities import ContactSensing, SceneAware
from sparsectl.plugin import Tick
from sparsectl.plugins.grasp.subspace.extras import GraspMonitor
from sparsectl.plugins.grasp.subspace.tasks import FINGER_NAMES, Task, named_frames
from sparsectl.types import PoseSequence

if TYPE_CHECKING:
    from sparsectl.recording import Recorder

__all__ = ["PHASES", "Phase", "TaskRobot", "TaskRunner"]

Phase = Literal["transit", "approach", "grasp", "lift", "hold", "over"]
PHASES: tuple[Phase, ...] = typing.get_args(Phase)


class TaskRobot(ContactSensing, SceneAware, Protocol):
    """What running tasks needs of the robot: the capabilities the planner declares for a
    config with tasks, and the Robot family's ``reset``."""

    def reset(self, seed: int | None = None) -> None: ...

    def metrics(self) -> dict[str, Any]: ...


class TaskRunner:
    """Runs ``tasks`` on ``robot``; ``on_start(task, reset)`` is called whenever a task starts
    (``reset``: the robot and its scene were reset for it).

    Raises ValueError, before the loop, when a task names an object the robot's scene lacks or
    a pose the data does not name.
    """

    def __init__(
        self,
        tasks: list[Task],
        robot: TaskRobot,
        monitor_grasp: Callable[[str], GraspMonitor] | None,
        recorder: Recorder,
        data: PoseSequence | None,
        *,
        reset_between_tasks: bool,
        on_start: Callable[[Task, bool], None],
    ) -> None:
        self.tasks = tasks
        self._robot = robot
        self._monitor_grasp = monitor_grasp
        self._recorder = recorder
        self._reset_between_tasks = reset_between_tasks
        self._on_start = on_start
        self._check(data)
        self.k = -1  # the running task's index; -1: none started yet
        self.phase: Phase = "transit"
        self.t0 = 0.0  # when the task started
        self.phase_t0 = 0.0  # when its phase started
        self._settle = 0.0  # how long the grasp condition has held (s)
        self._grasp_t: float | None = None  # when it was met, from the task's start
        self._forces_max = 0.0
        self.monitor: GraspMonitor | None = None
        self.results: list[dict[str, Any]] = []
        self.restarts = 0
        self.all_done = False

    def _check(self, data: PoseSequence | None) -> None:
        for task in self.tasks:
            specs = self._robot.scene.specs
            if task.object not in specs:
                raise ValueError(
                    f"task {task.name!r}: the robot's scene has no object {task.object!r} "
                    f"(has: {', '.join(b for b in specs if b not in ('floor', 'table'))}); "
                    "add it under robot.scene.objects"
                )
            if data is not None:
                for name in (task.preshape, task.target):
                    if name is not None:
                        named_frames(data, name)

    @property
    def task(self) -> Task | None:
        """The running task (None before the first and after the last)."""
        return self.tasks[self.k] if 0 <= self.k < len(self.tasks) else None

    def start(self, k: int, t: float, *, again: bool = False) -> None:
        """Start task ``k`` at ``t``; ``again``: the same task over, at the person's request
        (the robot and its scene are reset whatever ``reset_between_tasks`` says)."""
        self.k = k
        if k >= len(self.tasks):
            self.all_done = True
            self.phase = "over"
            return
        task = self.tasks[k]
        reset = again or (k > 0 and self._reset_between_tasks)
        if reset:
            self._robot.reset()
        self.t0 = t
        self.phase_t0 = t
        self.phase = "transit"
        self._settle = 0.0
        self._grasp_t = None
        self._forces_max = 0.0
        self.monitor = None
        if self._monitor_grasp is not None:
            mon = self._monitor_grasp(task.object)
            mon.lift_m, mon.hold_s, mon.slip_m = (
                task.success.lift_m,
                task.success.hold_s,
                task.success.slip_m,
            )
            self.monitor = mon
        self._on_start(task, reset)
        self._recorder.text("log", f"task {task.name}: grasp {task.object} ({task.target})")

    def restart(self, t: float) -> None:
        """The person starts the running task over (the mouse's r key)."""
        task = self.task
        assert task is not None  # the planner restarts only a running task
        self.restarts += 1
        self._recorder.text("log", f"task {task.name}: started over by the person")
        self.start(self.k, t, again=True)

    def advance(self, tick: Tick) -> None:
        """Move the running task's phase on by one tick."""
        task = self.task
        if task is None:
            return
        t = tick.t
        el = t - self.phase_t0
        outcome: str | None = None
        if self.phase == "transit" and el >= task.wrist.transit_s:
            self._set_phase("approach", t)
        elif self.phase == "approach" and el >= task.wrist.approach_s:
            self._set_phase("grasp", t)
        elif self.phase == "grasp":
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
                self._grasp_t = t - self.t0
                self._set_phase("lift", t)
        elif self.phase == "lift" and el >= task.success.grip_s + task.success.lift_s:
            self._set_phase("hold", t)
        elif self.phase == "hold":
            mon = self.monitor
            if mon is not None and mon.success:
                outcome = "success"
            elif mon is not None and el > 0.5 and mon.max_lift > 0 and self._dropped(task, mon):
                outcome = "dropped"
            elif mon is not None and mon.slip > mon.slip_m:
                outcome = "slipped"  # moved in the hand more than allowed: cannot succeed now
            elif mon is None and el >= task.success.hold_s:
                outcome = "held"
        if outcome is None and t - self.t0 >= task.timeout_s:
            outcome = "timeout"
        if outcome is not None:
            self._finish(task, outcome, t)

    def status(self) -> dict[str, Any]:
        """What the person is shown (``tick.info['grasp']``): task, phase, the poses to aim
        for, the results so far."""
        task = self.task
        return {
            "task": task.name if task else None,
            "object": task.object if task else None,
            "phase": self.phase,
            "preshape": task.preshape if task else None,
            "target": task.target if task else None,
            "task_index": self.k,
            "tasks": len(self.tasks),
            "results": list(self.results),
        }

    def _object_contacts(self, label: str) -> tuple[set[str], float]:
        """The fingers touching scene object ``label`` and the total normal force on it."""
        fingers: set[str] = set()
        force = 0.0
        for c in self._robot.contacts():
            if c["other"] != label:
                continue
            finger = str(c["link"]).split("_")[0]
            if finger in FINGER_NAMES:
                fingers.add(finger)
            force += float(c["force"])
        return fingers, force

    def _dropped(self, task: Task, mon: GraspMonitor) -> bool:
        """The object is back down and nothing holds it: the trial cannot succeed any more."""
        z = float(self._robot.scene.pose(task.object)[0][2])
        fingers, _ = self._object_contacts(task.object)
        return z - mon.rest_z < 0.01 and not fingers

    def _set_phase(self, phase: Phase, t: float) -> None:
        self.phase = phase
        self.phase_t0 = t
        if self._recorder.enabled:
            self._recorder.text("phase", f"{self.task.name if self.task else ''}: {phase}")

    def _finish(self, task: Task, outcome: str, t: float) -> None:
        mon = self.monitor.metrics() if self.monitor is not None else {}
        result = {
            "task": task.name,
            "object": task.object,
            "success": outcome in ("success", "held"),
            "outcome": outcome,
            "time_to_grasp_s": None if self._grasp_t is None else round(self._grasp_t, 4),
            "duration_s": round(t - self.t0, 4),
            "max_lift_m": mon.get("max_lift_m"),
            "slip_m": mon.get("slip_m"),
            "max_grip_force_n": round(self._forces_max, 3),
        }
        # the robot's contact meter since its last reset (each task's, when tasks reset it):
        # the peak of each link against its limit, read before the next task resets it
        robot = self._robot.metrics()
        for key in ("link_contact_peaks_n", "substeps_above_limit", "time_above_limit_ms"):
            if key in robot:
                result[key] = robot[key]
        self.results.append(result)
        if self._recorder.enabled:
            self._recorder.text(
                "outcome",
                f"{task.name}: {outcome}"
                + (f" (grasped after {self._grasp_t:.2f} s)" if self._grasp_t is not None else ""),
                level="INFO" if result["success"] else "WARN",
            )
            self._recorder.scalar(f"success/{task.name}", 1.0 if result["success"] else 0.0)
        self.start(self.k + 1, t)
