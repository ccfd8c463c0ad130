"""What the camera-based perception plugins share: the world they look at, rendering, scoring.

A plugin renders through the PyBullet client of the robot in its context (``robot.sim``, see
:class:`~sparsectl.plugins.robots.bullet.robot.BulletRobot`), so it sees the robot's scene.
Standalone (no robot: tests, benchmarks, a notebook) it builds its own headless world from
``scene``.

Object poses come from the images only. The simulator's ground truth (``scene.pose``) is read
only by :meth:`CameraPerception.truth` to *score* estimates, never to make them. The robot's own
pixels are removed with the segmentation mask (``self_filter``): the stand-in for the URDF
self-filter of a real system, which renders the robot's known geometry to mask it out.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, ClassVar, TypeVar

import numpy as np
from pydantic import Field

from sparsectl.plugin import Perception, PluginConfig
from sparsectl.plugins.perception.camera import Camera, CameraConfig, Frame
from sparsectl.plugins.robots.bullet.scene import SceneConfig, SceneObject
from sparsectl.types import ObjectEstimate

__all__ = ["CameraPerceptionConfig", "CameraPerception", "default_scene"]


def default_scene() -> SceneConfig:
    """The standalone scene: the table with a red cube near its centre."""
    return SceneConfig(objects=[SceneObject(name="red_target", position=(0.15, 0.0), yaw=0.3)])


class CameraPerceptionConfig(PluginConfig):
    """Fields every camera-based perception plugin has."""

    camera: CameraConfig = Field(default_factory=CameraConfig, description="The camera.")
    scene: SceneConfig = Field(
        default_factory=default_scene,
        description="World built when no robot is in the context (standalone use only).",
    )
    target: str | None = Field(
        None,
        description="Scene label whose true pose scores the estimates (scoring only); "
        "None: the nearest scene object to each estimate.",
    )
    workspace: tuple[float, float, float, float, float, float] = Field(
        (-0.4, 0.45, -0.6, 0.6, 0.6, 1.3),
        description="x_min, x_max, y_min, y_max, z_min, z_max of the region searched (m, world).",
    )
    rate_hz: float = Field(
        20.0, gt=0, le=240, description="How often estimate() runs in a pipeline (Hz)."
    )
    self_filter: bool = Field(True, description="Remove the robot's own pixels before processing.")
    record_images: bool = Field(True, description="Log images and clouds to the recording.")
    seed_noise: bool = Field(
        True, description="Draw the camera noise from the plugin's seeded generator."
    )


CameraConfigT = TypeVar("CameraConfigT", bound="CameraPerceptionConfig")


class CameraPerception(Perception[CameraConfigT]):
    """Base of the camera plugins: subclasses implement :meth:`process` (a frame -> estimates)."""

    rate_hz: ClassVar[float | None] = 20.0
    _last_error: str = ""

    def __init__(self, config: Any = None, **context: Any) -> None:
        super().__init__(config, **context)
        # The pipeline reads ``rate_hz`` from the instance: the configured rate shadows the
        # class default (the framework has no per-config rate field yet).
        self.__dict__["rate_hz"] = float(self.config.rate_hz)
        self._frames = 0
        self._empty = 0
        self._process_s: list[float] = []
        self._render_s: list[float] = []
        self._scores: list[dict[str, float]] = []
        self._last_error = ""

    # ------------------------------------------------------------------ world

    @classmethod
    def views(cls, config: Any) -> list[Any]:
        """The cameras, estimates and truth in the Scene (not framed on: a camera may stand
        well off the table); the first camera's image with the detections drawn on it, its
        depth apart (it would hide the image); the estimate's error against the truth (m) and
        the stereo depth's quality when there is one."""
        from sparsectl.blueprint import image, scene, series

        cam = "camera0/image"
        return [
            scene("**"),
            image("Camera", cam, f"{cam}/**", f"- {cam}/depth", f"- {cam}/stereo_depth"),
            image("Depth", cam, f"{cam}/depth", f"{cam}/stereo_depth"),
            series("Estimate error", "score/**", unit="m"),
            series(
                "Stereo depth error",
                "stereo/median_abs_error_m",
                "stereo/object_median_abs_error_m",
                unit="m",
            ),
            series("Stereo valid fraction", "stereo/valid_fraction"),
        ]

    def open(self) -> Any:
        super().open()
        robot = self.context.get("robot")
        if robot is not None:
            # the cameras render the robot's own PyBullet world; a robot without one would leave
            # them looking at an empty scene of their own
            if not hasattr(type(robot), "sim"):
                from sparsectl.errors import UserError

                raise UserError(
                    f"{self.name()}: the robot {robot.name()!r} has no PyBullet world "
                    "(`sim`, `scene`) for the cameras to render"
                )
            self._sim = robot.sim
            self._scene = robot.scene
            self._owns = False
        else:  # standalone (no robot in the config): the plugin's own world
            from sparsectl.plugins.robots.bullet.client import connect
            from sparsectl.plugins.robots.bullet.scene import Scene

            self._sim = connect()
            self._owns = True
            self._scene = Scene(self._sim, self.config.scene).build(self.rng)
        self._cameras = self.make_cameras()
        self._after_open()
        return self

    def make_cameras(self) -> list[Camera]:
        """The cameras this plugin renders (one by default)."""
        return [Camera(self.config.camera)]

    def _after_open(self) -> None:
        """Hook: textures, models, calibration."""

    @property
    def sim(self) -> Any:
        sim = self.__dict__.get("_sim")
        if sim is None:
            raise RuntimeError(f"{self.name()} is not open: call open() first")
        return sim

    @property
    def scene(self) -> Any:
        """The scene looked at (the robot's, or the plugin's own when standalone)."""
        return self.__dict__["_scene"]

    @property
    def cameras(self) -> list[Camera]:
        return list(self.__dict__.get("_cameras", []))

    def close(self) -> None:
        sim = self.__dict__.pop("_sim", None)
        if sim is not None and self.__dict__.get("_owns"):
            try:
                if sim.isConnected():
                    sim.disconnect()
            finally:
                sim._client = -1  # the BulletClient destructor must not disconnect again

    # ------------------------------------------------------------------ frames

    def _link_pose(self, cam: Camera) -> tuple[np.ndarray, np.ndarray] | None:
        link = cam.config.link
        if link is None:
            return None
        robot = self.context.get("robot")
        if robot is None or not hasattr(robot, "link_pose"):
            raise ValueError(f"{self.name()}: camera on link {link!r} needs a robot")
        pos, rot = robot.link_pose(link)
        return np.asarray(pos), np.asarray(rot)

    def render(self, cam: Camera | None = None) -> Frame:
        """Render one camera (the first by default), robot pixels removed when configured."""
        cam = cam if cam is not None else self.cameras[0]
        rng = self.rng if self.config.seed_noise else None
        frame = cam.render(self.sim, rng, self._link_pose(cam))
        robot = self.context.get("robot")
        if self.config.self_filter and robot is not None:
            own = frame.seg == int(robot.body)
            frame.depth[own] = np.inf
            frame.rgb[own] = 128  # neutral grey: no colour blob on the robot's own links
        return frame

    def process(self, frames: list[Frame]) -> list[ObjectEstimate]:
        """Estimates from the rendered frames (subclasses)."""
        raise NotImplementedError

    def estimate(self, t: float) -> Sequence[ObjectEstimate]:
        """Render, process, score, record. An empty list means 'nothing found' (the planner
        holds and asks again); the reason is in ``metrics()['last_empty_reason']``."""
        frames = [self.render(cam) for cam in self.cameras]
        start = time.perf_counter()
        self._last_error = ""
        estimates = self.process(frames)
        self._process_s.append(time.perf_counter() - start)
        self._render_s.append(sum(f.render_s for f in frames))
        self._frames += 1
        if not estimates:
            self._empty += 1
            self.recorder.text("log", f"t={t:.3f}s: no object ({self._last_error or 'none'})")
        else:
            self._score(estimates, frames[0])
        if self.recorder.enabled and self.config.record_images:
            self.log_frames(frames, estimates)
        return estimates

    # ------------------------------------------------------------------ scoring (truth only here)

    def truth(self, label: str) -> tuple[np.ndarray, np.ndarray]:
        """True world position and quaternion of a scene object: for scoring only."""
        pos, quat = self.scene.pose(label)
        return np.asarray(pos), np.asarray(quat)

    def object_labels(self) -> list[str]:
        return [k for k in self.scene.bodies if k not in ("floor", "table")]

    def match_label(self, position: np.ndarray) -> str | None:
        """The configured target, or the scene object nearest to an estimate (for scoring)."""
        if self.config.target is not None:
            return str(self.config.target)
        labels = self.object_labels()
        if not labels:
            return None
        dist = [float(np.linalg.norm(self.truth(k)[0] - position)) for k in labels]
        return labels[int(np.argmin(dist))]

    def _score(self, estimates: Sequence[ObjectEstimate], frame: Frame) -> None:
        est = estimates[0]
        label = self.match_label(est.pose.position)
        if label is None:
            return
        score = self.score(est, label, frame)
        self._scores.append(score)
        for key, value in score.items():
            self.recorder.scalar(f"score/{key}", float(value))

    def score(self, est: ObjectEstimate, label: str, frame: Frame) -> dict[str, float]:
        """Errors of one estimate against the truth (subclasses add orientation metrics)."""
        pos, _ = self.truth(label)
        return {"position_error_m": float(np.linalg.norm(est.pose.position - pos))}

    def metrics(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "frames": self._frames,
            "empty_frames": self._empty,
            "last_empty_reason": self._last_error,
        }
        if self._process_s:
            ms = np.asarray(self._process_s) * 1e3
            out["process_ms"] = {
                "p50": round(float(np.median(ms)), 3),
                "p99": round(float(np.percentile(ms, 99)), 3),
            }
            out["render_ms_p50"] = round(float(np.median(self._render_s)) * 1e3, 3)
        if self._scores:
            keys = self._scores[0].keys()
            out["score_mean"] = {
                k: round(float(np.mean([s[k] for s in self._scores if k in s])), 6) for k in keys
            }
        return out

    # ------------------------------------------------------------------ recording

    def log_frames(self, frames: list[Frame], estimates: Sequence[ObjectEstimate]) -> None:
        """Camera pose, intrinsics, image and depth of each camera; estimates and truth."""
        import rerun as rr

        rec = self.recorder
        for k, frame in enumerate(frames):
            path = f"camera{k}"
            rec.log(path, rr.Transform3D(translation=frame.position, mat3x3=frame.rotation))
            ki = frame.intrinsics
            rec.log(
                f"{path}/image",
                rr.Pinhole(image_from_camera=ki.K, resolution=[ki.width, ki.height]),
            )
            rec.log(f"{path}/image/rgb", rr.Image(frame.rgb))
            depth = np.where(np.isfinite(frame.depth), frame.depth, 0.0).astype(np.float32)
            rec.log(f"{path}/image/depth", rr.DepthImage(depth, meter=1.0))
        if estimates:
            rec.log(
                "estimates",
                rr.Points3D(
                    [e.pose.position for e in estimates],
                    labels=[e.name for e in estimates],
                    colors=[0, 200, 255],
                    radii=0.008,
                ),
            )
        labels = self.object_labels()
        if labels:
            rec.log(
                "truth",
                rr.Points3D(
                    [self.truth(k)[0] for k in labels],
                    labels=labels,
                    colors=[0, 255, 0],
                    radii=0.006,
                ),
            )
