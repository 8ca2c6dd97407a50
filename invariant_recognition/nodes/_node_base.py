"""What every node of this package shares: QoS, diagnostics, rejected input, the main loop.

- :func:`input_qos` / :func:`stage_input_qos` / :func:`output_qos`:
  sensor-data QoS for the camera's topics, reliable for the stages' own
  topics, reliable for publishers, all with QoS overrides declared
  (``qos_overrides.<topic>.<publisher|subscription>.<policy>`` parameters).
- :class:`NodeKit`: the node's :class:`~.params.Parameters`, its
  :class:`~.stats.NodeStats`, a :class:`~.stats.ReasonLimiter` for bad
  input, and the ``/diagnostics`` publisher (one ``DiagnosticArray`` per
  ``diagnostics_period`` seconds).  Besides the statistics, the report
  carries for every reason the last text given (``reason.<key>``) and how
  often it was actually logged (``logged.<key>``), so an operator sees why
  inputs are dropped without reading the log, and for every output topic
  how many subscriptions are matched to it (``matched.<topic>``: 0 means
  nobody receives what the node publishes there).
- :class:`LifecycleGate`: for the processing nodes (``rclpy.lifecycle``
  nodes): inputs are ignored (and counted) unless the node is *active*, so a
  robot can activate the stages in order, downstream first; ``autostart``
  (:data:`AUTOSTART`) configures and activates at start-up.
- :class:`BackgroundSpin`: an executor spun on a thread, stopped cleanly.
- :func:`make_executor`: the executor the executables spin, chosen by name
  (:data:`EXECUTORS`) from the environment variable ``INVARIANT_RECOGNITION_EXECUTOR``:
  ``single`` (the default) or ``events``.
- :func:`spin_nodes`: runs nodes on an executor until SIGINT/SIGTERM
  (:func:`stop_on_signals`), destroys them, then shuts the context down
  (exit code 0).
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import signal
import socket
import sys
import threading
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.exceptions import ParameterException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import Executor, ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, QoSCompatibility, QoSProfile, ReliabilityPolicy, qos_check_compatible,
                       qos_profile_sensor_data)
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.signals import SignalHandlerOptions

from msg_adapters.diagnostics import diagnostic_array

from ..threads import limit_blas_threads, limit_opencv_threads
from ..errors import InvariantRecognitionError
from ._memory import resident_mib, trim_heap
from .params import Parameters, ParamSpec
from .stats import NodeStats, ReasonLimiter, period_health, worst
from .sync import DEFAULT_JUMP_TOLERANCE_NS

__all__ = ["COMMON_PARAMS", "AUTOSTART", "IMAGE_TRANSPORT", "image_topic", "TIME_JUMP_TOLERANCE", "MAX_CLOUD_BYTES", "input_qos", "stage_input_qos", "output_qos", "overrides", "publisher_events", "subscription_events", "NodeKit", "LifecycleGate",
           "stop_on_signals", "BackgroundSpin", "EXECUTOR_VARIABLE", "EXECUTORS", "executor_name", "make_executor",
           "spin_nodes", "ConsoleMain", "main_of"]

#: ``hardware_id`` of every status: the machine the node runs on.
_HOST = socket.gethostname()

#: Parameters every node declares.
COMMON_PARAMS = (
    ParamSpec("diagnostics_period", 1.0, "period of the /diagnostics report", unit="s", minimum=0.1, maximum=60.0,
              read_only=True),
    ParamSpec("reason_log_period", 5.0, "a rejected-input reason is logged at most once per this period", unit="s",
              minimum=0.0, maximum=3600.0),
    ParamSpec("trim_heap", True, "give freed heap memory back to the system once per diagnostics period "
              "(glibc malloc_trim), so the resident set follows the live data"),
)


#: Publishers every node has that the report leaves out of ``matched.<topic>`` (with lifecycle
#: nodes' ``~/transition_event``).
_INFRASTRUCTURE_TOPICS = frozenset({"/diagnostics", "/rosout", "/parameter_events"})

#: The lifecycle nodes' start-up switch.
AUTOSTART = ParamSpec("autostart", True, "configure and activate at start-up; false: wait for lifecycle "
                      "transitions (e.g. from a lifecycle manager bringing the pipeline up in order)", read_only=True)

#: How the camera's images arrive, as image_transport names its plugins.
IMAGE_TRANSPORT = ParamSpec("image_transport", "raw", "raw: sensor_msgs/Image on image; compressed: "
                            "sensor_msgs/CompressedImage (JPEG or PNG) on image/compressed, as image_transport's "
                            "compressed plugin publishes it (a remap of image applies to both)",
                            choices=("raw", "compressed"), read_only=True)


def image_topic(node: Node, transport: str) -> str:
    """The topic of ``node``'s images for ``transport``, as image_transport names it: the base topic
    ``image`` resolved (so a remap of ``image`` applies), then ``/<transport>`` unless raw."""
    base = node.resolve_topic_name("image")
    return base if transport == "raw" else f"{base}/{transport}"


#: Largest point cloud a stage node reads: a larger one is refused unread, so one oversized message
#: (a foreign publisher, a corrupt size) cannot take the process's memory.  64 MiB holds the edgels
#: (52 bytes each) of one pixel in twenty of a 4096x4096 image.
MAX_CLOUD_BYTES = ParamSpec("max_cloud_bytes", 64 * 2**20, "point clouds (conics, descriptors, edges) with more "
                            "data than this are refused unread", unit="bytes", minimum=1024, maximum=2**31 - 1)

#: How far back (s) a stamp may go before the nodes that join stamps take it for a jump back in time.
TIME_JUMP_TOLERANCE = ParamSpec(
    "time_jump_tolerance", DEFAULT_JUMP_TOLERANCE_NS * 1e-9,
    "a stamp older than the newest of its topic by more than this is a jump back in time (a bag replayed or "
    "looped, a restarted driver or clock): it is logged and counted (time_jump), inputs paired by order of "
    "stamps that are still waiting from the old time are dropped once every topic has jumped, and the frames "
    "after it are processed", unit="s", minimum=0.0, maximum=86400.0)


def input_qos(depth: int = 5) -> QoSProfile:
    """Sensor-data QoS (best effort, volatile, keep last ``depth``) for input topics."""
    profile = QoSProfile(depth=depth)
    profile.reliability = qos_profile_sensor_data.reliability
    profile.durability = qos_profile_sensor_data.durability
    profile.history = qos_profile_sensor_data.history
    return profile


def _reliable_qos(depth: int) -> QoSProfile:
    """Reliable, volatile, keep last ``depth``, set explicitly: "system default" is best effort for a DDS reader."""
    profile = QoSProfile(depth=depth)
    profile.reliability = ReliabilityPolicy.RELIABLE
    profile.durability = DurabilityPolicy.VOLATILE
    return profile


def stage_input_qos(depth: int = 10) -> QoSProfile:
    """Reliable, volatile, keep last ``depth``: for the stages' own topics (conics, descriptors, edges).

    Unlike a camera stream these are products of work already done, and a
    frame needs all of them.  Best effort, Fast DDS delivered no message over
    about 512 KB between processes (a 556 KB edge cloud never arrived, and
    its frame waited for it in vain).  The publishers are reliable
    (:func:`output_qos`), so the two match.
    """
    return _reliable_qos(depth)


def output_qos(depth: int = 10) -> QoSProfile:
    """Reliable, volatile, keep last ``depth`` for output topics."""
    return _reliable_qos(depth)


def overrides() -> QoSOverridingOptions:
    """QoS overrides of history, depth, reliability and durability for one topic."""
    return QoSOverridingOptions.with_default_policies()


def publisher_events() -> PublisherEventCallbacks:
    """QoS event callbacks of the nodes' publishers: none (see :func:`subscription_events`)."""
    return PublisherEventCallbacks(use_default_callbacks=False)


