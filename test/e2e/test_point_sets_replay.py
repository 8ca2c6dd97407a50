"""End to end: the bundled point-set bag replayed into the real ``shape_acquisition`` and ``point_recognizer``.

First pass: ``model_base`` (writable) and ``shape_acquisition`` (``input:=features``)
run as separate processes, ``invariant-recognition bag play`` replays
``bags/point_sets_turntable.mcap``, and ``~/store`` stores the learned model.
Second pass: ``model_base`` and ``point_recognizer`` run, the bag is replayed
again and ``invariant-recognition bag record`` records
``/point_recognizer/detections``.  Checked against the bag's ground truth:
the model holds the object's points and none of the clutter's; the
recognizer publishes one message per frame under the frame's stamp, and the
basis and every matched point of each detection are the image features of
those model points (by track id); every process exits 0 after SIGINT.
The bundled bag is also what its generator writes.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from _point_set_bag import FRAMES, POINTS, TOPIC, truth_path, write
from _replay import BAGS, PYTHON, ROOT, stamp_of, wait_until
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.nodes._node_base import BackgroundSpin
from invariant_recognition.launcher import NodeProcesses, PipelineWatch, dds_environment
from msg_adapters.bag import BagReader
from msg_adapters.detections import parse_detections

pytestmark = pytest.mark.slow

BAG = BAGS / "point_sets_turntable.mcap"
QUEUE = 64
#: Reliable input with a deep history, so that a replay on a loaded machine loses no frame.
RELIABLE = ["-p", f"qos_overrides.{TOPIC}.subscription.reliability:=reliable",
            "-p", f"qos_overrides.{TOPIC}.subscription.depth:={QUEUE}", "-p", f"queue_size:={QUEUE}",
            "-p", "diagnostics_period:=0.2"]
TIMEOUT_S = 120.0


def _cli(*args: str) -> list[str]:
    return [PYTHON, "-m", "invariant_recognition", *args]


def _node(name: str, *ros_args: str) -> list[str]:
    return [PYTHON, "-m", f"invariant_recognition.nodes.{name}", "--ros-args", *ros_args]


class _Probe:
    """A node in the test process: the nodes' /diagnostics, and a client of ``~/store``."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node("point_sets_probe", context=self.context)
        self.watch = PipelineWatch(self.node)
        self.store = self.node.create_client(AddDiagnostics, "/shape_acquisition/store")
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._spin = BackgroundSpin(self._executor)

    def count(self, node: str, key: str) -> int:
        return int(self.watch.values(node).get(key, 0))

    def close(self) -> None:
        self._spin.close()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _wait(condition, what: str, procs: NodeProcesses, may_exit: tuple[str, ...] = ()) -> None:
    """Until ``condition()``, with the logs of the model base and of what exited on a timeout."""
    wait_until(condition, what, TIMEOUT_S, procs, may_exit=may_exit, detail=lambda: "; logs: " + "; ".join(
        f"{n}: {procs.log(n, 800)}" for n in ("model_base", *procs.exited())))


