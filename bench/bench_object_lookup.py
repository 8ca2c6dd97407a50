"""Benchmark of the model base's 3-D object lookups against the number of objects stored.

Random but plausible objects, in mm: two to four faces in random
orientations, each carrying either a plane label of its own
(``label_<object>_<face>``) or a circle (one radius per object, 10..40 mm),
face origins 20..80 mm from the object origin.  For each base size (10,
1 000 and ``--objects``, default 10 000) it prints the median time of

- ``objects_with_faces([label])`` for a label one object carries (the
  answer is one object at every size);
- ``circle_objects([[angle_deg, radius_ratio]])`` for a row at a stored
  circle pair's invariants, perturbed within half its tolerance, kept only
  when its answer is exactly one object (the same answer at every size).
  At the default tolerances (2 degrees, 3 %) the invariant plane gets
  crowded: the more objects, the more a row truly matches, and each
  costs.  So the index's own cost is read on objects with tight tolerances
  (0.1 degree, 0.2 %: one-hit answers at every size), and the default
  tolerances are timed on all rows, with their mean answer length;

and the ratio largest : 10 of each, measured in this process (target: the
one-answer lookups do not grow with the base, ratio <= 2).  Each lookup is
timed once over a stream of distinct queries.  The load average is printed
first: medians on a shared machine are inflated.

Run: ``.venv/bin/python bench/bench_object_lookup.py [--objects N] [--queries Q]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import JsonReport, add_json_option  # noqa: E402

from invariant_recognition.modelbase import ModelBase  # noqa: E402
from invariant_recognition.objects.model_file import FaceSpec, ObjectSpec, rotation_from_axis_angle  # noqa: E402


#: Tolerances of the one-answer circle lookups (degrees; a fraction of the model value).
TIGHT = {"angle_deg": 0.1, "radius_ratio": 0.002}


def random_objects(count: int, seed: int, tolerances: dict[str, float] | None = None) -> list[ObjectSpec]:
    """``count`` random objects (see the module docstring), reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    objects = []
    for n in range(count):
        faces = []
        radius = float(rng.uniform(10.0, 40.0))
        for k in range(int(rng.integers(2, 5))):
            axis = rng.normal(size=3)
            rot = rotation_from_axis_angle(axis, float(rng.uniform(0.0, 180.0)))
            position = rng.normal(size=3)
            position *= rng.uniform(20.0, 80.0) / np.linalg.norm(position)
            if rng.random() < 0.5:
                faces.append(FaceSpec(f"f{k}", rot, position, label=f"label_{n}_{k}"))
            else:
                faces.append(FaceSpec(f"f{k}", rot, position, circle_radius=radius))
        objects.append(ObjectSpec(f"object_{n}", "mm", tuple(faces), **({"tolerances": tolerances} if tolerances else {})))
    return objects


def _median_us(calls) -> float:
    times = []
    for call in calls:
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e6


def _circle_queries(base: ModelBase, objects: list[ObjectSpec], want: int, rng: np.random.Generator,
                    one_answer: bool) -> list[list[float]]:
    """Rows near stored circle pairs (within half their tolerance); with ``one_answer`` only those answered by
    exactly one object."""
    rows: list[list[float]] = []
    for index in rng.permutation(len(objects)):
        spec = objects[int(index)]
        circles = spec.circle_faces
        if len(circles) < 2:
            continue
        i, j = circles[0], circles[1]
        values = spec.pair_invariants()[(i, j)].values
        if "radius_ratio" not in values:
            continue
        angle = values["angle_deg"] + rng.uniform(-0.5, 0.5) * spec.tolerance_for("angle_deg", values["angle_deg"])
        ratio = values["radius_ratio"] * (1.0 + rng.uniform(-0.5, 0.5) * spec.tolerances["radius_ratio"])
        row = [min(max(angle, 0.0), 90.0), ratio]
        if not one_answer or len(base.circle_objects([row])[0]) == 1:
            rows.append(row)
            if len(rows) == want:
                break
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=10_000, help="largest number of objects (default 10000)")
    parser.add_argument("--queries", type=int, default=1000, help="queries per size and lookup (default 1000)")
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")
    sizes = sorted({n for n in (10, 1_000, args.objects) if n <= args.objects})
    objects = random_objects(max(sizes), seed=5)
    rng = np.random.default_rng(11)
    tight = random_objects(max(sizes), seed=5, tolerances=TIGHT)
    figures: dict = {"load": list(load), "sizes": {}}
    print(f"{'objects':>8} {'add s':>7} {'faces us':>9} {'circles us':>11} {'rows':>5} "
          f"{'default us':>11} {'answer':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for size in sizes:
            with ModelBase.open(Path(tmp) / f"tight_{size}.sqlite", writable=True) as base:
                start = time.perf_counter()
                base.add_many(tight[:size])
                add_s = time.perf_counter() - start
                labelled = [spec.face_labels[0] for spec in tight[:size] if spec.face_labels]
                picks = [labelled[int(k)] for k in rng.integers(0, len(labelled), args.queries)]
                assert all(len(base.objects_with_faces([label])) == 1 for label in picks[:50])
                faces_us = _median_us([lambda label=label: base.objects_with_faces([label]) for label in picks])
                rows = _circle_queries(base, tight[:size], args.queries, rng, one_answer=True)
                distinct = len(rows)
                rows = [rows[k % len(rows)] for k in range(args.queries)]  # a small base has few pairs
                circles_us = _median_us([lambda row=row: base.circle_objects([row]) for row in rows])
            with ModelBase.open(Path(tmp) / f"default_{size}.sqlite", writable=True) as base:
                base.add_many(objects[:size])
                rows = _circle_queries(base, objects[:size], args.queries, rng, one_answer=False)
                rows = [rows[k % len(rows)] for k in range(args.queries)]
                answer = statistics.mean(len(base.circle_objects([row])[0]) for row in rows)
                default_us = _median_us([lambda row=row: base.circle_objects([row]) for row in rows])
            figures["sizes"][str(size)] = {"add_s": add_s, "faces_us": faces_us, "circles_us": circles_us,
                                           "circle_rows": distinct, "default_circles_us": default_us,
                                           "default_answer_mean": answer}
            print(f"{size:>8} {add_s:>7.2f} {faces_us:>9.2f} {circles_us:>11.2f} {distinct:>5} "
                  f"{default_us:>11.2f} {answer:>7.2f}")
    small, large = figures["sizes"]["10"], figures["sizes"][str(max(sizes))]
    for name in ("faces", "circles", "default_circles"):
        figures[f"{name}_ratio"] = large[f"{name}_us"] / small[f"{name}_us"]
    print(f"ratio {max(sizes)}:10  objects_with_faces {figures['faces_ratio']:.2f}  "
          f"circle_objects (one answer) {figures['circles_ratio']:.2f}  (target <= 2); "
          f"circle_objects at the default tolerances {figures['default_circles_ratio']:.2f} "
          f"(answers {small['default_answer_mean']:.2f} -> {large['default_answer_mean']:.2f} objects)")
    report.write(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
