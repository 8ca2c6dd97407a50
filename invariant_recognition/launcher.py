"""Starting and stopping the pipeline's node processes (a small stand-in for ``ros2 launch``).

Each node runs as ``python -m invariant_recognition.nodes.<name> --ros-args
...`` with the current interpreter, so this works the same in a venv and in
a sourced ROS 2 workspace.  :class:`NodeProcesses` starts a set of them,
notices one that exits early, and stops them all with SIGINT (the signal
``ros2 launch`` sends), escalating to SIGTERM and SIGKILL for one that does
not stop in time, collecting each one's exit code and log.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile

from msg_adapters.diagnostics import diagnostic_values

from .errors import InputError

__all__ = ["FASTDDS_PROFILE", "dds_environment", "NODE_NAMES", "PIPELINE_TOPICS", "PIPELINE_LINKS", "PIPELINE_READS",
           "PipelineWatch", "inputs_read",
           "input_subscribers", "pipeline_ready", "node_command", "pipeline_commands", "NodeProcesses", "Stopped"]

#: The package's Fast DDS profile: a 4 MiB shared-memory segment instead of 512 KiB (see the file).
FASTDDS_PROFILE = Path(__file__).resolve().parent / "config" / "fastdds_profile.xml"

#: The environment variable Fast DDS 2.x (ROS 2 Jazzy) reads its XML profiles from.
FASTDDS_PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


def dds_environment(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: this process's) with :data:`FASTDDS_PROFILE` as Fast DDS's profile file.

    Left as it is when a profile file is already set, or when another RMW
    than Fast DDS is chosen (``RMW_IMPLEMENTATION``).
    """
    out = dict(os.environ if env is None else env)
    rmw = out.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") or "rmw_fastrtps_cpp"
    if rmw.startswith("rmw_fastrtps") and not out.get(FASTDDS_PROFILE_VARIABLE):
        out[FASTDDS_PROFILE_VARIABLE] = str(FASTDDS_PROFILE)
    return out


#: Topics between the stages of the separate-process set-up (resolved names).
PIPELINE_TOPICS = ("/conics", "/descriptors", "/conic_detector/edges")

#: The executables of the separate-process set-up, in start-up order.
NODE_NAMES = ("model_base", "conic_detector", "invariant_descriptor", "recognizer")


def node_command(name: str, ros_args: Sequence[str] = ()) -> list[str]:
    """The command line that runs node ``name`` with ``--ros-args ros_args``."""
    if name not in (*NODE_NAMES, "pipeline"):
        raise InputError(f"unknown node {name!r}; known: {', '.join((*NODE_NAMES, 'pipeline'))}")
    return [sys.executable, "-m", f"invariant_recognition.nodes.{name}", "--ros-args", *ros_args]


def pipeline_commands(
    database: str | os.PathLike[str],
    image_topic: str = "/camera/image_raw",
    camera_info_topic: str = "/camera/camera_info",
    one_process: bool = False,
    queue_size: int | None = None,
    reliable_inputs: bool = False,
) -> dict[str, list[str]]:
    """Commands of the whole pipeline reading ``image_topic`` and ``camera_info_topic``.

    ``database``: the model base's SQLite file; ``queue_size``: frames each
    node keeps waiting (None: the nodes' default).  ``reliable_inputs``
    overrides the sensor-data (best-effort) QoS of every input with
    reliable delivery and a history of ``queue_size``, and gives the
    internal topics' publishers that history too (a reliable keep-last
    writer overwrites what a slow reader has not acknowledged): for
    replaying a bag where every frame must arrive, not for a live camera
    (the replayer needs a deep enough history as well, ``bag play
    --depth``).  Outputs are the
    recognizer's ``/recognizer/detections``, ``/recognizer/poses`` and
    ``/recognizer/markers``.
    """
    remaps = ["-r", f"image:={image_topic}", "-r", f"camera_info:={camera_info_topic}"]
    # The recognizer's join buffer holds at least as many frames as its queue.
    queue = [] if queue_size is None else ["-p", f"queue_size:={int(queue_size)}",
                                           "-p", f"join_size:={max(int(queue_size), 30)}"]
    if reliable_inputs:
        depth = 64 if queue_size is None else int(queue_size)
        for topic in (image_topic, camera_info_topic, *PIPELINE_TOPICS):
            queue += ["-p", f"qos_overrides.{topic}.subscription.reliability:=reliable",
                      "-p", f"qos_overrides.{topic}.subscription.depth:={depth}"]
        # A reliable keep-last writer drops its oldest unacknowledged message when its
        # history is full: the stages' writers need the readers' depth too.
        for topic in PIPELINE_TOPICS:
            queue += ["-p", f"qos_overrides.{topic}.publisher.depth:={depth}"]
    db = ["-p", f"database:={os.fspath(database)}"]
    if one_process:
        return {"pipeline": node_command("pipeline", [*remaps, *queue, *db])}
    return {
        "model_base": node_command("model_base", db),
        "conic_detector": node_command("conic_detector", [*remaps, *queue]),
        "invariant_descriptor": node_command("invariant_descriptor", queue),
        "recognizer": node_command("recognizer", [*remaps, *queue]),
    }


