"""From model-base hits to matches: per-query distances, kinds, and the nearest matches of each model.

A hit is kept when the model pair and the image pair are of the same kind
(concentric and homothetic or not: a view keeps a double contact and makes
none) and, in either conic order, within ``max_distance`` of the model pair in
the descriptor's own window (:func:`query_distance`, Forsyth et al. §VI-B).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from ..modelbase.index import Hit
from ..modelbase.model import Model, PairInvariants
from .hypotheses import Hypothesis, Match, match_from_hit
from .params import RecognitionParams

__all__ = ["matches_of", "query_distance", "nearest_per_model", "worth_verifying"]


def matches_of(
    pairs: list[tuple[int, int]],
    rows: Sequence[Sequence[float]],
    sigmas: Sequence[Sequence[float]],
    hits: list[list[Hit]],
    model_of: Callable[[int], Model],
    entries: dict[tuple[int, tuple[int, int]], PairInvariants],
    concentric_image: np.ndarray,
    params: RecognitionParams,
) -> list[Match]:
    """The matches of a frame's hits, per descriptor and hit in order (see :func:`.recognizer.recognize_descriptors`).

    ``pairs``, ``rows``, ``sigmas``: per descriptor its image conics, ``(I1, I2)`` and their sigmas; ``hits``:
    its model-base hits; ``model_of``: a model by id (filling ``entries``, the model pairs by ``(model id,
    pair)``); ``concentric_image``: whether two image conics are concentric and homothetic.  A hit whose model
    pair and image pair differ in kind is dropped; an ordered hit is kept in each conic order whose per-query
    distance (:func:`query_distance`, here for all hits at once) is within ``max_distance``.
    """
    plain: list[tuple[int, Hit, bool]] = []  # (descriptor, hit, ratio_only) of hits without a per-query distance
    ordered: list[tuple[int, Hit, bool, PairInvariants]] = []
    kinds: dict[tuple[int, tuple[int, int]], bool] = {}
    slots: list[tuple[bool, int]] = []  # per kept hit, in order: (ordered?, its index in that list)
    concentric = concentric_image.tolist()
    for n, ((i, j), row_hits) in enumerate(zip(pairs, hits)):
        image_concentric = concentric[i][j]
        for hit in row_hits:
            key = (hit.model_id, hit.pair)
            ratio_only = kinds.get(key)
            if ratio_only is None:
                ratio_only = kinds[key] = key[1] in model_of(hit.model_id).concentric_pairs
            if ratio_only != image_concentric:
                continue
            entry = entries.get(key)
            if entry is None or hit.swapped is None:
                slots.append((False, len(plain)))
                plain.append((n, hit, ratio_only))
            else:
                slots.append((True, len(ordered)))
                ordered.append((n, hit, ratio_only, entry))
    in_order: list[float] = []  # per ordered hit, its distance in the hit's conic order
    reversed_order: list[float] = []  # ... and in the other
    if ordered:
        index = np.array([n for n, _, _, _ in ordered], dtype=np.intp)
        query = np.asarray(rows, dtype=float)[index, :2]
        sigma = np.asarray(sigmas, dtype=float)[index, :2]
        model = np.array([(e.i1, e.i2, e.sigma1, e.sigma2) for _, _, _, e in ordered], dtype=float)
        swapped = np.array([hit.swapped for _, hit, _, _ in ordered], dtype=bool)
        straight = _query_distances(model, query, sigma, params)
        crossed = _query_distances(model, query[:, ::-1], sigma[:, ::-1], params)
        in_order = np.where(swapped, crossed, straight).tolist()
        reversed_order = np.where(swapped, straight, crossed).tolist()
    invariants = [(float(row[0]), float(row[1])) for row in rows]
    matches: list[Match] = []
    limit = params.max_distance
    for is_ordered, k in slots:
        if not is_ordered:
            n, hit, ratio_only = plain[k]
            matches.extend(match_from_hit(pairs[n], invariants[n], hit.model_id, hit.label,
                                          hit.pair, hit.swapped, hit.distance, ratio_only=ratio_only))
            continue
        n, hit, ratio_only, _ = ordered[k]
        # The hit's conic order and the other one, each kept within the limit (not kept: beyond it), the nearer
        # first (on a tie, the order that is not swapped); as match_from_hit makes them.
        own, other = in_order[k], reversed_order[k]
        own_ok, other_ok = own <= limit, other <= limit
        if not (own_ok or other_ok):
            continue
        a, b = hit.pair
        forward, backward = (a, b), (b, a)
        own_pair, other_pair = (backward, forward) if hit.swapped else (forward, backward)
        if other_ok and (not own_ok or (other, not hit.swapped) < (own, hit.swapped)):
            own, other, own_pair, other_pair, other_ok = other, own, other_pair, own_pair, own_ok
        image, values = pairs[n], invariants[n]
        matches.append(Match(hit.model_id, hit.label, image, own_pair, own, values, ratio_only))
        if other_ok:
            matches.append(Match(hit.model_id, hit.label, image, other_pair, other, values, ratio_only))
    return matches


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
    if not hyp.ratio_only:
        return True
    return model.only_concentric and (len(model.conics) == 2 or hyp.triangles > 0)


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

