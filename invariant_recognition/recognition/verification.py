"""Verification by back-projection: do the image edges support a projected conic?

Forsyth et al. (Fig. 5) remove false matches, such as the micrometer taken
for a gasket, "by verifying the model using backprojection".  Here a
hypothesis' model conics are mapped into the image through its homography
and each projected conic is checked against the frame's edgels
(:class:`invariant_recognition.edges.Edgels`): the conic is sampled along its
perimeter, and a sample is *supported* by the nearest edgel within
``search_radius_px`` of it along the conic's normal with a gradient direction
within ``max_angle_deg`` of that normal (either contrast polarity), with
weight ``1 - (d / search_radius_px)^2`` for an edgel at distance ``d``
(1 on the curve, 0 at the search radius or without an edgel).  The support
of a conic is the mean weight over its visible perimeter (samples weighted
by arc length), in [0, 1]; the parts outside the image are not counted
either way.  The weighting makes a conic projected a pixel off score
clearly lower than one projected onto its edge.

Frames: projected conics are in *undistorted* pixels (the frame of the
fitted conics); edgels are where the camera saw them, in distorted pixels.
With ``intrinsics`` the samples and their normals are distorted before the
edgels are looked up.  Without ``edgels`` (a recognizer that only has the
conics), :func:`conic_set_support` is the weaker check: is there a detected
conic where the model says one should be?
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..camera import Intrinsics
from ..conic import Ellipse, matrix_to_ellipse
from ..edges import Edgels
from ..errors import GeometryError, InputError

__all__ = [
    "VerificationParams",
    "ConicSupport",
    "conic_edge_support",
    "conic_edge_supports",
    "conic_set_support",
    "conic_distance_px",
]


@dataclass(frozen=True)
class VerificationParams:
    """How projected conics are checked against the image.

    ``search_radius_px``: largest distance (px, along the conic normal)
    from a perimeter sample to a supporting edgel.  ``max_angle_deg``:
    largest angle between the conic normal and the edgel's gradient.
    ``sample_spacing_px``: spacing of perimeter samples (px of arc);
    ``min_samples``/``max_samples`` bound their number per conic.
    ``min_visible``: a projected conic with less than this fraction of its
    perimeter inside the image is not used for verification.
    ``min_axis_px``: a projected conic with a smaller semi-minor axis (px)
    cannot be verified and counts as unsupported.  ``conic_match_px``:
    without edgels, the RMS distance (px) within which a detected conic
    counts as the projected one (:func:`conic_set_support`).
    """

    search_radius_px: float = 2.5
    max_angle_deg: float = 30.0
    sample_spacing_px: float = 1.5
    min_samples: int = 48
    max_samples: int = 720
    min_visible: float = 0.5
    min_axis_px: float = 1.5
    conic_match_px: float = 2.0

    def __post_init__(self) -> None:
        for name in ("search_radius_px", "sample_spacing_px", "min_axis_px", "conic_match_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{name} must be a positive number of pixels, got {value!r}")
        if not (0 < self.max_angle_deg <= 90):
            raise InputError(f"max_angle_deg must be in (0, 90], got {self.max_angle_deg!r}")
        if not (3 <= self.min_samples <= self.max_samples):
            raise InputError(f"need 3 <= min_samples <= max_samples, got {self.min_samples}, {self.max_samples}")
        if not (0 <= self.min_visible <= 1):
            raise InputError(f"min_visible must be a fraction in [0, 1], got {self.min_visible!r}")


@dataclass(frozen=True)
class ConicSupport:
    """Evidence for one projected conic.

    ``support``: closeness-weighted supported fraction of the visible
    perimeter, in [0, 1] (module docstring).
    ``visible``: fraction of the perimeter inside the image, in [0, 1].
    ``usable``: the conic could be checked (real ellipse, large enough,
    ``visible >= min_visible``); an unusable conic is left out of a score.
    """

    support: float
    visible: float
    usable: bool


def conic_edge_support(
    conic: np.ndarray,
    edgels: Edgels,
    intrinsics: Intrinsics | None = None,
    params: VerificationParams = VerificationParams(),
) -> ConicSupport:
    """How much of ``conic`` (3x3, undistorted pixels) the edgels support.

    See the module docstring.  A projected conic that is not a real ellipse
    (the model plane seen across its horizon) or whose semi-minor axis is
    below ``min_axis_px`` is usable but unsupported: it cannot be what the
    camera saw.
    """
    height, width = edgels.index_map.shape
    try:
        ellipse = matrix_to_ellipse(conic)
    except GeometryError:
        return ConicSupport(0.0, 0.0, True)
    if ellipse.b < params.min_axis_px:
        return ConicSupport(0.0, 1.0, True)
    points, normals, weights = _perimeter_samples(ellipse, params)
    if intrinsics is not None and intrinsics.has_distortion:
        points, normals = _distort(points, normals, intrinsics)
    inside = (points[:, 0] >= 0) & (points[:, 0] <= width - 1) & (points[:, 1] >= 0) & (points[:, 1] <= height - 1)
    total = float(weights.sum())
    visible = float(weights[inside].sum()) / total if total > 0 else 0.0
    if visible < params.min_visible or visible == 0.0:
        return ConicSupport(0.0, visible, False)
    offset = _edge_offsets(points[inside], normals[inside], edgels, params)
    closeness = np.clip(1.0 - (offset / params.search_radius_px) ** 2, 0.0, 1.0)
    support = float((weights[inside] * closeness).sum() / weights[inside].sum())
    return ConicSupport(support, visible, True)


def conic_edge_supports(
    conics: Sequence[np.ndarray],
    edgels: Edgels,
    intrinsics: Intrinsics | None = None,
    params: VerificationParams = VerificationParams(),
) -> list[ConicSupport]:
    """:func:`conic_edge_support` of every conic in ``conics`` (3x3, undistorted px), same values.

    The perimeter samples of all conics are distorted and looked up in the
    edge map in one vectorised pass (one call per hypothesis' homography
    instead of one per model conic).
    """
    height, width = edgels.index_map.shape
    out: list[ConicSupport | None] = []
    batches: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
    for k, conic in enumerate(conics):
        try:
            ellipse = matrix_to_ellipse(conic)
        except GeometryError:
            out.append(ConicSupport(0.0, 0.0, True))
            continue
        if ellipse.b < params.min_axis_px:
            out.append(ConicSupport(0.0, 1.0, True))
            continue
        out.append(None)
        batches.append((k, *_perimeter_samples(ellipse, params)))
    if not batches:
        return out  # type: ignore[return-value]
    points = np.vstack([b[1] for b in batches])
    normals = np.vstack([b[2] for b in batches])
    if intrinsics is not None and intrinsics.has_distortion:
        points, normals = _distort(points, normals, intrinsics)
    inside = (points[:, 0] >= 0) & (points[:, 0] <= width - 1) & (points[:, 1] >= 0) & (points[:, 1] <= height - 1)
    closeness = np.zeros(len(points))
    if np.any(inside):
        offset = _edge_offsets(points[inside], normals[inside], edgels, params)
        closeness[inside] = np.clip(1.0 - (offset / params.search_radius_px) ** 2, 0.0, 1.0)
    start = 0
    for k, _, _, weights in batches:
        stop = start + len(weights)
        seen = inside[start:stop]
        total = float(weights.sum())
        visible = float(weights[seen].sum()) / total if total > 0 else 0.0
        if visible < params.min_visible or visible == 0.0:
            out[k] = ConicSupport(0.0, visible, False)
        else:
            support = float((weights[seen] * closeness[start:stop][seen]).sum() / weights[seen].sum())
            out[k] = ConicSupport(support, visible, True)
        start = stop
    return out  # type: ignore[return-value]


def conic_set_support(
    conic: np.ndarray,
    detected: Sequence[np.ndarray],
    params: VerificationParams = VerificationParams(),
) -> ConicSupport:
    """1 when a detected conic lies within ``conic_match_px`` (RMS) of ``conic``, else 0.

    ``conic`` and ``detected`` are 3x3 matrices in undistorted pixels.  A
    projected conic that is not a real ellipse is unsupported.
    """
    try:
        ellipse = matrix_to_ellipse(conic)
    except GeometryError:
        return ConicSupport(0.0, 1.0, True)
    for other in detected:
        if conic_distance_px(conic, other, ellipse) <= params.conic_match_px:
            return ConicSupport(1.0, 1.0, True)
    return ConicSupport(0.0, 1.0, True)


def conic_distance_px(a: np.ndarray, b: np.ndarray, ellipse_a: Ellipse | None = None, samples: int = 64) -> float:
    """RMS first-order (Sampson) distance in px of points of ellipse ``a`` from conic ``b``.

    Both conics are 3x3 matrices in pixels; ``a`` must be a real ellipse
    (``ellipse_a`` is its :class:`~invariant_recognition.conic.Ellipse`,
    computed when not given).  ``inf`` when ``b`` is degenerate along ``a``.
    """
    ell = matrix_to_ellipse(a) if ellipse_a is None else ellipse_a
    t = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
    c, s = math.cos(ell.theta), math.sin(ell.theta)
    x = ell.cx + c * ell.a * np.cos(t) - s * ell.b * np.sin(t)
    y = ell.cy + s * ell.a * np.cos(t) + c * ell.b * np.sin(t)
    hom = np.column_stack([x, y, np.ones_like(x)])
    mat = np.asarray(b, dtype=float)
    value = np.einsum("ij,jk,ik->i", hom, mat, hom)
    grad = 2.0 * (hom @ mat)[:, :2]
    norm = np.linalg.norm(grad, axis=1)
    if np.any(norm == 0):
        return math.inf
    return float(np.sqrt(np.mean((value / norm) ** 2)))


def _perimeter_samples(ellipse: Ellipse, params: VerificationParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points, unit outward normals and arc-length weights along ``ellipse``."""
    a, b = ellipse.a, ellipse.b
    h = ((a - b) / (a + b)) ** 2
    perimeter = math.pi * (a + b) * (1 + 3 * h / (10 + math.sqrt(4 - 3 * h)))  # Ramanujan
    count = int(np.clip(math.ceil(perimeter / params.sample_spacing_px), params.min_samples, params.max_samples))
    t = np.linspace(0.0, 2 * math.pi, count, endpoint=False)
    c, s = math.cos(ellipse.theta), math.sin(ellipse.theta)
    rot = np.array([[c, -s], [s, c]])
    local = np.column_stack([a * np.cos(t), b * np.sin(t)])
    points = local @ rot.T + np.array([ellipse.cx, ellipse.cy])
    tangent = np.column_stack([-a * np.sin(t), b * np.cos(t)]) @ rot.T
    weights = np.linalg.norm(tangent, axis=1)
    normals = np.column_stack([tangent[:, 1], -tangent[:, 0]]) / weights[:, None]
    return points, normals, weights


