"""Fault injection from outside the data path: drivers that apply a fault schedule before each
cycle's reads.

A :class:`FaultInjector` finds the simulated devices of a :class:`Drivers` that can produce faults
(``drivers.faults.FaultTarget``) and, called with the schedule's time, starts and ends the
windowed faults and fires the one-shot ones. A kind no device here can produce (NaN in integer
counts, a heartbeat on an analog card) is listed in ``unsupported`` at construction, never
silently dropped.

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

from irb6_hil.drivers.faults import DRIVE_KINDS, SENSOR_KINDS, FaultTarget
from irb6_hil.drivers.records import ForceSample, MotorState
from irb6_hil.drivers.registry import Drivers
from irb6_hil.sim.faults import Fault, FaultSchedule

Config = TypeVar("Config")  # whatever the wrapped factory opens drivers from


def _sensor_target(drivers: Drivers) -> FaultTarget | None:
    sensor: object = drivers.force_sensor
    if drivers.peer is not None and sensor.__class__.__name__ == "CanForceSensor":
        return drivers.peer.sensor_faults
    emulator = getattr(sensor, "emulator", None)
    candidate = emulator if emulator is not None else sensor
    return candidate if hasattr(candidate, "inject") else None  # type: ignore[return-value]


def _drive_target(drivers: Drivers) -> FaultTarget | None:
    if drivers.peer is not None:
        return drivers.peer
    actuator: object = drivers.actuator
    return actuator if hasattr(actuator, "inject") else None  # type: ignore[return-value]


class FaultInjector:
    """Applies a schedule's sensor, drive and encoder faults to the simulated backends."""

    def __init__(self, drivers: Drivers, schedule: FaultSchedule) -> None:
        self._sensor = _sensor_target(drivers)
        self._drive = _drive_target(drivers)
        relevant = schedule.only(SENSOR_KINDS | DRIVE_KINDS)
        # A kind is one-shot or windowed for all its faults: each fault says which.
        self._windows = relevant.only(f.kind for f in relevant.faults if not f.one_shot)
        self._shots = relevant.only(f.kind for f in relevant.faults if f.one_shot)
        self.unsupported = tuple(
            fault.spec() for fault in relevant.faults if not self._supports(fault.kind)
        )
        self._active: tuple[Fault, ...] = ()
        self._last_s = 0.0  # a one-shot at the run's start fires with the first cycle after it

    def _target(self, kind: str) -> FaultTarget | None:
        return self._sensor if kind in SENSOR_KINDS else self._drive

    def _supports(self, kind: str) -> bool:
        target = self._target(kind)
        return target is not None and kind in target.fault_kinds

    def _send(self, fault: Fault, on: bool) -> None:
        target = self._target(fault.kind)
        if target is not None and fault.kind in target.fault_kinds:
            target.inject(fault.kind, fault.axis_index, fault.value, on)

    def apply(self, t_s: float) -> None:
        """Bring the devices to the schedule's state at ``t_s`` (simulated seconds). Real-time:
        two bisections and, only when a window opens or closes, a few calls."""
        active = self._windows.active(t_s)
        if active is not self._active:
            now = set(active)
            for fault in self._active:
                if fault not in now:
                    self._send(fault, False)
            before = set(self._active)
            for fault in active:
                if fault not in before:
                    self._send(fault, True)
            self._active = active
        for fault in self._shots.started_between(self._last_s, t_s):
            self._send(fault, True)
        self._last_s = t_s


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
        inner = factory(config)
        try:
            drivers = FaultInjectingDrivers(inner, schedule, elapsed_s, stall)
        except BaseException:  # the opened drivers are released; the error propagates
            inner.close()
            raise
        log = structlog.get_logger("irb6_hil.faults")
        for spec in drivers.unsupported:
            log.warning("faults.unsupported", fault=spec)
        return drivers

    return open_with_faults
