"""ModelBase: lookups of image invariants find the right model; the index follows writes."""

from __future__ import annotations

import math
import sqlite3

import numpy as np
import pytest

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, transform_conic
from invariant_recognition.errors import InputError, ModelBaseError
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.model_file import ModelSpec
from invariant_recognition.modelbase import ModelBase, model_from_conics, schema

LABELS = {
    "tape": [Ellipse(0.0, 0.0, 40.0, 25.0, 0.2), Ellipse(0.0, 0.0, 12.0, 12.0, 0.0)],
    "gasket": [Ellipse(0.0, 0.0, 30.0, 30.0, 0.0), Ellipse(45.0, 0.0, 10.0, 6.0, 0.5), Ellipse(-40.0, 20.0, 8.0, 8.0, 0.0)],
    "label": [Ellipse(-20.0, 0.0, 15.0, 10.0, 0.0), Ellipse(20.0, 0.0, 15.0, 10.0, 0.0)],
}


def _spec(label: str) -> ModelSpec:
    return ModelSpec(label, "mm", [ellipse_to_matrix(e) for e in LABELS[label]], source=f"{label}.yaml")


def _homography(slant_deg: float, distance_mm: float, f_px: float = 800.0) -> np.ndarray:
    """Plane (mm) -> image (px) for a camera looking at the plane's origin, tilted about X."""
    s = math.radians(slant_deg)
    rot = np.array([[1, 0, 0], [0, math.cos(s), -math.sin(s)], [0, math.sin(s), math.cos(s)]])
    k = np.array([[f_px, 0, 320.0], [0, f_px, 240.0], [0, 0, 1.0]])
    return k @ np.column_stack([rot[:, 0], rot[:, 1], [0.0, 0.0, distance_mm]])


@pytest.fixture
def base(tmp_path):
    with ModelBase.open(tmp_path / "models.sqlite", writable=True) as b:
        b.add_many([_spec(name) for name in LABELS])
        yield b


def test_image_invariants_find_the_model_in_either_order(base):
    hom = _homography(50.0, 400.0)
    image = [transform_conic(c, hom) for c in _spec("gasket").conics]
    rows = [conic_pair_invariants(image[1], image[2]), conic_pair_invariants(image[2], image[1])]
    direct, swapped = base.lookup(np.array(rows), "I", max_distance=1.0)
    gasket = base.get("gasket").model_id
    assert [(h.model_id, h.label, h.pair, h.swapped) for h in direct] == [(gasket, "gasket", (1, 2), False)]
    assert [(h.model_id, h.pair, h.swapped) for h in swapped] == [(gasket, (1, 2), True)]
    assert direct[0].distance < 1e-6  # exact projection: the invariants agree to rounding


def test_order_free_query_finds_the_same_pair(base):
    image = [transform_conic(c, _homography(30.0, 900.0)) for c in _spec("tape").conics]
    i1, i2 = conic_pair_invariants(image[0], image[1])
    (hits,) = base.lookup([[i1 + i2, i1 * i2]], "S")
    assert [(h.label, h.pair, h.swapped) for h in hits] == [("tape", (0, 1), None)]


def test_noisy_query_distance_grows_with_the_error(base):
    model = base.get("label")
    p = model.pairs[0]
    for k in (0.5, 1.5, 2.5):
        (hits,) = base.lookup([[p.i1 + k * p.sigma1, p.i2]])
        assert [h.label for h in hits] == ["label"] and hits[0].distance == pytest.approx(k, rel=1e-9)
    assert base.lookup([[p.i1 + 3.5 * p.sigma1, p.i2]], max_distance=3.0) == [[]]


def test_index_follows_add_replace_and_remove(base):
    tape = base.get("tape")
    q = [[tape.pairs[0].i1, tape.pairs[0].i2]]
    assert base.lookup(q)[0][0].model_id == tape.model_id
    moved = model_from_conics("tape", [ellipse_to_matrix(Ellipse(0, 0, 40, 5, 0)), ellipse_to_matrix(Ellipse(90, 0, 3, 3, 0))],
                              units="mm")
    new_id = base.add(moved, replace=True)
    assert new_id != tape.model_id and base.lookup(q) == [[]]
    assert base.lookup([[moved.pairs[0].i1, moved.pairs[0].i2]])[0][0].model_id == new_id
    assert base.remove("tape") == new_id and len(base) == 2
    assert base.lookup([[moved.pairs[0].i1, moved.pairs[0].i2]]) == [[]]


def test_max_hits_keeps_the_nearest(base):
    # Two models whose pairs match one query: the cut keeps the nearer one.
    tape = base.get("tape").pairs[0]
    other = [Ellipse(0.0, 0.0, 40.1, 25.0, 0.2), Ellipse(0.0, 0.0, 12.0, 12.0, 0.0)]  # 0.25 % wider
    base.add(model_from_conics("tape2", [ellipse_to_matrix(e) for e in other], units="mm"))
    q = [[tape.i1 + 0.5 * tape.sigma1, tape.i2]]
    (both,) = base.lookup(q)
    assert sorted(h.label for h in both) == ["tape", "tape2"] and both[0].distance < both[1].distance
    (first,) = base.lookup(q, max_hits=1)
    assert first == both[:1]


def test_rejects_bad_max_hits(base):
    with pytest.raises(InputError, match=r"max_hits must be None or a positive integer, got 0"):
        base.lookup([[1.0, 2.0]], max_hits=0)


