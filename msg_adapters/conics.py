"""The conic detector's tables as ``sensor_msgs/PointCloud2``: ``conics`` and ``~/edges``.

``conics`` — one row per fitted conic, under the image's header.  The
centre and the six coefficients come first, then the fit's quality and the
fields that let the descriptor stage downstream compute exactly what the
one-process pipeline computes:

=========  =========  =====================================================
field      type       meaning
=========  =========  =====================================================
x, y, z    float32    centre of the conic, px (z = 0), for viewers; NaN
                      when the conic has no finite centre
a … f      float64    ``a u² + b uv + c v² + d u + e v + f = 0``, undistorted
                      pixels, pixel centres at integer coordinates (OpenCV);
                      the matrix ``[[a, b/2, d/2], [b/2, c, e/2], [d/2, e/2, f]]``
                      has unit Frobenius norm
rms        float32    geometric RMS residual of the fit, px
support    uint32     edgels used by the fit
curve_id   uint32     the curve the conic was fitted to
kind       uint8      1 = exact conic (§III-A), 2 = invariant fit of a
                      general curve (§III-B)
cov        float64×21 upper triangle, row by row, of the 6×6 first-order
                      covariance of ``(a, b, c, d, e, f)``; NaN when unknown
=========  =========  =====================================================

Clouds from other producers may omit ``kind`` (taken as exact) and ``cov``
(unknown).  ``a … f`` must be finite: a row with NaN or infinity, or an
all-zero row, is refused.

``~/edges`` — one row per edgel of the image (Canny pixels with sub-pixel
positions), what the recognizer verifies back-projected model conics
against:

=========  =========  =====================================================
x, y, z    float32    sub-pixel position, px (z = 0), for viewers
u, v       float64    sub-pixel position, px, image frame (distorted, as the
                      camera saw it)
nx, ny     float64    unit gradient direction (dark to bright)
magnitude  float32    gradient magnitude, grey levels per px
px, py     uint16     the Canny pixel (column, row) of the edgel
=========  =========  =====================================================

The edge map needs the image size, which a point cloud does not carry:
:func:`pointcloud2_to_edgels` takes it as an argument (the recognizer has it
from ``camera_info``; it reads a cloud as it arrives with
:func:`pointcloud2_to_edgel_rows`, and makes the edge map when the frame is
complete).  Malformed clouds raise
:class:`~invariant_recognition.errors.MessageFormatError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from invariant_recognition.conic import conic_centre, conic_to_coefficients, matrices_to_ellipses
from invariant_recognition.detection.detector import FittedConic
from invariant_recognition.detection.edges import Edgels
from invariant_recognition.errors import GeometryError, MessageFormatError

from .pointcloud import CloudMessage, check_fields, pointcloud2_to_structured, structured_to_cloud_bytes, structured_to_pointcloud2

__all__ = [
    "CONIC_DTYPE",
    "EDGEL_DTYPE",
    "CONIC_KINDS",
    "MAX_IMAGE_SIDE",
    "conics_to_pointcloud2",
    "conics_to_cloud_bytes",
    "edgels_to_cloud_bytes",
    "pointcloud2_to_conics",
    "edgels_to_pointcloud2",
    "pointcloud2_to_edgels",
    "pointcloud2_to_edgel_rows",
    "EdgelRows",
]

#: Row layout of ``conics``.
CONIC_DTYPE = np.dtype([
    ("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
    ("a", "<f8"), ("b", "<f8"), ("c", "<f8"), ("d", "<f8"), ("e", "<f8"), ("f", "<f8"),
    ("rms", "<f4"), ("support", "<u4"), ("curve_id", "<u4"), ("kind", "u1"),
    ("cov", "<f8", (21,)),
])

#: Row layout of ``~/edges``.
EDGEL_DTYPE = np.dtype([
    ("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
    ("u", "<f8"), ("v", "<f8"), ("nx", "<f8"), ("ny", "<f8"),
    ("magnitude", "<f4"), ("px", "<u2"), ("py", "<u2"),
])

#: ``FittedConic.kind`` ⇄ the ``kind`` field's code.
CONIC_KINDS = {"exact": 1, "invariant_fit": 2}
_KIND_NAMES = {code: name for name, code in CONIC_KINDS.items()}
_COEFFICIENTS = ("a", "b", "c", "d", "e", "f")
#: Matrix entry and factor of each coefficient (``conic_to_coefficients``).
_COEFFICIENT_ENTRIES = ((0, 0, 1.0), (0, 1, 2.0), (1, 1, 1.0), (0, 2, 2.0), (1, 2, 2.0), (2, 2, 1.0))
_UPPER = np.triu_indices(6)

#: Largest image side the edge adapter accepts, px (the uint16 pixel fields).
MAX_IMAGE_SIDE = 65535


def conics_to_pointcloud2(header: Header | None, conics: Sequence[FittedConic]) -> PointCloud2:
    """The ``conics`` cloud of a frame's fitted conics, in their order (row ``k`` = conic ``k``)."""
    return structured_to_pointcloud2(_conics_table(conics), header)


