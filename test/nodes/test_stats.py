"""Node statistics: percentiles, counters, and per-reason rate limiting."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from invariant_recognition.nodes.stats import NodeStats, ReasonLimiter, StageTimes, period_health, worst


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


def _counters(**values: int) -> Counter:
    return Counter({k.replace("__", "."): v for k, v in values.items()})


def test_a_period_without_drops_is_ok() -> None:
    health = period_health(_counters(received__image=3), _counters(received__image=9, published__conics=6), {})
    assert (health.level, health.message) == ("ok", "running")


def test_a_period_in_which_every_input_was_dropped_is_an_error_with_the_commonest_reason() -> None:
    before = _counters(received__image=10, published__conics=10, dropped__unpaired_image=1)
    now = _counters(received__image=20, published__conics=10, dropped__unpaired_image=8, dropped__queue_full=2)
    health = period_health(before, now, {"unpaired_image": "no partner within 50 ms"})
    assert health.level == "error"
    assert health.message == "every input dropped since the last report (9); unpaired_image (7): no partner within 50 ms"


def test_a_period_with_some_drops_and_some_output_is_a_warning() -> None:
    health = period_health(_counters(), _counters(published__conics=4, dropped__queue_full=1), {})
    assert health.level == "warn" and health.message.startswith("1 inputs dropped since the last report; queue_full")


def test_answered_requests_count_as_output() -> None:
    health = period_health(_counters(), _counters(lookup__answered=5, dropped__lookup__bad_request=1), {})
    assert health.level == "warn"


def test_worst_orders_levels_by_severity() -> None:
    assert worst("ok", "error", "warn") == "error" and worst("ok", "ok") == "ok"
