"""Model sources that answer the recognizer's lookups from the model_base node.

Both satisfy :class:`invariant_recognition.recognition.ModelSource`:
``lookup`` asks the model base once per frame (one batched request, the
answer carrying the entries of every model hit) and ``get`` returns those
entries.  Make one per frame, so the entries a frame is verified against
are those of the same answer its hits came from.  Over the service, the
entries already sent in earlier answers are kept (a :class:`ModelCache`
across frames; ids are never reused within one opening of the base), and
each request names them, so an answer carries only the entries new to the
client.

The 3-D object models (``has_objects``, ``objects_with_faces``,
``circle_objects``) are few and change rarely, so they cost no request of
their own per frame: every ``~/lookup`` answer carries the base's object
catalogue (a count and a revision), an :class:`ObjectCache` kept across
frames holds a copy of the objects of one revision, indexed as the model
base indexes them (:class:`~invariant_recognition.modelbase.objects.ObjectIndex`),
and is fetched again (``~/lookup`` ``objects``) only when an answer names
another revision.  With no objects in the base ``has_objects`` is false and
the object stage does nothing; an object added through ``~/add_model`` is
seen from the next frame's lookup on.  A frame that made no lookup asks
for the catalogue once (one small request, the objects only if changed).

- :class:`ServiceModelSource` calls the ``~/lookup`` service.  It must be
  called from a thread other than the one spinning the client's node (the
  recognizer calls it from its worker thread).  A request not answered
  within :data:`RESEND_S` is sent again, until the lookup's timeout: right
  after discovery Fast DDS can lose a response whose writer has not yet
  matched the client's reader (ros2/rmw_fastrtps#842), which cost the
  recognizer its first frame after start-up.  Lookups only read, so a
  repeated request is harmless; the first answer counts.
- :class:`LocalModelSource` calls :meth:`ModelBaseNode.lookup
  <invariant_recognition.nodes.model_base.ModelBaseNode.lookup>` of a node
  in the same process (the one-process ``pipeline``): the same answer
  without serialising it.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np
from diagnostic_msgs.srv import AddDiagnostics
from rclpy.client import Client

from msg_adapters import model_service as proto

from ..errors import InputError, ModelBaseError
from ..modelbase.index import Hit
from ..modelbase.model import Model
from ..modelbase.objects import ObjectIndex
from ..objects.model_file import ObjectSpec
from ..recognition import RecognitionParams

__all__ = ["LocalModelSource", "ModelCache", "ObjectCache", "RESEND_S", "ServiceModelSource"]

#: Seconds a lookup request waits for its answer before it is sent again (within the lookup's timeout).
RESEND_S = 0.1

#: Hits per query row when a lookup does not say: recognition's default.
_MAX_HITS = RecognitionParams().max_hits


class _AnswerSource:
    """The ``get`` of a source: the entries of the models its lookups answered.

    ``calls``: lookups made; ``lookup_ms``: wall time they took, milliseconds;
    ``resent``: requests sent again for want of an answer (see :data:`RESEND_S`).
    """

    def __init__(self) -> None:
        self._models: dict[int, Model] = {}
        self.calls = 0
        self.lookup_ms = 0.0
        self.resent = 0

    def get(self, key: int | str) -> Model:
        if isinstance(key, int) and key in self._models:
            return self._models[key]
        for model in self._models.values():
            if model.label == key:
                return model
        raise ModelBaseError(f"model {key!r} was not in the lookup answer")


class ObjectCache:
    """A client's copy of the model base's object models, kept across frames (see the module docstring).

    ``catalogue``: the newest catalogue any answer carried (None before
    the first); ``fetches``: how many times the objects were fetched.
    """

    def __init__(self) -> None:
        self.catalogue: proto.ObjectCatalogue | None = None
        self.fetches = 0
        self._revision: str | None = None  # the revision the index holds
        self._index = ObjectIndex()

    @property
    def revision(self) -> str | None:
        """The revision of the objects held (None: none fetched yet)."""
        return self._revision

    def observe(self, catalogue: proto.ObjectCatalogue | None) -> None:
        """Note the catalogue of an answer (None: the answer carried none)."""
        if catalogue is not None:
            self.catalogue = catalogue

    def current(self) -> bool:
        """True when the objects held are those of the newest catalogue."""
        return self.catalogue is not None and self._revision == self.catalogue.revision

    def load(self, answer: proto.ObjectsAnswer) -> None:
        """Take a ``~/lookup`` ``objects`` answer (its models, or none when the revision held is current)."""
        self.catalogue = answer.catalogue
        if answer.models is not None:
            index = ObjectIndex()
            for model_id, spec in sorted(answer.models.items()):
                index.insert(model_id, spec)
            self._index = index
            self.fetches += 1
        elif answer.catalogue.revision != self._revision:
            raise ModelBaseError(f"the model base sent no object models for revision {answer.catalogue.revision}, "
                                 "which this client does not hold")
        self._revision = answer.catalogue.revision

    @property
    def index(self) -> ObjectIndex:
        return self._index


class ModelCache:
    """Model entries a client was sent, kept across frames: those of one opening of the model base.

    Within one opening (an answer's ``base``) a model id always stands for
    the same entry, so a lookup names the entries held (``known_models``)
    and the answer carries only the others.  An answer from another opening
    (the model base restarted or reopened) empties the cache.  At most
    ``capacity`` entries are kept, the least recently hit dropped first.
    """

    def __init__(self, capacity: int = proto.MAX_KNOWN_MODELS) -> None:
        if not 1 <= capacity <= proto.MAX_KNOWN_MODELS:
            raise InputError(f"model cache capacity must be in [1, {proto.MAX_KNOWN_MODELS}], got {capacity}")
        self._capacity = capacity
        self._opening: str | None = None
        self._entries: OrderedDict[int, Model] = OrderedDict()
        self._lock = threading.Lock()

    def known(self) -> proto.KnownModels | None:
        """What a lookup request names as held (None while nothing is)."""
        with self._lock:
            if self._opening is None or not self._entries:
                return None
            return proto.KnownModels(self._opening, frozenset(self._entries))

    def take(self, answer: proto.LookupAnswer) -> dict[int, Model]:
        """The entry of every model ``answer`` hits: the answer's own, and the others from the cache.

        Raises ModelBaseError when the answer neither carries nor leaves out
        (as held) the entry of a model it hits.
        """
        hit_ids = {h.model_id for row in answer.hits for h in row}
        with self._lock:
            if answer.base != self._opening:
                self._entries.clear()
                self._opening = answer.base
            if self._opening is None:  # a model base that names no opening: nothing is kept
                entries = dict(answer.models)
            else:
                self._entries.update(answer.models)
                entries = {i: self._entries[i] for i in hit_ids if i in self._entries}
                for model_id in entries:
                    self._entries.move_to_end(model_id)
                while len(self._entries) > self._capacity:
                    self._entries.popitem(last=False)
        missing = sorted(hit_ids - set(entries))
        if missing:
            raise ModelBaseError(f"the lookup answer hits model(s) {missing} but carries no entry for them")
        return entries


class ServiceModelSource(_AnswerSource):
    """Lookups through ``client`` (an ``AddDiagnostics`` client of ``~/lookup``).

    ``timeout_s``: how long one lookup waits for its answer, seconds (the
    request is sent again every :data:`RESEND_S` until then; ``resent``
    counts the repeats).  ``max_hits``: hits asked for per query row when a
    lookup does not say.  ``objects``: the cache of object models shared by
    the frames (None: one of this source's own).
    Raises :class:`~invariant_recognition.errors.ModelBaseError` when the
    service is unavailable, times out or refuses the request.
    """

    def __init__(self, client: Client, timeout_s: float = 1.0, max_hits: int = _MAX_HITS,
                 objects: ObjectCache | None = None, models: ModelCache | None = None) -> None:
        super().__init__()
        self._client = client
        self._timeout = timeout_s
        self._max_hits = max_hits
        self._objects = ObjectCache() if objects is None else objects
        self._cache = ModelCache() if models is None else models
        self._told = False  # an answer to this source carried the catalogue

    def lookup(self, invariants: np.ndarray, kind: str = "I", max_distance: float = 3.0,
               max_hits: int | None = None) -> list[list[Hit]]:
        start = time.perf_counter()
        asked = self._max_hits if max_hits is None else max_hits
        text = self._ask(proto.lookup_request(invariants, kind=kind, max_distance=max_distance, max_hits=asked,
                                              known_models=self._cache.known()))
        answer = proto.parse_lookup_answer(text)
        self._models.update(self._cache.take(answer))
        self._objects.observe(answer.catalogue)
        self._told = self._told or answer.catalogue is not None
        self.lookup_ms += (time.perf_counter() - start) * 1e3
        return answer.hits

    def has_objects(self) -> bool:
        """True when the model base holds any object model (from this frame's lookup answer, or one request)."""
        if not self._told:
            self._fetch_objects()
        assert self._objects.catalogue is not None
        return self._objects.catalogue.count > 0

    def objects_with_faces(self, labels: Sequence[str]) -> list[ObjectSpec]:
        """The object models having a face that carries any of the plane labels ``labels``, by id."""
        if isinstance(labels, str):
            raise InputError("objects_with_faces takes a sequence of plane labels, got str")
        return [spec for _, spec in self._object_index().with_faces(list(labels))]

    def circle_objects(self, rows: np.ndarray | Sequence[Sequence[float]]) -> list[list[ObjectSpec]]:
        """Per row ``[angle_deg, radius_ratio]``, the circle object models within tolerance, by id."""
        return [[spec for _, spec in row] for row in self._object_index().circle_matches(rows)]

    def _object_index(self) -> ObjectIndex:
        """The object index of the newest revision this frame knows of (fetched when not held)."""
        if not self._told or not self._objects.current():
            self._fetch_objects()
        return self._objects.index

    def _fetch_objects(self) -> None:
        """One ``~/lookup`` ``objects`` request: the catalogue, and the objects unless the cache's are current."""
        start = time.perf_counter()
        self._objects.load(proto.parse_objects_answer(self._ask(proto.objects_request(self._objects.revision))))
        self._told = True
        self.lookup_ms += (time.perf_counter() - start) * 1e3

    def _ask(self, text: str) -> str:
        """The answer text of the ``~/lookup`` request ``text``; ModelBaseError when none comes or it is refused."""
        if not self._client.service_is_ready() and not self._client.wait_for_service(timeout_sec=self._timeout):
            raise ModelBaseError(f"model base service {self._client.srv_name} is not available "
                                 f"(waited {self._timeout} s)")
        self.calls += 1
        response = self._call(proto.service_request(text))
        if response is None:
            raise ModelBaseError(f"model base service {self._client.srv_name} did not answer within {self._timeout} s")
        return proto.answer_of(response)

    def _call(self, request: AddDiagnostics.Request) -> AddDiagnostics.Response | None:
        """The first answer to ``request``, sent again every RESEND_S until the timeout; None if none came."""
        answered = threading.Event()
        sent = []
        deadline = time.monotonic() + self._timeout
        try:
            while True:
                future = self._client.call_async(request)
                future.add_done_callback(lambda _: answered.set())
                sent.append(future)
                wait = min(RESEND_S, deadline - time.monotonic())
                if wait > 0:
                    answered.wait(wait)
                done = next((f for f in sent if f.done()), None)
                if done is not None:
                    if done.exception() is not None:
                        raise done.exception()
                    return done.result()
                if time.monotonic() >= deadline:
                    return None
                self.resent += 1
        finally:
            for future in sent:
                if not future.done():
                    self._client.remove_pending_request(future)


class LocalModelSource(_AnswerSource):
    """Lookups through ``node.lookup`` (a model-base node in this process); ``max_hits`` per query row when a lookup
    does not say."""

    def __init__(self, node, max_hits: int = _MAX_HITS) -> None:
        super().__init__()
        self._node = node
        self._max_hits = max_hits

    def lookup(self, invariants: np.ndarray, kind: str = "I", max_distance: float = 3.0,
               max_hits: int | None = None) -> list[list[Hit]]:
        start = time.perf_counter()
        self.calls += 1
        hits, models = self._node.lookup(np.asarray(invariants, dtype=float), kind, max_distance,
                                         self._max_hits if max_hits is None else max_hits)
        self._models.update(models)
        self.lookup_ms += (time.perf_counter() - start) * 1e3
        return hits

    def has_objects(self) -> bool:
        """True when the model base holds any object model."""
        return self._node.object_catalogue().count > 0

    def objects_with_faces(self, labels: Sequence[str]) -> list[ObjectSpec]:
        """The object models having a face that carries any of the plane labels ``labels``, by id."""
        start = time.perf_counter()
        self.calls += 1
        found = [spec for _, spec in self._node.objects_with_faces(labels)]
        self.lookup_ms += (time.perf_counter() - start) * 1e3
        return found

    def circle_objects(self, rows: np.ndarray | Sequence[Sequence[float]]) -> list[list[ObjectSpec]]:
        """Per row ``[angle_deg, radius_ratio]``, the circle object models within tolerance, by id."""
        start = time.perf_counter()
        self.calls += 1
        found = [[spec for _, spec in row] for row in self._node.circle_objects(rows)]
        self.lookup_ms += (time.perf_counter() - start) * 1e3
        return found
