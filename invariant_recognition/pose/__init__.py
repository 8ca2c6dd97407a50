"""Plane pose from conics (Forsyth et al. §IV and Appendix A).

- :mod:`.homography`: plane-to-image homographies, their decomposition into
  ``(R, t)`` and the :class:`PlanePose` record;
- :mod:`.plane`: slant, tilt and distance as Table IV reports them;
- :mod:`.conic_pair`: pose from a known pair of coplanar conics;
- :mod:`.circle`: pose from one circle of known radius (two-fold ambiguity)
  and its resolution by a second coplanar conic;
- :mod:`.backprojection`: the back-projection score and least-squares
  refinement used to rank candidates.
"""

from .conic_pair import ConicPairPose, homographies_from_conic_pair, pose_from_conic_pair
from .homography import (
    PlanePose,
    homography_from_pose,
    plane_pose_from_homography,
    pose_from_homography,
    rotation_angle,
    rotation_to_quaternion,
)
from .circle import CirclePose, circle_pose, circle_poses
from .plane import optical_axis_depth, plane_gradient, slant_tilt_deg

__all__ = [
    "PlanePose",
    "homography_from_pose",
    "pose_from_homography",
    "plane_pose_from_homography",
    "rotation_to_quaternion",
    "rotation_angle",
    "CirclePose",
    "circle_poses",
    "circle_pose",
    "ConicPairPose",
    "pose_from_conic_pair",
    "homographies_from_conic_pair",
    "plane_gradient",
    "slant_tilt_deg",
    "optical_axis_depth",
]
