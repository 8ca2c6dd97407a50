"""The invariant hash index: exactness against brute force, order-freedom, distances."""

from __future__ import annotations


import numpy as np
import pytest

from invariant_recognition.errors import InputError
from invariant_recognition.modelbase import InvariantIndex, PairInvariants, invariants_from_symmetric
from invariant_recognition.modelbase import index as index_module


def _brute_force(entries, m, q1, q2, max_distance):
    """Every (model_id, pair) within max_distance, by checking them all (``m``: their values)."""
    direct = np.hypot((q1 - m[:, 0]) / m[:, 2], (q2 - m[:, 1]) / m[:, 3])
    swap = np.hypot((q2 - m[:, 0]) / m[:, 2], (q1 - m[:, 1]) / m[:, 3])
    d = np.minimum(direct, swap)
    return {(entries[k][0], (entries[k][1].i, entries[k][1].j)): (d[k], bool(swap[k] < direct[k]))
            for k in np.flatnonzero(d <= max_distance)}


def _random_entries(rng, count):
    entries = []
    for model_id in range(count):
        # Heavy-tailed, signed invariants like real ellipse pairs; tolerances
        # spanning two orders of magnitude so entries land on several levels.
        i1, i2 = rng.standard_t(2, 2) * 10.0
        rel = 10 ** rng.uniform(-3, -1)
        entries.append((model_id, PairInvariants(0, 1, i1, i2, rel * max(abs(i1), 1), rel * max(abs(i2), 1))))
    return entries


def test_index_finds_exactly_what_brute_force_finds():
    rng = np.random.default_rng(7)
    entries = _random_entries(rng, 3000)
    index = InvariantIndex(reach=3.0)
    for model_id, p in entries:
        index.insert(model_id, f"m{model_id}", [p])
    assert len(index) == 3000 and index.stats().levels >= 3
    m = np.array([(p.i1, p.i2, p.sigma1, p.sigma2) for _, p in entries])
    checked_hits = 0
    for k in range(600):
        model_id, p = entries[rng.integers(len(entries))]
        # Queries near entries (most at 0..4 sigma, either order) and anywhere.
        if k % 3:
            q = np.array([p.i1, p.i2]) + rng.normal(0, 1.8, 2) * [p.sigma1, p.sigma2]
            q1, q2 = q if k % 2 else q[::-1]
        else:
            q1, q2 = rng.standard_t(2, 2) * 10.0
        for max_distance in (3.0, 1.0):
            expected = _brute_force(entries, m, q1, q2, max_distance)
            hits = index.query(q1, q2, max_distance)
            got = {(h.model_id, h.pair): (h.distance, h.swapped) for h in hits}
            assert got.keys() == expected.keys()
            for key, (d, swapped) in expected.items():
                assert got[key][0] == pytest.approx(d, rel=1e-9, abs=1e-12)
                assert got[key][1] == swapped
            assert [h.distance for h in hits] == sorted(h.distance for h in hits)
            checked_hits += len(hits)
    assert checked_hits > 200  # the comparison was not vacuous


def test_distance_is_in_units_of_the_models_tolerance():
    index = InvariantIndex()
    index.insert(5, "tape", [PairInvariants(0, 1, 4.0, 6.0, 0.1, 0.2)])
    (hit,) = index.query(4.0 + 0.12, 6.0 - 0.32)  # 1.2 sigma1, 1.6 sigma2
    assert hit == (5, "tape", (0, 1), False, pytest.approx(2.0, rel=1e-12))
    (swapped,) = index.query(6.0 - 0.32, 4.0 + 0.12)
    assert swapped.swapped is True and swapped.distance == pytest.approx(2.0, rel=1e-12)


def test_reach_boundary_along_one_axis():
    index = InvariantIndex(reach=3.0)
    index.insert(1, "a", [PairInvariants(0, 1, 100.0, -50.0, 2.0, 1.0)])
    assert len(index.query(100.0 + 2.0 * 2.999, -50.0, 3.0)) == 1
    assert index.query(100.0 + 2.0 * 3.001, -50.0, 3.0) == []
    assert len(index.query(100.0, -50.0 - 1.0 * 2.999, 3.0)) == 1


