"""``color-segment``: seed 003's colour marker localisation on an RGB-D frame.

Seed 003 (Sec. III-B): convert the image to CIE L*a*b*, take the Euclidean distance of each
pixel's (a*, b*) to the target colour's (red), threshold it, keep the object's connected
component, find its corners with the Harris detector and the centroid where the diagonals of
the corner quadrilateral cross; the centroid's depth comes from the point cloud. Here the depth
is the camera's depth image (the median over the blob's pixels near the centroid, robust to the
holes and flying pixels of a real sensor); the ``stereo`` plugin uses the same segmentation with
stereo depth instead.

The estimate is the 3D point on the visible surface at the centroid (what the seed tracks): it is
within about half the object's size of its centre.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugins.perception.base import CameraPerception, CameraPerceptionConfig
from sparsectl.plugins.perception.camera import Frame
from sparsectl.types import ObjectEstimate, Pose

__all__ = [
    "srgb_to_lab",
    "ab_distance",
    "Blob",
    "find_blob",
    "harris_corners",
    "diagonal_centroid",
    "ColorSegment",
]

# D65 reference white and the sRGB -> XYZ matrix (IEC 61966-2-1)
_WHITE = np.array([0.95047, 1.0, 1.08883])
_M = np.array(
    [
        [0.4124564, 0.3575761, 0.1804375],
        [0.2126729, 0.7151522, 0.0721750],
        [0.0193339, 0.1191920, 0.9503041],
    ]
)


def srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """CIE L*a*b* (D65) of sRGB colours, uint8 0-255 or float 0-1, shape (..., 3).

    The CIE 1976 formulas: linearise sRGB, XYZ by the sRGB matrix, f(t) = t^(1/3) above
    (6/29)^3 and t / (3 (6/29)^2) + 4/29 below; L* = 116 f(Y) - 16, a* = 500 (f(X) - f(Y)),
    b* = 200 (f(Y) - f(Z)). Pure red is (53.24, 80.09, 67.20).
    """
    c = np.asarray(rgb, dtype=np.float64)
    if np.issubdtype(np.asarray(rgb).dtype, np.integer):
        c = c / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = lin @ _M.T / _WHITE
    eps = (6 / 29) ** 3
    f = np.where(xyz > eps, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    lab = np.empty_like(f)
    lab[..., 0] = 116 * f[..., 1] - 16
    lab[..., 1] = 500 * (f[..., 0] - f[..., 1])
    lab[..., 2] = 200 * (f[..., 1] - f[..., 2])
    return lab


def ab_distance(lab: np.ndarray, target_lab: np.ndarray) -> np.ndarray:
    """Seed 003's colour distance: Euclidean in the (a*, b*) plane (lightness ignored)."""
    d = lab[..., 1:3] - np.asarray(target_lab, float)[1:3]
    return np.asarray(np.hypot(d[..., 0], d[..., 1]))


def image_lab(rgb: np.ndarray) -> np.ndarray:
    """L*a*b* of a uint8 image with OpenCV (fast path; same formulas as :func:`srgb_to_lab`)."""
    import cv2

    return np.asarray(cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab), float)


@dataclass
class Blob:
    """The target's connected component: mask, area, corners (4, 2) and centroid (u, v)."""

    mask: np.ndarray
    area: int
    corners: np.ndarray
    centroid: np.ndarray
    method: str = "harris-diagonals"


def find_blob(
    rgb: np.ndarray,
    target_rgb: tuple[float, float, float] = (1.0, 0.0, 0.0),
    threshold: float = 45.0,
    min_area: int = 12,
) -> Blob | None:
    """The largest connected region whose a*b* distance to ``target_rgb`` is below threshold.

    Returns None when no region of at least ``min_area`` pixels exists (target not in view).
    """
    import cv2

    lab = image_lab(rgb)
    target = srgb_to_lab(np.asarray(target_rgb, float))
    mask = (ab_distance(lab, target) < threshold).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    areas = stats[1:, cv2.CC_STAT_AREA]
    best = 1 + int(np.argmax(areas))
    if int(areas[best - 1]) < min_area:
        return None
    blob = labels == best
    corners = harris_corners(blob)
    area = int(areas[best - 1])
    # The diagonals' crossing needs a proper quadrilateral: for a round or oblique blob the
    # four extreme corners can nearly coincide (a cylinder seen from above); then the centroid
    # is the blob's centre of mass instead.
    x, y = corners[:, 0], corners[:, 1]
    quad = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    if quad >= 0.5 * area:
        centroid, method = diagonal_centroid(corners), "harris-diagonals"
    else:
        vs, us = np.nonzero(blob)
        centroid, method = np.array([us.mean(), vs.mean()]), "moments"
    return Blob(blob, area, corners, centroid, method)


