"""Thin ellipses: their edgels corrected by a model of the blurred image before the refit.

A filled ellipse only a few px wide (a label seen nearly edge-on) is no
curved step edge: under the blur its two long sides push each other apart
(tenths of a px), and its tips, whose radius of curvature ``b^2 / a`` is a
fraction of a px, fade and recede toward the centre by about a blur sigma.
The edgels trace a blunt, fat outline whose ellipse fit is too long, too
wide and misses the end-reach test of the thin-ellipse rule.  The
first-order corrections of :mod:`.curvature` hold for neither (they assume
a smooth edge, or a band's two edges straight and parallel).

Instead, the edgels of a thin ellipse ``E`` are compared with those of a
model image: the filled ellipse ``E`` and the frame's other ellipses whose
edges reach it (their pixels' area coverage, from :data:`SUPERSAMPLING` x
:data:`SUPERSAMPLING` samples each, one contrast, added), blurred by the
camera's blur and then by exactly the detector's own smoothing, Sobel and
sub-pixel step.  The model's edgel minus the point of ``E`` it stands for
is the edge detector's bias there (at a tip, the recession along the major
axis; on the sides, the push apart); the measured edgels moved back by it
are fitted again, and the correction repeated from the new fit
(:data:`ITERATIONS` times, a fixed point: at the true ellipse the model's
bias is the image's).  The first :data:`_ANGLE_STEPS` corrections match
by parametric angle (the angle of a point scaled to the unit circle): the
model's edge pixel is found from ``E``'s boundary point at an edgel's
angle by climbing the model's gradient magnitude along its gradient, as
non-maximum suppression keeps it, and its bias is taken from the boundary
point at its own angle; that keeps a tip edgel matched with the model's
tip however far the first fit's tip is off.  The later ones take the
model's edgel at each measured edgel's own pixel and its nearest point on
``E``: the detector's sub-pixel step at that very pixel, exact at the
fixed point.

The model holds where the image is such filled ellipses: a thin ellipse
is taken only when few of its edgels have another edge, one the model
leaves out, within the reach of a push (:func:`edge_neighbours`,
:data:`MAX_DISTURBED`), and when the image near it is the model's but for
a residual of at most :data:`MAX_MISFIT` of its contrast
(:func:`image_misfit`; texture and shading leave more), judged after its
first correction (one the image does not show is not refined further)
and again on its last fit.  The frame's thin ellipses are corrected
together, one model image per cluster of them within the filters' reach
of one another.  The ellipses' area coverage of the pixels is computed in
a compiled kernel (``_kernels/ellipse_coverage.cpp``) when it is built,
with this module's numpy code as its reference.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable, NamedTuple

import cv2
import numpy as np

from ..._kernel_switch import KernelSwitch
from ..edges import model_gradients, model_subpixel
from ..optics_blur import camera_blurred
from ..fitting import ConicFits, FitParams, fit_conics
from ..fitting.exactness import ellipse_minor_axes
from .ellipses import ellipse_rows

if TYPE_CHECKING:
    from ..edges import Edgels

_switch = KernelSwitch("_coverage_kernel", __name__, "ellipse coverage on the numpy path")
kernel_available = _switch.available
use_compiled_kernel = _switch.use

__all__ = ["NeedleFits", "Neighbours", "MAX_MISFIT", "MAX_DISTURBED", "MAX_UNMODELLED_PUSH_PX", "push_reach", "SUPERSAMPLING", "ITERATIONS", "MIN_END_REACH",
           "MIN_MINOR_PX", "needle_rows", "needle_minor_limits", "needle_positions", "model_edgels", "edge_neighbours", "ellipse_darkness",
           "parametric_angles", "ellipse_points", "nearest_points", "blurred_coverage", "image_misfit",
           "kernel_available", "use_compiled_kernel"]

#: Samples per pixel side of the model's area coverage.
SUPERSAMPLING = 4
#: Model corrections and refits of each thin ellipse.
ITERATIONS = 5
#: A first fit whose edgels reach less than this share of its semi-major axis at either end is no
#: candidate (the tips recede by about a blur sigma, not by a large share of the ellipse).
MIN_END_REACH = 0.6
#: A first fit thinner than this (px) is no candidate (the two sides' push makes fits wider, not thinner).
MIN_MINOR_PX = 1.0
#: Largest :func:`image_misfit` of a thin ellipse the model explains: the image's residual from it at most
#: this share of its contrast (texture, shading and outlines that are no filled ellipse leave more).
MAX_MISFIT = 0.15
#: Largest share of a thin ellipse's edgels that edges left out of the model may disturb
#: (:func:`edge_neighbours`: a ring's other edges not found as conics, a card's outline).
MAX_DISTURBED = 0.4
#: Push (px) of an edge left out of the model on a thin ellipse's edgel that disturbs it (see :func:`push_reach`).
MAX_UNMODELLED_PUSH_PX = 0.1
#: Largest side (px) of a model image: longer thin ellipses are left to the edge corrections.
_MAX_PATCH_PX = 256
#: Largest side (px) of the model image of a frame's thin ellipses together.
_MAX_CANVAS_PX = 4096
#: Ellipses whose centres and semi-axes differ by less than this in sum (px) are one edge found twice.
_SAME_EDGE_PX = 1.5
#: Steps of the climb from a boundary point to the model's edge pixel (its tips recede by a few px at most).
_CLIMB_STEPS = 3
#: A refit at the measured pixels that moves the centre and semi-axes by less than this in sum (px) is settled.
_SETTLED_PX = 0.02
#: Corrections matched by parametric angle before those matched at the measured pixels.
_ANGLE_STEPS = 2
#: Blurred coverage above which a pixel is near enough an ellipse to judge the model by (see :func:`image_misfit`).
_BAND_COVERAGE = 0.02
#: Half the diagonal of a pixel (px), with a margin.
_HALF_DIAGONAL = 0.75
#: Fixed-point steps of :func:`push_reach`.
_REACH_STEPS = 8
#: Newton steps of the nearest points on an ellipse.
_FOOT_STEPS = 8


def needle_rows(fits: ConicFits, rows: np.ndarray, closed: np.ndarray, params: FitParams,
                wider: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None) -> np.ndarray:
    """The ``rows`` of ``fits`` (closed chains where ``closed``) that are thin-ellipse candidates.

    A candidate is an ellipse with a semi-minor axis between
    :data:`MIN_MINOR_PX` and ``params.thin_minor_axis``, a clear
    eigenvalue gap (``params.max_eigen_ratio``) and edgels reaching at
    least :data:`MIN_END_REACH` of its semi-major axis at both ends.
    ``wider``: for the rows of closed ellipses not thinner than
    ``params.thin_minor_axis``, the semi-minor axis (px) below which such an
    ellipse is thin for the blur (:func:`needle_minor_limits`), and their
    end reach (rows, limits) -> (limits, reaches); without it, none is.
    """
    rows = np.asarray(rows, dtype=np.intp)[np.asarray(closed, dtype=bool)]
    if len(rows) == 0 or fits.end_reach is None:
        return rows
    minor = fits.minor_axes[rows]
    reach = fits.end_reach[rows]
    limit = np.full(len(rows), params.thin_minor_axis)
    with np.errstate(invalid="ignore"):
        gapped = fits.eigen_ratio[rows] <= params.max_eigen_ratio
        beyond = np.nonzero(gapped & (minor >= params.thin_minor_axis))[0]
    if wider is not None and len(beyond):
        limit[beyond], reach[beyond] = wider(rows[beyond])
    with np.errstate(invalid="ignore"):
        ok = (minor >= MIN_MINOR_PX) & (minor < limit) & gapped & (reach >= MIN_END_REACH)
    return rows[ok]


def needle_minor_limits(minor_angles: np.ndarray, smoothing_var: float, motion: tuple[float, float],
                        params: FitParams) -> np.ndarray:
    """Per ellipse (its minor axis at ``minor_angles``, rad), the semi-minor axis (px) below which its two long
    sides push each other apart by more than :data:`MAX_UNMODELLED_PUSH_PX`: half the :func:`push_reach` of the
    smoothing across them (``smoothing_var`` px^2 all round, and a linear ``motion`` blur's ``l^2 / 12``
    projected on the minor axis), at least ``params.thin_minor_axis``."""
    length, direction = motion
    across = smoothing_var + length**2 * np.cos(np.asarray(minor_angles, dtype=np.float64) - direction) ** 2 / 12.0
    return np.maximum(params.thin_minor_axis, 0.5 * np.array([push_reach(float(v)) for v in across.tolist()]))


class NeedleFits(NamedTuple):
    """Thin ellipses corrected by the model.

    ``positions`` (n, 2) px: their edgels corrected (the sets not judged
    are left where their correction stopped mattering); ``disturbed`` (n,):
    the edgels another edge outside the model reaches (:func:`edge_neighbours`);
    ``misfit`` (k,) per set: :func:`image_misfit` of its last fit (inf
    where it was not judged: no image given, or more than
    :data:`MAX_DISTURBED` of its edgels disturbed).
    """

    positions: np.ndarray
    disturbed: np.ndarray
    misfit: np.ndarray


def needle_positions(edgels: Edgels, idx: np.ndarray, offsets: np.ndarray, mats: np.ndarray, optics_var: float,
                     params: FitParams, table: np.ndarray, darkness: Callable[[np.ndarray], np.ndarray],
                     rows: np.ndarray, owner: np.ndarray, grey: np.ndarray | None = None,
                     motion: tuple[float, float] = (0.0, 0.0)) -> NeedleFits:
    """The edgels ``idx`` of thin-ellipse sets (set ``i``: ``idx[offsets[i]:offsets[i + 1]]``) corrected.

    ``mats``: (k, 3, 3) the sets' first fits; ``optics_var``: the camera's
    blur variance (px^2, the pixel area not included); ``table``: (m, 5)
    the frame's ellipses (``cx, cy, a, b, theta`` px, rad; NaN rows: none),
    set ``i`` being row ``rows[i]``; ``darkness``: for rows of ``table``,
    +1 where that ellipse is darker inside than out, -1 where brighter
    (asked only for the rows drawn beside a set); ``owner``: per edgel of the frame, the row of
    the ellipse it belongs to (-1: none).  The model draws beside each
    set's own the ellipses with an edgel within the reach of a push of its
    edgels (:func:`edge_neighbours`; two edges a few px apart push each
    other apart), the thin ones as last fitted.  Returns the measured
    positions moved back by the model's bias (module docstring), after
    :data:`ITERATIONS` refits (a set whose refit stops being an ellipse
    keeps its last correction), and, with ``grey`` (the image in grey
    levels), how far the image near each last fit is from the model
    (:func:`image_misfit`).  ``motion``: a linear motion blur on top of
    the camera's (path length px, direction rad; see
    :func:`~..optics_blur.camera_blurred`), which the model applies too.
    """
    measured = edgels.positions.take(idx, axis=0)
    pixels = edgels.pixels.take(idx, axis=0)
    normals = edgels.normals.take(idx, axis=0)
    out = measured.copy()
    ell = ellipse_rows(mats)
    live = np.all(np.isfinite(ell), axis=1)
    sigma_o = math.sqrt(max(optics_var, 0.0))
    table = np.column_stack([table, np.full(len(table), np.nan)])  # the darkness, where asked
    table[rows, :5] = ell
    table[rows, 5] = [ellipse_darkness(ell[i], measured[offsets[i]:offsets[i + 1]], normals[offsets[i]:offsets[i + 1]])
                      if live[i] else 1.0 for i in range(len(mats))]
    # Along a motion's path the smoothing is widest: its variance l^2 / 12 adds to the reach of a push.
    reach = push_reach(optics_var + motion[0]**2 / 12.0 + edgels.sigma**2 + 1.0 / 3.0)
    counts = np.diff(offsets)
    near_rows, disturbed = [], []
    for i in range(len(mats)):
        found = edge_neighbours(edgels, idx[offsets[i]:offsets[i + 1]], owner, reach)
        near = found.rows[(found.rows != rows[i]) & np.all(np.isfinite(table[found.rows, :5]), axis=1)]
        unknown = near[np.isnan(table[near, 5])]
        if len(unknown):
            table[unknown, 5] = darkness(unknown)
        near_rows.append(near)
        disturbed.append(found.disturbed)
    disturbed_all = np.concatenate(disturbed) if disturbed else np.zeros(0, dtype=bool)
    share = np.add.reduceat(disturbed_all.astype(np.float64), offsets[:-1]) / counts if len(mats) else np.zeros(0)
    judged = live & (share <= MAX_DISTURBED)  # the others are corrected as neighbours, not judged

    def drawn(i: int) -> np.ndarray:
        """Set ``i``'s ellipse and its neighbours (copies of its own edge left out), as the model draws them."""
        own = table[rows[i]]
        near = table[near_rows[i]]
        copy = (np.abs(near[:, :4] - own[:4]).sum(axis=1) < _SAME_EDGE_PX) & (near[:, 5] == own[5])
        return np.vstack([own, near[~copy]])

    owner_set = np.repeat(np.arange(len(mats)), counts)
    coverage: dict[tuple[float, ...], tuple[int, int, np.ndarray]] = {}
    def that_matter() -> np.ndarray:
        """The sets judged and those beside one: what is returned is the judged sets' corrections and misfits,
        which their own fits and those of their neighbours make."""
        beside = np.concatenate([near_rows[i] for i in np.nonzero(judged)[0].tolist()] + [np.zeros(0, np.intp)])
        return judged | np.isin(rows, beside)

    matter = that_matter()
    for step in range(ITERATIONS):
        sets = np.nonzero(live)[0]
        if not np.any(matter[sets]):  # none that matters is refined further
            break
        # One model image for all the sets: each drawn ellipse once (a copy of a set's own edge, found
        # in another chain, is not drawn again); edges beyond a set's neighbours are beyond a push's reach.
        drawn_rows = _distinct_rows(table, np.concatenate([rows[sets]] + [near_rows[i] for i in sets.tolist()]))
        pts = np.nonzero(live[owner_set])[0]
        per_point = ell[owner_set[pts]]
        climb = _CLIMB_STEPS if step < _ANGLE_STEPS else 0
        if step < _ANGLE_STEPS:
            # Each model edgel's bias is taken from the boundary point at its own angle; the measured
            # edgels' by their angles, interpolated between the model's.
            angles = parametric_angles(per_point, measured[pts])
            starts = ellipse_points(per_point, angles)
        else:
            starts = pixels[pts].astype(np.float64)  # the model's edgels at the measured edgels' own pixels
        model = model_edgels(table[drawn_rows], starts, sigma_o, edgels.sigma, climb, owner_set[pts], coverage,
                             motion)
        if model is None:
            live[sets] = judged[sets] = False
            break
        if step < _ANGLE_STEPS:
            at = parametric_angles(per_point, model)
            bias = model - ellipse_points(per_point, at)
            for i in sets.tolist():
                mine = owner_set[pts] == i
                lo, hi = int(offsets[i]), int(offsets[i + 1])
                out[lo:hi, 0] = measured[lo:hi, 0] - np.interp(angles[mine], at[mine], bias[mine, 0], period=2 * math.pi)
                out[lo:hi, 1] = measured[lo:hi, 1] - np.interp(angles[mine], at[mine], bias[mine, 1], period=2 * math.pi)
        else:
            out[pts] = measured[pts] - (model - nearest_points(per_point, model))  # each moved onto its ellipse
        sub_off = np.concatenate([[0], np.cumsum(counts[sets])]).astype(np.int64)
        refit = fit_conics(out[pts], sub_off, params, covariance=False, screen=False)
        new = ellipse_rows(refit.matrices)
        ok = np.all(np.isfinite(new), axis=1) & (ellipse_minor_axes(refit.matrices) >= MIN_MINOR_PX / 2)
        moved = np.abs(new[:, :4] - ell[sets, :4]).sum(axis=1)
        ell[sets[ok]] = new[ok]
        table[rows[sets[ok]], :5] = new[ok]
        live[sets[~ok]] = False
        if step >= _ANGLE_STEPS:
            live[sets[ok & (moved < _SETTLED_PX)]] = False  # at its fixed point: refined no further
        if step == 0 and grey is not None:
            # One correction brings a thin ellipse near its fixed point: one the image does not show is not refined.
            for i in np.nonzero(live & judged)[0].tolist():
                if image_misfit(grey, drawn(i)[:, :5], sigma_o, motion) > MAX_MISFIT:
                    live[i] = judged[i] = False
            matter = that_matter()
    misfit = np.full(len(mats), np.inf)
    if grey is not None:
        for i in np.nonzero(judged & np.all(np.isfinite(ell), axis=1))[0].tolist():
            misfit[i] = image_misfit(grey, drawn(i)[:, :5], sigma_o, motion)
    return NeedleFits(out, disturbed_all, misfit)


