"""The ``model_base`` node: owns the SQLite model library and answers its five services.

Services (all ``diagnostic_msgs/srv/AddDiagnostics``, versioned JSON in
``load_namespace`` and ``message``, protocol in :mod:`msg_adapters.model_service`):

- ``~/lookup``: batched lookup of invariant rows, or of the 3-D object
  models by face label or circle-pair invariants, or all of them (read-only);
  every answer says how many object models there are and their revision,
  so the recognizer skips its object stage while there are none and
  keeps a copy of them otherwise;
- ``~/add_model``: add model-file mappings (a write);
- ``~/remove_model``: remove a model by id or label (a write);
- ``~/list_models``: every model (summaries, or full entries);
- ``~/point_sets``: every point-set model, whole (read-only; the point recognizer indexes them).

The node is a lifecycle node (``rclpy.lifecycle``) so a robot can bring the
pipeline up in order: *configure* opens the model base (a missing, corrupt
or newer-schema file fails the transition with the reason logged),
*activate* starts answering, *deactivate* refuses every request with
"inactive", *cleanup* closes the file.  With ``autostart`` (the default) it
configures and activates itself at start-up, and a file that cannot be
opened stops the executable with exit code 2.

Writes are refused (``success = false``) unless ``allow_writes`` is true;
then the file is opened writable (created if missing).  The reads
(``~/lookup``, ``~/list_models``, ``~/point_sets``) run in one reentrant callback group and
the writes in another, one at a time; the executable spins them on one
thread, and each write runs on a thread of its own that the executor
awaits, so a write's parsing and checking (the cost of a model grows with
the square of its conics, up to :data:`~invariant_recognition.model_file.MAX_CONICS`)
does not hold up lookups.  Every use of the model base is under one lock,
held by a write only while it stores and indexes, so a lookup sees the
library either before or after a concurrent write, never half of it.  Writes made by other
processes (e.g. ``invariant-recognition models add``) are picked up before
each request (``ModelBase.refresh``).  In the one-process ``pipeline`` the
recognizer looks up through :meth:`ModelBaseNode.lookup` directly (the
same answer, without the service).  Bad requests are answered
``success = false`` with the reason, logged (rate-limited) and counted on
``/diagnostics``; the node keeps running.  An unexpected exception while
answering (a bug) is answered the same way, as ``internal error``: the
write it interrupted is rolled back by its transaction, and the service
goes on.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable
from typing import NamedTuple

from diagnostic_msgs.srv import AddDiagnostics
from rclpy.callback_groups import CallbackGroup, MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.task import Future

from msg_adapters import model_service as proto

from ..errors import InvariantRecognitionError, MessageFormatError, ModelBaseError
from ..modelbase import Hit, Model, ModelBase
from ..objects.model_file import ObjectSpec
from ._node_base import NodeKit, main_of
from .params import ParamSpec

__all__ = ["PARAMS", "ModelBaseNode", "main"]

PARAMS = (
    ParamSpec("database", "models.sqlite", "path of the SQLite model-base file", read_only=True,
              check=lambda v: None if v.strip() else "database must not be empty"),
    ParamSpec("allow_writes", False, "accept ~/add_model and ~/remove_model (opens the file writable, "
              "creating it if missing); false: writes are refused", read_only=True),
    ParamSpec("autostart", True, "configure and activate at start-up; false: wait for lifecycle transitions",
              read_only=True),
)


class _Found(NamedTuple):
    """One lookup's hits, the entries sent with them, the object catalogue and the opening's name, read
    under one lock."""

    hits: list[list[Hit]]
    models: dict[int, Model]
    catalogue: proto.ObjectCatalogue
    opening: str


class ModelBaseNode(LifecycleNode):
    """The model-base node (see the module docstring).  ``kwargs`` go to ``rclpy.lifecycle.LifecycleNode``.

    With ``autostart`` a model base that cannot be opened raises its
    :class:`~invariant_recognition.errors.ModelBaseError` from the constructor.
    """

    def __init__(self, name: str = "model_base", **kwargs) -> None:
        super().__init__(name, **kwargs)
        self._kit = NodeKit(self, PARAMS, status=self._status)
        self._base_lock = threading.Lock()
        self._allow_writes = bool(self._kit.params["allow_writes"])
        self._base: ModelBase | None = None
        #: Names this opening of the model base in lookup answers: within it, a model id always stands for
        #: the same entry (ids are never reused), so clients may keep entries they were sent.
        self._opening = ""
        # The object catalogue every ~/lookup answer carries; None: to be made again (the base changed).
        self._catalogue: proto.ObjectCatalogue | None = None
        self._active = False
        self._open_error: InvariantRecognitionError | None = None
        reads, writes = ReentrantCallbackGroup(), MutuallyExclusiveCallbackGroup()
        handlers: dict[str, tuple[Callable[[str], str], CallbackGroup]] = {
            "lookup": (self._lookup, reads),
            "add_model": (self._add, writes),
            "remove_model": (self._remove, writes),
            "list_models": (self._list, reads),
            "point_sets": (self._point_sets, reads),
        }
        self._service_handles = [
            self.create_service(AddDiagnostics, f"~/{service}",
                                self._off_thread(self._handler(service, fn)) if group is writes
                                else self._handler(service, fn), callback_group=group)
            for service, (fn, group) in handlers.items()
        ]
        if self._kit.params["autostart"]:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise self._open_error or ModelBaseError("model base could not be configured")
            self.trigger_activate()

    def destroy_node(self) -> None:
        self._close()
        super().destroy_node()

    # --- lifecycle -------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            base = ModelBase.open(str(self._kit.params["database"]), writable=self._allow_writes)
        except InvariantRecognitionError as exc:
            self._open_error = exc
            self.get_logger().error(f"cannot configure: {exc}")
            return TransitionCallbackReturn.FAILURE
        with self._base_lock:
            self._base = base
            self._opening = uuid.uuid4().hex
            self._catalogue = None
        self.get_logger().info(f"model base {base.path}: {len(base)} models, writes "
                               f"{'allowed' if self._allow_writes else 'refused'}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def _close(self) -> None:
        with self._base_lock:
            if self._base is not None:
                self._base.close()
                self._base = None
            self._catalogue = None

    def _ready(self) -> ModelBase:
        """The open model base; raises when the node is not active (call under the lock)."""
        if not self._active or self._base is None:
            raise ModelBaseError("the model base node is inactive (lifecycle state is not active)")
        return self._base

    def _fresh(self) -> ModelBase:
        """:meth:`_ready`, with another process's writes read in (call under the lock)."""
        base = self._ready()
        if base.refresh():
            self._catalogue = None
        return base

    def _current_catalogue(self, base: ModelBase) -> proto.ObjectCatalogue:
        """The object catalogue of ``base`` (made again only after a change; call under the lock)."""
        if self._catalogue is None:
            self._catalogue = proto.object_catalogue(base.objects())
        return self._catalogue

    # --- service plumbing --------------------------------------------------------------

    def _handler(self, service: str, fn: Callable[[str], str]):
        def callback(request: AddDiagnostics.Request, response: AddDiagnostics.Response) -> AddDiagnostics.Response:
            start = time.perf_counter()
            try:
                text = fn(request.load_namespace)
            except MessageFormatError as exc:
                self._kit.reject(f"{service}.bad_request", f"~/{service}: refused a bad request: {exc}")
                return proto.service_response(response, False, proto.error_answer(str(exc)))
            except InvariantRecognitionError as exc:
                self._kit.reject(f"{service}.refused", f"~/{service}: refused: {exc}")
                return proto.service_response(response, False, proto.error_answer(str(exc)))
            except Exception as exc:  # noqa: BLE001 - a bug, but one request must not stop the service
                reason = f"internal error: {type(exc).__name__}: {str(exc)[:200]}"
                self._kit.reject(f"{service}.internal_error", f"~/{service}: {reason}")
                return proto.service_response(response, False, proto.error_answer(reason))
            self._kit.count(f"{service}.answered")
            self._kit.record(service, (time.perf_counter() - start) * 1e3)
            return proto.service_response(response, True, text)

        return callback

    def _off_thread(self, callback: Callable[[AddDiagnostics.Request, AddDiagnostics.Response],
                                             AddDiagnostics.Response]):
        """``callback`` run on a thread of its own, awaited by the executor's task: the thread that spins
        goes on answering reads while a write is parsed and checked.  The writes' callback group is
        mutually exclusive, so writes still run one at a time."""

        async def run(request: AddDiagnostics.Request, response: AddDiagnostics.Response) -> AddDiagnostics.Response:
            done: Future = Future()
            executor = self.executor

            def work() -> None:
                try:
                    done.set_result(callback(request, response))
                except BaseException as exc:  # noqa: BLE001 - handed to the awaiting task, which raises it
                    done.set_exception(exc)
                if executor is not None:
                    executor.wake()  # the task waiting for ``done`` runs again at the executor's next turn

            threading.Thread(target=work, name="model_base-write", daemon=True).start()
            return await done

        return run

    def _status(self) -> tuple[str, str]:
        with self._base_lock:
            if self._base is None or not self._active:
                return "warn", "inactive: not answering"
            count = len(self._base)
        return "ok", f"{count} models; writes {'allowed' if self._allow_writes else 'refused'}"

    def _check_writable(self, service: str) -> None:
        if not self._allow_writes:
            raise InvariantRecognitionError(
                f"{service} refused: the model base is read-only (start the node with allow_writes:=true)")

    # --- the services -------------------------------------------------------------

    def lookup(self, queries, kind: str = "I", max_distance: float = 3.0, max_hits: int | None = None,
               with_models: bool = True) -> tuple[list[list[Hit]], dict[int, Model]]:
        """What ``~/lookup`` answers, for callers in this process (the one-process pipeline).

        ``(hits, models)``: the hits of every query row and, with
        ``with_models``, the entry of every model hit, taken under one lock
        (a concurrent write is seen entirely or not at all).  Raises
        :class:`~invariant_recognition.errors.ModelBaseError` when the node is
        inactive and :class:`~invariant_recognition.errors.MessageFormatError`
        for a ``max_distance`` beyond the index reach.
        """
        found = self._lookup_entries(queries, kind, max_distance, max_hits, with_models)
        return found.hits, found.models

    def _lookup_entries(self, queries, kind: str, max_distance: float, max_hits: int | None, with_models: bool,
                        known_ids: frozenset[int] = frozenset(), known_opening: str | None = None,
                        ) -> _Found:
        """:meth:`lookup`, the object catalogue and the opening's name, under one lock; the entries of
        ``known_ids`` are left out when ``known_opening`` is this opening (the client holds them)."""
        with self._base_lock:
            base = self._fresh()
            if max_distance > base.reach:
                raise MessageFormatError(f"lookup: max_distance {max_distance} exceeds the index reach {base.reach}")
            hits = base.lookup(queries, kind, max_distance, max_hits=max_hits)
            models = {}
            if with_models:
                held = known_ids if known_opening == self._opening else frozenset()
                for model_id in sorted({h.model_id for row in hits for h in row} - held):
                    models[model_id] = base.get(model_id)
            catalogue = self._current_catalogue(base)
            opening = self._opening
        self._kit.count("lookup.queries", len(queries))
        return _Found(hits, models, catalogue, opening)

    def object_catalogue(self) -> proto.ObjectCatalogue:
        """How many object models the base holds and their revision (what every ``~/lookup`` answer carries),
        for callers in this process."""
        with self._base_lock:
            return self._current_catalogue(self._fresh())

    def all_objects(self, known_revision: str | None = None) -> tuple[proto.ObjectCatalogue,
                                                                      list[tuple[int, ObjectSpec]] | None]:
        """The catalogue and ``(model_id, spec)`` of every object model (what ``~/lookup`` ``objects``
        answers): None for the models when ``known_revision`` is the current revision."""
        with self._base_lock:
            base = self._fresh()
            catalogue = self._current_catalogue(base)
            if known_revision == catalogue.revision:
                return catalogue, None
            entries = base.objects()
        self._kit.count("lookup.objects")
        return catalogue, entries

    def objects_with_faces(self, labels) -> list[tuple[int, ObjectSpec]]:
        """``(model_id, spec)`` of the object models with a face carrying any of ``labels`` (what ``~/lookup``
        ``faces`` answers), for callers in this process."""
        with self._base_lock:
            base = self._fresh()
            found = base.object_entries_with_faces(labels)
        self._kit.count("lookup.faces", len(labels))
        return found

    def circle_objects(self, rows) -> list[list[tuple[int, ObjectSpec]]]:
        """Per row ``[angle_deg, radius_ratio]``, ``(model_id, spec)`` of the circle object models within
        tolerance (what ``~/lookup`` ``circles`` answers), for callers in this process."""
        with self._base_lock:
            base = self._fresh()
            found = base.circle_object_entries(rows)
        self._kit.count("lookup.circles", len(found))
        return found

    def _lookup(self, text: str) -> str:
        request = proto.parse_lookup_request(text)
        if isinstance(request, proto.ObjectsRequest):
            return proto.objects_answer(*self.all_objects(request.known_revision))
        if isinstance(request, proto.FacesRequest):
            return proto.faces_answer(self.objects_with_faces(list(request.labels)), self.object_catalogue())
        if isinstance(request, proto.CirclesRequest):
            return proto.circles_answer(self.circle_objects(request.queries), self.object_catalogue())
        known = request.known_models
        found = self._lookup_entries(
            request.queries, request.kind, request.max_distance, request.max_hits, request.include_models,
            known.ids if known is not None else frozenset(), known.base if known is not None else None)
        return proto.lookup_answer(found.hits, found.models, found.catalogue, found.opening)

    def _add(self, text: str) -> str:
        self._check_writable("add_model")
        request = proto.parse_add_request(text)
        with self._base_lock:
            base = self._fresh()
            ids = base.add_many(request.models, replace=request.replace)
            self._catalogue = None
            missing = {m.label: base.missing_face_labels(m) for m in request.models if isinstance(m, ObjectSpec)}
        self.get_logger().info(f"added {[m.label for m in request.models]} as ids {ids}")
        for label, faces in missing.items():
            if faces:
                self.get_logger().warning(f"object {label!r}: no conic model has its face label(s) "
                                          f"{', '.join(map(repr, faces))} yet")
        return proto.add_answer(ids)

    def _remove(self, text: str) -> str:
        self._check_writable("remove_model")
        request = proto.parse_remove_request(text)
        with self._base_lock:
            base = self._fresh()
            model_id = base.remove(request.key)
            self._catalogue = None
        self.get_logger().info(f"removed model {request.key!r} (id {model_id})")
        return proto.remove_answer(model_id)

    def _list(self, text: str) -> str:
        request = proto.parse_list_request(text)
        with self._base_lock:
            base = self._fresh()
            summaries = base.summaries()
            rows = ([base.get(s.model_id) if s.kind == "conics" else s for s in summaries] if request.with_conics
                    else summaries)
        return proto.list_answer(rows)


    def _point_sets(self, text: str) -> str:
        if text.strip():
            proto.parse_point_sets_request(text)
        with self._base_lock:
            base = self._fresh()
            models = base.point_sets()
        return proto.point_sets_answer(models)


#: ``ros2 run invariant_recognition model_base``: one thread spins (``make_executor``'s executor, as every
#: node's: a lookup every frame costs a multi-threaded executor's thread hand-over); the writes run on
#: threads of their own (``ModelBaseNode._off_thread``), so a write does not hold up lookups.
main = main_of(lambda: [ModelBaseNode()])


if __name__ == "__main__":
    import sys

    sys.exit(main())
