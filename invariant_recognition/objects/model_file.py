"""Object model files: the YAML of one 3-D object made of rigidly joined planes (Forsyth et al. §V).

Format, one object per file::

    version: 1
    kind: object                 # marks a 3-D object model
    label: wedge_60              # non-empty string, unique in a model base
    units: mm                    # mm | cm | m | in: the unit of every length below
    faces:                       # 2 to 16 planes of the object
      - name: left               # unique in the object
        label: wedge_60_left     # a plane (conic) model printed on the face, in the face frame
        position: [0.0, 0.0, 0.0]                    # face frame origin in the object frame
        rotation: {axis: [0, 1, 0], angle_deg: -30}  # face frame axes in the object frame
      - name: top
        circle: {radius: 20.0}   # or one circle of this radius centred at the face origin
        position: [35.0, 0.0, 0.0]
        rotation: {matrix: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}   # columns X, Y, Z = face normal
    tolerances: {angle_deg: 2.0, radius_ratio: 0.03}   # optional, per invariant name

A face frame is a plane frame (X, Y on the face, Z its normal), given in
the object frame by ``rotation`` (a proper rotation whose columns are the
face's X, Y, Z axes; as ``axis`` and right-handed ``angle_deg``, or as a
``matrix``) and ``position`` (the face origin).  A face carries exactly one
of ``label`` (the label's conics are in the face frame, so its centre is
the face origin) or ``circle``.

``tolerances`` bound how far a measured Euclidean invariant (names of
:data:`~.geometry.INVARIANT_NAMES`) may be from the model's: degrees for
the angles, a fraction of the model value for the ratios and the lengths.
Names not given take :data:`DEFAULT_TOLERANCES`; a written file lists all.
Every rejection is a :class:`~invariant_recognition.errors.ModelFileError`
naming the file and the field.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from ..errors import ModelFileError, shown
from ..model_file import MAX_LENGTH, MIN_SEMI_AXIS, UNIT_IN_METRES
from ..pose.homography import PlanePose
from .._fields import kind_header, number, required
from ..yaml_text import dump_model_yaml, load_model_yaml
from .geometry import INVARIANT_NAMES, FacePairInvariants, face_pair_invariants

__all__ = [
    "KIND",
    "VERSION",
    "MAX_FACES",
    "MIN_FACES",
    "TOLERANCE_KINDS",
    "DEFAULT_TOLERANCES",
    "MAX_TOLERANCES",
    "FaceSpec",
    "ObjectSpec",
    "parse_object",
    "object_to_mapping",
    "load_object_file",
    "dump_object_file",
    "checked_object",
    "rotation_from_axis_angle",
]

#: The ``kind`` value of an object model file.
KIND = "object"

#: The object model file format version this module reads and writes.
VERSION = 1

#: Fewest and most faces of one object (an object is indexed by every pair of its faces).
MIN_FACES = 2
MAX_FACES = 16

#: How each invariant's tolerance is read: ``angle`` absolute degrees, ``ratio`` and ``length``
#: a fraction of the model value.
TOLERANCE_KINDS: Mapping[str, str] = MappingProxyType({
    "angle_deg": "angle", "theta_n1_deg": "angle", "theta_n2_deg": "angle", "theta_u_deg": "angle",
    "radius_ratio": "ratio", "separation_ratio": "ratio", "d_c": "length", "separation": "length",
})

_DEFAULT_BY_KIND = {"angle": 2.0, "ratio": 0.03, "length": 0.02}
#: Largest tolerance of each kind: beyond them an invariant no longer tells objects apart (an
#: angle in [0, 90] degrees within 45, a ratio within half of itself), and the model base's
#: circle index stays a few cells per object.
_MAX_BY_KIND = {"angle": 45.0, "ratio": 0.5, "length": 0.5}

#: The tolerance of every invariant a file does not give: degrees, or a fraction of the model value.
DEFAULT_TOLERANCES: Mapping[str, float] = MappingProxyType(
    {name: _DEFAULT_BY_KIND[TOLERANCE_KINDS[name]] for name in INVARIANT_NAMES})
#: The largest tolerance a file may give, per invariant.
MAX_TOLERANCES: Mapping[str, float] = MappingProxyType(
    {name: _MAX_BY_KIND[TOLERANCE_KINDS[name]] for name in INVARIANT_NAMES})

_KEYS = {"version", "kind", "label", "units", "faces", "tolerances"}
_FACE_KEYS = {"name", "label", "circle", "position", "rotation"}
#: A rotation matrix may depart from orthonormal by this much (elementwise, of ``R^T R - I``).
_ROTATION_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class FaceSpec:
    """One plane of an object.

    ``name``: unique in the object.  ``rotation``: ``(3, 3)`` proper
    rotation, its columns the face frame's X, Y, Z (= face normal) axes in
    the object frame.  ``position``: ``(3,)`` the face frame origin in the
    object frame, in the object's units.  Exactly one of ``label`` (the
    plane model printed on the face, in the face frame) and
    ``circle_radius`` (one circle of this radius, object units, centred at
    the face origin).
    """

    name: str
    rotation: np.ndarray
    position: np.ndarray
    label: str | None = None
    circle_radius: float | None = None

    @property
    def normal(self) -> np.ndarray:
        """The face normal (its Z axis) in the object frame, unit."""
        return np.asarray(self.rotation, dtype=float)[:, 2].copy()


@dataclass(frozen=True, eq=False)
class ObjectSpec:
    """One 3-D object model.

    ``label``: the object's name.  ``units``: one of mm, cm, m, in, the
    unit of every face position and circle radius.  ``faces``: 2 to
    :data:`MAX_FACES` :class:`FaceSpec`.  ``tolerances``: invariant name to
    tolerance (degrees for angles, a fraction of the model value for ratios
    and lengths; see :data:`TOLERANCE_KINDS`), every name present.
    ``source``: the file it came from, or None.
    """

    label: str
    units: str
    faces: tuple[FaceSpec, ...]
    tolerances: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_TOLERANCES))
    source: str | None = None

    @property
    def face_labels(self) -> tuple[str, ...]:
        """The plane model labels the faces carry, in face order, each once."""
        return tuple(dict.fromkeys(f.label for f in self.faces if f.label is not None))

    @property
    def circle_faces(self) -> tuple[int, ...]:
        """Indices of the faces that carry a circle."""
        return tuple(i for i, f in enumerate(self.faces) if f.circle_radius is not None)

    def pair_invariants(self) -> dict[tuple[int, int], FacePairInvariants]:
        """The Euclidean invariants of every face pair ``(i, j)``, ``i < j``, lengths in the object's units.

        From the face normals and origins in the object frame; ``radius`` is
        face ``i``'s circle radius when it has one (so ``radius_ratio`` is
        ``r_i / d_c``).
        """
        out: dict[tuple[int, int], FacePairInvariants] = {}
        for i, first in enumerate(self.faces):
            for j in range(i + 1, len(self.faces)):
                second = self.faces[j]
                out[(i, j)] = face_pair_invariants(first.normal, first.position, second.normal, second.position,
                                                   radius=first.circle_radius)
        return out

    def face_pose_m(self, i: int) -> PlanePose:
        """The frame of face ``i`` in the object frame, translation in metres."""
        face = self.faces[i]
        return PlanePose.from_rt(face.rotation, np.asarray(face.position, dtype=float) * UNIT_IN_METRES[self.units])

    def tolerance_for(self, name: str, model_value: float) -> float:
        """Half-width of the accepted interval around ``model_value`` of invariant ``name``, in its unit."""
        tolerance = self.tolerances[name]
        return tolerance if TOLERANCE_KINDS[name] == "angle" else tolerance * abs(model_value)


def rotation_from_axis_angle(axis: Sequence[float] | np.ndarray, angle_deg: float) -> np.ndarray:
    """The rotation by ``angle_deg`` (degrees, right-handed) about ``axis`` (any non-zero length)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    a = math.radians(angle_deg)
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(a) * cross + (1.0 - math.cos(a)) * (cross @ cross)


