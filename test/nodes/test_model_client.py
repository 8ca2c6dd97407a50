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
