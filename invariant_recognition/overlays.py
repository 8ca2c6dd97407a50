"""Debug overlays: the conics found and the labels recognised, drawn on the image.

What the nodes publish on ``~/debug_image`` (``bgr8``): the conic detector
draws each fitted ellipse, green when exact and yellow otherwise; the
recognizer draws each detection's model conics mapped into the image by its
homography, red, with the label and score beside them.  numpy and OpenCV
only: the nodes convert the messages.  Ellipses that are not finite or are
larger than :data:`_LARGEST_AXIS_PX` (a conic near a degenerate one) are
left out, since OpenCV cannot draw them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cv2
import numpy as np

from .conic import Ellipse, matrix_to_ellipse, transform_conic
from .errors import GeometryError

__all__ = ["conics_overlay", "detections_overlay", "grey_to_bgr"]

#: Ellipses with an axis longer than this (px) are not drawn.
_LARGEST_AXIS_PX = 1e5
#: Fractional bits of the conic detector's sub-pixel ellipse drawing.
_SHIFT = 4
_EXACT, _OTHER, _LABEL = (0, 255, 0), (0, 255, 255), (0, 0, 255)


def grey_to_bgr(grey: np.ndarray) -> np.ndarray:
    """A BGR canvas of a grey image (``uint8``, or 16 bits scaled to 8)."""
    if grey.dtype != np.uint8:
        grey = (grey / 257).astype(np.uint8)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


def _drawable(e: Ellipse | None) -> bool:
    return e is not None and bool(np.isfinite([e.cx, e.cy, e.a, e.b]).all()) and max(e.a, e.b) <= _LARGEST_AXIS_PX


def conics_overlay(grey: np.ndarray, conics: Sequence) -> np.ndarray:
    """``grey`` as BGR with each fitted conic's ellipse (``.ellipse``, ``.kind``) drawn, to 1/16 px.

    The ellipses are in undistorted pixels, so the drawing is approximate on a distorted lens.
    """
    canvas = grey_to_bgr(grey)
    scale = 1 << _SHIFT
    for conic in conics:
        e = conic.ellipse
        if not _drawable(e):
            continue
        colour = _EXACT if conic.kind == "exact" else _OTHER
        cv2.ellipse(canvas, (int(round(e.cx * scale)), int(round(e.cy * scale))),
                    (int(round(e.a * scale)), int(round(e.b * scale))), float(np.degrees(e.theta)), 0, 360, colour, 1,
                    cv2.LINE_AA, _SHIFT)
    return canvas


def detections_overlay(grey: np.ndarray, detections: Sequence,
                       model_conics: Callable[[int], Sequence[np.ndarray]]) -> np.ndarray:
    """``grey`` as BGR with each detection's model conics (``model_conics(model_id)``, plane coordinates)
    mapped by its ``.homography`` and drawn, and ``.label`` and ``.score`` written at the first of them."""
    canvas = grey_to_bgr(grey)
    for det in detections:
        anchor = None
        for conic in model_conics(det.model_id):
            try:
                e = matrix_to_ellipse(transform_conic(conic, det.homography))
            except GeometryError:
                continue
            if not _drawable(e):
                continue
            cv2.ellipse(canvas, (int(round(e.cx)), int(round(e.cy))), (int(round(e.a)), int(round(e.b))),
                        float(np.degrees(e.theta)), 0, 360, _LABEL, 2, cv2.LINE_AA)
            anchor = anchor or (int(e.cx), int(e.cy))
        if anchor is not None:
            cv2.putText(canvas, f"{det.label} {det.score:.2f}", anchor, cv2.FONT_HERSHEY_SIMPLEX, 0.5, _LABEL, 1,
                        cv2.LINE_AA)
    return canvas
