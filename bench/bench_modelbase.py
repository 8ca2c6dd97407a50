"""Benchmark of the model base: lookup cost against library size, bulk insert.

Synthetic but plausible models: each is a pair of ellipses on a plane, in
mm, centres within +-60 mm, semi-axes 5..50 mm, any orientation, with the
default relative tolerances.  Prints

- the median time of one single-row ``lookup`` at 10, 1 000 and 100 000
  models, and the ratio 100 000 : 10 measured in this process (targets:
  <= 50 us median at 100 000 and a ratio <= 2);
- the time to bulk insert 100 000 models with ``add_many`` (target <= 30 s),
  with the time spent building the records (invariants, tolerances) apart.

Queries are the invariants of stored models perturbed by up to one sigma
(so each finds its model) in the conics' order or swapped, as a recognizer
would send them.  With a fixed tolerance the number of models that truly
match a query grows with the library (the invariant space gets crowded), and
every true hit costs: at 100 000 models and 1 % a query genuinely matches
~51 models (the issue's "one query" is one single-row lookup, and its answer
is what it is), so the all-queries median carries the cost of ~51 hits while
the 10-model median carries one.  The cost of the index itself is measured on
lookups whose answer is exactly one hit (the same answer at every size), in
three ways, at the default 1 % tolerance and at 0.3 % (the spread over views
in Table III of Forsyth et al.):

- **one-hit stream** (the figure the ratio target is read from): a stream of
  ~1 000-2 000 distinct one-hit queries, drawn near random models until
  enough have one hit, shuffled and each timed once, so every lookup lands
  in another part of the index with cold caches, and none is helped by a
  repeat;
- the one-hit queries **within the random stream** above: at 1 % only ~1.5 %
  of its lookups (~90), each right after lookups that touched other cells
  and built tens of Hit records.  How much of their extra time is that
  context is measured too: the one-hit stream timed again, each lookup right
  after an untimed random query (at 100 000 models and 1 %: 7.1-7.4 us
  against 5.6 us alone, and 8.4-9.0 us for the ~90 within the random
  stream, a small sample);
- cycling through those few one-hit queries alone, which keeps their cells
  in the cache and flatters the figure.

To show how the cost grows with the answer, the medians at
the largest size are also printed by number of hits, with the cost of one
more hit (least-squares slope of time against hits, which includes the
extra candidates that come with a longer answer) and of one more Hit record
alone (the same queries with and without ``max_hits=1``), and the time of
the first lookup after a write (the index lays itself out again).  The load average
is printed first: on a shared machine the medians are inflated (the cache is
shared too).  Run: ``.venv/bin/python bench/bench_modelbase.py [--models N]``.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from dataclasses import replace

from _common import JsonReport, add_json_option

import numpy as np
from invariant_recognition.conic import Ellipse, ellipse_to_matrix
from invariant_recognition.invariants.projective import conic_pair_invariants
from invariant_recognition.modelbase import DEFAULT_RELATIVE_TOLERANCE, Model, ModelBase, model_from_conics


def random_models(count: int, seed: int) -> list[Model]:
    """``count`` two-ellipse models labelled ``m000000``... (mm, plane frame)."""
    rng = np.random.default_rng(seed)
    models = []
    for k in range(count):
        conics = []
        for _ in range(2):
            a, b = sorted(rng.uniform(5.0, 50.0, 2), reverse=True)
            cx, cy = rng.uniform(-60.0, 60.0, 2)
            conics.append(ellipse_to_matrix(Ellipse(cx, cy, a, b, rng.uniform(0.0, math.pi))))
        models.append(model_from_conics(f"m{k:06d}", conics, units="mm"))
    return models


def queries_for(models: list[Model], count: int, seed: int) -> np.ndarray:
    """``(count, 2)`` ordered ``(I1, I2)`` queries near random stored models."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in rng.integers(0, len(models), count):
        p = models[k].pairs[0]
        q = np.array([p.i1, p.i2]) + rng.uniform(-1.0, 1.0, 2) * [p.sigma1, p.sigma2]
        rows.append(q[::-1] if rng.random() < 0.5 else q)
    return np.array(rows)


