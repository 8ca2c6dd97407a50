"""Model-base entries: pair invariants, tolerances (relative, explicit, from views)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, transform_conic
from invariant_recognition.errors import InputError, ModelFileError
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.modelbase import (
    DEFAULT_RELATIVE_TOLERANCE,
    PairInvariants,
    model_from_conics,
    model_from_spec,
    model_from_views,
    model_to_spec,
    relative_tolerance,
    tolerance_from_conic_covariances,
    tolerance_from_views,
)
from invariant_recognition.model_file import parse_model

ELLIPSES = [Ellipse(0.0, 0.0, 40.0, 25.0, 0.2), Ellipse(70.0, 10.0, 10.0, 10.0, 0.0), Ellipse(-30.0, 50.0, 20.0, 5.0, 1.0)]
CONICS = [ellipse_to_matrix(e) for e in ELLIPSES]
#: A plane-to-image homography (pixels): tilted, scaled, translated view.
H = np.array([[4.0, 0.6, 320.0], [-0.3, 3.5, 240.0], [0.002, 0.001, 1.0]])


def test_every_pair_gets_its_invariants_in_order():
    model = model_from_conics("three", CONICS, units="mm")
    assert [(p.i, p.j) for p in model.pairs] == [(0, 1), (0, 2), (1, 2)]
    for p in model.pairs:
        i1, i2 = conic_pair_invariants(CONICS[p.i], CONICS[p.j])
        assert (p.i1, p.i2) == pytest.approx((i1, i2), rel=1e-12)
        assert p.s1 == pytest.approx(i1 + i2, rel=1e-12) and p.s2 == pytest.approx(i1 * i2, rel=1e-12)
    assert model.is_metric and model.model_id is None
    assert model.provenance.tolerance == f"relative:{DEFAULT_RELATIVE_TOLERANCE:g}"
    assert model.provenance.created.endswith("+00:00")


def test_image_model_of_a_view_has_the_plane_models_invariants():
    plane = model_from_conics("plane", CONICS, units="mm")
    image = model_from_conics("image", [transform_conic(c, H) for c in CONICS], units="px", frame="image")
    assert not image.is_metric
    for a, b in zip(plane.pairs, image.pairs):
        assert (b.i1, b.i2) == pytest.approx((a.i1, a.i2), rel=1e-8)


def test_relative_tolerance_grows_with_the_size_ratio():
    # Concentric circles r and 4r: I = Tr(C1^-1 C2) etc. computed independently.
    small, large = ellipse_to_matrix(Ellipse(0, 0, 5.0, 5.0, 0)), ellipse_to_matrix(Ellipse(0, 0, 20.0, 20.0, 0))
    sigma = relative_tolerance([small, large], base=0.01)
    # Normalised (det = 1) circles: diag(1, 1, -r^2) / (-r^2)^(1/3).
    ratio = (5.0 / 20.0) ** (2 / 3)
    i1, i2 = 2 * ratio + ratio**-2, 2 / ratio + ratio**2
    assert sigma[0] == pytest.approx([0.01 * 2.0 * abs(i1), 0.01 * 2.0 * abs(i2)], rel=1e-9)  # sqrt(20/5) = 2
    same = relative_tolerance([small, ellipse_to_matrix(Ellipse(12.0, 0, 5.0, 5.0, 0))], base=0.01)
    inv = conic_pair_invariants(small, ellipse_to_matrix(Ellipse(12.0, 0, 5.0, 5.0, 0)))
    assert same[0] == pytest.approx([0.01 * max(abs(v), 1.0) for v in inv], rel=1e-9)


def test_tolerance_is_an_explicit_input():
    sigmas = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    model = model_from_conics("three", CONICS, units="mm", tolerance=sigmas)
    assert [(p.sigma1, p.sigma2) for p in model.pairs] == [tuple(r) for r in sigmas]
    assert model.provenance.tolerance == "explicit"
    scaled = model_from_conics("three", CONICS, units="mm", tolerance=0.05)
    default = model_from_conics("three", CONICS, units="mm")
    assert scaled.pairs[0].sigma1 == pytest.approx(0.05 / DEFAULT_RELATIVE_TOLERANCE * default.pairs[0].sigma1, rel=1e-12)
    assert scaled.provenance.tolerance == "relative:0.05"


def _noisy_views(count: int, noise: float, seed: int) -> list[list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    views = []
    for _ in range(count):
        h = H + rng.normal(0.0, [[0.2, 0.2, 20.0], [0.2, 0.2, 20.0], [1e-4, 1e-4, 0.0]])
        view = []
        for e in ELLIPSES:
            jitter = Ellipse(e.cx + rng.normal(0, noise), e.cy + rng.normal(0, noise), e.a * (1 + rng.normal(0, noise / 20)),
                             e.b * (1 + rng.normal(0, noise / 20)), e.theta)
            view.append(transform_conic(ellipse_to_matrix(jitter), h))
        views.append(view)
    return views


def test_tolerance_from_exact_views_is_the_floor():
    views = _noisy_views(4, noise=0.0, seed=1)
    sigma = tolerance_from_views(views, floor=0.002)
    exact = np.array([conic_pair_invariants(CONICS[i], CONICS[j]) for i, j in [(0, 1), (0, 2), (1, 2)]])
    assert sigma == pytest.approx(0.002 * np.maximum(np.abs(exact), 1.0), rel=1e-6)


def test_tolerance_from_noisy_views_is_their_spread_and_mean_is_near_truth():
    views = _noisy_views(12, noise=0.5, seed=2)
    per_view = np.array([[conic_pair_invariants(v[i], v[j]) for i, j in [(0, 1), (0, 2), (1, 2)]] for v in views])
    sigma = tolerance_from_views(views, floor=1e-9)
    assert sigma == pytest.approx(per_view.std(axis=0, ddof=1), rel=1e-9)
    model = model_from_views("viewed", views, image="views/*.png")
    assert model.frame == "image" and model.units == "px" and model.provenance.tolerance == "views:12"
    assert model.provenance.image == "views/*.png"
    exact = model_from_conics("exact", CONICS, units="mm")
    for p, q in zip(model.pairs, exact.pairs):
        # The mean of 12 views lies within 4 standard errors of the true value.
        assert abs(p.i1 - q.i1) < 4 * p.sigma1 / math.sqrt(12) + 1e-9
        assert abs(p.i2 - q.i2) < 4 * p.sigma2 / math.sqrt(12) + 1e-9


def test_spec_round_trip_through_a_model():
    spec = parse_model({"label": "tape", "units": "cm", "conics": [{"matrix": c.tolist()} for c in CONICS]}, "tape.yaml")
    model = model_from_spec(spec, image="tape.png")
    assert model.provenance.file == "tape.yaml" and model.provenance.image == "tape.png"
    back = model_to_spec(model)
    assert back.label == "tape" and back.units == "cm" and back.source == "tape.yaml" and back.frame == "plane"
    assert all(np.allclose(a, b, atol=1e-15) for a, b in zip(back.conics, spec.conics))


def test_pair_invariants_symmetric_forms():
    p = PairInvariants(0, 1, 3.5, -2.0, 0.1, 0.1)
    assert (p.s1, p.s2) == (1.5, -7.0)


# --- rejections --------------------------------------------------------------------


def test_rejects_bad_conics_as_a_model_file_would():
    with pytest.raises(ModelFileError, match=r"model 'x': conics\[1\]\.matrix: not a real ellipse"):
        model_from_conics("x", [CONICS[0], np.diag([1.0, -1.0, -1.0])], units="mm")


def test_rejects_single_conic():
    with pytest.raises(ModelFileError, match=r"need at least two conics"):
        model_from_conics("x", CONICS[:1], units="mm")


@pytest.mark.parametrize("base", [0.0, -0.01, float("nan"), "1%"])
def test_rejects_bad_relative_tolerance(base):
    with pytest.raises(InputError, match=r"relative tolerance must be a positive number"):
        relative_tolerance(CONICS, base=base)


def test_rejects_tolerance_of_wrong_shape():
    with pytest.raises(InputError, match=r"tolerance must have shape \(3, 2\)"):
        model_from_conics("x", CONICS, units="mm", tolerance=np.ones((2, 2)))


def test_rejects_non_positive_tolerance():
    with pytest.raises(InputError, match=r"tolerance must be positive"):
        model_from_conics("x", CONICS, units="mm", tolerance=np.array([[0.1, 0.0], [0.1, 0.1], [0.1, 0.1]]))


def test_rejects_nan_tolerance():
    with pytest.raises(InputError, match=r"tolerance must be finite"):
        model_from_conics("x", CONICS, units="mm", tolerance=np.full((3, 2), np.nan))


def test_rejects_invariants_of_wrong_shape():
    with pytest.raises(InputError, match=r"invariants must have shape \(3, 2\)"):
        model_from_conics("x", CONICS, units="mm", invariants=np.ones(6))


def test_rejects_a_single_view():
    with pytest.raises(InputError, match=r"a spread needs at least two views, got 1"):
        tolerance_from_views([CONICS])


def test_rejects_views_with_different_conic_counts():
    with pytest.raises(InputError, match=r"every view needs the same number \(>= 2\) of conics, got \[2, 3\]"):
        tolerance_from_views([CONICS[:2], CONICS])


def test_rejects_view_with_degenerate_conic():
    with pytest.raises(InputError, match=r"a view has a degenerate conic"):
        tolerance_from_views([CONICS[:2], [CONICS[0], np.diag([1.0, 1.0, 0.0])]])


# --- tolerance by propagation of error ------------------------------------------------


def test_propagated_tolerance_matches_monte_carlo():
    from invariant_recognition.conic import conic_from_coefficients, conic_to_coefficients

    image = [transform_conic(c, H) for c in CONICS[:2]]
    coeffs = [conic_to_coefficients(c / np.linalg.norm(c)) for c in image]
    # Independent relative errors of 1e-5 on every coefficient: small enough
    # for the first-order law to hold, large enough to move the invariants.
    covs = [np.diag((1e-5 * p) ** 2) for p in coeffs]
    sigma = tolerance_from_conic_covariances(image, covs)
    assert sigma.shape == (1, 2)
    rng = np.random.default_rng(3)
    samples = []
    for _ in range(800):
        noisy = [conic_from_coefficients(*rng.multivariate_normal(p, cov)) for p, cov in zip(coeffs, covs)]
        samples.append(conic_pair_invariants(*noisy))
    spread = np.std(samples, axis=0, ddof=1)
    assert sigma[0] == pytest.approx(spread, rel=0.15)
    model = model_from_conics("acquired", image, units="px", frame="image", tolerance=sigma)
    assert (model.pairs[0].sigma1, model.pairs[0].sigma2) == tuple(sigma[0])


def test_propagated_tolerance_of_exact_conics_is_the_floor():
    sigma = tolerance_from_conic_covariances(CONICS[:2], [np.zeros((6, 6))] * 2, floor=1e-6)
    i1, i2 = conic_pair_invariants(*CONICS[:2])
    assert sigma[0] == pytest.approx([1e-6 * max(abs(i1), 1), 1e-6 * max(abs(i2), 1)], rel=1e-12)


def test_rejects_covariance_count_mismatch():
    with pytest.raises(InputError, match=r"need one 6x6 covariance per conic: 3 conics, 2 covariances"):
        tolerance_from_conic_covariances(CONICS, [np.eye(6)] * 2)
