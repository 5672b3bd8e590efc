"""Forward kinematics, task Jacobian, damped inverse and inverse kinematics of the IRb 6."""

from __future__ import annotations

import math

import numpy as np

from irb6_hil.config import validate
from irb6_hil.robot import DampedInverse, JointLimits, Kinematics, RobotConfig

N_POSES = 10_000


def test_reference_pose_puts_the_flange_where_the_reference_says(kin: Kinematics) -> None:
    """phi2 = 90, phi3 = 0, phi4 = -90 deg: flange at (0.670, 0, 1.055) m, tool pointing down."""
    q = np.radians([0.0, 90.0, 0.0, -90.0, 0.0])
    np.testing.assert_allclose(kin.point(q, kin.d5_flange), [0.670, 0.0, 1.055], atol=1e-12)
    np.testing.assert_allclose(kin.flange_rotation(q)[:, 2], [0.0, 0.0, -1.0], atol=1e-12)
    tip = kin.tool_position(q)
    np.testing.assert_allclose(tip, [0.670, 0.0, 1.055 - 0.140], atol=1e-12)


def test_closed_forms_match_the_dh_product(
    kin: Kinematics, limits: JointLimits, rng: np.random.Generator
) -> None:
    """Position and flange rotation equal the product of the five DH matrices of the table."""
    q = limits.sample(rng, 1000)
    chain = kin.dh_chain(q, kin.d5_flange)
    np.testing.assert_allclose(kin.point(q, kin.d5_flange), chain[:, :3, 3], atol=1e-13)
    np.testing.assert_allclose(kin.flange_rotation(q), chain[:, :3, :3], atol=1e-13)
    np.testing.assert_allclose(kin.tool_position(q), kin.dh_chain(q)[:, :3, 3], atol=1e-13)


def test_axes_3_and_4_are_absolute_angles(kin: Kinematics) -> None:
    """Moving the lower arm (phi2) with phi3 and phi4 fixed keeps the hand pointing down."""
    for phi2 in np.radians([50.0, 70.0, 110.0, 130.0]):
        q = np.array([0.3, phi2, -0.2, -math.pi / 2, 0.1])
        np.testing.assert_allclose(kin.flange_rotation(q)[:, 2], [0.0, 0.0, -1.0], atol=1e-12)


def test_inverse_after_forward_closed_form(
    kin: Kinematics, limits: JointLimits, rng: np.random.Generator
) -> None:
    """Closed-form IK after FK over 10,000 random poses in range: same joints, position < 1e-9 m."""
    q = limits.sample(rng, N_POSES)
    task = kin.task_coordinates(q)
    q_back = kin.inverse(task)
    assert np.max(np.linalg.norm(kin.tool_position(q_back) - task[:, :3], axis=-1)) < 1e-9
    np.testing.assert_allclose(q_back, q, atol=1e-9)


def test_inverse_after_forward_newton(
    kin: Kinematics, limits: JointLimits, rng: np.random.Generator
) -> None:
    """Newton IK with the damped inverse over 10,000 random poses: position error < 1e-9 m.

    Started from the reference pose (q1 seeded with the target's azimuth), iterates kept inside
    the joint ranges, so it finds the very joints the pose came from.
    """
    q = limits.sample(rng, N_POSES)
    task = kin.task_coordinates(q)
    q0 = np.radians(RobotConfig().reference_pose_deg)
    bounds = (limits.position_min, limits.position_max)
    q_back, converged = kin.solve_ik(task, q0, bounds=bounds)
    assert converged.all()
    error = np.linalg.norm(kin.tool_position(q_back) - task[:, :3], axis=-1)
    assert np.max(error) < 1e-9
    np.testing.assert_allclose(kin.task_coordinates(q_back)[:, 3:], task[:, 3:], atol=1e-12)
    np.testing.assert_allclose(q_back, q, atol=1e-9)


def test_unreachable_target_gives_nan(kin: Kinematics) -> None:
    """A target beyond the arm's reach has no closed-form solution: NaN, not a wrong pose."""
    q = kin.inverse(np.array([3.0, 0.0, 0.7, -math.pi / 2, 0.0]))
    assert np.isnan(q[1:3]).all()


def _central_difference(kin: Kinematics, q: np.ndarray, h: float) -> np.ndarray:
    jac = np.empty((*q.shape[:-1], 5, 5))
    for j in range(5):
        step = np.zeros(5)
        step[j] = h
        jac[..., :, j] = (kin.task_coordinates(q + step) - kin.task_coordinates(q - step)) / (2 * h)
    return jac


def test_jacobian_matches_central_differences(
    kin: Kinematics, limits: JointLimits, rng: np.random.Generator
) -> None:
    """Analytic Jacobian vs central differences at 1,000 poses: relative error < 1e-6."""
    q = limits.sample(rng, 1000)
    analytic = kin.jacobian(q)
    numeric = _central_difference(kin, q, 1e-6)
    relative = np.linalg.norm(analytic - numeric, axis=(-2, -1)) / np.linalg.norm(
        analytic, axis=(-2, -1)
    )
    assert np.max(relative) < 1e-6


def test_manipulability_is_the_determinant(
    kin: Kinematics, limits: JointLimits, rng: np.random.Generator
) -> None:
    """|det J| equals rho a2 a3 |sin(phi2 - phi3)|."""
    q = limits.sample(rng, 1000)
    np.testing.assert_allclose(
        kin.manipulability(q), np.abs(np.linalg.det(kin.jacobian(q))), rtol=1e-10
    )


