"""Model-based invariant functions f_B, f_b and the composite F (Weinshall Eq. 9-11)."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.errors import InputError
from invariant_recognition.render.point_views import random_rotations, view_points
from invariant_recognition.shape import Basis, affine_shape, basis_coordinates, composite, f_B, f_b, rigid_shape
from invariant_recognition.shape.functions import (CHI2_2DOF_999, affine_statistic, rigid_check_forms, rigid_forms,
                                                   rigid_statistic, rigid_values, rigid_variance)

BASIS = Basis(0, 1, 2, 3)


def _views(points: np.ndarray, frames: int, seed: int, **kwargs) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return view_points(points, random_rotations(rng, frames), kwargs.pop("distance", 4.0), rng=rng,
                       **{"projection": "weak_perspective", **kwargs}).tracks


def _xy(tracks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rel = tracks - tracks[:, :1]
    return rel[:, 1:4, 0], rel[:, 1:4, 1]


def test_f_b_upper_is_zero_on_new_views_of_its_model_and_not_on_another_object() -> None:
    model = np.random.default_rng(1).uniform(0, 1, (5, 3))
    B = rigid_shape(_views(model, 5, seed=2), BASIS).B
    x, y = _xy(_views(model, 500, seed=3))
    np.testing.assert_allclose(f_B(B, x, y), 0, atol=1e-9)
    other = np.random.default_rng(8).uniform(0, 1, (5, 3))
    xo, yo = _xy(_views(other, 500, seed=3))
    assert np.median(f_B(B, xo, yo)) > 0.05


def test_f_b_upper_does_not_depend_on_the_image_scale() -> None:
    model = np.random.default_rng(1).uniform(0, 1, (5, 3))
    B = rigid_shape(_views(model, 5, seed=2), BASIS).B
    other = np.random.default_rng(8).uniform(0, 1, (5, 3))
    x, y = _xy(_views(other, 3, seed=5))
    assert f_B(B, 3 * x, 3 * y) == pytest.approx(f_B(B, x, y), rel=1e-12)
    assert f_B(7 * B, x, y) == pytest.approx(f_B(B, x, y), rel=1e-12)


def test_f_b_lower_is_zero_for_the_fifth_point_of_its_model_under_any_affine_camera() -> None:
    model = np.random.default_rng(1).uniform(0, 1, (5, 3))
    b = affine_shape(_views(model, 3, seed=2), BASIS).b[4]
    tracks = _views(model, 100, seed=4)
    rel = tracks - tracks[:, :1]
    x, y = _xy(tracks)
    np.testing.assert_allclose(f_b(b, x, y, rel[:, 4]), 0, atol=1e-9)
    moved = rel[:, 4] + [5.0, -3.0]
    assert (f_b(b, x, y, moved) > 1e-3).all()


def test_one_view_gives_a_scalar() -> None:
    model = np.random.default_rng(1).uniform(0, 1, (5, 3))
    tracks = _views(model, 4, seed=2)
    B = rigid_shape(tracks, BASIS).B
    x, y = basis_coordinates(tracks[0], BASIS)
    assert np.ndim(f_B(B, x, y)) == 0 and f_B(B, x, y) == pytest.approx(0, abs=1e-9)


def test_basis_coordinates_of_a_view_missing_a_basis_point_are_none() -> None:
    view = np.zeros((5, 2))
    view[2] = np.nan
    assert basis_coordinates(view, BASIS) is None


def test_composite_names_the_best_model_below_the_threshold() -> None:
    assert composite([0.4, 0.01, 0.02], 0.3) == 1
    assert composite([0.4, 0.5], 0.3) is None
    assert composite([np.nan, 0.2], 0.3) == 1
    assert composite([np.nan], 0.3) is None
    assert composite([], 0.3) is None


def test_composite_over_models_recognises_each_model_from_noisy_views() -> None:
    """Eq. 11 over six random models at 0.5 px noise, threshold 0.03: each model's views name it."""
    models = [np.random.default_rng(s).uniform(0, 1, (4, 3)) for s in range(6)]
    Bs = [rigid_shape(_views(m, 20, seed=10 + s), BASIS).B for s, m in enumerate(models)]
    hits = 0
    for s, model in enumerate(models):
        x, y = _xy(_views(model, 50, seed=100 + s, noise_px=0.5))
        values = np.stack([f_B(B, x, y) for B in Bs], axis=1)
        hits += sum(composite(row, 0.03) == s for row in values)
    assert hits >= 0.8 * 300


