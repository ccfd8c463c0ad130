"""Minimal plugins of every family, for testing a framework feature or your own plugin in a run.

They are small on purpose and not registered as entry points: use :func:`doubles_registry` to
get a :class:`~sparsectl.registry.Registry` that holds them (next to nothing else), e.g. to run
your planner against a point robot::

    from sparsectl.pipeline import execute
    run = sparsectl.config.validate({...}, registry=doubles_registry(MyPlanner))
    execute(run, tmp_path, registry=doubles_registry(MyPlanner))

- ``sweep-cursor`` (input): a cursor on a circle; ``fail_at_tick`` raises there.
- ``cursor-to-joints`` (grasp): maps the cursor to joint targets of the robot, linearly.
- ``point-robot`` (robot): joints that move to their targets with a first-order lag.
- ``curve-dataset`` (dataset): a noisy 3-D helix as a pose sequence.
- ``pca-2d`` (embedder): a 2-component PCA in numpy.
- ``fixed-object`` (perception): one object at a fixed position.
"""

from __future__ import annotations

import importlib.metadata as md
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugin import (
    Dataset,
    Embedder,
    GraspPlanner,
    InputDevice,
    Perception,
    Plugin,
    PluginConfig,
    Robot,
    Tick,
)
from sparsectl.types import (
    CursorEvent,
    DecisionEvent,
    Event,
    ObjectEstimate,
    Pose,
    PoseSequence,
    RobotCommand,
    RobotState,
)

__all__ = [
    "SweepCursor",
    "CursorToJoints",
    "PointRobot",
    "CurveDataset",
    "PCA2D",
    "FixedObject",
    "DecisionCycle",
    "DOUBLES",
    "doubles_registry",
]


class SweepCursor(InputDevice["SweepCursor.Config"]):
    """A cursor sweeping a circle of radius ``radius`` at ``hz`` revolutions per second."""

    produces = (CursorEvent,)

    class Config(PluginConfig):
        type: Literal["sweep-cursor"] = "sweep-cursor"
        radius: float = Field(0.5, gt=0, description="Circle radius in control units.")
        hz: float = Field(0.5, gt=0, description="Revolutions per second.")
        noise: float = Field(0.0, ge=0, description="Std of Gaussian jitter (from the run's rng).")
        fail_at_tick: int | None = Field(
            None, ge=0, description="Raise RuntimeError on this poll (to test error handling)."
        )
        stop_after_s: float | None = Field(
            None, gt=0, description="Report done() after this simulated time."
        )

    def open(self) -> SweepCursor:
        super().open()
        self.polls = 0
        self.last_t = 0.0
        self.feedbacks = 0
        return self

    def poll(self, t: float) -> Sequence[Event]:
        cfg = self.config
        if cfg.fail_at_tick is not None and self.polls == cfg.fail_at_tick:
            raise RuntimeError(f"sweep-cursor failed on purpose at tick {self.polls}")
        self.polls += 1
        self.last_t = t
        phase = 2 * np.pi * cfg.hz * t
        z = cfg.radius * np.array([np.cos(phase), np.sin(phase)])
        if cfg.noise:
            z = z + self.rng.normal(0.0, cfg.noise, 2)
        return (CursorEvent(t=t, z=z),)

    def feedback(self, tick: Tick) -> None:
        self.feedbacks += 1

    def done(self) -> bool:
        stop = self.config.stop_after_s
        return stop is not None and self.last_t >= stop

    def metrics(self) -> dict[str, Any]:
        return {"polls": getattr(self, "polls", 0)}


