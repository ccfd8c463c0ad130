"""Probabilistic roadmap planning for an arm, with PyBullet collision checking.

Seed 004 (Sec. 2.2.2, its Algorithm 1) plans the arm's long motions with an improved PRM. This
module has the pieces, independent of the plugin machinery:

- :class:`PlanningWorld`: a private headless PyBullet client with a copy of the robot (its
  generated URDF, self-collision on) and the obstacles. Configurations are checked there, so the
  live simulation is never touched. Self-collision ignores the link pairs that are adjacent or
  collide in (almost) every configuration (an "allowed collision matrix", as MoveIt builds it by
  sampling); the fixed base may touch the table it stands on. Obstacles get a safety ``margin``.
- :class:`PRM`: Lazy PRM (Bohlin & Kavraki 2000). Nodes are sampled collision-free, either in
  joint space or - the variant seed 004 uses - in the end effector's space (random tool positions
  in the workspace, gripper pointing down with a random yaw; joints by inverse kinematics warm-
  started from the nearest node). Each node is joined to its k nearest neighbours without
  checking; A* finds the shortest path, and only its edges are checked (at ``resolution`` rad).
  A colliding edge is deleted and the search repeated; a roadmap that cannot connect grows by
  another batch of nodes, up to ``max_nodes`` or the time budget. The straight start-goal edge
  is tried first.
- :func:`shortcut`: random shortcutting of the path (straight segments that are free replace
  detours), then removal of collinear waypoints.
- :class:`Trajectory`: time parameterisation within the joint velocity and acceleration limits:
  each segment is a synchronised rest-to-rest trapezoidal profile, the slowest joint at its
  limit, the others scaled (straight lines in joint space stay straight, so the checked path is
  the executed path).
"""

from __future__ import annotations

import heapq
import itertools
import math
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "Obstacle",
    "PlanningWorld",
    "PRM",
    "PlanResult",
    "shortcut",
    "Trajectory",
    "obstacles_from_scene",
]


@dataclass(frozen=True)
class Obstacle:
    """A static primitive: shape 'box' (size = full extents), 'cylinder' (radius, height),
    'sphere' (radius); world position and quaternion (x, y, z, w)."""

    shape: str
    size: tuple[float, ...]
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    label: str = ""


def obstacles_from_scene(scene: Any, ignore: tuple[str, ...] = ("floor",)) -> list[Obstacle]:
    """Obstacles for every body of a :class:`~sparsectl.plugins.robots.bullet.scene.Scene`
    but ``ignore``.

    The shapes come from the scene's catalogue specs and the poses from the scene now.
    """
    out = []
    for label, spec in scene.specs.items():
        if label in ignore:
            continue
        pos, quat = scene.pose(label)
        if spec.shape == "box":
            size: tuple[float, ...] = tuple(spec.size)
        elif spec.shape == "cylinder":
            size = (spec.radius, spec.height)
        else:
            size = (spec.radius,)
        out.append(Obstacle(spec.shape, size, tuple(pos), tuple(quat), label))
    return out


