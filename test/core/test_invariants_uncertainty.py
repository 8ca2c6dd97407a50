"""First-order propagation of error: analytic Jacobians vs finite differences and Monte-Carlo.

Tolerances: Jacobians agree with central differences to 1e-6 of their
largest entry; propagated covariances agree with the sample covariance of
seeded Monte-Carlo runs to within a few times the sampling error (stated per
test), at noise levels small enough for first order to hold.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.conic import (
    Ellipse,
    conic_from_coefficients,
    conic_to_coefficients,
    ellipse_to_matrix,
    sample_ellipse,
    transform_conic,
)
from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.invariants.projective import (
    conic_pair_invariants,
    cross_ratio,
    five_point_invariants,
    non_euclidean_distance,
    symmetric_pair_invariants,
)
from invariant_recognition.invariants.uncertainty import (
    PropagatedInvariants,
    cross_ratio_covariance,
    cross_ratio_jacobian,
    five_point_invariants_covariance,
    five_point_invariants_jacobian,
    invariant_tolerances,
    non_euclidean_distance_covariance,
    non_euclidean_distance_jacobian,
    pair_descriptor_covariance,
    pair_invariants_covariance,
    pair_invariants_jacobian,
    pair_list_variances,
    pair_table_variances,
    symmetric_pair_invariants_covariance,
    symmetric_pair_invariants_jacobian,
)

C1 = ellipse_to_matrix(Ellipse(0.3, -0.2, 1.5, 0.8, 0.4))
C2 = ellipse_to_matrix(Ellipse(2.5, 1.0, 0.9, 0.6, -0.7))
PENTAGON = np.array([[0.0, 1.0], [-0.95, 0.31], [-0.59, -0.81], [0.59, -0.81], [0.95, 0.31]]) * 50 + [320, 240]
LINE = np.array([10.0, -4.0]) + np.outer([0.0, 13.0, 20.0, 55.0], [math.cos(0.7), math.sin(0.7)])
# A homography to pixel coordinates (far from the origin, px units).
HOM = np.array([[700.0, 30.0, 320.0], [-20.0, 690.0, 240.0], [0.05, -0.08, 1.0]])


def coefficients(c: np.ndarray) -> np.ndarray:
    return conic_to_coefficients(c / np.linalg.norm(c))


def numeric_jacobian(func, x: np.ndarray, step: float) -> np.ndarray:
    """Central differences of ``func`` (vector out) at ``x``, step relative to each ``|x_i|``.

    Conic coefficients in pixels span many orders of magnitude (``a`` ~ 1e-6,
    ``f`` ~ 1), so each component gets ``step * |x_i|`` (floored at 1e-6 of the largest).
    """
    x = np.asarray(x, dtype=float)
    steps = step * np.maximum(np.abs(x), 1e-6 * float(np.abs(x).max()))
    cols = []
    for i, h in enumerate(steps):
        dx = np.zeros_like(x)
        dx[i] = h
        cols.append((np.atleast_1d(func(x + dx)) - np.atleast_1d(func(x - dx))) / (2 * h))
    return np.column_stack(cols)


def assert_jacobians_match(analytic: np.ndarray, numeric: np.ndarray) -> None:
    scale = np.abs(analytic).max()
    assert np.abs(analytic - numeric).max() <= 1e-6 * scale


# --- Jacobians vs finite differences -----------------------------------------


@pytest.mark.parametrize("hom", [np.eye(3), HOM], ids=["plane", "pixels"])
def test_pair_jacobian_matches_finite_differences(hom: np.ndarray) -> None:
    c1, c2 = transform_conic(C1, hom), transform_conic(C2, hom)
    p = np.concatenate([coefficients(c1), coefficients(c2)])

    def pair(x: np.ndarray) -> np.ndarray:
        return np.array(conic_pair_invariants(conic_from_coefficients(*x[:6]), conic_from_coefficients(*x[6:])))

    values, jac = pair_invariants_jacobian(c1, c2)
    assert values == pytest.approx(conic_pair_invariants(c1, c2), rel=1e-9)
    assert_jacobians_match(jac, numeric_jacobian(pair, p, 1e-6))


def test_pair_jacobian_is_orthogonal_to_the_scale_direction() -> None:
    # The invariants do not depend on the scale of either conic (Euler: J p = 0).
    _, jac = pair_invariants_jacobian(C1, C2)
    assert np.abs(jac[:, :6] @ coefficients(C1)).max() < 1e-10 * np.abs(jac).max()
    assert np.abs(jac[:, 6:] @ coefficients(C2)).max() < 1e-10 * np.abs(jac).max()


def test_pair_jacobian_does_not_depend_on_the_sign_or_scale_given() -> None:
    # cov refers to the unit-Frobenius coefficients, so -5 C gives the same
    # Jacobian up to the sign of that conic's block.
    _, jac = pair_invariants_jacobian(C1, C2)
    _, flipped = pair_invariants_jacobian(-5.0 * C1, C2)
    assert np.allclose(flipped[:, :6], -jac[:, :6], rtol=1e-9, atol=0)
    assert np.allclose(flipped[:, 6:], jac[:, 6:], rtol=1e-9, atol=0)


def test_symmetric_pair_jacobian_matches_finite_differences() -> None:
    p = np.concatenate([coefficients(C1), coefficients(C2)])

    def sym(x: np.ndarray) -> np.ndarray:
        return np.array(symmetric_pair_invariants(conic_from_coefficients(*x[:6]), conic_from_coefficients(*x[6:])))

    values, jac = symmetric_pair_invariants_jacobian(C1, C2)
    assert values == pytest.approx(symmetric_pair_invariants(C1, C2), rel=1e-9)
    assert_jacobians_match(jac, numeric_jacobian(sym, p, 1e-6))


def test_five_point_jacobian_matches_finite_differences() -> None:
    values, jac = five_point_invariants_jacobian(PENTAGON)
    assert values == pytest.approx(five_point_invariants(PENTAGON), rel=1e-12)
    numeric = numeric_jacobian(lambda x: np.array(five_point_invariants(x.reshape(5, 2))), PENTAGON.reshape(-1), 1e-7)
    assert_jacobians_match(jac, numeric)


def test_cross_ratio_jacobian_matches_finite_differences() -> None:
    cr, jac = cross_ratio_jacobian(LINE)
    assert cr == pytest.approx(cross_ratio(LINE), rel=1e-12)
    numeric = numeric_jacobian(lambda x: cross_ratio(x.reshape(4, 2)), LINE.reshape(-1), 1e-7)
    assert_jacobians_match(jac[None, :], numeric)


@pytest.mark.parametrize(
    ("x1", "x2"), [([0.1, 0.2], [0.9, -0.3]), ([3.0, 0.5], [-2.0, 2.5])], ids=["inside-cosh", "outside-cos"]
)
def test_distance_jacobian_matches_finite_differences(x1: list[float], x2: list[float]) -> None:
    conic = transform_conic(C1, HOM)
    u1, u2 = [_map(HOM, np.array(x)) for x in (x1, x2)]
    delta, jac = non_euclidean_distance_jacobian(conic, u1, u2)
    assert delta == pytest.approx(non_euclidean_distance(conic, u1, u2), rel=1e-12)
    # Conic coefficients and pixel coordinates differ in scale: difference
    # each block with its own step.
    p = coefficients(conic)
    num_conic = numeric_jacobian(lambda x: non_euclidean_distance(conic_from_coefficients(*x), u1, u2), p, 1e-6)
    pts = np.concatenate([u1, u2])
    num_pts = numeric_jacobian(lambda x: non_euclidean_distance(conic, x[:2], x[2:]), pts, 1e-7)
    assert_jacobians_match(jac[None, :6], num_conic)
    assert_jacobians_match(jac[None, 6:], num_pts)


def _map(hom: np.ndarray, x: np.ndarray) -> np.ndarray:
    h = hom @ np.append(x, 1.0)
    return h[:2] / h[2]


# --- Monte-Carlo ----------------------------------------------------------------


def _fit_conic(pts: np.ndarray) -> np.ndarray:
    """Algebraic least-squares conic (smallest singular vector), unit Frobenius matrix."""
    x, y = pts[:, 0], pts[:, 1]
    design = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
    conic = conic_from_coefficients(*np.linalg.svd(design)[2][-1])
    return conic / np.linalg.norm(conic)


def test_pair_covariance_matches_monte_carlo_of_noisy_conic_fits() -> None:
    # Noisy edge points (sigma = 0.004 plane units) on both ellipses -> fitted
    # conics; the sample covariance of the fitted coefficients, propagated,
    # must give the sample covariance of the fitted conics' invariants.
    rng = np.random.default_rng(11)
    truth = [C1, C2]
    ellipses = [Ellipse(0.3, -0.2, 1.5, 0.8, 0.4), Ellipse(2.5, 1.0, 0.9, 0.6, -0.7)]
    fits: list[list[np.ndarray]] = [[], []]
    values = []
    for _ in range(1500):
        pair = []
        for k, e in enumerate(ellipses):
            pts = sample_ellipse(e, 40) + rng.normal(0, 0.004, size=(40, 2))
            fitted = _fit_conic(pts)
            fitted *= np.sign(np.sum(fitted * truth[k]))  # same sign as the truth
            fits[k].append(conic_to_coefficients(fitted))
            pair.append(fitted)
        values.append(conic_pair_invariants(*pair))
    cov1, cov2 = (np.cov(np.array(f).T) for f in fits)
    result = pair_invariants_covariance(C1, cov1, C2, cov2)
    assert isinstance(result, PropagatedInvariants)
    empirical = np.cov(np.array(values).T)
    assert result.values == pytest.approx(conic_pair_invariants(C1, C2), rel=1e-12)
    # First order vs the same samples: agreement to 5 % (second-order terms
    # at this noise level are ~1 %).
    assert np.sqrt(np.diag(result.covariance)) == pytest.approx(np.sqrt(np.diag(empirical)), rel=0.05)
    corr = result.covariance[0, 1] / np.sqrt(result.covariance[0, 0] * result.covariance[1, 1])
    corr_mc = empirical[0, 1] / np.sqrt(empirical[0, 0] * empirical[1, 1])
    assert corr == pytest.approx(corr_mc, abs=0.05)


def _sampled_coefficients(
    rng: np.random.Generator, conic: np.ndarray, sigma: float, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Coefficient samples around ``conic`` with an anisotropic covariance in its tangent space."""
    p = coefficients(conic)
    basis = np.linalg.svd(np.eye(6) - np.outer(p, p))[0][:, :5]
    root = basis @ np.diag(sigma * np.array([1.0, 0.7, 0.5, 0.3, 0.2]))
    cov = root @ root.T
    return p + rng.standard_normal((n, 5)) @ root.T, cov


