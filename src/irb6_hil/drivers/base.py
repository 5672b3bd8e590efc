"""The two driver contracts: a force sensor and an actuation interface (python-can ``BusABC``
style).

A backend subclasses :class:`ForceSensor` or :class:`Actuator` and overrides the private hooks
(``_open``, ``_close``, ``_read``, ...). The public methods belong to the base class: they check the
lifecycle, validate arguments, keep the time to live of setpoints and the latched fault status, and
translate a backend's :class:`~irb6_hil.errors.DriverError` into status.

Errors versus status (one rule for every backend):

* A caller's mistake raises: using a driver that is not open (:class:`DriverError`), a setpoint
  that is not finite or has the wrong shape, a time to live that is not positive
  (:class:`DriverIOError`). Nothing is sent in that case.
* The world's faults never raise out of ``read()`` or ``write()``: a bus error, a missing frame,
  a drive fault, a sensor watchdog become status (flags plus a reason string) that the safety layer
  acts on. Lifecycle calls (``open``, ``enable``, ``tare``) may block and raise DriverError
  subclasses.

Time to live: ``Actuator.write(setpoints, ttl_s)`` makes the setpoints valid until ``ttl_s`` after
the call on the driver's clock. If no newer write arrives in time, the next ``read()`` commands zero
on its own (the *local* check); backends that have a remote side (the simulated card, a CAN drive)
enforce the same limit there too, so a loop that stops calling the driver at all still ends up at
zero.

A faulted or disabled actuator sends zero whatever it is asked to write, until ``enable()``
succeeds. ``reset_faults()`` clears latched faults without enabling (the daemon's ``reset``).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import ClassVar, Self

import numpy as np
import numpy.typing as npt

from irb6_hil.drivers.config import SensorConfig
from irb6_hil.drivers.records import (
    ActuatorFault,
    ActuatorStatus,
    ClockNs,
    DriveState,
    FloatArray,
    ForceSample,
    IntArray,
    MotorState,
    SensorStatus,
)
from irb6_hil.errors import DecodeError, DriverError, DriverInitError, DriverIOError

__all__ = [
    "Actuator",
    "ActuatorFault",
    "ActuatorStatus",
    "ClockNs",
    "DriveState",
    "FloatArray",
    "ForceSample",
    "ForceSensor",
    "IntArray",
    "MotorState",
    "SensorStatus",
]


class _Lifecycle:
    """Open/close bookkeeping shared by both roles: open once, close any number of times."""

    backend: ClassVar[str] = "?"

    def __init__(self, clock_ns: ClockNs | None = None) -> None:
        self._clock: ClockNs = clock_ns if clock_ns is not None else time.monotonic_ns
        self._opened = False
        self._closed = False

    @property
    def is_open(self) -> bool:
        """True between a successful ``open()`` and ``close()``."""
        return self._opened and not self._closed

    def open(self) -> Self:
        """Acquire the device (may block). On failure everything is released and DriverInitError
        raised; ``close()`` may still be called afterwards."""
        if self._closed:
            raise DriverError(f"{self.backend}: driver was closed; create a new one")
        if self._opened:
            return self
        try:
            self._open()
        except Exception as err:
            self._closed = True
            self._release_after_failed_open()
            if isinstance(err, DriverInitError):
                raise
            if isinstance(err, DriverError | OSError):
                raise DriverInitError(f"{self.backend}: cannot open: {err}") from err
            raise
        self._opened = True
        return self

    def close(self) -> None:
        """Release the device. Safe to call twice, and after a failed ``open()``."""
        if self._closed and not self._opened:
            return
        was_open = self._opened
        self._closed = True
        self._opened = False
        if was_open:
            self._close()

    def _release_after_failed_open(self) -> None:
        with contextlib.suppress(DriverError):  # the open error is the one to report
            self._close()

    def _require_open(self) -> None:
        if not self.is_open:
            state = "closed" if self._closed else "not open"
            raise DriverError(f"{self.backend}: driver is {state}")

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # Backend hooks.
    def _open(self) -> None:
        """Acquire the device; raise DriverInitError with a reason on failure."""

    def _close(self) -> None:
        """Release whatever ``_open`` acquired, also when it stopped half way."""


class ForceSensor(_Lifecycle):
    """Force/torque sensor role. Backends override ``_read`` and ``_tare`` (and
    ``_open``/``_close``)."""

    def __init__(self, sensor: SensorConfig, clock_ns: ClockNs | None = None) -> None:
        super().__init__(clock_ns)
        self._full_scale = np.asarray(sensor.full_scale, dtype=np.float64)
        self._signs = np.asarray(sensor.axis_signs, dtype=np.float64)
        self._range_factor = sensor.range_factor
        self._limit = self._full_scale * sensor.range_factor
        self._stale_after = sensor.stale_after_reads
        self._last: ForceSample | None = None

    @property
    def full_scale(self) -> FloatArray:
        """Full scale per axis (N, N m) as the sensor reports or the config sets it."""
        return self._full_scale.copy()

    @property
    def status(self) -> SensorStatus:
        """Status of the last sample (STALE before the first read)."""
        return self._last.status if self._last is not None else SensorStatus.STALE

    def read(self) -> ForceSample:
        """The newest sample. Real-time: no blocking beyond the backend's bounded wait, no disk.

        Never raises for the sensor's or the bus's faults: they come back as ``status``/``reason``.
        """
        self._require_open()
        try:
            sample = self._read()
        except DecodeError as err:
            sample = self._failed_sample(SensorStatus.DECODE_ERROR, str(err))
        except DriverError as err:
            sample = self._failed_sample(SensorStatus.IO_ERROR, str(err))
        if not np.isfinite(sample.wrench).all():
            if not sample.status & SensorStatus.NONFINITE:
                sample.reason = sample.reason or "non-finite value in the wrench"
            sample.status |= SensorStatus.NONFINITE
        elif (np.abs(sample.wrench) > self._limit).any():
            if not sample.status:
                sample.reason = "force or moment beyond the sensor's range"
            sample.status |= SensorStatus.OUT_OF_RANGE
        self._last = sample
        return sample

    def tare(self) -> None:
        """Zero the sensor at its current load (may block for a bounded time)."""
        self._require_open()
        self._tare()

    def _set_full_scale(self, full_scale: FloatArray) -> None:
        """Use the full scales the device reports (for the range check and ``full_scale``)."""
        self._full_scale = np.asarray(full_scale, dtype=np.float64).copy()
        self._limit = self._full_scale * self._range_factor

    def _failed_sample(self, status: SensorStatus, reason: str) -> ForceSample:
        """The previous values, flagged, for a read that produced no sample."""
        if self._last is not None:
            wrench, raw = self._last.wrench.copy(), self._last.raw.copy()
        else:
            wrench, raw = np.zeros(6), np.zeros(6, dtype=np.int64)
        return ForceSample(wrench, raw, self._clock(), False, status, reason)

    # Backend hooks.
    def _read(self) -> ForceSample:
        raise NotImplementedError

    def _tare(self) -> None:
        raise NotImplementedError


class Actuator(_Lifecycle):
    """Actuation role: motor feedback in, motor velocity setpoints out. Backends override ``_read``,
    ``_write``, ``_expire``, ``_enable``, ``_disable``, ``_quick_stop`` (and ``_open``/``_close``,
    ``_reset_faults`` for drives that latch faults themselves)."""

    def __init__(self, n_axes: int, clock_ns: ClockNs | None = None) -> None:
        super().__init__(clock_ns)
        self._n = n_axes
        self._zeros = np.zeros(n_axes)
        self._lock = threading.Lock()
        self._faults = ActuatorFault.NONE
        self._reason = ""
        self._power = DriveState.DISABLED
        self._deadline_ns: int | None = None
        self._cycles = 0
        self._ttl_expiries = 0
        self._last_state: MotorState | None = None

    @property
    def n_axes(self) -> int:
        """Number of motors."""
        return self._n

    @property
    def status(self) -> ActuatorStatus:
        """State, latched faults and counters (cheap; callable every cycle)."""
        with self._lock:
            faults, reason = self._faults, self._reason
        if not self.is_open:
            state = DriveState.CLOSED
        elif faults:
            state = DriveState.FAULT
        else:
            state = self._power
        return ActuatorStatus(state, faults, reason, self._cycles, self._ttl_expiries)

    def read(self) -> MotorState:
        """Motor feedback of this cycle. Real-time. Applies the local time-to-live check first."""
        self._require_open()
        self._cycles += 1
        if self._deadline_ns is not None and self._clock() >= self._deadline_ns:
            self._deadline_ns = None
            self._ttl_expiries += 1
            self._guarded(self._expire)
        try:
            state = self._read()
        except DriverError as err:
            self.set_fault(ActuatorFault.IO_ERROR, str(err))
            state = self._stale_state()
        self._last_state = state
        with self._lock:
            state.fault = bool(self._faults)
            state.reason = self._reason
        state.enabled = self._power is DriveState.ENABLED and not state.fault
        return state

    def write(self, setpoints_rad_s: npt.ArrayLike, ttl_s: float) -> None:
        """Command motor velocities (rad/s) valid for ``ttl_s``. Real-time.

        Raises DriverIOError, sending nothing, for a wrong shape, a non-finite value or a ttl that
        is not positive. A disabled or faulted actuator sends zero instead of the setpoints.
        """
        self._require_open()
        command = np.asarray(setpoints_rad_s, dtype=np.float64)
        if command.shape != (self._n,):
            raise DriverIOError(
                f"{self.backend}: expected {self._n} setpoints, got {command.shape}"
            )
        if not np.isfinite(command).all():
            raise DriverIOError(f"{self.backend}: refusing non-finite setpoints")
        if not (ttl_s > 0.0 and np.isfinite(ttl_s)):
            raise DriverIOError(f"{self.backend}: ttl_s must be positive and finite")
        if self._faults or self._power is not DriveState.ENABLED:
            command = self._zeros
        deadline_ns = self._clock() + int(ttl_s * 1e9)
        self._deadline_ns = deadline_ns
        self._guarded(lambda: self._write(command, deadline_ns))

    def enable(self) -> None:
        """Clear latched faults and bring the drives to operation enabled (may block, bounded).

        Raises a DriverError subclass with the reason if a cause persists or a drive does not
        follow.
        """
        self._require_open()
        with self._lock:
            self._faults, self._reason = ActuatorFault.NONE, ""
        try:
            self._enable()
        except DriverError as err:
            self.set_fault(ActuatorFault.IO_ERROR, str(err))
            self._power = DriveState.DISABLED
            raise
        self._power = DriveState.ENABLED

    def reset_faults(self) -> None:
        """Fault reset (CiA 402 controlword bit 7): clear the latched faults whose cause is gone;
        the drives stay disabled until ``enable()``. May block, bounded.

        Raises a DriverError subclass naming the cause if one persists (the faults stay latched).
        """
        self._require_open()
        self._reset_faults()
        with self._lock:
            self._faults, self._reason = ActuatorFault.NONE, ""

    def disable(self) -> None:
        """Remove power from the motors (IEC 60204-1 stop category 0 at the drive). Never raises."""
        if self.is_open:
            self._power = DriveState.DISABLED
            self._deadline_ns = None
            self._guarded(self._disable)

    def quick_stop(self) -> None:
        """Stop the motors on the drives' own ramp, power kept. Never raises."""
        if self.is_open:
            if self._power is DriveState.ENABLED:
                self._power = DriveState.QUICK_STOP
            self._deadline_ns = None
            self._guarded(self._quick_stop)

    def set_fault(self, flag: ActuatorFault, reason: str) -> None:
        """Latch a fault (thread-safe; backends call it from receive threads). Keeps the first
        reason."""
        with self._lock:
            if not self._faults:
                self._reason = reason
            self._faults |= flag

    def _guarded(self, action: Callable[[], None]) -> None:
        try:
            action()
        except DriverError as err:
            self.set_fault(ActuatorFault.IO_ERROR, str(err))

    def _stale_state(self) -> MotorState:
        """The previous feedback (zeros before any), flagged as not fresh."""
        last = self._last_state
        if last is None:
            return MotorState(
                self._zeros.copy(), self._zeros.copy(), self._clock(), False, False, True, ""
            )
        return MotorState(
            last.position_rad.copy(),
            last.velocity_rad_s.copy(),
            self._clock(),
            False,
            False,
            True,
            "",
        )

    # Backend hooks.
    def _read(self) -> MotorState:
        raise NotImplementedError

    def _write(self, setpoints_rad_s: FloatArray, deadline_ns: int) -> None:
        raise NotImplementedError

    def _expire(self) -> None:
        """The last setpoint's time to live ran out: command zero now."""
        raise NotImplementedError

    def _enable(self) -> None:
        raise NotImplementedError

    def _reset_faults(self) -> None:
        """The drives' own fault reset; raise DriverError while a cause persists. The default:
        nothing beyond the latched flags the base class keeps."""

    def _disable(self) -> None:
        raise NotImplementedError

    def _quick_stop(self) -> None:
        raise NotImplementedError
