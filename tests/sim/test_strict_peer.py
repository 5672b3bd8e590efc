"""The strict bus peer behaves as CiA 301/402 say a drive does by default; each test names the
clause. In one process on python-can's virtual bus, with a fake clock for the drives' own timers."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import can
import canopen
import numpy as np
import pytest
from canopen.sdo.exceptions import SdoAbortedError

from irb6_hil.drivers import ActuatorFault
from irb6_hil.drivers.can import cia402
from irb6_hil.drivers.can_config import CanConfig
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.errors import DriverInitError
from irb6_hil.sim.strict_drive import UNIT_RPM, StrictDrive, StrictOptions
from irb6_hil.sim.strict_peer import EMCY_HEARTBEAT, StrictBusPeer
from irb6_hil.sim.world import SimWorld
from tests.drivers.conftest import can_settings
from tests.drivers.fakes import FakePlant, config_with, fake_plant_factory

V = np.array([0.0, 5.0, 0.0, 0.0, 0.0])
MASTER = 127
EDS = CanConfig().eds_path()


class FakeClock:
    """The drives' own clock, advanced by the test."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


class Rig:
    """A strict peer, an optional daemon backend on it, and a side bus that sees every frame."""

    def __init__(self, options: StrictOptions | None = None, **peer: Any) -> None:
        self.settings = can_settings(in_process_peer=False)
        self.config = config_with({"force_sensor": "can", "actuator": "can", "can": self.settings})
        self.world = SimWorld(FakePlant(1 / 120), 1 / 120)
        self.clock = FakeClock()
        self.peer = StrictBusPeer(
            self.config, self.world, options=options, clock=self.clock, **peer
        ).open()
        self.side = can.Bus(interface="virtual", channel=self.settings["channel"])
        self.drivers: Drivers | None = None
        self.tool: canopen.Network | None = None

    def daemon(self, **can_overrides: Any) -> Drivers:
        """The CAN backend, started against the peer and enabled."""
        settings = {**self.settings, **can_overrides}
        config = config_with({"force_sensor": "can", "actuator": "can", "can": settings})
        self.drivers = open_drivers(config, plant_factory=fake_plant_factory)
        self.drivers.actuator.enable()
        return self.drivers

    def cycles(self, count: int) -> None:
        assert self.drivers is not None
        for _ in range(count):
            self.drivers.actuator.read()
            self.drivers.force_sensor.read()
            self.drivers.actuator.write(V, 0.03)

    def sdo(self, axis: int) -> Any:
        """An SDO client on drive ``axis`` (a commissioning tool; no daemon needed)."""
        if self.tool is None:
            self.tool = canopen.Network(
                can.Bus(interface="virtual", channel=self.settings["channel"])
            )
            self.tool.connect()
        node_id = self.config.drivers.can.node_ids[axis]
        if node_id not in self.tool.nodes:
            self.tool.add_node(canopen.RemoteNode(node_id, str(self.config.drivers.can.eds_path())))
        return self.tool.nodes[node_id].sdo

    def send(self, cob_id: int, data: bytes) -> None:
        self.side.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))

    def frames(self, cob_id: int, wait_s: float = 0.3) -> list[bytes]:
        """The frames with ``cob_id`` the side bus received (bounded wait for the first)."""
        found: list[bytes] = []
        deadline = time.monotonic() + wait_s
        while True:
            msg = self.side.recv(0.02)
            if msg is not None and msg.arbitration_id == cob_id:
                found.append(bytes(msg.data))
            if msg is None and (found or time.monotonic() > deadline):
                return found

    def drain(self) -> None:
        while self.side.recv(0.0) is not None:
            pass

    def close(self) -> None:
        if self.drivers is not None:
            self.drivers.close()
        if self.tool is not None:
            self.tool.disconnect()
        self.side.shutdown()
        self.peer.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    made = Rig()
    yield made
    made.close()