def test_symmetric_pair_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(12)
    n = 4000
    s1, cov1 = _sampled_coefficients(rng, C1, 2e-4, n)
    s2, cov2 = _sampled_coefficients(rng, C2, 2e-4, n)
    samples = np.array(
        [symmetric_pair_invariants(conic_from_coefficients(*a), conic_from_coefficients(*b)) for a, b in zip(s1, s2)]
    )
    result = symmetric_pair_invariants_covariance(C1, cov1, C2, cov2)
    # Sampling error of a std from 4000 draws: ~1.1 %; tolerance 5 %.
    assert np.sqrt(np.diag(result.covariance)) == pytest.approx(samples.std(axis=0, ddof=1), rel=0.05)


def test_pair_descriptor_covariance_stacks_both_pairs() -> None:
    cov = np.eye(6) * 1e-8
    full = pair_descriptor_covariance(C1, cov, C2, cov)
    pair = pair_invariants_covariance(C1, cov, C2, cov)
    sym = symmetric_pair_invariants_covariance(C1, cov, C2, cov)
    assert full.values == pytest.approx(np.concatenate([pair.values, sym.values]), rel=1e-12)
    assert np.allclose(full.covariance[:2, :2], pair.covariance, rtol=1e-9, atol=0)
    assert np.allclose(full.covariance[2:, 2:], sym.covariance, rtol=1e-9, atol=0)
    assert np.linalg.matrix_rank(full.covariance, tol=1e-9 * np.abs(full.covariance).max()) == 2


