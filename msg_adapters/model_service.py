"""The model-base service protocol: versioned JSON in ``diagnostic_msgs/srv/AddDiagnostics``.

The model-base node offers five services of type ``AddDiagnostics``.  The
request's ``load_namespace`` holds one JSON object, the response's
``message`` one JSON object, and ``success`` says whether the request was
carried out.  Every object carries ``"version": 1`` (:data:`PROTOCOL_VERSION`).

``~/lookup`` (batched; read-only)::

    request  {"version": 1, "kind": "I", "max_distance": 3.0, "max_hits": 16,
              "queries": [[I1, I2], ...], "include_models": true,
              "known_models": {"base": "5e0a...", "ids": [3, 8]}}
    answer   {"version": 1, "hits": [[{"model_id": 3, "label": "tape", "pair": [0, 1],
                                       "swapped": false, "distance": 0.4}, ...], ...],
              "models": {"3": MODEL, ...}, "base": "5e0a..."}

  ``kind`` is ``"I"`` (ordered ``(I1, I2)`` rows) or ``"S"`` (order-free
  ``(S1, S2)``); ``max_distance`` in units of each model's tolerance
  (standard deviations); ``hits`` has one list per query row, nearest first,
  at most ``max_hits`` long.  ``models`` holds the full entry of every model
  hit (only when ``include_models``), so a client can verify and recover
  pose without a second round trip; it is consistent with ``hits`` (both
  are read under one lock).  ``base`` names this opening of the model
  base (a new text each time a node opens it); within one, a model id
  always stands for the same entry (ids are never reused), so a client may
  keep entries across lookups: ``known_models`` (optional) gives the
  ``base`` its entries came from and their ``ids``, at most
  :data:`MAX_KNOWN_MODELS`, which ``models`` then leaves out when
  ``base`` is still the node's.  Every ``~/lookup`` answer of every kind also
  carries ``"object_catalogue": {"count": 2, "revision": "9f1c..."}``: how
  many 3-D object models the base holds and a revision of that set (the
  same text for the same objects, a new one when any is added, replaced or
  removed; for an invariant lookup read under the hits' lock), so a client learns with each lookup
  whether there are objects to look for and whether its copy of them is
  current.

``~/lookup`` also finds 3-D object models (Forsyth et al. §V), by the plane
labels on their faces or by the Euclidean invariants of two circles::

    request  {"version": 1, "kind": "faces", "labels": ["wedge_60_left", ...]}
    answer   {"version": 1, "objects": [7, 9], "object_models": {"7": OBJECT, ...}}

    request  {"version": 1, "kind": "circles", "queries": [[angle_deg, radius_ratio], ...]}
    answer   {"version": 1, "objects": [[7], [], ...], "object_models": {"7": OBJECT, ...}}

  ``faces``: the objects having a face that carries any of ``labels`` (at
  most :data:`MAX_QUERIES`), by id.  ``circles``: per row, the objects with
  two circle faces within tolerance of the row (``angle_deg`` in [0, 90]
  degrees, ``radius_ratio`` > 0; see ``ModelBase.circle_objects``).
  ``OBJECT``: the object model file mapping
  (:mod:`invariant_recognition.objects.model_file`) with its ``model_id``.
  Each kind takes only its own fields.

``~/lookup`` ``objects`` gives every object model at once (there are
few), for a client that keeps a copy and answers ``faces`` and ``circles``
itself::

    request  {"version": 1, "kind": "objects", "known_revision": "9f1c..."}
    answer   {"version": 1, "object_catalogue": {"count": 2, "revision": "9f1c..."},
              "object_models": {"7": OBJECT, ...}}

  ``known_revision`` (optional, a string or null): the revision the client
  holds; when it is still current the answer leaves ``object_models`` out.

``~/add_model`` (a write)::

    request  {"version": 1, "models": [MODEL_FILE, ...], "replace": false, "tolerance": null}
    answer   {"version": 1, "model_ids": [4, 5]}

  ``MODEL_FILE`` is a model-file mapping (:mod:`invariant_recognition.model_file`: ``label``, ``units``,
  ``conics`` as ``ellipse`` or ``matrix``, optional ``frame``), a point-set model mapping
  (``kind: point_set``, :mod:`invariant_recognition.shape.model_file`) or a 3-D object model mapping
  (``kind: object``, :mod:`invariant_recognition.objects.model_file`);
  ``tolerance`` the base relative tolerance of the pair invariants (a
  positive float) or null for the default.  All models are added or none.

``~/remove_model`` (a write)::

    request  {"version": 1, "model": 4}          # id (int) or label (str)
    answer   {"version": 1, "removed": 4}

``~/list_models``::

    request  {"version": 1, "with_conics": false}
    answer   {"version": 1, "models": [SUMMARY or MODEL, ...]}

``~/point_sets`` (read-only; what the point recognizer indexes)::

    request  {"version": 1}
    answer   {"version": 1, "models": [{"model_id": 7, POINT_SET_FILE...}, ...]}

  ``POINT_SET_FILE``: the fields of a point-set model file
  (:mod:`invariant_recognition.shape.model_file`: ``kind: point_set``,
  ``label``, ``basis``, ``B``, ``points``, ...).

``MODEL`` (a stored entry)::

    {"model_id": 3, "label": "tape", "units": "mm", "frame": "plane",
     "conics": [[[a, b/2, d/2], [b/2, c, e/2], [d/2, e/2, f]], ...],   # 3x3, row-major, model units
     "pairs": [[i, j, I1, I2, sigma1, sigma2], ...]}

``SUMMARY``: ``model_id, label, units, frame, conics`` (a count), ``pairs``
(a count), ``created``, ``source_file``, ``source_image``, ``tolerance``,
``kind`` (``conics``, ``point_set`` or ``object``), ``points`` (a point
set's count), ``faces`` (an object's count; its ``pairs`` count face
pairs), ``missing_labels`` (an object's face labels no conic model has).

A refused request answers ``success = false`` and
``{"version": 1, "error": "<reason>"}``.  Requests longer than
:data:`MAX_REQUEST_BYTES` and batches beyond :data:`MAX_QUERIES` /
:data:`MAX_MODELS_PER_ADD` are refused before any work is done.

The ``parse_*_request`` functions (used by the node) and ``parse_*_answer``
functions (used by clients) raise
:class:`~invariant_recognition.errors.MessageFormatError` with the reason;
:func:`answer_of` raises :class:`~invariant_recognition.errors.ModelBaseError`
with the service's reason when it answered ``success = false``.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.srv import AddDiagnostics

from invariant_recognition.errors import InvariantRecognitionError, MessageFormatError, ModelBaseError, shown
from invariant_recognition.model_file import parse_model
from invariant_recognition.objects.model_file import KIND as OBJECT
from invariant_recognition.objects.model_file import ObjectSpec, object_to_mapping, parse_object
from invariant_recognition.shape.model_file import KIND as POINT_SET
from invariant_recognition.shape.model_file import PointSetSpec, parse_point_set, point_set_to_mapping
from invariant_recognition.modelbase import MAX_MODEL_ID, Model, ModelSummary, PairInvariants, model_from_spec
from invariant_recognition.modelbase.index import Hit

__all__ = [
    "PROTOCOL_VERSION",
    "MAX_REQUEST_BYTES",
    "MAX_ANSWER_BYTES",
    "MAX_QUERIES",
    "MAX_HITS",
    "MAX_KNOWN_MODELS",
    "MAX_MODELS_PER_ADD",
    "MAX_CONICS_PER_ADD",
    "SERVICE_TYPE",
    "LookupRequest",
    "KnownModels",
    "FacesRequest",
    "CirclesRequest",
    "ObjectsRequest",
    "ObjectAnswer",
    "ObjectCatalogue",
    "ObjectsAnswer",
    "AddRequest",
    "RemoveRequest",
    "ListRequest",
    "LookupAnswer",
    "lookup_request",
    "faces_request",
    "circles_request",
    "objects_request",
    "add_request",
    "remove_request",
    "list_request",
    "parse_lookup_request",
    "parse_add_request",
    "parse_remove_request",
    "parse_list_request",
    "lookup_answer",
    "faces_answer",
    "circles_answer",
    "object_catalogue",
    "objects_answer",
    "add_answer",
    "remove_answer",
    "list_answer",
    "error_answer",
    "parse_lookup_answer",
    "parse_faces_answer",
    "parse_circles_answer",
    "parse_objects_answer",
    "parse_add_answer",
    "parse_remove_answer",
    "parse_list_answer",
    "model_to_json",
    "model_from_json",
    "service_request",
    "service_response",
    "answer_of",
]

PROTOCOL_VERSION = 1

#: Longest request text (``load_namespace``) accepted, bytes of UTF-8.
MAX_REQUEST_BYTES = 256 * 1024
#: Longest answer text a client accepts, bytes of UTF-8.
MAX_ANSWER_BYTES = 16 * 1024 * 1024
#: Most query rows in one lookup.
MAX_QUERIES = 4096
#: Most hits returned per query row.
MAX_HITS = 256
#: Most model ids a lookup's ``known_models`` may list (a client keeps at most this many entries).
MAX_KNOWN_MODELS = 1024
#: Most models in one add request.
MAX_MODELS_PER_ADD = 64
#: Most conics, all models together, in one add request: the model base is locked while a write
#: stores and indexes its pairs, so this bounds how long a write holds lookups up.
MAX_CONICS_PER_ADD = 512

#: The ROS service type every model-base service uses.
SERVICE_TYPE = AddDiagnostics

_KINDS = ("I", "S")
#: The ``kind`` of a ``~/lookup`` that finds object models.
FACES, CIRCLES = "faces", "circles"
#: The ``kind`` of a ``~/lookup`` that asks for every object model.
OBJECTS = "objects"
#: Longest ``known_revision`` accepted, characters (a revision is a hex digest).
_MAX_REVISION = 128


# --- request records ------------------------------------------------------------


@dataclass(frozen=True)
class LookupRequest:
    """A batched lookup: ``queries`` ``(n, 2)`` float64 rows of invariants of ``kind``."""

    queries: np.ndarray
    kind: str = "I"
    max_distance: float = 3.0
    max_hits: int = 16
    include_models: bool = True
    known_models: KnownModels | None = None


@dataclass(frozen=True)
class KnownModels:
    """Model entries a client holds: the ``base`` (opening) they came from and their ids."""

    base: str
    ids: frozenset[int]


@dataclass(frozen=True)
class FacesRequest:
    """Find the object models having a face that carries any of ``labels``."""

    labels: tuple[str, ...]


@dataclass(frozen=True)
class CirclesRequest:
    """Find the circle object models near each row of ``queries`` ``(n, 2)``: ``[angle_deg, radius_ratio]``."""

    queries: np.ndarray


@dataclass(frozen=True)
class ObjectsRequest:
    """Every object model, unless ``known_revision`` is still the current revision of them."""

    known_revision: str | None = None


@dataclass(frozen=True)
class AddRequest:
    """Models to add (already validated into entries), all or none."""

    models: tuple[Model | PointSetSpec | ObjectSpec, ...]
    replace: bool = False


@dataclass(frozen=True)
class RemoveRequest:
    """The model to remove: an id (int) or a label (str)."""

    key: int | str


@dataclass(frozen=True)
class ListRequest:
    """List every model; full entries (with conics) when ``with_conics``."""

    with_conics: bool = False


@dataclass(frozen=True)
class ObjectCatalogue:
    """How many 3-D object models a base holds, and ``revision``: a digest of them (same objects, same text)."""

    count: int
    revision: str


@dataclass(frozen=True)
class LookupAnswer:
    """Hits per query row (nearest first), the entries of the models hit, by id, and the base's object
    catalogue (None from a model base that does not send one)."""

    hits: list[list[Hit]]
    models: dict[int, Model]
    catalogue: ObjectCatalogue | None = None
    base: str | None = None


@dataclass(frozen=True)
class ObjectsAnswer:
    """The object catalogue and, unless the request's revision was current (None), every object spec by id."""

    catalogue: ObjectCatalogue
    models: dict[int, ObjectSpec] | None


