"""One CAN bus shared by the CAN actuator and the CAN force sensor: bus, canopen network, SYNC.

The link opens the python-can bus and a ``canopen.Network`` on it (SDO, NMT and PDO set-up go
through canopen), and adds itself as a python-can listener that sees every received frame first.
Every COB-ID the configuration expects is in one table, built at open, with its length and an
optional handler:

* an error frame: counted, a fault once past ``error_frames_tolerated`` (bus-off always is one);
* a COB-ID outside the table (or a remote or extended frame): counted and logged at a bounded
  rate (:mod:`.unknown`), or UNKNOWN_COB_ID with ``unknown_frames: trip``;
* a frame of the wrong length for its COB-ID: BAD_FRAME; a handler's DecodeError likewise;
* a receive error from python-can: BUS_ERROR; the receive thread retries every 10 ms (handled in
  ``Listener.on_error``, so python-can neither stops nor spins).

SYNC keeps the period written to 0x1006 from the first one on. In the loop the scheduler's
absolute deadlines space them; the sequences the driver runs by itself between loop cycles
(start-up, enable, fault reset, reconfiguring a rebooted drive, close) send theirs ``paced``: one
period after the previous SYNC on the monotonic clock, never sooner, so a drive that checks SYNC
against its cycle time does not see a burst. With ``clock: sync`` (the simulated peer in lock-step,
whose time is the SYNC count) nothing is paced.

Faults go to ``fault_sink`` (the actuator's latch) and, for the bus as a whole, to ``bus_fault`` so
a force sensor on the same bus reports them too. Per-cycle frames (RPDOs, SYNC) are sent straight on
the bus with prebuilt messages; a send error is a BUS_ERROR fault, never an exception.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can
import canopen
import structlog

from irb6_hil.drivers.base import ActuatorFault
from irb6_hil.drivers.can import cia402, frames
from irb6_hil.drivers.can.bus import open_bus
from irb6_hil.drivers.can.unknown import UnknownFrames, describe
from irb6_hil.drivers.can_config import CanConfig
from irb6_hil.errors import DecodeError, DriverInitError

Handler = Callable[[bytearray], None]
FaultSink = Callable[[ActuatorFault, str], None]
BusFactory = Callable[[], can.BusABC]
ANY_LENGTH = -1
_RECEIVE_RETRY_S = 0.01
_RECEIVE_POLL_S = 0.05
_log = structlog.get_logger(__name__)


def expected_cob_ids(config: CanConfig) -> dict[int, int]:
    """COB-ID -> frame length of everything that may legitimately arrive on this bus."""
    table: dict[int, int] = {}
    for node in config.node_ids:
        table[cia402.EMCY_BASE + node] = frames.EMCY.size
        table[cia402.TPDO1_BASE + node] = frames.TPDO1.size
        table[cia402.TPDO2_BASE + node] = frames.TPDO2.size
        table[cia402.SDO_TX_BASE + node] = 8
        table[cia402.HEARTBEAT_BASE + node] = 1
    table[config.sensor.force_id] = frames.SENSOR.size
    table[config.sensor.moment_id] = frames.SENSOR.size
    for cob_id in config.extra_cob_ids:
        table[cob_id] = ANY_LENGTH
    return table


@dataclass(slots=True)
class _Route:
    """Where frames of one COB-ID go."""

    length: int
    handler: Handler | None = None
    on_bad: Callable[[str], None] | None = None  # a malformed frame; None: the actuator's fault
    pending: tuple[bytearray, int] | None = None  # a frame that came before its handler


class CanLink(can.Listener):
    """The bus, the network and the frame table. Handlers run in python-can's receive thread."""

    def __init__(
        self,
        config: CanConfig,
        period_s: float,
        bus_factory: BusFactory | None = None,
        *,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
    ):
        self.config = config
        self._monotonic_ns, self._sleep = monotonic_ns, sleep
        self._pace = config.clock == "monotonic"
        self._last_sync_ns: int | None = None  # when the last SYNC went out (its slot, if paced)
        self.period_ns = round(period_s * 1e9)
        self._bus_factory = bus_factory
        self.bus: can.BusABC | None = None
        self.network: canopen.Network | None = None
        self.cond = threading.Condition()
        self.sync_count = 0
        self.sync_sent = False  # the last SYNC left this node: answers may come
        self._table = {cob: _Route(length) for cob, length in expected_cob_ids(config).items()}
        self._sync = can.Message(arbitration_id=cia402.SYNC_COB_ID, data=b"", is_extended_id=False)
        self._sync_clock = config.clock == "sync"
        self._error_frames = 0
        self.unknown = UnknownFrames()
        self._trip_unknown = config.unknown_frames == "trip"
        self.fault_sink: FaultSink | None = None
        self.bus_fault = ""
        self._reported = ActuatorFault.NONE  # reported since the last rearm(): report once
        self.users = 0

    # Lifecycle.
    def open(self) -> None:
        """Open the bus and start reception (may block briefly)."""
        config = self.config
        try:
            if self._bus_factory is not None:
                self.bus = self._bus_factory()
            else:
                self.bus = open_bus(config.interface, config.channel, config.bitrate)
        except (can.CanError, OSError, ValueError, ImportError) as err:
            raise DriverInitError(
                f"can: cannot open {config.interface} channel {config.channel!r}: {err}"
            ) from err
        network = canopen.Network(self.bus)
        network.NOTIFIER_CYCLE = _RECEIVE_POLL_S  # how long close() may wait for the receive thread
        listeners: list[Any] = network.listeners
        listeners.append(self)
        network.connect()
        self.network = network

    def close(self) -> None:
        """Stop reception and shut the bus down. Safe to call twice."""
        network, self.network = self.network, None
        if network is not None:
            network.disconnect()
        elif self.bus is not None:
            self.bus.shutdown()
        self.bus = None

    def clock_ns(self) -> int:
        """Driver time: SYNC count x period with the simulated peer, else the monotonic clock."""
        if self._sync_clock:
            return self.sync_count * self.period_ns
        return self._monotonic_ns()

    def attach(
        self,
        cob_id: int,
        handler: Handler | None,
        on_bad: Callable[[str], None] | None = None,
    ) -> None:
        """Route frames of an expected COB-ID to ``handler`` (called in the receive thread).

        A frame of this COB-ID that answered the current SYNC before the handler existed is handed
        over at once (the sensor attaches after the actuator's first SYNC).
        """
        with self.cond:
            route = self._table[cob_id]
            route.handler, route.on_bad = handler, on_bad
            pending, route.pending = route.pending, None
        if handler is not None and pending is not None and pending[1] == self.sync_count:
            handler(pending[0])

    # Faults.
    def fault(self, flag: ActuatorFault, reason: str, bus_wide: bool = False) -> None:
        """Report a fault to the actuator's latch (and to the sensor when it concerns the bus),
        once per kind until ``rearm()``."""
        if bus_wide and not self.bus_fault:
            self.bus_fault = reason
        sink = self.fault_sink
        if sink is not None and not self._reported & flag:
            self._reported |= flag
            sink(flag, reason)

    def rearm(self) -> None:
        """The actuator cleared its latch (enable): report every kind of fault again."""
        self._reported = ActuatorFault.NONE
        self.bus_fault = ""

    def bus_state_fault(self) -> None:
        """Poll python-can's bus state once per cycle: ERROR means bus-off."""
        bus = self.bus
        if bus is not None and bus.state is can.BusState.ERROR:
            self.fault(ActuatorFault.BUS_OFF, "CAN controller is bus-off", bus_wide=True)

    # python-can Listener.
    def on_message_received(self, msg: can.Message) -> None:
        """Validate and route one frame (receive thread)."""
        if msg.is_error_frame:
            self._on_error_frame(msg)
            return
        route = None
        if not (msg.is_remote_frame or msg.is_extended_id):
            route = self._table.get(msg.arbitration_id)
        if route is None:
            self._unknown_frame(msg)
            return
        length, handler = route.length, route.handler
        if length != ANY_LENGTH and len(msg.data) != length:
            self._bad(
                route, f"COB-ID {msg.arbitration_id:#05x}: {len(msg.data)} bytes, not {length}"
            )
            return
        if handler is None:
            route.pending = (msg.data, self.sync_count)
            return
        try:
            handler(msg.data)
        except DecodeError as err:
            self._bad(route, f"COB-ID {msg.arbitration_id:#05x}: {err}")

    def _unknown_frame(self, msg: can.Message) -> None:
        due = self.unknown.note(msg.arbitration_id)
        if self._trip_unknown:
            if self._reported & ActuatorFault.UNKNOWN_COB_ID:
                return  # already latched: no string building per frame in a flood
            kind = "remote frame" if msg.is_remote_frame else "frame"
            self.fault(
                ActuatorFault.UNKNOWN_COB_ID,
                f"unknown {kind} with COB-ID {msg.arbitration_id:#05x}",
            )
        elif due is not None:
            _log.warning(
                "can: frames with COB-IDs nothing here expects (counted, not a fault)",
                frames=describe(due),
                total=self.unknown.total,
            )

    def _bad(self, route: _Route, reason: str) -> None:
        if route.on_bad is not None:
            route.on_bad(reason)
        else:
            self.fault(ActuatorFault.BAD_FRAME, reason)

    def _on_error_frame(self, msg: can.Message) -> None:
        bus_off, description = frames.decode_error_frame(msg.arbitration_id, msg.data)
        self._error_frames += 1
        if bus_off:
            self.fault(ActuatorFault.BUS_OFF, description, bus_wide=True)
        elif self._error_frames > self.config.error_frames_tolerated:
            self.fault(ActuatorFault.BUS_ERROR, description, bus_wide=True)

    def on_error(self, exc: Exception) -> None:
        """python-can's receive failed: latch BUS_ERROR; retry reception after a pause."""
        self.fault(ActuatorFault.BUS_ERROR, f"CAN receive failed: {exc}", bus_wide=True)
        network = self.network
        if network is not None and network.notifier is not None:
            network.notifier.exception = None  # handled here; canopen must not re-raise it
        time.sleep(_RECEIVE_RETRY_S)  # the receive thread only, never the loop

    def stop(self) -> None:
        """Listener protocol; nothing to release."""

    def receive_threads(self) -> list[threading.Thread]:
        """python-can's receive threads of this link (none before open or with an fd reader)."""
        network = self.network
        notifier = network.notifier if network is not None else None
        readers = getattr(notifier, "_readers", []) if notifier is not None else []
        return [r for r in readers if isinstance(r, threading.Thread)]

    # Sending (loop thread).
    def send(self, msg: can.Message) -> bool:
        """Send one frame; a failure is a BUS_ERROR fault. Real-time."""
        bus = self.bus
        if bus is None:
            return False
        try:
            bus.send(msg)
        except (can.CanError, OSError) as err:
            self.fault(ActuatorFault.BUS_ERROR, f"CAN send failed: {err}", bus_wide=True)
            return False
        return True

    def send_sync(self, paced: bool = False) -> None:
        """One SYNC: the cycle's tick. TPDOs that arrive from now on answer this SYNC. ``paced``
        (outside the loop): not before one period after the previous SYNC (sleeps until then)."""
        now = self._monotonic_ns()
        last = self._last_sync_ns
        if paced and self._pace and last is not None and now < last + self.period_ns:
            self._sleep((last + self.period_ns - now) / 1e9)
            now = last + self.period_ns  # its slot: a late wake-up does not shift the next one
        self._last_sync_ns = now
        with self.cond:
            self.sync_count += 1
        self.sync_sent = self.send(self._sync)

    def wait(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Wait (bounded) until ``done()`` holds; handlers notify after every update. Does not wait
        when the last SYNC could not be sent (no answer can come)."""
        with self.cond:
            return self.cond.wait_for(done, timeout_s if self.sync_sent else 0.0)
