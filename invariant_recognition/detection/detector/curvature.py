"""Undoing the smoothing's bias on the edgels of an exact conic before it is refitted.

Smoothing pulls an edge toward its centre of curvature, and on a thin
ellipse pushes its two opposite edges apart (see
:class:`~.params.DetectorParams`, ``curvature_correction``).  It also
pushes apart the edges of two *different* conics that face each other
across a narrow band of the other polarity (two dark ellipses a few pixels
apart, the two edges of a thin ring): by how much depends on the blur the
image has seen.  Where such a band runs along a small share of a conic,
:func:`near_facing_edges` finds those edgels and the refit leaves them out;
where it runs along most of it (a thin ring), :func:`facing_bands` measures
the band and :func:`undo_curvature_bias` moves both edges back by their
push (:func:`band_push`, :func:`band_half_widths`).  The per-point search of
:func:`facing_bands` runs in a compiled kernel (``_kernels/facing_bands.cpp``)
when it is built, with this module's numpy code as its reference.
"""

from __future__ import annotations

import math

import numpy as np

from ..._kernel_switch import KernelSwitch

_switch = KernelSwitch("_band_kernel", __name__, "finding facing edges on the numpy path")
kernel_available = _switch.available
use_compiled_kernel = _switch.use

__all__ = ["undo_curvature_bias", "near_facing_edges", "facing_bands", "band_push", "band_half_widths",
           "FACING_REACH_SIGMAS", "FACING_MAX_SHARE", "THIN_BAND_SLACK_PX", "PEAK_VARIANCE", "kernel_available", "use_compiled_kernel"]

#: Edges of two conics facing each other across a band narrower than this many
#: standard deviations of the smoothing across the edge (at least the detector's own,
#: more with the camera's blur) push each other measurably apart.
FACING_REACH_SIGMAS = 6.0
#: A conic keeps all its edgels when more than this share of them face another conic
#: (a thin ring's two edges face each other all round: leaving them out leaves nothing).
FACING_MAX_SHARE = 0.4
#: How much shorter (px) than the exactness limit a conic's minor axis may be measured when
#: it faces another conic across a band: the band's push (:func:`band_push`, taken up to
#: ``_MAX_PUSH_SIGMAS`` standard deviations of the smoothing per edge) moves the inner edge
#: of a thin ring toward its centre.
THIN_BAND_SLACK_PX = 0.5
#: Variance (px^2) the two-edge gradient profile of a band shows beyond the smoothing across
#: its edges (Gaussians, pixel area, Sobel pair): the sub-pixel parabola through three
#: samples of a peak that the other edge's lobe makes lopsided reads it farther out.  Set so
#: that :func:`band_push` matches the edgels of rendered straight bands (see the tests).
PEAK_VARIANCE = 0.28
#: Half-width (standard deviations of the smoothing across a band) below which the
#: separation of its edges' maxima grows at under a third of the width's rate (the two
#: maxima stay about a sigma out whatever the width): a small error in the separation
#: there would make a large one in the width, so no push is taken larger than this
#: width's.
_MIN_HALF_WIDTH_SIGMAS = 0.75
#: Newton steps of :func:`band_half_widths`.
_NEWTON_STEPS = 8
#: Bands narrower than this (px) are one edge found twice, not two facing edges.
_FACING_MIN_PX = 1.0


