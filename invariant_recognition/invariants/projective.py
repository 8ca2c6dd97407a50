"""Plane projective invariants (Forsyth et al. 1991, §II-A, §II-B, §VI).

Every function here returns numbers that do not change when all its
arguments are mapped by the same plane projectivity ``x' = H x`` (conics by
``H^-T C H^-1``, :func:`invariant_recognition.conic.transform_conic`).  Points
are ``(u, v)`` rows in any one frame (pixels or plane units); conics are 3x3
symmetric matrices in the same frame, at any scale and sign.

* **Conic pairs** (Example 7): with both conics scaled to ``det C = 1``,
  ``I1 = Tr(C1^-1 C2)`` and ``I2 = Tr(C2^-1 C1)``
  (:func:`conic_pair_invariants`).  Swapping the conics swaps ``I1`` and
  ``I2``; the symmetric functions of Example 10, ``S1 = I1 + I2`` and
  ``S2 = I1 I2`` (:func:`symmetric_pair_invariants`), do not change under
  the swap, so a pair can be indexed without knowing which conic is which.
* **Five coplanar points** (Example 6, §VI-C):
  ``I1 = (M431 M521) / (M421 M531)`` and ``I2 = (M421 M532) / (M432 M521)``
  where ``Mijk = det[p_i p_j p_k]`` of the homogeneous points ``p = (u, v,
  1)``, numbered from 1 (:func:`five_point_invariants`).
* **Cross ratio** of four collinear points ``A, B, C, D`` (Example 1):
  ``(AC / BC) / (AD / BD)`` with signed distances along the line
  (:func:`cross_ratio`).
* **Measurement with a distinguished conic** (Example 9, Eq. 3):
  ``f(x1, x2) = (x1^T c x2)^2 / ((x1^T c x1)(x2^T c x2))``
  (:func:`conic_point_invariant`), and the non-Euclidean distance of Eq. 13
  built on it: ``f = cosh^2(delta)`` when ``f > 1``, ``f = cos^2(delta)``
  otherwise (:func:`non_euclidean_distance`).

Degenerate configurations (singular conics, collinear or coincident point
triples, coincident or non-collinear points for the cross ratio, points on
the distinguished conic) raise :class:`GeometryError` naming the offending
points; nothing here divides by zero.

Numerics: every function first maps all its arguments by one common
similarity (translation to the features' mean, scaling to their spread).
That leaves the invariants unchanged and keeps them accurate to ~1e-10
relative even for small conics far from the pixel origin.
"""

from __future__ import annotations


import numpy as np

from ._algebra import (
    DEGENERACY_RTOL,
    adjugate6,
    as_points,
    check_triples,
    conditioned_conic_points,
    conditioned_pair6,
    conditioned_points,
    cross_ratio_1d,
    delta_from_f,
    det_one6,
    f_terms,
    homogeneous,
    line_positions,
    trace_product6,
    triple_dets,
)

__all__ = [
    "DEGENERACY_RTOL",
    "conic_pair_invariants",
    "symmetric_pair_invariants",
    "five_point_invariants",
    "cross_ratio",
    "conic_point_invariant",
    "non_euclidean_distance",
]



def conic_pair_invariants(c1: np.ndarray, c2: np.ndarray) -> tuple[float, float]:
    """``(I1, I2) = (Tr(C1^-1 C2), Tr(C2^-1 C1))`` with ``det C1 = det C2 = 1``.

    ``c1``, ``c2``: 3x3 conic matrices in one frame, any scale or sign.  Raises
    :class:`GeometryError` when either conic is degenerate (``|det C|`` below
    :data:`DEGENERACY_RTOL` times ``||C||_F^3`` after conditioning).
    """
    k1, k2, _ = conditioned_pair6(c1, c2)
    n1, n2 = det_one6(k1), det_one6(k2)
    # det N = 1, so N^-1 is the adjugate.
    return trace_product6(adjugate6(n1), n2), trace_product6(adjugate6(n2), n1)


