"""Weak-perspective views of point sets, for the shape tests."""

from __future__ import annotations

import numpy as np

from invariant_recognition.render.point_views import random_rotations, view_points


def weak_tracks(points: np.ndarray, frames: int, seed: int, noise_px: float = 0.0, distance: float = 4.0) -> np.ndarray:
    """``frames`` random weak-perspective views of ``points`` (focal 800 px), ``(frames, points, 2)``."""
    rng = np.random.default_rng(seed)
    return view_points(points, random_rotations(rng, frames), distance, projection="weak_perspective", noise_px=noise_px,
                       rng=rng).tracks
