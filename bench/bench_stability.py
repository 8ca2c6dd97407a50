"""Stability of the plane projective invariants: the experiment of Forsyth et al. §VI.

Four test patterns, each imaged in the paper's three sequences (§VI-A):

- **rotation**: pattern 26 cm from the camera, rotated about the vertical
  axis from 0 to 80 degrees in 5-degree steps (angle between the optical axis
  and the pattern normal);
- **reduction**: the rotation images resampled to 75 % by linear
  interpolation (``cv2.resize``, ``INTER_LINEAR``);
- **translation**: the pattern fronto-parallel, moved along the optical axis
  from 26 to 210 cm.

Patterns (plane units mm; design values computed from the geometry):

- ``cross_ratio`` (Table X): three sets of four concentric squares,
  alternately black and white, sized so that the cross ratio of their
  corners along the diagonal is 8/3, 12 and 4; each set gives two values
  per image (the four upper-left and the four lower-right corners, projected
  onto the line fitted to all eight, as in the paper).
- ``five_points`` (Table XI): three black pentagons, A regular (0.618,
  2.618), B and C built (fifth vertex solved linearly in the canonical frame
  of the first four) to the paper's design values (0.401, 4.41) and
  (0.858, 1.197).
- ``pentagon_conics`` (Tables XII and XIII; the paper's pattern, §VI-D:
  "four pentagons.  The vertices of each pentagon define a unique
  ellipse"): four black pentagons A, B, C, D; each conic is the one
  through a pentagon's five corners.  Table XII's values fix how the conics
  lie: AB's pencil has a complex pair of eigenvalues (A and B cross at two
  points, close to the double contact of a circle inside a 3.1 : 1
  ellipse), AD's two negative ones (disjoint), CD's three positive ones
  (nested; with pentagons that must not overlap, D inside C).  So B's
  conic surrounds most of A's and C's surrounds D's, and the corners of B
  and C sit on the parts of their conics away from A and D.  The base
  conics are solved by Newton (:func:`pentagon_base_conics`), then placed
  by projective motions that preserve A (or D) and so every invariant
  (:class:`PentagonLayout`); the placement and the corners' positions on
  their ellipses came from an offline search for the smallest first-order
  sigma with measurable pentagons (:data:`PENTAGON_LAYOUT`,
  ``bench/search_pentagon_layout.py``).  Corner-to-
  centroid radii A 25, B 42, C 41, D 19 mm (the five-point pentagons: 26);
  shortest sides 14, 12, 11, 13 mm; corners 68-135 deg.  The residual of
  the design (conics through the design corners against Table XII) is
  printed.  Table XIII: distances between corners x1..x4 of D with the
  conic through C's corners (our choice; the paper does not say which of
  its points it used, so its figures are for scale).
- ``conics`` (Table XII again, on discs, measured both on the bench
  renderer and through the project's renderer and detector, which is what
  the recognition system uses): a black disc A (radius 36 mm, 69 px at
  26 cm) holding a white disc B (11.6 mm, 22 px), concentric, ``I1 = 4.47``
  solved (a concentric pair has one degree of freedom: ``I2`` is 5.454
  against the paper's 5.46); a white disc D (11.3 mm, 22 px), its radius and
  distance from A solved for AD, inside a black ellipse C (68.9 x 17.7 mm,
  132 x 34 px), concentric, both CD values solved.  CD's values force C and D to nest or to cross at
  four points (two disjoint ovals give negative eigenvalues, so "C beside
  D" is impossible), and D inside C is the nesting in which both are large.  The black ring between
  them is 6.4 mm wide (12 px at 26 cm, 2 px at 175 cm), so at the far end of
  the translation sequence D's and C's edges blur together and AD and CD
  degrade there.

Camera: 640 x 484 px (the paper's frame grabber), f = 500 px, principal
point at the centre.  Images are rendered exactly (analytic inside tests at
89 points of a Fibonacci lattice in every pixel an edge crosses, so edges in
any direction are placed to ~1/89 px; a square grid would quantise
axis-aligned edges to its spacing), then blurred (Gaussian,
sigma 0.8 px), given Gaussian noise (sigma 2 grey levels) and quantised to
8 bits.  This renderer is the bench's own because the project renderer
(``invariant_recognition/render``) draws ellipses and rounded outlines but
no sharp polygons; the conic pattern is also rendered by the project's
renderer (below).

Features:

- **points** are polygon corners found as intersections of edge lines:
  Otsu threshold -> ``cv2.findContours`` -> ``cv2.approxPolyDP`` for the
  coarse polygon -> sub-pixel edge points along each side (mid-level
  crossing of the intensity profile across the edge, bicubic sampling --
  bilinear would bias the crossing by up to 0.05 px with the sub-pixel
  phase -- re-centred once; points whose profile has less than 70 % of the
  image contrast, i.e. a neighbouring edge inside it, are dropped) ->
  total-least-squares line per side -> corners, the whole done twice.
  Ellipse centres are not used (the image of a centre is not the centre
  of the image ellipse).
- **conics** are fitted to sub-pixel edge points taken across the coarse
  ``cv2.fitEllipse`` of each contour, moved outwards by ``sigma^2 kappa / 2``
  (the mid-level contour of a blurred curved edge lies inside it; ``sigma``
  is the image's edge blur measured on its longest boundary, ``kappa`` the
  curvature), with the project's conic fitter
  (``invariant_recognition.detection.fitting.fit_conic``, which also gives the 6x6
  covariance used for the first-order prediction) when it is importable,
  else ``cv2.fitEllipseAMS``.  The disc pattern's Table XII is printed a
  second time for the project's own pipeline: ``render.scene.render_frame``
  (A-B and C-D as annuli on a card) and ``detector.detect_conics``, when
  both are importable.
- **five-point conics** (pentagon pattern): the conic through a pentagon's
  five refined corners (null vector of the 5 x 6 design matrix), with its
  6x6 covariance propagated to first order from the corners' 2x2
  covariances (:func:`conic_through_points`).

Correspondence is given (as in the paper, "points are uniquely labelled"):
features are matched to the design by the known homography.

Output, per table: the design values (ours, then the paper's), mean +- std
per motion range for our runs with the paper's figures under them, the
"All" row and sigma/|I| (and, for the conic pairs, sigma/I^2 as the
paper's last row of Table XII; under Table XII also the paper's "All" row
and the sigma/|I| it implies), the first-order sigma predicted by
:mod:`invariant_recognition.invariants.uncertainty` from the fitted features, and,
under each Table XII, the stability target per pair for that pattern:
"AB met" / "AB NOT met" for sigma/|I| <= 2e-3 over rotation 0-60 deg (a
pair not measured at every angle up to 60 deg is not met).

Which pattern the target speaks for: the recognition system's conics are
fitted to edge curves, as the disc pattern's are (through the project's
renderer and detector); the pentagon pattern reproduces the paper's own
construction, a conic through exactly five detected corners, whose sigma
grows with I^2 (§VI-D).  With it the paper's own "All" row gives
sigma/|I| of 2.2e-3 to 1.7e-2, every one of the six above 2e-3, so the
pentagon lines compare our corners and five-point conics with the paper's,
and the disc lines carry the target.

Run: ``.venv/bin/python bench/bench_stability.py [--quick] [--seed N]``
(230 images; ``--quick`` uses 10-degree steps and every other distance, 120
images).  The patterns are in ``_stability_patterns.py``, the camera,
renderer and feature extraction in ``_stability_imaging.py``, the
sequences and the measurement of each image in ``_stability_measure.py``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass

from _common import JsonReport, add_json_option

import numpy as np
from _stability_imaging import BLUR_SIGMA, FOCAL, HEIGHT, NOISE_SIGMA, WIDTH
from _stability_measure import (
    DISTANCES,
    REDUCTION,
    ROTATION_DISTANCE,
    ROTATIONS,
    Sample,
    design_values,
    run_pattern,
    run_project_conics,
)
from _stability_patterns import (
    DISTANCE_POINTS,
    DISTANCE_REFERENCE,
    PAPER_CONICS,
    conic_pattern,
    cross_ratio_pattern,
    design_residual,
    five_point_pattern,
    pentagon_conic_pattern,
)

TARGET_SIGMA_REL = 2e-3  # conic-pair sigma/|I| up to 60 deg


@dataclass(frozen=True)
class Row:
    """One row of a table: label, motion kind, parameter range (deg or mm), paper's values per column."""

    label: str
    motion: str | None
    low: float
    high: float
    paper: dict[str, str]


