"""Shared assertions: the acceptance numbers of a paper flat run through the daemon's data path
(sliding force -40 +/- 0.5 N, settling within 2 s, impact peak at most 60 N, friction within 10 %
of mu = 0.3 times the normal force)."""

from __future__ import annotations

from typing import Any


def assert_paper_flat_run(snapshot: dict[str, Any]) -> None:
    """The task ended without a trip and met the numbers above (status snapshot of the cycle)."""
    assert snapshot["state"] == "IDLE", snapshot["safety"]
    assert snapshot["safety"]["last_trip"] is None
    metrics = snapshot["metrics"]
    assert metrics["task_phase"] == "done"
    assert abs(metrics["slide_mean_fz_n"] + 40.0) <= 0.5
    assert metrics["settling_time_s"] <= 2.0
    assert metrics["impact_peak_n"] <= 60.0
    predicted = 0.3 * abs(metrics["slide_mean_fz_n"])
    assert abs(metrics["friction_y_mean_n"] - predicted) <= 0.1 * predicted
