"""Grasp force optimisation with friction cones (seed 003, section V.B, equations 14-26).

Contact model: point contacts with friction. Contact i sits at ``p_i`` (object frame, metres)
with an inward unit normal ``n_i`` (pointing from the finger into the object) and a
right-handed frame ``(t1_i, t2_i, n_i)``: ``t1_i`` is a unit tangent (given, or chosen by the
rule in :func:`contact_frames`) and ``t2_i = n_i x t1_i``. The force of contact i in its own
frame is ``f_i = (f_t1, f_t2, f_n)`` (the paper's ``(f_x, f_y, f_z)``, normal last) and in the
object frame ``R_i f_i`` with ``R_i = [t1 t2 n]``.

The grasp matrix maps the stacked local forces ``f`` (3l,) to the object wrench:
``G = [G_1 ... G_l]``, ``G_i = [[R_i], [[p_i]_x R_i]]`` (6 x 3), so ``G f`` is the total force
and the torque about the object frame's origin.

The problem (the issue's reading of eqs. 14-26):

    minimise   f^T W f / 2                      (W = I: the smallest squeezing forces)
    subject to G f + w_ext = 0                  (w_ext: external wrench on the object, e.g.
                                                 gravity [0, 0, -m g, 0, 0, 0])
               ||(f_t1, f_t2)|| <= mu_i f_n     (friction cone, eq. 14)
               tau_L <= J^T f + tau_e <= tau_U  (joint torques, eqs. 15, 17, optional)

solved by three solvers: ``socp`` (exact cones, clarabel's native API, built once and updated),
``qp`` (an inscribed friction pyramid through qpsolvers) and ``neurodynamic`` (the projection
network of eqs. 30-33 on the exact cones).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from sparsectl.geometry import skew
from sparsectl.plugins import deprecated_names
from sparsectl.types import FloatArray

__all__ = [
    "GRAVITY",
    "GraspForceProblem",
    "GraspForceResult",
    "BIONIC_ARM_REFERENCE_GRASP",
    "contact_frames",
    "contact_jacobian",
    "gravity_wrench",
    "grasp_matrix",
    "optimize_grasp_forces",
    "bionic_arm_reference_problem",
    "tripod_grasp",
]

GRAVITY = 9.81
"""Standard gravity used for object weights (m/s^2)."""

DEFAULT_MAX_NORMAL_FORCE = 1e4
"""Normal force bound (N) of the feasibility decision: a wrench that needs more than 10 kN at a
contact is beyond every hand this package models, and the bound keeps the decision a bounded
problem (a weakly infeasible grasp, balanced only by infinite squeezing, has none)."""

Solver = Literal["socp", "qp", "neurodynamic"]

_CERTIFIED_BY = {
    "socp": "clarabel certified primal infeasibility: no forces inside the friction cones "
    "balance the wrench",
    "qp": "the QP backend found no forces inside the inscribed friction pyramid that balance "
    "the wrench",
    "neurodynamic": "the network's multipliers grew without bound (its infeasibility "
    "signature): no forces inside the friction cones balance the wrench",
}
SOLVERS: tuple[str, ...] = ("socp", "qp", "neurodynamic")


# --------------------------------------------------------------------------- validation


def _points_normals(points: Any, normals: Any) -> tuple[FloatArray, FloatArray]:
    p = np.asarray(points, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
        raise ValueError(f"points must have shape (l, 3) with l >= 1, got {p.shape}")
    if n.shape != p.shape:
        raise ValueError(f"normals must have the shape of points {p.shape}, got {n.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
        raise ValueError("points and normals must be finite (no NaN or inf)")
    norms = np.linalg.norm(n, axis=1)
    for i, v in enumerate(norms):
        if v < 1e-12:
            raise ValueError(f"normals[{i}] is zero; every contact needs a unit normal")
        if abs(v - 1.0) > 1e-6:
            raise ValueError(
                f"normals[{i}] has norm {v:.6g}; contact normals must be unit vectors "
                "(normalise them first)"
            )
    return p, n


def contact_frames(normals: Any, tangents: Any = None) -> FloatArray:
    """Right-handed contact frames ``R_i = [t1 t2 n]`` (l, 3, 3), columns in the object frame.

    Parameters
    ----------
    normals : (l, 3) unit inward normals.
    tangents : optional (l, 3) first tangents ``t1``; each is made orthogonal to its normal
        (Gram-Schmidt) and normalised. Default: :func:`sparsectl.geometry.tangent_basis`'s
        ``t1``, the image of the x axis under the rotation taking z to the normal along their
        great circle: a smooth function of the normal except at ``n = -z``, so the same
        contact gets the same frame on every code path whatever the rounding of its normal.

    Returns
    -------
    (l, 3, 3) array; ``R[i] @ f_local`` is contact i's force in the object frame.
    """
    n = np.asarray(normals, dtype=np.float64)
    if n.ndim != 2 or n.shape[1] != 3:
        raise ValueError(f"normals must have shape (l, 3), got {n.shape}")
    if tangents is None:
        from sparsectl.geometry import tangent_basis

        axes, _ = tangent_basis(n)
    else:
        axes = np.asarray(tangents, dtype=np.float64)
        if axes.shape != n.shape:
            raise ValueError(f"tangents must have the shape of normals {n.shape}, got {axes.shape}")
        if not np.all(np.isfinite(axes)):
            raise ValueError("tangents must be finite")
    t1 = axes - np.sum(axes * n, axis=1, keepdims=True) * n
    norm = np.linalg.norm(t1, axis=1)
    for i, v in enumerate(norm):
        if v < 1e-9:
            raise ValueError(f"tangents[{i}] is parallel to normals[{i}]; it must span the plane")
    t1 = t1 / norm[:, None]
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=2)


def contact_jacobian(frames: Any, point_jacobian: Any) -> FloatArray:
    """The hand Jacobian in the contact frames, ``J_i = R_i^T J_p,i`` stacked (3l x p).

    Parameters
    ----------
    frames : (l, 3, 3) contact frames in the object frame (from :func:`contact_frames`).
    point_jacobian : (3l, p) linear velocities of the contact points on the fingers per joint
        velocity, in the object frame (rotate a robot's base-frame Jacobian first).

    With this J, ``tau = J^T f`` are the joint torques that press with the local forces f.
    """
    R = np.asarray(frames, dtype=np.float64)
    Jp = np.asarray(point_jacobian, dtype=np.float64)
    l = R.shape[0]
    if R.shape != (l, 3, 3) or Jp.ndim != 2 or Jp.shape[0] != 3 * l:
        raise ValueError(
            f"frames must be (l, 3, 3) and point_jacobian (3l, p), got {R.shape}, {Jp.shape}"
        )
    return np.vstack([R[i].T @ Jp[3 * i : 3 * i + 3] for i in range(l)])


def grasp_matrix(points: Any, normals: Any, tangents: Any = None) -> FloatArray:
    """The grasp matrix G (6 x 3l) of point contacts with friction.

    Parameters
    ----------
    points : (l, 3) contact positions in the object frame (metres).
    normals : (l, 3) unit inward normals (finger into object).
    tangents : optional (l, 3) first tangents, see :func:`contact_frames`.

    Returns
    -------
    (6, 3l) array: rows 0-2 are force, rows 3-5 torque about the object origin; columns
    ``3i .. 3i+2`` belong to contact i's local ``(f_t1, f_t2, f_n)``.

    Examples
    --------
    The seed's three-finger grasp (its printed G^T) is reproduced by
    ``grasp_matrix(BIONIC_ARM_REFERENCE_GRASP["points"], BIONIC_ARM_REFERENCE_GRASP["normals"],
    BIONIC_ARM_REFERENCE_GRASP["tangents"])``.
    """
    p, n = _points_normals(points, normals)
    R = contact_frames(n, tangents)
    blocks = [np.vstack([R[i], skew(p[i]) @ R[i]]) for i in range(p.shape[0])]
    return np.hstack(blocks)


# --------------------------------------------------------------------------- the seed's grasp

BIONIC_ARM_REFERENCE_GRASP: dict[str, Any] = {
    # Seed 003, section VI: thumb, index, middle contact points (mm in the paper -> metres).
    "points": np.array([[2.0, -11.0, 2.0], [-11.0, 11.0, 2.0], [15.0, 11.0, 2.0]]) * 1e-3,
    # The frames that reproduce the printed G^T (columns t1, t2, n of each contact): the thumb
    # pushes along +y with t1 = +z, t2 = +x; index and middle push along -y with t1 = +x,
    # t2 = +z. Both are right-handed with t2 = n x t1.
    "normals": np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, -1.0, 0.0]]),
    "tangents": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
    "mass": 0.51,
    "mu": 0.8,
    # G^T as printed in the paper (9 x 6), for the test that the frames above are the paper's.
    "G_T_printed": np.array(
        [
            [0, 0, 1, -0.011, -0.002, 0],
            [1, 0, 0, 0, 0.002, 0.011],
            [0, 1, 0, -0.002, 0, 0.002],
            [1, 0, 0, 0, 0.002, -0.011],
            [0, 0, 1, 0.011, 0.011, 0],
            [0, -1, 0, 0.002, 0, 0.011],
            [1, 0, 0, 0, 0.002, -0.011],
            [0, 0, 1, 0.011, -0.015, 0],
            [0, -1, 0, 0.002, 0, -0.015],
        ],
        dtype=np.float64,
    ),
}
"""The seed-003 experiment's grasp: contact points, frames, object mass (kg), friction."""


def bionic_arm_reference_problem(solver: Solver = "socp", **kwargs: Any) -> GraspForceProblem:
    """The seed's grasp as a :class:`GraspForceProblem` (kwargs go to its constructor)."""
    g = BIONIC_ARM_REFERENCE_GRASP
    return GraspForceProblem(
        g["points"], g["normals"], g["mu"], tangents=g["tangents"], solver=solver, **kwargs
    )


def gravity_wrench(mass: float, direction: Any = (0.0, 0.0, -1.0), com: Any = None) -> FloatArray:
    """External wrench (6,) of an object's weight: force ``m g d`` at the centre of mass."""
    if not (np.isfinite(mass) and mass >= 0):
        raise ValueError(f"mass must be finite and >= 0, got {mass}")
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    force = mass * GRAVITY * d
    c = np.zeros(3) if com is None else np.asarray(com, dtype=np.float64)
    return np.concatenate([force, np.cross(c, force)])


def tripod_grasp(robot: Any) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The ``bionic-arm`` hand in a tripod (thumb roll 1.0 rad, fingers at 90 % closure) on the
    sphere through its thumb, index and middle tips: ``(points, normals, jacobian,
    torque_limits)`` for :class:`GraspForceProblem`, with the robot's own hand Jacobian in the
    contact frames and its rated finger torques as symmetric limits (kinematics only: no
    physics is opened)."""
    lim = robot.joint_limits
    q = np.zeros(lim.shape[0])
    q[5] = 1.0
    q[6:] = lim[6:, 0] + 0.9 * (lim[6:, 1] - lim[6:, 0])
    fingers = ("thumb", "index", "middle")
    tips = np.array([robot.fingertip(f, q) for f in fingers])
    pts = tips - tips.mean(axis=0)
    nrm = -pts / np.linalg.norm(pts, axis=1, keepdims=True)
    hand = robot.hand_joints
    jt = robot.hand_jacobian({f: np.zeros(3) for f in fingers}, q)[:, hand]
    rated = robot.torque_limits[hand]
    return pts, nrm, contact_jacobian(contact_frames(nrm), jt), np.column_stack([-rated, rated])


# --------------------------------------------------------------------------- results


@dataclass
class GraspForceResult:
    """The optimised contact forces and how the solve went.

    Attributes
    ----------
    forces_local : (l, 3) ``(f_t1, f_t2, f_n)`` per contact in its own frame (N); NaN when no
        solution was found.
    forces_object : (l, 3) the same forces in the object frame (N).
    status : ``"optimal"``, ``"infeasible"`` (no forces satisfy the cones, balance and torque
        limits: e.g. the object is too heavy for mu; certified by the solver, or decided by
        :meth:`GraspForceProblem.feasibility_gap` when the solver could not certify it),
        ``"max_iter"``, ``"inaccurate"`` or ``"numerical_error"`` (the solver stopped and a
        balancing force does exist). ``info["why"]`` explains every decided outcome.
    objective : ``f^T W f / 2`` at the solution (NaN when none).
    solve_time : wall-clock seconds of the solve (excluding the problem build).
    solver : which solver produced it; iterations : its iteration count.
    torques : (p,) joint torques ``J^T f + tau_e`` when a hand Jacobian was given, else None.
    residual : ``||G f + w_ext||_inf`` (N and N m mixed; 0 when exact).
    """

    forces_local: FloatArray
    forces_object: FloatArray
    status: str
    objective: float
    solve_time: float
    solver: str
    iterations: int = 0
    torques: FloatArray | None = None
    residual: float = float("nan")
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when the forces are usable (status optimal)."""
        return self.status == "optimal"

    @property
    def forces(self) -> FloatArray:
        """Stacked local forces (3l,)."""
        return self.forces_local.reshape(-1)

    def friction_margin(self, mu: Any) -> FloatArray:
        """``mu f_n - ||f_t||`` per contact (>= 0 inside the cone)."""
        f = self.forces_local
        return np.asarray(mu) * f[:, 2] - np.hypot(f[:, 0], f[:, 1])


# --------------------------------------------------------------------------- the problem


class GraspForceProblem:
    """One grasp's force optimisation, built once and re-solved for new wrenches.

    Parameters
    ----------
    points, normals, tangents : the contacts, see :func:`grasp_matrix`.
    mu : friction coefficient, a scalar or one per contact (> 0).
    solver : ``"socp"``, ``"qp"`` or ``"neurodynamic"``.
    weights : cost matrix W (3l x 3l, symmetric positive definite) or a (3l,) diagonal;
        default identity.
    jacobian : optional hand Jacobian J (3l x p) mapping joint velocities to the stacked
        contact velocities in the contact frames, so that ``tau = J^T f + tau_e``.
    torque_limits : (p, 2) lower/upper joint torques (N m); needs ``jacobian``; infinite
        entries are dropped.
    pyramid_facets : facets k >= 3 of the inscribed friction pyramid used by ``qp``.
    qp_backend : the qpsolvers backend for ``qp`` (default: clarabel when installed, else the
        first available).
    tol : the neurodynamic network's residual tolerance; net_max_iter its step budget.
    socp_tol : clarabel's gap and feasibility tolerances for ``socp`` (its defaults are 1e-8).
    max_normal_force : the largest normal force (N) any contact may apply when deciding a
        solve that its solver could not certify (``numerical_error``, ``max_iter``,
        ``inaccurate``): if no forces up to it balance the wrench, the result is
        ``infeasible`` and ``info["why"]`` says so. Default :data:`DEFAULT_MAX_NORMAL_FORCE`.
    """

    def __init__(
        self,
        points: Any,
        normals: Any,
        mu: Any,
        *,
        tangents: Any = None,
        solver: Solver = "socp",
        weights: Any = None,
        jacobian: Any = None,
        torque_limits: Any = None,
        pyramid_facets: int = 8,
        qp_backend: str | None = None,
        tol: float = 1e-10,
        net_max_iter: int = 100_000,
        socp_tol: float = 1e-9,
        max_normal_force: float | None = None,
    ) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver {solver!r} is not one of {', '.join(SOLVERS)}")
        self.G = grasp_matrix(points, normals, tangents)
        self.points, _ = _points_normals(points, normals)
        self.frames = contact_frames(np.asarray(normals, dtype=np.float64), tangents)
        l = self.points.shape[0]
        self.l = l
        mu_arr = np.broadcast_to(np.asarray(mu, dtype=np.float64), (l,)).copy()
        if not np.all(np.isfinite(mu_arr)) or np.any(mu_arr <= 0):
            raise ValueError(f"mu must be finite and > 0 at every contact, got {mu_arr}")
        self.mu = mu_arr
        nv = 3 * l
        if weights is None:
            W: FloatArray = np.eye(nv)
        else:
            W = np.asarray(weights, dtype=np.float64)
            if W.shape == (nv,):
                W = np.diag(W)
            if W.shape != (nv, nv) or not np.all(np.isfinite(W)):
                raise ValueError(f"weights must be (3l,) or (3l, 3l) finite, got {W.shape}")
            if not np.allclose(W, W.T) or np.min(np.linalg.eigvalsh(W)) <= 0:
                raise ValueError("weights must be symmetric positive definite")
        self.W = W
        self.J: FloatArray | None = None
        self.tau_lo = np.zeros(0)
        self.tau_hi = np.zeros(0)
        self._lo_rows = np.zeros(0, dtype=np.intp)
        self._hi_rows = np.zeros(0, dtype=np.intp)
        if jacobian is not None:
            J = np.asarray(jacobian, dtype=np.float64)
            if J.ndim != 2 or J.shape[0] != nv:
                raise ValueError(f"jacobian must have shape (3l={nv}, p), got {J.shape}")
            if not np.all(np.isfinite(J)):
                raise ValueError("jacobian must be finite")
            self.J = J
            p = J.shape[1]
            if torque_limits is not None:
                lim = np.asarray(torque_limits, dtype=np.float64)
                if lim.shape != (p, 2):
                    raise ValueError(f"torque_limits must have shape (p={p}, 2), got {lim.shape}")
                if np.any(np.isnan(lim)) or np.any(lim[:, 0] > lim[:, 1]):
                    raise ValueError("torque_limits need lower <= upper and no NaN")
                self.tau_lo, self.tau_hi = lim[:, 0].copy(), lim[:, 1].copy()
                self._lo_rows = np.flatnonzero(np.isfinite(self.tau_lo))
                self._hi_rows = np.flatnonzero(np.isfinite(self.tau_hi))
        elif torque_limits is not None:
            raise ValueError("torque_limits need a jacobian (the hand's J, 3l x p)")
        if pyramid_facets < 3:
            raise ValueError(f"pyramid_facets must be >= 3, got {pyramid_facets}")
        self.pyramid_facets = int(pyramid_facets)
        self.solver = solver
        self.qp_backend = qp_backend
        self.tol = tol
        self.net_max_iter = net_max_iter
        if not 0 < socp_tol < 1e-3:
            raise ValueError(f"socp_tol must be in (0, 1e-3), got {socp_tol}")
        self.socp_tol = float(socp_tol)
        if max_normal_force is not None and not (0 < max_normal_force < np.inf):
            raise ValueError(f"max_normal_force must be finite and > 0, got {max_normal_force}")
        self.max_normal_force = float(max_normal_force or DEFAULT_MAX_NORMAL_FORCE)
        self._built: Any = None

    # ------------------------------------------------------------------ shared pieces

    @property
    def n_torque_rows(self) -> int:
        return int(len(self._lo_rows) + len(self._hi_rows))

    def _check_wrench(self, wrench: Any, tau_e: Any) -> tuple[FloatArray, FloatArray]:
        w = np.asarray(wrench, dtype=np.float64)
        if w.shape != (6,):
            raise ValueError(f"wrench must have shape (6,) (force, torque), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError("wrench must be finite (no NaN or inf)")
        p = 0 if self.J is None else self.J.shape[1]
        te = np.zeros(p) if tau_e is None else np.asarray(tau_e, dtype=np.float64)
        if te.shape != (p,):
            raise ValueError(f"tau_e must have shape ({p},), got {te.shape}")
        if not np.all(np.isfinite(te)):
            raise ValueError("tau_e must be finite")
        return w, te

    def _torque_rhs(self, te: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Right-hand sides of ``J^T f <= tau_U - tau_e`` and ``-J^T f <= tau_e - tau_L``."""
        return (self.tau_hi - te)[self._hi_rows], (te - self.tau_lo)[self._lo_rows]

    def _result(
        self, f: FloatArray | None, status: str, t: float, iters: int, w: FloatArray, te: FloatArray
    ) -> GraspForceResult:
        l = self.l
        if f is None or status not in ("optimal", "inaccurate"):
            nan = np.full((l, 3), np.nan)
            return GraspForceResult(nan, nan.copy(), status, float("nan"), t, self.solver, iters)
        fl = f.reshape(l, 3)
        fo = np.einsum("lij,lj->li", self.frames, fl)
        obj = 0.5 * float(f @ self.W @ f)
        tau = None if self.J is None else self.J.T @ f + te
        res = float(np.max(np.abs(self.G @ f + w)))
        return GraspForceResult(fl, fo, status, obj, t, self.solver, iters, tau, res)

    # ------------------------------------------------------------------ solve

    def solve(self, wrench: Any, tau_e: Any = None) -> GraspForceResult:
        """Optimise the contact forces for the external wrench (6,) on the object.

        Parameters
        ----------
        wrench : (6,) external force (N) and torque (N m) acting on the object, object frame
            (e.g. :func:`gravity_wrench`); the contacts must cancel it.
        tau_e : (p,) external joint torques at the fingers (gravity, inertia), when a
            Jacobian was given.
        """
        w, te = self._check_wrench(wrench, tau_e)
        if self.solver == "socp":
            res = self._solve_socp(w, te)
        elif self.solver == "qp":
            res = self._solve_qp(w, te)
        else:
            res = self._solve_neuro(w, te)
        if res.status not in ("optimal", "infeasible"):
            self._decide_feasibility(res, w, te)
        elif res.status == "infeasible" and "why" not in res.info:
            res.info["why"] = _CERTIFIED_BY[self.solver]
        return res

    # ---- deciding what a solver could not certify

    def feasibility_gap(self, wrench: Any, tau_e: Any = None) -> tuple[float, str]:
        """How far the contacts are from balancing ``wrench``: the least ``||S (G f + w)||_2``
        (N; S divides the torque rows by the largest contact distance from the origin) over
        forces inside the exact cones and torque limits with every normal force at most
        :attr:`max_normal_force`, and clarabel's status of that problem.

        Unlike the force optimisation this problem is always feasible (f = 0) and bounded, so an
        interior-point solver decides it even where the optimisation is only weakly infeasible
        (a wrench balanced only in the limit of infinite squeezing).
        """
        import clarabel
        from scipy import sparse

        w, te = self._check_wrench(wrench, tau_e)
        l, nv = self.l, 3 * self.l
        # x = (f, r); minimise r subject to (r, G f + w) in SOC(7), s = b - A x in each cone
        q = np.zeros(nv + 1)
        q[-1] = 1.0
        rows: list[Any] = []
        b: list[FloatArray] = []
        cones: list[Any] = []
        top = np.zeros((7, nv + 1))
        top[0, -1] = -1.0
        # torques over the grasp's radius: the gap is in newtons whatever the object's size
        radius = max(float(np.max(np.linalg.norm(self.points, axis=1))), 1e-3)
        scale = np.array([1.0, 1.0, 1.0, 1 / radius, 1 / radius, 1 / radius])
        top[1:, :nv] = -scale[:, None] * self.G
        rows.append(top)
        b.append(np.concatenate([[0.0], scale * w]))
        cones.append(clarabel.SecondOrderConeT(7))
        for i in range(l):
            c = np.zeros((3, nv + 1))
            c[0, 3 * i + 2] = -self.mu[i]
            c[1, 3 * i] = -1.0
            c[2, 3 * i + 1] = -1.0
            rows.append(c)
            b.append(np.zeros(3))
            cones.append(clarabel.SecondOrderConeT(3))
        ineq = [np.eye(nv + 1)[2:nv:3]]  # f_n <= max normal force
        rhs = [np.full(l, self.max_normal_force)]
        if self.J is not None and self.n_torque_rows:
            hi, lo = self._torque_rhs(te)
            JT = np.hstack([self.J.T, np.zeros((self.J.shape[1], 1))])
            ineq += [JT[self._hi_rows], -JT[self._lo_rows]]
            rhs += [hi, lo]
        A_in = np.vstack(ineq)
        rows.append(A_in)
        b.append(np.concatenate(rhs))
        cones.append(clarabel.NonnegativeConeT(A_in.shape[0]))
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        A = sparse.csc_matrix(np.vstack(rows))
        P = sparse.csc_matrix((nv + 1, nv + 1))
        sol = clarabel.DefaultSolver(P, q, A, np.concatenate(b), cones, settings).solve()
        return float(sol.x[-1]), str(sol.status)

    def torque_scale(self, wrench: Any, tau_e: Any = None) -> tuple[float, str]:
        """The least factor ``s`` on the torque limits with which these contacts balance
        ``wrench``: minimise ``s`` over forces inside the exact friction cones with
        ``s tau_L <= J^T f + tau_e <= s tau_U`` (normal forces at most
        :attr:`max_normal_force`); and clarabel's status.

        ``s <= 1``: the grasp holds within the limits; ``s > 1``: it needs ``s`` times the rated
        torques. With ``tau_e = 0`` the forces, and so ``s``, are linear in the wrench, so an
        object of ``1 / s`` times the wrench's weight is the heaviest these contacts hold within
        the limits. ``inf`` when no forces balance the wrench at any torque (friction alone
        fails). Needs a Jacobian and finite limits with ``tau_L <= 0 <= tau_U``.
        """
        import clarabel
        from scipy import sparse

        w, te = self._check_wrench(wrench, tau_e)
        if self.J is None or not self.n_torque_rows:
            raise ValueError("torque_scale needs a jacobian and finite torque_limits")
        if np.any(self.tau_lo[self._lo_rows] > 0) or np.any(self.tau_hi[self._hi_rows] < 0):
            raise ValueError("torque_scale needs torque limits with lower <= 0 <= upper")
        l, nv = self.l, 3 * self.l
        # x = (f, s); minimise s. Rows: G f = -w; +-J^T f -+ s tau <= -+tau_e; f_n <= bound;
        # the friction cones (s = b - A x in each cone, as in _build_socp).
        q = np.zeros(nv + 1)
        q[-1] = 1.0
        JT = self.J.T
        eq = np.hstack([self.G, np.zeros((6, 1))])
        hi = np.hstack([JT[self._hi_rows], -self.tau_hi[self._hi_rows, None]])
        lo = np.hstack([-JT[self._lo_rows], self.tau_lo[self._lo_rows, None]])
        fn = np.eye(nv + 1)[2:nv:3]
        ineq = np.vstack([hi, lo, fn, -np.eye(nv + 1)[-1:]])  # and s >= 0
        rhs = np.concatenate(
            [-te[self._hi_rows], te[self._lo_rows], np.full(l, self.max_normal_force), [0.0]]
        )
        C = np.zeros((nv, nv + 1))
        for i in range(l):
            C[3 * i, 3 * i + 2] = self.mu[i]
            C[3 * i + 1, 3 * i] = 1.0
            C[3 * i + 2, 3 * i + 1] = 1.0
        A = sparse.csc_matrix(np.vstack([eq, ineq, -C]))
        b = np.concatenate([-w, rhs, np.zeros(nv)])
        cones = [clarabel.ZeroConeT(6), clarabel.NonnegativeConeT(ineq.shape[0])]
        cones += [clarabel.SecondOrderConeT(3)] * l
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        P = sparse.csc_matrix((nv + 1, nv + 1))
        sol = clarabel.DefaultSolver(P, q, A, b, cones, settings).solve()
        status = str(sol.status)
        if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
            return float("inf"), status
        return float(sol.x[-1]), status

    def _decide_feasibility(self, res: GraspForceResult, w: FloatArray, te: FloatArray) -> None:
        """Turn a solver's uncertified outcome into ``infeasible`` when the contacts cannot
        balance the wrench, saying why in ``res.info``; otherwise leave the status as it is."""
        gap, status = self.feasibility_gap(w, te)
        tol = 1e-6 * max(1.0, float(np.linalg.norm(w)))
        res.info["feasibility_gap"] = gap
        if status not in ("Solved", "AlmostSolved"):
            res.info["why"] = f"{res.status}; the feasibility check was inconclusive ({status})"
            return
        if gap > tol:
            res.info["why"] = (
                f"{self.solver} stopped with {res.status}; no forces inside the friction cones"
                f"{' and torque limits' if self.n_torque_rows else ''} with normal forces "
                f"<= {self.max_normal_force:g} N balance the wrench (the closest misses it by "
                f"{gap:.3g} N)"
            )
            res.info["solver_status"] = res.status
            res.status = "infeasible"
            res.forces_local = np.full((self.l, 3), np.nan)
            res.forces_object = res.forces_local.copy()
            res.objective = float("nan")
            res.torques = None
        else:
            res.info["why"] = f"{res.status}; a balancing force exists (gap {gap:.2g})"

    # ---- socp: clarabel's native API, structure built once, b updated per solve

    def _build_socp(self) -> Any:
        import clarabel
        from scipy import sparse

        l, nv = self.l, 3 * self.l
        blocks = [sparse.csc_matrix(self.G)]
        cones: list[Any] = [clarabel.ZeroConeT(6)]
        rows_t = []
        if self.J is not None and self.n_torque_rows:
            JT = self.J.T
            rows_t = [JT[self._hi_rows], -JT[self._lo_rows]]
            blocks.append(sparse.csc_matrix(np.vstack(rows_t)))
            cones.append(clarabel.NonnegativeConeT(self.n_torque_rows))
        # Friction cone i as s = b - A f in SOC(3): s = (mu f_n, f_t1, f_t2), so A = -C_i.
        C = np.zeros((nv, nv))
        for i in range(l):
            C[3 * i, 3 * i + 2] = self.mu[i]
            C[3 * i + 1, 3 * i] = 1.0
            C[3 * i + 2, 3 * i + 1] = 1.0
            cones.append(clarabel.SecondOrderConeT(3))
        blocks.append(sparse.csc_matrix(-C))
        A = sparse.vstack(blocks, format="csc")
        P = sparse.triu(sparse.csc_matrix(self.W), format="csc")
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        # Keep the problem's structure intact so that b can be updated in place.
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        # Tighter than clarabel's 1e-8 defaults (1e-9 unless told): the forces, not just the
        # cost, agree with the network to ~1e-6 relative; at 1e-10 about one solve in 300 of
        # the benchmark stopped at AlmostSolved.
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = self.socp_tol
        settings.tol_ktratio = 1e-8
        # Iterative refinement of the KKT solves costs ~20 % of a solve here and changed no
        # digit that the tests check (balance, cones, homogeneity, agreement with the network).
        settings.iterative_refinement_enable = False
        b = np.zeros(A.shape[0])
        solver = clarabel.DefaultSolver(P, np.zeros(nv), A, b, cones, settings)
        return {"solver": solver, "b": b, "n_t": self.n_torque_rows}

    def _solve_socp(self, w: FloatArray, te: FloatArray) -> GraspForceResult:
        import clarabel

        if self._built is None:
            self._built = self._build_socp()
        built = self._built
        b = built["b"]
        b[:6] = -w
        if built["n_t"]:
            hi, lo = self._torque_rhs(te)
            b[6 : 6 + built["n_t"]] = np.concatenate([hi, lo])
        t0 = time.perf_counter()
        built["solver"].update(b=b)
        sol = built["solver"].solve()
        t = time.perf_counter() - t0
        S = clarabel.SolverStatus
        status = {
            S.Solved: "optimal",
            S.AlmostSolved: "inaccurate",
            S.PrimalInfeasible: "infeasible",
            S.AlmostPrimalInfeasible: "infeasible",
            S.MaxIterations: "max_iter",
            S.MaxTime: "max_iter",
        }.get(sol.status, "numerical_error")
        f = np.asarray(sol.x, dtype=np.float64) if status in ("optimal", "inaccurate") else None
        return self._result(f, status, t, int(sol.iterations), w, te)

    # ---- qp: inscribed friction pyramid through qpsolvers

    def pyramid(self) -> FloatArray:
        """Inequality rows D (l k x 3l) of the inscribed pyramid, ``D f <= 0``.

        Facet j of contact i: ``cos(th_j) f_t1 + sin(th_j) f_t2 - mu cos(pi/k) f_n <= 0`` with
        ``th_j = 2 pi j / k``. Its inscribed circle has radius ``mu cos(pi/k) f_n``, so
        the pyramid lies inside the true cone and contains the cone of ``mu cos(pi/k)``.
        """
        k, l = self.pyramid_facets, self.l
        th = 2.0 * np.pi * np.arange(k) / k
        D = np.zeros((l * k, 3 * l))
        for i in range(l):
            r = slice(i * k, (i + 1) * k)
            D[r, 3 * i] = np.cos(th)
            D[r, 3 * i + 1] = np.sin(th)
            D[r, 3 * i + 2] = -self.mu[i] * np.cos(np.pi / k)
        return D

    def _backend(self) -> str:
        import qpsolvers

        if self.qp_backend is not None:
            if self.qp_backend not in qpsolvers.available_solvers:
                raise ValueError(
                    f"qp backend {self.qp_backend!r} is not installed; available: "
                    f"{', '.join(qpsolvers.available_solvers)}"
                )
            return self.qp_backend
        if "clarabel" in qpsolvers.available_solvers:
            return "clarabel"
        return str(qpsolvers.available_solvers[0])

    def _solve_qp(self, w: FloatArray, te: FloatArray) -> GraspForceResult:
        import qpsolvers
        from scipy import sparse

        if self._built is None:
            rows = [self.pyramid()]
            if self.J is not None and self.n_torque_rows:
                rows += [self.J.T[self._hi_rows], -self.J.T[self._lo_rows]]
            Gin = np.vstack(rows)
            self._built = {
                "P": sparse.csc_matrix(self.W),
                "Gin": sparse.csc_matrix(Gin),
                "A": sparse.csc_matrix(self.G),
                "nk": self.l * self.pyramid_facets,
                "backend": self._backend(),
            }
        built = self._built
        h = np.zeros(built["Gin"].shape[0])
        if self.n_torque_rows:
            hi, lo = self._torque_rhs(te)
            h[built["nk"] :] = np.concatenate([hi, lo])
        problem = qpsolvers.Problem(
            built["P"], np.zeros(3 * self.l), built["Gin"], h, built["A"], -w
        )
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            # the backend warns on infeasibility; the status below reports it instead
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(problem, solver=built["backend"])
        t = time.perf_counter() - t0
        # qpsolvers reports only found / not found; with a feasible start-free interior-point
        # backend "not found" is the backend's infeasibility certificate, so report it as such
        # and keep the backend's own status string beside it.
        status = "optimal" if sol.found else "infeasible"
        res = self._result(sol.x if sol.found else None, status, t, 0, w, te)
        extras = getattr(sol, "extras", {}) or {}
        raw = extras.get("status") if isinstance(extras, dict) else None
        if raw is not None:
            res.info["backend_status"] = str(raw)
        res.info["backend"] = built["backend"]
        return res

    # ---- neurodynamic: the projection network on the exact cones

    def _build_neuro(self) -> Any:
        from sparsectl.plugins.grasp.optim.neurodynamic import ConeSet, ProjectionNetwork

        nv = 3 * self.l
        nt_hi, nt_lo = len(self._hi_rows), len(self._lo_rows)
        ns = nt_hi + nt_lo
        n = nv + ns
        # Torque limits become equalities with non-negative slacks (the paper's tau_B, eq. 21):
        # J^T f + s_hi = tau_U - tau_e and -J^T f + s_lo = tau_e - tau_L.
        A = np.zeros((6 + ns, n))
        A[:6, :nv] = self.G
        if ns and self.J is not None:
            A[6 : 6 + nt_hi, :nv] = self.J.T[self._hi_rows]
            A[6 + nt_hi :, :nv] = -self.J.T[self._lo_rows]
            A[6:, nv:] = np.eye(ns)
        Q = np.zeros((n, n))
        Q[:nv, :nv] = self.W
        lower = np.concatenate([np.full(nv, -np.inf), np.zeros(ns)])
        upper = np.full(n, np.inf)
        cones = np.arange(nv, dtype=np.intp).reshape(self.l, 3)
        net = ProjectionNetwork(
            Q,
            A,
            ConeSet(lower, upper, cones, self.mu),
            tol=self.tol,
            max_iter=self.net_max_iter,
        )
        return {"net": net, "ns": ns}

    def _solve_neuro(self, w: FloatArray, te: FloatArray) -> GraspForceResult:
        if self._built is None:
            self._built = self._build_neuro()
        built = self._built
        b = np.zeros(6 + built["ns"])
        b[:6] = -w
        if built["ns"]:
            hi, lo = self._torque_rhs(te)
            b[6:] = np.concatenate([hi, lo])
        r = built["net"].solve(None, b)
        f = r.x[: 3 * self.l]
        res = self._result(
            f if r.status == "optimal" else None, r.status, r.solve_time, r.iterations, w, te
        )
        res.info.update(network_time=r.network_time, natural_residual=r.residual)
        return res


def optimize_grasp_forces(
    points: Any,
    normals: Any,
    mu: Any,
    wrench: Any,
    solver: Solver = "socp",
    torque_limits: Any = None,
    jacobian: Any = None,
    *,
    tangents: Any = None,
    tau_e: Any = None,
    **kwargs: Any,
) -> GraspForceResult:
    """Optimise the contact forces of one grasp (builds a :class:`GraspForceProblem`).

    Parameters
    ----------
    points : (l, 3) contact points, object frame (m); normals : (l, 3) unit inward normals.
    mu : friction coefficient(s) (> 0); wrench : (6,) external wrench on the object.
    solver : ``"socp"`` (exact cones, clarabel), ``"qp"`` (pyramid, qpsolvers) or
        ``"neurodynamic"`` (projection network).
    torque_limits : (p, 2) joint torque limits (N m), needs ``jacobian`` (3l x p).
    tangents : optional first tangents of the contact frames; tau_e : (p,) external joint
        torques; other keywords go to :class:`GraspForceProblem`.

    Returns
    -------
    GraspForceResult
        forces per contact (local and object frame), status, objective, solve time.
        For repeated solves of one grasp build the problem once and call ``solve``.
    """
    problem = GraspForceProblem(
        points,
        normals,
        mu,
        tangents=tangents,
        solver=solver,
        jacobian=jacobian,
        torque_limits=torque_limits,
        **kwargs,
    )
    return problem.solve(wrench, tau_e)


# the names of sparsectl 0.1, served for one release
_DEPRECATED = {
    "SEED003_GRASP": "BIONIC_ARM_REFERENCE_GRASP",
    "seed003_grasp_problem": "bionic_arm_reference_problem",
}


__getattr__ = deprecated_names(__name__, _DEPRECATED)
