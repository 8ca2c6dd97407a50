"""Back-projection score of a plane pose, and its least-squares refinement.

A pose is scored by mapping points sampled on the model conics (metric plane
coordinates, metres) into the image with ``K [r1, r2, t]`` and measuring
their distance to the image conics (pixels); when image edge points are
given, their distance to the mapped model conics is scored too (the
verification by back-projection of Forsyth et al. §III/§IV).  Distances are
first-order geometric (Sampson) distances ``|x^T c x| / |grad|`` in pixels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..conic import matrix_to_ellipse, sample_ellipse, transform_conic

__all__ = ["BackProjection", "sampson_distances", "score_pose", "refine_pose"]

#: Points sampled on each model conic for scoring and refinement.
SAMPLES_PER_CONIC = 64
#: Edge-point distances are truncated here (pixels) so clutter cannot dominate.
EDGE_TRUNCATION_PX = 3.0


@dataclass(frozen=True)
class BackProjection:
    """Model conics (metres) with the points sampled on them, ready for scoring.

    ``model_conics``: 3x3 matrices in metric plane coordinates;
    ``image_conics``: 3x3 matrices in pixels (unit Frobenius norm);
    ``samples``: per model conic an ``(n, 2)`` array of plane points, metres;
    ``edge_points``: ``(m, 2)`` undistorted image pixels, or ``None``.
    """

    model_conics: tuple[np.ndarray, ...]
    image_conics: tuple[np.ndarray, ...]
    samples: tuple[np.ndarray, ...]
    edge_points: np.ndarray | None = None

    @classmethod
    def build(
        cls,
        model_conics: Sequence[np.ndarray],
        image_conics: Sequence[np.ndarray],
        edge_points: np.ndarray | None = None,
    ) -> "BackProjection":
        """Sample :data:`SAMPLES_PER_CONIC` points on each (ellipse) model conic."""
        samples = tuple(sample_ellipse(matrix_to_ellipse(c), SAMPLES_PER_CONIC) for c in model_conics)
        edges = None if edge_points is None else np.asarray(edge_points, dtype=float).reshape(-1, 2)
        images = tuple(np.asarray(c, dtype=float) / np.linalg.norm(c) for c in image_conics)
        return cls(tuple(np.asarray(c, dtype=float) for c in model_conics), images, samples, edges)


def sampson_distances(conic: np.ndarray, points: np.ndarray) -> np.ndarray:
    """First-order distance (same units as ``points``, shape ``(n, 2)``) to ``conic``."""
    hom = np.column_stack([points, np.ones(len(points))])
    cx = hom @ conic
    value = np.einsum("ij,ij->i", cx, hom)
    grad = 2 * np.linalg.norm(cx[:, :2], axis=1)
    return value / np.maximum(grad, 1e-300)


def score_pose(data: BackProjection, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> float:
    """Back-projection RMS in pixels of the pose ``(R, t)``.

    The RMS distance of the mapped model samples to their image conics; with
    edge points, the mean of that and the RMS truncated distance of each edge
    point to the nearest mapped model conic.
    """
    rms = float(np.sqrt(np.mean(_conic_residuals(data, K, R, t) ** 2)))
    if data.edge_points is None or len(data.edge_points) == 0:
        return rms
    hom = K @ np.column_stack([R[:, 0], R[:, 1], t])
    mapped = [transform_conic(c, hom) for c in data.model_conics]
    dist = np.min(np.abs([sampson_distances(c, data.edge_points) for c in mapped]), axis=0)
    edge_rms = float(np.sqrt(np.mean(np.minimum(dist, EDGE_TRUNCATION_PX) ** 2)))
    return (rms + edge_rms) / 2


def refine_pose(
    data: BackProjection, K: np.ndarray, R: np.ndarray, t: np.ndarray, iterations: int = 20
) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt on the six pose parameters, minimising the sample residuals.

    The rotation is updated multiplicatively (``R <- exp([w]x) R``), the
    translation additively (metres); the Jacobian is by central differences.
    Returns the refined ``(R, t)``; never worse than the start.
    """
    rot, trans = np.array(R, dtype=float), np.array(t, dtype=float)
    res = _conic_residuals(data, K, rot, trans)
    cost = float(res @ res)
    damping = 1e-3
    depth = max(abs(trans[2]), 1e-6)
    steps = np.array([1e-6] * 3 + [1e-6 * depth] * 3)
    for _ in range(iterations):
        jac = np.empty((len(res), 6))
        for j in range(6):
            delta = np.zeros(6)
            delta[j] = steps[j]
            plus = _conic_residuals(data, K, *_apply(rot, trans, delta))
            minus = _conic_residuals(data, K, *_apply(rot, trans, -delta))
            jac[:, j] = (plus - minus) / (2 * steps[j])
        normal = jac.T @ jac
        grad = jac.T @ res
        improved = False
        for _ in range(8):
            lhs = normal + damping * np.diag(np.diag(normal) + 1e-30)
            try:
                delta = -np.linalg.solve(lhs, grad)
            except np.linalg.LinAlgError:
                break
            cand_r, cand_t = _apply(rot, trans, delta)
            cand_res = _conic_residuals(data, K, cand_r, cand_t)
            cand_cost = float(cand_res @ cand_res)
            if cand_cost < cost:
                rot, trans, res, cost = cand_r, cand_t, cand_res, cand_cost
                damping = max(damping / 10, 1e-12)
                improved = True
                break
            damping *= 10
        if not improved or np.abs(delta[:3]).max() < 1e-13:
            break
    return rot, trans


def _apply(rot: np.ndarray, trans: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    step, _ = cv2.Rodrigues(delta[:3].reshape(3, 1))
    return step @ rot, trans + delta[3:]


def _conic_residuals(data: BackProjection, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = []
    for pts, conic in zip(data.samples, data.image_conics):
        cam = pts @ R[:, :2].T + t
        pix = cam @ K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = pix[:, :2] / pix[:, 2:3]
        dist = sampson_distances(conic, uv)
        # Points behind the camera cannot be seen: a large, finite penalty.
        dist = np.where(cam[:, 2] > 0, dist, 1e6)
        out.append(np.nan_to_num(dist, nan=1e6, posinf=1e6, neginf=-1e6))
    return np.concatenate(out)
