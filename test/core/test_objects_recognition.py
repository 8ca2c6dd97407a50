"""3-D objects recognised in rendered frames: label, pose and Euclidean invariants against the renderer's truth.

Frames are the paper's objects (wedges at 0-90 degrees, Table VI; equal circles at 0/45/90 degrees,
Tables VII-VIII; the glasses, Table IX) from the catalogue's two fixed viewpoints, 640x480, f = 800 px,
Gaussian blur 1 px and noise 2 grey levels, through the whole per-frame pipeline
(:func:`invariant_recognition.frame.process_frame`).  The model base holds the wedge's two face labels and
every catalogue object, so the seven wedges share their faces and only the angle tells them apart.

Tolerances: the angle between the planes within 1 degree of the truth (the issue's target median), centre
distances and separations within 1 %, the object rotation within 1 degree and its origin within 1 % of its
distance.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.errors import InputError
from invariant_recognition.frame import FrameParams, FrameResult, process_frame
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.objects.circle_objects import NEAR_EDGES_PX, ellipses_near
from invariant_recognition.objects.euclidean import Measured
from invariant_recognition.objects.recognition import (DISTANCE_NAMES, ObjectParams, confirmed_detections,
                                                       informative, recognize_objects, unit_circles,
                                                       within_tolerance)
from invariant_recognition.pose.circle import circle_poses
from invariant_recognition.pose.homography import PlanePose
from invariant_recognition.render.camera_pose import pose_from_plane_angles
from invariant_recognition.render.catalogue import (CIRCLES_EQ_NAMES, WEDGE_NAMES, catalogue_cards,
                                                    catalogue_item, model_specs, object_spec)
from invariant_recognition.render.ground_truth import FrameTruth
from invariant_recognition.render.object_views import table_views
from invariant_recognition.render.scene import Placement, RenderSettings, render_frame

INTRINSICS = Intrinsics(640, 480, np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]]))
SETTINGS = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
ANGLE_TOLERANCE_DEG = 1.0
LENGTH_TOLERANCE = 0.01
ROTATION_TOLERANCE_DEG = 1.0
POSITION_TOLERANCE = 0.01


def _view(name: str, view: int) -> tuple[np.ndarray, FrameTruth]:
    item = catalogue_item(name)
    frame = render_frame(INTRINSICS, [Placement(item, table_views(INTRINSICS, item)[view])], SETTINGS, seed=view)
    return frame.image, frame.truth


def _rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(a.T @ b) - 1.0) / 2.0))))


def _only_object(result: FrameResult, name: str):
    assert [o.label for o in result.objects] == [name]
    return result.objects[0]


@pytest.mark.parametrize("view", [0, 1])
@pytest.mark.parametrize("name", WEDGE_NAMES)
def test_a_wedge_is_recognised_by_the_angle_between_its_labels(object_models, name: str, view: int) -> None:
    image, truth = _view(name, view)
    result = process_frame(image, INTRINSICS, object_models)
    found = _only_object(result, name)
    true_object = truth.objects[0]
    # Built from the two plane detections, in the model's face order.
    labels = [result.detections[k].label for k in found.faces]
    assert sorted(labels) == ["wedge_60_left", "wedge_60_right"] and found.conics == ()
    spec = object_spec(name)
    assert [spec.faces[f].label for f in found.model_faces] == labels
    assert found.invariants["angle_deg"].value == pytest.approx(true_object.invariants["angle_deg"],
                                                                abs=ANGLE_TOLERANCE_DEG)
    # d_c joins the two label origins: the cards' centres.
    centres = [truth.card(label).pose.t for label in labels]
    true_d_c_mm = 1e3 * float(np.linalg.norm(centres[1] - centres[0]))
    assert found.invariants["d_c"].value == pytest.approx(true_d_c_mm, rel=LENGTH_TOLERANCE)
    np.testing.assert_allclose(found.face_centres, centres, atol=POSITION_TOLERANCE * float(np.linalg.norm(centres[0])))
    assert all(m.sigma > 0 and math.isfinite(m.sigma) for m in found.invariants.values())
    assert found.solutions == math.prod(1 + len(result.detections[k].pose_alternatives) for k in found.faces)
    assert found.pose is not None
    assert _rotation_deg(found.pose.R, true_object.pose.pose.R) <= ROTATION_TOLERANCE_DEG
    assert np.linalg.norm(found.pose.t - true_object.pose.t) <= POSITION_TOLERANCE * np.linalg.norm(true_object.pose.t)
    if name == "wedge_00":
        assert "theta_u_deg" not in found.invariants and "parallel" in found.degenerate["theta_u_deg"]
    else:
        assert found.degenerate == {}


@pytest.fixture(scope="module")
def ring_base(tmp_path_factory: pytest.TempPathFactory):
    path = Path(tmp_path_factory.mktemp("rings")) / "models.sqlite"
    with ModelBase.open(path, writable=True) as models:
        models.add_many(model_specs("circles_90"))
        models.add_object(object_spec("circles_90"))
        yield models


@pytest.mark.parametrize("view", [0, 1])
def test_ring_labels_on_two_planes_give_the_object_though_each_turns_freely(ring_base, view: int) -> None:
    # circles_90's faces carry rings: each face's recognised pose has an arbitrary turn about its normal, so
    # the object frame must come from the two normals and the centre vector (Table VIII object 1).
    image, truth = _view("circles_90", view)
    result = process_frame(image, INTRINSICS, ring_base)
    found = _only_object(result, "circles_90")
    assert sorted(result.detections[k].label for k in found.faces) == ["circles_90_a", "circles_90_b"]
    invariants = truth.objects[0].invariants
    assert found.invariants["angle_deg"].value == pytest.approx(invariants["angle_deg"], abs=ANGLE_TOLERANCE_DEG)
    assert found.invariants["d_c"].value == pytest.approx(invariants["d_c_mm"], rel=LENGTH_TOLERANCE)
    true_object = truth.objects[0].pose
    assert found.pose is not None
    assert _rotation_deg(found.pose.R, true_object.pose.R) <= ROTATION_TOLERANCE_DEG
    assert np.linalg.norm(found.pose.t - true_object.pose.t) <= POSITION_TOLERANCE * np.linalg.norm(true_object.pose.t)


def _lone_ring_face() -> np.ndarray:
    """circles_90's first face alone (a ring of two concentric circles: one invariant, their radius ratio)."""
    card = catalogue_cards("circles_90")[0]
    pose = pose_from_plane_angles(25.0, 30.0, 0.0, np.array([0.0, 0.0, 0.35]))
    return render_frame(INTRINSICS, [Placement(card, pose)], SETTINGS, seed=3).image


