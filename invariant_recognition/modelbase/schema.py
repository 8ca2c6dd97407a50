"""The model base's SQLite schema and its migrations.

A model-base file is an SQLite database with ``PRAGMA application_id`` set
to :data:`APPLICATION_ID` (so another program's database is recognised and
refused) and a ``schema_version`` table holding one row per applied schema
version; the current version is the largest.

Schema v1 (lengths in the model's ``units``; conics are symmetric 3x3
matrices stored by their upper triangle ``c00 c01 c02 c11 c12 c22``):

- ``models(id, label UNIQUE, units, frame, source_file, source_image,
  created, tolerance)``
- ``conics(model_id, idx, c00, c01, c02, c11, c12, c22)``
- ``pairs(model_id, i, j, i1, i2, s1, s2, sigma1, sigma2)`` — pair
  invariants ``I1 = Tr(Ci^-1 Cj)``, ``I2 = Tr(Cj^-1 Ci)`` (``det C = 1``),
  ``S1 = I1 + I2``, ``S2 = I1 I2``, one-sigma tolerances on ``I1``, ``I2``.

Schema v2 adds point-set models (Weinshall's invariant shape of a 3-D
point set; ``B`` stored by its upper triangle ``b11 b12 b13 b22 b23 b33``):

- ``models.kind``: ``conics`` (every v1 model) or ``point_set``;
- ``point_sets(model_id, projection, origin, bi, bj, bk, b11, b12, b13,
  b22, b23, b33, residual_px, views)`` — the basis (indices into the
  model's points) and its inverse Gramian;
- ``point_set_points(model_id, idx, track_point, b1, b2, b3)`` — every
  point's affine coordinates in the basis and its index in the tracks it
  was learned from.

Schema v3 adds 3-D object models (planes rigidly joined, Forsyth et al.
§V; lengths in the model's ``units``):

- ``models.kind`` may also be ``object`` (the table is rebuilt to widen its
  check; ids, and the next id, are kept);
- ``object_faces(model_id, idx, name, label, circle_radius, r00 .. r22,
  px, py, pz)`` — each face's plane frame in the object frame (rotation
  ``r``, row-major; origin ``p``) and exactly one of ``label`` (a plane
  model printed on it) or ``circle_radius``;
- ``object_tolerances(model_id, name, tolerance)`` — one row per Euclidean
  invariant name: degrees for angles, a fraction of the model value else.

Migrations.  ``MIGRATIONS[v]`` upgrades a database from version ``v`` to
``v + 1`` inside the caller's transaction (``MIGRATIONS[0]`` creates v1 in
an empty file), so a new file and an old file take the same path and a
failed migration leaves the file as it was.  A new version adds its step
and bumps :data:`SCHEMA_VERSION`.
"""

from __future__ import annotations

import datetime as _dt
import sqlite3
from collections.abc import Callable

__all__ = ["APPLICATION_ID", "SCHEMA_VERSION", "MIGRATIONS", "stored_version", "migrate"]

#: ``PRAGMA application_id`` of a model-base file: ASCII "IRMB".
APPLICATION_ID = 0x49524D42

#: The schema version this code reads and writes.
SCHEMA_VERSION = 3

_V1 = """
CREATE TABLE schema_version (
    version INTEGER NOT NULL PRIMARY KEY,
    applied TEXT NOT NULL
);
CREATE TABLE models (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    label TEXT NOT NULL UNIQUE CHECK (length(trim(label)) > 0),
    units TEXT NOT NULL,
    frame TEXT NOT NULL CHECK (frame IN ('plane', 'image')),
    source_file TEXT,
    source_image TEXT,
    created TEXT NOT NULL,
    tolerance TEXT NOT NULL
);
CREATE TABLE conics (
    model_id INTEGER NOT NULL REFERENCES models(id) ON DELETE CASCADE,
    idx INTEGER NOT NULL CHECK (idx >= 0),
    c00 REAL NOT NULL, c01 REAL NOT NULL, c02 REAL NOT NULL,
    c11 REAL NOT NULL, c12 REAL NOT NULL, c22 REAL NOT NULL,
    PRIMARY KEY (model_id, idx)
) WITHOUT ROWID;
CREATE TABLE pairs (
    model_id INTEGER NOT NULL REFERENCES models(id) ON DELETE CASCADE,
    i INTEGER NOT NULL,
    j INTEGER NOT NULL,
    i1 REAL NOT NULL, i2 REAL NOT NULL,
    s1 REAL NOT NULL, s2 REAL NOT NULL,
    sigma1 REAL NOT NULL CHECK (sigma1 > 0),
    sigma2 REAL NOT NULL CHECK (sigma2 > 0),
    PRIMARY KEY (model_id, i, j),
    CHECK (0 <= i AND i < j)
) WITHOUT ROWID;
"""


def _create_v1(conn: sqlite3.Connection) -> None:
    for statement in _V1.split(";"):
        if statement.strip():
            conn.execute(statement)
    conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")


