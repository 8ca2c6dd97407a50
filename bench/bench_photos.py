"""Benchmark of conic detection on real photographs with annotated ellipses.

Every image of the data folder (``bench/fetch_datasets.py`` assembles it from
``bench/datasets/ellipse_datasets.json``) goes, as the ``conic_detector``
node would see it, through :func:`invariant_recognition.detection.detector.detect_conics`
with the node's default parameters (``FrameParams().detector``; photographs
are uncalibrated, so nothing is undistorted): the image is decoded by OpenCV
(BGR, or grey as stored) and turned grey with ``cv2.cvtColor(...,
COLOR_BGR2GRAY)``, the node's conversion of ``bgr8``.  Its detections are the
conics it calls exact ellipses (``kind == "exact"``); its affine-invariant
fits of general curves make no claim to be ellipses and are left out.
OpenCV contrib's ``cv2.ximgproc.findEllipses`` (Jia et al. 2017, default
parameters) runs on the same grey image in the same process.

Both are scored at the field's criterion (``bench/_photos.py``): IoU of the
filled ellipses >= 0.8, one-to-one matches, precision, recall and F per
dataset and over all images, and wall time per image (ratio
findEllipses / ours).

AAMED (C. Meng, Z. Li, X. Bai and F. Zhou, "Arc adjacency matrix-based fast
ellipse detection", IEEE Transactions on Image Processing 29 (2020)
4406-4420) is scored on the same images from its own stored detections
(``<data>/<dataset>/aamed/<name>.fled.txt``, the results its evaluation
wrote, see ``ellipse_datasets.json``), at the same criterion, where the
manifest lists them.  Where a dataset's ``stored_only`` list names more
images of the set whose photographs are not reachable but whose ground
truth and AAMED results are, AAMED is also scored on all the images it has
results for, with and without photographs: a figure for AAMED on a larger
part of the set, that ours and findEllipses cannot be run on.  Its
F-measures as published per whole dataset are printed where
:data:`AAMED_PUBLISHED_F` has them; it is empty where the paper's table
could not be read, and the column then says so.

``--code DIR`` imports ``invariant_recognition`` from another checkout
``DIR`` (its own ``FrameParams`` defaults), to compare two versions of the
detector on the same data in one run of this script.

``cv2.ximgproc`` is in ``opencv-contrib``, which cannot share a venv with the
project's ``opencv-python-headless``: without it the bench re-runs itself in
``bench/.venv-contrib`` (the one ``bench_detection.py`` uses, created on first
use) with the repository on ``sys.path``; the detector then runs on that
venv's OpenCV, the same version as the project's.

Run: ``.venv/bin/python bench/bench_photos.py [--data bench/data] [--images N] [--verbose]``
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

from _common import ROOT, JsonReport, add_json_option, one_thread

one_thread()

import cv2  # noqa: E402
import numpy as np  # noqa: E402

if "--code" in sys.argv[:-1]:
    sys.path.insert(0, str(Path(sys.argv[sys.argv.index("--code") + 1]).resolve()))

from _photos import (  # noqa: E402
    MatchCounts, ellipse_iou, match_ellipses, parse_aamed_result, parse_ground_truth, prf, stored_result_counts,
)
from invariant_recognition.conic import Ellipse  # noqa: E402
from invariant_recognition.detection.detector import detect_conics  # noqa: E402
from invariant_recognition.frame import FrameParams  # noqa: E402

MANIFEST = ROOT / "bench" / "datasets" / "ellipse_datasets.json"

#: AAMED's published F-measure per dataset name (reference values, see the module docstring).
AAMED_PUBLISHED_F: dict[str, float] = {}


def _ours(grey: np.ndarray, params) -> tuple[list[Ellipse], float]:
    t0 = time.perf_counter()
    found = detect_conics(grey, None, params)
    ms = (time.perf_counter() - t0) * 1e3
    return [c.ellipse for c in found.conics if c.kind == "exact" and c.ellipse is not None], ms


def _find_ellipses(grey: np.ndarray) -> tuple[list[Ellipse], float]:
    t0 = time.perf_counter()
    found = cv2.ximgproc.findEllipses(grey)
    ms = (time.perf_counter() - t0) * 1e3
    rows = [] if found is None else found.reshape(-1, 6).tolist()
    # Rows are (x, y, a, b, score, angle rad) in OpenCV 4.10.
    return [Ellipse(x, y, max(a, b), min(a, b), ang if a >= b else ang + math.pi / 2)
            for x, y, a, b, _score, ang in rows if a > 0 and b > 0], ms


def _grey(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SystemExit(f"cannot decode {path}")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    return img


def _fmt(c: MatchCounts) -> str:
    s = prf(c)
    return f"P {s.precision:5.3f}  R {s.recall:5.3f}  F {s.f:5.3f}  ({c.matched}/{c.detections} det, {c.annotations} gt)"


def _describe(found: list[Ellipse], truth: list[Ellipse]) -> list[str]:
    out = []
    for e in found:
        best = max((ellipse_iou(e, t) for t in truth), default=0.0)
        out.append(f"      ({e.cx:6.1f}, {e.cy:6.1f}) a {e.a:6.1f} b {e.b:6.1f} th {e.theta:+.2f}  best IoU {best:.2f}")
    return out


def _counts(c: MatchCounts) -> dict:
    """A dataset's counts and their precision, recall and F-measure, as JSON data."""
    s = prf(c)
    return {"precision": s.precision, "recall": s.recall, "f": s.f, "matched": c.matched, "detections": c.detections,
            "annotations": c.annotations}


