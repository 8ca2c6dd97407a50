"""Euclidean invariants of two planes measured in one calibrated view (Forsyth et al. §V).

From the image conics on two planes and the camera matrix ``K`` (pixels),
each plane's pose gives its unit normal and a centre in the camera frame,
and :func:`~.geometry.face_pair_invariants` turns the two into the
invariants of :data:`~.geometry.INVARIANT_NAMES`:

- :func:`plane_angle`: two recognised labels (§V-A); their poses come from
  the conic-pair solver, the centres are the label frames' origins (metres).
- :func:`circle_pair_solutions`: one circle on each plane (§V-B); each
  circle's plane has two poses (Appendix A, :func:`~..pose.circle.circle_poses`),
  so there are four solutions (Table VII), returned in a fixed order.
- :func:`parallel_circles`: circles on parallel planes (§V-B 2, Table IX):
  the one solution of the four whose normals are nearest parallel, with the
  planes' separation.
- :func:`choose_solution`: the solution consistent with an object model.

Every value is a :class:`Measured`: the value, its first-order standard
deviation propagated from the image conics' covariances, and its first-order
change per +1 % error of the focal length (the paper's demand that a
descriptor be "first-order insensitive to calibration errors").

Sensitivities are numerical.  The conic covariance (6x6, of the
coefficients ``(a, b, c, d, e, f)`` of the unit-Frobenius-norm matrix, as
the conic fitter reports it) is split into its principal directions
``sqrt(s_k) u_k``; each conic is moved by :data:`SIGMA_STEP` times each
direction both ways and the poses solved again: for a label by
re-refining its pose from the recognised one (:func:`~..pose.backprojection.refine_pose`,
the linearisation of the pose solver about its solution), for a circle in
closed form.  ``sigma^2`` is the sum over directions of the mean squared
change of a value divided by the step squared: ``J C J^T`` where the value
is differentiable, and still the spread where an acute angle folds at 0 or
90 degrees (there a central difference would wrongly give zero).
``focal_rate`` is the central difference over ``f (1 +/- FOCAL_STEP)``
(principal point fixed), per percent.  A value whose perturbed configuration
is no longer solvable (a circle so thin that its noise makes it no ellipse)
has ``sigma = inf``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..conic import conic_from_coefficients
from ..errors import DegenerateConfiguration, GeometryError, InputError
from ..pose._checks import as_camera_matrix, as_positive
from ..pose.backprojection import BackProjection, refine_pose
from ..pose.circle import circle_poses
from ..pose.homography import PlanePose
from .geometry import INVARIANT_NAMES, FacePairInvariants, face_pair_invariants

__all__ = [
    "SIGMA_STEP",
    "FOCAL_STEP",
    "DEFAULT_TOLERANCES",
    "Measured",
    "EuclideanMeasurement",
    "LabelView",
    "plane_angle",
    "circle_pair_solutions",
    "parallel_circles",
    "choose_solution",
    "allowed_deviation",
]

#: Perturbation of a conic along each principal direction of its covariance, in standard deviations.
SIGMA_STEP = 0.5
#: Relative focal-length change of the focal-rate central difference (0.01 = 1 %).
FOCAL_STEP = 0.01
#: Tolerances of :func:`choose_solution`: ``*_deg`` names in degrees, the others relative (fraction of the model value).
DEFAULT_TOLERANCES: Mapping[str, float] = {"angle_deg": 2.0, "radius_ratio": 0.03}

# The two image conics are one curve when their normalised cones differ by less than this (Frobenius).
_SAME_CURVE = 1e-9
# Covariance eigenvalues below this fraction of the largest are numerically zero (the norm constraint).
_RANK_TOLERANCE = 1e-12
# Refinement steps when re-solving a label's pose near its solution.
_REFINE_ITERATIONS = 20


class Measured(NamedTuple):
    """One measured Euclidean invariant.

    ``value``: degrees for ``*_deg`` names, the centres' length unit for
    ``d_c`` and ``separation`` (metres for labels, the radius's unit for
    circles), dimensionless for ratios.  ``sigma``: first-order standard
    deviation propagated from the image conics' covariances, same unit (NaN
    when not every conic has a covariance, inf when a perturbation within
    the noise makes the configuration unsolvable).  ``focal_rate``:
    first-order change of ``value`` per +1 % focal-length error, same unit.
    """

    value: float
    sigma: float
    focal_rate: float


@dataclass(frozen=True)
class EuclideanMeasurement:
    """One solution of one image configuration of two planes.

    ``values``: invariant name (of :data:`~.geometry.INVARIANT_NAMES`) to
    :class:`Measured`; ``degenerate``: name to the reason it has no value
    (never a number); ``normals``: (2, 3) unit plane normals in the camera
    optical frame, pointing away from the camera for circles, the pose's Z
    axis for labels; ``centres``: (2, 3) the centres in the camera frame
    (metres for labels, the radius's unit for circles); ``choice``: which of
    each plane's pose solutions (0 or 1; labels always ``(0, 0)``);
    ``parallel``: whether the planes were taken as parallel.
    """

    values: Mapping[str, Measured]
    degenerate: Mapping[str, str]
    normals: np.ndarray
    centres: np.ndarray
    choice: tuple[int, int]
    parallel: bool = False

    def value(self, name: str) -> float | None:
        """The value of ``name``, or None when it is degenerate or not defined here."""
        item = self.values.get(name)
        return None if item is None else item.value


@dataclass(frozen=True)
class LabelView:
    """A label recognised in the image: its pose and the conics it was matched with.

    ``pose``: the recognised pose (model plane frame to camera frame,
    metres); ``image_conics``: the matched image conics (3x3, undistorted
    pixels), in the order of ``model_conics``: 3x3 matrices in metres in the
    label's plane frame; ``covariances``: per image conic its 6x6 fitter
    covariance or None (an empty tuple: none).
    """

    pose: PlanePose
    image_conics: tuple[np.ndarray, ...]
    model_conics: tuple[np.ndarray, ...]
    covariances: tuple[np.ndarray | None, ...] = field(default=())


class _Plane(NamedTuple):
    """A plane's unit normal and centre in the camera frame."""

    normal: np.ndarray
    centre: np.ndarray


class _Side:
    """The conics on one plane and how to solve that plane's poses from them."""

    def __init__(
        self,
        conics: Sequence[np.ndarray],
        covariances: Sequence[np.ndarray | None],
        solve: Callable[[tuple[np.ndarray, ...], np.ndarray], list[_Plane]],
    ) -> None:
        self.conics = tuple(c / np.linalg.norm(c) for c in conics)
        self.covariances = tuple(covariances)
        self.solve = solve

    def directions(self) -> list[tuple[int, np.ndarray]]:
        """``(conic index, 3x3 matrix step)`` for each principal direction of each covariance."""
        out = []
        for index, cov in enumerate(self.covariances):
            if cov is None:
                continue
            vals, vecs = np.linalg.eigh((cov + cov.T) / 2)
            top = float(vals[-1])
            for val, vec in zip(vals, vecs.T):
                if top > 0 and val > _RANK_TOLERANCE * top:
                    out.append((index, conic_from_coefficients(*(math.sqrt(val) * vec))))
        return out


def plane_angle(first: LabelView, second: LabelView, K: np.ndarray) -> EuclideanMeasurement:
    """Euclidean invariants of the planes of two recognised labels (§V-A).

    ``K``: 3x3 camera matrix, pixels.  Values: ``angle_deg`` between the
    planes, and ``d_c`` (metres), ``theta_n1_deg``, ``theta_n2_deg``,
    ``theta_u_deg`` of the vector joining the label frames' origins
    (``pose.t``); for parallel planes ``theta_u_deg`` is degenerate and
    ``separation`` (metres) is given.  :class:`CalibrationError` for a bad
    ``K``; :class:`InputError` for conics or covariances of the wrong shape
    or not finite, or fewer than two conics per label.
    """
    k = as_camera_matrix(K)
    sides = [_label_side(view, name) for view, name in ((first, "first"), (second, "second"))]
    planes = [_Plane(view.pose.R[:, 2].copy(), view.pose.t.copy()) for view in (first, second)]
    base = face_pair_invariants(planes[0].normal, planes[0].centre, planes[1].normal, planes[1].centre)
    return _measure(sides, k, [(0, 0)], lambda a, b, parallel: face_pair_invariants(
        a.normal, a.centre, b.normal, b.centre, parallel=parallel), {(0, 0): (base, planes)})[0]


def circle_pair_solutions(
    conic1: np.ndarray,
    conic2: np.ndarray,
    K: np.ndarray,
    radius1: float = 1.0,
    radius2: float | None = None,
    covariances: Sequence[np.ndarray | None] = (None, None),
) -> tuple[EuclideanMeasurement, ...]:
    """The four solutions (Table VII) of two circles on two planes (§V-B).

    ``conic1``, ``conic2``: 3x3 image ellipses, undistorted pixels;
    ``K``: 3x3 camera matrix, pixels; ``radius1``, ``radius2``: the circles'
    radii in any one unit (``radius2`` None: equal to ``radius1``); the
    centres and lengths come out in that unit.  ``covariances``: the conics'
    6x6 fitter covariances or None.  Solution ``2 i + j`` takes pose ``i``
    of circle 1 and pose ``j`` of circle 2 (``choice = (i, j)``); pose 0 of
    a circle is the one whose normal has the larger camera-x component.
    ``radius_ratio`` is ``radius1 / d_c``.

    Raises :class:`DegenerateConfiguration` for a circle seen edge-on (its
    image not a proper ellipse, its cone not a real elliptic cone) and for
    coincident centres (both conics one curve, or the centres coinciding in
    every solution); :class:`CalibrationError` for a bad ``K``;
    :class:`InputError` for wrong shapes, non-finite entries or radii that
    are not positive.
    """
    k, sides, r1 = _circle_sides(conic1, conic2, K, radius1, radius2, covariances)
    choices = [(i, j) for i in (0, 1) for j in (0, 1)]
    found = _measure(sides, k, choices, _circle_combiner(r1, None))
    if all(m.value("d_c") == 0.0 or "d_c" in m.degenerate for m in found):
        raise DegenerateConfiguration("coincident centres: the two circles' centres coincide in every solution")
    return tuple(found)


def parallel_circles(
    conic1: np.ndarray,
    conic2: np.ndarray,
    K: np.ndarray,
    radius1: float = 1.0,
    radius2: float | None = None,
    covariances: Sequence[np.ndarray | None] = (None, None),
) -> EuclideanMeasurement:
    """Two circles on parallel planes (§V-B 2, Table IX): the solution whose normals are nearest parallel.

    Arguments as for :func:`circle_pair_solutions`.  Values: ``separation``
    (the distance between the planes along their mean normal, in the unit
    of the radii), ``separation_ratio`` (``separation / radius1``),
    ``angle_deg`` (the residual non-parallelism of the chosen solution),
    ``d_c``, ``theta_n1_deg``, ``theta_n2_deg`` and ``radius_ratio``;
    ``theta_u_deg`` is degenerate.  Same errors as
    :func:`circle_pair_solutions`.
    """
    k, sides, r1 = _circle_sides(conic1, conic2, K, radius1, radius2, covariances)
    planes = [side.solve(side.conics, k) for side in sides]
    choices = [(i, j) for i in (0, 1) for j in (0, 1)]
    angles = [face_pair_invariants(planes[0][i].normal, planes[0][i].centre, planes[1][j].normal,
                                   planes[1][j].centre).values["angle_deg"] for i, j in choices]
    choice = choices[int(np.argmin(angles))]
    found = _measure(sides, k, [choice], _circle_combiner(r1, True))[0]
    if found.value("d_c") == 0.0:
        raise DegenerateConfiguration("coincident centres: the two circles' centres coincide")
    return found


def allowed_deviation(name: str, tolerance: float, model_value: float) -> float:
    """The deviation from ``model_value`` that ``tolerance`` allows for invariant ``name``.

    ``*_deg`` names: ``tolerance`` degrees; the others (lengths, ratios):
    ``tolerance`` as a fraction of ``|model_value|``.
    """
    return tolerance if name.endswith("_deg") else tolerance * abs(model_value)


def choose_solution(
    solutions: Sequence[EuclideanMeasurement],
    model: FacePairInvariants,
    tolerances: Mapping[str, float] = DEFAULT_TOLERANCES,
) -> int | None:
    """Index of the solution consistent with ``model`` (Table VII: one of the four is), or None.

    ``tolerances``: invariant name to its tolerance (see
    :func:`allowed_deviation`); a solution is consistent when every named
    invariant that both it and the model define is within its allowed
    deviation, and at least one is compared.  Of the consistent ones the
    one with the smallest sum of squared deviations (in allowed deviations)
    is chosen.  :class:`InputError` for an unknown name or a tolerance that
    is not positive.
    """
    for name, tol in tolerances.items():
        if name not in INVARIANT_NAMES:
            raise InputError(f"unknown invariant {name!r} in tolerances; known: {', '.join(INVARIANT_NAMES)}")
        if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
            raise InputError(f"tolerance of {name} must be a positive number, got {tol!r}")
    best, best_cost = None, math.inf
    for index, solution in enumerate(solutions):
        cost, compared = 0.0, 0
        for name, tol in tolerances.items():
            expected, measured = model.values.get(name), solution.values.get(name)
            if expected is None or measured is None:
                continue
            allowed = allowed_deviation(name, tol, expected)
            excess = abs(measured.value - expected) / allowed if allowed > 0 else math.inf
            if not excess <= 1.0:
                break
            cost += excess * excess
            compared += 1
        else:
            if compared and cost < best_cost:
                best, best_cost = index, cost
    return best


# --- the sides ------------------------------------------------------------------------------------------


def _label_side(view: LabelView, which: str) -> _Side:
    if not isinstance(view, LabelView):
        raise InputError(f"the {which} label must be a LabelView, got {type(view).__name__}")
    if not isinstance(view.pose, PlanePose):
        raise InputError(f"the {which} label's pose must be a PlanePose, got {type(view.pose).__name__}")
    images = [_conic(c, f"{which} label image conic {n}") for n, c in enumerate(view.image_conics)]
    models = [_conic(c, f"{which} label model conic {n}") for n, c in enumerate(view.model_conics)]
    if len(images) < 2 or len(images) != len(models):
        raise InputError(f"the {which} label needs two or more image conics matching its model conics, "
                         f"got {len(images)} image and {len(models)} model conics")
    covs = _covariances(view.covariances or (None,) * len(images), len(images), f"{which} label")
    start_r, start_t = view.pose.R, view.pose.t

    def solve(conics: tuple[np.ndarray, ...], k: np.ndarray) -> list[_Plane]:
        data = BackProjection.build(models, conics)
        rot, trans = refine_pose(data, k, start_r, start_t, _REFINE_ITERATIONS)
        return [_Plane(rot[:, 2].copy(), np.asarray(trans, float).copy())]

    return _Side(images, covs, solve)


def _circle_sides(
    conic1: np.ndarray,
    conic2: np.ndarray,
    K: np.ndarray,
    radius1: float,
    radius2: float | None,
    covariances: Sequence[np.ndarray | None],
) -> tuple[np.ndarray, list[_Side], float]:
    c1, c2 = _conic(conic1, "conic1"), _conic(conic2, "conic2")
    k = as_camera_matrix(K)
    r1 = as_positive(radius1, "radius1")
    r2 = r1 if radius2 is None else as_positive(radius2, "radius2")
    covs = _covariances(covariances, 2, "circle pair")
    cones = []
    for n, c in enumerate((c1, c2)):
        cone = k.T @ c @ k
        cone /= np.linalg.norm(cone)
        if np.linalg.det(cone) < 0:
            cone = -cone
        cones.append(cone)
    if float(np.linalg.norm(cones[0] - cones[1])) < _SAME_CURVE:
        raise DegenerateConfiguration("coincident centres: conic1 and conic2 are the same image curve")
    sides = []
    for n, (conic, radius) in enumerate(((c1, r1), (c2, r2))):
        _circle_planes(conic, k, radius, f"circle {n + 1}")  # rejects an edge-on circle now, with its name
        sides.append(_Side([conic], [covs[n]], _circle_solver(radius, f"circle {n + 1}")))
    return k, sides, r1


def _circle_solver(radius: float, name: str) -> Callable[[tuple[np.ndarray, ...], np.ndarray], list[_Plane]]:
    def solve(conics: tuple[np.ndarray, ...], k: np.ndarray) -> list[_Plane]:
        return _circle_planes(conics[0], k, radius, name)

    return solve


def _circle_planes(conic: np.ndarray, k: np.ndarray, radius: float, name: str) -> list[_Plane]:
    """Both planes of one circle, the one whose normal has the larger camera x first."""
    try:
        poses = circle_poses(k, conic, radius)
    except GeometryError as err:
        raise DegenerateConfiguration(f"{name} is seen edge-on or is no proper ellipse: {err}") from None
    planes = [_Plane(p.R[:, 2].copy(), p.t.copy()) for p in poses]
    diff = planes[0].normal - planes[1].normal
    if diff[0] < 0 or (diff[0] == 0 and diff[1] < 0):
        planes.reverse()
    return planes


def _circle_combiner(
    radius1: float, parallel: bool | None
) -> Callable[[_Plane, _Plane, bool | None], FacePairInvariants]:
    def combine(a: _Plane, b: _Plane, fixed: bool | None) -> FacePairInvariants:
        return face_pair_invariants(a.normal, a.centre, b.normal, b.centre, radius=radius1,
                                    parallel=parallel if fixed is None else fixed)

    return combine


# --- propagation ----------------------------------------------------------------------------------------


def _measure(
    sides: list[_Side],
    k: np.ndarray,
    choices: list[tuple[int, int]],
    combine: Callable[[_Plane, _Plane, bool | None], FacePairInvariants],
    reported: Mapping[tuple[int, int], tuple[FacePairInvariants, list[_Plane]]] | None = None,
) -> list[EuclideanMeasurement]:
    """Measurements of ``choices`` (pose index per side) with sigma and focal rate (module docstring).

    ``reported``: per choice the invariants and planes to report instead of
    the solved ones (a label's recognised pose); the sensitivities are those
    of the solved ones.
    """
    base_planes = [side.solve(side.conics, k) for side in sides]
    base = {ch: combine(base_planes[0][ch[0]], base_planes[1][ch[1]], None) for ch in choices}
    shown = {ch: (reported or {}).get(ch, (base[ch], [base_planes[0][ch[0]], base_planes[1][ch[1]]]))
             for ch in choices}
    squares = {ch: dict.fromkeys(shown[ch][0].values, 0.0) for ch in choices}

    def evaluate(planes: list[list[_Plane] | None]) -> dict[tuple[int, int], FacePairInvariants | None]:
        out = {}
        for ch in choices:
            a, b = planes[0], planes[1]
            out[ch] = None if a is None or b is None else combine(a[ch[0]], b[ch[1]], base[ch].parallel)
        return out

    def solved(s: int, conics: tuple[np.ndarray, ...], camera: np.ndarray) -> list[_Plane] | None:
        try:
            return _matched(sides[s].solve(conics, camera), base_planes[s])
        except GeometryError:
            return None

    have_sigma = all(cov is not None for side in sides for cov in side.covariances)
    if have_sigma:
        for s, side in enumerate(sides):
            for index, step in side.directions():
                for sign in (1.0, -1.0):
                    moved = list(side.conics)
                    moved[index] = side.conics[index] + sign * SIGMA_STEP * step
                    trial: list[list[_Plane] | None] = list(base_planes)
                    trial[s] = solved(s, tuple(moved), k)
                    for ch, inv in evaluate(trial).items():
                        for name in squares[ch]:
                            change = _change(inv, base[ch], name)
                            squares[ch][name] += change * change / (2 * SIGMA_STEP**2)
    rates: dict[tuple[int, int], dict[str, float]] = {}
    focal = []
    for sign in (1.0, -1.0):
        camera = _scaled_focal(k, 1.0 + sign * FOCAL_STEP)
        focal.append(evaluate([solved(s, side.conics, camera) for s, side in enumerate(sides)]))
    for ch in choices:
        rates[ch] = {name: _rate(focal[0][ch], focal[1][ch], name) for name in squares[ch]}
    out = []
    for ch in choices:
        inv, planes = shown[ch]
        values = {name: Measured(float(inv.values[name]),
                                 math.sqrt(squares[ch][name]) if have_sigma else math.nan,
                                 rates[ch][name])
                  for name in INVARIANT_NAMES if name in inv.values}
        out.append(EuclideanMeasurement(
            values, dict(inv.degenerate), np.stack([p.normal for p in planes]),
            np.stack([p.centre for p in planes]), ch, inv.parallel))
    return out


def _matched(found: list[_Plane], base: list[_Plane]) -> list[_Plane]:
    """``found`` (two circle planes, or one label plane) in the order of ``base``, by nearest normals."""
    if len(found) == 2:
        keep = float(found[0].normal @ base[0].normal + found[1].normal @ base[1].normal)
        swap = float(found[0].normal @ base[1].normal + found[1].normal @ base[0].normal)
        if swap > keep:
            return [found[1], found[0]]
    return found


def _change(inv: FacePairInvariants | None, base: FacePairInvariants, name: str) -> float:
    if inv is None or name not in inv.values or name not in base.values:
        return math.inf
    return float(inv.values[name]) - float(base.values[name])


def _rate(plus: FacePairInvariants | None, minus: FacePairInvariants | None, name: str) -> float:
    """Central difference per +1 % focal length."""
    if plus is None or minus is None or name not in plus.values or name not in minus.values:
        return math.inf
    return (float(plus.values[name]) - float(minus.values[name])) / (2 * FOCAL_STEP * 100.0)


def _scaled_focal(k: np.ndarray, factor: float) -> np.ndarray:
    """``K`` with its focal lengths (and skew) scaled by ``factor``, principal point fixed."""
    out = k.copy()
    out[0, :2] *= factor
    out[1, 1] *= factor
    return out


def _conic(value: object, name: str) -> np.ndarray:
    mat = np.asarray(value, dtype=float) if not isinstance(value, str) else np.array(())
    if mat.shape != (3, 3):
        raise InputError(f"{name} must be a 3x3 conic matrix, got shape {mat.shape}")
    if not np.all(np.isfinite(mat)):
        raise InputError(f"{name} has NaN or infinite entries: {mat.tolist()}")
    norm = float(np.linalg.norm(mat))
    if norm == 0:
        raise InputError(f"{name} is the zero matrix")
    return (mat + mat.T) / 2


def _covariances(values: Sequence[np.ndarray | None], count: int, name: str) -> tuple[np.ndarray | None, ...]:
    items = tuple(values)
    if len(items) != count:
        raise InputError(f"{name}: {count} covariances (6x6 or None) expected, got {len(items)}")
    out: list[np.ndarray | None] = []
    for n, cov in enumerate(items):
        if cov is None:
            out.append(None)
            continue
        mat = np.asarray(cov, dtype=float)
        if mat.shape != (6, 6) or not np.all(np.isfinite(mat)):
            raise InputError(f"{name}: covariance {n} must be a finite 6x6 matrix, got shape {mat.shape}")
        out.append(mat)
    return tuple(out)
