"""The SYNC period stays what 0x1006 says from the first SYNC on, enable sequence included (issue
17): the strict peer measures the intervals on a fake clock that only the backend's pacing and the
test's simulated loop advance, so no wall-clock time is asserted."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from irb6_hil.drivers.can.actuator import CanActuator
from irb6_hil.drivers.can.link import CanLink
from irb6_hil.sim.strict_peer import StrictBusPeer
from irb6_hil.sim.world import SimWorld
from tests.drivers.conftest import can_settings
from tests.drivers.fakes import FakePlant, config_with

PERIOD_S = 1 / 120
PERIOD_NS = round(PERIOD_S * 1e9)
V = np.array([0.0, 2.0, 0.0, 0.0, 0.0])


class FakeMonotonic:
    """The monotonic clock of the backend and the peer; ``sleep`` advances it, nothing else."""

    def __init__(self) -> None:
        self.now_ns = 10**12

    def __call__(self) -> int:
        return self.now_ns

    def seconds(self) -> float:
        return self.now_ns / 1e9

    def sleep(self, seconds: float) -> None:
        self.now_ns += round(seconds * 1e9)


class Rig:
    """The strict peer and a CAN actuator on one link, both on the fake clock."""

    def __init__(self) -> None:
        # No consumer heartbeat: the daemon's heartbeat runs on the real clock, the drives' check
        # on the fake one, which runs ahead.
        settings = can_settings(in_process_peer=False, clock="monotonic", consumer_heartbeat_ms=0)
        config = config_with({"force_sensor": "can", "actuator": "can", "can": settings})
        self.clock = FakeMonotonic()
        world = SimWorld(FakePlant(PERIOD_S), PERIOD_S)
        self.peer = StrictBusPeer(config, world, clock=self.clock.seconds).open()
        can_config = config.drivers.can
        link = CanLink(can_config, PERIOD_S, monotonic_ns=self.clock, sleep=self.clock.sleep)
        link.open()
        self.actuator = CanActuator(
            can_config, lambda: link, lambda used: used.close(), 4000, PERIOD_S
        )

    def close(self) -> None:
        self.actuator.close()
        self.peer.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    made = Rig()
    yield made
    made.close()


def test_sync_intervals_during_enable_equal_the_period(rig: Rig) -> None:
    """From the first SYNC (start-up) through the enable sequence and into the loop, every
    interval the drives measure is the configured period; without pacing the enable steps
    would follow each other as soon as the TPDOs answer (zero on this clock)."""
    rig.actuator.open()
    rig.actuator.enable()
    enable_syncs = len(rig.peer.sync_intervals())
    for _ in range(5):  # the loop: its scheduler advances the clock one period per cycle
        rig.actuator.read()  # returns once the drives answered the last SYNC: it is measured
        rig.clock.sleep(PERIOD_S)
        rig.actuator.write(V, 0.03)
    rig.actuator.read()
    intervals = rig.peer.sync_intervals()
    assert enable_syncs >= 3  # shutdown, switch on, enable operation: one SYNC each at least
    assert len(intervals) == enable_syncs + 5
    assert [round(value * 1e9) for value in intervals] == [PERIOD_NS] * len(intervals)
    assert not rig.actuator.status.faults, rig.actuator.status.reason
    assert [drive.sync_deviations for drive in rig.peer.strict_drives] == [0] * 5


def test_a_late_step_is_not_followed_by_a_burst(rig: Rig) -> None:
    """A paced SYNC that is already late goes out at once, and the next one a full period after
    it: the schedule never catches up with shorter intervals."""
    rig.actuator.open()
    late_ns = 3 * PERIOD_NS + PERIOD_NS // 2
    rig.clock.now_ns += late_ns  # start-up took longer than a period before enable
    rig.actuator.enable()
    intervals = [round(value * 1e9) for value in rig.peer.sync_intervals()]
    assert intervals[0] == late_ns
    assert intervals[1:] == [PERIOD_NS] * (len(intervals) - 1)
