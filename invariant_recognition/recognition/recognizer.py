"""Recognition with verification (Forsyth et al. §III-A, §III-C, Fig. 5).

For every conic-pair descriptor of a frame the model base is indexed with the
pair invariants ``(I1, I2)``; a hit is kept when it also lies within the
descriptor's own window, its propagated sigmas combined with the model's
tolerance (§VI-B; :func:`query_distance`), and each kept hit is a
correspondence between two image conics and two model conics
(:mod:`.hypotheses`).  Consistent hits of one
model become one hypothesis (one object instance, however many of its conic
pairs were seen), and each hypothesis is verified by back-projection:

1. projectively: the homographies (model plane to undistorted pixels) that
   carry the model's conic pair onto the image pair
   (:func:`.projective.pair_homographies`, up to the pair's four-fold
   ambiguity) map every model conic into the image, where it is checked
   against the frame's edgels (:func:`.verification.conic_edge_support`) or,
   when the caller has no edgels, against the detected conics
   (:func:`.verification.conic_set_support`).  The score is the mean support
   of the usable model conics, in [0, 1], for the best homography; below
   ``min_score`` (``projective_min_score`` when a rigid stage follows) the
   hypothesis is dropped here, before any pose is solved;
2. rigidly, for metric models: with calibration, a hypothesis none of
   whose best pair's homographies is near a rigid view under ``K``
   (:func:`.rigid.best_non_rigidity` above ``max_non_rigidity``) is
   dropped without a pose; otherwise the pose candidates (the pair's own
   homographies made rigid and refined, :func:`.rigid.fast_pair_poses`,
   or when that leaves more than ``fast_pose_accept_px`` the full solver
   :func:`invariant_recognition.pose.conic_pair.pose_from_conic_pair`)
   give the homographies ``K [s r1, s r2, t]``,
   scored the same way (those leaving more back-projection residual than
   ``alternative_residual_px`` and than the best are not); the best is the
   pose, those scoring within ``alternative_margin`` of it the
   ``pose_alternatives``; a hypothesis
   whose best pose leaves more back-projection residual than
   ``max_pose_residual_px`` is not a rigid view of the model and is
   dropped (concentric clutter rings of nearly the model's radius ratio
   pass the projective checks), as is one whose poses all lie outside
   the working range ``range_m``.  Both checks come before the poses'
   edge support is measured.  Without calibration, the same is done
   starting from the focal length that makes the hypothesis most rigid
   (:mod:`.focal`), refined with each pose, and no pose is reported.  The
   rigid score replaces the projective one; below ``min_score`` the
   hypothesis is dropped.

Concentric homothetic pairs (:mod:`invariant_recognition.invariants.concentric`: the
two edges of a ring, nested homothetic ellipses) have a size ratio for
their only invariant, and the homographies that carry such a model pair
onto its image are a one-parameter family.  A hit is kept only when the
model pair and the image pair are of the same kind (a view keeps a double
contact and makes none; the image pair is tested with the image tolerance),
and such a match is :attr:`.hypotheses.Match.ratio_only`: it joins the
hypothesis of its instance as evidence (its conics are then explained and
checked where the pose puts them, and it adds the triangles of matched
pairs that rank the hypothesis), but homographies and poses come from the
hypothesis' other pairs.  A hypothesis of ratio-only matches alone is not
verified, unless every pair of its model is concentric (concentric circles,
a ring, nested rings), which is verified through them (Appendix A's poses
for circles) once two conics are matched, or three pairwise when the model
has more.  Hypotheses are ranked per model (:func:`.hypotheses.group_matches`)
and taken model by model in turn (:func:`.hypotheses.interleave_models`), so
that the hundreds of chance hypotheses a cluttered frame gives a model of
many conics cannot crowd out a model of one pair; at most ``max_hypotheses``
of them are verified: with calibration, those whose homographies are all
far from a rigid view are dropped (:func:`.rigid.non_rigidities`), and the
places go to the most rigid of the others (without calibration, at the
most rigid focal length of ``focal_range``,
:func:`.focal.grid_non_rigidities`).  They are verified in order of
projective score (the cheap edge test: at most ``screen_max_samples``
samples per conic, measured as the order reaches the hypothesis) less
non-rigidity and less ``_DISTANCE_WEIGHT`` times the lookup distance, until
``max_pose_solves`` poses have been solved or ``max_failed_poses`` of them
gave no detection: the cost of a frame is bounded whatever its clutter,
and a frame's true labels, which come first in that order, leave the
budget to the clutter that follows them.

Verified hypotheses then compete for image conics: ranked by the number of
supported model conics, then score, then lookup distance, each is accepted
unless one of its image conics is already explained by an accepted one.

A model with only two conics whose pair matches is projectively determined by
that pair, so its verification checks that the two image curves really are
those closed conics (the micrometer of Fig. 5 is not) and, rigidly, that a
camera could see them so; models with more conics are also checked where
their other conics should be.  Without edgels a two-conic model verifies
trivially (its conics are the detected ones), and without calibration the
rigidity check needs the edgels (for the image size).

Without calibration the labels of a frame are views through one camera:
the self-calibrated detections must agree on one focal length, and those
that do not are dropped (``RecognitionParams.focal_consensus``).
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import NamedTuple, Protocol

import numpy as np

from ..camera import Intrinsics
from ..invariants.concentric import IMAGE_TOLERANCE, EllipseShapes, concentric_table, ellipse_shapes
from ..conic import conic_matrices, matrix_to_ellipse, transform_conic
from ..invariants.descriptor import Descriptor, DescriptorKind
from ..detection.edges import Edgels
from ..errors import GeometryError, InputError
from ..model_file import UNIT_IN_METRES
from ..modelbase.index import Hit
from ..modelbase.model import Model, PairInvariants
from ..pose.conic_pair import pose_from_conic_pair
from ..pose.homography import PlanePose, homography_from_pose, plane_homography
from ..pose.plane import vector_norm
from .hypotheses import Hypothesis, Match, group_matches, interleave_models, match_from_hit
from .focal import grid_non_rigidities, rigid_focal
from .projective import PairHomography, pair_homographies_many
from .rigid import (
    best_non_rigidity,
    fast_pair_poses,
    focal_refined_poses,
    non_rigidities,
    refocused_pose,
    self_calibrated_pair_poses,
)
from .verification import (
    ConicSupport,
    VerificationParams,
    conic_distance_px,
    conic_edge_supports,
    conic_set_support,
)

__all__ = ["ModelSource", "RecognitionParams", "RecognitionCounts", "RECOGNITION_STAGES", "Detection",
           "recognize_descriptors", "query_distance"]

#: The stages of recognition whose wall-clock seconds :attr:`RecognitionCounts.seconds` holds, in pipeline order:
#: ``lookup`` (the model-base index), ``matches`` (hits to matches: kinds, per-query distances, the nearest per
#: model), ``grouping`` (matches to ranked hypotheses), ``homographies`` (the shortlist's best-pair homographies),
#: ``ranking`` (their rigidity and the places it gives), ``screen`` (the projective edge test in verification
#: order), ``pose`` (rigid and self-calibrated pose solves), ``verification`` (the edge support of the pose
#: candidates, the full-sampling projective scores, further correspondences) and ``consensus`` (conflicts
#: between detections and, without calibration, the focal-length consensus).
RECOGNITION_STAGES = ("lookup", "matches", "grouping", "homographies", "ranking", "screen", "pose", "verification",
                      "consensus")

#: With calibration, the rigidity check ahead of the ``max_hypotheses`` cap looks at this many times as many
#: hypotheses (each model's strongest, model by model in turn), so a frame's cost does not grow with all of its
#: weak hypotheses.
_RIGIDITY_SHORTLIST = 4

#: Hypotheses screened together (one pass over the edgels) as the verification order reaches them.
_SCREEN_BATCH = 8

#: Weight of a hypothesis' lookup distance (tolerance units) in its verification order, against its projective
#: score less its non-rigidity (both fractions).
_DISTANCE_WEIGHT = 0.3


class ModelSource(Protocol):
    """What recognition needs of a model base (``invariant_recognition.modelbase``).

    ``lookup``: hits for each ``(I1, I2)`` row of an ``(n, 2)`` array, one
    list per row, nearest first, at most ``max_hits`` of them (None: all);
    ``get``: the stored entry of a model id.
    """

    def lookup(self, invariants: np.ndarray, kind: str = "I", max_distance: float = 3.0,
               max_hits: int | None = None) -> list[list[Hit]]: ...

    def get(self, key: int | str) -> Model: ...


@dataclass(frozen=True)
class RecognitionParams:
    """Parameters of recognition and verification.

    Lookup:

    - ``max_distance``: largest lookup distance, in units of each model's
      tolerance (standard deviations).
    - ``max_hits``: hits per descriptor, the nearest (bounds the matches one
      image pair makes, whatever the size of the base; the model-base
      service takes at most 256).
    - ``matches_per_model``: only each model's this many nearest matches
      are grouped: a cluttered frame's matches to a many-pair model grow
      with the clutter, while a view of it matches pair by pair at small
      distances.
    - ``query_sigma_scale``, ``model_tolerance_floor``: per-query windows
      (Forsyth et al. §VI-B): a hit is kept when its distance is at most
      ``max_distance`` in units of ``min(sigma_m, sqrt((floor sigma_m)^2 +
      (scale sigma_q)^2))`` per invariant (``sigma_m`` the model's tolerance,
      ``sigma_q`` the descriptor's propagated sigma): a well-measured pair is
      held to a narrower window, an uncertain one gets the model's.  The
      scale covers the fit covariances' underestimate of the real scatter;
      the floor is the share of the model's window a query cannot take away
      (biases at high slant that no covariance describes).  A scale of 0, or
      descriptors without sigmas, leave the model's tolerance alone.

    Hypotheses and their budget:

    - ``pairs_per_hypothesis``: how many of a hypothesis' best conic-pair
      matches propose projective homographies.
    - ``max_hypotheses``: hypotheses screened per frame, model by model in
      turn, each model's strongest first (most triangles of matched pairs,
      then lookup distance: :func:`.hypotheses.group_matches`,
      :func:`.hypotheses.interleave_models`); with calibration, of four times
      as many taken so, those farthest from a rigid view go first.
    - ``projective_min_score``: hypotheses scoring less in the projective
      screen get no pose (low, because the pair homography of an image pair a
      few percent off the model can be poor where the rigid pose is good).
    - ``screen_max_samples``: the projective screen (the cheap edge test
      ahead of the poses) samples each projected conic at most this often;
      the scores that decide use ``verification``'s sampling.
    - ``skip_explained``: skip a hypothesis one of whose image conics an
      accepted hypothesis of at least as many conics explains (a larger one
      is still verified: a label may hold a smaller label's conics).
    - ``max_pose_solves``: at most this many hypotheses are posed per frame,
      in verification order (projective score less non-rigidity and lookup
      distance); ``max_failed_poses``: once this many poses gave no
      detection, the hypotheses left are dropped — it bounds a cluttered
      frame, whose clutter fails after its labels are found, without
      limiting a frame of many labels.

    Verification:

    - ``min_score``: hypotheses whose verification score (fraction of the
      projected perimeter supported) is lower are dropped; below 1 so that a
      partly covered label is recognised (the residual and rigidity checks
      keep clutter out).
    - ``supported_fraction``: support from which a model conic counts as
      found.
    - ``alternative_margin``: candidates scoring within this of the best are
      equally supported: the first in the pose solver's order is the pose,
      the others are ``pose_alternatives``.

    Pose:

    - ``refine_pose``: polish the near-best candidates by least squares on
      the back-projection residuals (needed with fitted, noisy conics).
    - ``self_calibrate``: without calibration, verify metric models through
      the rigid pose at the focal length that makes them most rigid
      (:mod:`.focal`; square pixels, principal point at the centre), refined
      with the pose (:func:`.rigid.self_calibrated_pair_poses`): it rejects
      clutter that is only projectively like the model.
    - ``focal_range``: the focal lengths searched, as multiples of the image
      width (``(0.3, 5.0)``: fields of view from about 11 to 118 degrees).
    - ``max_pose_residual_px``: with calibration, a metric hypothesis is
      dropped when no rigid view reproduces its best image pair within this
      back-projection RMS (px): a projective match need not be a rigid one
      (a clutter ring a few percent off a concentric-circle model keeps its
      edge support).  ``max_self_calibrated_residual_px``: the same without
      calibration, for the poses whose focal length is refined with them (a
      true view leaves about what it leaves at the true focal length).
    - ``max_non_rigidity``: with calibration, a hypothesis whose best pair's
      homographies are all farther than this from a rigid view
      (:func:`.rigid.best_non_rigidity`, in [0, 1]) gets no pose (pairs with
      a repeated pencil eigenvalue exempt); loose, because thin ellipses at
      high slant come out far from rigid and the residual decides them.
    - ``fast_pose_accept_px``: with ``refine_pose``, the pose comes from the
      pair's own homographies refined (:func:`.rigid.fast_pair_poses`) when
      that leaves at most this RMS (px), otherwise from the full solver;
      ``fast_pose_give_up_px``: a fast pose leaving more than this (and than
      the residual limit) is final and rejected, as the full solver starts
      from the same homographies and seldom rescues such a pair.
      ``closed_form_give_up_px``: the same for concentric circles' closed-form
      poses (Appendix A), which have no fast poses.
    - ``unpolished_give_up_px``: with calibration, a pair whose homographies,
      made rigid under ``K``, all leave more than this RMS (px) is not
      refined at all.
    - ``alternative_residual_px``: candidates leaving more RMS (px) than
      this, and than the best, are neither the pose nor an alternative, and
      are not verified against the edges.
    - ``focal_consensus``: without calibration a frame's labels share one
      camera: when a frame has two or more self-calibrated detections, each
      one's focal length is tried as the frame's (a detection agrees when its
      rigid pose there leaves at most ``focal_consensus_ratio`` times its own
      residual, or ``focal_consensus_floor_px`` px); the focal length most
      detections agree with wins, the others are dropped and the hypotheses
      they kept from verification are verified.  A clutter pair that mimics
      a label rigidly does so only at a focal length of its own.
    - ``range_m``: with calibration, the working range ``(nearest,
      farthest)`` in metres of the plane origin from the camera; candidates
      outside it are not plausible views (unbounded by default).
    """

    max_distance: float = 3.0
    max_hits: int = 16
    matches_per_model: int = 256
    query_sigma_scale: float = 3.0
    model_tolerance_floor: float = 0.7
    min_score: float = 0.75
    projective_min_score: float = 0.5
    supported_fraction: float = 0.5
    alternative_margin: float = 0.05
    pairs_per_hypothesis: int = 2
    max_hypotheses: int = 32
    refine_pose: bool = True
    skip_explained: bool = True
    self_calibrate: bool = True
    focal_range: tuple[float, float] = (0.3, 5.0)
    max_pose_residual_px: float = 0.25
    max_self_calibrated_residual_px: float = 0.25
    max_non_rigidity: float = 0.6
    fast_pose_accept_px: float = 0.1
    fast_pose_give_up_px: float = 0.3
    closed_form_give_up_px: float = 1.5
    unpolished_give_up_px: float = 20.0
    alternative_residual_px: float = 1.5
    range_m: tuple[float, float] = (0.0, math.inf)
    screen_max_samples: int = 32
    max_pose_solves: int = 16
    max_failed_poses: int = 5
    focal_consensus: bool = True
    focal_consensus_ratio: float = 3.0
    focal_consensus_floor_px: float = 0.1
    verification: VerificationParams = field(default_factory=VerificationParams)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_distance) and self.max_distance > 0):
            raise InputError(f"max_distance must be positive (tolerance units), got {self.max_distance!r}")
        if not (math.isfinite(self.query_sigma_scale) and self.query_sigma_scale >= 0):
            raise InputError(f"query_sigma_scale must be >= 0 (propagated sigmas), got {self.query_sigma_scale!r}")
        if not (0 < self.model_tolerance_floor <= 1):
            raise InputError(f"model_tolerance_floor must be a fraction in (0, 1], got {self.model_tolerance_floor!r}")
        for name in ("max_pose_residual_px", "max_self_calibrated_residual_px", "fast_pose_accept_px",
                     "unpolished_give_up_px", "alternative_residual_px", "focal_consensus_floor_px",
                     "closed_form_give_up_px"):
            if not getattr(self, name) > 0:
                raise InputError(f"{name} must be positive (pixels), got {getattr(self, name)!r}")
        if not self.fast_pose_give_up_px >= self.fast_pose_accept_px:
            raise InputError(
                f"fast_pose_give_up_px must be at least fast_pose_accept_px ({self.fast_pose_accept_px!r} px), "
                f"got {self.fast_pose_give_up_px!r}"
            )
        if not (math.isfinite(self.focal_consensus_ratio) and self.focal_consensus_ratio >= 1):
            raise InputError(f"focal_consensus_ratio must be a finite factor >= 1, got {self.focal_consensus_ratio!r}")
        near, far = self.range_m
        if not (0 <= near < far):
            raise InputError(f"range_m must be (nearest, farthest) metres with 0 <= nearest < farthest, got {self.range_m!r}")
        if not (0 < self.max_non_rigidity <= 1):
            raise InputError(f"max_non_rigidity must be in (0, 1], got {self.max_non_rigidity!r}")
        for name in ("min_score", "projective_min_score", "supported_fraction", "alternative_margin"):
            value = getattr(self, name)
            if not (0 <= value <= 1):
                raise InputError(f"{name} must be a fraction in [0, 1], got {value!r}")
        if self.max_pose_solves < 1:
            raise InputError(f"max_pose_solves must be at least 1 (per frame), got {self.max_pose_solves!r}")
        if self.max_failed_poses < 1:
            raise InputError(f"max_failed_poses must be at least 1 (per frame), got {self.max_failed_poses!r}")
        if self.screen_max_samples < 3:
            raise InputError(f"screen_max_samples must be at least 3 (samples per conic), got {self.screen_max_samples!r}")
        for name, what in (("max_hits", "hits per descriptor"), ("matches_per_model", "matches per model")):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"{name} must be a positive integer ({what}), got {value!r}")
        if self.pairs_per_hypothesis < 1 or self.max_hypotheses < 1:
            raise InputError(
                f"pairs_per_hypothesis and max_hypotheses must be >= 1, got "
                f"{self.pairs_per_hypothesis}, {self.max_hypotheses}"
            )


@dataclass
class RecognitionCounts:
    """Work done by recognition (added to frame after frame when the same record is passed on).

    ``descriptors``: conic-pair descriptors looked up; ``matches``: their
    model-base hits kept as matches; ``hypotheses``: object hypotheses
    scored projectively; ``verified``: those verified further (rigidly,
    or projectively without a rigid stage); ``pose_solves``: rigid pose
    solves (calibrated or self-calibrated).  ``seconds``: wall-clock seconds
    (``time.perf_counter``) spent per stage, keyed by the names of
    :data:`RECOGNITION_STAGES`.
    """

    descriptors: int = 0
    matches: int = 0
    hypotheses: int = 0
    verified: int = 0
    pose_solves: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    _open: list[float] = field(default_factory=list, init=False, repr=False, compare=False)

    @contextmanager
    def timing(self, stage: str) -> Iterator[None]:
        """Add the wall-clock seconds of the ``with`` block to ``seconds[stage]``, less those of the stages timed
        inside it (each second is counted once, in the innermost stage)."""
        start = time.perf_counter()
        self._open.append(0.0)
        try:
            yield
        finally:
            elapsed = time.perf_counter() - start
            inner = self._open.pop()
            self.seconds[stage] = self.seconds.get(stage, 0.0) + elapsed - inner
            if self._open:
                self._open[-1] += elapsed

    def add(self, other: "RecognitionCounts") -> None:
        """Add ``other``'s counts and seconds per stage to this record's."""
        self.descriptors += other.descriptors
        self.matches += other.matches
        self.hypotheses += other.hypotheses
        self.verified += other.verified
        self.pose_solves += other.pose_solves
        for stage, value in other.seconds.items():
            self.seconds[stage] = self.seconds.get(stage, 0.0) + value


@dataclass(frozen=True)
class Detection:
    """One recognised, verified object instance.

    ``label``, ``model_id``: the model.  ``score``: verification score in
    [0, 1].  ``conics``: indices of the frame's image conics explained, in
    the order of ``model_conics`` (the model conic indices they correspond
    to).  ``invariants``: ``(I1, I2)`` of the best matching image pair.
    ``distance``: its lookup distance (tolerance units).  ``homography``:
    3x3 model plane (model units) to undistorted pixels, unit Frobenius
    norm.  ``supports``: per model conic, the supported fraction of its
    projected perimeter (NaN when it could not be checked).  ``pose``: the
    plane pose in the camera optical frame (metres), None without
    calibration or for an image-frame model; ``pose_alternatives``: other
    poses that the image supports as well (e.g. the two-fold ambiguity).
    """

    label: str
    model_id: int
    score: float
    conics: tuple[int, ...]
    model_conics: tuple[int, ...]
    invariants: tuple[float, float]
    distance: float
    homography: np.ndarray
    supports: tuple[float, ...]
    pose: PlanePose | None = None
    pose_alternatives: tuple[PlanePose, ...] = ()


@dataclass(frozen=True)
class _Candidate:
    """A homography to verify, and the pose it came from (None if projective).

    Self-calibrated candidates also carry the focal length (px) of their
    pose's camera and that pose (not reported: the focal length is a guess).
    """

    H: np.ndarray
    pose: PlanePose | None
    focal_px: float | None = None
    focal_pose: PlanePose | None = None


@dataclass(frozen=True)
class _Verified:
    hypothesis: Hypothesis
    model: Model
    score: float
    found: int
    candidate: _Candidate
    supports: tuple[float, ...]
    alternatives: tuple[PlanePose, ...]
    correspondences: dict[int, int]


class _PoseBudget:
    """A frame's verification budget: ``max_pose_solves`` pose solves, of which ``max_failed_poses`` may give
    no detection."""

    def __init__(self, params: RecognitionParams) -> None:
        self._params = params
        self.failed = 0

    def spent(self, work: RecognitionCounts) -> bool:
        """True when no further hypothesis may be posed (``work``: what the frame has done)."""
        return work.pose_solves >= self._params.max_pose_solves or self.failed >= self._params.max_failed_poses

    def count(self, posed: bool, accepted: bool) -> None:
        """Record one verification: whether it solved a pose, and whether it gave a detection."""
        if posed and not accepted:
            self.failed += 1


class _ScreenQueue:
    """A frame's capped hypotheses in verification order, each screened when the order needs it.

    The order is by projective score less non-rigidity and ``_DISTANCE_WEIGHT`` times the lookup distance,
    best first; the projective score (the cheap edge test: each projected conic sampled at most
    ``screen_max_samples`` times) is at most 1, so a hypothesis not yet screened can come before a screened one
    only when its non-rigidity and distance alone say so.  Hypotheses are screened ``_SCREEN_BATCH`` at a time
    (all candidates of a batch in one pass over the edgels), those that could come first first: the order is
    that of screening them all, and a frame whose budget ends early screens only some.  Iterating yields
    :class:`_Screened` records (those with a candidate) in that order; ``work`` times the screening (stage
    ``screen``).
    """

    def __init__(
        self,
        proposed: list[tuple[Hypothesis, Model, list[_Candidate], list[PairHomography]]],
        rigidity: list[float],
        conics: list[np.ndarray],
        intrinsics: Intrinsics | None,
        edgels: Edgels | None,
        params: RecognitionParams,
        work: RecognitionCounts,
    ) -> None:
        bounds = [value - 1.0 + _DISTANCE_WEIGHT * item[0].distance for item, value in zip(proposed, rigidity)]
        self._pending = sorted(range(len(proposed)), key=lambda k: (bounds[k], k))
        self._bounds = bounds
        self._proposed = proposed
        self._rigidity = rigidity
        self._conics = conics
        self._intrinsics = intrinsics
        self._edgels = edgels
        self._params = params
        self._work = work
        checks = params.verification
        self._checks = replace(checks, min_samples=min(checks.min_samples, params.screen_max_samples),
                               max_samples=min(checks.max_samples, params.screen_max_samples))
        self._next = 0
        self._ready: list[tuple[float, int, _Screened]] = []  # a heap
        self._done: list[_Screened] = []

    def __iter__(self) -> Iterator[_Screened]:
        while True:
            bound = self._bounds[self._pending[self._next]] if self._next < len(self._pending) else math.inf
            if self._ready and self._ready[0][0] < bound:
                item = heapq.heappop(self._ready)[2]
                self._done.append(item)
                yield item
            elif self._next < len(self._pending):
                self._screen_batch()
            elif self._ready:
                item = heapq.heappop(self._ready)[2]
                self._done.append(item)
                yield item
            else:
                return

    def everything(self) -> list[_Screened]:
        """Every screened hypothesis in verification order: those yielded, then the rest (screened now)."""
        return self._done + list(self)

    def _screen_batch(self) -> None:
        batch = self._pending[self._next:self._next + _SCREEN_BATCH]
        self._next += len(batch)
        with self._work.timing("screen"):
            scores = _score_groups([(self._proposed[k][2], self._proposed[k][1]) for k in batch], self._conics,
                                   self._intrinsics, self._edgels, self._params, self._checks)
        for k, projective in zip(batch, scores):
            if not projective:
                continue
            hyp, model, _, solutions = self._proposed[k]
            key = self._rigidity[k] - max(x[0] for x in projective) + _DISTANCE_WEIGHT * hyp.distance
            heapq.heappush(self._ready, (key, k, _Screened(hyp, model, projective, solutions, self._rigidity[k])))


class _Screened(NamedTuple):
    """A hypothesis past the projective screen: its scored projective candidates, its best pair's
    homographies and their non-rigidity (at the most rigid focal length without calibration; 0 when
    not judged)."""

    hypothesis: Hypothesis
    model: Model
    projective: list[tuple[float, int, _Candidate, list[ConicSupport]]]
    solutions: list[PairHomography]
    non_rigidity: float


def recognize_descriptors(
    descriptors: Sequence[Descriptor],
    conics: Sequence[np.ndarray],
    model_base: ModelSource,
    intrinsics: Intrinsics | None = None,
    edgels: Edgels | None = None,
    params: RecognitionParams = RecognitionParams(),
    counts: RecognitionCounts | None = None,
) -> list[Detection]:
    """Verified detections for one frame's conic-pair descriptors.

    ``descriptors``: :class:`~invariant_recognition.invariants.descriptor.Descriptor`
    records (other kinds than ``CONIC_PAIR`` are ignored) whose ``features``
    index ``conics``; ``conics``: the frame's fitted conics, 3x3 matrices in
    undistorted pixels.  ``intrinsics``: the camera (for pose, and to
    distort projected conics onto ``edgels``); None: labels only.
    ``edgels``: the frame's edges (distorted pixels) for verification by
    back-projection; None: verify against ``conics`` only.  ``counts``:
    when given, the frame's work is added to it (:class:`RecognitionCounts`).

    Returns detections, best score first.  An empty model base or a frame
    without descriptors gives an empty list.
    """
    mats = conic_matrices(conics)
    rows, sigmas, pairs = [], [], []
    for desc in descriptors:
        if desc.kind != DescriptorKind.CONIC_PAIR:
            continue
        i, j = desc.features
        if not (0 <= i < len(mats) and 0 <= j < len(mats)) or i == j:
            raise InputError(f"descriptor features {desc.features} do not index two of the {len(mats)} conics")
        rows.append(desc.values[:2])
        sigmas.append(desc.sigmas[:2])
        pairs.append((i, j))
    if not rows:
        return []
    work = RecognitionCounts()
    with work.timing("lookup"):
        hits = model_base.lookup(np.array(rows, dtype=float), "I", params.max_distance, params.max_hits)
    detections = _recognized(rows, sigmas, pairs, hits, mats, model_base, intrinsics, edgels, params, work)
    if counts is not None:
        counts.add(work)
    return detections


def _recognized(
    rows: list[Sequence[float]],
    sigmas: list[Sequence[float]],
    pairs: list[tuple[int, int]],
    hits: list[list[Hit]],
    mats: list[np.ndarray],
    model_base: ModelSource,
    intrinsics: Intrinsics | None,
    edgels: Edgels | None,
    params: RecognitionParams,
    work: RecognitionCounts,
) -> list[Detection]:
    """:func:`recognize_descriptors` from the frame's descriptors' ``(I1, I2)`` rows, sigmas, image pairs and
    model-base hits; ``work`` counts what is done and times the stages (:data:`RECOGNITION_STAGES`)."""
    clock = work.timing
    work.descriptors += len(rows)
    models: dict[int, Model] = {}
    entries: dict[tuple[int, tuple[int, int]], PairInvariants] = {}

    def model_of(model_id: int) -> Model:
        if model_id not in models:
            models[model_id] = model_base.get(model_id)
            entries.update({(model_id, (p.i, p.j)): p for p in models[model_id].pairs})
        return models[model_id]

    with clock("matches"):
        # Whether each image pair is concentric and homothetic: a view keeps a double contact and makes none, so
        # a hit whose model pair is of the other kind is no view of it.
        shapes = ellipse_shapes(mats)
        concentric_image = concentric_table(shapes, IMAGE_TOLERANCE)
        matches = _matches_of(pairs, rows, sigmas, hits, model_of, entries, concentric_image, params)
        # An instance seen only through concentric pairs of a model that has other pairs has no homography to
        # verify: its matches are kept as evidence where they join an instance that has one.  A model of nested
        # concentric conics alone is verified through its concentric pairs, once three of its conics are matched
        # pairwise (one ratio, which any ring of the clutter may have, is not enough when it has more).
        # So a ratio-only match of such a model that shares no image conic with one of its other matches can
        # join nothing: it is left out before grouping (the rings of a cluttered frame give many).
        work.matches += len(matches)
        anchored = {(m.model_id, i) for m in matches if not m.ratio_only for i in m.image_pair}
        matches = [m for m in matches if not m.ratio_only or model_of(m.model_id).only_concentric
                   or (m.model_id, m.image_pair[0]) in anchored or (m.model_id, m.image_pair[1]) in anchored]
        matches = _nearest_per_model(matches, params.matches_per_model)
    with clock("grouping"):
        grouped = [hyp for hyp in group_matches(matches) if _worth_verifying(hyp, model_of(hyp.model_id))]
        grouped = interleave_models(grouped)
    # Without calibration, rigidity at the most rigid focal length of the range stands in for it.
    self_calibrating = intrinsics is None and params.self_calibrate and edgels is not None
    ranked_by_rigidity = intrinsics is not None or self_calibrating
    shortlist = grouped[: (_RIGIDITY_SHORTLIST if ranked_by_rigidity else 1) * int(params.max_hypotheses)]
    with_models = [(hyp, model_of(hyp.model_id)) for hyp in shortlist]
    with clock("homographies"):
        best = _best_pair_solutions(with_models, mats)
    # With calibration, a metric hypothesis none of whose homographies is near a rigid view is dropped before
    # it takes one of the max_hypotheses places (its verification would drop it before the pose), and the
    # places go to the most rigid of the others, most triangles of matched pairs first (without calibration,
    # at the most rigid focal length of the range): a true pair whose lookup distance is inflated by a biased
    # edge is still a near-rigid view, clutter rarely is.
    with clock("ranking"):
        with_models, best, rigidity = _rigid_places(with_models, best, intrinsics, edgels, params,
                                                    ranked_by_rigidity)
    # The screen tries the best pair's homographies; the next pairs' join them where the projective result stands.
    proposed = [(hyp, model, _candidates_of(model, solutions), solutions)
                for (hyp, model), solutions in zip(with_models, best)]
    work.hypotheses += len(proposed)
    # Verified in order of projective score less non-rigidity and lookup distance (a two-conic model's projective
    # score is that of its own two conics, about 1 for any pair of exact conics; the non-rigidity and the
    # distance tell a view of it from clutter), the projective scores measured as the order needs them.
    queue = _ScreenQueue(proposed, rigidity, mats, intrinsics, edgels, params, work)
    verified = []
    explained: dict[int, int] = {}
    budget = _PoseBudget(params)
    for hyp, model, projective, solutions, _ in queue:
        if params.skip_explained and any(explained.get(i, 0) >= len(hyp.correspondences)
                                         for i in hyp.correspondences.values()):
            continue
        if budget.spent(work):
            break  # the frame's budget: the hypotheses left are the weakest
        work.verified += 1
        posed = work.pose_solves
        with clock("verification"):
            result = _verify(hyp, model, mats, intrinsics, edgels, params, projective, solutions, work, shapes)
        accepted = result is not None and result.score >= params.min_score
        budget.count(work.pose_solves > posed, accepted)
        if accepted:
            verified.append(result)
            for i in result.correspondences.values():
                explained[i] = max(explained.get(i, 0), len(result.correspondences))
    with clock("consensus"):
        kept = _resolve_conflicts(verified)
        if intrinsics is None and edgels is not None and params.focal_consensus:
            kept = _focal_consensus(kept, verified, queue.everything(), mats, edgels, params, work, budget)
    return [_to_detection(v) for v in kept]


def _rigid_places(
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
    rigid); otherwise the first ``max_hypotheses`` at non-rigidity 0."""
    rigidity = [0.0] * len(with_models)
    if ranked_by_rigidity:
        if intrinsics is not None:
            rigidity = _non_rigidity(best, intrinsics)
        else:
            height, width = edgels.index_map.shape
            lo, hi = params.focal_range
            rigidity = _non_rigidity(best, None, ((width, height), (lo * width, hi * width)))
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
        with_models, best, rigidity = ([items[k] for k in kept] for items in (with_models, best, rigidity))
    cap = int(params.max_hypotheses)
    return with_models[:cap], best[:cap], rigidity[:cap]


def _nearest_per_model(matches: list[Match], count: int) -> list[Match]:
    """``matches`` less all but the ``count`` nearest (lookup distance) of each model, in their order."""
    by_model: dict[int, list[int]] = {}
    for k, match in enumerate(matches):
        by_model.setdefault(match.model_id, []).append(k)
    if all(len(ks) <= count for ks in by_model.values()):
        return matches
    kept = sorted(k for ks in by_model.values() for k in sorted(ks, key=lambda k: matches[k].distance)[:count])
    return [matches[k] for k in kept]


def _matches_of(
    pairs: list[tuple[int, int]],
    rows: list[Sequence[float]],
    sigmas: list[Sequence[float]],
    hits: list[list[Hit]],
    model_of: Callable[[int], Model],
    entries: dict[tuple[int, tuple[int, int]], PairInvariants],
    concentric_image: np.ndarray,
    params: RecognitionParams,
) -> list[Match]:
    """The matches of a frame's hits, per descriptor and hit in order (see :func:`recognize_descriptors`).

    ``pairs``, ``rows``, ``sigmas``: per descriptor its image conics, ``(I1, I2)`` and their sigmas; ``hits``:
    its model-base hits; ``model_of``: a model by id (filling ``entries``, the model pairs by ``(model id,
    pair)``); ``concentric_image``: whether two image conics are concentric and homothetic.  A hit whose model
    pair and image pair differ in kind is dropped; an ordered hit is kept in each conic order whose per-query
    distance (:func:`query_distance`, here for all hits at once) is within ``max_distance``.
    """
    plain: list[tuple[int, Hit, bool]] = []  # (descriptor, hit, ratio_only) of hits without a per-query distance
    ordered: list[tuple[int, Hit, bool, PairInvariants]] = []
    kinds: dict[tuple[int, tuple[int, int]], bool] = {}
    slots: list[tuple[bool, int]] = []  # per kept hit, in order: (ordered?, its index in that list)
    concentric = concentric_image.tolist()
    for n, ((i, j), row_hits) in enumerate(zip(pairs, hits)):
        image_concentric = concentric[i][j]
        for hit in row_hits:
            key = (hit.model_id, tuple(hit.pair))
            ratio_only = kinds.get(key)
            if ratio_only is None:
                ratio_only = kinds[key] = key[1] in model_of(hit.model_id).concentric_pairs
            if ratio_only != image_concentric:
                continue
            entry = entries.get(key)
            if entry is None or hit.swapped is None:
                slots.append((False, len(plain)))
                plain.append((n, hit, ratio_only))
            else:
                slots.append((True, len(ordered)))
                ordered.append((n, hit, ratio_only, entry))
    near = other = []
    if ordered:
        index = np.array([n for n, _, _, _ in ordered], dtype=np.intp)
        query = np.asarray(rows, dtype=float)[index, :2]
        sigma = np.asarray(sigmas, dtype=float)[index, :2]
        model = np.array([(e.i1, e.i2, e.sigma1, e.sigma2) for _, _, _, e in ordered], dtype=float)
        swapped = np.array([hit.swapped for _, hit, _, _ in ordered], dtype=bool)
        straight = _query_distances(model, query, sigma, params)
        crossed = _query_distances(model, query[:, ::-1], sigma[:, ::-1], params)
        near = np.where(swapped, crossed, straight).tolist()
        other = np.where(swapped, straight, crossed).tolist()
    invariants = [(float(row[0]), float(row[1])) for row in rows]
    matches: list[Match] = []
    limit = params.max_distance
    for is_ordered, k in slots:
        if not is_ordered:
            n, hit, ratio_only = plain[k]
            matches.extend(match_from_hit(pairs[n], invariants[n], hit.model_id, hit.label,
                                          hit.pair, hit.swapped, hit.distance, ratio_only=ratio_only))
            continue
        n, hit, ratio_only, _ = ordered[k]
        # The hit's conic order and the other one, each kept within the limit (inf: not kept), the nearer first
        # (on a tie, the order that is not swapped).
        first = (near[k] if near[k] <= limit else math.inf, hit.swapped)
        second = (other[k] if other[k] <= limit else math.inf, not hit.swapped)
        if second < first:
            first, second = second, first
        if first[0] == math.inf:
            continue
        matches.extend(match_from_hit(pairs[n], invariants[n], hit.model_id, hit.label, hit.pair, first[1], first[0],
                                      None if second[0] == math.inf else second[0], ratio_only))
    return matches


def _query_distances(model: np.ndarray, query: np.ndarray, sigma: np.ndarray, params: RecognitionParams) -> np.ndarray:
    """:func:`query_distance` of ``(n, 2)`` queries (in the model pair's conic order) and their ``(n, 2)`` sigmas
    from ``(n, 4)`` model pairs ``(i1, i2, sigma1, sigma2)``, as an ``(n,)`` array."""
    tol = model[:, 2:].copy()
    if params.query_sigma_scale > 0:
        with np.errstate(invalid="ignore"):
            narrow = np.hypot(params.model_tolerance_floor * tol, params.query_sigma_scale * sigma)
            tol = np.where(np.isfinite(sigma), np.minimum(tol, narrow), tol)
    return np.sqrt((((query - model[:, :2]) / tol) ** 2).sum(axis=1))


def _worth_verifying(hyp: Hypothesis, model: Model) -> bool:
    """Whether ``hyp`` can give a homography to verify (see :func:`recognize_descriptors`)."""
    if not hyp.ratio_only:
        return True
    return model.only_concentric and (len(model.conics) == 2 or hyp.triangles > 0)


def query_distance(entry: PairInvariants, query: tuple[float, float], sigma: Sequence[float], swapped: bool,
                    params: RecognitionParams) -> float:
    """Distance of the image pair ``query = (I1, I2)`` from a model pair, per-query tolerance units.

    ``swapped``: the query's first conic is the model pair's second.
    ``sigma``: the query's propagated sigmas of ``(I1, I2)`` (NaN when
    unknown).  Each invariant's tolerance is ``min(sigma_m, sqrt((floor
    sigma_m)^2 + (scale sigma_q)^2))`` (:class:`RecognitionParams`), so the
    distance is never below the index's (model tolerance) distance.
    """
    q1, q2 = (query[1], query[0]) if swapped else query
    s1, s2 = (float(sigma[1]), float(sigma[0])) if swapped else (float(sigma[0]), float(sigma[1]))
    total = 0.0
    for q, value, model_sigma, query_sigma in ((q1, entry.i1, entry.sigma1, s1), (q2, entry.i2, entry.sigma2, s2)):
        tol = model_sigma
        if params.query_sigma_scale > 0 and math.isfinite(query_sigma):
            tol = min(tol, math.hypot(params.model_tolerance_floor * model_sigma, params.query_sigma_scale * query_sigma))
        total += ((q - value) / tol) ** 2
    return math.sqrt(total)


def _verify(
    hyp: Hypothesis,
    model: Model,
    conics: list[np.ndarray],
    intrinsics: Intrinsics | None,
    edgels: Edgels | None,
    params: RecognitionParams,
    projective: list[tuple[float, int, _Candidate, list[ConicSupport]]],
    solutions: list[PairHomography],
    counts: RecognitionCounts,
    shapes: EllipseShapes | None = None,
) -> _Verified | None:
    """Verify ``hyp``: projectively first (cheap, ``projective`` holds those scores), then rigidly.

    When a rigid stage follows (a metric model, with calibration or
    self-calibration), a hypothesis whose best projective candidate scores
    below ``projective_min_score`` is dropped before any pose is computed
    (the projective homography of a nearly degenerate pair, e.g. two
    similar ellipses, can be poor where the rigid pose is good, so this
    gate is lower than ``min_score``).  With calibration and a metric
    model the pose candidates are scored too and decide the result, unless
    even the best of them leaves more than ``max_pose_residual_px`` of
    back-projection residual or all of them lie outside ``range_m`` (then
    the hypothesis is dropped); when the
    pose solver finds none, the projective result stands without pose.
    ``solutions``: all projective homographies of the best pair (for the
    rigidity check before the pose).  ``shapes``: the ellipses of ``conics``
    (:func:`~invariant_recognition.invariants.concentric.ellipse_shapes`), computed here
    when not given.  Returns None when no candidate homography exists.
    """
    if not projective:
        return None
    scored = projective
    rigid_stage = model.is_metric and (intrinsics is not None or (params.self_calibrate and edgels is not None))
    if rigid_stage:
        if max(item[0] for item in projective) < params.projective_min_score:
            return None
        if intrinsics is not None:
            if not _may_be_rigid(solutions, intrinsics, params):
                return None
            counts.pose_solves += 1
            with counts.timing("pose"):
                poses = _rigid_poses(hyp, model, conics, intrinsics.K, params, solutions, None)
            if poses:
                # Both checks before any edge is looked at: most clutter ends here.
                if min(pose.residual for pose, _ in poses) > params.max_pose_residual_px:
                    return None  # no rigid view of the model makes this image pair
                near, far = params.range_m
                poses = [item for item in poses if near <= item[0].origin_distance <= far]
                if not poses:
                    return None  # only views outside the working range
                scored = _score_all(_pose_homographies(_plausible(poses, params), model, True), model, conics,
                                    intrinsics, edgels, params)
        else:
            counts.pose_solves += 1
            scored = _self_calibrated(hyp, model, conics, edgels, params, solutions, counts)
            if not scored:
                return None
    if scored is projective:  # the projective result stands: measured again at full sampling, with the next pairs
        candidates = _projective_candidates_many([(hyp, model)], conics, params, [solutions])[0]
        scored = _score_all(candidates, model, conics, intrinsics, edgels, params)
    # Candidates the image supports about equally well (within the margin of
    # the top score) are told apart by the proposer's order: for poses the
    # solver's back-projection ranking, which is finer than edge support.
    top = max(item[0] for item in scored)
    near = [item for item in scored if item[0] >= top - params.alternative_margin]
    score, found, best, supports = near[0]
    alternatives = tuple(c.pose for _, _, c, _ in near[1:] if c.pose is not None and not _same_pose(c.pose, best.pose))
    correspondences = dict(hyp.correspondences)
    _extend_correspondences(correspondences, best.H, model, conics, params.verification,
                            ellipse_shapes(conics) if shapes is None else shapes)
    return _Verified(
        hypothesis=hyp,
        model=model,
        score=score,
        found=found,
        candidate=best,
        supports=tuple(s.support if s.usable else math.nan for s in supports),
        alternatives=_unique_poses(alternatives),
        correspondences=correspondences,
    )


def _self_calibrated(
    hyp: Hypothesis,
    model: Model,
    conics: list[np.ndarray],
    edgels: Edgels,
    params: RecognitionParams,
    solutions: list[PairHomography],
    counts: RecognitionCounts,
) -> list[tuple[float, int, _Candidate, list[ConicSupport]]]:
    """Scores through the rigid poses at the focal length that makes the hypothesis most rigid.

    Without calibration: the best pair's projective homographies give a
    focal length (:func:`.focal.rigid_focal`, principal point at the image
    centre), and the pose candidates at that focal length are refined with
    the focal length free (:func:`.rigid.self_calibrated_pair_poses`,
    :func:`.rigid.focal_refined_poses`, within ``focal_range``), then
    verified as with calibration, each through its own camera.  Their poses
    are not kept (the focal length is a guess).  Empty when no rigid
    candidate exists or when even the best leaves more than
    ``max_self_calibrated_residual_px``.  ``solutions``: the best pair's
    projective homographies.  ``counts`` times the pose solve (stage ``pose``).
    """
    height, width = edgels.index_map.shape
    homographies = [s.H for s in solutions]
    if not homographies:
        return []
    lo, hi = params.focal_range
    focal_range = (lo * width, hi * width)
    with counts.timing("pose"):
        focal, _, _ = rigid_focal(homographies, (width, height), focal_range)
        guess = np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])
        poses = _rigid_poses(hyp, model, conics, guess, params, solutions, focal_range)
    if not poses:
        return []
    if min(pose.residual for pose, _ in poses) > params.max_self_calibrated_residual_px:
        return []  # no rigid view at any focal length near the guess makes this image pair
    plausible = _plausible(poses, params)
    rigid = _score_all(_pose_homographies(plausible, model, False), model, conics, None, edgels, params)
    return [(score, found, _Candidate(cand.H, None, float(camera[0, 0]), pose), supports)
            for (score, found, cand, supports), (pose, camera) in zip(rigid, plausible)]