def test_order_free_queries_match_either_order():
    index = InvariantIndex()
    index.insert(1, "a", [PairInvariants(0, 1, 3.4, 7.9, 0.05, 0.08)])
    direct = index.lookup([[3.4, 7.9], [7.9, 3.4]], "I")
    assert [h[0].swapped for h in direct] == [False, True]
    s = index.lookup([[3.4 + 7.9, 3.4 * 7.9]], "S")
    assert s[0][0].model_id == 1 and s[0][0].swapped is None and s[0][0].distance == pytest.approx(0.0, abs=1e-9)


def test_several_pairs_of_one_model_and_several_models():
    index = InvariantIndex()
    index.insert(1, "a", [PairInvariants(0, 1, 5.0, 5.5, 0.1, 0.1), PairInvariants(0, 2, 5.05, 5.45, 0.1, 0.1)])
    index.insert(2, "b", [PairInvariants(0, 1, 5.02, 5.5, 0.1, 0.1)])
    (hits,) = index.lookup([[5.0, 5.5]])
    assert [(h.model_id, h.pair) for h in hits] == [(1, (0, 1)), (2, (0, 1)), (1, (0, 2))]


def test_insert_replaces_and_discard_removes():
    index = InvariantIndex()
    index.insert(1, "a", [PairInvariants(0, 1, 5.0, 6.0, 0.1, 0.1)])
    index.insert(1, "a2", [PairInvariants(0, 1, -20.0, 1.0, 0.1, 0.1)])
    assert index.query(5.0, 6.0) == [] and index.query(-20.0, 1.0)[0].label == "a2"
    assert len(index) == 1 and 1 in index
    assert index.discard(1) and not index.discard(1)
    assert index.query(-20.0, 1.0) == [] and len(index) == 0 and index.stats().cells == 0


def test_invariants_from_symmetric_are_the_roots():
    rows = invariants_from_symmetric(np.array([[3.0 + -7.5, 3.0 * -7.5], [8.0, 16.0 + 1e-12]]))
    assert rows[0] == pytest.approx([3.0, -7.5]) and rows[1] == pytest.approx([4.0, 4.0])


def test_empty_index_answers_every_row_with_no_hits():
    assert InvariantIndex().lookup(np.zeros((3, 2))) == [[], [], []]


# --- rejections --------------------------------------------------------------------


@pytest.mark.parametrize("reach", [0.0, -1.0, float("inf"), "3"])
def test_rejects_bad_reach(reach):
    with pytest.raises(InputError, match=r"index reach must be a positive number"):
        InvariantIndex(reach=reach)


def test_rejects_unknown_query_kind():
    with pytest.raises(InputError, match=r"query kind must be one of I, S, got 'J'"):
        InvariantIndex().lookup([[1.0, 2.0]], "J")


@pytest.mark.parametrize("rows", [[1.0, 2.0], [[1.0, 2.0, 3.0]], np.zeros((2, 2, 2))])
def test_rejects_query_of_wrong_shape(rows):
    with pytest.raises(InputError, match=r"query invariants must have shape \(n, 2\)"):
        InvariantIndex().lookup(rows)


def test_rejects_nan_query_row():
    with pytest.raises(InputError, match=r"row 1 is \[nan, 2.0\]"):
        InvariantIndex().lookup([[1.0, 2.0], [float("nan"), 2.0]])


def test_rejects_nan_single_query():
    with pytest.raises(InputError, match=r"query invariants must be finite"):
        InvariantIndex().query(1.0, float("inf"))


@pytest.mark.parametrize("max_distance", [3.5, -0.1])
def test_rejects_max_distance_beyond_reach(max_distance):
    with pytest.raises(InputError, match=r"max_distance must be in \[0, 3\] \(the index reach\)"):
        InvariantIndex(reach=3.0).lookup([[1.0, 2.0]], max_distance=max_distance)


def test_rejects_symmetric_row_without_real_invariants():
    with pytest.raises(InputError, match=r"row 0 = \[2.0, 5.0\] has no real invariants"):
        InvariantIndex().lookup([[2.0, 5.0]], "S")


# --- the two candidate paths (plain floats, numpy over the cells' blocks) ----------


