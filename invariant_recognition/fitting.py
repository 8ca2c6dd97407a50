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

Points are ``(x, y)`` pixels; conics are 3x3 symmetric matrices (see
:mod:`.conic`) returned at unit Frobenius norm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from .conic import Ellipse, ellipse_to_matrix, is_ellipse, matrix_to_ellipse
from .errors import GeometryError, InputError

__all__ = [
    "FIT_METHODS",
    "FitParams",
    "ConicFit",
    "fit_conic",
    "fit_invariant",
    "fit_matrix",
    "geometric_distances",
    "coefficient_covariance",
    "scatter_eigen_ratio",
    "is_exact",
]


@dataclass(frozen=True)
class FitParams:
    """Parameters of conic fitting and the exactness test.

    ``method``: a key of :data:`FIT_METHODS`.  ``ellipse_fallback``: refit
    with ``"direct"`` when the result is not an ellipse.  ``exact_rms``:
    largest geometric RMS residual (px) of an exact conic.
    ``max_eigen_ratio``: largest ratio of the smallest to the second
    smallest generalised eigenvalue of the scatter matrix for an exact conic
    (dimensionless, in [0, 1]).  ``min_minor_axis``: an ellipse with a
    smaller semi-minor axis (px) is not an exact conic (the outline of a
    thick straight stroke fits a needle-thin ellipse closely).
    """

    method: str = "hyper"
    ellipse_fallback: bool = True
    exact_rms: float = 0.35
    max_eigen_ratio: float = 0.05
    min_minor_axis: float = 3.0

    def __post_init__(self) -> None:
        if self.method not in FIT_METHODS:
            raise InputError(f"unknown fit method {self.method!r}; known: {sorted(FIT_METHODS)}")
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
        return is_ellipse(self.matrix)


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
    :func:`coefficient_covariance`), which saves time on fits that may be
    discarded.
    """
    params = FitParams() if params is None else params
    pts = _check_points(points)
    method = params.method
    car = _carriers(pts)
    matrix = _fit_hyper(pts, car) if method == "hyper" else FIT_METHODS[method](pts)
    if params.ellipse_fallback and not is_ellipse(matrix):
        method = "direct"
        matrix = _fit_direct(pts)
    return _summarise(pts, matrix, method, car, covariance)


def fit_invariant(points: np.ndarray, covariance: bool = True) -> ConicFit:
    """Affine-invariant conic fit (Theorem 1) to (n, 2) pixel ``points``.

    Minimises ``sum Q(x_i)^2`` subject to ``|a c - b^2 / 4| = 1`` (``a, b,
    c`` the quadratic coefficients), taking the generalised eigenvector of
    smallest ``|eigenvalue|``.  If the points are mapped by ``x -> A x + t``
    the fit is mapped the same way (up to scale), to rounding error.
    """
    pts = _check_points(points)
    return _summarise(pts, _fit_invariant(pts), "invariant", covariance=covariance)


def is_exact(fit: ConicFit, params: FitParams | None = None) -> bool:
    """The paper's exactness test: small residual and a clear eigenvalue gap.

    Also requires a semi-minor axis of at least ``params.min_minor_axis``
    px when the conic is an ellipse.
    """
    params = FitParams() if params is None else params
    if not (fit.rms <= params.exact_rms and fit.eigen_ratio <= params.max_eigen_ratio):
        return False
    try:
        return matrix_to_ellipse(fit.matrix).b >= params.min_minor_axis
    except GeometryError:
        return True  # an exact hyperbola or parabola (only without ellipse_fallback)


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
    a, b, c = mat[0, 0], mat[0, 1], mat[1, 1]
    d, e, f = mat[0, 2], mat[1, 2], mat[2, 2]
    px, py = x0[:, 0], x0[:, 1]
    q0 = (a * px + 2 * b * py + 2 * d) * px + (c * py + 2 * e) * py + f
    x, y = px.copy(), py.copy()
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
    return np.where(q0 >= 0, dist, -dist) * _outside_sign(mat)


def scatter_eigen_ratio(points: np.ndarray) -> float:
    """Ratio of the two smallest generalised eigenvalues of the scatter matrix.

    ``M theta = lambda N theta`` with ``M`` the scatter matrix of the
    normalised points' carrier vectors and ``N`` Taubin's normalisation;
    each eigenvalue is about the mean squared (normalised) Sampson distance
    of its conic, so a small ratio means one conic explains the points far
    better than any other (§III-A's check on the eigenvalues).
    """
    return _eigen_ratio(_carriers(_check_points(points)))


def _eigen_ratio(car: _Carriers) -> float:
    lam = np.sort(np.abs(_generalised_eigs(car.v0_mean(), car.m)[0]))[::-1]  # 1/lambda, descending
    if lam[1] <= 0:
        return 1.0
    return float(min(lam[1] / lam[0], 1.0))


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
    return _covariance(mat, _carriers(pts), sigma2)


def _covariance(mat: np.ndarray, car: _Carriers, sigma2: float) -> np.ndarray:
    n = len(car.x)
    t = car.t
    # theta of the conic in normalised coordinates: C_n = T^-T C T^-1.
    t_inv = car.t_inv
    theta = _theta_of(t_inv.T @ mat @ t_inv)
    theta /= np.linalg.norm(theta)
    grad = car.jac_t(theta)
    w = np.einsum("ij,ij->i", grad, grad)  # (theta, V0[xi_a] theta)
    proj = np.eye(6) - np.outer(theta, theta)
    evals, evecs = np.linalg.eigh(proj @ car.m @ proj)
    # Rank-5 pseudo-inverse: drop the (zero) eigenvalue along theta.
    m5 = (evecs[:, 1:] / evals[1:]) @ evecs[:, 1:].T
    meat = (car.xi * w[:, None]).T @ car.xi / n
    v_theta = (sigma2 / car.scale**2) / n * (m5 @ meat @ m5)
    lin = np.column_stack([_coeffs_raw(t.T @ _matrix_of(e) @ t) for e in np.eye(6)])
    c_raw = lin @ theta
    weight = np.array([1.0, 0.5, 1.0, 0.5, 0.5, 1.0])  # ||C||_F^2 = c^T W c
    norm = math.sqrt(float(c_raw @ (weight * c_raw)))
    g = c_raw / norm
    jac_norm = (np.eye(6) - np.outer(g, weight * g)) / norm
    full = jac_norm @ lin
    cov = full @ v_theta @ full.T
    return (cov + cov.T) / 2


# --------------------------------------------------------------------------
# Fitting methods.  Each takes (n, 2) float64 points (n >= 5) in px and
# returns a unit-Frobenius conic matrix in px.


def _fit_hyper(pts: np.ndarray, car: _Carriers | None = None) -> np.ndarray:
    """Kanatani's hyper least squares (non-iterative, bias-corrected).

    ``N = mean(V0 + 2 S[xi e^T]) - mean((xi, M5 xi) V0 + 2 S[V0 M5 xi xi^T]) / n``
    with ``e = (1, 0, 1, 0, 0, 0)`` and ``M5`` the rank-5 pseudo-inverse of
    ``M``; theta is the generalised eigenvector of ``N theta = mu M theta``
    of largest ``|mu|``.
    """
    car = _carriers(pts) if car is None else car
    n = len(car.x)
    m = car.m
    e = np.array([1.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    xbar = car.xi.mean(axis=0)
    xe = np.outer(xbar, e)
    first = car.v0_mean() + xe + xe.T
    evals, evecs = np.linalg.eigh(m)
    m5 = (evecs[:, 1:] / evals[1:]) @ evecs[:, 1:].T
    mx = car.xi @ m5  # rows: M5 xi_a
    quad = np.einsum("ij,ij->i", car.xi, mx)
    v0mx = car.jac(car.jac_t(mx))  # rows: V0[xi_a] M5 xi_a
    outer = v0mx.T @ car.xi / n
    second = (car.v0_mean(quad) + outer + outer.T) / n
    mu, vecs = _generalised_eigs(first - second, m)
    theta = vecs[:, int(np.argmax(np.abs(mu)))]
    return _to_pixels(theta, car.t)


def _fit_taubin(pts: np.ndarray, car: _Carriers | None = None) -> np.ndarray:
    """Taubin's fit: normalisation by the mean squared gradient."""
    car = _carriers(pts) if car is None else car
    mu, vecs = _generalised_eigs(car.v0_mean(), car.m)
    theta = vecs[:, int(np.argmax(np.abs(mu)))]
    return _to_pixels(theta, car.t)


def _fit_ams(pts: np.ndarray) -> np.ndarray:
    return _rotated_rect_to_matrix(cv2.fitEllipseAMS(pts.astype(np.float32).reshape(-1, 1, 2)))


def _fit_direct_cv(pts: np.ndarray) -> np.ndarray:
    return _rotated_rect_to_matrix(cv2.fitEllipseDirect(pts.astype(np.float32).reshape(-1, 1, 2)))


def _fit_direct(pts: np.ndarray) -> np.ndarray:
    """Halir-Flusser: min sum Q^2 s.t. AC - B^2 = 1 (an ellipse, always)."""
    theta1, back, car = _reduced_solutions(pts)
    c1 = _C1
    value = np.einsum("ij,ik,kj->j", theta1, c1, theta1)
    good = value > 0
    if not np.any(good):
        raise GeometryError("ellipse-specific fit found no ellipse")
    k = int(np.nonzero(good)[0][0])
    th = theta1[:, k]
    return _to_pixels(np.concatenate([th, back @ th]), car.t)


def _fit_invariant(pts: np.ndarray) -> np.ndarray:
    """Min sum Q^2 s.t. |AC - B^2| = 1: the smallest |eigenvalue| of the reduced problem."""
    theta1, back, car = _reduced_solutions(pts)
    m1 = car.m[:3, :3] + car.m[:3, 3:] @ back
    lam = np.einsum("ij,ik,kj->j", theta1, m1, theta1) / np.abs(
        np.einsum("ij,ik,kj->j", theta1, _C1, theta1)
    )
    th = theta1[:, int(np.argmin(np.abs(lam)))]
    return _to_pixels(np.concatenate([th, back @ th]), car.t)


# theta_1^T _C1 theta_1 = A C - B^2 for theta_1 = (A, B, C).
_C1 = np.array([[0.0, 0.0, 0.5], [0.0, -1.0, 0.0], [0.5, 0.0, 0.0]])
_C1_INV = np.array([[0.0, 0.0, 2.0], [0.0, -1.0, 0.0], [2.0, 0.0, 0.0]])


def _reduced_solutions(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, _Carriers]:
    """Halir-Flusser reduction of ``M theta = lambda C theta``.

    With ``theta = (theta_1, theta_2)`` (quadratic, linear+constant parts),
    ``theta_2 = back @ theta_1`` and ``theta_1`` is an eigenvector of
    ``C1^-1 (S1 + S2 back)``.  Returns the real eigenvectors (columns),
    ``back`` and the carriers.
    """
    car = _carriers(pts)
    s1, s2, s3 = car.m[:3, :3], car.m[:3, 3:], car.m[3:, 3:]
    try:
        back = -_inverse_spd(s3) @ s2.T
    except np.linalg.LinAlgError:
        raise GeometryError("points are collinear; no conic can be fitted") from None
    lam, vecs = np.linalg.eig(_C1_INV @ (s1 + s2 @ back))
    real = np.abs(lam.imag) <= 1e-9 * max(1.0, float(np.max(np.abs(lam))))
    if not np.any(real):
        raise GeometryError("reduced conic fit has no real solution")
    return vecs[:, real].real, back, car


#: Fitting methods by name: ``f(points (n, 2) px) -> conic matrix (unit Frobenius, px)``.
FIT_METHODS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "hyper": _fit_hyper,
    "taubin": _fit_taubin,
    "ams": _fit_ams,
    "direct": _fit_direct,
    "direct_cv": _fit_direct_cv,
    "invariant": _fit_invariant,
}


