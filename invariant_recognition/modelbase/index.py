"""In-memory hash index of pair invariants (Forsyth et al. §III-A "Model Matching").

Hash space.  A pair's invariants ``(I1, I2)`` are mapped to
``u = asinh(I)`` (monotone; about ``sign(I) log 2|I|`` for large ``|I|``, so
an error proportional to the invariant becomes about constant in ``u``) and
sorted, ``(u_hi, u_lo) = (max, min)``.  The sorted pair is order-free (it
carries the same information as ``(S1, S2)``: the unordered roots of
``t^2 - S1 t + S2``), so a pair of image conics hashes to the same place
whichever conic comes first.

Cells.  Each entry is stored once, in the cell of its quantised
``(u_hi, u_lo)`` on a grid whose cell size ``h = 2^(k / s)`` (``k`` an
integer, ``s`` = :data:`_STEPS_PER_OCTAVE` = 0.5: powers of 4) is the
smallest such size that covers the half-width ``w`` of its tolerance box at
:attr:`InvariantIndex.reach` standard deviations (``reach * sigma`` in
``I``, mapped to ``u``).  Entries of similar tolerance share a grid (a
"level").  A lookup probes, on every level, the query's cell and those of
its neighbours that lie within the level's widest ``w`` of the query (at
most 3 x 3 cells), so every entry whose box contains the query is a
candidate, and the cost depends on the number of levels and on how many
entries really lie near the query, not on the size of the base.

Candidates.  Each cell keeps its entries as Python tuples and, built on
the first lookup after a change, as one float64 block of their
``I1, I2, 1/sigma1, 1/sigma2`` and table slot (see :class:`_Cell`).  A
lookup that reaches at least :data:`_VECTOR_MIN` entries computes the distances of all of them with a
few numpy operations on the blocks and builds :class:`Hit` records only for
the survivors; a lookup reaching fewer runs the same arithmetic in plain
floats (cheaper below that size).  Both paths evaluate the same IEEE
expressions in the same order, so their answers are identical.

Distance.  A candidate is a hit when its distance, in units of its own
tolerance,

    d = sqrt(((q1 - I1) / sigma1)^2 + ((q2 - I2) / sigma2)^2)

is at most ``max_distance`` (``<= reach``), taking the better of the two
assignments of the query to the model's conics.  Queries are ``(I1, I2)``
(ordered: the hit says whether the query's conics are the model's pair
swapped) or ``(S1, S2)`` (order-free: ``swapped`` is None).
"""

from __future__ import annotations

import functools
import math
import operator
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
#: measured in one process: steps 1: 68 / 23 us (1 % tolerance), 29 / 19 us
#: (0.3 %); 0.5: 59 / 22, 30 / 19; 0.25: 57 / 24, 30 / 27.  0.5 (cell sizes
#: 4^k) is the best of both.
_STEPS_PER_OCTAVE = 0.5

#: Narrowest box half-width in u (tolerances below ~1e-12 count as this).
_MIN_WIDTH = 2.0**-40

#: Candidate count from which a lookup computes distances with numpy over
#: the cells' blocks instead of a Python loop (measured on bench_modelbase:
#: the loop costs ~0.25 us a candidate, the numpy pass ~12 us plus
#: ~5 ns a candidate).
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


class _Cell:
    """The entries of one grid cell.

    ``entries``: tuples ``(I1, I2, 1/sigma1, 1/sigma2, slot)``, ``slot`` the
    entry's row in the index's table of ``(model_id, label, (i, j))``.
    :meth:`block` is the same as a C-contiguous ``(9, n)`` float64 array with
    rows ``I1, I2, I1, I2, 1/sigma1, 1/sigma2, 1/sigma1, 1/sigma2, slot``
    (each value twice so both assignments of a query take one operation;
    slots are exact in float64), rebuilt lazily after a change.
    """

    __slots__ = ("entries", "_block")

    def __init__(self) -> None:
        self.entries: list[tuple] = []
        self._block: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.entries)

    def add(self, entry: tuple) -> None:
        self.entries.append(entry)
        self._block = None

    def remove(self, entry: tuple) -> None:
        self.entries.remove(entry)
        self._block = None

    def block(self) -> np.ndarray:
        block = self._block
        if block is None:
            rows = np.array(self.entries, dtype=np.float64).T
            block = self._block = np.ascontiguousarray(rows[(0, 1, 0, 1, 2, 3, 2, 3, 4), :])
        return block


class _Level:
    """One grid of the index: cells of size ``h = 2^(k / _STEPS_PER_OCTAVE)`` in ``u``.

    ``width``: the widest tolerance box half-width (in ``u``) of any entry
    ever placed here (``<= h``), which bounds how far from a query a
    matching entry can lie.  ``cells``: ``(cell_hi, cell_lo) -> _Cell``.
    """

    __slots__ = ("inv_size", "width", "cells")

    def __init__(self, k: int) -> None:
        self.inv_size = 1.0 / 2.0 ** (k / _STEPS_PER_OCTAVE)
        self.width = 0.0
        self.cells: dict[tuple[int, int], _Cell] = {}


