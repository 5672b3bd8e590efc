"""The daemon as heartbeat producer and the drives' watch on it (CiA 301, 402): 0x1016 and 0x6007
written at start-up and read back, heartbeats from the loop thread, config checked."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import can
import numpy as np
import pytest

from irb6_hil.drivers.can import cia402
from irb6_hil.drivers.registry import open_drivers
from irb6_hil.errors import ConfigError, DriverInitError
from irb6_hil.sim.strict_peer import StrictBusPeer
from irb6_hil.sim.world import SimWorld
from tests.drivers.conftest import can_settings
from tests.drivers.fakes import FakePlant, config_with, fake_plant_factory


def _config(settings: dict[str, Any]) -> Any:
    return config_with({"force_sensor": "can", "actuator": "can", "can": settings})


@pytest.fixture
def settings() -> dict[str, Any]:
    return can_settings(in_process_peer=False)


@pytest.fixture
def peer(settings: dict[str, Any]) -> Iterator[StrictBusPeer]:
    world = SimWorld(FakePlant(1 / 120), 1 / 120)
    with StrictBusPeer(_config(settings), world) as made:
        yield made


def test_start_up_configures_the_drives_watch(
    settings: dict[str, Any], peer: StrictBusPeer
) -> None:
    """Every drive's 0x1016 sub 1 names the daemon's node and time, 0x6007 the configured
    reaction (CiA 301 7.5.2.32, CiA 402 6.1.1)."""
    config = _config(dict(settings, consumer_heartbeat_ms=300, abort_connection_option=2))
    with open_drivers(config, plant_factory=fake_plant_factory):
        drives = peer.report()
    assert all(d["consumer_heartbeat"] == (127 << 16 | 300) for d in drives), drives
    assert all(d["abort_connection"] == 2 for d in drives), drives


def test_a_drive_that_does_not_keep_0x6007_fails_start_up(
    settings: dict[str, Any], peer: StrictBusPeer
) -> None:
    """The read-back catches a drive that accepts the write and keeps its own value."""
    node = peer.strict_drives[3].node
    node.add_read_callback(lambda index, subindex, od: 1 if index == 0x6007 else None)
    with pytest.raises(DriverInitError, match=r"node 4 reads 0x1016:01 = .*0x6007 = 1 after"):
        open_drivers(_config(settings), plant_factory=fake_plant_factory)


def test_heartbeat_from_the_loop(settings: dict[str, Any], peer: StrictBusPeer) -> None:
    """read() (the loop thread) sends the daemon's heartbeat, COB-ID 0x700 + node id, state 0x05
    (operational); none before the first cycle, so the drives do not arm their watch early."""
    side = can.Bus(interface="virtual", channel=settings["channel"])
    try:
        config = _config(dict(settings, heartbeat={"node_id": 100, "period_ms": 1}))
        with open_drivers(config, plant_factory=fake_plant_factory) as drivers:
            before = _drain(side)
            for _ in range(3):
                drivers.actuator.read()
                drivers.actuator.write(np.zeros(5), 0.03)
            after = _drain(side)
    finally:
        side.shutdown()
    assert (cia402.HEARTBEAT_BASE + 100, b"\x05") not in before
    assert (cia402.HEARTBEAT_BASE + 100, b"\x05") in after


def _drain(bus: can.BusABC) -> list[tuple[int, bytes]]:
    frames = []
    while (msg := bus.recv(0.05)) is not None:
        frames.append((msg.arbitration_id, bytes(msg.data)))
    return frames


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"consumer_heartbeat_ms": 50}, "must exceed heartbeat.period_ms"),
        ({"heartbeat": {"node_id": 3}}, "heartbeat.node_id clashes"),
    ],
)
def test_config_refuses_a_watch_that_cannot_work(overrides: dict[str, Any], message: str) -> None:
    """A consumer time not above the heartbeat period, or a heartbeat id a drive uses, is a
    config error naming the keys."""
    with pytest.raises(ConfigError, match=message):
        _config(can_settings(**overrides))


def test_a_drive_that_does_not_keep_its_sync_period_fails_start_up(
    settings: dict[str, Any], peer: StrictBusPeer
) -> None:
    """Everything start-up writes is read back: a drive keeping 0x1006 at 0 is named."""
    node = peer.strict_drives[0].node
    node.add_read_callback(lambda index, subindex, od: 0 if index == 0x1006 else None)
    with pytest.raises(DriverInitError, match=r"node 1 reads 0x1006 = 0 after writing 8333"):
        open_drivers(_config(settings), plant_factory=fake_plant_factory)
