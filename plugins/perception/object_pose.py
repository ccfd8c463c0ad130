"""``object-pose``: 6D pose of a known object from the RGB-D cloud, scored as seed 004's Table 1.

The object's points come from the ``rgbd`` segmentation (:class:`.rgbd.RGBD`). The segment whose
box best matches the model's size is the object. Its pose starts from the box standing on the
table (minimum-area footprint rectangle, :func:`.rgbd.footprint_box`, with the model's sides
matched to the rectangle's) and is refined by point-to-point ICP (Besl & McKay): each observed
point is paired with the nearest point of the model's surface, the rigid motion that best aligns
the pairs is the Kabsch/Umeyama SVD solution, repeated until the motion is below 0.1 mm / 0.01
deg. Observed-to-model pairing works with the partial view a single camera gives.

The pose is also reported as the 9 keypoints YOLO-6D predicts (8 corners of the model's
bounding box and its centre), and each frame is scored against the simulator's true pose with
the metrics of seed 004's Table 1 (see :func:`pose_scores`): 2D reprojection error of the
keypoints, the fraction within 5 px, 5 cm / 5 deg, the 10%-of-diameter (ADD-S) criterion and the
angle error. The errors are taken modulo the object's symmetries (a box looks the same turned by
180 deg; a cylinder about its axis), as the 6D-pose literature does for symmetric objects.
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.plugins.perception.camera import Frame
from sparsectl.plugins.perception.rgbd import RGBD, BoxFit, footprint_box
from sparsectl.plugins.robots.bullet.scene import ObjectSpec, load_catalogue
from sparsectl.types import ObjectEstimate, Pose

__all__ = [
    "model_surface",
    "model_points",
    "model_extents",
    "keypoints",
    "kabsch",
    "icp",
    "symmetries",
    "pose_scores",
    "ObjectPose",
]


def model_extents(spec: ObjectSpec) -> np.ndarray:
    """Full extents (3,) of a catalogue object's bounding box in its own frame (m)."""
    if spec.shape == "box":
        assert spec.size is not None
        return np.array(spec.size, float)
    assert spec.radius is not None
    if spec.shape == "cylinder":
        assert spec.height is not None
        return np.array([2 * spec.radius, 2 * spec.radius, spec.height])
    return np.full(3, 2 * spec.radius)


