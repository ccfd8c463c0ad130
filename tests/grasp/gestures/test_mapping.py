"""Mapping geometry (Eqs. 5-7, 11-17) against analytic answers and scipy's rotations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sparsectl.geometry import matrix_to_quat, quat_multiply, quat_to_axis_angle, quat_to_matrix
from sparsectl.plugins.grasp.gestures.geometry import (
    LeapCalibration,
    MappingLimits,
    MotionMapper,
    hand_quaternion,
    point_on_plane,
)


def test_quaternions_match_scipy(rng: np.random.Generator) -> None:
    for _ in range(50):
        a, b = Rotation.random(2, random_state=int(rng.integers(1 << 30)))
        qa, qb = a.as_quat(), b.as_quat()  # scipy is (x, y, z, w) too
        np.testing.assert_allclose(quat_to_matrix(qa), a.as_matrix(), atol=1e-12)
        q = matrix_to_quat(a.as_matrix())
        assert min(np.abs(q - qa).max(), np.abs(q + qa).max()) < 1e-9
        ab = quat_multiply(qa, qb)
        np.testing.assert_allclose(quat_to_matrix(ab), (a * b).as_matrix(), atol=1e-12)
        axis, angle = quat_to_axis_angle(qa)
        rv = a.as_rotvec()
        assert angle == pytest.approx(np.linalg.norm(rv), abs=1e-9)
        np.testing.assert_allclose(axis * angle, rv, atol=1e-9)


def test_hand_quaternion_frame() -> None:
    # palm down, fingers away from the user (Leap -z): s = d x n is the thumb side of a right hand
    q = hand_quaternion(np.array([0, 0, -1.0]), np.array([0, -1.0, 0]))
    m = quat_to_matrix(q)
    np.testing.assert_allclose(m[:, 1], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(m[:, 2], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(m[:, 0], [-1, 0, 0], atol=1e-12)


def test_hand_quaternion_is_the_frame_scipy_gives(rng: np.random.Generator) -> None:
    for _ in range(300):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        n = rng.normal(size=3)
        n -= (n @ d) * d
        n = n / np.linalg.norm(n) + rng.normal(scale=0.02, size=3)  # only nearly orthogonal
        if rng.random() < 0.5:  # device units: not unit length either
            d, n = d * 3.0, n * 0.5
        du = d / np.linalg.norm(d)
        nu = n - (n @ du) * du
        nu /= np.linalg.norm(nu)
        expected = Rotation.from_matrix(np.column_stack([np.cross(du, nu), du, nu]))
        np.testing.assert_allclose(
            hand_quaternion(d, n), expected.as_quat(canonical=True), rtol=0, atol=1e-14
        )
    with pytest.raises(ValueError, match="parallel"):
        hand_quaternion(np.array([0, 0, -1.0]), np.array([0, 0, 2.0]))


@pytest.mark.parametrize("rotation", ["yaw", "full"])
def test_a_mapping_step_builds_no_scipy_rotation(
    rotation: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The per-frame path is float arithmetic: a scipy ``Rotation`` per quaternion call cost
    most of a 120 Hz frame's 1 ms (issue 17)."""
    m = _mapper(rotation=rotation)
    r = Rotation.from_rotvec([0.1, 0.2, -0.05])
    d1, n1 = r.apply(D), r.apply(N)

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a scipy Rotation was built in a mapping step")

    for name in ("from_quat", "from_matrix", "from_rotvec", "from_euler"):
        monkeypatch.setattr(Rotation, name, refuse)
    m.step(np.zeros(3), D, N, 0.01)
    m.step(np.array([0.01, 0.2, 0.0]), d1, n1, 0.01)
    assert not np.allclose(m.orientation, [1, 0, 0, 0])  # it turned


def test_point_on_plane_analytic() -> None:
    # from (0, 0, 1) along (1, 0, -1): meets z = 0 at (1, 0, 0)
    p = point_on_plane(np.array([0, 0, 1.0]), np.array([1, 0, -1.0]))
    np.testing.assert_allclose(p, [1, 0, 0], atol=1e-12)
    # plane z = 0.72 from above
    p = point_on_plane(np.array([0.2, 0.1, 1.0]), np.array([0, 0, -1.0]), offset=0.72)
    np.testing.assert_allclose(p, [0.2, 0.1, 0.72])
    assert point_on_plane(np.array([0, 0, 1.0]), np.array([1, 0, 0.0])) is None  # parallel
    assert point_on_plane(np.array([0, 0, 1.0]), np.array([0, 0, 1.0])) is None  # away
    assert point_on_plane(np.array([0, 0, 1.0]), np.array([1, 0, -0.01]), max_range=5) is None


