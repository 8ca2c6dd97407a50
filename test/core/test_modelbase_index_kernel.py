"""The compiled index-lookup kernel (``_kernels/index_lookup.cpp``) and the vectorised probe against their references.

The kernel computes the reference's distances with the same IEEE expressions
and sorts the hits by the same keys, so its columns are compared exactly with
``index._batch_columns`` on the numpy path; that path's probe, all rows at
once, is compared with the cells a lookup of one row probes.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from invariant_recognition import _lookup_kernel as kernel
from invariant_recognition.modelbase import InvariantIndex, PairInvariants
from invariant_recognition.modelbase import index as index_module


def _index(rng: np.random.Generator, count: int) -> tuple[InvariantIndex, list[PairInvariants]]:
    """``count`` one-pair models of heavy-tailed invariants and tolerances over two decades (several levels),
    and three models sharing two pairs (equal distances)."""
    index = InvariantIndex()
    pairs = []
    for model_id in range(count):
        i1, i2 = rng.standard_t(2, 2) * 10.0
        rel = 10 ** rng.uniform(-3, -1)
        pair = PairInvariants(0, 1, i1, i2, rel * max(abs(i1), 1), rel * max(abs(i2), 1))
        index.insert(model_id, f"m{model_id}", [pair])
        pairs.append(pair)
    same = [PairInvariants(0, 1, 5.0, 9.0, 0.1, 0.2), PairInvariants(1, 2, 5.0, 9.0, 0.1, 0.2)]
    for model_id in (9007, 9003, 9005):
        index.insert(model_id, f"z{9010 - model_id}", same)  # labels in the other order than the ids
    return index, pairs


def _rows(rng: np.random.Generator, pairs: list[PairInvariants], count: int) -> list[list[float]]:
    """Queries near stored pairs (half of them in swapped order), some on the shared pairs, one with no hit."""
    picks = [pairs[k] for k in rng.integers(len(pairs), size=count)]
    rows = np.array([[p.i1, p.i2] for p in picks]) + rng.normal(0, 1.5, (count, 2)) * [[p.sigma1, p.sigma2]
                                                                                      for p in picks]
    rows[::2] = rows[::2, ::-1]
    rows[::13] = [5.05, 9.1]
    rows[3] = [1e6, -1e6]
    return rows.tolist()


def _columns(layout, values, limit, max_hits, compiled):
    with index_module._switch.use(compiled):
        return index_module._batch_columns(layout, values, limit, max_hits)


def test_the_lookup_kernel_is_built() -> None:
    assert index_module._switch.available() and kernel.batch_hits is not None


@pytest.mark.parametrize("max_hits", [None, 1, 3, 16])
@pytest.mark.parametrize("seed", [1, 2])
def test_kernel_columns_equal_the_numpy_reference(seed: int, max_hits: int | None) -> None:
    rng = np.random.default_rng(seed)
    index, pairs = _index(rng, 3000)
    layout = index._current_layout()
    assert layout.packed is not None and len(layout.levels) >= 2
    values = _rows(rng, pairs, 400)
    for limit in (9.0, 1.0, 0.0):
        reference = _columns(layout, values, limit, max_hits, False)
        compiled = _columns(layout, values, limit, max_hits, True)
        for ours, theirs in zip(compiled, reference):
            assert ours.dtype == theirs.dtype and np.array_equal(ours, theirs)
    # Many hits compared, and (where a row keeps more than one) equal distances among them.
    owner, squared, _, _ = _columns(layout, values, 9.0, max_hits, False)
    assert len(owner) > 300
    assert max_hits == 1 or ((owner[1:] == owner[:-1]) & (squared[1:] == squared[:-1])).any()


def test_kernel_orders_equal_distances_by_model_then_pair() -> None:
    index, _ = _index(np.random.default_rng(3), 10)
    layout = index._current_layout()
    owner, squared, positions, _ = _columns(layout, [[5.05, 9.1], [9.1, 5.05]], 9.0, None, True)
    found = [(layout.ids[p], layout.pairs[p]) for p in positions.tolist()]
    expected = [(9003, (0, 1)), (9003, (1, 2)), (9005, (0, 1)), (9005, (1, 2)), (9007, (0, 1)), (9007, (1, 2))]
    assert owner.tolist() == [0] * 6 + [1] * 6 and found == expected * 2 and len(set(squared.tolist())) == 1


def test_lookups_through_the_kernel_are_the_hits_of_one_row_at_a_time() -> None:
    rng = np.random.default_rng(4)
    index, pairs = _index(rng, 1500)
    values = _rows(rng, pairs, 200)
    together = index.lookup(values, "I", 3.0, 5)
    assert together == [index.query(q1, q2, 3.0, max_hits=5) for q1, q2 in values]
    assert sum(map(len, together)) > 100


def _probed_one_by_one(layout, values):
    """The cells :meth:`InvariantIndex._query` probes, row by row and level by level."""
    starts, stops, owners = [], [], []
    for n, (q1, q2) in enumerate(values):
        hi, lo = (q1, q2) if q1 >= q2 else (q2, q1)
        for inv, cells in layout.levels:
            cell = cells.get(math.floor(math.asinh(hi) * inv) * index_module._KEY + math.floor(math.asinh(lo) * inv))
            if cell is not None:
                start, stop = divmod(cell, index_module._SPAN)
                starts.append(start)
                stops.append(stop)
                owners.append(n)
    return starts, [b - a for a, b in zip(starts, stops)], owners


@pytest.mark.parametrize("tables", [True, False])
def test_probe_of_all_rows_finds_the_cells_of_one_row_at_a_time(tables: bool) -> None:
    rng = np.random.default_rng(6)
    index, pairs = _index(rng, 2000)
    layout = index._current_layout()
    if not tables:  # every level through its dict, as where the codes would not fit in int64
        layout = dataclasses.replace(layout, tables=(None,) * len(layout.levels))
    values = _rows(rng, pairs, 300) + [[0.0, -0.0], [-3.5, -3.5]]
    first, lengths, owners = index_module._probe(layout, values)
    starts, counts, rows = _probed_one_by_one(layout, values)
    assert first.tolist() == starts and lengths.tolist() == counts and owners.tolist() == rows
    assert len(set(rows)) > 250


def test_a_level_whose_codes_would_overflow_has_no_table() -> None:
    a = np.array([-(2**40), 2**40], dtype=np.int64)
    b = np.array([-(2**40), 2**40], dtype=np.int64)
    mine = np.ones(2, dtype=bool)
    assert index_module._cell_table(a, b, mine, np.array([0, 1]), np.array([1, 2])) is None
    table = index_module._cell_table(a // 2**30, b // 2**30, mine, np.array([0, 1]), np.array([1, 2]))
    assert table is not None and table.codes.tolist() == [0, 2048 * 2049 + 2048]