def median_lookup_us(base: ModelBase, queries: np.ndarray, repeat: int,
                     samples: list | None = None) -> tuple[float, float]:
    """Median time (us) of a one-row lookup and the mean number of hits.

    ``samples``: when given, ``(hits, us)`` of every lookup is appended.
    """
    times, hits = [], 0
    for _ in range(repeat):
        for row in queries:
            one = row.reshape(1, 2)
            start = time.perf_counter_ns()
            found = base.lookup(one, "I")
            times.append(time.perf_counter_ns() - start)
            hits += len(found[0])
            if samples is not None:
                samples.append((len(found[0]), times[-1] / 1e3))
    if not times:
        return float("nan"), 0.0
    return statistics.median(times) / 1e3, hits / (repeat * len(queries))


def median_after_others_us(base: ModelBase, queries: np.ndarray, others: np.ndarray) -> float:
    """Median time (us) of one-row lookups of ``queries``, each timed right after an untimed lookup of
    the next row of ``others`` (cycled): the context of a query in a mixed stream."""
    times = []
    for k, row in enumerate(queries):
        base.lookup(others[k % len(others)].reshape(1, 2), "I")
        one = row.reshape(1, 2)
        start = time.perf_counter_ns()
        base.lookup(one, "I")
        times.append(time.perf_counter_ns() - start)
    return statistics.median(times) / 1e3 if times else float("nan")


def medians_by_hits(samples: list, edges: tuple[int, ...] = (1, 2, 11, 51, 201)) -> list[tuple[str, float, int]]:
    """``(hits range, median us, lookups)`` of ``(hits, us)`` samples, for the ranges between ``edges``."""
    out = []
    for lo, hi in zip(edges, edges[1:] + (None,)):
        times = [us for hits, us in samples if hits >= lo and (hi is None or hits < hi)]
        name = f">={lo}" if hi is None else (str(lo) if hi == lo + 1 else f"{lo}-{hi - 1}")
        if times:
            out.append((name, statistics.median(times), len(times)))
    return out


def per_hit_us(samples: list) -> float:
    """Least-squares slope (us per hit) of lookup time against number of hits."""
    hits, us = np.array(samples, dtype=float).T
    return float(np.polyfit(hits, us, 1)[0]) if len(set(hits.tolist())) > 1 else float("nan")


def per_record_us(base: ModelBase, queries: np.ndarray, repeat: int = 5) -> tuple[float, int]:
    """us per Hit record: rows of >= 11 hits looked up in full and with ``max_hits=1``; and the row count.

    Both the same work up to building the records, so the difference over
    the extra hits is what a record costs.
    """
    rows = [row.reshape(1, 2) for row, hits in zip(queries, base.lookup(queries, "I")) if len(hits) >= 11]
    extra = sum(len(base.lookup(row, "I")[0]) - 1 for row in rows)
    if not extra:
        return float("nan"), 0
    full = cut = 0
    for _ in range(repeat):
        for row in rows:
            start = time.perf_counter_ns()
            base.lookup(row, "I")
            full += time.perf_counter_ns() - start
            start = time.perf_counter_ns()
            base.lookup(row, "I", max_hits=1)
            cut += time.perf_counter_ns() - start
    return (full - cut) / 1e3 / (repeat * extra), len(rows)


def relayout_ms(path: str, model: Model, row: np.ndarray) -> tuple[float, float]:
    """ms of the first and of the second lookup after adding ``model`` to the base at ``path``."""
    with ModelBase.open(path, writable=True) as base:
        base.lookup(row, "I")
        base.add(model)
        times = []
        for _ in range(2):
            start = time.perf_counter()
            base.lookup(row, "I")
            times.append((time.perf_counter() - start) * 1e3)
    return times[0], times[1]


def single_hit_queries(base: ModelBase, queries: np.ndarray) -> np.ndarray:
    """The rows of ``queries`` whose answer is exactly one hit (same answer size at every library size)."""
    return np.array([row for row, hits in zip(queries, base.lookup(queries, "I")) if len(hits) == 1]).reshape(-1, 2)


