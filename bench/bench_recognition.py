"""Benchmark of recognition with verification and pose over rendered frames.

Scenes as in §III-A of Forsyth et al.: a model base of 15 labels
(``MODEL_BASE_15`` of the renderer's catalogue: 13 ellipse pairs, concentric
circles, a thick ring), 1-3 of them per 640x480 frame (f = 600 px) at
0.35-0.7 m with slant up to 65 degrees, over textured clutter (distractor
ellipses, circles, lines, blobs), Gaussian blur 1 px and noise sigma 2 grey
levels.  Every frame is rendered once and processed twice with
:func:`invariant_recognition.frame.process_frame` (the code the nodes and
the CLI run): with calibration (labels and pose) and without (labels only).

Printed, for each pass: recall (true labels found / labels in the frames;
target >= 98 %), wrong labels (detections of a label not in the frame;
target 0), and with calibration the slant error (degrees, median and 95th
percentile), the relative error of the distance ``r`` of Table IV (median)
and of the plane origin's position (median), all against the renderer's
exact pose; recall is also broken down by slant and by whether every
true image ellipse of the label has a semi-minor axis of at least 3 px
(thinner ellipses are the detector's hardest case: exact down to b = 1.5 px
only when their points go round them).  Time per frame (median, p95) is printed with the stages, and
as a ratio to the conic detector alone (``detect_conics`` on the same
frame, measured in this process): the cost of describing, recognising,
verifying and posing relative to finding the conics.

Scene classes (``--classes all`` or a comma-separated list of the
renderer's :data:`~invariant_recognition.render.scene_classes.SCENE_CLASSES`:
textured backgrounds, layout labels, lighting, JPEG, motion blur,
occlusion, frame cuts, sensor noise): each class renders ``--frames``
frames of seed ``--seed`` against one model base holding every label of
the classes run (``--base all``, the default: a robot's base holds all its
labels) or against a base of the class's own labels (``--base each``:
what each condition costs without the others' models); printed per class
and in total, for both passes:
recall, wrong labels and time per image.  Without ``--classes`` the bench
runs the ``still`` class alone (the scenes above) with the detailed report.

Recall counts the labels that can be identified: every model conic of the
label at least ``MIN_VISIBLE_FRACTION`` (50 %) visible (inside the image
and not covered by another card) and the label at least ``MIN_SIZE_PX``
(40 px) across (the largest distance between two points of its image
conics), and no image ellipse of it thinner than the detector resolves
(semi-minor axis below ``FitParams.min_minor_axis``: a label seen nearly
edge-on, whose ellipses are lines).  A detection of a label in the frame that falls short of that is
neither counted nor wrong; a wrong label is a detection of a label not in
the frame (or a second detection of one).

Settings: the shipped defaults, those of ``invariant-recognition models
add`` (model tolerance ``DEFAULT_RELATIVE_TOLERANCE``) and of ``process``
and the nodes (``FrameParams()``); :func:`bench_settings` builds them and
``test/bench/test_bench_defaults.py`` checks that they are the CLI's.
Overrides, off by default and printed when used: ``--tolerance`` (the
stored models' relative tolerance), ``--camera-blur`` (the detector's
``optics_blur_sigma``: the renderer's blur is 1 px, a camera's usually
unknown) and ``--set NAME=VALUE`` (a RecognitionParams field).
``--camera WxH:F`` renders and processes every frame with another pinhole
camera (principal point at the centre): a wide angle (``640x480:380``, labels
smaller and more foreshortened at the image's edges) or a finer sensor
(``1280x960:1200``); ``WxH:F:k1,k2,p1,p2[,k3]`` adds plumb_bob lens
distortion, rendered and given to the pipeline as a camera_info would
(``640x480:380:-0.3,0.1,0,0``: a wide lens's barrel distortion).  ``--diagnose`` says, for every label the calibrated pass missed, where the
pipeline lost it (conic not detected, not exact, outside the model's or
the per-query window, for a model of more than two conics those of the
pair that got furthest, or the verification gate that dropped it), and lists
every wrong label of both passes.  Run::

    .venv/bin/python bench/bench_recognition.py [--frames 300] [--seed 11] [--diagnose]
    .venv/bin/python bench/bench_recognition.py --classes all --frames 40 --seed 3
    .venv/bin/python bench/bench_recognition.py --classes all --frames 20 --camera 640x480:380
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field, replace

from _common import JsonReport, add_json_option, scene_camera

# Small-matrix LAPACK calls (3x3 solves, inverses: thousands per frame) are
# many times slower with OpenBLAS's threads competing for two cores; the
# pipeline is single-threaded, so is the benchmark (set before numpy loads).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from invariant_recognition.camera import Intrinsics  # noqa: E402
from invariant_recognition.errors import CalibrationError  # noqa: E402
from invariant_recognition.threads import limit_opencv_threads  # noqa: E402
from invariant_recognition.detection.detector import detect_conics  # noqa: E402
from invariant_recognition.detection.fitting import FitParams  # noqa: E402
from invariant_recognition.frame import FrameParams, FrameResult, process_frame, recognize  # noqa: E402
from invariant_recognition.recognition import RecognitionParams, conic_distance_px, query_distance  # noqa: E402
from invariant_recognition.modelbase import DEFAULT_RELATIVE_TOLERANCE, ModelBase, model_from_spec  # noqa: E402
from invariant_recognition.render import MODEL_BASE_15, MODEL_BASE_LAYOUTS, model_specs  # noqa: E402
from invariant_recognition.render.ground_truth import CardTruth, FrameTruth  # noqa: E402
from invariant_recognition.render.scene_classes import (  # noqa: E402
    OCCLUDER_KIND,
    SCENE_CLASSES,
    SceneClass,
    scene_class,
)

INTRINSICS = scene_camera()
#: Slant bins (name, upper bound in degrees) for the recall breakdown.
SLANT_BINS = (("0-30 deg", 30.0), ("30-50 deg", 50.0), ("50-65 deg", 90.0))
#: A label counts for recall when every model conic is at least this visible ...
MIN_VISIBLE_FRACTION = 0.5
#: ... and it is at least this far across in the image, px.
MIN_SIZE_PX = 40.0
#: Targets, per class and pass.
RECALL_TARGET = 0.98
WRONG_TARGET = 0


@dataclass(frozen=True)
class BenchSettings:
    """What the bench runs with: the models' relative tolerance and the per-frame parameters."""

    tolerance: float
    frame: FrameParams
    overrides: tuple[str, ...] = ()


