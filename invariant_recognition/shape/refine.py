"""Refinement of the affine shape with every point: alternating least squares of the affine cameras and ``b``.

The linear algorithm of §4.1 reads each view's basis through the four basis
points alone, so their image noise (and the origin's above all) is in every
``b`` and in ``B``.  Every point constrains the view: under an affine camera
point ``l`` is seen at ``t_f + M_f b_l`` (``t_f``: the origin's image,
``M_f``: 2x3, the images of the basis vectors).  Alternating the two linear
least-squares problems, each view's ``(t_f, M_f)`` from the points it sees
and each point's ``b_l`` from the views that see it (the basis points' rows
held at zero and the unit vectors, which fixes the affine frame), converges
to the rank-3 affine fit of all the tracks, with missing points simply left
out of their views' sums.  ``M_f``'s rows are then the basis coordinates
``x``, ``y`` that Eq. 8 wants, read through all the points.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ..errors import GeometryError

__all__ = ["AffineFit", "refine_affine"]

#: Most alternations; the fit stops earlier when ``b`` moves less than :data:`TOLERANCE` (relative).
MAX_ITERATIONS = 50
TOLERANCE = 1e-10


class AffineFit(NamedTuple):
    """``b``: ``(points, 3)``; ``cameras``: ``(views, 4, 2)`` per view the rows ``t_f`` then ``M_f^T``
    (``p = t_f + M_f b``), NaN for a view that sees fewer than four points spanning 3-D; ``residual_px``: RMS
    image residual per coordinate (pixels, corrected for the fitted parameters); ``iterations``: alternations run."""

    b: np.ndarray
    cameras: np.ndarray
    residual_px: float
    iterations: int


def refine_affine(tracks: np.ndarray, b: np.ndarray, fixed: Sequence[int]) -> AffineFit:
    """The affine fit of ``tracks`` ``(views, points, 2)`` (NaN: unseen) started from ``b``; rows ``fixed`` are kept.

    Raises GeometryError when fewer than two views can be fitted.
    """
    seen = ~np.isnan(tracks[..., 0])
    weights = seen.astype(np.float64)
    positions = np.where(seen[..., None], tracks, 0.0)
    free = np.setdiff1d(np.arange(len(b)), np.asarray(fixed))
    shape = np.array(b, dtype=np.float64)
    cameras = np.full((len(tracks), 4, 2), np.nan)
    iterations = 0
    for iterations in range(1, MAX_ITERATIONS + 1):
        cameras, valid = _cameras(shape, weights, positions)
        if valid.sum() < 2:
            raise GeometryError(f"only {int(valid.sum())} views see four points that span 3-D")
        previous = shape.copy()
        shape[free] = _points(cameras[valid], weights[valid][:, free], positions[valid][:, free], shape[free])
        change = np.abs(shape - previous).max() / max(np.abs(shape).max(), 1e-300)
        if change < TOLERANCE:
            break
    cameras, valid = _cameras(shape, weights, positions)
    predicted = cameras[:, :1, :] + np.einsum("ni,fik->fnk", shape, cameras[:, 1:, :])
    errors = np.where((seen & valid[:, None])[..., None], positions - predicted, 0.0)
    equations = 2.0 * (seen & valid[:, None]).sum()
    unknowns = 8.0 * valid.sum() + 3.0 * len(free)
    residual = float(np.sqrt((errors**2).sum() / max(equations - unknowns, 1.0)))
    return AffineFit(shape, cameras, residual, iterations)


def _cameras(shape: np.ndarray, weights: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    design = np.concatenate([np.ones((len(shape), 1)), shape], axis=1)  # (points, 4)
    undetermined = ~np.isfinite(design).all(axis=1)
    design = np.where(undetermined[:, None], 0.0, design)
    w = np.where(undetermined[None, :], 0.0, weights)
    normal = np.einsum("fn,ni,nj->fij", w, design, design)
    rhs = np.einsum("fn,ni,fnk->fik", w, design, positions)
    eig = np.linalg.eigvalsh(normal)
    valid = eig[:, 0] > 1e-12 * np.maximum(eig[:, -1], 1e-300)
    cameras = np.full((len(weights), 4, 2), np.nan)
    if valid.any():
        cameras[valid] = np.linalg.solve(normal[valid], rhs[valid])
    return cameras, valid


def _points(cameras: np.ndarray, weights: np.ndarray, positions: np.ndarray, start: np.ndarray) -> np.ndarray:
    vectors = cameras[:, 1:, :]  # (views, 3, 2): M_f^T
    gram = np.einsum("fik,fjk->fij", vectors, vectors)
    normal = np.einsum("fn,fij->nij", weights, gram)
    offsets = positions - cameras[:, None, 0, :]
    rhs = np.einsum("fn,fik,fnk->ni", weights, vectors, offsets)
    eig = np.linalg.eigvalsh(normal)
    solvable = eig[:, 0] > 1e-12 * np.maximum(eig[:, -1], 1e-300)
    result = start.copy()
    if solvable.any():
        result[solvable] = np.linalg.solve(normal[solvable], rhs[solvable][..., None])[..., 0]
    return result