_V2 = """
ALTER TABLE models ADD COLUMN kind TEXT NOT NULL DEFAULT 'conics' CHECK (kind IN ('conics', 'point_set'));
CREATE TABLE point_sets (
    model_id INTEGER NOT NULL PRIMARY KEY REFERENCES models(id) ON DELETE CASCADE,
    projection TEXT NOT NULL CHECK (projection IN ('weak_perspective', 'orthographic')),
    origin INTEGER NOT NULL, bi INTEGER NOT NULL, bj INTEGER NOT NULL, bk INTEGER NOT NULL,
    b11 REAL NOT NULL, b12 REAL NOT NULL, b13 REAL NOT NULL,
    b22 REAL NOT NULL, b23 REAL NOT NULL, b33 REAL NOT NULL,
    residual_px REAL,
    views INTEGER NOT NULL CHECK (views >= 0)
);
CREATE TABLE point_set_points (
    model_id INTEGER NOT NULL REFERENCES models(id) ON DELETE CASCADE,
    idx INTEGER NOT NULL CHECK (idx >= 0),
    track_point INTEGER NOT NULL CHECK (track_point >= 0),
    b1 REAL NOT NULL, b2 REAL NOT NULL, b3 REAL NOT NULL,
    PRIMARY KEY (model_id, idx)
) WITHOUT ROWID;
"""


def _add_point_sets(conn: sqlite3.Connection) -> None:
    for statement in _V2.split(";"):
        if statement.strip():
            conn.execute(statement)


_V3_MODELS = """
CREATE TABLE models_v3 (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    label TEXT NOT NULL UNIQUE CHECK (length(trim(label)) > 0),
    units TEXT NOT NULL,
    frame TEXT NOT NULL CHECK (frame IN ('plane', 'image')),
    source_file TEXT,
    source_image TEXT,
    created TEXT NOT NULL,
    tolerance TEXT NOT NULL,
    kind TEXT NOT NULL DEFAULT 'conics' CHECK (kind IN ('conics', 'point_set', 'object'))
)
"""
_MODEL_COLUMNS = "id, label, units, frame, source_file, source_image, created, tolerance, kind"

_V3_OBJECTS = """
CREATE TABLE object_faces (
    model_id INTEGER NOT NULL REFERENCES models(id) ON DELETE CASCADE,
    idx INTEGER NOT NULL CHECK (idx >= 0),
    name TEXT NOT NULL,
    label TEXT,
    circle_radius REAL CHECK (circle_radius > 0),
    r00 REAL NOT NULL, r01 REAL NOT NULL, r02 REAL NOT NULL,
    r10 REAL NOT NULL, r11 REAL NOT NULL, r12 REAL NOT NULL,
    r20 REAL NOT NULL, r21 REAL NOT NULL, r22 REAL NOT NULL,
    px REAL NOT NULL, py REAL NOT NULL, pz REAL NOT NULL,
    PRIMARY KEY (model_id, idx),
    UNIQUE (model_id, name),
    CHECK ((label IS NULL) <> (circle_radius IS NULL))
) WITHOUT ROWID;
CREATE TABLE object_tolerances (
    model_id INTEGER NOT NULL REFERENCES models(id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    tolerance REAL NOT NULL CHECK (tolerance > 0),
    PRIMARY KEY (model_id, name)
) WITHOUT ROWID;
"""


def _add_objects(conn: sqlite3.Connection) -> None:
    # SQLite cannot change a column's check in place: copy the table into a new one that allows
    # 'object' and rename it (the tables that refer to ``models`` by name then refer to the copy).
    # Foreign keys are off while a file is prepared, so dropping the old table touches no rows.
    row = conn.execute("SELECT seq FROM sqlite_sequence WHERE name = 'models'").fetchone()
    conn.execute(_V3_MODELS)
    conn.execute(f"INSERT INTO models_v3 ({_MODEL_COLUMNS}) SELECT {_MODEL_COLUMNS} FROM models")
    conn.execute("DROP TABLE models")
    conn.execute("ALTER TABLE models_v3 RENAME TO models")
    if row is not None:  # ids of removed models are not reused
        conn.execute("DELETE FROM sqlite_sequence WHERE name = 'models'")
        conn.execute("INSERT INTO sqlite_sequence (name, seq) VALUES ('models', ?)", (int(row[0]),))
    for statement in _V3_OBJECTS.split(";"):
        if statement.strip():
            conn.execute(statement)


#: ``MIGRATIONS[v]``: upgrade from version ``v`` to ``v + 1`` (in a transaction).
MIGRATIONS: dict[int, Callable[[sqlite3.Connection], None]] = {0: _create_v1, 1: _add_point_sets, 2: _add_objects}


def stored_version(conn: sqlite3.Connection) -> int:
    """Schema version of an open database: 0 when it has no ``schema_version`` table."""
    has_table = conn.execute(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'schema_version'"
    ).fetchone()
    if not has_table:
        return 0
    row = conn.execute("SELECT MAX(version) FROM schema_version").fetchone()
    return int(row[0] or 0)


def migrate(conn: sqlite3.Connection, start: int, target: int | None = None) -> None:
    """Run ``MIGRATIONS[start] ... MIGRATIONS[target - 1]`` and record each version.

    ``target`` defaults to :data:`SCHEMA_VERSION`.  Must be called inside a
    transaction; raises KeyError for a missing step.
    """
    for version in range(start, SCHEMA_VERSION if target is None else target):
        MIGRATIONS[version](conn)
        conn.execute(
            "INSERT INTO schema_version (version, applied) VALUES (?, ?)",
            (version + 1, _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()),
        )
