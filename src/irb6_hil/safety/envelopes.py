"""The limits that clamp: workspace and joint barriers, contact-lost re-approach, speeds,
acceleration.

Every clamp either scales the whole command (tool, joint and motor velocities) by one factor in [0,
1], keeping its direction, or, for the acceleration limit, blends the whole command between the
previous output and the new one by one factor (see ``safety.context``). Order matters and is fixed
in ``build_pipeline``: the acceleration limit runs last. Its output is a convex combination of the
previous output and a command that meets every speed limit; both meet them, and the speed limits are
convex sets (a ball and a box), so the output meets every speed limit and the acceleration limit at
once. The envelopes that change from cycle to cycle (barriers, re-approach speed) are therefore
reached at the acceleration limit, within (v - v_envelope) / a_max, never by a jump.

All ``__call__`` methods are real-time: small numpy temporaries only, no logging.
"""

from __future__ import annotations

import math

import numpy as np

from irb6_hil.errors import ConfigError, SafetyTrip
from irb6_hil.safety import reasons
from irb6_hil.safety.context import FloatArray, MotionCommand, SafetyContext
from irb6_hil.safety.limits import Limit

_AXES = "xyz"


def barrier_factor(
    velocity: FloatArray, position: FloatArray, lower: FloatArray, upper: FloatArray, gain: float
) -> float:
    """Largest factor in [0, 1] that keeps every component of ``factor * velocity`` within the
    barrier.

    A component moving up may be at most ``gain * (upper - position)``, one moving down at most
    ``gain * (position - lower)``: the allowed speed falls linearly to zero at the boundary. Real-
    time.
    """
    allowed = np.where(velocity > 0.0, upper - position, position - lower)
    allowed *= gain
    np.maximum(allowed, 0.0, out=allowed)
    speed = np.abs(velocity)
    over = speed > allowed
    if not over.any():
        return 1.0
    ratio = np.divide(allowed, speed, out=np.ones_like(speed), where=over)
    return float(ratio.min())


def _outside(position: FloatArray, lower: FloatArray, upper: FloatArray) -> int:
    """Index of the first component outside [lower, upper], or -1. Real-time."""
    out = (position < lower) | (position > upper)
    return int(np.argmax(out)) if out.any() else -1


class WorkspaceLimit(Limit):
    """Trip when the measured or the commanded tool position leaves its box; near a face of the
    measured box, slow the velocity towards that face (barrier)."""

    __slots__ = ("_cat_cmd", "_cat_meas", "_cmd_hi", "_cmd_lo", "_gain", "_meas_hi", "_meas_lo")

    def __init__(
        self,
        measured_box: tuple[FloatArray, FloatArray],
        commanded_box: tuple[FloatArray, FloatArray],
        gain_per_s: float,
        categories: tuple[int, int],
        clamp_bit: int,
    ) -> None:
        super().__init__(
            reasons.CLAMP_WORKSPACE,
            (reasons.WORKSPACE_MEASURED, reasons.WORKSPACE_COMMANDED),
            clamp_bit,
        )
        self._meas_lo, self._meas_hi = (np.array(v, dtype=float) for v in measured_box)
        self._cmd_lo, self._cmd_hi = (np.array(v, dtype=float) for v in commanded_box)
        self._gain = gain_per_s
        self._cat_meas, self._cat_cmd = categories

    def _check(self, ctx: SafetyContext, include_commanded: bool) -> SafetyTrip | None:
        axis = _outside(ctx.measured_position, self._meas_lo, self._meas_hi)
        if axis >= 0:
            return SafetyTrip(
                reasons.WORKSPACE_MEASURED,
                self._cat_meas,
                f"measured tool {_AXES[axis]} = {ctx.measured_position[axis]:.4f} m outside"
                f" [{self._meas_lo[axis]:.4f}, {self._meas_hi[axis]:.4f}] m",
            )
        axis = _outside(ctx.commanded_position, self._cmd_lo, self._cmd_hi)
        if include_commanded and axis >= 0:
            return SafetyTrip(
                reasons.WORKSPACE_COMMANDED,
                self._cat_cmd,
                f"commanded tool {_AXES[axis]} = {ctx.commanded_position[axis]:.4f} m outside"
                f" [{self._cmd_lo[axis]:.4f}, {self._cmd_hi[axis]:.4f}] m",
            )
        return None

    def __call__(self, ctx: SafetyContext) -> bool:
        """Real-time."""
        trip = self._check(ctx, include_commanded=True)
        if trip is not None:
            raise trip
        factor = barrier_factor(
            ctx.command.cart_velocity,
            ctx.measured_position,
            self._meas_lo,
            self._meas_hi,
            self._gain,
        )
        if factor < 1.0:
            ctx.command.scale(factor)
            return True
        return False

    def persisting_cause(self, reason: str, ctx: SafetyContext) -> str | None:
        """The measured tool must be back inside its box (the controller restarts from there, so a
        commanded position outside its box does not outlive a restart)."""
        trip = self._check(ctx, include_commanded=False)
        return None if trip is None else trip.message


