"""The imaging model and feature extraction of ``bench_stability.py``.

A pinhole camera (:data:`K`), a supersampled renderer with Gaussian blur and
noise (:func:`render`), sub-pixel edges along contour normals, polygon
corners from total-least-squares side lines (:func:`polygon_corners`),
conics fitted to edge points with the blur's pull toward the centre of
curvature undone (:func:`fit_contour_conic`), and the conic through five
points with its first-order covariance (:func:`conic_through_points`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from invariant_recognition.conic import (
    Ellipse,
    ellipse_to_matrix,
)
from invariant_recognition.errors import GeometryError
from invariant_recognition.detection.fitting import fit_conic

from _stability_patterns import WHITE, Pattern

# Camera and imaging model -----------------------------------------------------

WIDTH, HEIGHT = 640, 484
FOCAL = 500.0
K = np.array([[FOCAL, 0.0, (WIDTH - 1) / 2], [0.0, FOCAL, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])
BLUR_SIGMA = 0.8  # px
NOISE_SIGMA = 2.0  # grey levels
SUPERSAMPLE = (89, 55)  # Fibonacci lattice: 89 samples per edge pixel, 89 distinct offsets on every axis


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


def find_contours(image: np.ndarray) -> tuple[list[np.ndarray], float]:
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
    conic pattern needs that (corners up to 135 deg next to 11-14 mm sides);
    the other patterns do not use it, because there the only polygons it
    rescues are squares too small to measure.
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
        corners = intersect_sides(lines)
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


def intersect_sides(lines: list[tuple]) -> Corners | None:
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
    the normalisation, in the layout of :mod:`invariant_recognition.invariants.uncertainty`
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