def _play(env: dict[str, str], subscribers: int = 1) -> None:
    player = subprocess.run(_cli("bag", "play", str(BAG), "--wait-for", f"{TOPIC}={subscribers}", "--depth", str(QUEUE),
                                 "--wait-timeout", "30", "--ack-timeout", "30"),
                            env=env, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert player.returncode == 0, player.stderr


def _store(probe: _Probe, label: str) -> dict:
    """``~/store`` until the acquisition's client of the model base is ready (it answers that it is not)."""
    assert probe.store.wait_for_service(timeout_sec=30.0)
    end = time.monotonic() + 30.0
    while True:
        request = AddDiagnostics.Request(load_namespace=json.dumps({"version": 1, "label": label}))
        future = probe.store.call_async(request)
        while not future.done():
            time.sleep(0.02)
        answer = future.result()
        if answer.success or "not available" not in answer.message or time.monotonic() > end:
            assert answer.success, answer.message
            return json.loads(answer.message)
        time.sleep(0.2)


def _learn(database: Path, env: dict[str, str]) -> dict[str, int]:
    commands = {
        "model_base": _node("model_base", "-p", f"database:={database}", "-p", "allow_writes:=true"),
        "shape_acquisition": _node("shape_acquisition", "-p", "input:=features", "-p", "warmup_frames:=10", *RELIABLE),
    }
    procs = NodeProcesses(commands, env, cwd=ROOT)
    procs.start()
    probe = _Probe()
    try:
        _play(env)
        _wait(lambda: probe.count("/shape_acquisition", "total.count") >= FRAMES, "every frame learned", procs)
        _store(probe, "turntable")
    finally:
        probe.close()
        stopped = procs.stop(timeout_s=20.0)
    return {name: s.returncode for name, s in stopped.items()}


def _recognise(database: Path, env: dict[str, str], out: Path) -> dict[str, int]:
    commands = {
        "model_base": _node("model_base", "-p", f"database:={database}"),
        "point_recognizer": _node("point_recognizer", "-p", "input:=features", *RELIABLE),
        "recorder": _cli("bag", "record", "/point_recognizer/detections", "-o", str(out), "--max-messages", str(FRAMES)),
    }
    procs = NodeProcesses(commands, env, cwd=ROOT)
    procs.start()
    probe = _Probe()
    try:
        _wait(lambda: probe.count("/point_recognizer", "models.read") >= 1
              and probe.watch.matched("/point_recognizer", "/point_recognizer/detections") >= 1,
              "the recognizer to read the model and the recorder to subscribe", procs)
        _play(env)
        _wait(lambda: "recorder" in procs.exited(), f"{FRAMES} detections recorded", procs, may_exit=("recorder",))
    finally:
        probe.close()
        stopped = procs.stop(timeout_s=20.0, first=["recorder"], sig=signal.SIGINT)
    return {name: s.returncode for name, s in stopped.items()}


def test_the_bundled_bag_is_what_its_generator_writes(tmp_path) -> None:
    fresh = write(tmp_path / BAG.name)
    # messages compared decoded: the serialiser's alignment padding is not initialised
    ours = [(m.topic, m.log_time_ns, m.deserialize()) for m in BagReader(BAG).messages()]
    theirs = [(m.topic, m.log_time_ns, m.deserialize()) for m in BagReader(fresh).messages()]
    assert ours == theirs and len(ours) == FRAMES
    assert json.loads(truth_path(fresh).read_text()) == json.loads(truth_path(BAG).read_text())


def test_the_point_set_bag_is_learned_stored_and_recognised_through_node_processes(ros_env, tmp_path) -> None:
    env = dds_environment(dict(ros_env, OPENBLAS_NUM_THREADS="1"))
    truth = json.loads(truth_path(BAG).read_text())
    database = tmp_path / "models.sqlite"
    ModelBase.open(database, writable=True).close()

    codes = _learn(database, env)
    assert codes == {name: 0 for name in codes}
    with ModelBase.open(database) as base:
        _, spec = base.get_point_set("turntable")
    track_ids = [int(i) for i in spec.track_points]  # model point -> track id
    assert sorted(track_ids) == list(range(POINTS))  # every object point, no clutter

    out = tmp_path / "detections.mcap"
    codes = _recognise(database, env, out)
    assert codes == {name: 0 for name in codes}
    answers = {stamp_of(obj): obj for obj in (parse_detections(m.deserialize()) for m in BagReader(out).messages())}
    frames = {f["stamp_ns"]: f for f in truth["frames"]}
    assert sorted(answers) == sorted(frames)
    recognised = 0
    for stamp, obj in answers.items():
        ids = frames[stamp]["ids"]  # image index -> track id
        assert obj["frame_id"] == "camera_optical_frame"
        for d in obj["detections"]:
            assert d["kind"] == "point_set" and d["label"] == "turntable"
            assert [ids[i] for i in d["basis"]] == [track_ids[p] for p in spec.basis]
            assert all(ids[i] == track_ids[p] for p, i in d["matches"])
        recognised += bool(obj["detections"])
    assert recognised >= 0.9 * FRAMES
