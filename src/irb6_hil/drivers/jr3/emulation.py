"""An emulation of the JR3 receiver's DSP, serving the sensor block from an in-process byte buffer.

Fed by the simulator: after every plant step the true wrench (plus sensor noise) is decoupled into
counts at the current full scales, the offsets are removed (filter0), the six cascaded low-pass
filters are advanced by one host period (first order each, exact for the period; the real DSP runs
them at 8 kHz), the counters advance at 8 kHz / 4^(n-1) and saturation bits follow the raw load
(saturated beyond the ADC's 16-bit range, twice the default full scale). Commands written to
command word 0 are answered whenever the reader polls or the plant steps.

It models what the reader relies on; it does not model transforms other than 0, peaks, rates or
load envelopes (such commands are answered with -1).
"""

from __future__ import annotations

import math
import threading
from typing import TYPE_CHECKING

import numpy as np

from irb6_hil.drivers.config import Jr3Config, SensorConfig, SimSensorConfig
from irb6_hil.drivers.faults import force_axes
from irb6_hil.drivers.jr3 import layout
from irb6_hil.drivers.jr3.layout import WordMemory
from irb6_hil.drivers.jr3.reader import decode_full_scale, encode_full_scale

if TYPE_CHECKING:
    from irb6_hil.drivers.world import SimWorld

_SAT_VALUE = 32767  # 32768 - 2^(16 - ADC bits) for a 16-bit ADC
_NEAR_SAT_VALUE = 26214  # about 80 % of the ADC's range
_BOOT_ERRORS = layout.WATCHDOG_MASK  # set until the host clears them


