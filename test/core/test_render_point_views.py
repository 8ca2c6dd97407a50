"""Point-set views: exact projections under perspective and weak perspective."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.errors import InputError
from invariant_recognition.render.point_views import random_rotations, view_points


def test_rotations_are_orthonormal_with_determinant_one() -> None:
    R = random_rotations(np.random.default_rng(0), 50)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_perspective_image_of_a_point_is_its_pinhole_projection() -> None:
    points = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    views = view_points(points, np.eye(3)[None], 5.0, focal_px=100.0, principal=(10.0, 20.0))
    centred = points - points.mean(axis=0)
    expected = 100.0 * centred[:, :2] / (centred[:, 2:] + 5.0) + [10.0, 20.0]
    np.testing.assert_allclose(views.tracks[0], expected)


def test_weak_perspective_tends_to_perspective_far_away() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (6, 3))
    R = random_rotations(np.random.default_rng(2), 3)
    far = 1e6
    perspective = view_points(points, R, far, focal_px=far).tracks
    weak = view_points(points, R, far, focal_px=far, projection="weak_perspective").tracks
    np.testing.assert_allclose(perspective, weak, atol=1e-5)


def test_noise_has_the_requested_spread() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (100, 3))
    R = random_rotations(np.random.default_rng(2), 50)
    clean = view_points(points, R, 4.0).tracks
    noisy = view_points(points, R, 4.0, noise_px=0.7, rng=np.random.default_rng(3)).tracks
    assert np.std(noisy - clean) == pytest.approx(0.7, rel=0.03)


def test_a_point_behind_the_camera_is_refused() -> None:
    with pytest.raises(InputError, match="behind the camera"):
        view_points(np.array([[0, 0, 0], [0, 0, 3.0]]), np.eye(3)[None], 1.0)


def test_noise_without_a_generator_is_refused() -> None:
    with pytest.raises(InputError, match="random generator"):
        view_points(np.zeros((4, 3)), np.eye(3)[None], 4.0, noise_px=1.0)


def test_an_unknown_projection_is_refused() -> None:
    with pytest.raises(InputError, match="unknown projection"):
        view_points(np.zeros((4, 3)), np.eye(3)[None], 4.0, projection="fisheye")
