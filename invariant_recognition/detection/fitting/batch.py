"""Batch conic and invariant fits: every point set of a frame in one vectorised pass.

:func:`fit_conics`, :func:`fit_invariants` and
:func:`~.covariance.coefficient_covariances` fit all curves of a frame at
once; :func:`fit_conic` and friends are the one-set case of the same code,
so both give the same numbers.  The only pass over the points is
:func:`~.moments.set_moments`; fits are per-set algebra on the moments
(:mod:`.methods`).  Screened fits (``fit_conics(..., screen=True)``)
compute geometric residuals (the costly per-point part, 4 foot-point
steps) only for sets that pass the cheap parts of the exactness test
(:mod:`.exactness`).  With the compiled kernel in use (:mod:`.kernel`) the
kernel does the fits, residuals and thin-ellipse coverage.

Points are ``(x, y)`` pixels; conics are 3x3 symmetric matrices returned
at unit Frobenius norm (see :mod:`.results`).
"""

from __future__ import annotations

from types import ModuleType
from typing import NamedTuple

import numpy as np

from ...errors import InputError
from . import kernel
from .covariance import moment_covariances
from .exactness import FitParams, ThinCoverage, ellipse_minor_axes, thin_coverage
from .methods import BATCH_METHODS, direct_of, theta_invariant, to_pixels
from .moments import SetMoments, check_batch, check_points, moments_of, raise_degenerate, set_points
from .residuals import foot_point_distances
from .results import ConicFit, ConicFits

__all__ = ["fit_conic", "fit_conics", "fit_conics_and_invariants", "fit_invariant", "fit_invariants"]


def fit_conic(points: np.ndarray, params: FitParams | None = None, covariance: bool = True) -> ConicFit:
    """Fit a conic to (n, 2) pixel ``points`` (n >= 5) by ``params.method``.

    Falls back to an ellipse-only fit (``"direct"``) when the result is not
    an ellipse and ``params.ellipse_fallback`` is set.  With ``covariance``
    False the covariance is left out (``None``; see
    :func:`coefficient_covariance`).  :class:`GeometryError` for coincident
    or collinear points.
    """
    pts = check_points(points)
    return _single(fit_conics(pts, np.array([0, len(pts)]), params, covariance), pts)


def fit_conics(
    points: np.ndarray, offsets: np.ndarray, params: FitParams | None = None, covariance: bool = True,
    screen: bool = False,
) -> ConicFits:
    """Fit one conic to each of many point sets, vectorised over the sets.

    ``points``: (n, 2) px, set ``i`` being ``points[offsets[i]:offsets[i+1]]``
    (each with at least 5 points).  The same numbers as :func:`fit_conic`
    on each set, at a fraction of the cost per set.  With ``screen``, the
    geometric residual (the costly part) is computed only for the sets
    that pass the other parts of the exactness test (eigenvalue ratio,
    minor axis); the others are not exact whatever their residual and get
    ``rms`` NaN (and NaN covariances); those failing the eigenvalue ratio
    are not fitted at all (NaN matrix; the ratio needs only the moments).
    """
    compiled = kernel.active()
    if compiled is not None:
        return _kernel_conic_fits(compiled, points, offsets, params, covariance, screen)
    return _finish_groups([_conic_group(points, offsets, params, covariance, screen)])[0]


def fit_conics_and_invariants(
    points: np.ndarray, offsets: np.ndarray, params: FitParams | None,
    inv_points: np.ndarray, inv_offsets: np.ndarray, inv_moments: SetMoments | None = None,
    covariance: bool = False, screen: bool = True,
) -> tuple[ConicFits, ConicFits]:
    """``fit_conics(points, offsets, params, covariance, screen)`` and ``fit_invariants(inv_points, inv_offsets,
    covariance, inv_moments)`` in one call: the same numbers, with one pass over the points of both for
    the residuals (a frame's conic refits and invariant fits, see :mod:`~invariant_recognition.detection.detector`).
    """
    compiled = kernel.active()
    if compiled is not None:
        return (_kernel_conic_fits(compiled, points, offsets, params, covariance, screen),
                _kernel_invariant_fits(compiled, inv_points, inv_offsets, covariance, inv_moments))
    conics, invariants = _finish_groups([
        _conic_group(points, offsets, params, covariance, screen),
        _invariant_group(inv_points, inv_offsets, covariance, inv_moments),
    ])
    return conics, invariants