def subscription_events() -> SubscriptionEventCallbacks:
    """QoS event callbacks of the nodes' subscriptions: none.

    rclpy's default gives every subscription two event handlers (incompatible
    QoS, incompatible type) and every publisher two more, and the
    single-threaded executor adds every handler of the node to the wait set it
    rebuilds on each wake-up, so they cost CPU on every message the node
    receives.  The mismatch they would log is found instead from the graph
    once per report: :class:`NodeKit` counts each subscription's publishers
    whose QoS or type cannot match it (``incompatible.<topic>``) and logs
    why (``incompatible_publisher``).
    """
    return SubscriptionEventCallbacks(use_default_callbacks=False)


class NodeKit:
    """Parameters, statistics, rate-limited rejection logging and ``/diagnostics`` of one node.

    ``specs``: the node's own parameters (:data:`COMMON_PARAMS` are added).
    ``status``: optional callable returning the node's own ``(level,
    message)`` (levels of :data:`msg_adapters.diagnostics.LEVELS`).  The
    report's level is the worse of that and the period's
    (:func:`~.stats.period_health`: ``error`` when every input since the
    last report was dropped, ``warn`` when some were, with the commonest
    reason); ``hardware_id`` is the host name.
    """

    def __init__(self, node: Node, specs: Iterable[ParamSpec],
                 status: Callable[[], tuple[str, str]] | None = None) -> None:
        self.node = node
        self.params = Parameters(node, [*specs, *COMMON_PARAMS])
        self.stats = NodeStats()
        self.lock = threading.Lock()  # guards stats against concurrent callbacks
        self._reasons: dict[str, str] = {}
        self.limiter = ReasonLimiter(self._log, float(self.params["reason_log_period"]))
        self.params.on_change(self._changed)
        self._status = status
        self._last_counters: Counter = Counter()
        self._diagnostics = node.create_publisher(DiagnosticArray, "/diagnostics", output_qos(),
                                                  qos_overriding_options=overrides(), event_callbacks=publisher_events())
        self._timer = node.create_timer(float(self.params["diagnostics_period"]), self.report)

    def reject(self, reason: str, text: str) -> None:
        """Count one dropped input under ``reason`` and log ``text`` (rate-limited per reason)."""
        with self.lock:
            self.stats.drop(reason)
            self._note(reason, text)

    def note(self, reason: str, text: str) -> None:
        """Count ``reason`` and log ``text`` (rate-limited) for input used in a degraded way."""
        with self.lock:
            self.stats.count(reason)
            self._note(reason, text)

    def _note(self, reason: str, text: str) -> None:
        self._reasons[reason] = text
        if self.limiter.log(reason, text):
            self.stats.count(f"logged.{reason}")

    def _log(self, text: str) -> None:
        self.node.get_logger().warning(text)

    def count(self, name: str, n: int = 1) -> None:
        with self.lock:
            self.stats.count(name, n)

    def record(self, stage: str, milliseconds: float) -> None:
        with self.lock:
            self.stats.record(stage, milliseconds)

    def depth(self, name: str, value: int) -> None:
        with self.lock:
            self.stats.depths[name] = int(value)

    def report(self) -> None:
        """Publish one ``DiagnosticArray`` with the node's statistics now.

        First, with ``trim_heap``, returns freed heap memory to the system
        (at most once per period for the whole process) and records the
        time it took as the stage ``trim_heap``; the report carries the
        process's resident set, ``rss_mib``.
        """
        if self.params["trim_heap"]:
            took = trim_heap(0.5 * float(self.params["diagnostics_period"]))
            if took is not None:
                self.record("trim_heap", took)
        links = self._links()  # first: it notes incompatible publishers, which this report then carries
        with self.lock:
            values = self.stats.summary()
            values.update({f"reason.{key}": text[:300] for key, text in sorted(self._reasons.items())})
            counters = Counter(self.stats.counters)
            reasons = dict(self._reasons)
        values.update({key: str(n) for key, n in links.items()})
        rss = resident_mib()
        if rss is not None:
            values["rss_mib"] = f"{rss:.1f}"
        health = period_health(self._last_counters, counters, reasons)
        level, message = health.level, health.message
        if self._status is not None:
            own_level, own_message = self._status()
            if worst(own_level, level) == own_level:
                level, message = own_level, own_message if health.level == "ok" else f"{own_message}; {message}"
        self._last_counters = counters
        stamp = self.node.get_clock().now().to_msg()
        self._diagnostics.publish(diagnostic_array(stamp, self.node.get_fully_qualified_name(), level, message, values,
                                                   hardware_id=_HOST))

    def _links(self) -> dict[str, int]:
        """``matched.<topic>``: subscriptions matched to each of the node's own publishers;
        ``publishers.<topic>``: publishers matched to each of its subscriptions;
        ``incompatible.<topic>``: publishers on each subscription's topic that cannot match it (QoS or type),
        each logged with the reason (``incompatible_publisher``);
        ``service.<name>``: 1 when the service each of its clients calls is ready, else 0."""
        out = {f"matched.{pub.topic_name}": pub.get_subscription_count() for pub in self.node.publishers
               if pub.topic_name not in _INFRASTRUCTURE_TOPICS and not pub.topic_name.endswith("/transition_event")}
        for sub in self.node.subscriptions:
            if sub.topic_name in _INFRASTRUCTURE_TOPICS:
                continue
            out[f"publishers.{sub.topic_name}"] = sub.get_publisher_count()
            reasons = _incompatible_publishers(self.node, sub)
            out[f"incompatible.{sub.topic_name}"] = len(reasons)
            for reason in reasons:
                self.note("incompatible_publisher", reason)
        out.update({f"service.{client.service_name}": int(client.service_is_ready()) for client in self.node.clients})
        return out

    def _changed(self, changed: dict) -> None:
        if "reason_log_period" in changed:
            self.limiter = ReasonLimiter(self._log, float(changed["reason_log_period"]))


