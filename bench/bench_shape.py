"""Benchmark of the invariant shape of point sets (Weinshall): §4.2.1's simulations, shape accuracy, cost.

``--fig3``: the simulations of §4.2.1 (Fig. 3).  A test object of four
points (I: random in [0,1]^3; II: four non-coplanar corners of the unit
cube) is learned from 20 random views (``B``), and ``f_B`` (Eq. 9) is
evaluated on ``--views`` new random views of the test object and of two
comparison types (I: random objects, cube corners; II: random objects,
corners of a 1x2x3 box), for ``--objects`` random objects, at each camera
distance (from the camera to the object's centroid, object units, from about
the object's size to far; focal 800 px; under perspective a cell is n/a
where the camera would be inside the object).
Conditions: (a) weak perspective, (b) full perspective, (c) full perspective
with Gaussian noise of 1 % of the object's radius (learning views too), and
(d) weak perspective with that noise.  Noise is set at 1 % of the radius
of the object's image at every distance; the paper sets 1 % of the radius
at unit focal length, so its noise grows with the distance (10 % of the
image at 10 units), which only raises ``f_B`` beyond 1 unit.  Printed: mean
and half the standard deviation of ``f_B`` per distance (the figure's
points and error bars); under weak perspective with noise, the mean the
test object's exact ``B`` gives to first order in the noise (the floor of
Eq. 9 at that noise, whatever ``B`` is learned); how often the paper's
fixed threshold 0.3 separates them (test views below it, each comparison
type's views above it), and the share of other views above the test views'
95th percentile (the separation any one threshold could reach there).
Targets: at 1 % noise under weak perspective, mean ``f_B`` of the test
object <= 0.03 and >= 95 % of the other views above 0.3.

``--accuracy``: RMS 3-D error, after the best similarity, of the Cartesian
shape ``Q b`` (§2.3.2) acquired by the linear algorithm of §4.1 and by the
shipped acquisition (refined with every point), and of Tomasi-Kanade
factorization (the baseline, run on the same tracks in the same process),
for 12-point random objects seen in 20 weak-perspective views, per noise
level (percent of the object's radius).  Target: the acquisition no worse
than Tomasi-Kanade at 1 %.

``--cost``: time of one incremental update (a view added to ``B``'s and
``b``'s estimators) against recomputing both from all the views so far
(the baseline, same process), for 4-point bases and for 100 and 1000 extra
points.  Targets: an update <= 20 us per view for a 4-point basis, plus
<= 1 us per extra point.

``--index``: the affine tables of §5.2 (:class:`PointSetIndex`, shipped
defaults) holding 10 to 100 000 random five-point models, each on the basis
of its largest tetrahedron (as acquisition chooses): time of one lookup
(one five-tuple: a view of a stored model's basis and fifth point), the
mean over 20 such views, best of 15 rounds that interleave the sizes,
against the same at 10 models (the baseline, same process), with the
table rows the lookup reads, the hits and how many of the 20 models were
found.  Target: <= 2x at 100 000.  Then recognition in frames of a stored
seven-point model's view plus 4 clutter points (``recognise_points``,
defaults, whose checks assume 1 px of noise): recall and wrong labels
against ``--models`` stored models, per image noise (0 to 2 px), for
models on the basis acquisition chooses and on their first four points
(some nearly coplanar: weak models, which must not take others' points).  Targets:
recall holds and no wrong label at 1 px.

``--real FILE``: the protocol of §4.2.2 on real tracked sequences: the
rotating-dinosaur tracks (Oxford VGG, Buchanan's copy: ``data/rotdino.M_inliers.txt``
of github.com/awf/awf-matrix-factorization at commit
bb248b402c8414e428f3365d1afe42ba0ef927da, 72 rows (x, y of 36 frames) x
319 points, 0 where unseen; the bench checks its sha256 and refuses another
file; it is not part of the repository).  In every window of ``--window``
frames, the points seen throughout it make a model acquired on every other
frame (``acquire_point_set``, shipped defaults) and scored on all of them
(``score_point_set``), with the correct correspondences and with random
wrong ones (the points permuted).  Printed: ``f_B`` and ``f_b`` mean +- std
over all scores, correct and wrong, with the paper's figures for its
ping-pong sequence beside them.  Target: wrong >= 5x correct.

Run: ``.venv/bin/python bench/bench_shape.py [--fig3] [--accuracy] [--cost] [--index] [--real FILE] [--objects N]
[--views N] [--seed S]`` (no flag: all but ``--real``).
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import itertools
import os
import platform
import sys
import time
from pathlib import Path

from _common import JsonReport, add_json_option, best_seconds

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from invariant_recognition.errors import GeometryError  # noqa: E402
from invariant_recognition.render.point_views import random_rotations, view_points  # noqa: E402
from invariant_recognition.shape import (  # noqa: E402
    AffineShapeEstimator,
    Basis,
    RigidShapeEstimator,
    affine_shape,
    cartesian_shape,
    f_B,
    rigid_shape,
)
from invariant_recognition.shape.functions import rigid_variance  # noqa: E402
from invariant_recognition.shape.acquire import acquire_point_set, score_point_set  # noqa: E402
from invariant_recognition.shape.factorization import aligned_rms, factorize  # noqa: E402
from invariant_recognition.shape.index import DEFAULT_NOISE_PX, PointSetIndex  # noqa: E402
from invariant_recognition.shape.model_file import PointSetSpec  # noqa: E402
from invariant_recognition.shape.recognition import recognise_points  # noqa: E402

BASIS = Basis(0, 1, 2, 3)
FOCAL_PX = 800.0
DISTANCES = (1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 20.0, 50.0)
THRESHOLD = 0.3
PROBES = 20
ROUNDS = 15
CUBE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
BOX = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]], dtype=float)
CONDITIONS = {"a": ("weak_perspective", 0.0), "b": ("perspective", 0.0), "c": ("perspective", 0.01),
              "d": ("weak_perspective", 0.01)}


def _radius(points: np.ndarray) -> float:
    return float(np.linalg.norm(points - points.mean(axis=0), axis=1).max())


def _xy(points: np.ndarray, rotations: np.ndarray, distance: float, projection: str, noise: float,
        rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Basis coordinates relative to the origin, ``(views, 3)`` each; noise in fractions of the radius."""
    noise_px = noise * _radius(points) * FOCAL_PX / distance
    tracks = view_points(points, rotations, distance, focal_px=FOCAL_PX, projection=projection, noise_px=noise_px,
                         rng=rng).tracks
    rel = tracks - tracks[:, :1]
    return rel[:, 1:4, 0], rel[:, 1:4, 1]


