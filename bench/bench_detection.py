"""Benchmark of conic detection: fit-method comparison, accuracy and speed.

Targets (not tests; each mode prints whether it meets its own):

- ``--fits``: Taubin (``cv2.fitEllipseAMS``, and numpy Taubin), Halir-Flusser
  (``cv2.fitEllipseDirect`` and numpy), Kanatani's hyper LS on partial noisy
  arcs (30-360 deg, noise 0.1-1 px): median centre error (px) and median
  shape error (RMS distance from the true ellipse to the fitted conic, px).
- ``--scenes``: rendered 640x480 label scenes with clutter, blur and noise
  (sigma = 2 grey levels): recall of ellipses with semi-minor axis >= 8 px
  at slant <= 70 deg, precision, median centre error, shape error, and
  recall of all ellipses by semi-minor axis bins (1-1.5-2-3-5-8 px).
- ``--speed``: median ms per frame of edges + curves + fits (+ pair
  invariants) on one core, ratio against a baseline measured in the same run
  (``cv2.Canny`` alone on the same frames), and OpenCV contrib's
  ``cv2.ximgproc.findEllipses`` run on the same frames in a separate venv
  (``bench/.venv-contrib``, created on first use), wall and CPU time.  ``--passes N`` times
  every frame N times and keeps its fastest pass, ours and findEllipses
  alike (on a machine other work is using, that work only adds time).

  ``--speed`` also prints where the time goes (see ``_print_floor``): the
  time inside the OpenCV calls detect_conics makes, its Python-level calls
  per frame, and the time without curvature correction, duplicate merging
  and invariant fits; and the same frames fitted by the numpy reference
  instead of the compiled kernel (``fitting.use_compiled_kernel(False)``),
  frame by frame alongside, with the ratio of the two.

- ``--profile``: the functions detect_conics spends most time in (cProfile,
  own time per frame), to see where the remaining time goes.
- ``--clutter``: the detection part of ``bench_clutter.py``: its label
  scenes (``--frames`` of them, seed ``--seed``), clean and with 50, 100 and
  200 clutter conics (the same frames, built by its code), and the CPU time
  of ``detect_conics`` per frame at the shipped defaults (fastest of
  ``--passes``), with its stages, against the clean frame in the same run;
  and the same with the numpy reference of the fits instead of the
  compiled kernel, alongside.

Run: ``.venv/bin/python bench/bench_detection.py [--fits] [--scenes] [--speed [--passes N]] [--profile]
[--clutter [--frames N] [--seed S]]`` (no flag: all but ``--profile`` and ``--clutter``).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from _common import JsonReport, add_json_option, centred_camera, one_thread, render_settings

one_thread()  # one core: OpenBLAS's thread pool makes every small LAPACK call slower

import numpy as np  # noqa: E402

from invariant_recognition.conic import Ellipse, matrix_to_ellipse, sample_ellipse  # noqa: E402
from invariant_recognition.errors import GeometryError  # noqa: E402
from invariant_recognition.detection.fitting import fit_conic, fit_matrix, geometric_distances  # noqa: E402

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


def fit_results(table) -> list[dict]:
    """The fit comparison as records: per cell and method the four figures :func:`compare_fits` gives."""
    return [{"arc_deg": arc, "noise_px": noise,
             **{m: {"centre_px": c, "shape_px": sh, "b_bias_px": b, "non_ellipse": f} for m, (c, sh, b, f) in row.items()}}
            for (arc, noise), row in table.items()]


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


SLANT_MAX_DEG = 70.0
MIN_MINOR_PX = 8.0
#: Bins of the true semi-minor axis (px at 640x480; scaled with ``min_minor_px``) for the recall by size.
MINOR_BINS_PX = np.array([1.0, 1.5, 2.0, 3.0, 5.0, 8.0, np.inf])


def render_scenes(n_frames: int, seed: int = 11, scale: int = 1):
    """Rendered label scenes over clutter, noise 2 grey levels.

    ``scale`` 1: 640x480, blur 0.7 px, f = 600 px; ``scale`` 2: the same
    views at 1280x960 (focal length and blur doubled) for the scale-aware
    edge mode.  Returns a list of ``RenderedFrame`` (image + exact ground
    truth).
    """
    from invariant_recognition.render import LABEL_NAMES, ClutterBackground, render_frame, still_scenes

    intr = centred_camera(scale)
    scenes = still_scenes(list(LABEL_NAMES), intr, n_frames, seed, per_frame=(1, 3),
                          slant_max_deg=SLANT_MAX_DEG, distance_m=(0.35, 0.8))
    settings = render_settings(blur_sigma_px=0.7 * scale, supersampling=4 if scale == 1 else 2)
    return [render_frame(intr, pl, settings, ClutterBackground(seed=seed * 1000 + k), seed=k, index=k)
            for k, pl in enumerate(scenes)]


def _on_card(poly: np.ndarray, ellipse: Ellipse, margin_px: float = 3.0) -> bool:
    """True when (95 % of) the whole ``ellipse`` lies inside the card polygon, ``margin_px`` clear of its border.

    Inside a card every true ellipse is in the ground truth; a clutter
    ellipse partly hidden by a card always shows a part outside it.
    """
    import cv2

    contour = poly.astype(np.float32).reshape(-1, 1, 2)
    pts = sample_ellipse(ellipse, 48)
    inside = [cv2.pointPolygonTest(contour, (float(x), float(y)), True) >= margin_px for x, y in pts]
    return float(np.mean(inside)) >= 0.95


def _matches(truth: Ellipse, found: Ellipse) -> bool:
    """Same ellipse: centre within 2 px and 0.25 b, axes within 10 %."""
    tol = max(2.0, 0.0) if truth.b >= 8 else 2.0
    return (math.hypot(truth.cx - found.cx, truth.cy - found.cy) <= min(tol, 0.25 * truth.b + 1)
            and abs(found.a - truth.a) <= 0.1 * truth.a and abs(found.b - truth.b) <= 0.1 * truth.b)


def score_scenes(frames, found_per_frame: list[list[Ellipse]], min_minor_px: float = MIN_MINOR_PX) -> dict[str, float]:
    """Recall, precision and centre errors of detected ellipses against ground truth.

    Targets: card conics with ``exact`` truth, an image ellipse with
    semi-minor axis >= 8 px, slant <= 70 deg and visible fraction >= 0.98.
    Recall: share of targets matched by a detection.  Precision: share of
    the detections lying wholly on a card (see :func:`_on_card`) that match
    a card conic (of any size).  Detections elsewhere (the clutter drawn by
    the background has real ellipses) are counted separately.
    """
    targets = hits = 0
    on_card = correct = off_card = 0
    centre_err: list[float] = []
    shape_err: list[float] = []
    bin_targets = [0] * (len(MINOR_BINS_PX) - 1)
    bin_hits = [0] * (len(MINOR_BINS_PX) - 1)
    for frame, found in zip(frames, found_per_frame):
        for card in frame.truth.cards:
            for ct in card.conics:
                if ct.ellipse is None or not ct.exact:
                    continue
                if card.pose.slant_deg > SLANT_MAX_DEG or ct.visible_fraction < 0.98:
                    continue
                k = int(np.searchsorted(MINOR_BINS_PX, ct.ellipse.b * MINOR_BINS_PX[-2] / min_minor_px, "right")) - 1
                if 0 <= k < len(bin_targets):
                    bin_targets[k] += 1
                    bin_hits[k] += any(_matches(ct.ellipse, e) for e in found)
                if ct.ellipse.b < min_minor_px:
                    continue
                targets += 1
                best = [e for e in found if _matches(ct.ellipse, e)]
                if best:
                    hits += 1
                    centre_err.append(min(math.hypot(e.cx - ct.ellipse.cx, e.cy - ct.ellipse.cy) for e in best))
                    shape_err.append(min(_shape_error(e, ct.ellipse) for e in best))
        for e in found:
            cards = [card for card in frame.truth.cards if _on_card(card.corners_px, e)]
            if not cards:
                off_card += 1
                continue
            on_card += 1
            if any(_matches(ct.ellipse, e) for card in cards for ct in card.conics if ct.ellipse is not None):
                correct += 1
    recall = hits / targets if targets else math.nan
    precision = correct / on_card if on_card else math.nan
    f1 = 2 * recall * precision / (recall + precision) if recall + precision > 0 else 0.0
    return {
        "targets": targets, "recall": recall, "precision": precision, "f1": f1,
        "on_card": on_card, "off_card": off_card,
        "centre_median": float(np.median(centre_err)) if centre_err else math.nan,
        "centre_p90": float(np.percentile(centre_err, 90)) if centre_err else math.nan,
        "shape_median": float(np.median(shape_err)) if shape_err else math.nan,
        "shape_p90": float(np.percentile(shape_err, 90)) if shape_err else math.nan,
        "bins": [(lo * min_minor_px / MINOR_BINS_PX[-2], hi * min_minor_px / MINOR_BINS_PX[-2], t, h)
                 for lo, hi, t, h in zip(MINOR_BINS_PX[:-1], MINOR_BINS_PX[1:], bin_targets, bin_hits)],
    }


def score_results(s: dict) -> dict:
    """A :func:`score_scenes` result as JSON data (the bins as records)."""
    return {**{k: v for k, v in s.items() if k != "bins"},
            "bins": [{"b_low_px": lo, "b_high_px": hi, "targets": t, "hits": h} for lo, hi, t, h in s["bins"]]}


def _print_score(name: str, s: dict[str, float]) -> None:
    print(f"  {name}: recall {100 * s['recall']:.1f} % (target >= 98 %), precision {100 * s['precision']:.1f} % "
          f"(target >= 95 %; {s['on_card']} detections wholly on cards, {s['off_card']} elsewhere), "
          f"F1 {s['f1']:.3f}")
    print(f"  {name}: centre error median {s['centre_median']:.3f} px (target <= 0.2), "
          f"90th percentile {s['centre_p90']:.3f} px; shape error (RMS distance of the true ellipse "
          f"from the detected one) median {s['shape_median']:.4f} px, 90th percentile {s['shape_p90']:.4f} px")
    cells = [f"[{lo:g}, {hi:g}) {h}/{t}" + (f" {100 * h / t:.0f} %" if t else "") for lo, hi, t, h in s["bins"]]
    print(f"  {name}: recall by true semi-minor axis b (px; all sizes, same slant/visibility): " + ", ".join(cells))


def _shape_error(found: Ellipse, truth: Ellipse) -> float:
    """RMS distance (px) of 200 points of the true ellipse from the ``found`` one."""
    from invariant_recognition.conic import ellipse_to_matrix

    d = geometric_distances(ellipse_to_matrix(found), sample_ellipse(truth, 200))
    return float(np.sqrt(np.mean(d * d)))


def _exact_ellipses(det) -> list[Ellipse]:
    return [c.ellipse for c in det.conics if c.kind == "exact" and c.ellipse is not None]


def run_scenes(n_frames: int) -> dict:
    from invariant_recognition.detection.detector import detect_conics

    frames = render_scenes(n_frames)
    found = [_exact_ellipses(detect_conics(f.image, f.truth.intrinsics)) for f in frames]
    s = score_scenes(frames, found)
    print(f"Scenes: {n_frames} frames 640x480, labels over clutter, blur 0.7 px, noise sigma 2 grey levels")
    print(f"  targets (exact, b >= {MIN_MINOR_PX} px, slant <= {SLANT_MAX_DEG} deg, >= 98 % visible): {s['targets']}")
    _print_score("detect_conics", s)
    out = {"frames": n_frames, "detect_conics": score_results(s)}
    big = render_scenes(max(n_frames // 2, 1), scale=2)
    t0 = time.perf_counter()
    found = [_exact_ellipses(detect_conics(f.image, f.truth.intrinsics)) for f in big]
    ms = (time.perf_counter() - t0) / len(big) * 1e3
    s = score_scenes(big, found, min_minor_px=2 * MIN_MINOR_PX)
    print(f"Scale-aware mode: {len(big)} of the same views at 1280x960 (blur 1.4 px, b >= {2 * MIN_MINOR_PX} px): "
          f"{s['targets']} targets, {ms:.1f} ms per frame")
    _print_score("detect_conics", s)
    out["scale_aware"] = {"frames": len(big), "ms_per_frame": ms, "detect_conics": score_results(s)}
    return out


_CONTRIB_SCRIPT = r"""
import json, sys, time
import cv2, numpy as np
cv2.setNumThreads(1)
data = np.load(sys.argv[1])
frames = data["frames"]
passes = int(sys.argv[2])
out = {"ellipses": [], "version": cv2.__version__}
for key in ("ms", "canny_ms", "cpu_ms", "canny_cpu_ms"):
    out[key] = [float("inf")] * len(frames)
