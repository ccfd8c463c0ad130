"""The robot's per-step and per-tick fast paths give what the plain PyBullet queries give.

``state()`` counts contacts from PyBullet's tuples and reads joints in one query, the grasp
monitor reads poses without the wrappers, and the recording computes every shape's world pose
vectorised from quaternions: each is checked against the straightforward computation
(``contacts()``, ``joint_positions()``, ``link_pose()`` with rotation matrices) on a hand that
is really squeezing the bottle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sparsectl.geometry import matrix_to_quat, quat_from_rpy, quat_to_matrix
from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand

DEG = math.pi / 180


@pytest.fixture
def squeezing(tmp_path):
    """A hand closed around the bottle (the power grasp of test_hand_grasps), recorded."""
    from sparsectl.recording import RunRecorder

    rec = RunRecorder(tmp_path / "hand.rrd", slots=["robot"])
    q_open = np.zeros(13)
    q_open[0] = 90 * DEG
    cfg = {
        "wrist_position": (0.3 - 0.115, -0.053, 0.80),
        "wrist_rpy": (math.pi / 2, 0.0, 0.0),
        "initial_joints": {"thumb_opp": 90 * DEG},
        "scene": {"objects": [{"name": "water_bottle", "position": (0.3, 0.0)}]},
        "monitor": "water_bottle",
        "record_every": 1,
    }
    hand = DlrHitHand(cfg, recorder=rec.scoped("/robot"))
    with hand:
        q = q_open.copy()
        for f in range(4):
            q[2 + 3 * f], q[3 + 3 * f] = 85 * DEG, 65 * DEG
        hand.set_joint_targets(q_open)
        hand.step(0.2)
        for k in range(20):
            rec.set_time(k, hand.time)
            hand.set_joint_targets(q_open + (k + 1) / 20 * (q - q_open))
            hand.step(1 / 30)
        for k in range(20, 35):  # the last millimetres at the grip's touch speed, then held
            rec.set_time(k, hand.time)
            hand.step(1 / 30)
        rec.set_time(35, hand.time)
        yield hand, rec
    rec.close()


def test_state_counts_the_contacts_and_reads_the_joints_as_the_plain_queries(squeezing):
    hand, _ = squeezing
    state = hand.state()
    expected = {f: 0 for f in hand.finger_groups}
    for c in hand.contacts():
        finger = hand.finger_of(c["link"])
        if finger is not None:
            expected[finger] += 1
    assert sum(expected.values()) >= 3  # really squeezing: the check is not on an empty hand
    assert state.contacts == expected
    np.testing.assert_array_equal(state.q, hand.joint_positions())
    np.testing.assert_array_equal(state.qd, hand.joint_velocities())
    assert state.t == hand.time


def test_grasp_monitor_is_fed_the_poses_scene_and_link_pose_report(squeezing, monkeypatch):
    hand, _ = squeezing
    fed = []
    monkeypatch.setattr(hand.grasp, "update", lambda dt, obj, pos, rot: fed.append((obj, pos, rot)))
    hand._monitor.update(hand.config.time_step)
    (obj, pos, rot) = fed[0]
    np.testing.assert_array_equal(obj, hand.scene.pose("water_bottle")[0])
    want_pos, want_rot = hand.link_pose("palm")
    np.testing.assert_array_equal(pos, want_pos)
    np.testing.assert_array_equal(rot, want_rot)


def test_recorded_shapes_sit_where_pybullet_has_the_links(squeezing):
    """The last recorded row of every primitive batch against link_pose() and the URDF's
    shape offsets composed with rotation matrices (the definition, not the fast path)."""
    hand, rec = squeezing
    hand.drawing.log_dynamic(hand.targets)
    rec.close()  # the file is complete; the hand is still where it was logged
    rows = _last_rows(rec.path)
    for kind, items in hand.drawing.geometry.items():
        plural = {"box": "boxes", "capsule": "capsules", "cylinder": "cylinders"}.get(
            kind, "spheres"
        )
        got = rows[f"/robot/geometry/{plural}"]
        key = "translations" if kind == "capsule" else "centers"
        arch = {"capsule": "Capsules3D", "box": "Boxes3D"}.get(kind, "Ellipsoids3D")
        centers = np.array(got[f"{arch}:{key}"])
        quats = np.array(got[f"{arch}:quaternions"])
        assert len(centers) == len(items)
        for k, (link, shape) in enumerate(items):
            pos, rot = hand.link_pose(link)
            r = rot @ quat_to_matrix(quat_from_rpy(shape.rpy))
            c = rot @ np.asarray(shape.xyz) + pos
            if kind == "capsule":
                c = c - r[:, 2] * shape.size[1] / 2
            np.testing.assert_allclose(centers[k], c, atol=2e-6)  # float32 in the file
            q = matrix_to_quat(r)
            assert min(np.abs(quats[k] - q).max(), np.abs(quats[k] + q).max()) < 2e-6
    arrows = rows["/robot/contacts"]
    contacts = hand.contacts()
    assert len(arrows["Arrows3D:origins"]) == len(contacts) >= 3
    np.testing.assert_allclose(
        arrows["Arrows3D:vectors"],
        [c["normal"] * min(c["force"], 50.0) * 0.005 for c in contacts],
        rtol=1e-5,
        atol=1e-7,
    )
    np.testing.assert_allclose(rows["/robot/joints/q"]["Scalars:scalars"], hand.joint_positions())


def _last_rows(path):
    """Entity -> components of its row at the highest tick (the one just logged)."""
    from rerun.chunk import RrdReader

    best: dict[str, tuple[int, dict]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        batch = chunk.to_record_batch()
        if "tick" not in batch.schema.names:
            continue
        ticks = batch.column("tick").to_pylist()
        for k, tick in enumerate(ticks):
            ent = str(chunk.entity_path)
            if ent not in best or tick >= best[ent][0]:
                comps = {
                    n: batch.column(n)[k].as_py()
                    for n in batch.schema.names
                    if ":" in n and batch.column(n)[k].is_valid
                }
                best[ent] = (tick, comps)
    return {ent: comps for ent, (_, comps) in best.items()}


def test_contacts_name_links_and_scene_objects_as_pybullet_reports_them(squeezing):
    hand, _ = squeezing
    raw = [c for c in hand.sim.getContactPoints(bodyA=hand.body) if c[2] != hand.body]
    got = hand.contacts()
    assert len(got) == len(raw) >= 3
    for c, r in zip(got, raw, strict=True):
        assert c["other"] == hand.scene.label_of(r[2]) == "water_bottle"
        assert c["link"] == hand._link_names[r[3]]
        np.testing.assert_array_equal(c["normal"], -np.array(r[7]))
        assert c["force"] == r[9]
    assert set(hand.contact_forces("water_bottle")) == {c["link"] for c in got}
