"""The simulated A/D + D/A + encoder card: resolution, saturation, counters, faults, determinism."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from irb6_hil.drivers import SensorStatus
from irb6_hil.drivers.registry import Drivers
from irb6_hil.sim.sim_daq import SimDaqActuator, SimDaqForceSensor
from tests.drivers.conftest import open_backend
from tests.drivers.fakes import FakePlant

QUIET = {"force_noise_std_n": 0.0, "moment_noise_std_nm": 0.0, "seed": 3}


def open_daq(**sim_daq: Any) -> Drivers:
    """sim-daq for both roles, quiet sensor, with these card settings."""
    section = {
        "force_sensor": "sim-daq",
        "actuator": "sim-daq",
        "sim": QUIET,
        "sim_daq": {"adc_noise_v": 0.0, **sim_daq},
    }
    return open_backend("sim-daq", section)


@pytest.fixture
def daq() -> Iterator[Drivers]:
    """A quiet 16-bit card."""
    drivers = open_daq()
    yield drivers
    drivers.close()


def parts(drivers: Drivers) -> tuple[SimDaqForceSensor, SimDaqActuator, FakePlant]:
    sensor, actuator, world = drivers.force_sensor, drivers.actuator, drivers.world
    assert isinstance(sensor, SimDaqForceSensor) and isinstance(actuator, SimDaqActuator)
    assert world is not None and isinstance(world.plant, FakePlant)
    return sensor, actuator, world.plant


@pytest.mark.parametrize("bits", [12, 16])
def test_adc_resolution(bits: int) -> None:
    """Readings are whole A/D counts: +-10 V over 2^bits counts, scaled by FS / 10 V."""
    drivers = open_daq(adc_bits=bits)
    try:
        sensor, actuator, plant = parts(drivers)
        plant.extra_wrench[2] = 33.3
        for _ in range(60):
            actuator.read()
        sample = sensor.read()
        lsb_n = 20.0 / 2**bits * 200.0 / 10.0
        assert sample.wrench[2] / lsb_n == pytest.approx(round(sample.wrench[2] / lsb_n), abs=1e-6)
        assert sample.wrench[2] == pytest.approx(33.3, abs=lsb_n)
    finally:
        drivers.close()


def test_analog_output_saturates_at_full_scale(daq: Drivers) -> None:
    """Beyond full scale the JR3's analog output clips at 10 V: the A/D reports SATURATED."""
    sensor, actuator, plant = parts(daq)
    plant.extra_wrench[0] = 130.0
    for _ in range(30):
        actuator.read()
    sample = sensor.read()
    assert sample.status & SensorStatus.SATURATED
    assert sample.wrench[0] == pytest.approx(100.0, abs=0.01)


def test_dac_saturates_and_quantises(daq: Drivers) -> None:
    """Setpoints beyond the D/A range are clipped (and counted); others are 16-bit quantised."""
    _, actuator, plant = parts(daq)
    actuator.enable()
    actuator.read()
    actuator.write(np.array([500.0, 1.234567, 0.0, 0.0, -500.0]), 0.05)
    command = plant.commands[-1]
    assert command[0] == pytest.approx(330.0, abs=0.01) and command[4] == pytest.approx(-330.0)
    lsb = 20.0 / 2**16 * 33.0
    assert command[1] == pytest.approx(1.234567, abs=lsb / 2)
    assert command[1] / lsb == pytest.approx(round(command[1] / lsb))
    assert actuator.dac_saturations == 1


def test_encoder_counter_wraps_and_is_unwrapped() -> None:
    """A 16-bit counter wraps several times in a long fast move; the position stays continuous."""
    drivers = open_daq(counter_bits=16)
    try:
        _, actuator, plant = parts(drivers)
        actuator.enable()
        for _ in range(240):
            state = actuator.read()
            actuator.write(np.array([0.0, 0.0, 300.0, 0.0, 0.0]), 0.05)
        state = actuator.read()
        assert plant.motor_position_rad[2] * 4000 / (2 * np.pi) > 5 * 2**16
        np.testing.assert_allclose(state.position_rad, plant.motor_position_rad, atol=2e-3)
    finally:
        drivers.close()


def test_encoder_glitch_offsets_the_position(daq: Drivers) -> None:
    """An encoder glitch adds counts that stay in the position."""
    _, actuator, _ = parts(daq)
    before = actuator.read().position_rad[1]
    actuator.inject_encoder_glitch(1, 400)
    after = actuator.read().position_rad[1]
    assert after - before == pytest.approx(400 * 2 * np.pi / 4000, abs=2e-3)


def test_one_world_step_per_cycle(daq: Drivers) -> None:
    """The plant advances exactly one period per cycle, with or without a write in the cycle."""
    _, actuator, _ = parts(daq)
    world = daq.world
    assert world is not None
    actuator.enable()
    actuator.read()
    start = world.steps
    for cycle in range(10):
        actuator.read()
        if cycle % 3:
            actuator.write(np.zeros(5), 0.05)
    actuator.read()
    assert world.steps - start == 11  # one step between each pair of consecutive reads


def test_sensor_fault_hooks(daq: Drivers) -> None:
    """Dropped samples, non-finite values, stuck channels and noise bursts reach the samples."""
    sensor, actuator, plant = parts(daq)
    actuator.read()
    good = sensor.read()
    sensor.drop_next_sample()
    dropped = sensor.read()
    assert dropped.status == SensorStatus.DROPPED and not dropped.fresh
    np.testing.assert_array_equal(dropped.wrench, good.wrench)
    sensor.inject_nonfinite()
    assert sensor.read().status & SensorStatus.NONFINITE
    sensor.inject_stuck_channel(2)
    plant.extra_wrench[2] = 20.0
    for _ in range(10):
        actuator.read()
        assert sensor.read().raw[2] == good.raw[2]
    sensor.clear_faults()
    sensor.inject_noise_burst(10.0, 40)
    noisy = [sensor.read().wrench[0] for _ in range(40)]
    assert np.std(noisy) > 4.0
    assert np.std([sensor.read().wrench[0] for _ in range(40)]) < 0.1


def test_seeded_runs_are_identical() -> None:
    """Two runs with the same seeds give the same samples, bit for bit."""
    runs = []
    for _ in range(2):
        drivers = open_backend("sim-daq")
        try:
            samples = []
            for _ in range(50):
                drivers.actuator.read()
                samples.append(drivers.force_sensor.read().raw.copy())
            runs.append(np.array(samples))
        finally:
            drivers.close()
    np.testing.assert_array_equal(runs[0], runs[1])
