"""Visible fractions in the ground truth follow what is drawn.

A circle whose centre is on the image border is half outside (fraction
0.5); a circle whose centre lies on the border of a nearer card drawn over
it is half occluded.  Both are exact by symmetry; the tolerance (0.01) is
the sampling of the curve (1440 points) and the 1/4 px canvas grid.
"""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.camera import Intrinsics
from invariant_recognition.render import Placement, Pose, RenderSettings, catalogue_item, render_frame

K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
INTR = Intrinsics(640, 480, K)


def _frontal(x: float, y: float, z: float) -> Pose:
    return Pose(np.eye(3), np.array([x, y, z]))


def _x_for_pixel(u: float, z: float) -> float:
    """Camera-frame x (m) of a point at depth z that projects to column u."""
    return (u - K[0, 2]) / K[0, 0] * z


@pytest.mark.parametrize("column", [-0.5, 639.5])
def test_circle_centred_on_the_image_border_is_half_visible(column: float) -> None:
    z = 0.5
    frame = render_frame(INTR, [Placement(catalogue_item("ring_01"), _frontal(_x_for_pixel(column, z), 0.0, z))])
    fractions = [c.visible_fraction for c in frame.truth.cards[0].conics]
    np.testing.assert_allclose(fractions, [0.5, 0.5], atol=0.01)


def test_circle_under_the_edge_of_a_nearer_card_is_half_occluded() -> None:
    ring, cover = catalogue_item("ring_01"), catalogue_item("pair_01")
    z_ring, z_cover = 0.5, 0.4
    # The cover's left border (x = -65 mm in its frame) projects onto the ring's centre column.
    x_cover = _x_for_pixel(K[0, 2], z_cover) + cover.width_mm / 2 * 1e-3
    frame = render_frame(INTR, [
        Placement(ring, _frontal(0.0, 0.0, z_ring)),
        Placement(cover, _frontal(x_cover, 0.0, z_cover)),
    ], RenderSettings())
    ring_truth, cover_truth = frame.truth.card("ring_01"), frame.truth.card("pair_01")
    np.testing.assert_allclose([c.visible_fraction for c in ring_truth.conics], [0.5, 0.5], atol=0.01)
    assert [c.visible_fraction for c in cover_truth.conics] == [1.0, 1.0]
    assert cover_truth.draw_order > ring_truth.draw_order
    # What is drawn agrees: right of the centre column the cover's paper, left the ring's ink.
    row = frame.image[239]
    left_ink = int(K[0, 2] - 30 * 1e-3 / z_ring * K[0, 0]) + 3
    assert row[left_ink] < 60 and row[int(K[0, 2]) + 5] > 200


def test_fully_hidden_card_has_zero_visible_fraction() -> None:
    ring, cover = catalogue_item("ring_02"), catalogue_item("gasket_flange")
    frame = render_frame(INTR, [Placement(ring, _frontal(0.0, 0.0, 0.6)), Placement(cover, _frontal(0.0, 0.0, 0.3))])
    assert [c.visible_fraction for c in frame.truth.card("ring_02").conics] == [0.0, 0.0]