def model_surface(spec: ObjectSpec, spacing: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) on the surface of a catalogue object, about ``spacing`` apart (m), and
    their outward unit normals (N, 3).

    A deterministic grid on each face (box), on the side and caps (cylinder), or a Fibonacci
    sphere; the object frame is centred with z up.
    """
    pts: list[np.ndarray] = []
    nrm: list[np.ndarray] = []
    if spec.shape == "box":
        ext = model_extents(spec) / 2
        for axis in range(3):
            a, b = [k for k in range(3) if k != axis]
            ua = np.linspace(-ext[a], ext[a], max(2, int(2 * ext[a] / spacing) + 1))
            ub = np.linspace(-ext[b], ext[b], max(2, int(2 * ext[b] / spacing) + 1))
            ga, gb = np.meshgrid(ua, ub)
            for sign in (-1.0, 1.0):
                face = np.zeros((ga.size, 3))
                face[:, a], face[:, b], face[:, axis] = ga.ravel(), gb.ravel(), sign * ext[axis]
                pts.append(face)
                normal = np.zeros((ga.size, 3))
                normal[:, axis] = sign
                nrm.append(normal)
    elif spec.shape == "cylinder":
        assert spec.radius is not None and spec.height is not None
        r, h = spec.radius, spec.height
        n_ang = max(8, int(2 * math.pi * r / spacing))
        ang = np.linspace(0, 2 * math.pi, n_ang, endpoint=False)
        zs = np.linspace(-h / 2, h / 2, max(2, int(h / spacing) + 1))
        ga, gz = np.meshgrid(ang, zs)
        ca, sa = np.cos(ga.ravel()), np.sin(ga.ravel())
        pts.append(np.column_stack([r * ca, r * sa, gz.ravel()]))
        nrm.append(np.column_stack([ca, sa, np.zeros_like(ca)]))
        for ring in np.concatenate([[0.0], np.arange(spacing, r + 1e-9, spacing)]):
            n = 1 if ring == 0 else max(6, int(2 * math.pi * ring / spacing))
            ring_ang = np.linspace(0, 2 * math.pi, n, endpoint=False)
            for z in (-h / 2, h / 2):
                pts.append(
                    np.column_stack(
                        [ring * np.cos(ring_ang), ring * np.sin(ring_ang), np.full(n, z)]
                    )
                )
                nrm.append(np.tile([0.0, 0.0, np.sign(z)], (n, 1)))
    else:
        assert spec.radius is not None
        n = max(50, int(4 * math.pi * spec.radius**2 / spacing**2))
        k = np.arange(n) + 0.5
        phi = np.arccos(1 - 2 * k / n)
        theta = math.pi * (1 + 5**0.5) * k
        unit = np.column_stack(
            [np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)]
        )
        pts.append(spec.radius * unit)
        nrm.append(unit)
    return np.vstack(pts), np.vstack(nrm)


def model_points(spec: ObjectSpec, spacing: float = 0.002) -> np.ndarray:
    """The points of :func:`model_surface` (N, 3)."""
    return model_surface(spec, spacing)[0]


def keypoints(spec: ObjectSpec, rotation: np.ndarray, center: np.ndarray) -> np.ndarray:
    """YOLO-6D's 9 keypoints (9, 3) in the world: the 8 bounding-box corners, then the centre."""
    half = model_extents(spec) / 2
    signs = np.array(list(itertools.product((-1, 1), repeat=3)), float)
    local = np.vstack([signs * half, np.zeros(3)])
    return np.asarray(local @ np.asarray(rotation).T + center)


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimising sum |R src_i + t - dst_i|^2 (SVD, no reflection)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    h = (src - cs).T @ (dst - cd)
    u, _, vt = np.linalg.svd(h)
    sign = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, sign]) @ u.T
    return r, cd - r @ cs