@dataclass(frozen=True)
class ObjectAnswer:
    """The object model ids found (one list for ``faces``, one per row for ``circles``) and their specs, by id."""

    objects: list[int] | list[list[int]]
    models: dict[int, ObjectSpec]


# --- building requests (clients) ----------------------------------------------------


def lookup_request(queries: np.ndarray | Sequence[Sequence[float]], kind: str = "I", max_distance: float = 3.0,
                   max_hits: int = 16, include_models: bool = True, known_models: KnownModels | None = None) -> str:
    """The JSON text of a ``~/lookup`` request (see the module docstring)."""
    rows = np.asarray(queries, dtype=float).reshape(-1, 2)
    body = {"version": PROTOCOL_VERSION, "kind": kind, "max_distance": float(max_distance),
            "max_hits": int(max_hits), "include_models": bool(include_models), "queries": rows.tolist()}
    if known_models is not None and known_models.ids:
        body["known_models"] = {"base": known_models.base, "ids": sorted(int(i) for i in known_models.ids)}
    return _dumps(body)


def faces_request(labels: Sequence[str]) -> str:
    """The JSON text of a ``~/lookup`` request for the objects with faces carrying ``labels``."""
    return _dumps({"version": PROTOCOL_VERSION, "kind": FACES, "labels": [str(x) for x in labels]})


