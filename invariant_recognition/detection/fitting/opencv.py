"""OpenCV's ellipse fits as methods of :data:`~.methods.FIT_METHODS` (ellipse output, one point set)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from ...conic import Ellipse, ellipse_to_matrix
from ...errors import GeometryError

__all__ = ["fit_ams", "fit_direct_cv"]


def fit_ams(pts: np.ndarray) -> np.ndarray:
    """``cv2.fitEllipseAMS`` (Taubin-type) of (n, 2) px ``pts``: a conic matrix at unit Frobenius norm."""
    return _rotated_rect_to_matrix(cv2.fitEllipseAMS(pts.astype(np.float32).reshape(-1, 1, 2)))


def fit_direct_cv(pts: np.ndarray) -> np.ndarray:
    """``cv2.fitEllipseDirect`` (Halir-Flusser) of (n, 2) px ``pts``: a conic matrix at unit Frobenius norm."""
    return _rotated_rect_to_matrix(cv2.fitEllipseDirect(pts.astype(np.float32).reshape(-1, 1, 2)))


def _rotated_rect_to_matrix(rect: tuple) -> np.ndarray:
    """Conic matrix of an OpenCV RotatedRect ``((cx, cy), (w, h), angle_deg)``."""
    (cx, cy), (w, h), angle = rect
    if not (np.isfinite(w) and np.isfinite(h) and w > 0 and h > 0):
        raise GeometryError(f"ellipse fit failed (axes {w}, {h})")
    return ellipse_to_matrix(Ellipse(float(cx), float(cy), w / 2.0, h / 2.0, math.radians(angle)))

