"""Model-based invariant functions of a view (Weinshall §3.2, Eq. 9-11).

For one model, ``f_B`` (rigid, Eq. 9) and ``f_b`` (affine, Eq. 10) are zero
for every weak-perspective view of that model and grow as a view departs
from it; both are normalised so that they do not depend on the image scale.
``x`` and ``y`` are the image coordinates of the three basis points relative
to the origin's image; ``‖B‖`` is the spectral norm.  The composite ``F``
(Eq. 11) names the model whose function is smallest and below a threshold.

Image noise (Gaussian, ``sigma`` px per coordinate, independent per point)
is propagated to first order: for a view of the model itself the two terms
of Eq. 9's numerator, ``R = x'By`` and ``D = x'Bx - y'By``, are uncorrelated,
zero-mean, with ``var D = 4 var R`` and ``var R = sigma^2 (g(x) + g(y))``,
``g(v) = |Bv|^2 + (1'Bv)^2`` (the relative coordinates share the origin's
noise); so ``(R^2 + D^2 / 4) / var R`` is chi-square with two degrees of
freedom (:func:`rigid_statistic`).  The residual of the fifth point,
``e = p - (b.x, b.y)``, is linear in the image points: each coordinate has
variance ``sigma^2 (1 + |b|^2 + (1 - sum b)^2)`` exactly, and
``|e|^2 / that`` is chi-square with two degrees of freedom
(:func:`affine_statistic`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import InputError, shown
from .tracks import Basis, check_view, relative_view

__all__ = ["CHI2_2DOF_999", "affine_statistic", "affine_variance", "basis_coordinates", "composite", "f_B", "f_b",
           "rigid_check_forms", "rigid_forms", "rigid_statistic", "rigid_values", "rigid_variance"]

#: The 99.9 % quantile of chi-square with two degrees of freedom (``-2 ln 0.001``): the acceptance limit of
#: :func:`rigid_statistic` and :func:`affine_statistic` for a view of the model.
CHI2_2DOF_999 = -2.0 * math.log(1e-3)


def basis_coordinates(view: object, basis: Basis) -> tuple[np.ndarray, np.ndarray] | None:
    """``(x, y)`` of the basis points relative to the origin in one view ``(points, 2)``; None if one is unseen."""
    array = np.asarray(view, dtype=np.float64) if not isinstance(view, np.ndarray) else view
    if array.ndim != 2:
        raise InputError(f"a view must have shape (points, 2), got {array.shape}")
    rel = relative_view(check_view(array, array.shape[0]), basis)
    if rel is None:
        return None
    coords = rel[list(basis.vectors)]
    return coords[:, 0], coords[:, 1]


def f_B(B: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Eq. 9 for views ``x``, ``y`` of shape ``(3,)`` or ``(views, 3)``: ``(|x'By| + |x'Bx - y'By|) / (|x| ‖B‖ |y|)``.

    ``B``: one model's ``(3, 3)``, or ``(views, 3, 3)``, a model per view.
    NaN for a view whose ``x`` or ``y`` is zero (all basis points on one image line through the origin).
    """
    matrix, xs, ys = _checked(B, x, y)
    if matrix.ndim == 2:
        value = rigid_values(matrix / np.linalg.norm(matrix, 2), xs, ys)
    else:
        value = rigid_values(matrix / np.linalg.norm(matrix, 2, axis=(1, 2))[:, None, None], xs, ys)
    return value if np.ndim(x) == 2 else value[0]


def rigid_values(unit_B: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """:func:`f_B` of ``(views, 3)`` views against ``B`` already divided by its spectral norm (``(3, 3)`` or one
    per view), unchecked: for callers that hold many views and normalise each model once."""
    bx, by = _times_B(unit_B, xs, ys)
    numerator = np.abs(_dot(bx, ys)) + np.abs(_dot(bx, xs) - _dot(by, ys))
    denominator = np.sqrt(_dot(xs, xs) * _dot(ys, ys))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denominator > 0, numerator / denominator, np.nan)


