"""Depth Q b, change of basis, the extended inverse Gramian, symmetries and basis choice (Weinshall §2.3-2.4)."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.render.point_views import random_rotations, view_points
from invariant_recognition.shape import (
    Basis,
    affine_shape,
    basis_symmetry,
    cartesian_shape,
    change_basis,
    choose_basis,
    extended_inverse_gramian,
    gram_root,
    rigid_shape,
)

BASIS = Basis(0, 1, 2, 3)


def _inverse_gramian(points: np.ndarray, vectors: list[int], origin: int = 0) -> np.ndarray:
    A = points[vectors] - points[origin]
    return np.linalg.inv(A @ A.T)


def _views(points: np.ndarray, frames: int, seed: int = 2, distance: float = 4.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return view_points(points, random_rotations(rng, frames), distance, projection="weak_perspective").tracks


def _distances(points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(points[:, None] - points[None], axis=2)


def test_cartesian_shape_is_the_object_up_to_scale() -> None:
    """Q b from images alone: every inter-point distance in one ratio to the object's (Lemma 1)."""
    points = np.random.default_rng(1).uniform(0, 1, (10, 3))
    tracks = _views(points, 5)
    shape = cartesian_shape(rigid_shape(tracks, BASIS).B, affine_shape(tracks, BASIS).b)
    found, truth = _distances(shape.points), _distances(points)
    mask = truth > 0
    ratio = found[mask] / truth[mask]
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-8)
    assert not shape.nearest


def test_gram_root_is_upper_triangular_with_q_transpose_q_the_gramian() -> None:
    points = np.random.default_rng(5).uniform(0, 1, (4, 3))
    B = _inverse_gramian(points, [1, 2, 3])
    root = gram_root(B)
    assert np.allclose(np.tril(root.Q, -1), 0) and (np.diag(root.Q) > 0).all()
    np.testing.assert_allclose(root.Q.T @ root.Q, np.linalg.inv(B), rtol=1e-10)


def test_a_b_that_is_not_positive_definite_gets_the_nearest_root_flagged() -> None:
    B = np.diag([1.0, 0.5, -0.01])
    root = gram_root(B)
    assert root.nearest
    assert np.isfinite(root.Q).all() and (np.diag(root.Q) > 0).all()


def test_a_negative_definite_b_is_refused() -> None:
    with pytest.raises(InputError, match="no positive eigenvalue"):
        gram_root(-np.eye(3))


def test_an_asymmetric_b_is_refused() -> None:
    with pytest.raises(InputError, match="symmetric"):
        gram_root(np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]))


def test_a_b_with_nan_is_refused() -> None:
    with pytest.raises(InputError, match="finite 3x3"):
        gram_root(np.full((3, 3), np.nan))


def test_change_of_basis_matches_the_new_basis_computed_directly() -> None:
    points = np.random.default_rng(2).uniform(0, 1, (8, 3))
    tracks = _views(points, 4)
    B, b = rigid_shape(tracks, BASIS).B, affine_shape(tracks, BASIS).b
    D, d = change_basis(B, b, (4, 5, 6))
    direct = _inverse_gramian(points, [4, 5, 6])
    np.testing.assert_allclose(D / D[2, 2], direct / direct[2, 2], rtol=1e-7)
    np.testing.assert_allclose(d, affine_shape(tracks, Basis(0, 4, 5, 6)).b, atol=1e-8)


def test_change_to_a_coplanar_basis_is_refused() -> None:
    points = np.random.default_rng(2).uniform(0, 1, (6, 3))
    points[5] = points[0] + 0.3 * (points[1] - points[0]) + 0.7 * (points[2] - points[0])
    tracks = _views(points, 4)
    with pytest.raises(GeometryError, match="coplanar with the origin"):
        change_basis(rigid_shape(tracks, BASIS).B, affine_shape(tracks, BASIS).b, (1, 2, 5))


