"""The float kernels of one rotation in ``sparsectl.geometry`` against scipy's ``Rotation``.

A single quaternion or matrix is converted with plain floats (scipy's formulas, scipy's order of
operations; a ``Rotation`` per call cost the gesture planner most of a frame's budget), batches
still with scipy. Both must give one answer: here to 1e-15 on unit-size numbers, which is a few
units in the last place (on scipy 1.17 they agree to the last bit).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sparsectl.geometry import (
    matrix_to_quat,
    quat_from_axis_angle,
    quat_inverse,
    quat_multiply,
    quat_to_axis_angle,
    quat_to_matrix,
)

TOL = 1e-15


def _quaternions(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """Random quaternions of any length and sign, and the cases where branches switch."""
    q = rng.normal(size=(n, 4)) * rng.uniform(0.05, 20.0, size=(n, 1))  # not normalised
    q[:40, 3] = rng.normal(size=40) * 1e-9  # within nanoradians of 180 degrees
    q[40:60, 3] = 0.0  # exactly 180 degrees: the sign is fixed by x, then y, then z
    q[60:70, :] = [[0.0, 0.0, 0.0, 1.0]] * 5 + [[0.0, 0.0, 0.0, -2.0]] * 5  # identity, both signs
    q[70:80, :3] *= 1e-6  # small angles: scipy's Taylor branch of the rotation vector
    q[80:90, :3] *= 1e-12  # below the identity threshold of the axis
    q[90:140, 3] = -np.abs(q[90:140, 3])  # w < 0: the canonical sign flips them
    q[140:148] = [
        [-1.0, 0, 0, 0],
        [0, -1.0, 0, 0],
        [0, 0, -1.0, 0],
        [0, 0, 3.0, 0],
        [0, -0.5, 0.5, 0],
        [-0.0, 1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0, 0.0],
        [0.0, -1.0, -1.0, 0.0],
    ]
    return q


def test_quat_to_matrix_matches_scipy(rng: np.random.Generator) -> None:
    for q in _quaternions(rng):
        np.testing.assert_allclose(quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), 0, TOL)
    q = _quaternions(rng)  # a batch goes to scipy and agrees with the single ones
    batch = quat_to_matrix(q)
    assert batch.shape == (len(q), 3, 3)
    np.testing.assert_allclose(batch, np.stack([quat_to_matrix(x) for x in q]), 0, TOL)
    # tuples and lists are quaternions too
    np.testing.assert_array_equal(
        quat_to_matrix((0.5, 0.5, 0.5, 0.5)), quat_to_matrix(np.full(4, 0.5))
    )


def test_matrix_to_quat_matches_scipy_with_its_sign(rng: np.random.Generator) -> None:
    for q in _quaternions(rng):
        m = Rotation.from_quat(q).as_matrix()
        expected = Rotation.from_matrix(m).as_quat(canonical=True)
        got = matrix_to_quat(m)
        np.testing.assert_allclose(got, expected, 0, TOL)
        assert got[3] >= 0
    # each of scipy's four branches (the largest of the diagonal and the trace)
    for m in (np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1]), np.eye(3)):
        expected = Rotation.from_matrix(m).as_quat(canonical=True)
        np.testing.assert_allclose(matrix_to_quat(m), expected, 0, TOL)
    ms = Rotation.from_quat(_quaternions(rng)).as_matrix()
    np.testing.assert_allclose(
        matrix_to_quat(ms), Rotation.from_matrix(ms).as_quat(canonical=True), 0, TOL
    )


def test_matrix_to_quat_of_an_improper_matrix_is_scipys(rng: np.random.Generator) -> None:
    # not orthonormal to 1e-12: scipy's nearest rotation (SVD), not the float formula
    for _ in range(20):
        r = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        # perturbed, or scaled: beyond scipy's rtol of 1e-5 on the Gramian's diagonal it
        # orthogonalises, within it it does not, and neither may the float path
        for m in (r + rng.normal(scale=1e-6, size=(3, 3)), (1 + 1e-4) * r, (1 + 1e-7) * r):
            expected = Rotation.from_matrix(m).as_quat(canonical=True)
            np.testing.assert_allclose(matrix_to_quat(m), expected, 0, 1e-14)
    with pytest.raises(ValueError):
        matrix_to_quat(np.diag([1.0, 1.0, -1.0]))  # a reflection
    with pytest.raises(ValueError):
        matrix_to_quat(np.zeros((3, 3)))


def test_quat_multiply_matches_scipy(rng: np.random.Generator) -> None:
    qs = _quaternions(rng)
    others = qs[rng.permutation(len(qs))]
    for a, b in zip(qs, others, strict=True):
        expected = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()
        np.testing.assert_allclose(quat_multiply(a, b), expected, 0, TOL)
    # batches and broadcasting still work (scipy)
    np.testing.assert_allclose(
        quat_multiply(qs, others), (Rotation.from_quat(qs) * Rotation.from_quat(others)).as_quat()
    )
    assert quat_multiply(qs[0], others).shape == others.shape
    # the inverse undoes it
    a = qs[5] / np.linalg.norm(qs[5])
    ident = quat_multiply(a, quat_inverse(a))
    np.testing.assert_allclose(np.abs(ident), [0, 0, 0, 1], atol=1e-15)


def test_quat_to_axis_angle_matches_scipys_rotation_vector(rng: np.random.Generator) -> None:
    for q in _quaternions(rng):
        rv = Rotation.from_quat(q).as_rotvec()
        angle = float(np.linalg.norm(rv))
        axis, got = quat_to_axis_angle(q)
        assert 0.0 <= got <= math.pi + TOL  # pi itself may round up by an ulp
        if angle < 1e-9:  # the identity: no axis, z by convention
            assert got == 0.0
            np.testing.assert_array_equal(axis, [0, 0, 1])
            continue
        assert got == pytest.approx(angle, rel=TOL, abs=0)
        np.testing.assert_allclose(axis, rv / angle, 0, TOL)
        np.testing.assert_allclose(np.linalg.norm(axis), 1.0, 0, TOL)
    with pytest.raises(ValueError):
        quat_to_axis_angle(_quaternions(rng)[:3])  # one quaternion only


def test_quat_from_axis_angle_matches_scipy(rng: np.random.Generator) -> None:
    for _ in range(200):
        axis = rng.normal(size=3) * rng.uniform(0.01, 10)
        angle = float(rng.uniform(-2 * math.pi, 2 * math.pi))
        expected = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_quat()
        np.testing.assert_allclose(quat_from_axis_angle(axis, angle), expected, 0, 1e-15)
    np.testing.assert_array_equal(quat_from_axis_angle([0, 0, 0], 1.0), [0, 0, 0, 1])
    np.testing.assert_array_equal(quat_from_axis_angle([0, 0, 1], 0.0), [0, 0, 0, 1])


@pytest.mark.parametrize("bad", [[0.0, 0.0, 0.0, 0.0], [math.nan, 0.0, 0.0, 1.0]])
def test_a_zero_or_nan_quaternion_is_an_error_as_in_scipy(bad: list[float]) -> None:
    with pytest.raises(ValueError):
        Rotation.from_quat(bad)
    for f in (quat_to_matrix, quat_to_axis_angle, lambda q: quat_multiply(q, [0, 0, 0, 1])):
        with pytest.raises(ValueError):
            f(bad)


def test_one_rotation_builds_no_scipy_rotation(monkeypatch: pytest.MonkeyPatch) -> None:
    """The float path is taken for single rotations (the per-frame cost this is about)."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a scipy Rotation was built for one rotation")

    for name in ("from_quat", "from_matrix", "from_rotvec"):
        monkeypatch.setattr(Rotation, name, refuse)
    q = np.array([0.1, -0.7, 0.2, 0.6])
    m = quat_to_matrix(q)
    matrix_to_quat(m)
    quat_multiply(q, q)
    quat_to_axis_angle(q)
    quat_from_axis_angle([1.0, 2.0, 3.0], 0.4)
    with pytest.raises(AssertionError):
        quat_to_matrix(np.stack([q, q]))  # a batch is scipy's
