"""Fault injection from outside the data path: drivers that apply a fault schedule before each
cycle's reads.

The cycle reads its inputs through :meth:`Drivers.read` once per cycle. Where a run has faults
scheduled, whoever builds the cycle (``runtime.cycle_factory``) hands it
:class:`FaultInjectingDrivers` in place of the plain bundle: the same sensor, actuator and enable
line, with every ``read`` first bringing the simulated devices, the plant's surface and the loop
to the schedule's state at that moment. The cycle never learns whether faults are injected.

The schedule's time line is the loop's: seconds since the run's first cycle, with the slots an
overrun skipped counted in (as the log's time stamps count them). Whoever composes the drivers
gives it: the offline stepper's simulated seconds, or :func:`wall_timeline` on the daemon.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import structlog

from irb6_hil.drivers.faults import FaultInjector
from irb6_hil.drivers.records import ForceSample, MotorState
from irb6_hil.drivers.registry import Drivers
from irb6_hil.sim.faults import FaultSchedule

Config = TypeVar("Config")  # whatever the wrapped factory opens drivers from


def wall_timeline(
    period_s: float, clock_ns: Callable[[], int] = time.monotonic_ns
) -> Callable[[], float]:
    """The daemon's fault time line: the nominal period at the first cycle's read, then the
    monotonic time since, so a stall or an overrun moves the schedule on as it moves the log."""
    anchor_ns: int | None = None

    def elapsed_s() -> float:
        nonlocal anchor_ns
        now = clock_ns()
        if anchor_ns is None:
            anchor_ns = now
        return period_s + (now - anchor_ns) / 1e9

    return elapsed_s


class FaultInjectingDrivers(Drivers):
    """``inner``'s drivers; each :meth:`read` applies the schedule first (real-time: two
    bisections and, only when a fault starts or ends, a few calls)."""

    def __init__(
        self,
        inner: Drivers,
        schedule: FaultSchedule,
        elapsed_s: Callable[[], float],
        stall: Callable[[float], None],
    ) -> None:
        super().__init__(inner.force_sensor, inner.actuator, inner.context, inner.hardware_enable)
        self._injector = FaultInjector(inner, schedule)
        self._schedule = schedule
        self._stalls = schedule.only(["stall_cycle"])
        self._elapsed_s = elapsed_s
        self._stall = stall  # sleeps on the daemon; the offline stepper skips slots instead
        self._previous_s = 0.0

    @property
    def unsupported(self) -> tuple[str, ...]:
        """The faults no device here can produce, as command-line specs."""
        return self._injector.unsupported

    def read(self) -> tuple[MotorState, ForceSample]:
        """The schedule's state at this cycle's time, then the devices' readings."""
        now = self._elapsed_s()
        previous, self._previous_s = self._previous_s, now
        self._injector.apply(now)
        world = self.world  # looked up each time: a test peer's world may restart its plant
        if world is not None:
            environment = getattr(world.plant, "environment", None)
            if environment is not None:
                environment.offset_m = self._schedule.surface_offset_m(now)
        for fault in self._stalls.started_between(previous, now):
            if fault.value is not None:
                self._stall(fault.value / 1000.0)
        return super().read()


def with_faults(
    factory: Callable[[Config], Drivers],
    schedule: FaultSchedule,
    elapsed_s: Callable[[], float],
    stall: Callable[[float], None],
) -> Callable[[Config], Drivers]:
    """A drivers factory that opens ``factory``'s drivers and injects ``schedule`` into them;
    ``factory`` itself when the schedule is empty. Faults no device can produce are logged."""
    if not len(schedule):
        return factory

    def open_with_faults(config: Config) -> Drivers:
        drivers = FaultInjectingDrivers(factory(config), schedule, elapsed_s, stall)
        log = structlog.get_logger("irb6_hil.faults")
        for spec in drivers.unsupported:
            log.warning("faults.unsupported", fault=spec)
        return drivers

    return open_with_faults