def _focal_consensus(
    kept: list[_Verified],
    verified: list[_Verified],
    screened: list[_Screened],
    conics: list[np.ndarray],
    edgels: Edgels,
    params: RecognitionParams,
    work: RecognitionCounts,
    budget: "_PoseBudget",
) -> list[_Verified]:
    """``kept`` less the self-calibrated detections inconsistent with the frame's focal length (one camera).

    See ``RecognitionParams.focal_consensus``.  ``verified``: every
    hypothesis verified in the frame; ``screened``: the screened
    hypotheses in verification order,
    from which the hypotheses that a dropped detection kept from
    verification are verified now, within what is left of the frame's
    pose budget (``work`` counts what verification has done, ``budget``
    what it has spent).
    """
    members = [v for v in kept if v.candidate.focal_pose is not None]
    if len(members) < 2:
        return kept
    solutions = {id(item.hypothesis): item.solutions for item in screened}
    shape = edgels.index_map.shape
    residuals: dict[tuple[int, float], float] = {}

    def residual_at(v: _Verified, focal: float) -> float:
        """What ``v`` leaves at ``focal`` (px): its own pose carried there (cheap, an upper bound), or when that is
        over the limit, the pose solved afresh at that camera."""
        if focal == v.candidate.focal_px:
            return v.candidate.focal_pose.residual
        key = (id(v), focal)
        if key not in residuals:
            value = _refocused_residual(v, focal, conics, shape)
            if value > limit(v):
                value = min(value, _residual_at_focal(v.hypothesis, v.model, conics, focal, shape, params,
                                                      solutions.get(id(v.hypothesis), [])))
            residuals[key] = value
        return residuals[key]

    def limit(v: _Verified) -> float:
        return max(params.focal_consensus_ratio * v.candidate.focal_pose.residual, params.focal_consensus_floor_px)

    def consistent(v: _Verified, focal: float) -> bool:
        return residual_at(v, focal) <= limit(v)

    def rank(focal: float) -> tuple[int, int, float]:
        agree = [v for v in members if consistent(v, focal)]
        return len(agree), sum(v.found for v in agree), -sum(residual_at(v, focal) for v in agree)

    focal = max((v.candidate.focal_px for v in members), key=rank)
    dropped = [v for v in members if not consistent(v, focal)]
    if not dropped:
        return kept
    out = [v for v in kept if not any(v is d for d in dropped)]
    claimed = {i for v in out for i in v.correspondences.values()}
    freed = {i for v in dropped for i in v.correspondences.values()} - claimed
    tried = {id(v.hypothesis) for v in verified}
    for hyp, model, projective, sols, _ in screened:
        used = set(hyp.correspondences.values())
        if id(hyp) in tried or not used & freed or used & claimed:
            continue
        if budget.spent(work):
            break
        work.verified += 1
        posed = work.pose_solves
        with work.timing("verification"):
            result = _verify(hyp, model, conics, None, edgels, params, projective, sols, work)
        accepted = (result is not None and result.score >= params.min_score
                    and (result.candidate.focal_pose is None or consistent(result, focal)))
        budget.count(work.pose_solves > posed, accepted)
        if not accepted:
            continue
        out.append(result)
        claimed |= set(result.correspondences.values())
    return _resolve_conflicts(out)


