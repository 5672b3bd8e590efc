"""The simulator's compiled parts: the sensor noise stream, the servo's position-loop entry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from irb6_hil.sim.config import SensorModelConfig, ServoConfig
from irb6_hil.sim.sensor_model import JR3_COUNTS_FULL_SCALE, NOISE_BLOCK, SensorModel
from irb6_hil.sim.servo import LagServo

DT = 1.0 / 120.0


def test_sensor_noise_is_one_draw_per_sample_across_blocks() -> None:
    """Noise drawn in blocks is the seeded Generator's stream of one 3-vector per sample:
    lag, noise, quantisation match a per-sample reference across two block refills."""
    config = SensorModelConfig(noise_std_n=0.5)
    sensor = SensorModel(config, DT, np.random.default_rng(42))
    reference_rng = np.random.default_rng(42)
    alpha = 1.0 - math.exp(-2.0 * math.pi * config.lag_cutoff_hz * DT)
    step = np.asarray(config.full_scale_n, dtype=np.float64) / JR3_COUNTS_FULL_SCALE
    state = np.zeros(3)
    true_force = np.array([2.0, -1.0, -40.0])
    for _ in range(2 * NOISE_BLOCK + 7):
        state += alpha * (true_force - state)
        noisy = state + reference_rng.normal(0.0, config.noise_std_n, 3)
        expected = np.clip(np.rint(noisy / step), -32768, 32767) * step
        assert np.array_equal(sensor.measure(true_force), expected)


def test_servo_track_is_the_position_loop_into_step() -> None:
    """track(xC, xC', k) moves a five-axis servo exactly as step(xC' + k (xC - x)) does,
    through the delay line and the acceleration limit."""
    config = ServoConfig(tau_s=0.025, delay_samples=2, max_velocity_m_per_s=0.5,
                         max_acceleration_m_per_s2=10.0)  # fmt: skip
    start = np.linspace(-0.2, 0.2, 5)
    tracked = LagServo(config, DT, start)
    stepped = LagServo(config, DT, start)
    rng = np.random.default_rng(3)
    fastest = largest_change = 0.0
    for n in range(300):
        before = tracked.velocity.copy()
        xc, xc_dot = rng.normal(0.0, 0.3, 5), rng.normal(0.0, 0.5, 5)
        if n < 150:  # far away first: saturated, then at the velocity limit
            xc, xc_dot = start + 1.0, np.zeros(5)
        stepped.step(xc_dot + 8.0 * (xc - stepped.position))
        tracked.track(xc, xc_dot, 8.0)
        assert np.array_equal(tracked.position, stepped.position)
        assert np.array_equal(tracked.velocity, stepped.velocity)
        fastest = max(fastest, float(np.max(np.abs(tracked.velocity))))
        largest_change = max(largest_change, float(np.max(np.abs(tracked.velocity - before))))
    assert fastest == pytest.approx(0.5, abs=1e-12)  # both limits were reached
    assert largest_change == pytest.approx(10.0 * DT)
