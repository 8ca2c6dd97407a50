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
(principal point fixed), per percent; where the value turns back at ``f``
(an acute angle folding at 0 or 90 degrees) the forward change instead.
A value whose perturbed configuration is no longer solvable (a circle so
thin that its noise makes it no ellipse) has ``sigma = inf``.

The covariances describe the edge points' scatter about each conic, not a
bias common to all of them.  With ``blur_sigma_px`` (the camera blur that
the detector's curvature correction does not know, px) every conic of both
planes is also moved at once by its blur step
(:func:`~..detection.fitting.covariance.blur_bias_step`), both ways: one
more direction of the sum, common to all conics because one blur moves them
all (uniform shrinking of round images changes their depths together; the
ends of thin ellipses move far, and what depends on them says so).

A fitted conic also has a systematic error of its own, which neither its
scatter nor the common blur describes: edges pushed by a neighbouring edge
(a glass's rim and liquid, a few pixels apart), arcs left out near another
conic.  With ``fit_bias_px`` each conic alone is also moved by that much
in each of its ellipse parameters (centre x, y, semi-axes, and the turn
that moves its boundary by as much), both ways.  The two systematic parts
are not added: the larger of the two sums of squares counts (the blur's
where it moves the conics far, a thin ellipse's ends; the conic's own where
the blur moves all conics alike and cancels, as in the relative pose of two
nested circles).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from ..conic import conic_from_coefficients, ellipse_to_matrix, matrix_to_ellipse
from ..detection.fitting.covariance import blur_bias_step
from ..errors import DegenerateConfiguration, GeometryError, InputError
from ..pose._checks import as_camera_matrix, as_positive
from ..pose.backprojection import BackProjection, refine_pose
from ..pose.circle import circle_poses
from ..pose.homography import PlanePose
from .geometry import COINCIDENT_TOLERANCE, INVARIANT_NAMES, FacePairInvariants, face_pair_invariants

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
    when not every conic has a covariance or sensitivities were not asked
    for, inf when a perturbation within the noise makes the configuration
    unsolvable).  ``focal_rate``: first-order change of ``value`` per +1 %
    focal-length error, same unit (NaN when not asked for).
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
        planes: list[_Plane] | None = None,
    ) -> None:
        self.conics = tuple(c / np.linalg.norm(c) for c in conics)
        self.covariances = tuple(covariances)
        self.solve = solve
        self.planes = planes  # the planes of the unperturbed conics under the given K, when already solved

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


def plane_angle(
    first: LabelView, second: LabelView, K: np.ndarray, *, sensitivities: bool = True, blur_sigma_px: float = 0.0,
    fit_bias_px: float = 0.0,
) -> EuclideanMeasurement:
    """Euclidean invariants of the planes of two recognised labels (§V-A).

    ``K``: 3x3 camera matrix, pixels.  Values: ``angle_deg`` between the
    planes, and ``d_c`` (metres), ``theta_n1_deg``, ``theta_n2_deg``,
    ``theta_u_deg`` of the vector joining the label frames' origins
    (``pose.t``); for parallel planes ``theta_u_deg`` is degenerate and
    ``separation`` (metres) is given.  ``sensitivities`` False: sigma and
    focal rate are NaN and the poses are not solved again (a quick look at
    many pairs).  ``blur_sigma_px``: the unknown camera blur, px, whose
    common bias enters the sigmas; ``fit_bias_px``: each conic's own
    systematic error, px (module docstring; 0: none).
    :class:`CalibrationError` for a bad
    ``K``; :class:`InputError` for conics or covariances of the wrong shape
    or not finite, fewer than two conics per label, or a bad ``blur_sigma_px``
    or ``fit_bias_px``.
    """
    k = as_camera_matrix(K)
    blur = _blur(blur_sigma_px)
    floor = _blur(fit_bias_px, "fit_bias_px")
    sides = [_label_side(view, name) for view, name in ((first, "first"), (second, "second"))]
    planes = [_Plane(view.pose.R[:, 2].copy(), view.pose.t.copy()) for view in (first, second)]
    return _measure(sides, k, [(0, 0)], None, None, {(0, 0): planes}, sensitivities, blur, floor)[0]