def parse_object(mapping: Any, source: str | None = None) -> ObjectSpec:
    """Validate a decoded object model file and build its :class:`ObjectSpec`.

    ``source`` names it in error messages and is kept as provenance.
    """
    where = source if source is not None else "<model>"
    label = kind_header(mapping, where, _KEYS, KIND, VERSION, "object model")
    units = required(mapping, "units", where)
    if units not in UNIT_IN_METRES:
        raise ModelFileError(f"{where}: units: must be one of {', '.join(UNIT_IN_METRES)}, got {shown(units)}")
    entries = required(mapping, "faces", where)
    if not isinstance(entries, list):
        raise ModelFileError(f"{where}: faces: must be a list, got {type(entries).__name__}")
    if not MIN_FACES <= len(entries) <= MAX_FACES:
        raise ModelFileError(f"{where}: faces: an object has {MIN_FACES} to {MAX_FACES} faces, got {len(entries)}")
    faces = tuple(_parse_face(entry, f"{where}: faces[{i}]") for i, entry in enumerate(entries))
    names = [f.name for f in faces]
    for j, name in enumerate(names):
        if name in names[:j]:
            raise ModelFileError(f"{where}: faces[{j}].name: {name!r} is also the name of faces[{names.index(name)}]")
    tolerances = _parse_tolerances(mapping.get("tolerances", {}), f"{where}: tolerances")
    return ObjectSpec(label, units, faces, tolerances, source)


