"""Running the real node processes against a replayed bag, and reading what they published.

:func:`replay` starts the nodes (the separate-process set-up, or the
one-process ``pipeline``) and ``invariant-recognition bag record`` as
subprocesses in the caller's ROS environment, waits — with a probe node —
until the graph is connected, replays a bag with ``invariant-recognition
bag play``, waits for one detections message per image, then stops
everything with SIGINT/SIGTERM and returns the recorded detections and the
processes' exit codes.  :func:`process_offline` runs ``invariant-recognition
process`` on the same bag.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import String

from invariant_recognition.model_file import load_any_model_file
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.nodes._node_base import BackgroundSpin
from invariant_recognition.launcher import (NodeProcesses, PipelineWatch, dds_environment, input_subscribers,
                                                pipeline_commands, pipeline_ready)
from msg_adapters.bag import BagReader
from msg_adapters.detections import parse_detections
from msg_adapters.stamps import header_ns

ROOT = Path(__file__).resolve().parents[2]
BAGS = ROOT / "bags"
PYTHON = sys.executable
IMAGE_TOPIC = "/camera/image_raw"
INFO_TOPIC = "/camera/camera_info"
#: Queues long enough that a short bag replayed on two cores drops nothing, and
#: reliable inputs (QoS overrides of the sensor-data default): a best-effort
#: camera_info lost under load would drop its image, and the test compares every frame.
QUEUE_SIZE = 64
STARTUP_TIMEOUT_S = 60.0
#: Longest wait for the last detections after the replay, seconds (generous: a loaded
#: 2-core machine runs the pipeline several times slower than an idle one).
DETECTIONS_TIMEOUT_S = 150.0
#: Longest wait for the recorder, once the probe has every detections message, to
#: receive the last ones too and close its bag, seconds.
RECORDER_TIMEOUT_S = 30.0
#: One BLAS thread in every process: OpenBLAS' threaded reductions round differently
#: from run to run (a concentric-circle pose moved by ~2e-6 between two runs of
#: ``process``), and the two paths are compared to 1e-9.
DETERMINISTIC = {"OPENBLAS_NUM_THREADS": "1"}


@dataclass
class Replay:
    """What one replay gave: detections and poses by image stamp (ns), exit codes by process."""

    detections: dict[int, dict[str, Any]]
    poses: dict[int, Any]
    exit_codes: dict[str, int]
    logs: dict[str, str]


def model_base(path: Path, labels: list[str]) -> Path:
    """A model base at ``path`` holding ``bags/models/<label>.yaml`` for each label (any model kind)."""
    with ModelBase.open(path, writable=True) as base:
        base.add_many([load_any_model_file(BAGS / "models" / f"{label}.yaml") for label in labels])
    return path


def stamp_of(obj: dict[str, Any]) -> int:
    return int(obj["stamp"]["sec"]) * 1_000_000_000 + int(obj["stamp"]["nanosec"])


def image_count(bag: Path) -> int:
    return next(t.count for t in BagReader(bag).topics() if t.name == IMAGE_TOPIC)


def image_stamps(bag: Path) -> list[int]:
    """Header stamps (ns) of the bag's images, in bag order."""
    headers = [m.deserialize().header for m in BagReader(bag).messages([IMAGE_TOPIC])]
    return [header_ns(h) for h in headers]


def _cli(*args: str) -> list[str]:
    return [PYTHON, "-m", "invariant_recognition", *args]


def node_commands(database: Path, one_process: bool) -> dict[str, list[str]]:
    return pipeline_commands(database, IMAGE_TOPIC, INFO_TOPIC, one_process=one_process,
                             queue_size=QUEUE_SIZE, reliable_inputs=True)


