"""Recognition with verification on a rendered scene with exact ground truth.

One 640x480 frame (f = 600 px, clutter background, blur 1 px, noise 2 grey
levels) shows three cards: the catalogue labels ``pair_01`` and ``pair_05``
(two conics each) and ``triple``, a card with three ellipses (three conic
pairs: one instance, one detection).  The model base holds six catalogue
labels and ``triple`` with a relative invariant tolerance of 5 % (the
detector's fitted conics are biased by up to ~0.4 px on small, strongly
curved ellipses, which moves pair invariants by a few percent).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse, transform_conic
from invariant_recognition.errors import CalibrationError, InputError
from invariant_recognition.frame import FrameParams, describe, process_frame, recognize
from invariant_recognition.model_file import ModelSpec
from invariant_recognition.modelbase import ModelBase, model_from_spec
from invariant_recognition.modelbase.model import PairInvariants
from invariant_recognition.pose import homography_from_pose
from invariant_recognition.recognition import (
    RECOGNITION_STAGES,
    RecognitionCounts,
    RecognitionParams,
    pair_homographies,
    query_distance,
)
from invariant_recognition.recognition import candidates as candidates_module
from invariant_recognition.recognition import counts as counts_module
from invariant_recognition.recognition import hypothesis_verification as verification_module
from invariant_recognition.render import (
    Card,
    Placement,
    RenderSettings,
    catalogue_item,
    make_background,
    model_specs,
    pose_from_plane_angles,
    render_frame,
)
from invariant_recognition.render.shapes import Annulus, FilledEllipse

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
INTRINSICS = Intrinsics(640, 480, K)
TOLERANCE = 0.05
LABELS = ("pair_01", "pair_02", "pair_03", "pair_04", "pair_05", "pair_06")

TRIPLE = Card(
    "triple",
    100.0,
    100.0,
    (
        FilledEllipse(Ellipse(-22.0, -20.0, 16.0, 9.0, 0.3)),
        FilledEllipse(Ellipse(22.0, -18.0, 12.0, 10.0, -0.6)),
        FilledEllipse(Ellipse(0.0, 24.0, 20.0, 8.0, 1.2)),
    ),
)

# Pose tolerances against the renderer's exact pose (conic-pair pose from
# fitted conics at 0.5 m, slant 25-40 degrees).
SLANT_TOL_DEG = 1.5
POSITION_TOL = 0.02  # of the distance
NORMAL_TOL_DEG = 2.0


def _triple_spec() -> ModelSpec:
    return ModelSpec("triple", "mm", [ellipse_to_matrix(s.ellipse) for s in TRIPLE.shapes])


@pytest.fixture(scope="module")
def frame():
    placements = [
        Placement(catalogue_item("pair_01"), pose_from_plane_angles(35, 20, 10, np.array([-0.12, -0.07, 0.5]))),
        Placement(catalogue_item("pair_05"), pose_from_plane_angles(25, -120, 40, np.array([0.12, -0.08, 0.55]))),
        Placement(TRIPLE, pose_from_plane_angles(40, 60, -20, np.array([0.0, 0.1, 0.5]))),
    ]
    settings = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
    return render_frame(INTRINSICS, placements, settings, make_background("clutter", 3), seed=3)


def _base(path, specs) -> ModelBase:
    base = ModelBase.open(path, writable=True)
    base.add_many([model_from_spec(s, tolerance=TOLERANCE) for s in specs])
    return base


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    specs = [s for name in LABELS for s in model_specs(name)] + [_triple_spec()]
    with _base(tmp_path_factory.mktemp("mb") / "models.sqlite", specs) as b:
        yield b


@pytest.fixture(scope="module")
def calibrated(frame, base):
    return process_frame(frame.image, INTRINSICS, base)


@pytest.fixture(scope="module")
def uncalibrated(frame, base):
    return process_frame(frame.image, None, base)


@pytest.mark.parametrize("which", ["calibrated", "uncalibrated"])
def test_labels_exact_and_no_wrong_label(which, request, frame) -> None:
    result = request.getfixturevalue(which)
    assert sorted(d.label for d in result.detections) == sorted(c.label for c in frame.truth.cards)
    for det in result.detections:
        assert RecognitionParams().min_score <= det.score <= 1.0


@pytest.mark.parametrize("which", ["calibrated", "uncalibrated"])
def test_detections_explain_the_true_conics(which, request, frame) -> None:
    result = request.getfixturevalue(which)
    for det in result.detections:
        card = frame.truth.card(det.label)
        for image_index, model_index in zip(det.conics, det.model_conics):
            truth = card.conics[model_index].ellipse
            found = result.conics[image_index].ellipse
            assert math.hypot(found.cx - truth.cx, found.cy - truth.cy) < 1.0  # px


def test_three_conic_instance_is_one_detection(calibrated) -> None:
    [triple] = [d for d in calibrated.detections if d.label == "triple"]
    # All three model conics matched to three distinct image conics, all supported.
    assert triple.model_conics == (0, 1, 2)
    assert len(set(triple.conics)) == 3
    assert min(triple.supports) > 0.9
    # Its three conic pairs each index the model (the grouping had work to do).
    pairs = {frozenset(d.features) for d in calibrated.descriptors}
    assert sum(frozenset(p) in pairs for p in ((triple.conics[0], triple.conics[1]),
                                                 (triple.conics[0], triple.conics[2]),
                                                 (triple.conics[1], triple.conics[2]))) == 3


def test_calibrated_pose_matches_ground_truth(calibrated, frame) -> None:
    for det in calibrated.detections:
        truth = frame.truth.card(det.label).pose
        pose = det.pose
        assert pose is not None
        assert abs(pose.slant_deg - truth.slant_deg) < SLANT_TOL_DEG
        distance = float(np.linalg.norm(truth.t))
        assert np.linalg.norm(pose.t - truth.t) < POSITION_TOL * distance
        cos = abs(float(pose.R[:, 2] @ truth.R[:, 2]))
        assert math.degrees(math.acos(min(1.0, cos))) < NORMAL_TOL_DEG


def test_uncalibrated_gives_no_pose(uncalibrated) -> None:
    assert uncalibrated.detections
    assert all(d.pose is None and d.pose_alternatives == () for d in uncalibrated.detections)


def test_planted_false_match_is_rejected_by_verification(frame, tmp_path) -> None:
    # "planted" shares pair_05's two conics (so the image pair indexes it
    # exactly) but has a third conic that is nowhere in the scene.
    pair = model_specs("pair_05")[0].conics
    planted = ModelSpec("planted", "mm", [*pair, ellipse_to_matrix(Ellipse(0.0, 30.0, 10.0, 6.0, 0.0))])
    with _base(tmp_path / "planted.sqlite", [planted]) as base:
        result = process_frame(frame.image, None, base)
        assert result.detections == ()
        # Without the score threshold the collision shows: verification scored it low.
        loose = FrameParams(recognition=RecognitionParams(min_score=0.0))
        [det] = process_frame(frame.image, None, base, loose).detections
        assert det.label == "planted"
        assert det.supports[0] > 0.8 and det.supports[1] > 0.8 and det.supports[2] < 0.2
        assert det.score < RecognitionParams().min_score


def test_staged_entry_points_match_process_frame(calibrated, base, frame) -> None:
    descriptors = describe(calibrated.conics)
    assert [d.features for d in descriptors] == [d.features for d in calibrated.descriptors]
    staged = recognize(descriptors, calibrated.conics, base, INTRINSICS, calibrated.edgels)
    assert [(d.label, d.conics) for d in staged] == [(d.label, d.conics) for d in calibrated.detections]


def test_without_edgels_recognition_checks_the_detected_conics(calibrated, base) -> None:
    staged = recognize(calibrated.descriptors, calibrated.conics, base, INTRINSICS, None)
    assert sorted(d.label for d in staged) == sorted(d.label for d in calibrated.detections)
    assert all(d.score == 1.0 for d in staged)  # every model conic has a detected conic


def test_empty_model_base_gives_no_detections(frame, tmp_path) -> None:
    with ModelBase.open(tmp_path / "empty.sqlite", writable=True) as empty:
        result = process_frame(frame.image, INTRINSICS, empty)
    assert result.detections == ()
    assert len(result.descriptors) > 0


def test_nan_image_is_rejected(base) -> None:
    image = np.full((480, 640), 100.0)
    image[10, 20] = np.nan
    with pytest.raises(InputError, match="NaN"):
        process_frame(image, None, base)


def test_wrong_size_intrinsics_are_rejected(frame, base) -> None:
    small = Intrinsics(320, 240, K / np.array([[2.0], [2.0], [1.0]]))
    with pytest.raises(CalibrationError, match="320x240"):
        process_frame(frame.image, small, base)


def test_colour_image_is_rejected(base) -> None:
    with pytest.raises(InputError, match="grey image"):
        process_frame(np.zeros((48, 64, 3), np.uint8), None, base)


def test_descriptor_index_out_of_range_is_rejected(calibrated, base) -> None:
    bad = describe(calibrated.conics)[:1]
    with pytest.raises(InputError, match="do not index"):
        recognize(bad, calibrated.conics[:1], base)


def test_bad_parameters_are_rejected() -> None:
    with pytest.raises(InputError, match="min_score"):
        RecognitionParams(min_score=1.5)


def test_skipping_explained_hypotheses_changes_nothing_here(frame, base, calibrated) -> None:
    exhaustive = FrameParams(recognition=RecognitionParams(skip_explained=False))
    result = process_frame(frame.image, INTRINSICS, base, exhaustive)
    assert [(d.label, d.conics) for d in result.detections] == [(d.label, d.conics) for d in calibrated.detections]


def _ring_of_ratio_130_and_model_of_122() -> tuple[np.ndarray, ModelSpec]:
    """A rendered ring of edge radii 22 and 16.9 mm, and a model of concentric circles of 22 and 18 mm."""
    ring = Card("ring_130", 84.0, 84.0, (Annulus(Ellipse(0, 0, 22.0, 22.0, 0), Ellipse(0, 0, 16.9, 16.9, 0)),))
    model = ModelSpec("ring_122", "mm", [ellipse_to_matrix(Ellipse(0, 0, r, r, 0)) for r in (22.0, 18.0)])
    placement = Placement(ring, pose_from_plane_angles(30, 20, 0, np.array([0.0, 0.0, 0.4])))
    image = render_frame(INTRINSICS, [placement], RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0),
                         make_background("clutter", 5), seed=5).image
    return image, model


def test_ring_of_another_radius_ratio_is_rejected_by_the_pose_residual(tmp_path) -> None:
    # A ring whose edge circles have the radius ratio 22 / 16.9 = 1.30 seen
    # by a model of concentric circles of ratio 22 / 18 = 1.22: the pair
    # invariants (near 3 for any concentric pair) are 1.2 % apart, inside
    # the 5 % tolerance, and the projected model edges stay within ~0.5 px
    # of the image edges; no rigid view makes the ratio 1.30 from 1.22.
    image, model = _ring_of_ratio_130_and_model_of_122()
    with _base(tmp_path / "ring.sqlite", [model]) as base:
        assert process_frame(image, INTRINSICS, base).detections == ()
        loose = FrameParams(recognition=RecognitionParams(max_pose_residual_px=math.inf))
        loosely = process_frame(image, INTRINSICS, base, loose).detections
        assert loosely  # without the residual gate the ring passes every other check ...
        for det in loosely:
            assert det.label == "ring_122" and det.score >= RecognitionParams().min_score
            # ... and no rigid view comes near it.
            assert det.pose.residual > 2 * RecognitionParams().max_pose_residual_px


def test_non_positive_pose_residual_limit_is_rejected() -> None:
    with pytest.raises(InputError, match="max_pose_residual_px"):
        RecognitionParams(max_pose_residual_px=0.0)


def test_views_outside_the_working_range_are_dropped(frame, base, calibrated) -> None:
    # The cards' origins are 0.51-0.57 m from the camera.
    ranges = {label: float(np.linalg.norm(frame.truth.card(label).pose.t)) for label in ("pair_01", "pair_05", "triple")}
    assert all(0.5 < r < 0.6 for r in ranges.values())
    inside = FrameParams(recognition=RecognitionParams(range_m=(0.45, 0.65)))
    kept = process_frame(frame.image, INTRINSICS, base, inside).detections
    assert [(d.label, d.conics) for d in kept] == [(d.label, d.conics) for d in calibrated.detections]
    nearer = FrameParams(recognition=RecognitionParams(range_m=(0.1, 0.45)))
    assert process_frame(frame.image, INTRINSICS, base, nearer).detections == ()


def test_empty_working_range_is_rejected() -> None:
    with pytest.raises(InputError, match="range_m"):
        RecognitionParams(range_m=(0.8, 0.8))


def test_give_up_limit_below_the_accept_limit_is_rejected() -> None:
    with pytest.raises(InputError, match="fast_pose_give_up_px"):
        RecognitionParams(fast_pose_give_up_px=0.05)


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_unpolished_give_up_limit_must_be_positive(value: float) -> None:
    with pytest.raises(InputError, match="unpolished_give_up_px"):
        RecognitionParams(unpolished_give_up_px=value)


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_closed_form_give_up_limit_must_be_positive(value: float) -> None:
    with pytest.raises(InputError, match="closed_form_give_up_px"):
        RecognitionParams(closed_form_give_up_px=value)


def test_a_fast_pose_beyond_the_give_up_limit_is_final(monkeypatch) -> None:
    """Calibrated, a pair whose fast poses leave more than ``fast_pose_give_up_px`` is not handed to the full
    solver: its fast poses are the result (and fail the residual limit); under a wider give-up they are."""
    from invariant_recognition.recognition.hypotheses import Hypothesis, Match

    # pair_05 seen at 0.5 m, slant 40 degrees, its second ellipse drawn 8 % larger than the model's: the
    # fast poses leave 0.64 px (between the accept limit and a give-up of 1.5 px).
    pose = pose_from_plane_angles(40, 30, 15, np.array([0.03, -0.02, 0.5]))
    model = model_from_spec(model_specs("pair_05")[0], tolerance=TOLERANCE)
    H = homography_from_pose(K, pose.R, pose.t, 1e-3)
    second = matrix_to_ellipse(model.conics[1])
    grown = ellipse_to_matrix(Ellipse(second.cx, second.cy, 1.08 * second.a, 1.08 * second.b, second.theta))
    image = [transform_conic(model.conics[0], H), transform_conic(grown, H)]
    match = Match(0, "pair_05", (0, 1), (0, 1), 0.5, (0.0, 0.0))
    hyp = Hypothesis(0, "pair_05", match.correspondences, (match,))
    solutions = pair_homographies(tuple(model.conics), tuple(image))
    calls = []
    real = verification_module.pose_from_conic_pair
    monkeypatch.setattr(verification_module, "pose_from_conic_pair", lambda *a, **k: calls.append(1) or real(*a, **k))
    params = RecognitionParams()
    shipped = verification_module.rigid_poses(hyp, model, image, K, params, solutions, None)
    assert calls == []
    fast = shipped[0][0].residual
    assert params.fast_pose_give_up_px < fast < 1.5 and fast > params.max_pose_residual_px
    wide = verification_module.rigid_poses(hyp, model, image, K, replace(params, fast_pose_give_up_px=1.5), solutions, None)
    assert calls == [1]
    assert wide[0][0].residual > params.max_pose_residual_px  # the full solver does not bring it under the limit


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_alternative_residual_limit_must_be_positive(value: float) -> None:
    with pytest.raises(InputError, match="alternative_residual_px"):
        RecognitionParams(alternative_residual_px=value)


@pytest.mark.parametrize("calibrated_camera", [True, False])
def test_pose_candidates_far_from_rigid_are_not_verified(frame, base, monkeypatch, calibrated_camera) -> None:
    """The pair's other homographies made rigid (pixels off) are neither the pose nor an alternative: the same
    detections without verifying them, and fewer conics checked against the edges."""
    checked = []
    real = candidates_module.conic_edge_supports

    def counting(conics, *args, **kwargs):
        checked.append(len(conics))
        return real(conics, *args, **kwargs)

    monkeypatch.setattr(candidates_module, "conic_edge_supports", counting)
    camera = INTRINSICS if calibrated_camera else None
    every = FrameParams(recognition=replace(FrameParams().recognition, alternative_residual_px=1e9))
    all_checked = process_frame(frame.image, camera, base, every)
    n_all, checked[:] = sum(checked), []
    plausible = process_frame(frame.image, camera, base)
    assert sum(checked) < n_all
    assert [d.label for d in plausible.detections] == [d.label for d in all_checked.detections]
    for got, want in zip(plausible.detections, all_checked.detections):
        assert got.score == want.score and got.conics == want.conics
        assert len(got.pose_alternatives) == len(want.pose_alternatives)
        if want.pose is not None:
            np.testing.assert_array_equal(got.pose.R, want.pose.R)


def test_ring_of_another_radius_ratio_is_rejected_without_calibration_too(tmp_path) -> None:
    # As above, labels only: the pose at the self-calibrated focal length
    # leaves the same kind of residual.
    image, model = _ring_of_ratio_130_and_model_of_122()
    with _base(tmp_path / "ring.sqlite", [model]) as base:
        assert process_frame(image, None, base).detections == ()
        loose = FrameParams(recognition=RecognitionParams(max_self_calibrated_residual_px=math.inf))
        loosely = process_frame(image, None, base, loose).detections
        assert loosely and all(d.label == "ring_122" and d.score >= RecognitionParams().min_score for d in loosely)


# --- per-query tolerances (propagated sigmas of the descriptors) -------------

ENTRY = PairInvariants(0, 1, 4.0, -2.0, 0.2, 0.1)


def test_query_distance_without_sigmas_is_the_model_distance() -> None:
    params = RecognitionParams()
    d = query_distance(ENTRY, (4.3, -2.1), (math.nan, math.nan), False, params)
    assert d == pytest.approx(math.hypot(0.3 / 0.2, 0.1 / 0.1), rel=1e-12)
    # Swapped: the query's first conic is the model's second.
    assert query_distance(ENTRY, (-2.1, 4.3), (math.nan, math.nan), True, params) == pytest.approx(d, rel=1e-12)


def test_query_distance_narrows_to_the_floor_for_a_precise_pair() -> None:
    params = RecognitionParams(query_sigma_scale=3.0, model_tolerance_floor=0.5)
    # sigma_q = 1e-6: tolerance -> 0.5 sigma_m, distance doubles.
    d = query_distance(ENTRY, (4.3, -2.1), (1e-6, 1e-6), False, params)
    assert d == pytest.approx(2 * math.hypot(0.3 / 0.2, 0.1 / 0.1), rel=1e-6)
    # A large sigma_q gives back the model's window, never a wider one.
    wide = query_distance(ENTRY, (4.3, -2.1), (10.0, 10.0), False, params)
    assert wide == pytest.approx(math.hypot(0.3 / 0.2, 0.1 / 0.1), rel=1e-12)
    # In between: sqrt((0.5 sigma_m)^2 + (3 sigma_q)^2) per invariant.
    mid = query_distance(ENTRY, (4.3, -2.1), (0.04, 0.01), False, params)
    assert mid == pytest.approx(math.hypot(0.3 / math.hypot(0.1, 0.12), 0.1 / math.hypot(0.05, 0.03)), rel=1e-12)
    # Scale 0 switches it off.
    off = RecognitionParams(query_sigma_scale=0.0)
    assert query_distance(ENTRY, (4.3, -2.1), (1e-6, 1e-6), False, off) == pytest.approx(wide, rel=1e-12)


def test_a_well_measured_pair_is_held_to_its_own_window(frame, base, calibrated) -> None:
    # pair_01's true descriptor moved 2.5 model sigmas along I1: inside the
    # model's window (3), outside the per-query one when the pair's own
    # sigma is tiny (2.5 / 0.5 = 5 floor tolerances).
    [det] = [d for d in calibrated.detections if d.label == "pair_01"]
    entry = base.get("pair_01").pairs[0]
    [desc] = [d for d in calibrated.descriptors if set(d.features) == set(det.conics)]
    model_pair = det.model_conics if desc.features == det.conics else det.model_conics[::-1]
    first = 0 if model_pair[0] == entry.i else 1  # the descriptor's value that is the model's I1
    values = list(desc.values)
    values[first] = entry.i1 + 2.5 * entry.sigma1
    values[1 - first] = entry.i2
    values[2:] = [values[0] + values[1], values[0] * values[1]]

    def found(sigmas):
        moved = replace(desc, values=tuple(values), sigmas=sigmas)
        others = [d for d in calibrated.descriptors if d is not desc]
        dets = recognize([moved, *others], calibrated.conics, base, INTRINSICS, calibrated.edgels)
        return any(d.label == "pair_01" for d in dets)

    assert found((math.nan,) * 4)
    assert not found((1e-9,) * 4)


def test_bad_per_query_parameters_are_rejected() -> None:
    with pytest.raises(InputError, match="query_sigma_scale"):
        RecognitionParams(query_sigma_scale=-1.0)
    with pytest.raises(InputError, match="model_tolerance_floor"):
        RecognitionParams(model_tolerance_floor=0.0)


def test_too_few_screen_samples_are_rejected() -> None:
    with pytest.raises(InputError, match="screen_max_samples must be at least 3"):
        RecognitionParams(screen_max_samples=2)


def test_process_frame_counts_its_work(calibrated) -> None:
    counts = calibrated.counts
    assert counts.descriptors == len(calibrated.descriptors)
    assert counts.matches >= counts.hypotheses >= counts.verified >= len(calibrated.detections)
    assert counts.pose_solves >= len(calibrated.detections)  # every detection of a metric model was posed


def test_process_frame_times_every_recognition_stage_once(calibrated) -> None:
    seconds = calibrated.counts.seconds
    assert set(seconds) == set(RECOGNITION_STAGES)  # the frame has descriptors, so every stage ran
    assert all(value >= 0 for value in seconds.values())
    # Each second is counted in one stage only: together they are at most what recognition took.
    assert sum(seconds.values()) <= calibrated.timings["recognize"] + 1e-6


def test_a_nested_stage_is_counted_in_itself_not_in_the_enclosing_one(monkeypatch) -> None:
    ticks = iter([10.0, 11.0, 13.5, 20.0])  # outer opens, inner opens, inner closes, outer closes
    monkeypatch.setattr(counts_module.time, "perf_counter", lambda: next(ticks))
    counts = RecognitionCounts()
    with counts.timing("verification"):
        with counts.timing("pose"):
            pass
    assert counts.seconds == {"pose": 2.5, "verification": 7.5}
    total = RecognitionCounts(seconds={"pose": 1.0})
    total.add(counts)
    assert total.seconds == {"pose": 3.5, "verification": 7.5}


def test_a_rigid_true_pair_ranked_late_by_lookup_distance_still_gets_a_place(tmp_path) -> None:
    # Still-class frame 37 of seed 3 against the 28 catalogue and layout labels: pair_11 (slant 63 degrees)
    # is looked up at 2.3 per-query tolerances, behind about a hundred clutter hypotheses of the 32 places,
    # but its pair is a near-rigid view; it is found, with its pose, with calibration and without.
    from invariant_recognition.render import MODEL_BASE_15, MODEL_BASE_LAYOUTS
    from invariant_recognition.render.scene_classes import SCENE_INTRINSICS, scene_class

    frame = scene_class("still").render(3, 37)
    truth = frame.truth.card("pair_11")
    with ModelBase.open(tmp_path / "m.sqlite", writable=True) as base:
        base.add_many([model_from_spec(s, tolerance=0.1) for n in (*MODEL_BASE_15, *MODEL_BASE_LAYOUTS)
                       for s in model_specs(n)])
        calibrated = {d.label: d for d in process_frame(frame.image, SCENE_INTRINSICS, base).detections}
        uncalibrated = {d.label for d in process_frame(frame.image, None, base).detections}
    present = {c.label for c in frame.truth.cards}
    assert "pair_11" in calibrated and "pair_11" in uncalibrated
    assert set(calibrated) <= present and uncalibrated <= present
    assert calibrated["pair_11"].pose.slant_deg == pytest.approx(truth.pose.slant_deg, abs=1.0)


class _CountingSource:
    """A model base that records the hits per descriptor each lookup asks for."""

    def __init__(self, base: ModelBase) -> None:
        self._base = base
        self.asked: list[int | None] = []

    def lookup(self, invariants, kind="I", max_distance=3.0, max_hits=None):
        self.asked.append(max_hits)
        return self._base.lookup(invariants, kind, max_distance, max_hits=max_hits)

    def get(self, key):
        return self._base.get(key)


def test_lookups_ask_for_max_hits_and_a_cap_keeps_the_nearest(calibrated, base) -> None:
    source = _CountingSource(base)
    found = recognize(calibrated.descriptors, calibrated.conics, source, INTRINSICS, calibrated.edgels)
    assert source.asked == [RecognitionParams().max_hits]
    assert [(d.label, d.conics) for d in found] == [(d.label, d.conics) for d in calibrated.detections]
    # One hit per descriptor: the nearest model pair of each image pair, which for these labels is theirs.
    one = recognize(calibrated.descriptors, calibrated.conics, source, INTRINSICS, calibrated.edgels,
                    RecognitionParams(max_hits=1))
    assert source.asked[-1] == 1
    assert {d.label for d in one} <= {d.label for d in calibrated.detections}


@pytest.mark.parametrize("field, value, reason", [
    ("max_hits", 0, "max_hits must be a positive integer"),
    ("max_hits", True, "max_hits must be a positive integer"),
    ("matches_per_model", 0, "matches_per_model must be a positive integer"),
    ("max_failed_poses", 0, "max_failed_poses must be at least 1"),
])
def test_bad_budgets_are_rejected(field: str, value, reason: str) -> None:
    with pytest.raises(InputError, match=reason):
        RecognitionParams(**{field: value})


def test_a_model_keeps_only_its_nearest_matches() -> None:
    from invariant_recognition.recognition.hypotheses import Match
    from invariant_recognition.recognition.matching import nearest_per_model

    matches = [Match(m, "x", (k, k + 1), (0, 1), d, (3.0, 4.0)) for k, (m, d) in
               enumerate([(1, 0.9), (1, 0.1), (2, 2.5), (1, 0.5), (2, 0.3)])]
    kept = nearest_per_model(matches, 2)
    assert [(m.model_id, m.distance) for m in kept] == [(1, 0.1), (2, 2.5), (1, 0.5), (2, 0.3)]
    assert nearest_per_model(matches, 3) == matches


@pytest.mark.parametrize("value", [0.0, -1.0, float("nan")])
def test_rigidity_error_limit_must_be_positive(value: float) -> None:
    with pytest.raises(InputError, match="max_rigidity_error_px"):
        RecognitionParams(max_rigidity_error_px=value)


def _screened_view(stretch: float):
    """pair_05 seen face-on at 0.5 m through ``K [stretch r1, r2, t]`` (``stretch`` 1: a rigid view), screened
    against its own exact image conics; with the thinner image conic's semi-minor axis (px)."""
    from invariant_recognition.recognition.candidates import Screened, candidates_of, score_all
    from invariant_recognition.recognition.hypotheses import Hypothesis, Match
    from invariant_recognition.recognition.screening import non_rigidity

    model = model_from_spec(model_specs("pair_05")[0], tolerance=TOLERANCE)
    H = homography_from_pose(K, np.eye(3), np.array([0.01, -0.02, 0.5]), 1e-3) @ np.diag([stretch, 1.0, 1.0])
    image = [transform_conic(c, H) for c in model.conics]
    match = Match(0, "pair_05", (0, 1), (0, 1), 0.1, (0.0, 0.0))
    hyp = Hypothesis(0, "pair_05", match.correspondences, (match,))
    solutions = pair_homographies(tuple(model.conics), tuple(image))
    params = RecognitionParams()
    projective = score_all(candidates_of(model, solutions), model, image, INTRINSICS, None, params)
    screened = Screened(hyp, model, projective, solutions, non_rigidity([solutions], INTRINSICS)[0])
    minor = min(min(matrix_to_ellipse(c).a, matrix_to_ellipse(c).b) for c in image)
    return screened, np.array([min(matrix_to_ellipse(c).a, matrix_to_ellipse(c).b) for c in image]), minor