def _collect(samples: list[Sample], rows: list[Row], key: str, column: int) -> tuple[np.ndarray, np.ndarray]:
    values, sigmas = [], []
    for s in samples:
        if not any(r.motion == s.motion and r.low <= s.parameter <= r.high for r in rows):
            continue
        if key in s.values:
            v, p = s.values[key]
            values.extend(v[:, column].tolist())
            if p is not None:
                sigmas.extend(p[:, column].tolist())
    return np.array(values), np.array(sigmas)


def _fmt(values: np.ndarray, digits: int) -> str:
    if len(values) < 2:
        return "(n/a)".ljust(digits * 2 + 8)
    return f"{values.mean():.{digits}f} ± {values.std(ddof=1):.{digits}f}"


def print_table(title: str, columns: list[tuple[str, str, int]], rows: list[Row], samples: list[Sample],
                design: dict[str, np.ndarray], paper_design: dict[str, str], paper_rel: dict[str, str],
                rel_power: int | tuple[int, ...] = 1, target: float | None = None,
                pattern_label: str = "", paper_all: dict[str, str] | None = None) -> dict:
    """Print one table; ``columns``: (header, invariant key, value index).  Returns its figures.

    ``rel_power``: the powers ``p`` of the ``sigma/|I|^p`` rows printed (the
    paper's own figures go under the last one).

    With ``target``, a last line says per invariant key (conic pair) whether
    sigma/|I| over rotation 0-60 deg is within it (:func:`_target_line`).
    ``paper_all``: the paper's "All" row (``"mean ± std"`` per column), printed
    under ours with the sigma/|I| it implies.
    """
    width = 19
    print(f"\n{title}")
    print(f"{'motion':<12}{'range':<16}" + "".join(f"{h:>{width}}" for h, _, _ in columns))
    print(f"{'design':<12}{'ours':<16}" + "".join(f"{design[k][c]:>{width}.4g}" for _, k, c in columns))
    print(f"{'':<12}{'paper':<16}" + "".join(f"{paper_design[h]:>{width}}" for h, _, _ in columns))
    digits = 4
    figures: dict = {"title": title, "columns": {h: {"design": design[k][c], "rows": []} for h, k, c in columns}}
    for row in rows:
        for h, k, c in columns:
            figures["columns"][h]["rows"].append({"label": row.label, "motion": row.motion, "low": row.low,
                                                  "high": row.high, **_moments(_collect(samples, [row], k, c)[0])})
        rng = f"{row.low:g}°↔{row.high:g}°" if row.motion != "translation" else f"{row.low / 10:g}↔{row.high / 10:g} cm"
        cells = "".join(f"{_fmt(_collect(samples, [row], k, c)[0], digits):>{width}}" for _, k, c in columns)
        counts = [len(_collect(samples, [row], k, c)[0]) for _, k, c in columns]
        print(f"{row.label:<12}{rng:<16}{cells}   n={min(counts)}..{max(counts)}")
        print(f"{'  paper':<12}{'':<16}" + "".join(f"{row.paper.get(h, ''):>{width}}" for h, _, _ in columns))
    powers = (rel_power,) if isinstance(rel_power, int) else tuple(rel_power)
    all_cells, pred_cells = "", ""
    rel_cells = {p: "" for p in powers}
    for h, k, c in columns:
        v, pred = _collect(samples, rows, k, c)
        all_cells += f"{_fmt(v, digits):>{width}}"
        for p in powers:
            rel = v.std(ddof=1) / abs(v.mean()) ** p if len(v) > 1 else math.nan
            rel_cells[p] += f"{rel:>{width}.2g}"
        predicted = np.median(pred) if len(pred) else math.nan
        pred_cells += f"{predicted:>{width}.2g}"
        figures["columns"][h].update(
            all=_moments(v), first_order_sigma=predicted,
            sigma_rel={str(p): v.std(ddof=1) / abs(v.mean()) ** p if len(v) > 1 else math.nan for p in powers})
    print(f"{'All':<12}{'':<16}{all_cells}")
    if paper_all:
        print(f"{'  paper':<12}{'':<16}" + "".join(f"{paper_all.get(h, ''):>{width}}" for h, _, _ in columns))
    for p in powers:  # the paper's figures sit under the last (its Table XII gives sigma/I^2)
        label = "σ/I" if p == 1 else f"σ/I^{p}"
        print(f"{label:<12}{'ours':<16}{rel_cells[p]}")
        if p == 1 and paper_all:
            print(f"{'':<12}{'paper (All)':<16}" + "".join(f"{_paper_rel(paper_all.get(h, '')):>{width}}"
                                                         for h, _, _ in columns))
    print(f"{'':<12}{'paper':<16}" + "".join(f"{paper_rel.get(h, ''):>{width}}" for h, _, _ in columns))
    print(f"{'first-order σ':<16}{'(median)':<12}{pred_cells}")
    if target is not None:
        verdicts = _target_verdicts(samples, columns, target)
        print(_target_line(verdicts, target, pattern_label))
        figures["target"] = {"sigma_rel": target, "pattern": pattern_label, "pairs": verdicts}
    return figures