def identifiable(card: CardTruth) -> bool:
    """Whether ``card`` counts for recall: a label, every conic >= 50 % visible and resolved, >= 40 px across."""
    return (card.kind != OCCLUDER_KIND and bool(card.conics)
            and card.least_visible_fraction >= MIN_VISIBLE_FRACTION and card.size_px >= MIN_SIZE_PX
            and all(c.ellipse is not None and c.ellipse.b >= _RESOLVED_MINOR_AXIS_PX for c in card.conics))


#: The thinnest image ellipse the detector resolves (semi-minor axis, px): its shipped default.
_RESOLVED_MINOR_AXIS_PX = FitParams().min_minor_axis


@dataclass
class PassStats:
    """What one pass over the frames measured."""

    name: str
    labels: int = 0
    uncounted: int = 0
    found: int = 0
    wrong: Counter = field(default_factory=Counter)
    missed: Counter = field(default_factory=Counter)
    slant_err: list[float] = field(default_factory=list)
    distance_err: list[float] = field(default_factory=list)
    position_err: list[float] = field(default_factory=list)
    no_pose: int = 0
    seconds: list[float] = field(default_factory=list)
    stages: dict[str, list[float]] = field(default_factory=dict)
    by_slant: dict[str, list[int]] = field(default_factory=dict)
    by_axis: dict[str, list[int]] = field(default_factory=dict)
    true_scores: list[float] = field(default_factory=list)
    wrong_scores: list[float] = field(default_factory=list)

    def add(self, truth: FrameTruth, result: FrameResult, calibrated: bool) -> None:
        present = {c.label: c for c in truth.cards if c.kind != OCCLUDER_KIND}
        counted = {label: c for label, c in present.items() if identifiable(c)}
        self.labels += len(counted)
        self.uncounted += len(present) - len(counted)
        seen = set()
        for det in result.detections:
            if det.label not in present or det.label in seen:
                self.wrong[det.label] += 1
                self.wrong_scores.append(det.score)
                continue
            seen.add(det.label)
            if det.label not in counted:
                continue
            self.found += 1
            self.true_scores.append(det.score)
            if not calibrated:
                continue
            if det.pose is None:
                self.no_pose += 1
                continue
            gt = present[det.label].pose
            self.slant_err.append(abs(det.pose.slant_deg - gt.slant_deg))
            self.distance_err.append(abs(det.pose.distance - gt.distance) / gt.distance)
            self.position_err.append(float(np.linalg.norm(det.pose.t - gt.t) / np.linalg.norm(gt.t)))
        self.missed.update(label for label in counted if label not in seen)
        for label, card in counted.items():
            slant_bin = next(name for name, top in SLANT_BINS if card.pose.slant_deg <= top)
            axes = [c.ellipse.b for c in card.conics if c.ellipse is not None]
            axis_bin = "all b >= 3 px" if axes and min(axes) >= 3.0 else "some b < 3 px"
            for table, key in ((self.by_slant, slant_bin), (self.by_axis, axis_bin)):
                counts = table.setdefault(key, [0, 0])
                counts[0] += int(label in seen)
                counts[1] += 1
        self.seconds.append(result.timings["total"])
        for stage, value in result.timings.items():
            self.stages.setdefault(stage, []).append(value)

    @property
    def recall(self) -> float:
        """Found / identifiable labels (NaN without any)."""
        return self.found / self.labels if self.labels else math.nan

    def row(self) -> str:
        """One table row: recall, wrong labels, time per image."""
        wrong = sum(self.wrong.values())
        met = "met" if self.labels and self.recall >= RECALL_TARGET and wrong <= WRONG_TARGET else "NOT met"
        ms = 1e3 * np.median(self.seconds) if self.seconds else math.nan
        return (f"{100 * self.recall:7.2f} % {self.found:4d}/{self.labels:<4d} {wrong:5d}  {ms:8.1f} ms  {met}"
                f"{'  ' + str(dict(self.wrong)) if self.wrong else ''}")

    def figures(self, detector_s: list[float] | None = None) -> dict:
        """What :meth:`row` and :meth:`report` print, as JSON data."""
        wrong = sum(self.wrong.values())
        out: dict = {
            "recall": self.recall, "found": self.found, "labels": self.labels, "uncounted": self.uncounted,
            "wrong": wrong, "wrong_by_label": dict(self.wrong), "missed_by_label": dict(sorted(self.missed.items())),
            "met": bool(self.labels and self.recall >= RECALL_TARGET and wrong <= WRONG_TARGET),
            "ms_per_image": 1e3 * float(np.median(self.seconds)) if self.seconds else math.nan}
        if detector_s is None:
            return out
        out["recall_by_slant"] = {k: {"found": v[0], "labels": v[1]} for k, v in self.by_slant.items()}
        out["recall_by_ellipse"] = {k: {"found": v[0], "labels": v[1]} for k, v in self.by_axis.items()}
        if self.true_scores:
            out["scores"] = {"true_min": min(self.true_scores), "true_p5": float(np.percentile(self.true_scores, 5)),
                             "true_median": statistics.median(self.true_scores),
                             "wrong": sorted(self.wrong_scores, reverse=True)}
        if self.slant_err:
            out["pose"] = {"poses": len(self.slant_err), "slant_error_median_deg": statistics.median(self.slant_err),
                           "slant_error_p95_deg": float(np.percentile(self.slant_err, 95)),
                           "distance_error_median_percent": 100 * statistics.median(self.distance_err),
                           "position_error_median_percent": 100 * statistics.median(self.position_err),
                           "position_error_p95_percent": 100 * float(np.percentile(self.position_err, 95))}
        out["no_pose"] = self.no_pose
        total_ms = 1e3 * np.array(self.seconds)
        out["ms_p95"] = float(np.percentile(total_ms, 95))
        out["stage_medians_ms"] = {k: 1e3 * statistics.median(v) for k, v in self.stages.items() if k != "total"}
        out["ratio_to_detect_conics"] = float(np.median(self.seconds) / np.median(detector_s))
        return out

    def report(self, detector_s: list[float]) -> str:
        lines = [f"[{self.name}]"]
        recall = self.found / self.labels if self.labels else math.nan
        lines.append(f"  recall            {100 * recall:6.2f} %  ({self.found}/{self.labels} identifiable labels; "
                     f"target >= {100 * RECALL_TARGET:g} %; {self.uncounted} more in the frames not identifiable)")
        lines.append(f"  wrong labels      {sum(self.wrong.values()):6d}    (target 0) {dict(self.wrong) or ''}")
        if self.missed:
            lines.append(f"  missed by label   {dict(sorted(self.missed.items()))}")
        for title, table, order in (("recall by slant  ", self.by_slant, [n for n, _ in SLANT_BINS]),
                                    ("recall by ellipse", self.by_axis, ["all b >= 3 px", "some b < 3 px"])):
            parts = [f"{k}: {100 * table[k][0] / table[k][1]:.1f} % of {table[k][1]}" for k in order if k in table]
            lines.append(f"  {title} {'; '.join(parts)}  (b: smallest true semi-minor axis in the image)")
        if self.true_scores:
            lines.append(f"  scores            true: min {min(self.true_scores):.3f}, p5 "
                         f"{np.percentile(self.true_scores, 5):.3f}, median {statistics.median(self.true_scores):.3f}; "
                         f"wrong: {', '.join(f'{v:.3f}' for v in sorted(self.wrong_scores, reverse=True)) or 'none'}")
        if self.slant_err:
            lines.append(f"  slant error       median {statistics.median(self.slant_err):.3f} deg, "
                         f"p95 {np.percentile(self.slant_err, 95):.3f} deg  ({len(self.slant_err)} poses)")
            lines.append(f"  distance r error  median {100 * statistics.median(self.distance_err):.3f} %")
            lines.append(f"  position error    median {100 * statistics.median(self.position_err):.3f} % of range, "
                         f"p95 {100 * np.percentile(self.position_err, 95):.3f} %")
        if self.no_pose:
            lines.append(f"  detections without pose: {self.no_pose}")
        total_ms = 1e3 * np.array(self.seconds)
        lines.append(f"  time per frame    median {np.median(total_ms):.1f} ms, p95 {np.percentile(total_ms, 95):.1f} ms")
        stage_text = ", ".join(f"{k} {1e3 * statistics.median(v):.1f}" for k, v in self.stages.items() if k != "total")
        lines.append(f"  stage medians ms  {stage_text}")
        ratio = np.median(self.seconds) / np.median(detector_s)
        lines.append(f"  ratio to detect_conics alone (median, same frames, this process): {ratio:.2f}")
        return "\n".join(lines)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The bench's command line (its defaults are the shipped ones, see :func:`bench_settings`)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=300, help="frames to render and process per class (default 300)")
    parser.add_argument("--seed", type=int, default=11, help="scene seed (default 11)")
    parser.add_argument("--classes", type=_classes, default=None, metavar="all|NAME,...",
                        help=f"scene classes to run ({', '.join(SCENE_CLASSES)}); default: still, in detail")
    parser.add_argument("--base", choices=("all", "each"), default="all",
                        help="model base: every label of the classes run (default), or each class's own labels")
    parser.add_argument("--tolerance", type=float, default=None, metavar="REL",
                        help="override: relative tolerance of the stored models (default: the shipped "
                             f"DEFAULT_RELATIVE_TOLERANCE, {DEFAULT_RELATIVE_TOLERANCE:g})")
    parser.add_argument("--camera-blur", type=float, default=None, metavar="PX",
                        help="override: the detector's optics_blur_sigma (default: the shipped "
                             f"{FrameParams().detector.optics_blur_sigma:g} px, a camera of unknown blur)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a float RecognitionParams field, e.g. --set projective_min_score=0.5 (repeatable)")
    parser.add_argument("--camera", type=_camera, default=None, metavar="WxH:F",
                        help="render and process the frames with another pinhole camera, e.g. 640x480:380 (wide angle) "
                             "or 1280x960:1200 (principal point at the centre; default: the scene classes' "
                             "640x480:600)")
    parser.add_argument("--diagnose", action="store_true",
                        help="print why each label of the calibrated pass was missed")
    add_json_option(parser)
    return parser.parse_args(argv)


