"""Fault injection composed around the drivers (irb6_hil.sim.fault_drivers), outside the cycle."""

from __future__ import annotations

from pathlib import Path

import pytest

from irb6_hil.composition import load_config
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.cycle_api import SlotInfo
from irb6_hil.runtime.cycle_factory import offline_cycle
from irb6_hil.sim.fault_drivers import FaultInjectingDrivers, wall_timeline, with_faults
from irb6_hil.sim.faults import FaultSchedule, parse_fault_spec, parse_fault_specs

PERIOD_S = 1 / 120


def _offset(drivers: Drivers | None) -> float:
    assert drivers is not None and drivers.world is not None
    return float(drivers.world.plant.environment.offset_m)  # type: ignore[attr-defined]


def test_each_read_first_brings_the_plant_and_the_loop_to_the_schedule(
    config_dir: Path, tmp_path: Path
) -> None:
    """A read at time t applies what the schedule holds at t before the devices are read: the
    surface steps from its start on, and a stall starting in [previous read, t) is handed to the
    stall callable once, in seconds."""
    config = load_config(config_dir / "sim.yaml", [f"record.directory={tmp_path}"])
    times = iter([0.02, 0.04, 0.06, 0.08])
    now = [0.0]

    def elapsed_s() -> float:
        now[0] = next(times)
        return now[0]

    stalls: list[tuple[float, float]] = []
    schedule = parse_fault_specs("0.05:surface_step=0.004,0.03:stall_cycle=30")
    drivers = FaultInjectingDrivers(
        open_drivers(config), schedule, elapsed_s, lambda s: stalls.append((now[0], s))
    )
    try:
        offsets = []
        for _ in range(4):
            motors, sample = drivers.read()
            assert motors.position_rad.shape == (5,) and sample.wrench.shape == (6,)
            offsets.append(_offset(drivers))
        assert offsets == [0.0, 0.0, 0.004, 0.004]
        assert stalls == [(0.04, pytest.approx(0.030))]
        assert drivers.unsupported == ()
    finally:
        drivers.close()


def test_the_wall_time_line_starts_at_one_period_and_follows_the_clock() -> None:
    """On the daemon the schedule's time is the nominal period at the first read (the first
    cycle), then the monotonic time since, so a stall moves the schedule on as it moves the log."""
    clock = iter([5_000_000_000, 5_008_000_000, 5_050_000_000])
    elapsed = wall_timeline(PERIOD_S, lambda: next(clock))
    assert elapsed() == PERIOD_S
    assert elapsed() == pytest.approx(PERIOD_S + 0.008)
    assert elapsed() == pytest.approx(PERIOD_S + 0.050)


def test_an_empty_schedule_leaves_the_drivers_as_they_are() -> None:
    """No faults scheduled: the factory is the one given, no wrapper in the data path."""
    assert with_faults(open_drivers, FaultSchedule(), lambda: 0.0, lambda _s: None) is open_drivers


def test_the_cycle_injects_only_what_its_drivers_inject(config_dir: Path, tmp_path: Path) -> None:
    """The cycle never reads the configuration's faults itself: built on plain drivers the
    surface stays put; built by offline_cycle, which composes the fault-injecting drivers, the
    same scheduled step reaches the plant at its time."""
    config = load_config(config_dir / "sim.yaml", [f"record.directory={tmp_path}"])
    config = config.model_copy(update={"faults": (parse_fault_spec("0.05:surface_step=0.004"),)})
    plain = DataPathCycle(config)
    plain.open()
    try:
        for index in range(12):
            deadline = index * round(PERIOD_S * 1e9)
            plain.step(SlotInfo(index, deadline, deadline, PERIOD_S, 0, False))
        assert _offset(plain.drivers) == 0.0
    finally:
        plain.close()
    cycle, stepper = offline_cycle(config)
    cycle.open()
    try:
        assert isinstance(cycle.drivers, FaultInjectingDrivers)
        seen = []
        for _ in range(12):
            stepper.step()
            seen.append((stepper.clock.elapsed_s >= 0.05, _offset(cycle.drivers)))
        assert seen == [(due, 0.004 if due else 0.0) for due, _ in seen]
        assert seen[0] == (False, 0.0) and seen[-1] == (True, 0.004)
    finally:
        cycle.close()