def conics_to_cloud_bytes(header: Header | None, conics: Sequence[FittedConic]) -> bytes:
    """The serialised ``conics`` cloud of :func:`conics_to_pointcloud2`, for a publisher to send as it is."""
    return structured_to_cloud_bytes(_conics_table(conics), header)


def _conics_table(conics: Sequence[FittedConic]) -> np.ndarray:
    """The table of :func:`conics_to_pointcloud2`."""
    table = np.zeros(len(conics), dtype=CONIC_DTYPE)
    if not conics:
        return table
    # Column by column (row by row costs ~13 us a conic: 0.45 ms for 32).
    matrices = [np.asarray(conic.matrix, dtype=float) for conic in conics]
    stack = np.stack(matrices) if all(m.shape == (3, 3) for m in matrices) else None
    if stack is None or not np.isfinite(stack).all():
        for m in matrices:
            conic_to_coefficients(m)  # raises GeometryError for the bad matrix
    assert stack is not None
    for name, (i, j, factor) in zip(_COEFFICIENTS, _COEFFICIENT_ENTRIES):
        table[name] = factor * stack[:, i, j]
    table["x"], table["y"] = _centres(conics, stack).T
    table["rms"] = [conic.rms for conic in conics]
    table["support"] = [conic.support for conic in conics]
    table["curve_id"] = [conic.curve_id for conic in conics]
    table["kind"] = [CONIC_KINDS.get(conic.kind, 0) for conic in conics]
    table["cov"] = math.nan
    covariances = [np.asarray(c.covariance, dtype=float) if c.covariance is not None else None for c in conics]
    known = [k for k, c in enumerate(covariances) if c is not None and c.shape == (6, 6)]
    if known:
        table["cov"][known] = np.stack([covariances[k] for k in known])[:, _UPPER[0], _UPPER[1]]
    return table


def pointcloud2_to_conics(msg: CloudMessage) -> list[FittedConic]:
    """The fitted conics of a ``conics`` cloud; MessageFormatError naming the bad row."""
    table = pointcloud2_to_structured(msg)
    names = check_fields(table, CONIC_DTYPE, (*_COEFFICIENTS, "rms", "support", "curve_id"), "conics")
    coefficients = np.stack([table[n].astype(float) for n in _COEFFICIENTS], axis=1) if len(table) else np.zeros((0, 6))
    bad = np.flatnonzero(~np.all(np.isfinite(coefficients), axis=1))
    if len(bad):
        raise MessageFormatError(f"conics row {int(bad[0])} has non-finite coefficients {coefficients[bad[0]].tolist()}")
    zero = np.flatnonzero(~np.any(coefficients, axis=1))
    if len(zero):
        raise MessageFormatError(f"conics row {int(zero[0])} has all coefficients zero (no conic)")
    kinds = (table["kind"] if "kind" in names else np.full(len(table), CONIC_KINDS["exact"])).tolist()
    unknown = next((k for k, code in enumerate(kinds) if code not in _KIND_NAMES), None)
    if unknown is not None:
        raise MessageFormatError(f"conics row {unknown} has unknown kind {kinds[unknown]}; known: {sorted(_KIND_NAMES)}")
    # All rows at once (row by row costs ~30 us a conic, most of it the ellipse).
    a, b, c, d, e, f = coefficients.T
    matrices = np.stack([a, b / 2, d / 2, b / 2, c, e / 2, d / 2, e / 2, f], axis=1).reshape(-1, 3, 3)
    covariances = np.full((len(table), 6, 6), math.nan)
    if "cov" in names:
        covs = table["cov"]
        covariances[:, _UPPER[0], _UPPER[1]] = covs
        covariances[:, _UPPER[1], _UPPER[0]] = covs
    return [FittedConic(matrix=matrix, ellipse=ellipse, rms=rms, support=support, curve_id=curve_id,
                        kind=_KIND_NAMES[code], covariance=covariance)
            for matrix, ellipse, rms, support, curve_id, code, covariance in zip(
                matrices, matrices_to_ellipses(matrices), table["rms"].astype(float).tolist(),
                table["support"].tolist(), table["curve_id"].tolist(), kinds, covariances)]


def edgels_to_pointcloud2(header: Header | None, edgels: Edgels) -> PointCloud2:
    """The ``~/edges`` cloud of an image's edgels, in their order."""
    return structured_to_pointcloud2(_edgels_table(edgels), header)


def edgels_to_cloud_bytes(header: Header | None, edgels: Edgels) -> bytes:
    """The serialised ``~/edges`` cloud of :func:`edgels_to_pointcloud2`, for a publisher to send as it is."""
    return structured_to_cloud_bytes(_edgels_table(edgels), header)


