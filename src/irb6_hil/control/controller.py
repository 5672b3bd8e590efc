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

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from irb6_hil.control.adaptation import KD, KP, Adaptation, F
from irb6_hil.control.config import ControllerConfig
from irb6_hil.control.contact import ContactDetector
from irb6_hil.control.gains import AdaptiveGains, resolve_gains
from irb6_hil.control.impedance import ImpedanceFilter
from irb6_hil.control.reference_model import ReferenceModel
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
    """Everything the controller computed this cycle.

    The arrays are views of the controller's own state and are overwritten every cycle: copy what
    must outlive the cycle.
    """

    xc: FloatArray  # commanded position xC
    xc_dot: FloatArray  # its velocity xC'
    xr: FloatArray  # reference position xR (eq 9)
    force: FloatArray  # filtered force
    e: FloatArray  # force error fR - F (eq 5)
    e_dot: FloatArray
    em: FloatArray  # reference model output (eq 11)
    em_dot: FloatArray
    q: FloatArray  # eq (15)
    f: FloatArray  # adaptive f(t)
    kp: FloatArray
    kd: FloatArray
    contact: BoolArray  # force above the contact threshold (hysteresis)
    engaged: BoolArray  # in force control since first contact
    at_bound: BoolArray  # an adaptive parameter is held at a projection bound
    f_at_bound: BoolArray  # f itself is held at its bound: the setpoint force is out of reach


def _all_finite(values: FloatArray) -> bool:
    """Cheaper than np.isfinite(...).all() for three elements."""
    return all(map(math.isfinite, values.tolist()))


class AdaptiveImpedanceController:
    """The controller of the paper for x, y and z at once. ``update`` is the per-cycle call."""

    def __init__(self, config: ControllerConfig, dt_s: float) -> None:
        self.config = config
        self.dt_s = dt_s
        self.gains: AdaptiveGains = resolve_gains(config)
        self._wp = self.gains.wp
        filt = config.force_filter
        self._lowpass = LowPass(filt.cutoff_hz, dt_s, 3)
        self._derivative = FilteredDerivative(filt.derivative_cutoff_hz, dt_s, 3)
        self._contact = ContactDetector(config.contact)
        self._filter = ImpedanceFilter(config.impedance, dt_s)
        self._reference = ReferenceModel(config.reference_model, dt_s)
        self._adaptation = Adaptation(self.gains, config.adaptation.bounds)
        self._periods = 1
        self._frozen_path = np.zeros(3)  # f(0) of each engaged axis
        self._engaged_mask = np.zeros(3)  # engaged as 1.0 / 0.0, for masking by multiplication
        adaptation = self._adaptation
        self.out = ControlOutput(
            xc=np.zeros(3),
            xc_dot=np.zeros(3),
            xr=np.zeros(3),
            force=self._lowpass.value,
            e=adaptation.signals[1],
            e_dot=adaptation.signals[2],
            em=np.zeros(3),
            em_dot=np.zeros(3),
            q=np.zeros(3),
            f=adaptation.params[F],
            kp=adaptation.params[KP],
            kd=adaptation.params[KD],
            contact=np.zeros(3, dtype=bool),
            engaged=np.zeros(3, dtype=bool),
            at_bound=adaptation.at_bound,
            f_at_bound=adaptation.f_at_bound,
        )
        self.reset()

    def reset(self, position: FloatArray | None = None) -> None:
        """Return to free space at ``position`` (or the origin): nothing engaged, no adaptation."""
        start = np.zeros(3) if position is None else np.asarray(position, dtype=np.float64)
        out = self.out
        self._filter.reset()
        self._reference.state[:] = 0.0
        self._adaptation.engage(np.ones(3, dtype=bool), start)
        self._contact.reset()
        self._lowpass.unprime()
        self._derivative.unprime()
        for array in (out.e, out.e_dot, out.em, out.em_dot, out.q, out.xc_dot):
            array[:] = 0.0
        out.xc[:] = start
        out.xr[:] = start
        out.engaged[:] = False
        out.contact[:] = False
        self._engaged_mask[:] = 0.0
        self._frozen_path[:] = start

    def _select_step(self, dt_s: float) -> None:
        """Exact discretisation for a step of a whole number of nominal periods (skipped slots)."""
        periods = max(1, round(dt_s / self.dt_s))
        if periods != self._periods:
            self._periods = periods
            self._filter.select_step(periods)
            self._reference.select_step(periods)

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
        if not (_all_finite(force) and _all_finite(setpoint.path_position)):
            raise ControlInputError(f"non-finite controller input: force={force.tolist()}")
        if not (_all_finite(setpoint.path_velocity) and math.isfinite(dt_s) and dt_s > 0.0):
            raise ControlInputError("non-finite path velocity or period")
        self._select_step(dt_s)
        out = self.out
        filtered = self._lowpass.update(force)
        rate = self._derivative.update(filtered)

        force_axes = setpoint.force_axes
        contact = self._contact.update(filtered, force_axes)
        out.contact[:] = contact
        engaged = out.engaged
        newly_engaged = force_axes & contact & ~engaged
        released = engaged & ~force_axes
        if True in released.tolist():
            self._release(released, setpoint)
        engaged &= force_axes  # a task that releases force mode disengages the axis
        engaged |= newly_engaged
        mask = self._engaged_mask
        mask[:] = engaged

        # Force error (eq 5); axes that are not engaged track zero force (compliant motion).
        np.subtract(setpoint.force_setpoint * mask, filtered, out=out.e)
        np.negative(rate, out=out.e_dot)

        reference = self._reference.step()
        if True in newly_engaged.tolist():
            self._engage(newly_engaged, setpoint)
        np.multiply(reference[0], mask, out=out.em)
        np.multiply(reference[1], mask, out=out.em_dot)
        # q = wp (e - em) + (e' - em'), eq (15); zero where not engaged.
        q = self._wp * (out.e - out.em) + (out.e_dot - out.em_dot)
        np.multiply(q, mask, out=out.q)
        if adapt and True in engaged.tolist():
            self._adaptation.step(out.q, engaged, dt_s)
        else:
            out.at_bound[:] = False
            out.f_at_bound[:] = False

        # On engaged axes the path is frozen at f(0); elsewhere it is the task's path.
        free = 1.0 - mask
        path = setpoint.path_position * free + self._frozen_path * mask
        # Basic loop (eq 9) on engaged axes; elsewhere the reference is the path itself.
        basic = out.f + out.kp * out.e + out.kd * out.e_dot
        np.add(path, (basic - path) * mask, out=out.xr)
        state = self._filter.step(out.e, out.xr - path)
        np.add(path, state[0], out=out.xc)
        np.add(setpoint.path_velocity * free, state[1], out=out.xc_dot)
        return out

    def _release(self, axes: BoolArray, setpoint: ControlSetpoint) -> None:
        """Force control ends on ``axes``: re-base the filter on the new path, xC continuous."""
        state = self._filter.state
        state[0, axes] = self.out.xc[axes] - setpoint.path_position[axes]
        state[1, axes] = self.out.xc_dot[axes] - setpoint.path_velocity[axes]

    def _engage(self, axes: BoolArray, setpoint: ControlSetpoint) -> None:
        """First contact on ``axes``: freeze f(0), start the reference model and the integrals."""
        self._frozen_path[axes] = setpoint.path_position[axes]
        self._adaptation.engage(axes, setpoint.path_position)
        self._reference.start(axes, self.out.e)