class InvariantIndex:
    """Hash of model pair invariants with neighbour-cell probing.

    ``reach``: the largest ``max_distance`` a lookup may ask for, in
    standard deviations; it sets the cell sizes.
    """

    def __init__(self, reach: float = DEFAULT_REACH) -> None:
        if not (isinstance(reach, (int, float)) and math.isfinite(reach) and reach > 0):
            raise InputError(f"index reach must be a positive number of standard deviations, got {reach!r}")
        self.reach = float(reach)
        self.clear()

    def clear(self) -> None:
        """Drop every entry."""
        # A cell entry is (I1, I2, 1/sigma1, 1/sigma2, slot); _named[slot]
        # is (model_id, label, (i, j)) (None for a free slot).
        self._levels: dict[int, _Level] = {}
        self._named: list[tuple | None] = []
        self._free: list[int] = []
        self._order: list[_Level] = []
        self._where: dict[int, list[tuple[int, tuple[int, int], tuple]]] = {}
        self._labels: dict[int, str] = {}
        self._entries = 0

    def __len__(self) -> int:
        """Number of indexed pairs."""
        return self._entries

    def __contains__(self, model_id: object) -> bool:
        return model_id in self._labels

    def insert(self, model_id: int, label: str, pairs: Iterable[PairInvariants]) -> None:
        """Index every pair of model ``model_id`` (replacing what it had)."""
        self.discard(model_id)
        placed = []
        for p in pairs:
            slot = self._free.pop() if self._free else len(self._named)
            if slot == len(self._named):
                self._named.append(None)
            self._named[slot] = (model_id, label, _PAIRS.setdefault((p.i, p.j), (p.i, p.j)))
            entry = (p.i1, p.i2, 1.0 / p.sigma1, 1.0 / p.sigma2, slot)
            k, width = self._level_of(p)
            level = self._levels.get(k)
            if level is None:
                level = self._levels[k] = _Level(k)
                self._order = [self._levels[key] for key in sorted(self._levels)]
            level.width = max(level.width, width)
            inv = level.inv_size
            key = (math.floor(math.asinh(max(p.i1, p.i2)) * inv), math.floor(math.asinh(min(p.i1, p.i2)) * inv))
            cell = level.cells.get(key)
            if cell is None:
                cell = level.cells[key] = _Cell()
            cell.add(entry)
            placed.append((k, key, entry))
        self._where[model_id] = placed
        self._labels[model_id] = label
        self._entries += len(placed)

    def discard(self, model_id: int) -> bool:
        """Drop model ``model_id`` from the index; False when it was not there."""
        placed = self._where.pop(model_id, None)
        if placed is None:
            return False
        del self._labels[model_id]
        for k, key, entry in placed:
            level = self._levels[k]
            cell = level.cells[key]
            cell.remove(entry)
            self._named[entry[4]] = None
            self._free.append(entry[4])
            if not cell:
                del level.cells[key]
            if not level.cells:
                del self._levels[k]
                self._order = [self._levels[key] for key in sorted(self._levels)]
        self._entries -= len(placed)
        return True

    def stats(self) -> IndexStats:
        """Counts describing the index (for diagnostics and benchmarks)."""
        cells = [len(c) for level in self._order for c in level.cells.values()]
        return IndexStats(self._entries, len(self._labels), len(self._levels), len(cells), max(cells, default=0))

    def query(self, q1: float, q2: float, max_distance: float = DEFAULT_REACH, ordered: bool = True) -> list[Hit]:
        """Hits for one pair of invariants ``(q1, q2)``, nearest first.

        ``ordered``: ``(q1, q2)`` is ``(I1, I2)`` of the query's conics in
        order; when False the assignment is unknown and ``swapped`` is None.
        """
        self._check_distance(max_distance)
        if not (math.isfinite(q1) and math.isfinite(q2)):
            raise InputError(f"query invariants must be finite, got ({q1}, {q2})")
        return self._query(q1, q2, max_distance * max_distance, ordered)

    def lookup(self, invariants: np.ndarray | Sequence[Sequence[float]], kind: str = "I",
               max_distance: float = DEFAULT_REACH) -> list[list[Hit]]:
        """Hits for each row of an ``(n, 2)`` array, one list per row, nearest first.

        ``kind``: ``"I"`` for ordered ``(I1, I2)`` rows, ``"S"`` for
        order-free ``(S1, S2)`` rows.
        """
        if kind not in QUERY_KINDS:
            raise InputError(f"query kind must be one of {', '.join(QUERY_KINDS)}, got {kind!r}")
        self._check_distance(max_distance)
        rows = np.asarray(invariants, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != 2:
            raise InputError(f"query invariants must have shape (n, 2), got {rows.shape}")
        if not np.all(np.isfinite(rows)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(rows), axis=1))[0])
            raise InputError(f"query invariants must be finite, row {bad} is {rows[bad].tolist()}")
        if kind == "S":
            rows = invariants_from_symmetric(rows)
        limit = max_distance * max_distance
        ordered = kind == "I"
        return [self._query(q1, q2, limit, ordered) for q1, q2 in rows.tolist()]

    def _check_distance(self, max_distance: float) -> None:
        if not (isinstance(max_distance, (int, float)) and 0 <= max_distance <= self.reach):
            raise InputError(f"max_distance must be in [0, {self.reach:g}] (the index reach), got {max_distance!r}")

    def _query(self, q1: float, q2: float, limit: float, ordered: bool) -> list[Hit]:
        hi, lo = (q1, q2) if q1 >= q2 else (q2, q1)
        u_hi, u_lo = math.asinh(hi), math.asinh(lo)
        reached = []
        count = 0
        floor = math.floor
        for level in self._order:
            inv, width, cells = level.inv_size, level.width, level.cells
            # Only the cells an entry of this level can lie in when the
            # query is inside its box: |u_entry - u_query| <= width.
            b_first, b_last = floor((u_lo - width) * inv), floor((u_lo + width) * inv) + 1
            for a in range(floor((u_hi - width) * inv), floor((u_hi + width) * inv) + 1):
                for b in range(b_first, b_last):
                    cell = cells.get((a, b))
                    if cell is not None:
                        reached.append(cell)
                        count += len(cell.entries)
        if count >= _VECTOR_MIN:
            return _hits_vectorised(reached, self._named, q1, q2, limit, ordered)
        return _hits_loop(reached, self._named, q1, q2, limit, ordered)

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