def test_rigidity_error_is_the_non_rigidity_in_pixels_of_the_thinner_conic() -> None:
    """A face-on view stretched 2x along one plane axis has non-rigidity (2 - 1) / (2 + 1) = 1/3 exactly
    (the singular values of the first two columns of K^-1 H); its rigidity error is that times the thinner
    image conic's semi-minor axis, and a rigid view's is 0."""
    from invariant_recognition.recognition.screening import rigidity_error_px

    params = RecognitionParams()
    rigid, minors, _ = _screened_view(1.0)
    assert max(item.score for item in rigid.projective) >= params.projective_min_score
    assert rigidity_error_px(rigid, minors, params) < 1e-6
    stretched, minors, thinnest = _screened_view(2.0)
    assert stretched.non_rigidity == pytest.approx(1 / 3, abs=1e-6)
    assert max(item.score for item in stretched.projective) >= params.projective_min_score
    assert rigidity_error_px(stretched, minors, params) == pytest.approx(thinnest / 3, rel=1e-6)
    assert thinnest / 3 > params.max_rigidity_error_px  # such a view is rejected without a pose


def test_no_rigidity_error_where_no_pose_would_be_solved() -> None:
    """Below the projective screen's limit, or for a model that is not metric, verification solves no pose:
    the rigidity error is 0 there, so the hypothesis does not count against the failed poses."""
    from invariant_recognition.recognition.screening import rigidity_error_px

    params = RecognitionParams()
    stretched, minors, _ = _screened_view(2.0)
    weak = stretched._replace(projective=[item._replace(score=0.4) for item in stretched.projective])
    assert rigidity_error_px(weak, minors, params) == 0.0
    image_frame = stretched._replace(model=replace(stretched.model, frame="image"))
    assert not image_frame.model.is_metric
    assert rigidity_error_px(image_frame, minors, params) == 0.0


