"""The strict bus peer: drives that do what CiA 301/402 say a drive does by default, nothing more.

The lenient :class:`~irb6_hil.sim.bus_peer.BusPeer` shares the backend's assumptions (a setpoint
time to live, mode 9 only, counts/s). This one does not help the master:

* No setpoint time to live: a drive in operation enabled keeps its last target velocity until a
  new RPDO, a state change or one of its own monitors stops it (CiA 402 6.1: the target is an
  object like any other; only the RPDO timeout or the heartbeat consumer end it).
* Consumer heartbeat 0x1016 (CiA 301 7.2.8.3.2.2 heartbeat protocol, 7.5.2.32): monitoring of a
  node starts with the first heartbeat received from it after the entry was written; a gap longer
  than the entry's time is a heartbeat event: EMCY 0x8130 (CiA 301 table 21, life guard or
  heartbeat error) and the abort connection option 0x6007 (CiA 402 6.1.1): 0 nothing, 1 fault,
  2 disable voltage, 3 quick stop. Nothing at all while 0x1016 is unwritten. The drive checks on
  its own clock, so it reacts also when the master is dead and no SYNC comes.
* RPDO deadline (CiA 301 7.5.2.35, see :mod:`.strict_drive`): a missed deadline is an RPDO
  timeout, EMCY 0x8250 (CiA 301 table 21), with the same 0x6007 reaction as a heartbeat event
  (CiA 301 leaves the reaction to the profile; drives apply their communication-error reaction).
* NMT reset node / communication (CiA 301 7.3.2.2.2): the object dictionary is re-initialised
  (the master's mapping, 0x1016, 0x1017, 0x1006, mode: all gone), then boot-up (0x700 + id, one
  byte 0x00, CiA 301 7.2.8.3.3) and pre-operational. A power cycle (``reboot``) does the same.
* EMCY (CiA 301 7.2.7): a fault sets the error register 0x1001 (bit 0 generic plus the class bit)
  and 0x603F and sends the code; a warning sets statusword bit 7 (CiA 402 6.1.2) and sends its code
  with an empty error register; when the cause is gone an error reset (code 0x0000) follows.
* Quick stop as 0x605A says (CiA 402 6.3, :mod:`~irb6_hil.sim.strict_machine`): the ramp of
  0x6085, then switch on disabled (options 1-4) or halted in quick stop active (5-8).
* Each drive remembers why it left operation enabled (``stop_causes``) and its power states SYNC
  by SYNC around a change (``trace``), for tests to assert on.
* SYNC intervals, measured on the drives' clock (``sync_intervals``): each drive in NMT
  operational takes its interpolation period 0x60C2 (CiA 402-2) as the cycle it expects SYNC on
  and counts the intervals more than ``SYNC_TOLERANCE`` away from it (``sync_deviations``), as
  drives that watch their SYNC do; a count, never a state change.

Optionally another node on the bus (heartbeat and a TPDO, as a second device would send).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from itertools import pairwise
from typing import TYPE_CHECKING, Any

import can

from irb6_hil.drivers.can import cia402
from irb6_hil.sim.bus_peer import BusPeer, PeerDrive
from irb6_hil.sim.strict_drive import (
    ABORT_CONNECTION,
    CONSUMER_HEARTBEAT,
    StrictDrive,
    StrictOptions,
)
from irb6_hil.sim.strict_machine import QUICK_STOP_DECELERATION, ramp_rad_s2

if TYPE_CHECKING:
    from irb6_hil.sim.settings import SimSettings
    from irb6_hil.sim.world import SimWorld

EMCY_HEARTBEAT = 0x8130  # life guard error or heartbeat error (CiA 301 table 21)
EMCY_RPDO_TIMEOUT = 0x8250  # RPDO timeout (CiA 301 table 21)
EMCY_ERROR_RESET = 0x0000
REGISTER_GENERIC = 0x01
REGISTER_COMMUNICATION = 0x10
_MONITOR_PERIOD_S = 0.005
SYNC_TOLERANCE = 0.1  # relative: an interval this far from 0x60C2 counts as a deviation
_SYNC_TIMES = 100_000  # the last SYNC times kept (about 14 minutes at 120 Hz)
_REACTIONS = {0: "no action", 1: "fault", 2: "disable voltage", 3: "quick stop"}


class _FrameListener(can.Listener):
    """Sees every frame first: when each node's heartbeat came (the drives' consumer) and each
    RPDO1 (their deadline monitoring)."""

    def __init__(
        self, on_heartbeat: Callable[[int], None], on_rpdo: Callable[[int, int], None]
    ) -> None:
        self._on_heartbeat = on_heartbeat
        self._on_rpdo = on_rpdo

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            return
        node = msg.arbitration_id - cia402.HEARTBEAT_BASE
        if 1 <= node <= 127 and len(msg.data) == 1:
            self._on_heartbeat(node)
        node = msg.arbitration_id - cia402.RPDO1_BASE
        if 1 <= node <= 127:
            self._on_rpdo(node, len(msg.data))

    def stop(self) -> None:
        """Listener protocol; nothing to release."""


class StrictBusPeer(BusPeer):
    """The bus peer with :class:`StrictDrive` drives and the behaviours of the module docstring."""

    def __init__(
        self,
        config: SimSettings,
        world: SimWorld,
        *,
        options: StrictOptions | None = None,
        other_node: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        **kwargs: Any,
    ) -> None:
        self.options = options or StrictOptions()
        self._clock = clock
        super().__init__(config, world, **kwargs)
        self.other_node = other_node
        self.silent: set[int] = set()  # node ids of drives that answer nothing (silence)
        self._heard: dict[int, float] = {}
        self._sync_times: deque[float] = deque(maxlen=_SYNC_TIMES)
        self._stop_monitor = threading.Event()
        self._monitor: threading.Thread | None = None

    def _make_drive(self, node_id: int, eds: str) -> PeerDrive:
        return StrictDrive(node_id, eds, self.options, self._clock)

    @property
    def strict_drives(self) -> list[StrictDrive]:
        """The drives, typed as what they are."""
        return [drive for drive in self.drives if isinstance(drive, StrictDrive)]

    # Lifecycle.
    def open(self) -> StrictBusPeer:
        """Boot the drives, listen to heartbeats, start the drives' consumer-heartbeat clock."""
        super().open()
        network = self.network
        assert network is not None
        listeners: list[Any] = network.listeners
        listeners.insert(0, _FrameListener(self._on_heartbeat, self._on_rpdo))
        if network.notifier is not None:
            network.notifier.add_listener(listeners[0])
        self._stop_monitor.clear()
        self._monitor = threading.Thread(target=self._watch, name="peer-consumer", daemon=True)
        self._monitor.start()
        return self

    def close(self) -> None:
        """Stop the consumer clock, then disconnect. Safe to call twice."""
        self._stop_monitor.set()
        monitor, self._monitor = self._monitor, None
        if monitor is not None:
            monitor.join(1.0)
        super().close()

    # Per SYNC.
    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        now = self._clock()  # before the TPDOs go out: the master is waiting for them
        with self._lock:
            self._note_sync(now)
        super()._on_sync(can_id, data, timestamp)

    def _note_sync(self, now: float) -> None:
        times = self._sync_times
        if times:
            interval = now - times[-1]
            for drive in self.strict_drives:
                expected = drive.interpolation_period_s
                operational = drive.nmt_code == cia402.NMT_OPERATIONAL
                if operational and abs(interval - expected) > SYNC_TOLERANCE * expected:
                    drive.sync_deviations += 1
        times.append(now)

    def sync_intervals(self) -> list[float]:
        """Seconds between consecutive SYNCs on the drives' clock, oldest first."""
        with self._lock:
            times = list(self._sync_times)
        return [later - earlier for earlier, later in pairwise(times)]

    def _command(self, drive: PeerDrive, step: int) -> float:
        """The target as it stands (no time to live), in the mode the drive displays."""
        state = drive.machine.state
        if state is cia402.PowerState.OPERATION_ENABLED:
            if drive.mode_display != cia402.MODE_CSV:
                return 0.0
            target = drive.values[cia402.TARGET_VELOCITY]
            return drive.velocity_to_rad_s(target, self._counts_per_rad)
        if state is cia402.PowerState.QUICK_STOP_ACTIVE and isinstance(drive, StrictDrive):
            deceleration = drive.od_value(QUICK_STOP_DECELERATION)
            decel = ramp_rad_s2(
                drive.quick_stop_option(), deceleration, self._counts_per_rad, self._decel
            )
            ramp = decel * self._world.period_s
            return math.copysign(max(abs(drive.command_rad_s) - ramp, 0.0), drive.command_rad_s)
        return super()._command(drive, step)

    def _cycle(self) -> None:
        before = [drive.machine.state for drive in self.drives]
        super()._cycle()
        for drive, old in zip(self.strict_drives, before, strict=True):
            state = drive.machine.state
            if state is not old or state is cia402.PowerState.QUICK_STOP_ACTIVE:
                word = drive.values[cia402.CONTROLWORD]
                drive.trace.append((self.syncs + 1, state.name.lower(), word, drive.command_rad_s))
            values = drive.values
            drive.history.append(
                (self.syncs + 1, values[cia402.CONTROLWORD], values[cia402.TARGET_VELOCITY])
            )
            if old is cia402.PowerState.OPERATION_ENABLED and not drive.machine.drives_motor:
                word = drive.values[cia402.CONTROLWORD]
                drive.stop_causes.append(
                    f"sync {self.syncs + 1}: {drive.machine.state.name.lower()} "
                    f"(controlword {word:#06x})"
                )
        self._send_other_node()

    def _send_other_node(self) -> None:
        network, node = self.network, self.other_node
        if network is None or node is None:
            return
        network.send_message(cia402.TPDO1_BASE + node, bytes(4))
        if self._world.steps % 12 == 0:
            network.send_message(cia402.HEARTBEAT_BASE + node, bytes([cia402.NMT_OPERATIONAL]))

    # NMT.
    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) == 2 and data[0] in (0x81, 0x82):
            for drive in self.strict_drives:
                if data[1] in (0, drive.node.id) and drive.node.id not in self.silent:
                    self._boot(drive, communication_only=data[0] == 0x82)
        super()._on_nmt(can_id, data, timestamp)

    def _boot(self, drive: StrictDrive, communication_only: bool) -> None:
        """Re-initialise, announce boot-up, enter pre-operational (CiA 301 7.3.2.2.2)."""
        with self._lock:
            drive.reinitialise(communication_only)
            what = "reset communication" if communication_only else "reset node"
            drive.events.append(f"boot-up after {what}")
            drive.node.nmt.send_command(0x81)  # state INITIALISING: sends the boot-up frame
            drive.node.nmt.send_command(0x80)

    def reboot(self, axis: int) -> None:
        """Power-cycle drive ``axis``: everything the master configured is lost."""
        drive = self.strict_drives[axis]
        with self._lock:
            if drive.machine.drives_motor:
                drive.stop_causes.append(f"sync {self.syncs}: power cycle")
        self._boot(drive, communication_only=False)

    def silence(self, axis: int) -> None:
        """Drive ``axis`` falls silent for good (unpowered, wrong bitrate or node id): no SDO
        answers, no NMT reaction, no heartbeat, no TPDOs."""
        drive, network = self.strict_drives[axis], self.network
        with self._lock:
            self.silent.add(drive.node.id)
            drive.heartbeat = False
            drive.drop_tpdo = 10**9
        if network is not None:
            network.unsubscribe(drive.node.sdo.rx_cobid, drive.node.sdo.on_request)
            network.unsubscribe(cia402.NMT_COB_ID, drive.node.nmt.on_command)

    def forget(self) -> None:
        """Clear every drive's record of stop causes and events (a new test begins)."""
        with self._lock:
            for drive in self.strict_drives:
                drive.stop_causes.clear()
                drive.events.clear()
                drive.trace.clear()
                drive.history.clear()
                drive.heartbeat_stop_s = None
                drive.sync_deviations = 0
            self._sync_times.clear()

    # Consumer heartbeat.
    def _on_heartbeat(self, node: int) -> None:
        now = self._clock()
        with self._lock:
            self._heard[node] = now
            for drive in self.strict_drives:
                entry = drive.od_value(CONSUMER_HEARTBEAT, 1)
                if entry and (entry >> 16) & 0xFF == node:
                    drive.consumer_armed = True

    def _watch(self) -> None:
        while not self._stop_monitor.wait(_MONITOR_PERIOD_S):
            self.check_consumers()
            self.check_rpdo_deadlines()

    # RPDO deadline.
    def _on_rpdo(self, node: int, length: int) -> None:
        now = self._clock()
        with self._lock:
            for drive in self.strict_drives:
                if drive.node.id == node:
                    drive.rpdo_received(now, length)

    def check_rpdo_deadlines(self) -> None:
        """One look at every drive's RPDO deadline (the monitor thread; tests call it)."""
        now = self._clock()
        with self._lock:
            for drive in self.strict_drives:
                deadline_ms = drive.rpdo_deadline_missed(now)
                if deadline_ms:
                    what = f"RPDO timeout (RPDO1, {deadline_ms} ms)"
                    self._communication_event(drive, EMCY_RPDO_TIMEOUT, what)

    def check_consumers(self) -> None:
        """One look at every drive's consumer heartbeat (the monitor thread; tests call it)."""
        now = self._clock()
        with self._lock:
            for drive in self.strict_drives:
                entry = drive.od_value(CONSUMER_HEARTBEAT, 1)
                node, period_ms = (entry >> 16) & 0xFF, entry & 0xFFFF
                if not (drive.consumer_armed and period_ms):
                    continue
                age = now - self._heard.get(node, now)
                if age > period_ms / 1000.0:
                    drive.consumer_armed = False  # one event per loss
                    self._heartbeat_event(drive, node, period_ms)

    def _heartbeat_event(self, drive: StrictDrive, node: int, period_ms: int) -> None:
        what = f"consumer heartbeat timeout (node {node}, {period_ms} ms)"
        if self._communication_event(drive, EMCY_HEARTBEAT, what):
            drive.heartbeat_stop_s = self._clock()

    def _communication_event(self, drive: StrictDrive, code: int, what: str) -> bool:
        """The 0x6007 reaction to a communication error, its EMCY; True if it stopped the
        motor (the drive left operation enabled)."""
        option = drive.od_value(ABORT_CONNECTION)
        machine, was = drive.machine, drive.machine.state
        if option == 1:  # an event, not a lasting cause: a fault reset clears it
            machine.state = cia402.PowerState.FAULT
            drive.error_code = code
            drive.error_register |= REGISTER_GENERIC | REGISTER_COMMUNICATION
        elif option == 2 and was in _POWERED:
            machine.state = cia402.PowerState.SWITCH_ON_DISABLED
        elif option == 3 and was is cia402.PowerState.OPERATION_ENABLED:
            machine.state = cia402.PowerState.QUICK_STOP_ACTIVE
        reaction = _REACTIONS.get(option, f"manufacturer option {option}")
        cause = f"{what}: 0x6007 = {option} ({reaction})"
        stopped = was is cia402.PowerState.OPERATION_ENABLED and not machine.drives_motor
        if stopped:
            drive.stop_causes.append(cause)
        drive.events.append(cause)
        drive.node.emcy.send(code, REGISTER_GENERIC | REGISTER_COMMUNICATION)
        return stopped

    # Faults and warnings (CiA 301 7.2.7, CiA 402 6.1.2).
    def inject_drive_fault(self, axis: int, code: int = cia402.EMCY_OVERCURRENT) -> None:
        """A device fault: fault reaction, error register, 0x603F, EMCY with the code."""
        drive = self.strict_drives[axis]
        register = REGISTER_GENERIC | _class_bit(code)
        with self._lock:
            if drive.machine.drives_motor:
                drive.stop_causes.append(f"sync {self.syncs}: device fault {code:#06x}")
            drive.machine.fault()
            drive.error_code = code
            drive.error_register = register
        drive.node.emcy.send(code, register)

    def warn(self, axis: int, code: int) -> None:
        """A warning: statusword bit 7 and an EMCY with an empty error register; no state change."""
        drive = self.strict_drives[axis]
        with self._lock:
            drive.warning = True
        drive.node.emcy.send(code, 0x00)

    def clear_drive_fault(self, axis: int) -> None:
        """The cause is gone: error register cleared, EMCY error reset; the fault stays latched
        until a fault reset."""
        drive = self.strict_drives[axis]
        with self._lock:
            drive.machine.clear_fault()
            drive.warning = False
            drive.error_code = drive.error_register = 0
        drive.node.emcy.send(EMCY_ERROR_RESET, 0x00)

    def history(self) -> list[list[tuple[int, int, int]]]:
        """Per drive, (SYNC, controlword, target velocity) for the last SYNCs, oldest first."""
        with self._lock:
            return [list(drive.history) for drive in self.strict_drives]

    def report(self) -> list[dict[str, Any]]:
        """Each drive as the test sees it: NMT state, power state, targets, causes."""
        with self._lock:
            return [_describe(drive) for drive in self.strict_drives]