def test_failed_write_leaves_index_and_file_unchanged(base):
    before = [(s.model_id, s.label) for s in base.summaries()]
    p = base.get("tape").pairs[0]
    with pytest.raises(ModelBaseError, match=r"a model labelled 'gasket' exists"):
        base.add_many([ModelSpec("new", "mm", _spec("tape").conics), _spec("gasket")])
    assert [(s.model_id, s.label) for s in base.summaries()] == before and len(base) == 3
    assert [h.label for h in base.lookup([[p.i1, p.i2]])[0]] == ["tape"]


def test_reopened_base_answers_the_same(base):
    rows = np.array([[p.i1, p.i2] for name in LABELS for p in base.get(name).pairs])
    expected = base.lookup(rows)
    with ModelBase.open(base.path) as again:
        assert not again.writable and again.schema_version == schema.SCHEMA_VERSION and len(again) == 3
        assert again.lookup(rows) == expected


def test_refresh_sees_another_connections_writes(base):
    with ModelBase.open(base.path) as reader:
        assert not reader.refresh()
        base.remove("label")
        p = base.get("tape").pairs[0]
        assert len(reader) == 3  # not yet
        assert reader.refresh() and len(reader) == 2
        assert [h.label for h in reader.lookup([[p.i1, p.i2]])[0]] == ["tape"]
        conn = sqlite3.connect(base.path)
        conn.execute("DELETE FROM pairs")
        conn.commit()
        conn.close()
        assert reader.refresh() and reader.lookup([[p.i1, p.i2]]) == [[]]


def _same_entry(a, b) -> bool:
    return (a.model_id, a.label, a.pairs) == (b.model_id, b.label, b.pairs) and all(
        np.array_equal(x, y) for x, y in zip(a.conics, b.conics, strict=True))


def test_entries_read_by_id_are_kept_read_only_and_equal_to_the_file(base):
    tape = base.get("tape")  # by label: read from the file
    first = base.get(tape.model_id)
    assert base.get(tape.model_id) is first and _same_entry(first, tape)
    with ModelBase.open(base.path) as fresh:
        assert _same_entry(first, fresh.get("tape"))
    with pytest.raises(ValueError):
        first.conics[0][0, 0] = 1.0  # shared by every reader: not writable


def test_kept_entries_follow_replace_and_remove_through_the_base(base):
    old = base.get(base.get("tape").model_id)
    moved = model_from_conics("tape", [ellipse_to_matrix(Ellipse(0, 0, 40, 5, 0)), ellipse_to_matrix(Ellipse(90, 0, 3, 3, 0))],
                              units="mm")
    new_id = base.add(moved, replace=True)
    with pytest.raises(ModelBaseError):
        base.get(old.model_id)
    assert base.get(new_id).pairs == moved.pairs
    gasket = base.get(base.get("gasket").model_id)
    base.remove("gasket")
    with pytest.raises(ModelBaseError):
        base.get(gasket.model_id)


def test_kept_entries_follow_another_connections_writes_on_refresh(base):
    with ModelBase.open(base.path) as reader:
        tape_id = base.get("tape").model_id
        kept = reader.get(tape_id)
        conn = sqlite3.connect(base.path)
        conn.execute("UPDATE conics SET c00 = c00 * 2 WHERE model_id = ? AND idx = 0", (tape_id,))
        conn.commit()
        conn.close()
        assert reader.get(tape_id) is kept  # as the index, until refresh
        assert reader.refresh()
        changed = reader.get(tape_id)
        assert changed.conics[0][0, 0] == 2 * kept.conics[0][0, 0] and np.array_equal(changed.conics[1], kept.conics[1])
        base.remove("tape")
        assert reader.refresh()
        with pytest.raises(ModelBaseError):
            reader.get(tape_id)


def test_reach_is_chosen_at_open(tmp_path):
    with ModelBase.open(tmp_path / "m.sqlite", writable=True, reach=5.0) as b:
        b.add(_spec("tape"))
        p = b.get("tape").pairs[0]
        assert b.reach == 5.0 and b.lookup([[p.i1 + 4.5 * p.sigma1, p.i2]], max_distance=5.0)[0][0].label == "tape"


def test_read_only_base_refuses_add_and_remove(base):
    with ModelBase.open(base.path) as reader:
        with pytest.raises(ModelBaseError, match=r"open read-only; writes are refused"):
            reader.add(_spec("tape"), replace=True)
        with pytest.raises(ModelBaseError, match=r"open read-only; writes are refused"):
            reader.remove("tape")


def test_rejects_adding_something_that_is_not_a_model(base):
    with pytest.raises(InputError, match=r"add takes a Model, a ModelSpec, a PointSetSpec or an ObjectSpec, got str"):
        base.add("tape.yaml")


def test_open_refuses_missing_file_read_only(tmp_path):
    with pytest.raises(ModelBaseError, match=r"model base does not exist"):
        ModelBase.open(tmp_path / "none.sqlite")


def test_one_base_shared_by_threads(base):
    import threading

    p = base.get("tape").pairs[0]
    errors, answers = [], []

    def reader():
        try:
            for _ in range(200):
                answers.append([h.label for h in base.lookup([[p.i1, p.i2]])[0]])
        except Exception as exc:  # noqa: BLE001 - any failure fails the test below
            errors.append(exc)

    def writer():
        try:
            for k in range(20):
                conics = [ellipse_to_matrix(Ellipse(0, 0, 30 + k, 10, 0)), ellipse_to_matrix(Ellipse(80, 0, 5, 5, 0))]
                base.add(model_from_conics(f"extra{k}", conics, units="mm"))
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=reader) for _ in range(3)] + [threading.Thread(target=writer)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == [] and len(base) == 23 and len(answers) == 600
    assert all("tape" in a for a in answers)
