"""Euclidean invariants measured in one view (objects.euclidean), against the renderer's ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse, sample_ellipse
from invariant_recognition.detection.detector import detect_conics
from invariant_recognition.detection.fitting import fit_conic
from invariant_recognition.detection.fitting.covariance import coefficient_covariance
from invariant_recognition.errors import CalibrationError, DegenerateConfiguration, GeometryError, InputError
from invariant_recognition.objects import euclidean
from invariant_recognition.objects.euclidean import (
    EuclideanMeasurement,
    LabelView,
    choose_solution,
    circle_pair_solutions,
    parallel_circles,
    plane_angle,
)
from invariant_recognition.objects.geometry import FacePairInvariants, face_pair_invariants, line_angle_deg
from invariant_recognition.pose.conic_pair import pose_from_conic_pair
from invariant_recognition.pose.homography import PlanePose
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


def _pose(item: RigidObject, seed: int, slant_max_deg: float = 40.0) -> Pose:
    rng = np.random.default_rng(seed)
    return random_view(rng, SCENE_INTRINSICS, item, slant_max_deg=slant_max_deg, distance_m=(0.35, 0.6))


def _view(item: RigidObject, seed: int, slant_max_deg: float = 40.0, camera: Intrinsics = SCENE_INTRINSICS) -> FrameTruth:
    """Exact ground truth of ``item`` seen from a random view ``seed`` (the image is not needed)."""
    placement = Placement(item, _pose(item, seed, slant_max_deg))
    return render_frame(camera, [placement], RenderSettings(supersampling=1)).truth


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


@pytest.mark.parametrize(("separation", "seed"), [(38.0, 6), (84.0, 7)])
def test_parallel_circles_measure_the_solution_nearest_the_given_normals(separation: float, seed: int) -> None:
    cards = _face_cards(_view(_parallel_discs(separation), seed))
    truth = _truth_of(cards, 32.0, parallel=True)
    rim, liquid = cards[0].conics[0].image_conic, cards[1].conics[0].image_conic
    solutions = circle_pair_solutions(rim, liquid, K, 32.0, 30.0)
    right = min(solutions, key=lambda m: m.values["angle_deg"].value)  # exact conics: the true pair is parallel
    _assert_values(right, truth, 1e-6, 1e-6)
    for chosen in solutions:
        found = parallel_circles(rim, liquid, K, 32.0, 30.0, normals=chosen.normals)
        assert found.choice == chosen.choice  # the measured combination is the one given, not re-chosen
        np.testing.assert_allclose(np.abs(np.sum(found.normals * chosen.normals, axis=1)), 1.0, atol=1e-9)
        if chosen is right:
            assert found.values["separation"].value == pytest.approx(separation, rel=1e-6)
        else:  # another combination: its normals are not parallel, or its centre vector leaves the axis
            off = max(found.values["angle_deg"].value, found.values["theta_n1_deg"].value)
            assert off > 1.0
    assert parallel_circles(rim, liquid, K, 32.0, 30.0).choice == right.choice  # default: the nearest parallel


def test_concentric_circles_of_a_ring_have_coincident_centres_and_no_separation() -> None:
    ring = _face_cards(_view(catalogue_item("circles_90"), 8))[0]  # a ring: circles of 24 and 16 mm, one plane
    outer, inner = (c.image_conic for c in ring.conics)
    found = parallel_circles(outer, inner, K, 24.0, 16.0)
    assert found.values["angle_deg"].value == pytest.approx(0.0, abs=1e-6)
    assert found.values["d_c"].value == 0.0
    assert found.values["separation"].value == pytest.approx(0.0, abs=1e-9)
    for name in ("theta_n1_deg", "theta_n2_deg", "radius_ratio"):
        assert name not in found.values and "coincident centres" in found.degenerate[name]
    solutions = circle_pair_solutions(outer, inner, K, 24.0, 16.0)
    assert sum("radius_ratio" in m.degenerate for m in solutions) >= 1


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
    with pytest.raises(InputError, match="the second label must be a LabelView"):
        plane_angle(view, view.pose, K)


def test_label_pose_with_nan_is_rejected() -> None:
    cards = _face_cards(_view(catalogue_item("wedge_60"), 11))
    view = _label_view(cards[0])
    lost = PlanePose.from_rt(view.pose.R, np.array([0.0, math.nan, 0.5]))
    with pytest.raises(InputError, match="first label's pose has NaN"):
        plane_angle(LabelView(lost, view.image_conics, view.model_conics), _label_view(cards[1]), K)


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
    # Callers that catch GeometryError (the recognizer) catch it too.
    assert issubclass(DegenerateConfiguration, GeometryError)


# --- sensitivities ---------------------------------------------------------------------------------------

NOISE_PX = 0.3
POINTS = 150


def _covariance(conic: np.ndarray) -> np.ndarray:
    """The fitter's first-order covariance of ``conic`` fitted to POINTS points with NOISE_PX pixel noise."""
    points = sample_ellipse(matrix_to_ellipse(conic), POINTS)
    return coefficient_covariance(conic / np.linalg.norm(conic), points, rms=NOISE_PX)


