"""CAN backend faults: each becomes a latched fault with a reason, never an exception in the
loop."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import can
import numpy as np
import pytest
from can.interfaces.virtual import VirtualBus
from structlog.testing import capture_logs

from irb6_hil.drivers import ActuatorFault, DriveState, SensorStatus
from irb6_hil.drivers.can import cia402, frames
from irb6_hil.drivers.can.actuator import CanActuator
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.errors import DriverInitError
from irb6_hil.sim.bus_peer import BusPeer
from irb6_hil.sim.world import SimWorld
from tests.drivers.conftest import can_settings
from tests.drivers.fakes import FakePlant, config_with, fake_plant_factory

V = np.array([0.0, 5.0, 0.0, 0.0, 0.0])


class FaultyBus(VirtualBus):
    """A virtual bus whose state, receive and send can be made to fail on demand."""

    def __init__(self, channel: str) -> None:
        super().__init__(channel=channel)
        self.bus_state = can.BusState.ACTIVE
        self.fail_receives = 0
        self.fail_sends = False

    @property
    def state(self) -> can.BusState:
        return self.bus_state

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.fail_receives > 0:
            self.fail_receives -= 1
            raise can.CanOperationError("injected receive failure")
        return super()._recv_internal(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail_sends:
            raise can.CanOperationError("injected send failure: no buffer space")
        super().send(msg, timeout)


class Rig:
    """Drivers on a FaultyBus with the in-process peer, enabled and moving."""

    def __init__(self, **can_overrides: Any) -> None:
        settings = can_settings(**can_overrides)
        self.buses: list[FaultyBus] = []

        def bus_factory() -> FaultyBus:
            bus = FaultyBus(settings["channel"])
            self.buses.append(bus)
            return bus

        config = config_with({"force_sensor": "can", "actuator": "can", "can": settings})
        self.drivers: Drivers = open_drivers(
            config, plant_factory=fake_plant_factory, bus_factory=bus_factory
        )
        self.drivers.actuator.enable()

    @property
    def peer(self) -> BusPeer:
        assert self.drivers.peer is not None
        return self.drivers.peer

    @property
    def bus(self) -> FaultyBus:
        return self.buses[0]

    @property
    def plant(self) -> FakePlant:
        assert self.drivers.world is not None
        plant = self.drivers.world.plant
        assert isinstance(plant, FakePlant)
        return plant

    def cycles(self, count: int) -> list[SensorStatus]:
        """``count`` loop cycles: read, read, write V; the sensor statuses. Never raises."""
        statuses = []
        for _ in range(count):
            self.drivers.actuator.read()
            statuses.append(self.drivers.force_sensor.read().status)
            self.drivers.actuator.write(V, 0.03)
        return statuses

    def faults(self) -> ActuatorFault:
        return self.drivers.actuator.status.faults


@pytest.fixture
def rig() -> Iterator[Rig]:
    """The default rig: lock-step peer, heartbeats every 100 ms (simulated), 0.35 s timeout."""
    made = Rig()
    yield made
    made.drivers.close()


def _assert_faulted(rig: Rig, flag: ActuatorFault, text: str) -> None:
    state = rig.drivers.actuator.read()
    status = rig.drivers.actuator.status
    assert state.fault and status.state is DriveState.FAULT
    assert status.faults & flag, status
    assert text in status.reason, status.reason
    rig.drivers.actuator.write(V, 0.03)
    rig.drivers.actuator.read()
    assert rig.plant.commands[-1][1] == 0.0  # a faulted actuator sends zero


def test_healthy_bus_runs_without_faults(rig: Rig) -> None:
    """A few hundred cycles with heartbeats, TPDOs and sensor frames raise no fault at all."""
    rig.cycles(300)
    state = rig.drivers.actuator.read()
    sample = rig.drivers.force_sensor.read()
    assert not state.fault, state.reason
    assert state.fresh and sample.fresh and sample.ok, sample.reason
    assert state.velocity_rad_s[1] == pytest.approx(5.0, abs=0.01)


def test_drive_fault_bit_and_emcy(rig: Rig) -> None:
    """A drive entering FAULT sends EMCY and shows statusword bit 3: both are latched."""
    rig.cycles(5)
    rig.peer.inject_drive_fault(1)
    rig.cycles(3)
    _assert_faulted(rig, ActuatorFault.DRIVE_FAULT, "node 2")
    assert rig.faults() & ActuatorFault.EMCY
    assert "0x2310" in rig.drivers.actuator.status.reason


def test_heartbeat_lost(rig: Rig) -> None:
    """A drive whose heartbeat stops is a fault once the consumer timeout (simulated time)
    passes."""
    rig.cycles(60)
    assert not rig.faults()
    rig.peer.set_heartbeat(3, False)
    rig.cycles(30)
    assert not rig.faults()  # 0.25 s: the last heartbeat is still within 0.35 s
    rig.cycles(30)
    _assert_faulted(rig, ActuatorFault.HEARTBEAT_LOST, "node 4")


@pytest.mark.realtime
def test_tpdo_missing_for_n_cycles() -> None:
    """TPDOs missing for feedback_missing_cycles cycles: not fresh at once, a fault after N."""
    rig = Rig(feedback_timeout_s=0.05, feedback_missing_cycles=3)
    try:
        rig.cycles(3)
        rig.peer.drop_tpdos(1, 10)
        rig.cycles(1)
        assert not rig.drivers.actuator.read().fresh
        assert not rig.faults()
        rig.cycles(2)
        _assert_faulted(rig, ActuatorFault.FEEDBACK_MISSING, "node 2: no TPDO for 3 cycles")
    finally:
        rig.drivers.close()


def test_emcy_alone(rig: Rig) -> None:
    """An EMCY without a state change is a fault with its code and class; an error reset is not."""
    rig.peer.send_emcy(0, 0x0000)
    rig.cycles(2)
    assert not rig.faults()
    rig.peer.send_emcy(0, 0x4210)
    rig.cycles(1)
    _assert_faulted(rig, ActuatorFault.EMCY, "node 1: EMCY 0x4210 (temperature)")


def test_wrong_length_frames(rig: Rig) -> None:
    """A TPDO of the wrong length is BAD_FRAME; a short sensor frame is the sensor's
    DECODE_ERROR."""
    rig.peer.send_raw(cia402.TPDO1_BASE + 16, b"\x01\x02\x03")  # the sensor's force frame id
    statuses = [*rig.cycles(2), rig.drivers.force_sensor.read().status]
    assert sum(1 for status in statuses if status & SensorStatus.DECODE_ERROR) == 1, statuses
    assert not rig.faults()
    rig.peer.send_raw(cia402.TPDO1_BASE + 3, b"\x01\x02")
    rig.cycles(1)
    _assert_faulted(rig, ActuatorFault.BAD_FRAME, "COB-ID 0x183: 2 bytes")


def test_unknown_cob_id_trips_when_configured() -> None:
    """With ``unknown_frames: trip``, a frame with a COB-ID nobody on this bus sends is a fault
    naming it."""
    rig = Rig(unknown_frames="trip")
    try:
        rig.peer.send_raw(0x123, b"\x00")
        rig.cycles(1)
        _assert_faulted(rig, ActuatorFault.UNKNOWN_COB_ID, "0x123")
    finally:
        rig.drivers.close()


def test_unknown_cob_id_is_counted_and_logged_by_default(rig: Rig) -> None:
    """By default frames with unknown COB-IDs are counted per COB-ID and logged once per
    interval, never a fault (another node, another PDO on the bus)."""
    with capture_logs() as logs:
        for _ in range(3):
            rig.peer.send_raw(0x123, b"\x00")
            rig.peer.send_raw(0x124, b"\x00\x01")
            rig.cycles(1)
    assert not rig.faults(), rig.drivers.actuator.status.reason
    actuator = rig.drivers.actuator
    assert isinstance(actuator, CanActuator)
    assert actuator.unknown_frames() == {0x123: 3, 0x124: 3}
    lines = [entry for entry in logs if "COB-IDs nothing here expects" in entry["event"]]
    assert len(lines) == 1, lines  # one line per 5 s at most
    assert "0x123 x 1" in lines[0]["frames"]


def test_allowed_extra_cob_id_is_not_a_fault() -> None:
    """COB-IDs listed in extra_cob_ids (other devices on the bus) are accepted at any length."""
    rig = Rig(extra_cob_ids=[0x123])
    try:
        rig.peer.send_raw(0x123, b"\x00\x01\x02")
        rig.cycles(3)
        assert not rig.faults()
    finally:
        rig.drivers.close()


def test_error_frames() -> None:
    """Error frames beyond the tolerated count are BUS_ERROR; a bus-off error frame is BUS_OFF."""
    rig = Rig(error_frames_tolerated=1)
    try:
        rig.peer.send_error_frame(frames.CAN_ERR_PROT)
        rig.cycles(1)
        assert not rig.faults()
        rig.peer.send_error_frame(frames.CAN_ERR_ACK)
        rig.cycles(1)
        _assert_faulted(rig, ActuatorFault.BUS_ERROR, "no ack")
        rig.peer.send_error_frame(frames.CAN_ERR_BUSOFF)
        rig.cycles(1)
        assert rig.faults() & ActuatorFault.BUS_OFF
        assert rig.drivers.force_sensor.read().status & SensorStatus.IO_ERROR
    finally:
        rig.drivers.close()


def test_bus_state_bus_off(rig: Rig) -> None:
    """python-can reporting BusState.ERROR is a BUS_OFF fault."""
    rig.bus.bus_state = can.BusState.ERROR
    rig.cycles(1)
    _assert_faulted(rig, ActuatorFault.BUS_OFF, "bus-off")


def test_receive_error_from_python_can(rig: Rig) -> None:
    """A receive error is BUS_ERROR; reception resumes afterwards (feedback is fresh again)."""
    rig.bus.fail_receives = 1
    rig.cycles(5)
    assert rig.faults() & ActuatorFault.BUS_ERROR
    assert "injected receive failure" in rig.drivers.actuator.status.reason
    assert rig.drivers.actuator.read().fresh


def test_send_error_from_python_can(rig: Rig) -> None:
    """A send error in write() is BUS_ERROR, not an exception; the sensor reports IO_ERROR."""
    rig.bus.fail_sends = True
    rig.cycles(2)
    rig.bus.fail_sends = False
    rig.cycles(1)
    assert rig.faults() & ActuatorFault.BUS_ERROR
    assert "no buffer space" in rig.drivers.actuator.status.reason
    assert rig.drivers.force_sensor.read().status & SensorStatus.IO_ERROR


@pytest.mark.realtime
def test_node_reboot_is_an_nmt_fault() -> None:
    """A drive that reboots (boot-up message, pre-operational) is an NMT_STATE fault."""
    rig = Rig(feedback_timeout_s=0.05)
    try:
        rig.cycles(3)
        rig.peer.drives[2].node.nmt.send_command(0x81)
        rig.cycles(2)
        _assert_faulted(rig, ActuatorFault.NMT_STATE, "node 3")
    finally:
        rig.drivers.close()


def test_drive_leaving_operation_enabled(rig: Rig) -> None:
    """A drive that drops out of operation enabled by itself is STATE_LOST with its state."""
    rig.cycles(3)
    rig.peer.drives[0].machine.state = cia402.PowerState.SWITCH_ON_DISABLED
    rig.cycles(1)
    _assert_faulted(rig, ActuatorFault.STATE_LOST, "node 1: switch on disabled")


def test_enable_clears_a_fault_whose_cause_is_gone(rig: Rig) -> None:
    """After a drive fault is cleared on the drive, enable() runs fault reset and the sequence."""
    rig.peer.inject_drive_fault(4)
    rig.cycles(2)
    rig.peer.clear_drive_fault(4)
    rig.drivers.actuator.enable()
    rig.cycles(3)
    assert not rig.faults()
    assert all(d.machine.state is cia402.PowerState.OPERATION_ENABLED for d in rig.peer.drives)


def test_close_quick_stops_and_disables(rig: Rig) -> None:
    """close() sends quick stop then disable voltage; the drives end in switch on disabled."""
    rig.cycles(20)
    peer, drives = rig.peer, rig.peer.drives
    syncs = peer.syncs
    rig.drivers.actuator.close()
    assert peer.wait_syncs(syncs + 2, 2.0)
    assert all(d.machine.state is cia402.PowerState.SWITCH_ON_DISABLED for d in drives)
    assert wait_until(lambda: all(d.node.nmt.state == "PRE-OPERATIONAL" for d in drives), 2.0)


def test_verify_mode_accepts_the_eds_mapping() -> None:
    """pdo_setup: verify reads the mapping back and accepts the EDS defaults, which are ours."""
    rig = Rig(pdo_setup="verify")
    try:
        rig.cycles(5)
        assert not rig.faults()
    finally:
        rig.drivers.close()


def test_missing_drive_fails_start_up() -> None:
    """A node id nobody answers for is a DriverInitError naming it (after the SDO retries)."""
    settings = can_settings(in_process_peer=False)
    peer_config = config_with({"force_sensor": "can", "actuator": "can", "can": settings})
    world = SimWorld(FakePlant(1 / 120), 1 / 120)
    daemon = dict(settings, node_ids=[1, 2, 3, 4, 9], startup_timeout_s=0.3)
    config = config_with({"force_sensor": "can", "actuator": "can", "can": daemon})
    with BusPeer(peer_config, world), pytest.raises(DriverInitError, match="node 9"):
        open_drivers(config, plant_factory=fake_plant_factory)


def test_peer_refuses_more_drives_than_motors() -> None:
    """The bus peer serves one drive per plant motor, no more."""
    config = config_with({"can": can_settings(node_ids=[1, 2, 3, 4, 5, 6])})
    with pytest.raises(DriverInitError, match="6 drive node ids for 5 motors"):
        BusPeer(config, SimWorld(FakePlant(1 / 120), 1 / 120))


def wait_until(condition: Callable[[], bool], timeout_s: float) -> bool:
    """Poll ``condition`` until it holds or ``timeout_s`` passes (bounded; for other threads)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)
    return True