def wait_until(condition: Any, timeout_s: float = 5.0) -> bool:
    """Bounded wait for the peer's receive thread (a liveness limit, not a timing check)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def _abort(call: Any) -> int:
    with pytest.raises(SdoAbortedError) as caught:
        call()
    return int(caught.value.code)


def test_no_setpoint_time_to_live(rig: Rig) -> None:
    """CiA 402 6.1: a drive keeps its last target velocity while SYNCs come without RPDOs; it
    has no time to live of its own."""
    rig.daemon()
    rig.cycles(5)
    syncs = rig.peer.syncs
    for _ in range(30):  # a quarter second of SYNCs with no RPDO at all
        rig.send(cia402.SYNC_COB_ID, b"")
    assert rig.peer.wait_syncs(syncs + 30, 5.0)
    assert rig.world.plant.commands[-1][1] == pytest.approx(5.0, abs=1e-3)
    assert rig.peer.report()[1]["state"] == "operation_enabled"


def test_consumer_heartbeat_ignored_until_written(rig: Rig) -> None:
    """CiA 301 7.5.2.32: with 0x1016 at its default (0) a drive monitors nobody, however long
    the master is silent."""
    rig.daemon(consumer_heartbeat_ms=0)
    rig.cycles(3)
    rig.send(cia402.HEARTBEAT_BASE + MASTER, bytes([5]))
    rig.clock.now += 10.0
    rig.peer.check_consumers()
    assert all(d["state"] == "operation_enabled" for d in rig.peer.report())


@pytest.mark.parametrize(
    ("option", "state"),
    [(1, "fault"), (2, "switch_on_disabled"), (3, "quick_stop_active"), (0, "operation_enabled")],
)
def test_consumer_heartbeat_timeout_applies_abort_connection_option(
    rig: Rig, option: int, state: str
) -> None:
    """CiA 301 7.2.8.3.2.2 + CiA 402 6.1.1: once 0x1016 names the master and its heartbeat has
    been seen, a gap past the time is a heartbeat event (EMCY 0x8130) with the 0x6007 reaction:
    1 fault (the default), 2 disable voltage, 3 quick stop, 0 nothing."""
    drivers = rig.daemon(consumer_heartbeat_ms=0)  # this test writes 0x1016 itself
    node = drivers.actuator._nodes[1]  # type: ignore[attr-defined]  # the daemon's SDO client
    node.sdo[0x1016][1].raw = (MASTER << 16) | 200
    if option != 1:
        node.sdo[0x6007].raw = option
    rig.cycles(2)
    rig.clock.now += 1.0
    rig.peer.check_consumers()  # not armed yet: no heartbeat from the master so far
    assert rig.peer.report()[1]["state"] == "operation_enabled"
    rig.send(cia402.HEARTBEAT_BASE + MASTER, bytes([5]))
    rig.drain()
    assert _wait(lambda: rig.peer.strict_drives[1].consumer_armed)
    rig.clock.now += 0.15
    rig.peer.check_consumers()
    assert rig.peer.report()[1]["state"] == "operation_enabled"  # within 200 ms
    rig.clock.now += 0.1
    rig.peer.check_consumers()
    report = rig.peer.report()[1]
    assert report["state"] == state
    assert f"0x6007 = {option}" in report["events"][-1]
    emcy = rig.frames(cia402.EMCY_BASE + 2)
    assert emcy and int.from_bytes(emcy[-1][:2], "little") == EMCY_HEARTBEAT
    assert rig.peer.report()[0]["state"] == "operation_enabled"  # only drive 2 was configured


def test_sdo_abort_codes_for_malformed_writes(rig: Rig) -> None:
    """CiA 301 7.2.4.3.17 (abort codes): subindex does not exist 0x06090011, length mismatch
    0x06070010, read-only 0x06010002, value range 0x06090030 (unsupported mode, 0x6007 > 3,
    reserved bits of 0x1016)."""
    sdo = rig.sdo(0)
    assert _abort(lambda: sdo.download(0x1016, 5, b"\0\0\0\0")) == 0x06090011
    assert _abort(lambda: sdo.download(0x6007, 0, b"\x01")) == 0x06070010
    assert _abort(lambda: sdo.download(cia402.STATUSWORD, 0, b"\0\0")) == 0x06010002
    assert _abort(lambda: sdo.download(cia402.MODES_OF_OPERATION, 0, b"\x07")) == 0x06090030
    assert _abort(lambda: sdo.download(0x6007, 0, (9).to_bytes(2, "little"))) == 0x06090030
    assert (
        _abort(lambda: sdo.download(0x1016, 1, (1 << 24 | 127 << 16 | 100).to_bytes(4, "little")))
        == 0x06090030
    )
    sdo.download(cia402.MODES_OF_OPERATION, 0, b"\x03")  # profile velocity is supported (0x6502)


def test_unit_write_refused_while_enabled(rig: Rig) -> None:
    """CiA 301 abort 0x08000022 (present device state): the velocity unit 0x60A9 does not change
    under a moving motor."""
    rig.daemon()
    rig.cycles(2)
    sdo = rig.sdo(0)
    assert _abort(lambda: sdo.download(0x60A9, 0, UNIT_RPM.to_bytes(4, "little"))) == 0x08000022


def test_pdo_mapping_in_the_standards_order(rig: Rig) -> None:
    """CiA 301 7.5.2.35/36: a valid PDO's COB-ID does not change (0x06090030); mapping entries
    and count only while the PDO is invalid, entries only with count 0 (0x06010000); a count past
    64 bits 0x06040042; an unmappable object 0x06040041; the standard's order is accepted."""
    sdo = rig.sdo(0)
    u32 = lambda value: value.to_bytes(4, "little")  # noqa: E731
    entry = u32(0x60640020)
    assert _abort(lambda: sdo.download(0x1801, 1, u32(0x290))) == 0x06090030
    assert _abort(lambda: sdo.download(0x1A01, 1, entry)) == 0x06010000
    sdo.download(0x1801, 1, u32(0x8000_0281))  # 1. invalidate
    assert _abort(lambda: sdo.download(0x1A01, 1, entry)) == 0x06010000  # count still 1
    sdo.download(0x1A01, 0, b"\x00")  # 2. count 0
    assert _abort(lambda: sdo.download(0x1A01, 1, u32(0x10000020))) == 0x06040041
    sdo.download(0x1A01, 1, u32(0x60FF0020))  # 3. entries
    sdo.download(0x1A01, 2, u32(0x60640020))
    assert _abort(lambda: sdo.download(0x1A01, 0, b"\x03")) == 0x06040042
    sdo.download(0x1A01, 0, b"\x02")  # 4. count
    sdo.download(0x1801, 1, u32(0x0000_0281))  # 5. valid again
    assert sdo.upload(0x1A01, 2) == entry


