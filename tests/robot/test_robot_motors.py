"""Joints <-> motors: round trips, the ball-screw ratio over the stroke, encoders, velocity maps."""

from __future__ import annotations

import math

import numpy as np

from irb6_hil.config import validate
from irb6_hil.robot import BallScrew, JointLimits, MotorMap, RobotConfig

N_POSES = 10_000


def test_motor_map_inverts(
    motor_map: MotorMap, limits: JointLimits, rng: np.random.Generator
) -> None:
    """motors_to_joints(joints_to_motors(q)) == q within 1e-9 rad over 10,000 poses."""
    q = limits.sample(rng, N_POSES)
    m = motor_map.joints_to_motors(q)
    assert np.max(np.abs(motor_map.motors_to_joints(m) - q)) < 1e-9
    assert np.max(np.abs(motor_map.joints_to_motors(motor_map.motors_to_joints(m)) - m)) < 1e-9


def test_motor_map_inverts_with_a_coupled_wrist(
    limits: JointLimits, rng: np.random.Generator
) -> None:
    """With a non-identity wrist coupling the map still inverts and couples only axes 4 and 5."""
    robot = validate(RobotConfig, {"motors": {"wrist_coupling": [[1.0, 0.0], [0.3, 1.0]]}}, "t")
    motor_map = MotorMap(robot)
    q = limits.sample(rng, N_POSES)
    m = motor_map.joints_to_motors(q)
    assert np.max(np.abs(motor_map.motors_to_joints(m) - q)) < 1e-9
    # moving only joint 4 turns motor 5 too (roll motor compensates the bend-to-roll coupling)
    reference = motor_map.reference
    bent = reference + np.array([0.0, 0.0, 0.0, 0.1, 0.0])
    dm = motor_map.joints_to_motors(bent) - motor_map.joints_to_motors(reference)
    np.testing.assert_allclose(dm[:3], 0.0, atol=1e-15)
    assert abs(dm[4]) > 1.0


def test_reference_pose_is_encoder_zero(motor_map: MotorMap) -> None:
    """The reference pose maps to motor angle 0 on every axis."""
    np.testing.assert_allclose(motor_map.joints_to_motors(motor_map.reference), 0.0, atol=1e-12)


def test_ball_screw_ratio_varies_over_the_stroke(robot: RobotConfig) -> None:
    """ds/dpsi over the 133..333 mm stroke spans about 92..138 mm/rad, as the reference says.

    The moment arm peaks at the lever length (140 mm) where screw and lever are perpendicular; over
    the axis-2 joint range (50..130 deg) it spans 96.6..140 mm/rad, +-18 % about its mean.
    """
    screw = BallScrew(robot.screw_axis2)
    d, r = screw.d, screw.r
    stroke = np.linspace(0.133, 0.333, 2001)
    psi = np.arccos((d * d + r * r - stroke**2) / (2 * d * r))
    ratio_mm = d * r * np.sin(psi) / stroke * 1000.0
    assert 91.0 < ratio_mm.min() < 93.0
    assert 138.0 <= ratio_mm.max() <= 140.0 + 1e-9
    phi = np.radians(np.linspace(50.0, 130.0, 801))
    over_range = screw.length_per_psi(phi) * 1000.0
    assert 95.0 < over_range.min() < 98.0
    assert 139.0 < over_range.max() <= 140.0 + 1e-9
    spread = (over_range.max() - over_range.min()) / (over_range.max() + over_range.min())
    assert 0.15 < spread < 0.25
    lengths = screw.length(phi) * 1000.0
    assert lengths.min() >= 133.0
    assert lengths.max() <= 333.0


def test_screw_motor_ratio_follows_the_angle(motor_map: MotorMap, limits: JointLimits) -> None:
    """The joint-to-motor ratio of the screw axes changes with the angle; axes 1, 4, 5 are fixed."""
    phi2 = np.linspace(limits.position_min[1], limits.position_max[1], 50)
    q = np.tile(motor_map.reference, (50, 1))
    q[:, 1] = phi2
    diag = np.abs(np.diagonal(motor_map.jacobian(q), axis1=-2, axis2=-1))
    assert diag[:, 1].max() / diag[:, 1].min() > 1.4
    for axis in (0, 3, 4):
        assert np.ptp(diag[:, axis]) == 0.0


