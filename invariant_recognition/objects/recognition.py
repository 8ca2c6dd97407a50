"""Recognising 3-D objects in a frame from its plane detections and its ellipses (Forsyth et al. §V).

An object model (:class:`~invariant_recognition.objects.model_file.ObjectSpec`)
is a set of rigidly joined faces, each carrying a label (a plane model of
conics) or one circle.  Its Euclidean invariants (the angle between two
faces, their centre distance, the circle radius over it, the separation of
parallel faces; :mod:`.geometry`) do not change with its pose, and a view
measures them (:mod:`.euclidean`).  :func:`recognize_objects` finds objects
in one frame in two ways:

- **label objects** (§V-A): two plane detections whose labels are faces
  of one object model (:meth:`ModelSource.objects_with_faces`) give the
  angle between the planes and the vector between the label origins
  (:func:`.euclidean.plane_angle`, from the recognised poses; every
  combination of each detection's pose and its alternatives is tried);
- **circle objects** (§V-B): two ellipses that no plane detection explains
  give four solutions (each circle's two-fold pose;
  :func:`.euclidean.circle_pair_solutions`); their angle and radius ratio
  index the circle objects of the model base
  (:meth:`ModelSource.circle_objects`), and the solution consistent with a
  candidate model is chosen (:func:`.euclidean.choose_solution`, Table VII).
  Circles on parallel faces (a glass's rim and its liquid, §V-B 2) take the
  one solution whose normals are most nearly parallel
  (:func:`.euclidean.parallel_circles`).

A candidate is accepted when every invariant the model defines and the view
measures lies within the model's tolerance of the model's value, the
tolerance widened by the measurement's own first-order sigma
(:func:`within_tolerance`): the angle between planes is accurate, the angles
of the centre vector are not (Table VIII), and their sigmas say so.

The object pose is the object frame in the camera optical frame: each face's
pose in the camera composed with the inverse of its pose in the object frame,
the faces' estimates averaged (rotations by their chordal mean).  A circle
face fixes its plane's normal and centre only; the object rotation then comes
from the two normals and the centre vector together.  Everything here needs
calibration: without intrinsics no object is recognised.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..pose.homography import PlanePose

if TYPE_CHECKING:
    from .euclidean import Measured

__all__ = ["ObjectDetection", "ObjectParams", "within_tolerance"]


@dataclass(frozen=True)
class ObjectDetection:
    """One recognised 3-D object.

    ``label``: the object model.  ``score``: in [0, 1], the mean verification
    score of the plane detections it was built from (label objects) or the
    mean edge support of its two ellipses (circle objects), times how well
    the invariants agree (1 at the model's values, falling to 0.5 at the
    edge of the tolerance).  ``faces``: indices into the frame's plane
    detections it was built from (empty for circle objects).  ``conics``:
    the image conic indices of its circle faces (empty for label objects).
    ``pose``: the object frame in the camera optical frame (metres), None
    when it cannot be fixed.  ``invariants``: the chosen solution's measured
    Euclidean invariants, lengths in the object model's units.
    ``degenerate``: invariant name to why the view does not define it.
    ``solutions``: how many candidate solutions there were (the pose
    combinations of two labels, 4 for two circles, 1 for parallel circles).
    ``model_faces``: the indices of the model's faces that were seen, in
    the order of ``faces`` (or ``conics``).  ``face_centres``: (k, 3) those
    faces' origins (the label origin or the circle centre) in the camera
    frame, metres.
    """

    label: str
    score: float
    faces: tuple[int, ...]
    conics: tuple[int, ...]
    pose: PlanePose | None
    invariants: Mapping[str, Measured]
    degenerate: Mapping[str, str]
    solutions: int
    model_faces: tuple[int, ...] = ()
    face_centres: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


@dataclass(frozen=True)
class ObjectParams:
    """How objects are recognised.

    ``sigma_scale``: a measured invariant's first-order sigma, times this,
    widens the model's tolerance (root sum of squares; sigma units).
    ``max_circles``: at most this many unexplained ellipses (the best
    supported) are paired as circle candidates (the pairs grow with its
    square).  ``min_face_score``: plane detections scoring below this are
    not used as faces (verification score).  ``max_objects``: at most this
    many objects per frame (best score first).
    """

    sigma_scale: float = 3.0
    max_circles: int = 12
    min_face_score: float = 0.0
    max_objects: int = 16

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma_scale) and self.sigma_scale >= 0):
            raise InputError(f"sigma_scale must be a finite number >= 0, got {self.sigma_scale!r}")
        if isinstance(self.max_circles, bool) or not isinstance(self.max_circles, int) or self.max_circles < 0:
            raise InputError(f"max_circles must be an integer >= 0 (ellipses), got {self.max_circles!r}")
        if not 0.0 <= self.min_face_score <= 1.0:
            raise InputError(f"min_face_score must be in [0, 1], got {self.min_face_score!r}")
        if isinstance(self.max_objects, bool) or not isinstance(self.max_objects, int) or self.max_objects < 1:
            raise InputError(f"max_objects must be a positive integer, got {self.max_objects!r}")


#: Invariants that are lengths (the object model's unit); the others are degrees or ratios.
_LENGTHS = frozenset({"d_c", "separation"})


def _allowed(name: str, model_value: float, tolerance: float) -> float:
    """The model's tolerance of ``name`` as an absolute deviation: degrees for ``*_deg``, otherwise relative."""
    return tolerance if name.endswith("_deg") else tolerance * abs(model_value)


def within_tolerance(
    measured: Mapping[str, Measured],
    model: Mapping[str, float],
    tolerances: Mapping[str, float],
    sigma_scale: float = 3.0,
) -> float | None:
    """The largest deviation of ``measured`` from ``model`` in units of its allowed deviation, or None beyond 1.

    Checked are the invariants that the model defines, the view measures
    and ``tolerances`` names (degrees for ``*_deg`` names, a fraction of the
    model's value for the others).  The allowed deviation of one invariant
    is ``sqrt(tolerance^2 + (sigma_scale * sigma)^2)``: a measurement that
    the image fixes poorly (a large first-order sigma) is not held to the
    model's tolerance alone; a NaN sigma adds nothing.  None when any
    checked invariant lies beyond its allowed deviation, or none is checked.
    """
    worst, checked = 0.0, 0
    for name, value in model.items():
        tolerance, m = tolerances.get(name), measured.get(name)
        if tolerance is None or m is None or not math.isfinite(float(m.value)):
            continue
        sigma = float(m.sigma) if math.isfinite(float(m.sigma)) else 0.0
        allowed = math.hypot(_allowed(name, float(value), float(tolerance)), sigma_scale * sigma)
        deviation = abs(float(m.value) - float(value))
        if not deviation <= allowed:
            return None
        worst = max(worst, deviation / allowed if allowed > 0 else 0.0)
        checked += 1
    return worst if checked else None