def _moments(values: np.ndarray) -> dict:
    """Mean, sample std and count, as :func:`_fmt` prints them (mean and std None below two values)."""
    if len(values) < 2:
        return {"mean": None, "std": None, "n": len(values)}
    return {"mean": float(values.mean()), "std": float(values.std(ddof=1)), "n": len(values)}


def _paper_rel(cell: str) -> str:
    """sigma/|I| of a paper cell ``"mean ± std"`` (empty when the cell is empty)."""
    if not cell:
        return ""
    mean, std = (float(x) for x in cell.split("±"))
    return f"{std / abs(mean):.2g}"


def _target_verdicts(samples: list[Sample], columns: list[tuple[str, str, int]], target: float) -> list[dict]:
    """Per invariant key over rotation 0-60 deg: ``key``, ``met``, ``sigma_rel`` per column, angles ``missing``.

    A key is met when every one of its columns has sigma/|I| <= ``target``
    over the rotation images up to 60 deg *and* was measured at every one
    of those angles (a pair lost at some angles is "not met", with the
    angles it was missing at).
    """
    window = Row("", "rotation", 0, 60, {})
    angles = sorted({s.parameter for s in samples if s.motion == "rotation" and s.parameter <= 60})
    verdicts = []
    for key in dict.fromkeys(k for _, k, _ in columns):
        missing = [a for a in angles if not any(s.motion == "rotation" and s.parameter == a and key in s.values
                                                for s in samples)]
        rels = []
        for _, k, c in columns:
            if k == key:
                v, _ = _collect(samples, [window], k, c)
                rels.append(v.std(ddof=1) / abs(v.mean()) if len(v) > 1 else math.nan)
        met = not missing and all(np.isfinite(r) and r <= target for r in rels)
        verdicts.append({"key": key, "met": met, "sigma_rel": rels, "missing": missing})
    return verdicts


