"""``simulated-user``: a model of a person steering the cursor to named hand poses.

What it models (all randomness from the plugin's seeded generator):

- **Where to go.** The goal is a named training pose (``power/hold``); it lies at the medoid of
  that pose's embedded frames (:func:`~sparsectl.plugins.grasp.subspace.tasks.named_control_point`).
  Following the planner (``follow_planner``), the person reads the instructions on the screen
  (``tick.info['grasp']`` given to :meth:`feedback`): the preshape while the hand approaches,
  the grasp pose once it is there. Without a planner, ``targets`` is the script.
- **How fast.** Aimed movements take Fitts' time ``MT = a + ID / throughput`` with
  ``ID = log2(D / W + 1)`` bits, for distance ``D`` and target width ``W``: ``throughput``
  (bits/s) is the channel's bandwidth (seed 000 quotes about 15 bits/s for neural decoding;
  10-15 for the seeds' decoders).
- **The shape of a stroke.** Minimum-jerk (Flash & Hogan 1985) from where the cursor is to an
  aimed end point.
- **Motor noise.** The end point misses by a Gaussian whose standard deviation grows with the
  stroke's amplitude (signal-dependent noise, Harris & Wolpert 1998): ``sd = noise * D``; plus a
  small isotropic tremor on every sample.
- **Correcting from what it sees.** After each stroke and a visual reaction time, the person
  looks at the cursor; outside the target (``|z - goal| > W / 2``) they make a corrective stroke
  (Meyer et al.'s iterative corrections), else they hold still.

Widths and noise are relative to the embedding's extent (the diagonal of its bounding box), so
the same settings fit every embedder's units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugin import PluginConfig, Tick
from sparsectl.plugins.inputs.cursor.base import CursorDevice, resolve_point
from sparsectl.types import Event, FloatArray

__all__ = ["SimulatedUser", "fitts_time"]


def fitts_time(distance: float, width: float, throughput: float, intercept: float) -> float:
    """Movement time (s) of an aimed stroke by Fitts' law (Shannon form)."""
    bits = math.log2(distance / max(width, 1e-12) + 1.0)
    return intercept + bits / throughput


