"""The subspace planner: filtering, modes, retargeting, tasks, and one real grasp end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from sparsectl.plugin import Tick
from sparsectl.plugins.grasp.subspace.planner import SubspacePlanner, min_jerk, slerp
from sparsectl.plugins.grasp.subspace.retarget import HandRetargeter
from sparsectl.plugins.grasp.subspace.tasks import enclosure_point, named_frames
from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand, FingertipIK
from sparsectl.testing.doubles import PCA2D, CurveDataset, PointRobot
from sparsectl.types import CursorEvent


def _fingers_only(**cfg):
    data = CurveDataset({"frames": 150}).load()
    emb = PCA2D().fit(data.poses)
    robot = PointRobot({"n_joints": 3, "limit": 10.0}).open()
    planner = SubspacePlanner({"tasks": [], **cfg}, robot=robot, embedder=emb, data=data).open()
    return planner, robot, emb


def _drive(planner, robot, events_at, ticks, dt=1 / 60):
    out = []
    for i in range(ticks):
        ev = events_at(i)
        cmd = planner.step(Tick(i, i * dt, dt, ev, robot.state()))
        if cmd is not None:
            robot.apply(cmd)
            out.append(cmd.joint_targets.copy())
        robot.step(dt)
    return np.array(out)


def test_rate_limit_bounds_every_step_and_the_target_is_reached():
    planner, robot, emb = _fingers_only(max_joint_speed=1.5, smoothing_s=0.05)
    z = emb.embedding_[0]
    q = _drive(planner, robot, lambda i: [CursorEvent(i / 60, z)] if i == 0 else [], 600)
    steps = np.abs(np.diff(np.vstack([np.zeros(3), q]), axis=0)).max(axis=1)
    assert steps.max() <= 1.5 / 60 + 1e-12
    np.testing.assert_allclose(q[-1], emb.to_pose(z), atol=1e-6)
    assert planner.metrics()["max_joint_step_rad"] <= 1.5 / 60 + 1e-12


def test_low_pass_is_first_order():
    planner, robot, emb = _fingers_only(max_joint_speed=50.0, smoothing_s=0.1)
    z = emb.embedding_[10]
    want = emb.to_pose(z)
    q = _drive(planner, robot, lambda i: [CursorEvent(i / 60, z)] if i == 0 else [], 7)
    # after 6 more ticks (0.1 s = one time constant) 1 - e^-1 of the step is done
    np.testing.assert_allclose(q[6], want * (1 - math.exp(-7 / 60 / 0.1)), rtol=1e-9)


def test_click_mode_ignores_moves():
    planner, robot, emb = _fingers_only(mode="click", smoothing_s=0.0, max_joint_speed=50.0)
    a, b = emb.embedding_[0], emb.embedding_[-1]
    q = _drive(planner, robot, lambda i: [CursorEvent(0, a, click=(i == 0)), CursorEvent(0, b)], 30)
    np.testing.assert_allclose(q[-1], emb.to_pose(a), atol=1e-9)
    assert planner.metrics()["cursor_events"] == 1


def test_min_jerk_and_slerp():
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0 and min_jerk(0.5) == 0.5
    assert min_jerk(2.0) == 1.0
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    q1 = np.array([0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)])  # 90 deg about z
    mid = slerp(q0, q1, 0.5)
    np.testing.assert_allclose(mid, [0, 0, math.sin(math.pi / 8), math.cos(math.pi / 8)])


# --------------------------------------------------------------------------- retargeting


def test_thumb_ik_round_trip_inside_the_opposition_range():
    ik = FingertipIK(1.5)
    exact = HandRetargeter(ik, abduction_softening=0.0)
    eased = HandRetargeter(ik)
    rng = np.random.default_rng(0)
    lim = ik.limits
    worst = 0.0
    for _ in range(20):
        q = rng.uniform(lim[:, 0], lim[:, 1])
        q[0] = rng.uniform(math.radians(60), math.radians(90))
        targets = ik.forward(q)
        q2, err = exact.solve(targets)
        assert math.radians(60) - 1e-12 <= q2[0] <= math.radians(90) + 1e-12
        # exact up to the 1.5-degree opposition grid
        assert err[1:].max() < 1e-9 and err[0] < 3e-3
        np.testing.assert_allclose(ik.forward(q2)[1:], targets[1:], atol=1e-9)
        # the eased abduction costs at most a couple of millimetres, on curled fingers only
        _, err_eased = eased.solve(targets)
        worst = max(worst, float(err_eased[1:].max()))
    assert 0.0 < worst < 2.5e-3


def test_eased_abduction_is_continuous_where_the_tip_passes_under_the_knuckle():
    ik = FingertipIK(1.5)
    # a finger tip moving from in front of its knuckle to behind it, 1 cm to the side
    x = np.linspace(-0.01, 0.01, 201)
    local = np.column_stack([x, np.full_like(x, 0.01), np.full_like(x, -0.1)])
    exact = ik._planar(local)[:, 0]
    eased = ik._planar(local, soft=0.02)[:, 0]
    assert np.abs(np.diff(exact)).max() > math.radians(25)  # flips from +15 to -15 deg
    assert np.abs(np.diff(eased)).max() < math.radians(0.5)
    # far from the knuckle both give the tip's azimuth
    far = np.array([[0.15, 0.02, -0.02]])
    assert ik._planar(far, soft=0.02)[0, 0] == pytest.approx(math.atan(0.02 / 0.15), abs=3e-3)
    assert ik._planar(far)[0, 0] == pytest.approx(math.atan(0.02 / 0.15), abs=1e-12)


def test_a_human_pinch_closes_the_robot_pinch(hand_space):
    data, _ = hand_space
    ik = FingertipIK(1.5)
    rt = HandRetargeter(ik)
    X = data.poses[data.mask]
    h = X[named_frames(data, "precision-index/hold")].mean(axis=0).reshape(4, 3)
    g = np.linalg.norm(h[1] - h[0])
    assert g < rt.pinch_closed  # the data's pinch is a full pinch for the blend
    q = rt(h.reshape(-1))
    tips = ik.forward(q)
    gap = np.linalg.norm(tips[1] - tips[0])
    assert gap == pytest.approx(rt.factor * (g - rt.contact_gap), abs=2e-3)
    # without the correction the scaled tips stay centimetres apart
    q_plain, _ = ik.solve(1.5 * h)
    assert np.linalg.norm(ik.forward(q_plain)[1] - ik.forward(q_plain)[0]) > 0.03
    # an open hand is not touched by the correction
    h_open = h.copy()
    h_open[0] -= (rt.pinch_open + 0.02 - g) * (h[1] - h[0]) / g
    rt.targets(h_open.reshape(-1))
    assert rt.last_pinch_weight == 0.0


def test_calibration_maps_the_reach_range(hand_space):
    data, _ = hand_space
    ik = FingertipIK(1.5)
    rt = HandRetargeter(ik)
    X = data.poses[data.mask]
    from sparsectl.plugins.datasets.hand_model import HAND_DIGITS

    kn = np.array([HAND_DIGITS[d].base for d in ("thumb", "index", "middle", "ring")])
    rt.calibrate(X, kn, percentile=0.0)
    d = np.linalg.norm(X.reshape(-1, 4, 3) - kn, axis=2)
    lo, hi, rlo, rhi = rt._range
    # the least and most reaching frames of each finger land on the robot's range ends
    rt.pinch_open = rt.pinch_closed + 1e-9  # no pinch blending in this check
    rt.pinch_closed = 0.0
    for f in range(1, 4):
        for k, want in ((int(np.argmin(d[:, f])), rlo[f]), (int(np.argmax(d[:, f])), rhi[f])):
            t = rt.targets(X[k])
            assert np.linalg.norm(t[f] - ik.knuckles[f]) == pytest.approx(want, rel=1e-9)


# --------------------------------------------------------------------------- tasks


def test_config_rejects_bad_values():
    with pytest.raises(ValidationError, match="pinch_open"):
        SubspacePlanner({"pinch_open": 0.01, "pinch_closed": 0.02})
    with pytest.raises(ValidationError, match="unique"):
        SubspacePlanner({"tasks": [{"name": "a", "object": "eraser", "target": "x"}] * 2})
    with pytest.raises(ValidationError):
        SubspacePlanner({"max_joint_speed": 0})


def test_tasks_are_checked_against_the_scene_and_the_data(hand_space):
    data, emb = hand_space
    with DlrHitHand({"scene": {"objects": [{"name": "eraser"}]}}) as robot:
        bad_obj = [{"name": "t", "object": "water_bottle", "target": "power/hold"}]
        with pytest.raises(ValueError, match=r"no object 'water_bottle' \(has: eraser\)"):
            SubspacePlanner({"tasks": bad_obj}, robot=robot, embedder=emb, data=data).open()
        bad_pose = [{"name": "t", "object": "eraser", "target": "pinch/closed"}]
        with pytest.raises(ValueError, match=r"no training frames are named 'pinch/closed'"):
            SubspacePlanner({"tasks": bad_pose}, robot=robot, embedder=emb, data=data).open()


def test_pose_name_selectors(hand_space):
    data, _ = hand_space
    assert named_frames(data, "frame:3").tolist() == [3]
    with pytest.raises(ValueError, match="valid frames"):
        named_frames(data, "frame:100000")
    X = data.poses[data.mask].reshape(-1, 4, 3)

    def spread(idx):
        pts = X[idx]
        return np.linalg.norm(pts - pts.mean(axis=1, keepdims=True), axis=2).mean()

    closed, opened = named_frames(data, "most-closed"), named_frames(data, "most-open")
    assert len(closed) == len(opened) == round(0.05 * len(X))
    assert spread(closed) < spread(np.arange(len(X))) < spread(opened)


def test_enclosure_of_a_fist_and_of_an_open_hand():
    with DlrHitHand({}) as hand:
        q = np.zeros(13)
        q[0] = math.pi / 2
        for f in range(4):
            q[2 + 3 * f], q[3 + 3 * f] = math.radians(60), math.radians(50)
        centre, free = enclosure_point(hand, q)
        assert centre[2] < -0.0187 and 0.0 < centre[0] < 0.25  # in front of the palm, in the hand
        assert -0.0115 < free < 0.06  # at least the phalanx radius from every phalanx axis
        with pytest.raises(ValueError, match="encloses nothing"):
            enclosure_point(hand, np.zeros(13))


# --------------------------------------------------------------------------- end to end


def test_power_grasp_of_the_bottle_end_to_end_with_the_recording(tmp_path):
    """The simulated user, isomap on the synthetic data and the DLR/HIT hand lift the bottle;
    the run's recording holds the embedding by label, the cursor, phases and the outcome."""
    from sparsectl import config
    from sparsectl.pipeline import execute
    from sparsectl.testing import recorded_rows

    run = config.validate(
        {
            "name": "power",
            "seed": 0,
            "loop": {"rate_hz": 60, "duration_s": 20},
            "dataset": {"type": "synthetic-hand"},
            "embedder": {"type": "isomap", "to_pose_method": "barycentric"},
            "robot": {
                "type": "dlr-hit-hand",
                "record_every": 12,
                "scene": {"objects": [{"name": "water_bottle", "position": [0.3, -0.15]}]},
            },
            "input": {"type": "simulated-user"},
            "grasp": {"type": "subspace", "tasks": [SubspacePlanner.Config().tasks[0]]},
        }
    )
    res = execute(run, tmp_path, use_cache=False)
    assert res.status == "ok", res.metrics.get("error")
    (task,) = res.metrics["grasp"]["tasks"]
    assert task["task"] == "power-bottle" and task["success"], task
    assert res.metrics["ended_by"] == "grasp done"
    assert "power-bottle" in res.metrics["summary"]["grasp"]
    entities = recorded_rows(tmp_path / "recording.rrd")
    for want in (
        "/input/cursor",
        "/grasp/phase",
        "/grasp/outcome",
        "/embedding/points",
        "/embedding/label_names",
        "/embedding/trajectory",
        "/embedding/targets",
        "/embedding/cursor",
        "/robot/links/palm",
    ):
        assert want in entities, (want, sorted(entities)[:40])


