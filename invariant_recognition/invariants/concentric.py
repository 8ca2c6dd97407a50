"""Concentric homothetic conic pairs: the pairs whose invariants hold only a scale ratio.

Two concentric, homothetic ellipses (concentric circles, the two edges of a
ring, an elliptical annulus) satisfy ``C2 ~ C1 + mu l l^T`` with ``l`` the
line at infinity: they touch twice, at the two complex points where ``l``
meets ``C1``.  Their pencil ``C1^-1 C2`` has a repeated eigenvalue, their
pair invariants ``(I1, I2)`` depend on the ratio of their sizes only, and
the projectivities that keep both (the affine "rotations" of the ellipses'
own metric) form a one-parameter group.  So the homographies carrying such
a model pair onto its image are a one-parameter family (Forsyth et al.
§IV-A needs four points in general position, which a double contact does
not give): such a pair identifies its label by one ratio and does not fix
the plane's homography.

Double contact is a projective property; this module tests it in the
Euclidean form it takes where it is measured:

- ``offset``: distance between the two centres over the smaller semi-minor
  axis (0 for concentric ellipses);
- ``shape``: ``||N1 - N2||_F / ||N1||_F`` with ``N = Q / sqrt(det Q)`` the
  quadratic part of each conic at unit determinant (0 for homothetic
  ellipses: same axis ratio and orientation).

A model pair (metric plane coordinates, exact up to the digits of its model
file) is concentric homothetic within :data:`MODEL_TOLERANCE`; an image pair
(fitted to noisy edges, seen in perspective, which moves the centres apart
by a fraction of the stroke and keeps the shapes nearly homothetic) within
:data:`IMAGE_TOLERANCE`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ..conic import ellipse_rows

__all__ = ["ConcentricTolerance", "EllipseShapes", "MODEL_TOLERANCE", "IMAGE_TOLERANCE", "ellipse_shapes",
           "concentric_table", "concentric_pair_flags", "concentric_pairs"]


class ConcentricTolerance(NamedTuple):
    """Largest ``offset`` (centre distance / smaller semi-minor axis) and ``shape`` (relative, dimensionless)."""

    offset: float
    shape: float


#: Model conics: exact to the precision of a model file's numbers.
MODEL_TOLERANCE = ConcentricTolerance(1e-3, 1e-3)
#: Image conics: the centres of a perspective view of a ring separate by a
#: fraction of its smaller semi-minor axis, and thin fitted ellipses at high
#: slant differ in shape by tens of percent; two ellipses that are not
#: concentric lie several semi-minor axes apart.
IMAGE_TOLERANCE = ConcentricTolerance(0.5, 0.5)


class EllipseShapes(NamedTuple):
    """Per conic: ``centres`` (n, 2), semi-axes ``minor`` and ``major`` (n,), ``normal`` (n, 2, 2) ``Q / sqrt(det Q)``.

    In the conics' units; NaN rows for conics that are not real ellipses.
    """

    centres: np.ndarray
    minor: np.ndarray
    normal: np.ndarray
    major: np.ndarray


def ellipse_shapes(conics: Sequence[np.ndarray]) -> EllipseShapes:
    """The centres, semi-minor axes and unit-determinant quadratic parts of ``conics`` (3x3, any units)."""
    n = len(conics)
    centres = np.full((n, 2), np.nan)
    minor = np.full(n, np.nan)
    major = np.full(n, np.nan)
    normal = np.full((n, 2, 2), np.nan)
    if n:
        index, rows = ellipse_rows(np.array(conics, dtype=float).reshape(n, 3, 3))
        centres[index] = rows[:, :2]
        minor[index] = np.minimum(rows[:, 2], rows[:, 3])
        major[index] = np.maximum(rows[:, 2], rows[:, 3])
        ratio = rows[:, 3] / rows[:, 2]  # b / a
        c, s = np.cos(rows[:, 4]), np.sin(rows[:, 4])
        # Q ~ R diag(1/a^2, 1/b^2) R^T, at unit determinant R diag(b/a, a/b) R^T.
        p, q = ratio, 1.0 / ratio
        normal[index, 0, 0] = p * c * c + q * s * s
        normal[index, 1, 1] = p * s * s + q * c * c
        normal[index, 0, 1] = normal[index, 1, 0] = (p - q) * c * s
    return EllipseShapes(centres, minor, normal, major)


def concentric_table(shapes: EllipseShapes, tolerance: ConcentricTolerance) -> np.ndarray:
    """(n, n) bool: conics ``a`` and ``b`` are concentric and homothetic within ``tolerance`` (diagonal False)."""
    centres, minor, normal, _ = shapes
    offset = np.linalg.norm(centres[:, None] - centres[None], axis=2) / np.minimum(minor[:, None], minor[None])
    size = np.linalg.norm(normal.reshape(-1, 4), axis=1)
    shape = np.linalg.norm((normal[:, None] - normal[None]).reshape(len(minor), len(minor), 4), axis=2) / size[:, None]
    with np.errstate(invalid="ignore"):
        out = (offset <= tolerance.offset) & (shape <= tolerance.shape)
    np.fill_diagonal(out, False)
    return out



def concentric_pair_flags(shapes: EllipseShapes, tolerance: ConcentricTolerance, first: np.ndarray,
                          second: np.ndarray) -> np.ndarray:
    """(k,) bool: :func:`concentric_table` at the pairs ``(first[k], second[k])`` alone (False where they are one
    conic), for a frame that tests a few pairs of each conic rather than all."""
    centres, minor, normal, _ = shapes
    a, b = np.asarray(first, dtype=np.intp), np.asarray(second, dtype=np.intp)
    with np.errstate(invalid="ignore", divide="ignore"):
        offset = np.linalg.norm(centres[a] - centres[b], axis=1) / np.minimum(minor[a], minor[b])
        size = np.linalg.norm(normal[a].reshape(len(a), 4), axis=1)
        shape = np.linalg.norm((normal[a] - normal[b]).reshape(len(a), 4), axis=1) / size
        return (offset <= tolerance.offset) & (shape <= tolerance.shape) & (a != b)

def concentric_pairs(conics: Sequence[np.ndarray], tolerance: ConcentricTolerance = MODEL_TOLERANCE
                     ) -> frozenset[tuple[int, int]]:
    """The pairs ``(i, j)``, ``i < j``, of ``conics`` that are concentric and homothetic within ``tolerance``."""
    table = concentric_table(ellipse_shapes(conics), tolerance)
    first, second = np.nonzero(np.triu(table, 1))
    return frozenset(zip(first.tolist(), second.tolist()))
