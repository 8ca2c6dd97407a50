"""Affine shape ``b`` of a point set from two or more views (Weinshall §2.1.1, §2.2.1, Eq. 1 and 3).

Every point ``Pl`` is written in the basis of the vectors from the origin to
the three basis points, ``pl = b1 pi + b2 pj + b3 pk``.  Under weak
perspective (and any affine camera) the same coefficients hold in the image:
``xl = b1 xi + b2 xj + b3 xk`` and likewise for ``y`` (coordinates relative
to the origin's image), two linear equations in ``b`` per view.  ``b`` is
therefore the least-squares solution over the views, and it needs no camera
calibration.

The estimator keeps, per point, only the 3-vector of its least-squares
system and the sum of its squared image coordinates (for the residual); the
3x3 normal matrix, the same for every point a view sees, is kept once, with
per point the part of it from the views that did not see the point.  A view
therefore costs the same whatever the number of views before it, and little
per point.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import GeometryError
from .tracks import Basis, check_tracks, check_view, relative_view

__all__ = ["AffineShape", "AffineShapeEstimator", "affine_shape"]

#: Smallest ratio of a point's normal matrix's smallest to largest eigenvalue for ``b`` to count as
#: determined: below it the views hardly moved the basis (or the basis is planar in the views).
MIN_CONDITION = 1e-10


class AffineShape(NamedTuple):
    """The affine coordinates of every point in a basis.

    ``b``: ``(points, 3)``; the basis points' rows are the unit vectors, the
    origin's row is zero; NaN for a point not ``determined``.
    ``views``: ``(points,)`` the number of views that saw the point with the
    whole basis.  ``residual_px``: ``(points,)`` the image noise (pixels, per
    coordinate) that explains the RMS residual of Eq. 3 (NaN where ``b`` is).  ``determined``: ``(points,)``
    whether ``b`` is solved (at least two views that move the basis).
    """

    basis: Basis
    b: np.ndarray
    views: np.ndarray
    residual_px: np.ndarray
    determined: np.ndarray


class AffineShapeEstimator:
    """Incremental least squares of Eq. 3 for every point of a track, view by view."""

    def __init__(self, points: int, basis: Basis) -> None:
        self.points = points
        self.basis = Basis.of(basis, points)
        self._total = np.zeros((3, 3))
        self._missing = np.zeros((points, 3, 3))
        self._rhs = np.zeros((points, 3))
        self._sq = np.zeros(points)
        self._views = np.zeros(points, dtype=np.int64)
        self._rows = np.array(list(self.basis))
        self._vectors = np.array(list(self.basis.vectors))

    def add_view(self, view: object) -> bool:
        """Adds one view ``(points, 2)`` in pixels (NaN: unseen); False when a basis point is unseen.

        Raises InputError like :func:`~.tracks.check_view`.
        """
        array = np.asarray(view, dtype=np.float64) if not isinstance(view, np.ndarray) else view
        if array.shape != (self.points, 2) or array.dtype != np.float64 or not np.isfinite(array.sum()):
            array = check_view(view, self.points)  # the slow path: every point is checked, unseen ones found
            unseen = np.isnan(array[:, 0])
            if unseen[self._rows].any():
                return False
        else:
            unseen = None
        self._add(array - array[self.basis.origin], unseen)
        return True

    def _add(self, rel: np.ndarray, unseen: np.ndarray | None) -> None:
        """One view, positions relative to the origin's image ``(points, 2)`` (a copy: its NaNs are zeroed);
        ``unseen``: the points it does not see, or None when it sees them all."""
        basis = rel[self._vectors]  # (3, 2): rows are the basis points, columns x and y
        gram = basis @ basis.T
        self._total += gram
        if unseen is not None and unseen.any():
            self._missing[unseen] += gram
            rel[unseen] = 0.0
            self._views += ~unseen
        else:
            self._views += 1
        self._rhs += rel @ basis.T
        self._sq += np.einsum("ij,ij->i", rel, rel)

    @property
    def _normal(self) -> np.ndarray:
        return self._total - self._missing

    def shape(self) -> AffineShape:
        """The least-squares ``b`` of every point from the views added so far."""
        eig = np.linalg.eigvalsh(self._normal)
        determined = (self._views >= 2) & (eig[:, 0] > MIN_CONDITION * np.maximum(eig[:, 2], 1e-300))
        b = np.full((self.points, 3), np.nan)
        if determined.any():
            b[determined] = np.linalg.solve(self._normal[determined], self._rhs[determined][..., None])[..., 0]
        residual = np.full(self.points, np.nan)
        if determined.any():  # two views give four equations for three unknowns: always one to spare
            bs, normal, rhs = b[determined], self._normal[determined], self._rhs[determined]
            ssr = self._sq[determined] - 2 * np.einsum("ij,ij->i", bs, rhs) + np.einsum("ij,ijk,ik->i", bs, normal, bs)
            # a point's equation carries its own noise, b-weighted noise of the basis and (1 - sum b) of the origin's
            gain = 1.0 + np.einsum("ij,ij->i", bs, bs) + (1.0 - bs.sum(axis=1)) ** 2
            residual[determined] = np.sqrt(np.maximum(ssr, 0.0) / (2 * self._views[determined] - 3) / gain)
        b[self.basis.origin] = 0.0
        b[list(self.basis.vectors)] = np.eye(3)
        determined[list(self.basis)] = True
        residual[list(self.basis)] = 0.0
        return AffineShape(self.basis, b, self._views.copy(), residual, determined)


def affine_shape(tracks: object, basis: object) -> AffineShape:
    """The affine shape of a track array ``(frames, points, 2)`` in ``basis`` (origin first).

    Raises InputError on bad tracks or basis, GeometryError when fewer than
    two views see the whole basis.
    """
    array = check_tracks(tracks, min_frames=2)
    estimator = AffineShapeEstimator(array.shape[1], Basis.of(basis, array.shape[1]))
    used = 0
    for view in array:
        rel = relative_view(view, estimator.basis)
        if rel is not None:
            estimator._add(rel, np.isnan(rel[:, 0]))
            used += 1
    if used < 2:
        raise GeometryError(f"the affine shape needs two views of the whole basis, the tracks hold {used}")
    return estimator.shape()
