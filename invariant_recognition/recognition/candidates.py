"""The records of recognition's hypotheses and candidate homographies, and how the candidates are made and scored.

A :class:`Candidate` is one homography (model plane to undistorted pixels)
to verify, projective (from a conic pair's own homographies) or rigid
(``K [s r1, s r2, t]`` of a pose); a :class:`ScoredCandidate` is one with its
edge support.  A :class:`Screened` hypothesis has passed the projective
screen; a :class:`Verified` one has passed verification.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..camera import Intrinsics
from ..detection.edges import Edgels
from ..model_file import UNIT_IN_METRES
from ..modelbase.model import Model
from ..pose.homography import PlanePose, homography_from_pose, plane_homography
from ..pose.plane import vector_norm
from .hypotheses import Hypothesis
from .params import RecognitionParams
from .projective import PairHomography, pair_homographies_many
from .verification import ConicSupport, VerificationParams, conic_edge_supports, conic_set_support

__all__ = [
    "Candidate",
    "ScoredCandidate",
    "Proposal",
    "Screened",
    "Verified",
    "PosedCamera",
    "ConicPairs",
    "pairs_of",
    "best_pair_solutions",
    "candidates_of",
    "projective_candidates_many",
    "pose_homographies",
    "plausible",
    "score_all",
    "score_groups",
    "projected_many",
]

#: A pose and the camera matrix (3x3, px) it was solved under.
PosedCamera = tuple[PlanePose, np.ndarray]
#: A model conic pair and the image conic pair it corresponds to, 3x3 matrices (model units; undistorted px).
ConicPairs = tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Candidate:
    """A homography to verify, and the pose it came from (None if projective).

    ``H``: 3x3, model plane (model units) to undistorted pixels.
    Self-calibrated candidates also carry the focal length (px) of their
    pose's camera and that pose (not reported: the focal length is a guess).
    """

    H: np.ndarray
    pose: PlanePose | None
    focal_px: float | None = None
    focal_pose: PlanePose | None = None


class ScoredCandidate(NamedTuple):
    """A candidate and its edge support: ``score`` the mean support of the usable model conics in [0, 1],
    ``found`` how many of them reach ``supported_fraction``, ``supports`` per model conic."""

    score: float
    found: int
    candidate: Candidate
    supports: list[ConicSupport]


class Proposal(NamedTuple):
    """A hypothesis with a place in the frame's verification: its projective candidates (those of its best
    pair) and all of its best pair's homographies."""

    hypothesis: Hypothesis
    model: Model
    candidates: list[Candidate]
    solutions: list[PairHomography]


class Screened(NamedTuple):
    """A hypothesis past the projective screen: its scored projective candidates, its best pair's
    homographies and their non-rigidity (at the most rigid focal length without calibration; 0 when
    not judged)."""

    hypothesis: Hypothesis
    model: Model
    projective: list[ScoredCandidate]
    solutions: list[PairHomography]
    non_rigidity: float


@dataclass(frozen=True)
class Verified:
    """A verified hypothesis: its best candidate with that candidate's score, model conics found and
    supports (per model conic, NaN where not usable), the other poses as well supported, and its image
    conics by model conic (those the hypothesis matched and those found where the candidate puts the
    model's other conics)."""

    hypothesis: Hypothesis
    model: Model
    score: float
    found: int
    candidate: Candidate
    supports: tuple[float, ...]
    alternatives: tuple[PlanePose, ...]
    correspondences: dict[int, int]


def pairs_of(hyp: Hypothesis, model: Model, conics: list[np.ndarray], count: int) -> Iterator[ConicPairs]:
    """``(model_pair, image_pair)`` conic matrices of the hypothesis' ``count`` best matches.

    Of a model that has pairs fixing a homography, only those: a concentric pair's homographies are a
    one-parameter family, its one member from :func:`.projective.pair_homographies` arbitrary.
    """
    usable = hyp.matches if model.only_concentric else [m for m in hyp.matches if not m.ratio_only]
    for match in usable[:count]:
        model_pair = (model.conics[match.model_pair[0]], model.conics[match.model_pair[1]])
        image_pair = (conics[match.image_pair[0]], conics[match.image_pair[1]])
        yield model_pair, image_pair


def best_pair_solutions(
    hypotheses: list[tuple[Hypothesis, Model]], conics: list[np.ndarray]
) -> list[list[PairHomography]]:
    """Per ``(hypothesis, model)``: every homography (model units to undistorted px, no calibration) of its best
    pair (empty if it has none, or a degenerate conic), the pairs of all solved together
    (:func:`.projective.pair_homographies_many`)."""
    firsts = [next(pairs_of(hyp, model, conics, 1), None) for hyp, model in hypotheses]
    solved = iter(pair_homographies_many([pair for pair in firsts if pair is not None]))
    return [[] if pair is None else _next_solutions(solved) for pair in firsts]


