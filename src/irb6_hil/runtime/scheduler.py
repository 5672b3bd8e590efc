"""Fixed-rate scheduling with absolute deadlines (ros2_control's sleeping policy).

Slot ``k`` starts at ``t0 + k * period`` on the monotonic clock. After a cycle the scheduler sleeps
to the next slot's start. If that start has already passed (the cycle, or the OS, overran it), every
slot whose start has passed is skipped and counted and the loop sleeps to the first start still in
the future: missed slots are never caught up in a burst. The measured period (wake to wake) goes to
the cycle in :class:`SlotInfo` together with the overrun flag and the number of skipped slots.
"""

from __future__ import annotations

from irb6_hil.runtime.clock import Clock
from irb6_hil.runtime.cycle_api import SlotInfo
from irb6_hil.runtime.histogram import TimingHistogram


class FixedRateScheduler:
    """Absolute-deadline slots at ``period_ns``, with wake-up latency and compute-time histograms.

    Use from one thread: ``start()`` once, then per cycle ``slot = wait()``, the work, ``end()``.
    Counters are plain ints that other threads may read (a slightly stale value is fine).
    """

    def __init__(self, period_ns: int, clock: Clock) -> None:
        if period_ns <= 0:
            raise ValueError("period_ns must be positive")
        self.period_ns = period_ns
        self._nominal_period_s = period_ns / 1e9
        self._clock = clock
        self.latency = TimingHistogram()  # wake - start of the slot slept for
        self.compute = TimingHistogram()  # end() - wake
        self.cycles = 0  # slots run
        self.skipped_total = 0  # slots skipped
        self.overruns = 0  # slots that began after a skip
        self.consecutive_overruns = 0
        self.max_consecutive_overruns = 0
        self.start_ns = 0
        self._next_deadline = 0
        self._wake = 0
        self._prev_wake = -1

    def start(self, first_deadline_ns: int | None = None) -> None:
        """Set the first slot's start (default: now). Resets nothing else."""
        self._next_deadline = (
            self._clock.now_ns() if first_deadline_ns is None else first_deadline_ns
        )
        self.start_ns = self._next_deadline

    def wait(self) -> SlotInfo:
        """Sleep to the next slot's start and describe the slot. Real-time: one sleep, no I/O."""
        period = self.period_ns
        deadline = self._next_deadline
        skipped = 0
        now = self._clock.now_ns()
        if now > deadline and self.cycles:
            # the previous cycle ended after this slot's start: skip every slot that has begun
            missed = (now - deadline) // period + 1
            deadline += missed * period
            skipped = missed
        self._clock.sleep_until_ns(deadline)
        wake = self._clock.now_ns()
        late = wake - deadline
        self.latency.record(late)  # against the slot slept for, as cyclictest measures it
        if late >= period:
            # woken so late that later slots have begun too: run the latest, skip the others
            missed = late // period
            deadline += missed * period
            skipped += missed
        prev_wake = self._prev_wake
        period_s = (wake - prev_wake) / 1e9 if prev_wake >= 0 else self._nominal_period_s
        self._prev_wake = wake
        self._wake = wake
        self._next_deadline = deadline + period
        overrun = skipped > 0
        if overrun:
            self.skipped_total += skipped
            self.overruns += 1
            self.consecutive_overruns += 1
            if self.consecutive_overruns > self.max_consecutive_overruns:  # noqa: PLR1730
                self.max_consecutive_overruns = self.consecutive_overruns
        else:
            self.consecutive_overruns = 0
        slot = SlotInfo(
            index=self.cycles,
            deadline_ns=deadline,
            wake_ns=wake,
            period_s=period_s,
            skipped=skipped,
            overrun=overrun,
        )
        self.cycles += 1
        return slot

    def end(self) -> int:
        """Mark the end of the cycle's work; returns the time it ended. Real-time."""
        now = self._clock.now_ns()
        self.compute.record(now - self._wake)
        return now

    def time_left_ns(self) -> int:
        """Time until the next slot's start (negative once it has passed)."""
        return self._next_deadline - self._clock.now_ns()

    @property
    def next_deadline_ns(self) -> int:
        """The start of the slot that ``wait`` will sleep to if nothing overruns."""
        return self._next_deadline

    def stats(self) -> dict[str, object]:
        """Counters and percentiles as plain JSON values (call from any thread)."""
        return {
            "rate_hz": 1e9 / self.period_ns,
            "cycles": self.cycles,
            "skipped_slots": self.skipped_total,
            "overruns": self.overruns,
            "consecutive_overruns": self.consecutive_overruns,
            "max_consecutive_overruns": self.max_consecutive_overruns,
            "latency": self.latency.summary().as_dict(),
            "compute": self.compute.summary().as_dict(),
        }