def test_nmt_reset_reinitialises_and_boots(rig: Rig) -> None:
    """CiA 301 7.3.2.2.2 + 7.2.8.3.3: after NMT reset node the master's settings are gone
    (mapping, 0x1017, 0x1016, mode) and the node sends boot-up 0x700 + id with 0x00, then is
    pre-operational; reset communication keeps the application's objects."""
    sdo = rig.sdo(2)
    sdo.download(cia402.HEARTBEAT_PRODUCER, 0, (100).to_bytes(2, "little"))
    sdo.download(0x1016, 1, (MASTER << 16 | 200).to_bytes(4, "little"))
    sdo.download(cia402.MODES_OF_OPERATION, 0, b"\x09")
    sdo.download(0x1801, 1, (0x8000_0283).to_bytes(4, "little"))
    rig.drain()
    rig.send(cia402.NMT_COB_ID, bytes([0x82, 3]))  # reset communication
    assert rig.frames(cia402.HEARTBEAT_BASE + 3) == [b"\x00"]
    assert int.from_bytes(sdo.upload(0x1016, 1), "little") == 0
    assert sdo.upload(cia402.MODES_DISPLAY, 0) == b"\x09"
    rig.send(cia402.NMT_COB_ID, bytes([0x81, 3]))  # reset node
    assert rig.frames(cia402.HEARTBEAT_BASE + 3) == [b"\x00"]
    assert sdo.upload(cia402.MODES_DISPLAY, 0) == b"\x00"
    assert int.from_bytes(sdo.upload(cia402.HEARTBEAT_PRODUCER, 0), "little") == 0
    assert int.from_bytes(sdo.upload(0x1801, 1), "little") == 0x283
    assert rig.peer.report()[2]["nmt"] == "PRE-OPERATIONAL"
    assert rig.peer.report()[1]["events"] == []  # other nodes untouched


