"""Euclidean invariants measured in one view (objects.euclidean), against the renderer's ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse
from invariant_recognition.errors import CalibrationError, DegenerateConfiguration, GeometryError, InputError
from invariant_recognition.objects.euclidean import (
    EuclideanMeasurement,
    LabelView,
    Measured,
    choose_solution,
    circle_pair_solutions,
    parallel_circles,
    plane_angle,
)
from invariant_recognition.objects.geometry import FacePairInvariants, face_pair_invariants
from invariant_recognition.pose.conic_pair import pose_from_conic_pair
from invariant_recognition.render import (
    SCENE_INTRINSICS,
    Card,
    Face,
    Placement,
    RenderSettings,
    RigidObject,
    catalogue_item,
    random_view,
    render_frame,
)
from invariant_recognition.render.camera_pose import Pose, rotation_about
from invariant_recognition.render.ground_truth import CardTruth, FrameTruth
from invariant_recognition.render.shapes import FilledEllipse

K = SCENE_INTRINSICS.K
# Millimetre model conics to metre ones: x_mm = 1000 x_m.
MM_TO_M = np.diag([1e3, 1e3, 1.0])
ANGLE_NAMES = ("angle_deg", "theta_n1_deg", "theta_n2_deg", "theta_u_deg")


# --- scenes ---------------------------------------------------------------------------------------------


def _hinged_discs(angle_deg: float, radius: float = 20.0, side: float = 70.0) -> RigidObject:
    """Two ``side`` mm cards on a hinge (the object's Y axis), normals ``angle_deg`` apart, a disc at each centre."""
    half = math.radians(angle_deg) / 2
    faces = []
    for name, sign in (("disc_a", -1.0), ("disc_b", 1.0)):
        card = Card(name, side, side, (FilledEllipse(Ellipse(0.0, 0.0, radius, radius, 0.0)),), "face")
        rot = rotation_about([0.0, 1.0, 0.0], sign * half)
        faces.append(Face(card, Pose(rot, sign * side / 2 * 1e-3 * rot[:, 0])))
    return RigidObject(f"discs_{angle_deg:g}", tuple(faces))


def _parallel_discs(separation: float, radii: tuple[float, float] = (32.0, 30.0)) -> RigidObject:
    """Two parallel cards ``separation`` mm apart along their normal, a disc at each centre (a glass)."""
    faces = []
    for name, radius, depth in (("rim", radii[0], 0.0), ("liquid", radii[1], separation)):
        card = Card(name, 2.2 * radius, 2.2 * radius, (FilledEllipse(Ellipse(0.0, 0.0, radius, radius, 0.0)),), "face")
        faces.append(Face(card, Pose(np.eye(3), np.array([0.0, 0.0, depth * 1e-3]))))
    return RigidObject("glass", tuple(faces))


def _view(item: RigidObject, seed: int, slant_max_deg: float = 40.0) -> FrameTruth:
    rng = np.random.default_rng(seed)
    pose = random_view(rng, SCENE_INTRINSICS, item, slant_max_deg=slant_max_deg, distance_m=(0.35, 0.6))
    return render_frame(SCENE_INTRINSICS, [Placement(item, pose)], RenderSettings(supersampling=1)).truth


def _face_cards(truth: FrameTruth) -> list[CardTruth]:
    return sorted((c for c in truth.cards if c.face is not None), key=lambda c: c.face)


def _truth_of(cards: list[CardTruth], radius: float | None, parallel: bool | None = None) -> FacePairInvariants:
    """The invariants of the two faces' planes and origins, lengths in mm."""
    (a, b) = cards
    return face_pair_invariants(a.pose.R[:, 2], a.pose.t * 1e3, b.pose.R[:, 2], b.pose.t * 1e3,
                                radius=radius, parallel=parallel)


def _assert_values(found: EuclideanMeasurement, truth: FacePairInvariants, angle_tol: float, rel_tol: float) -> None:
    assert set(found.values) == set(truth.values)
    assert dict(found.degenerate) == dict(truth.degenerate)
    for name, value in truth.values.items():
        # Relative to the value, but lengths near zero to d_c and ratios near zero to 1.
        scale = truth.values["d_c"] if name in ("d_c", "separation") else 1.0
        tol = angle_tol if name.endswith("_deg") else rel_tol * max(abs(value), scale)
        assert found.values[name].value == pytest.approx(value, abs=tol), name


def _label_view(card: CardTruth, covariances: tuple | None = None) -> LabelView:
    models = tuple(MM_TO_M @ c.plane_conic @ MM_TO_M for c in card.conics)
    images = tuple(c.image_conic for c in card.conics)
    pose = pose_from_conic_pair(K, models, images).pose
    return LabelView(pose, images, models, covariances or (None,) * len(images))


# --- circles ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("angle", "seed"), [(90.0, 1), (45.0, 2), (0.0, 3), (90.0, 4)])
def test_one_of_the_four_circle_solutions_is_exact_on_exact_conics(angle: float, seed: int) -> None:
    obj = _hinged_discs(angle)
    cards = _face_cards(_view(obj, seed))
    truth = _truth_of(cards, 20.0)
    found = circle_pair_solutions(cards[0].conics[0].image_conic, cards[1].conics[0].image_conic, K, 20.0)
    assert [m.choice for m in found] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    exact = [m for m in found if abs(m.values["angle_deg"].value - truth.values["angle_deg"]) < 1e-6
             and abs(m.values["d_c"].value - truth.values["d_c"]) < 1e-6 * truth.values["d_c"]]
    assert len(exact) == 1
    _assert_values(exact[0], truth, 1e-6, 1e-6)
    # The exact solution's normals and centres (mm) are the faces'.
    for k, card in enumerate(cards):
        assert exact[0].normals[k] @ card.pose.R[:, 2] == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(exact[0].centres[k], card.pose.t * 1e3, rtol=0, atol=1e-6)
    # Without covariances no sigma; the focal rate is always a number.
    assert all(math.isnan(v.sigma) and math.isfinite(v.focal_rate) for v in exact[0].values.values())


def test_circles_90_catalogue_object_table_vii_the_model_chooses_the_exact_solution() -> None:
    obj = catalogue_item("circles_90")
    cards = _face_cards(_view(obj, 5))
    radii = [ct.plane_conic for ct in (cards[0].conics[0], cards[1].conics[0])]
    r1, r2 = (math.sqrt(-m[2, 2] / m[0, 0]) for m in radii)  # the outer edges of the two rings
    found = circle_pair_solutions(cards[0].conics[0].image_conic, cards[1].conics[0].image_conic, K, r1, r2)
    model = _truth_of(cards, r1)
    assert model.values["angle_deg"] == pytest.approx(90.0, abs=1e-9)
    index = choose_solution(found, model, {"angle_deg": 1e-4, "radius_ratio": 1e-6})
    assert index is not None
    _assert_values(found[index], model, 1e-6, 1e-6)
    # The four solutions differ in angle (Table VII): only one is consistent with the model.
    assert len({round(m.values["angle_deg"].value, 3) for m in found}) == 4
    assert sum(abs(m.values["angle_deg"].value - 90.0) < 2.0 for m in found) == 1


@pytest.mark.parametrize(("separation", "seed"), [(38.0, 6), (84.0, 7)])
def test_parallel_circles_give_the_exact_separation_on_exact_conics(separation: float, seed: int) -> None:
    cards = _face_cards(_view(_parallel_discs(separation), seed))
    truth = _truth_of(cards, 32.0, parallel=True)
    found = parallel_circles(cards[0].conics[0].image_conic, cards[1].conics[0].image_conic, K, 32.0, 30.0)
    assert found.parallel
    _assert_values(found, truth, 1e-6, 1e-6)
    assert found.values["separation"].value == pytest.approx(separation, rel=1e-6)
    assert found.values["separation_ratio"].value == pytest.approx(separation / 32.0, rel=1e-6)
    assert "parallel" in found.degenerate["theta_u_deg"]


def test_choose_solution_returns_none_when_no_solution_fits_the_model() -> None:
    cards = _face_cards(_view(_hinged_discs(90.0), 1))
    found = circle_pair_solutions(cards[0].conics[0].image_conic, cards[1].conics[0].image_conic, K, 20.0)
    other = face_pair_invariants([0, 0, 1], [0, 0, 0], [0, 0, 1], [50.0, 0, 0], radius=20.0)  # coplanar circles
    assert choose_solution(found, other) is None


# --- labels ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [11, 12])
def test_plane_angle_of_wedge_60_is_exact_on_exact_conics(seed: int) -> None:
    cards = _face_cards(_view(catalogue_item("wedge_60"), seed))
    truth = _truth_of(cards, None)
    assert truth.values["angle_deg"] == pytest.approx(60.0, abs=1e-9)
    found = plane_angle(_label_view(cards[0]), _label_view(cards[1]), K)
    assert found.choice == (0, 0)
    # Label centres are the label frames' origins, metres.
    assert found.values["d_c"].value == pytest.approx(truth.values["d_c"] * 1e-3, rel=1e-6)
    for name in ANGLE_NAMES:
        assert found.values[name].value == pytest.approx(truth.values[name], abs=1e-6), name
    assert all(math.isnan(v.sigma) and math.isfinite(v.focal_rate) for v in found.values.values())


# --- rejections ------------------------------------------------------------------------------------------


def _two_circles() -> tuple[np.ndarray, np.ndarray]:
    cards = _face_cards(_view(_hinged_discs(90.0), 1))
    return cards[0].conics[0].image_conic, cards[1].conics[0].image_conic


def test_circle_seen_edge_on_is_a_degenerate_configuration() -> None:
    good, _ = _two_circles()
    line = np.array([1.0, -0.5, -100.0])
    edge_on = np.outer(line, line)  # a circle in a plane through the camera centre images to a line
    with pytest.raises(DegenerateConfiguration, match="circle 2 is seen edge-on"):
        circle_pair_solutions(good, edge_on, K)
    with pytest.raises(DegenerateConfiguration, match="circle 1 is seen edge-on"):
        parallel_circles(edge_on, good, K)


def test_coincident_centres_are_a_degenerate_configuration() -> None:
    good, _ = _two_circles()
    with pytest.raises(DegenerateConfiguration, match="coincident centres"):
        circle_pair_solutions(good, -3.0 * good, K)


def test_nan_conic_is_rejected() -> None:
    good, other = _two_circles()
    bad = other.copy()
    bad[0, 1] = bad[1, 0] = math.nan
    with pytest.raises(InputError, match="conic2 has NaN"):
        circle_pair_solutions(good, bad, K)


def test_bad_camera_matrix_is_rejected() -> None:
    good, other = _two_circles()
    with pytest.raises(CalibrationError, match="positive focal"):
        circle_pair_solutions(good, other, np.diag([0.0, 600.0, 1.0]))
    cards = _face_cards(_view(catalogue_item("wedge_60"), 11))
    with pytest.raises(CalibrationError, match="3x3"):
        plane_angle(_label_view(cards[0]), _label_view(cards[1]), np.eye(4))


def test_wrong_shapes_are_rejected() -> None:
    good, other = _two_circles()
    with pytest.raises(InputError, match="conic1 must be a 3x3"):
        circle_pair_solutions(good[:2], other, K)
    with pytest.raises(InputError, match="covariance 1 must be a finite 6x6"):
        circle_pair_solutions(good, other, K, covariances=(None, np.eye(5)))
    with pytest.raises(InputError, match="2 covariances"):
        circle_pair_solutions(good, other, K, covariances=(None,))
    cards = _face_cards(_view(catalogue_item("wedge_60"), 11))
    view = _label_view(cards[0])
    short = LabelView(view.pose, view.image_conics[:1], view.model_conics[:1])
    with pytest.raises(InputError, match="two or more image conics"):
        plane_angle(short, _label_view(cards[1]), K)


def test_radius_that_is_not_positive_is_rejected() -> None:
    good, other = _two_circles()
    with pytest.raises(InputError, match="radius2 must be finite and positive"):
        circle_pair_solutions(good, other, K, 20.0, -1.0)


def test_choose_solution_rejects_unknown_names_and_bad_tolerances() -> None:
    good, other = _two_circles()
    found = circle_pair_solutions(good, other, K, 20.0)
    model = face_pair_invariants([0, 0, 1], [0, 0, 0], [1, 0, 0], [50.0, 0, 0], radius=20.0)
    with pytest.raises(InputError, match="unknown invariant 'angle'"):
        choose_solution(found, model, {"angle": 2.0})
    with pytest.raises(InputError, match="positive number"):
        choose_solution(found, model, {"angle_deg": 0.0})


def test_degenerate_configuration_is_a_geometry_error() -> None:
    assert issubclass(DegenerateConfiguration, GeometryError)
    assert Measured(1.0, 0.1, 0.0).value == 1.0
