"""Point-set model files: the YAML of one 3-D point set's invariant shape.

Format, one model per file::

    version: 1
    kind: point_set            # marks a point-set model (a conic model has no kind, or kind: conics)
    label: dinosaur            # non-empty string, unique in a model base
    units: px                  # the image units of the tracks the shape was learned from
    projection: weak_perspective   # or orthographic (then B carries its scale)
    basis: [0, 3, 7, 12]       # origin, i, j, k: indices into points
    B: [[B11, B12, B13], [B12, B22, B23], [B13, B23, B33]]   # inverse Gramian of the basis, B33 = 1
    points:                    # affine coordinates b of every point in the basis
      - [0.0, 0.0, 0.0]        # (the origin's row is zero, the basis points' are unit vectors)
      - [0.31, -0.52, 1.20]
    track_points: [0, 1, 2, 5, 9]   # optional: each point's index in the tracks it was learned from
    rigidity: {residual_px: 0.21, views: 113}   # optional: how well the views agreed with a rigid basis

``B`` must be symmetric and positive definite; ``points`` holds 4 to
:data:`MAX_POINTS` finite rows.  ``track_points`` (default: 0, 1, 2, ...)
ties the model to the numbering of its tracks, so that ``shape score``
reads the same points from another track file of that numbering.  Every rejection is a ModelFileError naming
the file and the field.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ModelFileError, shown
from .._fields import kind_header, required
from ..yaml_text import dump_model_yaml, load_model_yaml
from .rigid import PROJECTIONS
from .tracks import Basis

__all__ = ["KIND", "MAX_POINTS", "PointSetSpec", "dump_point_set_file", "load_point_set_file", "parse_point_set",
           "point_set_to_mapping"]

#: The ``kind`` value of a point-set model file.
KIND = "point_set"

#: The point-set model file format version this module reads and writes.
VERSION = 1

#: Most points in one model.
MAX_POINTS = 1000

#: Largest absolute value of an element of ``B`` (normalised to ``B33 = 1``) or of ``b``.
MAX_VALUE = 1e9

_KEYS = {"version", "kind", "label", "units", "projection", "basis", "B", "points", "track_points", "rigidity"}
_RIGIDITY_KEYS = {"residual_px", "views"}
#: A basis point's row may differ from its unit vector by this much.
_BASIS_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class PointSetSpec:
    """One point-set model: ``B`` (3x3), ``b`` (``(points, 3)``) in ``basis``, learned under ``projection``.

    ``track_points``: ``(points,)`` each point's index in the tracks it was
    learned from.  ``residual_px`` and ``views``: the rigidity figures of the
    acquisition (NaN and 0 when unknown).  ``source``: the file it came from, or None.
    """

    label: str
    units: str
    projection: str
    basis: Basis
    B: np.ndarray
    b: np.ndarray
    track_points: np.ndarray
    residual_px: float = math.nan
    views: int = 0
    source: str | None = None


def parse_point_set(mapping: Any, source: str | None = None) -> PointSetSpec:
    """Validate a decoded point-set model file and build its :class:`PointSetSpec`."""
    where = source if source is not None else "<model>"
    label = kind_header(mapping, where, _KEYS, KIND, VERSION, "point-set model")
    units = required(mapping, "units", where)
    if not isinstance(units, str) or not units.strip():
        raise ModelFileError(f"{where}: units: must be a non-empty string, got {shown(units)}")
    projection = mapping.get("projection", "weak_perspective")
    if projection not in PROJECTIONS:
        raise ModelFileError(f"{where}: projection: must be one of {', '.join(PROJECTIONS)}, got {shown(projection)}")
    b = _matrix(required(mapping, "points", where), None, f"{where}: points")
    if not 4 <= len(b) <= MAX_POINTS:
        raise ModelFileError(f"{where}: points: a model holds 4 to {MAX_POINTS} points, got {len(b)}")
    basis = _basis(required(mapping, "basis", where), len(b), f"{where}: basis")
    B = _matrix(required(mapping, "B", where), 3, f"{where}: B")
    if B.shape != (3, 3):
        raise ModelFileError(f"{where}: B: must be 3x3, got {B.shape[0]} rows")
    if not np.allclose(B, B.T, rtol=1e-9, atol=1e-12 * np.abs(B).max()):
        raise ModelFileError(f"{where}: B: must be symmetric")
    if not np.linalg.eigvalsh(B)[0] > 0:
        raise ModelFileError(f"{where}: B: must be positive definite (the inverse Gramian of a basis)")
    expected = np.zeros((4, 3))
    expected[1:] = np.eye(3)
    if not np.allclose(b[list(basis)], expected, atol=_BASIS_TOL):
        raise ModelFileError(f"{where}: points: the origin's row must be zero and the basis points' the unit vectors")
    track_points = _track_points(mapping.get("track_points", list(range(len(b)))), len(b), f"{where}: track_points")
    residual, views = _rigidity(mapping.get("rigidity", {}), f"{where}: rigidity")
    return PointSetSpec(label, units, projection, basis, B, b, track_points, residual, views, source)


def load_point_set_file(path: str | os.PathLike[str]) -> PointSetSpec:
    """Read and validate the point-set model file at ``path``."""
    return parse_point_set(load_model_yaml(path, ModelFileError), os.fspath(path))


def point_set_to_mapping(spec: PointSetSpec) -> dict[str, Any]:
    """The YAML mapping of ``spec``."""
    mapping: dict[str, Any] = {
        "version": VERSION, "kind": KIND, "label": spec.label, "units": spec.units, "projection": spec.projection,
        "basis": [int(v) for v in spec.basis], "B": [[float(v) for v in row] for row in spec.B],
        "points": [[float(v) for v in row] for row in spec.b],
        "track_points": [int(v) for v in spec.track_points],
    }
    if spec.views:
        mapping["rigidity"] = {"residual_px": float(spec.residual_px), "views": int(spec.views)}
    return mapping


def dump_point_set_file(spec: PointSetSpec, path: str | os.PathLike[str]) -> None:
    """Write ``spec`` to ``path`` as YAML that :func:`load_point_set_file` reads back exactly (renamed into place)."""
    dump_model_yaml(point_set_to_mapping(spec), path, ModelFileError)


def _matrix(value: Any, columns: int | None, where: str) -> np.ndarray:
    if not isinstance(value, list) or not value or not all(isinstance(row, list) for row in value):
        raise ModelFileError(f"{where}: must be a list of rows, got {shown(value)}")
    width = 3 if columns is None else columns
    if any(len(row) != width for row in value):
        raise ModelFileError(f"{where}: every row must hold {width} numbers")
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for row in value for v in row):
        raise ModelFileError(f"{where}: every element must be a number")
    array = np.array(value, dtype=np.float64)
    if not np.isfinite(array).all() or np.abs(array).max() > MAX_VALUE:
        raise ModelFileError(f"{where}: every element must be finite and at most {MAX_VALUE:g} in size")
    return array


def _basis(value: Any, points: int, where: str) -> Basis:
    if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, int) for v in value):
        raise ModelFileError(f"{where}: must be a list of four point indices, got {shown(value)}")
    if len(value) != 4 or len(set(value)) != 4 or min(value) < 0 or max(value) >= points:
        raise ModelFileError(f"{where}: must be four distinct indices below {points}, got {value}")
    return Basis(*value)


def _track_points(value: Any, points: int, where: str) -> np.ndarray:
    if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, int) or v < 0 for v in value):
        raise ModelFileError(f"{where}: must be a list of indices >= 0, got {shown(value)}")
    if len(value) != points or len(set(value)) != points:
        raise ModelFileError(f"{where}: must name {points} distinct track indices, one per point, got {len(value)}")
    return np.array(value, dtype=np.int64)


def _rigidity(value: Any, where: str) -> tuple[float, int]:
    if not isinstance(value, Mapping) or set(value) - _RIGIDITY_KEYS:
        raise ModelFileError(f"{where}: must be a mapping of {', '.join(sorted(_RIGIDITY_KEYS))}, got {shown(value)}")
    if not value:
        return math.nan, 0
    residual, views = value.get("residual_px"), value.get("views")
    if isinstance(residual, bool) or not isinstance(residual, (int, float)) or not (residual >= 0):
        raise ModelFileError(f"{where}: residual_px: must be a number >= 0, got {shown(residual)}")
    if isinstance(views, bool) or not isinstance(views, int) or views < 1:
        raise ModelFileError(f"{where}: views: must be a positive integer, got {shown(views)}")
    return float(residual), views
