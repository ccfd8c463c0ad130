"""``stereo``: seed 003's stereo localisation (a Bumblebee2-like pair) of the red object.

Two cameras with the same intrinsics, the right one ``baseline`` T to the right of the left along
its x axis, optical axes parallel: the pair is rectified by construction (epipolar lines are image
rows), which is what the seed's calibration and rectification step produces. The disparity
d = x_l - x_r comes from OpenCV block matching with 15-pixel SAD windows (``StereoBM``), or its
semi-global variant (``StereoSGBM``, Hirschmuller's smoothness penalties P1/P2); depth is
D = T f / d, and the 3D points come from reprojection with the Q matrix of
``cv2.stereoRectify``. The object is found with seed 003's colour segmentation
(:mod:`.color_segment`) in the left image; its depth is the median stereo depth over the blob
(block matching mismatches a uniform object's interior, its outline is reliable).

Uniformly coloured surfaces give block matching nothing to match. As an active stereo camera's
pattern projector does, the plugin modulates the brightness of the scene's bodies with a random
pattern (``texture``) over their own colours, so the red object stays red for segmentation.

Each frame's stereo depth is compared with the left camera's depth buffer: ``metrics()`` reports
the valid fraction and the median absolute error over the image and over the object.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugins.perception.base import CameraPerception, CameraPerceptionConfig
from sparsectl.plugins.perception.camera import Camera, CameraConfig, Frame, Intrinsics
from sparsectl.plugins.perception.color_segment import blob_depth, find_blob
from sparsectl.types import ObjectEstimate, Pose

__all__ = ["q_matrix", "disparity_to_depth", "compute_disparity", "Stereo"]


def q_matrix(k: Intrinsics, baseline: float) -> np.ndarray:
    """The 4 x 4 reprojection matrix of a rectified pair (OpenCV's convention).

    [X Y Z W]^T = Q [u v d 1]^T with Q = [[1,0,0,-cx],[0,1,0,-cy],[0,0,0,f],[0,0,1/T,0]]
    (equal principal points), so Z / W = f T / d.
    """
    return np.array(
        [
            [1.0, 0.0, 0.0, -k.cx],
            [0.0, 1.0, 0.0, -k.cy],
            [0.0, 0.0, 0.0, k.fx],
            [0.0, 0.0, 1.0 / baseline, 0.0],
        ]
    )


def q_from_opencv(k: Intrinsics, baseline: float) -> np.ndarray:
    """Q as ``cv2.stereoRectify`` computes it for this pair (no distortion, R = I)."""
    import cv2

    size = (k.width, k.height)
    out = cv2.stereoRectify(
        k.K,
        np.zeros(5),
        k.K,
        np.zeros(5),
        size,
        np.eye(3),
        np.array([[-baseline], [0.0], [0.0]]),
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=0,
    )
    return np.asarray(out[4], float)


def disparity_to_depth(disparity: np.ndarray, focal: float, baseline: float) -> np.ndarray:
    """Seed 003's triangulation D = T f / d (m); non-positive disparities give inf."""
    d = np.asarray(disparity, float)
    with np.errstate(divide="ignore"):
        return np.where(d > 0, baseline * focal / np.where(d > 0, d, 1.0), np.inf)


def compute_disparity(
    left: np.ndarray,
    right: np.ndarray,
    method: str = "bm",
    block: int = 15,
    num_disparities: int = 64,
    uniqueness: int = 10,
) -> np.ndarray:
    """Disparity (pixels, float; <= 0 where invalid) of a rectified grey or RGB pair."""
    import cv2

    def grey(img: np.ndarray) -> np.ndarray:
        return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)

    gl, gr = grey(left), grey(right)
    if method == "bm":
        matcher = cv2.StereoBM_create(  # type: ignore[attr-defined]
            numDisparities=num_disparities, blockSize=block
        )
        matcher.setUniquenessRatio(uniqueness)
        matcher.setTextureThreshold(5)
    elif method == "sgbm":
        # the penalties OpenCV's documentation suggests: P1 = 8 cn w^2, P2 = 32 cn w^2
        matcher = cv2.StereoSGBM_create(  # type: ignore[attr-defined]
            minDisparity=0,
            numDisparities=num_disparities,
            blockSize=block,
            P1=8 * block * block,
            P2=32 * block * block,
            uniquenessRatio=uniqueness,
            mode=cv2.STEREO_SGBM_MODE_SGBM,
        )
    else:
        raise ValueError(f"unknown stereo method {method!r} (bm or sgbm)")
    disp = matcher.compute(gl, gr).astype(np.float64) / 16.0  # fixed point, 4 fraction bits
    return disp