def _type_name(msg_type: type) -> str:
    """The ROS name of a message class, ``package/msg/Name``."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def _incompatible_publishers(node: Node, sub: Any) -> list[str]:
    """Why each publisher on ``sub``'s topic cannot be matched to ``sub``: another type, or a QoS it cannot meet."""
    wanted = _type_name(sub.msg_type)
    reasons = []
    for info in node.get_publishers_info_by_topic(sub.topic_name):
        who = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
        if info.topic_type != wanted:
            reasons.append(f"{who} publishes {sub.topic_name} as {info.topic_type}, this node reads {wanted}: "
                           "no message will be received from it")
            continue
        compatibility, reason = qos_check_compatible(info.qos_profile, sub.qos_profile)
        if compatibility == QoSCompatibility.ERROR:
            why = reason.strip().removeprefix("ERROR:").strip().rstrip(";") or "incompatible policy"
            reasons.append(f"{who} offers QoS on {sub.topic_name} that this node's subscription cannot match "
                           f"({why}): no message will be received from it")
    return reasons


class LifecycleGate:
    """Mixin (before ``rclpy.lifecycle.LifecycleNode``) gating a processing node's inputs.

    :attr:`active` is True between *activate* and *deactivate* (or
    shutdown); subscription callbacks call :meth:`admit` and drop the input
    when it returns False.  :meth:`autostart` runs configure and activate.
    """

    active = False

    if TYPE_CHECKING:  # provided by rclpy.lifecycle.LifecycleNode, which follows this mixin
        def trigger_configure(self) -> Any: ...

        def trigger_activate(self) -> Any: ...

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return TransitionCallbackReturn.SUCCESS

    def autostart(self, enabled: bool) -> None:
        """Configure and activate now when ``enabled``."""
        if enabled:
            self.trigger_configure()
            self.trigger_activate()

    def admit(self, kit: NodeKit) -> bool:
        """True when active; otherwise counts ``ignored.inactive`` and returns False."""
        if not self.active:
            kit.count("ignored.inactive")
        return self.active


