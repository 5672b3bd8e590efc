"""The ordered limit pipeline: every command passes through it before a driver sees it.

Like structlog's processors: a fixed list of small callables decided at construction, run in order
each cycle. The trip checks come first (so a trip never depends on a clamp), then the deadline hold,
then the clamps, ending with the acceleration limit (see ``safety.envelopes`` for why last).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from irb6_hil.errors import ConfigError
from irb6_hil.safety import reasons
from irb6_hil.safety.config import SafetyConfig
from irb6_hil.safety.context import FloatArray, MotionCommand, SafetyContext
from irb6_hil.safety.envelopes import (
    AccelerationLimit,
    CartesianSpeedLimit,
    ContactLostLimit,
    JointLimit,
    MotorSpeedLimit,
    WorkspaceLimit,
)
from irb6_hil.safety.limits import (
    AdaptationBoundLimit,
    DeadlineLimit,
    DriverFaultLimit,
    ForceCeilingLimit,
    ForceRateLimit,
    Limit,
    NonFiniteLimit,
    PeriodLimit,
    SensorHealthLimit,
)


class LimitPipeline:
    """Runs its limits in order on a :class:`SafetyContext`; keeps the previous output."""

    __slots__ = ("_ceilings", "_limits", "_sensors", "previous")

    def __init__(self, limits: Sequence[Limit], previous: MotionCommand) -> None:
        """``previous`` is the command object that the deadline and acceleration limits were given;
        the pipeline overwrites it with each cycle's output."""
        self._limits = tuple(limits)
        self.previous = previous
        # What a recovery relaxes (see begin_recovery), found once.
        self._ceilings = tuple(x for x in self._limits if isinstance(x, ForceCeilingLimit))
        self._sensors = tuple(x for x in self._limits if isinstance(x, SensorHealthLimit))

    @property
    def limits(self) -> tuple[Limit, ...]:
        """The limits in the order they run."""
        return self._limits

    def run(self, ctx: SafetyContext) -> int:
        """Check and clamp ``ctx.command`` in place. Returns the clamp mask (bits of
        ``reasons.CLAMP_NAMES``); raises SafetyTrip. Real-time.

        Whether it trips or not, ``ctx.force_prev`` holds this cycle's force afterwards. After a
        trip the command is left half clamped: the supervisor does not send it.
        """
        mask = 0
        try:
            for limit in self._limits:
                if limit(ctx):
                    mask |= limit.clamp_bit
        finally:
            ctx.force_prev[:] = ctx.force
        self.previous.copy_from(ctx.command)
        return mask

    def reset(self) -> None:
        """Forget every limit's history and the previous output (zero). Called on start."""
        self.previous.set_zero()
        for limit in self._limits:
            limit.reset()

    def begin_recovery(self, force_n: FloatArray, margin_n: float) -> None:
        """Relax what a recovery from a force trip must get past, nothing else: the force ceiling
        becomes the force at its start plus ``margin_n``, and a saturated sensor (pressed beyond
        its range) does not trip. Between cycles, after ``reset``."""
        for ceiling in self._ceilings:
            ceiling.relax(force_n, margin_n)
        for sensor in self._sensors:
            sensor.tolerate_saturation(True)

    def end_recovery(self) -> None:
        """Every limit as configured again (``reset`` does this too); cheap, run on every stop."""
        for ceiling in self._ceilings:
            ceiling.reset()
        for sensor in self._sensors:
            sensor.tolerate_saturation(False)

    def persisting_cause(self, reason: str, ctx: SafetyContext) -> str | None:
        """A message if the cause of trip ``reason`` is still present in ``ctx``, else None.

        This is the check to pass to ``Supervisor.reset``. Reasons no limit owns (operator stop, the
        loop's own control and driver errors) are transient: None.
        """
        for limit in self._limits:
            if reason in limit.reasons:
                return limit.persisting_cause(reason, ctx)
        return None


