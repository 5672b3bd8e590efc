"""record.enabled false: the data path runs without a flight log, and says so at start."""

from __future__ import annotations

from pathlib import Path

import pytest
from structlog.testing import capture_logs

from irb6_hil.composition import load_config
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.cycle_factory import offline_cycle


def test_disabled_recorder_writes_nothing_and_warns(config_dir: Path, tmp_path: Path) -> None:
    """With record.enabled false the paper task still runs to its end on sim-daq, no file or
    directory appears under record.directory, the start-up warning names the setting, and the
    status has no recorder section; with the default (true) the same run writes a log."""
    logs_dir = tmp_path / "logs"
    config = load_config(
        config_dir / "sim.yaml",
        ["record.enabled=false", f"record.directory={logs_dir}", "task.slide_distance_m=0.02"],
    )
    cycle, stepper = offline_cycle(config)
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

    enabled, stepper = offline_cycle(
        load_config(config_dir / "sim.yaml", [f"record.directory={logs_dir}"])
    )
    enabled.open()
    stepper.step()
    enabled.close()
    assert list(logs_dir.rglob("*.mcap"))


def test_kernels_without_numba_are_warned_at_open(
    config_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where numba is unavailable (e.g. systemd's MemoryDenyWriteExecute=yes) the data path
    still runs, and open() warns with the reason, once."""
    import irb6_hil.runtime.cycle as cycle_module

    monkeypatch.setattr(cycle_module, "JIT_AVAILABLE", False)
    monkeypatch.setattr(cycle_module, "UNAVAILABLE_REASON", "OSError: no executable memory")
    cycle = DataPathCycle(load_config(config_dir / "sim.yaml", ["record.enabled=false"]))
    with capture_logs() as logs:
        cycle.open()
    cycle.close()
    warned = [e for e in logs if e["event"] == "jit.unavailable"]
    assert [e["reason"] for e in warned] == ["OSError: no executable memory"]
