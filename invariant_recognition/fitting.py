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

Choice, with numbers (``bench/bench_detection.py --fits``: 200 trials per
cell, ellipse a = 60, b = 30 px, ~1 point per px of arc; median centre
error px / mean bias of the semi-minor axis px):

    arc  noise | hyper            taubin           cv2 AMS*         Halir-Flusser
    360  1.0   | 0.103 / +0.004   0.103 / +0.025   0.103 / +0.115   0.103 / +0.074
    270  1.0   | 0.175 / -0.003   0.175 / +0.017   0.166 / +0.098   0.176 / +0.054
    180  1.0   | 1.10  / +0.099   1.08  / +0.137   1.08  / +0.144   3.32  / -1.059
    180  0.3   | 0.323 / +0.010   0.325 / +0.013   0.325 / +0.022   0.482 / -0.114
     90  0.3   | 8.39  / +3.2     8.56  / +6.6     8.57  / +6.5     22.8  / -12.6
     60  0.1   | 17.3 (6 % not ellipses; 0 % with the fallback)     31.5

    (* above ~100 points OpenCV 4.10's AMS is cv2.fitEllipse, see below.)

Hyper LS has the smallest axis bias everywhere and the smallest or equal
centre error from 90 deg of arc up; Halir-Flusser is two to three times
worse on half ellipses.  Arcs of 60 deg or less do not determine an ellipse
of this size at any noise level for any method (errors of tens of px); the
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
next-best one.

Invariant fitting (§III-B, Theorem 1): :func:`fit_invariant` minimises the
algebraic distance ``sum Q(x_i)^2`` subject to ``|det Q_2| = 1`` where
``Q_2`` is the 2x2 quadratic part -- an affine invariant of degree 2 and
weight 2, so the fit commutes with affine changes of frame.  General curves
(not exact conics) are represented by this fit.

Batches: :func:`fit_conics`, :func:`fit_invariants` and
:func:`coefficient_covariances` fit all curves of a frame in one vectorised
pass (per-set sums via ``np.add.reduceat`` over moments ``x^p y^q``, stacked
6x6 eigen-solvers); :func:`fit_conic` and friends are the one-set case of
the same code, so both give the same numbers.

Points are ``(x, y)`` pixels; conics are 3x3 symmetric matrices (see
:mod:`.conic`) returned at unit Frobenius norm, with the sign that makes
the quadratic part's trace non-negative (negative inside an ellipse).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from .conic import Ellipse, ellipse_to_matrix
from .errors import GeometryError, InputError

__all__ = [
    "FIT_METHODS",
    "FitParams",
    "ConicFit",
    "ConicFits",
    "fit_conic",
    "fit_conics",
    "fit_invariant",
    "fit_invariants",
    "fit_matrix",
    "geometric_distances",
    "coefficient_covariance",
    "coefficient_covariances",
    "scatter_eigen_ratio",
    "is_exact",
]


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
    an exact conic (the outline of a thick straight stroke fits a
    needle-thin ellipse closely).
    """

    method: str = "hyper"
    ellipse_fallback: bool = True
    exact_rms: float = 0.35
    max_eigen_ratio: float = 0.05
    min_minor_axis: float = 3.0

    def __post_init__(self) -> None:
        if self.method not in _BATCH_METHODS:
            raise InputError(f"unknown fit method {self.method!r}; known: {sorted(_BATCH_METHODS)}")
        if not (self.exact_rms > 0 and math.isfinite(self.exact_rms)):
            raise InputError(f"exact_rms must be a positive number of px, got {self.exact_rms}")
        if not (0 < self.max_eigen_ratio <= 1):
            raise InputError(f"max_eigen_ratio must be in (0, 1], got {self.max_eigen_ratio}")


@dataclass(frozen=True)
class ConicFit:
    """One fitted conic.

    ``matrix``: (3, 3) symmetric, unit Frobenius norm, in the points' pixel
    frame.  ``method``: the method that produced it.  ``rms``: geometric RMS
    residual, px.  ``support``: number of points fitted.  ``eigen_ratio``:
    see :func:`scatter_eigen_ratio`.  ``covariance``: (6, 6) covariance of
    ``conic_to_coefficients(matrix)`` (None when not asked for).
    """

    matrix: np.ndarray
    method: str
    rms: float
    support: int
    eigen_ratio: float
    covariance: np.ndarray | None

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
    ``eigen_ratio`` 1.
    """

    matrices: np.ndarray
    methods: np.ndarray
    rms: np.ndarray
    support: np.ndarray
    eigen_ratio: np.ndarray
    covariance: np.ndarray | None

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
        )

    @property
    def valid(self) -> np.ndarray:
        """(k,) True where the fit succeeded."""
        return np.isfinite(self.rms)

    def exact(self, params: FitParams | None = None) -> np.ndarray:
        """(k,) the exactness test of :func:`is_exact` for every fit."""
        params = FitParams() if params is None else params
        minor = _minor_axes(self.matrices)
        good = (self.rms <= params.exact_rms) & (self.eigen_ratio <= params.max_eigen_ratio)
        # An exact hyperbola or parabola (only without ellipse_fallback) has no minor axis.
        return good & (np.isnan(minor) | (minor >= params.min_minor_axis))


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
    points: np.ndarray, offsets: np.ndarray, params: FitParams | None = None, covariance: bool = True
) -> ConicFits:
    """Fit one conic to each of many point sets, vectorised over the sets.

    ``points``: (n, 2) px, set ``i`` being ``points[offsets[i]:offsets[i+1]]``
    (each with at least 5 points).  The same numbers as :func:`fit_conic`
    on each set, at a fraction of the cost per set.
    """
    params = FitParams() if params is None else params
    pts, offsets = _check_batch(points, offsets)
    batch = _batch(pts, offsets)
    theta = _BATCH_METHODS[params.method](batch)
    mats = _to_pixels(theta, batch.t)
    methods = np.full(len(mats), params.method, dtype=object)
    if params.ellipse_fallback:
        redo = np.nonzero(np.isnan(_minor_axes(mats)) & batch.valid)[0]
        if len(redo):
            sub = _subset(batch, redo)
            mats[redo] = _to_pixels(_theta_direct(sub), sub.t)
            methods[redo] = "direct"
    return _finish(pts, batch, mats, methods, covariance)


