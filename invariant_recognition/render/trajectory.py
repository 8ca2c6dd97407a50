"""Where the camera is: random still views and smooth camera trajectories.

Poses (:class:`Pose`) follow the renderer's convention: an *item pose* is
the item's frame (card plane frame, or a 3-D object's frame) in the camera
optical frame (REP 103: x right, y down, z forward, metres).  Trajectories
are built as *camera poses in the world* — the world being the target
item's frame — and converted with :func:`item_in_camera`.

- :func:`random_view`: a random pose with slant at most a limit, at a
  distance in a range, with the whole item inside the (distorted) image and
  optionally clear of other items' image regions;
- :func:`orbit`: the camera circles the target at a fixed slant (angle
  between viewing direction and the card normal), azimuth sweeping, distance
  easing smoothly between two values;
- :func:`fly_by`: the camera moves on a straight line past the target,
  always looking at it.

Both trajectories are smooth in ``k``: position and orientation are smooth
functions of the frame's parameter ``k / (n - 1)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from ..camera import Intrinsics
from ..errors import GeometryError, InputError
from .cards import Card, Item, RigidObject
from .camera_pose import Pose, pose_from_plane_angles

__all__ = [
    "item_outline_m",
    "look_at",
    "orbit",
    "fly_by",
    "item_in_camera",
    "project_outline",
    "random_view",
]

#: Nearest a card point may come to the camera centre along z, metres.
MIN_DEPTH_M = 0.02
_OUTLINE_STEPS = 8


def item_outline_m(item: Item) -> np.ndarray:
    """Points along every card border of ``item`` in its frame, ``(n, 3)`` metres."""
    if isinstance(item, RigidObject):
        return np.vstack([face.pose.apply(_card_outline(face.card)) for face in item.faces])
    return _card_outline(item)


def _card_outline(card: Card) -> np.ndarray:
    corners = card.corners_mm() * 1e-3
    s = np.linspace(0, 1, _OUTLINE_STEPS, endpoint=False)[:, None]
    pts = [p + s * (q - p) for p, q in zip(corners, np.roll(corners, -1, axis=0))]
    flat = np.vstack(pts)
    return np.column_stack([flat, np.zeros(len(flat))])


def look_at(eye: np.ndarray, target: np.ndarray, down: Sequence[float] = (0.0, 1.0, 0.0)) -> Pose:
    """Camera pose in the world: at ``eye``, optical axis through ``target``.

    The image's y axis (down) is as close as possible to ``down`` (world
    direction).  :class:`GeometryError` if the view direction is parallel
    to ``down`` or ``eye == target``.
    """
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    if not np.linalg.norm(z) > 0:
        raise GeometryError(f"camera at {eye.tolist()} cannot look at itself")
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(down, dtype=float), z)
    if np.linalg.norm(x) < 1e-9:
        raise GeometryError(f"view direction {z.tolist()} is parallel to the down hint {list(down)}")
    x /= np.linalg.norm(x)
    return Pose(np.column_stack([x, np.cross(z, x), z]), eye)


def _ease(s: float) -> float:
    """Smooth 0 -> 1 ramp with zero slope at both ends."""
    return (1 - math.cos(math.pi * s)) / 2


def _params(n_frames: int) -> np.ndarray:
    if n_frames < 1:
        raise InputError(f"a trajectory needs at least one frame, got {n_frames}")
    return np.linspace(0.0, 1.0, n_frames) if n_frames > 1 else np.zeros(1)


def orbit(
    n_frames: int,
    distance_m: float = 0.45,
    slant_deg: float = 35.0,
    azimuth_start_deg: float = -60.0,
    azimuth_span_deg: float = 120.0,
    distance_end_m: float | None = None,
    target: Sequence[float] = (0.0, 0.0, 0.0),
) -> list[Pose]:
    """Camera poses in the world circling ``target`` on the -Z side of the card.

    The camera sits at ``distance`` from ``target``, its viewing line
    ``slant_deg`` off the card normal, at azimuth ``start + span * s`` about
    the normal (degrees from +X), with distance easing from ``distance_m``
    to ``distance_end_m`` (default: constant).
    """
    if not 0 <= slant_deg < 90 or distance_m <= 0:
        raise InputError(f"orbit needs slant in [0, 90) deg and distance > 0, got {slant_deg}, {distance_m}")
    end = distance_m if distance_end_m is None else distance_end_m
    tgt = np.asarray(target, dtype=float)
    sl = math.radians(slant_deg)
    poses = []
    for s in _params(n_frames):
        az = math.radians(azimuth_start_deg + azimuth_span_deg * s)
        d = distance_m + (end - distance_m) * _ease(s)
        eye = tgt + d * np.array([math.sin(sl) * math.cos(az), math.sin(sl) * math.sin(az), -math.cos(sl)])
        poses.append(look_at(eye, tgt))
    return poses


def fly_by(
    n_frames: int,
    depth_m: float = 0.5,
    span_m: float = 0.4,
    height_m: float = 0.0,
    target: Sequence[float] = (0.0, 0.0, 0.0),
) -> list[Pose]:
    """Camera poses moving from ``x = -span/2`` to ``+span/2`` at ``z = -depth``, looking at ``target``."""
    if depth_m <= 0:
        raise InputError(f"fly-by depth must be positive, got {depth_m}")
    tgt = np.asarray(target, dtype=float)
    return [look_at(tgt + np.array([-span_m / 2 + span_m * s, height_m, -depth_m]), tgt) for s in _params(n_frames)]


def item_in_camera(camera_in_world: Pose, item_in_world: Pose | None = None) -> Pose:
    """The item's pose in the camera frame, given both poses in the world."""
    item = Pose.identity() if item_in_world is None else item_in_world
    return camera_in_world.inverse().compose(item)


