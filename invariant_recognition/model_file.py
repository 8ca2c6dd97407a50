"""Model files: the YAML description of one planar object made of conics.

Format, one object per file::

    version: 1               # optional on input (1 assumed); always written
    kind: conics             # optional (``kind: point_set`` or ``object`` marks another kind of model)
    label: tape_label        # non-empty string, unique in a model base
    units: mm                # mm | cm | m | in: the unit of every length below
    frame: plane             # optional: plane (default) or image, see below
    conics:                  # 2 to 64 distinct real ellipses
      - ellipse: {cx: 0.0, cy: 0.0, a: 40.0, b: 25.0, theta_deg: 10.0}
      - matrix: [[A, B, D], [B, C, E], [D, E, F]]   # x^T M x = 0, x = (X, Y, 1)

``frame: plane`` (the default) means the conics are in metric coordinates of
the object's plane frame: X, Y on the plane, Z its normal (right-handed, so
Y is 90 degrees counter-clockwise from X seen from +Z).  ``cx, cy`` is the
centre, ``a, b`` the semi-axes (``> 0``) and ``theta_deg`` the angle of the
``a`` axis from +X in degrees, counter-clockwise.  ``frame: image`` marks a
model acquired from an uncalibrated image: its conics are in pixels
(``units: px``), good for indexing by projective invariants but not for
metric pose.

In memory a model is a :class:`ModelSpec` whose conics are 3x3 symmetric
matrices scaled to unit Frobenius norm with a negative value at the centre
(the convention of :func:`invariant_recognition.conic.ellipse_to_matrix`),
in the file's units.  Every rejection is a :class:`ModelFileError` whose
message names the file (``source``) and the offending field.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse
from .errors import GeometryError, ModelFileError
from .shape.model_file import KIND as POINT_SET
from .shape.model_file import PointSetSpec, parse_point_set
from ._fields import kind_header, number, required
from .yaml_text import dump_model_yaml, load_model_yaml

if TYPE_CHECKING:
    from .objects.model_file import ObjectSpec

__all__ = [
    "MODEL_FILE_VERSION",
    "UNIT_IN_METRES",
    "FRAMES",
    "MAX_CONICS",
    "MAX_LENGTH",
    "MIN_SEMI_AXIS",
    "ModelSpec",
    "parse_model",
    "make_spec",
    "load_model_file",
    "load_any_model_file",
    "model_to_mapping",
    "dump_model_file",
    "scale_conic",
    "conics_in_metres",
]

#: The model file format version this module reads and writes.
MODEL_FILE_VERSION = 1

#: Length of one unit in metres, for every unit a plane-frame model may use.
UNIT_IN_METRES: dict[str, float] = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "in": 0.0254}

#: Allowed ``frame`` values: metric plane coordinates, or uncalibrated image pixels.
FRAMES = ("plane", "image")

_IMAGE_UNITS = "px"
_TOP_KEYS = {"version", "kind", "label", "units", "frame", "conics"}
_ELLIPSE_KEYS = ("cx", "cy", "a", "b", "theta_deg")
#: Two conics closer than this (unit-norm matrices, up to sign) are coincident.
_COINCIDENT_TOL = 1e-6

#: Most conics in one model.  A model is indexed by all n(n-1)/2 pairs of its conics, so adding
#: one costs the square of its conics; 64 (2016 pairs) is far beyond any label's layout and keeps
#: one write to a fraction of a second.
MAX_CONICS = 64

#: Largest centre coordinate or semi-axis, and smallest semi-axis, in the file's units.  Within
#: them every product the invariants and the index form stays far inside float64 (beyond them a
#: semi-axis of 1e300 overflows and one of 1e-300 underflows to a degenerate conic); they span
#: a nanometre to a thousand kilometres in m.
MAX_LENGTH = 1e6
MIN_SEMI_AXIS = 1e-9


@dataclass(frozen=True, eq=False)
class ModelSpec:
    """One object as described by a model file.

    ``label``: the object's name.  ``units``: unit of the conic coordinates,
    one of :data:`UNIT_IN_METRES` (or ``"px"`` when ``frame == "image"``).
    ``conics``: 3x3 symmetric conic matrices ``x^T C x = 0`` with
    ``x = (X, Y, 1)`` in ``units``, unit Frobenius norm, negative inside.
    ``source``: where the description came from (a file path), or None.
    ``frame``: ``"plane"`` (metric plane frame) or ``"image"`` (pixels of an
    uncalibrated view: no metric pose can be recovered from it).
    """

    label: str
    units: str
    conics: list[np.ndarray]
    source: str | None = None
    frame: str = field(default="plane")

    @property
    def is_metric(self) -> bool:
        """True when the conics are in metric plane coordinates (pose is possible)."""
        return self.frame == "plane"


def parse_model(mapping: Any, source: str | None = None) -> ModelSpec:
    """Validate a decoded model file and build its :class:`ModelSpec`.

    ``mapping`` is what ``yaml.safe_load`` returns for a model file;
    ``source`` names it in error messages (and is kept as provenance).
    Raises :class:`ModelFileError` naming ``source`` and the bad field.
    """
    where = source if source is not None else "<model>"
    label = kind_header(mapping, where, _TOP_KEYS, "conics", MODEL_FILE_VERSION, "model file", kind_optional=True)
    units = required(mapping, "units", where)
    frame = mapping.get("frame", "plane")
    _check_header(label, units, frame, where)
    entries = required(mapping, "conics", where)
    if not isinstance(entries, list):
        raise ModelFileError(f"{where}: conics: must be a list, got {type(entries).__name__}")
    _check_count(len(entries), where)
    conics = [_parse_conic(entry, f"{where}: conics[{i}]") for i, entry in enumerate(entries)]
    _check_distinct(conics, where)
    return ModelSpec(label=label, units=units, conics=conics, source=source, frame=frame)


def make_spec(label: str, units: str, conics: Sequence[np.ndarray], *, frame: str = "plane",
              source: str | None = None) -> ModelSpec:
    """A validated :class:`ModelSpec` from conic matrices that may come from anywhere.

    The same checks as :func:`parse_model` (``conics`` as ``matrix``
    entries: finite, symmetric, real ellipses, distinct, at least two);
    conics are rescaled to unit norm, negative inside.  Errors name
    ``source`` (or the label) and the field.
    """
    where = source if source is not None else f"model {label!r}"
    _check_header(label, units, frame, where)
    _check_count(len(conics), where)
    checked = [_check_matrix(np.asarray(c, dtype=float), f"{where}: conics[{i}].matrix") for i, c in enumerate(conics)]
    mats = [mat for mat, _ in checked]
    _check_distinct(mats, where, [shape for _, shape in checked])
    return ModelSpec(label=label, units=units, conics=mats, source=source, frame=frame)


def load_model_file(path: str | os.PathLike[str]) -> ModelSpec:
    """Read and validate the conic model file at ``path`` (see the module docstring)."""
    return parse_model(load_model_yaml(path, ModelFileError), os.fspath(path))


def load_any_model_file(path: str | os.PathLike[str]) -> ModelSpec | PointSetSpec | ObjectSpec:
    """Read and validate the model file at ``path``: a point-set or 3-D object model when its ``kind`` says so,
    else a conic model."""
    from .objects.model_file import KIND as OBJECT, parse_object  # objects.model_file imports this module

    mapping = load_model_yaml(path, ModelFileError)
    if isinstance(mapping, Mapping) and mapping.get("kind") == POINT_SET:
        return parse_point_set(mapping, os.fspath(path))
    if isinstance(mapping, Mapping) and mapping.get("kind") == OBJECT:
        return parse_object(mapping, os.fspath(path))
    return parse_model(mapping, os.fspath(path))


def model_to_mapping(spec: ModelSpec, form: str = "ellipse") -> dict[str, Any]:
    """The YAML mapping of ``spec``; conics as ``ellipse`` parameters or raw ``matrix``.

    ``form="ellipse"`` writes ``{cx, cy, a, b, theta_deg}`` (a >= b,
    theta in (-90, 90] degrees); ``form="matrix"`` writes the 3x3 matrix.
    """
    if form not in ("ellipse", "matrix"):
        raise ModelFileError(f"{spec.source or '<model>'}: unknown conic form {form!r} (ellipse or matrix)")
    conics: list[dict[str, Any]] = []
    for conic in spec.conics:
        if form == "matrix":
            conics.append({"matrix": [[float(v) for v in row] for row in np.asarray(conic)]})
        else:
            e = matrix_to_ellipse(conic)
            params = {"cx": e.cx, "cy": e.cy, "a": e.a, "b": e.b, "theta_deg": math.degrees(e.theta)}
            conics.append({"ellipse": {k: v + 0.0 for k, v in params.items()}})  # no "-0.0"
    mapping: dict[str, Any] = {"version": MODEL_FILE_VERSION, "label": spec.label, "units": spec.units}
    if spec.frame != "plane":
        mapping["frame"] = spec.frame
    mapping["conics"] = conics
    return mapping


def dump_model_file(spec: ModelSpec, path: str | os.PathLike[str], form: str = "ellipse") -> None:
    """Write ``spec`` to ``path`` as a model file that :func:`load_model_file` reads back.

    The file is written next to its destination and renamed into place, so a
    reader never sees half a file.
    """
    dump_model_yaml(model_to_mapping(spec, form), path, ModelFileError)


def scale_conic(conic: np.ndarray, factor: float) -> np.ndarray:
    """The conic in coordinates multiplied by ``factor`` (``X' = factor X``).

    With ``S = diag(factor, factor, 1)`` this is ``S^-T C S^-1``, rescaled to
    unit Frobenius norm.  E.g. ``factor = 1e-3`` turns a conic in mm into m.
    """
    inv = np.diag([1.0 / factor, 1.0 / factor, 1.0])
    out = inv @ np.asarray(conic, dtype=float) @ inv
    return out / np.linalg.norm(out)


def conics_in_metres(spec: ModelSpec) -> list[np.ndarray]:
    """``spec``'s conics in metres of the plane frame (for pose, REP 103).

    Raises :class:`ModelFileError` for an image-frame model (no metric scale).
    """
    if not spec.is_metric:
        raise ModelFileError(f"{spec.source or spec.label}: frame: model is in image pixels, it has no metric scale")
    factor = UNIT_IN_METRES[spec.units]
    return [scale_conic(c, factor) for c in spec.conics]


def _check_header(label: Any, units: Any, frame: Any, where: str) -> None:
    if not isinstance(label, str) or not label.strip():
        raise ModelFileError(f"{where}: label: must be a non-empty string, got {label!r}")
    if frame not in FRAMES:
        raise ModelFileError(f"{where}: frame: must be one of {', '.join(FRAMES)}, got {frame!r}")
    allowed = (_IMAGE_UNITS,) if frame == "image" else tuple(UNIT_IN_METRES)
    if units not in allowed:
        raise ModelFileError(f"{where}: units: must be one of {', '.join(allowed)} for frame {frame}, got {units!r}")


def _check_count(count: int, where: str) -> None:
    if count < 2:
        raise ModelFileError(f"{where}: conics: need at least two conics to index a pair, got {count}")
    if count > MAX_CONICS:
        raise ModelFileError(f"{where}: conics: {count} conics, more than the limit of {MAX_CONICS} (a model is "
                             f"indexed by every pair of its conics)")


def _length(value: float, where: str, *, semi_axis: bool = False) -> float:
    """``value`` if it is a length the model base can compute with (see :data:`MAX_LENGTH`)."""
    if abs(value) > MAX_LENGTH:
        raise ModelFileError(f"{where}: {value!r} is beyond the largest length of {MAX_LENGTH:g} units")
    if semi_axis and value < MIN_SEMI_AXIS:
        raise ModelFileError(f"{where}: semi-axis must be at least {MIN_SEMI_AXIS:g} units, got {value!r}")
    return value


def _parse_conic(entry: Any, where: str) -> np.ndarray:
    if not isinstance(entry, Mapping) or len(entry) != 1 or next(iter(entry)) not in ("ellipse", "matrix"):
        raise ModelFileError(f"{where}: must be a mapping with exactly one key, ellipse or matrix, got {entry!r}")
    kind, value = next(iter(entry.items()))
    if kind == "ellipse":
        return _parse_ellipse(value, f"{where}.ellipse")
    return _parse_matrix(value, f"{where}.matrix")


def _parse_ellipse(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, Mapping):
        raise ModelFileError(f"{where}: must be a mapping of {', '.join(_ELLIPSE_KEYS)}, got {value!r}")
    unknown = sorted(str(k) for k in value if k not in _ELLIPSE_KEYS)
    if unknown:
        raise ModelFileError(f"{where}: unknown field(s) {', '.join(unknown)}")
    params = {}
    for key in _ELLIPSE_KEYS:
        if key not in value:
            raise ModelFileError(f"{where}.{key}: missing required field")
        params[key] = number(value[key], f"{where}.{key}")
    for key in ("a", "b"):
        if params[key] <= 0:
            raise ModelFileError(f"{where}.{key}: semi-axis must be positive, got {params[key]!r}")
    for key in ("cx", "cy", "a", "b"):
        _length(params[key], f"{where}.{key}", semi_axis=key in ("a", "b"))
    ellipse = Ellipse(params["cx"], params["cy"], params["a"], params["b"], math.radians(params["theta_deg"]))
    return ellipse_to_matrix(ellipse)


def _parse_matrix(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in value):
        raise ModelFileError(f"{where}: must be a 3x3 list of lists, got {value!r}")
    mat = np.array([[number(v, f"{where}[{i}][{j}]") for j, v in enumerate(row)] for i, row in enumerate(value)])
    return _check_matrix(mat, where)[0]


def _check_matrix(mat: np.ndarray, where: str) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """``mat`` as a unit-norm real ellipse, negative inside, and its ``(cx, cy, a, b)`` (or ModelFileError)."""
    if mat.shape != (3, 3):
        raise ModelFileError(f"{where}: must be a 3x3 matrix, got shape {mat.shape}")
    rows = mat.tolist()  # plain floats: these few checks are faster without numpy
    values = [v for row in rows for v in row]
    if not all(math.isfinite(v) for v in values):
        raise ModelFileError(f"{where}: must be finite, got {rows}")
    scale = max(abs(v) for v in values)
    pairs = ((0, 1), (0, 2), (1, 2))
    if scale == 0 or max(abs(rows[i][j] - rows[j][i]) for i, j in pairs) > 1e-12 * scale:
        raise ModelFileError(f"{where}: must be a non-zero symmetric matrix, got {rows}")
    for i, j in pairs:
        rows[i][j] = rows[j][i] = (rows[i][j] + rows[j][i]) / 2
    sym = np.array(rows)
    try:
        shape, sign = _shape(sym)
    except (GeometryError, OverflowError, ZeroDivisionError) as exc:
        raise ModelFileError(f"{where}: not a real ellipse ({exc})") from None
    for name, length in zip(("centre x", "centre y", "semi-major axis", "semi-minor axis"), shape):
        _length(length, f"{where}: {name}", semi_axis=name.startswith("semi"))
    # Sign convention of ellipse_to_matrix: negative at the centre; unit Frobenius norm.
    return sym * (sign / math.sqrt(sum(v * v for row in rows for v in row))), shape


def _shape(mat: np.ndarray) -> tuple[tuple[float, float, float, float], float]:
    """Centre and semi-axes ``(cx, cy, a >= b)`` of a real ellipse, and the sign making it negative inside.

    Closed-form 2x2 algebra (the same conditions as
    :func:`invariant_recognition.conic.matrix_to_ellipse`, without an
    eigen-decomposition).  Raises :class:`GeometryError` otherwise.
    """
    q00, q01, q11 = float(mat[0, 0]), float(mat[0, 1]), float(mat[1, 1])
    d0, d1 = float(mat[0, 2]), float(mat[1, 2])
    det_q = q00 * q11 - q01 * q01
    if not det_q > 0:
        raise GeometryError("conic is not an ellipse (det of its quadratic part is not positive)")
    cx = (q01 * d1 - q11 * d0) / det_q
    cy = (q01 * d0 - q00 * d1) / det_q
    k = float(mat[2, 2]) + d0 * cx + d1 * cy  # value at the centre
    if k == 0 or k * q00 > 0:
        raise GeometryError("conic is an imaginary or degenerate ellipse")
    sign = -1.0 if k > 0 else 1.0
    trace = abs(q00 + q11)
    root = math.sqrt(max(trace * trace - 4.0 * det_q, 0.0))
    small, large = (trace - root) / 2.0, (trace + root) / 2.0
    if not small > 0:
        raise GeometryError("conic is an imaginary or degenerate ellipse")
    return (cx, cy, math.sqrt(abs(k) / small), math.sqrt(abs(k) / large)), sign


def _check_distinct(conics: list[np.ndarray], where: str,
                    shapes: list[tuple[float, float, float, float]] | None = None) -> None:
    # Compare in coordinates where the model spans about one unit, so the
    # test does not depend on the units (a 40 mm circle has a tiny quadratic
    # part once its matrix is scaled to unit norm).  Centres and semi-axes
    # are compared first, the full scaled matrices only for pairs that agree
    # there.
    if shapes is None:
        shapes = [_shape(c)[0] for c in conics]
    length = max(math.hypot(cx, cy) + a + b for cx, cy, a, b in shapes)
    for i in range(len(conics)):
        for j in range(i + 1, len(conics)):
            near = max(abs(u - v) for u, v in zip(shapes[i], shapes[j])) < 1e-3 * length
            if near and np.linalg.norm(scale_conic(conics[i], 1.0 / length) - scale_conic(conics[j], 1.0 / length)) < _COINCIDENT_TOL:
                raise ModelFileError(f"{where}: conics[{j}]: coincides with conics[{i}]; a pair needs two distinct conics")