def _fit(points: np.ndarray, distance: float, projection: str, noise: float, rng: np.random.Generator) -> np.ndarray:
    noise_px = noise * _radius(points) * FOCAL_PX / distance
    tracks = view_points(points, random_rotations(rng, 20), distance, focal_px=FOCAL_PX, projection=projection,
                         noise_px=noise_px, rng=rng).tracks
    return rigid_shape(tracks, BASIS).B


def _first_order_mean(points: np.ndarray, rotations: np.ndarray, distance: float, noise: float) -> float:
    """Mean ``f_B`` of the exact ``B`` over noisy weak-perspective views of ``points``, to first order in the noise
    (:func:`rigid_variance`: ``E f_B = 3 sqrt(2 / pi) sigma sqrt(var R / sigma^2) / (|x| |y|)``)."""
    rel = points - points[0]
    B = np.linalg.inv(rel[1:4] @ rel[1:4].T)
    x, y = _xy(points, rotations, distance, "weak_perspective", 0.0, np.random.default_rng(0))
    sigma = noise * _radius(points) * FOCAL_PX / distance
    spread = np.sqrt(rigid_variance(B / np.linalg.norm(B, 2), x, y))
    return float(np.mean(3 * np.sqrt(2 / np.pi) * sigma * spread / (np.linalg.norm(x, axis=1) * np.linalg.norm(y, axis=1))))


