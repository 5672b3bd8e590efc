"""``sim-daq``: a simulated A/D + D/A + encoder-counter card wired to the joint-space plant.

Force sensor: the JR3's analog outputs (+-10 V for +- full scale, after the sensor's own noise and
filter lag, clipped at +-10 V) digitised by an A/D converter with ``adc_bits`` of resolution over
+-``adc_range_v`` and its own input noise. Counts become N and N m with the sensor's full scales.

Actuator: motor velocity setpoints go out through a D/A converter (+-``dac_range_v`` for
+-``dac_full_scale_rad_s``, quantised, saturated at the range) to the servo amplifiers, which are
the plant's servo model. Motor positions come back from ``counter_bits``-wide encoder counters
(preset to the absolute position when the driver opens, as after homing) which the driver unwraps;
velocities are counter differences over one period.

Where time advances: the plant steps exactly one period per cycle, in ``write()`` right after the
new setpoint reaches the D/A (like the SYNC of the CAN backend), or, in a cycle without a write, at
the start of the next ``read()``. The card holds its output for the setpoint's time to live and then
outputs zero; the clock of both drivers is the simulated time. Call ``actuator.read()`` before
``force_sensor.read()`` in a cycle so that both see the same step.

Fault hooks (for the fault schedule): stuck channel, noise burst, dropped sample, non-finite values
on the sensor; amplifier fault and encoder glitch on the actuator. An amplifier fault behaves like
a CiA 402 drive's: it latches, a fault reset (``reset_faults``, or ``enable``) is refused while its
cause lasts and clears it after.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from irb6_hil.drivers.base import (
    Actuator,
    ActuatorFault,
    FloatArray,
    ForceSample,
    ForceSensor,
    IntArray,
    MotorState,
    SensorStatus,
)
from irb6_hil.drivers.faults import force_axes
from irb6_hil.drivers.registry import Backend, DriverContext
from irb6_hil.drivers.simulation import World
from irb6_hil.errors import DriverIOError
from irb6_hil.sim.in_process import in_process

if TYPE_CHECKING:
    from irb6_hil.sim.settings import SimSettings

_TARE_CONVERSIONS = 8
_FEEDBACK_MISSING_CYCLES = 3  # cycles without a counter reading before FEEDBACK_MISSING
_DROPPED = "A/D sample dropped"
_SATURATED = "A/D channel at the end of its range"
_NONFINITE = "non-finite value injected"


class AnalogSensorOutputs:
    """The sensor's analog outputs in volts, updated after every plant step (a world listener)."""

    def __init__(self, config: SimSettings, period_s: float) -> None:
        drivers = config.drivers
        self._full_scale = np.asarray(drivers.sensor.full_scale, dtype=np.float64)
        self._volts_fs = drivers.sim_daq.sensor_volts_full_scale
        cutoff = config.plant.sensor.lag_cutoff_hz
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * period_s)
        noise = drivers.sim
        self._noise = np.array([noise.force_noise_std_n] * 3 + [noise.moment_noise_std_nm] * 3)
        self._rng = np.random.default_rng(noise.seed)
        self._state: FloatArray | None = None
        self.volts = np.zeros(6)

    def __call__(self, world: World) -> None:
        true = np.asarray(world.plant.contact_wrench_sensor(), dtype=np.float64)
        noisy = true + self._rng.normal(0.0, 1.0, 6) * self._noise
        if self._state is None:
            self._state = noisy
        else:
            self._state = self._state + self._alpha * (noisy - self._state)
        volts = self._state / self._full_scale * self._volts_fs
        self.volts = np.clip(volts, -self._volts_fs, self._volts_fs)


