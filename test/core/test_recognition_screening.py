"""Tests of the verification budget (:class:`invariant_recognition.recognition.screening.PoseBudget`)."""

from __future__ import annotations

import numpy as np

from invariant_recognition.recognition import RecognitionParams
from invariant_recognition.recognition.counts import RecognitionCounts
from invariant_recognition.recognition.screening import PoseBudget


def _record(budget: PoseBudget, work: RecognitionCounts, accepted: bool) -> None:
    work.pose_solves += 1
    budget.count(True, accepted)


def test_the_budget_ends_after_a_run_of_failures_not_after_failures_between_detections() -> None:
    work = RecognitionCounts()
    budget = PoseBudget(RecognitionParams(max_failed_poses=2, max_pose_solves=100))
    for accepted in (False, True, False, True, False):  # three failures, none two in a row
        _record(budget, work, accepted)
        assert not budget.spent(work, False)
    _record(budget, work, False)
    assert budget.spent(work, False)


def test_a_new_run_allows_further_failures_within_the_pose_solves_left() -> None:
    work = RecognitionCounts()
    budget = PoseBudget(RecognitionParams(max_failed_poses=1, max_pose_solves=3))
    _record(budget, work, False)
    assert budget.spent(work, False)
    budget.new_run()
    assert not budget.spent(work, False)
    _record(budget, work, True)
    _record(budget, work, True)
    assert budget.spent(work)  # the pose solves are spent, detections or not


def test_a_verification_without_a_pose_does_not_count_as_a_failure() -> None:
    work = RecognitionCounts()
    budget = PoseBudget(RecognitionParams(max_failed_poses=1))
    budget.count(False, False)
    assert not budget.spent(work, False)


def test_a_run_of_failures_ends_only_its_own_kind_of_hypothesis() -> None:
    # Rings of the clutter (hypotheses whose best pair is concentric, undetermined) failing in a row leave the
    # hypotheses a full view supports their own run, and the other way round; a detection restarts both.
    work = RecognitionCounts()
    budget = PoseBudget(RecognitionParams(max_failed_poses=2, max_pose_solves=100))
    for _ in range(2):
        work.pose_solves += 1
        budget.count(True, False, undetermined=True)
    assert budget.spent(work, True) and not budget.spent(work, False) and not budget.spent(work)
    work.pose_solves += 1
    budget.count(True, False, undetermined=False)
    assert not budget.spent(work, False)
    _record(budget, work, True)
    assert not budget.spent(work, True) and not budget.spent(work, False)
    for kind in (True, True, False, False):
        work.pose_solves += 1
        budget.count(True, False, undetermined=kind)
    assert budget.spent(work, True) and budget.spent(work, False) and budget.spent(work)


def test_a_pair_is_undetermined_when_its_homographies_are_one_of_a_family() -> None:
    from invariant_recognition.conic import Ellipse, ellipse_to_matrix, transform_conic
    from invariant_recognition.recognition.projective import pair_homographies
    from invariant_recognition.recognition.screening import undetermined

    H = np.array([[8.0, 0.5, 320.0], [0.3, 7.0, 240.0], [0.001, 0.002, 1.0]])
    ring = [ellipse_to_matrix(Ellipse(0.0, 0.0, 40.0 * s, 27.0 * s, 0.5)) for s in (1.0, 0.6)]
    apart = [ellipse_to_matrix(Ellipse(0.0, 0.0, 40.0, 25.0, 0.2)), ellipse_to_matrix(Ellipse(70, 10, 20, 15, 1.0))]
    for pair, expected in ((ring, True), (apart, False)):
        solutions = pair_homographies((pair[0], pair[1]), tuple(transform_conic(m, H) for m in pair))
        assert undetermined(solutions) is expected
    assert undetermined([]) is False
