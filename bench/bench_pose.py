"""Benchmark: plane pose from a conic-pair label against an AprilTag card at the same poses.

For ``--count`` random views (slant uniform in ``[0, --slant-max]`` degrees,
distance uniform in ``--distance`` metres, card fully in a 640x480 image,
``fx = fy = 800`` px) this script

1. renders the label card (``--label``, a 130 x 84 mm catalogue card) with
   the project's renderer (:mod:`invariant_recognition.render`, 4x
   supersampling, blur and noise as given), finds its conics with
   :func:`invariant_recognition.detection.detector.detect_conics`, associates the two
   detected ellipses with the label's two model conics by the ground-truth
   image centres (recognition is not what is measured here), and solves
   :func:`invariant_recognition.pose.pose_from_conic_pair`;
2. renders an AprilTag card of the same size at the same pose (tag36h11
   id 0 from ``cv2.aruco``, 72 mm between its outer black edges, same ink,
   paper, supersampling, blur and noise, composited with the renderer's own
   raster functions), and runs ``pupil-apriltags`` with pose estimation on
   it in a separate venv (``bench/.venv-apriltag``, created on first use),
   fed frame by frame between the conic frames so that both are timed
   under the same load;
3. prints, for both, the detection rate, slant error (``|slant - true
   slant|``, Table IV definition) median and 95th percentile, plane-normal
   angle error, the relative error of the distance ``r`` (where the optical
   axis meets the plane) and of the range ``|t|``, the wall time per frame,
   and the ratios conic pair / AprilTag.

A diagnostic third row measures how far the true image ellipses lie outside
the detected ones as a function of curvature (offset ``= beta * curvature``,
least squares over all frames) and solves again from the detected conics
grown by that amount: it shows how much of the error is a curvature bias of
the detected conics rather than the pose solver's.  One ``beta`` for all
edges assumes one edge polarity (dark ink on paper); on labels with a light
shape inside a dark one (``concentric_01``) it means nothing.

Targets (task brief): median slant error <= 0.5 deg, p95 <= 1.5 deg, median
distance error <= 1 %.  Run: ``.venv/bin/python bench/bench_pose.py``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from _common import ROOT, JsonReport, add_json_option, centred_camera, render_settings

# Single-threaded BLAS for both methods (the AprilTag detector runs with one
# thread too): on a loaded two-core machine OpenBLAS threads make every small
# solve ~10x slower.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from invariant_recognition.camera import Intrinsics  # noqa: E402
from invariant_recognition.conic import (  # noqa: E402
    Ellipse,
    conic_centre,
    ellipse_to_matrix,
    matrix_to_ellipse,
    sample_ellipse,
)
from invariant_recognition.detection.detector import detect_conics  # noqa: E402
from invariant_recognition.errors import InvariantRecognitionError  # noqa: E402
from invariant_recognition.pose import PlanePose, pose_from_conic_pair  # noqa: E402
from invariant_recognition.pose.backprojection import ellipse_distances  # noqa: E402
from invariant_recognition.render import (  # noqa: E402
    Card,
    Placement,
    RenderSettings,
    UniformBackground,
    catalogue_item,
    random_view,
    render_frame,
)
from invariant_recognition.render.raster import (  # noqa: E402
    canvas_transform,
    composite_card,
    finish_image,
    texture_density,
    texture_transform,
    viewport_for,
)

APRILTAG_VENV = ROOT / "bench" / ".venv-apriltag"
APRILTAG_PACKAGES = ["pupil-apriltags==1.0.4.post11", "numpy==1.26.4"]
TAG_ID = 0
TAG_CELLS = 8  # tag36h11: 6x6 data cells inside a one-cell black border
TAG_CELL_MM = 9.0
INK, PAPER = 30.0, 225.0  # grey levels, as the catalogue's labels
FOCAL_PX = 800.0  # the camera of the views: 640x480 px, principal point at the image centre
MATCH_PX = 3.0  # detected and true image ellipse centres closer than this are the same conic

# Runs inside the AprilTag venv: reads the images, prints one JSON line per image.
_WORKER = r"""
import json, sys, time
import numpy as np
from pupil_apriltags import Detector
config = json.loads(sys.stdin.buffer.readline())
fx, fy, cx, cy = config["camera"]
height, width = config["shape"]
detector = Detector(families="tag36h11", nthreads=1, quad_decimate=1.0, refine_edges=1)
print("ready", flush=True)
while True:
    data = sys.stdin.buffer.read(height * width)
    if len(data) < height * width:
        break
    image = np.frombuffer(data, np.uint8).reshape(height, width)
    t0 = time.perf_counter()
    found = detector.detect(image, estimate_tag_pose=True, camera_params=(fx, fy, cx, cy), tag_size=config["tag_size"])
    ms = (time.perf_counter() - t0) * 1e3
    hits = [d for d in found if d.tag_id == config["tag_id"]]
    if hits:
        rot, trans = np.asarray(hits[0].pose_R).tolist(), np.asarray(hits[0].pose_t).ravel().tolist()
        print(json.dumps({"ok": True, "ms": ms, "R": rot, "t": trans}), flush=True)
    else:
        print(json.dumps({"ok": False, "ms": ms}), flush=True)