def run_fig3(objects: int, views: int, seed: int) -> list[dict]:
    """Print the Fig. 3 tables; returns one record per test object, condition and distance."""
    rng = np.random.default_rng(seed)
    out: list[dict] = []
    print(f"Fig. 3 simulations: {objects} objects x {views} views per distance and type; B from 20 views; "
          f"f_B mean +- half std; threshold {THRESHOLD}")
    for test_name, make_test, others in (
        ("I (random test object)", lambda: rng.uniform(0, 1, (4, 3)), (("random", lambda: rng.uniform(0, 1, (4, 3))),
                                                                     ("cube", lambda: CUBE))),
        ("II (cube test object)", lambda: CUBE, (("random", lambda: rng.uniform(0, 1, (4, 3))), ("box 1x2x3", lambda: BOX))),
    ):
        for condition, (projection, noise) in CONDITIONS.items():
            print(f"\n{test_name}, condition ({condition}): {projection}, noise {100 * noise:g} % of the radius")
            print(f"  {'distance':>8}  {'test object':>17}  {'first order':>11}  {others[0][0]:>17}  {others[1][0]:>17}  "
                  f"{'test < 0.3':>10}  {others[0][0] + ' > 0.3':>12}  {others[1][0] + ' > 0.3':>13}  "
                  f"{'others > test p95':>17}")
            for distance in DISTANCES:
                values: dict[str, list[np.ndarray]] = {"test": [], others[0][0]: [], others[1][0]: []}
                predicted = []
                for _ in range(objects):
                    test = make_test()
                    try:
                        B = _fit(test, distance, projection, noise, rng)
                    except GeometryError:  # a random test object too flat for 20 views to determine B: drawn again
                        test = make_test()
                        B = _fit(test, distance, projection, noise, rng)
                    for name, make in (("test", lambda: test), *others):
                        shape = make()
                        if projection == "perspective" and _radius(shape) >= distance:
                            continue  # the camera would be inside the object
                        rotations = random_rotations(rng, views)
                        x, y = _xy(shape, rotations, distance, projection, noise, rng)
                        values[name].append(f_B(B, x, y))
                        if name == "test" and noise > 0 and projection == "weak_perspective":
                            predicted.append(_first_order_mean(shape, rotations, distance, noise))
                cells = []
                record: dict = {"test_object": test_name, "condition": condition, "projection": projection,
                                "noise": noise, "distance": distance, "f_B": {}}
                for name in values:
                    v = np.concatenate(values[name]) if values[name] else np.empty(0)
                    v = v[np.isfinite(v)]
                    cells.append(f"{v.mean():7.4f} +- {v.std() / 2:6.4f}" if len(v) else "n/a (camera inside)")
                    record["f_B"][name] = {"mean": float(v.mean()), "half_std": float(v.std() / 2)} if len(v) else None
                test_all = np.concatenate(values["test"])
                rest = [np.concatenate(values[n]) for n in list(values)[1:] if values[n]]
                other_all = np.concatenate(rest) if rest else np.empty(0)
                above = [f"{np.mean(np.concatenate(values[n]) > THRESHOLD):.1%}" if values[n] else "n/a"
                         for n in list(values)[1:]]
                first = f"{np.mean(predicted):11.4f}" if predicted else f"{'':>11}"
                record.update(first_order=float(np.mean(predicted)) if predicted else None,
                              test_below=float(np.mean(test_all < THRESHOLD)),
                              others_above={n: float(np.mean(np.concatenate(values[n]) > THRESHOLD)) if values[n] else None
                                            for n in list(values)[1:]},
                              others_above_test_p95=float(np.mean(other_all > np.nanpercentile(test_all, 95))))
                out.append(record)
                print(f"  {distance:8g}  {cells[0]:>17}  {first}  {cells[1]:>17}  {cells[2]:>19}  "
                      f"{np.mean(test_all < THRESHOLD):10.1%}  {above[0]:>12}  {above[1]:>13}  "
                      f"{np.mean(other_all > np.nanpercentile(test_all, 95)):17.1%}")
    print("\n  first order: the mean f_B the test object's exact B gives under the condition's noise, propagated to "
          "first order (a floor set by Eq. 9 and the noise, whatever B is learned)")
    print("  targets: weak perspective at 1 % noise (d): test object mean f_B <= 0.03; >= 95 % of other views > 0.3")
    return out