def run(data: Path, manifest: dict, max_images: int | None, verbose: bool) -> dict:
    """Score every dataset, print the table; returns its figures."""
    params = FrameParams().detector
    import invariant_recognition

    print(f"bench_photos  {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M UTC}  "
          f"{platform.platform()}  {os.cpu_count()} cpus  python {platform.python_version()}  "
          f"OpenCV {cv2.__version__} (contrib)")
    print(f"data {data}; detector code {Path(invariant_recognition.__file__).parent}")
    print("detections at IoU >= 0.8, one-to-one; ours: exact ellipses of detect_conics at the conic_detector "
          "node's defaults; findEllipses: default parameters; AAMED: its own stored results on the same images "
          "(images without them are left out of that column)")
    keys = ("ours", "fe", "aamed")
    total = {k: MatchCounts(0, 0, 0) for k in keys}
    aamed_images = 0
    times: dict[str, list[float]] = {"ours": [], "fe": []}
    rows = []
    for name, ds in manifest["datasets"].items():
        counts = {k: MatchCounts(0, 0, 0) for k in keys}
        ds_times: dict[str, list[float]] = {"ours": [], "fe": []}
        files = ds["files"][:max_images] if max_images else ds["files"]
        n_aamed = 0
        for f in files:
            image = data / name / "images" / f["name"]
            gt_path = data / name / "gt" / f"gt_{f['name']}.txt"
            if not image.is_file() or not gt_path.is_file():
                raise SystemExit(f"{image} or its ground truth is missing: run bench/fetch_datasets.py first")
            truth = parse_ground_truth(gt_path.read_text(), ds["gt_format"])
            grey = _grey(image)
            for key, detect in (("ours", lambda g: _ours(g, params)), ("fe", _find_ellipses)):
                found, ms = detect(grey)
                c = match_ellipses(found, truth)
                counts[key] += c
                ds_times[key].append(ms)
                if verbose:
                    print(f"    {name}/{f['name']} {key}: {_fmt(c)}, {ms:.1f} ms")
                    print(*_describe(found, truth), sep="\n") if found else None
            if "aamed" in f:
                aamed_path = data / name / "aamed" / f"{f['name']}.fled.txt"
                if not aamed_path.is_file():
                    raise SystemExit(f"{aamed_path} is missing: run bench/fetch_datasets.py first")
                found = parse_aamed_result(aamed_path.read_text())
                c = match_ellipses(found, truth)
                counts["aamed"] += c
                n_aamed += 1
                if verbose:
                    print(f"    {name}/{f['name']} aamed: {_fmt(c)}")
                    print(*_describe(found, truth), sep="\n") if found else None
        ours_ms, fe_ms = float(np.median(ds_times["ours"])), float(np.median(ds_times["fe"]))
        rows.append((name, len(files), n_aamed, counts, ours_ms, fe_ms))
        aamed_images += n_aamed
        for key in total:
            total[key] += counts[key]
        for key in times:
            times[key] += ds_times[key]
    w = 50
    print(f"\n{'dataset':12s} {'images':>6s}  {'ours':{w}s} {'findEllipses':{w}s} {'AAMED (stored results)':{w}s} "
          f"{'AAMED published F':>18s}")
    for name, n, n_aamed, counts, ours_ms, fe_ms in rows:
        ref = AAMED_PUBLISHED_F.get(name)
        aamed = f"{_fmt(counts['aamed'])} on {n_aamed}" if n_aamed else "no stored results"
        print(f"{name:12s} {n:6d}  {_fmt(counts['ours']):{w}s} {_fmt(counts['fe']):{w}s} {aamed:{w}s} "
              f"{(f'{ref:.3f}' if ref is not None else 'not found'):>18s}")
        print(f"{'':12s} {'':6s}  median {ours_ms:6.1f} ms per image{'':22s} median {fe_ms:6.1f} ms "
              f"(ratio findEllipses / ours {fe_ms / ours_ms:.2f})")
    results: dict = {"opencv": cv2.__version__, "datasets": {}}
    for name, n, n_aamed, counts, ours_ms, fe_ms in rows:
        results["datasets"][name] = {
            "images": n, "ours": _counts(counts["ours"]), "find_ellipses": _counts(counts["fe"]),
            "aamed": {**_counts(counts["aamed"]), "images": n_aamed} if n_aamed else None,
            "aamed_published_f": AAMED_PUBLISHED_F.get(name), "ours_ms": ours_ms, "find_ellipses_ms": fe_ms,
            "ratio_find_ellipses_ours": fe_ms / ours_ms}
    results["all"] = {
        "images": sum(r[1] for r in rows), "ours": _counts(total["ours"]), "find_ellipses": _counts(total["fe"]),
        "aamed": {**_counts(total["aamed"]), "images": aamed_images} if aamed_images else None,
        "ours_ms": float(np.median(times["ours"])), "find_ellipses_ms": float(np.median(times["fe"])),
        "ratio_find_ellipses_ours": float(np.median(times["fe"]) / np.median(times["ours"]))}
    aamed = f"{_fmt(total['aamed'])} on {aamed_images}" if aamed_images else "no stored results"
    print(f"{'all':12s} {sum(r[1] for r in rows):6d}  {_fmt(total['ours']):{w}s} {_fmt(total['fe']):{w}s} {aamed:{w}s}")
    print(f"{'':12s} {'':6s}  median {np.median(times['ours']):6.1f} ms per image{'':22s} "
          f"median {np.median(times['fe']):6.1f} ms (ratio {np.median(times['fe']) / np.median(times['ours']):.2f})")
    if not AAMED_PUBLISHED_F:
        print("AAMED published F: not found here (neither the paper's tables nor a copy of them in the AAMED "
              "repository or elsewhere could be read)")
    results["aamed_stored_only"] = _print_stored_only(data, manifest)
    return results