def test_the_rigidity_error_limit_changes_no_detection_here(frame, base, calibrated) -> None:
    """The fixture's true labels are rigid views of conics several pixels wide: without the limit the same
    detections, with at least as many poses solved."""
    unlimited = FrameParams(recognition=RecognitionParams(max_rigidity_error_px=math.inf))
    result = process_frame(frame.image, INTRINSICS, base, unlimited)
    assert [(d.label, d.conics) for d in result.detections] == [(d.label, d.conics) for d in calibrated.detections]
    assert result.counts.pose_solves >= calibrated.counts.pose_solves


def _frame_queue_arguments(frame, base, intrinsics, monkeypatch) -> tuple:
    """The arguments (without ``passed_over``) the recognizer builds the frame's :class:`ScreenQueue` from."""
    return _image_queue_arguments(frame.image, base, intrinsics, monkeypatch)


def _image_queue_arguments(image, base, intrinsics, monkeypatch) -> tuple:
    """:func:`_frame_queue_arguments` of a grey image."""
    from invariant_recognition.recognition import recognizer as recognizer_module

    made: list[tuple] = []

    class Recording(recognizer_module.ScreenQueue):
        def __init__(self, *args, **kwargs) -> None:
            made.append(args[:7])
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(recognizer_module, "ScreenQueue", Recording)
    process_frame(image, intrinsics, base)
    monkeypatch.undo()
    (arguments,) = made
    return arguments


