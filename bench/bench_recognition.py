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

The model base stores each label with a relative invariant tolerance of
``--tolerance`` (default 5 %: small, thin image ellipses move the pair
invariants by a few percent; at the model base's 1 % default recall falls,
see ``--tolerance 0.01``).  Run::

    .venv/bin/python bench/bench_recognition.py [--frames 300] [--seed 11] [--tolerance 0.05]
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
from dataclasses import dataclass, field

# Small-matrix LAPACK calls (3x3 solves, inverses: thousands per frame) are
# many times slower with OpenBLAS's threads competing for two cores; the
# pipeline is single-threaded, so is the benchmark (set before numpy loads).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from invariant_recognition.camera import Intrinsics  # noqa: E402
from invariant_recognition.detector import detect_conics  # noqa: E402
from invariant_recognition.frame import FrameParams, FrameResult, process_frame  # noqa: E402
from invariant_recognition.modelbase import ModelBase, model_from_spec  # noqa: E402
from invariant_recognition.render import (  # noqa: E402
    MODEL_BASE_15,
    RenderSettings,
    make_background,
    model_specs,
    render_frame,
    still_scenes,
)
from invariant_recognition.render.ground_truth import FrameTruth  # noqa: E402

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
INTRINSICS = Intrinsics(640, 480, K)
SETTINGS = RenderSettings(blur_sigma_px=1.0, noise_sigma=2.0)
SLANT_MAX_DEG = 65.0
DISTANCE_M = (0.35, 0.7)
#: Slant bins (name, upper bound in degrees) for the recall breakdown.
SLANT_BINS = (("0-30 deg", 30.0), ("30-50 deg", 50.0), ("50-65 deg", 90.0))


@dataclass
class PassStats:
    """What one pass over the frames measured."""

    name: str
    labels: int = 0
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
        present = {c.label: c for c in truth.cards}
        self.labels += len(present)
        seen = set()
        for det in result.detections:
            if det.label not in present or det.label in seen:
                self.wrong[det.label] += 1
                self.wrong_scores.append(det.score)
                continue
            seen.add(det.label)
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
        self.missed.update(label for label in present if label not in seen)
        for label, card in present.items():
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

    def report(self, detector_s: list[float]) -> str:
        lines = [f"[{self.name}]"]
        recall = self.found / self.labels if self.labels else math.nan
        lines.append(f"  recall            {100 * recall:6.2f} %  ({self.found}/{self.labels} labels; target >= 98 %)")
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=300, help="frames to render and process (default 300)")
    parser.add_argument("--seed", type=int, default=11, help="scene seed (default 11)")
    parser.add_argument("--tolerance", type=float, default=0.05,
                        help="relative tolerance of the stored pair invariants (default 0.05)")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        base = ModelBase.open(os.path.join(tmp, "models.sqlite"), writable=True)
        base.add_many([model_from_spec(s, tolerance=args.tolerance) for name in MODEL_BASE_15 for s in model_specs(name)])
        scenes = still_scenes(list(MODEL_BASE_15), INTRINSICS, args.frames, args.seed, per_frame=(1, 3),
                              slant_max_deg=SLANT_MAX_DEG, distance_m=DISTANCE_M)
        params = FrameParams()
        calibrated, uncalibrated = PassStats("calibrated: labels and pose"), PassStats("uncalibrated: labels only")
        detector_s: list[float] = []
        start = time.perf_counter()
        for k, placements in enumerate(scenes):
            frame = render_frame(INTRINSICS, placements, SETTINGS, make_background("clutter", args.seed * 100003 + k),
                                 seed=k, index=k)
            t0 = time.perf_counter()
            detect_conics(frame.image, INTRINSICS, params.detector)
            detector_s.append(time.perf_counter() - t0)
            calibrated.add(frame.truth, process_frame(frame.image, INTRINSICS, base, params), True)
            uncalibrated.add(frame.truth, process_frame(frame.image, None, base, params), False)
            if (k + 1) % 50 == 0:
                print(f"  {k + 1}/{len(scenes)} frames ({time.perf_counter() - start:.0f} s)", file=sys.stderr)
        base.close()

    print(f"bench_recognition: {args.frames} frames, seed {args.seed}, 15 models at {100 * args.tolerance:g} % "
          f"tolerance, 1-3 labels a frame, clutter, blur {SETTINGS.blur_sigma_px} px, noise {SETTINGS.noise_sigma}, "
          f"slant <= {SLANT_MAX_DEG:g} deg, {DISTANCE_M[0]}-{DISTANCE_M[1]} m")
    print(f"  OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    print(f"  detect_conics alone: median {1e3 * np.median(detector_s):.1f} ms per frame (the baseline)")
    print(calibrated.report(detector_s))
    print(uncalibrated.report(detector_s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
