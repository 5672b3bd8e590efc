"""The sign of the f(t) law: the paper's printed sign fails, the derived one converges."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from irb6_hil.composition import load_config
from irb6_hil.errors import StabilityError
from irb6_hil.sim.runner import experiment_metrics, run_experiment


def _run(config_dir: Path, sign: str) -> tuple[float, float, float]:
    config = load_config(
        config_dir / "paper-flat.yaml",
        [f"controller.adaptation.f_sign={sign}"],
        check_stability=False,
    )
    trace = run_experiment(config)
    metrics = experiment_metrics(config, trace)
    settle = trace.phase == "settle"
    final_error = abs(trace.force_n[settle, 2][-30:].mean() - config.task.force_setpoint_n)
    first_contact = int(np.flatnonzero(trace.engaged[:, 2])[0])
    f0 = trace.path_m[first_contact, 2]  # f(0): the path position frozen at contact
    f_travel = float(np.max(np.abs(trace.f_m[trace.engaged[:, 2], 2] - f0)))
    return metrics.settling_time_s, final_error, f_travel


def test_derived_sign_converges(config_dir: Path) -> None:
    """With df/dt = +a1 q the force settles at fR within the settle phase."""
    settling, final_error, _ = _run(config_dir, "derived")
    assert settling <= 2.0
    assert final_error < 0.5


def test_printed_sign_runs_away(config_dir: Path) -> None:
    """With the printed df/dt = -a1 q the force never settles at fR and f is driven to a bound."""
    settling, final_error, f_travel = _run(config_dir, "printed")
    assert math.isnan(settling)
    assert final_error > 10.0
    config = load_config(config_dir / "paper-flat.yaml")
    assert f_travel >= 0.99 * config.controller.adaptation.bounds.f_offset_m


def test_printed_sign_refused_by_stability_check(config_dir: Path) -> None:
    """The closed-loop check at load refuses the printed sign as unstable."""
    try:
        load_config(config_dir / "paper-flat.yaml", ["controller.adaptation.f_sign=printed"])
    except StabilityError as err:
        assert "closed loop unstable" in str(err)
    else:
        raise AssertionError("the printed sign was accepted")
