"""Property tests: finite in, finite and bounded out; non-finite in, the project's error."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from irb6_hil.composition import load_config
from irb6_hil.control.controller import AdaptiveImpedanceController, ControlSetpoint
from irb6_hil.errors import ControlInputError

CONFIG = Path(__file__).resolve().parents[2] / "config" / "paper-flat.yaml"
_config = load_config(CONFIG)
BOUNDS = _config.controller.adaptation.bounds
DT = 1.0 / 120.0

force_value = st.floats(min_value=-400.0, max_value=400.0, allow_nan=False)
force_sample = st.tuples(force_value, force_value, force_value)


def _controller() -> tuple[AdaptiveImpedanceController, ControlSetpoint]:
    controller = AdaptiveImpedanceController(_config.controller, DT)
    setpoint = ControlSetpoint()
    setpoint.force_axes[2] = True
    setpoint.force_setpoint[2] = -40.0
    setpoint.path_position[:] = (0.67, 0.0, 0.0)
    controller.reset(setpoint.path_position)
    return controller, setpoint


@given(st.lists(force_sample, min_size=1, max_size=200))
def test_outputs_finite_and_bounded(samples: list[tuple[float, float, float]]) -> None:
    """For any finite force sequence within the sensor range, outputs stay finite and bounded."""
    controller, setpoint = _controller()
    f0 = setpoint.path_position[2]
    for sample in samples:
        out = controller.update(np.array(sample), setpoint, DT)
        for name in ("xc", "xc_dot", "xr", "e", "e_dot", "em", "q", "f", "kp", "kd"):
            assert np.all(np.isfinite(getattr(out, name))), name
        assert BOUNDS.kp_min_m_per_n <= out.kp[2] <= BOUNDS.kp_max_m_per_n
        assert BOUNDS.kd_min_m_s_per_n <= out.kd[2] <= BOUNDS.kd_max_m_s_per_n
        assert abs(out.f[2] - f0) <= BOUNDS.f_offset_m + 1e-12


@given(
    st.lists(force_sample, min_size=0, max_size=20),
    st.sampled_from([math.nan, math.inf, -math.inf]),
    st.integers(min_value=0, max_value=2),
)
def test_non_finite_force_raises(
    prefix: list[tuple[float, float, float]], bad: float, axis: int
) -> None:
    """A non-finite force raises ControlInputError and leaves the state untouched."""
    controller, setpoint = _controller()
    for sample in prefix:
        controller.update(np.array(sample), setpoint, DT)
    before = controller.out.xc.copy()
    force = np.zeros(3)
    force[axis] = bad
    with pytest.raises(ControlInputError):
        controller.update(force, setpoint, DT)
    assert np.array_equal(controller.out.xc, before)


def test_non_finite_setpoint_raises() -> None:
    """A non-finite path position is refused too."""
    controller, setpoint = _controller()
    setpoint.path_position[1] = math.nan
    with pytest.raises(ControlInputError):
        controller.update(np.zeros(3), setpoint, DT)