def _edgels_table(edgels: Edgels) -> np.ndarray:
    """The table of :func:`edgels_to_pointcloud2`."""
    positions = np.asarray(edgels.positions, dtype=float).reshape(-1, 2)
    table = np.zeros(len(positions), dtype=EDGEL_DTYPE)
    table["x"], table["y"] = positions[:, 0], positions[:, 1]
    table["u"], table["v"] = positions[:, 0], positions[:, 1]
    normals = np.asarray(edgels.normals, dtype=float).reshape(-1, 2)
    table["nx"], table["ny"] = normals[:, 0], normals[:, 1]
    table["magnitude"] = np.asarray(edgels.magnitude, dtype=float).reshape(-1)
    pixels = np.asarray(edgels.pixels).reshape(-1, 2)
    table["px"], table["py"] = pixels[:, 0], pixels[:, 1]
    return table


@dataclass(frozen=True)
class EdgelRows:
    """The rows of an ``~/edges`` cloud, checked, before the image size is known.

    ``positions``, ``normals``: (n, 2) float64; ``magnitude``: (n,) float64;
    ``pixels``: (n, 2) int32 (column, row).  :meth:`edgels` makes the
    :class:`Edgels` of an image of a given size.
    """

    positions: np.ndarray
    normals: np.ndarray
    magnitude: np.ndarray
    pixels: np.ndarray

    def edgels(self, image_shape: tuple[int, int]) -> Edgels:
        """The :class:`Edgels` of these rows for an image of ``image_shape = (h, w)`` px.

        ``index_map`` is built from the pixels; ``sigma``, ``thresholds``
        and ``noise`` are not carried and come back NaN.  Raises
        MessageFormatError for an image size outside 1..MAX_IMAGE_SIDE or a
        pixel outside the image.
        """
        h, w = _image_size(image_shape)
        pixels = self.pixels
        if len(pixels) and (pixels[:, 0].max() >= w or pixels[:, 1].max() >= h):
            raise MessageFormatError(f"edges cloud has a pixel outside the {w}x{h} image")
        return Edgels.of_pixels(self.positions, pixels, self.normals, self.magnitude, (h, w), math.nan,
                                (math.nan, math.nan), math.nan)


def pointcloud2_to_edgel_rows(msg: CloudMessage) -> EdgelRows:
    """The checked rows of an ``~/edges`` cloud (what needs no image size).

    Raises MessageFormatError for missing fields or non-finite positions or
    normals.  The recognizer reads a cloud when it arrives and makes its
    :class:`Edgels` once the frame's camera_info gives the image size.
    """
    table = pointcloud2_to_structured(msg)
    check_fields(table, EDGEL_DTYPE, ("u", "v", "nx", "ny", "magnitude", "px", "py"), "edges")
    if not len(table):
        return EdgelRows(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2), np.int32))
    positions = np.stack([table["u"], table["v"]], axis=1).astype(float)
    normals = np.stack([table["nx"], table["ny"]], axis=1).astype(float)
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(normals))):
        raise MessageFormatError("edges cloud has non-finite positions or normals")
    pixels = np.stack([table["px"], table["py"]], axis=1).astype(np.int32)
    return EdgelRows(positions, normals, np.asarray(table["magnitude"], dtype=float), pixels)


def pointcloud2_to_edgels(msg: CloudMessage, image_shape: tuple[int, int]) -> Edgels:
    """The :class:`Edgels` of an ``~/edges`` cloud for an image of ``image_shape = (h, w)`` px.

    :func:`pointcloud2_to_edgel_rows` then :meth:`EdgelRows.edgels`
    (the image size is checked first).  Raises MessageFormatError for
    missing fields, non-finite positions or normals, or a pixel outside the
    image.
    """
    shape = _image_size(image_shape)
    return pointcloud2_to_edgel_rows(msg).edgels(shape)


def _image_size(image_shape: tuple[int, int]) -> tuple[int, int]:
    """``(h, w)`` as ints; MessageFormatError outside 1..MAX_IMAGE_SIDE px per side."""
    h, w = (int(v) for v in image_shape)
    if not (0 < h <= MAX_IMAGE_SIDE and 0 < w <= MAX_IMAGE_SIDE):
        raise MessageFormatError(f"edges need an image size of 1..{MAX_IMAGE_SIDE} px per side, got {w}x{h}")
    return h, w


def _centres(conics: Sequence[FittedConic], stack: np.ndarray) -> np.ndarray:
    """(n, 2) centres of the conics (matrices ``stack``), px: :func:`_centre` of each, those without an
    ellipse solved together."""
    centres = np.array([(c.ellipse.cx, c.ellipse.cy) if c.ellipse is not None else (math.nan, math.nan)
                        for c in conics], dtype=float)
    rest = [k for k, c in enumerate(conics) if c.ellipse is None]
    if rest:
        try:
            centres[rest] = np.linalg.solve(stack[rest, :2, :2], -stack[rest, :2, 2:])[:, :, 0]
        except np.linalg.LinAlgError:  # one of them has no centre: one by one
            centres[rest] = [_centre(conics[k]) for k in rest]
    return centres


def _centre(conic: FittedConic) -> tuple[float, float]:
    if conic.ellipse is not None:
        return float(conic.ellipse.cx), float(conic.ellipse.cy)
    try:
        centre = conic_centre(conic.matrix)
    except GeometryError:
        return math.nan, math.nan
    return float(centre[0]), float(centre[1])