class JointLimit(Limit):
    """Trip when a joint comes closer than the margin to an end of its range; before that, slow the
    joint velocity towards the end (barrier towards the margin)."""

    __slots__ = ("_category", "_gain", "_hi", "_lo")

    def __init__(
        self,
        lower_rad: FloatArray,
        upper_rad: FloatArray,
        *,
        margin_rad: float,
        gain_per_s: float,
        category: int,
        clamp_bit: int,
    ) -> None:
        super().__init__(reasons.CLAMP_JOINT_LIMIT, (reasons.JOINT_LIMIT,), clamp_bit)
        self._lo = np.array(lower_rad, dtype=float) + margin_rad
        self._hi = np.array(upper_rad, dtype=float) - margin_rad
        if self._lo.shape != self._hi.shape or not (self._lo < self._hi).all():
            raise ConfigError(
                f"joint limits {list(lower_rad)}..{list(upper_rad)} leave no range inside the"
                f" safety margin of {margin_rad} rad"
            )
        self._gain = gain_per_s
        self._category = category

    def _message(self, joints: FloatArray) -> str | None:
        axis = _outside(joints, self._lo, self._hi)
        if axis < 0:
            return None
        return (
            f"joint {axis + 1} at {joints[axis]:.4f} rad outside"
            f" [{self._lo[axis]:.4f}, {self._hi[axis]:.4f}] rad (range minus margin)"
        )

    def __call__(self, ctx: SafetyContext) -> bool:
        """Real-time."""
        message = self._message(ctx.joint_positions)
        if message is not None:
            raise SafetyTrip(reasons.JOINT_LIMIT, self._category, message)
        factor = barrier_factor(
            ctx.command.joint_velocity, ctx.joint_positions, self._lo, self._hi, self._gain
        )
        if factor < 1.0:
            ctx.command.scale(factor)
            return True
        return False

    def persisting_cause(self, reason: str, ctx: SafetyContext) -> str | None:
        """Every joint must be back inside its range minus the margin."""
        return self._message(ctx.joint_positions)


class ContactLostLimit(Limit):
    """Contact lost in a force phase: limit the tool speed to the re-approach speed, and trip once
    the tool has moved ``distance_m`` (straight line) from where it lost contact without regaining
    it.

    The whole velocity is scaled, not only its component towards the surface: the motor command can
    only be scaled as a whole, and slowing the slide too is what one wants with the surface gone.
    """

    __slots__ = ("_anchor", "_category", "_distance", "_lost", "_speed")

    def __init__(self, speed_m_per_s: float, distance_m: float, category: int, clamp_bit: int):
        super().__init__(reasons.CLAMP_CONTACT_LOST, (reasons.CONTACT_LOST,), clamp_bit)
        self._speed = speed_m_per_s
        self._distance = distance_m
        self._category = category
        self._lost = False
        self._anchor = np.zeros(3)

    def __call__(self, ctx: SafetyContext) -> bool:
        """Real-time."""
        if ctx.in_contact or not ctx.force_phase:
            self._lost = False
            return False
        if not self._lost:
            self._lost = True
            self._anchor[:] = ctx.measured_position
        moved = float(np.linalg.norm(ctx.measured_position - self._anchor))
        if moved > self._distance:
            raise SafetyTrip(
                reasons.CONTACT_LOST,
                self._category,
                f"no contact after moving {moved * 1e3:.1f} mm"
                f" (limit {self._distance * 1e3:.1f} mm)",
            )
        speed = float(np.linalg.norm(ctx.command.cart_velocity))
        if speed > self._speed:
            ctx.command.scale(self._speed / speed)
            return True
        return False

    def reset(self) -> None:
        """Forget a loss of contact."""
        self._lost = False


class CartesianSpeedLimit(Limit):
    """Scale the command so that the tool speed is at most the limit (direction kept)."""

    __slots__ = ("_limit",)

    def __init__(self, limit_m_per_s: float, clamp_bit: int) -> None:
        super().__init__(reasons.CLAMP_CARTESIAN_SPEED, (), clamp_bit)
        self._limit = limit_m_per_s

    def __call__(self, ctx: SafetyContext) -> bool:
        """Real-time."""
        speed = float(np.linalg.norm(ctx.command.cart_velocity))
        if speed > self._limit:
            ctx.command.scale(self._limit / speed)
            return True
        return False


class MotorSpeedLimit(Limit):
    """Scale the whole command so that every motor speed is at most its limit."""

    __slots__ = ("_limits",)

    def __init__(self, limits_rad_per_s: FloatArray, clamp_bit: int) -> None:
        super().__init__(reasons.CLAMP_MOTOR_SPEED, (), clamp_bit)
        self._limits = np.array(limits_rad_per_s, dtype=float)
        if not (self._limits > 0.0).all() or not np.isfinite(self._limits).all():
            raise ConfigError(
                f"motor speed limits must be finite and > 0, got {list(self._limits)}"
            )

    def __call__(self, ctx: SafetyContext) -> bool:
        """Real-time."""
        worst = float(np.max(np.abs(ctx.command.motor_velocity) / self._limits))
        if worst > 1.0:
            ctx.command.scale(1.0 / worst)
            return True
        return False


class AccelerationLimit(Limit):
    """Limit the change of the tool velocity against the previous output to ``a_max * dt`` by
    blending the whole command towards the previous output. Runs last (see the module docstring)."""

    __slots__ = ("_limit", "_previous")

    def __init__(self, limit_m_per_s2: float, previous: MotionCommand, clamp_bit: int) -> None:
        super().__init__(reasons.CLAMP_ACCELERATION, (), clamp_bit)
        self._limit = limit_m_per_s2
        self._previous = previous

    def __call__(self, ctx: SafetyContext) -> bool:
        """Real-time."""
        change = float(np.linalg.norm(ctx.command.cart_velocity - self._previous.cart_velocity))
        allowed = self._limit * ctx.dt
        if not change > allowed:
            return False
        if math.isfinite(change):
            ctx.command.blend_from(self._previous, allowed / change)
        else:  # an overflowing difference: blending would compute inf * 0
            ctx.command.copy_from(self._previous)
        return True
