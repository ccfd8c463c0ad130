"""Grasp planner ``motion-qp`` (seed 003): the arm's positioning joints follow a Cartesian target
(from the config, a closed circular path, or perception) through the joint-limited motion QP,
one QP per tick (the machinery is :class:`~.arm.ArmMotion`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugin import GraspPlanner, Tick
from sparsectl.plugins.grasp.optim.arm import ArmConfig, ArmMotion, arm_capabilities
from sparsectl.plugins.grasp.optim.motion_qp import circle_task
from sparsectl.types import Event, FloatArray, RobotCommand

__all__ = ["MotionQPPlanner"]

TaskPath = Callable[[float], tuple[FloatArray, FloatArray]]


class MotionQPPlanner(GraspPlanner["MotionQPPlanner.Config"]):
    """Move the arm's end effector with the joint-limited motion QP (seed 003, eqs. 4-13).

    The target is, in order of precedence: a perception estimate named ``object_name``, the
    configured ``target`` point, or (``path: circle``) a closed circle of ``radius`` through
    the start position, traversed once in ``period`` seconds (the seed's experiment style).
    """

    requires: ClassVar[tuple[str, ...]] = ("robot",)
    consumes: ClassVar[tuple[type[Event], ...]] = ()

    class Config(ArmConfig):
        type: Literal["motion-qp"] = "motion-qp"
        target: tuple[float, float, float] | None = Field(
            None, description="Fixed Cartesian target of the end effector, world frame (m)."
        )
        path: Literal["target", "circle"] = Field(
            "target", description="Follow the target point, or a circle through the start."
        )
        radius: float = Field(0.1, gt=0, le=1.0, description="Circle radius (m).")
        period: float = Field(6.0, gt=0, le=600, description="Time for one circle (s).")
        object_name: str | None = Field(
            None, description="Follow this perception estimate when it is present."
        )

    _arm: ArmMotion
    """The run's motion QP (set up by open())."""
    _path: TaskPath | None
    """The circle, fixed at the first tick's end-effector position (path: circle)."""

    @classmethod
    def robot_capabilities(cls, config: Any) -> tuple[str, ...]:
        return arm_capabilities(config)

    def __init__(self, config: Any = None, **context: Any) -> None:
        super().__init__(config, **context)
        self._started = False

    def open(self) -> MotionQPPlanner:
        super().open()
        self._start()
        return self

    def _start(self) -> None:
        """A fresh run: open() starts one; a planner stepped without open() starts it then."""
        self._arm = ArmMotion(self.config, self.context.get("robot"), self.recorder)
        self._path = None
        self._started = True

    def _target(self, tick: Tick, chi: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        """The end-effector target now and its feed-forward velocity (None: a fixed point)."""
        cfg = self.config
        seen = self._arm.perceived(tick, cfg.object_name)
        if seen is not None:
            return seen, None
        if cfg.path == "circle":
            if self._path is None:
                self._path = circle_task(chi, cfg.radius, cfg.period)
            return self._path(tick.t)
        if cfg.target is not None:
            return np.asarray(cfg.target, dtype=np.float64), None
        return chi, None

    def step(self, tick: Tick) -> RobotCommand | None:
        if tick.state is None:
            return None
        if not self._started:
            self._start()
        q = self._arm.measured_q(tick.state)
        if q is None:
            return None
        target, v_ff = self._target(tick, self._arm.fk(q))
        qt, _ = self._arm.step(tick, target, v_ff)
        return self._arm.command(qt)

    def metrics(self) -> dict[str, Any]:
        return self._arm.metrics() if self._started else {}

    def summary(self) -> str | None:
        m = self.metrics()
        if "final_ee_error_m" not in m:
            return None
        return (
            f"motion-qp: final end-effector error {m['final_ee_error_m'] * 1e3:.1f} mm, "
            f"median QP {m['motion_qp_median_us']:.0f} us, steps {m['motion_qp_status']}"
        )
