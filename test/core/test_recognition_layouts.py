"""Recognition of labels beyond conic pairs: elliptical rings, nested rings, disks and rings mixed.

Rendered views (exact ground truth) of the layout labels of
``invariant_recognition.render.layouts`` are recognised against a model base
of every two-conic label of the benchmark and every layout, at the shipped
defaults; concentric homothetic pairs (ratio-only evidence) must neither
flood the hypotheses nor make a wrong label.
"""

from __future__ import annotations

from dataclasses import replace

import tempfile
from pathlib import Path

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse
from invariant_recognition.detection.detector import DetectorParams
from invariant_recognition.errors import InputError
from invariant_recognition.frame import FrameParams, process_frame
from invariant_recognition.modelbase import ModelBase, model_from_spec
from invariant_recognition.recognition import RecognitionParams
from invariant_recognition.recognition.hypothesis_verification import _focal_restarts
from invariant_recognition.render import MODEL_BASE_15, MODEL_BASE_LAYOUTS, RenderSettings, model_specs, render_frame
from invariant_recognition.render.cards import Card
from invariant_recognition.render.catalogue import catalogue_item
from invariant_recognition.render.camera_pose import pose_from_plane_angles
from invariant_recognition.render.scene import Placement
from invariant_recognition.render.scene_classes import scene_class
from invariant_recognition.render.shapes import Annulus

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
INTRINSICS = Intrinsics(640, 480, K)
SETTINGS = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
#: Pose tolerances against the renderer's exact pose: slant (degrees) and origin position (fraction of range).
SLANT_TOL_DEG = 1.0
POSITION_TOL = 0.01

#: One label of each layout kind, with two views (slant, tilt, spin degrees; distance m).
VIEWS = [
    ("ellipse_ring_01", (35.0, 20.0, 10.0, 0.45)),  # one elliptical ring: concentric pose path
    ("annulus_disk_01", (25.0, -60.0, 40.0, 0.42)),
    ("annulus_disk_02", (50.0, 120.0, -20.0, 0.45)),
    ("two_rings_01", (40.0, 10.0, 100.0, 0.45)),
    ("two_rings_02", (20.0, 200.0, 0.0, 0.42)),
    ("nested_01", (45.0, -30.0, 0.0, 0.40)),  # three nested ellipses, every pair concentric
    ("nested_02", (30.0, 80.0, 30.0, 0.40)),  # four
    ("nested_disk_01", (35.0, 150.0, 60.0, 0.42)),
    ("mixed_01", (45.0, -100.0, 15.0, 0.42)),
    ("mixed_03", (30.0, 45.0, -40.0, 0.45)),  # eight conics
    ("concentric_01", (40.0, 0.0, 0.0, 0.40)),  # concentric circles: as before
    ("ring_01", (50.0, 90.0, 0.0, 0.40)),
]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    path = tmp_path_factory.mktemp("layouts") / "models.sqlite"
    with ModelBase.open(path, writable=True) as store:
        store.add_many([model_from_spec(s) for name in (*MODEL_BASE_15, *MODEL_BASE_LAYOUTS) for s in model_specs(name)])
    opened = ModelBase.open(path)
    yield opened
    opened.close()


def _pose(slant: float, tilt: float, spin: float, distance: float, pixel: tuple[float, float] = (320.0, 240.0)):
    ray = np.linalg.solve(K, np.array([pixel[0], pixel[1], 1.0]))
    return pose_from_plane_angles(slant, tilt, spin, distance * ray / np.linalg.norm(ray))


@pytest.mark.parametrize("name, view", VIEWS, ids=[name for name, _ in VIEWS])
def test_each_layout_kind_is_recognised_with_its_pose(base, name: str, view: tuple[float, ...]) -> None:
    pose = _pose(*view)
    frame = render_frame(INTRINSICS, [Placement(catalogue_item(name), pose)], SETTINGS, seed=3)
    result = process_frame(frame.image, INTRINSICS, base, FrameParams())
    assert [d.label for d in result.detections] == [name]
    (det,) = result.detections
    truth = frame.truth.cards[0].pose
    assert abs(det.pose.slant_deg - truth.slant_deg) < SLANT_TOL_DEG
    assert np.linalg.norm(det.pose.t - truth.t) < POSITION_TOL * np.linalg.norm(truth.t)
    # Every conic of the label is explained (the rings' conics too, though they fix no homography).
    assert len(det.conics) == len(catalogue_item(name).model_conics())