def fit_invariant(points: np.ndarray, covariance: bool = True) -> ConicFit:
    """Affine-invariant conic fit (Theorem 1) to (n, 2) pixel ``points``.

    Minimises ``sum Q(x_i)^2`` subject to ``|a c - b^2 / 4| = 1`` (``a, b,
    c`` the quadratic coefficients), taking the generalised eigenvector of
    smallest ``|eigenvalue|``.  If the points are mapped by ``x -> A x + t``
    the fit is mapped the same way (up to scale), to rounding error.
    """
    pts = _check_points(points)
    return _single(fit_invariants(pts, np.array([0, len(pts)]), covariance), pts)


def fit_invariants(points: np.ndarray, offsets: np.ndarray, covariance: bool = True) -> ConicFits:
    """:func:`fit_invariant` of many point sets at once (layout as :func:`fit_conics`)."""
    pts, offsets = _check_batch(points, offsets)
    batch = _batch(pts, offsets)
    mats = _to_pixels(_theta_invariant(batch), batch.t)
    return _finish(pts, batch, mats, np.full(len(mats), "invariant", dtype=object), covariance)


def is_exact(fit: ConicFit, params: FitParams | None = None) -> bool:
    """The paper's exactness test: small residual and a clear eigenvalue gap.

    Also requires a semi-minor axis of at least ``params.min_minor_axis``
    px when the conic is an ellipse.
    """
    params = FitParams() if params is None else params
    if not (fit.rms <= params.exact_rms and fit.eigen_ratio <= params.max_eigen_ratio):
        return False
    minor = _minor_axes(np.asarray(fit.matrix, dtype=float)[None])[0]
    return bool(np.isnan(minor) or minor >= params.min_minor_axis)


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
    return _distances(mat[None], x0, np.zeros(len(x0), dtype=np.intp), iterations)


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
    n = batch.counts
    if rms is None:
        d = _distances(mats, pts, batch.seg)
        sigma2 = np.add.reduceat(d * d, batch.starts) / np.maximum(n - 5, 1)
    else:
        sigma2 = np.asarray(rms, dtype=float) ** 2 * n / np.maximum(n - 5, 1)
    out = np.full((len(mats), 6, 6), np.nan)
    sel = np.nonzero(batch.valid)[0]
    if len(sel):
        sub = batch if len(sel) == len(mats) else _subset(batch, sel)
        out[sel] = _covariances(mats[sel], sub, sigma2[sel])
    return out


