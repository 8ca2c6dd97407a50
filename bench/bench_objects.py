"""Benchmark of 3-D objects: Forsyth et al. §V, Tables VI-IX, rendered and measured.

The renderer's objects of the paper's experiments (:mod:`invariant_recognition.render.catalogue`):
two labelled planes hinged at 0-90 degrees in 15 degree steps (``wedge_00``
.. ``wedge_90``, Table VI), two discs of radius 20 mm on planes at 0, 45 and
90 degrees (``circles_eq_*``, Tables VII-VIII) and a glass, rim and liquid
on parallel planes 38 and 84 mm apart (``glass_upper``, ``glass_lower``,
Table IX).  Each object is seen from the two fixed viewpoints of the tables
(:func:`~invariant_recognition.render.object_views.table_views`) and from
``--views`` random views in which every face is at most 65 degrees slanted
(:func:`~invariant_recognition.render.object_views.random_object_view`; at
0.4-0.8 m, the glasses at 0.2-0.45 m), in
640x480 frames (f = 600 px) over clutter with blur 1 px and noise sigma 2
grey levels, as the recognition bench's scenes.

Measured at shipped defaults (``FrameParams()``, models added at
``DEFAULT_RELATIVE_TOLERANCE``) through the full pipeline a user runs,
:func:`invariant_recognition.frame.process_frame` (plane detections, then
:func:`~invariant_recognition.objects.recognition.recognize_objects`), with
one model base holding the 15 labels of ``MODEL_BASE_15``, the two face
labels the wedges carry and the object models of all twelve objects
(:func:`invariant_recognition.render.object_spec`):

- both-planes recall: the share of wedge views in which both face labels
  are recognised (target >= 95 %), per angle, and wrong labels (a label not
  in the frame, or one twice; target 0); beside it the share in which the
  right object is recognised, and wrong objects;
- Table VI: the angle between the planes of the recognised wedge (from its
  two labels' poses, :func:`~invariant_recognition.objects.euclidean.plane_angle`);
- Tables VII-VIII: the recognised circle object's invariants (Table VIII),
  and for ``circles_eq_90`` view 1 all four solutions of the two image
  ellipses it was recognised from
  (:func:`~invariant_recognition.objects.euclidean.circle_pair_solutions`,
  radius 20 mm known) with the one
  :func:`~invariant_recognition.objects.euclidean.choose_solution` picks
  against the model (Table VII);
- Table IX: the recognised glass's residual angle between the planes and
  their separation (rim 32 mm, liquid 30 mm:
  :func:`~invariant_recognition.objects.euclidean.parallel_circles`).

Printed beside ours are the paper's figures, typed in from its tables as
reference values (its objects and camera were not these; they are what the
paper measured).  "actual" rows are computed from the renderer's geometry.
The honesty of the sigmas: each recognised invariant's error over its
reported first-order sigma (the share within 3 sigma, the median; for a
Gaussian 99.7 % and 0.67).  Summary over every view: the angle between planes, error median and maximum
(targets <= 1 and <= 1.5 degrees) and the distance error (``d_c`` of the
labels and circles, the glass's separation; target <= 1 %).

Cost: the objects stage's time per frame with its conics refined on the
image (shipped: :class:`~invariant_recognition.objects.refined_conics.ObjectConics`)
beside the same stage on the same detections measured from the conics as
fitted (no image), and their difference against the whole frame's time.

Bias or noise: the ``--recheck`` worst views by distance error and by angle
between planes are rendered again (same view, same clutter) noise-free and
with other noise seeds (:data:`RECHECK_SEEDS`), and measured once more from
the exact image conics (the renderer's ground truth) of the conics the
object was found from.  An error that stays without noise and vanishes with
the exact conics is a bias of the fitted conics, not of the geometry; the
spread over the noise seeds is what noise adds.  Run::

    .venv/bin/python bench/bench_objects.py [--views 40] [--seed 1] [--recheck 5] [--json OUT]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

from _common import JsonReport, add_json_option, scene_camera

# The pipeline is single-threaded; OpenBLAS's threads only compete for the cores (set before numpy loads).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from invariant_recognition.conic import matrix_to_ellipse  # noqa: E402
from invariant_recognition.errors import GeometryError  # noqa: E402
from invariant_recognition.frame import FrameParams, FrameResult, process_frame  # noqa: E402
from invariant_recognition.model_file import UNIT_IN_METRES, scale_conic  # noqa: E402
from invariant_recognition.modelbase import DEFAULT_RELATIVE_TOLERANCE, ModelBase, model_from_spec  # noqa: E402
from invariant_recognition.objects.geometry import face_pair_invariants  # noqa: E402
from invariant_recognition.objects.recognition import ObjectDetection, recognize_objects  # noqa: E402
from invariant_recognition.objects.euclidean import (  # noqa: E402
    EuclideanMeasurement,
    choose_solution,
    circle_pair_solutions,
    parallel_circles,
)
from invariant_recognition.pose.backprojection import BackProjection, refine_pose  # noqa: E402
from invariant_recognition.render import (  # noqa: E402
    CIRCLES_EQ_NAMES,
    GLASS_NAMES,
    MODEL_BASE_15,
    WEDGE_NAMES,
    Placement,
    RenderSettings,
    catalogue_item,
    model_specs,
    object_spec,
    render_frame,
)
from invariant_recognition.render.background import ClutterBackground  # noqa: E402
from invariant_recognition.render.cards import RigidObject  # noqa: E402
from invariant_recognition.render.object_views import random_object_view, table_views  # noqa: E402
from invariant_recognition.threads import limit_opencv_threads  # noqa: E402

INTRINSICS = scene_camera()
SETTINGS = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
#: Targets.
BOTH_PLANES_TARGET = 0.95
ANGLE_MEDIAN_TARGET_DEG = 1.0
ANGLE_MAX_TARGET_DEG = 1.5
DISTANCE_TARGET = 0.01
#: Paper's figures (Forsyth et al. 1991), typed in from its tables as reference values.
PAPER_TABLE_VI = {  # object a-g: (view 1, view 2) degrees
    "wedge_00": (0.6, 3.4), "wedge_15": (16.2, 12.8), "wedge_30": (33.2, 28.4), "wedge_45": (47.1, 45.1),
    "wedge_60": (60.3, 61.8), "wedge_75": (78.8, 74.9), "wedge_90": (90.6, 92.1),
}
PAPER_TABLE_VII = (  # object at 90 degrees: solutions 1-4 of angle, d_c, theta_n1, theta_n2, theta_u; the 4th correct
    (80.9, 47.9, 35.8, 45.9, 83.7), (67.9, 48.6, 36.4, 44.1, 83.7), (66.6, 48.5, 45.7, 46.3, 83.9),
    (89.3, 49.3, 46.2, 44.6, 83.9),
)
PAPER_TABLE_VIII = {  # (view 1, view 2) of angle, distance, theta_n1, theta_n2, theta_u (None: not given)
    "circles_eq_90": ((89.3, 49.3, 46.2, 44.6, 83.9), (88.2, 49.7, 46.1, 45.8, 73.3)),
    "circles_eq_45": ((44.1, 64.1, 70.0, 66.0, 79.9), (44.5, 63.8, 67.4, 68.1, 83.4)),
    "circles_eq_00": ((4.6, 72.6, 81.4, 82.0, None), (0.9, 64.9, 87.0, 87.8, None)),
}
PAPER_TABLE_IX = {"glass_upper": (2.5, 38.6), "glass_lower": (2.3, 87.7)}  # angle deg, recovered separation mm
CIRCLE_NAMES = ("angle_deg", "d_c", "theta_n1_deg", "theta_n2_deg", "theta_u_deg")
#: The object models in the base: every object of the tables.
OBJECTS = (*WEDGE_NAMES, *CIRCLES_EQ_NAMES, *GLASS_NAMES)


@dataclass
class ObjectStats:
    """What the views of one object measured."""

    name: str
    views: int = 0
    both: int = 0
    recognised: int = 0
    wrong: int = 0
    wrong_objects: int = 0
    angle_err: list[float] = field(default_factory=list)
    distance_err: list[float] = field(default_factory=list)
    table: list[EuclideanMeasurement | None] = field(default_factory=list)
    table_vii: tuple[EuclideanMeasurement, ...] = ()
    chosen: int | None = None
    face_slant_max: float = 0.0
    z_scores: dict[str, list[float]] = field(default_factory=dict)
    seconds: list[float] = field(default_factory=list)
    objects_s: list[float] = field(default_factory=list)  # the objects stage, conics refined on the image
    fitted_objects_s: list[float] = field(default_factory=list)  # the same stage without the image (as fitted)
    per_view: list[tuple[int, float, float]] = field(default_factory=list)  # (view, angle err deg, distance err)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--views", type=int, default=40, help="random views per object, besides the two table views")
    parser.add_argument("--seed", type=int, default=1, help="seed of the random views, clutter and noise")
    parser.add_argument("--recheck", type=int, default=5,
                        help="the worst views by distance error and by angle between planes (this many of each) are "
                             "rendered again noise-free and with other noise seeds (0: none)")
    add_json_option(parser)
    args = parser.parse_args(argv)
    if args.views < 0:
        parser.error(f"--views must be >= 0, got {args.views}")
    if args.recheck < 0:
        parser.error(f"--recheck must be >= 0, got {args.recheck}")
    return args


#: Distance range of the random views, metres: the glass is a third of a wedge's size.
DISTANCES_M = {"glass": (0.2, 0.45)}


def _views(item: RigidObject, seed: int, number: int, count: int) -> list:
    rng = np.random.default_rng([seed, number])
    distance = DISTANCES_M.get(item.name.split("_")[0], (0.4, 0.8))
    return [*table_views(INTRINSICS, item),
            *(random_object_view(rng, INTRINSICS, item, distance_m=distance) for _ in range(count))]


def _render(item: RigidObject, pose, seed: int, number: int, k: int, settings: RenderSettings = SETTINGS,
            noise_seed: int | None = None):
    """View ``k`` of object ``number``; ``settings`` and ``noise_seed`` (default ``k``) change only the noise."""
    return render_frame(INTRINSICS, [Placement(item, pose)], settings,
                        ClutterBackground(seed=seed * 100003 + number * 1000 + k),
                        seed=k if noise_seed is None else noise_seed, index=k)


def _object(name: str) -> RigidObject:
    item = catalogue_item(name)
    assert isinstance(item, RigidObject)
    return item


def _actual(name: str) -> dict[str, float]:
    """The object's Euclidean invariants from the renderer's geometry (lengths mm)."""
    return dict(_object(name).face_pair_invariants().values)


def _rel(measured: float, actual: float) -> float:
    return abs(measured - actual) / abs(actual)


def _object_found(result: FrameResult, name: str):
    """The frame's detection of object ``name`` (None: not recognised) and how many wrong object labels it has."""
    found = [o for o in result.objects if o.label == name]
    wrong = sum(1 for o in result.objects if o.label != name) + max(len(found) - 1, 0)
    return (found[0] if found else None), wrong


