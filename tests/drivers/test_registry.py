"""The registry, open_drivers, and the base classes' handling of broken backends."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from importlib.metadata import EntryPoint

import numpy as np
import pytest

from irb6_hil.drivers import ActuatorFault, SensorStatus, registry
from irb6_hil.drivers.registry import ENTRY_POINT_GROUP, load_backend, open_drivers
from irb6_hil.errors import DriverError, DriverInitError
from tests.drivers import broken
from tests.drivers.fakes import config_with, fake_plant_factory


@pytest.fixture
def plugin(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Install tests.drivers.broken:BrokenBackend as the entry point ``broken``."""
    entry = EntryPoint("broken", "tests.drivers.broken:BrokenBackend", ENTRY_POINT_GROUP)
    missing = EntryPoint("ghost", "no_such_package.drivers:Ghost", ENTRY_POINT_GROUP)
    shadow = EntryPoint("sim-daq", "tests.drivers.broken:BrokenBackend", ENTRY_POINT_GROUP)
    io = EntryPoint("broken-io", "tests.drivers.broken:IoBackend", ENTRY_POINT_GROUP)

    def entry_points(group: str) -> list[EntryPoint]:
        return [entry, missing, shadow, io] if group == ENTRY_POINT_GROUP else []

    monkeypatch.setattr(registry, "entry_points", entry_points)
    yield
    assert not broken.HELD, f"leaked: {broken.HELD}"


def test_unknown_backend_lists_the_known_ones() -> None:
    """An unknown name is a DriverInitError that lists every known backend."""
    with pytest.raises(DriverInitError) as caught:
        load_backend("canbus")
    message = str(caught.value)
    for name in ("sim-daq", "jr3", "jr3-mock", "can", "socketcan"):
        assert name in message


def test_entry_points_extend_the_table(plugin: None) -> None:
    """Entry points add backends; they cannot replace a built-in name; a broken one fails alone."""
    assert load_backend("broken") is broken.BrokenBackend
    assert load_backend("sim-daq").__name__ == "SimDaqBackend"
    with pytest.raises(DriverInitError, match=r"ghost.*cannot load"):
        load_backend("ghost")
    assert "ghost" in registry.known_backends()


def test_role_a_backend_lacks() -> None:
    """Asking a sensor-only backend for an actuator is a DriverInitError, not an AttributeError."""
    with pytest.raises(DriverInitError, match="no actuator role"):
        open_drivers(config_with({"actuator": "jr3-mock"}), plant_factory=fake_plant_factory)


def test_failed_open_releases_everything(plugin: None) -> None:
    """An actuator failing half way through open: DriverInitError, its resource released."""
    config = config_with({"actuator": "broken", "force_sensor": "sim-daq"})
    with pytest.raises(DriverInitError, match="did not answer"):
        open_drivers(config, plant_factory=fake_plant_factory)
    actuator = broken.FailingOpenActuator()
    with pytest.raises(DriverInitError):
        actuator.open()
    actuator.close()
    actuator.close()
    with pytest.raises(DriverError):
        actuator.open()


def test_sensor_without_a_stepped_world_is_refused(plugin: None) -> None:
    """A simulated sensor whose world nobody steps (no sim actuator) is refused at open."""
    config = config_with({"actuator": "broken-io", "force_sensor": "jr3-mock"})
    with pytest.raises(DriverInitError, match="needs a simulated world"):
        open_drivers(config, plant_factory=fake_plant_factory)


@pytest.mark.parametrize(
    ("mode", "flag"),
    [
        ("nan", SensorStatus.NONFINITE),
        ("decode", SensorStatus.DECODE_ERROR),
        ("io", SensorStatus.IO_ERROR),
    ],
)
def test_sensor_errors_become_status(mode: str, flag: SensorStatus) -> None:
    """A sensor backend's errors and NaNs come back as flagged samples, never as exceptions."""
    sensor = broken.MisbehavingSensor()
    with sensor:
        good = sensor.read()
        sensor.mode = mode
        sample = sensor.read()
    assert good.ok
    assert sample.status & flag and sample.reason
    if mode != "nan":
        assert not sample.fresh
        np.testing.assert_array_equal(sample.wrench, good.wrench)
    assert not broken.HELD


def test_actuator_errors_become_faults() -> None:
    """An actuator backend's I/O errors latch IO_ERROR; read() and write() do not raise."""
    actuator = broken.FailingIoActuator()
    with actuator:
        actuator.enable()
        state = actuator.read()
        actuator.write(np.zeros(5), 0.01)
        status = actuator.status
    assert state.fault and not state.fresh and "feedback lost" in state.reason
    assert status.faults & ActuatorFault.IO_ERROR


def test_registry_imports_backends_lazily() -> None:
    """Importing the registry loads no backend: canopen and python-can stay unimported."""
    code = (
        "import sys, irb6_hil.drivers.registry as r; r.known_backends(); "
        "names = ('can', 'canopen', 'irb6_hil.sim.sim_daq'); "
        "print(sorted(m for m in names if m in sys.modules))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "[]"


def test_real_backends_load_no_sim_code() -> None:
    """The registry and the real backends (jr3, jr3-mock, can, socketcan) load without any module
    of the sim package: the simulation sits above the drivers and is named, never imported, by
    the registry."""
    code = (
        "import sys, irb6_hil.drivers.registry as r\n"
        "for name in ('jr3', 'jr3-mock', 'can', 'socketcan'): r.load_backend(name)\n"
        "print(sorted(m for m in sys.modules if m.startswith('irb6_hil.sim')))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "[]"


def test_a_given_simulation_makes_the_world() -> None:
    """A simulation passed to open_drivers makes the world the simulated backends share, in
    place of the one the registry names."""
    from irb6_hil.sim.in_process import InProcessSimulation

    config = config_with({"actuator": "sim-daq", "force_sensor": "sim-daq"})
    made: list[float] = []

    class Counting(InProcessSimulation):
        def world(self, period_s: float):  # type: ignore[no-untyped-def]
            made.append(period_s)
            return super().world(period_s)

    with open_drivers(config, simulation=Counting(config, fake_plant_factory)) as drivers:
        assert drivers.world is not None and drivers.world.stepper == "sim-daq actuator"
    assert made == [1.0 / config.runtime.rate_hz]


def test_sim_daq_refuses_a_foreign_simulation() -> None:
    """sim-daq reads the plant's sensor model from the in-process simulation; any other
    simulation is refused at open with an error naming the backend and what it got."""

    class Foreign:
        def world(self, period_s: float) -> object:
            raise AssertionError("not reached")

        def open_bus_peer(self, world: object, interface: str, channel: str) -> object:
            raise AssertionError("not reached")

    config = config_with({"actuator": "sim-daq", "force_sensor": "sim-daq"})
    with pytest.raises(
        DriverInitError, match=r"'sim-daq' needs the in-process simulation.*Foreign"
    ):
        open_drivers(config, simulation=Foreign())  # type: ignore[arg-type]