def run_accuracy(trials: int, seed: int) -> list[dict]:
    """Print the accuracy table; returns its rows."""
    rng = np.random.default_rng(seed)
    rows: list[dict] = []
    print(f"\nShape accuracy: 12-point random objects in [0,1]^3, 20 weak-perspective views at distance 4 "
          f"(focal {FOCAL_PX:g} px), {trials} trials; mean RMS 3-D error after the best similarity, object units; "
          "basis chosen by choose_basis")
    print(f"  {'noise':>6}  {'Q b linear':>11}  {'Q b refined':>11}  {'Tomasi-Kanade':>14}  {'linear/TK':>9}  "
          f"{'refined/TK':>10}")
    for noise in (0.0, 0.005, 0.01, 0.02, 0.05):
        linear, refined, baseline = [], [], []
        for _ in range(trials):
            points = rng.uniform(0, 1, (12, 3))
            noise_px = noise * _radius(points) * FOCAL_PX / 4.0
            tracks = view_points(points, random_rotations(rng, 20), 4.0, focal_px=FOCAL_PX, projection="weak_perspective",
                                 noise_px=noise_px, rng=rng).tracks
            for out, refine in ((linear, False), (refined, True)):
                spec = acquire_point_set(tracks, "bench", refine=refine)
                out.append(aligned_rms(cartesian_shape(spec.B, spec.b).points, points[spec.track_points]))
            baseline.append(aligned_rms(factorize(tracks).points, points))
        a, r, b = float(np.mean(linear)), float(np.mean(refined)), float(np.mean(baseline))
        rows.append({"noise": noise, "linear_rms": a, "refined_rms": r, "tomasi_kanade_rms": b,
                     "linear_ratio": a / b if b else float("nan"), "refined_ratio": r / b if b else float("nan")})
        print(f"  {100 * noise:5g}%  {a:11.2e}  {r:11.2e}  {b:14.2e}  {a / b if b else float('nan'):9.2f}  "
              f"{r / b if b else float('nan'):10.2f}")
    print("  target: refined/TK <= 1.00 at 1 % (acquisition no worse than Tomasi-Kanade)")
    return rows


def _time(fn, repeats: int) -> float:
    """Seconds per call: the fastest of 3 runs of ``repeats`` calls."""
    return best_seconds(fn, 3, repeats)


def run_cost(seed: int) -> list[dict]:
    """Print the cost table; returns its rows."""
    rng = np.random.default_rng(seed)
    out: list[dict] = []
    print("\nCost of one view: incremental update against recomputing from all views (baseline), best of 3")
    print(f"  {'points':>6}  {'views so far':>12}  {'update us':>10}  {'recompute us':>12}  {'ratio':>7}  "
          f"{'us per extra point':>18}")
    base_update = None
    for extra in (0, 100, 1000):
        points = rng.uniform(0, 1, (4 + extra, 3))
        tracks = view_points(points, random_rotations(rng, 200), 4.0, projection="weak_perspective").tracks
        for frames in (20, 200):
            rigid = RigidShapeEstimator(len(points), BASIS)
            affine = AffineShapeEstimator(len(points), BASIS) if extra else None
            view = tracks[frames - 1]

            def update() -> None:
                rigid.add_view(view)
                if affine is not None:
                    affine.add_view(view)

            def recompute() -> None:
                rigid_shape(tracks[:frames], BASIS)
                if extra:
                    affine_shape(tracks[:frames], BASIS)

            update_s = _time(update, 200)
            recompute_s = _time(recompute, 3)
            if extra == 0 and base_update is None:
                base_update = update_s
            per_point = (update_s - base_update) / extra * 1e6 if extra else float("nan")
            out.append({"points": 4 + extra, "views": frames, "update_us": update_s * 1e6,
                        "recompute_us": recompute_s * 1e6, "ratio": recompute_s / update_s,
                        "us_per_extra_point": per_point})
            print(f"  {4 + extra:6d}  {frames:12d}  {update_s * 1e6:10.1f}  {recompute_s * 1e6:12.0f}  "
                  f"{recompute_s / update_s:7.0f}  {per_point:18.3f}")
    print("  targets: update <= 20 us for a 4-point basis, + <= 1 us per extra point")
    return out


