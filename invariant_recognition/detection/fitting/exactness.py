"""The exactness test of a fitted conic (Forsyth et al. §III-A), and the parameters of fitting.

Exactness (§III-A): a curve is an exact conic when its RMS residual is at
most ``FitParams.exact_rms`` px and the ratio of the two smallest
eigenvalues of the (Taubin-normalised) scatter matrix is at most
``FitParams.max_eigen_ratio`` -- a clear gap between the best conic and the
next-best one.  Ellipses need a semi-minor axis of at least
``FitParams.min_minor_axis`` (1.5 px); those thinner than
``FitParams.thin_minor_axis`` (3 px) must also have points all round them
(both ends of the major axis, most of the parametric angle): two parallel
edges -- a thick straight stroke -- fit a needle ellipse closely near its
minor vertices only.

The geometry the test needs (semi-minor axes, mean radii, how far the points
go round a thin ellipse) is computed here for stacks of conics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ...errors import InputError
from .methods import BATCH_METHODS
from .moments import set_points

if TYPE_CHECKING:
    from .results import ConicFit

__all__ = ["SECTORS", "FitParams", "ThinCoverage", "is_exact", "ellipse_minor_axes", "ellipse_mean_radii", "thin_coverage"]


@dataclass(frozen=True)
class FitParams:
    """Parameters of conic fitting and the exactness test.

    ``method``: ``"hyper"``, ``"taubin"`` or ``"direct"`` (the numpy methods
    of :data:`FIT_METHODS`).  ``ellipse_fallback``: refit with ``"direct"``
    when the result is not an ellipse.  ``exact_rms``: largest geometric RMS
    residual (px) of an exact conic.  ``max_eigen_ratio``: largest ratio of
    the smallest to the second smallest generalised eigenvalue of the
    scatter matrix for an exact conic (dimensionless, in [0, 1]).
    ``min_minor_axis``: an ellipse with a smaller semi-minor axis (px) is not
    an exact conic.  ``thin_minor_axis``: an ellipse with a smaller
    semi-minor axis (px) is exact only when its points go round it: they
    reach both ends of the major axis to at least ``thin_end_reach`` of the
    semi-major axis, and they fall in at least ``thin_sectors`` of the twelve
    30-degree sectors of the ellipse's parametric angle.  The outline of a
    thick straight stroke, or two parallel edges, fits a needle-thin ellipse
    closely, but only near its minor vertices.
    ``exact_rms_per_minor``: an ellipse may have an RMS residual up to this
    fraction of its semi-minor axis where that exceeds ``exact_rms``: the
    outline of a real round object departs from an ellipse by a fraction of
    its size (lens distortion left uncorrected, rims that are not quite
    planar or round), so a fixed px bound refuses large ellipses first.
    ``min_radius_per_rms``: an ellipse's mean radius ``sqrt(a b)`` must be at
    least this many times its RMS residual: a few px across, any small
    closed contour (a letter, a speck of texture) fits an ellipse to a few
    tenths of a px, and only a residual well below the ellipse's size tells
    them apart (the mean radius, not the minor axis: a thin ellipse's
    residual comes from its sharp ends and does not shrink with its width).
    """

    method: str = "hyper"
    ellipse_fallback: bool = True
    exact_rms: float = 0.35
    max_eigen_ratio: float = 0.05
    min_minor_axis: float = 1.5
    thin_minor_axis: float = 3.0
    thin_end_reach: float = 0.8
    thin_sectors: int = 9
    exact_rms_per_minor: float = 0.011
    min_radius_per_rms: float = 20.0

    def __post_init__(self) -> None:
        if self.method not in BATCH_METHODS:
            raise InputError(f"unknown fit method {self.method!r}; known: {sorted(BATCH_METHODS)}")
        if not (self.exact_rms > 0 and math.isfinite(self.exact_rms)):
            raise InputError(f"exact_rms must be a positive number of px, got {self.exact_rms}")
        if not (0 < self.max_eigen_ratio <= 1):
            raise InputError(f"max_eigen_ratio must be in (0, 1], got {self.max_eigen_ratio}")
        if not (0 <= self.min_minor_axis <= self.thin_minor_axis < math.inf):
            raise InputError(
                f"need 0 <= min_minor_axis <= thin_minor_axis (px), got {self.min_minor_axis}, {self.thin_minor_axis}"
            )
        if not (0 <= self.thin_end_reach <= 1):
            raise InputError(f"thin_end_reach must be in [0, 1], got {self.thin_end_reach}")
        if not (0 <= self.thin_sectors <= SECTORS):
            raise InputError(f"thin_sectors must be in [0, {SECTORS}], got {self.thin_sectors}")
        if not (0 <= self.exact_rms_per_minor < math.inf):
            raise InputError(f"exact_rms_per_minor must be a finite number >= 0, got {self.exact_rms_per_minor}")
        if not (0 <= self.min_radius_per_rms < math.inf):
            raise InputError(f"min_radius_per_rms must be a finite number >= 0, got {self.min_radius_per_rms}")

    def rms_limit(self, mats: np.ndarray, minor: np.ndarray | None = None,
                  radius: np.ndarray | None = None) -> np.ndarray:
        """Largest RMS residual (px) of an exact conic, for each of the (k, 3, 3) conics ``mats`` (px).

        ``minor``, ``radius``: their semi-minor axes and mean radii ``sqrt(a b)``
        (px, NaN for a conic that is not an ellipse) when the caller has them already.
        """
        mats = np.asarray(mats, dtype=float)
        minor = ellipse_minor_axes(mats) if minor is None else minor
        radius = ellipse_mean_radii(mats) if radius is None else radius
        with np.errstate(invalid="ignore"):
            limit = np.maximum(self.exact_rms, self.exact_rms_per_minor * minor)
            if self.min_radius_per_rms > 0:
                limit = np.minimum(limit, radius / self.min_radius_per_rms)
        return np.where(np.isnan(minor), self.exact_rms, limit)


def is_exact(fit: ConicFit, params: FitParams | None = None) -> bool:
    """The paper's exactness test: small residual and a clear eigenvalue gap.

    Also requires a semi-minor axis of at least ``params.min_minor_axis``
    px when the conic is an ellipse, and points going round it when it is
    thinner than ``params.thin_minor_axis`` (see :class:`FitParams`).
    """
    params = FitParams() if params is None else params
    mat = np.asarray(fit.matrix, dtype=float)[None]
    minor = ellipse_minor_axes(mat)[0]
    if not (fit.rms <= params.rms_limit(mat, minor[None])[0] and fit.eigen_ratio <= params.max_eigen_ratio):
        return False
    if np.isnan(minor):
        return True
    if minor < params.thin_minor_axis and not (
        fit.end_reach >= params.thin_end_reach and fit.sectors >= params.thin_sectors
    ):
        return False
    return bool(minor >= params.min_minor_axis)


def ellipse_minor_axes(mats: np.ndarray) -> np.ndarray:
    """Semi-minor axis (px) of each conic that is a real ellipse, NaN otherwise."""
    a, b, c = mats[:, 0, 0], mats[:, 0, 1], mats[:, 1, 1]
    d, e, f = mats[:, 0, 2], mats[:, 1, 2], mats[:, 2, 2]
    det = a * c - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = (b * e - c * d) / det
        cy = (b * d - a * e) / det
        k = f + d * cx + e * cy  # value at the centre
        lam_max = (a + c) / 2 + np.sqrt(((a - c) / 2) ** 2 + b * b)
        minor = np.sqrt(-k / lam_max)
        ok = (det > 0) & (k * (a + c) < 0) & np.isfinite(minor)
    return np.where(ok, minor, np.nan)


def ellipse_mean_radii(mats: np.ndarray) -> np.ndarray:
    """``sqrt(a b)`` (px) of each conic that is a real ellipse (semi-axes ``a``, ``b``), NaN otherwise.

    ``a^2 b^2 = k^2 / det Q`` with ``Q`` the quadratic part and ``k`` the
    conic's value at the centre.
    """
    a, b, c = mats[:, 0, 0], mats[:, 0, 1], mats[:, 1, 1]
    d, e, f = mats[:, 0, 2], mats[:, 1, 2], mats[:, 2, 2]
    det = a * c - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        k = f + d * (b * e - c * d) / det + e * (b * d - a * e) / det
        radius = np.sqrt(np.abs(k) / np.sqrt(det))
        ok = (det > 0) & (k * (a + c) < 0) & np.isfinite(radius)
    return np.where(ok, radius, np.nan)


#: Parametric-angle sectors of a thin ellipse (30 degrees each).
SECTORS = 12


class ThinCoverage(NamedTuple):
    """How far the points go round their ellipses: ``end_reach`` (k,) and ``sectors`` (k,), as in
    :class:`~.results.ConicFits`."""

    end_reach: np.ndarray
    sectors: np.ndarray


def thin_coverage(
    mats: np.ndarray, pts: np.ndarray, counts: np.ndarray, sel: np.ndarray, min_reach: float
) -> ThinCoverage:
    """``end_reach`` and ``sectors`` (see :class:`~.results.ConicFits`) of the ellipse sets ``sel``; NaN, -1 elsewhere.

    Sectors are counted only for the sets reaching ``min_reach`` (-1 for the others).
    """
    reach = np.full(len(mats), np.nan)
    sectors = np.full(len(mats), -1, dtype=np.int64)
    if len(sel) == 0:
        return ThinCoverage(reach, sectors)
    m = mats[sel]
    a, b, c = m[:, 0, 0], m[:, 0, 1], m[:, 1, 1]
    d, e, f = m[:, 0, 2], m[:, 1, 2], m[:, 2, 2]
    det = a * c - b * b
    cx, cy = (b * e - c * d) / det, (b * d - a * e) / det
    k = f + d * cx + e * cy
    root = np.sqrt(((a - c) / 2) ** 2 + b * b)
    major = np.sqrt(-k / ((a + c) / 2 - root))
    minor = np.sqrt(-k / ((a + c) / 2 + root))
    theta = 0.5 * np.arctan2(2 * b, a - c) + np.pi / 2  # major axis: the smaller eigenvalue's direction
    sub = np.asarray(counts)[sel]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])[sel]
    p = pts.take(set_points(starts, sub), axis=0)
    owner = np.repeat(np.arange(len(sel)), sub)
    dx, dy = p[:, 0] - cx[owner], p[:, 1] - cy[owner]
    ct, st = np.cos(theta)[owner], np.sin(theta)[owner]
    u = (dx * ct + dy * st) / major[owner]
    v = (dy * ct - dx * st) / minor[owner]
    first = np.concatenate([[0], np.cumsum(sub)[:-1]])
    ends = np.minimum(np.maximum.reduceat(u, first), -np.minimum.reduceat(u, first))
    reach[sel] = ends
    far = ends >= min_reach
    if not np.any(far):
        return ThinCoverage(reach, sectors)
    pick = far[owner]
    angle = np.arctan2(v[pick], u[pick])
    sector = np.clip(((angle + np.pi) * (SECTORS / (2 * np.pi))).astype(np.intp), 0, SECTORS - 1)
    hit = np.zeros((len(sel), SECTORS), dtype=bool)
    hit[owner[pick], sector] = True
    sectors[sel[far]] = hit[far].sum(axis=1)
    return ThinCoverage(reach, sectors)
