"""Debug overlays: the ellipses drawn where the conics are, in their colours, and what cannot be drawn left out."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from invariant_recognition.conic import Ellipse, ellipse_to_matrix
from invariant_recognition.overlays import conics_overlay, detections_overlay, grey_to_bgr

E = Ellipse(160.0, 120.0, 50.0, 30.0, 0.3)


# Anti-aliased lines blend their colour into the background: a pixel counts by which channels dominate (BGR).
def GREEN(p: np.ndarray) -> bool:
    return p[1] - max(p[0], p[2]) > 30


def YELLOW(p: np.ndarray) -> bool:
    return min(p[1], p[2]) - p[0] > 30


def RED(p: np.ndarray) -> bool:
    return p[2] - max(p[0], p[1]) > 30


def _on_outline(canvas: np.ndarray, e: Ellipse, colour) -> float:
    """Share of 64 points on ``e``'s outline whose nearest pixel, or a neighbour, is of ``colour``."""
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    c, s = np.cos(e.theta), np.sin(e.theta)
    x = e.cx + e.a * np.cos(t) * c - e.b * np.sin(t) * s
    y = e.cy + e.a * np.cos(t) * s + e.b * np.sin(t) * c
    hits = 0
    for xi, yi in zip(np.round(x).astype(int), np.round(y).astype(int)):
        patch = canvas[yi - 1:yi + 2, xi - 1:xi + 2].reshape(-1, 3)
        hits += any(colour(p.astype(int)) for p in patch)
    return hits / len(t)


def test_grey_of_16_bits_becomes_an_8_bit_bgr_canvas() -> None:
    canvas = grey_to_bgr(np.full((4, 5), 257 * 200, dtype=np.uint16))
    assert canvas.shape == (4, 5, 3) and canvas.dtype == np.uint8 and (canvas == 200).all()


def test_exact_conics_are_drawn_green_on_their_outline_and_others_yellow() -> None:
    grey = np.full((240, 320), 90, dtype=np.uint8)
    other = Ellipse(60.0, 60.0, 20.0, 12.0, 0.0)
    canvas = conics_overlay(grey, [SimpleNamespace(ellipse=E, kind="exact"), SimpleNamespace(ellipse=other, kind="general")])
    assert _on_outline(canvas, E, GREEN) > 0.9 and _on_outline(canvas, E, YELLOW) == 0
    assert _on_outline(canvas, other, YELLOW) > 0.9
    assert (canvas[120, 160] == 90).all()  # the inside untouched


def test_conics_that_cannot_be_drawn_are_left_out() -> None:
    grey = np.full((240, 320), 90, dtype=np.uint8)
    bad = [SimpleNamespace(ellipse=None, kind="general"),
           SimpleNamespace(ellipse=Ellipse(float("nan"), 1.0, 2.0, 1.0, 0.0), kind="exact"),
           SimpleNamespace(ellipse=Ellipse(10.0, 10.0, 1e6, 1.0, 0.0), kind="exact")]
    assert (conics_overlay(grey, bad) == 90).all()


def test_a_detection_is_drawn_through_its_homography_with_its_label() -> None:
    grey = np.zeros((240, 320), dtype=np.uint8)
    model = Ellipse(0.0, 0.0, 25.0, 15.0, 0.3)  # plane coordinates; the homography scales by 2 and moves it
    H = np.array([[2.0, 0.0, 160.0], [0.0, 2.0, 120.0], [0.0, 0.0, 1.0]])
    det = SimpleNamespace(model_id=7, label="pair_01", score=0.93, homography=H)
    canvas = detections_overlay(grey, [det], lambda model_id: [ellipse_to_matrix(model)] if model_id == 7 else [])
    assert _on_outline(canvas, E, RED) > 0.9
    assert (canvas[100:125, 160:230] > 0).any()  # the label's text at the ellipse's centre