def _same_ratio_rings(scale: float) -> list[Placement]:
    """Twelve cards each carrying one elliptical annulus of inner/outer ``scale``, in a 4 x 3 grid.

    The rings (semi-major axis 12 mm, about 12 px at 0.6 m) lie 160 px apart, beyond the descriptor's
    pair reach of each other: the frame's only conic pairs are the rings' own concentric ones.
    """
    ring = Annulus(Ellipse(0, 0, 12.0, 7.0, 0.4), Ellipse(0, 0, 12.0 * scale, 7.0 * scale, 0.4))
    rng = np.random.default_rng(5)
    placements = []
    for k in range(12):
        card = Card(f"ring_clutter_{k}", 30.0, 24.0, (ring,))
        pixel = (80.0 + 160.0 * (k % 4), 80.0 + 160.0 * (k // 4))
        placements.append(Placement(card, _pose(rng.uniform(0, 40), rng.uniform(-180, 180), rng.uniform(0, 360), 0.6,
                                                pixel)))
    return placements


#: Labels whose every pair is concentric (verified through their ratios, as concentric circles always were).
ONLY_CONCENTRIC = ("concentric_01", "ring_01", "ellipse_ring_01", "nested_01", "nested_02")


def test_rings_of_a_models_ratio_do_not_flood_verification(base, tmp_path) -> None:
    # Twelve rings of annulus_disk_01's ratio (0.51) without its disk: each ring pair hits the concentric
    # entries of that model and of every other of about that ratio, but a ratio alone fixes no homography
    # of a model that has other conics: no hypothesis is made of them, none verified, none posed.
    names = [n for n in (*MODEL_BASE_15, *MODEL_BASE_LAYOUTS) if n not in ONLY_CONCENTRIC]
    with ModelBase.open(tmp_path / "models.sqlite", writable=True) as others:
        others.add_many([model_from_spec(s) for name in names for s in model_specs(name)])
        frame = render_frame(INTRINSICS, _same_ratio_rings(0.51), SETTINGS, seed=4)
        result = process_frame(frame.image, INTRINSICS, others, FrameParams())
    assert result.detections == ()
    assert len(result.descriptors) >= 10  # the rings' own pairs
    assert result.counts.matches >= 10 * len(result.descriptors)  # each hits many models' ratios
    assert (result.counts.hypotheses, result.counts.verified, result.counts.pose_solves) == (0, 0, 0)
    # With the labels that are rings alone, each ring is verified at most once per such label of its ratio.
    flooded = process_frame(frame.image, INTRINSICS, base, FrameParams())
    assert flooded.detections == ()
    assert flooded.counts.pose_solves <= len(flooded.descriptors) * len(ONLY_CONCENTRIC)


def test_rings_of_the_same_ratio_beside_the_label_give_no_wrong_label(base) -> None:
    rings = _same_ratio_rings(0.51)
    label = Placement(catalogue_item("annulus_disk_01"), _pose(30.0, 40.0, 20.0, 0.5, (330.0, 250.0)))
    keep = [p for k, p in enumerate(rings) if k not in (2, 3, 8, 9)]  # clear of the label
    frame = render_frame(INTRINSICS, [*keep, label], SETTINGS, seed=5)
    result = process_frame(frame.image, INTRINSICS, base, FrameParams())
    assert [d.label for d in result.detections] == ["annulus_disk_01"]
    truth = next(c for c in frame.truth.cards if c.label == "annulus_disk_01").pose
    assert abs(result.detections[0].pose.slant_deg - truth.slant_deg) < SLANT_TOL_DEG
    # The label is posed once; each clutter ring at most once per two-conic label that is a ring alone.
    two_conic_rings = sum(1 for n in ONLY_CONCENTRIC if len(catalogue_item(n).model_conics()) == 2)
    assert result.counts.pose_solves <= 1 + two_conic_rings * len(keep)


#: The budget tests need hypotheses that are posed and fail: the rings' thin bands as fitted
#: without the band correction (edges pushed apart, ratios off) give them.
_RINGS_AS_FITTED_UNCORRECTED = FrameParams(detector=DetectorParams(narrow_band_correction=False))


def test_the_frames_pose_budget_bounds_verification(base) -> None:
    # The ring clutter of the full base is posed for the labels that are rings alone; a budget of 3
    # stops there, and the label beside the rings (verified first: its projective score is the best) is still found.
    rings = [p for k, p in enumerate(_same_ratio_rings(0.51)) if k not in (5, 6)]
    label = Placement(catalogue_item("annulus_disk_02"), _pose(20.0, 0.0, 0.0, 0.55, (320.0, 240.0)))
    frame = render_frame(INTRINSICS, [*rings, label], SETTINGS, seed=6)
    free = process_frame(frame.image, INTRINSICS, base, replace(
        _RINGS_AS_FITTED_UNCORRECTED, recognition=RecognitionParams(max_failed_poses=1000)))
    assert free.counts.pose_solves > 3
    params = replace(_RINGS_AS_FITTED_UNCORRECTED,
                     recognition=RecognitionParams(max_pose_solves=3, max_failed_poses=1000))
    bounded = process_frame(frame.image, INTRINSICS, base, params)
    assert bounded.counts.pose_solves == 3
    assert [d.label for d in bounded.detections] == [d.label for d in free.detections] == ["annulus_disk_02"]


def test_a_pose_budget_below_one_is_rejected() -> None:
    with pytest.raises(InputError, match="max_pose_solves must be at least 1"):
        RecognitionParams(max_pose_solves=0)


def test_the_failed_pose_budget_bounds_the_poses_that_give_no_detection(base) -> None:
    # The same ring clutter: its poses fail; with a budget of one failure the label (verified first) is still found.
    rings = [p for k, p in enumerate(_same_ratio_rings(0.51)) if k not in (5, 6)]
    label = Placement(catalogue_item("annulus_disk_02"), _pose(20.0, 0.0, 0.0, 0.55, (320.0, 240.0)))
    frame = render_frame(INTRINSICS, [*rings, label], SETTINGS, seed=6)
    free = process_frame(frame.image, INTRINSICS, base, replace(
        _RINGS_AS_FITTED_UNCORRECTED, recognition=RecognitionParams(max_failed_poses=1000, max_pose_solves=1000)))
    assert free.counts.pose_solves - len(free.detections) > 1
    bounded = process_frame(frame.image, INTRINSICS, base, replace(
        _RINGS_AS_FITTED_UNCORRECTED, recognition=RecognitionParams(max_failed_poses=1, max_pose_solves=1000)))
    assert bounded.counts.pose_solves - len(bounded.detections) == 1
    assert [d.label for d in bounded.detections] == [d.label for d in free.detections] == ["annulus_disk_02"]


@pytest.mark.parametrize("index, label", [(1, "nested_01"), (13, "two_rings_01")])
def test_uncalibrated_layouts_are_found_when_the_first_focal_guess_is_poor(index: int, label: str) -> None:
    # Views of the layouts scene class (seed 3) whose best pair's projective homographies put the most rigid
    # focal length at the end of the range (the ellipses are thin or far apart for their size): the
    # self-calibrated pose from there stalls above the residual limit, the restarts from inside the range
    # reach the view.  Without calibration the frame's labels are those found with it, the one above included.
    cls = scene_class("layouts")
    frame = cls.render(3, index)
    with tempfile.TemporaryDirectory() as tmp, ModelBase.open(Path(tmp) / "models.sqlite", writable=True) as store:
        store.add_many([model_from_spec(s) for name in cls.labels for s in model_specs(name)])
        calibrated = process_frame(frame.image, INTRINSICS, store, FrameParams())
        uncalibrated = process_frame(frame.image, None, store, FrameParams())
    present = {c.label for c in frame.truth.cards}
    assert label in present
    assert sorted(d.label for d in uncalibrated.detections) == sorted(d.label for d in calibrated.detections)
    assert label in {d.label for d in uncalibrated.detections}
    assert {d.label for d in uncalibrated.detections} <= present


def test_focal_restarts_lie_inside_the_range_evenly_in_log_f_nearest_the_first_guess_first() -> None:
    lo, hi = 192.0, 3200.0
    starts = _focal_restarts(lo, (lo, hi))
    assert all(lo < f < hi for f in starts)
    assert starts == sorted(starts)  # from the lower end of the range, nearest is lowest
    logs = np.log([lo, *starts, hi])
    assert np.allclose(np.diff(logs), np.diff(logs)[0])  # evenly spaced, the ends excluded
    middle = starts[1]
    around = _focal_restarts(middle, (lo, hi))
    assert middle not in around and len(around) == len(starts) - 1  # the first guess is not tried again
    assert all(abs(np.log(a / middle)) <= abs(np.log(b / middle)) for a, b in zip(around, around[1:]))


@pytest.mark.parametrize("seed, index, label", [(5, 3, "nested_02"), (5, 17, "nested_02"), (5, 22, "mixed_03"),
                                               (5, 12, "mixed_02")])
def test_layouts_whose_first_pair_gives_no_rigid_view_are_found(seed: int, index: int, label: str) -> None:
    # Views of the layouts scene class: nested_02 nearly face-on (slant 14-16 degrees), whose concentric pairs'
    # projective homography is one member of their family (its pose decides, not that homography); mixed_03 at 57 degrees, whose best pair's projective homographies
    # are poor starting points for its pose while its next pair's pose is a close rigid view.  Without
    # calibration, the best pairs of mixed_03 there and of mixed_02 at 29 degrees are as rigid at a focal
    # length that puts their labels' other conics off their edges: the focal restarts find the camera's.
    cls = scene_class("layouts")
    frame = cls.render(seed, index)
    with tempfile.TemporaryDirectory() as tmp, ModelBase.open(Path(tmp) / "models.sqlite", writable=True) as store:
        store.add_many([model_from_spec(s) for name in cls.labels for s in model_specs(name)])
        results = {"calibrated": process_frame(frame.image, INTRINSICS, store, FrameParams()),
                   "uncalibrated": process_frame(frame.image, None, store, FrameParams())}
    present = {c.label for c in frame.truth.cards}
    for result in results.values():
        assert label in {d.label for d in result.detections}
        assert {d.label for d in result.detections} <= present
    det = next(d for d in results["calibrated"].detections if d.label == label)
    truth = next(c for c in frame.truth.cards if c.label == label).pose
    assert abs(det.pose.slant_deg - truth.slant_deg) < SLANT_TOL_DEG
    assert np.linalg.norm(det.pose.t - truth.t) < POSITION_TOL * np.linalg.norm(truth.t)


def test_rings_of_the_clutter_failing_first_leave_the_budget_to_labels_of_a_full_view(base) -> None:
    # A wide-angle view (f = 380 px) of the layouts scene class, seed 11, frame 5: three ring_01 hypotheses
    # (clutter ring pairs of its ratio, screen score about 1, rigidity not judged) come first in the order
    # and fail; mixed_03 (eight conics matched) and two_rings_01 follow.  Their failures end the run of the
    # concentric kind only, so both labels are verified and found with their poses.
    wide = Intrinsics(640, 480, np.array([[380.0, 0.0, 320.0], [0.0, 380.0, 240.0], [0.0, 0.0, 1.0]]))
    frame = scene_class("layouts").render(11, 5, wide)
    result = process_frame(frame.image, wide, base, FrameParams())
    found = {d.label: d for d in result.detections}
    assert set(found) == {"mixed_03", "two_rings_01"}  # ellipse_ring_01's inner ellipse (b 0.8 px) is unresolved
    # The labels are 60-90 px across here, their thinnest ellipses 2.7-3 px: the pose within 2 degrees of slant
    # and 2 % of range (the tolerances above are for labels twice that size).
    for card in frame.truth.cards:
        if card.label in found:
            assert abs(found[card.label].pose.slant_deg - card.pose.slant_deg) < 2.0
            assert np.linalg.norm(found[card.label].pose.t - card.pose.t) < 0.02 * np.linalg.norm(card.pose.t)