def rigid_variance(unit_B: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """``var R / sigma^2`` (px^2 per px^2 of noise, scaled as ``unit_B``) of ``(views, 3)`` views: ``g(x) + g(y)``.

    ``unit_B``: ``(3, 3)`` or one per view, as in :func:`rigid_values`; ``var D`` is four times this.
    """
    bx, by = _times_B(unit_B, xs, ys)
    return _spread(bx, by)


def rigid_statistic(unit_B: np.ndarray, xs: np.ndarray, ys: np.ndarray, noise_px: float) -> np.ndarray:
    """``(R^2 + D^2 / 4) / var R`` of ``(views, 3)`` views at image noise ``noise_px`` (> 0, px per coordinate).

    Chi-square with two degrees of freedom, to first order, for views of the model; compare with
    :data:`CHI2_2DOF_999`.  ``unit_B`` as in :func:`rigid_values`.
    """
    bx, by = _times_B(unit_B, xs, ys)
    r = _dot(bx, ys)
    d = _dot(bx, xs) - _dot(by, ys)
    variance = _spread(bx, by) * noise_px**2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(variance > 0, (r * r + d * d / 4) / variance, np.inf)


def rigid_forms(unit_B: np.ndarray) -> np.ndarray:
    """The quadratic forms :func:`rigid_check_forms` evaluates, ``(models, 18)``: each model's ``B`` (row-major) and
    ``G = B B + (B 1)(B 1)'`` (``g(v) = v' G v``), for many models against one view at a time."""
    matrices = np.asarray(unit_B, dtype=np.float64).reshape(-1, 3, 3)
    ones = matrices.sum(axis=2)  # B 1 (B is symmetric)
    spread = np.matmul(matrices, matrices) + ones[:, :, None] * ones[:, None, :]
    return np.concatenate([matrices.reshape(-1, 9), spread.reshape(-1, 9)], axis=1)


def rigid_check_forms(forms: np.ndarray, xs: np.ndarray, ys: np.ndarray, noise_px: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rigid_values` and :func:`rigid_statistic` at once, from :func:`rigid_forms` ``(views, 18)``, one
    model per view; with one view ``(1, 3)`` against every row of ``forms``, a single matrix product."""
    xx, xy, yy = (np.einsum("vi,vj->vij", a, b).reshape(-1, 9) for a, b in ((xs, xs), (xs, ys), (ys, ys)))
    if len(xs) == 1:
        zero = np.zeros(9)
        basis = np.stack([np.concatenate([xy[0], zero]), np.concatenate([xx[0] - yy[0], zero]),
                          np.concatenate([zero, xx[0] + yy[0]])], axis=1)  # (18, 3): R, D, g(x) + g(y)
        r, d, spread = (forms @ basis).T
    else:
        bilinear, quadratic = forms[:, :9], forms[:, 9:]
        r, d = _dot(bilinear, xy), _dot(bilinear, xx - yy)
        spread = _dot(quadratic, xx + yy)
    denominator = np.sqrt(_dot(xs, xs) * _dot(ys, ys))
    variance = spread * noise_px**2
    with np.errstate(divide="ignore", invalid="ignore"):
        return (np.where(denominator > 0, (np.abs(r) + np.abs(d)) / denominator, np.nan),
                np.where(variance > 0, (r * r + d * d / 4) / variance, np.inf))


def _times_B(unit_B: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if unit_B.ndim == 2:
        return xs @ unit_B, ys @ unit_B
    # one B per view: a sum of three scaled rows (faster than a batched 1x3 by 3x3 product)
    bx = xs[:, 0, None] * unit_B[:, 0] + xs[:, 1, None] * unit_B[:, 1] + xs[:, 2, None] * unit_B[:, 2]
    by = ys[:, 0, None] * unit_B[:, 0] + ys[:, 1, None] * unit_B[:, 1] + ys[:, 2, None] * unit_B[:, 2]
    return bx, by


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=1)


def _spread(bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    return _dot(bx, bx) + bx.sum(axis=1) ** 2 + _dot(by, by) + by.sum(axis=1) ** 2


def affine_variance(b: np.ndarray) -> np.ndarray:
    """Variance per coordinate of the fifth point's residual, per px^2 of noise: ``1 + |b|^2 + (1 - sum b)^2``.

    ``b``: ``(3,)`` or ``(points, 3)``.
    """
    coefficients = np.asarray(b, dtype=np.float64)
    return 1.0 + (coefficients**2).sum(axis=-1) + (1.0 - coefficients.sum(axis=-1)) ** 2


def affine_statistic(b: np.ndarray, xs: np.ndarray, ys: np.ndarray, point: np.ndarray, noise_px: float) -> np.ndarray:
    """``|e|^2 / (noise_px^2 affine_variance(b))`` of the fifth points ``point`` ``(views, 2)`` (relative to the
    origin) with affine shapes ``b`` ``(views, 3)`` (or one ``(3,)``), unchecked.

    Chi-square with two degrees of freedom for views of the model; compare with :data:`CHI2_2DOF_999`.
    """
    coefficients = np.broadcast_to(np.asarray(b, dtype=np.float64), xs.shape)
    ex = point[:, 0] - _dot(xs, coefficients)
    ey = point[:, 1] - _dot(ys, coefficients)
    return (ex * ex + ey * ey) / (affine_variance(coefficients) * noise_px**2)


def f_b(b: np.ndarray, x: np.ndarray, y: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Eq. 10 for a fifth point at ``point`` ``(2,)`` or ``(views, 2)`` (relative to the origin) with affine shape ``b``.

    ``(|x4 - b.x| / |x| + |y4 - b.y| / |y|) / |b|``; NaN where ``x`` or ``y`` is zero.
    """
    coefficients = np.asarray(b, dtype=np.float64)
    if coefficients.shape != (3,) or not np.isfinite(coefficients).all() or not coefficients.any():
        raise InputError(f"b must be a finite, non-zero 3-vector, got {shown(b)}")
    _, xs, ys = _checked(np.eye(3), x, y)
    p = np.asarray(point, dtype=np.float64).reshape(-1, 2)
    if len(p) != len(xs) or not np.isfinite(p).all():
        raise InputError(f"point must be finite and give one (x, y) per view, got shape {np.shape(point)}")
    nx, ny = np.linalg.norm(xs, axis=1), np.linalg.norm(ys, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        value = (np.abs(p[:, 0] - xs @ coefficients) / nx + np.abs(p[:, 1] - ys @ coefficients) / ny) / np.linalg.norm(coefficients)
    value = np.where((nx > 0) & (ny > 0), value, np.nan)
    return value if np.ndim(x) == 2 else value[0]


def composite(values: Sequence[float], threshold: float) -> int | None:
    """Eq. 11: the index of the smallest of the models' function ``values`` when it is below ``threshold``, else None.

    NaN values never win.
    """
    if not (math.isfinite(threshold) and threshold > 0):
        raise InputError(f"threshold must be finite and > 0, got {shown(threshold)}")
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    if not len(array) or np.isnan(array).all():
        return None
    best = int(np.nanargmin(array))
    return best if array[best] < threshold else None


def _checked(B: object, x: object, y: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs, ys = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if xs.shape != ys.shape or xs.shape[-1:] != (3,) or xs.ndim > 2:
        raise InputError(f"x and y must both have shape (3,) or (views, 3), got {xs.shape} and {ys.shape}")
    if not (np.isfinite(xs).all() and np.isfinite(ys).all()):
        raise InputError("x and y must be finite")
    xs, ys = xs.reshape(-1, 3), ys.reshape(-1, 3)
    matrix = np.asarray(B, dtype=np.float64)
    if matrix.shape not in ((3, 3), (len(xs), 3, 3)) or not np.isfinite(matrix).all() \
            or not matrix.reshape(-1, 9).any(axis=1).all():
        raise InputError(f"B must be a finite, non-zero 3x3 matrix (or one per view), got shape {matrix.shape}")
    return matrix, xs, ys