def model_edgels(ellipses: np.ndarray, starts: np.ndarray, optics_sigma: float, detector_sigma: float,
                 climb: int, groups: np.ndarray | None = None,
                 cache: dict[tuple[float, ...], tuple[int, int, np.ndarray]] | None = None,
                 motion: tuple[float, float] = (0.0, 0.0)) -> np.ndarray | None:
    """The detector's edgels nearest ``starts`` ((n, 2) px) in a model image of filled ellipses.

    ``ellipses``: (m, 6) rows ``cx, cy, a, b, theta`` (px, rad) and the
    ellipse's darkness (+1 darker inside than its surround, -1 brighter;
    all of one contrast, added where they overlap).  The model: each
    ellipse's area coverage of the pixels, a Gaussian of ``optics_sigma``
    px (the camera's) and the linear ``motion`` blur (path length px,
    direction rad; :func:`~..optics_blur.camera_blurred`), then the detector's gradients
    (:func:`~..edges.model_gradients`, ``detector_sigma``); from the pixel
    of each start, up to ``climb`` steps to the neighbour along
    the gradient (either way) with the larger magnitude, then the
    sub-pixel step (:func:`~..edges.model_subpixel`) there.  ``groups``:
    (n,) the set of each start; the model is made over the box of each
    cluster of sets whose boxes (their starts and the filters' reach)
    overlap, not over all at once.  ``cache``: coverages already made,
    kept by ellipse.  None when a box would exceed
    :data:`_MAX_CANVAS_PX` a side.
    """
    reach = int(math.ceil(4.0 * (optics_sigma + detector_sigma) + motion[0] / 2.0)) + 3 + climb
    start_px = np.rint(starts).astype(np.int64)
    groups = np.zeros(len(starts), dtype=np.intp) if groups is None else np.asarray(groups)
    out = np.empty((len(starts), 2))
    cache = {} if cache is None else cache
    clusters = _clusters(start_px, groups, reach)
    if any(max(x1 - x0, y1 - y0) > _MAX_CANVAS_PX for _, (x0, y0, x1, y1) in clusters):
        return None
    # Each ellipse's coverage over the part of its own box that a cluster's image may hold (kept by
    # ellipse, and made again over more where a later model needs more); the image blurred once (it is linear).
    ux0, uy0 = min(c[1][0] for c in clusters), min(c[1][1] for c in clusters)
    ux1, uy1 = max(c[1][2] for c in clusters), max(c[1][3] for c in clusters)
    layers = []
    for key in map(tuple, ellipses[:, :5].tolist()):
        half = key[2] + 2.0
        bx0, by0 = int(math.floor(key[0] - half)), int(math.floor(key[1] - half))
        size = int(math.ceil(2.0 * half)) + 2
        nx0, ny0, nx1, ny1 = max(bx0, ux0), max(by0, uy0), min(bx0 + size, ux1), min(by0 + size, uy1)
        if nx1 <= nx0 or ny1 <= ny0:
            layers.append((bx0, by0, np.zeros((0, 0), dtype=np.float32)))  # in no cluster's image
            continue
        known = cache.get(key)
        if known is not None:
            kx0, ky0, layer = known
            if kx0 <= nx0 and ky0 <= ny0 and kx0 + layer.shape[1] >= nx1 and ky0 + layer.shape[0] >= ny1:
                layers.append(known)
                continue
            nx0, ny0 = min(nx0, kx0), min(ny0, ky0)
            nx1, ny1 = max(nx1, kx0 + layer.shape[1]), max(ny1, ky0 + layer.shape[0])
        cache[key] = (nx0, ny0, blurred_coverage(np.array([key]), (nx0, ny0, nx1 - nx0, ny1 - ny0), 0.0)[0])
        layers.append(cache[key])
    boxes = np.array([(bx0, by0, bx0 + layer.shape[1], by0 + layer.shape[0]) for bx0, by0, layer in layers],
                     dtype=np.int64).reshape(-1, 4)
    darkness = ellipses[:, 5].astype(np.float32)
    for members, (x0, y0, x1, y1) in clusters:
        w, h = x1 - x0, y1 - y0
        image = np.zeros((h, w), dtype=np.float32)
        overlapping = (boxes[:, 0] < x1) & (boxes[:, 2] > x0) & (boxes[:, 1] < y1) & (boxes[:, 3] > y0)
        for k in np.nonzero(overlapping)[0].tolist():  # in the rows' order: the sums round alike
            bx0, by0, layer = layers[k]
            lx0, ly0 = max(bx0, x0), max(by0, y0)
            lx1, ly1 = min(bx0 + layer.shape[1], x1), min(by0 + layer.shape[0], y1)
            image[ly0 - y0:ly1 - y0, lx0 - x0:lx1 - x0] -= darkness[k] * layer[ly0 - by0:ly1 - by0,
                                                                                lx0 - bx0:lx1 - bx0]
        image = camera_blurred(image, optics_sigma, motion)
        dx, dy = model_gradients(image, detector_sigma)
        magnitude = np.hypot(dx, dy)
        q = start_px[members] - np.array([x0, y0])
        for _ in range(climb):
            gxq, gyq = dx[q[:, 1], q[:, 0]], dy[q[:, 1], q[:, 0]]
            norm = np.maximum(np.hypot(gxq, gyq), 1e-12)
            step = np.column_stack([np.rint(gxq / norm), np.rint(gyq / norm)]).astype(np.int64)
            ahead, behind = q + step, q - step
            here = magnitude[q[:, 1], q[:, 0]]
            m_ahead, m_behind = magnitude[ahead[:, 1], ahead[:, 0]], magnitude[behind[:, 1], behind[:, 0]]
            q = np.where((m_ahead > here) & (m_ahead >= m_behind), ahead.T,
                         np.where(m_behind > here, behind.T, q.T)).T
        out[members] = model_subpixel(dx, dy, q) + np.array([x0, y0], dtype=np.float64)
    return out


