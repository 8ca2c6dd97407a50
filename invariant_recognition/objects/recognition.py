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
(:attr:`ObjectParams.blur_bias_sigma_px`), for near ellipses of circles on
parallel faces also each conic's own (:attr:`ObjectParams.fit_bias_px`), and a view must measure the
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

A face label of two concentric homothetic conics (a ring of two circles)
has one invariant, their size ratio, and any ring with that ratio (a
washer, a circle drawn with a thick line) matches it and passes
verification, since it is the same shape.  When the label is a face of
object models and of nothing else, the object (its other face, the angle
between them) is what tells it apart: :func:`confirmed_detections` drops
a detection of such a label that no recognised object uses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from ..camera import Intrinsics
from ..conic import conic_matrices
from ..detection.detector import FittedConic
from ..errors import InputError
from ..recognition.recognizer import Detection, ModelSource
from .acceptance import (CHOICE_NAMES, CIRCLE_CONIC_KINDS, DISTANCE_NAMES, ObjectDetection, ObjectParams, informative,
                         within_tolerance)
from .circle_objects import UnitCircle, circle_objects, unit_circles
from .label_objects import label_objects
from .refined_conics import ObjectConics

__all__ = ["CHOICE_NAMES", "DISTANCE_NAMES", "CIRCLE_CONIC_KINDS", "ObjectDetection", "ObjectParams",
           "within_tolerance", "informative", "UnitCircle", "unit_circles", "recognize_objects",
           "confirmed_detections", "FrameObjects"]


def recognize_objects(
    detections: Sequence[Detection],
    conics: Sequence[FittedConic | np.ndarray],
    covariances: Sequence[np.ndarray | None] | None,
    model_base: ModelSource,
    intrinsics: Intrinsics | None,
    params: ObjectParams = ObjectParams(),
    image: np.ndarray | None = None,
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
    scoring).  ``image``: the grey image the conics were found in (as
    the camera saw it); with it, the conics an object measurement uses are
    first refined on it (:class:`.refined_conics.ObjectConics`,
    :attr:`ObjectParams.refinement`), without it they are measured as
    fitted.  :class:`InputError` when ``covariances`` does not match
    ``conics``, a detection indexes conics that do not exist, or the image
    is not a finite grey image of the camera's size.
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
    edges = [isinstance(c, np.ndarray) or getattr(c, "kind", "exact") == "exact" for c in conics]
    measured = ObjectConics(mats, image, intrinsics, params.refinement, edges, params.profile_refinement)
    found = label_objects(detections, measured, covs, model_base, K, params)
    found += circle_objects(detections, conics, measured, covs, model_base, K, params)
    return _without_conflicts(found, params.max_objects)


class FrameObjects(NamedTuple):
    """A frame's plane detections and the 3-D objects whose ``faces`` index them."""

    detections: list[Detection]
    objects: list[ObjectDetection]


def confirmed_detections(
    detections: Sequence[Detection],
    objects: Sequence[ObjectDetection],
    model_base: ModelSource,
    params: ObjectParams = ObjectParams(),
) -> FrameObjects:
    """``detections`` without those of single-invariant face labels that no object in ``objects`` uses.

    A label counts when its model is two concentric homothetic conics
    (:attr:`~invariant_recognition.modelbase.model.Model.only_concentric`)
    and object models name it as a face (:meth:`ModelSource.objects_with_faces`);
    a label that is not a face, or has more conics, is kept whatever (see
    the module docstring).  The objects' ``faces`` are re-indexed to the
    detections kept.  ``params.lone_ratio_faces`` True keeps every detection.
    """
    used = {i for obj in objects for i in obj.faces}
    if params.lone_ratio_faces or not detections or not model_base.has_objects():
        return FrameObjects(list(detections), list(objects))
    keep = [k for k, det in enumerate(detections) if k in used or not _needs_object(det, model_base)]
    if len(keep) == len(detections):
        return FrameObjects(list(detections), list(objects))
    index = {old: new for new, old in enumerate(keep)}
    return FrameObjects([detections[k] for k in keep],
                        [replace(obj, faces=tuple(index[i] for i in obj.faces)) for obj in objects])


def _needs_object(detection: Detection, model_base: ModelSource) -> bool:
    """True when ``detection``'s label has one invariant and is a face of object models."""
    model = model_base.get(detection.model_id)
    return len(model.conics) == 2 and model.only_concentric and bool(model_base.objects_with_faces([model.label]))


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