def test_pinch_open_approach_straddles_the_pinch_point(hand_space):
    """The eraser task's approach hand: target pose with thumb and index open_gap apart."""
    data, emb = hand_space
    with DlrHitHand(
        {
            "scene": {
                "objects": [{"name": "eraser"}, {"name": "water_bottle", "position": [0.3, -0.2]}]
            }
        }
    ) as hand:
        eraser = SubspacePlanner.Config().tasks[1].model_dump()
        eraser["approach"] = {"hand": "pinch-open"}
        planner = SubspacePlanner({"tasks": [eraser]}, robot=hand, embedder=emb, data=data).open()
        task = planner.config.tasks[0]
        q = planner.fingers.open_hand(task)
        tips = hand.ik.forward(q)
        gap = tips[1] - tips[0]
        assert np.linalg.norm(gap) == pytest.approx(task.approach.open_gap, abs=3e-3)
        assert abs(gap[0]) > 0.9 * np.linalg.norm(gap)  # along the hand's x axis
        pinch = planner.wrist.grasp_point(task)
        np.testing.assert_allclose(0.5 * (tips[0] + tips[1]), pinch, atol=0.01)
        planner.close()


def _hand_planner(hand, emb, data, **cfg):
    return SubspacePlanner(cfg, robot=hand, embedder=emb, data=data).open()


