"""Joints <-> motors: gear ratios, the ball screws of axes 2 and 3, the wrist coupling, encoders.

Per axis an *actuator displacement* ``u`` (rad of the gear input before the ratio): the joint angle
relative to the reference pose for axes 1, 4, 5, and the screw's rotation ``2 pi (s(phi) - s_ref) /
pitch`` for axes 2 and 3, where the screw length follows the law of cosines
``s^2 = d^2 + r^2 - 2 d r cos(psi)``, ``psi = psi_offset + direction (phi - joint_zero)``. So the
joint-to-screw ratio ``ds/dpsi = d r sin(psi) / s`` varies with the angle (about 97..140 mm/rad over
the IRb 6 axis-2 range, 92..140 over the full 133..333 mm stroke). The wrist coupling ``C`` maps
motor to joint on axes 4 and 5: ``u[3:5] = C (m[3:5] / G[3:5])``. Motor angle ``m = G * w`` with
``w`` the actuator displacement after the coupling; motor angle 0 (encoder 0) is the reference pose.

Vectorised methods take ``(..., 5)``; ``*_into`` methods are the per-cycle path.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from irb6_hil.robot.config import BallScrewConfig, RobotConfig

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

SCREW_AXES = (1, 2)  # zero-based indices of the ball-screw axes (robot axes 2 and 3)


class BallScrew:
    """The law-of-cosines screw of one axis, in SI units."""

    def __init__(self, config: BallScrewConfig) -> None:
        self.d = config.pivot_distance_m
        self.r = config.lever_m
        self.psi_offset = math.radians(config.psi_offset_deg)
        self.joint_zero = math.radians(config.joint_zero_deg)
        self.direction = float(config.direction)
        self.pitch = config.pitch_m
        self.turns_per_m = 2.0 * math.pi / config.pitch_m  # screw rad per m of length

    def psi(self, phi: FloatArray | float) -> FloatArray:
        """Lever angle at the joint for the joint angle ``phi`` (from the horizontal)."""
        result: FloatArray = self.psi_offset + self.direction * (np.asarray(phi) - self.joint_zero)
        return result

    def length(self, phi: FloatArray | float) -> FloatArray:
        """Screw length ``s`` (m)."""
        d, r = self.d, self.r
        result: FloatArray = np.sqrt(d * d + r * r - 2.0 * d * r * np.cos(self.psi(phi)))
        return result

    def length_per_psi(self, phi: FloatArray | float) -> FloatArray:
        """``ds/dpsi = d r sin(psi) / s`` (m/rad): the moment arm of the screw about the joint."""
        result: FloatArray = self.d * self.r * np.sin(self.psi(phi)) / self.length(phi)
        return result

    def angle(self, length: FloatArray) -> FloatArray:
        """Inverse of :meth:`length` on the branch ``0 < psi < pi`` (the config keeps it there)."""
        d, r = self.d, self.r
        cos_psi = np.clip((d * d + r * r - np.asarray(length) ** 2) / (2.0 * d * r), -1.0, 1.0)
        result: FloatArray = (
            self.joint_zero + (np.arccos(cos_psi) - self.psi_offset) / self.direction
        )
        return result

    def length_scalar(self, phi: float) -> tuple[float, float]:
        """Per cycle: ``(s, ds/dphi)`` for one angle."""
        psi = self.psi_offset + self.direction * (phi - self.joint_zero)
        dr = self.d * self.r
        s = math.sqrt(self.d * self.d + self.r * self.r - 2.0 * dr * math.cos(psi))
        return s, self.direction * dr * math.sin(psi) / s


class MotorMap:
    """Joint angles <-> motor angles and encoder counts, and the local Jacobian of that map."""

    def __init__(self, robot: RobotConfig) -> None:
        motors = robot.motors
        self.gear = np.array(motors.gear_ratio, dtype=float)
        self.coupling = np.array(motors.wrist_coupling, dtype=float)
        self.coupling_inv = np.linalg.inv(self.coupling)
        self.screws = (BallScrew(robot.screw_axis2), BallScrew(robot.screw_axis3))
        self.reference = np.radians(np.array(robot.reference_pose_deg, dtype=float))
        self.screw_ref = tuple(
            float(screw.length(self.reference[axis]))
            for screw, axis in zip(self.screws, SCREW_AXES, strict=True)
        )
        self.counts_per_rev = motors.encoder_counts_per_rev
        self.rad_per_count = 2.0 * math.pi / motors.encoder_counts_per_rev
        self._wrist_jac = self.gear[3:5, None] * self.coupling_inv  # constant block of dm/dq
        # plain floats for the per-cycle path
        self._gear_t = tuple(float(g) for g in self.gear)
        self._coupling_t = tuple(tuple(float(c) for c in row) for row in motors.wrist_coupling)
        self._reference_t = tuple(float(r) for r in self.reference)

    # ---- vectorised ---------------------------------------------------------------------------

    def joints_to_motors(self, q: FloatArray) -> FloatArray:
        """Motor angles (..., 5) in rad for joint angles (..., 5)."""
        q = np.asarray(q, dtype=float)
        u = q - self.reference
        for screw, axis, s_ref in zip(self.screws, SCREW_AXES, self.screw_ref, strict=True):
            u[..., axis] = screw.turns_per_m * (screw.length(q[..., axis]) - s_ref)
        u[..., 3:5] = u[..., 3:5] @ self.coupling_inv.T
        result: FloatArray = self.gear * u
        return result

    def motors_to_joints(self, m: FloatArray) -> FloatArray:
        """Joint angles (..., 5) for motor angles (..., 5), the inverse of ``joints_to_motors``."""
        w = np.asarray(m, dtype=float) / self.gear
        w[..., 3:5] = w[..., 3:5] @ self.coupling.T
        q: FloatArray = w + self.reference
        for screw, axis, s_ref in zip(self.screws, SCREW_AXES, self.screw_ref, strict=True):
            q[..., axis] = screw.angle(s_ref + w[..., axis] / screw.turns_per_m)
        return q

    def jacobian(self, q: FloatArray) -> FloatArray:
        """``dm/dq`` (..., 5, 5): diagonal but for the wrist block."""
        q = np.asarray(q, dtype=float)
        jac = np.zeros((*q.shape[:-1], 5, 5))
        jac[..., 0, 0] = self.gear[0]
        for screw, axis in zip(self.screws, SCREW_AXES, strict=True):
            rate = screw.direction * screw.length_per_psi(q[..., axis])
            jac[..., axis, axis] = self.gear[axis] * screw.turns_per_m * rate
        jac[..., 3:5, 3:5] = self._wrist_jac
        return jac

    def joint_to_motor_velocity(self, q: FloatArray, qdot: FloatArray) -> FloatArray:
        """Motor velocities (..., 5) for joint velocities ``qdot`` at joint angles ``q``."""
        result: FloatArray = np.einsum("...ij,...j->...i", self.jacobian(q), qdot)
        return result

    def motor_to_joint_velocity(self, q: FloatArray, mdot: FloatArray) -> FloatArray:
        """Joint velocities (..., 5) for motor velocities at joint angles ``q``."""
        rhs = np.asarray(mdot, dtype=np.float64)[..., None]
        solved = np.linalg.solve(self.jacobian(q), rhs)
        return np.asarray(solved[..., 0], dtype=np.float64)

    def motors_to_counts(self, m: FloatArray) -> IntArray:
        """Encoder counts (int64, rounded to the nearest count) for motor angles."""
        return np.rint(np.asarray(m) / self.rad_per_count).astype(np.int64)

    def counts_to_joints(self, counts: npt.ArrayLike) -> FloatArray:
        """Joint angles for encoder counts (vectorised)."""
        return self.motors_to_joints(np.asarray(counts, dtype=float) * self.rad_per_count)

    # ---- per cycle ----------------------------------------------------------------------------

    def new_jacobian_buffer(self) -> FloatArray:
        """A (5, 5) buffer for :meth:`jacobian_into` with the constant entries set."""
        jac = np.zeros((5, 5))
        jac[0, 0] = self.gear[0]
        jac[3:5, 3:5] = self._wrist_jac
        return jac

    def jacobian_into(self, q: FloatArray, out: FloatArray) -> None:
        """Per cycle, real-time: the angle-dependent (screw) entries of ``dm/dq`` into ``out``."""
        for screw, axis in zip(self.screws, SCREW_AXES, strict=True):
            rate = screw.length_scalar(float(q[axis]))[1]
            out[axis, axis] = self._gear_t[axis] * screw.turns_per_m * rate

    def counts_to_joints_into(self, counts: IntArray, out: FloatArray) -> None:
        """Per cycle, real-time: joint angles for encoder counts into ``out`` (5,)."""
        k = self.rad_per_count
        self._joints_into([c * k for c in counts.tolist()], out)

    def motors_to_joints_into(self, m: FloatArray, out: FloatArray) -> None:
        """Per cycle, real-time: joint angles for motor angles (rad) into ``out`` (5,)."""
        self._joints_into(m.tolist(), out)

    def motor_to_joint_velocity_into(
        self, q: FloatArray, mdot: FloatArray, out: FloatArray
    ) -> None:
        """Per cycle, real-time: joint velocities for motor velocities at ``q`` into ``out``."""
        g = self._gear_t
        m1, m2, m3, m4, m5 = mdot.tolist()
        (c44, c45), (c54, c55) = self._coupling_t
        out[0] = m1 / g[0]
        w4, w5 = m4 / g[3], m5 / g[4]
        out[3] = c44 * w4 + c45 * w5
        out[4] = c54 * w4 + c55 * w5
        for screw, axis, rate in zip(self.screws, SCREW_AXES, (m2, m3), strict=True):
            ds_dphi = screw.length_scalar(float(q[axis]))[1]
            out[axis] = rate / (g[axis] * screw.turns_per_m * ds_dphi)

    def _joints_into(self, motor_rad: list[float], out: FloatArray) -> None:
        w = [m / g for m, g in zip(motor_rad, self._gear_t, strict=True)]
        (c44, c45), (c54, c55) = self._coupling_t
        ref = self._reference_t
        out[0] = w[0] + ref[0]
        out[3] = c44 * w[3] + c45 * w[4] + ref[3]
        out[4] = c54 * w[3] + c55 * w[4] + ref[4]
        for screw, axis, s_ref in zip(self.screws, SCREW_AXES, self.screw_ref, strict=True):
            length = s_ref + w[axis] / screw.turns_per_m
            cos_psi = (screw.d**2 + screw.r**2 - length * length) / (2.0 * screw.d * screw.r)
            psi = math.acos(min(1.0, max(-1.0, cos_psi)))
            out[axis] = screw.joint_zero + (psi - screw.psi_offset) / screw.direction