# --------------------------------------------------------------------------
# Helpers.


def _check_points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"points must have shape (n, 2), got {pts.shape}")
    if len(pts) < 5:
        raise InputError(f"a conic needs at least 5 points, got {len(pts)}")
    if not np.all(np.isfinite(pts)):
        raise InputError("points have NaN or infinite coordinates")
    return pts


def _summarise(
    pts: np.ndarray, matrix: np.ndarray, method: str, car: _Carriers | None = None, covariance: bool = True
) -> ConicFit:
    car = _carriers(pts) if car is None else car
    d = geometric_distances(matrix, pts)
    n = len(pts)
    ss = float(d @ d)
    return ConicFit(
        matrix=matrix,
        method=method,
        rms=float(math.sqrt(ss / n)),
        support=n,
        eigen_ratio=_eigen_ratio(car),
        covariance=_covariance(matrix, car, ss / max(n - 5, 1)) if covariance else None,
    )


@dataclass(frozen=True)
class _Carriers:
    """Carrier vectors of normalised points, computed once per point set.

    Points are centred on their mean and divided by their RMS distance from
    it (``scale``, px); ``t`` maps pixels to normalised coordinates.  With
    ``f0 = 1``: ``xi = (x^2, 2xy, y^2, 2x, 2y, 1)`` for ``theta = (A, B, C,
    D, E, F)`` of ``A x^2 + 2B xy + C y^2 + 2D x + 2E y + F``.  The 6x2
    Jacobian of ``xi_a`` in ``(x, y)`` has columns ``j1[a]`` and ``j2[a]``,
    so ``V0[xi_a] = j1 j1^T + j2 j2^T``.  ``m``: mean of ``xi xi^T``.
    """

    x: np.ndarray
    y: np.ndarray
    xi: np.ndarray
    j1: np.ndarray
    j2: np.ndarray
    m: np.ndarray
    t: np.ndarray
    t_inv: np.ndarray
    scale: float

    def v0_mean(self, weights: np.ndarray | None = None) -> np.ndarray:
        """``mean(w_a V0[xi_a])`` (plain mean when ``weights`` is None)."""
        if weights is None:
            return (self.j1.T @ self.j1 + self.j2.T @ self.j2) / len(self.x)
        return ((self.j1 * weights[:, None]).T @ self.j1 + (self.j2 * weights[:, None]).T @ self.j2) / len(self.x)

    def jac_t(self, v: np.ndarray) -> np.ndarray:
        """(n, 2) rows ``J_a^T v_a`` for (n, 6) ``v`` (or one (6,) vector for all)."""
        v = np.broadcast_to(v, self.xi.shape)
        return np.column_stack([np.einsum("ij,ij->i", self.j1, v), np.einsum("ij,ij->i", self.j2, v)])

    def jac(self, u: np.ndarray) -> np.ndarray:
        """(n, 6) rows ``J_a u_a`` for (n, 2) ``u``."""
        return self.j1 * u[:, :1] + self.j2 * u[:, 1:]


