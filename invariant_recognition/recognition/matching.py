"""From model-base hits to matches: per-query distances, kinds, and the nearest matches of each model.

A hit is kept when the model pair and the image pair are of the same kind
(concentric and homothetic or not: a view keeps a double contact and makes
none) and, in either conic order, within ``max_distance`` of the model pair in
the descriptor's own window (:func:`query_distance`, Forsyth et al. §VI-B).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from ..modelbase.index import Hit, HitColumns
from ..modelbase.model import Model, PairInvariants
from .hypotheses import Hypothesis, Match, MatchTable
from .params import RecognitionParams

__all__ = ["FrameMatches", "frame_matches", "matches_of", "query_distance", "nearest_per_model", "worth_verifying", "worth_verifying_kind"]


class FrameMatches(NamedTuple):
    """The matches a frame keeps for grouping (:func:`frame_matches`, as columns) and how many its hits made
    before the cuts."""

    matches: MatchTable
    found: int


def frame_matches(
    pairs: Sequence[tuple[int, int]] | np.ndarray,
    rows: Sequence[Sequence[float]] | np.ndarray,
    sigmas: Sequence[Sequence[float]] | np.ndarray,
    hits: Sequence[Sequence[Hit]] | HitColumns,
    model_of: Callable[[int], Model],
    entries: dict[tuple[int, tuple[int, int]], PairInvariants],
    concentric_image: np.ndarray,
    params: RecognitionParams,
) -> FrameMatches:
    """:func:`matches_of`, less the matches that can join no hypothesis worth verifying, then less all but each
    model's ``matches_per_model`` nearest (:func:`nearest_per_model`), in their order; only those kept are built.

    A ratio-only match of a model that has other pairs (not :attr:`Model.only_concentric`) and that shares no
    image conic with one of that model's matches that fix a homography can join nothing that is verified.
    """
    return _matches(pairs, rows, sigmas, hits, model_of, entries, concentric_image, params, True)


def matches_of(
    pairs: Sequence[tuple[int, int]] | np.ndarray,
    rows: Sequence[Sequence[float]] | np.ndarray,
    sigmas: Sequence[Sequence[float]] | np.ndarray,
    hits: Sequence[Sequence[Hit]] | HitColumns,
    model_of: Callable[[int], Model],
    entries: dict[tuple[int, tuple[int, int]], PairInvariants],
    concentric_image: np.ndarray,
    params: RecognitionParams,
) -> list[Match]:
    """The matches of a frame's hits, per descriptor and hit in order (see :func:`.recognizer.recognize_descriptors`).

    ``pairs``, ``rows``, ``sigmas``: per descriptor its image conics, ``(I1, I2)`` and their sigmas; ``hits``:
    its model-base hits (lists per descriptor, or :class:`~invariant_recognition.modelbase.index.HitColumns`);
    ``model_of``: a model by id (filling ``entries``, the model pairs by ``(model id,
    pair)``); ``concentric_image``: per descriptor, whether its two image conics are concentric and homothetic.  A hit whose model
    pair and image pair differ in kind is dropped; an ordered hit is kept in each conic order whose per-query
    distance (:func:`query_distance`, here for all hits at once) is within ``max_distance``.
    """
    return list(_matches(pairs, rows, sigmas, hits, model_of, entries, concentric_image, params, False).matches)


def _matches(
    pairs: Sequence[tuple[int, int]] | np.ndarray,
    rows: Sequence[Sequence[float]] | np.ndarray,
    sigmas: Sequence[Sequence[float]] | np.ndarray,
    hits: Sequence[Sequence[Hit]] | HitColumns,
    model_of: Callable[[int], Model],
    entries: dict[tuple[int, tuple[int, int]], PairInvariants],
    concentric_image: np.ndarray,
    params: RecognitionParams,
    cut: bool,
) -> FrameMatches:
    """:func:`matches_of` (``cut`` False) or :func:`frame_matches` (``cut`` True)."""
    columns = hits if isinstance(hits, HitColumns) else HitColumns.of(hits)
    if not len(columns.owner):
        return FrameMatches(MatchTable.of([]), 0)
    owner, ids, model_pairs, swapped, unordered = (columns.owner, columns.model_id, columns.pair, columns.swapped,
                                                   columns.unordered)
    # Per distinct (model, model pair): its place in a table of kinds and model invariants.
    span = int(model_pairs.max()) + 1
    rank = np.unique(ids, return_inverse=True)[1].ravel()  # ids may be as large as int64 allows
    codes = (rank * span + model_pairs[:, 0]) * span + model_pairs[:, 1]
    _, first, place = np.unique(codes, return_index=True, return_inverse=True)
    keys = list(zip(ids[first].tolist(), map(tuple, model_pairs[first].tolist())))
    kinds = [key[1] in model_of(key[0]).concentric_pairs for key in keys]
    known = [entries.get(key) for key in keys]
    place = place.ravel()
    ratio_only = np.array(kinds, dtype=bool)[place]
    kept = ratio_only == np.asarray(concentric_image, dtype=bool)[owner]
    has_entry = np.array([e is not None for e in known], dtype=bool)[place]
    ordered = kept & has_entry & ~unordered
    plain = kept & ~ordered
    # Each ordered hit in its own conic order and in the other (per-query distances, all at once).
    model = np.array([(e.i1, e.i2, e.sigma1, e.sigma2) if e is not None else (np.nan,) * 4 for e in known],
                     dtype=float)[place]
    row_values = np.asarray(rows, dtype=float)[:, :2]
    query = row_values[owner]
    sigma = np.asarray(sigmas, dtype=float)[owner, :2]
    with np.errstate(invalid="ignore"):
        straight = _query_distances(model, query, sigma, params)
        crossed = _query_distances(model, query[:, ::-1], sigma[:, ::-1], params)
    own = np.where(swapped, crossed, straight)
    other = np.where(swapped, straight, crossed)
    limit = params.max_distance
    own_ok, other_ok = own <= limit, other <= limit
    ordered &= own_ok | other_ok
    # The nearer order first (on a tie, the one that is not swapped): the other one when it is within the limit
    # and the hit's own is not, or is farther.
    flip = other_ok & (~own_ok | (other < own) | ((other == own) & swapped))
    first_distance = np.where(flip, other, own)
    second_distance = np.where(flip, own, other)
    has_second = np.where(flip, own_ok, other_ok)
    backward = swapped ^ flip  # the first match takes the model pair reversed
    # A plain hit (order-free, or without stored model invariants) as match_from_hit makes it.
    plain_distance = columns.distance
    first_distance = np.where(plain, plain_distance, first_distance)
    second_distance = np.where(plain, plain_distance, second_distance)
    has_second = np.where(plain, unordered, has_second)
    backward = np.where(plain, swapped & ~unordered, backward)
    which = np.flatnonzero(ordered | plain)
    second = which[has_second[which]]
    # Per hit its first match, then its second, in hit order.
    order = np.argsort(np.concatenate([2 * which, 2 * second + 1]), kind="stable")
    hit_of = np.concatenate([which, second])[order]
    is_second = np.concatenate([np.zeros(len(which), dtype=bool), np.ones(len(second), dtype=bool)])[order]
    reverse = backward[hit_of] ^ is_second
    distances_of = np.where(is_second, second_distance[hit_of], first_distance[hit_of])
    found = len(hit_of)
    model_ids = ids[hit_of]
    image_pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)[owner[hit_of]]
    if cut and found:
        chosen = _cut(model_ids, image_pairs, ratio_only[hit_of], distances_of, model_of, params.matches_per_model)
        hit_of, reverse, distances_of = hit_of[chosen], reverse[chosen], distances_of[chosen]
        model_ids, image_pairs = model_ids[chosen], image_pairs[chosen]
    model_pair = model_pairs[hit_of]
    model_pair = np.where(reverse[:, None], model_pair[:, ::-1], model_pair)
    invariants = list(zip(row_values[:, 0].tolist(), row_values[:, 1].tolist()))
    table = MatchTable(model_ids, model_pair, image_pairs, distances_of, ratio_only[hit_of], owner[hit_of], invariants,
                       columns.labels)
    return FrameMatches(table, found)


def _cut(model: np.ndarray, image: np.ndarray, ratio_only: np.ndarray, distance: np.ndarray,
         model_of: Callable[[int], Model], per_model: int) -> np.ndarray:
    """Places (ascending) of the matches :func:`frame_matches` keeps, from per match its model id, ``(k, 2)``
    image conics, kind and distance."""
    span = int(image.max()) + 1
    codes = model[:, None] * span + image
    anchored = np.unique(codes[~ratio_only].ravel())
    models = np.unique(model)
    concentric_only = np.array([model_of(m).only_concentric for m in models.tolist()], dtype=bool)
    keep = (~ratio_only | concentric_only[np.searchsorted(models, model)] | np.isin(codes[:, 0], anchored)
            | np.isin(codes[:, 1], anchored))
    places = np.flatnonzero(keep)
    # Each model's per_model nearest, ties in their order.
    order = np.lexsort((places, distance[places], model[places]))
    grouped = model[places][order]
    starts = np.flatnonzero(np.concatenate(([True], grouped[1:] != grouped[:-1])))
    rank = np.arange(len(order)) - np.repeat(starts, np.diff(np.append(starts, len(order))))
    return np.sort(places[order][rank < per_model])


def _query_distances(model: np.ndarray, query: np.ndarray, sigma: np.ndarray, params: RecognitionParams) -> np.ndarray:
    """:func:`query_distance` of ``(n, 2)`` queries (in the model pair's conic order) and their ``(n, 2)`` sigmas
    from ``(n, 4)`` model pairs ``(i1, i2, sigma1, sigma2)``, as an ``(n,)`` array."""
    tol = model[:, 2:].copy()
    if params.query_sigma_scale > 0:
        with np.errstate(invalid="ignore"):
            narrow = np.hypot(params.model_tolerance_floor * tol, params.query_sigma_scale * sigma)
            tol = np.where(np.isfinite(sigma), np.minimum(tol, narrow), tol)
    return np.sqrt((((query - model[:, :2]) / tol) ** 2).sum(axis=1))


def worth_verifying(hyp: Hypothesis, model: Model) -> bool:
    """Whether ``hyp`` can give a homography to verify (see :func:`.recognizer.recognize_descriptors`)."""
    return worth_verifying_kind(model, hyp.ratio_only, hyp.triangles > 0)


def worth_verifying_kind(model: Model, ratio_only: bool, has_triangles: bool) -> bool:
    """:func:`worth_verifying` of a hypothesis of ``model`` from whether all its matches are ratio-only and
    whether it has triangles of matched pairs."""
    if not ratio_only:
        return True
    return model.only_concentric and (len(model.conics) == 2 or has_triangles)


def query_distance(entry: PairInvariants, query: tuple[float, float], sigma: Sequence[float], swapped: bool,
                    params: RecognitionParams) -> float:
    """Distance of the image pair ``query = (I1, I2)`` from a model pair, per-query tolerance units.

    ``swapped``: the query's first conic is the model pair's second.
    ``sigma``: the query's propagated sigmas of ``(I1, I2)`` (NaN when
    unknown).  Each invariant's tolerance is ``min(sigma_m, sqrt((floor
    sigma_m)^2 + (scale sigma_q)^2))`` (:class:`RecognitionParams`), so the
    distance is never below the index's (model tolerance) distance.
    """
    q1, q2 = (query[1], query[0]) if swapped else query
    s1, s2 = (float(sigma[1]), float(sigma[0])) if swapped else (float(sigma[0]), float(sigma[1]))
    total = 0.0
    for q, value, model_sigma, query_sigma in ((q1, entry.i1, entry.sigma1, s1), (q2, entry.i2, entry.sigma2, s2)):
        tol = model_sigma
        if params.query_sigma_scale > 0 and math.isfinite(query_sigma):
            tol = min(tol, math.hypot(params.model_tolerance_floor * model_sigma, params.query_sigma_scale * query_sigma))
        total += ((q - value) / tol) ** 2
    return math.sqrt(total)


def nearest_per_model(matches: list[Match], count: int) -> list[Match]:
    """``matches`` less all but the ``count`` nearest (lookup distance) of each model, in their order."""
    by_model: dict[int, list[int]] = {}
    for k, match in enumerate(matches):
        by_model.setdefault(match.model_id, []).append(k)
    if all(len(ks) <= count for ks in by_model.values()):
        return matches
    kept = sorted(k for ks in by_model.values() for k in sorted(ks, key=lambda k: matches[k].distance)[:count])
    return [matches[k] for k in kept]