#: How often the spin loop looks at the stop request, seconds.
STOP_POLL_S = 0.1


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT or SIGTERM while the block runs (the old handlers are restored after).

    A second signal while the event is already set raises ``KeyboardInterrupt``,
    so a stuck shutdown can still be interrupted.  Call from the main thread.
    """
    stop = threading.Event()

    def handler(signum, frame) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


class BackgroundSpin:
    """Spins ``executor`` on a daemon thread until :meth:`close` (for a node living beside other work).

    ``close`` ends the loop, joins the thread and only then shuts the executor
    down: shutting an executor down while another thread spins it fails in
    that thread (its guard condition is destroyed under it).
    """

    def __init__(self, executor: Executor, poll_s: float = 0.05) -> None:
        self.executor = executor
        self._poll_s = poll_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self.executor.context.ok():
                self.executor.spin_once(timeout_sec=self._poll_s)
        except ExternalShutdownException:
            pass

    def close(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._thread.join(timeout_s)
        self.executor.shutdown()


class _JoiningMultiThreadedExecutor(MultiThreadedExecutor):
    """A multi-threaded executor whose :meth:`shutdown` waits for the callbacks still running.

    ``Executor.shutdown`` of rclpy 7 (Jazzy) returns without waiting for
    them, and the thread pool is never shut down, so a service callback could
    still run while its node is destroyed.
    """

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        # First the callbacks (the spin loop has ended, so none is added): they use the
        # executor's guard condition, which the base shutdown destroys.
        pool = getattr(self, "_executor", None)  # the ThreadPoolExecutor running the callbacks
        if pool is not None:
            pool.shutdown(wait=True)  # the queued callbacks run too: cancelling leaves coroutines never awaited
        return super().shutdown(timeout_sec)


class _QuietSingleThreadedExecutor(SingleThreadedExecutor):
    """rclpy's ``SingleThreadedExecutor`` without the extra wake-up it gives itself after every callback.

    rclpy's handler triggers the executor's own guard condition when it has
    taken an entity and again when the callback returns, so that a
    multi-threaded executor adds the entity (and its callback group) back
    to the wait set at once.  A single-threaded executor rebuilds its wait
    set before it waits again anyway, so each trigger only makes that next
    wait return at once with nothing to do, and the wait set is built in
    Python a second time for every message.  After each turn (one callback,
    or a timeout) this executor takes the trigger back with a wait of zero
    on the guard condition alone.  Nothing is lost by that: a wake-up from
    another thread in that moment (a node or task added, a shutdown) is
    read again from the executor's state when the wait set is rebuilt,
    which is the next thing the executor does (tasks, nodes and the
    shutdown flag are looked at before each wait), and the package's spin
    loops (:func:`spin_nodes` with a stop event, :class:`BackgroundSpin`)
    wait at most :data:`STOP_POLL_S` at a time.  Should rclpy's wait
    set not be usable that way, the executor behaves as rclpy's.
    """

    def __init__(self, *, context: rclpy.Context | None = None) -> None:
        super().__init__(context=context)
        self._quiet = True

    def _spin_once_impl(self, timeout_sec: Any = None, wait_condition: Callable[[], bool] = lambda: False) -> None:
        try:
            super()._spin_once_impl(timeout_sec, wait_condition)
        finally:
            if self._quiet:
                self._take_own_trigger()

    def _take_own_trigger(self) -> None:
        """A wait of zero on the executor's guard condition alone, which resets its trigger."""
        guard, context = self._guard, self._context.handle
        if guard is None or context is None or self._is_shutdown or not self._context.ok():
            return
        try:
            with guard.handle, context:
                wait_set = _rclpy.WaitSet(0, 1, 0, 0, 0, 0, context)
                wait_set.clear_entities()
                wait_set.add_guard_condition(guard.handle)
                wait_set.wait(0)
        except Exception:  # noqa: BLE001 - another rclpy: behave as its executor does
            if self._is_shutdown or not self._context.ok():
                return
            self._quiet = False