def _measured(obj) -> EuclideanMeasurement | None:
    """The recognised object's invariants as a measurement record (for the tables), or None."""
    if obj is None:
        return None
    return EuclideanMeasurement(dict(obj.invariants), dict(obj.degenerate), np.zeros((2, 3)), np.zeros((2, 3)), (0, 0))


def _observed(name: str, number: int, args: argparse.Namespace, base: ModelBase,
              stats: ObjectStats) -> Iterator[tuple[int, FrameResult, ObjectDetection | None]]:
    """Each view of object ``name``, rendered and processed at the shipped defaults: ``(k, result, object)``.

    Counts the view, its time, the faces' largest slant, the object found (and wrong ones) in ``stats``,
    and keeps the first two views' measurements for the tables.
    """
    item = _object(name)
    for k, pose in enumerate(_views(item, args.seed, number, args.views)):
        frame = _render(item, pose, args.seed, number, k)
        stats.face_slant_max = max(stats.face_slant_max, *(c.pose.slant_deg for c in frame.truth.cards))
        stats.views += 1
        t0 = time.perf_counter()
        result = process_frame(frame.image, INTRINSICS, base, FrameParams())
        stats.seconds.append(time.perf_counter() - t0)
        stats.objects_s.append(result.timings["objects"])
        t0 = time.perf_counter()
        recognize_objects(result.detections, result.conics, None, base, INTRINSICS, FrameParams().objects)
        stats.fitted_objects_s.append(time.perf_counter() - t0)
        obj, wrong = _object_found(result, name)
        stats.wrong_objects += wrong
        stats.recognised += obj is not None
        yield k, result, obj
        if k < 2:
            stats.table.append(_measured(obj))


