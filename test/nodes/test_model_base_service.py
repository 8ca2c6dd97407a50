"""The model_base node's services, called from a client node over DDS.

Lookup, add, remove and list round trips; lifecycle transitions driven
through the node's lifecycle services; a write refused while
``allow_writes`` is false; lookups that stay consistent while another client
writes; and one test per rejection path of bad requests (malformed,
oversized, wrong version, bad fields) on every service, after which the node
still answers.  Ground truth: the pair invariants of a model's conics seen
through a homography, computed here from the model file's ellipses.
"""

from __future__ import annotations

import json
import math
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.srv import AddDiagnostics
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from invariant_recognition.conic import transform_conic
from invariant_recognition.errors import InputError, ModelBaseError
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.model_file import MAX_CONICS, parse_model
from invariant_recognition.modelbase import ModelBase
from invariant_recognition.nodes._node_base import BackgroundSpin, make_executor
from invariant_recognition.launcher import node_command
from invariant_recognition.nodes.model_base import ModelBaseNode
from invariant_recognition.objects.model_file import parse_object
from msg_adapters import model_service as proto

from _node_rig import stop_cleanly

TAPE = {"label": "tape", "units": "mm", "conics": [
    {"ellipse": {"cx": 0.0, "cy": 0.0, "a": 40.0, "b": 25.0, "theta_deg": 10.0}},
    {"ellipse": {"cx": 70.0, "cy": 5.0, "a": 18.0, "b": 12.0, "theta_deg": -30.0}},
]}
DISK = {"label": "disk", "units": "mm", "conics": [
    {"ellipse": {"cx": 0.0, "cy": 0.0, "a": 30.0, "b": 30.0, "theta_deg": 0.0}},
    {"ellipse": {"cx": 0.0, "cy": 0.0, "a": 12.0, "b": 6.0, "theta_deg": 45.0}},
]}
#: A plane-to-image homography with real perspective (model mm -> px).
H = np.array([[4.0, 0.6, 320.0], [-0.3, 3.5, 240.0], [0.002, 0.001, 1.0]])
TIMEOUT_S = 10.0


def _image_invariants(mapping: dict) -> tuple[float, float]:
    """(I1, I2) of the model's first two conics as seen through ``H``."""
    spec = parse_model(mapping)
    c0, c1 = (transform_conic(c, H) for c in spec.conics[:2])
    return conic_pair_invariants(c0, c1)


class _Rig:
    """A model_base node and a client node spinning on a background executor."""

    def __init__(self, database: Path, allow_writes: bool, autostart: bool = True) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.server = ModelBaseNode(context=self.context, parameter_overrides=[
            Parameter("database", value=str(database)), Parameter("allow_writes", value=allow_writes),
            Parameter("autostart", value=autostart)])
        self.client_node = Node("model_base_client", context=self.context)
        self.clients = {name: self.client_node.create_client(AddDiagnostics, f"/model_base/{name}")
                        for name in ("lookup", "add_model", "remove_model", "list_models")}
        # The executor the model_base executable spins (one thread; writes run on threads of their own).
        self.executor = make_executor(context=self.context)
        self.executor.add_node(self.server)
        self.executor.add_node(self.client_node)
        self.spin = BackgroundSpin(self.executor)
        for client in self.clients.values():
            assert client.wait_for_service(timeout_sec=TIMEOUT_S)

    def raw(self, service: str, text: str) -> AddDiagnostics.Response:
        response = self.clients[service].call(proto.service_request(text), timeout_sec=TIMEOUT_S)
        assert response is not None, f"no answer from ~/{service}"
        return response

    def call(self, service: str, text: str) -> str:
        return proto.answer_of(self.raw(service, text))

    def close(self) -> None:
        self.spin.close()
        self.server.destroy_node()
        self.client_node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def database(tmp_path: Path) -> Path:
    """A model base holding TAPE."""
    path = tmp_path / "models.sqlite"
    with ModelBase.open(path, writable=True) as base:
        base.add(parse_model(TAPE, "tape.yaml"))
    return path


@pytest.fixture
def writable(ros_env, database: Path) -> Iterator[_Rig]:
    rig = _Rig(database, allow_writes=True)
    yield rig
    rig.close()


@pytest.fixture
def read_only(ros_env, database: Path) -> Iterator[_Rig]:
    rig = _Rig(database, allow_writes=False)
    yield rig
    rig.close()


def test_list_models_gives_the_stored_summary(read_only: _Rig) -> None:
    rows = proto.parse_list_answer(read_only.call("list_models", proto.list_request()))
    assert [(r["label"], r["units"], r["conics"], r["pairs"]) for r in rows] == [("tape", "mm", 2, 1)]


