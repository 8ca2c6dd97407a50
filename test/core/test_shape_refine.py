"""Refinement of b and the affine cameras with every point (alternating least squares)."""

from __future__ import annotations

import numpy as np
from _point_views import weak_tracks

from invariant_recognition.shape import Basis, affine_shape, cartesian_shape
from invariant_recognition.shape.acquire import acquire_point_set
from invariant_recognition.shape.factorization import aligned_rms, factorize
from invariant_recognition.shape.refine import refine_affine

BASIS = Basis(0, 1, 2, 3)




def test_exact_views_are_a_fixed_point_with_zero_residual() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (9, 3))
    tracks = weak_tracks(points, 6, seed=2)
    start = affine_shape(tracks, BASIS).b
    fit = refine_affine(tracks, start, list(BASIS))
    np.testing.assert_allclose(fit.b, start, atol=1e-9)
    assert fit.residual_px < 1e-9
    predicted = fit.cameras[:, :1] + np.einsum("ni,fik->fnk", fit.b, fit.cameras[:, 1:])
    np.testing.assert_allclose(predicted, tracks, atol=1e-8)


def test_refined_shape_is_as_accurate_as_factorization_with_noise() -> None:
    """Mean over 20 objects at 1 px noise: within 5 % of Tomasi-Kanade, and better than the four-point reading."""
    rng = np.random.default_rng(7)
    refined, linear, baseline = [], [], []
    for seed in range(20):
        points = rng.uniform(0, 1, (12, 3))
        tracks = weak_tracks(points, 20, seed=seed, noise_px=1.0)
        for out, refine in ((refined, True), (linear, False)):
            spec = acquire_point_set(tracks, "t", basis=[0, 1, 2, 3], refine=refine)
            out.append(aligned_rms(cartesian_shape(spec.B, spec.b).points, points))
        baseline.append(aligned_rms(factorize(tracks).points, points))
    assert np.mean(refined) <= 1.05 * np.mean(baseline)
    assert np.mean(refined) < 0.8 * np.mean(linear)


def test_points_missing_from_views_are_left_out_of_their_sums() -> None:
    points = np.random.default_rng(1).uniform(0, 1, (10, 3))
    tracks = weak_tracks(points, 12, seed=2)
    tracks[::2, 7] = np.nan
    tracks[3, 9] = np.nan
    fit = refine_affine(tracks, affine_shape(tracks, BASIS).b, list(BASIS))
    rel = points - points[0]
    truth = np.linalg.solve(rel[1:4].T, rel.T).T
    np.testing.assert_allclose(fit.b, truth, atol=1e-8)
