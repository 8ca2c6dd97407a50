"""Model acquisition from images (Forsyth et al. §III-A "Model Matching", §IV-C).

Two ways, as in the paper:

- **The object on its own** (§III-A): "models are acquired by imaging an
  object, on its own ... the recognition system can be used to compute the
  object shape descriptors directly from these images".  The conics are
  fitted in the image and stored in undistorted pixels (``frame="image"``,
  ``units="px"``): the model recognises the object but gives no metric pose.
- **The object beside a known calibration target on the same plane**
  (§IV-C): the target fixes the plane-to-image homography ``H``, and the
  object's image conics ``c`` are back-projected to metric plane conics
  ``H^T c H`` (``frame="plane"``, the target's units), which pose recovery
  needs.  Needs the camera intrinsics.

Targets (:data:`CalibrationTarget`):

- :class:`CalibrationConics`: two or more known coplanar conics (a model
  file of the target).  It is found as the pair of image ellipses whose pair
  invariants ``(I1, I2)`` are nearest those of the target's first two conics
  (relative difference at most ``AcquisitionParams.target_tolerance``, in
  either order) and located by
  :func:`~invariant_recognition.pose.pose_from_conic_pair` (concentric
  circles included).  Further target conics are claimed where ``H`` maps
  them onto a detected ellipse.
- :class:`CalibrationCircle`: a circle of known radius.  One circle fixes
  the plane only up to the two-fold ambiguity of Appendix A, and a single
  conic has no projective invariant to find it by, so the target must carry
  a second circle *concentric* with it (a ring, or a disc inside a disc):
  the target is the family of image ellipses that map to concentric
  circles on the plane of one of the two solutions for the largest of them
  (centre offset and ``|log(a / b)|`` of every other member at most
  ``target_tolerance``, relative to the radius), and that solution is the
  plane.  ``radius`` is the radius of the family's *largest* (outermost)
  circle.

Which detected conics belong to the object: every exact conic that is a
real ellipse, is not claimed by the calibration target and, when
``AcquisitionParams.region = (x0, y0, x1, y1)`` is given (pixels), has its
centre inside that rectangle (the target is then searched only among the
conics outside it).  Objects need at least two such conics and at most
``max_conics``.  They are ordered by edge support, most first.

Frame of metric models (§IV-C's "natural frame of one of the conics"): the
origin at the centre of the first object conic, X along its major axis,
the sign of X chosen so that the second conic's centre has ``X >= 0``.

Tolerances: with one image, first-order propagation of the conic fits'
covariances (:func:`~.model.tolerance_from_conic_covariances`); with
several images of the same object (any views: the invariants do not depend
on the viewpoint), the spread of the invariants over the views
(:func:`~.model.model_from_views`; conics of the first view stored,
invariants the mean).  Both are raised to at least
``min_relative_tolerance * max(|I|, 1)``: the propagation covers the fits'
random error only, not the systematic errors of a view (blur and curvature
bias of the edges, perspective on the fitted ellipse) that move the
invariants of the same object between views by a percent or so (§VI-D,
and the rendered views of ``test/core/test_acquisition.py``).  The object's
conics are matched between views by the permutation that best agrees in
pair invariants.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from .._checks import positive
from ..camera import Intrinsics
from ..conic import Ellipse, matrix_to_ellipse, transform_conic
from ..detection.detector import ConicDetections, DetectorParams, FittedConic, detect_conics
from ..errors import CalibrationError, GeometryError, InputError
from ..invariants.projective import conic_pair_invariants
from ..model_file import UNIT_IN_METRES, ModelSpec
from ..pose import circle_poses, homography_from_pose, pose_from_conic_pair
from .model import (
    DEFAULT_RELATIVE_TOLERANCE,
    Model,
    Provenance,
    model_from_conics,
    model_from_views,
    pair_indices,
    tolerance_from_conic_covariances,
)

__all__ = [
    "DEFAULT_MIN_RELATIVE_TOLERANCE",
    "CalibrationCircle",
    "CalibrationConics",
    "CalibrationTarget",
    "AcquisitionParams",
    "AcquiredView",
    "acquire_view",
    "acquire_model",
]

_T = TypeVar("_T")

#: Least relative tolerance (one sigma) of an acquired model's invariants:
#: the default tolerance of model files, so a model recognises as well
#: whether it was acquired or written.
DEFAULT_MIN_RELATIVE_TOLERANCE = DEFAULT_RELATIVE_TOLERANCE

#: Largest number of views x conics permutations tried when matching views.
_MAX_PERMUTATIONS = 40320


@dataclass(frozen=True)
class CalibrationCircle:
    """A circle of ``radius`` (in ``units``) coplanar with the object, with a concentric second circle.

    ``radius`` is that of the outermost circle of the target (module docstring).
    """

    radius: float
    units: str = "mm"

    def __post_init__(self) -> None:
        positive(self.radius, "calibration circle radius", "length")
        if self.units not in UNIT_IN_METRES:
            raise InputError(f"calibration circle units must be one of {', '.join(UNIT_IN_METRES)}, got {self.units!r}")


@dataclass(frozen=True)
class CalibrationConics:
    """Known coplanar conics (a metric model file of the target, two or more conics)."""

    spec: ModelSpec

    def __post_init__(self) -> None:
        if not self.spec.is_metric:
            raise InputError(f"calibration target {self.spec.label!r} must be in metric plane units, "
                             f"got frame {self.spec.frame!r}")


#: A calibration target lying on the object's plane.
CalibrationTarget = CalibrationCircle | CalibrationConics


@dataclass(frozen=True)
class AcquisitionParams:
    """Parameters of acquisition (see the module docstring).

    ``detector``: conic detection.  ``region``: ``(x0, y0, x1, y1)`` pixels,
    the object's conics have their centres inside it; None: anywhere.
    ``max_conics``: most object conics accepted.  ``min_relative_tolerance``:
    floor of the tolerances, relative to ``max(|I|, 1)``.
    ``target_tolerance``: largest relative mismatch when finding the
    calibration target.  ``view_tolerance``: largest relative difference of
    a pair invariant between two views of the object.
    """

    detector: DetectorParams = field(default_factory=DetectorParams)
    region: tuple[float, float, float, float] | None = None
    max_conics: int = 8
    min_relative_tolerance: float = DEFAULT_MIN_RELATIVE_TOLERANCE
    target_tolerance: float = 0.05
    view_tolerance: float = 0.1

    def __post_init__(self) -> None:
        if self.region is not None:
            box = tuple(float(v) for v in self.region) if len(self.region) == 4 else ()
            if not (box and all(map(math.isfinite, box)) and box[0] < box[2] and box[1] < box[3]):
                raise InputError(f"region must be (x0, y0, x1, y1) pixels with x0 < x1 and y0 < y1, got {self.region!r}")
        if not (isinstance(self.max_conics, int) and self.max_conics >= 2):
            raise InputError(f"max_conics must be an integer >= 2, got {self.max_conics!r}")
        for name in ("min_relative_tolerance", "target_tolerance", "view_tolerance"):
            positive(getattr(self, name), name, "fraction")


@dataclass(frozen=True, eq=False)
class AcquiredView:
    """What one image gives.

    ``image_conics``: the object's conics (3x3, unit Frobenius norm,
    undistorted pixels) in object order; ``covariances``: their (6, 6) fit
    covariances (of ``conic_to_coefficients``); ``plane_conics``: the same
    conics back-projected to the target's plane frame, in ``units`` (None
    without a target); ``homography``: target plane (``units``) to
    undistorted pixels, or None; ``target``: indices into
    ``detections.conics`` claimed by the target; ``objects``: those of the
    object, in object order.
    """

    image_conics: tuple[np.ndarray, ...]
    covariances: tuple[np.ndarray, ...]
    plane_conics: tuple[np.ndarray, ...] | None
    homography: np.ndarray | None
    units: str
    target: tuple[int, ...]
    objects: tuple[int, ...]
    detections: ConicDetections


def acquire_view(
    image: np.ndarray,
    intrinsics: Intrinsics | None = None,
    target: CalibrationTarget | None = None,
    params: AcquisitionParams = AcquisitionParams(),
    name: str = "image",
) -> AcquiredView:
    """Detect conics in one grey ``image``, find the target, choose the object's conics.

    ``name`` appears in error messages.  Raises :class:`InputError` for an
    unusable image or fewer than two (more than ``max_conics``) object
    conics, and :class:`CalibrationError` when a target is given without
    ``intrinsics`` or is not found.
    """
    if target is not None and intrinsics is None:
        raise CalibrationError(f"{name}: a calibration target needs the camera intrinsics (K)")
    try:
        found = detect_conics(image, intrinsics, params.detector)
    except InputError as exc:
        raise InputError(f"{name}: {exc}") from None
    if not len(found.edgels):
        raise InputError(f"{name}: the image shows no edges (blank or unusable)")
    ellipses = [k for k, c in enumerate(found.conics) if c.kind == "exact" and c.ellipse is not None]
    inside = {k for k in ellipses if _in_region(_ellipse(found.conics[k]), params.region)}
    claimed: tuple[int, ...] = ()
    homography = None
    units = "px"
    if target is not None:
        assert intrinsics is not None  # checked on entry
        searched = [k for k in ellipses if k not in inside] if params.region is not None else ellipses
        claimed, homography = _locate_target(intrinsics.K, found.conics, searched, target, params, name)
        units = target.units if isinstance(target, CalibrationCircle) else target.spec.units
    objects = sorted((k for k in inside if k not in claimed), key=lambda k: (-found.conics[k].support, k))
    if len(objects) < 2:
        where = " inside the region" if params.region is not None else ""
        raise InputError(f"{name}: {len(objects)} object conic(s) found{where}, need at least two "
                         f"({len(ellipses)} exact ellipses in the image, {len(claimed)} taken by the calibration target)")
    if len(objects) > params.max_conics:
        raise InputError(f"{name}: {len(objects)} object conics found, at most {params.max_conics} accepted; "
                         "give a region around the object")
    mats = tuple(found.conics[k].matrix for k in objects)
    plane = None
    if homography is not None:
        plane = tuple(transform_conic(m, np.linalg.inv(homography)) for m in mats)
    return AcquiredView(mats, tuple(found.conics[k].covariance for k in objects), plane, homography, units,
                        tuple(claimed), tuple(objects), found)


def acquire_model(
    label: str,
    images: Sequence[np.ndarray],
    *,
    intrinsics: Intrinsics | None = None,
    target: CalibrationTarget | None = None,
    params: AcquisitionParams = AcquisitionParams(),
    names: Sequence[str] | None = None,
) -> Model:
    """A model-base entry for ``label`` from one or more grey images of the object.

    Without ``target``: an image-frame model (undistorted pixels of the
    first image); with ``target`` and ``intrinsics``: metric conics in the
    target's units (module docstring).  ``names``: one per image, for the
    provenance and error messages (default ``image 0``, ``image 1``, ...).
    """
    if not len(images):
        raise InputError("acquisition needs at least one image")
    names = [f"image {k}" for k in range(len(images))] if names is None else [str(n) for n in names]
    if len(names) != len(images):
        raise InputError(f"need one name per image: {len(images)} images, {len(names)} names")
    views = [acquire_view(img, intrinsics, target, params, name) for img, name in zip(images, names)]
    views = [views[0]] + [_reordered(views[0], v, params, name) for v, name in zip(views[1:], names[1:])]
    metric = target is not None
    units, frame = (views[0].units, "plane") if metric else ("px", "image")
    conics = [_object_frame(_plane_conics(v)) if metric else list(v.image_conics) for v in views]
    floor = params.min_relative_tolerance
    if len(views) > 1:
        return model_from_views(label, conics, units=units, frame=frame, image=", ".join(names), floor=floor)
    view = views[0]
    sigmas = tolerance_from_conic_covariances(view.image_conics, view.covariances)
    values = np.array([conic_pair_invariants(view.image_conics[i], view.image_conics[j])
                       for i, j in pair_indices(len(view.image_conics))])
    sigmas = np.maximum(sigmas, floor * np.maximum(np.abs(values), 1.0))
    prov = Provenance(image=names[0], tolerance=f"propagated:floor={floor:g}")
    return model_from_conics(label, conics[0], units=units, frame=frame, tolerance=sigmas, provenance=prov)


# --- the calibration target ---------------------------------------------------------


def _locate_target(K: np.ndarray, conics: list[FittedConic], searched: list[int], target: CalibrationTarget,
                   params: AcquisitionParams, name: str) -> tuple[tuple[int, ...], np.ndarray]:
    """``(claimed conic indices, homography target plane -> pixels)``."""
    if isinstance(target, CalibrationCircle):
        return _locate_circle(K, conics, searched, target, params.target_tolerance, name)
    return _locate_conics(K, conics, searched, target.spec, params.target_tolerance, name)


def _locate_circle(K: np.ndarray, conics: list[FittedConic], searched: list[int], target: CalibrationCircle,
                   tol: float, name: str) -> tuple[tuple[int, ...], np.ndarray]:
    unit = UNIT_IN_METRES[target.units]
    by_size = sorted(searched, key=lambda k: -_ellipse(conics[k]).a * _ellipse(conics[k]).b)
    families = []
    used: set[int] = set()
    for pos, outer in enumerate(by_size):
        if outer in used:
            continue
        try:
            poses = circle_poses(K, conics[outer].matrix, target.radius, unit)
        except GeometryError:
            continue
        best = None
        for pose in poses:
            hom = homography_from_pose(K, pose.R, pose.t, unit)
            members = [k for k in by_size[pos + 1:] if k not in used
                       and _concentric_mismatch(conics[k].matrix, hom, target.radius) <= tol]
            if members and (best is None or len(members) > len(best[1])):
                best = (hom, members)
        if best is not None:
            families.append((outer, *best))
            used.update([outer, *best[1]])
    if not families:
        raise CalibrationError(
            f"{name}: calibration circle not found: no two image ellipses map to concentric circles on one plane "
            f"(within {tol:g}); the target needs a second circle concentric with the {target.radius:g} {target.units} "
            "one (a ring), which resolves the two-fold ambiguity of one circle")
    if len(families) > 1:
        raise CalibrationError(
            f"{name}: {len(families)} sets of concentric circles found, the calibration circle is ambiguous; "
            "give a region around the object (the target is searched outside it)")
    outer, hom, members = families[0]
    return (outer, *members), hom


def _concentric_mismatch(image_conic: np.ndarray, hom: np.ndarray, radius: float) -> float:
    """How far ``image_conic`` maps, through ``hom^-1``, from a circle centred on the plane origin.

    ``max(centre offset / radius, |log(a / b)|)``; ``inf`` when it maps to no ellipse.
    """
    try:
        e = matrix_to_ellipse(transform_conic(image_conic, np.linalg.inv(hom)))
    except (GeometryError, np.linalg.LinAlgError):
        return math.inf
    return max(math.hypot(e.cx, e.cy) / radius, abs(math.log(e.a / e.b)))


def _locate_conics(K: np.ndarray, conics: list[FittedConic], searched: list[int], spec: ModelSpec,
                   tol: float, name: str) -> tuple[tuple[int, ...], np.ndarray]:
    want = np.array(conic_pair_invariants(spec.conics[0], spec.conics[1]))
    scale = np.maximum(np.abs(want), 1.0)
    best = None
    for a, b in itertools.combinations(searched, 2):
        try:
            got = np.array(conic_pair_invariants(conics[a].matrix, conics[b].matrix))
        except GeometryError:
            continue
        for order, values in (((a, b), got), ((b, a), got[::-1])):
            mismatch = float(np.max(np.abs(values - want) / scale))
            if best is None or mismatch < best[0]:
                best = (mismatch, order)
    if best is None or best[0] > tol:
        near = "" if best is None else f" (nearest pair differs by {best[0]:.3g})"
        raise CalibrationError(
            f"{name}: calibration target {spec.label!r} not found: no pair of image ellipses has its invariants "
            f"(I1, I2) = ({want[0]:.6g}, {want[1]:.6g}) within {tol:g}{near}")
    first, second = best[1]
    try:
        pose = pose_from_conic_pair(K, spec.conics[:2], [conics[first].matrix, conics[second].matrix],
                                    scale=UNIT_IN_METRES[spec.units])
    except GeometryError as exc:
        raise CalibrationError(f"{name}: calibration target {spec.label!r} found but gives no pose: {exc}") from None
    hom = pose.homography
    claimed = [first, second]
    for model_conic in spec.conics[2:]:
        k = _matching_ellipse(transform_conic(model_conic, hom), conics, [k for k in searched if k not in claimed])
        if k is not None:
            claimed.append(k)
    return tuple(claimed), hom


def _matching_ellipse(expected: np.ndarray, conics: list[FittedConic], candidates: list[int]) -> int | None:
    """The candidate whose ellipse is within 5 % of ``expected``'s semi-major axis in centre and axes."""
    try:
        want = matrix_to_ellipse(expected)
    except GeometryError:
        return None
    for k in candidates:
        e = _ellipse(conics[k])
        if (math.hypot(e.cx - want.cx, e.cy - want.cy) <= 0.05 * want.a
                and abs(e.a - want.a) <= 0.05 * want.a and abs(e.b - want.b) <= 0.05 * want.a):
            return k
    return None


