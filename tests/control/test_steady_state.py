"""Eqs (7) and (8): the steady-state force error of the basic loop without adaptation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from irb6_hil.composition import load_config
from irb6_hil.control.controller import AdaptiveImpedanceController, ControlSetpoint
from irb6_hil.control.impedance import ImpedanceFilter

DT = 1.0 / 120.0
KE = 1e5
XE = 0.0
FR = -40.0


def _steady_error(config_dir: Path, xr: float) -> tuple[float, float]:
    """Run the impedance filter against F = kE (x - xE) with ideal position control."""
    config = load_config(config_dir / "paper-flat.yaml")
    filt = ImpedanceFilter(config.controller.impedance, DT)
    x = np.zeros(3)
    error = np.zeros(3)
    for _ in range(20_000):
        force = KE * (x - XE)
        error = FR - force
        state = filt.step(error, np.full(3, xr))  # path xP = 0, so u = xR
        x = state[0].copy()  # ideal position control, one sample later
    k = config.controller.impedance.stiffness_n_per_m[2]
    predicted = k / (k + KE) * ((FR + KE * XE) - KE * xr)  # eq (7)
    return float(error[2]), predicted


@pytest.mark.parametrize("xr", [0.0, -0.001, 0.002])
def test_constant_reference_matches_eq7(config_dir: Path, xr: float) -> None:
    """With xR constant the steady-state error is k/(k+kE) ((fR + kE xE) - kE xR)."""
    measured, predicted = _steady_error(config_dir, xr)
    assert measured == pytest.approx(predicted, rel=1e-6, abs=1e-9)


def test_reference_from_eq8_gives_zero_error(config_dir: Path) -> None:
    """xR = fR / kE + xE (eq 8) gives zero steady-state error."""
    measured, predicted = _steady_error(config_dir, FR / KE + XE)
    assert abs(predicted) < 1e-12
    assert abs(measured) < 1e-9


def test_adaptation_off_keeps_reference_constant(config_dir: Path) -> None:
    """With every adaptation gain zero, xR stays at f(0) after contact: the loop of eq (7)."""
    zero = [f"controller.adaptation.paper.{g}=0.0" for g in ("a1", "a2", "b1", "b2", "c1", "c2")]
    config = load_config(config_dir / "paper-flat.yaml", zero, check_stability=False)
    controller = AdaptiveImpedanceController(config.controller, DT)
    setpoint = ControlSetpoint()
    setpoint.force_axes[2] = True
    setpoint.force_setpoint[2] = FR
    setpoint.path_position[2] = 0.0015
    controller.reset(setpoint.path_position)
    rng = np.random.default_rng(3)
    for _ in range(500):
        force = np.array([0.0, 0.0, -20.0]) + rng.normal(0.0, 1.0, 3)
        out = controller.update(force, setpoint, DT)
    assert out.engaged[2]
    assert out.xr[2] == pytest.approx(0.0015, abs=1e-15)
    assert out.kp[2] == 0.0 and out.kd[2] == 0.0