def _hits_loop(cells: list[_Cell], named: list, q1: float, q2: float, limit: float, ordered: bool) -> list[Hit]:
    """Hits among the cells' entries within ``limit`` (= d_max^2), nearest first, in plain floats.

    Ties in distance are broken by model id, then pair.
    """
    found = []
    for cell in cells:
        for m1, m2, w1, w2, slot in cell.entries:
            x, y = (q1 - m1) * w1, (q2 - m2) * w2
            direct = x * x + y * y
            x, y = (q2 - m1) * w1, (q1 - m2) * w2
            swap = x * x + y * y
            if direct <= swap:
                if direct <= limit:
                    found.append((direct, *named[slot], False))
            elif swap <= limit:
                found.append((swap, *named[slot], True))
    return _sorted_hits(found, ordered)


def _hits_vectorised(cells: list[_Cell], named: list, q1: float, q2: float, limit: float,
                     ordered: bool) -> list[Hit]:
    """As :func:`_hits_loop`, with the distances computed by numpy over the cells' blocks.

    The same IEEE expressions in the same order (``x * x + y * y``, the
    direct assignment kept on ties; ``sqrt`` is correctly rounded in both),
    so the hits are exactly those of the loop.  Only the survivors become
    Python objects.
    """
    block = cells[0].block() if len(cells) == 1 else np.concatenate([c.block() for c in cells], axis=1)
    # Rows 0-1 of x: the query as given, rows 2-3: swapped; x = (q - I) / sigma.
    x = np.array(((q1,), (q2,), (q2,), (q1,))) - block[:4]
    x *= block[4:8]
    x *= x
    direct = x[0] + x[1]
    swap = x[2] + x[3]
    swapped = swap < direct
    best = np.minimum(direct, swap)  # the direct value on ties, as in the loop
    keep = np.flatnonzero(best <= limit)
    if not len(keep):
        return []
    d = best[keep]
    order = np.argsort(d, kind="stable")
    keep = keep[order]
    squared = d[order].tolist()
    slots = block[8, keep].astype(np.int64).tolist()
    rows = [named[slots[0]]] if len(slots) == 1 else operator.itemgetter(*slots)(named)
    flags = swapped[keep].tolist() if ordered else [None] * len(slots)
    if len(set(squared)) < len(squared):
        # Equal distances: order those by model id and pair, as the loop does.
        return _sorted_hits([(dist, *row, s) for dist, row, s in zip(squared, rows, flags)], ordered)
    return list(map(_make_hit, map(operator.add, rows, zip(flags, map(math.sqrt, squared)))))


def _sorted_hits(found: list[tuple], ordered: bool) -> list[Hit]:
    """Hits from ``(d^2, model_id, label, pair, swapped)`` tuples, nearest first (then by id, label, pair)."""
    found.sort()
    sqrt = math.sqrt
    return [_make_hit((m, label, pair, s if ordered else None, sqrt(d))) for d, m, label, pair, s in found]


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
