"""Shared helpers for the safety tests (pytest puts this folder on sys.path)."""

from __future__ import annotations

from typing import Any

import numpy as np

from irb6_hil.config.loader import validate
from irb6_hil.safety import LimitPipeline, SafetyConfig, SafetyContext, Supervisor, build_pipeline

N_JOINTS = 5
RATE_HZ = 120.0
DT = 1.0 / RATE_HZ
JOINT_LO = np.full(N_JOINTS, -2.0)
JOINT_HI = np.full(N_JOINTS, 2.0)
MOTOR_MAX = np.array([40.0, 50.0, 60.0, 70.0, 80.0])
# A fixed "Jacobian inverse" and "joints to motors" map: the joint and motor commands are linear
# images of the tool velocity, as the loop fills them.
JOINT_PER_CART = np.random.default_rng(7).uniform(-3.0, 3.0, size=(N_JOINTS, 3))
MOTOR_PER_JOINT = np.diag([120.0, 80.0, 80.0, 60.0, 40.0])
MOTOR_PER_CART = MOTOR_PER_JOINT @ JOINT_PER_CART
START = np.array([0.67, 0.0, 0.10])


def safety_config(**overrides: Any) -> SafetyConfig:
    """A SafetyConfig with ``overrides`` applied (validated like a file)."""
    return validate(SafetyConfig, overrides, "test")


def make_pipeline(config: SafetyConfig | None = None, motor_max: Any = MOTOR_MAX) -> LimitPipeline:
    """The real pipeline for the test robot (5 joints of +-2 rad, motor limits MOTOR_MAX)."""
    return build_pipeline(
        config or SafetyConfig(),
        joint_lower_rad=JOINT_LO,
        joint_upper_rad=JOINT_HI,
        motor_speed_limit_rad_per_s=motor_max,
    )


def make_supervisor(config: SafetyConfig | None = None) -> Supervisor:
    """A supervisor over the real pipeline."""
    config = config or SafetyConfig()
    return Supervisor(config, make_pipeline(config))


def nominal_context() -> SafetyContext:
    """A healthy context: tool inside both boxes, joints mid-range, fresh sensor, no command."""
    ctx = SafetyContext.zeros(N_JOINTS)
    ctx.measured_position[:] = START
    ctx.commanded_position[:] = START
    ctx.joint_positions[:] = 0.0
    ctx.force[:] = (0.0, 0.0, -1.0)
    ctx.force_prev[:] = ctx.force
    ctx.dt = DT
    return ctx


def set_command(ctx: SafetyContext, velocity: Any) -> None:
    """Fill the command with a tool velocity and its joint and motor images."""
    v = np.asarray(velocity, dtype=float)
    ctx.command.cart_velocity[:] = v
    ctx.command.joint_velocity[:] = JOINT_PER_CART @ v
    ctx.command.motor_velocity[:] = MOTOR_PER_CART @ v


def consistent(ctx: SafetyContext, rtol: float = 1e-9) -> bool:
    """True when the joint and motor commands are still the images of the tool velocity."""
    v = ctx.command.cart_velocity
    return bool(
        np.allclose(ctx.command.joint_velocity, JOINT_PER_CART @ v, rtol=rtol, atol=1e-12)
        and np.allclose(ctx.command.motor_velocity, MOTOR_PER_CART @ v, rtol=rtol, atol=1e-9)
    )


def speed(ctx: SafetyContext) -> float:
    """The commanded tool speed, m/s."""
    return float(np.linalg.norm(ctx.command.cart_velocity))
