"""Benchmark of the conic detector's CPU time per image where it grows: real photographs and clutter.

:func:`invariant_recognition.detection.detector.detect_conics` at the
node's defaults (``FrameParams().detector``) on three sets of images, in
one process:

1. **Photographs**: every image of the data folder of ``bench_photos.py``
   (``bench/fetch_datasets.py`` assembles it), decoded and turned grey as
   there, uncalibrated.
2. **Bundled bag**: the images of ``bags/labels_still.mcap`` with their
   camera info.
3. **Clutter**: ``--frames`` label scenes of ``bench_clutter.py``'s kind
   (1-3 labels of ``MODEL_BASE_15``, 640x480, f = 600 px), rendered clean
   and with ``ClutterBackground`` distractor ellipses behind the cards at
   each count of :data:`DRAWN` (the conics then found are printed).

Each image is timed (the fastest of ``--repeat`` runs, single-threaded)
on the shipped path and on the reference path, where the detector's
compiled kernels for linking (``_curve_kernel``), sub-pixel edgels
(``_subpixel_kernel``), facing bands (``_band_kernel``) and the thin-ellipse model's coverage
(``_coverage_kernel``) are switched off and their numpy/Python references
run; the two must find the same conics (checked, to ``_SAME_PX`` on
centres and axes).  Printed per set: median ms per image on both paths and
their ratio, the detector's own stage timings (edges, curves, fits, median
ms), and for clutter each level's ratio to the clean frames.

``--code DIR`` imports ``invariant_recognition`` from another checkout
(built in place), to time an older version of the detector on the same
images; where that version has no such kernels, only its shipped path is
timed.

Run: ``.venv/bin/python bench/bench_detection_cost.py [--frames 8] [--repeat 3] [--data bench/data]``
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from contextlib import ExitStack
from pathlib import Path

from _common import ROOT, JsonReport, LoadAverage, add_json_option, bag_frames, one_thread, scene_camera

one_thread()

if "--code" in sys.argv[:-1]:
    sys.path.insert(0, str(Path(sys.argv[sys.argv.index("--code") + 1]).resolve()))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from invariant_recognition.detection import curves, edges  # noqa: E402
from invariant_recognition.detection.detector import curvature, needles  # noqa: E402
from invariant_recognition.detection.detector import detect_conics  # noqa: E402
from invariant_recognition.frame import FrameParams  # noqa: E402
from invariant_recognition.render import (  # noqa: E402
    MODEL_BASE_15,
    ClutterBackground,
    RenderSettings,
    UniformBackground,
    catalogue_item,
    render_frame,
    still_placements,
)
from invariant_recognition.threads import limit_opencv_threads  # noqa: E402

#: Distractor ellipses drawn behind the cards, per clutter level (0: the clean frame).
DRAWN = (0, 25, 50, 100)
#: Largest difference (px) of centre or semi-axes for two paths' conics to count as the same.
_SAME_PX = 1e-6
_PARAMS = FrameParams().detector
_SETTINGS = RenderSettings(supersampling=4, blur_sigma_px=1.0, noise_sigma=2.0)
_ELLIPSE_SIZE = (0.008, 0.03)


#: The detector's modules with a compiled kernel and its numpy/Python reference.
_SWITCHED = (curves, edges, curvature, needles)


def _switches_present() -> bool:
    return all(hasattr(module, "use_compiled_kernel") for module in _SWITCHED)


def _timed(image: np.ndarray, intrinsics, repeat: int, reference: bool):
    """The fastest of ``repeat`` detections: (ms, result), on the reference path when ``reference``."""
    best, result = float("inf"), None
    with ExitStack() as stack:
        if reference:
            for module in _SWITCHED:
                stack.enter_context(module.use_compiled_kernel(False))
        for _ in range(repeat):
            t0 = time.perf_counter()
            found = detect_conics(image, intrinsics, _PARAMS)
            ms = (time.perf_counter() - t0) * 1e3
            if ms < best:
                best, result = ms, found
    return best, result


def _same_conics(a, b) -> bool:
    ea, eb = [c.ellipse for c in a.conics], [c.ellipse for c in b.conics]
    if len(ea) != len(eb):
        return False
    for x, y in zip(ea, eb):
        if x is None or y is None:
            if x is not y:
                return False
            continue
        if max(abs(x.cx - y.cx), abs(x.cy - y.cy), abs(x.a - y.a), abs(x.b - y.b)) > _SAME_PX:
            return False
    return True


class _SetStats:
    """Per-image timings of one set of images on both paths."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.shipped: list[float] = []
        self.reference: list[float] = []
        self.stages: dict[str, list[float]] = {}
        self.conics: list[int] = []
        self.differ = 0

    def add(self, image: np.ndarray, intrinsics, repeat: int, compare: bool) -> None:
        ms, result = _timed(image, intrinsics, repeat, reference=False)
        self.shipped.append(ms)
        self.conics.append(len(result.conics))
        for stage in ("edges", "curves", "fits"):
            self.stages.setdefault(stage, []).append(result.timings_ms[stage])
        if compare:
            ref_ms, ref = _timed(image, intrinsics, repeat, reference=True)
            self.reference.append(ref_ms)
            self.differ += not _same_conics(result, ref)

    def row(self, clean_ms: float | None) -> dict:
        out = {"set": self.name, "images": len(self.shipped), "ms": statistics.median(self.shipped),
               "conics": statistics.median(self.conics),
               "stages_ms": {k: statistics.median(v) for k, v in self.stages.items()}}
        if self.reference:
            out["reference_ms"] = statistics.median(self.reference)
            out["reference_ratio"] = out["reference_ms"] / out["ms"]
            out["differing_images"] = self.differ
        if clean_ms:
            out["ratio_to_clean"] = out["ms"] / clean_ms
        return out


