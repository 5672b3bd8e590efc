"""Shared assertions: issue 2's acceptance numbers for a paper flat run through the daemon."""

from __future__ import annotations

from typing import Any


def assert_paper_flat_run(snapshot: dict[str, Any]) -> None:
    """The task ended without a trip and met issue 2's numbers (status snapshot of the cycle)."""
    assert snapshot["state"] == "IDLE", snapshot["safety"]
    assert snapshot["safety"]["last_trip"] is None
    metrics = snapshot["metrics"]
    assert metrics["task_phase"] == "done"
    assert abs(metrics["slide_mean_fz_n"] + 40.0) <= 0.5
    assert metrics["settling_time_s"] <= 2.0
    assert metrics["impact_peak_n"] <= 60.0
    predicted = 0.3 * abs(metrics["slide_mean_fz_n"])
    assert abs(metrics["friction_y_mean_n"] - predicted) <= 0.1 * predicted
