"""`recover` after a force trip, and drive faults that clear with a fault reset.

The supervisor-level tests use the test robot of safety_helpers; the data-path tests run the paper
task on the simulator (DataPathCycle on sim-daq, stepped offline) with one scheduled fault.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from safety_helpers import make_supervisor, nominal_context, safety_config, set_command
from tests.offline import CAN_VIRTUAL_BUS, open_offline_cycle

from irb6_hil.analysis.loader import load_log
from irb6_hil.composition import load_config
from irb6_hil.errors import DriverError, Irb6Error, SafetyTrip
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.offline import OfflineStepper
from irb6_hil.safety import CommandRefused, SafetyContext, Supervisor, SupervisorState, reasons
from irb6_hil.safety.events import EVENT_RECOVERY

SLIDING_AT_S = 4.5
STEP = f"{SLIDING_AT_S}:surface_step=0.005"
PRESSED = (0.0, 0.0, -200.0)  # the sensor's full scale: pressed beyond the ceiling


def _check(ctx: SafetyContext, supervisor: Supervisor) -> Callable[[str], str | None]:
    return lambda reason: supervisor.pipeline.persisting_cause(reason, ctx)


def _force_fault(force: tuple[float, float, float] = PRESSED) -> tuple[Supervisor, SafetyContext]:
    """A supervisor latched on force_ceiling (category 0) with the tool still pressed."""
    supervisor, ctx = make_supervisor(), nominal_context()
    supervisor.start()
    ctx.force[:] = force
    supervisor.guard(ctx)
    assert supervisor.state is SupervisorState.FAULT and not supervisor.drives_enabled
    assert [t.reason for t in supervisor.latched] == [reasons.FORCE_CEILING]
    return supervisor, ctx


def test_recover_is_refused_unless_a_force_trip_is_latched_and_its_cause_persists() -> None:
    """recover is refused, naming why, while IDLE, RUNNING or STOPPING, after a trip that is not
    force-caused, once the force is back below the ceiling, and while another latched cause
    persists; nothing changes state when it is refused."""
    supervisor, ctx = make_supervisor(), nominal_context()
    with pytest.raises(CommandRefused, match="no fault is latched"):
        supervisor.recover(_check(ctx, supervisor), ctx.force)
    supervisor.start()
    with pytest.raises(CommandRefused, match=r"no fault is latched \(RUNNING\)"):
        supervisor.recover(_check(ctx, supervisor), ctx.force)
    set_command(ctx, (0.0, 0.0, 0.01))
    supervisor.guard(ctx)
    supervisor.trip(SafetyTrip(reasons.SENSOR_FAULT, 1, "status bits"))
    assert supervisor.state is SupervisorState.STOPPING
    with pytest.raises(CommandRefused, match="a stop is in progress"):
        supervisor.recover(_check(ctx, supervisor), ctx.force)
    supervisor.stop(category=0)
    with pytest.raises(CommandRefused, match=r"sensor_fault.*not force-caused"):
        supervisor.recover(_check(ctx, supervisor), ctx.force)

    supervisor, ctx = _force_fault()
    ctx.force[:] = (0.0, 0.0, -40.0)
    with pytest.raises(CommandRefused, match=r"below the ceiling again.*reset"):
        supervisor.recover(_check(ctx, supervisor), ctx.force)
    ctx.force[:] = PRESSED
    supervisor.trip(SafetyTrip(reasons.SENSOR_STALE, 1, "no samples"))
    ctx.sensor_fresh = False
    with pytest.raises(CommandRefused, match="cause of sensor_stale persists"):
        supervisor.recover(_check(ctx, supervisor), ctx.force)
    assert supervisor.state is SupervisorState.FAULT and not supervisor.drives_enabled


def test_recovery_that_would_increase_the_force_trips_category_0() -> None:
    """During a recovery the ceiling is the force at its start plus the margin: a force that rises
    beyond it trips force_ceiling with category 0 (drives off at once), counted as a tripped
    recovery; below it the recovery's commands pass the other limits as usual."""
    supervisor, ctx = _force_fault()
    supervisor.recover(_check(ctx, supervisor), ctx.force)
    assert supervisor.state is SupervisorState.RECOVERING and supervisor.drives_enabled
    ctx.force[:] = (0.0, 0.0, -205.0)  # above 150 N, within -200 N + 10 N margin
    set_command(ctx, (0.0, 0.0, 0.005))
    supervisor.guard(ctx)
    assert supervisor.state is SupervisorState.RECOVERING
    assert ctx.command.cart_velocity[2] == pytest.approx(0.005)
    ctx.force[:] = (0.0, 0.0, -212.0)
    supervisor.guard(ctx)
    assert supervisor.state is SupervisorState.FAULT and not supervisor.drives_enabled
    assert ctx.command.is_zero()
    last = supervisor.last_trip
    assert last is not None and last.reason == reasons.FORCE_CEILING and last.category == 0
    assert "recovery" in last.message
    snapshot = supervisor.snapshot()
    assert snapshot["recoveries"] == {"started": 1, "relieved": 0, "tripped": 1, "stopped": 0}
    assert snapshot["trips_by_reason"][reasons.FORCE_CEILING] == 2
    outcomes = [e.reason for e in supervisor.drain_events() if e.kind == EVENT_RECOVERY]
    assert outcomes == ["started", "tripped"]
    # the relaxed ceiling ended with the recovery: a start checks the configured one again
    ctx.force[:] = (0.0, 0.0, -40.0)
    supervisor.reset(_check(ctx, supervisor))
    supervisor.start()
    ctx.force[:] = (0.0, 0.0, -160.0)
    supervisor.guard(ctx)
    assert supervisor.state is SupervisorState.FAULT