def _point_covs(rng: np.random.Generator, count: int, sigma: float) -> np.ndarray:
    """Random anisotropic 2x2 covariances with standard deviations near ``sigma``."""
    covs = []
    for _ in range(count):
        a = rng.uniform(0, math.pi)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        covs.append(rot @ np.diag([sigma**2, (0.5 * sigma) ** 2]) @ rot.T)
    return np.array(covs)


def _noisy(rng: np.random.Generator, pts: np.ndarray, covs: np.ndarray, n: int) -> np.ndarray:
    roots = np.linalg.cholesky(covs)
    return pts[None] + np.einsum("kij,nkj->nki", roots, rng.standard_normal((n,) + pts.shape))


@pytest.mark.slow
def test_five_point_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(13)
    covs = _point_covs(rng, 5, 0.05)  # px^2: corners localised to ~0.05 px
    samples = np.array([five_point_invariants(p) for p in _noisy(rng, PENTAGON, covs, 4000)])
    result = five_point_invariants_covariance(PENTAGON, covs)
    assert np.sqrt(np.diag(result.covariance)) == pytest.approx(samples.std(axis=0, ddof=1), rel=0.05)
    corr = result.covariance[0, 1] / np.sqrt(result.covariance[0, 0] * result.covariance[1, 1])
    assert corr == pytest.approx(np.corrcoef(samples.T)[0, 1], abs=0.05)