def _errors(stats: ObjectStats, k: int, obj: ObjectDetection, actual: dict[str, float], angle: float,
            distance: str) -> None:
    """A recognised object's angle error (against ``angle``), the relative error of invariant ``distance``,
    and its errors in sigma units, for view ``k``."""
    stats.angle_err.append(abs(obj.invariants["angle_deg"].value - angle))
    stats.distance_err.append(_rel(obj.invariants[distance].value, actual[distance]))
    stats.per_view.append((k, stats.angle_err[-1], stats.distance_err[-1]))
    _z_scores(stats, obj, actual)


def run_wedge(name: str, number: int, args: argparse.Namespace, base: ModelBase) -> ObjectStats:
    actual = _actual(name)
    stats = ObjectStats(name)
    labels = [face.card.name for face in _object(name).faces]
    for k, result, obj in _observed(name, number, args, base, stats):
        found = [d.label for d in result.detections]
        stats.wrong += sum(1 for f in found if f not in labels) + len(found) - len(set(found))
        stats.both += all(label in found for label in labels)
        if obj is not None:
            _errors(stats, k, obj, actual, actual["angle_deg"], "d_c")
    return stats


def run_circles(name: str, number: int, args: argparse.Namespace, base: ModelBase) -> ObjectStats:
    spec = object_spec(name)
    model = spec.pair_invariants()[(0, 1)]
    tolerances = {n: spec.tolerances[n] for n in ("angle_deg", "radius_ratio")}
    actual = _actual(name)
    radius = _object(name).faces[0].circle_radius_mm
    assert radius is not None  # a circle object's faces give their radii
    stats = ObjectStats(name)
    for k, result, obj in _observed(name, number, args, base, stats):
        stats.wrong += len(result.detections)  # no label is in these frames
        if obj is None:
            continue
        _errors(stats, k, obj, actual, actual["angle_deg"], "d_c")
        if k == 0:
            # Table VII: all four solutions of the two image ellipses the pipeline used.
            first, second = (result.conics[i] for i in obj.conics)
            try:
                stats.table_vii = circle_pair_solutions(first.matrix, second.matrix, INTRINSICS.K, radius1=radius,
                                                        covariances=(first.covariance, second.covariance))
            except GeometryError:
                stats.table_vii = ()
            stats.chosen = choose_solution(stats.table_vii, model, tolerances) if stats.table_vii else None
    return stats