def _truth_spec(points: np.ndarray, label: str, first_four: bool = False) -> PointSetSpec:
    """The exact model of ``points``, on the four that span the largest tetrahedron (the basis acquisition
    chooses), or on the first four."""
    four = (0, 1, 2, 3) if first_four else max(itertools.combinations(range(len(points)), 4),
                                               key=lambda f: abs(np.linalg.det(points[list(f[1:])] - points[f[0]])))
    basis = Basis(*four)
    rel = points - points[basis.origin]
    A = rel[list(basis.vectors)]
    B = np.linalg.inv(A @ A.T)
    b = np.linalg.solve(A.T, rel.T).T
    return PointSetSpec(label, "px", "weak_perspective", basis, B / B[2, 2], b, np.arange(len(points)))


def run_index(seed: int) -> list[dict]:
    """Print the lookup table; returns its rows."""
    rng = np.random.default_rng(seed)
    out: list[dict] = []
    counts = (10, 100, 1000, 10_000, 100_000)
    probes = [rng.uniform(0, 1, (5, 3)) for _ in range(PROBES)]
    queries = []
    for probe in probes:  # each probe's five-tuple in its model's order: origin, basis, fifth point
        basis = _truth_spec(probe, "").basis
        order = [*basis, *(p for p in range(5) if p not in basis)]
        rel = view_points(probe, random_rotations(rng, 1), 4.0, projection="weak_perspective").tracks[0][order]
        rel = rel - rel[0]
        queries.append((rel[1:4, 0][None], rel[1:4, 1][None], rel[4][None]))
    indexes, builds = [], []
    for count in counts:
        index = PointSetIndex()
        for k, probe in enumerate(probes):
            index.add(k, _truth_spec(probe, f"probe{k}"))
        for m in range(len(probes), count):
            index.add(m, _truth_spec(rng.uniform(0, 1, (5, 3)), f"m{m}"))
        start = time.perf_counter()
        index.lookup(*queries[0])
        builds.append(time.perf_counter() - start)
        indexes.append(index)
    best = [float("inf")] * len(counts)
    for _ in range(ROUNDS):  # the sizes interleaved, so that a change of load reaches all of them alike
        for k, index in enumerate(indexes):
            start = time.perf_counter()
            for query in queries:
                index.lookup(*query)
            best[k] = min(best[k], (time.perf_counter() - start) / len(queries))
    print(f"\nIndex lookup against the number of stored five-point models (one five-tuple per lookup, shipped defaults; "
          f"mean over {PROBES} views of stored models, best of {ROUNDS} interleaved rounds)")
    print(f"  {'models':>7}  {'build s':>8}  {'lookup us':>10}  {'ratio':>6}  {'cell entries':>12}  {'hits':>5}  "
          f"{'found':>5}")
    for count, index, build, seconds in zip(counts, indexes, builds, best):
        read = float(np.mean([index.cell_entries(*query) for query in queries]))
        hits = [index.lookup(*query) for query in queries]
        found = sum(int(k in h.model_id.tolist()) for k, h in enumerate(hits))
        out.append({"models": count, "build_s": build, "lookup_us": seconds * 1e6, "ratio": seconds / best[0],
                    "cell_entries": read, "hits": float(np.mean([len(h) for h in hits])), "found": found,
                    "probes": PROBES})
        print(f"  {count:7d}  {build:8.2f}  {seconds * 1e6:10.1f}  {seconds / best[0]:6.2f}  {read:12.0f}  "
              f"{np.mean([len(h) for h in hits]):5.1f}  {found:2d}/{PROBES}")
    print("  target: <= 2x at 100 000 models")
    return out


