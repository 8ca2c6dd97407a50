"""Recognising 3-D objects in a frame from its plane detections and its ellipses (Forsyth et al. §V).

An object model (:class:`~invariant_recognition.objects.model_file.ObjectSpec`)
is a set of rigidly joined faces, each carrying a label (a plane model of
conics) or one circle.  Its Euclidean invariants (the angle between two
faces, their centre distance, the circle radius over it, the separation of
parallel faces; :mod:`.geometry`) do not change with its pose, and a view
measures them (:mod:`.euclidean`).  :func:`recognize_objects` finds objects
in one frame from pairs of faces of the same kind, in two ways:

- **label objects** (§V-A): two plane detections whose labels are faces
  of one object model (:meth:`ModelSource.objects_with_faces`) give the
  angle between the planes and the vector between the label origins
  (:func:`.euclidean.plane_angle`, from the recognised poses; every
  combination of each detection's pose and its alternatives is tried).
  The invariants do not see a label turned in its own plane, so the object
  rotations the two faces imply must also agree
  (:attr:`ObjectParams.max_face_disagreement_deg`);
- **circle objects** (§V-B): two ellipses that no plane detection explains
  have four solutions (each circle's two-fold pose); their angles between
  the planes and radius-over-distance ratios (closed form, unit radii)
  index the circle objects of the model base
  (:meth:`ModelSource.circle_objects`); for each candidate model the
  solutions with its radii (:func:`.euclidean.circle_pair_solutions`) give
  the one consistent with it (:func:`.euclidean.choose_solution` on
  :data:`CHOICE_NAMES`, Table VII).  Circles on parallel faces (a glass's
  rim and its liquid, §V-B 2) take the one solution whose normals are most
  nearly parallel (:func:`.euclidean.parallel_circles`).

A candidate is accepted when every invariant the model defines and the view
measures lies within the model's tolerance of the model's value, the
tolerance widened by the measurement's own first-order sigma
(:func:`within_tolerance`): the angle between planes is accurate, the angles
of the centre vector are not (Table VIII), and their sigmas say so.  The
sigmas include the bias an unknown camera blur leaves in every conic
(:attr:`ObjectParams.blur_bias_sigma_px`), and a view must measure the
invariants that tell objects apart, and a label object's centre distance,
well enough to be accepted (:func:`informative`).  A plane
detection or an image conic belongs to one object at most (the best scoring).

The object pose is the object frame in the camera optical frame: each face's
pose in the camera composed with the inverse of its pose in the object frame,
the faces' estimates averaged (rotations by their chordal mean).  A circle
face fixes its plane's normal and centre only; the object rotation then comes
from the two normals and the centre vector together, and an object whose two
circles are alike is found either way round.  Everything here needs
calibration: without intrinsics no object is recognised.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..camera import Intrinsics
from ..conic import conic_matrices, ellipse_rows, matrix_to_ellipse
from ..detection.detector import FittedConic
from ..errors import GeometryError, InputError
from ..model_file import UNIT_IN_METRES, scale_conic
from ..pose.homography import PlanePose
from ..recognition.recognizer import Detection, ModelSource
from .euclidean import (EuclideanMeasurement, LabelView, Measured, allowed_deviation, choose_solution,
                        circle_pair_solutions, parallel_circles, plane_angle)
from .geometry import COINCIDENT_TOLERANCE, face_pair_invariants
from .model_file import ObjectSpec

__all__ = ["CHOICE_NAMES", "DISTANCE_NAMES", "CIRCLE_CONIC_KINDS", "ObjectDetection", "ObjectParams",
           "within_tolerance", "informative", "UnitCircle", "unit_circles", "recognize_objects"]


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
    invariants' sigmas (:mod:`.euclidean`; 0: the fitters' scatter alone).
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

    def __post_init__(self) -> None:
        if not (math.isfinite(self.blur_bias_sigma_px) and self.blur_bias_sigma_px >= 0):
            raise InputError(f"blur_bias_sigma_px must be a finite number >= 0 px, got {self.blur_bias_sigma_px!r}")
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

#: A circle's semi-axes and its centre's distance from the origin agree to this fraction of its radius.
_AXIAL_TOLERANCE = 1e-6

#: Invariants that are lengths (the object model's unit); the others are degrees or ratios.
_LENGTHS = frozenset({"d_c", "separation"})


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


def recognize_objects(
    detections: Sequence[Detection],
    conics: Sequence[FittedConic | np.ndarray],
    covariances: Sequence[np.ndarray | None] | None,
    model_base: ModelSource,
    intrinsics: Intrinsics | None,
    params: ObjectParams = ObjectParams(),
) -> list[ObjectDetection]:
    """The 3-D objects of one frame (see the module docstring), best score first.

    ``detections``: the frame's verified plane detections (their ``conics``
    index ``conics``); ``conics``: the frame's conics, fitter records or
    3x3 matrices in undistorted pixels; ``covariances``: per conic, the
    fitter's 6x6 covariance of its unit-norm coefficients or None (None for
    all: taken from the records).  ``model_base``: object models are found
    through :meth:`ModelSource.objects_with_faces` and
    :meth:`ModelSource.circle_objects`.  ``intrinsics``: the camera; None
    gives no objects (Euclidean invariants need calibration).  A plane
    detection or an image conic belongs to one object at most (the best
    scoring).  :class:`InputError` when ``covariances`` does not match
    ``conics`` or a detection indexes conics that do not exist.
    """
    if intrinsics is None:
        return []
    mats = conic_matrices(conics)
    covs = _covariances(conics, covariances)
    for k, det in enumerate(detections):
        if any(not 0 <= int(i) < len(mats) for i in det.conics):
            raise InputError(f"plane detection {k} ({det.label!r}) indexes conics {list(det.conics)}, "
                             f"but there are {len(mats)}")
    if not model_base.has_objects():  # no object model to find: no circle poses, no lookups
        return []
    K = intrinsics.K
    found = _label_objects(detections, mats, covs, model_base, K, params)
    found += _circle_objects(detections, conics, mats, covs, model_base, K, params)
    return _without_conflicts(found, params.max_objects)


def _covariances(conics: Sequence[object], covariances: Sequence[np.ndarray | None] | None) -> list[np.ndarray | None]:
    """Per conic a (6, 6) covariance or None, from ``covariances`` or, when it is None, the records."""
    if covariances is None:
        covariances = [getattr(c, "covariance", None) if not isinstance(c, np.ndarray) else None for c in conics]
    elif len(covariances) != len(conics):
        raise InputError(f"{len(covariances)} covariances for {len(conics)} conics")
    out: list[np.ndarray | None] = []
    for c in covariances:
        cov = None if c is None else np.asarray(c, dtype=float)
        out.append(cov if cov is not None and cov.shape == (6, 6) and np.isfinite(cov).all() else None)
    return out


# --- label objects ---------------------------------------------------------------------------------------------


def _label_objects(detections: Sequence[Detection], mats: list[np.ndarray], covs: list[np.ndarray | None],
                   model_base: ModelSource, K: np.ndarray, params: ObjectParams) -> list[ObjectDetection]:
    """Objects from pairs of posed plane detections on two faces of one object model."""
    posed = [k for k, d in enumerate(detections) if d.pose is not None and d.score >= params.min_face_score]
    if len(posed) < 2:
        return []
    specs = model_base.objects_with_faces(sorted({detections[k].label for k in posed}))
    measured: dict[tuple[int, int, int, int], EuclideanMeasurement | None] = {}
    views: dict[tuple[int, int], LabelView] = {}
    axial = {k: _axially_symmetric(model_base.get(detections[k].model_id).conics) for k in posed}

    def view(k: int, which: int) -> LabelView:
        if (k, which) not in views:
            det = detections[k]
            model = model_base.get(det.model_id)
            factor = UNIT_IN_METRES[model.units]
            views[k, which] = LabelView(
                pose=_poses_of(det)[which],
                image_conics=tuple(mats[i] for i in det.conics),
                model_conics=tuple(scale_conic(model.conics[m], factor) for m in det.model_conics),
                covariances=tuple(covs[i] for i in det.conics))
        return views[k, which]

    def measure(k1: int, p1: int, k2: int, p2: int) -> EuclideanMeasurement | None:
        if (k1, p1, k2, p2) not in measured:
            try:
                measured[k1, p1, k2, p2] = plane_angle(view(k1, p1), view(k2, p2), K,
                                                         blur_sigma_px=params.blur_bias_sigma_px)
            except GeometryError:
                measured[k1, p1, k2, p2] = None
        return measured[k1, p1, k2, p2]

    out = []
    for spec in specs:
        pairs = spec.pair_invariants()
        unit = UNIT_IN_METRES[spec.units]
        seen = [(k, f) for k in posed for f, face in enumerate(spec.faces) if face.label == detections[k].label]
        for (k1, f1), (k2, f2) in itertools.combinations(sorted(seen, key=lambda kf: kf[1]), 2):
            if k1 == k2 or f1 == f2:
                continue
            model = pairs[f1, f2]
            best: tuple[float, EuclideanMeasurement, PlanePose] | None = None
            combos = [(p1, p2) for p1 in range(len(_poses_of(detections[k1])))
                      for p2 in range(len(_poses_of(detections[k2])))]
            for p1, p2 in combos:
                # The invariants do not see a face turned in its own plane; the object pose each face implies
                # does (and it is cheap: the measurement, with its sigmas, is solved only for combinations
                # that pass it).
                face_poses = [(_poses_of(detections[k1])[p1], spec.face_pose_m(f1)),
                              (_poses_of(detections[k2])[p2], spec.face_pose_m(f2))]
                # A label of circles about its origin (a ring) has no in-plane turn to disagree about.
                turnable = axial[k1] or axial[k2]
                apart = 0.0 if turnable else _rotation_deg(*[cam.R @ obj.R.T for cam, obj in face_poses])
                if apart > params.max_face_disagreement_deg:
                    continue
                meas = measure(k1, p1, k2, p2)
                if meas is None:
                    continue
                values = _in_units(meas.values, unit)
                if not (informative(values, model.values, spec.tolerances, params.max_sigma_ratio)
                        and informative(values, model.values, spec.tolerances, params.max_distance_sigma_ratio,
                                        DISTANCE_NAMES)):
                    continue
                deviation = within_tolerance(values, model.values, spec.tolerances, params.sigma_scale)
                if deviation is None:
                    continue
                deviation = max(deviation, apart / params.max_face_disagreement_deg)
                if best is None or deviation < best[0]:
                    # Such a label's pose turns freely about its normal: the object frame then comes from the
                    # two normals and the centre vector, as for two circles.
                    pose = (_circle_object_pose(spec, (f1, f2), meas.normals, meas.centres) if turnable
                            else _mean_pose(face_poses))
                    best = (deviation, meas, pose)
            if best is None:
                continue
            deviation, meas, pose = best
            score = 0.5 * (float(detections[k1].score) + float(detections[k2].score)) * (1.0 - 0.5 * deviation)
            out.append(ObjectDetection(
                label=spec.label, score=score, faces=(k1, k2), conics=(), pose=pose,
                invariants=_in_units(meas.values, unit), degenerate=dict(meas.degenerate), solutions=len(combos),
                model_faces=(f1, f2), face_centres=np.asarray(meas.centres, dtype=float).reshape(2, 3).copy()))
    return out


def _axially_symmetric(conics: Sequence[np.ndarray]) -> bool:
    """Whether every conic (3x3, plane frame) is a circle centred at the plane origin.

    Such a label looks the same turned about its normal, so the in-plane
    rotation of its recognised pose is arbitrary (while its origin, the
    circles' centre, is fixed).
    """
    for conic in conics:
        try:
            e = matrix_to_ellipse(conic)
        except GeometryError:
            return False
        if abs(e.a - e.b) > _AXIAL_TOLERANCE * e.a or math.hypot(e.cx, e.cy) > _AXIAL_TOLERANCE * e.a:
            return False
    return True


def _poses_of(det: Detection) -> tuple[PlanePose, ...]:
    """A posed detection's pose, then its alternatives."""
    assert det.pose is not None
    return (det.pose, *det.pose_alternatives)


def _in_units(values: Mapping[str, Measured], metres_per_unit: float) -> dict[str, Measured]:
    """Measured invariants with their lengths (metres) in the object model's unit."""
    return {name: (m._replace(value=m.value / metres_per_unit, sigma=m.sigma / metres_per_unit,
                              focal_rate=m.focal_rate / metres_per_unit) if name in _LENGTHS else m)
            for name, m in values.items()}


def _mean_pose(face_poses: Sequence[tuple[PlanePose, PlanePose]]) -> PlanePose:
    """The object frame in the camera from ``(face in camera, face in object)`` poses (metres), averaged.

    Each face gives ``R = R_cam R_obj^T``, ``t = t_cam - R t_obj``; the
    rotation is the chordal mean (the rotation nearest the sum), the
    translation the mean of the faces' (each with the mean rotation).
    """
    rotations = [cam.R @ obj.R.T for cam, obj in face_poses]
    rot = _nearest_rotation(np.sum(rotations, axis=0))
    t = np.mean([cam.t - rot @ obj.t for cam, obj in face_poses], axis=0)
    return PlanePose.from_rt(rot, t)


def _rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle of the rotation between rotations ``a`` and ``b``, degrees in [0, 180]."""
    return math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(a.T @ b)) - 1.0) / 2.0))))


def _nearest_rotation(m: np.ndarray) -> np.ndarray:
    """The rotation nearest ``m`` in the Frobenius norm (its polar factor, determinant +1)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


# --- circle objects --------------------------------------------------------------------------------------------


def _circle_candidates(detections: Sequence[Detection], conics: Sequence[object], mats: list[np.ndarray],
                       limit: int) -> list[int]:
    """Indices of the real ellipses of :data:`CIRCLE_CONIC_KINDS` that no plane detection explains, the
    ``limit`` best supported."""
    explained = {int(i) for d in detections for i in d.conics}
    if not mats:
        return []
    index, _ = ellipse_rows(np.array(mats, dtype=float).reshape(len(mats), 3, 3))
    free = []
    for i in np.asarray(index, dtype=int).tolist():
        record = conics[i]
        kind = "exact" if isinstance(record, np.ndarray) else str(getattr(record, "kind", "exact"))
        support = math.inf if isinstance(record, np.ndarray) else float(getattr(record, "support", math.inf))
        if i not in explained and kind in CIRCLE_CONIC_KINDS:
            free.append((-support, i))
    return sorted(i for _, i in sorted(free)[:limit])


def _circle_objects(detections: Sequence[Detection], conics: Sequence[object], mats: list[np.ndarray],
                    covs: list[np.ndarray | None], model_base: ModelSource, K: np.ndarray,
                    params: ObjectParams) -> list[ObjectDetection]:
    """Objects from pairs of unexplained ellipses that are views of two circles of one object model.

    The lookup rows are each pair's four ``(angle_deg, radius_ratio)``
    with unit radii (:func:`_circle_rows`: closed form, no sigmas); only the
    readings that a candidate model chooses are measured in full.
    """
    free = _circle_candidates(detections, conics, mats, params.max_circles)
    planes, pairs, rows = _circle_rows(free, mats, K, params.circle_reach)
    if not len(rows):
        return []
    hits = model_base.circle_objects(rows)
    specs_of: dict[tuple[int, int], dict[str, ObjectSpec]] = {}
    for pair, listed in zip(pairs, hits):
        specs_of.setdefault(pair, {}).update({spec.label: spec for spec in listed})
    out = []
    for pair, by_label in specs_of.items():
        for spec in by_label.values():
            found = _circle_object(spec, pair, planes, mats, covs, K, params)
            if found is not None:
                out.append(found)
    return out


class UnitCircle(NamedTuple):
    """The two planes of one image ellipse seen as a circle of unit radius (camera frame)."""

    normals: np.ndarray  # (2, 3) unit normals of the two solutions
    centres: np.ndarray  # (2, 3) their circle centres, in units of the radius


def unit_circles(conics: Sequence[np.ndarray], K: np.ndarray) -> list[UnitCircle | None]:
    """Both planes of each image ellipse seen as a circle of unit radius, all at once (Appendix A).

    The batched form of :func:`invariant_recognition.pose.circle.circle_poses`
    (same solutions, same order: normals pointing away from the camera,
    centres in units of the radius), for the many ellipses of a cluttered
    frame.  ``conics``: 3x3 ellipses in undistorted pixels; ``K``: 3x3
    camera matrix, pixels.  None for a conic that is no real ellipse, whose
    cone is not a real elliptic cone or whose centre would lie behind the
    camera.
    """
    if not len(conics):
        return []
    cones = np.einsum("ji,njk,kl->nil", K, np.array(conics, dtype=float), K)
    cones /= np.linalg.norm(cones, axis=(1, 2))[:, None, None]
    cones[np.linalg.det(cones) > 0] *= -1.0
    vals, vecs = np.linalg.eigh(cones)
    lam_c, lam_b, lam_a = vals[:, 0], vals[:, 1], vals[:, 2]
    e_c, e_a = vecs[:, :, 0], vecs[:, :, 2]
    e_c = np.where(e_c[:, 2:3] < 0, -e_c, e_c)
    ok = (lam_c < 0) & (lam_b > 0) & np.isfinite(vals).all(axis=1)
    real = np.zeros(len(cones), dtype=bool)
    real[np.asarray(ellipse_rows(np.array(conics, dtype=float))[0], dtype=int)] = True
    ok &= real  # the image of a circle is an ellipse (a hyperbola's cone is real too)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sqrt((lam_b - lam_c) / (lam_a - lam_c))
        sin = np.sqrt(np.maximum(0.0, (lam_a - lam_b) / (lam_a - lam_c)))
        depth = lam_b / np.sqrt(-lam_a * lam_c)
        shift = depth * cos * (lam_a - lam_c) / lam_b
    out: list[UnitCircle | None] = []
    for k in range(len(cones)):
        if not ok[k]:
            out.append(None)
            continue
        normals, centres = [], []
        for s_k in (sin[k], -sin[k]):
            away = cos[k] * e_c[k] + s_k * e_a[k]
            along = cos[k] * e_a[k] - s_k * e_c[k]
            normals.append(away / np.linalg.norm(away))
            centres.append(depth[k] * away - s_k * shift[k] * along)
        out.append(UnitCircle(np.array(normals), np.array(centres))
                   if min(c[2] for c in centres) > 0 and np.isfinite(centres).all() else None)
    return out


def _circle_rows(free: Sequence[int], mats: list[np.ndarray], K: np.ndarray, reach: float) -> tuple[
        dict[int, UnitCircle], list[tuple[int, int]], np.ndarray]:
    """``(planes, pairs, rows)``: each ``free`` ellipse's two planes as a unit circle, and for every pair of
    them within ``reach`` (:attr:`ObjectParams.circle_reach`) and each of its four solutions the pair and
    ``(angle_deg, radius_ratio)`` with unit radii (the angle between the two normals folded to [0, 90]
    degrees, one over the centre distance).  An ellipse that is no view of a circle gives no planes, and
    solutions whose centres coincide no row."""
    planes = {i: p for i, p in zip(free, unit_circles([mats[i] for i in free], K)) if p is not None}
    index = sorted(planes)
    if len(index) < 2:
        return planes, [], np.zeros((0, 2))
    n = np.array([planes[i].normals for i in index])  # (m, 2, 3)
    c = np.array([planes[i].centres for i in index])
    first, second = np.triu_indices(len(index), 1)
    if math.isfinite(reach):
        shapes = ellipse_rows(np.array([mats[i] for i in index]))[1]  # every one a real ellipse (unit_circles)
        apart = np.hypot(*(shapes[first, :2] - shapes[second, :2]).T)
        near = apart <= reach * (shapes[first, 2] + shapes[second, 2])
        first, second = first[near], second[near]
    n1, n2 = n[first][:, :, None], n[second][:, None, :]  # (p, 2, 1, 3), (p, 1, 2, 3): the four combinations
    dot = np.abs(np.sum(n1 * n2, axis=-1))
    cross = np.linalg.norm(np.cross(n1, n2), axis=-1)
    angle = np.degrees(np.arctan2(cross, dot)).reshape(-1)
    distance = np.linalg.norm(c[second][:, None, :] - c[first][:, :, None], axis=-1).reshape(-1)
    owner = np.repeat(np.arange(len(first)), 4)
    keep = distance > COINCIDENT_TOLERANCE * np.linalg.norm(c[first], axis=-1).max(axis=-1).repeat(4)
    rows = np.column_stack([np.clip(angle[keep], 0.0, 90.0), 1.0 / distance[keep]])
    pairs = [(index[first[k]], index[second[k]]) for k in owner[keep].tolist()]
    return planes, pairs, rows


def _closed_form(first: UnitCircle, second: UnitCircle, r1: float, r2: float,
                 parallel: bool) -> list[EuclideanMeasurement]:
    """The four solutions of two circles of radii ``r1``, ``r2`` (model units) without sigmas, or the one
    whose normals are nearest parallel when ``parallel``; NaN sigmas and focal rates."""
    nan = math.nan
    out = []
    for i, j in itertools.product((0, 1), repeat=2):
        n1, n2 = first.normals[i], second.normals[j]
        c1, c2 = r1 * first.centres[i], r2 * second.centres[j]
        inv = face_pair_invariants(n1, c1, n2, c2, radius=r1, parallel=True if parallel else None)
        out.append(EuclideanMeasurement({name: Measured(v, nan, nan) for name, v in inv.values.items()},
                                        dict(inv.degenerate), np.array([n1, n2]), np.array([c1, c2]), (i, j)))
    if parallel:
        return [max(out, key=lambda m: abs(float(m.normals[0] @ m.normals[1])))]
    return out


def _circle_object(spec: ObjectSpec, pair: tuple[int, int], planes: Mapping[int, UnitCircle],
                   mats: list[np.ndarray], covs: list[np.ndarray | None], K: np.ndarray,
                   params: ObjectParams) -> ObjectDetection | None:
    """The best agreeing reading of the ellipse ``pair`` as two circle faces of ``spec``, or None.

    For each circle face pair of the model, each way round: the solution
    consistent with the model is chosen by :data:`CHOICE_NAMES` (closed
    form, with the model's radii; the parallel solution for parallel
    faces); that reading, measured with the conics' covariances
    (:mod:`.euclidean`), must be informative (:func:`informative`) and hold
    every invariant to its tolerance (:func:`within_tolerance`); the first
    way round that passes is the face pair's reading.
    """
    pairs = spec.pair_invariants()
    choice_tolerances = {name: float(spec.tolerances[name]) for name in CHOICE_NAMES if name in spec.tolerances}
    best: tuple[float, EuclideanMeasurement, int, int, int, int, int] | None = None
    for (f1, f2), model in pairs.items():
        r1, r2 = spec.faces[f1].circle_radius, spec.faces[f2].circle_radius
        if r1 is None or r2 is None:
            continue
        for first, second in (pair, pair[::-1]):
            cheap = _closed_form(planes[first], planes[second], r1, r2, model.parallel)
            chosen = choose_solution(cheap, model, choice_tolerances)
            if chosen is None:
                continue
            try:
                full = _circle_solutions(mats[first], mats[second], K, r1, r2, model.parallel,
                                         (covs[first], covs[second]), params.blur_bias_sigma_px)
            except GeometryError:
                continue
            # The full measurement of the chosen reading: the solution with the same two normals.
            normals = cheap[chosen].normals
            meas = max(full, key=lambda m: abs(float(m.normals[0] @ normals[0])) + abs(float(m.normals[1] @ normals[1])))
            if not informative(meas.values, model.values, spec.tolerances, params.max_sigma_ratio):
                continue
            deviation = within_tolerance(meas.values, model.values, spec.tolerances, params.sigma_scale)
            if deviation is None:
                continue
            if best is None or deviation < best[0]:
                best = (deviation, meas, 1 if model.parallel else len(full), f1, f2, first, second)
            break
    if best is None:
        return None
    deviation, meas, count, f1, f2, first, second = best
    unit = UNIT_IN_METRES[spec.units]
    centres = np.asarray(meas.centres, dtype=float).reshape(2, 3) * unit
    return ObjectDetection(
        label=spec.label, score=1.0 - 0.5 * deviation, faces=(), conics=(first, second),
        pose=_circle_object_pose(spec, (f1, f2), np.asarray(meas.normals, dtype=float).reshape(2, 3), centres),
        invariants=dict(meas.values), degenerate=dict(meas.degenerate), solutions=count, model_faces=(f1, f2),
        face_centres=centres)


def _circle_solutions(first: np.ndarray, second: np.ndarray, K: np.ndarray, r1: float, r2: float, parallel: bool,
                      covariances: tuple[np.ndarray | None, np.ndarray | None],
                      blur_sigma_px: float) -> tuple[EuclideanMeasurement, ...]:
    """The four solutions of two circles of radii ``r1``, ``r2`` (model units), or the parallel one alone."""
    if parallel:
        return (parallel_circles(first, second, K, r1, r2, covariances, blur_sigma_px=blur_sigma_px),)
    return circle_pair_solutions(first, second, K, r1, r2, covariances, blur_sigma_px=blur_sigma_px)


def _circle_object_pose(spec: ObjectSpec, faces: tuple[int, int], normals: np.ndarray,
                        centres: np.ndarray) -> PlanePose:
    """The object frame in the camera from two circle faces' normals and centres (camera frame, metres).

    The rotation takes the faces' normals and their centre vector in the
    object frame onto the measured ones (least squares over the three
    directions, each normal's sign chosen to fit best: a circle's normal has
    no sign a view fixes); the translation puts the faces' centres on the
    measured ones, on average.  Two coaxial circles on parallel faces fix
    no rotation about their axis: the one returned is the least-squares
    solver's.
    """
    face_poses = [spec.face_pose_m(f) for f in faces]
    p = np.array([fp.t for fp in face_poses])
    z = np.array([fp.R[:, 2] for fp in face_poses])
    u_obj, u_cam = p[1] - p[0], centres[1] - centres[0]
    u_obj = u_obj / (np.linalg.norm(u_obj) or 1.0)
    u_cam = u_cam / (np.linalg.norm(u_cam) or 1.0)
    best: tuple[float, np.ndarray] | None = None
    for s1, s2 in itertools.product((1.0, -1.0), repeat=2):
        obj_dirs = np.array([u_obj, z[0], z[1]])
        cam_dirs = np.array([u_cam, s1 * normals[0], s2 * normals[1]])
        rot = _nearest_rotation(cam_dirs.T @ obj_dirs)
        residual = float(np.sum((obj_dirs @ rot.T - cam_dirs) ** 2))
        if best is None or residual < best[0]:
            best = (residual, rot)
    assert best is not None
    rot = best[1]
    t = np.mean(centres - p @ rot.T, axis=0)
    return PlanePose.from_rt(rot, t)


def _without_conflicts(found: list[ObjectDetection], limit: int) -> list[ObjectDetection]:
    """Best score first, each keeping its plane detections and conics from the ones after it; at most ``limit``."""
    kept: list[ObjectDetection] = []
    faces: set[int] = set()
    used: set[int] = set()
    for obj in sorted(found, key=lambda o: -o.score):
        if faces.isdisjoint(obj.faces) and used.isdisjoint(obj.conics):
            kept.append(obj)
            faces.update(obj.faces)
            used.update(obj.conics)
            if len(kept) == limit:
                break
    return kept