def bench_settings(args: argparse.Namespace) -> BenchSettings:
    """The shipped defaults, with the overrides ``args`` gives (none by default)."""
    frame = FrameParams()
    overrides = []
    if args.camera_blur is not None:
        frame = replace(frame, detector=replace(frame.detector, optics_blur_sigma=args.camera_blur))
        overrides.append(f"camera blur {args.camera_blur:g} px")
    if args.set:
        frame = replace(frame, recognition=replace(frame.recognition, **_settings(args.set)))
        overrides += args.set
    tolerance = DEFAULT_RELATIVE_TOLERANCE if args.tolerance is None else args.tolerance
    if args.tolerance is not None:
        overrides.append(f"tolerance {args.tolerance:g}")
    return BenchSettings(tolerance, frame, tuple(overrides))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    report = JsonReport.start(__file__, args)
    settings = bench_settings(args)
    params = settings.frame
    limit_opencv_threads()  # as the executables run (the one-thread OpenBLAS is set above)
    camera = INTRINSICS if args.camera is None else args.camera
    classes = [scene_class(n) for n in (args.classes or ["still"])]
    labels = _model_labels(classes)
    detector_s: dict[str, list[float]] = {}
    results: dict[str, tuple[PassStats, PassStats]] = {}
    diagnoses: list[str] = []
    base: ModelBase | None = None
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        for number, cls in enumerate(classes):
            if number == 0 or args.base == "each":
                if base is not None:
                    base.close()
                base = ModelBase.open(os.path.join(tmp, f"models{number}.sqlite"), writable=True)
                names = labels if args.base == "all" else _model_labels([cls])
                base.add_many([model_from_spec(s, tolerance=settings.tolerance) for name in names
                               for s in model_specs(name)])
            calibrated = PassStats(f"{cls.name}, calibrated: labels and pose")
            uncalibrated = PassStats(f"{cls.name}, uncalibrated: labels only")
            timings = detector_s.setdefault(cls.name, [])
            for k in range(args.frames):
                frame = cls.render(args.seed, k, camera)
                t0 = time.perf_counter()
                detect_conics(frame.image, camera, params.detector)
                timings.append(time.perf_counter() - t0)
                result = process_frame(frame.image, camera, base, params)
                calibrated.add(frame.truth, result, True)
                if args.diagnose:
                    diagnoses.extend(f"{cls.name}: {line}" for line in _diagnose(k, frame.truth, result, base, params, camera))
                labels_only = process_frame(frame.image, None, base, params)
                uncalibrated.add(frame.truth, labels_only, False)
                if args.diagnose:
                    present = {c.label for c in frame.truth.cards}
                    for name, res in (("calibrated", result), ("uncalibrated", labels_only)):
                        diagnoses.extend(f"{cls.name}: frame {k:3d} {d.label:14s} WRONG ({name}): score {d.score:.3f}, "
                                         f"lookup distance {d.distance:.2f}, image conics {d.conics}, supports "
                                         f"{', '.join(f'{v:.2f}' for v in d.supports)}"
                                         for d in res.detections if d.label not in present)
                if (k + 1) % 50 == 0:
                    print(f"  {cls.name}: {k + 1}/{args.frames} frames ({time.perf_counter() - start:.0f} s)",
                          file=sys.stderr)
            results[cls.name] = (calibrated, uncalibrated)
        if base is not None:
            base.close()

    models = f"one base of {len(labels)} models" if args.base == "all" else "a base of each class's own labels"
    print(f"bench_recognition: {args.frames} frames per class, seed {args.seed}, classes {', '.join(c.name for c in classes)}; "
          f"{models} at {100 * settings.tolerance:g} % tolerance")
    distortion = f", plumb_bob D = {','.join(f'{v:g}' for v in camera.D)}" if camera.has_distortion else ""
    print(f"  camera: {camera.width}x{camera.height} px, f = {camera.K[0, 0]:g} px{distortion}"
          f"{'' if args.camera is None else ' (--camera)'}")
    print(f"  settings: shipped defaults (models add --tolerance {DEFAULT_RELATIVE_TOLERANCE:g}, FrameParams()), "
          f"overrides: {', '.join(settings.overrides) or 'none'}")
    print(f"  recall counts labels with every model conic >= {100 * MIN_VISIBLE_FRACTION:g} % visible and "
          f"b >= {_RESOLVED_MINOR_AXIS_PX:g} px, >= {MIN_SIZE_PX:g} px across; targets: recall >= {100 * RECALL_TARGET:g} % per class, "
          f"{WRONG_TARGET} wrong labels")
    print(f"  OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, OpenCV threads {cv2.getNumThreads()}")
    figures: dict = {
        "frames": args.frames, "seed": args.seed, "classes": [c.name for c in classes], "models": len(labels),
        "camera": {"width": camera.width, "height": camera.height, "focal_px": float(camera.K[0, 0]),
                   "D": [float(v) for v in camera.D]},
        "base": args.base, "tolerance": settings.tolerance, "overrides": list(settings.overrides),
        "per_class": {cls.name: {"detect_conics_ms": 1e3 * float(np.median(detector_s[cls.name])),
                                 "calibrated": results[cls.name][0].figures(detector_s[cls.name]),
                                 "uncalibrated": results[cls.name][1].figures(detector_s[cls.name])}
                      for cls in classes}}
    if len(classes) == 1:
        cls = classes[0]
        print(f"  {cls.name}: {cls.description}; 1-3 labels a frame, blur {cls.settings.blur_sigma_px} px, noise "
              f"{cls.settings.noise_sigma}, slant <= {cls.slant_max_deg:g} deg, {cls.distance_m[0]}-{cls.distance_m[1]} m")
        print(f"  detect_conics alone: median {1e3 * np.median(detector_s[cls.name]):.1f} ms per frame (the baseline)")
        for stats in results[cls.name]:
            print(stats.report(detector_s[cls.name]))
    else:
        table, totals = _table(classes, results, detector_s)
        print(table)
        figures["total"] = {name: total.figures() for name, total in zip(("calibrated", "uncalibrated"), totals)}
    if args.diagnose:
        print("[diagnosis: misses of the calibrated pass, wrong labels of both]")
        for line in diagnoses:
            print(f"  {line}")
        figures["diagnoses"] = diagnoses
    report.write(figures)
    return 0