def one_hit_stream(base: ModelBase, models: list[Model], wanted: int = 1000, chunk: int = 20_000,
                   limit: int = 200_000) -> np.ndarray:
    """``wanted`` to ``2 wanted`` (or all within ``limit`` draws) distinct one-hit queries near random models, shuffled.

    Drawn like :func:`queries_for` (seed 3, its own stream) in chunks of
    ``chunk`` until enough have exactly one hit: a stream of lookups of the
    same answer size that each land in another part of the index (no
    crowded lookup in between to evict the caches, and no query repeated to
    find them warm).
    """
    found: list[np.ndarray] = []
    drawn = 0
    seed = 3
    while sum(map(len, found)) < wanted and drawn < limit:
        rows = queries_for(models, chunk, seed=seed)
        found.append(single_hit_queries(base, rows))
        drawn += chunk
        seed += 1
    rows = np.unique(np.concatenate(found), axis=0)
    return rows[np.random.default_rng(4).permutation(len(rows))][: 2 * wanted]


def with_tolerance_scaled(models: list[Model], factor: float) -> list[Model]:
    """The same models with every tolerance multiplied by ``factor`` (the default rule is linear in it)."""
    return [replace(m, pairs=tuple(replace(p, sigma1=p.sigma1 * factor, sigma2=p.sigma2 * factor) for p in m.pairs))
            for m in models]