def test_a_recovery_lets_a_saturated_sensor_pass_and_nothing_else() -> None:
    """Pressed beyond its range the sensor flags saturation: a recovery does not trip on that
    flag alone, but still trips on any other sensor error; after the recovery saturation trips
    again."""
    supervisor = Supervisor(safety_config(), _pipeline_with_saturation(0b10))
    ctx = nominal_context()
    supervisor.start()
    ctx.force[:] = PRESSED
    supervisor.guard(ctx)
    supervisor.recover(_check(ctx, supervisor), ctx.force)
    ctx.sensor_ok, ctx.sensor_status = False, 0b10
    supervisor.guard(ctx)
    assert supervisor.state is SupervisorState.RECOVERING
    ctx.sensor_status = 0b11
    supervisor.guard(ctx)
    assert supervisor.state is SupervisorState.FAULT
    assert supervisor.last_trip is not None and supervisor.last_trip.reason == "sensor_fault"


def _pipeline_with_saturation(bits: int) -> object:
    from safety_helpers import JOINT_HI, JOINT_LO, MOTOR_MAX

    from irb6_hil.safety import build_pipeline

    return build_pipeline(
        safety_config(),
        joint_lower_rad=JOINT_LO,
        joint_upper_rad=JOINT_HI,
        motor_speed_limit_rad_per_s=MOTOR_MAX,
        sensor_saturation_status=bits,
    )


def test_an_operator_stop_ends_a_recovery_in_fault() -> None:
    """stop during a recovery ramps down (controlled) and ends in FAULT: the trip stays latched;
    start and reset are refused while it recovers."""
    supervisor, ctx = _force_fault()
    supervisor.recover(_check(ctx, supervisor), ctx.force)
    with pytest.raises(CommandRefused, match="recovery is in progress"):
        supervisor.start()
    with pytest.raises(CommandRefused, match="recovery is in progress"):
        supervisor.reset(_check(ctx, supervisor))
    set_command(ctx, (0.0, 0.0, 0.005))
    supervisor.guard(ctx)
    supervisor.stop()
    assert supervisor.state is SupervisorState.STOPPING
    for _ in range(100):
        supervisor.guard(ctx)
    assert supervisor.state is SupervisorState.FAULT
    assert supervisor.snapshot()["recoveries"]["stopped"] == 1
    assert [t.reason for t in supervisor.latched] == [reasons.FORCE_CEILING]


