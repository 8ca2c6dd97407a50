"""The compiled match-grouping kernel (``_kernels/match_groups.cpp``) against the Python reference.

The kernel takes the reference's steps in the same order (joins in distance
order, then merges lowest first), so the hypotheses are the same records,
compared exactly; what the grouping means is checked in
``test_recognition_hypotheses.py`` on both paths.
"""

from __future__ import annotations

import random

import numpy as np
import pytest

from invariant_recognition import _group_kernel as kernel
from invariant_recognition.recognition import hypotheses
from invariant_recognition.recognition.hypotheses import Match, MatchTable, best_hypotheses, group_matches


def _chance_matches(rng: random.Random, count: int, conics: int) -> list[Match]:
    """Matches of three models (3, 5 and 8 conics) among ``conics`` image conics, distances on a 0.1 grid (ties),
    some ratio-only, some repeated."""
    out: list[Match] = []
    for _ in range(count):
        if out and rng.random() < 0.03:
            out.append(rng.choice(out))
            continue
        model_id = rng.choice((3, 5, 8))
        a, b = rng.sample(range(model_id), 2)
        i, j = rng.sample(range(conics), 2)
        out.append(Match(model_id, f"m{model_id}", (i, j), (a, b), round(rng.uniform(0, 3), 1), (1.0, 2.0),
                         rng.random() < 0.1))
    return out


def _instance(model_id: int, image: list[int]) -> list[Match]:
    """Every pair of one instance's conics (model conic k is image conic image[k])."""
    return [Match(model_id, f"m{model_id}", (image[a], image[b]), (a, b), 0.05 * (a + b), (1.0, 2.0))
            for a in range(len(image)) for b in range(a + 1, len(image))]


@pytest.mark.parametrize("seed", range(8))
def test_the_kernel_groups_as_the_reference(seed: int) -> None:
    rng = random.Random(seed)
    matches = _chance_matches(rng, rng.choice((30, 300, 1500)), rng.choice((8, 40, 120)))
    matches += _instance(8, rng.sample(range(200, 260), 8)) + _instance(5, rng.sample(range(300, 340), 5))
    rng.shuffle(matches)
    with hypotheses._switch.use(False):
        want = group_matches(matches)
        want_best = best_hypotheses(matches, lambda *_: True, 50)
    with hypotheses._switch.use(True):
        assert hypotheses._switch.active is kernel
        got = group_matches(matches)
        got_best = best_hypotheses(matches, lambda *_: True, 50)
    assert got == want and got_best == want_best
    assert [list(h.correspondences.items()) for h in got] == [list(h.correspondences.items()) for h in want]
    # The two instances are found whole, each with all its pairs' triangles.
    whole = {h.model_id: h for h in got if len(h.correspondences) == h.model_id and min(h.image_conics) >= 200}
    assert whole[8].triangles == 56 and whole[5].triangles == 10


def test_the_kernel_numbers_groups_in_the_order_made() -> None:
    # Model 1: (0, 1) then (2, 3) make groups 0 and 1; (1, 2) joins group 0, which then absorbs group 1.
    model = np.array([1, 1, 1, 2])
    first, image_first = np.array([0, 2, 1, 0]), np.array([0, 2, 1, 0])
    second, image_second = np.array([1, 3, 2, 1]), np.array([1, 3, 2, 1])
    group, made, members, sizes = kernel.group_matches(model, first, image_first, second, image_second)
    assert group.tolist() == [0, 0, 0, 2] and made.tolist() == [0, 2]
    assert members.tolist() == [0, 2, 1, 3] and sizes.tolist() == [3, 1]


def test_the_kernel_rejects_arrays_of_other_lengths() -> None:
    with pytest.raises(ValueError, match="image_second must be a 1-D array of one entry per match"):
        kernel.group_matches(np.zeros(3), np.zeros(3), np.zeros(3), np.ones(3), np.ones(2))


def test_the_kernel_rejects_a_model_array_that_is_not_1d() -> None:
    with pytest.raises(ValueError, match="model must be a 1-D array"):
        kernel.group_matches(np.zeros((2, 2)), np.zeros(2), np.zeros(2), np.ones(2), np.ones(2))


def test_the_kernel_rejects_conic_indices_out_of_range() -> None:
    with pytest.raises(ValueError, match=r"conic indices must be in \[0, 2\^20\)"):
        kernel.group_matches(np.zeros(1), np.zeros(1), np.array([1 << 20]), np.ones(1), np.ones(1))


def test_the_kernel_rejects_model_ids_out_of_range() -> None:
    with pytest.raises(ValueError, match=r"model ids must be in \[0, 2\^23\)"):
        kernel.group_matches(np.array([-1]), np.zeros(1), np.zeros(1), np.ones(1), np.ones(1))


def test_indices_beyond_the_kernel_group_on_the_reference() -> None:
    matches = _instance(1 << 24, [0, 1, 2])
    with hypotheses._switch.use(True):
        [hyp] = group_matches(matches)
    assert hyp.model_id == 1 << 24 and hyp.triangles == 1


@pytest.mark.parametrize("seed", range(3))
def test_a_match_table_gives_back_its_matches_and_groups_them_as_their_list(seed: int) -> None:
    rng = random.Random(seed)
    matches = _chance_matches(rng, 400, 40) + _instance(8, rng.sample(range(200, 260), 8))
    table = MatchTable.of(matches)
    assert list(table) == matches and len(table) == len(matches)
    assert all(type(m.model_id) is int and type(m.distance) is float and type(m.ratio_only) is bool
               and all(type(v) is int for v in (*m.image_pair, *m.model_pair)) for m in table)
    assert table[2:7] == matches[2:7] and table[-1] == matches[-1]
    backwards = np.arange(len(matches))[::-1]
    assert list(table.take(backwards)) == matches[::-1]
    assert table.keys().tolist() == [[m.model_id, m.model_pair[0], m.image_pair[0], m.model_pair[1], m.image_pair[1]]
                                     for m in matches]
    for compiled in (False, True):
        with hypotheses._switch.use(compiled):
            assert best_hypotheses(table, lambda *_: True, 50) == best_hypotheses(list(matches), lambda *_: True, 50)
            assert group_matches(table) == group_matches(matches)
