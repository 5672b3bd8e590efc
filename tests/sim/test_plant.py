"""The Cartesian simulator's parts: servo model, surfaces and contact, sensor, determinism."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from irb6_hil.composition import load_config
from irb6_hil.sim.config import EnvironmentConfig, SensorModelConfig, ServoConfig
from irb6_hil.sim.environment import Environment
from irb6_hil.sim.runner import run_experiment
from irb6_hil.sim.sensor_model import SensorModel
from irb6_hil.sim.servo import LagServo

DT = 1.0 / 120.0


def test_lag_servo_step_response_is_first_order_after_delay() -> None:
    """A velocity step shows the configured delay, then v = u (1 - exp(-t / tau))."""
    servo = LagServo(ServoConfig(tau_s=0.025, delay_samples=2, max_acceleration_m_per_s2=1e6),
                     DT, np.zeros(1))  # fmt: skip
    command = np.array([0.1])
    velocities = []
    for _ in range(10):
        servo.step(command)
        velocities.append(float(servo.velocity[0]))
    assert velocities[0] == 0.0 and velocities[1] == 0.0
    for k in range(2, 10):
        expected = 0.1 * (1.0 - math.exp(-(k - 1) * DT / 0.025))
        assert velocities[k] == pytest.approx(expected, rel=1e-12)


def test_lag_servo_saturates_velocity_and_acceleration() -> None:
    """The velocity never exceeds its limit nor changes faster than the acceleration limit."""
    config = ServoConfig(tau_s=0.01, delay_samples=0, max_velocity_m_per_s=0.2,
                         max_acceleration_m_per_s2=2.0)  # fmt: skip
    servo = LagServo(config, DT, np.zeros(3))
    previous = servo.velocity.copy()
    for _ in range(100):
        servo.step(np.array([5.0, -5.0, 0.1]))
        assert np.all(np.abs(servo.velocity) <= 0.2 + 1e-12)
        assert np.all(np.abs(servo.velocity - previous) <= 2.0 * DT + 1e-12)
        previous = servo.velocity.copy()


def test_contact_is_unilateral_with_friction_along_motion() -> None:
    """No force above the surface; pushing in gives Fz < 0; sliding +y gives Fy = +mu |Fn|."""
    env = Environment(EnvironmentConfig(stiffness_n_per_m=1e5, damping_n_s_per_m=0.0,
                                        friction_mu=0.3))  # fmt: skip
    assert np.all(env.force(np.array([0.0, 0.0, 0.001]), np.zeros(3)) == 0.0)
    force = env.force(np.array([0.0, 0.0, -0.0004]), np.array([0.0, 0.1, 0.0]))
    assert force[2] == pytest.approx(-40.0)
    assert force[1] == pytest.approx(0.3 * 40.0)
    # Withdrawing fast: the damper may not pull the tool into the surface.
    damped = Environment(EnvironmentConfig(stiffness_n_per_m=1e5, damping_n_s_per_m=1e4))
    assert damped.force(np.array([0.0, 0.0, -1e-5]), np.array([0.0, 0.0, 1.0]))[2] == 0.0


def test_incline_rises_along_y() -> None:
    """A 3 degree incline is z = y tan(3 deg); penetration is measured along its normal."""
    env = Environment(EnvironmentConfig(surface="incline", incline_deg=3.0))
    y = 0.2
    height = env.surface_height(y)
    assert height == pytest.approx(y * math.tan(math.radians(3.0)))
    assert env.penetration(np.array([0.0, y, height])) == pytest.approx(0.0, abs=1e-15)
    assert env.penetration(np.array([0.0, y, height - 0.001])) > 0.0


def test_sensor_quantises_to_full_scale_counts() -> None:
    """Without noise the sensor reports multiples of FS / 16384 after its lag."""
    sensor = SensorModel(SensorModelConfig(noise_std_n=0.0), DT, np.random.default_rng(0))
    for _ in range(200):
        measured = sensor.measure(np.array([1.0, -2.0, -40.0]))
    steps = np.array([100.0, 100.0, 200.0]) / 16384
    assert np.allclose(np.round(measured / steps) * steps, measured)
    assert measured[2] == pytest.approx(-40.0, abs=steps[2])


def test_simulation_is_deterministic_with_a_seed(config_dir: Path) -> None:
    """The same seed gives the same run bit for bit; another seed gives other noise."""
    config = load_config(config_dir / "paper-flat.yaml")
    first = run_experiment(config)
    second = run_experiment(config)
    assert np.array_equal(first.force_n, second.force_n)
    other = run_experiment(load_config(config_dir / "paper-flat.yaml", ["plant.seed=7"]))
    assert not np.array_equal(first.force_n, other.force_n)


def test_ideal_servo_follows_command_one_sample_late(config_dir: Path) -> None:
    """With ideal position control the tool is where xC was one cycle earlier."""
    config = load_config(config_dir / "paper-flat.yaml", ["plant.servo.model=ideal"])
    trace = run_experiment(config)
    assert np.allclose(trace.position_m[1:], trace.xc_m[:-1])
