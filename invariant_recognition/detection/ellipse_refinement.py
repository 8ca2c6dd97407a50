"""Photometric refinement of fitted ellipses: the ellipse, its contrast and the blur, fitted to the pixels.

An edge-point fit of a blurred ellipse is biased: the blur moves the edge
points of a curved edge towards its centre of curvature, by about
``k s^2 / 2`` (``k`` the curvature, ``s`` the blur sigma), which shortens the
axes of thin ellipses most at their ends.  Fitting the image itself removes
that bias at its source.  The model of the image near one ellipse ``E`` is
an ideal filled ellipse convolved with a Gaussian of sigma ``s`` (px)::

    I(q) = g_out + (g_in - g_out) * B(q),   B(q) = (G_s * 1_E)(q)

with ``g_in``, ``g_out`` the grey levels inside and outside.  Edges near
one another add: the image near a group of ellipses whose blurred edges
reach each other (a ring's two edges, two ellipses of one label) is
``g_0 + sum_e c_e B_e(q)``, each ellipse with its own contrast ``c_e``
(nested or side by side alike, since convolution is linear).  ``B`` is
computed without approximation in the ellipse: the Gaussian is separated
along two perpendicular directions at each pixel, the normal ``n`` of the
ellipse there and its tangent ``t``; along ``n`` the integral of the
Gaussian over the chord the ellipse cuts from the line is
``Phi(l+ / s) - Phi(l- / s)`` (the chord's ends ``l-``, ``l+`` solve a
quadratic), and along ``t`` it is a Gauss-Hermite sum of
:data:`QUADRATURE_NODES` such chords.  The parameters (``g_0``, ``s``, and
per ellipse ``cx, cy, a, b, theta, c_e``) are found by Levenberg-Marquardt
on the pixel residuals of a band around the group's ellipses
(:attr:`RefineParams.band_px`), with analytic derivatives (the chord ends'
by implicit differentiation of the quadratic).  Each ellipse is fitted in
its own group (:func:`refine_ellipses`), so its result depends on the
frame's ellipses, not on which others are refined with it.

Pixels within the band's reach of an edge outside the group are left out
(the group is at most :data:`MAX_GROUP` ellipses; the same edge fitted
twice, within :data:`SAME_EDGE_PX`, is one), and the residuals are weighted
by Huber's weight until the fit has settled, then by Tukey's biweight (an
unmodelled edge crossing the band, texture, gets none).  An ellipse that has
too few band pixels, too little contrast, a residual that is no pixel noise
(:attr:`RefineParams.max_residual_share`), a blur outside
:data:`BLUR_RANGE_PX`, that does not converge, or that moves further than
:attr:`RefineParams.max_shift_px` from its start is not refined (None): the
caller keeps the edge fit.

Coordinates: ellipses in the pixel frame the caller gives (pixel centres at
integer coordinates, as in OpenCV).  With ``intrinsics`` that have
distortion the ellipses are in undistorted pixels, and each band pixel is
undistorted before it is compared (the blur is then the one seen in
undistorted pixels, locally the same).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._checks import positive
from ..camera import Intrinsics
from ..conic import Ellipse
from ..errors import InputError

__all__ = ["QUADRATURE_NODES", "BLUR_RANGE_PX", "SAME_EDGE_PX", "MAX_GROUP", "RefineParams", "RefinedEllipse",
           "refine_ellipses", "checked_image", "blurred_ellipse"]

#: Gauss-Hermite nodes along each pixel's tangent (exact for polynomials of degree 2 n - 1).
QUADRATURE_NODES = 5
#: Two ellipses whose centres and semi-axes differ by less than this in sum (px) are one edge fitted twice:
#: neither keeps the other's pixels out of its band.
SAME_EDGE_PX = 1.5
#: Ellipses fitted together at most (the refined one and the nearest edges that reach its band).
MAX_GROUP = 4
#: Blur sigmas (px) a refined ellipse may have; outside it the fit explains something else.
BLUR_RANGE_PX = (0.15, 4.0)

_NODES, _WEIGHTS = np.polynomial.hermite_e.hermegauss(QUADRATURE_NODES)
_WEIGHTS = _WEIGHTS / _WEIGHTS.sum()
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_REWEIGHTS = 2  # times Tukey's weights are set again at a converged fit
_SETTLED_PX = 0.05  # a step moving the boundary less than this (px) ends the soft (Huber) weighting
_MIN_SCALE = 1.0  # grey levels: the residual scale of the robust weights at least (quantisation, pixel area)


@dataclass(frozen=True)
class RefineParams:
    """Settings of :func:`refine_ellipses`.

    ``band_px``: half-width of the band of pixels fitted about each
    ellipse, px (the blur's reach plus the edge fit's error).
    ``initial_blur_px``: the blur sigma the fit starts from, px.
    ``max_pixels``: band pixels used at most per ellipse of a group (an
    even subsample beyond it: an edge's position needs a few hundred, not
    all).
    ``min_pixels``: band pixels below which an ellipse is not refined.
    ``iterations``: Levenberg-Marquardt iterations at most.
    ``tolerance_px``: a step that moves the ellipse's boundary less than
    this (px) ends the fit.  ``min_contrast``: a contrast ``|c_e|`` below
    this (grey levels) is no edge to fit.  ``max_shift_px``: the refined
    boundary may lie at most this far (px) from the given one.
    ``max_residual_share``: the fit's residual (RMS of the weighted
    pixels, grey levels) may be at most this share of its contrast; beyond
    it the image near the ellipse is not the model (a transparent face over
    texture, shading).  ``outlier_scales``: residuals beyond this many
    robust sigmas get no weight (Tukey's biweight; an edge or texture the
    model does not hold).
    ``min_axis_px``: ellipses with a semi-minor axis below this (px) are not
    refined (their inside holds no level).
    """

    band_px: float = 3.5
    initial_blur_px: float = 1.0
    max_pixels: int = 400
    min_pixels: int = 60
    iterations: int = 24
    tolerance_px: float = 1e-4
    min_contrast: float = 8.0
    max_shift_px: float = 1.0
    outlier_scales: float = 4.685
    max_residual_share: float = 0.04
    min_axis_px: float = 1.5

    def __post_init__(self) -> None:
        for name in ("band_px", "initial_blur_px", "tolerance_px", "min_contrast", "max_shift_px", "outlier_scales",
                     "max_residual_share", "min_axis_px"):
            positive(getattr(self, name), f"RefineParams.{name}")
        for name in ("max_pixels", "min_pixels", "iterations"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise InputError(f"RefineParams.{name} must be an integer >= 1, got {value!r}")
        if self.min_pixels > self.max_pixels:
            raise InputError(f"RefineParams.min_pixels ({self.min_pixels}) exceeds max_pixels ({self.max_pixels})")


class RefinedEllipse(NamedTuple):
    """One ellipse fitted to the image: geometry (px), its step and the blur, the residual and the work."""

    ellipse: Ellipse
    contrast: float  # grey level just inside the ellipse minus just outside it
    blur_px: float  # Gaussian sigma of the edge, px
    rms: float  # RMS pixel residual of its group's fit, grey levels
    pixels: int  # pixels of its group's fit
    iterations: int


def blurred_ellipse(points: np.ndarray, ellipse: Ellipse, blur_px: float) -> np.ndarray:
    """``B`` of the module docstring: the filled ``ellipse`` convolved with a Gaussian, at ``points``.

    ``points``: (n, 2) px; ``blur_px``: Gaussian sigma, px (> 0).  Values in
    [0, 1]: the share of the blurred ellipse's light at each point.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    positive(blur_px, "blur_px")
    geometry = np.tile([ellipse.cx, ellipse.cy, ellipse.a, ellipse.b, ellipse.theta], (len(pts), 1))
    return _share(pts, geometry, np.full(len(pts), float(blur_px)), jacobian=False)[0]