def _print_stored_only(data: Path, manifest: dict) -> dict:
    """AAMED per dataset on every image whose stored results the manifest lists, photographed or not; returns them.

    A dataset whose stored files are not all assembled is reported as such (the first missing file), not counted.
    """
    out: dict[str, dict] = {}
    for name, ds in manifest["datasets"].items():
        extra = [f["name"] for f in ds.get("stored_only", [])]
        if not extra:
            continue
        shot = [f["name"] for f in ds["files"] if "aamed" in f]
        try:
            counts = stored_result_counts(data, name, shot + extra, ds["gt_format"])
        except FileNotFoundError as exc:
            print(f"AAMED's stored results on the {len(shot) + len(extra)} images of {name}: not measured ({exc})")
            out[name] = {"missing": str(exc)}
            continue
        print(f"AAMED's stored results on {len(shot) + len(extra)} images of {name} ({len(shot)} photographed, "
              f"{len(extra)} whose photographs are not reachable): {_fmt(counts)}")
        out[name] = {**_counts(counts), "images": len(shot) + len(extra), "photographed": len(shot)}
    return out


def _reexec_in_contrib_venv() -> None:
    from bench_detection import _contrib_python  # the venv bench_detection creates and uses

    import subprocess

    python = _contrib_python()
    if python is None:
        raise SystemExit("cv2.ximgproc is missing and bench/.venv-contrib cannot be made")
    # The node's defaults come from invariant_recognition.frame, which needs PyYAML.
    if subprocess.run([str(python), "-c", "import yaml"], capture_output=True).returncode != 0:
        subprocess.run([str(python), "-m", "pip", "install", "-q", "PyYAML==6.0.4"], check=True)
    os.execv(str(python), [str(python), __file__, *sys.argv[1:]])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT / "bench" / "data", help="data folder (bench/fetch_datasets.py)")
    ap.add_argument("--manifest", type=Path, default=MANIFEST)
    ap.add_argument("--images", type=int, default=None, help="at most this many images per dataset")
    ap.add_argument("--verbose", action="store_true", help="per image: scores and every detection's best IoU")
    ap.add_argument("--code", type=Path, default=None,
                    help="import invariant_recognition from this checkout instead of this one")
    add_json_option(ap)
    args = ap.parse_args(argv)
    report = JsonReport.start(__file__, args)
    if not hasattr(cv2, "ximgproc"):
        _reexec_in_contrib_venv()
    report.write(run(args.data, json.loads(args.manifest.read_text()), args.images, args.verbose))
    return 0


if __name__ == "__main__":
    sys.exit(main())
