"""Outlines crossed by a shallow chord (``detection.detector.chords``), against exact geometry.

The synthetic curve is an ellipse's points with a stretch replaced by the
chord across it (what a nearer card's straight edge leaves of the outline);
the rendered frames are occluded scenes where a blank card cuts a label's
ellipse near its rim and the chain runs on along its edge.  Tolerances: a
conic within 0.2 px (RMS distance of the true ellipse's points) is as good
as the scenes' other exact conics; the chord pulled the fit 0.45 px or
more off, or left it no exact conic.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.conic import Ellipse, ellipse_to_matrix
from invariant_recognition.detection.detector import DetectorParams, detect_conics
from invariant_recognition.detection.detector.chords import chord_edgels
from invariant_recognition.detection.fitting import fit_conic, geometric_distances
from invariant_recognition.recognition.verification import conic_distance_px
from invariant_recognition.render.scene_classes import SCENE_INTRINSICS, scene_class

#: The wide-angle camera of ``bench_recognition.py --camera 640x480:380`` (principal point at the centre).
WIDE_ANGLE = Intrinsics(640, 480, np.array([[380.0, 0.0, 319.5], [0.0, 380.0, 239.5], [0.0, 0.0, 1.0]]))


def _point(e: Ellipse, t: float) -> np.ndarray:
    c, s = math.cos(e.theta), math.sin(e.theta)
    x, y = e.a * math.cos(t), e.b * math.sin(t)
    return np.array([e.cx + c * x - s * y, e.cy + s * x + c * y])


def test_a_chord_across_an_arc_is_left_out_and_the_arc_kept() -> None:
    """An ellipse (30 x 20 px) whose outline between parametric angles 1.2 and 2.0 rad is the chord
    between those points (1.2 px deep at its middle), edgels 1 px apart with noise 0.05 px: the
    edgels more than 0.3 px inside the ellipse are all left out, and all but a few of the arc's kept;
    of the whole outline none."""
    e = Ellipse(200.0, 150.0, 30.0, 20.0, 0.3)
    rng = np.random.default_rng(4)
    arc_t = np.linspace(2.0, 1.2 + 2 * math.pi, 140)
    arc = np.array([_point(e, t) for t in arc_t])
    p, q = _point(e, 1.2), _point(e, 2.0)
    steps = int(np.linalg.norm(q - p))
    chord = p + np.linspace(0.0, 1.0, steps)[1:-1, None] * (q - p)
    points = np.concatenate([arc, chord]) + rng.normal(0.0, 0.05, (len(arc) + len(chord), 2))
    depth = -geometric_distances(ellipse_to_matrix(e), points)
    assert depth[len(arc):].max() >= 1.0
    dropped = chord_edgels(points, fit_conic(points).matrix)
    assert dropped[len(arc):][depth[len(arc):] > 0.3].all()
    assert dropped[: len(arc)].sum() <= 4
    # The whole outline, no chord: nothing is left out.
    whole = np.array([_point(e, t) for t in np.linspace(0.0, 2 * math.pi, 160, endpoint=False)])
    whole += rng.normal(0.0, 0.05, whole.shape)
    assert not chord_edgels(whole, fit_conic(whole).matrix).any()


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "index", "label", "camera"), [(9, 13, "pair_03", None), (11, 18, "pair_06", "wide")],
                         ids=["seed-9-frame-13", "wide-angle-seed-11-frame-18"])
def test_an_ellipse_cut_near_its_rim_by_a_nearer_card_is_fitted_without_the_cut(
        seed: int, index: int, label: str, camera: str | None) -> None:
    """Occluded scenes where a blank card cuts the label's first ellipse near its rim (81-82 % of it
    visible) and the chain runs on along the card's edge: with ``drop_chords`` that ellipse is an
    exact conic within 0.2 px of the renderer's; without, the nearest conic is 0.45 px off or more."""
    intrinsics = SCENE_INTRINSICS if camera is None else WIDE_ANGLE
    frame = scene_class("occluded").render(seed, index, intrinsics)
    truth = frame.truth.card(label).conics[0]
    assert 0.5 <= truth.visible_fraction < 0.9

    def error(params: DetectorParams) -> float:
        found = detect_conics(frame.image, intrinsics, params).exact
        return min(conic_distance_px(truth.image_conic, c.matrix, truth.ellipse) for c in found)

    assert error(DetectorParams()) <= 0.2
    assert error(replace(DetectorParams(), drop_chords=False)) >= 0.45
