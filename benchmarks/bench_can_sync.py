"""SYNC intervals from start-up through the enable sequence, on the wall clock (issue 17).

The CAN backend (default ``clock: monotonic``, so the sequences outside the loop send paced
SYNCs) against the strict bus peer in this process on python-can's virtual bus; the peer stamps
every SYNC with time.monotonic when it handles it. Per trial: open the drivers (start-up: one
SYNC), enable (a reset round and the three enable steps), close. For comparison the same with
``clock: sync``, where nothing is paced: the steps follow each other as soon as the TPDOs answer,
as every sequence did before issue 17.

    python -m benchmarks.bench_can_sync [--trials N]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import time
from pathlib import Path

from tests.drivers.conftest import can_settings
from tests.drivers.fakes import FakePlant, config_with, fake_plant_factory

from irb6_hil.drivers.registry import open_drivers
from irb6_hil.sim.strict_peer import StrictBusPeer
from irb6_hil.sim.world import SimWorld

RESULTS = Path(__file__).resolve().parent / "results_can_sync.md"
NOTES = """\
Both tables are measured where the drives would see them: the peer's receive thread stamps each
SYNC when it handles it, so the spread holds this host's scheduling of the sender's sleep and of
the peer's thread. Paced SYNCs keep their slots (one period after the previous slot): a wake-up
that comes late shortens the interval after it, as a SYNC producer with a fixed timer does, and the
median is the period. Unpaced, the intervals are as short as the TPDOs' answers (issue 17 measured
1.6-2.6 ms on the robot bench). The deterministic check is tests/drivers/test_can_sync_period.py
(a fake clock: every interval exactly 8333333 ns).

The price: enable() blocks its caller (the loop thread, inside the start command) about one period
per SYNC. The safety layer trips on 12 skipped slots in one stall
(`safety.deadline_skipped_trip_slots`), so an enable from FAULT (two more rounds) or drives that
need several SYNCs per step come closer to it. An enable sequence that advances one step per loop
cycle, without blocking, would remove both the stall and the pacing; it is not built.
"""
PERIOD_S = 1 / 120


def trial(clock: str) -> tuple[list[float], float]:
    """SYNC intervals (s) from the first SYNC of start-up to the end of enable(), and how long
    enable() blocked the caller (s; the loop thread, in the daemon)."""
    settings = can_settings(in_process_peer=False, clock=clock)
    config = config_with({"force_sensor": "can", "actuator": "can", "can": settings})
    peer = StrictBusPeer(config, SimWorld(FakePlant(PERIOD_S), PERIOD_S)).open()
    try:
        with open_drivers(config, plant_factory=fake_plant_factory) as drivers:
            start = time.perf_counter()
            drivers.actuator.enable()
            blocked = time.perf_counter() - start
            intervals = peer.sync_intervals()
    finally:
        peer.close()
    return intervals, blocked


def _row(name: str, values: list[float]) -> str:
    us = sorted(value * 1e6 for value in values)
    p95 = us[min(len(us) - 1, round(0.95 * (len(us) - 1)))]
    return (
        f"| {name} | {len(us)} | {us[0]:.0f} | {statistics.median(us):.0f} | {p95:.0f} | "
        f"{us[-1]:.0f} |"
    )


def _ms(runs: list[tuple[list[float], float]]) -> str:
    blocked = [value * 1e3 for _, value in runs]
    return f"{statistics.median(blocked):.1f} / {max(blocked):.1f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    args = parser.parse_args()
    paced_runs = [trial("monotonic") for _ in range(args.trials)]
    unpaced_runs = [trial("sync") for _ in range(args.trials)]
    paced = [value for intervals, _ in paced_runs for value in intervals]
    unpaced = [value for intervals, _ in unpaced_runs for value in intervals]
    today = datetime.date.today().isoformat()
    load = ", ".join(f"{value:.1f}" for value in os.getloadavg())
    lines = [
        f"# bench_can_sync results ({today}, {platform.machine()}, Linux {platform.release()}, "
        f"Python {platform.python_version()})",
        "",
        f"SYNC intervals from start-up through enable(), {args.trials} trials each, strict peer "
        f"in this process on the virtual bus, period {PERIOD_S * 1e6:.0f} us (0x1006), load "
        f"average {load}:",
        "",
        "| SYNCs outside the loop | intervals | min us | median us | p95 us | max us |",
        "|---|---|---|---|---|---|",
        _row("paced (clock: monotonic)", paced),
        _row("not paced (clock: sync; every sequence before issue 17)", unpaced),
        "",
        "enable() from switch on disabled (a reset round and three steps), how long it blocks",
        "the caller, median / max:",
        "",
        f"- paced: {_ms(paced_runs)}",
        f"- not paced: {_ms(unpaced_runs)}",
        "",
        NOTES,
    ]
    RESULTS.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