def circle_pair_solutions(
    conic1: np.ndarray,
    conic2: np.ndarray,
    K: np.ndarray,
    radius1: float = 1.0,
    radius2: float | None = None,
    covariances: Sequence[np.ndarray | None] = (None, None),
    *,
    sensitivities: bool = True,
    blur_sigma_px: float = 0.0,
    fit_bias_px: float = 0.0,
) -> tuple[EuclideanMeasurement, ...]:
    """The four solutions (Table VII) of two circles on two planes (§V-B).

    ``conic1``, ``conic2``: 3x3 image ellipses, undistorted pixels;
    ``K``: 3x3 camera matrix, pixels; ``radius1``, ``radius2``: the circles'
    radii in any one unit (``radius2`` None: equal to ``radius1``); the
    centres and lengths come out in that unit.  ``covariances``: the conics'
    6x6 fitter covariances or None.  ``sensitivities`` False: sigma and
    focal rate NaN, nothing solved again (a quick look-up of many
    pairs).  ``blur_sigma_px``, ``fit_bias_px``: as for :func:`plane_angle`.  Solution ``2 i + j`` takes pose ``i``
    of circle 1 and pose ``j`` of circle 2 (``choice = (i, j)``); pose 0 of
    a circle is the one whose normal has the larger camera-x component.
    ``radius_ratio`` is ``radius1 / d_c``.

    A solution whose two centres coincide (concentric circles) has ``d_c``
    0 and the centre-vector angles and ``radius_ratio`` degenerate.

    Raises :class:`DegenerateConfiguration` for a circle seen edge-on (its
    image not a proper ellipse, its cone not a real elliptic cone) and for
    coincident centres given as one curve twice (the two conics the same
    up to scale); :class:`CalibrationError` for a bad ``K``;
    :class:`InputError` for wrong shapes, non-finite entries or radii that
    are not positive.
    """
    k, sides, r1 = _circle_sides(conic1, conic2, K, radius1, radius2, covariances)
    choices = [(i, j) for i in (0, 1) for j in (0, 1)]
    return tuple(_measure(sides, k, choices, r1, None, None, sensitivities, _blur(blur_sigma_px),
                          _blur(fit_bias_px, "fit_bias_px")))


def parallel_circles(
    conic1: np.ndarray,
    conic2: np.ndarray,
    K: np.ndarray,
    radius1: float = 1.0,
    radius2: float | None = None,
    covariances: Sequence[np.ndarray | None] = (None, None),
    *,
    sensitivities: bool = True,
    blur_sigma_px: float = 0.0,
    fit_bias_px: float = 0.0,
    normals: np.ndarray | None = None,
) -> EuclideanMeasurement:
    """Two circles on parallel planes (§V-B 2, Table IX): the solution whose normals are nearest parallel.

    Arguments as for :func:`circle_pair_solutions`.  ``normals``: (2, 3)
    unit normals of a solution chosen on other conics of the same view (the
    closed form on the conics as fitted, checked against a model); the
    solution measured is then the one whose normals are nearest those.  In a
    view along the glass's axis both circles' two solutions lie close
    together, two of the four combinations are nearly parallel, and the one
    nearest parallel on slightly different conics can be the other.  Values: ``separation``
    (the distance between the planes along their mean normal, in the unit
    of the radii), ``separation_ratio`` (``separation / radius1``),
    ``angle_deg`` (the residual non-parallelism of the chosen solution),
    ``d_c``, ``theta_n1_deg``, ``theta_n2_deg`` and ``radius_ratio``;
    ``theta_u_deg`` is degenerate.  Concentric circles on one plane (a
    ring) give ``separation`` 0 with the centre-vector angles degenerate.
    Same errors as :func:`circle_pair_solutions`.
    """
    k, sides, r1 = _circle_sides(conic1, conic2, K, radius1, radius2, covariances)
    planes = [side.planes or side.solve(side.conics, k) for side in sides]
    choices = [(i, j) for i in (0, 1) for j in (0, 1)]
    if normals is None:
        angles = [face_pair_invariants(planes[0][i].normal, planes[0][i].centre, planes[1][j].normal,
                                       planes[1][j].centre).values["angle_deg"] for i, j in choices]
        choice = choices[int(np.argmin(angles))]
    else:
        given = np.asarray(normals, dtype=float).reshape(2, 3)
        choice = max(choices, key=lambda c: abs(float(planes[0][c[0]].normal @ given[0]))
                     + abs(float(planes[1][c[1]].normal @ given[1])))
    return _measure(sides, k, [choice], r1, True, None, sensitivities, _blur(blur_sigma_px),
                    _blur(fit_bias_px, "fit_bias_px"))[0]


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
    checked: dict[str, float] = {}
    for name, tol in tolerances.items():
        if name not in INVARIANT_NAMES:
            raise InputError(f"unknown invariant {name!r} in tolerances; known: {', '.join(INVARIANT_NAMES)}")
        try:
            checked[name] = float(tol)
        except (TypeError, ValueError):
            checked[name] = math.nan
        if not (math.isfinite(checked[name]) and checked[name] > 0):
            raise InputError(f"tolerance of {name} must be a positive number, got {tol!r}")
    best, best_cost = None, math.inf
    for index, solution in enumerate(solutions):
        cost, compared = 0.0, 0
        for name, tol in checked.items():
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
    if not (np.all(np.isfinite(view.pose.R)) and np.all(np.isfinite(view.pose.t))):
        raise InputError(f"the {which} label's pose has NaN or infinite entries: t = {view.pose.t.tolist()}")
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
    for c in (c1, c2):
        cone = k.T @ c @ k
        cone /= np.linalg.norm(cone)
        if np.linalg.det(cone) < 0:
            cone = -cone
        cones.append(cone)
    if float(np.linalg.norm(cones[0] - cones[1])) < _SAME_CURVE:
        raise DegenerateConfiguration("coincident centres: conic1 and conic2 are the same image curve")
    sides = []
    for n, (conic, radius) in enumerate(((c1, r1), (c2, r2))):
        name = f"circle {n + 1}"
        sides.append(_Side([conic], [covs[n]], _circle_solver(radius, name), _circle_planes(conic, k, radius, name)))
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


