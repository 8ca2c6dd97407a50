"""Conic fitting: exact recovery, geometric residuals, bias, covariance, exactness, Theorem 1."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.conic import (
    Ellipse,
    conic_to_coefficients,
    ellipse_to_matrix,
    is_ellipse,
    matrix_to_ellipse,
    sample_ellipse,
    transform_conic,
)
from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.detection.fitting import (
    FIT_METHODS,
    MOMENT_POWERS,
    FitParams,
    SetMoments,
    coefficient_covariance,
    coefficient_covariances,
    fit_conic,
    fit_conics,
    fit_conics_and_invariants,
    fit_invariant,
    fit_invariants,
    fit_matrix,
    geometric_distances,
    is_exact,
    moment_covariances,
    scatter_eigen_ratio,
    set_moments,
    use_compiled_kernel,
)

TRUTH = Ellipse(320.3, 240.7, 60.0, 30.0, 0.4)


def _same_conic(c1: np.ndarray, c2: np.ndarray) -> float:
    """Relative Frobenius difference of two conics, up to scale and sign."""
    a, b = c1 / np.linalg.norm(c1), c2 / np.linalg.norm(c2)
    return float(min(np.linalg.norm(a - b), np.linalg.norm(a + b)))


def _arc(ellipse: Ellipse, arc_deg: float, count: int, noise: float, rng: np.random.Generator, start: float = 0.3) -> np.ndarray:
    pts = sample_ellipse(ellipse, count, start, start + math.radians(arc_deg))
    return pts + rng.normal(0.0, noise, pts.shape)


def _superellipse(a: float, b: float, power: float, count: int) -> np.ndarray:
    """Points of |x/a|^p + |y/b|^p = 1 (p = 4: a rounded rectangle, not a conic)."""
    t = np.linspace(0, 2 * math.pi, count, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    return np.column_stack([a * np.sign(c) * np.abs(c) ** (2 / power), b * np.sign(s) * np.abs(s) ** (2 / power)])


@pytest.mark.parametrize("method", ["hyper", "taubin", "direct", "invariant"])
@pytest.mark.parametrize("arc", [90.0, 360.0])
def test_numpy_methods_recover_noise_free_conics_exactly(method: str, arc: float) -> None:
    pts = sample_ellipse(TRUTH, 80, 0.3, 0.3 + math.radians(arc))
    assert _same_conic(fit_matrix(pts, method), ellipse_to_matrix(TRUTH)) <= 1e-8


@pytest.mark.parametrize("method", ["ams", "direct_cv"])
def test_opencv_methods_recover_noise_free_conics_to_float32_precision(method: str) -> None:
    pts = sample_ellipse(TRUTH, 80)
    assert _same_conic(fit_matrix(pts, method), ellipse_to_matrix(TRUTH)) <= 1e-5


def test_numpy_halir_flusser_matches_opencv_below_its_fallback_size() -> None:
    # Under ~100 points cv2.fitEllipseDirect runs its own Halir-Flusser code.
    pts = _arc(TRUTH, 120, 60, 0.3, np.random.default_rng(1))
    assert _same_conic(fit_matrix(pts, "direct"), fit_matrix(pts, "direct_cv")) <= 1e-4


def test_fits_are_returned_at_unit_norm_with_the_ellipse_sign_convention() -> None:
    pts = _arc(TRUTH, 200, 150, 0.3, np.random.default_rng(2))
    for method in FIT_METHODS:
        mat = fit_matrix(pts, method)
        assert np.linalg.norm(mat) == pytest.approx(1.0)
        assert np.allclose(mat, mat.T)
        assert np.trace(mat[:2, :2]) > 0


def test_geometric_distance_is_the_orthogonal_distance() -> None:
    conic = ellipse_to_matrix(TRUTH)
    on = sample_ellipse(TRUTH, 90)
    # Outward unit normals of the ellipse at the sampled points.
    hom = np.column_stack([on, np.ones(len(on))])
    normals = (hom @ conic)[:, :2]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = np.linspace(-3.0, 3.0, len(on))  # curvature radius >= b^2/a = 15 px
    d = geometric_distances(conic, on + offsets[:, None] * normals)
    assert np.max(np.abs(d - offsets)) <= 1e-6
    assert np.max(np.abs(geometric_distances(-conic, on + offsets[:, None] * normals) - offsets)) <= 1e-6


def test_rms_residual_matches_the_noise() -> None:
    sigma = 0.5
    pts = _arc(TRUTH, 360, 400, sigma, np.random.default_rng(3))
    fit = fit_conic(pts)
    assert fit.support == 400
    assert fit.method == "hyper"
    assert fit.rms == pytest.approx(sigma * math.sqrt((400 - 5) / 400), rel=0.06)


def test_hyper_removes_the_axis_bias_that_plain_fits_have() -> None:
    """Full ellipse, 1 px noise: hyper LS is unbiased to a few thousandths of
    a pixel (bench: +0.004 px on the semi-minor axis), while OpenCV's fit
    (``ams`` above 100 points) overestimates it by ~0.1 px."""
    rng = np.random.default_rng(4)
    bias = {"hyper": [], "ams": []}
    for _ in range(150):
        pts = _arc(TRUTH, 360, 280, 1.0, rng, start=rng.uniform(0, 2 * math.pi))
        for method in bias:
            bias[method].append(matrix_to_ellipse(fit_matrix(pts, method)).b - TRUTH.b)
    hyper, ams = np.mean(bias["hyper"]), np.mean(bias["ams"])
    assert abs(hyper) <= 0.03
    assert ams >= 0.06
    assert abs(hyper) < 0.5 * abs(ams)


def test_non_ellipse_fit_falls_back_to_an_ellipse() -> None:
    rng = np.random.default_rng(5)
    for _ in range(50):
        pts = _arc(TRUTH, 40, 40, 1.0, rng)
        if not is_ellipse(fit_matrix(pts, "hyper")):
            break
    else:
        pytest.fail("no short noisy arc gave a non-ellipse hyper fit in 50 draws")
    fit = fit_conic(pts)
    assert fit.method == "direct"
    assert fit.is_ellipse
    assert not is_ellipse(fit_conic(pts, FitParams(ellipse_fallback=False)).matrix)


def test_covariance_matches_monte_carlo_scatter() -> None:
    rng = np.random.default_rng(6)
    truth = conic_to_coefficients(ellipse_to_matrix(TRUTH))
    coeffs, predicted = [], []
    for _ in range(300):
        pts = _arc(TRUTH, 180, 150, 0.5, rng)
        fit = fit_conic(pts)
        c = conic_to_coefficients(fit.matrix)
        coeffs.append(c if c @ truth > 0 else -c)
        predicted.append(fit.covariance)
    coeffs = np.array(coeffs)
    empirical = np.cov(coeffs.T)
    model = np.mean(predicted, axis=0)
    assert np.allclose(model, model.T)
    assert np.linalg.eigvalsh(model).min() >= -1e-12 * np.trace(model)
    assert np.trace(empirical) / np.trace(model) == pytest.approx(1.0, abs=0.15)
    # Variance along random directions agrees within 20 %.
    for u in rng.normal(size=(10, 6)):
        assert (u @ empirical @ u) / (u @ model @ u) == pytest.approx(1.0, abs=0.2)
    # Whitened on the 5 directions the covariance spans: mean squared
    # Mahalanobis distance = 5 within 15 %.
    evals, evecs = np.linalg.eigh(model)
    white = (coeffs - coeffs.mean(axis=0)) @ evecs[:, 1:] / np.sqrt(evals[1:])
    assert np.mean(np.sum(white**2, axis=1)) == pytest.approx(5.0, rel=0.15)


def test_covariance_is_the_first_order_propagation_of_point_noise() -> None:
    """Finite differences of the fit in every point coordinate, J J^T sigma^2."""
    pts = _arc(TRUTH, 150, 60, 0.0, np.random.default_rng(15))
    truth = conic_to_coefficients(ellipse_to_matrix(TRUTH))

    def coeffs(p: np.ndarray) -> np.ndarray:
        c = conic_to_coefficients(fit_conic(p).matrix)
        return c if c @ truth > 0 else -c

    base, eps = coeffs(pts), 1e-5
    jac = []
    for i in range(len(pts)):
        for k in range(2):
            moved = pts.copy()
            moved[i, k] += eps
            jac.append((coeffs(moved) - base) / eps)
    jac = np.array(jac).T
    sigma = 0.3
    predicted = coefficient_covariance(fit_conic(pts).matrix, pts, rms=sigma * math.sqrt((len(pts) - 5) / len(pts)))
    assert np.max(np.abs(predicted - sigma**2 * jac @ jac.T)) <= 1e-3 * np.max(np.abs(predicted))


def test_covariance_scales_with_the_noise_variance() -> None:
    pts = _arc(TRUTH, 180, 150, 0.5, np.random.default_rng(7))
    fit = fit_conic(pts)
    double = coefficient_covariance(fit.matrix, pts, rms=2 * fit.rms)
    assert np.allclose(double, 4 * coefficient_covariance(fit.matrix, pts, rms=fit.rms))
    assert np.allclose(fit.covariance, coefficient_covariance(fit.matrix, pts))


def test_ellipse_with_subpixel_noise_is_exact() -> None:
    fit = fit_conic(_arc(TRUTH, 360, 300, 0.2, np.random.default_rng(8)))
    assert fit.rms <= 0.25 and fit.eigen_ratio <= 0.01
    assert is_exact(fit)


def test_rounded_rectangle_is_not_an_exact_conic() -> None:
    pts = _superellipse(60.0, 40.0, 4.0, 400) + np.array([300.0, 200.0])
    fit = fit_conic(pts + np.random.default_rng(9).normal(0, 0.1, pts.shape))
    assert fit.rms > 1.0
    assert not is_exact(fit)


def test_short_arc_fails_the_eigenvalue_gap() -> None:
    pts = _arc(TRUTH, 20, 30, 0.1, np.random.default_rng(10))
    fit = fit_conic(pts)
    assert fit.rms <= 0.35  # it fits, but many conics would
    assert scatter_eigen_ratio(pts) == fit.eigen_ratio > 0.05
    assert not is_exact(fit)


def test_outline_of_a_thick_line_is_not_an_exact_conic() -> None:
    x = np.linspace(0, 200, 200)
    pts = np.vstack([np.column_stack([x, np.full_like(x, 100.0)]), np.column_stack([x[::-1], np.full_like(x, 103.0)])])
    fit = fit_conic(pts)
    assert matrix_to_ellipse(fit.matrix).b < 3.0
    assert not is_exact(fit)


THIN = Ellipse(100.3, 80.7, 20.0, 2.0, 0.3)


def test_thin_ellipse_whose_points_go_round_it_is_exact() -> None:
    pts = sample_ellipse(THIN, 120) + np.random.default_rng(3).normal(0.0, 0.05, (120, 2))
    fit = fit_conic(pts)
    assert fit.end_reach > 0.95 and fit.sectors == 12
    assert is_exact(fit)
    assert fit_conics(pts, np.array([0, len(pts)]), screen=True).exact()[0]


def test_thin_ellipse_seen_near_its_minor_vertices_only_is_not_exact() -> None:
    # The two long sides without the ends: what a stroke's parallel edges look like.
    pts = np.concatenate([sample_ellipse(THIN, 60, math.pi / 2 - 1.0, math.pi / 2 + 1.0),
                          sample_ellipse(THIN, 60, -math.pi / 2 - 1.0, -math.pi / 2 + 1.0)])
    fit = fit_conic(pts + np.random.default_rng(4).normal(0.0, 0.02, pts.shape))
    assert fit.rms < 0.05 and fit.end_reach < 0.85
    assert not is_exact(fit)
    assert is_exact(fit, FitParams(thin_minor_axis=1.5))  # only the thinness rule rejects it


def test_thin_ellipse_rule_applies_only_below_thin_minor_axis() -> None:
    wide = Ellipse(100.3, 80.7, 20.0, 3.5, 0.3)
    pts = np.concatenate([sample_ellipse(wide, 60, math.pi / 2 - 1.0, math.pi / 2 + 1.0),
                          sample_ellipse(wide, 60, -math.pi / 2 - 1.0, -math.pi / 2 + 1.0)])
    fit = fit_conic(pts)
    assert math.isnan(fit.end_reach) and fit.sectors == -1
    assert is_exact(fit)


def test_minor_axis_above_thin_minor_axis_is_rejected() -> None:
    with pytest.raises(InputError, match="min_minor_axis <= thin_minor_axis"):
        FitParams(min_minor_axis=4.0, thin_minor_axis=3.0)


def test_thin_end_reach_out_of_range_is_rejected() -> None:
    with pytest.raises(InputError, match="thin_end_reach"):
        FitParams(thin_end_reach=1.2)


def test_thin_sectors_out_of_range_is_rejected() -> None:
    with pytest.raises(InputError, match="thin_sectors"):
        FitParams(thin_sectors=13)


def _random_affine(rng: np.random.Generator) -> np.ndarray:
    def rot(a: float) -> np.ndarray:
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])

    lin = rot(rng.uniform(0, math.pi)) @ np.diag(rng.uniform(0.4, 2.5, 2)) @ rot(rng.uniform(0, math.pi))
    h = np.eye(3)
    h[:2, :2] = lin
    h[:2, 2] = rng.uniform(-200, 200, 2)
    return h


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_invariant_fit_commutes_with_affine_maps(seed: int) -> None:
    """Theorem 1: fit(A x + t) = A-transformed fit(x), to 1e-9 relative."""
    rng = np.random.default_rng(seed)
    pts = _superellipse(60.0, 40.0, 4.0, 300) + np.array([300.0, 200.0])
    pts += rng.normal(0, 0.2, pts.shape)
    h = _random_affine(rng)
    moved = pts @ h[:2, :2].T + h[:2, 2]
    first = fit_invariant(pts).matrix
    again = fit_invariant(moved).matrix
    assert _same_conic(again, transform_conic(first, h)) <= 1e-9
    e1, e2 = matrix_to_ellipse(again), matrix_to_ellipse(transform_conic(first, h))
    assert abs(e1.a - e2.a) <= 1e-9 * e2.a and abs(e1.b - e2.b) <= 1e-9 * e2.b
    # The Euclidean-normalised fits do not have this property: their axes
    # move by tenths of a pixel (measured 0.2 - 1.3 px).
    h1 = matrix_to_ellipse(fit_matrix(moved, "hyper"))
    h2 = matrix_to_ellipse(transform_conic(fit_matrix(pts, "hyper"), h))
    assert max(abs(h1.a - h2.a), abs(h1.b - h2.b)) > 0.05


def test_invariant_fit_of_an_open_curve_commutes_with_affine_maps() -> None:
    rng = np.random.default_rng(14)
    t = np.linspace(0, 4, 200)
    pts = np.column_stack([40 * t, 25 * np.sin(1.3 * t) + 3 * t * t])  # not a conic
    h = _random_affine(rng)
    first = fit_invariant(pts).matrix
    again = fit_invariant(pts @ h[:2, :2].T + h[:2, 2]).matrix
    assert _same_conic(again, transform_conic(first, h)) <= 1e-9


def test_wrong_point_shape_is_rejected() -> None:
    with pytest.raises(InputError, match=r"shape \(n, 2\)"):
        fit_conic(np.zeros((10, 3)))


def test_too_few_points_are_rejected() -> None:
    with pytest.raises(InputError, match="at least 5 points, got 4"):
        fit_conic(np.zeros((4, 2)))


def test_nan_points_are_rejected() -> None:
    pts = sample_ellipse(TRUTH, 20)
    pts[3, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        fit_invariant(pts)


def test_unknown_method_is_rejected() -> None:
    with pytest.raises(InputError, match="unknown fit method 'ransac'"):
        fit_matrix(sample_ellipse(TRUTH, 20), "ransac")


def test_unknown_method_in_params_is_rejected() -> None:
    with pytest.raises(InputError, match="unknown fit method 'ransac'"):
        FitParams(method="ransac")


def test_non_positive_exact_rms_is_rejected() -> None:
    with pytest.raises(InputError, match="exact_rms"):
        FitParams(exact_rms=0.0)


def test_eigen_ratio_out_of_range_is_rejected() -> None:
    with pytest.raises(InputError, match="max_eigen_ratio"):
        FitParams(max_eigen_ratio=1.5)


def test_coincident_points_are_rejected() -> None:
    with pytest.raises(GeometryError, match="coincide"):
        fit_conic(np.ones((10, 2)))


def test_collinear_points_are_rejected_by_the_invariant_fit() -> None:
    pts = np.column_stack([np.arange(10.0), 2 * np.arange(10.0) + 1])
    with pytest.raises(GeometryError, match="collinear"):
        fit_invariant(pts)


def _sets(rng: np.random.Generator) -> list[np.ndarray]:
    return [
        _arc(TRUTH, 360, 200, 0.3, rng),
        _arc(Ellipse(100, 80, 20, 12, -0.3), 120, 40, 0.2, rng),
        _superellipse(50.0, 30.0, 4.0, 150) + np.array([400.0, 300.0]),
        _arc(Ellipse(500, 100, 40, 39, 1.0), 40, 25, 1.0, rng),  # falls back to an ellipse-only fit
    ]


def test_batched_fits_equal_one_at_a_time() -> None:
    sets = _sets(np.random.default_rng(20))
    offsets = np.concatenate([[0], np.cumsum([len(s) for s in sets])])
    many = fit_conics(np.vstack(sets), offsets)
    inv = fit_invariants(np.vstack(sets), offsets)
    assert len(many) == len(inv) == len(sets)
    assert many.methods.tolist() == ["hyper", "hyper", "hyper", "direct"]
    for i, pts in enumerate(sets):
        one = fit_conic(pts)
        assert many.methods[i] == one.method
        assert np.allclose(many.matrices[i], one.matrix, rtol=0, atol=1e-12)
        assert many.rms[i] == pytest.approx(one.rms, rel=1e-9)
        assert many.eigen_ratio[i] == pytest.approx(one.eigen_ratio, rel=1e-6)
        assert np.allclose(many.covariance[i], one.covariance, rtol=1e-6, atol=1e-30)
        assert bool(many.exact()[i]) == is_exact(one)
        assert np.allclose(inv.matrices[i], fit_invariant(pts).matrix, rtol=0, atol=1e-12)
    stacked = coefficient_covariances(many.matrices, np.vstack(sets), offsets, many.rms)
    assert np.allclose(stacked, many.covariance, rtol=1e-9, atol=1e-30)


def test_degenerate_set_in_a_batch_fails_alone() -> None:
    good = _arc(TRUTH, 360, 100, 0.2, np.random.default_rng(21))
    line = np.column_stack([np.arange(10.0), 3 * np.arange(10.0)])
    point = np.ones((8, 2))
    sets = [good, line, point]
    fits = fit_conics(np.vstack(sets), np.concatenate([[0], np.cumsum([len(s) for s in sets])]))
    assert fits.valid.tolist() == [True, False, False]
    assert np.all(np.isnan(fits.matrices[1:])) and np.all(np.isinf(fits.rms[1:]))
    assert fits.exact().tolist() == [True, False, False]
    assert np.allclose(fits.matrices[0], fit_conic(good).matrix, atol=1e-12)


def test_offsets_not_covering_the_points_are_rejected() -> None:
    with pytest.raises(InputError, match="offsets must run from 0 to 20"):
        fit_conics(np.zeros((20, 2)), np.array([0, 10]))


def test_too_small_set_in_a_batch_is_rejected() -> None:
    with pytest.raises(InputError, match="at least 5 points, got 3"):
        fit_conics(sample_ellipse(TRUTH, 13), np.array([0, 10, 13]))


def _batch_of(sets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return np.vstack(sets), np.concatenate([[0], np.cumsum([len(s) for s in sets])])


def test_screened_fits_keep_the_exact_ones_and_skip_the_rest() -> None:
    rng = np.random.default_rng(22)
    sets = _sets(rng) + [_superellipse(50.0, 30.0, 4.0, 150) + np.array([200.0, 300.0]) + rng.normal(0, 0.1, (150, 2))]
    pts, offsets = _batch_of(sets)
    full = fit_conics(pts, offsets, covariance=False)
    screened = fit_conics(pts, offsets, covariance=False, screen=True)
    assert screened.exact().tolist() == full.exact().tolist()
    assert full.exact().any() and not full.exact().all()
    done = np.isfinite(screened.rms)
    # Residuals are computed exactly where the eigenvalue ratio and minor axis pass ...
    cheap = (full.eigen_ratio <= 0.05) & (np.isnan(full.minor_axes) | (full.minor_axes >= 3.0))
    assert done.tolist() == cheap.tolist()
    assert np.allclose(screened.rms[done], full.rms[done], rtol=1e-12, atol=0)
    assert np.allclose(screened.matrices[done], full.matrices[done], rtol=0, atol=1e-12)
    # ... and the sets they skip could not be exact whatever their residual.
    assert not full.exact()[~done].any() and (~done).any()
    # Sets failing the eigenvalue ratio are not fitted at all (skipped: NaN residual, not a failed fit's inf).
    unfitted = full.eigen_ratio > 0.05
    assert unfitted.any()
    assert np.isnan(screened.matrices[unfitted]).all() and np.isnan(screened.rms[unfitted]).all()
    assert np.isfinite(screened.matrices[~unfitted]).all()


def test_invariant_fits_from_known_moments_equal_fits_from_the_points() -> None:
    sets = _sets(np.random.default_rng(23))
    first = fit_conics(*_batch_of(sets), covariance=False)
    which = [2, 0, 3]
    pts, offsets = _batch_of([sets[i] for i in which])
    reused = fit_invariants(pts, offsets, covariance=False, moments=first.moments.take(which))
    fresh = fit_invariants(pts, offsets, covariance=False)
    assert np.allclose(reused.matrices, fresh.matrices, rtol=0, atol=1e-12)
    assert np.allclose(reused.rms, fresh.rms, rtol=1e-12, atol=0)
    assert np.allclose(reused.eigen_ratio, fresh.eigen_ratio, rtol=1e-9, atol=0)


def test_moments_of_other_sets_are_rejected() -> None:
    sets = _sets(np.random.default_rng(24))
    first = fit_conics(*_batch_of(sets), covariance=False)
    pts, offsets = _batch_of(sets[:3])
    with pytest.raises(InputError, match="moments are of 2 sets"):
        fit_invariants(pts, offsets, moments=first.moments.take([0, 1]))


def test_covariances_from_moments_equal_those_from_the_points() -> None:
    sets = _sets(np.random.default_rng(25))
    pts, offsets = _batch_of(sets)
    many = fit_conics(pts, offsets)
    assert np.allclose(moment_covariances(many.matrices, many.moments, many.rms), many.covariance,
                       rtol=1e-9, atol=1e-30)
    # Moments taken and joined are those of the same sets computed afresh.
    parts = SetMoments.concat([many.moments.take([3, 1]), many.moments.take([0])])
    again = set_moments(*_batch_of([sets[3], sets[1], sets[0]]))
    assert np.array_equal(parts.counts, again.counts)
    assert np.allclose(parts.moments, again.moments, rtol=1e-12, atol=1e-15)
    assert np.allclose(parts.m, again.m, rtol=1e-12, atol=1e-15)
    assert len(MOMENT_POWERS) == parts.moments.shape[1] == 28


def test_moments_taken_with_some_derived_arrays_recompute_the_others_to_the_same_numbers() -> None:
    sets = _sets(np.random.default_rng(27))
    with use_compiled_kernel(False):  # the numpy reference's derived arrays (the kernel keeps its own)
        many = fit_conics(*_batch_of(sets))  # computes m, v0, whitener, weighted, eigen_ratio, ...
    full = many.moments.take([2, 0])
    light = many.moments.take([2, 0], derived=("m", "eigen_ratio"))
    assert {"m", "eigen_ratio", "weighted", "whitener"} <= set(full.derived)
    assert "m" in light.derived and "eigen_ratio" in light.derived
    assert "weighted" not in light.derived and "whitener" not in light.derived
    for name in ("m", "eigen_ratio", "weighted", "whitener", "t", "v0"):
        assert np.array_equal(getattr(light, name), getattr(full, name)), name


def test_covariances_for_the_wrong_number_of_sets_are_rejected() -> None:
    sets = _sets(np.random.default_rng(26))
    many = fit_conics(*_batch_of(sets))
    with pytest.raises(InputError, match="need 4 conic matrices"):
        moment_covariances(many.matrices[:3], many.moments, many.rms[:3])


def test_covariance_pseudo_inverse_equals_the_rank_5_eigen_inverse_and_falls_back() -> None:
    """The Cholesky form of (P M P)^+ used by the covariances is the eigen-based one to rounding."""
    from invariant_recognition.detection.fitting import covariance, methods

    rng = np.random.default_rng(5)
    pts = np.concatenate([
        sample_ellipse(Ellipse(200.0, 150.0, 40.0 + 5 * k, 15.0 + 2 * k, 0.3 * k), 60, 0.0, 4.0 + k)
        + rng.normal(0.0, 0.2, (60, 2))
        for k in range(4)
    ])
    offsets = np.arange(5) * 60
    fits = fit_conics(pts, offsets, covariance=False)
    moments = fits.moments
    # theta and P M P exactly as the covariances form them (normalised frame).
    c_n = np.transpose(moments.t_inv, (0, 2, 1)) @ fits.matrices @ moments.t_inv
    theta = c_n.reshape(4, 9)[:, [0, 1, 4, 2, 5, 8]]
    theta /= np.linalg.norm(theta, axis=1, keepdims=True)
    outer = theta[:, :, None] * theta[:, None, :]
    proj = np.eye(6)[None] - outer
    pmp = proj @ moments.m @ proj
    ref = methods.pinv5(pmp)
    got = covariance._pinv_off(pmp, outer, proj)
    assert np.max(np.abs(got - ref)) <= 1e-9 * np.max(np.abs(ref))
    # Singular off theta (M of rank 4): no Cholesky factor, the eigen form is used.
    flat = pmp.copy()
    u = np.linalg.eigh(pmp[0])[1][:, -1]  # an eigenvector orthogonal to theta
    flat[0] -= np.linalg.eigh(pmp[0])[0][-1] * np.outer(u, u)
    np.testing.assert_array_equal(covariance._pinv_off(flat, outer, proj)[0], methods.pinv5(flat[:1])[0])


def test_conic_and_invariant_fits_in_one_call_equal_the_separate_calls() -> None:
    rng = np.random.default_rng(31)
    pts, offsets = _batch_of(_sets(rng))
    inv_pts, inv_offsets = _batch_of(_sets(np.random.default_rng(32))[::-1])
    inv_moments = set_moments(inv_pts, inv_offsets)
    for covariance, screen in ((False, True), (True, False)):
        conics, invariants = fit_conics_and_invariants(
            pts, offsets, FitParams(), inv_pts, inv_offsets, inv_moments, covariance=covariance, screen=screen
        )
        alone = fit_conics(pts, offsets, FitParams(), covariance=covariance, screen=screen)
        inv_alone = fit_invariants(inv_pts, inv_offsets, covariance=covariance, moments=inv_moments)
        for got, ref in ((conics, alone), (invariants, inv_alone)):
            for name in ("matrices", "rms", "eigen_ratio", "support", "covariance", "end_reach", "sectors"):
                a, b = getattr(got, name), getattr(ref, name)
                assert (a is None and b is None) or np.array_equal(a, b, equal_nan=True), name
            assert got.methods.tolist() == ref.methods.tolist()


def _noisy_ring(ellipse: Ellipse, sigma: float, n: int = 400, seed: int = 5) -> np.ndarray:
    """``n`` points of ``ellipse`` moved along its normal by Gaussian noise of ``sigma`` px."""
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    c, s = math.cos(ellipse.theta), math.sin(ellipse.theta)
    u, v = ellipse.a * np.cos(t), ellipse.b * np.sin(t)
    nu, nv = np.cos(t) / ellipse.a, np.sin(t) / ellipse.b
    norm = np.hypot(nu, nv)
    d = np.random.default_rng(seed).normal(0.0, sigma, n)
    u, v = u + d * nu / norm, v + d * nv / norm
    return np.stack([ellipse.cx + c * u - s * v, ellipse.cy + s * u + c * v], axis=1)


def test_large_ellipse_may_have_a_residual_in_proportion_to_its_size() -> None:
    # b = 60 px, RMS 0.42 px: above exact_rms (0.35 px), below 0.011 b = 0.66 px.
    fit = fit_conic(_noisy_ring(Ellipse(200.0, 150.0, 70.0, 60.0, 0.4), 0.42))
    assert 0.35 < fit.rms < 0.66
    assert is_exact(fit)
    assert fit_conics(_noisy_ring(Ellipse(200.0, 150.0, 70.0, 60.0, 0.4), 0.42), np.array([0, 400])).exact()[0]
    assert not is_exact(fit, FitParams(exact_rms_per_minor=0.0))
    # A small ellipse gets no such allowance: b = 20 px, 0.011 b = 0.22 px < exact_rms.
    small = fit_conic(_noisy_ring(Ellipse(60.0, 50.0, 24.0, 20.0, 0.4), 0.42))
    assert small.rms > 0.35 and not is_exact(small)


def test_small_ellipse_needs_a_residual_well_below_its_size() -> None:
    # sqrt(a b) = 4 px: RMS 0.21 px is above 4 / 20 = 0.2 px.
    blob = Ellipse(30.0, 30.0, 4.5, 3.6, 0.2)
    fit = fit_conic(_noisy_ring(blob, 0.28, n=40))
    assert 0.2 < fit.rms < 0.35
    assert not is_exact(fit)
    assert is_exact(fit, FitParams(min_radius_per_rms=0.0))
    assert not fit_conics(_noisy_ring(blob, 0.28, n=40), np.array([0, 40])).exact()[0]


def test_rms_limit_of_a_non_ellipse_is_exact_rms() -> None:
    hyperbola = np.diag([1.0, -1.0, -1.0])
    assert FitParams().rms_limit(hyperbola[None])[0] == pytest.approx(0.35)


@pytest.mark.parametrize(("field", "value"), [("exact_rms_per_minor", -0.1), ("exact_rms_per_minor", math.inf),
                                              ("min_radius_per_rms", -1.0), ("min_radius_per_rms", math.nan)])
def test_bad_size_relative_residual_bounds_are_rejected(field: str, value: float) -> None:
    with pytest.raises(InputError, match=field):
        FitParams(**{field: value})


# --- the unknown blur's bias term ---------------------------------------------------------------------------


def test_blur_bias_step_of_a_circle_is_its_shrink():
    """A circle of radius r under blur s shrinks evenly by s^2 / (2 r): the step is that change."""
    from invariant_recognition.conic import Ellipse, conic_to_coefficients, ellipse_to_matrix
    from invariant_recognition.detection.fitting.covariance import blur_bias_step

    r, s = 25.0, 1.2
    circle = ellipse_to_matrix(Ellipse(320.0, 240.0, r, r, 0.0))
    shrunk = ellipse_to_matrix(Ellipse(320.0, 240.0, r - s * s / (2 * r), r - s * s / (2 * r), 0.0))
    base = conic_to_coefficients(circle / np.linalg.norm(circle))
    moved = conic_to_coefficients(shrunk / np.linalg.norm(shrunk))
    moved = moved if moved @ base > 0 else -moved
    d = moved - base
    np.testing.assert_allclose(blur_bias_step(circle, s), d, rtol=1e-4, atol=1e-4 * float(np.linalg.norm(d)))


def test_blur_bias_step_grows_with_thinness_and_vanishes_without_blur():
    """The ends of a thin ellipse move far (curvature a / b^2): its term is larger than a round one's."""
    from invariant_recognition.conic import Ellipse, ellipse_to_matrix
    from invariant_recognition.detection.fitting.covariance import blur_bias_step

    def size(b: float) -> float:
        mat = ellipse_to_matrix(Ellipse(300.0, 200.0, 20.0, b, 0.4))
        return float(np.linalg.norm(blur_bias_step(mat, 1.0)) / np.linalg.norm(blur_bias_step(mat, 0.5)))

    # Where the shift is below its cap it goes with s^2.
    np.testing.assert_allclose(size(20.0), 4.0, rtol=1e-3)
    thin = ellipse_to_matrix(Ellipse(300.0, 200.0, 20.0, 4.0, 0.4))
    round_ = ellipse_to_matrix(Ellipse(300.0, 200.0, 20.0, 20.0, 0.4))
    assert np.linalg.norm(blur_bias_step(thin, 1.0)) > 10 * np.linalg.norm(blur_bias_step(round_, 1.0))
    assert not blur_bias_step(thin, 0.0).any()


def test_blur_bias_step_rejects_a_bad_sigma():
    from invariant_recognition.conic import Ellipse, ellipse_to_matrix
    from invariant_recognition.detection.fitting.covariance import blur_bias_step

    with pytest.raises(InputError, match="blur_sigma_px must be a finite number >= 0"):
        blur_bias_step(ellipse_to_matrix(Ellipse(0.0, 0.0, 5.0, 3.0, 0.0)), -1.0)


def test_blur_bias_step_rejects_a_hyperbola():
    from invariant_recognition.detection.fitting.covariance import blur_bias_step

    with pytest.raises(GeometryError):
        blur_bias_step(np.diag([1.0, -1.0, -1.0]), 1.0)
