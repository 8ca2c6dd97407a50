"""Verification by back-projection: do the image edges support a projected conic?

Forsyth et al. (Fig. 5) remove false matches, such as the micrometer taken
for a gasket, "by verifying the model using backprojection".  Here a
hypothesis' model conics are mapped into the image through its homography
and each projected conic is checked against the frame's edgels
(:class:`invariant_recognition.detection.edges.Edgels`): the conic is sampled along its
perimeter, and a sample is *supported* by the nearest edgel within
``search_radius_px`` of it along the conic's normal with a gradient direction
within ``max_angle_deg`` of that normal (either contrast polarity), with
weight ``1 - (d / search_radius_px)^2`` for an edgel at distance ``d``
(1 on the curve, 0 at the search radius or without an edgel).  The support
of a conic is the mean weight over its visible perimeter (samples weighted
by arc length), in [0, 1]; the parts outside the image are not counted
either way.  The weighting makes a conic projected a pixel off score
clearly lower than one projected onto its edge.

Hidden arcs: a sample whose probes along the normal meet no edgel at all
(of any direction) has no evidence either way; an outline covered by a
nearer object of uniform surface shows as one contiguous arc of such
samples.  The longest contiguous run of them on each conic is taken to be
hidden and left out of its visible perimeter, up to ``1 - min_evidence``
of it, when the rest of the visible perimeter has a support of at least
``min_rest_support`` (an occluder hides part of an outline that is
otherwise seen; a projected conic mostly off any edge is not one);
shorter runs (gaps in the edges, or a second run) and the rest of a
longer one count as unsupported.  A sample off any compatible edgel where the
image does have edges (clutter, texture, the edge of the occluder where it
crosses the outline) is evidence against.

Frames: projected conics are in *undistorted* pixels (the frame of the
fitted conics); edgels are where the camera saw them, in distorted pixels.
With ``intrinsics`` the samples and their normals are distorted before the
edgels are looked up.  Without ``edgels`` (a recognizer that only has the
conics), :func:`conic_set_support` is the weaker check: is there a detected
conic where the model says one should be?

Compiled kernel: the edge probes of the samples run in C++
(``_kernels/edge_support.cpp``, built by setup.py) when it is importable;
the numpy code here is the reference it is tested against, and without the
extension the package runs on it, with one logged warning
(:func:`use_compiled_kernel` switches between them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..camera import Intrinsics
from ..conic import Ellipse, ellipse_rows, matrix_to_ellipse
from ..detection.edges import INDEX_MAP_PAD, Edgels
from .._kernel_switch import KernelSwitch
from ..errors import GeometryError, InputError
from ..invariants.concentric import EllipseShapes

_switch = KernelSwitch("_edge_kernel", __name__, "verifying on the numpy path")
kernel_available = _switch.available
use_compiled_kernel = _switch.use

__all__ = [
    "VerificationParams",
    "ConicSupport",
    "conic_edge_support",
    "conic_edge_supports",
    "conic_set_support",
    "conic_distance_px",
    "unexplained_band_partner",
    "polarity_alternates",
    "POLARITY_MIN_SHARE",
    "POLARITY_CLEAR",
    "BAND_CENTRE_PX",
    "BAND_SHAPE_TOLERANCE",
    "BAND_MIN_GAP_PX",
    "BAND_MAX_GAP_PX",
    "kernel_available",
    "use_compiled_kernel",
]


#: Concentricity (px, plus a tenth of the smaller semi-minor axis) of a band's two edges
#: (:func:`unexplained_band_partner`).
BAND_CENTRE_PX = 1.5
#: Largest Frobenius distance between the unit-determinant quadratic parts of a band's two edges.
BAND_SHAPE_TOLERANCE = 0.25
#: Gaps (px, on both semi-axes) between a band's two edges: below the smallest they are one
#: edge fitted twice; beyond the largest, a wider ring.
BAND_MIN_GAP_PX = 1.0
BAND_MAX_GAP_PX = 8.0
#: Share of a conic's perimeter (arc length) on aligned edgels for its contrast to count
#: (:func:`polarity_alternates`), and how far from 0 the mean sign must be.
POLARITY_MIN_SHARE = 0.5
POLARITY_CLEAR = 0.6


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
    cannot be verified and counts as unsupported.  ``min_evidence``: the
    share of the visible perimeter (arc length) that is never left out as
    hidden (module docstring); 1: every visible sample counts.
    ``min_rest_support``: the support the rest of the visible perimeter
    needs for an arc to be left out as hidden.  ``conic_match_px``:
    without edgels, the RMS distance (px) within which a detected conic
    counts as the projected one (:func:`conic_set_support`).
    ``band_partners``: a hypothesis is dropped when the image shows a band
    (two concentric, nested edges a few px apart) where its model has one
    outline (:func:`unexplained_band_partner`).  ``polarity_alternation``:
    a hypothesis is dropped when the image's contrast across its projected
    conics does not alternate with their nesting (:func:`polarity_alternates`:
    labels of one ink, or of tones alternating dark and light, on a uniform
    card).
    """

    search_radius_px: float = 2.5
    max_angle_deg: float = 30.0
    sample_spacing_px: float = 1.5
    min_samples: int = 48
    max_samples: int = 720
    min_visible: float = 0.5
    min_axis_px: float = 1.5
    min_evidence: float = 0.5
    min_rest_support: float = 0.8
    conic_match_px: float = 2.0
    band_partners: bool = True
    polarity_alternation: bool = True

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
        if not (0 < self.min_evidence <= 1):
            raise InputError(f"min_evidence must be a fraction in (0, 1], got {self.min_evidence!r}")
        if not (0 <= self.min_rest_support <= 1):
            raise InputError(f"min_rest_support must be a fraction in [0, 1], got {self.min_rest_support!r}")


