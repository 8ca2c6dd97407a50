"""Concentric homothetic conic pairs (invariant_recognition.invariants.concentric) and the model entries that name them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.invariants.concentric import (
    IMAGE_TOLERANCE,
    MODEL_TOLERANCE,
    concentric_pair_flags,
    concentric_pairs,
    concentric_table,
    ellipse_shapes,
)
from invariant_recognition.conic import Ellipse, ellipse_to_matrix, transform_conic
from invariant_recognition.modelbase import model_from_spec
from invariant_recognition.render import model_specs

OUTER = Ellipse(10.0, -4.0, 30.0, 18.0, 0.3)


def _scaled(e: Ellipse, k: float, dx: float = 0.0, dtheta: float = 0.0, ratio: float = 1.0) -> np.ndarray:
    return ellipse_to_matrix(Ellipse(e.cx + dx, e.cy, e.a * k, e.b * k * ratio, e.theta + dtheta))


def test_shapes_are_the_ellipses_numbers() -> None:
    shapes = ellipse_shapes([ellipse_to_matrix(OUTER), np.diag([1.0, 1.0, 1.0])])  # the second is no real ellipse
    np.testing.assert_allclose(shapes.centres[0], [10.0, -4.0], atol=1e-9)
    assert shapes.minor[0] == pytest.approx(18.0) and shapes.major[0] == pytest.approx(30.0)
    assert np.linalg.det(shapes.normal[0]) == pytest.approx(1.0)
    assert np.isnan(shapes.centres[1]).all() and math.isnan(shapes.minor[1])


def test_homothetic_concentric_pair_is_found_and_others_are_not() -> None:
    conics = [
        ellipse_to_matrix(OUTER),
        _scaled(OUTER, 0.6),  # concentric homothetic
        _scaled(OUTER, 0.6, dtheta=0.5),  # concentric, turned: not homothetic
        _scaled(OUTER, 0.6, ratio=0.7),  # concentric, another axis ratio
        _scaled(OUTER, 0.6, dx=40.0),  # homothetic, apart
    ]
    assert concentric_pairs(conics) == frozenset({(0, 1)})
    table = concentric_table(ellipse_shapes(conics), MODEL_TOLERANCE)
    assert table[0, 1] and table[1, 0] and not table.diagonal().any()



def test_pair_flags_are_the_table_at_the_pairs_asked() -> None:
    conics = [ellipse_to_matrix(OUTER), _scaled(OUTER, 0.6), _scaled(OUTER, 0.6, dtheta=0.5), _scaled(OUTER, 0.8),
              _scaled(OUTER, 0.6, dx=40.0), np.diag([1.0, 1.0, 1.0])]  # the last is no real ellipse
    shapes = ellipse_shapes(conics)
    first, second = np.array([0, 1, 0, 2, 3, 4, 5, 2]), np.array([1, 3, 2, 1, 0, 1, 0, 2])
    for tolerance in (MODEL_TOLERANCE, IMAGE_TOLERANCE):
        flags = concentric_pair_flags(shapes, tolerance, first, second)
        assert flags.tolist() == concentric_table(shapes, tolerance)[first, second].tolist()
    assert concentric_pair_flags(shapes, MODEL_TOLERANCE, first, second).tolist() == [
        True, True, False, False, True, False, False, False]

def test_image_tolerance_takes_a_perspective_view_of_a_ring() -> None:
    # A ring seen at 50 degrees of slant: the image centres part and the shapes differ a little.
    h = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, math.cos(0.87), 0.0], [0.0, math.sin(0.87), 0.45]])
    ring = [transform_conic(ellipse_to_matrix(Ellipse(0, 0, 0.03, 0.018, 0.3)), h),
            transform_conic(ellipse_to_matrix(Ellipse(0, 0, 0.015, 0.009, 0.3)), h)]
    assert concentric_pairs(ring, MODEL_TOLERANCE) == frozenset()  # not exactly concentric any more
    assert concentric_pairs(ring, IMAGE_TOLERANCE) == frozenset({(0, 1)})


@pytest.mark.parametrize("name, expected, only", [
    ("pair_01", set(), False),
    ("ring_01", {(0, 1)}, True),
    ("concentric_01", {(0, 1)}, True),
    ("annulus_disk_01", {(0, 1)}, False),
    ("two_rings_01", {(0, 1), (2, 3)}, False),
    ("nested_01", {(0, 1), (0, 2), (1, 2)}, True),
])
def test_model_entries_name_their_concentric_pairs(name: str, expected: set, only: bool) -> None:
    (spec,) = model_specs(name)
    model = model_from_spec(spec)
    assert model.concentric_pairs == expected
    assert model.only_concentric is only
