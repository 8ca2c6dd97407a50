"""In-memory hash index of pair invariants (Forsyth et al. §III-A "Model Matching").

Hash space.  A pair's invariants ``(I1, I2)`` are mapped to
``u = asinh(I)`` (monotone; about ``sign(I) log 2|I|`` for large ``|I|``, so
an error proportional to the invariant becomes about constant in ``u``) and
sorted, ``(u_hi, u_lo) = (max, min)``.  The sorted pair is order-free (it
carries the same information as ``(S1, S2)``: the unordered roots of
``t^2 - S1 t + S2``), so a pair of image conics hashes to the same place
whichever conic comes first.

Levels and cells.  Each entry has a tolerance box: half-width ``w`` in
``u`` on both axes, the widest ``u`` extent of ``reach * sigma`` in ``I``
at :attr:`InvariantIndex.reach` standard deviations.  Entries of similar
``w`` share a grid (a "level": ``k = ceil(s log2 w)``, ``s`` =
:data:`_STEPS_PER_OCTAVE` = 0.5, so ``w`` within a factor of 4), whose
square cells are as wide as its widest box (times :data:`_CELL_SCALE`).
An entry is copied into every cell of its level that its box overlaps (at
most 3 x 3).  A lookup then probes exactly one cell per level, the one
that holds the query's ``(u_hi, u_lo)``: every entry whose box holds the
query is there.  So a lookup costs one hash probe per level plus the
entries of that cell, whatever the size of the base; the candidates are
the entries whose boxes come within one cell of the query (at 100 000
entries and 1 % tolerance a one-hit lookup reaches a median of 3).

Layout.  Inserts and discards only record the entries; the first lookup
after a change lays all of them out afresh (:class:`_Layout`; ~0.2-0.3 s at
100 000 entries in bench_modelbase), the copies sorted by ``(level, a, b)``
into one flat float64 array, so a cell's entries are one contiguous run,
and per level a dict from the cell to that run.  A lookup touches a few
Python objects: the dict slot, one slice of the array, and the hits' ids,
labels and pairs.  (An earlier layout stored each entry once, in rows of
``u_hi`` sorted by ``u_lo``, and bisected each of up to three rows per
level: at 100 000 entries its one-hit lookups took 2.3-3.0x as long as at
10, against 1.75-2.45x for the copies, measured on the one-hit lookups of
a mixed stream; on a stream of distinct one-hit lookups the copies take
1.46-1.56x.)

Candidates.  A lookup that reaches at least :data:`_VECTOR_MIN` entries
computes the distances of all of them with a few numpy operations on the
slices and builds :class:`Hit` records only for the survivors (only for the
nearest ``max_hits`` when that is given); one reaching fewer runs the same
arithmetic in plain floats over the entries' values (cheaper below that
size).  Both paths evaluate the same IEEE expressions in the same order, so
their answers are identical.  A lookup of at least :data:`_BATCH_MIN` rows
takes them together (:func:`_batch_columns`): every row's cells found at
once in per-level tables of sorted cell codes, the distances of all their
entries computed together; the compiled kernel
(``_kernels/index_lookup.cpp``) does the same row by row, with the same
expressions and order.

Distance.  A candidate is a hit when its distance, in units of its own
tolerance,

    d = sqrt(((q1 - I1) / sigma1)^2 + ((q2 - I2) / sigma2)^2)

is at most ``max_distance`` (``<= reach``), taking the better of the two
assignments of the query to the model's conics.  Queries are ``(I1, I2)``
(ordered: the hit says whether the query's conics are the model's pair
swapped) or ``(S1, S2)`` (order-free: ``swapped`` is None).  Hits come
nearest first; equal distances are ordered by model id, label, then pair.
"""

from __future__ import annotations

import functools
import itertools
import math
import operator
from array import array
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._checks import positive
from .._kernel_switch import KernelSwitch
from ..errors import InputError
from .model import PairInvariants

__all__ = ["DEFAULT_REACH", "QUERY_KINDS", "Hit", "HitColumns", "IndexStats", "InvariantIndex",
           "invariants_from_symmetric"]

#: Largest lookup distance (in standard deviations) an index guarantees by default.
DEFAULT_REACH = 3.0

#: ``"I"``: rows are ordered ``(I1, I2)``; ``"S"``: rows are ``(S1, S2)``.
QUERY_KINDS = ("I", "S")

#: Levels per factor of two in box width (a level holds widths within a
#: factor 2^(1/steps)): more levels fit the cells closer to the boxes, at
#: the cost of a probe each.  Medians of one-hit lookups at 100 000
#: bench_modelbase models (1 %), one process, cell layout: 0.5 (2 levels):
#: 7.4-7.5 us; 0.25 (2 levels): 7.3-7.4; 0.125 (1 level): 7.4-7.7.
_STEPS_PER_OCTAVE = 0.5

#: Cell size of a level in units of its widest box half-width.  Medians of
#: one-hit lookups at 100 000 bench_modelbase models (1 %), one process:
#: 0.5: 7.2-7.5 us, 0.7: 7.5-7.6, 1: 7.4-7.5, 1.5: 8.5-8.8, 2: 9.1-9.3.
#: Below 1 the copies multiply (up to (2 / scale + 1)^2 an entry) for no gain.
_CELL_SCALE = 1.0