class _Probe:
    """A node in the test process that watches the graph and counts detections."""

    def __init__(self, one_process: bool = False) -> None:
        self.one_process = one_process
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node("e2e_probe", context=self.context)
        self.stamps: list[int] = []
        self._detections = self.node.create_subscription(String, "/recognizer/detections", self._seen,
                                                         QoSProfile(depth=100))
        self._lookup = self.node.create_client(AddDiagnostics, "/model_base/lookup")
        self.watch = PipelineWatch(self.node)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._spin = BackgroundSpin(self._executor)

    def _seen(self, msg: String) -> None:
        self.stamps.append(stamp_of(parse_detections(msg)))

    @property
    def count(self) -> int:
        return len(self.stamps)

    def report(self, bag: Path) -> str:
        """Which frames of ``bag`` have not come back, and what each node last reported it received."""
        missing = [i for i, s in enumerate(image_stamps(bag)) if s not in set(self.stamps)]
        counts = {name: {k: v for k, v in self.watch.values(f"/{name}").items()
                         if k.startswith(("received", "published", "dropped", "matched"))}
                  for name in ("conic_detector", "invariant_descriptor", "recognizer")}
        return f"frames missing (indices): {missing}; last diagnostics: {counts}"

    def connected(self) -> bool:
        # The pipeline with its links matched at both ends, plus the recorder on the outputs
        # (besides this probe, whose own subscription must have matched the recognizer too).
        return (pipeline_ready(self.node, self._lookup, IMAGE_TOPIC, INFO_TOPIC, self.watch, self.one_process)
                and self.watch.matched("/recognizer", "/recognizer/detections") >= 2
                and self.watch.matched("/recognizer", "/recognizer/poses") >= 1
                and self._detections.get_publisher_count() >= 1)

    def close(self) -> None:
        self._spin.close()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def wait_until(condition, what: str, timeout: float, procs: NodeProcesses, detail=lambda: "",
          may_exit: tuple[str, ...] = ()) -> None:
    """Until ``condition()``; AssertionError on timeout or when a process not in ``may_exit`` exits."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for name in procs.exited():
            if name not in may_exit:
                raise AssertionError(f"{name} exited early: {procs.log(name, 2000)}")
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what} {detail()}")


def _wait_for_exit(procs: NodeProcesses, name: str, timeout: float) -> None:
    """Until ``name`` has exited by itself; AssertionError when another process exits first or on timeout."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        exited = procs.exited()
        if name in exited:
            return
        if exited:
            raise AssertionError(f"{exited[0]} exited early: {procs.log(exited[0], 2000)}")
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {name} to exit: {procs.log(name, 2000)}")


def replay(bag: Path, database: Path, tmp: Path, env: dict[str, str], one_process: bool = False,
           rate: float = 0.5, stop_signal: int = signal.SIGINT) -> Replay:
    """Replay ``bag`` into the nodes and record their detections (see the module docstring)."""
    out = tmp / "recorded.mcap"
    env = dds_environment(dict(env, **DETERMINISTIC))
    commands = node_commands(database, one_process)
    expected = image_count(bag)
    # A detections and a poses message per image: the recorder stops by itself once it has them all.
    commands["recorder"] = _cli("bag", "record", "/recognizer/detections", "/recognizer/poses", "-o", str(out),
                                "--max-messages", str(2 * expected))
    procs = NodeProcesses(commands, env, cwd=ROOT)
    procs.start()
    probe = _Probe(one_process)
    failure: AssertionError | None = None
    try:
        wait_until(probe.connected, "the nodes, the recorder and the lookup service to connect", STARTUP_TIMEOUT_S, procs)
        waits = [f"{topic}={count}" for topic, count in input_subscribers(IMAGE_TOPIC, INFO_TOPIC, one_process).items()]
        player = subprocess.run(_cli("bag", "play", str(bag), "--rate", str(rate), "--wait-for", *waits,
                                     "--depth", str(QUEUE_SIZE), "--wait-timeout", "20", "--ack-timeout", "30"),
                                env=env, cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert player.returncode == 0, player.stderr
        # The recorder may get the last messages before the probe does, and stop.
        wait_until(lambda: probe.count >= expected, f"{expected} detections messages", DETECTIONS_TIMEOUT_S, procs,
              lambda: f"(got {probe.count}; {probe.report(bag)})", may_exit=("recorder",))
        _wait_for_exit(procs, "recorder", RECORDER_TIMEOUT_S)
    except AssertionError as exc:
        failure = exc
    finally:
        probe.close()
        # The recorder first, so it closes its bag while the publishers still exist.
        stopped = procs.stop(timeout_s=20.0, first=["recorder"], sig=stop_signal)
    codes = {name: s.returncode for name, s in stopped.items()}
    logs = {name: s.log for name, s in stopped.items()}
    if failure is not None:
        tails = "\n".join(f"--- {name} (exit {codes[name]}):\n{logs[name][-1500:]}" for name in logs)
        raise AssertionError(f"{failure}\n{tails}")
    return Replay(*_read(out), codes, logs)


def _read(path: Path) -> tuple[dict[int, dict[str, Any]], dict[int, Any]]:
    detections, poses = {}, {}
    for message in BagReader(path).messages():
        msg = message.deserialize()
        if message.topic == "/recognizer/detections":
            obj = parse_detections(msg)
            detections[stamp_of(obj)] = obj
        elif message.topic == "/recognizer/poses":
            poses[header_ns(msg.header)] = msg
    return detections, poses


def process_offline(bag: Path, database: Path, tmp: Path, env: dict[str, str]) -> dict[int, dict[str, Any]]:
    """Detections by stamp from ``invariant-recognition process --db database bag``."""
    out = tmp / "processed.mcap"
    done = subprocess.run(_cli("process", "--db", str(database), str(bag), "--out", str(out)),
                          env=dict(env, **DETERMINISTIC), cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return {stamp_of(obj): obj for obj in
            (parse_detections(m.deserialize()) for m in BagReader(out).messages(["/detections"]))}
