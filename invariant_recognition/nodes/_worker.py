"""A bounded work queue drained by one thread, so callbacks never block on the core.

Subscription callbacks :meth:`Worker.submit` complete inputs (e.g. an
image/camera_info pair); one worker thread runs the node's per-frame
function on them in arrival order.  When the queue is full the *oldest*
waiting item is dropped (a live robot wants the newest frame) and counted,
with the reason, through the node's :class:`~._node_base.NodeKit`.  The
current depth is reported as ``queue.<name>`` on ``/diagnostics``.
:class:`WorkerNode` is the mixin of the nodes that own one.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from msg_adapters.cloud_cdr import read_cloud
from msg_adapters.pointcloud import CloudMessage

from ..errors import InvariantRecognitionError, MessageFormatError
from ._node_base import LifecycleGate, NodeKit

if TYPE_CHECKING:  # the node classes put this mixin before LifecycleGate and rclpy's LifecycleNode
    from rclpy.lifecycle import LifecycleNode

    class _NodeBases(LifecycleGate, LifecycleNode):
        pass
else:
    _NodeBases = object

__all__ = ["Worker", "WorkerNode"]

T = TypeVar("T")


class Worker(Generic[T]):
    """Runs ``process(item)`` on a thread for each submitted item; at most ``capacity`` wait.

    A package error raised by ``process`` is the input's fault: it is counted
    and logged as ``<name>.<ErrorClass>`` and the worker carries on.
    """

    def __init__(self, kit: NodeKit, name: str, process: Callable[[T], None], capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        self._kit = kit
        self._name = name
        self._process = process
        self._items: deque[T] = deque()
        self._capacity = capacity
        self._cond = threading.Condition()
        self._stopped = False
        self._busy = False
        self._thread = threading.Thread(target=self._run, name=f"{name}-worker", daemon=True)
        self._thread.start()

    @property
    def capacity(self) -> int:
        return self._capacity

    @capacity.setter
    def capacity(self, value: int) -> None:
        with self._cond:
            self._capacity = max(1, int(value))

    def submit(self, item: T) -> None:
        """Queue ``item``; drops (and counts) the oldest waiting item when full."""
        dropped = 0
        with self._cond:
            self._items.append(item)
            while len(self._items) > self._capacity:
                self._items.popleft()
                dropped += 1
            depth = len(self._items)
            self._cond.notify()
        self._kit.depth(self._name, depth)
        for _ in range(dropped):
            self._kit.reject(f"{self._name}.queue_full",
                             f"{self._name}: dropped the oldest waiting frame: queue of {self._capacity} is full")

    def idle(self) -> bool:
        """True when nothing waits and nothing is being processed."""
        with self._cond:
            return not self._items and not self._busy

    def stop(self, timeout: float = 5.0) -> None:
        """Finish the item in hand, drop the rest, and end the thread."""
        with self._cond:
            self._stopped = True
            self._items.clear()
            self._cond.notify_all()
        self._thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._items and not self._stopped:
                    self._cond.wait()
                if self._stopped:
                    return
                item = self._items.popleft()
                self._busy = True
                depth = len(self._items)
            self._kit.depth(self._name, depth)
            try:
                self._process(item)
            except InvariantRecognitionError as exc:
                self._kit.reject(f"{self._name}.{type(exc).__name__}", f"{self._name}: dropped a frame: {exc}")
            except Exception as exc:  # noqa: BLE001 - a bug, but the node must keep running
                self._kit.reject(f"{self._name}.internal_error",
                                 f"{self._name}: internal error on a frame: {type(exc).__name__}: {exc}")
            finally:
                # Not kept while waiting for the next: one large frame would hold its memory until then.
                del item
                with self._cond:
                    self._busy = False


class WorkerNode(_NodeBases):
    """Mixin (first among the bases) of a node whose per-frame work runs on ``self._worker``.

    Destroying the node stops the worker first (the frame in hand is
    finished, so nothing publishes on a destroyed publisher); :meth:`idle`
    says whether any work waits (for tests and benchmarks).  ``slop_ns``:
    the node's ``slop`` parameter (seconds) in nanoseconds, for nodes that
    join stamps.  :meth:`accept` queues a frame handed on by the stage
    before in the one-process pipeline (the node is also a
    :class:`~._node_base.LifecycleGate`), and :meth:`hand_on` gives a
    frame's result to the stage after (``_downstream``, set by a node of
    the pipeline) or publishes it.
    """

    _worker: Worker
    _kit: NodeKit
    _downstream: Callable[[Any], None] | None = None

    def destroy_node(self) -> None:
        self._worker.stop()
        super().destroy_node()

    def idle(self) -> bool:
        """True when no input waits and none is being processed."""
        return self._worker.idle()

    def accept(self, frame) -> None:
        """A frame handed on by the stage before, in this process; ignored (and counted) while inactive."""
        if not self.admit(self._kit):
            return
        self._kit.count("received.direct")
        self._worker.submit(frame)

    def hand_on(self, frame: Callable[[], Any], publisher: Any, message: Callable[[], Any], topic: str) -> None:
        """``frame()`` to the stage after in this process, if there is one (counted ``passed.<topic>``); and,
        without one or while someone subscribes, ``message()`` on ``publisher`` (``published.<topic>``)."""
        if self._downstream is not None:
            self._downstream(frame())
            self._kit.count(f"passed.{topic}")
        if self._downstream is None or publisher.get_subscription_count() > 0:
            publisher.publish(message())
            self._kit.count(f"published.{topic}")

    def slop_ns(self) -> int:
        return int(round(float(self._kit.params["slop"]) * 1e9))

    def read_cloud(self, serialized: bytes, stream: str) -> CloudMessage | None:
        """The cloud a raw subscription of ``stream`` received (:func:`msg_adapters.cloud_cdr.read_cloud`), or
        None (refused, counted ``<stream>.unreadable`` with the reason) for bytes that do not hold one."""
        try:
            return read_cloud(serialized)
        except MessageFormatError as exc:
            self._kit.reject(f"{stream}.unreadable", f"refused a {stream} message: {exc}")
            return None

    def admit_cloud(self, msg, stream: str) -> bool:
        """False (refused, counted ``<stream>.too_large`` with the reason) for a cloud over ``max_cloud_bytes``."""
        size, limit = len(msg.data), int(self._kit.params["max_cloud_bytes"])
        if size <= limit:
            return True
        self._kit.reject(f"{stream}.too_large", f"refused {stream} cloud of {size} bytes ({msg.width}x{msg.height} "
                         f"rows), more than max_cloud_bytes = {limit}")
        return False

    def jump_tolerance_ns(self) -> int:
        """The ``time_jump_tolerance`` parameter (seconds) in nanoseconds."""
        return int(round(float(self._kit.params["time_jump_tolerance"]) * 1e9))

    def time_jumped(self, jump, action: str) -> None:
        """Log (rate-limited) and count (``time_jump``) a jump back in time (a :class:`~.sync.TimeJump`), and
        what the node did about it."""
        self._kit.note("time_jump", f"{jump.describe()}: {action}")