class PlanningWorld:
    """A private PyBullet world for collision queries of one robot among obstacles.

    Parameters
    ----------
    urdf : the robot's URDF text.
    base_position, base_orientation : where its root link is in the world.
    joint_names : the planned joints, in the order configurations are given.
    fixed : positions of other movable joints (by name) held during planning.
    obstacles : the static obstacles.
    margin : clearance kept from obstacles (m).
    """

    def __init__(
        self,
        urdf: str,
        base_position: np.ndarray,
        base_orientation: np.ndarray,
        joint_names: tuple[str, ...],
        obstacles: list[Obstacle],
        margin: float = 0.01,
        fixed: dict[str, float] | None = None,
        acm_samples: int = 150,
        rng: np.random.Generator | None = None,
    ) -> None:
        from sparsectl.plugins.robots.bullet.client import connect

        self.sim = connect()
        self._tmp = Path(tempfile.mkdtemp(prefix="sparsectl-prm-"))
        path = self._tmp / "robot.urdf"
        path.write_text(urdf, encoding="utf-8")
        sim = self.sim
        self.robot = sim.loadURDF(
            str(path),
            np.asarray(base_position, float).tolist(),
            np.asarray(base_orientation, float).tolist(),
            useFixedBase=True,
            flags=sim.URDF_USE_SELF_COLLISION | sim.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT,
        )
        names = {
            sim.getJointInfo(self.robot, j)[1].decode(): j
            for j in range(sim.getNumJoints(self.robot))
        }
        self.link_names = {-1: "base"} | {
            j: sim.getJointInfo(self.robot, j)[12].decode()
            for j in range(sim.getNumJoints(self.robot))
        }
        missing = [n for n in joint_names if n not in names]
        if missing:
            raise ValueError(f"the robot has no joints {missing}")
        self.joint_ids = [names[n] for n in joint_names]
        self.joint_names = tuple(joint_names)
        lim = [sim.getJointInfo(self.robot, j)[8:10] for j in self.joint_ids]
        self.limits = np.array(lim, float)
        for name, value in (fixed or {}).items():
            if name in names:
                sim.resetJointState(self.robot, names[name], float(value))
        self.margin = float(margin)
        self.obstacles: list[int] = []
        self.obstacle_labels: list[str] = []
        for ob in obstacles:
            self.add_obstacle(ob)
        self.checks = 0
        self.attached: tuple[int, int, np.ndarray, np.ndarray] | None = None
        self.allowed: set[tuple[int, int]] = set()
        self._build_acm(acm_samples, rng or np.random.default_rng(0))

    # ------------------------------------------------------------------ world

    def add_obstacle(self, ob: Obstacle) -> int:
        sim = self.sim
        if ob.shape == "box":
            col = sim.createCollisionShape(sim.GEOM_BOX, halfExtents=[s / 2 for s in ob.size])
        elif ob.shape == "cylinder":
            col = sim.createCollisionShape(sim.GEOM_CYLINDER, radius=ob.size[0], height=ob.size[1])
        elif ob.shape == "sphere":
            col = sim.createCollisionShape(sim.GEOM_SPHERE, radius=ob.size[0])
        else:
            raise ValueError(f"unknown obstacle shape {ob.shape!r}")
        body = sim.createMultiBody(0, col, -1, list(ob.position), list(ob.orientation))
        self.obstacles.append(body)
        self.obstacle_labels.append(ob.label)
        return int(body)

    def attach(self, ob: Obstacle, link: str, q: np.ndarray, shrink: float = 0.004) -> None:
        """Carry ``ob`` rigidly with ``link`` from now on: ``ob`` is where it is with the robot
        at configuration ``q``; it is checked against the obstacles in every configuration.

        The carried shape is ``shrink`` m smaller on every side and checked without the margin:
        it starts resting on the table, which must not count as a collision.
        """
        self.detach()
        self._set(np.asarray(q, float))
        from sparsectl.geometry import matrix_to_quat, quat_to_matrix

        lid = next(j for j, n in self.link_names.items() if n == link)
        st = self.sim.getLinkState(self.robot, lid, computeForwardKinematics=True)
        lr, lp = quat_to_matrix(np.array(st[5])), np.array(st[4])
        if ob.shape == "box":
            size: tuple[float, ...] = tuple(max(1e-3, s - 2 * shrink) for s in ob.size)
        else:
            size = tuple(max(1e-3, s - shrink) for s in ob.size)
        body = self.add_obstacle(Obstacle(ob.shape, size, ob.position, ob.orientation, ob.label))
        self.obstacles.pop()  # not an obstacle of its own: it moves with the link
        self.obstacle_labels.pop()
        rel_r = lr.T @ quat_to_matrix(np.array(ob.orientation))
        rel_p = lr.T @ (np.array(ob.position) - lp)
        self.attached = (body, lid, rel_p, rel_r)
        self._quat = matrix_to_quat

    def detach(self) -> None:
        if self.attached is not None:
            self.sim.removeBody(self.attached[0])
            self.attached = None

    def _build_acm(self, samples: int, rng: np.random.Generator) -> None:
        """Allowed self-collision pairs: those in contact in >= 95% of random configurations
        (shapes that overlap by construction at a joint), and the two jaws of a gripper."""
        counts: dict[tuple[int, int], int] = {}
        for _ in range(samples):
            self._set(rng.uniform(self.limits[:, 0], self.limits[:, 1]))
            self.sim.performCollisionDetection()
            for pair in self._self_pairs():
                counts[pair] = counts.get(pair, 0) + 1
        self.allowed = {p for p, c in counts.items() if c >= 0.95 * samples}
        jaws = [j for j, n in self.link_names.items() if n.startswith("jaw")]
        self.allowed |= {(a, b) for a in jaws for b in jaws if a < b}

    def _self_pairs(self) -> set[tuple[int, int]]:
        out = set()
        for c in self.sim.getContactPoints(bodyA=self.robot, bodyB=self.robot):
            a, b = c[3], c[4]
            if a != b:
                out.add((min(a, b), max(a, b)))
        return out

    def _set(self, q: np.ndarray) -> None:
        for jid, v in zip(self.joint_ids, q, strict=True):
            self.sim.resetJointState(self.robot, jid, float(v))

    def collides(self, q: np.ndarray) -> bool:
        """True when configuration q touches an obstacle (within the margin) or itself."""
        self.checks += 1
        self._set(q)
        sim = self.sim
        for body in self.obstacles:
            for c in sim.getClosestPoints(self.robot, body, self.margin):
                if c[3] != -1:  # the fixed base stands on the table
                    return True
        if self.attached is not None:
            from sparsectl.geometry import quat_to_matrix

            body, lid, rel_p, rel_r = self.attached
            st = sim.getLinkState(self.robot, lid, computeForwardKinematics=True)
            lr, lp = quat_to_matrix(np.array(st[5])), np.array(st[4])
            sim.resetBasePositionAndOrientation(
                body, (lr @ rel_p + lp).tolist(), self._quat(lr @ rel_r).tolist()
            )
            for ob in self.obstacles:
                if sim.getClosestPoints(body, ob, 0.0):
                    return True
        sim.performCollisionDetection()
        return bool(self._self_pairs() - self.allowed)

    def segment_free(self, q0: np.ndarray, q1: np.ndarray, resolution: float) -> bool:
        """The straight joint-space segment is collision-free at ``resolution`` rad steps
        (checked coarse to fine: midpoints first, where a collision is found soonest)."""
        n = max(1, int(math.ceil(float(np.max(np.abs(q1 - q0))) / resolution)))
        order = _bisection_order(n)
        for k in order:
            if self.collides(q0 + (q1 - q0) * (k / n)):
                return False
        return True

    def close(self) -> None:
        sim = self.__dict__.pop("sim", None)
        if sim is not None:
            try:
                if sim.isConnected():
                    sim.disconnect()
            finally:
                sim._client = -1
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> PlanningWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _bisection_order(n: int) -> list[int]:
    """1..n coarse to fine: the end first, then by decreasing power of two dividing k
    (n/2, n/4 and 3n/4, ... for n a power of two)."""
    return sorted(range(1, n + 1), key=lambda k: (k != n, -(k & -k), k))


