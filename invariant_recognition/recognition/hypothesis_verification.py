"""Verification of one hypothesis: projectively, then through its rigid poses (see :mod:`.recognizer`).

:func:`verify` scores a hypothesis' projective candidates and, for a metric
model with calibration or self-calibration, its rigid poses
(:func:`rigid_poses`) against the frame's edgels, and extends its conic
correspondences to the model conics found where the best candidate puts
them.
"""

from __future__ import annotations

import math

import numpy as np

from ..camera import Intrinsics
from ..invariants.concentric import EllipseShapes, ellipse_shapes
from ..conic import matrix_to_ellipse, transform_conic
from ..detection.edges import Edgels
from ..errors import GeometryError
from ..model_file import UNIT_IN_METRES
from ..modelbase.model import Model
from ..pose.conic_pair import pose_from_conic_pair
from ..pose.homography import PlanePose
from .candidates import (
    Candidate,
    PosedCamera,
    ScoredCandidate,
    Verified,
    pairs_of,
    plausible,
    pose_homographies,
    projective_candidates_many,
    score_all,
)
from .counts import RecognitionCounts
from .focal import rigid_focal
from .hypotheses import Hypothesis
from .params import RecognitionParams
from .projective import PairHomography, pair_homographies
from .rigid import best_non_rigidity, fast_pair_poses, focal_refined_poses, self_calibrated_pair_poses
from .verification import VerificationParams, conic_distance_px, polarity_alternates, unexplained_band_partner

__all__ = ["verify", "rigid_poses"]