#: Cell ``(a, b)`` of a level is the dict key ``a * _KEY + b`` (unique:
#: ``|a|, |b| <= asinh(max float) / _MIN_WIDTH < 2^50``), its run of slots
#: ``(start, stop)`` the value ``start * _SPAN + stop`` (an int is one
#: object for a lookup to touch, a tuple three).
_KEY = 2**52
_SPAN = 2**40

#: Narrowest box half-width in u (tolerances below ~1e-12 count as this).
_MIN_WIDTH = 2.0**-40

#: Candidate count from which a lookup computes distances with numpy over
#: the array instead of a Python loop.  Measured on bench_modelbase's
#: queries at 100 000 models and 1 % tolerance (Hit records included):
#: 16-31 candidates 12.6 us (loop) / 18.6 us (numpy), 32-47 16.7 / 19.6,
#: 48-63 22.6 / 21.4, 64-79 28.7 / 22.7.
_VECTOR_MIN = 48

#: A lookup of at least this many rows computes the distances of all rows' candidates together
#: (:func:`_hits_batch`); fewer rows go one at a time.
_BATCH_MIN = 8

_switch = KernelSwitch("_lookup_kernel", __name__, "looking up on the numpy path")


class Hit(NamedTuple):
    """One model pair matched by a query row.

    ``pair = (i, j)``: the model's conics (``i < j``).  ``swapped``: False
    when the query's first conic is the model's ``i``, True when it is ``j``,
    None for order-free ``(S1, S2)`` queries.  ``distance``: in units of the
    model's tolerance (see the module docstring).
    """

    model_id: int
    label: str
    pair: tuple[int, int]
    swapped: bool | None
    distance: float


class HitColumns(NamedTuple):
    """The hits of a lookup's rows as columns, in the order of its lists flattened (row by row, nearest first).

    Per hit: ``owner`` (k,) its query row, ``model_id`` (k,), ``pair`` (k, 2) the model's conics ``(i, j)``,
    ``swapped`` (k,) bool (False where ``unordered``), ``unordered`` (k,) bool (an order-free query's hit,
    ``Hit.swapped`` None), ``distance`` (k,); ``labels``: model id -> label of the models hit.  For a
    consumer that reads a frame's hits as arrays: the hit records are never built.
    """

    owner: np.ndarray
    model_id: np.ndarray
    pair: np.ndarray
    swapped: np.ndarray
    unordered: np.ndarray
    distance: np.ndarray
    labels: dict[int, str]

    @classmethod
    def of(cls, hits: Sequence[Sequence[Hit]]) -> HitColumns:
        """The columns of hit lists, one list per query row (:meth:`InvariantIndex.lookup`'s answer)."""
        flat = [hit for row in hits for hit in row]
        owner = np.repeat(np.arange(len(hits), dtype=np.intp), [len(row) for row in hits])
        if not flat:
            return cls(owner, np.zeros(0, dtype=np.int64), np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=bool),
                       np.zeros(0, dtype=bool), np.zeros(0), {})
        ids, labels, pairs, swapped, distances = zip(*flat)
        return cls(owner, np.array(ids, dtype=np.int64), np.array(pairs, dtype=np.int64).reshape(-1, 2),
                   np.array([bool(x) for x in swapped], dtype=bool), np.array([x is None for x in swapped], dtype=bool),
                   np.array(distances, dtype=float), dict(zip(ids, labels)))


@dataclass(frozen=True)
class IndexStats:
    """Shape of an index: entries (pairs), models, levels, cells, fullest cell."""

    entries: int
    models: int
    levels: int
    cells: int
    max_cell: int


class _Level(NamedTuple):
    """One grid of a layout.

    ``inv_size``: ``1 / h`` for its cells of size ``h`` in ``u`` (both
    axes): cell ``(a, b) = (floor(u_hi / h), floor(u_lo / h))``.
    ``cells``: ``a * _KEY + b -> start * _SPAN + stop``, the slots of the
    layout's ``values`` that hold the entries whose tolerance box overlaps
    the cell.
    """

    inv_size: float
    cells: dict[int, int]


class _CellTable(NamedTuple):
    """A level's occupied cells as arrays, for probing many rows at once (:func:`_probe`).

    Cell ``(a, b)`` with ``a_min <= a <= a_max`` and ``b_min <= b <= b_max``
    has the code ``(a - a_min) * b_span + (b - b_min)``; ``codes`` (c,)
    ascending, ``starts`` and ``stops`` (c,) its run of slots, as the
    level's ``cells`` hold them.
    """

    a_min: int
    a_max: int
    b_min: int
    b_max: int
    b_span: int
    codes: np.ndarray
    starts: np.ndarray
    stops: np.ndarray


