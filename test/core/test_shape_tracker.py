"""Feature tracking through rendered image streams, and acquisition from what it tracks."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.errors import InputError
from invariant_recognition.render.point_views import draw_points, turntable, view_points
from invariant_recognition.shape import cartesian_shape
from invariant_recognition.shape.acquire import acquire_point_set
from invariant_recognition.shape.factorization import aligned_rms, factorize
from invariant_recognition.shape.tracker import FeatureTracker, TrackerParams

CUBE = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
OBJECT = np.concatenate([CUBE, [[0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5], [0.5, 0.5, 1.0]]])


def _stream(frames: int = 30, distance: float = 6.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    views = view_points(OBJECT, turntable(frames, 2.0, tilt_deg=20), distance, focal_px=1000.0)
    tracker = FeatureTracker(TrackerParams(max_features=20, quality=0.1))
    for positions in views.tracks:
        tracker.track(draw_points(positions, noise=1.0, rng=rng))
    return views, tracker


def _matched(views, tracks: np.ndarray) -> np.ndarray:
    """For each tracked id, the object point it started on (by its first position)."""
    first = np.nan_to_num(tracks[0], nan=1e9)
    return np.linalg.norm(first[:, None] - views.tracks[0][None], axis=2).argmin(axis=1)


def test_tracks_follow_the_marks_with_stable_ids() -> None:
    views, tracker = _stream()
    ids, tracks = tracker.tracks()
    assert tracker.frames == 30 and len(ids) >= 12
    whole = ~np.isnan(tracks[..., 0]).any(axis=0)
    assert whole.sum() >= 10  # two marks pass within 7 px of each other and are lost there
    truth = views.tracks[:, _matched(views, tracks)]
    errors = np.linalg.norm(tracks[:, whole] - truth[:, whole], axis=2)
    assert errors.max() < 0.3
    assert len(set(_matched(views, tracks)[whole])) == whole.sum()  # one id per mark


def test_a_model_acquired_from_tracked_images_is_as_good_as_from_the_true_positions() -> None:
    """Perspective at 6 object sizes: tracking adds under 0.005 (object units) to the shape error of the exact
    projections, which is weak perspective's own; Tomasi-Kanade on the same tracks does no better."""
    views, tracker = _stream(frames=40)
    _, tracks = tracker.tracks()
    whole = np.flatnonzero(~np.isnan(tracks[..., 0]).any(axis=0))
    marks = _matched(views, tracks)[whole]
    errors = []
    for observed in (tracks[:, whole], views.tracks[:, marks]):
        spec = acquire_point_set(observed, "cube")
        errors.append(aligned_rms(cartesian_shape(spec.B, spec.b).points, OBJECT[marks][spec.track_points]))
    tracked, exact = errors
    assert abs(tracked - exact) < 0.005
    assert tracked <= 1.02 * aligned_rms(factorize(tracks[:, whole]).points, OBJECT[marks])


def test_a_frame_of_another_size_is_refused() -> None:
    tracker = FeatureTracker()
    tracker.track(draw_points(np.array([[50.0, 50.0]])))
    with pytest.raises(InputError, match="frame size changed"):
        tracker.track(np.zeros((100, 100), dtype=np.uint8))


def test_a_colour_frame_is_refused() -> None:
    with pytest.raises(InputError, match="uint8 grey images"):
        FeatureTracker().track(np.zeros((48, 64, 3), dtype=np.uint8))


def test_bad_tracker_parameters_are_refused() -> None:
    with pytest.raises(InputError, match="max_features must be an integer"):
        TrackerParams(max_features=2)


def test_a_tracker_without_history_keeps_only_the_last_frame() -> None:
    tracker = FeatureTracker(keep_history=False)
    for k in range(3):
        frame = tracker.track(draw_points(np.array([[100.0 + k, 120.0], [300.0, 200.0 + k]])))
    assert tracker.frames == 3 and len(frame.ids) >= 2
    with pytest.raises(InputError, match="keeps no history"):
        tracker.tracks()


def test_a_reset_tracker_takes_a_frame_of_another_size() -> None:
    tracker = FeatureTracker()
    tracker.track(draw_points(np.array([[50.0, 50.0]])))
    tracker.reset()
    tracker.track(np.zeros((100, 100), dtype=np.uint8))
    assert tracker.frames == 1 and tracker.tracks()[1].shape[0] == 1
