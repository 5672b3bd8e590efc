"""The bus peer: the five CiA 402 drives, the CAN force sensor and the plant on one CAN bus.

Each drive is a canopen ``LocalNode`` with the project's EDS (SDO server, NMT slave, PDO maps as the
daemon configures them by SDO) and a CiA 402 power state machine driven by the controlword. The peer
advances simulated time by exactly one period on every SYNC frame, never on a timer, so a run gives
the same numbers on a fast host and in a slow emulated guest:

  SYNC -> each drive applies its last RPDO (controlword, target velocity) -> the plant steps once
  with the velocities of the drives in "operation enabled" (zero otherwise, or after the setpoint's
  time to live, or ramping down in a quick stop) -> TPDOs with statusword, velocity and position ->
  the force and moment frames -> a heartbeat every ``0x1017`` ms of simulated time.

It runs in its own process (``irb6-hil sim-peer``) on SocketCAN, or in the daemon's process on
python-can's virtual bus (tests, ``drivers.can.in_process_peer``). Fault hooks let a schedule or a
test inject drive faults, lost heartbeats, missing TPDOs, EMCY, malformed or unknown frames and
error frames.
"""

from __future__ import annotations

import math
import threading
from typing import TYPE_CHECKING, Any, cast

import can
import canopen
import numpy as np
from canopen.nmt import NmtSlave
from canopen.sdo.exceptions import SdoAbortedError

from irb6_hil.drivers.can import cia402, frames
from irb6_hil.drivers.can.bus import open_bus
from irb6_hil.errors import DriverInitError
from irb6_hil.sim.peer_sensor import PeerSensor
from irb6_hil.sim.world import SimWorld

if TYPE_CHECKING:
    from irb6_hil.sim.settings import SimSettings

_NMT_CODES = {"INITIALISING": 0x00, "STOPPED": 0x04, "OPERATIONAL": 0x05, "PRE-OPERATIONAL": 0x7F}
_ABORT_VALUE_RANGE = 0x06090030
_STANDSTILL_RAD_S = 1.0  # motor speed that ends a quick stop


class _SyncHeartbeat(NmtSlave):
    """canopen's NMT slave without its heartbeat timer thread: the peer sends heartbeats on SYNC."""

    heartbeat_ms = 0

    def start_heartbeat(self, heartbeat_time_ms: int) -> None:
        self.heartbeat_ms = heartbeat_time_ms

    def stop_heartbeat(self) -> None:
        self.heartbeat_ms = 0

    def update_heartbeat(self) -> None:
        """The next heartbeat carries the new state anyway."""


def _int32(value: float) -> int:
    return (int(value) + 0x8000_0000) % 0x1_0000_0000 - 0x8000_0000