def verify(
    hyp: Hypothesis,
    model: Model,
    conics: list[np.ndarray],
    intrinsics: Intrinsics | None,
    edgels: Edgels | None,
    params: RecognitionParams,
    projective: list[ScoredCandidate],
    solutions: list[PairHomography],
    counts: RecognitionCounts,
    shapes: EllipseShapes | None = None,
) -> Verified | None:
    """Verify ``hyp``: projectively first (cheap, ``projective`` holds those scores), then rigidly.

    When a rigid stage follows (a metric model, with calibration or
    self-calibration), a hypothesis whose best projective candidate scores
    below ``projective_min_score`` is dropped before any pose is computed
    (the projective homography of a nearly degenerate pair, e.g. two
    similar ellipses, can be poor where the rigid pose is good, so this
    gate is lower than ``min_score``; a pair that fixes no unique
    homography, a concentric one, is not gated so: its one projective
    member is arbitrary).  With calibration and a metric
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
        # A pair that fixes no unique homography (a concentric one, of a model whose pairs all are) gives one
        # arbitrary member of its one-parameter family, whose edge support says nothing of the view: its pose does.
        determined = not (solutions and solutions[0].degenerate)
        if determined and max(item.score for item in projective) < params.projective_min_score:
            return None
        if intrinsics is not None:
            if not _may_be_rigid(solutions, intrinsics, params):
                return None
            counts.pose_solves += 1
            with counts.timing("pose"):
                poses = rigid_poses(hyp, model, conics, intrinsics.K, params, solutions, None)
            if poses:
                # Both checks before any edge is looked at: most clutter ends here.
                if min(pose.residual for pose, _ in poses) > params.max_pose_residual_px:
                    return None  # no rigid view of the model makes this image pair
                nearest_m, farthest_m = params.range_m
                poses = [item for item in poses if nearest_m <= item[0].origin_distance <= farthest_m]
                if not poses:
                    return None  # only views outside the working range
                scored = score_all(pose_homographies(plausible(poses, params), model, True), model, conics,
                                   intrinsics, edgels, params)
        elif edgels is not None:  # self-calibrated (what a rigid stage without calibration is)
            counts.pose_solves += 1
            scored = _self_calibrated(hyp, model, conics, edgels, params, solutions, counts)
            if not scored:
                return None
    if scored is projective:  # the projective result stands: measured again at full sampling, with the next pairs
        candidates = projective_candidates_many([(hyp, model)], conics, params, [solutions])[0]
        scored = score_all(candidates, model, conics, intrinsics, edgels, params)
    # Candidates the image supports about equally well (within the margin of
    # the top score) are told apart by the proposer's order: for poses the
    # solver's back-projection ranking, which is finer than edge support.
    top = max(item.score for item in scored)
    tied = [item for item in scored if item.score >= top - params.alternative_margin]
    score, found, best, supports = tied[0]
    alternatives = tuple(item.candidate.pose for item in tied[1:] if item.candidate.pose is not None
                         and not _same_pose(item.candidate.pose, best.pose))
    # A match that joined the group without lying where the chosen view puts its model conic explains nothing.
    correspondences = {k: i for k, i in hyp.correspondences.items() if _lies_where_projected(model.conics[k], best.H,
                                                                                            conics[i], params.verification)}
    shapes = ellipse_shapes(conics) if shapes is None else shapes
    _extend_correspondences(correspondences, best.H, model, conics, params.verification, shapes)
    checks = params.verification
    projected = _projected(model, best.H) if checks.band_partners or checks.polarity_alternation else []
    if checks.band_partners and unexplained_band_partner(
            list(correspondences.values()), projected, conics, shapes, checks) is not None:
        return None  # one edge of a band in the image, one outline in the model
    if checks.polarity_alternation and edgels is not None and not polarity_alternates(
            projected, edgels, intrinsics, checks):
        return None  # shades that no one-ink print of the model shows
    return Verified(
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
) -> list[ScoredCandidate]:
    """Scores through the rigid poses at the focal length that makes the hypothesis most rigid.

    Without calibration: the best pair's projective homographies give a
    focal length (:func:`.focal.rigid_focal`, principal point at the image
    centre), and the pose candidates at that focal length are refined with
    the focal length free (:func:`.rigid.self_calibrated_pair_poses`,
    :func:`.rigid.focal_refined_poses`, within ``focal_range``), then
    verified as with calibration, each through its own camera.  Their poses
    are not kept (the focal length is a guess).  The homographies of a pair
    whose conics are thin or far apart for their size are poor, and their
    focal length can lie far outside the basin from which the refinement
    reaches the true one; so when the best pose leaves more than
    ``max_self_calibrated_residual_px`` but less than
    :data:`_RESTART_FACTOR` times it, the poses are solved again from the
    focal lengths of :func:`_focal_restarts` until one start meets the
    limit (each start is one pose solve of the frame's budget).  A pair
    can be about as rigid at a wrong focal length as at the camera's; so
    when no candidate of a hypothesis of more than two conics reaches
    ``min_score`` against the edges, the starts not tried yet are posed
    too, and their candidates within the limit join the scored ones.  Empty when
    no rigid candidate exists or when even the best leaves more than the
    limit.  ``solutions``: the best pair's projective homographies.
    ``counts`` times the pose solves (stage ``pose``).
    """
    height, width = edgels.index_map.shape
    homographies = [s.H for s in solutions]
    if not homographies:
        return []
    lo, hi = params.focal_range
    focal_range = (lo * width, hi * width)
    limit = params.max_self_calibrated_residual_px

    def posed(focal: float) -> list[PosedCamera]:
        return rigid_poses(hyp, model, conics, _centred_camera(focal, width, height), params, solutions, focal_range)

    with counts.timing("pose"):
        focal, _, _ = rigid_focal(homographies, (width, height), focal_range)
        restarts = _focal_restarts(focal, focal_range)
        poses = posed(focal)
        least = min((pose.residual for pose, _ in poses), default=math.inf)
        if limit < least <= _RESTART_FACTOR * limit:
            while restarts and least > limit:
                counts.pose_solves += 1
                again = posed(restarts.pop(0))
                if again and again[0][0].residual < least:
                    poses, least = again, again[0][0].residual
    if not poses or least > limit:
        return []  # no rigid view at any focal length tried makes this image pair
    scored = _scored_self_calibrated(poses, model, conics, edgels, params)
    # A pair can be as rigid at a wrong focal length as at the camera's, which puts the model's other conics
    # off their edges: the starts not tried yet are tried for a view that they support.
    while len(hyp.correspondences) > 2 and restarts and max(item.score for item in scored) < params.min_score:
        counts.pose_solves += 1
        with counts.timing("pose"):
            again = posed(restarts.pop(0))
        if again and again[0][0].residual <= limit:
            scored += _scored_self_calibrated(again, model, conics, edgels, params)
    return scored


def _scored_self_calibrated(
    poses: list[PosedCamera],
    model: Model,
    conics: list[np.ndarray],
    edgels: Edgels,
    params: RecognitionParams,
) -> list[ScoredCandidate]:
    """The plausible self-calibrated ``poses`` scored against the edgels, each with its camera's focal length."""
    worth = plausible(poses, params)
    rigid = score_all(pose_homographies(worth, model, False), model, conics, None, edgels, params)
    return [ScoredCandidate(score, found, Candidate(cand.H, None, float(camera[0, 0]), pose), supports)
            for (score, found, cand, supports), (pose, camera) in zip(rigid, worth)]


#: Self-calibrated poses are solved again from other focal lengths when their best leaves less than this many
#: times ``max_self_calibrated_residual_px`` (a view from a poor starting focal length); clutter mostly leaves more.
_RESTART_FACTOR = 4.0
#: Starting focal lengths tried again: this many, evenly spaced in ``log f`` inside the focal range.
_RESTARTS = 4
#: A restart within this factor of the first guess would repeat it, and is skipped.
_RESTART_APART = 1.25


def _focal_restarts(first: float, focal_range: tuple[float, float]) -> list[float]:
    """Starting focal lengths (px) for another self-calibrated pose solve, nearest the first guess first.

    :data:`_RESTARTS` points evenly spaced in ``log f`` strictly inside
    ``focal_range`` (px), less those within :data:`_RESTART_APART` of
    ``first`` (px).
    """
    lo, hi = focal_range
    step = (math.log(hi) - math.log(lo)) / (_RESTARTS + 1)
    starts = [math.exp(math.log(lo) + k * step) for k in range(1, _RESTARTS + 1)]
    apart = math.log(_RESTART_APART)
    starts = [f for f in starts if abs(math.log(f / first)) > apart]
    return sorted(starts, key=lambda f: abs(math.log(f / first)))


def _centred_camera(focal: float, width: int, height: int) -> np.ndarray:
    """The self-calibrated camera: focal length ``focal`` (px), square pixels, principal point at the centre."""
    return np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])