class SimulatedUser(CursorDevice["SimulatedUser.Config"]):
    """A person reaching named target poses with minimum-jerk strokes, noise and corrections."""

    class Config(PluginConfig):
        type: Literal["simulated-user"] = "simulated-user"
        throughput: float = Field(
            12.0,
            gt=0.5,
            le=100.0,
            description="Bandwidth of the channel (bits/s) in Fitts' law (seeds: 10-15).",
        )
        intercept_s: float = Field(0.1, ge=0.0, le=2.0, description="Fitts' law intercept a (s).")
        target_width: float = Field(
            0.015,
            gt=0.0,
            le=1.0,
            description="Target width W as a fraction of the embedding's extent.",
        )
        noise: float = Field(
            0.06,
            ge=0.0,
            le=1.0,
            description="End-point standard deviation per unit of stroke amplitude.",
        )
        tremor: float = Field(
            0.001,
            ge=0.0,
            le=0.1,
            description="Per-sample jitter, standard deviation as a fraction of the extent.",
        )
        reaction_s: float = Field(
            0.2, ge=0.0, le=2.0, description="Visual reaction time before a correction (s)."
        )
        follow_planner: bool = Field(
            True,
            description="Aim for what the planner shows in tick.info['grasp'] (preshape, then "
            "target); the `targets` script is used when no planner says anything.",
        )
        targets: list[str | tuple[float, float]] = Field(
            default_factory=list,
            description="Script of goals (pose names or [x, y]) when not following a planner.",
        )
        dwell_s: float = Field(
            1.0, ge=0.0, le=60.0, description="Script: time to stay on a goal once reached (s)."
        )
        start: str | tuple[float, float] | None = Field(
            None, description="Initial cursor (pose name or [x, y]); null: the embedding's medoid."
        )
        patience_s: float = Field(
            1.0,
            gt=0.0,
            le=60.0,
            description="Following a planner: time on the goal without the task moving on "
            "before the person tries a point nearby (s).",
        )
        search: float = Field(
            0.012,
            ge=0.0,
            le=0.5,
            description="Standard deviation of those tries around the goal, as a fraction of "
            "the extent.",
        )
        click_on_arrival: bool = Field(
            True, description="Click once when a goal is reached (for click-mode planners)."
        )

    def open(self) -> SimulatedUser:
        super().open()
        cfg = self.config
        emb = self.context.get("embedder")
        E = getattr(emb, "embedding_", None)
        if E is None:
            raise ValueError("simulated-user needs a fitted embedder in the config")
        E = np.asarray(E, float)
        self.extent = float(np.linalg.norm(E.max(axis=0) - E.min(axis=0))) or 1.0
        self.width = cfg.target_width * self.extent
        self._cache: dict[str, FloatArray] = {}
        self._script = [self._point(g) for g in cfg.targets]
        if cfg.start is None:
            from sparsectl.plugins.grasp.subspace.tasks import medoid

            sub = E[:: max(1, len(E) // 400)]
            self.z = sub[medoid(sub)].copy()
        else:
            self.z = self._point(cfg.start).copy()
        self.goal: FloatArray | None = None
        self.goal_name: str | None = None
        self._stroke: tuple[float, float, FloatArray, FloatArray] | None = None
        self._next_look = 0.0
        self._script_i = 0
        self._arrived_at: float | None = None
        self._clicked = False
        self._strokes = 0
        self._corrections = 0
        self._reach_times: list[float] = []
        self._goal_since = 0.0
        self._status: dict[str, Any] | None = None
        self._finished = False
        self._bits = 0.0
        self._aim: FloatArray | None = None
        self._last_try = -1e9
        self._tries = 0
        self._phase_since = 0.0
        return self

    def _point(self, spec: str | Sequence[float]) -> FloatArray:
        key = spec if isinstance(spec, str) else repr(tuple(spec))
        if key not in self._cache:
            self._cache[key] = resolve_point(spec, self.context)
        return self._cache[key]

    # ------------------------------------------------------------------ goals

    def _want(self, t: float) -> tuple[str | None, FloatArray | None]:
        status = self._status
        if self.config.follow_planner and status is not None:
            phase = status.get("phase")
            name = status.get("target")
            if phase in ("transit", "approach") and status.get("preshape"):
                name = status.get("preshape")
            if phase == "over" or name is None:
                return None, None
            return name, self._point(name)
        if self._script_i < len(self._script):
            spec = self.config.targets[self._script_i]
            return (spec if isinstance(spec, str) else None), self._script[self._script_i]
        return None, None

    def _set_goal(self, t: float, name: str | None, goal: FloatArray | None) -> None:
        same = (
            goal is not None
            and self.goal is not None
            and name == self.goal_name
            and np.array_equal(goal, self.goal)
        )
        if same:
            return
        self.goal, self.goal_name = goal, name
        self._goal_since = t
        self._arrived_at = None
        self._aim = None
        self._last_try = -1e9
        self._clicked = False
        self._next_look = t  # a new instruction: look and move now (stroke may continue)

    # ------------------------------------------------------------------ the model

    def _plan_stroke(self, t: float) -> None:
        cfg = self.config
        assert self.goal is not None
        d = float(np.linalg.norm(self.goal - self.z))
        if d <= self.width / 2 or self._aim is not None:
            if self._arrived_at is None:
                self._arrived_at = t
                self._reach_times.append(t - self._goal_since)
            self._maybe_search(t)
            return
        if self._strokes and self._arrived_at is None and self._stroke_goal_is_current():
            self._corrections += 1
        duration = fitts_time(d, self.width, cfg.throughput, cfg.intercept_s)
        self._bits += math.log2(d / self.width + 1.0)
        aim = self.goal + self.rng.normal(0.0, cfg.noise * d / math.sqrt(2), size=2)
        self._stroke = (t, duration, self.z.copy(), aim)
        self._last_stroke_goal = self.goal.copy()
        self._strokes += 1

    def _maybe_search(self, t: float) -> None:
        """On the goal but the task does not move on: the hand does not look right yet, so
        try a point nearby (the person sees the hand, not the map)."""
        cfg = self.config
        status = self._status
        if not (cfg.follow_planner and status is not None and cfg.search > 0):
            return
        if status.get("phase") != "grasp" or self._arrived_at is None:
            return
        # patience runs from when the hand is at the object (the grasp phase), not from when
        # the cursor got there (it may have arrived while the wrist was still moving)
        if t - max(self._arrived_at, self._last_try, self._phase_since) < cfg.patience_s:
            return
        assert self.goal is not None
        self._aim = self.goal + self.rng.normal(0.0, cfg.search * self.extent, size=2)
        d = float(np.linalg.norm(self._aim - self.z))
        duration = fitts_time(d, self.width, cfg.throughput, cfg.intercept_s)
        self._stroke = (t, duration, self.z.copy(), self._aim.copy())
        self._last_try = t + duration
        self._tries += 1

    def _stroke_goal_is_current(self) -> bool:
        last = self.__dict__.get("_last_stroke_goal")
        return last is not None and self.goal is not None and np.array_equal(last, self.goal)

    def poll(self, t: float) -> Sequence[Event]:
        cfg = self.config
        name, goal = self._want(t)
        self._set_goal(t, name, goal)
        if self._stroke is not None:
            t0, dur, z0, z1 = self._stroke
            s = min(max((t - t0) / dur, 0.0), 1.0)
            m = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
            self.z = z0 + m * (z1 - z0)
            if s >= 1.0:
                self._stroke = None
                self._next_look = t + cfg.reaction_s
        if self._stroke is None and self.goal is not None and t >= self._next_look:
            self._plan_stroke(t)
        click = False
        if self._arrived_at is not None and not self._clicked and cfg.click_on_arrival:
            click = self._clicked = True
        if not cfg.follow_planner or self._status is None:
            self._advance_script(t)
        z = self.z
        if cfg.tremor > 0:
            z = z + self.rng.normal(0.0, cfg.tremor * self.extent, size=2)
        ev = self._emit(t, z, click)
        if self.recorder.enabled and self.goal is not None and self._n_events % 4 == 1:
            import rerun as rr

            self.recorder.row(
                "goal",
                rr.Points2D,
                positions=self.goal.reshape(1, 2),
                radii=-4.0,  # UI points (the target's size is the task's, not drawn)
                colors=[[0, 200, 80]],
            )
        return [ev]

    def _advance_script(self, t: float) -> None:
        if self._script_i >= len(self._script):
            if self._script:
                self._finished = True
            return
        if self._arrived_at is not None and t - self._arrived_at >= self.config.dwell_s:
            self._script_i += 1
            if self._script_i >= len(self._script):
                self._finished = True

    def feedback(self, tick: Tick) -> None:
        status = tick.info.get("grasp")
        if isinstance(status, dict):
            old = self._status or {}
            if (status.get("phase"), status.get("task")) != (old.get("phase"), old.get("task")):
                self._phase_since = tick.t
            self._status = status

    def done(self) -> bool:
        return bool(self.__dict__.get("_finished", False))

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        if "_strokes" not in self.__dict__:
            return out
        out.update(
            strokes=self._strokes,
            corrections=self._corrections,
            reach_times_s=[round(x, 4) for x in self._reach_times],
            aimed_bits=round(self._bits, 3),
            search_tries=self._tries,
            extent=round(self.extent, 6),
        )
        return out
