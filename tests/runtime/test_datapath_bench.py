"""bench_datapath's arithmetic on logged timing and trips: the numbers the issue 22 targets are
judged by, checked on constructed logs (no daemon, no clock)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from benchmarks import datapath_can, datapath_flood, datapath_results
from benchmarks.datapath_run import (
    CyclictestSpan,
    StealSampler,
    wake_latency_slept_ns,
    would_trip,
)

from irb6_hil.analysis.loader import LogEvent
from irb6_hil.record.signals import LOG_ERROR

P = 8_333_333  # ns, 120 Hz as the scheduler's integer period


def _timing(
    deadline: list[int], latency: list[int], compute: list[int], skipped: list[int]
) -> dict[str, Any]:
    return {
        "deadline": np.array(deadline),
        "wake_latency": np.array(latency),
        "compute": np.array(compute),
        "skipped": np.array(skipped),
        "overrun": np.array(skipped) > 0,
        "cycle": np.arange(len(deadline)),
    }


def test_a_late_wake_up_counts_in_full_against_the_slot_slept_for() -> None:
    """A wake-up 1.5 periods late shows in the log as 0.5 periods and one skipped slot; against
    the slot the loop slept for it is 1.5 periods, as cyclictest would count it."""
    timing = _timing([0, P, 3 * P, 4 * P], [100, 200, P // 2, 300], [1000] * 4, [0, 0, 1, 0])
    assert wake_latency_slept_ns(timing).tolist() == [200, P + P // 2, 300]


def test_a_long_cycle_before_the_sleep_is_not_wake_up_latency() -> None:
    """A cycle whose work ran past the next slot's start makes the loop skip that slot before
    it sleeps: the next wake-up is measured against the slot it slept for, not the skipped one."""
    timing = _timing([0, P, 3 * P], [100, 300, 400], [1000, P + P // 2, 1000], [0, 0, 1])
    assert wake_latency_slept_ns(timing).tolist() == [300, 400]


def test_cycles_after_a_gap_in_the_log_are_left_out() -> None:
    """Cycles the recorder lost leave no predecessor to measure against: the cycle after the
    gap is not counted (its slot slept for is unknown)."""
    timing = _timing([0, P, 5 * P], [100, 200, 300], [1000] * 3, [0, 0, 0])
    timing["cycle"] = np.array([0, 1, 5])
    assert wake_latency_slept_ns(timing).tolist() == [200]


def test_the_deadline_limit_counts_late_cycles_in_a_row_and_long_stalls() -> None:
    """The default limit trips on 3 late cycles in a row (a cycle with skipped slots is late) or
    one stall of 12 skipped slots; the streak starts again after a trip."""
    skipped = [0, 1, 1, 1, 0, 1, 1, 0, 12, 0]
    overrun = [s > 0 for s in skipped]
    assert would_trip({"overrun": np.array(overrun), "skipped": np.array(skipped)}) == 2


def _trip(at_ns: int, message: str) -> LogEvent:
    return LogEvent(at_ns / 1e9, at_ns, LOG_ERROR, message, "safety")


def test_false_trips_are_sorted_by_kind() -> None:
    """TPDO, drive RPDO-deadline EMCY, sensor and deadline trips are told apart; a deadline trip
    within a second of a start (the enable blocks the loop) is counted apart."""
    enabling = [10_000_000_000]
    kinds = [
        datapath_can.kind(_trip(0, "driver_fault (category 0): node 2: no TPDO for 3 cycles"), []),
        datapath_can.kind(
            _trip(0, "driver_fault (category 0): node 1: EMCY 0x8250 (protocol), error register"),
            [],
        ),
        datapath_can.kind(_trip(0, "sensor_fault (category 1): force sensor reports"), []),
        datapath_can.kind(_trip(10_500_000_000, "deadline_miss (category 1): a stall"), enabling),
        datapath_can.kind(_trip(12_000_000_000, "deadline_miss (category 1): a stall"), enabling),
    ]
    assert kinds == [
        "tpdo",
        "rpdo deadline (drive EMCY 0x8250)",
        "sensor",
        datapath_can.ENABLING,
        "deadline",
    ]


def test_a_trip_is_explained_by_a_host_stall_in_its_span_or_the_one_before() -> None:
    """Host stalls (steal >= 0.1 s) explain a trip in the same cyclictest span or the next one,
    not two spans later."""
    stalled = CyclictestSpan(0, 10, 0.5, None)
    calm = [CyclictestSpan(10 * i, 10 * (i + 1), 0.0, None) for i in (1, 2)]
    spans = [stalled, *calm]
    assert datapath_can.explanation(_trip(5, "x"), spans, None) == "span"
    assert datapath_can.explanation(_trip(15, "x"), spans, None) == "span"
    assert not datapath_can.explained(_trip(25, "x"), spans, None)


def test_a_period_of_one_vcpus_steal_just_before_a_trip_explains_it() -> None:
    """Per-vCPU steal sampled over time: 10 ms on one vCPU in the half second before a trip
    explains it (a loop period is 8.3 ms); the same 10 ms spread over both vCPUs does not, nor
    steal that ended more than half a second before."""
    ms, s = 1_000_000, 1_000_000_000
    steal = StealSampler()
    steal.samples = [
        (0, [0, 0]),
        (s, [0, 0]),
        (s + 20 * ms, [10 * ms, 0]),  # one vCPU lost 10 ms
        (3 * s, [10 * ms, 0]),
        (3 * s + 20 * ms, [15 * ms, 5 * ms]),  # both lost 5 ms
        (4 * s, [15 * ms, 5 * ms]),
    ]
    assert datapath_can.explanation(_trip(s + 100 * ms, "x"), [], steal) == "vcpu"
    assert datapath_can.burst_ns(_trip(s + 100 * ms, "x"), steal) == 10 * ms
    assert not datapath_can.explained(_trip(2 * s, "x"), [], steal)
    assert datapath_can.burst_ns(_trip(3 * s + 100 * ms, "x"), steal) == 5 * ms
    assert not datapath_can.explained(_trip(3 * s + 100 * ms, "x"), [], steal)
    assert datapath_can.burst_ns(_trip(9 * s, "x"), steal) == 0  # after the last sample


def test_a_part_rewritten_keeps_the_other_parts_and_the_notes(tmp_path: Path) -> None:
    """Re-running one part replaces only its section of the results file."""
    path = tmp_path / "results.md"
    datapath_results.write_part(3, "## Part 3: third\n\nthree", path)
    datapath_results.write_part(1, "## Part 1: first\n\none", path)
    path.write_text(path.read_text() + "\n## Notes\n\nkept\n")
    datapath_results.write_part(1, "## Part 1: again\n\nuno", path)
    text = path.read_text()
    assert "uno" in text and "one" not in text
    assert "three" in text and text.index("Part 1") < text.index("Part 3")
    assert text.rstrip().endswith("kept")


def test_a_part_is_written_into_a_file_that_holds_only_notes(tmp_path: Path) -> None:
    """A results file with no part yet (its earlier parts moved into the notes) takes a new part
    and keeps the notes, headings in them included."""
    path = tmp_path / "results.md"
    path.write_text("# title\n\n## Notes\n\n#### Before, part 1: old\n\nkept\n")
    datapath_results.write_part(1, "## Part 1: new\n\nfresh", path)
    text = path.read_text()
    assert "fresh" in text and text.rstrip().endswith("kept")
    assert text.index("## Part 1: new") < text.index("## Notes")


def _window(kind: str, p99_us: float) -> datapath_flood.FloodWindow:
    """A window whose wake-up latencies have the given p99 (all equal), cyclictest not run."""
    window = datapath_flood.FloodWindow(kind, CyclictestSpan(0, 1, 0.0, None), {}, False)
    window.timing = {"wake_latency": np.full(100, p99_us * 1e3)}
    return window


def test_the_floods_own_cost_is_judged_against_the_burners_windows() -> None:
    """Busy CPUs slow every wake-up (the burners windows show it without the flood): the flood's
    own share compares the flooded windows' median p99 with the burners windows', while the
    issue's target compares the worst flooded window with the quiet windows' median."""
    q, b, f = datapath_flood.QUIET, datapath_flood.BURNERS, datapath_flood.FLOODED
    windows = [_window(k, v) for k, v in [(q, 50), (b, 70), (f, 65), (q, 60), (b, 80), (f, 90)]]
    _, ratio = datapath_flood.verdicts(windows)
    assert ratio.startswith("worst flooded p99 90 us = 1.64x the quiet median 55 us")
    assert ratio.endswith("**missed**")
    assert datapath_flood.flood_share(windows) == "78 against 75 us = 1.03x: met"
    windows.append(_window(f, 200))
    assert datapath_flood.flood_share(windows).endswith("1.20x: met")  # 90 / 75
    windows.append(_window(f, 300))
    assert datapath_flood.flood_share(windows).endswith("**missed**")  # 145 / 75