def _camera(text: str) -> Intrinsics:
    """A ``WxH:F[:D]`` camera (px): ``W`` x ``H`` image, focal length ``F``, principal point at the centre, and
    optionally plumb_bob lens distortion ``D`` (``k1,k2,p1,p2[,k3]``)."""
    try:
        size, focal, *rest = text.split(":")
        width, height = (int(v) for v in size.lower().split("x"))
        f = float(focal)
        d = [float(v) for v in rest[0].split(",")] if len(rest) == 1 else []
    except ValueError:
        d = None
    if d is None or len(rest) > 1 or (rest and len(d) not in (4, 5)):
        raise argparse.ArgumentTypeError(
            f"camera must be WxH:F or WxH:F:k1,k2,p1,p2[,k3] (px), e.g. 640x480:380, got {text!r}")
    if width < 16 or height < 16 or not 0 < f < math.inf:
        raise argparse.ArgumentTypeError(f"camera needs an image of at least 16x16 px and a focal length > 0, got {text!r}")
    K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    try:
        return Intrinsics(width, height, K, np.array(d + [0.0] * (5 - len(d)) if d else []))
    except CalibrationError as exc:
        raise argparse.ArgumentTypeError(f"camera distortion {text!r}: {exc}") from None


def _classes(text: str) -> list[str]:
    names = list(SCENE_CLASSES) if text.strip() == "all" else [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in SCENE_CLASSES]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown scene classes {unknown}; known: all, {', '.join(SCENE_CLASSES)}")
    return names


