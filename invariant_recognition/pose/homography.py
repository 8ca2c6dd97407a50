"""Plane-to-image homographies and the plane pose they encode.

Frames (docs/architecture.md): the plane frame has X, Y on the plane and Z its normal;
the camera frame is the optical frame of REP 103 (x right, y down, z forward);
a pose ``(R, t)`` maps plane-frame points to camera-frame points,
``P_cam = R P_plane + t``, in metres.  Model coordinates ``(X, Y)`` are in the
model's own units; ``scale`` converts them to metres (0.001 for mm).

With ``K`` the 3x3 camera matrix in pixels, a model point ``(X, Y)`` maps to
the homogeneous pixel ``H (X, Y, 1)`` with ``H = K [scale r1, scale r2, t]``
(``r1, r2`` the first two columns of ``R``).  Pixel centres are at integer
coordinates, as in OpenCV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._checks import finite_array
from ..errors import GeometryError
from ._checks import as_camera_matrix, as_positive
from .plane import cross3, optical_axis_depth, slant_tilt_deg, vector_norm

__all__ = [
    "PlanePose",
    "homography_from_pose",
    "plane_homography",
    "pose_from_homography",
    "plane_pose_from_homography",
    "rotation_to_quaternion",
    "rotation_angle",
]


@dataclass(frozen=True)
class PlanePose:
    """Pose of a model plane in the camera optical frame.

    ``R``: 3x3 rotation, columns are the plane's X, Y, Z axes in camera
    coordinates; ``t``: (3,) plane origin in camera coordinates, metres;
    ``quaternion``: ``R`` as ``(x, y, z, w)`` with ``w >= 0``;
    ``slant_deg``, ``tilt_deg``: Table IV of Forsyth et al. (see
    :mod:`.plane`); ``distance``: the paper's ``r``, the depth in metres at
    which the optical axis meets the plane (not the range to the plane
    origin, which is ``origin_distance = |t|``); ``residual``: how well the
    pose explains its input, as documented by the function that made it
    (back-projection RMS in pixels for the conic solvers, relative
    non-rigidity for :func:`plane_pose_from_homography`).
    """

    R: np.ndarray
    t: np.ndarray
    quaternion: np.ndarray
    slant_deg: float
    tilt_deg: float
    distance: float
    origin_distance: float
    residual: float

    @classmethod
    def from_rt(cls, R: np.ndarray, t: np.ndarray, residual: float = 0.0) -> "PlanePose":
        """Build the record, deriving quaternion, slant, tilt and distances from ``R, t``."""
        rot = np.array(R, dtype=float).reshape(3, 3)
        trans = np.array(t, dtype=float).reshape(3)
        slant, tilt = slant_tilt_deg(rot[:, 2])
        return cls(
            R=rot,
            t=trans,
            quaternion=rotation_to_quaternion(rot),
            slant_deg=slant,
            tilt_deg=tilt,
            distance=optical_axis_depth(rot[:, 2], trans),
            origin_distance=vector_norm(trans),
            residual=float(residual),
        )

    @property
    def normal(self) -> np.ndarray:
        """Unit plane normal (the plane's Z axis) in camera coordinates."""
        return self.R[:, 2].copy()


def homography_from_pose(K: np.ndarray, R: np.ndarray, t: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """``H = K [scale r1, scale r2, t]``: model-plane ``(X, Y, 1)`` to homogeneous pixels.

    ``R`` (3x3 rotation) and ``t`` (3,) metres are the plane pose (module
    docstring); ``scale`` is metres per model unit.  The result is not
    normalised.
    """
    k = as_camera_matrix(K)
    s = as_positive(scale, "scale")
    rot = _as_rotation(R)
    trans = finite_array(np.asarray(t, dtype=float).reshape(-1), (3,), "t", shown=repr(t))
    return plane_homography(k, rot, trans, s)


def plane_homography(K: np.ndarray, R: np.ndarray, t: np.ndarray, scale: float) -> np.ndarray:
    """:func:`homography_from_pose` of float arrays already known to be a camera, a rotation and a
    3-vector, without its checks (the pose solvers' own poses)."""
    return K @ np.column_stack([scale * R[:, 0], scale * R[:, 1], t])


def pose_from_homography(K: np.ndarray, H: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` of the plane from a plane-to-image homography (inverse of the above).

    ``A = K^-1 H / scale`` is split as ``lambda [r1, r2, t]``; ``[r1, r2]`` is
    replaced by the nearest matrix with orthonormal columns (polar factor of
    its SVD), ``lambda = 2 / (sigma1 + sigma2)`` from its singular values, and
    ``r3 = r1 x r2``.  The sign of ``lambda`` is the one that puts the plane
    origin in front of the camera (``t_z > 0``).
    """
    rot, trans, _ = _decompose(K, H, scale)
    return rot, trans


def plane_pose_from_homography(K: np.ndarray, H: np.ndarray, scale: float = 1.0) -> PlanePose:
    """:func:`pose_from_homography` as a :class:`PlanePose`.

    ``residual`` is the non-rigidity ``(sigma1 - sigma2) / (sigma1 + sigma2)``
    of ``K^-1 H``'s first two columns (0 for a homography that a rigid
    plane can produce; dimensionless).
    """
    rot, trans, residual = _decompose(K, H, scale)
    return PlanePose.from_rt(rot, trans, residual)


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix, with ``w >= 0``."""
    m = np.asarray(R, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    # Shepperd: divide by the largest of the four candidate components.
    if trace > max(m[0, 0], m[1, 1], m[2, 2]):
        w = math.sqrt(1.0 + trace) / 2
        q = [(m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w), (m[1, 0] - m[0, 1]) / (4 * w), w]
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        x = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) / 2
        q = [x, (m[0, 1] + m[1, 0]) / (4 * x), (m[0, 2] + m[2, 0]) / (4 * x), (m[2, 1] - m[1, 2]) / (4 * x)]
    elif m[1, 1] >= m[2, 2]:
        y = math.sqrt(1.0 - m[0, 0] + m[1, 1] - m[2, 2]) / 2
        q = [(m[0, 1] + m[1, 0]) / (4 * y), y, (m[1, 2] + m[2, 1]) / (4 * y), (m[0, 2] - m[2, 0]) / (4 * y)]
    else:
        z = math.sqrt(1.0 - m[0, 0] - m[1, 1] + m[2, 2]) / 2
        q = [(m[0, 2] + m[2, 0]) / (4 * z), (m[1, 2] + m[2, 1]) / (4 * z), z, (m[1, 0] - m[0, 1]) / (4 * z)]
    quat = np.array(q)
    quat /= vector_norm(quat)
    return -quat if quat[3] < 0 else quat


def rotation_angle(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle in radians of the rotation ``R1^T R2``, accurate for tiny angles too.

    ``atan2(|sin|, cos)`` from the skew and trace parts; ``arccos`` of the
    trace alone loses everything below about 1e-8 rad.
    """
    rel = np.asarray(R1, dtype=float).T @ np.asarray(R2, dtype=float)
    skew = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]]) / 2
    return math.atan2(float(np.linalg.norm(skew)), (float(np.trace(rel)) - 1) / 2)


def _decompose(K: np.ndarray, H: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray, float]:
    k = as_camera_matrix(K)
    s = as_positive(scale, "scale")
    hom = finite_array(H, (3, 3), "homography")
    a = np.linalg.solve(k, hom)
    a[:, :2] /= s
    u, sv, vt = np.linalg.svd(a[:, :2], full_matrices=False)
    if not sv[1] > 1e-12 * max(sv[0], 1e-300):
        raise GeometryError(f"homography is singular (singular values of K^-1 H[:, :2]: {sv.tolist()})")
    lam = 2.0 / (sv[0] + sv[1])
    cols = u @ vt
    if lam * a[2, 2] < 0:
        lam, cols = -lam, -cols
    rot = np.column_stack([cols[:, 0], cols[:, 1], cross3(cols[:, 0], cols[:, 1])])
    trans = lam * a[:, 2]
    if trans[2] <= 0:
        raise GeometryError(f"homography puts the plane origin on the camera plane (t = {trans.tolist()})")
    return rot, trans, float((sv[0] - sv[1]) / (sv[0] + sv[1]))


def _as_rotation(R: np.ndarray) -> np.ndarray:
    rot = finite_array(R, (3, 3), "R")
    if np.abs(rot.T @ rot - np.eye(3)).max() > 1e-9 or np.linalg.det(rot) < 0:
        raise GeometryError(f"R is not a rotation matrix (R^T R != I or det < 0): {rot.tolist()}")
    return rot
