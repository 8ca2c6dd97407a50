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

__all__ = ["non_rigidity", "rigid_focal"]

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

    def cost(log_f: float, h: np.ndarray) -> float:
        f = math.exp(log_f)
        return non_rigidity(h, np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]]))

    grid = np.linspace(math.log(lo), math.log(hi), _GRID)
    best = (math.inf, 0.0, 0)
    for k, h in enumerate(homographies):
        values = [cost(g, h) for g in grid]
        i = int(np.argmin(values))
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, _GRID - 1)]
        log_f, value = _golden(lambda x: cost(x, h), a, b)
        if values[i] < value:
            log_f, value = grid[i], values[i]
        if value < best[0]:
            best = (value, math.exp(log_f), k)
    return best[1], best[0], best[2]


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
