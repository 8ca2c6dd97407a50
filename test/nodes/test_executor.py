"""The executables' executor: chosen by name from INVARIANT_RECOGNITION_EXECUTOR, an unknown one fails at start-up.

Under either executor an executable answers its service and stops with exit
code 0 on SIGINT (the shutdown tests run the default under load).
"""

from __future__ import annotations

import subprocess
import threading
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import String

from _node_rig import call_answered, lookup_client, model_base_file, production_executor, stop_cleanly
from invariant_recognition.errors import InvariantRecognitionError
from invariant_recognition.nodes._node_base import (EXECUTOR_VARIABLE, EXECUTORS, STOP_POLL_S, _events_available,
                                                    executor_name, make_executor)
from invariant_recognition.launcher import node_command
from msg_adapters import model_service as proto

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def context(ros_env):
    rclpy.init()
    yield
    rclpy.shutdown()


def test_single_is_rclpys_single_threaded_executor(context) -> None:
    executor = make_executor("single")
    assert isinstance(executor, SingleThreadedExecutor)
    executor.shutdown()


def _own_guard_triggered(executor, context_handle) -> bool:
    """Whether the executor's own guard condition is triggered now (a zero wait on it alone, which resets it)."""
    with executor._guard.handle, context_handle:
        wait_set = _rclpy.WaitSet(0, 1, 0, 0, 0, 0, context_handle)
        wait_set.clear_entities()
        wait_set.add_guard_condition(executor._guard.handle)
        wait_set.wait(0)
        return bool(wait_set.get_ready_entities("guard_condition"))


@pytest.mark.parametrize("name", ["single", "rclpy"])
def test_single_leaves_no_wake_up_of_its_own_after_a_callback(context, name: str) -> None:
    # rclpy's executor triggers its own guard condition after every callback, so its next
    # wait returns at once with nothing to do; "single" takes that trigger back.
    executor = make_executor("single") if name == "single" else SingleThreadedExecutor()
    node = Node("quiet_probe")
    publisher_node = Node("quiet_probe_publisher")
    got: list[String] = []
    node.create_subscription(String, "quiet_probe", got.append, QoSProfile(depth=10))
    publisher = publisher_node.create_publisher(String, "quiet_probe", QoSProfile(depth=10))
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 10
        while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        for k in range(3):
            publisher.publish(String(data=str(k)))
            while len(got) <= k and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.5)
            assert [m.data for m in got] == [str(i) for i in range(k + 1)]
            assert _own_guard_triggered(executor, node.context.handle) is (name == "rclpy")
    finally:
        executor.shutdown()
        node.destroy_node()
        publisher_node.destroy_node()


def test_single_runs_a_task_added_from_another_thread(context) -> None:
    # A wake-up from another thread may be taken back by the executor, but the task is
    # found when the wait set is rebuilt: it runs within the spin loop's poll period.
    executor = make_executor("single")
    node = Node("quiet_task_probe")
    executor.add_node(node)
    ran = threading.Event()
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=STOP_POLL_S)

    thread = threading.Thread(target=spin)
    thread.start()
    try:
        for _ in range(20):
            ran.clear()
            executor.create_task(ran.set)
            assert ran.wait(10 * STOP_POLL_S)
    finally:
        stop.set()
        thread.join(5)
        executor.shutdown()
        node.destroy_node()


def test_the_variable_chooses_and_single_is_the_default(context, monkeypatch) -> None:
    monkeypatch.delenv(EXECUTOR_VARIABLE, raising=False)
    assert executor_name() == "single"
    executor = make_executor()
    assert isinstance(executor, SingleThreadedExecutor)
    executor.shutdown()
    if not _events_available():
        pytest.skip("this rclpy has no EventsExecutor")
    from rclpy.experimental import EventsExecutor

    monkeypatch.setenv(EXECUTOR_VARIABLE, " events ")
    assert executor_name() == "events"
    executor = make_executor()
    assert type(executor) is type(EventsExecutor())  # a factory in rclpy.experimental, not a class
    executor.shutdown()


@pytest.mark.parametrize("name", ["", "single", "events"])
def test_the_node_rigs_spin_the_executor_the_executables_make(context, monkeypatch, name: str) -> None:
    if name == "events" and not _events_available():
        pytest.skip("this rclpy has no EventsExecutor")
    monkeypatch.setenv(EXECUTOR_VARIABLE, name)
    made = make_executor()
    own = rclpy.Context()
    rclpy.init(context=own)
    try:
        rig = production_executor(own)
        assert type(rig) is type(made) and rig.context is own
        rig.shutdown()
    finally:
        made.shutdown()
        rclpy.shutdown(context=own)


def test_an_unknown_name_is_refused_with_the_known_ones() -> None:
    with pytest.raises(InvariantRecognitionError, match="names no executor; known: events, single"):
        make_executor("multi")
    assert sorted(EXECUTORS) == ["events", "single"]


def test_an_executable_with_an_unknown_executor_exits_2_and_says_why(ros_env, tmp_path) -> None:
    database = model_base_file(tmp_path / "models.sqlite")
    env = dict(ros_env, **{EXECUTOR_VARIABLE: "fastest"})
    done = subprocess.run(node_command("model_base", ["-p", f"database:={database}"]), env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert f"{EXECUTOR_VARIABLE}='fastest' names no executor" in done.stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in sorted(EXECUTORS) if n != "events" or _events_available()])
def test_an_executable_answers_and_stops_cleanly_under_each_executor(ros_env, tmp_path, name) -> None:
    database = model_base_file(tmp_path / "models.sqlite")
    env = dict(ros_env, **{EXECUTOR_VARIABLE: name})
    proc = subprocess.Popen(node_command("model_base", ["-p", f"database:={database}"]), env=env, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        with lookup_client() as client:
            assert client.wait_for_service(timeout_sec=30)
            response = call_answered(client, proto.service_request(proto.lookup_request([[3.0, 3.0]])))
            assert response is not None and response.success, response
            assert len(proto.parse_lookup_answer(proto.answer_of(response)).hits) == 1
    finally:
        stop_cleanly(proc)


def test_the_nodes_publishers_and_subscriptions_carry_no_qos_event_handlers(ros_context) -> None:
    """The single-threaded executor walks every event handler on each wake-up; the report finds mismatches instead."""
    from invariant_recognition.nodes.conic_detector import ConicDetectorNode
    from invariant_recognition.nodes.invariant_descriptor import InvariantDescriptorNode
    from invariant_recognition.nodes.recognizer import RecognizerNode

    for make in (ConicDetectorNode, InvariantDescriptorNode, RecognizerNode):
        node = make(context=ros_context)
        try:
            ours = [p for p in node.publishers if p.topic_name != "/parameter_events"]  # rclpy's own
            assert {p.topic_name for p in ours} >= {"/diagnostics"}
            assert [p.topic_name for p in ours if p.event_handlers] == []
            subscriptions = list(node.subscriptions)
            assert subscriptions and not any(s.event_handlers for s in subscriptions), make.__name__
        finally:
            node.destroy_node()