def _screened_hypotheses(monkeypatch) -> list:
    """The hypotheses the screen scores from now on, appended to the list returned, in order."""
    from invariant_recognition.recognition import screening as screening_module

    scored: list = []
    score_groups = screening_module.score_groups

    def recording(groups, *args, **kwargs):
        scored.extend(model for _, model in groups)
        return score_groups(groups, *args, **kwargs)

    monkeypatch.setattr(screening_module, "score_groups", recording)
    return scored


@pytest.mark.parametrize("intrinsics", [INTRINSICS, None], ids=["calibrated", "uncalibrated"])
def test_hypotheses_passed_over_are_not_screened_and_keep_their_place_in_everything(
        frame, base, intrinsics, monkeypatch) -> None:
    from invariant_recognition.recognition.screening import ScreenQueue

    arguments = _frame_queue_arguments(frame, base, intrinsics, monkeypatch)
    proposed = arguments[0]
    assert len(proposed) >= 4
    full = [item.hypothesis for item in ScreenQueue(*arguments).everything()]
    passed = {id(item.hypothesis) for item in proposed[1::2]}  # every other hypothesis, as the queue holds them
    scored = _screened_hypotheses(monkeypatch)
    queue = ScreenQueue(*arguments, lambda hyp: id(hyp) in passed)
    yielded = [item.hypothesis for item in queue]
    assert yielded == [hyp for hyp in full if id(hyp) not in passed]
    assert len(scored) == len(proposed) - len(passed)  # the passed over were never screened
    assert [item.hypothesis for item in queue.everything()] == full
    assert len(scored) == len(proposed)  # until everything() asked for them