# --- object conics ------------------------------------------------------------------


def _ellipse(conic: FittedConic) -> Ellipse:
    """The ellipse of an exact conic the detector found; GeometryError for one that has none."""
    if conic.ellipse is None:
        raise GeometryError("the conic is not an ellipse")
    return conic.ellipse


def _plane_conics(view: AcquiredView) -> tuple[np.ndarray, ...]:
    """The view's conics on the target plane; CalibrationError for a view without a target."""
    if view.plane_conics is None:
        raise CalibrationError("the view has no conics on a calibration target's plane")
    return view.plane_conics


def _in_region(ellipse: Ellipse, region: tuple[float, float, float, float] | None) -> bool:
    if region is None:
        return True
    x0, y0, x1, y1 = region
    return x0 <= ellipse.cx <= x1 and y0 <= ellipse.cy <= y1


def _object_frame(plane_conics: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The conics in the natural frame of the first (module docstring)."""
    first = matrix_to_ellipse(plane_conics[0])
    c, s = math.cos(first.theta), math.sin(first.theta)
    # Object frame -> target frame: x_target = R x_object + centre.
    to_target = np.array([[c, -s, first.cx], [s, c, first.cy], [0.0, 0.0, 1.0]])
    other = matrix_to_ellipse(plane_conics[1])
    if c * (other.cx - first.cx) + s * (other.cy - first.cy) < 0:
        to_target[:2, :2] *= -1.0  # a half turn about the first centre
    to_object = np.linalg.inv(to_target)
    return [transform_conic(m, to_object) for m in plane_conics]


def _reordered(reference: AcquiredView, view: AcquiredView, params: AcquisitionParams, name: str) -> AcquiredView:
    """``view`` with its object conics in the order that matches ``reference``'s pair invariants."""
    n = len(reference.image_conics)
    if len(view.image_conics) != n:
        raise InputError(f"{name}: {len(view.image_conics)} object conics, the first image has {n}: "
                         "every image must show the same conics of the object")
    if math.factorial(n) > _MAX_PERMUTATIONS:
        raise InputError(f"{name}: {n} object conics are too many to match between views")
    ref, table = _invariant_table(reference.image_conics), _invariant_table(view.image_conics)
    perms = np.array(list(itertools.permutations(range(n))))
    rows, cols = np.nonzero(~np.eye(n, dtype=bool))
    scale = np.maximum(np.abs(ref[rows, cols]), 1.0)
    error = np.abs(table[perms[:, rows], perms[:, cols]] - ref[rows, cols]) / scale
    worst = error.max(axis=1)
    best = int(np.argmin(worst))
    if worst[best] > params.view_tolerance:
        raise InputError(f"{name}: its conics do not match the first image's (pair invariants differ by "
                         f"{worst[best]:.3g} at best, more than {params.view_tolerance:g}): not the same object?")
    order = perms[best].tolist()

    def pick(seq: tuple[_T, ...]) -> tuple[_T, ...]:
        return tuple(seq[k] for k in order)

    plane = None if view.plane_conics is None else pick(view.plane_conics)
    return AcquiredView(pick(view.image_conics), pick(view.covariances), plane, view.homography,
                        view.units, view.target, pick(view.objects), view.detections)


def _invariant_table(conics: Sequence[np.ndarray]) -> np.ndarray:
    """``T[i, j] = Tr(Ci^-1 Cj)`` (``det C = 1``), the diagonal 3."""
    n = len(conics)
    table = np.full((n, n), 3.0)
    for i, j in pair_indices(n):
        try:
            table[i, j], table[j, i] = conic_pair_invariants(conics[i], conics[j])
        except GeometryError as exc:
            raise InputError(f"object conics {i} and {j} are degenerate: {exc}") from None
    return table