@dataclass(frozen=True)
class ConicSupport:
    """Evidence for one projected conic.

    ``support``: closeness-weighted supported fraction of the visible
    perimeter less its hidden arc, in [0, 1] (module docstring).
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
    return conic_edge_supports([conic], edgels, intrinsics, params)[0]


def conic_edge_supports(
    conics: Sequence[np.ndarray],
    edgels: Edgels,
    intrinsics: Intrinsics | None = None,
    params: VerificationParams = VerificationParams(),
) -> list[ConicSupport]:
    """:func:`conic_edge_support` of every conic in ``conics`` (3x3, undistorted px).

    The ellipses of all conics (:func:`~invariant_recognition.conic.ellipse_rows`) and
    their perimeter samples are made, distorted and looked up in the edge map in one vectorised
    pass (one call per hypothesis' homographies instead of one per model conic).
    """
    height, width = edgels.index_map.shape
    not_ellipse = ConicSupport(0.0, 0.0, True)
    out: list[ConicSupport] = [not_ellipse] * len(conics)
    mats = [np.asarray(c, dtype=float) for c in conics]
    shaped = [k for k, m in enumerate(mats) if m.shape == (3, 3)]
    if not shaped:
        return out
    stack = np.stack([mats[k] for k in shaped])
    finite = np.isfinite(stack).all(axis=(1, 2))
    index, shapes = ellipse_rows(stack[finite])
    ks = np.asarray(shaped)[finite][index]
    thin = shapes[:, 3] < params.min_axis_px
    for k in ks[thin].tolist():
        out[k] = ConicSupport(0.0, 1.0, True)
    rows, shapes = ks[~thin].tolist(), shapes[~thin]
    if not rows:
        return out
    points, normals, weights, counts = _perimeter_samples(shapes, params)
    if intrinsics is not None and intrinsics.has_distortion:
        points, normals = _distort(points, normals, intrinsics)
    inside = (points[:, 0] >= 0) & (points[:, 0] <= width - 1) & (points[:, 1] >= 0) & (points[:, 1] <= height - 1)
    closeness = np.zeros(len(points))
    blank = np.zeros(len(points), dtype=bool)
    if np.any(inside):
        offset, evidence = _edge_offsets(points[inside], normals[inside], edgels, params)
        closeness[inside] = np.clip(1.0 - (offset / params.search_radius_px) ** 2, 0.0, 1.0)
        blank[inside] = ~evidence
    starts = np.cumsum(counts) - counts
    seen_weights = np.where(inside, weights, 0.0)
    total = np.add.reduceat(weights, starts)
    seen = np.add.reduceat(seen_weights, starts)
    supported = np.add.reduceat(seen_weights * closeness, starts)
    hidden = np.minimum(_longest_runs(blank, seen_weights, counts), (1.0 - params.min_evidence) * seen)
    with np.errstate(invalid="ignore", divide="ignore"):
        visible = np.where(total > 0, seen / total, 0.0)
        rest = supported / (seen - hidden)
        support = np.where(rest >= params.min_rest_support, rest, supported / seen)
    for k, vis, sup in zip(rows, visible.tolist(), support.tolist()):
        if vis < params.min_visible or vis == 0.0:
            out[k] = ConicSupport(0.0, vis, False)
        else:
            out[k] = ConicSupport(sup, vis, True)
    return out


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


def unexplained_band_partner(
    image_conics: Sequence[int],
    projected: Sequence[np.ndarray],
    conics: Sequence[np.ndarray],
    shapes: EllipseShapes,
    params: VerificationParams = VerificationParams(),
) -> int | None:
    """A detected conic that makes a band with one of ``image_conics`` where no projected model conic lies; None: none.

    ``image_conics``: the frame conics (indices into ``conics``, 3x3 in
    undistorted pixels; ``shapes`` their :func:`ellipse_shapes`) a hypothesis
    explains; ``projected``: all its model conics mapped into the image.  A
    conic makes a band with conic ``i`` when the two are concentric (centres
    within :data:`BAND_CENTRE_PX` plus a tenth of the smaller semi-minor
    axis), of one shape and orientation (unit-determinant quadratic parts
    within :data:`BAND_SHAPE_TOLERANCE`, Frobenius) and nested at a gap of
    :data:`BAND_MIN_GAP_PX` to :data:`BAND_MAX_GAP_PX` on both semi-axes:
    the two edges of a ring or an outline.  Such a conic that no model conic
    explains (none projected within ``conic_match_px`` of it, and nearer it
    than conic ``i``: RMS distances) says the image
    holds a band where the model has one edge: the hypothesis takes one edge
    of a ring (clutter, another label) for the outline of a disk.
    """
    for i in image_conics:
        if not np.isfinite(shapes.minor[i]):
            continue
        apart = np.hypot(*(shapes.centres - shapes.centres[i]).T)
        with np.errstate(invalid="ignore"):
            near = apart <= BAND_CENTRE_PX + 0.1 * np.minimum(shapes.minor, shapes.minor[i])
            same_shape = np.linalg.norm((shapes.normal - shapes.normal[i]).reshape(len(apart), 4), axis=1) \
                <= BAND_SHAPE_TOLERANCE
            gap_minor = np.abs(shapes.minor - shapes.minor[i])
            gap_major = np.abs(shapes.major - shapes.major[i])
            nested = ((np.sign(shapes.minor - shapes.minor[i]) == np.sign(shapes.major - shapes.major[i]))
                      & (np.minimum(gap_minor, gap_major) >= BAND_MIN_GAP_PX)
                      & (np.maximum(gap_minor, gap_major) <= BAND_MAX_GAP_PX))
        for j in np.flatnonzero(near & same_shape & nested).tolist():
            if j in image_conics:
                continue
            own, other = matrix_to_ellipse(conics[i]), matrix_to_ellipse(conics[j])
            if not any(d_j <= params.conic_match_px and d_j < conic_distance_px(conics[i], m, own)
                       for m in projected for d_j in [conic_distance_px(conics[j], m, other)]):
                return j
    return None


def polarity_alternates(
    projected: Sequence[np.ndarray],
    edgels: Edgels,
    intrinsics: Intrinsics | None = None,
    params: VerificationParams = VerificationParams(),
) -> bool:
    """Whether the image's contrast across projected model conics alternates with their nesting, as one ink's does.

    A label printed in one ink (or in tones that alternate, dark around
    light) on a uniform card has, across each outline, ink on one side and
    card on the other: going inward through nested outlines the contrast
    flips at each.  So the sign of the image gradient along a conic's
    outward normal, times ``(-1)^depth`` (``depth``: how many of the other
    projected conics contain it), is the same for every conic of a true
    view; clutter of random shades taken for the label breaks it.  Per
    conic (3x3, undistorted pixels) the sign is the arc-length-weighted mean
    over its perimeter samples whose pixel holds an edgel within
    ``max_angle_deg`` of the normal (either way); a conic with fewer than
    :data:`POLARITY_MIN_SHARE` of its samples on such edgels, or whose
    mean is nearer 0 than :data:`POLARITY_CLEAR`, does not count.
    """
    index, rows = ellipse_rows(np.array(projected, dtype=float).reshape(-1, 3, 3)) if len(projected) else (
        np.zeros(0, dtype=np.intp), np.zeros((0, 5)))
    if len(index) < 2:
        return True
    points, normals, weights, counts = _perimeter_samples(rows, params)
    if intrinsics is not None and intrinsics.has_distortion:
        points, normals = _distort(points, normals, intrinsics)
    h, w = edgels.index_map.shape
    px = np.rint(points).astype(np.intp)
    inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    found = np.full(len(points), -1, dtype=np.intp)
    found[inside] = edgels.indices_at(px[inside, 0], px[inside, 1])
    cosine = np.zeros(len(points))
    hit = found >= 0
    cosine[hit] = np.einsum("ij,ij->i", edgels.normals[found[hit]], normals[hit])
    aligned = np.abs(cosine) >= math.cos(math.radians(params.max_angle_deg))
    owner = np.repeat(np.arange(len(index)), counts)
    on = np.bincount(owner, weights=weights * aligned, minlength=len(index))
    total = np.bincount(owner, weights=weights, minlength=len(index))
    signed = np.bincount(owner, weights=weights * aligned * np.sign(cosine), minlength=len(index))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = signed / on
    clear = (on >= POLARITY_MIN_SHARE * total) & (np.abs(mean) >= POLARITY_CLEAR)
    # Nesting: conic l contains conic k when k's centre is inside l and l is the larger.
    cx, cy, a, b, theta = rows.T
    dx, dy = cx[None, :] - cx[:, None], cy[None, :] - cy[:, None]  # [l, k]: centre of k from centre of l
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    u, v = (c * dx + s * dy) / a[:, None], (-s * dx + c * dy) / b[:, None]
    contains = (u * u + v * v < 1.0) & ((a * b)[:, None] > (a * b)[None, :])
    depth = contains.sum(axis=0)
    side = np.sign(mean[clear]) * np.where(depth[clear] % 2 == 0, 1.0, -1.0)
    return bool(len(side) < 2 or np.all(side == side[0]))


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


def _perimeter_samples(
    ellipses: np.ndarray, params: VerificationParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Points, unit outward normals and arc-length weights along ellipses, and the samples per ellipse.

    ``ellipses``: (k, 5) rows ``cx, cy, a, b, theta``.  Each ellipse gets
    ``ceil(perimeter / sample_spacing_px)`` samples (within ``min_samples``
    and ``max_samples``) at equal steps of its parameter angle; the
    samples of the ellipses come one after another.
    """
    cx, cy, a, b, theta = ellipses.T
    h = ((a - b) / (a + b)) ** 2
    perimeter = math.pi * (a + b) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h)))  # Ramanujan
    counts = np.clip(np.ceil(perimeter / params.sample_spacing_px), params.min_samples, params.max_samples)
    counts = counts.astype(np.intp)
    starts = np.cumsum(counts) - counts
    t = (np.arange(int(counts.sum())) - np.repeat(starts, counts)) * np.repeat(2 * math.pi / counts, counts)
    cos_t, sin_t = np.cos(t), np.sin(t)
    c, s = np.repeat(np.cos(theta), counts), np.repeat(np.sin(theta), counts)
    ra, rb = np.repeat(a, counts), np.repeat(b, counts)
    x, y = ra * cos_t, rb * sin_t  # along the axes
    points = np.column_stack([c * x - s * y + np.repeat(cx, counts), s * x + c * y + np.repeat(cy, counts)])
    tx, ty = -ra * sin_t, rb * cos_t  # d/dt along the axes
    tangent_x, tangent_y = c * tx - s * ty, s * tx + c * ty
    weights = np.hypot(tangent_x, tangent_y)
    normals = np.column_stack([tangent_y / weights, -tangent_x / weights])
    return points, normals, weights, counts


