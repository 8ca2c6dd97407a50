"""The offline search behind ``_stability_patterns.PENTAGON_LAYOUT`` (the paper's pentagon pattern for Table XII).

Every :class:`_stability_patterns.PentagonLayout` gives Table XII's design
values exactly (the bases are solved, the motions preserve the invariants);
what the layout decides is whether the four pentagons can be measured and
how precisely.  This script scores a layout by the largest first-order
``sigma/|I|`` of the six pair invariants at 0 and 60 deg slant (26 cm), with
each corner's covariance from the bench's own model of a corner
(``_stability_imaging.intersect_sides``: two total-least-squares side lines, 1.4 edge points
per px over the middle 70 % of each side, ``EDGE_SIGMA`` px per point), plus
penalties for what the bench cannot measure:

- pentagons closer than ``GAP`` mm to each other;
- interior angles outside 55-135 deg in the plane (30-160 deg in the
  70 deg image), sides shorter than ``MIN_SIDE`` mm;
- corner-to-centroid radii outside 15-``MAX_RADIUS`` mm (sensible sizes:
  the five-point pattern's pentagons have 26 mm);
- corners within 15 px of the image border at 0, 60 or 70 deg.

The search is CMA-ES over the layout's 35 numbers (motions, placement,
stretch, the 20 corner anomalies).  Run
``.venv/bin/python bench/search_pentagon_layout.py`` to score the committed
layout, ``--search [--start committed|plain] [--seed N] [--iterations N]``
to search (about a minute per 300 iterations on one core) and print a
layout to paste into ``_stability_patterns.py``.
"""

from __future__ import annotations

import argparse
import math
import sys

from _common import JsonReport, add_json_option

import _stability_imaging as imaging
import _stability_measure as measure
import _stability_patterns as patterns
import numpy as np
from invariant_recognition.errors import InvariantRecognitionError
from invariant_recognition.invariants.uncertainty import pair_invariants_covariance

EDGE_SIGMA = 0.05  # px, scatter of one sub-pixel edge point about its side line (scale only)
GAP = 8.0  # mm between pentagons
MIN_SIDE = 10.0  # mm
MAX_RADIUS = 42.0  # mm, corner to centroid
SCORED_SLANTS = (0.0, 60.0)  # deg, at measure.ROTATION_DISTANCE
CHECKED_SLANTS = (0.0, 60.0, 70.0)  # deg: corners in the image


def layout_from_vector(x: np.ndarray) -> patterns.PentagonLayout:
    """``x``: motions B, D, C (rad, t, rad) x 3, scale, rotation (rad), shift x 2, 20 anomalies (rad), stretch, its direction (rad)."""
    deg = [math.degrees(v) for v in x]
    angles = {name: tuple(deg[13 + 5 * k : 18 + 5 * k]) for k, name in enumerate("ABCD")}
    return patterns.PentagonLayout(
        b_motion=(deg[0], float(x[1]), deg[2]), d_motion=(deg[3], float(x[4]), deg[5]),
        c_motion=(deg[6], float(x[7]), deg[8]), scale=float(x[9]), rotation_deg=deg[10],
        shift=(float(x[11]), float(x[12])), stretch=float(x[33]), stretch_deg=deg[34], angles=angles,
    )


def vector_from_layout(lay: patterns.PentagonLayout) -> np.ndarray:
    r = math.radians
    head = [r(lay.b_motion[0]), lay.b_motion[1], r(lay.b_motion[2]), r(lay.d_motion[0]), lay.d_motion[1],
            r(lay.d_motion[2]), r(lay.c_motion[0]), lay.c_motion[1], r(lay.c_motion[2]), lay.scale,
            r(lay.rotation_deg), lay.shift[0], lay.shift[1]]
    angles = [r(a) for name in "ABCD" for a in lay.angles[name]]
    return np.array(head + angles + [lay.stretch, r(lay.stretch_deg)])


def plain_start() -> np.ndarray:
    """A hand-made start: B's corners over the far end of its ellipse, D beside A, C's over the far end of C."""
    r = np.radians
    return np.concatenate([[0.0] * 9, [25.0, 0.0, -60.0, -20.0], r([54, 126, 198, 270, 342]),
                           r([-65, -35, 0, 35, 65]), r([-70, -35, 0, 35, 70]), r([18, 90, 162, 234, 306]), [1.0, 0.0]])


