"""From model-base hits to object hypotheses (Forsyth et al. §III-A "Model Matching").

Every pair of image conics whose invariants index a model pair is a
:class:`Match`: a correspondence of two image conics with two model conics.
An object instance with ``k`` conics in view gives up to ``k (k - 1) / 2``
matches of the same model; :func:`group_matches` joins them into one
:class:`Hypothesis` when they are *consistent*: same model, sharing at least
one image conic, and never mapping one model conic to two image conics (or
one image conic to two model conics).  Conflicting matches of the same model
stay separate hypotheses; verification decides between them.

Indices: image conic indices are positions in the frame's list of fitted
conics; model conic indices are positions in the model's list of conics.

The grouping loop runs in a compiled kernel (``_kernels/match_groups.cpp``,
built by setup.py) when it is importable; the Python loop here is its
reference and runs otherwise.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from bisect import insort
from dataclasses import dataclass
from types import ModuleType
from typing import NamedTuple, overload

import numpy as np

from .._kernel_switch import KernelSwitch

__all__ = ["Match", "MatchTable", "Hypothesis", "match_from_hit", "group_matches", "best_hypotheses", "interleave_models"]


class Match(NamedTuple):
    """Image conics ``image_pair`` correspond to model conics ``model_pair`` (same order).

    ``distance``: the lookup distance in units of the model's tolerance;
    ``invariants``: the image pair's ``(I1, I2)`` in ``image_pair`` order.
    ``ratio_only``: the model pair is concentric and homothetic
    (:mod:`invariant_recognition.invariants.concentric`): the match says that the
    image pair has the model's size ratio, and fixes no homography.
    (A named tuple: a cluttered frame makes thousands.)
    """

    model_id: int
    label: str
    image_pair: tuple[int, int]
    model_pair: tuple[int, int]
    distance: float
    invariants: tuple[float, float]
    ratio_only: bool = False

    @property
    def correspondences(self) -> dict[int, int]:
        """Model conic index -> image conic index."""
        return {self.model_pair[0]: self.image_pair[0], self.model_pair[1]: self.image_pair[1]}


class MatchTable(Sequence[Match]):
    """A frame's matches as columns, each :class:`Match` made only when it is asked for.

    Grouping (:func:`best_hypotheses`, :func:`group_matches`) reads the columns; a cluttered frame has
    thousands of matches, of which the hypotheses picked hold a few hundred.  Per match: ``model`` (k,) model
    ids, ``model_pairs`` and ``image_pairs`` (k, 2) conic indices, ``distance`` (k,) lookup distances,
    ``ratio_only`` (k,) bool, ``owner`` (k,) the place of its image pair's ``(I1, I2)`` in ``invariants``;
    ``labels``: model id -> label.
    """

    __slots__ = ("model", "model_pairs", "image_pairs", "distance", "ratio_only", "owner", "invariants", "labels",
                 "_lists")

    def __init__(self, model: np.ndarray, model_pairs: np.ndarray, image_pairs: np.ndarray, distance: np.ndarray,
                 ratio_only: np.ndarray, owner: np.ndarray, invariants: Sequence[tuple[float, float]],
                 labels: Mapping[int, str]) -> None:
        self.model = np.asarray(model, dtype=np.int64)
        self.model_pairs = np.asarray(model_pairs, dtype=np.int64).reshape(-1, 2)
        self.image_pairs = np.asarray(image_pairs, dtype=np.int64).reshape(-1, 2)
        self.distance = np.asarray(distance, dtype=float)
        self.ratio_only = np.asarray(ratio_only, dtype=bool)
        self.owner = np.asarray(owner, dtype=np.intp)
        self.invariants = invariants
        self.labels = labels
        self._lists: tuple[list, ...] | None = None

    def __len__(self) -> int:
        return len(self.model)

    @overload
    def __getitem__(self, k: int) -> Match: ...

    @overload
    def __getitem__(self, k: slice) -> list[Match]: ...

    def __getitem__(self, k: int | slice) -> Match | list[Match]:
        if isinstance(k, slice):
            return [self[n] for n in range(*k.indices(len(self)))]
        if self._lists is None:
            self._lists = (self.model.tolist(), *self.model_pairs.T.tolist(), *self.image_pairs.T.tolist(),
                           self.distance.tolist(), self.ratio_only.tolist(), self.owner.tolist())
        model, a, b, i, j, distance, ratio_only, owner = self._lists
        return Match(model[k], self.labels[model[k]], (i[k], j[k]), (a[k], b[k]), distance[k],
                     self.invariants[owner[k]], ratio_only[k])

    def __iter__(self) -> Iterator[Match]:
        return (self[k] for k in range(len(self)))

    @classmethod
    def of(cls, matches: Sequence[Match]) -> MatchTable:
        """The table of ``matches``, in their order."""
        return cls(np.array([m.model_id for m in matches], dtype=np.int64),
                   np.array([m.model_pair for m in matches], dtype=np.int64), np.array([m.image_pair for m in matches],
                                                                                      dtype=np.int64),
                   np.array([m.distance for m in matches], dtype=float), np.array([m.ratio_only for m in matches],
                                                                                  dtype=bool),
                   np.arange(len(matches)), [m.invariants for m in matches], {m.model_id: m.label for m in matches})

    def take(self, places: np.ndarray) -> MatchTable:
        """The matches at ``places``, in that order."""
        return MatchTable(self.model[places], self.model_pairs[places], self.image_pairs[places],
                          self.distance[places], self.ratio_only[places], self.owner[places], self.invariants,
                          self.labels)

    def keys(self) -> np.ndarray:
        """Per match ``(model id, first model conic, first image conic, second model conic, second image
        conic)``, an ``(n, 5)`` int64 array (the grouping kernel's keys)."""
        return np.column_stack([self.model, self.model_pairs[:, 0], self.image_pairs[:, 0], self.model_pairs[:, 1],
                                self.image_pairs[:, 1]])


#: The compiled grouping kernel (``_kernels/match_groups.cpp``) and whether it is in use.
_switch = KernelSwitch("_group_kernel", __name__, "grouping matches on the Python path")

#: Model ids and conic indices the kernel packs into one 64-bit key must be below these.
_KERNEL_MODEL_LIMIT = 1 << 23
_KERNEL_CONIC_LIMIT = 1 << 20


def _table_fits_kernel(table: np.ndarray) -> bool:
    """:func:`_fits_kernel` of the matches of a :meth:`MatchTable.keys` table."""
    models, conics = table[:, 0], table[:, 1:]
    return bool(0 <= models.min() and models.max() < _KERNEL_MODEL_LIMIT and 0 <= conics.min()
                and conics.max() < _KERNEL_CONIC_LIMIT)


def _fits_kernel(ordered: Sequence[Match], joining: Sequence[int]) -> bool:
    """Whether the kernel can key the matches: non-negative model ids and conic indices below its limits."""
    models = [ordered[k].model_id for k in joining]
    conics = [c for k in joining for c in (*ordered[k].model_pair, *ordered[k].image_pair)]
    return (0 <= min(models) and max(models) < _KERNEL_MODEL_LIMIT and 0 <= min(conics)
            and max(conics) < _KERNEL_CONIC_LIMIT)

@dataclass(frozen=True)
class Hypothesis:
    """One candidate object instance: a model and consistent conic correspondences.

    ``correspondences``: model conic index -> image conic index.
    ``matches``: the matches it was built from, those that fix a homography
    (not :attr:`Match.ratio_only`) first, each kind by distance, smallest
    first.
    """

    model_id: int
    label: str
    correspondences: Mapping[int, int]
    matches: tuple[Match, ...]
    triangles: int = 0

    @property
    def distance(self) -> float:
        """Lookup distance (tolerance units) of its first match: the best of those that fix a homography, if any."""
        return self.matches[0].distance

    @property
    def ratio_only(self) -> bool:
        """True when every match is :attr:`Match.ratio_only` (the instance has no pair that fixes a homography)."""
        return self.matches[0].ratio_only

    @property
    def image_conics(self) -> tuple[int, ...]:
        """Image conic indices it explains, in model conic order."""
        return tuple(self.correspondences[m] for m in sorted(self.correspondences))


def match_from_hit(
    image_pair: tuple[int, int],
    invariants: tuple[float, float],
    model_id: int,
    label: str,
    model_pair: tuple[int, int],
    swapped: bool | None,
    distance: float,
    other_distance: float | None = None,
    ratio_only: bool = False,
) -> list[Match]:
    """The match(es) a model-base hit stands for.

    ``swapped`` False: the image pair's first conic is the model pair's
    first; True: the reverse; None (an order-free lookup): both assignments.
    ``other_distance``: the lookup distance of the other assignment, when
    it is also within reach (a model pair whose two invariants are close,
    so the order is ambiguous): both matches are returned, each with its
    distance.  ``ratio_only``: see :class:`Match`.
    """
    i, j = image_pair
    a, b = model_pair
    if swapped is None:
        return [Match(model_id, label, (i, j), order, float(distance), invariants, ratio_only)
                for order in ((a, b), (b, a))]
    best, other = ((b, a), (a, b)) if swapped else ((a, b), (b, a))
    out = [Match(model_id, label, (i, j), best, float(distance), invariants, ratio_only)]
    if other_distance is not None:
        out.append(Match(model_id, label, (i, j), other, float(other_distance), invariants, ratio_only))
    return out


def group_matches(matches: Iterable[Match]) -> list[Hypothesis]:
    """Consistent groups of ``matches`` (module docstring), strongest first.

    Greedy in order of distance: a match joins the first group of its model
    that it shares a correspondence with and does not contradict; groups
    that become joinable are merged until none is.  Groups are found through
    the correspondences they hold, so the cost grows with the matches, not
    with matches times groups.  Ranked by :attr:`Hypothesis.triangles`, then
    distance: chance matches of clutter chain into large groups one shared
    conic at a time, while the conics of a real instance are matched pair by
    pair.
    """
    ranked = _Ranked(matches)
    return ranked.hypotheses(ranked.order())


def best_hypotheses(matches: Iterable[Match], worth: Callable[[int, bool, bool], bool], count: int
                    ) -> list[Hypothesis]:
    """The first ``count`` of ``interleave_models`` of the hypotheses of :func:`group_matches` that are worth
    verifying, without making the others.

    ``worth(model_id, ratio_only, has_triangles)``: whether a hypothesis of that model, all of whose matches
    are ratio-only or not, with or without triangles of matched pairs, is kept.  A cluttered frame's matches
    make far more hypotheses than the shortlist that is verified: only the shortlist's are built.
    """
    ranked = _Ranked(matches)
    order = ranked.order()
    verdicts: dict[tuple[int, bool, bool], bool] = {}
    keep = []
    for key in zip(ranked.model[order].tolist(), ranked.ratio_only[order].tolist(), (ranked.triangles[order] > 0).tolist()):
        verdict = verdicts.get(key)
        if verdict is None:
            verdict = verdicts[key] = worth(*key)
        keep.append(verdict)
    order = order[np.array(keep, dtype=bool)]
    # interleave_models: each model's r-th hypothesis in round r, the rounds in turn, in ranked order within one.
    models = ranked.model[order]
    by_model = np.argsort(models, kind="stable")
    sorted_models = models[by_model]
    starts = np.flatnonzero(np.concatenate(([True], sorted_models[1:] != sorted_models[:-1])))
    lengths = np.diff(np.append(starts, len(order)))
    rounds = np.empty(len(order), dtype=np.intp)
    rounds[by_model] = np.arange(len(order)) - np.repeat(starts, lengths)
    turns = np.lexsort((np.arange(len(order)), rounds))
    return ranked.hypotheses(order[turns[:count]])


class _Ranked:
    """A frame's matches grouped: per hypothesis its model, kind, triangles, distance and place of making."""

    def __init__(self, matches: Iterable[Match]) -> None:
        table = matches if isinstance(matches, MatchTable) else MatchTable.of(list(matches))
        ordered = table.take(np.argsort(table.distance, kind="stable"))  # by distance, ties in their order
        kernel = _switch.active
        keys = ordered.keys() if kernel is not None and len(ordered) else None
        if kernel is not None and keys is not None and _table_fits_kernel(keys):
            # The kernel groups every match; a group of one match is a hypothesis of its own, made when picked,
            # and so is a group of several: only its summary is made here.
            alone, groups = _grouped_all(kernel, ordered, keys)
        else:
            # A match that agrees with no other match sharing one of its correspondences can join no group: it is
            # a hypothesis of its own, without the bookkeeping (most matches of a cluttered frame).
            listed = list(ordered)
            isolated = _isolated(listed)
            alone = [k for k, flag in enumerate(isolated) if flag]
            groups = _summary_of(*_grouped(listed, [k for k, flag in enumerate(isolated) if not flag]))
        self._ordered = ordered
        self._alone = alone
        self._groups = groups
        lone = np.array(alone, dtype=np.intp)
        self.model = np.concatenate([ordered.model[lone], groups.model])
        self.ratio_only = np.concatenate([ordered.ratio_only[lone], groups.ratio_only])
        self.triangles = np.concatenate([np.zeros(len(lone), dtype=np.int64), groups.triangles])
        self.distance = np.concatenate([ordered.distance[lone], groups.distance])
        self.made = np.concatenate([lone.astype(np.int64), groups.made])

    def order(self) -> np.ndarray:
        """The hypotheses strongest first: most triangles, then distance, then in the order they were made."""
        return np.lexsort((self.made, self.distance, -self.triangles))

    def hypotheses(self, picks: np.ndarray) -> list[Hypothesis]:
        """The hypotheses at ``picks`` (places in this record), in that order."""
        out = []
        lone, groups, ordered = self._alone, self._groups, self._ordered
        for k in picks.tolist():
            if k < len(lone):
                m = ordered[lone[k]]
                out.append(Hypothesis(m.model_id, m.label, {m.model_pair[0]: m.image_pair[0],
                                                            m.model_pair[1]: m.image_pair[1]}, (m,)))
            else:
                out.append(groups.build(k - len(lone)))
        return out


def _grouped(ordered: Sequence[Match], joining: list[int]) -> tuple[list[int], list[Hypothesis]]:
    """The groups of the matches ``ordered[k]`` for ``k`` in ``joining`` (ascending): per group the place of
    its first match and the group (see :func:`group_matches`), in the order the groups were made.

    The compiled kernel does this when it is built and the indices fit it; this code is its reference.
    """
    kernel = _switch.active
    if kernel is not None and joining and _fits_kernel(ordered, joining):
        return _grouped_compiled(kernel, ordered, joining)
    keys = {k: ((m.model_id, m.model_pair[0], m.image_pair[0]), (m.model_id, m.model_pair[1], m.image_pair[1]))
            for k in joining for m in (ordered[k],)}
    where: dict[tuple[int, int, int], list[int]] = {}  # (model, model conic, image conic) -> groups, ascending
    groups: list[_Group | None] = []  # in the order made; None once merged into another
    made: list[int] = []  # per group, the place in ``ordered`` of its first match
    live: dict[int, _Group] = {}  # the groups of several matches still open, by their place in ``groups``

    def note(n: int, key: tuple[int, int, int]) -> None:
        holders = where.get(key)
        if holders is None:
            where[key] = [n]
        elif n not in holders:
            insort(holders, n)

    def sharing(model_id: int, mapping: Mapping[int, int]) -> list[int]:
        return sorted({n for mod, img in mapping.items() for n in where.get((model_id, mod, img), ())})

    for k in joining:
        match = ordered[k]
        first, second = keys[k]
        one, two = where.get(first, ()), where.get(second, ())
        candidates = sorted(set(one) | set(two)) if one and two else (one or two)
        for n in candidates:
            joined = live[n]
            if joined.accepts_match(match):
                joined.add(match)
                break
        else:
            n = len(groups)
            live[n] = _Group(match)
            groups.append(live[n])
            made.append(k)
        note(n, first)
        note(n, second)

    def absorb(x: int, y: int) -> None:
        group, other = live[x], live.pop(y)
        for match in other.matches:
            group.add(match)
        for mod, img in other.mapping.items():
            where[(group.model_id, mod, img)].remove(y)
        groups[y] = None
        for mod, img in group.mapping.items():
            note(x, (group.model_id, mod, img))

    def shares(group: _Group) -> bool:
        """Whether another group holds one of ``group``'s correspondences."""
        return any(len(where[(group.model_id, mod, img)]) > 1 for mod, img in group.mapping.items())

    # Merge joinable groups, always the lowest joinable index first and its lowest partner above it.
    # After a merge into g only pairs that involve g can have become joinable: a lower group that
    # accepts g's mapping is the next merge (g is its only new partner), else g's own partners are.
    x = 0
    while x < len(groups):
        group = live.get(x)
        partner = None if group is None or not shares(group) else next(
            (y for y in sharing(group.model_id, group.mapping) if y > x and group.accepts(live[y].mapping)), None)
        if group is None or partner is None:
            x += 1
            continue
        absorb(x, partner)
        lower = [w for w in sharing(group.model_id, group.mapping)
                 if w < x and live[w].accepts(group.mapping)]
        x = lower[0] if lower else x
    kept = [(k, g.freeze()) for k, g in zip(made, groups) if g is not None]
    return [k for k, _ in kept], [h for _, h in kept]


def _isolated(matches: Sequence[Match]) -> list[bool]:
    """Per match, whether no other match of ``matches`` shares one of its correspondences and agrees with it.

    Two distinct matches of one model sharing the correspondence ``a -> i`` agree when their other
    correspondences ``b -> j`` and ``c -> l`` are the same or share neither conic (``b != c`` and ``j != l``);
    otherwise one conic would correspond to two.  A group's members each agree with the one they share a
    correspondence with, so an isolated match stays a group of its own.  Counted per shared correspondence
    from how many ends of matches hold it, and of those how many have the same ``b``, the same ``j``, or both,
    all at once.
    """
    n = len(matches)
    if n < 2:
        return [True] * n
    table = np.array([(m.model_id, m.model_pair[0], m.image_pair[0], m.model_pair[1], m.image_pair[1])
                      for m in matches], dtype=np.int64)
    # Both ends of every match: (model, shared model conic, shared image conic, other model conic, other image).
    ends = np.concatenate([table, table[:, [0, 3, 4, 1, 2]]])
    total = _run_sizes(ends[:, :3])
    same_model = _run_sizes(ends[:, :4])
    same_image = _run_sizes(ends[:, [0, 1, 2, 4]])
    same_both = _run_sizes(ends)
    # Others at this end that share neither conic of the other correspondence, and those that share both.
    agreeing = (total - same_model - same_image + same_both) + (same_both - 1)
    return ((agreeing[:n] == 0) & (agreeing[n:] == 0)).tolist()


def _run_sizes(rows: np.ndarray) -> np.ndarray:
    """Per row of ``rows`` (k, m) non-negative integers, how many rows equal it (itself included)."""
    code = rows[:, 0]
    for column in rows[:, 1:].T:
        # Mixed radix, the codes so far renumbered from 0 first, so a code stays below k times a column's range.
        _, code = np.unique(code, return_inverse=True)
        code = code.ravel() * (int(column.max()) + 1) + column
    _, inverse, counts = np.unique(code, return_inverse=True, return_counts=True)
    return counts[inverse.ravel()]


class _Group:
    """A growing set of consistent matches of one model."""

    def __init__(self, first: Match) -> None:
        self.model_id = first.model_id
        self.label = first.label
        self.mapping: dict[int, int] = {}
        self.inverse: dict[int, int] = {}  # image conic -> model conic
        self.matches: list[Match] = []
        self._held: set[Match] = set()
        self.add(first)

    def accepts(self, mapping: Mapping[int, int]) -> bool:
        """True when ``mapping`` shares a correspondence with this group and contradicts none."""
        shared = False
        inverse = self.inverse
        for mod, img in mapping.items():
            if mod in self.mapping and self.mapping[mod] != img:
                return False
            if img in inverse and inverse[img] != mod:
                return False
            shared = shared or self.mapping.get(mod) == img
        return shared

    def accepts_match(self, match: Match) -> bool:
        """:meth:`accepts` of the match's correspondences."""
        (m0, m1), (i0, i1) = match.model_pair, match.image_pair
        mapping, inverse = self.mapping, self.inverse
        held0, held1 = mapping.get(m0), mapping.get(m1)
        if (held0 is not None and held0 != i0) or (held1 is not None and held1 != i1):
            return False
        back0, back1 = inverse.get(i0), inverse.get(i1)
        if (back0 is not None and back0 != m0) or (back1 is not None and back1 != m1):
            return False
        return held0 == i0 or held1 == i1

    def add(self, match: Match) -> None:
        for mod, img in zip(match.model_pair, match.image_pair):
            self.mapping[mod] = img
            self.inverse[img] = mod
        if match not in self._held:
            self._held.add(match)
            self.matches.append(match)

    def freeze(self) -> Hypothesis:
        return _hypothesis_of(self.model_id, self.label, dict(self.mapping), self.matches)


def _hypothesis_of(model_id: int, label: str, mapping: dict[int, int], matches: Sequence[Match]) -> Hypothesis:
    """The hypothesis of a group: its mapping and its distinct matches in the order they joined."""
    if len(matches) == 1:
        return Hypothesis(model_id, label, mapping, (matches[0],))
    ordered = tuple(sorted(matches, key=lambda m: (m.ratio_only, m.distance)))
    triangles = 0
    if len(ordered) >= 3:  # a triangle takes three matched pairs (most groups of a cluttered frame have one)
        triangles = _triangles({(min(m.image_pair), max(m.image_pair)) for m in ordered})
    return Hypothesis(model_id, label, mapping, ordered, triangles)


class _Groups(NamedTuple):
    """A frame's groups of several matches, each summed up as :class:`_Ranked` ranks it: the place in the
    ordered matches of its first match, its model, whether all its matches are ratio-only, its triangles and
    its distance (as its :class:`Hypothesis` would give them); ``build(n)``: the hypothesis of group ``n``."""

    made: np.ndarray
    model: np.ndarray
    ratio_only: np.ndarray
    triangles: np.ndarray
    distance: np.ndarray
    build: Callable[[int], Hypothesis]


def _no_group(n: int) -> Hypothesis:
    """The ``build`` of a frame without groups of several matches."""
    raise IndexError(f"no group {n}: the frame has no group of several matches")


def _summary_of(made: list[int], groups: list[Hypothesis]) -> _Groups:
    """:class:`_Groups` of groups made already."""
    return _Groups(np.array(made, dtype=np.int64), np.array([h.model_id for h in groups], dtype=np.int64),
                   np.array([h.ratio_only for h in groups], dtype=bool),
                   np.array([h.triangles for h in groups], dtype=np.int64),
                   np.array([h.distance for h in groups], dtype=float), groups.__getitem__)


def _grouped_all(kernel: ModuleType, ordered: MatchTable, table: np.ndarray) -> tuple[list[int], _Groups]:
    """All of ``ordered`` grouped by the compiled kernel: the places of the matches that form a group alone, and
    the groups of several, whose hypotheses are made only when asked for.

    A group's summary is its hypothesis' (:func:`_group_hypothesis`): its distance is that of its nearest
    match that fixes a homography (of its nearest match when none does), and its triangles are those of its
    image conic pairs (none for fewer than three pairs).  ``table``: their :meth:`MatchTable.keys`.
    """
    _, _, members, sizes = kernel.group_matches(*table.T)
    firsts = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    single = sizes == 1
    alone = np.sort(members[firsts[single]]).tolist()
    lengths = sizes[~single]
    joined = members[np.repeat(~single, sizes)]  # the members of the groups of several, group after group
    offsets = np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(np.intp)
    listed = joined.tolist()
    if not len(lengths):
        empty = np.zeros(0, dtype=np.int64)
        return alone, _Groups(empty, empty, np.zeros(0, dtype=bool), empty, np.zeros(0, dtype=float), _no_group)
    distance = ordered.distance[joined]
    ratio_only = ordered.ratio_only[joined]
    all_ratio_only = np.logical_and.reduceat(ratio_only, offsets)
    nearest_fixing = np.minimum.reduceat(np.where(ratio_only, np.inf, distance), offsets)
    group_distance = np.where(all_ratio_only, np.minimum.reduceat(distance, offsets), nearest_fixing)
    triangles = np.zeros(len(lengths), dtype=np.int64)
    bounds = list(zip(offsets.tolist(), (offsets + lengths).tolist()))
    several = np.flatnonzero(lengths >= 3).tolist()  # a triangle takes three matched pairs
    if several:
        pairs = ordered.image_pairs[joined]
        low, high = np.minimum(pairs[:, 0], pairs[:, 1]).tolist(), np.maximum(pairs[:, 0], pairs[:, 1]).tolist()
        for n in several:
            start, stop = bounds[n]
            edges = set(zip(low[start:stop], high[start:stop]))
            triangles[n] = _triangles(edges) if len(edges) >= 3 else 0

    def build(n: int) -> Hypothesis:
        start, stop = bounds[n]
        return _group_hypothesis([ordered[k] for k in listed[start:stop]])

    return alone, _Groups(joined[offsets].astype(np.int64), table[joined[offsets], 0], all_ratio_only, triangles,
                          group_distance, build)


def _group_hypothesis(group: list[Match]) -> Hypothesis:
    """The hypothesis of a group from its matches in the order they joined (repeats included): the mapping in the
    order its model conics were first set, the distinct matches."""
    mapping: dict[int, int] = {}
    for m in group:
        mapping.setdefault(m.model_pair[0], m.image_pair[0])
        mapping.setdefault(m.model_pair[1], m.image_pair[1])
    return _hypothesis_of(group[0].model_id, group[0].label, mapping, list(dict.fromkeys(group)))


def _grouped_compiled(kernel: ModuleType, ordered: Sequence[Match], joining: list[int]
                      ) -> tuple[list[int], list[Hypothesis]]:
    """:func:`_grouped` by the compiled kernel (``_kernels/match_groups.cpp``): the kernel groups the matches'
    correspondences, and each group's hypothesis is made here from its matches in the order they joined."""
    if not joining:
        return [], []
    table = np.array([(m.model_id, m.model_pair[0], m.image_pair[0], m.model_pair[1], m.image_pair[1])
                      for m in (ordered[k] for k in joining)], dtype=np.int64)
    _, _, members, sizes = kernel.group_matches(*table.T)
    made, groups, start = [], [], 0
    for size in sizes.tolist():
        group = [ordered[joining[k]] for k in members[start:start + size].tolist()]
        start += size
        made.append(joining[int(members[start - size])])
        groups.append(_group_hypothesis(group))
    return made, groups


def _triangles(edges: set[tuple[int, int]]) -> int:
    """Triangles of the graph whose edges are the image conic pairs ``(a, b)``, ``a < b``: each counted once,
    from its edge of the two smallest conics."""
    neighbours: dict[int, set[int]] = {}
    for a, b in edges:
        neighbours.setdefault(a, set()).add(b)
        neighbours.setdefault(b, set()).add(a)
    return sum(1 for a, b in edges for c in neighbours[a] & neighbours[b] if c > b)


def interleave_models(hypotheses: Sequence[Hypothesis]) -> list[Hypothesis]:
    """``hypotheses`` (strongest first, as :func:`group_matches` ranks them) taken model by model in turn.

    Every model's best hypothesis comes first, in the given order, then every
    model's second best, and so on: a model whose many pairs give a cluttered
    frame hundreds of chance hypotheses (a label of many conics) takes one
    place per round, like a model of one pair, so a budget of the first ``n``
    reaches the best few of every model that has any.
    """
    seen: dict[int, int] = {}
    rounds = []
    for position, hyp in enumerate(hypotheses):
        rounds.append((seen.get(hyp.model_id, 0), position))
        seen[hyp.model_id] = seen.get(hyp.model_id, 0) + 1
    return [hypotheses[position] for _, position in sorted(rounds)]
