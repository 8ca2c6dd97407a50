"""Alignment without transformation (Weinshall §5.1), and affine shape from one view plus normal flow (§2.2.1).

:func:`predict_fourth`: given ``B`` and the images of the origin and the
first two basis points, where can the third be?  With ``u = x + i y``
(complex, per basis point, relative to the origin), Eq. 8 is the single
complex equation ``u^T B u = 0`` (its real part ``x^T B x - y^T B y``, its
imaginary part ``2 x^T B y``): a quadratic in ``u_k``,

    B33 u_k^2 + 2 (B13 u_i + B23 u_j) u_k + (B11 u_i^2 + 2 B12 u_i u_j + B22 u_j^2) = 0,

whose two roots are the two images of the mirror-image (depth-reversed)
poses weak perspective cannot tell apart.  :func:`align_points` then
predicts every other model point from ``b`` (Eq. 3) and matches it to the
nearest image point within a tolerance: alignment that never computes a
transformation.

:func:`affine_shape_from_flow`: one view gives Eq. 3's two equations for
``b``; a normal-flow measurement (the motion's component along a direction
``n``) of the five points gives the third, ``n . (p'_l - p'_0) = sum_m b_m
n . (p'_m - p'_0)`` with ``n . p' = n . p + flow`` known.  That equation is
exact when the five points' normal directions are one direction (e.g.
disparity along rectified epipolar lines); with a different direction per
point the relation is not an identity, so the function takes one direction.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..errors import GeometryError, InputError, shown
from .tracks import Basis

__all__ = ["Alignment", "affine_shape_from_flow", "align_points", "predict_fourth"]


def predict_fourth(B: np.ndarray, origin: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """The two image positions ``(2, 2)`` (pixels) the third basis point can have, given the other three.

    Raises InputError for a non-finite input and GeometryError for ``B33 = 0``
    (no quadratic to solve).
    """
    matrix = np.asarray(B, dtype=np.float64)
    points = np.array([origin, first, second], dtype=np.float64)
    if matrix.shape != (3, 3) or points.shape != (3, 2) or not (np.isfinite(matrix).all() and np.isfinite(points).all()):
        raise InputError("predict_fourth takes a finite 3x3 B and three finite (x, y) points")
    if matrix[2, 2] == 0:
        raise GeometryError("B33 is zero: the third basis point cannot be predicted")
    ui = complex(*(points[1] - points[0]))
    uj = complex(*(points[2] - points[0]))
    half_b = matrix[0, 2] * ui + matrix[1, 2] * uj
    c = matrix[0, 0] * ui * ui + 2 * matrix[0, 1] * ui * uj + matrix[1, 1] * uj * uj
    root = np.sqrt(complex(half_b * half_b - matrix[2, 2] * c))
    roots = [(-half_b + sign * root) / matrix[2, 2] for sign in (1, -1)]
    return np.array([[points[0, 0] + r.real, points[0, 1] + r.imag] for r in roots])


class Alignment(NamedTuple):
    """One alignment of a model in an image: ``basis``, image indices of the origin and the three basis points;
    ``matches``: ``(model point, image point)`` of the other model points found; ``residual_px``: RMS distance
    of the matched points (the fourth basis point included) from their predictions."""

    basis: tuple[int, int, int, int]
    matches: tuple[tuple[int, int], ...]
    residual_px: float


def align_points(B: np.ndarray, b: np.ndarray, basis: Basis, image: np.ndarray, tolerance_px: float,
                 min_matches: int = 1) -> list[Alignment]:
    """Every alignment of a model (``B``, ``b`` ``(points, 3)`` in ``basis``) with image points ``(n, 2)``.

    For each ordered triple of image points as the origin and the first two
    basis points, the third basis point is predicted (:func:`predict_fourth`)
    and looked for within ``tolerance_px``; every other model point is then
    predicted from ``b`` and matched likewise.  Alignments with at least
    ``min_matches`` matched non-basis points are returned, most matches
    first.  ``O(n^3)`` triples, as the paper says.
    """
    points = np.asarray(image, dtype=np.float64)
    shape = np.asarray(b, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2 or not np.isfinite(points).all():
        raise InputError(f"image points must be a finite (n, 2) array, got shape {points.shape}")
    if not (math.isfinite(tolerance_px) and tolerance_px > 0):
        raise InputError(f"tolerance_px must be finite and > 0, got {shown(tolerance_px)}")
    others = [p for p in range(len(shape)) if p not in set(basis)]
    found = []
    n = len(points)
    for o in range(n):
        for i in range(n):
            for j in range(n):
                if len({o, i, j}) < 3:
                    continue
                for candidate in predict_fourth(B, points[o], points[i], points[j]):
                    distance = np.linalg.norm(points - candidate, axis=1)
                    distance[[o, i, j]] = np.inf
                    k = int(np.argmin(distance))
                    if distance[k] > tolerance_px:
                        continue
                    rel = points[[i, j, k]] - points[o]
                    predicted = points[o] + shape[others] @ rel
                    used, matches, errors = {o, i, j, k}, [], [float(distance[k])]
                    for model_point, where in zip(others, predicted):
                        gaps = np.linalg.norm(points - where, axis=1)
                        gaps[list(used)] = np.inf
                        nearest = int(np.argmin(gaps))
                        if gaps[nearest] <= tolerance_px:
                            matches.append((model_point, nearest))
                            used.add(nearest)
                            errors.append(float(gaps[nearest]))
                    if len(matches) >= min_matches:
                        found.append(Alignment((o, i, j, k), tuple(matches), float(np.sqrt(np.mean(np.square(errors))))))
    found.sort(key=lambda a: (-len(a.matches), a.residual_px, a.basis))
    return found


def affine_shape_from_flow(view: np.ndarray, flow: np.ndarray, direction: tuple[float, float]) -> np.ndarray:
    """``b`` of a fifth point from one view of five points and their normal flow along one ``direction``.

    ``view``: ``(5, 2)`` pixels, rows origin, the three basis points, the
    fifth point; ``flow``: ``(5,)`` each point's motion along ``direction``
    (pixels; the normal flow).  Raises InputError for bad shapes or a zero
    direction, GeometryError when the three equations are singular (the
    flow is the same affine motion as the view, e.g. no motion at all).
    """
    points = np.asarray(view, dtype=np.float64)
    nu = np.asarray(flow, dtype=np.float64)
    normal = np.asarray(direction, dtype=np.float64)
    if points.shape != (5, 2) or nu.shape != (5,) or normal.shape != (2,):
        raise InputError(f"view must be (5, 2), flow (5,) and direction (2,), got {points.shape}, {nu.shape}, {normal.shape}")
    if not (np.isfinite(points).all() and np.isfinite(nu).all() and np.isfinite(normal).all()):
        raise InputError("view, flow and direction must be finite")
    length = float(np.linalg.norm(normal))
    if length == 0:
        raise InputError("the normal-flow direction must not be zero")
    normal = normal / length
    rel = points - points[0]
    moved = rel @ normal + (nu - nu[0])  # n . (p' - p'_0) of every point
    system = np.array([rel[1:4, 0], rel[1:4, 1], moved[1:4]])
    rhs = np.array([rel[4, 0], rel[4, 1], moved[4]])
    if abs(np.linalg.det(system)) < 1e-12 * max(np.abs(system).max() ** 3, 1e-300):
        raise GeometryError("the view and the flow give no third independent equation")
    return np.linalg.solve(system, rhs)