def _corner_covariances(v: np.ndarray) -> np.ndarray:
    """The bench's first-order corner covariances for a polygon with exact corners ``v`` (px)."""
    lines = []
    for k in range(len(v)):
        a, b = v[k], v[(k + 1) % len(v)]
        length = float(np.linalg.norm(b - a))
        tangent = (b - a) / length
        normal = np.array([-tangent[1], tangent[0]])
        mid = (a + b) / 2
        lines.append((normal, float(normal @ mid), EDGE_SIGMA, mid, 0.7 * length / math.sqrt(12),
                      max(int(1.4 * length), 6)))
    return imaging.intersect_sides(lines).covariances


def _polygon_gap(p: np.ndarray, q: np.ndarray) -> float:
    """Distance between two convex polygons (0 when they overlap)."""
    for poly in (p, q):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.column_stack([-edges[:, 1], edges[:, 0]])
        a, b = p @ normals.T, q @ normals.T
        if np.any((a.max(axis=0) < b.min(axis=0)) | (b.max(axis=0) < a.min(axis=0))):
            break
    else:
        return 0.0

    def to_sides(poly: np.ndarray, pts: np.ndarray) -> float:
        start, edge = poly, np.roll(poly, -1, axis=0) - poly
        t = np.einsum("ijk,ik->ij", pts[None] - start[:, None], edge) / np.einsum("ik,ik->i", edge, edge)[:, None]
        near = start[:, None] + np.clip(t, 0, 1)[:, :, None] * edge[:, None]
        return float(np.linalg.norm(near - pts[None], axis=2).min())

    return min(to_sides(p, q), to_sides(q, p))


def score(x: np.ndarray) -> tuple[float, float, float]:
    """(log of the largest predicted sigma/|I|) + penalty, that sigma, the penalty; inf when invalid."""
    try:
        pattern = patterns.pentagon_conic_pattern(layout_from_vector(x))
    except (InvariantRecognitionError, RuntimeError, np.linalg.LinAlgError):
        return math.inf, math.inf, math.inf
    polys = {n: patterns.boundary_order(v) for n, v in pattern.polygons.items()}
    penalty = 0.0
    for v in polys.values():
        sides = np.linalg.norm(v - np.roll(v, -1, axis=0), axis=1)
        radius = float(np.linalg.norm(v - v.mean(axis=0), axis=1).max())
        penalty += _angle_penalty(v, 55, 135) + 10 * float(np.sum(np.maximum(0, MIN_SIDE - sides) ** 2))
        penalty += 10 * (max(0.0, radius - MAX_RADIUS) ** 2 + max(0.0, 15 - radius) ** 2)
    names = list(polys)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            penalty += 10 * max(0.0, GAP - _polygon_gap(polys[a], polys[b])) ** 2
    worst = 0.0
    for slant in CHECKED_SLANTS:
        hom = imaging.homography(slant, measure.ROTATION_DISTANCE)
        image = {n: measure.project_points(hom, v) for n, v in pattern.polygons.items()}
        for v in image.values():
            penalty += float(np.sum(np.maximum(0, 15 - v) ** 2))
            penalty += float(np.sum(np.maximum(0, v - [imaging.WIDTH - 16, imaging.HEIGHT - 16]) ** 2))
        if slant not in SCORED_SLANTS:
            penalty += sum(_angle_penalty(patterns.boundary_order(v), 30, 160) for v in image.values())
            continue
        conics = {n: imaging.conic_through_points(v, _corner_covariances(v)) for n, v in image.items()}
        for pair in patterns.PAPER_CONICS:
            (ma, ca), (mb, cb) = conics[pair[0]], conics[pair[1]]
            try:
                res = pair_invariants_covariance(ma, ca, mb, cb)
            except InvariantRecognitionError:
                return math.inf, math.inf, math.inf
            worst = max(worst, float(np.max(np.sqrt(np.abs(np.diag(res.covariance))) / np.abs(res.values))))
    return math.log(worst) + penalty, worst, penalty