def _exact(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact unit-norm ``B`` and affine shapes ``b`` of ``points`` on basis 0-3."""
    rel = points - points[0]
    A = rel[1:4]
    B = np.linalg.inv(A @ A.T)
    return B / np.linalg.norm(B, 2), np.linalg.solve(A.T, rel.T).T


def test_the_rigid_statistic_of_noisy_views_of_the_model_is_chi_square_with_two_degrees() -> None:
    points = np.array([[0, 0, 0], [1, 0, 0], [0.2, 1, 0], [0.1, 0.3, 1.0]])
    unit_B, _ = _exact(points)
    noise = 0.2  # px, small against the 200 px image of the object: first order holds
    x, y = _xy(_views(points, 20000, seed=7, noise_px=noise))
    statistic = rigid_statistic(unit_B, x, y, noise)
    assert abs(statistic.mean() - 2.0) < 0.1  # the mean of chi-square(2)
    assert abs(np.mean(statistic > CHI2_2DOF_999) - 1e-3) < 1e-3
    exact_x, exact_y = _xy(_views(points, 20000, seed=7))  # the same rotations without noise
    predicted = 3 * np.sqrt(2 / np.pi) * noise * np.sqrt(rigid_variance(unit_B, exact_x, exact_y))
    predicted /= np.linalg.norm(exact_x, axis=1) * np.linalg.norm(exact_y, axis=1)
    assert f_B(unit_B, x, y).mean() == pytest.approx(predicted.mean(), rel=0.05)  # E f_B to first order


def test_the_affine_statistic_of_noisy_views_of_the_model_is_chi_square_with_two_degrees() -> None:
    points = np.random.default_rng(4).uniform(0, 1, (6, 3))
    _, b = _exact(points)
    noise = 1.5
    tracks = _views(points, 20000, seed=8, noise_px=noise)
    x, y = _xy(tracks)
    rel = tracks - tracks[:, :1]
    for p in (4, 5):
        statistic = affine_statistic(b[p], x, y, rel[:, p], noise)  # linear in the image: exact at any noise
        assert abs(statistic.mean() - 2.0) < 0.06
        assert abs(np.mean(statistic > CHI2_2DOF_999) - 1e-3) < 1e-3


def test_the_forms_give_f_b_upper_and_its_statistic_of_many_models_at_once() -> None:
    rng = np.random.default_rng(12)
    units = []
    for _ in range(6):
        unit_B, _ = _exact(rng.uniform(0, 1, (4, 3)))
        units.append(unit_B)
    stack = np.stack(units)
    x, y = _xy(_views(rng.uniform(0, 1, (4, 3)), 6, seed=13, noise_px=0.5))
    forms = rigid_forms(stack)
    values, statistics = rigid_check_forms(forms, x, y, 0.5)  # one model per view
    np.testing.assert_allclose(values, rigid_values(stack, x, y), rtol=1e-12)
    np.testing.assert_allclose(statistics, rigid_statistic(stack, x, y, 0.5), rtol=1e-10)
    values, statistics = rigid_check_forms(forms, x[:1], y[:1], 0.5)  # one view against every model
    np.testing.assert_allclose(values, rigid_values(stack, np.repeat(x[:1], 6, 0), np.repeat(y[:1], 6, 0)), rtol=1e-12)
    np.testing.assert_allclose(statistics, rigid_statistic(stack, np.repeat(x[:1], 6, 0), np.repeat(y[:1], 6, 0), 0.5),
                               rtol=1e-10)


def test_a_zero_b_matrix_is_refused() -> None:
    with pytest.raises(InputError, match="non-zero 3x3"):
        f_B(np.zeros((3, 3)), np.ones(3), np.ones(3))


def test_x_and_y_of_different_shapes_are_refused() -> None:
    with pytest.raises(InputError, match="x and y must both have shape"):
        f_B(np.eye(3), np.ones(3), np.ones((2, 3)))


def test_nan_coordinates_are_refused() -> None:
    with pytest.raises(InputError, match="finite"):
        f_B(np.eye(3), np.array([1.0, np.nan, 0]), np.ones(3))


def test_a_zero_affine_shape_is_refused() -> None:
    with pytest.raises(InputError, match="non-zero 3-vector"):
        f_b(np.zeros(3), np.ones(3), np.ones(3), np.ones(2))


def test_a_fifth_point_per_view_mismatch_is_refused() -> None:
    with pytest.raises(InputError, match="one \\(x, y\\) per view"):
        f_b(np.ones(3), np.ones((4, 3)), np.ones((4, 3)), np.ones((3, 2)))


def test_a_non_positive_threshold_is_refused() -> None:
    with pytest.raises(InputError, match="threshold must be finite and > 0"):
        composite([0.1], 0.0)