@pytest.fixture(scope="module")
def catalogue_base(tmp_path_factory):
    """The 28 catalogue and layout labels at the shipped 10 % tolerance."""
    from invariant_recognition.render import MODEL_BASE_15, MODEL_BASE_LAYOUTS

    with ModelBase.open(tmp_path_factory.mktemp("catalogue") / "m.sqlite", writable=True) as models:
        models.add_many([model_from_spec(s, tolerance=0.1) for n in (*MODEL_BASE_15, *MODEL_BASE_LAYOUTS)
                         for s in model_specs(n)])
        yield models


def test_passing_over_explained_hypotheses_screens_fewer_and_changes_no_detection(catalogue_base,
                                                                                  monkeypatch) -> None:
    # Still-class frame 37 of seed 3 (three labels, a hundred clutter hypotheses): once its labels are
    # accepted, hypotheses on their conics come up and are skipped.
    from invariant_recognition.recognition import recognizer as recognizer_module
    from invariant_recognition.render.scene_classes import SCENE_INTRINSICS, scene_class

    image = scene_class("still").render(3, 37).image
    scored = _screened_hypotheses(monkeypatch)
    result = process_frame(image, SCENE_INTRINSICS, catalogue_base)
    passing_over = len(scored)

    class Exhaustive(recognizer_module.ScreenQueue):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args[:7])  # no hypothesis passed over

    monkeypatch.setattr(recognizer_module, "ScreenQueue", Exhaustive)
    scored.clear()
    exhaustive = process_frame(image, SCENE_INTRINSICS, catalogue_base)
    assert passing_over < len(scored)
    assert len(result.detections) >= 2
    assert [(d.label, d.conics, d.score) for d in result.detections] == \
        [(d.label, d.conics, d.score) for d in exhaustive.detections]