def symmetric_pair_invariants(c1: np.ndarray, c2: np.ndarray) -> tuple[float, float]:
    """``(S1, S2) = (I1 + I2, I1 * I2)``: the pair invariants, order-free (Example 10)."""
    i1, i2 = conic_pair_invariants(c1, c2)
    return i1 + i2, i1 * i2


def five_point_invariants(points: np.ndarray) -> tuple[float, float]:
    """The two invariants ``(I1, I2)`` of five coplanar points (Example 6).

    ``points``: shape ``(5, 2)``, rows ``p1 .. p5`` in order (the labels
    matter: relabelling changes the values).  ``I1 = M431 M521 / (M421 M531)``,
    ``I2 = M421 M532 / (M432 M521)``, ``Mijk = det[p_i p_j p_k]``.  A regular
    pentagon labelled around its boundary gives ``(1/phi, phi^2) = (0.618,
    2.618)``, pattern A of Table XI.

    The seed asks for five points no three of which are collinear; every one
    of the ten triples is checked, and a triple whose area is below
    :data:`DEGENERACY_RTOL` times the square of its longest side (collinear
    or coincident points) raises :class:`GeometryError` naming it.
    """
    p = homogeneous(conditioned_points(as_points(points, 5, "five_point_invariants")))
    check_triples(p)
    m = triple_dets(p)
    i1 = m[4, 3, 1] * m[5, 2, 1] / (m[4, 2, 1] * m[5, 3, 1])
    i2 = m[4, 2, 1] * m[5, 3, 2] / (m[4, 3, 2] * m[5, 2, 1])
    return float(i1), float(i2)


def cross_ratio(points: np.ndarray, collinearity_tol: float = 1e-2) -> float:
    """Cross ratio ``(AC / BC) / (AD / BD)`` of four collinear points ``A, B, C, D``.

    ``points``: shape ``(4, 2)``, rows ``A, B, C, D``.  Distances are signed
    positions along the total-least-squares line through the four points (as
    in §VI-B, where detected corners are projected onto their fitted line
    first).  Four points at ``0, 1, 2, 3`` give ``4/3``; the value is ``1``,
    ``0`` or infinite exactly when two points coincide.

    Raises :class:`GeometryError` when a point lies farther than
    ``collinearity_tol`` times the points' extent from that line, and when
    two points coincide (their gap is below :data:`DEGENERACY_RTOL` times the
    extent); the message names the points.
    """
    t = line_positions(as_points(points, 4, "cross_ratio"), collinearity_tol)
    return cross_ratio_1d(t)


def conic_point_invariant(conic: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> float:
    """``f = (x1^T c x2)^2 / ((x1^T c x1)(x2^T c x2))`` of Eq. 3 (Example 9).

    ``conic``: 3x3 matrix of the distinguished conic; ``x1``, ``x2``: points
    ``(u, v)`` in the conic's frame.  Independent of the frame, of the
    conic's scale and of the order of the points.  ``f`` is negative when the
    points lie on opposite sides of the conic.  Raises :class:`GeometryError`
    when a point lies on the conic (``|x^T c x|`` below
    :data:`DEGENERACY_RTOL` times ``||c||_F |x|^2`` after conditioning).
    """
    c, _, p1, p2 = conditioned_conic_points(conic, x1, x2)
    return float(f_terms(c, p1, p2)[0])


def non_euclidean_distance(conic: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> float:
    """Projectively invariant distance ``delta(x1, x2)`` w.r.t. ``conic`` (Eq. 13).

    With ``f`` from :func:`conic_point_invariant`: ``delta = acosh(sqrt f)``
    when ``f > 1`` (e.g. two points inside an ellipse: the Cayley-Klein
    hyperbolic distance) and ``delta = acos(sqrt f)`` when ``0 <= f <= 1``.
    Dimensionless; ``delta(x, x) = 0``.  Raises :class:`GeometryError` when
    ``f < 0`` (points on opposite sides of the conic: no real distance) and
    when a point lies on the conic.
    """
    return delta_from_f(conic_point_invariant(conic, x1, x2))
