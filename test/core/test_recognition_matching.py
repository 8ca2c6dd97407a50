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