def test_a_ring_face_alone_is_not_reported_without_its_object(ring_base, tmp_path: Path) -> None:
    # Any ring with that radius ratio is the same shape to every invariant; only the object's other face
    # and the angle between them tell this one apart.
    image = _lone_ring_face()
    assert process_frame(image, INTRINSICS, ring_base).detections == ()
    assert process_frame(image, None, ring_base).detections == ()  # no calibration, no object to confirm it
    kept = process_frame(image, INTRINSICS, ring_base, FrameParams(objects=ObjectParams(lone_ratio_faces=True)))
    assert [d.label for d in kept.detections] == ["circles_90_a"]
    # Stored as a label that no object names, the same ring model is reported alone.
    with ModelBase.open(tmp_path / "labels.sqlite", writable=True) as labels_only:
        labels_only.add_many(model_specs("circles_90"))
        assert [d.label for d in process_frame(image, INTRINSICS, labels_only).detections] == ["circles_90_a"]


def test_dropping_a_lone_face_reindexes_the_objects_faces(ring_base) -> None:
    image, _ = _view("circles_90", 0)
    result = process_frame(image, INTRINSICS, ring_base)
    found = _only_object(result, "circles_90")
    spare = dataclasses.replace(result.detections[found.faces[0]])  # a second, unused ring detection
    shifted = dataclasses.replace(found, faces=tuple(k + 1 for k in found.faces))
    kept = confirmed_detections([spare, *result.detections], [shifted], ring_base)
    assert kept.detections == list(result.detections)
    assert kept.objects[0].faces == found.faces