class _FitGroup(NamedTuple):
    """Fitted conics of one group of point sets, still without residuals (see :func:`_finish_groups`).

    ``pts``, ``batch``: the sets' points (px) and moments; ``mats`` (k, 3, 3)
    and ``methods`` (k,): the fits; ``covariance``: compute covariances.
    ``screen``: compute residuals only for the sets that pass the
    eigenvalue-ratio and minor-axis parts of its exactness test (NaN rms
    for the others).  ``minor``: the matrices' minor axes, if known.
    ``thin``: measure how far the points go round the ellipses with a
    semi-minor axis below its ``thin_minor_axis`` (see :class:`ConicFits`),
    of the sets that pass the screen; with ``screen``, thin ellipses whose
    points do not go round them get no residual either.
    """

    pts: np.ndarray
    batch: SetMoments
    mats: np.ndarray
    methods: np.ndarray
    covariance: bool
    screen: FitParams | None
    minor: np.ndarray | None
    thin: FitParams | None


def _conic_group(points: np.ndarray, offsets: np.ndarray, params: FitParams | None, covariance: bool,
                 screen: bool) -> _FitGroup:
    """The fits of :func:`fit_conics`, for :func:`_finish_groups`."""
    params = FitParams() if params is None else params
    pts, offsets = check_batch(points, offsets)
    batch = moments_of(pts, offsets)
    method = BATCH_METHODS[params.method]
    if screen:  # sets that fail the eigenvalue-ratio test are not exact whatever the fit: not fitted
        fit = np.nonzero(batch.valid & (batch.eigen_ratio <= params.max_eigen_ratio))[0]
        mats = np.full((len(batch), 3, 3), np.nan)
        if len(fit) == len(batch):
            mats = to_pixels(method(batch), batch.t)
        elif len(fit):
            sub = batch.take(fit)
            mats[fit] = to_pixels(method(sub), sub.t)
    else:
        mats = to_pixels(method(batch), batch.t)
    methods = np.full(len(mats), params.method, dtype=object)
    minor = ellipse_minor_axes(mats)
    if params.ellipse_fallback:
        redo = np.isnan(minor) & batch.valid
        if screen:
            redo &= batch.eigen_ratio <= params.max_eigen_ratio
        redo = np.nonzero(redo)[0]
        if len(redo):
            mats[redo] = to_pixels(direct_of(batch.m[redo]), batch.t[redo])
            methods[redo] = "direct"
            minor[redo] = ellipse_minor_axes(mats[redo])
    return _FitGroup(pts, batch, mats, methods, covariance, params if screen else None, minor, params)


def fit_invariant(points: np.ndarray, covariance: bool = True) -> ConicFit:
    """Affine-invariant conic fit (Theorem 1) to (n, 2) pixel ``points``.

    Minimises ``sum Q(x_i)^2`` subject to ``|a c - b^2 / 4| = 1`` (``a, b,
    c`` the quadratic coefficients), taking the generalised eigenvector of
    smallest ``|eigenvalue|``.  If the points are mapped by ``x -> A x + t``
    the fit is mapped the same way (up to scale), to rounding error.
    """
    pts = check_points(points)
    return _single(fit_invariants(pts, np.array([0, len(pts)]), covariance), pts)


def fit_invariants(
    points: np.ndarray, offsets: np.ndarray, covariance: bool = True, moments: SetMoments | None = None
) -> ConicFits:
    """:func:`fit_invariant` of many point sets at once (layout as :func:`fit_conics`).

    ``moments``: the sets' :class:`SetMoments` when already known (e.g. the
    ``moments`` of an earlier :func:`fit_conics` of the same sets, or
    ``take`` of them): then the points are only used for the residuals.
    """
    compiled = kernel.active()
    if compiled is not None:
        return _kernel_invariant_fits(compiled, points, offsets, covariance, moments)
    return _finish_groups([_invariant_group(points, offsets, covariance, moments)])[0]


