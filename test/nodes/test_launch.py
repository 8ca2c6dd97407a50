"""The process launcher: commands for every set-up, stopping with SIGINT, escalation."""

from __future__ import annotations

import sys
import time

import pytest

from invariant_recognition.errors import InputError
from invariant_recognition.nodes.launch import NodeProcesses, node_command, pipeline_commands


def test_separate_and_one_process_commands() -> None:
    separate = pipeline_commands("/tmp/m.sqlite", "/cam/image", "/cam/info")
    assert list(separate) == ["model_base", "conic_detector", "invariant_descriptor", "recognizer"]
    assert "database:=/tmp/m.sqlite" in separate["model_base"]
    assert "image:=/cam/image" in separate["conic_detector"] and "camera_info:=/cam/info" in separate["recognizer"]
    one = pipeline_commands("/tmp/m.sqlite", one_process=True, queue_size=8)
    assert list(one) == ["pipeline"] and "queue_size:=8" in one["pipeline"]


def test_reliable_inputs_override_every_input() -> None:
    cmd = pipeline_commands("m.sqlite", "/cam/image", "/cam/info", reliable_inputs=True, queue_size=32)["recognizer"]
    for topic in ("/cam/image", "/cam/info", "/conics", "/descriptors", "/conic_detector/edges"):
        assert f"qos_overrides.{topic}.subscription.reliability:=reliable" in cmd
        assert f"qos_overrides.{topic}.subscription.depth:=32" in cmd


def test_rejects_unknown_node() -> None:
    with pytest.raises(InputError, match="unknown node 'detector'"):
        node_command("detector")


def test_stop_sends_sigint_and_collects_exit_codes() -> None:
    waits = "import signal, sys, time; signal.signal(signal.SIGINT, lambda *a: sys.exit(0)); print('up', flush=True); time.sleep(60)"
    with NodeProcesses({"a": [sys.executable, "-c", waits]}) as procs:
        assert procs.exited() == []
        deadline = time.monotonic() + 10
        while "up" not in procs.log("a") and time.monotonic() < deadline:
            time.sleep(0.05)
    assert procs.stopped["a"].returncode == 0
    assert "up" in procs.stopped["a"].log


def test_stop_escalates_for_a_process_that_ignores_sigint() -> None:
    stubborn = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('up', flush=True); time.sleep(60)"
    procs = NodeProcesses({"b": [sys.executable, "-c", stubborn]})
    procs.start()

    deadline = time.monotonic() + 10
    while "up" not in procs.log("b") and time.monotonic() < deadline:
        time.sleep(0.05)
    stopped = procs.stop(timeout_s=0.5)
    assert stopped["b"].returncode == -15  # SIGTERM after SIGINT was ignored
