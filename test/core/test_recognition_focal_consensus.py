"""Uncalibrated recognition: the labels of one frame share one focal length.

Frames of the recognition benchmark's scenes (15 catalogue labels at 10 %
tolerance, 1-3 labels a frame, clutter, blur 1 px, noise 2 grey levels,
f = 600 px, the detector not told the blur), each fixed by its seed and
index, in which clutter mimics a label rigidly at a focal length of its
own: recognised without calibration, they give exactly the labels in the
frame with the consensus, and a wrong one without it.  The consensus must
not cost true labels: over a fixed run of frames the uncalibrated labels
are checked against the renderer's ground truth.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.errors import InputError
from invariant_recognition.frame import FrameParams, process_frame
from invariant_recognition.modelbase import ModelBase, model_from_spec
from invariant_recognition.recognition import RecognitionParams
from invariant_recognition.render import (
    MODEL_BASE_15, RenderSettings, make_background, model_specs, render_frame, still_scenes,
)

INTRINSICS = Intrinsics(640, 480, np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]))
SETTINGS = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
TOLERANCE = 0.1
PARAMS = FrameParams()
#: Without the consensus, and without the band check that also rejects this clutter (one edge of a ring).
WITHOUT = replace(PARAMS, recognition=replace(PARAMS.recognition, focal_consensus=False,
                                              verification=replace(PARAMS.recognition.verification, band_partners=False)))
#: Recall of the uncalibrated pass over RECALL_FRAMES frames of seed 23: at least this (labels in the frames).
RECALL_FRAMES = 40
MIN_RECALL = 0.97


def _frame(seed: int, index: int):
    placements = still_scenes(list(MODEL_BASE_15), INTRINSICS, index + 1, seed, per_frame=(1, 3),
                              slant_max_deg=65.0, distance_m=(0.35, 0.7))[index]
    return render_frame(INTRINSICS, placements, SETTINGS, make_background("clutter", seed * 100003 + index),
                        seed=index, index=index)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    path = tmp_path_factory.mktemp("mb") / "models.sqlite"
    with ModelBase.open(path, writable=True) as b:
        b.add_many([model_from_spec(s, tolerance=TOLERANCE) for name in MODEL_BASE_15 for s in model_specs(name)])
        yield b


# (seed, frame index, the wrong label without the consensus): a clutter pair taken for pair_10 beside a true
# ring_01 (self-calibrated at about half the true focal length).
CASES = ((3, 131, "pair_10"),)


@pytest.mark.parametrize(("seed", "index", "wrong"), CASES)
def test_clutter_inconsistent_with_the_frame_focal_length_is_no_label(base, seed, index, wrong) -> None:
    frame = _frame(seed, index)
    present = {card.label for card in frame.truth.cards}
    assert wrong not in present
    without = {d.label for d in process_frame(frame.image, None, base, WITHOUT).detections}
    assert wrong in without  # the case is real: the free focal length lets the clutter through
    found = [d.label for d in process_frame(frame.image, None, base, PARAMS).detections]
    assert sorted(found) == sorted(present)


@pytest.mark.slow
def test_the_consensus_keeps_the_true_labels(base) -> None:
    labels = found = wrong = 0
    for index in range(RECALL_FRAMES):
        frame = _frame(23, index)
        present = {card.label for card in frame.truth.cards}
        got = [d.label for d in process_frame(frame.image, None, base, PARAMS).detections]
        labels += len(present)
        found += len(present & set(got))
        wrong += sum(1 for label in got if label not in present) + len(got) - len(set(got))
    assert wrong == 0
    assert found / labels >= MIN_RECALL


@pytest.mark.parametrize("value", [0.99, float("inf"), float("nan")])
def test_consensus_ratio_must_be_a_finite_factor_of_at_least_one(value: float) -> None:
    with pytest.raises(InputError, match="focal_consensus_ratio"):
        RecognitionParams(focal_consensus_ratio=value)


@pytest.mark.parametrize("value", [0.0, -0.1, float("nan")])
def test_consensus_floor_must_be_positive(value: float) -> None:
    with pytest.raises(InputError, match="focal_consensus_floor_px"):
        RecognitionParams(focal_consensus_floor_px=value)


@pytest.mark.parametrize(("seed", "index", "wrong"), CASES)
def test_the_band_check_alone_rejects_clutter_taking_one_edge_of_a_ring_for_a_disk(base, seed, index, wrong) -> None:
    frame = _frame(seed, index)
    present = {card.label for card in frame.truth.cards}
    band_only = replace(PARAMS, recognition=replace(PARAMS.recognition, focal_consensus=False))
    found = [d.label for d in process_frame(frame.image, None, base, band_only).detections]
    assert sorted(found) == sorted(present)
