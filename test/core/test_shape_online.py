"""Frame-by-frame learning of a point-set model from features with track ids."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.render.point_views import random_rotations, view_points
from invariant_recognition.shape.factorization import aligned_rms
from invariant_recognition.shape.online import OnlineShape


def _frames(points: np.ndarray, count: int, seed: int = 2, noise_px: float = 0.0):
    rng = np.random.default_rng(seed)
    tracks = view_points(points, random_rotations(rng, count), 4.0, projection="weak_perspective", noise_px=noise_px,
                         rng=rng).tracks
    ids = np.arange(100, 100 + len(points))  # track ids are not indices
    return [(ids, view) for view in tracks]


def test_after_the_warm_up_every_frame_refines_the_shape() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (9, 3))
    learner = OnlineShape(warmup_frames=5)
    states = [learner.add(ids, view) for ids, view in _frames(points, 12)]
    assert [s.phase for s in states[:4]] == ["warmup"] * 4 and states[4].phase == "learning"
    final = states[-1]
    assert final.rigid is not None and final.rigid.views == 12 and not final.nearest
    assert list(final.ids) == list(range(100, 109))
    assert aligned_rms(final.shape, points) < 1e-8


def test_given_basis_ids_are_used_and_the_model_carries_track_ids() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (8, 3))
    learner = OnlineShape(warmup_frames=4, basis_ids=(103, 100, 105, 107))
    for ids, view in _frames(points, 8, noise_px=0.2):
        learner.add(ids, view)
    spec = learner.spec("learned")
    assert [int(spec.track_points[p]) for p in spec.basis] == [103, 100, 105, 107]
    assert spec.views == 8 and spec.residual_px == pytest.approx(0.2, rel=0.8)


def test_features_that_appear_late_are_not_part_of_the_model() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (8, 3))
    frames = _frames(points, 8)
    learner = OnlineShape(warmup_frames=4)
    for k, (ids, view) in enumerate(frames):
        if k < 4:
            ids, view = ids[:7], view[:7]  # the eighth feature shows up after the warm-up
        state = learner.add(ids, view)
    assert len(state.ids) == 7


def test_a_warm_up_with_too_few_steady_features_starts_again() -> None:
    learner = OnlineShape(warmup_frames=3)
    rng = np.random.default_rng(0)
    learner.add(np.arange(6), rng.uniform(0, 100, (6, 2)))
    learner.add(np.arange(6, 12), rng.uniform(0, 100, (6, 2)))
    with pytest.raises(GeometryError, match="0 features are seen in 90% of the first 3 frames"):
        learner.add(np.arange(12, 18), rng.uniform(0, 100, (6, 2)))
    assert learner.state().phase == "warmup" and learner.state().frames == 0


def test_basis_ids_missing_from_the_warm_up_are_refused() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (6, 3))
    learner = OnlineShape(warmup_frames=3, basis_ids=(100, 101, 102, 999))
    with pytest.raises(GeometryError, match=r"basis ids \[999\] are not among the features"):
        for ids, view in _frames(points, 3):
            learner.add(ids, view)


def test_no_model_before_b_is_solvable() -> None:
    with pytest.raises(GeometryError, match="no model yet"):
        OnlineShape().spec("x")


def test_a_frame_with_nan_is_refused() -> None:
    with pytest.raises(InputError, match="one finite"):
        OnlineShape().add(np.arange(3), np.full((3, 2), np.nan))