# --------------------------------------------------------------------------- the roadmap


@dataclass
class PlanResult:
    """Outcome of one query. ``status``: 'ok', 'start in collision', 'goal in collision',
    'no path' (no collision-free path within the node budget), 'time budget exceeded' (only
    with a wall-clock ``time_budget``)."""

    status: str
    path: np.ndarray | None = None  # (M, n) waypoints after shortcutting
    raw_path: np.ndarray | None = None  # before shortcutting
    planning_s: float = 0.0
    nodes: int = 0
    edges_checked: int = 0
    collision_checks: int = 0

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "status": self.status,
            "planning_s": round(self.planning_s, 5),
            "nodes": self.nodes,
            "edges_checked": self.edges_checked,
            "collision_checks": self.collision_checks,
        }
        if self.path is not None:
            out["waypoints"] = len(self.path)
            out["path_length_rad"] = round(path_length(self.path), 5)
        if self.raw_path is not None:
            out["raw_path_length_rad"] = round(path_length(self.raw_path), 5)
        return out


def path_length(path: np.ndarray) -> float:
    """Sum of the Euclidean joint-space lengths of the segments (rad)."""
    return float(np.linalg.norm(np.diff(np.asarray(path), axis=0), axis=1).sum())


@dataclass
class PRM:
    """Lazy PRM over a :class:`PlanningWorld` (see the module docstring).

    ``sampler(rng, n) -> (n, dof)`` candidate configurations (joint or end-effector sampling);
    the default samples the joint limits uniformly.
    """

    world: PlanningWorld
    rng: np.random.Generator
    k: int = 10
    batch: int = 150
    max_nodes: int = 1200
    resolution: float = 0.04
    time_budget: float | None = None
    sampler: Any = None
    nodes: list[np.ndarray] = field(default_factory=list)
    edges: dict[int, dict[int, float]] = field(default_factory=dict)
    checked: dict[tuple[int, int], bool] = field(default_factory=dict)
    _edges_checked: int = 0
    _sampled: int = 0

    def _sample(self, n: int) -> np.ndarray:
        if self.sampler is not None:
            return np.asarray(self.sampler(self.rng, n), float)
        lim = self.world.limits
        return self.rng.uniform(lim[:, 0], lim[:, 1], size=(n, len(lim)))

    def _add_node(self, q: np.ndarray) -> int:
        self.nodes.append(np.asarray(q, float))
        i = len(self.nodes) - 1
        self.edges[i] = {}
        return i

    def _connect(self, new: list[int]) -> None:
        """Join nodes to their k nearest neighbours (unchecked: lazy)."""
        from scipy.spatial import cKDTree

        pts = np.array(self.nodes)
        tree = cKDTree(pts)
        kk = min(self.k + 1, len(pts))
        _, nbrs = tree.query(pts[new], k=kk)
        for i, row in zip(new, np.atleast_2d(nbrs), strict=True):
            for j in map(int, np.atleast_1d(row)):
                if j == i or self.checked.get((min(i, j), max(i, j))) is False:
                    continue  # itself, or an edge already found in collision
                w = float(np.linalg.norm(pts[i] - pts[j]))
                self.edges[i][j] = w
                self.edges[j][i] = w

    def grow(self, n: int) -> int:
        """Add up to n collision-free sampled nodes; returns how many were added."""
        self._sampled += n
        added = []
        for q in self._sample(n):
            if not self.world.collides(q):
                added.append(self._add_node(q))
        if added:
            self._connect(added)
        return len(added)

    def _astar(self, s: int, g: int) -> list[int] | None:
        goal = self.nodes[g]
        h = {s: float(np.linalg.norm(self.nodes[s] - goal))}
        dist = {s: 0.0}
        prev: dict[int, int] = {}
        done: set[int] = set()
        counter = itertools.count()
        heap = [(h[s], next(counter), s)]
        while heap:
            _, _, u = heapq.heappop(heap)
            if u in done:
                continue
            if u == g:
                out = [g]
                while out[-1] != s:
                    out.append(prev[out[-1]])
                return out[::-1]
            done.add(u)
            for v, w in self.edges[u].items():
                nd = dist[u] + w
                if nd < dist.get(v, math.inf):
                    dist[v] = nd
                    prev[v] = u
                    hv = float(np.linalg.norm(self.nodes[v] - goal))
                    heapq.heappush(heap, (nd + hv, next(counter), v))
        return None

    def _edge_ok(self, a: int, b: int) -> bool:
        key = (min(a, b), max(a, b))
        if key not in self.checked:
            self.checked[key] = self.world.segment_free(
                self.nodes[a], self.nodes[b], self.resolution
            )
            self._edges_checked += 1
        return self.checked[key]

    def plan(self, start: np.ndarray, goal: np.ndarray, shortcut_iters: int = 60) -> PlanResult:
        """A collision-free path from start to goal (joint configurations)."""
        t0 = time.perf_counter()
        checks0 = self.world.checks
        self._edges_checked = 0
        start, goal = np.asarray(start, float), np.asarray(goal, float)

        def result(status: str, **kw: Any) -> PlanResult:
            return PlanResult(
                status,
                planning_s=time.perf_counter() - t0,
                nodes=len(self.nodes),
                edges_checked=self._edges_checked,
                collision_checks=self.world.checks - checks0,
                **kw,
            )

        if self.world.collides(start):
            return result("start in collision")
        if self.world.collides(goal):
            return result("goal in collision")
        if self.world.segment_free(start, goal, self.resolution):
            path = np.array([start, goal])
            return result("ok", path=path, raw_path=path)
        # start and goal join the roadmap (they are valid nodes for later queries too)
        s = self._add_node(start)
        g = self._add_node(goal)
        self._connect([s, g])
        while True:
            route = self._astar(s, g)
            if route is None:
                exhausted = self._sampled >= 5 * self.max_nodes  # the sampler finds nothing
                if len(self.nodes) >= self.max_nodes or exhausted:
                    return result("no path")
                # the wall clock only where asked for: it makes the outcome machine-dependent
                budget = self.time_budget
                if budget is not None and time.perf_counter() - t0 > budget:
                    return result("time budget exceeded")
                self.grow(self.batch)
                self._connect([s, g])
                continue
            bad = next(
                ((a, b) for a, b in zip(route, route[1:], strict=False) if not self._edge_ok(a, b)),
                None,
            )
            if bad is None:
                raw = np.array([self.nodes[i] for i in route])
                path = shortcut(raw, self.world, self.rng, shortcut_iters, self.resolution)
                return result("ok", path=path, raw_path=raw)
            a, b = bad
            self.edges[a].pop(b, None)
            self.edges[b].pop(a, None)


