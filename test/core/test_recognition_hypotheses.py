"""Grouping model-base hits into one hypothesis per object instance (recognition.hypotheses)."""

from __future__ import annotations

import random

import pytest

from invariant_recognition.recognition.hypotheses import (
    Match,
    best_hypotheses,
    group_matches,
    interleave_models,
    match_from_hit,
)


def _m(model_id: int, image_pair: tuple[int, int], model_pair: tuple[int, int], distance: float = 1.0) -> Match:
    return Match(model_id, f"m{model_id}", image_pair, model_pair, distance, (3.0, 4.0))


def test_three_pairs_of_one_instance_make_one_hypothesis() -> None:
    # Image conics 4, 7, 9 are model conics 0, 1, 2 of model 5.
    matches = [_m(5, (4, 7), (0, 1), 0.5), _m(5, (7, 9), (1, 2), 1.5), _m(5, (4, 9), (0, 2), 0.8)]
    [hyp] = group_matches(matches)
    assert dict(hyp.correspondences) == {0: 4, 1: 7, 2: 9}
    assert hyp.distance == 0.5
    assert hyp.image_conics == (4, 7, 9)
    assert len(hyp.matches) == 3


def test_two_instances_of_one_model_stay_apart() -> None:
    [a, b] = group_matches([_m(1, (0, 1), (0, 1)), _m(1, (2, 3), (0, 1), 2.0)])
    assert {tuple(sorted(h.correspondences.values())) for h in (a, b)} == {(0, 1), (2, 3)}


def test_conflicting_correspondences_stay_apart() -> None:
    # Same image conic 0 taken as model conic 0 and as model conic 1.
    hyps = group_matches([_m(1, (0, 1), (0, 1)), _m(1, (0, 2), (1, 2), 2.0)])
    assert len(hyps) == 2


def test_different_models_never_merge() -> None:
    hyps = group_matches([_m(1, (0, 1), (0, 1)), _m(2, (0, 1), (0, 1))])
    assert sorted(h.model_id for h in hyps) == [1, 2]


def test_late_bridge_merges_groups() -> None:
    # (0,1) and (2,3) share nothing until (1,2) arrives, last by distance.
    matches = [_m(3, (0, 1), (0, 1), 0.1), _m(3, (2, 3), (2, 3), 0.2), _m(3, (1, 2), (1, 2), 0.9)]
    [hyp] = group_matches(matches)
    assert dict(hyp.correspondences) == {0: 0, 1: 1, 2: 2, 3: 3}


def test_hit_orders() -> None:
    assert match_from_hit((4, 7), (1.0, 2.0), 1, "x", (0, 1), False, 0.3)[0].model_pair == (0, 1)
    assert match_from_hit((4, 7), (1.0, 2.0), 1, "x", (0, 1), True, 0.3)[0].model_pair == (1, 0)
    both = match_from_hit((4, 7), (1.0, 2.0), 1, "x", (0, 1), None, 0.3)
    assert [m.model_pair for m in both] == [(0, 1), (1, 0)]


def test_ambiguous_order_gives_both_assignments() -> None:
    # A model pair with nearly equal invariants: the other order is in reach too.
    both = match_from_hit((4, 7), (3.0, 3.01), 1, "x", (0, 1), False, 0.2, other_distance=0.4)
    assert [(m.model_pair, m.distance) for m in both] == [((0, 1), 0.2), ((1, 0), 0.4)]
    # The two assignments conflict, so they stay two hypotheses for verification to decide.
    assert len(group_matches(both)) == 2


def test_triangles_of_matched_pairs_rank_an_instance_above_a_longer_chain() -> None:
    # Model 1: a chain of clutter 0-1-2-3-4 (four matches through one shared conic at a time, all nearer);
    # model 2: three conics matched pairwise (one triangle).
    chain = [_m(1, (k, k + 1), (k, k + 1), 0.1 * (k + 1)) for k in range(4)]
    instance = [_m(2, (10, 11), (0, 1), 1.0), _m(2, (11, 12), (1, 2), 1.1), _m(2, (10, 12), (0, 2), 1.2)]
    first, second = group_matches(chain + instance)
    assert (first.model_id, first.triangles) == (2, 1)
    assert (second.model_id, second.triangles, len(second.correspondences)) == (1, 0, 5)


@pytest.mark.parametrize(("pairs", "triangles"), [
    ([(a, b) for a in range(5) for b in range(a + 1, 5)], 10),  # five conics matched pairwise: C(5, 3)
    ([(a, b) for a in range(4) for b in range(a + 1, 4)] + [(3, 4)], 4),  # four pairwise, one more hanging on
    ([(0, 1), (1, 2), (2, 3), (3, 0)], 0),  # a cycle of four: no three matched pairwise
])
def test_triangles_count_every_three_conics_matched_pairwise_once(pairs: list, triangles: int) -> None:
    # Image conic k is model conic k: every match is consistent with every other.
    [hyp] = group_matches([_m(3, pair, pair, 0.1 * (n + 1)) for n, pair in enumerate(pairs)])
    assert hyp.triangles == triangles