def _noisy(conic: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    points = sample_ellipse(matrix_to_ellipse(conic), POINTS) + rng.normal(0.0, NOISE_PX, (POINTS, 2))
    return fit_conic(points, covariance=False).matrix


def _nearest(found: tuple[EuclideanMeasurement, ...], normals: np.ndarray) -> EuclideanMeasurement:
    """The solution whose normals are nearest ``normals`` (2, 3)."""
    return max(found, key=lambda m: float(np.einsum("ij,ij->", m.normals, normals)))


def _assert_sigma_is_the_spread(found: EuclideanMeasurement, samples: dict[str, list[float]], names: tuple[str, ...]) -> None:
    for name in names:
        spread = float(np.std(samples[name]))
        # Monte Carlo std of a std with n >= 100 samples: about 7 %.
        assert found.values[name].sigma == pytest.approx(spread, rel=0.25), name


def test_circle_sigma_is_the_monte_carlo_spread_of_noisy_conics() -> None:
    cards = _face_cards(_view(_hinged_discs(60.0), 21))
    exact = [c.conics[0].image_conic for c in cards]
    truth = _truth_of(cards, 20.0)
    found = circle_pair_solutions(*exact, K, 20.0, covariances=[_covariance(c) for c in exact])
    best = found[choose_solution(found, truth)]
    rng = np.random.default_rng(22)
    names = ("angle_deg", "d_c", "theta_n1_deg", "theta_n2_deg", "radius_ratio")
    samples: dict[str, list[float]] = {name: [] for name in names}
    for _ in range(300):
        trial = _nearest(circle_pair_solutions(*(_noisy(c, rng) for c in exact), K, 20.0, sensitivities=False),
                         best.normals)
        for name in names:
            samples[name].append(trial.values[name].value)
    _assert_sigma_is_the_spread(best, samples, names)


def _blurred(conic: np.ndarray, blur_px: float) -> np.ndarray:
    """``conic`` fitted to its points moved toward their centre of curvature by ``blur_px^2 kappa / 2``.

    The curvature comes from the sampled curve itself (the turn of its
    tangent over arc length), not from the ellipse's formula.
    """
    points = sample_ellipse(matrix_to_ellipse(conic), 2000)
    ahead, behind = np.roll(points, -1, axis=0), np.roll(points, 1, axis=0)
    tangent = ahead - behind
    step = np.linalg.norm(tangent, axis=1)
    heading = np.arctan2(tangent[:, 1], tangent[:, 0])
    dtheta = np.angle(np.exp(1j * (np.roll(heading, -1) - np.roll(heading, 1))))
    kappa = np.abs(dtheta) / step  # two samples either way: arc length ~ step
    inward = np.column_stack([-tangent[:, 1], tangent[:, 0]]) / step[:, None]
    centre = points.mean(axis=0)
    inward *= np.where(np.einsum("ij,ij->i", inward, centre - points) > 0, 1.0, -1.0)[:, None]
    return fit_conic(points + (blur_px**2 * kappa / 2)[:, None] * inward, covariance=False).matrix


def test_blur_sigma_is_the_change_that_an_unknown_blur_makes() -> None:
    """The blur term of a sigma (blur_sigma_px) is the change of the value when every conic is blurred so."""
    cards = _face_cards(_view(_hinged_discs(60.0), 25, slant_max_deg=60.0))
    exact = [c.conics[0].image_conic for c in cards]
    covariances = [_covariance(c) for c in exact]
    truth = _truth_of(cards, 20.0)
    plain = circle_pair_solutions(*exact, K, 20.0, covariances=covariances)
    chosen = choose_solution(plain, truth)
    blurred = circle_pair_solutions(*exact, K, 20.0, covariances=covariances, blur_sigma_px=1.0)[chosen]
    moved = _nearest(circle_pair_solutions(*(_blurred(c, 1.0) for c in exact), K, 20.0, sensitivities=False),
                     plain[chosen].normals)
    for name in ("angle_deg", "d_c", "radius_ratio", "theta_n1_deg"):
        extra = math.sqrt(blurred.values[name].sigma ** 2 - plain[chosen].values[name].sigma ** 2)
        change = abs(moved.values[name].value - plain[chosen].values[name].value)
        assert extra == pytest.approx(change, rel=0.1, abs=1e-3 * abs(plain[chosen].values[name].sigma)), name
        assert blurred.values[name].value == plain[chosen].values[name].value


def test_a_blur_sigma_that_is_not_a_finite_number_above_0_is_rejected() -> None:
    cards = _face_cards(_view(_hinged_discs(60.0), 25))
    exact = [c.conics[0].image_conic for c in cards]
    with pytest.raises(InputError, match="blur_sigma_px must be a finite number >= 0"):
        circle_pair_solutions(*exact, K, 20.0, blur_sigma_px=-0.5)


def test_parallel_circles_sigma_is_the_monte_carlo_spread_of_noisy_conics() -> None:
    cards = _face_cards(_view(_parallel_discs(84.0), 23))
    exact = [c.conics[0].image_conic for c in cards]
    found = parallel_circles(*exact, K, 32.0, 30.0, covariances=[_covariance(c) for c in exact])
    rng = np.random.default_rng(24)
    names = ("separation", "separation_ratio", "d_c")
    samples: dict[str, list[float]] = {name: [] for name in names}
    for _ in range(300):
        trial = parallel_circles(*(_noisy(c, rng) for c in exact), K, 32.0, 30.0, sensitivities=False)
        for name in names:
            samples[name].append(trial.values[name].value)
    _assert_sigma_is_the_spread(found, samples, names)


def _shifted(conic: np.ndarray, bias_px: float, rng: np.random.Generator) -> np.ndarray:
    """``conic`` with its centre, semi-axes and turn moved at random by ``bias_px`` (the turn: as far at most)."""
    e = matrix_to_ellipse(conic)
    dx, dy, da, db, dt = rng.normal(0.0, bias_px, 5)
    return ellipse_to_matrix(Ellipse(e.cx + dx, e.cy + dy, e.a + da, e.b + db,
                                     e.theta + dt / max(e.a - e.b, bias_px)))


def test_own_fit_bias_sigma_is_the_monte_carlo_spread_of_each_conic_moved_alone() -> None:
    """fit_bias_px: each conic's centre, axes and turn off by that much at random, independently of the other."""
    cards = _face_cards(_view(_parallel_discs(84.0), 23))
    exact = [c.conics[0].image_conic for c in cards]
    tiny = [1e-6 * _covariance(c) for c in exact]  # scatter negligible, so that sigma is the bias's alone
    found = parallel_circles(*exact, K, 32.0, 30.0, covariances=tiny, fit_bias_px=0.1)
    rng = np.random.default_rng(26)
    names = ("separation", "separation_ratio", "d_c")
    samples: dict[str, list[float]] = {name: [] for name in names}
    for _ in range(300):
        trial = parallel_circles(*(_shifted(c, 0.1, rng) for c in exact), K, 32.0, 30.0, sensitivities=False)
        for name in names:
            samples[name].append(trial.values[name].value)
    _assert_sigma_is_the_spread(found, samples, names)


def test_own_fit_bias_and_blur_are_not_added_the_larger_counts() -> None:
    cards = _face_cards(_view(_parallel_discs(38.0), 27, slant_max_deg=60.0))
    exact = [c.conics[0].image_conic for c in cards]
    tiny = [1e-8 * _covariance(c) for c in exact]

    def sigma(**kwargs: float) -> dict[str, float]:
        found = parallel_circles(*exact, K, 32.0, 30.0, covariances=tiny, **kwargs)
        return {name: m.sigma for name, m in found.values.items()}

    scatter, blur, own = sigma(), sigma(blur_sigma_px=1.0), sigma(fit_bias_px=0.05)
    both = sigma(blur_sigma_px=1.0, fit_bias_px=0.05)
    for name in ("separation", "angle_deg", "d_c"):
        assert both[name] ** 2 == pytest.approx(max(blur[name], own[name]) ** 2, rel=1e-6, abs=1e-6 * scatter[name] ** 2)
        assert both[name] > scatter[name]
    # Nested circles: the blur moves both alike and their residual angle hardly; each conic's own bias does.
    assert own["angle_deg"] > blur["angle_deg"]


def test_a_fit_bias_that_is_not_a_finite_number_above_0_is_rejected() -> None:
    cards = _face_cards(_view(_parallel_discs(84.0), 23))
    exact = [c.conics[0].image_conic for c in cards]
    with pytest.raises(InputError, match="fit_bias_px must be a finite number >= 0"):
        parallel_circles(*exact, K, 32.0, 30.0, fit_bias_px=-0.1)
    with pytest.raises(InputError, match="fit_bias_px must be a finite number >= 0"):
        circle_pair_solutions(*exact, K, 32.0, 30.0, fit_bias_px=math.nan)


def test_label_sigma_is_the_monte_carlo_spread_of_noisy_conics() -> None:
    cards = _face_cards(_view(catalogue_item("wedge_60"), 25))
    views = [_label_view(card, tuple(_covariance(c.image_conic) for c in card.conics)) for card in cards]
    found = plane_angle(*views, K)
    rng = np.random.default_rng(26)
    # theta_u_deg is 90 degrees on this object, where the folded angle's spread is not its std.
    names = ("angle_deg", "d_c", "theta_n1_deg", "theta_n2_deg")
    samples: dict[str, list[float]] = {name: [] for name in names}
    for _ in range(100):
        noisy = []
        for view in views:
            images = tuple(_noisy(c, rng) for c in view.image_conics)
            noisy.append(LabelView(pose_from_conic_pair(K, view.model_conics, images).pose, images, view.model_conics))
        trial = plane_angle(*noisy, K, sensitivities=False)
        for name in names:
            samples[name].append(trial.values[name].value)
    _assert_sigma_is_the_spread(found, samples, names)


def _scaled_camera(factor: float) -> Intrinsics:
    k = K.copy()
    k[0, 0] *= factor
    k[1, 1] *= factor
    return Intrinsics(SCENE_INTRINSICS.width, SCENE_INTRINSICS.height, k)


# The images are taken by a camera whose focal length is 0.1 % shorter than K says: K's is 0.1 % too long.
ERROR_PERCENT = 0.1
TRUE_FOCAL = 1.0 / (1.0 + ERROR_PERCENT / 100.0)


def _assert_focal_rate_predicts(found: EuclideanMeasurement, truth: FacePairInvariants, length_scale: float) -> None:
    """``found`` solved with K from images of a camera TRUE_FOCAL times K's: its error is rate * ERROR_PERCENT."""
    for name, measured in found.values.items():
        if name not in truth.values:
            continue
        expected = truth.values[name] * (length_scale if name in ("d_c", "separation") else 1.0)
        error = measured.value - expected
        # To first order: the second-order terms are below 2 % of the change here, 5 % at a fold of an
        # acute angle (0 or 90 degrees, where the rate is a forward difference); the floor is rounding.
        fold = name.endswith("_deg") and min(abs(expected), abs(expected - 90.0)) < 1e-6
        floor = 1e-6 if name.endswith("_deg") else 1e-8 * max(abs(expected), 1e-3)
        assert error == pytest.approx(measured.focal_rate * ERROR_PERCENT, rel=0.05 if fold else 0.02, abs=floor), name


@pytest.mark.parametrize(("angle", "seed"), [(90.0, 31), (45.0, 32)])
def test_circle_focal_rate_predicts_the_error_of_a_focal_length_error(angle: float, seed: int) -> None:
    obj = _hinged_discs(angle)
    cards = _face_cards(_view(obj, seed, camera=_scaled_camera(TRUE_FOCAL)))
    truth = _truth_of(cards, 20.0)
    found = circle_pair_solutions(*(c.conics[0].image_conic for c in cards), K, 20.0)
    best = found[choose_solution(found, truth, {"angle_deg": 2.0})]
    assert abs(best.values["d_c"].value - truth.values["d_c"]) > 1e-5 * truth.values["d_c"]  # the error is real
    _assert_focal_rate_predicts(best, truth, 1.0)


def test_parallel_circles_focal_rate_predicts_the_error_of_a_focal_length_error() -> None:
    cards = _face_cards(_view(_parallel_discs(38.0), 33, camera=_scaled_camera(TRUE_FOCAL)))
    found = parallel_circles(*(c.conics[0].image_conic for c in cards), K, 32.0, 30.0)
    _assert_focal_rate_predicts(found, _truth_of(cards, 32.0, parallel=True), 1.0)


def test_label_focal_rate_predicts_the_error_of_a_focal_length_error() -> None:
    cards = _face_cards(_view(catalogue_item("wedge_60"), 34, camera=_scaled_camera(TRUE_FOCAL)))
    # The labels' poses solved afresh with the wrong K, as the recognizer would.
    found = plane_angle(*(_label_view(card) for card in cards), K)
    _assert_focal_rate_predicts(found, _truth_of(cards, None), 1e-3)


def test_without_sensitivities_sigma_and_focal_rate_are_nan() -> None:
    good, other = _two_circles()
    found = circle_pair_solutions(good, other, K, 20.0, covariances=(_covariance(good), _covariance(other)),
                                  sensitivities=False)
    assert all(math.isnan(v.sigma) and math.isnan(v.focal_rate) for m in found for v in m.values.values())
    again = circle_pair_solutions(good, other, K, 20.0)
    for a, b in zip(found, again):
        assert {n: v.value for n, v in a.values.items()} == {n: v.value for n, v in b.values.items()}


def test_the_batched_invariants_are_face_pair_invariants() -> None:
    rng = np.random.default_rng(41)
    for parallel in (False, True):
        planes = []
        for _ in range(50):
            n1, n2 = rng.normal(size=3), rng.normal(size=3)
            planes.append((euclidean._Plane(n1 / np.linalg.norm(n1), rng.normal(size=3)),
                           euclidean._Plane(n2 / np.linalg.norm(n2), rng.normal(size=3))))
        rows = euclidean._invariant_rows(planes, 0.7, parallel)
        for k, (a, b) in enumerate(planes):
            inv = face_pair_invariants(a.normal, a.centre, b.normal, b.centre, radius=0.7, parallel=parallel)
            assert set(rows) == set(inv.values)
            for name, value in inv.values.items():
                assert rows[name][k] == pytest.approx(value, rel=1e-12, abs=1e-12), name
    # A pair that could not be solved is NaN throughout.
    assert all(math.isnan(row[0]) for row in euclidean._invariant_rows([None], 0.7, False).values())


# --- detected conics -------------------------------------------------------------------------------------

SETTINGS = RenderSettings(supersampling=4, blur_sigma_px=1.0, noise_sigma=2.0)


def _detected(item: RigidObject, seed: int) -> tuple[list[CardTruth], list]:
    """The faces' truth, and per face the detected conics nearest each of its exact image conics."""
    placement = Placement(item, _pose(item, seed, 40.0))
    frame = render_frame(SCENE_INTRINSICS, [placement], SETTINGS, seed=seed)
    cards = _face_cards(frame.truth)
    detections = [c for c in detect_conics(frame.image, SCENE_INTRINSICS).conics if c.kind == "exact" and c.ellipse]
    found = []
    for card in cards:
        per_face = []
        for conic in card.conics:
            e = matrix_to_ellipse(conic.image_conic)
            near = min(detections, key=lambda d: math.hypot(d.ellipse.cx - e.cx, d.ellipse.cy - e.cy)
                       + abs(d.ellipse.a - e.a) + abs(d.ellipse.b - e.b))
            # The detection is this curve: centre and axes within a pixel.
            assert math.hypot(near.ellipse.cx - e.cx, near.ellipse.cy - e.cy) < 1.0
            assert abs(near.ellipse.a - e.a) < 1.0 and abs(near.ellipse.b - e.b) < 1.0
            per_face.append(near)
        found.append(per_face)
    return cards, found


@pytest.mark.parametrize(("angle", "seed"), [(90.0, 51), (45.0, 52), (0.0, 53)])
def test_detected_circles_give_the_angle_within_1_deg_and_d_c_within_1_percent(angle: float, seed: int) -> None:
    cards, found = _detected(_hinged_discs(angle), seed)
    truth = _truth_of(cards, 20.0)
    solutions = circle_pair_solutions(found[0][0].matrix, found[1][0].matrix, K, 20.0,
                                      covariances=(found[0][0].covariance, found[1][0].covariance))
    index = choose_solution(solutions, truth)
    assert index is not None
    best = solutions[index]
    assert best.values["angle_deg"].value == pytest.approx(angle, abs=1.0)
    assert best.values["d_c"].value == pytest.approx(truth.values["d_c"], rel=0.01)
    assert best.values["radius_ratio"].value == pytest.approx(truth.values["radius_ratio"], rel=0.01)
    assert all(0 < v.sigma < math.inf and math.isfinite(v.focal_rate) for v in best.values.values())


def test_detected_rings_of_circles_90_give_the_angle_within_1_deg_and_d_c_within_1_percent() -> None:
    cards, found = _detected(catalogue_item("circles_90"), 56)
    # The outer edges of the two rings: radii 24 and 22 mm.
    r1, r2 = (float(matrix_to_ellipse(c.conics[0].plane_conic).a) for c in cards)
    truth = _truth_of(cards, r1)
    solutions = circle_pair_solutions(found[0][0].matrix, found[1][0].matrix, K, r1, r2,
                                      covariances=(found[0][0].covariance, found[1][0].covariance))
    best = solutions[choose_solution(solutions, truth)]
    assert best.values["angle_deg"].value == pytest.approx(90.0, abs=1.0)
    assert best.values["d_c"].value == pytest.approx(truth.values["d_c"], rel=0.01)


@pytest.mark.parametrize("seed", [54, 55])
def test_detected_labels_give_the_angle_within_1_deg_and_d_c_within_1_percent(seed: int) -> None:
    cards, found = _detected(catalogue_item("wedge_60"), seed)
    views = []
    for card, detections in zip(cards, found):
        models = tuple(MM_TO_M @ c.plane_conic @ MM_TO_M for c in card.conics)
        images = tuple(d.matrix for d in detections)
        views.append(LabelView(pose_from_conic_pair(K, models, images).pose, images, models,
                               tuple(d.covariance for d in detections)))
    truth = _truth_of(cards, None)
    found_angle = plane_angle(*views, K)
    assert found_angle.values["angle_deg"].value == pytest.approx(60.0, abs=1.0)
    assert found_angle.values["d_c"].value == pytest.approx(truth.values["d_c"] * 1e-3, rel=0.01)
    # The measured normals are the faces' within a degree.
    for k, card in enumerate(cards):
        assert line_angle_deg(found_angle.normals[k], card.pose.R[:, 2]) < 1.0
    assert all(0 < v.sigma < math.inf for v in found_angle.values.values())
