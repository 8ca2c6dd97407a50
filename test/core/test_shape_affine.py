"""Affine shape b (Weinshall Eq. 1, 3) and the track-array checks it relies on."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.render.point_views import random_rotations, view_points
from invariant_recognition.shape import AffineShapeEstimator, Basis, affine_shape, check_tracks

BASIS = Basis(0, 1, 2, 3)


def _truth(points: np.ndarray, basis: Basis = BASIS) -> np.ndarray:
    rel = points - points[basis.origin]
    return np.linalg.solve(rel[list(basis.vectors)].T, rel.T).T


def _tracks(points: np.ndarray, frames: int, seed: int = 2, noise_px: float = 0.0, projection: str = "weak_perspective",
            distance: float = 4.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return view_points(points, random_rotations(rng, frames), distance, projection=projection, noise_px=noise_px,
                       rng=rng).tracks


def test_two_exact_views_give_the_affine_coordinates_of_every_point() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (9, 3))
    shape = affine_shape(_tracks(points, 2), BASIS)
    np.testing.assert_allclose(shape.b, _truth(points), atol=1e-9)
    assert shape.determined.all() and (shape.views == 2).all()
    np.testing.assert_allclose(shape.b[:4], [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])


def test_b_is_invariant_to_an_affine_map_of_the_object() -> None:
    """Objects related by a linear map have the same affine shape (§2.1.1)."""
    points = np.random.default_rng(1).uniform(0, 1, (7, 3))
    stretched = points @ np.array([[2.0, 0.3, 0.0], [0.0, 0.5, 0.4], [0.1, 0.0, 1.5]]).T
    np.testing.assert_allclose(affine_shape(_tracks(stretched, 4), BASIS).b, affine_shape(_tracks(points, 4), BASIS).b,
                               atol=1e-8)


def test_residual_estimates_the_image_noise() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (12, 3))
    shape = affine_shape(_tracks(points, 200, noise_px=0.5), BASIS)
    assert np.median(shape.residual_px[4:]) == pytest.approx(0.5, rel=0.1)
    np.testing.assert_allclose(shape.b[4:], _truth(points)[4:], atol=0.05)


def test_incremental_estimate_equals_the_batch_one_and_skips_unseen_points() -> None:
    points = np.random.default_rng(3).uniform(0, 1, (8, 3))
    tracks = _tracks(points, 10, noise_px=0.2)
    tracks[2:9, 6] = np.nan  # point 6 seen in 3 views
    tracks[5, 1] = np.nan  # a basis point unseen: the view is skipped
    estimator = AffineShapeEstimator(8, BASIS)
    added = [estimator.add_view(view) for view in tracks]
    assert added.count(False) == 1
    incremental, batch = estimator.shape(), affine_shape(tracks, BASIS)
    np.testing.assert_allclose(incremental.b, batch.b, rtol=1e-12)
    assert incremental.views[6] == 3 and incremental.views[7] == 9


def test_a_point_seen_once_is_not_determined() -> None:
    points = np.random.default_rng(3).uniform(0, 1, (6, 3))
    tracks = _tracks(points, 5)
    tracks[1:, 5] = np.nan
    shape = affine_shape(tracks, BASIS)
    assert not shape.determined[5] and np.isnan(shape.b[5]).all() and shape.views[5] == 1
    assert shape.determined[4]


def test_one_view_of_the_basis_is_refused() -> None:
    tracks = _tracks(np.random.default_rng(3).uniform(0, 1, (6, 3)), 3)
    tracks[1:, 2] = np.nan
    with pytest.raises(GeometryError, match="needs two views of the whole basis, the tracks hold 1"):
        affine_shape(tracks, BASIS)


def test_tracks_of_the_wrong_shape_are_refused() -> None:
    with pytest.raises(InputError, match=r"shape \(frames, points, 2\)"):
        check_tracks(np.zeros((3, 5, 3)))


def test_tracks_with_three_points_are_refused() -> None:
    with pytest.raises(InputError, match="a basis needs four"):
        check_tracks(np.zeros((3, 3, 2)))


def test_tracks_with_half_a_point_are_refused() -> None:
    tracks = np.zeros((3, 5, 2))
    tracks[1, 2, 0] = np.nan
    with pytest.raises(InputError, match="one coordinate NaN"):
        check_tracks(tracks)


def test_tracks_that_are_not_numbers_are_refused() -> None:
    with pytest.raises(InputError, match="numeric array"):
        check_tracks([["a", "b"]])


def test_a_basis_with_a_repeated_point_is_refused() -> None:
    with pytest.raises(InputError, match="distinct"):
        Basis.of([0, 1, 1, 2], 5)


def test_a_basis_outside_the_points_is_refused() -> None:
    with pytest.raises(InputError, match="outside the 5 points"):
        Basis.of([0, 1, 2, 5], 5)


def test_a_basis_of_three_points_is_refused() -> None:
    with pytest.raises(InputError, match="got 3"):
        Basis.of([0, 1, 2], 5)


def test_a_basis_that_is_not_indices_is_refused() -> None:
    with pytest.raises(InputError, match="four point indices"):
        Basis.of("abcd", 5)