def test_list_models_with_conics_returns_the_model_file_conics(read_only: _Rig) -> None:
    rows = proto.parse_list_answer(read_only.call("list_models", proto.list_request(with_conics=True)))
    model = proto.model_from_json(rows[0])
    for stored, given in zip(model.conics, parse_model(TAPE).conics):
        # Both unit Frobenius norm, negative inside: equal to rounding.
        np.testing.assert_allclose(stored, given, atol=1e-12)


def test_lookup_finds_the_model_pair_of_a_projected_view(read_only: _Rig) -> None:
    i1, i2 = _image_invariants(TAPE)
    answer = proto.parse_lookup_answer(read_only.call("lookup", proto.lookup_request([[i1, i2], [i2, i1], [50.0, 0.5]])))
    assert len(answer.hits) == 3
    (hit,), (swapped,), missed = answer.hits
    assert (hit.label, hit.pair, hit.swapped) == ("tape", (0, 1), False)
    assert (swapped.label, swapped.pair, swapped.swapped) == ("tape", (0, 1), True)
    # Invariants are exact under projection: the distance is rounding only.
    assert hit.distance < 1e-6 and swapped.distance < 1e-6
    assert missed == []
    assert set(answer.models) == {hit.model_id}
    assert answer.models[hit.model_id].label == "tape"


def test_lookup_by_symmetric_invariants_is_order_free(read_only: _Rig) -> None:
    i1, i2 = _image_invariants(TAPE)
    answer = proto.parse_lookup_answer(read_only.call("lookup", proto.lookup_request([[i1 + i2, i1 * i2]], kind="S")))
    (hit,), = answer.hits
    assert (hit.label, hit.swapped) == ("tape", None)


def test_add_then_lookup_then_remove(writable: _Rig) -> None:
    (new_id,) = proto.parse_add_answer(writable.call("add_model", proto.add_request([DISK])))
    labels = [r["label"] for r in proto.parse_list_answer(writable.call("list_models", proto.list_request()))]
    assert sorted(labels) == ["disk", "tape"]
    query = proto.lookup_request([_image_invariants(DISK)])
    (hit,), = proto.parse_lookup_answer(writable.call("lookup", query)).hits
    assert (hit.model_id, hit.label) == (new_id, "disk")
    assert proto.parse_remove_answer(writable.call("remove_model", proto.remove_request("disk"))) == new_id
    assert proto.parse_lookup_answer(writable.call("lookup", query)).hits == [[]]
    labels = [r["label"] for r in proto.parse_list_answer(writable.call("list_models", proto.list_request()))]
    assert labels == ["tape"]


def test_add_of_an_existing_label_is_refused_unless_replace(writable: _Rig) -> None:
    response = writable.raw("add_model", proto.add_request([TAPE]))
    assert not response.success and "tape" in json.loads(response.message)["error"]
    (new_id,) = proto.parse_add_answer(writable.call("add_model", proto.add_request([TAPE], replace=True)))
    rows = proto.parse_list_answer(writable.call("list_models", proto.list_request()))
    assert [(r["label"], r["model_id"]) for r in rows] == [("tape", new_id)]


def test_remove_of_an_unknown_model_is_refused(writable: _Rig) -> None:
    response = writable.raw("remove_model", proto.remove_request("no_such_model"))
    assert not response.success and "no_such_model" in json.loads(response.message)["error"]


@pytest.mark.parametrize("service, text", [
    ("add_model", proto.add_request([DISK])),
    ("remove_model", proto.remove_request("tape")),
])
def test_writes_are_refused_while_allow_writes_is_false(read_only: _Rig, service: str, text: str) -> None:
    response = read_only.raw(service, text)
    assert not response.success
    assert "allow_writes" in json.loads(response.message)["error"]
    with pytest.raises(ModelBaseError, match="read-only"):
        proto.answer_of(response)
    labels = [r["label"] for r in proto.parse_list_answer(read_only.call("list_models", proto.list_request()))]
    assert labels == ["tape"]


def test_lookups_stay_consistent_while_another_client_writes(writable: _Rig) -> None:
    """Every answer during add/remove cycles holds TAPE's hit and is self-consistent."""
    tape_query, disk_query = _image_invariants(TAPE), _image_invariants(DISK)
    request = proto.lookup_request([tape_query, disk_query])
    stop = threading.Event()
    answers: list[proto.LookupAnswer] = []
    failures: list[BaseException] = []

    def keep_looking() -> None:
        try:
            while not stop.is_set():
                answers.append(proto.parse_lookup_answer(writable.call("lookup", request)))
        except BaseException as exc:  # noqa: BLE001 - reported below
            failures.append(exc)

    lookers = [threading.Thread(target=keep_looking) for _ in range(2)]
    for t in lookers:
        t.start()
    try:
        for _ in range(6):
            writable.call("add_model", proto.add_request([DISK]))
            writable.call("remove_model", proto.remove_request("disk"))
    finally:
        stop.set()
        for t in lookers:
            t.join(timeout=TIMEOUT_S)
    assert not failures, failures
    assert len(answers) >= 2
    for answer in answers:
        tape_hits, disk_hits = answer.hits
        assert [h.label for h in tape_hits] == ["tape"]
        assert [h.label for h in disk_hits] in ([], ["disk"])
        # The models sent are exactly those hit, so the answer is one state of the library.
        assert set(answer.models) == {h.model_id for row in answer.hits for h in row}


