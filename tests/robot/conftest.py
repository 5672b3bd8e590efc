"""Shared fixtures of the robot-model tests: the IRb 6 description and its models."""

from __future__ import annotations

import numpy as np
import pytest

from irb6_hil.robot import JointLimits, Kinematics, MotorMap, RobotConfig


@pytest.fixture(scope="module")
def robot() -> RobotConfig:
    """The default robot description (the IRb 6)."""
    return RobotConfig()


@pytest.fixture(scope="module")
def kin(robot: RobotConfig) -> Kinematics:
    """Kinematics of the default IRb 6."""
    return Kinematics(robot)


@pytest.fixture(scope="module")
def motor_map(robot: RobotConfig) -> MotorMap:
    """Motor map of the default IRb 6."""
    return MotorMap(robot)


@pytest.fixture(scope="module")
def limits(robot: RobotConfig) -> JointLimits:
    """Limits of the default IRb 6."""
    return JointLimits(robot)


@pytest.fixture()
def rng() -> np.random.Generator:
    """A seeded generator so every test is deterministic."""
    return np.random.default_rng(20240603)
