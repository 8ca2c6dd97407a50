"""The work recognition does in a frame, and the seconds of its stages (:class:`RecognitionCounts`)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

__all__ = ["RECOGNITION_STAGES", "RecognitionCounts"]

#: The stages of recognition whose wall-clock seconds :attr:`RecognitionCounts.seconds` holds, in pipeline order:
#: ``lookup`` (the model-base index), ``matches`` (hits to matches: kinds, per-query distances, the nearest per
#: model), ``grouping`` (matches to ranked hypotheses), ``homographies`` (the shortlist's best-pair homographies),
#: ``ranking`` (their rigidity and the places it gives), ``screen`` (the projective edge test in verification
#: order), ``pose`` (rigid and self-calibrated pose solves), ``verification`` (the edge support of the pose
#: candidates, the full-sampling projective scores, further correspondences) and ``consensus`` (conflicts
#: between detections and, without calibration, the focal-length consensus).
RECOGNITION_STAGES = ("lookup", "matches", "grouping", "homographies", "ranking", "screen", "pose", "verification",
                      "consensus")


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
