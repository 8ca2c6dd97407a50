"""SQLite storage of model-base entries (one file, WAL journal).

Safety rules:

- A file that is not an SQLite database, fails ``PRAGMA quick_check``, is
  shorter than its header says, belongs to another program, or has a schema
  newer than :data:`~.schema.SCHEMA_VERSION` is refused with
  :class:`ModelBaseError` and never written to.
- Every write is one ``BEGIN IMMEDIATE`` transaction: it lands whole or not at
  all, and takes SQLite's single write lock, so several processes may read
  while one writes (WAL); a second writer waits up to ``timeout`` seconds and
  is then refused.
- ``writable=False`` opens the file read-only (SQLite ``mode=ro``): every
  write is refused, an older schema is refused rather than migrated.  A WAL
  reader needs the ``-shm`` index beside the file; in a folder this process
  cannot write (a read-only mount, a system install) no other process can
  be writing either, so the file is opened ``immutable`` instead, which
  needs neither ``-shm`` nor ``-wal``.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import sqlite3
import urllib.parse
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, ModelBaseError
from ..model_file import FRAMES
from ..objects.model_file import FaceSpec, ObjectSpec, checked_object
from ..shape.model_file import PointSetSpec
from ..shape.tracks import Basis
from . import schema
from .model import Model, PairInvariants, Provenance, pair_indices

__all__ = ["MAX_MODEL_ID", "ModelSummary", "ModelStore"]

_SQLITE_MAGIC = b"SQLite format 3\x00"
_HEADER_SIZE = 100
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


@dataclass(frozen=True)
class ModelSummary:
    """One row of :meth:`ModelStore.summaries`: an entry without its conics (or points, or faces).

    ``kind``: ``conics``, ``point_set`` or ``object``; ``points``: a point
    set's number of points (0 otherwise); ``faces``: an object's number of
    faces (0 otherwise; ``pairs`` is then its number of face pairs);
    ``missing_labels``: the plane labels an object's faces carry that no
    conic model of the base has (the object cannot be recognised until
    they are added).
    """

    model_id: int
    label: str
    units: str
    frame: str
    conics: int
    pairs: int
    created: str
    source_file: str | None
    source_image: str | None
    tolerance: str
    kind: str = "conics"
    points: int = 0
    faces: int = 0
    missing_labels: tuple[str, ...] = ()


#: Largest model id SQLite can store (a signed 64-bit integer).
MAX_MODEL_ID = 2**63 - 1


class ModelStore:
    """An open model-base file.  Use :meth:`open`; close with :meth:`close`.

    One object is not for concurrent use by several threads (its
    :class:`~.base.ModelBase` serialises calls); several objects, in one
    process or many, may share the file.
    """

    def __init__(self, conn: sqlite3.Connection, path: str, writable: bool, version: int) -> None:
        self._conn = conn
        self.path = path
        self.writable = writable
        self.schema_version = version

    # --- opening ---------------------------------------------------------------

    @classmethod
    def open(cls, path: str | os.PathLike[str], writable: bool = False, timeout: float = 5.0) -> ModelStore:
        """Open (``writable``: create or migrate if needed) the model base at ``path``.

        ``timeout``: seconds to wait for another process's write lock.
        """
        name = os.fspath(path)
        exists = os.path.exists(name)
        if not exists and not writable:
            raise ModelBaseError(f"{name}: model base does not exist (open it writable to create it)")
        if exists:
            _check_file(name)
        mode = "rwc" if writable else "ro"
        uri = f"file:{urllib.parse.quote(os.path.abspath(name))}?mode={mode}"
        if not writable and _unwritable_folder(name):
            uri += "&immutable=1"
        try:
            conn = sqlite3.connect(uri, uri=True, timeout=timeout, isolation_level=None, check_same_thread=False)
        except sqlite3.Error as exc:
            raise ModelBaseError(f"{name}: cannot open model base: {exc}") from None
        try:
            version = _prepare(conn, name, writable)
        except BaseException:
            conn.close()
            raise
        return cls(conn, name, writable, version)

    def close(self) -> None:
        """Close the file (further calls raise :class:`ModelBaseError`)."""
        self._conn.close()

    def data_version(self) -> int:
        """A number that changes whenever another connection commits a write."""
        return int(self._sql("PRAGMA data_version").fetchone()[0])

    # --- reading ---------------------------------------------------------------

    def count(self) -> int:
        """Number of stored models."""
        return int(self._sql("SELECT COUNT(*) FROM models").fetchone()[0])

    def summaries(self) -> list[ModelSummary]:
        """Every stored model, by id."""
        rows = self._sql(
            "SELECT m.id, m.label, m.units, m.frame,"
            " (SELECT COUNT(*) FROM conics c WHERE c.model_id = m.id),"
            " (SELECT COUNT(*) FROM pairs p WHERE p.model_id = m.id),"
            " m.created, m.source_file, m.source_image, m.tolerance, m.kind,"
            " (SELECT COUNT(*) FROM point_set_points q WHERE q.model_id = m.id),"
            " (SELECT COUNT(*) FROM object_faces f WHERE f.model_id = m.id) FROM models m ORDER BY m.id"
        ).fetchall()
        planes = {label for (label,) in self._sql("SELECT label FROM models WHERE kind = 'conics'")}
        face_labels: dict[int, list[str]] = {}
        for model_id, label in self._sql("SELECT model_id, label FROM object_faces WHERE label IS NOT NULL"
                                         " ORDER BY model_id, idx"):
            face_labels.setdefault(int(model_id), []).append(str(label))
        out = []
        for (model_id, label, units, frame, conics, pairs, created, source_file, source_image, tolerance, kind, points,
             faces) in rows:
            missing = tuple(dict.fromkeys(x for x in face_labels.get(int(model_id), []) if x not in planes))
            out.append(ModelSummary(model_id, label, units, frame, conics, faces * (faces - 1) // 2 if faces else pairs,
                                    created, source_file, source_image, tolerance, kind, points, faces, missing))
        return out

    def conic_labels(self, labels: Sequence[str]) -> set[str]:
        """The ones of ``labels`` that name a stored conic model."""
        found: set[str] = set()
        wanted = list(dict.fromkeys(labels))
        for start in range(0, len(wanted), 500):  # SQLite's limit on bound parameters is far above 500
            chunk = wanted[start:start + 500]
            marks = ", ".join("?" * len(chunk))
            found.update(str(x) for (x,) in self._sql(
                f"SELECT label FROM models WHERE kind = 'conics' AND label IN ({marks})", tuple(chunk)))
        return found

    def labels(self) -> dict[str, int]:
        """Label to id of every stored model."""
        return {str(label): int(model_id) for model_id, label in self._sql("SELECT id, label FROM models")}

    def resolve(self, key: int | str) -> int:
        """The id of the model with id or label ``key``."""
        if isinstance(key, bool) or not isinstance(key, (int, str)):
            raise InputError(f"a model is named by its id (int) or label (str), got {key!r}")
        column = "id" if isinstance(key, int) else "label"
        if isinstance(key, int) and not 0 <= key <= MAX_MODEL_ID:
            raise ModelBaseError(f"{self.path}: no model with id {key!r} (ids are integers from 1 to {MAX_MODEL_ID})")
        row = self._sql(f"SELECT id FROM models WHERE {column} = ?", (key,)).fetchone()
        if row is None:
            raise ModelBaseError(f"{self.path}: no model with {column} {key!r}")
        return int(row[0])

    def kind(self, key: int | str) -> str:
        """``conics``, ``point_set`` or ``object``: the kind of the model with id or label ``key``."""
        return str(self._sql("SELECT kind FROM models WHERE id = ?", (self.resolve(key),)).fetchone()[0])

    def get(self, key: int | str) -> Model:
        """The stored conic model with id or label ``key``."""
        model_id = self.resolve(key)
        model = next(self._read(" WHERE m.id = ?", (model_id,)), None)
        if model is None:
            raise ModelBaseError(f"{self.path}: model {key!r} is {_KIND_NAMES[self.kind(model_id)]}, not a conic model")
        return model

    def read_all(self) -> list[Model]:
        """Every stored conic model, by id."""
        return list(self._read("", ()))

    def get_point_set(self, key: int | str) -> tuple[int, PointSetSpec]:
        """``(model_id, spec)`` of the stored point-set model with id or label ``key``."""
        model_id = self.resolve(key)
        found = self._read_point_sets(" WHERE m.id = ?", (model_id,))
        if not found:
            raise ModelBaseError(f"{self.path}: model {key!r} is {_KIND_NAMES[self.kind(model_id)]}, not a point-set model")
        return found[0]

    def read_point_sets(self) -> list[tuple[int, PointSetSpec]]:
        """``(model_id, spec)`` of every stored point-set model, by id."""
        return self._read_point_sets("", ())

    def get_object(self, key: int | str) -> tuple[int, ObjectSpec]:
        """``(model_id, spec)`` of the stored 3-D object model with id or label ``key``."""
        model_id = self.resolve(key)
        found = self._read_objects(" WHERE m.id = ?", (model_id,))
        if not found:
            raise ModelBaseError(f"{self.path}: model {key!r} is {_KIND_NAMES[self.kind(model_id)]}, not an object model")
        return found[0]

    def read_objects(self) -> list[tuple[int, ObjectSpec]]:
        """``(model_id, spec)`` of every stored 3-D object model, by id."""
        return self._read_objects("", ())

    def iter_pairs(self) -> Iterator[tuple[int, str, list[PairInvariants]]]:
        """``(model_id, label, pairs)`` of every model, by id (what the index needs)."""
        labels = dict(self._sql("SELECT id, label FROM models").fetchall())
        rows = self._sql("SELECT model_id, i, j, i1, i2, sigma1, sigma2 FROM pairs ORDER BY model_id, i, j")
        current: int | None = None
        pairs: list[PairInvariants] = []
        for model_id, i, j, i1, i2, s1, s2 in rows:
            if model_id != current:
                if current is not None:
                    yield current, labels[current], pairs
                current, pairs = model_id, []
            pairs.append(PairInvariants(i, j, i1, i2, s1, s2))
        if current is not None:
            yield current, labels[current], pairs

    # --- writing ---------------------------------------------------------------

    def insert(self, models: Sequence[Model | PointSetSpec | ObjectSpec], replace: bool = False) -> list[Model | int]:
        """Store conic ``Model`` records, point-set specs and object specs in one transaction.

        Returns each conic model with its new id, and each point set's or
        object's new id.  A label already stored is refused unless
        ``replace``, which deletes the old entry (its id is not reused) in
        the same transaction; a label repeated within ``models`` is always
        refused.  An object is checked as its file would be
        (:class:`~invariant_recognition.errors.ModelFileError`).
        """
        models = [checked_object(m) if isinstance(m, ObjectSpec) else m for m in models]
        for model in models:
            if not isinstance(model, (PointSetSpec, ObjectSpec)):
                _check_model(model)
        labels = [m.label for m in models]
        if len(set(labels)) != len(labels):
            dup = sorted({x for x in labels if labels.count(x) > 1})
            raise ModelBaseError(f"{self.path}: label(s) {', '.join(map(repr, dup))} given more than once")
        with self._write() as conn:
            stored: list[Model | int] = []
            for model in models:
                old = conn.execute("SELECT id FROM models WHERE label = ?", (model.label,)).fetchone()
                if old is not None:
                    if not replace:
                        raise ModelBaseError(f"{self.path}: a model labelled {model.label!r} exists (id {old[0]}); remove it or replace it")
                    self._delete(conn, int(old[0]))
                if isinstance(model, PointSetSpec):
                    stored.append(self._insert_point_set(conn, model))
                    continue
                if isinstance(model, ObjectSpec):
                    stored.append(self._insert_object(conn, model))
                    continue
                model_id = self._insert_model(conn, model)
                self._insert_conics(conn, model_id, model)
                self._insert_pairs(conn, model_id, model)
                stored.append(model.with_id(model_id))
        return stored

    def delete(self, key: int | str) -> int:
        """Delete the model with id or label ``key``; returns its id."""
        return self.delete_many([key])[0]

    def delete_many(self, keys: Sequence[int | str]) -> list[int]:
        """Delete the models with ids or labels ``keys`` in one transaction (all or none)."""
        with self._write() as conn:
            ids = [self.resolve(key) for key in keys]
            for model_id in dict.fromkeys(ids):
                self._delete(conn, model_id)
        return ids

    # --- internals -------------------------------------------------------------

    def _sql(self, statement: str, args: tuple = ()) -> sqlite3.Cursor:
        try:
            return self._conn.execute(statement, args)
        except sqlite3.ProgrammingError as exc:
            raise ModelBaseError(f"{self.path}: model base is closed ({exc})") from None
        except sqlite3.DatabaseError as exc:
            raise ModelBaseError(f"{self.path}: cannot read model base: {exc}") from None

    def _write(self) -> _Transaction:
        if not self.writable:
            raise ModelBaseError(f"{self.path}: model base is open read-only; writes are refused")
        return _Transaction(self._conn, self.path)

    @staticmethod
    def _delete(conn: sqlite3.Connection, model_id: int) -> None:
        conn.execute("DELETE FROM object_tolerances WHERE model_id = ?", (model_id,))
        conn.execute("DELETE FROM object_faces WHERE model_id = ?", (model_id,))
        conn.execute("DELETE FROM point_set_points WHERE model_id = ?", (model_id,))
        conn.execute("DELETE FROM point_sets WHERE model_id = ?", (model_id,))
        conn.execute("DELETE FROM pairs WHERE model_id = ?", (model_id,))
        conn.execute("DELETE FROM conics WHERE model_id = ?", (model_id,))
        conn.execute("DELETE FROM models WHERE id = ?", (model_id,))

    @staticmethod
    def _insert_model(conn: sqlite3.Connection, model: Model) -> int:
        p = model.provenance
        cur = conn.execute(
            "INSERT INTO models (label, units, frame, source_file, source_image, created, tolerance)"
            " VALUES (?, ?, ?, ?, ?, ?, ?)",
            (model.label, model.units, model.frame, p.file, p.image, p.created, p.tolerance),
        )
        assert cur.lastrowid is not None  # sqlite3 sets it after every INSERT
        return int(cur.lastrowid)

    @staticmethod
    def _insert_conics(conn: sqlite3.Connection, model_id: int, model: Model) -> None:
        conn.executemany(
            "INSERT INTO conics (model_id, idx, c00, c01, c02, c11, c12, c22) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            [(model_id, k, *(float(c[r, s]) for r, s in _UPPER)) for k, c in enumerate(model.conics)],
        )

    @staticmethod
    def _insert_pairs(conn: sqlite3.Connection, model_id: int, model: Model) -> None:
        conn.executemany(
            "INSERT INTO pairs (model_id, i, j, i1, i2, s1, s2, sigma1, sigma2) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [(model_id, p.i, p.j, p.i1, p.i2, p.s1, p.s2, p.sigma1, p.sigma2) for p in model.pairs],
        )

    @staticmethod
    def _insert_point_set(conn: sqlite3.Connection, spec: PointSetSpec) -> int:
        created = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
        cur = conn.execute(
            "INSERT INTO models (label, units, frame, source_file, source_image, created, tolerance, kind)"
            " VALUES (?, ?, 'image', ?, NULL, ?, 'none', 'point_set')", (spec.label, spec.units, spec.source, created))
        assert cur.lastrowid is not None  # sqlite3 sets it after every INSERT
        model_id = int(cur.lastrowid)
        residual = None if math.isnan(spec.residual_px) else float(spec.residual_px)
        conn.execute(
            "INSERT INTO point_sets (model_id, projection, origin, bi, bj, bk, b11, b12, b13, b22, b23, b33,"
            " residual_px, views) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (model_id, spec.projection, *(int(v) for v in spec.basis), *(float(spec.B[r, c]) for r, c in _UPPER),
             residual, int(spec.views)))
        conn.executemany(
            "INSERT INTO point_set_points (model_id, idx, track_point, b1, b2, b3) VALUES (?, ?, ?, ?, ?, ?)",
            [(model_id, k, int(t), *(float(v) for v in row)) for k, (t, row) in enumerate(zip(spec.track_points, spec.b))])
        return model_id

    @staticmethod
    def _insert_object(conn: sqlite3.Connection, spec: ObjectSpec) -> int:
        created = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
        tol = spec.tolerances
        summary = f"angle_deg:{tol['angle_deg']:g},radius_ratio:{tol['radius_ratio']:g}"
        cur = conn.execute(
            "INSERT INTO models (label, units, frame, source_file, source_image, created, tolerance, kind)"
            " VALUES (?, ?, 'plane', ?, NULL, ?, ?, 'object')", (spec.label, spec.units, spec.source, created, summary))
        assert cur.lastrowid is not None  # sqlite3 sets it after every INSERT
        model_id = int(cur.lastrowid)
        conn.executemany(
            "INSERT INTO object_faces (model_id, idx, name, label, circle_radius, r00, r01, r02, r10, r11, r12,"
            " r20, r21, r22, px, py, pz) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [(model_id, k, f.name, f.label, None if f.circle_radius is None else float(f.circle_radius),
              *(float(v) for v in np.asarray(f.rotation, dtype=float).reshape(9)),
              *(float(v) for v in np.asarray(f.position, dtype=float).reshape(3))) for k, f in enumerate(spec.faces)])
        conn.executemany("INSERT INTO object_tolerances (model_id, name, tolerance) VALUES (?, ?, ?)",
                         [(model_id, name, float(value)) for name, value in spec.tolerances.items()])
        return model_id

    def _read(self, where: str, args: tuple) -> Iterator[Model]:
        rows = self._sql(
            "SELECT m.id, m.label, m.units, m.frame, m.source_file, m.source_image, m.created, m.tolerance"
            f" FROM models m{where or ' WHERE 1'} AND m.kind = 'conics' ORDER BY m.id", args
        ).fetchall()
        for model_id, label, units, frame, file, image, created, tolerance in rows:
            conics = []
            for values in self._sql(
                "SELECT c00, c01, c02, c11, c12, c22 FROM conics WHERE model_id = ? ORDER BY idx", (model_id,)
            ):
                mat = np.empty((3, 3))
                for (r, s), v in zip(_UPPER, values):
                    mat[r, s] = mat[s, r] = v
                conics.append(mat)
            pairs = [
                PairInvariants(*row)
                for row in self._sql(
                    "SELECT i, j, i1, i2, sigma1, sigma2 FROM pairs WHERE model_id = ? ORDER BY i, j", (model_id,)
                )
            ]
            yield Model(label, units, frame, tuple(conics), tuple(pairs),
                        Provenance(file, image, created, tolerance), model_id)


    def _read_point_sets(self, where: str, args: tuple) -> list[tuple[int, PointSetSpec]]:
        rows = self._sql(
            "SELECT m.id, m.label, m.units, m.source_file, p.projection, p.origin, p.bi, p.bj, p.bk,"
            " p.b11, p.b12, p.b13, p.b22, p.b23, p.b33, p.residual_px, p.views"
            f" FROM models m JOIN point_sets p ON p.model_id = m.id{where} ORDER BY m.id", args).fetchall()
        found = []
        for model_id, label, units, source, projection, o, i, j, k, *rest in rows:
            upper, residual, views = rest[:6], rest[6], rest[7]
            B = np.empty((3, 3))
            for (r, c), v in zip(_UPPER, upper):
                B[r, c] = B[c, r] = v
            points = self._sql("SELECT track_point, b1, b2, b3 FROM point_set_points WHERE model_id = ? ORDER BY idx",
                               (model_id,)).fetchall()
            track = np.array([p[0] for p in points], dtype=np.int64)
            b = np.array([p[1:] for p in points], dtype=np.float64).reshape(-1, 3)
            found.append((int(model_id), PointSetSpec(label, units, projection, Basis(o, i, j, k), B, b, track,
                                                      math.nan if residual is None else float(residual), int(views),
                                                      source)))
        return found


    def _read_objects(self, where: str, args: tuple) -> list[tuple[int, ObjectSpec]]:
        rows = self._sql(f"SELECT m.id, m.label, m.units, m.source_file FROM models m{where or ' WHERE 1'}"
                         " AND m.kind = 'object' ORDER BY m.id", args).fetchall()
        found = []
        for model_id, label, units, source in rows:
            faces = []
            for name, face_label, radius, *numbers in self._sql(
                "SELECT name, label, circle_radius, r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz"
                " FROM object_faces WHERE model_id = ? ORDER BY idx", (model_id,)
            ):
                rotation = np.array(numbers[:9], dtype=np.float64).reshape(3, 3)
                position = np.array(numbers[9:], dtype=np.float64)
                rotation.setflags(write=False)
                position.setflags(write=False)
                faces.append(FaceSpec(name, rotation, position, face_label, None if radius is None else float(radius)))
            tolerances = {str(n): float(v) for n, v in self._sql(
                "SELECT name, tolerance FROM object_tolerances WHERE model_id = ?", (model_id,))}
            found.append((int(model_id), ObjectSpec(label, units, tuple(faces), tolerances, source)))
        return found


class _Transaction:
    """``with`` block around ``BEGIN IMMEDIATE ... COMMIT`` (ROLLBACK on any exception)."""

    def __init__(self, conn: sqlite3.Connection, path: str) -> None:
        self._conn = conn
        self._path = path

    def __enter__(self) -> sqlite3.Connection:
        try:
            self._conn.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as exc:
            raise ModelBaseError(f"{self._path}: cannot start a write (another writer holds the lock?): {exc}") from None
        except sqlite3.ProgrammingError as exc:
            raise ModelBaseError(f"{self._path}: model base is closed ({exc})") from None
        return self._conn

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            try:
                self._conn.execute("COMMIT")
                return
            except sqlite3.Error as exc:
                self._conn.execute("ROLLBACK")
                raise ModelBaseError(f"{self._path}: write failed and was rolled back: {exc}") from None
        self._conn.execute("ROLLBACK")
        if isinstance(value, sqlite3.Error):
            raise ModelBaseError(f"{self._path}: write failed and was rolled back: {value}") from None
        return


_KIND_NAMES = {"conics": "a conic model", "point_set": "a point-set model", "object": "an object model"}


def _check_file(name: str) -> None:
    """Refuse, without touching it, a file that cannot be a sound SQLite database."""
    try:
        size = os.path.getsize(name)
        with open(name, "rb") as stream:
            header = stream.read(_HEADER_SIZE)
    except OSError as exc:
        raise ModelBaseError(f"{name}: cannot read model base: {exc.strerror or exc}") from None
    if size == 0:
        return  # an empty file is an empty database to SQLite
    if not header.startswith(_SQLITE_MAGIC):
        raise ModelBaseError(f"{name}: not a model base (not an SQLite database file)")
    if len(header) < _HEADER_SIZE:
        raise ModelBaseError(f"{name}: model base is truncated ({size} bytes, shorter than the SQLite header)")
    page_size = int.from_bytes(header[16:18], "big")
    page_size = 65536 if page_size == 1 else page_size
    pages = int.from_bytes(header[28:32], "big")
    header_valid = header[24:28] == header[92:96]
    wal = f"{name}-wal"
    if header_valid and pages and not (os.path.exists(wal) and os.path.getsize(wal) > 0) and size < pages * page_size:
        raise ModelBaseError(f"{name}: model base is truncated ({size} bytes, its header says {pages * page_size})")


def _unwritable_folder(name: str) -> bool:
    """True when this process cannot create files beside ``name`` and no ``-wal`` journal waits there.

    A ``-wal`` left by a writer that stopped uncleanly holds committed
    writes that ``immutable`` would not read: then the file is opened as
    usual (SQLite reads the journal when its ``-shm`` is there too).
    """
    folder = os.path.dirname(os.path.abspath(name))
    return not os.access(folder, os.W_OK) and not os.path.exists(f"{name}-wal")


def _prepare(conn: sqlite3.Connection, name: str, writable: bool) -> int:
    """Check integrity, ownership and schema version; create or migrate if writable."""
    try:
        check = conn.execute("PRAGMA quick_check").fetchone()[0]
        if check != "ok":
            raise ModelBaseError(f"{name}: model base is corrupt (quick_check: {check})")
        app_id = conn.execute("PRAGMA application_id").fetchone()[0]
        tables = conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()[0]
        if app_id != schema.APPLICATION_ID and (app_id != 0 or tables):
            raise ModelBaseError(f"{name}: not a model base (SQLite application_id {app_id:#x}, {tables} schema objects)")
        version = schema.stored_version(conn)
        if version > schema.SCHEMA_VERSION:
            raise ModelBaseError(
                f"{name}: model base has schema version {version}, newer than this software reads"
                f" ({schema.SCHEMA_VERSION}); refusing to open it"
            )
        if version < schema.SCHEMA_VERSION:
            if not writable:
                what = "is empty" if version == 0 else f"has the older schema version {version}"
                raise ModelBaseError(f"{name}: model base {what}; open it writable to create or migrate it")
            conn.execute("PRAGMA journal_mode = WAL")
            with _Transaction(conn, name) as tx:
                # Another writer may have migrated meanwhile: read the version again.
                version = schema.stored_version(tx)
                if version > schema.SCHEMA_VERSION:
                    raise ModelBaseError(f"{name}: model base has schema version {version}, newer than this software reads")
                schema.migrate(tx, version)
            version = schema.SCHEMA_VERSION
        if writable:
            conn.execute("PRAGMA journal_mode = WAL")  # persistent; a no-op when already set
        conn.execute("PRAGMA foreign_keys = ON")
        return version
    except sqlite3.DatabaseError as exc:
        raise ModelBaseError(f"{name}: not a usable model base ({exc})") from None
    except KeyError as exc:
        raise ModelBaseError(f"{name}: no migration from schema version {exc.args[0]}") from None


def _check_model(model: Model) -> None:
    """Refuse a hand-built :class:`Model` whose parts do not agree."""
    if not isinstance(model, Model):
        raise InputError(f"the model base stores Model records, got {type(model).__name__}")
    if model.frame not in FRAMES:
        raise InputError(f"model {model.label!r}: frame must be one of {', '.join(FRAMES)}, got {model.frame!r}")
    expected = pair_indices(len(model.conics))
    if len(model.conics) < 2 or [(p.i, p.j) for p in model.pairs] != expected:
        raise InputError(f"model {model.label!r}: needs one PairInvariants per conic pair {expected}, got "
                         f"{[(p.i, p.j) for p in model.pairs]}")
    for p in model.pairs:
        values = (p.i1, p.i2, p.sigma1, p.sigma2)
        if not all(np.isfinite(values)) or p.sigma1 <= 0 or p.sigma2 <= 0:
            raise InputError(f"model {model.label!r}: pair ({p.i}, {p.j}) needs finite invariants and positive tolerances, got {values}")
    for k, conic in enumerate(model.conics):
        if np.shape(conic) != (3, 3) or not np.all(np.isfinite(conic)):
            raise InputError(f"model {model.label!r}: conic {k} must be a finite 3x3 matrix")
