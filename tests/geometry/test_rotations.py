"""Batched Rodrigues conversions and the nearest rotation."""

from __future__ import annotations

import cv2
import numpy as np

from pitchcal.geometry.rotations import nearest_rotation, rotation_matrices, rotation_vectors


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
