"""The Rerun drawing of a PyBullet robot: its collision geometry, the scene, joints and contacts.

The robot's collision shapes are drawn as one batch per primitive kind (a few log calls per tick
instead of one per link: Rerun costs ~0.3 ms per call); sizes, colours and labels are logged
once as static data and each tick carries only poses (partial updates). Every shape's world pose
is computed vectorised from the link quaternions of one batched PyBullet query.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from sparsectl.geometry import canonical_quat, quat_from_rpy, quat_multiply, quat_to_matrix, rotate
from sparsectl.plugins.robots.bullet.contacts import contact_points
from sparsectl.plugins.robots.bullet.scene import Scene
from sparsectl.plugins.robots.bullet.urdf import Model, Shape

__all__ = ["RobotDrawing", "shape_archetype"]

PLURAL = {"box": "boxes", "capsule": "capsules", "cylinder": "cylinders", "sphere": "spheres"}
"""Entity name of each primitive kind's batch (``geometry/<plural>``)."""

_MAX_ARROW_N = 50.0  # contact arrows are drawn 5 mm per newton up to this force
_NO_VECTORS, _NO_COLORS = np.empty((0, 3)), np.empty((0, 3), np.uint8)  # a tick without contacts


class RobotDrawing:
    """Logs one loaded robot body and its scene to a recorder (a scoped :class:`RunRecorder`).

    ``link_ids`` maps link names to PyBullet link indices (the root is -1), ``act_ids`` are the
    actuated joints in the robot's joint order, ``base_pose()`` the root link frame's world pose
    (position, rotation matrix).
    """

    def __init__(
        self,
        recorder: Any,
        model: Model,
        scene: Scene,
        client_id: int,
        body: int,
        link_ids: dict[str, int],
        act_ids: list[int],
        base_pose: Callable[[], tuple[np.ndarray, np.ndarray]],
        joint_names: tuple[str, ...],
        contact_limit: float = math.inf,
    ) -> None:
        self.recorder = recorder
        self.contact_limit = contact_limit
        """Drawn next to the peak contact force of each tick (infinite: not drawn)."""
        self.model = model
        self.scene = scene
        self._cid = client_id
        self._body = body
        self._act_ids = act_ids
        self._base_pose = base_pose
        self._joint_names = joint_names
        self.geometry: dict[str, list[tuple[str, Shape]]] = {}
        """Primitive kind -> (link name, shape) in batch order."""
        for link in model.links:
            for shape in link.shapes:
                self.geometry.setdefault(shape.kind, []).append((link.name, shape))
        # what every tick reads, fixed per body: the link ids to query; for every shape (all
        # kinds in one array) the row of its link and its pose in that link frame, with each
        # kind's slice; the movable scene bodies
        self._ids = [i for i in link_ids.values() if i >= 0]
        link_name = {v: k for k, v in link_ids.items()}
        row = {model.root: 0}
        row.update({link_name[lid]: k + 1 for k, lid in enumerate(self._ids)})
        rows: list[int] = []
        xyz: list[Any] = []
        local: list[Any] = []
        shift: list[Any] = []
        self._kinds: list[tuple[str, slice]] = []
        for kind, items in self.geometry.items():
            self._kinds.append((kind, slice(len(rows), len(rows) + len(items))))
            for name, sh in items:
                rows.append(row[name])
                xyz.append(sh.xyz)
                local.append(quat_from_rpy(sh.rpy))
                # Rerun's capsule starts at its origin and runs along +z
                shift.append((0.0, 0.0, sh.size[1] / 2 if kind == "capsule" else 0.0))
        self._rows = np.array(rows, int)
        self._xyz = np.array(xyz, float).reshape(-1, 3)
        self._local = np.array(local, float).reshape(-1, 4)
        self._shift = np.array(shift, float).reshape(-1, 3)
        self._movable = [
            (label, scene.bodies[label]) for label, spec in scene.specs.items() if spec.mass > 0
        ]

    def log_static(self, targets: np.ndarray) -> None:
        """Sizes, colours and labels of every shape, the series names, the static scene; then
        the first poses."""
        import rerun as rr

        for kind, items in self.geometry.items():
            colors = [[int(255 * c) for c in sh.rgba] for _, sh in items]
            labels = [name for name, _ in items]
            common: dict[str, Any] = {
                "colors": colors,
                "labels": labels,
                "fill_mode": "solid",
                "show_labels": False,
            }
            arch: Any
            if kind == "box":
                halves = [[v / 2 for v in sh.size] for _, sh in items]
                arch = rr.Boxes3D(half_sizes=halves, **common)
            elif kind == "sphere":
                arch = rr.Ellipsoids3D(half_sizes=[[sh.size[0]] * 3 for _, sh in items], **common)
            else:
                draw = rr.Cylinders3D if kind == "cylinder" else rr.Capsules3D
                arch = draw(
                    lengths=[sh.size[1] for _, sh in items],
                    radii=[sh.size[0] for _, sh in items],
                    **common,
                )
            self.recorder.log(f"geometry/{PLURAL[kind]}", arch, static=True)
        names = list(self._joint_names)
        self.recorder.log("joints/q", rr.SeriesLines(names=names), static=True)
        self.recorder.log(
            "joints/target", rr.SeriesLines(names=[f"{n} target" for n in names]), static=True
        )
        self.recorder.log(
            "contact_force",
            rr.SeriesLines(names=["peak contact force (N)", "limit (N)"]),
            static=True,
        )
        for label, spec in self.scene.specs.items():
            if spec.shape == "box":
                assert spec.size is not None
                shape = Shape("box", tuple(spec.size), rgba=spec.rgba)
            elif spec.shape == "cylinder":
                assert spec.radius is not None and spec.height is not None
                shape = Shape("cylinder", (spec.radius, spec.height), rgba=spec.rgba)
            else:
                assert spec.radius is not None
                shape = Shape("sphere", (spec.radius,), rgba=spec.rgba)
            self.recorder.log(f"/scene/{label}/shape", shape_archetype(shape), static=True)
            if spec.mass == 0:  # static bodies: one pose for the whole recording
                pos, orn = self.scene.pose(label)
                self.recorder.log(
                    f"/scene/{label}",
                    rr.Transform3D(translation=pos, quaternion=rr.Quaternion(xyzw=orn)),
                    static=True,
                )
        self.log_dynamic(targets)

    def log_dynamic(self, targets: np.ndarray, contact_peak: float = 0.0) -> None:
        """This tick's link and shape poses, movable objects, joints (and ``targets``), the
        peak contact force of its substeps against the limit, and contact arrows (cleared when
        there are none)."""
        import pybullet as pb
        import rerun as rr

        rec, cid, body = self.recorder, self._cid, self._body
        # every link frame at once: positions (L, 3) and unit quaternions (L, 4), root first
        root_pos, _ = self._base_pose()
        root_orn = pb.getBasePositionAndOrientation(body, physicsClientId=cid)[1]
        states = pb.getLinkStates(
            body, self._ids, computeForwardKinematics=True, physicsClientId=cid
        )
        pos = np.array([root_pos, *(st[4] for st in states)])
        quat = np.array([root_orn, *(st[5] for st in states)])
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        rec.row(
            f"links/{self.model.root}",
            rr.Transform3D,
            translation=pos[:1],
            quaternion=canonical_quat(quat[:1]),
        )
        # every shape of every kind at once: its world rotation and (capsule: start) point
        link_q = quat[self._rows]
        q = canonical_quat(quat_multiply(link_q, self._local))
        centers = rotate(link_q, self._xyz) + pos[self._rows] - rotate(q, self._shift)
        for kind, part in self._kinds:
            # a capsule is placed by its start point (translations), the others by their centre
            arch, where = {
                "capsule": (rr.Capsules3D, "translations"),
                "box": (rr.Boxes3D, "centers"),
                "cylinder": (rr.Cylinders3D, "centers"),
            }.get(kind, (rr.Ellipsoids3D, "centers"))
            rec.row(f"geometry/{PLURAL[kind]}", arch, **{where: centers[part]}, quaternions=q[part])
        for label, obj in self._movable:
            p, o = pb.getBasePositionAndOrientation(obj, physicsClientId=cid)
            rec.row(f"/scene/{label}", rr.Transform3D, translation=[p], quaternion=[o])
        joints = pb.getJointStates(body, self._act_ids, physicsClientId=cid)
        rec.row("joints/q", rr.Scalars, scalars=np.array([s[0] for s in joints]))
        rec.row("joints/target", rr.Scalars, scalars=targets)
        if math.isfinite(self.contact_limit):
            rec.row(
                "contact_force", rr.Scalars, scalars=np.array([contact_peak, self.contact_limit])
            )
        else:  # no limit to draw: the second line stays empty
            rec.row("contact_force", rr.Scalars, scalars=np.array([contact_peak]))
        pts = contact_points(cid, body)
        if pts:
            normals = -np.array([c[7] for c in pts])  # from the robot into the object
            force = np.minimum(np.array([float(c[9]) for c in pts]), _MAX_ARROW_N)
            rec.row(
                "contacts",
                rr.Arrows3D,
                origins=np.array([c[5] for c in pts]),
                vectors=normals * force[:, None] * 0.005,
                colors=[[255, 80, 0]],
            )
        else:  # no arrows: an empty row of the same columns, so that the rows stay one chunk
            rec.row(
                "contacts", rr.Arrows3D, origins=_NO_VECTORS, vectors=_NO_VECTORS, colors=_NO_COLORS
            )


