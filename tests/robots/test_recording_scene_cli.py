"""Rerun recording of a robot, seeded random scenes, the catalogue, `sparsectl robot urdf`."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest

from sparsectl.plugins.robots.bullet.scene import load_catalogue
from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand


def test_robot_is_recorded_with_links_joints_objects_and_contacts(tmp_path) -> None:
    from sparsectl.recording import RunRecorder
    from sparsectl.testing import recorded_rows

    path = tmp_path / "robot.rrd"
    rec = RunRecorder(path, slots=["robot"])
    cfg = {"scene": {"objects": [{"name": "water_bottle", "position": (0.3, 0.0)}]}}
    hand = DlrHitHand(cfg, recorder=rec.scoped("/robot"))
    with hand:
        for k in range(5):
            rec.set_time(k, k * 0.05)
            hand.set_joint_targets(np.full(13, 0.5))
            hand.step(0.05)
    rec.close()
    entities = set(recorded_rows(path))
    # the hand's frame, its collision geometry batched by kind (capsule phalanges, box palm)
    assert {"/robot/links/palm", "/robot/geometry/capsules", "/robot/geometry/boxes"} <= entities
    assert {"/robot/joints/q", "/robot/joints/target"} <= entities
    assert "/scene/water_bottle" in entities and "/scene/table/shape" in entities
    assert "/robot/contacts" in entities


def test_catalogue_has_the_seed_objects_with_their_sizes() -> None:
    cat = load_catalogue()
    bottle, eraser = cat["water_bottle"], cat["eraser"]
    assert (bottle.radius * 2, bottle.height, bottle.mass) == (0.065, 0.2, 0.5)
    assert (eraser.size, eraser.mass) == ((0.04, 0.02, 0.01), 0.02)
    assert {"carton", "drink_can", "wooden_block", "soft_ball"} <= set(cat)
    assert cat["red_target"].rgba[:3] == (1.0, 0.0, 0.0)
    assert cat["obstacle"].mass == 0.0


def test_bad_catalogue_and_unknown_objects_are_clear_errors(tmp_path) -> None:
    bad = tmp_path / "cat.yaml"
    bad.write_text("cup: {shape: cylinder, radius: 0.03, mass: 0.2}\n")
    with pytest.raises(ValueError, match="cylinder needs height"):
        load_catalogue(bad)
    hand = DlrHitHand({"scene": {"objects": [{"name": "teapot"}]}})
    with pytest.raises(ValueError, match="'teapot' is not in the catalogue"):
        hand.open()
    hand.close()


def test_random_scene_is_deterministic_for_a_seed_and_objects_do_not_overlap() -> None:
    cfg = {
        "scene": {
            "random_objects": ["carton", "drink_can", "red_target"],
            "random_obstacles": 3,
        }
    }

    def layout(seed: int) -> dict[str, np.ndarray]:
        with DlrHitHand(cfg) as hand:
            hand.reset(seed)
            return {
                k: hand.scene.pose(k)[0] for k in hand.scene.bodies if k not in ("floor", "table")
            }

    a, b, c = layout(7), layout(7), layout(8)
    assert a.keys() == b.keys() and len(a) == 6
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert any(np.linalg.norm(a[k] - c[k]) > 1e-3 for k in a)
    xy = np.array([p[:2] for p in a.values()])
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))
    assert d.min() > 0.04  # footprints (>= 20 mm radius each) apart


def test_urdf_command_writes_a_loadable_file(tmp_path, capsys) -> None:
    from sparsectl.cli import main

    out = tmp_path / "arm.urdf"
    assert main(["robot", "urdf", "bionic-arm", "--out", str(out)]) == 0
    text = out.read_text()
    assert "index_upper_joint = 1 * index_flex" in text  # the linkage coupling is documented
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(out), useFixedBase=True, physicsClientId=cid)
        assert pybullet.getNumJoints(body, physicsClientId=cid) > 11
    finally:
        pybullet.disconnect(cid)
    assert main(["robot", "urdf", "no-such-robot"]) == 2
    assert "not one of" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("name", "actuated", "coupled"),
    [("dlr-hit-hand", 13, 4), ("aubo-i5", 7, 1), ("bionic-arm", 11, 5), ("marker-hand", 21, 0)],
)
def test_every_generated_urdf_loads_with_its_joints(name: str, actuated: int, coupled: int) -> None:
    from sparsectl.plugins.robots.cli import urdf_text
    from sparsectl.registry import registry

    robot = registry.get("sparsectl.robots", name)()
    assert len(robot.joint_names) == actuated
    assert len(robot.model.couplings) == coupled
    text = urdf_text(name)
    assert "<mesh" not in text
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        import tempfile
        from pathlib import Path

        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "r.urdf"
            path.write_text(text)
            body = pybullet.loadURDF(str(path), physicsClientId=cid)
        movable = [
            j
            for j in range(pybullet.getNumJoints(body, physicsClientId=cid))
            if pybullet.getJointInfo(body, j, physicsClientId=cid)[2] != pybullet.JOINT_FIXED
        ]
        assert len(movable) == actuated + coupled
        lim = robot.joint_limits
        by_name = {
            pybullet.getJointInfo(body, j, physicsClientId=cid)[1].decode(): pybullet.getJointInfo(
                body, j, physicsClientId=cid
            )[8:10]
            for j in movable
        }
        for joint, (lo, hi) in zip(robot.joint_names, lim, strict=True):
            np.testing.assert_allclose(by_name[joint], (lo, hi), atol=1e-5)
    finally:
        pybullet.disconnect(cid)


def test_gui_without_a_display_is_a_clear_user_error(monkeypatch) -> None:
    from sparsectl.errors import UserError

    monkeypatch.delenv("DISPLAY", raising=False)
    hand = DlrHitHand({"gui": True})
    with pytest.raises(UserError, match="needs an X display"):
        hand.open()
    hand.close()


def test_the_old_object_names_load_with_a_deprecation_warning() -> None:
    hand = DlrHitHand({"scene": {"objects": [{"name": "seed004_box", "position": [0.3, 0.0]}]}})
    with pytest.warns(DeprecationWarning, match="'seed004_box' is now called 'carton'"), hand:
        # the label stays the name the config gave; the object is the carton
        assert hand.scene.specs["seed004_box"].size == load_catalogue()["carton"].size


def test_joints_command_lists_what_a_planner_can_use(capsys) -> None:
    import json

    from sparsectl.cli import main
    from sparsectl.plugins.robots.dlr_hit_hand import DlrHitHand

    assert main(["robot", "joints", "dlr-hit-hand", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    hand = DlrHitHand()
    assert [j["name"] for j in info["joints"]] == list(hand.joint_names)
    assert info["joints"][0] == {
        "name": "thumb_opp",
        "lower": 0.0,
        "upper": hand.joint_limits[0, 1],
    }
    assert info["postures"] == hand.postures and set(info["postures"]) == {
        "open",
        "power",
        "precision",
    }
    assert {"kinematics", "contacts", "scene"} <= set(info["capabilities"])
    assert "tool-pose" not in info["capabilities"]  # the hand has no TCP; the aubo-i5 has
    assert main(["robot", "joints", "aubo-i5"]) == 0
    assert "capabilities: kinematics, contacts, scene, tool-pose" in capsys.readouterr().out
    assert main(["robot", "joints", "no-such-robot"]) == 2
