"""A focal length that makes a plane homography rigid, for uncalibrated verification.

Without calibration a conic-pair hypothesis is verified projectively: any
image pair with the model's invariants passes, including pairs of unrelated
clutter ellipses.  A real view of a metric model is more than a projectivity:
with a pinhole camera of square pixels, zero skew and the principal point
at the image centre (``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]``),
``K^-1 H`` is a multiple of ``[r1, r2, t]`` with ``r1, r2`` orthonormal for
*some* focal length ``f``.  :func:`rigid_focal` finds the ``f`` (pixels) in
a range that makes the first two columns of ``K^-1 H`` closest to
orthonormal, measured by the non-rigidity ``(s1 - s2) / (s1 + s2)`` of their
singular values (0 for a rigid view); the recognizer then verifies the
hypothesis through the rigid pose at that ``f``, as it would with
calibration (the pose itself is not reported: ``f`` is a guess).

``f`` is searched on a logarithmic grid and polished by golden-section
search in ``log f``; non-rigidity is computed in closed form (two singular
values of a 3x2 matrix).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from ..errors import InputError

__all__ = ["non_rigidity", "rigid_focal", "grid_non_rigidities"]

_GRID = 24
_POLISH_STEPS = 20


def non_rigidity(H: np.ndarray, K: np.ndarray) -> float:
    """``(s1 - s2) / (s1 + s2)`` of the first two columns of ``K^-1 H`` (dimensionless, in [0, 1])."""
    a = np.linalg.solve(K, np.asarray(H, dtype=float))[:, :2]
    s = np.linalg.svd(a, compute_uv=False)
    total = float(s[0] + s[1])
    return float((s[0] - s[1]) / total) if total > 0 else 1.0


def rigid_focal(
    homographies: Sequence[np.ndarray],
    image_size: tuple[int, int],
    focal_range: tuple[float, float],
) -> tuple[float, float, int]:
    """``(f, non_rigidity, k)``: the focal length (px) and homography ``k`` that are most rigid.

    ``homographies``: plane (any metric unit) to undistorted pixels;
    ``image_size``: ``(width, height)`` px (the principal point is taken at
    its centre); ``focal_range``: ``(f_min, f_max)`` px searched.
    """
    lo, hi = focal_range
    if not (0 < lo < hi and math.isfinite(hi)):
        raise InputError(f"focal_range must be 0 < f_min < f_max (px), got {focal_range}")
    if not homographies:
        raise InputError("rigid_focal needs at least one homography")
    width, height = image_size
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    grid = np.linspace(math.log(lo), math.log(hi), _GRID)
    best = (math.inf, 0.0, 0)
    for k, h in enumerate(homographies):
        cost = _focal_cost(np.asarray(h, dtype=float), cx, cy)
        values = [cost(g) for g in grid]
        i = int(np.argmin(values))
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, _GRID - 1)]
        log_f, value = _golden(cost, a, b)
        if values[i] < value:
            log_f, value = grid[i], values[i]
        if value < best[0]:
            best = (value, math.exp(log_f), k)
    return best[1], best[0], best[2]


def grid_non_rigidities(
    homographies: np.ndarray,
    image_size: tuple[int, int],
    focal_range: tuple[float, float],
) -> np.ndarray:
    """Per homography, the least non-rigidity over the logarithmic grid of focal lengths :func:`rigid_focal` starts from.

    ``homographies``: ``(n, 3, 3)``, plane to undistorted pixels;
    ``image_size``: ``(width, height)`` px (principal point at its centre);
    ``focal_range``: ``(f_min, f_max)`` px.  An ``(n,)`` array in [0, 1]
    (1 where both singular values vanish), all homographies and grid
    points at once: a cheap ranking of many hypotheses, without the polish
    of :func:`rigid_focal` (which can only lower a value).
    """
    lo, hi = focal_range
    if not (0 < lo < hi and math.isfinite(hi)):
        raise InputError(f"focal_range must be 0 < f_min < f_max (px), got {focal_range}")
    h = np.asarray(homographies, dtype=float).reshape(-1, 3, 3)
    width, height = image_size
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    u = h[:, 0, :2] - cx * h[:, 2, :2]
    v = h[:, 1, :2] - cy * h[:, 2, :2]
    w = h[:, 2, :2]
    uu = np.stack([u[:, 0] * u[:, 0] + v[:, 0] * v[:, 0], u[:, 0] * u[:, 1] + v[:, 0] * v[:, 1],
                   u[:, 1] * u[:, 1] + v[:, 1] * v[:, 1]], axis=1)[:, :, None]
    ww = np.stack([w[:, 0] * w[:, 0], w[:, 0] * w[:, 1], w[:, 1] * w[:, 1]], axis=1)[:, :, None]
    inv2 = np.exp(-2.0 * np.linspace(math.log(lo), math.log(hi), _GRID))[None, None, :]
    g00, g01, g11 = (uu * inv2 + ww).transpose(1, 0, 2)  # each (n, grid)
    half = (g00 + g11) / 2
    root = np.sqrt(np.maximum(half * half - (g00 * g11 - g01 * g01), 0.0))
    s1, s2 = np.sqrt(half + root), np.sqrt(np.maximum(half - root, 0.0))
    total = s1 + s2
    with np.errstate(invalid="ignore", divide="ignore"):
        values = np.where(total > 0, (s1 - s2) / total, 1.0)
    return values.min(axis=1) if len(h) else np.zeros(0)


def _focal_cost(h: np.ndarray, cx: float, cy: float) -> Callable[[float], float]:
    """``log f -> non_rigidity(h, K(f))`` in closed form (principal point ``(cx, cy)``).

    The first two columns of ``K^-1 H`` are ``((u_j / f, v_j / f, w_j))``
    with ``u_j = h_0j - cx h_2j``, ``v_j = h_1j - cy h_2j``, ``w_j = h_2j``;
    their singular values are the square roots of the eigenvalues of the
    2x2 Gram matrix.
    """
    (u0, u1), (v0, v1), (w0, w1) = (h[0, :2] - cx * h[2, :2]).tolist(), (h[1, :2] - cy * h[2, :2]).tolist(), \
        h[2, :2].tolist()
    uu00, uu01, uu11 = u0 * u0 + v0 * v0, u0 * u1 + v0 * v1, u1 * u1 + v1 * v1
    ww00, ww01, ww11 = w0 * w0, w0 * w1, w1 * w1

    def cost(log_f: float) -> float:
        inv2 = math.exp(-2.0 * log_f)
        g00, g01, g11 = uu00 * inv2 + ww00, uu01 * inv2 + ww01, uu11 * inv2 + ww11
        half = (g00 + g11) / 2
        root = math.sqrt(max(half * half - (g00 * g11 - g01 * g01), 0.0))
        s1, s2 = math.sqrt(half + root), math.sqrt(max(half - root, 0.0))
        total = s1 + s2
        return (s1 - s2) / total if total > 0 else 1.0

    return cost


def _golden(fn: Callable[[float], float], a: float, b: float) -> tuple[float, float]:
    """Minimum of a unimodal ``fn`` on ``[a, b]`` by golden-section search."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = fn(c), fn(d)
    for _ in range(_POLISH_STEPS):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = fn(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = fn(d)
    return (c, fc) if fc < fd else (d, fd)