def run_glass(name: str, number: int, args: argparse.Namespace, base: ModelBase) -> ObjectStats:
    actual = _actual(name)
    stats = ObjectStats(name)
    for k, result, obj in _observed(name, number, args, base, stats):
        stats.wrong += len(result.detections)
        if obj is not None:
            _errors(stats, k, obj, actual, 0.0, "separation")  # the faces are parallel
    return stats


#: Noise seeds the worst views are rendered again with, besides noise-free: an error that stays is a bias.
RECHECK_SEEDS = (1001, 1002, 1003)


@dataclass
class Recheck:
    """One of the worst views rendered again: is its error bias or noise, and where does it come from?

    ``errors``: the error (degrees, or relative distance error) at the bench's noise, noise-free and with
    each of :data:`RECHECK_SEEDS` (None: the object not recognised); ``exact``: the same view's object
    measured from the exact image conics of the conics it was recognised from (the renderer's ground truth:
    what the geometry gives without the detector's fit errors); ``fit_px``: the largest difference of centre
    coordinate or semi-axis between those fitted conics and the exact ones, px.
    """

    name: str
    view: int
    what: str
    errors: list[float | None]
    exact: float | None
    fit_px: float | None


def _ellipse_row(conic: np.ndarray) -> np.ndarray:
    e = matrix_to_ellipse(conic)
    return np.array([e.cx, e.cy, e.a, e.b])


def _exact_of(fitted: np.ndarray, frame) -> np.ndarray:
    """The exact image conic (ground truth) nearest in centre and semi-axes to the ``fitted`` one."""
    row = _ellipse_row(fitted)
    exact = [c.image_conic for card in frame.truth.cards for c in card.conics if c.ellipse is not None]
    return min(exact, key=lambda c: float(np.abs(_ellipse_row(c) - row).sum()))


def _exact_measure(name: str, frame, result: FrameResult, obj: ObjectDetection,
                   base: ModelBase) -> tuple[dict[str, float], float] | None:
    """The object's invariants measured from the exact image conics of the conics it was found from, as the
    pipeline measures them (labels: each face's pose refined from its matched conics; circles: the solution
    nearest the recognised one), and the largest fit error of those conics (px)."""
    fit_px = 0.0

    def exact(fitted: np.ndarray) -> np.ndarray:
        nonlocal fit_px
        true = _exact_of(fitted, frame)
        fit_px = max(fit_px, float(np.abs(_ellipse_row(fitted) - _ellipse_row(true)).max()))
        return true

    K = INTRINSICS.K
    try:
        if obj.faces:  # a label object: the faces' poses refined from the exact conics
            normals, centres = [], []
            for face, k in enumerate(obj.faces):
                det = result.detections[k]
                model = base.get(det.model_id)
                factor = UNIT_IN_METRES[model.units]
                poses = (det.pose, *det.pose_alternatives)
                start = min(poses, key=lambda p: float(np.linalg.norm(p.t - obj.face_centres[face])))
                data = BackProjection.build([scale_conic(model.conics[m], factor) for m in det.model_conics],
                                            [exact(result.conics[i].matrix) for i in det.conics])
                rot, trans = refine_pose(data, K, start.R, start.t, 20)
                normals.append(rot[:, 2])
                centres.append(np.asarray(trans, dtype=float) * 1e3)  # mm, as the model
            values = face_pair_invariants(normals[0], centres[0], normals[1], centres[1]).values
        else:  # a circle object: the solution of the exact conics nearest the recognised one
            spec = object_spec(name)
            r1, r2 = (spec.faces[f].circle_radius for f in obj.model_faces)
            first, second = (exact(result.conics[i].matrix) for i in obj.conics)
            if name in GLASS_NAMES:
                solutions: tuple[EuclideanMeasurement, ...] = (
                    parallel_circles(first, second, K, r1, r2, sensitivities=False),)
            else:
                solutions = circle_pair_solutions(first, second, K, r1, r2, sensitivities=False)
            unit = UNIT_IN_METRES[spec.units]
            chosen = min(solutions, key=lambda m: float(np.linalg.norm(m.centres * unit - obj.face_centres)))
            values = {n: m.value for n, m in chosen.values.items()}
    except GeometryError:
        return None
    return dict(values), fit_px


def _view_error(name: str, values: dict[str, float], what: str) -> float:
    actual = _actual(name)
    if what == "angle":
        return abs(values["angle_deg"] - (0.0 if name in GLASS_NAMES else actual["angle_deg"]))
    distance = "separation" if name in GLASS_NAMES else "d_c"
    return _rel(values[distance], actual[distance])


