"""Refinement of an ellipse from blurred-step fits across its visible edge only.

:mod:`.clutter_refinement` fits a whole band about an ellipse with levels
that vary slowly along it.  The liquid surface seen in a glass breaks that
model: its edge runs beside the rim's line and passes under it, and what is
seen past it (clutter through the glass) changes within a few pixels along
the edge.  Here each point of the ellipse is measured on its own, and only
where the image shows its edge and nothing else:

- the ellipse is sampled about every pixel of its perimeter; at each point
  the grey levels along its normal (bilinear, :attr:`ProfileParams.half_width_px`
  either side, :data:`PROFILE_STEP_PX` apart) are fitted by a blurred step
  ``g + c Phi(-(d - d0) / s)`` (``s`` the blur sigma, given), the levels
  ``g``, ``c`` by linear least squares for each offset ``d0`` of a grid,
  ``d0`` at the parabola through the best three;
- a profile sample within :attr:`ProfileParams.reach_blurs` blur sigmas of
  another edge of the frame (the rim's two edges beside the liquid, an
  occluding edge) is left out; a point keeps its profile only where at least
  :attr:`ProfileParams.min_side_px` remain on each side of it: where the edge
  passes under a band or runs beside another edge it is not measured;
- a point whose step has too little contrast (:attr:`ProfileParams.min_contrast`,
  of either sign: what is seen past the edge may be darker or brighter), a
  residual beyond
  :attr:`ProfileParams.max_residual_share` of its contrast or beyond
  :attr:`ProfileParams.noise_ratio` times the median residual of the
  ellipse's profiles (no single step on flat levels: another edge beside it,
  texture, a corner) is not an edge point;
- the edge points, moved out by ``k s^2 / 2`` (``k`` the curvature: the
  level crossing of a blurred curved step lies that far inside it), are
  fitted by the hyper-accurate conic fit, points beyond
  :attr:`ProfileParams.outlier_scales` robust sigmas of it dropped and fitted
  again; the whole is repeated about the new ellipse :attr:`ProfileParams.rounds`
  times.

An ellipse is not refined (None) when fewer than :attr:`ProfileParams.min_points`
edge points, or less than :attr:`ProfileParams.min_share` of its points,
are measured, when the fit is no real ellipse, or when it lies more than
:attr:`ProfileParams.max_shift_px` from the start.

Coordinates as in :mod:`.ellipse_refinement`: ellipses in the pixel frame
(pixel centres at integer coordinates), undistorted pixels when
``intrinsics`` has distortion (each profile sample is then distorted before
the image is read).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._checks import positive
from ..camera import Intrinsics
from ..conic import Ellipse, matrix_to_ellipse
from ..errors import GeometryError, InputError
from .ellipse_refinement import _distance, _normal_cdf, checked_image
from .fitting.methods import fit_matrix

__all__ = ["PROFILE_STEP_PX", "ProfileParams", "ProfileRefined", "refine_on_profiles"]

#: Spacing of the samples along each normal, px.
PROFILE_STEP_PX = 0.5
_GRID_STEP_PX = 0.05  # offsets d0 tried per profile
_MIN_PROFILES = 64  # points per ellipse at least (about one per px of perimeter beyond)


@dataclass(frozen=True)
class ProfileParams:
    """Settings of :func:`refine_on_profiles`.

    ``half_width_px``: the profile reaches this far either side of the
    ellipse, px (the blur's reach plus the start's error).  ``search_px``:
    the step is looked for within this of the ellipse, px.
    ``reach_blurs``: profile samples within this many blur sigmas of another
    edge are left out.  ``min_side_px``: a profile needs this much of it
    kept on each side of the ellipse, px.  ``min_contrast``: grey levels a
    step needs.  ``max_residual_share``: RMS residual of a profile's step
    fit at most this share of its contrast.  ``outlier_scales``: edge points
    beyond this many robust sigmas of the fitted ellipse are dropped.
    ``rounds``: profiles measured again about the new ellipse, times.
    ``min_points``, ``min_share``: edge points needed, in number and as a
    share of the points sampled (an ellipse fitted to less than about half
    of its perimeter extrapolates the rest: its conic is no better than the
    edge fit's).  ``max_shift_px``: the result may lie at
    most this far from the start (largest change of centre or semi-axis).
    """

    half_width_px: float = 4.0
    search_px: float = 2.0
    reach_blurs: float = 2.5
    min_side_px: float = 2.5
    min_contrast: float = 8.0
    max_residual_share: float = 0.15
    noise_ratio: float = 1.5
    outlier_scales: float = 3.0
    rounds: int = 3
    min_points: int = 24
    min_share: float = 0.5
    max_shift_px: float = 2.0

    def __post_init__(self) -> None:
        for name in ("half_width_px", "search_px", "reach_blurs", "min_side_px", "min_contrast",
                     "max_residual_share", "noise_ratio", "outlier_scales", "min_share", "max_shift_px"):
            positive(getattr(self, name), f"ProfileParams.{name}")
        for name in ("rounds", "min_points"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and value >= 1):
                raise InputError(f"ProfileParams.{name} must be an integer >= 1, got {value!r}")
        if self.min_side_px > self.half_width_px:
            raise InputError(f"ProfileParams.min_side_px ({self.min_side_px}) exceeds half_width_px "
                             f"({self.half_width_px})")
        if self.search_px >= self.half_width_px:
            raise InputError(f"ProfileParams.search_px ({self.search_px}) must be below half_width_px "
                             f"({self.half_width_px})")


class ProfileRefined(NamedTuple):
    """An ellipse refined on its edge's profiles: geometry (px), the edge points used and their spread."""

    ellipse: Ellipse
    points: int  # edge points of the last fit
    share: float  # of the points sampled on the ellipse
    rms_px: float  # RMS distance of those points from the ellipse


def refine_on_profiles(
    image: np.ndarray,
    ellipse: Ellipse,
    blur_px: float,
    params: ProfileParams = ProfileParams(),
    intrinsics: Intrinsics | None = None,
    others: Sequence[Ellipse] = (),
) -> ProfileRefined | None:
    """``ellipse`` refitted to the blurred steps across its visible edge in ``image`` (module docstring).

    ``image``: (h, w) grey image as the camera saw it.  ``ellipse``: px
    (undistorted pixels when ``intrinsics`` has distortion).  ``blur_px``:
    the edge's Gaussian blur sigma, px (> 0).  ``others``: the frame's other
    edges, px; profile samples near them are left out.  None where the
    ellipse is not refined.  :class:`InputError` for a bad image or blur.
    """
    grey = checked_image(image, intrinsics)
    positive(blur_px, "blur_px")
    start = ellipse
    if not _usable(start):
        return None
    offsets = np.arange(-params.half_width_px, params.half_width_px + 1e-9, PROFILE_STEP_PX)
    current = start
    result: ProfileRefined | None = None
    for _ in range(params.rounds):
        points, share = _edge_points(grey, current, float(blur_px), offsets, params, intrinsics, others)
        if len(points) < params.min_points or share < params.min_share:
            return None
        fitted = _robust_fit(points, params.outlier_scales)
        if fitted is None:
            return None
        current, used, rms = fitted
        result = ProfileRefined(current, used, share, rms)
    if result is None or _shift(result.ellipse, start) > params.max_shift_px:
        return None
    return result


def _usable(e: Ellipse) -> bool:
    return all(math.isfinite(v) for v in (e.cx, e.cy, e.a, e.b, e.theta)) and e.b > 1.0 and e.a >= e.b


def _shift(e: Ellipse, start: Ellipse) -> float:
    return max(abs(e.cx - start.cx), abs(e.cy - start.cy), abs(e.a - start.a), abs(e.b - start.b))


def _samples(e: Ellipse) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points of ``e`` about one per px of perimeter: positions (n, 2), outward unit normals, curvatures."""
    count = max(_MIN_PROFILES, int(2.0 * math.pi * math.sqrt(0.5 * (e.a * e.a + e.b * e.b))))
    t = np.linspace(0.0, 2.0 * math.pi, count, endpoint=False)
    c, s = math.cos(e.theta), math.sin(e.theta)
    u, v = e.a * np.cos(t), e.b * np.sin(t)
    points = np.column_stack([e.cx + c * u - s * v, e.cy + s * u + c * v])
    gu, gv = u / e.a**2, v / e.b**2
    normals = np.column_stack([c * gu - s * gv, s * gu + c * gv])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    curvature = e.a * e.b / (e.a**2 * np.sin(t) ** 2 + e.b**2 * np.cos(t) ** 2) ** 1.5
    return points, normals, curvature


def _bilinear(grey: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grey levels at (..., 2) positions (pixel centres at integers) and whether each lies inside the image."""
    h, w = grey.shape
    x, y = xy[..., 0], xy[..., 1]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    inside = (x0 >= 0) & (y0 >= 0) & (x0 < w - 1) & (y0 < h - 1)
    x0, y0 = np.clip(x0, 0, w - 2), np.clip(y0, 0, h - 2)
    fx, fy = x - x0, y - y0
    value = (grey[y0, x0] * (1 - fx) * (1 - fy) + grey[y0, x0 + 1] * fx * (1 - fy)
             + grey[y0 + 1, x0] * (1 - fx) * fy + grey[y0 + 1, x0 + 1] * fx * fy)
    return value, inside


def _edge_points(grey: np.ndarray, e: Ellipse, blur: float, offsets: np.ndarray, params: ProfileParams,
                 intrinsics: Intrinsics | None, others: Sequence[Ellipse]) -> tuple[np.ndarray, float]:
    """The edge points of ``e`` measured on its profiles (curvature-corrected, px) and their share of the
    points sampled."""
    points, normals, curvature = _samples(e)
    n, m = len(points), len(offsets)
    xy = points[:, None, :] + normals[:, None, :] * offsets[None, :, None]  # (n, m, 2), undistorted
    flat = xy.reshape(-1, 2)
    keep = np.ones(len(flat), dtype=bool)
    reach = params.reach_blurs * blur
    for other in others:
        keep &= np.abs(_distance(flat, other)) > reach
    image_xy = intrinsics.distort_points(flat) if intrinsics is not None and intrinsics.has_distortion else flat
    values, inside = _bilinear(grey, image_xy)
    weight = (keep & inside).reshape(n, m).astype(float)
    values = values.reshape(n, m)
    # Enough of each profile kept on each side of the ellipse.
    side = int(math.ceil(params.min_side_px / PROFILE_STEP_PX - 1e-9))
    inner = weight[:, offsets < 0].sum(axis=1) >= side
    outer = weight[:, offsets > 0].sum(axis=1) >= side
    centre = weight[:, np.abs(offsets) <= params.search_px].min(axis=1) > 0
    usable = inner & outer & centre
    d0, contrast, rms = _steps(values, weight, offsets, blur, params.search_px)
    usable &= np.isfinite(d0)
    if not usable.any():
        return np.zeros((0, 2)), 0.0
    usable &= (np.abs(contrast) >= params.min_contrast) & (rms <= params.max_residual_share * np.abs(contrast))
    if usable.any():
        usable &= rms <= params.noise_ratio * float(np.median(rms[usable]))
    shift = d0 + 0.5 * curvature * blur * blur  # the blurred step's level crossing lies inside by k s^2 / 2
    edge = points + normals * shift[:, None]
    return edge[usable], float(usable.mean())


def _steps(values: np.ndarray, weight: np.ndarray, offsets: np.ndarray, blur: float,
           search: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per profile (rows of ``values``, samples weighted 0/1 by ``weight``): the offset of the best blurred
    step within ``search`` px (NaN: at the end of the search), its contrast (inside minus outside) and the
    fit's RMS residual."""
    grid = np.arange(-search, search + 1e-9, _GRID_STEP_PX)
    s0 = weight.sum(axis=1)
    wv = weight * values
    sy, syy = wv.sum(axis=1), (wv * values).sum(axis=1)
    costs = np.empty((len(grid), len(values)))
    for k, d0 in enumerate(grid):
        b = _normal_cdf(-(offsets - d0) / blur)
        s1, s2, sby = weight @ b, weight @ (b * b), wv @ b
        det = s0 * s2 - s1 * s1
        with np.errstate(divide="ignore", invalid="ignore"):
            c = (s0 * sby - s1 * sy) / det
            g = (sy - c * s1) / s0
            costs[k] = syy - g * sy - c * sby
    costs[~np.isfinite(costs)] = np.inf
    best = np.argmin(costs, axis=0)
    rows = np.arange(len(values))
    interior = (best > 0) & (best < len(grid) - 1)
    k = np.clip(best, 1, len(grid) - 2)
    lo, mid, hi = costs[k - 1, rows], costs[k, rows], costs[k + 1, rows]
    with np.errstate(divide="ignore", invalid="ignore"):
        curve = lo - 2.0 * mid + hi
        frac = np.where(curve > 0, 0.5 * (lo - hi) / curve, 0.0)
    d0 = grid[k] + np.clip(frac, -1.0, 1.0) * _GRID_STEP_PX
    d0[~interior] = np.nan
    b = _normal_cdf(-(offsets[None, :] - np.nan_to_num(d0)[:, None]) / blur)
    s1, s2, sby = (weight * b).sum(axis=1), (weight * b * b).sum(axis=1), (wv * b).sum(axis=1)
    det = s0 * s2 - s1 * s1
    with np.errstate(divide="ignore", invalid="ignore"):
        c = (s0 * sby - s1 * sy) / det
        g = (sy - c * s1) / s0
        resid = weight * (values - g[:, None] - c[:, None] * b)
        rms = np.sqrt((resid * resid).sum(axis=1) / s0)
    bad = ~(np.isfinite(c) & np.isfinite(rms))
    d0[bad] = np.nan
    return d0, np.nan_to_num(c), np.where(bad, np.inf, rms)


def _robust_fit(points: np.ndarray, scales: float) -> tuple[Ellipse, int, float] | None:
    """The ellipse of ``points`` (hyper-accurate fit), fitted again without the points beyond ``scales``
    robust sigmas of it; its points used and their RMS distance, or None when it is no real ellipse."""
    used = points
    ellipse: Ellipse | None = None
    for round_ in range(3):
        try:
            ellipse = matrix_to_ellipse(fit_matrix(used, "hyper"))
        except (GeometryError, InputError):
            return None
        if not _usable(ellipse):
            return None
        residual = np.abs(_distance(points, ellipse))
        limit = scales * max(float(np.median(residual)) / 0.6745, 0.01)
        inliers = points[residual <= limit]
        if round_ == 2 or len(inliers) == len(used) or len(inliers) < 6:
            break
        used = inliers
    assert ellipse is not None
    rms = float(np.sqrt(np.mean(_distance(used, ellipse) ** 2)))
    return ellipse, len(used), rms
