"""The ``model_base`` node: owns the SQLite model library and answers its four services.

Services (all ``diagnostic_msgs/srv/AddDiagnostics``, versioned JSON in
``load_namespace`` and ``message``, protocol in :mod:`msg_adapters.model_service`):

- ``~/lookup``: batched lookup of invariant rows (read-only);
- ``~/add_model``: add model-file mappings (a write);
- ``~/remove_model``: remove a model by id or label (a write);
- ``~/list_models``: every model (summaries, or full entries).

Writes are refused (``success = false``) unless ``allow_writes`` is true;
then the file is opened writable (created if missing).  All four services
run in one reentrant callback group on a multi-threaded executor, and every
use of the model base is under one lock, so a lookup sees the library either
before or after a concurrent write, never half of it.  Writes made by other
processes (e.g. ``invariant-recognition models add``) are picked up before
each request (``ModelBase.refresh``).  Bad requests are answered
``success = false`` with the reason, logged (rate-limited) and counted on
``/diagnostics``; the node keeps running.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from diagnostic_msgs.srv import AddDiagnostics
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node

from msg_adapters import model_service as proto

from ..errors import InvariantRecognitionError, MessageFormatError
from ..modelbase import ModelBase
from ._node_base import NodeKit, main_of
from .params import ParamSpec

__all__ = ["PARAMS", "ModelBaseNode", "main"]

PARAMS = (
    ParamSpec("database", "models.sqlite", "path of the SQLite model-base file", read_only=True,
              check=lambda v: None if v.strip() else "database must not be empty"),
    ParamSpec("allow_writes", False, "accept ~/add_model and ~/remove_model (opens the file writable, "
              "creating it if missing); false: writes are refused", read_only=True),
)


class ModelBaseNode(Node):
    """The model-base node (see the module docstring).  ``kwargs`` go to ``rclpy.node.Node``."""

    def __init__(self, name: str = "model_base", **kwargs) -> None:
        super().__init__(name, **kwargs)
        self._kit = NodeKit(self, PARAMS, status=self._status)
        self._base_lock = threading.Lock()
        self._allow_writes = bool(self._kit.params["allow_writes"])
        self._base = ModelBase.open(str(self._kit.params["database"]), writable=self._allow_writes)
        group = ReentrantCallbackGroup()
        handlers: dict[str, Callable[[str], str]] = {
            "lookup": self._lookup,
            "add_model": self._add,
            "remove_model": self._remove,
            "list_models": self._list,
        }
        self._service_handles = [
            self.create_service(AddDiagnostics, f"~/{name_}", self._handler(name_, fn), callback_group=group)
            for name_, fn in handlers.items()
        ]
        self.get_logger().info(
            f"model base {self._base.path}: {len(self._base)} models, writes "
            f"{'allowed' if self._allow_writes else 'refused'}")

    def destroy_node(self) -> None:
        with self._base_lock:
            self._base.close()
        super().destroy_node()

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
            self._kit.count(f"{service}.answered")
            self._kit.record(service, (time.perf_counter() - start) * 1e3)
            return proto.service_response(response, True, text)

        return callback

    def _status(self) -> tuple[str, str]:
        with self._base_lock:
            count = len(self._base)
        return "ok", f"{count} models; writes {'allowed' if self._allow_writes else 'refused'}"

    def _check_writable(self, service: str) -> None:
        if not self._allow_writes:
            raise InvariantRecognitionError(
                f"{service} refused: the model base is read-only (start the node with allow_writes:=true)")

    # --- the four services -------------------------------------------------------------

    def _lookup(self, text: str) -> str:
        request = proto.parse_lookup_request(text)
        with self._base_lock:
            self._base.refresh()
            if request.max_distance > self._base.reach:
                raise MessageFormatError(
                    f"lookup: max_distance {request.max_distance} exceeds the index reach {self._base.reach}")
            hits = [row[: request.max_hits] for row in self._base.lookup(request.queries, request.kind,
                                                                        request.max_distance)]
            models = {}
            if request.include_models:
                for model_id in sorted({h.model_id for row in hits for h in row}):
                    models[model_id] = self._base.get(model_id)
        self._kit.count("lookup.queries", len(request.queries))
        return proto.lookup_answer(hits, models)

    def _add(self, text: str) -> str:
        self._check_writable("add_model")
        request = proto.parse_add_request(text)
        with self._base_lock:
            self._base.refresh()
            ids = self._base.add_many(request.models, replace=request.replace)
        self.get_logger().info(f"added {[m.label for m in request.models]} as ids {ids}")
        return proto.add_answer(ids)

    def _remove(self, text: str) -> str:
        self._check_writable("remove_model")
        request = proto.parse_remove_request(text)
        with self._base_lock:
            self._base.refresh()
            model_id = self._base.remove(request.key)
        self.get_logger().info(f"removed model {request.key!r} (id {model_id})")
        return proto.remove_answer(model_id)

    def _list(self, text: str) -> str:
        request = proto.parse_list_request(text)
        with self._base_lock:
            self._base.refresh()
            summaries = self._base.list()
            rows = [self._base.get(s.model_id) for s in summaries] if request.with_conics else summaries
        return proto.list_answer(rows)


#: ``ros2 run invariant_recognition model_base`` (multi-threaded: lookups run while a write waits).
main = main_of(lambda: [ModelBaseNode()], threads=2)


if __name__ == "__main__":
    import sys

    sys.exit(main())
