"""Plane pose from a known pair of coplanar conics (pose.conic_pair, Forsyth et al. §IV)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _pose_scenes import MM, K, angle_deg, noisy_conic, random_pose

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse, sample_ellipse, transform_conic
from invariant_recognition.errors import CalibrationError, GeometryError, InputError
from invariant_recognition.pose import (
    PlanePose,
    homographies_from_conic_pair,
    homography_from_pose,
    pose_from_conic_pair,
    rotation_angle,
)
from invariant_recognition.pose._seeds import weak_perspective_seeds
from invariant_recognition.pose.backprojection import BackProjection, score_pose
from invariant_recognition.pose.circle import circle_frame, circle_poses

# Model pairs in millimetres, one per kind of intersection.
DISJOINT = (Ellipse(0, 0, 40, 25, 0.2), Ellipse(70, 10, 20, 15, 1.0))  # 4 complex points
NESTED = (Ellipse(0, 0, 40, 25, 0.0), Ellipse(5, 0, 20, 15, 0.3))  # 4 complex, one inside the other
CROSSING = (Ellipse(0, 0, 40, 25, 0.2), Ellipse(60, 10, 30, 18, 1.0))  # 2 real + 2 complex points
FOUR_POINTS = (Ellipse(0, 0, 40, 15, 0.0), Ellipse(5, 3, 15, 40, 0.1))  # 4 real points
PAIRS = {"disjoint": (DISJOINT, 4), "nested": (NESTED, 4), "crossing": (CROSSING, 2), "four-points": (FOUR_POINTS, 4)}


def _matrices(pair: tuple[Ellipse, Ellipse]) -> tuple[np.ndarray, np.ndarray]:
    return ellipse_to_matrix(pair[0]), ellipse_to_matrix(pair[1])


def _image(model: tuple[np.ndarray, ...], rot: np.ndarray, trans: np.ndarray) -> list[np.ndarray]:
    hom = homography_from_pose(K, rot, trans, scale=MM)
    return [transform_conic(c, hom) for c in model]


def _unit(h: np.ndarray) -> np.ndarray:
    h = h / np.linalg.norm(h)
    return -h if h[2, 2] < 0 else h


@pytest.mark.parametrize("name", list(PAIRS))
def test_every_pencil_homography_maps_both_conics(name: str) -> None:
    pair, count = PAIRS[name]
    model = _matrices(pair)
    rot, trans = random_pose(np.random.default_rng(10), max_slant_deg=50.0, distance=(0.3, 0.6))
    image = _image(model, rot, trans)
    found = homographies_from_conic_pair(model, image)
    assert len(found) == count
    for hom in found:
        for m, i in zip(model, image):
            mapped = transform_conic(m, hom)
            assert min(np.linalg.norm(mapped - i), np.linalg.norm(mapped + i)) < 1e-8
    truth = _unit(homography_from_pose(K, rot, trans, scale=MM))
    assert min(np.linalg.norm(_unit(h) - truth) for h in found) < 1e-9


@pytest.mark.parametrize("refine", [True, False], ids=["refined", "algebraic"])
@pytest.mark.parametrize("name", list(PAIRS))
def test_exact_conics_give_the_exact_pose(name: str, refine: bool) -> None:
    model = _matrices(PAIRS[name][0])
    rng = np.random.default_rng(11)
    for _ in range(15):
        rot, trans = random_pose(rng)  # slant 0-75 deg, 0.2-3 m
        solved = pose_from_conic_pair(K, model, _image(model, rot, trans), scale=MM, refine=refine)
        assert solved.recoverable == "full"
        assert math.degrees(rotation_angle(solved.pose.R, rot)) < 1e-6
        assert np.linalg.norm(solved.pose.t - trans) / np.linalg.norm(trans) < 1e-8
        truth = PlanePose.from_rt(rot, trans)
        assert solved.pose.slant_deg == pytest.approx(truth.slant_deg, abs=1e-6)
        assert solved.pose.distance == pytest.approx(truth.distance, rel=1e-8)
        assert solved.pose.residual < 1e-6  # pixels
        # The other members of the stabiliser do not explain the pair.
        assert all(alt.residual > 1e-3 for alt in solved.alternatives)
        np.testing.assert_allclose(
            _unit(solved.homography), _unit(homography_from_pose(K, rot, trans, scale=MM)), atol=1e-9
        )


@pytest.mark.parametrize(
    ("name", "median_deg", "max_deg"), [("disjoint", 0.2, 1.0), ("nested", 0.4, 2.0), ("crossing", 0.2, 1.0)]
)
def test_noisy_conics_give_the_pose_within_tolerance(name: str, median_deg: float, max_deg: float) -> None:
    # 0.2 px noise on 200 points per ellipse, slant <= 60 deg, 0.25-0.8 m.
    # Measured here: rotation medians 0.11 / 0.15 / 0.09 deg, maxima 0.33 /
    # 0.84 / 0.31 deg; translation medians 0.03-0.04 %, maxima < 0.12 %.
    model = _matrices(PAIRS[name][0])
    rng = np.random.default_rng(12)
    rot_err, t_err = [], []
    for _ in range(20):
        rot, trans = random_pose(rng, max_slant_deg=60.0, distance=(0.25, 0.8))
        image = [noisy_conic(c, 0.2, rng) for c in _image(model, rot, trans)]
        solved = pose_from_conic_pair(K, model, image, scale=MM)
        rot_err.append(math.degrees(rotation_angle(solved.pose.R, rot)))
        t_err.append(np.linalg.norm(solved.pose.t - trans) / np.linalg.norm(trans))
    assert np.median(rot_err) < median_deg
    assert max(rot_err) < max_deg
    assert np.median(t_err) < 0.002
    assert max(t_err) < 0.01


def test_hard_views_of_a_round_and_a_thin_ellipse_are_recovered() -> None:
    # A near-circle beside a thin ellipse (like catalogue label pair_05), far
    # and steep (slant >= 50 deg, 0.8-1.5 m), 0.3 px noise: the pencil's own
    # solutions are thrown up to 88 deg off here; the weak-perspective seeds
    # keep the worst case at 0.9 deg (measured).
    model = _matrices((Ellipse(-23, 0, 23, 22, math.radians(-15)), Ellipse(23, 0, 19, 8, math.radians(-15))))
    rng = np.random.default_rng(50)
    errors = []
    for _ in range(80):
        rot, trans = random_pose(rng, max_slant_deg=65.0, distance=(0.8, 1.5))
        if PlanePose.from_rt(rot, trans).slant_deg < 50.0:
            continue
        image = [noisy_conic(c, 0.3, rng) for c in _image(model, rot, trans)]
        solved = pose_from_conic_pair(K, model, image, scale=MM)
        errors.append(math.degrees(rotation_angle(solved.pose.R, rot)))
    assert len(errors) == 17
    assert max(errors) < 2.0


def test_weak_perspective_seeds_start_near_the_truth() -> None:
    model_mm = _matrices(DISJOINT)
    model = tuple(transform_conic(c, np.diag([MM, MM, 1.0])) for c in model_mm)
    rng = np.random.default_rng(51)
    for _ in range(20):
        rot, trans = random_pose(rng, max_slant_deg=65.0, distance=(0.4, 1.0))
        image_n = tuple(K.T @ c @ K for c in _image(model_mm, rot, trans))
        seeds = weak_perspective_seeds(model, image_n)
        assert len(seeds) == 4
        # The affine approximation of a 10 cm label at 0.4-1 m: within 2 deg and 2 %.
        best = min(seeds, key=lambda seed: rotation_angle(seed[0], rot))
        assert math.degrees(rotation_angle(best[0], rot)) < 2.0
        assert np.linalg.norm(best[1] - trans) / np.linalg.norm(trans) < 0.02


def test_edge_points_enter_the_score() -> None:
    model = _matrices(DISJOINT)
    rng = np.random.default_rng(13)
    rot, trans = random_pose(rng, max_slant_deg=50.0, distance=(0.3, 0.5))
    image = _image(model, rot, trans)
    edges = np.vstack([sample_ellipse(matrix_to_ellipse(c), 100) for c in image])
    exact = pose_from_conic_pair(K, model, image, scale=MM, edge_points=edges)
    assert exact.pose.residual < 1e-6
    # Edges moved 1 px down lie |n_y| px off the curve (n the unit normal):
    # their RMS is about 0.7 px, and the score is the mean of it and 0.
    moved = pose_from_conic_pair(K, model, image, scale=MM, edge_points=edges + np.array([0.0, 1.0]))
    assert 0.2 < moved.pose.residual < 0.5
    assert math.degrees(rotation_angle(moved.pose.R, rot)) < 1e-6


def test_mirror_symmetric_model_prefers_the_frame_facing_away() -> None:
    # Two circles on the X axis: the frame flipped about X fits as well.
    model = _matrices((Ellipse(0, 0, 20, 20, 0.0), Ellipse(60, 0, 10, 10, 0.0)))
    rng = np.random.default_rng(14)
    for _ in range(10):
        rot, trans = random_pose(rng, max_slant_deg=60.0, distance=(0.3, 1.0))
        solved = pose_from_conic_pair(K, model, _image(model, rot, trans), scale=MM)
        assert math.degrees(rotation_angle(solved.pose.R, rot)) < 1e-6
        mirrored = rot @ np.diag([1.0, -1.0, -1.0])
        assert min(math.degrees(rotation_angle(a.R, mirrored)) for a in solved.alternatives) < 1e-6


def test_concentric_circles_give_normal_centre_and_distance() -> None:
    model = _matrices((Ellipse(0, 0, 40, 40, 0.0), Ellipse(0, 0, 20, 20, 0.0)))
    rng = np.random.default_rng(15)
    for _ in range(15):
        rot, trans = random_pose(rng)
        solved = pose_from_conic_pair(K, model, _image(model, rot, trans), scale=MM)
        assert solved.recoverable == "concentric_circles"
        assert angle_deg(solved.pose.normal, rot[:, 2]) < 1e-6
        assert np.linalg.norm(solved.pose.t - trans) / np.linalg.norm(trans) < 1e-8
        # The spin about the normal is not observable: the circle convention.
        np.testing.assert_allclose(solved.pose.R, circle_frame(rot[:, 2]), atol=1e-8)


def test_concentric_circles_give_up_unpolished_only_above_the_limit() -> None:
    """``give_up_px``: a ring whose radius ratio is not the model's keeps its closed-form poses unpolished
    when they leave more than the limit, and is polished below it; a true ring is solved exactly either way."""
    model = _matrices((Ellipse(0, 0, 40, 40, 0.0), Ellipse(0, 0, 20, 20, 0.0)))
    wrong_ratio = _matrices((Ellipse(0, 0, 40, 40, 0.0), Ellipse(0, 0, 23, 23, 0.0)))
    rot, trans = random_pose(np.random.default_rng(18), max_slant_deg=40.0, distance=(0.3, 0.5))
    image = _image(wrong_ratio, rot, trans)
    polished = pose_from_conic_pair(K, model, image, scale=MM)
    kept = pose_from_conic_pair(K, model, image, scale=MM, give_up_px=0.5)
    metres = tuple(transform_conic(c, np.diag([MM, MM, 1.0])) for c in model)
    data = BackProjection.build(metres, image)
    unpolished = min(score_pose(data, K, p.R, p.t) for p in circle_poses(K, image[0], 40 * MM))
    assert unpolished > 0.5
    assert kept.pose.residual == pytest.approx(unpolished, rel=1e-12)  # returned as the closed form left them
    assert polished.pose.residual < unpolished - 0.1  # what the polishing would have gained (px)
    again = pose_from_conic_pair(K, model, image, scale=MM, give_up_px=unpolished * 1.01)
    assert again.pose.residual == pytest.approx(polished.pose.residual, rel=1e-9)  # below the limit: polished
    exact = pose_from_conic_pair(K, model, _image(model, rot, trans), scale=MM, give_up_px=0.5)
    assert exact.pose.residual < 1e-6
    assert np.linalg.norm(exact.pose.t - trans) / np.linalg.norm(trans) < 1e-8


def test_concentric_homothetic_ellipses_give_the_pose_up_to_a_half_turn() -> None:
    model = _matrices((Ellipse(0, 0, 40, 25, 0.3), Ellipse(0, 0, 20, 12.5, 0.3)))
    rng = np.random.default_rng(16)
    for _ in range(15):
        rot, trans = random_pose(rng)
        solved = pose_from_conic_pair(K, model, _image(model, rot, trans), scale=MM)
        assert solved.recoverable == "concentric_ellipses"
        candidates = (solved.pose, *solved.alternatives)
        assert len(candidates) == 2
        errors = sorted(math.degrees(rotation_angle(c.R, rot)) for c in candidates)
        assert errors[0] < 1e-6
        assert errors[1] == pytest.approx(180.0, abs=1e-6)  # the half turn about the normal
        for c in candidates:
            assert np.linalg.norm(c.t - trans) / np.linalg.norm(trans) < 1e-8


def test_concentric_ellipses_of_different_shape_take_the_general_route() -> None:
    model = _matrices((Ellipse(0, 0, 40, 25, 0.0), Ellipse(0, 0, 20, 18, 0.7)))
    rot, trans = random_pose(np.random.default_rng(17))
    solved = pose_from_conic_pair(K, model, _image(model, rot, trans), scale=MM)
    assert solved.recoverable == "full"
    candidates = (solved.pose, *solved.alternatives)
    # Both are centred at the origin: the half turn about Z is a symmetry.
    assert min(math.degrees(rotation_angle(c.R, rot)) for c in candidates) < 1e-6


def test_the_model_side_is_made_once_per_pair_and_bad_models_are_refused_every_time() -> None:
    from invariant_recognition.pose import conic_pair

    model = _matrices((Ellipse(0, 0, 40, 40, 0.0), Ellipse(0, 0, 20, 20, 0.0)))
    rot, trans = random_pose(np.random.default_rng(21))
    image = _image(model, rot, trans)
    first = pose_from_conic_pair(K, model, image, scale=MM)
    hits = conic_pair._model_side_of.cache_info().hits
    again = pose_from_conic_pair(K, [np.array(m) for m in model], image, scale=MM)  # equal matrices, new objects
    assert conic_pair._model_side_of.cache_info().hits == hits + 1
    np.testing.assert_array_equal(again.pose.R, first.pose.R)
    np.testing.assert_array_equal(again.pose.t, first.pose.t)
    side = conic_pair._model_side(model, MM)
    assert side.repeated and side.circle_radius == pytest.approx(40 * MM, rel=1e-12)
    assert not any(m.flags.writeable for m in (*side.model, side.t_model, *side.conditioned))
    # Errors are not kept: a singular model is refused on every call.
    bad = (np.diag([1.0, 1.0, 0.0]), model[1])
    for _ in range(2):
        with pytest.raises(GeometryError, match="singular"):
            pose_from_conic_pair(K, bad, image, scale=MM)


def test_a_candidate_the_screening_refinement_converged_is_not_refined_again() -> None:
    from invariant_recognition.pose import conic_pair

    model = _matrices(DISJOINT)
    rot, trans = random_pose(np.random.default_rng(22))
    image = _image(model, rot, trans)
    metres = tuple(transform_conic(c, np.diag([MM, MM, 1.0])) for c in model)
    data = BackProjection.build(metres, image)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(0.02), -math.sin(0.02)], [0.0, math.sin(0.02), math.cos(0.02)]])
    start = (score_pose(data, K, tilt @ rot, trans), tilt @ rot, trans)
    (kept,), kept_done = conic_pair._polish(data, K, [start], 20, "full", (3.0, 0.1), [True])
    assert kept[1] is start[1] and kept[2] is start[2] and kept_done == [True]  # settled: left as it is
    (polished,), done = conic_pair._polish(data, K, [start], 20, "full", (3.0, 0.1), [False])
    assert done == [True] and polished[0] < 1e-6  # refined to convergence at the truth
    (short,), short_done = conic_pair._polish(data, K, [start], 1, "full", (3.0, 0.1))
    assert short_done == [False] and short[0] < start[0]  # one step: better, not converged


def test_singular_conic_is_rejected() -> None:
    model = _matrices(DISJOINT)
    with pytest.raises(GeometryError, match="singular"):
        pose_from_conic_pair(K, (np.diag([1.0, 1.0, 0.0]), model[1]), model, scale=MM)


def test_identical_conics_are_rejected() -> None:
    model = _matrices(DISJOINT)
    rot, trans = random_pose(np.random.default_rng(18))
    image = _image(model, rot, trans)
    with pytest.raises(GeometryError, match="identical"):
        pose_from_conic_pair(K, model, (image[0], 3.0 * image[0]), scale=MM)


def test_conic_that_is_not_an_ellipse_is_rejected() -> None:
    model = _matrices(DISJOINT)
    hyperbola = np.diag([1.0, -1.0, -1.0])
    with pytest.raises(GeometryError, match="not a real ellipse"):
        pose_from_conic_pair(K, (hyperbola, model[1]), model, scale=MM)


def test_invalid_camera_matrix_is_rejected() -> None:
    model = _matrices(DISJOINT)
    with pytest.raises(CalibrationError, match="positive focal lengths"):
        pose_from_conic_pair(np.diag([0.0, 0.0, 1.0]), model, model, scale=MM)


def test_wrong_number_of_conics_is_rejected() -> None:
    model = _matrices(DISJOINT)
    with pytest.raises(GeometryError, match="must be a pair, got 3"):
        pose_from_conic_pair(K, (*model, model[0]), model, scale=MM)


def test_non_positive_scale_is_rejected() -> None:
    model = _matrices(DISJOINT)
    with pytest.raises(InputError, match="scale must be finite and positive"):
        pose_from_conic_pair(K, model, model, scale=-1.0)


def test_concentric_homothetic_model_has_no_projective_solution() -> None:
    model = _matrices((Ellipse(0, 0, 40, 40, 0.0), Ellipse(0, 0, 20, 20, 0.0)))
    with pytest.raises(GeometryError, match="repeated vertex"):
        homographies_from_conic_pair(model, model)


def test_pairs_of_different_kinds_are_rejected() -> None:
    # A crossing model (complex vertices) against a disjoint image pair (real ones).
    with pytest.raises(GeometryError, match="different kinds"):
        homographies_from_conic_pair(_matrices(CROSSING), _matrices(DISJOINT))


def test_pairs_of_different_kinds_fall_back_to_the_seeds_when_refining() -> None:
    # Ellipses 0.5 mm apart (four complex points, real vertices); moving the
    # second image ellipse a little makes them cross (a complex vertex pair).
    model = _matrices((Ellipse(0, 0, 30, 15, 0.0), Ellipse(45.5, 0, 15, 10, 0.0)))
    rot, trans = random_pose(np.random.default_rng(52), max_slant_deg=40.0, distance=(0.4, 0.6))
    image = _image(model, rot, trans)
    found = None
    for shrink in np.linspace(0.999, 0.97, 30):
        hom = homography_from_pose(K, rot, trans, scale=MM) @ np.diag([shrink, shrink, 1.0])
        moved = [image[0], transform_conic(model[1], hom)]
        try:
            homographies_from_conic_pair(model, moved)
        except GeometryError as error:
            if "different kinds" in str(error):
                found = moved
                break
    assert found is not None, "no perturbation changed the kind of the pencil"
    with pytest.raises(GeometryError, match="different kinds"):
        pose_from_conic_pair(K, model, found, scale=MM, refine=False)
    solved = pose_from_conic_pair(K, model, found, scale=MM)
    assert solved.recoverable == "full"
    # The moved ellipse fits no pose exactly: the fallback must still find a
    # pose that explains the pair at least as well as the true one does.
    model_m = tuple(transform_conic(c, np.diag([MM, MM, 1.0])) for c in model)
    at_truth = score_pose(BackProjection.build(model_m, found), K, rot, trans)
    assert solved.pose.residual <= at_truth
    assert math.degrees(rotation_angle(solved.pose.R, rot)) < 10.0


def test_ellipses_touching_once_are_not_taken_for_concentric() -> None:
    model = _matrices((Ellipse(0, 0, 30, 15, 0.0), Ellipse(45, 0, 15, 10, 0.0)))  # tangent at (30, 0)
    rot, trans = random_pose(np.random.default_rng(53), max_slant_deg=40.0, distance=(0.4, 0.6))
    solved = pose_from_conic_pair(K, model, _image(model, rot, trans), scale=MM)
    assert solved.recoverable == "full"
    assert math.degrees(rotation_angle(solved.pose.R, rot)) < 1e-3