def test_per_cycle_evaluation_matches_vectorised(
    kin: Kinematics, limits: JointLimits, rng: np.random.Generator
) -> None:
    """evaluate_into, tool_position_into and sensor_pose_into equal the vectorised functions."""
    task, jac = np.zeros(5), kin.new_jacobian_buffer()
    position, rotation = np.zeros(3), np.zeros((3, 3))
    for q in limits.sample(rng, 200):
        kin.tool_position_into(q, position)
        np.testing.assert_allclose(position, kin.tool_position(q), atol=1e-14)
        w = kin.evaluate_into(q, task, jac)
        np.testing.assert_allclose(task, kin.task_coordinates(q), atol=1e-14)
        np.testing.assert_allclose(jac, kin.jacobian(q), atol=1e-14)
        assert math.isclose(w, float(kin.manipulability(q)), rel_tol=1e-12)
        kin.sensor_pose_into(q, position, rotation)
        np.testing.assert_allclose(position, kin.sensor_position(q), atol=1e-14)
        np.testing.assert_allclose(rotation, kin.sensor_rotation(q), atol=1e-14)


def test_sensor_rotation_is_a_rotation_with_the_mount_yaw(
    limits: JointLimits, rng: np.random.Generator
) -> None:
    """R_base_sensor is a rotation (orthonormal, det +1): the flange's turned by the mount yaw."""
    robot = validate(RobotConfig, {"geometry": {"sensor_mount_yaw_deg": 30.0}}, "test")
    kin = Kinematics(robot)
    q = limits.sample(rng, 500)
    rot = kin.sensor_rotation(q)
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-13
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-13)
    flange = kin.flange_rotation(q)
    cos_yaw = np.einsum("...i,...i->...", rot[..., 0], flange[..., 0])
    np.testing.assert_allclose(cos_yaw, math.cos(math.radians(30.0)), atol=1e-13)
    np.testing.assert_allclose(rot[..., 2], flange[..., 2], atol=1e-13)


def test_sensor_axes_stay_fixed_in_the_world_when_roll_is_held(kin: Kinematics) -> None:
    """Tool down, task roll = q5 - q1 held: the sensor axes do not turn as axis 1 turns."""
    rotations = [
        kin.sensor_rotation(np.array([q1, 1.5, -0.1, -math.pi / 2, q1 + 0.2]))
        for q1 in (-2.0, 0.0, 1.0)
    ]
    for rot in rotations[1:]:
        np.testing.assert_allclose(rot, rotations[0], atol=1e-12)


def test_damping_rises_as_manipulability_falls(robot: RobotConfig) -> None:
    """No damping above the threshold; lambda^2 grows monotonically to max_damping^2 at w = 0."""
    inverse = DampedInverse(robot.inverse)
    w0 = robot.inverse.manipulability_threshold
    w = np.linspace(0.0, 2 * w0, 101)
    lam2 = inverse.damping_squared(w)
    assert np.all(lam2[w >= w0] == 0.0)
    assert np.all(np.diff(lam2) <= 0.0)
    assert math.isclose(float(lam2[0]), robot.inverse.max_damping**2)


def test_damped_inverse_is_exact_away_from_singularities(
    kin: Kinematics, limits: JointLimits, rng: np.random.Generator
) -> None:
    """Where w >= threshold the damped inverse is J^-1 (vectorised and per-cycle forms)."""
    q = limits.sample(rng, 500)
    w = kin.manipulability(q)
    q, w = q[w > kin.inverse_solver.threshold], w[w > kin.inverse_solver.threshold]
    jac = kin.jacobian(q)
    v = rng.normal(size=(len(q), 5))
    expected = np.linalg.solve(jac, v[..., None])[..., 0]
    np.testing.assert_allclose(kin.inverse_solver.solve(jac, v, w), expected, atol=1e-9)
    out = np.zeros(5)
    for k in range(len(q)):  # the per-cycle path solves with the IRb 6 structure (Cramer's rule)
        assert kin.inverse_solver.solve_into(jac[k], v[k], float(w[k]), out) == 0.0
        np.testing.assert_allclose(out, expected[k], rtol=1e-10, atol=1e-12)


def test_damped_inverse_stays_bounded_at_a_singularity(kin: Kinematics) -> None:
    """Tool exactly over axis 1 (det J = 0): finite joint speeds, |qdot| <= |v| / (2 lambda)."""
    phi2 = math.radians(120.0)
    phi3 = -math.acos(-kin.a2 * math.cos(phi2) / kin.a3)  # rho = 0 with the tool pointing down
    q = np.array([0.0, phi2, phi3, -math.pi / 2, 0.0])
    w = float(kin.manipulability(q))
    assert w < 1e-15
    jac = kin.jacobian(q)
    v = np.array([0.1, 0.1, 0.0, 0.0, 0.0])
    out = np.zeros(5)
    lam2 = kin.inverse_solver.solve_into(jac, v, w, out)
    assert math.isclose(lam2, kin.inverse_solver.max_damping**2)
    assert np.isfinite(out).all()
    assert np.linalg.norm(out) <= np.linalg.norm(v) / (2 * math.sqrt(lam2)) + 1e-12
    np.testing.assert_allclose(out, kin.inverse_solver.solve(jac, v, np.array(w)), atol=1e-12)
