"""First-order propagation of error into the invariants (Forsyth et al. §VI-B).

The law of propagation of error of §VI-B, in matrix form: for an invariant
vector ``I = g(x)`` of measurements ``x`` with covariance ``Sigma_x``,
``cov(I) = J Sigma_x J^T`` with ``J = dg/dx`` at the measured ``x``.  Every
Jacobian here is analytic (no finite differences) and every covariance is of
the invariants of :mod:`invariant_recognition.invariants.projective`, with the same
argument order.

Measurement layouts (what each ``cov`` argument is the covariance of):

* a **conic**: the 6-vector ``conic_to_coefficients(C / ||C||_F)`` =
  ``(a, b, c, d, e, f)`` of ``a u^2 + b uv + c v^2 + d u + e v + f = 0`` with
  the matrix at unit Frobenius norm (the conic fitter reports exactly that).
  The invariants do not depend on the scale or sign of ``C``, so their
  gradient is orthogonal to the coefficient vector and either sign of the
  unit-norm matrix gives the same covariance.  Different conics are taken
  as independent (separate fits).
* a **point**: ``(u, v)`` with a 2x2 covariance, in the same units (e.g.
  px^2); points are independent of each other and of the conic.

The results are :class:`PropagatedInvariants` records; the model base can
turn them into per-model tolerances with :func:`invariant_tolerances`
instead of one global tolerance.  :func:`pair_table_variances` evaluates the
conic-pair law for every pair of a frame's conics at once, and
:func:`pair_list_variances` for a list of pairs of them (the descriptor
stage, whose sigmas give the recognizer its per-query tolerances: a frame
pairs each conic with a few neighbours, not with all).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import GeometryError, InputError
from ._algebra import (
    as_points,
    check_triples,
    conditioned_conic_points,
    conditioned_pair,
    conditioning_similarity,
    cross_ratio_1d,
    delta_from_f,
    f_terms,
    homogeneous,
    line_positions,
    triple_dets,
)

__all__ = [
    "PropagatedInvariants",
    "pair_invariants_jacobian",
    "pair_invariants_covariance",
    "symmetric_pair_invariants_jacobian",
    "symmetric_pair_invariants_covariance",
    "pair_descriptor_covariance",
    "PairTableVariances",
    "pair_table_variances",
    "PairListVariances",
    "pair_list_variances",
    "five_point_invariants_jacobian",
    "five_point_invariants_covariance",
    "cross_ratio_jacobian",
    "cross_ratio_covariance",
    "non_euclidean_distance_jacobian",
    "non_euclidean_distance_covariance",
    "invariant_tolerances",
]


class PropagatedInvariants(NamedTuple):
    """Invariant values with their first-order covariance.

    ``values``: shape ``(k,)``; ``covariance``: shape ``(k, k)``, symmetric,
    in the squared units of the values (the invariants are dimensionless).
    Unpacks as ``values, covariance = ...``.
    """

    values: np.ndarray
    covariance: np.ndarray


# --------------------------------------------------------------------------
# Conic pairs (Example 7) and their symmetric functions (Example 10).


def pair_invariants_jacobian(c1: np.ndarray, c2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(I1, I2)`` and ``d(I1, I2) / d(p1, p2)``, shape ``(2, 12)``.

    ``pN = conic_to_coefficients(cN / ||cN||_F)``; columns 0-5 are ``p1``,
    6-11 are ``p2``.  Raises :class:`GeometryError` for a degenerate conic.
    """
    k1, k2, sim = conditioned_pair(c1, c2)
    inv = np.linalg.inv(sim)
    n1, n2 = _det_normalised(k1), _det_normalised(k2)
    w1, w2 = np.linalg.inv(n1), np.linalg.inv(n2)
    i1, i2 = float(np.trace(w1 @ n2)), float(np.trace(w2 @ n1))
    # Gradients w.r.t. the conditioned, unit-norm matrices k1, k2 (see
    # _matrix_gradient): I1 = Tr(N1^-1 N2) has dI1/dN1 = -N1^-1 N2 N1^-1 and
    # dI1/dN2 = N1^-1; I2 swaps the roles.
    grads = [
        (_matrix_gradient(-w1 @ n2 @ w1, n1, k1), _matrix_gradient(w1, n2, k2)),
        (_matrix_gradient(w2, n1, k1), _matrix_gradient(-w2 @ n1 @ w2, n2, k2)),
    ]
    scale1, scale2 = _conditioned_norm(c1, sim), _conditioned_norm(c2, sim)
    jac = np.empty((2, 12))
    for row, (g1, g2) in enumerate(grads):
        # k = T^-T (c / ||c||) T^-1 / s  =>  dI/d(c/||c||) = T^-1 G T^-T / s.
        jac[row, :6] = _coefficient_gradient(inv @ g1 @ inv.T / scale1)
        jac[row, 6:] = _coefficient_gradient(inv @ g2 @ inv.T / scale2)
    return np.array([i1, i2]), jac


