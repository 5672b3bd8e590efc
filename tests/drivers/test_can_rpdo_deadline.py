"""The drives' RPDO deadline (drivers.can.rpdo_deadline_periods): start-up writes RPDO1's event
timer, 0x1400 sub 5 (CiA 301 7.5.2.35), in whole ms and reads it back; a drive without one is
left alone; 0 leaves the drive's value. Against the strict peer in this process."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
import structlog
from canopen.sdo.exceptions import SdoAbortedError

from irb6_hil.drivers.can.deadline import deadline_ms
from irb6_hil.drivers.can_config import CanConfig
from irb6_hil.drivers.registry import open_drivers
from irb6_hil.errors import DriverInitError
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


@pytest.mark.parametrize(("periods", "expected_ms"), [(5, 42), (240, 2000), (0, 0)])
def test_start_up_writes_the_deadline(
    settings: dict[str, Any], peer: StrictBusPeer, periods: int, expected_ms: int
) -> None:
    """Every drive's 0x1400:05 holds the configured periods at 120 Hz, rounded up to whole ms
    (5 x 8.33 ms -> 42 ms); 0 leaves the EDS default, 0 (no monitoring)."""
    config = _config(dict(settings, rpdo_deadline_periods=periods))
    with open_drivers(config, plant_factory=fake_plant_factory):
        drives = peer.report()
    assert [d["rpdo_deadline_ms"] for d in drives] == [expected_ms] * 5, drives


def test_a_drive_that_does_not_keep_the_deadline_fails_start_up(
    settings: dict[str, Any], peer: StrictBusPeer
) -> None:
    """The read-back names a drive that accepts the write and keeps its own value."""
    node = peer.strict_drives[2].node
    node.add_read_callback(
        lambda index, subindex, od: 0 if (index, subindex) == (0x1400, 5) else None
    )
    config = _config(dict(settings, rpdo_deadline_periods=240))
    with pytest.raises(DriverInitError, match=r"node 3 reads 0x1400:05 .* = 0 ms after writing"):
        open_drivers(config, plant_factory=fake_plant_factory)


def test_a_drive_without_a_deadline_is_left_alone(
    settings: dict[str, Any], peer: StrictBusPeer
) -> None:
    """A drive answering 0x1400:05 with abort 0x06090011 (no such sub-index: it is optional in
    CiA 301) starts all the same, with a log line naming it; the others get their deadline."""

    def no_sub_5(index: int, subindex: int, od: Any, data: bytes) -> None:
        if (index, subindex) == (0x1400, 5):
            raise SdoAbortedError(0x06090011)

    peer.strict_drives[1].node.add_write_callback(no_sub_5)
    config = _config(dict(settings, rpdo_deadline_periods=240))
    with (
        structlog.testing.capture_logs() as logs,
        open_drivers(config, plant_factory=fake_plant_factory),
    ):
        drives = peer.report()
    assert [d["rpdo_deadline_ms"] for d in drives] == [2000, 0, 2000, 2000, 2000]
    assert [e["node"] for e in logs if "no RPDO deadline" in e["event"]] == [2]


def test_a_deadline_the_event_timer_cannot_hold_is_refused() -> None:
    """1000 periods at 10 Hz are 100 s: more than the 16-bit event timer's 65535 ms."""
    config = CanConfig(rpdo_deadline_periods=1000)
    with pytest.raises(DriverInitError, match=r"100000 ms; the event timer holds 1\.\.65535"):
        deadline_ms(config, 0.1)
    assert deadline_ms(config, 1 / 120) == 8334