def _refocused_residual(v: _Verified, focal: float, conics: list[np.ndarray], shape: tuple[int, int]) -> float:
    """Back-projection RMS (px) of ``v``'s self-calibrated pose carried to focal length ``focal`` (px) and refined
    (:func:`.rigid.refocused_pose`; principal point at the centre of an image of ``shape`` = (height, width) px);
    inf when that fails."""
    own, height, width = v.candidate.focal_pose, *shape
    camera = np.array([[v.candidate.focal_px, 0.0, (width - 1) / 2], [0.0, v.candidate.focal_px, (height - 1) / 2],
                       [0.0, 0.0, 1.0]])
    for model_pair, image_pair in _pairs_of(v.hypothesis, v.model, conics, 1):
        try:
            return refocused_pose(camera, own, focal, model_pair, image_pair, UNIT_IN_METRES[v.model.units]).residual
        except GeometryError:
            return math.inf
    return math.inf


def _residual_at_focal(
    hyp: Hypothesis,
    model: Model,
    conics: list[np.ndarray],
    focal: float,
    shape: tuple[int, int],
    params: RecognitionParams,
    solutions: list[PairHomography],
) -> float:
    """Back-projection RMS (px) of the hypothesis' best rigid pose at focal length ``focal`` (px), held fixed.

    The camera is the self-calibrated one (square pixels, principal point
    at the centre of an image of ``shape`` = (height, width) px); inf when
    no pose is found.
    """
    height, width = shape
    camera = np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])
    poses = _rigid_poses(hyp, model, conics, camera, params, solutions, None)
    return min((pose.residual for pose, _ in poses), default=math.inf)