# --- bad requests: refused with a reason, the node keeps answering ---------------------------

ALL_SERVICES = ("lookup", "add_model", "remove_model", "list_models")


def _refused(rig: _Rig, service: str, text: str, reason: str) -> None:
    response = rig.raw(service, text)
    assert response.success is False
    error = json.loads(response.message)["error"]
    assert reason in error, error
    # Still alive and correct afterwards.
    (hit,), = proto.parse_lookup_answer(rig.call("lookup", proto.lookup_request([_image_invariants(TAPE)]))).hits
    assert hit.label == "tape"


@pytest.mark.parametrize("service", ALL_SERVICES)
def test_malformed_json_is_refused_by_every_service(writable: _Rig, service: str) -> None:
    _refused(writable, service, '{"version": 1, "queries": [[1, 2]', "not valid JSON")


@pytest.mark.parametrize("service", ALL_SERVICES)
def test_oversized_json_is_refused_by_every_service(writable: _Rig, service: str) -> None:
    text = json.dumps({"version": 1, "padding": "x" * proto.MAX_REQUEST_BYTES})
    _refused(writable, service, text, f"more than the limit of {proto.MAX_REQUEST_BYTES}")


@pytest.mark.parametrize("service", ALL_SERVICES)
def test_wrong_protocol_version_is_refused_by_every_service(writable: _Rig, service: str) -> None:
    _refused(writable, service, '{"version": 2}', "version must be 1, got 2")


@pytest.mark.parametrize("service", ALL_SERVICES)
def test_unknown_fields_are_refused_by_every_service(writable: _Rig, service: str) -> None:
    _refused(writable, service, '{"version": 1, "bogus": true}', "unknown field(s) bogus")


@pytest.mark.parametrize("service", ALL_SERVICES)
def test_a_json_array_is_refused_by_every_service(writable: _Rig, service: str) -> None:
    _refused(writable, service, "[1, 2, 3]", "must be a JSON object, got list")


@pytest.mark.parametrize("text, reason", [
    ('{"version": 1, "kind": "J", "queries": []}', "kind must be one of"),
    ('{"version": 1, "max_distance": -1, "queries": []}', "max_distance must be positive"),
    ('{"version": 1, "max_distance": 99.0, "queries": []}', "exceeds the index reach"),
    ('{"version": 1, "max_hits": 0, "queries": []}', "max_hits must be an integer"),
    ('{"version": 1, "include_models": 1, "queries": []}', "include_models must be true or false"),
    ('{"version": 1, "queries": {"a": 1}}', "queries must be a list"),
    ('{"version": 1, "queries": [[1.0, 2.0, 3.0]]}', "queries[0] must be a list of two numbers"),
    ('{"version": 1, "queries": [[1.0, NaN]]}', "not valid JSON"),
    ('{"version": 1, "queries": [[1.0, "2"]]}', "queries[0] must be a finite number"),
    ('{"version": 1, "queries": [[1e400, 2.0]]}', "queries[0] must be a finite number"),
    ('{"version": 1, "queries": [[1.0, 2.0], [1' + "0" * 400 + ', 2.0]]}', "queries[1] must be a finite number"),
    ('{"version": 1, "queries": [[1.0, 2.0], [true, 2.0]]}', "queries[1] must be a finite number"),
], ids=["kind", "negative_distance", "beyond_reach", "max_hits", "include_models", "queries_type",
        "row_length", "nan", "string", "infinite", "integer_beyond_float", "boolean"])
def test_bad_lookup_fields_are_refused(writable: _Rig, text: str, reason: str) -> None:
    _refused(writable, "lookup", text, reason)


def test_too_many_lookup_queries_are_refused(writable: _Rig) -> None:
    text = json.dumps({"version": 1, "queries": [[1.0, 2.0]] * (proto.MAX_QUERIES + 1)})
    _refused(writable, "lookup", text, f"more than the limit of {proto.MAX_QUERIES}")