def test_a_pinch_task_keeps_thumb_and_index_on_the_pinch_line(hand_space):
    """With the eraser task (pinch: true) every pose puts the thumb and index tips on the hand's
    x axis through the pinch point, as far apart as the person's aperture says."""
    data, emb = hand_space
    with DlrHitHand({"scene": {"objects": [{"name": "eraser", "stand": "side"}]}}) as hand:
        eraser = SubspacePlanner.Config().tasks[1]
        assert eraser.pinch
        planner = _hand_planner(hand, emb, data, tasks=[eraser.model_dump()])
        rt = planner.fingers.retarget
        X = np.asarray(emb.X_fit_)
        reach = set(named_frames(data, "precision-index").tolist())
        for k in np.linspace(0, len(X) - 1, 25).astype(int).tolist() + sorted(reach)[::4]:
            t = rt.targets(X[k], pinch_weight=1.0)
            np.testing.assert_allclose(t[0, 1:], t[1, 1:], atol=1e-12)  # same y and z
            g = np.linalg.norm(X[k].reshape(4, 3)[1] - X[k].reshape(4, 3)[0])
            want = rt.factor * max(g - rt.contact_gap, 0.0)
            assert t[1, 0] - t[0, 0] == pytest.approx(want, abs=1e-12)
            if k not in reach:  # a wide aperture can be beyond the thumb's reach
                continue
            # the planner's joint targets reach them (up to the opposition grid and the eased
            # abduction of the curled index)
            tips = hand.ik.forward(planner.joint_targets_for(emb.embedding_[k]))
            assert np.linalg.norm(tips[1] - t[1]) < 2.5e-3
            assert np.linalg.norm(tips[0] - t[0]) < 4e-3
        planner.close()