def _events_executor(*, context: rclpy.Context | None = None) -> Executor:
    """rclpy's ``EventsExecutor`` (``rclpy.experimental``, rclpy 7.1.4 and later on Jazzy) in ``context``
    (None: the default one)."""
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def _events_available() -> bool:
    try:
        from rclpy.experimental import EventsExecutor  # noqa: F401
    except ImportError:
        return False
    return True


#: The environment variable naming the executor of the executables (:data:`EXECUTORS`).
EXECUTOR_VARIABLE = "INVARIANT_RECOGNITION_EXECUTOR"

#: Executors the executables can spin, by name.  Both run every callback on the one thread
#: that spins (the stages' work runs on their worker threads).  ``events``: rclpy's
#: EventsExecutor, which waits in C++ and dispatches each ready entity as it comes; ``single``
#: (the default): rclpy's SingleThreadedExecutor (:class:`_QuietSingleThreadedExecutor`: without
#: its extra wake-up after every callback), which rebuilds a wait set of every entity in Python
#: on each wake-up.  ``events`` costs less CPU per message but rclpy ships it as
#: experimental, with an open segfault when a subscription or publisher with event callbacks is
#: destroyed while the graph changes (ros2/rclpy#1644); the recognizer's ``image``
#: subscription, which comes and goes with ``~/debug_image``'s subscribers, has no event handlers
#: for that reason.  docs/runtime.md gives the measurements.
EXECUTORS: dict[str, Callable[..., Executor]] = {
    "events": _events_executor,
    "single": _QuietSingleThreadedExecutor,
}


def executor_name() -> str:
    """The executor :func:`make_executor` makes by default: the value of :data:`EXECUTOR_VARIABLE`, or when
    it is unset or empty ``single`` (``events``, rclpy's experimental EventsExecutor, is an opt-in:
    :data:`EXECUTORS`)."""
    return os.environ.get(EXECUTOR_VARIABLE, "").strip() or "single"