def project_outline(intrinsics: Intrinsics, item: Item, pose: Pose) -> np.ndarray | None:
    """Distorted pixel positions of ``item``'s card borders, or None if any is behind the camera."""
    pts = pose.apply(item_outline_m(item))
    if np.any(pts[:, 2] < MIN_DEPTH_M):
        return None
    hom = pts @ intrinsics.K.T
    ideal = hom[:, :2] / hom[:, 2:3]
    return intrinsics.distort_points(ideal)


def random_view(
    rng: np.random.Generator,
    intrinsics: Intrinsics,
    item: Item,
    slant_max_deg: float = 50.0,
    distance_m: tuple[float, float] = (0.35, 0.7),
    margin_px: float = 8.0,
    avoid: Sequence[np.ndarray] = (),
    tries: int = 400,
) -> Pose:
    """A random pose of ``item`` fully inside the image.

    Slant uniform in ``[0, slant_max_deg]``, tilt and in-plane spin uniform,
    distance of the item origin uniform in ``distance_m``, the origin's
    image position uniform over the image.  ``avoid``: convex hulls (pixel
    polygons, float32 ``(n, 1, 2)``) the item's image must not overlap.
    :class:`GeometryError` after ``tries`` failed draws.
    """
    lo, hi = distance_m
    if not 0 < lo <= hi or not 0 <= slant_max_deg < 90:
        raise InputError(f"need 0 < distance range and slant limit in [0, 90), got {distance_m}, {slant_max_deg}")
    w, h = intrinsics.width, intrinsics.height
    kinv = np.linalg.inv(intrinsics.K)
    for _ in range(tries):
        pixel = rng.uniform([margin_px, margin_px], [w - 1 - margin_px, h - 1 - margin_px])
        ray = kinv @ np.array([*intrinsics.undistort_points(pixel[None])[0], 1.0])
        t = rng.uniform(lo, hi) * ray / np.linalg.norm(ray)
        pose = pose_from_plane_angles(rng.uniform(0, slant_max_deg), rng.uniform(-180, 180), rng.uniform(0, 360), t)
        px = project_outline(intrinsics, item, pose)
        if px is None:
            continue
        if np.any(px < margin_px) or np.any(px[:, 0] > w - 1 - margin_px) or np.any(px[:, 1] > h - 1 - margin_px):
            continue
        hull = cv2.convexHull(px.astype(np.float32))
        if any(cv2.intersectConvexConvex(hull, other)[0] > 0 for other in avoid):
            continue
        return pose
    raise GeometryError(
        f"no view of {getattr(item, 'name', item)!r} fits in {w}x{h} px after {tries} tries "
        f"(distance {distance_m} m, slant <= {slant_max_deg} deg, {len(avoid)} items to avoid)"
    )
