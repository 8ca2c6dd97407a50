"""Records of fitted conics: :class:`ConicFit` (one set) and :class:`ConicFits` (many sets at once).

Conics are 3x3 symmetric matrices (see :mod:`~invariant_recognition.conic`)
in the points' pixel frame, at unit Frobenius norm, with the sign that
makes the quadratic part's trace non-negative (negative inside an ellipse).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .exactness import FitParams, ellipse_mean_radii, ellipse_minor_axes
from .memo import Derived
from .moments import SetMoments

__all__ = ["ConicFit", "ConicFits"]


@dataclass(frozen=True)
class ConicFit:
    """One fitted conic.

    ``matrix``: (3, 3) symmetric, unit Frobenius norm, in the points' pixel
    frame.  ``method``: the method that produced it.  ``rms``: geometric RMS
    residual, px.  ``support``: number of points fitted.  ``eigen_ratio``:
    see :func:`scatter_eigen_ratio`.  ``covariance``: (6, 6) covariance of
    ``conic_to_coefficients(matrix)`` (None when not asked for).
    ``end_reach``, ``sectors``: how far the points go round a thin ellipse
    (see :class:`ConicFits`; NaN and -1 when not measured).
    """

    matrix: np.ndarray
    method: str
    rms: float
    support: int
    eigen_ratio: float
    covariance: np.ndarray | None
    end_reach: float = math.nan
    sectors: int = -1

    @property
    def is_ellipse(self) -> bool:
        """True when ``matrix`` is a real ellipse."""
        return bool(np.isfinite(ellipse_minor_axes(self.matrix[None])[0]))


@dataclass(frozen=True)
class ConicFits:
    """Fits of many point sets at once (see :func:`fit_conics`).

    Arrays over the ``k`` point sets: ``matrices`` (k, 3, 3), ``methods``
    (k,) str, ``rms`` (k,) px, ``support`` (k,), ``eigen_ratio`` (k,),
    ``covariance`` (k, 6, 6) or None.  A degenerate point set (coincident
    or collinear points) has a NaN matrix, infinite ``rms`` and
    ``eigen_ratio`` 1.  ``rms`` is NaN where a screened fit (``screen`` of
    :func:`fit_conics`) skipped it, and so is the matrix where the set failed
    the eigenvalue-ratio test.  ``moments``: the sets'
    :class:`SetMoments`, for later fits or covariances of the same sets.
    ``end_reach`` (k,): for an ellipse thinner than the fit's
    ``FitParams.thin_minor_axis``, the smaller of the points' two extents
    along the major axis from the centre, in units of the semi-major axis;
    ``sectors`` (k,): the number of the twelve 30-degree sectors of the
    ellipse's parametric angle holding points (counted only where
    ``end_reach`` reaches the fit's ``thin_end_reach``).  NaN and -1
    elsewhere (not thin, not an ellipse, or skipped by screening); None:
    not measured.  ``derived``: :attr:`minor_axes` and :attr:`mean_radii`
    once computed, or given at construction by a fit that has them.
    """

    matrices: np.ndarray
    methods: np.ndarray
    rms: np.ndarray
    support: np.ndarray
    eigen_ratio: np.ndarray
    covariance: np.ndarray | None
    moments: SetMoments | None = None
    end_reach: np.ndarray | None = None
    sectors: np.ndarray | None = None
    derived: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.rms)

    def __getitem__(self, i: int) -> ConicFit:
        return ConicFit(
            matrix=self.matrices[i],
            method=str(self.methods[i]),
            rms=float(self.rms[i]),
            support=int(self.support[i]),
            eigen_ratio=float(self.eigen_ratio[i]),
            covariance=None if self.covariance is None else self.covariance[i],
            end_reach=math.nan if self.end_reach is None else float(self.end_reach[i]),
            sectors=-1 if self.sectors is None else int(self.sectors[i]),
        )

    @property
    def valid(self) -> np.ndarray:
        """(k,) True where the fit succeeded."""
        return np.all(np.isfinite(self.matrices.reshape(len(self.matrices), -1)), axis=1)

    def take(self, which: np.ndarray) -> ConicFits:
        """The fits of the sets ``which`` (indices), in that order."""
        w = np.asarray(which, dtype=np.intp)
        return ConicFits(
            self.matrices[w], self.methods[w], self.rms[w], self.support[w], self.eigen_ratio[w],
            None if self.covariance is None else self.covariance[w],
            None if self.moments is None else self.moments.take(w),
            None if self.end_reach is None else self.end_reach[w],
            None if self.sectors is None else self.sectors[w],
        )

    @Derived
    def minor_axes(self) -> np.ndarray:
        """(k,) semi-minor axis (px) of each fit that is a real ellipse, NaN otherwise."""
        return ellipse_minor_axes(self.matrices)

    @Derived
    def mean_radii(self) -> np.ndarray:
        """(k,) ``sqrt(a b)`` (px) of each fit that is a real ellipse (semi-axes ``a``, ``b``), NaN otherwise."""
        return ellipse_mean_radii(self.matrices)

    def exact(self, params: FitParams | None = None) -> np.ndarray:
        """(k,) the exactness test of :func:`is_exact` for every fit."""
        params = FitParams() if params is None else params
        minor = self.minor_axes
        good = (self.rms <= params.rms_limit(self.matrices, minor, self.mean_radii)) & (
            self.eigen_ratio <= params.max_eigen_ratio
        )
        # An exact hyperbola or parabola (only without ellipse_fallback) has no minor axis.
        good &= np.isnan(minor) | (minor >= params.min_minor_axis)
        if self.end_reach is None or self.sectors is None:
            return good & ~(minor < params.thin_minor_axis)
        goes_round = (self.end_reach >= params.thin_end_reach) & (self.sectors >= params.thin_sectors)
        return good & (goes_round | ~(minor < params.thin_minor_axis))
