"""``sensor_msgs/CameraInfo`` ⇄ :class:`~invariant_recognition.camera.Intrinsics`.

``K`` (3x3) and ``P`` (3x4) are row-major in the message, in pixels with
pixel centres at integer coordinates; ``D`` holds the coefficients of
``distortion_model`` (``plumb_bob``, ``rational_polynomial``,
``equidistant``).  An empty ``distortion_model`` with an empty (or all-zero)
``D`` means no distortion.  ``R`` (stereo rectification) is not used: this
package undistorts with ``K`` and ``D`` only.

Binning and ROI are applied as ``CameraInfo.msg`` defines them (the ROI is a
window of the full-resolution sensor, then ``binning_x x binning_y`` blocks
are merged), so the returned intrinsics describe the image actually
published.  Pixel centres stay at integer coordinates, so a binned pixel
``j`` is centred on full-resolution ``x_offset + b*j + (b-1)/2``; this is
exact where ``image_geometry`` (which only divides) is off by ``(b-1)/2b`` px.
An uncalibrated message (``K`` all zero) raises
:class:`~invariant_recognition.errors.CalibrationError` and is not used.
"""

from __future__ import annotations

import numpy as np
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Header

from invariant_recognition.camera import DISTORTION_MODELS, Intrinsics
from invariant_recognition.errors import CalibrationError

__all__ = ["IntrinsicsCache", "camera_info_to_intrinsics", "intrinsics_to_camera_info", "is_calibrated"]


def is_calibrated(msg: CameraInfo) -> bool:
    """True unless ``K`` is all zero, ROS's mark of an uncalibrated camera."""
    return bool(np.any(np.asarray(msg.k, dtype=float)))


def camera_info_to_intrinsics(msg: CameraInfo) -> Intrinsics:
    """Intrinsics of the image that ``msg`` describes (binning and ROI applied).

    ``P`` all zero (drivers that fill only ``K``) gives the default ``[K | 0]``.
    Raises CalibrationError when the camera is uncalibrated (``K`` all zero),
    for NaN or infinite entries in ``K``, ``D`` or ``P``, an unknown
    distortion model, a ``D`` of the wrong length for its model, an empty
    model with non-zero ``D``, or an ROI outside the image.
    """
    k = _matrix(msg.k, (3, 3), "K")
    if not np.any(k):
        raise CalibrationError("camera_info is uncalibrated (K is all zero); not used")
    d = _matrix(msg.d, (len(msg.d),), "D")
    p = _matrix(msg.p, (3, 4), "P")
    model = msg.distortion_model
    if model == "":
        if np.any(d):
            raise CalibrationError(f"camera_info has an empty distortion_model but D = {d.tolist()}")
        model, d = "plumb_bob", np.zeros(0)
    width, height, crop_and_bin = _binned_window(msg)
    return Intrinsics(
        width=width,
        height=height,
        K=crop_and_bin @ k,
        D=d,
        distortion_model=model,
        P=None if not np.any(p) else crop_and_bin @ p,
    )


class IntrinsicsCache:
    """:func:`camera_info_to_intrinsics` of the last calibration seen, kept while it stays the same.

    A camera sends the same calibration with every image, and a node reads
    it for every frame: :meth:`get` compares the message's calibration
    fields (size, model, ``D``, ``K``, ``P``, binning, ROI) with the last
    one's and converts only when they differ.  A calibration that cannot
    be used raises its CalibrationError again for every message carrying
    it.  Not thread-safe: one per thread that reads camera_infos.
    """

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._intrinsics: Intrinsics | None = None
        self._error: str | None = None

    def get(self, msg: CameraInfo) -> Intrinsics:
        """The intrinsics of ``msg``, as :func:`camera_info_to_intrinsics` gives them (same errors)."""
        key = _calibration_key(msg)
        if key != self._key:
            self._key = None
            try:
                self._intrinsics, self._error = camera_info_to_intrinsics(msg), None
            except CalibrationError as exc:
                self._intrinsics, self._error = None, str(exc)
            self._key = key
        if self._error is not None:
            raise CalibrationError(self._error)
        assert self._intrinsics is not None
        return self._intrinsics


def _calibration_key(msg: CameraInfo) -> tuple:
    """Every field of ``msg`` that :func:`camera_info_to_intrinsics` reads, as comparable values."""
    roi = msg.roi
    return (int(msg.width), int(msg.height), msg.distortion_model, _number_bytes(msg.d), _number_bytes(msg.k),
            _number_bytes(msg.p), int(msg.binning_x), int(msg.binning_y), int(roi.x_offset), int(roi.y_offset),
            int(roi.width), int(roi.height))


def _number_bytes(values: object) -> bytes:
    """The float64 bytes of a message's number array (numpy array, ``array.array`` or list)."""
    return np.asarray(values, dtype=float).tobytes()


def intrinsics_to_camera_info(intr: Intrinsics, header: Header | None = None) -> CameraInfo:
    """A ``CameraInfo`` for ``intr`` (``R`` identity, no binning, full-image ROI).

    No distortion (empty ``D``) is written as ``plumb_bob`` with five zeros
    (or the model's number of zeros), as camera calibrators do.
    """
    coefficients = intr.D if intr.D.size else np.zeros(DISTORTION_MODELS[intr.distortion_model])
    msg = CameraInfo(
        height=int(intr.height),
        width=int(intr.width),
        distortion_model=intr.distortion_model,
        d=[float(c) for c in coefficients],
        k=intr.K.ravel().astype(float),
        r=np.eye(3).ravel(),
        p=np.asarray(intr.P, dtype=float).ravel(),  # never None: Intrinsics fills in [K | 0]
    )
    if header is not None:
        msg.header = header
    return msg


def _matrix(values: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A message's number array as a float matrix of ``shape``; NaN or wrong size -> CalibrationError."""
    flat = np.asarray(values, dtype=float).ravel()
    if flat.size != int(np.prod(shape)):
        raise CalibrationError(f"camera_info {name} has {flat.size} entries, expected {int(np.prod(shape))}")
    if not np.all(np.isfinite(flat)):
        raise CalibrationError(f"camera_info {name} has NaN or infinite entries: {flat.tolist()}")
    return flat.reshape(shape)


def _binned_window(msg: CameraInfo) -> tuple[int, int, np.ndarray]:
    """Size of the published image and the 3x3 map from sensor pixels to its pixels.

    The map takes full-resolution pixel coordinates ``u`` to
    ``(u - x_offset + 1/2) / binning_x - 1/2`` (same for ``v``), so that a
    conic or camera matrix ``M`` in sensor pixels becomes ``A @ M``.
    """
    bx, by = max(int(msg.binning_x), 1), max(int(msg.binning_y), 1)
    roi = msg.roi
    x0, y0, w, h = int(roi.x_offset), int(roi.y_offset), int(roi.width), int(roi.height)
    if (x0, y0, w, h) == (0, 0, 0, 0):
        w, h = int(msg.width), int(msg.height)
    elif w == 0 or h == 0 or x0 + w > msg.width or y0 + h > msg.height:
        raise CalibrationError(
            f"camera_info roi x={x0} y={y0} {w}x{h} is empty or outside the {msg.width}x{msg.height} image"
        )
    crop_and_bin = np.array(
        [[1.0 / bx, 0.0, (0.5 - x0) / bx - 0.5], [0.0, 1.0 / by, (0.5 - y0) / by - 0.5], [0.0, 0.0, 1.0]]
    )
    return w // bx, h // by, crop_and_bin