class Stereo(CameraPerception["Stereo.Config"]):
    """Seed 003's stereo camera: block matching, D = T f / d, Q reprojection, red-object search."""

    rate_hz = 20.0

    class Config(CameraPerceptionConfig):
        type: Literal["stereo"] = "stereo"
        camera: CameraConfig = Field(
            default_factory=lambda: CameraConfig(width=320, height=240),
            description="The left camera (Bumblebee2: 640x480 at 20 fps).",
        )
        baseline: float = Field(
            0.12, gt=0.01, le=1.0, description="Baseline T between the optical centres (m)."
        )
        method: Literal["bm", "sgbm"] = Field(
            "bm", description="Block matching (SAD) or its semi-global variant."
        )
        block: int = Field(15, ge=5, le=51, description="Matching window (pixels, odd).")
        num_disparities: int = Field(
            64, ge=16, le=256, multiple_of=16, description="Disparity search range (pixels)."
        )
        texture: list[str] | None = Field(
            None,
            description="Scene bodies given a random brightness pattern over their colour (a "
            "pattern projector's role); None: every body but the floor; []: none.",
        )
        target_rgb: tuple[float, float, float] = Field(
            (1.0, 0.0, 0.0), description="Colour of the object to localise (sRGB 0-1)."
        )
        threshold: float = Field(45.0, gt=0, le=200, description="Max a*b* colour distance.")
        min_area: int = Field(12, ge=1, description="Smallest blob accepted (pixels).")
        name: str = Field("red_object", description="Name given to the estimate.")
        locate: Literal["centroid", "median", "blob-disparity"] = Field(
            "centroid",
            description="The object's point: the blob's centroid (Harris diagonals) at its "
            "median stereo depth (seed 003); the median of the blob's stereo 3D points; or the "
            "disparity of the blob's centroid found in both images (a marker matched as one "
            "feature, d = x_l - x_r).",
        )
        center_depth: float = Field(
            0.0,
            ge=0,
            le=0.5,
            description="Move the located point this far on along the horizontal viewing "
            "direction: from the marker's visible surface to the object's axis (its radius, m).",
        )
        settle_frames: int = Field(
            0,
            ge=0,
            le=1000,
            description="Once this many frames have located the object, report their mean from "
            "then on (a static object; seed 003 stores the marker's initial coordinates, and the "
            "approaching hand occludes it later). 0: every frame anew.",
        )
        offset: tuple[float, float, float] = Field(
            (0.0, 0.0, 0.0),
            description="Added to the reported position (m, world): where the hand should go "
            "relative to the object (seed 003 reaches the marker itself: zero).",
        )

    def make_cameras(self) -> list[Camera]:
        return [Camera(self.config.camera), Camera(self.config.camera, offset=self.config.baseline)]

    def _after_open(self) -> None:
        if self.config.block % 2 == 0:
            raise ValueError(f"{self.name()}: block must be odd, got {self.config.block}")
        self._q = q_matrix(self.cameras[0].intrinsics, self.config.baseline)
        self._errors: list[dict[str, float]] = []
        labels = self.config.texture
        if labels is None:
            labels = [k for k in self.scene.bodies if k != "floor"]
        if labels:
            self._apply_texture(labels)

    def _apply_texture(self, labels: list[str]) -> None:
        import cv2

        # Grey levels 110-255 multiply each body's own colour, so the red object stays red.
        # PyBullet stretches a texture over each face: small objects get a coarse pattern
        # (a few cells per face), large ones (the table) a fine one.
        fine = self.rng.integers(110, 256, size=(128, 128), dtype=np.uint8)
        coarse = self.rng.integers(110, 256, size=(6, 6), dtype=np.uint8)
        tmp = Path(tempfile.mkdtemp(prefix="sparsectl-stereo-"))
        ids = []
        try:
            for k, grey in enumerate((fine, coarse)):
                path = tmp / f"pattern{k}.png"
                cv2.imwrite(str(path), np.repeat(grey[:, :, None], 3, axis=2))
                ids.append(self.sim.loadTexture(str(path)))
                path.unlink()
        finally:
            tmp.rmdir()
        for label in labels:
            if label not in self.scene.bodies:
                raise ValueError(
                    f"{self.name()}: texture names unknown scene body {label!r} "
                    f"(have: {', '.join(self.scene.bodies)})"
                )
            spec = self.scene.specs[label]
            from sparsectl.plugins.perception.object_pose import model_extents

            large = float(np.max(model_extents(spec))) > 0.2
            self.sim.changeVisualShape(
                self.scene.bodies[label],
                -1,
                textureUniqueId=ids[0] if large else ids[1],
                rgbaColor=list(spec.rgba),
            )

    @property
    def Q(self) -> np.ndarray:  # noqa: N802 - the usual name
        """The reprojection matrix of the pair (open() first)."""
        return np.asarray(self.__dict__["_q"])

    def disparity(self, left: Frame, right: Frame) -> np.ndarray:
        cfg = self.config
        return compute_disparity(left.rgb, right.rgb, cfg.method, cfg.block, cfg.num_disparities)

    def stereo_depth(self, left: Frame, right: Frame) -> tuple[np.ndarray, np.ndarray]:
        """Stereo depth (m, inf where no match) and the 3D points (H, W, 3), left camera frame."""
        import cv2

        disp = self.disparity(left, right)
        k = left.intrinsics
        depth = disparity_to_depth(disp, k.fx, self.config.baseline)
        pts = cv2.reprojectImageTo3D(disp.astype(np.float32), self.Q.astype(np.float32))
        return depth, np.asarray(pts, float)

    def process(self, frames: list[Frame]) -> list[ObjectEstimate]:
        cfg = self.config
        left, right = frames
        depth, pts = self.stereo_depth(left, right)
        self._last_depth = depth
        truth = left.depth
        valid = np.isfinite(depth) & np.isfinite(truth)
        err: dict[str, float] = {
            "valid_fraction": float(valid.mean()),
            "median_abs_error_m": float(np.median(np.abs(depth[valid] - truth[valid])))
            if valid.any()
            else float("nan"),
        }
        k = left.intrinsics
        blob = find_blob(left.rgb, cfg.target_rgb, cfg.threshold, cfg.min_area)
        self._last_blob = blob
        out: list[ObjectEstimate] = []
        settled = self.__dict__.get("_settle", [])
        if cfg.settle_frames and len(settled) >= cfg.settle_frames:
            # located for good: occlusion by the approaching hand no longer matters
            out.append(ObjectEstimate(cfg.name, Pose(np.mean(settled, axis=0)), 1.0))
            self._errors.append(err)
            return out
        if blob is None:
            self._last_error = "no pixels of the target colour"
        else:
            on = blob.mask & valid
            if on.any():
                err["object_median_abs_error_m"] = float(np.median(np.abs(depth[on] - truth[on])))
            # the whole blob's median: block matching leaves a uniform object's interior
            # unmatched or mismatched, its outline is reliable
            z = blob_depth(depth, blob, window=None)
            if not np.isfinite(z):
                self._last_error = "no stereo match on the target"
            else:
                u, v = blob.centroid
                point = self.cameras[0].pixel_to_world(left, float(u), float(v), z)
                if cfg.locate == "blob-disparity":
                    other = find_blob(right.rgb, cfg.target_rgb, cfg.threshold, cfg.min_area)
                    if other is None:
                        self._last_error = "target not in the right image"
                        self._errors.append(err)
                        return out
                    vl, ul = np.nonzero(blob.mask)
                    vr, ur = np.nonzero(other.mask)
                    d = float(ul.mean() - ur.mean())
                    if d <= 0:
                        self._last_error = "non-positive disparity of the target"
                        self._errors.append(err)
                        return out
                    zd = float(disparity_to_depth(np.array([d]), k.fx, cfg.baseline)[0])
                    point = self.cameras[0].pixel_to_world(
                        left, float(ul.mean()), float(vl.mean()), zd
                    )
                if cfg.locate == "median":
                    from sparsectl.plugins.perception.camera import Frame

                    stereo = Frame(left.rgb, depth, left.seg, left.rotation, left.position, k)
                    pts, _ = self.cameras[0].deproject(stereo, blob.mask)
                    point = np.median(pts, axis=0)
                ray = point - left.position
                ray[2] = 0.0
                if cfg.center_depth > 0 and np.linalg.norm(ray) > 1e-9:
                    point = point + cfg.center_depth * ray / np.linalg.norm(ray)
                point = point + np.asarray(cfg.offset)
                if cfg.settle_frames:
                    seen = self.__dict__.setdefault("_settle", [])
                    if len(seen) < cfg.settle_frames:
                        seen.append(point)
                    point = np.mean(seen, axis=0)
                conf = float(on.sum() / max(1, blob.area))  # the blob's share with a stereo match
                out.append(ObjectEstimate(cfg.name, Pose(point), conf))
        self._errors.append(err)
        for key, value in err.items():
            self.recorder.scalar(f"stereo/{key}", value)
        return out

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        errs = self.__dict__.get("_errors") or []
        if errs:
            keys = sorted({k for e in errs for k in e})
            out["disparity"] = {
                k: round(float(np.nanmean([e.get(k, np.nan) for e in errs])), 6) for k in keys
            }
        return out

    def log_frames(self, frames: list[Frame], estimates: Any) -> None:
        super().log_frames(frames, estimates)
        import rerun as rr

        depth = self.__dict__.get("_last_depth")
        if depth is not None:
            d = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
            self.recorder.log("camera0/image/stereo_depth", rr.DepthImage(d, meter=1.0))
        blob = self.__dict__.get("_last_blob")
        if blob is not None:
            self.recorder.log(
                "camera0/image/mask", rr.SegmentationImage(blob.mask.astype(np.uint8))
            )
