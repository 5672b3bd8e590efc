"""An emulation of one JR3 channel's DSP, acting on the sensor block the way the card does.

It follows the card's life as the references describe it, not what our reader expects:

- held (after power-up or a reset): it runs nothing and writes nothing, until the emulated card
  (:mod:`irb6_hil.drivers.jr3.card`) sees a program in its program memory and boots it;
- booted: copyright text, software version, units; the idle counter ``count_x`` advances; the
  watchdog bits (the sensor link's) and ``cal_crc_bad`` are set, model and serial are 0;
- ``mock_link_s`` later the sensor's data arrive: the DSP itself clears the watchdog bits and
  reports model and serial (nobody writes the errors word);
- ``mock_calibration_s`` later the calibration is complete: ``cal_crc_bad`` clears, the default,
  recommended and current full scales appear, data flow (filters, counters);
- ``mock_offsets_s`` later the DSP sets its offsets so that the output reads zero, overwriting
  whatever offsets were there (a host tare before that is lost).

Fed by the simulator: after every plant step the true wrench (plus noise and the sensor's
zero-load output) is decoupled into counts at the current full scales, the offsets removed
(filter0), the six cascaded first-order low-pass filters advanced by one host period (the DSP runs
them at 8 kHz), the counters advance at 8 kHz / 4^(n-1), saturation bits follow the raw load
(the ADC's 16-bit range, twice the default full scale). Full scales are what the host wrote (the
header lets the user set any value and only recommends a range). Commands written to command word
0 are answered when the DSP next runs. Transforms other than the identity, peaks, rates and load
envelopes are not emulated (answered with -1).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from irb6_hil.drivers.config import Jr3Config, SensorConfig, SimSensorConfig
from irb6_hil.drivers.jr3 import layout
from irb6_hil.drivers.jr3.emulation_faults import FaultHooks
from irb6_hil.drivers.jr3.layout import WordMemory
from irb6_hil.drivers.jr3.reader import decode_full_scale, encode_full_scale

if TYPE_CHECKING:
    from irb6_hil.drivers.simulation import World

_SAT_VALUE = 32767  # 32768 - 2^(16 - ADC bits) for a 16-bit ADC
_NEAR_SAT_VALUE = 26214  # about 80 % of the ADC's range
_COPYRIGHT = "irb6-hil emulated DSP"  # not JR3's text: this is no JR3 code
_SOFTWARE_VER_NO = 302
# The references do not say what transform 0 holds after boot (comedi writes it before use); the
# emulation leaves a rotation there (link type 6 = rz), so a host that uses it unwritten is refused.
_STALE_TRANSFORM = (6, 0x2000)


class Jr3Emulator(FaultHooks):
    """The DSP side of one sensor block. Thread-safe: the plant may step in another thread."""

    def __init__(
        self,
        memory: WordMemory,
        jr3: Jr3Config,
        sensor: SensorConfig,
        sim: SimSensorConfig,
        period_s: float,
        *,
        now_s: Callable[[], float],
    ) -> None:
        super().__init__()
        self._memory, self._jr3, self._now = memory, jr3, now_s
        self._lock = threading.Lock()
        self._default_words = encode_full_scale(np.asarray(sensor.full_scale))
        self._physical_fs = decode_full_scale(self._default_words)
        self._zero_load = np.asarray(jr3.mock_zero_load_counts) / 16384.0 * self._physical_fs
        self._alpha = 1.0 - np.exp(
            -2.0 * math.pi * np.asarray(layout.FILTER_CUTOFFS_HZ[1:]) * period_s
        )
        self._period_s = period_s
        self._rates = layout.DSP_RATE_HZ / 4.0 ** np.arange(6)
        self._noise = np.array([sim.force_noise_std_n] * 3 + [sim.moment_noise_std_nm] * 3)
        self._rng = np.random.default_rng(sim.seed + 2)
        self._true = np.zeros(6)
        self._booted_at: float | None = None
        self.command_log: list[tuple[float, int]] = []
        self.offsets_set_at: float | None = None
        self.halt()

    # The card's side: reset and boot.
    def halt(self) -> None:
        """Stop (power-up, reset): the sensor block is cleared and nothing runs."""
        with self._lock:
            self._booted_at = None
            self._linked = self._calibrated = self._offsets_settled = False
            self._fs = self._physical_fs.copy()
            self._offsets = np.zeros(6)
            self._offset_sets = np.zeros((16, 6))
            self._decoupled = np.zeros(6)
            self._filters = np.zeros((7, 6))
            self._counts = np.zeros(6)
            self._idle = 0
            self._saturated = 0
            self.offsets_set_at = None
            for offset in range(layout.BLOCK_WORDS):
                self._memory.write(offset, 0)

    @property
    def running(self) -> bool:
        """A program runs (the card booted it)."""
        return self._booted_at is not None

    def boot(self) -> None:
        """Start the program: what the DSP writes before any sensor data arrive."""
        memory = self._memory
        with self._lock:
            self._booted_at = self._now()
            text = _COPYRIGHT.ljust(layout.COPYRIGHT_WORDS)[: layout.COPYRIGHT_WORDS]
            for index, char in enumerate(text.encode("ascii")):
                memory.write(layout.COPYRIGHT + index, char << 8)
            memory.write(layout.SOFTWARE_VER_NO, _SOFTWARE_VER_NO)
            memory.write(layout.UNITS, layout.UNITS_NEWTON)
            memory.write(layout.BITS, 16)
            memory.write(layout.SAT_VALUE, _SAT_VALUE)
            memory.write(layout.NEAR_SAT_VALUE, _NEAR_SAT_VALUE)
            memory.write(layout.TRANSFORMS, _STALE_TRANSFORM[0])
            memory.write(layout.TRANSFORMS + 1, _STALE_TRANSFORM[1])
            memory.write(layout.ERRORS, self._status_bits())

    # The host side's two entry points.
    def service(self) -> None:
        """One turn of the DSP's job queue: phases, idle counter, commands."""
        if self._booted_at is None:
            return
        with self._lock:
            self._advance_phases(self._now() - self._booted_at)
            memory = self._memory
            self._idle = (self._idle + 1) & 0xFFFF
            memory.write(layout.COUNT_X, self._idle)
            memory.write(layout.ERRORS, self._status_bits())
            code = memory.read_signed(layout.COMMAND_WORD0)
            if code > 0:
                self.command_log.append((self._now(), code))
                memory.write(layout.COMMAND_WORD0, self._command(code))

    def update(self, world: World) -> None:
        """One host period of DSP processing with the plant's current wrench (the card calls
        ``service`` after it)."""
        true = np.asarray(world.plant.contact_wrench_sensor(), dtype=np.float64)
        with self._lock:
            self._true = true
            if self._calibrated:
                self._process(true)

    def _advance_phases(self, since_boot: float) -> None:
        jr3, memory = self._jr3, self._memory
        link_at = jr3.mock_link_s
        calibrated_at = link_at + jr3.mock_calibration_s
        if not self._linked and since_boot >= link_at:
            self._linked = True
            memory.write(layout.MODEL_NO, jr3.mock_model_no)
            memory.write(layout.SERIAL_NO, jr3.mock_serial_no)
        if not self._calibrated and since_boot >= calibrated_at:
            self._calibrated = True
            self._write_full_scale_tables()
            self._decoupled = self._decouple(self._true)
            # The DSP filters at 8 kHz from here on; between plant steps the load is constant,
            # so its filters start settled on it.
            self._filters[:] = self._decoupled - self._offsets
            self._write_filters()
        if not self._offsets_settled and since_boot >= calibrated_at + jr3.mock_offsets_s:
            self._offsets_settled = True
            self.offsets_set_at = self._now()
            self._set_offsets(self._decoupled.copy())

    def _status_bits(self) -> int:
        bits = 0 if self._linked else layout.WATCHDOG_MASK
        if not self._calibrated:
            bits |= layout.ErrorBits.CAL_CRC_BAD
        return int(bits) | self._saturated | self._forced_errors

    def _write_full_scale_tables(self) -> None:
        memory = self._memory
        for axis, word in enumerate(self._default_words):
            memory.write(layout.DEFAULT_FULL_SCALE + axis, word)
            memory.write(layout.MIN_FULL_SCALE + axis, max(1, word // 2))
            memory.write(layout.MAX_FULL_SCALE + axis, min(32767, word * 2))
            memory.write(layout.FULL_SCALE + axis, word)

    # Data processing.
    def _decouple(self, true: np.ndarray) -> np.ndarray:
        decoupled: np.ndarray = (true + self._zero_load) / self._fs * layout.COUNTS_FULL_SCALE
        return decoupled

    def _process(self, true: np.ndarray) -> None:
        std = np.hypot(self._noise, self._extra_std)
        if self._burst_left > 0:
            self._burst_left -= 1
            std = np.hypot(std, self._burst_std)
        wrench = true + self._rng.normal(0.0, 1.0, 6) * std
        raw = np.abs((wrench + self._zero_load) / self._physical_fs * layout.COUNTS_FULL_SCALE)
        self._saturated = sum(1 << axis for axis in range(6) if raw[axis] >= _SAT_VALUE)
        near = sum(1 << axis for axis in range(6) if raw[axis] >= _NEAR_SAT_VALUE)
        self._decoupled = self._decouple(wrench)
        memory = self._memory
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
        self._offset_sets[self._offset_num()] = offsets
        for axis in range(6):
            self._memory.write(
                layout.OFFSETS + axis, int(np.clip(np.rint(offsets[axis]), -32768, 32767))
            )

    def _offset_num(self) -> int:
        return self._memory.read(layout.OFFSET_NUM) & 0x0F

    # Commands.
    def _command(self, code: int) -> int:
        """Carry out one command; 0 on success, -1 for what this emulation does not support."""
        memory, group, argument = self._memory, code & 0xFF00, code & 0x00FF
        if group == layout.CMD_USE_TRANSFORM:
            return self._use_transform(argument)
        if group == layout.CMD_USE_OFFSET:
            if argument > 15:
                return -1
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

    def _use_transform(self, number: int) -> int:
        if number > 15:
            return -1
        if self._memory.read(layout.TRANSFORMS + layout.TRANSFORM_WORDS * number) != 0:
            return -1  # a real transform: not emulated
        self._memory.write(layout.TRANSFORM_NUM, number)
        return 0

    def _set_full_scales(self) -> int:
        """The full scales the host wrote, as written; non-positive ones are refused."""
        words = self._memory.read_signed_block(layout.FULL_SCALE, 6)
        if min(words) <= 0:
            return -1
        new_fs = decode_full_scale(words)
        ratio = self._fs / new_fs
        self._offsets *= ratio
        self._offset_sets *= ratio
        self._filters *= ratio
        self._decoupled *= ratio
        self._fs = new_fs
        return 0