def _vector(values: Sequence[float] | FloatArray, name: str, n: int | None = None) -> FloatArray:
    array = np.array(values, dtype=float).reshape(-1)
    if n is not None and array.shape != (n,):
        raise ConfigError(f"{name}: expected {n} values, got {array.shape[0]}")
    if not np.isfinite(array).all():
        raise ConfigError(f"{name}: every value must be finite")
    return array


def build_pipeline(
    config: SafetyConfig,
    *,
    joint_lower_rad: Sequence[float] | FloatArray,
    joint_upper_rad: Sequence[float] | FloatArray,
    motor_speed_limit_rad_per_s: Sequence[float] | FloatArray,
    sensor_saturation_status: int = 0,
) -> LimitPipeline:
    """The pipeline for ``config`` and the robot's joint ranges and motor speed limits (start-up).

    The number of joints (= motors) is the length of ``joint_lower_rad``.
    ``sensor_saturation_status`` holds the sensor status bits that mean "at the end of its range"
    (a recovery lets them pass; 0: none).
    """
    lower = _vector(joint_lower_rad, "joint_lower_rad")
    n = lower.shape[0]
    upper = _vector(joint_upper_rad, "joint_upper_rad", n)
    motor_limits = _vector(motor_speed_limit_rad_per_s, "motor_speed_limit_rad_per_s", n)
    cat = config.categories
    bit = reasons.clamp_bit
    previous = MotionCommand.zeros(n)
    limits: list[Limit] = [
        NonFiniteLimit(cat.non_finite),
        PeriodLimit(cat.invalid_period),
        DriverFaultLimit(cat.driver_fault),
        ForceCeilingLimit(np.array(config.force_ceiling_n), cat.force_ceiling),
        ForceRateLimit(config.force_rate_limit_n_per_s, cat.force_rate),
        # After the force checks: a sample beyond the sensor's range still says "too much force",
        # and a force trip stops at once (category 0) where a sensor fault would ramp (1).
        SensorHealthLimit(
            config.stale_sensor_cycles,
            cat.sensor_fault,
            cat.sensor_stale,
            sensor_saturation_status,
        ),
        AdaptationBoundLimit(config.adaptation_bound_max_s, cat.adaptation_bound),
        DeadlineLimit(
            trip_consecutive=config.deadline_miss_trip_count,
            trip_skipped=config.deadline_skipped_trip_slots,
            ttl_slots=config.command_ttl_slots,
            category=cat.deadline_miss,
            previous=previous,
            clamp_bit=bit(reasons.CLAMP_DEADLINE_HOLD),
        ),
        WorkspaceLimit(
            (np.array(config.workspace_measured.min_m), np.array(config.workspace_measured.max_m)),
            (
                np.array(config.workspace_commanded.min_m),
                np.array(config.workspace_commanded.max_m),
            ),
            config.barrier_gain_per_s,
            (cat.workspace_measured, cat.workspace_commanded),
            bit(reasons.CLAMP_WORKSPACE),
        ),
        JointLimit(
            lower,
            upper,
            margin_rad=config.joint_limit_margin_rad,
            gain_per_s=config.barrier_gain_per_s,
            category=cat.joint_limit,
            clamp_bit=bit(reasons.CLAMP_JOINT_LIMIT),
        ),
        ContactLostLimit(
            config.contact_lost_speed_m_per_s,
            config.contact_lost_distance_m,
            cat.contact_lost,
            bit(reasons.CLAMP_CONTACT_LOST),
        ),
        CartesianSpeedLimit(
            config.cartesian_speed_limit_m_per_s, bit(reasons.CLAMP_CARTESIAN_SPEED)
        ),
        MotorSpeedLimit(motor_limits, bit(reasons.CLAMP_MOTOR_SPEED)),
        AccelerationLimit(
            config.cartesian_accel_limit_m_per_s2, previous, bit(reasons.CLAMP_ACCELERATION)
        ),
    ]
    return LimitPipeline(limits, previous)
