"""The algebra shared by :mod:`.projective` and :mod:`.uncertainty` (private to the package).

Conditioning similarities that centre and scale the features, the checks
and conditioning of point sets, the ``f`` terms of the measurement with a
distinguished conic, and symmetric 3x3 matrices as 6-tuples of floats for
the conic-pair invariants, which run for every pair of conics of every
frame.  Conventions and degeneracies are those of :mod:`.projective`.
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np

from ..conic import unit_conic
from ..errors import GeometryError, InputError

__all__ = [
    "DEGENERACY_RTOL",
    "adjugate6",
    "as_points",
    "check_triples",
    "conditioned_conic_points",
    "conditioned_pair",
    "conditioned_pair6",
    "conditioned_points",
    "conditioning_similarity",
    "cross_ratio_1d",
    "delta_from_f",
    "det_one6",
    "f_terms",
    "homogeneous",
    "line_positions",
    "trace_product6",
    "triple_dets",
]

#: Relative size below which a determinant, area, gap or conic value counts
#: as zero (degenerate).  Each check states what it is relative to.
DEGENERACY_RTOL = 1e-10


def conditioning_similarity(conics: list[np.ndarray], points: np.ndarray | None = None) -> np.ndarray:
    """Similarity ``T`` (3x3, ``x' = T x``) that centres and scales the features.

    The translation moves the mean of the given points and of the centres of
    the central conics to the origin; the scale makes their spread (RMS
    distance from that mean, plus the conics' mean ``sqrt(a b)``) one.  A
    projectivity applied to every argument leaves every invariant here
    unchanged, and after ``T`` the linear algebra is well conditioned.
    Returns the identity when there is nothing to measure.
    """
    pts = [] if points is None else [tuple(p) for p in np.asarray(points, dtype=float).reshape(-1, 2).tolist()]
    scale, mx, my = _similarity6([_sym6_of(np.asarray(c, dtype=float)) for c in conics], pts)
    return np.array([[1 / scale, 0, -mx / scale], [0, 1 / scale, -my / scale], [0, 0, 1]])


def as_points(points: np.ndarray, count: int, what: str) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.shape != (count, 2):
        raise InputError(f"{what} needs {count} points of shape ({count}, 2), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InputError(f"{what}: points must be finite, got {pts.tolist()}")
    return pts


def _as_point(point: np.ndarray, what: str) -> np.ndarray:
    pt = np.asarray(point, dtype=float)
    if pt.shape != (2,):
        raise InputError(f"{what} must be a point (u, v), got shape {pt.shape}")
    if not np.all(np.isfinite(pt)):
        raise InputError(f"{what} must be finite, got {pt.tolist()}")
    return pt


def _apply_to_conic(conic: np.ndarray, sim: np.ndarray) -> np.ndarray:
    """``T^-T C T^-1`` for a similarity ``T`` (inverse written out, no solve)."""
    inv = _similarity_inverse(sim)
    return inv.T @ conic @ inv


def _similarity_inverse(sim: np.ndarray) -> np.ndarray:
    s = sim[0, 0]
    return np.array([[1 / s, 0, -sim[0, 2] / s], [0, 1 / s, -sim[1, 2] / s], [0, 0, 1]])


def conditioned_pair(c1: np.ndarray, c2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both conics mapped by their common conditioning similarity ``T`` (unit norm), and ``T``."""
    k1, k2, (scale, mx, my) = conditioned_pair6(c1, c2)
    sim = np.array([[1 / scale, 0, -mx / scale], [0, 1 / scale, -my / scale], [0, 0, 1]])
    return _matrix6(k1), _matrix6(k2), sim


# Symmetric 3x3 matrices as 6-tuples (C00, C01, C11, C02, C12, C22) of
# Python floats: the conic-pair invariants are computed for every pair of
# conics in every frame, where a dozen tiny numpy calls would cost ten times
# the arithmetic.

_Sym6 = tuple[float, float, float, float, float, float]


def _sym6_of(mat: np.ndarray) -> _Sym6:
    m = mat.tolist()
    return (m[0][0], (m[0][1] + m[1][0]) / 2, m[1][1], (m[0][2] + m[2][0]) / 2, (m[1][2] + m[2][1]) / 2, m[2][2])


def _checked_sym6(conic: np.ndarray, what: str) -> _Sym6:
    mat = np.asarray(conic, dtype=float)
    if mat.shape != (3, 3):
        raise GeometryError(f"{what}: a conic is a 3x3 matrix, got shape {mat.shape}")
    if not np.isfinite(mat).all():
        raise GeometryError(f"{what}: conic matrix has NaN or infinite entries: {mat.tolist()}")
    q = _sym6_of(mat)
    if _norm6(q) == 0:
        raise GeometryError(f"{what}: conic matrix is zero")
    return q


def _norm6(q: _Sym6) -> float:
    a, b, c, d, e, f = q
    return math.sqrt(a * a + 2 * b * b + c * c + 2 * d * d + 2 * e * e + f * f)


def _det6(q: _Sym6) -> float:
    a, b, c, d, e, f = q
    return a * (c * f - e * e) - b * (b * f - e * d) + d * (b * e - c * d)


def adjugate6(q: _Sym6) -> _Sym6:
    a, b, c, d, e, f = q
    return (c * f - e * e, d * e - b * f, a * f - d * d, b * e - c * d, b * d - a * e, a * c - b * b)


def trace_product6(p: _Sym6, q: _Sym6) -> float:
    """``Tr(P Q)`` of two symmetric matrices."""
    return p[0] * q[0] + p[2] * q[2] + p[5] * q[5] + 2 * (p[1] * q[1] + p[3] * q[3] + p[4] * q[4])


def _scaled6(q: _Sym6, k: float) -> _Sym6:
    return (q[0] * k, q[1] * k, q[2] * k, q[3] * k, q[4] * k, q[5] * k)


def det_one6(q: _Sym6) -> _Sym6:
    """``q / det(q)^(1/3)`` (the normalisation of §II-A); ``q`` must not be singular."""
    det = _det6(q)
    return _scaled6(q, 1.0 / math.copysign(abs(det) ** (1 / 3), det))


def _matrix6(q: _Sym6) -> np.ndarray:
    a, b, c, d, e, f = q
    return np.array([[a, b, d], [b, c, e], [d, e, f]])


def _centre_size6(q: _Sym6) -> tuple[float, float, float] | None:
    """Centre ``(u, v)`` and ``sqrt(a b)``-like size of a central conic; None for parabola-like ones."""
    a, b, c, d, e, f = q
    det_q = a * c - b * b
    if abs(det_q) <= DEGENERACY_RTOL * (a * a + 2 * b * b + c * c):
        return None
    u = (b * e - c * d) / det_q
    v = (b * d - a * e) / det_q
    return u, v, abs(f + d * u + e * v) / math.sqrt(abs(det_q))


def _similarity6(conics: list[_Sym6], points: list[tuple[float, float]]) -> tuple[float, float, float]:
    """``(s, mx, my)`` of the conditioning similarity ``x' = (x - m) / s`` (see :func:`conditioning_similarity`)."""
    centres = list(points)
    sizes = []
    for q in conics:
        found = _centre_size6(q)
        if found is not None:
            centres.append(found[:2])
            sizes.append(found[2])
    if not centres:
        return 1.0, 0.0, 0.0
    mx = sum(p[0] for p in centres) / len(centres)
    my = sum(p[1] for p in centres) / len(centres)
    spread2 = sum((p[0] - mx) ** 2 + (p[1] - my) ** 2 for p in centres) / len(centres)
    if sizes:
        spread2 += sum(sizes) / len(sizes)
    scale = math.sqrt(spread2)
    if not (math.isfinite(scale) and scale > 0 and math.isfinite(mx) and math.isfinite(my)):
        return 1.0, 0.0, 0.0
    return scale, mx, my


def _transformed6(q: _Sym6, scale: float, mx: float, my: float) -> _Sym6:
    """The conic in the coordinates ``x' = (x - m) / s``, i.e. ``T^-T C T^-1`` with ``x = s x' + m``."""
    a, b, c, d, e, f = q
    s2 = scale * scale
    return (
        a * s2,
        b * s2,
        c * s2,
        scale * (a * mx + b * my + d),
        scale * (b * mx + c * my + e),
        a * mx * mx + 2 * b * mx * my + c * my * my + 2 * d * mx + 2 * e * my + f,
    )


def conditioned_pair6(c1: np.ndarray, c2: np.ndarray) -> tuple[_Sym6, _Sym6, tuple[float, float, float]]:
    """Both conics after the common conditioning similarity, at unit norm, and ``(s, mx, my)``.

    Raises :class:`GeometryError` when either is degenerate (``|det|`` at
    unit norm after conditioning at most :data:`DEGENERACY_RTOL`).
    """
    q1, q2 = _checked_sym6(c1, "first conic"), _checked_sym6(c2, "second conic")
    q1, q2 = _scaled6(q1, 1 / _norm6(q1)), _scaled6(q2, 1 / _norm6(q2))
    sim = _similarity6([q1, q2], [])
    out = []
    for name, orig, q in (("first", c1, q1), ("second", c2, q2)):
        k = _transformed6(q, *sim)
        k = _scaled6(k, 1 / _norm6(k))
        det = abs(_det6(k))
        if not det > DEGENERACY_RTOL:
            raise GeometryError(
                f"{name} conic is degenerate (|det C| = {det:.3g} at unit norm after conditioning): "
                f"{np.asarray(orig).tolist()}"
            )
        out.append(k)
    return out[0], out[1], sim


def conditioned_points(pts: np.ndarray) -> np.ndarray:
    sim = conditioning_similarity([], pts)
    return pts * sim[0, 0] + sim[:2, 2]


def homogeneous(pts: np.ndarray) -> np.ndarray:
    return np.column_stack([pts, np.ones(len(pts))])


def triple_dets(p: np.ndarray) -> dict[tuple[int, int, int], float]:
    """``Mijk`` for the six ordered triples used by Example 6, keyed ``m[i, j, k]`` (1-based)."""
    keys = [(4, 3, 1), (5, 2, 1), (4, 2, 1), (5, 3, 1), (5, 3, 2), (4, 3, 2)]
    return {k: float(np.linalg.det(p[[k[0] - 1, k[1] - 1, k[2] - 1]])) for k in keys}


def check_triples(p: np.ndarray) -> None:
    for i, j, k in combinations(range(5), 3):
        det = float(np.linalg.det(p[[i, j, k]]))
        side2 = max(
            float(np.sum((p[a, :2] - p[b, :2]) ** 2)) for a, b in ((i, j), (j, k), (i, k))
        )
        if abs(det) <= DEGENERACY_RTOL * side2:
            kind = "coincident" if side2 == 0 or _has_coincident(p, (i, j, k)) else "collinear"
            raise GeometryError(
                f"five-point invariants undefined: points {i + 1}, {j + 1}, {k + 1} are {kind} "
                f"(|det| = {abs(det):.3g}, longest side^2 = {side2:.3g})"
            )


def _has_coincident(p: np.ndarray, triple: tuple[int, int, int]) -> bool:
    i, j, k = triple
    pts = p[[i, j, k], :2]
    extent = float(np.ptp(pts, axis=0).max())
    return any(
        float(np.abs(pts[a] - pts[b]).max()) <= DEGENERACY_RTOL * extent for a, b in ((0, 1), (1, 2), (0, 2))
    )


def line_positions(pts: np.ndarray, collinearity_tol: float) -> np.ndarray:
    """Signed positions of ``pts`` along their total-least-squares line."""
    centred = pts - pts.mean(axis=0)
    _, svals, vt = np.linalg.svd(centred)
    direction, normal = vt[0], vt[1]
    extent = float(np.ptp(centred @ direction))
    if extent == 0:
        raise GeometryError(f"cross ratio undefined: all four points coincide at {pts[0].tolist()}")
    offsets = np.abs(centred @ normal)
    worst = int(np.argmax(offsets))
    if offsets[worst] > collinearity_tol * extent:
        raise GeometryError(
            f"cross ratio needs collinear points: point {'ABCD'[worst]} = {pts[worst].tolist()} lies "
            f"{offsets[worst]:.3g} from the line through them (extent {extent:.3g}, "
            f"tolerance {collinearity_tol:g} x extent)"
        )
    t = centred @ direction
    for a, b in combinations(range(4), 2):
        if abs(t[a] - t[b]) <= DEGENERACY_RTOL * extent:
            raise GeometryError(
                f"cross ratio undefined: points {'ABCD'[a]} and {'ABCD'[b]} coincide "
                f"({pts[a].tolist()} and {pts[b].tolist()})"
            )
    return t / extent


def cross_ratio_1d(t: np.ndarray) -> float:
    a, b, c, d = t
    return float(((c - a) * (d - b)) / ((c - b) * (d - a)))


def conditioned_conic_points(
    conic: np.ndarray, x1: np.ndarray, x2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    unit = unit_conic(conic, "distinguished conic")
    q1, q2 = _as_point(x1, "x1"), _as_point(x2, "x2")
    sim = conditioning_similarity([unit], np.array([q1, q2]))
    c = _apply_to_conic(unit, sim)
    c /= np.linalg.norm(c)
    p1, p2 = sim @ np.append(q1, 1.0), sim @ np.append(q2, 1.0)
    for name, orig, p in (("x1", q1, p1), ("x2", q2, p2)):
        value = float(p @ c @ p)
        if abs(value) <= DEGENERACY_RTOL * float(p @ p):
            raise GeometryError(
                f"{name} = {orig.tolist()} lies on the distinguished conic (x^T c x = {value:.3g}); "
                "the measurement of Eq. 3 is undefined"
            )
    return c, sim, p1, p2


def f_terms(c: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> tuple[float, float, float, float]:
    """``(f, x1^T c x2, x1^T c x1, x2^T c x2)`` for homogeneous points."""
    a = float(p1 @ c @ p2)
    b = float(p1 @ c @ p1)
    d = float(p2 @ c @ p2)
    return a * a / (b * d), a, b, d


def delta_from_f(f: float) -> float:
    if f < 0:
        raise GeometryError(
            f"non-Euclidean distance undefined: the points lie on opposite sides of the conic (f = {f:.6g} < 0)"
        )
    if f > 1:
        return math.acosh(math.sqrt(f))
    return math.acos(math.sqrt(f))
