"""The SQLite store: persistence, refusal of bad files, migrations, atomic writes, locking."""

from __future__ import annotations

import hashlib
import math
from contextlib import closing
from dataclasses import replace
import os
import sqlite3

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse, ellipse_to_matrix
from invariant_recognition.errors import InputError, ModelBaseError, ModelFileError
from invariant_recognition.modelbase import Model, ModelStore, PairInvariants, model_from_conics, schema
from invariant_recognition.modelbase import store as store_module
from invariant_recognition.objects.model_file import DEFAULT_TOLERANCES, FaceSpec, ObjectSpec, checked_object
from invariant_recognition.render.point_views import random_rotations, view_points
from invariant_recognition.shape.acquire import acquire_point_set


def _model(label: str, shift: float = 0.0) -> Model:
    conics = [ellipse_to_matrix(Ellipse(0.0, 0.0, 40.0 + shift, 25.0, 0.3)),
              ellipse_to_matrix(Ellipse(60.0, 5.0, 12.0, 9.0, 1.1)),
              ellipse_to_matrix(Ellipse(-20.0, 45.0, 8.0, 8.0, 0.0))]
    return model_from_conics(label, conics, units="mm")


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def db(tmp_path):
    """A model base file holding two models, closed."""
    path = tmp_path / "models.sqlite"
    store = ModelStore.open(path, writable=True)
    store.insert([_model("tape"), _model("gasket", 5.0)])
    store.close()
    return path


def test_models_persist_exactly(db):
    original = _model("tape")
    store = ModelStore.open(db)
    back = store.get("tape")
    assert back.model_id == 1 and store.get(1).label == "tape"
    assert all(np.array_equal(a, b) for a, b in zip(back.conics, original.conics))
    assert back.pairs == original.pairs
    # The fixture made its model a moment before this one: all but the time of making agree.
    assert replace(back.provenance, created="") == replace(original.provenance, created="")
    assert back.provenance.created and len(back.provenance.created) == len(original.provenance.created)
    assert [s.label for s in store.summaries()] == ["tape", "gasket"]
    summary = store.summaries()[0]
    assert (summary.conics, summary.pairs, summary.units, summary.frame) == (3, 3, "mm", "plane")
    assert [m.label for m in store.read_all()] == ["tape", "gasket"]
    assert [(i, label, len(p)) for i, label, p in store.iter_pairs()] == [(1, "tape", 3), (2, "gasket", 3)]
    store.close()


def test_file_is_wal_with_schema_version_and_application_id(db):
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA application_id").fetchone()[0] == schema.APPLICATION_ID
    assert [r[0] for r in conn.execute("SELECT version FROM schema_version")] == list(range(1, schema.SCHEMA_VERSION + 1))
    # S1, S2 are stored alongside I1, I2 for other tools.
    i1, i2, s1, s2 = conn.execute("SELECT i1, i2, s1, s2 FROM pairs LIMIT 1").fetchone()
    assert s1 == pytest.approx(i1 + i2) and s2 == pytest.approx(i1 * i2)
    conn.close()


def test_duplicate_label_refused_unless_replaced(db):
    store = ModelStore.open(db, writable=True)
    with pytest.raises(ModelBaseError, match=r"a model labelled 'tape' exists \(id 1\)"):
        store.insert([_model("tape", 1.0)])
    (new,) = store.insert([_model("tape", 1.0)], replace=True)
    assert new.model_id == 3 and [s.label for s in store.summaries()] == ["gasket", "tape"]
    assert store.get("tape").pairs == _model("tape", 1.0).pairs
    store.close()


def test_duplicate_label_within_one_batch_refused(tmp_path):
    store = ModelStore.open(tmp_path / "m.sqlite", writable=True)
    with pytest.raises(ModelBaseError, match=r"label\(s\) 'a' given more than once"):
        store.insert([_model("a"), _model("b"), _model("a", 2.0)])
    assert store.count() == 0
    store.close()


def test_delete_by_id_and_by_label(db):
    store = ModelStore.open(db, writable=True)
    assert store.delete("gasket") == 2 and store.delete(1) == 1 and store.count() == 0
    conn = sqlite3.connect(db)
    assert conn.execute("SELECT COUNT(*) FROM pairs").fetchone()[0] == 0
    assert conn.execute("SELECT COUNT(*) FROM conics").fetchone()[0] == 0
    conn.close()
    store.close()


