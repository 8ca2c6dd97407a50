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
- :mod:`.params`: :class:`RecognitionParams`; :mod:`.counts`: the work done
  and the seconds of each stage;
- :mod:`.matching`: model-base hits to matches (per-query distances);
- :mod:`.candidates`: the records of hypotheses and candidate
  homographies, and how the candidates are made and scored;
- :mod:`.screening`: which hypotheses are verified, in what order, within
  the frame's budget;
- :mod:`.hypothesis_verification`: one hypothesis verified, projectively
  and through its rigid poses;
- :mod:`.consensus`: the verified hypotheses that stand together;
- :mod:`.recognizer`: the whole step, descriptors in, verified detections
  (label, score, conics, pose) out.
"""

from .focal import non_rigidity, rigid_focal
from .hypotheses import Hypothesis, Match, group_matches, match_from_hit
from .outlines import model_outlines
from .projective import PairHomography, conic_mismatch, pair_homographies
from .rigid import best_non_rigidity, fast_pair_poses
from .counts import RECOGNITION_STAGES, RecognitionCounts
from .matching import query_distance
from .params import RecognitionParams
from .recognizer import Detection, ModelSource, recognize_descriptors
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