def circles_request(rows: np.ndarray | Sequence[Sequence[float]]) -> str:
    """The JSON text of a ``~/lookup`` request for the circle objects near ``rows`` ``[angle_deg, radius_ratio]``."""
    query = np.asarray(rows, dtype=float).reshape(-1, 2)
    return _dumps({"version": PROTOCOL_VERSION, "kind": CIRCLES, "queries": query.tolist()})


def objects_request(known_revision: str | None = None) -> str:
    """The JSON text of a ``~/lookup`` request for every object model (none when ``known_revision`` is current)."""
    return _dumps({"version": PROTOCOL_VERSION, "kind": OBJECTS, "known_revision": known_revision})


def add_request(models: Sequence[Mapping[str, Any]], replace: bool = False, tolerance: float | None = None) -> str:
    """The JSON text of an ``~/add_model`` request; ``models`` are model-file mappings."""
    return _dumps({"version": PROTOCOL_VERSION, "models": [_plain(m) for m in models], "replace": bool(replace),
                   "tolerance": tolerance})


def remove_request(key: int | str) -> str:
    """The JSON text of a ``~/remove_model`` request for model id or label ``key``."""
    return _dumps({"version": PROTOCOL_VERSION, "model": key})


def list_request(with_conics: bool = False) -> str:
    """The JSON text of a ``~/list_models`` request."""
    return _dumps({"version": PROTOCOL_VERSION, "with_conics": bool(with_conics)})


# --- parsing requests (the node) ----------------------------------------------------


