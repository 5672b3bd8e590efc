"""An honest reset: refused, naming the node, while a drive is silent, sends no TPDOs
or is not operational; a drive that rebooted is configured again by the reset."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from irb6_hil.drivers import ActuatorFault
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.errors import DriverIOError
from irb6_hil.sim.strict_peer import StrictBusPeer
from irb6_hil.sim.world import SimWorld
from tests.drivers.conftest import can_settings
from tests.drivers.fakes import FakePlant, config_with, fake_plant_factory

V = np.array([0.0, 2.0, 0.0, 0.0, 0.0])


class Rig:
    """The CAN backend, enabled, against the strict peer in this process (lock-step)."""

    def __init__(self) -> None:
        settings = can_settings(in_process_peer=False, feedback_timeout_s=0.3)
        config = config_with({"force_sensor": "can", "actuator": "can", "can": settings})
        self.peer = StrictBusPeer(config, SimWorld(FakePlant(1 / 120), 1 / 120)).open()
        self.drivers: Drivers = open_drivers(config, plant_factory=fake_plant_factory)
        self.drivers.actuator.enable()

    def cycles(self, count: int) -> None:
        for _ in range(count):
            self.drivers.actuator.read()
            self.drivers.force_sensor.read()
            self.drivers.actuator.write(V, 0.03)

    def close(self) -> None:
        self.drivers.close()
        self.peer.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    made = Rig()
    yield made
    made.close()


def _faults(rig: Rig) -> Any:
    return rig.drivers.actuator.status.faults


def test_reset_refused_while_a_heartbeat_is_missing(rig: Rig) -> None:
    """Heartbeat loss latches; reset_faults refuses while it lasts, naming the node, and
    succeeds once the heartbeat is back."""
    rig.peer.set_heartbeat(1, False)
    rig.cycles(60)
    assert _faults(rig) & ActuatorFault.HEARTBEAT_LOST
    with pytest.raises(DriverIOError, match="node 2 no heartbeat"):
        rig.drivers.actuator.reset_faults()
    assert _faults(rig)  # still latched
    rig.peer.set_heartbeat(1, True)
    rig.cycles(13)  # the drive's next heartbeat (every 100 ms of simulated time)
    rig.drivers.actuator.reset_faults()
    assert not _faults(rig)


def test_reset_refused_while_tpdos_are_missing(rig: Rig) -> None:
    """TPDOs missing: refused naming the node; accepted once they come again."""
    rig.peer.drop_tpdos(3, 10**9)
    rig.cycles(4)
    assert _faults(rig) & ActuatorFault.FEEDBACK_MISSING
    with pytest.raises(DriverIOError, match="node 4 no TPDO"):
        rig.drivers.actuator.reset_faults()
    rig.peer.drop_tpdos(3, 0)
    rig.drivers.actuator.reset_faults()
    assert not _faults(rig)


def test_rebooted_drive_is_configured_again_by_reset(rig: Rig) -> None:
    """A drive that reboots (boot-up, defaults) is an NMT fault; reset_faults configures it again
    by SDO (0x1016/0x6007, mapping, heartbeat, mode) and NMT start; enable() then moves it."""
    rig.cycles(3)
    rig.peer.reboot(2)
    rig.cycles(3)
    assert _faults(rig) & ActuatorFault.NMT_STATE
    rig.drivers.actuator.reset_faults()
    drive = rig.peer.report()[2]
    assert drive["nmt"] == "OPERATIONAL" and drive["heartbeat_producer_ms"] == 100
    consumer_ms = rig.drivers.actuator._config.consumer_heartbeat_ms  # type: ignore[attr-defined]
    assert drive["consumer_heartbeat"] == (127 << 16 | consumer_ms)
    assert drive["abort_connection"] == 3
    rig.drivers.actuator.enable()
    rig.cycles(5)
    assert not _faults(rig), rig.drivers.actuator.status.reason
    assert rig.peer.report()[1]["state"] == "operation_enabled"
    assert rig.peer.report()[2]["mode_display"] == 9
