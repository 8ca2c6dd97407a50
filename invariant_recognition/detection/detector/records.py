"""What the conic detector returns: :class:`FittedConic` per conic, :class:`ConicDetections` per image.

All coordinates are pixels with pixel centres at integer coordinates, x
right, y down.  Conic matrices are 3x3 symmetric at unit Frobenius norm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...conic import Ellipse
from ..edges import Edgels
from ...errors import InputError

__all__ = ["KINDS", "FittedConic", "ConicDetections", "empty_detections"]

#: Values of :attr:`FittedConic.kind`.
KINDS = ("exact", "invariant_fit")


@dataclass(frozen=True)
class FittedConic:
    """One conic found in an image.

    ``matrix``: (3, 3) symmetric, unit Frobenius norm, undistorted pixels.
    ``ellipse``: its geometric parameters when it is a real ellipse, else
    None.  ``rms``: geometric RMS residual of the fit, px.  ``support``:
    edgels used.  ``curve_id``: the curve (see :class:`ConicDetections`) it
    was fitted to.  ``kind``: ``"exact"`` (passed the exactness test of
    §III-A) or ``"invariant_fit"`` (a general curve represented by its
    affine-invariant conic, §III-B).  ``covariance``: (6, 6) first-order
    covariance of ``conic_to_coefficients(matrix)``.  ``method``: the fitting
    method used; ``eigen_ratio``: the scatter-matrix eigenvalue ratio.
    """

    matrix: np.ndarray
    ellipse: Ellipse | None
    rms: float
    support: int
    curve_id: int
    kind: str
    covariance: np.ndarray
    method: str = ""
    eigen_ratio: float = float("nan")


@dataclass(frozen=True)
class ConicDetections:
    """Result of :func:`detect_conics` for one image.

    ``conics``: the fitted conics.  ``edgels``: (n, 2) float64 sub-pixel
    edge positions in undistorted pixels (all edgels of the image; those of
    exact conics after the curvature correction, see
    :class:`DetectorParams`).
    ``edgel_curve``: (n,) int32, the curve id of each edgel (-1: on no
    fitted curve; an edgel shared by two merged duplicates: the merged one).  ``curve_offsets``, ``curve_edgels``: curve ``k`` is the ordered
    edgel list ``curve_edgels[curve_offsets[k]:curve_offsets[k + 1]]``
    (indices into ``edgels``).  ``timings_ms``: wall time per stage, ms
    (``edges``, ``curves``, ``undistort``, ``fits``, ``total``).
    ``image_shape``: (h, w) of the input.  ``edges``: the
    :class:`~.edges.Edgels` the conics were found in, as
    :func:`~.edges.detect_edges` gave them (distorted pixels, with gradient
    directions and the pixel map: what verification by back-projection
    needs, without detecting the edges again); None for an image too small
    to search.
    """

    conics: list[FittedConic]
    edgels: np.ndarray
    edgel_curve: np.ndarray
    curve_offsets: np.ndarray
    curve_edgels: np.ndarray
    timings_ms: dict[str, float]
    image_shape: tuple[int, int]
    edges: Edgels | None = None

    def curve_points(self, curve_id: int) -> np.ndarray:
        """(m, 2) undistorted edgel positions of curve ``curve_id``, in order."""
        if not 0 <= curve_id < len(self.curve_offsets) - 1:
            raise InputError(f"no curve {curve_id}; there are {len(self.curve_offsets) - 1}")
        idx = self.curve_edgels[self.curve_offsets[curve_id] : self.curve_offsets[curve_id + 1]]
        return self.edgels[idx]

    @property
    def exact(self) -> list[FittedConic]:
        """The conics that passed the exactness test."""
        return [c for c in self.conics if c.kind == "exact"]


def empty_detections(shape: tuple[int, int], timings: dict[str, float]) -> ConicDetections:
    """The result for an image with nothing to search (too small): no edgels, no curves, no conics."""
    return ConicDetections(
        conics=[],
        edgels=np.zeros((0, 2)),
        edgel_curve=np.zeros(0, dtype=np.int32),
        curve_offsets=np.zeros(1, dtype=np.int64),
        curve_edgels=np.zeros(0, dtype=np.int32),
        timings_ms=timings,
        image_shape=shape,
    )