class PeerDrive:
    """One simulated drive: its LocalNode, state machine and the values of its mapped objects."""

    def __init__(self, node_id: int, eds: str) -> None:
        self.node: Any = cast(Any, canopen.LocalNode(node_id, eds))  # partly annotated library
        self.node.nmt.__class__ = _SyncHeartbeat
        self.machine = cia402.DriveStateMachine()
        self.values: dict[int, int] = {cia402.CONTROLWORD: 0, cia402.TARGET_VELOCITY: 0}
        self.mode = 0
        self.last_rpdo_step = -(10**9)
        self.command_rad_s = 0.0
        self.maps_loaded = False
        self.heartbeat = True
        self.drop_tpdo = 0
        self.error_code = 0
        self.position_offset = 0  # encoder glitches, counts
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)

    def set_encoder(self, counts_per_rev: int) -> None:
        """The encoder behind 0x608F and 0x6090 (increments per motor revolution), as a drive
        commissioned for it reports them (CiA 402-2 factor group)."""
        store = self.node.data_store
        for index in (0x608F, 0x6090):
            store.setdefault(index, {})[1] = counts_per_rev.to_bytes(4, "little")
            store.setdefault(index, {})[2] = (1).to_bytes(4, "little")

    @property
    def mode_display(self) -> int:
        """0x6061 as the drive reports it."""
        return self.mode

    @property
    def statusword(self) -> int:
        """0x6041 as the drive reports it."""
        return self.machine.statusword

    def velocity_to_rad_s(self, value: int, counts_per_rad: float) -> float:
        """A velocity in the drive's unit (encoder counts/s here) -> rad/s."""
        return value / counts_per_rad

    def velocity_from_rad_s(self, rad_s: float, counts_per_rad: float) -> int:
        """rad/s -> the drive's velocity unit."""
        return round(rad_s * counts_per_rad)

    def position_counts(self, rad: float, counts_per_rad: float) -> float:
        """Motor angle -> position actual (encoder counts)."""
        return rad * counts_per_rad

    @property
    def nmt_code(self) -> int:
        return _NMT_CODES.get(self.node.nmt.state, 0x7F)

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        if index == cia402.STATUSWORD:
            return self.statusword
        if index == cia402.MODES_DISPLAY:
            return self.mode
        if index == cia402.ERROR_CODE:
            return self.error_code
        return self.values.get(index) if index in (0x6064, 0x606C) else None

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if index == cia402.MODES_OF_OPERATION:
            mode = int(od.decode_raw(data))
            if mode != cia402.MODE_CSV:
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
            self.mode = mode
        elif index in (cia402.CONTROLWORD, cia402.TARGET_VELOCITY):
            self.values[index] = int(od.decode_raw(data))

    def load_maps(self) -> None:
        """Read the PDO configuration the daemon wrote (on entering OPERATIONAL)."""
        self.node.rpdo.read()
        self.node.tpdo.read()
        self.maps_loaded = True

    def apply_rpdos(self, step: int) -> None:
        """Take the RPDOs received since the last SYNC; a wrong length is EMCY 0x8210."""
        for pdo_map in self.node.rpdo.map.values():
            if not (pdo_map.enabled and pdo_map.is_received):
                continue
            pdo_map.is_received = False
            if len(pdo_map.data) * 8 != pdo_map.length:
                self.node.emcy.send(cia402.EMCY_PDO_LENGTH, 0x11)
                continue
            for var in pdo_map.map:
                self.values[var.index] = int(var.raw)
            self.last_rpdo_step = step