# --------------------------------------------------------------------------
# Batched carriers: every per-set quantity is an array over the k sets.


# Carrier vectors as monomials: column i of a vector is coef * x^p y^q.
# xi = (x^2, 2xy, y^2, 2x, 2y, 1); the Jacobian columns j1 = d xi / dx and
# j2 = d xi / dy.  Outer products of two of them are then fixed linear
# combinations of the moments sum w x^p y^q (p + q <= 4), so per-set sums
# need 15 moment columns per point instead of 36 products.
_XI = ((1, 2, 0), (2, 1, 1), (1, 0, 2), (2, 1, 0), (2, 0, 1), (1, 0, 0))
_J1 = ((2, 1, 0), (2, 0, 1), (0, 0, 0), (2, 0, 0), (0, 0, 0), (0, 0, 0))
_J2 = ((0, 0, 0), (2, 1, 0), (2, 0, 1), (0, 0, 0), (2, 0, 0), (0, 0, 0))
_POWERS = [(p, q) for p in range(5) for q in range(5 - p)]
_POWER_INDEX = {pq: i for i, pq in enumerate(_POWERS)}


def _outer_spec(a: tuple, b: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients and moment indices of the 6x6 outer product of two carrier specs."""
    coef = np.array([[ca * cb for cb, _, _ in b] for ca, _, _ in a], dtype=float)
    index = np.array([[_POWER_INDEX[(pa + pb, qa + qb)] for _, pb, qb in b] for _, pa, qa in a])
    return coef, index


_XI_XI = _outer_spec(_XI, _XI)
_J1_J1 = _outer_spec(_J1, _J1)
_J2_J2 = _outer_spec(_J2, _J2)
_J1_XI = _outer_spec(_J1, _XI)
_J2_XI = _outer_spec(_J2, _XI)


@dataclass(frozen=True)
class _Batch:
    """Carrier vectors of normalised point sets, computed once.

    Each set is centred on its mean and divided by its RMS distance from it
    (``scale``, px); ``t`` (k, 3, 3) maps pixels to normalised coordinates,
    ``t_inv`` back.  With ``f0 = 1``: ``xi = (x^2, 2xy, y^2, 2x, 2y, 1)``
    for ``theta = (A, B, C, D, E, F)`` of ``A x^2 + 2B xy + C y^2 + 2D x +
    2E y + F``.  The 6x2 Jacobian of ``xi_a`` in ``(x, y)`` has columns
    ``j1`` and ``j2``, so ``V0[xi_a] = j1 j1^T + j2 j2^T``.  ``mono``: (15, n)
    the monomials ``x^p y^q`` (p + q <= 4) of each point, one per row; ``m``, ``v0``: per-set
    means of ``xi xi^T`` and ``V0[xi]``; ``xbar``: mean xi.  ``seg``: set
    index of each point; ``valid``: sets whose points neither coincide nor
    lie on one line (others carry stand-in matrices).
    """

    seg: np.ndarray
    starts: np.ndarray
    counts: np.ndarray
    x: np.ndarray
    y: np.ndarray
    xi: np.ndarray
    mono: np.ndarray
    m: np.ndarray
    v0: np.ndarray
    xbar: np.ndarray
    t: np.ndarray
    t_inv: np.ndarray
    scale: np.ndarray
    valid: np.ndarray

    def mean(self, per_point: np.ndarray) -> np.ndarray:
        """Per-set mean of a per-point array (first axis)."""
        total = np.add.reduceat(per_point, self.starts, axis=0)
        return total / self.counts.reshape((-1,) + (1,) * (per_point.ndim - 1))

    def moments(self, weights: np.ndarray | None = None) -> np.ndarray:
        """(k, 15) per-set means of ``w x^p y^q``."""
        terms = self.mono if weights is None else self.mono * weights[None, :]
        return (np.add.reduceat(terms, self.starts, axis=1) / self.counts).T

    @staticmethod
    def outer(spec: tuple[np.ndarray, np.ndarray], moments: np.ndarray) -> np.ndarray:
        """(k, 6, 6) per-set mean outer product of two carrier specs, from moments."""
        coef, index = spec
        return coef[None] * moments[:, index]

    def v0_mean(self, weights: np.ndarray | None = None) -> np.ndarray:
        """Per-set ``mean(w_a V0[xi_a])``."""
        mom = self.moments(weights)
        return self.outer(_J1_J1, mom) + self.outer(_J2_J2, mom)

    def jac_t(self, v: np.ndarray) -> np.ndarray:
        """(n, 2) rows ``J_a^T v_a`` for (n, 6) ``v``."""
        x, y = self.x, self.y
        return np.column_stack([2 * (x * v[:, 0] + y * v[:, 1] + v[:, 3]), 2 * (x * v[:, 1] + y * v[:, 2] + v[:, 4])])


def _batch(pts: np.ndarray, offsets: np.ndarray) -> _Batch:
    starts = offsets[:-1]
    counts = np.diff(offsets)
    seg = np.repeat(np.arange(len(counts)), counts)
    centre = np.add.reduceat(pts, starts, axis=0) / counts[:, None]
    rel = pts - centre[seg]
    scale = np.sqrt(np.add.reduceat(np.einsum("ij,ij->i", rel, rel), starts) / counts)
    valid = scale > 1e-9 * (1.0 + np.abs(centre).max(axis=1))
    scale = np.where(valid, scale, 1.0)
    x, y = rel[:, 0] / scale[seg], rel[:, 1] / scale[seg]
    n = len(x)
    xp, yp = np.empty((5, n)), np.empty((5, n))
    xp[0] = yp[0] = 1.0
    for i in range(1, 5):
        np.multiply(xp[i - 1], x, out=xp[i])
        np.multiply(yp[i - 1], y, out=yp[i])
    mono = np.empty((len(_POWERS), n))  # row-major: one monomial per row
    for i, (p, q) in enumerate(_POWERS):
        np.multiply(xp[p], yp[q], out=mono[i])
    rows = [_POWER_INDEX[(p, q)] for _, p, q in _XI]
    xi = np.ascontiguousarray((mono[rows] * np.array([c for c, _, _ in _XI], dtype=float)[:, None]).T)
    k = len(counts)
    t = np.zeros((k, 3, 3))
    t[:, 0, 0] = t[:, 1, 1] = 1 / scale
    t[:, :2, 2] = -centre / scale[:, None]
    t[:, 2, 2] = 1.0
    t_inv = np.zeros((k, 3, 3))
    t_inv[:, 0, 0] = t_inv[:, 1, 1] = scale
    t_inv[:, :2, 2] = centre
    t_inv[:, 2, 2] = 1.0
    total = (np.add.reduceat(mono, starts, axis=1) / counts).T
    m = _Batch.outer(_XI_XI, total)
    v0 = _Batch.outer(_J1_J1, total) + _Batch.outer(_J2_J2, total)
    xbar = np.stack([total[:, _POWER_INDEX[(p, q)]] * c for c, p, q in _XI], axis=1)
    # Collinear sets: the normalised points' 2x2 covariance (trace 1) is singular.
    sxx, sxy, syy = total[:, _POWER_INDEX[(2, 0)]], total[:, _POWER_INDEX[(1, 1)]], total[:, _POWER_INDEX[(0, 2)]]
    lam_min = (sxx + syy) / 2 - np.sqrt(((sxx - syy) / 2) ** 2 + sxy**2)
    valid &= lam_min > 1e-10
    # Degenerate sets get harmless stand-ins; their results are discarded.
    m[~valid] = np.eye(6)
    v0[~valid] = np.eye(6)
    return _Batch(seg, starts, counts, x, y, xi, mono, m, v0, xbar, t, t_inv, scale, valid)


def _subset(batch: _Batch, sets: np.ndarray) -> _Batch:
    """The batch restricted to ``sets`` (indices), points regathered."""
    idx = np.concatenate([np.arange(batch.starts[s], batch.starts[s] + batch.counts[s]) for s in sets])
    counts = batch.counts[sets]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return _Batch(
        np.repeat(np.arange(len(sets)), counts), starts, counts, batch.x[idx], batch.y[idx],
        batch.xi[idx], batch.mono[:, idx], batch.m[sets], batch.v0[sets], batch.xbar[sets],
        batch.t[sets], batch.t_inv[sets], batch.scale[sets], batch.valid[sets],
    )


def _gen_eigs(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenpairs ``(mu, v)`` of ``a v = mu b v`` for stacks of symmetric ``a`` and PSD ``b``.

    Solved by whitening with the eigen-decomposition of ``b`` (symmetric
    ``eigh`` only: no LAPACK ``gesv``, whose threading costs ~0.5 ms per
    6x6 call under multi-threaded OpenBLAS).  ``b``'s eigenvalues are
    floored at 1e-13 of their sum so that noise-free points (a singular
    scatter matrix) still give the exact conic as the largest ``|mu|``.
    Returns (k, 6) eigenvalues and (k, 6, 6) eigenvectors (columns).
    """
    lam, u = np.linalg.eigh(b)
    floor = 1e-13 * np.abs(lam).sum(axis=-1, keepdims=True) + 1e-300
    w = u / np.sqrt(np.maximum(lam, floor))[:, None, :]
    mu, y = np.linalg.eigh(np.transpose(w, (0, 2, 1)) @ a @ w)
    return mu, w @ y


def _pinv5(m: np.ndarray) -> np.ndarray:
    """Rank-5 pseudo-inverses of a stack of symmetric 6x6 matrices (drop the smallest)."""
    evals, evecs = np.linalg.eigh(m)
    keep = evecs[:, :, 1:]
    floor = 1e-300 + 1e-15 * np.abs(evals[:, -1:])
    return (keep / np.maximum(evals[:, None, 1:], floor[:, None])) @ np.transpose(keep, (0, 2, 1))


def _pick(vecs: np.ndarray, column: np.ndarray) -> np.ndarray:
    """(k, 6): column ``column[i]`` of ``vecs[i]``."""
    return vecs[np.arange(len(vecs)), :, column]


def _theta_hyper(batch: _Batch) -> np.ndarray:
    """Kanatani's hyper least squares (non-iterative, bias-corrected).

    ``N = mean(V0 + 2 S[xi e^T]) - mean((xi, M5 xi) V0 + 2 S[V0 M5 xi xi^T]) / n``
    with ``e = (1, 0, 1, 0, 0, 0)`` and ``M5`` the rank-5 pseudo-inverse of
    ``M``; theta is the generalised eigenvector of ``N theta = mu M theta``
    of largest ``|mu|``.
    """
    e = np.array([1.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    xe = batch.xbar[:, :, None] * e[None, None, :]
    first = batch.v0 + xe + np.transpose(xe, (0, 2, 1))
    m5 = _pinv5(batch.m)
    mx = np.empty_like(batch.xi)  # rows: M5 xi_a (sets are contiguous)
    for k, (start, count) in enumerate(zip(batch.starts, batch.counts)):
        mx[start : start + count] = batch.xi[start : start + count] @ m5[k]
    quad = np.einsum("ij,ij->i", batch.xi, mx)
    # mean(V0[xi_a] M5 xi_a xi_a^T) = mean(u0 j1 xi^T + u1 j2 xi^T), u = J^T M5 xi.
    u = batch.jac_t(mx)
    outer = batch.outer(_J1_XI, batch.moments(u[:, 0])) + batch.outer(_J2_XI, batch.moments(u[:, 1]))
    second = (batch.v0_mean(quad) + outer + np.transpose(outer, (0, 2, 1))) / batch.counts[:, None, None]
    mu, vecs = _gen_eigs(first - second, batch.m)
    return _pick(vecs, np.argmax(np.abs(mu), axis=1))


def _theta_taubin(batch: _Batch) -> np.ndarray:
    """Taubin's fit: normalisation by the mean squared gradient."""
    mu, vecs = _gen_eigs(batch.v0, batch.m)
    return _pick(vecs, np.argmax(np.abs(mu), axis=1))


# theta_1^T _C1 theta_1 = A C - B^2 for theta_1 = (A, B, C).
_C1 = np.array([[0.0, 0.0, 0.5], [0.0, -1.0, 0.0], [0.5, 0.0, 0.0]])
_C1_INV = np.array([[0.0, 0.0, 2.0], [0.0, -1.0, 0.0], [2.0, 0.0, 0.0]])


def _reduced(batch: _Batch) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Halir-Flusser reduction of ``M theta = lambda C theta`` for every set.

    With ``theta = (theta_1, theta_2)`` (quadratic, linear+constant parts),
    ``theta_2 = back @ theta_1`` and ``theta_1`` is an eigenvector of
    ``C1^-1 (S1 + S2 back)``.  Returns the (k, 3, 3) eigenvectors (columns;
    columns with complex eigenvalues zeroed), their constraint values
    ``theta_1^T C1 theta_1`` and costs ``theta^T M theta`` (k, 3), and
    ``back`` (k, 3, 3).
    """
    s1, s2, s3 = batch.m[:, :3, :3], batch.m[:, :3, 3:], batch.m[:, 3:, 3:]
    lam3, u3 = np.linalg.eigh(s3)
    lam3 = np.maximum(lam3, 1e-300)
    s3_inv = (u3 / lam3[:, None, :]) @ np.transpose(u3, (0, 2, 1))
    back = -s3_inv @ np.transpose(s2, (0, 2, 1))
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


def _theta_direct(batch: _Batch) -> np.ndarray:
    """Halir-Flusser: min sum Q^2 s.t. AC - B^2 = 1 (an ellipse, always)."""
    vecs, constraint, cost, back = _reduced(batch)
    score = np.where(constraint > 0, cost / np.where(constraint > 0, constraint, 1.0), np.inf)
    theta = _theta_from_reduced(vecs, back, np.argmin(score, axis=1))
    theta[~np.isfinite(score).any(axis=1)] = np.nan
    return theta


def _theta_invariant(batch: _Batch) -> np.ndarray:
    """Min sum Q^2 s.t. |AC - B^2| = 1: the smallest ``cost / |constraint|``."""
    vecs, constraint, cost, back = _reduced(batch)
    nonzero = np.abs(constraint) > 1e-300
    score = np.where(nonzero, np.abs(cost) / np.where(nonzero, np.abs(constraint), 1.0), np.inf)
    theta = _theta_from_reduced(vecs, back, np.argmin(score, axis=1))
    theta[~np.isfinite(score).any(axis=1)] = np.nan
    return theta


_BATCH_METHODS: dict[str, Callable[[_Batch], np.ndarray]] = {
    "hyper": _theta_hyper,
    "taubin": _theta_taubin,
    "direct": _theta_direct,
}


def _eigen_ratios(batch: _Batch) -> np.ndarray:
    mu = np.sort(np.abs(_gen_eigs(batch.v0, batch.m)[0]), axis=1)[:, ::-1]  # 1/lambda, descending
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(mu[:, 0] > 0, mu[:, 1] / mu[:, 0], 1.0)
    return np.where(batch.valid, np.minimum(ratio, 1.0), 1.0)


def _to_pixels(theta: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised-frame thetas (k, 6) to unit-Frobenius pixel conics ``T^T C_n T``.

    The sign is chosen so that the quadratic part has non-negative trace
    (for an ellipse: ``x^T C x < 0`` inside, as ``conic.ellipse_to_matrix``).
    Failed fits (NaN theta) give NaN matrices.
    """
    mats = np.transpose(t, (0, 2, 1)) @ _matrices_of(theta) @ t
    mats = (mats + np.transpose(mats, (0, 2, 1))) / 2
    sign = np.where(mats[:, 0, 0] + mats[:, 1, 1] < 0, -1.0, 1.0)
    norm = np.linalg.norm(mats.reshape(len(mats), -1), axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return mats * (sign / norm)[:, None, None]


def _matrices_of(theta: np.ndarray) -> np.ndarray:
    a, b, c, d, e, f = theta.T
    return np.stack([np.stack([a, b, d], -1), np.stack([b, c, e], -1), np.stack([d, e, f], -1)], axis=1)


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


def _distances(mats: np.ndarray, x0: np.ndarray, seg: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Signed orthogonal distances of points ``x0`` to conic ``mats[seg]`` (see geometric_distances)."""
    a, b, c = mats[seg, 0, 0], mats[seg, 0, 1], mats[seg, 1, 1]
    d, e, f = mats[seg, 0, 2], mats[seg, 1, 2], mats[seg, 2, 2]
    px, py = x0[:, 0], x0[:, 1]
    q0 = (a * px + 2 * b * py + 2 * d) * px + (c * py + 2 * e) * py + f
    x, y = px.copy(), py.copy()
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for _ in range(iterations):
            gx = 2 * (a * x + b * y + d)
            gy = 2 * (b * x + c * y + e)
            q = (a * x + 2 * b * y + 2 * d) * x + (c * y + 2 * e) * y + f
            g2 = gx * gx + gy * gy
            g2 = np.where(g2 > 0, g2, np.inf)
            step = (q + gx * (px - x) + gy * (py - y)) / g2
            x = px - gx * step
            y = py - gy * step
    dist = np.hypot(x - px, y - py)
    # Positive outside: x^T C x there has the sign of the quadratic part's trace.
    outside = np.where(a + c >= 0, 1.0, -1.0)
    return np.where(q0 >= 0, dist, -dist) * outside


def _covariances(mats: np.ndarray, batch: _Batch, sigma2: np.ndarray) -> np.ndarray:
    """(k, 6, 6) covariances of the pixel coefficient vectors (see coefficient_covariance)."""
    k = len(mats)
    t, t_inv = batch.t, batch.t_inv
    c_n = np.transpose(t_inv, (0, 2, 1)) @ mats @ t_inv  # conic in normalised coordinates
    theta = np.stack([c_n[:, 0, 0], c_n[:, 0, 1], c_n[:, 1, 1], c_n[:, 0, 2], c_n[:, 1, 2], c_n[:, 2, 2]], axis=1)
    theta /= np.linalg.norm(theta, axis=1, keepdims=True)
    grad = batch.jac_t(theta[batch.seg])
    w = np.einsum("ij,ij->i", grad, grad)  # (theta, V0[xi_a] theta)
    proj = np.eye(6)[None] - theta[:, :, None] * theta[:, None, :]
    m5 = _pinv5(proj @ batch.m @ proj)
    meat = batch.outer(_XI_XI, batch.moments(w))
    v_theta = (sigma2 / batch.scale**2 / batch.counts)[:, None, None] * (m5 @ meat @ m5)
    # Linear map theta (normalised) -> raw pixel coefficients, column by column.
    lin = np.empty((k, 6, 6))
    tt = np.transpose(t, (0, 2, 1))
    for i, basis in enumerate(np.eye(6)):
        lin[:, :, i] = _coeffs_raw(tt @ _matrices_of(np.broadcast_to(basis, (k, 6))) @ t)
    c_raw = np.einsum("kij,kj->ki", lin, theta)
    weight = np.array([1.0, 0.5, 1.0, 0.5, 0.5, 1.0])  # ||C||_F^2 = c^T W c
    norm = np.sqrt(np.einsum("ki,ki->k", c_raw, weight * c_raw))
    g = c_raw / norm[:, None]
    jac_norm = (np.eye(6)[None] - g[:, :, None] * (weight * g)[:, None, :]) / norm[:, None, None]
    full = jac_norm @ lin
    cov = full @ v_theta @ np.transpose(full, (0, 2, 1))
    return (cov + np.transpose(cov, (0, 2, 1))) / 2


def _coeffs_raw(mats: np.ndarray) -> np.ndarray:
    """(k, 6) ``(a, b, c, d, e, f)`` of a stack of matrices."""
    return np.stack(
        [mats[:, 0, 0], 2 * mats[:, 0, 1], mats[:, 1, 1], 2 * mats[:, 0, 2], 2 * mats[:, 1, 2], mats[:, 2, 2]], axis=1
    )


def _finish(pts: np.ndarray, batch: _Batch, mats: np.ndarray, methods: np.ndarray, covariance: bool) -> ConicFits:
    """Residuals, eigenvalue ratios and (optionally) covariances of fitted conics."""
    ok = batch.valid & np.all(np.isfinite(mats.reshape(len(mats), -1)), axis=1)
    mats = np.where(ok[:, None, None], mats, np.nan)
    d = _distances(np.where(ok[:, None, None], mats, 0.0), pts, batch.seg)
    ss = np.add.reduceat(d * d, batch.starts)
    rms = np.where(ok, np.sqrt(ss / batch.counts), np.inf)
    cov = None
    if covariance:
        sigma2 = ss / np.maximum(batch.counts - 5, 1)
        cov = np.full((len(mats), 6, 6), np.nan)
        if np.any(ok):
            sel = np.nonzero(ok)[0]
            sub = batch if len(sel) == len(mats) else _subset(batch, sel)
            cov[sel] = _covariances(mats[sel], sub, sigma2[sel])
    return ConicFits(mats, methods, rms, batch.counts.copy(), _eigen_ratios(batch), cov)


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


def _single_method(method: Callable[[_Batch], np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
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
