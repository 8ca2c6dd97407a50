"""The conic-fit methods (Forsyth et al. §III-A "Conic Fitting", §III-B), as per-set algebra on moments.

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
exactness test (:mod:`.exactness`) rejects them.  So ``"hyper"`` is the default; when its
result is not an ellipse the fit falls back to ``"direct"``, which always
returns one.

Invariant fitting (§III-B, Theorem 1): :func:`theta_invariant` minimises the
algebraic distance ``sum Q(x_i)^2`` subject to ``|det Q_2| = 1`` where
``Q_2`` is the 2x2 quadratic part -- an affine invariant of degree 2 and
weight 2, so the fit commutes with affine changes of frame.  General curves
(not exact conics) are represented by this fit.

The numpy methods take the sets' :class:`~.moments.SetMoments` and return
``theta = (A, B, C, D, E, F)`` (k, 6) in each set's normalised frame;
:func:`to_pixels` maps them to pixel conics.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

from ...errors import GeometryError, InputError
from .moments import V0_A_SC, V0_BY_S, SetMoments, check_points, moments_of, raise_degenerate
from .opencv import fit_ams, fit_direct_cv

__all__ = [
    "BATCH_METHODS",
    "FIT_METHODS",
    "fit_matrix",
    "direct_of",
    "theta_invariant",
    "pinv5",
    "to_pixels",
    "matrices_of",
]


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


def pinv5(m: np.ndarray, eig: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Rank-5 pseudo-inverses of a stack of symmetric 6x6 matrices (drop the smallest).

    ``eig``: ``m``'s eigen-decomposition when already known.
    """
    evals, evecs = np.linalg.eigh(m) if eig is None else eig
    keep = evecs[:, :, 1:]
    floor = 1e-300 + 1e-15 * np.abs(evals[:, -1:])
    return (keep / np.maximum(evals[:, None, 1:], floor[:, None])) @ keep.transpose(0, 2, 1)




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
    m5 = pinv5(batch.m, batch.m_eigh)
    weighted = batch.weighted  # mean(m_s xi_i xi_j); V0_ab = sum_s _V0_COEF[a, b, s] m_s
    k = len(m5)
    # mean((xi, M5 xi) V0_ab) = sum_s _V0_COEF[a, b, s] sum_ij M5_ij mean(m_s xi_i xi_j)
    per_s = weighted.reshape(k, 6, 36) @ m5.reshape(k, 36, 1)
    quad = (per_s.reshape(k, 6) @ V0_BY_S).reshape(k, 6, 6)
    # mean((V0 M5 xi)_a xi_b) = sum_cs _V0_COEF[a, c, s] sum_i M5_ci mean(m_s xi_i xi_b)
    outer = V0_A_SC @ (m5[:, None] @ weighted).reshape(k, 36, 6)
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


class _Reduced(NamedTuple):
    """The Halir-Flusser reduction of :func:`_reduced` for every set.

    ``vecs`` (k, 3, 3): the eigenvectors ``theta_1`` (columns; columns with
    complex eigenvalues zeroed); ``constraint``, ``cost`` (k, 3): their
    constraint values ``theta_1^T C1 theta_1`` and costs ``theta^T M
    theta``; ``back`` (k, 3, 3): ``theta_2 = back @ theta_1``.
    """

    vecs: np.ndarray
    constraint: np.ndarray
    cost: np.ndarray
    back: np.ndarray


