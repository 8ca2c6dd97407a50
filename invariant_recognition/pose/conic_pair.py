"""Plane pose from a known pair of coplanar conics (Forsyth et al. §IV-A, method 1).

Given the model's two conics in metric plane coordinates and the two image
conics they produce (undistorted pixels), the plane-to-image homography is
recovered from the pair's common self-polar triangle (:mod:`._pencil`):
this handles intersection points that are complex-conjugate (e.g. nested
ellipses) exactly, without dropping imaginary parts.  A conic pair in
general position is preserved by four projectivities, so up to four
homographies result; each is made rigid with the calibration
(:func:`.homography.pose_from_homography`).  When refining, four
weak-perspective poses (:mod:`._seeds`) join them as starting points:
noise in the image conics can throw the pencil's solutions far off for a
pair with a nearly circular or a very thin member.  The candidates are
optionally refined by least squares on the six pose parameters and scored
by back-projection (:mod:`.backprojection`).  The best is ``pose``, the
others ``alternatives``, best first.

Concentric pairs.  Two concentric, homothetic ellipses (concentric circles
above all) touch twice at complex points on the line at infinity; their
pencil has a repeated eigenvalue and only the centre and the line at
infinity are projectively fixed.  What is then recoverable: the plane normal
(from the vanishing line, the polar of the imaged centre), the centre and
the distance (from the known sizes) and, for ellipses, the in-plane rotation
up to a half turn (both returned); for circles the in-plane rotation is not
observable and is set by the convention of :mod:`.circle`, whose two
solutions seed the fit (the second circle then decides between them).  The
fallback reports poses whose plane Z axis points away from the camera.
Concentric ellipses that are not homothetic have a full pencil and take the
general route.

Near-tangent pairs: the model can have real vertices and the noisy image a
complex pair (or the reverse), so the pencil gives no homography; with
refinement the weak-perspective seeds alone are used, without it that
raises :class:`GeometryError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..conic import matrix_to_ellipse, transform_conic
from ..errors import GeometryError
from ._checks import as_camera_matrix, as_ellipse_conic, as_positive
from ._pencil import pencil_eigenvalues, pencil_homographies
from ._seeds import weak_perspective_seeds
from .backprojection import BackProjection, refine_pose_converged, score_pose, score_poses
from .circle import circle_frame, circle_poses
from .homography import PlanePose, plane_homography, pose_from_homography, rotation_angle

__all__ = ["RECOVERABLE", "ConicPairPose", "pose_from_conic_pair", "homographies_from_conic_pair"]

#: Values of :attr:`ConicPairPose.recoverable`.
RECOVERABLE = ("full", "concentric_ellipses", "concentric_circles")

# Relative eigenvalue gap of the model pencil below which it is treated as
# concentric-homothetic (a repeated vertex).
_REPEATED_TOLERANCE = 1e-7
# Candidates whose rotations differ by less than this (radians) and whose
# translations agree to this fraction are the same solution.
_SAME_ROTATION = 1e-6
_SAME_TRANSLATION = 1e-6
# Refinement in two rounds: a few LM steps for every candidate scoring
# within (factor x best + margin px) of the best, then a full run for those
# still near the best that differ by more than these (radians, fraction).
_SCREEN_ITERATIONS = 3
_SCREEN_NEAR = (4.0, 2.0)
_FULL_ITERATIONS = 20
_FULL_NEAR = (3.0, 0.1)
_SCREEN_ROTATION = 0.01
_SCREEN_TRANSLATION = 0.01


@dataclass(frozen=True)
class ConicPairPose:
    """Result of :func:`pose_from_conic_pair`.

    ``pose``: the best candidate; ``alternatives``: the other candidates,
    best first (their ``residual`` is their back-projection RMS in pixels);
    ``homography``: the best pose's model-to-pixel homography
    ``K [scale r1, scale r2, t]`` (model units to pixels); ``recoverable``:
    one of :data:`RECOVERABLE` (see the module docstring).
    """

    pose: PlanePose
    alternatives: tuple[PlanePose, ...]
    homography: np.ndarray
    recoverable: str


def homographies_from_conic_pair(
    model_conics: Sequence[np.ndarray], image_conics: Sequence[np.ndarray]
) -> list[np.ndarray]:
    """Projective homographies (model coordinates to image coordinates) carrying each model conic onto its image.

    Both pairs in any units (model: plane units, image: pixels); returns four
    or two 3x3 matrices of unit Frobenius norm (see :mod:`._pencil`).  No
    calibration is used, so no candidate is preferred.
    """
    model = _checked_pair(model_conics, "model")
    image = _checked_pair(image_conics, "image")
    t_model, t_image = _conditioner(model), _conditioner(image)
    model_c = _transformed(model, t_model)
    image_c = _transformed(image, t_image)
    if _is_repeated(model_c):
        raise GeometryError("model conics are concentric and homothetic: the pencil has a repeated vertex")
    out = []
    for hom in pencil_homographies(model_c, image_c):
        full = np.linalg.solve(t_image, hom @ t_model)
        out.append(full / np.linalg.norm(full))
    return out


def pose_from_conic_pair(
    K: np.ndarray,
    model_conics: Sequence[np.ndarray],
    image_conics: Sequence[np.ndarray],
    *,
    scale: float = 1.0,
    edge_points: np.ndarray | None = None,
    refine: bool = True,
    give_up_px: float = math.inf,
) -> ConicPairPose:
    """Pose of the model plane from two model conics and their two image conics.

    ``K``: 3x3 camera matrix, pixels.  ``model_conics``: two 3x3 ellipse
    matrices in model plane units (``scale`` metres per unit);
    ``image_conics``: the two corresponding image ellipses, same order, in
    undistorted pixels.  ``edge_points``: optional ``(n, 2)`` undistorted
    edge pixels of the two curves, added to the score (not to the
    refinement).  ``refine``: polish the candidates that score near the best
    by least squares (:func:`.backprojection.refine_pose`).  ``give_up_px``:
    for concentric circles, whose candidates are Appendix A's closed-form
    poses (exact for the first circle), those are returned unpolished when
    even the best leaves more than this back-projection RMS (pixels): for a
    caller that rejects poses above a residual limit well below it, the
    polishing would be wasted (the recognizer's ``fast_pose_give_up_px``).

    Raises :class:`CalibrationError` for a bad ``K`` and
    :class:`GeometryError` for a singular conic, a conic that is not a real
    ellipse, two identical conics, or when no candidate puts the plane in
    front of the camera.
    """
    k = as_camera_matrix(K)
    s = as_positive(scale, "scale")
    side = _model_side(model_conics, s)
    model, t_model, model_c = side.model, side.t_model, side.conditioned
    image_px = _checked_pair(image_conics, "image")
    # Normalised camera coordinates x_n = K^-1 x: conics K^T c K.
    image_n = _checked_pair(tuple(k.T @ c @ k for c in image_px), "image (normalised by K)")
    data = BackProjection.build(model, image_px, edge_points)

    if side.repeated:
        if side.circle_radius is not None:
            # The ellipse shapes fix the normal up to Appendix A's two-fold
            # ambiguity far better than the vanishing line does at long range.
            candidates = [(p.R, p.t) for p in circle_poses(k, image_px[0], side.circle_radius)]
            recoverable = "concentric_circles"
        else:
            candidates = _concentric_candidates(model, image_n)
            recoverable = "concentric_ellipses"
    else:
        t_image = _conditioner(image_n)
        image_c = _transformed(image_n, t_image)
        seeds = weak_perspective_seeds(model, image_n) if refine else []
        try:
            homographies = pencil_homographies(model_c, image_c)
        except GeometryError:
            if not seeds:  # a near-tangent pair with nothing else to start from
                raise
            homographies = []
        candidates = []
        for hom in homographies:
            g = np.linalg.solve(t_image, hom @ t_model)  # metres -> normalised camera
            try:
                rot, trans = pose_from_homography(np.eye(3), g)
            except GeometryError:
                continue
            candidates.append((rot, trans))
        # The seeds are starting points only: unrefined they are approximations.
        candidates += seeds
        recoverable = "full"
    if not candidates:
        raise GeometryError("no candidate homography puts the plane in front of the camera")

    scored = [(score, rot, trans) for score, (rot, trans) in zip(score_poses(data, k, candidates), candidates)]
    if refine and not (recoverable == "concentric_circles" and min(item[0] for item in scored) > give_up_px):
        # A few steps for every candidate near the best (the far ones are the
        # other members of the stabiliser), then full refinement of the
        # distinct ones that are still near the best.
        # A candidate whose screening refinement converged already is not refined again.
        screened, settled = _polish(data, k, scored, _SCREEN_ITERATIONS, recoverable, _SCREEN_NEAR)
        order = sorted(range(len(screened)), key=lambda n: screened[n][0])
        distinct: list[tuple[float, np.ndarray, np.ndarray]] = []
        done: list[bool] = []
        for n in order:
            if not any(_same(screened[n], kept, _SCREEN_ROTATION, _SCREEN_TRANSLATION) for kept in distinct):
                distinct.append(screened[n])
                done.append(settled[n])
        scored, _ = _polish(data, k, distinct, _FULL_ITERATIONS, recoverable, _FULL_NEAR, done)
    scored.sort(key=lambda item: _rank(item[0], item[1], item[2]))
    unique: list[tuple[float, np.ndarray, np.ndarray]] = []
    for item in scored:
        if not any(_same(item, kept) for kept in unique):
            unique.append(item)
    poses = [PlanePose.from_rt(rot, trans, score) for score, rot, trans in unique]
    best = poses[0]
    hom = plane_homography(k, best.R, best.t, s)
    return ConicPairPose(best, tuple(poses[1:]), hom, recoverable)


@dataclass(frozen=True)
class _ModelSide:
    """What :func:`pose_from_conic_pair` needs of the model pair alone (read-only arrays).

    ``model``: the checked conics in metres; ``t_model``: their conditioner
    (:func:`_conditioner`) and ``conditioned`` the conics through it;
    ``repeated``: the pair is concentric and homothetic (:func:`_is_repeated`);
    ``circle_radius``: then, when the first conic is a circle, its radius in
    metres (else None).
    """

    model: tuple[np.ndarray, np.ndarray]
    t_model: np.ndarray
    conditioned: tuple[np.ndarray, np.ndarray]
    repeated: bool
    circle_radius: float | None


def _model_side(model_conics: Sequence[np.ndarray], scale: float) -> _ModelSide:
    """The :class:`_ModelSide` of a model pair (``scale`` metres per unit), made once per pair and scale.

    The same models come back frame after frame, and their checks and
    conditioning cost about a fifth of a concentric pair's pose.  Errors
    (:class:`GeometryError` from the checks) are raised, not kept.
    """
    mats = [np.asarray(c, dtype=float) for c in model_conics] if len(model_conics) == 2 else []
    if len(mats) == 2 and all(m.shape == (3, 3) for m in mats):
        return _model_side_of(np.ascontiguousarray(np.stack(mats)).tobytes(), scale)
    return _make_model_side(model_conics, scale)  # raises the check's error


@lru_cache(maxsize=1024)
def _model_side_of(key: bytes, scale: float) -> _ModelSide:
    """:func:`_make_model_side` of the (2, 3, 3) float64 conics whose bytes are ``key`` (thread-safe cache)."""
    return _make_model_side(tuple(np.frombuffer(key, dtype=float).reshape(2, 3, 3)), scale)


def _make_model_side(model_conics: Sequence[np.ndarray], scale: float) -> _ModelSide:
    model_to_metres = np.diag([scale, scale, 1.0])  # plane points: x_metres = diag(s, s, 1) x_model
    model = _transformed(_checked_pair(model_conics, "model"), model_to_metres)
    model = _checked_pair(model, "model (in metres)")
    t_model = _conditioner(model)
    conditioned = _transformed(model, t_model)
    repeated = _is_repeated(conditioned)
    radius = matrix_to_ellipse(model[0]).a if repeated and _is_circle(model[0]) else None
    for mat in (*model, t_model, *conditioned):
        mat.flags.writeable = False
    return _ModelSide(model, t_model, conditioned, repeated, radius)


def _rank(score: float, rot: np.ndarray, trans: np.ndarray) -> float:
    """Sort key: the score, doubled for frames whose Z axis points towards the camera.

    A model with a mirror symmetry is explained equally well by a frame seen
    from its back; the convention (as in :mod:`invariant_recognition.render`:
    a card seen head-on with its X along the image x axis has ``R = I``)
    prefers the plane's Z axis pointing away from the camera.
    """
    front = float(rot[:, 2] @ trans) > 0
    return score if front else 2 * score + 1e-12


def _polish(
    data: BackProjection,
    k: np.ndarray,
    scored: list[tuple[float, np.ndarray, np.ndarray]],
    iterations: int,
    recoverable: str,
    near: tuple[float, float],
    settled: Sequence[bool] | None = None,
) -> tuple[list[tuple[float, np.ndarray, np.ndarray]], list[bool]]:
    """``scored`` with the candidates near the best refined by ``iterations`` LM steps and rescored.

    ``near = (factor, margin)``: refined are those scoring at most
    ``factor * best + margin`` (pixels), except those ``settled`` (per
    candidate: the converged result of an earlier refinement, which another
    would move by less than its tolerances).  Returns the candidates and,
    per candidate, whether it is now such a converged result.
    """
    best_score = min(item[0] for item in scored)
    out, converged = [], []
    for n, (score, rot, trans) in enumerate(scored):
        done = bool(settled[n]) if settled is not None else False
        if not done and score <= near[0] * best_score + near[1]:
            rot, trans, done = refine_pose_converged(data, k, rot, trans, iterations=iterations)
            if recoverable == "concentric_circles":
                rot = circle_frame(rot[:, 2])  # the spin about the normal is not observable
            score = score_pose(data, k, rot, trans)
        out.append((score, rot, trans))
        converged.append(done)
    return out, converged


def _same(
    a: tuple[float, np.ndarray, np.ndarray],
    b: tuple[float, np.ndarray, np.ndarray],
    rotation: float = 0.0,
    translation: float = 0.0,
) -> bool:
    """Whether two scored candidates are the same pose (tolerances default to the module's)."""
    rotation = rotation or _SAME_ROTATION
    translation = translation or _SAME_TRANSLATION
    close_t = np.linalg.norm(a[2] - b[2]) < translation * np.linalg.norm(b[2])
    return bool(close_t) and rotation_angle(a[1], b[1]) < rotation


def _checked_pair(conics: Sequence[np.ndarray], which: str) -> tuple[np.ndarray, np.ndarray]:
    if len(conics) != 2:
        raise GeometryError(f"{which} conics must be a pair, got {len(conics)}")
    first = as_ellipse_conic(conics[0], f"{which} conic 0")
    second = as_ellipse_conic(conics[1], f"{which} conic 1")
    # Unit norm with a positive-definite quadratic part, so equal conics give equal matrices.
    first = first * np.sign(np.trace(first[:2, :2]))
    second = second * np.sign(np.trace(second[:2, :2]))
    if np.linalg.norm(first - second) < 1e-9:
        raise GeometryError(f"{which} conics are identical: a pair needs two distinct conics")
    return first, second


def _conditioner(conics: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Similarity ``x~ = T x`` putting the pair's mean centre at 0 and its mean size at 1."""
    ellipses = [matrix_to_ellipse(c) for c in conics]
    cx = np.mean([e.cx for e in ellipses])
    cy = np.mean([e.cy for e in ellipses])
    size = np.mean([math.sqrt(e.a * e.b) for e in ellipses])
    return np.array([[1 / size, 0, -cx / size], [0, 1 / size, -cy / size], [0, 0, 1]])


def _transformed(pair: tuple[np.ndarray, np.ndarray], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both conics of ``pair`` under the point transform ``t`` (:func:`transform_conic`)."""
    return transform_conic(pair[0], t), transform_conic(pair[1], t)


def _is_repeated(conics: tuple[np.ndarray, np.ndarray]) -> bool:
    """Whether the pair touches twice (concentric homothetic): a repeated vertex of rank one.

    Two conics that touch once also have a repeated eigenvalue, but there
    ``C2 - lambda C1`` keeps rank two (a defective pencil); double contact
    makes it a double line, rank one.
    """
    vals = pencil_eigenvalues(*conics)
    size = np.abs(vals).max()
    pairs = [(i, j) for i in range(3) for j in range(i + 1, 3)]
    i, j = min(pairs, key=lambda p: abs(vals[p[0]] - vals[p[1]]))
    if abs(vals[i] - vals[j]) >= _REPEATED_TOLERANCE * size:
        return False
    lam = float((vals[i] + vals[j]).real / 2)
    n1, n2 = (c / np.cbrt(np.linalg.det(c)) for c in conics)
    singular = np.linalg.svd(n2 - lam * n1, compute_uv=False)
    return bool(singular[1] < 1e-6 * singular[0])


def _is_circle(conic: np.ndarray) -> bool:
    e = matrix_to_ellipse(conic)
    return e.a - e.b < 1e-9 * e.a


def _concentric_candidates(
    model: tuple[np.ndarray, np.ndarray], image_n: tuple[np.ndarray, np.ndarray]
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Poses from concentric homothetic ellipses (module docstring), Z away from the camera."""
    q1, q2 = image_n
    vals, vecs = np.linalg.eig(np.linalg.solve(q1, q2))
    vals = vals.real
    # The simple eigenvalue is the one farthest from the other two: its
    # vertex is the imaged centre; its polar the vanishing line.
    spread = [abs(vals[i] - vals[(i + 1) % 3]) + abs(vals[i] - vals[(i + 2) % 3]) for i in range(3)]
    centre = vecs[:, int(np.argmax(spread))].real
    centre = centre / centre[2]
    away = q1 @ centre
    away /= np.linalg.norm(away)
    if away @ centre < 0:  # Z away from the camera: n . P > 0 for plane points
        away = -away
    rv = circle_frame(away)  # virtual camera looking straight at the plane
    virtual = [matrix_to_ellipse(rv.T @ q @ rv) for q in image_n]
    models = [matrix_to_ellipse(c) for c in model]
    depth = float(np.mean([math.sqrt(m.a * m.b / (v.a * v.b)) for m, v in zip(models, virtual)]))
    # Seen head-on the model is rotated by theta and scaled by 1/depth:
    # the major axis angle adds theta, up to the ellipse's half turn.
    theta0 = virtual[0].theta - models[0].theta
    out = []
    for theta in (theta0, theta0 + math.pi):
        c, s = math.cos(theta), math.sin(theta)
        spin = np.array([[c, -s], [s, c]])
        txy = depth * np.array([virtual[0].cx, virtual[0].cy]) - spin @ np.array([models[0].cx, models[0].cy])
        rot = rv @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        out.append((rot, rv @ np.array([txy[0], txy[1], depth])))
    return out