def parse_lookup_request(text: str) -> LookupRequest | FacesRequest | CirclesRequest | ObjectsRequest:
    """Validate a ``~/lookup`` request; MessageFormatError with the reason if bad.

    A :class:`LookupRequest` for ``kind`` ``I`` or ``S`` (the default),
    a :class:`FacesRequest`, :class:`CirclesRequest` or
    :class:`ObjectsRequest` for the object kinds.
    """
    obj = _load(text, MAX_REQUEST_BYTES, "request")
    kind = obj.get("kind", "I")
    kinds = [*_KINDS, FACES, CIRCLES, OBJECTS]
    if not isinstance(kind, str) or kind not in kinds:
        raise MessageFormatError(f"lookup: kind must be one of {kinds}, got {shown(kind)}")
    if kind == OBJECTS:
        known = _load_request(text, {"kind", "known_revision"}, obj).get("known_revision")
        if known is not None and (not isinstance(known, str) or len(known) > _MAX_REVISION):
            raise MessageFormatError(f"lookup objects: known_revision must be null or a string of at most "
                                     f"{_MAX_REVISION} characters, got {shown(known)}")
        return ObjectsRequest(known)
    if kind == FACES:
        return _faces_request(_load_request(text, {"kind", "labels"}, obj))
    if kind == CIRCLES:
        return _circles_request(_load_request(text, {"kind", "queries"}, obj))
    obj = _load_request(text, {"kind", "max_distance", "max_hits", "include_models", "queries", "known_models"}, obj)
    max_distance = _number(obj.get("max_distance", 3.0), "lookup: max_distance")
    if not max_distance > 0:
        raise MessageFormatError(f"lookup: max_distance must be positive (tolerance units), got {max_distance!r}")
    max_hits = obj.get("max_hits", 16)
    if isinstance(max_hits, bool) or not isinstance(max_hits, int) or not 1 <= max_hits <= MAX_HITS:
        raise MessageFormatError(f"lookup: max_hits must be an integer in [1, {MAX_HITS}], got {max_hits!r}")
    include = obj.get("include_models", True)
    if not isinstance(include, bool):
        raise MessageFormatError(f"lookup: include_models must be true or false, got {include!r}")
    queries = obj.get("queries")
    if not isinstance(queries, list):
        raise MessageFormatError(f"lookup: queries must be a list of [v1, v2] rows, got {type(queries).__name__}")
    if len(queries) > MAX_QUERIES:
        raise MessageFormatError(f"lookup: {len(queries)} queries, more than the limit of {MAX_QUERIES}")
    return LookupRequest(_query_rows(queries), kind, max_distance, max_hits, include,
                         _known_models(obj.get("known_models")))


def _known_models(value: Any) -> KnownModels | None:
    """The ``known_models`` of a lookup request (None when absent); MessageFormatError if malformed."""
    if value is None:
        return None
    if not isinstance(value, dict) or set(value) != {"base", "ids"}:
        raise MessageFormatError(f"lookup: known_models must be an object with 'base' and 'ids', got {shown(value)}")
    base, ids = value["base"], value["ids"]
    if not isinstance(base, str) or len(base) > _MAX_REVISION:
        raise MessageFormatError(f"lookup: known_models base must be a string of at most {_MAX_REVISION} "
                                 f"characters, got {shown(base)}")
    if not isinstance(ids, list) or len(ids) > MAX_KNOWN_MODELS:
        raise MessageFormatError(f"lookup: known_models ids must be a list of at most {MAX_KNOWN_MODELS} model ids, "
                                 f"got {shown(ids)}")
    if not all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i <= MAX_MODEL_ID for i in ids):
        raise MessageFormatError(f"lookup: known_models ids must be model ids (integers in [0, {MAX_MODEL_ID}]), "
                                 f"got {shown(ids)}")
    return KnownModels(base, frozenset(ids))


def _faces_request(obj: dict[str, Any]) -> FacesRequest:
    labels = obj.get("labels")
    if not isinstance(labels, list):
        raise MessageFormatError(f"lookup faces: labels must be a list of plane labels, got {shown(labels)}")
    if len(labels) > MAX_QUERIES:
        raise MessageFormatError(f"lookup faces: {len(labels)} labels, more than the limit of {MAX_QUERIES}")
    for n, label in enumerate(labels):
        if not isinstance(label, str) or not label:
            raise MessageFormatError(f"lookup faces: labels[{n}] must be a non-empty string, got {shown(label)}")
    return FacesRequest(tuple(labels))


def _circles_request(obj: dict[str, Any]) -> CirclesRequest:
    queries = obj.get("queries")
    if not isinstance(queries, list):
        raise MessageFormatError(f"lookup circles: queries must be a list of [angle_deg, radius_ratio] rows, "
                                 f"got {shown(queries)}")
    if len(queries) > MAX_QUERIES:
        raise MessageFormatError(f"lookup circles: {len(queries)} queries, more than the limit of {MAX_QUERIES}")
    rows = _query_rows(queries)
    for n, (angle, ratio) in enumerate(rows.tolist()):
        if not 0.0 <= angle <= 90.0:
            raise MessageFormatError(f"lookup circles: queries[{n}]: angle_deg must be from 0 to 90 degrees, got {angle!r}")
        if not ratio > 0.0:
            raise MessageFormatError(f"lookup circles: queries[{n}]: radius_ratio must be positive, got {ratio!r}")
    return CirclesRequest(rows)


