"""The core's shared argument check: a float array of a given shape with finite entries."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition._checks import finite_array
from invariant_recognition.errors import GeometryError, InputError


def test_a_finite_array_of_the_shape_comes_back_as_floats() -> None:
    out = finite_array([[1, 2, 3], [4, 5, 6], [7, 8, 9]], (3, 3), "M")
    assert out.dtype == float and np.array_equal(out, np.arange(1.0, 10.0).reshape(3, 3))


def test_rejects_a_wrong_shape() -> None:
    with pytest.raises(GeometryError, match=r"^t must be a finite 3-vector, got \[1.0, 2.0\]$"):
        finite_array([1.0, 2.0], (3,), "t")


def test_rejects_a_non_finite_entry_with_the_error_and_text_asked_for() -> None:
    with pytest.raises(InputError, match=r"^conic 2 must be a finite 3x3 matrix, got shape \(3, 3\)$"):
        finite_array(np.full((3, 3), np.nan), (3, 3), "conic 2", InputError, shown="shape (3, 3)")