def _both_paths(monkeypatch, index, rows, kind="I", max_distance=3.0):
    """Lookups row by row with every candidate set taken by the loop, then by the vectorised path."""
    monkeypatch.setattr(index_module, "_BATCH_MIN", 10**9)
    monkeypatch.setattr(index_module, "_VECTOR_MIN", 10**9)
    loop = index.lookup(rows, kind, max_distance)
    monkeypatch.setattr(index_module, "_VECTOR_MIN", 0)
    vector = index.lookup(rows, kind, max_distance)
    return loop, vector


def test_vectorised_and_loop_paths_give_identical_hits(monkeypatch):
    rng = np.random.default_rng(11)
    entries = _random_entries(rng, 2000)
    index = InvariantIndex()
    for model_id, p in entries:
        index.insert(model_id, f"m{model_id}", [p])
    picks = [entries[k][1] for k in rng.integers(len(entries), size=300)]
    rows = np.array([[p.i1, p.i2] for p in picks]) + rng.normal(0, 1.5, (300, 2)) * [[p.sigma1, p.sigma2] for p in picks]
    rows[::2] = rows[::2, ::-1]
    loop, vector = _both_paths(monkeypatch, index, rows)
    assert sum(map(len, loop)) > 300  # many hits compared
    # Bitwise equal: same hits, same order, same distances and flags.
    assert loop == vector
    for kind_rows in ([[p.s1, p.s2] for p in picks[:50]],):
        loop, vector = _both_paths(monkeypatch, index, kind_rows, "S", 2.0)
        assert loop == vector and all(h.swapped is None for hits in vector for h in hits)


def test_equal_distances_are_ordered_by_model_then_pair_in_both_paths(monkeypatch):
    index = InvariantIndex()
    same = [PairInvariants(0, 1, 5.0, 9.0, 0.1, 0.2), PairInvariants(1, 2, 5.0, 9.0, 0.1, 0.2)]
    for model_id in (7, 3, 5):
        index.insert(model_id, f"m{model_id}", same)
    loop, vector = _both_paths(monkeypatch, index, [[5.05, 9.1]])
    assert loop == vector
    assert [(h.model_id, h.pair) for h in vector[0]] == [(3, (0, 1)), (3, (1, 2)), (5, (0, 1)), (5, (1, 2)),
                                                           (7, (0, 1)), (7, (1, 2))]
    assert len({h.distance for h in vector[0]}) == 1


@pytest.mark.parametrize("max_hits", [None, 1, 3])
def test_rows_looked_up_together_get_the_hits_of_one_at_a_time(monkeypatch, max_hits):
    rng = np.random.default_rng(13)
    entries = _random_entries(rng, 1500)
    index = InvariantIndex()
    for model_id, p in entries:
        index.insert(model_id, f"m{model_id}", [p])
    # Models 9000.. share one pair (equal distances, ordered by model id, label and pair).
    same = [PairInvariants(0, 1, 5.0, 9.0, 0.1, 0.2), PairInvariants(1, 2, 5.0, 9.0, 0.1, 0.2)]
    for model_id in (9007, 9003, 9005):
        index.insert(model_id, f"m{model_id}", same)
    picks = [entries[k][1] for k in rng.integers(len(entries), size=200)]
    rows = np.array([[p.i1, p.i2] for p in picks]) + rng.normal(0, 1.5, (200, 2)) * [[p.sigma1, p.sigma2] for p in picks]
    rows[::2] = rows[::2, ::-1]
    rows[::17] = [5.05, 9.1]
    rows[5] = [1e6, -1e6]  # no hit
    for kind, queries in (("I", rows), ("S", np.column_stack([rows.sum(axis=1), rows.prod(axis=1)])[1::2])):
        monkeypatch.setattr(index_module, "_BATCH_MIN", 10**9)
        one_by_one = index.lookup(queries, kind, 3.0, max_hits)
        monkeypatch.setattr(index_module, "_BATCH_MIN", 0)
        together = index.lookup(queries, kind, 3.0, max_hits)
        assert together == one_by_one
        assert sum(map(len, together)) > 50 and any(not hits for hits in together)
    ties = index.lookup([[5.05, 9.1]] * 2, max_hits=max_hits)
    assert [(h.model_id, h.pair) for h in ties[0]] == [(9003, (0, 1)), (9003, (1, 2)), (9005, (0, 1)),
                                                       (9005, (1, 2)), (9007, (0, 1)), (9007, (1, 2))][:max_hits]

