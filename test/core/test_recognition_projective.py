"""Projective homographies from one conic-pair correspondence (recognition.projective)."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse, transform_conic
from invariant_recognition.errors import GeometryError
from invariant_recognition.recognition.projective import conic_mismatch, pair_homographies
from invariant_recognition.recognition.verification import conic_distance_px

# A perspective homography, model mm -> pixels (rows: 8 px/mm, a tilt term).
H_TRUE = np.array([[8.0, 0.5, 320.0], [0.3, 7.0, 240.0], [0.001, 0.002, 1.0]])

DISJOINT = (Ellipse(0, 0, 40, 25, 0.2), Ellipse(70, 10, 20, 15, 1.0))
NESTED = (Ellipse(0, 0, 40, 25, 0.2), Ellipse(5, 2, 15, 8, 1.1))
CROSSING = (Ellipse(0, 0, 40, 25, 0.3), Ellipse(20, 0, 45, 10, 0.3))


def _unit(h: np.ndarray) -> np.ndarray:
    h = h / np.linalg.norm(h)
    return -h if h[2, 2] < 0 else h


@pytest.mark.parametrize(
    ("pair", "count"), [(DISJOINT, 4), (NESTED, 4), (CROSSING, 2)], ids=["disjoint", "nested", "crossing"]
)
def test_true_homography_is_among_the_solutions(pair: tuple[Ellipse, Ellipse], count: int) -> None:
    model = tuple(ellipse_to_matrix(e) for e in pair)
    image = tuple(transform_conic(m, H_TRUE) for m in model)
    sols = pair_homographies(model, image)
    # Two conics in general position are fixed by 4 projectivities (real
    # self-polar triangle); crossing in two real points leaves 2 real ones.
    assert len(sols) == count
    errors = [np.linalg.norm(s.H - _unit(H_TRUE)) for s in sols]
    assert min(errors) < 1e-8
    for s in sols:  # every solution maps both conics exactly
        assert s.residual < 1e-8
        for m, c in zip(model, image):
            assert conic_mismatch(transform_conic(m, s.H), c) < 1e-8


def test_wrong_solutions_differ_off_the_pair() -> None:
    model = tuple(ellipse_to_matrix(e) for e in DISJOINT)
    image = tuple(transform_conic(m, H_TRUE) for m in model)
    third = ellipse_to_matrix(Ellipse(30, 40, 10, 6, 0.0))
    truth = transform_conic(third, H_TRUE)
    mismatches = sorted(conic_mismatch(transform_conic(third, s.H), truth) for s in pair_homographies(model, image))
    assert mismatches[0] < 1e-8
    assert all(m > 1e-3 for m in mismatches[1:])


def test_perturbed_image_pair_still_gives_a_close_homography() -> None:
    # Image ellipses off by 0.3 px in centre and 0.5 % in size (a poor fit):
    # the best solution still maps a third conic to within ~1 px.
    model = tuple(ellipse_to_matrix(e) for e in DISJOINT)
    image = []
    for m, (du, dv, k) in zip(model, [(0.3, -0.2, 1.005), (-0.3, 0.3, 0.995)]):
        e = matrix_to_ellipse(transform_conic(m, H_TRUE))
        image.append(ellipse_to_matrix(Ellipse(e.cx + du, e.cy + dv, e.a * k, e.b * k, e.theta)))
    sols = pair_homographies(model, tuple(image))
    assert sols
    third = ellipse_to_matrix(Ellipse(30, 40, 10, 6, 0.0))
    truth = transform_conic(third, H_TRUE)
    best = min(conic_distance_px(transform_conic(third, s.H), truth) for s in sols)
    assert best < 1.5


def test_degenerate_conic_is_rejected() -> None:
    line_pair = np.diag([1.0, -1.0, 0.0])
    good = ellipse_to_matrix(DISJOINT[0])
    with pytest.raises(GeometryError, match="degenerate"):
        pair_homographies((line_pair, good), (good, good))


def test_mismatch_ignores_scale_and_sign() -> None:
    c = ellipse_to_matrix(DISJOINT[0])
    assert conic_mismatch(c, -3.0 * c) == pytest.approx(0.0, abs=1e-12)
    unit = ellipse_to_matrix(Ellipse(0.0, 0.0, 1.0, 0.6, 0.0))
    shifted = ellipse_to_matrix(Ellipse(0.5, 0.0, 1.0, 0.6, 0.0))
    assert conic_mismatch(unit, shifted) > 0.1


def test_the_model_side_is_computed_once_per_pair_and_gives_the_same_solutions() -> None:
    from invariant_recognition.recognition import projective

    model = tuple(ellipse_to_matrix(e) for e in NESTED)
    image = tuple(transform_conic(m, H_TRUE) for m in model)
    projective._model_side.cache_clear()
    first = pair_homographies(model, image)
    again = pair_homographies(tuple(m.copy() for m in model), image)  # equal matrices, other arrays
    info = projective._model_side.cache_info()
    assert (info.misses, info.hits) == (1, 1)
    assert [(s.H.tolist(), s.residual, s.degenerate) for s in again] == \
        [(s.H.tolist(), s.residual, s.degenerate) for s in first]
    # Another image of the same model pair reuses it and still finds its own homography.
    other = np.array([[6.0, -0.4, 300.0], [0.5, 6.5, 200.0], [-0.001, 0.0015, 1.0]])
    sols = pair_homographies(model, tuple(transform_conic(m, other) for m in model))
    assert projective._model_side.cache_info().hits == 2
    assert min(np.linalg.norm(s.H - _unit(other)) for s in sols) < 1e-8


def test_a_degenerate_model_conic_is_rejected_every_time() -> None:
    # Errors are not cached: the second call raises as the first.
    model = (ellipse_to_matrix(DISJOINT[0]), np.diag([1.0, 1.0, 0.0]))
    image = tuple(ellipse_to_matrix(e) for e in DISJOINT)
    for _ in range(2):
        with pytest.raises(GeometryError):
            pair_homographies(model, image)


def test_pairs_solved_together_give_each_pair_s_own_solutions() -> None:
    # A frame's pairs mixed: real and complex pencil eigenvalues (crossing conics) in one stack,
    # concentric circles (degenerate), a pair with a degenerate conic (None), a poor fit.
    from invariant_recognition.recognition.projective import pair_homographies_many

    other = np.array([[6.0, -0.4, 300.0], [0.5, 6.5, 200.0], [-0.001, 0.0015, 1.0]])
    circles = (ellipse_to_matrix(Ellipse(0, 0, 30, 30, 0.0)), ellipse_to_matrix(Ellipse(0, 0, 18, 18, 0.0)))
    pairs = []
    for h in (H_TRUE, other):
        for shapes in (DISJOINT, CROSSING, NESTED):
            model = tuple(ellipse_to_matrix(e) for e in shapes)
            pairs.append((model, tuple(transform_conic(m, h) for m in model)))
        pairs.append((circles, tuple(transform_conic(m, h) for m in circles)))
    good = ellipse_to_matrix(DISJOINT[0])
    pairs.insert(3, ((np.diag([1.0, -1.0, 0.0]), good), (good, good)))
    e = matrix_to_ellipse(pairs[0][1][0])
    poor = ellipse_to_matrix(Ellipse(e.cx + 0.3, e.cy, e.a * 1.01, e.b, e.theta))
    pairs.append((pairs[0][0], (poor, pairs[0][1][1])))
    together = pair_homographies_many(pairs)
    assert together[3] is None
    assert [len(s) for k, s in enumerate(together) if k != 3] == [4, 2, 4, 4, 4, 2, 4, 4, 4]
    assert together[4][0].degenerate and together[8][0].degenerate and not together[0][0].degenerate
    for k, (pair, found) in enumerate(zip(pairs, together)):
        if k == 3:
            continue
        alone = pair_homographies(*pair)
        assert [s.degenerate for s in found] == [s.degenerate for s in alone]
        np.testing.assert_allclose([s.residual for s in found], [s.residual for s in alone], rtol=0, atol=1e-12)
        # The same solutions (those of equal residual, here exact fits, may come in another order).
        for a in found:
            assert min(np.abs(a.H - b.H).max() for b in alone) < 1e-12
    assert pair_homographies_many([]) == []


def test_conditioners_centre_and_scale_each_pair_and_leave_non_ellipses_alone() -> None:
    from invariant_recognition.recognition.projective import _conditioners

    pairs = [tuple(transform_conic(ellipse_to_matrix(e), H_TRUE) for e in shapes) for shapes in (DISJOINT, NESTED)]
    hyperbola = np.diag([1.0, -1.0, -4.0])
    pairs.append((ellipse_to_matrix(DISJOINT[0]), hyperbola))
    pairs.append((-3.0 * pairs[0][0], pairs[0][1]))  # the sign and scale of a conic matrix do not matter
    found = _conditioners(np.array(pairs))
    for pair, t in zip(pairs[:2], found[:2]):
        shapes = [matrix_to_ellipse(transform_conic(c, np.linalg.inv(t))) for c in pair]  # T^T C T
        assert np.mean([s.cx for s in shapes]) == pytest.approx(0.0, abs=1e-9)
        assert np.mean([s.cy for s in shapes]) == pytest.approx(0.0, abs=1e-9)
        assert np.mean([np.sqrt(s.a * s.b) for s in shapes]) == pytest.approx(1.0, rel=1e-9)
        assert t[0, 1] == t[1, 0] == t[2, 0] == t[2, 1] == 0.0 and t[0, 0] == t[1, 1] and t[2, 2] == 1.0
    np.testing.assert_array_equal(found[2], np.eye(3))
    np.testing.assert_allclose(found[3], found[0], rtol=1e-15)


# Concentric homothetic ellipses (a ring set): their pencil has a repeated eigenvalue.
RING_SET = tuple(Ellipse(0.0, 0.0, 40.0 * s, 27.0 * s, 0.5) for s in (1.0, 0.72, 0.54, 0.28))


@pytest.mark.parametrize("noise_px", [0.0, 0.02])
def test_a_member_of_a_ring_set_s_family_maps_every_ring_of_the_view(noise_px: float) -> None:
    # A ring set's pair fixes H up to a rotation of the set onto itself, which maps every ring of the set onto
    # its image: the member returned must do so, exactly for the exact image conics, and for conics fitted
    # within a few hundredths of a px (which split the repeated eigenvalue) within 0.5 px: that noise on a
    # pair, carried out to rings up to 3.6 times its size (the (1, 2) pair to the outer ring).
    rng = np.random.default_rng(5)
    model = [ellipse_to_matrix(e) for e in RING_SET]
    truths = [transform_conic(m, H_TRUE) for m in model]
    for trial in range(6):
        fitted = []
        for t in truths:
            e = matrix_to_ellipse(t)
            du, dv, da, db = rng.normal(0.0, noise_px, 4)
            fitted.append(ellipse_to_matrix(Ellipse(e.cx + du, e.cy + dv, e.a + da, e.b + db,
                                                    e.theta + rng.normal(0.0, noise_px / 20))))
        for i, j in ((0, 1), (0, 3), (1, 2)):
            sols = pair_homographies((model[i], model[j]), (fitted[i], fitted[j]))
            assert sols and all(s.degenerate for s in sols)
            worst = min(max(conic_distance_px(transform_conic(m, s.H), t) for m, t in zip(model, truths))
                        for s in sols)
            assert worst < (1e-6 if noise_px == 0.0 else 0.5), (trial, i, j, worst)
