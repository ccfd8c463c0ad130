"""The PRM planner: timing within limits, collision checking, planning around obstacles,
failures reported as such, and the ``prm`` plugin driving the aubo-i5 in simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sparsectl.plugin import Tick
from sparsectl.plugins.grasp.roadmap.core import (
    PRM,
    Obstacle,
    PlanningWorld,
    Trajectory,
    _bisection_order,
    obstacles_from_scene,
    path_length,
    shortcut,
)
from sparsectl.plugins.grasp.roadmap.planner import (
    ArmMotion,
    PRMPlanner,
    PRMSettings,
    down_rotation,
)
from sparsectl.types import ObjectEstimate, Pose

WALL_SCENE = {
    "objects": [
        {"name": "obstacle", "label": "wall_a", "position": [0.3, -0.02]},
        {"name": "obstacle", "label": "wall_b", "position": [0.3, 0.04]},
    ]
}
START = np.array([0.3, -0.3, 0.84])
GOAL = np.array([0.3, 0.3, 0.84])


# --------------------------------------------------------------------------- pure parts


def test_trajectory_respects_the_limits_and_ends_at_the_waypoints() -> None:
    path = np.array([[0.0, 0.0], [1.0, -0.5], [1.0, 0.5], [1.0, 0.5001]])
    vmax, amax = np.array([1.0, 0.5]), np.array([2.0, 2.0])
    traj = Trajectory(path, vmax, amax)
    ts = np.linspace(0, traj.duration, 4001)
    qs = np.array([traj(t) for t in ts])
    vel = np.diff(qs, axis=0) / np.diff(ts)[:, None]
    assert np.all(np.abs(vel) <= vmax * 1.001)
    acc = np.diff(vel, axis=0) / np.diff(ts)[1:, None]
    assert np.percentile(np.abs(acc), 99, axis=0).max() <= 2.0 * 1.01
    for k, start in enumerate(traj.starts):
        np.testing.assert_allclose(traj(start), path[k], atol=1e-9)
    np.testing.assert_allclose(traj(traj.duration + 5), path[-1])
    # segment 1: joint 0 moves 1 rad at v 1, a 2 -> trapezoid 1/1 + 1/2 = 1.5 s
    assert traj.starts[1] == pytest.approx(1.5)
    # segment 2: joint 1 moves 1 rad at v 0.5, a 2 -> 1/0.5 + 0.5/2 = 2.25 s
    assert traj.starts[2] - traj.starts[1] == pytest.approx(2.25)
    # a short move never reaches the speed: triangle 2 sqrt(d / a)
    tri = Trajectory(np.array([[0.0], [0.02]]), np.array([1.0]), np.array([2.0]))
    assert tri.duration == pytest.approx(2 * math.sqrt(0.02 / 2.0))
    with pytest.raises(ValueError, match="positive"):
        Trajectory(path, np.array([1.0, 0.0]), amax)


def test_bisection_order_is_a_permutation_coarse_first() -> None:
    for n in (1, 2, 7, 16, 33):
        order = _bisection_order(n)
        assert sorted(order) == list(range(1, n + 1))
    assert _bisection_order(8)[:3] == [8, 4, 2]


# --------------------------------------------------------------------------- collision world


@pytest.fixture(scope="module")
def arm():
    from sparsectl.plugins.robots.aubo_i5 import AuboI5

    robot = AuboI5({"scene": WALL_SCENE}, rng=np.random.default_rng(0)).open()
    motion = ArmMotion(
        robot, PRMSettings(), obstacles_from_scene(robot.scene), np.random.default_rng(0)
    )
    yield robot, motion
    motion.close()
    robot.close()


def test_world_detects_obstacles_and_keeps_home_free(arm) -> None:  # type: ignore[no-untyped-def]
    robot, motion = arm
    home = robot.joint_positions()[motion.idx]
    assert not motion.world.collides(home)
    # the tool inside the wall: its IK solution must collide
    q = motion.ik(np.array([0.3, 0.0, 0.84]), down_rotation(0.0), home)
    assert q is not None and motion.world.collides(q)
    # an extra obstacle right at the tool makes home collide too
    tool, _ = motion.tool_pose(home)
    with PlanningWorld(
        robot.urdf(),
        *robot.base_pose()[:1],
        np.array([0, 0, 0, 1.0]),
        motion.joints,
        [Obstacle("sphere", (0.03,), tuple(tool))],
    ) as w:
        assert w.collides(home)


def test_prm_goes_around_the_wall(arm) -> None:  # type: ignore[no-untyped-def]
    robot, motion = arm
    home = robot.joint_positions()[motion.idx]
    q_start, why = motion.goal_ik(START, down_rotation(0.0), home)
    q_goal, why2 = motion.goal_ik(GOAL, down_rotation(0.0), home)
    assert why == why2 == "ok"
    assert not motion.world.segment_free(q_start, q_goal, 0.04)  # the straight move hits the wall
    prm = PRM(motion.world, np.random.default_rng(3), sampler=motion._ee_sampler, batch=40)
    res = prm.plan(q_start, q_goal)
    assert res.ok, res.summary()
    assert res.path is not None and res.raw_path is not None and res.nodes > 2
    np.testing.assert_allclose(res.path[0], q_start)
    np.testing.assert_allclose(res.path[-1], q_goal)
    assert path_length(res.path) <= path_length(res.raw_path) + 1e-9
    for a, b in zip(res.path, res.path[1:], strict=False):
        assert motion.world.segment_free(a, b, 0.01)


def test_shortcut_straightens_a_detour_in_free_space(arm) -> None:  # type: ignore[no-untyped-def]
    robot, motion = arm
    home = robot.joint_positions()[motion.idx]
    detour = np.array(
        [
            home,
            home + [0.2, 0, 0, 0, 0, 0],
            home + [0.2, 0.1, 0, 0, 0, 0],
            home + [0, 0.1, 0, 0, 0, 0],
        ]
    )
    out = shortcut(detour, motion.world, np.random.default_rng(0), 50, 0.04)
    assert len(out) == 2
    np.testing.assert_allclose(out[-1], detour[-1])


def test_failures_are_reported(arm) -> None:  # type: ignore[no-untyped-def]
    robot, motion = arm
    home = robot.joint_positions()[motion.idx]
    res, traj = motion.plan_to(np.array([2.0, 0.0, 0.9]), down_rotation(0.0), home)
    assert traj is None and res.status == "target unreachable"
    res, traj = motion.plan_to(np.array([0.3, 0.0, 0.84]), down_rotation(0.0), home)
    assert traj is None and res.status == "target in collision"
    # no nodes can be sampled: the wall cannot be passed, the planner gives up
    q_start, _ = motion.goal_ik(START, down_rotation(0.0), home)
    q_goal, _ = motion.goal_ik(GOAL, down_rotation(0.0), home)
    empty = PRM(
        motion.world,
        np.random.default_rng(0),
        sampler=lambda rng, n: np.zeros((0, 6)),
        max_nodes=20,
    )
    assert empty.plan(q_start, q_goal).status == "no path"
    inside = motion.ik(np.array([0.3, 0.0, 0.84]), down_rotation(0.0), home)
    assert empty.plan(inside, q_goal).status == "start in collision"


# --------------------------------------------------------------------------- the plugin


def _run(planner: PRMPlanner, robot, estimates=(), seconds: float = 8.0) -> None:  # type: ignore[no-untyped-def]
    dt = 0.02
    for i in range(int(seconds / dt)):
        tick = Tick(i, i * dt, dt, (), robot.state(), estimates)
        cmd = planner.step(tick)
        if cmd is not None:
            robot.apply(cmd)
        robot.step(dt)
        if planner.done():
            break


def test_plugin_moves_the_tool_past_the_wall_without_touching_it() -> None:
    from sparsectl.plugins.robots.aubo_i5 import AuboI5

    with AuboI5({"scene": WALL_SCENE}, rng=np.random.default_rng(0)) as robot:
        planner = PRMPlanner({"goal": GOAL.tolist()}, robot=robot, rng=np.random.default_rng(1))
        with planner:
            hits = []
            dt = 0.02
            for i in range(400):
                cmd = planner.step(Tick(i, i * dt, dt, (), robot.state(), ()))
                if cmd is not None:
                    robot.apply(cmd)
                robot.step(dt)
                hits += [c for c in robot.contacts() if str(c["other"]).startswith("wall")]
                if planner.done():
                    break
            m = planner.metrics()
            assert m["status"] == "arrived", m
            assert not hits
            assert np.linalg.norm(robot.link_pose("tcp")[0] - GOAL) < 0.01


def test_plugin_approaches_the_perceived_object_and_holds_when_unreachable() -> None:
    from sparsectl.plugins.robots.aubo_i5 import AuboI5

    with AuboI5({}, rng=np.random.default_rng(0)) as robot:
        est = (ObjectEstimate("object0", Pose(np.array([0.25, 0.15, 0.765]))),)
        with PRMPlanner({"approach_m": 0.1}, robot=robot, rng=np.random.default_rng(1)) as planner:
            _run(planner, robot, est)
            assert planner.metrics()["status"] == "arrived"
            np.testing.assert_allclose(robot.link_pose("tcp")[0], [0.25, 0.15, 0.865], atol=0.01)
        far = (ObjectEstimate("object0", Pose(np.array([1.6, 0.0, 0.765]))),)
        with PRMPlanner({}, robot=robot, rng=np.random.default_rng(1)) as planner:
            before = robot.joint_positions()
            _run(planner, robot, far, seconds=0.5)
            assert planner.metrics()["status"] == "target unreachable"
            assert not planner.done()
            np.testing.assert_allclose(robot.joint_positions(), before, atol=2e-3)  # held
        with PRMPlanner({}, robot=robot, rng=np.random.default_rng(1)) as planner:
            _run(planner, robot, (), seconds=0.1)
            assert planner.metrics()["status"].startswith("waiting for a goal")
