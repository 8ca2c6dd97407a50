"""3-D objects from pairs of recognised labels on two faces of one object model (Forsyth et al. §V-A).

Two plane detections whose labels are faces of one object model
(:meth:`ModelSource.objects_with_faces`) give the angle between the planes
and the vector between the label origins (:func:`.euclidean.plane_angle`,
from the recognised poses; every combination of each detection's pose and
its alternatives is tried).  The invariants do not see a label turned in
its own plane, so the object rotations the two faces imply must also agree
(:attr:`.acceptance.ObjectParams.max_face_disagreement_deg`), unless a face
carries circles about its origin (a ring), which has no such turn.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from ..conic import matrix_to_ellipse
from ..errors import GeometryError
from ..model_file import UNIT_IN_METRES, scale_conic
from ..pose.backprojection import BackProjection, refine_pose
from ..pose.homography import PlanePose
from ..recognition.recognizer import Detection, ModelSource
from .acceptance import DISTANCE_NAMES, ObjectDetection, ObjectParams, in_model_units, informative, within_tolerance
from .euclidean import EuclideanMeasurement, LabelView, plane_angle
from .frames import pose_from_directions, pose_from_faces, rotation_deg
from .refined_conics import ObjectConics

__all__ = ["label_objects"]

#: Iterations of a face pose refined on its conics as measured (it starts at the recognised pose, near).
_REFINE_ITERATIONS = 20
#: A circle's semi-axes and its centre's distance from the origin agree to this fraction of its radius.
_AXIAL_TOLERANCE = 1e-6


def label_objects(detections: Sequence[Detection], object_conics: ObjectConics, covs: list[np.ndarray | None],
                   model_base: ModelSource, K: np.ndarray, params: ObjectParams) -> list[ObjectDetection]:
    """Objects from pairs of posed plane detections on two faces of one object model.

    A face's conics are measured as ``object_conics`` gives them; where that is
    not as fitted (refined on the image), its recognised poses are refined
    again on them (:func:`~..pose.backprojection.refine_pose`), so that the
    invariants and the object pose come from the refined conics.
    """
    posed = [k for k, d in enumerate(detections) if d.pose is not None and d.score >= params.min_face_score]
    if len(posed) < 2:
        return []
    specs = model_base.objects_with_faces(sorted({detections[k].label for k in posed}))
    measured: dict[tuple[int, int, int, int], EuclideanMeasurement | None] = {}
    views: dict[tuple[int, int], LabelView] = {}
    face_poses_of: dict[int, tuple[PlanePose, ...]] = {}
    axial = {k: _axially_symmetric(model_base.get(detections[k].model_id).conics) for k in posed}

    def model_conics(k: int) -> tuple[np.ndarray, ...]:
        det = detections[k]
        model = model_base.get(det.model_id)
        factor = UNIT_IN_METRES[model.units]
        return tuple(scale_conic(model.conics[m], factor) for m in det.model_conics)

    def poses(k: int) -> tuple[PlanePose, ...]:
        if k not in face_poses_of:
            det = detections[k]
            image = object_conics.matrices(det.conics)
            if all(m is f for m, f in zip(image, (object_conics.fitted[i] for i in det.conics))):
                face_poses_of[k] = _poses_of(det)
            else:
                face_poses_of[k] = tuple(_refined(p, model_conics(k), image, K) for p in _poses_of(det))
        return face_poses_of[k]

    def view(k: int, which: int) -> LabelView:
        if (k, which) not in views:
            det = detections[k]
            views[k, which] = LabelView(
                pose=poses(k)[which],
                image_conics=tuple(object_conics.matrices(det.conics)),
                model_conics=model_conics(k),
                covariances=tuple(covs[i] for i in det.conics))
        return views[k, which]

    def measure(k1: int, p1: int, k2: int, p2: int) -> EuclideanMeasurement | None:
        if (k1, p1, k2, p2) not in measured:
            try:
                first, second = view(k1, p1), view(k2, p2)
                refined = object_conics.all_refined((*detections[k1].conics, *detections[k2].conics))
                measured[k1, p1, k2, p2] = plane_angle(first, second, K,
                                                         blur_sigma_px=0.0 if refined else params.blur_bias_sigma_px)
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
            combos = [(p1, p2) for p1 in range(len(poses(k1))) for p2 in range(len(poses(k2)))]
            for p1, p2 in combos:
                # The invariants do not see a face turned in its own plane; the object pose each face implies
                # does (and it is cheap: the measurement, with its sigmas, is solved only for combinations
                # that pass it).
                face_poses = [(poses(k1)[p1], spec.face_pose_m(f1)), (poses(k2)[p2], spec.face_pose_m(f2))]
                # A label of circles about its origin (a ring) has no in-plane turn to disagree about.
                turnable = axial[k1] or axial[k2]
                apart = 0.0 if turnable else rotation_deg(*[cam.R @ obj.R.T for cam, obj in face_poses])
                if apart > params.max_face_disagreement_deg:
                    continue
                meas = measure(k1, p1, k2, p2)
                if meas is None:
                    continue
                values = in_model_units(meas.values, unit)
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
                    pose = (pose_from_directions(spec, (f1, f2), meas.normals, meas.centres) if turnable
                            else pose_from_faces(face_poses))
                    best = (deviation, meas, pose)
            if best is None:
                continue
            deviation, meas, pose = best
            score = 0.5 * (float(detections[k1].score) + float(detections[k2].score)) * (1.0 - 0.5 * deviation)
            out.append(ObjectDetection(
                label=spec.label, score=score, faces=(k1, k2), conics=(), pose=pose,
                invariants=in_model_units(meas.values, unit), degenerate=dict(meas.degenerate), solutions=len(combos),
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


def _refined(pose: PlanePose, model_conics: tuple[np.ndarray, ...], image_conics: Sequence[np.ndarray],
             K: np.ndarray) -> PlanePose:
    """``pose`` refined on ``image_conics`` (the face's conics as measured; model conics in metres)."""
    rot, trans = refine_pose(BackProjection.build(list(model_conics), list(image_conics)), K, pose.R, pose.t,
                             _REFINE_ITERATIONS)
    return PlanePose.from_rt(rot, trans, pose.residual)


def _poses_of(det: Detection) -> tuple[PlanePose, ...]:
    """A posed detection's pose, then its alternatives."""
    assert det.pose is not None
    return (det.pose, *det.pose_alternatives)
