"""Drives as vendors ship them, against the strict peer in this process: what the CAN backend
must tolerate or refuse. A test still marked expected-to-fail asserts behaviour the backend is
asked for and does not have yet."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from irb6_hil.drivers.can.actuator import CanActuator
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.errors import DriverInitError
from irb6_hil.sim.strict_drive import StrictOptions
from irb6_hil.sim.strict_peer import StrictBusPeer
from irb6_hil.sim.world import SimWorld
from tests.drivers.conftest import can_settings
from tests.drivers.fakes import FakePlant, config_with, fake_plant_factory

V = np.array([0.0, 2.0, 0.0, 0.0, 0.0])


class Bench:
    """A strict peer with ``options`` and the CAN backend's config for it."""

    def __init__(self, options: StrictOptions, **peer: Any) -> None:
        self.settings = can_settings(in_process_peer=False)
        self.config = config_with({"force_sensor": "can", "actuator": "can", "can": self.settings})
        world = SimWorld(FakePlant(1 / 120), 1 / 120)
        self.peer = StrictBusPeer(self.config, world, options=options, **peer).open()

    def open(self, **can_overrides: Any) -> Drivers:
        settings = {**self.settings, **can_overrides}
        config = config_with({"force_sensor": "can", "actuator": "can", "can": settings})
        return open_drivers(config, plant_factory=fake_plant_factory)

    def close(self) -> None:
        self.peer.close()


@pytest.fixture
def bench(request: pytest.FixtureRequest) -> Iterator[Bench]:
    options, peer = request.param
    made = Bench(options, **peer)
    yield made
    made.close()


def _run(drivers: Drivers, cycles: int) -> None:
    drivers.actuator.enable()
    for _ in range(cycles):
        drivers.actuator.read()
        drivers.force_sensor.read()
        drivers.actuator.write(V, 0.03)


@pytest.mark.parametrize("bench", [(StrictOptions(mode_display_delay_s=0.05), {})], indirect=True)
def test_mode_display_that_follows_late(bench: Bench) -> None:
    """CiA 402 6.2.2: the mode display may follow 0x6060 a little later; start-up waits for it."""
    with bench.open() as drivers:
        _run(drivers, 5)
        assert not drivers.actuator.status.faults, drivers.actuator.status.reason


@pytest.mark.parametrize("bench", [(StrictOptions(velocity_unit="rpm"), {})], indirect=True)
def test_drive_in_rpm_is_refused_naming_both_units(bench: Bench) -> None:
    """CiA 402 6.3: a drive in rpm with the config in counts/s: start-up refuses, naming both."""
    with pytest.raises(DriverInitError, match=r"(?i)rpm.*count|count.*rpm"):
        bench.open().close()


@pytest.mark.parametrize("bench", [(StrictOptions(), {"other_node": 0x20})], indirect=True)
def test_another_node_on_the_bus_is_tolerated(bench: Bench) -> None:
    """Another device's heartbeat and TPDO on the bus are counted, not a fault."""
    with bench.open() as drivers:
        _run(drivers, 24)
        assert not drivers.actuator.status.faults, drivers.actuator.status.reason
        actuator = drivers.actuator
        assert isinstance(actuator, CanActuator)
        counts = actuator.unknown_frames()
        assert counts.get(0x1A0, 0) >= 24 and counts.get(0x720, 0) >= 1, counts


@pytest.mark.parametrize("bench", [(StrictOptions(extra_tpdo=True), {})], indirect=True)
@pytest.mark.parametrize("pdo_setup", ["configure", "verify"])
def test_another_enabled_tpdo_is_disabled(bench: Bench, pdo_setup: str) -> None:
    """CiA 301 7.5.2.35 (PDO COB-ID bit 31 = not valid): a TPDO the drive ships enabled and this
    backend does not map (TPDO3, 0x380 + id) is marked not valid at start-up, whether the backend
    writes the mapping or only checks it; the task runs to the end."""
    with bench.open(pdo_setup=pdo_setup) as drivers:
        _run(drivers, 24)
        assert not drivers.actuator.status.faults, drivers.actuator.status.reason
        actuator = drivers.actuator
        assert isinstance(actuator, CanActuator)
        assert 0x381 not in actuator.unknown_frames()
    for drive in bench.peer.strict_drives:
        assert drive.od_value(0x1802, 1) == 0x8000_0380 + drive.node.id


@pytest.mark.parametrize("bench", [(StrictOptions(extra_tpdo=True), {})], indirect=True)
def test_another_enabled_tpdo_left_alone_is_counted(bench: Bench) -> None:
    """With ``other_pdos: leave`` the drive's extra TPDO keeps coming: its frames are counted and
    the task runs to the end."""
    with bench.open(pdo_setup="verify", other_pdos="leave") as drivers:
        _run(drivers, 24)
        assert not drivers.actuator.status.faults, drivers.actuator.status.reason
        actuator = drivers.actuator
        assert isinstance(actuator, CanActuator)
        assert actuator.unknown_frames().get(0x381, 0) >= 24


@pytest.mark.parametrize("bench", [(StrictOptions(), {})], indirect=True)
def test_emcy_warning_keeps_running(bench: Bench) -> None:
    """CiA 301 7.2.7: an EMCY with an empty error register and statusword bit 7 is a warning."""
    with bench.open() as drivers:
        _run(drivers, 3)
        bench.peer.warn(1, 0x4210)
        _run(drivers, 3)
        assert not drivers.actuator.status.faults, drivers.actuator.status.reason
