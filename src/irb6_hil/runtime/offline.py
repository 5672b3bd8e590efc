"""Run a data-path cycle as fast as the CPU allows, with slots from a simulated clock.

The daemon's own loop waits for real deadlines; tests, the fault matrix and ``replay`` want the
same data path without waiting. :class:`OfflineStepper` hands the cycle the :class:`SlotInfo` a
perfect scheduler would (or an injected stall's), one nominal period apart, on a
:class:`SlotClock` that whoever builds the cycle also gives the recorder and the fault schedule
(``runtime.cycle_factory.offline_cycle``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from irb6_hil.runtime.cycle_api import ControlCycle, SlotInfo


class SlotClock:
    """The offline time line: slot deadlines on a simulated monotonic clock, and the seconds the
    slots given so far have covered (skipped slots included, as the daemon's measured periods
    include them)."""

    def __init__(self, rate_hz: float, start_ns: int = 1_000_000_000) -> None:
        self.rate_hz = rate_hz
        self.period_ns = round(1e9 / rate_hz)
        self.next_deadline_ns = start_ns
        self.elapsed_s = 0.0
        self._pending_skip = 0

    def now_ns(self) -> int:
        """The loop clock: the deadline of the slot being stepped (the recorder's log times)."""
        return self.next_deadline_ns

    def seconds(self) -> float:
        """Seconds since the run began, to the end of the slot being stepped (fault times)."""
        return self.elapsed_s

    def stall(self, seconds: float) -> None:
        """An injected stall: the slots a real scheduler would skip, without sleeping."""
        self._pending_skip += math.ceil(seconds * 1e9 / self.period_ns)

    def next_slot(self, index: int, skipped: int, late_ns: int) -> SlotInfo:
        """The next slot after ``skipped`` lost ones (and any a stall asked for)."""
        skipped += self._pending_skip
        self._pending_skip = 0
        deadline = self.next_deadline_ns + skipped * self.period_ns
        period_s = (1 + skipped) * self.period_ns / 1e9
        self.elapsed_s += period_s
        return SlotInfo(
            index=index,
            deadline_ns=deadline,
            wake_ns=deadline + late_ns,
            period_s=period_s,
            skipped=skipped,
            overrun=skipped > 0,
        )

    def slot_done(self, slot: SlotInfo) -> None:
        """The slot has run: the next one is a period after it."""
        self.next_deadline_ns = slot.deadline_ns + self.period_ns


class OfflineStepper:
    """Steps a cycle slot by slot on a :class:`SlotClock`."""

    def __init__(self, cycle: ControlCycle, clock: SlotClock) -> None:
        self.cycle = cycle
        self.clock = clock
        self.index = 0

    def step(self, skipped: int = 0, late_ns: int = 0) -> None:
        """One slot; ``skipped`` slots were lost before it (an injected stall)."""
        slot = self.clock.next_slot(self.index, skipped, late_ns)
        # Faster than real time, so wait for the recorder (if any) rather than lose a cycle.
        recorder = getattr(self.cycle, "recorder", None)
        if recorder is not None:
            recorder.wait_for_room()
        self.cycle.step(slot)
        self.index += 1
        self.clock.slot_done(slot)

    def run_until(
        self,
        done: Callable[[], bool],
        max_cycles: int,
        before_step: Callable[[int], int] | None = None,
        after_step: Callable[[int], None] | None = None,
    ) -> int:
        """Step until ``done()`` or ``max_cycles``; ``before_step(index)`` may return slots to
        skip, ``after_step(index)`` observes each cycle. Returns the number of cycles run."""
        for count in range(max_cycles):
            if done():
                return count
            skipped = before_step(self.index) if before_step is not None else 0
            index = self.index
            self.step(skipped=skipped)
            if after_step is not None:
                after_step(index)
        return max_cycles


def run_task(cycle: ControlCycle, stepper: OfflineStepper, max_s: float = 60.0) -> dict[str, Any]:
    """Open ``cycle``, start its task, step until it is done and stopped, close; the snapshot."""
    rate_hz = stepper.clock.rate_hz
    cycle.open()
    try:
        stepper.step()
        cycle.command("start", {})
        max_cycles = round(max_s * rate_hz)
        stepper.run_until(lambda: cycle.task_done() and cycle.is_stopped(), max_cycles)
        if cycle.state == "RUNNING":
            cycle.request_stop()
            stepper.run_until(cycle.is_stopped, round(rate_hz))
        return cycle.snapshot()
    finally:
        cycle.close()
