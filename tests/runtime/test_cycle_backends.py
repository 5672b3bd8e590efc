"""The paper flat experiment through the daemon's data path over each in-process backend."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from tests.offline import CAN_VIRTUAL_BUS
from tests.paper_checks import assert_paper_flat_run

from irb6_hil.composition import load_config
from irb6_hil.runtime.cycle_factory import offline_cycle
from irb6_hil.runtime.offline import run_task

BACKENDS = {
    "sim-daq": ["drivers.force_sensor=sim-daq", "drivers.actuator=sim-daq"],
    "jr3-mock + sim-daq": ["drivers.force_sensor=jr3-mock", "drivers.actuator=sim-daq"],
    "can (virtual bus, in-process peer)": list(CAN_VIRTUAL_BUS),
}


def run_paper_flat(config_dir: Path, tmp_path: Path, overrides: list[str]) -> dict[str, Any]:
    """Run the paper's flat task through DataPathCycle as fast as possible; the final status."""
    config = load_config(
        config_dir / "paper-flat.yaml",
        [*overrides, f"record.directory={tmp_path}", "safety.joint_limit_margin_rad=0.0"],
    )
    return run_task(*offline_cycle(config))


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_paper_flat_over_backend(config_dir: Path, tmp_path: Path, backend: str) -> None:
    """The task completes with no trip and meets the paper's numbers over this backend."""
    snapshot = run_paper_flat(config_dir, tmp_path, BACKENDS[backend])
    assert_paper_flat_run(snapshot)
    assert snapshot["recorder"]["cycles_lost"] == 0
