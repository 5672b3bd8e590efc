"""The reader of the JR3 DSP sensor block, the same code for the emulated and the real card.

Start-up (reference): wait for non-zero model and serial numbers, clear the watchdog bits, use
transform 0, set the full scales (write them, command 0x0a00, read back what the DSP accepted),
use offset set n (0x0600 + n) and reset the offsets (0x0800, a tare). Every command is written to
command word 0 and is done when the DSP writes 0 there; a negative answer is an error.

Per cycle: the chosen filter's counter, its six words, the error and warning words, and the counter
again (a torn read, the DSP writing while we read, is read once more). Counts times full scale /
16384 give N; moments are stored in dN m. Counters that stop advancing, saturation, watchdog and
sensor error bits become :class:`~irb6_hil.drivers.base.SensorStatus` flags with a reason.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from irb6_hil.drivers.base import ClockNs, FloatArray, ForceSample, SensorStatus
from irb6_hil.drivers.config import Jr3Config, SensorConfig
from irb6_hil.drivers.jr3 import layout
from irb6_hil.drivers.jr3.layout import WordMemory
from irb6_hil.errors import DecodeError, DriverInitError, DriverIOError, DriverTimeoutError

_BUSY = int(layout.ErrorBits.SYSTEM_BUSY)
_MOMENT_UNIT = np.array([1.0, 1.0, 1.0, 0.1, 0.1, 0.1])  # full-scale words: N, N, N, dN m x 3


def decode_full_scale(words: list[int]) -> FloatArray:
    """Full-scale words (signed) to SI (N, N m); every axis must be positive."""
    if len(words) != 6 or min(words) <= 0:
        raise DecodeError(f"JR3 full scales {words} are not six positive numbers")
    full_scale: FloatArray = np.asarray(words, dtype=np.float64) * _MOMENT_UNIT
    return full_scale


def encode_full_scale(full_scale_si: FloatArray) -> list[int]:
    """SI full scales to the DSP's words (N and dN m), at least 1, at most 32767."""
    words = np.clip(np.rint(np.asarray(full_scale_si) / _MOMENT_UNIT), 1, 32767)
    return [int(word) for word in words]


class _Reasons:
    """Reason strings for flag combinations, built once per distinct error word (no per-cycle
    work)."""

    def __init__(self) -> None:
        self._cache: dict[int, tuple[SensorStatus, str]] = {}

    def for_errors(self, errors: int) -> tuple[SensorStatus, str]:
        cached = self._cache.get(errors)
        if cached is None:
            cached = self._build(errors)
            self._cache[errors] = cached
        return cached

    @staticmethod
    def _build(errors: int) -> tuple[SensorStatus, str]:
        status, reasons = SensorStatus.OK, []
        if errors & layout.WATCHDOG_MASK:
            status |= SensorStatus.WATCHDOG
            reasons.append(f"JR3 watchdog bits set (errors {errors:#06x})")
        saturated = [axis for bit, axis in enumerate(layout.AXES) if errors & (1 << bit)]
        if saturated:
            status |= SensorStatus.SATURATED
            reasons.append("JR3 saturated on " + ", ".join(saturated))
        if errors & layout.SENSOR_ERROR_MASK:
            status |= SensorStatus.SENSOR_ERROR
            names = [bit.name or "?" for bit in layout.ErrorBits if errors & bit & 0x2C00]
            reasons.append("JR3 sensor error: " + ", ".join(names).lower())
        return status, "; ".join(reasons)