def _recheck(name: str, number: int, view: int, what: str, args: argparse.Namespace, base: ModelBase) -> Recheck:
    """View ``view`` of object ``name`` rendered at the bench's noise, noise-free and with other noise seeds."""
    item = _object(name)
    pose = _views(item, args.seed, number, args.views)[view]
    quiet = RenderSettings(blur_sigma_px=SETTINGS.blur_sigma_px, noise_sigma=0.0)
    errors: list[float | None] = []
    exact: float | None = None
    fit_px: float | None = None
    for n, (settings, noise_seed) in enumerate([(SETTINGS, None), (quiet, None),
                                                *((SETTINGS, s) for s in RECHECK_SEEDS)]):
        frame = _render(item, pose, args.seed, number, view, settings, noise_seed)
        result = process_frame(frame.image, INTRINSICS, base, FrameParams())
        obj, _ = _object_found(result, name)
        errors.append(None if obj is None else _view_error(name, {k: m.value for k, m in obj.invariants.items()},
                                                           what))
        if n == 0 and obj is not None:
            measured = _exact_measure(name, frame, result, obj, base)
            if measured is not None:
                exact, fit_px = _view_error(name, measured[0], what), measured[1]
    return Recheck(name, view, what, errors, exact, fit_px)


def _worst_views(groups: list[tuple[ObjectStats, int]], args: argparse.Namespace, base: ModelBase) -> list[Recheck]:
    """The ``--recheck`` worst views by distance error and by angle error (wedges and circles), rendered again."""
    views = [(s.name, number, k, a, d) for s, number in groups for k, a, d in s.per_view]
    by_distance = sorted(views, key=lambda v: -v[4])[:args.recheck]
    by_angle = sorted((v for v in views if v[0] not in GLASS_NAMES), key=lambda v: -v[3])[:args.recheck]
    return ([_recheck(n, number, k, "distance", args, base) for n, number, k, _, _ in by_distance]
            + [_recheck(n, number, k, "angle", args, base) for n, number, k, _, _ in by_angle])


def _z_scores(stats: ObjectStats, obj, actual: dict[str, float]) -> None:
    """Each measured invariant's error in units of its reported sigma (the honesty of the sigmas)."""
    if tuple(obj.model_faces) == (1, 0):  # theta_n1 is the angle to the first face seen: the model's second
        actual = {**actual, "theta_n1_deg": actual.get("theta_n2_deg", math.nan),
                  "theta_n2_deg": actual.get("theta_n1_deg", math.nan)}
    for name, m in obj.invariants.items():
        if name in actual and math.isfinite(m.sigma) and m.sigma > 0 and math.isfinite(actual[name]):
            stats.z_scores.setdefault(name, []).append(abs(m.value - actual[name]) / m.sigma)


def _fmt(value: float | None, spec: str = "6.1f") -> str:
    return format(value, spec) if value is not None else "     -"


def _value(m: EuclideanMeasurement | None, name: str) -> float | None:
    return None if m is None or name not in m.values else m.values[name].value


def _p95(values: list[float]) -> float:
    return float(np.percentile(values, 95))