def object_to_mapping(spec: ObjectSpec) -> dict[str, Any]:
    """The YAML mapping of ``spec`` (rotations as matrices, every tolerance written)."""
    faces: list[dict[str, Any]] = []
    for face in spec.faces:
        entry: dict[str, Any] = {"name": face.name}
        if face.label is not None:
            entry["label"] = face.label
        if face.circle_radius is not None:
            entry["circle"] = {"radius": float(face.circle_radius)}
        entry["position"] = [float(v) + 0.0 for v in np.asarray(face.position, dtype=float)]
        entry["rotation"] = {"matrix": [[float(v) + 0.0 for v in row] for row in np.asarray(face.rotation, dtype=float)]}
        faces.append(entry)
    return {"version": VERSION, "kind": KIND, "label": spec.label, "units": spec.units, "faces": faces,
            "tolerances": {name: float(spec.tolerances[name]) for name in INVARIANT_NAMES if name in spec.tolerances}}


def load_object_file(path: str | os.PathLike[str]) -> ObjectSpec:
    """Read and validate the object model file at ``path``."""
    return parse_object(load_model_yaml(path, ModelFileError), os.fspath(path))


def dump_object_file(spec: ObjectSpec, path: str | os.PathLike[str]) -> None:
    """Write ``spec`` to ``path`` as YAML that :func:`load_object_file` reads back.

    Written beside the destination and renamed into place, so a reader
    never sees half a file.
    """
    dump_model_yaml(object_to_mapping(spec), path, ModelFileError)


def checked_object(spec: ObjectSpec) -> ObjectSpec:
    """``spec`` validated as a file would be (for an :class:`ObjectSpec` built in code).

    Raises :class:`ModelFileError` naming the field; returns a copy with
    every tolerance filled in and rotations made exactly orthonormal.
    """
    if not isinstance(spec, ObjectSpec):
        raise ModelFileError(f"an object model is an ObjectSpec, got {type(spec).__name__}")
    where = spec.source or f"object {spec.label!r}"
    try:
        mapping = object_to_mapping(spec)
    except (TypeError, ValueError, KeyError, AttributeError) as exc:
        raise ModelFileError(f"{where}: not a well-formed ObjectSpec ({exc})") from None
    return replace(parse_object(mapping, where), source=spec.source)


