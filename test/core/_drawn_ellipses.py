"""Analytically drawn ellipses for the edge, curve and detector tests.

Each pixel is the area fraction of an analytic ellipse inside it (point
samples per pixel), so the true edge is the ellipse itself.
"""

from __future__ import annotations

import numpy as np

from invariant_recognition.conic import Ellipse, ellipse_to_matrix

__all__ = ["draw_filled_ellipses", "conic_distances"]


def draw_filled_ellipses(
    shape: tuple[int, int],
    ellipses: list[Ellipse],
    fg: float = 200.0,
    bg: float = 50.0,
    samples: int = 8,
    noise: float = 0.0,
    seed: int = 0,
) -> np.ndarray:
    """uint8 image: exact area coverage of each ellipse (painted in order over ``bg``)."""
    img = np.full(shape, bg, dtype=np.float64)
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    for e in ellipses:
        c = ellipse_to_matrix(e)
        r = e.a + 2
        x0, x1 = max(0, int(e.cx - r)), min(shape[1], int(e.cx + r) + 2)
        y0, y1 = max(0, int(e.cy - r)), min(shape[0], int(e.cy + r) + 2)
        xs = (np.arange(x0, x1)[:, None] + offsets[None, :]).ravel()
        ys = (np.arange(y0, y1)[:, None] + offsets[None, :]).ravel()
        gx, gy = np.meshgrid(xs, ys)
        q = c[0, 0] * gx * gx + 2 * c[0, 1] * gx * gy + c[1, 1] * gy * gy + 2 * c[0, 2] * gx + 2 * c[1, 2] * gy + c[2, 2]
        cover = (q < 0).reshape(y1 - y0, samples, x1 - x0, samples).mean(axis=(1, 3))
        img[y0:y1, x0:x1] = img[y0:y1, x0:x1] * (1 - cover) + fg * cover
    if noise:
        img += np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def conic_distances(ellipse: Ellipse, points: np.ndarray) -> np.ndarray:
    """First-order signed distance (px) of points to an ellipse (positive outside)."""
    c = ellipse_to_matrix(ellipse)
    hom = np.column_stack([points, np.ones(len(points))])
    q = np.einsum("ij,jk,ik->i", hom, c, hom)
    grad = 2 * (hom @ c)[:, :2]
    return q / np.linalg.norm(grad, axis=1)
