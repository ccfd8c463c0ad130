"""Forward kinematics and Jacobians of a :class:`~sparsectl.plugins.robots.bullet.urdf.Model`,
in numpy.

This is the analytic side of every robot: it needs no physics engine, so planners (force
optimisation, motion QPs) can use it in their own loops, and tests compare PyBullet against it.
Coordinates are the robot's *actuated* joints; passive joints follow through the model's
couplings (``q_all = C q``), so Jacobians already include the coupling.

All transforms are 4 x 4 homogeneous matrices in the model's root frame unless stated.
"""

from __future__ import annotations

import math

import numpy as np

from sparsectl.geometry import quat_from_rpy, quat_to_matrix
from sparsectl.plugins.robots.bullet.urdf import Model

__all__ = [
    "Kinematics",
    "transform",
]


def transform(xyz: np.ndarray | tuple[float, ...], rot: np.ndarray | None = None) -> np.ndarray:
    """4 x 4 homogeneous transform from a translation and an optional 3 x 3 rotation."""
    t = np.eye(4)
    if rot is not None:
        t[:3, :3] = rot
    t[:3, 3] = xyz
    return t


class Kinematics:
    """Forward kinematics and geometric Jacobians of a model in its actuated coordinates.

    Parameters
    ----------
    model : the robot description (the same one its URDF is generated from).

    Attributes
    ----------
    joint_names : actuated joint names (the order of ``q``).
    limits : (n, 2) lower/upper limits of the actuated joints.
    coupling : (n_movable, n) matrix C with ``q_movable = C q``.
    """

    def __init__(self, model: Model) -> None:
        self.model = model
        act = model.actuated_joints
        mov = model.movable_joints
        self.joint_names: tuple[str, ...] = tuple(j.name for j in act)
        self.movable_names: tuple[str, ...] = tuple(j.name for j in mov)
        self.limits = np.array([[j.lower, j.upper] for j in act], dtype=float).reshape(-1, 2)
        act_index = {name: i for i, name in enumerate(self.joint_names)}
        self.coupling = np.zeros((len(mov), len(act)))
        for row, joint in enumerate(mov):
            if joint.actuated:
                self.coupling[row, act_index[joint.name]] = 1.0
        for c in model.couplings:
            # A follower may follow a follower; resolve chains by repeated substitution.
            self.coupling[self.movable_names.index(c.follower)] = 0.0
        pending = list(model.couplings)
        for _ in range(len(pending) + 1):
            for c in pending:
                lead = self.coupling[self.movable_names.index(c.leader)]
                if lead.any():
                    self.coupling[self.movable_names.index(c.follower)] = c.ratio * lead
        self._order = model.ordered_joints()
        self._links = [model.root] + [j.child for j in self._order]
        self._link_index = {name: i for i, name in enumerate(self._links)}
        mov_index = {name: i for i, name in enumerate(self.movable_names)}
        self._parent_idx = [self._link_index[j.parent] for j in self._order]
        self._origin = [transform(j.xyz, quat_to_matrix(quat_from_rpy(j.rpy))) for j in self._order]
        self._axis = [np.asarray(j.axis, float) / np.linalg.norm(j.axis) for j in self._order]
        self._kind = [j.kind for j in self._order]
        self._qidx = [mov_index.get(j.name, -1) for j in self._order]
        # Joint k's local transform is origin @ motion(q); Rodrigues' formula makes it linear in
        # sin and (1 - cos) of the angle, so it is precomputed as three 4 x 4 matrices (A, B, C):
        # local = A + sin(q) B + (1 - cos(q)) C (revolute), A + q B (prismatic), A (fixed).
        self._local: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for origin, axis, kind in zip(self._origin, self._axis, self._kind, strict=True):
            zero = np.zeros((4, 4))
            if kind == "revolute":
                kx = np.zeros((4, 4))
                kx[:3, :3] = [
                    [0, -axis[2], axis[1]],
                    [axis[2], 0, -axis[0]],
                    [-axis[1], axis[0], 0],
                ]
                self._local.append((origin.copy(), origin @ kx, origin @ (kx @ kx)))
            elif kind == "prismatic":
                b = zero.copy()
                b[:3, 3] = origin[:3, :3] @ axis
                self._local.append((origin.copy(), b, zero))
            else:
                self._local.append((origin.copy(), zero, zero))
        # path (joint order indices) from the root to each link, for Jacobians
        self._path: list[list[int]] = [[]]
        for k, pidx in enumerate(self._parent_idx):
            self._path.append(self._path[pidx] + [k])

    @property
    def n(self) -> int:
        """Number of actuated joints."""
        return len(self.joint_names)

    @property
    def link_names(self) -> tuple[str, ...]:
        return tuple(self._links)

    def full_q(self, q: np.ndarray) -> np.ndarray:
        """Positions of all movable joints (passive ones from the couplings)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ValueError(f"{self.model.name}: q must have shape ({self.n},), got {q.shape}")
        return self.coupling @ q

    def link_transforms(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Every link's frame in the root frame at actuated joint positions ``q``."""
        qa = self.full_q(q)
        frames = [np.eye(4)]
        parents = self._parent_idx
        for k, (a, b, c) in enumerate(self._local):
            kind = self._kind[k]
            if kind == "revolute":
                angle = qa[self._qidx[k]]
                local = a + math.sin(angle) * b + (1.0 - math.cos(angle)) * c
            elif kind == "prismatic":
                local = a + qa[self._qidx[k]] * b
            else:
                local = a
            frames.append(frames[parents[k]] @ local)
        return dict(zip(self._links, frames, strict=True))

    def forward(self, link: str, q: np.ndarray, point: np.ndarray | None = None) -> np.ndarray:
        """The frame (4 x 4) of ``link``, or the root-frame position (3,) of ``point`` on it."""
        if link not in self._link_index:
            raise KeyError(
                f"{self.model.name} has no link {link!r} (links: {', '.join(self._links)})"
            )
        t = self.link_transforms(q)[link]
        if point is None:
            return t
        return t[:3, :3] @ np.asarray(point, float) + t[:3, 3]

    def jacobian(self, link: str, q: np.ndarray, point: np.ndarray | None = None) -> np.ndarray:
        """Geometric Jacobian (6 x n) of a point on ``link`` (default: the link origin).

        Rows 0-2 map actuated joint velocities to the point's linear velocity, rows 3-5 to the
        link's angular velocity, both in the root frame. Couplings are included.
        """
        if link not in self._link_index:
            raise KeyError(f"{self.model.name} has no link {link!r}")
        frames_d = self.link_transforms(q)
        return self._jacobian(frames_d, link, point)

    def _jacobian(
        self, frames_d: dict[str, np.ndarray], link: str, point: np.ndarray | None
    ) -> np.ndarray:
        frames = [frames_d[name] for name in self._links]
        li = self._link_index[link]
        t = frames[li]
        p = t[:3, 3] if point is None else t[:3, :3] @ np.asarray(point, float) + t[:3, 3]
        jac_full = np.zeros((6, len(self.movable_names)))
        for k in self._path[li]:
            if self._qidx[k] < 0:
                continue
            child = frames[k + 1]
            ax = child[:3, :3] @ self._axis[k]
            col = self._qidx[k]
            if self._kind[k] == "revolute":
                r = p - child[:3, 3]
                # a cross product by hand: np.cross costs ~10x more for 3-vectors
                jac_full[0, col] = ax[1] * r[2] - ax[2] * r[1]
                jac_full[1, col] = ax[2] * r[0] - ax[0] * r[2]
                jac_full[2, col] = ax[0] * r[1] - ax[1] * r[0]
                jac_full[3:, col] = ax
            else:
                jac_full[:3, col] = ax
        return jac_full @ self.coupling

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` clipped to the actuated joint limits."""
        return np.clip(np.asarray(q, float), self.limits[:, 0], self.limits[:, 1])

    def inverse_position(
        self,
        link: str,
        target: np.ndarray,
        q0: np.ndarray,
        point: np.ndarray | None = None,
        joints: np.ndarray | None = None,
        target_rot: np.ndarray | None = None,
        iterations: int = 100,
        tol: float = 1e-5,
        damping: float = 1e-3,
        rot_weight: float = 0.3,
    ) -> tuple[np.ndarray, float]:
        """Damped least-squares inverse kinematics within the joint limits.

        Parameters
        ----------
        link, point : the controlled point (in ``link``'s frame; default its origin).
        target : (3,) position in the root frame; ``target_rot`` an optional 3 x 3 orientation.
        q0 : start (warm start) in actuated coordinates.
        joints : optional boolean mask of the joints allowed to move.
        rot_weight : metres per radian weighting orientation error against position error.

        Returns
        -------
        (q, position error in metres)
        """
        q = self.clip(q0).copy()
        mask = np.ones(self.n, bool) if joints is None else np.asarray(joints, bool)
        target = np.asarray(target, float)
        err_pos = np.inf
        if link not in self._link_index:
            raise KeyError(f"{self.model.name} has no link {link!r}")
        if not (np.all(np.isfinite(target)) and np.all(np.isfinite(q0))):
            raise ValueError("inverse kinematics needs a finite target and start")
        for _ in range(iterations):
            frames = self.link_transforms(q)
            t = frames[link]
            p = t[:3, 3] if point is None else t[:3, :3] @ point + t[:3, 3]
            e = target - p
            err_pos = float(np.linalg.norm(e))
            jac = self._jacobian(frames, link, point)
            if target_rot is not None:
                r_err = target_rot @ t[:3, :3].T
                w = _log_so3(r_err)
                e = np.concatenate([e, rot_weight * w])
                jac = np.vstack([jac[:3], rot_weight * jac[3:]])
                done = bool(err_pos < tol and np.linalg.norm(w) < 1e-4)
            else:
                jac = jac[:3]
                done = bool(err_pos < tol)
            if done:
                break
            jm = jac[:, mask]
            dq = jm.T @ np.linalg.solve(jm @ jm.T + damping**2 * np.eye(jm.shape[0]), e)
            q[mask] = self.clip(q + _scatter(dq, mask, self.n))[mask]
        else:
            t = self.forward(link, q)
            p = t[:3, 3] if point is None else t[:3, :3] @ point + t[:3, 3]
            err_pos = float(np.linalg.norm(target - p))
        return q, err_pos


def _scatter(values: np.ndarray, mask: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n)
    out[mask] = values
    return out


def _log_so3(r: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle) of a rotation matrix."""
    cos = np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)
    angle = math.acos(cos)
    if angle < 1e-9:
        return np.zeros(3)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if math.pi - angle < 1e-6:
        # near pi: axis from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(r) + 1) / 2, 0))
        return axis * angle
    return v * angle / (2 * math.sin(angle))
