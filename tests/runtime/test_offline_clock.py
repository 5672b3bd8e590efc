"""The offline stepper's time line (runtime.offline.SlotClock): slots, stalls, elapsed seconds."""

from __future__ import annotations

from irb6_hil.runtime.offline import SlotClock

PERIOD_NS = 8_333_333  # 120 Hz, rounded to whole nanoseconds as the scheduler keeps it


def test_slots_are_one_period_apart_and_the_loop_clock_is_the_slots_deadline() -> None:
    """Each slot starts one nominal period after the previous one; while a slot is stepped the
    loop clock (the recorder's log times) reads that slot's deadline."""
    clock = SlotClock(120.0, start_ns=1_000)
    first = clock.next_slot(0, skipped=0, late_ns=0)
    assert (first.deadline_ns, first.wake_ns, first.skipped, first.overrun) == (
        1_000,
        1_000,
        0,
        False,
    )
    assert clock.now_ns() == 1_000
    clock.slot_done(first)
    second = clock.next_slot(1, skipped=0, late_ns=250)
    assert second.deadline_ns == 1_000 + PERIOD_NS and second.wake_ns == second.deadline_ns + 250
    assert clock.elapsed_s == first.period_s + second.period_s == 2 * PERIOD_NS / 1e9


def test_a_stall_becomes_the_slots_a_scheduler_would_skip() -> None:
    """A 30 ms stall at 120 Hz costs the next slot four whole periods (ceil(30 / 8.33)): it is
    an overrun with skipped = 4, a measured period of five periods, and the schedule's seconds
    move on by all five, as the daemon's measured periods would."""
    clock = SlotClock(120.0, start_ns=0)
    clock.slot_done(clock.next_slot(0, 0, 0))
    before = clock.elapsed_s
    clock.stall(0.030)
    slot = clock.next_slot(1, skipped=0, late_ns=0)
    assert (slot.skipped, slot.overrun) == (4, True)
    assert slot.deadline_ns == PERIOD_NS + 4 * PERIOD_NS
    assert slot.period_s == 5 * PERIOD_NS / 1e9
    assert clock.elapsed_s == before + 5 * PERIOD_NS / 1e9
    clock.slot_done(slot)
    after = clock.next_slot(2, skipped=0, late_ns=0)
    assert (after.skipped, after.deadline_ns) == (0, slot.deadline_ns + PERIOD_NS)
