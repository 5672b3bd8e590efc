"""Kinematics of the 5-axis ASEA IRb 6: forward, task Jacobian, damped inverse, inverse.

DH table (``A = Rz(theta) Tz(d) Tx(a) Rx(alpha)``, frame 0 z up on axis 1), from the reference:

    i  theta               d      a    alpha
    1  q1                  d1     0    +pi/2
    2  phi2                0      a2   0
    3  phi3 - phi2         0      a3   0
    4  phi4 - phi3 + pi/2  0      0    +pi/2
    5  q5                  d5     0    0

with ``d5`` the wrist centre to the point of interest (flange, sensor centre or tool tip).
Because the arm has no offsets, everything lies in the vertical plane through axis 1 at azimuth
``q1``, and the closed forms below follow from the table directly (a test checks them against the
matrix product):

    rho = a2 cos phi2 + a3 cos phi3 + d5 cos phi4         horizontal distance from axis 1
    p   = (rho cos q1, rho sin q1, d1 + a2 sin phi2 + a3 sin phi3 + d5 sin phi4)

Task coordinates ``(x, y, z, pitch, roll)``: the tool tip, the hand axis angle from the horizontal
(``pitch = phi4``, -pi/2 = tool pointing down) and ``roll = q5 - q1``. With the tool pointing down
the flange x axis is at azimuth ``q1 - q5`` in the base frame, so ``roll`` is the rotation about the
tool axis as seen from the base frame: holding it keeps the sensor axes fixed in the world while
axis 1 turns. ``det J = rho a2 a3 sin(phi2 - phi3)``: singular over axis 1 (rho = 0) and with the
arm stretched or folded (phi2 = phi3 mod pi).

Functions taking ``q`` of shape ``(..., 5)`` are vectorised (tests, start-up, IK). Methods ending in
``_into`` are the per-cycle path: scalar math into preallocated arrays.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from irb6_hil.robot.config import InverseConfig, RobotConfig

FloatArray = npt.NDArray[np.float64]


def dh_matrix(theta: FloatArray, d: float, a: float, alpha: float) -> FloatArray:
    """``Rz(theta) Tz(d) Tx(a) Rx(alpha)`` for an array of ``theta``: ``theta.shape + (4, 4)``.

    The DH convention of the reference table.
    """
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    out = np.zeros((*np.shape(theta), 4, 4))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2], out[..., 0, 3] = ct, -st * ca, st * sa, a * ct
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2], out[..., 1, 3] = st, ct * ca, -ct * sa, a * st
    out[..., 2, 1], out[..., 2, 2], out[..., 2, 3] = sa, ca, d
    out[..., 3, 3] = 1.0
    return out


def solve_task_structure_into(jac: FloatArray, v: FloatArray, out: FloatArray) -> None:
    """``out = J^-1 v`` for a task Jacobian with the IRb 6 structure, in scalar arithmetic.

    Rows 3 (pitch) and 4 (roll) of J are ``e4`` and ``e5 - e1`` and column 4 is zero in rows 0-2,
    so ``qdot4 = v3``, ``J[0:3, 0:3] qdot[0:3] = v[0:3] - J[0:3, 3] v3`` (Cramer's rule) and
    ``qdot5 = v4 + qdot1``. About five times faster than ``np.linalg.solve`` on a (5, 5).
    """
    (a, b, c, d, _), (e, f, g, h, _), (i, j, k, m, _) = jac.tolist()[:3]
    v0, v1, v2, v3, v4 = v.tolist()
    r0, r1, r2 = v0 - d * v3, v1 - h * v3, v2 - m * v3
    det = a * (f * k - g * j) - b * (e * k - g * i) + c * (e * j - f * i)
    x0 = (r0 * (f * k - g * j) - b * (r1 * k - g * r2) + c * (r1 * j - f * r2)) / det
    x1 = (a * (r1 * k - g * r2) - r0 * (e * k - g * i) + c * (e * r2 - r1 * i)) / det
    x2 = (a * (f * r2 - r1 * j) - b * (e * r2 - r1 * i) + r0 * (e * j - f * i)) / det
    out[0], out[1], out[2], out[3], out[4] = x0, x1, x2, v3, v4 + x0


class DampedInverse:
    """Damped least-squares inverse whose damping rises as manipulability falls below a threshold.

    ``lambda^2 = max_damping^2 (1 - w / w0)^2`` for ``w < w0``, else 0 (Nakamura's schedule), and
    ``qdot = J^T (J J^T + lambda^2 I)^-1 v``; with no damping this is ``J^-1 v``. With
    ``task_structure`` the undamped per-cycle solve uses :func:`solve_task_structure_into`.
    """

    def __init__(self, config: InverseConfig, task_structure: bool = False) -> None:
        self.task_structure = task_structure
        self.threshold = config.manipulability_threshold
        self.max_damping = config.max_damping
        self._eye = np.eye(5)
        self._a = np.empty((5, 5))

    def damping_squared(self, manipulability: FloatArray | float) -> FloatArray:
        """``lambda^2`` for the given manipulability (any shape)."""
        ratio = np.clip(1.0 - np.asarray(manipulability, dtype=float) / self.threshold, 0.0, 1.0)
        result: FloatArray = (self.max_damping * ratio) ** 2
        return result

    def solve(self, jac: FloatArray, v: FloatArray, manipulability: FloatArray) -> FloatArray:
        """Vectorised: ``jac`` (..., 5, 5), ``v`` (..., 5), ``manipulability`` (...,)."""
        lam2 = self.damping_squared(manipulability)
        a = jac @ np.swapaxes(jac, -1, -2) + lam2[..., None, None] * self._eye
        y = np.linalg.solve(a, v[..., None])[..., 0]
        result: FloatArray = np.einsum("...ji,...j->...i", jac, y)
        return result

    def solve_into(
        self, jac: FloatArray, v: FloatArray, manipulability: float, out: FloatArray
    ) -> float:
        """Per cycle, real-time: one (5, 5) solve into ``out``; returns the ``lambda^2`` used."""
        ratio = 1.0 - manipulability / self.threshold
        if ratio <= 0.0:
            if self.task_structure:
                solve_task_structure_into(jac, v, out)
            else:
                out[:] = np.linalg.solve(jac, v)
            return 0.0
        lam2 = (self.max_damping * min(ratio, 1.0)) ** 2
        a = self._a
        np.matmul(jac, jac.T, out=a)
        a.flat[::6] += lam2
        np.matmul(jac.T, np.linalg.solve(a, v), out=out)
        return lam2


class Kinematics:
    """Forward kinematics, task Jacobian and inverse of the IRb 6 described by a RobotConfig."""

    def __init__(self, robot: RobotConfig) -> None:
        geo = robot.geometry
        self.d1 = geo.base_height_m
        self.a2 = geo.lower_arm_m
        self.a3 = geo.upper_arm_m
        self.d5 = geo.wrist_to_tip_m
        self.d5_flange = geo.wrist_to_flange_m
        self.d5_sensor = geo.wrist_to_sensor_m
        yaw = math.radians(geo.sensor_mount_yaw_deg)
        self._mount_cos, self._mount_sin = math.cos(yaw), math.sin(yaw)
        self.mount_rotation = np.array(
            [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0, 0, 1.0]]
        )
        self.inverse_solver = DampedInverse(robot.inverse, task_structure=True)

    # ---- vectorised ---------------------------------------------------------------------------

    def point(self, q: FloatArray, d5: float | None = None) -> FloatArray:
        """Position (..., 3) of the point at ``d5`` from the wrist centre on the hand axis (tip)."""
        q = np.asarray(q, dtype=float)
        d5 = self.d5 if d5 is None else d5
        q1, p2, p3, p4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        rho = self.a2 * np.cos(p2) + self.a3 * np.cos(p3) + d5 * np.cos(p4)
        z = self.d1 + self.a2 * np.sin(p2) + self.a3 * np.sin(p3) + d5 * np.sin(p4)
        return np.stack((rho * np.cos(q1), rho * np.sin(q1), z), axis=-1)

    def tool_position(self, q: FloatArray) -> FloatArray:
        """Tool tip position (..., 3) in the base frame."""
        return self.point(q)

    def task_coordinates(self, q: FloatArray) -> FloatArray:
        """``(x, y, z, pitch, roll)`` (..., 5) of the tool tip and hand."""
        q = np.asarray(q, dtype=float)
        out = np.empty(q.shape)
        out[..., :3] = self.point(q)
        out[..., 3] = q[..., 3]
        out[..., 4] = q[..., 4] - q[..., 0]
        return out

    def jacobian(self, q: FloatArray) -> FloatArray:
        """Analytic task Jacobian d(x, y, z, pitch, roll)/dq, shape (..., 5, 5)."""
        q = np.asarray(q, dtype=float)
        q1, p2, p3, p4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        c1, s1 = np.cos(q1), np.sin(q1)
        rho = self.a2 * np.cos(p2) + self.a3 * np.cos(p3) + self.d5 * np.cos(p4)
        jac = np.zeros((*q.shape[:-1], 5, 5))
        jac[..., 0, 0], jac[..., 1, 0] = -rho * s1, rho * c1
        for col, (length, phi) in enumerate(((self.a2, p2), (self.a3, p3), (self.d5, p4)), start=1):
            radial = -length * np.sin(phi)
            jac[..., 0, col], jac[..., 1, col] = radial * c1, radial * s1
            jac[..., 2, col] = length * np.cos(phi)
        jac[..., 3, 3] = 1.0
        jac[..., 4, 0], jac[..., 4, 4] = -1.0, 1.0
        return jac

    def manipulability(self, q: FloatArray) -> FloatArray:
        """``|det J| = |rho a2 a3 sin(phi2 - phi3)|`` (...,), in m^2."""
        q = np.asarray(q, dtype=float)
        rho = (
            self.a2 * np.cos(q[..., 1]) + self.a3 * np.cos(q[..., 2]) + self.d5 * np.cos(q[..., 3])
        )
        result: FloatArray = np.abs(rho * self.a2 * self.a3 * np.sin(q[..., 1] - q[..., 2]))
        return result

    def flange_rotation(self, q: FloatArray) -> FloatArray:
        """Rotation (..., 3, 3) of DH frame 5 (the flange) in the base frame."""
        q = np.asarray(q, dtype=float)
        c1, s1 = np.cos(q[..., 0]), np.sin(q[..., 0])
        c4, s4 = np.cos(q[..., 3]), np.sin(q[..., 3])
        c5, s5 = np.cos(q[..., 4]), np.sin(q[..., 4])
        zero = np.zeros_like(c1)
        radial = np.stack((c1, s1, zero), axis=-1)
        normal = np.stack((s1, -c1, zero), axis=-1)  # z1: normal to the arm plane
        up = np.stack((zero, zero, np.ones_like(c1)), axis=-1)
        x4 = -s4[..., None] * radial + c4[..., None] * up
        z4 = c4[..., None] * radial + s4[..., None] * up
        x5 = c5[..., None] * x4 + s5[..., None] * normal
        y5 = -s5[..., None] * x4 + c5[..., None] * normal
        return np.stack((x5, y5, z4), axis=-1)

    def sensor_rotation(self, q: FloatArray) -> FloatArray:
        """``R_base_sensor`` (..., 3, 3): a vector in sensor axes times this is in base axes."""
        result: FloatArray = self.flange_rotation(q) @ self.mount_rotation
        return result

    def sensor_position(self, q: FloatArray) -> FloatArray:
        """The sensor's reference point (its centre) in the base frame, (..., 3)."""
        return self.point(q, self.d5_sensor)

    def dh_chain(self, q: FloatArray, d5: float | None = None) -> FloatArray:
        """The DH table as a product of five matrices, (..., 4, 4): what the closed forms obey."""
        q = np.asarray(q, dtype=float)
        d5 = self.d5 if d5 is None else d5
        half_pi = 0.5 * math.pi
        rows = (
            (q[..., 0], self.d1, 0.0, half_pi),
            (q[..., 1], 0.0, self.a2, 0.0),
            (q[..., 2] - q[..., 1], 0.0, self.a3, 0.0),
            (q[..., 3] - q[..., 2] + half_pi, 0.0, 0.0, half_pi),
            (q[..., 4], d5, 0.0, 0.0),
        )
        out = dh_matrix(*rows[0])
        for row in rows[1:]:
            out = out @ dh_matrix(*row)
        return out

    def inverse(self, task: FloatArray) -> FloatArray:
        """Closed-form inverse of :meth:`task_coordinates`, (..., 5) -> (..., 5).

        Takes the branch with the tool in front of axis 1 (``q1 = atan2(y, x)``) and the elbow above
        the shoulder-wrist line (``phi2 > phi3``, the only one inside the IRb 6 ranges). Unreachable
        targets give NaN rows; joint limits are not checked here (see ``limits.within_limits``).
        """
        task = np.asarray(task, dtype=float)
        x, y, z, pitch, roll = (task[..., i] for i in range(5))
        q1 = np.arctan2(y, x)
        rho_w = np.hypot(x, y) - self.d5 * np.cos(pitch)
        z_w = z - self.d1 - self.d5 * np.sin(pitch)
        dist2 = rho_w**2 + z_w**2
        a2, a3 = self.a2, self.a3
        with np.errstate(invalid="ignore", divide="ignore"):
            cos_delta = (dist2 - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
            cos_beta = (a2 * a2 + dist2 - a3 * a3) / (2.0 * a2 * np.sqrt(dist2))
            ok = (np.abs(cos_delta) <= 1.0) & (np.abs(cos_beta) <= 1.0)
            delta = np.arccos(np.where(ok, cos_delta, np.nan))
            phi2 = np.arctan2(z_w, rho_w) + np.arccos(np.where(ok, cos_beta, np.nan))
        return np.stack((q1, phi2, phi2 - delta, pitch, roll + q1), axis=-1)

    def solve_ik(
        self,
        task: FloatArray,
        q0: FloatArray,
        *,
        tol: float = 1e-13,
        max_iter: int = 60,
        max_step_rad: float = 0.3,
        seed_azimuth: bool = True,
        bounds: tuple[FloatArray, FloatArray] | None = None,
    ) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """Numeric inverse: Newton iterations with the damped inverse, vectorised over poses.

        Returns ``(q, converged)``; a pose has converged when every task error is below ``tol``
        (m, rad). Each step is scaled so that no joint moves more than ``max_step_rad``. With
        ``seed_azimuth`` the start's q1 is the target's azimuth (and q5 follows the target roll):
        from the far side of axis 1, Newton otherwise heads for the reach-behind branch (seen for
        35 of 10,000 random targets, all with |q1| > 169 deg, started from the reference pose).
        ``bounds = (low, high)`` clips every iterate into the joint ranges: inside the IRb 6 ranges
        the solution is unique, while unbounded iterations near the folded corner can end on the
        other elbow branch (12 of those 10,000, exact in position but outside the ranges).
        """
        task = np.asarray(task, dtype=float)
        q = np.broadcast_to(np.asarray(q0, dtype=float), task.shape).copy()
        if seed_azimuth:
            q[..., 0] = np.arctan2(task[..., 1], task[..., 0])
            q[..., 4] = task[..., 4] + q[..., 0]
        converged = np.zeros(task.shape[:-1], dtype=bool)
        for _ in range(max_iter):
            err = task - self.task_coordinates(q)
            converged = np.max(np.abs(err), axis=-1) < tol
            if np.all(converged):
                break
            step = self.inverse_solver.solve(self.jacobian(q), err, self.manipulability(q))
            biggest = np.max(np.abs(step), axis=-1, keepdims=True)
            step *= np.minimum(1.0, max_step_rad / np.maximum(biggest, 1e-300))
            q += np.where(converged[..., None], 0.0, step)
            if bounds is not None:
                np.clip(q, bounds[0], bounds[1], out=q)
        return q, converged

    # ---- per cycle ----------------------------------------------------------------------------

    def evaluate_into(self, q: FloatArray, task_out: FloatArray, jac_out: FloatArray) -> float:
        """Per cycle, real-time: task coordinates and Jacobian into the given arrays.

        ``jac_out`` must hold zeros where the Jacobian is structurally zero (fill it with
        :meth:`new_jacobian_buffer` once). Returns the manipulability ``|det J|``.
        """
        q1, p2, p3, p4, q5 = q.tolist()
        c1, s1 = math.cos(q1), math.sin(q1)
        c2, s2 = math.cos(p2), math.sin(p2)
        c3, s3 = math.cos(p3), math.sin(p3)
        c4, s4 = math.cos(p4), math.sin(p4)
        a2, a3, d5 = self.a2, self.a3, self.d5
        rho = a2 * c2 + a3 * c3 + d5 * c4
        task_out[0] = rho * c1
        task_out[1] = rho * s1
        task_out[2] = self.d1 + a2 * s2 + a3 * s3 + d5 * s4
        task_out[3] = p4
        task_out[4] = q5 - q1
        jac_out[0, 0] = -rho * s1
        jac_out[1, 0] = rho * c1
        r2, r3, r4 = -a2 * s2, -a3 * s3, -d5 * s4
        jac_out[0, 1], jac_out[0, 2], jac_out[0, 3] = r2 * c1, r3 * c1, r4 * c1
        jac_out[1, 1], jac_out[1, 2], jac_out[1, 3] = r2 * s1, r3 * s1, r4 * s1
        jac_out[2, 1], jac_out[2, 2], jac_out[2, 3] = a2 * c2, a3 * c3, d5 * c4
        return abs(rho * a2 * a3 * (s2 * c3 - c2 * s3))

    def tool_position_into(self, q: FloatArray, out: FloatArray) -> None:
        """Per cycle, real-time: the tool tip position (3,) into ``out`` (the estimate stage)."""
        q1, p2, p3, p4, _ = q.tolist()
        a2, a3, d5 = self.a2, self.a3, self.d5
        rho = a2 * math.cos(p2) + a3 * math.cos(p3) + d5 * math.cos(p4)
        out[0] = rho * math.cos(q1)
        out[1] = rho * math.sin(q1)
        out[2] = self.d1 + a2 * math.sin(p2) + a3 * math.sin(p3) + d5 * math.sin(p4)

    @staticmethod
    def new_jacobian_buffer() -> FloatArray:
        """A (5, 5) buffer for :meth:`evaluate_into` with the constant entries set."""
        jac = np.zeros((5, 5))
        jac[3, 3] = 1.0
        jac[4, 0], jac[4, 4] = -1.0, 1.0
        return jac

    def sensor_pose_into(
        self, q: FloatArray, position_out: FloatArray, rotation_out: FloatArray
    ) -> None:
        """Per cycle, real-time: the sensor centre (3,) and ``R_base_sensor`` (3, 3) into buffers.

        The force pipeline uses ``rotation_out @ f_sensor`` to express a sensor-frame force in the
        base frame.
        """
        q1, p2, p3, p4, q5 = q.tolist()
        c1, s1 = math.cos(q1), math.sin(q1)
        c4, s4 = math.cos(p4), math.sin(p4)
        c5, s5 = math.cos(q5), math.sin(q5)
        d5 = self.d5_sensor
        rho = self.a2 * math.cos(p2) + self.a3 * math.cos(p3) + d5 * c4
        position_out[0] = rho * c1
        position_out[1] = rho * s1
        position_out[2] = self.d1 + self.a2 * math.sin(p2) + self.a3 * math.sin(p3) + d5 * s4
        # x4 = -s4 radial + c4 up, y4 = normal, z4 = c4 radial + s4 up (see flange_rotation)
        x5 = (-c5 * s4 * c1 + s5 * s1, -c5 * s4 * s1 - s5 * c1, c5 * c4)
        y5 = (s5 * s4 * c1 + c5 * s1, s5 * s4 * s1 - c5 * c1, -s5 * c4)
        cy, sy = self._mount_cos, self._mount_sin
        for row in range(3):
            rotation_out[row, 0] = cy * x5[row] + sy * y5[row]
            rotation_out[row, 1] = -sy * x5[row] + cy * y5[row]
        rotation_out[0, 2], rotation_out[1, 2], rotation_out[2, 2] = c4 * c1, c4 * s1, s4
