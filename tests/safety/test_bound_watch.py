"""The bound_held warning: an adaptive parameter held at its projection bound for longer than
``safety.adaptation_bound_warn_s`` in a force phase is logged once per hold, and never trips."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from safety_helpers import make_supervisor, nominal_context, safety_config, set_command
from structlog.testing import capture_logs

from irb6_hil.composition import load_config
from irb6_hil.runtime.cycle_factory import offline_cycle
from irb6_hil.safety import SupervisorState
from irb6_hil.safety.events import ADAPTIVE_NAMES, EVENT_BOUND_HELD

KP_Z = ADAPTIVE_NAMES.index("kp z")
CRUISE = (0.0, 0.05, 0.0)  # below every limit of the test robot


def _cycles(supervisor: Any, ctx: Any, n: int) -> None:
    for _ in range(n):
        set_command(ctx, CRUISE)
        supervisor.guard(ctx)


def _held(supervisor: Any) -> list[str]:
    return [e.message for e in supervisor.drain_events() if e.kind == EVENT_BOUND_HELD]


def test_kp_at_its_bound_warns_once_per_hold_and_never_trips() -> None:
    """kp on z at its bound for the warning time gives one bound_held event naming it; the
    supervisor keeps running far past the trip time of f; leaving the bound and coming back
    warns again; outside a force phase nothing is timed."""
    config = safety_config(adaptation_bound_warn_s=0.5, adaptation_bound_max_s=1.0)
    supervisor, ctx = make_supervisor(config), nominal_context()  # dt = 1/120 s
    supervisor.start()
    ctx.adapt_at_bound[KP_Z] = True
    _cycles(supervisor, ctx, 240)  # not a force phase
    assert _held(supervisor) == []
    ctx.force_phase = ctx.in_contact = True
    _cycles(supervisor, ctx, 59)
    assert _held(supervisor) == []
    _cycles(supervisor, ctx, 1)  # 0.5 s
    (message,) = _held(supervisor)
    assert message.startswith("kp z at its bound for 0.50 s")
    _cycles(supervisor, ctx, 600)  # 5 s more: no second warning, no trip
    assert _held(supervisor) == []
    assert supervisor.state is SupervisorState.RUNNING
    ctx.adapt_at_bound[KP_Z] = False
    _cycles(supervisor, ctx, 1)
    ctx.adapt_at_bound[KP_Z] = True
    _cycles(supervisor, ctx, 60)
    assert len(_held(supervisor)) == 1


def test_the_daemon_warns_of_kp_at_its_bound_in_the_paper_task(
    config_dir: Path, tmp_path: Path
) -> None:
    """The paper task on the daemon's data path (sim-daq, stepped offline): kp on z reaches its
    bound after impact, the cycle hands the controller's kp flags to the supervisor, and a
    safety.bound_held warning names it (with a warning time short enough for this shortened
    task's holds); the task runs to its end without a trip, and the task's metrics in the status
    report the time at the bounds."""
    config = load_config(
        config_dir / "sim.yaml",
        ["record.enabled=false", "task.slide_distance_m=0.05", f"record.directory={tmp_path}",
         "safety.adaptation_bound_warn_s=0.05"],
    )  # fmt: skip
    with capture_logs() as logs:
        cycle, stepper = offline_cycle(config)
        cycle.open()
        try:
            cycle.command("start", {})
            stepper.run_until(lambda: cycle.task_done() and cycle.is_stopped(), 120 * 30)
            metrics = cycle.snapshot()["metrics"]
            assert metrics["task_phase"] == "done"
        finally:
            cycle.close()
    held = [e for e in logs if e["event"] == f"safety.{EVENT_BOUND_HELD}"]
    assert "kp z" in [e["reason"] for e in held]
    assert all(e["log_level"] == "warning" for e in held)
    assert not [e for e in logs if e["event"] == "safety.trip"]
    # the task's metrics in the daemon's status count the same flags, and no saturation
    assert metrics["kp_at_bound_s"][2] > 0.0 and metrics["f_at_bound_s"] == [0.0, 0.0, 0.0]
    assert metrics["sensor_saturated"] is False
