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
   hypothesis is dropped here, before any pose is solved (not one whose
   pair fixes no unique homography: its one projective member is
   arbitrary, its pose decides);
2. rigidly, for metric models: with calibration, a hypothesis none of
   whose best pair's homographies is near a rigid view under ``K``
   (:func:`.rigid.best_non_rigidity` above ``max_non_rigidity``) is
   dropped without a pose; otherwise the pose candidates (the pair's own
   homographies made rigid and refined, :func:`.rigid.fast_pair_poses`,
   or when that leaves more than ``fast_pose_accept_px`` the full solver
   :func:`invariant_recognition.pose.conic_pair.pose_from_conic_pair`;
   when the best pair's poses leave more than the residual limit, those
   of the hypothesis' next pairs, up to ``pairs_per_hypothesis``)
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
   (:mod:`.focal`), refined with each pose (and, when that stalls a little
   above the residual limit, from focal lengths spread over
   ``focal_range``), and no pose is reported.  The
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
samples per conic, measured as the order reaches the hypothesis; with
calibration, of a metric model's homographies only those near a rigid view,
:func:`.screening.screen_candidates`) less
non-rigidity and less ``_DISTANCE_WEIGHT`` times the lookup distance, until
``max_pose_solves`` poses have been solved or ``max_failed_poses`` of them
in a row gave no detection, in each of the two kinds of hypothesis of
:class:`.screening.PoseBudget` (best pair concentric or not; with calibration, a hypothesis whose non-rigidity stands
for more than ``max_rigidity_error_px`` of image error on its thinner conic,
:func:`.screening.rigidity_error_px`, is rejected in place of its pose and
counts as a failed one): the cost of a frame is bounded whatever its clutter,
and a frame's true labels, which come first in that order, leave the
budget to the clutter that follows them.  A hypothesis one of whose image
conics an accepted one of at least as many conics explains is skipped
(``skip_explained``), and is not screened when that is known before the
order reaches it; nor is any once the budget is spent.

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

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..camera import Intrinsics
from ..invariants.concentric import IMAGE_TOLERANCE, concentric_pair_flags, ellipse_shapes
from ..conic import conic_matrices
from ..invariants.descriptor import Descriptor, DescriptorKind
from ..detection.edges import Edgels
from ..errors import InputError
from ..modelbase.index import Hit, HitColumns
from ..modelbase.model import Model, PairInvariants
from ..objects.model_file import ObjectSpec
from ..pose.homography import PlanePose
from .candidates import Proposal, Verified, best_pair_solutions
from .consensus import focal_consensus, resolve_conflicts
from .counts import RecognitionCounts
from .hypotheses import Hypothesis, best_hypotheses
from .hypothesis_verification import verify
from .matching import frame_matches, worth_verifying_kind
from .params import RecognitionParams
from .screening import (RIGIDITY_SHORTLIST, PoseBudget, ScreenQueue, rigid_places, rigidity_error_px, screen_candidates,
                        undetermined)

__all__ = ["ModelSource", "Detection", "recognize_descriptors"]


