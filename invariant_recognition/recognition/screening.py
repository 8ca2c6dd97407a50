"""Which hypotheses of a frame are verified, and in what order.

The shortlist's places go to the hypotheses nearest a rigid view
(:func:`rigid_places`); those are screened by the cheap projective edge test
as the verification order reaches them (:class:`ScreenQueue`), and posed
until the frame's budget is spent (:class:`PoseBudget`).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterator
from dataclasses import replace

import numpy as np

from ..camera import Intrinsics
from ..detection.edges import Edgels
from ..modelbase.model import Model
from .candidates import Candidate, Proposal, Screened, candidates_of, score_groups
from .counts import RecognitionCounts
from .focal import grid_non_rigidities
from .hypotheses import Hypothesis
from .params import RecognitionParams
from .projective import PairHomography
from .rigid import non_rigidities

__all__ = ["RIGIDITY_SHORTLIST", "PoseBudget", "ScreenQueue", "rigid_places", "non_rigidity", "rigidity_error_px",
           "screen_candidates", "undetermined"]

#: With calibration, the rigidity check ahead of the ``max_hypotheses`` cap looks at this many times as many
#: hypotheses (each model's strongest, model by model in turn), so a frame's cost does not grow with all of its
#: weak hypotheses.
RIGIDITY_SHORTLIST = 4

#: Hypotheses screened together (one pass over the edgels) as the verification order reaches them.
_SCREEN_BATCH = 8

#: Weight of a hypothesis' lookup distance (tolerance units) in its verification order, against its projective
#: score less its non-rigidity (both fractions).
_DISTANCE_WEIGHT = 0.3


class PoseBudget:
    """A frame's verification budget: ``max_pose_solves`` pose solves, and none of a kind of hypothesis once
    ``max_failed_poses`` of that kind in a row since the last detection gave none.

    A frame's labels come first in verification order, so a run of failures says the order has reached the
    clutter; a failure between two labels does not end it.  The two kinds (:func:`undetermined`) are hypotheses
    whose best pair fixes the view and those whose best pair is concentric: a ring fixes the view only up to a
    rotation, so its screen score and rigidity say little and rings of the clutter come early in the order;
    their failures end only their own run, not that of the hypotheses a full view supports.
    """

    def __init__(self, params: RecognitionParams) -> None:
        self._params = params
        self.failed = {False: 0, True: 0}  # failures since the last detection, by kind (undetermined or not)

    def spent(self, work: RecognitionCounts, undetermined: bool | None = None) -> bool:
        """True when no further hypothesis of the kind ``undetermined`` may be posed, or with None of any kind
        (``work``: what the frame has done)."""
        if work.pose_solves >= self._params.max_pose_solves:
            return True
        runs = self.failed.values() if undetermined is None else (self.failed[undetermined],)
        return all(run >= self._params.max_failed_poses for run in runs)

    def count(self, posed: bool, accepted: bool, undetermined: bool = False) -> None:
        """Record one verification of a hypothesis of the kind ``undetermined``: whether it solved a pose (or
        was rejected in its place, see :func:`rigidity_error_px`), and whether it gave a detection."""
        if accepted:
            self.new_run()
        elif posed:
            self.failed[undetermined] += 1

    def new_run(self) -> None:
        """Start new runs of failures (after a detection, or for hypotheses of another order, e.g. those a
        dropped detection kept from verification); the pose solves already spent still count."""
        self.failed = {False: 0, True: 0}


def undetermined(solutions: list[PairHomography]) -> bool:
    """Whether a hypothesis' best pair, of projective homographies ``solutions``, leaves its view undetermined
    (a repeated pencil eigenvalue: concentric conics, whose homography is one of a family)."""
    return bool(solutions and solutions[0].degenerate)


def rigidity_error_px(screened: Screened, minor: np.ndarray, params: RecognitionParams) -> float:
    """With calibration, the pixels of image error that a screened hypothesis' lack of rigidity stands for: its
    best pair's non-rigidity times the semi-minor axis (px) of the thinner of that pair's image conics
    (``minor``: per image conic, NaN for one that is not an ellipse).

    0 for a hypothesis whose verification would solve no pose anyway: of a model that is not metric, of a best
    pair that fixes no unique homography (or has none), or below the projective screen's
    ``projective_min_score``.  The rigidity of a view fitted to a fraction of a pixel departs from 0 by about
    that fraction over the conic's size, so a thin ellipse may be far from rigid, a wide one not.
    """
    hyp, model, projective, solutions, value = screened
    if (not model.is_metric or not solutions or solutions[0].degenerate or not projective
            or max(item.score for item in projective) < params.projective_min_score):
        return 0.0
    thinnest = float(np.min(minor[list(hyp.matches[0].image_pair)]))
    return value * thinnest if math.isfinite(thinnest) else 0.0


class ScreenQueue:
    """A frame's capped hypotheses in verification order, each screened when the order needs it.

    The order is by projective score less non-rigidity and ``_DISTANCE_WEIGHT`` times the lookup distance,
    best first; the projective score (the cheap edge test: each projected conic sampled at most
    ``screen_max_samples`` times) is at most 1, so a hypothesis not yet screened can come before a screened one
    only when its non-rigidity and distance alone say so.  Hypotheses are screened ``_SCREEN_BATCH`` at a time
    (all candidates of a batch in one pass over the edgels), those that could come first first: the order is
    that of screening them all, and a frame whose budget ends early screens only some.  ``passed_over``: whether
    the verification would skip a hypothesis, once and for all (e.g. its image conics are explained by an
    accepted one); one found so when its batch is made is set aside unscreened and not yielded.
    ``suspended(kind)``: whether the verification skips the hypotheses of a kind (:func:`undetermined`) for
    now (that kind's run of failed poses is spent, :meth:`PoseBudget.spent`): while it does, the hypotheses of
    that kind are not screened, and those the order passes meanwhile are not yielded, as the verification
    would have skipped them; when it stops doing so, the order of that kind resumes where the other kind's has
    reached.  Iterating yields :class:`.candidates.Screened` records (those with a candidate) in that order;
    ``work`` times the screening (stage ``screen``).
    """

    def __init__(
        self,
        proposed: list[Proposal],
        rigidity: list[float],
        conics: list[np.ndarray],
        intrinsics: Intrinsics | None,
        edgels: Edgels | None,
        params: RecognitionParams,
        work: RecognitionCounts,
        passed_over: Callable[[Hypothesis], bool] | None = None,
        suspended: Callable[[bool], bool] | None = None,
    ) -> None:
        bounds = [value - 1.0 + _DISTANCE_WEIGHT * item.hypothesis.distance for item, value in zip(proposed, rigidity)]
        pending = sorted(range(len(proposed)), key=lambda k: (bounds[k], k))
        self._lanes = {kind: _Lane([k for k in pending if undetermined(proposed[k].solutions) == kind])
                       for kind in (False, True)}
        self._bounds = bounds
        self._proposed = proposed
        self._rigidity = rigidity
        self._conics = conics
        self._intrinsics = intrinsics
        self._edgels = edgels
        self._params = params
        self._work = work
        self._passed_over = passed_over
        self._suspended = suspended
        checks = params.verification
        self._checks = replace(checks, min_samples=min(checks.min_samples, params.screen_max_samples),
                               max_samples=min(checks.max_samples, params.screen_max_samples))
        self._done: list[tuple[float, int, Screened]] = []
        self._aside: list[int] = []  # passed over, not screened

    def __iter__(self) -> Iterator[Screened]:
        while True:
            active: list[_Lane] = []
            resting: list[_Lane] = []
            for kind, lane in self._lanes.items():
                (resting if self._suspended is not None and self._suspended(kind) else active).append(lane)
            for lane in active:
                self._catch_up(lane)
                self._pass_over(lane)
            bound = min((self._bound(lane) for lane in active), default=math.inf)
            heads = [lane for lane in active if lane.ready]
            first = min(heads, key=lambda lane: lane.ready[0][:2]) if heads else None
            waiting = [lane for lane in active if lane.next < len(lane.pending)]
            if first is not None and (first.ready[0][0] < bound or not waiting):
                entry = self._pop(first)
                for lane in resting:
                    lane.floor = entry[:2]  # what the order passes while a kind rests is skipped
                yield entry[2]
            elif waiting:
                self._screen_batch(min(waiting, key=self._bound))
            else:
                return

    def everything(self) -> list[Screened]:
        """Every hypothesis with a candidate in verification order, screened now where it was not: those
        yielded, those set aside, those skipped and the rest."""
        self._passed_over = None
        self._suspended = None
        for _ in self:
            pass
        aside, self._aside = self._aside, []
        self._screen(aside)
        ready = [entry for lane in self._lanes.values() for entry in lane.ready]
        return [entry[2] for entry in sorted([*self._done, *ready], key=lambda entry: entry[:2])]

    def _bound(self, lane: "_Lane") -> float:
        """The least order key the lane's hypotheses not yet screened can have (inf when none is left)."""
        return self._bounds[lane.pending[lane.next]] if lane.next < len(lane.pending) else math.inf

    def _pop(self, lane: "_Lane") -> tuple[float, int, Screened]:
        entry = heapq.heappop(lane.ready)
        self._done.append(entry)
        return entry

    def _catch_up(self, lane: "_Lane") -> None:
        """Skip the lane's hypotheses that come before its ``floor`` in the order (those the verification
        skipped while the lane rested), screening those that may."""
        floor = lane.floor
        if floor is None:
            return
        while True:
            while lane.ready and lane.ready[0][:2] < floor:
                self._pop(lane)
            self._pass_over(lane)
            if self._bound(lane) > floor[0]:
                break
            self._screen_batch(lane)
        lane.floor = None

    def _pass_over(self, lane: "_Lane") -> None:
        """Set aside the lane's next pending hypotheses while they are passed over."""
        if self._passed_over is None:
            return
        while lane.next < len(lane.pending):
            k = lane.pending[lane.next]
            if not self._passed_over(self._proposed[k].hypothesis):
                return
            self._aside.append(k)
            del lane.pending[lane.next]

    def _screen_batch(self, lane: "_Lane") -> None:
        batch: list[int] = []
        while len(batch) < _SCREEN_BATCH and lane.next < len(lane.pending):
            self._pass_over(lane)
            if lane.next < len(lane.pending):
                batch.append(lane.pending[lane.next])
                lane.next += 1
        self._screen(batch)

    def _screen(self, batch: list[int]) -> None:
        if not batch:
            return
        with self._work.timing("screen"):
            scores = score_groups([(self._proposed[k].candidates, self._proposed[k].model) for k in batch],
                                  self._conics, self._intrinsics, self._edgels, self._params, self._checks)
        for k, projective in zip(batch, scores):
            if not projective:
                continue
            hyp, model, _, solutions = self._proposed[k]
            key = self._rigidity[k] - max(x.score for x in projective) + _DISTANCE_WEIGHT * hyp.distance
            lane = self._lanes[undetermined(solutions)]
            heapq.heappush(lane.ready, (key, k, Screened(hyp, model, projective, solutions, self._rigidity[k])))


class _Lane:
    """The hypotheses of one kind in a :class:`ScreenQueue`: ``pending`` by their order's lower bound (those
    before ``next`` screened or set aside), ``ready`` a heap of the screened ones not yet yielded, and
    ``floor``: while set, the place in the order ``(key, index)`` before which its hypotheses are skipped."""

    __slots__ = ("pending", "next", "ready", "floor")

    def __init__(self, pending: list[int]) -> None:
        self.pending = pending
        self.next = 0
        self.ready: list[tuple[float, int, Screened]] = []
        self.floor: tuple[float, int] | None = None


def rigid_places(
    with_models: list[tuple[Hypothesis, Model]],
    best: list[list[PairHomography]],
    intrinsics: Intrinsics | None,
    edgels: Edgels | None,
    params: RecognitionParams,
    ranked_by_rigidity: bool,
) -> tuple[list[tuple[Hypothesis, Model]], list[list[PairHomography]], list[float]]:
    """The ``max_hypotheses`` places of the shortlist ``with_models`` (with ``best``, their best pairs'
    homographies) and their non-rigidities, with calibration or self-calibration (``ranked_by_rigidity``) those
    far from a rigid view dropped and the judged ones reordered among their places (most triangles, then most
    rigid); otherwise the first ``max_hypotheses`` at non-rigidity 0.  Self-calibration needs ``edgels`` (for
    the image size)."""
    rigidity = [0.0] * len(with_models)
    if ranked_by_rigidity:
        if intrinsics is not None:
            rigidity = non_rigidity(best, intrinsics)
        else:
            if edgels is None:
                raise ValueError("ranking by rigidity without calibration needs the frame's edgels")
            height, width = edgels.index_map.shape
            lo, hi = params.focal_range
            rigidity = non_rigidity(best, None, ((width, height), (lo * width, hi * width)))
        # Without calibration the grid's rigidity only ranks: off the grid's focal lengths a true view's
        # value can be above the limit its rigid pose would meet.
        kept = [k for k, ((_, model), value) in enumerate(zip(with_models, rigidity))
                if value <= params.max_non_rigidity or not model.is_metric or intrinsics is None]
        # Only the hypotheses whose rigidity was judged are reordered, among their own places (a pair that
        # fixes no unique homography, e.g. a concentric one, has no rigidity to rank by).
        judged = [k for k in kept if best[k] and not best[k][0].degenerate and with_models[k][1].is_metric]
        judged_set = set(judged)
        places = [i for i, k in enumerate(kept) if k in judged_set]
        for i, k in zip(places, sorted(judged, key=lambda k: (-with_models[k][0].triangles, rigidity[k]))):
            kept[i] = k
        with_models = [with_models[k] for k in kept]
        best = [best[k] for k in kept]
        rigidity = [rigidity[k] for k in kept]
    cap = int(params.max_hypotheses)
    return with_models[:cap], best[:cap], rigidity[:cap]


def screen_candidates(
    with_models: list[tuple[Hypothesis, Model]],
    best: list[list[PairHomography]],
    intrinsics: Intrinsics | None,
    params: RecognitionParams,
) -> list[list[Candidate]]:
    """Per hypothesis of ``with_models`` (``best``: its best pair's homographies) the projective candidates the
    screen scores: those of :func:`.candidates.candidates_of`, and with calibration, of a metric model of more
    than two conics whose best pair fixes the view, only the homographies within ``max_non_rigidity`` of a
    rigid view (:func:`.rigid.non_rigidities` under ``K``).

    The pose that verifies such a hypothesis is one of those homographies made rigid, so the others' edge
    support does not say whether it is a view of the model; they differ from it off the pair, where a model's
    other conics fall on the clutter's edges as often as not.  A hypothesis with none of them has no place
    (:func:`rigid_places`).
    """
    out = [candidates_of(model, solutions) for (_, model), solutions in zip(with_models, best)]
    if intrinsics is None:
        return out
    judged = [n for n, ((_, model), solutions) in enumerate(zip(with_models, best))
              if model.is_metric and len(out[n]) > 1 and not solutions[0].degenerate]
    flat = [cand.H for n in judged for cand in out[n]]
    if not flat:
        return out
    values = iter(non_rigidities(flat, intrinsics.K).tolist())
    for n in judged:
        near = [next(values) <= params.max_non_rigidity for _ in out[n]]
        out[n] = [cand for cand, keep in zip(out[n], near) if keep]
    return out


def non_rigidity(solutions: list[list[PairHomography]], intrinsics: Intrinsics | None,
                 self_calibration: tuple[tuple[int, int], tuple[float, float]] | None = None) -> list[float]:
    """Per hypothesis, the least non-rigidity of its best pair's homographies under ``K``, all computed at once.

    Without ``intrinsics``, ``self_calibration`` = ``(image size (width, height) px, focal range px)``: the
    least non-rigidity over the focal lengths of the range (:func:`.focal.grid_non_rigidities`).
    0 where the pair is not judged (a pair with a repeated pencil eigenvalue, or none).
    """
    flat = [s.H for group in solutions if group and not group[0].degenerate for s in group]
    values: Iterator[float]
    if not flat:
        values = iter(())
    elif intrinsics is not None:
        values = iter(non_rigidities(flat, intrinsics.K).tolist())
    elif self_calibration is None:
        raise ValueError("non-rigidity without calibration needs the image size and focal range")
    else:
        values = iter(grid_non_rigidities(np.asarray(flat), *self_calibration).tolist())
    return [0.0 if not group or group[0].degenerate else min(next(values) for _ in group) for group in solutions]
