"""Benchmark of the cost of recognition in clutter, at the shipped defaults.

One model base: the 15 labels of ``MODEL_BASE_15`` and the layout labels
(``MODEL_BASE_LAYOUTS``) at ``DEFAULT_RELATIVE_TOLERANCE``; every frame is
processed with :func:`invariant_recognition.frame.process_frame` and
``FrameParams()`` (what ``process`` and the nodes run), with calibration.

1. **Conics in the frame.**  ``--frames`` label scenes (1-3 labels of that
   base a frame, the views of the ``still`` scene class: slant up to 65
   degrees at 0.35-0.7 m, 640x480, f = 600 px, blur 1 px, noise sigma 2)
   are rendered clean (a uniform background), then with clutter conics
   behind the cards: distractor ellipses and circles, filled or outlined, of
   semi-major axis 0.8-3 % of the image diagonal, on a smooth texture
   (:class:`~invariant_recognition.render.background.ClutterBackground`
   without lines or blobs).  A level's count is of conics the detector
   returns: for each frame the number of distractors drawn is adjusted
   (up to ``_CALIBRATION_ROUNDS`` renders) until ``detect_conics`` finds
   about that many more conics than in the clean frame; the counts reached
   are printed.  Printed per level: median time per image, its ratio to
   the clean frame's (target at 100 clutter conics: <= 1.5x), the same for
   recognition alone (describing and recognising, without detection), the
   conics, descriptors, matches, hypotheses screened and poses solved per
   frame (``FrameResult.counts``), the labels found and the wrong labels
   (detections of a label not in the frame, or second detections of one);
   then recognition's time per stage (describing: pairing and invariants,
   then ``RECOGNITION_STAGES``, from ``FrameResult.counts.seconds``), mean
   ms per frame of the runs timed, with its ratio to the clean frame's.
2. **Textured background against the bundled bag.**  Time per image of the
   ``textured`` scene class (grey texture of 3-24 px grain) against that of
   ``bags/labels_still.mcap`` (its images and camera info), both in this
   process against the same model base (target <= 1.5x); then the same
   against a base of ``MODEL_BASE_15`` alone (the labels both show), which
   leaves out what the layout models cost.

Timings are medians over frames, each frame processed ``--repeat`` times
(the fastest kept, to shed the noise of a shared machine).  Run::

    .venv/bin/python bench/bench_clutter.py [--frames 20] [--seed 7] [--repeat 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from _common import ROOT, JsonReport, add_json_option, bag_frames, render_settings, scene_camera

# The pipeline is single-threaded; so is OpenBLAS here (set before numpy loads), as the executables run.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from invariant_recognition.threads import limit_opencv_threads  # noqa: E402
from invariant_recognition.detection.detector import detect_conics  # noqa: E402
from invariant_recognition.frame import FrameParams, FrameResult, process_frame  # noqa: E402
from invariant_recognition.modelbase import DEFAULT_RELATIVE_TOLERANCE, ModelBase, model_from_spec  # noqa: E402
from invariant_recognition.recognition import RECOGNITION_STAGES  # noqa: E402
from invariant_recognition.render import (  # noqa: E402
    MODEL_BASE_15,
    MODEL_BASE_LAYOUTS,
    ClutterBackground,
    UniformBackground,
    catalogue_item,
    model_specs,
    render_frame,
    still_placements,
)
from invariant_recognition.render.background import Background  # noqa: E402
from invariant_recognition.render.scene_classes import scene_class  # noqa: E402

SCENE_INTRINSICS = scene_camera()

#: The models' relative tolerance and the per-frame parameters: the shipped defaults.
TOLERANCE = DEFAULT_RELATIVE_TOLERANCE
PARAMS = FrameParams()
LABELS = (*MODEL_BASE_15, *MODEL_BASE_LAYOUTS)
SETTINGS = render_settings()
#: Clutter conics per level (conics the detector returns beyond the clean frame's).
LEVELS = (50, 100, 200)
#: Targets: time at 100 clutter conics / clean, textured class / bundled bag.
CLUTTER_TARGET = 1.5
TEXTURE_TARGET = 1.5
#: Renders tried per frame and level to reach the level's conic count.
_CALIBRATION_ROUNDS = 4
_ELLIPSE_SIZE = (0.008, 0.03)


@dataclass
class LevelStats:
    """One level's frames: timings (s) and counts per frame."""

    name: str
    seconds: list[float] = field(default_factory=list)
    conics: list[int] = field(default_factory=list)
    clutter: list[int] = field(default_factory=list)
    recognition: list[float] = field(default_factory=list)
    descriptors: list[int] = field(default_factory=list)
    matches: list[int] = field(default_factory=list)
    hypotheses: list[int] = field(default_factory=list)
    poses: list[int] = field(default_factory=list)
    detections: list[int] = field(default_factory=list)
    stages: dict[str, list[float]] = field(default_factory=dict)
    found: int = 0
    labels: int = 0
    wrong: int = 0

    def add(self, seconds: float, result: FrameResult, clutter: int, present: set[str]) -> None:
        self.seconds.append(seconds)
        self.recognition.append(result.timings["describe"] + result.timings["recognize"])
        self.conics.append(len(result.conics))
        self.clutter.append(clutter)
        self.descriptors.append(len(result.descriptors))
        self.matches.append(result.counts.matches)
        self.hypotheses.append(result.counts.hypotheses)
        self.poses.append(result.counts.pose_solves)
        self.detections.append(len(result.detections))
        stages = {"describe": result.timings["describe"], **result.counts.seconds}
        for stage in ("describe", *RECOGNITION_STAGES):
            self.stages.setdefault(stage, []).append(stages.get(stage, 0.0))
        self.labels += len(present)
        labels = [d.label for d in result.detections]
        found = len(set(labels) & present)
        self.found += found
        self.wrong += len(labels) - found  # a label not in the frame, or a second detection of one

    @property
    def median_ms(self) -> float:
        return 1e3 * statistics.median(self.seconds)

    def stage_ms(self, stage: str) -> float:
        """Mean time (ms) per frame of one recognition stage, in the runs timed."""
        return 1e3 * statistics.fmean(self.stages[stage])

    @property
    def recognition_ms(self) -> float:
        """Median time (ms) of describing and recognising, in the runs timed."""
        return 1e3 * statistics.median(self.recognition)