class SimDaqForceSensor(ForceSensor):
    """The JR3 read through its analog outputs and the card's A/D converter."""

    backend = "sim-daq"

    def __init__(self, config: SimSettings, world: World) -> None:
        super().__init__(config.drivers.sensor, world.clock_ns)
        daq = config.drivers.sim_daq
        self._config = config
        self._world = world
        self._lsb_v = 2.0 * daq.adc_range_v / 2**daq.adc_bits
        self._count_min, self._count_max = -(2 ** (daq.adc_bits - 1)), 2 ** (daq.adc_bits - 1) - 1
        self._adc_noise_v = daq.adc_noise_v
        self._units_per_count = self._lsb_v * self._full_scale / daq.sensor_volts_full_scale
        self._volts_per_newton = daq.sensor_volts_full_scale / float(self._full_scale[:3].max())
        self._volts_fs = daq.sensor_volts_full_scale
        self._rng = np.random.default_rng(config.drivers.sim.seed + 1)
        self._offset = np.zeros(6)
        self._outputs: AnalogSensorOutputs | None = None
        self._stuck: dict[int, int] = {}
        self._burst_std_v = 0.0
        self._burst_left = 0
        self._drop_left = 0
        self._nonfinite_left = 0
        self._extra_noise_v = np.zeros(6)  # windowed noise bursts, per channel
        self._nan_axes: list[int] = []

    def _open(self) -> None:
        self._outputs = AnalogSensorOutputs(self._config, self._world.period_s)
        self._world.add_listener(self._outputs)

    def _close(self) -> None:
        if self._outputs is not None:
            self._world.remove_listener(self._outputs)
            self._outputs = None

    @property
    def conversion(self) -> tuple[FloatArray, FloatArray]:
        """``(scale, offset)``: the wrench is ``counts_to_wrench(raw, scale, offset)`` (the recorder
        logs the counts and recomputes the floats; the signs are +-1, so folding them into the
        scale gives the same bits as ``raw * units_per_count * signs``)."""
        return self._units_per_count * self._signs, self._offset

    def _convert(self) -> IntArray:
        """One conversion of all six channels."""
        assert self._outputs is not None
        burst = 0.0
        if self._burst_left > 0:
            self._burst_left -= 1
            burst = self._burst_std_v
        std = np.sqrt(self._adc_noise_v**2 + burst**2 + self._extra_noise_v**2)
        volts = self._outputs.volts + self._rng.normal(0.0, 1.0, 6) * std
        counts = np.clip(np.rint(volts / self._lsb_v), self._count_min, self._count_max)
        raw: IntArray = counts.astype(np.int64)
        for axis, value in self._stuck.items():
            raw[axis] = value
        return raw

    def _read(self) -> ForceSample:
        if self._drop_left > 0:
            self._drop_left -= 1
            return self._failed_sample(SensorStatus.DROPPED, _DROPPED)
        raw = self._convert()
        wrench = raw * self._units_per_count * self._signs - self._offset
        status, reason = SensorStatus.OK, ""
        if ((raw <= self._count_min) | (raw >= self._count_max)).any():
            status, reason = SensorStatus.SATURATED, _SATURATED
        if self._nonfinite_left > 0:
            self._nonfinite_left -= 1
            wrench[:] = np.nan
            reason = reason or _NONFINITE
        elif self._nan_axes:
            wrench[self._nan_axes] = np.nan
            reason = reason or _NONFINITE
        return ForceSample(wrench, raw, self._clock(), True, status, reason)

    def _tare(self) -> None:
        mean = np.mean([self._convert() for _ in range(_TARE_CONVERSIONS)], axis=0)
        self._offset = mean * self._units_per_count * self._signs

    # Fault hooks.
    def inject_stuck_channel(self, axis: int) -> None:
        """Freeze A/D channel ``axis`` (0-5) at its current value until ``clear_faults``."""
        self._stuck[axis] = int(self._convert()[axis])

    def inject_noise_burst(self, std_n: float, samples: int) -> None:
        """Add noise of ``std_n`` (in newtons on the largest force channel) to the next reads."""
        self._burst_std_v = std_n * self._volts_per_newton
        self._burst_left = samples

    def drop_next_sample(self, samples: int = 1) -> None:
        """The next ``samples`` conversions do not complete (DROPPED, previous values repeated)."""
        self._drop_left = samples

    def inject_nonfinite(self, samples: int = 1) -> None:
        """The next ``samples`` wrenches are NaN (a software fault downstream of the A/D)."""
        self._nonfinite_left = samples

    def clear_faults(self) -> None:
        """Remove every injected sensor fault."""
        self._stuck.clear()
        self._burst_left = self._drop_left = self._nonfinite_left = 0
        self._extra_noise_v[:] = 0.0
        self._nan_axes = []

    fault_kinds = frozenset(
        {"freeze_force", "nan_force", "force_noise_burst", "drop_sensor_sample"}
    )

    def inject(self, kind: str, axis: int | None, value: float | None, on: bool) -> bool:
        """Start (``on``) or end a scheduled fault (irb6_hil.sim.faults kinds); False if unknown."""
        axes = force_axes(axis)
        if kind == "freeze_force":
            current = self._convert()
            for channel in axes:
                if on:
                    self._stuck[channel] = int(current[channel])
                else:
                    self._stuck.pop(channel, None)
        elif kind == "nan_force":
            kept = [channel for channel in self._nan_axes if channel not in axes]
            self._nan_axes = sorted(kept + list(axes)) if on else kept
        elif kind == "force_noise_burst":
            for channel in axes:
                volts_per_unit = self._volts_fs / self._full_scale[channel]
                self._extra_noise_v[channel] = (value or 0.0) * volts_per_unit if on else 0.0
        elif kind == "drop_sensor_sample":
            if on:
                self.drop_next_sample(int(value or 1))
        else:
            return False
        return True