# -- on the data path ---------------------------------------------------------------------------


def _cycle(config_dir: Path, tmp_path: Path, *specs: str, sets: tuple[str, ...] = ()) -> tuple[
    DataPathCycle, OfflineStepper
]:  # fmt: skip
    cycle, stepper = open_offline_cycle(
        config_dir / "sim.yaml", [*sets, f"record.directory={tmp_path}"], specs
    )
    stepper.step()
    return cycle, stepper


def _until(stepper: OfflineStepper, done: Callable[[], bool], seconds: float) -> None:
    stepper.run_until(done, round(seconds * 120))
    assert done(), f"not reached within {seconds} s"


def test_surface_step_in_contact_recover_then_reset_then_start(
    config_dir: Path, tmp_path: Path
) -> None:
    """The surface rises 5 mm mid-slide: force_ceiling, category 0, the tool pressed in with the
    drives off and reset refused. recover backs it off along +z only, at about the recovery speed,
    until the force is below the contact-off threshold (a few mm), then stops (drives off, FAULT);
    reset is accepted and the next start runs the whole task. Every step is in the cycle log."""
    cycle, stepper = _cycle(config_dir, tmp_path, STEP)
    try:
        cycle.command("start", {})
        _until(stepper, lambda: cycle.state == "FAULT", 8.0)
        assert cycle.supervisor.last_trip is not None
        assert (cycle.supervisor.last_trip.reason, cycle.supervisor.last_trip.category) == (
            reasons.FORCE_CEILING, 0,
        )  # fmt: skip
        stepper.run_until(lambda: False, 60)  # pressed in, drives off: the cause persists
        with pytest.raises(Irb6Error, match="reset refused: the cause of force_ceiling persists"):
            cycle.command("reset", {})
        reply = cycle.command("recover", {})
        assert reply["state"] == "RECOVERING" and reply["direction"] == "+z"
        start = cycle.pose.tool_m.copy()
        velocities: list[np.ndarray] = []
        while cycle.state == "RECOVERING":
            stepper.step()
            velocities.append(cycle.ctx.command.cart_velocity.copy())
            assert len(velocities) < 5 * 120
        _until(stepper, lambda: cycle.state == "FAULT", 1.0)
        assert not cycle.supervisor.drives_enabled
        moved = cycle.pose.tool_m - start
        safety = cycle.config.safety
        assert 0.003 < moved[2] < safety.recovery_distance_m  # relieved after the 5 mm step
        assert np.abs(moved[:2]).max() < 1e-3  # not dragged across the surface
        v = np.array(velocities)
        assert np.abs(v[:, :2]).max() == 0.0 and v[:, 2].min() >= 0.0
        assert v[:, 2].max() <= 1.5 * safety.recovery_speed_m_per_s
        assert np.abs(cycle.ctx.force).max() < cycle.config.controller.contact.off_threshold_n
        assert cycle.command("reset", {})["state"] == "IDLE"
        assert cycle.command("start", {})["phase"] == "move"
        _until(stepper, lambda: cycle.task_done() and cycle.is_stopped(), 30.0)
        assert cycle.snapshot()["metrics"]["task_phase"] == "done"
        recoveries = cycle.snapshot()["safety"]["recoveries"]
        assert recoveries == {"started": 1, "relieved": 1, "tripped": 0, "stopped": 0}
    finally:
        cycle.close()
    run = load_log(next(tmp_path.iterdir()))
    states = set(run.channels["/irb6/supervisor"]["state"].astype(str))
    assert "RECOVERING" in states
    messages = [e.message for e in run.events]
    assert any(m.startswith("recovery: started") for m in messages)
    assert any(m.startswith("recovery: relieved") for m in messages)
    assert "FAULT -> RECOVERING" in messages
    commands = [json.loads(e.message) for e in run.events if e.name == "command"]
    # replay re-applies the recover; and the refused reset, refused again, as it was
    assert [c["command"] for c in commands] == ["start", "reset", "recover", "reset", "start"]
    assert [bool(c.get("refused")) for c in commands] == [False, True, False, False, False]
    assert "the cause of force_ceiling persists" in commands[1]["refused"]