def _cluttered_queue_arguments(catalogue_base, monkeypatch) -> tuple:
    """The ScreenQueue arguments (without ``passed_over``) of a cluttered frame with hypotheses of both kinds:
    one of the bench's label scenes with about a hundred clutter conics drawn behind its cards."""
    from invariant_recognition.render import MODEL_BASE_15, MODEL_BASE_LAYOUTS, ClutterBackground, still_placements
    from invariant_recognition.render.scene_classes import SCENE_INTRINSICS

    items = [catalogue_item(n) for n in (*MODEL_BASE_15, *MODEL_BASE_LAYOUTS)]
    placements = still_placements(items, SCENE_INTRINSICS, np.random.default_rng([7, 1]), (1, 3), 65.0, (0.35, 0.7))
    background = ClutterBackground(seed=700022, ellipses=50, lines=0, blobs=0, ellipse_size=(0.008, 0.03))
    image = render_frame(SCENE_INTRINSICS, placements,
                         RenderSettings(supersampling=4, blur_sigma_px=1.0, noise_sigma=2.0), background,
                         seed=700022).image
    return _image_queue_arguments(image, catalogue_base, SCENE_INTRINSICS, monkeypatch)


@pytest.mark.parametrize("rests", [
    {False: range(2, 5), True: range(0, 0)},  # one kind rests for a while, then resumes
    {False: range(0, 0), True: range(1, 3)},
    {False: range(1, 3), True: range(4, 6)},  # each in turn
    {False: range(2, 10**6), True: range(0, 0)},  # one rests for good
])
def test_a_resting_kind_is_skipped_where_the_order_passes_it_as_the_full_order_would(
        catalogue_base, monkeypatch, rests) -> None:
    """``suspended``: the hypotheses of a resting kind are not yielded, those the order passes meanwhile are
    skipped, and the kind resumes where the order has reached: the same sequence as the full order with the
    resting kind's hypotheses skipped, at the same state (here, a function of how many were taken)."""
    from invariant_recognition.recognition.screening import ScreenQueue, undetermined

    arguments = _cluttered_queue_arguments(catalogue_base, monkeypatch)
    full = ScreenQueue(*arguments).everything()
    kinds = [undetermined(item.solutions) for item in full]
    assert sum(kinds) >= 3 and len(kinds) - sum(kinds) >= 3  # both kinds, each several times

    def resting(kind: bool, taken: int) -> bool:
        return taken in rests[kind]

    expected = []
    for item, kind in zip(full, kinds):
        if not resting(kind, len(expected)):
            expected.append(item.hypothesis)
    taken: list = []
    queue = ScreenQueue(*arguments, None, lambda kind: resting(kind, len(taken)))
    for item in queue:
        taken.append(item.hypothesis)
    assert taken == expected
    assert len(expected) < len(full)  # some were skipped
    assert [item.hypothesis for item in queue.everything()] == [item.hypothesis for item in full]