def _target_line(verdicts: list[dict], target: float, pattern_label: str) -> str:
    """``target: <pattern>: AB met (s1, s2); ...``: the verdicts of :func:`_target_verdicts` as one line."""
    cells = []
    for v in verdicts:
        detail = ", ".join(f"{r:.2g}" for r in v["sigma_rel"])
        if v["missing"]:
            detail += f"; not measured at {', '.join(f'{a:g}°' for a in v['missing'])}"
        cells.append(f"{v['key']} {'met' if v['met'] else 'NOT met'} (σ/|I| {detail})")
    label = f" [{pattern_label}]" if pattern_label else ""
    return f"target σ/|I| <= {target:g} up to 60° slant{label}: " + "; ".join(cells)


def _largest(samples: list[Sample], key: str) -> dict[str, float | None]:
    """Largest angle (deg) / distance (mm) at which ``key`` was measured, per sequence (None: never)."""
    found = {motion: [s.parameter for s in samples if s.motion == motion and key in s.values]
             for motion in ("rotation", "reduction", "translation")}
    return {motion: max(values) if values else None for motion, values in found.items()}


def _limits(samples: list[Sample], key: str, figures: dict) -> str:
    """Largest angle / distance at which ``key`` was measured in each sequence; kept in ``figures["found_up_to"]``."""
    largest = _largest(samples, key)
    figures.setdefault("found_up_to", {})[key] = largest

    def cell(motion: str, unit: str, div: float) -> str:
        value = largest[motion]
        return f"{value / div:g}{unit} ({motion})" if value is not None else f"never ({motion})"

    return f"{key}: found up to " + ", ".join(
        [cell("rotation", "°", 1), cell("reduction", "°", 1), cell("translation", " cm", 10)]
    )