def undo_curvature_bias(mats: np.ndarray, pts: np.ndarray, counts: np.ndarray, blur_var: float,
                        facing: np.ndarray | None = None, facing_blur_var: float | None = None,
                        motion: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Edgels moved away from their centre of curvature by ``s_t^2 kappa / 2``.

    Smoothing a curved step edge with a kernel of variance ``s_t^2`` along
    the edge (tangentially) moves the gradient maximum toward the centre of
    curvature by ``s_t^2 kappa / 2`` (``kappa``: curvature, 1/px; exact to
    first order in ``s kappa``; the gradient-magnitude profile along the
    normal stays a Gaussian, so the parabolic sub-pixel step is unbiased
    about it).  ``s_t^2`` is :func:`_tangential_variance` at each point's
    normal, with ``blur_var`` the isotropic part.  ``kappa`` is that of the
    fitted conic ``mats[i]`` (for the ``counts[i]`` points of set ``i``, sets
    one after another) at each point:
    ``(F_y^2 F_xx - 2 F_x F_y F_xy + F_x^2 F_yy) / |grad F|^3``.  The shift
    is capped at 0.5 px (where ``s kappa`` is not small the formula fails).

    ``facing`` (optional, px per point, NaN where none; see
    :func:`facing_bands`): the signed distance along the conic's normal to
    the edge of another conic across a band of the other polarity.  The two
    edges of that band push each other apart as the two sides of a thin
    ellipse do (equal contrasts assumed), seen with the variance across the
    edge plus :data:`PEAK_VARIANCE`; the measured distance is the true
    width plus both pushes, so the true half-width is found by inverting
    :func:`band_push` (:func:`band_half_widths`) and the point moved toward
    the other edge by its push, which is capped at that of a band
    :data:`_MIN_HALF_WIDTH_SIGMAS` standard deviations wide either side.
    ``facing_blur_var`` (px^2, default ``blur_var``): the isotropic
    variance that push is computed with.

    ``motion``: a linear motion blur (path length ``l`` px, direction rad;
    length 0: none), a box of variance ``l^2 / 12`` along its path: its
    share along each edge adds to ``s_t^2``, its share across to the
    variance across the edge.
    """
    # Per point (a, b), (b, c), (d, e): the gradient's two components come from one operation on
    # (2, n) arrays, with the same arithmetic as the per-component expressions.
    coef = mats.reshape(len(mats), 9)[:, [0, 1, 1, 4, 2, 5]].T
    per_point = np.repeat(coef, counts, axis=1)
    ab, bc, de = per_point[0:2], per_point[2:4], per_point[4:6]
    a, b, c = ab[0], ab[1], bc[1]
    grad = ab * pts[:, 0]
    grad += bc * pts[:, 1]
    grad += de
    grad *= 2  # (F_x, F_y) = 2 (a x + b y + d, b x + c y + e)
    fx, fy = grad[0], grad[1]
    g = np.hypot(fx, fy)
    g = np.where(g > 0, g, np.inf)
    kappa = (fy * fy * 2 * a - 2 * fx * fy * 2 * b + fx * fx * 2 * c) / g**3
    cos, sin = np.abs(grad / g)
    sin2phi_sq = (2 * sin * cos) ** 2
    var_n = blur_var + 1.0 / 3.0 + sin2phi_sq / 12  # variance across the edge (see _tangential_variance)
    path_t = 0.0
    if motion[0] > 0:
        path_var = motion[0] ** 2 / 12.0
        across_share = ((fx * math.cos(motion[1]) + fy * math.sin(motion[1])) / g) ** 2
        var_n = var_n + path_var * across_share
        # The path's share along the edge, a box of half-length h = l |t . m| / 2: its first-order pull holds
        # while the edge stays near its tangent over the box (h kappa small); it is taken in full up to
        # h kappa = 1/2 and not at all from 1 (a thin ellipse's tips: the model of .needles is what holds there).
        along_share = 1.0 - across_share
        reach = 0.5 * motion[0] * np.sqrt(along_share) * np.abs(kappa)
        path_t = path_var * along_share * np.clip(2.0 - 2.0 * reach, 0.0, 1.0)
    shift = np.clip((_tangential_variance(cos, sin, blur_var, sin2phi_sq, var_n) + path_t) * kappa / 2, -0.5, 0.5)
    # Across a thin ellipse the opposite edge is near: the width along the normal is
    # the other root of F(p + t n) = 0, t = 2 |grad F| / (n^T grad^2 F n) (grad^2 F = 2 Q).
    curv_n = 2 * (a * fx * fx + 2 * b * fx * fy + c * fy * fy) / (g * g)
    with np.errstate(divide="ignore", invalid="ignore"):
        half_width = np.where(curv_n > 0, g / curv_n, np.inf)
    shift = shift - _band_repulsion(half_width, var_n)
    if facing is not None:
        across = np.nonzero(np.isfinite(facing))[0]
        measured = np.abs(facing[across]) / 2
        band_var = var_n[across] + PEAK_VARIANCE
        if facing_blur_var is not None:
            band_var = band_var + (facing_blur_var - blur_var)
        push = np.minimum(measured - band_half_widths(measured, band_var), _MAX_PUSH_SIGMAS * np.sqrt(band_var))
        shift[across] += np.sign(facing[across]) * push
    return pts + (shift / g)[:, None] * grad.T


def band_push(half_width: np.ndarray, var: np.ndarray, iterations: int = 12) -> np.ndarray:
    """Outward shift (px) of each edge of a band ``2 half_width`` px wide, seen with variance ``var`` (px^2).

    The maximum of ``G(y - h) - G(y + h)`` (``G``: Gaussian of variance
    ``var``) lies at ``y = h + delta``, ``delta = (2 h + delta) exp(-2 h (h
    + delta) / var)``, solved by fixed-point iteration from 0; not capped.
    """
    delta = np.zeros(np.shape(half_width))
    for _ in range(iterations):
        delta = (2 * half_width + delta) * np.exp(-2 * half_width * (half_width + delta) / var)
    return delta


def band_half_widths(measured: np.ndarray, var: np.ndarray) -> np.ndarray:
    """True half-widths (px) of bands whose two edges' gradient maxima are ``2 measured`` px apart.

    The maximum of ``G(y - h) - G(y + h)`` (``G``: Gaussian of variance
    ``var``) at ``y = m`` means ``(m - h) / (m + h) = exp(-2 m h / var)``,
    that is ``h = m tanh(m h / var)``: solved for ``h`` by Newton's method
    from ``h = m`` (the right side is concave in ``h``, so the steps fall
    monotonically onto the root).  Where ``m`` is at most one sigma the only
    root is 0 (the two maxima stand a sigma out however narrow the band).
    """
    m = np.asarray(measured, dtype=np.float64)
    h = m.copy()
    k = m / var
    for _ in range(_NEWTON_STEPS):
        t = np.tanh(k * h)
        slope = 1.0 - m * k * (1.0 - t * t)
        h = np.maximum(h - (h - m * t) / np.where(slope > 0, slope, np.inf), 0.0)
    return h


#: The push (standard deviations) of a band :data:`_MIN_HALF_WIDTH_SIGMAS` wide either side
#: (pushes scale with the sigma): the largest taken.
_MAX_PUSH_SIGMAS = float(band_push(np.array(_MIN_HALF_WIDTH_SIGMAS), np.array(1.0)))


def _band_repulsion(half_width: np.ndarray, var_n: np.ndarray, iterations: int = 6) -> np.ndarray:
    """Outward shift (px) of the gradient maximum of each edge of a band ``2 half_width`` px wide.

    Smoothing a band between two opposite step edges at ``+-h`` with a
    Gaussian of variance ``var_n`` (across the edges) gives the gradient
    magnitude ``G(y - h) - G(y + h)``, whose maximum lies at ``y = h +
    delta`` with ``delta = (2 h + delta) exp(-2 h (h + delta) / var_n)``
    (solved by fixed-point iteration from 0): the two edges push each other
    apart.  Negligible (< 0.01 px) where ``h > 1.9 sqrt(var_n)``, and taken
    as 0 where ``h > 2.5 sqrt(var_n)`` (< 1e-4 px); capped at 0.5 px (where
    the two maxima merge the model fails).
    """
    out = np.zeros(len(half_width))
    near = np.nonzero(half_width * half_width < 6.25 * var_n)[0]
    if len(near) == 0:  # no thin ellipse: nothing to iterate
        return out
    h, var = half_width[near], var_n[near]
    delta = np.zeros(len(near))
    for _ in range(iterations):
        delta = np.minimum((2 * h + delta) * np.exp(-2 * h * (h + delta) / var), 0.5)
    out[near] = delta
    return out


def _tangential_variance(
    cos: np.ndarray, sin: np.ndarray, blur_var: float, sin2phi_sq: np.ndarray | None = None,
    s_n: np.ndarray | None = None,
) -> np.ndarray:
    """Variance (px^2) along the edge of all the smoothing an edgel of unit normal ``(cos, sin)`` has seen.

    ``cos, sin``: absolute normal components.  The sum of

    - ``blur_var``: isotropic Gaussian variances (the detector's blur, the
      pixel area's 1/12, the optics' blur);
    - the 3x3 Sobel pair: ``dx`` smooths by ``[1, 2, 1] / 4`` across x
      (variance 1/2) and differentiates by the central difference (a box of
      variance 1/3) along x, ``dy`` likewise; the magnitude weights them by
      ``cos^2`` and ``sin^2``, giving ``1/2 - sin^2(2 phi) / 12`` along the
      edge;
    - the bilinear interpolation of the two side samples of the sub-pixel
      step (at the pixel centre plus or minus the normal): weights of
      variance ``f (1 - f)`` per axis for the fractional offsets ``f = cos,
      sin``, ``sin^2 cos (1 - cos) + cos^2 sin (1 - sin)`` along the edge.
      Only the side samples see it; the parabola's vertex moves by
      ``1 / (2 s_n^2 (exp(1 / (2 s_n^2)) - 1))`` of their shift for a
      Gaussian profile of variance ``s_n^2`` across the edge (``blur_var``
      plus the Sobel pair's ``1/3 + sin^2(2 phi) / 12``).

    ``sin2phi_sq`` (``(2 sin cos)^2``) and ``s_n`` (that variance across the
    edge): the same numbers, when the caller has them already.
    """
    if sin2phi_sq is None:
        sin2phi_sq = (2 * sin * cos) ** 2
    sobel_t = 0.5 - sin2phi_sq / 12
    if s_n is None:
        s_n = blur_var + 1.0 / 3.0 + sin2phi_sq / 12
    bilinear_t = sin * sin * cos * (1 - cos) + cos * cos * sin * (1 - sin)
    return blur_var + sobel_t + bilinear_t / (2 * s_n * np.expm1(0.5 / s_n))


def near_facing_edges(
    mats: np.ndarray, pts: np.ndarray, gradients: np.ndarray, counts: np.ndarray, blur_var: float,
    reach_sigmas: float = FACING_REACH_SIGMAS, max_share: float = FACING_MAX_SHARE,
) -> np.ndarray:
    """Bool per point: it lies on an edge facing another conic's edge across a narrow band.

    ``mats``: ``(m, 3, 3)`` the fitted conics of the sets; ``pts``: their
    points, ``counts[i]`` for set ``i``, sets one after another;
    ``gradients``: the points' unit image gradients (dark to bright);
    ``blur_var``: the isotropic smoothing variance the edges have seen
    (px^2).  A point of conic ``i`` is marked when, along conic ``i``'s
    normal, the nearest crossing of another conic ``j`` is between
    :data:`_FACING_MIN_PX` and ``reach_sigmas`` standard deviations of the
    smoothing across the edge (``blur_var`` plus the Sobel pair's 1/3) away
    and the band between them has the other polarity (the image gradients at
    the two edges point away from each other or toward each other: a bright
    gap between two dark regions, or a dark stroke).  Conics with more than
    ``max_share`` of their points marked have none marked.
    """
    out = np.zeros(len(pts), dtype=bool)
    if len(counts) < 2:
        return out
    reach = reach_sigmas * np.sqrt(blur_var + 1.0 / 3.0)
    out[np.isfinite(facing_bands(mats, pts, gradients, counts, reach))] = True
    offsets = np.concatenate([[0], np.cumsum(counts)])
    share = np.add.reduceat(out.astype(np.float64), offsets[:-1]) / counts
    out &= np.repeat(share <= max_share, counts)
    return out


def facing_bands(mats: np.ndarray, pts: np.ndarray, gradients: np.ndarray, counts: np.ndarray,
                 reach: float) -> np.ndarray:
    """Signed distance (px, along each point's conic normal) to the edge of another conic facing it; NaN: none.

    Arguments as for :func:`near_facing_edges`; ``reach``: the largest
    distance (px).  The nearest crossing of another conic along the normal
    counts when it is at least :data:`_FACING_MIN_PX` away and the band
    between the two edges has the other polarity than the two sides.
    """
    n_sets = len(counts)
    out = np.full(len(pts), np.nan)
    if n_sets < 2:
        return out
    offsets = np.concatenate([[0], np.cumsum(counts)])
    owner = np.repeat(np.arange(n_sets), counts)
    lo = np.minimum.reduceat(pts, offsets[:-1], axis=0)
    hi = np.maximum.reduceat(pts, offsets[:-1], axis=0)
    coef = mats.reshape(n_sets, 9)[:, [0, 1, 4, 2, 5, 8]]  # q11, q12, q22, l1, l2, f of x^T C x
    normals = _gradients(coef[owner], pts)
    # +1 when the image gradient points along the conic's gradient on most of the conic's points.
    polarity = np.where(np.add.reduceat(np.einsum("ij,ij->i", normals, gradients), offsets[:-1]) >= 0, 1.0, -1.0)
    close = np.all((lo[:, None, :] - reach <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :] + reach), axis=2)
    np.fill_diagonal(close, False)
    first, second = np.nonzero(close)
    if len(first) == 0:
        return out
    kernel = _switch.active
    if kernel is not None:
        return kernel.facing(pts, normals, gradients, offsets.astype(np.int64), coef, polarity, lo, hi,
                             np.column_stack([first, second]).astype(np.int64), float(reach), _FACING_MIN_PX)
    # Every (point of conic i, partner j) whose point lies within reach of j's box: one row each.
    rows = counts[first]
    before = np.cumsum(rows) - rows
    point = np.arange(int(rows.sum())) + np.repeat(offsets[first] - before, rows)
    partner = np.repeat(second, rows)
    near = np.all((pts[point] >= lo[partner] - reach) & (pts[point] <= hi[partner] + reach), axis=1)
    point, partner = point[near], partner[near]
    p, n, c = pts[point], normals[point], coef[partner]
    t = _nearest_crossings(c, p, n)
    direction = np.sign(t)[:, None] * n
    with np.errstate(invalid="ignore"):
        ok = (np.abs(t) >= _FACING_MIN_PX) & (np.abs(t) <= reach)
    point, partner, t, direction = point[ok], partner[ok], t[ok], direction[ok]
    if len(point) == 0:
        return out
    # The nearest crossing of each point decides: a band of the other polarity faces it there.
    order = np.lexsort((np.abs(t), point))
    point, partner, t, direction = point[order], partner[order], t[order], direction[order]
    lead = np.concatenate([[True], point[1:] != point[:-1]])
    point, partner, t, direction = point[lead], partner[lead], t[lead], direction[lead]
    hit = pts[point] + t[:, None] * normals[point]
    own = np.einsum("ij,ij->i", gradients[point], direction)
    other = polarity[partner] * np.einsum("ij,ij->i", _gradients(coef[partner], hit), direction)
    band = own * other < 0
    out[point[band]] = t[band]
    return out


def _gradients(coef: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Unit gradients of ``x^T C x`` at ``pts`` ``(n, 2)``, ``coef`` ``(n, 6)`` per point (zero where it vanishes)."""
    gx = coef[:, 0] * pts[:, 0] + coef[:, 1] * pts[:, 1] + coef[:, 3]
    gy = coef[:, 1] * pts[:, 0] + coef[:, 2] * pts[:, 1] + coef[:, 4]
    grad = np.column_stack([gx, gy])
    norm = np.hypot(gx, gy)[:, None]
    return np.divide(grad, norm, out=np.zeros_like(grad), where=norm > 0)


def _nearest_crossings(coef: np.ndarray, pts: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Signed ``t`` of the crossing of each row's conic nearest to ``pts + t dirs`` (NaN: none)."""
    q11, q12, q22, l1, l2, f = coef.T
    x, y, u, v = pts[:, 0], pts[:, 1], dirs[:, 0], dirs[:, 1]
    a = q11 * u * u + 2 * q12 * u * v + q22 * v * v
    b = 2 * (u * (q11 * x + q12 * y + l1) + v * (q12 * x + q22 * y + l2))
    c = q11 * x * x + 2 * q12 * x * y + q22 * y * y + 2 * (l1 * x + l2 * y) + f
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(disc)
        t1 = (-b - root) / (2 * a)
        t2 = (-b + root) / (2 * a)
        t = np.where(np.abs(t1) <= np.abs(t2), t1, t2)
    return np.where((disc >= 0) & (np.abs(a) > 0), t, np.nan)
