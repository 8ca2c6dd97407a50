"""The ``recognizer`` node: ``descriptors`` + ``conics`` + ``camera_info`` → detections, poses, markers.

Inputs: ``descriptors`` and ``conics`` (``PointCloud2``,
:mod:`msg_adapters.descriptors`, :mod:`msg_adapters.conics`), and — with
``verify_with_edges`` (the default) — ``conic_detector/edges``, the
detector's ``~/edges`` cloud (remap ``edges`` if the detector runs under
another name), all reliable (the stages' own products: a frame needs every
part; the three clouds are read from their serialised bytes,
:mod:`msg_adapters.cloud_cdr`); ``camera_info`` with sensor-data QoS.  The parts of one frame carry the
image's stamp and are joined by it (:class:`~._joiner.StampJoiner`, a
buffer of ``join_size`` frames); the camera_info nearest in stamp within
``slop`` seconds is used.  Complete frames wait for recognition in a queue
of ``queue_size``.

Per frame the node runs :func:`invariant_recognition.frame.recognize` — the
recognizer stage of the one-process pipeline — with a model source that
sends one batched ``~/lookup`` request to the model base node (service
``model_base/lookup``, remappable; :mod:`._model_client`), then verifies
each hypothesis by back-projection against the edgels (or, with
``verify_with_edges`` false, against the detected conics only) and recovers
the plane pose when the camera is calibrated.  With calibration it then
recognises 3-D objects (:func:`invariant_recognition.objects.recognition.recognize_objects`,
the code the one-process pipeline runs): pairs of its plane detections on
the faces of one object model, and pairs of the ellipses left over that
are two circles of one, their conics refined on the frame's grey image
(``image``, joined by stamp; counted as ``objects.without_image`` and
measured as fitted when it has not arrived); without calibration there are
none (the log says so once).  The object models come with the lookup answers (their count
and revision; a copy kept across frames, fetched again when it changes),
so objects cost no request per frame, and nothing at all while the model
base holds none.

Outputs (reliable, volatile, overridable), each under the image's header:

- ``~/detections``: ``std_msgs/String``, version-1 JSON (:mod:`msg_adapters.detections`):
  the plane detections, then the objects (``"kind": "object"``);
- ``~/poses``: ``geometry_msgs/PoseArray``, the same poses in the same order
  (object frames after the planes) — only while someone subscribes;
- ``~/markers``: ``visualization_msgs/MarkerArray``, model outlines in the camera frame,
  object frame axes and a line joining each object's faces
  — computed and published only while someone subscribes;
- ``~/debug_image``: ``bgr8``, the input image with the recognised model
  conics projected into it and labelled — only while someone subscribes.

Apart from the one-process pipeline (which hands the image on), the node
subscribes to ``image`` (``image_transport``) for the objects' conics
while the model base may hold object models: until the first lookup
answer tells, and while its catalogue counts any (receiving and
deserialising every image is a cost of its own, wasted without objects).

Bad input (malformed clouds, descriptors indexing conics that do not exist,
an unreachable or refusing model base) is logged with the reason
(rate-limited), counted on ``/diagnostics`` and dropped; the node keeps
running.  A lifecycle node: inputs are ignored unless active (``autostart``,
the default, activates it), so a robot can activate the recognizer once the
model base is active, and the detector last.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import OrderedDict
from typing import Any

from diagnostic_msgs.srv import AddDiagnostics
from geometry_msgs.msg import PoseArray
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from msg_adapters.camera_info import IntrinsicsCache
from msg_adapters.conics import pointcloud2_to_conics, pointcloud2_to_edgel_rows
from msg_adapters.descriptors import pointcloud2_to_descriptors
from msg_adapters.detections import detections_to_markers, detections_to_pose_array, detections_to_string
from msg_adapters.image import array_to_image, message_to_gray
from msg_adapters.pointcloud import CloudMessage
from msg_adapters.stamps import header_ns

from ..camera import Intrinsics
from ..errors import CalibrationError, InputError
from ..frame import FrameParams, recognize
from ..objects.recognition import confirmed_detections, recognize_objects
from ..overlays import detections_overlay
from ..recognition import RecognitionParams, model_outlines
from ._joiner import Joined, JoinOffered, StampJoiner
from ._direct import DirectFrame
from ._model_client import LocalModelSource, ModelCache, ObjectCache, ServiceModelSource
from ._node_base import (AUTOSTART, IMAGE_TRANSPORT, MAX_CLOUD_BYTES, TIME_JUMP_TOLERANCE, image_topic, LifecycleGate, NodeKit, input_qos, main_of, output_qos,
                         overrides, publisher_events, subscription_events, stage_input_qos)
from ._worker import Worker, WorkerNode
from .params import ParamSpec

__all__ = ["PARAMS", "RecognizerNode", "main"]

_DEFAULT: RecognitionParams = FrameParams().recognition
#: The one-process pipeline's object recognition parameters (the node has no parameters of its own for them).
_OBJECTS = FrameParams().objects

PARAMS = (
    ParamSpec("slop", 0.05, "largest stamp difference between a frame and its camera_info", unit="s",
              minimum=0.0, maximum=1.0),
    ParamSpec("queue_size", 5, "complete frames waiting for recognition; the oldest is dropped beyond this",
              minimum=1, maximum=100),
    ParamSpec("join_size", 30, "incomplete frames kept while their parts (conics, descriptors, edges, camera_info) "
              "arrive; the oldest is dropped beyond this. The parts of a frame come from two processes and "
              "arrive skewed under load: at 30 Hz 5 frames were too few", minimum=1, maximum=1000),
    ParamSpec("verify_with_edges", True, "verify hypotheses against the detector's edgels (subscribes to "
              "conic_detector/edges); false: against the detected conics only", read_only=True),
    ParamSpec("lookup_timeout", 1.0, "how long one model-base lookup may take", unit="s", minimum=0.01,
              maximum=60.0),
    ParamSpec("max_hits", _DEFAULT.max_hits, "model-base hits asked for per descriptor (the nearest)", minimum=1,
              maximum=256),
    ParamSpec("max_distance", _DEFAULT.max_distance, "largest lookup distance", unit="model tolerances (sigma)",
              minimum=0.1, maximum=4.0),
    ParamSpec("min_score", _DEFAULT.min_score, "hypotheses whose verification score is below this are dropped",
              unit="fraction of the projected perimeter supported", minimum=0.0, maximum=1.0),
    ParamSpec("query_sigma_scale", _DEFAULT.query_sigma_scale, "per-query lookup windows: a descriptor's propagated "
              "sigmas times this narrow the model's window (0: the model's tolerance only)", unit="sigma",
              minimum=0.0, maximum=100.0),
    ParamSpec("model_tolerance_floor", _DEFAULT.model_tolerance_floor, "narrowest per-query window, as a fraction "
              "of the model's tolerance", unit="fraction", minimum=0.01, maximum=1.0),
    ParamSpec("projective_min_score", _DEFAULT.projective_min_score, "with calibration, hypotheses whose "
              "projective score is below this are dropped before a pose is solved", unit="score",
              minimum=0.0, maximum=1.0),
    ParamSpec("supported_fraction", _DEFAULT.supported_fraction,
              "a model conic with at least this support counts as found", unit="fraction", minimum=0.0, maximum=1.0),
    ParamSpec("alternative_margin", _DEFAULT.alternative_margin,
              "pose candidates scoring within this of the best are reported as alternatives", unit="score",
              minimum=0.0, maximum=1.0),
    ParamSpec("pairs_per_hypothesis", _DEFAULT.pairs_per_hypothesis,
              "conic-pair matches of a hypothesis that propose homographies", minimum=1, maximum=64),
    ParamSpec("max_hypotheses", _DEFAULT.max_hypotheses, "hypotheses screened per frame (strongest first)",
              minimum=1, maximum=4096),
    ParamSpec("screen_max_samples", _DEFAULT.screen_max_samples, "the projective screen of every hypothesis "
              "samples each projected conic at most this many times (the cheap edge test ahead of the poses)",
              unit="samples", minimum=3, maximum=720),
    ParamSpec("max_pose_solves", _DEFAULT.max_pose_solves, "verification budget: at most this many hypotheses are "
              "posed per frame, strongest first; the rest are dropped", minimum=1, maximum=4096),
    ParamSpec("max_failed_poses", _DEFAULT.max_failed_poses, "verification budget: once this many poses of a frame "
              "in a row gave no detection, the hypotheses left of that kind (concentric best pair or not) are "
              "dropped", minimum=1, maximum=4096),
    ParamSpec("refine_pose", _DEFAULT.refine_pose, "polish each pose by least squares"),
    ParamSpec("min_range", 0.0, "with calibration, detections whose plane origin is nearer than this are dropped",
              unit="m", minimum=0.0, maximum=1000.0),
    ParamSpec("max_range", 0.0, "with calibration, detections whose plane origin is farther than this are dropped "
              "(0: no limit; otherwise it must exceed min_range)", unit="m", minimum=0.0, maximum=1000.0),
    ParamSpec("marker_lifetime", 0.5, "how long a marker stays unless replaced", unit="s", minimum=0.0,
              maximum=3600.0),
    MAX_CLOUD_BYTES,
    TIME_JUMP_TOLERANCE,
    IMAGE_TRANSPORT,
    AUTOSTART,
)

_RECOGNITION_FIELDS = ("max_distance", "max_hits", "min_score", "query_sigma_scale", "model_tolerance_floor",
                       "projective_min_score", "supported_fraction", "alternative_margin", "pairs_per_hypothesis",
                       "max_hypotheses", "screen_max_samples", "max_pose_solves", "max_failed_poses",
                       "refine_pose")


def _range_problem(near: float, far: float) -> str | None:
    """Why ``min_range``/``max_range`` (metres; ``far`` 0 = no limit) do not make a range."""
    if far > 0 and far <= near:
        return f"max_range={far} m must exceed min_range={near} m (or be 0 for no limit)"
    return None


def _working_range(near: float, far: float) -> tuple[float, float]:
    """``RecognitionParams.range_m`` from the node's two parameters (metres)."""
    return (near, far if far > 0 else math.inf)