# --- atomic writes -----------------------------------------------------------------


def test_failure_in_sqlite_mid_write_leaves_nothing(db):
    before = ModelStore.open(db).summaries()
    conn = sqlite3.connect(db)
    conn.execute("CREATE TRIGGER fail BEFORE INSERT ON pairs WHEN NEW.model_id = 4 AND NEW.j = 2"
                 " BEGIN SELECT RAISE(ABORT, 'injected failure'); END")
    conn.commit()
    conn.close()
    store = ModelStore.open(db, writable=True)
    with pytest.raises(ModelBaseError, match=r"write failed and was rolled back: injected failure"):
        store.insert([_model("c"), _model("d", 1.0), _model("e", 2.0)])
    store.close()
    store = ModelStore.open(db)
    assert store.summaries() == before
    store.close()
    conn = sqlite3.connect(db)
    assert conn.execute("SELECT COUNT(*) FROM pairs").fetchone()[0] == 6
    assert conn.execute("SELECT COUNT(*) FROM conics").fetchone()[0] == 6
    conn.close()


def test_exception_in_python_mid_write_leaves_nothing(db, monkeypatch):
    calls = []
    real = ModelStore._insert_pairs

    def failing(conn, model_id, model):
        calls.append(model_id)
        if len(calls) == 2:
            raise RuntimeError("injected crash")
        real(conn, model_id, model)

    monkeypatch.setattr(ModelStore, "_insert_pairs", staticmethod(failing))
    store = ModelStore.open(db, writable=True)
    with pytest.raises(RuntimeError, match="injected crash"):
        store.insert([_model("c"), _model("tape", 3.0)], replace=True)
    assert calls == [3, 4]
    assert [s.label for s in store.summaries()] == ["tape", "gasket"]
    assert store.get("tape").pairs == _model("tape").pairs  # the replaced model is back
    store.close()


# --- refusing bad files, never touching them -----------------------------------


@pytest.mark.parametrize("writable", [False, True])
def test_refuses_garbage_file_and_leaves_it(tmp_path, writable):
    path = tmp_path / "garbage.sqlite"
    path.write_bytes(b"this is not a database\n" * 100)
    digest = _digest(path)
    with pytest.raises(ModelBaseError, match=r"garbage\.sqlite: not a model base \(not an SQLite database file\)"):
        ModelStore.open(path, writable=writable)
    assert _digest(path) == digest


