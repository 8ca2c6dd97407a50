"""Point-set model files: exact round trip, one rejection per bad field."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from invariant_recognition.errors import ModelFileError
from invariant_recognition.shape import Basis
from invariant_recognition.shape.model_file import (
    PointSetSpec,
    dump_point_set_file,
    load_point_set_file,
    parse_point_set,
    point_set_to_mapping,
)


def _mapping(**changes) -> dict:
    b = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.3, -0.2, 1.1]]
    mapping = {"version": 1, "kind": "point_set", "label": "tetra", "units": "px", "projection": "weak_perspective",
               "basis": [0, 1, 2, 3], "B": [[2.0, 0.1, 0.0], [0.1, 1.5, 0.2], [0.0, 0.2, 1.0]], "points": b}
    mapping.update(changes)
    return mapping


def test_a_model_file_reads_back_exactly(tmp_path) -> None:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 3))
    B = np.linalg.inv(A @ A.T)
    B /= B[2, 2]
    b = np.concatenate([np.zeros((1, 3)), np.eye(3), rng.normal(size=(3, 3))])
    spec = PointSetSpec("tetra", "px", "weak_perspective", Basis(0, 1, 2, 3), B, b, np.array([0, 2, 4, 6, 7, 9, 11]),
                        0.25, 40)
    path = tmp_path / "m.yaml"
    dump_point_set_file(spec, path)
    back = load_point_set_file(path)
    np.testing.assert_array_equal(back.B, B)
    np.testing.assert_array_equal(back.b, b)
    np.testing.assert_array_equal(back.track_points, spec.track_points)
    assert (back.label, back.basis, back.residual_px, back.views) == ("tetra", spec.basis, 0.25, 40)


def test_defaults_without_optional_fields() -> None:
    spec = parse_point_set(_mapping())
    assert list(spec.track_points) == [0, 1, 2, 3, 4] and math.isnan(spec.residual_px) and spec.views == 0
    assert "rigidity" not in point_set_to_mapping(spec)


@pytest.mark.parametrize(("changes", "match"), [
    ({"kind": "conics"}, "kind: must be 'point_set'"),
    ({"version": 2}, "unsupported point-set model version"),
    ({"colour": "red"}, "unknown field"),
    ({"label": " "}, "label: must be a non-empty string"),
    ({"units": 3}, "units: must be a non-empty string"),
    ({"projection": "fisheye"}, "projection: must be one of"),
    ({"points": [[0, 0, 0]] * 3}, "a model holds 4 to"),
    ({"points": "many"}, "points: must be a list of rows"),
    ({"points": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.2, "x", 0]]}, "every element must be a number"),
    ({"points": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.2, 1e300, 0]]}, "finite and at most"),
    ({"points": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.2, 0]]}, "every row must hold 3 numbers"),
    ({"points": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 2], [0.2, 0.1, 0]]}, "basis points' the unit vectors"),
    ({"basis": [0, 1, 2, 2]}, "basis: must be four distinct indices below 5"),
    ({"basis": [0, 1, 2, True]}, "basis: must be a list of four point indices"),
    ({"B": [[1, 0], [0, 1]]}, "every row must hold 3 numbers"),
    ({"B": [[1, 0, 0], [0, 1, 0]]}, "B: must be 3x3"),
    ({"B": [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]}, "B: must be symmetric"),
    ({"B": [[1, 0, 0], [0, -1, 0], [0, 0, 1]]}, "B: must be positive definite"),
    ({"track_points": [0, 1, 2, 3]}, "must name 5 distinct track indices"),
    ({"track_points": [0, 1, 2, 3, -4]}, "must be a list of indices >= 0"),
    ({"rigidity": {"residual_px": -1, "views": 3}}, "residual_px: must be a number >= 0"),
    ({"rigidity": {"residual_px": 0.1, "views": 0}}, "views: must be a positive integer"),
    ({"rigidity": {"noise": 1}}, "rigidity: must be a mapping of"),
])
def test_a_bad_field_is_refused_by_name(changes: dict, match: str) -> None:
    with pytest.raises(ModelFileError, match=match):
        parse_point_set(_mapping(**changes), "m.yaml")


def test_a_missing_field_is_refused_by_name() -> None:
    mapping = _mapping()
    del mapping["B"]
    with pytest.raises(ModelFileError, match="m.yaml: B: missing"):
        parse_point_set(mapping, "m.yaml")


def test_a_file_that_is_not_a_mapping_is_refused(tmp_path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump([1, 2]))
    with pytest.raises(ModelFileError, match="must be a mapping"):
        load_point_set_file(path)


def test_a_missing_file_is_refused(tmp_path) -> None:
    with pytest.raises(ModelFileError, match="cannot read model file"):
        load_point_set_file(tmp_path / "absent.yaml")
