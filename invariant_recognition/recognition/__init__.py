"""Recognition with verification (Forsyth et al. §III-A, §III-C, Fig. 5).

- :mod:`.hypotheses`: model-base hits to grouped object hypotheses;
- :mod:`.projective`: plane homographies from one conic-pair correspondence
  (no calibration);
- :mod:`.focal`: the focal length that makes a hypothesis rigid (for
  verification without calibration);
- :mod:`.verification`: back-projected model conics checked against the
  image edges;
- :mod:`.rigid`: is a projective match a rigid view (before the pose), and
  the fast pose from the pair's own homographies;
- :mod:`.outlines`: a recognised model's curves in the camera frame;
- :mod:`.recognizer`: the whole step, descriptors in, verified detections
  (label, score, conics, pose) out.
"""

from .focal import non_rigidity, rigid_focal
from .hypotheses import Hypothesis, Match, group_matches, match_from_hit
from .outlines import model_outlines
from .projective import PairHomography, conic_mismatch, pair_homographies
from .rigid import best_non_rigidity, fast_pair_poses
from .recognizer import (
    RECOGNITION_STAGES,
    Detection,
    ModelSource,
    RecognitionCounts,
    RecognitionParams,
    query_distance,
    recognize_descriptors,
)
from .verification import (
    ConicSupport,
    VerificationParams,
    conic_distance_px,
    conic_edge_support,
    conic_edge_supports,
    conic_set_support,
)

__all__ = [
    "Detection",
    "RecognitionParams",
    "RecognitionCounts",
    "RECOGNITION_STAGES",
    "ModelSource",
    "recognize_descriptors",
    "query_distance",
    "Hypothesis",
    "Match",
    "group_matches",
    "match_from_hit",
    "PairHomography",
    "pair_homographies",
    "conic_mismatch",
    "VerificationParams",
    "ConicSupport",
    "conic_edge_support",
    "conic_edge_supports",
    "conic_set_support",
    "conic_distance_px",
    "model_outlines",
    "best_non_rigidity",
    "fast_pair_poses",
    "rigid_focal",
    "non_rigidity",
]
