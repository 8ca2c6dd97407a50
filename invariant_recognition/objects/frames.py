"""Object frames in the camera from what the faces of a recognised 3-D object fix.

A label face fixes its whole plane frame, so each one gives the object
frame (:func:`pose_from_faces` averages them); a circle face, or a label
that looks the same turned in its plane, fixes only its normal and centre,
and the object frame then comes from two faces' normals and their centre
vector together (:func:`pose_from_directions`).  Rotations are 3x3,
positions metres, camera optical frame.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from ..pose.homography import PlanePose
from .model_file import ObjectSpec

__all__ = ["pose_from_faces", "pose_from_directions", "rotation_deg", "nearest_rotation"]


def pose_from_faces(face_poses: Sequence[tuple[PlanePose, PlanePose]]) -> PlanePose:
    """The object frame in the camera from ``(face in camera, face in object)`` poses (metres), averaged.

    Each face gives ``R = R_cam R_obj^T``, ``t = t_cam - R t_obj``; the
    rotation is the chordal mean (the rotation nearest the sum), the
    translation the mean of the faces' (each with the mean rotation).
    """
    rotations = [cam.R @ obj.R.T for cam, obj in face_poses]
    rot = nearest_rotation(np.sum(rotations, axis=0))
    t = np.mean([cam.t - rot @ obj.t for cam, obj in face_poses], axis=0)
    return PlanePose.from_rt(rot, t)


def pose_from_directions(spec: ObjectSpec, faces: tuple[int, int], normals: np.ndarray,
                        centres: np.ndarray) -> PlanePose:
    """The object frame in the camera from two circle faces' normals and centres (camera frame, metres).

    The rotation takes the faces' normals and their centre vector in the
    object frame onto the measured ones (least squares over the three
    directions, each normal's sign chosen to fit best: a circle's normal has
    no sign a view fixes); the translation puts the faces' centres on the
    measured ones, on average.  Two coaxial circles on parallel faces fix
    no rotation about their axis: the one returned is the least-squares
    solver's.
    """
    face_poses = [spec.face_pose_m(f) for f in faces]
    p = np.array([fp.t for fp in face_poses])
    z = np.array([fp.R[:, 2] for fp in face_poses])
    u_obj, u_cam = p[1] - p[0], centres[1] - centres[0]
    u_obj = u_obj / (np.linalg.norm(u_obj) or 1.0)
    u_cam = u_cam / (np.linalg.norm(u_cam) or 1.0)
    best: tuple[float, np.ndarray] | None = None
    for s1, s2 in itertools.product((1.0, -1.0), repeat=2):
        obj_dirs = np.array([u_obj, z[0], z[1]])
        cam_dirs = np.array([u_cam, s1 * normals[0], s2 * normals[1]])
        rot = nearest_rotation(cam_dirs.T @ obj_dirs)
        residual = float(np.sum((obj_dirs @ rot.T - cam_dirs) ** 2))
        if best is None or residual < best[0]:
            best = (residual, rot)
    assert best is not None
    rot = best[1]
    t = np.mean(centres - p @ rot.T, axis=0)
    return PlanePose.from_rt(rot, t)


def rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle of the rotation between rotations ``a`` and ``b``, degrees in [0, 180]."""
    return math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(a.T @ b)) - 1.0) / 2.0))))


def nearest_rotation(m: np.ndarray) -> np.ndarray:
    """The rotation nearest ``m`` in the Frobenius norm (its polar factor, determinant +1)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt
