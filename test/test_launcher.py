"""The process launcher: commands for every set-up, stopping with SIGINT, escalation."""

from __future__ import annotations

import os
from pathlib import Path
import signal
import sys
import time

import pytest
from builtin_interfaces.msg import Time

from invariant_recognition.errors import InputError
from invariant_recognition.launcher import (PIPELINE_LINKS, PIPELINE_READS, NodeProcesses, PipelineWatch,
                                                inputs_read, node_command, pipeline_commands)
from msg_adapters.diagnostics import diagnostic_array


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
    for topic in ("/conics", "/descriptors", "/conic_detector/edges"):  # the stages' own writers too
        assert f"qos_overrides.{topic}.publisher.depth:=32" in cmd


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


def _wait_up(procs: NodeProcesses, *names: str) -> None:
    deadline = time.monotonic() + 10
    while not all("up" in procs.log(n) for n in names) and time.monotonic() < deadline:
        time.sleep(0.05)


def test_stop_takes_the_first_ones_first_with_the_signal_asked_for() -> None:
    # Each prints the time it got SIGTERM and exits; "rec" must be gone before the others are signalled.
    stamps = ("import signal, sys, time; signal.signal(signal.SIGTERM, lambda *a: (print('got', time.monotonic(), "
              "flush=True), sys.exit(0))); print('up', flush=True); time.sleep(60)")
    slow_exit = ("import signal, sys, time\n"
                 "def bye(*a):\n    time.sleep(0.5); print('left', time.monotonic(), flush=True); sys.exit(0)\n"
                 "signal.signal(signal.SIGTERM, bye); print('up', flush=True); time.sleep(60)")
    procs = NodeProcesses({"node": [sys.executable, "-c", stamps], "rec": [sys.executable, "-c", slow_exit]})
    procs.start()
    _wait_up(procs, "node", "rec")
    stopped = procs.stop(first=["rec"], sig=signal.SIGTERM)
    assert {n: s.returncode for n, s in stopped.items()} == {"rec": 0, "node": 0}
    left = float(stopped["rec"].log.split("left")[1].split()[0])
    got = float(stopped["node"].log.split("got")[1].split()[0])
    assert got > left


def test_log_reading_does_not_disturb_what_the_process_writes() -> None:
    # The log file's offset is shared with the child: reading it must not make later lines overwrite earlier ones.
    chatty = "import time\nfor i in range(40):\n    print(f'line {i:02d}', flush=True); time.sleep(0.01)"
    procs = NodeProcesses({"c": [sys.executable, "-c", chatty]})
    procs.start()
    deadline = time.monotonic() + 20
    while not procs.exited() and time.monotonic() < deadline:
        procs.log("c")
    log = procs.stop()["c"].log
    assert log.split() == [w for i in range(40) for w in ("line", f"{i:02d}")]


def test_stop_refuses_to_take_first_a_process_it_did_not_start(tmp_path: Path) -> None:
    up = tmp_path / "up"
    procs = NodeProcesses({"a": [sys.executable, "-c", f"import pathlib, time; pathlib.Path({str(up)!r}).touch(); "
                                                       "time.sleep(60)"]})
    procs.start()
    deadline = time.monotonic() + 60.0
    while not up.exists() and time.monotonic() < deadline:  # a SIGINT during start-up ends it otherwise
        time.sleep(0.01)
    with pytest.raises(InputError, match=r"cannot stop \['recorder'\] first: not started \(started: a\)"):
        procs.stop(first=["recorder"])
    assert procs.stop()["a"].returncode == -2  # the plain SIGINT default


def test_children_stop_on_sigint_even_when_the_launcher_ignores_it(tmp_path: Path) -> None:
    up = tmp_path / "up"
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as in a background job of a non-interactive shell
    try:
        procs = NodeProcesses({"a": [sys.executable, "-c", f"import pathlib, time; pathlib.Path({str(up)!r}).touch(); "
                                                           "time.sleep(60)"]})
        procs.start()
    finally:
        signal.signal(signal.SIGINT, before)
    deadline = time.monotonic() + 60.0
    while not up.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert procs.stop(timeout_s=30.0)["a"].returncode == -2  # SIGINT ended it, no SIGTERM escalation


class _FakeNode:
    """Just enough of an rclpy node for PipelineWatch: keeps the subscription callback."""

    def create_subscription(self, msg_type, topic, callback, qos):
        self.topic, self.callback = topic, callback


def _report(watch_node: _FakeNode, name: str, matched: dict[str, int] | None = None,
            publishers: dict[str, int] | None = None, services: dict[str, int] | None = None) -> None:
    """One ``/diagnostics`` report of node ``name``: subscriptions per output, publishers per input,
    readiness of the services its clients call."""
    values = {f"matched.{topic}": n for topic, n in (matched or {}).items()}
    values.update({f"publishers.{topic}": n for topic, n in (publishers or {}).items()})
    values.update({f"service.{name}": n for name, n in (services or {}).items()})
    watch_node.callback(diagnostic_array(Time(), name, "ok", "running", values))


DESCRIPTOR_READS = {"/conics": 1}
RECOGNIZER_READS = {"/conics": 1, "/conic_detector/edges": 1, "/descriptors": 1}
LOOKUP_READY = {"/model_base/lookup": 1}


def test_pipeline_watch_needs_every_link_matched_at_its_writer() -> None:
    node = _FakeNode()
    watch = PipelineWatch(node)
    assert node.topic == "/diagnostics" and not watch.links_matched()
    _report(node, "/recognizer", publishers=RECOGNIZER_READS, services=LOOKUP_READY)
    _report(node, "/conic_detector", {"/conics": 2, "/conic_detector/edges": 1})
    assert watch.matched("/conic_detector", "/conics") == 2 and not watch.links_matched()
    _report(node, "/invariant_descriptor", {"/descriptors": 0}, DESCRIPTOR_READS)
    assert not watch.links_matched()
    _report(node, "/invariant_descriptor", {"/descriptors": 1}, DESCRIPTOR_READS)
    assert watch.links_matched()
    _report(node, "/conic_detector", {"/conics": 1, "/conic_detector/edges": 1})  # a reader went away
    assert not watch.links_matched()
    assert {name for name, _ in PIPELINE_LINKS} == {"/conic_detector", "/invariant_descriptor"}


def test_pipeline_watch_needs_every_link_matched_at_its_readers() -> None:
    node = _FakeNode()
    watch = PipelineWatch(node)
    _report(node, "/conic_detector", {"/conics": 2, "/conic_detector/edges": 1})
    _report(node, "/invariant_descriptor", {"/descriptors": 1})
    assert not watch.links_matched()  # matched at the writers only
    _report(node, "/invariant_descriptor", {"/descriptors": 1}, DESCRIPTOR_READS)
    _report(node, "/recognizer", publishers=dict(RECOGNIZER_READS, **{"/conic_detector/edges": 0}),
            services=LOOKUP_READY)
    assert watch.publishers("/recognizer", "/conics") == 1 and not watch.links_matched()
    _report(node, "/recognizer", publishers=RECOGNIZER_READS, services={"/model_base/lookup": 0})
    assert not watch.links_matched()  # its lookup client does not see the model base yet
    _report(node, "/recognizer", publishers=RECOGNIZER_READS, services=LOOKUP_READY)
    assert watch.service_ready("/recognizer", "/model_base/lookup") and watch.links_matched()
    assert {name for name, _ in PIPELINE_READS} == {"/invariant_descriptor", "/recognizer"}


def test_inputs_read_needs_the_detector_and_the_recognizer_on_camera_info() -> None:
    node = _FakeNode()
    watch = PipelineWatch(node)
    _report(node, "/conic_detector", publishers={"/cam/image": 1, "/cam/info": 1})
    assert inputs_read(watch, "/cam/image", "/cam/info", one_process=True)
    assert not inputs_read(watch, "/cam/image", "/cam/info")
    _report(node, "/recognizer", publishers={"/cam/info": 1})
    assert inputs_read(watch, "/cam/image", "/cam/info")


def test_the_fastdds_profile_gives_a_4_mib_shared_memory_segment() -> None:
    import xml.etree.ElementTree as ET

    from invariant_recognition.launcher import FASTDDS_PROFILE

    root = ET.parse(FASTDDS_PROFILE).getroot()
    ns = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    (shm,) = [t for t in root.iterfind(".//p:transport_descriptor", ns) if t.findtext("p:type", namespaces=ns) == "SHM"]
    assert int(shm.findtext("p:segment_size", namespaces=ns)) == 4 * 2**20
    participant = root.find("p:participant", ns)
    assert participant.get("is_default_profile") == "true"
    used = [t.text for t in participant.iterfind(".//p:userTransports/p:transport_id", ns)]
    assert used == [shm.findtext("p:transport_id", namespaces=ns), "udpv4"]  # UDP still there for other hosts


def test_dds_environment_sets_the_profile_unless_one_is_set_or_another_rmw_runs() -> None:
    from invariant_recognition.launcher import FASTDDS_PROFILE, dds_environment

    assert dds_environment({"A": "1"}) == {"A": "1", "FASTRTPS_DEFAULT_PROFILES_FILE": str(FASTDDS_PROFILE)}
    mine = {"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/my_dds.xml"}
    assert dds_environment(mine) == mine
    cyclone = {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert dds_environment(cyclone) == cyclone
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" in dds_environment({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"})


def test_node_processes_run_with_the_profile(tmp_path) -> None:
    from invariant_recognition.launcher import FASTDDS_PROFILE

    probe = [sys.executable, "-c", "import os; print(os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE'))"]
    with NodeProcesses({"probe": probe}, env={"PATH": os.environ.get("PATH", "")}) as procs:
        deadline = time.monotonic() + 20
        while procs.exited() != ["probe"] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert procs.log("probe").strip() == str(FASTDDS_PROFILE)
