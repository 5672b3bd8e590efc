"""The joint-space simulator: start pose, holding still, servo integration, encoders, contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from irb6_hil.config import validate
from irb6_hil.errors import ConfigError
from irb6_hil.robot import PositionLoop, RobotConfig
from irb6_hil.sim.config import PlantConfig
from irb6_hil.sim.joint_plant import JointPlant

DT = 1.0 / 120.0
START = np.array([0.67, 0.05, 0.60])


def _plant_config(**sections: dict) -> PlantConfig:
    return validate(PlantConfig, sections, "test")


def test_starts_at_the_tool_position_pointing_down(robot: RobotConfig) -> None:
    """Given a start, the tool is there with the hand pointing down and the sensor z down."""
    plant = JointPlant(robot, PlantConfig(), DT, START)
    np.testing.assert_allclose(plant.tool_position_m, START, atol=1e-12)
    np.testing.assert_allclose(plant.sensor_rotation[:, 2], [0.0, 0.0, -1.0], atol=1e-12)
    assert math.isclose(plant.joint_position_rad[3], -math.pi / 2, abs_tol=1e-12)
    np.testing.assert_array_equal(plant.tool_velocity_m_per_s, 0.0)


def test_starts_at_the_reference_pose_by_default(robot: RobotConfig) -> None:
    """Without a start position the plant is at the reference pose, encoders at zero."""
    plant = JointPlant(robot, PlantConfig(), DT, None)
    np.testing.assert_allclose(plant.tool_position_m, [0.670, 0.0, 0.915], atol=1e-12)
    np.testing.assert_array_equal(plant.encoder_counts(), 0)


def test_unreachable_start_is_a_config_error(robot: RobotConfig) -> None:
    """The Cartesian task's start at z = 0.02 m is below the IRb 6's reach with the tool down."""
    with pytest.raises(ConfigError, match="outside the IRb 6's reach"):
        JointPlant(robot, PlantConfig(), DT, np.array([0.67, 0.0, 0.02]))


def test_zero_command_holds_still(robot: RobotConfig) -> None:
    """With zero setpoints for 2 s nothing moves: motors, encoders and tool stay put."""
    plant = JointPlant(robot, PlantConfig(), DT, START)
    motors, counts, tool = plant.motor_position_rad, plant.encoder_counts(), plant.tool_position_m
    for _ in range(240):
        plant.step(np.zeros(5))
    np.testing.assert_array_equal(plant.motor_position_rad, motors)
    np.testing.assert_array_equal(plant.encoder_counts(), counts)
    np.testing.assert_array_equal(plant.tool_position_m, tool)
    assert math.isclose(plant.time_s, 2.0)


def test_constant_motor_velocity_integrates_through_delay_and_lag(robot: RobotConfig) -> None:
    """A constant setpoint appears after the delay and is followed with lag tau:
    m(t) = m0 + v (t' - tau (1 - exp(-t'/tau))), t' = t - delay dt, on every motor."""
    config = PlantConfig()
    tau, delay = config.servo.tau_s, config.servo.delay_samples
    plant = JointPlant(robot, config, DT, START)
    m0 = plant.motor_position_rad
    v = np.array([10.0, -20.0, 15.0, 5.0, -8.0])
    for _ in range(120):
        plant.step(v)
    t = plant.time_s - delay * DT
    expected = m0 + v * (t - tau * (1.0 - math.exp(-t / tau)))
    np.testing.assert_allclose(plant.motor_position_rad, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(plant.motor_velocity_rad_s, v * (1 - math.exp(-t / tau)), rtol=1e-12)


def test_ideal_servo_integrates_exactly(robot: RobotConfig) -> None:
    """With the ideal servo a constant setpoint integrates to m0 + v t."""
    plant = JointPlant(robot, _plant_config(servo={"model": "ideal"}), DT, START)
    m0 = plant.motor_position_rad
    v = np.array([10.0, -20.0, 15.0, 5.0, -8.0])
    for _ in range(60):
        plant.step(v)
    np.testing.assert_allclose(plant.motor_position_rad, m0 + v * 60 * DT, rtol=1e-13)


def test_motor_speed_saturates(robot: RobotConfig) -> None:
    """A setpoint beyond the motor limit settles at the limit (300 rad/s)."""
    plant = JointPlant(robot, PlantConfig(), DT, START)
    for _ in range(60):
        plant.step(np.array([1000.0, 0.0, 0.0, 0.0, 0.0]))
    assert math.isclose(plant.motor_velocity_rad_s[0], 300.0, rel_tol=1e-6)


def test_encoders_are_quantised(robot: RobotConfig) -> None:
    """Encoder counts are int64, the nearest whole count of each motor angle."""
    plant = JointPlant(robot, PlantConfig(), DT, START)
    for _ in range(30):
        plant.step(np.array([3.3, -2.1, 1.7, 0.9, 0.4]))
    counts = plant.encoder_counts()
    assert counts.dtype == np.int64
    resolution = plant.motor_map.rad_per_count
    assert np.all(np.abs(counts * resolution - plant.motor_position_rad) <= 0.5 * resolution)
    np.testing.assert_array_equal(counts, np.rint(plant.motor_position_rad / resolution))


def test_tool_velocity_is_the_derivative_of_the_tool_position(robot: RobotConfig) -> None:
    """The reported tool velocity matches the central difference of the tool position."""
    plant = JointPlant(robot, _plant_config(servo={"model": "ideal"}), DT / 10, START)
    v = np.array([20.0, -15.0, 10.0, 0.0, 0.0])
    positions, velocities = [], []
    for _ in range(50):
        plant.step(v)
        positions.append(plant.tool_position_m)
        velocities.append(plant.tool_velocity_m_per_s)
    numeric = (positions[-1] - positions[-3]) / (2 * plant.dt_s)
    np.testing.assert_allclose(velocities[-2], numeric, rtol=1e-5)


def test_contact_wrench_in_base_and_sensor_frames(robot: RobotConfig) -> None:
    """Pressed 1 mm into a table: Fz = -kE x 1 mm in the base frame, +kE x 1 mm on the sensor's
    z (it points down), no moment with the force along the tool axis; moving the surface changes
    the force (the fault-injection hook)."""
    config = _plant_config(environment={"height_m": 0.601, "stiffness_n_per_m": 1e5})
    plant = JointPlant(robot, config, DT, START)
    wrench = plant.contact_wrench_base()
    np.testing.assert_allclose(wrench, [0.0, 0.0, -100.0, 0.0, 0.0, 0.0], atol=1e-9)
    sensor = plant.contact_wrench_sensor()
    np.testing.assert_allclose(sensor[2], 100.0, atol=1e-9)
    np.testing.assert_allclose(plant.sensor_rotation @ sensor[:3], wrench[:3], atol=1e-12)
    plant.environment.offset_m = -0.002
    np.testing.assert_array_equal(plant.contact_wrench_base(), 0.0)


def test_sliding_friction_gives_a_moment_about_the_sensor(robot: RobotConfig) -> None:
    """Sliding along +y in contact: friction on +y at the tip, so a moment about the sensor centre
    equal to (p_tip - p_sensor) x F, expressed consistently in both frames."""
    config = _plant_config(environment={"height_m": 0.601, "stiffness_n_per_m": 1e5})
    plant = JointPlant(robot, config, DT, START)
    loop = PositionLoop(robot)
    target = START.copy()
    for _ in range(30):  # slide along +y at 50 mm/s, held at the same height
        target[1] += 0.05 * DT
        res = loop.update(plant.joint_position_rad, target, np.array([0.0, 0.05, 0.0]))
        plant.step(res.motor_velocity_rad_s)
    wrench = plant.contact_wrench_base()
    assert wrench[1] > 0.2 * 0.3 * abs(wrench[2])  # friction along +y, mu = 0.3 (fading at start)
    lever = plant.kinematics.d5 - plant.kinematics.d5_sensor
    np.testing.assert_allclose(wrench[3], lever * wrench[1], rtol=1e-3)  # (0, 0, -L) x (0, Fy, Fz)
    sensor = plant.contact_wrench_sensor()
    np.testing.assert_allclose(plant.sensor_rotation @ sensor[3:], wrench[3:], atol=1e-9)


def test_position_loop_drives_the_plant_to_a_target(robot: RobotConfig) -> None:
    """The full robot path in closed loop (encoders -> joints -> position loop -> motors -> plant):
    a 10 cm move converges through the lag servo, the tool keeps pointing down."""
    plant = JointPlant(robot, PlantConfig(), DT, START)
    loop = PositionLoop(robot)
    q = np.zeros(5)
    target = START + np.array([-0.05, 0.08, 0.03])
    for _ in range(480):
        plant.motor_map.counts_to_joints_into(plant.encoder_counts(), q)
        res = loop.update(q, target, np.zeros(3))
        plant.step(res.motor_velocity_rad_s)
    assert np.linalg.norm(plant.tool_position_m - target) < 5e-5  # encoder resolution
    np.testing.assert_allclose(plant.sensor_rotation[:, 2], [0.0, 0.0, -1.0], atol=1e-4)


def test_driven_into_a_joint_limit_through_the_lag_servo(robot: RobotConfig) -> None:
    """A large commanded motion through the servo model: commanded speeds never exceed their limits
    and the joints stay in range. The actual motor speeds stay within theirs; the actual speed of
    axis 2 exceeds its limit by 2.2 %: its motor speed was computed with the ball-screw ratio of the
    measured angle, and by the time the lagging servo delivers it (one sample plus tau) the ratio
    has fallen by about that much."""
    plant = JointPlant(robot, PlantConfig(), DT, START)
    loop = PositionLoop(robot)
    lim = loop.limits
    q = np.zeros(5)
    worst_cmd, worst_joint, worst_motor, reported = 0.0, 0.0, 0.0, set()
    for _ in range(600):
        plant.motor_map.counts_to_joints_into(plant.encoder_counts(), q)
        res = loop.update(q, np.array([2.0, -0.5, 0.2]), np.zeros(3))
        reported.add(res.limit)
        worst_cmd = max(
            worst_cmd,
            float(np.max(np.abs(res.joint_velocity_rad_s) / lim.velocity_max)),
            float(np.max(np.abs(res.motor_velocity_rad_s) / lim.motor_velocity_max)),
        )
        plant.step(res.motor_velocity_rad_s)
        joint_ratio = np.abs(plant.joint_velocity_rad_s) / lim.velocity_max
        worst_joint = max(worst_joint, float(np.max(joint_ratio)))
        motor_ratio = np.abs(plant.motor_velocity_rad_s) / lim.motor_velocity_max
        worst_motor = max(worst_motor, float(np.max(motor_ratio)))
        assert lim.within_limits(plant.joint_position_rad, -2 * lim.tolerance)
    assert worst_cmd <= 1.0 + 1e-12
    assert worst_motor <= 1.0 + 1e-12
    assert worst_joint <= 1.025
    assert "joint_position" in reported and None not in reported