def _plausible(
    poses: list[tuple[PlanePose, np.ndarray]], params: RecognitionParams
) -> list[tuple[PlanePose, np.ndarray]]:
    """The ``(pose, K)`` candidates worth verifying: residual within ``alternative_residual_px`` or the best's."""
    limit = max(params.alternative_residual_px, min(pose.residual for pose, _ in poses))
    return [item for item in poses if item[0].residual <= limit]


def _pose_homographies(poses: list[tuple[PlanePose, np.ndarray]], model: Model, keep_pose: bool) -> list[_Candidate]:
    """Candidates ``K [s r1, s r2, t]`` (unit norm) of ``(pose, K)`` pairs, the pose kept when ``keep_pose``."""
    scale = UNIT_IN_METRES[model.units]
    out = []
    for pose, camera in poses:
        # Without homography_from_pose's checks: the poses are the solvers' own (rotations, finite translations,
        # checked cameras); only a non-finite result goes through them, which then say why.
        h = plane_homography(camera, pose.R, pose.t, scale)
        if not np.isfinite(h).all():
            h = homography_from_pose(camera, pose.R, pose.t, scale)
        out.append(_Candidate(h / vector_norm(h.ravel()), pose if keep_pose else None))
    return out


def _score_all(
    candidates: list[_Candidate],
    model: Model,
    conics: list[np.ndarray],
    intrinsics: Intrinsics | None,
    edgels: Edgels | None,
    params: RecognitionParams,
) -> list[tuple[float, int, _Candidate, list[ConicSupport]]]:
    """``(score, found, candidate, supports)`` per candidate of ``model``, in the proposer's order (see
    :func:`_score_groups`)."""
    return _score_groups([(candidates, model)], conics, intrinsics, edgels, params)[0]


