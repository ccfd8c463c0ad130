"""The perception plugins on small PyBullet scenes, scored against the simulator's truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sparsectl.plugins.perception.color_segment import (
    ColorSegment,
    ab_distance,
    diagonal_centroid,
    find_blob,
    srgb_to_lab,
)
from sparsectl.plugins.perception.object_pose import ObjectPose
from sparsectl.plugins.perception.rgbd import RGBD
from sparsectl.plugins.perception.stereo import (
    Stereo,
    compute_disparity,
    disparity_to_depth,
    q_from_opencv,
    q_matrix,
)

SCENE = {
    "objects": [
        {"name": "carton", "position": [0.1, 0.12], "yaw": 0.4},
        {"name": "drink_can", "position": [0.15, -0.12]},
        {"name": "red_target", "position": [0.0, 0.0], "yaw": -0.3},
    ]
}
NOISY = {"depth_noise": 0.002, "flying_pixels": 0.01}
EMPTY = {"objects": []}


# --------------------------------------------------------------------------- colour


def test_lab_known_values_and_opencv() -> None:
    np.testing.assert_allclose(
        srgb_to_lab(np.array([255, 0, 0], np.uint8)), [53.24, 80.09, 67.20], atol=0.02
    )
    np.testing.assert_allclose(srgb_to_lab(np.array([1.0, 1.0, 1.0])), [100, 0, 0], atol=0.01)
    import cv2

    rgb = np.random.default_rng(1).integers(0, 256, (20, 20, 3), dtype=np.uint8)
    ref = cv2.cvtColor(rgb.astype(np.float32) / 255, cv2.COLOR_RGB2Lab)
    # OpenCV linearises sRGB with a tabulated spline: it differs by up to ~0.3 units
    np.testing.assert_allclose(srgb_to_lab(rgb), ref, atol=0.5)
    assert ab_distance(srgb_to_lab(np.array([1.0, 0, 0])), srgb_to_lab(np.array([0.5, 0, 0]))) > 20


def test_diagonals_cross_at_the_centre_of_a_parallelogram() -> None:
    quad = np.array([[0, 0], [4, 1], [6, 5], [2, 4]], float)
    np.testing.assert_allclose(diagonal_centroid(quad), [3, 2.5])


def test_find_blob_on_a_synthetic_rotated_square() -> None:
    import cv2

    img = np.full((120, 160, 3), (90, 140, 60), np.uint8)
    box = cv2.boxPoints(((70.0, 50.0), (30.0, 30.0), 25.0)).astype(np.int32)
    cv2.fillPoly(img, [box], (200, 20, 20))
    blob = find_blob(img)
    assert blob is not None
    np.testing.assert_allclose(blob.centroid, [70, 50], atol=1.0)
    # each detected corner is near one of the drawn ones
    d = np.linalg.norm(blob.corners[:, None] - box[None].astype(float), axis=2).min(axis=1)
    assert d.max() < 2.5
    assert find_blob(np.full((50, 50, 3), 128, np.uint8)) is None  # all background


def _distance_to_box(p: np.ndarray, pos: np.ndarray, quat: np.ndarray, half: float) -> float:
    from sparsectl.geometry import quat_to_matrix

    local = quat_to_matrix(quat).T @ (p - pos)
    outside = np.maximum(np.abs(local) - half, 0)
    inside = min(half - np.abs(local))
    return float(np.linalg.norm(outside)) if outside.any() else -float(inside)


def test_color_segment_puts_the_point_on_the_red_cube() -> None:
    with ColorSegment({"scene": SCENE, "camera": NOISY}) as p:
        est = p.estimate(0.0)
        assert len(est) == 1
        pos, quat = p.truth("red_target")
        # the centroid's 3D point lies on the cube's visible surface (2 cm half size)
        assert abs(_distance_to_box(est[0].pose.position, pos, quat, 0.02)) < 0.004
        assert p.metrics()["score_mean"]["position_error_m"] < 0.035


def test_color_segment_reports_an_object_out_of_view() -> None:
    cam = {"position": (0.75, 0.0, 1.35), "target": (0.3, 0.9, 0.72)}  # looks away
    with ColorSegment({"scene": SCENE, "camera": cam}) as p:
        assert p.estimate(0.0) == []
        m = p.metrics()
        assert m["empty_frames"] == 1 and "no pixels of the target colour" in m["last_empty_reason"]


# --------------------------------------------------------------------------- rgbd


def test_rgbd_finds_every_object_with_noise() -> None:
    with RGBD({"scene": SCENE, "camera": NOISY}) as p:
        est = p.estimate(0.0)
        assert [e.name for e in est] == ["object0", "object1", "object2"]
        found = {p.match_label(e.pose.position): e.pose.position for e in est}
        assert set(found) == {"carton", "drink_can", "red_target"}
        for label, position in found.items():
            assert np.linalg.norm(position - p.truth(label)[0]) < 0.01, label
        # highest first: the can (11.5 cm) before the box (9 cm) before the cube (4 cm)
        assert [p.match_label(e.pose.position) for e in est] == [
            "drink_can",
            "carton",
            "red_target",
        ]


def test_rgbd_empty_table_reports_nothing_above_it() -> None:
    with RGBD({"scene": EMPTY}) as p:
        assert p.estimate(0.0) == []
        assert p.metrics()["last_empty_reason"] == "nothing above the table"


# --------------------------------------------------------------------------- stereo


def test_q_matrix_agrees_with_opencv_and_triangulation() -> None:
    from sparsectl.plugins.perception.camera import Intrinsics

    k = Intrinsics.from_fov(58.0, 320, 240)
    q = q_matrix(k, 0.12)
    np.testing.assert_allclose(q, q_from_opencv(k, 0.12), atol=1e-9)
    xyzw = q @ np.array([200.0, 100.0, 30.0, 1.0])
    assert xyzw[2] / xyzw[3] == pytest.approx(0.12 * k.fx / 30.0)
    np.testing.assert_allclose(
        disparity_to_depth(np.array([30.0, 0.0, -1.0]), k.fx, 0.12)[0], 0.12 * k.fx / 30
    )
    assert np.isinf(disparity_to_depth(np.array([0.0]), k.fx, 0.12)[0])


@pytest.mark.parametrize("method", ["bm", "sgbm"])
def test_block_matching_recovers_a_known_shift(method: str) -> None:
    import cv2

    rng = np.random.default_rng(0)
    tex = cv2.resize(
        rng.integers(0, 256, (60, 80), dtype=np.uint8), (320, 240), interpolation=cv2.INTER_NEAREST
    )
    shift = 17
    right = np.roll(tex, -shift, axis=1)  # x_r = x_l - d
    disp = compute_disparity(tex, right, method)
    inner = disp[20:-20, 100:-20]
    assert np.median(inner) == pytest.approx(shift, abs=0.25)
    assert (np.abs(inner - shift) < 1).mean() > 0.9


def test_stereo_depth_matches_the_depth_buffer_and_finds_the_cube() -> None:
    with Stereo({"scene": SCENE}) as p:
        est = p.estimate(0.0)
        m = p.metrics()
        assert m["disparity"]["valid_fraction"] > 0.3
        assert m["disparity"]["median_abs_error_m"] < 0.01
        assert len(est) == 1
        pos, quat = p.truth("red_target")
        # the centroid's point is on the visible surface, up to the stereo depth error
        assert abs(_distance_to_box(est[0].pose.position, pos, quat, 0.02)) < 0.012


def test_stereo_rejects_an_even_block() -> None:
    with pytest.raises(ValueError, match="odd"):
        Stereo({"block": 16}).open()


# --------------------------------------------------------------------------- object pose


@pytest.mark.parametrize("model", ["carton", "drink_can"])
def test_object_pose_meets_table1_thresholds(model: str) -> None:
    with ObjectPose({"scene": SCENE, "camera": NOISY, "model": model, "target": model}) as p:
        est = p.estimate(0.0)
        assert len(est) == 1 and est[0].name == model
        t1 = p.metrics()["table1"]
        assert t1["within_5cm_5deg"] == 1.0 and t1["within_10pct_diameter"] == 1.0
        assert t1["reproj_px"] < 5.0 and t1["angle_deg"] < 5.0
        kp = p.keypoints_now()
        assert kp is not None and kp.shape == (9, 3)
        np.testing.assert_allclose(kp[8], est[0].pose.position)


def test_object_pose_absent_model_reports_it() -> None:
    with ObjectPose(
        {
            "scene": {"objects": [{"name": "drink_can", "position": [0.1, 0]}]},
            "model": "water_bottle",
        }
    ) as p:
        assert p.estimate(0.0) == []
        assert "no segment the size of water_bottle" in p.metrics()["last_empty_reason"]
    with pytest.raises(ValueError, match="not in the catalogue"):
        ObjectPose({"model": "unicorn"}).open()


def test_pose_math() -> None:
    from sparsectl.plugins.perception.object_pose import (
        angle_error,
        icp,
        kabsch,
        model_points,
        model_surface,
        pose_scores,
        symmetries,
    )
    from sparsectl.plugins.robots.bullet.scene import load_catalogue

    cat = load_catalogue()
    assert len(symmetries(cat["carton"])) == 8  # square base: 4 about z x 2 flips
    assert len(symmetries(cat["red_target"])) == 24  # a cube
    assert len(symmetries(cat["eraser"])) == 4
    rng = np.random.default_rng(2)
    a = rng.normal(size=(50, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    r, t = kabsch(a, a @ q.T + [1, 2, 3])
    np.testing.assert_allclose(r, q, atol=1e-9)
    np.testing.assert_allclose(t, [1, 2, 3], atol=1e-9)
    spec = cat["eraser"]
    half_turn = np.diag([-1.0, -1.0, 1.0])
    assert angle_error(spec, half_turn, np.eye(3))[0] == pytest.approx(0.0, abs=1e-9)
    small = np.array(
        [[math.cos(0.1), -math.sin(0.1), 0], [math.sin(0.1), math.cos(0.1), 0], [0, 0, 1]]
    )
    assert angle_error(spec, small, np.eye(3))[0] == pytest.approx(0.1)
    # ICP from a 6 deg, 1 cm perturbation back to the truth on a visible half of the model
    box = cat["carton"]
    pts = model_points(box)
    seen = pts[pts[:, 0] + pts[:, 2] > 0]
    c, s = math.cos(0.1), math.sin(0.1)
    tilt = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    _, normals = model_surface(box)
    r, t, rms = icp(seen, pts, tilt, np.array([0.01, 0.0, -0.005]), normals=normals)
    assert angle_error(box, r, np.eye(3))[0] < math.radians(0.1)
    assert np.linalg.norm(t) < 2e-4 and rms < 5e-4
    # point-to-point (no normals) gets there more slowly: closer than it started
    r2, t2, _ = icp(seen, pts, tilt, np.array([0.01, 0.0, -0.005]), iterations=200)
    assert angle_error(box, r2, np.eye(3))[0] < 0.05 and np.linalg.norm(t2) < 0.005
    perfect = pose_scores(
        box, (np.eye(3), np.zeros(3)), (np.eye(3), np.zeros(3)), lambda p: p[:, :2] * 500
    )
    assert perfect["reproj_px"] == 0 and perfect["within_5cm_5deg"] == 1 and perfect["add_s_m"] == 0


# --------------------------------------------------------------------------- on a robot's scene


def test_stereo_blob_disparity_and_settled_position() -> None:
    with Stereo(
        {"scene": SCENE, "locate": "blob-disparity", "texture": ["table"], "settle_frames": 1}
    ) as p:
        first = p.estimate(0.0)[0].pose.position
        pos, quat = p.truth("red_target")
        # the two centroids triangulate a point of the cube (inside it or on its surface)
        assert _distance_to_box(first, pos, quat, 0.02) < 0.004
        # the position is stored: moving the cube (an occluding hand, here a push) changes nothing
        p.sim.resetBasePositionAndOrientation(
            p.scene.bodies["red_target"], [0.1, 0.1, 0.74], [0, 0, 0, 1]
        )
        np.testing.assert_allclose(p.estimate(0.1)[0].pose.position, first)


def test_perception_on_a_robot_removes_its_pixels() -> None:
    from sparsectl.plugins.robots.aubo_i5 import AuboI5

    with AuboI5({"scene": SCENE}) as robot:
        cam = {"position": (0.6, 0.0, 1.4), "target": (-0.1, 0.0, 0.8)}
        with RGBD({"camera": cam}, robot=robot) as p:
            assert p.sim is robot.sim  # renders the robot's own world
            frame = p.render()
            own = frame.seg == robot.body
            assert own.sum() > 100  # the arm is in view
            assert np.isinf(frame.depth[own]).all() and (frame.rgb[own] == 128).all()
            found = {p.match_label(e.pose.position) for e in p.estimate(0.0)}
            assert {"carton", "drink_can", "red_target"} <= found
        with RGBD({"camera": cam, "self_filter": False}, robot=robot) as p:
            frame = p.render()
            assert np.isfinite(frame.depth[frame.seg == robot.body]).all()


def test_configs_of_the_issue_validate() -> None:
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    for name in ("leap_aubo_pick_place.yaml", "semg_stereo_bionic_arm.yaml"):
        out = subprocess.run(
            [sys.executable, "-m", "sparsectl", "validate", str(root / "configs" / name)],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=root,
        )
        assert out.returncode == 0, out.stdout + out.stderr


def test_a_camera_next_to_a_robot_without_a_pybullet_world_is_refused():
    """The cameras render the robot's world: a robot that has none is an error, not an empty
    scene of the plugin's own."""
    from sparsectl.errors import UserError
    from sparsectl.testing.doubles import PointRobot

    robot = PointRobot().open()
    with pytest.raises(UserError, match="robot 'point-robot' has no PyBullet world"):
        RGBD(robot=robot).open()
    robot.close()