def _face_frames(truth: FrameTruth, name: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each face's centre (metres) and normal in the camera frame, from the renderer's placement of the object."""
    pose = truth.objects[0].pose.pose
    return [(pose.R @ face.pose.t + pose.t, pose.R @ face.pose.R[:, 2]) for face in catalogue_item(name).faces]


def _check_circle_pose(found, truth: FrameTruth, name: str) -> None:
    """The object pose puts the model's circle faces where the renderer put them.

    Up to the object's own symmetry: two equal circles can be read either way round (which the
    invariants cannot tell), and a circle does not fix its face's turn in its own plane, so each model
    face, posed, must land on one of the true faces (centre within 1 % of the distance, normal within
    1 degree, either sign).
    """
    spec = object_spec(name)
    frames = _face_frames(truth, name)
    for f in range(len(spec.faces)):
        face = spec.face_pose_m(f)
        centre = found.pose.R @ face.t + found.pose.t
        normal = found.pose.R @ face.R[:, 2]
        near = [k for k, (c, _) in enumerate(frames)
                if np.linalg.norm(centre - c) <= POSITION_TOLERANCE * np.linalg.norm(c)]
        assert len(near) == 1, (f, centre, frames)
        tilt = math.degrees(math.acos(min(1.0, abs(float(normal @ frames[near[0]][1])))))
        assert tilt <= ROTATION_TOLERANCE_DEG


def _true_conics(result: FrameResult, truth: FrameTruth) -> set[int]:
    """The detected conics whose centres lie within 2 px of a rendered circle's."""
    found = set()
    for card in truth.cards:
        for conic in card.conics:
            if conic.ellipse is None:
                continue
            for k, fitted in enumerate(result.conics):
                if fitted.ellipse is not None and np.hypot(fitted.ellipse.cx - conic.ellipse.cx, fitted.ellipse.cy - conic.ellipse.cy) <= 2.0 \
                        and abs(fitted.ellipse.a - conic.ellipse.a) <= 2.0:
                    found.add(k)
    return found


@pytest.mark.parametrize("view", [0, 1])
@pytest.mark.parametrize("name", CIRCLES_EQ_NAMES)
def test_two_equal_circles_give_the_object_from_its_consistent_solution(object_models, name: str, view: int) -> None:
    image, truth = _view(name, view)
    result = process_frame(image, INTRINSICS, object_models)
    found = _only_object(result, name)
    invariants = truth.objects[0].invariants
    assert found.faces == () and set(found.conics) == _true_conics(result, truth)
    # Table VII: four candidate solutions, one chosen; on parallel faces only one is parallel (Table IX).
    parallel = object_spec(name).pair_invariants()[0, 1].parallel
    assert found.solutions == (1 if parallel else 4)
    assert found.invariants["angle_deg"].value == pytest.approx(invariants["angle_deg"], abs=ANGLE_TOLERANCE_DEG)
    assert found.invariants["d_c"].value == pytest.approx(invariants["d_c_mm"], rel=LENGTH_TOLERANCE)
    assert found.invariants["radius_ratio"].value == pytest.approx(20.0 / invariants["d_c_mm"], rel=LENGTH_TOLERANCE)
    _check_circle_pose(found, truth, name)