def parse_add_request(text: str) -> AddRequest:
    """Validate an ``~/add_model`` request and build its entries; MessageFormatError if bad."""
    obj = _load_request(text, {"models", "replace", "tolerance"})
    models = obj.get("models")
    if not isinstance(models, list) or not models:
        raise MessageFormatError("add_model: models must be a non-empty list of model-file mappings")
    if len(models) > MAX_MODELS_PER_ADD:
        raise MessageFormatError(f"add_model: {len(models)} models, more than the limit of {MAX_MODELS_PER_ADD}")
    replace = obj.get("replace", False)
    if not isinstance(replace, bool):
        raise MessageFormatError(f"add_model: replace must be true or false, got {replace!r}")
    tolerance = obj.get("tolerance")
    if tolerance is not None:
        tolerance = _number(tolerance, "add_model: tolerance")
        if not tolerance > 0:
            raise MessageFormatError(f"add_model: tolerance must be a positive relative error, got {tolerance!r}")
    conics = sum(len(m.get("conics") or ()) if isinstance(m, dict) and isinstance(m.get("conics"), list) else 0
                 for m in models)
    if conics > MAX_CONICS_PER_ADD:
        raise MessageFormatError(f"add_model: {conics} conics in all, more than the limit of {MAX_CONICS_PER_ADD} "
                                 "per request (send the models in several requests)")
    entries: list[Model | PointSetSpec | ObjectSpec] = []
    labels: set[str] = set()
    for n, mapping in enumerate(models):
        entry: Model | PointSetSpec | ObjectSpec
        try:
            if isinstance(mapping, dict) and mapping.get("kind") == POINT_SET:
                entry = parse_point_set(mapping, f"models[{n}]")
            elif isinstance(mapping, dict) and mapping.get("kind") == OBJECT:
                entry = parse_object(mapping, f"models[{n}]")
            else:
                entry = model_from_spec(parse_model(mapping, f"models[{n}]"), tolerance=tolerance)
        except InvariantRecognitionError as exc:
            raise MessageFormatError(f"add_model: {exc}") from None
        if entry.label in labels:
            raise MessageFormatError(f"add_model: label {entry.label!r} appears twice in one request")
        labels.add(entry.label)
        entries.append(entry)
    return AddRequest(tuple(entries), replace)


def parse_remove_request(text: str) -> RemoveRequest:
    """Validate a ``~/remove_model`` request; MessageFormatError if bad."""
    obj = _load_request(text, {"model"})
    key = obj.get("model")
    if isinstance(key, bool) or not isinstance(key, (int, str)) or (isinstance(key, str) and not key):
        raise MessageFormatError(f"remove_model: model must be a model id (integer) or a label (string), "
                                 f"got {shown(key)}")
    if isinstance(key, int) and not 1 <= key <= MAX_MODEL_ID:
        raise MessageFormatError(f"remove_model: a model id is an integer from 1 to {MAX_MODEL_ID}, got {shown(key)}")
    return RemoveRequest(key)


def parse_list_request(text: str) -> ListRequest:
    """Validate a ``~/list_models`` request (an empty text means the defaults)."""
    obj = _load_request(text, {"with_conics"}) if text.strip() else {}
    with_conics = obj.get("with_conics", False)
    if not isinstance(with_conics, bool):
        raise MessageFormatError(f"list_models: with_conics must be true or false, got {with_conics!r}")
    return ListRequest(with_conics)


# --- building answers (the node) ----------------------------------------------------


def object_catalogue(objects: Sequence[tuple[int, ObjectSpec]]) -> ObjectCatalogue:
    """The catalogue of a base's ``(model_id, spec)`` object models: their count and a digest of their JSON."""
    entries = sorted(objects, key=lambda entry: int(entry[0]))
    text = _dumps([_object_json(i, spec) for i, spec in entries])
    return ObjectCatalogue(len(entries), hashlib.sha1(text.encode("utf-8")).hexdigest())


def lookup_answer(hits: Sequence[Sequence[Hit]], models: Mapping[int, Model] | None = None,
                  catalogue: ObjectCatalogue | None = None, base: str | None = None) -> str:
    """The JSON text of a ``~/lookup`` answer (with the object ``catalogue`` and the ``base`` when given)."""
    body = {
        "version": PROTOCOL_VERSION,
        "hits": [[_hit_to_json(h) for h in row] for row in hits],
        "models": {str(k): model_to_json(m) for k, m in (models or {}).items()},
        **_catalogue_json(catalogue),
    }
    if base is not None:
        body["base"] = base
    return _dumps(body)


def faces_answer(objects: Sequence[tuple[int, ObjectSpec]], catalogue: ObjectCatalogue | None = None) -> str:
    """The JSON text of a ``~/lookup`` ``faces`` answer: the ``(model_id, spec)`` found, by id."""
    return _dumps({"version": PROTOCOL_VERSION, "objects": [int(i) for i, _ in objects],
                   "object_models": {str(i): _object_json(i, spec) for i, spec in objects},
                   **_catalogue_json(catalogue)})


def circles_answer(rows: Sequence[Sequence[tuple[int, ObjectSpec]]], catalogue: ObjectCatalogue | None = None) -> str:
    """The JSON text of a ``~/lookup`` ``circles`` answer: per query row the ``(model_id, spec)`` found."""
    models = {i: spec for row in rows for i, spec in row}
    return _dumps({"version": PROTOCOL_VERSION, "objects": [[int(i) for i, _ in row] for row in rows],
                   "object_models": {str(i): _object_json(i, models[i]) for i in sorted(models)},
                   **_catalogue_json(catalogue)})