def pair_invariants_covariance(
    c1: np.ndarray, cov1: np.ndarray, c2: np.ndarray, cov2: np.ndarray
) -> PropagatedInvariants:
    """``(I1, I2)`` of two conics and their 2x2 covariance.

    ``cov1``, ``cov2``: 6x6 covariances of the unit-Frobenius coefficients of
    ``c1`` and ``c2`` (module docstring); the conics are independent.
    """
    values, jac = pair_invariants_jacobian(c1, c2)
    return _propagate(values, jac, _block_diag([_as_covariance(cov1, 6, "cov1"), _as_covariance(cov2, 6, "cov2")]))


def symmetric_pair_invariants_jacobian(c1: np.ndarray, c2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(S1, S2) = (I1 + I2, I1 I2)`` and their Jacobian, shape ``(2, 12)``."""
    (i1, i2), jac = pair_invariants_jacobian(c1, c2)
    chain = np.array([[1.0, 1.0], [i2, i1]])
    return np.array([i1 + i2, i1 * i2]), chain @ jac


def symmetric_pair_invariants_covariance(
    c1: np.ndarray, cov1: np.ndarray, c2: np.ndarray, cov2: np.ndarray
) -> PropagatedInvariants:
    """``(S1, S2)`` and their 2x2 covariance; arguments as :func:`pair_invariants_covariance`."""
    values, jac = symmetric_pair_invariants_jacobian(c1, c2)
    return _propagate(values, jac, _block_diag([_as_covariance(cov1, 6, "cov1"), _as_covariance(cov2, 6, "cov2")]))


def pair_descriptor_covariance(
    c1: np.ndarray, cov1: np.ndarray, c2: np.ndarray, cov2: np.ndarray
) -> PropagatedInvariants:
    """``(I1, I2, S1, S2)`` (the values of a ``CONIC_PAIR`` descriptor) and their 4x4 covariance.

    Arguments as :func:`pair_invariants_covariance`.  The covariance is
    singular (rank <= 2): ``S1``, ``S2`` are functions of ``I1``, ``I2``.
    """
    (i1, i2), jac = pair_invariants_jacobian(c1, c2)
    chain = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [i2, i1]])
    cov = _block_diag([_as_covariance(cov1, 6, "cov1"), _as_covariance(cov2, 6, "cov2")])
    return _propagate(np.array([i1, i2, i1 + i2, i1 * i2]), chain @ jac, cov)


class PairTableVariances(NamedTuple):
    """First-order variances of the pair invariants of every ordered pair of a frame's conics.

    ``values[a, b] = I(a, b) = Tr(N_a^-1 N_b)`` (``det N = 1``), so the pair
    ``(a, b)`` has ``I1 = values[a, b]`` and ``I2 = values[b, a]``;
    ``variance[a, b]`` is the variance of ``I(a, b)`` and ``cross[a, b]``
    the covariance of ``I(a, b)`` with ``I(b, a)`` (symmetric).  Squared
    invariant units; the diagonal is meaningless (a conic with itself).
    """

    values: np.ndarray
    variance: np.ndarray
    cross: np.ndarray


#: Where the coefficients (a, b, c, d, e, f) sit in a symmetric matrix
#: gradient: ``Tr(G dC) = sum G[r, c] dp`` for these entries (see
#: :func:`_coefficient_gradient`).
_COEFF_ROWS = np.array([0, 0, 1, 0, 1, 2])
_COEFF_COLS = np.array([0, 1, 1, 2, 2, 2])


class _Conditioned(NamedTuple):
    """A frame's conics in the conditioned frame: ``K = T^T C T`` scaled to ``det = 1`` and what the variances need."""

    norm: np.ndarray  #: (n, 3, 3) ``N = K / s``; the identity where ``K`` is degenerate
    inverse: np.ndarray  #: (n, 3, 3) ``W = N^-1``
    scale: np.ndarray  #: (n,) ``s = det(K)^(1/3)``; 1 where degenerate
    degenerate: np.ndarray  #: (n,) bool, ``det K`` zero or not finite
    covariance: np.ndarray  #: (n, 6, 6) covariances of the coefficients of ``K``


def _conditioned(conics: np.ndarray, covariances: np.ndarray, conditioning: np.ndarray) -> _Conditioned:
    """The conics and their covariances carried to ``K = T^T C T`` (``conditioning`` ``T``), checked for shape."""
    mats = np.asarray(conics, dtype=float)
    covs = np.asarray(covariances, dtype=float)
    n = mats.shape[0]
    if mats.shape != (n, 3, 3) or covs.shape != (n, 6, 6):
        raise InputError(f"need (n, 3, 3) conics and (n, 6, 6) covariances, got {mats.shape} and {covs.shape}")
    sim = np.asarray(conditioning, dtype=float)
    k = sim.T @ ((mats + mats.transpose(0, 2, 1)) / 2) @ sim
    det = np.linalg.det(k)
    bad = ~(np.isfinite(det) & (det != 0))
    s = np.cbrt(np.where(bad, 1.0, det))
    norm = k / s[:, None, None]
    norm[bad] = np.eye(3)
    # The coefficients of K are linear in those of C (p_K = L p_C), so the
    # covariances go to K once per conic and the gradients stay in K.
    lift = _congruence_map(sim)
    return _Conditioned(norm, np.linalg.inv(norm), s, bad, lift @ covs @ lift.T)


def pair_table_variances(conics: np.ndarray, covariances: np.ndarray, conditioning: np.ndarray) -> PairTableVariances:
    """Pair invariants of all ``n (n - 1)`` ordered pairs of ``n`` conics and their first-order variances.

    The same law as :func:`pair_invariants_covariance`, for a whole frame at
    once with a few vectorised products (no per-pair call): ``conics``
    ``(n, 3, 3)`` symmetric matrices at unit Frobenius norm (pixels, either
    sign); ``covariances`` ``(n, 6, 6)`` of their ``conic_to_coefficients``
    (module docstring; conics independent); ``conditioning`` a 3x3
    similarity ``T`` with pixel points ``x = T x'``: the conics are
    evaluated as ``K = T^T C T`` (a similarity leaves the invariants and
    their variances unchanged; it keeps the arithmetic well conditioned, so
    pass one that maps the conics near the unit circle).

    With ``N = K / s``, ``s = det(K)^(1/3)``, ``W = N^-1`` and ``I = I(a, b)``:
    ``dI/dK_a = (-W_a N_b W_a + I W_a / 3) / s_a`` and
    ``dI/dK_b = (W_a - I W_b / 3) / s_b``, carried back to ``C`` by
    ``dI/dC = T (dI/dK) T^T``.  Degenerate conics (``det K = 0``) give NaN
    rows and columns.
    """
    norm, w, s, bad, cov_k = _conditioned(conics, covariances, conditioning)
    n = norm.shape[0]
    values = w.reshape(n, 9) @ norm.transpose(0, 2, 1).reshape(n, 9).T
    # Gradients of I(a, b) w.r.t. the coefficients of K_a (first argument)
    # and of K_b (second), each (n, n, 6).
    w6 = w[:, _COEFF_ROWS, _COEFF_COLS]
    wnw6 = (w[:, None] @ norm[None, :] @ w[:, None])[:, :, _COEFF_ROWS, _COEFF_COLS]
    g_first = (values[:, :, None] * w6[:, None] / 3 - wnw6) / s[:, None, None]
    g_second = (w6[:, None] - values[:, :, None] * w6[None, :] / 3) / s[None, :, None]
    # var I(a, b) = g1[a, b] S_a g1[a, b] + g2[a, b] S_b g2[a, b].
    var_first = np.sum((g_first @ cov_k) * g_first, axis=2)
    g_second_t = g_second.transpose(1, 0, 2)  # [b, a]: I(a, b) w.r.t. conic b, grouped by b
    s_second_t = g_second_t @ cov_k  # [b, a] = S_b g2[a, b]
    variance = var_first + np.sum(s_second_t * g_second_t, axis=2).T
    # cov(I(a, b), I(b, a)) = g1[a, b] S_a g2[b, a] + g2[a, b] S_b g1[b, a]; the terms are transposes.
    cross_a = np.sum(g_first * s_second_t, axis=2)
    cross = cross_a + cross_a.T
    values[bad] = np.nan
    values[:, bad] = np.nan
    variance[bad] = np.nan
    variance[:, bad] = np.nan
    cross[bad] = np.nan
    cross[:, bad] = np.nan
    return PairTableVariances(values, variance, cross)



class PairListVariances(NamedTuple):
    """First-order variances of the pair invariants of listed pairs ``(a, b)`` of a frame's conics.

    Per pair: ``variance1`` of ``I1 = I(a, b)``, ``variance2`` of ``I2 = I(b, a)``
    and ``cross`` their covariance (squared invariant units), as
    :class:`PairTableVariances` holds them at ``[a, b]``, ``[b, a]`` and
    ``[a, b]``; NaN where a conic is degenerate.
    """

    variance1: np.ndarray
    variance2: np.ndarray
    cross: np.ndarray


def pair_list_variances(conics: np.ndarray, covariances: np.ndarray, conditioning: np.ndarray,
                        first: np.ndarray, second: np.ndarray) -> PairListVariances:
    """:func:`pair_table_variances` of the pairs ``(first[k], second[k])`` alone (indices into ``conics``).

    The same law and arguments; the cost grows with the pairs listed rather
    than with the square of the conics.
    """
    norm, w, s, bad, cov_k = _conditioned(conics, covariances, conditioning)
    n = norm.shape[0]
    a, b = np.asarray(first, dtype=np.intp), np.asarray(second, dtype=np.intp)
    if a.shape != b.shape or a.ndim != 1 or (len(a) and (min(a.min(), b.min()) < 0 or max(a.max(), b.max()) >= n)):
        raise InputError(f"pairs must be two equal (k,) arrays of indices below {n}, got shapes {a.shape}, {b.shape}")
    w6 = w[:, _COEFF_ROWS, _COEFF_COLS]

    def gradients(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gradients of ``I(x, y)`` w.r.t. the coefficients of ``K_x`` and of ``K_y``, each (k, 6)."""
        value = np.einsum("kij,kji->k", w[x], norm[y])[:, None]
        wnw6 = (w[x] @ norm[y] @ w[x])[:, _COEFF_ROWS, _COEFF_COLS]
        return (value * w6[x] / 3 - wnw6) / s[x, None], (w6[x] - value * w6[y] / 3) / s[y, None]

    def quadratic(g: np.ndarray, cov: np.ndarray, h: np.ndarray) -> np.ndarray:
        return np.einsum("ki,kij,kj->k", g, cov, h)

    first_ab, second_ab = gradients(a, b)
    first_ba, second_ba = gradients(b, a)
    cov_a, cov_b = cov_k[a], cov_k[b]
    variance1 = quadratic(first_ab, cov_a, first_ab) + quadratic(second_ab, cov_b, second_ab)
    variance2 = quadratic(first_ba, cov_b, first_ba) + quadratic(second_ba, cov_a, second_ba)
    # cov(I(a, b), I(b, a)): K_a enters the first through g1(a, b) and the second through g2(b, a).
    cross = quadratic(first_ab, cov_a, second_ba) + quadratic(second_ab, cov_b, first_ba)
    either = bad[a] | bad[b]
    for out in (variance1, variance2, cross):
        out[either] = np.nan
    return PairListVariances(variance1, variance2, cross)

# --------------------------------------------------------------------------
# Five coplanar points (Example 6, §VI-C).


def five_point_invariants_jacobian(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(I1, I2)`` of five points and ``d(I1, I2) / d(u1, v1, ..., u5, v5)``, shape ``(2, 10)``."""
    pts = as_points(points, 5, "five_point_invariants_jacobian")
    sim = conditioning_similarity([], pts)
    p = homogeneous(pts * sim[0, 0] + sim[:2, 2])
    check_triples(p)
    m = triple_dets(p)
    i1 = m[4, 3, 1] * m[5, 2, 1] / (m[4, 2, 1] * m[5, 3, 1])
    i2 = m[4, 2, 1] * m[5, 3, 2] / (m[4, 3, 2] * m[5, 2, 1])
    # d log I = sum of +- d log Mijk; d Mijk / d p_i = p_j x p_k (cyclic).
    logs = {
        0: [((4, 3, 1), 1), ((5, 2, 1), 1), ((4, 2, 1), -1), ((5, 3, 1), -1)],
        1: [((4, 2, 1), 1), ((5, 3, 2), 1), ((4, 3, 2), -1), ((5, 2, 1), -1)],
    }
    jac = np.zeros((2, 10))
    for row, terms in logs.items():
        grad = np.zeros((5, 3))
        for (i, j, k), sign in terms:
            a, b, c = i - 1, j - 1, k - 1
            grad[a] += sign * np.cross(p[b], p[c]) / m[i, j, k]
            grad[b] += sign * np.cross(p[c], p[a]) / m[i, j, k]
            grad[c] += sign * np.cross(p[a], p[b]) / m[i, j, k]
        jac[row] = (grad[:, :2] * sim[0, 0]).reshape(-1)
    jac[0] *= i1
    jac[1] *= i2
    return np.array([i1, i2]), jac


def five_point_invariants_covariance(points: np.ndarray, point_covariances: np.ndarray) -> PropagatedInvariants:
    """``(I1, I2)`` of five points and their 2x2 covariance.

    ``point_covariances``: shape ``(5, 2, 2)``, the covariance of each point
    ``(u, v)`` in units^2 (e.g. ``sigma^2 * np.eye(2)`` for isotropic
    corner noise of ``sigma`` px).
    """
    values, jac = five_point_invariants_jacobian(points)
    return _propagate(values, jac, _point_covariances(point_covariances, 5))


# --------------------------------------------------------------------------
# Cross ratio of four collinear points (Example 1, §VI-B).


def cross_ratio_jacobian(points: np.ndarray, collinearity_tol: float = 1e-2) -> tuple[float, np.ndarray]:
    """Cross ratio and ``d cr / d(u_A, v_A, ..., u_D, v_D)``, shape ``(8,)``.

    To first order only the displacement of each point along the line
    changes the cross ratio (moving a point off the line tilts the fitted
    line, which moves the positions only to second order), so the gradient
    of each point is ``d cr / d t_i`` times the line direction.
    """
    pts = as_points(points, 4, "cross_ratio_jacobian")
    t = line_positions(pts, collinearity_tol)
    centred = pts - pts.mean(axis=0)
    direction = np.linalg.svd(centred)[2][0]
    extent = float(np.ptp(centred @ direction))
    if float(np.dot(centred @ direction, t)) < 0:
        direction = -direction
    a, b, c, d = t
    cr = cross_ratio_1d(t)
    # d log cr / d t for cr = (c - a)(d - b) / ((c - b)(d - a)).
    dlog = np.array(
        [1 / (d - a) - 1 / (c - a), 1 / (c - b) - 1 / (d - b), 1 / (c - a) - 1 / (c - b), 1 / (d - b) - 1 / (d - a)]
    )
    jac = (cr * dlog / extent)[:, None] * direction[None, :]
    return cr, jac.reshape(-1)


def cross_ratio_covariance(
    points: np.ndarray, point_covariances: np.ndarray, collinearity_tol: float = 1e-2
) -> PropagatedInvariants:
    """Cross ratio (shape ``(1,)``) and its 1x1 variance from ``(4, 2, 2)`` point covariances."""
    cr, jac = cross_ratio_jacobian(points, collinearity_tol)
    return _propagate(np.array([cr]), jac[None, :], _point_covariances(point_covariances, 4))


# --------------------------------------------------------------------------
# Non-Euclidean distance with a distinguished conic (Eq. 3, Eq. 13).


def non_euclidean_distance_jacobian(conic: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> tuple[float, np.ndarray]:
    """``delta(x1, x2)`` and ``d delta / d(p, u1, v1, u2, v2)``, shape ``(10,)``.

    ``p = conic_to_coefficients(conic / ||conic||_F)`` (columns 0-5); the
    points follow.  Raises :class:`GeometryError` where ``delta`` is not
    differentiable: ``delta = 0`` (``f = 1``, coincident points) and
    ``f = 0`` (``delta = pi/2``).
    """
    c, sim, p1, p2 = conditioned_conic_points(conic, x1, x2)
    f, a, b, d = f_terms(c, p1, p2)
    delta = delta_from_f(f)
    edge = f * abs(f - 1)
    if edge <= 1e-12:
        raise GeometryError(
            f"non-Euclidean distance is not differentiable at f = {f:.6g} (delta = {delta:.3g}); "
            "first-order propagation is undefined"
        )
    # d delta / d f: acosh(sqrt f) for f > 1, acos(sqrt f) for f < 1.
    ddelta_df = (1.0 if f > 1 else -1.0) / (2 * np.sqrt(edge))
    # log f = 2 log a - log b - log d.
    g_conic = (np.outer(p1, p2) + np.outer(p2, p1)) / a - np.outer(p1, p1) / b - np.outer(p2, p2) / d
    g_p1 = 2 * (c @ p2) / a - 2 * (c @ p1) / b
    g_p2 = 2 * (c @ p1) / a - 2 * (c @ p2) / d
    inv = np.linalg.inv(sim)
    scale = _conditioned_norm(conic, sim)
    jac = np.empty(10)
    jac[:6] = _coefficient_gradient(inv @ g_conic @ inv.T / scale)
    jac[6:8] = g_p1[:2] * sim[0, 0]
    jac[8:] = g_p2[:2] * sim[0, 0]
    return delta, jac * f * ddelta_df


def non_euclidean_distance_covariance(
    conic: np.ndarray,
    conic_covariance: np.ndarray,
    x1: np.ndarray,
    x1_covariance: np.ndarray,
    x2: np.ndarray,
    x2_covariance: np.ndarray,
) -> PropagatedInvariants:
    """``delta(x1, x2)`` (shape ``(1,)``) and its 1x1 variance.

    ``conic_covariance``: 6x6, of the unit-Frobenius coefficients; the point
    covariances are 2x2.  Conic and points are independent.
    """
    delta, jac = non_euclidean_distance_jacobian(conic, x1, x2)
    cov = _block_diag(
        [
            _as_covariance(conic_covariance, 6, "conic_covariance"),
            _as_covariance(x1_covariance, 2, "x1_covariance"),
            _as_covariance(x2_covariance, 2, "x2_covariance"),
        ]
    )
    return _propagate(np.array([delta]), jac[None, :], cov)


def invariant_tolerances(covariance: np.ndarray, sigmas: float = 3.0) -> np.ndarray:
    """Per-invariant half-widths ``sigmas * sqrt(diag(covariance))``, shape ``(k,)``.

    For a model base that matches each model's invariants within their own
    propagated uncertainty rather than one global tolerance.
    """
    cov = np.asarray(covariance, dtype=float)
    if cov.ndim != 2 or cov.shape[0] != cov.shape[1]:
        raise InputError(f"covariance must be a square matrix, got shape {cov.shape}")
    if not (np.isfinite(sigmas) and sigmas > 0):
        raise InputError(f"sigmas must be a positive number, got {sigmas}")
    return sigmas * np.sqrt(np.clip(np.diag(_as_covariance(cov, cov.shape[0], "covariance")), 0, None))


# --------------------------------------------------------------------------
# Private helpers.


def _det_normalised(k: np.ndarray) -> np.ndarray:
    return k / np.cbrt(np.linalg.det(k))


def _matrix_gradient(grad_n: np.ndarray, n: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Gradient w.r.t. ``k`` of a function with gradient ``grad_n`` w.r.t. ``n = k / det(k)^(1/3)``.

    ``dn = dk / s - n Tr(k^-1 dk) / 3`` with ``s = det(k)^(1/3)`` gives
    ``G_k = (G_n - Tr(G_n n) n^-1 / 3) / s``.
    """
    s = np.cbrt(np.linalg.det(k))
    g = (grad_n - np.trace(grad_n @ n) * np.linalg.inv(n) / 3) / s
    return (g + g.T) / 2


def _coefficient_gradient(grad: np.ndarray) -> np.ndarray:
    """Gradient w.r.t. ``(a, b, c, d, e, f)`` from a symmetric matrix gradient.

    ``Tr(G dC)`` with ``dC = [[da, db/2, dd/2], [db/2, dc, de/2], [dd/2, de/2, df]]``.
    """
    return np.array([grad[0, 0], grad[0, 1], grad[1, 1], grad[0, 2], grad[1, 2], grad[2, 2]])


def _congruence_map(sim: np.ndarray) -> np.ndarray:
    """6x6 ``L`` with ``coefficients(T^T C T) = L coefficients(C)`` (layout of :func:`_coefficient_gradient`)."""
    lift = np.empty((6, 6))
    for col in range(6):
        basis = np.zeros(6)
        basis[col] = 1.0
        a, b, c, d, e, f = basis
        mat = np.array([[a, b / 2, d / 2], [b / 2, c, e / 2], [d / 2, e / 2, f]])
        out = sim.T @ mat @ sim
        lift[:, col] = [out[0, 0], 2 * out[0, 1], out[1, 1], 2 * out[0, 2], 2 * out[1, 2], out[2, 2]]
    return lift


def _conditioned_norm(conic: np.ndarray, sim: np.ndarray) -> float:
    """``||T^-T C T^-1||_F`` for ``C`` the symmetrised ``conic`` at unit norm: the scale divided out."""
    inv = np.linalg.inv(sim)
    mat = np.asarray(conic, dtype=float)
    mat = (mat + mat.T) / 2
    mat = mat / np.linalg.norm(mat)
    return float(np.linalg.norm(inv.T @ mat @ inv))


def _as_covariance(cov: np.ndarray, size: int, what: str) -> np.ndarray:
    mat = np.asarray(cov, dtype=float)
    if mat.shape != (size, size):
        raise InputError(f"{what} must be a {size}x{size} covariance, got shape {mat.shape}")
    if not np.all(np.isfinite(mat)):
        raise InputError(f"{what} has NaN or infinite entries: {mat.tolist()}")
    scale = float(np.abs(mat).max())
    if float(np.abs(mat - mat.T).max()) > 1e-9 * scale:
        raise InputError(f"{what} is not symmetric: {mat.tolist()}")
    return mat


def _point_covariances(covs: np.ndarray, count: int) -> np.ndarray:
    arr = np.asarray(covs, dtype=float)
    if arr.shape != (count, 2, 2):
        raise InputError(f"point covariances must have shape ({count}, 2, 2), got {arr.shape}")
    return _block_diag([_as_covariance(arr[i], 2, f"covariance of point {i + 1}") for i in range(count)])


def _block_diag(blocks: list[np.ndarray]) -> np.ndarray:
    size = sum(b.shape[0] for b in blocks)
    out = np.zeros((size, size))
    at = 0
    for block in blocks:
        n = block.shape[0]
        out[at : at + n, at : at + n] = block
        at += n
    return out


def _propagate(values: np.ndarray, jac: np.ndarray, cov: np.ndarray) -> PropagatedInvariants:
    out = jac @ cov @ jac.T
    return PropagatedInvariants(np.asarray(values, dtype=float), (out + out.T) / 2)