@pytest.mark.parametrize("name, view", [("glass_upper", 1), ("glass_lower", 0)])
def test_circles_on_parallel_planes_give_the_separation(object_models, name: str, view: int) -> None:
    image, truth = _view(name, view)
    result = process_frame(image, INTRINSICS, object_models)
    found = _only_object(result, name)
    separation = truth.objects[0].invariants["d_c_mm"]  # the glass's circles are coaxial
    assert found.solutions == 1  # only one of the four solutions is parallel
    assert found.invariants["separation"].value == pytest.approx(separation, rel=LENGTH_TOLERANCE)
    assert found.invariants["separation_ratio"].value == pytest.approx(separation / 32.0, rel=LENGTH_TOLERANCE)
    assert found.invariants["angle_deg"].value <= ANGLE_TOLERANCE_DEG
    assert "theta_u_deg" in found.degenerate and "theta_u_deg" not in found.invariants
    frames = _face_frames(truth, name)
    np.testing.assert_allclose(found.face_centres, [c for c, _ in frames],
                               atol=POSITION_TOLERANCE * float(np.linalg.norm(frames[0][0])))


def test_without_calibration_there_are_no_objects(object_models) -> None:
    image, _ = _view("wedge_60", 0)
    result = process_frame(image, None, object_models)
    assert sorted(d.label for d in result.detections) == ["wedge_60_left", "wedge_60_right"]
    assert result.objects == ()
    calibrated = process_frame(image, INTRINSICS, object_models)
    assert recognize_objects(calibrated.detections, calibrated.conics, None, object_models, None) == []


def test_a_label_turned_in_its_own_plane_is_no_face_of_the_object(object_models) -> None:
    # The angle, the centre distance and the centre vector's angles do not change when a label is turned
    # about its own normal; the object pose the two faces imply then disagrees by that turn.
    image, _ = _view("wedge_60", 0)
    result = process_frame(image, INTRINSICS, object_models)
    assert [o.label for o in result.objects] == ["wedge_60"]
    first = result.detections[0]
    assert first.pose is not None
    turn = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])  # 180 degrees about the face normal
    turned = dataclasses.replace(first, pose=PlanePose.from_rt(first.pose.R @ turn, first.pose.t),
                                 pose_alternatives=())
    detections = [turned, *result.detections[1:]]
    assert recognize_objects(detections, result.conics, None, object_models, INTRINSICS) == []
    # Allowed a turn of 180 degrees, the same frame gives the object again.
    loose = ObjectParams(max_face_disagreement_deg=180.0)
    assert [o.label for o in recognize_objects(detections, result.conics, None, object_models, INTRINSICS, loose)] == \
        ["wedge_60"]


def test_covariances_must_match_the_conics(object_models) -> None:
    image, _ = _view("wedge_60", 0)
    result = process_frame(image, INTRINSICS, object_models)
    with pytest.raises(InputError, match=rf"1 covariances for {len(result.conics)} conics"):
        recognize_objects(result.detections, result.conics, [None], object_models, INTRINSICS)


def test_a_detection_must_index_the_frames_conics(object_models) -> None:
    image, _ = _view("wedge_60", 0)
    result = process_frame(image, INTRINSICS, object_models)
    with pytest.raises(InputError, match=r"plane detection 0 \('wedge_60_\w+'\) indexes conics"):
        recognize_objects(result.detections, result.conics[:1], None, object_models, INTRINSICS)