def projective_candidates_many(
    hypotheses: list[tuple[Hypothesis, Model]], conics: list[np.ndarray], params: RecognitionParams,
    best: list[list[PairHomography]],
) -> list[list[Candidate]]:
    """Per ``(hypothesis, model)``: homographies (model units to undistorted px) from its best pairs alone, no
    calibration: those of ``best`` (its best pair's, :func:`best_pair_solutions`), then those of its next
    ``pairs_per_hypothesis - 1`` pairs.

    The up to four solutions of one pair map that pair identically, so for a
    model of two conics only the first (best residual) is kept.  The further
    pairs of all hypotheses are solved together (:func:`.projective.pair_homographies_many`).
    """
    rest = [list(pairs_of(hyp, model, conics, params.pairs_per_hypothesis))[1:] for hyp, model in hypotheses]
    solved = iter(pair_homographies_many([pair for group in rest for pair in group]))
    return [[cand for solutions in [first, *(_next_solutions(solved) for _ in group)]
             for cand in candidates_of(model, solutions)] for (_, model), first, group in zip(hypotheses, best, rest)]


def _next_solutions(solved: Iterator[list[PairHomography] | None]) -> list[PairHomography]:
    """The next pair's homographies of ``solved`` (empty for a pair that gave none)."""
    return next(solved) or []


def candidates_of(model: Model, solutions: list[PairHomography]) -> list[Candidate]:
    """Projective candidates of one pair's homographies: all of them, or for a model of two conics the first
    (they map that pair identically)."""
    return [Candidate(s.H, None) for s in (solutions[:1] if len(model.conics) == 2 else solutions)]


def plausible(poses: list[PosedCamera], params: RecognitionParams) -> list[PosedCamera]:
    """The ``(pose, K)`` candidates worth verifying: residual within ``alternative_residual_px`` or the best's."""
    limit = max(params.alternative_residual_px, min(pose.residual for pose, _ in poses))
    return [item for item in poses if item[0].residual <= limit]


def pose_homographies(poses: list[PosedCamera], model: Model, keep_pose: bool) -> list[Candidate]:
    """Candidates ``K [s r1, s r2, t]`` (unit norm) of ``(pose, K)`` pairs, the pose kept when ``keep_pose``."""
    scale = UNIT_IN_METRES[model.units]
    out = []
    for pose, camera in poses:
        # Without homography_from_pose's checks: the poses are the solvers' own (rotations, finite translations,
        # checked cameras); only a non-finite result goes through them, which then say why.
        h = plane_homography(camera, pose.R, pose.t, scale)
        if not np.isfinite(h).all():
            h = homography_from_pose(camera, pose.R, pose.t, scale)
        out.append(Candidate(h / vector_norm(h.ravel()), pose if keep_pose else None))
    return out


def score_all(
    candidates: list[Candidate],
    model: Model,
    conics: list[np.ndarray],
    intrinsics: Intrinsics | None,
    edgels: Edgels | None,
    params: RecognitionParams,
) -> list[ScoredCandidate]:
    """Each candidate of ``model`` scored, in the proposer's order (see :func:`score_groups`)."""
    return score_groups([(candidates, model)], conics, intrinsics, edgels, params)[0]


def score_groups(
    groups: list[tuple[list[Candidate], Model]],
    conics: list[np.ndarray],
    intrinsics: Intrinsics | None,
    edgels: Edgels | None,
    params: RecognitionParams,
    verification: VerificationParams | None = None,
) -> list[list[ScoredCandidate]]:
    """Per group ``(candidates, model)``: each candidate scored, in order.

    ``verification``: how the conics are checked (default ``params.verification``).

    Each model conic projected through a candidate's ``H`` (``H^-T C H^-1``)
    is checked against the edgels, the projected conics of all candidates
    of all groups in one pass (:func:`.verification.conic_edge_supports`;
    each conic's support is its own, whatever else is in the pass), or
    without edgels against the detected conics
    (:func:`.verification.conic_set_support`); a singular ``H`` supports none.
    """
    projected = [projected_many([cand.H for cand in candidates], model) for candidates, model in groups]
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
            scored.append(ScoredCandidate(score, found, cand, supports))
        out.append(scored)
    return out


def projected_many(homographies: list[np.ndarray], model: Model) -> list[list[np.ndarray] | None]:
    """The model's conics mapped through each of ``homographies`` (``H^-T C H^-1``, symmetric, unit norm; None
    for a singular ``H``), the stack inverted and mapped at once."""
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
