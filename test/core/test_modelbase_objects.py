"""3-D objects in the model base: found by face label and by circle-pair invariants; the index follows writes."""

from __future__ import annotations

import math
import sqlite3

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse, ellipse_to_matrix
from invariant_recognition.errors import InputError, ModelFileError
from invariant_recognition.model_file import ModelSpec
from invariant_recognition.modelbase import ModelBase, ObjectIndex
from invariant_recognition.objects.geometry import face_pair_invariants
from invariant_recognition.objects.model_file import FaceSpec, ObjectSpec

ARM_MM = 35.0
RADIUS_MM = 20.0


def _rot_y(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _hinged(label: str, fold_deg: float, first: dict, second: dict) -> ObjectSpec:
    """Two faces hinged on the object's Y axis ``fold_deg`` apart, their origins ``ARM_MM`` from the hinge."""
    rot = _rot_y(fold_deg)
    return ObjectSpec(label, "mm", (FaceSpec("a", np.eye(3), np.array([ARM_MM, 0.0, 0.0]), **first),
                                    FaceSpec("b", rot, -ARM_MM * rot[:, 0], **second)))


def _discs(fold_deg: float) -> ObjectSpec:
    return _hinged(f"discs_{fold_deg:02.0f}", fold_deg, {"circle_radius": RADIUS_MM}, {"circle_radius": RADIUS_MM})


def _glass() -> ObjectSpec:
    """Liquid surface (radius 30 mm) 38 mm below the rim (radius 32 mm), both on the glass's axis."""
    return ObjectSpec("glass", "mm", (FaceSpec("liquid", np.eye(3), np.zeros(3), circle_radius=30.0),
                                      FaceSpec("rim", np.eye(3), np.array([0.0, 0.0, 38.0]), circle_radius=32.0)))


def _ratio(fold_deg: float) -> float:
    """radius / d_c of two discs ``ARM_MM`` either side of a hinge folded by ``fold_deg``: d_c = 2 arm cos(fold / 2)."""
    return RADIUS_MM / (2 * ARM_MM * math.cos(math.radians(fold_deg / 2)))


PLANES = {"left": [Ellipse(0, 0, 40, 25, 0.2), Ellipse(0, 0, 12, 12, 0)],
          "right": [Ellipse(0, 0, 30, 30, 0), Ellipse(45, 0, 10, 6, 0.5)],
          "lid": [Ellipse(-20, 0, 15, 10, 0), Ellipse(20, 0, 15, 10, 0)]}


@pytest.fixture
def base(tmp_path):
    with ModelBase.open(tmp_path / "models.sqlite", writable=True) as b:
        b.add_many([ModelSpec(name, "mm", [ellipse_to_matrix(e) for e in ellipses]) for name, ellipses in PLANES.items()])
        b.add_object(_hinged("wedge", 60.0, {"label": "left"}, {"label": "right"}))
        b.add_object(_hinged("box", 90.0, {"label": "right"}, {"label": "lid"}))
        for fold in (0.0, 45.0, 90.0):
            b.add_object(_discs(fold))
        b.add_object(_glass())
        yield b


def _labels(specs) -> list[str]:
    return [s.label for s in specs]


def test_objects_are_found_by_their_face_labels(base):
    assert _labels(base.objects_with_faces(["left"])) == ["wedge"]
    assert _labels(base.objects_with_faces(["right"])) == ["wedge", "box"]
    assert _labels(base.objects_with_faces(["lid", "left", "lid"])) == ["wedge", "box"]
    assert base.objects_with_faces(["nothing"]) == [] and base.objects_with_faces([]) == []


def test_a_view_of_two_discs_finds_its_object(base):
    # The invariants of the discs seen in a camera frame (any rigid motion) are the model's.
    rng = np.random.default_rng(4)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    t = np.array([0.02, -0.01, 0.6]) * 1e3
    for fold in (0.0, 45.0, 90.0):
        spec = _discs(fold)
        n = [rot @ f.normal for f in spec.faces]
        c = [rot @ f.position + t for f in spec.faces]
        seen = face_pair_invariants(n[0], c[0], n[1], c[1], radius=RADIUS_MM)
        row = [seen.values["angle_deg"], seen.values["radius_ratio"]]
        assert row == pytest.approx([fold, _ratio(fold)], abs=1e-9)
        found = base.circle_objects([row])
        assert _labels(found[0]) == [spec.label] + (["glass"] if fold == 0.0 else [])


def test_circle_matches_stop_at_the_tolerances(base):
    # discs_45: angle within 2.0 degrees, radius_ratio within 3 % of the model value (the defaults).
    ratio = _ratio(45.0)
    rows = [[46.9, ratio], [47.1, ratio], [45.0, ratio * 1.0299], [45.0, ratio * 1.0301], [43.1, ratio / 1.0299 * 1.0]]
    found = base.circle_objects(np.array(rows))
    assert [_labels(f) for f in found] == [["discs_45"], [], ["discs_45"], [], ["discs_45"]]


def test_circles_of_unequal_radii_match_on_the_angle_alone(base):
    # The glass's rim and liquid differ in radius: any ratio at an angle within 2 degrees of parallel.
    found = base.circle_objects([[1.9, 0.7], [1.9, 5.0], [2.1, 0.7]])
    assert [_labels(f) for f in found] == [["glass"], ["glass"], []]
    assert _labels(base.circle_objects([[0.5, _ratio(0.0)]])[0]) == ["discs_00", "glass"]


def test_the_index_follows_replace_and_remove(base):
    ratio = _ratio(90.0)
    assert _labels(base.circle_objects([[90.0, ratio]])[0]) == ["discs_90"]
    base.add(ModelSpec("discs_90", "mm", [ellipse_to_matrix(e) for e in PLANES["lid"]]), replace=True)
    assert base.circle_objects([[90.0, ratio]]) == [[]] and base.kind("discs_90") == "conics"
    base.add_object(_hinged("wedge", 30.0, {"label": "lid"}, {"label": "lid"}), replace=True)
    assert _labels(base.objects_with_faces(["left"])) == [] and _labels(base.objects_with_faces(["lid"])) == ["box", "wedge"]
    base.remove("box")
    assert _labels(base.objects_with_faces(["lid", "right"])) == ["wedge"]
    assert len(base) == 3 + 6 - 1  # three planes, six objects (one now a plane model), box gone


def test_objects_survive_a_restart(base):
    rows = [[fold, _ratio(fold)] for fold in (0.0, 45.0, 90.0)]
    expected = [_labels(f) for f in base.circle_objects(rows)]
    path = base.path
    base.close()
    with ModelBase.open(path) as again:
        assert len(again) == 9 and [_labels(f) for f in again.circle_objects(rows)] == expected
        assert _labels(again.objects_with_faces(["right"])) == ["wedge", "box"]
        (wedge_id, wedge) = again.get_object("wedge")
        assert wedge.pair_invariants()[(0, 1)].values["angle_deg"] == pytest.approx(60.0, abs=1e-9)
        assert [s.label for _, s in again.objects()] == ["wedge", "box", "discs_00", "discs_45", "discs_90", "glass"]


def test_refresh_sees_objects_another_connection_wrote(base):
    with ModelBase.open(base.path) as reader:
        base.add_object(_discs(30.0))
        assert reader.circle_objects([[30.0, _ratio(30.0)]]) == [[]]  # not yet
        assert reader.refresh() and _labels(reader.circle_objects([[30.0, _ratio(30.0)]])[0]) == ["discs_30"]
        conn = sqlite3.connect(base.path)
        conn.execute("DELETE FROM models WHERE label = 'wedge'")
        conn.commit()
        conn.close()
        assert reader.refresh() and _labels(reader.objects_with_faces(["left"])) == []


def test_add_object_refuses_what_is_not_a_valid_object(base):
    with pytest.raises(InputError, match="add_object takes an ObjectSpec, got ModelSpec"):
        base.add_object(ModelSpec("x", "mm", []))  # type: ignore[arg-type]
    bad = _hinged("bent", 10.0, {"label": "left"}, {"label": "right"})
    bent = ObjectSpec("bent", "mm", (bad.faces[0], FaceSpec("b", 2 * np.eye(3), np.zeros(3), label="right")))
    with pytest.raises(ModelFileError, match=r"object 'bent': faces\[1\]\.rotation\.matrix: not orthonormal"):
        base.add_object(bent)
    assert "bent" not in [s.label for s in base.summaries()]


@pytest.mark.parametrize(("labels", "match"), [
    ("left", "objects_with_faces takes a sequence of plane labels, got str"),
    (7, "objects_with_faces takes a sequence of plane labels, got int"),
    (["left", 3], r"objects_with_faces takes plane labels \(strings\)"),
])
def test_objects_with_faces_refuses_bad_labels(base, labels, match: str) -> None:
    with pytest.raises(InputError, match=match):
        base.objects_with_faces(labels)


@pytest.mark.parametrize(("rows", "match"), [
    ([[1.0, 2.0, 3.0]], r"shape \(n, 2\), got \(1, 3\)"),
    ([1.0, 2.0], r"shape \(n, 2\), got \(2,\)"),
    ([["a", 1.0]], r"rows of \[angle_deg, radius_ratio\] numbers"),
    ([[math.nan, 0.3]], "angle_deg must be finite, from 0 to 90 degrees"),
    ([[91.0, 0.3]], "angle_deg must be finite, from 0 to 90 degrees"),
    ([[-1.0, 0.3]], "angle_deg must be finite, from 0 to 90 degrees"),
    ([[10.0, 0.0]], "radius_ratio must be finite and positive"),
    ([[10.0, math.inf]], "radius_ratio must be finite and positive"),
])
def test_circle_objects_refuses_bad_rows(base, rows, match: str) -> None:
    with pytest.raises(InputError, match=match):
        base.circle_objects(rows)


def test_no_rows_give_no_answers(base):
    assert base.circle_objects(np.empty((0, 2))) == [] and base.circle_objects([]) == []


def test_an_index_entry_is_copied_only_into_the_cells_its_box_overlaps():
    index = ObjectIndex()
    index.insert(7, _discs(45.0))
    (pair,) = index.circle_pairs()
    assert (pair.model_id, pair.i, pair.j) == (7, 0, 1)
    assert pair.angle_deg == pytest.approx(45.0) and pair.ratio == pytest.approx(_ratio(45.0))
    assert pair.angle_tol == 2.0 and pair.ratio_tol == pytest.approx(0.03 * _ratio(45.0))
    cells = index._keys[7]
    assert 1 <= len(cells) <= 9
    index.discard(7)
    assert len(index) == 0 and index._cells == {} and index._keys == {} and index._levels == {}


def test_objects_of_different_tolerances_live_on_their_own_levels():
    index = ObjectIndex()
    tight = ObjectSpec("tight", "mm", _discs(45.0).faces, {"angle_deg": 0.1, "radius_ratio": 0.002})
    index.insert(1, _discs(45.0))
    index.insert(2, tight)
    assert len(index._levels) == 2
    ratio = _ratio(45.0)
    rows = [[45.05, ratio], [45.5, ratio], [45.0, ratio * 1.001], [45.0, ratio * 1.01]]
    assert [[i for i, _ in row] for row in index.circle_matches(rows)] == [[1, 2], [1], [1, 2], [1]]
    index.discard(1)
    assert list(index._levels) == [next(iter(index._levels))] and len(index._levels) == 1
    assert [[i for i, _ in row] for row in index.circle_matches(rows)] == [[2], [], [2], []]
