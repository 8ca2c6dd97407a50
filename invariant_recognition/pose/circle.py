"""Plane pose from one circle of known radius (Forsyth et al. Appendix A).

The image ellipse ``c`` (undistorted pixels) and ``K`` define the cone
``Q = K^T c K`` through the camera centre, in normalised camera coordinates
(REP 103 optical frame).  Scaled so that its eigenvalues are
``lambda_a >= lambda_b > 0 > lambda_c`` with orthonormal eigenvectors
``e_a, e_b, e_c`` (``e_c`` the cone axis, pointing forward), the planes that
cut the cone in a circle have normals

    ``n = cos(phi) e_c +/- sin(phi) e_a``,
    ``cos^2(phi) = (lambda_b - lambda_c) / (lambda_a - lambda_c)``,

(Appendix A's rotation about the middle eigenvector, which makes the
``x^2`` and ``y^2`` coefficients equal), at perpendicular distance
``d = rho lambda_b / sqrt(-lambda_a lambda_c)`` for a circle of radius
``rho`` metres, with centre ``d n - d s c (lambda_a - lambda_c) / lambda_b
(c e_a - s e_c)``, ``c = cos(phi)``, ``s = +/- sin(phi)``.  Both signs fit the
ellipse exactly: the two-fold ambiguity of the paper.  A second coplanar
conic resolves it: only the true plane maps its image onto a curve of the
right shape (a circle, or the model conic's axes when those are known).

Frames of the returned poses: ``t`` is the circle centre (metres), the plane
Z axis is the normal pointing away from the camera, and X is the camera x
axis projected onto the plane (the in-plane rotation of a circle is not
observable); ``Y = Z x X``.  A circle seen head-on has ``R = I``, as in
:mod:`invariant_recognition.render`.  ``residual`` is 0: a circle fits its ellipse
exactly, so the fit does not rank the two solutions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..conic import matrix_to_ellipse
from ..errors import GeometryError
from ._checks import as_camera_matrix, as_ellipse_conic, as_positive
from .homography import PlanePose
from .plane import cross3, vector_norm

__all__ = ["CirclePose", "circle_poses", "circle_pose", "circle_frame"]


@dataclass(frozen=True)
class CirclePose:
    """Result of :func:`circle_pose`.

    ``pose``: the chosen solution (the first of :func:`circle_poses` when
    unresolved); ``alternatives``: the other one; ``resolved``: whether a
    second conic chose ``pose``; ``consistency``: per solution (``pose``
    first) the shape mismatch of the second conic on that plane (sum of
    absolute log ratios of semi-axes, dimensionless; ``inf`` when it does not
    map to an ellipse), empty when unresolved.
    """

    pose: PlanePose
    alternatives: tuple[PlanePose, ...]
    resolved: bool
    consistency: tuple[float, ...] = ()


def circle_poses(
    K: np.ndarray, image_conic: np.ndarray, radius: float, scale: float = 1.0
) -> tuple[PlanePose, PlanePose]:
    """Both planes (module docstring) that see a circle of ``radius`` as ``image_conic``.

    ``K``: 3x3 camera matrix, pixels; ``image_conic``: 3x3 ellipse matrix in
    undistorted pixels; ``radius`` in model units, ``scale`` metres per unit.
    The two are equal when the circle is seen head-on.  Raises
    :class:`CalibrationError` for a bad ``K`` and :class:`GeometryError` for
    a conic that is singular or not an ellipse.
    """
    k = as_camera_matrix(K)
    rho = as_positive(radius, "radius") * as_positive(scale, "scale")
    as_ellipse_conic(image_conic, "image conic")
    cone = as_ellipse_conic(k.T @ np.asarray(image_conic, dtype=float) @ k, "image conic (normalised by K)")
    if np.linalg.det(cone) > 0:
        cone = -cone
    vals, vecs = np.linalg.eigh(cone)
    lam_c, lam_b, lam_a = vals
    if not (lam_c < 0 < lam_b):
        raise GeometryError(f"image conic does not define a real elliptic cone (eigenvalues {vals.tolist()})")
    e_c, e_a = vecs[:, 0], vecs[:, 2]
    if e_c[2] < 0:
        e_c = -e_c
    cos = math.sqrt((lam_b - lam_c) / (lam_a - lam_c))
    sin_abs = math.sqrt(max(0.0, (lam_a - lam_b) / (lam_a - lam_c)))
    depth = rho * lam_b / math.sqrt(-lam_a * lam_c)
    poses = []
    for sin in (sin_abs, -sin_abs):
        away = cos * e_c + sin * e_a  # unit normal from the camera towards the plane
        along = cos * e_a - sin * e_c
        centre = depth * away - depth * sin * cos * (lam_a - lam_c) / lam_b * along
        if centre[2] <= 0:
            raise GeometryError(f"circle centre {centre.tolist()} is not in front of the camera")
        poses.append(PlanePose.from_rt(circle_frame(away), centre, 0.0))
    return poses[0], poses[1]


def circle_pose(
    K: np.ndarray,
    image_conic: np.ndarray,
    radius: float,
    *,
    scale: float = 1.0,
    other_image_conic: np.ndarray | None = None,
    other_model_conic: np.ndarray | None = None,
) -> CirclePose:
    """:func:`circle_poses`, resolved by a second coplanar conic when one is given.

    ``other_image_conic``: 3x3 image ellipse (undistorted pixels) of another
    conic on the same plane.  ``other_model_conic``: its 3x3 matrix in model
    units, if known; only its size and shape are used, not its position.
    Without it the other conic is taken to be a circle of unknown radius.
    The solution on which the other conic maps to the closer shape is chosen.
    """
    first, second = circle_poses(K, image_conic, radius, scale)
    if other_image_conic is None:
        if other_model_conic is not None:
            raise GeometryError("other_model_conic was given without other_image_conic")
        return CirclePose(first, (second,), False)
    k = as_camera_matrix(K)
    other = as_ellipse_conic(other_image_conic, "other image conic")
    target = None
    if other_model_conic is not None:
        s = as_positive(scale, "scale")
        model = matrix_to_ellipse(as_ellipse_conic(other_model_conic, "other model conic"))
        target = (model.a * s, model.b * s)
    scores = [_shape_mismatch(k, pose, other, target) for pose in (first, second)]
    if not any(np.isfinite(scores)):
        raise GeometryError("the other conic maps to no ellipse on either plane: it is not coplanar")
    if scores[1] < scores[0]:
        return CirclePose(second, (first,), True, (scores[1], scores[0]))
    return CirclePose(first, (second,), True, (scores[0], scores[1]))


def _shape_mismatch(k: np.ndarray, pose: PlanePose, other: np.ndarray, target: tuple[float, float] | None) -> float:
    """Mismatch of the other image conic, mapped back onto the plane of ``pose``."""
    hom = k @ np.column_stack([pose.R[:, 0], pose.R[:, 1], pose.t])  # plane metres -> pixels
    on_plane = hom.T @ other @ hom
    try:
        ellipse = matrix_to_ellipse(on_plane / np.linalg.norm(on_plane))
    except GeometryError:
        return math.inf
    if target is None:
        return abs(math.log(ellipse.a / ellipse.b))
    return abs(math.log(ellipse.a / target[0])) + abs(math.log(ellipse.b / target[1]))


def circle_frame(z_axis: np.ndarray) -> np.ndarray:
    """Rotation with this Z axis (camera coordinates) and X the camera x axis projected onto the plane."""
    z = z_axis / np.linalg.norm(z_axis)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    if vector_norm(x) < 1e-6:
        x = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x /= vector_norm(x)
    return np.column_stack([x, cross3(z, x), z])
