"""Speed that knows the distance: the planners' side of the contact-force limit.

A position-servoed arm commanded into a surface presses with its full torque, and a point that
arrives fast hits hard. :class:`ClearanceGovernor` asks the robot how close its moving links
(and what they hold) are to each surface it knows (the ``proximity`` capability: PyBullet's
``getClosestPoints`` against the scene) and applies the robot's limit curve
(``robot.approach``, an :class:`~sparsectl.plugins.robots.bullet.proximity.ApproachLimit`) to
the part of the commanded motion that goes towards each surface:

- a streamed tool command (``gesture-mapping``) is moved back so that its approach this tick
  is at most ``speed(d) * dt`` and it stays ``standoff`` off the surface
  (:meth:`ClearanceGovernor.limit_step`);
- a timed trajectory (``prm``, ``gesture-pick-place``) is slowed down, its clock advancing by
  the fraction of a tick that keeps the approach speed under the curve
  (:meth:`ClearanceGovernor.time_scale`);
- a joint-space motion (``posture``: a hand's fingers moving to a named posture) is slowed by
  the fraction that keeps every link's approach under the curve, each link's velocity from the
  robot's Jacobian (:meth:`ClearanceGovernor.joint_scale`); the fingers still touch, at the
  curve's contact speed: touching is what they are for, and the hand's grip bounds the force;
- an arm's joint-space reach (``hybrid-motion-force``) is changed as little as possible (in a
  weighted joint metric) so that every link's approach stays under the curve and no link comes
  closer than ``standoff`` within the tick (:meth:`ClearanceGovernor.joint_velocity`): a link
  that reaches the stand-off stops there, and the rest of the motion (along the surface, away
  from it, other joints) goes on. Slowing alone was not enough: at the curve's contact speed the
  reach kept pushing a touching link into the object for as long as it had not arrived.

The distance is the robot's now; the command leads the servoed arm, so each surface's
distance is corrected by how far the command is ahead of the tool along its normal.
Only the approach component is limited: the force of a touch comes from the speed and the
commanded depth along the normal, and motion along or away from a surface stays free.
"""

from __future__ import annotations

import math
import typing
from typing import Any

import numpy as np

from sparsectl.capabilities import Kinematic, ProximitySensing

__all__ = ["ClearanceGovernor"]


