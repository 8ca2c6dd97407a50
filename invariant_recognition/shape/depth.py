"""Depth: the Cartesian shape ``Q b`` from ``B`` and ``b`` (Weinshall §2.3.2, Lemma 1).

``Q`` is the upper-triangular root of the Gramian, ``B^-1 = Q^T Q``
(Cholesky), so that the basis vectors become ``X`` along ``pi``, ``Y`` in the
plane of ``pi`` and ``pj``, ``Z`` normal to it, and every point's Cartesian
coordinates are ``Q b``.  Under weak perspective ``B`` is known up to scale,
so the shape is too; and ``Q`` and its mirror image ``diag(1, 1, -1) Q`` give
the same ``B``: the depth reversal no set of weak-perspective views resolves.

A ``B`` estimated from noisy views need not be positive definite, and then
has no root.  :func:`gram_root` then answers with the root of the nearest
positive-definite matrix (eigenvalues raised to a small fraction of the
largest) and flags it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._checks import finite_array
from ..errors import InputError

__all__ = ["CartesianShape", "GramRoot", "cartesian_shape", "gram_root"]

#: Eigenvalues of a non-positive-definite ``B`` are raised to this fraction of the largest.
EIGEN_FLOOR = 1e-6


class GramRoot(NamedTuple):
    """``Q``: upper-triangular 3x3 with positive diagonal and ``Q^T Q = B^-1`` (of ``B`` or, when
    ``nearest``, of the nearest positive-definite matrix to it)."""

    Q: np.ndarray
    nearest: bool


class CartesianShape(NamedTuple):
    """``points``: ``(n, 3)`` Cartesian coordinates ``Q b`` (NaN where ``b`` is); ``Q`` and
    ``nearest`` as in :class:`GramRoot`."""

    points: np.ndarray
    Q: np.ndarray
    nearest: bool


def gram_root(B: np.ndarray) -> GramRoot:
    """The upper-triangular root ``Q`` of ``B^-1`` (Cholesky); flagged ``nearest`` when ``B`` is not positive definite.

    Raises InputError when ``B`` is not a finite symmetric 3x3 matrix or is
    negative semi-definite (no positive-definite matrix is near it).
    """
    matrix = finite_array(B, (3, 3), "B", InputError, shown=f"shape {np.shape(B)}")
    if not np.allclose(matrix, matrix.T, rtol=1e-9, atol=1e-12 * np.abs(matrix).max()):
        raise InputError("B must be symmetric")
    values, vectors = np.linalg.eigh(matrix)
    nearest = not values[0] > 0
    if nearest:
        if not values[-1] > 0:
            raise InputError("B has no positive eigenvalue: it is the inverse Gramian of no basis")
        values = np.maximum(values, EIGEN_FLOOR * values[-1])
    gramian = (vectors / values) @ vectors.T
    lower = np.linalg.cholesky((gramian + gramian.T) / 2)
    return GramRoot(lower.T, nearest)


def cartesian_shape(B: np.ndarray, b: np.ndarray) -> CartesianShape:
    """Cartesian coordinates ``Q b`` of every point from ``B`` and the affine shape ``b`` ``(n, 3)``."""
    coefficients = np.asarray(b, dtype=np.float64)
    if coefficients.ndim != 2 or coefficients.shape[1] != 3:
        raise InputError(f"b must have shape (n, 3), got {coefficients.shape}")
    root = gram_root(B)
    return CartesianShape(coefficients @ root.Q.T, root.Q, root.nearest)
