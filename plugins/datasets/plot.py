"""The PNG figure of ``sparsectl data --plot``: marker trajectories, dropout and labels.

Drawn with matplotlib (Agg, no display): x, y and z of every marker against time (missing
samples break the lines), a dropout raster (one row per marker, red where it is missing) and,
when the recording has motion labels, a colour band along time with its legend.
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


def _figure(data: MarkerData, width: int, height: int) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    if data.n_frames == 0:
        raise UserError(f"{data.source}: nothing to plot (no frames)")
    assert data.labels is not None
    label_names = [str(x) for x in dict.fromkeys(data.labels.tolist()) if x]
    t = data.times
    t0, t1 = float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0
    rows = [3, 3, 3, 2] + ([1] if label_names else [])
    fig, axes = plt.subplots(
        len(rows),
        1,
        sharex=True,
        figsize=(width / _DPI, height / _DPI),
        dpi=_DPI,
        gridspec_kw={"height_ratios": rows},
    )
    fig.suptitle(f"{Path(data.source).name}: {data.n_frames} frames, {data.rate_hz:g} Hz")
    for axis, (ax, name) in enumerate(zip(axes[:3], "xyz", strict=False)):
        ax.plot(t, data.positions[:, :, axis], linewidth=0.8)  # NaN breaks each line
        ax.set_ylabel(f"{name} (m)")
    # the raster: every frame one column, so a dropout of one frame is one column wide
    missing = ~np.asarray(data.valid, bool)
    raster = np.where(missing.T[:, :, None], np.array(DROPOUT_RGB), np.array(PRESENT_RGB))
    extent = (t0, t1, len(data.names) - 0.5, -0.5)
    axes[3].imshow(raster.astype(np.uint8), aspect="auto", interpolation="nearest", extent=extent)
    axes[3].set_ylabel("dropout")
    if len(data.names) <= 30:
        axes[3].set_yticks(range(len(data.names)), data.names, fontsize=6)
    if label_names:
        codes = np.array([label_names.index(x) if x else -1 for x in data.labels.tolist()])
        band = np.where(
            (codes >= 0)[:, None],
            LABEL_PALETTE[np.maximum(codes, 0) % len(LABEL_PALETTE)],
            np.array([255, 255, 255], np.uint8),
        )
        axes[4].imshow(band[None], aspect="auto", interpolation="nearest", extent=(t0, t1, 1, 0))
        axes[4].set_yticks([])
        axes[4].set_ylabel("labels")
        handles = [
            Patch(color=LABEL_PALETTE[k % len(LABEL_PALETTE)] / 255, label=name)
            for k, name in enumerate(label_names)
        ]
        axes[4].legend(
            handles=handles,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.6),
            ncol=min(len(handles), 6),
            fontsize=8,
            frameon=False,
        )
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(t0, t1)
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
