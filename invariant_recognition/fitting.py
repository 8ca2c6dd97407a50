"""Conic fitting to edgel chains (Forsyth et al. §III-A "Conic Fitting", §III-B).

Methods (registry :data:`FIT_METHODS`, chosen by name):

- ``"hyper"``: Kanatani's hyper least squares (Kanatani & Rangarajan 2011),
  written here in numpy: the algebraic fit whose normalisation removes the
  second-order bias, solved as the generalised eigenproblem
  ``N theta = mu M theta`` for the largest ``|mu|``.
- ``"taubin"``: Taubin's gradient-weighted normalisation (numpy).
- ``"ams"``: OpenCV's ``cv2.fitEllipseAMS`` (Taubin-type, ellipse output).
- ``"direct_cv"``: OpenCV's ``cv2.fitEllipseDirect`` (Halir-Flusser).
- ``"direct"``: Halir-Flusser written here (numpy), ellipses only.  OpenCV
  4.10's ``fitEllipseAMS`` and ``fitEllipseDirect`` silently fall back to
  ``cv2.fitEllipse`` for more than about 100 points (a determinant threshold
  that does not scale with n, opencv/opencv#28627, fixed after 4.10), so
  the ellipse-only fallback uses this one.

Choice (``bench/bench_detection.py --fits`` prints the comparison on
partial noisy arcs): hyper least squares has the smallest bias of the
semi-minor axis on every arc and the smallest or equal centre error from a
quarter ellipse up; Halir-Flusser is worse on half ellipses; arcs much
shorter than a quarter do not determine an ellipse for any method, and the
exactness test below rejects them.  So ``"hyper"`` is the default; when its
result is not an ellipse the fit falls back to ``"direct"``, which always
returns one.

Every fit reports its geometric RMS residual (orthogonal distance to the
conic, by iterated foot-point projection, in px), its support (number of
points) and a first-order 6x6 covariance of ``conic_to_coefficients(C)`` for
``C`` at unit Frobenius norm (first-order perturbation of an algebraic fit,
with the noise variance estimated from the residuals).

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

Invariant fitting (§III-B, Theorem 1): :func:`fit_invariant` minimises the
algebraic distance ``sum Q(x_i)^2`` subject to ``|det Q_2| = 1`` where
``Q_2`` is the 2x2 quadratic part -- an affine invariant of degree 2 and
weight 2, so the fit commutes with affine changes of frame.  General curves
(not exact conics) are represented by this fit.

Batches: :func:`fit_conics`, :func:`fit_invariants` and
:func:`coefficient_covariances` fit all curves of a frame in one vectorised
pass; :func:`fit_conic` and friends are the one-set case of the same code,
so both give the same numbers.  The only pass over the points is
:func:`set_moments`: per-set means of ``x^p y^q`` (p + q <= 6) of the
normalised points (``np.add.reduceat``).  Every carrier product the fits
need -- the scatter matrix, Taubin's normalisation, hyper LS's second-order
terms, the covariances' ``mean(w xi xi^T)`` -- is a fixed combination of
those moments, so fits and covariances are per-set algebra on stacked 6x6
matrices (one ``eigh`` of the scatter matrix shared by all of them).  The
:class:`SetMoments` of a round come back with its fits
(``ConicFits.moments``): invariant fits (``fit_invariants(...,
moments=...)``) and covariances (:func:`moment_covariances`) of the same
sets need no second pass.  Screened fits (``fit_conics(..., screen=True)``)
compute geometric residuals (the costly per-point part, 4 foot-point
steps) only for sets that pass the cheap parts of the exactness test.

Compiled kernel: the batch fits (:func:`fit_conics`, :func:`fit_invariants`,
:func:`set_moments` and the residuals) run in C++ (``_kernels/conic_fits.cpp``,
built by setup.py) when it is importable: a frame's fits are many small
sets, where numpy's cost per call, not the arithmetic, sets the time.  The
numpy code here is the reference it is tested against; without the
extension the package runs on it, with one logged warning
(:func:`use_compiled_kernel` switches between them).

Points are ``(x, y)`` pixels; conics are 3x3 symmetric matrices (see
:mod:`.conic`) returned at unit Frobenius norm, with the sign that makes
the quadratic part's trace non-negative (negative inside an ellipse).
"""

from __future__ import annotations

import logging
import math
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Iterator

import cv2
import numpy as np

from .conic import Ellipse, ellipse_to_matrix
from .errors import GeometryError, InputError

try:
    from . import _conic_kernel
except ImportError as _exc:  # a build without the extension: the numpy reference does the fits
    _conic_kernel = None
    logging.getLogger(__name__).warning(
        "compiled conic-fit kernel not importable (%s); fitting on the numpy path (slower)", _exc
    )

__all__ = [
    "FIT_METHODS",
    "MOMENT_POWERS",
    "FitParams",
    "SetMoments",
    "ConicFit",
    "ConicFits",
    "fit_conic",
    "fit_conics",
    "fit_conics_and_invariants",
    "fit_invariant",
    "fit_invariants",
    "fit_matrix",
    "geometric_distances",
    "coefficient_covariance",
    "coefficient_covariances",
    "moment_covariances",
    "set_moments",
    "scatter_eigen_ratio",
    "is_exact",
    "kernel_available",
    "use_compiled_kernel",
]

# The kernel module while it is in use (None: the numpy reference).
_kernel = _conic_kernel


def kernel_available() -> bool:
    """True when the compiled kernel was built and imported."""
    return _conic_kernel is not None


@contextmanager
def use_compiled_kernel(enabled: bool) -> Iterator[None]:
    """Within the block, fit with the compiled kernel (``enabled``, when available) or the numpy reference.

    The choice is process-wide (for tests and benches that compare the two), not per thread.
    """
    global _kernel
    previous = _kernel
    _kernel = _conic_kernel if enabled else None
    try:
        yield
    finally:
        _kernel = previous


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
        if self.method not in _BATCH_METHODS:
            raise InputError(f"unknown fit method {self.method!r}; known: {sorted(_BATCH_METHODS)}")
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
        if not (0 <= self.thin_sectors <= _SECTORS):
            raise InputError(f"thin_sectors must be in [0, {_SECTORS}], got {self.thin_sectors}")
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
        minor = _minor_axes(mats) if minor is None else minor
        radius = _mean_radii(mats) if radius is None else radius
        with np.errstate(invalid="ignore"):
            limit = np.maximum(self.exact_rms, self.exact_rms_per_minor * minor)
            if self.min_radius_per_rms > 0:
                limit = np.minimum(limit, radius / self.min_radius_per_rms)
        return np.where(np.isnan(minor), self.exact_rms, limit)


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
        return bool(np.isfinite(_minor_axes(self.matrix[None])[0]))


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
    not measured.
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

    @cached_property
    def minor_axes(self) -> np.ndarray:
        """(k,) semi-minor axis (px) of each fit that is a real ellipse, NaN otherwise."""
        return _minor_axes(self.matrices)

    @cached_property
    def mean_radii(self) -> np.ndarray:
        """(k,) ``sqrt(a b)`` (px) of each fit that is a real ellipse (semi-axes ``a``, ``b``), NaN otherwise."""
        return _mean_radii(self.matrices)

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


def fit_matrix(points: np.ndarray, method: str = "hyper") -> np.ndarray:
    """Conic matrix (unit Frobenius, px) fitted to (n, 2) ``points`` by ``method``."""
    pts = _check_points(points)
    try:
        fitter = FIT_METHODS[method]
    except KeyError:
        raise InputError(f"unknown fit method {method!r}; known: {sorted(FIT_METHODS)}") from None
    return fitter(pts)