@pytest.mark.parametrize("field, value, reason", [
    ("sigma_scale", -1.0, "sigma_scale must be a finite number >= 0"),
    ("sigma_scale", math.inf, "sigma_scale must be a finite number >= 0"),
    ("max_circles", -1, "max_circles must be an integer >= 0"),
    ("max_circles", True, "max_circles must be an integer >= 0"),
    ("max_face_disagreement_deg", 0.0, r"max_face_disagreement_deg must be in \(0, 180\]"),
    ("max_sigma_ratio", 0.0, "max_sigma_ratio must be a finite number > 0"),
    ("circle_reach", 0.0, r"circle_reach must be a positive number \(or inf\)"),
    ("min_face_score", 1.5, r"min_face_score must be in \[0, 1\]"),
    ("max_objects", 0, "max_objects must be a positive integer"),
    ("max_distance_sigma_ratio", 0.0, r"max_distance_sigma_ratio must be a number > 0 \(or inf\)"),
    ("blur_bias_sigma_px", -0.5, "blur_bias_sigma_px must be a finite number >= 0 px"),
    ("blur_bias_sigma_px", math.nan, "blur_bias_sigma_px must be a finite number >= 0 px"),
    ("fit_bias_px", -0.05, "fit_bias_px must be a finite number >= 0 px"),
    ("fit_bias_px", math.inf, "fit_bias_px must be a finite number >= 0 px"),
    ("lone_ratio_faces", 1, "lone_ratio_faces must be True or False"),
])
def test_bad_object_params_are_rejected(field: str, value, reason: str) -> None:
    with pytest.raises(InputError, match=reason):
        ObjectParams(**{field: value})


def test_the_tolerance_is_widened_by_the_measured_sigma() -> None:
    model = {"angle_deg": 60.0, "d_c": 100.0}
    tolerances = {"angle_deg": 2.0, "d_c": 0.02}
    exact = {"angle_deg": Measured(62.5, 0.0, 0.0), "d_c": Measured(100.0, 0.0, 0.0)}
    assert within_tolerance(exact, model, tolerances) is None  # 2.5 degrees off, 2 allowed
    spread = {"angle_deg": Measured(62.5, 0.6, 0.0), "d_c": Measured(100.0, 0.0, 0.0)}
    # Allowed sqrt(2^2 + (3 * 0.6)^2) degrees.
    assert within_tolerance(spread, model, tolerances) == pytest.approx(2.5 / math.hypot(2.0, 1.8))
    # Lengths are relative: 1.5 mm of 100 mm is 0.75 of the 2 % allowed.
    near = {"angle_deg": Measured(60.0, float("nan"), 0.0), "d_c": Measured(101.5, float("nan"), 0.0)}
    assert within_tolerance(near, model, tolerances) == pytest.approx(0.75)
    assert within_tolerance({"theta_u_deg": Measured(1.0, 0.0, 0.0)}, model, tolerances) is None  # none compared


def test_a_view_that_cannot_tell_the_radius_ratio_is_not_informative() -> None:
    model = {"angle_deg": 45.0, "radius_ratio": 0.31}
    tolerances = {"angle_deg": 2.0, "radius_ratio": 0.03}  # 2 degrees; 3 % of 0.31 = 0.0093
    sharp = {"angle_deg": Measured(44.4, 1.5, 0.0), "radius_ratio": Measured(0.31, 0.009, 0.0)}
    vague = {"angle_deg": Measured(44.4, 1.5, 0.0), "radius_ratio": Measured(0.31, 0.029, 0.0)}
    assert informative(sharp, model, tolerances) and not informative(vague, model, tolerances)
    assert informative(vague, model, tolerances, max_sigma_ratio=3.2)
    assert not informative({"angle_deg": Measured(44.4, 2.1, 0.0)}, model, tolerances)


def test_a_label_view_that_cannot_tell_the_centre_distance_is_not_informative() -> None:
    model = {"angle_deg": 60.0, "d_c": 100.0}
    tolerances = {"angle_deg": 2.0, "d_c": 0.02}  # 2 degrees; 2 % of 100 mm = 2 mm
    sharp = {"angle_deg": Measured(60.2, 0.3, 0.0), "d_c": Measured(100.4, 1.9, 0.0)}
    vague = {"angle_deg": Measured(60.2, 0.3, 0.0), "d_c": Measured(100.4, 2.1, 0.0)}
    assert informative(sharp, model, tolerances, names=DISTANCE_NAMES)
    assert not informative(vague, model, tolerances, names=DISTANCE_NAMES)
    assert informative(vague, model, tolerances)  # the circle objects' names do not include d_c