def _score_groups(
    groups: list[tuple[list[_Candidate], Model]],
    conics: list[np.ndarray],
    intrinsics: Intrinsics | None,
    edgels: Edgels | None,
    params: RecognitionParams,
    verification: VerificationParams | None = None,
) -> list[list[tuple[float, int, _Candidate, list[ConicSupport]]]]:
    """Per group ``(candidates, model)``: ``(score, found, candidate, supports)`` per candidate, in order.

    ``verification``: how the conics are checked (default ``params.verification``).

    Each model conic projected through a candidate's ``H`` (``H^-T C H^-1``)
    is checked against the edgels, the projected conics of all candidates
    of all groups in one pass (:func:`.verification.conic_edge_supports`;
    each conic's support is its own, whatever else is in the pass), or
    without edgels against the detected conics
    (:func:`.verification.conic_set_support`); a singular ``H`` supports none.
    """
    projected = [_projected_many([cand.H for cand in candidates], model) for candidates, model in groups]
    flat = [c for group in projected for conics_k in group if conics_k is not None for c in conics_k]
    checks = params.verification if verification is None else verification
    if edgels is not None:
        found_all = conic_edge_supports(flat, edgels, intrinsics, checks) if flat else []
    else:
        found_all = [conic_set_support(c, conics, checks) for c in flat]
    out, start = [], 0
    for (candidates, model), group in zip(groups, projected):
        scored = []
        for cand, conics_k in zip(candidates, group):
            if conics_k is None:
                supports = [ConicSupport(0.0, 0.0, True) for _ in model.conics]
            else:
                supports = found_all[start:start + len(conics_k)]
                start += len(conics_k)
            usable = [s.support for s in supports if s.usable]
            score = float(np.mean(usable)) if usable else 0.0
            found = sum(1 for s in supports if s.usable and s.support >= params.supported_fraction)
            scored.append((score, found, cand, supports))
        out.append(scored)
    return out