class _Packed(NamedTuple):
    """A layout's levels and cells as the compiled lookup kernel takes them (``_kernels/index_lookup.cpp``).

    ``inv`` (L,): each level's ``1 / h``; ``levels`` (L, 5) int64: its
    :class:`_CellTable` box ``a_min, a_max, b_min, b_max, b_span``;
    ``cell_bounds`` (L + 1,): level ``l``'s cells are
    ``codes[cell_bounds[l]:cell_bounds[l + 1]]`` with their slot runs
    ``starts``, ``stops``; ``ties`` (entries, 4) int64: per entry its model
    id, label rank (labels in sorted order) and pair, the order of equal
    distances.
    """

    inv: np.ndarray
    levels: np.ndarray
    cell_bounds: np.ndarray
    codes: np.ndarray
    starts: np.ndarray
    stops: np.ndarray
    ties: np.ndarray


@dataclass(frozen=True, slots=True)
class _Layout:
    """Every entry of an index, copied into every cell its box overlaps.

    ``values``: 5 float64 a slot, ``I1, I2, 1/sigma1, 1/sigma2, position``
    (positions are exact in float64), slots sorted by ``(level, a, b)`` so
    each cell's entries are one contiguous run; ``grid``: the same numbers
    as a ``(slots, 5)`` array (a view) for the numpy path.  ``ids``,
    ``labels``, ``pairs``: ``model_id``, label and ``(i, j)`` by position
    (each entry once); ``id_array``, ``pair_array``: the ids (n,) and pairs
    (n, 2) as arrays.  ``levels``: by ascending cell size; ``tables``: per
    level its cells as a :class:`_CellTable` (None where the codes would not
    fit in int64: that level is probed through its dict); ``packed``: the
    same for the compiled kernel (None where a level has no table).
    ``cells``, ``max_cell``: occupied cells and the most entries in one
    (statistics).
    """

    values: array
    grid: np.ndarray
    ids: list[int]
    labels: list[str]
    pairs: list[tuple[int, int]]
    id_array: np.ndarray
    pair_array: np.ndarray
    levels: tuple[_Level, ...]
    tables: tuple[_CellTable | None, ...]
    cells: int
    max_cell: int
    packed: _Packed | None = None