def _reduced(m: np.ndarray) -> _Reduced:
    """Halir-Flusser reduction of ``M theta = lambda C theta`` for every set (``m``: (k, 6, 6) scatter matrices).

    With ``theta = (theta_1, theta_2)`` (quadratic, linear+constant parts),
    ``theta_2 = back @ theta_1`` and ``theta_1`` is an eigenvector of
    ``C1^-1 (S1 + S2 back)``.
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
    return _Reduced(vecs, constraint, cost, back)


def _theta_from_reduced(vecs: np.ndarray, back: np.ndarray, column: np.ndarray) -> np.ndarray:
    th1 = vecs[np.arange(len(vecs)), :, column]
    return np.concatenate([th1, np.einsum("kij,kj->ki", back, th1)], axis=1)


def _theta_direct(batch: SetMoments) -> np.ndarray:
    """Halir-Flusser: min sum Q^2 s.t. AC - B^2 = 1 (an ellipse, always)."""
    return direct_of(batch.m)


def direct_of(m: np.ndarray) -> np.ndarray:
    """:func:`_theta_direct` of the sets with scatter matrices ``m`` (k, 6, 6): it needs nothing else."""
    red = _reduced(m)
    score = np.where(red.constraint > 0, red.cost / np.where(red.constraint > 0, red.constraint, 1.0), np.inf)
    theta = _theta_from_reduced(red.vecs, red.back, np.argmin(score, axis=1))
    theta[~np.isfinite(score).any(axis=1)] = np.nan
    return theta


def theta_invariant(batch: SetMoments) -> np.ndarray:
    """Min sum Q^2 s.t. |AC - B^2| = 1: the smallest ``cost / |constraint|``."""
    red = _reduced(batch.m)
    nonzero = np.abs(red.constraint) > 1e-300
    score = np.where(nonzero, np.abs(red.cost) / np.where(nonzero, np.abs(red.constraint), 1.0), np.inf)
    theta = _theta_from_reduced(red.vecs, red.back, np.argmin(score, axis=1))
    theta[~np.isfinite(score).any(axis=1)] = np.nan
    return theta


#: The numpy methods by name, over many sets: ``f(moments) -> theta`` (k, 6), normalised frames.
BATCH_METHODS: dict[str, Callable[[SetMoments], np.ndarray]] = {
    "hyper": _theta_hyper,
    "taubin": _theta_taubin,
    "direct": _theta_direct,
}


def to_pixels(theta: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised-frame thetas (k, 6) to unit-Frobenius pixel conics ``T^T C_n T``.

    The sign is chosen so that the quadratic part has non-negative trace
    (for an ellipse: ``x^T C x < 0`` inside, as ``conic.ellipse_to_matrix``).
    Failed fits (NaN theta) give NaN matrices.
    """
    mats = t.transpose(0, 2, 1) @ matrices_of(theta) @ t
    mats = (mats + mats.transpose(0, 2, 1)) / 2
    sign = np.where(mats[:, 0, 0] + mats[:, 1, 1] < 0, -1.0, 1.0)
    flat = mats.reshape(len(mats), -1)
    norm = np.sqrt(np.add.reduce(flat * flat, axis=1))  # np.linalg.norm's arithmetic, without its checks
    with np.errstate(invalid="ignore", divide="ignore"):
        return mats * (sign / norm)[:, None, None]


def matrices_of(theta: np.ndarray) -> np.ndarray:
    """(k, 3, 3) symmetric matrices of (k, 6) ``theta = (A, B, C, D, E, F)``."""
    return theta[:, _SYMMETRIC].reshape(-1, 3, 3)


_SYMMETRIC = np.array([0, 1, 3, 1, 2, 4, 3, 4, 5])  # theta index of each matrix entry, row-major


def _single_method(method: Callable[[SetMoments], np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    """``method`` as a fit of one point set: (n, 2) px points to a pixel conic matrix."""

    def fit(pts: np.ndarray) -> np.ndarray:
        batch = moments_of(pts, np.array([0, len(pts)]))
        if not batch.valid[0]:
            raise_degenerate(pts)
        mat = to_pixels(method(batch), batch.t)[0]
        if not np.all(np.isfinite(mat)):
            raise GeometryError("conic fit found no solution")
        return mat

    fit.__doc__ = method.__doc__
    return fit


#: Fitting methods by name: ``f(points (n, 2) px) -> conic matrix (unit Frobenius, px)``.
FIT_METHODS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "hyper": _single_method(_theta_hyper),
    "taubin": _single_method(_theta_taubin),
    "ams": fit_ams,
    "direct": _single_method(_theta_direct),
    "direct_cv": fit_direct_cv,
    "invariant": _single_method(theta_invariant),
}


def fit_matrix(points: np.ndarray, method: str = "hyper") -> np.ndarray:
    """Conic matrix (unit Frobenius, px) fitted to (n, 2) ``points`` by ``method``."""
    pts = check_points(points)
    try:
        fitter = FIT_METHODS[method]
    except KeyError:
        raise InputError(f"unknown fit method {method!r}; known: {sorted(FIT_METHODS)}") from None
    return fitter(pts)