def _model_labels(classes: list[SceneClass]) -> list[str]:
    """Every label of the classes, catalogue order (MODEL_BASE_15, then the layouts, then others)."""
    wanted = {n for c in classes for n in c.labels}
    order = [*MODEL_BASE_15, *MODEL_BASE_LAYOUTS]
    return [n for n in order if n in wanted] + sorted(wanted - set(order))


def _table(classes: list[SceneClass], results: dict[str, tuple[PassStats, PassStats]],
           detector_s: dict[str, list[float]]) -> tuple[str, list[PassStats]]:
    """The table over the classes, and the two total passes (calibrated, uncalibrated) it ends with."""
    head = f"  {'class':12s} {'pass':13s} {'recall':>9s} {'found':>9s} {'wrong':>5s}  {'per image':>11s}  target"
    lines = [head]
    totals = [PassStats("total, calibrated"), PassStats("total, uncalibrated")]
    for cls in classes:
        for name, stats, total in zip(("calibrated", "uncalibrated"), results[cls.name], totals):
            lines.append(f"  {cls.name:12s} {name:13s} {stats.row()}")
            total.labels += stats.labels
            total.found += stats.found
            total.wrong.update(stats.wrong)
            total.seconds += stats.seconds
        lines.append(f"  {'':12s} {'detect_conics':13s} {'':>9s} {'':>9s} {'':>5s}  "
                     f"{1e3 * np.median(detector_s[cls.name]):8.1f} ms")
    for name, total in zip(("calibrated", "uncalibrated"), totals):
        lines.append(f"  {'TOTAL':12s} {name:13s} {total.row()}")
    return "\n".join(lines), totals


