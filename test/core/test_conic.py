"""Conic matrices: ellipse parameters, coefficients, transforms, normalisation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.conic import (
    Ellipse,
    algebraic_residuals,
    conic_centre,
    conic_matrices,
    conic_from_coefficients,
    conic_to_coefficients,
    ellipse_rows,
    ellipse_to_matrix,
    is_ellipse,
    matrices_to_ellipses,
    matrix_to_ellipse,
    normalise_conic,
    sample_ellipse,
    transform_conic,
)
from invariant_recognition.errors import GeometryError, InputError

RNG = np.random.default_rng(7)


def _random_ellipse() -> Ellipse:
    a = RNG.uniform(5, 200)
    return Ellipse(RNG.uniform(-300, 300), RNG.uniform(-300, 300), a, a * RNG.uniform(0.05, 1.0), RNG.uniform(-1.5, 1.5))


@pytest.mark.parametrize("seed", range(20))
def test_ellipse_matrix_round_trip(seed: int) -> None:
    e = _random_ellipse()
    back = matrix_to_ellipse(ellipse_to_matrix(e))
    assert back.cx == pytest.approx(e.cx, abs=1e-9)
    assert back.cy == pytest.approx(e.cy, abs=1e-9)
    assert back.a == pytest.approx(e.a, rel=1e-9)
    assert back.b == pytest.approx(e.b, rel=1e-9)
    if e.b / e.a < 0.999:  # the angle of a circle is undefined
        assert math.remainder(back.theta - e.theta, math.pi) == pytest.approx(0, abs=1e-7)


def test_either_sign_of_the_matrix_gives_the_same_ellipse() -> None:
    e = Ellipse(3, -2, 40, 15, 0.5)
    for mat in (ellipse_to_matrix(e), -ellipse_to_matrix(e), -7.5 * ellipse_to_matrix(e)):
        back = matrix_to_ellipse(mat)
        assert (back.a, back.b) == pytest.approx((40, 15), rel=1e-9)
        assert back.theta == pytest.approx(0.5, abs=1e-9)


def test_sampled_points_lie_on_the_conic() -> None:
    e = Ellipse(10, -4, 50, 20, 0.4)
    pts = sample_ellipse(e, 64)
    assert np.abs(algebraic_residuals(ellipse_to_matrix(e), pts)).max() < 1e-12
    assert np.allclose(conic_centre(ellipse_to_matrix(e)), [10, -4])


def test_coefficients_round_trip() -> None:
    coeffs = np.array([1.0, 0.3, 2.0, -4.0, 5.0, -30.0])
    assert np.allclose(conic_to_coefficients(conic_from_coefficients(*coeffs)), coeffs)


def test_transform_maps_points_on_the_conic() -> None:
    e = Ellipse(0, 0, 40, 25, 0.2)
    hom = np.array([[1.1, 0.2, 30], [-0.1, 0.9, 10], [1e-3, -2e-3, 1]])
    pts = sample_ellipse(e, 32)
    mapped = (hom @ np.column_stack([pts, np.ones(32)]).T).T
    mapped = mapped[:, :2] / mapped[:, 2:]
    image = transform_conic(ellipse_to_matrix(e), hom)
    assert np.abs(algebraic_residuals(image, mapped)).max() < 1e-12
    assert np.linalg.norm(image) == pytest.approx(1.0)


def test_normalise_gives_unit_determinant_for_either_sign() -> None:
    c = ellipse_to_matrix(Ellipse(1, 2, 30, 10, 0.0))
    assert np.linalg.det(normalise_conic(c)) == pytest.approx(1.0)
    assert np.linalg.det(normalise_conic(-5 * c)) == pytest.approx(1.0)


def test_is_ellipse_rejects_hyperbola_and_imaginary() -> None:
    assert is_ellipse(ellipse_to_matrix(Ellipse(0, 0, 3, 2, 0)))
    assert not is_ellipse(np.diag([1.0, -1.0, -1.0]))  # hyperbola x^2 - y^2 = 1
    assert not is_ellipse(np.diag([1.0, 1.0, 1.0]))  # x^2 + y^2 = -1, no real points


def test_rejects_non_positive_axes() -> None:
    with pytest.raises(GeometryError, match="axes must be positive"):
        ellipse_to_matrix(Ellipse(0, 0, 0.0, 1.0, 0))


def test_rejects_wrong_shape() -> None:
    with pytest.raises(GeometryError, match="3x3"):
        normalise_conic(np.eye(2))


def test_rejects_nan() -> None:
    with pytest.raises(GeometryError, match="NaN"):
        matrix_to_ellipse(np.full((3, 3), np.nan))


def test_rejects_degenerate_normalisation() -> None:
    with pytest.raises(GeometryError, match="degenerate"):
        normalise_conic(np.diag([1.0, 1.0, 0.0]))


def test_rejects_singular_homography() -> None:
    with pytest.raises(GeometryError, match="singular"):
        transform_conic(np.eye(3), np.zeros((3, 3)))


def test_rejects_parabola_centre() -> None:
    with pytest.raises(GeometryError, match="no centre"):
        conic_centre(conic_from_coefficients(1, 0, 0, 0, -1, 0))  # y = x^2


def test_matrices_to_ellipses_is_matrix_to_ellipse_for_each_conic():
    # Ellipses at any scale and sign, and random symmetric matrices (mostly not ellipses).
    rng = np.random.default_rng(11)
    mats = []
    for k in range(2000):
        if k % 3:
            e = Ellipse(*rng.uniform(-500, 500, 2), *sorted(rng.uniform(0.5, 300, 2), reverse=True), rng.uniform(-3, 3))
            mats.append(ellipse_to_matrix(e) * rng.choice([-1.0, 1.0]) * 10 ** rng.uniform(-3, 3))
        else:
            m = rng.normal(size=(3, 3))
            mats.append(m + m.T)
    got = matrices_to_ellipses(np.array(mats))
    expected = []
    for m in mats:
        try:
            expected.append(matrix_to_ellipse(m))
        except GeometryError:
            expected.append(None)
    assert got == expected  # exactly: the same arithmetic
    assert 300 < sum(e is None for e in expected) < 1000  # both kinds were checked
    index, rows = ellipse_rows(np.array(mats))  # the numbers without the records, to the last bit
    assert index.tolist() == [n for n, e in enumerate(expected) if e is not None]
    assert rows.tolist() == [[e.cx, e.cy, e.a, e.b, e.theta] for e in (expected[n] for n in index.tolist())]


def test_matrices_to_ellipses_of_nothing_and_of_nan():
    assert matrices_to_ellipses(np.zeros((0, 3, 3))) == []
    index, rows = ellipse_rows(np.zeros((0, 3, 3)))
    assert index.shape == (0,) and rows.shape == (0, 5)
    assert ellipse_rows(np.diag([1.0, -1.0, 1.0])[None])[1].shape == (0, 5)  # a hyperbola: no row
    with pytest.raises(GeometryError, match="NaN or infinite"):
        matrices_to_ellipses(np.full((2, 3, 3), np.nan))
    with pytest.raises(GeometryError, match="NaN or infinite"):
        ellipse_rows(np.full((1, 3, 3), np.inf))


def test_conic_matrices_of_records_and_bare_matrices_and_their_rejection() -> None:
    class Record:
        matrix = np.diag([1.0, 2.0, -3.0])

    got = conic_matrices([np.eye(3), Record(), [[1, 0, 0], [0, 1, 0], [0, 0, -1]]])
    assert [m.dtype for m in got] == [np.float64] * 3
    np.testing.assert_array_equal(got[1], Record.matrix)
    assert conic_matrices([]) == []
    bad = np.eye(3)
    bad[2, 2] = np.nan
    with pytest.raises(InputError, match="conic 1 must be a finite 3x3 matrix"):
        conic_matrices([np.eye(3), bad, np.eye(2)])
    with pytest.raises(InputError, match=r"conic 0 must be a finite 3x3 matrix, got shape \(2, 2\)"):
        conic_matrices([np.eye(2), bad])