def _vector(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 3:
        raise ModelFileError(f"{where}: must be a list of three numbers, got {shown(value)}")
    return np.array([number(v, f"{where}[{k}]") for k, v in enumerate(value)])


def _parse_face(entry: Any, where: str) -> FaceSpec:
    if not isinstance(entry, Mapping):
        raise ModelFileError(f"{where}: must be a mapping, got {shown(entry)}")
    unknown = sorted(str(k) for k in entry if k not in _FACE_KEYS)
    if unknown:
        raise ModelFileError(f"{where}: unknown field(s) {', '.join(unknown)}")
    name = required(entry, "name", where)
    if not isinstance(name, str) or not name.strip():
        raise ModelFileError(f"{where}.name: must be a non-empty string, got {shown(name)}")
    has_label, has_circle = "label" in entry, "circle" in entry
    if has_label == has_circle:
        raise ModelFileError(f"{where}: a face carries exactly one of label or circle, got "
                             f"{'both' if has_label else 'neither'}")
    label: str | None = None
    radius: float | None = None
    if has_label:
        label = entry["label"]
        if not isinstance(label, str) or not label.strip():
            raise ModelFileError(f"{where}.label: must be a non-empty string, got {shown(label)}")
    else:
        radius = _parse_circle(entry["circle"], f"{where}.circle")
    position = _vector(required(entry, "position", where), f"{where}.position")
    if np.abs(position).max() > MAX_LENGTH:
        raise ModelFileError(f"{where}.position: beyond the largest coordinate of {MAX_LENGTH:g} units, got {position.tolist()}")
    rotation = _parse_rotation(required(entry, "rotation", where), f"{where}.rotation")
    for array in (rotation, position):
        array.setflags(write=False)  # a spec is shared (e.g. by the model base's index): read-only
    return FaceSpec(name, rotation, position, label, radius)


def _parse_circle(value: Any, where: str) -> float:
    if not isinstance(value, Mapping) or set(value) != {"radius"}:
        raise ModelFileError(f"{where}: must be a mapping with one field, radius, got {shown(value)}")
    radius = number(value["radius"], f"{where}.radius")
    if not MIN_SEMI_AXIS <= radius <= MAX_LENGTH:
        raise ModelFileError(f"{where}.radius: must be from {MIN_SEMI_AXIS:g} to {MAX_LENGTH:g} units, got {radius!r}")
    return radius


def _parse_rotation(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, Mapping) or set(value) not in ({"axis", "angle_deg"}, {"matrix"}):
        raise ModelFileError(f"{where}: must be {{axis, angle_deg}} or {{matrix}}, got {shown(value)}")
    if "matrix" in value:
        rows = value["matrix"]
        if not isinstance(rows, list) or len(rows) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in rows):
            raise ModelFileError(f"{where}.matrix: must be a 3x3 list of lists, got {shown(rows)}")
        mat = np.array([[number(v, f"{where}.matrix[{i}][{j}]") for j, v in enumerate(row)]
                        for i, row in enumerate(rows)])
        departure = float(np.abs(mat.T @ mat - np.eye(3)).max())
        if departure > _ROTATION_TOL:
            raise ModelFileError(f"{where}.matrix: not orthonormal (R^T R departs from I by {departure:.3g}, more "
                                 f"than {_ROTATION_TOL:g})")
        if np.linalg.det(mat) < 0:
            raise ModelFileError(f"{where}.matrix: a reflection (determinant -1), not a rotation")
        u, _, vt = np.linalg.svd(mat)  # the nearest rotation: exactly orthonormal
        return u @ vt
    axis = _vector(value["axis"], f"{where}.axis")
    if not np.linalg.norm(axis) > 0:
        raise ModelFileError(f"{where}.axis: must be a non-zero vector, got {axis.tolist()}")
    angle = number(value["angle_deg"], f"{where}.angle_deg")
    return rotation_from_axis_angle(axis, angle)


def _parse_tolerances(value: Any, where: str) -> dict[str, float]:
    if not isinstance(value, Mapping):
        raise ModelFileError(f"{where}: must be a mapping of invariant name to tolerance, got {shown(value)}")
    unknown = sorted(str(k) for k in value if k not in DEFAULT_TOLERANCES)
    if unknown:
        raise ModelFileError(f"{where}: unknown invariant(s) {', '.join(unknown)} (known: {', '.join(INVARIANT_NAMES)})")
    tolerances = dict(DEFAULT_TOLERANCES)
    for name, given in value.items():
        tolerance = number(given, f"{where}.{name}")
        unit = "degrees" if TOLERANCE_KINDS[name] == "angle" else "of the model value"
        if not 0 < tolerance <= MAX_TOLERANCES[name]:
            raise ModelFileError(f"{where}.{name}: must be above 0 and at most {MAX_TOLERANCES[name]:g} ({unit}), "
                                 f"got {tolerance!r}")
        tolerances[name] = tolerance
    return tolerances
