"""The small values the data path's parts pass each other: the measured pose, the command before
safety, an error only the loop sees, and what one cycle read and decided (for the record).

The arrays are allocated once and refreshed in place every cycle (``@dataclass(slots=True)``, no
per-cycle allocation but the :class:`CycleResults` shell).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from irb6_hil.runtime.cycle_api import SlotInfo

if TYPE_CHECKING:
    from irb6_hil.control.controller import ControlOutput, ControlSetpoint
    from irb6_hil.drivers.base import ForceSample, MotorState
    from irb6_hil.safety import MotionCommand


@dataclass(slots=True)
class Pose:
    """The pose measured this cycle, from the motor encoders through the kinematics."""

    joints_rad: np.ndarray = field(default_factory=lambda: np.zeros(5))
    tool_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # tool position, base frame


@dataclass(slots=True)
class RawCommand:
    """The command the controller (or the recover motion) asked for, before the safety layer."""

    cartesian_m_per_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    motor_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(5))


@dataclass(slots=True)
class LoopError:
    """A driver error only the loop sees (a failed write, an encoder jump, an enable line that will
    not drop). It is tripped on every cycle until a start, reset or recover clears it, so a
    cause the drivers do not report themselves still holds the supervisor in FAULT."""

    message: str = ""

    def clear(self) -> None:
        """Forget the error (the operator's start, reset or recover)."""
        self.message = ""


@dataclass(slots=True)
class CycleResults:
    """What one cycle read and decided, handed to the recording after the write."""

    slot: SlotInfo
    sample: ForceSample
    motors: MotorState
    pose: Pose
    force_n: np.ndarray  # the estimator's base-frame force
    moment_n_m: np.ndarray
    control: ControlOutput
    setpoint: ControlSetpoint
    raw: RawCommand
    command: MotionCommand  # what passed the safety layer
    clamps: int  # the safety pipeline's clamp mask
    state: str  # the supervisor's state after the guard
    phase: str  # the task's phase, "idle" while no task runs