class BusPeer:
    """The drives, the force sensor and the plant; see the module docstring."""

    def __init__(
        self,
        config: SimSettings,
        world: SimWorld,
        *,
        interface: str | None = None,
        channel: str | None = None,
        bus: can.BusABC | None = None,
        node_ids: tuple[int, ...] | None = None,
    ) -> None:
        can_config = config.drivers.can
        self._interface = interface or can_config.interface
        self._channel = channel or can_config.channel
        self._bitrate = can_config.bitrate
        self._bus = bus
        self._world = world
        self._ttl_steps = max(1, round(config.drivers.peer.setpoint_ttl_s / world.period_s))
        self._decel = config.drivers.peer.quick_stop_decel_rad_s2
        counts_per_rev = can_config.counts_per_rev or config.robot.motors.encoder_counts_per_rev
        self._counts_per_rad = counts_per_rev / (2.0 * math.pi)
        eds = str(can_config.eds_path())
        ids = can_config.node_ids if node_ids is None else node_ids
        motors = len(np.asarray(world.plant.motor_position_rad))
        if len(ids) != motors:
            raise DriverInitError(f"sim-peer: {len(ids)} drive node ids for {motors} motors")
        self.drives = [self._make_drive(node_id, eds) for node_id in ids]
        for drive in self.drives:
            drive.set_encoder(counts_per_rev)
        self.sensor_faults = PeerSensor(config, world.period_s)
        self._lock = threading.RLock()
        self.network: canopen.Network | None = None
        self.syncs = 0
        self.synced = threading.Condition()

    def _make_drive(self, node_id: int, eds: str) -> PeerDrive:
        return PeerDrive(node_id, eds)

    # Lifecycle.
    def open(self) -> BusPeer:
        """Connect, register the drives and boot them (boot-up message, then pre-operational)."""
        self._world.claim("bus peer")
        try:
            bus = self._bus or open_bus(self._interface, self._channel, self._bitrate)
        except (can.CanError, OSError, ValueError) as err:
            raise DriverInitError(
                f"sim-peer: cannot open {self._interface} {self._channel!r}: {err}"
            ) from err
        network = canopen.Network(bus)
        network.NOTIFIER_CYCLE = 0.05  # how long close() may wait for the receive thread
        for drive in self.drives:
            network.add_node(drive.node)
        network.subscribe(cia402.SYNC_COB_ID, self._on_sync)
        network.subscribe(cia402.NMT_COB_ID, self._on_nmt)
        network.connect()
        self.network = network
        for drive in self.drives:
            drive.node.nmt.send_command(0x81)  # reset: sends the boot-up message
            drive.node.nmt.send_command(0x80)  # pre-operational
        return self

    def close(self) -> None:
        """Disconnect. Safe to call twice."""
        network, self.network = self.network, None
        if network is not None:
            network.disconnect()
        self._world.release("bus peer")

    def __enter__(self) -> BusPeer:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def wait_syncs(self, count: int, timeout_s: float) -> bool:
        """Block until ``count`` SYNCs have been handled (tests, the CLI's progress)."""
        with self.synced:
            return self.synced.wait_for(lambda: self.syncs >= count, timeout_s)

    # Receive thread.
    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            for drive in self.drives:
                operational = drive.nmt_code == cia402.NMT_OPERATIONAL
                if operational and not drive.maps_loaded:
                    drive.load_maps()
                elif not operational:
                    drive.maps_loaded = False

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self._cycle()
        with self.synced:
            self.syncs += 1
            self.synced.notify_all()

    def _cycle(self) -> None:
        world, step = self._world, self._world.steps
        velocity = np.asarray(world.plant.motor_velocity_rad_s, dtype=np.float64)
        commands = np.zeros(len(self.drives))
        for axis, drive in enumerate(self.drives):
            if drive.maps_loaded:
                drive.apply_rpdos(step)
            standstill = drive.command_rad_s == 0.0 and abs(velocity[axis]) < _STANDSTILL_RAD_S
            drive.machine.update(drive.values[cia402.CONTROLWORD], standstill)
            commands[axis] = drive.command_rad_s = self._command(drive, step)
        world.step(commands)
        position = np.asarray(world.plant.motor_position_rad, dtype=np.float64)
        velocity = np.asarray(world.plant.motor_velocity_rad_s, dtype=np.float64)
        for axis, drive in enumerate(self.drives):
            counts = drive.position_counts(float(position[axis]), self._counts_per_rad)
            counts = math.floor(counts) + drive.position_offset
            drive.values[cia402.POSITION_ACTUAL] = _int32(counts)
            actual = drive.velocity_from_rad_s(float(velocity[axis]), self._counts_per_rad)
            drive.values[cia402.VELOCITY_ACTUAL] = _int32(actual)
            self._transmit(drive, world.steps)
        self._send_sensor(world)

    def _command(self, drive: PeerDrive, step: int) -> float:
        state = drive.machine.state
        if state is cia402.PowerState.OPERATION_ENABLED:
            if step - drive.last_rpdo_step > self._ttl_steps:
                return 0.0  # the setpoint's time to live ran out on the drive side
            target = drive.values[cia402.TARGET_VELOCITY]
            return drive.velocity_to_rad_s(target, self._counts_per_rad)
        if state is cia402.PowerState.QUICK_STOP_ACTIVE:
            ramp = self._decel * self._world.period_s
            return math.copysign(max(abs(drive.command_rad_s) - ramp, 0.0), drive.command_rad_s)
        return 0.0

    def _transmit(self, drive: PeerDrive, step: int) -> None:
        network = self.network
        if network is None or drive.nmt_code != cia402.NMT_OPERATIONAL or not drive.maps_loaded:
            self._heartbeat(drive, step)
            return
        if drive.drop_tpdo > 0:
            drive.drop_tpdo -= 1
        else:
            for pdo_map in drive.node.tpdo.map.values():
                every = pdo_map.trans_type or 0
                if pdo_map.enabled and 1 <= every <= 240 and step % every == 0:
                    for var in pdo_map.map:
                        var.raw = self._value(drive, var.index)
                    pdo_map.transmit()
        self._heartbeat(drive, step)

    def _value(self, drive: PeerDrive, index: int) -> int:
        if index == cia402.STATUSWORD:
            return drive.statusword
        return drive.values.get(index, 0)

    def _heartbeat(self, drive: PeerDrive, step: int) -> None:
        period_ms = drive.node.nmt.heartbeat_ms
        network = self.network
        if not (period_ms and drive.heartbeat and network is not None):
            return
        every = max(1, round(period_ms / 1000.0 / self._world.period_s))
        if step % every == 0:
            network.send_message(cia402.HEARTBEAT_BASE + drive.node.id, bytes([drive.nmt_code]))

    def _send_sensor(self, world: SimWorld) -> None:
        sensor, network = self.sensor_faults, self.network
        frames_out = sensor.update(
            np.asarray(world.plant.contact_wrench_sensor(), dtype=np.float64)
        )
        if network is not None:
            for cob_id, data in frames_out:
                network.send_message(cob_id, data)

    # Fault hooks (any thread).
    def inject_drive_fault(self, axis: int, code: int = cia402.EMCY_OVERCURRENT) -> None:
        """Drive ``axis`` faults: statusword fault bit and an EMCY with ``code``."""
        with self._lock:
            drive = self.drives[axis]
            drive.machine.fault()
            drive.error_code = code
        drive.node.emcy.send(code, 0x03)

    def clear_drive_fault(self, axis: int) -> None:
        """The cause is gone: a fault reset will now clear the drive."""
        with self._lock:
            self.drives[axis].machine.clear_fault()
            self.drives[axis].error_code = 0

    def set_heartbeat(self, axis: int, enabled: bool) -> None:
        """Stop (heartbeat_loss) or restart the heartbeat of ``axis``."""
        self.drives[axis].heartbeat = enabled

    def drop_tpdos(self, axis: int, cycles: int) -> None:
        """Send no TPDOs from ``axis`` for the next ``cycles`` SYNCs (drop_tpdo)."""
        self.drives[axis].drop_tpdo = cycles

    def send_emcy(self, axis: int, code: int, register: int = 0x01) -> None:
        """An EMCY from ``axis`` without a state change."""
        self.drives[axis].node.emcy.send(code, register)

    def restart_plant(self) -> None:
        """The plant back at its start pose, between two SYNCs."""
        with self._lock:
            self._world.restart_plant()

    def send_raw(self, cob_id: int, data: bytes) -> None:
        """Any frame (wrong length, unknown COB-ID) as it is."""
        if self.network is not None:
            self.network.send_message(cob_id, data)

    def send_malformed_pdo(self, axis: int, pdo: str = "tpdo1", length: int = 2) -> int:
        """One PDO of drive ``axis`` (``tpdo1`` or ``tpdo2``) with ``length`` bytes instead of
        its mapped length (a PDO length error, CiA 301 7.2.2); returns its COB-ID. ValueError
        for an unknown PDO or a length that is not malformed."""
        mapped = {"tpdo1": (cia402.TPDO1_BASE, 6), "tpdo2": (cia402.TPDO2_BASE, 4)}
        if pdo not in mapped:
            raise ValueError(f"'pdo' must be one of {', '.join(mapped)}, got {pdo!r}")
        base, right = mapped[pdo]
        if not 0 <= length <= 8 or length == right:
            raise ValueError(f"'length' must be 0..8 bytes and not {right} (the {pdo} mapping)")
        cob_id = base + int(self.drives[axis].node.id)
        self.send_raw(cob_id, bytes(range(1, length + 1)))
        return cob_id

    def send_error_frame(self, error_class: int = frames.CAN_ERR_BUSOFF) -> None:
        """An error frame as SocketCAN reports one (python-can: is_error_frame)."""
        network = self.network
        if network is not None and network.bus is not None:
            msg = can.Message(arbitration_id=error_class, is_error_frame=True, data=bytes(8))
            network.bus.send(msg)

    def freeze_sensor_counter(self, frozen: bool = True) -> None:
        """The sensor's frames keep coming with a counter that no longer advances."""
        self.sensor_faults.counter_frozen = frozen

    def drop_sensor_frames(self, cycles: int) -> None:
        """No force/moment frames for the next ``cycles`` SYNCs."""
        self.sensor_faults.drop = cycles

    fault_kinds = frozenset(
        {"drop_tpdo", "heartbeat_loss", "drive_fault", "encoder_glitch", "malformed_pdo"}
    )

    def inject(self, kind: str, axis: int | None, value: float | None, on: bool) -> bool:
        """Start (``on``) or end a scheduled drive fault (irb6_hil.sim.faults kinds)."""
        if kind not in self.fault_kinds:
            return False
        for index in range(len(self.drives)) if axis is None else (axis,):
            drive = self.drives[index]
            if kind == "drop_tpdo":
                drive.drop_tpdo = 10**9 if on else 0
            elif kind == "heartbeat_loss":
                drive.heartbeat = not on
            elif kind == "drive_fault":
                if on:
                    self.inject_drive_fault(index)
                else:
                    self.clear_drive_fault(index)  # the cause is gone; the fault stays latched
            elif kind == "malformed_pdo" and on:
                self.send_malformed_pdo(index, "tpdo1", int(value if value is not None else 2))
            elif kind == "encoder_glitch" and on:
                with self._lock:
                    drive.position_offset += int(value or 0)
        return True