def test_ratio_only_matches_join_an_instance_but_come_last() -> None:
    ring = Match(4, "m4", (0, 1), (0, 1), 0.05, (3.5, 3.7), ratio_only=True)  # the nearest
    disk = [_m(4, (0, 2), (0, 2), 0.8), _m(4, (1, 2), (1, 2), 0.9)]
    [hyp] = group_matches([ring, *disk])
    assert [m.ratio_only for m in hyp.matches] == [False, False, True]
    assert hyp.distance == 0.8 and not hyp.ratio_only and hyp.triangles == 1
    [alone] = group_matches([ring])
    assert alone.ratio_only


def test_match_from_hit_carries_ratio_only() -> None:
    matches = match_from_hit((3, 5), (3.5, 3.7), 2, "ring", (0, 1), False, 0.4, 0.6, ratio_only=True)
    assert [m.ratio_only for m in matches] == [True, True]


def test_models_take_turns_in_the_interleaved_order() -> None:
    # Model 1's chance hypotheses all rank above model 2's one; interleaved, each model's best comes first.
    chain = [_m(1, (2 * k, 2 * k + 1), (0, 1), 0.1 * (k + 1)) for k in range(4)]
    other = [_m(2, (20, 21), (0, 1), 2.0)]
    ranked = group_matches(chain + other)
    assert [h.model_id for h in ranked] == [1, 1, 1, 1, 2]
    interleaved = interleave_models(ranked)
    assert [(h.model_id, h.distance) for h in interleaved] == [(1, 0.1), (2, 2.0), (1, 0.2), (1, pytest.approx(0.3)),
                                                            (1, 0.4)]


def test_isolated_matches_are_hypotheses_of_their_own_in_distance_order() -> None:
    # Matches 0-1 and 5-6 share no correspondence with any other; 2-3 and 3-4 share image conic 3.
    matches = [_m(1, (5, 6), (0, 1), 0.9), _m(1, (0, 1), (0, 1), 0.2), _m(1, (2, 3), (0, 1), 0.5),
               _m(1, (3, 4), (1, 2), 0.6)]
    hyps = group_matches(matches)
    assert [(dict(h.correspondences), len(h.matches)) for h in hyps] == [
        ({0: 0, 1: 1}, 1), ({0: 2, 1: 3, 2: 4}, 2), ({0: 5, 1: 6}, 1)]


def test_a_match_that_agrees_with_none_sharing_its_conics_stays_alone() -> None:
    # (0, 1) -> (0, 1) and (0, 2) -> (0, 1) share 0 -> 0 but map model conic 1 to two image conics; (0, 3) -> (0, 2)
    # agrees with both and joins the first; the same match twice is one hypothesis of one match.
    first, second, third = _m(4, (0, 1), (0, 1), 0.1), _m(4, (0, 2), (0, 1), 0.2), _m(4, (0, 3), (0, 2), 0.3)
    hyps = group_matches([second, third, first, first])
    assert [(dict(h.correspondences), h.matches) for h in hyps] == [
        ({0: 0, 1: 1, 2: 3}, (first, third)), ({0: 0, 1: 2}, (second,))]


def _random_matches(rng: random.Random, count: int) -> list[Match]:
    """Chance matches of three models (2, 4 and 6 conics) among 12 image conics, some ratio-only."""
    out = []
    for _ in range(count):
        model_id = rng.choice((1, 2, 3))
        a, b = rng.sample(range((2, 4, 6)[model_id - 1]), 2)
        i, j = rng.sample(range(12), 2)
        out.append(Match(model_id, f"m{model_id}", (i, j), (a, b), round(rng.uniform(0, 3), 1), (3.0, 4.0),
                         rng.random() < 0.2))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_best_hypotheses_are_the_first_interleaved_worth_verifying(seed: int) -> None:
    # The reference: every hypothesis made, filtered, interleaved and cut; distances on a 0.1 grid make ties.
    rng = random.Random(seed)
    matches = _random_matches(rng, rng.choice((5, 40, 200)))

    def worth(model_id: int, ratio_only: bool, has_triangles: bool) -> bool:
        return not ratio_only or (model_id == 3 and has_triangles)

    for count in (1, 7, 1000):
        want = interleave_models([h for h in group_matches(matches) if worth(h.model_id, h.ratio_only,
                                                                               h.triangles > 0)])[:count]
        assert best_hypotheses(matches, worth, count) == want
