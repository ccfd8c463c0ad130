"""Logging a dataset to Rerun: the markers along the recording's own timeline.

The run's timelines (``tick``, ``sim_time``) belong to the control loop; motion capture has its
own clock, so the markers go on a ``mocap_time`` timeline in one bulk ``send_columns`` call
(one chunk, not one log call per frame). Missing markers are left out of their frame. Segments
(trials, files, each on its own clock) follow one another on that timeline, as in
``sparsectl data --plot``. Data without markers (joint angles only) logs nothing here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sparsectl.plugins.datasets.markers import MarkerData

TIMELINE = "mocap_time"


def log_markers(recorder: Any, data: MarkerData, path: str = "markers") -> bool:
    """Send every frame's seen markers (with their names) to ``recorder``; False if disabled."""
    if not getattr(recorder, "enabled", False) or data.n_frames == 0 or not data.names:
        return False
    import rerun as rr

    from sparsectl.plugins.datasets.processing import sequence_times

    valid = data.valid
    names = np.broadcast_to(np.array(data.names, dtype=str), valid.shape)[valid]
    recorder.send_columns(
        path,
        indexes=[rr.TimeColumn(TIMELINE, duration=sequence_times(data) - data.times[0])],
        columns=rr.Points3D.columns(
            positions=data.positions[valid], labels=names.tolist()
        ).partition(valid.sum(axis=1).tolist()),
    )
    return True