def refine_ellipses(
    image: np.ndarray,
    ellipses: Sequence[Ellipse | None],
    params: RefineParams = RefineParams(),
    intrinsics: Intrinsics | None = None,
    neighbours: Sequence[Ellipse] = (),
) -> list[RefinedEllipse | None]:
    """Each of ``ellipses`` fitted to ``image`` (module docstring); None where it is not refined.

    ``image``: (h, w) grey image (uint8, uint16 or float), as the camera saw
    it.  ``ellipses``: px, in undistorted pixels when ``intrinsics`` has
    distortion (None entries give None).  ``neighbours``: the frame's other
    edges (ellipses, px).  Each ellipse is fitted together with the given
    ellipses and neighbours whose edges come within two band widths of its
    own (:func:`_group`), so its result depends on the frame's ellipses,
    not on which others are refined with it; when that fit fails (a
    neighbour that is no edge along its whole length), it is fitted alone,
    the neighbours' pixels left out.  Raises :class:`InputError`
    for an image that is not a finite grey image, or of another size than
    ``intrinsics``.
    """
    grey, groups = _groups(image, ellipses, params, intrinsics, neighbours)
    out: list[RefinedEllipse | None] = []
    for e, group in zip(ellipses, groups):
        if e is None or group is None:
            out.append(None)
            continue
        members, apart = group
        band = _band(grey, members, apart, params, intrinsics)
        found = None if band is None else _fit(*band, members, params)
        if found is None and len(members) > 1:  # a neighbour the fit cannot follow: fitted without it instead
            band = _band(grey, [e], apart + members[1:], params, intrinsics)
            found = None if band is None else _fit(*band, [e], params)
        out.append(found)
    return out


