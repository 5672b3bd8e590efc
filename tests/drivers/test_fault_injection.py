"""A fault schedule (irb6_hil.sim.faults) driven into every simulated backend by FaultInjector."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from irb6_hil.drivers import ActuatorFault, SensorStatus
from irb6_hil.drivers.registry import Drivers
from irb6_hil.sim.fault_drivers import FaultInjector
from irb6_hil.sim.faults import parse_fault_specs
from tests.drivers.conftest import BACKENDS, open_backend
from tests.drivers.fakes import FakePlant

PERIOD = 1 / 120
SENSOR_SCHEDULE = [
    "0.10+0.20:freeze_force:z",
    "0.40+0.20:force_noise_burst:x=20",
    "0.70:drop_sensor_sample=2",
    "0.80+0.10:nan_force:y",
]
DRIVE_SCHEDULE = ["0.20:encoder_glitch:2=400", "0.40+0.10:drop_tpdo:3", "0.90:drive_fault:5"]


@dataclass
class Run:
    """What one scheduled run recorded, per cycle."""

    time_s: list[float] = field(default_factory=list)
    raw: list[np.ndarray] = field(default_factory=list)
    wrench: list[np.ndarray] = field(default_factory=list)
    sensor_status: list[SensorStatus] = field(default_factory=list)
    sensor_fresh: list[bool] = field(default_factory=list)
    position: list[np.ndarray] = field(default_factory=list)
    motor_fresh: list[bool] = field(default_factory=list)
    faults: list[ActuatorFault] = field(default_factory=list)

    def window(self, start_s: float, end_s: float) -> list[int]:
        return [i for i, t in enumerate(self.time_s) if start_s <= t < end_s]


def run_schedule(
    drivers: Drivers, specs: list[str], cycles: int = 132, first_cycle: int = 0
) -> tuple[Run, FaultInjector]:
    """Cycle the drivers with the injector applied at the start of every cycle (the first at
    ``first_cycle`` periods: the daemon's first cycle reads at one period)."""
    injector = FaultInjector(drivers, parse_fault_specs(specs))
    world = drivers.world
    assert world is not None and isinstance(world.plant, FakePlant)
    drivers.actuator.enable()
    run = Run()
    for cycle in range(first_cycle, first_cycle + cycles):
        t_s = cycle * PERIOD
        world.plant.extra_wrench[2] = 10.0 + 20.0 * t_s  # a load that keeps changing
        injector.apply(t_s)
        state = drivers.actuator.read()
        sample = drivers.force_sensor.read()
        drivers.actuator.write(np.zeros(5), 2 * PERIOD)
        run.time_s.append(t_s)
        run.raw.append(sample.raw.copy())
        run.wrench.append(sample.wrench.copy())
        run.sensor_status.append(sample.status)
        run.sensor_fresh.append(sample.fresh)
        run.position.append(state.position_rad.copy())
        run.motor_fresh.append(state.fresh)
        run.faults.append(drivers.actuator.status.faults)
    return run, injector


@pytest.fixture(params=["sim-daq", "jr3-mock", "can"])
def drivers(request: pytest.FixtureRequest) -> Drivers:
    """Each simulated backend in turn (jr3 read on filter 0 so a frozen channel shows at once)."""
    section = BACKENDS[request.param]()
    section["jr3"] = {"filter": 0}
    if "can" in section:
        section["can"]["feedback_timeout_s"] = 0.05  # missing TPDOs cost this much per cycle
    opened = open_backend(request.param, section)
    request.addfinalizer(opened.close)
    return opened


def test_sensor_faults(drivers: Drivers) -> None:
    """Frozen channel, noise burst and dropped samples happen in their windows and end with them;
    NaN on integer counts is reported as unsupported instead of ignored."""
    run, injector = run_schedule(drivers, SENSOR_SCHEDULE)
    frozen = run.window(0.12, 0.30)
    assert len({int(run.raw[i][2]) for i in frozen}) == 1
    after = run.window(0.32, 0.40)
    assert len({int(run.raw[i][2]) for i in after}) > 1
    noisy = [run.wrench[i][0] for i in run.window(0.40, 0.60)]
    quiet = [run.wrench[i][0] for i in run.window(0.62, 0.70)]
    assert np.std(noisy) > 5.0
    assert np.std(quiet) < 1.0
    around = [run.sensor_fresh[i] for i in run.window(0.69, 0.70 + 5.5 * PERIOD)]
    assert "".join("x" if fresh else "." for fresh in around).count("..") == 1
    assert around.count(False) == 2
    nan_window = run.window(0.80, 0.90)
    if "nan_force" in " ".join(injector.unsupported):
        assert drivers.force_sensor.backend in ("jr3-mock", "can")
    else:
        assert all(run.sensor_status[i] & SensorStatus.NONFINITE for i in nan_window)
        assert not run.sensor_status[-1] & SensorStatus.NONFINITE


def test_drive_faults(drivers: Drivers) -> None:
    """An encoder glitch offsets one axis; dropped feedback is not fresh and becomes a fault after
    three cycles; a drive fault latches."""
    run, injector = run_schedule(drivers, DRIVE_SCHEDULE)
    assert injector.unsupported == ()
    before, after = run.window(0.19, 0.20)[-1], run.window(0.21, 0.22)[0]
    jump = run.position[after][1] - run.position[before][1]
    assert jump == pytest.approx(400 * 2 * np.pi / 4000, abs=5e-3)
    stale = run.window(0.40, 0.50)
    assert not any(run.motor_fresh[i] for i in stale)
    assert run.faults[stale[1]] == ActuatorFault.NONE
    assert run.faults[stale[3]] & ActuatorFault.FEEDBACK_MISSING
    assert run.faults[-1] & ActuatorFault.DRIVE_FAULT


def test_heartbeat_loss_on_the_bus_peer() -> None:
    """heartbeat_loss reaches the peer's drives; sim-daq lists it as unsupported."""
    drivers = open_backend("can")
    try:
        run, injector = run_schedule(drivers, ["0.10+1:heartbeat_loss:2"], cycles=120)
        assert injector.unsupported == ()
        assert run.faults[-1] & ActuatorFault.HEARTBEAT_LOST
        assert "node 2" in drivers.actuator.status.reason
    finally:
        drivers.close()
    daq = open_backend("sim-daq")
    try:
        unsupported = FaultInjector(daq, parse_fault_specs(["0.1:heartbeat_loss"])).unsupported
        assert unsupported == ("0.1:heartbeat_loss",)
    finally:
        daq.close()


def test_a_one_shot_at_the_runs_start_fires_once(drivers: Drivers) -> None:
    """A one-shot scheduled at 0 s, before the daemon's first cycle (one period in), fires with
    that cycle, once: the encoder reads offset (a CAN drive's TPDO a cycle later) and never jumps
    again."""
    baseline, _ = run_schedule(drivers, [], cycles=1, first_cycle=1)
    run, injector = run_schedule(drivers, ["0:encoder_glitch:2=400"], cycles=12, first_cycle=1)
    assert injector.unsupported == ()
    jump = run.position[2][1] - baseline.position[0][1]
    assert jump == pytest.approx(400 * 2 * np.pi / 4000, abs=5e-3)
    later = run.position[-1][1] - run.position[2][1]
    assert abs(later) < 5e-3  # once: no second jump
