"""The recognizer's model-base client (nodes._model_client): lookups sent again when an answer is lost."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.task import Future

from invariant_recognition.errors import ModelBaseError
from invariant_recognition.modelbase.index import Hit
from invariant_recognition.nodes import _model_client
from invariant_recognition.nodes._model_client import ServiceModelSource
from msg_adapters import model_service as proto

QUERIES = np.array([[2.5, 3.0], [4.0, 1.5]])


class _Client:
    """A stand-in for an rclpy client whose first ``lost`` requests are never answered (a lost response)."""

    srv_name = "/model_base/lookup"

    def __init__(self, lost: int, answer_after_s: float = 0.0) -> None:
        self.lost = lost
        self.answer_after_s = answer_after_s
        self.sent: list[Future] = []
        self.removed: list[Future] = []

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, request: AddDiagnostics.Request) -> Future:
        assert proto.parse_lookup_request(request.load_namespace).queries.shape == (2, 2)
        future = Future()
        self.sent.append(future)
        if len(self.sent) > self.lost:
            response = proto.service_response(AddDiagnostics.Response(), True, proto.lookup_answer([[], []], {}))
            threading.Timer(self.answer_after_s, future.set_result, (response,)).start()
        return future

    def remove_pending_request(self, future: Future) -> None:
        self.removed.append(future)


def test_a_lookup_whose_answer_is_lost_is_sent_again(monkeypatch) -> None:
    monkeypatch.setattr(_model_client, "RESEND_S", 0.05)
    client = _Client(lost=2)
    source = ServiceModelSource(client, timeout_s=5.0)
    start = time.monotonic()
    assert source.lookup(QUERIES) == [[], []]
    assert time.monotonic() - start < 1.0  # two resends of 0.05 s, not the 5 s timeout
    assert len(client.sent) == 3 and source.resent == 2
    assert client.removed == client.sent[:2]  # the unanswered requests are no longer pending


def test_an_answered_lookup_is_sent_once(monkeypatch) -> None:
    monkeypatch.setattr(_model_client, "RESEND_S", 0.2)
    client = _Client(lost=0, answer_after_s=0.02)
    source = ServiceModelSource(client, timeout_s=5.0)
    assert source.lookup(QUERIES) == [[], []]
    assert len(client.sent) == 1 and source.resent == 0 and client.removed == []


def test_a_lookup_never_answered_fails_at_its_timeout(monkeypatch) -> None:
    monkeypatch.setattr(_model_client, "RESEND_S", 0.05)
    client = _Client(lost=1000)
    source = ServiceModelSource(client, timeout_s=0.3)
    start = time.monotonic()
    with pytest.raises(ModelBaseError, match="did not answer within 0.3 s"):
        source.lookup(QUERIES)
    assert 0.3 <= time.monotonic() - start < 1.0
    assert 5 <= len(client.sent) <= 8 and client.removed == client.sent


WEDGE = {"version": 1, "kind": "object", "label": "wedge", "units": "mm", "faces": [
    {"name": "a", "label": "left", "position": [35.0, 0.0, 0.0], "rotation": {"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}},
    {"name": "b", "label": "right", "position": [-17.5, 0.0, 30.31088913245535],
     "rotation": {"matrix": [[0.5, 0.0, 0.8660254037844386], [0.0, 1.0, 0.0], [-0.8660254037844386, 0.0, 0.5]]}}]}


class _Base:
    """A stand-in ``~/lookup`` server holding ``objects`` (id -> spec), answering as the model-base node does."""

    srv_name = "/model_base/lookup"

    def __init__(self) -> None:
        self.objects: dict = {}
        self.asked: list = []

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, request: AddDiagnostics.Request) -> Future:
        asked = proto.parse_lookup_request(request.load_namespace)
        self.asked.append(asked)
        catalogue = proto.object_catalogue(list(self.objects.items()))
        if isinstance(asked, proto.ObjectsRequest):
            current = asked.known_revision == catalogue.revision
            text = proto.objects_answer(catalogue, None if current else list(self.objects.items()))
        else:
            text = proto.lookup_answer([[] for _ in asked.queries], {}, catalogue)
        future = Future()
        future.set_result(proto.service_response(AddDiagnostics.Response(), True, text))
        return future

    def remove_pending_request(self, future: Future) -> None:
        pass


def test_object_models_come_with_the_lookups_and_are_fetched_once_per_revision() -> None:
    from invariant_recognition.objects.model_file import parse_object

    base, cache = _Base(), _model_client.ObjectCache()
    frame = ServiceModelSource(base, objects=cache)
    frame.lookup(QUERIES)
    assert not frame.has_objects() and len(base.asked) == 1  # told by the lookup answer: no request of its own
    base.objects = {7: parse_object(WEDGE)}
    frame = ServiceModelSource(base, objects=cache)
    frame.lookup(QUERIES)
    assert frame.has_objects() and [s.label for s in frame.objects_with_faces(["right"])] == ["wedge"]
    assert frame.objects_with_faces(["elsewhere"]) == [] and frame.circle_objects([[45.0, 0.3]]) == [[]]
    assert [type(a).__name__ for a in base.asked[1:]] == ["LookupRequest", "ObjectsRequest"]
    assert base.asked[-1].known_revision is None and cache.fetches == 1
    frame = ServiceModelSource(base, objects=cache)
    frame.lookup(QUERIES)
    assert [s.label for s in frame.objects_with_faces(["left"])] == ["wedge"] and len(base.asked) == 4
    # A frame that made no lookup asks once whether its copy is current (the objects are not sent again).
    frame = ServiceModelSource(base, objects=cache)
    assert frame.has_objects() and [s.label for s in frame.objects_with_faces(["left"])] == ["wedge"]
    assert base.asked[-1] == proto.ObjectsRequest(cache.revision) and len(base.asked) == 5 and cache.fetches == 1
    base.objects = {}
    frame = ServiceModelSource(base, objects=cache)
    frame.lookup(QUERIES)
    assert not frame.has_objects() and len(base.asked) == 6


@pytest.mark.parametrize("answer, reason", [
    ('{"version": 1, "object_catalogue": {"count": -1, "revision": "x"}}', "integer count >= 0 and a string revision"),
    ('{"version": 1, "object_catalogue": {"count": 1}}', "integer count >= 0 and a string revision"),
    ('{"version": 1, "object_models": {}}', "has no 'object_catalogue'"),
    ('{"version": 1, "object_catalogue": {"count": 1, "revision": "x"}, "object_models": {}}',
     "carries 0 object models, but its catalogue counts 1"),
], ids=["negative_count", "no_revision", "no_catalogue", "count_mismatch"])
def test_malformed_objects_answers_are_refused(answer: str, reason: str) -> None:
    from invariant_recognition.errors import MessageFormatError

    with pytest.raises(MessageFormatError, match=reason.replace("(", r"\(").replace(")", r"\)")):
        proto.parse_objects_answer(answer)


def test_an_objects_answer_without_models_for_a_revision_not_held_is_refused() -> None:
    cache = _model_client.ObjectCache()
    with pytest.raises(ModelBaseError, match="sent no object models for revision abc"):
        cache.load(proto.ObjectsAnswer(proto.ObjectCatalogue(1, "abc"), None))


def _model(label: str, dx: float, model_id: int):
    import dataclasses

    from invariant_recognition.model_file import parse_model
    from invariant_recognition.modelbase import model_from_spec

    return dataclasses.replace(model_from_spec(parse_model({"label": label, "units": "mm", "conics": [
        {"ellipse": {"cx": 0.0, "cy": 0.0, "a": 40.0, "b": 25.0, "theta_deg": 10.0}},
        {"ellipse": {"cx": dx, "cy": 5.0, "a": 18.0, "b": 12.0, "theta_deg": -30.0}}]})), model_id=model_id)


class _Models:
    """A stand-in ``~/lookup`` server of conic models (id -> entry) in one opening, answering as the model-base
    node does: every query row hits ``hit_ids``, and entries the request names as held in this opening are
    left out."""

    srv_name = "/model_base/lookup"

    def __init__(self, models: dict, hit_ids: list[int], opening: str = "first") -> None:
        self.models, self.hit_ids, self.opening = models, hit_ids, opening
        self.asked: list = []
        self.sent: list[list[int]] = []

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, request: AddDiagnostics.Request) -> Future:
        asked = proto.parse_lookup_request(request.load_namespace)
        self.asked.append(asked)
        known = asked.known_models
        held = known.ids if known is not None and known.base == self.opening else frozenset()
        hits = [[Hit(i, self.models[i].label, (0, 1), False, 0.1) for i in self.hit_ids] for _ in asked.queries]
        sent = {i: self.models[i] for i in sorted(set(self.hit_ids) - held)}
        self.sent.append(sorted(sent))
        future = Future()
        future.set_result(proto.service_response(AddDiagnostics.Response(), True,
                                                 proto.lookup_answer(hits, sent, None, self.opening)))
        return future

    def remove_pending_request(self, future: Future) -> None:
        pass


def test_model_entries_are_sent_once_per_opening_and_kept_across_frames() -> None:
    models = {3: _model("tape", 70.0, 3), 8: _model("disk", 60.0, 8)}
    server, cache = _Models(models, [3, 8]), _model_client.ModelCache()
    frame = ServiceModelSource(server, models=cache)
    frame.lookup(QUERIES)
    assert server.asked[0].known_models is None and server.sent == [[3, 8]]
    frame = ServiceModelSource(server, models=cache)
    frame.lookup(QUERIES)
    assert server.asked[1].known_models == proto.KnownModels("first", frozenset({3, 8})) and server.sent[1] == []
    # The entries a frame gets are those the first answer carried, whole.
    assert frame.get(3).label == "tape" and frame.get("disk").label == "disk"
    np.testing.assert_array_equal(frame.get(3).conics[1], models[3].conics[1])
    # Another opening (the model base reopened): the ids may stand for other entries, so all are sent again.
    server.opening, server.models = "second", {3: _model("ring", 55.0, 3), 8: models[8]}
    frame = ServiceModelSource(server, models=cache)
    frame.lookup(QUERIES)
    assert server.sent[2] == [3, 8] and frame.get(3).label == "ring"
    np.testing.assert_array_equal(frame.get(3).conics[1], server.models[3].conics[1])
    frame = ServiceModelSource(server, models=cache)
    frame.lookup(QUERIES)
    assert server.asked[3].known_models == proto.KnownModels("second", frozenset({3, 8})) and server.sent[3] == []


def test_the_model_cache_keeps_the_most_recently_hit_entries() -> None:
    models = {i: _model(f"m{i}", 60.0 + i, i) for i in (1, 2, 3)}
    server, cache = _Models(models, [1]), _model_client.ModelCache(capacity=2)
    for hit in ([1], [2], [1], [3]):  # 2 is the least recently hit when 3 comes
        server.hit_ids = hit
        ServiceModelSource(server, models=cache).lookup(QUERIES)
    assert cache.known() == proto.KnownModels("first", frozenset({1, 3}))
    assert server.sent == [[1], [2], [], [3]]


def test_an_answer_lacking_the_entry_of_a_model_it_hits_is_refused() -> None:
    cache = _model_client.ModelCache()
    answer = proto.LookupAnswer([[Hit(4, "tape", (0, 1), False, 0.1)]], {}, None, "first")
    with pytest.raises(ModelBaseError, match=r"hits model\(s\) \[4\] but carries no entry for them"):
        cache.take(answer)


@pytest.mark.parametrize("capacity", [0, proto.MAX_KNOWN_MODELS + 1])
def test_a_model_cache_capacity_out_of_range_is_refused(capacity: int) -> None:
    from invariant_recognition.errors import InputError

    with pytest.raises(InputError, match=r"model cache capacity must be in \[1, 1024\]"):
        _model_client.ModelCache(capacity=capacity)
