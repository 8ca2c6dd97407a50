"""Projective invariants: closed-form values, exact invariance, permutations, degeneracies.

Ground truth is either a closed form derived by hand (stated next to each
test) or the value on the model plane before a seeded random plane-to-image
homography; invariance is checked to 1e-9 relative.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, transform_conic
from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.invariants.projective import (
    conic_pair_invariants,
    conic_point_invariant,
    cross_ratio,
    five_point_invariants,
    non_euclidean_distance,
    symmetric_pair_invariants,
)

REL = 1e-9
PHI = (1 + math.sqrt(5)) / 2


def random_homography(rng: np.random.Generator) -> np.ndarray:
    """Plane (mm) -> image (px) homography ``K [r1 r2 t]`` of a camera 0.4-1 m away, slant <= 60 deg."""
    slant, tilt, spin = rng.uniform(0, math.radians(60)), rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)

    def rot_z(a: float) -> np.ndarray:
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    rot_x = np.array([[1, 0, 0], [0, math.cos(slant), -math.sin(slant)], [0, math.sin(slant), math.cos(slant)]])
    rot = rot_z(tilt) @ rot_x @ rot_z(spin)
    t = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(400, 1000)])
    k = np.array([[rng.uniform(500, 1500), 0, 320], [0, 0, 240], [0, 0, 1]])
    k[1, 1] = k[0, 0] * rng.uniform(0.98, 1.02)
    return k @ np.column_stack([rot[:, 0], rot[:, 1], t])


def map_points(hom: np.ndarray, pts: np.ndarray) -> np.ndarray:
    h = np.column_stack([pts, np.ones(len(pts))]) @ hom.T
    return h[:, :2] / h[:, 2:]


def random_ellipse(rng: np.random.Generator) -> np.ndarray:
    a = rng.uniform(10, 60)
    return ellipse_to_matrix(
        Ellipse(rng.uniform(-80, 80), rng.uniform(-80, 80), a, a * rng.uniform(0.3, 1), rng.uniform(-1.5, 1.5))
    )


def circle(cx: float, r: float) -> np.ndarray:
    return ellipse_to_matrix(Ellipse(cx, 0.0, r, r, 0.0))


def regular_pentagon(radius: float = 50.0) -> np.ndarray:
    t = math.pi / 2 + 2 * math.pi * np.arange(5) / 5
    return radius * np.column_stack([np.cos(t), np.sin(t)])


# --- conic pairs -----------------------------------------------------------


@pytest.mark.parametrize(("r", "t"), [(2.0, 0.0), (0.5, 0.2), (1.5, 3.0), (0.3, 4.0)])
def test_pair_invariants_of_two_circles_match_closed_form(r: float, t: float) -> None:
    # Unit circle at the origin and a circle of radius r centred at (t, 0):
    # det-normalised, I1 = (2 + r^2 - t^2) / r^(2/3), I2 = (1 + 2 r^2 - t^2) / r^(4/3).
    i1, i2 = conic_pair_invariants(circle(0, 1), circle(t, r))
    assert i1 == pytest.approx((2 + r**2 - t**2) / r ** (2 / 3), rel=REL)
    assert i2 == pytest.approx((1 + 2 * r**2 - t**2) / r ** (4 / 3), rel=REL)


def test_pair_invariants_of_equal_conics_are_three() -> None:
    c = random_ellipse(np.random.default_rng(1))
    assert conic_pair_invariants(c, 2.5 * c) == pytest.approx((3.0, 3.0), rel=REL)


@pytest.mark.parametrize("seed", range(10))
def test_pair_invariants_unchanged_by_homography(seed: int) -> None:
    rng = np.random.default_rng(seed)
    c1, c2, hom = random_ellipse(rng), random_ellipse(rng), random_homography(rng)
    plane = conic_pair_invariants(c1, c2)
    image = conic_pair_invariants(transform_conic(c1, hom), transform_conic(c2, hom))
    assert image == pytest.approx(plane, rel=REL)
    assert symmetric_pair_invariants(transform_conic(c1, hom), transform_conic(c2, hom)) == pytest.approx(
        symmetric_pair_invariants(c1, c2), rel=REL
    )


def test_small_conics_far_from_the_origin_keep_full_accuracy() -> None:
    # A 0.5 px circle and a 3 px ellipse 2000 px from the origin: the same
    # pair moved to the origin (a translation is a homography) must agree.
    far = [
        ellipse_to_matrix(Ellipse(2000.0, 1500.0, 0.5, 0.5, 0.0)),
        ellipse_to_matrix(Ellipse(2004.0, 1499.0, 3.0, 2.0, 0.4)),
    ]
    near = [ellipse_to_matrix(Ellipse(0.0, 0.0, 0.5, 0.5, 0.0)), ellipse_to_matrix(Ellipse(4.0, -1.0, 3.0, 2.0, 0.4))]
    assert conic_pair_invariants(*far) == pytest.approx(conic_pair_invariants(*near), rel=REL)


@pytest.mark.parametrize("seed", range(5))
def test_pair_invariants_of_a_parabola_and_a_hyperbola_unchanged_by_homography(seed: int) -> None:
    # Non-central conics take the unconditioned path for the parabola.
    rng = np.random.default_rng(50 + seed)
    parabola = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -0.5], [0.0, -0.5, 0.0]]) * rng.uniform(0.5, 2)  # y = x^2
    hyperbola = np.diag([1.0, -rng.uniform(0.5, 2), -rng.uniform(1, 9)])
    hom = np.eye(3) + rng.uniform(-0.2, 0.2, (3, 3))
    plane = conic_pair_invariants(parabola, hyperbola)
    image = conic_pair_invariants(transform_conic(parabola, hom), transform_conic(hyperbola, hom))
    assert image == pytest.approx(plane, rel=REL)


def test_pair_invariants_ignore_scale_and_sign_of_the_matrices() -> None:
    rng = np.random.default_rng(3)
    c1, c2 = random_ellipse(rng), random_ellipse(rng)
    assert conic_pair_invariants(-7.0 * c1, 0.01 * c2) == pytest.approx(conic_pair_invariants(c1, c2), rel=REL)


def test_swapping_the_conics_swaps_i1_i2_and_keeps_s1_s2() -> None:
    rng = np.random.default_rng(4)
    c1, c2 = random_ellipse(rng), random_ellipse(rng)
    i1, i2 = conic_pair_invariants(c1, c2)
    assert conic_pair_invariants(c2, c1) == pytest.approx((i2, i1), rel=REL)
    s = symmetric_pair_invariants(c1, c2)
    assert s == pytest.approx((i1 + i2, i1 * i2), rel=REL)
    assert symmetric_pair_invariants(c2, c1) == pytest.approx(s, rel=REL)


def test_pair_invariants_reject_a_degenerate_conic() -> None:
    line_pair = np.diag([1.0, -1.0, 0.0])  # x^2 - y^2 = 0: two lines
    with pytest.raises(GeometryError, match="second conic is degenerate"):
        conic_pair_invariants(circle(0, 1), line_pair)


def test_pair_invariants_reject_a_non_3x3_matrix() -> None:
    with pytest.raises(GeometryError, match="3x3"):
        conic_pair_invariants(np.eye(2), circle(0, 1))


def test_pair_invariants_reject_nan_entries() -> None:
    bad = circle(0, 1)
    bad[0, 1] = bad[1, 0] = np.nan
    with pytest.raises(GeometryError, match="NaN"):
        conic_pair_invariants(circle(0, 2), bad)


def test_pair_invariants_reject_a_zero_matrix() -> None:
    with pytest.raises(GeometryError, match="zero"):
        conic_pair_invariants(np.zeros((3, 3)), circle(0, 1))


# --- five points -------------------------------------------------------------


def test_regular_pentagon_gives_the_golden_ratio() -> None:
    # Table XI pattern A: design values 0.618 and 2.618, i.e. 1/phi and phi^2.
    assert five_point_invariants(regular_pentagon()) == pytest.approx((1 / PHI, PHI**2), rel=REL)


def test_five_point_invariants_match_the_canonical_frame() -> None:
    # p1..p4 at the corners of the unit square: with p = (x, y, 1),
    # M431 = M421 = M432 = -1, M521 = -y, M531 = x - y, M532 = x - 1
    # (expanding the determinants), so I1 = y / (y - x) and I2 = (1 - x) / y.
    x, y = 0.3, 1.7
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [x, y]], dtype=float)
    assert five_point_invariants(pts) == pytest.approx((y / (y - x), (1 - x) / y), rel=REL)


@pytest.mark.parametrize("seed", range(10))
def test_five_point_invariants_unchanged_by_homography(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    pts = regular_pentagon() + rng.uniform(-15, 15, size=(5, 2))
    hom = random_homography(rng)
    assert five_point_invariants(map_points(hom, pts)) == pytest.approx(five_point_invariants(pts), rel=REL)


def test_five_point_invariants_reject_a_collinear_triple() -> None:
    pts = regular_pentagon()
    pts[4] = (pts[0] + pts[2]) / 2  # p5 on the segment p1 p3
    with pytest.raises(GeometryError, match=r"points 1, 3, 5 are collinear"):
        five_point_invariants(pts)


def test_five_point_invariants_reject_coincident_points() -> None:
    pts = regular_pentagon()
    pts[3] = pts[1]
    with pytest.raises(GeometryError, match=r"points 1, 2, 4 are coincident"):
        five_point_invariants(pts)


def test_five_point_invariants_reject_the_wrong_number_of_points() -> None:
    with pytest.raises(InputError, match=r"5 points of shape \(5, 2\), got shape \(4, 2\)"):
        five_point_invariants(regular_pentagon()[:4])


def test_five_point_invariants_reject_nan() -> None:
    pts = regular_pentagon()
    pts[2, 0] = np.nan
    with pytest.raises(InputError, match="finite"):
        five_point_invariants(pts)


# --- cross ratio -------------------------------------------------------------


def _on_line(t: list[float]) -> np.ndarray:
    direction = np.array([math.cos(0.7), math.sin(0.7)])
    return np.array([10.0, -4.0]) + np.outer(t, direction)


def test_cross_ratio_of_equally_spaced_points() -> None:
    # (AC / BC) / (AD / BD) at 0, 1, 2, 3: (2 / 1) / (3 / 2) = 4/3.
    assert cross_ratio(_on_line([0, 1, 2, 3])) == pytest.approx(4 / 3, rel=REL)


@pytest.mark.parametrize("seed", range(10))
def test_cross_ratio_unchanged_by_homography(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    t = np.sort(rng.uniform(-80, 80, 4))
    pts = np.column_stack([t, 0.5 * t + 3.0])
    expected = ((t[2] - t[0]) * (t[3] - t[1])) / ((t[2] - t[1]) * (t[3] - t[0]))
    assert cross_ratio(pts) == pytest.approx(expected, rel=REL)
    assert cross_ratio(map_points(random_homography(rng), pts)) == pytest.approx(expected, rel=REL)


def test_cross_ratio_permutations() -> None:
    # Swapping both pairs keeps the value; swapping C and D inverts it.
    pts = _on_line([0.0, 1.3, 2.0, 5.5])
    cr = cross_ratio(pts)
    assert cross_ratio(pts[[1, 0, 3, 2]]) == pytest.approx(cr, rel=REL)
    assert cross_ratio(pts[[2, 3, 0, 1]]) == pytest.approx(cr, rel=REL)
    assert cross_ratio(pts[[0, 1, 3, 2]]) == pytest.approx(1 / cr, rel=REL)


def test_cross_ratio_rejects_two_coincident_points() -> None:
    with pytest.raises(GeometryError, match="points B and D coincide"):
        cross_ratio(_on_line([0, 1, 2, 1]))


def test_cross_ratio_rejects_four_coincident_points() -> None:
    with pytest.raises(GeometryError, match="all four points coincide"):
        cross_ratio(np.full((4, 2), 3.0))


def test_cross_ratio_rejects_points_off_the_line() -> None:
    pts = _on_line([0, 1, 2, 3])
    pts[2] += [0.5, -0.5]
    with pytest.raises(GeometryError, match="needs collinear points: point C"):
        cross_ratio(pts)


def test_cross_ratio_rejects_the_wrong_number_of_points() -> None:
    with pytest.raises(InputError, match=r"4 points of shape \(4, 2\)"):
        cross_ratio(_on_line([0, 1, 2]))


# --- distinguished conic: Eq. 3 and the distance of Eq. 13 -------------------


def test_distance_inside_a_circle_is_the_hyperbolic_distance() -> None:
    # Unit circle c = diag(1, 1, -1), x1 = (0, 0), x2 = (r, 0):
    # f = 1 / (1 - r^2) = cosh^2(delta), so delta = artanh(r).
    r = 0.6
    unit = circle(0, 1)
    assert conic_point_invariant(unit, [0, 0], [r, 0]) == pytest.approx(1 / (1 - r**2), rel=REL)
    assert non_euclidean_distance(unit, [0, 0], [r, 0]) == pytest.approx(math.atanh(r), rel=REL)


def test_distance_outside_a_circle_uses_the_cosine_branch() -> None:
    # x1 = (2, 0), x2 = (0, 2): x1^T c x2 = -1, x^T c x = 3 each, f = 1/9 = cos^2(delta).
    unit = circle(0, 1)
    assert conic_point_invariant(unit, [2, 0], [0, 2]) == pytest.approx(1 / 9, rel=REL)
    assert non_euclidean_distance(unit, [2, 0], [0, 2]) == pytest.approx(math.acos(1 / 3), rel=REL)


def test_distance_is_symmetric_and_zero_for_a_point_to_itself() -> None:
    c = ellipse_to_matrix(Ellipse(3, 1, 40, 20, 0.3))
    x1, x2 = np.array([5.0, 2.0]), np.array([-10.0, 7.0])
    assert non_euclidean_distance(c, x1, x2) == pytest.approx(non_euclidean_distance(c, x2, x1), rel=REL)
    assert non_euclidean_distance(c, x1, x1) == pytest.approx(0.0, abs=1e-6)


def test_hyperbolic_distance_is_additive_along_a_line() -> None:
    # Collinear points inside the conic: delta(a, c) = delta(a, b) + delta(b, c).
    c = ellipse_to_matrix(Ellipse(0, 0, 50, 30, 0.4))
    a, b, d = np.array([-20.0, -5.0]), np.array([0.0, 2.0]), np.array([30.0, 12.5])
    total = non_euclidean_distance(c, a, d)
    assert non_euclidean_distance(c, a, b) + non_euclidean_distance(c, b, d) == pytest.approx(total, rel=REL)


@pytest.mark.parametrize("seed", range(10))
def test_conic_point_invariant_and_distance_unchanged_by_homography(seed: int) -> None:
    rng = np.random.default_rng(300 + seed)
    c = random_ellipse(rng)
    pts = rng.uniform(-100, 100, size=(2, 2))
    hom = random_homography(rng)
    img = map_points(hom, pts)
    image_conic = transform_conic(c, hom)
    assert conic_point_invariant(image_conic, img[0], img[1]) == pytest.approx(
        conic_point_invariant(c, pts[0], pts[1]), rel=REL
    )
    if conic_point_invariant(c, pts[0], pts[1]) >= 0:
        assert non_euclidean_distance(image_conic, img[0], img[1]) == pytest.approx(
            non_euclidean_distance(c, pts[0], pts[1]), rel=REL
        )


def test_distance_rejects_points_on_opposite_sides() -> None:
    with pytest.raises(GeometryError, match="opposite sides of the conic"):
        non_euclidean_distance(circle(0, 1), [0, 0], [3, 0])


def test_conic_point_invariant_rejects_a_point_on_the_conic() -> None:
    with pytest.raises(GeometryError, match=r"x2 = \[0.0, 1.0\] lies on the distinguished conic"):
        conic_point_invariant(circle(0, 1), [0.2, 0.1], [0.0, 1.0])


def test_conic_point_invariant_rejects_a_malformed_point() -> None:
    with pytest.raises(InputError, match=r"x1 must be a point \(u, v\)"):
        conic_point_invariant(circle(0, 1), [0.2, 0.1, 1.0], [0.0, 0.5])


def test_conic_point_invariant_rejects_a_non_finite_point() -> None:
    with pytest.raises(InputError, match="x2 must be finite"):
        conic_point_invariant(circle(0, 1), [0.2, 0.1], [np.inf, 0.5])