# Tables --------------------------------------------------------------------------------


def table_x(samples: list[Sample], design: dict) -> dict:
    """Seed Table X: the cross ratio."""
    rows = [
        Row("Rotation", "rotation", 0, 60, {"cr_A": "2.69 ± 0.02", "cr_B": "11.9 ± 0.1", "cr_C": "4.02 ± 0.06"}),
        Row("", "rotation", 0, 50, {"cr_A": "2.69 ± 0.02", "cr_B": "12.00 ± 0.06", "cr_C": "4.00 ± 0.06"}),
        Row("Reduction", "reduction", 0, 50, {"cr_A": "2.69 ± 0.03", "cr_B": "12.0 ± 0.2", "cr_C": "4.00 ± 0.05"}),
        Row("Translation", "translation", 260, 920, {"cr_A": "2.74 ± 0.03", "cr_B": "12.3 ± 0.2", "cr_C": "4.08 ± 0.05"}),
    ]
    cols = [("cr_A", "cr_A", 0), ("cr_B", "cr_B", 0), ("cr_C", "cr_C", 0)]
    figures = print_table("Table X (seed) — cross ratio; points: corners as intersections of sub-pixel edge lines",
                cols, rows, samples, design, {"cr_A": "2 2/3", "cr_B": "12", "cr_C": "4"},
                {"cr_A": "0.02", "cr_B": "0.02", "cr_C": "0.02"})
    for key in ("cr_A", "cr_B", "cr_C"):
        print("  " + _limits(samples, key, figures))
    return figures


def table_xi(samples: list[Sample], design: dict) -> dict:
    """Seed Table XI: the five-point invariants."""
    paper = {
        "Rotation": ("0.60 ± 0.02", "2.7 ± 0.1", "0.401 ± 0.003", "4.4 ± 0.1", "0.853 ± 0.003", "1.199 ± 0.005"),
        "Rotation70": ("0.613 ± 0.006", "2.65 ± 0.03", "0.401 ± 0.003", "4.40 ± 0.05", "0.859 ± 0.002", "1.196 ± 0.003"),
        "Reduction": ("0.61 ± 0.01", "2.71 ± 0.07", "0.402 ± 0.008", "4.40 ± 0.05", "0.858 ± 0.003", "1.199 ± 0.005"),
        "Translation": ("0.610 ± 0.007", "2.68 ± 0.06", "0.412 ± 0.007", "4.27 ± 0.09", "0.852 ± 0.004", "1.211 ± 0.009"),
    }
    heads = ["IA_1", "IA_2", "IB_1", "IB_2", "IC_1", "IC_2"]
    rows = [
        Row("Rotation", "rotation", 0, 80, dict(zip(heads, paper["Rotation"]))),
        Row("", "rotation", 0, 70, dict(zip(heads, paper["Rotation70"]))),
        Row("Reduction", "reduction", 0, 70, dict(zip(heads, paper["Reduction"]))),
        Row("Translation", "translation", 260, 2050, dict(zip(heads, paper["Translation"]))),
    ]
    cols = [(h, h[1], int(h[-1]) - 1) for h in heads]
    figures = print_table("Table XI (seed) — five coplanar points; points: pentagon vertices as edge-line intersections",
                cols, rows, samples, design,
                dict(zip(heads, ["0.618", "2.618", "0.401", "4.41", "0.858", "1.197"])),
                dict(zip(heads, ["0.02", "0.03", "0.02", "0.02", "0.006", "0.007"])))
    for key in ("A", "B", "C"):
        print("  " + _limits(samples, key, figures))
    return figures