class Jr3Reader:
    """Start-up and per-cycle reads of one sensor block."""

    def __init__(
        self,
        memory: WordMemory,
        jr3: Jr3Config,
        sensor: SensorConfig,
        poll: Callable[[], None],
        clock_ns: ClockNs,
    ) -> None:
        self._memory = memory
        self._jr3 = jr3
        self._requested_fs = np.asarray(sensor.full_scale, dtype=np.float64)
        self._signs = np.asarray(sensor.axis_signs, dtype=np.float64)
        self._stale_after = sensor.stale_after_reads
        self._poll = poll
        self._clock = clock_ns
        self._data_offset = layout.FILTER0 + layout.FILTER_STRIDE * jr3.filter
        self._counter_offset = layout.COUNT1 + max(jr3.filter, 1) - 1
        self.full_scale = self._requested_fs.copy()
        self._scale = self._scale_for(self.full_scale)
        self._last_counter = -1
        self._unchanged = 0
        self._reasons = _Reasons()

    @property
    def scale(self) -> FloatArray:
        """N (or N m) per count and sign, per axis: the wrench is ``raw * scale``."""
        return self._scale

    def _scale_for(self, full_scale: FloatArray) -> FloatArray:
        return full_scale / layout.COUNTS_FULL_SCALE * self._signs

    # Start-up (blocking, bounded).
    def _wait(self, done: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                raise DriverTimeoutError(f"JR3: {what} within {timeout_s} s")
            self._poll()

    def start(self) -> None:
        """Bring the sensor up as the reference describes; raises DriverError subclasses."""
        memory, timeout = self._memory, self._jr3.startup_timeout_s
        self._wait(
            lambda: memory.read(layout.MODEL_NO) != 0 and memory.read(layout.SERIAL_NO) != 0,
            timeout,
            "no sensor reported a model and serial number",
        )
        if memory.read(layout.UNITS) != layout.UNITS_NEWTON:
            units = memory.read(layout.UNITS)
            raise DriverInitError(f"JR3: sensor units {units}, only 1 (N, dN m) is supported")
        memory.write(layout.ERRORS, memory.read(layout.ERRORS) & ~layout.WATCHDOG_MASK)
        self._wait(
            lambda: not memory.read(layout.ERRORS) & layout.WATCHDOG_MASK,
            timeout,
            "watchdog bits did not clear",
        )
        self.command(layout.CMD_USE_TRANSFORM + 0)
        for axis, word in enumerate(encode_full_scale(self._requested_fs)):
            memory.write(layout.FULL_SCALE + axis, word)
        self.command(layout.CMD_SET_FULL_SCALES)
        self.full_scale = decode_full_scale(memory.read_signed_block(layout.FULL_SCALE, 6))
        self._scale = self._scale_for(self.full_scale)
        self.command(layout.CMD_USE_OFFSET + self._jr3.offset_set)
        if self._jr3.tare_at_start:
            self.command(layout.CMD_RESET_OFFSETS)
        self._last_counter = memory.read(self._counter_offset)

    def command(self, code: int, word1: int | None = None, word2: int | None = None) -> None:
        """Run one DSP command and wait for its answer (bounded by ``command_timeout_s``)."""
        memory = self._memory
        if word2 is not None:
            memory.write(layout.COMMAND_WORD2, word2)
        if word1 is not None:
            memory.write(layout.COMMAND_WORD1, word1)
        memory.write(layout.COMMAND_WORD0, code)
        self._wait(
            lambda: (
                memory.read(layout.COMMAND_WORD0) == 0
                or memory.read_signed(layout.COMMAND_WORD0) < 0
            ),
            self._jr3.command_timeout_s,
            f"command {code:#06x} not answered",
        )
        answer = memory.read_signed(layout.COMMAND_WORD0)
        if answer < 0:
            raise DriverIOError(f"JR3: command {code:#06x} failed with {answer}")

    # Per cycle.
    def sample(self) -> ForceSample:
        """One sample of the configured filter. Real-time: about 20 word reads, no allocation
        beyond the sample itself. Raises only DecodeError (never for these fixed-size reads)."""
        memory = self._memory
        counter = memory.read(self._counter_offset)
        data = memory.read_signed_block(self._data_offset, 6)
        errors = memory.read(layout.ERRORS)
        after = memory.read(self._counter_offset)
        if after != counter:  # the DSP updated the block while we read it
            data = memory.read_signed_block(self._data_offset, 6)
            errors = memory.read(layout.ERRORS)
            counter = after
        fresh = counter != self._last_counter
        self._last_counter = counter
        self._unchanged = 0 if fresh else self._unchanged + 1
        raw = np.asarray(data, dtype=np.int64)
        wrench = raw * self._scale
        status, reason = self._reasons.for_errors(errors & ~_BUSY)
        if self._unchanged >= self._stale_after:
            status |= SensorStatus.STALE
            reason = reason or "JR3 counter stopped advancing"
        return ForceSample(wrench, raw, self._clock(), fresh, status, reason)