# --- propagation ----------------------------------------------------------------------------------------


def _measure(
    sides: list[_Side],
    k: np.ndarray,
    choices: list[tuple[int, int]],
    radius: float | None,
    parallel: bool | None,
    reported: Mapping[tuple[int, int], list[_Plane]] | None = None,
    sensitivities: bool = True,
    blur_sigma_px: float = 0.0,
    fit_bias_px: float = 0.0,
) -> list[EuclideanMeasurement]:
    """Measurements of ``choices`` (pose index per side) with sigma and focal rate (module docstring).

    ``radius``: the first circle's radius (None for labels); ``parallel``:
    as for :func:`~.geometry.face_pair_invariants`.  ``reported``: per
    choice the planes whose invariants to report instead of the solved ones
    (a label's recognised pose); the sensitivities are those of the solved
    ones.  ``sensitivities`` False: sigma and focal rate NaN, nothing
    solved again.  ``blur_sigma_px`` > 0: also every conic moved by its
    blur step at once, both ways; ``fit_bias_px`` > 0: also each conic alone
    moved by its own bias steps (:func:`_own_bias_steps`); of these two
    systematic parts the larger sum of squares counts (module docstring).
    All perturbed configurations are evaluated at once
    (:func:`_invariant_rows`).
    """
    out = []
    if not sensitivities:
        for ch in choices:
            planes = (reported or {}).get(ch) or [(sides[s].planes or sides[s].solve(sides[s].conics, k))[ch[s]]
                                                  for s in (0, 1)]
            inv = face_pair_invariants(planes[0].normal, planes[0].centre, planes[1].normal, planes[1].centre,
                                       radius=radius, parallel=parallel)
            values = {name: Measured(float(inv.values[name]), math.nan, math.nan)
                      for name in INVARIANT_NAMES if name in inv.values}
            out.append(_measurement(values, inv, planes, ch))
        return out
    base_planes = [side.planes or side.solve(side.conics, k) for side in sides]
    # Trials: the unperturbed solution, the focal pair, then each conic moved along each direction.
    trials: list[list[list[_Plane] | None]] = [list(base_planes)]
    for sign in (1.0, -1.0):
        camera = _scaled_focal(k, 1.0 + sign * FOCAL_STEP)
        trials.append([_solved(side, side.conics, camera, base_planes[s]) for s, side in enumerate(sides)])
    have_sigma = all(cov is not None for side in sides for cov in side.covariances)
    # Trials 3.. in three groups: the scatter, the common blur, each conic's own bias (end indices).
    ends = [len(trials)] * 3
    if have_sigma:
        for s, side in enumerate(sides):
            for index, step in side.directions():
                trials += _one_conic_moved(side, s, index, step, base_planes, k)
        ends = [len(trials)] * 3
        if blur_sigma_px > 0:
            steps = [[_blur_step(c, blur_sigma_px) for c in side.conics] for side in sides]
            for sign in (1.0, -1.0):
                trials.append([_solved(side, tuple(c + sign * SIGMA_STEP * d for c, d in zip(side.conics, steps[s])),
                                       k, base_planes[s]) for s, side in enumerate(sides)])
        ends[1] = ends[2] = len(trials)
        if fit_bias_px > 0:
            for s, side in enumerate(sides):
                for index, conic in enumerate(side.conics):
                    for step in _own_bias_steps(conic, fit_bias_px):
                        trials += _one_conic_moved(side, s, index, step, base_planes, k)
        ends[2] = len(trials)
    for ch in choices:
        planes = (reported or {}).get(ch, [base_planes[0][ch[0]], base_planes[1][ch[1]]])
        inv = face_pair_invariants(planes[0].normal, planes[0].centre, planes[1].normal, planes[1].centre,
                                   radius=radius, parallel=parallel)
        rows = _invariant_rows(
            [None if t[0] is None or t[1] is None else (t[0][ch[0]], t[1][ch[1]]) for t in trials],
            radius, inv.parallel)
        values = {}
        for name in INVARIANT_NAMES:
            if name not in inv.values:
                continue
            row = rows.get(name)
            if row is None:  # the solved configuration lacks it where the reported one has it
                sigma, rate = math.inf, math.inf
            else:
                rate = _focal_rate(float(row[0]), float(row[1]), float(row[2]))
                sums = [float(c @ c) for c in (row[a:b] - row[0] for a, b in zip((3, *ends[:2]), ends))]
                sigma = math.sqrt((sums[0] + max(sums[1], sums[2])) / (2 * SIGMA_STEP**2)) if have_sigma else math.nan
                if have_sigma and math.isnan(sigma):
                    sigma = math.inf
            values[name] = Measured(float(inv.values[name]), sigma, rate)
        out.append(_measurement(values, inv, planes, ch))
    return out


