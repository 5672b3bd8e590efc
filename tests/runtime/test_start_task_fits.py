"""A task given at run time is held to the running safety limits, as a config file's task is."""

from __future__ import annotations

from pathlib import Path

import pytest

from irb6_hil.composition import load_config
from irb6_hil.errors import Irb6Error
from irb6_hil.runtime.cycle_factory import offline_cycle


def test_a_started_task_leaving_the_workspace_is_refused_and_nothing_moves(
    config_dir: Path, tmp_path: Path
) -> None:
    """`start` with a 1 m slide (beyond the paper cell's y = 0.3 m) is refused naming the key
    and the box; the supervisor stays IDLE and a fitting task still starts afterwards."""
    config = load_config(
        config_dir / "sim.yaml", ["record.enabled=false", f"record.directory={tmp_path}"]
    )
    too_long = config.task.model_copy(update={"slide_distance_m": 1.0})
    cycle, stepper = offline_cycle(config)
    cycle.open()
    try:
        stepper.step()
        with pytest.raises(Irb6Error, match=r"task\.slide_distance_m: .*workspace") as refused:
            cycle.command("start", {"task_config": too_long})
        assert "does not fit the safety limits" in str(refused.value)
        assert cycle.state == "IDLE"
        stepper.step()
        assert cycle.command("start", {"task_config": config.task})["state"] == "RUNNING"
    finally:
        cycle.close()
