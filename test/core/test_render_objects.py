"""The 3-D objects of Forsyth et al. Tables VI-IX, transparent cards, and the objects' views."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from invariant_recognition.conic import Ellipse
from invariant_recognition.objects.geometry import face_pair_invariants
from invariant_recognition.render import (
    CIRCLES_EQ_NAMES,
    GLASS_NAMES,
    OBJECT_NAMES,
    SCENE_INTRINSICS,
    WEDGE_NAMES,
    Card,
    Placement,
    Pose,
    RenderSettings,
    catalogue_item,
    model_specs,
    object_spec,
    render_frame,
)
from invariant_recognition.render.background import UniformBackground
from invariant_recognition.render.object_views import (
    FACE_SLANT_MAX_DEG,
    face_views,
    object_centre_m,
    random_object_view,
    table_views,
)
from invariant_recognition.render.shapes import FilledEllipse

# The paper's "actual" rows.  Table VI: the angles of objects a-g, degrees.
TABLE_VI_ACTUAL_DEG = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0)
# Table VIII: objects 3, 2, 1 (0, 45, 90 degrees): angle, distance (mm), theta_n1, theta_n2, theta_u (degrees).
TABLE_VIII_ACTUAL = {
    "circles_eq_00": (0.0, 70.0, 90.0, 90.0, None),
    "circles_eq_45": (45.0, 64.7, 67.5, 67.5, 90.0),
    "circles_eq_90": (90.0, 49.5, 45.0, 45.0, 90.0),
}
# Table IX: rim radius 32 mm, inner glass 30 mm; actual separations 38 and 84 mm.
TABLE_IX_ACTUAL_MM = {"glass_upper": 38.0, "glass_lower": 84.0}


def test_the_catalogue_has_the_objects_of_tables_vi_to_ix() -> None:
    assert WEDGE_NAMES == ("wedge_00", "wedge_15", "wedge_30", "wedge_45", "wedge_60", "wedge_75", "wedge_90")
    assert CIRCLES_EQ_NAMES == ("circles_eq_00", "circles_eq_45", "circles_eq_90")
    assert GLASS_NAMES == ("glass_upper", "glass_lower")
    assert set(WEDGE_NAMES + CIRCLES_EQ_NAMES + GLASS_NAMES + ("circles_90",)) == set(OBJECT_NAMES)


@pytest.mark.parametrize(("name", "actual"), zip(WEDGE_NAMES, TABLE_VI_ACTUAL_DEG))
def test_wedges_have_the_angles_of_table_vi_and_share_the_two_labels(name: str, actual: float) -> None:
    obj = catalogue_item(name)
    assert obj.face_pair_invariants().values["angle_deg"] == pytest.approx(actual, abs=1e-9)
    assert [face.card.name for face in obj.faces] == ["wedge_60_left", "wedge_60_right"]
    assert all(face.circle_radius_mm is None for face in obj.faces)
    # The same two label models as wedge_60's, conic for conic.
    for spec, ref in zip(model_specs(name), model_specs("wedge_60")):
        assert spec.label == ref.label
        for a, b in zip(spec.conics, ref.conics):
            np.testing.assert_array_equal(a, b)
    left, right = obj.faces
    w, h = left.card.width_mm / 2e3, left.card.height_mm / 2e3
    for y in (-h, h):  # the hinge: the left card's right edge is the right card's left edge
        np.testing.assert_allclose(left.pose.apply(np.array([[w, y, 0.0]])), right.pose.apply(np.array([[-w, y, 0.0]])),
                                   atol=1e-15)


@pytest.mark.parametrize("name", CIRCLES_EQ_NAMES)
def test_equal_circle_objects_match_the_actual_rows_of_table_viii(name: str) -> None:
    angle, distance, theta_n1, theta_n2, theta_u = TABLE_VIII_ACTUAL[name]
    obj = catalogue_item(name)
    inv = obj.face_pair_invariants()
    assert inv.values["angle_deg"] == pytest.approx(angle, abs=1e-9)
    assert inv.values["d_c"] == pytest.approx(distance, abs=0.05)  # the paper gives 0.1 mm
    assert inv.values["theta_n1_deg"] == pytest.approx(theta_n1, abs=1e-9)
    assert inv.values["theta_n2_deg"] == pytest.approx(theta_n2, abs=1e-9)
    if theta_u is None:
        assert "theta_u_deg" not in inv.values and "parallel" in inv.degenerate["theta_u_deg"]
    else:
        assert inv.values["theta_u_deg"] == pytest.approx(theta_u, abs=1e-9)
    assert inv.values["radius_ratio"] == pytest.approx(20.0 / inv.values["d_c"], rel=1e-12)
    assert model_specs(name) == []  # circle faces are no plane labels
    for face in obj.faces:  # one 20 mm disc centred on each 70 mm face
        assert face.circle_radius_mm == 20.0
        (conic,) = face.card.model_conics()
        np.testing.assert_allclose(conic / conic[2, 2], np.diag([1.0, 1.0, -400.0]) / -400.0, atol=1e-12)
        assert (face.card.width_mm, face.card.height_mm) == (70.0, 70.0)


@pytest.mark.parametrize("name", GLASS_NAMES)
def test_glasses_match_table_ix(name: str) -> None:
    obj = catalogue_item(name)
    rim, liquid = obj.faces
    assert (rim.circle_radius_mm, liquid.circle_radius_mm) == (32.0, 30.0)
    assert rim.card.transparent and liquid.card.transparent
    # The rim circle is the band's inner edge; the liquid is one disc.
    radii = [math.sqrt(-c[2, 2] / c[0, 0]) for c in rim.card.model_conics()]
    assert min(radii) == pytest.approx(32.0, abs=1e-9)
    assert [math.sqrt(-c[2, 2] / c[0, 0]) for c in liquid.card.model_conics()] == pytest.approx([30.0], abs=1e-9)
    inv = obj.face_pair_invariants()
    assert inv.parallel and inv.values["angle_deg"] == 0.0
    assert inv.values["separation"] == pytest.approx(TABLE_IX_ACTUAL_MM[name], abs=1e-9)
    assert inv.values["separation_ratio"] == pytest.approx(TABLE_IX_ACTUAL_MM[name] / 32.0, rel=1e-12)
    assert model_specs(name) == []


@pytest.mark.parametrize("name", ["wedge_45", "circles_eq_90", "glass_lower"])
def test_the_rendered_faces_have_the_objects_invariants_in_the_camera_frame(name: str) -> None:
    obj = catalogue_item(name)
    view, _ = table_views(SCENE_INTRINSICS, obj)
    truth = render_frame(SCENE_INTRINSICS, [Placement(obj, view)], RenderSettings(supersampling=1)).truth
    first, second = truth.cards
    measured = face_pair_invariants(first.pose.R[:, 2], first.pose.t * 1e3, second.pose.R[:, 2], second.pose.t * 1e3,
                                    radius=obj.faces[0].circle_radius_mm)
    expected = obj.face_pair_invariants()
    assert set(measured.values) == set(expected.values)
    for key, value in expected.values.items():
        assert measured.values[key] == pytest.approx(value, abs=1e-6), key


def test_a_transparent_card_draws_only_its_shapes() -> None:
    disc = FilledEllipse(Ellipse(0, 0, 20, 20, 0), (40.0, 40.0, 40.0))
    background = UniformBackground((110.0, 110.0, 110.0))
    pose = Pose(np.eye(3), np.array([0.0, 0.0, 0.4]))  # 1 mm is 1.5 px at f = 600 px
    settings = RenderSettings(supersampling=2)
    for transparent, paper in ((True, 110), (False, 225)):
        card = Card("film", 80, 80, (disc,), transparent=transparent)
        frame = render_frame(SCENE_INTRINSICS, [Placement(card, pose)], settings, background)
        image = frame.image.astype(int)
        assert image[240, 320] == 40  # the disc's centre
        assert image[240, 320 + 45] == paper  # on the card, 30 mm from the centre: film or paper
        assert image[240, 320 + 75] == 110  # beside the card: the background
        assert frame.truth.cards[0].conics[0].visible_fraction == 1.0


def test_the_liquid_shows_through_the_rim_and_is_hidden_only_under_its_band() -> None:
    obj = catalogue_item("glass_upper")
    view, _ = table_views(SCENE_INTRINSICS, obj)
    frame = render_frame(SCENE_INTRINSICS, [Placement(obj, view)], RenderSettings(supersampling=2),
                         UniformBackground((200.0, 200.0, 200.0)))
    rim, liquid = frame.truth.cards
    assert [c.visible_fraction for c in rim.conics] == [1.0, 1.0]
    # The liquid's edge is hidden where the rim's band lies over it, and only there.
    edge = liquid.conics[0]
    inner, outer = rim.conics[1].image_conic, rim.conics[0].image_conic
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    e = edge.ellipse
    pts = np.column_stack([e.cx + e.a * np.cos(t) * np.cos(e.theta) - e.b * np.sin(t) * np.sin(e.theta),
                           e.cy + e.a * np.cos(t) * np.sin(e.theta) + e.b * np.sin(t) * np.cos(e.theta), np.ones_like(t)])
    in_band = (np.einsum("ij,jk,ik->i", pts, outer, pts) < 0) & (np.einsum("ij,jk,ik->i", pts, inner, pts) > 0)
    assert 0.0 < in_band.mean() < 0.3
    assert edge.visible_fraction == pytest.approx(1.0 - in_band.mean(), abs=0.02)
    # Inside the rim, off the liquid: the background shows; on the liquid: the liquid's grey.
    image = frame.image.astype(int)
    cx, cy = np.rint([e.cx, e.cy]).astype(int)
    assert image[cy, cx] == 170  # the liquid's grey
    ys, xs = np.mgrid[0:480, 0:640]
    grid = np.column_stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    level = {name: np.einsum("ij,jk,ik->i", grid, c / np.linalg.norm(c), grid).reshape(480, 640)
             for name, c in (("inner", inner), ("liquid", edge.image_conic))}
    # Inside the rim's opening and outside the liquid, 3 px clear of both edges.
    clear = cv2.erode(((level["inner"] < 0) & (level["liquid"] > 0)).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    assert clear.sum() > 100
    assert np.all(image[clear] == 200)


@pytest.mark.parametrize("name", WEDGE_NAMES + CIRCLES_EQ_NAMES + GLASS_NAMES)
def test_table_views_show_every_face_from_the_front_inside_the_image(name: str) -> None:
    obj = catalogue_item(name)
    views = table_views(SCENE_INTRINSICS, obj)
    assert not np.allclose(views[0].R, views[1].R)
    for pose in views:
        assert all(v.front and v.slant_deg <= 60.0 for v in face_views(obj, pose))
        truth = render_frame(SCENE_INTRINSICS, [Placement(obj, pose)], RenderSettings(supersampling=1)).truth
        for card in truth.cards:
            corners = card.corners_px
            assert corners.min() >= 8.0 and corners[:, 0].max() <= 631.0 and corners[:, 1].max() <= 471.0
        # The camera looks at the object's centre.
        centre = pose.apply(object_centre_m(obj)[None])[0]
        assert np.linalg.norm(centre[:2]) / centre[2] < 1e-9


def test_random_object_views_keep_every_face_in_front_and_within_the_slant_limit() -> None:
    obj = catalogue_item("wedge_90")
    rng = np.random.default_rng(5)
    slants = []
    for _ in range(20):
        pose = random_object_view(rng, SCENE_INTRINSICS, obj)
        views = face_views(obj, pose)
        assert all(v.front for v in views)
        slants += [v.slant_deg for v in views]
    assert max(slants) <= FACE_SLANT_MAX_DEG
    assert max(slants) > 50.0  # the limit is reached, not avoided


def test_face_views_see_a_face_from_behind() -> None:
    obj = catalogue_item("wedge_00")
    flipped = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.5]))  # the camera on the faces' +Z side
    views = face_views(obj, flipped)
    assert [v.front for v in views] == [False, False]
    assert [v.slant_deg for v in views] == pytest.approx([0.0, 0.0], abs=1e-9)


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_object_spec_has_the_objects_face_pair_invariants(name: str) -> None:
    obj = catalogue_item(name)
    spec = object_spec(name)
    assert spec.label == name and spec.units == "mm" and len(spec.faces) == len(obj.faces)
    for face, face_spec in zip(obj.faces, spec.faces):
        assert face_spec.name == face.card.name
        if face.circle_radius_mm is None:
            assert face_spec.label == face.card.name and face_spec.circle_radius is None
        else:
            assert face_spec.label is None and face_spec.circle_radius == face.circle_radius_mm
        np.testing.assert_allclose(spec.face_pose_m(obj.faces.index(face)).t, face.pose.t, atol=1e-15)
    expected = obj.face_pair_invariants()
    got = spec.pair_invariants()[(0, 1)]
    assert set(got.values) == set(expected.values) and dict(got.degenerate) == dict(expected.degenerate)
    for key, value in expected.values.items():
        assert got.values[key] == pytest.approx(value, abs=1e-9), key
    # The labels an object's faces carry are the catalogue's plane models.
    assert set(spec.face_labels) == {m.label for m in model_specs(name)}