def run_recognition(seed: int, frames: int, models: int) -> list[dict]:
    """Print the recognition tables; returns their rows."""
    out: list[dict] = []
    for bases, first_four in (("the largest tetrahedron, as acquisition chooses", False),
                              ("the first four points, some nearly coplanar", True)):
        rng = np.random.default_rng(seed)
        print(f"\nRecognition: {models} stored seven-point models on {bases}; frames of one of them (random view) "
              f"plus 4 clutter points, {frames} frames per noise level")
        print(f"  {'noise px':>8}  {'recall':>7}  {'wrong':>6}  {'ms/frame':>9}")
        shapes = [rng.uniform(0, 1, (7, 3)) for _ in range(models)]
        index = PointSetIndex()
        for m, shape in enumerate(shapes):
            index.add(m, _truth_spec(shape, f"m{m}", first_four))
        for noise in (0.0, 0.3, 1.0, 2.0):
            found = wrong = 0
            elapsed = 0.0
            for _ in range(frames):
                m = int(rng.integers(models))
                view = view_points(shapes[m], random_rotations(rng, 1), 4.0, projection="weak_perspective",
                                   noise_px=noise, rng=rng).tracks[0]
                points = np.concatenate([view, rng.uniform(100, 540, (4, 2))])[rng.permutation(11)]
                start = time.perf_counter()
                detections = recognise_points(index, points)
                elapsed += time.perf_counter() - start
                labels = {d.label for d in detections}
                found += f"m{m}" in labels
                wrong += len(labels - {f"m{m}"})
            out.append({"bases": "first four" if first_four else "largest tetrahedron", "noise_px": noise,
                        "recall": found / frames, "wrong": wrong, "ms_per_frame": elapsed / frames * 1e3})
            print(f"  {noise:8g}  {found / frames:7.1%}  {wrong:6d}  {elapsed / frames * 1e3:9.1f}")
    print(f"  thresholds derived from the shipped image noise ({DEFAULT_NOISE_PX:g} px); targets: recall holds and no "
          "wrong label at 1 px")
    return out


DINOSAUR_SHA256 = "5437096f2f5be23db43fabe95a678490f9768eccd429b0fafd1e484f02b15fa0"


def load_measurement_matrix(path: Path) -> np.ndarray:
    """A ``(2 frames, points)`` measurement matrix (0 where unseen) as a track array ``(frames, points, 2)``."""
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if digest != DINOSAUR_SHA256:
        raise SystemExit(f"{path}: sha256 {digest} is not the dinosaur tracks' {DINOSAUR_SHA256}")
    M = np.loadtxt(path)
    x, y = M[0::2], M[1::2]
    seen = (x != 0) & (y != 0)
    return np.stack([np.where(seen, x, np.nan), np.where(seen, y, np.nan)], axis=2)


