"""Three per-axis model reference adaptive impedance controllers, vectorised over x, y, z.

Per axis the controller runs, each cycle (paper section 3, signs per DESIGN.md):

* force conditioning: low-pass of the measured force, filtered derivative for e';
* contact detection with hysteresis on the force-controlled axes; at first contact the path
  position is frozen as f(0), the reference model starts from em(0) = e(0), em'(0) = 0 (eq 11);
* the adaptation laws (12)-(15) with trapezoid integrals, projection bounds and anti-windup;
* the basic loop (eq 9): xR = f + kp e + kd e';
* the impedance filter (eq 3), discretised exactly (zero-order hold).

The filter runs in path-relative form, d = xC - xP: M d'' + B d' + K (d - (xR - xP)) = E. With the
path frozen (in contact) this is eq (3) itself; in free space xR = xP and d stays zero, so the tool
follows the path without the lag B/K that eq (3) alone would add to a moving reference.

Axes without a force setpoint stay in compliant motion: fR = 0, xR = path, and the filter yields
to whatever force acts (eq 3 with E = -F).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from irb6_hil.control.config import ControllerConfig
from irb6_hil.control.contact import ContactDetector
from irb6_hil.control.discretise import impedance_matrices, reference_model_matrix, zoh
from irb6_hil.control.gains import AdaptiveGains, resolve_gains
from irb6_hil.errors import ControlInputError
from irb6_hil.sensing.filters import FilteredDerivative, LowPass

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def _zeros() -> FloatArray:
    return np.zeros(3)


@dataclass(slots=True)
class ControlSetpoint:
    """What the task asks of the controller this cycle (base frame, SI)."""

    path_position: FloatArray = field(default_factory=_zeros)  # xP, free-space path f(0)(t)
    path_velocity: FloatArray = field(default_factory=_zeros)  # xP'
    force_axes: BoolArray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    force_setpoint: FloatArray = field(default_factory=_zeros)  # fR on the force axes


@dataclass(slots=True)
class ControlOutput:
    """Everything the controller computed this cycle; reused between cycles (no allocation)."""

    xc: FloatArray = field(default_factory=_zeros)  # commanded position xC
    xc_dot: FloatArray = field(default_factory=_zeros)  # its velocity xC'
    xr: FloatArray = field(default_factory=_zeros)  # reference position xR (eq 9)
    force: FloatArray = field(default_factory=_zeros)  # filtered force
    e: FloatArray = field(default_factory=_zeros)  # force error fR - F (eq 5)
    e_dot: FloatArray = field(default_factory=_zeros)
    em: FloatArray = field(default_factory=_zeros)  # reference model output (eq 11)
    em_dot: FloatArray = field(default_factory=_zeros)
    q: FloatArray = field(default_factory=_zeros)  # eq (15)
    f: FloatArray = field(default_factory=_zeros)  # adaptive f(t)
    kp: FloatArray = field(default_factory=_zeros)
    kd: FloatArray = field(default_factory=_zeros)
    contact: BoolArray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    engaged: BoolArray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    at_bound: BoolArray = field(default_factory=lambda: np.zeros(3, dtype=bool))


class _Discretisation:
    """Per-axis filter and reference-model matrices for a given step, flattened for speed."""

    def __init__(self, config: ControllerConfig, dt_s: float) -> None:
        imp = config.impedance
        ad = np.zeros((3, 2, 2))
        bd = np.zeros((3, 2, 2))
        for axis in range(3):
            a, b = impedance_matrices(
                imp.mass_n_s2_per_m[axis],
                imp.damping_n_s_per_m[axis],
                imp.stiffness_n_per_m[axis],
            )
            ad[axis], bd[axis] = zoh(a, b, dt_s)
        self.a00, self.a01 = ad[:, 0, 0].copy(), ad[:, 0, 1].copy()
        self.a10, self.a11 = ad[:, 1, 0].copy(), ad[:, 1, 1].copy()
        self.b00, self.b01 = bd[:, 0, 0].copy(), bd[:, 0, 1].copy()
        self.b10, self.b11 = bd[:, 1, 0].copy(), bd[:, 1, 1].copy()
        ref = config.reference_model
        am, _ = zoh(reference_model_matrix(ref.zeta, ref.omega_rad_per_s), np.zeros((2, 1)), dt_s)
        self.m00, self.m01, self.m10, self.m11 = am[0, 0], am[0, 1], am[1, 0], am[1, 1]


class AdaptiveImpedanceController:
    """The controller of the paper for x, y and z at once. ``update`` is the per-cycle call."""

    def __init__(self, config: ControllerConfig, dt_s: float) -> None:
        self.config = config
        self.dt_s = dt_s
        self.gains: AdaptiveGains = resolve_gains(config)
        bounds = config.adaptation.bounds
        self._f_offset = bounds.f_offset_m
        self._kp_lo, self._kp_hi = bounds.kp_min_m_per_n, bounds.kp_max_m_per_n
        self._kd_lo, self._kd_hi = bounds.kd_min_m_s_per_n, bounds.kd_max_m_s_per_n
        self._kp0 = min(max(0.0, self._kp_lo), self._kp_hi)
        self._kd0 = min(max(0.0, self._kd_lo), self._kd_hi)
        self._discretisations: dict[int, _Discretisation] = {1: _Discretisation(config, dt_s)}
        filt = config.force_filter
        self._lowpass = LowPass(filt.cutoff_hz, dt_s, 3)
        self._derivative = FilteredDerivative(filt.derivative_cutoff_hz, dt_s, 3)
        self._contact = ContactDetector(config.contact)
        self.out = ControlOutput()
        self._d = np.zeros(3)  # filter state: xC - xP
        self._d_dot = np.zeros(3)
        self._frozen_path = np.zeros(3)  # f(0) of each engaged axis
        self._int_q = np.zeros(3)  # trapezoid integrals of q, q e, q e'
        self._int_qe = np.zeros(3)
        self._int_qed = np.zeros(3)
        self._prev_q = np.zeros(3)
        self._prev_qe = np.zeros(3)
        self._prev_qed = np.zeros(3)
        self.reset()

    def reset(self, position: FloatArray | None = None) -> None:
        """Return to free space at ``position`` (or the origin): nothing engaged, no adaptation."""
        self._d[:] = 0.0
        self._d_dot[:] = 0.0
        out = self.out
        for array in (out.e, out.e_dot, out.em, out.em_dot, out.q, out.xc_dot, out.force):
            array[:] = 0.0
        start = np.zeros(3) if position is None else position
        out.xc[:] = start
        out.xr[:] = start
        out.f[:] = start
        out.kp[:] = self._kp0
        out.kd[:] = self._kd0
        out.engaged[:] = False
        out.contact[:] = False
        out.at_bound[:] = False
        self._contact.reset()
        self._lowpass._primed = False
        self._derivative._primed = False

    def _discretisation(self, dt_s: float) -> _Discretisation:
        """Matrices for a step of a whole number of nominal periods (skipped slots)."""
        periods = max(1, round(dt_s / self.dt_s))
        cached = self._discretisations.get(periods)
        if cached is None:
            cached = _Discretisation(self.config, periods * self.dt_s)
            self._discretisations[periods] = cached
        return cached

    def update(
        self,
        force: FloatArray,
        setpoint: ControlSetpoint,
        dt_s: float,
        adapt: bool = True,
    ) -> ControlOutput:
        """One control cycle. Real-time: fixed-size array arithmetic only.

        ``force`` is the measured force (x, y, z) the tool exerts on the environment, base frame.
        ``adapt`` False freezes the adaptive parameters (anti-windup, or outside a force phase).
        Raises ControlInputError on a non-finite input, before any state changes.
        """
        if not (np.isfinite(force).all() and np.isfinite(setpoint.path_position).all()):
            raise ControlInputError(f"non-finite controller input: force={force.tolist()}")
        if not (np.isfinite(setpoint.path_velocity).all() and np.isfinite(dt_s) and dt_s > 0.0):
            raise ControlInputError("non-finite path velocity or period")
        disc = self._discretisation(dt_s)
        out = self.out
        filtered = self._lowpass.update(force)
        force_rate = self._derivative.update(filtered)
        out.force[:] = filtered

        force_axes = setpoint.force_axes
        contact = self._contact.update(filtered, force_axes)
        out.contact[:] = contact
        newly_engaged = force_axes & contact & ~out.engaged
        out.engaged &= force_axes  # a task that releases force mode disengages the axis
        out.engaged |= newly_engaged
        engaged = out.engaged

        # Force error (eq 5); axes that are not engaged track zero force (compliant motion).
        reference_force = np.where(engaged, setpoint.force_setpoint, 0.0)
        np.subtract(reference_force, filtered, out=out.e)
        np.negative(force_rate, out=out.e_dot)

        if newly_engaged.any():
            self._engage(newly_engaged, setpoint)
        self._step_reference_model(disc, engaged, newly_engaged)
        self._adapt(engaged, adapt, dt_s)

        path = np.where(engaged, self._frozen_path, setpoint.path_position)
        path_velocity = np.where(engaged, 0.0, setpoint.path_velocity)
        # Basic loop (eq 9) on engaged axes; elsewhere the reference is the path itself.
        basic = out.f + out.kp * out.e + out.kd * out.e_dot
        np.copyto(out.xr, np.where(engaged, basic, path))
        self._step_filter(disc, out.e, out.xr - path)
        np.add(path, self._d, out=out.xc)
        np.add(path_velocity, self._d_dot, out=out.xc_dot)
        return out

    def _engage(self, axes: BoolArray, setpoint: ControlSetpoint) -> None:
        """First contact on ``axes``: freeze f(0), start the reference model and the integrals."""
        out = self.out
        self._frozen_path[axes] = setpoint.path_position[axes]
        out.f[axes] = setpoint.path_position[axes]
        out.kp[axes] = self._kp0
        out.kd[axes] = self._kd0
        out.em[axes] = out.e[axes]
        out.em_dot[axes] = 0.0
        for integral in (self._int_q, self._int_qe, self._int_qed):
            integral[axes] = 0.0
        for previous in (self._prev_q, self._prev_qe, self._prev_qed):
            previous[axes] = 0.0

    def _step_reference_model(
        self, disc: _Discretisation, engaged: BoolArray, newly_engaged: BoolArray
    ) -> None:
        """Propagate em, em' one period (eq 11); an axis engaged this cycle keeps em(0) = e(0)."""
        out = self.out
        em = disc.m00 * out.em + disc.m01 * out.em_dot
        em_dot = disc.m10 * out.em + disc.m11 * out.em_dot
        advance = engaged & ~newly_engaged
        np.copyto(out.em, np.where(advance, em, np.where(engaged, out.em, 0.0)))
        np.copyto(out.em_dot, np.where(advance, em_dot, 0.0))

    def _adapt(self, engaged: BoolArray, adapt: bool, dt_s: float) -> None:
        """The adaptation laws (12)-(15) with trapezoid integrals and projection bounds."""
        out = self.out
        gains = self.gains
        q = gains.wp * (out.e - out.em) + (out.e_dot - out.em_dot)
        np.copyto(out.q, np.where(engaged, q, 0.0))
        active = engaged if adapt else np.zeros(3, dtype=bool)
        if not active.any():
            out.at_bound[:] = False
            return
        qe = out.q * out.e
        qed = out.q * out.e_dot
        half = 0.5 * dt_s
        int_q = np.where(active, self._int_q + half * (out.q + self._prev_q), self._int_q)
        int_qe = np.where(active, self._int_qe + half * (qe + self._prev_qe), self._int_qe)
        int_qed = np.where(active, self._int_qed + half * (qed + self._prev_qed), self._int_qed)

        # Projection: the integral states are held inside the bounds so that they never wind up.
        sign = gains.f_sign
        f0 = self._frozen_path
        f_int_lo, f_int_hi = -self._f_offset, self._f_offset
        with np.errstate(divide="ignore", invalid="ignore"):
            int_q = np.where(
                gains.a1 > 0.0, np.clip(int_q, f_int_lo / gains.a1, f_int_hi / gains.a1), 0.0
            )
            int_qe = np.where(
                gains.b1 > 0.0,
                np.clip(int_qe, (self._kp_lo - self._kp0) / gains.b1, (self._kp_hi - self._kp0) / gains.b1),
                0.0,
            )
            int_qed = np.where(
                gains.c1 > 0.0,
                np.clip(int_qed, (self._kd_lo - self._kd0) / gains.c1, (self._kd_hi - self._kd0) / gains.c1),
                0.0,
            )
        f_raw = f0 + sign * (gains.a1 * int_q + gains.a2 * out.q)
        kp_raw = self._kp0 + gains.b1 * int_qe + gains.b2 * qe
        kd_raw = self._kd0 + gains.c1 * int_qed + gains.c2 * qed
        f = np.clip(f_raw, f0 - self._f_offset, f0 + self._f_offset)
        kp = np.clip(kp_raw, self._kp_lo, self._kp_hi)
        kd = np.clip(kd_raw, self._kd_lo, self._kd_hi)
        out.at_bound[:] = active & ((f != f_raw) | (kp != kp_raw) | (kd != kd_raw))

        np.copyto(self._int_q, int_q)
        np.copyto(self._int_qe, int_qe)
        np.copyto(self._int_qed, int_qed)
        np.copyto(self._prev_q, np.where(active, out.q, self._prev_q))
        np.copyto(self._prev_qe, np.where(active, qe, self._prev_qe))
        np.copyto(self._prev_qed, np.where(active, qed, self._prev_qed))
        np.copyto(out.f, np.where(active, f, out.f))
        np.copyto(out.kp, np.where(active, kp, out.kp))
        np.copyto(out.kd, np.where(active, kd, out.kd))

    def _step_filter(self, disc: _Discretisation, force_error: FloatArray, u: FloatArray) -> None:
        """Impedance filter (eq 3), exact ZOH: inputs E and xR - xP, state d = xC - xP."""
        d, d_dot = self._d, self._d_dot
        new_d = disc.a00 * d + disc.a01 * d_dot + disc.b00 * force_error + disc.b01 * u
        new_d_dot = disc.a10 * d + disc.a11 * d_dot + disc.b10 * force_error + disc.b11 * u
        self._d = new_d
        self._d_dot = new_d_dot
