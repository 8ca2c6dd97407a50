"""The verified hypotheses of a frame that stand together: conflicts over image conics, and without
calibration the one focal length of the frame's camera (see :mod:`.recognizer`)."""

from __future__ import annotations

import math

import numpy as np

from ..detection.edges import Edgels
from ..errors import GeometryError
from ..model_file import UNIT_IN_METRES
from ..modelbase.model import Model
from ..pose.homography import PlanePose
from .candidates import Screened, Verified, pairs_of
from .counts import RecognitionCounts
from .hypotheses import Hypothesis
from .hypothesis_verification import rigid_poses, verify
from .params import RecognitionParams
from .projective import PairHomography
from .rigid import refocused_pose
from .screening import PoseBudget, undetermined

__all__ = ["resolve_conflicts", "focal_consensus"]


def resolve_conflicts(verified: list[Verified]) -> list[Verified]:
    """Greedy assignment of image conics to the strongest hypotheses: ranked by the number of supported model
    conics, then score, then lookup distance, each is kept unless one of its image conics is already claimed by
    one kept; the kept, best score first."""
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


def focal_consensus(
    kept: list[Verified],
    verified: list[Verified],
    screened: list[Screened],
    conics: list[np.ndarray],
    edgels: Edgels,
    params: RecognitionParams,
    work: RecognitionCounts,
    budget: PoseBudget,
) -> list[Verified]:
    """``kept`` less the self-calibrated detections inconsistent with the frame's focal length (one camera).

    See ``RecognitionParams.focal_consensus``.  ``verified``: every
    hypothesis verified in the frame; ``screened``: the screened
    hypotheses in verification order,
    from which the hypotheses that a dropped detection kept from
    verification are verified now, within what is left of the frame's
    pose budget (``work`` counts what verification has done, ``budget``
    what it has spent), with a new run of failures allowed.
    """
    members = [v for v in kept if v.candidate.focal_pose is not None]
    if len(members) < 2:
        return kept
    solutions = {id(item.hypothesis): item.solutions for item in screened}
    height, width = edgels.index_map.shape
    shape = (height, width)
    residuals: dict[tuple[int, float], float] = {}

    def residual_at(v: Verified, focal: float) -> float:
        """What ``v`` leaves at ``focal`` (px): its own pose carried there (cheap, an upper bound), or when that is
        over the limit, the pose solved afresh at that camera."""
        own_focal, own_pose = _own_camera(v)
        if focal == own_focal:
            return own_pose.residual
        key = (id(v), focal)
        if key not in residuals:
            value = _refocused_residual(v, focal, conics, shape)
            if value > limit(v):
                value = min(value, _residual_at_focal(v.hypothesis, v.model, conics, focal, shape, params,
                                                      solutions.get(id(v.hypothesis), [])))
            residuals[key] = value
        return residuals[key]

    def limit(v: Verified) -> float:
        return max(params.focal_consensus_ratio * _own_camera(v)[1].residual, params.focal_consensus_floor_px)

    def consistent(v: Verified, focal: float) -> bool:
        return residual_at(v, focal) <= limit(v)

    def rank(focal: float) -> tuple[int, int, float]:
        agree = [v for v in members if consistent(v, focal)]
        return len(agree), sum(v.found for v in agree), -sum(residual_at(v, focal) for v in agree)

    focal = max((_own_camera(v)[0] for v in members), key=rank)
    dropped = [v for v in members if not consistent(v, focal)]
    if not dropped:
        return kept
    out = [v for v in kept if not any(v is d for d in dropped)]
    claimed = {i for v in out for i in v.correspondences.values()}
    freed = {i for v in dropped for i in v.correspondences.values()} - claimed
    tried = {id(v.hypothesis) for v in verified}
    budget.new_run()
    for hyp, model, projective, sols, _ in screened:
        used = set(hyp.correspondences.values())
        if id(hyp) in tried or not used & freed or used & claimed:
            continue
        kind = undetermined(sols)
        if budget.spent(work):
            break
        if budget.spent(work, kind):
            continue
        work.verified += 1
        posed = work.pose_solves
        with work.timing("verification"):
            result = verify(hyp, model, conics, None, edgels, params, projective, sols, work)
        accepted = (result is not None and result.score >= params.min_score
                    and (result.candidate.focal_pose is None or consistent(result, focal)))
        budget.count(work.pose_solves > posed, accepted, kind)
        if result is None or not accepted:
            continue
        out.append(result)
        claimed |= set(result.correspondences.values())
    return resolve_conflicts(out)


def _own_camera(v: Verified) -> tuple[float, PlanePose]:
    """The focal length (px) and pose of a self-calibrated detection's candidate."""
    focal, pose = v.candidate.focal_px, v.candidate.focal_pose
    if focal is None or pose is None:
        raise ValueError(f"detection of {v.hypothesis.label!r} is not self-calibrated")
    return focal, pose


def _refocused_residual(v: Verified, focal: float, conics: list[np.ndarray], shape: tuple[int, int]) -> float:
    """Back-projection RMS (px) of ``v``'s self-calibrated pose carried to focal length ``focal`` (px) and refined
    (:func:`.rigid.refocused_pose`; principal point at the centre of an image of ``shape`` = (height, width) px);
    inf when that fails."""
    (own_focal, own), (height, width) = _own_camera(v), shape
    camera = np.array([[own_focal, 0.0, (width - 1) / 2], [0.0, own_focal, (height - 1) / 2], [0.0, 0.0, 1.0]])
    for model_pair, image_pair in pairs_of(v.hypothesis, v.model, conics, 1):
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
    poses = rigid_poses(hyp, model, conics, camera, params, solutions, None)
    return min((pose.residual for pose, _ in poses), default=math.inf)