"""


@dataclass
class Errors:
    """Per-method results over the views: errors of the detected ones, times of all."""

    slant_deg: list[float]
    normal_deg: list[float]
    distance_rel: list[float]
    range_rel: list[float]
    ms: list[float]
    detected: int = 0

    @classmethod
    def empty(cls) -> "Errors":
        return cls([], [], [], [], [])

    def record(self, result: dict, truth: PlanePose) -> None:
        """One AprilTag worker answer (``ok``, ``ms``, ``R``, ``t``)."""
        self.ms.append(result["ms"])
        if result["ok"]:
            self.add(PlanePose.from_rt(np.array(result["R"]), np.array(result["t"])), truth)

    def add(self, pose: PlanePose, truth: PlanePose) -> None:
        self.detected += 1
        self.slant_deg.append(abs(pose.slant_deg - truth.slant_deg))
        cos = float(np.clip(abs(pose.normal @ truth.normal), -1.0, 1.0))
        self.normal_deg.append(math.degrees(math.acos(cos)))
        self.distance_rel.append(abs(pose.distance - truth.distance) / truth.distance)
        self.range_rel.append(abs(pose.origin_distance - truth.origin_distance) / truth.origin_distance)


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    report = JsonReport.start(__file__, args)
    intrinsics = centred_camera(focal_px=FOCAL_PX)
    k = intrinsics.K
    settings = render_settings(blur_sigma_px=args.blur, noise_sigma=args.noise)
    label = catalogue_item(args.label)
    model = label.model_conics()
    tag_card = Card("apriltag", label.width_mm, label.height_mm, ())
    tag_texture = _tag_texture_mm()
    rng = np.random.default_rng(args.seed)

    conic = Errors.empty()
    solved: list[tuple[list[np.ndarray], PlanePose]] = []
    bias_samples: list[tuple[np.ndarray, np.ndarray]] = []
    solve_ms: list[float] = []
    detect_ms: list[float] = []
    tag = Errors.empty()
    worker = None if args.no_apriltag else _AprilTagWorker(k, (intrinsics.height, intrinsics.width))
    for index in range(args.count):
        view = random_view(rng, intrinsics, label, slant_max_deg=args.slant_max, distance_m=tuple(args.distance))
        truth = PlanePose.from_rt(view.R, view.t)
        frame = render_frame(intrinsics, [Placement(label, view)], settings, seed=index)
        t0 = time.perf_counter()
        found = detect_conics(frame.image, intrinsics)
        t1 = time.perf_counter()
        pair = _associate(found.conics, [c.image_conic for c in frame.truth.cards[0].conics])
        pose = None
        if pair is not None:
            try:
                pose = pose_from_conic_pair(k, model, pair, scale=0.001).pose
            except InvariantRecognitionError:
                pose = None
        t2 = time.perf_counter()
        if pair is not None:
            solved.append((pair, truth))
            for detected, true_conic in zip(pair, frame.truth.cards[0].conics):
                bias_samples.append(_conic_offsets(detected, true_conic.image_conic))
        detect_ms.append((t1 - t0) * 1e3)
        solve_ms.append((t2 - t1) * 1e3)
        conic.ms.append((t2 - t0) * 1e3)
        if pose is not None:
            conic.add(pose, truth)
        if worker is not None:
            tag_image = _render_tag(intrinsics, tag_card, tag_texture, view, settings, seed=index)
            tag.record(worker.detect(tag_image), truth)

    # Diagnostic: the detected conics' inward bias on curves, fitted as
    # offset = beta * curvature of the true curve outside them, then undone.
    curvature = np.concatenate([c for c, _ in bias_samples])
    offset = np.concatenate([d for _, d in bias_samples])
    beta = float((curvature @ offset) / (curvature @ curvature))
    debiased = Errors.empty()
    for pair, truth in solved:
        try:
            debiased.add(pose_from_conic_pair(k, model, [_grow(c, beta) for c in pair], scale=0.001).pose, truth)
        except InvariantRecognitionError:
            pass
    if worker is not None:
        worker.close()
    results = _report(args, conic, detect_ms, solve_ms, tag if worker is not None else None, debiased, beta)
    report.write(results)
    return 0


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=200, help="number of random views")
    parser.add_argument("--label", default="pair_01", help="catalogue label card (130 x 84 mm)")
    parser.add_argument("--slant-max", type=float, default=65.0, help="largest slant, degrees")
    parser.add_argument("--distance", type=float, nargs=2, default=(0.4, 1.0), help="distance range, metres")
    parser.add_argument("--noise", type=float, default=2.0, help="image noise sigma, grey levels")
    parser.add_argument("--blur", type=float, default=0.5, help="Gaussian blur sigma, pixels")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-apriltag", action="store_true", help="skip the AprilTag reference")
    add_json_option(parser)
    return parser.parse_args(argv)


def _associate(detected, true_conics: list[np.ndarray]) -> list[np.ndarray] | None:
    """The detected exact ellipse nearest (by centre) to each true image conic, or None."""
    out = []
    for conic in true_conics:
        centre = conic_centre(conic)
        best, best_d = None, MATCH_PX
        for cand in detected:
            if cand.kind != "exact" or cand.ellipse is None:
                continue
            d = math.hypot(cand.ellipse.cx - centre[0], cand.ellipse.cy - centre[1])
            if d < best_d:
                best, best_d = cand.matrix, d
        if best is None:
            return None
        out.append(best)
    return out


def _conic_offsets(detected: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Curvature (1/px) along the true image ellipse and its signed distance (px, + outside) to the detected one."""
    e = matrix_to_ellipse(true)
    s = np.linspace(0.0, 2 * math.pi, 256, endpoint=False)
    points = sample_ellipse(e, 256)
    curvature = e.a * e.b / (e.a**2 * np.sin(s) ** 2 + e.b**2 * np.cos(s) ** 2) ** 1.5
    return curvature, ellipse_distances(matrix_to_ellipse(detected), points)


