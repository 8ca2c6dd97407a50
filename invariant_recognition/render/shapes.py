"""Shapes printed on a card, in millimetres of the card's plane frame.

Each shape is a filled region of one colour described by a signed distance
``sdf(X, Y)`` (mm, negative inside; exact or first-order accurate near the
boundary, of the right sign everywhere), which the rasteriser turns into
anti-aliased coverage, and by its :class:`EdgeCurve` list: the boundaries a
camera sees as edges, densely sampled, each with its conic (exact for
ellipses and circles, a fitted conic for other outlines).

Kinds:

- :class:`FilledEllipse` — one ellipse, one edge (an exact conic);
- :class:`Annulus` — the region between two nested ellipses (two exact edge
  conics); :func:`ring` makes a circle drawn with a thick stroke, whose two
  stroke edges are concentric circles;
- :class:`Gasket` — a non-conic outline (:class:`Superellipse` or
  :class:`RoundedPolygon`) with elliptical holes; the outline's conic is
  fitted to it (Forsyth et al. §III-B), the holes are exact.

Colours are BGR triples of grey levels (0..255).  Angles of ellipses are in
radians as in :class:`invariant_recognition.conic.Ellipse`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..conic import Ellipse, ellipse_to_matrix, sample_ellipse
from ..errors import GeometryError, InputError

__all__ = [
    "Colour",
    "EdgeCurve",
    "FilledEllipse",
    "Annulus",
    "ring",
    "Superellipse",
    "RoundedPolygon",
    "Gasket",
    "fit_conic_to_points",
]

#: A BGR colour in grey levels 0..255.
Colour = tuple[float, float, float]

#: Points per edge curve (enough for sub-0.01 mm chords on 100 mm outlines).
_EDGE_SAMPLES = 1440


@dataclass(frozen=True, eq=False)
class EdgeCurve:
    """One boundary of a shape: a closed curve on the card.

    ``points``: shape ``(n, 2)``, mm in the card's plane frame, in order
    along the curve.  ``conic``: 3x3 matrix in mm (unit Frobenius norm,
    negative inside).  ``exact``: True when the curve *is* the conic, False
    when the conic was fitted to a non-conic curve.
    """

    points: np.ndarray
    conic: np.ndarray
    exact: bool


def _ellipse_sdf(e: Ellipse, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """First-order signed distance to an ellipse (exact for circles), mm."""
    c, s = math.cos(e.theta), math.sin(e.theta)
    dx, dy = x - e.cx, y - e.cy
    u = (c * dx + s * dy) / e.a
    v = (-s * dx + c * dy) / e.b
    rho = np.sqrt(u * u + v * v)
    # g = rho - 1 is homogeneous of degree one; |grad g| in mm^-1.
    with np.errstate(invalid="ignore", divide="ignore"):
        gu, gv = u / (rho * e.a), v / (rho * e.b)
        grad = np.sqrt(gu * gu + gv * gv)
        out = (rho - 1.0) / grad
    return np.where(rho > 1e-12, out, -min(e.a, e.b))


def _ellipse_bounds(e: Ellipse) -> tuple[float, float, float, float]:
    c, s = math.cos(e.theta), math.sin(e.theta)
    hx = math.hypot(e.a * c, e.b * s)
    hy = math.hypot(e.a * s, e.b * c)
    return e.cx - hx, e.cy - hy, e.cx + hx, e.cy + hy


def _check_ellipse(e: Ellipse, what: str) -> None:
    if not (e.a > 0 and e.b > 0 and all(math.isfinite(v) for v in (e.cx, e.cy, e.a, e.b, e.theta))):
        raise InputError(f"{what}: ellipse needs finite parameters and positive axes, got {e}")


def _contains(outer: Ellipse, inner: Ellipse) -> bool:
    pts = sample_ellipse(inner, 720)
    return bool(np.all(_ellipse_sdf(outer, pts[:, 0], pts[:, 1]) < 0))


@dataclass(frozen=True, eq=False)
class FilledEllipse:
    """A filled ellipse (mm) of one colour."""

    ellipse: Ellipse
    colour: Colour = (30.0, 30.0, 30.0)

    def __post_init__(self) -> None:
        _check_ellipse(self.ellipse, "FilledEllipse")

    def sdf(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Signed distance in mm, negative inside."""
        return _ellipse_sdf(self.ellipse, x, y)

    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` in mm."""
        return _ellipse_bounds(self.ellipse)

    def edges(self) -> list[EdgeCurve]:
        """The one edge: the ellipse itself."""
        return [EdgeCurve(sample_ellipse(self.ellipse, _EDGE_SAMPLES), ellipse_to_matrix(self.ellipse), True)]


@dataclass(frozen=True, eq=False)
class Annulus:
    """The region between ``outer`` and ``inner`` (inside ``outer``), mm."""

    outer: Ellipse
    inner: Ellipse
    colour: Colour = (30.0, 30.0, 30.0)

    def __post_init__(self) -> None:
        _check_ellipse(self.outer, "Annulus outer")
        _check_ellipse(self.inner, "Annulus inner")
        if not _contains(self.outer, self.inner):
            raise GeometryError(f"annulus inner ellipse {self.inner} is not inside outer {self.outer}")

    def sdf(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Signed distance in mm, negative inside the band."""
        return np.maximum(_ellipse_sdf(self.outer, x, y), -_ellipse_sdf(self.inner, x, y))

    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` in mm."""
        return _ellipse_bounds(self.outer)

    def edges(self) -> list[EdgeCurve]:
        """Outer edge, then inner edge (both exact conics)."""
        return [
            EdgeCurve(sample_ellipse(e, _EDGE_SAMPLES), ellipse_to_matrix(e), True)
            for e in (self.outer, self.inner)
        ]


def ring(cx: float, cy: float, radius: float, width: float, colour: Colour = (30.0, 30.0, 30.0)) -> Annulus:
    """A circle of ``radius`` mm drawn with a stroke ``width`` mm wide.

    Its two edges are the concentric circles of radius ``radius ± width/2``.
    """
    if not 0 < width < 2 * radius:
        raise InputError(f"ring stroke width must be in (0, 2*radius) = (0, {2 * radius}) mm, got {width}")
    half = width / 2
    return Annulus(Ellipse(cx, cy, radius + half, radius + half, 0.0), Ellipse(cx, cy, radius - half, radius - half, 0.0), colour)


@dataclass(frozen=True)
class Superellipse:
    """``|u/a|^n + |v/b|^n = 1`` about ``(cx, cy)``, axes rotated by ``theta`` rad.

    ``n > 2`` gives a rounded rectangle-like outline (``n = 2`` would be an
    ellipse); lengths in mm.
    """

    cx: float
    cy: float
    a: float
    b: float
    n: float
    theta: float = 0.0

    def __post_init__(self) -> None:
        if not (self.a > 0 and self.b > 0 and self.n > 2):
            raise InputError(f"superellipse needs a, b > 0 and exponent n > 2, got a={self.a}, b={self.b}, n={self.n}")

    def _local(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(self.theta), math.sin(self.theta)
        dx, dy = x - self.cx, y - self.cy
        return c * dx + s * dy, -s * dx + c * dy

    def sdf(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """First-order signed distance, mm (negative inside)."""
        u, v = self._local(x, y)
        au, av = np.abs(u) / self.a, np.abs(v) / self.b
        total = au**self.n + av**self.n
        with np.errstate(invalid="ignore", divide="ignore"):
            g = total ** (1.0 / self.n)
            k = total ** (1.0 / self.n - 1.0)
            gu = k * au ** (self.n - 1) / self.a
            gv = k * av ** (self.n - 1) / self.b
            out = (g - 1.0) / np.sqrt(gu * gu + gv * gv)
        return np.where(total > 1e-24, out, -min(self.a, self.b))

    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` in mm (of the densely sampled outline)."""
        pts = self.boundary()
        return (*pts.min(axis=0), *pts.max(axis=0))

    def boundary(self, count: int = _EDGE_SAMPLES) -> np.ndarray:
        """``count`` points on the outline, shape ``(count, 2)``, mm."""
        t = np.linspace(0, 2 * np.pi, count, endpoint=False)
        ct, st = np.cos(t), np.sin(t)
        u = self.a * np.sign(ct) * np.abs(ct) ** (2.0 / self.n)
        v = self.b * np.sign(st) * np.abs(st) ** (2.0 / self.n)
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.column_stack([self.cx + c * u - s * v, self.cy + s * u + c * v])