def test_cross_ratio_covariance_matches_monte_carlo() -> None:
    # Noise across the line as well as along it: only the along-line part counts.
    rng = np.random.default_rng(14)
    covs = _point_covs(rng, 4, 0.05)
    samples = np.array([cross_ratio(p) for p in _noisy(rng, LINE, covs, 4000)])  # offsets < 0.3 px
    result = cross_ratio_covariance(LINE, covs)
    assert result.values.shape == (1,) and result.covariance.shape == (1, 1)
    assert math.sqrt(result.covariance[0, 0]) == pytest.approx(samples.std(ddof=1), rel=0.05)


def test_distance_covariance_matches_monte_carlo() -> None:
    # Plane units: coefficient noise 2e-4 (unit Frobenius), point noise 0.002.
    rng = np.random.default_rng(15)
    conic = C1
    x1, x2 = np.array([0.1, 0.2]), np.array([0.9, -0.3])
    cs, ccov = _sampled_coefficients(rng, conic, 2e-4, 4000)
    pcov = _point_covs(rng, 2, 0.002)
    pts = _noisy(rng, np.array([x1, x2]), pcov, 4000)
    samples = np.array([non_euclidean_distance(conic_from_coefficients(*c), p[0], p[1]) for c, p in zip(cs, pts)])
    result = non_euclidean_distance_covariance(conic, ccov, x1, pcov[0], x2, pcov[1])
    assert result.values[0] == pytest.approx(non_euclidean_distance(conic, x1, x2), rel=1e-12)
    assert math.sqrt(result.covariance[0, 0]) == pytest.approx(samples.std(ddof=1), rel=0.05)


def test_invariant_tolerances_are_sigmas_times_the_standard_deviations() -> None:
    cov = np.array([[4.0e-4, 1.0e-4], [1.0e-4, 9.0e-4]])
    assert invariant_tolerances(cov, sigmas=2.5) == pytest.approx([2.5 * 0.02, 2.5 * 0.03], rel=1e-12)


# --- rejection paths ----------------------------------------------------------


def test_covariance_of_the_wrong_shape_is_rejected() -> None:
    with pytest.raises(InputError, match=r"cov2 must be a 6x6 covariance, got shape \(5, 5\)"):
        pair_invariants_covariance(C1, np.eye(6), C2, np.eye(5))