def _grow(conic: np.ndarray, bias_px2: float) -> np.ndarray:
    """``conic`` refitted after moving its points outwards by ``bias_px2 * curvature`` px.

    Undoes an edge detector's inward bias on curved edges (``sigma^2 kappa /
    2`` for a Gaussian-smoothed step edge).  Points ``c + Q (a cos s, b sin
    s)`` have curvature ``a b / (a^2 sin^2 s + b^2 cos^2 s)^(3/2)`` and outward
    normal along ``Q (b cos s, a sin s)``.
    """
    e = matrix_to_ellipse(conic)
    s = np.linspace(0.0, 2 * math.pi, 720, endpoint=False)
    rot = np.array([[math.cos(e.theta), -math.sin(e.theta)], [math.sin(e.theta), math.cos(e.theta)]])
    points = np.column_stack([e.a * np.cos(s), e.b * np.sin(s)]) @ rot.T + [e.cx, e.cy]
    normals = np.column_stack([e.b * np.cos(s), e.a * np.sin(s)]) @ rot.T
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    curvature = e.a * e.b / (e.a**2 * np.sin(s) ** 2 + e.b**2 * np.cos(s) ** 2) ** 1.5
    moved = points + (bias_px2 * curvature)[:, None] * normals
    (cx, cy), (width, height), angle = cv2.fitEllipseAMS(moved.astype(np.float32))
    return ellipse_to_matrix(Ellipse(cx, cy, width / 2, height / 2, math.radians(angle)))