def test_discarded_slots_are_reused_without_stale_hits():
    index = InvariantIndex()
    index.insert(1, "a", [PairInvariants(0, 1, 5.0, 6.0, 0.1, 0.1)])
    index.discard(1)
    index.insert(2, "b", [PairInvariants(0, 1, 5.0, 6.0, 0.1, 0.1)])
    assert [(h.model_id, h.label) for h in index.query(5.0, 6.0)] == [(2, "b")]


# --- max_hits and the layout -------------------------------------------------------


def _crowded_index(rng, count=2000):
    entries = _random_entries(rng, count)
    index = InvariantIndex()
    for model_id, p in entries:
        index.insert(model_id, f"m{model_id}", [p])
    return entries, index


def test_max_hits_is_the_full_answer_cut_short_in_both_paths(monkeypatch):
    rng = np.random.default_rng(5)
    entries, index = _crowded_index(rng)
    picks = [entries[k][1] for k in rng.integers(len(entries), size=200)]
    rows = np.array([[p.i1, p.i2] for p in picks]) + rng.normal(0, 1.0, (200, 2)) * [[p.sigma1, p.sigma2] for p in picks]
    full = index.lookup(rows)
    assert max(map(len, full)) >= 4  # some answers are long enough to be cut
    for max_hits in (1, 2, 3):
        loop, vector = _both_paths_cut(monkeypatch, index, rows, max_hits)
        assert loop == vector == [hits[:max_hits] for hits in full]


def _both_paths_cut(monkeypatch, index, rows, max_hits):
    monkeypatch.setattr(index_module, "_BATCH_MIN", 10**9)
    monkeypatch.setattr(index_module, "_VECTOR_MIN", 10**9)
    loop = index.lookup(rows, max_hits=max_hits)
    monkeypatch.setattr(index_module, "_VECTOR_MIN", 0)
    return loop, index.lookup(rows, max_hits=max_hits)


def test_max_hits_cuts_equal_distances_in_model_order(monkeypatch):
    index = InvariantIndex()
    for model_id in (7, 3, 5):
        index.insert(model_id, f"m{model_id}", [PairInvariants(0, 1, 5.0, 9.0, 0.1, 0.2)])
    loop, vector = _both_paths_cut(monkeypatch, index, [[5.05, 9.1]], 2)
    assert loop == vector and [h.model_id for h in vector[0]] == [3, 5]


def test_lookups_follow_inserts_and_discards_made_after_a_lookup():
    # Each change is seen by the next lookup (the layout is rebuilt), also
    # when the changed entry shares its cell with entries already laid out.
    rng = np.random.default_rng(3)
    entries, index = _crowded_index(rng, 500)
    m = np.array([(p.i1, p.i2, p.sigma1, p.sigma2) for _, p in entries])
    model_id, p = entries[17]
    assert (model_id, (0, 1)) in {(h.model_id, h.pair) for h in index.query(p.i1, p.i2)}
    index.discard(model_id)
    kept = [e for e in entries if e[0] != model_id]
    expected = _brute_force(kept, np.delete(m, 17, axis=0), p.i1, p.i2, 3.0)
    assert {(h.model_id, h.pair) for h in index.query(p.i1, p.i2)} == expected.keys()
    index.insert(9999, "near", [PairInvariants(0, 1, p.i1, p.i2, p.sigma1, p.sigma2)])
    hits = index.query(p.i1, p.i2)
    assert hits[0][:4] == (9999, "near", (0, 1), False) and hits[0].distance == 0.0
    assert {(h.model_id, h.pair) for h in hits} == expected.keys() | {(9999, (0, 1))}
    assert len(index) == 500 and index.stats().models == 500


