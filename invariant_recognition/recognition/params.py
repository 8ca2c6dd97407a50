"""The parameters of recognition and verification (:class:`RecognitionParams`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import InputError
from .verification import VerificationParams

__all__ = ["RecognitionParams"]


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
      matches propose projective homographies, and are posed in turn when
      the best one gives no rigid view.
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
      distance); ``max_failed_poses``: once this many poses in a row gave
      no detection, the hypotheses left of that kind are dropped — it
      bounds a cluttered frame, whose clutter fails after its labels are
      found (a frame's labels come first in that order), without limiting a
      frame of many labels.  The two kinds, each with its own run, are the
      hypotheses whose best pair fixes the view and those whose best pair
      is concentric (a ring: clutter rings rank early, and must not end the
      others' run; :class:`.screening.PoseBudget`).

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
    - ``max_rigidity_error_px``: with calibration, a metric hypothesis that
      passed the projective screen is rejected without a pose, and counts
      as a failed pose against ``max_failed_poses``, when its best pair's
      non-rigidity times the semi-minor axis (px) of the thinner of its two
      image conics exceeds this: the non-rigidity that fitting errors of a
      fraction of a pixel give a conic of that size, in pixels; a thin
      ellipse may be far from rigid, a conic several pixels wide that is so
      is no view of the model.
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
    max_rigidity_error_px: float = 2.0
    fast_pose_accept_px: float = 0.1
    fast_pose_give_up_px: float = 0.3
    closed_form_give_up_px: float = 1.5
    unpolished_give_up_px: float = 20.0
    alternative_residual_px: float = 1.5
    range_m: tuple[float, float] = (0.0, math.inf)
    screen_max_samples: int = 32
    max_pose_solves: int = 16
    max_failed_poses: int = 3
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
                     "closed_form_give_up_px", "max_rigidity_error_px"):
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

