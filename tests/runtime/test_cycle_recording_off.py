"""record.enabled false: the data path runs without a flight log, and says so at start."""

from __future__ import annotations

from pathlib import Path

from structlog.testing import capture_logs

from irb6_hil.config import load_config
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.offline import OfflineStepper


def test_disabled_recorder_writes_nothing_and_warns(config_dir: Path, tmp_path: Path) -> None:
    """With record.enabled false the paper task still runs to its end on sim-daq, no file or
    directory appears under record.directory, the start-up warning names the setting, and the
    status has no recorder section; with the default (true) the same run writes a log."""
    logs_dir = tmp_path / "logs"
    config = load_config(
        config_dir / "sim.yaml",
        ["record.enabled=false", f"record.directory={logs_dir}", "task.slide_distance_m=0.02"],
    )
    cycle = DataPathCycle(config)
    stepper = OfflineStepper(cycle, config.runtime.rate_hz)
    with capture_logs() as logs:
        cycle.open()
    try:
        cycle.command("start", {})
        stepper.run_until(lambda: cycle.task_done() and cycle.is_stopped(), 120 * 30)
        assert cycle.snapshot()["metrics"]["task_phase"] == "done"
        assert "recorder" not in cycle.snapshot()
    finally:
        cycle.close()
    assert any(e["event"] == "record.disabled" and e["log_level"] == "warning" for e in logs)
    assert not logs_dir.exists()

    enabled = DataPathCycle(load_config(config_dir / "sim.yaml", [f"record.directory={logs_dir}"]))
    enabled.open()
    OfflineStepper(enabled, config.runtime.rate_hz).step()
    enabled.close()
    assert list(logs_dir.rglob("*.mcap"))
