"""First-order covariances of fitted conics' coefficients.

Every fit can report a first-order 6x6 covariance of
``conic_to_coefficients(C)`` for ``C`` at unit Frobenius norm (first-order
perturbation of an algebraic fit, with the noise variance estimated from the
residuals): :func:`coefficient_covariance` for one point set,
:func:`coefficient_covariances` for many, :func:`moment_covariances` from the
sets' moments alone.  Those describe the points' scatter about the conic, not
a bias shared by all of them: :func:`blur_bias_step` is the coefficient error
that a blur the edge detector does not know leaves (it pulls every edge
toward its centre of curvature), one error common to every conic of an image.
"""

from __future__ import annotations

import numpy as np

from ...conic import conic_to_coefficients, matrix_to_ellipse
from ...errors import GeometryError, InputError
from . import kernel
from .methods import fit_matrix, matrices_of, pinv5
from .moments import EYE6, V0_COEF, SetMoments, check_batch, check_points, moments_of, raise_degenerate
from .residuals import foot_point_distances, geometric_distances

__all__ = ["coefficient_covariance", "coefficient_covariances", "moment_covariances", "blur_bias_step"]

#: Points sampled on the conic for :func:`blur_bias_step`.
BIAS_SAMPLES = 128
#: Largest edge shift of :func:`blur_bias_step`, px (where ``sigma kappa`` is not small the
#: first-order shift fails; the detector caps its own correction there too).
BIAS_MAX_SHIFT_PX = 0.5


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
    in test_detection_fitting.py.
    """
    pts = check_points(points)
    mat = np.asarray(conic, dtype=float)
    n = len(pts)
    if rms is None:
        d = geometric_distances(mat, pts)
        sigma2 = float(d @ d) / max(n - 5, 1)
    else:
        sigma2 = float(rms) ** 2 * n / max(n - 5, 1)
    batch = moments_of(pts, np.array([0, n]))
    if not batch.valid[0]:
        raise_degenerate(pts)
    return _covariances(mat[None], batch, np.array([sigma2]))[0]


def coefficient_covariances(
    matrices: np.ndarray, points: np.ndarray, offsets: np.ndarray, rms: np.ndarray | None = None
) -> np.ndarray:
    """:func:`coefficient_covariance` of many conics at once: (k, 6, 6).

    ``matrices`` (k, 3, 3); point sets as in :func:`fit_conics`; ``rms``
    (k,) px or None (then computed from the points).
    """
    pts, off = check_batch(points, offsets)
    mats = np.asarray(matrices, dtype=float)
    if mats.shape != (len(off) - 1, 3, 3):
        raise InputError(f"need {len(off) - 1} conic matrices of shape (3, 3), got {mats.shape}")
    batch = moments_of(pts, off)
    if rms is None:
        compiled = kernel.active()
        d = foot_point_distances(mats, pts, batch.counts) if compiled is None else compiled.distances(mats, pts, off)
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
    compiled = kernel.active()
    if compiled is not None:
        return compiled.covariances(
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


def blur_bias_step(conic: np.ndarray, blur_sigma_px: float) -> np.ndarray:
    """The change (6,) of ``conic_to_coefficients(C)`` (C unit Frobenius) that an unknown edge blur makes.

    A blur of standard deviation ``s`` (px) that the detector's curvature
    correction does not know moves every edge point of a real ellipse toward
    its centre of curvature by ``s^2 kappa / 2`` (``kappa``: the curvature
    there, 1/px; capped at :data:`BIAS_MAX_SHIFT_PX`): the ends of a thin
    ellipse move far, a round one shrinks evenly.  The coefficient change
    ``d`` of the conic fitted to :data:`BIAS_SAMPLES` points so moved (hyper
    least squares; the same sign and norm as ``C``) is one systematic error
    of all the points at once, which the scatter covariance does not see;
    the same blur moves every conic of the image, so these steps of several
    conics are one error, not independent ones.  Zero for ``s = 0``.  :class:`InputError` for a negative or
    non-finite ``s``; :class:`GeometryError` when ``C`` is no real ellipse.
    """
    sigma = float(blur_sigma_px)
    if not (np.isfinite(sigma) and sigma >= 0):
        raise InputError(f"blur_sigma_px must be a finite number >= 0, got {blur_sigma_px!r}")
    mat = np.asarray(conic, dtype=float)
    mat = mat / np.linalg.norm(mat)
    if sigma == 0:
        return np.zeros(6)
    ell = matrix_to_ellipse(mat)  # GeometryError when not a real ellipse
    phase = np.linspace(0.0, 2 * np.pi, BIAS_SAMPLES, endpoint=False)
    cos, sin = np.cos(phase), np.sin(phase)
    a, b = ell.a, ell.b
    # In the ellipse's axis frame: points, outward unit normals and curvature (1/px).
    speed = np.sqrt((a * sin) ** 2 + (b * cos) ** 2)
    kappa = a * b / speed**3
    shift = np.minimum(sigma * sigma * kappa / 2, BIAS_MAX_SHIFT_PX)
    normal = np.column_stack([b * cos, a * sin]) / speed[:, None]
    local = np.column_stack([a * cos, b * sin]) - shift[:, None] * normal
    rot = np.array([[np.cos(ell.theta), -np.sin(ell.theta)], [np.sin(ell.theta), np.cos(ell.theta)]])
    moved = local @ rot.T + np.array([ell.cx, ell.cy])
    try:
        fitted = fit_matrix(moved, "hyper")
    except (GeometryError, InputError, np.linalg.LinAlgError):
        return np.zeros(6)
    fitted = fitted / np.linalg.norm(fitted)
    base, other = conic_to_coefficients(mat), conic_to_coefficients(fitted)
    if float(base @ other) < 0:
        other = -other
    return other - base


def _pinv_off(a: np.ndarray, outer: np.ndarray, proj: np.ndarray) -> np.ndarray:
    """Pseudo-inverses of the stack ``a = P M P`` (``P = I - theta theta^T``, ``outer = theta theta^T``).

    ``a`` is zero along its unit vector ``theta`` and, for a positive
    definite ``M`` on the complement, ``a + theta theta^T`` is positive
    definite with ``a^+ = P (a + theta theta^T)^-1 P``, computed as ``X^T X``
    with ``L X = P`` (``L`` its Cholesky factor; forward substitution):
    the rank-5 pseudo-inverse of :func:`~.methods.pinv5` without an eigen
    decomposition (a fifth of the cost for 6x6 stacks).  Where ``M`` is
    (numerically) singular off ``theta`` -- the factorisation fails, or a
    pivot is below 1e-6 of the largest -- the sets get :func:`~.methods.pinv5`.
    """
    try:
        low = np.linalg.cholesky(a + outer)
    except np.linalg.LinAlgError:
        return pinv5(a)
    x = np.empty_like(proj)
    for i in range(6):
        rest = proj[:, i] - (low[:, i : i + 1, :i] @ x[:, :i])[:, 0] if i else proj[:, 0]
        x[:, i] = rest / low[:, i, i : i + 1]
    out = x.transpose(0, 2, 1) @ x
    pivots = np.abs(np.diagonal(low, axis1=1, axis2=2))
    weak = np.nonzero(~(pivots.min(axis=1) > 1e-6 * pivots.max(axis=1)))[0]
    if len(weak):
        out[weak] = pinv5(a[weak])
    return out


def _covariances(mats: np.ndarray, batch: SetMoments, sigma2: np.ndarray) -> np.ndarray:
    """(k, 6, 6) covariances of the pixel coefficient vectors (see coefficient_covariance)."""
    t, t_inv = batch.t, batch.t_inv
    c_n = t_inv.transpose(0, 2, 1) @ mats @ t_inv  # conic in normalised coordinates
    theta = np.stack([c_n[:, 0, 0], c_n[:, 0, 1], c_n[:, 1, 1], c_n[:, 0, 2], c_n[:, 1, 2], c_n[:, 2, 2]], axis=1)
    theta /= np.sqrt(np.add.reduce(theta * theta, axis=1, keepdims=True))  # np.linalg.norm's arithmetic
    outer = theta[:, :, None] * theta[:, None, :]
    proj = EYE6 - outer
    m5 = _pinv_off(proj @ batch.m @ proj, outer, proj)
    # mean(w_a xi_a xi_a^T) with w_a = (theta, V0[xi_a] theta) = sum_s W_s m_s.
    w_s = np.einsum("ka,abs,kb->ks", theta, V0_COEF, theta)
    meat = np.einsum("ks,ksij->kij", w_s, batch.weighted)
    v_theta = (sigma2 / batch.scale**2 / batch.counts)[:, None, None] * (m5 @ meat @ m5)
    # Linear map theta (normalised) -> raw pixel coefficients: column i is the image of basis vector i.
    basis = t.transpose(0, 2, 1)[:, None] @ _BASIS_MATRICES[None] @ t[:, None]
    lin = _coeffs_raw(basis.reshape(-1, 3, 3)).reshape(len(mats), 6, 6).transpose(0, 2, 1)
    c_raw = np.einsum("kij,kj->ki", lin, theta)
    weight = np.array([1.0, 0.5, 1.0, 0.5, 0.5, 1.0])  # ||C||_F^2 = c^T W c
    norm = np.sqrt(np.einsum("ki,ki->k", c_raw, weight * c_raw))
    g = c_raw / norm[:, None]
    jac_norm = (EYE6 - g[:, :, None] * (weight * g)[:, None, :]) / norm[:, None, None]
    full = jac_norm @ lin
    cov = full @ v_theta @ full.transpose(0, 2, 1)
    return (cov + cov.transpose(0, 2, 1)) / 2


def _coeffs_raw(mats: np.ndarray) -> np.ndarray:
    """(k, 6) ``(a, b, c, d, e, f)`` of a stack of matrices."""
    return mats.reshape(len(mats), 9)[:, _UPPER] * np.array([1.0, 2.0, 1.0, 2.0, 2.0, 1.0])


_UPPER = np.array([0, 1, 4, 2, 5, 8])  # flat matrix index of A, B, C, D, E, F
_BASIS_MATRICES = matrices_of(np.eye(6))  # (6, 3, 3): the conic of each unit theta