def test_covariance_with_nan_is_rejected() -> None:
    bad = np.eye(6)
    bad[2, 2] = np.nan
    with pytest.raises(InputError, match="cov1 has NaN"):
        symmetric_pair_invariants_covariance(C1, bad, C2, np.eye(6))


def test_asymmetric_covariance_is_rejected() -> None:
    bad = np.eye(2)
    bad[0, 1] = 0.5
    with pytest.raises(InputError, match="x1_covariance is not symmetric"):
        non_euclidean_distance_covariance(C1, np.eye(6), [0.1, 0.2], bad, [0.9, -0.3], np.eye(2))


def test_point_covariances_of_the_wrong_shape_are_rejected() -> None:
    with pytest.raises(InputError, match=r"shape \(5, 2, 2\), got \(5, 2\)"):
        five_point_invariants_covariance(PENTAGON, np.ones((5, 2)))


def test_degenerate_conic_is_rejected_by_the_pair_jacobian() -> None:
    with pytest.raises(GeometryError, match="first conic is degenerate"):
        pair_invariants_jacobian(np.diag([1.0, -1.0, 0.0]), C2)


def test_collinear_points_are_rejected_by_the_five_point_jacobian() -> None:
    pts = PENTAGON.copy()
    pts[4] = (pts[0] + pts[1]) / 2
    with pytest.raises(GeometryError, match="points 1, 2, 5 are collinear"):
        five_point_invariants_jacobian(pts)


def test_coincident_points_are_rejected_by_the_cross_ratio_jacobian() -> None:
    pts = LINE.copy()
    pts[3] = pts[0]
    with pytest.raises(GeometryError, match="points A and D coincide"):
        cross_ratio_jacobian(pts)


def test_distance_jacobian_is_refused_at_zero_distance() -> None:
    with pytest.raises(GeometryError, match="not differentiable"):
        non_euclidean_distance_jacobian(C1, [0.3, -0.2], [0.3, -0.2])


def test_invariant_tolerances_reject_a_non_square_matrix() -> None:
    with pytest.raises(InputError, match=r"square matrix, got shape \(2, 3\)"):
        invariant_tolerances(np.ones((2, 3)))


def test_invariant_tolerances_reject_a_bad_sigma_count() -> None:
    with pytest.raises(InputError, match="sigmas must be a positive number, got -1"):
        invariant_tolerances(np.eye(2), sigmas=-1.0)


# --- all pairs of a frame at once --------------------------------------------


def test_pair_table_matches_the_per_pair_covariance() -> None:
    """Every ordered pair of five pixel conics: values, variances and cross terms to 1e-9 relative."""
    rng = np.random.default_rng(4)
    mats, covs = [], []
    for k in range(5):
        ellipse = Ellipse(rng.uniform(80, 560), rng.uniform(60, 420), rng.uniform(8, 60), rng.uniform(2, 8),
                          rng.uniform(0, math.pi))
        mat = ellipse_to_matrix(ellipse)
        mats.append(mat / np.linalg.norm(mat) * (-1) ** k)  # either sign
        root = rng.normal(size=(6, 6)) * 1e-4
        covs.append(root @ root.T)
    sim = np.array([[40.0, 0.0, 320.0], [0.0, 40.0, 240.0], [0.0, 0.0, 1.0]])
    table = pair_table_variances(np.array(mats), np.array(covs), sim)
    for a in range(5):
        for b in range(a + 1, 5):
            values, cov = pair_invariants_covariance(mats[a], covs[a], mats[b], covs[b])
            assert table.values[a, b] == pytest.approx(values[0], rel=1e-9)
            assert table.values[b, a] == pytest.approx(values[1], rel=1e-9)
            assert table.variance[a, b] == pytest.approx(cov[0, 0], rel=1e-9)
            assert table.variance[b, a] == pytest.approx(cov[1, 1], rel=1e-9)
            assert table.cross[a, b] == pytest.approx(cov[0, 1], rel=1e-9, abs=1e-9 * math.sqrt(cov[0, 0] * cov[1, 1]))
            assert table.cross[b, a] == table.cross[a, b]