def test_reboot_loses_the_masters_configuration(rig: Rig) -> None:
    """CiA 301 7.3.2.2.2 (power-on = reset node): a rebooted drive announces boot-up and is
    pre-operational with its defaults; the daemon's mapping and heartbeat period are gone."""
    rig.daemon()
    rig.cycles(2)
    rig.drain()
    rig.peer.reboot(3)
    assert rig.frames(cia402.HEARTBEAT_BASE + 4) == [b"\x00"]
    report = rig.peer.report()[3]
    assert report["nmt"] == "PRE-OPERATIONAL" and report["heartbeat_producer_ms"] == 0
    assert report["state"] == "switch_on_disabled" and report["mode_display"] == 0


def test_emcy_fault_and_warning(rig: Rig) -> None:
    """CiA 301 7.2.7 + 7.5.2.2, CiA 402 6.1.2: a fault sends its code with the error register's
    generic and class bits and sets statusword bit 3; a warning sends its code with an empty error
    register and sets bit 7 only; when the cause goes, an error reset (code 0) follows."""
    rig.daemon()
    rig.cycles(2)
    rig.drain()
    rig.peer.warn(0, 0x4210)
    assert rig.frames(cia402.EMCY_BASE + 1) == [bytes([0x10, 0x42, 0x00, 0, 0, 0, 0, 0])]
    rig.cycles(1)
    assert rig.peer.strict_drives[0].statusword & 0x008F == 0x0087  # enabled + warning
    rig.peer.inject_drive_fault(1, 0x2310)
    assert rig.frames(cia402.EMCY_BASE + 2) == [bytes([0x10, 0x23, 0x03, 0, 0, 0, 0, 0])]
    rig.cycles(1)
    assert rig.peer.strict_drives[1].statusword & 0x004F == 0x0008
    rig.peer.clear_drive_fault(1)
    assert rig.frames(cia402.EMCY_BASE + 2) == [bytes(8)]


def test_mode_display_follows_after_the_delay() -> None:
    """CiA 402 6.2.2: 0x6061 shows the mode the drive runs; it may follow 0x6060 late."""
    rig = Rig(StrictOptions(mode_display_delay_s=0.05))
    try:
        sdo = rig.sdo(0)
        sdo.download(cia402.MODES_OF_OPERATION, 0, b"\x09")
        assert sdo.upload(cia402.MODES_DISPLAY, 0) == b"\x00"
        rig.clock.now += 0.06
        assert sdo.upload(cia402.MODES_DISPLAY, 0) == b"\x09"
    finally:
        rig.close()


def test_velocity_in_the_drives_unit() -> None:
    """CiA 402-2 factor group, 0x60A9 coded as CiA 303-2 (0x00B44700 = revolutions per minute):
    a drive in rpm reads its target 0x60FF in rpm, and a master configured for rpm gets the
    velocity it asked for (within one rpm)."""
    rig = Rig(StrictOptions(velocity_unit="rpm"))
    try:
        assert int.from_bytes(rig.sdo(0).upload(0x60A9, 0), "little") == UNIT_RPM
        rig.daemon(velocity_unit="rpm")
        rig.cycles(3)
        assert rig.peer.report()[1]["target_velocity"] == round(5.0 * 60 / (2 * np.pi)) == 48
        assert rig.world.plant.commands[-1][1] == pytest.approx(48 * 2 * np.pi / 60)
    finally:
        rig.close()


@pytest.mark.parametrize(
    ("options", "value", "motor_rad_s"),
    [
        (StrictOptions(), 4000, 2 * np.pi),  # counts/s with 0x6090 = 4000 / 1
        (StrictOptions(encoder_counts_per_rev=1000), 4000, 8 * np.pi),
        (StrictOptions(velocity_unit="rpm"), 60, 2 * np.pi),
        (StrictOptions(velocity_unit="rpm", velocity_prefix=-3), 60_000, 2 * np.pi),
        (StrictOptions(velocity_unit="rpm", gear_ratio=(10, 1)), 6, 2 * np.pi),  # shaft rpm
    ],
)
def test_factor_group_converts_velocity(
    options: StrictOptions, value: int, motor_rad_s: float
) -> None:
    """CiA 402-2 factor group: counts/s are velocity encoder increments (0x6090 increments per
    motor revolution); a unit of revolutions counts at the shaft behind the gear 0x6091 (motor /
    shaft revolutions); the prefix of 0x60A9 scales by a power of ten (CiA 303-2)."""
    drive = StrictDrive(1, str(EDS), options)
    drive.set_encoder(4000)
    assert drive.velocity_to_rad_s(value, 0.0) == pytest.approx(motor_rad_s)
    assert drive.velocity_from_rad_s(motor_rad_s, 0.0) == value
    assert drive.od_value(0x608F, 1) == (options.encoder_counts_per_rev or 4000)