@pytest.mark.parametrize("writable", [False, True])
def test_refuses_truncated_file_and_leaves_it(db, writable):
    data = db.read_bytes()
    db.write_bytes(data[: len(data) // 2])
    digest = _digest(db)
    with pytest.raises(ModelBaseError, match=r"models\.sqlite: model base is truncated"):
        ModelStore.open(db, writable=writable)
    assert _digest(db) == digest


def test_refuses_file_shorter_than_the_sqlite_header(tmp_path):
    path = tmp_path / "short.sqlite"
    path.write_bytes(b"SQLite format 3\x00" + b"\x10\x00")
    with pytest.raises(ModelBaseError, match=r"short\.sqlite: model base is truncated \(18 bytes"):
        ModelStore.open(path, writable=True)


def test_refuses_corrupt_pages(db):
    data = bytearray(db.read_bytes())
    page = int.from_bytes(data[16:18], "big")
    data[page + 8: 2 * page] = b"\xa5" * (page - 8)  # scribble over page 2
    db.write_bytes(bytes(data))
    digest = _digest(db)
    with pytest.raises(ModelBaseError, match=r"models\.sqlite: (model base is corrupt|not a usable model base)"):
        ModelStore.open(db, writable=True)
    assert _digest(db) == digest


@pytest.mark.parametrize("writable", [False, True])
def test_refuses_newer_schema_and_leaves_it(db, writable):
    conn = sqlite3.connect(db)
    future = schema.SCHEMA_VERSION + 1
    conn.execute(f"INSERT INTO schema_version VALUES ({future}, 'future')")
    conn.commit()
    conn.close()
    digest = _digest(db)
    with pytest.raises(ModelBaseError, match=rf"schema version {future}, newer than this software reads \({future - 1}\)"):
        ModelStore.open(db, writable=writable)
    assert _digest(db) == digest


def test_refuses_another_programs_database(tmp_path):
    path = tmp_path / "other.sqlite"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE photos (id INTEGER)")
    conn.commit()
    conn.close()
    digest = _digest(path)
    with pytest.raises(ModelBaseError, match=r"other\.sqlite: not a model base \(SQLite application_id 0x0, 1 schema"):
        ModelStore.open(path, writable=True)
    assert _digest(path) == digest


def test_refuses_missing_file_read_only(tmp_path):
    with pytest.raises(ModelBaseError, match=r"nothere\.sqlite: model base does not exist"):
        ModelStore.open(tmp_path / "nothere.sqlite")
    assert not (tmp_path / "nothere.sqlite").exists()


def test_refuses_empty_file_read_only_but_initialises_it_writable(tmp_path):
    path = tmp_path / "empty.sqlite"
    path.write_bytes(b"")
    with pytest.raises(ModelBaseError, match=r"empty\.sqlite: model base is empty; open it writable"):
        ModelStore.open(path)
    store = ModelStore.open(path, writable=True)
    assert store.schema_version == schema.SCHEMA_VERSION and store.count() == 0
    store.close()


# --- migrations ----------------------------------------------------------------


CURRENT = schema.SCHEMA_VERSION


def _next(conn):
    conn.execute("ALTER TABLE models ADD COLUMN colour TEXT NOT NULL DEFAULT 'grey'")


def test_migration_hook_upgrades_an_old_file_in_place(db, monkeypatch):
    monkeypatch.setattr(schema, "SCHEMA_VERSION", CURRENT + 1)
    monkeypatch.setitem(schema.MIGRATIONS, CURRENT, _next)
    with pytest.raises(ModelBaseError, match=rf"has the older schema version {CURRENT}; open it writable to create or migrate"):
        ModelStore.open(db)
    store = ModelStore.open(db, writable=True)
    assert store.schema_version == CURRENT + 1 and [s.label for s in store.summaries()] == ["tape", "gasket"]
    store.close()
    conn = sqlite3.connect(db)
    versions = [r[0] for r in conn.execute("SELECT version FROM schema_version ORDER BY version")]
    assert versions == list(range(1, CURRENT + 2))
    assert conn.execute("SELECT colour FROM models WHERE label = 'tape'").fetchone()[0] == "grey"
    conn.close()
    assert ModelStore.open(db).schema_version == CURRENT + 1


def test_failed_migration_leaves_the_old_schema(db, monkeypatch):
    def broken(conn):
        _next(conn)
        conn.execute("UPDATE no_such_table SET x = 1")

    monkeypatch.setattr(schema, "SCHEMA_VERSION", CURRENT + 1)
    monkeypatch.setitem(schema.MIGRATIONS, CURRENT, broken)
    with pytest.raises(ModelBaseError, match=r"write failed and was rolled back: no such table: no_such_table"):
        ModelStore.open(db, writable=True)
    monkeypatch.setattr(schema, "SCHEMA_VERSION", CURRENT)
    conn = sqlite3.connect(db)
    assert [r[0] for r in conn.execute("SELECT version FROM schema_version")] == list(range(1, CURRENT + 1))
    assert "colour" not in [r[1] for r in conn.execute("PRAGMA table_info(models)")]
    conn.close()


def test_missing_migration_step_is_refused(db, monkeypatch):
    monkeypatch.setattr(schema, "SCHEMA_VERSION", CURRENT + 2)
    monkeypatch.setitem(schema.MIGRATIONS, CURRENT, _next)
    with pytest.raises(ModelBaseError, match=rf"no migration from schema version {CURRENT + 1}"):
        ModelStore.open(db, writable=True)
    monkeypatch.setattr(schema, "SCHEMA_VERSION", CURRENT)
    assert ModelStore.open(db).schema_version == CURRENT  # the first step was rolled back too


def test_a_version_1_file_gains_point_sets_and_keeps_its_models(tmp_path):
    """A model base written before point sets existed opens writable as the current schema, models intact."""
    path = tmp_path / "v1.sqlite"
    conn = sqlite3.connect(path, isolation_level=None)
    conn.execute("BEGIN")
    schema.migrate(conn, 0, 1)
    conn.execute("COMMIT")
    tape = _model("tape")
    conn.execute("INSERT INTO models (id, label, units, frame, created, tolerance) VALUES (1, 'tape', ?, ?, ?, ?)",
                 (tape.units, tape.frame, tape.provenance.created, tape.provenance.tolerance))
    conn.executemany("INSERT INTO conics VALUES (1, ?, ?, ?, ?, ?, ?, ?)",
                     [(k, c[0, 0], c[0, 1], c[0, 2], c[1, 1], c[1, 2], c[2, 2]) for k, c in enumerate(tape.conics)])
    conn.executemany("INSERT INTO pairs VALUES (1, ?, ?, ?, ?, ?, ?, ?, ?)",
                     [(p.i, p.j, p.i1, p.i2, p.s1, p.s2, p.sigma1, p.sigma2) for p in tape.pairs])
    conn.close()
    with pytest.raises(ModelBaseError, match="has the older schema version 1"):
        ModelStore.open(path)
    store = ModelStore.open(path, writable=True)
    assert store.schema_version == CURRENT and [(s.label, s.kind) for s in store.summaries()] == [("tape", "conics")]
    again = store.get("tape")
    assert all(np.array_equal(a, b) for a, b in zip(again.conics, tape.conics)) and again.pairs == tape.pairs
    store.close()


# --- read-only mode and concurrency ------------------------------------------------


def test_read_only_refuses_writes(db):
    store = ModelStore.open(db)
    with pytest.raises(ModelBaseError, match=r"open read-only; writes are refused"):
        store.insert([_model("new")])
    with pytest.raises(ModelBaseError, match=r"open read-only; writes are refused"):
        store.delete("tape")
    assert store.count() == 2
    store.close()


def test_readers_read_while_a_writer_holds_the_lock_and_a_second_writer_is_refused(db):
    writer = ModelStore.open(db, writable=True)
    reader = ModelStore.open(db)
    second = ModelStore.open(db, writable=True, timeout=0.1)
    version = reader.data_version()
    holder = sqlite3.connect(db, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    holder.execute("DELETE FROM pairs WHERE model_id = 2")
    with pytest.raises(ModelBaseError, match=r"cannot start a write \(another writer holds the lock\?\)"):
        second.insert([_model("late")])
    assert reader.count() == 2 and len(reader.get("gasket").pairs) == 3  # uncommitted change invisible
    holder.execute("ROLLBACK")
    holder.close()
    writer.insert([_model("late")])
    assert reader.count() == 3 and reader.data_version() != version
    for s in (writer, reader, second):
        s.close()


def test_closed_store_refuses_use(db):
    store = ModelStore.open(db)
    store.close()
    with pytest.raises(ModelBaseError, match=r"model base is closed"):
        store.summaries()


# --- rejections of bad arguments --------------------------------------------------


def test_get_unknown_model_is_refused(db):
    store = ModelStore.open(db)
    with pytest.raises(ModelBaseError, match=r"no model with label 'nope'"):
        store.get("nope")
    with pytest.raises(ModelBaseError, match=r"no model with id 99"):
        store.get(99)
    store.close()


@pytest.mark.parametrize("key", [2**63, -1], ids=["beyond_int64", "negative"])
def test_an_id_sqlite_cannot_hold_is_no_model_and_the_store_goes_on(db, key):
    store = ModelStore.open(db, writable=True)
    with pytest.raises(ModelBaseError, match=r"no model with id .* \(ids are integers from 1 to 9223372036854775807\)"):
        store.delete_many([key])
    assert len(store.summaries()) > 0
    store.close()


@pytest.mark.parametrize("key", [1.0, None, True])
def test_rejects_model_key_of_wrong_type(db, key):
    store = ModelStore.open(db)
    with pytest.raises(InputError, match=r"a model is named by its id \(int\) or label \(str\)"):
        store.get(key)
    store.close()


def test_rejects_inconsistent_hand_built_model(tmp_path):
    good = _model("x")
    bad = Model(good.label, good.units, good.frame, good.conics, good.pairs[:2], good.provenance)
    store = ModelStore.open(tmp_path / "m.sqlite", writable=True)
    with pytest.raises(InputError, match=r"needs one PairInvariants per conic pair"):
        store.insert([bad])
    store.close()


def test_rejects_hand_built_model_with_bad_tolerance(tmp_path):
    good = _model("x")
    pairs = (PairInvariants(0, 1, 1.0, 2.0, 0.0, 0.1),) + good.pairs[1:]
    bad = Model(good.label, good.units, good.frame, good.conics, pairs, good.provenance)
    store = ModelStore.open(tmp_path / "m.sqlite", writable=True)
    with pytest.raises(InputError, match=r"pair \(0, 1\) needs finite invariants and positive tolerances"):
        store.insert([bad])
    store.close()


def test_rejects_hand_built_model_with_unknown_frame(tmp_path):
    good = _model("x")
    bad = Model(good.label, good.units, "world", good.conics, good.pairs, good.provenance)
    store = ModelStore.open(tmp_path / "m.sqlite", writable=True)
    with pytest.raises(InputError, match=r"frame must be one of plane, image, got 'world'"):
        store.insert([bad])
    store.close()


def test_rejects_non_model_record(tmp_path):
    store = ModelStore.open(tmp_path / "m.sqlite", writable=True)
    with pytest.raises(InputError, match=r"the model base stores Model records, got dict"):
        store.insert([{"label": "x"}])
    store.close()


def test_store_module_exports():
    assert set(store_module.__all__) == {"MAX_MODEL_ID", "ModelSummary", "ModelStore"}


_WRITER = """
import sys
import time
from invariant_recognition.conic import Ellipse, ellipse_to_matrix
from invariant_recognition.modelbase import ModelStore, model_from_conics
store = ModelStore.open(sys.argv[1], writable=True, timeout=10.0)
for k in range(int(sys.argv[2])):
    conics = [ellipse_to_matrix(Ellipse(0, 0, 30 + k, 20, 0)), ellipse_to_matrix(Ellipse(70, 0, 9, 6, 0.4)),
              ellipse_to_matrix(Ellipse(0, 60, 5, 5, 0))]
    store.insert([model_from_conics(f"p{k}", conics, units="mm")])
    time.sleep(0.01)  # let the reader see the states in between
store.close()
"""


@pytest.mark.slow
def test_reader_in_another_process_never_sees_half_a_model(db):
    import subprocess
    import sys
    import time

    count = 25
    writer = subprocess.Popen([sys.executable, "-c", _WRITER, str(db), str(count)])
    reader = ModelStore.open(db)
    seen = set()
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            rows = reader.summaries()
            assert all((s.conics, s.pairs) == (3, 3) for s in rows)  # every visible model is whole
            seen.add(len(rows))
            if writer.poll() is not None and len(rows) == 2 + count:
                break
    finally:
        writer.wait(timeout=60)
        reader.close()
    assert writer.returncode == 0 and max(seen) == 2 + count and len(seen) > 2


def test_writable_open_puts_the_file_back_in_wal_mode(db):
    conn = sqlite3.connect(db)
    conn.execute("PRAGMA journal_mode = DELETE")
    conn.close()
    ModelStore.open(db, writable=True).close()
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()



def test_a_folder_this_process_cannot_write_is_read_without_shm_or_wal_files(db, monkeypatch):
    """As on a read-only mount, where SQLite cannot create the ``-shm`` a WAL reader needs.  The folder is
    reported unwritable through ``os.access`` (permissions do not stop root, and mounting needs privileges)."""
    folder = str(db.parent)
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if (str(path), mode) == (folder, os.W_OK)
                        else real_access(path, mode))
    store = ModelStore.open(db)
    assert [s.label for s in store.summaries()] == ["tape", "gasket"]
    store.close()
    assert sorted(p.name for p in db.parent.iterdir()) == ["models.sqlite"]


# --- point-set models ----------------------------------------------------------------


def _point_set(label: str = "tetra", seed: int = 3):
    rng = np.random.default_rng(seed)
    tracks = view_points(rng.uniform(0, 1, (6, 3)), random_rotations(rng, 8), 4.0, projection="weak_perspective").tracks
    return acquire_point_set(tracks, label, basis=[0, 1, 2, 3])


def test_point_sets_persist_exactly_beside_conic_models(db):
    spec = _point_set()
    with closing(ModelStore.open(db, writable=True)) as store:
        (model_id,) = store.insert([spec])
    with closing(ModelStore.open(db)) as store:
        found_id, back = store.get_point_set("tetra")
        assert found_id == model_id and store.kind("tetra") == "point_set" and store.kind("tape") == "conics"
        np.testing.assert_array_equal(back.B, spec.B)
        np.testing.assert_array_equal(back.b, spec.b)
        np.testing.assert_array_equal(back.track_points, spec.track_points)
        assert (back.basis, back.projection, back.views) == (spec.basis, spec.projection, spec.views)
        assert back.residual_px == spec.residual_px
        assert [m.label for m in store.read_all()] == ["tape", "gasket"]
        assert [(s.label, s.kind, s.points) for s in store.summaries()][-1] == ("tetra", "point_set", 6)


def test_a_point_set_replaces_a_conic_model_only_when_asked(db):
    with closing(ModelStore.open(db, writable=True)) as store:
        with pytest.raises(ModelBaseError, match="a model labelled 'tape' exists"):
            store.insert([_point_set("tape")])
        store.insert([_point_set("tape")], replace=True)
        assert store.kind("tape") == "point_set"
        with pytest.raises(ModelBaseError, match="'tape' is a point-set model, not a conic model"):
            store.get("tape")


def test_a_conic_model_is_not_read_as_a_point_set(db):
    with closing(ModelStore.open(db)) as store:
        with pytest.raises(ModelBaseError, match="'gasket' is a conic model, not a point-set model"):
            store.get_point_set("gasket")


def test_removing_a_point_set_removes_its_rows(db):
    with closing(ModelStore.open(db, writable=True)) as store:
        store.insert([_point_set()])
        store.delete("tetra")
    conn = sqlite3.connect(db)
    assert conn.execute("SELECT COUNT(*) FROM point_sets").fetchone()[0] == 0
    assert conn.execute("SELECT COUNT(*) FROM point_set_points").fetchone()[0] == 0
    conn.close()


# --- 3-D object models -------------------------------------------------------------------


def _object(label: str = "wedge", fold_deg: float = 60.0, radius: float | None = None) -> ObjectSpec:
    """Two faces hinged on Y, ``fold_deg`` apart: labels ``tape`` and ``gasket``, or circles of ``radius``."""
    c, s = math.cos(math.radians(fold_deg)), math.sin(math.radians(fold_deg))
    second = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    if radius is None:
        faces = (FaceSpec("a", np.eye(3), np.array([35.0, 0.0, 0.0]), label="tape"),
                 FaceSpec("b", second, -35.0 * second[:, 0], label="gasket"))
    else:
        faces = (FaceSpec("a", np.eye(3), np.array([35.0, 0.0, 0.0]), circle_radius=radius),
                 FaceSpec("b", second, -35.0 * second[:, 0], circle_radius=radius))
    return ObjectSpec(label, "mm", faces, {"angle_deg": 1.5})


def test_objects_persist_exactly_beside_other_kinds(db):
    spec = checked_object(_object())
    with closing(ModelStore.open(db, writable=True)) as store:
        (model_id,) = store.insert([_object(), _point_set()])[:1]
    with closing(ModelStore.open(db)) as store:
        found_id, back = store.get_object("wedge")
        assert found_id == model_id and store.kind("wedge") == "object"
        assert (back.label, back.units, back.source) == ("wedge", "mm", None)
        assert dict(back.tolerances) == {**DEFAULT_TOLERANCES, "angle_deg": 1.5}
        for a, b in zip(spec.faces, back.faces):
            assert (a.name, a.label, a.circle_radius) == (b.name, b.label, b.circle_radius)
            np.testing.assert_array_equal(b.rotation, a.rotation)
            np.testing.assert_array_equal(b.position, a.position)
        assert back.pair_invariants()[(0, 1)].values == spec.pair_invariants()[(0, 1)].values
        assert [(i, o.label) for i, o in store.read_objects()] == [(model_id, "wedge")]
        summary = [s for s in store.summaries() if s.label == "wedge"][0]
        assert (summary.kind, summary.faces, summary.pairs, summary.conics, summary.missing_labels) == \
            ("object", 2, 1, 0, ())
        assert [m.label for m in store.read_all()] == ["tape", "gasket"]


def test_an_object_lists_the_face_labels_the_base_lacks(db):
    with closing(ModelStore.open(db, writable=True)) as store:
        store.insert([_object()])
        store.delete("gasket")
        (summary,) = [s for s in store.summaries() if s.kind == "object"]
        assert summary.missing_labels == ("gasket",)


def test_an_object_is_not_read_as_another_kind(db):
    with closing(ModelStore.open(db, writable=True)) as store:
        store.insert([_object()])
        with pytest.raises(ModelBaseError, match="'wedge' is an object model, not a conic model"):
            store.get("wedge")
        with pytest.raises(ModelBaseError, match="'wedge' is an object model, not a point-set model"):
            store.get_point_set("wedge")
        with pytest.raises(ModelBaseError, match="'tape' is a conic model, not an object model"):
            store.get_object("tape")


def test_a_bad_object_built_in_code_is_refused_and_nothing_written(db):
    bad = ObjectSpec("bad", "mm", (FaceSpec("a", np.eye(3), np.zeros(3), label="tape"),
                                   FaceSpec("a", np.eye(3), np.ones(3), label="gasket")))
    with closing(ModelStore.open(db, writable=True)) as store:
        with pytest.raises(ModelFileError, match=r"object 'bad': faces\[1\]\.name: 'a' is also the name of faces\[0\]"):
            store.insert([bad])
        assert store.count() == 2


def test_removing_an_object_removes_its_rows(db):
    with closing(ModelStore.open(db, writable=True)) as store:
        store.insert([_object(), _object("discs", 45.0, radius=20.0)])
        store.delete_many(["wedge", "discs"])
    conn = sqlite3.connect(db)
    assert conn.execute("SELECT COUNT(*) FROM object_faces").fetchone()[0] == 0
    assert conn.execute("SELECT COUNT(*) FROM object_tolerances").fetchone()[0] == 0
    conn.close()


def test_a_version_2_file_gains_objects_and_keeps_its_models_and_ids(tmp_path):
    """A model base written before objects existed migrates in place: models, ids and the next id are kept."""
    path = tmp_path / "v2.sqlite"
    conn = sqlite3.connect(path, isolation_level=None)
    conn.execute("BEGIN")
    schema.migrate(conn, 0, 2)
    for model in (_model("tape"), _model("old", 3.0)):
        model_id = ModelStore._insert_model(conn, model)
        ModelStore._insert_conics(conn, model_id, model)
        ModelStore._insert_pairs(conn, model_id, model)
    ModelStore._insert_point_set(conn, _point_set())
    ModelStore._insert_model(conn, _model("gasket", 5.0))
    conn.execute("DELETE FROM pairs WHERE model_id = 2")
    conn.execute("DELETE FROM conics WHERE model_id = 2")
    conn.execute("DELETE FROM models WHERE id IN (2, 4)")  # 4, the largest id, must not be given again
    conn.execute("COMMIT")
    conn.close()
    tape = _model("tape")
    with pytest.raises(ModelBaseError, match="has the older schema version 2"):
        ModelStore.open(path)
    with closing(ModelStore.open(path, writable=True)) as store:
        assert store.schema_version == CURRENT
        assert [(s.model_id, s.label, s.kind) for s in store.summaries()] == [(1, "tape", "conics"), (3, "tetra", "point_set")]
        again = store.get("tape")
        assert all(np.array_equal(a, b) for a, b in zip(again.conics, tape.conics)) and again.pairs == tape.pairs
        assert store.get_point_set("tetra")[1].b.shape == (6, 3)
        (new_id,) = store.insert([_object()])
        assert new_id == 5 and store.get_object(5)[1].label == "wedge"
    conn = sqlite3.connect(path)
    conn.execute("PRAGMA foreign_keys = ON")
    assert conn.execute("PRAGMA foreign_key_check").fetchall() == []
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.execute("DELETE FROM models WHERE label = 'tape'")  # the conics follow: they still refer to models
    assert conn.execute("SELECT COUNT(*) FROM conics").fetchone()[0] == 0
    conn.close()