def test_stats_count_levels_cells_and_the_fullest_cell():
    index = InvariantIndex(reach=3.0)
    # Two equal entries, whose boxes cover the same cells; the third has a
    # tolerance 1000x wider (another level) and lies far away.
    index.insert(1, "a", [PairInvariants(0, 1, 10.0, 20.0, 0.01, 0.01)])
    index.insert(2, "b", [PairInvariants(0, 1, 10.0, 20.0, 0.01, 0.01)])
    one = index.stats()
    assert (one.entries, one.models, one.levels, one.max_cell) == (2, 2, 1, 2)
    # A box as wide as its level's cells overlaps 2 or 3 of them on each axis.
    assert one.cells in (4, 6, 9)
    index.insert(3, "c", [PairInvariants(0, 1, -40.0, 70.0, 10.0, 10.0)])
    both = index.stats()
    assert (both.entries, both.models, both.levels, both.max_cell) == (3, 3, 2, 2)
    assert both.cells - one.cells in (4, 6, 9)


def test_a_query_on_a_cell_border_finds_the_entry():
    # The entry's box ends exactly where the query is, on both axes.
    index = InvariantIndex(reach=3.0)
    index.insert(1, "edge", [PairInvariants(0, 1, 8.0, 2.0, 0.5, 0.25)])
    assert len(index.query(8.0 + 3.0 * 0.5 * (1 - 1e-12), 2.0 - 3.0 * 0.25 * (1 - 1e-12))) == 0  # d = 3 sqrt 2
    assert len(index.query(8.0 + 1.5 * 0.5, 2.0 - 1.5 * 0.25)) == 1
    for da, db in ((2.999, 0.0), (0.0, -2.999), (-2.999, 0.0), (0.0, 2.999)):
        assert len(index.query(8.0 + da * 0.5, 2.0 + db * 0.25)) == 1


@pytest.mark.parametrize("max_hits", [0, -2, 2.0, True])
def test_rejects_bad_max_hits(max_hits):
    with pytest.raises(InputError, match=r"max_hits must be None or a positive integer"):
        InvariantIndex().lookup([[1.0, 2.0]], max_hits=max_hits)


def test_rejects_bad_max_hits_of_a_single_query():
    with pytest.raises(InputError, match=r"max_hits must be None or a positive integer, got 0"):
        InvariantIndex().query(1.0, 2.0, max_hits=0)


@pytest.mark.parametrize("max_hits", [None, 1, 3])
def test_columns_are_the_hit_lists_flattened(max_hits):
    rng = np.random.default_rng(17)
    entries = _random_entries(rng, 800)
    index = InvariantIndex()
    for model_id, p in entries:
        index.insert(model_id, f"m{model_id}", [p])
    for model_id in (9007, 9003):  # equal distances
        index.insert(model_id, f"m{model_id}", [PairInvariants(0, 1, 5.0, 9.0, 0.1, 0.2)])
    picks = [entries[k][1] for k in rng.integers(len(entries), size=120)]
    rows = np.array([[p.i1, p.i2] for p in picks]) + rng.normal(0, 1.5, (120, 2)) * [[p.sigma1, p.sigma2] for p in picks]
    rows[::2] = rows[::2, ::-1]
    rows[::11] = [5.05, 9.1]
    rows[3] = [1e6, -1e6]  # no hit
    for kind, queries in (("I", rows), ("S", np.column_stack([rows.sum(axis=1), rows.prod(axis=1)])[1::2]),
                          ("I", rows[:3]), ("I", np.zeros((0, 2)))):
        lists = index.lookup(queries, kind, 3.0, max_hits)
        columns = index.lookup_columns(queries, kind, 3.0, max_hits)
        flat = [(n, h) for n, hits in enumerate(lists) for h in hits]
        assert columns.owner.tolist() == [n for n, _ in flat]
        assert columns.model_id.tolist() == [h.model_id for _, h in flat]
        assert [tuple(p) for p in columns.pair.tolist()] == [h.pair for _, h in flat]
        assert columns.unordered.tolist() == [h.swapped is None for _, h in flat]
        assert columns.swapped.tolist() == [bool(h.swapped) for _, h in flat]
        assert columns.distance.tolist() == [h.distance for _, h in flat]  # to the last bit
        assert columns.labels == {h.model_id: h.label for _, h in flat}
        of = index_module.HitColumns.of(lists)
        assert all(np.array_equal(x, y) for x, y in zip(of[:-1], columns[:-1])) and of.labels == columns.labels
    assert len(flat) == 0 and sum(map(len, index.lookup(rows, "I", 3.0, max_hits))) > 50