def test_clutter_gives_no_objects(object_models) -> None:
    # The recognition bench's cluttered frames (distractor ellipses, circles and lines, 1-3 labels, no object):
    # no pair of their ellipses is read as two circles of an object, no pair of labels as a wedge.  (Without the
    # informative() gate one of these frames gives circles_eq_45 from a thin ellipse cut by the image edge.)
    from invariant_recognition.render.scene_classes import SCENE_INTRINSICS, scene_class

    still = scene_class("still")
    for index in range(12):
        result = process_frame(still.render(3, index).image, SCENE_INTRINSICS, object_models)
        assert result.objects == (), index


def test_the_separation_of_coplanar_faces_is_held_to_a_fraction_of_the_centre_distance() -> None:
    # Coplanar faces: a separation of 0 mm, of which 2 % allows nothing; 2 % of d_c = 110 mm allows 2.2 mm.
    model = {"angle_deg": 0.0, "d_c": 110.0, "separation": 0.0}
    tolerances = {"angle_deg": 2.0, "d_c": 0.02, "separation": 0.02}
    seen = {"angle_deg": Measured(0.1, 0.0, 0.0), "d_c": Measured(110.1, 0.0, 0.0), "separation": Measured(0.32, 0.0, 0.0)}
    assert within_tolerance(seen, model, tolerances) == pytest.approx(0.32 / 2.2)
    off = dict(seen, separation=Measured(2.5, 0.0, 0.0))
    assert within_tolerance(off, model, tolerances) is None


def test_unit_circles_are_circle_poses_all_at_once(object_models) -> None:
    # The rendered discs of circles_eq_45 and the frame's other ellipses: both solutions of each, as circle_poses
    # gives them for a unit radius; a hyperbola has none.
    image, _ = _view("circles_eq_45", 0)
    result = process_frame(image, INTRINSICS, object_models)
    ellipses = [c.matrix for c in result.conics if c.ellipse is not None]
    hyperbola = np.diag([1.0, -1.0, -100.0])
    found = unit_circles([*ellipses, hyperbola], INTRINSICS.K)
    assert len(ellipses) >= 2 and found[-1] is None
    for conic, planes in zip(ellipses, found):
        assert planes is not None
        for k, pose in enumerate(circle_poses(INTRINSICS.K, conic, 1.0)):
            np.testing.assert_allclose(planes.normals[k], pose.R[:, 2], atol=1e-9)
            np.testing.assert_allclose(planes.centres[k], pose.t, rtol=1e-9, atol=1e-12)


def test_ellipses_near_are_those_that_cross_nest_or_run_within_reach() -> None:
    """ellipses_near: a glass's rim and liquid seen from its table view overlap; two discs 70 mm apart do not."""
    _, glass = _view("glass_upper", 0)
    rim, liquid = (c.conics[0].image_conic for c in glass.cards)
    assert ellipses_near(rim, liquid) and ellipses_near(liquid, rim)
    _, discs = _view("circles_eq_00", 0)
    first, second = (c.conics[0].image_conic for c in discs.cards)
    assert not ellipses_near(first, second)
    # Apart by less than the reach: near; the same pair with a shorter reach: not.
    circle = np.diag([1.0, 1.0, -100.0])  # radius 10 px about (0, 0)
    moved = np.array([[1.0, 0.0, -25.0], [0.0, 1.0, 0.0], [-25.0, 0.0, 525.0]])  # radius 10 px about (25, 0)
    assert ellipses_near(circle, moved, reach_px=NEAR_EDGES_PX)  # 5 px apart
    assert not ellipses_near(circle, moved, reach_px=4.0)
    inner = np.diag([1.0, 1.0, -16.0])  # radius 4 px inside the first
    assert ellipses_near(circle, inner, reach_px=0.5) and ellipses_near(inner, circle, reach_px=0.5)
    hyperbola = np.diag([1.0, -1.0, -1.0])
    assert not ellipses_near(circle, hyperbola)