def _with_a(a: float) -> dict:
    """DISK with the semi-major axis of its first conic set to ``a``."""
    conics = [dict(c) for c in DISK["conics"]]
    conics[0] = {"ellipse": dict(conics[0]["ellipse"], a=a)}
    return dict(DISK, label="hostile", conics=conics)


@pytest.mark.parametrize("text, reason", [
    ('{"version": 1, "models": []}', "models must be a non-empty list"),
    ('{"version": 1, "models": [{"label": "x", "units": "mm"}]}', "conics"),
    ('{"version": 1, "models": [{"label": "x", "units": "furlong", "conics": []}]}', "furlong"),
    ('{"version": 1, "models": [' + json.dumps(DISK) + ', ' + json.dumps(DISK) + ']}', "appears twice"),
    ('{"version": 1, "models": [' + json.dumps(DISK) + '], "replace": "yes"}', "replace must be true or false"),
    ('{"version": 1, "models": [' + json.dumps(DISK) + '], "tolerance": 0}', "tolerance must be a positive"),
    ('{"version": 1, "models": [' + json.dumps(_with_a(1e308)) + ']}', "beyond the largest length"),
    ('{"version": 1, "models": [' + json.dumps(_with_a(5e-324)) + ']}', "semi-axis must be at least"),
    ('{"version": 1, "models": [' + json.dumps(_with_a(10 ** 400)) + ']}', "must be finite, got an integer of"),
], ids=["empty", "no_conics", "bad_units", "duplicate", "replace_type", "tolerance", "semi_axis_1e308",
        "semi_axis_5e-324", "semi_axis_400_digits"])
def test_bad_add_requests_are_refused(writable: _Rig, text: str, reason: str) -> None:
    _refused(writable, "add_model", text, reason)


def test_too_many_models_in_one_add_are_refused(writable: _Rig) -> None:
    models = [dict(DISK, label=f"disk{i}") for i in range(proto.MAX_MODELS_PER_ADD + 1)]
    _refused(writable, "add_model", proto.add_request(models), f"more than the limit of {proto.MAX_MODELS_PER_ADD}")


@pytest.mark.parametrize("key", [None, True, "", 1.5], ids=["missing", "bool", "empty", "float"])
def test_bad_remove_keys_are_refused(writable: _Rig, key: object) -> None:
    text = json.dumps({"version": 1} if key is None else {"version": 1, "model": key})
    _refused(writable, "remove_model", text, "model must be a model id")


@pytest.mark.parametrize("key", [2**63, 0, -1], ids=["beyond_int64", "zero", "negative"])
def test_remove_of_an_id_out_of_range_is_refused(writable: _Rig, key: int) -> None:
    _refused(writable, "remove_model", json.dumps({"version": 1, "model": key}), "a model id is an integer from 1")


