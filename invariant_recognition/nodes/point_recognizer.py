"""The ``point_recognizer`` node: image features of one frame → recognised point-set models (Weinshall §5).

Input (sensor-data QoS), by ``input``: ``features`` (``PointCloud2``,
:mod:`msg_adapters.points`; ids are not used) or ``image``
(``sensor_msgs/Image``, or ``image/compressed`` with
``image_transport:=compressed``), whose ``max_points`` strongest corners
(``cv2.goodFeaturesToTrack``) are the features.  At most ``max_points``
features are searched (the best first, in the cloud's order): the search
tries every ordered five-tuple of them.

Models: every point-set model of the model base, read from its
``~/point_sets`` service (``model_base_service``) at start-up and every
``refresh_period`` seconds, indexed in the affine tables of §5.2
(:class:`~invariant_recognition.shape.index.PointSetIndex`).

Output: ``~/detections`` (``std_msgs/String``, the recognizer's JSON with
``"kind": "point_set"``, :mod:`msg_adapters.detections`) under the frame's
header, one message per frame (an empty list when nothing is recognised).
Bad input is logged with the reason (rate-limited), counted and dropped;
the node keeps running.
"""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.lifecycle import LifecycleNode
from rclpy.task import Future
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from msg_adapters import model_service as proto
from msg_adapters.detections import point_detections_to_string
from msg_adapters.points import pointcloud2_to_points

from ..errors import InvariantRecognitionError
from ..shape.index import DEFAULT_MAX_F_B, DEFAULT_MAX_F_b, DEFAULT_NOISE_PX, DEFAULT_TOLERANCE, PointSetIndex
from ..shape.recognition import MAX_POINTS, recognise_points
from ._node_base import AUTOSTART, IMAGE_TRANSPORT, LifecycleGate, NodeKit, main_of, output_qos, overrides, publisher_events
from ._point_input import PointInput, grey_uint8, subscribe_point_input
from ._worker import Worker, WorkerNode
from .params import ParamSpec

__all__ = ["PARAMS", "PointRecognizerNode", "main"]

PARAMS = (
    ParamSpec("input", "features", "features: read features from features; image: the strongest corners of image",
              choices=("features", "image"), read_only=True),
    IMAGE_TRANSPORT,
    ParamSpec("max_points", MAX_POINTS, "features searched at most (the search grows with their fifth power)",
              minimum=5, maximum=MAX_POINTS),
    ParamSpec("min_points", 3, "non-basis model points a detection must match", minimum=1, maximum=1000),
    ParamSpec("noise_px", DEFAULT_NOISE_PX, "image noise of the features (standard deviation per coordinate) the "
              "residual and rigid checks allow for", unit="px", minimum=1e-3, maximum=100.0),
    ParamSpec("max_f_B", DEFAULT_MAX_F_B, "largest rigid invariant f_B (Eq. 9) of a match", minimum=1e-6, maximum=10.0),
    ParamSpec("max_f_b", DEFAULT_MAX_F_b, "largest affine invariant f_b (Eq. 10) of a matched point", minimum=1e-6,
              maximum=10.0),
    ParamSpec("tolerance", DEFAULT_TOLERANCE, "angle between an image index and a model's circle in the tables that "
              "still matches", unit="rad", minimum=1e-4, maximum=0.49, read_only=True),
    ParamSpec("quality", 0.05, "corner quality, a share of the best corner's score (input:=image)", minimum=1e-4,
              maximum=0.99),
    ParamSpec("model_base_service", "/model_base/point_sets", "the model base's point_sets service", read_only=True),
    ParamSpec("refresh_period", 5.0, "seconds between reads of the model base's point-set models", unit="s",
              minimum=0.1, maximum=3600.0, read_only=True),
    ParamSpec("queue_size", 2, "frames waiting to be searched; the oldest is dropped beyond this", minimum=1,
              maximum=100),
    AUTOSTART,
)