def checked_image(image: np.ndarray, intrinsics: Intrinsics | None = None) -> np.ndarray:
    """``image`` as the (h, w) grey array :func:`refine_ellipses` reads (a (h, w, 1) image loses its last axis).

    Raises :class:`InputError` for an image that is not 2-D, is empty or has
    NaN or infinite pixels, or an ``intrinsics`` of another image size.
    """
    pixels = np.asarray(image)
    if pixels.ndim == 3 and pixels.shape[2] == 1:
        pixels = pixels[:, :, 0]
    if pixels.ndim != 2 or pixels.size == 0:
        raise InputError(f"ellipse refinement needs a grey image of shape (h, w), got shape {pixels.shape}")
    if not np.issubdtype(pixels.dtype, np.number) or np.issubdtype(pixels.dtype, np.complexfloating):
        raise InputError(f"ellipse refinement needs a real-valued grey image, got dtype {pixels.dtype}")
    if np.issubdtype(pixels.dtype, np.floating) and not np.isfinite(pixels).all():
        raise InputError("ellipse refinement needs a finite image; it has NaN or infinite pixels")
    if intrinsics is not None and (intrinsics.width, intrinsics.height) != (pixels.shape[1], pixels.shape[0]):
        raise InputError(f"the camera is for {intrinsics.width}x{intrinsics.height} images, "
                         f"the image is {pixels.shape[1]}x{pixels.shape[0]}")
    return pixels


def _groups(image: np.ndarray, ellipses: Sequence[Ellipse | None], params: RefineParams,
            intrinsics: Intrinsics | None, neighbours: Sequence[Ellipse | None],
            ) -> tuple[np.ndarray, list[tuple[list[Ellipse], list[Ellipse]] | None]]:
    """The checked grey image (:func:`checked_image`) and, per ellipse of ``ellipses``, the ellipses fitted with it
    and those kept out of its band (:func:`_group`, among ``ellipses`` and ``neighbours``), or None where it is not
    refined (None, or not :func:`_refinable`)."""
    grey = checked_image(image, intrinsics)
    edges = [e for e in ellipses if e is not None] + [e for e in neighbours if e is not None]
    return grey, [None if e is None or not _refinable(e, params) else _group(e, edges, params) for e in ellipses]


def _refinable(e: Ellipse, params: RefineParams) -> bool:
    values = (e.cx, e.cy, e.a, e.b, e.theta)
    return all(math.isfinite(v) for v in values) and e.b >= params.min_axis_px and e.a >= e.b


