"""Rigid shape B (Weinshall Eq. 8, 12-13, 15): exact from exact views, incremental = batch, the rigidity check."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.render.point_views import random_rotations, view_points
from invariant_recognition.shape import Basis, RigidShapeEstimator, rigid_shape

BASIS = Basis(0, 1, 2, 3)


def _inverse_gramian(points: np.ndarray, basis: Basis = BASIS) -> np.ndarray:
    A = points[list(basis.vectors)] - points[basis.origin]
    return np.linalg.inv(A @ A.T)


def _object(seed: int = 1, n: int = 8) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, 1, (n, 3))


def _views(points: np.ndarray, frames: int, seed: int = 2, noise_px: float = 0.0, projection: str = "weak_perspective",
           distance: float = 4.0):
    rng = np.random.default_rng(seed)
    return view_points(points, random_rotations(rng, frames), distance, projection=projection, noise_px=noise_px, rng=rng)


def test_three_exact_weak_perspective_views_give_the_inverse_gramian_with_b33_one() -> None:
    points = _object()
    shape = rigid_shape(_views(points, 3).tracks, BASIS)
    truth = _inverse_gramian(points)
    np.testing.assert_allclose(shape.B, truth / truth[2, 2], rtol=1e-8, atol=1e-9)
    assert shape.B[2, 2] == 1.0
    assert shape.residual_px < 1e-3 and shape.singular_ratio < 1e-7  # rounding in the moment sums of pixel squares
    assert shape.positive_definite and shape.is_rigid(0.01)


def test_b_does_not_depend_on_the_viewpoint() -> None:
    points = _object(4)
    first = rigid_shape(_views(points, 5, seed=1).tracks, BASIS).B
    second = rigid_shape(_views(points, 5, seed=9, distance=9.0).tracks, BASIS).B
    np.testing.assert_allclose(first, second, rtol=1e-8, atol=1e-9)


def test_incremental_estimate_equals_the_batch_one() -> None:
    points = _object()
    tracks = _views(points, 30, noise_px=0.3).tracks
    estimator = RigidShapeEstimator(tracks.shape[1], BASIS)
    for view in tracks:
        assert estimator.add_view(view)
    incremental, batch = estimator.shape(), rigid_shape(tracks, BASIS)
    np.testing.assert_allclose(incremental.B, batch.B, rtol=1e-12)
    assert incremental.residual_px == pytest.approx(batch.residual_px, rel=1e-10)
    assert incremental.views == batch.views == 30


def test_views_that_miss_a_basis_point_are_skipped() -> None:
    points = _object()
    tracks = _views(points, 6).tracks
    tracks[[1, 4], 2] = np.nan
    estimator = RigidShapeEstimator(tracks.shape[1], BASIS)
    added = [estimator.add_view(view) for view in tracks]
    assert added == [True, False, True, True, False, True]
    truth = _inverse_gramian(points)
    np.testing.assert_allclose(estimator.shape().B, truth / truth[2, 2], rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("noise_px", [0.25, 1.0])
def test_residual_estimates_the_image_noise_of_rigid_views(noise_px: float) -> None:
    """200 noisy views: the residual recovers the per-coordinate noise within 15 %."""
    shape = rigid_shape(_views(_object(), 200, noise_px=noise_px).tracks, BASIS)
    assert shape.residual_px == pytest.approx(noise_px, rel=0.15)
    assert shape.is_rigid(1.3 * noise_px)


def test_a_basis_point_that_moves_on_its_own_fails_the_rigidity_check() -> None:
    tracks = _views(_object(), 60, noise_px=0.25).tracks
    rigid = rigid_shape(tracks, BASIS)
    moved = tracks.copy()
    moved[:, 3] += np.random.default_rng(5).normal(scale=4.0, size=(60, 2))  # point k slides about
    shape = rigid_shape(moved, BASIS)
    assert rigid.is_rigid(1.5 * 0.25)
    assert shape.residual_px > 2.5 * rigid.residual_px and not shape.is_rigid(1.5 * 0.25)


def test_strong_perspective_shows_as_a_larger_residual_than_weak_perspective() -> None:
    points = _object()
    near = rigid_shape(_views(points, 40, projection="perspective", distance=1.5).tracks, BASIS)
    far = rigid_shape(_views(points, 40, projection="perspective", distance=50.0).tracks, BASIS)
    assert near.residual_px > 20 * far.residual_px


def test_orthographic_variant_gives_b_with_its_scale_from_three_views() -> None:
    """focal_px = distance: one pixel per unit, no scale change between views (the Appendix's case)."""
    points = _object()
    rng = np.random.default_rng(3)
    tracks = view_points(points, random_rotations(rng, 3), 800.0, focal_px=800.0, projection="weak_perspective").tracks
    shape = rigid_shape(tracks, BASIS, projection="orthographic")
    np.testing.assert_allclose(shape.B, _inverse_gramian(points), rtol=1e-6)


def test_orthographic_variant_refuses_two_views() -> None:
    """Two views give six equations but only five independent ones (the Appendix)."""
    estimator = RigidShapeEstimator(8, BASIS, projection="orthographic")
    assert estimator.min_views == 3
    for view in _views(_object(), 2).tracks:
        estimator.add_view(view)
    with pytest.raises(GeometryError, match="needs 3 views, 2 were added"):
        estimator.shape()


def test_general_b_refuses_two_views() -> None:
    estimator = RigidShapeEstimator(8, BASIS)
    for view in _views(_object(), 2).tracks:
        estimator.add_view(view)
    with pytest.raises(GeometryError, match="needs 3 views"):
        estimator.shape()


def test_a_known_bilateral_symmetry_needs_only_two_views() -> None:
    """Points i and j mirror each other across the line through the origin and k (§2.4)."""
    points = np.array([[0, 0, 0], [1.0, 0.6, 0.3], [-1.0, 0.6, 0.3], [0, 1.1, -0.2], [0.3, 0.2, 0.9]])
    estimator = RigidShapeEstimator(5, BASIS, symmetry="bilateral")
    assert estimator.min_views == 2
    for view in _views(points, 2).tracks:
        estimator.add_view(view)
    truth = _inverse_gramian(points)
    np.testing.assert_allclose(estimator.shape().B, truth / truth[2, 2], rtol=1e-8, atol=1e-9)


def test_a_box_basis_needs_two_views_and_gives_its_sides() -> None:
    points = np.array([[0, 0, 0], [2.0, 0, 0], [0, 1.0, 0], [0, 0, 0.5], [0.4, 0.7, 0.2]])
    estimator = RigidShapeEstimator(5, BASIS, symmetry="box")
    for view in _views(points, 2).tracks:
        estimator.add_view(view)
    np.testing.assert_allclose(estimator.shape().B, np.diag([1 / 16, 1 / 4, 1.0]), atol=1e-9)


def test_a_basis_that_never_moves_is_refused() -> None:
    tracks = np.repeat(_views(_object(), 1).tracks, 5, axis=0)
    with pytest.raises(GeometryError, match="do not determine B"):
        rigid_shape(tracks, BASIS)


def test_unknown_symmetry_is_refused() -> None:
    with pytest.raises(InputError, match="unknown symmetry 'radial'"):
        RigidShapeEstimator(8, BASIS, symmetry="radial")


def test_unknown_projection_is_refused() -> None:
    with pytest.raises(InputError, match="unknown projection 'fisheye'"):
        RigidShapeEstimator(8, BASIS, projection="fisheye")


def test_a_view_of_the_wrong_size_is_refused() -> None:
    with pytest.raises(InputError, match=r"a view must have shape \(8, 2\)"):
        RigidShapeEstimator(8, BASIS).add_view(np.zeros((7, 2)))


def test_a_view_with_an_infinite_coordinate_is_refused() -> None:
    view = np.zeros((8, 2))
    view[2, 0] = np.inf
    with pytest.raises(InputError, match="infinite"):
        RigidShapeEstimator(8, BASIS).add_view(view)


def test_rigidity_needs_a_finite_noise_threshold() -> None:
    shape = rigid_shape(_views(_object(), 4).tracks, BASIS)
    with pytest.raises(InputError, match="noise_px must be finite"):
        shape.is_rigid(float("nan"))
