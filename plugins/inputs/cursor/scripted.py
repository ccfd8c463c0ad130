"""``scripted``: a cursor that follows waypoints, with timing and interpolation.

A waypoint is a control point (``[x, y]``) or the name of a training pose (``power/hold``,
``idle``: see :mod:`sparsectl.plugins.grasp.subspace.tasks`), reached after ``move_s``
seconds and held for ``hold_s``. The cursor starts on the first waypoint. Between waypoints it
moves linearly, with a minimum-jerk profile, or jumps (``step``). ``click: true`` on a waypoint
emits one clicked event when it is reached (for click-mode planners). After the last waypoint the
device is done (the run ends), unless ``repeat`` is set.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sparsectl.plugin import PluginConfig
from sparsectl.plugins.inputs.cursor.base import CursorDevice, resolve_point
from sparsectl.types import Event, FloatArray

__all__ = ["ScriptedCursor", "Waypoint"]


class Waypoint(BaseModel):
    """One stop of the script."""

    model_config = ConfigDict(extra="forbid")

    to: str | tuple[float, float] = Field(
        description="A control point [x, y] or a training pose name ('power/hold')."
    )
    move_s: float = Field(1.0, ge=0.0, le=3600.0, description="Time to get there (s).")
    hold_s: float = Field(0.0, ge=0.0, le=3600.0, description="Time to stay there (s).")
    click: bool = Field(False, description="Click once on arrival.")


class ScriptedCursor(CursorDevice["ScriptedCursor.Config"]):
    """A cursor following waypoints in control coordinates or by pose name."""

    class Config(PluginConfig):
        type: Literal["scripted"] = "scripted"
        waypoints: list[Waypoint] = Field(
            default_factory=lambda: [Waypoint(to=(0.0, 0.0), move_s=0.0, hold_s=1.0)],
            min_length=1,
            description="The stops, in order; the cursor starts on the first.",
        )
        interpolation: Literal["linear", "min-jerk", "step"] = Field(
            "min-jerk", description="How the cursor moves between waypoints."
        )
        repeat: bool = Field(False, description="Start over after the last waypoint.")

    def open(self) -> ScriptedCursor:
        super().open()
        wps = self.config.waypoints
        self.points = np.array([resolve_point(w.to, self.context) for w in wps], float)
        # time at which each waypoint is reached and left
        arrive, leave = [], []
        t = 0.0
        for k, w in enumerate(wps):
            t += 0.0 if k == 0 else w.move_s
            arrive.append(t)
            t += w.hold_s
            leave.append(t)
        self.arrive = np.array(arrive)
        self.leave = np.array(leave)
        self.period = float(leave[-1])
        self._clicked: set[tuple[int, int]] = set()
        self._finished = False
        return self

    def position(self, t: float) -> tuple[FloatArray, int | None]:
        """The cursor at script time ``t`` and the waypoint it is on (None while moving)."""
        k = int(np.searchsorted(self.leave, t, side="right"))
        if k >= len(self.points):
            return self.points[-1].copy(), len(self.points) - 1
        if t >= self.arrive[k]:
            return self.points[k].copy(), k
        # moving from waypoint k-1 to k
        t0, t1 = self.leave[k - 1], self.arrive[k]
        s = (t - t0) / max(t1 - t0, 1e-12)
        mode = self.config.interpolation
        if mode == "step":
            s = 0.0
        elif mode == "min-jerk":
            s = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
        return self.points[k - 1] + s * (self.points[k] - self.points[k - 1]), None

    def poll(self, t: float) -> Sequence[Event]:
        lap = 0
        ts = t
        if self.config.repeat and self.period > 0:
            lap = int(t // self.period)
            ts = t - lap * self.period
        z, _ = self.position(ts)
        click = False
        # a click waypoint clicks once when the script passes it (also with hold_s = 0)
        for k, w in enumerate(self.config.waypoints):
            if w.click and self.arrive[k] <= ts + 1e-12 and (lap, k) not in self._clicked:
                self._clicked.add((lap, k))
                click = True
        if not self.config.repeat and ts >= self.period:
            self._finished = True
        return [self._emit(t, z, click)]

    def done(self) -> bool:
        return bool(self.__dict__.get("_finished", False))

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        if "period" in self.__dict__:
            out["script_s"] = round(self.period, 6)
        return out
