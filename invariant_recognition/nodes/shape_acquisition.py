"""The ``shape_acquisition`` node: an image stream (or tracked features) → the invariant shape of a 3-D point set.

Input (sensor-data QoS), by ``input``: ``image`` (``sensor_msgs/Image``, any
encoding ``msg_adapters.image`` knows, or with ``image_transport:=compressed``
``image/compressed``), whose corners it follows with
:class:`~invariant_recognition.shape.tracker.FeatureTracker`; or ``features``
(``PointCloud2``, :mod:`msg_adapters.points`: ``x, y, id`` per tracked feature)
from a tracker of the user's.

Per frame it updates the model incrementally
(:class:`~invariant_recognition.shape.online.OnlineShape`: a warm-up of
``warmup_frames`` fixes the points and the basis, then one update per frame)
and publishes, under the frame's header:

- ``~/shape``: ``PointCloud2`` of the Cartesian shape ``Q b`` of every point
  determined so far (:mod:`msg_adapters.points`), once ``B`` is solvable;
- ``~/features``: the tracked features (``input:=image``), only while
  someone subscribes.

``/diagnostics`` carries ``B``, the rigidity residual (pixels) and the
views; the status is WARN while the residual is above ``noise_px`` (the
basis does not move rigidly, or the camera is far from weak perspective).

Service ``~/store`` (``diagnostic_msgs/srv/AddDiagnostics``, JSON in
``load_namespace``: ``{"version": 1, "label": "NAME", "replace": false}``)
stores the model learned so far in the model base through its
``add_model`` service (``model_base_service``) and answers
``{"version": 1, "model_ids": [ID]}``; ``~/reset`` (same type, ``{"version": 1}``)
starts a new warm-up and forgets the tracked features (e.g. after the
camera's resolution changed).  Bad input is logged with the reason (rate-limited),
counted and dropped; the node keeps running.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import PointCloud2

from msg_adapters import model_service as proto
from msg_adapters.points import pointcloud2_to_points, points_to_pointcloud2

from ..errors import GeometryError, InvariantRecognitionError, MessageFormatError
from ..shape.model_file import point_set_to_mapping
from ..shape.online import OnlineShape, ShapeState
from ..shape.tracker import FeatureTracker, TrackerParams
from ._node_base import AUTOSTART, IMAGE_TRANSPORT, LifecycleGate, NodeKit, main_of, output_qos, overrides, publisher_events
from ._point_input import PointInput, grey_uint8, subscribe_point_input
from ._worker import Worker, WorkerNode
from .params import ParamSpec

__all__ = ["PARAMS", "ShapeAcquisitionNode", "main"]

_TRACKER = TrackerParams()


def _basis_problem(value: str) -> str | None:
    if not value.strip():
        return None
    try:
        ids = [int(v) for v in value.split(",")]
    except ValueError:
        return f"basis must be four comma-separated track ids or empty, got {value!r}"
    if len(ids) != 4 or len(set(ids)) != 4 or min(ids) < 0:
        return f"basis must be four distinct track ids >= 0, got {value!r}"
    return None


PARAMS = (
    ParamSpec("input", "image", "image: follow corners in image; features: read tracked features from features",
              choices=("image", "features"), read_only=True),
    IMAGE_TRANSPORT,
    ParamSpec("warmup_frames", 10, "frames kept before the points and the basis are fixed", unit="frames",
              minimum=3, maximum=10_000, read_only=True),
    ParamSpec("min_seen", 0.9, "a feature joins the model when seen in this share of the warm-up frames",
              minimum=0.05, maximum=1.0, read_only=True),
    ParamSpec("basis", "", "origin and three basis points as track ids 'O,I,J,K'; empty: chosen after the warm-up",
              check=_basis_problem, read_only=True),
    ParamSpec("noise_px", 1.0, "image noise the rigidity check allows: a larger residual makes the status WARN",
              unit="px", minimum=0.0, maximum=100.0),
    ParamSpec("max_features", _TRACKER.max_features, "corners followed at most (input:=image)", minimum=4,
              maximum=10_000, read_only=True),
    ParamSpec("quality", _TRACKER.quality, "corner quality, a share of the best corner's score (input:=image)",
              minimum=1e-4, maximum=0.99, read_only=True),
    ParamSpec("model_base_service", "/model_base/add_model", "the model base's add_model service that ~/store calls"),
    ParamSpec("store_timeout", 5.0, "seconds ~/store waits for the model base's answer", unit="s", minimum=0.1,
              maximum=120.0),
    ParamSpec("queue_size", 5, "frames waiting to be processed; the oldest is dropped beyond this", minimum=1,
              maximum=100),
    AUTOSTART,
)


class ShapeAcquisitionNode(WorkerNode, LifecycleGate, LifecycleNode):
    """The acquisition node (see the module docstring).  ``kwargs`` go to ``rclpy.lifecycle.LifecycleNode``."""

    def __init__(self, name: str = "shape_acquisition", **kwargs) -> None:
        super().__init__(name, **kwargs)
        self._kit = NodeKit(self, PARAMS, status=self._status)
        p = self._kit.params
        basis = str(p["basis"]).strip()
        self._learner = OnlineShape(int(p["warmup_frames"]), float(p["min_seen"]),
                                    tuple(int(v) for v in basis.split(",")) if basis else None)  # type: ignore[arg-type]
        self._tracker = FeatureTracker(TrackerParams(max_features=int(p["max_features"]), quality=float(p["quality"])),
                                       keep_history=False)
        self._learner_lock = threading.Lock()  # the worker adds frames; ~/store and ~/reset read and reset
        self._state: ShapeState = self._learner.state()
        self._worker: Worker[PointInput] = Worker(self._kit, "acquisition", self._process,
                                                                           int(p["queue_size"]))
        self._shape_pub = self.create_publisher(PointCloud2, "~/shape", output_qos(), qos_overriding_options=overrides(), event_callbacks=publisher_events())
        self._features_pub = self.create_publisher(PointCloud2, "~/features", output_qos(),
                                                   qos_overriding_options=overrides(), event_callbacks=publisher_events())
        subscribe_point_input(self, str(p["input"]), str(p["image_transport"]), self._on_input)
        group = ReentrantCallbackGroup()
        self._add_client = self.create_client(AddDiagnostics, str(p["model_base_service"]), callback_group=group)
        self.create_service(AddDiagnostics, "~/store", self._store, callback_group=group)
        self.create_service(AddDiagnostics, "~/reset", self._reset)
        self.autostart(bool(p["autostart"]))

    def _on_input(self, msg: PointInput) -> None:
        if not self.admit(self._kit):
            return
        self._kit.count("received.input")
        self._worker.submit(msg)

    def _process(self, msg: PointInput) -> None:
        start = time.perf_counter()
        if isinstance(msg, PointCloud2):
            ids, positions = pointcloud2_to_points(msg)
        else:
            grey = grey_uint8(msg)
            with self._learner_lock:
                tracked = self._tracker.track(grey)
            ids, positions = tracked.ids, tracked.positions
            if self._features_pub.get_subscription_count() > 0:
                self._features_pub.publish(points_to_pointcloud2(msg.header, ids, positions))
        t_track = time.perf_counter()
        try:
            with self._learner_lock:
                state = self._learner.add(ids, positions)
        except GeometryError as exc:
            self._kit.note("warmup_failed", f"a new warm-up starts: {exc}")
            return
        self._state = state
        if state.shape is not None:
            seen = ~np.isnan(state.shape[:, 0])
            self._shape_pub.publish(points_to_pointcloud2(msg.header, state.ids[seen], state.shape[seen]))
            self._kit.count("published.shape")
        self._kit.record("track", (t_track - start) * 1e3)
        self._kit.record("total", (time.perf_counter() - start) * 1e3)

    def _status(self) -> tuple[str, str]:
        state = self._state
        if state.rigid is None:
            return "ok", f"{state.phase}: {state.frames} frames, {len(state.ids)} points"
        r = state.rigid
        B = " ".join(f"{v:.6g}" for v in r.B[np.triu_indices(3)])
        text = (f"B (B11 B12 B13 B22 B23 B33) {B}; rigidity residual {r.residual_px:.3g} px over {r.views} views; "
                f"{len(state.ids)} points" + ("; B not positive definite (nearest shown)" if state.nearest else ""))
        noise = float(self._kit.params["noise_px"])
        if not np.isfinite(r.residual_px) or r.residual_px <= noise:
            return "ok", text
        return "warn", f"not rigid: {text} > noise_px {noise:g}"

    async def _store(self, request: AddDiagnostics.Request, response: AddDiagnostics.Response) -> AddDiagnostics.Response:
        try:
            obj = json.loads(request.load_namespace or "{}")
            if not isinstance(obj, dict) or obj.get("version") != 1 or not isinstance(obj.get("label"), str) \
                    or not obj["label"].strip() or set(obj) - {"version", "label", "replace"} \
                    or not isinstance(obj.get("replace", False), bool):
                raise MessageFormatError('store: the request is {"version": 1, "label": NAME, "replace": false}')
            with self._learner_lock:
                spec = self._learner.spec(obj["label"])
            call = AddDiagnostics.Request()
            call.load_namespace = json.dumps({"version": 1, "models": [point_set_to_mapping(spec)],
                                              "replace": bool(obj.get("replace", False))})
            if not self._add_client.service_is_ready():
                raise MessageFormatError(f"store: the model base service {self._add_client.srv_name} is not available")
            future = self._add_client.call_async(call)
            deadline = time.monotonic() + float(self._kit.params["store_timeout"])
            while not future.done():
                if time.monotonic() > deadline:
                    raise MessageFormatError("store: the model base did not answer in time")
                await _Yield()
            answer = future.result()
            response.success = bool(answer.success)
            response.message = answer.message
        except (InvariantRecognitionError, json.JSONDecodeError) as exc:
            response.success = False
            response.message = proto.error_answer(str(exc))
        return response

    def _reset(self, request: AddDiagnostics.Request, response: AddDiagnostics.Response) -> AddDiagnostics.Response:
        with self._learner_lock:
            self._learner.reset()
            self._tracker.reset()
            self._state = self._learner.state()
        response.success = True
        response.message = json.dumps({"version": 1, "reset": True})
        return response


class _Yield:
    """One turn back to the executor (as awaiting an rclpy future does while it is pending)."""

    def __await__(self):
        yield


#: ``ros2 run invariant_recognition shape_acquisition``.
main = main_of(lambda: [ShapeAcquisitionNode()])


if __name__ == "__main__":
    import sys

    sys.exit(main())
