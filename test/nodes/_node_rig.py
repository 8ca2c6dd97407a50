"""Helpers for the node tests: nodes spinning in-process, a probe node, rendered frames.

:class:`Rig` spins the nodes under test and a probe node on a background
executor of the kind the executables spin (:func:`production_executor`)
in a private rclpy context; the probe publishes
inputs (reliable, which sensor-data subscriptions accept) and records every
message of the topics it listens to, including ``/diagnostics``, whose
``reason.<key>`` and ``logged.<key>`` values tell why input was dropped
and how often that was logged.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Header

from invariant_recognition.camera import Intrinsics
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.nodes._node_base import EXECUTORS, BackgroundSpin, executor_name, make_executor
from invariant_recognition.render import RenderSettings, model_specs, render_frame, still_scenes
from msg_adapters.camera_info import intrinsics_to_camera_info
from msg_adapters.image import array_to_image
from msg_adapters.stamps import ns_to_stamp

TIMEOUT_S = 15.0
K = np.array([[400.0, 0.0, 159.5], [0.0, 400.0, 119.5], [0.0, 0.0, 1.0]])
INTRINSICS = Intrinsics(320, 240, K)
LABELS = ("pair_01", "pair_03")


def production_executor(context: rclpy.Context) -> Executor:
    """An executor in ``context`` of the kind the one-process pipeline spins (``make_executor``'s choice).

    That is :func:`~invariant_recognition.nodes._node_base.executor_name`:
    the package's single-threaded executor unless ``INVARIANT_RECOGNITION_EXECUTOR``
    says ``events``, in the rig's own context.
    """
    name = executor_name()
    assert name in EXECUTORS, f"{name!r} names no executor of the package"
    return make_executor(name, context=context)


def header(stamp_ns: int, frame_id: str = "camera_optical_frame") -> Header:
    return Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame_id)


@dataclass(eq=False)
class Frame:
    """One rendered frame: grey pixels, the labels in view and its stamp."""

    image: np.ndarray
    labels: tuple[str, ...]
    stamp_ns: int
    truth: Any


def frames(count: int = 2, seed: int = 3) -> list[Frame]:
    """Rendered 320x240 views of LABELS (two per frame), with mild noise."""
    out = []
    for k, scene in enumerate(still_scenes(list(LABELS), INTRINSICS, count, seed=seed, per_frame=(2, 2))):
        rendered = render_frame(INTRINSICS, scene, RenderSettings(noise_sigma=1.0), seed=k)
        out.append(Frame(rendered.image, tuple(p.item.name for p in scene), 1_000_000_000 + k * 33_333_333,
                         rendered.truth))
    return out


@contextlib.contextmanager
def lookup_client(name: str = "asker") -> Iterator[Any]:
    """A ``/model_base/lookup`` client on a node of its own context, spun in the background."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node(name, context=context)
    client = node.create_client(AddDiagnostics, "/model_base/lookup")
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spin = BackgroundSpin(executor)
    try:
        yield client
    finally:
        spin.close()
        node.destroy_node()
        rclpy.shutdown(context=context)


def call_answered(client: Any, request: Any, timeout_sec: float = 10.0, tries: int = 3) -> Any:
    """``client.call(request)``, sent again (up to ``tries`` times) when no response comes within ``timeout_sec``.

    Right after discovery a service's response can be lost: its response
    writer may not have matched the client's reader yet, and Fast DDS drops
    the response after waiting 100 ms (ros2/rmw_fastrtps#842, open for
    Jazzy).  A server that never answers still fails the call: None after
    the last try.
    """
    response = None
    for _ in range(tries):
        response = client.call(request, timeout_sec=timeout_sec)
        if response is not None:
            break
    return response


def stop_cleanly(proc: subprocess.Popen, sig: int = signal.SIGINT) -> str:
    """Send ``sig`` to a node process and check that it stops cleanly (exit 0, no fatal error); its stderr."""
    try:
        proc.send_signal(sig)
        _, log = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, log
    assert "Fatal Python error" not in log
    return log


def model_base_file(path: Path) -> Path:
    with ModelBase.open(path, writable=True) as base:
        for name in LABELS:
            base.add_many(model_specs(name))
    return path


def image_msg(frame: Frame, frame_id: str = "camera_optical_frame"):
    return array_to_image(frame.image, "mono8", header(frame.stamp_ns, frame_id))


def camera_info_msg(stamp: int, intrinsics: Intrinsics = INTRINSICS, frame_id: str = "camera_optical_frame"):
    return intrinsics_to_camera_info(intrinsics, header(stamp, frame_id))


class Rig:
    """Nodes under test plus a probe node, spinning until :meth:`close`."""

    def __init__(self, make: Callable[[rclpy.Context], list[Node]]) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.nodes = make(self.context)
        self.probe = Node("probe", context=self.context)
        self.received: dict[str, list[Any]] = defaultdict(list)
        self._lock = threading.Lock()
        self._publishers: dict[str, Any] = {}
        self.listen("/diagnostics", DiagnosticArray)
        self.executor = production_executor(self.context)
        for node in [*self.nodes, self.probe]:
            self.executor.add_node(node)
        self._spin = BackgroundSpin(self.executor)

    def listen(self, topic: str, msg_type: type, qos: QoSProfile | None = None) -> None:
        def keep(msg: Any) -> None:
            with self._lock:
                self.received[topic].append(msg)

        self.probe.create_subscription(msg_type, topic, keep, qos or QoSProfile(depth=100))

    def publisher(self, topic: str, msg_type: type, subscribers: int = 1):
        """A publisher on ``topic``, returned once ``subscribers`` subscriptions matched."""
        if topic not in self._publishers:
            self._publishers[topic] = self.probe.create_publisher(msg_type, topic, QoSProfile(depth=50))
        pub = self._publishers[topic]
        self.wait_for(lambda: pub.get_subscription_count() >= subscribers, f"a subscriber on {topic}")
        return pub

    def publish(self, topic: str, msg: Any, subscribers: int = 1) -> None:
        self.publisher(topic, type(msg), subscribers).publish(msg)

    def wait_for(self, condition: Callable[[], bool], what: str, timeout: float = TIMEOUT_S) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return
            time.sleep(0.02)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def wait_subscribed(self, topic: str, count: int = 1) -> None:
        """Wait until the probe's subscription on ``topic`` matched ``count`` publishers."""
        self.wait_for(lambda: self.probe.count_publishers(topic) >= count, f"a publisher on {topic}")

    def messages(self, topic: str) -> list[Any]:
        with self._lock:
            return list(self.received[topic])

    def wait_messages(self, topic: str, count: int = 1, timeout: float = TIMEOUT_S) -> list[Any]:
        self.wait_for(lambda: len(self.messages(topic)) >= count, f"{count} message(s) on {topic}", timeout)
        return self.messages(topic)

    def diagnostics(self, node_name: str) -> dict[str, str]:
        """Latest ``/diagnostics`` values of ``node_name`` (a fully qualified name)."""
        for array in reversed(self.messages("/diagnostics")):
            for status in array.status:
                if status.name == node_name:
                    return {kv.key: kv.value for kv in status.values}
        return {}

    def wait_counter(self, node_name: str, key: str, at_least: int = 1) -> dict[str, str]:
        self.wait_for(lambda: int(self.diagnostics(node_name).get(key, 0)) >= at_least,
                      f"{key} >= {at_least} on /diagnostics of {node_name}")
        return self.diagnostics(node_name)

    def wait_reason(self, node_name: str, key: str, text: str) -> str:
        """The reason ``node_name`` reports on /diagnostics for ``key`` once it contains ``text``."""
        self.wait_for(lambda: text in self.diagnostics(node_name).get(f"reason.{key}", ""),
                      f"{node_name} giving a reason {key} containing {text!r}")
        return self.diagnostics(node_name)[f"reason.{key}"]

    def close(self) -> None:
        self._spin.close()
        for node in [*self.nodes, self.probe]:
            node.destroy_node()
        rclpy.shutdown(context=self.context)


def fast_diagnostics() -> list:
    """Parameter overrides that make nodes report every 0.2 s."""
    from rclpy.parameter import Parameter

    return [Parameter("diagnostics_period", value=0.2)]




def assert_same_as_core(answer: dict, expected: list) -> None:
    """A detections message (parsed) gives the core's detections: labels and conics exact, poses to 1e-9."""
    assert [d["label"] for d in answer["detections"]] == [d.label for d in expected]
    assert [tuple(d["conics"]) for d in answer["detections"]] == [d.conics for d in expected]
    for d, e in zip(answer["detections"], expected):
        np.testing.assert_allclose(d["pose"]["position"], e.pose.t, atol=1e-9)
        np.testing.assert_allclose(d["pose"]["orientation"], e.pose.quaternion, atol=1e-9)