def test_motor_jacobian_matches_central_differences(
    motor_map: MotorMap, limits: JointLimits, rng: np.random.Generator
) -> None:
    """dm/dq against central differences of the motor map: relative error < 1e-6."""
    q = limits.sample(rng, 1000)
    h = 1e-6
    numeric = np.empty((1000, 5, 5))
    for j in range(5):
        step = np.zeros(5)
        step[j] = h
        diff = motor_map.joints_to_motors(q + step) - motor_map.joints_to_motors(q - step)
        numeric[:, :, j] = diff / (2 * h)
    analytic = motor_map.jacobian(q)
    relative = np.linalg.norm(analytic - numeric, axis=(-2, -1)) / np.linalg.norm(
        analytic, axis=(-2, -1)
    )
    assert np.max(relative) < 1e-6


def test_velocity_maps_invert(
    motor_map: MotorMap, limits: JointLimits, rng: np.random.Generator
) -> None:
    """Joint velocity -> motor velocity -> joint velocity is the identity."""
    q = limits.sample(rng, 1000)
    qdot = rng.normal(size=(1000, 5))
    mdot = motor_map.joint_to_motor_velocity(q, qdot)
    np.testing.assert_allclose(motor_map.motor_to_joint_velocity(q, mdot), qdot, atol=1e-12)


def test_encoder_counts_quantise_and_map_back(
    motor_map: MotorMap, limits: JointLimits, rng: np.random.Generator
) -> None:
    """Counts are int64 rounded to the nearest count; they map back within half a count."""
    q = limits.sample(rng, 1000)
    m = motor_map.joints_to_motors(q)
    counts = motor_map.motors_to_counts(m)
    assert counts.dtype == np.int64
    m_back = counts * motor_map.rad_per_count
    assert np.max(np.abs(m_back - m)) <= 0.5 * motor_map.rad_per_count + 1e-12
    q_back = motor_map.counts_to_joints(counts)
    # half a count through the inverse Jacobian of the map
    bound = (
        0.5 * motor_map.rad_per_count * np.abs(np.linalg.inv(motor_map.jacobian(q))).sum(axis=-1)
    )
    assert np.all(np.abs(q_back - q) <= bound + 1e-12)


def test_per_cycle_paths_match_vectorised(
    motor_map: MotorMap, limits: JointLimits, rng: np.random.Generator
) -> None:
    """The per-cycle *_into methods equal the vectorised functions."""
    out, jac = np.zeros(5), motor_map.new_jacobian_buffer()
    for q in limits.sample(rng, 200):
        m = motor_map.joints_to_motors(q)
        counts = motor_map.motors_to_counts(m)
        motor_map.counts_to_joints_into(counts, out)
        np.testing.assert_allclose(out, motor_map.counts_to_joints(counts), atol=1e-13)
        motor_map.motors_to_joints_into(m, out)
        np.testing.assert_allclose(out, q, atol=1e-12)
        motor_map.jacobian_into(q, jac)
        np.testing.assert_allclose(jac, motor_map.jacobian(q), rtol=1e-13)
        mdot = rng.normal(size=5) * 50.0
        motor_map.motor_to_joint_velocity_into(q, mdot, out)
        np.testing.assert_allclose(out, motor_map.motor_to_joint_velocity(q, mdot), atol=1e-13)


def test_joint_speed_limits_fit_the_motors(motor_map: MotorMap, limits: JointLimits) -> None:
    """At the joint speed limits the motors stay under theirs on the default IRb 6 (all angles)."""
    q = np.tile(motor_map.reference, (101, 1))
    for axis in (1, 2):
        q[:, axis] = np.linspace(limits.position_min[axis], limits.position_max[axis], 101)
    diag = np.abs(np.diagonal(motor_map.jacobian(q), axis1=-2, axis2=-1))
    assert np.all(diag * limits.velocity_max <= limits.motor_velocity_max)
    assert math.isclose(float(diag[0, 0]), 120.0)