class DecisionCycle(InputDevice["DecisionCycle.Config"]):
    """Decisions from ``labels`` in turn, one every ``every_s`` seconds (a switch pressed on a
    beat), starting at t = 0."""

    produces = (DecisionEvent,)

    class Config(PluginConfig):
        type: Literal["decision-cycle"] = "decision-cycle"
        labels: list[str] = Field(
            default_factory=lambda: ["power", "open"], min_length=1, description="In turn."
        )
        every_s: float = Field(0.1, gt=0, description="Seconds between decisions.")

    def open(self) -> DecisionCycle:
        super().open()
        self.sent = 0
        return self

    def poll(self, t: float) -> Sequence[Event]:
        out = []
        while self.sent * self.config.every_s <= t + 1e-12:
            label = self.config.labels[self.sent % len(self.config.labels)]
            out.append(DecisionEvent(t=self.sent * self.config.every_s, label=label))
            self.sent += 1
        return out


class CursorToJoints(GraspPlanner["CursorToJoints.Config"]):
    """Joint targets = offset + gain * (cursor x, cursor y, x, y, ...) for the robot's joints."""

    consumes = (CursorEvent,)
    requires = ("robot",)

    class Config(PluginConfig):
        type: Literal["cursor-to-joints"] = "cursor-to-joints"
        gain: float = Field(1.0, description="Radians per control unit.")

    def step(self, tick: Tick) -> RobotCommand | None:
        cursors = [e for e in tick.events if isinstance(e, CursorEvent)]
        if not cursors or tick.state is None:
            return None
        n = tick.state.q.shape[0]
        z = np.resize(cursors[-1].z, n)
        return RobotCommand(joint_targets=self.config.gain * z)


class PointRobot(Robot["PointRobot.Config"]):
    """``n_joints`` joints in [-limit, limit] following targets with time constant ``tau``."""

    class Config(PluginConfig):
        type: Literal["point-robot"] = "point-robot"
        n_joints: int = Field(3, ge=1, le=64, description="Number of joints.")
        limit: float = Field(1.0, gt=0, description="Symmetric joint limit (rad).")
        tau: float = Field(0.05, gt=0, description="First-order time constant (s).")

    def open(self) -> PointRobot:
        super().open()
        self.reset()
        return self

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(f"j{i}" for i in range(self.config.n_joints))

    @property
    def joint_limits(self) -> np.ndarray:
        lim = self.config.limit
        return np.tile([-lim, lim], (self.config.n_joints, 1))

    def reset(self, seed: int | None = None) -> None:
        n = self.config.n_joints
        self.t = 0.0
        self.q = np.zeros(n)
        self.qd = np.zeros(n)
        self.target = np.zeros(n)

    def apply(self, command: RobotCommand) -> None:
        if command.joint_targets is not None:
            lim = self.config.limit
            self.target = np.clip(command.joint_targets, -lim, lim)

    def step(self, dt: float) -> None:
        alpha = 1.0 - np.exp(-dt / self.config.tau)
        q = self.q + alpha * (self.target - self.q)
        self.qd = (q - self.q) / dt
        self.q = q
        self.t += dt
        self.recorder.scalar("joints/q0", float(q[0]))

    def state(self) -> RobotState:
        return RobotState(t=self.t, q=self.q.copy(), qd=self.qd.copy())

    def metrics(self) -> dict[str, Any]:
        q = getattr(self, "q", None)
        return {} if q is None else {"final_q": [round(float(v), 9) for v in q]}

    def summary(self) -> str | None:
        q = getattr(self, "q", None)
        return None if q is None else f"point-robot: |q| = {np.linalg.norm(q):.3f} rad at the end"


class CurveDataset(Dataset["CurveDataset.Config"]):
    """``frames`` samples of a helix in 3-D with Gaussian noise, at ``rate_hz``."""

    class Config(PluginConfig):
        type: Literal["curve-dataset"] = "curve-dataset"
        frames: int = Field(200, ge=3, description="Number of frames.")
        rate_hz: float = Field(100.0, gt=0, description="Sampling rate.")
        noise: float = Field(0.01, ge=0, description="Noise std.")

    def load(self) -> PoseSequence:
        n = self.config.frames
        s = np.linspace(0.0, 3.0 * np.pi, n)
        X = np.c_[np.cos(s), np.sin(s), 0.3 * s]
        X = X + self.rng.normal(0.0, self.config.noise, X.shape)
        times = np.arange(n) / self.config.rate_hz
        return PoseSequence(
            poses=X, times=times, mask=np.ones(n, bool), feature_names=("x", "y", "z")
        )


