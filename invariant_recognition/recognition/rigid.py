"""Rigid checks of a conic-pair hypothesis: cheap before the pose, fast for the pose.

Two steps sit between the projective verification of a hypothesis and its
pose (:mod:`.recognizer`):

1. :func:`best_non_rigidity`: with calibration a real view of the model
   plane is ``H ~ K [r1, r2, t]``, so the first two columns of ``K^-1 H``
   are orthonormal up to scale for one of the pair's projective
   homographies (:func:`.focal.non_rigidity`, 0 for a rigid view).  It
   costs microseconds; a hypothesis far from rigid (clutter that is only
   projectively like the model) is dropped before any pose is solved.  On
   the recognition benchmark (300 frames, two seeds) most true
   hypotheses stay below 0.18 while the median rejected one is at 0.4, but
   true views of thin ellipses (b 2-3 px) near 60 degrees of slant reach
   0.3-0.55 (the recognizer's limit is 0.6; their pose residual decides).
   Pairs with a repeated pencil eigenvalue (concentric circles) fix ``H``
   only up to a one-parameter family, so they are not judged here.
2. :func:`fast_pair_poses`: the pose from the pair's projective
   homographies made rigid (:func:`invariant_recognition.pose.pose_from_homography`),
   ranked by back-projection and the best ones refined by least squares
   (:func:`invariant_recognition.pose.backprojection.refine_pose`), the
   same polish the full solver
   (:func:`invariant_recognition.pose.conic_pair.pose_from_conic_pair`)
   gives its candidates but without its extra weak-perspective starting
   points and its screening round.  None (use the full solver) when the
   pair is concentric, has no real homography, or when the refined best
   pose still leaves more than ``accept_px`` of residual (the extra
   starting points of the full solver are for exactly those cases:
   nearly circular or very thin members thrown off by noise).

Units: model conics in model units with ``scale`` metres per unit; image
conics in undistorted pixels; ``K`` in pixels; poses in metres (plane
frame in the camera optical frame).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..conic import transform_conic
from ..errors import GeometryError
from ..pose import PlanePose, homographies_from_conic_pair, pose_from_homography
from ..pose.backprojection import BackProjection, refine_pose, score_pose
from .focal import non_rigidity

__all__ = ["best_non_rigidity", "fast_pair_poses"]

# Candidates scoring within (factor x best + margin px) of the best are
# refined, as in the full solver's final round.
_NEAR = (3.0, 0.1)
_ITERATIONS = 20


def best_non_rigidity(homographies: Sequence[np.ndarray], K: np.ndarray) -> float:
    """Smallest :func:`.focal.non_rigidity` of ``homographies`` (plane to undistorted px) under ``K``.

    1.0 (not rigid) when there is no homography.
    """
    return min((non_rigidity(h, K) for h in homographies), default=1.0)


def fast_pair_poses(
    K: np.ndarray,
    model_pair: tuple[np.ndarray, np.ndarray],
    image_pair: tuple[np.ndarray, np.ndarray],
    scale: float,
    accept_px: float,
) -> list[PlanePose] | None:
    """Poses of the plane from one conic pair, best first, or None for the full solver.

    ``model_pair``: two 3x3 model conics (model units, ``scale`` metres per
    unit); ``image_pair``: their images (undistorted px), same order.
    ``accept_px``: largest back-projection RMS (px) of the refined best pose
    for this fast result to stand.  Each pose's ``residual`` is its
    back-projection RMS in px against the image conics.  Ranking as the full
    solver: by residual, doubled (plus a hair) for a plane frame whose Z
    axis points towards the camera.
    """
    to_metres = np.diag([scale, scale, 1.0])
    model = tuple(transform_conic(np.asarray(c, dtype=float), to_metres) for c in model_pair)
    try:
        homographies = homographies_from_conic_pair(model, image_pair)
        data = BackProjection.build(model, image_pair)
    except GeometryError:
        return None
    scored = []
    for hom in homographies:
        try:
            rot, trans = pose_from_homography(K, hom)
        except GeometryError:
            continue
        scored.append((score_pose(data, K, rot, trans), rot, trans))
    if not scored:
        return None
    best = min(item[0] for item in scored)
    polished = []
    for score, rot, trans in scored:
        if score <= _NEAR[0] * best + _NEAR[1]:
            rot, trans = refine_pose(data, K, rot, trans, iterations=_ITERATIONS)
            score = score_pose(data, K, rot, trans)
        polished.append((score, rot, trans))
    polished.sort(key=lambda item: _rank(*item))
    if polished[0][0] > accept_px:
        return None
    return [PlanePose.from_rt(rot, trans, score) for score, rot, trans in polished]


def _rank(score: float, rot: np.ndarray, trans: np.ndarray) -> float:
    """Residual, doubled for a frame whose Z axis points towards the camera (the full solver's convention)."""
    return score if float(rot[:, 2] @ trans) > 0 else 2 * score + 1e-12
