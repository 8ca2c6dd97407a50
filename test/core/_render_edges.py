"""Sub-pixel edge measurement along curve normals, for the renderer's tests.

The image is smoothed with a Gaussian (sigma 1 px: symmetric, so it moves a
straight edge by nothing and a curved one by about sigma^2 / 2R toward its
centre of curvature, 0.01 px at R = 40 px) and sampled along a normal by
exact bilinear interpolation (numpy, float64).  The edge is the maximum of
the profile's derivative: found on a 0.05 px grid, then refined by a
parabola through the derivative one pixel either side of it and at it (the
classic three-point gradient-maximum interpolation, on a peak that is
smooth at that scale).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["edge_offsets", "conic_normals"]

_STEP = 0.05
_HALF = 3.0
_SMOOTH_SIGMA = 1.0


def conic_normals(conic: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Unit normals (gradient of ``x^T C x``) at ``points`` ``(n, 2)``."""
    hom = np.column_stack([points, np.ones(len(points))])
    grad = 2 * (hom @ conic)[:, :2]
    return grad / np.linalg.norm(grad, axis=1, keepdims=True)


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h, w = img.shape
    x = np.clip(x, 0, w - 1.000001)
    y = np.clip(y, 0, h - 1.000001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def edge_offsets(image: np.ndarray, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Signed distance (px, along ``normals``) from each point to the image edge near it."""
    img = image.astype(np.float64)
    if img.ndim == 3:
        img = img.mean(axis=2)
    img = cv2.GaussianBlur(img, (0, 0), _SMOOTH_SIGMA)
    s = np.arange(-_HALF, _HALF + _STEP / 2, _STEP)

    def deriv(offsets: np.ndarray) -> np.ndarray:
        # Central difference over +-0.5 px: |dI/ds| at each offset.
        ahead = offsets[..., None] + np.array([-0.5, 0.5])
        xs = points[:, 0:1, None] + ahead * normals[:, 0:1, None]
        ys = points[:, 1:2, None] + ahead * normals[:, 1:2, None]
        vals = _bilinear(img, xs, ys)
        return np.abs(vals[..., 1] - vals[..., 0])

    grid = np.broadcast_to(s, (len(points), len(s)))
    peak = s[np.argmax(deriv(grid), axis=1)]
    g = deriv(peak[:, None] + np.array([-1.0, 0.0, 1.0]))
    denom = g[:, 0] - 2 * g[:, 1] + g[:, 2]
    frac = np.where(np.abs(denom) > 1e-12, 0.5 * (g[:, 0] - g[:, 2]) / denom, 0.0)
    return peak + np.clip(frac, -1.0, 1.0)
