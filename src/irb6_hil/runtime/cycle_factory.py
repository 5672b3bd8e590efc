"""Build the data-path cycle from a configuration: for the daemon (what ``irb6-hil run`` calls)
and for offline stepping (``sim``, tests, benchmarks).

This is where the drivers are composed: the configured backends, wrapped in fault injection when
the configuration schedules faults, on the time line of the loop that steps the cycle (the
monotonic clock and real sleeps on the daemon; the offline stepper's simulated seconds, with a
stall turned into skipped slots).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.offline import OfflineStepper, SlotClock
from irb6_hil.runtime.settings import CycleSettings
from irb6_hil.sim.fault_drivers import wall_timeline, with_faults
from irb6_hil.sim.faults import FaultSchedule

DriversFactory = Callable[[CycleSettings], Drivers]


def build_cycle(config: CycleSettings, config_path: Path | str | None = None) -> DataPathCycle:
    """The daemon's cycle for ``config``; its drivers and recorder open in ``open()``. A stall
    fault sleeps in the loop thread, as a real stall would."""
    factory = with_faults(
        open_drivers,
        FaultSchedule(config.faults),
        wall_timeline(config.runtime.period_ns / 1e9),
        time.sleep,
    )
    path = Path(config_path) if config_path is not None else None
    return DataPathCycle(config, path, drivers_factory=factory)


def offline_cycle(
    config: CycleSettings,
    config_path: Path | None = None,
    *,
    drivers_factory: DriversFactory = open_drivers,
) -> tuple[DataPathCycle, OfflineStepper]:
    """A cycle for ``config`` and the offline stepper that steps it, sharing one simulated
    clock: the recorder's log times, the slots, and the fault schedule's seconds. The cycle is
    not open yet."""
    clock = SlotClock(config.runtime.rate_hz)
    factory = with_faults(drivers_factory, FaultSchedule(config.faults), clock.seconds, clock.stall)
    cycle = DataPathCycle(config, config_path, drivers_factory=factory, loop_clock_ns=clock.now_ns)
    return cycle, OfflineStepper(cycle, clock)
