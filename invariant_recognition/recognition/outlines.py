"""Outlines of a recognised model in the camera frame (for RViz/Foxglove markers).

Each model conic (an ellipse in the model's plane units) is sampled and the
samples ``(X, Y, 0)`` on the plane, in metres, are carried into the camera
optical frame (REP 103) by the detection's pose: ``P = R (X, Y, 0) + t``.
"""

from __future__ import annotations

import numpy as np

from ..conic import matrix_to_ellipse, sample_ellipse
from ..errors import GeometryError, InputError
from ..model_file import UNIT_IN_METRES
from ..modelbase.model import Model
from ..pose.homography import PlanePose

__all__ = ["model_outlines"]


def model_outlines(model: Model, pose: PlanePose | None, samples: int = 64) -> list[np.ndarray]:
    """One ``(samples, 3)`` array per model conic: its points in the camera frame, metres.

    Empty when ``pose`` is None or the model is not metric (image-frame
    models have no scale).  Conics that are not real ellipses are skipped.
    """
    if samples < 3:
        raise InputError(f"an outline needs at least 3 samples, got {samples}")
    if pose is None or not model.is_metric:
        return []
    scale = UNIT_IN_METRES[model.units]
    out = []
    for conic in model.conics:
        try:
            plane = sample_ellipse(matrix_to_ellipse(conic), samples) * scale
        except GeometryError:
            continue
        points = np.column_stack([plane, np.zeros(len(plane))])
        out.append(points @ pose.R.T + pose.t)
    return out
