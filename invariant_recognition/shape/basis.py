"""Changes of basis, the extended inverse Gramian, symmetries and the choice of a basis (Weinshall §2.3-2.4).

- :func:`change_basis`: ``B`` and ``b`` in another basis of the same points
  (§2.3.1): with ``S`` the rows ``b^l, b^m, b^n`` of the new basis points,
  ``D = S^-T B S^-1`` and ``d = S^-T b``.  The new basis keeps the origin.
- :func:`extended_inverse_gramian`: the rank-3 ``n x n`` matrix
  ``B~ = (S+)^T B S+`` over all the points (§2.3.3), for which Eq. 8 holds
  with the image coordinates of every point.
- :func:`basis_symmetry`: the symmetries ``B`` shows (§2.4): bilateral
  (``B11 = B22`` and ``B13 = B23``) and box (``B`` diagonal).
- :func:`choose_basis`: the four tracked points that condition the
  systems best.
"""

from __future__ import annotations

import itertools
from typing import Any, NamedTuple

import numpy as np

from .._checks import finite_array
from ..errors import GeometryError, InputError, shown
from .tracks import Basis, check_tracks

__all__ = ["BasisSymmetry", "basis_symmetry", "change_basis", "choose_basis", "extended_inverse_gramian"]

#: Up to this many candidate points :func:`choose_basis` tries every four; above it, it grows the basis greedily.
EXHAUSTIVE_POINTS = 12


class BasisSymmetry(NamedTuple):
    """Symmetries of a basis read from ``B``: ``bilateral`` (points i and j mirror each other across the
    line through the origin and k), ``box`` (orthogonal basis vectors, sides proportional to
    ``sides``, i.e. ``B ∝ diag(1/u², 1/v², 1/w²)``), with the relative deviations they were judged on."""

    bilateral: bool
    box: bool
    bilateral_deviation: float
    box_deviation: float
    sides: tuple[float, float, float] | None


def _square(matrix: Any, name: str) -> np.ndarray:
    return finite_array(matrix, (3, 3), name, InputError, shown=f"shape {np.shape(matrix)}")