def test_a_surface_rising_during_the_recovery_trips_it(config_dir: Path, tmp_path: Path) -> None:
    """A 1.5 mm step presses the tool to about 190 N (force_ceiling); while the recovery backs it
    off a second 2 mm step pushes harder than the recovery started with plus the margin: it
    trips force_ceiling with category 0 at once (drives off, FAULT), a tripped recovery."""
    sets = ("safety.recovery_force_margin_n=5",)
    steps = (f"{SLIDING_AT_S}:surface_step=0.0015", f"{SLIDING_AT_S + 0.3}:surface_step=0.002")
    cycle, stepper = _cycle(config_dir, tmp_path, *steps, sets=sets)
    try:
        cycle.command("start", {})
        _until(stepper, lambda: cycle.state == "FAULT", 8.0)
        assert stepper.clock.elapsed_s < SLIDING_AT_S + 0.3
        cycle.command("recover", {})
        _until(stepper, lambda: cycle.state != "RECOVERING", 1.0)
        assert cycle.state == "FAULT" and not cycle.supervisor.drives_enabled
        last = cycle.supervisor.last_trip
        assert last is not None and (last.reason, last.category) == (reasons.FORCE_CEILING, 0)
        assert "recovery" in last.message
        assert cycle.snapshot()["safety"]["recoveries"]["tripped"] == 1
    finally:
        cycle.close()


def test_recovery_that_runs_out_of_distance_trips(config_dir: Path, tmp_path: Path) -> None:
    """With a 2 mm recovery distance the 5 mm step cannot be relieved: the recovery trips
    recovery_failed with the distance and the force in its message, and ends in FAULT with the
    drives off; reset is still refused (the tool is still pressed in)."""
    sets = ("safety.recovery_distance_m=0.002",)
    cycle, stepper = _cycle(config_dir, tmp_path, STEP, sets=sets)
    try:
        cycle.command("start", {})
        _until(stepper, lambda: cycle.state == "FAULT", 8.0)
        cycle.command("recover", {})
        _until(stepper, lambda: cycle.state == "FAULT", 3.0)
        last = cycle.supervisor.last_trip
        assert last is not None and last.reason == reasons.RECOVERY_FAILED
        assert "limit 2.0 mm" in last.message and "still not below" in last.message
        assert not cycle.supervisor.drives_enabled
        with pytest.raises(Irb6Error, match="reset refused"):
            cycle.command("reset", {})
        assert cycle.snapshot()["safety"]["recoveries"]["tripped"] == 1
    finally:
        cycle.close()


CAN = CAN_VIRTUAL_BUS


