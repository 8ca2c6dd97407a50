"""The ``conic_detector`` node: ``image`` + ``camera_info`` → ``conics`` (and ``~/edges``, ``~/debug_image``).

Inputs (sensor-data QoS): ``image`` (``sensor_msgs/Image``, any encoding
``msg_adapters.image`` knows; colour is converted to grey), or with
``image_transport:=compressed`` ``image/compressed``
(``sensor_msgs/CompressedImage``, JPEG or PNG, as image_transport's
compressed plugin publishes it), and
``camera_info`` (``sensor_msgs/CameraInfo``), paired by header stamp within
``slop`` seconds in a buffer of ``queue_size`` per side
(:class:`~.sync.StampPairer`).  An image with no camera_info is dropped
when the buffer fills, with the reason logged.  Stamps going back by more
than ``time_jump_tolerance`` (a bag looped, a driver restarted) start a
new time: what still waits from the old one pairs if its partner comes
before that topic jumps too, and is dropped after; pairing goes on from the
new stamps.

Per pair the node runs the detector stage of
:mod:`invariant_recognition.frame` (as ``invariant-recognition process``
does): :func:`~invariant_recognition.detection.detector.detect_conics` on the grey
image, with the calibration when the camera_info is calibrated and of the
image's size (otherwise without: conics in raw pixels, and the recognizer
gives labels without pose — the reason is logged).

Outputs (reliable, volatile, overridable), each under the image's header:

- ``conics``: ``sensor_msgs/PointCloud2``, one row per conic
  (:mod:`msg_adapters.conics`);
- ``~/edges``: the image's edgels (``PointCloud2``, :mod:`msg_adapters.conics`)
  for the recognizer's verification by back-projection — computed and
  published only while someone subscribes;
- ``~/debug_image``: ``bgr8`` image with the fitted ellipses drawn (green:
  exact conics, yellow: invariant fits) — only while someone subscribes.

Bad input (unknown encoding, data shorter than ``step * height``, images
beyond ``max_image_pixels``, NaN pixels) is logged with the reason
(rate-limited), counted on ``/diagnostics`` and dropped; the node keeps
running.  Frames are processed on a worker thread; when it falls behind,
the oldest waiting pair is dropped and counted.  A lifecycle node: inputs
are ignored unless active (``autostart``, the default, activates it).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2

from msg_adapters.camera_info import IntrinsicsCache
from msg_adapters.conics import conics_to_cloud_bytes, edgels_to_cloud_bytes
from msg_adapters.image import array_to_image, message_to_gray
from msg_adapters.stamps import header_ns

from ..camera import Intrinsics
from ..detection.detector import DetectorParams, detect_conics
from ..detection.edges import Edgels
from ..errors import CalibrationError, InputError
from ..frame import FrameParams
from ..overlays import conics_overlay
from ._direct import DirectFrame
from ._node_base import AUTOSTART, IMAGE_TRANSPORT, TIME_JUMP_TOLERANCE, LifecycleGate, image_topic, NodeKit, input_qos, main_of, output_qos, overrides, publisher_events, subscription_events
from ._worker import Worker, WorkerNode
from .params import ParamSpec
from .sync import Offered, Pair, StampPairer

__all__ = ["PARAMS", "ConicDetectorNode", "main"]

_DEFAULT = FrameParams().detector

PARAMS = (
    ParamSpec("slop", 0.05, "largest stamp difference between an image and its camera_info", unit="s",
              minimum=0.0, maximum=1.0),
    ParamSpec("queue_size", 5, "images (and camera_infos) waiting for a partner, and pairs waiting for the "
              "detector; the oldest is dropped beyond this", minimum=1, maximum=100),
    IMAGE_TRANSPORT,
    ParamSpec("max_image_pixels", 4096 * 4096, "images with more pixels (width x height) are refused", unit="px",
              minimum=256, maximum=_DEFAULT.max_pixels),
    ParamSpec("min_side", _DEFAULT.min_side, "images with a side shorter than this give no conics", unit="px",
              minimum=3, maximum=4096),
    ParamSpec("invariant_fits", _DEFAULT.invariant_fits,
              "also pass curves that are not exact conics on as affine-invariant fits (§III-B)"),
    ParamSpec("merge_duplicates", _DEFAULT.merge_duplicates,
              "merge exact conics found in several chains of one curve"),
    ParamSpec("curvature_correction", _DEFAULT.curvature_correction,
              "refit exact conics to edgels corrected for the smoothing's pull toward the centre of curvature "
              "(false saves that fitting round, and shapes are less accurate)"),
    ParamSpec("optics_blur_sigma", (-1.0 if _DEFAULT.optics_blur_sigma is None else _DEFAULT.optics_blur_sigma),
              "the camera's own blur (Gaussian sigma), corrected for with curvature_correction; 0: not known, "
              "left uncorrected; negative: estimated in each frame from its strong edges",
              unit="px", minimum=-1.0, maximum=5.0),
    ParamSpec("min_arc_coverage_deg", _DEFAULT.min_arc_coverage_deg,
              "an exact ellipse's edgels must cover this much of its parametric angle (a shorter arc is a general "
              "curve); lower it to keep ellipses that are mostly hidden", unit="deg", minimum=0.0, maximum=360.0),
    ParamSpec("group_arcs", _DEFAULT.group_arcs,
              "also find exact ellipses made of two arcs of the general curves (an outline cut by an occluder or "
              "joined to other edges); false saves that search, which costs most in textured images"),
    TIME_JUMP_TOLERANCE,
    AUTOSTART,
)


class ConicDetectorNode(WorkerNode, LifecycleGate, LifecycleNode):
    """The conic detector node (see the module docstring).  ``kwargs`` go to ``rclpy.lifecycle.LifecycleNode``.

    ``downstream``: in the one-process pipeline, called with each frame's
    :class:`~._direct.DirectFrame` (from the worker thread); ``conics`` is
    then published only while someone subscribes to it.
    """

    def __init__(self, name: str = "conic_detector", downstream: Callable[[DirectFrame], None] | None = None,
                 **kwargs) -> None:
        super().__init__(name, **kwargs)
        self._downstream = downstream
        self._kit = NodeKit(self, PARAMS)
        p = self._kit.params
        self._pairer: StampPairer[Image | CompressedImage, CameraInfo] = StampPairer(int(p["queue_size"]), self.slop_ns(),
                                                                   self.jump_tolerance_ns())
        self._worker: Worker[Pair[Image | CompressedImage, CameraInfo]] = Worker(self._kit, "detector", self._process,
                                                                int(p["queue_size"]))
        self._params = self._detector_params()
        self._calibration = IntrinsicsCache()  # read on the worker thread only
        p.on_change(self._changed)
        self._conics = self.create_publisher(PointCloud2, "conics", output_qos(), qos_overriding_options=overrides(), event_callbacks=publisher_events())
        self._edges = self.create_publisher(PointCloud2, "~/edges", output_qos(), qos_overriding_options=overrides(), event_callbacks=publisher_events())
        self._debug = self.create_publisher(Image, "~/debug_image", output_qos(), qos_overriding_options=overrides(), event_callbacks=publisher_events())
        transport = str(p["image_transport"])
        self.create_subscription(CompressedImage if transport == "compressed" else Image, image_topic(self, transport),
                                 self._on_image, input_qos(), qos_overriding_options=overrides(),
                                 event_callbacks=subscription_events())
        self.create_subscription(CameraInfo, "camera_info", self._on_camera_info, input_qos(),
                                 qos_overriding_options=overrides(),
                                 event_callbacks=subscription_events())
        self.autostart(bool(p["autostart"]))

    # --- parameters -----------------------------------------------------------------

    def _detector_params(self) -> DetectorParams:
        p = self._kit.params
        # Fields without a node parameter keep the one-process pipeline's defaults.
        return dataclasses.replace(_DEFAULT, min_side=int(p["min_side"]), max_pixels=int(p["max_image_pixels"]),
                                   invariant_fits=bool(p["invariant_fits"]),
                                   merge_duplicates=bool(p["merge_duplicates"]),
                                   curvature_correction=bool(p["curvature_correction"]),
                                   optics_blur_sigma=_optics_blur(float(p["optics_blur_sigma"])),
                                   min_arc_coverage_deg=float(p["min_arc_coverage_deg"]),
                                   group_arcs=bool(p["group_arcs"]))

    def _changed(self, changed: dict) -> None:
        if "slop" in changed or "queue_size" in changed or "time_jump_tolerance" in changed:
            self._pairer = StampPairer(int(self._kit.params["queue_size"]), self.slop_ns(), self.jump_tolerance_ns())
            self._worker.capacity = int(self._kit.params["queue_size"])
        self._params = self._detector_params()

    # --- inputs ------------------------------------------------------------------------

    def _on_image(self, msg: Image | CompressedImage) -> None:
        if not self.admit(self._kit):
            return
        self._kit.count("received.image")
        self._offer(self._pairer.add_primary(header_ns(msg.header), msg))

    def _on_camera_info(self, msg: CameraInfo) -> None:
        if not self.admit(self._kit):
            return
        self._kit.count("received.camera_info")
        self._offer(self._pairer.add_secondary(header_ns(msg.header), msg))

    def _offer(self, result: Offered[Image, CameraInfo]) -> None:
        pairs, dropped, jump = result
        if jump is not None:
            self.time_jumped(jump, "what waits from the old time pairs until both topics have jumped; pairing goes "
                             "on from the new stamps")
        for item in dropped:
            what = "image" if item.side == "primary" else "camera_info"
            self._kit.reject(f"unpaired_{what}",
                             f"dropped {what} stamped {item.stamp_ns} ns: {item.reason}")
        self._kit.depth("pairing", sum(self._pairer.depths))
        for pair in pairs:
            self._worker.submit(pair)

    # --- the frame -----------------------------------------------------------------------

    def _process(self, pair: Pair[Image | CompressedImage, CameraInfo]) -> None:
        start = time.perf_counter()
        image = pair.primary
        limit = int(self._kit.params["max_image_pixels"])
        if isinstance(image, Image):
            _check_size(int(image.width), int(image.height), limit)
        elif len(image.data) > limit * 2:  # more bytes than 16-bit pixels of the largest image
            raise InputError(f"compressed image of {len(image.data)} bytes is larger than max_image_pixels = {limit} "
                             "allows")
        grey = message_to_gray(image)
        if isinstance(image, CompressedImage):
            _check_size(grey.shape[1], grey.shape[0], limit)
        intrinsics = self._intrinsics(pair.secondary, grey.shape)
        t_convert = time.perf_counter()
        params = self._params
        found = detect_conics(grey, intrinsics, params)
        for stage, ms in found.timings_ms.items():
            self._kit.record(f"detect.{stage}", ms)
        self.hand_on(lambda: DirectFrame(image.header, pair.secondary, found.conics,
                                         found.edges if found.conics else None, image=grey),
                     self._conics, lambda: conics_to_cloud_bytes(image.header, found.conics), "conics")
        if self._edges.get_subscription_count() > 0:
            # As invariant_recognition.frame.process_frame: the edgels the conics were
            # found in, for verification (none when no conic was found).
            edgels = found.edges if found.conics else None
            self._edges.publish(edgels_to_cloud_bytes(image.header, edgels) if edgels is not None
                                else _empty_edges(image.header))
        if self._debug.get_subscription_count() > 0:
            self._debug.publish(array_to_image(conics_overlay(grey, found.conics), "bgr8", image.header))
        self._kit.record("convert", (t_convert - start) * 1e3)
        self._kit.record("total", (time.perf_counter() - start) * 1e3)

    def _intrinsics(self, info: CameraInfo, shape: tuple[int, ...]) -> Intrinsics | None:
        """The calibration to use, or None (logged) when it is uncalibrated or for another size."""
        try:
            intrinsics = self._calibration.get(info)
        except CalibrationError as exc:
            self._kit.note("uncalibrated", f"detecting without calibration (no pose downstream): {exc}")
            return None
        if (intrinsics.width, intrinsics.height) != (shape[1], shape[0]):
            self._kit.note("calibration_size", f"camera_info is for {intrinsics.width}x{intrinsics.height} "
                           f"px, the image is {shape[1]}x{shape[0]}: detecting without calibration")
            return None
        return intrinsics


def _check_size(width: int, height: int, limit: int) -> None:
    if width * height > limit:
        raise InputError(f"image of {width}x{height} px = {width * height} px is larger than max_image_pixels = {limit}")


def _empty_edges(header) -> bytes:
    """The serialised ``~/edges`` cloud without rows (a frame without conics needs no verification)."""
    empty = Edgels(positions=np.zeros((0, 2)), pixels=np.zeros((0, 2), np.int32), normals=np.zeros((0, 2)),
                   magnitude=np.zeros(0), index_map=np.zeros((0, 0), np.int32), sigma=0.0, thresholds=(0.0, 0.0),
                   noise=0.0)
    return edgels_to_cloud_bytes(header, empty)


def _optics_blur(value: float) -> float | None:
    """The detector's ``optics_blur_sigma`` for the node parameter ``value`` (px; negative: None, estimate it)."""
    return None if value < 0 else value


#: ``ros2 run invariant_recognition conic_detector``.
main = main_of(lambda: [ConicDetectorNode()])


if __name__ == "__main__":
    import sys

    sys.exit(main())