class PCA2D(Embedder["PCA2D.Config"]):
    """Principal components in numpy: the smallest embedder that follows the contract."""

    class Config(PluginConfig):
        type: Literal["pca-2d"] = "pca-2d"
        whiten: bool = Field(False, description="Scale components to unit variance.")

    def __init__(self, whiten: bool = False) -> None:
        self.whiten = whiten

    def fit(self, X: Any, times: Any = None, graph: Any = None) -> PCA2D:
        X = np.asarray(X, float)
        self.mean_ = X.mean(axis=0)
        _, s, vt = np.linalg.svd(X - self.mean_, full_matrices=False)
        self.components_ = vt[:2]
        self.scale_ = s[:2] / np.sqrt(len(X)) if self.whiten else np.ones(2)
        self.embedding_ = self.to_control(X)
        return self

    def to_control(self, pose: Any) -> np.ndarray:
        return ((np.asarray(pose, float) - self.mean_) @ self.components_.T) / self.scale_

    def to_pose(self, z: Any) -> np.ndarray:
        return self.mean_ + (np.asarray(z, float) * self.scale_) @ self.components_


class FixedObject(Perception["FixedObject.Config"]):
    """Reports one object at ``position`` (metres), at ``rate`` Hz of simulated time."""

    rate_hz = 10.0

    class Config(PluginConfig):
        type: Literal["fixed-object"] = "fixed-object"
        position: tuple[float, float, float] = Field(
            (0.5, 0.0, 0.1), description="Object position (m)."
        )

    def estimate(self, t: float) -> Sequence[ObjectEstimate]:
        return (ObjectEstimate(name="object", pose=Pose(position=np.array(self.config.position))),)


DOUBLES: tuple[type[Plugin[Any]], ...] = (
    SweepCursor,
    DecisionCycle,
    CursorToJoints,
    PointRobot,
    CurveDataset,
    PCA2D,
    FixedObject,
)


def doubles_registry(*extra: type[Plugin[Any]]) -> Any:
    """A Registry holding the doubles (and ``extra`` classes) as if they were installed."""
    return _registry((*DOUBLES, *extra), installed=False)


def registry_with(*classes: type[Plugin[Any]]) -> Any:
    """A Registry of the installed plugins (the built-in robots and planners among them), the
    doubles, and ``classes`` as if they were installed too: a plugin under test meets the real
    ones in a config. A class that is installed already (the same entry point) is taken once; a
    different class with an installed plugin's name is refused, as two installed plugins of one
    name are."""
    return _registry((*DOUBLES, *classes), installed=True)


def _registry(classes: tuple[type[Plugin[Any]], ...], installed: bool) -> Any:
    from sparsectl.registry import Registry

    eps = [
        md.EntryPoint(
            name=cls.name(), value=f"{cls.__module__}:{cls.__qualname__}", group=cls.group
        )
        for cls in classes
    ]
    table = {ep.value: cls for ep, cls in zip(eps, classes, strict=True)}

    class _Loaded(md.EntryPoint):
        def load(self) -> Any:
            return table[self.value]

    def entry_points(group: str) -> list[md.EntryPoint]:
        own: list[md.EntryPoint] = [
            _Loaded(e.name, e.value, e.group) for e in eps if e.group == group
        ]
        if not installed:
            return own
        there = list(md.entry_points(group=group))
        # a class under test that is installed already (its package's own tests) is that entry
        seen = {(e.name, e.value) for e in there}
        return [*there, *(e for e in own if (e.name, e.value) not in seen)]

    return Registry(entry_points=entry_points)