def _group(e: Ellipse, edges: Sequence[Ellipse], params: RefineParams) -> tuple[list[Ellipse], list[Ellipse]]:
    """``(members, apart)``: ``e`` first, then the edges whose boundary comes within two band widths of its
    own (fitted with it, at most :data:`MAX_GROUP` in all, the nearest first); ``apart``: the other edges
    near enough to reach its pixels, which keep them out of the fit.  The same edge fitted twice is neither."""
    reach = 2.0 * params.band_px
    mine = _boundary_points(e, 48)
    near: list[tuple[float, Ellipse]] = []
    apart: list[Ellipse] = []
    for other in edges:
        if other is e or _same_edge(other, e) or not _near(other, e, reach):
            continue
        gap = min(float(np.abs(_distance(mine, other)).min()),
                  float(np.abs(_distance(_boundary_points(other, 48), e)).min()))
        if gap <= reach:
            near.append((gap, other))
        else:
            apart.append(other)
    near.sort(key=lambda g: g[0])
    members = [e]
    for _, other in near:
        if len(members) < MAX_GROUP and not any(_same_edge(other, m) for m in members):
            members.append(other)
        elif not any(_same_edge(other, m) for m in members):
            apart.append(other)
    return members, apart


def _band(grey: np.ndarray, members: list[Ellipse], apart: list[Ellipse], params: RefineParams,
          intrinsics: Intrinsics | None) -> tuple[np.ndarray, np.ndarray] | None:
    """The pixels of a group's fit: (n, 2) positions (undistorted when the camera has distortion) and grey
    levels; those within the band of a member and not within it of an edge ``apart``."""
    h, w = grey.shape
    reach = params.band_px
    boundary = np.concatenate([_boundary_points(m, 64) for m in members])
    if intrinsics is not None and intrinsics.has_distortion:
        boundary = intrinsics.distort_points(boundary)
    lo = np.floor(boundary.min(axis=0) - reach - 1).astype(int)
    hi = np.ceil(boundary.max(axis=0) + reach + 1).astype(int)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], w - 1), min(hi[1], h - 1)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1]
    image_xy = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
    xy = intrinsics.undistort_points(image_xy) if intrinsics is not None and intrinsics.has_distortion else image_xy
    keep = np.zeros(len(xy), dtype=bool)
    for m in members:
        keep |= np.abs(_distance(xy, m)) <= reach
    for other in apart:
        keep &= np.abs(_distance(xy, other)) > reach
    index = np.flatnonzero(keep)
    if len(index) < params.min_pixels:
        return None
    limit = params.max_pixels * len(members)
    if len(index) > limit:
        index = index[np.linspace(0, len(index) - 1, limit).round().astype(int)]
    flat = ys.ravel()[index] * w + xs.ravel()[index]
    return xy[index], grey.ravel()[flat].astype(float)


def _same_edge(a: Ellipse, b: Ellipse) -> bool:
    return abs(a.cx - b.cx) + abs(a.cy - b.cy) + abs(a.a - b.a) + abs(a.b - b.b) < SAME_EDGE_PX


def _near(other: Ellipse, e: Ellipse, reach: float) -> bool:
    gap = math.hypot(other.cx - e.cx, other.cy - e.cy)
    return gap <= other.a + e.a + 2 * reach


def _boundary_points(e: Ellipse, count: int) -> np.ndarray:
    t = np.linspace(0.0, 2 * math.pi, count, endpoint=False)
    c, s = math.cos(e.theta), math.sin(e.theta)
    u, v = e.a * np.cos(t), e.b * np.sin(t)
    return np.column_stack([e.cx + c * u - s * v, e.cy + s * u + c * v])


def _distance(xy: np.ndarray, e: Ellipse) -> np.ndarray:
    """Approximate signed distance (px, positive outside) of points from ``e``: the algebraic value over its
    gradient, in the ellipse's axes (exact on the ellipse, good within a few px of it)."""
    c, s = math.cos(e.theta), math.sin(e.theta)
    dx, dy = xy[:, 0] - e.cx, xy[:, 1] - e.cy
    u, v = c * dx + s * dy, -s * dx + c * dy
    f = u * u / e.a**2 + v * v / e.b**2 - 1.0
    g = 2.0 * np.hypot(u / e.a**2, v / e.b**2)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = f / g
    d[~np.isfinite(d)] = -e.b
    return d


