"""The rotation module: Rodrigues conversions (closed form and OpenCV's), the nearest rotation, slerp, means."""

from __future__ import annotations

import cv2
import numpy as np

from pitchcal.geometry.rotations import (
    interpolate_rotation,
    mean_rotation,
    nearest_rotation,
    opencv_rotation_matrix,
    opencv_rotation_vector,
    rotation_angle,
    rotation_matrices,
    rotation_vectors,
    rotation_vectors_about,
    rotations_about,
    slerp,
)


def _rvecs(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) rotation vectors with angles in (0, pi), a zero one and one of a near half turn."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    v = axes * rng.uniform(1e-6, np.pi - 1e-3, n)[:, None]
    v[0] = 0.0
    v[1] = axes[1] * (np.pi - 1e-9)
    return v


def test_vector_matrix_vector_round_trip() -> None:
    v = _rvecs(200)
    r = rotation_matrices(v)
    assert r.shape == (200, 3, 3)
    np.testing.assert_allclose(r @ np.transpose(r, (0, 2, 1)), np.broadcast_to(np.eye(3), r.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-14)
    np.testing.assert_allclose(rotation_vectors(r), v, atol=1e-8)
    np.testing.assert_allclose(rotation_vectors(r[2:]), v[2:], atol=1e-12)


def test_matches_opencv_and_keeps_leading_shape() -> None:
    v = _rvecs(12, seed=1).reshape(3, 4, 3)
    r = rotation_matrices(v)
    assert r.shape == (3, 4, 3, 3) and rotation_vectors(r).shape == (3, 4, 3)
    for vi, ri in zip(v.reshape(-1, 3), r.reshape(-1, 3, 3), strict=True):
        np.testing.assert_allclose(ri, cv2.Rodrigues(vi)[0], atol=1e-14)
    assert rotation_matrices(np.zeros(3)).shape == (3, 3)


def test_nearest_rotation_of_a_perturbed_rotation() -> None:
    rng = np.random.default_rng(2)
    r = rotation_matrices(_rvecs(50, seed=3))
    noisy = r + rng.normal(0, 1e-3, r.shape)
    near = nearest_rotation(noisy)
    np.testing.assert_allclose(near @ np.transpose(near, (0, 2, 1)), np.broadcast_to(np.eye(3), r.shape), atol=1e-13)
    np.testing.assert_allclose(np.linalg.det(near), 1.0, atol=1e-13)
    assert np.abs(near - r).max() < 5e-3
    # it is the nearest: closer to the noisy matrix than the true rotation is
    assert np.all(np.linalg.norm(near - noisy, axis=(1, 2)) <= np.linalg.norm(r - noisy, axis=(1, 2)) + 1e-12)
    np.testing.assert_allclose(nearest_rotation(r), r, atol=1e-14)


def test_nearest_rotation_of_a_reflection_is_proper() -> None:
    r = rotation_matrices(np.array([0.3, -0.2, 0.9]))
    mirrored = r @ np.diag([1.0, 1.0, -1.0])
    near = nearest_rotation(mirrored)
    assert np.linalg.det(near) > 0.999
    np.testing.assert_allclose(near @ near.T, np.eye(3), atol=1e-14)


def test_opencv_conversions_are_cv2_rodrigues_bit_for_bit() -> None:
    for v in _rvecs(20, seed=4):
        r = opencv_rotation_matrix(v)
        assert np.array_equal(r, cv2.Rodrigues(v.reshape(3, 1))[0])
        assert np.array_equal(opencv_rotation_matrix(v.reshape(3, 1)), r)
        back = opencv_rotation_vector(r)
        assert back.shape == (3,) and np.array_equal(back, cv2.Rodrigues(r)[0].reshape(3))


def test_slerp_is_scipys_and_constant_beyond_the_ends() -> None:
    from scipy.spatial.transform import Rotation, Slerp

    t = np.array([0.0, 1.0, 3.0, 4.5])
    v = _rvecs(4, seed=5) * 0.5
    at = np.linspace(-1.0, 5.5, 27)
    ref = Slerp(t, Rotation.from_rotvec(v))(np.clip(at, t[0], t[-1]))
    assert np.array_equal(slerp(t, v, at), ref.as_rotvec())
    m = rotation_matrices(v)
    assert np.array_equal(slerp(t, m, at), Slerp(t, Rotation.from_matrix(m))(np.clip(at, 0.0, 4.5)).as_matrix())
    assert slerp(t, m, 2.0).shape == (3, 3) and slerp(t, v, 2.0).shape == (3,)
    np.testing.assert_allclose(slerp(t, m, [-3.0, 9.0]), m[[0, -1]], atol=1e-15)
    one = slerp(t[:1], v[:1], at)  # a single sample: that rotation everywhere
    assert one.shape == (27, 3) and np.allclose(one, v[0], atol=1e-15)
    # the two-rotation form is the same slerp
    assert np.array_equal(interpolate_rotation(m[0], m[1], 0.3), slerp([0.0, 1.0], m[:2], 0.3))


def test_rotations_about_a_mean_round_trip_and_match_scipy() -> None:
    from scipy.spatial.transform import Rotation

    m = rotation_matrices(_rvecs(30, seed=6)[2:] * 0.2)
    w = np.random.default_rng(7).uniform(0.1, 1.0, len(m))
    q = mean_rotation(m, w)
    mean = Rotation.from_matrix(m).mean(weights=w)
    assert np.array_equal(q, mean.as_quat())
    v = rotation_vectors_about(m, q)
    assert np.array_equal(v, (Rotation.from_matrix(m) * mean.inv()).as_rotvec())
    assert np.array_equal(rotations_about(v, q), (Rotation.from_rotvec(v) * mean).as_matrix())
    np.testing.assert_allclose(rotations_about(v, q), m, atol=1e-14)
    np.testing.assert_allclose(rotations_about(v[0]), rotation_matrices(v[0]), atol=1e-15)


def test_rotation_angle() -> None:
    v = _rvecs(10, seed=8)
    ang = rotation_angle(rotation_matrices(v))
    np.testing.assert_allclose(ang, np.linalg.norm(v, axis=1), atol=1e-8)
    assert isinstance(rotation_angle(np.eye(3)), float) and rotation_angle(np.eye(3)) == 0.0