def _invariant_group(points: np.ndarray, offsets: np.ndarray, covariance: bool, moments: SetMoments | None) -> _FitGroup:
    """The fits of :func:`fit_invariants`, for :func:`_finish_groups`."""
    pts, offsets, batch = _invariant_input(points, offsets, moments)
    mats = to_pixels(theta_invariant(batch), batch.t)
    return _FitGroup(pts, batch, mats, np.full(len(mats), "invariant", dtype=object), covariance, None, None, None)


def _invariant_input(
    points: np.ndarray, offsets: np.ndarray, moments: SetMoments | None
) -> tuple[np.ndarray, np.ndarray, SetMoments]:
    """Checked points and offsets of :func:`fit_invariants`, and the sets' moments (given or computed)."""
    pts, offsets = check_batch(points, offsets)
    if moments is None:
        return pts, offsets, moments_of(pts, offsets)
    if len(moments) != len(offsets) - 1 or not np.array_equal(moments.counts, np.diff(offsets)):
        raise InputError(
            f"moments are of {len(moments)} sets of {moments.counts[:3].tolist()}... points, "
            f"the offsets give {len(offsets) - 1} sets of {np.diff(offsets)[:3].tolist()}..."
        )
    return pts, offsets, moments


_KERNEL_METHODS = {"hyper": 0, "taubin": 1, "direct": 2}  # method codes of the kernel's conic_fits


def _kernel_conic_fits(
    compiled: ModuleType, points: np.ndarray, offsets: np.ndarray, params: FitParams | None, covariance: bool,
    screen: bool,
) -> ConicFits:
    """:func:`fit_conics` by the ``compiled`` kernel: the same fits, residuals and thin-ellipse coverage."""
    params = FitParams() if params is None else params
    pts, offsets = check_batch(points, offsets)
    out = compiled.conic_fits(
        pts, offsets, _KERNEL_METHODS[params.method], params.ellipse_fallback, screen, params.max_eigen_ratio,
        params.min_minor_axis, params.thin_minor_axis, params.thin_end_reach, params.thin_sectors,
    )
    batch = SetMoments(np.diff(offsets), out["centre"], out["scale"], out["valid"], out["moments"],
                       {"eigen_ratio": out["eigen_ratio"]})
    mats, rms = out["matrices"], out["rms"]
    methods = np.where(out["direct"], "direct", params.method).astype(object)
    cov = moment_covariances(mats, batch, rms) if covariance else None
    return ConicFits(mats, methods, rms, batch.counts.copy(), batch.eigen_ratio, cov, batch,
                     out["end_reach"], out["sectors"], {"minor_axes": out["minor"], "mean_radii": out["radius"]})


def _kernel_invariant_fits(
    compiled: ModuleType, points: np.ndarray, offsets: np.ndarray, covariance: bool, moments: SetMoments | None
) -> ConicFits:
    """:func:`fit_invariants` by the ``compiled`` kernel."""
    pts, offsets, batch = _invariant_input(points, offsets, moments)
    mats, rms = compiled.invariant_fits(
        pts, offsets, np.asarray(batch.centre, dtype=np.float64), np.asarray(batch.scale, dtype=np.float64),
        np.asarray(batch.valid, dtype=bool), np.asarray(batch.moments, dtype=np.float64),
    )
    cov = moment_covariances(mats, batch, rms) if covariance else None
    return ConicFits(mats, np.full(len(mats), "invariant", dtype=object), rms, batch.counts.copy(),
                     batch.eigen_ratio, cov, batch, None, None)


class _Staged(NamedTuple):
    """One group of :func:`_finish_groups` before the residual pass.

    ``mats``: the group's matrices (NaN where not ``ok``); ``minor``: their
    minor axes (None: left to :attr:`ConicFits.minor_axes`); ``ratio``: the
    sets' eigenvalue ratios; ``coverage``: the thin-ellipse coverage (None:
    not measured); ``ok`` (k,): sets with a finite fit; ``sel``: the sets
    that get a residual, with their matrices ``sel_mats`` and points
    ``sel_pts`` (set after set).
    """

    group: _FitGroup
    mats: np.ndarray
    minor: np.ndarray | None
    ratio: np.ndarray
    coverage: ThinCoverage | None
    ok: np.ndarray
    sel: np.ndarray
    sel_mats: np.ndarray
    sel_pts: np.ndarray