def _pairs_of(
    hyp: Hypothesis, model: Model, conics: list[np.ndarray], count: int
) -> Iterator[tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]]:
    """``(model_pair, image_pair)`` conic matrices of the hypothesis' ``count`` best matches.

    Of a model that has pairs fixing a homography, only those: a concentric pair's homographies are a
    one-parameter family, its one member from :func:`.projective.pair_homographies` arbitrary.
    """
    usable = hyp.matches if model.only_concentric else [m for m in hyp.matches if not m.ratio_only]
    for match in usable[:count]:
        model_pair = (model.conics[match.model_pair[0]], model.conics[match.model_pair[1]])
        image_pair = (conics[match.image_pair[0]], conics[match.image_pair[1]])
        yield model_pair, image_pair


def _best_pair_solutions(
    hypotheses: list[tuple[Hypothesis, Model]], conics: list[np.ndarray]
) -> list[list[PairHomography]]:
    """Per ``(hypothesis, model)``: every homography (model units to undistorted px, no calibration) of its best
    pair (empty if it has none, or a degenerate conic), the pairs of all solved together
    (:func:`.projective.pair_homographies_many`)."""
    firsts = [next(_pairs_of(hyp, model, conics, 1), None) for hyp, model in hypotheses]
    solved = iter(pair_homographies_many([pair for pair in firsts if pair is not None]))
    return [[] if pair is None else (next(solved) or []) for pair in firsts]