def _print_row(row: dict) -> None:
    stages = " ".join(f"{k} {v:5.1f}" for k, v in row["stages_ms"].items())
    ref = (f"{row['reference_ms']:7.1f} {row['reference_ratio']:5.2f}x  {row['differing_images']:3d}"
           if "reference_ms" in row else f"{'-':>7s} {'-':>6s} {'-':>4s}")
    clean = f"{row['ratio_to_clean']:5.2f}x" if "ratio_to_clean" in row else "     -"
    print(f"  {row['set']:16s} {row['images']:4d} {row['conics']:7.0f} {row['ms']:8.1f} {ref}  {clean}   {stages}")


def _photos(data: Path) -> list[np.ndarray]:
    out = []
    for path in sorted(data.glob("*/images/*")):
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            continue
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
        out.append(img)
    return out



def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=ROOT / "bench" / "data", help="photographs (bench_photos' folder)")
    parser.add_argument("--bag", type=Path, default=ROOT / "bags" / "labels_still.mcap", help="the bundled bag")
    parser.add_argument("--frames", type=int, default=8, help="label scenes per clutter level (default 8)")
    parser.add_argument("--seed", type=int, default=7, help="scene seed (default 7)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per image, the fastest kept (default 3)")
    parser.add_argument("--code", type=Path, help="import invariant_recognition from this checkout")
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    limit_opencv_threads()
    compare = _switches_present()
    load = LoadAverage.now()
    print(f"bench_detection_cost: detect_conics at FrameParams().detector, fastest of {args.repeat} runs per image; "
          f"load {load.one:.2f} {load.five:.2f} {load.fifteen:.2f}"
          + ("" if compare else "; this code has no kernel switches, shipped path only"))
    print(f"  {'set':16s} {'imgs':>4s} {'conics':>7s} {'ms':>8s} {'ref ms':>7s} {'ratio':>6s} {'diff':>4s}  "
          f"{'/clean':>6s}   stage medians (ms)")
    rows = []
    photos = _photos(args.data)
    if photos:
        stats = _SetStats("photographs")
        for img in photos:
            stats.add(img, None, args.repeat, compare)
        rows.append(stats.row(None))
        _print_row(rows[-1])
    else:
        print(f"  photographs: none in {args.data} (run bench/fetch_datasets.py)")
    if args.bag.exists():
        stats = _SetStats("bag")
        for img, intr in bag_frames(args.bag):
            stats.add(img, intr, args.repeat, compare)
        rows.append(stats.row(None))
        _print_row(rows[-1])
    intr = scene_camera()
    items = [catalogue_item(n) for n in MODEL_BASE_15]
    levels = [_SetStats("clean" if n == 0 else f"{n} drawn") for n in DRAWN]
    for k in range(args.frames):
        placements = still_placements(items, intr, np.random.default_rng([args.seed, k]), (1, 3), 65.0, (0.35, 0.7))
        for n, stats in zip(DRAWN, levels):
            seed = args.seed * 1000 + k
            background = (UniformBackground() if n == 0 else
                          ClutterBackground(seed=seed, ellipses=n, lines=0, blobs=0, ellipse_size=_ELLIPSE_SIZE))
            frame = render_frame(intr, placements, _SETTINGS, background, seed=seed)
            stats.add(frame.image, intr, args.repeat, compare)
    clean_ms = statistics.median(levels[0].shipped)
    for stats in levels:
        rows.append(stats.row(clean_ms))
        _print_row(rows[-1])
    differ = sum(r.get("differing_images", 0) for r in rows)
    if compare:
        print(f"  images whose conics differ between the paths: {differ}")
    report.write({"load": list(load), "compared": compare, "sets": rows, "differing_images": differ})
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
