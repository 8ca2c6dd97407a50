"""Stage timings, counters and rate-limited reasons for node diagnostics.

Pure Python (no rclpy): the nodes feed it and turn :meth:`NodeStats.summary`
into a ``diagnostic_msgs/DiagnosticArray`` through ``msg_adapters``.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

__all__ = ["StageTimes", "NodeStats", "ReasonLimiter", "Health", "period_health", "worst"]


class StageTimes:
    """A rolling window of durations (milliseconds) for one pipeline stage."""

    def __init__(self, window: int = 300) -> None:
        self._values: deque[float] = deque(maxlen=window)
        self.count = 0

    def add(self, milliseconds: float) -> None:
        self._values.append(float(milliseconds))
        self.count += 1

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0..100) of the window, ms; NaN when empty."""
        if not self._values:
            return float("nan")
        ordered = sorted(self._values)
        rank = (len(ordered) - 1) * q / 100.0
        low = int(rank)
        high = min(low + 1, len(ordered) - 1)
        return ordered[low] + (ordered[high] - ordered[low]) * (rank - low)


@dataclass
class NodeStats:
    """Everything a node reports on ``/diagnostics``.

    ``stages``: timings by stage name; ``counters``: received / published /
    dropped counts by name (``dropped.<reason>`` for drops); ``depths``:
    current queue depths by name.
    """

    window: int = 300
    stages: dict[str, StageTimes] = field(default_factory=dict)
    counters: Counter = field(default_factory=Counter)
    depths: dict[str, int] = field(default_factory=dict)

    @contextmanager
    def time(self, stage: str) -> Iterator[None]:
        """Time the body of a ``with`` block as ``stage``."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.record(stage, (time.perf_counter() - start) * 1e3)

    def record(self, stage: str, milliseconds: float) -> None:
        self.stages.setdefault(stage, StageTimes(self.window)).add(milliseconds)

    def count(self, name: str, n: int = 1) -> None:
        self.counters[name] += n

    def drop(self, reason: str) -> None:
        self.counters[f"dropped.{reason}"] += 1

    @property
    def dropped(self) -> int:
        return sum(v for k, v in self.counters.items() if k.startswith("dropped."))

    def summary(self) -> dict[str, str]:
        """Flat key → value strings (ms with 2 decimals) for a DiagnosticStatus."""
        out: dict[str, str] = {}
        for name, times in sorted(self.stages.items()):
            out[f"{name}.p50_ms"] = f"{times.percentile(50):.2f}"
            out[f"{name}.p95_ms"] = f"{times.percentile(95):.2f}"
            out[f"{name}.count"] = str(times.count)
        for name, value in sorted(self.counters.items()):
            out[name] = str(value)
        for name, value in sorted(self.depths.items()):
            out[f"queue.{name}"] = str(value)
        return out


@dataclass(frozen=True)
class Health:
    """A node's level over one report period (``ok``, ``warn`` or ``error``) and the one-line reason."""

    level: str
    message: str


#: Worst first, as diagnostic levels order them.
_SEVERITY = {"ok": 0, "warn": 1, "error": 2, "stale": 3}


def period_health(before: Counter, now: Counter, reasons: dict[str, str]) -> Health:
    """The level of the period between two snapshots of :attr:`NodeStats.counters`.

    ``error`` when inputs were dropped and nothing was produced
    (``published.*``, ``passed.*`` or a service's ``*.answered``): the node is doing no useful work,
    e.g. images without camera_info, or a full queue dropping every frame;
    ``warn`` when some inputs were dropped; ``ok`` otherwise.  The message
    names the commonest drop reason of the period and its last text
    (``reasons``: reason -> text).
    """
    drops = Counter({k[len("dropped."):]: now[k] - before.get(k, 0) for k in now
                     if k.startswith("dropped.") and now[k] > before.get(k, 0)})
    if not drops:
        return Health("ok", "running")
    produced = sum(now[k] - before.get(k, 0) for k in now
                   if k.startswith(("published.", "passed.")) or k.endswith(".answered"))
    reason, count = drops.most_common(1)[0]
    why = f"{reason} ({count}): {reasons.get(reason, '')}"[:300]
    total = sum(drops.values())
    if produced <= 0:
        return Health("error", f"every input dropped since the last report ({total}); {why}")
    return Health("warn", f"{total} inputs dropped since the last report; {why}")


def worst(*levels: str) -> str:
    """The most severe of ``levels``."""
    return max(levels, key=_SEVERITY.__getitem__)


class ReasonLimiter:
    """Lets each distinct reason through at most once per ``period_s``.

    ``log(reason, text)`` calls ``sink(text)`` when ``reason`` was not let
    through in the last ``period_s`` seconds, adding how many were held back
    meanwhile; otherwise it only counts.  ``clock`` returns seconds.
    """

    def __init__(self, sink: Callable[[str], None], period_s: float = 5.0, clock: Callable[[], float] = time.monotonic) -> None:
        self._sink = sink
        self._period = period_s
        self._clock = clock
        self._last: dict[str, float] = {}
        self._held: Counter = Counter()

    def log(self, reason: str, text: str) -> bool:
        now = self._clock()
        last = self._last.get(reason)
        if last is not None and now - last < self._period:
            self._held[reason] += 1
            return False
        held = self._held.pop(reason, 0)
        suffix = f" ({held} more like this in the last {self._period:g} s)" if held else ""
        self._last[reason] = now
        self._sink(text + suffix)
        return True
