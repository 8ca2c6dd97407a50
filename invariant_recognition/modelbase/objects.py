"""In-memory index of the model base's 3-D objects (Forsyth et al. §V).

Two lookups, each a few dict probes whatever the number of objects:

- by face label: the objects having a face that carries a given plane
  (conic) model, for recognising an object from two labels recognised on
  different planes (§V-A);
- by circle pair: the objects having two circle faces whose Euclidean
  invariants ``(angle_deg, radius_ratio)`` are within the object's
  tolerances of a measured pair (§V-B).

Circle-pair hash.  A pair of circle faces is an entry with a tolerance box
around its model values: ``angle_deg +- t_a`` (degrees) and
``radius_ratio +- t_r radius_ratio`` (``t_r`` relative), in the plane of
``(angle_deg, log radius_ratio)`` (a relative tolerance is about constant
in ``log``).  Entries whose half-widths round up to the same powers of two
times the default tolerances (:data:`ANGLE_CELL_DEG`,
:data:`LOG_RATIO_CELL`) share a grid (a "level") whose cells are those
widths, and an entry is copied into every cell of its level that its box
overlaps (at most 3 x 3).  A query ``(angle, ratio)`` probes one cell per
level, the one that holds it, and keeps the entries whose box holds it: a
few probes and the entries near the query, whatever the number of
objects.

Unequal radii.  ``radius_ratio = r_i / d_c`` of a pair whose circles differ
in radius cannot be measured from an image without knowing ``r_j / r_i``
(the image gives each circle's distance only in its own radius), so such a
pair is an entry of a second hash on the angle alone: it matches every
query whose angle is within tolerance, whatever the ratio.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from ..objects.model_file import DEFAULT_TOLERANCES, ObjectSpec

__all__ = ["ANGLE_CELL_DEG", "LOG_RATIO_CELL", "CirclePair", "ObjectIndex"]

#: Cell sizes of the circle-pair hash: the default tolerances (degrees; ``log`` of the ratio).
ANGLE_CELL_DEG = DEFAULT_TOLERANCES["angle_deg"]
LOG_RATIO_CELL = math.log1p(DEFAULT_TOLERANCES["radius_ratio"])

#: Two circle radii closer than this fraction of the larger are equal (their pair is keyed by its ratio).
_EQUAL_RADII = 1e-9


class CirclePair(NamedTuple):
    """One pair of circle faces ``(i, j)`` of object ``model_id``, with its model values and tolerance box.

    ``angle_deg``, ``angle_tol`` in degrees; ``ratio`` (``r_i / d_c``) and
    ``ratio_tol`` (absolute) are NaN for a pair matched on its angle alone.
    """

    model_id: int
    i: int
    j: int
    angle_deg: float
    angle_tol: float
    ratio: float
    ratio_tol: float


class ObjectIndex:
    """The objects of a model base, indexed by face label and by circle-pair invariants."""

    def __init__(self) -> None:
        self._specs: dict[int, ObjectSpec] = {}
        self._by_label: dict[str, set[int]] = {}
        self._cells: dict[tuple[int, int, int, int], list[CirclePair]] = {}
        self._angle_cells: dict[tuple[int, int], list[CirclePair]] = {}
        self._levels: dict[tuple[int, int], int] = {}  # (angle level, ratio level) -> entries there
        self._angle_levels: dict[int, int] = {}
        self._keys: dict[int, list[tuple[str, object]]] = {}

    def __len__(self) -> int:
        return len(self._specs)

    def clear(self) -> None:
        """Forget every object."""
        for table in (self._specs, self._by_label, self._cells, self._angle_cells, self._levels, self._angle_levels,
                      self._keys):
            table.clear()

    def insert(self, model_id: int, spec: ObjectSpec) -> None:
        """Index object ``spec`` stored as ``model_id`` (replacing an entry of that id)."""
        self.discard(model_id)
        self._specs[model_id] = spec
        keys: list[tuple[str, object]] = []
        for label in spec.face_labels:
            self._by_label.setdefault(label, set()).add(model_id)
            keys.append(("label", label))
        for pair in _circle_pairs(model_id, spec):
            la = _level(pair.angle_tol, ANGLE_CELL_DEG)
            width_a = ANGLE_CELL_DEG * 2.0**la
            a_lo = math.floor((pair.angle_deg - pair.angle_tol) / width_a)
            a_hi = math.floor((pair.angle_deg + pair.angle_tol) / width_a)
            if math.isnan(pair.ratio):
                self._angle_levels[la] = self._angle_levels.get(la, 0) + 1
                keys.append(("angle_level", la))
                for a in range(a_lo, a_hi + 1):
                    self._angle_cells.setdefault((la, a), []).append(pair)
                    keys.append(("angle", (la, a)))
                continue
            low, high = math.log(pair.ratio - pair.ratio_tol), math.log(pair.ratio + pair.ratio_tol)
            lr = _level((high - low) / 2.0, LOG_RATIO_CELL)
            width_r = LOG_RATIO_CELL * 2.0**lr
            self._levels[(la, lr)] = self._levels.get((la, lr), 0) + 1
            keys.append(("level", (la, lr)))
            for a in range(a_lo, a_hi + 1):
                for r in range(math.floor(low / width_r), math.floor(high / width_r) + 1):
                    self._cells.setdefault((la, lr, a, r), []).append(pair)
                    keys.append(("cell", (la, lr, a, r)))
        self._keys[model_id] = keys

    def discard(self, model_id: int) -> None:
        """Forget object ``model_id`` (nothing when it is not indexed)."""
        if self._specs.pop(model_id, None) is None:
            return
        for kind, key in self._keys.pop(model_id, []):
            if kind == "label":
                ids = self._by_label[key]  # type: ignore[index]
                ids.discard(model_id)
                if not ids:
                    del self._by_label[key]  # type: ignore[arg-type]
                continue
            if kind in ("level", "angle_level"):
                counts: dict = self._levels if kind == "level" else self._angle_levels
                counts[key] -= 1
                if not counts[key]:
                    del counts[key]
                continue
            table: dict = self._angle_cells if kind == "angle" else self._cells
            kept = [p for p in table[key] if p.model_id != model_id]
            if kept:
                table[key] = kept
            else:
                del table[key]

    def get(self, model_id: int) -> ObjectSpec | None:
        """The object stored as ``model_id``, or None."""
        return self._specs.get(model_id)

    def with_faces(self, labels: Sequence[str]) -> list[tuple[int, ObjectSpec]]:
        """``(model_id, spec)`` of the objects having a face that carries any of ``labels``, by id, each once."""
        if isinstance(labels, str) or not isinstance(labels, Iterable):
            raise InputError(f"objects_with_faces takes a sequence of plane labels, got {type(labels).__name__}")
        labels = list(labels)
        if not all(isinstance(label, str) for label in labels):
            raise InputError("objects_with_faces takes plane labels (strings)")
        ids: set[int] = set()
        for label in labels:
            ids.update(self._by_label.get(label, ()))
        return [(i, self._specs[i]) for i in sorted(ids)]

    def circle_matches(self, rows: np.ndarray | Sequence[Sequence[float]]) -> list[list[tuple[int, ObjectSpec]]]:
        """Per row ``[angle_deg, radius_ratio]``, ``(model_id, spec)`` of the objects with a circle pair within
        tolerance, by id."""
        query = _rows(rows)
        out: list[list[tuple[int, ObjectSpec]]] = []
        for angle, ratio in query.tolist():
            log_ratio = math.log(ratio)
            ids: set[int] = set()
            for la, lr in self._levels:
                cell = (la, lr, math.floor(angle / (ANGLE_CELL_DEG * 2.0**la)),
                        math.floor(log_ratio / (LOG_RATIO_CELL * 2.0**lr)))
                ids.update(p.model_id for p in self._cells.get(cell, ())
                           if abs(angle - p.angle_deg) <= p.angle_tol and abs(ratio - p.ratio) <= p.ratio_tol)
            for la in self._angle_levels:
                ids.update(p.model_id for p in self._angle_cells.get((la, math.floor(angle / (ANGLE_CELL_DEG * 2.0**la))), ())
                           if abs(angle - p.angle_deg) <= p.angle_tol)
            out.append([(i, self._specs[i]) for i in sorted(ids)])
        return out

    def circle_pairs(self) -> list[CirclePair]:
        """Every indexed circle pair, by object id and pair."""
        return [p for model_id in sorted(self._specs) for p in _circle_pairs(model_id, self._specs[model_id])]


def _level(half_width: float, unit: float) -> int:
    """The level of a box of ``half_width``: cells ``unit * 2**level`` wide, at least the half-width."""
    return math.ceil(math.log2(half_width / unit))


def _circle_pairs(model_id: int, spec: ObjectSpec) -> list[CirclePair]:
    faces = spec.circle_faces
    if len(faces) < 2:
        return []
    invariants = spec.pair_invariants()
    pairs = []
    for n, i in enumerate(faces):
        for j in faces[n + 1:]:
            values = invariants[(i, j)].values
            angle = values["angle_deg"]
            angle_tol = spec.tolerance_for("angle_deg", angle)
            r_i, r_j = spec.faces[i].circle_radius, spec.faces[j].circle_radius
            assert r_i is not None and r_j is not None  # circle faces
            ratio = values.get("radius_ratio")
            if ratio is None:
                continue  # coincident centres: a view of them has no pair invariants either
            if abs(r_i - r_j) > _EQUAL_RADII * max(r_i, r_j):
                pairs.append(CirclePair(model_id, i, j, angle, angle_tol, math.nan, math.nan))
                continue
            pairs.append(CirclePair(model_id, i, j, angle, angle_tol, ratio, spec.tolerance_for("radius_ratio", ratio)))
    return pairs


def _rows(rows: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    try:
        query = np.asarray(rows, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("circle_objects takes rows of [angle_deg, radius_ratio] numbers") from None
    if query.size == 0:
        return np.empty((0, 2))
    if query.ndim != 2 or query.shape[1] != 2:
        raise InputError(f"circle_objects takes rows of [angle_deg, radius_ratio], shape (n, 2), got {query.shape}")
    angles, ratios = query[:, 0], query[:, 1]
    if not (np.isfinite(angles).all() and ((angles >= 0) & (angles <= 90)).all()):
        raise InputError("circle_objects: angle_deg must be finite, from 0 to 90 degrees")
    if not (np.isfinite(ratios).all() and (ratios > 0).all()):
        raise InputError("circle_objects: radius_ratio must be finite and positive")
    return query
