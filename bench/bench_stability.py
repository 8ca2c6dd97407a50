"""Stability of the plane projective invariants: the experiment of Forsyth et al. §VI.

Four test patterns, each imaged in the paper's three sequences (§VI-A):

- **rotation**: pattern 26 cm from the camera, rotated about the vertical
  axis from 0 to 80 degrees in 5-degree steps (angle between the optical axis
  and the pattern normal);
- **reduction**: the rotation images resampled to 75 % by linear
  interpolation (``cv2.resize``, ``INTER_LINEAR``);
- **translation**: the pattern fronto-parallel, moved along the optical axis
  from 26 to 210 cm.

Patterns (plane units mm; design values computed from the geometry):

- ``cross_ratio`` (Table X): three sets of four concentric squares,
  alternately black and white, sized so that the cross ratio of their
  corners along the diagonal is 8/3, 12 and 4; each set gives two values
  per image (the four upper-left and the four lower-right corners, projected
  onto the line fitted to all eight, as in the paper).
- ``five_points`` (Table XI): three black pentagons, A regular (0.618,
  2.618), B and C built (fifth vertex solved linearly in the canonical frame
  of the first four) to the paper's design values (0.401, 4.41) and
  (0.858, 1.197).
- ``pentagon_conics`` (Tables XII and XIII; the paper's pattern, §VI-D:
  "four pentagons.  The vertices of each pentagon define a unique
  ellipse"): four black pentagons A, B, C, D; each conic is the one
  through a pentagon's five corners.  Table XII's values fix how the conics
  lie: AB's pencil has a complex pair of eigenvalues (A and B cross at two
  points, close to the double contact of a circle inside a 3.1 : 1
  ellipse), AD's two negative ones (disjoint), CD's three positive ones
  (nested; with pentagons that must not overlap, D inside C).  So B's
  conic surrounds most of A's and C's surrounds D's, and the corners of B
  and C sit on the parts of their conics away from A and D.  The base
  conics are solved by Newton (:func:`pentagon_base_conics`), then placed
  by projective motions that preserve A (or D) and so every invariant
  (:class:`PentagonLayout`); the placement and the corners' positions on
  their ellipses came from an offline search for the smallest first-order
  sigma with measurable pentagons (:data:`PENTAGON_LAYOUT`,
  ``bench/search_pentagon_layout.py``).  Corner-to-
  centroid radii A 25, B 42, C 41, D 19 mm (the five-point pentagons: 26);
  shortest sides 14, 12, 11, 13 mm; corners 68-135 deg.  The residual of
  the design (conics through the design corners against Table XII) is
  printed.  Table XIII: distances between corners x1..x4 of D with the
  conic through C's corners (our choice; the paper does not say which of
  its points it used, so its figures are for scale).
- ``conics`` (Table XII again, on discs, measured both on the bench
  renderer and through the project's renderer and detector, which is what
  the recognition system uses): a black disc A (radius 36 mm, 69 px at
  26 cm) holding a white disc B (11.6 mm, 22 px), concentric, ``I1 = 4.47``
  solved (a concentric pair has one degree of freedom: ``I2`` is 5.454
  against the paper's 5.46); a white disc D (11.3 mm, 22 px), its radius and
  distance from A solved for AD, inside a black ellipse C (68.9 x 17.7 mm,
  132 x 34 px), concentric, both CD values solved.  Until this version C
  was an ellipse *inside* D, 0.257 x 0.164 of D's radius (5.6 x 3.6 px at
  26 cm): too few edge pixels, the detector lost it beyond 30 deg and CD's
  sigma/I was 3-6e-3.  CD's values force C and D to nest or to cross at
  four points (two disjoint ovals give negative eigenvalues, so "C beside
  D" is impossible), and D inside C is the nesting in which both are large.  The black ring between
  them is 6.4 mm wide (12 px at 26 cm, 2 px at 175 cm), so at the far end of
  the translation sequence D's and C's edges blur together and AD and CD
  degrade there.

Camera: 640 x 484 px (the paper's frame grabber), f = 500 px, principal
point at the centre.  Images are rendered exactly (analytic inside tests at
89 points of a Fibonacci lattice in every pixel an edge crosses, so edges in
any direction are placed to ~1/89 px; a square grid would quantise
axis-aligned edges to its spacing), then blurred (Gaussian,
sigma 0.8 px), given Gaussian noise (sigma 2 grey levels) and quantised to
8 bits.  This renderer is the bench's own because the project renderer
(``invariant_recognition/render``) draws ellipses and rounded outlines but
no sharp polygons; the conic pattern is also rendered by the project's
renderer (below).

Features:

- **points** are polygon corners found as intersections of edge lines:
  Otsu threshold -> ``cv2.findContours`` -> ``cv2.approxPolyDP`` for the
  coarse polygon -> sub-pixel edge points along each side (mid-level
  crossing of the intensity profile across the edge, bicubic sampling --
  bilinear would bias the crossing by up to 0.05 px with the sub-pixel
  phase -- re-centred once; points whose profile has less than 70 % of the
  image contrast, i.e. a neighbouring edge inside it, are dropped) ->
  total-least-squares line per side -> corners, the whole done twice.
  Ellipse centres are not used (the image of a centre is not the centre
  of the image ellipse).
- **conics** are fitted to sub-pixel edge points taken across the coarse
  ``cv2.fitEllipse`` of each contour, moved outwards by ``sigma^2 kappa / 2``
  (the mid-level contour of a blurred curved edge lies inside it; ``sigma``
  is the image's edge blur measured on its longest boundary, ``kappa`` the
  curvature), with the project's conic fitter
  (``invariant_recognition.fitting.fit_conic``, which also gives the 6x6
  covariance used for the first-order prediction) when it is importable,
  else ``cv2.fitEllipseAMS``.  The disc pattern's Table XII is printed a
  second time for the project's own pipeline: ``render.scene.render_frame``
  (A-B and C-D as annuli on a card) and ``detector.detect_conics``, when
  both are importable.
- **five-point conics** (pentagon pattern): the conic through a pentagon's
  five refined corners (null vector of the 5 x 6 design matrix), with its
  6x6 covariance propagated to first order from the corners' 2x2
  covariances (:func:`conic_through_points`).

Correspondence is given (as in the paper, "points are uniquely labelled"):
features are matched to the design by the known homography.

Output, per table: the design values (ours, then the paper's), mean +- std
per motion range for our runs with the paper's figures under them, the
"All" row and sigma/|I| (and, for the conic pairs, sigma/I^2 as the
paper's last row of Table XII; under Table XII also the paper's "All" row
and the sigma/|I| it implies), the first-order sigma predicted by
:mod:`invariant_recognition.uncertainty` from the fitted features, and,
under each Table XII, the stability target per pair for that pattern:
"AB met" / "AB NOT met" for sigma/|I| <= 2e-3 over rotation 0-60 deg (a
pair not measured at every angle up to 60 deg is not met).

Which pattern the target speaks for: the recognition system's conics are
fitted to edge curves, as the disc pattern's are (through the project's
renderer and detector); the pentagon pattern reproduces the paper's own
construction, a conic through exactly five detected corners, whose sigma
grows with I^2 (§VI-D).  With it the paper's own "All" row gives
sigma/|I| of 2.2e-3 to 1.7e-2, every one of the six above 2e-3, so the
pentagon lines compare our corners and five-point conics with the paper's,
and the disc lines carry the target.

Run: ``.venv/bin/python bench/bench_stability.py [--quick] [--seed N]``
(about a minute on one core, 230 images; ``--quick`` uses 10-degree steps
and every other distance, 120 images in about 25 s).
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import sys
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from invariant_recognition.conic import (  # noqa: E402
    Ellipse,
    ellipse_to_matrix,
    matrix_to_ellipse,
    transform_conic,
)
from invariant_recognition.errors import GeometryError, InvariantRecognitionError  # noqa: E402
from invariant_recognition.invariants import (  # noqa: E402
    conic_pair_invariants,
    cross_ratio,
    five_point_invariants,
    non_euclidean_distance,
)
from invariant_recognition.uncertainty import (  # noqa: E402
    cross_ratio_covariance,
    five_point_invariants_covariance,
    non_euclidean_distance_covariance,
    pair_invariants_covariance,
)

from invariant_recognition.fitting import fit_conic  # noqa: E402

# Camera and imaging model -----------------------------------------------------

WIDTH, HEIGHT = 640, 484
FOCAL = 500.0
K = np.array([[FOCAL, 0.0, (WIDTH - 1) / 2], [0.0, FOCAL, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])
BLUR_SIGMA = 0.8  # px
NOISE_SIGMA = 2.0  # grey levels
WHITE, BLACK = 220.0, 35.0
SUPERSAMPLE = (89, 55)  # Fibonacci lattice: 89 samples per edge pixel, 89 distinct offsets on every axis

ROTATION_DISTANCE = 260.0  # mm
ROTATIONS = list(range(0, 81, 5))  # deg
DISTANCES = [260, 320, 400, 500, 620, 760, 920, 1100, 1300, 1500, 1750, 2100]  # mm
REDUCTION = 0.75
#: Full image -> reduced image pixels: cv2.resize maps x_small = (x + 0.5) * s - 0.5.
REDUCE = np.array([[REDUCTION, 0, 0.5 * REDUCTION - 0.5], [0, REDUCTION, 0.5 * REDUCTION - 0.5], [0, 0, 1]])
TARGET_SIGMA_REL = 2e-3  # conic-pair sigma/|I| up to 60 deg


# Shapes and patterns (plane frame, mm) ----------------------------------------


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
            outline = _boundary_order(labelled)
            sides = np.linalg.norm(outline - np.roll(outline, -1, axis=0), axis=1)
            score = min(_min_angle_deg(outline), 3 * (180 - _max_angle_deg(outline)), 200 * sides.min() / sides.max())
            if score > best_score:
                best, best_score = labelled, score
    if best is None:
        raise RuntimeError(f"no convex pentagon found for ({i1}, {i2})")
    best = best - best.mean(axis=0)
    return best * radius / np.linalg.norm(best, axis=1).max()


def _boundary_order(vertices: np.ndarray) -> np.ndarray:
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
        pattern.shapes.append(Polygon(_boundary_order(v), BLACK))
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
    nestings, C inside D would be 0.257 x 0.164 of D (that was this
    pattern's C until now, 5.6 x 3.6 px at 26 cm: too small to fit, lost
    beyond 30 deg), D inside C is the one where both are large.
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


def _design_residual(design: dict[str, np.ndarray]) -> float:
    """Largest |design value - Table XII's| over the three pairs."""
    return max(float(np.abs(design[pair] - np.array(PAPER_CONICS[pair])).max()) for pair in PAPER_CONICS)