def run_sizes(models: list[Model], sizes: list[int], queries: int, tmp: str, tag: str,
              figures: dict | None = None) -> tuple[dict[int, float], dict[int, float], dict[int, float], float]:
    """Lookup medians per library size (all queries, one-hit queries in the random stream, a stream of
    distinct one-hit queries) and the add_many time of the largest.

    ``figures``: when given, every printed figure of each size goes in it, keyed by the size.
    """
    medians, single, stream, insert_s = {}, {}, {}, 0.0
    for n in sizes:
        path = os.path.join(tmp, f"models_{tag}_{n}.sqlite")
        with ModelBase.open(path, writable=True) as base:
            start = time.perf_counter()
            base.add_many(models[:n])
            insert_s = time.perf_counter() - start
        start = time.perf_counter()
        with ModelBase.open(path) as base:
            open_s = time.perf_counter() - start
            stats = base.index_stats()
            rows = queries_for(models[:n], queries, seed=2)
            base.lookup(rows[:50], "I")  # warm up
            samples: list = []
            med, hits = median_lookup_us(base, rows, repeat=3, samples=samples)
            # One-hit queries in the same random stream (each lookup touches
            # other cells than the one before, as in use); cycling through a
            # few of them alone would keep their cells in the cache.
            ones = [us for count, us in samples if count == 1]
            one_med = statistics.median(ones) if ones else float("nan")
            warm_rows = single_hit_queries(base, rows)
            warm_med, _ = median_lookup_us(base, warm_rows, repeat=3)
            stream_rows = one_hit_stream(base, models[:n])
            base.lookup(stream_rows[:50], "I")  # warm up the code paths (those 50 are not timed again below)
            stream_med, _ = median_lookup_us(base, stream_rows[50:], repeat=1)
            mixed_med = median_after_others_us(base, stream_rows[50:], rows)
        medians[n], single[n], stream[n] = med, one_med, stream_med
        row = {"add_many_s": insert_s, "open_index_s": open_s, "lookup_median_us": med, "hits_per_query": hits,
               "one_hit_us": one_med, "one_hit_lookups": len(ones), "one_hit_cycling_us": warm_med,
               "one_hit_cycling_rows": len(warm_rows), "one_hit_stream_us": stream_med,
               "one_hit_stream_rows": len(stream_rows) - 50, "after_random_us": mixed_med,
               "levels": stats.levels, "cells": stats.cells, "fullest_cell": stats.max_cell}
        if figures is not None:
            figures[str(n)] = row
        print(f"  {n:>7} models: add_many {insert_s:7.2f} s, open+index {open_s:6.2f} s, "
              f"lookup median {med:6.1f} us ({hits:5.2f} hits/query), "
              f"one-hit queries {one_med:5.1f} us ({len(ones)} lookups; {warm_med:.1f} us cycling through "
              f"those {len(warm_rows)} alone; {stream_med:.1f} us over a stream of {len(stream_rows) - 50} "
              f"distinct one-hit queries, each timed once, {mixed_med:.1f} us each right after a random "
              f"query); "
              f"{stats.levels} levels, {stats.cells} cells, fullest cell {stats.max_cell}")
        if n == max(sizes):
            by_hits = medians_by_hits(samples)
            parts = ", ".join(f"{name}: {us:.1f} us ({count})" for name, us, count in by_hits)
            print(f"  {'':>7}         median by hits per query (lookups): {parts}")
            with ModelBase.open(path) as base:
                record_us, record_rows = per_record_us(base, rows)
            first_ms, second_ms = relayout_ms(path, replace(models[0], label="extra"), rows[:1])
            slope = per_hit_us(samples)
            row.update(by_hits=[{"hits": name, "median_us": us, "lookups": count} for name, us, count in by_hits],
                       per_hit_us=slope, per_record_us=record_us, per_record_rows=record_rows,
                       first_lookup_after_add_ms=first_ms, next_lookup_us=second_ms * 1e3)
            print(f"  {'':>7}         per hit: {slope:.2f} us (slope over all lookups), "
                  f"of which the Hit record {record_us:.2f} us (over {record_rows} rows of >= 11 hits); "
                  f"first lookup after adding a model {first_ms:.1f} ms (the index laid out again), "
                  f"the next {second_ms * 1e3:.1f} us")
    return medians, single, stream, insert_s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=int, default=100_000, help="largest library size (default 100000)")
    parser.add_argument("--queries", type=int, default=2000, help="queries per library size")
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    sizes = sorted({n for n in (10, 1_000, args.models) if n <= args.models})
    largest = max(sizes)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")

    start = time.perf_counter()
    models = random_models(args.models, seed=1)
    build_s = time.perf_counter() - start
    sample = models[:2000]
    start = time.perf_counter()
    for m in sample:
        conic_pair_invariants(m.conics[0], m.conics[1])
    inv_us = (time.perf_counter() - start) / len(sample) * 1e6
    print(f"built {len(models)} model records in {build_s:.2f} s ({build_s / len(models) * 1e6:.0f} us each, "
          f"of which conic_pair_invariants {inv_us:.0f} us)")
    figures: dict = {"load": list(load), "models": len(models), "build_s": build_s,
                     "build_us_each": build_s / len(models) * 1e6, "conic_pair_invariants_us": inv_us, "tolerances": {}}

    with tempfile.TemporaryDirectory() as tmp:
        results = {}
        for rel, tag in ((DEFAULT_RELATIVE_TOLERANCE, "default"), (0.003, "tight")):
            print(f"relative tolerance {rel:g} ({tag}):")
            sized: dict = {}
            medians, single, stream, insert_s = run_sizes(with_tolerance_scaled(models, rel / DEFAULT_RELATIVE_TOLERANCE),
                                                  sizes, args.queries, tmp, tag, sized)
            results[tag] = insert_s
            figures["tolerances"][tag] = {
                "relative_tolerance": rel, "sizes": sized,
                "all_queries": {"median_us": medians[largest], "ratio_to_10": medians[largest] / medians[10]},
                "one_hit_queries": {"median_us": single[largest], "ratio_to_10": single[largest] / single[10]},
                "one_hit_stream": {"median_us": stream[largest], "ratio_to_10": stream[largest] / stream[10]}}
            print(f"  all queries:     median at {largest} {medians[largest]:6.1f} us (target <= 50 us), "
                  f"ratio {largest}:10 = {medians[largest] / medians[10]:.2f} (target <= 2)")
            print(f"  one-hit queries: median at {largest} {single[largest]:6.1f} us (target <= 50 us), "
                  f"ratio {largest}:10 = {single[largest] / single[10]:.2f} (in the random stream, after "
                  f"crowded lookups)")
            print(f"  one-hit stream:  median at {largest} {stream[largest]:6.1f} us (target <= 50 us), "
                  f"ratio {largest}:10 = {stream[largest] / stream[10]:.2f} (target <= 2)")
        insert_s = results["default"]
        print(f"bulk insert (add_many) of {largest} models: {insert_s:.2f} s (target <= 30 s); "
              f"with building the records first: {insert_s + build_s * largest / len(models):.2f} s")
        figures["bulk_insert"] = {"models": largest, "add_many_s": insert_s,
                                  "with_building_s": insert_s + build_s * largest / len(models)}
    report.write(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
