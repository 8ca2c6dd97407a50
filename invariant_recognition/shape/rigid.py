"""Rigid shape ``B``, the inverse Gramian of the basis, from three or more views (Weinshall §2.1.2, §2.2.2, §4.1).

With ``x`` and ``y`` the image coordinates of the three basis points
relative to the origin's image, every weak-perspective view of a rigid basis
satisfies (Eq. 8)::

    x^T B y = 0,        x^T B x - y^T B y = 0,

two homogeneous equations, linear in the six elements of the symmetric
``B = (A A^T)^-1`` (``A``: the basis vectors as rows).  ``B`` is found up to
scale by fixing ``B33 = 1`` and solving the least-squares system ``U h = v``
of Eq. 12-13.  The estimator keeps only ``U^T U`` and ``U^T v`` (as one 6x6
moment matrix of the homogeneous rows) and a 3x3 sum of the basis
coordinates, so every view costs the same.  Under orthographic projection
without scale (the Appendix) the equations are ``x^T B y = 0``,
``x^T B x = 1`` and ``y^T B y = 1``, and ``B`` is found with its scale.

The same moments give the rigidity check of §4.1: the residual of the
system, expressed as the image noise in pixels that would explain it (each
equation's residual divided by its gradient with respect to the eight image
coordinates, summed over the views), and the smallest singular value of the
homogeneous system, relative to its largest.  A known symmetry of the basis
(§2.4) lowers the number of unknowns and so the number of views needed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..errors import GeometryError, InputError, shown
from .tracks import Basis, check_tracks, relative_view

__all__ = ["PROJECTIONS", "SYMMETRIES", "RigidShape", "RigidShapeEstimator", "rigid_shape"]

#: The six elements of a symmetric 3x3 matrix, in the order of Eq. 12's ``h`` followed by ``B33``.
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
#: The upper triangle of the 7x7 moment matrix of the homogeneous rows.
_PAIRS = tuple((a, b) for a in range(7) for b in range(a, 7))


def _constraint(*columns: dict[int, float]) -> np.ndarray:
    matrix = np.zeros((6, len(columns)))
    for c, column in enumerate(columns):
        for element, weight in column.items():
            matrix[element, c] = weight
    return matrix


#: Linear constraints a known symmetry of the basis puts on ``B``, as a matrix ``C`` with
#: ``(B11, B12, B13, B22, B23, B33) = C g``; the last column carries ``B33``.
#: ``bilateral``: points i and j mirror each other across the line through the origin and k
#: (``B11 = B22``, ``B13 = B23``).  ``box``: the basis vectors are orthogonal (``B`` diagonal).
SYMMETRIES: dict[str, np.ndarray] = {
    "none": np.eye(6),
    "bilateral": _constraint({0: 1.0, 3: 1.0}, {1: 1.0}, {2: 1.0, 4: 1.0}, {5: 1.0}),
    "box": _constraint({0: 1.0}, {3: 1.0}, {5: 1.0}),
}

#: Projection models and the number of equations a view gives: ``weak_perspective`` (Eq. 8,
#: ``B`` up to scale, normalised to ``B33 = 1``) and ``orthographic`` (Eq. 15, ``B`` with its scale).
PROJECTIONS: dict[str, int] = {"weak_perspective": 2, "orthographic": 3}


class RigidShape(NamedTuple):
    """The inverse Gramian of a basis and how well the views agreed with a rigid motion.

    ``B``: symmetric 3x3, rows and columns in the basis order ``(i, j, k)``;
    ``B33 = 1`` under weak perspective, in pixel units under orthographic
    projection.  ``residual_px``: the image noise (pixels, per coordinate)
    that explains the system's residual; NaN without a spare equation.
    ``singular_ratio``: smallest over largest singular value of the
    (column-equilibrated) homogeneous system, 0 for exact rigid data.
    ``positive_definite``: whether ``B`` is, as the inverse Gramian of a
    real basis must be.
    """

    basis: Basis
    B: np.ndarray
    views: int
    residual_px: float
    singular_ratio: float
    positive_definite: bool
    symmetry: str
    projection: str

    def is_rigid(self, noise_px: float) -> bool:
        """Whether the views agree with one rigid basis up to ``noise_px`` pixels of image noise.

        Raises InputError for a negative or non-finite ``noise_px``, GeometryError
        when no equation is spare (the residual is then undefined).
        """
        if not (math.isfinite(noise_px) and noise_px >= 0):
            raise InputError(f"noise_px must be finite and >= 0, got {shown(noise_px)}")
        if math.isnan(self.residual_px):
            raise GeometryError(f"{self.views} views leave no equation to check rigidity with")
        return self.residual_px <= noise_px


class RigidShapeEstimator:
    """Incremental least squares of Eq. 12-13 (or of Eq. 15) for one basis, view by view."""

    def __init__(self, points: int, basis: object, symmetry: str = "none", projection: str = "weak_perspective") -> None:
        if symmetry not in SYMMETRIES:
            raise InputError(f"unknown symmetry {shown(symmetry)}; known: {', '.join(SYMMETRIES)}")
        if projection not in PROJECTIONS:
            raise InputError(f"unknown projection {shown(projection)}; known: {', '.join(PROJECTIONS)}")
        self.points = points
        self.basis = Basis.of(basis, points)
        self.symmetry = symmetry
        self.projection = projection
        self._rows = list(self.basis)
        # Moments of the homogeneous rows (B's six elements, then the constant), upper triangle in _PAIRS
        # order, and the upper triangle of the sum of x x^T + y y^T over the views: plain floats, because a
        # view's update is a few dozen products and numpy's per-call cost would be most of it.
        self._m = [0.0] * len(_PAIRS)
        self._s = [0.0] * 6
        self.views = 0

    @property
    def min_views(self) -> int:
        """Views needed to solve ``B`` and keep one equation to check rigidity with."""
        free = SYMMETRIES[self.symmetry].shape[1] - (1 if self.projection == "weak_perspective" else 0)
        return -(-(free + 1) // PROJECTIONS[self.projection])

    def add_view(self, view: object) -> bool:
        """Adds one view ``(points, 2)`` in pixels (NaN: unseen); False when a basis point is unseen.

        Only the basis points are read.  Raises InputError for a view of the
        wrong shape or type, or an infinite or half-NaN basis point.
        """
        try:
            array = np.asarray(view, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"a view must be a numeric array, got {type(view).__name__}") from None
        if array.shape != (self.points, 2):
            raise InputError(f"a view must have shape ({self.points}, 2), got {array.shape}")
        (ox, oy), (ix, iy), (jx, jy), (kx, ky) = array[self._rows].tolist()
        if not all(map(math.isfinite, (ox, oy, ix, iy, jx, jy, kx, ky))):
            return _unseen(ox, oy, ix, iy, jx, jy, kx, ky)
        self._add(ix - ox, jx - ox, kx - ox, iy - oy, jy - oy, ky - oy)
        return True

    def _add(self, x1: float, x2: float, x3: float, y1: float, y2: float, y3: float) -> None:
        """One view of the basis: coordinates relative to the origin's image."""
        r1 = (x1 * y1, x1 * y2 + x2 * y1, x1 * y3 + x3 * y1, x2 * y2, x2 * y3 + x3 * y2, x3 * y3, 0.0)
        if self.projection == "weak_perspective":
            r2 = (x1 * x1 - y1 * y1, 2 * (x1 * x2 - y1 * y2), 2 * (x1 * x3 - y1 * y3), x2 * x2 - y2 * y2,
                  2 * (x2 * x3 - y2 * y3), x3 * x3 - y3 * y3, 0.0)
            m = [v + r1[a] * r1[b] + r2[a] * r2[b] for v, (a, b) in zip(self._m, _PAIRS)]
        else:
            rx = (x1 * x1, 2 * x1 * x2, 2 * x1 * x3, x2 * x2, 2 * x2 * x3, x3 * x3, -1.0)
            ry = (y1 * y1, 2 * y1 * y2, 2 * y1 * y3, y2 * y2, 2 * y2 * y3, y3 * y3, -1.0)
            m = [v + r1[a] * r1[b] + rx[a] * rx[b] + ry[a] * ry[b] for v, (a, b) in zip(self._m, _PAIRS)]
        self._m = m
        s = self._s
        s[0] += x1 * x1 + y1 * y1
        s[1] += x1 * x2 + y1 * y2
        s[2] += x1 * x3 + y1 * y3
        s[3] += x2 * x2 + y2 * y2
        s[4] += x2 * x3 + y2 * y3
        s[5] += x3 * x3 + y3 * y3
        self.views += 1

    def add_coordinates(self, coords: np.ndarray) -> None:
        """One view given as the basis points' coordinates relative to the origin, ``(3, 2)``, finite."""
        (x1, y1), (x2, y2), (x3, y3) = np.asarray(coords, dtype=np.float64).tolist()
        self._add(x1, x2, x3, y1, y2, y3)

    @property
    def _moments(self) -> np.ndarray:
        full = np.zeros((7, 7))
        for value, (a, b) in zip(self._m, _PAIRS):
            full[a, b] = full[b, a] = value
        return full

    @property
    def _spread(self) -> np.ndarray:
        return _symmetric(self._s)

    def shape(self) -> RigidShape:
        """``B`` from the views added so far, with the rigidity figures.

        Raises GeometryError with fewer than :attr:`min_views` views or when
        the views do not determine ``B`` (a basis that hardly moved, or a
        planar basis).
        """
        if self.views < self.min_views:
            raise GeometryError(f"{self.symmetry} B under {self.projection} projection needs {self.min_views} views, "
                                f"{self.views} were added")
        weak = self.projection == "weak_perspective"
        constraint = SYMMETRIES[self.symmetry]
        if weak:  # homogeneous in B: the constant column is unused, B33 (the last of C) is fixed to 1
            lifted = constraint
            moments = self._moments[:6, :6]
        else:  # B with its scale: the constant is fixed to 1
            lifted = np.zeros((7, constraint.shape[1] + 1))
            lifted[:6, :-1], lifted[6, -1] = constraint, 1.0
            moments = self._moments
        reduced = lifted.T @ moments @ lifted
        free = reduced.shape[0] - 1
        scale = 1.0 / np.sqrt(np.maximum(np.diag(reduced), 1e-300))
        equilibrated = reduced * np.outer(scale, scale)
        normal = equilibrated[:free, :free]
        eig = np.linalg.eigvalsh(normal)
        if not eig[0] > 1e-12 * eig[-1]:
            raise GeometryError(f"the {self.views} views do not determine B (the basis hardly moved, or it is planar)")
        g = np.linalg.solve(normal, -equilibrated[:free, free])
        phi = np.append(g, 1.0) * scale / scale[-1]
        theta = lifted @ phi
        B = _symmetric(theta[:6])
        ssr = float(max(phi @ reduced @ phi, 0.0))
        equations = self.views * PROJECTIONS[self.projection]
        residual = math.nan
        if equations > free:
            jacobian = np.eye(3) + 1.0  # origin's noise moves all three relative coordinates
            gradients = 5.0 * float(np.trace(B @ jacobian @ B @ self._spread))
            residual = math.sqrt(ssr / ((equations - free) / equations * gradients)) if gradients > 0 else math.inf
        singular = np.linalg.eigvalsh(equilibrated)
        ratio = math.sqrt(max(singular[0], 0.0) / singular[-1])
        positive = bool(np.linalg.eigvalsh(B)[0] > 0)
        return RigidShape(self.basis, B, self.views, residual, ratio, positive, self.symmetry, self.projection)