def test_factor_group_writes(rig: Rig) -> None:
    """CiA 402-2 factor group: a master's write to 0x6091 changes the conversion at once; a zero
    in a ratio or a linear unit in 0x60A9 (this drive is rotary) is 0x06090030 (value range)."""
    sdo = rig.sdo(0)
    assert _abort(lambda: sdo.download(0x6091, 2, (0).to_bytes(4, "little"))) == 0x06090030
    metre_per_s = 0x00010300
    assert _abort(lambda: sdo.download(0x60A9, 0, metre_per_s.to_bytes(4, "little"))) == 0x06090030
    sdo.download(0x60A9, 0, UNIT_RPM.to_bytes(4, "little"))
    sdo.download(0x6091, 1, (5).to_bytes(4, "little"))
    drive = rig.peer.strict_drives[0]
    assert drive.velocity_to_rad_s(12, 0.0) == pytest.approx(12 * 5 * 2 * np.pi / 60)


def test_interpolation_time_period(rig: Rig) -> None:
    """CiA 402-2 0x60C2: sub 1 (UNSIGNED8) x 10^sub 2 (INTEGER8) seconds; this drive takes
    indexes -6..0 and a value above 0, else 0x06090030; the drive takes the period as its cycle."""
    sdo = rig.sdo(0)
    assert _abort(lambda: sdo.download(0x60C2, 1, b"\x00")) == 0x06090030
    assert _abort(lambda: sdo.download(0x60C2, 2, (-7).to_bytes(1, "little", signed=True))) == (
        0x06090030
    )
    sdo.download(0x60C2, 2, (-4).to_bytes(1, "little", signed=True))
    sdo.download(0x60C2, 1, bytes([83]))
    assert rig.peer.strict_drives[0].interpolation_period_s == pytest.approx(0.0083)


def test_sync_intervals_against_the_interpolation_period(rig: Rig) -> None:
    """CiA 402-2 0x60C2: the drive expects SYNC every interpolation period; the peer measures
    each interval on the drives' clock and counts those more than 10 % away from it."""
    for axis in range(5):  # 83 x 10^-4 s, as a master at 120 Hz writes it
        sdo = rig.sdo(axis)
        sdo.download(0x60C2, 2, (-4).to_bytes(1, "little", signed=True))
        sdo.download(0x60C2, 1, bytes([83]))
    rig.send(cia402.NMT_COB_ID, bytes([0x01, 0]))  # NMT start, all nodes
    assert wait_until(lambda: all(d["nmt"] == "OPERATIONAL" for d in rig.peer.report()))
    for step_s in (0.0083, 0.0083, 0.0083, 0.001, 0.02):
        rig.clock.now += step_s
        syncs = rig.peer.syncs
        rig.send(cia402.SYNC_COB_ID, b"")
        assert rig.peer.wait_syncs(syncs + 1, 5.0)
    assert rig.peer.sync_intervals() == pytest.approx([0.0083, 0.0083, 0.001, 0.02])
    assert [d["sync_deviations"] for d in rig.peer.report()] == [2] * 5


def test_extra_tpdo_and_other_node() -> None:
    """CiA 301 7.5.2.35: a drive may ship with more TPDOs valid (TPDO3 here, 0x380 + id); another
    node on the bus sends its own heartbeat and TPDO."""
    rig = Rig(StrictOptions(extra_tpdo=True), other_node=0x20)
    try:
        assert int.from_bytes(rig.sdo(0).upload(0x1802, 1), "little") == 0x381
        rig.send(cia402.SYNC_COB_ID, b"")
        assert rig.frames(cia402.TPDO1_BASE + 0x20)
    finally:
        rig.close()


