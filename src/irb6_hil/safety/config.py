"""Safety section of the configuration: every threshold of the limit pipeline and the supervisor.

Units are in the key names. Numbers marked [E] are estimates for the paper's task cell (a table at
z = 0 in front of the robot, docs/irb6-and-jr3.md); [S] comes from a standard. The joint
limits and the motor speed limits are not here: they belong to the robot and come from its section.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from irb6_hil.config.base import Section

Triple = tuple[float, float, float]
StopCategoryValue = Literal[0, 1, 2]
# No robot this daemon drives reaches farther than this from its base; the robot section's reach
# refines it where the whole configuration is composed (composition.consistency).
MAX_BOX_M = 10.0


class Box(Section):
    """An axis-aligned box in the base frame, m."""

    min_m: Triple
    max_m: Triple

    @model_validator(mode="after")
    def _ordered(self) -> Box:
        for axis, lo, hi in zip("xyz", self.min_m, self.max_m, strict=True):
            if not lo < hi:
                raise ValueError(f"{axis}: min_m ({lo}) must be below max_m ({hi})")
            if not (lo >= -MAX_BOX_M and hi <= MAX_BOX_M):
                raise ValueError(f"{axis}: the box must lie within +-{MAX_BOX_M} m of the base")
        return self


class StopCategories(Section):
    """IEC 60204-1 stop category per reason: 0 = drives off at once, 1 = controlled stop then drives
    off, 2 = controlled stop with drives kept on. Keys are the reason codes of ``safety.reasons``.

    A controlled stop ramps the last safe velocity to zero, so it keeps moving the way it was going
    for up to ``stop_ramp_s``. That is why the force trips default to 0: pushing on into a surface
    that is already pressed too hard would make it worse.
    """

    non_finite: StopCategoryValue = 1
    invalid_period: StopCategoryValue = 1
    driver_fault: StopCategoryValue = 0  # a faulted drive has lost power anyway; take the rest off
    sensor_fault: StopCategoryValue = 1
    sensor_stale: StopCategoryValue = 1
    force_ceiling: StopCategoryValue = 0
    force_rate: StopCategoryValue = 0
    workspace_measured: StopCategoryValue = 1
    workspace_commanded: StopCategoryValue = 1
    joint_limit: StopCategoryValue = 1
    adaptation_bound: StopCategoryValue = 2
    deadline_miss: StopCategoryValue = 1
    contact_lost: StopCategoryValue = 2
    recovery_failed: StopCategoryValue = 1  # the recovery moves away from the contact: ramp down
    control_error: StopCategoryValue = 1
    driver_error: StopCategoryValue = 0
    recorder_loss: StopCategoryValue = 2  # the robot may stop where it is; the log must not lie
    operator_stop: StopCategoryValue = 1  # stop command, SIGTERM: controlled stop, then power off


class SafetyConfig(Section):
    """Thresholds of the limit pipeline and the supervisor."""

    force_ceiling_n: Triple = Field(
        default=(80.0, 80.0, 150.0),
        description="[E] trip when |F| exceeds this on an axis (base frame);"
        " below the JR3 full scale",
    )
    force_rate_limit_n_per_s: float = Field(
        default=5.0e4,
        gt=0.0,
        le=1.0e6,
        description="[E] trip when |dF/dt| exceeds this on an axis; an approach at 20 mm/s into a"
        " 1e6 N/m surface gives 2e4 N/s; above 1e6 N/s (8 kN in one cycle at 120 Hz) the limit"
        " could never trip",
    )
    workspace_measured: Box = Field(
        default=Box(min_m=(0.30, -0.50, -0.02), max_m=(1.10, 0.50, 0.60)),
        description="[E] the measured tool position must stay inside (the table top is at z = 0)",
    )
    workspace_commanded: Box = Field(
        default=Box(min_m=(0.30, -0.50, -0.10), max_m=(1.10, 0.50, 0.60)),
        description="[E] the commanded tool position must stay inside; it lies below the surface by"
        " F/K while pushing, hence the lower floor",
    )
    barrier_gain_per_s: float = Field(
        default=4.0,
        gt=0.0,
        le=30.0,
        description="velocity towards a workspace face or a joint range end is limited to this gain"
        " times the remaining distance (a barrier: the command slows to zero at the boundary)",
    )
    cartesian_speed_limit_m_per_s: float = Field(
        default=0.25, gt=0.0, le=0.75, description="[S] ISO 10218 reduced speed, 250 mm/s"
    )
    cartesian_accel_limit_m_per_s2: float = Field(
        default=3.0,
        gt=0.0,
        le=50.0,
        description="[E] limit on the change of the commanded tool velocity; below the servo's 5",
    )
    joint_limit_margin_rad: float = Field(
        default=0.05,
        ge=0.0,
        le=0.5,
        description="trip when a joint comes closer than this to an end of its range",
    )
    stuck_sensor_cycles: int = Field(
        default=24,
        ge=0,
        le=1200,
        description="the sensor is unhealthy when a force channel's raw count stays the same for"
        " this many fresh samples (a stuck channel; real data is noisy); 0 disables the check",
    )
    stale_sensor_cycles: int = Field(
        default=3,
        ge=1,
        le=120,
        description="trip on this many cycles in a row without a fresh sample",
    )
    deadline_miss_trip_count: int = Field(
        default=3,
        ge=1,
        le=120,
        description="trip on this many late cycles in a row (SlotInfo.overrun); each late cycle"
        " before that holds the safe command",
    )
    deadline_skipped_trip_slots: int = Field(
        default=12,
        ge=1,
        le=1200,
        description="trip when one stall skipped this many slots (12 at 120 Hz: 100 ms)",
    )
    command_ttl_slots: int = Field(
        default=3,
        ge=1,
        le=120,
        description="the drivers' setpoint time to live, in slots: after a stall this long the"
        " drives already command zero, so the late cycle holds zero rather than the old velocity",
    )
    contact_lost_speed_m_per_s: float = Field(
        default=0.02,
        gt=0.0,
        le=0.75,
        description="tool speed limit while contact is lost in a force phase (re-approach)",
    )
    contact_lost_distance_m: float = Field(
        default=0.03,
        gt=0.0,
        le=0.5,
        description="trip when the tool moved this far from where it lost contact without regaining"
        " it (straight-line distance, measured tool position)",
    )
    adaptation_bound_max_s: float = Field(
        default=2.0,
        gt=0.0,
        le=60.0,
        description="trip when f stays at its bound this long in a force phase (the setpoint force"
        " is out of reach); kp and kd at their bounds never trip",
    )
    adaptation_bound_warn_s: float = Field(
        default=1.0,
        gt=0.0,
        le=60.0,
        description="log a bound_held warning when f, kp or kd stays at its bound this long in a"
        " force phase (kp does for most of a normal contact: docs/adaptive-bounds.md)",
    )
    recovery_speed_m_per_s: float = Field(
        default=0.005,
        gt=0.0,
        le=0.05,
        description="recover: tool speed away from the contact after a force trip",
    )
    recovery_distance_m: float = Field(
        default=0.02,
        gt=0.0,
        le=0.1,
        description="recover: trip (recovery_failed) when the tool moved this far (straight line)"
        " and the force is still not below the contact-off threshold",
    )
    recovery_force_margin_n: float = Field(
        default=10.0,
        ge=0.0,
        le=50.0,
        description="recover: the force ceiling becomes |F| at the start of the recovery plus this"
        " (per axis, never below force_ceiling_n); above it the recovery trips force_ceiling",
    )
    stop_ramp_s: float = Field(
        default=0.5,
        gt=0.0,
        le=0.5,
        description="a controlled stop ramps the velocity linearly to zero within this time",
    )
    categories: StopCategories = StopCategories()

    @model_validator(mode="after")
    def _consistent(self) -> SafetyConfig:
        # written so that NaN fails it too (every comparison with NaN is false)
        if not all(v > 0.0 for v in self.force_ceiling_n):
            raise ValueError("force_ceiling_n: every axis must be > 0")
        if self.contact_lost_speed_m_per_s > self.cartesian_speed_limit_m_per_s:
            raise ValueError(
                "contact_lost_speed_m_per_s must not exceed cartesian_speed_limit_m_per_s"
            )
        if self.recovery_speed_m_per_s > self.cartesian_speed_limit_m_per_s:
            raise ValueError("recovery_speed_m_per_s must not exceed cartesian_speed_limit_m_per_s")
        return self