def _tag_texture_mm() -> np.ndarray:
    """The tag's cell pattern, ``(8, 8)`` grey levels (ink or paper)."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    cells = cv2.aruco.generateImageMarker(dictionary, TAG_ID, TAG_CELLS, borderBits=1)
    return np.where(cells > 127, PAPER, INK).astype(np.float32)


def _render_tag(
    intrinsics: Intrinsics, card: Card, cells: np.ndarray, view, settings: RenderSettings, seed: int
) -> np.ndarray:
    """The AprilTag card at ``view``, formed like :func:`render_frame` forms a card."""
    s = settings.supersampling
    homography = intrinsics.K @ np.column_stack([view.R[:, 0] * 1e-3, view.R[:, 1] * 1e-3, view.t])  # mm -> px
    ppm = texture_density(card, homography, s)
    height, width = int(math.ceil(card.height_mm * ppm)), int(math.ceil(card.width_mm * ppm))
    texture = np.full((height, width, 2), PAPER, np.float32)
    texture[..., 1] = 1.0  # opaque
    side = TAG_CELLS * TAG_CELL_MM
    # Texel centres inside the tag square pick their cell (nearest), exactly at the mm edges.
    xs = (np.arange(width) + 0.5) / ppm - card.width_mm / 2
    ys = (np.arange(height) + 0.5) / ppm - card.height_mm / 2
    col = np.floor((xs + side / 2) / TAG_CELL_MM).astype(int)
    row = np.floor((ys + side / 2) / TAG_CELL_MM).astype(int)
    inside_c, inside_r = (col >= 0) & (col < TAG_CELLS), (row >= 0) & (row < TAG_CELLS)
    rr, cc = np.meshgrid(np.flatnonzero(inside_r), np.flatnonzero(inside_c), indexing="ij")
    texture[rr, cc, 0] = cells[row[rr], col[cc]]
    viewport = viewport_for(intrinsics)
    canvas = UniformBackground().render((intrinsics.width, intrinsics.height), viewport, s, 1)
    ids = np.full(canvas.shape[:2], -1, np.int32)
    composite_card(canvas, ids, 0, texture, texture_transform(card, ppm), homography, canvas_transform(viewport, s))
    return finish_image(
        canvas, s, settings.blur_sigma_px, settings.noise_sigma, settings.encoding, np.random.default_rng(seed)
    )


def _ensure_apriltag_venv() -> Path:
    python = APRILTAG_VENV / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(APRILTAG_VENV)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", *APRILTAG_PACKAGES], check=True)
    return python


class _AprilTagWorker:
    """pupil-apriltags in its own venv, fed one frame at a time over a pipe.

    Frames alternate with the conic pipeline's, so both are timed under the
    same machine load; the worker times only its ``detect`` call (detection
    and pose).
    """

    def __init__(self, k: np.ndarray, shape: tuple[int, int]) -> None:
        python = _ensure_apriltag_venv()
        self._proc = subprocess.Popen(
            [str(python), "-c", _WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=False
        )
        config = {
            "camera": [k[0, 0], k[1, 1], k[0, 2], k[1, 2]],
            "shape": list(shape),
            "tag_size": TAG_CELLS * TAG_CELL_MM * 1e-3,
            "tag_id": TAG_ID,
        }
        self._send((json.dumps(config) + "\n").encode())
        if self._proc.stdout.readline().strip() != b"ready":
            raise RuntimeError("the AprilTag worker did not start")

    def detect(self, image: np.ndarray) -> dict:
        self._send(np.ascontiguousarray(image, np.uint8).tobytes())
        return json.loads(self._proc.stdout.readline())

    def close(self) -> None:
        self._proc.stdin.close()
        self._proc.wait(timeout=30)

    def _send(self, data: bytes) -> None:
        self._proc.stdin.write(data)
        self._proc.stdin.flush()


def _stats(values: list[float], scale: float = 1.0) -> str:
    if not values:
        return "n/a"
    v = np.asarray(values) * scale
    return f"median {np.median(v):8.3f}  p95 {np.percentile(v, 95):8.3f}  max {v.max():8.3f}"


def _summary(values: list[float], scale: float = 1.0) -> dict | None:
    """What :func:`_stats` prints, as JSON data (None without values)."""
    if not values:
        return None
    v = np.asarray(values) * scale
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def _report(
    args: argparse.Namespace,
    conic: Errors,
    detect_ms: list[float],
    solve_ms: list[float],
    tag: Errors | None,
    debiased: Errors,
    beta: float,
) -> dict:
    """Print the figures; returns them."""
    print(
        f"bench_pose: {args.count} views of {args.label}, slant <= {args.slant_max} deg, "
        f"distance {args.distance[0]}-{args.distance[1]} m, noise {args.noise} grey levels, blur {args.blur} px"
    )
    rows = [("conic pair", conic)] + ([("apriltag", tag)] if tag is not None else [])
    if debiased.detected:
        rows.append((f"conic pair, diagnostic: detected conics grown by {beta:.3f} px^2 x curvature", debiased))
    results: dict = {"views": args.count, "label": args.label, "methods": {}}
    for name, e in rows:
        results["methods"][name] = {
            "detected": e.detected, "slant_error_deg": _summary(e.slant_deg), "normal_error_deg": _summary(e.normal_deg),
            "distance_error_percent": _summary(e.distance_rel, 100.0), "range_error_percent": _summary(e.range_rel, 100.0),
            "time_ms": _summary(e.ms)}
        print(f"\n[{name}] detected {e.detected}/{args.count}")
        print(f"  slant error, deg       {_stats(e.slant_deg)}")
        print(f"  normal error, deg      {_stats(e.normal_deg)}")
        print(f"  distance r error, %    {_stats(e.distance_rel, 100.0)}")
        print(f"  range |t| error, %     {_stats(e.range_rel, 100.0)}")
        if e.ms:
            print(f"  time per frame, ms     {_stats(e.ms)}")
    print(
        f"\n  conic pair: detect_conics {np.median(detect_ms):.2f} ms, "
        f"pose solve {np.median(solve_ms):.2f} ms (medians)"
    )
    targets = (
        conic.slant_deg
        and np.median(conic.slant_deg) <= 0.5
        and np.percentile(conic.slant_deg, 95) <= 1.5
        and np.median(conic.distance_rel) <= 0.01
    )
    verdict = "met" if targets else "NOT met"
    results.update(bias_px2=beta, detect_ms=float(np.median(detect_ms)), solve_ms=float(np.median(solve_ms)),
                   targets_met=bool(targets))
    print(f"  targets (median slant <= 0.5 deg, p95 <= 1.5 deg, median distance <= 1 %): {verdict}")
    if tag is not None and tag.slant_deg and conic.slant_deg:
        print("\nratios conic pair / apriltag (median):")
        for what, a, b in (
            ("slant error", conic.slant_deg, tag.slant_deg),
            ("normal error", conic.normal_deg, tag.normal_deg),
            ("distance error", conic.distance_rel, tag.distance_rel),
            ("time per frame", conic.ms, tag.ms),
        ):
            print(f"  {what:16s} {np.median(a) / max(np.median(b), 1e-12):8.3f}")
            results.setdefault("ratios_to_apriltag", {})[what] = float(np.median(a) / max(np.median(b), 1e-12))
    return results


if __name__ == "__main__":
    raise SystemExit(main())