def _wait(condition: Any, timeout_s: float = 2.0) -> bool:
    """Bounded wait for the peer's receive thread."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.001)
    return True


def test_control_requests(rig: Rig) -> None:
    """The fault-injection pipe answers every line; bad requests say what is wrong."""
    from irb6_hil.sim.peer_control import handle

    assert handle(rig.peer, '{"cmd": "report"}')["drives"][0]["node"] == 1
    assert handle(rig.peer, '{"cmd": "heartbeat", "axis": 1, "on": false}') == {"ok": True}
    assert not rig.peer.drives[1].heartbeat
    assert "'axis' must be 0..4" in handle(rig.peer, '{"cmd": "fault", "axis": 7}')["error"]
    assert "unknown cmd 'nope'" in handle(rig.peer, '{"cmd": "nope"}')["error"]
    assert not handle(rig.peer, "[1]")["ok"]


def test_restore_puts_the_plant_back_at_its_start_pose() -> None:
    """`restore` hands the next master a plant at its start pose: a peer shared by several tests
    must not pass one test's final pose (tool pressed into the table) to the next, which would
    then trip the force ceiling before it moved."""
    from irb6_hil.sim.peer_control import handle

    rig = Rig()
    rig.world = SimWorld(FakePlant(1 / 120), 1 / 120, restart=lambda: FakePlant(1 / 120))
    rig.peer.close()
    rig.peer = StrictBusPeer(rig.config, rig.world, clock=rig.clock).open()
    try:
        start = np.array(rig.world.plant.motor_position_rad)
        rig.world.step(np.full(5, 3.0))
        assert not np.array_equal(rig.world.plant.motor_position_rad, start)
        assert handle(rig.peer, '{"cmd": "restore"}') == {"ok": True}
        assert np.array_equal(rig.world.plant.motor_position_rad, start)
    finally:
        rig.close()


def test_a_world_without_a_restart_factory_says_so() -> None:
    """Restarting a world made without a factory is refused with a message, not a crash."""
    world = SimWorld(FakePlant(1 / 120), 1 / 120)
    with pytest.raises(DriverInitError, match="without a way to restart"):
        world.restart_plant()


@pytest.mark.parametrize(("option", "state"), [(1, "fault"), (3, "quick_stop_active")])
def test_rpdo_deadline_monitoring(rig: Rig, option: int, state: str) -> None:
    """CiA 301 7.5.2.35: RPDO1's event timer (0x1400 sub 5) is a deadline for an RPDO. At its
    default 0 nothing is monitored; once set, monitoring begins with the next valid RPDO1 (a frame
    of another length does not count); in NMT operational a gap past the deadline is an RPDO
    timeout, EMCY 0x8250 (CiA 301 table 21), with the drive's communication-error reaction 0x6007
    (CiA 402 6.1.1), once per loss; only that drive."""
    drivers = rig.daemon(consumer_heartbeat_ms=0)  # no deadline written, no heartbeat watch
    node = drivers.actuator._nodes[1]  # type: ignore[attr-defined]  # the daemon's SDO client
    drive = rig.peer.strict_drives[1]
    rig.cycles(2)
    rig.clock.now += 10.0
    rig.peer.check_rpdo_deadlines()
    assert rig.peer.report()[1]["state"] == "operation_enabled"  # event timer 0: no deadline
    node.sdo[0x1400][5].raw = 25
    node.sdo[0x6007].raw = option
    rig.clock.now += 10.0
    rig.peer.check_rpdo_deadlines()
    assert rig.peer.report()[1]["state"] == "operation_enabled"  # no RPDO since it was set
    rig.send(cia402.RPDO1_BASE + 2, b"\x0f\x00")  # 2 bytes: not the mapped 6
    assert not _wait(lambda: drive.rpdo_armed, 0.2)
    rig.cycles(1)
    assert _wait(lambda: drive.rpdo_armed)
    rig.drain()
    rig.clock.now += 0.025
    rig.peer.check_rpdo_deadlines()
    assert rig.peer.report()[1]["state"] == "operation_enabled"  # at the deadline, not past it
    rig.clock.now += 0.002
    rig.peer.check_rpdo_deadlines()
    report = rig.peer.report()
    assert report[1]["state"] == state
    reaction = "fault" if option == 1 else "quick stop"
    assert (
        report[1]["stop_causes"][-1]
        == f"RPDO timeout (RPDO1, 25 ms): 0x6007 = {option} ({reaction})"
    )
    emcy = rig.frames(cia402.EMCY_BASE + 2)
    assert [int.from_bytes(frame[:2], "little") for frame in emcy] == [0x8250]
    assert emcy[0][2] == 0x11  # error register: generic + communication
    rig.clock.now += 1.0
    rig.peer.check_rpdo_deadlines()
    assert len(report[1]["events"]) == len(rig.peer.report()[1]["events"])  # once per loss
    assert all(d["state"] == "operation_enabled" for i, d in enumerate(report) if i != 1)


def test_malformed_pdo_injection(rig: Rig) -> None:
    """The pipe's malformed_pdo sends one TPDO of the wrong length as that drive (a PDO length
    error, CiA 301 7.2.2): the backend latches BAD_FRAME naming the COB-ID and the length;
    requests for the mapped length or an unknown PDO are refused with the reason."""
    from irb6_hil.sim.peer_control import handle

    drivers = rig.daemon()
    rig.cycles(2)
    rig.drain()
    reply = handle(rig.peer, '{"cmd": "malformed_pdo", "axis": 3, "length": 2}')
    assert reply["ok"] and reply["cob_id"] == cia402.TPDO1_BASE + 4, reply
    assert rig.frames(cia402.TPDO1_BASE + 4)[0] == b"\x01\x02"
    rig.cycles(1)
    status = drivers.actuator.status
    assert status.faults & ActuatorFault.BAD_FRAME, status
    assert "COB-ID 0x184: 2 bytes" in status.reason
    refused = [
        ('{"cmd": "malformed_pdo", "axis": 0, "length": 6}', "not 6 (the tpdo1 mapping)"),
        ('{"cmd": "malformed_pdo", "axis": 0, "pdo": "tpdo2", "length": 4}', "not 4"),
        ('{"cmd": "malformed_pdo", "axis": 0, "pdo": "rpdo1"}', "'pdo' must be one of"),
        ('{"cmd": "malformed_pdo", "axis": 0, "length": "x"}', "'length' must be a number"),
        ('{"cmd": "malformed_pdo", "axis": 9}', "'axis' must be 0..4"),
    ]
    for line, message in refused:
        answer = handle(rig.peer, line)
        assert not answer["ok"] and message in answer["error"], (line, answer)


def test_history_of_applied_targets(rig: Rig) -> None:
    """The pipe's history gives, per drive, the controlword and target velocity applied at each
    SYNC, consecutive SYNC numbers, newest last (what the category 1 test reads a ramp from)."""
    from irb6_hil.sim.peer_control import handle

    rig.daemon()
    rig.cycles(4)
    rig.cycles(1)  # its read waits for the answers to the SYNCs before
    drives = handle(rig.peer, '{"cmd": "history"}')["drives"]
    assert len(drives) == 5
    counts = round(V[1] * rig.peer._counts_per_rad)  # the setpoint in the drive's counts/s
    moving = [entry for entry in drives[1] if tuple(entry[1:]) == (0x000F, counts)]
    numbers = [entry[0] for entry in moving]
    assert len(numbers) >= 4 and numbers == list(range(numbers[0], numbers[0] + len(numbers)))
    assert drives[1][-1] == moving[-1]  # newest last


def test_cli_options_reach_the_drives() -> None:
    """`irb6-hil sim-peer --strict` passes the unit, prefix, encoder and gear options to every
    drive's 0x60A9, 0x608F/0x6090 and 0x6091 (CiA 402-2 factor group)."""
    from irb6_hil.cli import build_parser
    from irb6_hil.commands.sim_peer import _make_peer

    argv = ["sim-peer", "--strict", "--velocity-unit", "rpm", "--velocity-prefix", "-3"]
    argv += ["--encoder-counts", "4096", "--gear-ratio", "10", "1"]
    args = build_parser().parse_args(argv)
    config = config_with({"force_sensor": "can", "actuator": "can", "can": can_settings()})
    peer = _make_peer(args, config, SimWorld(FakePlant(1 / 120), 1 / 120))
    drive = peer.strict_drives[0]
    assert drive.od_value(0x60A9) == 0xFDB44700
    assert (drive.od_value(0x608F, 1), drive.od_value(0x6090, 1)) == (4096, 4096)
    assert (drive.od_value(0x6091, 1), drive.od_value(0x6091, 2)) == (10, 1)