def _carriers(pts: np.ndarray) -> _Carriers:
    centre = pts.mean(axis=0)
    rel = pts - centre
    scale = float(math.sqrt(float(np.mean(np.einsum("ij,ij->i", rel, rel)))))
    if scale <= 0:
        raise GeometryError("all points coincide; no conic can be fitted")
    t = np.array([[1 / scale, 0, -centre[0] / scale], [0, 1 / scale, -centre[1] / scale], [0, 0, 1.0]])
    x, y = rel[:, 0] / scale, rel[:, 1] / scale
    one = np.ones_like(x)
    zero = np.zeros_like(x)
    xi = np.column_stack([x * x, 2 * x * y, y * y, 2 * x, 2 * y, one])
    j1 = np.column_stack([2 * x, 2 * y, zero, 2 * one, zero, zero])
    j2 = np.column_stack([zero, 2 * x, 2 * y, zero, 2 * one, zero])
    t_inv = np.array([[scale, 0, centre[0]], [0, scale, centre[1]], [0, 0, 1.0]])
    return _Carriers(x=x, y=y, xi=xi, j1=j1, j2=j2, m=xi.T @ xi / len(x), t=t, t_inv=t_inv, scale=scale)


def _generalised_eigs(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenpairs ``(mu, v)`` of ``a v = mu b v`` for symmetric ``a`` and PSD ``b``.

    Solved by whitening with the eigen-decomposition of ``b`` (symmetric
    ``eigh`` only: no LAPACK ``gesv``, whose threading costs ~0.5 ms per
    6x6 call under multi-threaded OpenBLAS).  ``b``'s eigenvalues are
    floored at 1e-13 of its trace so that noise-free points (a singular
    scatter matrix) still give the exact conic as the largest ``|mu|``.
    """
    lam, u = np.linalg.eigh(b)
    lam = np.maximum(lam, 1e-13 * float(np.sum(np.abs(lam))) + 1e-300)
    w = u / np.sqrt(lam)
    mu, y = np.linalg.eigh(w.T @ a @ w)
    return mu, w @ y


def _inverse_spd(m: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive-definite matrix by ``eigh`` (see above)."""
    lam, u = np.linalg.eigh(m)
    if lam[0] <= 1e-14 * max(lam[-1], 1e-300):
        raise np.linalg.LinAlgError("matrix is singular")
    return (u / lam) @ u.T


def _matrix_of(theta: np.ndarray) -> np.ndarray:
    a, b, c, d, e, f = theta
    return np.array([[a, b, d], [b, c, e], [d, e, f]], dtype=float)


def _theta_of(mat: np.ndarray) -> np.ndarray:
    return np.array([mat[0, 0], mat[0, 1], mat[1, 1], mat[0, 2], mat[1, 2], mat[2, 2]])


def _coeffs_raw(mat: np.ndarray) -> np.ndarray:
    """``(a, b, c, d, e, f)`` of a matrix, without the finiteness checks."""
    return np.array([mat[0, 0], 2 * mat[0, 1], mat[1, 1], 2 * mat[0, 2], 2 * mat[1, 2], mat[2, 2]])


def _to_pixels(theta: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised-frame theta to a unit-Frobenius pixel conic ``T^T C_n T``.

    The sign is chosen so that the quadratic part has non-negative trace
    (for an ellipse: ``x^T C x < 0`` inside, as ``conic.ellipse_to_matrix``).
    """
    mat = t.T @ _matrix_of(theta) @ t
    mat = (mat + mat.T) / 2
    if mat[0, 0] + mat[1, 1] < 0:
        mat = -mat  # the sign convention of conic.ellipse_to_matrix
    norm = np.linalg.norm(mat)
    if not np.isfinite(norm) or norm == 0:
        raise GeometryError("conic fit failed (degenerate point set)")
    return mat / norm


def _rotated_rect_to_matrix(rect: tuple) -> np.ndarray:
    """Conic matrix of an OpenCV RotatedRect ``((cx, cy), (w, h), angle_deg)``."""
    (cx, cy), (w, h), angle = rect
    if not (np.isfinite(w) and np.isfinite(h) and w > 0 and h > 0):
        raise GeometryError(f"ellipse fit failed (axes {w}, {h})")
    return ellipse_to_matrix(Ellipse(float(cx), float(cy), w / 2.0, h / 2.0, math.radians(angle)))


def _outside_sign(mat: np.ndarray) -> float:
    """Sign that makes ``x^T C x`` positive outside an ellipse (or at infinity)."""
    q = mat[:2, :2]
    tr = float(np.trace(q))
    return 1.0 if tr >= 0 else -1.0
