"""What the ``subspace`` planner draws in Rerun's ``/embedding`` view.

Once, when the planner opens: the named poses the tasks aim for (the training points and their
sequence are the embedder's own, its ``log_fitted``). Every ``record_every`` ticks: the phase
(a scalar), the cursor and the robot's pose seen from the control space. Rerun is imported only
when a recording is on.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from sparsectl.plugins.grasp.subspace.extras import FittedEmbedding
from sparsectl.plugins.grasp.subspace.phases import PHASES, Phase
from sparsectl.plugins.grasp.subspace.tasks import Task, named_control_point
from sparsectl.types import FloatArray, PoseSequence

if TYPE_CHECKING:
    from sparsectl.recording import Recorder

__all__ = ["ControlSpaceDrawing"]

_PLANNER_CURSOR_RGB = np.array([[255, 0, 0]], np.uint8)
_ROBOT_RGB = np.array([[0, 160, 255]], np.uint8)


class ControlSpaceDrawing:
    """Draws the control space and, on logged ticks, where the cursor and the robot are in it.

    ``ik``: the robot's fingertip IK (None: the robot is not drawn); ``retarget_factor``: robot
    / human hand size, to see the robot's tips as human tips.
    """

    def __init__(
        self,
        recorder: Recorder,
        embedder: Any,
        data: PoseSequence | None,
        fit: FittedEmbedding,
        ik: Any,
        *,
        retarget_factor: float,
        record_every: int,
    ) -> None:
        self._rec = recorder
        self._embedder = embedder
        self._data = data
        self._fit = fit
        self._ik = ik
        self._factor = retarget_factor
        self._every = record_every
        self._logged_ticks = 0  # logged ticks with a cursor point
        self._q_logged: FloatArray | None = None  # the robot pose drawn last

    def control_space(self, tasks: list[Task]) -> None:
        """The named poses the tasks aim for (static), one entity with a label each. The
        training points and their sequence are the embedder's own (``log_fitted``)."""
        rec = self._rec
        if not rec.enabled or self._fit.embedding is None or self._data is None:
            return
        import rerun as rr

        targets = [
            name for task in tasks for name in (task.preshape, task.target) if name is not None
        ]
        targets = list(dict.fromkeys(targets))  # a pose two tasks aim for is drawn once
        if targets:
            rec.log(
                "/embedding/targets",
                rr.Points2D(
                    [named_control_point(self._embedder, self._data, name) for name in targets],
                    radii=-6.0,  # UI points: constant on screen whatever the zoom
                    labels=targets,
                    show_labels=True,
                    colors=[[255, 200, 0]],
                ),
                static=True,
            )

    def tick(self, index: int, phase: Phase, z: FloatArray | None, q: FloatArray | None) -> None:
        """Tick ``index``: the phase, the cursor ``z`` and the robot at joint targets ``q``."""
        rec = self._rec
        if not rec.enabled or index % self._every:
            return
        rec.scalar("phase_index", float(PHASES.index(phase)))
        if z is None:
            return
        import rerun as rr

        # row(): buffered raw values, no archetype built per tick
        rec.row(
            "/embedding/cursor",
            rr.Points2D,
            positions=z.reshape(1, 2),
            radii=-4.0,  # UI points
            colors=_PLANNER_CURSOR_RGB,
        )
        self._robot_in_space(rr, q)

    def _robot_in_space(self, rr: Any, q: FloatArray | None) -> None:
        """The robot's pose seen from the control space (its tips as human tips), on every
        third logged tick and only when it moved since (``to_control`` is the costly part of a
        logged tick: about 0.17 ms for Isomap's out-of-sample extension)."""
        self._logged_ticks += 1
        if q is None or self._ik is None or self._logged_ticks % 3 != 1:
            return
        last = self._q_logged
        if last is not None and float(np.abs(q - last).max()) < 1e-3:
            return
        self._q_logged = q.copy()
        tips = self._ik.forward(q) / self._factor
        try:
            zr = self._embedder.to_control(tips.reshape(-1))
        except ValueError:
            return
        self._rec.row(
            "/embedding/robot",
            rr.Points2D,
            positions=np.reshape(zr, (1, 2)),
            radii=-4.0,  # UI points
            colors=_ROBOT_RGB,
        )
