"""Alignment without transformation (§5.1) and affine shape from one view plus normal flow (§2.2.1)."""

from __future__ import annotations

import numpy as np
import pytest
from _point_views import weak_tracks

from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.shape import Basis, affine_shape, rigid_shape
from invariant_recognition.shape.alignment import affine_shape_from_flow, align_points, predict_fourth

BASIS = Basis(0, 1, 2, 3)


def test_the_third_basis_point_is_one_of_the_two_predictions_in_every_view() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (4, 3))
    B = rigid_shape(weak_tracks(points, 5, seed=2), BASIS).B
    for view in weak_tracks(points, 20, seed=3):
        predictions = predict_fourth(B, view[0], view[1], view[2])
        assert np.min(np.linalg.norm(predictions - view[3], axis=1)) < 1e-7


def test_alignment_finds_the_model_among_clutter_with_its_correspondences() -> None:
    rng = np.random.default_rng(5)
    points = rng.uniform(0, 1, (8, 3))
    tracks = weak_tracks(points, 6, seed=2)
    B, b = rigid_shape(tracks, BASIS).B, affine_shape(tracks, BASIS).b
    view = weak_tracks(points, 1, seed=9, noise_px=0.2)[0]
    image = np.concatenate([view, rng.uniform(100, 540, (5, 2))])
    order = rng.permutation(len(image))
    where = np.argsort(order)
    best = align_points(B, b, BASIS, image[order], tolerance_px=2.0, min_matches=3)[0]
    assert best.basis == tuple(int(where[p]) for p in range(4))
    truth = {(p, int(where[p])) for p in range(4, 8)}
    assert set(best.matches) <= truth and len(best.matches) >= 3  # an extrapolated point can miss by over 2 px


def test_alignment_of_an_exact_view_matches_every_point_on_its_prediction() -> None:
    points = np.random.default_rng(5).uniform(0, 1, (8, 3))
    tracks = weak_tracks(points, 6, seed=2)
    B, b = rigid_shape(tracks, BASIS).B, affine_shape(tracks, BASIS).b
    view = weak_tracks(points, 1, seed=9)[0]
    best = align_points(B, b, BASIS, view, tolerance_px=0.5, min_matches=4)[0]
    assert best.basis == (0, 1, 2, 3) and best.matches == tuple((p, p) for p in range(4, 8))
    assert best.residual_px < 1e-6


def test_alignment_refuses_a_non_positive_tolerance() -> None:
    with pytest.raises(InputError, match="tolerance_px must be finite and > 0"):
        align_points(np.eye(3), np.zeros((5, 3)), BASIS, np.zeros((5, 2)), 0.0)


def test_prediction_needs_b33() -> None:
    with pytest.raises(GeometryError, match="B33 is zero"):
        predict_fourth(np.diag([1.0, 1.0, 0.0]), np.zeros(2), np.ones(2), np.array([2.0, 0.0]))


def test_one_view_and_horizontal_normal_flow_give_b() -> None:
    """Disparity along x between two weak-perspective views: the x component of the motion is the normal flow."""
    points = np.random.default_rng(1).uniform(0, 1, (5, 3))
    first, second = weak_tracks(points, 2, seed=4)
    b = affine_shape_from_flow(first, second[:, 0] - first[:, 0], (1.0, 0.0))
    rel = points - points[0]
    np.testing.assert_allclose(b, np.linalg.solve(rel[1:4].T, rel[4]), atol=1e-9)


def test_flow_that_is_no_motion_is_refused() -> None:
    view = weak_tracks(np.random.default_rng(1).uniform(0, 1, (5, 3)), 1, seed=4)[0]
    with pytest.raises(GeometryError, match="no third independent equation"):
        affine_shape_from_flow(view, np.zeros(5), (1.0, 0.0))


def test_flow_of_the_wrong_shape_is_refused() -> None:
    with pytest.raises(InputError, match=r"flow \(5,\)"):
        affine_shape_from_flow(np.zeros((5, 2)), np.zeros(4), (1.0, 0.0))


def test_a_zero_flow_direction_is_refused() -> None:
    with pytest.raises(InputError, match="must not be zero"):
        affine_shape_from_flow(np.zeros((5, 2)), np.zeros(5), (0.0, 0.0))