def rigid_shape(tracks: object, basis: object, symmetry: str = "none", projection: str = "weak_perspective") -> RigidShape:
    """``B`` of ``basis`` (origin first) from a track array ``(frames, points, 2)``; views missing a basis point are skipped.

    Raises InputError on bad tracks, basis, symmetry or projection, and
    GeometryError as :meth:`RigidShapeEstimator.shape` does.
    """
    array = check_tracks(tracks)
    estimator = RigidShapeEstimator(array.shape[1], basis, symmetry, projection)
    for view in array:
        rel = relative_view(view, estimator.basis)
        if rel is not None:
            estimator.add_coordinates(rel[list(estimator.basis.vectors)])
    return estimator.shape()


def _symmetric(upper: object) -> np.ndarray:
    """The symmetric 3x3 matrix of the six elements ``(11, 12, 13, 22, 23, 33)``."""
    matrix = np.zeros((3, 3))
    for value, (r, c) in zip(upper, _UPPER):  # type: ignore[call-overload]
        matrix[r, c] = matrix[c, r] = value
    return matrix


def _unseen(*values: float) -> bool:
    """False for a basis with an unseen (NaN in both coordinates) point; InputError for inf or half-NaN."""
    if any(math.isinf(v) for v in values):
        raise InputError("a basis point has an infinite coordinate")
    if any(math.isnan(values[n]) != math.isnan(values[n + 1]) for n in range(0, 8, 2)):
        raise InputError("a tracked point has one coordinate NaN and the other not")
    return False
