"""Benchmark of conic detection: fit-method comparison, accuracy and speed.

Targets (not tests), see the task notes in the report:

- ``--fits``: Taubin (``cv2.fitEllipseAMS``, and numpy Taubin), Halir-Flusser
  (``cv2.fitEllipseDirect`` and numpy), Kanatani's hyper LS on partial noisy
  arcs (30-360 deg, noise 0.1-1 px): median centre error (px) and median
  shape error (RMS distance from the true ellipse to the fitted conic, px).
- ``--scenes``: rendered 640x480 label scenes with clutter, blur and noise
  (sigma = 2 grey levels): recall of ellipses with semi-minor axis >= 8 px
  at slant <= 70 deg, precision, median centre error.
- ``--speed``: median ms per frame of edges + curves + fits (+ pair
  invariants) on one core, ratio against a baseline measured in the same run
  (``cv2.Canny`` alone on the same frames), and OpenCV contrib's
  ``cv2.ximgproc.findEllipses`` run on the same frames in a separate venv
  (``bench/.venv-contrib``, created on first use).

Run: ``.venv/bin/python bench/bench_detection.py [--fits] [--scenes] [--speed]``
(no flag: all).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from invariant_recognition.conic import Ellipse, ellipse_to_matrix, matrix_to_ellipse, sample_ellipse  # noqa: E402
from invariant_recognition.errors import GeometryError  # noqa: E402
from invariant_recognition.fitting import fit_conic, fit_matrix, geometric_distances  # noqa: E402

FIT_NAMES = ["hyper", "hyper+fb", "taubin", "ams", "direct", "direct_cv"]


def _fit(pts: np.ndarray, name: str) -> np.ndarray:
    if name == "hyper+fb":  # what fit_conic does: hyper, ellipse-only fallback
        return fit_conic(pts).matrix
    return fit_matrix(pts, name)


def compare_fits(trials: int = 200, seed: int = 7) -> dict[tuple[int, float], dict[str, tuple[float, float, float, float]]]:
    """Per cell (arc deg, noise px) and method: median centre error (px), median
    shape error (RMS distance of the true ellipse from the fitted conic, px),
    mean bias of the semi-minor axis (px, ellipse fits only) and the fraction
    of fits that are not ellipses (or fail)."""
    rng = np.random.default_rng(seed)
    table = {}
    for arc in (30, 60, 90, 180, 270, 360):
        for noise in (0.1, 0.3, 1.0):
            centre = {m: [] for m in FIT_NAMES}
            shape = {m: [] for m in FIT_NAMES}
            bias = {m: [] for m in FIT_NAMES}
            fails = {m: 0 for m in FIT_NAMES}
            for _ in range(trials):
                truth = Ellipse(320.0 + rng.uniform(-1, 1), 240.0 + rng.uniform(-1, 1), 60.0, 30.0,
                                rng.uniform(-math.pi / 2, math.pi / 2))
                start = rng.uniform(0, 2 * math.pi)
                # About one point per pixel of arc length.
                count = max(8, int(round(math.radians(arc) * 45.0)))
                pts = sample_ellipse(truth, count, start, start + math.radians(arc))
                pts = pts + rng.normal(0.0, noise, pts.shape)
                ref = sample_ellipse(truth, 360)
                for m in FIT_NAMES:
                    try:
                        mat = _fit(pts, m)
                        d = geometric_distances(mat, ref)
                        shape[m].append(float(np.sqrt(np.mean(d * d))))
                        el = matrix_to_ellipse(mat)
                        centre[m].append(math.hypot(el.cx - truth.cx, el.cy - truth.cy))
                        bias[m].append(el.b - truth.b)
                    except GeometryError:
                        fails[m] += 1
                        centre[m].append(math.inf)
                        if len(shape[m]) < len(centre[m]):
                            shape[m].append(math.inf)
            table[(arc, noise)] = {
                m: (float(np.median(centre[m])), float(np.median(shape[m])),
                    float(np.mean(bias[m])) if bias[m] else math.nan, fails[m] / trials)
                for m in FIT_NAMES
            }
    return table


def print_fit_table(table) -> None:
    print("Fit comparison: ellipse a=60 b=30 px, ~1 point/px of arc, 'centre/shape/b-bias/non-ellipse%'")
    print("  centre: median centre error px; shape: median RMS distance of the true ellipse to the fit, px;")
    print("  b-bias: mean error of the semi-minor axis, px (ellipse fits); non-ellipse: % of fits that are not")
    print("  ellipses (inf in the medians).  cv2 AMS/Direct fall back to cv2.fitEllipse above ~100 points")
    print("  in OpenCV 4.10 (opencv/opencv#28627): arcs >= 180 deg here.")
    print(f"{'arc':>4} {'noise':>5} | " + " | ".join(f"{m:>24}" for m in FIT_NAMES))
    for (arc, noise), row in table.items():
        cells = [f"{c:.3g}/{s:.3g}/{b:+.3f}/{100 * f:.0f}%" for m in FIT_NAMES for c, s, b, f in [row[m]]]
        print(f"{arc:>4} {noise:>5} | " + " | ".join(f"{x:>24}" for x in cells))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fits", action="store_true", help="compare fitting methods on partial arcs")
    parser.add_argument("--scenes", action="store_true", help="recall/precision on rendered scenes")
    parser.add_argument("--speed", action="store_true", help="per-frame timing and findEllipses comparison")
    parser.add_argument("--trials", type=int, default=200, help="trials per fit-comparison cell")
    args = parser.parse_args(argv)
    run_all = not (args.fits or args.scenes or args.speed)
    if args.fits or run_all:
        print_fit_table(compare_fits(args.trials))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
