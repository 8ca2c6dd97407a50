"""In-memory hash index of pair invariants (Forsyth et al. §III-A "Model Matching").

Hash space.  A pair's invariants ``(I1, I2)`` are mapped to
``u = asinh(I)`` (monotone; about ``sign(I) log 2|I|`` for large ``|I|``, so
an error proportional to the invariant becomes about constant in ``u``) and
sorted, ``(u_hi, u_lo) = (max, min)``.  The sorted pair is order-free (it
carries the same information as ``(S1, S2)``: the unordered roots of
``t^2 - S1 t + S2``), so a pair of image conics hashes to the same place
whichever conic comes first.

Cells.  Each entry is stored once, in the cell ``(a, b)`` of its quantised
``(u_hi, u_lo)`` on a grid whose cell size ``h = 2^(k / s)`` (``k`` an
integer, ``s`` = :data:`_STEPS_PER_OCTAVE` = 0.5: powers of 4) is the
smallest such size that covers the half-width ``w`` of its tolerance box at
:attr:`InvariantIndex.reach` standard deviations (``reach * sigma`` in
``I``, mapped to ``u``).  Entries of similar tolerance share a grid (a
"level").  A lookup probes, on every level, the rows ``a`` (cells in
``u_hi``) within the level's widest ``w`` of the query (at most 3), and in
each the entries within ``w`` of it in ``u_lo``, so every entry whose box
contains the query is a candidate, and the cost depends on the number of levels and on how many
entries really lie near the query, not on the size of the base.

Layout.  Inserts and discards only record the entries; the first lookup
after a change lays all of them out afresh (:class:`_Layout`, ~50-100 ms at
100 000 entries in bench_modelbase), sorted by ``(level, a, u_lo)`` into one
flat float64 block and, per level, a map from ``a`` to the range of that
row's entries.  Within a row the entries are in ``u_lo`` order, so the
entries of a probed row whose ``u_lo`` lies within the level's widest ``w``
of the query's are one contiguous slice, found by two bisections: a lookup
reaches at most three slices per level, holding only entries near the query
in both ``u`` (at 100 000 entries and 0.3 % tolerance a one-hit lookup
reaches a median of 3 entries; a row's cells in ``u_lo`` are kept for the
statistics only), and touches few Python objects.

Candidates.  A lookup that reaches at least :data:`_VECTOR_MIN` entries
computes the distances of all of them with a few numpy operations on the
slices and builds :class:`Hit` records only for the survivors (only for the
nearest ``max_hits`` when that is given); one reaching fewer runs the same
arithmetic in plain floats over the entries' values (cheaper below that
size).  Both paths evaluate the same IEEE expressions in the same order, so
their answers are identical.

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
from bisect import bisect_left, bisect_right
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from .model import PairInvariants

__all__ = ["DEFAULT_REACH", "QUERY_KINDS", "Hit", "IndexStats", "InvariantIndex", "invariants_from_symmetric"]

#: Largest lookup distance (in standard deviations) an index guarantees by default.
DEFAULT_REACH = 3.0

#: ``"I"``: rows are ordered ``(I1, I2)``; ``"S"``: rows are ``(S1, S2)``.
QUERY_KINDS = ("I", "S")

#: Grids per factor of two in cell size (cells of 2^(k/steps)): finer steps
#: fit the cells closer to the tolerance boxes (fewer candidates) at the cost
#: of more grids to probe.  With the candidates' distances computed by numpy
#: a candidate costs little and a probed cell more.  Medians of single-row
#: lookups at 100 000 bench_modelbase models, all queries / one-hit queries,
#: measured in one process (per-cell blocks, before the flat layout):
#: steps 1: 68 / 23 us (1 % tolerance), 29 / 19 us (0.3 %); 0.5: 59 / 22,
#: 30 / 19; 0.25: 57 / 24, 30 / 27.  0.5 (cell sizes 4^k) is the best of both.
_STEPS_PER_OCTAVE = 0.5

#: Narrowest box half-width in u (tolerances below ~1e-12 count as this).
_MIN_WIDTH = 2.0**-40

#: Candidate count from which a lookup computes distances with numpy over
#: the block instead of a Python loop.  Measured on bench_modelbase with the
#: flat layout: the loop costs ~0.35 us a candidate plus ~0.3 us a slice,
#: the numpy pass ~9 us (five slices, one hit) plus ~5 ns a candidate; in
#: the bench's random query stream 24, 48 and 96 are within 1 us of each
#: other (median, 100 000 models).
_VECTOR_MIN = 48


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


@dataclass(frozen=True)
class IndexStats:
    """Shape of an index: entries (pairs), models, levels, cells, fullest cell."""

    entries: int
    models: int
    levels: int
    cells: int
    max_cell: int


class _Level(NamedTuple):
    """One grid of a layout: cells of size ``h = 2^(k / _STEPS_PER_OCTAVE)`` in ``u``.

    ``inv_size = 1 / h``.  ``width``: the widest tolerance box half-width
    (in ``u``, ``<= h``) of its entries, which bounds how far from a query a
    matching entry can lie.  ``rows``: ``a -> (start, stop)``, the
    positions of the row's entries in the layout (sorted there by ``u_lo``).
    """

    inv_size: float
    width: float
    rows: dict[int, tuple[int, int]]


@dataclass(frozen=True, slots=True)
class _Layout:
    """Every entry of an index, sorted by ``(level, a, b)``; position = rank in that order.

    ``block``: C-contiguous ``(9, n)`` float64 with rows ``I1, I1, I2, I2,
    1/sigma1, 1/sigma1, 1/sigma2, 1/sigma2, position`` (each value twice
    so both assignments of a query take one operation; positions are exact
    in float64).  ``values``: ``I1, I2, 1/sigma1, 1/sigma2`` of position
    ``p`` at ``[4p, 4p + 4)``, the same numbers for the plain-float path.
    ``u_lo``: ``asinh(min(I1, I2))`` by position (ascending within a row;
    a list, which bisects faster than an array).
    ``cells``, ``max_cell``: number of occupied ``(level, a, b)`` cells and
    the most entries in one (statistics).
    ``ids``, ``labels``, ``pairs``: ``model_id``, label and ``(i, j)`` per
    position.  ``levels``: by ascending ``k``.  Columns and flat arrays
    rather than a tuple per entry: laying out 100 000 entries makes few
    Python objects.
    """

    block: np.ndarray
    values: array
    u_lo: list[float]
    ids: list[int]
    labels: list[str]
    pairs: list[tuple[int, int]]
    levels: tuple[_Level, ...]
    cells: int
    max_cell: int


class InvariantIndex:
    """Hash of model pair invariants with neighbour-cell probing.

    ``reach``: the largest ``max_distance`` a lookup may ask for, in
    standard deviations; it sets the cell sizes.  Lookups after a change
    first rebuild the layout (see the module docstring); lookups do not
    change the index otherwise.
    """

    def __init__(self, reach: float = DEFAULT_REACH) -> None:
        if not (isinstance(reach, (int, float)) and math.isfinite(reach) and reach > 0):
            raise InputError(f"index reach must be a positive number of standard deviations, got {reach!r}")
        self.reach = float(reach)
        self.clear()

    def clear(self) -> None:
        """Drop every entry."""
        # Per slot: _ids, _names, _pairs[slot] = model_id, label, (i, j);
        # _records[8 slot: 8 slot + 8] = I1, I2, 1/sigma1, 1/sigma2, k, a,
        # b, width (see _lay_out); _live[slot] = 1 (0 for a free slot).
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
            inv = _inv_size(k)
            # k, a, b are integers below 2^53 (|a|, |b| <= asinh(max float)
            # * 2^40), exact as float64.
            record = array("d", (p.i1, p.i2, 1.0 / p.sigma1, 1.0 / p.sigma2, k,
                                 math.floor(math.asinh(max(p.i1, p.i2)) * inv),
                                 math.floor(math.asinh(min(p.i1, p.i2)) * inv), width))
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
        layout = self._current_layout()
        limit = max_distance * max_distance
        ordered = kind == "I"
        query = self._query
        return [query(layout, q1, q2, limit, ordered, max_hits) for q1, q2 in values]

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
        keys = layout.u_lo
        ranges: list[tuple[int, int]] = []
        count = 0
        for inv, width, rows in layout.levels:
            # Only the entries of this level whose box can hold the query:
            # |u_entry - u_query| <= width on both axes.  Rows are cells in
            # u_hi; within a row the entries are sorted by u_lo, so the
            # window in u_lo is found by bisection.
            low, high = u_lo - width, u_lo + width
            for a in range(floor((u_hi - width) * inv), floor((u_hi + width) * inv) + 1):
                row = rows.get(a)
                if row is not None:
                    start = bisect_left(keys, low, *row)
                    stop = bisect_right(keys, high, start, row[1])
                    if start < stop:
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


def _inv_size(k: int) -> float:
    """``1 / h`` of level ``k`` (the one expression both placing and probing use)."""
    return 1.0 / 2.0 ** (k / _STEPS_PER_OCTAVE)


def _lay_out(records: array, live: bytearray, columns: tuple[list, list, list]) -> _Layout:
    """The :class:`_Layout` of the live slots.

    ``records``: 8 float64 a slot (``I1, I2, 1/sigma1, 1/sigma2, k, a, b,
    width``); ``live``: 1 for a slot in use; ``columns``: model ids, labels
    and pairs by slot.
    """
    slots = np.flatnonzero(np.frombuffer(live, dtype=np.uint8))
    if not len(slots):
        return _Layout(np.zeros((9, 0)), array("d"), [], [], [], [], (), 0, 0)
    table = np.frombuffer(records, dtype=np.float64).reshape(-1, 8)[slots]
    keys = table[:, 4:7].astype(np.int64)
    u_lo = np.arcsinh(np.minimum(table[:, 0], table[:, 1]))
    # By (k, a, u_lo), which is also by (k, a, b): b = floor(u_lo / h) is monotone in u_lo.
    order = np.lexsort((u_lo, keys[:, 1], keys[:, 0]))
    table, keys, u_lo = table[order], keys[order], u_lo[order]
    n = len(order)
    block = np.empty((9, n))
    block[0:2], block[2:4], block[4:6], block[6:8] = table[:, 0], table[:, 1], table[:, 2], table[:, 3]
    block[8] = np.arange(n)
    values = array("d", np.ascontiguousarray(table[:, :4]).tobytes())
    by_position = slots[order].tolist()
    ids, labels, pairs = (list(map(column.__getitem__, by_position)) for column in columns)

    def starts_of(changed: np.ndarray) -> np.ndarray:
        return np.flatnonzero(np.concatenate(([True], changed)))

    cell_starts = starts_of(np.any(keys[1:] != keys[:-1], axis=1))
    row_starts = starts_of(np.any(keys[1:, :2] != keys[:-1, :2], axis=1))
    level_starts = starts_of(keys[1:, 0] != keys[:-1, 0])
    widths = np.maximum.reduceat(table[:, 7], level_starts).tolist()
    row_ends = np.append(row_starts[1:], n).tolist()
    levels: dict[int, dict[int, tuple[int, int]]] = {}
    for first, end, k, a in zip(row_starts.tolist(), row_ends, keys[row_starts, 0].tolist(),
                                keys[row_starts, 1].tolist()):
        levels.setdefault(k, {})[a] = (first, end)
    grids = tuple(_Level(_inv_size(k), width, levels[k]) for k, width in zip(sorted(levels), widths))
    max_cell = int(np.diff(np.append(cell_starts, n)).max())
    return _Layout(block, values, u_lo.tolist(), ids, labels, pairs, grids, len(cell_starts), max_cell)


def _hits_loop(layout: _Layout, ranges: list[tuple[int, int]], q1: float, q2: float, limit: float, ordered: bool,
               max_hits: int | None) -> list[Hit]:
    """Hits among the entries of ``ranges`` within ``limit`` (= d_max^2), nearest first, in plain floats."""
    values, ids, labels, pairs = layout.values, layout.ids, layout.labels, layout.pairs
    found = []
    for start, stop in ranges:
        numbers = iter(values[4 * start: 4 * stop])
        for p, m1, m2, w1, w2 in zip(range(start, stop), numbers, numbers, numbers, numbers):
            x, y = (q1 - m1) * w1, (q2 - m2) * w2
            direct = x * x + y * y
            x, y = (q2 - m1) * w1, (q1 - m2) * w2
            swap = x * x + y * y
            if direct <= swap:
                if direct <= limit:
                    found.append((direct, ids[p], labels[p], pairs[p], False))
            elif swap <= limit:
                found.append((swap, ids[p], labels[p], pairs[p], True))
    return _sorted_hits(found, ordered, max_hits)


def _hits_vectorised(layout: _Layout, ranges: list[tuple[int, int]], q1: float, q2: float, limit: float,
                     ordered: bool, max_hits: int | None) -> list[Hit]:
    """As :func:`_hits_loop`, with the distances computed by numpy over the block's slices.

    The same IEEE expressions in the same order (``x * x + y * y`` with
    ``x = (I - q) / sigma``, the exact negative of the loop's; the direct
    assignment kept on ties; ``sqrt`` correctly rounded in both), so the
    hits are exactly those of the loop.  Only the survivors become Python
    objects.
    """
    flat = layout.block
    if len(ranges) == 1:
        start, stop = ranges[0]
        block = flat[:, start:stop]
    else:
        block = np.concatenate([flat[:, start:stop] for start, stop in ranges], axis=1)
    # Rows of x: (I1 - q1), (I1 - q2), (I2 - q2), (I2 - q1), over sigma, squared;
    # rows 0 and 2 are the query as given, 1 and 3 swapped.
    x = block[:4] - np.array(((q1,), (q2,), (q2,), (q1,)))
    x *= block[4:8]
    x *= x
    sums = x[:2] + x[2:]
    direct, swap = sums[0], sums[1]
    best = np.minimum(direct, swap)  # the direct value on ties, as in the loop
    keep = (best <= limit).nonzero()[0]
    count = len(keep)
    if count == 0:
        return []
    if count == 1:
        (k,) = keep.tolist()
        p = int(block[8, k])
        return [_make_hit((layout.ids[p], layout.labels[p], layout.pairs[p],
                           bool(swap[k] < direct[k]) if ordered else None, math.sqrt(best[k])))]
    keep = keep[best[keep].argsort()]
    squared = best[keep]
    if (squared[1:] == squared[:-1]).any():
        # Equal distances: order those by model id, label and pair, as the loop does.
        positions = block[8, keep].astype(np.intp).tolist()
        flags = (swap[keep] < direct[keep]).tolist()
        ids, labels, pairs = layout.ids, layout.labels, layout.pairs
        found = [(d, ids[p], labels[p], pairs[p], s) for d, p, s in zip(squared.tolist(), positions, flags)]
        return _sorted_hits(found, ordered, max_hits)
    if max_hits is not None and max_hits < count:
        keep, squared, count = keep[:max_hits], squared[:max_hits], max_hits
    distances = np.sqrt(squared).tolist()
    positions = block[8, keep].astype(np.intp).tolist()
    flags = (swap[keep] < direct[keep]).tolist() if ordered else itertools.repeat(None, count)
    if count == 1:
        (p,) = positions
        return [_make_hit((layout.ids[p], layout.labels[p], layout.pairs[p], *flags, *distances))]
    pick = operator.itemgetter(*positions)
    fields = zip(pick(layout.ids), pick(layout.labels), pick(layout.pairs), flags, distances)
    return list(map(tuple.__new__, itertools.repeat(Hit, count), fields))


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
