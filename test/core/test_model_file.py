"""Model files: parsing, round trips, unit conversion, one test per rejection."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from invariant_recognition.conic import Ellipse, algebraic_residuals, ellipse_to_matrix, sample_ellipse
from invariant_recognition.errors import ModelFileError
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.model_file import (
    MAX_CONICS,
    MODEL_FILE_VERSION,
    ModelSpec,
    conics_in_metres,
    dump_model_file,
    load_model_file,
    make_spec,
    model_to_mapping,
    parse_model,
)

ELLIPSE = {"cx": 5.0, "cy": -3.0, "a": 40.0, "b": 25.0, "theta_deg": 10.0}
CIRCLE_MATRIX = [[1.0, 0.0, -12.0], [0.0, 1.0, 0.0], [-12.0, 0.0, 144.0 - 100.0]]  # centre (12, 0), r = 10


def _model(**changes):
    mapping = {"version": 1, "label": "tape_label", "units": "mm",
               "conics": [{"ellipse": dict(ELLIPSE)}, {"matrix": [list(r) for r in CIRCLE_MATRIX]}]}
    mapping.update(changes)
    return mapping


def _write(tmp_path, text: str, name: str = "m.yaml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_design_example_parses_to_ellipse_matrices(tmp_path):
    path = _write(tmp_path, yaml.safe_dump(_model()))
    spec = load_model_file(path)
    assert spec.label == "tape_label" and spec.units == "mm" and spec.source == str(path)
    assert spec.frame == "plane" and spec.is_metric
    # Points of the stated ellipse and circle lie on the parsed conics.
    pts = sample_ellipse(Ellipse(5.0, -3.0, 40.0, 25.0, math.radians(10.0)), 36)
    assert np.abs(algebraic_residuals(spec.conics[0], pts)).max() < 1e-14
    circle = sample_ellipse(Ellipse(12.0, 0.0, 10.0, 10.0, 0.0), 36)
    scale = np.abs(algebraic_residuals(spec.conics[1], np.zeros((1, 2))))[0]
    assert np.abs(algebraic_residuals(spec.conics[1], circle)).max() < 1e-12 * scale
    for conic in spec.conics:
        assert np.linalg.norm(conic) == pytest.approx(1.0, abs=1e-12)
        assert np.allclose(conic, conic.T)


def test_matrix_sign_is_normalised_negative_inside():
    flipped = [[-v for v in row] for row in CIRCLE_MATRIX]
    a = parse_model(_model(), "a").conics[1]
    b = parse_model(_model(conics=[{"ellipse": ELLIPSE}, {"matrix": flipped}]), "b").conics[1]
    assert np.allclose(a, b, atol=1e-15)
    centre = np.array([12.0, 0.0, 1.0])
    assert centre @ a @ centre < 0


def test_version_may_be_omitted():
    mapping = _model()
    del mapping["version"]
    assert parse_model(mapping, "x").label == "tape_label"


@pytest.mark.parametrize("form", ["ellipse", "matrix"])
def test_dump_then_load_round_trips(tmp_path, form):
    spec = parse_model(_model(), "in")
    path = tmp_path / "out.yaml"
    dump_model_file(spec, path, form=form)
    back = load_model_file(path)
    assert back.label == spec.label and back.units == spec.units and back.frame == spec.frame
    assert len(back.conics) == 2
    for a, b in zip(spec.conics, back.conics):
        assert np.abs(a - b).max() < 1e-14
    assert yaml.safe_load(path.read_text())["version"] == MODEL_FILE_VERSION
    assert not list(tmp_path.glob("*.tmp*"))


def test_image_frame_model_round_trips_and_has_no_metric_scale(tmp_path):
    spec = parse_model(_model(units="px", frame="image"), "img")
    assert not spec.is_metric
    dump_model_file(spec, tmp_path / "img.yaml")
    assert load_model_file(tmp_path / "img.yaml").frame == "image"
    with pytest.raises(ModelFileError, match="frame: model is in image pixels"):
        conics_in_metres(spec)


@pytest.mark.parametrize("units, metres", [("mm", 1e-3), ("cm", 1e-2), ("m", 1.0), ("in", 0.0254)])
def test_conics_in_metres_scales_points_and_keeps_invariants(units, metres):
    spec = parse_model(_model(units=units), "u")
    in_m = conics_in_metres(spec)
    pts = sample_ellipse(Ellipse(5.0, -3.0, 40.0, 25.0, math.radians(10.0)), 24) * metres
    assert np.abs(algebraic_residuals(in_m[0], pts)).max() < 1e-9 * np.abs(in_m[0]).max()
    # A similarity does not change projective invariants.
    assert np.allclose(conic_pair_invariants(*in_m), conic_pair_invariants(*spec.conics), rtol=1e-9)


# --- one test per rejection path -------------------------------------------------


def test_rejects_malformed_yaml(tmp_path):
    path = _write(tmp_path, "label: [unclosed\nunits: mm\n")
    with pytest.raises(ModelFileError, match=r"m\.yaml: malformed YAML at line \d+"):
        load_model_file(path)


def test_rejects_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match=r"nothere\.yaml: cannot read model file"):
        load_model_file(tmp_path / "nothere.yaml")


def test_rejects_binary_file(tmp_path):
    path = tmp_path / "bin.yaml"
    path.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(ModelFileError, match=r"bin\.yaml: not a text file"):
        load_model_file(path)


def test_rejects_non_mapping_document(tmp_path):
    path = _write(tmp_path, "- just\n- a list\n")
    with pytest.raises(ModelFileError, match=r"m\.yaml: a model file must be a mapping, got list"):
        load_model_file(path)


def test_rejects_unknown_top_level_field():
    with pytest.raises(ModelFileError, match=r"f\.yaml: unknown field\(s\) colour"):
        parse_model(_model(colour="red"), "f.yaml")


@pytest.mark.parametrize("version", [2, 0, "1", True])
def test_rejects_unknown_version(version):
    with pytest.raises(ModelFileError, match=r"f\.yaml: version: unsupported model file version"):
        parse_model(_model(version=version), "f.yaml")


@pytest.mark.parametrize("key", ["label", "units", "conics"])
def test_rejects_missing_field(key):
    mapping = _model()
    del mapping[key]
    with pytest.raises(ModelFileError, match=rf"f\.yaml: {key}: missing required field"):
        parse_model(mapping, "f.yaml")


@pytest.mark.parametrize("label", [3, "", "   ", None])
def test_rejects_bad_label(label):
    with pytest.raises(ModelFileError, match=r"f\.yaml: label: must be a non-empty string"):
        parse_model(_model(label=label), "f.yaml")


def test_rejects_unknown_frame():
    with pytest.raises(ModelFileError, match=r"f\.yaml: frame: must be one of plane, image, got 'world'"):
        parse_model(_model(frame="world"), "f.yaml")


@pytest.mark.parametrize("units", ["furlong", "px", 1, "MM"])
def test_rejects_unknown_units(units):
    with pytest.raises(ModelFileError, match=r"f\.yaml: units: must be one of mm, cm, m, in"):
        parse_model(_model(units=units), "f.yaml")


def test_rejects_metric_units_for_image_frame():
    with pytest.raises(ModelFileError, match=r"f\.yaml: units: must be one of px for frame image, got 'mm'"):
        parse_model(_model(frame="image"), "f.yaml")


def test_rejects_conics_not_a_list():
    with pytest.raises(ModelFileError, match=r"f\.yaml: conics: must be a list, got dict"):
        parse_model(_model(conics={"ellipse": ELLIPSE}), "f.yaml")


@pytest.mark.parametrize("count", [0, 1])
def test_rejects_fewer_than_two_conics(count):
    with pytest.raises(ModelFileError, match=rf"f\.yaml: conics: need at least two conics to index a pair, got {count}"):
        parse_model(_model(conics=[{"ellipse": ELLIPSE}][:count]), "f.yaml")


def test_rejects_more_conics_than_the_limit():
    many = [{"ellipse": dict(ELLIPSE, cx=100.0 * k)} for k in range(MAX_CONICS + 1)]
    with pytest.raises(ModelFileError, match=rf"f\.yaml: conics: {MAX_CONICS + 1} conics, more than the limit of {MAX_CONICS}"):
        parse_model(_model(conics=many), "f.yaml")


@pytest.mark.parametrize("entry", [{"circle": {"r": 1}}, {"ellipse": ELLIPSE, "matrix": CIRCLE_MATRIX}, [1, 2]])
def test_rejects_conic_entry_of_wrong_shape(entry):
    with pytest.raises(ModelFileError, match=r"f\.yaml: conics\[1\]: must be a mapping with exactly one key"):
        parse_model(_model(conics=[{"ellipse": ELLIPSE}, entry]), "f.yaml")


def test_rejects_ellipse_not_a_mapping():
    with pytest.raises(ModelFileError, match=r"f\.yaml: conics\[0\]\.ellipse: must be a mapping of cx, cy"):
        parse_model(_model(conics=[{"ellipse": [0, 0, 1, 1, 0]}, {"matrix": CIRCLE_MATRIX}]), "f.yaml")


def test_rejects_unknown_ellipse_field():
    bad = dict(ELLIPSE, r=3.0)
    with pytest.raises(ModelFileError, match=r"conics\[0\]\.ellipse: unknown field\(s\) r"):
        parse_model(_model(conics=[{"ellipse": bad}, {"matrix": CIRCLE_MATRIX}]), "f.yaml")


def test_rejects_missing_ellipse_field():
    bad = {k: v for k, v in ELLIPSE.items() if k != "theta_deg"}
    with pytest.raises(ModelFileError, match=r"f\.yaml: conics\[0\]\.ellipse\.theta_deg: missing required field"):
        parse_model(_model(conics=[{"ellipse": bad}, {"matrix": CIRCLE_MATRIX}]), "f.yaml")


@pytest.mark.parametrize("value", ["40", True, None, [1.0]])
def test_rejects_wrong_typed_ellipse_value(value):
    bad = dict(ELLIPSE, a=value)
    with pytest.raises(ModelFileError, match=r"conics\[0\]\.ellipse\.a: must be a number"):
        parse_model(_model(conics=[{"ellipse": bad}, {"matrix": CIRCLE_MATRIX}]), "f.yaml")


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_rejects_nan_in_ellipse(value):
    bad = dict(ELLIPSE, cx=value)
    with pytest.raises(ModelFileError, match=r"conics\[0\]\.ellipse\.cx: must be finite"):
        parse_model(_model(conics=[{"ellipse": bad}, {"matrix": CIRCLE_MATRIX}]), "f.yaml")


def test_rejects_nan_in_matrix_read_from_yaml(tmp_path):
    text = yaml.safe_dump(_model()).replace("-12.0", ".nan", 1)
    with pytest.raises(ModelFileError, match=r"m\.yaml: conics\[1\]\.matrix\[0\]\[2\]: must be finite, got nan"):
        load_model_file(_write(tmp_path, text))


@pytest.mark.parametrize("key, value", [("a", 0.0), ("b", -2.0)])
def test_rejects_non_positive_radius(key, value):
    bad = dict(ELLIPSE, **{key: value})
    with pytest.raises(ModelFileError, match=rf"conics\[0\]\.ellipse\.{key}: semi-axis must be positive"):
        parse_model(_model(conics=[{"ellipse": bad}, {"matrix": CIRCLE_MATRIX}]), "f.yaml")


@pytest.mark.parametrize("key, value, reason", [
    ("a", 1e308, "1e\\+308 is beyond the largest length of 1e\\+06 units"),
    ("cx", -2e6, "-2000000.0 is beyond the largest length"),
    ("b", 5e-324, "semi-axis must be at least 1e-09 units, got 5e-324"),
    ("a", 10**5000, "must be finite, got an integer of about 5000 digits"),
], ids=["semi_axis_1e308", "centre_beyond", "semi_axis_5e-324", "5000_digits"])
def test_rejects_lengths_the_model_base_cannot_compute_with(key, value, reason):
    bad = dict(ELLIPSE, **{key: value})
    with pytest.raises(ModelFileError, match=rf"conics\[0\]\.ellipse\.{key}: {reason}"):
        parse_model(_model(conics=[{"ellipse": bad}, {"matrix": CIRCLE_MATRIX}]), "f.yaml")


def test_rejects_a_matrix_whose_ellipse_is_beyond_the_largest_length():
    huge = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1e14]]  # a circle of radius 1e7
    with pytest.raises(ModelFileError, match=r"conics\[1\]\.matrix: semi-major axis: 10000000.0 is beyond"):
        parse_model(_model(conics=[{"ellipse": ELLIPSE}, {"matrix": huge}]), "f.yaml")


def test_rejects_a_5000_digit_integer_read_from_yaml(tmp_path):
    text = yaml.safe_dump(_model()).replace("40.0", "4" * 5000, 1)
    with pytest.raises(ModelFileError, match=r"m\.yaml: a YAML value cannot be read: Exceeds the limit"):
        load_model_file(_write(tmp_path, text))


@pytest.mark.slow
def test_rejects_deeply_nested_yaml(tmp_path):
    with pytest.raises(ModelFileError, match=r"m\.yaml: YAML nested too deeply to read"):
        load_model_file(_write(tmp_path, "label: " + "[" * 100_000 + "]" * 100_000))


@pytest.mark.parametrize("matrix", [[[1, 0, 0], [0, 1, 0]], [[1, 0], [0, 1], [0, 0]], "eye"])
def test_rejects_matrix_of_wrong_shape(matrix):
    with pytest.raises(ModelFileError, match=r"conics\[1\]\.matrix: must be a 3x3 list of lists"):
        parse_model(_model(conics=[{"ellipse": ELLIPSE}, {"matrix": matrix}]), "f.yaml")


@pytest.mark.parametrize("matrix", [[[1, 0.5, 0], [0, 1, 0], [0, 0, -1]], [[0, 0, 0]] * 3])
def test_rejects_asymmetric_or_zero_matrix(matrix):
    with pytest.raises(ModelFileError, match=r"conics\[1\]\.matrix: must be a non-zero symmetric matrix"):
        parse_model(_model(conics=[{"ellipse": ELLIPSE}, {"matrix": matrix}]), "f.yaml")


@pytest.mark.parametrize(
    "matrix",
    [
        [[1, 0, 0], [0, -1, 0], [0, 0, -1]],  # hyperbola
        [[1, 0, 0], [0, 1, 0], [0, 0, 1]],  # imaginary ellipse
        [[1, 0, 0], [0, 0, 0], [0, 0, -1]],  # pair of parallel lines
    ],
)
def test_rejects_matrix_that_is_not_a_real_ellipse(matrix):
    with pytest.raises(ModelFileError, match=r"conics\[1\]\.matrix: not a real ellipse"):
        parse_model(_model(conics=[{"ellipse": ELLIPSE}, {"matrix": matrix}]), "f.yaml")


def test_rejects_coincident_conics_given_in_different_forms():
    # The circle of CIRCLE_MATRIX written as an ellipse, then as a scaled, negated matrix.
    as_ellipse = {"cx": 12.0, "cy": 0.0, "a": 10.0, "b": 10.0, "theta_deg": 33.0}
    scaled = [[-7.0 * v for v in row] for row in CIRCLE_MATRIX]
    with pytest.raises(ModelFileError, match=r"f\.yaml: conics\[2\]: coincides with conics\[1\]"):
        parse_model(_model(conics=[{"ellipse": ELLIPSE}, {"ellipse": as_ellipse}, {"matrix": scaled}]), "f.yaml")


def test_distinct_small_conics_are_not_called_coincident():
    # Two 1 mm circles 0.01 mm apart are distinct (unit-free comparison).
    a = {"cx": 0.0, "cy": 0.0, "a": 1.0, "b": 1.0, "theta_deg": 0.0}
    b = dict(a, cx=0.01)
    assert len(parse_model(_model(conics=[{"ellipse": a}, {"ellipse": b}]), "f").conics) == 2


def test_rejects_unknown_dump_form():
    spec = parse_model(_model(), "f.yaml")
    with pytest.raises(ModelFileError, match=r"f\.yaml: unknown conic form 'coefficients'"):
        model_to_mapping(spec, form="coefficients")


def test_rejects_dump_into_missing_directory(tmp_path):
    spec = ModelSpec("x", "mm", [ellipse_to_matrix(Ellipse(0, 0, 2, 1, 0)), ellipse_to_matrix(Ellipse(3, 0, 1, 1, 0))])
    with pytest.raises(ModelFileError, match=r"no/such/dir/x\.yaml: cannot write model file"):
        dump_model_file(spec, tmp_path / "no" / "such" / "dir" / "x.yaml")


# --- make_spec: conics from anywhere -------------------------------------------------


def test_make_spec_normalises_arrays_like_a_file():
    flipped = -3.0 * np.array(CIRCLE_MATRIX)
    spec = make_spec("tape_label", "mm", [ellipse_to_matrix(Ellipse(5.0, -3.0, 40.0, 25.0, math.radians(10.0))), flipped])
    from_file = parse_model(_model(), "f.yaml")
    assert spec.source is None and spec.frame == "plane"
    assert all(np.abs(a - b).max() < 1e-15 for a, b in zip(spec.conics, from_file.conics))


def test_make_spec_rejects_array_of_wrong_shape():
    with pytest.raises(ModelFileError, match=r"model 'x': conics\[1\]\.matrix: must be a 3x3 matrix, got shape \(2, 2\)"):
        make_spec("x", "mm", [np.array(CIRCLE_MATRIX), np.eye(2)])


def test_make_spec_rejects_nan_array():
    bad = np.array(CIRCLE_MATRIX)
    bad[2, 2] = np.nan
    with pytest.raises(ModelFileError, match=r"cam\.png: conics\[0\]\.matrix: must be finite"):
        make_spec("x", "px", [bad, np.array(CIRCLE_MATRIX)], frame="image", source="cam.png")


@pytest.mark.parametrize(
    "label, units, conics, message",
    [
        ("", "mm", [np.array(CIRCLE_MATRIX)] * 2, r"label: must be a non-empty string"),
        ("x", "yd", [np.array(CIRCLE_MATRIX)] * 2, r"units: must be one of mm, cm, m, in"),
        ("x", "mm", [np.array(CIRCLE_MATRIX)], r"need at least two conics"),
        ("x", "mm", [np.array(CIRCLE_MATRIX)] * 2, r"conics\[1\]: coincides with conics\[0\]"),
        ("x", "mm", [np.array(CIRCLE_MATRIX), np.diag([1.0, -1.0, -1.0])], r"conics\[1\]\.matrix: not a real ellipse"),
    ],
)
def test_make_spec_applies_the_file_checks(label, units, conics, message):
    with pytest.raises(ModelFileError, match=message):
        make_spec(label, units, conics)
