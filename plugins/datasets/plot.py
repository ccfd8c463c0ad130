"""The PNG figure of ``sparsectl data --plot``: marker trajectories, dropout and labels.

Drawn with matplotlib (Agg, no display), panels that fit the data: for markers x, y and z of
every marker against time (missing samples break the lines) and a dropout raster (one row per
marker, red where it is missing); for joint angles the angles against time and a raster of
non-finite cells; when the recording has motion labels, a colour band along time with its
legend. Segments (trials, files) follow one another on the time axis, separated by grey lines;
no line joins two segments.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sparsectl.errors import UserError
from sparsectl.plugins.datasets.markers import MarkerData

__all__ = ["DROPOUT_RGB", "LABEL_PALETTE", "plot_markers", "render"]

DROPOUT_RGB = (230, 0, 0)  # not a marker colour, so dropout never reads as a trajectory
PRESENT_RGB = (225, 235, 225)
LABEL_PALETTE = np.array(
    [
        (166, 206, 227),
        (178, 223, 138),
        (251, 154, 153),
        (253, 191, 111),
        (202, 178, 214),
        (255, 255, 153),
        (31, 120, 180),
        (51, 160, 44),
        (227, 26, 28),
        (255, 127, 0),
        (106, 61, 154),
        (177, 89, 40),
    ],
    np.uint8,
)
"""Colours of the motion labels (ColorBrewer's Paired), in the order the labels first appear."""

_DPI = 100


def _broken(t: np.ndarray, values: np.ndarray, starts: np.ndarray) -> tuple[Any, Any]:
    """Times and values with a NaN row before every segment start, so no line joins two
    segments."""
    t_out = np.insert(t.astype(np.float64), starts, np.nan)
    v_out = np.insert(values.astype(np.float64), starts, np.nan, axis=0)
    return t_out, v_out


def _raster(ax: Any, missing: np.ndarray, names: list[str], extent: tuple, label: str) -> None:
    """One row per channel, red where it is missing or non-finite."""
    raster = np.where(missing.T[:, :, None], np.array(DROPOUT_RGB), np.array(PRESENT_RGB))
    ax.imshow(raster.astype(np.uint8), aspect="auto", interpolation="nearest", extent=extent)
    ax.set_ylabel(label)
    if len(names) <= 30:
        ax.set_yticks(range(len(names)), names, fontsize=6)


def _figure(data: MarkerData, width: int, height: int) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from sparsectl.plugins.datasets.processing import sequence_times

    if data.n_frames == 0:
        raise UserError(f"{data.source}: nothing to plot (no frames)")
    assert data.labels is not None
    label_names = [str(x) for x in dict.fromkeys(data.labels.tolist()) if x]
    # segments one after another on one axis (each restarts its own clock)
    t = sequence_times(data)
    starts = np.array([a for a, _ in data.segment_bounds()[1:]], dtype=np.intp)
    t0, t1 = float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0
    q = data.frame_arrays.get("joint_angles")
    joints = np.asarray(q, dtype=np.float64) if q is not None and np.ndim(q) == 2 else None
    has_markers = len(data.names) > 0
    panels = (["x", "y", "z", "dropout"] if has_markers else []) + (
        ["joints", "joint-raster"] if joints is not None else []
    )
    if not panels:
        raise UserError(f"{data.source}: nothing to plot (no marker or joint columns)")
    panels += ["labels"] if label_names else []
    ratios = {"x": 3, "y": 3, "z": 3, "dropout": 2, "joints": 5, "joint-raster": 2, "labels": 1}
    fig, axes = plt.subplots(
        len(panels),
        1,
        sharex=True,
        figsize=(width / _DPI, height / _DPI),
        dpi=_DPI,
        gridspec_kw={"height_ratios": [ratios[p] for p in panels]},
        squeeze=False,
    )
    ax_of = dict(zip(panels, axes[:, 0], strict=True))
    extra = f", {len(starts) + 1} segments" if len(starts) else ""
    fig.suptitle(f"{Path(data.source).name}: {data.n_frames} frames, {data.rate_hz:g} Hz{extra}")
    extent: tuple[float, float, float, float]
    if has_markers:
        for axis, name in enumerate("xyz"):
            tb, vb = _broken(t, data.positions[:, :, axis], starts)
            ax_of[name].plot(tb, vb, linewidth=0.8)  # NaN breaks each line
            ax_of[name].set_ylabel(f"{name} (m)")
        # the raster: every frame one column, so a dropout of one frame is one column wide
        extent = (t0, t1, len(data.names) - 0.5, -0.5)
        _raster(
            ax_of["dropout"], ~np.asarray(data.valid, bool), list(data.names), extent, "dropout"
        )
    if joints is not None:
        jn = [str(n) for n in data.meta.get("joint_names", ())]
        jn = jn if len(jn) == joints.shape[1] else [f"q{j}" for j in range(joints.shape[1])]
        tb, vb = _broken(t, joints, starts)
        ax_of["joints"].plot(tb, vb, linewidth=0.8)
        ax_of["joints"].set_ylabel("joint angle (rad)")
        extent = (t0, t1, joints.shape[1] - 0.5, -0.5)
        _raster(ax_of["joint-raster"], ~np.isfinite(joints), jn, extent, "non-finite")
    if len(starts) and len(starts) <= 200:
        for ax in axes[:, 0]:
            for b in t[starts]:
                ax.axvline(float(b), color="0.6", linewidth=0.5, zorder=0)
    if label_names:
        codes = np.array([label_names.index(x) if x else -1 for x in data.labels.tolist()])
        band = np.where(
            (codes >= 0)[:, None],
            LABEL_PALETTE[np.maximum(codes, 0) % len(LABEL_PALETTE)],
            np.array([255, 255, 255], np.uint8),
        )
        ax = ax_of["labels"]
        ax.imshow(band[None], aspect="auto", interpolation="nearest", extent=(t0, t1, 1, 0))
        ax.set_yticks([])
        ax.set_ylabel("labels")
        handles = [
            Patch(color=LABEL_PALETTE[k % len(LABEL_PALETTE)] / 255, label=name)
            for k, name in enumerate(label_names)
        ]
        ax.legend(
            handles=handles,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.6),
            ncol=min(len(handles), 6),
            fontsize=8,
            frameon=False,
        )
    axes[-1, 0].set_xlabel("time (s)" + (", segments one after another" if len(starts) else ""))
    axes[-1, 0].set_xlim(t0, t1)
    fig.tight_layout()
    return fig


def render(data: MarkerData, width: int = 1200, height: int = 900) -> np.ndarray:
    """The figure as an RGB image (height, width, 3) uint8."""
    import matplotlib.pyplot as plt

    fig = _figure(data, width, height)
    try:
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
    finally:
        plt.close(fig)


def plot_markers(data: MarkerData, path: str | Path, width: int = 1200, height: int = 900) -> None:
    """Write the figure of ``data`` as a PNG file."""
    import matplotlib.pyplot as plt

    fig = _figure(data, width, height)
    try:
        fig.savefig(path, format="png", dpi=_DPI)
    except OSError as exc:
        raise UserError(f"{path}: cannot write the plot ({exc.strerror})") from None
    finally:
        plt.close(fig)