# Rendering ----------------------------------------------------------------------


def homography(slant_deg: float, distance: float) -> np.ndarray:
    """Plane (mm) -> image (px): pattern centre on the optical axis, rotated about the vertical axis."""
    a = math.radians(slant_deg)
    rot = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    return K @ np.column_stack([rot[:, 0], rot[:, 1], [0.0, 0.0, distance]])


def _top_labels(shapes: list, hinv: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Index of the topmost shape at image points ``(u, v)``; -1 for the white background."""
    w = hinv[2, 0] * u + hinv[2, 1] * v + hinv[2, 2]
    x = (hinv[0, 0] * u + hinv[0, 1] * v + hinv[0, 2]) / w
    y = (hinv[1, 0] * u + hinv[1, 1] * v + hinv[1, 2]) / w
    labels = np.full(u.shape, -1, dtype=np.int32)
    visible = w > 0  # in front of the camera
    for k, shape in enumerate(shapes):
        labels[visible & shape.contains(x, y)] = k
    return labels


def render(pattern: Pattern, hom: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """8-bit grey image of ``pattern`` seen through ``hom`` (exact coverage, blur, noise)."""
    hinv = np.linalg.inv(hom)
    palette = np.array([WHITE] + [s.grey for s in pattern.shapes])
    uc, vc = np.meshgrid(np.arange(WIDTH + 1) - 0.5, np.arange(HEIGHT + 1) - 0.5)
    corners = _top_labels(pattern.shapes, hinv, uc, vc)
    a, b, c, d = corners[:-1, :-1], corners[1:, :-1], corners[:-1, 1:], corners[1:, 1:]
    mixed = ((a != b) | (a != c) | (a != d)).astype(np.uint8)
    mixed = cv2.dilate(mixed, np.ones((3, 3), np.uint8)).astype(bool)
    image = palette[a + 1].astype(float)
    rows, cols = np.nonzero(mixed)
    count, step = SUPERSAMPLE
    du = (np.arange(count) + 0.5) / count - 0.5
    dv = ((np.arange(count) * step) % count + 0.5) / count - 0.5
    for start in range(0, len(rows), 20000):
        r, q = rows[start : start + 20000], cols[start : start + 20000]
        labels = _top_labels(pattern.shapes, hinv, q[:, None] + du[None, :], r[:, None] + dv[None, :])
        image[r, q] = palette[labels + 1].mean(axis=1)
    image = cv2.GaussianBlur(image, (0, 0), BLUR_SIGMA)
    image += rng.normal(0.0, NOISE_SIGMA, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


# Feature extraction --------------------------------------------------------------


#: An edge point needs a grey-level step across its profile of at least this
#: fraction of the image contrast (the Otsu classes' means): a neighbouring
#: edge inside the profile lowers the step and would bias the crossing.
MIN_STEP_FRACTION = 0.7


def _contours(image: np.ndarray) -> tuple[list[np.ndarray], float]:
    """Boundaries of the dark regions (Otsu threshold) and the smallest usable edge step (grey levels)."""
    threshold, mask = cv2.threshold(image, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    dark = image[mask > 0]
    light = image[mask == 0]
    contrast = float(light.mean() - dark.mean()) if len(dark) and len(light) else 0.0
    found, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    return [c.reshape(-1, 2).astype(float) for c in found if len(c) >= 12], MIN_STEP_FRACTION * contrast


def _subpixel_edges(
    image: np.ndarray, points: np.ndarray, normals: np.ndarray, min_step: float, half: float = 2.5
) -> np.ndarray:
    """Where the grey level crosses its mid level along each normal (rows of the result, px).

    Profiles of +-``half`` px (bilinear samples every 1/4 px) are taken twice:
    once about the given points, then again centred on the first crossing,
    so that the mid level (mean of the profile's two ends) is not biased by
    a start point off the edge.  Points without a crossing, or whose
    profile's ends differ by less than ``min_step`` grey levels, are dropped.
    """
    image32 = image.astype(np.float32)
    pts = np.asarray(points, dtype=float)
    keep = np.ones(len(pts), dtype=bool)
    for _ in range(2):
        offsets, ok = _crossings(image32, pts, normals, half, min_step)
        pts = pts + np.nan_to_num(offsets)[:, None] * normals
        keep &= ok
    return pts[keep]


def _crossings(
    image32: np.ndarray, points: np.ndarray, normals: np.ndarray, half: float, min_step: float
) -> tuple[np.ndarray, np.ndarray]:
    """Offset along each normal of the mid-level crossing nearest the point, and whether there is one."""
    steps = np.arange(-half, half + 1e-9, 0.25)
    xs = (points[:, 0:1] + steps[None, :] * normals[:, 0:1]).astype(np.float32)
    ys = (points[:, 1:2] + steps[None, :] * normals[:, 1:2]).astype(np.float32)
    prof = cv2.remap(image32, xs, ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE).astype(float)
    level = (prof[:, :2].mean(axis=1) + prof[:, -2:].mean(axis=1)) / 2
    diff = prof - level[:, None]
    centre = (len(steps) - 1) / 2
    offsets = np.full(len(points), np.nan)
    for k in range(len(points)):
        crossings = np.nonzero(np.sign(diff[k, :-1]) * np.sign(diff[k, 1:]) < 0)[0]
        if len(crossings) == 0 or abs(prof[k, 0] - prof[k, -1]) < min_step:
            continue
        j = crossings[np.argmin(np.abs(crossings + 0.5 - centre))]
        frac = diff[k, j] / (diff[k, j] - diff[k, j + 1])
        offsets[k] = steps[j] + frac * 0.25
    return offsets, np.isfinite(offsets)


@dataclass(frozen=True)
class Corners:
    """Refined polygon corners and their first-order 2x2 covariances (px, px^2)."""

    points: np.ndarray
    covariances: np.ndarray


def _fit_line(pts: np.ndarray) -> tuple[np.ndarray, float, float, np.ndarray, float]:
    """TLS line ``n . x = c``: normal, offset, residual sigma, centroid, RMS spread along it."""
    centroid = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centroid)
    direction, normal = vt[0], vt[1]
    resid = (pts - centroid) @ normal
    sigma = float(np.sqrt(resid @ resid / max(len(pts) - 2, 1)))
    spread = float(np.sqrt(np.mean(((pts - centroid) @ direction) ** 2)))
    return normal, float(normal @ centroid), sigma, centroid, spread


def polygon_corners(
    image: np.ndarray, contour: np.ndarray, count: int, min_step: float, replace_coarse: bool = False
) -> Corners | None:
    """``count`` corners of the polygon outlined by ``contour``, or None when it is not one.

    The coarse polygon of ``cv2.approxPolyDP`` (:func:`_coarse_polygon`)
    gives the sides; each side is
    measured between 15 % and 85 % of its length (away from the blurred
    corners), and the measurement is repeated once between the refined
    corners.  ``approxPolyDP`` puts a vertex on a contour pixel, which near
    an obtuse corner can be several pixels from it, so that a short side's
    profiles miss its edge; with ``replace_coarse``, when a side fails on
    the coarse polygon the coarse corners are re-placed at the intersections
    of lines fitted to the contour pixels of each side
    (:func:`_contour_polygon`) and the sides measured again.  The pentagon
    conic pattern needs that (corners up to 135 deg next to 11-14 mm sides:
    without it A, B or D were lost at 0, 30, 50 and 60 deg); the other
    patterns do not use it, because there the only polygons it rescued were
    squares too small to measure (cross ratio sigma/I 0.005 -> 0.018).
    """
    curve = contour.astype(np.float32).reshape(-1, 1, 2)
    vertices = _coarse_polygon(curve, count)
    if vertices is None:
        return None
    corners = None
    for attempt in range(2):
        lines = _side_lines(image, vertices, min_step)
        if lines is None and attempt == 0 and replace_coarse:
            vertices = _contour_polygon(contour, vertices)
            lines = None if vertices is None else _side_lines(image, vertices, min_step)
        if lines is None:
            return None
        corners = _intersect_sides(lines)
        if corners is None:
            return None
        vertices = corners.points
    return corners


def _contour_polygon(contour: np.ndarray, vertices: np.ndarray) -> np.ndarray | None:
    """Corners of the lines fitted (TLS) to the contour pixels of each side of a coarse polygon, or None.

    Each side's pixels are those of the contour between the nearest
    contour points to its two coarse vertices, less a fifth at each end.
    """
    idx = [int(np.argmin(np.linalg.norm(contour - v, axis=1))) for v in vertices]
    n, count = len(contour), len(vertices)
    lines = []
    for k in range(count):
        start, stop = idx[k], idx[(k + 1) % count]
        span = (stop - start) % n
        if span < 10:
            return None
        picked = contour[(start + np.arange(int(0.2 * span), int(0.8 * span) + 1)) % n]
        normal, offset = _fit_line(picked)[:2]
        lines.append((normal, offset))
    out = []
    for k in range(count):
        (n1, c1), (n2, c2) = lines[k - 1], lines[k]
        mat = np.array([n1, n2])
        if abs(np.linalg.det(mat)) < 1e-6:
            return None
        out.append(np.linalg.solve(mat, [c1, c2]))
    return np.array(out)


def _coarse_polygon(curve: np.ndarray, count: int) -> np.ndarray | None:
    """``cv2.approxPolyDP`` vertices, the tolerance stepped from 2 % of the perimeter until there are ``count``."""
    perimeter = cv2.arcLength(curve, True)
    vertices = cv2.approxPolyDP(curve, 0.02 * perimeter, True)
    # Ragged small contours give too many vertices (coarser tolerance);
    # corners near 180 degrees are merged (finer tolerance).
    ladder = (0.03, 0.045, 0.06) if len(vertices) > count else (0.014, 0.01, 0.007)
    for eps in ladder:
        if len(vertices) == count:
            break
        vertices = cv2.approxPolyDP(curve, eps * perimeter, True)
    return vertices.reshape(-1, 2).astype(float) if len(vertices) == count else None


def _side_lines(image: np.ndarray, vertices: np.ndarray, min_step: float) -> list[tuple] | None:
    """TLS line of each side (see :func:`_fit_line`, plus the point count); None if a side is unusable."""
    count = len(vertices)
    lines = []
    for k in range(count):
        a, b = vertices[k], vertices[(k + 1) % count]
        length = float(np.linalg.norm(b - a))
        if length < 6:
            return None
        tangent = (b - a) / length
        normal = np.array([-tangent[1], tangent[0]])
        t = np.linspace(0.15, 0.85, max(int(1.4 * length), 6))
        edge = _subpixel_edges(image, a + t[:, None] * (b - a), np.repeat(normal[None], len(t), axis=0), min_step)
        if len(edge) < max(5, 0.6 * len(t)):
            return None
        lines.append(_fit_line(edge) + (len(edge),))
    return lines


def _intersect_sides(lines: list[tuple]) -> Corners | None:
    points, covs = [], []
    for k in range(len(lines)):
        (n1, c1, s1, m1, w1, k1), (n2, c2, s2, m2, w2, k2) = lines[k - 1], lines[k]
        mat = np.array([n1, n2])
        if abs(np.linalg.det(mat)) < 1e-6:
            return None
        corner = np.linalg.solve(mat, [c1, c2])
        # Displacement of each line at the corner: offset plus tilt times the
        # lever arm from the line's centroid (TLS: var offset = s^2 / n,
        # var angle = s^2 / (n w^2)).  Lines are independent; corners sharing
        # a line are correlated, which this per-corner covariance ignores.
        var = [
            s**2 / n * (1 + float(np.sum((corner - m) ** 2)) / max(w**2, 1e-12))
            for s, m, w, n in ((s1, m1, w1, k1), (s2, m2, w2, k2))
        ]
        inv = np.linalg.inv(mat)
        points.append(corner)
        covs.append(inv @ np.diag(var) @ inv.T)
    return Corners(np.array(points), np.array(covs))


@dataclass(frozen=True)
class MeasuredConic:
    """A conic of a test pattern measured in an image (unit Frobenius, px) and its covariance (or None)."""

    matrix: np.ndarray
    covariance: np.ndarray | None


def fit_contour_conic(
    image: np.ndarray, contour: np.ndarray, min_step: float, blur: float | None = None
) -> MeasuredConic | None:
    """Conic of a closed elliptical contour, refined to sub-pixel edges.

    Edge points are taken across the coarse ``cv2.fitEllipse`` of the
    contour.  The mid-level contour of a blurred curved edge lies inside the
    true edge by ``sigma^2 kappa / 2`` (``sigma``: the edge's blur, px, given
    as ``blur`` or measured from this contour's profiles; ``kappa``:
    curvature), which matters for small ellipses; the points are moved back
    by that much along the first fit's normals and the conic is fitted
    again.
    """
    (cx, cy), (w, h), angle = cv2.fitEllipse(contour.astype(np.float32))
    if min(w, h) < 4:
        return None
    coarse = ellipse_to_matrix(Ellipse(cx, cy, w / 2, h / 2, math.radians(angle)))
    count = int(max(40, 2 * math.pi * max(w, h) / 2))
    pts = _sample_rect_ellipse(cx, cy, w, h, angle, count)
    half = min(2.5, 0.3 * min(w, h))
    normals = _conic_normals(coarse, pts)
    edge = _subpixel_edges(image, pts, normals, min_step, half=half)
    if len(edge) < max(12, 0.6 * count):
        return None
    first = _fit(edge)
    if blur is None:
        blur = _blur_width(image, edge, _conic_normals(first.matrix, edge), half)
    return _fit(_curvature_corrected(first.matrix, edge, blur**2))


def image_blur(image: np.ndarray, contours: list[np.ndarray], min_step: float) -> float | None:
    """Blur (px) of the image's edges, measured on its longest contour's ellipse.

    Profiles across a small ellipse are too short to measure the blur (they
    are cut at 0.3 of its minor axis), so one figure per image, from the
    longest boundary, serves every conic in it.
    """
    if not contours:
        return None
    longest = max(contours, key=len)
    (cx, cy), (w, h), angle = cv2.fitEllipse(longest.astype(np.float32))
    if min(w, h) < 20:
        return None
    coarse = ellipse_to_matrix(Ellipse(cx, cy, w / 2, h / 2, math.radians(angle)))
    pts = _sample_rect_ellipse(cx, cy, w, h, angle, 200)
    edge = _subpixel_edges(image, pts, _conic_normals(coarse, pts), min_step)
    if len(edge) < 50:
        return None
    return _blur_width(image, edge, _conic_normals(coarse, edge), 2.5)


def _sample_rect_ellipse(cx: float, cy: float, w: float, h: float, angle_deg: float, count: int) -> np.ndarray:
    """``count`` points on the ellipse of a ``cv2.fitEllipse`` rotated rectangle (px)."""
    t = np.linspace(0, 2 * math.pi, count, endpoint=False)
    th = math.radians(angle_deg)
    return np.column_stack(
        [cx + w / 2 * np.cos(t) * math.cos(th) - h / 2 * np.sin(t) * math.sin(th),
         cy + w / 2 * np.cos(t) * math.sin(th) + h / 2 * np.sin(t) * math.cos(th)]
    )


def _fit(points: np.ndarray) -> MeasuredConic:
    fit = fit_conic(points)
    return MeasuredConic(fit.matrix, fit.covariance)


def _conic_normals(conic: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Unit normals of the conic's level curves at ``pts``, pointing to where ``x^T C x`` grows."""
    grad = np.column_stack([pts, np.ones(len(pts))]) @ conic[:, :2]
    return grad / np.linalg.norm(grad, axis=1, keepdims=True)


def _blur_width(image: np.ndarray, points: np.ndarray, normals: np.ndarray, half: float) -> float:
    """Median standard deviation (px) of the intensity derivative across the edge at ``points``."""
    steps = np.arange(-half, half + 1e-9, 0.125)
    xs = (points[:, 0:1] + steps[None, :] * normals[:, 0:1]).astype(np.float32)
    ys = (points[:, 1:2] + steps[None, :] * normals[:, 1:2]).astype(np.float32)
    prof = cv2.remap(image.astype(np.float32), xs, ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    deriv = np.abs(np.diff(prof.astype(float), axis=1))
    mids = (steps[:-1] + steps[1:]) / 2
    weight = deriv.sum(axis=1)
    mean = (deriv * mids).sum(axis=1) / weight
    var = (deriv * (mids[None, :] - mean[:, None]) ** 2).sum(axis=1) / weight
    return float(np.sqrt(np.median(var)))


def _curvature_corrected(conic: np.ndarray, pts: np.ndarray, sigma2: float) -> np.ndarray:
    """``pts`` moved outwards (away from the centres of curvature) by ``sigma2 * kappa / 2``."""
    hom = np.column_stack([pts, np.ones(len(pts))])
    grad = 2 * hom @ conic[:, :2]
    norm = np.linalg.norm(grad, axis=1)
    tangent = np.column_stack([-grad[:, 1], grad[:, 0]]) / norm[:, None]
    kappa = np.abs(np.einsum("ij,jk,ik->i", tangent, 2 * conic[:2, :2], tangent)) / norm
    outward = grad / norm[:, None] * -np.sign(hom.mean(axis=0) @ conic @ hom.mean(axis=0))
    return pts + (sigma2 * kappa / 2)[:, None] * outward


# The conic through five points ------------------------------------------------------


def conic_through_points(
    points: np.ndarray, covariances: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """The conic through five points, at unit Frobenius norm, and its 6x6 covariance.

    ``points``: shape (5, 2) in any frame (px here); ``covariances``: their
    2x2 covariances, shape (5, 2, 2), or None.  The conic is the null
    vector of the 5 x 6 design matrix ``[u^2, uv, v^2, u, v, 1]``, solved
    in a similarity frame (centroid, mean distance sqrt 2) and mapped back;
    its covariance is ``J diag(cov_i) J^T`` with the analytic ``J`` of the
    null vector (``dk = -M^+ dM k``) carried through the change of frame and
    the normalisation, in the layout of :mod:`invariant_recognition.uncertainty`
    (coefficients ``(a, b, c, d, e, f)`` of the unit-norm matrix).  Raises
    :class:`GeometryError` when the five points do not fix one conic (four
    collinear or coincident points).
    """
    pts = np.asarray(points, dtype=float)
    mean = pts.mean(axis=0)
    spread = float(np.sqrt(((pts - mean) ** 2).sum(axis=1)).mean())
    if pts.shape != (5, 2) or not np.all(np.isfinite(pts)) or spread <= 0:
        raise GeometryError(f"conic through five points needs five distinct finite points, got {pts.tolist()}")
    scale = math.sqrt(2) / spread
    x, y = ((pts - mean) * scale).T
    design = np.column_stack([x * x, x * y, y * y, x, y, np.ones(5)])
    _, sv, vt = np.linalg.svd(design)
    if sv[-1] < 1e-9 * sv[0]:
        raise GeometryError(f"five points {pts.tolist()} do not fix one conic (four of them collinear?)")
    k = vt[-1]
    frame = np.array([[scale, 0.0, -scale * mean[0]], [0.0, scale, -scale * mean[1]], [0.0, 0.0, 1.0]])
    lift = _coefficient_congruence(frame)
    raw = lift @ k
    norm = float(np.linalg.norm(_coefficient_matrix(raw)))
    coeffs = raw / norm
    if covariances is None:
        return _coefficient_matrix(coeffs), None
    pinv = np.linalg.pinv(design)
    jac = np.zeros((6, 10))
    for i in range(5):
        jac[:, 2 * i] = -pinv[:, i] * (np.array([2 * x[i], y[i], 0.0, 1.0, 0.0, 0.0]) @ k) * scale
        jac[:, 2 * i + 1] = -pinv[:, i] * (np.array([0.0, x[i], 2 * y[i], 0.0, 1.0, 0.0]) @ k) * scale
    # coeffs = raw / ||M(raw)||_F: d coeffs = (I - coeffs w^T) d raw / norm, w = d||M||_F / d raw at unit norm.
    w = coeffs * np.array([1.0, 0.5, 1.0, 0.5, 0.5, 1.0])
    jac = (np.eye(6) - np.outer(coeffs, w)) / norm @ lift @ jac
    cov = np.zeros((10, 10))
    for i in range(5):
        cov[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = covariances[i]
    out = jac @ cov @ jac.T
    return _coefficient_matrix(coeffs), (out + out.T) / 2


def _coefficient_matrix(p: np.ndarray) -> np.ndarray:
    a, b, c, d, e, f = p
    return np.array([[a, b / 2, d / 2], [b / 2, c, e / 2], [d / 2, e / 2, f]])


def _coefficient_congruence(frame: np.ndarray) -> np.ndarray:
    """6x6 ``L``: coefficients of ``T^T C T`` = ``L`` times the coefficients of ``C``."""
    lift = np.empty((6, 6))
    for col in range(6):
        out = frame.T @ _coefficient_matrix(np.eye(6)[col]) @ frame
        lift[:, col] = [out[0, 0], 2 * out[0, 1], out[1, 1], 2 * out[0, 2], 2 * out[1, 2], out[2, 2]]
    return lift


# Measuring one image ---------------------------------------------------------------


def _match_polygons(
    pattern: Pattern, image: np.ndarray, hom: np.ndarray, replace_coarse: bool = False
) -> dict[str, Corners]:
    """Detected corners of each design polygon, ordered like its design vertices.

    A contour is tried for a polygon when their area centroids are within a
    quarter of the polygon's mean corner distance (area centroids: the mean
    of the contour points and the mean of the corners differ for a polygon
    with short and long sides).  ``replace_coarse``: see :func:`polygon_corners`.
    """
    found: dict[str, Corners] = {}
    contours, min_step = _contours(image)
    centroids = [_area_centroid(c) for c in contours]
    for name, verts in pattern.polygons.items():
        expected = _project(hom, verts)
        size = float(np.linalg.norm(expected - expected.mean(axis=0), axis=1).mean())
        centre = _area_centroid(_boundary_order(expected))
        for contour, centroid in zip(contours, centroids):
            if np.linalg.norm(centroid - centre) > 0.25 * size:
                continue
            corners = polygon_corners(image, contour, len(verts), min_step, replace_coarse)
            if corners is None:
                continue
            dist = np.linalg.norm(expected[:, None, :] - corners.points[None, :, :], axis=2)
            order = dist.argmin(axis=1)
            if len(set(order.tolist())) == len(verts) and dist[np.arange(len(verts)), order].max() < max(3.0, 0.15 * size):
                found[name] = Corners(corners.points[order], corners.covariances[order])
                break
    return found


def _area_centroid(outline: np.ndarray) -> np.ndarray:
    """Centroid of the area inside a closed outline (vertices or contour points in order; px)."""
    x, y = outline[:, 0], outline[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    if abs(area) < 1e-9:
        return outline.mean(axis=0)
    return np.array([((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]) / (6 * area)


def _match_conics(pattern: Pattern, image: np.ndarray, hom: np.ndarray) -> dict[str, MeasuredConic]:
    found: dict[str, MeasuredConic] = {}
    contours, min_step = _contours(image)
    blur = image_blur(image, contours, min_step)
    for name, ellipse in pattern.conics.items():
        design = transform_conic(ellipse_to_matrix(ellipse), hom)
        try:
            expected = matrix_to_ellipse(design)
        except InvariantRecognitionError:
            continue
        for contour in contours:
            if len(contour) < 12:
                continue
            (cx, cy), (w, h), _ = cv2.fitEllipse(contour.astype(np.float32))
            if math.hypot(cx - expected.cx, cy - expected.cy) > 0.3 * expected.b + 1.0:
                continue
            if abs(max(w, h) / 2 - expected.a) > 0.2 * expected.a + 1.0:
                continue
            fitted = fit_contour_conic(image, contour, min_step, blur)
            if fitted is not None:
                found[name] = fitted
                break
    return found


def _project(hom: np.ndarray, pts: np.ndarray) -> np.ndarray:
    h = np.column_stack([pts, np.ones(len(pts))]) @ hom.T
    return h[:, :2] / h[:, 2:]


Measurement = dict[str, tuple[np.ndarray, np.ndarray | None]]  # invariant -> (values, predicted sigmas)


def measure_cross_ratio(pattern: Pattern, labels: dict, image: np.ndarray, hom: np.ndarray) -> Measurement:
    corners = _match_polygons(pattern, image, hom)
    out: Measurement = {}
    for name, (_, order) in labels.items():
        if not all(o in corners for o in order):
            continue
        upper = np.array([corners[o].points[0] for o in order])  # upper-left corners
        lower = np.array([corners[o].points[2] for o in order])  # lower-right corners
        ucov = np.array([corners[o].covariances[0] for o in order])
        lcov = np.array([corners[o].covariances[2] for o in order])
        allpts = np.vstack([upper, lower])
        centroid = allpts.mean(axis=0)
        direction = np.linalg.svd(allpts - centroid)[2][0]
        values, sigmas = [], []
        for pts, cov in ((upper, ucov), (lower, lcov)):
            on_line = centroid + np.outer((pts - centroid) @ direction, direction)
            try:
                res = cross_ratio_covariance(on_line, cov)
            except InvariantRecognitionError:
                continue
            values.append(res.values[0])
            sigmas.append(math.sqrt(res.covariance[0, 0]))
        if values:
            out[name] = (np.array(values)[:, None], np.array(sigmas)[:, None])
    return out


def measure_five_points(pattern: Pattern, image: np.ndarray, hom: np.ndarray) -> Measurement:
    out: Measurement = {}
    for name, corners in _match_polygons(pattern, image, hom).items():
        try:
            res = five_point_invariants_covariance(corners.points, corners.covariances)
        except InvariantRecognitionError:
            continue
        out[name] = (res.values[None, :], np.sqrt(np.diag(res.covariance))[None, :])
    return out


DISTANCES_MEASURED = (("d34", 2, 3), ("d13", 0, 2), ("d12", 0, 1))  # delta(x3, x4), delta(x1, x3), delta(x1, x2)


def measure_conics(pattern: Pattern, image: np.ndarray, hom: np.ndarray) -> Measurement:
    """The disc pattern: conics fitted to sub-pixel edge points."""
    return _pair_measurements(_match_conics(pattern, image, hom))


def measure_pentagon_conics(pattern: Pattern, image: np.ndarray, hom: np.ndarray) -> Measurement:
    """The pentagon pattern: the conic through each pentagon's five detected corners.

    Each conic's 6x6 covariance is propagated from its corners' 2x2
    covariances (:func:`conic_through_points`), so the first-order sigmas of
    the pair invariants and of the distances come from the corners alone.
    The distances (Table XIII) are between corners of pentagon
    ``DISTANCE_POINTS`` with the conic of ``DISTANCE_REFERENCE``.
    """
    corners = _match_polygons(pattern, image, hom, replace_coarse=True)
    conics: dict[str, MeasuredConic] = {}
    for name, found in corners.items():
        try:
            conics[name] = MeasuredConic(*conic_through_points(found.points, found.covariances))
        except InvariantRecognitionError:
            continue
    out = _pair_measurements(conics)
    points, ref = corners.get(DISTANCE_POINTS), conics.get(DISTANCE_REFERENCE)
    if points is None or ref is None:
        return out
    for key, i, j in DISTANCES_MEASURED:
        try:
            res = non_euclidean_distance_covariance(ref.matrix, ref.covariance, points.points[i],
                                                    points.covariances[i], points.points[j], points.covariances[j])
        except InvariantRecognitionError:
            continue
        out[key] = (res.values[None, :], np.sqrt(res.covariance).reshape(1, 1))
    return out


def _pair_measurements(conics: dict[str, MeasuredConic]) -> Measurement:
    """Table XII's pair invariants (with first-order sigmas when the conics have covariances)."""
    out: Measurement = {}
    for pair in PAPER_CONICS:
        a, b = pair[0], pair[1]
        if a in conics and b in conics:
            ca, cb = conics[a], conics[b]
            try:
                if ca.covariance is not None and cb.covariance is not None:
                    res = pair_invariants_covariance(ca.matrix, ca.covariance, cb.matrix, cb.covariance)
                    out[pair] = (res.values[None, :], np.sqrt(np.diag(res.covariance))[None, :])
                else:
                    out[pair] = (np.array([conic_pair_invariants(ca.matrix, cb.matrix)]), None)
            except InvariantRecognitionError:
                pass
    return out


# Design values ---------------------------------------------------------------------


def design_values(pattern: Pattern, labels: dict | None) -> dict[str, np.ndarray]:
    if pattern.name == "cross_ratio":
        out = {}
        for name, (_, order) in labels.items():
            pts = np.array([pattern.polygons[o][0] for o in order])
            out[name] = np.array([cross_ratio(pts)])
        return out
    if pattern.name == "five_points":
        return {name: np.array(five_point_invariants(v)) for name, v in pattern.polygons.items()}
    if pattern.name == "conics":
        mats = {n: ellipse_to_matrix(e) for n, e in pattern.conics.items()}
        return {pair: np.array(conic_pair_invariants(mats[pair[0]], mats[pair[1]])) for pair in PAPER_CONICS}
    mats = {n: conic_through_points(v)[0] for n, v in pattern.polygons.items()}
    out = {pair: np.array(conic_pair_invariants(mats[pair[0]], mats[pair[1]])) for pair in PAPER_CONICS}
    pts = pattern.polygons[DISTANCE_POINTS]
    for key, i, j in DISTANCES_MEASURED:
        out[key] = np.array([non_euclidean_distance(mats[DISTANCE_REFERENCE], pts[i], pts[j])])
    return out


# Sequences and statistics ------------------------------------------------------------


@dataclass
class Sample:
    """One image's measurements: motion kind, its parameter (deg or mm) and the values."""

    motion: str
    parameter: float
    values: Measurement


def run_pattern(pattern: Pattern, labels: dict | None, rotations: list[int], distances: list[int], seed: int) -> list[Sample]:
    samples: list[Sample] = []
    rng = np.random.default_rng(seed)

    def measure(image: np.ndarray, hom: np.ndarray) -> Measurement:
        if pattern.name == "cross_ratio":
            return measure_cross_ratio(pattern, labels, image, hom)
        if pattern.name == "five_points":
            return measure_five_points(pattern, image, hom)
        if pattern.name == "pentagon_conics":
            return measure_pentagon_conics(pattern, image, hom)
        return measure_conics(pattern, image, hom)

    for angle in rotations:
        hom = homography(angle, ROTATION_DISTANCE)
        image = render(pattern, hom, rng)
        samples.append(Sample("rotation", angle, measure(image, hom)))
        small = cv2.resize(image, None, fx=REDUCTION, fy=REDUCTION, interpolation=cv2.INTER_LINEAR)
        samples.append(Sample("reduction", angle, measure(small, REDUCE @ hom)))
    for dist in distances:
        hom = homography(0.0, dist)
        samples.append(Sample("translation", dist, measure(render(pattern, hom, rng), hom)))
    return samples


def run_project_conics(pattern: Pattern, rotations: list[int], distances: list[int], seed: int) -> list[Sample] | None:
    """The conic pattern through the project's renderer and ``detect_conics``; None if they are missing.

    A and D are drawn as :class:`~invariant_recognition.render.shapes.Annulus`
    (holding B and C) on a 400 x 400 mm card; the detector's exact conics are
    matched to the design by centre and size, and their covariances give
    the first-order prediction.
    """
    try:
        from invariant_recognition.camera import Intrinsics
        from invariant_recognition.detector import detect_conics
        from invariant_recognition.render.cards import Card
        from invariant_recognition.render.pose import Pose
        from invariant_recognition.render.scene import Placement, RenderSettings, render_frame
        from invariant_recognition.render.shapes import Annulus
    except ImportError:
        return None
    e = pattern.conics
    ink = (BLACK, BLACK, BLACK)
    card = Card("stability_conics", 400.0, 400.0, (Annulus(e["A"], e["B"], ink), Annulus(e["C"], e["D"], ink)),
                colour=(WHITE, WHITE, WHITE))
    intrinsics = Intrinsics(WIDTH, HEIGHT, K)
    settings = RenderSettings(supersampling=8, blur_sigma_px=BLUR_SIGMA, noise_sigma=NOISE_SIGMA)

    def measure(image: np.ndarray, hom: np.ndarray) -> Measurement:
        found: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        detected = [c for c in detect_conics(image).conics if c.kind == "exact" and c.ellipse is not None]
        for name, ellipse in e.items():
            try:
                expected = matrix_to_ellipse(transform_conic(ellipse_to_matrix(ellipse), hom))
            except InvariantRecognitionError:
                continue
            for c in detected:
                if (math.hypot(c.ellipse.cx - expected.cx, c.ellipse.cy - expected.cy) <= 0.3 * expected.b + 1.0
                        and abs(c.ellipse.a - expected.a) <= 0.2 * expected.a + 1.0):
                    found[name] = (c.matrix, c.covariance)
                    break
        out: Measurement = {}
        for pair in PAPER_CONICS:
            if pair[0] in found and pair[1] in found:
                (ma, ca), (mb, cb) = found[pair[0]], found[pair[1]]
                try:
                    res = pair_invariants_covariance(ma, ca, mb, cb)
                except InvariantRecognitionError:
                    continue
                out[pair] = (res.values[None, :], np.sqrt(np.diag(res.covariance))[None, :])
        return out

    samples: list[Sample] = []
    frame = 0
    for motion, params in (("rotation", rotations), ("translation", distances)):
        for value in params:
            angle, dist = (value, ROTATION_DISTANCE) if motion == "rotation" else (0.0, value)
            a = math.radians(angle)
            rot = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
            image = render_frame(intrinsics, [Placement(card, Pose(rot, np.array([0.0, 0.0, dist / 1000])))],
                                 settings, seed=seed + frame).image
            frame += 1
            hom = homography(angle, dist)
            samples.append(Sample(motion, value, measure(image, hom)))
            if motion == "rotation":
                small = cv2.resize(image, None, fx=REDUCTION, fy=REDUCTION, interpolation=cv2.INTER_LINEAR)
                samples.append(Sample("reduction", value, measure(small, REDUCE @ hom)))
    return samples


@dataclass(frozen=True)
class Row:
    """One row of a table: label, motion kind, parameter range (deg or mm), paper's values per column."""

    label: str
    motion: str | None
    low: float
    high: float
    paper: dict[str, str]


def _collect(samples: list[Sample], rows: list[Row], key: str, column: int) -> tuple[np.ndarray, np.ndarray]:
    values, sigmas = [], []
    for s in samples:
        if not any(r.motion == s.motion and r.low <= s.parameter <= r.high for r in rows):
            continue
        if key in s.values:
            v, p = s.values[key]
            values.extend(v[:, column].tolist())
            if p is not None:
                sigmas.extend(p[:, column].tolist())
    return np.array(values), np.array(sigmas)


def _fmt(values: np.ndarray, digits: int) -> str:
    if len(values) < 2:
        return "(n/a)".ljust(digits * 2 + 8)
    return f"{values.mean():.{digits}f} ± {values.std(ddof=1):.{digits}f}"


def print_table(title: str, columns: list[tuple[str, str, int]], rows: list[Row], samples: list[Sample],
                design: dict[str, np.ndarray], paper_design: dict[str, str], paper_rel: dict[str, str],
                rel_power: int | tuple[int, ...] = 1, target: float | None = None,
                pattern_label: str = "", paper_all: dict[str, str] | None = None) -> list[tuple[str, float]]:
    """Print one table; ``columns``: (header, invariant key, value index).  Returns sigma/|I| per column.

    ``rel_power``: the powers ``p`` of the ``sigma/|I|^p`` rows printed (the
    paper's own figures go under the last one).

    With ``target``, a last line says per invariant key (conic pair) whether
    sigma/|I| over rotation 0-60 deg is within it (:func:`_target_line`).
    ``paper_all``: the paper's "All" row (``"mean ± std"`` per column), printed
    under ours with the sigma/|I| it implies.
    """
    width = 19
    print(f"\n{title}")
    print(f"{'motion':<12}{'range':<16}" + "".join(f"{h:>{width}}" for h, _, _ in columns))
    print(f"{'design':<12}{'ours':<16}" + "".join(f"{design[k][c]:>{width}.4g}" for _, k, c in columns))
    print(f"{'':<12}{'paper':<16}" + "".join(f"{paper_design[h]:>{width}}" for h, _, _ in columns))
    digits = 4
    for row in rows:
        rng = f"{row.low:g}°↔{row.high:g}°" if row.motion != "translation" else f"{row.low / 10:g}↔{row.high / 10:g} cm"
        cells = "".join(f"{_fmt(_collect(samples, [row], k, c)[0], digits):>{width}}" for _, k, c in columns)
        counts = [len(_collect(samples, [row], k, c)[0]) for _, k, c in columns]
        print(f"{row.label:<12}{rng:<16}{cells}   n={min(counts)}..{max(counts)}")
        print(f"{'  paper':<12}{'':<16}" + "".join(f"{row.paper.get(h, ''):>{width}}" for h, _, _ in columns))
    powers = (rel_power,) if isinstance(rel_power, int) else tuple(rel_power)
    rels = []
    all_cells, pred_cells = "", ""
    rel_cells = {p: "" for p in powers}
    for h, k, c in columns:
        v, pred = _collect(samples, rows, k, c)
        all_cells += f"{_fmt(v, digits):>{width}}"
        for p in powers:
            rel = v.std(ddof=1) / abs(v.mean()) ** p if len(v) > 1 else math.nan
            rel_cells[p] += f"{rel:>{width}.2g}"
        rels.append((h, v.std(ddof=1) / abs(v.mean()) if len(v) > 1 else math.nan))
        pred_cells += f"{(np.median(pred) if len(pred) else math.nan):>{width}.2g}"
    print(f"{'All':<12}{'':<16}{all_cells}")
    if paper_all:
        print(f"{'  paper':<12}{'':<16}" + "".join(f"{paper_all.get(h, ''):>{width}}" for h, _, _ in columns))
    for p in powers:  # the paper's figures sit under the last (its Table XII gives sigma/I^2)
        label = "σ/I" if p == 1 else f"σ/I^{p}"
        print(f"{label:<12}{'ours':<16}{rel_cells[p]}")
        if p == 1 and paper_all:
            print(f"{'':<12}{'paper (All)':<16}" + "".join(f"{_paper_rel(paper_all.get(h, '')):>{width}}"
                                                         for h, _, _ in columns))
    print(f"{'':<12}{'paper':<16}" + "".join(f"{paper_rel.get(h, ''):>{width}}" for h, _, _ in columns))
    print(f"{'first-order σ':<16}{'(median)':<12}{pred_cells}")
    if target is not None:
        print(_target_line(samples, columns, target, pattern_label))
    return rels


def _paper_rel(cell: str) -> str:
    """sigma/|I| of a paper cell ``"mean ± std"`` (empty when the cell is empty)."""
    if not cell:
        return ""
    mean, std = (float(x) for x in cell.split("±"))
    return f"{std / abs(mean):.2g}"


def _target_line(samples: list[Sample], columns: list[tuple[str, str, int]], target: float, pattern_label: str) -> str:
    """``target: <pattern>: AB met (s1, s2); ...`` over rotation 0-60 deg, one verdict per invariant key.

    A key is met when every one of its columns has sigma/|I| <= ``target``
    over the rotation images up to 60 deg *and* was measured at every one
    of those angles (a pair lost at some angles is "not met", with the
    angles it was missing at).
    """
    window = Row("", "rotation", 0, 60, {})
    angles = sorted({s.parameter for s in samples if s.motion == "rotation" and s.parameter <= 60})
    verdicts = []
    for key in dict.fromkeys(k for _, k, _ in columns):
        missing = [a for a in angles if not any(s.motion == "rotation" and s.parameter == a and key in s.values
                                                for s in samples)]
        rels = []
        for _, k, c in columns:
            if k == key:
                v, _ = _collect(samples, [window], k, c)
                rels.append(v.std(ddof=1) / abs(v.mean()) if len(v) > 1 else math.nan)
        met = not missing and all(np.isfinite(r) and r <= target for r in rels)
        detail = ", ".join(f"{r:.2g}" for r in rels)
        if missing:
            detail += f"; not measured at {', '.join(f'{a:g}°' for a in missing)}"
        verdicts.append(f"{key} {'met' if met else 'NOT met'} (σ/|I| {detail})")
    label = f" [{pattern_label}]" if pattern_label else ""
    return f"target σ/|I| <= {target:g} up to 60° slant{label}: " + "; ".join(verdicts)


def _limits(samples: list[Sample], key: str) -> str:
    """Largest angle / distance at which ``key`` was measured in each sequence."""
    def largest(motion: str, unit: str, div: float) -> str:
        found = [s.parameter for s in samples if s.motion == motion and key in s.values]
        return f"{max(found) / div:g}{unit} ({motion})" if found else f"never ({motion})"

    return f"{key}: found up to " + ", ".join(
        [largest("rotation", "°", 1), largest("reduction", "°", 1), largest("translation", " cm", 10)]
    )


# Tables --------------------------------------------------------------------------------


def table_x(samples: list[Sample], design: dict) -> None:
    """Seed Table X: the cross ratio."""
    rows = [
        Row("Rotation", "rotation", 0, 60, {"cr_A": "2.69 ± 0.02", "cr_B": "11.9 ± 0.1", "cr_C": "4.02 ± 0.06"}),
        Row("", "rotation", 0, 50, {"cr_A": "2.69 ± 0.02", "cr_B": "12.00 ± 0.06", "cr_C": "4.00 ± 0.06"}),
        Row("Reduction", "reduction", 0, 50, {"cr_A": "2.69 ± 0.03", "cr_B": "12.0 ± 0.2", "cr_C": "4.00 ± 0.05"}),
        Row("Translation", "translation", 260, 920, {"cr_A": "2.74 ± 0.03", "cr_B": "12.3 ± 0.2", "cr_C": "4.08 ± 0.05"}),
    ]
    cols = [("cr_A", "cr_A", 0), ("cr_B", "cr_B", 0), ("cr_C", "cr_C", 0)]
    print_table("Table X (seed) — cross ratio; points: corners as intersections of sub-pixel edge lines",
                cols, rows, samples, design, {"cr_A": "2 2/3", "cr_B": "12", "cr_C": "4"},
                {"cr_A": "0.02", "cr_B": "0.02", "cr_C": "0.02"})
    for key in ("cr_A", "cr_B", "cr_C"):
        print("  " + _limits(samples, key))


def table_xi(samples: list[Sample], design: dict) -> None:
    """Seed Table XI: the five-point invariants."""
    paper = {
        "Rotation": ("0.60 ± 0.02", "2.7 ± 0.1", "0.401 ± 0.003", "4.4 ± 0.1", "0.853 ± 0.003", "1.199 ± 0.005"),
        "Rotation70": ("0.613 ± 0.006", "2.65 ± 0.03", "0.401 ± 0.003", "4.40 ± 0.05", "0.859 ± 0.002", "1.196 ± 0.003"),
        "Reduction": ("0.61 ± 0.01", "2.71 ± 0.07", "0.402 ± 0.008", "4.40 ± 0.05", "0.858 ± 0.003", "1.199 ± 0.005"),
        "Translation": ("0.610 ± 0.007", "2.68 ± 0.06", "0.412 ± 0.007", "4.27 ± 0.09", "0.852 ± 0.004", "1.211 ± 0.009"),
    }
    heads = ["IA_1", "IA_2", "IB_1", "IB_2", "IC_1", "IC_2"]
    rows = [
        Row("Rotation", "rotation", 0, 80, dict(zip(heads, paper["Rotation"]))),
        Row("", "rotation", 0, 70, dict(zip(heads, paper["Rotation70"]))),
        Row("Reduction", "reduction", 0, 70, dict(zip(heads, paper["Reduction"]))),
        Row("Translation", "translation", 260, 2050, dict(zip(heads, paper["Translation"]))),
    ]
    cols = [(h, h[1], int(h[-1]) - 1) for h in heads]
    print_table("Table XI (seed) — five coplanar points; points: pentagon vertices as edge-line intersections",
                cols, rows, samples, design,
                dict(zip(heads, ["0.618", "2.618", "0.401", "4.41", "0.858", "1.197"])),
                dict(zip(heads, ["0.02", "0.03", "0.02", "0.02", "0.006", "0.007"])))
    for key in ("A", "B", "C"):
        print("  " + _limits(samples, key))


def table_xii(samples: list[Sample], design: dict, source: str, pattern_label: str) -> None:
    """Seed Table XII: the conic-pair invariants (paper's pairs AB, AD, CD); ``source``: how conics were found."""
    heads = ["IAB_1", "IAB_2", "IAD_1", "IAD_2", "ICD_1", "ICD_2"]
    paper = {
        "r70": ("4.46 ± 0.06", "5.44 ± 0.02", "-30.1 ± 0.6", "-69.7 ± 0.4", "9.02 ± 0.06", "6.46 ± 0.03"),
        "r65": ("4.47 ± 0.01", "5.43 ± 0.01", "-30.3 ± 0.3", "-69.5 ± 0.3", "9.04 ± 0.03", "6.45 ± 0.02"),
        "red": ("4.47 ± 0.01", "5.46 ± 0.02", "-30.1 ± 0.6", "-70.3 ± 0.1", "8.98 ± 0.09", "6.47 ± 0.02"),
        "tra": ("4.47 ± 0.01", "5.46 ± 0.02", "-30.1 ± 0.2", "-68.5 ± 0.6", "9.02 ± 0.03", "6.46 ± 0.01"),
    }
    rows = [
        Row("Rotation", "rotation", 0, 70, dict(zip(heads, paper["r70"]))),
        Row("", "rotation", 0, 65, dict(zip(heads, paper["r65"]))),
        Row("", "rotation", 0, 60, {}),
        Row("Reduction", "reduction", 0, 65, dict(zip(heads, paper["red"]))),
        Row("Translation", "translation", 260, 2100, dict(zip(heads, paper["tra"]))),
    ]
    cols = [(h, h[1:3], int(h[-1]) - 1) for h in heads]
    print_table(f"Table XII (seed) — two coplanar conics; {source}",
                cols, [r for r in rows if r.paper or r.high == 60], samples, design,
                dict(zip(heads, ["4.47", "5.46", "-30.4", "-70.1", "9.02", "6.46"])),
                dict(zip(heads, ["5e-4", "7e-4", "6e-4", "2e-4", "7e-4", "7e-4"])), rel_power=(1, 2),
                target=TARGET_SIGMA_REL, pattern_label=pattern_label,
                paper_all=dict(zip(heads, ("4.46 ± 0.01", "5.44 ± 0.02", "-30.1 ± 0.5", "-69.7 ± 0.8",
                                           "9.01 ± 0.06", "6.45 ± 0.03"))))
    for key in PAPER_CONICS:
        print("  " + _limits(samples, key))


def table_xiii(samples: list[Sample], design: dict) -> None:
    """Seed Table XIII: the non-Euclidean distance on the pentagon pattern (one pentagon's corners, another's conic)."""
    heads = ["δ(x3,x4)", "δ(x1,x3)", "δ(x1,x2)"]
    keys = ["d34", "d13", "d12"]
    paper = {
        "r70": ("0.382 ± 0.005", "1.096 ± 0.009", "0.0221 ± 0.0007"),
        "r65": ("0.385 ± 0.001", "1.091 ± 0.006", "0.0222 ± 0.0005"),
        "red": ("0.378 ± 0.005", "1.097 ± 0.006", "0.0218 ± 0.0007"),
        "tra": ("0.379 ± 0.007", "1.102 ± 0.004", "0.0227 ± 0.0004"),
    }
    rows = [
        Row("Rotation", "rotation", 0, 70, dict(zip(heads, paper["r70"]))),
        Row("", "rotation", 0, 65, dict(zip(heads, paper["r65"]))),
        Row("Reduction", "reduction", 0, 65, dict(zip(heads, paper["red"]))),
        Row("Translation", "translation", 260, 2100, dict(zip(heads, paper["tra"]))),
    ]
    cols = [(h, k, 0) for h, k in zip(heads, keys)]
    print_table(f"Table XIII (seed) — non-Euclidean distance (Eq. 13) on the pentagon pattern: x1..x4 = corners 1-4 "
                f"of pentagon {DISTANCE_POINTS}, c = the conic through pentagon {DISTANCE_REFERENCE}'s corners "
                "(the paper does not say which points it used: its values are for scale)",
                cols, rows, samples, design,
                dict(zip(heads, ["0.381", "1.096", "0.0222"])), {})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="10-degree steps and half the distances")
    parser.add_argument("--seed", type=int, default=1991, help="noise seed")
    args = parser.parse_args(argv)
    rotations = ROTATIONS[::2] if args.quick else ROTATIONS
    distances = DISTANCES[::2] if args.quick else DISTANCES
    print(f"camera {WIDTH}x{HEIGHT} px, f = {FOCAL:g} px; blur σ = {BLUR_SIGMA} px, noise σ = {NOISE_SIGMA} grey levels; "
          f"rotation at {ROTATION_DISTANCE / 10:g} cm, {rotations[0]}°..{rotations[-1]}°; "
          f"translation {distances[0] / 10:g}..{distances[-1] / 10:g} cm; reduction {REDUCTION:.0%}; "
          "conic fit: invariant_recognition.fitting.fit_conic")
    start = time.perf_counter()
    cr_pattern, cr_labels = cross_ratio_pattern()
    cr_samples = run_pattern(cr_pattern, cr_labels, rotations, distances, args.seed)
    table_x(cr_samples, design_values(cr_pattern, cr_labels))
    fp_pattern = five_point_pattern()
    fp_samples = run_pattern(fp_pattern, None, rotations, distances, args.seed + 1)
    table_xi(fp_samples, design_values(fp_pattern, None))
    pn_pattern = pentagon_conic_pattern()
    pn_design = design_values(pn_pattern, None)
    print(f"\npentagon pattern: Table XII design values solved to {_design_residual(pn_design):.1e} "
          "(largest |design - paper|, from the conics through the design vertices)")
    pn_samples = run_pattern(pn_pattern, None, rotations, distances, args.seed + 4)
    table_xii(pn_samples, pn_design, "the paper's pattern: four pentagons, each conic the one through its five corners "
              "(edge-line intersections), σ propagated from the corner covariances", "pentagons")
    table_xiii(pn_samples, pn_design)
    cn_pattern = conic_pattern()
    cn_samples = run_pattern(cn_pattern, None, rotations, distances, args.seed + 2)
    cn_design = design_values(cn_pattern, None)
    table_xii(cn_samples, cn_design, "disc pattern, bench renderer; conics fitted (fitting.fit_conic) to the "
              "bench's sub-pixel edge points, curvature bias undone", "discs, bench renderer")
    project = run_project_conics(cn_pattern, rotations, distances, args.seed + 3)
    if project is None:
        print("\n(project renderer / detect_conics not importable: Table XII through the pipeline skipped)")
    else:
        table_xii(project, cn_design, "disc pattern, project pipeline: render.scene.render_frame (annuli A-B, C-D) "
                  "-> detector.detect_conics (exact conics)", "discs, project renderer + detector")
        cn_samples = cn_samples + project
    cn_samples = cn_samples + pn_samples
    print(f"\n{sum(len(s) for s in (cr_samples, fp_samples, cn_samples))} images in {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