def change_basis(B: object, b: object, new_basis: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(D, d)``: the inverse Gramian and the affine shape in the basis of points ``new_basis`` ``(l, m, n)``.

    ``b``: ``(points, 3)`` affine shape in the old basis.  Raises InputError
    on bad shapes or indices, GeometryError when the new basis points are
    coplanar with the origin.
    """
    old = _square(B, "B")
    shape = np.asarray(b, dtype=np.float64)
    if shape.ndim != 2 or shape.shape[1] != 3:
        raise InputError(f"b must have shape (points, 3), got {shape.shape}")
    try:
        rows = [int(v) for v in new_basis]
    except (TypeError, ValueError):
        raise InputError(f"the new basis is three point indices, got {shown(new_basis)}") from None
    if len(rows) != 3 or len(set(rows)) != 3 or min(rows) < 0 or max(rows) >= len(shape):
        raise InputError(f"the new basis must be three distinct indices below {len(shape)}, got {rows}")
    S = shape[rows]
    if not np.isfinite(S).all():
        raise InputError(f"the affine shape of points {rows} is not determined")
    if abs(np.linalg.det(S)) < 1e-12 * max(np.abs(S).max() ** 3, 1e-300):
        raise GeometryError(f"points {rows} are coplanar with the origin: they are no basis")
    S_inv = np.linalg.inv(S)
    return S_inv.T @ old @ S_inv, shape @ S_inv


def extended_inverse_gramian(B: object, b: object) -> np.ndarray:
    """``B~ = (S+)^T B S+`` ``(points, points)``, ``S`` the rows of the affine shape ``b`` (all determined).

    Raises InputError on bad shapes or an undetermined row.
    """
    matrix = _square(B, "B")
    S = np.asarray(b, dtype=np.float64)
    if S.ndim != 2 or S.shape[1] != 3 or len(S) < 3:
        raise InputError(f"b must have shape (points >= 3, 3), got {S.shape}")
    if not np.isfinite(S).all():
        raise InputError("every point's affine shape must be determined for the extended inverse Gramian")
    pinv = np.linalg.pinv(S)
    return pinv.T @ matrix @ pinv


def basis_symmetry(B: object, tolerance: float = 0.02) -> BasisSymmetry:
    """The symmetries ``B`` shows, each judged by its deviation relative to ``B``'s largest element.

    ``tolerance``: the largest relative deviation that still counts as
    symmetric (noise in ``B`` makes exact equalities fail).
    """
    matrix = _square(B, "B")
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise InputError(f"tolerance must be finite and >= 0, got {shown(tolerance)}")
    size = np.abs(matrix).max()
    if size == 0:
        raise InputError("B is zero")
    bilateral = max(abs(matrix[0, 0] - matrix[1, 1]), abs(matrix[0, 2] - matrix[1, 2])) / size
    box = max(abs(matrix[0, 1]), abs(matrix[0, 2]), abs(matrix[1, 2])) / size
    diagonal = np.diag(matrix)
    sides = None
    if box <= tolerance and (diagonal > 0).all():
        lengths = 1.0 / np.sqrt(diagonal)
        sides = tuple(float(v) for v in lengths / lengths.max())
    return BasisSymmetry(bilateral <= tolerance, box <= tolerance, float(bilateral), float(box), sides)  # type: ignore[arg-type]


def choose_basis(tracks: object, min_seen: float = 0.9) -> Basis:
    """The four points, origin first, that span the largest tetrahedron in the tracks' affine reconstruction.

    The tracks of points seen in at least ``min_seen`` of the views are
    factored (rank 3, after removing each view's centroid) into an affine
    3-D shape, whitened so that the measure does not depend on the affine
    frame; the basis is the four points of largest volume there, which
    makes the systems of Eq. 3 and 8 best conditioned.  Up to
    :data:`EXHAUSTIVE_POINTS` candidates every four are tried, beyond that the
    basis is grown greedily (farthest pair, farthest from their line,
    farthest from their plane); the point nearest the shape's centre of the
    four becomes the origin.  Raises GeometryError when fewer than four
    points are seen often enough or the tracks do not span 3-D.
    """
    array = check_tracks(tracks, min_frames=2)
    if not (0 < min_seen <= 1):
        raise InputError(f"min_seen must be in (0, 1], got {shown(min_seen)}")
    seen = ~np.isnan(array[..., 0])
    candidates = np.flatnonzero(seen.mean(axis=0) >= min_seen)
    if len(candidates) < 4:
        raise GeometryError(f"{len(candidates)} points are seen in {min_seen:.0%} of the views; a basis needs four")
    views = array[:, candidates][seen[:, candidates].all(axis=1)]
    if len(views) < 2:
        raise GeometryError("fewer than two views see all the candidate points")
    centred = views - views.mean(axis=1, keepdims=True)
    measurements = np.concatenate([centred[..., 0], centred[..., 1]])  # (2 views, points)
    _, s, vt = np.linalg.svd(measurements, full_matrices=False)
    if len(s) < 3 or not s[2] > 1e-9 * s[0]:
        raise GeometryError("the tracks do not span three dimensions (a planar set, or no motion)")
    shape = vt[:3].T  # whitened affine shape: (points, 3), orthonormal columns
    if len(candidates) <= EXHAUSTIVE_POINTS:
        best = max(itertools.combinations(range(len(candidates)), 4), key=lambda four: _volume(shape, four))
    else:
        best = _greedy(shape)
    four = sorted(best, key=lambda p: float(np.linalg.norm(shape[p] - shape[list(best)].mean(axis=0))))
    return Basis(*(int(candidates[p]) for p in four))


def _volume(shape: np.ndarray, four: tuple[int, ...]) -> float:
    origin, *rest = four
    return abs(float(np.linalg.det(shape[list(rest)] - shape[origin])))


def _greedy(shape: np.ndarray) -> tuple[int, int, int, int]:
    centre = shape.mean(axis=0)
    first = int(np.argmax(np.linalg.norm(shape - centre, axis=1)))
    second = int(np.argmax(np.linalg.norm(shape - shape[first], axis=1)))
    axis = shape[second] - shape[first]
    offsets = shape - shape[first]
    third = int(np.argmax(np.linalg.norm(np.cross(offsets, axis), axis=1)))
    normal = np.cross(axis, shape[third] - shape[first])
    fourth = int(np.argmax(np.abs(offsets @ normal)))
    return first, second, third, fourth