@dataclass(frozen=True)
class RoundedPolygon:
    """A regular polygon with rounded corners, mm.

    ``sides`` >= 3, ``radius``: circumradius of the sharp polygon, ``corner``:
    radius of the corner arcs (< the inradius), ``theta``: rotation in rad of
    the first vertex from +X.
    """

    cx: float
    cy: float
    sides: int
    radius: float
    corner: float
    theta: float = 0.0

    def __post_init__(self) -> None:
        inradius = self.radius * math.cos(math.pi / max(self.sides, 3))
        if self.sides < 3 or not (0 < self.corner < inradius):
            raise InputError(
                f"rounded polygon needs >= 3 sides and 0 < corner < inradius {inradius:.3g} mm, "
                f"got sides={self.sides}, corner={self.corner}"
            )

    def _core_vertices(self) -> np.ndarray:
        # The polygon inset by the corner radius: the rounded outline is its
        # offset by `corner`.
        half = math.pi / self.sides
        inset = (self.radius * math.cos(half) - self.corner) / math.cos(half)
        ang = self.theta + 2 * np.pi * np.arange(self.sides) / self.sides
        return np.column_stack([self.cx + inset * np.cos(ang), self.cy + inset * np.sin(ang)])

    def sdf(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Exact signed distance, mm (negative inside)."""
        verts = self._core_vertices()
        nxt = np.roll(verts, -1, axis=0)
        inside = np.full(np.shape(x), -np.inf)
        dist = np.full(np.shape(x), np.inf)
        for p, q in zip(verts, nxt):
            edge = q - p
            length = float(np.hypot(*edge))
            normal = np.array([edge[1], -edge[0]]) / length  # outward for counter-clockwise vertices
            inside = np.maximum(inside, (x - p[0]) * normal[0] + (y - p[1]) * normal[1])
            along = np.clip(((x - p[0]) * edge[0] + (y - p[1]) * edge[1]) / length**2, 0.0, 1.0)
            dist = np.minimum(dist, np.hypot(x - p[0] - along * edge[0], y - p[1] - along * edge[1]))
        core = np.where(inside > 0, dist, inside)
        return core - self.corner

    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` in mm (of the densely sampled outline)."""
        pts = self.boundary()
        return (*pts.min(axis=0), *pts.max(axis=0))

    def boundary(self, count: int = _EDGE_SAMPLES) -> np.ndarray:
        """About ``count`` points along the outline (arcs and straight sides), mm."""
        verts = self._core_vertices()
        per_side = max(count // self.sides, 8)
        pts = []
        for i, v in enumerate(verts):
            # Arc around vertex i from the normal of side (i-1, i) to that of (i, i+1).
            a0 = self.theta + 2 * math.pi * (i - 0.5) / self.sides
            arc = np.linspace(a0, a0 + 2 * math.pi / self.sides, per_side // 2, endpoint=False)
            pts.append(np.column_stack([v[0] + self.corner * np.cos(arc), v[1] + self.corner * np.sin(arc)]))
            w = verts[(i + 1) % self.sides]
            n_out = np.array([math.cos(a0 + 2 * math.pi / self.sides), math.sin(a0 + 2 * math.pi / self.sides)])
            s = np.linspace(0, 1, per_side - per_side // 2, endpoint=False)[:, None]
            pts.append(v + self.corner * n_out + s * (w - v))
        return np.vstack(pts)


@dataclass(frozen=True, eq=False)
class Gasket:
    """A flat part with a non-conic outline and elliptical holes (mm)."""

    outline: Superellipse | RoundedPolygon
    holes: tuple[Ellipse, ...] = field(default_factory=tuple)
    colour: Colour = (40.0, 40.0, 40.0)

    def __post_init__(self) -> None:
        for hole in self.holes:
            _check_ellipse(hole, "Gasket hole")
            pts = sample_ellipse(hole, 360)
            if not np.all(self.outline.sdf(pts[:, 0], pts[:, 1]) < 0):
                raise GeometryError(f"gasket hole {hole} is not inside its outline")

    def sdf(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Signed distance in mm, negative on the material."""
        out = self.outline.sdf(x, y)
        for hole in self.holes:
            out = np.maximum(out, -_ellipse_sdf(hole, x, y))
        return out

    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` in mm."""
        return self.outline.bounds()

    def edges(self) -> list[EdgeCurve]:
        """The outline (with its fitted conic, ``exact=False``), then each hole."""
        outline = self.outline.boundary()
        out = [EdgeCurve(outline, fit_conic_to_points(outline), False)]
        out += [EdgeCurve(sample_ellipse(h, _EDGE_SAMPLES), ellipse_to_matrix(h), True) for h in self.holes]
        return out


def fit_conic_to_points(points: np.ndarray) -> np.ndarray:
    """Least-squares conic through a closed curve's points (Bookstein's constraint).

    Minimises the algebraic distance ``sum (x_i^T C x_i)^2`` over points
    resampled uniformly by arc length, subject to ``A^2 + B^2/2 + C^2 = 1``
    for ``A x^2 + B xy + C y^2 + ...`` — a normalisation invariant under
    Euclidean motions of the plane, so the fit moves with the curve
    (Forsyth et al. §III-B, Theorem 1 for the Euclidean subgroup).  Returns
    the matrix at unit Frobenius norm, negative inside.
    """
    pts = _resample_closed(np.asarray(points, dtype=float), 720)
    centre = pts.mean(axis=0)
    scale = np.sqrt(np.mean(np.sum((pts - centre) ** 2, axis=1)))
    if not scale > 0:
        raise GeometryError("cannot fit a conic to coincident points")
    q = (pts - centre) / scale  # fit in a well-conditioned frame, then undo
    x, y = q[:, 0], q[:, 1]
    quad = np.column_stack([x * x, math.sqrt(2.0) * x * y, y * y])
    lin = np.column_stack([x, y, np.ones_like(x)])
    # Eliminate the linear part: lin_coeffs = -(L^T L)^-1 L^T Q quad_coeffs.
    proj = np.linalg.solve(lin.T @ lin, lin.T @ quad)
    reduced = quad - lin @ proj
    evals, evecs = np.linalg.eigh(reduced.T @ reduced)
    qc = evecs[:, 0]
    lc = -proj @ qc
    # qc = (A, B / sqrt 2, C), so |qc| = 1 is Bookstein's constraint and
    # the matrix's off-diagonal B / 2 is qc[1] / sqrt 2.
    off = qc[1] / math.sqrt(2.0)
    local = np.array([[qc[0], off, lc[0] / 2], [off, qc[2], lc[1] / 2], [lc[0] / 2, lc[1] / 2, lc[2]]])
    to_local = np.array([[1 / scale, 0, -centre[0] / scale], [0, 1 / scale, -centre[1] / scale], [0, 0, 1]])
    mat = to_local.T @ local @ to_local
    mat = mat / np.linalg.norm(mat)
    hom = np.array([centre[0], centre[1], 1.0])
    return -mat if hom @ mat @ hom > 0 else mat


def _resample_closed(points: np.ndarray, count: int) -> np.ndarray:
    closed = np.vstack([points, points[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    target = np.linspace(0.0, arc[-1], count, endpoint=False)
    return np.column_stack([np.interp(target, arc, closed[:, 0]), np.interp(target, arc, closed[:, 1])])
