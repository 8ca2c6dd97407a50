"""Views of 3-D point sets with exact ground truth: the test sequences of Weinshall §4.2.1.

A point set seen by a camera at ``distance`` from its centroid (in the
set's units), rotated by ``rotation``: under ``perspective`` projection a
point ``P`` goes to ``focal_px * (X, Y) / Z + principal`` with
``(X, Y, Z) = R (P - centroid) + (0, 0, distance)``; under
``weak_perspective`` every point shares the centroid's depth, so the image is
``focal_px / distance * (X, Y) + principal``.  Noise is Gaussian, per
coordinate, in pixels.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import InputError
from .camera_pose import quaternion_to_rotation

__all__ = ["PointViews", "random_rotations", "view_points", "draw_points", "turntable"]

#: Projection models :func:`view_points` renders.
POINT_PROJECTIONS = ("perspective", "weak_perspective")


class PointViews(NamedTuple):
    """``tracks``: ``(frames, points, 2)`` image positions in pixels; ``rotations``: ``(frames, 3, 3)``
    the rotation of each view; ``points``: ``(points, 3)`` the 3-D set."""

    tracks: np.ndarray
    rotations: np.ndarray
    points: np.ndarray


def random_rotations(rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` rotations drawn uniformly over SO(3) (normalised Gaussian quaternions), ``(count, 3, 3)``."""
    q = rng.normal(size=(count, 4))  # (w, x, y, z)
    return np.array([quaternion_to_rotation(np.roll(row, -1)) for row in q]).reshape(count, 3, 3)


def view_points(points: np.ndarray, rotations: np.ndarray, distance: float, focal_px: float = 800.0,
                principal: tuple[float, float] = (320.0, 240.0), projection: str = "perspective",
                noise_px: float = 0.0, rng: np.random.Generator | None = None) -> PointViews:
    """Images of ``points`` ``(n, 3)`` under each of ``rotations`` ``(frames, 3, 3)``.

    Raises InputError on bad shapes, a projection not in
    :data:`POINT_PROJECTIONS`, a point at or behind the camera, or noise
    without a generator.
    """
    cloud = np.asarray(points, dtype=np.float64)
    turns = np.asarray(rotations, dtype=np.float64)
    if cloud.ndim != 2 or cloud.shape[1] != 3 or turns.ndim != 3 or turns.shape[1:] != (3, 3):
        raise InputError(f"points must be (n, 3) and rotations (frames, 3, 3), got {cloud.shape} and {turns.shape}")
    if projection not in POINT_PROJECTIONS:
        raise InputError(f"unknown projection {projection!r}; known: {', '.join(POINT_PROJECTIONS)}")
    if noise_px > 0 and rng is None:
        raise InputError("noise needs a random generator")
    camera = np.einsum("fij,nj->fni", turns, cloud - cloud.mean(axis=0))
    camera[..., 2] += distance
    if projection == "perspective":
        if not (camera[..., 2] > 0).all():
            raise InputError(f"at distance {distance} a point is at or behind the camera")
        image = focal_px * camera[..., :2] / camera[..., 2:3]
    else:
        image = focal_px / distance * camera[..., :2]
    image = image + np.asarray(principal, dtype=np.float64)
    if noise_px > 0:
        image = image + rng.normal(scale=noise_px, size=image.shape)  # type: ignore[union-attr]
    return PointViews(image, turns, cloud)


def turntable(frames: int, degrees_per_frame: float = 3.0, tilt_deg: float = 25.0) -> np.ndarray:
    """Rotations of an object turning about its vertical axis in front of a camera tilted by ``tilt_deg``, ``(frames, 3, 3)``."""
    tilt = np.radians(tilt_deg)
    tilt_matrix = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    out = []
    for k in range(frames):
        a = np.radians(degrees_per_frame * k)
        spin = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        out.append(tilt_matrix @ spin)
    return np.stack(out)


def draw_points(positions: np.ndarray, size: tuple[int, int] = (480, 640), sigma_px: float = 3.0,
                contrast: float = 160.0, noise: float = 0.0, rng: np.random.Generator | None = None) -> np.ndarray:
    """A grey uint8 image ``size`` (h, w) with a saddle mark centred on each of ``positions`` ``(n, 2)``.

    A mark is ``-contrast * u v / sigma^2 * exp(-(u^2 + v^2) / (2 sigma^2))`` around grey 128 (``u``,
    ``v``: offsets from its centre): a Gaussian-windowed checker whose one corner (of the Shi-Tomasi kind)
    is its centre.  NaN positions are not drawn.  ``noise``: Gaussian grey-level sigma.
    """
    h, w = size
    image = np.full(size, 128.0)
    reach = int(np.ceil(4 * sigma_px))
    for x, y in np.asarray(positions, dtype=np.float64):
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        x0, x1 = max(int(x) - reach, 0), min(int(x) + reach + 2, w)
        y0, y1 = max(int(y) - reach, 0), min(int(y) + reach + 2, h)
        if x0 >= x1 or y0 >= y1:
            continue
        u = np.arange(x0, x1)[None, :] - x
        v = np.arange(y0, y1)[:, None] - y
        image[y0:y1, x0:x1] -= contrast * u * v / sigma_px**2 * np.exp(-(u * u + v * v) / (2 * sigma_px**2))
    if noise > 0:
        if rng is None:
            raise InputError("noise needs a random generator")
        image = image + rng.normal(scale=noise, size=image.shape)
    return np.clip(np.round(image), 0, 255).astype(np.uint8)