def test_a_resting_kind_is_not_screened(catalogue_base, monkeypatch) -> None:
    """While a kind rests for good, none of its hypotheses is screened."""
    from invariant_recognition.recognition.screening import ScreenQueue, undetermined

    arguments = _cluttered_queue_arguments(catalogue_base, monkeypatch)
    scored = _screened_hypotheses(monkeypatch)
    proposed = arguments[0]
    yielded = [item.hypothesis for item in ScreenQueue(*arguments, None, lambda kind: not kind)]
    concentric = sum(undetermined(item.solutions) for item in proposed)
    assert 0 < len(yielded) <= concentric
    assert len(scored) <= concentric < len(proposed)


def test_the_screen_scores_only_a_metric_models_near_rigid_homographies() -> None:
    """A slanted view of the three-conic model through a rigid camera: of its pair's homographies, the screen
    keeps with calibration those within max_non_rigidity of a rigid view, the true view among them (the same
    matrix up to scale); without calibration all, and of a two-conic model the one."""
    from invariant_recognition.recognition.candidates import candidates_of
    from invariant_recognition.recognition.hypotheses import Hypothesis, Match
    from invariant_recognition.recognition.rigid import non_rigidities
    from invariant_recognition.recognition.screening import screen_candidates

    params = RecognitionParams()
    triple = model_from_spec(_triple_spec(), tolerance=TOLERANCE)
    pair = model_from_spec(model_specs("pair_05")[0], tolerance=TOLERANCE)
    R = pose_from_plane_angles(40, 30, 15, np.array([0.02, -0.01, 0.5])).R
    H = homography_from_pose(K, R, np.array([0.02, -0.01, 0.5]), 1e-3)
    H /= np.linalg.norm(H)
    with_models, best = [], []
    for model in (triple, pair):
        image = [transform_conic(c, H) for c in model.conics[:2]]
        match = Match(0, model.label, (0, 1), (0, 1), 0.1, (0.0, 0.0))
        with_models.append((Hypothesis(0, model.label, match.correspondences, (match,)), model))
        best.append(pair_homographies(tuple(model.conics[:2]), tuple(image)))
    assert len(best[0]) == 4
    everything = screen_candidates(with_models, best, None, params)
    assert [len(c) for c in everything] == [4, 1]
    assert [[c.H for c in cands] for cands in everything] == \
        [[c.H for c in candidates_of(model, sols)] for (_, model), sols in zip(with_models, best)]
    kept, two = screen_candidates(with_models, best, INTRINSICS, params)
    values = non_rigidities([s.H for s in best[0]], K)
    assert len(kept) == int(np.sum(values <= params.max_non_rigidity)) < 4
    assert len(two) == 1
    assert min(min(np.linalg.norm(c.H - s * H) for s in (1, -1)) for c in kept) < 1e-6
    assert all(non_rigidities([c.H], K)[0] <= params.max_non_rigidity for c in kept)