class SimDaqActuator(Actuator):
    """Velocity setpoints through the card's D/A; positions from its encoder counters."""

    backend = "sim-daq"

    def __init__(self, config: SimSettings, world: World) -> None:
        n_axes = len(np.asarray(world.plant.motor_position_rad))
        super().__init__(n_axes, world.clock_ns)
        daq = config.drivers.sim_daq
        self._world = world
        self._range_v = daq.dac_range_v
        self._lsb_v = 2.0 * daq.dac_range_v / 2**daq.dac_bits
        self._rad_s_per_volt = daq.dac_full_scale_rad_s / daq.dac_range_v
        self._counts_per_rad = config.robot.motors.encoder_counts_per_rev / (2.0 * math.pi)
        self._modulus = 2**daq.counter_bits
        self._output = np.zeros(n_axes)  # what the D/A holds, rad/s
        self._output_deadline_ns: int | None = None
        self._wrote = False
        self._first_read = True
        self._counter_last = np.zeros(n_axes, dtype=np.int64)
        self._position_counts = np.zeros(n_axes, dtype=np.int64)
        self._glitch = np.zeros(n_axes, dtype=np.int64)
        self._amplifier_fault: dict[int, str] = {}  # latched in the amplifier until fault reset
        self._amplifier_cause: dict[int, str] = {}  # the condition behind it, while it lasts
        self._feedback_dropped: set[int] = set()
        self._missing = np.zeros(n_axes, dtype=np.int64)
        self.dac_saturations = 0

    def _absolute_counts(self) -> IntArray:
        position = np.asarray(self._world.plant.motor_position_rad, dtype=np.float64)
        return np.floor(position * self._counts_per_rad).astype(np.int64) + self._glitch

    def _open(self) -> None:
        self._world.claim("sim-daq actuator")
        # Homing: the counters are preset to the absolute position.
        self._position_counts = self._absolute_counts()
        self._counter_last = self._position_counts % self._modulus

    def _close(self) -> None:
        self._world.release("sim-daq actuator")

    def commanded_rad_s(self) -> FloatArray:
        """What the amplifiers receive in the next step (zero after the time to live, on faults)."""
        if self._output_deadline_ns is None or self._clock() >= self._output_deadline_ns:
            command = np.zeros(self.n_axes)
        else:
            command = self._output.copy()
        for axis in self._amplifier_fault:
            command[axis] = 0.0
        return command

    def _step(self) -> None:
        self._world.step(self.commanded_rad_s())

    def _write(self, setpoints_rad_s: FloatArray, deadline_ns: int) -> None:
        volts = setpoints_rad_s / self._rad_s_per_volt
        if (np.abs(volts) > self._range_v).any():
            self.dac_saturations += 1
        volts = np.clip(volts, -self._range_v, self._range_v)
        self._output = np.rint(volts / self._lsb_v) * self._lsb_v * self._rad_s_per_volt
        self._output_deadline_ns = deadline_ns
        self._step()
        self._wrote = True

    def _read(self) -> MotorState:
        if not self._first_read and not self._wrote:
            self._step()
        stepped = not self._first_read
        self._first_read = self._wrote = False
        counter = self._absolute_counts() % self._modulus
        for axis in self._feedback_dropped:  # no new count from these axes this cycle
            counter[axis] = self._counter_last[axis]
        half = self._modulus // 2
        delta = (counter - self._counter_last + half) % self._modulus - half
        self._counter_last = counter
        self._position_counts = self._position_counts + delta
        position = self._position_counts / self._counts_per_rad
        if stepped:
            velocity = delta / self._counts_per_rad / self._world.period_s
        else:
            velocity = np.zeros(self.n_axes)
        if self._amplifier_fault and not self._faults & ActuatorFault.DRIVE_FAULT:
            axis, reason = next(iter(self._amplifier_fault.items()))
            self.set_fault(ActuatorFault.DRIVE_FAULT, f"axis {axis + 1}: {reason}")
        fresh = not self._feedback_dropped
        if self._feedback_dropped or self._missing.any():
            self._count_missing()
        return MotorState(position, velocity, self._clock(), fresh, False, False, "")

    def _count_missing(self) -> None:
        for axis in range(self.n_axes):
            self._missing[axis] = self._missing[axis] + 1 if axis in self._feedback_dropped else 0
            if self._missing[axis] == _FEEDBACK_MISSING_CYCLES:
                self.set_fault(
                    ActuatorFault.FEEDBACK_MISSING,
                    f"axis {axis + 1}: no encoder feedback for {_FEEDBACK_MISSING_CYCLES} cycles",
                )

    def _expire(self) -> None:
        self._output = np.zeros(self.n_axes)

    def _reset_faults(self) -> None:
        """The amplifiers' fault reset: refused while a cause lasts, else the latch clears."""
        if self._amplifier_cause:
            axes = ", ".join(str(axis + 1) for axis in sorted(self._amplifier_cause))
            raise DriverIOError(f"sim-daq: amplifier fault persists on axis {axes}")
        self._amplifier_fault.clear()

    def _enable(self) -> None:
        self._reset_faults()  # like a CiA 402 drive: fault reset first, then enable

    def _disable(self) -> None:
        self._output = np.zeros(self.n_axes)

    def _quick_stop(self) -> None:
        self._output = np.zeros(self.n_axes)

    # Fault hooks.
    def inject_drive_fault(self, axis: int, reason: str = "amplifier fault") -> None:
        """The amplifier of ``axis`` (0-based) reports a fault and stops driving its motor; the
        fault stays latched until a fault reset after ``clear_drive_fault``."""
        self._amplifier_cause[axis] = reason
        self._amplifier_fault[axis] = reason

    def clear_drive_fault(self, axis: int | None = None) -> None:
        """The cause of ``axis``'s amplifier fault (every axis when None) is gone: a fault reset
        (``reset_faults``, ``enable``) now clears the latched fault."""
        if axis is None:
            self._amplifier_cause.clear()
        else:
            self._amplifier_cause.pop(axis, None)

    def inject_encoder_glitch(self, axis: int, counts: int) -> None:
        """The counter of ``axis`` gains ``counts`` spurious counts (a lasting position error)."""
        self._glitch[axis] += counts

    fault_kinds = frozenset({"drive_fault", "encoder_glitch", "drop_tpdo"})

    def inject(self, kind: str, axis: int | None, value: float | None, on: bool) -> bool:
        """Start (``on``) or end a scheduled fault (irb6_hil.sim.faults kinds); False if unknown."""
        axes = range(self.n_axes) if axis is None else (axis,)
        for index in axes:
            if kind == "drive_fault":
                if on:
                    self.inject_drive_fault(index, "amplifier fault (scheduled)")
                else:
                    self.clear_drive_fault(index)
            elif kind == "encoder_glitch" and on:
                self.inject_encoder_glitch(index, int(value or 0))
            elif kind == "drop_tpdo":
                if on:
                    self._feedback_dropped.add(index)
                else:
                    self._feedback_dropped.discard(index)
            elif kind not in self.fault_kinds:
                return False
        return True


class SimDaqBackend(Backend):
    """Registry entry ``sim-daq``: both roles on the shared simulated world."""

    name = "sim-daq"

    @classmethod
    def force_sensor(cls, context: DriverContext) -> ForceSensor:
        """The A/D side of the card."""
        return SimDaqForceSensor(in_process(context, cls.name).config, context.world())

    @classmethod
    def actuator(cls, context: DriverContext) -> Actuator:
        """The D/A and counter side of the card; it steps the world."""
        return SimDaqActuator(in_process(context, cls.name).config, context.world())
