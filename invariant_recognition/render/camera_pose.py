"""Rigid poses for the renderer: plane frames in the camera optical frame.

A :class:`Pose` maps coordinates of a child frame into its parent frame:
``p_parent = R @ p_child + t`` with ``R`` a 3x3 rotation matrix and ``t`` in
metres.  For a card, the child frame is its plane frame (X, Y on the plane,
Z its normal) and the parent is the camera optical frame of REP 103 (x right,
y down, z forward).  ``R = I`` is a fronto-parallel card whose X runs along
the image x axis and whose Z points away from the camera.

Slant and tilt follow Forsyth et al. (Table IV): the plane is
``z = p x + q y + r`` in camera coordinates, slant ``sigma =
acos((1 + p^2 + q^2)^-1/2)`` (the angle between the plane normal and the
optical axis, in [0, 90) degrees) and tilt ``tau = atan2(q, p)`` (degrees in
(-180, 180]); the *distance* is the paper's ``r``, the depth at which the
optical axis meets the plane.  These are computed by
:mod:`invariant_recognition.pose.plane`, so the renderer's ground truth and
the pose recovered by the pipeline use the same definitions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..errors import GeometryError, InputError
from ..pose.homography import plane_homography as _plane_to_pixels
from ..pose.homography import rotation_to_quaternion
from ..pose.plane import optical_axis_depth, slant_tilt_deg

__all__ = [
    "Pose",
    "PlaneAngles",
    "rotation_about",
    "quaternion_to_rotation",
    "plane_angles",
    "pose_from_plane_angles",
    "plane_homography",
]

#: Planes seen this close to edge-on (normal almost perpendicular to the
#: optical axis) have no finite ``p, q``.
_MIN_NORMAL_Z = 1e-9


@dataclass(frozen=True, eq=False)
class Pose:
    """A rigid transform: ``p_parent = R @ p_child + t`` (``t`` in metres)."""

    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        rot = np.asarray(self.R, dtype=float)
        trans = np.asarray(self.t, dtype=float).reshape(-1)
        if rot.shape != (3, 3) or trans.shape != (3,):
            raise InputError(f"a pose needs R 3x3 and t of 3 values, got {rot.shape} and {trans.shape}")
        if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(trans))):
            raise InputError("pose has NaN or infinite entries")
        if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) <= 0:
            raise InputError(f"R is not a rotation matrix (det {np.linalg.det(rot):.6g})")
        object.__setattr__(self, "R", rot)
        object.__setattr__(self, "t", trans)

    @staticmethod
    def identity() -> "Pose":
        """The identity transform."""
        return Pose(np.eye(3), np.zeros(3))

    def compose(self, child: "Pose") -> "Pose":
        """``self ∘ child``: the pose of ``child``'s frame in ``self``'s parent."""
        return Pose(self.R @ child.R, self.R @ child.t + self.t)

    def inverse(self) -> "Pose":
        """The transform from parent back to child coordinates."""
        return Pose(self.R.T, -self.R.T @ self.t)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Child points (shape ``(n, 3)``, metres) in parent coordinates."""
        return np.asarray(points, dtype=float) @ self.R.T + self.t

    def quaternion_xyzw(self) -> np.ndarray:
        """The rotation as a unit quaternion ``(x, y, z, w)`` with ``w >= 0``."""
        return rotation_to_quaternion(self.R)


@dataclass(frozen=True)
class PlaneAngles:
    """Plane parameters of Forsyth et al. Table IV for one pose.

    ``slant_deg``, ``tilt_deg``: degrees; ``distance``: the paper's ``r``,
    the depth along the optical axis where it meets the plane, metres;
    ``origin_distance``: from the camera centre to the plane frame origin,
    ``|t|``, metres.
    """

    slant_deg: float
    tilt_deg: float
    distance: float
    origin_distance: float


def rotation_about(axis: npt.ArrayLike, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` radians about ``axis`` (right-hand rule)."""
    a = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(a)
    if not norm > 0:
        raise InputError(f"rotation axis must be non-zero, got {a.tolist()}")
    x, y, z = a / norm
    skew = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + math.sin(angle) * skew + (1 - math.cos(angle)) * skew @ skew


def quaternion_to_rotation(quaternion: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion ``(x, y, z, w)`` (normalised first)."""
    q = np.asarray(quaternion, dtype=float)
    norm = np.linalg.norm(q)
    if q.shape != (4,) or not norm > 0:
        raise InputError(f"a quaternion is 4 values, not all zero, got {q.tolist()}")
    x, y, z, w = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def plane_angles(pose: Pose) -> PlaneAngles:
    """Slant, tilt, distance ``r`` and origin distance of the plane ``Z = 0`` of ``pose``.

    With the plane normal ``n = R[:, 2]``, the plane ``n . (x - t) = 0`` is
    ``z = p x + q y + r`` for ``p = -n_x / n_z``, ``q = -n_y / n_z``,
    ``r = n . t / n_z`` (the sign of ``n`` cancels).  Raises
    :class:`GeometryError` for a plane containing the optical axis direction.
    """
    n = pose.R[:, 2]
    if abs(n[2]) < _MIN_NORMAL_Z:
        raise GeometryError(f"plane is parallel to the optical axis (normal {n.tolist()}): no slant/tilt")
    slant, tilt = slant_tilt_deg(n)
    return PlaneAngles(slant, tilt, optical_axis_depth(n, pose.t), float(np.linalg.norm(pose.t)))


def pose_from_plane_angles(slant_deg: float, tilt_deg: float, spin_deg: float, t: np.ndarray) -> Pose:
    """A plane pose with the given slant and tilt, origin at ``t`` (metres).

    The plane normal ``Z`` is ``(-sin s cos τ, -sin s sin τ, cos s)`` (so
    ``p = tan s cos τ``, ``q = tan s sin τ``); ``R`` is the smallest rotation
    taking the optical axis to that normal, after a rotation of ``spin_deg``
    about the card's own normal.  :func:`plane_angles` inverts it.
    """
    if not 0 <= slant_deg < 90:
        raise InputError(f"slant must be in [0, 90) degrees, got {slant_deg}")
    s, tau = math.radians(slant_deg), math.radians(tilt_deg)
    normal = np.array([-math.sin(s) * math.cos(tau), -math.sin(s) * math.sin(tau), math.cos(s)])
    axis = np.cross([0.0, 0.0, 1.0], normal)
    tilt_rot = rotation_about(axis, s) if np.linalg.norm(axis) > 1e-12 else np.eye(3)
    spin = rotation_about([0.0, 0.0, 1.0], math.radians(spin_deg))
    return Pose(tilt_rot @ spin, np.asarray(t, dtype=float))


def plane_homography(K: np.ndarray, pose: Pose, unit: float = 1e-3) -> np.ndarray:
    """Homography from plane coordinates (in ``unit`` metres) to ideal image pixels.

    ``H = K [r1 r2 t] diag(unit, unit, 1)``: a plane point ``(X, Y)`` (e.g. in
    mm for ``unit = 1e-3``) maps to undistorted pixel ``H (X, Y, 1)``, pixel
    centres at integer coordinates.  Normalised so that ``H[2, 2] = 1`` when
    possible.
    """
    hom = _plane_to_pixels(np.asarray(K, dtype=float), pose.R, pose.t, unit)
    if abs(hom[2, 2]) > 1e-12:
        hom = hom / hom[2, 2]
    return hom
