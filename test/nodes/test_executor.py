"""The executables' executor: chosen by name from INVARIANT_RECOGNITION_EXECUTOR, an unknown one fails at start-up.

Under either executor an executable answers its service and stops with exit
code 0 on SIGINT (the shutdown tests run the default under load).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from _node_rig import call_answered, lookup_client, model_base_file, production_executor, stop_cleanly
from invariant_recognition.errors import InvariantRecognitionError
from invariant_recognition.nodes._node_base import (EXECUTOR_VARIABLE, EXECUTORS, _events_available, executor_name,
                                                    make_executor)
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
    assert type(executor) is SingleThreadedExecutor
    executor.shutdown()


def test_the_variable_chooses_and_single_is_the_default(context, monkeypatch) -> None:
    monkeypatch.delenv(EXECUTOR_VARIABLE, raising=False)
    assert executor_name() == "single"
    executor = make_executor()
    assert type(executor) is SingleThreadedExecutor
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
