"""The ``invariant_descriptor`` node: ``conics`` → ``descriptors``.

Input (reliable, the detector's product): ``conics`` (``sensor_msgs/PointCloud2``,
:mod:`msg_adapters.conics`), read from its serialised bytes
(:mod:`msg_adapters.cloud_cdr`).  Output (reliable, volatile, overridable):
``descriptors`` (``PointCloud2``, :mod:`msg_adapters.descriptors`) under the
same header (the image's stamp and frame_id), computed by
:func:`invariant_recognition.frame.describe` — the descriptor stage of the
one-process pipeline: one conic-pair descriptor ``(I1, I2, S1, S2)`` with
first-order sigmas per pair of exact conics (and of invariant fits with
``use_invariant_fits``), among the ``max_conics`` best-supported ones, that
lie within ``pair_reach`` of each other.

A malformed cloud (missing fields, NaN or all-zero coefficients, unknown
kinds) is logged with the reason (rate-limited), counted on
``/diagnostics`` and dropped; the node keeps running.  A lifecycle node:
inputs are ignored unless active (``autostart``, the default, activates it).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import PointCloud2

from msg_adapters.conics import pointcloud2_to_conics
from msg_adapters.descriptors import descriptors_to_cloud_bytes
from msg_adapters.pointcloud import CloudMessage

from ..frame import FrameParams, describe
from ._direct import DirectFrame
from ._node_base import AUTOSTART, MAX_CLOUD_BYTES, LifecycleGate, NodeKit, main_of, output_qos, overrides, publisher_events, subscription_events, stage_input_qos
from ._worker import Worker, WorkerNode
from .params import ParamSpec

__all__ = ["PARAMS", "InvariantDescriptorNode", "main"]

_DEFAULT = FrameParams()

PARAMS = (
    ParamSpec("use_invariant_fits", _DEFAULT.use_invariant_fits,
              "also pair conics fitted to curves that are not exact conics (§III-C)"),
    ParamSpec("max_conics", _DEFAULT.max_conics, "only this many best-supported conics are paired",
              unit="conics", minimum=2, maximum=1000),
    ParamSpec("pair_reach", _DEFAULT.pair_reach, "only conics whose centres lie at most this many times the sum "
              "of their semi-major axes apart are paired (the conics of a label lie close together for their size; "
              "a cluttered frame's descriptors then grow with its conics, not their square)",
              unit="sum of the two semi-major axes", minimum=0.1, maximum=1e6),
    ParamSpec("queue_size", 5, "conic sets waiting to be described; the oldest is dropped beyond this",
              minimum=1, maximum=100),
    MAX_CLOUD_BYTES,
    AUTOSTART,
)


class InvariantDescriptorNode(WorkerNode, LifecycleGate, LifecycleNode):
    """The descriptor node (see the module docstring).  ``kwargs`` go to ``rclpy.lifecycle.LifecycleNode``.

    ``downstream``: in the one-process pipeline, frames come in through
    :meth:`accept` (not from ``conics``) and go on, with their descriptors,
    to ``downstream`` (called from the worker thread); ``descriptors`` is
    then published only while someone subscribes to it.
    """

    def __init__(self, name: str = "invariant_descriptor",
                 downstream: Callable[[DirectFrame], None] | None = None, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self._kit = NodeKit(self, PARAMS)
        self._downstream = downstream
        self._worker: Worker[CloudMessage | DirectFrame] = Worker(self._kit, "descriptor", self._process,
                                                                 int(self._kit.params["queue_size"]))
        self._kit.params.on_change(self._changed)
        self._descriptors_pub = self.create_publisher(PointCloud2, "descriptors", output_qos(),
                                                  qos_overriding_options=overrides(), event_callbacks=publisher_events())
        if downstream is None:
            # Raw: the cloud is read from its serialised bytes (msg_adapters.cloud_cdr), its data not copied.
            self.create_subscription(PointCloud2, "conics", self._on_conics, stage_input_qos(),
                                     qos_overriding_options=overrides(),
                                     event_callbacks=subscription_events(), raw=True)
        self.autostart(bool(self._kit.params["autostart"]))

    def _changed(self, changed: dict) -> None:
        if "queue_size" in changed:
            self._worker.capacity = int(changed["queue_size"])

    def _on_conics(self, serialized: bytes) -> None:
        if not self.admit(self._kit):
            return
        self._kit.count("received.conics")
        msg = self.read_cloud(serialized, "conics")
        if msg is not None and self.admit_cloud(msg, "conics"):
            self._worker.submit(msg)

    def _process(self, item: CloudMessage | DirectFrame) -> None:
        start = time.perf_counter()
        conics = item.conics if isinstance(item, DirectFrame) else pointcloud2_to_conics(item)
        t_parse = time.perf_counter()
        descriptors = describe(conics, use_invariant_fits=bool(self._kit.params["use_invariant_fits"]),
                               max_conics=int(self._kit.params["max_conics"]),
                               pair_reach=float(self._kit.params["pair_reach"]))
        t_describe = time.perf_counter()
        self.hand_on(lambda: dataclasses.replace(item, descriptors=descriptors),
                     self._descriptors_pub, lambda: descriptors_to_cloud_bytes(item.header, descriptors), "descriptors")
        self._kit.record("parse", (t_parse - start) * 1e3)
        self._kit.record("describe", (t_describe - t_parse) * 1e3)
        self._kit.record("total", (time.perf_counter() - start) * 1e3)


#: ``ros2 run invariant_recognition invariant_descriptor``.
main = main_of(lambda: [InvariantDescriptorNode()])


if __name__ == "__main__":
    import sys

    sys.exit(main())