def table_xii(samples: list[Sample], design: dict, source: str, pattern_label: str) -> dict:
    """Seed Table XII: the conic-pair invariants (paper's pairs AB, AD, CD); ``source``: how conics were found."""
    heads = ["IAB_1", "IAB_2", "IAD_1", "IAD_2", "ICD_1", "ICD_2"]
    paper = {
        "r70": ("4.46 ± 0.06", "5.44 ± 0.02", "-30.1 ± 0.6", "-69.7 ± 0.4", "9.02 ± 0.06", "6.46 ± 0.03"),
        "r65": ("4.47 ± 0.01", "5.43 ± 0.01", "-30.3 ± 0.3", "-69.5 ± 0.3", "9.04 ± 0.03", "6.45 ± 0.02"),
        "red": ("4.47 ± 0.01", "5.46 ± 0.02", "-30.1 ± 0.6", "-70.3 ± 0.1", "8.98 ± 0.09", "6.47 ± 0.02"),
        "tra": ("4.47 ± 0.01", "5.46 ± 0.02", "-30.1 ± 0.2", "-68.5 ± 0.6", "9.02 ± 0.03", "6.46 ± 0.01"),
    }
    rows = [
        Row("Rotation", "rotation", 0, 70, dict(zip(heads, paper["r70"]))),
        Row("", "rotation", 0, 65, dict(zip(heads, paper["r65"]))),
        Row("", "rotation", 0, 60, {}),
        Row("Reduction", "reduction", 0, 65, dict(zip(heads, paper["red"]))),
        Row("Translation", "translation", 260, 2100, dict(zip(heads, paper["tra"]))),
    ]
    cols = [(h, h[1:3], int(h[-1]) - 1) for h in heads]
    figures = print_table(f"Table XII (seed) — two coplanar conics; {source}",
                cols, [r for r in rows if r.paper or r.high == 60], samples, design,
                dict(zip(heads, ["4.47", "5.46", "-30.4", "-70.1", "9.02", "6.46"])),
                dict(zip(heads, ["5e-4", "7e-4", "6e-4", "2e-4", "7e-4", "7e-4"])), rel_power=(1, 2),
                target=TARGET_SIGMA_REL, pattern_label=pattern_label,
                paper_all=dict(zip(heads, ("4.46 ± 0.01", "5.44 ± 0.02", "-30.1 ± 0.5", "-69.7 ± 0.8",
                                           "9.01 ± 0.06", "6.45 ± 0.03"))))
    for key in PAPER_CONICS:
        print("  " + _limits(samples, key, figures))
    return figures