#: Subscriptions the stages' outputs must have matched before the first frame is sent:
#: (node, topic) -> count.  A reliable, volatile message published before its
#: reader is matched is lost, and a node's graph entry appears before its
#: endpoints are matched (seen under load as the first frames of a replay lost).
PIPELINE_LINKS = {
    ("/conic_detector", "/conics"): 2,  # invariant_descriptor, recognizer
    ("/conic_detector", "/conic_detector/edges"): 1,  # recognizer
    ("/invariant_descriptor", "/descriptors"): 1,  # recognizer
}
#: The same links seen from their readers: ``(node, topic)`` -> publishers matched to its subscription.
PIPELINE_READS = {
    ("/invariant_descriptor", "/conics"): 1,
    ("/recognizer", "/conics"): 1,
    ("/recognizer", "/conic_detector/edges"): 1,
    ("/recognizer", "/descriptors"): 1,
}


class PipelineWatch:
    """The latest ``/diagnostics`` values of every node, as seen by ``node`` (any rclpy node).

    Every node of the package reports ``matched.<topic>`` for its outputs
    and ``publishers.<topic>`` for its inputs (:class:`~._node_base.NodeKit`),
    so this tells from outside the processes whether the pipeline's
    internal links are matched at both ends.
    """

    def __init__(self, node) -> None:
        self._latest: dict[str, dict[str, str]] = {}
        self._lock = threading.Lock()
        self._sub = node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, QoSProfile(depth=50))

    def _on_diagnostics(self, msg) -> None:
        with self._lock:
            self._latest.update(diagnostic_values(msg))

    def values(self, node_name: str) -> dict[str, str]:
        """The last reported values of ``node_name`` (fully qualified, e.g. ``/recognizer``); {} if none yet."""
        with self._lock:
            return dict(self._latest.get(node_name, {}))

    def matched(self, node_name: str, topic: str) -> int:
        """Subscriptions matched to ``node_name``'s publisher on ``topic`` at its last report (0: unknown)."""
        return int(self.values(node_name).get(f"matched.{topic}", 0))

    def publishers(self, node_name: str, topic: str) -> int:
        """Publishers matched to ``node_name``'s subscription on ``topic`` at its last report (0: unknown)."""
        return int(self.values(node_name).get(f"publishers.{topic}", 0))

    def service_ready(self, node_name: str, service: str) -> bool:
        """Whether ``node_name``'s client of ``service`` saw it ready at its last report (False: unknown)."""
        return self.values(node_name).get(f"service.{service}") == "1"

    def links_matched(self) -> bool:
        """True when every link is matched at its writer (:data:`PIPELINE_LINKS`) and at its readers
        (:data:`PIPELINE_READS`), and the recognizer's lookup client sees the model base: from then
        on nothing a stage sends is lost to discovery."""
        return (all(self.matched(name, topic) >= count for (name, topic), count in PIPELINE_LINKS.items())
                and all(self.publishers(name, topic) >= count for (name, topic), count in PIPELINE_READS.items())
                and self.service_ready("/recognizer", "/model_base/lookup"))


def input_subscribers(image_topic: str, camera_info_topic: str, one_process: bool = False) -> dict[str, int]:
    """Subscriptions the pipeline has on its inputs: the detector reads the image, it and the recognizer
    the camera_info (what a replayer must see matched before the first frame: ``bag play --wait-for``);
    in the one-process ``pipeline`` only the detector reads the camera_info (it hands it on)."""
    return {image_topic: 1, camera_info_topic: 1 if one_process else 2}


def inputs_read(watch: PipelineWatch, image_topic: str, camera_info_topic: str, one_process: bool = False) -> bool:
    """True when the pipeline's input subscriptions have each matched a publisher (a replayer's made
    beforehand), as the nodes last reported: from then on no frame it sends is lost to discovery."""
    readers = [("/conic_detector", image_topic), ("/conic_detector", camera_info_topic)]
    if not one_process:
        readers.append(("/recognizer", camera_info_topic))
    return all(watch.publishers(name, topic) >= 1 for name, topic in readers)


