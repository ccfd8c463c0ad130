"""``rgbd``: seed 004's depth-camera scene processing (its Fig. 6), object by object.

Each frame: depth to a world point cloud, then :func:`~sparsectl.plugins.perception.cloud.
segment_objects` (voxel subsampling, statistical outlier filter, workspace limit, table plane
removal, local highest point, region growing on the full-resolution cloud). Each object's
points give a box standing on the table plane (:func:`footprint_box`): the minimum-area
rectangle of the points projected on the plane (rotating calipers on the convex hull) and the
height of the highest point. The estimate is that box's centre, with the rectangle's yaw.

Objects are reported highest first; the name is ``object0``, ``object1``... The seeds' RGB-D
camera (a RealSense D415) runs at up to 60 fps; the default rate here is 30 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, TypeVar

import numpy as np
from pydantic import Field

from sparsectl.plugins.perception.base import CameraPerception, CameraPerceptionConfig
from sparsectl.plugins.perception.camera import Frame
from sparsectl.plugins.perception.cloud import CloudSegment, SegmentStats, segment_objects
from sparsectl.types import ObjectEstimate, Pose

__all__ = ["BoxFit", "min_area_rect", "footprint_box", "RGBD"]


@dataclass
class BoxFit:
    """A box on a plane: centre (3,), rotation (3 x 3, columns = box axes), full extents (3,)."""

    center: np.ndarray
    rotation: np.ndarray
    extents: np.ndarray

    def corners(self) -> np.ndarray:
        """The 8 corners (8, 3) in the world."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return np.asarray(self.center + (signs * self.extents / 2) @ self.rotation.T)


