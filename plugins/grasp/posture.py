"""Grasp planner ``posture``: discrete decisions (sEMG, a switch, a BCI) -> named hand postures.

Seed 003's hand is driven by a decoder that says *close*, *open* or *pinch*; each decision
selects a whole posture of the hand (power grasp, open hand, precision grasp), and ``hold``
keeps the current one. The planner commands the posture's joint targets and watches the state:
a posture is *reached* when every joint it names is within ``tolerance_rad`` of its target,
and it counts how many of the commanded postures were reached and how long each took (what
``metrics.json`` reports under ``grasp``).

The default postures are for the 13-DOF DLR/HIT-style hand (``dlr-hit-hand``); any robot works
with postures written in its own joint names (unknown names are refused at ``open``).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl import GraspPlanner, PluginConfig, Tick
from sparsectl.errors import UserError
from sparsectl.plugins.grasp.roadmap.clearance import ClearanceGovernor
from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand
from sparsectl.types import DecisionEvent, RobotCommand

# the hand's own named postures (open, power, precision): the robot's knowledge, not the planner's
DLR_HAND_POSTURES = DlrHitHand.POSTURES


class PosturePlanner(GraspPlanner["PosturePlanner.Config"]):
    """Decision events select named postures; reports how many commanded postures were reached."""

    @classmethod
    def views(cls, config: Any) -> list[Any]:
        """How far the hand is from the commanded posture (rad)."""
        from sparsectl.blueprint import series

        return [series("Posture error", "posture_error_rad", unit="rad")]

    consumes = (DecisionEvent,)
    requires = ("robot",)

    class Config(PluginConfig):
        type: Literal["posture"] = "posture"
        postures: dict[str, dict[str, float]] = Field(
            default_factory=lambda: {k: dict(v) for k, v in DLR_HAND_POSTURES.items()},
            description="Command -> {joint name: target (rad)}; joints not named keep their "
            "targets. Default: open, power and precision postures of the DLR/HIT hand.",
        )
        hold_commands: list[str] = Field(
            default_factory=lambda: ["hold"],
            description="Commands that keep the current posture (the decoder's rest class).",
        )
        initial: str | None = Field(
            "open", description="Posture commanded at the start (None: the robot's reset pose)."
        )
        tolerance_rad: float = Field(
            0.05, gt=0, description="A posture is reached when every joint it names is this close."
        )
        min_confidence: float = Field(
            0.0, ge=0, le=1, description="Decisions below this confidence are ignored (hold)."
        )
        max_joint_speed: float = Field(
            3.0,
            gt=0,
            le=50,
            description="The commanded targets move to a posture at most this fast (rad/s; "
            "3: the DLR/HIT hand's joint speed), so that the clearance limit can slow them.",
        )
        clearance: Literal["robot", "off"] = Field(
            "robot",
            description="Speed that knows the distance: the targets' motion is slowed so that "
            "no link approaches a surface the robot knows faster than its limit curve "
            "(the 'proximity' and 'kinematics' capabilities), or 'off'.",
        )

    @classmethod
    def robot_capabilities(cls, config: Any) -> tuple[str, ...]:
        """With ``clearance: robot``, the robot's proximity (the limit curve and the links'
        clearance) and kinematics (each link's speed from the joints')."""
        return ("proximity", "kinematics") if config.clearance == "robot" else ()

    def open(self) -> PosturePlanner:
        super().open()
        robot = self.context.get("robot")
        if robot is None:
            raise UserError("grasp 'posture' needs a robot in the config")
        names = list(robot.joint_names)
        index = {n: i for i, n in enumerate(names)}
        self._slots: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for posture, joints in self.config.postures.items():
            unknown = sorted(set(joints) - set(index))
            if unknown:
                raise UserError(
                    f"grasp.postures.{posture}: joints {', '.join(unknown)} are not joints of "
                    f"robot {robot.name()!r} (its joints: {', '.join(names)})"
                )
            limits = np.asarray(robot.joint_limits, dtype=float)
            idx = np.array([index[j] for j in joints], dtype=int)
            target = np.clip(np.array(list(joints.values()), dtype=float), *limits[idx].T)
            self._slots[posture] = (idx, target)
        if self.config.initial is not None and self.config.initial not in self._slots:
            raise UserError(
                f"grasp.initial: {self.config.initial!r} is not one of the postures "
                f"({', '.join(self._slots)})"
            )
        self._targets: np.ndarray | None = None
        self._active: str | None = None
        self._since = 0.0
        self._reached_at: float | None = None
        self._commanded: dict[str, int] = {}
        self._reached: dict[str, int] = {}
        self._times: dict[str, list[float]] = {}
        self._ignored: dict[str, int] = {}
        self._pending = self.config.initial
        self._goal: np.ndarray | None = None  # the targets the active posture asks for
        self.governor = ClearanceGovernor(robot) if self.config.clearance == "robot" else None
        return self

    def _select(self, posture: str, t: float) -> None:
        if self._active is not None and self._reached_at is None:
            self.recorder.text("log", f"{self._active} superseded by {posture} before reached")
        self._active = posture
        self._since = t
        self._reached_at = None
        self._commanded[posture] = self._commanded.get(posture, 0) + 1
        self.recorder.text("log", f"t={t:.2f} s: command {posture}")

    def step(self, tick: Tick) -> RobotCommand | None:
        if tick.state is None:
            return None
        q = np.asarray(tick.state.q, dtype=float)
        if self._targets is None:
            self._targets = q.copy()
        changed = False
        if self._pending is not None:
            self._select(self._pending, tick.t)
            self._pending, changed = None, True
        for event in tick.events:
            if not isinstance(event, DecisionEvent):
                continue
            cmd = event.label
            if cmd in self.config.hold_commands or event.confidence < self.config.min_confidence:
                continue
            if cmd not in self._slots:
                self._ignored[cmd] = self._ignored.get(cmd, 0) + 1
                continue
            if cmd != self._active:
                self._select(cmd, tick.t)
                changed = True
        if self._active is None:
            return None
        idx, target = self._slots[self._active]
        if self._goal is None:
            self._goal = self._targets.copy()
        if changed:
            self._goal[idx] = target
        moved = self._move(q, tick.dt)
        error = np.abs(q[idx] - target)
        if self._reached_at is None and np.all(error <= self.config.tolerance_rad):
            self._reached_at = tick.t
            took = tick.t - self._since
            self._reached[self._active] = self._reached.get(self._active, 0) + 1
            self._times.setdefault(self._active, []).append(took)
            self.recorder.text("log", f"t={tick.t:.2f} s: {self._active} reached in {took:.2f} s")
        self.recorder.scalar("posture_error_rad", float(np.max(error)))
        return RobotCommand(joint_targets=self._targets.copy()) if moved else None

    def _move(self, q: np.ndarray, dt: float) -> bool:
        """Move the commanded targets towards the goal at ``max_joint_speed``, slowed by the
        clearance governor; False when they are there already."""
        assert self._targets is not None and self._goal is not None
        gap = self._goal - self._targets
        if not np.any(gap):
            return False
        lim = self.config.max_joint_speed * dt
        step = np.clip(gap, -lim, lim)
        if self.governor is not None and dt > 0:
            # the servo follows its targets within a tick or two, so the targets' speed is
            # the links' speed
            step = step * self.governor.joint_scale(q, step / dt)
        self._targets = self._targets + step
        return True

    def metrics(self) -> dict[str, Any]:
        commanded = getattr(self, "_commanded", {})
        if not commanded:
            return {}
        reached = self._reached
        return {
            "postures_commanded": sum(commanded.values()),
            "postures_reached": sum(reached.values()),
            "per_posture": {
                p: {
                    "commanded": n,
                    "reached": reached.get(p, 0),
                    "median_time_to_reach_s": (
                        round(float(np.median(self._times[p])), 4) if p in self._times else None
                    ),
                }
                for p, n in commanded.items()
            },
            "ignored_commands": dict(self._ignored),
            **(self.governor.metrics() if self.governor is not None else {}),
        }

    def summary(self) -> str | None:
        m = self.metrics()
        if not m:
            return None
        lines = [f"postures reached: {m['postures_reached']} of {m['postures_commanded']}"]
        for name, row in m["per_posture"].items():
            took = row["median_time_to_reach_s"]
            when = f", median {took:.2f} s" if took is not None else ""
            lines.append(f"  {name:<10} {row['reached']}/{row['commanded']}{when}")
        return "\n".join(lines)
