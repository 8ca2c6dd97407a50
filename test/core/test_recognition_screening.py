"""Tests of the verification budget (:class:`invariant_recognition.recognition.screening.PoseBudget`)."""

from __future__ import annotations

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
        assert not budget.spent(work)
    _record(budget, work, False)
    assert budget.spent(work)


def test_a_new_run_allows_further_failures_within_the_pose_solves_left() -> None:
    work = RecognitionCounts()
    budget = PoseBudget(RecognitionParams(max_failed_poses=1, max_pose_solves=3))
    _record(budget, work, False)
    assert budget.spent(work)
    budget.new_run()
    assert not budget.spent(work)
    _record(budget, work, True)
    _record(budget, work, True)
    assert budget.spent(work)  # the pose solves are spent, detections or not


def test_a_verification_without_a_pose_does_not_count_as_a_failure() -> None:
    work = RecognitionCounts()
    budget = PoseBudget(RecognitionParams(max_failed_poses=1))
    budget.count(False, False)
    assert not budget.spent(work)