def icp(
    observed: np.ndarray,
    model: np.ndarray,
    rotation: np.ndarray,
    center: np.ndarray,
    iterations: int = 40,
    reject: float = 0.02,
    normals: np.ndarray | None = None,
    tree: Any = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Refine a model pose (world-from-model R, t) so the observed points lie on the model.

    Observed points are mapped into the model frame and paired with their nearest model points
    (pairs farther than ``reject`` m are ignored). With ``normals`` (the model's, (N, 3)) each
    step minimises the point-to-plane distances (Chen & Medioni, linearised in the small
    rotation): flat faces then do not make the solution slide slowly as point-to-point does.
    Without normals each step is the point-to-point :func:`kabsch` solution (Besl & McKay).
    ``tree``: a prebuilt ``cKDTree`` of ``model`` (built here when None).
    Returns (R, t, RMS of the kept pair distances in m).
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(model) if tree is None else tree
    r, t = np.asarray(rotation, float).copy(), np.asarray(center, float).copy()
    rms = float("inf")
    for _ in range(iterations):
        local = (observed - t) @ r  # model frame: R^T (p - t)
        dist, idx = tree.query(local, k=1)
        keep = dist < reject
        if keep.sum() < 6:
            break
        rms = float(np.sqrt(np.mean(dist[keep] ** 2)))
        q = model[idx[keep]] @ r.T + t  # paired model points in the world
        p = observed[keep]
        if normals is None:
            # world = R m + t; the motion (dr, dt) taking the model pairs onto the observations
            dr, dt = kabsch(q, p)
            r, t = dr @ r, dr @ t + dt
        else:
            nw = normals[idx[keep]] @ r.T
            c = q.mean(axis=0)
            a = np.hstack([np.cross(q - c, nw), nw])
            b = np.einsum("ij,ij->i", p - q, nw)
            x = np.linalg.lstsq(a, b, rcond=None)[0]
            dr = _rodrigues(x[:3])
            dt = c + x[3:] - dr @ c
            r, t = dr @ r, dr @ t + dt
            r = _orthonormal(r)
        if np.linalg.norm(dt) < 1e-5 and _angle(dr) < math.radians(0.005):
            break
    return r, t, rms


def _rodrigues(w: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(w))
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * kx + (1 - math.cos(theta)) * kx @ kx


def _orthonormal(r: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(r)
    return np.asarray(u @ vt)


def _angle(rot: np.ndarray) -> float:
    return float(math.acos(max(-1.0, min(1.0, (np.trace(rot) - 1) / 2))))


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    a, b = [k for k in range(3) if k != axis]
    m = np.eye(3)
    m[a, a], m[a, b], m[b, a], m[b, b] = c, -s, s, c
    return m


def symmetries(spec: ObjectSpec) -> list[np.ndarray]:
    """The discrete rotations (model frame) that leave a box's shape unchanged.

    A box with three distinct sides has 4 (identity and half turns about each axis); equal
    sides add quarter turns (a cube has 24). Cylinders and spheres have continuous symmetries,
    handled by :func:`angle_error` directly; they get the identity and the flip here.
    """
    ext = model_extents(spec)
    group = [np.eye(3)]
    gens = [_rot(k, math.pi) for k in range(3)]
    if spec.shape == "box":
        for axis in range(3):
            a, b = [k for k in range(3) if k != axis]
            if abs(ext[a] - ext[b]) < 1e-6:
                gens.append(_rot(axis, math.pi / 2))
    elif spec.shape == "cylinder":
        gens = [_rot(0, math.pi)]
    # closure of the generators (tiny groups: at most 24 elements)
    changed = True
    while changed:
        changed = False
        for g in list(group):
            for h in gens:
                m = np.round(g @ h, 9)
                if not any(np.allclose(m, x, atol=1e-6) for x in group):
                    group.append(m)
                    changed = True
    return group


def angle_error(
    spec: ObjectSpec, r_est: np.ndarray, r_true: np.ndarray
) -> tuple[float, np.ndarray]:
    """Smallest rotation angle (rad) between the poses modulo the object's symmetries, and
    the symmetric equivalent of ``r_est`` nearest to ``r_true``."""
    if spec.shape == "sphere":
        return 0.0, r_true
    best, best_r = float("inf"), r_est
    for s in symmetries(spec):
        cand = r_est @ s
        if spec.shape == "cylinder":
            # only the axis matters: the angle between the z axes; the turn about the axis is
            # free, so take the one that lines the x axes up (for the keypoint errors)
            a = math.acos(max(-1.0, min(1.0, float(cand[:, 2] @ r_true[:, 2]))))
            v = cand.T @ r_true[:, 0]
            cand = cand @ _rot(2, math.atan2(float(v[1]), float(v[0])))
        else:
            a = _angle(cand.T @ r_true)
        if a < best:
            best, best_r = a, cand
    return best, best_r


def pose_scores(
    spec: ObjectSpec,
    est: tuple[np.ndarray, np.ndarray],
    true: tuple[np.ndarray, np.ndarray],
    project: Any,
    model: np.ndarray | None = None,
) -> dict[str, float]:
    """Seed 004's Table 1 metrics for one estimate; poses are (rotation 3x3, centre 3).

    ``project(points) -> (N, 2) pixels``. Returns ``reproj_px`` (mean 2D distance of the 9
    keypoints), ``within_5px``, ``corner_px`` (the 8 corners only), ``translation_m``
    ("spatial error"), ``angle_deg``, ``within_5cm_5deg``, ``add_s_m`` (mean distance from each
    estimated model point to the nearest true model point: the "diameter error") and
    ``within_10pct_diameter`` (ADD-S below 10% of the model's diameter).
    """
    from scipy.spatial import cKDTree

    (r_e, t_e), (r_t, t_t) = est, true
    ang, r_sym = angle_error(spec, r_e, r_t)
    kp_e = keypoints(spec, r_sym, t_e)
    kp_t = keypoints(spec, r_t, t_t)
    d2 = np.linalg.norm(project(kp_e) - project(kp_t), axis=1)
    pts = model if model is not None else model_points(spec, 0.004)
    world_e = pts @ r_e.T + t_e
    world_t = pts @ r_t.T + t_t
    add_s = float(cKDTree(world_t).query(world_e, k=1)[0].mean())
    diameter = float(np.linalg.norm(model_extents(spec)))
    trans = float(np.linalg.norm(t_e - t_t))
    reproj = float(d2.mean())
    return {
        "reproj_px": reproj,
        "within_5px": float(reproj < 5.0),
        "corner_px": float(d2[:8].mean()),
        "translation_m": trans,
        "angle_deg": math.degrees(ang),
        "within_5cm_5deg": float(trans < 0.05 and math.degrees(ang) < 5.0),
        "add_s_m": add_s,
        "within_10pct_diameter": float(add_s < 0.1 * diameter),
    }


class ObjectPose(RGBD["ObjectPose.Config"]):
    """6D pose of a known catalogue object: RGB-D segmentation, box fit, ICP; Table 1 scores."""

    class Config(RGBD.Config):
        type: Literal["object-pose"] = "object-pose"  # type: ignore[assignment]
        model: str = Field(
            "carton", description="Catalogue entry of the object looked for (its model)."
        )
        catalogue: str | None = Field(
            None, description="Object catalogue YAML (default: built-in)."
        )
        icp_iterations: int = Field(40, ge=0, le=500, description="ICP iterations (0: box only).")
        icp_points: int = Field(
            600, ge=20, le=100000, description="Most observed points ICP uses (evenly strided)."
        )
        size_tolerance: float = Field(
            0.3,
            gt=0,
            le=2,
            description="Largest relative difference between a segment's box and the model's "
            "sorted extents for it to be the object.",
        )
        name: str | None = Field(None, description="Name of the estimate (default: the model).")

    def _after_open(self) -> None:
        from sparsectl.plugins.robots.bullet.scene import _current_name

        catalogue = load_catalogue(self.config.catalogue)
        model = _current_name(self.config.model, catalogue)
        if model not in catalogue:
            raise ValueError(
                f"object-pose: model {self.config.model!r} is not in the catalogue "
                f"(known: {', '.join(sorted(catalogue))})"
            )
        self._spec = catalogue[model]
        self._model, self._normals = model_surface(self._spec)
        from scipy.spatial import cKDTree

        self._tree = cKDTree(self._model)
        self._extents = model_extents(self._spec)

    @property
    def spec(self) -> ObjectSpec:
        return self.__dict__["_spec"]

    def _initial(self, box: BoxFit) -> np.ndarray:
        """Rotation of the model matching the fitted box (model x along the box side closest
        to the model's x extent)."""
        ex, ey = self._extents[0], self._extents[1]
        sx, sy = box.extents[0], box.extents[1]
        rot = box.rotation.copy()
        if abs(sx - ey) + abs(sy - ex) < abs(sx - ex) + abs(sy - ey):
            rot = rot @ _rot(2, math.pi / 2)
        return rot

    def process(self, frames: list[Frame]) -> list[ObjectEstimate]:
        cfg = self.config
        segs, _ = self.segments(frames[0])
        self._boxes = [footprint_box(seg.points, *seg.plane) for seg in segs]
        want = np.sort(self._extents)
        best: tuple[float, Any, BoxFit] | None = None
        for seg in segs:
            box = footprint_box(seg.points, *seg.plane)
            # a partial view can only under-estimate the sides: compare sorted extents
            rel = float(np.max(np.abs(np.sort(box.extents) - want) / want))
            if rel <= cfg.size_tolerance and (best is None or rel < best[0]):
                best = (rel, seg, box)
        if best is None:
            if segs and not self.__dict__.get("_last_error"):
                self._last_error = f"no segment the size of {cfg.model}"
            self._last_pose = None
            return []
        _, seg, box = best
        rot = self._initial(box)
        center = box.center
        rms = float("nan")
        if cfg.icp_iterations:
            pts = seg.points[:: max(1, len(seg.points) // cfg.icp_points)]
            rot, center, rms = icp(
                pts,
                self._model,
                rot,
                center,
                cfg.icp_iterations,
                normals=self._normals,
                tree=self._tree,
            )
        self._last_pose = (rot, center, seg)
        self._last_rms = rms
        from sparsectl.geometry import matrix_to_quat

        conf = float(math.exp(-rms / 0.003)) if np.isfinite(rms) else 0.5
        return [ObjectEstimate(cfg.name or cfg.model, Pose(center, matrix_to_quat(rot)), conf)]

    def keypoints_now(self) -> np.ndarray | None:
        """The 9 keypoints (9, 3) of the last estimate, None when nothing was found."""
        last = self.__dict__.get("_last_pose")
        return None if last is None else keypoints(self.spec, last[0], last[1])

    def score(self, est: ObjectEstimate, label: str, frame: Frame) -> dict[str, float]:
        from sparsectl.geometry import quat_to_matrix

        pos, quat = self.truth(label)
        cam = self.cameras[0]

        def project(p: np.ndarray) -> np.ndarray:
            return cam.project(p, frame.rotation, frame.position)[0]

        r_e = quat_to_matrix(est.pose.orientation)
        out = pose_scores(self.spec, (r_e, est.pose.position), (quat_to_matrix(quat), pos), project)
        out["position_error_m"] = out["translation_m"]
        return out

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        if "score_mean" in out:
            # Table 1 reports rates for the thresholds: the means of 0/1 scores are those rates
            out["table1"] = {
                k: out["score_mean"][k]
                for k in (
                    "within_5px",
                    "within_10pct_diameter",
                    "within_5cm_5deg",
                    "reproj_px",
                    "add_s_m",
                    "corner_px",
                    "translation_m",
                    "angle_deg",
                )
                if k in out["score_mean"]
            }
        return out

    def log_frames(self, frames: list[Frame], estimates: Any) -> None:
        super().log_frames(frames, estimates)
        import rerun as rr

        from sparsectl.geometry import matrix_to_quat

        last = self.__dict__.get("_last_pose")
        half = (self._extents / 2).tolist()
        if last is not None:
            rot, center, _ = last
            self.recorder.log(
                "pose/estimate",
                rr.Boxes3D(
                    centers=[center],
                    half_sizes=[half],
                    quaternions=[rr.Quaternion(xyzw=matrix_to_quat(rot))],
                    colors=[0, 200, 255],
                ),
            )
            kp = keypoints(self.spec, rot, center)
            self.recorder.log("pose/keypoints", rr.Points3D(kp, radii=0.003, colors=[0, 200, 255]))
            uv = self.cameras[0].project(kp, frames[0].rotation, frames[0].position)[0]
            self.recorder.log("camera0/image/keypoints", rr.Points2D(uv, radii=2.0))
        label = self.config.target
        if label is not None and label in self.scene.bodies:
            pos, quat = self.truth(label)
            self.recorder.log(
                "pose/truth",
                rr.Boxes3D(
                    centers=[pos],
                    half_sizes=[half],
                    quaternions=[rr.Quaternion(xyzw=quat)],
                    colors=[0, 255, 0],
                ),
            )