def objects_answer(catalogue: ObjectCatalogue, objects: Sequence[tuple[int, ObjectSpec]] | None) -> str:
    """The JSON text of a ``~/lookup`` ``objects`` answer; ``objects`` None leaves the models out (current)."""
    body: dict[str, Any] = {"version": PROTOCOL_VERSION, **_catalogue_json(catalogue)}
    if objects is not None:
        body["object_models"] = {str(i): _object_json(i, spec) for i, spec in objects}
    return _dumps(body)


def _catalogue_json(catalogue: ObjectCatalogue | None) -> dict[str, Any]:
    if catalogue is None:
        return {}
    return {"object_catalogue": {"count": int(catalogue.count), "revision": catalogue.revision}}


def add_answer(model_ids: Sequence[int]) -> str:
    """The JSON text of an ``~/add_model`` answer."""
    return _dumps({"version": PROTOCOL_VERSION, "model_ids": [int(i) for i in model_ids]})


def remove_answer(model_id: int) -> str:
    """The JSON text of a ``~/remove_model`` answer."""
    return _dumps({"version": PROTOCOL_VERSION, "removed": int(model_id)})


def list_answer(models: Sequence[ModelSummary | Model]) -> str:
    """The JSON text of a ``~/list_models`` answer (summaries or full entries)."""
    rows = [model_to_json(m) if isinstance(m, Model) else _summary_to_json(m) for m in models]
    return _dumps({"version": PROTOCOL_VERSION, "models": rows})


def parse_point_sets_request(text: str) -> None:
    """Validate a ``~/point_sets`` request (``{"version": 1}``); MessageFormatError if bad."""
    _load_request(text, set())


def point_sets_answer(models: Sequence[tuple[int, PointSetSpec]]) -> str:
    """The JSON text of a ``~/point_sets`` answer: every point-set model, as its model-file mapping with its id."""
    return _dumps({"version": PROTOCOL_VERSION,
                   "models": [{"model_id": int(model_id), **point_set_to_mapping(spec)} for model_id, spec in models]})


def parse_point_sets_answer(text: str) -> list[tuple[int, PointSetSpec]]:
    """``(model_id, spec)`` of every model of a ``~/point_sets`` answer; MessageFormatError if malformed."""
    obj = _load_answer(text)
    models = obj.get("models")
    if not isinstance(models, list):
        raise MessageFormatError("point_sets answer has no 'models' list")
    found = []
    for n, mapping in enumerate(models):
        if not isinstance(mapping, dict) or isinstance(mapping.get("model_id"), bool) \
                or not isinstance(mapping.get("model_id"), int):
            raise MessageFormatError(f"point_sets answer: models[{n}] has no integer model_id")
        entry = {k: v for k, v in mapping.items() if k != "model_id"}
        try:
            found.append((int(mapping["model_id"]), parse_point_set(entry, f"point_sets models[{n}]")))
        except InvariantRecognitionError as exc:
            raise MessageFormatError(f"point_sets answer: {exc}") from None
    return found


def error_answer(reason: str) -> str:
    """The JSON text of a refusal (sent with ``success = false``)."""
    return _dumps({"version": PROTOCOL_VERSION, "error": str(reason)})


# --- parsing answers (clients) ------------------------------------------------------


def parse_lookup_answer(text: str) -> LookupAnswer:
    """Hits and model entries of a ``~/lookup`` answer; MessageFormatError if malformed."""
    obj = _load_answer(text)
    rows = obj.get("hits")
    if not isinstance(rows, list):
        raise MessageFormatError("lookup answer has no 'hits' list")
    try:
        hits = [[_hit_from_json(h) for h in row] for row in rows]
    except (TypeError, KeyError, ValueError) as exc:
        raise MessageFormatError(f"lookup answer has a malformed hit: {exc!r}") from None
    models_obj = obj.get("models", {})
    if not isinstance(models_obj, dict):
        raise MessageFormatError("lookup answer 'models' must be an object keyed by model id")
    models = {int(k): model_from_json(v) for k, v in models_obj.items()}
    base = obj.get("base")
    if base is not None and not isinstance(base, str):
        raise MessageFormatError(f"lookup answer 'base' must be a string, got {shown(base)}")
    return LookupAnswer(hits, models, _catalogue_of(obj), base)


def parse_objects_answer(text: str) -> ObjectsAnswer:
    """The catalogue and object models of a ``~/lookup`` ``objects`` answer; MessageFormatError if malformed."""
    obj = _load_answer(text)
    catalogue = _catalogue_of(obj)
    if catalogue is None:
        raise MessageFormatError("lookup objects answer has no 'object_catalogue'")
    if "object_models" not in obj:
        return ObjectsAnswer(catalogue, None)
    models = {int(key): spec for key, spec in _object_models(obj).items()}
    if len(models) != catalogue.count:
        raise MessageFormatError(f"lookup objects answer carries {len(models)} object models, but its catalogue "
                                 f"counts {catalogue.count}")
    return ObjectsAnswer(catalogue, models)


