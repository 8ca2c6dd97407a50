"""What a recognised 3-D object is, how objects are recognised, and the tests a view must pass.

:class:`ObjectDetection` is the record of one recognised object and
:class:`ObjectParams` the settings of :func:`.recognition.recognize_objects`.
A candidate is accepted when every invariant the model defines and the view
measures lies within the model's tolerance of the model's value, the
tolerance widened by the measurement's own first-order sigma
(:func:`within_tolerance`), and when the view measures the invariants that
tell objects apart well enough (:func:`informative`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..detection.ellipse_refinement import RefineParams
from ..detection.profile_refinement import ProfileParams
from ..errors import InputError
from ..pose.homography import PlanePose
from .euclidean import Measured, allowed_deviation

__all__ = ["CHOICE_NAMES", "DISTANCE_NAMES", "CIRCLE_CONIC_KINDS", "LENGTH_NAMES", "ObjectDetection", "ObjectParams",
           "within_tolerance", "informative", "in_model_units"]


@dataclass(frozen=True)
class ObjectDetection:
    """One recognised 3-D object.

    ``label``: the object model.  ``score``: in [0, 1], how well the view
    agrees with the model (1 at the model's values, falling to 0.5 at the
    edge of the tolerance, :func:`within_tolerance`; for label objects also
    the faces' rotation agreement), times the mean verification score of
    the plane detections it was built from (label objects).  ``faces``:
    indices into the frame's plane detections it was built from (empty for
    circle objects).  ``conics``: the image conic indices of its circle
    faces (empty for label objects).  ``pose``: the object frame in the
    camera optical frame (metres; two coaxial circles leave its turn about
    their axis arbitrary); None only where there is no calibration, which
    gives no objects at all.  ``invariants``: the chosen solution's measured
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
    supported) are paired as circle candidates: a frame's clutter has many
    ellipses better supported than two small discs, so the limit must
    reach past them; the pairs grow with its square (their lookup rows
    are vectorised, the ellipses' circle poses are the cost).  ``min_face_score``: plane detections scoring below this are
    not used as faces (verification score).  ``max_face_disagreement_deg``:
    the object rotations that two label faces imply (each face's pose with
    the model's face pose) may differ by at most this, degrees; the
    invariants do not see a label turned in its own plane, this does.
    ``circle_reach``: two ellipses are paired only when their centres lie
    at most this many times the sum of their semi-major axes apart
    (dimensionless; ``inf``: every pair): the circles of one object lie
    close together for their size, as the conics of one label do
    (``FrameParams.pair_reach``, the same default).
    ``max_sigma_ratio``: a view whose angle between the planes or radius
    ratio has a first-order sigma beyond this many times the model's
    tolerance cannot tell the object from others and is not accepted
    (:func:`informative`).  ``max_distance_sigma_ratio``: the same for a
    label object's centre distance (:data:`DISTANCE_NAMES`): a view whose
    labels do not fix their depths to this many times the model's
    tolerance is not accepted.  ``max_objects``: at most this many objects per
    frame (best score first).  ``blur_bias_sigma_px``: the camera blur the
    detector's curvature correction does not know, px (standard deviation):
    the bias it leaves, common to every fitted conic, enters the measured
    invariants' sigmas (:mod:`.euclidean`; 0: the fitters' scatter alone),
    unless every conic of the measurement is refined on the image (its
    blur is then fitted, not unknown).
    ``fit_bias_px``: the systematic error of each fitted conic of its own, px,
    in each of its ellipse parameters (an edge pushed by a neighbouring one,
    arcs left out near another conic), for two circles on parallel faces
    whose ellipses overlap or run within a few px of each other
    (:func:`.circle_objects.ellipses_near`: a glass's rim and its liquid):
    the common blur moves them alike and leaves their relative pose, and
    their edges, that close, act on each other's fits; where it moves an
    invariant more than the blur does it takes the blur's place in the sigmas
    (:mod:`.euclidean`; 0: none).  The other configurations' sigmas are the
    scatter's and the blur's.  ``refinement``: how the conics an object
    measurement uses are refined on the frame's image, when it is given
    (:class:`.refined_conics.ObjectConics`; None: measured as fitted).
    ``profile_refinement``: how the conics of near ellipses are then refitted
    on the profiles of their visible edges
    (:func:`~invariant_recognition.detection.profile_refinement.refine_on_profiles`;
    None: their band fit alone).
    ``lone_ratio_faces``: keep a plane detection of a face label that has a
    single invariant when no recognised object uses it
    (:func:`.recognition.confirmed_detections`; default False: dropped).
    """

    sigma_scale: float = 3.0
    max_sigma_ratio: float = 1.0
    max_distance_sigma_ratio: float = 2.0
    max_face_disagreement_deg: float = 10.0
    max_circles: int = 40
    circle_reach: float = 3.5
    min_face_score: float = 0.0
    max_objects: int = 16
    blur_bias_sigma_px: float = 1.0
    fit_bias_px: float = 0.05
    lone_ratio_faces: bool = False
    refinement: RefineParams | None = RefineParams()
    profile_refinement: ProfileParams | None = ProfileParams()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.blur_bias_sigma_px) and self.blur_bias_sigma_px >= 0):
            raise InputError(f"blur_bias_sigma_px must be a finite number >= 0 px, got {self.blur_bias_sigma_px!r}")
        if not (math.isfinite(self.fit_bias_px) and self.fit_bias_px >= 0):
            raise InputError(f"fit_bias_px must be a finite number >= 0 px, got {self.fit_bias_px!r}")
        if not isinstance(self.lone_ratio_faces, bool):
            raise InputError(f"lone_ratio_faces must be True or False, got {self.lone_ratio_faces!r}")
        if self.refinement is not None and not isinstance(self.refinement, RefineParams):
            raise InputError(f"refinement must be RefineParams or None, got {type(self.refinement).__name__}")
        if self.profile_refinement is not None and not isinstance(self.profile_refinement, ProfileParams):
            raise InputError(f"profile_refinement must be ProfileParams or None, got "
                             f"{type(self.profile_refinement).__name__}")
        if not (math.isfinite(self.sigma_scale) and self.sigma_scale >= 0):
            raise InputError(f"sigma_scale must be a finite number >= 0, got {self.sigma_scale!r}")
        if isinstance(self.max_circles, bool) or not isinstance(self.max_circles, int) or self.max_circles < 0:
            raise InputError(f"max_circles must be an integer >= 0 (ellipses), got {self.max_circles!r}")
        if not self.circle_reach > 0:
            raise InputError(f"circle_reach must be a positive number (or inf), got {self.circle_reach!r}")
        if not (math.isfinite(self.max_sigma_ratio) and self.max_sigma_ratio > 0):
            raise InputError(f"max_sigma_ratio must be a finite number > 0, got {self.max_sigma_ratio!r}")
        if not self.max_distance_sigma_ratio > 0:
            raise InputError(f"max_distance_sigma_ratio must be a number > 0 (or inf), got "
                             f"{self.max_distance_sigma_ratio!r}")
        if not 0.0 < self.max_face_disagreement_deg <= 180.0:
            raise InputError(f"max_face_disagreement_deg must be in (0, 180] degrees, got "
                             f"{self.max_face_disagreement_deg!r}")
        if not 0.0 <= self.min_face_score <= 1.0:
            raise InputError(f"min_face_score must be in [0, 1], got {self.min_face_score!r}")
        if isinstance(self.max_objects, bool) or not isinstance(self.max_objects, int) or self.max_objects < 1:
            raise InputError(f"max_objects must be a positive integer, got {self.max_objects!r}")


#: The invariants that choose among a circle pair's solutions (Table VII): the angle between the planes and
#: the radius over the centre distance, which the paper finds stable; the centre vector's angles are not.
CHOICE_NAMES: tuple[str, ...] = ("angle_deg", "radius_ratio")

#: Besides :data:`CHOICE_NAMES`, the invariant a label object's view must measure well enough
#: (:func:`informative`, :attr:`ObjectParams.max_distance_sigma_ratio`): the centre distance, which rests on
#: both labels' depths (a label whose conics are too thin to fix its depth gives an object whose every
#: centre-vector invariant is off).
DISTANCE_NAMES: tuple[str, ...] = ("d_c",)

#: Fitted conic kinds that may be circles of a circle object: exact conics, and conics fitted to curves that are
#: not exactly one (a circle partly hidden behind another face's band).
CIRCLE_CONIC_KINDS = frozenset({"exact", "invariant_fit"})

#: Invariants that are lengths (the object model's unit); the others are degrees or ratios.
LENGTH_NAMES = frozenset({"d_c", "separation"})


def within_tolerance(
    measured: Mapping[str, Measured],
    model: Mapping[str, float],
    tolerances: Mapping[str, float],
    sigma_scale: float = 3.0,
) -> float | None:
    """The largest deviation of ``measured`` from ``model`` in units of its allowed deviation, or None beyond 1.

    Checked are the invariants that the model defines, the view measures
    and ``tolerances`` names (degrees for ``*_deg`` names, a fraction of the
    model's value for the others; a separation, of at least the centre
    distance).  The allowed deviation of one invariant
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
        allowed = math.hypot(allowed_deviation(name, float(tolerance), _reference(name, model)), sigma_scale * sigma)
        deviation = abs(float(m.value) - float(value))
        if not deviation <= allowed:
            return None
        worst = max(worst, deviation / allowed if allowed > 0 else 0.0)
        checked += 1
    return worst if checked else None


def _reference(name: str, model: Mapping[str, float]) -> float:
    """The model value a relative tolerance of ``name`` is a fraction of.

    The value itself, except that the separation of two planes (and its
    ratio to the radius) is at least measured against the centre distance
    (and its ratio to the radius): coplanar faces have a separation of 0,
    of which no fraction allows any measurement.
    """
    value = abs(float(model[name]))
    d_c = model.get("d_c")
    if name == "separation" and d_c is not None:
        return max(value, abs(float(d_c)))
    ratio = model.get("radius_ratio")
    if name == "separation_ratio" and ratio:
        return max(value, 1.0 / abs(float(ratio)))
    return value


def informative(
    measured: Mapping[str, Measured],
    model: Mapping[str, float],
    tolerances: Mapping[str, float],
    max_sigma_ratio: float = 1.0,
    names: Sequence[str] = CHOICE_NAMES,
) -> bool:
    """Whether the view measures the invariants ``names`` (by default those that tell objects apart,
    :data:`CHOICE_NAMES`) well enough.

    Each of them that the model defines, the view measures and
    ``tolerances`` names must have a first-order sigma of at most
    ``max_sigma_ratio`` times its tolerance (a NaN sigma counts as known
    well): a pair of ellipses so small or so thin that its radius ratio is
    uncertain beyond the model's tolerance would match any model its
    widened window reaches.
    """
    for name in names:
        tolerance, m = tolerances.get(name), measured.get(name)
        if tolerance is None or m is None or name not in model:
            continue
        if float(m.sigma) > max_sigma_ratio * allowed_deviation(name, float(tolerance), float(model[name])):
            return False
    return True


def in_model_units(values: Mapping[str, Measured], metres_per_unit: float) -> dict[str, Measured]:
    """Measured invariants with their lengths (metres) in the object model's unit."""
    return {name: (m._replace(value=m.value / metres_per_unit, sigma=m.sigma / metres_per_unit,
                              focal_rate=m.focal_rate / metres_per_unit) if name in LENGTH_NAMES else m)
            for name, m in values.items()}