def _timed(image: np.ndarray, intrinsics, base: ModelBase, repeat: int) -> tuple[float, FrameResult]:
    """The fastest of ``repeat`` runs: its time (s) and its result."""
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        found = process_frame(image, intrinsics, base, PARAMS)
        seconds = time.perf_counter() - t0
        if seconds < best:
            best, result = seconds, found
    return best, result


def _clutter_frame(placements, seed: int, clean_conics: int, target: int):
    """A frame with about ``target`` more detected conics than the clean one: (frame, drawn, reached)."""
    drawn = max(target // 2, 1)
    best = None
    for _ in range(_CALIBRATION_ROUNDS):
        background: Background = ClutterBackground(seed=seed, ellipses=drawn, lines=0, blobs=0, ellipse_size=_ELLIPSE_SIZE)
        frame = render_frame(SCENE_INTRINSICS, placements, SETTINGS, background, seed=seed)
        reached = len(detect_conics(frame.image, SCENE_INTRINSICS, PARAMS.detector).conics) - clean_conics
        if best is None or abs(reached - target) < abs(best[2] - target):
            best = (frame, drawn, reached)
        if abs(reached - target) <= 0.1 * target:
            break
        drawn = max(int(round(drawn * target / max(reached, 1))), drawn + 1 if reached < target else 1)
    return best



def _ratio_cell(ms: float, clean_ms: float) -> str:
    """``ms`` and its ratio to ``clean_ms``, for a table cell."""
    ratio = f"{ms / clean_ms:.1f}x" if clean_ms > 0 else "-"
    return f"{ms:.1f} ({ratio})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=20, help="label scenes per level and textured frames (default 20)")
    parser.add_argument("--seed", type=int, default=7, help="scene seed (default 7)")
    parser.add_argument("--repeat", type=int, default=2, help="runs per frame, the fastest kept (default 2)")
    parser.add_argument("--bag", type=Path, default=ROOT / "bags" / "labels_still.mcap", help="the bundled bag")
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    limit_opencv_threads()
    items = [catalogue_item(n) for n in LABELS]
    with tempfile.TemporaryDirectory() as tmp:
        base = ModelBase.open(os.path.join(tmp, "models.sqlite"), writable=True)
        base.add_many([model_from_spec(s, tolerance=TOLERANCE) for name in LABELS for s in model_specs(name)])
        levels = [LevelStats("clean"), *[LevelStats(f"{n} clutter") for n in LEVELS]]
        drawn: dict[int, list[int]] = {n: [] for n in LEVELS}
        for k in range(args.frames):
            placements = still_placements(items, SCENE_INTRINSICS, np.random.default_rng([args.seed, k]), (1, 3), 65.0,
                                          (0.35, 0.7))
            present = {p.item.name for p in placements}
            frame_seed = args.seed * 100003 + k
            clean = render_frame(SCENE_INTRINSICS, placements, SETTINGS, UniformBackground(), seed=frame_seed)
            clean_conics = len(detect_conics(clean.image, SCENE_INTRINSICS, PARAMS.detector).conics)
            seconds, result = _timed(clean.image, SCENE_INTRINSICS, base, args.repeat)
            levels[0].add(seconds, result, 0, present)
            for stats, target in zip(levels[1:], LEVELS):
                frame, count, reached = _clutter_frame(placements, frame_seed, clean_conics, target)
                drawn[target].append(count)
                seconds, result = _timed(frame.image, SCENE_INTRINSICS, base, args.repeat)
                stats.add(seconds, result, reached, present)
            print(f"  {k + 1}/{args.frames} label scenes", file=sys.stderr)
        small = ModelBase.open(os.path.join(tmp, "models15.sqlite"), writable=True)
        small.add_many([model_from_spec(s, tolerance=TOLERANCE) for name in MODEL_BASE_15 for s in model_specs(name)])
        textured_frames = [scene_class("textured").render(args.seed, k) for k in range(args.frames)]
        frames_of_bag = bag_frames(args.bag)
        comparisons = []
        for models, db in ((f"{len(LABELS)} models", base), (f"{len(MODEL_BASE_15)} models", small)):
            textured, bag = LevelStats(f"textured class, {models}"), LevelStats(f"bag {args.bag.name}, {models}")
            for frame in textured_frames:
                seconds, result = _timed(frame.image, SCENE_INTRINSICS, db, args.repeat)
                textured.add(seconds, result, 0, {c.label for c in frame.truth.cards})
            for image, intrinsics in frames_of_bag:
                seconds, result = _timed(image, intrinsics, db, args.repeat)
                bag.add(seconds, result, 0, set())
            comparisons.append((textured, bag))
        base.close()
        small.close()

    print(f"bench_clutter: {args.frames} label scenes, seed {args.seed}, {len(LABELS)} models at "
          f"{100 * TOLERANCE:g} % tolerance, shipped FrameParams(), calibrated, fastest of {args.repeat} runs a frame, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    print("[time per image against clutter conics (detected beyond the clean frame's); per frame, medians: conics, "
          "descriptors, matches, hypotheses screened, poses solved; recognition: describing and recognising alone]")
    print(f"  {'level':12s} {'clutter conics':>15s} {'drawn':>6s} {'conics':>7s} {'descr.':>7s} {'matches':>8s} "
          f"{'hyps':>5s} {'poses':>6s} {'found':>9s} {'wrong':>6s} {'ms/image':>9s} {'x clean':>8s} "
          f"{'recog. ms':>10s} {'x clean':>8s}")
    clean_ms, clean_recognition_ms = levels[0].median_ms, levels[0].recognition_ms
    results: dict = {"frames": args.frames, "seed": args.seed, "models": len(LABELS), "tolerance": TOLERANCE,
                     "repeat": args.repeat, "levels": {}}
    for stats, target in zip(levels, (0, *LEVELS)):
        results["levels"][stats.name] = {
            "clutter_conics": statistics.median(stats.clutter), "clutter_conics_range": [min(stats.clutter),
                                                                                        max(stats.clutter)],
            "drawn": statistics.median(drawn[target]) if target else None,
            "conics": statistics.median(stats.conics), "descriptors": statistics.median(stats.descriptors),
            "matches": statistics.median(stats.matches), "hypotheses": statistics.median(stats.hypotheses),
            "poses": statistics.median(stats.poses), "found": stats.found, "labels": stats.labels,
            "wrong": stats.wrong, "ms_per_image": stats.median_ms, "x_clean": stats.median_ms / clean_ms,
            "recognition_ms": stats.recognition_ms, "recognition_x_clean": stats.recognition_ms / clean_recognition_ms,
            "stages_ms": {name: stats.stage_ms(name) for name in ("describe", *RECOGNITION_STAGES)},
        }
        drawn_text = f"{statistics.median(drawn[target]):6.0f}" if target else f"{'-':>6s}"
        clutter = f"{statistics.median(stats.clutter):6.0f} ({min(stats.clutter)}-{max(stats.clutter)})"
        print(f"  {stats.name:12s} {clutter:>15s} {drawn_text} {statistics.median(stats.conics):7.0f} "
              f"{statistics.median(stats.descriptors):7.0f} {statistics.median(stats.matches):8.0f} "
              f"{statistics.median(stats.hypotheses):5.0f} {statistics.median(stats.poses):6.0f} "
              f"{stats.found:4d}/{stats.labels:<4d} {stats.wrong:6d} {stats.median_ms:9.1f} "
              f"{stats.median_ms / clean_ms:8.2f} {stats.recognition_ms:10.1f} "
              f"{stats.recognition_ms / clean_recognition_ms:8.2f}")
    at_100 = levels[LEVELS.index(100) + 1]
    ratio = at_100.median_ms / clean_ms
    results["clutter_target"] = {"target": CLUTTER_TARGET, "ratio": ratio, "met": ratio <= CLUTTER_TARGET,
                                 "recognition_ratio": at_100.recognition_ms / clean_recognition_ms}
    print(f"  target: <= {CLUTTER_TARGET:g}x the clean frame at 100 clutter conics: "
          f"{'met' if ratio <= CLUTTER_TARGET else 'NOT met'} ({ratio:.2f}x; recognition alone "
          f"{at_100.recognition_ms / clean_recognition_ms:.2f}x)")
    print("[recognition per stage, mean ms per frame (x clean): describe = pairing and invariants, then "
          "RECOGNITION_STAGES]")
    names = ("describe", *RECOGNITION_STAGES)
    print(f"  {'stage':14s} " + " ".join(f"{stats.name:>15s}" for stats in levels))
    clean = levels[0]
    for name in names:
        print(f"  {name:14s} " + " ".join(f"{_ratio_cell(stats.stage_ms(name), clean.stage_ms(name)):>15s}"
                                          for stats in levels))
    totals = [sum(stats.stage_ms(name) for name in names) for stats in levels]
    print(f"  {'sum':14s} " + " ".join(f"{_ratio_cell(total, totals[0]):>15s}" for total in totals))
    for stats, total in zip(levels, totals):
        results["levels"][stats.name]["stages_sum_ms"] = total
    results["textured_vs_bag"] = []
    print("[textured background against the bundled bag, same process, same model base]")
    for number, (textured, bag) in enumerate(comparisons):
        for stats in (textured, bag):
            found = f", found {stats.found}/{stats.labels} labels" if stats.labels else ""
            print(f"  {stats.name:36s} {stats.median_ms:7.1f} ms/image, {statistics.median(stats.conics):4.0f} conics, "
                  f"{statistics.median(stats.descriptors):5.0f} descriptors a frame ({len(stats.seconds)} frames{found})")
        ratio = textured.median_ms / bag.median_ms
        target = f"; target <= {TEXTURE_TARGET:g}x: {'met' if ratio <= TEXTURE_TARGET else 'NOT met'}" if number == 0 else ""
        print(f"  textured / bag: {ratio:.2f}x{target}")
        results["textured_vs_bag"].append({
            "models": (len(LABELS), len(MODEL_BASE_15))[number],
            **{kind: {"name": stats.name, "ms_per_image": stats.median_ms, "conics": statistics.median(stats.conics),
                      "descriptors": statistics.median(stats.descriptors), "frames": len(stats.seconds),
                      "found": stats.found, "labels": stats.labels}
               for kind, stats in (("textured", textured), ("bag", bag))},
            "ratio": ratio, **({"target": TEXTURE_TARGET, "met": ratio <= TEXTURE_TARGET} if number == 0 else {})})
    report.write(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