class InvariantIndex:
    """Hash of model pair invariants with neighbour-cell probing.

    ``reach``: the largest ``max_distance`` a lookup may ask for, in
    standard deviations; it sets the cell sizes.  Lookups after a change
    first rebuild the layout (see the module docstring); lookups do not
    change the index otherwise.
    """

    def __init__(self, reach: float = DEFAULT_REACH) -> None:
        positive(reach, "index reach", "number of standard deviations")
        self.reach = float(reach)
        self.clear()

    def clear(self) -> None:
        """Drop every entry."""
        # Per slot: _ids, _names, _pairs[slot] = model_id, label, (i, j);
        # _records[8 slot: 8 slot + 8] = I1, I2, 1/sigma1, 1/sigma2, k,
        # u_hi, u_lo, width (see _lay_out); _live[slot] = 1 (0 for a free
        # slot).
        self._ids: list[int | None] = []
        self._names: list[str | None] = []
        self._pairs: list[tuple[int, int] | None] = []
        self._records = array("d")
        self._live = bytearray()
        self._free: list[int] = []
        self._where: dict[int, list[int]] = {}
        self._labels: dict[int, str] = {}
        self._entries = 0
        self._layout: _Layout | None = None

    def __len__(self) -> int:
        """Number of indexed pairs."""
        return self._entries

    def __contains__(self, model_id: object) -> bool:
        return model_id in self._labels

    def insert(self, model_id: int, label: str, pairs: Iterable[PairInvariants]) -> None:
        """Index every pair of model ``model_id`` (replacing what it had)."""
        self.discard(model_id)
        slots = []
        for p in pairs:
            k, width = self._level_of(p)
            # The query side computes u with the same math.asinh.
            record = array("d", (p.i1, p.i2, 1.0 / p.sigma1, 1.0 / p.sigma2, k,
                                 math.asinh(max(p.i1, p.i2)), math.asinh(min(p.i1, p.i2)), width))
            pair = _PAIRS.setdefault((p.i, p.j), (p.i, p.j))
            if self._free:
                slot = self._free.pop()
                self._ids[slot], self._names[slot], self._pairs[slot] = model_id, label, pair
                self._records[8 * slot: 8 * slot + 8] = record
                self._live[slot] = 1
            else:
                slot = len(self._ids)
                self._ids.append(model_id)
                self._names.append(label)
                self._pairs.append(pair)
                self._records.extend(record)
                self._live.append(1)
            slots.append(slot)
        self._where[model_id] = slots
        self._labels[model_id] = label
        self._entries += len(slots)
        self._layout = None

    def discard(self, model_id: int) -> bool:
        """Drop model ``model_id`` from the index; False when it was not there."""
        slots = self._where.pop(model_id, None)
        if slots is None:
            return False
        del self._labels[model_id]
        for slot in slots:
            self._ids[slot] = self._names[slot] = self._pairs[slot] = None
            self._live[slot] = 0
            self._free.append(slot)
        self._entries -= len(slots)
        self._layout = None
        return True

    def stats(self) -> IndexStats:
        """Counts describing the index (for diagnostics and benchmarks)."""
        layout = self._current_layout()
        return IndexStats(self._entries, len(self._labels), len(layout.levels), layout.cells, layout.max_cell)

    def query(self, q1: float, q2: float, max_distance: float = DEFAULT_REACH, ordered: bool = True,
              max_hits: int | None = None) -> list[Hit]:
        """Hits for one pair of invariants ``(q1, q2)``, nearest first.

        ``ordered``: ``(q1, q2)`` is ``(I1, I2)`` of the query's conics in
        order; when False the assignment is unknown and ``swapped`` is None.
        ``max_hits``: keep only the nearest that many (None: all).
        """
        self._check_distance(max_distance)
        self._check_max_hits(max_hits)
        if not (math.isfinite(q1) and math.isfinite(q2)):
            raise InputError(f"query invariants must be finite, got ({q1}, {q2})")
        return self._query(self._current_layout(), q1, q2, max_distance * max_distance, ordered, max_hits)

    def lookup(self, invariants: np.ndarray | Sequence[Sequence[float]], kind: str = "I",
               max_distance: float = DEFAULT_REACH, max_hits: int | None = None) -> list[list[Hit]]:
        """Hits for each row of an ``(n, 2)`` array, one list per row, nearest first.

        ``kind``: ``"I"`` for ordered ``(I1, I2)`` rows, ``"S"`` for
        order-free ``(S1, S2)`` rows.  ``max_hits``: keep only the nearest
        that many per row (None: all); the same as cutting each full answer.
        """
        values = self._query_rows(invariants, kind, max_distance, max_hits)
        layout = self._current_layout()
        limit = max_distance * max_distance
        ordered = kind == "I"
        if len(values) < _BATCH_MIN:
            query = self._query
            return [query(layout, q1, q2, limit, ordered, max_hits) for q1, q2 in values]
        return _hits_batch(layout, values, limit, ordered, max_hits)

    def lookup_columns(self, invariants: np.ndarray | Sequence[Sequence[float]], kind: str = "I",
                       max_distance: float = DEFAULT_REACH, max_hits: int | None = None) -> HitColumns:
        """:meth:`lookup`'s hits as :class:`HitColumns` (the same hits in the same order)."""
        values = self._query_rows(invariants, kind, max_distance, max_hits)
        layout = self._current_layout()
        owner, squared, positions, flags = _batch_columns(layout, values, max_distance * max_distance, max_hits)
        ids = layout.id_array[positions]
        models, first = np.unique(ids, return_index=True)
        labels = dict(zip(models.tolist(), map(layout.labels.__getitem__, positions[first].tolist())))
        unordered = np.full(len(owner), kind != "I")
        return HitColumns(owner, ids, layout.pair_array[positions], flags & ~unordered, unordered, np.sqrt(squared),
                          labels)

    def _query_rows(self, invariants: np.ndarray | Sequence[Sequence[float]], kind: str, max_distance: float,
                    max_hits: int | None) -> list[list[float]]:
        """The checked query rows as ``(q1, q2)`` lists (``(S1, S2)`` rows turned into ``(I_hi, I_lo)``)."""
        if kind not in QUERY_KINDS:
            raise InputError(f"query kind must be one of {', '.join(QUERY_KINDS)}, got {kind!r}")
        self._check_distance(max_distance)
        self._check_max_hits(max_hits)
        rows = np.asarray(invariants, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != 2:
            raise InputError(f"query invariants must have shape (n, 2), got {rows.shape}")
        values = rows.tolist()
        if not all(map(math.isfinite, itertools.chain.from_iterable(values))):
            bad = next(n for n, row in enumerate(values) if not all(map(math.isfinite, row)))
            raise InputError(f"query invariants must be finite, row {bad} is {values[bad]}")
        if kind == "S":
            values = invariants_from_symmetric(rows).tolist()
        return values

    def _check_distance(self, max_distance: float) -> None:
        if not (isinstance(max_distance, (int, float)) and 0 <= max_distance <= self.reach):
            raise InputError(f"max_distance must be in [0, {self.reach:g}] (the index reach), got {max_distance!r}")

    @staticmethod
    def _check_max_hits(max_hits: int | None) -> None:
        if max_hits is not None and (isinstance(max_hits, bool) or not isinstance(max_hits, int) or max_hits < 1):
            raise InputError(f"max_hits must be None or a positive integer, got {max_hits!r}")

    def _current_layout(self) -> _Layout:
        layout = self._layout
        if layout is None:
            layout = self._layout = _lay_out(self._records, self._live, (self._ids, self._names, self._pairs))
        return layout

    @staticmethod
    def _query(layout: _Layout, q1: float, q2: float, limit: float, ordered: bool,
               max_hits: int | None) -> list[Hit]:
        hi, lo = (q1, q2) if q1 >= q2 else (q2, q1)
        u_hi, u_lo = math.asinh(hi), math.asinh(lo)
        floor = math.floor
        ranges: list[tuple[int, int]] = []
        count = 0
        for inv, cells in layout.levels:
            # One cell per level: every entry whose box holds the query was
            # copied into the cell that holds the query.
            cell = cells.get(floor(u_hi * inv) * _KEY + floor(u_lo * inv))
            if cell is not None:
                start, stop = divmod(cell, _SPAN)
                ranges.append((start, stop))
                count += stop - start
        if count >= _VECTOR_MIN:
            return _hits_vectorised(layout, ranges, q1, q2, limit, ordered, max_hits)
        if count:
            return _hits_loop(layout, ranges, q1, q2, limit, ordered, max_hits)
        return []

    def _level_of(self, pair: PairInvariants) -> tuple[int, float]:
        """Grid number ``k`` (see :class:`_Level`) and box half-width in ``u`` of ``pair``."""
        width = 0.0
        for value, sigma in ((pair.i1, pair.sigma1), (pair.i2, pair.sigma2)):
            u = math.asinh(value)
            reach = self.reach * sigma
            width = max(width, math.asinh(value + reach) - u, u - math.asinh(value - reach))
        # A hair wider, so rounding at a cell border cannot lose a hit.
        width = max(width * (1.0 + 1e-9), _MIN_WIDTH)
        return math.ceil(_STEPS_PER_OCTAVE * math.log2(width)), width


#: One tuple object per conic pair ``(i, j)``, shared by every entry (fewer
#: objects for a lookup to touch).
_PAIRS: dict[tuple[int, int], tuple[int, int]] = {}

#: ``_make_hit(fields)``: a :class:`Hit` from a 5-tuple without a Python-level call.
_make_hit = functools.partial(tuple.__new__, Hit)


def _lay_out(records: array, live: bytearray, columns: tuple[list, list, list]) -> _Layout:
    """The :class:`_Layout` of the live slots.

    ``records``: 8 float64 a slot (``I1, I2, 1/sigma1, 1/sigma2, k, u_hi,
    u_lo, width``); ``live``: 1 for a slot in use; ``columns``: model ids,
    labels and pairs by slot.
    """
    slots = np.flatnonzero(np.frombuffer(live, dtype=np.uint8))
    if not len(slots):
        return _Layout(array("d"), np.zeros((0, 5)), [], [], [], np.zeros(0, dtype=np.int64),
                       np.zeros((0, 2), dtype=np.int64), (), (), 0, 0)
    table = np.frombuffer(records, dtype=np.float64).reshape(-1, 8)[slots]
    n = len(slots)
    by_position = slots.tolist()
    ids, labels, pairs = (list(map(column.__getitem__, by_position)) for column in columns)
    width = table[:, 7]
    keys, level = np.unique(table[:, 4], return_inverse=True)
    widest = np.zeros(len(keys))
    np.maximum.at(widest, level, width)
    inv_sizes = 1.0 / (_CELL_SCALE * widest)
    inv = inv_sizes[level]
    # The cells each box covers: [a0, a1] x [b0, b1] (floor(u * inv), as a lookup computes it).
    u_hi, u_lo = table[:, 5], table[:, 6]
    a0, a1 = np.floor((u_hi - width) * inv).astype(np.int64), np.floor((u_hi + width) * inv).astype(np.int64)
    b0, b1 = np.floor((u_lo - width) * inv).astype(np.int64), np.floor((u_lo + width) * inv).astype(np.int64)
    rows_a, rows_b = a1 - a0 + 1, b1 - b0 + 1
    copies = rows_a * rows_b
    entry = np.repeat(np.arange(n), copies)
    within = np.arange(len(entry)) - np.repeat(np.cumsum(copies) - copies, copies)
    cell_a = a0[entry] + within // rows_b[entry]
    cell_b = b0[entry] + within % rows_b[entry]
    cell_level = level[entry]
    # By (level, a, b), and by position within a cell (lexsort is stable).
    order = np.lexsort((cell_b, cell_a, cell_level))
    entry, cell_a, cell_b, cell_level = entry[order], cell_a[order], cell_b[order], cell_level[order]
    grid = np.empty((len(entry), 5))
    grid[:, :4] = table[entry, :4]
    grid[:, 4] = entry
    values = array("d", grid.tobytes())
    changed = (cell_level[1:] != cell_level[:-1]) | (cell_a[1:] != cell_a[:-1]) | (cell_b[1:] != cell_b[:-1])
    starts = np.flatnonzero(np.concatenate(([True], changed)))
    stops = np.append(starts[1:], len(entry))
    cells: list[dict[int, int]] = [{} for _ in keys]
    for first, stop, lv, ca, cb in zip(starts.tolist(), stops.tolist(), cell_level[starts].tolist(),
                                       cell_a[starts].tolist(), cell_b[starts].tolist()):
        cells[lv][ca * _KEY + cb] = first * _SPAN + stop
    by_size = np.argsort(widest).tolist()
    grids = tuple(_Level(float(inv_sizes[lv]), cells[lv]) for lv in by_size)
    tables = tuple(_cell_table(cell_a[starts], cell_b[starts], cell_level[starts] == lv, starts, stops)
                   for lv in by_size)
    max_cell = int((stops - starts).max())
    id_array, pair_array = np.array(ids, dtype=np.int64), np.array(pairs, dtype=np.int64).reshape(-1, 2)
    packed = None
    if all(table is not None for table in tables):
        rank = {label: k for k, label in enumerate(sorted(set(labels)))}
        ties = np.column_stack([id_array, np.array([rank[label] for label in labels], dtype=np.int64), pair_array])
        packed = _packed(grids, [t for t in tables if t is not None], ties)
    return _Layout(values, np.frombuffer(values, dtype=np.float64).reshape(-1, 5), ids, labels, pairs, id_array,
                   pair_array, grids, tables, len(starts), max_cell, packed)


def _packed(levels: Sequence[_Level], tables: Sequence[_CellTable], ties: np.ndarray) -> _Packed:
    """The :class:`_Packed` form of a layout's ``levels`` and their ``tables``."""
    return _Packed(np.array([level.inv_size for level in levels], dtype=np.float64),
                   np.array([(t.a_min, t.a_max, t.b_min, t.b_max, t.b_span) for t in tables], dtype=np.int64),
                   np.concatenate([[0], np.cumsum([len(t.codes) for t in tables])]).astype(np.int64),
                   np.concatenate([t.codes for t in tables]).astype(np.int64),
                   np.concatenate([t.starts for t in tables]).astype(np.int64),
                   np.concatenate([t.stops for t in tables]).astype(np.int64), ties)


def _cell_table(cell_a: np.ndarray, cell_b: np.ndarray, mine: np.ndarray, starts: np.ndarray,
                stops: np.ndarray) -> _CellTable | None:
    """The :class:`_CellTable` of the cells ``mine`` of the layout's cells (``cell_a``, ``cell_b``, ``starts``,
    ``stops`` per cell, sorted by ``(level, a, b)``); None when its codes would not fit in int64."""
    a, b = cell_a[mine], cell_b[mine]
    a_min, a_max, b_min, b_max = int(a.min()), int(a.max()), int(b.min()), int(b.max())
    b_span = b_max - b_min + 1
    if (a_max - a_min + 1) * b_span >= 2**62:
        return None
    # Sorted by (a, b) within the level: the codes ascend.
    return _CellTable(a_min, a_max, b_min, b_max, b_span, (a - a_min) * b_span + (b - b_min), starts[mine],
                      stops[mine])


def _hits_loop(layout: _Layout, ranges: list[tuple[int, int]], q1: float, q2: float, limit: float, ordered: bool,
               max_hits: int | None) -> list[Hit]:
    """Hits among the slots of ``ranges`` within ``limit`` (= d_max^2), nearest first, in plain floats."""
    values, ids, labels, pairs = layout.values, layout.ids, layout.labels, layout.pairs
    found = []
    for start, stop in ranges:
        numbers = iter(values[5 * start: 5 * stop])
        for m1, m2, w1, w2, p in zip(numbers, numbers, numbers, numbers, numbers):
            x, y = (q1 - m1) * w1, (q2 - m2) * w2
            direct = x * x + y * y
            x, y = (q2 - m1) * w1, (q1 - m2) * w2
            swap = x * x + y * y
            if direct <= swap:
                if direct <= limit:
                    k = int(p)
                    found.append((direct, ids[k], labels[k], pairs[k], False))
            elif swap <= limit:
                k = int(p)
                found.append((swap, ids[k], labels[k], pairs[k], True))
    return _sorted_hits(found, ordered, max_hits)


def _scaled_distances(queries: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Squared distances, in tolerances, of queries to index rows: ``(direct, swapped, best)``, each (R,).

    ``queries`` (2, 1 or R, 2): ``[0]`` each query's ``(I1, I2)`` as given,
    ``[1]`` swapped; ``rows``: the index rows (``I1, I2``, inverse
    tolerances, ...).  ``best`` takes the direct distance on ties, as the
    row-by-row lookup does.
    """
    x = queries - rows[None, :, :2]
    x *= rows[None, :, 2:4]
    x *= x
    sums = x[..., 0] + x[..., 1]
    return sums[0], sums[1], np.minimum(sums[0], sums[1])


def _hits_vectorised(layout: _Layout, ranges: list[tuple[int, int]], q1: float, q2: float, limit: float,
                     ordered: bool, max_hits: int | None) -> list[Hit]:
    """As :func:`_hits_loop`, with the distances computed by numpy over the slots.

    The same IEEE expressions (``x * x + y * y`` with ``x = (q - I) /
    sigma``; the direct assignment kept on ties; ``sqrt`` correctly rounded
    in both), so the hits are exactly those of the loop.  Only the
    survivors become Python objects.
    """
    grid = layout.grid
    if len(ranges) == 1:
        start, stop = ranges[0]
        rows = grid[start:stop]
    else:
        rows = np.concatenate([grid[start:stop] for start, stop in ranges])
    direct, swap, best = _scaled_distances(np.array(((q1, q2), (q2, q1)))[:, None, :], rows)
    keep = (best <= limit).nonzero()[0]
    count = len(keep)
    if count == 0:
        return []
    if count == 1:
        (k,) = keep.tolist()
        p = int(rows[k, 4])
        return [_make_hit((layout.ids[p], layout.labels[p], layout.pairs[p],
                           bool(swap[k] < direct[k]) if ordered else None, math.sqrt(best[k])))]
    keep = keep[best[keep].argsort()]
    squared = best[keep]
    positions = rows[keep, 4].astype(np.intp).tolist()
    ids, labels, pairs = layout.ids, layout.labels, layout.pairs
    if (squared[1:] == squared[:-1]).any():
        # Equal distances: order those by model id, label and pair, as the loop does.
        flags = (swap[keep] < direct[keep]).tolist()
        found = [(d, ids[p], labels[p], pairs[p], s) for d, p, s in zip(squared.tolist(), positions, flags)]
        return _sorted_hits(found, ordered, max_hits)
    if max_hits is not None and max_hits < count:
        keep, squared, positions, count = keep[:max_hits], squared[:max_hits], positions[:max_hits], max_hits
    distances = np.sqrt(squared).tolist()
    flags = (swap[keep] < direct[keep]).tolist() if ordered else itertools.repeat(None, count)
    if count == 1:
        (p,) = positions
        return [_make_hit((ids[p], labels[p], pairs[p], *flags, *distances))]
    pick = operator.itemgetter(*positions)
    fields = zip(pick(ids), pick(labels), pick(pairs), flags, distances)
    return list(map(tuple.__new__, itertools.repeat(Hit, count), fields))


def _batch_columns(layout: _Layout, values: list[list[float]], limit: float,
                   max_hits: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The hits of every ``(q1, q2)`` row of ``values`` as arrays ``(owner, squared, positions, swapped)``, in the
    order :meth:`InvariantIndex._query` gives them row by row.

    Each row probes its cell of every level; the candidates of all rows are gathered into one array and their
    distances computed with the same IEEE expressions as the loop (so the same hits), then sorted per row by
    squared distance, model id, label and pair, cut to ``max_hits``.  ``owner``: the row of each hit;
    ``squared``: its squared distance; ``positions``: its entry (``layout.ids`` etc.); ``swapped``: the query's
    conics are the model pair's swapped.

    The compiled kernel (``_kernels/index_lookup.cpp``) does the same where it is built and the layout packed
    (:class:`_Packed`); this code is its reference.
    """
    kernel = _switch.active
    if kernel is not None and layout.packed is not None and len(values):
        packed = layout.packed
        owner, squared, positions, flags = kernel.batch_hits(
            layout.grid, np.asarray(values, dtype=np.float64).reshape(-1, 2), packed.inv, packed.levels,
            packed.cell_bounds, packed.codes, packed.starts, packed.stops, packed.ties, limit,
            -1 if max_hits is None else max_hits)
        return owner.astype(np.intp), squared, positions.astype(np.intp), flags
    first, lengths, owners = _probe(layout, values)
    if not len(first):
        return np.zeros(0, dtype=np.intp), np.zeros(0), np.zeros(0, dtype=np.intp), np.zeros(0, dtype=bool)
    ends = np.cumsum(lengths)
    slots = np.arange(int(ends[-1]), dtype=np.intp) - np.repeat(ends - lengths - first, lengths)
    owner = np.repeat(owners, lengths)
    rows = layout.grid[slots]
    query = np.asarray(values, dtype=float)[owner]
    direct, swap, best = _scaled_distances(np.stack([query, query[:, ::-1]]), rows)
    keep = (best <= limit).nonzero()[0]
    owner, squared, positions = owner[keep], best[keep], rows[keep, 4].astype(np.intp)
    flags = swap[keep] < direct[keep]
    if not len(keep):
        return owner, squared, positions, flags
    order = np.lexsort((squared, owner))
    ids, labels, pairs = layout.ids, layout.labels, layout.pairs
    tied = (owner[order][1:] == owner[order][:-1]) & (squared[order][1:] == squared[order][:-1])
    if tied.any():
        # Equal distances within a row: those by model id, label and pair, as the loop sorts them.
        listed = positions.tolist()
        _, label_rank = np.unique(np.array([labels[p] for p in listed], dtype=object), return_inverse=True)
        pair_rows = np.array([pairs[p] for p in listed], dtype=np.int64).reshape(-1, 2)
        model_ids = np.array([ids[p] for p in listed], dtype=np.int64)
        order = np.lexsort((pair_rows[:, 1], pair_rows[:, 0], label_rank.ravel(), model_ids, squared, owner))
    owner, squared, positions, flags = owner[order], squared[order], positions[order], flags[order]
    if max_hits is not None:
        run_start = np.flatnonzero(np.concatenate(([True], owner[1:] != owner[:-1])))
        run_length = np.diff(np.append(run_start, len(owner)))
        rank = np.arange(len(owner)) - np.repeat(run_start, run_length)
        cut = rank < max_hits
        owner, squared, positions, flags = owner[cut], squared[cut], positions[cut], flags[cut]
    return owner, squared, positions, flags


def _probe(layout: _Layout, values: list[list[float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The runs of slots the rows probe, one per row and level whose cell is occupied: ``(starts, lengths,
    owners)`` (owner: the row), by row, then level; each row's cell is the one :meth:`InvariantIndex._query`
    probes.

    The cells of all rows are computed with the same arithmetic (``math.asinh``, then ``floor(u * inv)`` in
    float64) and found in each level's :class:`_CellTable` at once.
    """
    rows = np.asarray(values, dtype=np.float64).reshape(-1, 2)
    first_larger = rows[:, 0] >= rows[:, 1]
    u_hi = np.array(list(map(math.asinh, np.where(first_larger, rows[:, 0], rows[:, 1]).tolist())))
    u_lo = np.array(list(map(math.asinh, np.where(first_larger, rows[:, 1], rows[:, 0]).tolist())))
    owners, starts, stops = [], [], []
    for (inv, cells), table in zip(layout.levels, layout.tables):
        a, b = np.floor(u_hi * inv), np.floor(u_lo * inv)
        if table is None:
            found = [cells.get(x * _KEY + y) for x, y in zip(a.astype(np.int64).tolist(), b.astype(np.int64).tolist())]
            hit = np.flatnonzero([f is not None for f in found])
            runs = np.array([found[k] for k in hit.tolist()], dtype=np.int64)
            owners.append(hit)
            starts.append(runs // _SPAN)
            stops.append(runs % _SPAN)
            continue
        inside = np.flatnonzero((a >= table.a_min) & (a <= table.a_max) & (b >= table.b_min) & (b <= table.b_max))
        codes = (a[inside].astype(np.int64) - table.a_min) * table.b_span + (b[inside].astype(np.int64) - table.b_min)
        place = np.minimum(np.searchsorted(table.codes, codes), len(table.codes) - 1)
        hit = table.codes[place] == codes
        owners.append(inside[hit])
        starts.append(table.starts[place[hit]])
        stops.append(table.stops[place[hit]])
    owner = np.concatenate(owners) if owners else np.zeros(0, dtype=np.intp)
    order = np.argsort(owner, kind="stable")  # by row, then level
    first = (np.concatenate(starts) if starts else np.zeros(0, dtype=np.intp))[order].astype(np.intp)
    last = (np.concatenate(stops) if stops else np.zeros(0, dtype=np.intp))[order].astype(np.intp)
    return first, last - first, owner[order].astype(np.intp)


def _hits_batch(layout: _Layout, values: list[list[float]], limit: float, ordered: bool,
                max_hits: int | None) -> list[list[Hit]]:
    """The hits of every ``(q1, q2)`` row of ``values``, as :meth:`InvariantIndex._query` gives them row by row
    (:func:`_batch_columns`); only the survivors become Python objects."""
    out: list[list[Hit]] = [[] for _ in values]
    owner, squared, positions, flags = _batch_columns(layout, values, limit, max_hits)
    count = len(owner)
    if not count:
        return out
    ids, labels, pairs = layout.ids, layout.labels, layout.pairs
    listed = positions.tolist()
    pick = operator.itemgetter(*listed)
    picked = (pick(ids), pick(labels), pick(pairs)) if count > 1 else ((ids[listed[0]],), (labels[listed[0]],),
                                                                        (pairs[listed[0]],))
    swapped = flags.tolist() if ordered else itertools.repeat(None, count)
    hits = list(map(tuple.__new__, itertools.repeat(Hit, count), zip(*picked, swapped, np.sqrt(squared).tolist())))
    bounds = np.cumsum(np.bincount(owner, minlength=len(values))).tolist()
    start = 0
    for n, stop in enumerate(bounds):
        if stop > start:
            out[n] = hits[start:stop]
        start = stop
    return out

def _sorted_hits(found: list[tuple], ordered: bool, max_hits: int | None) -> list[Hit]:
    """Hits from ``(d^2, model_id, label, pair, swapped)`` tuples, nearest first (then by id, label, pair)."""
    found.sort()
    sqrt = math.sqrt
    return [_make_hit((m, label, pair, s if ordered else None, sqrt(d))) for d, m, label, pair, s in found[:max_hits]]


def invariants_from_symmetric(rows: np.ndarray) -> np.ndarray:
    """``(I_hi, I_lo)`` rows from ``(S1, S2)`` rows: the roots of ``t^2 - S1 t + S2``.

    A slightly negative discriminant (noise when ``I1 ~ I2``) is taken as 0;
    one more negative than ``1e-6 S1^2`` (no real pair of invariants) raises
    :class:`InputError`.
    """
    s = np.asarray(rows, dtype=float)
    disc = s[:, 0] ** 2 - 4.0 * s[:, 1]
    bad = disc < -1e-6 * np.maximum(s[:, 0] ** 2, 1.0)
    if np.any(bad):
        row = int(np.flatnonzero(bad)[0])
        raise InputError(f"(S1, S2) row {row} = {s[row].tolist()} has no real invariants (S1^2 < 4 S2)")
    root = np.sqrt(np.maximum(disc, 0.0))
    return np.column_stack([(s[:, 0] + root) / 2, (s[:, 0] - root) / 2])