class ModelSource(Protocol):
    """What recognition needs of a model base (``invariant_recognition.modelbase``).

    ``lookup``: hits for each ``(I1, I2)`` row of an ``(n, 2)`` array, one
    list per row, nearest first, at most ``max_hits`` of them (None: all);
    ``get``: the stored entry of a model id.  For 3-D objects
    (:mod:`invariant_recognition.objects.recognition`):
    ``objects_with_faces``: the object models one of whose faces carries
    one of these plane labels; ``circle_objects``: for each
    ``(angle_deg, radius_ratio)`` row of an ``(n, 2)`` array (degrees,
    circle radius over centre distance) measured from two image ellipses,
    the circle object models with a face pair within its tolerances;
    ``has_objects``: whether there are any object models (cheap: recognition
    skips its object stage when there are none).  A source may also answer
    a lookup as columns, ``lookup_columns`` with ``lookup``'s arguments
    giving :class:`~invariant_recognition.modelbase.index.HitColumns` (the
    model base does): recognition then uses it, and builds no hit records.
    """

    def lookup(self, invariants: np.ndarray, kind: str = "I", max_distance: float = 3.0,
               max_hits: int | None = None) -> list[list[Hit]]: ...

    def get(self, key: int | str) -> Model: ...

    def has_objects(self) -> bool: ...

    def objects_with_faces(self, labels: Sequence[str]) -> list[ObjectSpec]: ...

    def circle_objects(self, rows: np.ndarray) -> list[list[ObjectSpec]]: ...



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
    conic_pairs = [desc for desc in descriptors if desc.kind == DescriptorKind.CONIC_PAIR]
    if not conic_pairs:
        return []
    index = np.array([desc.features for desc in conic_pairs], dtype=np.intp).reshape(-1, 2)
    wrong = np.flatnonzero(((index < 0) | (index >= len(mats))).any(axis=1) | (index[:, 0] == index[:, 1]))
    if len(wrong):
        raise InputError(f"descriptor features {conic_pairs[wrong[0]].features} do not index two of the {len(mats)} "
                         "conics")
    rows = np.array([desc.values[:2] for desc in conic_pairs], dtype=float).reshape(-1, 2)
    sigmas = np.array([desc.sigmas[:2] for desc in conic_pairs], dtype=float).reshape(-1, 2)
    work = RecognitionCounts()
    with work.timing("lookup"):
        hits = _hit_columns(model_base, rows, params)
    detections = _recognized(rows, sigmas, index, hits, mats, model_base, intrinsics, edgels, params, work)
    if counts is not None:
        counts.add(work)
    return detections


def _hit_columns(model_base: ModelSource, rows: np.ndarray, params: RecognitionParams) -> HitColumns:
    """The hits of the ``(I1, I2)`` rows as columns: the source's own when it answers so (a
    :class:`~invariant_recognition.modelbase.ModelBase`: ``lookup_columns``), else its hit lists'."""
    lookup_columns = getattr(model_base, "lookup_columns", None)
    if lookup_columns is not None:
        return lookup_columns(rows, "I", params.max_distance, params.max_hits)
    return HitColumns.of(model_base.lookup(rows, "I", params.max_distance, params.max_hits))


