"""Node statistics: percentiles, counters, and per-reason rate limiting."""

from __future__ import annotations

import numpy as np
import pytest

from invariant_recognition.nodes.stats import NodeStats, ReasonLimiter, StageTimes


def test_percentiles_match_numpy() -> None:
    values = np.random.default_rng(3).exponential(5.0, 257)
    times = StageTimes(window=1000)
    for v in values:
        times.add(v)
    for q in (50, 95, 99):
        assert times.percentile(q) == pytest.approx(np.percentile(values, q))


def test_window_keeps_the_latest() -> None:
    times = StageTimes(window=3)
    for v in (100, 1, 2, 3):
        times.add(v)
    assert times.percentile(100) == 3 and times.count == 4


def test_summary_has_stage_counter_and_queue_keys() -> None:
    stats = NodeStats()
    stats.record("fit", 2.0)
    stats.count("received")
    stats.drop("no_camera_info")
    stats.depths["images"] = 3
    summary = stats.summary()
    assert summary["fit.p50_ms"] == "2.00"
    assert summary["received"] == "1"
    assert summary["dropped.no_camera_info"] == "1"
    assert summary["queue.images"] == "3"
    assert stats.dropped == 1


def test_reason_limiter_holds_back_repeats_per_reason() -> None:
    now = [0.0]
    lines: list[str] = []
    limiter = ReasonLimiter(lines.append, period_s=5.0, clock=lambda: now[0])
    assert limiter.log("enc", "bad encoding")
    assert not limiter.log("enc", "bad encoding")
    assert limiter.log("size", "short data")  # another reason is not held back
    now[0] = 6.0
    assert limiter.log("enc", "bad encoding")
    assert lines == ["bad encoding", "short data", "bad encoding (1 more like this in the last 5 s)"]