def test_pair_table_does_not_depend_on_the_conditioning() -> None:
    mats = np.array([coefficients_matrix(C1), coefficients_matrix(C2)])
    covs = np.array([np.eye(6) * 1e-6, np.diag([1e-6, 2e-6, 1e-6, 3e-6, 1e-6, 1e-6])])
    one = pair_table_variances(mats, covs, np.eye(3))
    other = pair_table_variances(mats, covs, np.array([[2.0, 0.0, 1.0], [0.0, 2.0, 0.5], [0.0, 0.0, 1.0]]))
    for field in ("values", "variance", "cross"):
        got, want = getattr(other, field), getattr(one, field)
        off = ~np.eye(2, dtype=bool)
        assert np.allclose(got[off], want[off], rtol=1e-9)


def test_pair_table_marks_a_degenerate_conic_nan() -> None:
    line_pair = np.diag([1.0, -1.0, 0.0]) / math.sqrt(2)
    mats = np.array([coefficients_matrix(C1), line_pair, coefficients_matrix(C2)])
    table = pair_table_variances(mats, np.stack([np.eye(6) * 1e-6] * 3), np.eye(3))
    assert np.all(np.isnan(table.values[1])) and np.all(np.isnan(table.variance[:, 1]))
    assert math.isfinite(table.values[0, 2]) and math.isfinite(table.variance[2, 0])


def test_pair_table_rejects_mismatched_shapes() -> None:
    with pytest.raises(InputError, match="covariances"):
        pair_table_variances(np.stack([C1, C2]), np.zeros((3, 6, 6)), np.eye(3))



def test_pair_list_gives_the_table_at_the_pairs_listed() -> None:
    rng = np.random.default_rng(9)
    mats, covs = [], []
    for k in range(6):
        ellipse = Ellipse(rng.uniform(80, 560), rng.uniform(60, 420), rng.uniform(8, 60), rng.uniform(2, 8),
                          rng.uniform(0, math.pi))
        mat = ellipse_to_matrix(ellipse)
        mats.append(mat / np.linalg.norm(mat) * (-1) ** k)
        root = rng.normal(size=(6, 6)) * 1e-4
        covs.append(root @ root.T)
    mats[4] = np.diag([1.0, -1.0, 0.0]) / math.sqrt(2)  # degenerate: NaN wherever it takes part
    sim = np.array([[40.0, 0.0, 320.0], [0.0, 40.0, 240.0], [0.0, 0.0, 1.0]])
    first, second = np.array([0, 3, 1, 5, 4, 2]), np.array([2, 1, 5, 0, 3, 3])
    table = pair_table_variances(np.array(mats), np.array(covs), sim)
    listed = pair_list_variances(np.array(mats), np.array(covs), sim, first, second)
    for got, want in ((listed.variance1, table.variance[first, second]), (listed.variance2, table.variance[second, first]),
                      (listed.cross, table.cross[first, second])):
        assert np.array_equal(np.isnan(got), np.isnan(want)) and np.isnan(got).sum() == 1
        finite = ~np.isnan(want)
        assert np.allclose(got[finite], want[finite], rtol=1e-12, atol=0)


def test_pair_list_rejects_indices_out_of_range() -> None:
    mats = np.array([coefficients_matrix(C1), coefficients_matrix(C2)])
    with pytest.raises(InputError, match="indices below 2"):
        pair_list_variances(mats, np.zeros((2, 6, 6)), np.eye(3), np.array([0]), np.array([2]))


def test_pair_list_rejects_mismatched_shapes() -> None:
    with pytest.raises(InputError, match="covariances"):
        pair_list_variances(np.stack([C1, C2]), np.zeros((3, 6, 6)), np.eye(3), np.array([0]), np.array([1]))

def coefficients_matrix(c: np.ndarray) -> np.ndarray:
    return c / np.linalg.norm(c)
