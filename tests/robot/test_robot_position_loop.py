"""The world-coordinate position loop, closed around ideal joints (q += qdot dt)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from irb6_hil.config import validate
from irb6_hil.errors import ControlInputError
from irb6_hil.robot import (
    JOINT_POSITION,
    JOINT_VELOCITY,
    MOTOR_VELOCITY,
    PositionLoop,
    RobotConfig,
)

DT = 1.0 / 120.0
# Axes 2 and 3 opened as far as the ball screws allow, so that the arm can reach its singularities.
WIDE = {
    "joints": {
        "position_min_deg": [-172.5, 20.0, -85.0, -90.0, -180.0],
        "position_max_deg": [172.5, 160.0, 85.0, 90.0, 180.0],
    }
}


@dataclass
class Run:
    """What a closed-loop run of the position loop did, cycle by cycle."""

    q: np.ndarray
    joint_speed_ratio: list[float] = field(default_factory=list)  # max |qdot_i| / limit_i
    motor_speed_ratio: list[float] = field(default_factory=list)
    limits: list[str | None] = field(default_factory=list)
    manipulability: list[float] = field(default_factory=list)
    damping: list[float] = field(default_factory=list)
    inside: list[bool] = field(default_factory=list)


def _run(loop: PositionLoop, q0: np.ndarray, target: np.ndarray, cycles: int) -> Run:
    q = q0.astype(float).copy()
    run = Run(q=q)
    zero = np.zeros(3)
    lim = loop.limits
    for _ in range(cycles):
        res = loop.update(q, target, zero)
        run.joint_speed_ratio.append(
            float(np.max(np.abs(res.joint_velocity_rad_s) / lim.velocity_max))
        )
        run.motor_speed_ratio.append(
            float(np.max(np.abs(res.motor_velocity_rad_s) / lim.motor_velocity_max))
        )
        run.limits.append(res.limit)
        run.manipulability.append(res.manipulability)
        run.damping.append(res.damping_squared)
        q += res.joint_velocity_rad_s * DT
        run.inside.append(bool(lim.within_limits(q, -lim.tolerance - 1e-12)))
    return run


def _assert_speeds_within_limits(run: Run) -> None:
    assert max(run.joint_speed_ratio) <= 1.0 + 1e-12
    assert max(run.motor_speed_ratio) <= 1.0 + 1e-12


@pytest.fixture()
def loop(robot: RobotConfig) -> PositionLoop:
    """A position loop for the default IRb 6."""
    return PositionLoop(robot)


def test_at_rest_on_target_commands_nothing(loop: PositionLoop, kin) -> None:
    """Measured pose on the command with zero velocity: zero joint and motor velocities."""
    q = np.radians(RobotConfig().reference_pose_deg)
    res = loop.update(q, kin.tool_position(q), np.zeros(3))
    np.testing.assert_allclose(res.joint_velocity_rad_s, 0.0, atol=1e-15)
    np.testing.assert_allclose(res.motor_velocity_rad_s, 0.0, atol=1e-12)
    np.testing.assert_allclose(res.tool_position_m, [0.670, 0.0, 0.915], atol=1e-12)
    assert res.limit is None and res.damping_squared == 0.0
    assert res is loop.update(q, kin.tool_position(q), np.zeros(3))  # reused, no allocation


def test_converges_to_the_command_with_the_tool_down(loop: PositionLoop, kin) -> None:
    """A 12 cm step converges like exp(-Kx t); the hand keeps pointing down, roll held."""
    q0 = np.radians(RobotConfig().reference_pose_deg)
    target = kin.tool_position(q0) + np.array([0.05, -0.03, -0.1])
    run = _run(loop, q0, target, 360)  # 3 s = 30 time constants
    assert np.linalg.norm(kin.tool_position(run.q) - target) < 1e-9
    np.testing.assert_allclose(kin.task_coordinates(run.q)[3:], [-math.pi / 2, 0.0], atol=1e-12)
    _assert_speeds_within_limits(run)


def test_feedforward_velocity_is_followed(loop: PositionLoop, kin) -> None:
    """x'C alone (on target) gives a tool velocity J qdot equal to x'C."""
    q = np.radians([10.0, 80.0, -10.0, -90.0, 10.0])
    velocity = np.array([0.0, 0.1, -0.02])
    res = loop.update(q, kin.tool_position(q), velocity)
    tool_velocity = kin.jacobian(q) @ res.joint_velocity_rad_s
    np.testing.assert_allclose(tool_velocity, [*velocity, 0.0, 0.0], atol=1e-12)


def test_driven_into_the_joint_limits(loop: PositionLoop, kin) -> None:
    """A target 2 m out: speeds stay within their limits, the joints within their ranges (plus
    the tolerance), and the limits that acted are reported (joint speed first, then a range)."""
    q0 = np.radians(RobotConfig().reference_pose_deg)
    run = _run(loop, q0, np.array([2.0, 0.3, 0.9]), 600)
    _assert_speeds_within_limits(run)
    assert all(run.inside)
    assert run.limits[0] == JOINT_VELOCITY
    assert run.limits[-1] == JOINT_POSITION
    assert None not in run.limits  # the target is never reached, a limit acts every cycle
    assert loop.result.limit_axis == 1  # the lower arm at 50 deg
    assert math.isclose(math.degrees(run.q[1]), 49.5, abs_tol=0.05)  # 50 deg less 0.5 tolerance


def test_driven_into_the_stretched_arm_singularity(kin) -> None:
    """With the ranges opened, reaching far out stretches the arm (phi2 -> phi3, det J -> 0): the
    damping rises, no speed exceeds its limit, the acting limit is reported."""
    loop = PositionLoop(validate(RobotConfig, WIDE, "wide"))
    q0 = np.radians(RobotConfig().reference_pose_deg)
    run = _run(loop, q0, np.array([2.0, 0.0, 0.9]), 1200)
    _assert_speeds_within_limits(run)
    assert min(run.manipulability) < 0.1 * loop.kinematics.inverse_solver.threshold
    assert max(run.damping) > 0.5 * loop.kinematics.inverse_solver.max_damping**2
    assert all(limit is not None for limit in run.limits)
    assert all(np.isfinite(run.q))


def test_driven_through_the_axis_1_singularity(kin) -> None:
    """The tool moved across axis 1 (rho -> 0, q1 would need infinite speed): damped, bounded,
    axis 1's speed limit reported."""
    loop = PositionLoop(validate(RobotConfig, WIDE, "wide"))
    k = loop.kinematics
    phi2 = math.radians(120.0)
    phi3 = -math.acos((0.03 - k.a2 * math.cos(phi2)) / k.a3)  # tool 3 cm from axis 1
    q0 = np.array([0.0, phi2, phi3, -math.pi / 2, 0.0])
    assert loop.limits.within_limits(q0)
    start = k.tool_position(q0)
    run = _run(loop, q0, start * np.array([-1.0, 1.0, 1.0]) + [0.0, 0.002, 0.0], 600)
    _assert_speeds_within_limits(run)
    assert min(run.manipulability) < loop.kinematics.inverse_solver.threshold
    assert max(run.damping) > 0.0
    assert JOINT_VELOCITY in run.limits
    assert all(np.isfinite(run.q))


def test_slow_motors_limit_the_command() -> None:
    """With 50 rad/s motors a fast move is limited by the motors, and that is reported."""
    robot = validate(RobotConfig, {"motors": {"velocity_max_rad_s": [50.0] * 5}}, "slow")
    loop = PositionLoop(robot)
    q0 = np.radians(robot.reference_pose_deg)
    run = _run(loop, q0, loop.kinematics.tool_position(q0) + np.array([0.0, 0.3, 0.0]), 60)
    _assert_speeds_within_limits(run)
    assert run.limits[0] == MOTOR_VELOCITY


def test_non_finite_input_raises(loop: PositionLoop) -> None:
    """A NaN in the measured joints or the command raises the project's error."""
    q = np.radians(RobotConfig().reference_pose_deg)
    with pytest.raises(ControlInputError):
        loop.update(q, np.array([0.6, np.nan, 0.9]), np.zeros(3))
    q_bad = q.copy()
    q_bad[2] = np.inf
    with pytest.raises(ControlInputError):
        loop.update(q_bad, np.array([0.6, 0.0, 0.9]), np.zeros(3))
