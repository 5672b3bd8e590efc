"""A fixed-size timing histogram that is cheap to fill on the loop thread.

Bins are 1 us wide up to 1024 us and then 32 per octave (about 2 % wide) up to about 19 hours, so
the table has 1856 int64 counters whatever the run length. ``record`` is a few integer operations on
a preallocated ``array``; percentiles are computed on demand, on whichever thread asks, from a copy.
A percentile is reported as the lower edge of its bin in microseconds (below 1024 us that is the
value truncated to whole microseconds, as cyclictest reports); the maximum is kept exactly.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass

import numpy as np

LINEAR_BINS = 1024  # 1 us bins: 0 .. 1023 us
SUB_BINS = 32  # per octave above that
_OCTAVES = 26  # 2^10 us .. 2^36 us
N_BINS = LINEAR_BINS + _OCTAVES * SUB_BINS
_LAST = N_BINS - 1


def bin_index(value_us: int) -> int:
    """The bin holding a non-negative value in whole microseconds."""
    if value_us < LINEAR_BINS:
        return value_us if value_us > 0 else 0
    bits = value_us.bit_length()  # 11 for 1024 .. 2047
    index = LINEAR_BINS + (bits - 11) * SUB_BINS + (value_us >> (bits - 6)) - SUB_BINS
    return index if index < _LAST else _LAST


def bin_lower_us(index: int) -> int:
    """The smallest value (us) that falls into bin ``index``."""
    if index < LINEAR_BINS:
        return index
    octave, sub = divmod(index - LINEAR_BINS, SUB_BINS)
    return (SUB_BINS + sub) << (octave + 5)


_LOWER_EDGES_US = np.array([bin_lower_us(i) for i in range(N_BINS)], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class TimingSummary:
    """Percentiles of one histogram, in microseconds."""

    count: int
    p50_us: float
    p90_us: float
    p99_us: float
    p999_us: float
    max_us: float
    mean_us: float

    def as_dict(self) -> dict[str, float | int]:
        """Plain JSON values."""
        return {
            "count": self.count,
            "p50_us": self.p50_us,
            "p90_us": self.p90_us,
            "p99_us": self.p99_us,
            "p99.9_us": self.p999_us,
            "max_us": self.max_us,
            "mean_us": self.mean_us,
        }


class TimingHistogram:
    """Counts of durations in fixed bins, plus the exact maximum and sum."""

    __slots__ = ("_counts", "count", "max_ns", "sum_ns")

    def __init__(self) -> None:
        self._counts = array("q", bytes(8 * N_BINS))
        self.count = 0
        self.max_ns = 0
        self.sum_ns = 0

    def record(self, value_ns: int) -> None:
        """Add one duration. Real-time: integer arithmetic on preallocated storage only."""
        if value_ns < 0:  # noqa: PLR1730 - a compare is cheaper than a call on the loop thread
            value_ns = 0
        self._counts[bin_index(value_ns // 1000)] += 1
        self.count += 1
        self.sum_ns += value_ns
        if value_ns > self.max_ns:  # noqa: PLR1730
            self.max_ns = value_ns

    def reset(self) -> None:
        """Forget everything recorded (for example after a warm-up). Not for the loop thread."""
        for i in range(N_BINS):
            self._counts[i] = 0
        self.count = 0
        self.max_ns = 0
        self.sum_ns = 0

    def counts(self) -> np.ndarray:
        """A copy of the bin counts (safe to call from another thread while the loop records)."""
        return np.frombuffer(self._counts, dtype=np.int64).copy()

    def percentile_us(self, q: float, counts: np.ndarray | None = None) -> float:
        """The ``q``-th percentile (0 < q <= 100) as a bin's lower edge in us; 0 when empty."""
        counts = self.counts() if counts is None else counts
        total = int(counts.sum())
        if total == 0:
            return 0.0
        rank = max(1, int(np.ceil(q / 100.0 * total)))
        index = int(np.searchsorted(np.cumsum(counts), rank))
        return min(float(_LOWER_EDGES_US[index]), self.max_ns / 1000.0)

    def summary(self) -> TimingSummary:
        """Count, p50/p90/p99/p99.9, exact max and mean."""
        counts = self.counts()
        total = int(counts.sum())
        mean = self.sum_ns / self.count / 1000.0 if self.count else 0.0
        return TimingSummary(
            count=total,
            p50_us=self.percentile_us(50.0, counts),
            p90_us=self.percentile_us(90.0, counts),
            p99_us=self.percentile_us(99.0, counts),
            p999_us=self.percentile_us(99.9, counts),
            max_us=self.max_ns / 1000.0,
            mean_us=mean,
        )
