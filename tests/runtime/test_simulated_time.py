"""On a simulated plant the controller's time step is the plant's, not the loop's wake-up jitter.

The sim-daq world moves one period per cycle (and the CAN peer one period per SYNC), so a loop
that wakes late on a busy host must not let the reference run ahead of the plant: the same task
gives the same bits however late each cycle woke.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from irb6_hil.composition import load_config
from irb6_hil.drivers.registry import DriverContext, Drivers
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.cycle_api import SlotInfo

CYCLES = 1800  # 15 s at 120 Hz: approach, impact, the start of the slide


def _run(config: Any, periods_s: np.ndarray) -> tuple[list[float], dict[str, Any]]:
    cycle = DataPathCycle(config)
    cycle.open()
    forces: list[float] = []
    try:
        cycle.command("start", {})
        period_ns = round(cycle.period_s * 1e9)
        for index, period_s in enumerate(periods_s):
            deadline = index * period_ns
            cycle.step(SlotInfo(index, deadline, deadline, float(period_s), 0, False))
            forces.append(float(cycle.estimator.force_n[2]))
        return forces, cycle.snapshot()["metrics"]
    finally:
        cycle.close()


def test_late_wake_ups_change_nothing_on_a_simulated_plant(
    config_dir: Path, tmp_path: Path
) -> None:
    """sim-daq: measured periods of 1x to 3x the nominal one (seeded) give the same force trace,
    bit for bit, as periods that are exactly nominal."""
    config = load_config(config_dir / "sim.yaml", [f"record.directory={tmp_path}"])
    nominal = np.full(CYCLES, 1.0 / config.runtime.rate_hz)
    late = nominal * np.random.default_rng(7).uniform(1.0, 3.0, CYCLES)
    on_time, metrics = _run(config, nominal)
    jittered, _ = _run(config, late)
    assert min(on_time) < -10.0, "the task never reached the surface: nothing was compared"
    assert jittered == on_time
    assert metrics["task_phase"] != "approach"


def _drivers(config: Any) -> Drivers:
    return Drivers(force_sensor=None, actuator=None, context=DriverContext(config))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("actuator", "clock", "simulated"),
    [("can", "sync", True), ("socketcan", "sync", True), ("can", "monotonic", False)],
)
def test_which_drivers_run_on_simulated_time(
    config_dir: Path, actuator: str, clock: str, simulated: bool
) -> None:
    """CAN drives on SYNC-count time are a simulated plant (a peer in another process); on the
    monotonic clock, without a world in this process, they are real drives: the measured period
    stands."""
    config = load_config(
        config_dir / "sim.yaml",
        [f"drivers.actuator={actuator}", f"drivers.can.clock={clock}"],
        check_stability=False,
    )
    assert _drivers(config).simulated_time is simulated