def _projective_candidates_many(
    hypotheses: list[tuple[Hypothesis, Model]], conics: list[np.ndarray], params: RecognitionParams,
    best: list[list[PairHomography]],
) -> list[list[_Candidate]]:
    """Per ``(hypothesis, model)``: homographies (model units to undistorted px) from its best pairs alone, no
    calibration: those of ``best`` (its best pair's, :func:`_best_pair_solutions`), then those of its next
    ``pairs_per_hypothesis - 1`` pairs.

    The up to four solutions of one pair map that pair identically, so for a
    model of two conics only the first (best residual) is kept.  The further
    pairs of all hypotheses are solved together (:func:`.projective.pair_homographies_many`).
    """
    rest = [list(_pairs_of(hyp, model, conics, params.pairs_per_hypothesis))[1:] for hyp, model in hypotheses]
    solved = iter(pair_homographies_many([pair for group in rest for pair in group]))
    return [[cand for solutions in [first, *(next(solved) or [] for _ in group)]
             for cand in _candidates_of(model, solutions)] for (_, model), first, group in zip(hypotheses, best, rest)]


def _candidates_of(model: Model, solutions: list[PairHomography]) -> list[_Candidate]:
    """Projective candidates of one pair's homographies: all of them, or for a model of two conics the first
    (they map that pair identically)."""
    return [_Candidate(s.H, None) for s in (solutions[:1] if len(model.conics) == 2 else solutions)]