class Jr3Emulator:
    """The DSP side of the sensor block. Thread-safe: the plant may step in another thread."""

    def __init__(
        self,
        memory: WordMemory,
        jr3: Jr3Config,
        sensor: SensorConfig,
        sim: SimSensorConfig,
        period_s: float,
    ) -> None:
        self._memory = memory
        self._lock = threading.Lock()
        self._boot_left = jr3.mock_boot_polls
        self._model_serial = (jr3.mock_model_no, jr3.mock_serial_no)
        default_words = encode_full_scale(np.asarray(sensor.full_scale))
        self._default_words = default_words
        self._physical_fs = decode_full_scale(default_words)
        self._fs = self._physical_fs.copy()
        self._offsets = np.zeros(6)
        self._offset_sets = np.zeros((16, 6))
        self._offset_num = 0
        self._decoupled = np.zeros(6)
        self._filters = np.zeros((7, 6))
        cutoffs = np.asarray(layout.FILTER_CUTOFFS_HZ[1:])
        self._alpha = 1.0 - np.exp(-2.0 * math.pi * cutoffs * period_s)
        self._period_s = period_s
        self._counts = np.zeros(6)
        self._rates = layout.DSP_RATE_HZ / 4.0 ** np.arange(6)
        self._noise = np.array([sim.force_noise_std_n] * 3 + [sim.moment_noise_std_nm] * 3)
        self._rng = np.random.default_rng(sim.seed + 2)
        self._forced_errors = 0
        self._frozen = False
        self._stuck: dict[int, float] = {}
        self._burst_std = 0.0
        self._burst_left = 0
        self._drop_left = 0
        self._extra_std = np.zeros(6)  # windowed noise bursts, per channel
        self._initialise_memory()

    def _initialise_memory(self) -> None:
        memory = self._memory
        for axis, word in enumerate(self._default_words):
            memory.write(layout.DEFAULT_FULL_SCALE + axis, word)
            memory.write(layout.MIN_FULL_SCALE + axis, max(1, word // 2))
            memory.write(layout.MAX_FULL_SCALE + axis, min(32767, word * 2))
            memory.write(layout.FULL_SCALE + axis, word)
        memory.write(layout.UNITS, layout.UNITS_NEWTON)
        memory.write(layout.BITS, 16)
        memory.write(layout.SAT_VALUE, _SAT_VALUE)
        memory.write(layout.NEAR_SAT_VALUE, _NEAR_SAT_VALUE)
        memory.write(layout.SOFTWARE_VER_NO, 302)
        memory.write(layout.ERRORS, _BOOT_ERRORS)

    # The host side's two entry points.
    def service(self) -> None:
        """Boot progress and command processing (the reader's poll hook)."""
        with self._lock:
            if self._boot_left > 0:
                self._boot_left -= 1
                return
            memory = self._memory
            if memory.read(layout.MODEL_NO) == 0:
                memory.write(layout.MODEL_NO, self._model_serial[0])
                memory.write(layout.SERIAL_NO, self._model_serial[1])
            code = memory.read_signed(layout.COMMAND_WORD0)
            if code > 0:
                memory.write(layout.COMMAND_WORD0, self._command(code))

    def update(self, world: SimWorld) -> None:
        """One host period of DSP processing with the plant's current wrench (a world listener)."""
        true = np.asarray(world.plant.contact_wrench_sensor(), dtype=np.float64)
        with self._lock:
            self._process(true)
        self.service()

    def _process(self, true: np.ndarray) -> None:
        std = np.hypot(self._noise, self._extra_std)
        if self._burst_left > 0:
            self._burst_left -= 1
            std = np.hypot(std, self._burst_std)
        wrench = true + self._rng.normal(0.0, 1.0, 6) * std
        raw = np.abs(wrench / self._physical_fs * layout.COUNTS_FULL_SCALE)
        saturated = sum(1 << axis for axis in range(6) if raw[axis] >= _SAT_VALUE)
        near = sum(1 << axis for axis in range(6) if raw[axis] >= _NEAR_SAT_VALUE)
        self._decoupled = wrench / self._fs * layout.COUNTS_FULL_SCALE
        memory = self._memory
        watchdog = memory.read(layout.ERRORS) & layout.WATCHDOG_MASK
        memory.write(layout.ERRORS, watchdog | saturated | self._forced_errors)
        memory.write(layout.WARNINGS, near)
        if self._drop_left > 0:  # this period's data never arrived from the sensor
            self._drop_left -= 1
            return
        filter0 = self._decoupled - self._offsets
        for axis, value in self._stuck.items():
            filter0[axis] = value
        self._filters[0] = filter0
        for stage in range(1, 7):
            previous, state = self._filters[stage - 1], self._filters[stage]
            state += self._alpha[stage - 1] * (previous - state)
        self._write_filters()
        if not self._frozen:
            self._counts += self._rates * self._period_s
            for index in range(6):
                memory.write(layout.COUNT1 + index, int(self._counts[index]) & 0xFFFF)

    def _write_filters(self) -> None:
        words = np.clip(np.rint(self._filters), -32768, 32767).astype(int)
        memory = self._memory
        for stage in range(7):
            base = layout.FILTER0 + layout.FILTER_STRIDE * stage
            for axis in range(6):
                memory.write(base + axis, int(words[stage, axis]))

    def _set_offsets(self, offsets: np.ndarray) -> None:
        """New offsets; filter states shift with them so that a tare acts at once."""
        self._filters -= offsets - self._offsets
        self._offsets = offsets
        self._offset_sets[self._offset_num] = offsets
        for axis in range(6):
            self._memory.write(
                layout.OFFSETS + axis, int(np.clip(np.rint(offsets[axis]), -32768, 32767))
            )

    def _command(self, code: int) -> int:
        """Carry out one command; 0 on success, -1 for what this emulation does not support."""
        memory, group, argument = self._memory, code & 0xFF00, code & 0x00FF
        if group == layout.CMD_USE_TRANSFORM:
            return 0 if argument == 0 else -1
        if group == layout.CMD_USE_OFFSET:
            if argument > 15:
                return -1
            self._offset_num = argument
            memory.write(layout.OFFSET_NUM, argument)
            self._set_offsets(self._offset_sets[argument].copy())
            return 0
        if code == layout.CMD_SET_OFFSETS:
            self._set_offsets(np.asarray(memory.read_signed_block(layout.OFFSETS, 6), dtype=float))
            return 0
        if code == layout.CMD_RESET_OFFSETS:
            self._set_offsets(self._decoupled.copy())
            return 0
        if code == layout.CMD_SET_FULL_SCALES:
            return self._set_full_scales()
        return -1

    def _set_full_scales(self) -> int:
        memory = self._memory
        requested = memory.read_signed_block(layout.FULL_SCALE, 6)
        low = memory.read_signed_block(layout.MIN_FULL_SCALE, 6)
        high = memory.read_signed_block(layout.MAX_FULL_SCALE, 6)
        words = [min(max(word, lo), hi) for word, lo, hi in zip(requested, low, high, strict=True)]
        for axis, word in enumerate(words):
            memory.write(layout.FULL_SCALE + axis, word)
        new_fs = decode_full_scale(words)
        ratio = self._fs / new_fs
        self._offsets *= ratio
        self._filters *= ratio
        self._decoupled *= ratio
        self._fs = new_fs
        return 0

    # Fault hooks.
    def set_error_bits(self, bits: int) -> None:
        """Hold these error bits (watchdog, saturation, sensor errors) until ``clear_faults``."""
        with self._lock:
            self._forced_errors |= bits & 0xFFFF

    def freeze_counters(self, frozen: bool = True) -> None:
        """Stop (or restart) the counters while the data keeps changing: a hung DSP task."""
        self._frozen = frozen

    def inject_stuck_channel(self, axis: int) -> None:
        """Hold filter0 of ``axis`` (0-5) at its current value."""
        with self._lock:
            self._stuck[axis] = float(self._filters[0, axis])

    def inject_noise_burst(self, std_n: float, updates: int) -> None:
        """Extra noise of ``std_n`` N (N m on moments) for the next ``updates`` periods."""
        self._burst_std, self._burst_left = std_n, updates

    def drop_next_sample(self, updates: int = 1) -> None:
        """No new data (and no counter advance) for the next ``updates`` periods."""
        self._drop_left = updates

    def clear_faults(self) -> None:
        """Remove every injected fault."""
        with self._lock:
            self._forced_errors = 0
            self._frozen = False
            self._stuck.clear()
            self._burst_left = self._drop_left = 0
            self._extra_std[:] = 0.0

    # NaN cannot be produced: the DSP's data are integer counts.
    fault_kinds = frozenset({"freeze_force", "force_noise_burst", "drop_sensor_sample"})

    def inject(self, kind: str, axis: int | None, value: float | None, on: bool) -> bool:
        """Start (``on``) or end a scheduled fault (irb6_hil.sim.faults kinds); False if unknown."""
        axes = force_axes(axis)
        with self._lock:
            if kind == "freeze_force":
                for channel in axes:
                    if on:
                        self._stuck[channel] = float(self._filters[0, channel])
                    else:
                        self._stuck.pop(channel, None)
            elif kind == "force_noise_burst":
                for channel in axes:
                    self._extra_std[channel] = (value or 0.0) if on else 0.0
            elif kind == "drop_sensor_sample":
                if on:
                    self._drop_left = int(value or 1)
            else:
                return False
        return True
