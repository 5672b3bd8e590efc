"""The per-cycle records and status flags of the driver contracts (see :mod:`.base`)."""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
ClockNs = Callable[[], int]


class SensorStatus(enum.IntFlag):
    """Health flags of one force sample; ``OK`` (no flag) means the wrench may be used."""

    OK = 0
    STALE = enum.auto()  # no new data for ``stale_after_reads`` reads
    SATURATED = enum.auto()  # a channel at its converter's or the sensor's saturation
    WATCHDOG = enum.auto()  # the sensor electronics report a watchdog
    OUT_OF_RANGE = enum.auto()  # |value| beyond range_factor x full scale
    NONFINITE = enum.auto()  # NaN or infinity in the wrench
    SENSOR_ERROR = enum.auto()  # other error bits (memory, calibration CRC, sensor changed)
    DECODE_ERROR = enum.auto()  # bytes that could not be decoded into a sample
    IO_ERROR = enum.auto()  # the read itself failed (bus, memory map)
    DROPPED = enum.auto()  # this cycle's sample was lost; the previous values are repeated


class ActuatorFault(enum.IntFlag):
    """Latched actuator faults; cleared only by a successful ``enable()``."""

    NONE = 0
    DRIVE_FAULT = enum.auto()  # the drive reports a fault (statusword bit 3, injected fault)
    HEARTBEAT_LOST = enum.auto()  # no heartbeat within the consumer timeout
    FEEDBACK_MISSING = enum.auto()  # no feedback (TPDO) for N cycles
    EMCY = enum.auto()  # an emergency message
    BAD_FRAME = enum.auto()  # a frame with the wrong length for its COB-ID
    UNKNOWN_COB_ID = enum.auto()  # a frame nobody on this bus should send
    BUS_ERROR = enum.auto()  # error frames or a python-can error on receive or send
    BUS_OFF = enum.auto()  # the controller went bus-off
    NMT_STATE = enum.auto()  # a node left OPERATIONAL or rebooted
    STATE_LOST = enum.auto()  # a drive left "operation enabled" on its own
    IO_ERROR = enum.auto()  # any other driver error during a cycle


class DriveState(enum.Enum):
    """Lifecycle and power state of an actuator as its driver sees it."""

    CLOSED = "closed"
    DISABLED = "disabled"
    ENABLED = "enabled"
    QUICK_STOP = "quick_stop"
    FAULT = "fault"


@dataclass(slots=True)
class ForceSample:
    """One force/torque sample in the sensor frame (N, N m), with its raw counts and health."""

    wrench: FloatArray  # (6,) Fx Fy Fz Mx My Mz
    raw: IntArray  # (6,) the counts the wrench was scaled from
    stamp_ns: int  # the driver's clock when the sample was taken
    fresh: bool  # new data since the previous read
    status: SensorStatus
    reason: str  # "" when status is OK

    @property
    def ok(self) -> bool:
        """True when no health flag is set."""
        return self.status == SensorStatus.OK


@dataclass(slots=True)
class MotorState:
    """Motor positions and velocities (rad, rad/s, motor side) and the actuator's health."""

    position_rad: FloatArray  # (n,)
    velocity_rad_s: FloatArray  # (n,)
    stamp_ns: int
    fresh: bool  # feedback of this cycle (False: the last values are repeated)
    enabled: bool
    fault: bool
    reason: str  # the first latched fault's reason, "" without a fault


@dataclass(slots=True, frozen=True)
class ActuatorStatus:
    """A snapshot of the actuator's state for the supervisor and the status socket."""

    state: DriveState
    faults: ActuatorFault
    reason: str
    cycles: int  # read() calls since open
    ttl_expiries: int  # times the local time-to-live check commanded zero