def _summary(values: list[float]) -> tuple[float, float]:
    return (statistics.median(values), max(values)) if values else (math.nan, math.nan)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    report = JsonReport.start(__file__, args)
    limit_opencv_threads()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        base = ModelBase.open(os.path.join(tmp, "models.sqlite"), writable=True)
        base.add_many([model_from_spec(s, tolerance=DEFAULT_RELATIVE_TOLERANCE)
                       for name in (*MODEL_BASE_15, "wedge_60") for s in model_specs(name)])
        for name in OBJECTS:
            base.add_object(object_spec(name))
        wedges = [run_wedge(name, n, args, base) for n, name in enumerate(WEDGE_NAMES)]
        circles = [run_circles(name, 100 + n, args, base) for n, name in enumerate(CIRCLES_EQ_NAMES)]
        glasses = [run_glass(name, 200 + n, args, base) for n, name in enumerate(GLASS_NAMES)]
        rechecks = _worst_views([*zip(wedges, range(len(WEDGE_NAMES))), *zip(circles, range(100, 100 + len(circles))),
                                 *zip(glasses, range(200, 200 + len(glasses)))], args, base)
        base.close()
    elapsed = time.perf_counter() - start

    views = 2 + args.views
    print(f"bench_objects: {views} views per object (2 table views + {args.views} random, every face <= 65 deg "
          f"slanted), seed {args.seed}, 640x480 px f = 600 px, clutter, blur 1 px, noise 2; {elapsed:.0f} s")
    print(f"  settings: shipped defaults (FrameParams(), models at {100 * DEFAULT_RELATIVE_TOLERANCE:g} % tolerance); "
          f"model base: MODEL_BASE_15 + wedge_60_left, wedge_60_right and the {len(OBJECTS)} objects' models "
          "(render.object_spec)")
    print("  paper: Forsyth et al. 1991, figures typed in from its tables as reference values (its objects and "
          "camera, not these); actual: the renderer's geometry")
    figures: dict = {"views_per_object": views, "seed": args.seed, "seconds": elapsed}

    both = sum(s.both for s in wedges)
    total = sum(s.views for s in wedges)
    wrong = sum(s.wrong for s in wedges)
    print(f"\n[both planes recognised, wedges; target >= {100 * BOTH_PLANES_TARGET:g} % of views, 0 wrong labels]")
    print("  object     angle   views   both   recall  wrong | object found  wrong | max face slant  process_frame median")
    for s, name in zip(wedges, WEDGE_NAMES):
        angle = _actual(name)["angle_deg"]
        print(f"  {name:9s} {angle:5.0f}  {s.views:6d} {s.both:6d} {100 * s.both / s.views:7.1f} % {s.wrong:5d} | "
              f"{100 * s.recognised / s.views:10.1f} % {s.wrong_objects:5d} | "
              f"{s.face_slant_max:10.1f} deg {1e3 * statistics.median(s.seconds):13.1f} ms")
    met = both / total >= BOTH_PLANES_TARGET and wrong == 0
    found = sum(s.recognised for s in wedges)
    wrong_objects = sum(s.wrong_objects for s in wedges)
    print(f"  TOTAL           {total:6d} {both:6d} {100 * both / total:7.1f} % {wrong:5d} | "
          f"{100 * found / total:10.1f} % {wrong_objects:5d} | {'met' if met else 'NOT met'}")
    figures["both_planes"] = {"views": total, "both": both, "recall": both / total, "wrong": wrong,
                              "objects_found": found, "wrong_objects": wrong_objects,
                              "per_object": {s.name: {"views": s.views, "both": s.both, "recall": s.both / s.views,
                                                      "wrong": s.wrong, "objects_found": s.recognised,
                                                      "wrong_objects": s.wrong_objects,
                                                      "face_slant_max_deg": s.face_slant_max,
                                                      "process_frame_median_ms": 1e3 * statistics.median(s.seconds)}
                                             for s in wedges}}

    print("\n[Table VI: angle between the planes of the recognised object (from its two labels' poses), degrees]")
    print("  object          " + "".join(f"{n[-2:]:>7s}" for n in WEDGE_NAMES))
    print("  paper view 1    " + "".join(f"{PAPER_TABLE_VI[n][0]:7.1f}" for n in WEDGE_NAMES))
    print("  paper view 2    " + "".join(f"{PAPER_TABLE_VI[n][1]:7.1f}" for n in WEDGE_NAMES))
    for v in (0, 1):
        print(f"  ours view {v + 1}     " + "".join(f"{_fmt(_value(s.table[v], 'angle_deg'), '7.1f')}" for s in wedges))
    print("  actual          " + "".join(f"{_actual(n)['angle_deg']:7.1f}"
                                         for n in WEDGE_NAMES))
    wedge_angle = [e for s in wedges for e in s.angle_err]
    wedge_dist = [e for s in wedges for e in s.distance_err]
    med, worst = _summary(wedge_angle)
    dmed, dworst = _summary(wedge_dist)
    print(f"  all {len(wedge_angle)} views with the object recognised: angle error median {med:.2f} deg, max {worst:.2f} deg; "
          f"d_c (label centres) error median {100 * dmed:.2f} %, max {100 * dworst:.2f} %")
    figures["table_vi"] = {s.name: {"view_1": _value(s.table[0], "angle_deg"), "view_2": _value(s.table[1], "angle_deg"),
                                    "paper": PAPER_TABLE_VI[s.name]} for s in wedges}

    obj90 = circles[CIRCLES_EQ_NAMES.index("circles_eq_90")]
    actual90 = _actual("circles_eq_90")
    print("\n[Table VII: the four solutions of two circles, circles_eq_90 view 1; angles degrees, d_c mm]")
    print("  invariant     actual | paper:  sol 1  sol 2  sol 3  sol 4 | ours: " +
          "".join(f"{'*' if i == obj90.chosen else ''}sol {i + 1}".rjust(7) for i in range(len(obj90.table_vii))))
    for n, name in enumerate(CIRCLE_NAMES):
        paper = "".join(f"{row[n]:7.1f}" for row in PAPER_TABLE_VII)
        ours = "".join(f"{_fmt(_value(m, name), '7.1f')}" for m in obj90.table_vii)
        print(f"  {name:12s} {actual90.get(name, math.nan):7.1f} |       {paper} |       {ours}")
    print("  (paper: its 4th solution is the correct one; ours: * the one choose_solution picks against the model)")
    figures["table_vii"] = {"solutions": [{n: _value(m, n) for n in CIRCLE_NAMES} for m in obj90.table_vii],
                            "chosen": obj90.chosen}

    print("\n[Table VIII: the chosen solution per object and view; angles degrees, distance mm]")
    print("  object          row        angle distance  theta_n1 theta_n2 theta_u")
    figures["table_viii"] = {}
    for s, name in sorted(zip(circles, CIRCLES_EQ_NAMES), key=lambda p: -_actual(p[1])["angle_deg"]):
        actual = _actual(name)
        rows = [("actual", [actual.get(n) for n in CIRCLE_NAMES])]
        for v in (0, 1):
            rows.append((f"paper view {v + 1}", list(PAPER_TABLE_VIII[name][v])))
            rows.append((f"ours view {v + 1}", [_value(s.table[v], n) for n in CIRCLE_NAMES]))
        for label, row in rows:
            print(f"  {name:15s} {label:12s}" + "".join(_fmt(x, "9.1f") for x in row))
        figures["table_viii"][name] = {label: row for label, row in rows}
    circle_angle = [e for s in circles for e in s.angle_err]
    circle_dist = [e for s in circles for e in s.distance_err]
    cmed, cworst = _summary(circle_angle)
    cdmed, cdworst = _summary(circle_dist)
    measured = sum(s.recognised for s in circles)
    wrong_circles = sum(s.wrong_objects + s.wrong for s in circles)
    print(f"  all views: the object recognised in {measured}/{sum(s.views for s in circles)}, {wrong_circles} wrong "
          f"labels or objects; angle error median {cmed:.2f} deg, max {cworst:.2f} deg; d_c error median "
          f"{100 * cdmed:.2f} %, max {100 * cdworst:.2f} %")

    print("\n[Table IX: circles on parallel planes (rim 32 mm, liquid 30 mm); angle degrees, separation mm]")
    print("  object        angle: paper  ours v1  ours v2 | separation: actual  paper  ours v1  ours v2")
    figures["table_ix"] = {}
    for s, name in zip(glasses, GLASS_NAMES):
        actual = _actual(name)
        pair = [(_value(m, "angle_deg"), _value(m, "separation")) for m in s.table]
        print(f"  {name:12s} {PAPER_TABLE_IX[name][0]:12.1f} {_fmt(pair[0][0], '8.2f')} {_fmt(pair[1][0], '8.2f')} | "
              f"{actual['separation']:17.1f} {PAPER_TABLE_IX[name][1]:6.1f} {_fmt(pair[0][1], '8.2f')} "
              f"{_fmt(pair[1][1], '8.2f')}")
        figures["table_ix"][name] = {"actual_separation": actual["separation"], "paper": PAPER_TABLE_IX[name],
                                     "view_1": pair[0], "view_2": pair[1]}
    glass_dist = [e for s in glasses for e in s.distance_err]
    glass_angle = [e for s in glasses for e in s.angle_err]
    gmed, gworst = _summary(glass_dist)
    amed, aworst = _summary(glass_angle)
    wrong_glass = sum(s.wrong_objects + s.wrong for s in glasses)
    print(f"  all views: the glass recognised in {sum(s.recognised for s in glasses)}/{sum(s.views for s in glasses)}, "
          f"{wrong_glass} wrong labels or objects; residual angle "
          f"median {amed:.2f} deg, max {aworst:.2f} deg; separation error median {100 * gmed:.2f} %, "
          f"max {100 * gworst:.2f} %")

    angles = wedge_angle + circle_angle
    distances = wedge_dist + circle_dist + glass_dist
    amed_all, amax_all = _summary(angles)
    dmed_all, dmax_all = _summary(distances)
    print("\n[every object: views recognised through process_frame; errors of the recognised ones]")
    print("  object          views  recognised  wrong | angle error median  max (deg) | distance error median  max")
    figures["per_object"] = {}
    for s in (*wedges, *circles, *glasses):
        am, ax = _summary(s.angle_err)
        dm, dx = _summary(s.distance_err)
        print(f"  {s.name:14s} {s.views:6d} {100 * s.recognised / s.views:9.1f} % {s.wrong + s.wrong_objects:6d} | "
              f"{am:18.2f} {ax:6.2f}     | {100 * dm:19.2f} % {100 * dx:5.2f} %")
        figures["per_object"][s.name] = {"views": s.views, "recognised": s.recognised, "wrong": s.wrong + s.wrong_objects,
                                         "angle_error_median_deg": am, "angle_error_max_deg": ax,
                                         "distance_error_median": dm, "distance_error_max": dx}
    print("  (distance: d_c of the wedges' label centres and of the circles, the glasses' separation; glasses' angle: "
          "the residual angle between their parallel planes)")

    every = (*wedges, *circles, *glasses)
    refined_ms = [1e3 * t for s in every for t in s.objects_s]
    fitted_ms = [1e3 * t for s in every for t in s.fitted_objects_s]
    frame_ms = [1e3 * t for s in every for t in s.seconds]
    extra = [a - b for a, b in zip(refined_ms, fitted_ms)]
    print("\n[cost: the objects stage per frame, its conics refined on the image (shipped) and, on the same frames "
          "and detections, measured as fitted; ms]")
    print(f"  refined: median {statistics.median(refined_ms):.2f}, p95 {_p95(refined_ms):.2f} | as fitted: median "
          f"{statistics.median(fitted_ms):.2f}, p95 {_p95(fitted_ms):.2f} | difference median "
          f"{statistics.median(extra):.2f}, p95 {_p95(extra):.2f} = {statistics.median(extra) / statistics.median(frame_ms):.3f}"
          f" of the median process_frame ({statistics.median(frame_ms):.1f} ms)")
    figures["cost_ms"] = {"objects_refined_median": statistics.median(refined_ms), "objects_fitted_median":
                          statistics.median(fitted_ms), "difference_median": statistics.median(extra),
                          "difference_p95": _p95(extra), "process_frame_median": statistics.median(frame_ms)}

    print("\n[sigmas: |error| / reported sigma of each invariant over the recognised views (Gaussian: 99.7 % "
          "within 3, median 0.67)]")
    print("  objects   invariant        views  within 3 sigma  median  max")
    figures["z_scores"] = {}
    for group, members in (("wedges", wedges), ("circles", circles), ("glasses", glasses)):
        names = sorted({n for s in members for n in s.z_scores})
        for name in names:
            z = [v for s in members for v in s.z_scores.get(name, [])]
            share = sum(v <= 3.0 for v in z) / len(z)
            print(f"  {group:9s} {name:14s} {len(z):7d} {100 * share:13.1f} % {statistics.median(z):7.2f} {max(z):6.1f}")
            figures["z_scores"][f"{group}/{name}"] = {"views": len(z), "within_3_sigma": share,
                                                     "median": statistics.median(z), "max": max(z)}

    print(f"\n[bias or noise: the worst views rendered again (same view and clutter): at the bench's noise, "
          f"noise-free, with noise seeds {', '.join(map(str, RECHECK_SEEDS))}; 'exact': measured from the exact "
          "image conics of the conics the object was found from; fit: largest |fitted - exact| of their centre "
          "coordinates and semi-axes, px; - not recognised]")
    print("  object          view  error       bench noise-free" + "".join(f"{'seed ' + str(n):>10s}" for n in RECHECK_SEEDS)
          + "    spread    exact   fit px")
    figures["rechecks"] = []
    for r in rechecks:
        scale, unit = (1.0, "deg") if r.what == "angle" else (100.0, "%")
        seen = [e for e in r.errors if e is not None]
        spread = max(seen) - min(seen) if len(seen) > 1 else None
        cells = "".join(f"{_fmt(None if e is None else scale * e, '10.2f')}" for e in r.errors)
        print(f"  {r.name:14s} {r.view:5d}  {r.what:8s} {unit:3s}{cells}"
              f"{_fmt(None if spread is None else scale * spread, '10.2f')}"
              f" {_fmt(None if r.exact is None else scale * r.exact, '8.3f')} {_fmt(r.fit_px, '8.3f')}")
        figures["rechecks"].append({"object": r.name, "view": r.view, "what": r.what, "bench": r.errors[0],
                                    "noise_free": r.errors[1], "seeds": dict(zip(map(str, RECHECK_SEEDS), r.errors[2:])),
                                    "spread": spread, "exact_conics": r.exact, "fit_error_px": r.fit_px})
    print("  (spread: largest minus smallest error over the renders that recognised the object: the noise's share; "
          "an error that stays noise-free is a bias of the fitted conics when 'exact' is near 0)")

    print("\n[summary over every measured view: angle between planes (wedges, circles), distances (d_c, separation)]")
    print(f"  angle error median {amed_all:.2f} deg (target <= {ANGLE_MEDIAN_TARGET_DEG:g}), max {amax_all:.2f} deg "
          f"(target <= {ANGLE_MAX_TARGET_DEG:g}): "
          f"{'met' if amed_all <= ANGLE_MEDIAN_TARGET_DEG and amax_all <= ANGLE_MAX_TARGET_DEG else 'NOT met'}")
    print(f"  distance error median {100 * dmed_all:.2f} %, max {100 * dmax_all:.2f} % (target <= "
          f"{100 * DISTANCE_TARGET:g} %): {'met' if dmax_all <= DISTANCE_TARGET else 'NOT met'}")
    figures["summary"] = {
        "angle_error_median_deg": amed_all, "angle_error_max_deg": amax_all,
        "distance_error_median": dmed_all, "distance_error_max": dmax_all,
        "wedges": {"angle_error_median_deg": med, "angle_error_max_deg": worst,
                   "d_c_error_median": dmed, "d_c_error_max": dworst},
        "circles": {"measured": measured, "angle_error_median_deg": cmed, "angle_error_max_deg": cworst,
                    "d_c_error_median": cdmed, "d_c_error_max": cdworst},
        "glasses": {"separation_error_median": gmed, "separation_error_max": gworst,
                    "residual_angle_median_deg": amed, "residual_angle_max_deg": aworst},
    }
    report.write(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