for n in range(passes):  # per frame the fastest pass
    for i, img in enumerate(frames):
        t0, c0 = time.perf_counter(), time.process_time()
        cv2.Canny(cv2.GaussianBlur(img, (0, 0), 1.0), 20, 50, L2gradient=True)
        t1, c1 = time.perf_counter(), time.process_time()
        found = cv2.ximgproc.findEllipses(img)
        t2, c2 = time.perf_counter(), time.process_time()
        for key, value in (("canny_ms", t1 - t0), ("ms", t2 - t1), ("canny_cpu_ms", c1 - c0), ("cpu_ms", c2 - c1)):
            out[key][i] = min(out[key][i], value * 1e3)
        if n == 0:
            out["ellipses"].append([] if found is None else found.reshape(-1, 6).tolist())
json.dump(out, sys.stdout)
"""

CONTRIB_VENV = Path(__file__).resolve().parent / ".venv-contrib"
CONTRIB_PACKAGES = ["numpy==1.26.4", "opencv-contrib-python-headless==4.10.0.84"]


def _contrib_python() -> Path | None:
    """Python of bench/.venv-contrib (created on first use), or None if it cannot be made."""
    import subprocess

    python = CONTRIB_VENV / "bin" / "python"
    if not python.exists():
        print(f"  creating {CONTRIB_VENV} with {' '.join(CONTRIB_PACKAGES)} ...", flush=True)
        try:
            subprocess.run([sys.executable, "-m", "venv", str(CONTRIB_VENV)], check=True)
            subprocess.run([str(python), "-m", "pip", "install", "-q", *CONTRIB_PACKAGES], check=True)
        except (subprocess.CalledProcessError, OSError) as exc:
            print(f"  cannot create the contrib venv: {exc}")
            return None
    return python


def _find_ellipses(frames, passes: int = 1) -> dict | None:
    """Run cv2.ximgproc.findEllipses on the frames in the contrib venv (per frame the fastest of ``passes``)."""
    import json
    import subprocess
    import tempfile

    python = _contrib_python()
    if python is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / "frames.npz"
        script = Path(tmp) / "find_ellipses.py"
        np.savez(npz, frames=np.stack([f.image for f in frames]))
        script.write_text(_CONTRIB_SCRIPT)
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
        proc = subprocess.run([str(python), str(script), str(npz), str(passes)], capture_output=True, text=True,
                              env=env)
    if proc.returncode != 0:
        print(f"  findEllipses run failed: {proc.stderr.strip()[-500:]}")
        return None
    return json.loads(proc.stdout)


def _pair_invariants(conics: np.ndarray) -> np.ndarray:
    """(k, k) ``I[i, j] = Tr(C_i^-1 C_j)`` with every conic at det 1, all pairs at once.

    ``(I[i, j], I[j, i])`` are the pair invariants of
    :func:`invariant_recognition.invariants.projective.conic_pair_invariants`.
    """
    if len(conics) < 2:
        return np.zeros((len(conics), len(conics)))
    det = np.linalg.det(conics)
    unit = conics / np.cbrt(det)[:, None, None]
    inv = np.linalg.inv(unit)
    return np.einsum("iab,jba->ij", inv, unit)


def run_speed(n_frames: int, passes: int = 1) -> dict:
    import cv2

    from invariant_recognition.detection.detector import detect_conics
    from invariant_recognition.detection.fitting import kernel_available, use_compiled_kernel
    from invariant_recognition.invariants.projective import conic_pair_invariants

    cv2.setNumThreads(1)
    frames = render_scenes(n_frames)
    for f in frames[:3]:  # warm-up
        detect_conics(f.image, f.truth.intrinsics)
    # Per frame and measured quantity: the fastest of the passes (other load on the machine only adds time).
    stages: dict[str, np.ndarray] = {}
    baseline, inv_ms, cpu_ms, base_cpu = (np.full(n_frames, np.inf) for _ in range(4))
    numpy_cpu, numpy_fits = np.full(n_frames, np.inf), np.full(n_frames, np.inf)
    found: list[list[Ellipse]] = []
    for n in range(passes):
        for i, f in enumerate(frames):
            t0, c0 = time.perf_counter(), time.process_time()
            cv2.Canny(cv2.GaussianBlur(f.image, (0, 0), 1.0), 20, 50, L2gradient=True)
            baseline[i] = min(baseline[i], (time.perf_counter() - t0) * 1e3)
            base_cpu[i] = min(base_cpu[i], (time.process_time() - c0) * 1e3)
            c0 = time.process_time()
            det = detect_conics(f.image, f.truth.intrinsics)
            cpu_ms[i] = min(cpu_ms[i], (time.process_time() - c0) * 1e3)
            for k, v in det.timings_ms.items():
                stage = stages.setdefault(k, np.full(n_frames, np.inf))
                stage[i] = min(stage[i], v)
            with use_compiled_kernel(False):  # the numpy reference of the fits, on the same frame
                c0 = time.process_time()
                ref = detect_conics(f.image, f.truth.intrinsics)
                numpy_cpu[i] = min(numpy_cpu[i], (time.process_time() - c0) * 1e3)
                numpy_fits[i] = min(numpy_fits[i], ref.timings_ms["fits"])
            t1 = time.perf_counter()
            pair = _pair_invariants(np.array([c.matrix for c in det.exact]).reshape(-1, 3, 3))
            inv_ms[i] = min(inv_ms[i], (time.perf_counter() - t1) * 1e3)
            if n == 0:
                if len(det.exact) >= 2:  # same numbers as the package's per-pair function
                    ref = conic_pair_invariants(det.exact[0].matrix, det.exact[1].matrix)
                    assert np.allclose(pair[0, 1], ref[0], rtol=1e-9) and np.allclose(pair[1, 0], ref[1], rtol=1e-9)
                found.append(_exact_ellipses(det))
    total = stages["total"] + inv_ms
    base = float(np.median(baseline))
    out: dict = {
        "frames": n_frames, "passes": passes,
        "stages_ms": {k: float(np.median(stages[k])) for k in ("edges", "curves", "undistort", "fits")},
        "pair_invariants_ms": float(np.median(inv_ms)), "total_ms": float(np.median(total)),
        "total_p90_ms": float(np.percentile(total, 90)), "baseline_ms": base,
        "ratio_total_baseline": float(np.median(total)) / base,
        "cpu_ms": float(np.median(cpu_ms)), "baseline_cpu_ms": float(np.median(base_cpu)),
        "ratio_cpu": float(np.median(cpu_ms) / np.median(base_cpu)), "load_now": os.getloadavg()[0],
        "kernel_built": kernel_available(), "numpy_fits_ms": float(np.median(numpy_fits)),
        "numpy_cpu_ms": float(np.median(numpy_cpu)),
        "ratio_kernel_numpy_fits": float(np.median(stages["fits"]) / np.median(numpy_fits)),
        "ratio_kernel_numpy_cpu": float(np.median(cpu_ms) / np.median(numpy_cpu)),
    }
    print(f"Speed: {n_frames} rendered 640x480 frames, one core (cv2.setNumThreads(1), OPENBLAS_NUM_THREADS=1)"
          + (f"; per frame the fastest of {passes} passes (ours and findEllipses alike)" if passes > 1 else ""))
    for k in ("edges", "curves", "undistort", "fits"):
        print(f"  {k:>10}: median {np.median(stages[k]):6.2f} ms")
    print(f"  {'pair inv.':>10}: median {np.median(inv_ms):6.2f} ms")
    print(f"  {'total':>10}: median {np.median(total):6.2f} ms (target <= 6 ms), 90th percentile "
          f"{np.percentile(total, 90):.2f} ms")
    print(f"  baseline (GaussianBlur + cv2.Canny, same frames, same process): median {base:.2f} ms; "
          f"ratio total / baseline = {np.median(total) / base:.1f}")
    print(f"  CPU time (time.process_time, less sensitive to other load on the machine): detect_conics median "
          f"{np.median(cpu_ms):.2f} ms, baseline {np.median(base_cpu):.2f} ms, ratio "
          f"{np.median(cpu_ms) / np.median(base_cpu):.1f}; load average now {out['load_now']:.1f} on "
          f"{os.cpu_count()} cores")
    print(f"  fits by the numpy reference instead of the compiled kernel (kernel built: {kernel_available()}), "
          f"same frames alongside: fits median {np.median(numpy_fits):.2f} ms, detect_conics CPU median "
          f"{np.median(numpy_cpu):.2f} ms; ratio kernel / numpy: fits {np.median(stages['fits']) / np.median(numpy_fits):.2f}, "
          f"detect_conics CPU {np.median(cpu_ms) / np.median(numpy_cpu):.2f}")
    ours = score_scenes(frames, found)
    _print_score("detect_conics", ours)
    out["detect_conics"] = score_results(ours)
    out["floor"] = _print_floor(frames, passes)
    fe = _find_ellipses(frames, passes)
    if fe is None:
        return out
    # Rows are (x, y, a, b, score, angle rad): checked on drawn ellipses (the
    # docstring's "radius, score" order is not what 4.10 returns).
    fe_found = [[Ellipse(x, y, max(a, b), min(a, b), ang if a >= b else ang + math.pi / 2)
                 for x, y, a, b, _score, ang in rows if a > 0 and b > 0]
                for rows in fe["ellipses"]]
    fe_ms, fe_base = float(np.median(fe["ms"])), float(np.median(fe["canny_ms"]))
    print(f"  cv2.ximgproc.findEllipses (opencv-contrib {fe['version']}, default parameters, bench/.venv-contrib): "
          f"median {fe_ms:.2f} ms, its process's Canny baseline {fe_base:.2f} ms, ratio {fe_ms / fe_base:.1f}")
    print(f"  time ratio findEllipses / detect_conics (each against its own Canny baseline): "
          f"{(fe_ms / fe_base) / (np.median(total) / base):.2f}; raw: {fe_ms / np.median(total):.2f}")
    fe_cpu = float(np.median(fe["cpu_ms"]))
    print(f"  CPU time: findEllipses median {fe_cpu:.2f} ms, its Canny baseline {np.median(fe['canny_cpu_ms']):.2f} ms; "
          f"ratio findEllipses / detect_conics {fe_cpu / np.median(cpu_ms):.2f}")
    fe_score = score_scenes(frames, fe_found)
    _print_score("findEllipses", fe_score)
    out["find_ellipses"] = {
        "version": fe["version"], "ms": fe_ms, "canny_ms": fe_base, "ratio_canny": fe_ms / fe_base,
        "ratio_to_ours_each_against_canny": (fe_ms / fe_base) / (np.median(total) / base),
        "ratio_to_ours_raw": fe_ms / np.median(total), "cpu_ms": fe_cpu,
        "canny_cpu_ms": float(np.median(fe["canny_cpu_ms"])), "ratio_cpu_to_ours": fe_cpu / np.median(cpu_ms),
        "score": score_results(fe_score)}
    return out


class _TimedCv2:
    """``cv2`` as the detector's modules see it, adding the wall time of every call to ``ms``.

    Constants pass through; each call costs about a microsecond more than
    it would (a dozen calls a frame), so ``ms`` is a little high.
    """

    def __init__(self, cv2) -> None:
        self._cv2 = cv2
        self.ms = 0.0

    def __getattr__(self, name: str):
        attr = getattr(self._cv2, name)
        if not callable(attr):
            return attr

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return attr(*args, **kwargs)
            finally:
                self.ms += (time.perf_counter() - start) * 1e3

        return timed


def _print_floor(frames, passes: int) -> dict:
    """Where the time per frame goes: OpenCV's share, Python's calls, and a stripped-down configuration.

    On the same frames, per frame the fastest of ``passes``, the three runs
    of a frame one after another (so a slow moment of the machine slows
    all three):

    - the default ``detect_conics``, and the time spent inside the OpenCV
      calls it makes (blur, Sobel, Canny, findNonZero, findContours, the
      noise estimate), measured by timing every ``cv2`` call of the
      detector's modules in a second run;
    - ``detect_conics`` without the curvature-correction refit, duplicate
      merging and invariant fits: one fitting round and the covariances
      after the edges and chains, the least a detector with the exactness
      test and error propagation does;
    - the Python-level calls of a frame (function calls and C calls seen
      by ``sys.setprofile``; numpy's ufunc applications are not among
      them), one pass.
    """
    import cv2

    from invariant_recognition import camera
    from invariant_recognition.detection import curves, edges
    from invariant_recognition.detection.detector import DetectorParams, detect_conics
    from invariant_recognition.detection.fitting import opencv

    modules = [m for m in (edges, curves, opencv, camera) if getattr(m, "cv2", None) is cv2]
    timed = _TimedCv2(cv2)
    bare = DetectorParams(curvature_correction=False, merge_duplicates=False, invariant_fits=False)
    default, opencv, stripped = (np.full(len(frames), np.inf) for _ in range(3))
    for _ in range(passes):
        for i, f in enumerate(frames):
            default[i] = min(default[i], detect_conics(f.image, f.truth.intrinsics).timings_ms["total"])
            stripped[i] = min(stripped[i], detect_conics(f.image, f.truth.intrinsics, bare).timings_ms["total"])
            timed.ms = 0.0
            try:
                for m in modules:
                    m.cv2 = timed
                detect_conics(f.image, f.truth.intrinsics)
            finally:
                for m in modules:
                    m.cv2 = cv2
            opencv[i] = min(opencv[i], timed.ms)
    calls = [0, 0]

    def count(_frame, event, _arg):
        if event == "call":
            calls[0] += 1
        elif event == "c_call":
            calls[1] += 1

    sys.setprofile(count)
    try:
        for f in frames:
            detect_conics(f.image, f.truth.intrinsics)
    finally:
        sys.setprofile(None)
    total, ocv, bare_ms = (float(np.median(v)) for v in (default, opencv, stripped))
    print(f"  floor (default detect.total again, alongside): {total:.2f} ms; inside its OpenCV calls {ocv:.2f} ms "
          f"({ocv / total:.0%}); Python-level calls per frame: {calls[0] / len(frames):.0f} Python functions, "
          f"{calls[1] / len(frames):.0f} C functions (numpy's ufunc applications come on top)")
    print(f"  floor: without curvature correction, duplicate merging and invariant fits "
          f"(DetectorParams(curvature_correction=False, merge_duplicates=False, invariant_fits=False)): "
          f"median {bare_ms:.2f} ms, ratio {bare_ms / total:.2f} to the default")
    return {"total_ms": total, "opencv_ms": ocv, "opencv_share": ocv / total,
            "python_calls_per_frame": calls[0] / len(frames), "c_calls_per_frame": calls[1] / len(frames),
            "stripped_ms": bare_ms, "ratio_stripped": bare_ms / total}


def run_profile(n_frames: int, top: int = 25) -> dict:
    """Functions taking the most time (own time) in detect_conics over the rendered frames."""
    import cProfile
    import io
    import pstats

    import cv2

    from invariant_recognition.detection.detector import detect_conics

    cv2.setNumThreads(1)
    frames = render_scenes(n_frames)
    for f in frames[:3]:
        detect_conics(f.image, f.truth.intrinsics)
    profile = cProfile.Profile()
    profile.enable()
    for f in frames:
        detect_conics(f.image, f.truth.intrinsics)
    profile.disable()
    out = io.StringIO()
    stats = pstats.Stats(profile, stream=out)
    print(f"Profile: {n_frames} frames, own time per frame (cProfile adds its own overhead to every call)")
    root = str(Path(__file__).resolve().parents[1]) + "/"
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]
    out: dict = {"frames": n_frames, "functions": []}
    for fn, (_cc, calls, own, cum, _callers) in rows:
        name = pstats.func_std_string(fn).replace(root, "").split("site-packages/")[-1]
        out["functions"].append({"function": name, "own_ms": own / n_frames * 1e3, "cumulative_ms": cum / n_frames * 1e3,
                                 "calls": calls / n_frames})
        print(f"  {own / n_frames * 1e3:7.3f} ms own {cum / n_frames * 1e3:7.3f} ms with callees "
              f"{calls / n_frames:6.1f} calls  {name}")
    return out


def run_clutter(n_frames: int, seed: int, passes: int) -> dict:
    """CPU time of detect_conics per frame against the clutter conics of bench_clutter's frames."""
    import bench_clutter as clutter

    from invariant_recognition.threads import limit_opencv_threads
    from invariant_recognition.detection.detector import detect_conics
    from invariant_recognition.detection.fitting import use_compiled_kernel
    from invariant_recognition.render import UniformBackground, catalogue_item, render_frame, still_placements
    from invariant_recognition.render.scene_classes import SCENE_INTRINSICS

    limit_opencv_threads()
    params = clutter.PARAMS.detector
    items = [catalogue_item(n) for n in clutter.LABELS]
    levels = (0, *clutter.LEVELS)
    images: dict[int, list[np.ndarray]] = {n: [] for n in levels}
    reached: dict[int, list[int]] = {n: [] for n in levels}
    for k in range(n_frames):  # as bench_clutter.main builds its frames
        placements = still_placements(items, SCENE_INTRINSICS, np.random.default_rng([seed, k]), (1, 3), 65.0,
                                      (0.35, 0.7))
        frame_seed = seed * 100003 + k
        clean = render_frame(SCENE_INTRINSICS, placements, clutter.SETTINGS, UniformBackground(), seed=frame_seed)
        clean_conics = len(detect_conics(clean.image, SCENE_INTRINSICS, params).conics)
        images[0].append(clean.image)
        reached[0].append(0)
        for target in clutter.LEVELS:
            frame, _drawn, count = clutter._clutter_frame(placements, frame_seed, clean_conics, target)
            images[target].append(frame.image)
            reached[target].append(count)
    cpu = {n: np.full(n_frames, np.inf) for n in levels}
    numpy_cpu = {n: np.full(n_frames, np.inf) for n in levels}
    stages: dict[int, dict[str, np.ndarray]] = {n: {} for n in levels}
    conics = {n: np.zeros(n_frames) for n in levels}
    for _ in range(passes):
        for i in range(n_frames):
            for n in levels:  # the levels of one scene one after another: the same load on each
                c0 = time.process_time()
                det = detect_conics(images[n][i], SCENE_INTRINSICS, params)
                cpu[n][i] = min(cpu[n][i], (time.process_time() - c0) * 1e3)
                conics[n][i] = len(det.conics)
                for key, value in det.timings_ms.items():
                    stage = stages[n].setdefault(key, np.full(n_frames, np.inf))
                    stage[i] = min(stage[i], value)
                with use_compiled_kernel(False):  # the numpy reference of the fits, alongside
                    c0 = time.process_time()
                    detect_conics(images[n][i], SCENE_INTRINSICS, params)
                    numpy_cpu[n][i] = min(numpy_cpu[n][i], (time.process_time() - c0) * 1e3)
    print(f"Clutter: detect_conics on bench_clutter's {n_frames} label scenes (seed {seed}), shipped defaults, "
          f"calibrated, CPU time (time.process_time), fastest of {passes} passes a frame, one core")
    clean_ms = float(np.median(cpu[0]))
    numpy_clean = float(np.median(numpy_cpu[0]))
    out: dict = {"frames": n_frames, "seed": seed, "passes": passes, "levels": {}}
    for n in levels:
        ms = float(np.median(cpu[n]))
        out["levels"][str(n)] = {"clutter_conics": float(np.median(reached[n])), "conics": float(np.median(conics[n])),
                                 "cpu_ms": ms, "x_clean": ms / clean_ms,
                                 "stages_ms": {key: float(np.median(v)) for key, v in stages[n].items() if key != "total"}}
        parts = "  ".join(f"{key} {np.median(v):.2f}" for key, v in stages[n].items() if key != "total")
        print(f"  {'clean' if n == 0 else f'{n} clutter':>11s}: clutter conics {np.median(reached[n]):4.0f}, "
              f"conics {np.median(conics[n]):4.0f}, detect_conics median {ms:6.2f} ms CPU, x clean {ms / clean_ms:5.2f}"
              f"  (wall ms by stage, medians: {parts})")
    print("  the same frames with the fits by the numpy reference instead of the compiled kernel, alongside:")
    for n in levels:
        ms = float(np.median(numpy_cpu[n]))
        out["levels"][str(n)].update(numpy_cpu_ms=ms, numpy_x_clean=ms / numpy_clean,
                                     ratio_kernel_numpy=float(np.median(cpu[n]) / ms))
        print(f"  {'clean' if n == 0 else f'{n} clutter':>11s}: detect_conics median {ms:6.2f} ms CPU, "
              f"x clean {ms / numpy_clean:5.2f}; kernel / numpy {np.median(cpu[n]) / ms:5.2f}")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fits", action="store_true", help="compare fitting methods on partial arcs")
    parser.add_argument("--scenes", action="store_true", help="recall/precision on rendered scenes")
    parser.add_argument("--speed", action="store_true", help="per-frame timing and findEllipses comparison")
    parser.add_argument("--profile", action="store_true",
                        help="where detect_conics spends its time (cProfile over the frames, one core)")
    parser.add_argument("--clutter", action="store_true",
                        help="detect_conics time against clutter conics, on bench_clutter.py's frames")
    parser.add_argument("--seed", type=int, default=7, help="--clutter: scene seed (bench_clutter's default 7)")
    parser.add_argument("--trials", type=int, default=200, help="trials per fit-comparison cell")
    parser.add_argument("--frames", type=int, default=40, help="rendered frames for --scenes and --speed, label scenes for --clutter")
    parser.add_argument("--passes", type=int, default=1,
                        help="--speed: time every frame this many times and keep its fastest pass (ours and "
                             "findEllipses alike; for a machine other work is using)")
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    results: dict = {}
    run_all = not (args.fits or args.scenes or args.speed or args.profile or args.clutter)
    if args.fits or run_all:
        table = compare_fits(args.trials)
        print_fit_table(table)
        results["fits"] = {"trials": args.trials, "cells": fit_results(table)}
    if args.scenes or run_all:
        results["scenes"] = run_scenes(args.frames)
    if args.speed or run_all:
        results["speed"] = run_speed(args.frames, max(args.passes, 1))
    if args.profile:
        results["profile"] = run_profile(args.frames)
    if args.clutter:
        results["clutter"] = run_clutter(args.frames, args.seed, max(args.passes, 1))
    report.write(results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