def test_a_glass_sigmas_include_each_conics_own_fit_bias_and_the_coplanar_discs_do_not(object_models) -> None:
    """fit_bias_px widens the sigmas of the glass (near ellipses) and leaves circles_eq_00's (far apart) alone."""
    for name, widened in (("glass_upper", True), ("circles_eq_00", False)):
        image, _ = _view(name, 0)
        plain = process_frame(image, INTRINSICS, object_models, FrameParams(objects=ObjectParams(fit_bias_px=0.0)))
        own = process_frame(image, INTRINSICS, object_models, FrameParams(objects=ObjectParams(fit_bias_px=0.05)))
        a, b = _only_object(plain, name), _only_object(own, name)
        for invariant in ("angle_deg", "separation"):
            assert b.invariants[invariant].value == a.invariants[invariant].value
            if widened:
                assert b.invariants[invariant].sigma > a.invariants[invariant].sigma, invariant
            else:
                assert b.invariants[invariant].sigma == a.invariants[invariant].sigma, invariant


def _counting_refinements(monkeypatch) -> list[int]:
    """Patches the objects stage's photometric refinements to count the ellipses they are asked for."""
    from invariant_recognition.objects import refined_conics

    asked = [0]

    def counted(refine):
        def run(image, targets, *args, **kwargs):
            asked[0] += len(targets)
            return refine(image, targets, *args, **kwargs)
        return run

    monkeypatch.setattr(refined_conics, "refine_ellipses", counted(refined_conics.refine_ellipses))
    monkeypatch.setattr(refined_conics, "refine_over_clutter", counted(refined_conics.refine_over_clutter))
    return asked


def test_circle_pairs_that_do_not_hold_as_fitted_are_not_refined(object_models, monkeypatch) -> None:
    # circles_eq_45 over the objects bench's clutter (its camera, f = 600 px; a table view and a random one): pairs
    # of clutter ellipses that the closed-form choice admits are measured once as fitted and, not holding the
    # model, never refined; the object found is the same as when every admitted pair is refined, and measured
    # within the tolerances against the renderer's truth.
    from invariant_recognition.objects import circle_objects
    from invariant_recognition.render.background import ClutterBackground
    from invariant_recognition.render.object_views import random_object_view
    from invariant_recognition.render.scene_classes import SCENE_INTRINSICS

    asked = _counting_refinements(monkeypatch)
    gate = circle_objects._agrees_as_fitted
    item = catalogue_item("circles_eq_45")
    views = [table_views(SCENE_INTRINSICS, item)[0],
             random_object_view(np.random.default_rng([1, 101]), SCENE_INTRINSICS, item, distance_m=(0.4, 0.8))]
    for k, pose in zip((0, 2), views):
        frame = render_frame(SCENE_INTRINSICS, [Placement(item, pose)], SETTINGS,
                             ClutterBackground(seed=1 * 100003 + 101 * 1000 + k), seed=k, index=k)
        counts, found = {}, {}
        for mode in ("gated", "all"):
            monkeypatch.setattr(circle_objects, "_agrees_as_fitted", gate if mode == "gated" else lambda *a: True)
            asked[0] = 0
            result = process_frame(frame.image, SCENE_INTRINSICS, object_models)
            counts[mode] = asked[0]
            found[mode] = [(o.label, {n: m.value for n, m in o.invariants.items()}) for o in result.objects]
        assert counts["gated"] < counts["all"], k
        assert found["gated"] == found["all"], k
        (label, values), = found["gated"]
        invariants = frame.truth.objects[0].invariants
        assert label == "circles_eq_45"
        assert values["angle_deg"] == pytest.approx(invariants["angle_deg"], abs=ANGLE_TOLERANCE_DEG)
        assert values["d_c"] == pytest.approx(invariants["d_c_mm"], rel=LENGTH_TOLERANCE)
