"""The sequences and the measurements of ``bench_stability.py``: one image in, the invariants out.

Each pattern (``_stability_patterns``) is imaged in the paper's three
sequences (rotation about the vertical axis at :data:`ROTATION_DISTANCE`,
the rotation images resampled to :data:`REDUCTION`, translation along the
optical axis) by the bench's renderer (``_stability_imaging``), or, for the
disc pattern, by the project's renderer and detector
(:func:`run_project_conics`).  Features are matched to the design by the
known homography (the paper's points are "uniquely labelled"), and every
measured invariant comes with its first-order sigma where the features
have covariances.  :func:`design_values` gives the values the pattern was
built to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from invariant_recognition.conic import ellipse_to_matrix, matrix_to_ellipse, transform_conic
from invariant_recognition.errors import InvariantRecognitionError
from invariant_recognition.invariants.projective import (
    conic_pair_invariants,
    cross_ratio,
    five_point_invariants,
    non_euclidean_distance,
)
from invariant_recognition.invariants.uncertainty import (
    cross_ratio_covariance,
    five_point_invariants_covariance,
    non_euclidean_distance_covariance,
    pair_invariants_covariance,
)

from _stability_imaging import (
    BLUR_SIGMA,
    HEIGHT,
    K,
    NOISE_SIGMA,
    WIDTH,
    Corners,
    MeasuredConic,
    conic_through_points,
    find_contours,
    fit_contour_conic,
    homography,
    image_blur,
    polygon_corners,
    render,
)
from _stability_patterns import (
    BLACK,
    DISTANCE_POINTS,
    DISTANCE_REFERENCE,
    PAPER_CONICS,
    WHITE,
    Pattern,
    boundary_order,
)

__all__ = [
    "DISTANCES",
    "DISTANCES_MEASURED",
    "REDUCE",
    "REDUCTION",
    "ROTATIONS",
    "ROTATION_DISTANCE",
    "Measurement",
    "Sample",
    "design_values",
    "measure_conics",
    "measure_cross_ratio",
    "measure_five_points",
    "measure_pentagon_conics",
    "project_points",
    "run_pattern",
    "run_project_conics",
]

ROTATION_DISTANCE = 260.0  # mm
ROTATIONS = list(range(0, 81, 5))  # deg
DISTANCES = [260, 320, 400, 500, 620, 760, 920, 1100, 1300, 1500, 1750, 2100]  # mm
REDUCTION = 0.75
#: Full image -> reduced image pixels: cv2.resize maps x_small = (x + 0.5) * s - 0.5.
REDUCE = np.array([[REDUCTION, 0, 0.5 * REDUCTION - 0.5], [0, REDUCTION, 0.5 * REDUCTION - 0.5], [0, 0, 1]])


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
        expected = project_points(hom, verts)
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


def project_points(hom: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``(n, 2)`` plane points mapped by the 3x3 homography ``hom`` (pixel coordinates)."""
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
    """The invariants the pattern was built to, by key (as the measurements name them)."""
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
    """Render ``pattern`` in the three sequences (bench renderer, noise seed ``seed``) and measure every image."""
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
