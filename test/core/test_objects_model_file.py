"""Object model files: round trip, the face-pair invariants of known hinged objects, one rejection per bad field."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from invariant_recognition.errors import ModelFileError
from invariant_recognition.model_file import load_any_model_file
from invariant_recognition.objects.model_file import (
    DEFAULT_TOLERANCES,
    FaceSpec,
    ObjectSpec,
    checked_object,
    dump_object_file,
    load_object_file,
    object_to_mapping,
    parse_object,
    rotation_from_axis_angle,
)


def _rot_y(deg: float) -> np.ndarray:
    """Rotation about +Y by ``deg`` degrees, written out (independent of the module's Rodrigues formula)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _hinged_circles(fold_deg: float, radius: float = 20.0, arm: float = 35.0) -> ObjectSpec:
    """Two faces hinged on the object's Y axis, ``fold_deg`` apart, a circle ``arm`` from the hinge on each."""
    second = _rot_y(fold_deg)
    faces = (FaceSpec("a", np.eye(3), np.array([arm, 0.0, 0.0]), circle_radius=radius),
             FaceSpec("b", second, -arm * second[:, 0], circle_radius=radius))
    return ObjectSpec(f"circles_{fold_deg:g}", "mm", faces)


def _mapping(**changes) -> dict:
    mapping = {
        "version": 1, "kind": "object", "label": "wedge_60", "units": "mm",
        "faces": [
            {"name": "left", "label": "wedge_60_left", "position": [-30.0, 0.0, 0.0],
             "rotation": {"axis": [0, 1, 0], "angle_deg": -30}},
            {"name": "right", "label": "wedge_60_right", "position": [30.0, 0.0, 0.0],
             "rotation": {"axis": [0, 1, 0], "angle_deg": 30}},
        ],
    }
    mapping.update(changes)
    return mapping


def _face(index: int = 0, **changes) -> dict:
    mapping = _mapping()
    face = dict(mapping["faces"][index])
    face.update(changes)
    for key, value in changes.items():
        if value is None:
            del face[key]
    mapping["faces"][index] = face
    return mapping


def test_axis_angle_rotation_is_the_written_out_rotation() -> None:
    for deg in (-30.0, 0.0, 45.0, 90.0, 170.0):
        np.testing.assert_allclose(rotation_from_axis_angle([0, 2, 0], deg), _rot_y(deg), atol=1e-15)
    spec = parse_object(_mapping())
    np.testing.assert_allclose(spec.faces[0].rotation, _rot_y(-30.0), atol=1e-15)
    np.testing.assert_allclose(spec.faces[1].normal, [0.5, 0.0, math.sqrt(3) / 2], atol=1e-15)


def test_wedge_pair_invariants_are_the_hinge_geometry() -> None:
    spec = parse_object(_mapping())
    pairs = spec.pair_invariants()
    assert list(pairs) == [(0, 1)]
    inv = pairs[(0, 1)]
    # Normals (-1/2, 0, sqrt3/2) and (1/2, 0, sqrt3/2): 60 degrees apart; centres 60 mm apart along X,
    # which makes 60 degrees with each normal and is perpendicular to n1 x n2 (along Y).
    expected = {"angle_deg": 60.0, "d_c": 60.0, "theta_n1_deg": 60.0, "theta_n2_deg": 60.0, "theta_u_deg": 90.0}
    assert set(inv.values) == set(expected) and not inv.degenerate and not inv.parallel
    for name, value in expected.items():
        assert inv.values[name] == pytest.approx(value, abs=1e-9), name
    assert spec.face_labels == ("wedge_60_left", "wedge_60_right") and spec.circle_faces == ()


@pytest.mark.parametrize(("fold", "paper_d_c"), [(0.0, 70.0), (45.0, 64.7), (90.0, 49.5)])
def test_hinged_circles_give_the_paper_centre_distances(fold: float, paper_d_c: float) -> None:
    # Table VIII's actual d_c (mm, one decimal) for 20 mm circles 35 mm either side of the hinge.
    inv = _hinged_circles(fold).pair_invariants()[(0, 1)]
    assert inv.values["d_c"] == pytest.approx(70.0 * math.cos(math.radians(fold / 2)), abs=1e-9)
    assert inv.values["d_c"] == pytest.approx(paper_d_c, abs=0.05)
    assert inv.values["angle_deg"] == pytest.approx(fold, abs=1e-9)
    assert inv.values["radius_ratio"] == pytest.approx(20.0 / inv.values["d_c"], rel=1e-12)


def test_parallel_circles_have_a_separation_and_no_theta_u() -> None:
    # A glass: rim (radius 32) 38 mm above the liquid surface (radius 30), both on the Z axis.
    faces = (FaceSpec("liquid", np.eye(3), np.zeros(3), circle_radius=30.0),
             FaceSpec("rim", np.eye(3), np.array([0.0, 0.0, 38.0]), circle_radius=32.0))
    inv = ObjectSpec("glass", "mm", faces).pair_invariants()[(0, 1)]
    assert inv.parallel and "theta_u_deg" in inv.degenerate and "theta_u_deg" not in inv.values
    assert inv.values["separation"] == pytest.approx(38.0, abs=1e-12)
    assert inv.values["separation_ratio"] == pytest.approx(38.0 / 30.0, rel=1e-12)


def test_face_pose_is_in_metres() -> None:
    spec = parse_object(_mapping(units="cm"))
    pose = spec.face_pose_m(1)
    np.testing.assert_allclose(pose.t, [0.30, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(pose.R, _rot_y(30.0), atol=1e-15)


def test_a_file_reads_back_exactly(tmp_path) -> None:
    spec = parse_object(_mapping(tolerances={"angle_deg": 1.5, "radius_ratio": 0.05}))
    path = tmp_path / "wedge.yaml"
    dump_object_file(spec, path)
    back = load_object_file(path)
    assert (back.label, back.units, back.source) == ("wedge_60", "mm", str(path))
    assert dict(back.tolerances) == {**DEFAULT_TOLERANCES, "angle_deg": 1.5, "radius_ratio": 0.05}
    for a, b in zip(spec.faces, back.faces):
        assert (a.name, a.label, a.circle_radius) == (b.name, b.label, b.circle_radius)
        np.testing.assert_allclose(b.rotation, a.rotation, atol=1e-15)
        np.testing.assert_array_equal(b.position, a.position)
    assert isinstance(load_any_model_file(path), ObjectSpec)
    written = yaml.safe_load(path.read_text())
    assert set(written["tolerances"]) == set(DEFAULT_TOLERANCES)


def test_a_circle_object_round_trips_and_defaults_apply() -> None:
    spec = _hinged_circles(45.0)
    assert dict(spec.tolerances) == dict(DEFAULT_TOLERANCES)
    assert DEFAULT_TOLERANCES["angle_deg"] == 2.0 and DEFAULT_TOLERANCES["radius_ratio"] == 0.03
    assert DEFAULT_TOLERANCES["d_c"] == 0.02
    back = parse_object(object_to_mapping(spec))
    assert [f.circle_radius for f in back.faces] == [20.0, 20.0] and back.circle_faces == (0, 1)
    assert back.pair_invariants()[(0, 1)].values["d_c"] == pytest.approx(70.0 * math.cos(math.radians(22.5)), rel=1e-12)
    assert spec.tolerance_for("angle_deg", 45.0) == 2.0
    assert spec.tolerance_for("radius_ratio", 0.5) == pytest.approx(0.015)


def test_a_matrix_rotation_is_made_exactly_orthonormal() -> None:
    near = _rot_y(20.0) + 1e-8
    spec = parse_object(_face(0, rotation={"matrix": near.tolist()}))
    rot = spec.faces[0].rotation
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(rot, _rot_y(20.0), atol=1e-7)


def test_checked_object_refuses_a_bad_spec_built_in_code() -> None:
    bad = ObjectSpec("x", "mm", (FaceSpec("a", np.eye(3), np.zeros(3), circle_radius=1.0),))
    with pytest.raises(ModelFileError, match=r"object 'x': faces: an object has 2 to 16 faces, got 1"):
        checked_object(bad)
    good = checked_object(_hinged_circles(30.0))
    assert good.source is None and len(good.faces) == 2
    with pytest.raises(ModelFileError, match="an object model is an ObjectSpec"):
        checked_object("wedge")  # type: ignore[arg-type]


@pytest.mark.parametrize(("mapping", "match"), [
    ([1, 2], "a model file must be a mapping, got list"),
    (_mapping(colour="red"), r"unknown field\(s\) colour"),
    (_mapping(version=2), "version: unsupported object model version 2"),
    (_mapping(version=True), "version: unsupported object model version True"),
    (_mapping(kind="conics"), "kind: must be 'object'"),
    ({k: v for k, v in _mapping().items() if k != "label"}, "label: missing required field"),
    (_mapping(label=" "), "label: must be a non-empty string"),
    (_mapping(units="px"), "units: must be one of mm, cm, m, in"),
    ({k: v for k, v in _mapping().items() if k != "faces"}, "faces: missing required field"),
    (_mapping(faces={"left": 1}), "faces: must be a list, got dict"),
    (_mapping(faces=[_mapping()["faces"][0]]), "faces: an object has 2 to 16 faces, got 1"),
    (_mapping(faces=[_mapping()["faces"][0]] * 17), "faces: an object has 2 to 16 faces, got 17"),
    (_mapping(faces=["left", "right"]), r"faces\[0\]: must be a mapping"),
    (_face(0, colour="red"), r"faces\[0\]: unknown field\(s\) colour"),
    (_face(1, name=None), r"faces\[1\]: name: missing required field"),
    (_face(1, name=""), r"faces\[1\]\.name: must be a non-empty string"),
    (_face(1, name="left"), r"faces\[1\]\.name: 'left' is also the name of faces\[0\]"),
    (_face(0, circle={"radius": 3.0}), r"faces\[0\]: a face carries exactly one of label or circle, got both"),
    (_face(0, label=None), r"faces\[0\]: a face carries exactly one of label or circle, got neither"),
    (_face(0, label=7), r"faces\[0\]\.label: must be a non-empty string, got 7"),
    (_face(0, label=None, circle=5.0), r"faces\[0\]\.circle: must be a mapping with one field, radius"),
    (_face(0, label=None, circle={"radius": "big"}), r"faces\[0\]\.circle\.radius: must be a number"),
    (_face(0, label=None, circle={"radius": math.inf}), r"faces\[0\]\.circle\.radius: must be finite"),
    (_face(0, label=None, circle={"radius": 0.0}), r"faces\[0\]\.circle\.radius: must be from 1e-09 to 1e\+06"),
    (_face(0, position=None), r"faces\[0\]: position: missing required field"),
    (_face(0, position=[1.0, 2.0]), r"faces\[0\]\.position: must be a list of three numbers"),
    (_face(0, position=[1.0, True, 0.0]), r"faces\[0\]\.position\[1\]: must be a number, got True"),
    (_face(0, position=[1.0, 0.0, math.nan]), r"faces\[0\]\.position\[2\]: must be finite"),
    (_face(0, position=[2e6, 0.0, 0.0]), r"faces\[0\]\.position: beyond the largest coordinate of 1e\+06"),
    (_face(0, rotation=None), r"faces\[0\]: rotation: missing required field"),
    (_face(0, rotation={"axis": [0, 1, 0]}), r"faces\[0\]\.rotation: must be \{axis, angle_deg\} or \{matrix\}"),
    (_face(0, rotation={"axis": [0, 0, 0], "angle_deg": 3}), r"faces\[0\]\.rotation\.axis: must be a non-zero vector"),
    (_face(0, rotation={"axis": [0, 1], "angle_deg": 3}), r"faces\[0\]\.rotation\.axis: must be a list of three"),
    (_face(0, rotation={"axis": [0, 1, 0], "angle_deg": "x"}), r"faces\[0\]\.rotation\.angle_deg: must be a number"),
    (_face(0, rotation={"matrix": [[1, 0], [0, 1]]}), r"faces\[0\]\.rotation\.matrix: must be a 3x3 list of lists"),
    (_face(0, rotation={"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, None]]}),
     r"faces\[0\]\.rotation\.matrix\[2\]\[2\]: must be a number"),
    (_face(0, rotation={"matrix": [[1, 0, 0], [0, 2, 0], [0, 0, 1]]}), r"faces\[0\]\.rotation\.matrix: not orthonormal"),
    (_face(0, rotation={"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}),
     r"faces\[0\]\.rotation\.matrix: a reflection \(determinant -1\)"),
    (_mapping(tolerances=[2.0]), "tolerances: must be a mapping of invariant name to tolerance"),
    (_mapping(tolerances={"area": 2.0}), r"tolerances: unknown invariant\(s\) area"),
    (_mapping(tolerances={"angle_deg": "2"}), r"tolerances\.angle_deg: must be a number"),
    (_mapping(tolerances={"angle_deg": 0.0}), r"tolerances\.angle_deg: must be above 0 and at most 45 \(degrees\)"),
    (_mapping(tolerances={"radius_ratio": 0.6}),
     r"tolerances\.radius_ratio: must be above 0 and at most 0\.5 \(of the model value\)"),
])
def test_every_bad_field_is_named(mapping, match: str) -> None:
    with pytest.raises(ModelFileError, match=match):
        parse_object(mapping, "obj.yaml")


def test_a_missing_file_is_named(tmp_path) -> None:
    with pytest.raises(ModelFileError, match=r"nothing\.yaml: cannot read model file"):
        load_object_file(tmp_path / "nothing.yaml")


def test_a_parsed_spec_cannot_be_changed_in_place() -> None:
    face = parse_object(_mapping()).faces[0]
    with pytest.raises(ValueError, match="read-only"):
        face.rotation[0, 0] = 2.0
    with pytest.raises(ValueError, match="read-only"):
        face.position[0] = 2.0