class ClearanceGovernor:
    """Limits commands by the robot's clearance (see the module docstring); counts what it did."""

    def __init__(self, robot: Any) -> None:
        self.robot = typing.cast(ProximitySensing, robot)
        self.limited = 0
        """Commands whose approach was slowed."""
        self.clamped = 0
        """Commands moved back to the stand-off (they were closer, or inside a surface)."""
        self.min_clearance = math.inf
        """The smallest clearance seen (m)."""
        self.stopped: list[tuple[str, str]] = []
        """(link, surface) pairs that the last :meth:`joint_velocity` held at the stand-off."""

    def _surfaces(self) -> list[dict[str, Any]]:
        pts = self.robot.clearance()
        for c in pts:
            self.min_clearance = min(self.min_clearance, float(c["distance"]))
        return pts

    def limit_step(
        self, previous: np.ndarray, command: np.ndarray, tool: np.ndarray, dt: float
    ) -> np.ndarray:
        """The tool position to command instead of ``command`` (world, m).

        ``previous`` is the last commanded tool position, ``tool`` where the tool is now, ``dt``
        the tick (s). Towards each surface the step from ``previous`` is cut to the curve's
        speed at the previous command's clearance, and the result is kept ``standoff`` off it.
        """
        curve = self.robot.approach
        out = np.array(command, float)
        limited = clamped = False
        for c in self._surfaces():
            n, d = np.asarray(c["normal"], float), float(c["distance"])
            d_prev = d + float((previous - tool) @ n)  # the previous command's clearance
            approach = -float((out - previous) @ n)
            allowed = curve.speed(d_prev) * dt
            if approach > allowed + 1e-12:
                out = out + (approach - allowed) * n
                limited = True
            d_new = d + float((out - tool) @ n)
            if d_new < curve.standoff - 1e-9:
                out = out + (curve.standoff - d_new) * n
                clamped = True
        self.limited += int(limited)
        self.clamped += int(clamped)
        return out

    def time_scale(self, tool: np.ndarray, planned: np.ndarray, velocity: np.ndarray) -> float:
        """The fraction (0, 1] of real time a trajectory's clock may advance this tick so that
        its tool ``velocity`` (m/s, world) approaches no surface faster than the curve allows;
        ``planned`` is the trajectory's tool position now, ``tool`` the actual one."""
        curve = self.robot.approach
        scale = 1.0
        for c in self._surfaces():
            n, d = np.asarray(c["normal"], float), float(c["distance"])
            approach = -float(velocity @ n)
            if approach <= 0:
                continue
            d_cmd = d + float((planned - tool) @ n)
            scale = min(scale, curve.speed(d_cmd) / approach)
        if scale < 1.0:
            self.limited += 1
        return scale

    def joint_scale(self, q: np.ndarray, qdot: np.ndarray) -> float:
        """The fraction (0, 1] of the joint velocity ``qdot`` (at joint positions ``q``) under
        which no link's nearest point approaches its surface faster than the curve allows at
        that point's distance. Needs the robot's ``kinematics`` (Jacobians in its base frame);
        a held object's points (``held:<label>``) move with the links that hold it."""
        curve = self.robot.approach
        scale = 1.0
        for row, d, _ in self._approach_rows(q):
            approach = float(row @ qdot)
            if approach > 0:
                scale = min(scale, curve.speed(d) / approach)
        if scale < 1.0:
            self.limited += 1
        return scale

    def joint_velocity(
        self,
        q: np.ndarray,
        qdot: np.ndarray,
        dt: float,
        joints: np.ndarray | None = None,
        weights: np.ndarray | None = None,
    ) -> np.ndarray:
        """The joint velocity to command instead of ``qdot`` (at joint positions ``q``, for a
        tick of ``dt`` s): the nearest to it in the metric ``weights`` (the joints' costs, e.g.
        a motion QP's Q; default 1) that changes only ``joints`` (indices; default all) and
        under which each link's nearest point approaches its surface at most at

            ``min(speed(d), max(d - standoff, 0) / dt)``,

        the curve's speed at its distance ``d``, and no more than brings it to the stand-off
        within the tick: at the stand-off the approach is zero, whatever the rest of the motion.

        The constraints are ``a_i . x <= b_i`` with ``a_i`` the point's approach per unit joint
        velocity (``-n . J_p``) and ``b_i >= 0`` its allowance, so standing still is always
        allowed; the projection is Hildreth's dual coordinate ascent (a few points and joints:
        exact to 1e-9 m/s within a few dozen sweeps). A held object's points move with the
        links that hold it and are skipped, as in :meth:`joint_scale`."""
        qdot = np.asarray(qdot, float)
        n = qdot.shape[0]
        free = np.zeros(n)
        free[np.arange(n) if joints is None else np.asarray(joints, int)] = 1.0
        if weights is not None:
            w = np.asarray(weights, float)
            if np.any(w <= 0):
                raise ValueError("joint_velocity: weights must be positive")
            free = free / w
        curve = self.robot.approach
        near = self._approach_rows(q)
        self.stopped = []
        if not near:
            return qdot.copy()
        # each point's allowance this tick: the curve's speed, and no further than the stand-off
        stop = [max(d - curve.standoff, 0.0) / dt if dt > 0 else 0.0 for _, d, _ in near]
        speed = [curve.speed(d) for _, d, _ in near]
        A = np.array([row for row, _, _ in near])
        b = np.minimum(speed, stop)
        stops = [st < sp for st, sp in zip(stop, speed, strict=True)]
        pairs = [pair for _, _, pair in near]
        # x = qdot - M A^T lam, lam >= 0 (M = W^-1 on the free joints, 0 elsewhere)
        MA = A * free  # rows a_i M
        gram = MA @ A.T
        lam = np.zeros(len(b))
        x = qdot.copy()
        if np.all(A @ x <= b + 1e-12):
            return x
        for _ in range(200):
            worst = 0.0
            for i in range(len(b)):
                if gram[i, i] <= 1e-18:
                    continue  # no free joint moves this point: nothing to change
                excess = float(A[i] @ x - b[i])
                new = max(0.0, lam[i] + excess / gram[i, i])
                if new != lam[i]:
                    x = x - (new - lam[i]) * MA[i]
                    lam[i] = new
                worst = max(worst, excess)
            if worst <= 1e-9:
                break
        self.limited += 1
        self.stopped = [p for p, s, m in zip(pairs, stops, lam, strict=True) if s and m > 0]
        if self.stopped:
            self.clamped += 1
        return x

    def _approach_rows(self, q: np.ndarray) -> list[tuple[np.ndarray, float, tuple[str, str]]]:
        """For each near point of a robot link (a held object's skipped): its approach velocity
        per unit joint velocity (a row in the robot's joint order, so ``row @ qdot`` is how fast
        it closes on its surface), its distance (m) and the (link, surface) pair. Needs the
        robot's ``kinematics`` (Jacobians in its base frame)."""
        robot = typing.cast(Kinematic, self.robot)
        base, rot = robot.base_pose()
        out: list[tuple[np.ndarray, float, tuple[str, str]]] = []
        for c in self._surfaces():
            link = str(c["link"])
            if link.startswith("held:"):
                continue
            jac = robot.jacobian(link, q)
            origin = robot.forward_kinematics(link, q)[:3, 3]
            arm = rot.T @ (np.asarray(c["position"], float) - base) - origin
            # the point's velocity per joint: the link origin's plus the link's rotation
            # about it (v = Jv qdot + (Jw qdot) x arm = (Jv - [arm]x Jw) qdot), in the world
            lin = rot @ (jac[:3] - np.cross(arm, jac[3:].T).T)
            row = -np.asarray(c["normal"], float) @ lin
            out.append((row, float(c["distance"]), (link, str(c["other"]))))
        return out

    def metrics(self) -> dict[str, Any]:
        return {
            "clearance_limited_steps": int(self.limited),
            "clearance_clamped_steps": int(self.clamped),
            "min_clearance_m": None
            if not math.isfinite(self.min_clearance)
            else round(self.min_clearance, 5),
        }