def _recognized(
    rows: np.ndarray,
    sigmas: np.ndarray,
    pairs: np.ndarray,
    hits: HitColumns,
    mats: list[np.ndarray],
    model_base: ModelSource,
    intrinsics: Intrinsics | None,
    edgels: Edgels | None,
    params: RecognitionParams,
    work: RecognitionCounts,
) -> list[Detection]:
    """:func:`recognize_descriptors` from the frame's descriptors' ``(I1, I2)`` rows, sigmas and image pairs
    (``(n, 2)`` arrays) and model-base hits; ``work`` counts what is done and times the stages (:data:`RECOGNITION_STAGES`)."""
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
        concentric_image = concentric_pair_flags(shapes, IMAGE_TOLERANCE, pairs[:, 0], pairs[:, 1])
        # An instance seen only through concentric pairs of a model that has other pairs has no homography to
        # verify: its matches are kept as evidence where they join an instance that has one.  A model of nested
        # concentric conics alone is verified through its concentric pairs, once three of its conics are matched
        # pairwise (one ratio, which any ring of the clutter may have, is not enough when it has more).
        # So a ratio-only match of such a model that shares no image conic with one of its other matches can
        # join nothing: it is left out before grouping (the rings of a cluttered frame give many), as are all but
        # each model's matches_per_model nearest.
        found = frame_matches(pairs, rows, sigmas, hits, model_of, entries, concentric_image, params)
        work.matches += found.found
        matches = found.matches
    # Without calibration, rigidity at the most rigid focal length of the range stands in for it.
    self_calibrating = intrinsics is None and params.self_calibrate and edgels is not None
    ranked_by_rigidity = intrinsics is not None or self_calibrating
    with clock("grouping"):
        shortlist = best_hypotheses(
            matches, lambda model_id, ratio_only, triangles: worth_verifying_kind(model_of(model_id), ratio_only,
                                                                                  triangles),
            (RIGIDITY_SHORTLIST if ranked_by_rigidity else 1) * int(params.max_hypotheses))
    with_models = [(hyp, model_of(hyp.model_id)) for hyp in shortlist]
    with clock("homographies"):
        best = best_pair_solutions(with_models, mats)
    # With calibration, a metric hypothesis none of whose homographies is near a rigid view is dropped before
    # it takes one of the max_hypotheses places (its verification would drop it before the pose), and the
    # places go to the most rigid of the others, most triangles of matched pairs first (without calibration,
    # at the most rigid focal length of the range): a true pair whose lookup distance is inflated by a biased
    # edge is still a near-rigid view, clutter rarely is.
    with clock("ranking"):
        with_models, best, rigidity = rigid_places(with_models, best, intrinsics, edgels, params,
                                                    ranked_by_rigidity)
    # The screen tries the best pair's homographies; the next pairs' join them where the projective result stands.
    proposed = [Proposal(hyp, model, candidates, solutions) for (hyp, model), solutions, candidates
                in zip(with_models, best, screen_candidates(with_models, best, intrinsics, params))]
    work.hypotheses += len(proposed)
    # Verified in order of projective score less non-rigidity and lookup distance (a two-conic model's projective
    # score is that of its own two conics, about 1 for any pair of exact conics; the non-rigidity and the
    # distance tell a view of it from clutter), the projective scores measured as the order needs them.
    verified = []
    explained: dict[int, int] = {}

    def is_explained(hyp: Hypothesis) -> bool:
        # One of its image conics is explained by an accepted hypothesis of at least as many conics.
        return params.skip_explained and any(explained.get(i, 0) >= len(hyp.correspondences)
                                             for i in hyp.correspondences.values())

    # A hypothesis found explained when the order reaches it is passed over unscreened: the explained conics only
    # grow, so it would be skipped when reached.
    budget = PoseBudget(params)
    # A kind of hypothesis whose run of failures is spent is skipped until a detection starts a new run: the queue
    # does not screen it meanwhile.
    queue = ScreenQueue(proposed, rigidity, mats, intrinsics, edgels, params, work, is_explained,
                        lambda kind: budget.spent(work, kind))
    reached = iter(queue)
    # The budget is checked before the next hypothesis is asked for: the frame's last ones are not screened.
    while not budget.spent(work):  # the frame's budget: the hypotheses left are the weakest
        screened = next(reached, None)
        if screened is None:
            break
        hyp, model, projective, solutions, _ = screened
        if is_explained(hyp):
            continue
        kind = undetermined(solutions)
        if budget.spent(work, kind):
            continue  # this kind's run of failures has reached the clutter; the other kind's goes on
        if intrinsics is not None and rigidity_error_px(screened, shapes.minor, params) > params.max_rigidity_error_px:
            budget.count(True, False, kind)  # rejected in place of its pose, which would fail
            continue
        work.verified += 1
        posed = work.pose_solves
        with clock("verification"):
            result = verify(hyp, model, mats, intrinsics, edgels, params, projective, solutions, work, shapes)
        accepted = result is not None and result.score >= params.min_score
        budget.count(work.pose_solves > posed, accepted, kind)
        if result is not None and accepted:
            verified.append(result)
            for i in result.correspondences.values():
                explained[i] = max(explained.get(i, 0), len(result.correspondences))
    with clock("consensus"):
        kept = resolve_conflicts(verified)
        if intrinsics is None and edgels is not None and params.focal_consensus:
            kept = focal_consensus(kept, verified, queue.everything(), mats, edgels, params, work, budget)
    return [_to_detection(v) for v in kept]



def _to_detection(v: Verified) -> Detection:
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