@pytest.mark.parametrize(
    ("sets", "refusal"),
    [((), "amplifier fault persists on axis 2"), (CAN, "did not reach switch on disabled: node 2")],
    ids=["sim-daq", "can"],
)
def test_drive_fault_latches_until_a_fault_reset_after_its_cause(
    config_dir: Path, tmp_path: Path, sets: tuple[str, ...], refusal: str
) -> None:
    """A drive fault of 1 s on axis 2: driver_fault, category 0. The drive keeps the fault
    latched; reset (a fault reset: sim-daq's amplifier, CiA 402 controlword bit 7 on CAN) is
    refused while the cause lasts, naming the axis, and accepted after it; then start works.
    recover is refused: the trip is not force-caused."""
    cycle, stepper = _cycle(config_dir, tmp_path, "3.2+1.0:drive_fault:2", sets=sets)
    try:
        cycle.command("start", {})
        _until(stepper, lambda: cycle.state == "FAULT", 5.0)
        last = cycle.supervisor.last_trip
        assert last is not None and (last.reason, last.category) == (reasons.DRIVER_FAULT, 0)
        with pytest.raises(Irb6Error, match=f"reset refused.*{refusal}"):
            cycle.command("reset", {})
        with pytest.raises(Irb6Error, match=r"recover refused.*driver_fault.*not force-caused"):
            cycle.command("recover", {})
        _until(stepper, lambda: stepper.clock.elapsed_s > 4.25, 2.0)
        assert cycle.snapshot()["actuator"]["faults"] != 0  # still latched in the amplifier
        assert cycle.command("reset", {})["state"] == "IDLE"
        assert cycle.command("start", {})["state"] == "RUNNING"
        stepper.run_until(lambda: False, 60)
        assert cycle.state == "RUNNING"
    finally:
        cycle.close()


def test_sim_daq_amplifier_fault_is_latched_until_reset(config_dir: Path) -> None:
    """sim-daq: while the cause lasts reset_faults and enable are refused; once it is gone the
    fault is still latched (zero output, status FAULT) until reset_faults clears it."""
    from irb6_hil.drivers.base import ActuatorFault, DriveState
    from irb6_hil.drivers.registry import open_drivers

    drivers = open_drivers(load_config(config_dir / "sim.yaml"))
    try:
        actuator = drivers.actuator
        actuator.enable()
        actuator.inject("drive_fault", 1, None, True)  # type: ignore[attr-defined]
        actuator.read()
        assert actuator.status.faults & ActuatorFault.DRIVE_FAULT
        for action in (actuator.reset_faults, actuator.enable):
            with pytest.raises(DriverError, match="persists on axis 2"):
                action()
        actuator.inject("drive_fault", 1, None, False)  # type: ignore[attr-defined]
        actuator.read()
        assert actuator.status.state is DriveState.FAULT
        assert actuator.commanded_rad_s()[1] == 0.0  # type: ignore[attr-defined]
        actuator.reset_faults()
        assert actuator.status.faults == ActuatorFault.NONE
        assert not actuator.read().fault
    finally:
        drivers.close()


@pytest.mark.parametrize(
    ("force", "direction"),
    [((0.0, 100.0, -120.0), "+z"), ((90.0, 0.0, -5.0), "-x"), ((0.0, -81.0, 30.0), "+y")],
)
def test_recovery_backs_off_against_the_largest_force(
    force: tuple[float, float, float], direction: str
) -> None:
    """The recovery moves along the largest force component, against it: pressed down onto a
    table with high friction it still lifts (+z) rather than sliding; pressed sideways it backs
    off sideways. Only that axis moves, at the recovery speed."""
    from irb6_hil.safety.recovery import RecoveryMotion

    config = safety_config()
    motion = RecoveryMotion(config, release_n=1.0)
    start = np.array([0.7, 0.0, 0.7])
    assert motion.begin(start, np.array(force)) == direction
    assert not motion.update(start, np.array(force), 0.01)
    axis = "xyz".index(direction[1])
    sign = 1.0 if direction[0] == "+" else -1.0
    expected = np.zeros(3)
    expected[axis] = sign * config.recovery_speed_m_per_s
    assert np.array_equal(motion.velocity, expected)
    moved = motion.target - start
    assert moved[axis] == pytest.approx(sign * config.recovery_speed_m_per_s * 0.01)
    assert np.count_nonzero(moved) == 1
    assert motion.update(start, np.array([0.5, -0.5, 0.9]), 0.01)  # every |F| below 1 N
