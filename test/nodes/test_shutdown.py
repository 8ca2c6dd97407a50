"""Stopping a node executable with SIGINT/SIGTERM while requests arrive: exit code 0, no crash.

rclpy's own SIGINT handler shuts the context down before the nodes are
destroyed; destroying a service after that, while a request arrives, crashed
``model_base`` with a segmentation fault in about 1 stop in 10.  The
executables now stop their spin loop on the signal, destroy the nodes and
shut the context down last (``_node_base.stop_on_signals`` / ``spin_nodes``).
"""

from __future__ import annotations

import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from _node_rig import lookup_client, model_base_file, stop_cleanly
from invariant_recognition.nodes._node_base import BackgroundSpin
from invariant_recognition.launcher import node_command
from msg_adapters import model_service as proto

ROOT = Path(__file__).resolve().parents[2]
#: Stops per signal; each under a stream of lookups.
STOPS = 5


@pytest.fixture
def hammer(ros_env):
    with lookup_client("hammer") as client:
        yield client


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_model_base_stops_cleanly_while_lookups_arrive(hammer, ros_env, tmp_path, sig) -> None:
    database = model_base_file(tmp_path / "models.sqlite")
    request = proto.service_request(proto.lookup_request([[3.0, 3.0]] * 50))
    for stop in range(STOPS):
        proc = subprocess.Popen(node_command("model_base", ["-p", f"database:={database}"]), env=ros_env, cwd=ROOT,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            assert hammer.wait_for_service(timeout_sec=30), proc.stderr
            answered = []
            # Until the first answer (right after discovery Fast DDS can lose responses whose writer has not
            # matched the client yet, ros2/rmw_fastrtps#842), then for the window: the stop comes while
            # lookups are being answered.
            first = time.monotonic() + 20
            while not answered and time.monotonic() < first:
                hammer.call_async(request).add_done_callback(answered.append)
                time.sleep(0.002)
            end = time.monotonic() + 0.4 + 0.15 * stop
            while time.monotonic() < end:
                hammer.call_async(request).add_done_callback(answered.append)
                time.sleep(0.002)
        finally:
            stop_cleanly(proc, sig)
        assert answered, "no lookup was answered before the stop"
        # The next start must not see this one's service.
        deadline = time.monotonic() + 10
        while hammer.service_is_ready() and time.monotonic() < deadline:
            time.sleep(0.05)


def test_background_spin_runs_callbacks_and_stops_without_an_error_in_its_thread(ros_env, monkeypatch) -> None:
    errors = []
    monkeypatch.setattr(threading, "excepthook", errors.append)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("ticker", context=context)
    ticks = []
    node.create_timer(0.001, lambda: ticks.append(1))
    for _ in range(5):  # stop while callbacks are due
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spin = BackgroundSpin(executor)
        before = len(ticks)
        deadline = time.monotonic() + 5
        while len(ticks) == before and time.monotonic() < deadline:
            time.sleep(0.001)
        spin.close()
        assert len(ticks) > before and not spin._thread.is_alive()
    node.destroy_node()
    rclpy.shutdown(context=context)
    assert errors == []