def _catalogue_of(obj: dict[str, Any]) -> ObjectCatalogue | None:
    """The ``object_catalogue`` of an answer, None when it has none; MessageFormatError if malformed."""
    if "object_catalogue" not in obj:
        return None
    found = obj["object_catalogue"]
    count = found.get("count") if isinstance(found, dict) else None
    revision = found.get("revision") if isinstance(found, dict) else None
    if isinstance(count, bool) or not isinstance(count, int) or count < 0 or not isinstance(revision, str):
        raise MessageFormatError(f"answer: object_catalogue must hold an integer count >= 0 and a string "
                                 f"revision, got {shown(found)}")
    return ObjectCatalogue(count, revision)


def parse_faces_answer(text: str) -> list[ObjectSpec]:
    """The object models of a ``~/lookup`` ``faces`` answer, in its order; MessageFormatError if malformed."""
    obj = _load_answer(text)
    ids, models = obj.get("objects"), _object_models(obj)
    if not isinstance(ids, list):
        raise MessageFormatError("lookup faces answer has no 'objects' list")
    return [_answered(i, models) for i in ids]


def parse_circles_answer(text: str) -> list[list[ObjectSpec]]:
    """Per query row, the object models of a ``~/lookup`` ``circles`` answer; MessageFormatError if malformed."""
    obj = _load_answer(text)
    rows, models = obj.get("objects"), _object_models(obj)
    if not isinstance(rows, list) or not all(isinstance(row, list) for row in rows):
        raise MessageFormatError("lookup circles answer has no 'objects' list of lists")
    return [[_answered(i, models) for i in row] for row in rows]


def parse_add_answer(text: str) -> list[int]:
    """The new model ids of an ``~/add_model`` answer."""
    ids = _load_answer(text).get("model_ids")
    if not isinstance(ids, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in ids):
        raise MessageFormatError(f"add_model answer must hold a list of integer model_ids, got {ids!r}")
    return ids


def parse_remove_answer(text: str) -> int:
    """The removed model id of a ``~/remove_model`` answer."""
    removed = _load_answer(text).get("removed")
    if isinstance(removed, bool) or not isinstance(removed, int):
        raise MessageFormatError(f"remove_model answer must hold an integer 'removed', got {removed!r}")
    return removed


def parse_list_answer(text: str) -> list[dict[str, Any]]:
    """The model rows of a ``~/list_models`` answer (plain dicts, by id)."""
    models = _load_answer(text).get("models")
    if not isinstance(models, list) or not all(isinstance(m, dict) and "model_id" in m for m in models):
        raise MessageFormatError("list_models answer must hold a list of models with a model_id each")
    return models


# --- model entries ------------------------------------------------------------------


def model_to_json(model: Model) -> dict[str, Any]:
    """A stored entry as the protocol's ``MODEL`` object."""
    return {
        "model_id": model.model_id,
        "label": model.label,
        "units": model.units,
        "frame": model.frame,
        "conics": [np.asarray(c, dtype=float).tolist() for c in model.conics],
        "pairs": [[p.i, p.j, p.i1, p.i2, p.sigma1, p.sigma2] for p in model.pairs],
    }


def model_from_json(obj: Any) -> Model:
    """A :class:`Model` from the protocol's ``MODEL`` object; MessageFormatError if malformed."""
    try:
        conics = tuple(np.array(c, dtype=float).reshape(3, 3) for c in obj["conics"])
        pairs = tuple(PairInvariants(int(p[0]), int(p[1]), float(p[2]), float(p[3]), float(p[4]), float(p[5]))
                      for p in obj["pairs"])
        model = Model(label=str(obj["label"]), units=str(obj["units"]), frame=str(obj["frame"]),
                      conics=conics, pairs=pairs, model_id=int(obj["model_id"]))
    except (TypeError, KeyError, ValueError, IndexError) as exc:
        raise MessageFormatError(f"malformed model entry: {exc!r}") from None
    if not all(np.all(np.isfinite(c)) for c in conics):
        raise MessageFormatError(f"model {model.label!r} has a non-finite conic")
    return model


def _object_json(model_id: int, spec: ObjectSpec) -> dict[str, Any]:
    return {"model_id": int(model_id), **object_to_mapping(spec)}


def _object_models(obj: dict[str, Any]) -> dict[str, ObjectSpec]:
    models = obj.get("object_models")
    if not isinstance(models, dict):
        raise MessageFormatError("lookup answer 'object_models' must be an object keyed by model id")
    found = {}
    for key, mapping in models.items():
        if not isinstance(mapping, dict) or mapping.get("model_id") != _int_key(key):
            raise MessageFormatError(f"lookup answer: object_models[{key!r}] does not carry model_id {key}")
        entry = {k: v for k, v in mapping.items() if k != "model_id"}
        try:
            found[key] = parse_object(entry, f"lookup answer object_models[{key}]")
        except InvariantRecognitionError as exc:
            raise MessageFormatError(f"lookup answer: {exc}") from None
    return found


def _int_key(key: str) -> int | None:
    return int(key) if key.isdigit() else None


def _answered(model_id: Any, models: dict[str, ObjectSpec]) -> ObjectSpec:
    if isinstance(model_id, bool) or not isinstance(model_id, int) or str(model_id) not in models:
        raise MessageFormatError(f"lookup answer names object {shown(model_id)}, which it does not carry")
    return models[str(model_id)]


# --- the ROS service messages -------------------------------------------------------