def _distort(points: np.ndarray, normals: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Samples and normals carried from undistorted into distorted pixels."""
    step = 0.5
    moved = intrinsics.distort_points(np.vstack([points, points + step * normals]))
    out, ahead = moved[: len(points)], moved[len(points):]
    direction = ahead - out
    length = np.linalg.norm(direction, axis=1)
    length[length == 0] = 1.0
    return out, direction / length[:, None]


def _edge_offsets(points: np.ndarray, normals: np.ndarray, edgels: Edgels, params: VerificationParams) -> np.ndarray:
    """Per sample: distance (px, along the normal) to the nearest compatible edgel, ``inf`` if none.

    Compatible: within ``search_radius_px`` along the normal, gradient
    within ``max_angle_deg`` of the normal.
    """
    index_map = edgels.index_map
    height, width = index_map.shape
    radius = params.search_radius_px
    offsets = np.linspace(-radius, radius, 2 * int(math.ceil(2 * radius)) + 1)
    probe = points[:, None, :] + offsets[None, :, None] * normals[:, None, :]
    px = np.rint(probe[..., 0]).astype(np.int64)
    py = np.rint(probe[..., 1]).astype(np.int64)
    valid = (px >= 0) & (px < width) & (py >= 0) & (py < height)
    # Gathers by take: fancy indexing of (n, 2) rows is ~10x slower in numpy 1.26 (same values).
    idx = np.where(valid, np.ravel(index_map).take(np.where(valid, py * width + px, 0)), -1)
    found = idx >= 0
    if not np.any(found):
        return np.full(len(points), np.inf)
    safe = np.where(found, idx, 0)
    cosine = np.abs(np.einsum("nkd,nd->nk", edgels.normals.take(safe, axis=0), normals))
    offset = np.abs(np.einsum("nkd,nd->nk", edgels.positions.take(safe, axis=0) - points[:, None, :], normals))
    ok = found & (cosine >= math.cos(math.radians(params.max_angle_deg))) & (offset <= radius)
    return np.where(ok, offset, np.inf).min(axis=1)
