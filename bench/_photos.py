"""Ground truth, overlap and matching for the real-photograph detection bench.

The field's criterion (Fornaciari et al. 2014; Lu et al. 2020; Meng et al.
2020): a detected ellipse matches an annotated one when the intersection over
union of the two *filled* ellipses is at least 0.8; each annotation and each
detection is matched at most once.  Precision, recall and F-measure are then
counted over all images of a dataset.

Ellipses here are :class:`invariant_recognition.conic.Ellipse`: centre in
pixels with pixel centres at integer coordinates (0-based), x right, y down;
semi-axes in pixels; ``theta`` the angle of the first axis from +x, radians,
toward +y.

Ground-truth files (one per image) start with the number of ellipses, then
one line ``x y a b angle`` per ellipse, whitespace-separated.  The formats
differ in their conventions (see :data:`GT_FORMATS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from invariant_recognition.conic import Ellipse

__all__ = [
    "GT_FORMATS",
    "GroundTruthError",
    "MatchCounts",
    "Scores",
    "parse_aamed_result",
    "parse_ground_truth",
    "ellipse_iou",
    "match_ellipses",
    "prf",
    "stored_result_counts",
]


class GroundTruthError(ValueError):
    """A ground-truth file that does not follow its format."""


def _fornaciari(x: float, y: float, a: float, b: float, angle: float) -> Ellipse:
    # 0-based pixel centres, semi-axes, angle in degrees.
    return Ellipse(x, y, a, b, math.radians(angle))


def _prasad(x: float, y: float, a: float, b: float, angle: float) -> Ellipse:
    # 1-based (MATLAB) pixel centres, semi-axes, angle in radians.
    return Ellipse(x - 1.0, y - 1.0, a, b, angle)


#: Ground-truth formats by name -> the conversion of one ``x y a b angle`` line.
#:
#: - ``fornaciari``: the random-images and smartphone sets of Fornaciari et al.
#:   (0-based centre, semi-axes, degrees);
#: - ``prasad``: Prasad et al.'s set as the AAMED evaluation reads it (1-based
#:   centre, semi-axes, radians).
GT_FORMATS: dict[str, Callable[[float, float, float, float, float], Ellipse]] = {
    "fornaciari": _fornaciari,
    "prasad": _prasad,
}


def parse_ground_truth(text: str, fmt: str) -> list[Ellipse]:
    """The ellipses of one ground-truth file's ``text`` in format ``fmt`` (see :data:`GT_FORMATS`).

    Raises :class:`GroundTruthError` for an unknown format, a missing or
    wrong count, a line without five numbers, or non-positive axes.
    """
    try:
        convert = GT_FORMATS[fmt]
    except KeyError:
        raise GroundTruthError(f"unknown ground-truth format {fmt!r}; known: {sorted(GT_FORMATS)}") from None
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise GroundTruthError("empty ground-truth file (no count line)")
    try:
        count = int(lines[0].strip())
    except ValueError:
        raise GroundTruthError(f"first line must be the ellipse count, got {lines[0]!r}") from None
    rows = lines[1:]
    if count != len(rows):
        raise GroundTruthError(f"count line says {count} ellipses, file has {len(rows)}")
    out = []
    for row in rows:
        fields = row.split()
        if len(fields) != 5:
            raise GroundTruthError(f"expected 'x y a b angle', got {row!r}")
        try:
            x, y, a, b, angle = (float(f) for f in fields)
        except ValueError:
            raise GroundTruthError(f"non-numeric field in {row!r}") from None
        if not (a > 0 and b > 0 and all(math.isfinite(v) for v in (x, y, angle))):
            raise GroundTruthError(f"axes must be positive and values finite, got {row!r}")
        out.append(convert(x, y, a, b, angle))
    return out


def parse_aamed_result(text: str) -> list[Ellipse]:
    """The ellipses of one AAMED result file (``<image>.fled.txt``, the detector's own output).

    First line: detection time in ms.  Then one line ``flag row col A B
    angle`` per detection: 0-based centre as (row, column), full axis
    lengths in pixels, angle in degrees measured the other way round from
    ours (so ``theta = -angle``); lines with flag 2 are not ellipses and are
    skipped, as AAMED's own evaluation skips them.

    Raises :class:`GroundTruthError` for a missing time line, a line without
    six numbers, or non-positive axes.
    """
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise GroundTruthError("empty AAMED result file (no time line)")
    try:
        float(lines[0])
    except ValueError:
        raise GroundTruthError(f"first line must be the detection time, got {lines[0]!r}") from None
    out = []
    for row in lines[1:]:
        fields = row.split()
        if len(fields) != 6:
            raise GroundTruthError(f"expected 'flag row col A B angle', got {row!r}")
        try:
            flag, r, c, big_a, big_b, angle = (float(f) for f in fields)
        except ValueError:
            raise GroundTruthError(f"non-numeric field in {row!r}") from None
        if flag == 2:
            continue
        if not (big_a > 0 and big_b > 0 and all(math.isfinite(v) for v in (r, c, angle))):
            raise GroundTruthError(f"axes must be positive and values finite, got {row!r}")
        out.append(Ellipse(c, r, big_a / 2.0, big_b / 2.0, -math.radians(angle)))
    return out


def _inside(e: Ellipse, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    c, s = math.cos(e.theta), math.sin(e.theta)
    u = (x - e.cx) * c + (y - e.cy) * s
    v = -(x - e.cx) * s + (y - e.cy) * c
    return (u / e.a) ** 2 + (v / e.b) ** 2 <= 1.0


def _box(e: Ellipse) -> tuple[float, float, float, float]:
    """Axis-aligned bounding box ``x0, x1, y0, y1`` of ``e``."""
    c, s = math.cos(e.theta), math.sin(e.theta)
    hx = math.hypot(e.a * c, e.b * s)
    hy = math.hypot(e.a * s, e.b * c)
    return e.cx - hx, e.cx + hx, e.cy - hy, e.cy + hy


def ellipse_iou(e1: Ellipse, e2: Ellipse, samples: int = 512) -> float:
    """Intersection over union of the filled ellipses ``e1`` and ``e2``.

    Counted on a ``samples`` x ``samples`` grid of cell centres over the
    union of their bounding boxes (the error falls as ``1 / samples``; the
    area of each ellipse is taken analytically, ``pi a b``, so only the
    intersection is sampled).  Disjoint bounding boxes give 0 without
    sampling.
    """
    ax0, ax1, ay0, ay1 = _box(e1)
    bx0, bx1, by0, by1 = _box(e2)
    x0, x1, y0, y1 = max(ax0, bx0), min(ax1, bx1), max(ay0, by0), min(ay1, by1)
    if x0 >= x1 or y0 >= y1:
        return 0.0
    # The intersection lies within the overlap of the two boxes: sample that only.
    dx, dy = (x1 - x0) / samples, (y1 - y0) / samples
    xs = x0 + dx * (np.arange(samples) + 0.5)
    ys = y0 + dy * (np.arange(samples) + 0.5)
    gx, gy = np.meshgrid(xs, ys)
    inter = float(np.count_nonzero(_inside(e1, gx, gy) & _inside(e2, gx, gy))) * dx * dy
    union = math.pi * (e1.a * e1.b + e2.a * e2.b) - inter
    return inter / union if union > 0 else 0.0


class MatchCounts(NamedTuple):
    """Matched pairs and totals for one image or a dataset."""

    matched: int
    detections: int
    annotations: int

    def __add__(self, other: "MatchCounts") -> "MatchCounts":  # type: ignore[override]
        return MatchCounts(self.matched + other.matched, self.detections + other.detections,
                           self.annotations + other.annotations)


@dataclass(frozen=True)
class _Pair:
    iou: float
    det: int
    gt: int


def match_ellipses(detections: list[Ellipse], truth: list[Ellipse], threshold: float = 0.8) -> MatchCounts:
    """One-to-one matches between ``detections`` and ``truth`` at IoU >= ``threshold``.

    Pairs are taken greedily in order of decreasing IoU, each detection and
    each annotation used once (a duplicate detection of a matched ellipse
    counts as a false positive).
    """
    if not 0 < threshold <= 1:
        raise ValueError(f"IoU threshold must be in (0, 1], got {threshold}")
    pairs = [_Pair(iou, i, j) for i, d in enumerate(detections) for j, t in enumerate(truth)
             if (iou := ellipse_iou(d, t)) >= threshold]
    pairs.sort(key=lambda p: -p.iou)
    used_d: set[int] = set()
    used_t: set[int] = set()
    for p in pairs:
        if p.det not in used_d and p.gt not in used_t:
            used_d.add(p.det)
            used_t.add(p.gt)
    return MatchCounts(len(used_d), len(detections), len(truth))


class Scores(NamedTuple):
    """Precision, recall and F-measure (harmonic mean of the two), each in [0, 1]."""

    precision: float
    recall: float
    f: float


def prf(counts: MatchCounts) -> Scores:
    """Precision, recall and F-measure of ``counts`` (0 where undefined)."""
    p = counts.matched / counts.detections if counts.detections else 0.0
    r = counts.matched / counts.annotations if counts.annotations else 0.0
    return Scores(p, r, 2 * p * r / (p + r) if p + r > 0 else 0.0)


def stored_result_counts(data: Path, dataset: str, names: list[str], gt_format: str,
                         threshold: float = 0.8) -> MatchCounts:
    """AAMED's stored results against the ground truth, summed over the images ``names`` of ``dataset``.

    Reads ``<data>/<dataset>/gt/gt_<name>.txt`` (format ``gt_format``) and
    ``<data>/<dataset>/aamed/<name>.fled.txt``, the layout
    ``bench/fetch_datasets.py`` assembles; no photograph is needed.  Raises
    :class:`FileNotFoundError` naming the first missing file.
    """
    total = MatchCounts(0, 0, 0)
    for name in names:
        gt_path = data / dataset / "gt" / f"gt_{name}.txt"
        result_path = data / dataset / "aamed" / f"{name}.fled.txt"
        for path in (gt_path, result_path):
            if not path.is_file():
                raise FileNotFoundError(f"{path} is missing: run bench/fetch_datasets.py first")
        truth = parse_ground_truth(gt_path.read_text(), gt_format)
        total += match_ellipses(parse_aamed_result(result_path.read_text()), truth, threshold)
    return total
