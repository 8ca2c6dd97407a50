"""3-D objects from pairs of ellipses that are circles on two faces of one object model (Forsyth et al. §V-B).

Two ellipses that no plane detection explains have four solutions (each
circle's two-fold pose); their angles between the planes and
radius-over-distance ratios (closed form, unit radii; :func:`unit_circles`)
index the circle objects of the model base
(:meth:`ModelSource.circle_objects`); for each candidate model the
solutions with its radii (:func:`.euclidean.circle_pair_solutions`) give
the one consistent with it (:func:`.euclidean.choose_solution` on
:data:`.acceptance.CHOICE_NAMES`, Table VII), measured from the two
conics refined on the image (:class:`.refined_conics.ObjectConics`; two
near each other, :func:`ellipses_near`, with levels that vary along their
edges, :meth:`.refined_conics.ObjectConics.near_matrices`).  Circles on parallel faces (a
glass's rim and its liquid, §V-B 2) take the one solution whose normals are
most nearly parallel on the conics as fitted, measured with the same normals
on the refined conics (:func:`.euclidean.parallel_circles`).  The object
frame comes from the two normals and the centre vector
(:func:`.frames.pose_from_directions`); an object whose two circles are
alike is found either way round.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from ..conic import ellipse_rows, matrix_to_ellipse, sample_ellipse
from ..errors import GeometryError
from ..model_file import UNIT_IN_METRES
from ..recognition.recognizer import Detection, ModelSource
from .acceptance import CHOICE_NAMES, CIRCLE_CONIC_KINDS, ObjectDetection, ObjectParams, informative, within_tolerance
from .euclidean import EuclideanMeasurement, Measured, choose_solution, circle_pair_solutions, parallel_circles
from .frames import pose_from_directions
from .geometry import COINCIDENT_TOLERANCE, FacePairInvariants, face_pair_invariants
from .model_file import ObjectSpec
from .refined_conics import ObjectConics

__all__ = ["UnitCircle", "unit_circles", "circle_objects", "NEAR_EDGES_PX", "AS_FITTED_SLACK", "ellipses_near"]

#: Two ellipses closer than this (px) act on each other's fits: the detector's reach for an opposite edge
#: (``DetectorParams``: edges that near mix their gradients under blur, and it leaves such edgels out).
NEAR_EDGES_PX = 8.0
#: A circle pair measured as fitted is refined on the image when it holds every invariant within this many
#: times its allowed deviation (:func:`_agrees_as_fitted`): a fitted conic's error can pass its blur sigma.
AS_FITTED_SLACK = 2.0
#: Points of each ellipse compared with the other (:func:`ellipses_near`).
_NEAR_SAMPLES = 64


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


def circle_objects(detections: Sequence[Detection], conics: Sequence[object], measured: ObjectConics,
                    covs: list[np.ndarray | None], model_base: ModelSource, K: np.ndarray,
                    params: ObjectParams) -> list[ObjectDetection]:
    """Objects from pairs of unexplained ellipses that are views of two circles of one object model.

    The lookup rows are each pair's four ``(angle_deg, radius_ratio)``
    with unit radii (:func:`_circle_rows`: closed form, no sigmas, the
    conics as fitted); only the readings that a candidate model chooses are
    measured in full, from the conics as ``measured`` gives them (refined
    on the image where it is given).
    """
    mats = measured.fitted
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
            found = _circle_object(spec, pair, planes, measured, covs, K, params)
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
                   measured: ObjectConics, covs: list[np.ndarray | None], K: np.ndarray,
                   params: ObjectParams) -> ObjectDetection | None:
    """The best agreeing reading of the ellipse ``pair`` as two circle faces of ``spec``, or None.

    For each circle face pair of the model, each way round: the solution
    consistent with the model is chosen by :data:`CHOICE_NAMES` (closed
    form, with the model's radii; the parallel solution for parallel
    faces); that reading, measured with the conics' covariances
    (:mod:`.euclidean`), must be informative (:func:`informative`) and hold
    every invariant to its tolerance (:func:`within_tolerance`); the first
    way round that passes is the face pair's reading.  Where the conics are
    refined on the image, a reading of two ellipses apart from each other
    is refined only if it holds the model as fitted (:func:`_agrees_as_fitted`).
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
                # Ellipses whose edges act on each other (a glass's rim and liquid): between them the image is
                # not the two grey levels of one edge; they are refined with levels that vary along the edge.
                near = ellipses_near(measured.fitted[first], measured.fitted[second])
                normals = cheap[chosen].normals
                # A pair that does not hold the model as fitted is not refined (clutter gives many such pairs).
                gated = measured.refines and not near
                if gated and not _agrees_as_fitted(spec, model, measured, (first, second), covs, K, r1, r2, normals,
                                                   params):
                    continue
                if near:
                    (c1, c2), refined = measured.near_matrices((first, second))
                else:
                    c1, c2 = measured.matrices((first, second))
                    refined = measured.all_refined((first, second))
                # The full measurement of the chosen reading: the solution with the same two normals.
                full = _circle_solutions(c1, c2, K, r1, r2, model.parallel, (covs[first], covs[second]),
                                         0.0 if refined else params.blur_bias_sigma_px,
                                         params.fit_bias_px if near else 0.0, normals)
            except GeometryError:
                continue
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
        pose=pose_from_directions(spec, (f1, f2), np.asarray(meas.normals, dtype=float).reshape(2, 3), centres),
        invariants=dict(meas.values), degenerate=dict(meas.degenerate), solutions=count, model_faces=(f1, f2),
        face_centres=centres)