def pipeline_ready(node, lookup_client, image_topic: str, camera_info_topic: str,
                   watch: PipelineWatch | None = None, one_process: bool = False) -> bool:
    """True when every stage of the pipeline is subscribed to its inputs and the model base answers.

    ``node``: any rclpy node on the pipeline's domain (its graph view is
    used); ``lookup_client``: a client of ``/model_base/lookup``;
    ``watch``: a :class:`PipelineWatch` on ``node``, to also require the
    internal links matched (:data:`PIPELINE_LINKS`; the replayer checks its
    own publishers itself, with :func:`input_subscribers`).
    ``one_process``: the ``pipeline`` executable, whose stages are linked
    inside the process (no internal topics to wait for).
    """
    inputs = input_subscribers(image_topic, camera_info_topic, one_process)
    linked = one_process or (
        node.count_subscribers("/conics") >= 2 and node.count_subscribers("/descriptors") >= 1
        and node.count_subscribers("/conic_detector/edges") >= 1 and (watch is None or watch.links_matched()))
    return (all(node.count_subscribers(topic) >= count for topic, count in inputs.items()) and linked
            and node.count_publishers("/recognizer/detections") >= 1 and lookup_client.service_is_ready())


@dataclass(frozen=True)
class Stopped:
    """How one process ended: exit code and the tail of what it logged."""

    name: str
    returncode: int
    log: str


class NodeProcesses:
    """A set of node processes started together and stopped together.

    ``commands``: name → command line; ``env``: their environment (default:
    this process's), with the package's Fast DDS profile
    (:func:`dds_environment`).  Logs go to temporary files (no pipe can fill
    up and block a node).  Use as a context manager: leaving the block stops every
    process.
    """

    def __init__(self, commands: Mapping[str, Sequence[str]], env: Mapping[str, str] | None = None,
                 cwd: str | os.PathLike[str] | None = None) -> None:
        self._commands = {name: list(cmd) for name, cmd in commands.items()}
        self._env = dds_environment(env)
        self._cwd = cwd
        self._procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, IO[str]] = {}
        self.stopped: dict[str, Stopped] = {}

    def __enter__(self) -> NodeProcesses:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        self.stopped = {}
        for name, cmd in self._commands.items():
            log = tempfile.TemporaryFile(mode="w+", prefix=f"{name}-")
            self._logs[name] = log
            self._procs[name] = subprocess.Popen(cmd, env=self._env, cwd=self._cwd, stdout=log, stderr=subprocess.STDOUT,
                                                 stdin=subprocess.DEVNULL, text=True, preexec_fn=_default_sigint)

    def exited(self) -> list[str]:
        """Names of the processes that have already exited."""
        return [name for name, proc in self._procs.items() if proc.poll() is not None]

    def log(self, name: str, tail: int = 4000) -> str:
        """The last ``tail`` characters ``name`` logged so far."""
        # pread: the file offset is shared with the writing child, so reading must not move it.
        fd = self._logs[name].fileno()
        size = os.fstat(fd).st_size
        start = max(0, size - 4 * tail)  # up to 4 bytes a character
        return os.pread(fd, size - start, start).decode("utf-8", errors="replace")[-tail:]

    def stop(self, timeout_s: float = 10.0, first: Sequence[str] = (),
             sig: int = signal.SIGINT) -> dict[str, Stopped]:
        """Stop every process with ``sig`` (default SIGINT), escalating to SIGTERM / SIGKILL; how each ended.

        ``first``: processes stopped (and waited for) one by one before the
        others, e.g. a recorder that must close its bag while the publishers
        it records still exist.  Each gets ``timeout_s`` to exit before the
        escalation.
        """
        unknown = [name for name in first if name not in self._procs]
        if unknown:
            raise InputError(f"cannot stop {unknown} first: not started (started: {', '.join(self._procs)})")
        for name in first:
            self._stop_one(name, sig, timeout_s, signalled=False)
        for name, proc in self._procs.items():
            if name not in self.stopped and proc.poll() is None:
                proc.send_signal(sig)
        for name in self._procs:
            if name not in self.stopped:
                self._stop_one(name, sig, timeout_s, signalled=True)
        for log in self._logs.values():
            log.close()
        self._procs.clear()
        self._logs.clear()
        return self.stopped

    def _stop_one(self, name: str, sig: int, timeout_s: float, signalled: bool) -> None:
        """Wait ``timeout_s`` for ``name`` to exit after ``sig`` (sent now unless ``signalled``), then escalate.

        ``sig`` is not sent twice: a second SIGINT interrupts a node's clean stop.
        """
        proc = self._procs[name]
        if not signalled and proc.poll() is None:
            proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            for escalation in (signal.SIGTERM, signal.SIGKILL):
                if proc.poll() is None:
                    proc.send_signal(escalation)
                try:
                    proc.wait(timeout=5.0)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self.stopped[name] = Stopped(name, proc.returncode, self.log(name))


def _default_sigint() -> None:
    """In a child before its command runs: SIGINT back to its default action.

    A launcher started where SIGINT is ignored (a background job of a
    non-interactive shell) would pass the ignoring on through exec, and its
    nodes would then sit out the stop signal until the SIGTERM escalation.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