def _clusters(px: np.ndarray, groups: np.ndarray, reach: int) -> list[tuple[np.ndarray, tuple[int, int, int, int]]]:
    """The starts ``px`` (n, 2) int by cluster of their ``groups`` whose boxes (``reach`` px about their starts)
    overlap: per cluster, the starts' indices and the box ``x0, y0, x1, y1`` (exclusive ends)."""
    order = np.argsort(groups, kind="stable")
    ids, first = np.unique(groups[order], return_index=True)
    lo = np.minimum.reduceat(px[order], first, axis=0) - reach
    hi = np.maximum.reduceat(px[order], first, axis=0) + reach + 1
    boxes = np.column_stack([lo, hi]).tolist()
    members = [[int(g)] for g in ids]
    merged = True
    while merged:
        merged = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                if a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]:
                    boxes[i] = [min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])]
                    members[i] += members.pop(j)
                    boxes.pop(j)
                    merged = True
                    break
            if merged:
                break
    cluster_of = np.zeros(int(ids[-1]) + 1, dtype=np.intp)
    for c, m in enumerate(members):
        cluster_of[m] = c
    by_cluster = np.argsort(cluster_of[groups], kind="stable")  # each cluster's starts in ascending order
    sizes = np.bincount(cluster_of[groups], minlength=len(members))
    return [(idx, (b[0], b[1], b[2], b[3])) for idx, b in zip(np.split(by_cluster, np.cumsum(sizes)[:-1]), boxes)]


