"""Tomasi-Kanade factorization under weak perspective, and shape comparison up to a similarity.

The baseline the invariant shape is compared with: the views' centred
measurement matrix ``W`` (``2F x P``: all x rows, then all y rows) has rank 3
for a rigid object under an affine camera, ``W = M S``; the SVD gives ``M``
and ``S`` up to an affine map ``A``, which the metric constraints fix up to a
rotation and a scale: each view's two rows ``m, n`` of ``M A`` are orthogonal
and of equal length, linear in ``L = A A^T``.  Only views and points with
complete tracks are used.

:func:`aligned_rms` compares two 3-D shapes after the best similarity
(rotation, or rotation and reflection, translation, scale; Umeyama's least
squares), as both shapes are known only up to one.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import GeometryError, InputError
from .depth import gram_root
from .tracks import check_tracks

__all__ = ["Factorization", "aligned_rms", "factorize"]


class Factorization(NamedTuple):
    """``points``: ``(P, 3)`` shape of the complete points (``point_indices`` into the tracks), up to a similarity;
    ``views``: the number of complete views used; ``nearest``: ``L`` was not positive definite (see
    :func:`~.depth.gram_root`)."""

    points: np.ndarray
    point_indices: np.ndarray
    views: int
    nearest: bool


def factorize(tracks: object) -> Factorization:
    """Tomasi-Kanade with the metric upgrade, from the points seen in every view.

    Raises GeometryError with fewer than three complete views or four
    complete points, or when the tracks do not span three dimensions.
    """
    array = check_tracks(tracks, min_frames=3)
    seen = ~np.isnan(array[..., 0])
    complete_points = np.flatnonzero(seen.all(axis=0))
    views = array[:, complete_points]
    if len(views) < 3 or len(complete_points) < 4:
        raise GeometryError(f"factorization needs three views of four common points; {len(complete_points)} "
                            f"points are seen in all {len(views)} views")
    centred = views - views.mean(axis=1, keepdims=True)
    W = np.concatenate([centred[..., 0], centred[..., 1]])
    u, s, vt = np.linalg.svd(W, full_matrices=False)
    if not s[2] > 1e-9 * s[0]:
        raise GeometryError("the tracks do not span three dimensions (a planar set, or no motion)")
    motion = u[:, :3] * np.sqrt(s[:3])
    shape = np.sqrt(s[:3])[:, None] * vt[:3]
    frames = len(views)
    rows_x, rows_y = motion[:frames], motion[frames:]
    constraints = np.concatenate([_symmetric_rows(rows_x, rows_y), _symmetric_rows(rows_x, rows_x) - _symmetric_rows(rows_y, rows_y)])
    scale = _symmetric_rows(rows_x[:1], rows_x[:1])  # first view's row length fixed to 1
    system = np.concatenate([constraints, scale])
    rhs = np.zeros(len(system))
    rhs[-1] = 1.0
    theta = np.linalg.lstsq(system, rhs, rcond=None)[0]
    L = np.array([[theta[0], theta[1], theta[2]], [theta[1], theta[3], theta[4]], [theta[2], theta[4], theta[5]]])
    root = gram_root(np.linalg.inv(L))  # Q^T Q = L: the affine map A = Q^T up to a rotation
    points = (np.linalg.inv(root.Q.T) @ shape).T
    return Factorization(points, complete_points, frames, root.nearest)


def aligned_rms(found: object, truth: object, reflection: bool = True) -> float:
    """RMS distance between ``truth`` ``(n, 3)`` and ``found`` after the similarity that fits it best, in ``truth``'s units.

    ``reflection``: allow a mirror image (weak-perspective shape has a depth
    reversal no set of views resolves).  Raises InputError on mismatched or
    non-finite shapes.
    """
    a, b = np.asarray(found, dtype=np.float64), np.asarray(truth, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3 or len(a) < 3:
        raise InputError(f"shapes must both be (n >= 3, 3), got {a.shape} and {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise InputError("shapes must be finite")
    a0, b0 = a - a.mean(axis=0), b - b.mean(axis=0)
    u, s, vt = np.linalg.svd(b0.T @ a0)
    signs = np.ones(3)
    if not reflection and np.linalg.det(u @ vt) < 0:
        signs[2] = -1.0
    rotation = (u * signs) @ vt
    spread = float((a0**2).sum())
    if spread == 0:
        raise InputError("the found shape is a single point")
    scale = float((s * signs).sum()) / spread
    residual = b0 - scale * a0 @ rotation.T
    return float(np.sqrt((residual**2).sum(axis=1).mean()))


def _symmetric_rows(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rows of coefficients of ``u_f^T L w_f`` in ``(L11, L12, L13, L22, L23, L33)`` for each view ``f``."""
    return np.stack([u[:, 0] * w[:, 0], u[:, 0] * w[:, 1] + u[:, 1] * w[:, 0], u[:, 0] * w[:, 2] + u[:, 2] * w[:, 0],
                     u[:, 1] * w[:, 1], u[:, 1] * w[:, 2] + u[:, 2] * w[:, 1], u[:, 2] * w[:, 2]], axis=1)
