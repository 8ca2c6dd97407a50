"""Pinhole camera intrinsics with lens distortion (core type, no ROS).

``K`` is the 3x3 camera matrix in pixels (``fx, 0, cx; 0, fy, cy; 0, 0, 1``)
with pixel centres at integer coordinates; ``D`` the distortion coefficients
of ``distortion_model``, named as in ``sensor_msgs/CameraInfo``:

- ``plumb_bob``: ``k1, k2, p1, p2, k3`` (OpenCV's 5-parameter model),
- ``rational_polynomial``: ``k1, k2, p1, p2, k3, k4, k5, k6``,
- ``equidistant``: ``k1, k2, k3, k4`` (OpenCV's fisheye model).

The camera frame is the optical frame of REP 103: x right, y down, z forward.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .errors import CalibrationError

__all__ = ["DISTORTION_MODELS", "Intrinsics"]

# Iterate the inverse distortion to 1e-10 normalised units: OpenCV's default
# of 5 iterations leaves ~0.01 px near the corners of a strongly distorted lens.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)

#: Number of coefficients each supported distortion model takes.
DISTORTION_MODELS = {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}


@dataclass(frozen=True)
class Intrinsics:
    """Calibration of a pinhole camera.

    ``width, height``: image size in pixels; ``K``: 3x3 camera matrix in
    pixels; ``D``: distortion coefficients (empty or all zero: none);
    ``distortion_model``: a key of :data:`DISTORTION_MODELS`; ``P``: 3x4
    projection matrix of the rectified image (defaults to ``[K | 0]``).
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(0))
    distortion_model: str = "plumb_bob"
    P: np.ndarray | None = None

    def __post_init__(self) -> None:
        k = np.asarray(self.K, dtype=float)
        if k.shape != (3, 3):
            raise CalibrationError(f"K must be 3x3, got shape {k.shape}")
        if not np.all(np.isfinite(k)):
            raise CalibrationError("K has NaN or infinite entries")
        if not np.any(k):
            raise CalibrationError("camera is uncalibrated (K is all zero)")
        if k[0, 0] <= 0 or k[1, 1] <= 0 or k[2, 2] != 1.0:
            raise CalibrationError(f"K is not a camera matrix: fx={k[0, 0]}, fy={k[1, 1]}, K[2,2]={k[2, 2]}")
        if self.width <= 0 or self.height <= 0:
            raise CalibrationError(f"image size must be positive, got {self.width}x{self.height}")
        if self.distortion_model not in DISTORTION_MODELS:
            raise CalibrationError(
                f"unknown distortion model {self.distortion_model!r}; known: {sorted(DISTORTION_MODELS)}"
            )
        d = np.asarray(self.D, dtype=float).ravel()
        if not np.all(np.isfinite(d)):
            raise CalibrationError("distortion coefficients have NaN or infinite entries")
        expected = DISTORTION_MODELS[self.distortion_model]
        if d.size not in (0, expected) and not (self.distortion_model == "plumb_bob" and d.size in (4, 8)):
            raise CalibrationError(
                f"{self.distortion_model} takes {expected} coefficients, got {d.size}"
            )
        p = np.hstack([k, np.zeros((3, 1))]) if self.P is None else np.asarray(self.P, dtype=float)
        if p.shape != (3, 4):
            raise CalibrationError(f"P must be 3x4, got shape {p.shape}")
        object.__setattr__(self, "K", k)
        object.__setattr__(self, "D", d)
        object.__setattr__(self, "P", p)

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return bool(np.any(self.D))

    def undistort_points(self, points: np.ndarray) -> np.ndarray:
        """Map distorted pixel positions (shape ``(n, 2)``) to ideal pinhole pixels.

        The output is in the pixel frame of ``K`` (not normalised
        coordinates), so a conic in the scene stays a conic in the output.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
        if not self.has_distortion or len(pts) == 0:
            return pts.reshape(-1, 2).copy()
        if self.distortion_model == "equidistant":
            out = cv2.fisheye.undistortPoints(pts, self.K, self.D, P=self.K, criteria=_UNDISTORT_CRITERIA)
        else:
            out = cv2.undistortPointsIter(pts, self.K, self.D, None, self.K, _UNDISTORT_CRITERIA)
        return out.reshape(-1, 2)

    def distort_points(self, points: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`undistort_points`: ideal pixels to distorted pixels."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion or len(pts) == 0:
            return pts.copy()
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        norm = np.column_stack([(pts[:, 0] - cx) / fx, (pts[:, 1] - cy) / fy, np.ones(len(pts))])
        zero = np.zeros(3)
        if self.distortion_model == "equidistant":
            out = cv2.fisheye.distortPoints(norm[:, None, :2].copy(), self.K, self.D)
        else:
            out, _ = cv2.projectPoints(norm, zero, zero, self.K, self.D)
        return out.reshape(-1, 2)