def _agrees_as_fitted(spec: ObjectSpec, model: FacePairInvariants, measured: ObjectConics, pair: tuple[int, int],
                      covs: list[np.ndarray | None], K: np.ndarray, r1: float, r2: float, normals: np.ndarray,
                      params: ObjectParams) -> bool:
    """Whether the chosen reading of ``pair``, measured from the conics as fitted (their sigmas with the
    camera blur the fit does not correct, :attr:`.acceptance.ObjectParams.blur_bias_sigma_px`), holds every
    invariant within :data:`AS_FITTED_SLACK` times its allowed deviation.  A pair that does not is no view
    of the model, and its conics are not refined on the image (a frame's clutter gives many such pairs that
    the closed-form choice admits); the refined reading of one that does is held to the allowed deviation."""
    first, second = pair
    full = _circle_solutions(measured.fitted[first], measured.fitted[second], K, r1, r2, model.parallel,
                             (covs[first], covs[second]), params.blur_bias_sigma_px, 0.0, normals)
    meas = max(full, key=lambda m: abs(float(m.normals[0] @ normals[0])) + abs(float(m.normals[1] @ normals[1])))
    wide = {name: AS_FITTED_SLACK * float(tolerance) for name, tolerance in spec.tolerances.items()}
    return within_tolerance(meas.values, model.values, wide, AS_FITTED_SLACK * params.sigma_scale) is not None


def _circle_solutions(first: np.ndarray, second: np.ndarray, K: np.ndarray, r1: float, r2: float, parallel: bool,
                      covariances: tuple[np.ndarray | None, np.ndarray | None],
                      blur_sigma_px: float, fit_bias_px: float,
                      normals: np.ndarray) -> tuple[EuclideanMeasurement, ...]:
    """The four solutions of two circles of radii ``r1``, ``r2`` (model units), or the parallel one alone:
    the one nearest the chosen ``normals`` (:func:`.euclidean.parallel_circles`), with each conic's own bias
    ``fit_bias_px`` in its sigmas (:attr:`.acceptance.ObjectParams.fit_bias_px`)."""
    if parallel:
        return (parallel_circles(first, second, K, r1, r2, covariances, blur_sigma_px=blur_sigma_px,
                                 fit_bias_px=fit_bias_px, normals=normals),)
    return circle_pair_solutions(first, second, K, r1, r2, covariances, blur_sigma_px=blur_sigma_px)


def ellipses_near(first: np.ndarray, second: np.ndarray, reach_px: float = NEAR_EDGES_PX) -> bool:
    """Whether two real ellipses (3x3, px) overlap (one crosses the other or lies inside it) or come within
    ``reach_px`` of each other somewhere: then each one's edges act on the other's fit.

    Each is sampled; a point of either on the inside of the other (the side
    its centre is on), or two points closer than ``reach_px``, means they
    do.  False when either is no real ellipse.
    """
    try:
        ellipses = [matrix_to_ellipse(c) for c in (first, second)]
    except GeometryError:
        return False
    conics = [np.asarray(c, dtype=float) for c in (first, second)]
    samples = [sample_ellipse(e, _NEAR_SAMPLES) for e in ellipses]
    for inner, outer in ((0, 1), (1, 0)):
        points = np.column_stack([samples[inner], np.ones(_NEAR_SAMPLES)])
        centre = np.array([ellipses[outer].cx, ellipses[outer].cy, 1.0])
        inside = float(centre @ conics[outer] @ centre)
        if np.any(np.einsum("ij,jk,ik->i", points, conics[outer], points) * inside > 0):
            return True
    apart = np.linalg.norm(samples[0][:, None, :] - samples[1][None, :, :], axis=-1)
    return bool(apart.min() <= reach_px)