def shortcut(
    path: np.ndarray,
    world: PlanningWorld,
    rng: np.random.Generator,
    iterations: int = 60,
    resolution: float = 0.04,
) -> np.ndarray:
    """Random shortcutting: join two random waypoints by a straight segment when it is free;
    then drop waypoints that lie on the segment of their neighbours."""
    pts = [np.asarray(p, float) for p in path]
    for _ in range(iterations):
        if len(pts) <= 2:
            break
        i, j = sorted(rng.choice(len(pts), size=2, replace=False))
        if j - i < 2:
            continue
        if world.segment_free(pts[i], pts[j], resolution):
            pts = pts[: i + 1] + pts[j:]
    out = [pts[0]]
    for a, b in zip(pts[1:], pts[2:], strict=False):
        d1, d2 = a - out[-1], b - a
        cos = float(d1 @ d2) / max(1e-12, float(np.linalg.norm(d1) * np.linalg.norm(d2)))
        if cos < 1 - 1e-9:
            out.append(a)
    out.append(pts[-1])
    return np.array(out)


# --------------------------------------------------------------------------- timing


class Trajectory:
    """A joint path timed within velocity and acceleration limits (see the module docstring).

    Parameters
    ----------
    path : (M, n) waypoints.
    vmax, amax : (n,) joint speed (rad/s) and acceleration (rad/s^2) limits.
    """

    def __init__(self, path: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> None:
        self.path = np.asarray(path, float)
        self.vmax = np.asarray(vmax, float)
        self.amax = np.asarray(amax, float)
        if np.any(self.vmax <= 0) or np.any(self.amax <= 0):
            raise ValueError("velocity and acceleration limits must be positive")
        self._seg: list[tuple[float, float, float]] = []  # (duration, s_speed, s_accel)
        for a, b in zip(self.path, self.path[1:], strict=False):
            d = np.abs(b - a)
            if float(d.max()) < 1e-12:
                self._seg.append((0.0, 0.0, 0.0))
                continue
            with np.errstate(divide="ignore"):
                vs = float(np.min(np.where(d > 0, self.vmax / d, np.inf)))
                acc = float(np.min(np.where(d > 0, self.amax / d, np.inf)))
            if vs * vs / acc >= 1.0:  # triangular: never reaches the speed limit
                vs = math.sqrt(acc)
                dur = 2.0 / vs
            else:
                dur = 1.0 / vs + vs / acc
            self._seg.append((dur, vs, acc))
        self.starts = np.concatenate([[0.0], np.cumsum([s[0] for s in self._seg])])

    @property
    def duration(self) -> float:
        return float(self.starts[-1])

    def _s(self, seg: int, tau: float) -> float:
        dur, vs, acc = self._seg[seg]
        if dur == 0.0:
            return 1.0
        ta = vs / acc
        if tau < ta:
            return 0.5 * acc * tau * tau
        if tau > dur - ta:
            r = dur - tau
            return 1.0 - 0.5 * acc * r * r
        return 0.5 * acc * ta * ta + vs * (tau - ta)

    def __call__(self, t: float) -> np.ndarray:
        """Joint positions at time t (s); before 0 the start, after the end the goal."""
        if t <= 0 or len(self.path) == 1:
            return self.path[0].copy()
        if t >= self.duration:
            return self.path[-1].copy()
        seg = int(np.searchsorted(self.starts, t, side="right") - 1)
        seg = min(seg, len(self._seg) - 1)
        s = self._s(seg, t - self.starts[seg])
        return np.asarray(self.path[seg] + s * (self.path[seg + 1] - self.path[seg]))
