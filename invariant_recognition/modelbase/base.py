"""The model base: an SQLite store with an in-memory invariant hash index.

This is the one object the recognizer and the model-base node talk to::

    with ModelBase.open("models.sqlite") as base:            # read-only
        hits = base.lookup([[i1, i2], ...], kind="I", max_distance=3.0)

    with ModelBase.open("models.sqlite", writable=True) as base:
        model_id = base.add(load_model_file("tape.yaml"))    # ModelSpec or Model
        base.add_object(load_object_file("wedge.yaml"))      # a 3-D object (ObjectSpec)

3-D objects are found by the plane labels on their faces
(:meth:`ModelBase.objects_with_faces`) or by the Euclidean invariants of
two circles (:meth:`ModelBase.circle_objects`), see :mod:`.objects`.

The index is built from the store when the base is opened and kept in step
with every write made through this object.  Writes made by another process
become visible after :meth:`ModelBase.refresh`.  One object may be shared by
threads (calls are serialised by a lock).

Entries read by id (:meth:`ModelBase.get`) are kept, at most
:data:`ENTRY_CACHE_SIZE` of them, the least recently read dropped first:
recognition asks for the entries of the models its lookups hit, frame after
frame.  An id is never reused, so the entry of an id never changes; a kept
entry is dropped when its model is removed or replaced through this object,
and all are dropped when :meth:`ModelBase.refresh` reads another process's
writes (until then the index, too, answers as before them).  Their conic
matrices are read-only, as the entries are shared.
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from collections.abc import Iterable, Sequence

import numpy as np

from ..errors import InputError
from ..model_file import ModelSpec
from ..objects.model_file import ObjectSpec, checked_object
from ..shape.model_file import PointSetSpec
from .index import DEFAULT_REACH, Hit, HitColumns, IndexStats, InvariantIndex
from .model import Model, model_from_spec
from .objects import ObjectIndex
from .store import ModelStore, ModelSummary

__all__ = ["ENTRY_CACHE_SIZE", "ModelBase"]

#: Entries :meth:`ModelBase.get` keeps (see the module docstring).
ENTRY_CACHE_SIZE = 4096


class ModelBase:
    """Models stored in one SQLite file, indexed by their pair invariants.

    Open with :meth:`open`.  ``reach`` (standard deviations) is the largest
    ``max_distance`` lookups may use; it sets the index cell sizes.
    """

    def __init__(self, store: ModelStore, reach: float = DEFAULT_REACH) -> None:
        self._store = store
        self._lock = threading.RLock()
        self._index = InvariantIndex(reach)
        self._objects = ObjectIndex()
        self._ids: dict[str, int] = {}
        self._entries: OrderedDict[int, Model] = OrderedDict()
        self._seen = -1
        self._reload()

    @classmethod
    def open(cls, path: str | os.PathLike[str], writable: bool = False, *, reach: float = DEFAULT_REACH,
             timeout: float = 5.0) -> ModelBase:
        """Open the model base at ``path`` (``writable``: create or migrate it if needed).

        ``timeout``: seconds a write waits for another process's write lock.
        Raises :class:`~invariant_recognition.errors.ModelBaseError` for a
        missing (read-only), corrupt, foreign or newer-schema file.
        """
        store = ModelStore.open(path, writable=writable, timeout=timeout)
        try:
            return cls(store, reach)
        except BaseException:
            store.close()
            raise

    # --- properties and context manager -----------------------------------------

    @property
    def path(self) -> str:
        """Path of the SQLite file."""
        return self._store.path

    @property
    def writable(self) -> bool:
        """False when opened read-only (writes are refused)."""
        return self._store.writable

    @property
    def schema_version(self) -> int:
        """Schema version of the file."""
        return self._store.schema_version

    @property
    def reach(self) -> float:
        """Largest ``max_distance`` a lookup may ask for (standard deviations)."""
        return self._index.reach

    def __len__(self) -> int:
        """Number of models (of every kind)."""
        return len(self._ids)

    def __enter__(self) -> ModelBase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the file; the object is unusable afterwards."""
        with self._lock:
            self._store.close()

    # --- reading ----------------------------------------------------------------

    def summaries(self) -> list[ModelSummary]:
        """A summary of every model, by id."""
        with self._lock:
            return self._store.summaries()

    def get(self, key: int | str) -> Model:
        """The model with id (int) or label (str) ``key``, conics and pairs included.

        An entry read by id is kept for the next reads of that id (see the module docstring).
        """
        with self._lock:
            if not isinstance(key, int) or isinstance(key, bool):
                return self._store.get(key)
            model = self._entries.get(key)
            if model is not None:
                self._entries.move_to_end(key)
                return model
            model = self._store.get(key)
            for conic in model.conics:
                conic.flags.writeable = False
            self._entries[key] = model
            if len(self._entries) > ENTRY_CACHE_SIZE:
                self._entries.popitem(last=False)
            return model

    def kind(self, key: int | str) -> str:
        """``conics``, ``point_set`` or ``object``: the kind of the model with id or label ``key``."""
        with self._lock:
            return self._store.kind(key)

    def get_point_set(self, key: int | str) -> tuple[int, PointSetSpec]:
        """``(model_id, spec)`` of the point-set model with id (int) or label (str) ``key``."""
        with self._lock:
            return self._store.get_point_set(key)

    def point_sets(self) -> list[tuple[int, PointSetSpec]]:
        """``(model_id, spec)`` of every point-set model, by id."""
        with self._lock:
            return self._store.read_point_sets()

    def get_object(self, key: int | str) -> tuple[int, ObjectSpec]:
        """``(model_id, spec)`` of the 3-D object model with id (int) or label (str) ``key``."""
        with self._lock:
            return self._store.get_object(key)

    def objects(self) -> list[tuple[int, ObjectSpec]]:
        """``(model_id, spec)`` of every 3-D object model, by id."""
        with self._lock:
            return self._store.read_objects()

    def has_objects(self) -> bool:
        """True when the base holds any 3-D object model."""
        with self._lock:
            return len(self._objects) > 0

    def objects_with_faces(self, labels: Sequence[str]) -> list[ObjectSpec]:
        """The object models having a face that carries any of the plane labels ``labels``, by id, each once.

        A dict lookup per label: the cost does not grow with the base.
        """
        return [spec for _, spec in self.object_entries_with_faces(labels)]

    def object_entries_with_faces(self, labels: Sequence[str]) -> list[tuple[int, ObjectSpec]]:
        """:meth:`objects_with_faces` as ``(model_id, spec)``."""
        with self._lock:
            return self._objects.with_faces(labels)

    def missing_face_labels(self, spec: ObjectSpec) -> tuple[str, ...]:
        """The plane labels on ``spec``'s faces that no conic model of the base has, in face order."""
        with self._lock:
            present = self._store.conic_labels(spec.face_labels)
        return tuple(label for label in spec.face_labels if label not in present)

    def circle_objects(self, rows: np.ndarray | Sequence[Sequence[float]]) -> list[list[ObjectSpec]]:
        """Per row of ``rows`` ``(n, 2)`` ``[angle_deg, radius_ratio]`` measured from two image circles,
        the object models with two circle faces whose invariants are within the object's tolerances.

        ``angle_deg``: the angle between the circles' planes, degrees in
        [0, 90]; ``radius_ratio``: the first circle's radius over the
        distance between the centres (radii taken equal).  A pair of faces
        whose radii differ matches on the angle alone (see
        :mod:`.objects`).  Each list is by model id, each object once; a
        hash probe per row and tolerance level, whatever the size of the base.
        """
        return [[spec for _, spec in row] for row in self.circle_object_entries(rows)]

    def circle_object_entries(self, rows: np.ndarray | Sequence[Sequence[float]]) -> list[list[tuple[int, ObjectSpec]]]:
        """:meth:`circle_objects` as ``(model_id, spec)``."""
        with self._lock:
            return self._objects.circle_matches(rows)

    def lookup(self, invariants: np.ndarray | Sequence[Sequence[float]], kind: str = "I",
               max_distance: float = DEFAULT_REACH, max_hits: int | None = None) -> list[list[Hit]]:
        """Model pairs near each query row, one list of :class:`Hit` per row, nearest first.

        ``invariants``: ``(n, 2)``; ``kind="I"`` for ordered ``(I1, I2)``
        rows (hits say whether the query's conics are the model pair
        swapped), ``kind="S"`` for order-free ``(S1, S2)`` rows.
        ``max_distance``: in units of each model's tolerance (``<= reach``).
        ``max_hits``: keep only the nearest that many per row (None: all);
        the same lists cut short, without building the rest.  The first
        lookup after a write lays the index out afresh (see
        :mod:`.index`).
        """
        with self._lock:
            return self._index.lookup(invariants, kind, max_distance, max_hits)

    def lookup_columns(self, invariants: np.ndarray | Sequence[Sequence[float]], kind: str = "I",
                       max_distance: float = DEFAULT_REACH, max_hits: int | None = None) -> HitColumns:
        """:meth:`lookup`'s hits as columns (:class:`~.index.HitColumns`: the same hits in the same order,
        without a record per hit)."""
        with self._lock:
            return self._index.lookup_columns(invariants, kind, max_distance, max_hits)

    def index_stats(self) -> IndexStats:
        """Counts describing the in-memory index."""
        with self._lock:
            return self._index.stats()

    def refresh(self) -> bool:
        """Rebuild the index if another connection wrote since; True when it did."""
        with self._lock:
            if self._store.data_version() == self._seen:
                return False
            self._reload()
            return True

    # --- writing ----------------------------------------------------------------

    def add(self, model: Model | ModelSpec | PointSetSpec | ObjectSpec, *, replace: bool = False) -> int:
        """Store one model (a :class:`Model`, a :class:`ModelSpec` with default tolerances, a point set or a
        3-D object).

        Returns its id.  A label already present is refused unless ``replace``.
        """
        return self.add_many([model], replace=replace)[0]

    def add_object(self, spec: ObjectSpec, *, replace: bool = False) -> int:
        """Store one 3-D object model; returns its id.

        Checked as its file would be (a ModelFileError names the field).
        Its face labels need not be in the base yet (the summaries list the
        missing ones).
        """
        if not isinstance(spec, ObjectSpec):
            raise InputError(f"add_object takes an ObjectSpec, got {type(spec).__name__}")
        return self.add_many([spec], replace=replace)[0]

    def add_many(self, models: Iterable[Model | ModelSpec | PointSetSpec | ObjectSpec], *,
                 replace: bool = False) -> list[int]:
        """Store several models in one transaction (all or none); returns their ids."""
        records = [_as_model(m) for m in models]
        with self._lock:
            stored = self._store.insert(records, replace=replace)
            ids = []
            for record, model in zip(records, stored):
                old = self._ids.pop(record.label, None)
                if old is not None:
                    self._entries.pop(old, None)
                    self._index.discard(old)
                    self._objects.discard(old)
                if isinstance(model, Model):
                    self._index.insert(model.stored_id, model.label, model.pairs)
                    ids.append(model.stored_id)
                else:
                    ids.append(model)
                    if isinstance(record, ObjectSpec):
                        self._objects.insert(model, record)
                self._ids[record.label] = ids[-1]
            self._seen = self._store.data_version()
        return ids

    def remove(self, key: int | str) -> int:
        """Delete the model with id or label ``key``; returns its id."""
        return self.remove_many([key])[0]

    def remove_many(self, keys: Iterable[int | str]) -> list[int]:
        """Delete several models (by id or label) in one transaction (all or none)."""
        with self._lock:
            ids = self._store.delete_many(list(keys))
            gone = set(ids)
            for model_id in gone:
                self._entries.pop(model_id, None)
                self._index.discard(model_id)
                self._objects.discard(model_id)
            self._ids = {label: i for label, i in self._ids.items() if i not in gone}
            self._seen = self._store.data_version()
        return ids

    def _reload(self) -> None:
        self._seen = self._store.data_version()
        self._entries.clear()
        self._index.clear()
        self._objects.clear()
        for model_id, label, pairs in self._store.iter_pairs():
            self._index.insert(model_id, label, pairs)
        for model_id, spec in self._store.read_objects():
            self._objects.insert(model_id, spec)
        self._ids = self._store.labels()


def _as_model(model: Model | ModelSpec | PointSetSpec | ObjectSpec) -> Model | PointSetSpec | ObjectSpec:
    if isinstance(model, (Model, PointSetSpec)):
        return model
    if isinstance(model, ObjectSpec):
        return checked_object(model)
    if isinstance(model, ModelSpec):
        return model_from_spec(model)
    raise InputError(f"add takes a Model, a ModelSpec, a PointSetSpec or an ObjectSpec, got {type(model).__name__}")
