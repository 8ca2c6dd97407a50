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
  132 x 34 px), concentric, both CD values solved.  CD's values force C and D to nest or to cross at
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
  (``invariant_recognition.detection.fitting.fit_conic``, which also gives the 6x6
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
:mod:`invariant_recognition.invariants.uncertainty` from the fitted features, and,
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
(230 images; ``--quick`` uses 10-degree steps and every other distance, 120
images).  The patterns are in ``_stability_patterns.py``, the camera,
renderer and feature extraction in ``_stability_imaging.py``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass

import cv2
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from invariant_recognition.conic import (  # noqa: E402
    ellipse_to_matrix,
    matrix_to_ellipse,
    transform_conic,
)
from invariant_recognition.errors import InvariantRecognitionError  # noqa: E402
from invariant_recognition.invariants.projective import (  # noqa: E402
    conic_pair_invariants,
    cross_ratio,
    five_point_invariants,
    non_euclidean_distance,
)
from invariant_recognition.invariants.uncertainty import (  # noqa: E402
    cross_ratio_covariance,
    five_point_invariants_covariance,
    non_euclidean_distance_covariance,
    pair_invariants_covariance,
)


from _stability_imaging import (  # noqa: E402
    BLUR_SIGMA,
    conic_through_points,
    Corners,
    find_contours,
    fit_contour_conic,
    FOCAL,
    HEIGHT,
    homography,
    image_blur,
    K,
    MeasuredConic,
    NOISE_SIGMA,
    polygon_corners,
    render,
    WIDTH,
)
from _stability_patterns import (  # noqa: E402
    BLACK,
    boundary_order,
    conic_pattern,
    cross_ratio_pattern,
    design_residual,
    DISTANCE_POINTS,
    DISTANCE_REFERENCE,
    five_point_pattern,
    PAPER_CONICS,
    Pattern,
    pentagon_conic_pattern,
    WHITE,
)

ROTATION_DISTANCE = 260.0  # mm
ROTATIONS = list(range(0, 81, 5))  # deg
DISTANCES = [260, 320, 400, 500, 620, 760, 920, 1100, 1300, 1500, 1750, 2100]  # mm
REDUCTION = 0.75
#: Full image -> reduced image pixels: cv2.resize maps x_small = (x + 0.5) * s - 0.5.
REDUCE = np.array([[REDUCTION, 0, 0.5 * REDUCTION - 0.5], [0, REDUCTION, 0.5 * REDUCTION - 0.5], [0, 0, 1]])
TARGET_SIGMA_REL = 2e-3  # conic-pair sigma/|I| up to 60 deg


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
    contours, min_step = find_contours(image)
    centroids = [_area_centroid(c) for c in contours]
    for name, verts in pattern.polygons.items():
        expected = _project(hom, verts)
        size = float(np.linalg.norm(expected - expected.mean(axis=0), axis=1).mean())
        centre = _area_centroid(boundary_order(expected))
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
    contours, min_step = find_contours(image)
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
        from invariant_recognition.detection.detector import detect_conics
        from invariant_recognition.render.cards import Card
        from invariant_recognition.render.camera_pose import Pose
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
          "conic fit: invariant_recognition.detection.fitting.fit_conic")
    start = time.perf_counter()
    cr_pattern, cr_labels = cross_ratio_pattern()
    cr_samples = run_pattern(cr_pattern, cr_labels, rotations, distances, args.seed)
    table_x(cr_samples, design_values(cr_pattern, cr_labels))
    fp_pattern = five_point_pattern()
    fp_samples = run_pattern(fp_pattern, None, rotations, distances, args.seed + 1)
    table_xi(fp_samples, design_values(fp_pattern, None))
    pn_pattern = pentagon_conic_pattern()
    pn_design = design_values(pn_pattern, None)
    print(f"\npentagon pattern: Table XII design values solved to {design_residual(pn_design):.1e} "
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