def _finish_groups(groups: list[_FitGroup]) -> list[ConicFits]:
    """Residuals, eigenvalue ratios and (optionally) covariances of several groups of fits, one residual pass for all.

    The residuals are per point and summed per set, so each group gets the
    numbers it would get alone.
    """
    staged = []
    for group in groups:
        pts, batch, screen, thin = group.pts, group.batch, group.screen, group.thin
        ok = batch.valid & np.all(np.isfinite(group.mats.reshape(len(group.mats), -1)), axis=1)
        mats = np.where(ok[:, None, None], group.mats, np.nan)
        minor = group.minor
        if minor is not None:
            minor = np.where(ok, minor, np.nan)
        elif screen is not None or thin is not None:
            minor = ellipse_minor_axes(mats)
        # (else, as for invariant fits, the minor axes are left to ConicFits.minor_axes, on demand)
        ratio = batch.eigen_ratio
        todo = ok
        if screen is not None:
            assert minor is not None  # computed above whenever there is a screen
            todo = ok & (ratio <= screen.max_eigen_ratio) & (np.isnan(minor) | (minor >= screen.min_minor_axis))
        coverage = None
        if thin is not None:
            assert minor is not None  # computed above whenever thin ellipses are measured
            # Measured first: a thin ellipse whose points do not go round it is not exact whatever its residual.
            coverage = thin_coverage(
                mats, pts, batch.counts, np.nonzero(todo & (minor < thin.thin_minor_axis))[0], thin.thin_end_reach
            )
            if screen is not None:
                todo &= ~(minor < screen.thin_minor_axis) | (
                    (coverage.end_reach >= screen.thin_end_reach) & (coverage.sectors >= screen.thin_sectors)
                )
        sel = np.nonzero(todo)[0]
        if len(sel) == len(mats):
            sel_mats, sel_pts = mats, pts
        else:
            starts = np.concatenate([[0], np.cumsum(batch.counts)[:-1]])
            sel_mats, sel_pts = mats[sel], pts.take(set_points(starts[sel], batch.counts[sel]), axis=0)
        staged.append(_Staged(group, mats, minor, ratio, coverage, ok, sel, sel_mats, sel_pts))
    counts = np.concatenate([st.group.batch.counts[st.sel] for st in staged])
    rms_all = np.zeros(0)
    if len(counts):
        if len(staged) == 1:
            d = foot_point_distances(staged[0].sel_mats, staged[0].sel_pts, counts)
        else:
            d = foot_point_distances(np.concatenate([st.sel_mats for st in staged]),
                                     np.concatenate([st.sel_pts for st in staged]), counts)
        rms_all = np.sqrt(np.add.reduceat(d * d, np.concatenate([[0], np.cumsum(counts)[:-1]])) / counts)
    out = []
    start = 0
    for st in staged:
        batch, screen, sel = st.group.batch, st.group.screen, st.sel
        rms = np.where(st.ok, np.nan, np.inf)
        if screen is not None:  # not fitted (see _conic_group): skipped, not failed
            rms[batch.valid & ~(st.ratio <= screen.max_eigen_ratio)] = np.nan
        rms[sel] = rms_all[start : start + len(sel)]
        start += len(sel)
        cov = moment_covariances(st.mats, batch, rms) if st.group.covariance else None
        reach, sectors = (None, None) if st.coverage is None else st.coverage
        # The minor axes, when known, are those of ConicFits.minor_axes.
        out.append(ConicFits(st.mats, st.group.methods, rms, batch.counts.copy(), st.ratio, cov, batch, reach, sectors,
                             {} if st.minor is None else {"minor_axes": st.minor}))
    return out


def _single(fits: ConicFits, pts: np.ndarray) -> ConicFit:
    """The one fit of ``fits``; :class:`GeometryError` when its points are degenerate."""
    if not fits.valid[0]:
        raise_degenerate(pts)
    return fits[0]
