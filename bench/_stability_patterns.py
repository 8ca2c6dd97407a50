"""The test patterns of ``bench_stability.py`` (plane frame, mm) and their design values.

Polygons and discs, the cross-ratio squares of Table X, the five-point
pentagons of Table XI, the paper's four pentagons of Tables XII-XIII (base
conics solved by Newton, placed by :class:`PentagonLayout`) and the disc
pattern; ``bench_stability.py``'s docstring describes each.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from invariant_recognition.conic import (
    Ellipse,
    ellipse_to_matrix,
    matrix_to_ellipse,
    transform_conic,
)
from invariant_recognition.invariants.projective import (
    conic_pair_invariants,
    cross_ratio,
)



# Shapes and patterns (plane frame, mm) ----------------------------------------

#: Grey levels of the white paper and the black ink.
WHITE, BLACK = 220.0, 35.0


@dataclass(frozen=True)
class Polygon:
    """Convex polygon, vertices in order (either orientation), filled with ``grey``."""

    vertices: np.ndarray
    grey: float

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        v = self.vertices
        sign = np.sign(_signed_area(v))
        inside = np.ones(x.shape, dtype=bool)
        for (x0, y0), (x1, y1) in zip(v, np.roll(v, -1, axis=0)):
            inside &= sign * ((x1 - x0) * (y - y0) - (y1 - y0) * (x - x0)) >= 0
        return inside


@dataclass(frozen=True)
class Disc:
    """Filled ellipse."""

    ellipse: Ellipse
    grey: float

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c = ellipse_to_matrix(self.ellipse)
        q = c[0, 0] * x * x + 2 * c[0, 1] * x * y + c[1, 1] * y * y + 2 * c[0, 2] * x + 2 * c[1, 2] * y + c[2, 2]
        return q < 0


@dataclass
class Pattern:
    """Shapes painted in order, plus the design features measured on them.

    ``polygons``: name -> vertex array (mm) of each polygon whose corners are
    measured; ``conics``: name -> design ellipse of each measured conic.
    """

    name: str
    shapes: list
    polygons: dict[str, np.ndarray] = field(default_factory=dict)
    conics: dict[str, Ellipse] = field(default_factory=dict)


def _signed_area(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _square(cx: float, cy: float, half: float) -> np.ndarray:
    """Corners counter-clockwise from the upper-left ``(cx - h, cy + h)``."""
    return np.array([[cx - half, cy + half], [cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half]])


def _cross_ratio_orbit(value: float) -> list[float]:
    v = value
    return [v, 1 / v, 1 - v, 1 / (1 - v), v / (v - 1), (v - 1) / v]


def cross_ratio_design(value: float, inner: float = 6.0, outer: float = 24.0) -> tuple[np.ndarray, tuple[int, ...]]:
    """Half-sizes (ascending, mm) of four concentric squares and the label order giving ``value``.

    Positions ``0, g, 1 - g, 1`` (scaled to ``[inner, outer]``) have the
    ascending cross ratio ``(1 - g)^2 / (1 - 2 g)``; of the members of
    ``value``'s permutation orbit above 1, the one giving the most even
    spacing (``g`` nearest 1/3) is used, then the labelling ``A, B, C, D``
    that yields ``value`` itself.
    """
    best = None
    for lam in _cross_ratio_orbit(value):
        if lam <= 1:
            continue
        g = -(lam - 1) + math.sqrt((lam - 1) ** 2 + (lam - 1))
        if best is None or abs(g - 1 / 3) < abs(best - 1 / 3):
            best = g
    t = inner + (outer - inner) * np.array([0.0, best, 1 - best, 1.0])
    for order in itertools.permutations(range(4)):
        pts = np.column_stack([t[list(order)], np.zeros(4)])
        if abs(cross_ratio(pts) - value) < 1e-9 * value:
            return t, order
    raise RuntimeError(f"no labelling of {t} gives cross ratio {value}")


def cross_ratio_pattern() -> tuple[Pattern, dict[str, tuple[float, list[str]]]]:
    pattern = Pattern("cross_ratio", [])
    labels: dict[str, tuple[float, list[str]]] = {}
    for name, value, cx in (("cr_A", 8 / 3, -60.0), ("cr_B", 12.0, 0.0), ("cr_C", 4.0, 60.0)):
        halves, order = cross_ratio_design(value)
        for k, half in enumerate(halves[::-1]):  # outermost first: black, white, black, white
            square = _square(cx, 0.0, float(half))
            pattern.shapes.append(Polygon(square, BLACK if k % 2 == 0 else WHITE))
            pattern.polygons[f"{name}/{len(halves) - 1 - k}"] = square
        labels[name] = (value, [f"{name}/{i}" for i in order])
    return pattern, labels


def _fifth_point(base: np.ndarray, i1: float, i2: float) -> np.ndarray:
    """``p5`` with five-point invariants ``(i1, i2)`` given ``p1..p4`` (two linear equations)."""
    p = np.column_stack([base, np.ones(4)])

    def det(i: int, j: int, k: int) -> float:
        return float(np.linalg.det(p[[i - 1, j - 1, k - 1]]))

    def row(j: int, k: int) -> np.ndarray:  # M5jk = row . p5
        return np.cross(p[j - 1], p[k - 1])

    e1 = det(4, 3, 1) * row(2, 1) - i1 * det(4, 2, 1) * row(3, 1)
    e2 = det(4, 2, 1) * row(3, 2) - i2 * det(4, 3, 2) * row(2, 1)
    x = np.cross(e1, e2)
    with np.errstate(divide="ignore", invalid="ignore"):  # parallel lines: p5 at infinity (rejected)
        return x[:2] / x[2]


def _min_angle_deg(v: np.ndarray) -> float:
    """Smallest interior angle of a polygon, or 0 when it is not convex."""
    n = len(v)
    sign = np.sign(_signed_area(v))
    angles = []
    for k in range(n):
        a, b, c = v[k - 1], v[k], v[(k + 1) % n]
        u, w = a - b, c - b
        if sign * (w[0] * u[1] - w[1] * u[0]) <= 0:  # reflex or straight turn
            return 0.0
        angles.append(math.degrees(math.acos(np.dot(u, w) / (np.linalg.norm(u) * np.linalg.norm(w)))))
    return min(angles)


def _max_angle_deg(v: np.ndarray) -> float:
    """Largest interior angle of a convex polygon."""
    n = len(v)
    out = []
    for k in range(n):
        u, w = v[k - 1] - v[k], v[(k + 1) % n] - v[k]
        out.append(math.degrees(math.acos(np.dot(u, w) / (np.linalg.norm(u) * np.linalg.norm(w)))))
    return max(out)


def pentagon_design(i1: float, i2: float, radius: float) -> np.ndarray:
    """Vertices ``p1..p5`` (label order, mm) of a convex pentagon with invariants ``(i1, i2)``.

    Labels 1-4 are put near the corners of a regular pentagon (every
    labelling with ``p1`` first, corners moved by -18, 0 or 18 degrees),
    ``p5`` is solved linearly; the roundest convex result is kept (score:
    the smallest interior angle, three times the smallest exterior angle --
    a corner near 180 degrees is not detectable -- and 200 times the
    shortest-to-longest side ratio, whichever is least).  The
    labels need not run around the boundary.
    """
    best, best_score = None, -1.0
    for rest in itertools.permutations(range(1, 5)):
        perm = np.array((0,) + rest)
        for deltas in itertools.product((-18, 0, 18), repeat=4):
            angles = np.radians(90 + 72 * perm[:4] + np.array(deltas))
            base = np.column_stack([np.cos(angles), np.sin(angles)])
            p5 = _fifth_point(base, i1, i2)
            if not np.all(np.isfinite(p5)) or np.linalg.norm(p5) > 1.6:
                continue
            labelled = np.vstack([base, p5])
            outline = boundary_order(labelled)
            sides = np.linalg.norm(outline - np.roll(outline, -1, axis=0), axis=1)
            score = min(_min_angle_deg(outline), 3 * (180 - _max_angle_deg(outline)), 200 * sides.min() / sides.max())
            if score > best_score:
                best, best_score = labelled, score
    if best is None:
        raise RuntimeError(f"no convex pentagon found for ({i1}, {i2})")
    best = best - best.mean(axis=0)
    return best * radius / np.linalg.norm(best, axis=1).max()


def boundary_order(vertices: np.ndarray) -> np.ndarray:
    """The vertices sorted by angle about their centroid (the outline of a convex polygon)."""
    rel = vertices - vertices.mean(axis=0)
    return vertices[np.argsort(np.arctan2(rel[:, 1], rel[:, 0]))]


PAPER_FIVE = {"A": (0.618, 2.618), "B": (0.401, 4.41), "C": (0.858, 1.197)}  # Table XI design values


def five_point_pattern() -> Pattern:
    pattern = Pattern("five_points", [])
    phi = (1 + math.sqrt(5)) / 2
    designs = {"A": (1 / phi, phi**2), "B": PAPER_FIVE["B"], "C": PAPER_FIVE["C"]}
    for (name, (i1, i2)), cx in zip(designs.items(), (-62.0, 0.0, 62.0)):
        v = pentagon_design(i1, i2, 26.0) + [cx, 0.0]
        pattern.shapes.append(Polygon(boundary_order(v), BLACK))
        pattern.polygons[name] = v
    return pattern


def _newton(func, x0: np.ndarray, iterations: int = 60) -> np.ndarray:
    """Damped Newton with forward-difference Jacobian; raises if it does not converge."""
    x = np.asarray(x0, dtype=float)
    for _ in range(iterations):
        f = func(x)
        if np.abs(f).max() < 1e-12:
            return x
        jac = np.column_stack([(func(x + d) - f) / 1e-8 for d in np.eye(len(x)) * 1e-8])
        x = x + np.clip(np.linalg.lstsq(jac, -f, rcond=None)[0], -0.05, 0.05)
    raise RuntimeError(f"design solve did not converge (residual {np.abs(func(x)).max():.3g})")


PAPER_CONICS = {"AB": (4.47, 5.46), "AD": (-30.4, -70.1), "CD": (9.02, 6.46)}  # Table XII design values


def conic_pattern(radius_a: float = 36.0) -> Pattern:
    """Discs for Table XII: A holding B, and D inside an elongated ellipse C, solved for its design values.

    A is a circle of ``radius_a`` mm; B a concentric circle inside it (one
    equation, ``I1 = 4.47``: a concentric pair has one degree of freedom, so
    ``I2`` comes out 5.454 against the paper's 5.46); D a circle beside A,
    its radius and centre distance solved for both AD values; C an ellipse
    concentric with D and *containing* it, its two semi-axes solved for
    both CD values (``C`` = 6.10 x 1.57 times D's radius, major axis along
    the plane's x).  The nesting is forced by the values, not chosen: CD's
    pencil has three real positive eigenvalues, which two disjoint ovals
    cannot give, so C and D must nest (or cross at four points); of the two
    nestings, C inside D would be 0.257 x 0.164 of D (5.6 x 3.6 px at
    26 cm: too small to fit), D inside C is the one where both are large.
    """
    unit = ellipse_to_matrix(Ellipse(0.0, 0.0, 1.0, 1.0, 0.0))
    # AB: concentric circles, inner radius r = s^1.5 with I1 = 2/s + s^2.
    s = _newton(lambda x: np.array([2 / x[0] + x[0] ** 2 - PAPER_CONICS["AB"][0]]), np.array([0.47]))[0]
    r_b = s**1.5
    # AD: disjoint circles, radius r and centre distance t (both equations).
    def ad(x: np.ndarray) -> np.ndarray:
        return np.array(conic_pair_invariants(unit, ellipse_to_matrix(Ellipse(x[1], 0.0, x[0], x[0], 0.0)))) - PAPER_CONICS["AD"]

    r_d, dist = _newton(ad, np.array([0.31, 4.0]))
    # CD: ellipse C around D (unit), concentric, axes solved.
    def cd(x: np.ndarray) -> np.ndarray:
        outer = ellipse_to_matrix(Ellipse(0.0, 0.0, abs(x[0]), abs(x[1]), 0.0))
        return np.array(conic_pair_invariants(outer, unit)) - PAPER_CONICS["CD"]

    c_a, c_b = np.abs(_newton(cd, np.array([6.1, 1.57])))
    ya = -dist * radius_a / 2
    yd = ya + dist * radius_a
    rd = r_d * radius_a
    ellipses = {
        "A": Ellipse(0.0, ya, radius_a, radius_a, 0.0),
        "B": Ellipse(0.0, ya, r_b * radius_a, r_b * radius_a, 0.0),
        "D": Ellipse(0.0, yd, rd, rd, 0.0),
        "C": Ellipse(0.0, yd, max(c_a, c_b) * rd, min(c_a, c_b) * rd, 0.0),
    }
    pattern = Pattern("conics", [], conics=ellipses)
    for name, grey in (("A", BLACK), ("B", WHITE), ("C", BLACK), ("D", WHITE)):
        pattern.shapes.append(Disc(ellipses[name], grey))
    return pattern


@dataclass(frozen=True)
class PentagonLayout:
    """Where the pentagon pattern's conics and corners are (angles in degrees, lengths in mm).

    The conics are built in the frame where A is the unit circle.  ``b_motion``
    and ``d_motion`` are projective motions *preserving A* (rotation phi1,
    hyperbolic translation t along the x axis, rotation phi2, applied right
    to left: :func:`_circle_motion`), applied to the solved base conics B0,
    D0; ``c_motion`` is one preserving D (the same motion in D's own
    unit-circle frame) applied to the base C0.  Such motions leave every pair
    invariant unchanged, so AB, AD and CD keep the values the bases were
    solved for wherever the motions put B, C and D.  ``scale``,
    ``rotation_deg``, ``shift`` and ``stretch`` (factor along the direction
    ``stretch_deg``) then take the unit frame to the plane.  ``angles``: the
    eccentric anomalies of each pentagon's five corners on its ellipse,
    counted from the major axis (``Ellipse.theta``).
    """

    b_motion: tuple[float, float, float]
    d_motion: tuple[float, float, float]
    c_motion: tuple[float, float, float]
    scale: float
    rotation_deg: float
    shift: tuple[float, float]
    stretch: float
    stretch_deg: float
    angles: dict[str, tuple[float, ...]]


#: Found by ``bench/search_pentagon_layout.py`` (CMA-ES over these numbers,
#: then rounded) for the smallest largest first-order sigma/|I| of the six
#: pair invariants at 0 and 60 deg slant, with 8 mm between pentagons,
#: interior angles 55-135 deg, sides of at least 10 mm, corner-to-centroid
#: radii of 15-42 mm and every corner in the image from 0 to 70 deg (it
#: predicts sigma/|I| <= 5.8e-3 for 0.05 px of edge-point scatter).  Any
#: values give the design invariants exactly; these make the pentagons
#: measurable.
PENTAGON_LAYOUT = PentagonLayout(
    b_motion=(-36.39, -0.2340, -17.73),
    d_motion=(-6.0, -0.0941, 8.72),
    c_motion=(-8.84, -0.0794, 84.66),
    scale=25.37,
    rotation_deg=-13.96,
    shift=(-46.32, -11.08),
    stretch=0.8123,
    stretch_deg=45.61,
    angles={"A": (29.4, 118.0, 180.4, 248.2, 350.0), "B": (277.7, 335.6, 0.3, 23.5, 82.1),
            "C": (284.5, 338.9, 0.4, 20.7, 75.0), "D": (52.8, 108.0, 188.1, 243.0, 349.7)},
)


DISTANCE_REFERENCE = "C"  # Table XIII: the conic through C's corners ...
DISTANCE_POINTS = "D"  # ... and the corners x1..x4 of D (inside C)


def _circle_motion(phi1_deg: float, t: float, phi2_deg: float) -> np.ndarray:
    """3x3 projective map preserving the unit circle: rotation, hyperbolic translation ``t`` along x, rotation."""
    def rot(deg: float) -> np.ndarray:
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    boost = np.array([[math.cosh(t), 0.0, math.sinh(t)], [0.0, 1.0, 0.0], [math.sinh(t), 0.0, math.cosh(t)]])
    return rot(phi1_deg) @ boost @ rot(phi2_deg)


def _ellipse_frame(conic: np.ndarray) -> np.ndarray:
    """Affine map taking the unit circle to the ellipse ``conic`` (axes along ``Ellipse.theta``)."""
    e = matrix_to_ellipse(conic)
    c, s = math.cos(e.theta), math.sin(e.theta)
    return np.array([[e.a * c, -e.b * s, e.cx], [e.a * s, e.b * c, e.cy], [0.0, 0.0, 1.0]])


def pentagon_base_conics() -> dict[str, np.ndarray]:
    """Base conics in A's unit-circle frame with Table XII's values (A, B0, D0) and C0 in D0's unit frame.

    - **AB** has a complex pair of pencil eigenvalues, so A and B cross at
      two real points; close to the double contact of a unit circle inside a
      3.1 : 1 ellipse touching it at two points.  B0: the ellipse of semi-axes
      1 (along x) and ``a`` (along y), centre ``(c, 0)``; ``a``, ``c`` solved.
    - **AD**: disjoint (two negative eigenvalues): D0 the circle of radius
      ``r`` centred at ``(t, 0)``; ``r``, ``t`` solved.
    - **CD**: three real positive eigenvalues, nested; for pentagons that
      cannot overlap, D inside C (C0 = the concentric ellipse of semi-axes
      ``p``, ``q`` times D's radius; ``p``, ``q`` solved).
    """
    unit = ellipse_to_matrix(Ellipse(0.0, 0.0, 1.0, 1.0, 0.0))

    def ab(x: np.ndarray) -> np.ndarray:
        b0 = ellipse_to_matrix(Ellipse(x[1], 0.0, abs(x[0]), 1.0, math.pi / 2))
        return np.array(conic_pair_invariants(unit, b0)) - PAPER_CONICS["AB"]

    a, c = _newton(ab, np.array([3.1, 0.1]))

    def ad(x: np.ndarray) -> np.ndarray:
        d0 = ellipse_to_matrix(Ellipse(x[1], 0.0, x[0], x[0], 0.0))
        return np.array(conic_pair_invariants(unit, d0)) - PAPER_CONICS["AD"]

    r, t = _newton(ad, np.array([0.31, 4.0]))

    def cd(x: np.ndarray) -> np.ndarray:
        outer = ellipse_to_matrix(Ellipse(0.0, 0.0, abs(x[0]), abs(x[1]), 0.0))
        return np.array(conic_pair_invariants(outer, unit)) - PAPER_CONICS["CD"]

    p, q = np.abs(_newton(cd, np.array([6.1, 1.57])))
    return {
        "A": unit,
        "B": ellipse_to_matrix(Ellipse(c, 0.0, abs(a), 1.0, math.pi / 2)),
        "D": ellipse_to_matrix(Ellipse(t, 0.0, r, r, 0.0)),
        "C": ellipse_to_matrix(Ellipse(0.0, 0.0, p, q, 0.0)),
    }


def pentagon_conic_pattern(layout: PentagonLayout | None = None) -> Pattern:
    """Four black pentagons A-D whose corners' conics have Table XII's design values (the paper's pattern).

    The corners are points of the conics of :func:`pentagon_base_conics`
    placed by ``layout`` (default :data:`PENTAGON_LAYOUT`); the pattern's
    ``polygons`` are the corners in label order, its ``conics`` the ellipses
    they lie on (for reference; the bench measures the conics through the
    detected corners).
    """
    lay = layout or PENTAGON_LAYOUT
    base = pentagon_base_conics()
    d = transform_conic(base["D"], _circle_motion(*lay.d_motion))
    unit_frame = {
        "A": base["A"],
        "B": transform_conic(base["B"], _circle_motion(*lay.b_motion)),
        "D": d,
        "C": transform_conic(base["C"], _ellipse_frame(d) @ _circle_motion(*lay.c_motion)),
    }
    rot = math.radians(lay.rotation_deg)
    c, s = math.cos(rot), math.sin(rot)
    to_plane = np.array([[lay.scale * c, -lay.scale * s, lay.shift[0]], [lay.scale * s, lay.scale * c, lay.shift[1]],
                         [0.0, 0.0, 1.0]])
    psi = math.radians(lay.stretch_deg)
    cp, sp = math.cos(psi), math.sin(psi)
    turn = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    to_plane = to_plane @ turn @ np.diag([lay.stretch, 1.0, 1.0]) @ turn.T
    pattern = Pattern("pentagon_conics", [])
    for name in "ABCD":
        e = matrix_to_ellipse(transform_conic(unit_frame[name], to_plane))
        u = np.radians(np.sort(np.mod(lay.angles[name], 360.0)))
        ct, st = math.cos(e.theta), math.sin(e.theta)
        x, y = e.a * np.cos(u), e.b * np.sin(u)
        corners = np.column_stack([e.cx + ct * x - st * y, e.cy + st * x + ct * y])
        pattern.shapes.append(Polygon(corners, BLACK))
        pattern.polygons[name] = corners
        pattern.conics[name] = e
    return pattern


def design_residual(design: dict[str, np.ndarray]) -> float:
    """Largest |design value - Table XII's| over the three pairs."""
    return max(float(np.abs(design[pair] - np.array(PAPER_CONICS[pair])).max()) for pair in PAPER_CONICS)