class PointRecognizerNode(WorkerNode, LifecycleGate, LifecycleNode):
    """The point recognizer (see the module docstring).  ``kwargs`` go to ``rclpy.lifecycle.LifecycleNode``."""

    def __init__(self, name: str = "point_recognizer", **kwargs) -> None:
        super().__init__(name, **kwargs)
        self._kit = NodeKit(self, PARAMS, status=self._status)
        p = self._kit.params
        self._index_lock = threading.Lock()
        self._index = PointSetIndex(tolerance=float(p["tolerance"]))
        self._points_of: dict[int, int] = {}
        self._models_seen: str | None = None
        self._worker: Worker[PointInput] = Worker(self._kit, "search", self._process,
                                                                           int(p["queue_size"]))
        self._detections = self.create_publisher(String, "~/detections", output_qos(), qos_overriding_options=overrides(), event_callbacks=publisher_events())
        subscribe_point_input(self, str(p["input"]), str(p["image_transport"]), self._on_input)
        self._client = self.create_client(AddDiagnostics, str(p["model_base_service"]))
        self._pending: Future | None = None
        self.create_timer(float(p["refresh_period"]), self._refresh)
        self._first_timer = self.create_timer(0.2, self._first_refresh)
        self.autostart(bool(p["autostart"]))

    def _first_refresh(self) -> None:
        if self._models_seen is None and self._pending is None:
            self._refresh()

    def _refresh(self) -> None:
        if self._pending is not None or not self._client.service_is_ready():
            return
        pending = self._client.call_async(proto.service_request('{"version": 1}'))
        self._pending = pending
        pending.add_done_callback(self._answered)

    def _answered(self, future) -> None:
        self._pending = None
        try:
            response = future.result()
            if response is None:
                return
            text = proto.answer_of(response)
            if text == self._models_seen:
                return
            models = proto.parse_point_sets_answer(text)
        except InvariantRecognitionError as exc:
            self._kit.note("model_base", f"cannot read the point-set models: {exc}")
            return
        index = PointSetIndex(cells=self._index.cells, tolerance=self._index.tolerance)
        for model_id, spec in models:
            index.add(model_id, spec)
        with self._index_lock:
            self._index = index
            self._points_of = {model_id: len(spec.b) - 4 for model_id, spec in models}
            self._models_seen = text
        self._first_timer.cancel()  # the first read is done: refresh_period's timer goes on
        self._kit.count("models.read")

    def _on_input(self, msg: PointInput) -> None:
        if not self.admit(self._kit):
            return
        self._kit.count("received.input")
        self._worker.submit(msg)

    def _process(self, msg: PointInput) -> None:
        start = time.perf_counter()
        p = self._kit.params
        limit = int(p["max_points"])
        if isinstance(msg, PointCloud2):
            _, points = pointcloud2_to_points(msg)
            if len(points) > limit:
                self._kit.note("too_many_points", f"searched the first {limit} of {len(points)} features")
                points = points[:limit]
        else:
            grey = grey_uint8(msg)
            corners = cv2.goodFeaturesToTrack(grey, limit, float(p["quality"]), 8.0)
            points = np.zeros((0, 2)) if corners is None else corners.reshape(-1, 2).astype(np.float64)
        with self._index_lock:
            index, points_of = self._index, self._points_of
        found = recognise_points(index, points, int(p["min_points"]), float(p["noise_px"]), float(p["max_f_B"]),
                                 float(p["max_f_b"]))
        self._detections.publish(point_detections_to_string(msg.header, found, points_of))
        self._kit.count("published.detections")
        self._kit.record("search", (time.perf_counter() - start) * 1e3)

    def _status(self) -> tuple[str, str]:
        with self._index_lock:
            count = len(self._index)
        if self._models_seen is None:
            return "warn", f"no point-set models read yet from {self._client.srv_name}"
        return "ok", f"{count} point-set models indexed"


#: ``ros2 run invariant_recognition point_recognizer``.
main = main_of(lambda: [PointRecognizerNode()])


if __name__ == "__main__":
    import sys

    sys.exit(main())