def _share(xy: np.ndarray, g: np.ndarray, s: np.ndarray, jacobian: bool = True
           ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """``B`` at ``xy`` (n, 2) for per-point ellipses ``g`` (n, 5: cx, cy, a, b, theta) and blurs ``s`` (n,),
    and with ``jacobian`` its derivatives by the five (n, 5) and by ``s`` (n,)."""
    cx, cy, a, b, th = g.T
    c, sn = np.cos(th), np.sin(th)
    dx, dy = xy[:, 0] - cx, xy[:, 1] - cy
    u, v = c * dx + sn * dy, -sn * dx + c * dy
    ia, ib = 1.0 / (a * a), 1.0 / (b * b)
    # The pixel's normal direction (ellipse axes), its tangent perpendicular; the centre's is arbitrary.
    nu, nv = u * ia, v * ib
    norm = np.hypot(nu, nv)
    flat = norm < 1e-12
    norm[flat] = 1.0
    nu, nv = np.where(flat, 1.0, nu / norm), np.where(flat, 0.0, nv / norm)
    tu, tv = -nv, nu
    # Chord points m = (u, v) + s tau t, line m + l n; f(l) = A l^2 + 2 B l + C.
    offsets = s[:, None] * _NODES[None]
    mu = u[:, None] + offsets * tu[:, None]
    mv = v[:, None] + offsets * tv[:, None]
    A = (nu * nu * ia + nv * nv * ib)[:, None]
    B = mu * (nu * ia)[:, None] + mv * (nv * ib)[:, None]
    C = mu * mu * ia[:, None] + mv * mv * ib[:, None] - 1.0
    disc = B * B - A * C
    cut = disc > 0
    root = np.sqrt(np.where(cut, disc, 0.0))
    lp, lm = (-B + root) / A, (-B - root) / A
    s2 = s[:, None]
    zp, zm = lp / s2, lm / s2
    share = np.where(cut, _normal_cdf(zp) - _normal_cdf(zm), 0.0) @ _WEIGHTS
    if not jacobian:
        return share, None, None
    # d(chord)/dp = phi(zp)/s dlp/dp - phi(zm)/s dlm/dp; dl/dp = -(df/dp) / (df/dl) at fixed directions.
    php = np.where(cut, np.exp(-0.5 * zp * zp), 0.0) * _INV_SQRT_2PI / s2
    phm = np.where(cut, np.exp(-0.5 * zm * zm), 0.0) * _INV_SQRT_2PI / s2
    xpu, xpv = mu + lp * nu[:, None], mv + lp * nv[:, None]
    xmu, xmv = mu + lm * nu[:, None], mv + lm * nv[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        wp = np.where(cut, php / (2.0 * root), 0.0)  # df/dl at the ends is +/- 2 sqrt(disc)
        wm = np.where(cut, phm / (-2.0 * root), 0.0)

    def derivative(dfp: np.ndarray, dfm: np.ndarray) -> np.ndarray:
        return -((wp * dfp - wm * dfm) @ _WEIGHTS)

    # f(x) = x_u^2 / a^2 + x_v^2 / b^2 - 1, x = R^T (X - c): df/dc = -R grad f, grad f = (2 x_u / a^2, 2 x_v / b^2).
    gpu, gpv = 2 * xpu * ia[:, None], 2 * xpv * ib[:, None]
    gmu, gmv = 2 * xmu * ia[:, None], 2 * xmv * ib[:, None]
    cc, ss = c[:, None], sn[:, None]
    jac = np.empty((len(xy), 5))
    jac[:, 0] = derivative(-(cc * gpu - ss * gpv), -(cc * gmu - ss * gmv))
    jac[:, 1] = derivative(-(ss * gpu + cc * gpv), -(ss * gmu + cc * gmv))
    jac[:, 2] = derivative(-2 * xpu * xpu / (a**3)[:, None], -2 * xmu * xmu / (a**3)[:, None])
    jac[:, 3] = derivative(-2 * xpv * xpv / (b**3)[:, None], -2 * xmv * xmv / (b**3)[:, None])
    jac[:, 4] = derivative(gpu * xpv - gpv * xpu, gmu * xmv - gmv * xmu)
    # s moves the chord points along t (tau t) and scales the Gaussian (-phi(z) z / s).
    tau_u, tau_v = _NODES[None] * tu[:, None], _NODES[None] * tv[:, None]
    d_s = (derivative(gpu * tau_u + gpv * tau_v, gmu * tau_u + gmv * tau_v)
           + np.where(cut, -(php * zp - phm * zm), 0.0) @ _WEIGHTS)
    return share, jac, d_s


def _levels(p: np.ndarray, xy: np.ndarray, m: int, jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """A group's model grey levels at ``xy`` (n,) for parameters ``p`` = (g0, s, then per member cx, cy, a, b,
    theta, contrast) and with ``jacobian`` their (n, 2 + 6 m) derivatives."""
    n = len(xy)
    geometry = p[2:].reshape(m, 6)
    pts = np.tile(xy, (m, 1))
    g = np.repeat(geometry[:, :5], n, axis=0)
    share, d_geom, d_s = _share(pts, g, np.full(n * m, p[1]), jacobian)
    share = share.reshape(m, n)
    value = p[0] + geometry[:, 5] @ share
    if not jacobian:
        return value, None
    assert d_geom is not None and d_s is not None
    jac = np.empty((n, 2 + 6 * m))
    jac[:, 0] = 1.0
    jac[:, 1] = geometry[:, 5] @ d_s.reshape(m, n)
    d_geom = d_geom.reshape(m, n, 5)
    for k in range(m):
        jac[:, 2 + 6 * k:7 + 6 * k] = geometry[k, 5] * d_geom[k]
        jac[:, 7 + 6 * k] = share[k]
    return value, jac


def _fit(xy: np.ndarray, values: np.ndarray, members: list[Ellipse], params: RefineParams) -> RefinedEllipse | None:
    """Levenberg-Marquardt of one group (robustly weighted); the first member's result, or None (module docstring)."""
    m = len(members)
    p = np.empty(2 + 6 * m)
    outside = np.ones(len(xy), dtype=bool)
    for k, e in enumerate(members):
        d = _distance(xy, e)
        outside &= d > 0
        inner, outer = values[(d < -1.0) & (d > -params.band_px)], values[(d > 1.0) & (d < params.band_px)]
        jump = float(np.median(inner) - np.median(outer)) if len(inner) and len(outer) else 0.0
        p[2 + 6 * k:8 + 6 * k] = (e.cx, e.cy, e.a, e.b, e.theta, jump)
    p[0] = float(np.median(values[outside])) if outside.any() else float(np.median(values))
    p[1] = params.initial_blur_px
    start = p.copy()
    model, jac = _levels(p, xy, m)
    resid = model - values
    hard = False  # Huber weights until the fit has settled, then Tukey's, set again where it converges
    reweights = 0
    weights = _robust_weights(resid, params.outlier_scales, hard)
    cost = float(weights @ (resid * resid))
    damping = 1e-3
    converged = False
    done = 0
    for done in range(1, params.iterations + 1):
        assert jac is not None
        wj = jac * weights[:, None]
        jtj = wj.T @ jac
        jtr = wj.T @ resid
        lhs = jtj + damping * np.diag(np.maximum(np.diag(jtj), 1e-12))
        try:
            step = -np.linalg.solve(lhs, jtr)
        except np.linalg.LinAlgError:
            return None
        trial = p + step
        trial[1] = min(max(trial[1], 0.5 * BLUR_RANGE_PX[0]), 2.0 * BLUR_RANGE_PX[1])
        geometry = trial[2:].reshape(m, 6)
        geometry[:, 2:4] = np.maximum(geometry[:, 2:4], 1e-3)
        t_model, t_jac = _levels(trial, xy, m)
        t_resid = t_model - values
        t_cost = float(weights @ (t_resid * t_resid))
        move = _boundary_move(trial - p, p, m)
        if t_cost <= cost:
            p, model, jac, resid = trial, t_model, t_jac, t_resid
            damping *= 0.3
            if move < params.tolerance_px and hard:
                if reweights == _REWEIGHTS:
                    converged = True
                    break
                reweights += 1  # Tukey's weights are set again where the fit has converged on them
                weights = _robust_weights(resid, params.outlier_scales, hard)
                cost = float(weights @ (resid * resid))
            elif not hard:  # Huber's weights follow the fit until it has settled
                hard = move < _SETTLED_PX
                weights = _robust_weights(resid, params.outlier_scales, hard)
                cost = float(weights @ (resid * resid))
        else:
            damping *= 10.0
            if damping > 1e6 or move < params.tolerance_px:
                converged = move < params.tolerance_px or damping > 1e6
                break
    cx, cy, a, b, th, contrast = p[2:8]
    s = float(p[1])
    weighted_rms = math.sqrt(float(weights @ (resid * resid)) / max(float(weights.sum()), 1e-12))
    ok = (converged and abs(contrast) >= params.min_contrast
          and weighted_rms <= params.max_residual_share * abs(contrast) and BLUR_RANGE_PX[0] <= s <= BLUR_RANGE_PX[1]
          and bool(np.all(p[2:].reshape(m, 6)[:, 2:4] > 0))
          and _boundary_move(p - start, start, 1) <= params.max_shift_px
          and _boundary_move(p - start, start, m) <= 2.0 * params.max_shift_px)
    if not ok:
        return None
    return _refined(cx, cy, a, b, th, float(contrast), s, resid, len(values), done)


def _refined(cx: float, cy: float, a: float, b: float, th: float, contrast: float, blur_px: float,
             resid: np.ndarray, pixels: int, iterations: int) -> RefinedEllipse:
    """The :class:`RefinedEllipse` of a converged fit: ``a >= b``, ``th`` in [-pi/2, pi/2), the RMS of
    ``resid`` (the group's pixel residuals)."""
    if b > a:
        a, b, th = b, a, th + math.pi / 2
    th = (th + math.pi / 2) % math.pi - math.pi / 2
    rms = float(np.sqrt(np.mean(resid * resid)))
    return RefinedEllipse(Ellipse(float(cx), float(cy), float(a), float(b), float(th)), contrast, blur_px, rms,
                          pixels, iterations)


def _boundary_move(step: np.ndarray, p: np.ndarray, m: int) -> float:
    """Largest move (px) of the first ``m`` members' boundaries that a parameter step makes, bounded above."""
    d, q = step[2:2 + 6 * m].reshape(m, 6), p[2:2 + 6 * m].reshape(m, 6)
    return float(np.max(np.hypot(d[:, 0], d[:, 1]) + np.abs(d[:, 2]) + np.abs(d[:, 3])
                        + np.abs(d[:, 4]) * np.maximum(q[:, 2] - q[:, 3], 0.0)))


def _robust_weights(resid: np.ndarray, scales: float, hard: bool) -> np.ndarray:
    """Weights of the residuals at ``scales`` robust scales (the median absolute residual / 0.6745, at least
    _MIN_SCALE): Tukey's biweight when ``hard`` (an edge or texture the model does not hold gets no weight at
    all), else Huber's (a fit still far off keeps its steepest pixels)."""
    absr = np.abs(resid)
    limit = scales * max(float(np.median(absr)) / 0.6745, _MIN_SCALE)
    if not hard:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(absr <= limit, 1.0, limit / absr)
    share = np.minimum(absr / limit, 1.0)
    return (1.0 - share * share) ** 2


def _normal_cdf(z: np.ndarray) -> np.ndarray:
    """The standard normal distribution function (Abramowitz and Stegun 7.1.26 for erf, error < 1.5e-7)."""
    x = np.abs(z) * (1.0 / math.sqrt(2.0))
    k = 1.0 / (1.0 + 0.3275911 * x)
    poly = k * (0.254829592 + k * (-0.284496736 + k * (1.421413741 + k * (-1.453152027 + k * 1.061405429))))
    half_tail = 0.5 * poly * np.exp(-x * x)
    return np.where(z >= 0, 1.0 - half_tail, half_tail)
