"""Views of the 3-D objects: the two fixed viewpoints of the paper's tables and random views.

A view is the object frame's pose in the camera optical frame (a
:class:`~.camera_pose.Pose`, metres), as :class:`~.scene.Placement` takes it.

- :func:`table_views`: two fixed viewpoints of an object ("view 1" and
  "view 2" of Forsyth et al. Tables VI and VIII: the camera's position and
  orientation change between them).  The camera looks at the object's
  centre (the mean of its face origins) from the side its faces are printed
  for (the object frame's -Z side): view 1 from 20 degrees off the object's
  Z axis along the hinge (both faces of a hinged object equally slanted),
  view 2 from 12 degrees across and 15 degrees along the hinge with the
  image turned by 20 degrees; for the glasses 20 and 35 degrees off the
  glass's axis.  Each is at the nearest distance, in 1 cm steps from 0.2 m,
  that keeps every card inside the image with an 8 px margin.
- :func:`random_object_view`: a random view (:func:`~.trajectory.random_view`)
  in which every face is seen from its printed side at a slant (angle
  between its normal and the optical axis, as Forsyth et al. Table IV
  defines it) of at most ``face_slant_max_deg``.
- :func:`face_views`: each face's slant and whether it is seen from its
  printed side, for a given view.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..camera import Intrinsics
from ..errors import GeometryError, InputError
from .camera_pose import Pose, plane_angles, rotation_about
from .cards import RigidObject
from .trajectory import item_in_camera, look_at, project_outline, random_view

__all__ = [
    "FACE_SLANT_MAX_DEG",
    "FaceView",
    "face_views",
    "object_centre_m",
    "table_views",
    "random_object_view",
]

#: Largest slant of any face in a random view, degrees: the slants the per-plane
#: recognizer is benchmarked at (the recognition bench's scenes reach 65 degrees).
FACE_SLANT_MAX_DEG = 65.0

#: Margin between every card's outline and the image border in a fixed view, px.
_MARGIN_PX = 8.0
#: Distances tried for a fixed view, metres: 0.2 m to 1.5 m in 1 cm steps.
_DISTANCES_M = np.round(np.arange(0.2, 1.5001, 0.01), 2)


class FaceView(NamedTuple):
    """How one face of an object is seen: slant (degrees) and whether from its printed (-Z) side."""

    slant_deg: float
    front: bool


def object_centre_m(item: RigidObject) -> np.ndarray:
    """The mean of the face origins, object frame, metres."""
    return np.mean([face.pose.t for face in item.faces], axis=0)


def face_views(item: RigidObject, pose: Pose) -> list[FaceView]:
    """Each face's :class:`FaceView` when the object frame is at ``pose`` in the camera frame."""
    out = []
    for face in item.faces:
        face_pose = pose.compose(face.pose)
        normal = face_pose.R[:, 2]
        front = float(normal @ face_pose.t) > 0.0  # the camera centre is on the face's -Z side
        out.append(FaceView(plane_angles(face_pose).slant_deg if abs(normal[2]) > 1e-9 else 90.0, front))
    return out


def _camera_direction(off_axis_deg: float, across_deg: float, along_deg: float) -> np.ndarray:
    """Unit vector from the object centre to the camera, object frame.

    ``off_axis_deg`` with ``across_deg = along_deg = 0``: along -Z turned
    toward -Y (along the hinge); otherwise -Z turned by ``across_deg`` about
    Y (across the hinge) and ``along_deg`` about X.
    """
    if across_deg == 0.0 and along_deg == 0.0:
        along_deg = off_axis_deg
    turn = rotation_about([1.0, 0.0, 0.0], math.radians(along_deg)) @ rotation_about([0.0, 1.0, 0.0],
                                                                                       math.radians(across_deg))
    return turn @ np.array([0.0, 0.0, -1.0])


def _fits(intrinsics: Intrinsics, item: RigidObject, pose: Pose) -> bool:
    px = project_outline(intrinsics, item, pose)
    if px is None:
        return False
    w, h = intrinsics.width, intrinsics.height
    return bool(np.all(px >= _MARGIN_PX) and np.all(px[:, 0] <= w - 1 - _MARGIN_PX)
                and np.all(px[:, 1] <= h - 1 - _MARGIN_PX))


def _view_at(intrinsics: Intrinsics, item: RigidObject, direction: np.ndarray, spin_deg: float) -> Pose:
    centre = object_centre_m(item)
    spin = math.radians(spin_deg)
    down = (math.sin(spin), math.cos(spin), 0.0)
    for distance in _DISTANCES_M:
        pose = item_in_camera(look_at(centre + distance * direction, centre, down))
        if _fits(intrinsics, item, pose):
            return pose
    raise GeometryError(f"object {item.name!r} does not fit in a {intrinsics.width}x{intrinsics.height} px image "
                        f"from {_DISTANCES_M[-1]} m")


def table_views(intrinsics: Intrinsics, item: RigidObject) -> tuple[Pose, Pose]:
    """View 1 and view 2 of ``item`` (see the module docstring); :class:`GeometryError` if it cannot fit."""
    if not isinstance(item, RigidObject):
        raise InputError(f"table views are of 3-D objects, got {type(item).__name__} {getattr(item, 'name', item)!r}")
    parallel = all(np.allclose(face.pose.R[:, 2], item.faces[0].pose.R[:, 2]) for face in item.faces)
    if parallel and any(abs(face.pose.t[2] - item.faces[0].pose.t[2]) > 1e-9 for face in item.faces):
        first, second = _camera_direction(20.0, 0.0, 0.0), _camera_direction(35.0, 0.0, 0.0)
    else:
        first, second = _camera_direction(20.0, 0.0, 0.0), _camera_direction(0.0, 12.0, 15.0)
    return _view_at(intrinsics, item, first, 0.0), _view_at(intrinsics, item, second, 20.0)


def random_object_view(
    rng: np.random.Generator,
    intrinsics: Intrinsics,
    item: RigidObject,
    face_slant_max_deg: float = FACE_SLANT_MAX_DEG,
    distance_m: tuple[float, float] = (0.4, 0.8),
    slant_max_deg: float = 60.0,
    tries: int = 200,
) -> Pose:
    """A random view of ``item`` with every face seen from its printed side at most ``face_slant_max_deg`` slanted.

    The object frame's pose is drawn by :func:`~.trajectory.random_view`
    (its Z axis at most ``slant_max_deg`` from the optical axis, its origin
    ``distance_m`` (m) away and anywhere in the image, the whole object
    inside it) until the faces qualify; :class:`GeometryError` after
    ``tries`` draws.
    """
    if not isinstance(item, RigidObject):
        raise InputError(f"object views are of 3-D objects, got {type(item).__name__} {getattr(item, 'name', item)!r}")
    if not 0 < face_slant_max_deg < 90:
        raise InputError(f"face slant limit must be in (0, 90) degrees, got {face_slant_max_deg}")
    for _ in range(tries):
        pose = random_view(rng, intrinsics, item, slant_max_deg, distance_m)
        if all(v.front and v.slant_deg <= face_slant_max_deg for v in face_views(item, pose)):
            return pose
    raise GeometryError(f"no view of {item.name!r} shows every face from the front at slant <= {face_slant_max_deg} deg "
                        f"after {tries} draws")
