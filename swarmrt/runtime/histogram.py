"""Bounded-memory percentiles of a stream of durations (the plant's tick jitter, command latency).

A real-time run of 30 minutes at 100 Hz gives ~10⁶ samples; keeping them in a list costs tens of
MB and sorting them for every stats message (once a second) costs the plant's loop hundreds of
ms. :class:`Histogram` counts samples in fixed bins of ``resolution_ms`` from 0 to ``span_ms``
(one overflow bin above), keeps the exact maximum, and answers p50/p99 with the same rank rule
the exact computation used (p50 = the ⌊n/2⌋-th smallest, p99 = the ⌈0.99 n⌉-th), to within one
bin: the value reported is the upper edge of the bin that holds that rank (a sample in the
overflow bin reports the exact maximum). Memory is bounded: at most span / resolution counters,
one per bin that holds a sample (kept in a dict: no numpy in robot processes).
"""

from __future__ import annotations

import math


class Histogram:
    """Counts of durations [ms] in bins of ``resolution_ms``; negative samples count as 0."""

    def __init__(self, resolution_ms: float = 0.01, span_ms: float = 1000.0):
        self.resolution_ms = resolution_ms
        self.bins = math.ceil(span_ms / resolution_ms)
        self.counts: dict[int, int] = {}  # bin → samples; bin ``self.bins`` is the overflow
        self.n = 0
        self.max: float | None = None

    def add(self, ms: float) -> None:
        i = min(self.bins, max(0, int(ms / self.resolution_ms)))
        self.counts[i] = self.counts.get(i, 0) + 1
        self.n += 1
        if self.max is None or ms > self.max:
            self.max = ms

    def _value_at_rank(self, rank: int, cum: list[tuple[int, int]]) -> float:
        """The ``rank``-th smallest sample (0-based), as the upper edge of its bin."""
        i = next(b for b, c in cum if c >= rank + 1)
        if i >= self.bins:
            return float(self.max or 0.0)
        return min((i + 1) * self.resolution_ms, float(self.max or 0.0))

    def percentiles(self) -> dict[str, float | None]:
        """{p50, p99, max} in ms (None when empty)."""
        if not self.n:
            return {"p50": None, "p99": None, "max": None}
        cum, total = [], 0
        for b in sorted(self.counts):
            total += self.counts[b]
            cum.append((b, total))
        n = self.n
        return {"p50": self._value_at_rank(n // 2, cum),
                "p99": self._value_at_rank(min(n - 1, math.ceil(0.99 * n) - 1), cum),
                "max": self.max}
