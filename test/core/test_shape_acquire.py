"""Acquisition of a point-set model from tracks and its scores on other tracks (Weinshall §4.1, §4.2.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _point_views import weak_tracks

from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.shape import rigid_shape
from invariant_recognition.shape.acquire import acquire_point_set, score_point_set




def test_acquired_model_scores_zero_on_new_views_and_high_on_a_wrong_numbering() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (10, 3))
    spec = acquire_point_set(weak_tracks(points, 10, seed=2), "box", basis=[0, 1, 2, 3])
    assert spec.views == 10 and len(spec.b) == 10 and spec.residual_px < 1e-3
    truth = points[[1, 2, 3]] - points[0]
    B = np.linalg.inv(truth @ truth.T)
    np.testing.assert_allclose(spec.B, B / B[2, 2], rtol=1e-7, atol=1e-9)
    scores = score_point_set(spec, weak_tracks(points, 20, seed=3))
    assert max(s.f_B for s in scores) < 1e-8 and max(s.f_b for s in scores) < 1e-8
    assert all(s.points == 6 for s in scores)
    shuffled = weak_tracks(points, 20, seed=3)[:, [0, 4, 2, 3, 1, 5, 6, 7, 8, 9]]
    assert np.median([s.f_B for s in score_point_set(spec, shuffled)]) > 0.02


def test_unseen_basis_points_give_nan_and_track_numbering_is_kept() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (8, 3))
    tracks = weak_tracks(points, 8, seed=2)
    tracks[:, 6] = np.nan  # never seen: left out of the model
    tracks[:1, 7] = np.nan
    spec = acquire_point_set(tracks, "t", basis=[0, 1, 2, 3])
    assert list(spec.track_points) == [0, 1, 2, 3, 4, 5, 7]
    test = weak_tracks(points, 4, seed=5)
    test[1, 2] = np.nan
    scores = score_point_set(spec, test)
    assert math.isnan(scores[1].f_B) and scores[1].points == 0
    assert scores[0].points == 3 and scores[0].f_b < 1e-8


def test_a_chosen_basis_is_used_when_none_is_given() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (9, 3))
    spec = acquire_point_set(weak_tracks(points, 6, seed=2, noise_px=0.2), "auto")
    assert len(set(spec.basis)) == 4 and spec.residual_px == pytest.approx(0.2, rel=0.6)


def test_views_of_a_non_rigid_set_whose_b_is_not_positive_definite_are_refused() -> None:
    tracks = np.random.default_rng(0).uniform(0, 500, (6, 6, 2))  # unrelated random positions in every frame
    assert not rigid_shape(tracks, [0, 1, 2, 3]).positive_definite
    with pytest.raises(GeometryError, match="not positive definite: the 6 views do not fit one rigid basis"):
        acquire_point_set(tracks, "noise", basis=[0, 1, 2, 3])


def test_scoring_tracks_with_too_few_points_is_refused() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (8, 3))
    spec = acquire_point_set(weak_tracks(points, 5, seed=2), "t", basis=[0, 1, 2, 3])
    with pytest.raises(InputError, match="the tracks hold 6 points, the model numbers up to 7"):
        score_point_set(spec, weak_tracks(points[:6], 3, seed=3))