def _may_be_rigid(solutions: list[PairHomography], intrinsics: Intrinsics, params: RecognitionParams) -> bool:
    """False when the best pair's projective homographies are all far from a rigid view under ``K``.

    True for pairs that fix no unique homography (a repeated pencil
    eigenvalue) and when the pair gives none (the pose solver decides).
    """
    if not solutions or solutions[0].degenerate:
        return True
    return best_non_rigidity([s.H for s in solutions], intrinsics.K) <= params.max_non_rigidity


def _non_rigidity(solutions: list[list[PairHomography]], intrinsics: Intrinsics | None,
                  self_calibration: tuple[tuple[int, int], tuple[float, float]] | None = None) -> list[float]:
    """Per hypothesis, the least non-rigidity of its best pair's homographies under ``K``, all computed at once.

    Without ``intrinsics``, ``self_calibration`` = ``(image size (width, height) px, focal range px)``: the
    least non-rigidity over the focal lengths of the range (:func:`.focal.grid_non_rigidities`).
    0 where :func:`_may_be_rigid` does not judge (a pair with a repeated pencil eigenvalue, or none).
    """
    flat = [s.H for group in solutions if group and not group[0].degenerate for s in group]
    if not flat:
        values = iter(())
    elif intrinsics is not None:
        values = iter(non_rigidities(flat, intrinsics.K).tolist())
    else:
        values = iter(grid_non_rigidities(np.asarray(flat), *self_calibration).tolist())
    return [0.0 if not group or group[0].degenerate else min(next(values) for _ in group) for group in solutions]


def _rigid_poses(
    hyp: Hypothesis,
    model: Model,
    conics: list[np.ndarray],
    K: np.ndarray,
    params: RecognitionParams,
    solutions: list[PairHomography],
    focal_range: tuple[float, float] | None,
) -> list[tuple[PlanePose, np.ndarray]]:
    """``(pose, K_pose)`` candidates for the best pair, best back-projection first (empty if none).

    ``K``: the camera, or with ``focal_range`` (px) a guess whose focal
    length is refined with each pose.  ``solutions``: the best pair's
    projective homographies, reused as the fast poses' starting points.
    With ``refine_pose`` the fast poses (:func:`.rigid.fast_pair_poses`,
    :func:`.rigid.self_calibrated_pair_poses`) stand when their best leaves
    at most ``fast_pose_accept_px`` or more than ``fast_pose_give_up_px``
    (and than the residual limit, which they then fail); otherwise the full
    solver decides, which polishes the candidates that score near its best
    by least squares (needed with fitted, noisy conics).
    """
    for model_pair, image_pair in _pairs_of(hyp, model, conics, 1):
        scale = UNIT_IN_METRES[model.units]
        limit = params.max_pose_residual_px if focal_range is None else params.max_self_calibrated_residual_px
        give_up = max(params.fast_pose_give_up_px, limit)
        try:
            if params.refine_pose:
                fast = None
                if solutions and not solutions[0].degenerate:
                    homographies = [s.H for s in solutions]
                    if focal_range is None:
                        found = fast_pair_poses(K, model_pair, image_pair, scale, math.inf, homographies,
                                                params.unpolished_give_up_px)
                        fast = None if found is None else [(pose, K) for pose in found]
                    else:
                        fast = self_calibrated_pair_poses(K, model_pair, image_pair, scale, focal_range, homographies)
                if fast and not (params.fast_pose_accept_px < fast[0][0].residual <= give_up):
                    return fast
                if fast:
                    K = fast[0][1]  # the full solver starts from the fast poses' focal length
            # Calibrated, concentric circles' closed-form poses face a give-up of their own.
            closed_form_give_up = max(params.closed_form_give_up_px, limit) if focal_range is None else math.inf
            solved = pose_from_conic_pair(K, model_pair, image_pair, scale=scale, refine=params.refine_pose,
                                          give_up_px=closed_form_give_up)
        except GeometryError:
            return []
        poses = [solved.pose, *solved.alternatives]
        if focal_range is None or not params.refine_pose:
            return [(pose, K) for pose in poses]
        return focal_refined_poses(K, model_pair, image_pair, scale, poses, focal_range)
    return []


def _projected_many(homographies: list[np.ndarray], model: Model) -> list[list[np.ndarray] | None]:
    """:func:`_projected` of each of ``homographies``, the stack inverted and mapped at once."""
    if not homographies:
        return []
    try:
        inv = np.linalg.inv(np.stack(homographies))
    except np.linalg.LinAlgError:  # a singular one among them: one at a time
        return [_projected(h, model) for h in homographies]
    mapped = inv.transpose(0, 2, 1)[:, None] @ np.stack(model.conics)[None] @ inv[:, None]
    norms = np.linalg.norm(mapped, axis=(2, 3))
    mapped = (mapped + mapped.transpose(0, 1, 3, 2)) / (2 * norms[:, :, None, None])
    return [list(conics) for conics in mapped]


def _projected(H: np.ndarray, model: Model) -> list[np.ndarray] | None:
    """The model's conics mapped through ``H`` (symmetric, unit norm); None for a singular ``H``."""
    try:
        inv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return None
    projected = []
    for conic in model.conics:
        mapped = inv.T @ conic @ inv
        projected.append((mapped + mapped.T) / (2 * np.linalg.norm(mapped)))
    return projected


def _extend_correspondences(
    correspondences: dict[int, int],
    H: np.ndarray,
    model: Model,
    conics: list[np.ndarray],
    params: VerificationParams,
    shapes: EllipseShapes,
) -> None:
    """Add detected conics lying where ``H`` puts the model's other conics.

    ``shapes``: the ellipses of ``conics``; only those overlapping the
    projected conic's circumscribed circle (centres at most the sum of the
    semi-major axes and ``conic_match_px`` apart) are measured.
    """
    taken = set(correspondences.values())
    for k, conic in enumerate(model.conics):
        if k in correspondences:
            continue
        try:
            projected = transform_conic(conic, H)
            ellipse = matrix_to_ellipse(projected)
            apart = np.hypot(shapes.centres[:, 0] - ellipse.cx, shapes.centres[:, 1] - ellipse.cy)
            with np.errstate(invalid="ignore"):
                near = np.flatnonzero(apart <= shapes.major + max(ellipse.a, ellipse.b) + params.conic_match_px)
            best = min(
                ((conic_distance_px(projected, conics[idx], ellipse), idx) for idx in near.tolist() if idx not in taken),
                default=(math.inf, -1),
            )
        except GeometryError:
            continue
        if best[0] <= params.conic_match_px:
            correspondences[k] = best[1]
            taken.add(best[1])


def _resolve_conflicts(verified: list[_Verified]) -> list[_Verified]:
    """Greedy assignment of image conics to the strongest hypotheses (module docstring)."""
    ranked = sorted(verified, key=lambda v: (-v.found, -v.score, v.hypothesis.distance))
    claimed: set[int] = set()
    kept = []
    for v in ranked:
        used = set(v.correspondences.values())
        if used & claimed:
            continue
        claimed |= used
        kept.append(v)
    kept.sort(key=lambda v: -v.score)
    return kept


def _to_detection(v: _Verified) -> Detection:
    order = sorted(v.correspondences)
    best = v.hypothesis.matches[0]
    return Detection(
        label=v.hypothesis.label,
        model_id=v.hypothesis.model_id,
        score=v.score,
        conics=tuple(v.correspondences[m] for m in order),
        model_conics=tuple(order),
        invariants=best.invariants,
        distance=best.distance,
        homography=v.candidate.H,
        supports=v.supports,
        pose=v.candidate.pose,
        pose_alternatives=v.alternatives,
    )


def _same_pose(a: PlanePose | None, b: PlanePose | None) -> bool:
    """True when two poses agree to 0.5 degree and 1 mm."""
    if a is None or b is None:
        return a is b
    return _rotation_angle_deg(a.R, b.R) < 0.5 and float(np.linalg.norm(a.t - b.t)) < 1e-3


def _rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (degrees) of the rotation taking ``a`` to ``b``."""
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


def _unique_poses(poses: tuple[PlanePose, ...]) -> tuple[PlanePose, ...]:
    out: list[PlanePose] = []
    for pose in poses:
        if not any(_same_pose(pose, kept) for kept in out):
            out.append(pose)
    return tuple(out)
