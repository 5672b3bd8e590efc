"""Per-cycle records of the safety layer: the motion command and everything the limits look at.

Both are allocated once (``zeros``) and refilled in place every cycle by the loop; the limits read
the measurements and clamp the command in place.

The command holds the same motion three ways: the tool velocity, the joint velocities and the motor
velocities that realise it. The loop fills all three from one robot step (damped inverse of the
Jacobian, then joints to motors), so the joint and motor vectors are linear images of the tool
velocity in this configuration. A limit therefore only ever scales the three together by one factor,
or blends all three between the previous output and the new command by one factor: the motor vector
that reaches the drivers stays the motion the limits checked. A limit never changes one axis on its
own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def _blend(values: FloatArray, previous: FloatArray, factor: float) -> None:
    """``values = previous + factor * (values - previous)`` in place."""
    values -= previous
    values *= factor
    values += previous


@dataclass(slots=True)
class MotionCommand:
    """One cycle's motion command, SI units, base frame."""

    cart_velocity: (
        FloatArray  # (3,) commanded tool velocity, m/s (including the position-loop term)
    )
    joint_velocity: FloatArray  # (n,) joint velocities that realise it, rad/s
    motor_velocity: FloatArray  # (n,) motor velocity setpoints that realise it, rad/s (to drivers)

    @classmethod
    def zeros(cls, n_joints: int) -> MotionCommand:
        """A zero command for a robot with ``n_joints`` joints (= motors). Start-up only."""
        return cls(np.zeros(3), np.zeros(n_joints), np.zeros(n_joints))

    def set_zero(self) -> None:
        """Zero every component in place. Real-time."""
        self.cart_velocity.fill(0.0)
        self.joint_velocity.fill(0.0)
        self.motor_velocity.fill(0.0)

    def scale(self, factor: float) -> None:
        """Multiply all three vectors by ``factor`` in place (direction kept). Real-time."""
        self.cart_velocity *= factor
        self.joint_velocity *= factor
        self.motor_velocity *= factor

    def copy_from(self, other: MotionCommand) -> None:
        """Overwrite this command with ``other`` in place. Real-time."""
        self.cart_velocity[:] = other.cart_velocity
        self.joint_velocity[:] = other.joint_velocity
        self.motor_velocity[:] = other.motor_velocity

    def blend_from(self, previous: MotionCommand, factor: float) -> None:
        """Set this command to ``previous + factor * (self - previous)`` in place. Real-time."""
        _blend(self.cart_velocity, previous.cart_velocity, factor)
        _blend(self.joint_velocity, previous.joint_velocity, factor)
        _blend(self.motor_velocity, previous.motor_velocity, factor)

    def set_scaled(self, source: MotionCommand, factor: float) -> None:
        """Set this command to ``factor * source`` in place. Real-time."""
        np.multiply(source.cart_velocity, factor, out=self.cart_velocity)
        np.multiply(source.joint_velocity, factor, out=self.joint_velocity)
        np.multiply(source.motor_velocity, factor, out=self.motor_velocity)

    def is_finite(self) -> bool:
        """True when every component is finite. Real-time."""
        return bool(
            np.isfinite(self.cart_velocity).all()
            and np.isfinite(self.joint_velocity).all()
            and np.isfinite(self.motor_velocity).all()
        )

    def is_zero(self) -> bool:
        """True when every component is exactly zero. Real-time."""
        return not (
            self.cart_velocity.any() or self.joint_velocity.any() or self.motor_velocity.any()
        )


@dataclass(slots=True)
class SafetyContext:
    """Everything the limit pipeline sees in one cycle. The loop refills it in place every cycle.

    Arrays are written with ``ctx.force[:] = ...``; never rebind them (the pipeline keeps no
    reference, but the loop's own preallocation would be lost). ``force_prev`` is rolled forward by
    the pipeline at the end of each run, so the loop writes only ``force``.
    """

    command: MotionCommand  # in/out: clamped in place by the limits
    commanded_position: FloatArray  # (3,) commanded tool position xC, m
    measured_position: FloatArray  # (3,) measured tool position (forward kinematics), m
    force: FloatArray  # (3,) measured force in the base frame, N
    force_prev: FloatArray  # (3,) the previous cycle's force, N
    joint_positions: FloatArray  # (n,) measured joint positions, rad
    adapt_at_bound: BoolArray  # (k,) True where an adaptive parameter sits at its projection bound
    dt: float = 0.0  # measured period of this cycle, s
    sensor_fresh: bool = True  # a new force sample arrived this cycle
    sensor_ok: bool = True  # the sensor reports no error (its status bits are clean)
    sensor_status: int = 0  # the sensor's raw status / error bits, for the trip message
    sensor_reason: str = ""  # the sensor's (or the health check's) own words for an error
    driver_fault: bool = False  # a driver reports a fault
    driver_reason: str = ""  # the driver's own words for it
    overrun: bool = False  # SlotInfo.overrun: the previous cycle missed this slot's deadline
    skipped: int = 0  # SlotInfo.skipped: whole slots skipped just before this one
    in_contact: bool = False  # the controller's contact detector (with hysteresis) says contact
    force_phase: bool = False  # the task is in a force-controlled phase (settle, slide)

    @classmethod
    def zeros(cls, n_joints: int, n_adaptive: int = 9) -> SafetyContext:
        """A context for ``n_joints`` joints and ``n_adaptive`` adaptive parameters (start-up)."""
        return cls(
            command=MotionCommand.zeros(n_joints),
            commanded_position=np.zeros(3),
            measured_position=np.zeros(3),
            force=np.zeros(3),
            force_prev=np.zeros(3),
            joint_positions=np.zeros(n_joints),
            adapt_at_bound=np.zeros(n_adaptive, dtype=bool),
        )