def test_joint_interpolation_blends_the_retargeted_training_poses(hand_space):
    """interpolate: joints -- at a training point the joint targets are that pose's
    retargeting; inside a triangle they are the barycentric blend of its corners' targets
    (so they stay within the joint limits); interpolate: poses retargets the blended pose."""
    from scipy.spatial import Delaunay

    data, emb = hand_space
    with DlrHitHand({}) as hand:
        joints = _hand_planner(hand, emb, data, tasks=[])
        poses = _hand_planner(hand, emb, data, tasks=[], interpolate="poses")
        X, E = np.asarray(emb.X_fit_), np.asarray(emb.embedding_)
        tri = Delaunay(E)
        for s in range(0, len(tri.simplices), max(1, len(tri.simplices) // 20)):
            v = tri.simplices[s]
            w = np.array([0.2, 0.3, 0.5])
            z = w @ E[v]
            corners = np.array([joints.fingers.retarget(X[i]) for i in v])
            np.testing.assert_allclose(joints.joint_targets_for(z), w @ corners, atol=1e-9)
            np.testing.assert_allclose(
                poses.joint_targets_for(z), poses.fingers.retarget(w @ X[v]), atol=1e-12
            )
            np.testing.assert_allclose(joints.joint_targets_for(E[v[0]]), corners[0], atol=1e-9)
        joints.close()
        poses.close()


def test_a_reset_event_starts_the_current_task_over(hand_space):
    """The person's reset (the mouse's r key): the running task starts again from transit with
    the robot and scene reset; a plain cursor event changes nothing of the task."""
    data, emb = hand_space
    with DlrHitHand({"scene": {"objects": [{"name": "eraser", "stand": "side"}]}}) as hand:
        planner = _hand_planner(hand, emb, data, tasks=[SubspacePlanner.Config().tasks[1]])
        z = np.asarray(emb.embedding_[0], float)
        dt = 1 / 60
        for i in range(72):  # 1.2 s: past the 0.8 s transit
            cmd = planner.step(Tick(i, i * dt, dt, [CursorEvent(i * dt, z)], hand.state()))
            hand.apply(cmd)
            hand.step(dt)
        runner = planner.runner
        assert runner.phase == "approach"
        t = 72 * dt
        planner.step(Tick(72, t, dt, [CursorEvent(t, z, reset=True)], hand.state()))
        assert runner.phase == "transit" and runner.task.name == "precision-eraser"
        assert runner.t0 == pytest.approx(t) and runner.results == []
        assert hand.time == 0.0  # the robot was reset
        assert planner.metrics()["restarts"] == 1
        planner.close()


def test_the_wrist_waits_grip_s_before_it_lifts(hand_space):
    """The power task's grip reflex closes for grip_s with the wrist still at the grasp pose;
    then the lift rises lift_height in lift_s, and the hold phase starts after both."""
    data, emb = hand_space
    with DlrHitHand(
        {"scene": {"objects": [{"name": "water_bottle", "position": [0.3, -0.15]}]}}
    ) as hand:
        power = SubspacePlanner.Config().tasks[0]
        assert power.success.grip_s == pytest.approx(0.3)
        planner = _hand_planner(hand, emb, data, tasks=[power.model_dump()])
        wrist, task = planner.wrist, planner.runner.task
        grasp_z = wrist.path.grasp[2]
        for el in (0.0, 0.15, 0.3):
            assert wrist.pose(task, "lift", el).position[2] == pytest.approx(grasp_z, abs=1e-12)
        mid = wrist.pose(task, "lift", 0.3 + power.success.lift_s / 2).position[2]
        assert grasp_z < mid < grasp_z + power.success.lift_height
        top = wrist.pose(task, "lift", 0.3 + power.success.lift_s).position[2]
        assert top == pytest.approx(grasp_z + power.success.lift_height, abs=1e-12)
        hold = wrist.pose(task, "hold", 0.0).position[2]
        assert hold == pytest.approx(grasp_z + power.success.lift_height, abs=1e-12)
        planner.close()


# --------------------------------------------------------------------------- collaborators


def test_tasks_declare_contacts_a_scene_and_proximity_and_fingers_only_nothing():
    from sparsectl.capabilities import missing_members

    with_tasks = SubspacePlanner.robot_capabilities(SubspacePlanner.Config())
    assert with_tasks == ("contacts", "scene", "proximity")
    off = SubspacePlanner.robot_capabilities(SubspacePlanner.Config(clearance="off"))
    assert off == ("contacts", "scene")
    assert SubspacePlanner.robot_capabilities(SubspacePlanner.Config(tasks=[])) == ()
    assert all(missing_members(DlrHitHand, need) == [] for need in with_tasks)
    assert missing_members(PointRobot, "contacts")  # so it drives the fingers only


class _TaskRobotDouble:
    """Contacts as the test sets them, a scene holding a cup, a count of resets."""

    def __init__(self):
        self.touching: list[dict] = []
        self.resets = 0
        self.scene = type("Scene", (), {"specs": {"table": None, "cup": None}})()

    def contacts(self):
        return self.touching

    def contact_forces(self, other=None):
        raise NotImplementedError

    def reset(self, seed=None):
        self.resets += 1

    def metrics(self):
        """What a robot's contact meter reports: the peak of each link since the reset."""
        peaks = {c["link"]: c["force"] for c in self.touching}
        return {"link_contact_peaks_n": peaks, "substeps_above_limit": 0, "time_above_limit_ms": 0}


def test_the_task_runner_settles_through_flicker_then_lifts_and_holds():
    """Without a grasp monitor a task counts as held after hold_s; a tick without the grasp
    condition takes one tick back from the settle time instead of starting it over."""
    from sparsectl.plugins.grasp.subspace.phases import TaskRunner
    from sparsectl.plugins.grasp.subspace.tasks import SuccessCondition, Task, WristPlacement
    from sparsectl.recording import NullRecorder

    dt = 1 / 16  # exact in binary: phases change on known ticks
    task = Task(
        name="cup",
        object="cup",
        target="x",
        wrist=WristPlacement(transit_s=2 * dt, approach_s=2 * dt),
        success=SuccessCondition(
            fingers=["thumb", "index"], min_fingers=2, min_force_n=1.0, settle_s=3 * dt
        ),
    )
    task.success.lift_s, task.success.hold_s = 2 * dt, 3 * dt
    robot = _TaskRobotDouble()
    started = []
    runner = TaskRunner(
        [task, task.model_copy(update={"name": "cup-2"})],
        robot,
        None,
        NullRecorder(),
        None,
        reset_between_tasks=True,
        on_start=lambda t, reset: started.append((t.name, reset)),
    )
    runner.start(0, 0.0)
    grip = [{"other": "cup", "link": f"{f}_distal", "force": 0.6} for f in ("thumb", "index")]
    phases = []
    for i in range(1, 16):
        if runner.phase == "grasp":  # touch, touch, let go, then touch for good
            robot.touching = [] if len(phases) - phases.index("grasp") == 3 else grip
        runner.advance(Tick(i, i * dt, dt))
        phases.append(runner.phase)
        if runner.k == 1:
            break
    # the grasp phase from tick 4; touching on ticks 5, 6, 8 and 9, not 7: settled on the 9th
    # (starting over at 7 would have taken until the 10th)
    assert phases[:11] == ["transit"] + ["approach"] * 2 + ["grasp"] * 5 + ["lift"] * 2 + ["hold"]
    (result,) = runner.results
    assert result["outcome"] == "held" and result["success"]
    assert result["time_to_grasp_s"] == pytest.approx(9 * dt)
    assert result["duration_s"] == pytest.approx(14 * dt)  # 3 * dt after the hold began
    assert result["max_grip_force_n"] == pytest.approx(1.2)
    # the robot's per-link peaks of the task, read before the next task resets the robot
    assert result["link_contact_peaks_n"] == {"thumb_distal": 0.6, "index_distal": 0.6}
    assert result["substeps_above_limit"] == 0
    assert started == [("cup", False), ("cup-2", True)] and robot.resets == 1


@pytest.mark.parametrize("clearance", ["robot", "off"])
def test_the_wrist_stops_off_an_object_it_would_press_into(hand_space, clearance):
    """A power task placed 3 cm too deep (its grasp pose puts the palm into the bottle): with
    the hand's clearance the wrist comes down no faster than the limit curve and stops at the
    stand-off, so nothing is pressed; without it the 800 N wrist drives the palm in."""
    data, emb = hand_space
    scene = {"objects": [{"name": "water_bottle", "position": [0.3, -0.15]}]}
    with DlrHitHand({"scene": scene}) as hand:
        power = SubspacePlanner.Config().tasks[0].model_copy(deep=True)
        power.wrist.offset = (0.0, 0.0, 0.03)
        planner = _hand_planner(hand, emb, data, tasks=[power.model_dump()], clearance=clearance)
        dt = 1 / 60
        ticks = int((power.wrist.transit_s + power.wrist.approach_s) / dt)
        for i in range(ticks):
            cmd = planner.step(Tick(i, i * dt, dt, [], hand.state()))
            assert planner.runner.phase in ("transit", "approach")
            hand.apply(cmd)
            hand.step(dt)
        peak = hand.metrics()["max_contact_force_n"]
        gap = min(c["distance"] for c in hand.clearance() if c["other"] == "water_bottle")
        if clearance == "robot":
            curve = hand.approach
            assert peak == 0.0 and gap >= curve.standoff - 5e-4, (peak, gap)
            assert planner.metrics()["clearance_clamped_steps"] > 0
        else:
            assert peak > 10.0 and gap < 0.0, (peak, gap)
        planner.close()