def _columns(ellipse: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """``cx, cy, a, b, cos theta, sin theta`` of one ellipse (5,) or one per point (n, 5)."""
    e = np.broadcast_to(np.asarray(ellipse, dtype=np.float64)[..., :5], (n, 5))
    return e[:, 0], e[:, 1], e[:, 2], e[:, 3], np.cos(e[:, 4]), np.sin(e[:, 4])


def parametric_angles(ellipse: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """The parametric angle (rad) on ``ellipse`` (``cx, cy, a, b, theta``, px, rad; one, or one per point) of each
    of ``pts`` (n, 2) px: that of the point scaled to the unit circle, ``atan2(v / b, u / a)`` in the ellipse's axes."""
    cx, cy, a, b, c, sn = _columns(ellipse, len(pts))
    dx, dy = pts[:, 0] - cx, pts[:, 1] - cy
    return np.arctan2((dy * c - dx * sn) / b, (dx * c + dy * sn) / a)


def ellipse_points(ellipse: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """The points (n, 2) px of ``ellipse`` (``cx, cy, a, b, theta``, px, rad; one, or one per angle) at
    parametric ``angles`` (rad)."""
    cx, cy, a, b, c, sn = _columns(ellipse, len(angles))
    fx, fy = a * np.cos(angles), b * np.sin(angles)
    return np.column_stack([cx + fx * c - fy * sn, cy + fx * sn + fy * c])


def ellipse_darkness(ellipse: np.ndarray, pts: np.ndarray, normals: np.ndarray) -> float:
    """+1 when the edgels ``pts`` of ``ellipse`` have gradients (dark to bright) pointing out of it on the whole, else -1."""
    return 1.0 if float(np.sum(np.einsum("ij,ij->i", normals, pts - ellipse[:2]))) >= 0.0 else -1.0


def nearest_points(ellipse: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """The nearest point of ``ellipse`` (``cx, cy, a, b, theta``, px, rad; one, or one per point) to each of
    ``pts`` (n, 2) px.

    Newton's method on the parametric angle of the foot point, from :func:`parametric_angles`.
    """
    cx, cy, a, b, c, sn = _columns(ellipse, len(pts))
    dx, dy = pts[:, 0] - cx, pts[:, 1] - cy
    u, v = dx * c + dy * sn, dy * c - dx * sn
    t = np.arctan2(v / b, u / a)
    for _ in range(_FOOT_STEPS):
        cos_t, sin_t = np.cos(t), np.sin(t)
        ex, ey = a * cos_t - u, b * sin_t - v
        tx, ty = -a * sin_t, b * cos_t
        slope = tx * tx + ty * ty - ex * a * cos_t - ey * b * sin_t
        t = t - (ex * tx + ey * ty) / np.where(np.abs(slope) > 1e-12, slope, 1e-12)
    return ellipse_points(ellipse, t)


def blurred_coverage(ellipses: np.ndarray, box: tuple[int, int, int, int], optics_sigma: float,
                     motion: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """(m, h, w) float32: each of ``ellipses`` ((m, 5) ``cx, cy, a, b, theta``, px, rad) as the camera sees it.

    Its area coverage of the pixels of ``box`` (``x0, y0, w, h``: the
    pixels ``x0 .. x0 + w - 1``, ``y0 .. y0 + h - 1``), from
    :data:`SUPERSAMPLING` x :data:`SUPERSAMPLING` samples each
    (:func:`_coverage`), blurred by a Gaussian of ``optics_sigma`` px and the
    linear ``motion`` blur (:func:`~..optics_blur.camera_blurred`).
    """
    x0, y0, w, h = box
    out = np.empty((len(ellipses), h, w), dtype=np.float32)
    compiled = _switch.active
    for k, (cx, cy, a, b, theta) in enumerate(ellipses.tolist()):
        c, sn = math.cos(theta), math.sin(theta)
        layer = (_coverage(cx, cy, a, b, c, sn, box) if compiled is None else
                 compiled.coverage(cx, cy, a, b, c, sn, x0, y0, w, h, SUPERSAMPLING, _HALF_DIAGONAL))
        out[k] = camera_blurred(layer, optics_sigma, motion)
    return out


def _coverage(cx: float, cy: float, a: float, b: float, c: float, sn: float,
              box: tuple[int, int, int, int]) -> np.ndarray:
    """(h, w) float32 area coverage of the pixels of ``box`` (``x0, y0, w, h``) by the filled ellipse of centre
    ``cx, cy``, semi-axes ``a, b`` (px) and major axis along ``(c, sn)``; the reference of the compiled kernel.

    A pixel whose centre is further than :data:`_HALF_DIAGONAL` from the boundary is wholly in or out
    (the ellipse scaled by ``r`` lies at least ``(r - 1) b`` from it); the others are the share of their
    :data:`SUPERSAMPLING` x :data:`SUPERSAMPLING` samples inside.
    """
    x0, y0, w, h = box
    s = (np.arange(SUPERSAMPLING) + 0.5) / SUPERSAMPLING - 0.5
    sx, sy = (q.ravel() for q in np.meshgrid(s, s))
    px = (x0 + np.arange(w, dtype=np.float64))[None, :]
    py = (y0 + np.arange(h, dtype=np.float64))[:, None]
    xs, ys = px - cx, py - cy
    u = (xs * c + ys * sn) / a
    v = (ys * c - xs * sn) / b
    r = np.sqrt(u * u + v * v)
    layer = (r <= 1.0).astype(np.float32)
    edge_y, edge_x = np.nonzero(np.abs(r - 1.0) * b <= _HALF_DIAGONAL)
    if len(edge_y):
        qx = (x0 + edge_x)[:, None] + sx[None, :] - cx
        qy = (y0 + edge_y)[:, None] + sy[None, :] - cy
        qu = (qx * c + qy * sn) / a
        qv = (qy * c - qx * sn) / b
        layer[edge_y, edge_x] = (qu * qu + qv * qv <= 1.0).mean(axis=1)
    return layer


def image_misfit(grey: np.ndarray, ellipses: np.ndarray, optics_sigma: float,
                 motion: tuple[float, float] = (0.0, 0.0)) -> float:
    """How far ``grey`` near ``ellipses[0]`` is from the model of filled ellipses: residual over contrast.

    ``ellipses``: (m, 5) px, rad, the first the one judged, the others
    drawn beside it.  The pixels where the first's blurred coverage
    (:func:`blurred_coverage`, ``optics_sigma``, ``motion``) exceeds
    :data:`_BAND_COVERAGE` are fitted, by least squares, as an affine
    background (a shading ramp) plus each ellipse's coverage times its own
    contrast; returns the robust scale of the residuals (1.4826 times their
    median absolute value, grey levels as ``grey``) over the first's
    contrast (the box cut to the image), inf where the fit has no contrast.
    """
    cx, cy, a = (float(v) for v in ellipses[0, :3])
    reach = int(math.ceil(a + 3.0 * optics_sigma + motion[0] / 2.0)) + 3
    if 2 * reach + 1 > _MAX_PATCH_PX:
        return math.inf
    x0, y0 = max(int(math.floor(cx)) - reach, 0), max(int(math.floor(cy)) - reach, 0)
    x1, y1 = min(int(math.floor(cx)) + reach + 1, grey.shape[1]), min(int(math.floor(cy)) + reach + 1, grey.shape[0])
    if x1 - x0 < 3 or y1 - y0 < 3:
        return math.inf
    layers = blurred_coverage(ellipses, (x0, y0, x1 - x0, y1 - y0), optics_sigma, motion)
    band = layers[0] > _BAND_COVERAGE
    ys, xs = np.nonzero(band)
    values = grey[y0:y1, x0:x1][band].astype(np.float64)
    design = np.column_stack([np.ones(len(xs)), xs - (cx - x0), ys - (cy - y0)] + [layer[band] for layer in layers])
    coef, *_ = np.linalg.lstsq(design, values, rcond=None)
    contrast = abs(float(coef[3]))
    if not contrast > 0:
        return math.inf
    scale = 1.4826 * float(np.median(np.abs(values - design @ coef)))
    return scale / contrast




class Neighbours(NamedTuple):
    """What lies within a push's reach of a set's edgels: ``rows`` the ellipses (rows of the frame's table)
    with an edgel there; ``disturbed`` (n,) per edgel of the set, an edge of no ellipse is within reach."""

    rows: np.ndarray
    disturbed: np.ndarray


def edge_neighbours(edgels: Edgels, own: np.ndarray, owner: np.ndarray, reach: float) -> Neighbours:
    """The ellipses and the edges of none within ``reach`` px of the edgels ``own`` (indices).

    ``owner``: per edgel of the frame, the row of the ellipse it belongs to
    (-1: none).  An edge pixel belongs to an ellipse when it is, or touches
    (8-neighbours: Canny's edges are up to two pixels thick), one of its
    edgels' pixels; an edge of none pushes ``own``'s edgels by what the
    model cannot undo.
    """
    px = edgels.pixels[own]
    h, w = edgels.index_map.shape
    r = int(math.ceil(reach)) + 2
    x0, y0 = max(int(px[:, 0].min()) - r, 0), max(int(px[:, 1].min()) - r, 0)
    x1, y1 = min(int(px[:, 0].max()) + r + 1, w), min(int(px[:, 1].max()) + r + 1, h)
    found = edgels.index_map[y0:y1, x0:x1]
    edge = found >= 0
    mine = np.zeros(found.shape, dtype=np.uint8)
    mine[px[:, 1] - y0, px[:, 0] - x0] = 1
    within = cv2.distanceTransform(1 - mine, cv2.DIST_L2, 5) <= reach
    rows = np.full(found.shape, -1, dtype=np.int64)
    rows[edge] = owner[found[edge]]
    near = np.unique(rows[within & (rows >= 0)])
    claimed = cv2.dilate((rows >= 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    other = edge & ~claimed
    if not other.any():
        return Neighbours(near, np.zeros(len(own), dtype=bool))
    distance = cv2.distanceTransform((~other).astype(np.uint8), cv2.DIST_L2, 5)
    return Neighbours(near, distance[px[:, 1] - y0, px[:, 0] - x0] <= reach)


def push_reach(var: float, push: float = MAX_UNMODELLED_PUSH_PX) -> float:
    """The distance (px) between two facing edges of opposite polarity beyond which each pushes the other less than
    ``push`` px, for smoothing of variance ``var`` (px^2) across them.

    The edges of a band ``d`` px wide move apart by about ``d exp(-d^2 / (2 var))`` each (the
    band push of :mod:`.curvature` to first order); the larger root of that equal to ``push``,
    by fixed-point iteration of ``d = sqrt(2 var ln(d / push))`` from ``d`` = 3 sigmas.
    """
    d = 3.0 * math.sqrt(var)
    for _ in range(_REACH_STEPS):
        d = math.sqrt(2.0 * var * math.log(max(d / push, math.e)))
    return d


def _distinct_rows(table: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The distinct ``rows`` of ``table``, each edge once: a row that is a copy of one before it (centres and
    semi-axes within :data:`_SAME_EDGE_PX` in sum, same darkness) is left out."""
    unique = np.array(list(dict.fromkeys(rows.tolist())), dtype=np.intp)
    rows_of = table[unique]
    copy = ((np.abs(rows_of[:, None, :4] - rows_of[None, :, :4]).sum(axis=2) < _SAME_EDGE_PX)
            & (rows_of[:, None, 5] == rows_of[None, :, 5]))
    kept: list[int] = []
    for n in range(len(unique)):
        if not copy[n, kept].any():
            kept.append(n)
    return unique[kept]