def shape_archetype(shape: Shape) -> Any:
    """A Rerun archetype drawing a primitive :class:`Shape` in its link frame."""
    import rerun as rr

    rgba = [int(255 * c) for c in shape.rgba]
    quat = rr.Quaternion(xyzw=quat_from_rpy(shape.rpy))
    if shape.kind == "box":
        return rr.Boxes3D(
            half_sizes=[[s / 2 for s in shape.size]],
            centers=[shape.xyz],
            quaternions=[quat],
            colors=[rgba],
            fill_mode="solid",
        )
    if shape.kind == "sphere":
        return rr.Ellipsoids3D(
            half_sizes=[[shape.size[0]] * 3], centers=[shape.xyz], colors=[rgba], fill_mode="solid"
        )
    if shape.kind == "cylinder":
        return rr.Cylinders3D(
            lengths=[shape.size[1]],
            radii=[shape.size[0]],
            centers=[shape.xyz],
            quaternions=[quat],
            colors=[rgba],
            fill_mode="solid",
        )
    # Rerun's capsule starts at its origin and runs along +z; URDF's is centred on it
    r = quat_to_matrix(quat_from_rpy(shape.rpy))
    start = np.asarray(shape.xyz) - r[:, 2] * shape.size[1] / 2
    return rr.Capsules3D(
        lengths=[shape.size[1]],
        radii=[shape.size[0]],
        translations=[start],
        quaternions=[quat],
        colors=[rgba],
        fill_mode="solid",
    )