def test_change_of_basis_with_a_repeated_point_is_refused() -> None:
    with pytest.raises(InputError, match="three distinct indices"):
        change_basis(np.eye(3), np.eye(3), (1, 1, 2))


def test_extended_inverse_gramian_satisfies_eq_8_for_every_point() -> None:
    points = np.random.default_rng(7).uniform(0, 1, (9, 3))
    tracks = _views(points, 4)
    tilde = extended_inverse_gramian(rigid_shape(tracks, BASIS).B, affine_shape(tracks, BASIS).b[1:])
    assert tilde.shape == (8, 8) and np.linalg.matrix_rank(tilde, tol=1e-8 * np.abs(tilde).max()) == 3
    for view in _views(points, 5, seed=11):
        rel = view - view[0]
        x, y = rel[1:, 0], rel[1:, 1]
        scale = np.abs(tilde).max() * (x @ x + y @ y)
        assert abs(x @ tilde @ y) < 1e-8 * scale
        assert abs(x @ tilde @ x - y @ tilde @ y) < 1e-8 * scale


def test_symmetries_of_a_bilateral_basis_and_a_box() -> None:
    bilateral = np.array([[0, 0, 0], [1.0, 0.6, 0.3], [-1.0, 0.6, 0.3], [0, 1.1, -0.2]])
    found = basis_symmetry(_inverse_gramian(bilateral, [1, 2, 3]))
    assert found.bilateral and not found.box
    box = np.array([[0, 0, 0], [2.0, 0, 0], [0, 1.0, 0], [0, 0, 0.5]])
    found = basis_symmetry(_inverse_gramian(box, [1, 2, 3]))
    assert found.box and found.sides == pytest.approx((1.0, 0.5, 0.25))
    general = np.random.default_rng(3).uniform(0, 1, (4, 3))
    found = basis_symmetry(_inverse_gramian(general, [1, 2, 3]))
    assert not found.bilateral and not found.box and found.sides is None


def test_symmetry_of_a_zero_b_is_refused() -> None:
    with pytest.raises(InputError, match="B is zero"):
        basis_symmetry(np.zeros((3, 3)))


def test_chosen_basis_spans_a_larger_volume_than_most_others() -> None:
    rng = np.random.default_rng(4)
    points = rng.uniform(0, 1, (10, 3))
    points[[2, 5, 7]] = points[0] + rng.normal(scale=0.01, size=(3, 3))  # three points crowd the first
    basis = choose_basis(_views(points, 6))
    assert len(set(basis)) == 4 and not {0, 2, 5, 7} <= set(basis)
    A = points[list(basis.vectors)] - points[basis.origin]
    volumes = [abs(np.linalg.det(points[list(c[1:])] - points[c[0]])) for c in
               [tuple(rng.choice(10, 4, replace=False)) for _ in range(200)]]
    assert abs(np.linalg.det(A)) >= np.quantile(volumes, 0.9)


def test_greedy_choice_for_many_points_avoids_a_planar_cluster() -> None:
    rng = np.random.default_rng(6)
    points = np.concatenate([rng.uniform(0, 1, (40, 3)) * [1, 1, 0.001], [[0.5, 0.5, 1.0]]])  # a flat sheet and one apex
    basis = choose_basis(_views(points, 6))
    assert 40 in basis


def test_basis_choice_of_planar_tracks_is_refused() -> None:
    points = np.random.default_rng(6).uniform(0, 1, (8, 3)) * [1, 1, 0]
    with pytest.raises(GeometryError, match="do not span three dimensions"):
        choose_basis(_views(points, 6))


def test_basis_choice_with_too_few_visible_points_is_refused() -> None:
    tracks = _views(np.random.default_rng(6).uniform(0, 1, (6, 3)), 6)
    tracks[:3, :3] = np.nan
    with pytest.raises(GeometryError, match="3 points are seen"):
        choose_basis(tracks)
