"""Tomasi-Kanade factorization (the baseline) and shape comparison up to a similarity."""

from __future__ import annotations

import numpy as np
import pytest
from _point_views import weak_tracks

from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.render.point_views import random_rotations
from invariant_recognition.shape.factorization import aligned_rms, factorize




def test_exact_weak_perspective_views_give_the_shape_up_to_a_similarity() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (12, 3))
    found = factorize(weak_tracks(points, 6, seed=2))
    assert found.views == 6 and list(found.point_indices) == list(range(12))
    assert aligned_rms(found.points, points) < 1e-9


def test_noisy_views_give_a_shape_error_that_shrinks_with_more_views() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (12, 3))
    few = aligned_rms(factorize(weak_tracks(points, 5, seed=2, noise_px=1.0)).points, points)
    many = aligned_rms(factorize(weak_tracks(points, 80, seed=2, noise_px=1.0)).points, points)
    assert many < few and many < 0.01  # object of unit size, 200 px across: 1 px is 0.5 %


def test_points_missing_from_a_view_are_left_out() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (8, 3))
    tracks = weak_tracks(points, 5, seed=2)
    tracks[2, 5] = np.nan
    found = factorize(tracks)
    assert 5 not in found.point_indices and len(found.points) == 7


def test_aligned_rms_is_zero_for_a_rotated_scaled_mirrored_copy() -> None:
    points = np.random.default_rng(3).normal(size=(10, 3))
    R = random_rotations(np.random.default_rng(4), 1)[0]
    copy = 2.5 * points @ R.T * [1, 1, -1] + [3, -1, 2]
    assert aligned_rms(copy, points) < 1e-12
    assert aligned_rms(copy, points, reflection=False) > 0.1


def test_factorization_of_planar_tracks_is_refused() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (8, 3)) * [1, 1, 0]
    with pytest.raises(GeometryError, match="do not span three dimensions"):
        factorize(weak_tracks(points, 5, seed=2))


def test_factorization_with_three_common_points_is_refused() -> None:
    tracks = weak_tracks(np.random.default_rng(1).uniform(0, 1, (5, 3)), 4, seed=2)
    tracks[0, :2] = np.nan
    with pytest.raises(GeometryError, match="3 points are seen in all"):
        factorize(tracks)


def test_shapes_of_different_sizes_are_refused() -> None:
    with pytest.raises(InputError, match="shapes must both be"):
        aligned_rms(np.zeros((4, 3)), np.zeros((5, 3)))