def _distort(points: np.ndarray, normals: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Samples and normals carried from undistorted into distorted pixels."""
    step = 0.5
    moved = intrinsics.distort_points(np.vstack([points, points + step * normals]))
    out, ahead = moved[: len(points)], moved[len(points):]
    direction = ahead - out
    length = np.linalg.norm(direction, axis=1)
    length[length == 0] = 1.0
    return out, direction / length[:, None]


def _longest_runs(flags: np.ndarray, weights: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per conic, the weight of its longest circular run of flagged samples.

    ``flags``, ``weights``: per sample, the samples of the conics one after
    another, ``counts[k]`` of conic ``k`` in order round it.  A run may wrap
    from a conic's last sample to its first.
    """
    out = np.zeros(len(counts))
    if not flags.any():
        return out
    starts = np.cumsum(counts) - counts
    owner = np.repeat(np.arange(len(counts)), counts)
    first = np.zeros(len(flags), dtype=bool)
    first[starts] = True
    begins = flags & (first | ~np.roll(flags, 1))
    run = np.cumsum(begins) - 1  # run index of each flagged sample (where flags)
    idx = np.flatnonzero(flags)
    run_weight = np.bincount(run[idx], weights=weights[idx], minlength=int(begins.sum()))
    run_owner = owner[np.flatnonzero(begins)]
    # A run ending on a conic's last sample continues into the one starting on its first sample.
    ends = starts + counts - 1
    wraps = flags[starts] & flags[ends] & (run[ends] != run[starts])
    head, tail = run[starts[wraps]], run[ends[wraps]]  # one pair of distinct runs per wrapping conic
    run_weight[head] += run_weight[tail]
    run_weight[tail] = 0.0
    np.maximum.at(out, run_owner, run_weight)
    return out


def _edge_offsets(
    points: np.ndarray, normals: np.ndarray, edgels: Edgels, params: VerificationParams
) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: distance (px, along the normal) to the nearest compatible edgel, ``inf`` if none, and
    whether any edgel (of any direction) lies on its probes.

    Compatible: within ``search_radius_px`` along the normal, gradient
    within ``max_angle_deg`` of the normal (``normals``: unit, or not
    finite: no edgel).  ``points`` must lie in the
    image (``0 <= x <= w - 1``, ``0 <= y <= h - 1``): their probes are
    looked up in the edge map padded by the search radius
    (:meth:`~invariant_recognition.detection.edges.Edgels.padded_index_map`), where
    those off the image find no edgel, without a bounds check per probe.
    """
    radius = params.search_radius_px
    # The map's border needs to hold the probes beyond the image; the edgels' own (INDEX_MAP_PAD) if it does.
    pad = max(int(math.ceil(radius)) + 1, INDEX_MAP_PAD)
    padded = edgels.padded_index_map(pad)
    offsets = np.linspace(-radius, radius, 2 * int(math.ceil(2 * radius)) + 1)
    kernel = _switch.active
    if kernel is not None:
        return kernel.edge_offsets(points, normals, padded, pad, edgels.positions, edgels.normals, offsets, radius,
                                    math.cos(math.radians(params.max_angle_deg)))
    # A sample without a finite normal (a degenerate distortion) probes only its own pixel, where no
    # edgel is compatible with a zero normal: it finds none, as its probes off the map did before.
    finite = np.isfinite(normals).all(axis=1)
    normals = np.where(np.isfinite(normals), normals, 0.0)
    # Probe pixels (n, probes per sample) in the padded map, as one linear index (exact in float64).
    px = np.rint(points[:, 0:1] + offsets * normals[:, 0:1])
    py = np.rint(points[:, 1:2] + offsets * normals[:, 1:2])
    py *= padded.shape[1]
    py += px
    lin = py.astype(np.intp)
    lin += pad * padded.shape[1] + pad
    # Gathers by take: fancy indexing of (n, 2) rows is ~10x slower in numpy 1.26 (same values).
    idx = padded.ravel().take(lin)
    # Only the probes that land on an edgel (a few of each sample's) are measured, sample by sample.
    hit = np.flatnonzero(idx >= 0)
    out = np.full(len(points), np.inf)
    evidence = np.zeros(len(points), dtype=bool)
    if not len(hit):
        return out, evidence
    edgel = idx.ravel().take(hit)
    sample = hit // idx.shape[1]
    evidence[sample] = True
    evidence &= finite  # a sample without a normal has no probes
    normal = normals.take(sample, axis=0)
    cosine = np.abs(np.einsum("nd,nd->n", edgels.normals.take(edgel, axis=0), normal))
    offset = np.abs(np.einsum("nd,nd->n", edgels.positions.take(edgel, axis=0) - points.take(sample, axis=0), normal))
    ok = np.flatnonzero((cosine >= math.cos(math.radians(params.max_angle_deg))) & (offset <= radius))
    if len(ok):
        sample, offset = sample.take(ok), offset.take(ok)
        first = np.flatnonzero(np.concatenate([[True], sample[1:] != sample[:-1]]))  # hits come sample by sample
        out[sample.take(first)] = np.minimum.reduceat(offset, first)
    return out, evidence