def _blur(value: float, name: str = "blur_sigma_px") -> float:
    try:
        blur = float(value)
    except (TypeError, ValueError):
        blur = math.nan
    if not (math.isfinite(blur) and blur >= 0):
        raise InputError(f"{name} must be a finite number >= 0 px, got {value!r}")
    return blur


def _one_conic_moved(side: _Side, s: int, index: int, step: np.ndarray, base_planes: list[list[_Plane]],
                     k: np.ndarray) -> list[list[list[_Plane] | None]]:
    """The two trials (``+step``, ``-step``, times :data:`SIGMA_STEP`) of conic ``index`` of side ``s`` alone."""
    out: list[list[list[_Plane] | None]] = []
    for sign in (1.0, -1.0):
        moved = list(side.conics)
        moved[index] = side.conics[index] + sign * SIGMA_STEP * step
        trial: list[list[_Plane] | None] = list(base_planes)
        trial[s] = _solved(side, tuple(moved), k, base_planes[s])
        out.append(trial)
    return out


def _own_bias_steps(conic: np.ndarray, bias_px: float) -> list[np.ndarray]:
    """The 3x3 steps of ``conic`` (unit Frobenius) that move its centre x, centre y, semi-major and semi-minor
    axes by ``bias_px`` each, and turn it by the angle that moves its boundary by ``bias_px`` at most (a round
    one turned moves little); none for a conic that is no real ellipse."""
    try:
        ell = matrix_to_ellipse(conic)
    except GeometryError:
        return []
    turn = bias_px / max(ell.a - ell.b, bias_px)
    out = []
    for moved in (replace(ell, cx=ell.cx + bias_px), replace(ell, cy=ell.cy + bias_px),
                  replace(ell, a=ell.a + bias_px), replace(ell, b=ell.b + bias_px),
                  replace(ell, theta=ell.theta + turn)):
        mat = ellipse_to_matrix(moved)
        mat = mat / np.linalg.norm(mat)
        out.append((mat if float(np.sum(mat * conic)) >= 0 else -mat) - conic)
    return out


def _blur_step(conic: np.ndarray, blur_sigma_px: float) -> np.ndarray:
    """The 3x3 matrix step of ``conic`` (unit Frobenius) that the unknown blur makes; zero for no real ellipse."""
    try:
        return conic_from_coefficients(*blur_bias_step(conic, blur_sigma_px))
    except GeometryError:
        return np.zeros((3, 3))


