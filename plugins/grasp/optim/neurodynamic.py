"""The recurrent projection network of seed 003, section V.C (equations 30-33).

The network solves a convex quadratic program

    minimise   x^T Q x / 2 + c^T x
    subject to A x = b,   x in K

where K is a product of boxes (joint-limit bounds, eq. 29) and friction cones
``||(f_t1, f_t2)|| <= mu f_n`` (eq. 14). The primal-dual pair u = (x, y) solves the linear
variational inequality (31): with

    M = [[Q, -A^T], [A, 0]],   p = [c; -b],   Omega = K x [-omega, omega]^m

u* satisfies ``(u - u*)^T (M u* + p) >= 0`` for all u in Omega, equivalently the projection
equation (32) ``P_Omega(u - (M u + p)) - u = 0``. The network (33)

    du/dt = gamma (E + M^T) (P_Omega(u - (M u + p)) - u)

is globally convergent for a monotone M (here M + M^T = diag(2Q, 0) is positive semidefinite).
The paper writes it with Q = I; this module keeps Q general and integrates the ODE with explicit
Euler steps in the scaled time s = gamma t, so ``gamma`` only converts the number of steps into
the network's physical settling time (reported as ``network_time``).

Convergence is detected with the natural residual ``||P_Omega(u - F(u)) - u||_inf``, which is
zero exactly at a solution of (31). Primal infeasibility shows as a network that never settles:
the equality residual ``A x - b`` stays away from zero while the dual state grows linearly; that
signature is reported as status ``"infeasible"``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sparsectl.types import FloatArray

__all__ = ["ConeSet", "NeurodynamicResult", "ProjectionNetwork", "project_friction_cones"]

_KERNEL: Any = None


def _kernel() -> Any:
    """The compiled Euler-step kernel, or None when the extension is not built.

    The numpy loop computes the same steps (the tests run both); the kernel is ~50x faster on
    these small dense problems because it avoids a dozen numpy calls per step.
    """
    global _KERNEL
    if _KERNEL is None:
        try:
            # the compiled kernel exists only after a build: mypy sees it or not
            from sparsectl.plugins.grasp.optim import _neuro_kernel  # type: ignore[attr-defined,unused-ignore]

            _KERNEL = _neuro_kernel
        except ImportError:
            _KERNEL = False
    return _KERNEL or None


@dataclass(frozen=True)
class ConeSet:
    """The primal feasible set K of the network: bounds plus friction cones.

    Parameters
    ----------
    lower, upper : (n,) bounds on every variable (``-inf`` / ``inf`` where unbounded).
    cones : (l, 3) integer indices ``(t1, t2, n)`` of the variables forming each friction cone;
        those variables must be unbounded in ``lower``/``upper``.
    mu : (l,) friction coefficients of the cones (> 0).
    """

    lower: FloatArray
    upper: FloatArray
    cones: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.intp))
    mu: FloatArray = field(default_factory=lambda: np.zeros(0))

    def project(self, x: FloatArray) -> FloatArray:
        """Euclidean projection of x (n,) onto K (a new array)."""
        out = np.clip(x, self.lower, self.upper)
        if len(self.mu):
            out = project_friction_cones(out, self.cones, self.mu)
        return out


def project_friction_cones(x: FloatArray, cones: np.ndarray, mu: FloatArray) -> FloatArray:
    """Project the cone blocks of x onto ``{(t, n): ||t|| <= mu n}`` (in place on a copy).

    Parameters
    ----------
    x : (n,) vector; cones : (l, 3) indices (t1, t2, n); mu : (l,) coefficients.

    Notes
    -----
    Closed form for the scaled second-order cone: a point inside stays; a point in the polar
    cone (``mu ||t|| <= -n``) maps to the apex; any other point maps onto the boundary ray
    through its own tangential direction at ``n' = (mu ||t|| + n) / (1 + mu^2)``.
    """
    out = np.array(x, dtype=np.float64, copy=True)
    t1, t2, nn = out[cones[:, 0]], out[cones[:, 1]], out[cones[:, 2]]
    s = np.hypot(t1, t2)
    inside = s <= mu * nn
    polar = mu * s <= -nn
    alpha = (mu * s + nn) / (1.0 + mu * mu)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(s > 0.0, alpha * mu / np.where(s > 0.0, s, 1.0), 0.0)
    new_n = np.where(inside, nn, np.where(polar, 0.0, alpha))
    new_t1 = np.where(inside, t1, np.where(polar, 0.0, scale * t1))
    new_t2 = np.where(inside, t2, np.where(polar, 0.0, scale * t2))
    out[cones[:, 0]], out[cones[:, 1]], out[cones[:, 2]] = new_t1, new_t2, new_n
    return out


@dataclass
class NeurodynamicResult:
    """What one run of the network gives.

    Attributes
    ----------
    x : (n,) primal state at the end; y : (m,) dual state (multipliers of A x = b, in the
        caller's row scaling).
    status : ``"optimal"`` (residual below tolerance), ``"infeasible"`` (the equality cannot be
        met inside K), or ``"max_iter"`` (neither within the step budget).
    iterations : Euler steps taken; residual : final natural residual (inf-norm, scaled rows).
    eq_residual : ``||A x - b||_inf`` in the caller's units; network_time : settling time in
        seconds of the continuous network for the given gamma (steps x step / gamma).
    solve_time : wall-clock seconds.
    """

    x: FloatArray
    y: FloatArray
    status: str
    iterations: int
    residual: float
    eq_residual: float
    network_time: float
    solve_time: float
    info: dict[str, Any] = field(default_factory=dict)


class ProjectionNetwork:
    """Equation (33) for one problem structure (Q, A, K), reusable for new (c, b).

    Parameters
    ----------
    Q : (n, n) symmetric positive semidefinite cost matrix.
    A : (m, n) equality matrix (m may be 0).
    cones : the feasible set K.
    gamma : the network's design gain (1/s); only scales ``network_time``.
    omega : bound on the dual state, the paper's "numerically infinite" omega (after row scaling).
    tol : natural-residual tolerance (inf-norm) for convergence.
    max_iter : Euler step budget.
    step : Euler step in scaled time; default ``1.8 / (||E + M^T||_2 (1 + ||M||_2))``, below
        the explicit-Euler stability bound of the linearised flow.

    Notes
    -----
    The rows of A are scaled to unit norm and Q to unit largest diagonal before building M:
    the solution x is unchanged, but torque rows with centimetre lever arms (grasp maps) and
    force rows no longer differ by two orders of magnitude, which otherwise makes the network
    settle two orders of magnitude slower. The seed's scaling parameter lambda_f = 1000 plays
    the same role (metres to millimetres).
    """

    def __init__(
        self,
        Q: FloatArray,
        A: FloatArray,
        cones: ConeSet,
        *,
        gamma: float = 1e6,
        omega: float = 1e8,
        tol: float = 1e-9,
        max_iter: int = 200_000,
        step: float | None = None,
    ) -> None:
        Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
        n = Q.shape[0]
        A = np.asarray(A, dtype=np.float64).reshape(-1, n)
        if gamma <= 0 or omega <= 0 or tol <= 0 or max_iter < 1:
            raise ValueError("gamma, omega and tol must be > 0 and max_iter >= 1")
        self.n, self.m = n, A.shape[0]
        row = np.linalg.norm(A, axis=1)
        self._row_scale = np.where(row > 0, 1.0 / np.where(row > 0, row, 1.0), 1.0)
        qmax = float(np.max(np.abs(np.diag(Q)))) if n else 1.0
        self._q_scale = 1.0 / qmax if qmax > 0 else 1.0
        As = A * self._row_scale[:, None]
        Qs = Q * self._q_scale
        self._A, self._As, self._Qs = A, As, Qs
        M = np.block([[Qs, -As.T], [As, np.zeros((self.m, self.m))]])
        self._M = M
        self._B = np.eye(n + self.m) + M.T
        if step is None:
            # Where the projection is locally linear (a diagonal D of 0/1 on boxes), the flow is
            # u' = -(E + M^T)(E - D (E - M)) (u - u*), whose eigenvalues are bounded by
            # ||E + M^T|| (1 + ||M||); explicit Euler is stable for steps below 2 / that bound.
            nb = float(np.linalg.norm(self._B, 2))
            nm = float(np.linalg.norm(M, 2))
            step = 1.8 / (nb * (1.0 + nm))
        self.step = float(step)
        self.cones = cones
        self.gamma, self.omega, self.tol, self.max_iter = float(gamma), float(omega), tol, max_iter
        self._u: FloatArray | None = None
        self.use_kernel = True

    @property
    def compiled(self) -> bool:
        """True when the Euler steps run in the compiled kernel (else the numpy loop)."""
        return self.use_kernel and _kernel() is not None

    def reset(self) -> None:
        """Forget the warm-start state (the next solve starts from the origin)."""
        self._u = None

    def _project(self, u: FloatArray) -> FloatArray:
        out = np.empty_like(u)
        out[: self.n] = self.cones.project(u[: self.n])
        out[self.n :] = np.clip(u[self.n :], -self.omega, self.omega)
        return out

    def solve(
        self,
        c: FloatArray | None = None,
        b: FloatArray | None = None,
        *,
        warm_start: bool = True,
        check_every: int = 25,
    ) -> NeurodynamicResult:
        """Run the network from the last state (or zero) until it settles.

        Parameters
        ----------
        c : (n,) linear cost (default 0); b : (m,) equality right-hand side (default 0).
        warm_start : start from the previous solve's state (the network runs continuously
            online, so each control period starts where the last one ended).
        check_every : steps between convergence / infeasibility checks.
        """
        t0 = time.perf_counter()
        n, m = self.n, self.m
        c = np.zeros(n) if c is None else np.asarray(c, dtype=np.float64).reshape(n)
        b = np.zeros(m) if b is None else np.asarray(b, dtype=np.float64).reshape(m)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(b))):
            raise ValueError("the network's c and b must be finite")
        bs = b * self._row_scale
        p = np.concatenate([c * self._q_scale, -bs])
        u = self._u.copy() if (warm_start and self._u is not None) else np.zeros(n + m)
        u = np.ascontiguousarray(self._project(u))
        M, B, h = self._M, self._B, self.step
        kernel = _kernel() if self.use_kernel else None
        if kernel is not None:
            IM = np.ascontiguousarray(np.eye(n + m) - M)
            Bc = np.ascontiguousarray(B)
            lo = np.concatenate([self.cones.lower, np.full(m, -self.omega)])
            hi = np.concatenate([self.cones.upper, np.full(m, self.omega)])
            cones = np.ascontiguousarray(self.cones.cones, dtype=np.int64).reshape(-1, 3)
            mu = np.ascontiguousarray(self.cones.mu, dtype=np.float64)
            pc = np.ascontiguousarray(p)
            work = np.empty(n + m)
            e = np.zeros(n + m)
        status = "max_iter"
        it = 0
        res = np.inf
        history: list[tuple[float, float]] = []
        while it < self.max_iter:
            if kernel is not None:
                kernel.euler_steps(IM, Bc, pc, u, lo, hi, cones, mu, h, check_every, work, e)
            else:
                for _ in range(check_every):
                    e = self._project(u - (M @ u + p)) - u
                    u = u + h * (B @ e)
            it += check_every
            res = float(np.max(np.abs(e))) if e.size else 0.0
            if res <= self.tol * (1.0 + float(np.max(np.abs(u[:n]), initial=0.0))):
                status = "optimal"
                break
            if m:
                eq = float(np.max(np.abs(self._As @ u[:n] - bs)))
                ynorm = float(np.max(np.abs(u[n:])))
                history.append((eq, ynorm))
                if self._looks_infeasible(history, ynorm):
                    status = "infeasible"
                    break
        x = u[:n].copy()
        self._u = u
        eq_res = float(np.max(np.abs(self._A @ x - b))) if m else 0.0
        y = u[n:] * self._row_scale / self._q_scale
        return NeurodynamicResult(
            x=x,
            y=y,
            status=status,
            iterations=it,
            residual=res,
            eq_residual=eq_res,
            network_time=it * h / self.gamma,
            solve_time=time.perf_counter() - t0,
        )

    def _looks_infeasible(self, history: list[tuple[float, float]], ynorm: float) -> bool:
        """The infeasibility signature: duals running away while A x - b stays put.

        A feasible problem's duals converge to bounded multipliers; for an infeasible one the
        dual state integrates a residual bounded away from zero and grows linearly until it
        hits omega. We declare infeasibility when, over the last 40 checks, the equality
        residual changed by less than 1 % and stayed above 1e-6 (scaled rows), and the dual
        state grew by more than 20 %.
        """
        if ynorm >= 0.999 * self.omega:
            return True
        w = 40
        if len(history) < 2 * w:
            return False
        eq_old, y_old = history[-w]
        eq_new, y_new = history[-1]
        steady = abs(eq_new - eq_old) <= 0.01 * max(eq_old, 1e-300) and eq_new > 1e-6
        growing = y_new > 1.2 * y_old and y_new > 10.0
        return bool(steady and growing)
