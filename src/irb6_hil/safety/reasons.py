"""Reason codes of safety trips and names of clamping limits: the only place they are spelled.

A reason code says why the supervisor stopped the robot; it is logged with every trip, counted in
the status and recorded in the cycle log. A clamp name says which limit changed a command in a
cycle. Both are plain strings so they serialise as they are; compare against these constants, never
literals.
"""

from __future__ import annotations

from typing import Final

# Trip reasons raised by the limit pipeline.
NON_FINITE: Final = "non_finite"  # a NaN or an infinity in a command or a measurement
INVALID_PERIOD: Final = "invalid_period"  # the measured period dt is not > 0
DRIVER_FAULT: Final = "driver_fault"  # a driver reports a fault (drive fault, lost heartbeat, EMCY)
SENSOR_FAULT: Final = "sensor_fault"  # the force sensor reports an error (status bits)
SENSOR_STALE: Final = "sensor_stale"  # no fresh force sample for too many cycles
FORCE_CEILING: Final = "force_ceiling"  # |F| above the per-axis ceiling
FORCE_RATE: Final = "force_rate"  # |dF/dt| above the limit
WORKSPACE_MEASURED: Final = "workspace_measured"  # the measured tool position left its box
WORKSPACE_COMMANDED: Final = "workspace_commanded"  # the commanded tool position left its box
JOINT_LIMIT: Final = "joint_limit"  # a joint is closer to its range end than the margin
ADAPTATION_BOUND: Final = "adaptation_bound"  # an adaptive parameter stayed at its bound too long
DEADLINE_MISS: Final = "deadline_miss"  # too many missed deadlines in a row
CONTACT_LOST: Final = "contact_lost"  # contact lost in a force phase and not regained in time
RECOVERY_FAILED: Final = "recovery_failed"  # recover moved its full distance, force not relieved

# Trip reasons the loop raises itself (through Supervisor.trip).
CONTROL_ERROR: Final = "control_error"  # the controller refused its input (ControlInputError)
DRIVER_ERROR: Final = "driver_error"  # a driver call raised a DriverError
RECORDER_LOSS: Final = "recorder_loss"  # the flight recorder loses cycles (record.on_loss: stop)

# Not a fault: a stop somebody asked for (stop command, SIGTERM, end of a timed run).
OPERATOR_STOP: Final = "operator_stop"

TRIP_REASONS: Final[tuple[str, ...]] = (
    NON_FINITE,
    INVALID_PERIOD,
    DRIVER_FAULT,
    SENSOR_FAULT,
    SENSOR_STALE,
    FORCE_CEILING,
    FORCE_RATE,
    WORKSPACE_MEASURED,
    WORKSPACE_COMMANDED,
    JOINT_LIMIT,
    ADAPTATION_BOUND,
    DEADLINE_MISS,
    CONTACT_LOST,
    RECOVERY_FAILED,
    CONTROL_ERROR,
    DRIVER_ERROR,
    RECORDER_LOSS,
)
"""Every reason that latches a fault."""

STOP_REASONS: Final[tuple[str, ...]] = (*TRIP_REASONS, OPERATOR_STOP)
"""Every reason a stop can have; each has a stop category in ``SafetyConfig.categories``."""

FORCE_REASONS: Final = frozenset({FORCE_CEILING, FORCE_RATE})
"""Trips that can leave the tool pressed into the surface: the ones ``recover`` backs off."""

# Names of the limits that clamp a command (one bit each in the per-cycle clamp mask).
CLAMP_DEADLINE_HOLD: Final = "deadline_hold"  # one missed deadline: the last safe command held
CLAMP_WORKSPACE: Final = "workspace"  # velocity towards a workspace face slowed near the face
CLAMP_JOINT_LIMIT: Final = "joint_limit"  # velocity towards a joint range end slowed near it
CLAMP_CONTACT_LOST: Final = "contact_lost"  # speed limited to the re-approach speed
CLAMP_CARTESIAN_SPEED: Final = "cartesian_speed"  # tool speed above the Cartesian limit
CLAMP_MOTOR_SPEED: Final = "motor_speed"  # a motor speed above its limit
CLAMP_ACCELERATION: Final = "acceleration"  # change of tool velocity above the acceleration limit

CLAMP_NAMES: Final[tuple[str, ...]] = (
    CLAMP_DEADLINE_HOLD,
    CLAMP_WORKSPACE,
    CLAMP_JOINT_LIMIT,
    CLAMP_CONTACT_LOST,
    CLAMP_CARTESIAN_SPEED,
    CLAMP_MOTOR_SPEED,
    CLAMP_ACCELERATION,
)
"""Bit ``i`` of a clamp mask stands for ``CLAMP_NAMES[i]``; the order is the pipeline's order."""


def clamp_bit(name: str) -> int:
    """The mask bit of clamp ``name`` (ValueError for an unknown name)."""
    return 1 << CLAMP_NAMES.index(name)


def clamp_names(mask: int) -> tuple[str, ...]:
    """The clamp names set in ``mask``, in pipeline order. Not for the hot path (builds a tuple)."""
    return tuple(name for i, name in enumerate(CLAMP_NAMES) if mask & (1 << i))