def table_xiii(samples: list[Sample], design: dict) -> dict:
    """Seed Table XIII: the non-Euclidean distance on the pentagon pattern (one pentagon's corners, another's conic)."""
    heads = ["δ(x3,x4)", "δ(x1,x3)", "δ(x1,x2)"]
    keys = ["d34", "d13", "d12"]
    paper = {
        "r70": ("0.382 ± 0.005", "1.096 ± 0.009", "0.0221 ± 0.0007"),
        "r65": ("0.385 ± 0.001", "1.091 ± 0.006", "0.0222 ± 0.0005"),
        "red": ("0.378 ± 0.005", "1.097 ± 0.006", "0.0218 ± 0.0007"),
        "tra": ("0.379 ± 0.007", "1.102 ± 0.004", "0.0227 ± 0.0004"),
    }
    rows = [
        Row("Rotation", "rotation", 0, 70, dict(zip(heads, paper["r70"]))),
        Row("", "rotation", 0, 65, dict(zip(heads, paper["r65"]))),
        Row("Reduction", "reduction", 0, 65, dict(zip(heads, paper["red"]))),
        Row("Translation", "translation", 260, 2100, dict(zip(heads, paper["tra"]))),
    ]
    cols = [(h, k, 0) for h, k in zip(heads, keys)]
    return print_table(f"Table XIII (seed) — non-Euclidean distance (Eq. 13) on the pentagon pattern: x1..x4 = corners 1-4 "
                f"of pentagon {DISTANCE_POINTS}, c = the conic through pentagon {DISTANCE_REFERENCE}'s corners "
                "(the paper does not say which points it used: its values are for scale)",
                cols, rows, samples, design,
                dict(zip(heads, ["0.381", "1.096", "0.0222"])), {})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="10-degree steps and half the distances")
    parser.add_argument("--seed", type=int, default=1991, help="noise seed")
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    rotations = ROTATIONS[::2] if args.quick else ROTATIONS
    distances = DISTANCES[::2] if args.quick else DISTANCES
    print(f"camera {WIDTH}x{HEIGHT} px, f = {FOCAL:g} px; blur σ = {BLUR_SIGMA} px, noise σ = {NOISE_SIGMA} grey levels; "
          f"rotation at {ROTATION_DISTANCE / 10:g} cm, {rotations[0]}°..{rotations[-1]}°; "
          f"translation {distances[0] / 10:g}..{distances[-1] / 10:g} cm; reduction {REDUCTION:.0%}; "
          "conic fit: invariant_recognition.detection.fitting.fit_conic")
    start = time.perf_counter()
    cr_pattern, cr_labels = cross_ratio_pattern()
    cr_samples = run_pattern(cr_pattern, cr_labels, rotations, distances, args.seed)
    results: dict = {"quick": args.quick, "seed": args.seed}
    results["table_x"] = table_x(cr_samples, design_values(cr_pattern, cr_labels))
    fp_pattern = five_point_pattern()
    fp_samples = run_pattern(fp_pattern, None, rotations, distances, args.seed + 1)
    results["table_xi"] = table_xi(fp_samples, design_values(fp_pattern, None))
    pn_pattern = pentagon_conic_pattern()
    pn_design = design_values(pn_pattern, None)
    results["pentagon_design_residual"] = design_residual(pn_design)
    print(f"\npentagon pattern: Table XII design values solved to {design_residual(pn_design):.1e} "
          "(largest |design - paper|, from the conics through the design vertices)")
    pn_samples = run_pattern(pn_pattern, None, rotations, distances, args.seed + 4)
    results["table_xii_pentagons"] = table_xii(pn_samples, pn_design, "the paper's pattern: four pentagons, each conic the one through its five corners "
              "(edge-line intersections), σ propagated from the corner covariances", "pentagons")
    results["table_xiii"] = table_xiii(pn_samples, pn_design)
    cn_pattern = conic_pattern()
    cn_samples = run_pattern(cn_pattern, None, rotations, distances, args.seed + 2)
    cn_design = design_values(cn_pattern, None)
    results["table_xii_discs"] = table_xii(cn_samples, cn_design, "disc pattern, bench renderer; conics fitted (fitting.fit_conic) to the "
              "bench's sub-pixel edge points, curvature bias undone", "discs, bench renderer")
    project = run_project_conics(cn_pattern, rotations, distances, args.seed + 3)
    if project is None:
        print("\n(project renderer / detect_conics not importable: Table XII through the pipeline skipped)")
    else:
        results["table_xii_discs_project"] = table_xii(project, cn_design, "disc pattern, project pipeline: render.scene.render_frame (annuli A-B, C-D) "
                  "-> detector.detect_conics (exact conics)", "discs, project renderer + detector")
        cn_samples = cn_samples + project
    cn_samples = cn_samples + pn_samples
    images, seconds = sum(len(s) for s in (cr_samples, fp_samples, cn_samples)), time.perf_counter() - start
    print(f"\n{images} images in {seconds:.0f} s")
    results.update(images=images, seconds=seconds)
    report.write(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