def service_request(text: str) -> AddDiagnostics.Request:
    """An ``AddDiagnostics`` request carrying the JSON ``text`` in ``load_namespace``."""
    return AddDiagnostics.Request(load_namespace=text)


def service_response(response: AddDiagnostics.Response, success: bool, text: str) -> AddDiagnostics.Response:
    """Fill ``response`` with ``success`` and the JSON answer ``text``; returns it."""
    response.success = bool(success)
    response.message = text
    return response


def answer_of(response: AddDiagnostics.Response) -> str:
    """The JSON answer of a successful response; ModelBaseError with the reason if refused."""
    text = response.message
    if not response.success:
        try:
            reason = json.loads(text).get("error", text)
        except (ValueError, AttributeError):
            reason = text
        raise ModelBaseError(f"model base refused the request: {reason}")
    return text


# --- helpers ------------------------------------------------------------------------


def _dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)


def _plain(mapping: Mapping[str, Any]) -> Any:
    """A model-file mapping with numpy values turned into JSON ones."""
    return json.loads(json.dumps(mapping, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v)))


def _reject_constant(name: str) -> None:
    raise ValueError(f"{name} is not a JSON number")


def _load(text: Any, limit: int, what: str) -> dict[str, Any]:
    if not isinstance(text, str):
        raise MessageFormatError(f"{what} must be JSON text, got {type(text).__name__}")
    size = len(text.encode("utf-8", errors="replace"))
    if size > limit:
        raise MessageFormatError(f"{what} is {size} bytes, more than the limit of {limit}")
    try:
        obj = json.loads(text, parse_constant=_reject_constant)
    except (ValueError, RecursionError) as exc:
        raise MessageFormatError(f"{what} is not valid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise MessageFormatError(f"{what} must be a JSON object, got {type(obj).__name__}")
    version = obj.get("version")
    if isinstance(version, bool) or version != PROTOCOL_VERSION:
        raise MessageFormatError(f"{what} version must be {PROTOCOL_VERSION}, got {version!r}")
    return obj


def _load_request(text: Any, fields: set[str], obj: dict[str, Any] | None = None) -> dict[str, Any]:
    """The request object of ``text`` (or ``obj``, when already loaded from it), with only known ``fields``."""
    if obj is None:
        obj = _load(text, MAX_REQUEST_BYTES, "request")
    unknown = sorted(k for k in obj if k != "version" and k not in fields)
    if unknown:
        raise MessageFormatError(f"request has unknown field(s) {', '.join(unknown)}; known: {sorted(fields)}")
    return obj


def _load_answer(text: Any) -> dict[str, Any]:
    obj = _load(text, MAX_ANSWER_BYTES, "answer")
    if "error" in obj:
        raise ModelBaseError(f"model base refused the request: {obj['error']}")
    return obj


def _number(value: Any, where: str) -> float:
    try:
        finite = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    except OverflowError:  # an integer beyond float64
        finite = False
    if not finite:
        raise MessageFormatError(f"{where} must be a finite number, got {shown(value)}")
    return float(value)


def _query_rows(queries: list[Any]) -> np.ndarray:
    """The ``(n, 2)`` float64 rows of a lookup's ``queries``; MessageFormatError naming the first bad row."""
    # All rows checked at once when they are well formed (per value, the check below costs
    # ~0.25 ms for a frame's 170 rows), the first bad one found row by row otherwise.
    if all(type(row) is list and len(row) == 2 for row in queries) and \
            all(type(v) is float or type(v) is int for row in queries for v in row):
        try:
            rows = np.array(queries, dtype=float).reshape(-1, 2)
        except OverflowError:
            rows = None
        if rows is not None and np.isfinite(rows).all():
            return rows
    rows = np.empty((len(queries), 2), dtype=float)
    for n, row in enumerate(queries):
        if not isinstance(row, list) or len(row) != 2:
            raise MessageFormatError(f"lookup: queries[{n}] must be a list of two numbers, got {row!r}")
        rows[n] = [_number(v, f"lookup: queries[{n}]") for v in row]
    return rows


def _hit_to_json(hit: Hit) -> dict[str, Any]:
    return {"model_id": int(hit.model_id), "label": hit.label, "pair": [int(hit.pair[0]), int(hit.pair[1])],
            "swapped": hit.swapped, "distance": float(hit.distance)}


def _hit_from_json(obj: dict[str, Any]) -> Hit:
    swapped = obj["swapped"]
    if swapped is not None and not isinstance(swapped, bool):
        raise ValueError(f"swapped must be true, false or null, got {swapped!r}")
    return Hit(int(obj["model_id"]), str(obj["label"]), (int(obj["pair"][0]), int(obj["pair"][1])), swapped,
               float(obj["distance"]))


def _summary_to_json(summary: ModelSummary) -> dict[str, Any]:
    return {"model_id": summary.model_id, "label": summary.label, "units": summary.units, "frame": summary.frame,
            "conics": summary.conics, "pairs": summary.pairs, "created": summary.created,
            "source_file": summary.source_file, "source_image": summary.source_image, "tolerance": summary.tolerance,
            "kind": summary.kind, "points": summary.points, "faces": summary.faces,
            "missing_labels": list(summary.missing_labels)}