class RecognizerNode(WorkerNode, LifecycleGate, LifecycleNode):
    """The recognizer node (see the module docstring).  ``kwargs`` go to ``rclpy.lifecycle.LifecycleNode``.

    In the one-process pipeline: with ``direct``, frames come in through
    :meth:`accept` (complete, with their camera_info) instead of from the
    ``descriptors``, ``conics``, ``edges`` and ``camera_info`` topics; with
    ``models`` (a :class:`~.model_base.ModelBaseNode` in this process),
    lookups go to it directly instead of through ``model_base/lookup``.
    """

    def __init__(self, name: str = "recognizer", direct: bool = False, models=None, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self._models = models
        self._kit = NodeKit(self, PARAMS)
        p = self._kit.params
        reason = _range_problem(float(p["min_range"]), float(p["max_range"]))
        if reason:
            raise InputError(f"parameter {reason}")
        self.add_on_set_parameters_callback(self._check_range)
        self._with_edges = bool(p["verify_with_edges"])
        self._streams = ("descriptors", "conics", "edges") if self._with_edges else ("descriptors", "conics")
        self._join_lock = threading.Lock()
        self._joiner = StampJoiner(self._streams, int(p["join_size"]), self.slop_ns(), self.jump_tolerance_ns())
        self._recognition = self._recognition_params()
        self._said_uncalibrated = False
        self._calibration = IntrinsicsCache()  # read on the worker thread only
        p.on_change(self._changed)
        self._object_cache = ObjectCache()  # the model base's object models, kept across frames
        self._model_cache = ModelCache()  # the conic model entries the lookups were sent, kept across frames
        self._lookup = None if models is not None else self.create_client(
            AddDiagnostics, "model_base/lookup", callback_group=MutuallyExclusiveCallbackGroup())
        self._worker: Worker[Joined | DirectFrame] = Worker(self._kit, "recognizer", self._process,
                                                            int(p["queue_size"]))
        self._detections = self.create_publisher(String, "~/detections", output_qos(),
                                                 qos_overriding_options=overrides(), event_callbacks=publisher_events())
        self._poses = self.create_publisher(PoseArray, "~/poses", output_qos(), qos_overriding_options=overrides(), event_callbacks=publisher_events())
        self._markers = self.create_publisher(MarkerArray, "~/markers", output_qos(),
                                              qos_overriding_options=overrides(), event_callbacks=publisher_events())
        self._debug = self.create_publisher(Image, "~/debug_image", output_qos(), qos_overriding_options=overrides(), event_callbacks=publisher_events())
        if not direct:
            self.create_subscription(PointCloud2, "descriptors", lambda m: self._on_part("descriptors", m),
                                     stage_input_qos(), qos_overriding_options=overrides(),
                                     event_callbacks=subscription_events(), raw=True)
            self.create_subscription(PointCloud2, "conics", lambda m: self._on_part("conics", m),
                                     stage_input_qos(), qos_overriding_options=overrides(),
                                     event_callbacks=subscription_events(), raw=True)
            if self._with_edges:
                self.create_subscription(PointCloud2, "conic_detector/edges", lambda m: self._on_part("edges", m),
                                         stage_input_qos(), qos_overriding_options=overrides(),
                                         event_callbacks=subscription_events(), raw=True)
            self.create_subscription(CameraInfo, "camera_info", self._on_camera_info, input_qos(),
                                     qos_overriding_options=overrides(),
                                     event_callbacks=subscription_events())
        self._images: OrderedDict[int, Image | CompressedImage] = OrderedDict()
        self._image_sub: Subscription | None = None
        # Apart from the conic detector, the image is needed for the 3-D objects' conics (refined on it).
        self._wants_images = not direct
        self._follow_image_readers()
        self.create_timer(0.5, self._follow_image_readers)
        self.autostart(bool(p["autostart"]))

    # --- parameters -----------------------------------------------------------------

    def _recognition_params(self) -> RecognitionParams:
        # Fields without a node parameter keep the one-process pipeline's defaults.
        values = {name: self._kit.params[name] for name in _RECOGNITION_FIELDS}
        values["range_m"] = _working_range(float(self._kit.params["min_range"]), float(self._kit.params["max_range"]))
        return dataclasses.replace(_DEFAULT, **values)

    def _check_range(self, params: list[Parameter]) -> SetParametersResult:
        new = {p.name: float(p.value) for p in params if p.name in ("min_range", "max_range")}
        if not new:
            return SetParametersResult(successful=True)
        near = new.get("min_range", float(self._kit.params["min_range"]))
        far = new.get("max_range", float(self._kit.params["max_range"]))
        reason = _range_problem(near, far)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _changed(self, changed: dict) -> None:
        if "slop" in changed or "join_size" in changed or "time_jump_tolerance" in changed:
            with self._join_lock:
                self._joiner = StampJoiner(self._streams, int(self._kit.params["join_size"]), self.slop_ns(),
                                           self.jump_tolerance_ns())
        if "queue_size" in changed:
            self._worker.capacity = int(self._kit.params["queue_size"])
        self._recognition = self._recognition_params()

    # --- inputs ------------------------------------------------------------------------

    def _on_part(self, stream: str, serialized: Any) -> None:  # bytes: a raw subscription
        if not self.admit(self._kit):
            return
        self._kit.count(f"received.{stream}")
        msg = self.read_cloud(serialized, stream)
        if msg is None or not self.admit_cloud(msg, stream):
            return
        part = _Part.read(stream, msg)  # now, while the frame's other parts are still being made
        with self._join_lock:
            offered = self._joiner.add(stream, header_ns(msg.header), part)
            depth = self._joiner.depth
        self._offer(offered, depth)

    def _on_camera_info(self, msg: CameraInfo) -> None:
        if not self.admit(self._kit):
            return
        self._kit.count("received.camera_info")
        with self._join_lock:
            offered = self._joiner.add_camera_info(header_ns(msg.header), msg)
            depth = self._joiner.depth
        self._offer(offered, depth)

    def _offer(self, offered: JoinOffered, depth: int) -> None:
        done, dropped, jump = offered
        if jump is not None:
            self.time_jumped(jump, "frames go on joining from their own parts")
        self._kit.depth("joining", depth)
        for item in dropped:
            self._kit.reject("incomplete_frame", f"dropped the frame stamped {item.stamp_ns} ns: {item.reason}")
        for frame in done:
            self._worker.submit(frame)

    def _on_image(self, msg: Image | CompressedImage) -> None:
        self._images[header_ns(msg.header)] = msg
        while len(self._images) > 2 * int(self._kit.params["queue_size"]):
            self._images.popitem(last=False)

    def _objects_possible(self) -> bool:
        """Whether the model base may hold object models (no lookup answer yet, or one that counts some)."""
        catalogue = self._object_cache.catalogue
        return catalogue is None or catalogue.count > 0

    def _follow_image_readers(self) -> None:
        """Subscribe to ``image`` while the objects may need it or someone watches ``~/debug_image``."""
        watched = (self._wants_images and self._objects_possible()) or self._debug.get_subscription_count() > 0
        if watched and self._image_sub is None:
            # Without QoS event handlers: destroying a subscription that has them while the graph
            # changes can crash rclpy's EventsExecutor (ros2/rclpy#1644), and this one comes and goes.
            transport = str(self._kit.params["image_transport"])
            self._image_sub = self.create_subscription(
                CompressedImage if transport == "compressed" else Image, image_topic(self, transport), self._on_image,
                input_qos(), qos_overriding_options=overrides(),
                event_callbacks=subscription_events())
        elif not watched and self._image_sub is not None:
            self.destroy_subscription(self._image_sub)
            self._image_sub = None
            self._images.clear()

    # --- the frame -----------------------------------------------------------------------

    def _process(self, frame: Joined | DirectFrame) -> None:
        start = time.perf_counter()
        intrinsics = self._intrinsics(frame.camera_info)
        edgels = None
        if isinstance(frame, DirectFrame):
            if frame.descriptors is None:
                raise InputError("a frame was handed on without descriptors")
            header, conics, descriptors = frame.header, frame.conics, frame.descriptors
            if self._with_edges:
                edgels = frame.edgels
        else:
            header = frame.parts["descriptors"].header
            conics = frame.parts["conics"].value()
            descriptors = frame.parts["descriptors"].value()
            if self._with_edges:
                rows = frame.parts["edges"].value()
                if rows is not None:
                    edgels = rows.edgels(self._image_shape(frame.camera_info, intrinsics))
        t_parse = time.perf_counter()
        # The lookups ask for RecognitionParams.max_hits (the node's max_hits parameter).
        if self._models is not None:
            source: LocalModelSource | ServiceModelSource = LocalModelSource(self._models)
        else:
            assert self._lookup is not None  # made whenever no local model base is given
            source = ServiceModelSource(self._lookup, float(self._kit.params["lookup_timeout"]),
                                        objects=self._object_cache, models=self._model_cache)
        detections = recognize(descriptors, conics, source, intrinsics, edgels, self._recognition)
        t_recognize = time.perf_counter()
        objects = recognize_objects(detections, conics, None, source, intrinsics, _OBJECTS,
                                    self._object_image(frame, header)
                                    if intrinsics is not None and source.has_objects() else None)
        detections, objects = confirmed_detections(detections, objects, source, _OBJECTS)
        if intrinsics is None and not self._said_uncalibrated:
            self._said_uncalibrated = True
            self.get_logger().warning("no calibrated camera_info: 3-D objects are not recognised (their "
                                      "Euclidean invariants need the camera matrix)")
        t_objects = time.perf_counter()
        self._detections.publish(detections_to_string(header, detections, objects))
        # Poses and markers only for someone who receives them: the markers (outlines, a Marker
        # per curve, their serialisation) are the costliest output to build.
        if self._poses.get_subscription_count() > 0:
            self._poses.publish(detections_to_pose_array(header, detections, objects))
            self._kit.count("published.poses")
        if self._markers.get_subscription_count() > 0:
            outlines = [model_outlines(source.get(d.model_id), d.pose) for d in detections]
            self._markers.publish(detections_to_markers(header, detections, outlines,
                                                        lifetime_s=float(self._kit.params["marker_lifetime"]),
                                                        objects=objects))
            self._kit.count("published.markers")
        image = self._images.get(header_ns(header))
        if image is not None and self._debug.get_subscription_count() > 0:
            self._debug.publish(array_to_image(
                detections_overlay(message_to_gray(image), detections, lambda i: source.get(i).conics), "bgr8", header))
        self._kit.count("published.detections")
        self._kit.count("detections", len(detections))
        self._kit.count("objects", len(objects))
        self._kit.record("parse", (t_parse - start) * 1e3)
        self._kit.record("recognize", (t_recognize - t_parse) * 1e3)
        self._kit.record("objects", (t_objects - t_recognize) * 1e3)
        if source.calls:
            self._kit.record("lookup", source.lookup_ms)
        if source.resent:
            self._kit.count("lookup.resent", source.resent)
        self._kit.record("total", (time.perf_counter() - start) * 1e3)

    def _object_image(self, frame: Joined | DirectFrame, header) -> Any:
        """The frame's grey image for the objects' conics (None, counted, when it has not arrived)."""
        if isinstance(frame, DirectFrame):
            return frame.image
        msg = self._images.get(header_ns(header))
        if msg is None:
            self._kit.count("objects.without_image")
            return None
        return message_to_gray(msg)

    def _intrinsics(self, info: CameraInfo) -> Intrinsics | None:
        try:
            return self._calibration.get(info)
        except CalibrationError as exc:
            self._kit.note("uncalibrated", f"recognising without pose: {exc}")
            return None

    @staticmethod
    def _image_shape(info: CameraInfo, intrinsics: Intrinsics | None) -> tuple[int, int]:
        """(h, w) of the images the edges came from, px."""
        if intrinsics is not None:
            return intrinsics.height, intrinsics.width
        if info.width > 0 and info.height > 0:
            return int(info.height), int(info.width)
        raise InputError("camera_info gives no image size (width = height = 0), which the edges need")


@dataclasses.dataclass(frozen=True)
class _Part:
    """One part of a frame as it arrived: its header and what it holds, or why it could not be read.

    The clouds are read when they arrive (the conics and edges while the
    descriptor node is still working on the frame, off the critical path);
    a cloud that cannot be read fails its frame when the frame is
    processed, so a bad part is dropped once, with its reason, as before.
    """

    header: object
    parsed: object = None
    error: Exception | None = None

    _READERS = {
        "descriptors": pointcloud2_to_descriptors,
        "conics": pointcloud2_to_conics,
        # An empty cloud: a frame without conics, which needs no verification.
        "edges": lambda msg: pointcloud2_to_edgel_rows(msg) if msg.width * msg.height > 0 else None,
    }

    @classmethod
    def read(cls, stream: str, msg: CloudMessage) -> "_Part":
        try:
            return cls(msg.header, cls._READERS[stream](msg))
        except Exception as exc:  # noqa: BLE001 - raised again, and classified, by the worker (see value)
            return cls(msg.header, error=exc)

    def value(self):
        """What the part holds; raises the reading's error."""
        if self.error is not None:
            raise self.error
        return self.parsed


#: ``ros2 run invariant_recognition recognizer``.  One thread spins (``make_executor``'s executor): the
#: frames wait for their lookups on the worker thread, so the one executor thread takes the answers
#: (docs/runtime.md: why not a multi-threaded executor).
main = main_of(lambda: [RecognizerNode()])


if __name__ == "__main__":
    import sys

    sys.exit(main())
