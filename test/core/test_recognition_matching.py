"""The cuts a frame's matches go through before grouping (recognition.matching)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from invariant_recognition.recognition.matching import _cut


def test_ratio_only_matches_stay_only_where_they_can_join_something() -> None:
    # Model 1 has other pairs: its ratio-only match on conics (5, 6) shares conic 5 with a homography match and
    # stays; the one on (7, 8) shares nothing and goes.  Model 2 is concentric only: its ratio-only match stays.
    # Model 3's homography match on conic 7 anchors nothing of model 1.
    model = np.array([1, 1, 1, 2, 3])
    image = np.array([[4, 5], [5, 6], [7, 8], [7, 8], [7, 9]])
    ratio_only = np.array([False, True, True, True, False])
    distance = np.array([0.5, 0.2, 0.1, 0.3, 0.4])
    models = {1: SimpleNamespace(only_concentric=False), 2: SimpleNamespace(only_concentric=True),
              3: SimpleNamespace(only_concentric=False)}
    assert _cut(model, image, ratio_only, distance, models.__getitem__, 10).tolist() == [0, 1, 3, 4]


def test_each_model_keeps_its_nearest_matches_ties_in_order() -> None:
    model = np.array([1, 2, 1, 1, 2, 1])
    image = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [8, 9], [10, 11]])
    distance = np.array([0.9, 0.5, 0.3, 0.3, 0.1, 0.3])
    models = {1: SimpleNamespace(only_concentric=False), 2: SimpleNamespace(only_concentric=False)}
    kept = _cut(model, image, np.zeros(6, dtype=bool), distance, models.__getitem__, 2)
    assert kept.tolist() == [1, 2, 3, 4]  # model 1: the first two at 0.3; model 2: both


def test_matches_of_hit_columns_are_those_of_hit_lists(tmp_path) -> None:
    # A frame's hits given as the model base's columns or as its lists: the same matches, field by field.
    from invariant_recognition.conic import Ellipse, ellipse_to_matrix, transform_conic
    from invariant_recognition.frame import describe
    from invariant_recognition.invariants.concentric import IMAGE_TOLERANCE, concentric_pair_flags, ellipse_shapes
    from invariant_recognition.modelbase import ModelBase, model_from_conics
    from invariant_recognition.recognition import RecognitionParams
    from invariant_recognition.recognition.matching import frame_matches, matches_of

    layouts = {
        "disks": [Ellipse(-20, 0, 12, 12, 0), Ellipse(20, 0, 8, 8, 0)],
        "ring": [Ellipse(0, 0, 20, 20, 0), Ellipse(0, 0, 14, 14, 0), Ellipse(35, 0, 6, 6, 0)],  # a concentric pair
        "three": [Ellipse(0, 0, 15, 10, 0.3), Ellipse(30, 5, 6, 6, 0), Ellipse(-5, 30, 9, 5, 1.0)],
    }
    rng = np.random.default_rng(3)
    with ModelBase.open(tmp_path / "m.sqlite", writable=True) as base:
        base.add_many([model_from_conics(name, [ellipse_to_matrix(e) for e in es], units="mm", tolerance=0.1)
                       for name, es in layouts.items()])
        conics = []
        for k, es in enumerate(layouts.values()):
            h = np.array([[3.0, 0.2, 150.0 + 160 * k], [-0.1, 2.6, 240.0], [2e-4, 1e-4, 1.0]])
            conics += [transform_conic(ellipse_to_matrix(e), h) for e in es]
        conics += [ellipse_to_matrix(Ellipse(*rng.uniform([0, 0, 8, 4], [640, 480, 40, 20]), rng.uniform(0, 3)))
                   for _ in range(25)]
        descriptors = describe(conics, pair_reach=np.inf, pair_neighbours=40)
        rows = np.array([d.values[:2] for d in descriptors])
        sigmas = [(0.01 * abs(d.values[0]), 0.01 * abs(d.values[1])) for d in descriptors]
        pairs = [d.features for d in descriptors]
        image = np.array(pairs)
        concentric = concentric_pair_flags(ellipse_shapes(conics), IMAGE_TOLERANCE, image[:, 0], image[:, 1])
        params = RecognitionParams()
        lists = base.lookup(rows, "I", params.max_distance, params.max_hits)
        columns = base.lookup_columns(rows, "I", params.max_distance, params.max_hits)
        assert sum(map(len, lists)) > 30 and concentric.any()
        entries: dict = {}

        def model_of(model_id):
            model = base.get(model_id)
            entries.update({(model_id, (p.i, p.j)): p for p in model.pairs})
            return model

        for make in (frame_matches, matches_of):
            a = make(pairs, rows, sigmas, lists, model_of, entries, concentric, params)
            b = make(pairs, rows, sigmas, columns, model_of, entries, concentric, params)
            if make is frame_matches:
                assert a.found == b.found > 0
                a, b = list(a.matches), list(b.matches)
            assert a == b and any(m.ratio_only for m in a) and {m.label for m in a} >= {"disks", "ring", "three"}