def make_executor(name: str | None = None, context: rclpy.Context | None = None) -> Executor:
    """A new executor of :data:`EXECUTORS` named ``name`` (None: :func:`executor_name`) in ``context``
    (None: rclpy's default context).

    Raises InvariantRecognitionError for an unknown name, or ``events`` on
    an rclpy without it.
    """
    if name is None:
        name = executor_name()
    if name not in EXECUTORS:
        raise InvariantRecognitionError(f"{EXECUTOR_VARIABLE}={name!r} names no executor; known: "
                                        f"{', '.join(sorted(EXECUTORS))}")
    if name == "events" and not _events_available():
        raise InvariantRecognitionError(f"{EXECUTOR_VARIABLE}=events: this rclpy has no "
                                        "rclpy.experimental.EventsExecutor (Jazzy's rclpy 7.1.4 and later); use single")
    return EXECUTORS[name](context=context)


def spin_nodes(nodes: Sequence[Node], stop: threading.Event | None = None, executor: Executor | None = None) -> None:
    """Spin ``nodes`` until ``stop`` is set (or the context shuts down), then destroy them and shut down.

    ``executor``: the executor to spin them on (not yet spinning anything);
    None: :func:`make_executor`'s choice.  ``stop``: the event of
    :func:`stop_on_signals` when rclpy was initialised without its own
    signal handlers (as :func:`main_of` does): the nodes are then destroyed
    while the context is still valid — callbacks finished first — and the
    context is shut down last.  Destroying a service after rclpy's SIGINT
    handler has already shut the context down can crash Fast DDS when a
    request arrives at that moment (a segmentation fault, seen in about 1 of
    10 stops under load).  Without ``stop`` the executor spins until the
    context is shut down by someone else.
    """
    if executor is None:
        executor = make_executor()
    for node in nodes:
        executor.add_node(node)
    try:
        if stop is None:
            executor.spin()
        else:
            while rclpy.ok() and not stop.is_set():
                executor.spin_once(timeout_sec=STOP_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # A callback still running when the context was shut down from outside can
        # touch an entity being destroyed ("destruction was requested"): that is
        # the shutdown itself, not an error of the run.  While running, re-raise.
        if rclpy.ok():
            raise
    finally:
        executor.shutdown()
        for node in nodes:
            try:
                node.destroy_node()
            except Exception:  # already being torn down by an outside shutdown
                if rclpy.ok():
                    raise
        rclpy.try_shutdown()


class ConsoleMain(Protocol):
    """A console script's entry point: ``main(argv=None)`` returns the exit code."""

    def __call__(self, argv: list[str] | None = None) -> int: ...


def main_of(make: Callable[[], Sequence[Node]], threads: int | None = None) -> ConsoleMain:
    """A console-script ``main(argv)`` that builds nodes with ``make()`` and spins them.

    SIGINT/SIGTERM stop the spin loop (:func:`stop_on_signals`; rclpy's own
    handlers are not installed, so the nodes are destroyed before the context
    is shut down); the nodes spin on :func:`make_executor`'s executor (with
    ``threads``, a multi-threaded one instead of the default single-threaded
    one; ``events`` is kept); a bad start-up value (a package
    error, a parameter outside its declared range or type, or an unknown
    ``INVARIANT_RECOGNITION_EXECUTOR``) is printed as one line and gives exit
    code 2.  numpy's OpenBLAS runs on one thread unless
    ``OPENBLAS_NUM_THREADS`` is set (:func:`invariant_recognition.threads.limit_blas_threads`), and
    OpenCV on one unless ``OPENCV_FOR_THREADS_NUM`` is
    (:func:`~invariant_recognition.threads.limit_opencv_threads`).
    """

    def main(argv: list[str] | None = None) -> int:
        faulthandler.enable()  # a crash in a C library leaves the Python stacks in the log
        limit_blas_threads()  # the stages' thousands of 3x3 and 6x6 LAPACK calls a frame: no thread pool
        limit_opencv_threads()  # nor for one image's filters
        rclpy.init(args=sys.argv if argv is None else argv, signal_handler_options=SignalHandlerOptions.NO)
        with stop_on_signals() as stop:
            executor = None
            try:
                # The executor variable is checked in every case; with ``threads``, the default
                # single-threaded executor gives way to a multi-threaded one.
                executor = make_executor()
                if threads is not None and executor_name() == "single":
                    executor.shutdown()
                    executor = _JoiningMultiThreadedExecutor(num_threads=threads or None)
                nodes = make()
            except (InvariantRecognitionError, ParameterException) as exc:
                print(f"error: {exc}", file=sys.stderr)
                if executor is not None:
                    executor.shutdown()
                rclpy.try_shutdown()
                return 2
            spin_nodes(nodes, stop=stop, executor=executor)
        return 0

    return main