def min_area_rect(xy: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Minimum-area bounding rectangle of 2D points: centre (2,), angle (rad), sides (2,).

    Rotating calipers: the optimal rectangle has a side collinear with a convex hull edge, so
    only the hull edges' directions are tried. The angle is that of the first side, in
    [-pi/2, pi/2); sides are (along the angle, across it).
    """
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(xy, float)
    try:
        hull = pts[ConvexHull(pts).vertices]
    except (QhullError, ValueError):  # collinear or too few points
        hull = pts
    if len(hull) < 2:
        return (hull.mean(axis=0) if len(hull) else np.zeros(2)), 0.0, np.zeros(2)
    edges = np.diff(np.vstack([hull, hull[:1]]), axis=0)
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2))
    best: tuple[float, float, np.ndarray, np.ndarray] | None = None
    for a in angles:
        c, s = np.cos(a), np.sin(a)
        rot = np.array([[c, s], [-s, c]])  # world -> rectangle frame
        local = hull @ rot.T
        lo, hi = local.min(axis=0), local.max(axis=0)
        area = float(np.prod(hi - lo))
        if best is None or area < best[0]:
            best = (area, float(a), lo, hi)
    assert best is not None
    _, a, lo, hi = best
    c, s = np.cos(a), np.sin(a)
    centre = np.array([[c, -s], [s, c]]) @ ((lo + hi) / 2)
    sides = hi - lo
    angle = (a + np.pi / 2) % np.pi - np.pi / 2
    return centre, float(angle), sides


def footprint_box(points: np.ndarray, normal: np.ndarray, d: float) -> BoxFit:
    """The box standing on the plane n.x + d = 0 that holds the points (see module docs)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    # an in-plane basis whose first axis is the world x projected (stable yaw reference)
    e1 = np.array([1.0, 0.0, 0.0]) - n[0] * n
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.array([0.0, 1.0, 0.0]) - n[1] * n
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    pts = np.asarray(points, float)
    height_above = pts @ n + d
    top = float(height_above.max())
    xy = np.column_stack([pts @ e1, pts @ e2])
    centre2, angle, sides = min_area_rect(xy)
    origin = -d * n  # the plane point nearest the world origin
    centre = origin + centre2[0] * e1 + centre2[1] * e2 + n * (top / 2)
    a1 = np.cos(angle) * e1 + np.sin(angle) * e2
    a2 = np.cross(n, a1)
    rot = np.column_stack([a1, a2, n])
    return BoxFit(centre, rot, np.array([sides[0], sides[1], top]))


RGBDConfigT = TypeVar("RGBDConfigT", bound="RGBD.Config")


class RGBD(CameraPerception[RGBDConfigT]):
    """Seed 004's RGB-D processing: every object on the table as a box standing on it."""

    rate_hz = 30.0

    class Config(CameraPerceptionConfig):
        type: Literal["rgbd"] = "rgbd"
        rate_hz: float = Field(30.0, gt=0, le=240, description="Frame rate (Hz); D415: <= 60.")
        voxel: float = Field(0.01, gt=0, le=0.05, description="Voxel edge of subsampling (m).")
        outlier_k: int = Field(8, ge=2, le=64, description="Neighbours of the outlier filter.")
        outlier_std: float = Field(
            2.0, gt=0, le=10, description="Outlier filter: max mean-distance z-score."
        )
        plane_threshold: float = Field(
            0.006, gt=0, le=0.05, description="Table plane inlier distance (m)."
        )
        grow_radius: float = Field(
            0.015, gt=0, le=0.1, description="Region growing step: the gap that separates (m)."
        )
        min_points: int = Field(30, ge=3, description="Fewest points an object may have.")
        max_objects: int = Field(4, ge=1, le=32, description="Most objects reported per frame.")

    def segments(self, frame: Frame) -> tuple[list[CloudSegment], SegmentStats]:
        """The objects' clouds in a frame, highest first, and the step sizes."""
        cfg = self.config
        cloud, idx = self.cameras[0].deproject(frame)
        stats = SegmentStats()
        segs = segment_objects(
            cloud,
            self.rng,
            workspace=cfg.workspace,
            voxel=cfg.voxel,
            outlier_k=cfg.outlier_k,
            outlier_std=cfg.outlier_std,
            plane_threshold=cfg.plane_threshold,
            grow_radius=cfg.grow_radius,
            min_points=cfg.min_points,
            max_objects=cfg.max_objects,
            stats=stats,
        )
        for s in segs:
            s.indices = idx[s.indices]  # flat pixel indices of each object's points
        self._last = (cloud, segs)
        if not segs:
            self._last_error = (
                "no points in the workspace"
                if stats.cropped == 0
                else "no table plane"
                if not stats.plane_found
                else "nothing above the table"
            )
        return segs, stats

    def boxes(self) -> list[BoxFit]:
        """The boxes fitted to the objects of the last frame (for planners' obstacles)."""
        return list(self.__dict__.get("_boxes", []))

    def process(self, frames: list[Frame]) -> list[ObjectEstimate]:
        segs, _ = self.segments(frames[0])
        out = []
        self._boxes = [footprint_box(seg.points, *seg.plane) for seg in segs]
        for k, (seg, box) in enumerate(zip(segs, self._boxes, strict=True)):
            from sparsectl.geometry import matrix_to_quat

            conf = float(min(1.0, len(seg.points) / (10.0 * self.config.min_points)))
            out.append(
                ObjectEstimate(f"object{k}", Pose(box.center, matrix_to_quat(box.rotation)), conf)
            )
        return out

    def log_frames(self, frames: list[Frame], estimates: Any) -> None:
        super().log_frames(frames, estimates)
        last = self.__dict__.get("_last")
        if last is None:
            return
        import rerun as rr

        cloud, segs = last
        self.recorder.log("cloud", rr.Points3D(cloud[::4], colors=[160, 160, 160], radii=0.002))
        for k, seg in enumerate(segs):
            self.recorder.log(
                f"objects/{k}", rr.Points3D(seg.points, colors=[255, 120, 0], radii=0.002)
            )
        h, w = frames[0].depth.shape
        labels = np.zeros(h * w, np.uint8)
        for k, seg in enumerate(segs):
            labels[seg.indices] = k + 1
        self.recorder.log("camera0/image/objects", rr.SegmentationImage(labels.reshape(h, w)))
