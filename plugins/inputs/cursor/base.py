"""What the cursor inputs of sparse control share: event logging, path length, named points.

Every cursor input (``mouse``, ``scripted``, ``replay``, ``simulated-user``, ``udp-cursor``)
logs each event it emits to ``/input/cursor`` (a ``Points2D``; clicks also to ``/input/click``)
on the run's timelines, which is what ``replay`` reads back from a ``.rrd``. Points may be given
by the name of a training pose (``power/hold``, see
:mod:`sparsectl.plugins.grasp.subspace.tasks`), which needs the fitted embedder and the data
from the context.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np

from sparsectl.plugin import InputDevice, PluginConfig
from sparsectl.types import CursorEvent, Event, FloatArray

__all__ = ["CursorDevice", "resolve_point"]

_CURSOR_RGB = np.array([[230, 40, 40]], np.uint8)
_CLICK_RGB = np.array([[255, 255, 0]], np.uint8)


def resolve_point(spec: str | Sequence[float], context: dict[str, Any]) -> FloatArray:
    """A control point from coordinates ``[x, y]`` or the name of a training pose.

    Raises ValueError (one line) when a name cannot be resolved.
    """
    if isinstance(spec, str):
        from sparsectl.plugins.grasp.subspace.tasks import named_control_point

        embedder = context.get("embedder")
        data = context.get("data")
        if embedder is None or data is None or not hasattr(embedder, "embedding_"):
            raise ValueError(
                f"the point {spec!r} is a pose name: it needs a dataset and a fitted embedder "
                "in the config (or give coordinates [x, y])"
            )
        return named_control_point(embedder, data, spec)
    z = np.asarray(spec, float)
    if z.shape != (2,) or not np.all(np.isfinite(z)):
        raise ValueError(f"a control point must be two finite numbers, got {spec!r}")
    return z


CursorConfigT = TypeVar("CursorConfigT", bound=PluginConfig)


class CursorDevice(InputDevice[CursorConfigT]):
    """Base of the cursor inputs: counts, path length and recording of emitted events."""

    produces = (CursorEvent,)

    @classmethod
    def views(cls, config: Any) -> list[Any]:
        """In the control space: the cursor with its last seconds as a trail, the clicks of
        the trial and where the person aims (``goal``), drawn small (constant on screen)."""
        from sparsectl.blueprint import Style, control_space

        return [
            control_space(
                "cursor",
                "click",
                "goal",
                styles=[
                    # sizes are in the data (UI points); the trails are the view's
                    Style("cursor", "Points2D", trail_s=3.0),
                    Style("click", "Points2D", trail_s=1e6),
                ],
            )
        ]

    def open(self) -> Any:
        super().open()
        self._n_events = 0
        self._n_clicks = 0
        self._path = 0.0
        self._last_z: FloatArray | None = None
        return self

    def _emit(
        self, t: float, z: FloatArray, click: bool = False, reset: bool = False
    ) -> CursorEvent:
        """Make, count and record one cursor event."""
        ev = CursorEvent(t=float(t), z=np.asarray(z, float), click=bool(click), reset=reset)
        if self._last_z is not None:
            self._path += float(np.linalg.norm(ev.z - self._last_z))
        self._last_z = ev.z
        self._n_events += 1
        if click:
            self._n_clicks += 1
        rec = self.recorder
        if rec.enabled:
            import rerun as rr

            # row(): one event per tick is buffered as raw values (no archetype per event)
            pos = ev.z.reshape(1, 2)
            rec.row("cursor", rr.Points2D, positions=pos, radii=-3.0, colors=_CURSOR_RGB)
            if click:
                rec.row("click", rr.Points2D, positions=pos, radii=-5.0, colors=_CLICK_RGB)
            if reset:
                rec.text("log", f"t={t:.3f} s: the person asked to start the trial over")
        return ev

    @property
    def cursor(self) -> FloatArray | None:
        """The last emitted control point."""
        return self.__dict__.get("_last_z")

    def metrics(self) -> dict[str, Any]:
        if "_n_events" not in self.__dict__:
            return {}
        return {
            "events": self._n_events,
            "clicks": self._n_clicks,
            "path_length": round(self._path, 6),
        }

    def poll(self, t: float) -> Sequence[Event]:  # pragma: no cover - abstract
        raise NotImplementedError