def _settings(items: list[str]) -> dict[str, float]:
    """``NAME=VALUE`` strings as RecognitionParams keyword arguments (floats)."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in RecognitionParams.__dataclass_fields__:
            raise SystemExit(f"--set takes NAME=VALUE with NAME a RecognitionParams field, got {item!r}")
        out[name] = float(value)
    return out


#: One gate of recognition relaxed at a time, to name the one that dropped a label.
_RELAXED = (
    ("max_non_rigidity", {"max_non_rigidity": 1.0}),
    ("max_rigidity_error_px", {"max_rigidity_error_px": math.inf}),
    ("max_pose_residual_px", {"max_pose_residual_px": 1e9, "fast_pose_give_up_px": 1e9}),
    ("projective_min_score", {"projective_min_score": 0.0}),
    ("min_score", {"min_score": 0.5}),
    ("skip_explained", {"skip_explained": False}),
)


def _diagnose(k: int, truth: FrameTruth, result: FrameResult, base: ModelBase, params: FrameParams,
              camera: Intrinsics) -> list[str]:
    """Why each label of frame ``k`` is missing from ``result``: one line per miss.

    In pipeline order: a true image conic of the label with no detected
    conic within 1 px (RMS Sampson distance of its true ellipse), or one
    found but not exact; the pair not described; its invariants outside
    the model's lookup window, or inside it but outside the per-query
    window; else verification dropped it, named by the one relaxed gate
    (:data:`_RELAXED`) that lets it through, if any.
    """
    found = {d.label for d in result.detections}
    rec = params.recognition
    out = []
    for card in truth.cards:
        if card.label in found or not identifiable(card):
            continue
        axes = [c.ellipse.b for c in card.conics if c.ellipse is not None]
        head = f"frame {k:3d} {card.label:14s} slant {card.pose.slant_deg:4.1f} deg, b {min(axes):5.2f} px:"
        matched = []
        for ct in card.conics:
            best = min(((conic_distance_px(ct.image_conic, c.matrix, ct.ellipse), i) for i, c in enumerate(result.conics)),
                       default=(math.inf, -1))
            matched.append(best)
        if any(d > 1.0 for d, _ in matched):
            out.append(f"{head} conic not detected (nearest {', '.join(f'{d:.2f}' for d, _ in matched)} px)")
            continue
        kinds = [result.conics[i].kind for _, i in matched]
        if any(kind != "exact" for kind in kinds):
            out.append(f"{head} not exact ({', '.join(kinds)})")
            continue
        model = base.get(card.label)
        # The model pair that got furthest: described, then inside the model's window, then the per-query one
        # (a pair of concentric conics only where every pair of the model is one: it fixes no homography).
        usable = [p for p in model.pairs if model.only_concentric or (p.i, p.j) not in model.concentric_pairs]
        stages = []
        for entry in usable:
            pair = tuple(sorted((matched[entry.i][1], matched[entry.j][1])))
            desc = next((d for d in result.descriptors if tuple(sorted(d.features)) == pair), None)
            if desc is None:
                stages.append((0, 0.0, f"model pair {(entry.i, entry.j)}: exact image pair {pair} not described"))
                continue
            query = (desc.values[0], desc.values[1])  # either order: the distances below try both
            model_d = min(query_distance(entry, query, (math.nan, math.nan), s, rec) for s in (False, True))
            own_d = min(query_distance(entry, query, desc.sigmas[:2], s, rec) for s in (False, True))
            where = (f"model pair {(entry.i, entry.j)}: I = ({query[0]:.3f}, {query[1]:.3f}) +- ({desc.sigmas[0]:.3f}, "
                     f"{desc.sigmas[1]:.3f}), model ({entry.i1:.3f}, {entry.i2:.3f}) +- ({entry.sigma1:.3f}, "
                     f"{entry.sigma2:.3f}): distance {model_d:.2f} model, {own_d:.2f} per-query")
            stage = 1 if model_d > rec.max_distance else 2 if own_d > rec.max_distance else 3
            stages.append((stage, -own_d, where))
        stage, _, where = max(stages, default=(0, 0.0, "no pair of the model fixes a homography"))
        if stage == 0:
            out.append(f"{head} {where}")
            continue
        if stage == 1:
            out.append(f"{head} outside the model's window; {where}")
            continue
        if stage == 2:
            out.append(f"{head} outside the per-query window; {where}")
            continue
        gate = "none of the single gates"
        for name, change in _RELAXED:
            relaxed = replace(rec, **change)
            dets = recognize(result.descriptors, result.conics, base, camera, result.edgels, relaxed)
            if any(d.label == card.label for d in dets):
                gate = name
                break
        out.append(f"{head} dropped by verification ({gate}); {where}")
    return out


if __name__ == "__main__":
    sys.exit(main())