def fit_conic(points: np.ndarray, params: FitParams | None = None, covariance: bool = True) -> ConicFit:
    """Fit a conic to (n, 2) pixel ``points`` (n >= 5) by ``params.method``.

    Falls back to an ellipse-only fit (``"direct"``) when the result is not
    an ellipse and ``params.ellipse_fallback`` is set.  With ``covariance``
    False the covariance is left out (``None``; see
    :func:`coefficient_covariance`).  :class:`GeometryError` for coincident
    or collinear points.
    """
    pts = _check_points(points)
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
    if _kernel is not None:
        return _kernel_conic_fits(points, offsets, params, covariance, screen)
    return _finish_groups([_conic_group(points, offsets, params, covariance, screen)])[0]


def fit_conics_and_invariants(
    points: np.ndarray, offsets: np.ndarray, params: FitParams | None,
    inv_points: np.ndarray, inv_offsets: np.ndarray, inv_moments: SetMoments | None = None,
    covariance: bool = False, screen: bool = True,
) -> tuple[ConicFits, ConicFits]:
    """``fit_conics(points, offsets, params, covariance, screen)`` and ``fit_invariants(inv_points, inv_offsets,
    covariance, inv_moments)`` in one call: the same numbers, with one pass over the points of both for
    the residuals (a frame's conic refits and invariant fits, see :mod:`.detector`).
    """
    if _kernel is not None:
        return (_kernel_conic_fits(points, offsets, params, covariance, screen),
                _kernel_invariant_fits(inv_points, inv_offsets, covariance, inv_moments))
    return tuple(_finish_groups([
        _conic_group(points, offsets, params, covariance, screen),
        _invariant_group(inv_points, inv_offsets, covariance, inv_moments),
    ]))


def _conic_group(points: np.ndarray, offsets: np.ndarray, params: FitParams | None, covariance: bool,
                 screen: bool) -> tuple:
    """The fits of :func:`fit_conics`, as arguments of :func:`_finish_groups`."""
    params = FitParams() if params is None else params
    pts, offsets = _check_batch(points, offsets)
    batch = _batch(pts, offsets)
    method = _BATCH_METHODS[params.method]
    if screen:  # sets that fail the eigenvalue-ratio test are not exact whatever the fit: not fitted
        fit = np.nonzero(batch.valid & (batch.eigen_ratio <= params.max_eigen_ratio))[0]
        mats = np.full((len(batch), 3, 3), np.nan)
        if len(fit) == len(batch):
            mats = _to_pixels(method(batch), batch.t)
        elif len(fit):
            sub = batch.take(fit)
            mats[fit] = _to_pixels(method(sub), sub.t)
    else:
        mats = _to_pixels(method(batch), batch.t)
    methods = np.full(len(mats), params.method, dtype=object)
    minor = _minor_axes(mats)
    if params.ellipse_fallback:
        redo = np.isnan(minor) & batch.valid
        if screen:
            redo &= batch.eigen_ratio <= params.max_eigen_ratio
        redo = np.nonzero(redo)[0]
        if len(redo):
            mats[redo] = _to_pixels(_direct_of(batch.m[redo]), batch.t[redo])
            methods[redo] = "direct"
            minor[redo] = _minor_axes(mats[redo])
    return (pts, batch, mats, methods, covariance, params if screen else None, minor, params)


def fit_invariant(points: np.ndarray, covariance: bool = True) -> ConicFit:
    """Affine-invariant conic fit (Theorem 1) to (n, 2) pixel ``points``.

    Minimises ``sum Q(x_i)^2`` subject to ``|a c - b^2 / 4| = 1`` (``a, b,
    c`` the quadratic coefficients), taking the generalised eigenvector of
    smallest ``|eigenvalue|``.  If the points are mapped by ``x -> A x + t``
    the fit is mapped the same way (up to scale), to rounding error.
    """
    pts = _check_points(points)
    return _single(fit_invariants(pts, np.array([0, len(pts)]), covariance), pts)


def fit_invariants(
    points: np.ndarray, offsets: np.ndarray, covariance: bool = True, moments: SetMoments | None = None
) -> ConicFits:
    """:func:`fit_invariant` of many point sets at once (layout as :func:`fit_conics`).

    ``moments``: the sets' :class:`SetMoments` when already known (e.g. the
    ``moments`` of an earlier :func:`fit_conics` of the same sets, or
    ``take`` of them): then the points are only used for the residuals.
    """
    if _kernel is not None:
        return _kernel_invariant_fits(points, offsets, covariance, moments)
    return _finish_groups([_invariant_group(points, offsets, covariance, moments)])[0]


def _invariant_group(points: np.ndarray, offsets: np.ndarray, covariance: bool, moments: SetMoments | None) -> tuple:
    """The fits of :func:`fit_invariants`, as arguments of :func:`_finish_groups`."""
    pts, offsets, batch = _invariant_input(points, offsets, moments)
    mats = _to_pixels(_theta_invariant(batch), batch.t)
    return (pts, batch, mats, np.full(len(mats), "invariant", dtype=object), covariance, None, None, None)


def _invariant_input(
    points: np.ndarray, offsets: np.ndarray, moments: SetMoments | None
) -> tuple[np.ndarray, np.ndarray, SetMoments]:
    """Checked points and offsets of :func:`fit_invariants`, and the sets' moments (given or computed)."""
    pts, offsets = _check_batch(points, offsets)
    if moments is None:
        return pts, offsets, _batch(pts, offsets)
    if len(moments) != len(offsets) - 1 or not np.array_equal(moments.counts, np.diff(offsets)):
        raise InputError(
            f"moments are of {len(moments)} sets of {moments.counts[:3].tolist()}... points, "
            f"the offsets give {len(offsets) - 1} sets of {np.diff(offsets)[:3].tolist()}..."
        )
    return pts, offsets, moments


_KERNEL_METHODS = {"hyper": 0, "taubin": 1, "direct": 2}  # method codes of the kernel's conic_fits


def _kernel_conic_fits(
    points: np.ndarray, offsets: np.ndarray, params: FitParams | None, covariance: bool, screen: bool
) -> ConicFits:
    """:func:`fit_conics` by the compiled kernel: the same fits, residuals and thin-ellipse coverage."""
    params = FitParams() if params is None else params
    pts, offsets = _check_batch(points, offsets)
    out = _kernel.conic_fits(
        pts, offsets, _KERNEL_METHODS[params.method], params.ellipse_fallback, screen, params.max_eigen_ratio,
        params.min_minor_axis, params.thin_minor_axis, params.thin_end_reach, params.thin_sectors,
    )
    batch = SetMoments(np.diff(offsets), out["centre"], out["scale"], out["valid"], out["moments"])
    batch.__dict__["eigen_ratio"] = out["eigen_ratio"]
    mats, rms = out["matrices"], out["rms"]
    methods = np.where(out["direct"], "direct", params.method).astype(object)
    cov = moment_covariances(mats, batch, rms) if covariance else None
    fits = ConicFits(mats, methods, rms, batch.counts.copy(), batch.eigen_ratio, cov, batch,
                     out["end_reach"], out["sectors"])
    fits.__dict__["minor_axes"] = out["minor"]  # the cached properties, already known
    fits.__dict__["mean_radii"] = out["radius"]
    return fits


def _kernel_invariant_fits(
    points: np.ndarray, offsets: np.ndarray, covariance: bool, moments: SetMoments | None
) -> ConicFits:
    """:func:`fit_invariants` by the compiled kernel."""
    pts, offsets, batch = _invariant_input(points, offsets, moments)
    mats, rms = _kernel.invariant_fits(
        pts, offsets, np.asarray(batch.centre, dtype=np.float64), np.asarray(batch.scale, dtype=np.float64),
        np.asarray(batch.valid, dtype=bool), np.asarray(batch.moments, dtype=np.float64),
    )
    cov = moment_covariances(mats, batch, rms) if covariance else None
    return ConicFits(mats, np.full(len(mats), "invariant", dtype=object), rms, batch.counts.copy(),
                     batch.eigen_ratio, cov, batch, None, None)


