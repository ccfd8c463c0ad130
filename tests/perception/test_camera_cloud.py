"""Cameras (projection, metric depth) and the point-cloud steps against analytic answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sparsectl.plugins.perception.camera import (
    Camera,
    CameraConfig,
    Intrinsics,
    depth_from_buffer,
    look_at,
)
from sparsectl.plugins.perception.cloud import (
    crop,
    fit_plane,
    grow_region,
    segment_objects,
    statistical_outliers,
    voxel_downsample,
)
from sparsectl.plugins.perception.rgbd import footprint_box, min_area_rect


def test_depth_buffer_inverts_the_perspective_projection() -> None:
    near, far = 0.05, 3.0
    z = np.array([0.05, 0.1, 0.7, 1.3, 2.99])
    # OpenGL: z_ndc = (f + n)/(f - n) - 2 f n / ((f - n) z), buffer = (z_ndc + 1) / 2
    ndc = (far + near) / (far - near) - 2 * far * near / ((far - near) * z)
    np.testing.assert_allclose(depth_from_buffer((ndc + 1) / 2, near, far), z, rtol=1e-9)
    assert np.isinf(depth_from_buffer(np.array([1.0]), near, far)[0])


def test_intrinsics_from_fov() -> None:
    k = Intrinsics.from_fov(90.0, 320, 240)
    assert k.fy == pytest.approx(120.0) and k.fx == k.fy
    assert (k.cx, k.cy) == (159.5, 119.5)


def test_look_at_is_a_right_handed_opencv_frame() -> None:
    rot, eye = look_at(np.array([1.0, 0, 1]), np.zeros(3), np.array([0, 0, 1.0]))
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(rot[:, 2], np.array([-1, 0, -1]) / math.sqrt(2))  # z forward
    assert rot[2, 1] < 0  # image y (down) points down in the world


def test_bad_camera_configs_are_rejected() -> None:
    with pytest.raises(ValueError, match="far"):
        CameraConfig(near=1.0, far=0.5)
    with pytest.raises(ValueError, match="up must not be parallel"):
        CameraConfig(position=(0, 0, 2), target=(0, 0, 0), up=(0, 0, 1))


def test_project_and_deproject_round_trip() -> None:
    cam = Camera(CameraConfig(width=64, height=48))
    rot, eye = cam.pose()
    pts = np.array([[0.1, 0.05, 0.75], [0.0, -0.1, 0.8]])
    uv, z = cam.project(pts, rot, eye)

    class F:  # the two fields pixel_to_world reads
        rotation, position = rot, eye

    for p, (u, v), depth in zip(pts, uv, z, strict=True):
        np.testing.assert_allclose(cam.pixel_to_world(F, u, v, depth), p, atol=1e-12)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def topdown() -> dict:
    """A camera 0.5 m above a 4 cm cube on the table, looking straight down."""
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

    from sparsectl.plugins.robots.bullet.scene import Scene, SceneConfig, SceneObject

    sim = BulletClient(connection_mode=pybullet.DIRECT)
    scene = Scene(
        sim, SceneConfig(objects=[SceneObject(name="red_target", position=(0.05, -0.03))])
    ).build(np.random.default_rng(0))
    cfg = CameraConfig(
        position=(0.0, 0.0, 1.22), target=(0.0, 0.0, 0.0), up=(1.0, 0.0, 0.0), width=160, height=120
    )
    cam = Camera(cfg)
    frame = cam.render(sim)
    yield {"sim": sim, "scene": scene, "cam": cam, "frame": frame}
    sim.disconnect()


def test_rendered_depth_is_metric(topdown: dict) -> None:
    frame, cam, scene = topdown["frame"], topdown["cam"], topdown["scene"]
    cube = frame.seg == scene.bodies["red_target"]
    table = frame.seg == scene.bodies["table"]
    top_z = 0.72 + 0.04 + 1e-4
    # the straight-down depth of the cube's top face and of the table is the height difference
    np.testing.assert_allclose(np.median(frame.depth[cube]), 1.22 - top_z, atol=1e-3)
    np.testing.assert_allclose(np.median(frame.depth[table]), 1.22 - 0.72, atol=1e-3)
    pts, _ = cam.deproject(frame, table)
    assert np.abs(pts[:, 2] - 0.72).max() < 2e-3


def test_projection_matches_the_renderer(topdown: dict) -> None:
    frame, cam, scene = topdown["frame"], topdown["cam"], topdown["scene"]
    pos, _ = scene.pose("red_target")
    top = pos + np.array([0, 0, 0.02])
    uv, _ = cam.project(top, frame.rotation, frame.position)
    vs, us = np.nonzero(frame.seg == scene.bodies["red_target"])
    np.testing.assert_allclose(uv[0], [us.mean(), vs.mean()], atol=0.6)


def test_noise_is_seeded_and_scales_with_distance() -> None:
    cfg = CameraConfig(depth_noise=0.01, flying_pixels=0.0)
    cam = Camera(cfg)
    depth = np.full((200, 200), 2.0)
    a = cam.add_noise(depth, np.random.default_rng(3))
    b = cam.add_noise(depth, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    assert np.std(a - depth) == pytest.approx(0.01 * 4.0, rel=0.05)


def test_voxel_downsample_matches_brute_force(rng: np.random.Generator) -> None:
    pts = rng.uniform(-0.05, 0.05, (500, 3))
    out = voxel_downsample(pts, 0.02)
    keys = np.floor(pts / 0.02).astype(int)
    want = np.array([pts[(keys == k).all(axis=1)].mean(axis=0) for k in np.unique(keys, axis=0)])
    np.testing.assert_allclose(np.sort(out, axis=0), np.sort(want, axis=0), atol=1e-12)
    with pytest.raises(ValueError, match="positive"):
        voxel_downsample(pts, 0.0)


def _plane_cloud(rng: np.random.Generator, n: int = 2000) -> np.ndarray:
    xy = rng.uniform(-0.3, 0.3, (n, 2))
    z = 0.72 + 0.05 * xy[:, 0] + rng.normal(0, 0.001, n)  # tilted 2.9 deg about y
    return np.column_stack([xy, z])


def test_statistical_outliers_drop_isolated_points(rng: np.random.Generator) -> None:
    plane = _plane_cloud(rng)
    outliers = rng.uniform([-0.3, -0.3, 0.8], [0.3, 0.3, 1.2], (40, 3))
    keep = statistical_outliers(np.vstack([plane, outliers]), k=8, std_ratio=2.0)
    assert keep[:2000].mean() > 0.97
    assert keep[2000:].mean() < 0.1


def test_ransac_plane_recovers_a_tilted_table(rng: np.random.Generator) -> None:
    plane = _plane_cloud(rng)
    clutter = rng.uniform([-0.05, -0.05, 0.75], [0.05, 0.05, 0.85], (300, 3))
    normal, d, inl = fit_plane(np.vstack([plane, clutter]), 0.004, rng)
    want = np.array([-0.05, 0.0, 1.0]) / math.hypot(0.05, 1.0)
    np.testing.assert_allclose(normal, want, atol=2e-3)
    assert d == pytest.approx(-0.72 * want[2], abs=1e-3)
    assert inl[:2000].mean() > 0.99 and inl[2000:].mean() < 0.05
    with pytest.raises(ValueError, match="no horizontal plane"):
        fit_plane(np.column_stack([np.zeros(50), rng.random(50), rng.random(50)]), 0.001, rng)


def test_grow_region_stops_at_gaps() -> None:
    line1 = np.column_stack([np.arange(0, 0.1, 0.005), np.zeros(20), np.zeros(20)])
    line2 = line1 + [0.13, 0, 0]  # 3.5 cm gap
    mask = grow_region(np.vstack([line1, line2]), [0], radius=0.01)
    assert mask[:20].all() and not mask[20:].any()
    assert grow_region(np.vstack([line1, line2]), [0], radius=0.04).all()


def test_crop_bounds() -> None:
    pts = np.array([[0, 0, 0], [1, 0, 0], [0.5, 0.5, 0.5]])
    np.testing.assert_array_equal(crop(pts, (0, 0.6, 0, 0.6, 0, 0.6)), [True, False, True])


def test_min_area_rect_of_a_rotated_rectangle(rng: np.random.Generator) -> None:
    a = 0.4
    local = rng.uniform([-0.05, -0.02], [0.05, 0.02], (400, 2))
    local = np.vstack([local, [[-0.05, -0.02], [0.05, -0.02], [0.05, 0.02], [-0.05, 0.02]]])
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    centre, angle, sides = min_area_rect(local @ rot.T + [0.3, -0.1])
    np.testing.assert_allclose(centre, [0.3, -0.1], atol=1e-9)
    got = sorted(sides)
    np.testing.assert_allclose(got, [0.04, 0.1], atol=1e-9)
    # the angle of the long side, modulo a half turn
    long_angle = angle if sides[0] > sides[1] else angle + math.pi / 2
    assert math.isclose(math.remainder(long_angle - a, math.pi), 0.0, abs_tol=1e-9)


def test_segment_objects_finds_two_boxes_highest_first(rng: np.random.Generator) -> None:
    table = np.column_stack([rng.uniform(-0.3, 0.3, (6000, 2)), np.full(6000, 0.72)])

    def box(cx: float, cy: float, h: float) -> np.ndarray:
        top = np.column_stack(
            [rng.uniform(cx - 0.02, cx + 0.02, 400), rng.uniform(cy - 0.02, cy + 0.02, 400)]
        )
        side = np.column_stack([np.full(300, cx + 0.02), rng.uniform(cy - 0.02, cy + 0.02, 300)])
        sz = rng.uniform(0.72, 0.72 + h, 300)
        return np.vstack(
            [np.column_stack([top, np.full(400, 0.72 + h)]), np.column_stack([side, sz])]
        )

    cloud = np.vstack([table, box(0.1, 0.1, 0.04), box(-0.1, 0.0, 0.09)])
    segs = segment_objects(cloud, rng, workspace=(-0.3, 0.3, -0.3, 0.3, 0.6, 1.0), max_objects=4)
    assert len(segs) == 2
    tall, short = segs
    assert tall.top[2] == pytest.approx(0.81, abs=0.006) and short.top[2] == pytest.approx(
        0.76, abs=0.006
    )
    b = footprint_box(tall.points, *tall.plane)
    np.testing.assert_allclose(b.center, [-0.1, 0.0, 0.765], atol=4e-3)
    np.testing.assert_allclose(sorted(b.extents[:2]), [0.04, 0.04], atol=3e-3)
    assert segment_objects(table, rng, workspace=(-0.3, 0.3, -0.3, 0.3, 0.6, 1.0)) == []