def _may_be_rigid(solutions: list[PairHomography], intrinsics: Intrinsics, params: RecognitionParams) -> bool:
    """False when the best pair's projective homographies are all far from a rigid view under ``K``.

    True for pairs that fix no unique homography (a repeated pencil
    eigenvalue) and when the pair gives none (the pose solver decides).
    """
    if not solutions or solutions[0].degenerate:
        return True
    return best_non_rigidity([s.H for s in solutions], intrinsics.K) <= params.max_non_rigidity


def rigid_poses(
    hyp: Hypothesis,
    model: Model,
    conics: list[np.ndarray],
    K: np.ndarray,
    params: RecognitionParams,
    solutions: list[PairHomography],
    focal_range: tuple[float, float] | None,
) -> list[PosedCamera]:
    """``(pose, K_pose)`` candidates of the hypothesis' best pair, best back-projection first (empty if none).

    ``K``: the camera, or with ``focal_range`` (px) a guess whose focal
    length is refined with each pose.  ``solutions``: the best pair's
    projective homographies, reused as the fast poses' starting points.
    When the best pair's poses leave more than the residual limit
    (``max_pose_residual_px``, or ``max_self_calibrated_residual_px`` with
    ``focal_range``), the hypothesis' next pairs, up to
    ``pairs_per_hypothesis``, are posed in turn, and the poses of the pair
    that leaves least are returned: one pair's conics can be biased (thin
    ellipses, a narrow band between two edges) or its homographies poor
    where the label's other conics give a good view.
    """
    limit = params.max_pose_residual_px if focal_range is None else params.max_self_calibrated_residual_px
    best: list[PosedCamera] = []
    for n, (model_pair, image_pair) in enumerate(pairs_of(hyp, model, conics, params.pairs_per_hypothesis)):
        own = solutions if n == 0 else _solutions_of(model_pair, image_pair)
        poses = _pair_rigid_poses(model, model_pair, image_pair, K, params, own, focal_range, limit)
        if poses and (not best or poses[0][0].residual < best[0][0].residual):
            best = poses
        if best and best[0][0].residual <= limit:
            break
    return best


def _solutions_of(model_pair: tuple[np.ndarray, np.ndarray],
                  image_pair: tuple[np.ndarray, np.ndarray]) -> list[PairHomography]:
    """The pair's projective homographies (:func:`.projective.pair_homographies`; empty when it has none)."""
    try:
        return pair_homographies(model_pair, image_pair)
    except GeometryError:
        return []


def _pair_rigid_poses(
    model: Model,
    model_pair: tuple[np.ndarray, np.ndarray],
    image_pair: tuple[np.ndarray, np.ndarray],
    K: np.ndarray,
    params: RecognitionParams,
    solutions: list[PairHomography],
    focal_range: tuple[float, float] | None,
    limit: float,
) -> list[PosedCamera]:
    """``(pose, K_pose)`` candidates from one model pair and its image pair, best back-projection first.

    ``solutions``: the pair's projective homographies, the fast poses'
    starting points.  With ``refine_pose`` the fast poses
    (:func:`.rigid.fast_pair_poses`, :func:`.rigid.self_calibrated_pair_poses`)
    stand when their best leaves at most ``fast_pose_accept_px`` or more
    than ``fast_pose_give_up_px`` (and than ``limit``, px, which they then
    fail); otherwise the full solver decides, which polishes the candidates
    that score near its best by least squares (needed with fitted, noisy
    conics).
    """
    scale = UNIT_IN_METRES[model.units]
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


def _projected(model: Model, H: np.ndarray) -> list[np.ndarray]:
    """The model's conics mapped into the image by ``H`` (those ``H`` sends to a degenerate conic left out)."""
    out = []
    for conic in model.conics:
        try:
            out.append(transform_conic(conic, H))
        except GeometryError:
            continue
    return out


def _lies_where_projected(model_conic: np.ndarray, H: np.ndarray, image_conic: np.ndarray,
                          params: VerificationParams) -> bool:
    """Whether ``image_conic`` lies within ``conic_match_px`` (RMS) of ``model_conic`` mapped by ``H``."""
    try:
        projected = transform_conic(model_conic, H)
        return conic_distance_px(projected, image_conic, matrix_to_ellipse(projected)) <= params.conic_match_px
    except GeometryError:
        return False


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
                overlapping = np.flatnonzero(apart <= shapes.major + max(ellipse.a, ellipse.b) + params.conic_match_px)
            best = min(((conic_distance_px(projected, conics[idx], ellipse), idx)
                        for idx in overlapping.tolist() if idx not in taken), default=(math.inf, -1))
        except GeometryError:
            continue
        if best[0] <= params.conic_match_px:
            correspondences[k] = best[1]
            taken.add(best[1])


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