def is_exact(fit: ConicFit, params: FitParams | None = None) -> bool:
    """The paper's exactness test: small residual and a clear eigenvalue gap.

    Also requires a semi-minor axis of at least ``params.min_minor_axis``
    px when the conic is an ellipse, and points going round it when it is
    thinner than ``params.thin_minor_axis`` (see :class:`FitParams`).
    """
    params = FitParams() if params is None else params
    mat = np.asarray(fit.matrix, dtype=float)[None]
    minor = _minor_axes(mat)[0]
    if not (fit.rms <= params.rms_limit(mat, minor[None])[0] and fit.eigen_ratio <= params.max_eigen_ratio):
        return False
    if np.isnan(minor):
        return True
    if minor < params.thin_minor_axis and not (
        fit.end_reach >= params.thin_end_reach and fit.sectors >= params.thin_sectors
    ):
        return False
    return bool(minor >= params.min_minor_axis)


def geometric_distances(conic: np.ndarray, points: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Signed orthogonal distance (px) of each point to ``conic``.

    Foot points by iterated linearised projection: from ``x_hat``, the
    closest point to ``x0`` on the tangent-line approximation of the conic
    at ``x_hat``; this converges to the orthogonal foot point (the error
    after 4 iterations is far below 1e-3 px for points within a few px).
    Positive outside (where ``x^T C x`` has the sign it has far away).
    """
    mat = np.asarray(conic, dtype=float)
    x0 = np.asarray(points, dtype=float)
    if _kernel is not None and x0.ndim == 2 and x0.shape[1] == 2 and mat.shape == (3, 3) and iterations >= 1:
        if np.all(np.isfinite(x0)):
            return _kernel.distances(mat[None], x0, np.array([0, len(x0)], dtype=np.int64), iterations)
    return _distances(mat[None], x0, np.array([len(x0)]), iterations)


def scatter_eigen_ratio(points: np.ndarray) -> float:
    """Ratio of the two smallest generalised eigenvalues of the scatter matrix.

    ``M theta = lambda N theta`` with ``M`` the scatter matrix of the
    normalised points' carrier vectors and ``N`` Taubin's normalisation;
    each eigenvalue is about the mean squared (normalised) Sampson distance
    of its conic, so a small ratio means one conic explains the points far
    better than any other (§III-A's check on the eigenvalues).
    """
    pts = _check_points(points)
    batch = _batch(pts, np.array([0, len(pts)]))
    if not batch.valid[0]:
        _raise_degenerate(pts)
    return float(_eigen_ratios(batch)[0])


def coefficient_covariance(conic: np.ndarray, points: np.ndarray, rms: float | None = None) -> np.ndarray:
    """First-order 6x6 covariance of ``conic_to_coefficients(C)``, C unit Frobenius.

    For isotropic Gaussian noise of variance ``sigma^2`` on the points, every
    algebraic fit (LS, Taubin, hyper LS, Halir-Flusser) has to first order
    the covariance ``V[theta] = sigma^2 / n * M5 (mean w_a xi_a xi_a^T) M5``
    with ``M5`` the rank-5 pseudo-inverse of ``M = mean(xi xi^T)`` (on the
    complement of ``theta``) and ``w_a = (theta, V0[xi_a] theta)``, in
    normalised coordinates (Kanatani's perturbation analysis; it is not the
    KCR bound, which only maximum likelihood reaches).  It is mapped to the
    pixel coefficient vector and through the Jacobian of the unit-Frobenius
    normalisation.  ``sigma^2`` is the residual variance ``sum d_i^2 /
    (n - 5)`` (px^2), or ``rms^2 n / (n - 5)`` when ``rms`` is given.
    Checked against finite-difference propagation and Monte Carlo scatter
    in test_fitting.py.
    """
    pts = _check_points(points)
    mat = np.asarray(conic, dtype=float)
    n = len(pts)
    if rms is None:
        d = geometric_distances(mat, pts)
        sigma2 = float(d @ d) / max(n - 5, 1)
    else:
        sigma2 = float(rms) ** 2 * n / max(n - 5, 1)
    batch = _batch(pts, np.array([0, n]))
    if not batch.valid[0]:
        _raise_degenerate(pts)
    return _covariances(mat[None], batch, np.array([sigma2]))[0]


def coefficient_covariances(
    matrices: np.ndarray, points: np.ndarray, offsets: np.ndarray, rms: np.ndarray | None = None
) -> np.ndarray:
    """:func:`coefficient_covariance` of many conics at once: (k, 6, 6).

    ``matrices`` (k, 3, 3); point sets as in :func:`fit_conics`; ``rms``
    (k,) px or None (then computed from the points).
    """
    pts, off = _check_batch(points, offsets)
    mats = np.asarray(matrices, dtype=float)
    if mats.shape != (len(off) - 1, 3, 3):
        raise InputError(f"need {len(off) - 1} conic matrices of shape (3, 3), got {mats.shape}")
    batch = _batch(pts, off)
    if rms is None:
        d = _distances(mats, pts, batch.counts) if _kernel is None else _kernel.distances(mats, pts, off)
        rms = np.sqrt(np.add.reduceat(d * d, off[:-1]) / batch.counts)
    return moment_covariances(mats, batch, rms)


def moment_covariances(matrices: np.ndarray, moments: SetMoments, rms: np.ndarray) -> np.ndarray:
    """:func:`coefficient_covariances` from the sets' moments alone: (k, 6, 6).

    ``matrices`` (k, 3, 3) px; ``moments``: those of the k point sets (see
    :class:`SetMoments`, e.g. ``ConicFits.moments``); ``rms`` (k,) their
    geometric RMS residuals, px.  The noise variance is ``rms^2 n / (n - 5)``.
    Degenerate sets and NaN inputs give NaN covariances.
    """
    mats = np.asarray(matrices, dtype=float)
    rms = np.asarray(rms, dtype=float)
    if mats.shape != (len(moments), 3, 3) or rms.shape != (len(moments),):
        raise InputError(
            f"need {len(moments)} conic matrices (3, 3) and rms values for {len(moments)} sets, "
            f"got {mats.shape} and {rms.shape}"
        )
    if _kernel is not None:
        return _kernel.covariances(
            np.ascontiguousarray(mats), np.asarray(moments.counts, dtype=np.int64),
            np.asarray(moments.centre, dtype=np.float64), np.asarray(moments.scale, dtype=np.float64),
            np.asarray(moments.valid, dtype=bool), np.asarray(moments.moments, dtype=np.float64), rms,
        )
    n = moments.counts
    sigma2 = rms**2 * n / np.maximum(n - 5, 1)
    out = np.full((len(mats), 6, 6), np.nan)
    sel = np.nonzero(moments.valid & np.all(np.isfinite(mats.reshape(len(mats), -1)), axis=1) & np.isfinite(rms))[0]
    if len(sel):
        sub = moments if len(sel) == len(mats) else moments.take(sel)
        out[sel] = _covariances(mats[sel], sub, sigma2[sel])
    return out


def set_moments(points: np.ndarray, offsets: np.ndarray) -> SetMoments:
    """:class:`SetMoments` of the point sets ``points[offsets[i]:offsets[i+1]]`` (px, >= 5 points each)."""
    pts, off = _check_batch(points, offsets)
    return _batch(pts, off)


# --------------------------------------------------------------------------
# Per-set moments: every per-set quantity is an array over the k sets.


# Carrier vectors as monomials: entry i of a vector is coef * x^p y^q.
# xi = (x^2, 2xy, y^2, 2x, 2y, 1); the Jacobian columns j1 = d xi / dx and
# j2 = d xi / dy.  Products of two or four entries are fixed multiples of
# the moments mean(x^p y^q) (p + q <= 6), so no fit needs a second pass over
# the points.
_XI = ((1, 2, 0), (2, 1, 1), (1, 0, 2), (2, 1, 0), (2, 0, 1), (1, 0, 0))
_J1 = ((2, 1, 0), (2, 0, 1), (0, 0, 0), (2, 0, 0), (0, 0, 0), (0, 0, 0))
_J2 = ((0, 0, 0), (2, 1, 0), (2, 0, 1), (0, 0, 0), (2, 0, 0), (0, 0, 0))

#: Exponents ``(p, q)`` of the moments in :attr:`SetMoments.moments`, in order.
MOMENT_POWERS = tuple((p, q) for p in range(7) for q in range(7 - p))
_POWER_INDEX = {pq: i for i, pq in enumerate(MOMENT_POWERS)}


def _product_spec(*specs: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients and moment indices of the outer product of carrier specs (one axis each)."""
    shape = tuple(len(s) for s in specs)
    coef = np.empty(shape)
    index = np.empty(shape, dtype=np.intp)
    for pos in np.ndindex(*shape):
        terms = [s[i] for s, i in zip(specs, pos)]
        coef[pos] = math.prod(c for c, _, _ in terms)
        index[pos] = _POWER_INDEX[(sum(p for _, p, _ in terms), sum(q for _, _, q in terms))]
    return coef, index


# The six monomials of degree <= 2, as carrier specs; V0[xi]_ab = sum_s _V0_COEF[a, b, s] x^p_s y^q_s.
_LOW = ((1, 0, 0), (1, 1, 0), (1, 0, 1), (1, 2, 0), (1, 1, 1), (1, 0, 2))
_LOW_INDEX = {(p, q): s for s, (_, p, q) in enumerate(_LOW)}


def _v0_coefficients() -> np.ndarray:
    coef = np.zeros((6, 6, 6))
    for jac in (_J1, _J2):
        for a, (ca, pa, qa) in enumerate(jac):
            for b, (cb, pb, qb) in enumerate(jac):
                if ca * cb:
                    coef[a, b, _LOW_INDEX[(pa + pb, qa + qb)]] += ca * cb
    return coef


_V0_COEF = _v0_coefficients()
_EYE6 = np.eye(6)
_EYE6.flags.writeable = False
_XI_INDEX = np.array([_POWER_INDEX[(p, q)] for _, p, q in _XI])  # mean(xi) = _XI_COEF * moments[:, _XI_INDEX]
_XI_COEF = np.array([float(c) for c, _, _ in _XI])
_V0_BY_S = np.ascontiguousarray(_V0_COEF.reshape(36, 6).T)  # (s, ab)
_V0_A_SC = np.ascontiguousarray(_V0_COEF.transpose(0, 2, 1).reshape(6, 36))  # (a, sc)
_LOW_MOMENTS = np.array([_POWER_INDEX[(p, q)] for _, p, q in _LOW])  # moments of the monomials of _LOW
# mean(m_s xi_i xi_j): m_s a monomial of degree <= 2, xi_i, xi_j carrier entries (degree <= 6 in all).
_LOW_XI_XI = _product_spec(_LOW, _XI, _XI)
_M_SPEC = (_LOW_XI_XI[0][0], _LOW_XI_XI[1][0])  # mean(xi_i xi_j): the m_0 = 1 slice


def _from_moments(spec: tuple[np.ndarray, np.ndarray], moments: np.ndarray) -> np.ndarray:
    """(k, ...) per-set means of a carrier product spec, from (k, 28) moments."""
    coef, index = spec
    out = moments.take(index, axis=1)
    out *= coef
    return out


@dataclass(frozen=True)
class SetMoments:
    """Moments of many point sets: all that fits and covariances need besides the points.

    Set ``i`` is centred on its mean ``centre[i]`` (px) and divided by its
    RMS distance from it, ``scale[i]`` (px).  ``moments`` (k, 28): per-set
    means of ``x^p y^q`` of the normalised points, ``(p, q)`` as in
    :data:`MOMENT_POWERS` (p + q <= 6).  ``counts`` (k,): points per set.
    ``valid`` (k,): sets whose points neither coincide nor lie on one line
    (the others carry stand-in matrices and give NaN fits).

    With ``theta = (A, B, C, D, E, F)`` of ``A x^2 + 2B xy + C y^2 + 2D x +
    2E y + F`` and carrier ``xi = (x^2, 2xy, y^2, 2x, 2y, 1)`` (normalised
    coordinates), the derived per-set arrays are ``m`` = mean(xi xi^T),
    ``v0`` = mean(V0[xi]) (``V0[xi] = j1 j1^T + j2 j2^T``, ``j1, j2`` the
    Jacobian columns of ``xi``), ``xbar`` = mean(xi), ``weighted`` (k, 6, 6,
    6) = mean(m_s xi_i xi_j) for the six monomials ``m_s`` of degree <= 2
    (1, x, y, x^2, xy, y^2: every entry of ``V0[xi]`` is a combination of
    them, so this is all the second-order terms of hyper LS and the
    covariances need), and ``t`` / ``t_inv`` (k, 3, 3), pixels to
    normalised coordinates and back.  Derived arrays are computed once and
    carried over by :meth:`take` (all, or the ones named) and :meth:`concat`.
    """

    counts: np.ndarray
    centre: np.ndarray
    scale: np.ndarray
    valid: np.ndarray
    moments: np.ndarray

    def __len__(self) -> int:
        return len(self.counts)

    def take(self, which: np.ndarray, derived: tuple[str, ...] | None = None) -> SetMoments:
        """The moments of the sets ``which`` (indices), in that order.

        The derived arrays already computed are carried over; ``derived``: only these (names of
        :data:`_DERIVED`; the others are computed again if asked for, to the same numbers).
        """
        w = np.asarray(which, dtype=np.intp)
        out = SetMoments(self.counts[w], self.centre[w], self.scale[w], self.valid[w], self.moments[w])
        for name in _DERIVED if derived is None else derived:
            if name in self.__dict__:
                value = self.__dict__[name]
                out.__dict__[name] = tuple(v[w] for v in value) if isinstance(value, tuple) else value[w]
        return out

    @staticmethod
    def concat(parts: list[SetMoments]) -> SetMoments:
        """The sets of ``parts``, one after another."""
        out = SetMoments(*(np.concatenate([getattr(p, name) for p in parts]) for name in
                           ("counts", "centre", "scale", "valid", "moments")))
        for name in _DERIVED:
            if all(name in p.__dict__ for p in parts):
                values = [p.__dict__[name] for p in parts]
                out.__dict__[name] = (tuple(np.concatenate(v) for v in zip(*values))
                                      if isinstance(values[0], tuple) else np.concatenate(values))
        return out

    @cached_property
    def t(self) -> np.ndarray:
        t = np.zeros((len(self), 3, 3))
        t[:, 0, 0] = t[:, 1, 1] = 1 / self.scale
        t[:, :2, 2] = -self.centre / self.scale[:, None]
        t[:, 2, 2] = 1.0
        return t

    @cached_property
    def t_inv(self) -> np.ndarray:
        t_inv = np.zeros((len(self), 3, 3))
        t_inv[:, 0, 0] = t_inv[:, 1, 1] = self.scale
        t_inv[:, :2, 2] = self.centre
        t_inv[:, 2, 2] = 1.0
        return t_inv

    @cached_property
    def m(self) -> np.ndarray:
        m = _from_moments(_M_SPEC, self.moments)  # = weighted[:, 0] (m_0 = 1), without the other five
        m[~self.valid] = _EYE6
        return m

    @cached_property
    def v0(self) -> np.ndarray:
        v0 = (self.moments[:, _LOW_MOMENTS] @ _V0_BY_S).reshape(len(self), 6, 6)
        v0[~self.valid] = _EYE6
        return v0

    @cached_property
    def xbar(self) -> np.ndarray:
        return self.moments[:, _XI_INDEX] * _XI_COEF

    @cached_property
    def weighted(self) -> np.ndarray:
        return _from_moments(_LOW_XI_XI, self.moments)

    @cached_property
    def eigen_ratio(self) -> np.ndarray:
        """(k,) see :func:`scatter_eigen_ratio` (1 for degenerate sets)."""
        return _eigen_ratios(self)

    @cached_property
    def m_eigh(self) -> tuple[np.ndarray, np.ndarray]:
        """Eigenvalues (ascending) and eigenvectors of ``m`` (one LAPACK pass shared by all users)."""
        return np.linalg.eigh(self.m)

    @cached_property
    def whitener(self) -> np.ndarray:
        """(k, 6, 6) ``W`` with ``W^T m W = I`` (on ``m``'s range; see :func:`_gen_eigs`)."""
        lam, u = self.m_eigh
        floor = 1e-13 * np.abs(lam).sum(axis=-1, keepdims=True) + 1e-300
        return u / np.sqrt(np.maximum(lam, floor))[:, None, :]


# Derived (cached) arrays of SetMoments, over the sets: carried over by take and concat.
_DERIVED = ("t", "t_inv", "m", "v0", "xbar", "weighted", "m_eigh", "whitener", "eigen_ratio")


def _batch(pts: np.ndarray, offsets: np.ndarray) -> SetMoments:
    """Moments of the point sets ``pts[offsets[i]:offsets[i+1]]`` (checked input).

    By the compiled kernel when in use (with the sets' eigenvalue ratios), else :func:`_batch_numpy`.
    """
    if _kernel is None:
        return _batch_numpy(pts, offsets)
    centre, scale, valid, moments, ratio = _kernel.set_moments(pts, np.asarray(offsets, dtype=np.int64))
    batch = SetMoments(np.diff(offsets), centre, scale, valid, moments)
    batch.__dict__["eigen_ratio"] = ratio
    return batch


def _batch_numpy(pts: np.ndarray, offsets: np.ndarray) -> SetMoments:
    """Moments of the point sets ``pts[offsets[i]:offsets[i+1]]`` (checked input), in numpy."""
    starts = offsets[:-1]
    counts = np.diff(offsets)
    centre = np.add.reduceat(pts, starts, axis=0) / counts[:, None]
    rel = pts - np.repeat(centre, counts, axis=0)
    rx, ry = rel[:, 0], rel[:, 1]
    scale = np.sqrt(np.add.reduceat(rx * rx + ry * ry, starts) / counts)
    valid = scale > 1e-9 * (1.0 + np.abs(centre).max(axis=1))
    scale = np.where(valid, scale, 1.0)
    n = len(rel)
    xp, yp = np.empty((7, n)), np.empty((7, n))
    xp[0] = yp[0] = 1.0
    inv = np.repeat(1.0 / scale, counts)
    np.multiply(rx, inv, out=xp[1])  # the normalised points
    np.multiply(ry, inv, out=yp[1])
    for i in range(2, 7):
        np.multiply(xp[i - 1], xp[1], out=xp[i])
        np.multiply(yp[i - 1], yp[1], out=yp[i])
    # Block by block (rows p, q = 0..6-p of MOMENT_POWERS): small temporaries
    # stay in the allocator's cache, one (28, n) array would not.
    sums = np.empty((len(MOMENT_POWERS), len(counts)))
    sums[:7] = np.add.reduceat(yp, starts, axis=1)  # p = 0: the powers of y themselves
    row = 7
    for p in range(1, 7):
        sums[row : row + 7 - p] = np.add.reduceat(yp[: 7 - p] * xp[p], starts, axis=1)
        row += 7 - p
    moments = np.ascontiguousarray((sums / counts).T)
    # Collinear sets: the normalised points' 2x2 covariance (trace 1) is singular.
    sxx, sxy, syy = (moments[:, _POWER_INDEX[pq]] for pq in ((2, 0), (1, 1), (0, 2)))
    lam_min = (sxx + syy) / 2 - np.sqrt(((sxx - syy) / 2) ** 2 + sxy**2)
    valid &= lam_min > 1e-10
    return SetMoments(counts, centre, scale, valid, moments)


def _gen_eigs(a: np.ndarray, whitener: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenpairs ``(mu, v)`` of ``a v = mu b v`` for stacks of symmetric ``a``, ``b = m``.

    Solved by whitening with the eigen-decomposition of ``b``
    (:attr:`SetMoments.whitener`; symmetric ``eigh`` only: no LAPACK
    ``gesv``, whose threading dominates a 6x6 call under multi-threaded
    OpenBLAS).  ``b``'s eigenvalues are floored at 1e-13 of
    their sum so that noise-free points (a singular scatter matrix) still
    give the exact conic as the largest ``|mu|``.  Returns (k, 6)
    eigenvalues and (k, 6, 6) eigenvectors (columns).
    """
    mu, y = np.linalg.eigh(whitener.transpose(0, 2, 1) @ a @ whitener)
    return mu, whitener @ y


def _pinv5(m: np.ndarray, eig: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Rank-5 pseudo-inverses of a stack of symmetric 6x6 matrices (drop the smallest).

    ``eig``: ``m``'s eigen-decomposition when already known.
    """
    evals, evecs = np.linalg.eigh(m) if eig is None else eig
    keep = evecs[:, :, 1:]
    floor = 1e-300 + 1e-15 * np.abs(evals[:, -1:])
    return (keep / np.maximum(evals[:, None, 1:], floor[:, None])) @ keep.transpose(0, 2, 1)


def _pinv_off(a: np.ndarray, outer: np.ndarray, proj: np.ndarray) -> np.ndarray:
    """Pseudo-inverses of the stack ``a = P M P`` (``P = I - theta theta^T``, ``outer = theta theta^T``).

    ``a`` is zero along its unit vector ``theta`` and, for a positive
    definite ``M`` on the complement, ``a + theta theta^T`` is positive
    definite with ``a^+ = P (a + theta theta^T)^-1 P``, computed as ``X^T X``
    with ``L X = P`` (``L`` its Cholesky factor; forward substitution):
    the rank-5 pseudo-inverse of :func:`_pinv5` without an eigen
    decomposition (a fifth of the cost for 6x6 stacks).  Where ``M`` is
    (numerically) singular off ``theta`` -- the factorisation fails, or a
    pivot is below 1e-6 of the largest -- the sets get :func:`_pinv5`.
    """
    try:
        low = np.linalg.cholesky(a + outer)
    except np.linalg.LinAlgError:
        return _pinv5(a)
    x = np.empty_like(proj)
    for i in range(6):
        rest = proj[:, i] - (low[:, i : i + 1, :i] @ x[:, :i])[:, 0] if i else proj[:, 0]
        x[:, i] = rest / low[:, i, i : i + 1]
    out = x.transpose(0, 2, 1) @ x
    pivots = np.abs(np.diagonal(low, axis1=1, axis2=2))
    weak = np.nonzero(~(pivots.min(axis=1) > 1e-6 * pivots.max(axis=1)))[0]
    if len(weak):
        out[weak] = _pinv5(a[weak])
    return out


def _pick(vecs: np.ndarray, column: np.ndarray) -> np.ndarray:
    """(k, 6): column ``column[i]`` of ``vecs[i]``."""
    return vecs[np.arange(len(vecs)), :, column]


def _theta_hyper(batch: SetMoments) -> np.ndarray:
    """Kanatani's hyper least squares (non-iterative, bias-corrected).

    ``N = mean(V0 + 2 S[xi e^T]) - mean((xi, M5 xi) V0 + 2 S[V0 M5 xi xi^T]) / n``
    with ``e = (1, 0, 1, 0, 0, 0)`` and ``M5`` the rank-5 pseudo-inverse of
    ``M``; theta is the generalised eigenvector of ``N theta = mu M theta``
    of largest ``|mu|``.  Both means of the second term are contractions
    of ``M5`` with :attr:`SetMoments.weighted`.
    """
    e = np.array([1.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    xe = batch.xbar[:, :, None] * e[None, None, :]
    first = batch.v0 + xe + xe.transpose(0, 2, 1)
    m5 = _pinv5(batch.m, batch.m_eigh)
    weighted = batch.weighted  # mean(m_s xi_i xi_j); V0_ab = sum_s _V0_COEF[a, b, s] m_s
    k = len(m5)
    # mean((xi, M5 xi) V0_ab) = sum_s _V0_COEF[a, b, s] sum_ij M5_ij mean(m_s xi_i xi_j)
    per_s = weighted.reshape(k, 6, 36) @ m5.reshape(k, 36, 1)
    quad = (per_s.reshape(k, 6) @ _V0_BY_S).reshape(k, 6, 6)
    # mean((V0 M5 xi)_a xi_b) = sum_cs _V0_COEF[a, c, s] sum_i M5_ci mean(m_s xi_i xi_b)
    outer = _V0_A_SC @ (m5[:, None] @ weighted).reshape(k, 36, 6)
    second = (quad + outer + outer.transpose(0, 2, 1)) / batch.counts[:, None, None]
    w = batch.whitener
    a = w.transpose(0, 2, 1) @ (first - second) @ w
    mu, y = np.linalg.eigh(a)
    return _pick(w @ y, np.argmax(np.abs(mu), axis=1))


def _theta_taubin(batch: SetMoments) -> np.ndarray:
    """Taubin's fit: normalisation by the mean squared gradient."""
    mu, vecs = _gen_eigs(batch.v0, batch.whitener)
    return _pick(vecs, np.argmax(np.abs(mu), axis=1))


# theta_1^T _C1 theta_1 = A C - B^2 for theta_1 = (A, B, C).
_C1 = np.array([[0.0, 0.0, 0.5], [0.0, -1.0, 0.0], [0.5, 0.0, 0.0]])
_C1_INV = np.array([[0.0, 0.0, 2.0], [0.0, -1.0, 0.0], [2.0, 0.0, 0.0]])


def _reduced(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Halir-Flusser reduction of ``M theta = lambda C theta`` for every set (``m``: (k, 6, 6) scatter matrices).

    With ``theta = (theta_1, theta_2)`` (quadratic, linear+constant parts),
    ``theta_2 = back @ theta_1`` and ``theta_1`` is an eigenvector of
    ``C1^-1 (S1 + S2 back)``.  Returns the (k, 3, 3) eigenvectors (columns;
    columns with complex eigenvalues zeroed), their constraint values
    ``theta_1^T C1 theta_1`` and costs ``theta^T M theta`` (k, 3), and
    ``back`` (k, 3, 3).
    """
    s1, s2, s3 = m[:, :3, :3], m[:, :3, 3:], m[:, 3:, 3:]
    lam3, u3 = np.linalg.eigh(s3)
    lam3 = np.maximum(lam3, 1e-300)
    s3_inv = (u3 / lam3[:, None, :]) @ u3.transpose(0, 2, 1)
    back = -s3_inv @ s2.transpose(0, 2, 1)
    reduced = s1 + s2 @ back
    lam, vecs = np.linalg.eig(_C1_INV @ reduced)
    real = np.abs(lam.imag) <= 1e-9 * np.maximum(1.0, np.abs(lam).max(axis=1, keepdims=True))
    vecs = np.where(real[:, None, :], vecs.real, 0.0)
    constraint = np.einsum("kiv,ij,kjv->kv", vecs, _C1, vecs)
    cost = np.einsum("kiv,kij,kjv->kv", vecs, reduced, vecs)
    return vecs, constraint, cost, back


def _theta_from_reduced(vecs: np.ndarray, back: np.ndarray, column: np.ndarray) -> np.ndarray:
    th1 = vecs[np.arange(len(vecs)), :, column]
    return np.concatenate([th1, np.einsum("kij,kj->ki", back, th1)], axis=1)


def _theta_direct(batch: SetMoments) -> np.ndarray:
    """Halir-Flusser: min sum Q^2 s.t. AC - B^2 = 1 (an ellipse, always)."""
    return _direct_of(batch.m)


def _direct_of(m: np.ndarray) -> np.ndarray:
    """:func:`_theta_direct` of the sets with scatter matrices ``m`` (k, 6, 6): it needs nothing else."""
    vecs, constraint, cost, back = _reduced(m)
    score = np.where(constraint > 0, cost / np.where(constraint > 0, constraint, 1.0), np.inf)
    theta = _theta_from_reduced(vecs, back, np.argmin(score, axis=1))
    theta[~np.isfinite(score).any(axis=1)] = np.nan
    return theta


def _theta_invariant(batch: SetMoments) -> np.ndarray:
    """Min sum Q^2 s.t. |AC - B^2| = 1: the smallest ``cost / |constraint|``."""
    vecs, constraint, cost, back = _reduced(batch.m)
    nonzero = np.abs(constraint) > 1e-300
    score = np.where(nonzero, np.abs(cost) / np.where(nonzero, np.abs(constraint), 1.0), np.inf)
    theta = _theta_from_reduced(vecs, back, np.argmin(score, axis=1))
    theta[~np.isfinite(score).any(axis=1)] = np.nan
    return theta


_BATCH_METHODS: dict[str, Callable[[SetMoments], np.ndarray]] = {
    "hyper": _theta_hyper,
    "taubin": _theta_taubin,
    "direct": _theta_direct,
}


def _eigen_ratios(batch: SetMoments) -> np.ndarray:
    if _kernel is not None:
        return _kernel.eigen_ratios(
            np.asarray(batch.centre, dtype=np.float64), np.asarray(batch.scale, dtype=np.float64),
            np.asarray(batch.valid, dtype=bool), np.asarray(batch.moments, dtype=np.float64),
        )
    return _ratios_of(np.linalg.eigvalsh(_whitened_v0(batch)), batch.valid)  # values only: 40 % cheaper than eigh


def _whitened_v0(batch: SetMoments) -> np.ndarray:
    """``W^T V0 W``: its eigenvalues are the ``mu`` of ``V0 theta = mu M theta`` (1/lambda of the scatter)."""
    w = batch.whitener
    return w.transpose(0, 2, 1) @ batch.v0 @ w


def _ratios_of(mu: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Eigenvalue ratios from the (k, 6) eigenvalues of :func:`_whitened_v0`."""
    mu = np.sort(np.abs(mu), axis=1)[:, ::-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(mu[:, 0] > 0, mu[:, 1] / mu[:, 0], 1.0)  # 1/lambda, descending
    return np.where(valid, np.minimum(ratio, 1.0), 1.0)


def _to_pixels(theta: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised-frame thetas (k, 6) to unit-Frobenius pixel conics ``T^T C_n T``.

    The sign is chosen so that the quadratic part has non-negative trace
    (for an ellipse: ``x^T C x < 0`` inside, as ``conic.ellipse_to_matrix``).
    Failed fits (NaN theta) give NaN matrices.
    """
    mats = t.transpose(0, 2, 1) @ _matrices_of(theta) @ t
    mats = (mats + mats.transpose(0, 2, 1)) / 2
    sign = np.where(mats[:, 0, 0] + mats[:, 1, 1] < 0, -1.0, 1.0)
    flat = mats.reshape(len(mats), -1)
    norm = np.sqrt(np.add.reduce(flat * flat, axis=1))  # np.linalg.norm's arithmetic, without its checks
    with np.errstate(invalid="ignore", divide="ignore"):
        return mats * (sign / norm)[:, None, None]


def _matrices_of(theta: np.ndarray) -> np.ndarray:
    """(k, 3, 3) symmetric matrices of (k, 6) ``theta = (A, B, C, D, E, F)``."""
    return theta[:, _SYMMETRIC].reshape(-1, 3, 3)


_SYMMETRIC = np.array([0, 1, 3, 1, 2, 4, 3, 4, 5])  # theta index of each matrix entry, row-major
_UPPER = np.array([0, 1, 4, 2, 5, 8])  # flat matrix index of A, B, C, D, E, F
_DIST_ENTRIES = np.array([0, 1, 1, 4, 2, 5, 8])  # flat matrix index of A, B, B, C, D, E, F (see _distances)


def _minor_axes(mats: np.ndarray) -> np.ndarray:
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


def _mean_radii(mats: np.ndarray) -> np.ndarray:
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


def _distances(mats: np.ndarray, x0: np.ndarray, counts: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Signed orthogonal distances of points ``x0`` to their conics (see geometric_distances).

    ``mats`` (k, 3, 3); the points come set after set, ``counts[i]`` of them
    belonging to ``mats[i]``.  With ``u = A x + l`` (half the gradient of
    ``q(x) = x^T A x + 2 l^T x + f``) each step moves the foot point to
    ``x0 - u (q + 2 u.(x0 - x)) / (2 |u|^2)``.
    """
    # Per point a, b, b, c, d, e, f: rows 0-1 (a, b) and 2-3 (b, c) multiply x and y in
    # u = (a x + b y + d, b x + c y + e), rows 4-5 are l = (d, e).  Both components of
    # every 2-vector are done in one operation on a (2, n) array, with the same
    # arithmetic, in the same order, as the plain per-component expressions.
    coef = mats.reshape(len(mats), 9)[:, _DIST_ENTRIES].T
    per_point = np.repeat(coef, counts, axis=1)
    ab, bc, de, f = per_point[0:2], per_point[2:4], per_point[4:6], per_point[6]
    p0 = np.ascontiguousarray(np.asarray(x0).T)  # (2, n): x, y
    px, py = p0[0], p0[1]
    u = ab * px
    t2 = bc * py
    u += t2
    u += de  # (a x + b y + d, b x + c y + e)
    np.add(u, de, out=t2)
    t2 *= p0
    q0 = t2[0] + t2[1]
    q0 += f  # x (ux + d) + y (uy + e) + f
    n = len(px)
    den, t = np.empty(n), np.empty(n)
    xy, step = np.empty((2, n)), np.empty(n)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for it in range(iterations):
            if it:
                np.multiply(ab, xy[0], out=u)
                np.multiply(bc, xy[1], out=t2)
                u += t2
                u += de
                # step = (q + 2 (ux (px - x) + uy (py - y))) / (2 |u|^2), q at (x, y)
                np.add(u, de, out=t2)
                t2 *= xy
                np.add(t2[0], t2[1], out=step)
                step += f
                np.subtract(p0, xy, out=t2)
                t2 *= u
                np.add(t2[0], t2[1], out=t)
                t *= 2
                step += t
            else:  # from x0 itself: the step is q / (2 |u|^2)
                step[:] = q0
            np.multiply(u, u, out=t2)
            np.add(t2[0], t2[1], out=den)
            den *= 2
            np.maximum(den, 1e-250, out=den)
            step /= den
            np.multiply(u, step, out=xy)
            np.subtract(p0, xy, out=xy)
    xy -= p0
    dist = np.hypot(xy[0], xy[1], out=den)
    # Positive outside: x^T C x there has the sign of the quadratic part's trace.
    np.negative(dist, out=dist, where=(q0 >= 0) != (ab[0] + bc[1] >= 0))
    return dist


def _covariances(mats: np.ndarray, batch: SetMoments, sigma2: np.ndarray) -> np.ndarray:
    """(k, 6, 6) covariances of the pixel coefficient vectors (see coefficient_covariance)."""
    t, t_inv = batch.t, batch.t_inv
    c_n = t_inv.transpose(0, 2, 1) @ mats @ t_inv  # conic in normalised coordinates
    theta = np.stack([c_n[:, 0, 0], c_n[:, 0, 1], c_n[:, 1, 1], c_n[:, 0, 2], c_n[:, 1, 2], c_n[:, 2, 2]], axis=1)
    theta /= np.sqrt(np.add.reduce(theta * theta, axis=1, keepdims=True))  # np.linalg.norm's arithmetic
    outer = theta[:, :, None] * theta[:, None, :]
    proj = _EYE6 - outer
    m5 = _pinv_off(proj @ batch.m @ proj, outer, proj)
    # mean(w_a xi_a xi_a^T) with w_a = (theta, V0[xi_a] theta) = sum_s W_s m_s.
    w_s = np.einsum("ka,abs,kb->ks", theta, _V0_COEF, theta)
    meat = np.einsum("ks,ksij->kij", w_s, batch.weighted)
    v_theta = (sigma2 / batch.scale**2 / batch.counts)[:, None, None] * (m5 @ meat @ m5)
    # Linear map theta (normalised) -> raw pixel coefficients: column i is the image of basis vector i.
    basis = t.transpose(0, 2, 1)[:, None] @ _BASIS_MATRICES[None] @ t[:, None]
    lin = _coeffs_raw(basis.reshape(-1, 3, 3)).reshape(len(mats), 6, 6).transpose(0, 2, 1)
    c_raw = np.einsum("kij,kj->ki", lin, theta)
    weight = np.array([1.0, 0.5, 1.0, 0.5, 0.5, 1.0])  # ||C||_F^2 = c^T W c
    norm = np.sqrt(np.einsum("ki,ki->k", c_raw, weight * c_raw))
    g = c_raw / norm[:, None]
    jac_norm = (_EYE6 - g[:, :, None] * (weight * g)[:, None, :]) / norm[:, None, None]
    full = jac_norm @ lin
    cov = full @ v_theta @ full.transpose(0, 2, 1)
    return (cov + cov.transpose(0, 2, 1)) / 2


def _coeffs_raw(mats: np.ndarray) -> np.ndarray:
    """(k, 6) ``(a, b, c, d, e, f)`` of a stack of matrices."""
    return mats.reshape(len(mats), 9)[:, _UPPER] * np.array([1.0, 2.0, 1.0, 2.0, 2.0, 1.0])


_BASIS_MATRICES = _matrices_of(np.eye(6))  # (6, 3, 3): the conic of each unit theta


def _set_points(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Indices of the points of the sets starting at ``starts`` with ``counts`` points, set after set."""
    firsts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return np.arange(int(counts.sum())) + np.repeat(starts - firsts, counts)


def _finish(
    pts: np.ndarray, batch: SetMoments, mats: np.ndarray, methods: np.ndarray, covariance: bool,
    screen: FitParams | None = None, minor: np.ndarray | None = None, thin: FitParams | None = None,
) -> ConicFits:
    """Residuals, eigenvalue ratios and (optionally) covariances of fitted conics.

    With ``screen``, residuals are computed only for the sets that pass the
    eigenvalue-ratio and minor-axis parts of its exactness test (NaN rms
    for the others).  ``minor``: the matrices' minor axes, if known.
    ``thin``: measure how far the points go round the ellipses with a
    semi-minor axis below its ``thin_minor_axis`` (see :class:`ConicFits`),
    of the sets that pass the screen; with ``screen``, thin ellipses whose points do not
    go round them get no residual either.
    """
    return _finish_groups([(pts, batch, mats, methods, covariance, screen, minor, thin)])[0]


def _finish_groups(groups: list[tuple]) -> list[ConicFits]:
    """:func:`_finish` of several groups of fits (its arguments, one tuple per group), one residual pass for all.

    The residuals are per point and summed per set, so each group gets the
    numbers it would get alone.
    """
    staged = []
    for pts, batch, mats, methods, covariance, screen, minor, thin in groups:
        ok = batch.valid & np.all(np.isfinite(mats.reshape(len(mats), -1)), axis=1)
        mats = np.where(ok[:, None, None], mats, np.nan)
        if minor is not None:
            minor = np.where(ok, minor, np.nan)
        elif screen is not None or thin is not None:
            minor = _minor_axes(mats)
        # (else, as for invariant fits, the minor axes are left to ConicFits.minor_axes, on demand)
        ratio = batch.eigen_ratio
        todo = ok
        if screen is not None:
            todo = ok & (ratio <= screen.max_eigen_ratio) & (np.isnan(minor) | (minor >= screen.min_minor_axis))
        reach = sectors = None
        if thin is not None:
            # Measured first: a thin ellipse whose points do not go round it is not exact whatever its residual.
            reach, sectors = _thin_coverage(
                mats, pts, batch.counts, np.nonzero(todo & (minor < thin.thin_minor_axis))[0], thin.thin_end_reach
            )
            if screen is not None:
                todo &= ~(minor < screen.thin_minor_axis) | (
                    (reach >= screen.thin_end_reach) & (sectors >= screen.thin_sectors)
                )
        sel = np.nonzero(todo)[0]
        if len(sel) == len(mats):
            sel_mats, sel_pts = mats, pts
        else:
            starts = np.concatenate([[0], np.cumsum(batch.counts)[:-1]])
            sel_mats, sel_pts = mats[sel], pts.take(_set_points(starts[sel], batch.counts[sel]), axis=0)
        staged.append((batch, mats, methods, covariance, minor, ratio, reach, sectors, ok, sel, sel_mats, sel_pts, screen))
    counts = np.concatenate([st[0].counts[st[9]] for st in staged])
    rms_all = np.zeros(0)
    if len(counts):
        if len(staged) == 1:
            d = _distances(staged[0][10], staged[0][11], counts)
        else:
            d = _distances(np.concatenate([st[10] for st in staged]), np.concatenate([st[11] for st in staged]), counts)
        rms_all = np.sqrt(np.add.reduceat(d * d, np.concatenate([[0], np.cumsum(counts)[:-1]])) / counts)
    out = []
    start = 0
    for batch, mats, methods, covariance, minor, ratio, reach, sectors, ok, sel, _m, _p, screen in staged:
        rms = np.where(ok, np.nan, np.inf)
        if screen is not None:  # not fitted (see _conic_group): skipped, not failed
            rms[batch.valid & ~(ratio <= screen.max_eigen_ratio)] = np.nan
        rms[sel] = rms_all[start : start + len(sel)]
        start += len(sel)
        cov = moment_covariances(mats, batch, rms) if covariance else None
        fits = ConicFits(mats, methods, rms, batch.counts.copy(), ratio, cov, batch, reach, sectors)
        if minor is not None:
            fits.__dict__["minor_axes"] = minor  # the cached property, already known
        out.append(fits)
    return out


_SECTORS = 12  # parametric-angle sectors of a thin ellipse (30 degrees each)


def _thin_coverage(
    mats: np.ndarray, pts: np.ndarray, counts: np.ndarray, sel: np.ndarray, min_reach: float
) -> tuple[np.ndarray, np.ndarray]:
    """``end_reach`` and ``sectors`` (see :class:`ConicFits`) of the ellipse sets ``sel``; NaN, -1 elsewhere.

    Sectors are counted only for the sets reaching ``min_reach`` (-1 for the others).
    """
    reach = np.full(len(mats), np.nan)
    sectors = np.full(len(mats), -1, dtype=np.int64)
    if len(sel) == 0:
        return reach, sectors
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
    p = pts.take(_set_points(starts, sub), axis=0)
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
        return reach, sectors
    pick = far[owner]
    angle = np.arctan2(v[pick], u[pick])
    sector = np.clip(((angle + np.pi) * (_SECTORS / (2 * np.pi))).astype(np.intp), 0, _SECTORS - 1)
    hit = np.zeros((len(sel), _SECTORS), dtype=bool)
    hit[owner[pick], sector] = True
    sectors[sel[far]] = hit[far].sum(axis=1)
    return reach, sectors


def _single(fits: ConicFits, pts: np.ndarray) -> ConicFit:
    if not fits.valid[0]:
        _raise_degenerate(pts)
    return fits[0]


def _raise_degenerate(pts: np.ndarray) -> None:
    if np.allclose(pts, pts.mean(axis=0)):
        raise GeometryError("all points coincide; no conic can be fitted")
    raise GeometryError("points are collinear; no conic can be fitted")


# --------------------------------------------------------------------------
# Single point-set methods for fit_matrix (numpy methods share the batch code).


def _single_method(method: Callable[[SetMoments], np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    def fit(pts: np.ndarray) -> np.ndarray:
        batch = _batch(pts, np.array([0, len(pts)]))
        if not batch.valid[0]:
            _raise_degenerate(pts)
        mat = _to_pixels(method(batch), batch.t)[0]
        if not np.all(np.isfinite(mat)):
            raise GeometryError("conic fit found no solution")
        return mat

    fit.__doc__ = method.__doc__
    return fit


def _fit_ams(pts: np.ndarray) -> np.ndarray:
    return _rotated_rect_to_matrix(cv2.fitEllipseAMS(pts.astype(np.float32).reshape(-1, 1, 2)))


def _fit_direct_cv(pts: np.ndarray) -> np.ndarray:
    return _rotated_rect_to_matrix(cv2.fitEllipseDirect(pts.astype(np.float32).reshape(-1, 1, 2)))


def _rotated_rect_to_matrix(rect: tuple) -> np.ndarray:
    """Conic matrix of an OpenCV RotatedRect ``((cx, cy), (w, h), angle_deg)``."""
    (cx, cy), (w, h), angle = rect
    if not (np.isfinite(w) and np.isfinite(h) and w > 0 and h > 0):
        raise GeometryError(f"ellipse fit failed (axes {w}, {h})")
    return ellipse_to_matrix(Ellipse(float(cx), float(cy), w / 2.0, h / 2.0, math.radians(angle)))


#: Fitting methods by name: ``f(points (n, 2) px) -> conic matrix (unit Frobenius, px)``.
FIT_METHODS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "hyper": _single_method(_theta_hyper),
    "taubin": _single_method(_theta_taubin),
    "ams": _fit_ams,
    "direct": _single_method(_theta_direct),
    "direct_cv": _fit_direct_cv,
    "invariant": _single_method(_theta_invariant),
}


def _check_points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"points must have shape (n, 2), got {pts.shape}")
    if len(pts) < 5:
        raise InputError(f"a conic needs at least 5 points, got {len(pts)}")
    if not np.all(np.isfinite(pts)):
        raise InputError("points have NaN or infinite coordinates")
    return pts


def _check_batch(points: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"points must have shape (n, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InputError("points have NaN or infinite coordinates")
    off = np.asarray(offsets, dtype=np.int64)
    if off.ndim != 1 or len(off) < 2 or off[0] != 0 or off[-1] != len(pts):
        raise InputError(f"offsets must run from 0 to {len(pts)} (one more entry than point sets), got {off[:3]}...")
    counts = np.diff(off)
    if np.any(counts < 5):
        raise InputError(f"each point set needs at least 5 points, got {int(counts.min())}")
    return pts, off
