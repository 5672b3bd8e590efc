"""The drivers on the project's own joint-space plant (config/sim.yaml and its CAN variants)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from irb6_hil.composition import load_config
from irb6_hil.drivers.registry import open_drivers
from irb6_hil.sim.joint_plant import JointPlant
from tests.drivers.conftest import can_settings

SIM = "config/sim.yaml"
VARIANTS: dict[str, list[str]] = {
    "sim-daq": [],
    "jr3-mock": ["drivers.force_sensor=jr3-mock"],
    "can": [
        "drivers.force_sensor=can",
        "drivers.actuator=can",
    ],
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_drivers_on_the_joint_plant(variant: str) -> None:
    """open_drivers(config/sim.yaml) builds the JointPlant at the task's start; encoder feedback
    matches the plant's own encoders; a setpoint moves the motor; the sensor reads the contact."""
    overrides = list(VARIANTS[variant])
    if variant == "can":
        settings: dict[str, Any] = can_settings()
        overrides += [f"drivers.can.{key}={value}" for key, value in settings.items()]
    config = load_config(SIM, overrides, check_stability=False)
    with open_drivers(config) as drivers:
        world = drivers.world
        assert world is not None and isinstance(world.plant, JointPlant)
        plant = world.plant
        np.testing.assert_allclose(plant.tool_position_m, config.task.start_position_m, atol=1e-9)
        state = drivers.actuator.read()
        counts = state.position_rad * config.robot.motors.encoder_counts_per_rev / (2 * np.pi)
        np.testing.assert_allclose(counts, plant.encoder_counts(), atol=1.0)
        drivers.actuator.enable()
        start = state.position_rad.copy()
        for _ in range(60):
            drivers.actuator.read()
            drivers.force_sensor.read()
            drivers.actuator.write(np.array([0.0, 0.0, 0.0, 0.0, 10.0]), 0.02)
        state = drivers.actuator.read()
        sample = drivers.force_sensor.read()
        assert not state.fault, state.reason
        assert state.position_rad[4] - start[4] == pytest.approx(10.0 * 0.5, rel=0.1)
        assert sample.ok, sample.reason
        np.testing.assert_allclose(sample.wrench[:3], plant.contact_wrench_sensor()[:3], atol=1.0)