def _measurement(
    values: dict[str, Measured], inv: FacePairInvariants, planes: list[_Plane], choice: tuple[int, int]
) -> EuclideanMeasurement:
    return EuclideanMeasurement(values, dict(inv.degenerate), np.stack([p.normal for p in planes]),
                                np.stack([p.centre for p in planes]), choice, inv.parallel)


def _focal_rate(base: float, longer: float, shorter: float) -> float:
    """Change per +1 % focal length from the values at ``f``, ``f (1 + FOCAL_STEP)``, ``f (1 - FOCAL_STEP)``.

    The central difference; where the value turns back at ``f`` (both
    changes of one sign: an acute angle folding at 0 or 90 degrees) the
    forward change, whose size is what a longer focal length does there.
    """
    if not (math.isfinite(longer) and math.isfinite(shorter)):
        return math.inf
    up, down = longer - base, shorter - base
    per_step = up if up * down > 0 else (longer - shorter) / 2
    return per_step / (FOCAL_STEP * 100.0)


def _solved(side: _Side, conics: tuple[np.ndarray, ...], camera: np.ndarray, base: list[_Plane]) -> list[_Plane] | None:
    """The side's planes from perturbed ``conics`` or ``camera``, in the order of ``base``; None if unsolvable."""
    try:
        return _matched(side.solve(conics, camera), base)
    except GeometryError:
        return None


def _matched(found: list[_Plane], base: list[_Plane]) -> list[_Plane]:
    """``found`` (two circle planes, or one label plane) in the order of ``base``, by nearest normals."""
    if len(found) == 2:
        keep = float(found[0].normal @ base[0].normal + found[1].normal @ base[1].normal)
        swap = float(found[0].normal @ base[1].normal + found[1].normal @ base[0].normal)
        if swap > keep:
            return [found[1], found[0]]
    return found


def _invariant_rows(
    pairs: Sequence[tuple[_Plane, _Plane] | None], radius: float | None, parallel: bool
) -> dict[str, np.ndarray]:
    """:func:`~.geometry.face_pair_invariants` of many plane pairs at once: name to one value per pair.

    The same definitions, vectorised (a value that is degenerate for a pair,
    or a pair that is None, is NaN); names that ``parallel`` or a missing
    ``radius`` leave undefined are absent.
    """
    nan = np.full(3, math.nan)
    n1 = _unit_rows(np.array([nan if p is None else p[0].normal for p in pairs]))
    n2 = _unit_rows(np.array([nan if p is None else p[1].normal for p in pairs]))
    c1 = np.array([nan if p is None else p[0].centre for p in pairs])
    c2 = np.array([nan if p is None else p[1].centre for p in pairs])
    u = c2 - c1
    d_c = np.linalg.norm(u, axis=1)
    scale = np.maximum(np.maximum(np.linalg.norm(c1, axis=1), np.linalg.norm(c2, axis=1)), radius or 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        apart = np.where(d_c > COINCIDENT_TOLERANCE * np.maximum(scale, 1e-300), d_c, math.nan)
        rows = {"angle_deg": _line_angles(n1, n2), "d_c": d_c,
                "theta_n1_deg": _line_angles(u, n1) + 0 * apart, "theta_n2_deg": _line_angles(u, n2) + 0 * apart}
        if radius is not None:
            rows["radius_ratio"] = radius / apart
        if parallel:
            dots = np.einsum("ij,ij->i", n1, n2)
            normal = n1 + np.where(dots >= 0, 1.0, -1.0)[:, None] * n2
            separation = np.abs(np.einsum("ij,ij->i", u, normal)) / np.linalg.norm(normal, axis=1)
            rows["separation"] = separation
            if radius is not None:
                rows["separation_ratio"] = separation / radius
        else:
            rows["theta_u_deg"] = _line_angles(u, _cross_rows(n1, n2)) + 0 * apart
    return rows


def _unit_rows(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1)[:, None]


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.column_stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]])


def _line_angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise :func:`~.geometry.line_angle_deg` (acute angle between lines, degrees)."""
    across = np.linalg.norm(_cross_rows(a, b), axis=1)
    along = np.abs(np.einsum("ij,ij->i", a, b))
    return np.degrees(np.arctan2(across, along))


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