def run_real(path: Path, window: int, wrong: int, seed: int) -> dict:
    """Print the real-track scores; returns them."""
    rng = np.random.default_rng(seed)
    tracks = load_measurement_matrix(path)
    correct_B, correct_b, wrong_B, wrong_b, models = [], [], [], [], 0
    for start in range(len(tracks) - window + 1):
        block = tracks[start:start + window]
        whole = np.flatnonzero(~np.isnan(block[..., 0]).any(axis=0))
        if len(whole) < 8:
            continue
        block = block[:, whole]
        spec = acquire_point_set(block, "dinosaur", frames=slice(0, None, 2))
        models += 1
        scores = score_point_set(spec, block)
        correct_B += [v.f_B for v in scores]
        correct_b += [v.f_b for v in scores]
        for _ in range(wrong):
            shuffled = score_point_set(spec, block[:, rng.permutation(len(whole))])
            wrong_B += [v.f_B for v in shuffled]
            wrong_b += [v.f_b for v in shuffled]
    cB, cb, wB, wb = (np.array(v) for v in (correct_B, correct_b, wrong_B, wrong_b))
    print(f"\nReal tracks (§4.2.2): {path.name}, {len(tracks)} frames; {models} models, one per {window}-frame window "
          f"with >= 8 points seen throughout, acquired on every other frame, scored on all; {wrong} random wrong "
          "correspondences per model")
    print(f"  {'':22}  {'f_B mean +- std':>20}  {'f_b mean +- std':>20}")
    print(f"  {'correct':22}  {np.mean(cB):9.4f} +- {np.std(cB):7.4f}  {np.mean(cb):9.4f} +- {np.std(cb):7.4f}")
    print(f"  {'wrong':22}  {np.nanmean(wB):9.4f} +- {np.nanstd(wB):7.4f}  {np.nanmean(wb):9.4f} +- {np.nanstd(wb):7.4f}")
    print(f"  {'paper, correct':22}  {0.0264:9.4f} +- {0.0157:7.4f}  {0.0194:9.4f} +- {0.0217:7.4f}  (ping-pong sequence)")
    print(f"  wrong / correct: f_B {np.nanmean(wB) / np.mean(cB):.0f}x, f_b {np.nanmean(wb) / np.mean(cb):.0f}x "
          "(target >= 5x)")
    return {"file": path.name, "frames": len(tracks), "models": models, "window": window, "wrong_per_model": wrong,
            "correct": {"f_B_mean": float(np.mean(cB)), "f_B_std": float(np.std(cB)), "f_b_mean": float(np.mean(cb)),
                        "f_b_std": float(np.std(cb))},
            "wrong": {"f_B_mean": float(np.nanmean(wB)), "f_B_std": float(np.nanstd(wB)),
                      "f_b_mean": float(np.nanmean(wb)), "f_b_std": float(np.nanstd(wb))},
            "ratio_f_B": float(np.nanmean(wB) / np.mean(cB)), "ratio_f_b": float(np.nanmean(wb) / np.mean(cb))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fig3", action="store_true", help="§4.2.1 simulations (Fig. 3)")
    parser.add_argument("--accuracy", action="store_true", help="shape accuracy against Tomasi-Kanade")
    parser.add_argument("--cost", action="store_true", help="incremental update against recomputing")
    parser.add_argument("--objects", type=int, default=100, help="random objects per distance and type (--fig3)")
    parser.add_argument("--views", type=int, default=10, help="new views per object (--fig3)")
    parser.add_argument("--trials", type=int, default=50, help="objects per noise level (--accuracy)")
    parser.add_argument("--index", action="store_true", help="index lookup against stored models, recognition")
    parser.add_argument("--frames", type=int, default=40, help="recognition frames per noise level (--index)")
    parser.add_argument("--models", type=int, default=50, help="stored models for recognition (--index)")
    parser.add_argument("--real", type=Path, metavar="FILE", help="§4.2.2 on the dinosaur tracks (see the docstring)")
    parser.add_argument("--window", type=int, default=10, help="frames per model (--real)")
    parser.add_argument("--wrong", type=int, default=20, help="wrong correspondences per model (--real)")
    parser.add_argument("--seed", type=int, default=1)
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    results: dict = {}
    everything = not (args.fig3 or args.accuracy or args.cost or args.index or args.real)
    print(f"bench_shape {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.node()}, "
          f"{os.cpu_count()} cpus, load {os.getloadavg()[0]:.2f}")
    if args.fig3 or everything:
        results["fig3"] = run_fig3(args.objects, args.views, args.seed)
    if args.accuracy or everything:
        results["accuracy"] = run_accuracy(args.trials, args.seed)
    if args.cost or everything:
        results["cost"] = run_cost(args.seed)
    if args.index or everything:
        results["index"] = {"lookup": run_index(args.seed),
                            "recognition": run_recognition(args.seed, args.frames, args.models)}
    if args.real:
        results["real"] = run_real(args.real, args.window, args.wrong, args.seed)
    report.write(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