def _angle_penalty(v: np.ndarray, low: float, high: float) -> float:
    out = 0.0
    for k in range(len(v)):
        u, w = v[k - 1] - v[k], v[(k + 1) % len(v)] - v[k]
        angle = math.degrees(math.acos(np.clip(u @ w / (np.linalg.norm(u) * np.linalg.norm(w)), -1, 1)))
        out += max(0.0, low - angle) ** 2 + max(0.0, angle - high) ** 2
    return out


def cma_es(func, x0: np.ndarray, steps: np.ndarray, iterations: int, seed: int, population: int = 16) -> np.ndarray:
    """Minimise ``func`` by the standard CMA-ES (Hansen's defaults), from ``x0`` with per-coordinate ``steps``."""
    rng = np.random.default_rng(seed)
    n, mu = len(x0), population // 2
    weights = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    weights /= weights.sum()
    mueff = 1 / float(np.sum(weights**2))
    cc, cs = (4 + mueff / n) / (n + 4 + 2 * mueff / n), (mueff + 2) / (n + mueff + 5)
    c1 = 2 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
    damps = 1 + 2 * max(0.0, math.sqrt((mueff - 1) / (n + 1)) - 1) + cs
    chi = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
    mean, sigma = np.array(x0, dtype=float), 1.0
    cov, pc, ps = np.diag(np.asarray(steps, dtype=float) ** 2), np.zeros(n), np.zeros(n)
    best, best_value = mean.copy(), func(mean)
    for gen in range(iterations):
        vals, vecs = np.linalg.eigh(cov)
        root = np.sqrt(np.maximum(vals, 1e-20))
        y = (rng.standard_normal((population, n)) * root) @ vecs.T
        values = np.array([func(mean + sigma * yi) for yi in y])
        order = np.argsort(values)
        if values[order[0]] < best_value:
            best, best_value = mean + sigma * y[order[0]], float(values[order[0]])
        step = weights @ y[order[:mu]]
        mean = mean + sigma * step
        ps = (1 - cs) * ps + math.sqrt(cs * (2 - cs) * mueff) * (vecs @ ((vecs.T @ step) / root))
        hsig = np.linalg.norm(ps) / math.sqrt(1 - (1 - cs) ** (2 * (gen + 1))) / chi < 1.4 + 2 / (n + 1)
        pc = (1 - cc) * pc + hsig * math.sqrt(cc * (2 - cc) * mueff) * step
        top = y[order[:mu]]
        cov = ((1 - c1 - cmu) * cov + c1 * (np.outer(pc, pc) + (1 - hsig) * cc * (2 - cc) * cov)
               + cmu * (top.T * weights) @ top)
        sigma *= math.exp((cs / damps) * (np.linalg.norm(ps) / chi - 1))
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--search", action="store_true", help="search instead of only scoring the committed layout")
    parser.add_argument("--start", choices=("committed", "plain"), default="committed")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--step", type=float, default=0.3, help="scale of the initial search steps")
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    x = vector_from_layout(patterns.PENTAGON_LAYOUT)
    total, worst, penalty = score(x)
    print(f"committed layout: largest predicted sigma/|I| {worst:.3g} (edge sigma {EDGE_SIGMA} px), penalty {penalty:.3g}")
    results: dict = {"edge_sigma_px": EDGE_SIGMA, "committed": {"sigma_rel": worst, "penalty": penalty, "score": total}}
    if not args.search:
        report.write(results)
        return 0
    start = x if args.start == "committed" else plain_start()
    steps = args.step * np.concatenate([[0.15] * 9, [2, 0.1, 5, 5], [0.12] * 20, [0.05, 0.3]])
    found = cma_es(lambda q: score(q)[0], start, steps, args.iterations, args.seed)
    total, worst, penalty = score(found)
    print(f"found: largest predicted sigma/|I| {worst:.3g}, penalty {penalty:.3g}")
    print(layout_from_vector(found))
    results["found"] = {"sigma_rel": worst, "penalty": penalty, "score": total, "start": args.start, "seed": args.seed,
                        "iterations": args.iterations, "layout": repr(layout_from_vector(found))}
    report.write(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
