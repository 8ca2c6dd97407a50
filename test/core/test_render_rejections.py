"""Every rejection path of the renderer: one test each, with the reason matched."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse
from invariant_recognition.errors import GeometryError, InputError
from invariant_recognition.render import (
    Card,
    FrameTruth,
    Placement,
    Pose,
    RenderSettings,
    RigidObject,
    catalogue_item,
    fly_by,
    look_at,
    make_background,
    orbit,
    plane_angles,
    pose_from_plane_angles,
    random_view,
    render_frame,
    still_scenes,
)
from invariant_recognition.render.catalogue import object_spec
from invariant_recognition.render.object_views import random_object_view, table_views
from invariant_recognition.render.cards import Face
from invariant_recognition.render.camera_pose import quaternion_to_rotation, rotation_about
from invariant_recognition.render.raster import finish_image
from invariant_recognition.render.shapes import Annulus, FilledEllipse, Gasket, RoundedPolygon, Superellipse, ring

K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
INTR = Intrinsics(640, 480, K)


def test_pose_rejects_a_non_rotation() -> None:
    with pytest.raises(InputError, match="not a rotation matrix"):
        Pose(np.diag([1.0, 1.0, -1.0]), np.zeros(3))


def test_pose_rejects_wrong_shapes() -> None:
    with pytest.raises(InputError, match="R 3x3 and t of 3 values"):
        Pose(np.eye(3), np.zeros(2))


def test_pose_rejects_nan() -> None:
    with pytest.raises(InputError, match="NaN"):
        Pose(np.eye(3), np.array([0.0, np.nan, 1.0]))


def test_rotation_axis_must_be_non_zero() -> None:
    with pytest.raises(InputError, match="axis must be non-zero"):
        rotation_about([0, 0, 0], 1.0)


def test_quaternion_must_be_four_non_zero_values() -> None:
    with pytest.raises(InputError, match="quaternion is 4 values"):
        quaternion_to_rotation(np.zeros(4))


def test_slant_tilt_undefined_for_a_plane_along_the_optical_axis() -> None:
    with pytest.raises(GeometryError, match="parallel to the optical axis"):
        plane_angles(Pose(rotation_about([0, 1, 0], math.pi / 2), np.array([0, 0, 1.0])))


def test_slant_must_be_below_90_degrees() -> None:
    with pytest.raises(InputError, match=r"slant must be in \[0, 90\)"):
        pose_from_plane_angles(90.0, 0.0, 0.0, [0, 0, 1])


def test_ellipse_shape_needs_positive_axes() -> None:
    with pytest.raises(InputError, match="positive axes"):
        FilledEllipse(Ellipse(0, 0, 0.0, 1.0, 0.0))


def test_annulus_inner_must_be_inside_outer() -> None:
    with pytest.raises(GeometryError, match="not inside outer"):
        Annulus(Ellipse(0, 0, 10, 10, 0), Ellipse(5, 0, 8, 8, 0))


def test_ring_stroke_must_fit_the_radius() -> None:
    with pytest.raises(InputError, match="stroke width"):
        ring(0, 0, 10.0, 25.0)


def test_superellipse_exponent_above_two() -> None:
    with pytest.raises(InputError, match="exponent n > 2"):
        Superellipse(0, 0, 10, 10, 2.0)


def test_rounded_polygon_corner_below_inradius() -> None:
    with pytest.raises(InputError, match="corner < inradius"):
        RoundedPolygon(0, 0, 6, 20.0, 30.0)


def test_gasket_holes_inside_the_outline() -> None:
    with pytest.raises(GeometryError, match="not inside its outline"):
        Gasket(Superellipse(0, 0, 20, 20, 4.0), (Ellipse(18, 0, 6, 6, 0),))


def test_card_size_must_be_positive() -> None:
    with pytest.raises(InputError, match="size must be positive"):
        Card("x", 0.0, 10.0, ())


def test_card_needs_a_name() -> None:
    with pytest.raises(InputError, match="non-empty name"):
        Card("", 10.0, 10.0, ())


def test_shapes_must_stay_on_the_card() -> None:
    with pytest.raises(InputError, match=r"leave the 20.0 x 20.0 mm card"):
        Card("x", 20.0, 20.0, (FilledEllipse(Ellipse(5, 0, 8, 4, 0)),))


def test_rigid_object_needs_two_faces() -> None:
    card = catalogue_item("ring_01")
    with pytest.raises(InputError, match="two or more faces"):
        RigidObject("solo", (Face(card, Pose.identity()),))


def test_unknown_catalogue_entry() -> None:
    with pytest.raises(InputError, match="unknown catalogue entry 'nope'"):
        catalogue_item("nope")


def test_unknown_background() -> None:
    with pytest.raises(InputError, match="unknown background 'plaid'"):
        make_background("plaid", 0)


def test_unknown_encoding() -> None:
    with pytest.raises(InputError, match="unknown encoding 'yuv422'"):
        RenderSettings(encoding="yuv422")


def test_supersampling_range() -> None:
    with pytest.raises(InputError, match="supersampling must be 1..8"):
        RenderSettings(supersampling=0)


def test_negative_noise_or_blur() -> None:
    with pytest.raises(InputError, match="sigmas must be >= 0"):
        RenderSettings(noise_sigma=-1.0)


def test_finish_image_rejects_unknown_encoding() -> None:
    with pytest.raises(InputError, match="unknown encoding 'mono16'"):
        finish_image(np.zeros((4, 4, 1), np.float32), 1, 0.0, 0.0, "mono16", np.random.default_rng(0))


def test_card_behind_the_camera() -> None:
    with pytest.raises(GeometryError, match="reaches behind the camera"):
        render_frame(INTR, [Placement(catalogue_item("ring_01"), Pose(np.eye(3), np.array([0, 0, 0.01])))])


def test_same_card_twice_in_a_frame() -> None:
    card = catalogue_item("ring_01")
    pose = Pose(np.eye(3), np.array([0, 0, 0.5]))
    with pytest.raises(InputError, match="each card may appear once per frame"):
        render_frame(INTR, [Placement(card, pose), Placement(card, pose)])


def test_random_view_that_cannot_fit() -> None:
    with pytest.raises(GeometryError, match="no view of 'pair_01' fits"):
        random_view(np.random.default_rng(0), INTR, catalogue_item("pair_01"), distance_m=(0.05, 0.06), tries=20)


def test_random_view_bad_distance_range() -> None:
    with pytest.raises(InputError, match="distance range"):
        random_view(np.random.default_rng(0), INTR, catalogue_item("pair_01"), distance_m=(0.5, 0.4))


def test_still_scenes_need_names() -> None:
    with pytest.raises(InputError, match="at least one catalogue name"):
        still_scenes([], INTR, 1, seed=0)


def test_still_scenes_per_frame_range() -> None:
    with pytest.raises(InputError, match="per_frame must be"):
        still_scenes(["ring_01"], INTR, 1, seed=0, per_frame=(3, 1))


def test_trajectory_needs_a_frame() -> None:
    with pytest.raises(InputError, match="at least one frame"):
        orbit(0)


def test_orbit_slant_range() -> None:
    with pytest.raises(InputError, match="orbit needs slant"):
        orbit(5, slant_deg=95.0)


def test_fly_by_depth_positive() -> None:
    with pytest.raises(InputError, match="depth must be positive"):
        fly_by(5, depth_m=0.0)


def test_look_at_itself() -> None:
    with pytest.raises(GeometryError, match="cannot look at itself"):
        look_at(np.zeros(3), np.zeros(3))


def test_look_at_along_the_down_hint() -> None:
    with pytest.raises(GeometryError, match="parallel to the down hint"):
        look_at(np.zeros(3), np.array([0.0, 1.0, 0.0]))


def test_ground_truth_of_another_version() -> None:
    with pytest.raises(InputError, match="ground truth version 99"):
        FrameTruth.from_dict({"version": 99})


def test_ground_truth_missing_keys() -> None:
    with pytest.raises(InputError, match="missing or mistypes"):
        FrameTruth.from_dict({"version": 1})


def test_card_lookup_in_a_frame() -> None:
    frame = render_frame(INTR, [Placement(catalogue_item("ring_01"), Pose(np.eye(3), np.array([0, 0, 0.5])))])
    with pytest.raises(InputError, match="no card 'pair_01' in frame 0"):
        frame.truth.card("pair_01")


def test_face_circle_radius_must_be_positive() -> None:
    with pytest.raises(InputError, match="circle radius must be positive"):
        Face(Card("c", 10, 10, ()), Pose.identity(), 0.0)


def test_face_pair_invariants_need_two_faces_of_the_object() -> None:
    with pytest.raises(InputError, match="are not two of its 2 faces"):
        catalogue_item("wedge_30").face_pair_invariants(0, 2)


def test_table_views_are_of_objects() -> None:
    with pytest.raises(InputError, match="table views are of 3-D objects"):
        table_views(INTR, catalogue_item("pair_01"))


def test_table_view_of_an_object_too_large_to_fit() -> None:
    tiny = Intrinsics(40, 30, np.array([[600.0, 0, 20], [0, 600.0, 15], [0, 0, 1]]))
    with pytest.raises(GeometryError, match="does not fit"):
        table_views(tiny, catalogue_item("wedge_90"))


def test_random_object_views_are_of_objects() -> None:
    with pytest.raises(InputError, match="object views are of 3-D objects"):
        random_object_view(np.random.default_rng(0), INTR, catalogue_item("pair_01"))


def test_random_object_view_slant_limit_range() -> None:
    with pytest.raises(InputError, match="face slant limit must be in"):
        random_object_view(np.random.default_rng(0), INTR, catalogue_item("wedge_90"), face_slant_max_deg=90.0)


def test_random_object_view_that_no_draw_satisfies() -> None:
    # The faces of a 90 degree wedge are 90 degrees apart: no view has both within 10 degrees of the axis.
    with pytest.raises(GeometryError, match="shows every face from the front"):
        random_object_view(np.random.default_rng(0), INTR, catalogue_item("wedge_90"), face_slant_max_deg=10.0, tries=5)


def test_object_spec_is_of_objects() -> None:
    with pytest.raises(InputError, match="is a card, not a 3-D object"):
        object_spec("pair_01")
