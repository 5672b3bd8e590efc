"""Velocity limiting: the whole vector is scaled, its direction kept, and the acting limit named."""

from __future__ import annotations

import numpy as np

from irb6_hil.config import validate
from irb6_hil.robot import (
    JOINT_POSITION,
    JOINT_VELOCITY,
    MOTOR_VELOCITY,
    JointLimits,
    LimitOutcome,
    MotorMap,
    RobotConfig,
)


def _apply(limits: JointLimits, motor_map: MotorMap, q: np.ndarray, qdot: np.ndarray):
    qdot = qdot.astype(float).copy()
    mdot = motor_map.jacobian(q) @ qdot
    outcome = LimitOutcome()
    limits.apply_into(q, qdot, mdot, outcome)
    return qdot, mdot, outcome


def test_nothing_scaled_inside_the_limits(limits: JointLimits, motor_map: MotorMap) -> None:
    """A slow command at the reference pose passes unchanged and reports no limit."""
    qdot_in = np.array([0.1, -0.1, 0.05, 0.2, -0.3])
    qdot, _, outcome = _apply(limits, motor_map, motor_map.reference, qdot_in)
    np.testing.assert_array_equal(qdot, qdot_in)
    assert (outcome.limit, outcome.axis, outcome.scale) == (None, -1, 1.0)


def test_joint_speed_scales_the_whole_vector(limits: JointLimits, motor_map: MotorMap) -> None:
    """Axis 4 at twice its speed limit: every axis is halved, the direction is kept."""
    qdot_in = np.array([0.2, 0.1, 0.0, 4.0, 0.5])
    qdot, mdot, outcome = _apply(limits, motor_map, motor_map.reference, qdot_in)
    assert outcome.limit == JOINT_VELOCITY and outcome.axis == 3
    np.testing.assert_allclose(qdot, qdot_in * 0.5)
    np.testing.assert_allclose(mdot, motor_map.jacobian(motor_map.reference) @ qdot)


def test_motor_speed_limit_reported(limits: JointLimits, motor_map: MotorMap) -> None:
    """Axis 1 at its joint limit speed would need 180 rad/s; a 100 rad/s motor limit acts."""
    qdot_in = np.array([1.5, 0.0, 0.0, 0.0, 0.0])
    robot = validate(RobotConfig, {"motors": {"velocity_max_rad_s": [100.0] * 5}}, "test")
    tight = JointLimits(robot)
    qdot, mdot, outcome = _apply(tight, motor_map, motor_map.reference, qdot_in)
    assert outcome.limit == MOTOR_VELOCITY and outcome.axis == 0
    np.testing.assert_allclose(np.abs(mdot).max(), 100.0)
    np.testing.assert_allclose(qdot, qdot_in * 100.0 / 180.0)


def test_at_a_joint_limit_outward_motion_stops(limits: JointLimits, motor_map: MotorMap) -> None:
    """At phi2's upper limit (plus the tolerance), motion that raises phi2 further scales to zero;
    motion back is free."""
    q = motor_map.reference.copy()
    q[1] = limits.position_max[1] + limits.tolerance
    qdot, mdot, outcome = _apply(limits, motor_map, q, np.array([0.1, 0.2, 0.0, 0.0, 0.0]))
    assert outcome.limit == JOINT_POSITION and outcome.axis == 1 and outcome.scale == 0.0
    assert not qdot.any() and not mdot.any()
    qdot, _, outcome = _apply(limits, motor_map, q, np.array([0.1, -0.2, 0.0, 0.0, 0.0]))
    assert outcome.limit is None


def test_near_a_joint_limit_speed_falls_with_the_distance(
    limits: JointLimits, motor_map: MotorMap
) -> None:
    """Approaching a limit, the axis moves at most approach_gain x distance (to the limit plus
    the tolerance)."""
    q = motor_map.reference.copy()
    q[2] = limits.position_min[2] + 0.01
    qdot, _, outcome = _apply(limits, motor_map, q, np.array([0.0, 0.0, -0.5, 0.0, 0.0]))
    assert outcome.limit == JOINT_POSITION and outcome.axis == 2
    np.testing.assert_allclose(qdot[2], -limits.approach_gain * (0.01 + limits.tolerance))


def test_tool_down_on_the_axis_4_limit_does_not_freeze(
    limits: JointLimits, motor_map: MotorMap
) -> None:
    """phi4 = -90 deg is both the tool-down pose and axis 4's limit: a tiny outward speed there
    (rounding, damping) only slows axis 4 near the tolerance instead of stopping the arm."""
    q = motor_map.reference.copy()
    assert q[3] == limits.position_min[3]
    _, _, outcome = _apply(limits, motor_map, q, np.array([0.3, 0.2, 0.0, -1e-9, 0.0]))
    assert outcome.limit is None


def test_within_limits(limits: JointLimits, rng: np.random.Generator) -> None:
    """Samples drawn inside the ranges are inside; one axis pushed past its range is not."""
    q = limits.sample(rng, 100)
    assert limits.within_limits(q).all()
    q[7, 4] = limits.position_max[4] + 1e-6
    assert limits.within_limits(q).sum() == 99