_POWERED = (
    cia402.PowerState.READY_TO_SWITCH_ON,
    cia402.PowerState.SWITCHED_ON,
    cia402.PowerState.OPERATION_ENABLED,
    cia402.PowerState.QUICK_STOP_ACTIVE,
)
_CLASS_BITS = {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10}  # current, voltage, temperature, comm.


def _class_bit(code: int) -> int:
    """Error register bit of an EMCY code's class (CiA 301 7.5.2.2 and table 21)."""
    return _CLASS_BITS.get(code >> 12, 0x80)  # other classes: manufacturer-specific bit 7


def _describe(drive: StrictDrive) -> dict[str, Any]:
    return {
        "node": drive.node.id,
        "nmt": drive.node.nmt.state,
        "state": drive.machine.state.name.lower(),
        "statusword": drive.statusword,
        "mode_display": drive.mode_display,
        "target_velocity": drive.values.get(cia402.TARGET_VELOCITY, 0),
        "consumer_heartbeat": drive.od_value(CONSUMER_HEARTBEAT, 1),
        "abort_connection": drive.od_value(ABORT_CONNECTION),
        "rpdo_deadline_ms": drive.rpdo_deadline_ms,
        "heartbeat_producer_ms": drive.node.nmt.heartbeat_ms,
        "error_code": drive.error_code,
        "error_register": drive.error_register,
        "stop_causes": list(drive.stop_causes),
        "events": list(drive.events),
        "trace": list(drive.trace),
        "heartbeat_stop_s": drive.heartbeat_stop_s,
        "interpolation_period_s": drive.interpolation_period_s,
        "sync_deviations": drive.sync_deviations,
        "tpdo_cob_ids": [drive.od_value(0x1800 + n, 1) for n in range(3)],  # TPDO1-3, 0x18xx:01
    }