def harris_corners(mask: np.ndarray, k: float = 0.04, quality: float = 0.05) -> np.ndarray:
    """Four corners (u, v) of a blob from the Harris response of its (smoothed) mask.

    Harris responses above ``quality`` x the maximum are candidate corners; of these, the four
    extreme ones along the image diagonals (max of +-u +-v) form the quadrilateral, ordered
    top-left, top-right, bottom-right, bottom-left. A blob with too few responses (a tiny or
    round one) falls back to the extreme pixels of the mask itself.
    """
    import cv2

    img = cv2.GaussianBlur(mask.astype(np.float32), (3, 3), 0)
    resp = cv2.cornerHarris(img, blockSize=2, ksize=3, k=k)
    vs, us = np.nonzero(resp > quality * max(float(resp.max()), 1e-12))
    if len(us) < 4:
        vs, us = np.nonzero(mask)
    pts = np.column_stack([us, vs]).astype(float)
    s, d = pts[:, 0] + pts[:, 1], pts[:, 0] - pts[:, 1]
    return np.array([pts[np.argmin(s)], pts[np.argmax(d)], pts[np.argmax(s)], pts[np.argmin(d)]])


def diagonal_centroid(corners: np.ndarray) -> np.ndarray:
    """Where the diagonals (0-2 and 1-3) of a quadrilateral cross; their midpoint if parallel."""
    p0, p1, p2, p3 = np.asarray(corners, float)
    d1, d2 = p2 - p0, p3 - p1
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-9:
        return np.asarray((p0 + p1 + p2 + p3) / 4.0)
    w = p1 - p0
    s = (w[0] * d2[1] - w[1] * d2[0]) / den
    return np.asarray(p0 + s * d1)


def blob_depth(depth: np.ndarray, blob: Blob, window: int | None = 2) -> float:
    """Median finite depth of the blob's pixels within ``window`` px of the centroid (m).

    ``window=None`` takes the whole blob. Widens to the whole blob when the window has no
    valid depth; NaN when the blob has none.
    """
    if window is None:
        vals = depth[blob.mask]
        vals = vals[np.isfinite(vals)]
        return float(np.median(vals)) if len(vals) else float("nan")
    u, v = np.round(blob.centroid).astype(int)
    h, w = depth.shape
    v0, v1 = max(0, v - window), min(h, v + window + 1)
    u0, u1 = max(0, u - window), min(w, u + window + 1)
    patch = depth[v0:v1, u0:u1][blob.mask[v0:v1, u0:u1]]
    patch = patch[np.isfinite(patch)]
    if len(patch) == 0:
        patch = depth[blob.mask]
        patch = patch[np.isfinite(patch)]
    return float(np.median(patch)) if len(patch) else float("nan")


class ColorSegment(CameraPerception["ColorSegment.Config"]):
    """Seed 003's red-marker localisation (L*a*b* threshold, Harris corners) on RGB-D depth."""

    class Config(CameraPerceptionConfig):
        type: Literal["color-segment"] = "color-segment"
        target_rgb: tuple[float, float, float] = Field(
            (1.0, 0.0, 0.0), description="Target colour (sRGB 0-1); seed 003 uses red."
        )
        threshold: float = Field(
            45.0, gt=0, le=200, description="Max a*b* distance to the target colour."
        )
        min_area: int = Field(12, ge=1, description="Smallest blob accepted (pixels).")
        name: str = Field("red_object", description="Name given to the estimate.")

    def locate(
        self, frame: Frame, depth: np.ndarray | None = None
    ) -> tuple[Blob | None, np.ndarray | None]:
        """Blob and the 3D point at its centroid (None, None when not found)."""
        cfg = self.config
        self._last_blob = None
        blob = find_blob(frame.rgb, cfg.target_rgb, cfg.threshold, cfg.min_area)
        if blob is None:
            self._last_error = "no pixels of the target colour"
            return None, None
        self._last_blob = blob
        z = blob_depth(frame.depth if depth is None else depth, blob)
        if not np.isfinite(z):
            self._last_error = "no depth at the target"
            return blob, None
        u, v = blob.centroid
        return blob, self.cameras[0].pixel_to_world(frame, float(u), float(v), z)

    def process(self, frames: list[Frame]) -> list[ObjectEstimate]:
        blob, point = self.locate(frames[0])
        if blob is None or point is None:
            return []
        conf = float(min(1.0, blob.area / (4.0 * self.config.min_area)))
        return [ObjectEstimate(self.config.name, Pose(point), conf)]

    def log_frames(self, frames: list[Frame], estimates: Any) -> None:
        super().log_frames(frames, estimates)
        blob = self.__dict__.get("_last_blob")
        if blob is None:
            return
        import rerun as rr

        self.recorder.log("camera0/image/mask", rr.SegmentationImage(blob.mask.astype(np.uint8)))
        self.recorder.log(
            "camera0/image/corners",
            rr.Points2D(np.vstack([blob.corners, blob.centroid]), radii=1.5, colors=[255, 255, 0]),
        )
