"""The recognizer's model-base client (nodes._model_client): lookups sent again when an answer is lost."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.task import Future

from invariant_recognition.errors import ModelBaseError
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