def test_calibration_maps_leap_axes() -> None:
    cal = LeapCalibration()
    np.testing.assert_allclose(cal.vector([1, 0, 0]), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(cal.vector([0, 1, 0]), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(cal.vector([0, 0, 1]), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cal.point([0, 0.2, 0]), [0.55, 0, 0.92])
    with pytest.raises(ValueError, match="non-zero quaternion"):
        LeapCalibration(rotation_xyzw=(0, 0, 0, 0))


def _mapper(**kw: object) -> MotionMapper:
    args: dict = dict(
        position=np.array([0.4, 0.0, 1.0]),
        orientation=np.array([1.0, 0, 0, 0]),
        calibration=LeapCalibration(),
        limits=MappingLimits(max_speed=5.0, max_angular_speed=20.0),
    )
    args.update(kw)
    return MotionMapper(**args)


D, N = np.array([0, 0, -1.0]), np.array([0, -1.0, 0])


def test_translation_is_scaled_hand_displacement() -> None:
    m = _mapper(k=2.0)
    m.step(np.array([0, 0.2, 0]), D, N, 0.01)  # first sample anchors, no motion
    np.testing.assert_allclose(m.position, [0.4, 0, 1.0])
    m.step(np.array([0.01, 0.2, -0.02]), D, N, 0.01)
    # hand +x(Leap) 1 cm -> world +y 2 cm; hand -z 2 cm -> world -x 4 cm
    np.testing.assert_allclose(m.position, [0.36, 0.02, 1.0], atol=1e-12)


def test_yaw_rotation_scaled_by_k_rot() -> None:
    m = _mapper(k_rot=0.5, rotation="yaw")
    m.step(np.zeros(3), D, N, 0.01)
    # the hand turns 20 deg about Leap y (= world z)
    r = Rotation.from_rotvec([0, math.radians(20), 0])
    m.step(np.zeros(3), r.apply(D), r.apply(N), 0.1)
    turned = Rotation.from_quat(m.orientation) * Rotation.from_quat([1.0, 0, 0, 0]).inv()
    np.testing.assert_allclose(turned.as_rotvec(), [0, 0, math.radians(10)], atol=1e-9)


def test_full_rotation_axis_and_off() -> None:
    m = _mapper(k_rot=1.0, rotation="full")
    m.step(np.zeros(3), D, N, 0.01)
    r = Rotation.from_rotvec([math.radians(15), 0, 0])  # about Leap x = world y
    m.step(np.zeros(3), r.apply(D), r.apply(N), 0.1)
    turned = Rotation.from_quat(m.orientation) * Rotation.from_quat([1.0, 0, 0, 0]).inv()
    np.testing.assert_allclose(turned.as_rotvec(), [0, math.radians(15), 0], atol=1e-9)
    m = _mapper(rotation="off")
    m.step(np.zeros(3), D, N, 0.01)
    m.step(np.zeros(3), r.apply(D), r.apply(N), 0.1)
    np.testing.assert_allclose(m.orientation, [1, 0, 0, 0])


def test_speed_and_workspace_limits() -> None:
    m = _mapper(limits=MappingLimits(max_speed=0.5, workspace_max=(0.7, 0.7, 1.05)))
    m.step(np.zeros(3), D, N, 0.01)
    m.step(np.array([0, 0.2, 0]), D, N, 0.01)  # 20 cm up in 10 ms: 20 m/s asked
    assert m.position[2] == pytest.approx(1.005)  # 0.5 m/s * 0.01 s
    for i in range(100):
        m.step(np.array([0, 0.2 + 0.01 * i, 0]), D, N, 0.1)
    assert m.position[2] == pytest.approx(1.05)
    assert m.clipped_steps > 0


def test_force_limit_removes_the_push_into_contact() -> None:
    m = _mapper()
    m.step(np.zeros(3), D, N, 0.01)
    # contact with the table: normal +z. Hand moves down 1 cm and sideways 1 cm (Leap x)
    m.step(np.array([0.01, -0.01, 0]), D, N, 0.01, blocked_normals=[np.array([0, 0, 1.0])])
    np.testing.assert_allclose(m.position, [0.4, 0.01, 1.0], atol=1e-12)
    # moving up (away from the contact) is allowed
    m.step(np.array([0.01, 0.0, 0]), D, N, 0.01, blocked_normals=[np.array([0, 0, 1.0])])
    np.testing.assert_allclose(m.position, [0.4, 0.01, 1.01], atol=1e-12)


def test_a_force_block_stays_latched_until_the_hand_moves_away() -> None:
    m = _mapper()
    up = np.array([0, 0, 1.0])
    m.step(np.zeros(3), D, N, 0.01)
    m.step(np.array([0, -0.01, 0]), D, N, 0.01, blocked_normals=[up])  # at the limit once
    z0 = m.position[2]
    for i in range(2, 6):  # the force reading dips below the limit, the hand keeps pressing
        m.step(np.array([0, -0.01 * i, 0]), D, N, 0.01)
    assert m.position[2] == pytest.approx(z0)
    m.step(np.array([0, -0.045, 0]), D, N, 0.01)  # the hand lifts by 5 mm: released
    assert m.position[2] == pytest.approx(z0 + 0.005)
    m.step(np.array([0, -0.055, 0]), D, N, 0.01)  # and may go down again
    assert m.position[2] == pytest.approx(z0 - 0.005)
