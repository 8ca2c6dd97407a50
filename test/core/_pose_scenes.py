"""Synthetic pose scenes for the pose tests.

A scene is a camera matrix, a random plane pose (slant, tilt and spin drawn
uniformly, distance along the optical axis in a range) and the exact image
conics ``transform_conic(C_plane, homography_from_pose(K, R, t, scale))``.
Noisy image conics come from points sampled on the exact image ellipse,
perturbed by Gaussian pixel noise and refitted with ``cv2.fitEllipseAMS``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse, sample_ellipse

__all__ = ["K", "MM", "random_pose", "noisy_conic", "angle_deg"]


#: 640x480 camera, 800 px focal length.
K = np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]])
#: Metres per model unit for models written in millimetres.
MM = 0.001


def random_pose(
    rng: np.random.Generator, max_slant_deg: float = 75.0, distance: tuple[float, float] = (0.2, 3.0)
) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)``: plane Z axis away from the camera at a slant in ``[0, max_slant_deg]``.

    The plane origin lies near the optical axis (within 5 % of its depth
    sideways) at a depth drawn from ``distance`` (metres).
    """
    slant = math.radians(rng.uniform(0.0, max_slant_deg))
    tilt = rng.uniform(-math.pi, math.pi)
    spin = rng.uniform(-math.pi, math.pi)
    normal = np.array([math.sin(slant) * math.cos(tilt), math.sin(slant) * math.sin(tilt), math.cos(slant)])
    side = np.cross(normal, [0.0, 0.0, 1.0])
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-9 else np.array([1.0, 0.0, 0.0])
    x_axis = math.cos(spin) * side + math.sin(spin) * np.cross(normal, side)
    rot = np.column_stack([x_axis, np.cross(normal, x_axis), normal])
    depth = rng.uniform(*distance)
    trans = np.array([rng.uniform(-0.05, 0.05) * depth, rng.uniform(-0.05, 0.05) * depth, depth])
    return rot, trans


def noisy_conic(conic: np.ndarray, sigma_px: float, rng: np.random.Generator, count: int = 200) -> np.ndarray:
    """``conic`` refitted by ``cv2.fitEllipseAMS`` to ``count`` of its points with pixel noise ``sigma_px``."""
    points = sample_ellipse(matrix_to_ellipse(conic), count) + rng.normal(0.0, sigma_px, (count, 2))
    (cx, cy), (width, height), angle = cv2.fitEllipseAMS(points.astype(np.float32))
    return ellipse_to_matrix(Ellipse(cx, cy, width / 2, height / 2, math.radians(angle)))


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle in degrees between two unit vectors, accurate near zero."""
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b))))