def test_an_internal_error_is_answered_and_the_service_goes_on(writable: _Rig, monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise OverflowError("a bug")

    monkeypatch.setattr(ModelBase, "summaries", broken)
    response = writable.raw("list_models", "")
    assert response.success is False
    assert json.loads(response.message)["error"] == "internal error: OverflowError: a bug"
    monkeypatch.undo()
    assert [m["label"] for m in proto.parse_list_answer(writable.call("list_models", ""))] == ["tape"]


def test_bad_list_option_is_refused(writable: _Rig) -> None:
    _refused(writable, "list_models", '{"version": 1, "with_conics": "all"}', "with_conics must be true or false")


def test_a_refused_answer_raises_model_base_error_with_the_reason() -> None:
    response = AddDiagnostics.Response(success=False, message=proto.error_answer("nope: because"))
    with pytest.raises(ModelBaseError, match="nope: because"):
        proto.answer_of(response)


def test_a_missing_read_only_database_fails_at_start_up(ros_context, tmp_path: Path) -> None:
    with pytest.raises(ModelBaseError, match="missing.sqlite"):
        ModelBaseNode(context=ros_context, parameter_overrides=[
            Parameter("database", value=str(tmp_path / "missing.sqlite"))])


def test_an_empty_database_parameter_fails_at_start_up(ros_context) -> None:
    with pytest.raises(InputError, match="database must not be empty"):
        ModelBaseNode(context=ros_context, parameter_overrides=[Parameter("database", value="  ")])


def test_answers_with_nan_cannot_be_built() -> None:
    with pytest.raises(ValueError, match="Out of range float values"):
        proto.lookup_request([[math.nan, 1.0]])


# --- lifecycle: a robot brings the model base up in order ------------------------------------

def _change_state(rig: _Rig, transition: int) -> bool:
    client = rig.client_node.create_client(ChangeState, "/model_base/change_state")
    assert client.wait_for_service(timeout_sec=TIMEOUT_S)
    response = client.call(ChangeState.Request(transition=Transition(id=transition)), timeout_sec=TIMEOUT_S)
    return bool(response.success)


def _state(rig: _Rig) -> str:
    client = rig.client_node.create_client(GetState, "/model_base/get_state")
    assert client.wait_for_service(timeout_sec=TIMEOUT_S)
    return client.call(GetState.Request(), timeout_sec=TIMEOUT_S).current_state.label


@pytest.fixture
def managed(ros_env, database: Path) -> Iterator[_Rig]:
    rig = _Rig(database, allow_writes=False, autostart=False)
    yield rig
    rig.close()


def test_without_autostart_the_node_waits_unconfigured_and_refuses_requests(managed: _Rig) -> None:
    assert _state(managed) == "unconfigured"
    response = managed.raw("list_models", proto.list_request())
    assert not response.success and "inactive" in json.loads(response.message)["error"]


def test_configure_then_activate_starts_answering_and_deactivate_stops(managed: _Rig) -> None:
    assert _change_state(managed, Transition.TRANSITION_CONFIGURE)
    assert _state(managed) == "inactive"
    assert not managed.raw("list_models", proto.list_request()).success
    assert _change_state(managed, Transition.TRANSITION_ACTIVATE)
    rows = proto.parse_list_answer(managed.call("list_models", proto.list_request()))
    assert [r["label"] for r in rows] == ["tape"]
    assert _change_state(managed, Transition.TRANSITION_DEACTIVATE)
    response = managed.raw("lookup", proto.lookup_request([_image_invariants(TAPE)]))
    assert not response.success and "inactive" in json.loads(response.message)["error"]
    assert _change_state(managed, Transition.TRANSITION_CLEANUP)
    assert _state(managed) == "unconfigured"


def test_configure_fails_on_a_missing_database_and_says_why(ros_env, tmp_path: Path) -> None:
    rig = _Rig(tmp_path / "missing.sqlite", allow_writes=False, autostart=False)
    try:
        assert not _change_state(rig, Transition.TRANSITION_CONFIGURE)
        assert _state(rig) == "unconfigured"
    finally:
        rig.close()


def test_a_write_by_another_process_is_seen_by_the_next_lookup(read_only: _Rig, database: Path) -> None:
    query = proto.lookup_request([_image_invariants(DISK)])
    assert proto.parse_lookup_answer(read_only.call("lookup", query)).hits == [[]]
    with ModelBase.open(database, writable=True) as other:  # e.g. `invariant-recognition models add`
        other.add(parse_model(DISK, "disk.yaml"))
    (hit,), = proto.parse_lookup_answer(read_only.call("lookup", query)).hits
    assert hit.label == "disk"


def _many_conics(label: str, count: int) -> dict:
    return {"label": label, "units": "mm", "conics": [
        {"ellipse": {"cx": 10.0 * (k % 8), "cy": 10.0 * (k // 8), "a": 3.0 + 0.01 * k, "b": 2.0, "theta_deg": k % 180}}
        for k in range(count)]}


def test_a_model_over_the_conic_limit_is_refused(writable: _Rig) -> None:
    text = proto.add_request([_many_conics("big", MAX_CONICS + 1)])
    _refused(writable, "add_model", text, f"{MAX_CONICS + 1} conics, more than the limit of {MAX_CONICS}")


def test_a_request_over_the_total_conic_limit_is_refused(writable: _Rig) -> None:
    count = proto.MAX_CONICS_PER_ADD // MAX_CONICS + 1
    text = proto.add_request([_many_conics(f"big{k}", MAX_CONICS) for k in range(count)])
    _refused(writable, "add_model", text, f"{count * MAX_CONICS} conics in all, more than the limit of "
                                          f"{proto.MAX_CONICS_PER_ADD}")


@pytest.mark.slow
def test_the_executable_answers_lookups_while_a_write_is_being_checked(ros_env, database: Path) -> None:
    """The model_base executable (writes on threads of their own): lookups sent after a large add are answered
    before it."""
    proc = subprocess.Popen(node_command("model_base", ["-p", f"database:={database}", "-p", "allow_writes:=true"]),
                            env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("writer_and_reader", context=context)
    adder = node.create_client(AddDiagnostics, "/model_base/add_model")
    looker = node.create_client(AddDiagnostics, "/model_base/lookup")
    executor = MultiThreadedExecutor(num_threads=2, context=context)
    executor.add_node(node)
    spin = BackgroundSpin(executor)
    try:
        assert adder.wait_for_service(timeout_sec=30) and looker.wait_for_service(timeout_sec=30), proc.stderr
        lookup = proto.service_request(proto.lookup_request([_image_invariants(TAPE)]))
        assert looker.call(lookup, timeout_sec=10) is not None  # matched both ways before timing anything
        added_at: list[float] = []
        add = adder.call_async(proto.service_request(
            proto.add_request([_many_conics(f"big{k}", MAX_CONICS) for k in range(8)])))
        add.add_done_callback(lambda _: added_at.append(time.monotonic()))
        answered_at: list[float] = []
        time.sleep(0.05)
        for _ in range(5):
            response = looker.call(lookup, timeout_sec=30)
            assert response is not None and response.success
            answered_at.append(time.monotonic())
        deadline = time.monotonic() + 60
        while not added_at and time.monotonic() < deadline:
            time.sleep(0.01)
        assert added_at and add.result().success, add.result()
        assert answered_at[0] < added_at[0], "the first lookup waited for the write"
    finally:
        spin.close()
        node.destroy_node()
        rclpy.shutdown(context=context)
        stop_cleanly(proc)


# --- 3-D object models over the services --------------------------------------------------

ARM_MM, RADIUS_MM = 35.0, 20.0


def _hinge(fold_deg: float) -> tuple[list, list]:
    """Rotation and origin of the second face of a hinge on Y folded by ``fold_deg`` (the first is the identity,
    ``ARM_MM`` along +X)."""
    c, s = math.cos(math.radians(fold_deg)), math.sin(math.radians(fold_deg))
    rot = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    return rot, [-ARM_MM * c, 0.0, ARM_MM * s]


def _object(label: str, fold_deg: float, first: dict, second: dict) -> dict:
    rot, origin = _hinge(fold_deg)
    return {"version": 1, "kind": "object", "label": label, "units": "mm", "faces": [
        {"name": "a", **first, "position": [ARM_MM, 0.0, 0.0], "rotation": {"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}},
        {"name": "b", **second, "position": origin, "rotation": {"matrix": rot}}]}


WEDGE = _object("wedge", 60.0, {"label": "tape"}, {"label": "disk"})
DISCS = _object("discs", 45.0, {"circle": {"radius": RADIUS_MM}}, {"circle": {"radius": RADIUS_MM}})
#: DISCS's invariants, by hand: the angle is the fold; radius over d_c = 2 arm cos(fold / 2).
DISCS_ROW = [45.0, RADIUS_MM / (2 * ARM_MM * math.cos(math.radians(22.5)))]


def test_objects_are_added_found_listed_and_removed_over_the_services(writable: _Rig) -> None:
    ids = proto.parse_add_answer(writable.call("add_model", proto.add_request([WEDGE, DISCS])))
    rows = {r["label"]: r for r in proto.parse_list_answer(writable.call("list_models", proto.list_request()))}
    assert (rows["wedge"]["kind"], rows["wedge"]["faces"], rows["wedge"]["pairs"]) == ("object", 2, 1)
    assert rows["wedge"]["missing_labels"] == ["disk"] and rows["discs"]["missing_labels"] == []
    (wedge,) = proto.parse_faces_answer(writable.call("lookup", proto.faces_request(["tape"])))
    assert wedge.label == "wedge" and [f.label for f in wedge.faces] == ["tape", "disk"]
    assert wedge.pair_invariants()[(0, 1)].values["angle_deg"] == pytest.approx(60.0, abs=1e-9)
    found = proto.parse_circles_answer(writable.call("lookup", proto.circles_request([DISCS_ROW, [80.0, 0.3]])))
    assert [[s.label for s in row] for row in found] == [["discs"], []]
    assert proto.parse_remove_answer(writable.call("remove_model", proto.remove_request("discs"))) == ids[1]
    assert proto.parse_circles_answer(writable.call("lookup", proto.circles_request([DISCS_ROW]))) == [[]]


def test_the_client_finds_objects_through_the_lookup_service(writable: _Rig) -> None:
    from invariant_recognition.nodes._model_client import ServiceModelSource

    writable.call("add_model", proto.add_request([WEDGE, DISCS]))
    source = ServiceModelSource(writable.clients["lookup"], timeout_s=TIMEOUT_S)
    assert source.has_objects()
    assert [s.label for s in source.objects_with_faces(["disk", "nothing"])] == ["wedge"]
    (row,) = source.circle_objects(np.array([DISCS_ROW]))
    assert [s.label for s in row] == ["discs"] and row[0].circle_faces == (0, 1)
    assert source.calls == 1  # one ~/lookup objects request; the rest is answered from the copy
    with pytest.raises(InputError, match=r"angle_deg must be finite, from 0 to 90 degrees"):
        source.circle_objects([[95.0, 0.3]])


def test_every_lookup_answer_carries_the_object_catalogue_and_its_revision(writable: _Rig) -> None:
    def catalogue() -> proto.ObjectCatalogue:
        answer = proto.parse_lookup_answer(writable.call("lookup", proto.lookup_request([_image_invariants(TAPE)])))
        assert answer.catalogue is not None
        return answer.catalogue

    empty = catalogue()
    assert empty.count == 0
    writable.call("add_model", proto.add_request([WEDGE]))
    one = catalogue()
    assert one.count == 1 and one.revision != empty.revision
    assert catalogue() == one  # same objects, same revision
    faces = json.loads(writable.call("lookup", proto.faces_request(["tape"])))
    assert faces["object_catalogue"] == {"count": 1, "revision": one.revision}
    everything = proto.parse_objects_answer(writable.call("lookup", proto.objects_request()))
    assert everything.catalogue == one and everything.models is not None
    assert [spec.label for spec in everything.models.values()] == ["wedge"]
    current = proto.parse_objects_answer(writable.call("lookup", proto.objects_request(one.revision)))
    assert current == proto.ObjectsAnswer(one, None)  # the client's copy is current: no models sent
    writable.call("add_model", proto.add_request([DISCS]))
    two = catalogue()
    assert two.count == 2 and two.revision not in (empty.revision, one.revision)
    newer = proto.parse_objects_answer(writable.call("lookup", proto.objects_request(one.revision)))
    assert newer.models is not None and sorted(s.label for s in newer.models.values()) == ["discs", "wedge"]
    writable.call("remove_model", proto.remove_request("discs"))
    writable.call("remove_model", proto.remove_request("wedge"))
    assert catalogue() == empty


def test_the_catalogue_sees_objects_written_by_another_process(writable: _Rig, database: Path) -> None:
    before = proto.parse_objects_answer(writable.call("lookup", proto.objects_request())).catalogue
    with ModelBase.open(database, writable=True) as other:
        other.add_object(parse_object(DISCS))
    after = proto.parse_lookup_answer(writable.call("lookup", proto.lookup_request([[0.5, 0.5]]))).catalogue
    assert before.count == 0 and after is not None and after.count == 1 and after.revision != before.revision


@pytest.mark.parametrize("text, reason", [
    ('{"version": 1, "kind": "objects", "known_revision": 7}', "known_revision must be null or a string"),
    ('{"version": 1, "kind": "objects", "known_revision": "' + "f" * 129 + '"}',
     "known_revision must be null or a string of at most 128 characters"),
    ('{"version": 1, "kind": "objects", "labels": []}', "unknown field(s) labels"),
], ids=["revision_type", "revision_length", "foreign_field"])
def test_bad_objects_lookups_are_refused(writable: _Rig, text: str, reason: str) -> None:
    response = writable.raw("lookup", text)
    assert not response.success and reason in json.loads(response.message)["error"]
    assert proto.parse_objects_answer(writable.call("lookup", proto.objects_request())).catalogue.count == 0


def test_the_in_process_source_answers_as_the_service(writable: _Rig) -> None:
    from invariant_recognition.nodes._model_client import LocalModelSource

    assert not LocalModelSource(writable.server).has_objects()
    writable.call("add_model", proto.add_request([WEDGE, DISCS]))
    source = LocalModelSource(writable.server)
    assert source.has_objects()
    assert [s.label for s in source.objects_with_faces(["tape"])] == ["wedge"]
    assert [[s.label for s in row] for row in source.circle_objects([DISCS_ROW])] == [["discs"]]


@pytest.mark.parametrize("text, reason", [
    ('{"version": 1, "kind": "faces"}', "lookup faces: labels must be a list of plane labels, got None"),
    ('{"version": 1, "kind": "faces", "labels": "tape"}', "lookup faces: labels must be a list of plane labels"),
    ('{"version": 1, "kind": "faces", "labels": ["tape", 3]}', "lookup faces: labels[1] must be a non-empty string"),
    ('{"version": 1, "kind": "faces", "labels": [""]}', "lookup faces: labels[0] must be a non-empty string"),
    ('{"version": 1, "kind": "faces", "labels": ["tape"], "max_hits": 3}', "unknown field(s) max_hits"),
    ('{"version": 1, "kind": "circles"}', "lookup circles: queries must be a list of [angle_deg, radius_ratio] rows"),
    ('{"version": 1, "kind": "circles", "queries": [[45.0]]}', "queries[0] must be a list of two numbers"),
    ('{"version": 1, "kind": "circles", "queries": [[45.0, "x"]]}', "queries[0] must be a finite number"),
    ('{"version": 1, "kind": "circles", "queries": [[-0.5, 0.3]]}', "queries[0]: angle_deg must be from 0 to 90"),
    ('{"version": 1, "kind": "circles", "queries": [[45.0, 0.3], [45.0, 0.0]]}',
     "queries[1]: radius_ratio must be positive"),
    ('{"version": 1, "kind": "circles", "queries": [], "labels": []}', "unknown field(s) labels"),
    ('{"version": 1, "kind": ["faces"], "labels": []}', "kind must be one of"),
], ids=["faces_missing", "faces_string", "faces_not_string", "faces_empty_label", "faces_foreign_field",
        "circles_missing", "circles_row_length", "circles_string", "circles_angle", "circles_ratio",
        "circles_foreign_field", "kind_type"])
def test_bad_object_lookups_are_refused(writable: _Rig, text: str, reason: str) -> None:
    _refused(writable, "lookup", text, reason)


def test_too_many_labels_are_refused(writable: _Rig) -> None:
    text = json.dumps({"version": 1, "kind": "faces", "labels": ["tape"] * (proto.MAX_QUERIES + 1)})
    _refused(writable, "lookup", text, f"{proto.MAX_QUERIES + 1} labels, more than the limit of {proto.MAX_QUERIES}")


def test_too_many_circle_rows_are_refused(writable: _Rig) -> None:
    text = json.dumps({"version": 1, "kind": "circles", "queries": [DISCS_ROW] * (proto.MAX_QUERIES + 1)})
    _refused(writable, "lookup", text, f"{proto.MAX_QUERIES + 1} queries, more than the limit of {proto.MAX_QUERIES}")


@pytest.mark.parametrize("model, reason", [
    (dict(WEDGE, faces=WEDGE["faces"][:1]), "models[0]: faces: an object has 2 to 16 faces, got 1"),
    (dict(WEDGE, faces=[WEDGE["faces"][0], dict(WEDGE["faces"][1], rotation={"matrix": [[2, 0, 0], [0, 1, 0], [0, 0, 1]]})]),
     r"models[0]: faces[1].rotation.matrix: not orthonormal"),
    (dict(WEDGE, tolerances={"angle_deg": 90.0}), "models[0]: tolerances.angle_deg: must be above 0 and at most 45"),
], ids=["one_face", "not_a_rotation", "tolerance"])
def test_bad_object_models_are_refused(writable: _Rig, model: dict, reason: str) -> None:
    _refused(writable, "add_model", proto.add_request([model]), reason)


def test_lookup_answers_leave_out_the_entries_the_client_holds_from_this_opening(read_only: _Rig) -> None:
    i1, i2 = _image_invariants(TAPE)
    first = proto.parse_lookup_answer(read_only.call("lookup", proto.lookup_request([[i1, i2]])))
    (hit,), = first.hits
    assert first.base and set(first.models) == {hit.model_id}
    held = proto.KnownModels(first.base, frozenset({hit.model_id}))
    again = proto.parse_lookup_answer(read_only.call("lookup", proto.lookup_request([[i1, i2]], known_models=held)))
    assert again.base == first.base and again.hits == first.hits and again.models == {}
    # Held from another opening: the entry is sent.
    other = proto.KnownModels("another", frozenset({hit.model_id}))
    third = proto.parse_lookup_answer(read_only.call("lookup", proto.lookup_request([[i1, i2]], known_models=other)))
    assert set(third.models) == {hit.model_id}


def test_each_opening_of_the_model_base_has_a_name_of_its_own(managed: _Rig) -> None:
    i1, i2 = _image_invariants(TAPE)
    names = []
    for _ in range(2):
        managed.server.trigger_configure()
        managed.server.trigger_activate()
        names.append(proto.parse_lookup_answer(managed.call("lookup", proto.lookup_request([[i1, i2]]))).base)
        managed.server.trigger_deactivate()
        managed.server.trigger_cleanup()
    assert all(names) and names[0] != names[1]


def test_lookups_are_answered_while_a_write_is_under_way_on_one_spinning_thread(writable: _Rig, monkeypatch) -> None:
    """The write runs on a thread of its own: held there, it does not hold up the executor's lookups."""
    started, release = threading.Event(), threading.Event()
    parse = proto.parse_add_request

    def held_parse(text: str):
        started.set()
        assert release.wait(TIMEOUT_S)
        return parse(text)

    monkeypatch.setattr(proto, "parse_add_request", held_parse)
    pending = writable.clients["add_model"].call_async(proto.service_request(proto.add_request([DISK])))
    assert started.wait(TIMEOUT_S)
    i1, i2 = _image_invariants(TAPE)
    answer = proto.parse_lookup_answer(writable.call("lookup", proto.lookup_request([[i1, i2]])))
    assert [h.label for h in answer.hits[0]] == ["tape"] and not pending.done()
    release.set()
    deadline = time.monotonic() + TIMEOUT_S
    while not pending.done() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert pending.done() and pending.result().success
    assert len(proto.parse_add_answer(proto.answer_of(pending.result()))) == 1
