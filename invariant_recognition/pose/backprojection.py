"""Back-projection score of a plane pose, and its least-squares refinement.

A pose is scored by mapping points sampled on the model conics (metric plane
coordinates, metres) into the image with ``K [r1, r2, t]`` and measuring
their orthogonal (geometric) distance to the image ellipses, pixels; when
image edge points are given, their first-order (Sampson) distance
``x^T c x / |grad|`` to the mapped model conics is scored too (the
verification by back-projection of Forsyth et al. §III/§IV).  The sample
residuals are true orthogonal distances because the first-order ones bend
the cost around thin ellipses (a few pixels wide at high slant) into false
minima that trap the refinement.

Compiled kernel: the sample residuals of the poses scored and the whole
refinement loop run in C++ (``_kernels/pose_refine.cpp``, built by
setup.py) when it is importable: a refinement is twenty or so steps over a
hundred or so samples, where numpy's cost per call, not the arithmetic, sets
the time.  The numpy code here is the reference it is tested against;
without the extension the package runs on it, with one logged warning
(:func:`use_compiled_kernel` switches between them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import NamedTuple

import numpy as np

from ..conic import Ellipse, matrices_to_ellipses, matrix_to_ellipse, sample_ellipse, transform_conic
from .._kernel_switch import KernelSwitch
from ..errors import GeometryError

_switch = KernelSwitch("_pose_kernel", __name__, "refining poses on the numpy path")
kernel_available = _switch.available
use_compiled_kernel = _switch.use

__all__ = [
    "BackProjection",
    "ellipse_distances",
    "sampson_distances",
    "score_pose",
    "score_poses",
    "score_poses_with_starts",
    "RefineStart",
    "RefineStarts",
    "refine_pose",
    "refine_pose_converged",
    "refine_and_score_pose",
    "refine_pose_and_focal",
    "kernel_available",
    "use_compiled_kernel",
]

#: Points sampled on each model conic for scoring and refinement.
SAMPLES_PER_CONIC = 64
#: Edge-point distances are truncated here (pixels) so clutter cannot dominate.
EDGE_TRUNCATION_PX = 3.0
# Newton steps for the foot point on an ellipse, at most: from the lower
# bracket the iteration is monotone and converges in ~10 for axis ratios
# down to 1/300 (test_pose_backprojection.py checks against a dense search).
_FOOT_ITERATIONS = 40
# The iteration stops after a step of at most this relative size: Newton's
# error after a step of relative size d is about (3/2) d^2 (f''/2f' ~ 3/2s
# here), so the root is then good to ~1e-14 relative, as iterating on until
# a step of 1e-13 would leave it, one iteration (of 3-8) sooner.
_FOOT_STEP_TOL = 1e-7
# A refinement step lowering the sum of squares by less than this fraction,
# or the RMS residual by less than this many pixels, ends it.
_CONVERGED = 1e-9
_CONVERGED_PX = 1e-5



@dataclass(frozen=True)
class BackProjection:
    """Model conics (metres) with the points sampled on them, ready for scoring.

    ``model_conics``: 3x3 matrices in metric plane coordinates;
    ``image_conics``: 3x3 matrices in pixels (unit Frobenius norm);
    ``image_ellipses``: the same as :class:`Ellipse` records (pixels);
    ``samples``: per model conic an ``(n, 2)`` array of plane points, metres;
    ``targets``: for all samples stacked, ``(N, 6)`` parameters ``(cx, cy,
    cos theta, sin theta, a, b)`` of the image ellipse each should land on;
    ``edge_points``: ``(m, 2)`` undistorted image pixels, or ``None``.
    """

    model_conics: tuple[np.ndarray, ...]
    image_conics: tuple[np.ndarray, ...]
    image_ellipses: tuple[Ellipse, ...]
    samples: tuple[np.ndarray, ...]
    targets: np.ndarray
    edge_points: np.ndarray | None = None

    @classmethod
    def build(
        cls,
        model_conics: Sequence[np.ndarray],
        image_conics: Sequence[np.ndarray],
        edge_points: np.ndarray | None = None,
    ) -> "BackProjection":
        """Sample :data:`SAMPLES_PER_CONIC` points on each model conic (all must be ellipses).

        The samples of a model's conics are computed once and kept (read-only,
        :func:`_model_samples`): the same models come back frame after frame.
        """
        models = tuple(np.asarray(c, dtype=float) for c in model_conics)
        if all(m.shape == (3, 3) for m in models):
            samples = _model_samples(np.ascontiguousarray(np.stack(models)).tobytes()) if models else ()
        else:  # matrix_to_ellipse says what is wrong
            samples = tuple(sample_ellipse(matrix_to_ellipse(c), SAMPLES_PER_CONIC) for c in models)
        edges = None if edge_points is None else np.asarray(edge_points, dtype=float).reshape(-1, 2)
        images = tuple(np.asarray(c, dtype=float) / np.linalg.norm(c) for c in image_conics)
        ellipses = _ellipses_of(images)
        paired = list(zip(ellipses, samples))
        if not paired:
            raise GeometryError("back-projection needs at least one model conic and its image")
        rows = np.array([[e.cx, e.cy, math.cos(e.theta), math.sin(e.theta), e.a, e.b] for e, _ in paired])
        targets = np.repeat(rows, [len(pts) for _, pts in paired], axis=0)
        return cls(models, images, ellipses, samples, targets, edges)

    @cached_property
    def points(self) -> np.ndarray:
        """All samples stacked, ``(N, 2)`` metres (the rows of ``targets``)."""
        return np.vstack(self.samples)


def _ellipses_of(images: tuple[np.ndarray, ...]) -> tuple[Ellipse, ...]:
    """:func:`~invariant_recognition.conic.matrix_to_ellipse` of each of ``images`` (the same numbers), all at once;
    one that is not a real ellipse (or not a finite 3x3 matrix) raises as ``matrix_to_ellipse`` does."""
    if images and all(c.shape == (3, 3) for c in images):
        stack = np.stack(images)
        if np.isfinite(stack).all():
            found = matrices_to_ellipses(stack)
            if all(e is not None for e in found):
                return tuple(e for e in found if e is not None)
    return tuple(matrix_to_ellipse(c) for c in images)


@lru_cache(maxsize=1024)
def _model_samples(key: bytes) -> tuple[np.ndarray, ...]:
    """:data:`SAMPLES_PER_CONIC` points (read-only) on each of the model conics whose (k, 3, 3) float64
    matrices are ``key``'s bytes (``lru_cache``: thread-safe, the 1024 conic sets last used).

    Raises :class:`GeometryError` (not cached) when one of them is not an ellipse.
    """
    samples = tuple(sample_ellipse(matrix_to_ellipse(c), SAMPLES_PER_CONIC)
                    for c in np.frombuffer(key, dtype=float).reshape(-1, 3, 3))
    for pts in samples:
        pts.flags.writeable = False
    return samples


def ellipse_distances(ellipse: Ellipse, points: np.ndarray) -> np.ndarray:
    """Signed orthogonal distance of ``points`` (shape ``(..., 2)``) to ``ellipse``, negative inside.

    In the ellipse's axis frame, with the point folded into the first
    quadrant as ``(u, v)``, the foot point is ``(a^2 u / (s + a^2 - b^2),
    b^2 v / s)`` where ``s > 0`` solves ``(a u / (s + a^2 - b^2))^2 + (b v /
    s)^2 = 1`` (Eberly's formulation).  That function of ``s`` is convex and
    decreasing, so Newton's method started at the lower bracket ``s =
    max(b v, a u - a^2 + b^2)`` climbs to the root monotonically; the upper
    bracket is ``|(a u, b v)|``.
    Same units as the ellipse.
    """
    u, v = _axis_frame(ellipse, np.asarray(points, dtype=float))
    return _folded_distances(u, v, ellipse.a, ellipse.b)


def _axis_frame(ellipse: Ellipse, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``points`` in the ellipse's axis frame, folded into the first quadrant."""
    c, s = math.cos(ellipse.theta), math.sin(ellipse.theta)
    x, y = points[..., 0] - ellipse.cx, points[..., 1] - ellipse.cy
    return np.abs(x * c + y * s), np.abs(y * c - x * s)


def _folded_distances(u: np.ndarray, v: np.ndarray, a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Signed distances of first-quadrant points ``(u, v)`` to axis-aligned ellipses ``(a, b)`` (broadcast)."""
    return _foot_points(u, v, a, b)[0]


def _foot_points(
    u: np.ndarray, v: np.ndarray, a: np.ndarray | float, b: np.ndarray | float, start: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance, foot point ``(x, y)`` and Newton root ``s`` of first-quadrant points on axis-aligned ellipses.

    ``start``: roots of nearby points (e.g. the previous evaluation of a
    refinement) to start from instead of the lower bracket.  A start above
    the root is carried below it by the first step (the function is convex
    and decreasing), after which the iteration climbs monotonically as from
    the lower bracket; the root found is the same.
    """
    u = np.maximum(u, 1e-12 * a)
    v = np.maximum(v, 1e-12 * b)
    gap, au, bv = a * a - b * b, a * u, b * v
    # Each term of the sum is at most 1: s >= b v and s + a^2 - b^2 >= a u.
    lower, upper = np.maximum(bv, au - gap), np.hypot(au, bv)
    root = lower.copy() if start is None else np.clip(start, lower, upper)
    for _ in range(_FOOT_ITERATIONS):
        shifted = root + gap
        pp, qq = au / shifted, bv / root
        pp *= pp
        qq *= qq
        # Newton: value pp + qq - 1, slope -2 (pp / shifted + qq / root).
        step = root + (pp + qq - 1) / (2 * (pp / shifted + qq / root))
        np.minimum(np.maximum(step, lower, out=step), upper, out=step)
        done = np.abs(step - root) <= _FOOT_STEP_TOL * root
        root = step
        if done.all():
            break
    x, y = a * a * u / (root + gap), b * b * v / root
    dist = np.hypot(x - u, y - v)
    return np.where((u / a) ** 2 + (v / b) ** 2 < 1, -dist, dist), x, y, root


def sampson_distances(conic: np.ndarray, points: np.ndarray) -> np.ndarray:
    """First-order distance (same units as ``points``, shape ``(n, 2)``) to ``conic``."""
    hom = np.column_stack([points, np.ones(len(points))])
    cx = hom @ conic
    value = np.einsum("ij,ij->i", cx, hom)
    grad = 2 * np.linalg.norm(cx[:, :2], axis=1)
    return value / np.maximum(grad, 1e-300)


def score_pose(data: BackProjection, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> float:
    """Back-projection RMS in pixels of the pose ``(R, t)``.

    The RMS distance of the mapped model samples to their image conics; with
    edge points, the mean of that and the RMS truncated distance of each edge
    point to the nearest mapped model conic.
    """
    return _scored(data, K, R, t, float(np.sqrt(np.mean(_conic_residuals(data, K, R, t) ** 2))))


def score_poses(
    data: BackProjection, K: np.ndarray, poses: Sequence[tuple[np.ndarray, np.ndarray]]
) -> list[float]:
    """:func:`score_pose` of every ``(R, t)`` of ``poses``, the model samples of all mapped in one pass.

    The same scores as one call per pose to within the foot-point
    iteration's tolerance (its Newton steps run until every sample of every
    pose has converged, to ~1e-14 relative).
    """
    return score_poses_with_starts(data, K, poses)[0]


def score_poses_with_starts(
    data: BackProjection, K: np.ndarray, poses: Sequence[tuple[np.ndarray, np.ndarray]]
) -> tuple[list[float], "RefineStarts"]:
    """:func:`score_poses`, and the sample residuals at each pose as a start for :func:`refine_and_score_pose`.

    ``starts[k]`` (made when asked for) lets the refinement of pose ``k``
    begin from the residuals already computed here instead of evaluating
    them again (one of the four or five evaluations a refinement makes); they
    are the residuals of one evaluation to within the foot-point tolerance
    (~1e-14 relative).
    """
    if not poses:
        return [], RefineStarts(None)
    rots = np.stack([np.asarray(r, dtype=float) for r, _ in poses])
    transs = np.stack([np.asarray(t, dtype=float).reshape(3) for _, t in poses])
    kernel = _switch.active
    if kernel is not None:
        res, roots = kernel.residuals(data.points, data.targets, np.asarray(K, dtype=float), rots, transs)
        starts = RefineStarts(roots)
    else:
        at = _sample_residuals(data, K, rots, transs)
        res, starts = at.res, RefineStarts(at.roots, at)
    rms = np.sqrt(np.mean(res ** 2, axis=1)).tolist()
    return [_scored(data, K, rot, trans, value) for rot, trans, value in zip(rots, transs, rms)], starts


class RefineStart(NamedTuple):
    """The sample residuals at one scored pose, where its refinement begins: the foot points' Newton roots and,
    from the numpy reference, everything the Jacobian needs there (None from the kernel, which recomputes it)."""

    roots: np.ndarray
    at: "_AtPose | None"


class RefineStarts:
    """The sample residuals of several poses (:func:`score_poses_with_starts`); ``starts[k]`` is pose ``k``'s."""

    def __init__(self, roots: np.ndarray | None, stacked: "_AtPose | None" = None) -> None:
        self._roots = roots
        self._stacked = stacked

    def __getitem__(self, k: int) -> RefineStart:
        if self._roots is None:
            raise IndexError("no poses were scored")
        at = self._stacked
        if at is None:
            return RefineStart(self._roots[k], None)
        return RefineStart(at.roots[k], _AtPose(at.res[k], at.roots[k], at.arm[k], at.uv[k], at.safe[k], at.front[k],
                                                tuple(part[k] for part in at.foot), at.targets))


def _scored(data: BackProjection, K: np.ndarray, R: np.ndarray, t: np.ndarray, rms: float) -> float:
    """The score of :func:`score_pose` from the samples' RMS ``rms`` (px): with edge points, their part too."""
    if data.edge_points is None or len(data.edge_points) == 0:
        return rms
    hom = K @ np.column_stack([R[:, 0], R[:, 1], t])
    mapped = [transform_conic(c, hom) for c in data.model_conics]
    dist = np.min(np.abs([sampson_distances(c, data.edge_points) for c in mapped]), axis=0)
    edge_rms = float(np.sqrt(np.mean(np.minimum(dist, EDGE_TRUNCATION_PX) ** 2)))
    return (rms + edge_rms) / 2


def refine_pose(
    data: BackProjection, K: np.ndarray, R: np.ndarray, t: np.ndarray, iterations: int = 20
) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt on the six pose parameters, minimising the sample residuals.

    The rotation is updated multiplicatively (``R <- exp([w]x) R``), the
    translation additively (metres).  The Jacobian is analytic: the
    derivative of an orthogonal distance with respect to the image point is
    the ellipse's outward unit normal at the foot point, chained with the
    pinhole projection.  Stops after ``iterations`` steps, or when a step
    lowers the RMS residual by less than ``1e-5`` px or the sum of squares
    by less than a relative ``1e-9``.  Returns the refined ``(R, t)``; never
    worse than the start.
    """
    return refine_pose_converged(data, K, R, t, iterations)[:2]


def refine_pose_converged(
    data: BackProjection, K: np.ndarray, R: np.ndarray, t: np.ndarray, iterations: int = 20
) -> tuple[np.ndarray, np.ndarray, bool]:
    """:func:`refine_pose`, and whether it converged: stopped on a step that gained less than its
    tolerances (or on finding no step that lowers the residual), not by running out of ``iterations``.

    A converged result is where :func:`refine_pose` would leave it again, to within one such step.
    """
    rot, trans, _, _, converged = _refine(data, np.asarray(K, dtype=float), R, t, iterations, None)
    return rot, trans, converged


def refine_and_score_pose(
    data: BackProjection, K: np.ndarray, R: np.ndarray, t: np.ndarray, iterations: int = 20,
    start: RefineStart | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`refine_pose` and the refined pose's :func:`score_pose`, from the refinement's last residuals.

    The score equals ``score_pose`` of the result to rounding (the same
    residuals, computed for the refinement rather than again).  ``start``:
    the residuals at ``(R, t)`` under ``K`` from :func:`score_poses_with_starts`
    (``starts[k]`` of this pose), not evaluated again.
    """
    camera = np.asarray(K, dtype=float)
    rot, trans, _, res, _ = _refine(data, camera, R, t, iterations, None, start)
    return rot, trans, _scored(data, camera, rot, trans, float(np.sqrt(np.mean(res * res))))


def refine_pose_and_focal(
    data: BackProjection,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    iterations: int = 20,
    focal_range: tuple[float, float] = (0.0, math.inf),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`refine_pose` with the focal length as a seventh unknown: ``(R, t, K)`` refined.

    ``K``: the starting camera matrix (pixels, square pixels and no skew
    assumed: ``fx = fy = f``); the principal point is kept, ``f`` is updated
    multiplicatively (``log f`` is the parameter, so it stays positive)
    and kept within ``focal_range`` (``(f_min, f_max)`` px: a pair that
    hardly constrains ``f``, e.g. concentric circles, would let it drift).
    For verification without calibration, where ``f`` is only a guess.
    Never worse than the start; like :func:`refine_pose` a local method,
    so the start must lie in the right basin (a pose solved at a focal
    length some 10 % off converges; one 15 % off may not).
    """
    camera = np.array(K, dtype=float)
    if not (camera[0, 0] > 0 and camera[0, 0] == camera[1, 1] and camera[0, 1] == 0):
        raise GeometryError(f"refine_pose_and_focal needs fx = fy > 0 and no skew, got K = {camera.tolist()}")
    lo, hi = focal_range
    if not 0 <= lo < hi:
        raise GeometryError(f"focal_range must be (f_min, f_max) px with 0 <= f_min < f_max, got {focal_range}")
    camera = _scaled_focal(camera, 0.0, focal_range)  # a start outside the range starts at its end
    return _refine(data, camera, R, t, iterations, focal_range)[:3]


def _refine(
    data: BackProjection,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    iterations: int,
    focal_range: tuple[float, float] | None,
    start: RefineStart | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """Levenberg-Marquardt of :func:`refine_pose` (with ``focal_range``: ``log f`` a seventh parameter).

    Returns the refined ``R``, ``t``, ``K``, the sample residuals there, and whether it converged
    (see :func:`refine_pose_converged`).  ``start``: the residuals at ``(R, t, K)`` when already known (the
    kernel takes only their roots, where its first evaluation starts the foot points).

    A candidate step's residuals are computed first; its Jacobian only once
    the step is taken and the iteration goes on (not for rejected steps, nor
    for the last, converged one).
    """
    kernel = _switch.active
    if kernel is not None:
        rot, trans, camera, res, _, converged = kernel.refine(
            data.points, data.targets, np.asarray(K, dtype=float), np.asarray(R, dtype=float),
            np.asarray(t, dtype=float).reshape(3), iterations, focal_range, None if start is None else start.roots)
        return rot, trans, camera, res, converged
    focal = focal_range is not None
    rot, trans, camera = np.array(R, dtype=float), np.array(t, dtype=float), K
    if start is None:
        at = _sample_residuals(data, camera, rot, trans)
    else:
        at = start.at if start.at is not None else _sample_residuals(data, camera, rot, trans, start.roots)
    res = at.res
    cost = float(res @ res)
    damping = 1e-3
    for _ in range(iterations):
        jac = _jacobian(at, camera, focal)
        normal = jac.T @ jac
        grad = jac.T @ res
        improved = False
        for _ in range(8):
            lhs = normal + damping * np.diag(np.diag(normal) + 1e-30)
            try:
                delta = -np.linalg.solve(lhs, grad)
            except np.linalg.LinAlgError:
                break
            cand_r, cand_t = _apply(rot, trans, delta[None, :6])
            cand_k = _scaled_focal(camera, delta[6], focal_range) if focal_range is not None else camera
            cand = _sample_residuals(data, cand_k, cand_r[0], cand_t[0], at.roots)
            cand_cost = float(cand.res @ cand.res)
            if cand_cost < cost:
                gain_px = (math.sqrt(cost) - math.sqrt(cand_cost)) / math.sqrt(len(cand.res))
                small = cost - cand_cost < _CONVERGED * cost or gain_px < _CONVERGED_PX
                rot, trans, camera, at, res, cost = cand_r[0], cand_t[0], cand_k, cand, cand.res, cand_cost
                damping = max(damping / 10, 1e-12)
                improved = not small
                break
            damping *= 10
        if not improved or np.abs(delta[:3]).max() < 1e-13:
            return rot, trans, camera, res, True
    return rot, trans, camera, res, False


def _scaled_focal(K: np.ndarray, log_step: float, focal_range: tuple[float, float]) -> np.ndarray:
    """``K`` with ``fx = fy`` multiplied by ``exp(log_step)``, kept within ``focal_range`` (px)."""
    out = K.copy()
    f = K[0, 0] * math.exp(min(max(log_step, -1.0), 1.0))
    out[0, 0] = out[1, 1] = min(max(f, focal_range[0]), focal_range[1])
    return out


class _AtPose(NamedTuple):
    """The sample residuals at one pose, with what their Jacobian needs (see :func:`_sample_residuals`).

    ``res``: distances, px; ``roots``: the foot points' Newton roots;
    ``arm``: ``R X`` (metres); ``uv``: mapped samples, px; ``safe``: their
    depths (1 behind the camera); ``front``: in front of the camera;
    ``foot``: the foot points ``(x, y)`` and the samples ``(lx, ly)`` in
    their target ellipse's axis frame; ``targets``: ``data.targets``.
    """

    res: np.ndarray
    roots: np.ndarray
    arm: np.ndarray
    uv: np.ndarray
    safe: np.ndarray
    front: np.ndarray
    foot: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    targets: np.ndarray


def _sample_residuals(
    data: BackProjection, K: np.ndarray, R: np.ndarray, t: np.ndarray, start: np.ndarray | None = None
) -> _AtPose:
    """Orthogonal distances (pixels) of the samples mapped by ``K [r1, r2, t]``, and the foot points' roots.

    ``R`` (3, 3) and ``t`` (3,) for one pose (arrays ``(n, ...)``), or
    ``(m, 3, 3)`` and ``(m, 3)`` for ``m`` poses at once (``(m, n, ...)``;
    :func:`_jacobian` takes one pose).  ``start``: the roots of a nearby
    pose (see :func:`_foot_points`).  Samples behind the camera, or whose
    distance is not finite, get 1e6.
    """
    cx, cy, c, s, a, b = data.targets.T
    arm = data.points @ np.swapaxes(R[..., :2], -1, -2)  # R X, camera frame, metres
    cam = arm + t[..., None, :]
    depth = cam[..., 2]
    front = depth > 0
    safe = np.where(front, depth, 1.0)
    uv = (cam @ K.T)[..., :2] / safe[..., None]
    du, dv = uv[..., 0] - cx, uv[..., 1] - cy
    lx, ly = du * c + dv * s, dv * c - du * s
    dist, fx, fy, roots = _foot_points(np.abs(lx), np.abs(ly), a, b, start)
    res = np.where(front & np.isfinite(dist), dist, 1e6)
    return _AtPose(res, roots, arm, uv, safe, front, (fx, fy, lx, ly), data.targets)


def _jacobian(at: _AtPose, K: np.ndarray, focal: bool = False) -> np.ndarray:
    """The ``(n, 6)`` (with ``focal``: ``(n, 7)``) Jacobian of :func:`_sample_residuals` at ``at``.

    Columns: rotation increment ``w`` (radians, ``R <- exp([w]x) R``), then
    translation (metres); with ``focal`` a seventh, ``log f`` (``fx = fy =
    f``).  With ``a = R X`` and ``g = n^T d(uv)/dP`` for the foot-point normal
    ``n``, the rows are ``(a x g, g)``; ``d(uv)/d log f = uv - c`` for the
    principal point ``c``.  Rows of samples behind the camera are 0.
    """
    fx, fy, lx, ly = at.foot
    _, _, c, s, a, b = at.targets.T
    arm, uv, safe = at.arm, at.uv, at.safe
    # Outward normal at the foot point, unfolded and rotated back to the image.
    nx, ny = np.copysign(fx / a**2, lx), np.copysign(fy / b**2, ly)
    norm = np.hypot(nx, ny)
    nx, ny = nx / norm, ny / norm
    normal = np.column_stack([nx * c - ny * s, nx * s + ny * c])
    # d(uv)/dP = (K[:2] - uv e_z^T) / z, so g = n^T d(uv)/dP.
    g = (normal @ K[:2]) / safe[:, None]
    g[:, 2] -= np.einsum("ij,ij->i", normal, uv) / safe
    columns = [arm[:, 1] * g[:, 2] - arm[:, 2] * g[:, 1], arm[:, 2] * g[:, 0] - arm[:, 0] * g[:, 2],
               arm[:, 0] * g[:, 1] - arm[:, 1] * g[:, 0], g[:, 0], g[:, 1], g[:, 2]]
    if focal:
        columns.append(np.einsum("ij,ij->i", normal, uv - K[:2, 2]))
    rows = np.column_stack(columns)
    return np.where(at.front[:, None], rows, 0.0)


def _apply(rot: np.ndarray, trans: np.ndarray, deltas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``exp([w]x) R, t + dt`` for each row ``(w, dt)`` of ``deltas`` (Rodrigues' formula)."""
    w = deltas[:, :3]
    angle = np.linalg.norm(w, axis=1)
    safe = np.where(angle > 0, angle, 1.0)
    axis = w / safe[:, None]
    skew = np.zeros((len(w), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    skew -= skew.transpose(0, 2, 1)
    sin, cos = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    step = np.eye(3) + sin * skew + (1 - cos) * skew @ skew
    return step @ rot, trans + deltas[:, 3:]


def _conic_residuals(data: BackProjection, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Orthogonal distances (pixels) of the mapped samples at one pose: :func:`_sample_residuals` of a
    stack of one pose, as :func:`score_poses` computes its stacks."""
    kernel = _switch.active
    if kernel is not None:
        return kernel.residuals(data.points, data.targets, np.asarray(K, dtype=float), np.asarray(R, dtype=float)[None],
                                 np.asarray(t, dtype=float).reshape(1, 3))[0][0]
    return _sample_residuals(data, K, R[None], t[None]).res[0]
