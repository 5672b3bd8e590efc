"""The supervisor: states, stop categories and ramps, latched faults, reset checks, events and
counters."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from safety_helpers import (
    DT,
    RATE_HZ,
    make_supervisor,
    nominal_context,
    safety_config,
    set_command,
    speed,
)

from irb6_hil.errors import Irb6Error, SafetyTrip
from irb6_hil.safety import (
    CommandRefused,
    SafetyConfig,
    SafetyContext,
    StopCategory,
    Supervisor,
    SupervisorState,
    reasons,
)
from irb6_hil.safety.events import (
    EVENT_CLAMP_ENDED,
    EVENT_CLAMP_STARTED,
    EVENT_STATE,
    EVENT_STOP,
    EVENT_TRIP,
)

CRUISE = (0.0, 0.15, -0.02)  # below every limit of the test robot


def running(config: SafetyConfig | None = None) -> tuple[Supervisor, SafetyContext]:
    """A started supervisor that has reached CRUISE."""
    supervisor, ctx = make_supervisor(config), nominal_context()
    supervisor.start()
    for _ in range(20):
        set_command(ctx, CRUISE)
        supervisor.guard(ctx)
    assert speed(ctx) == pytest.approx(np.linalg.norm(CRUISE))
    return supervisor, ctx


def cycle(supervisor: Supervisor, ctx: SafetyContext) -> float:
    """One cycle with the cruise command; returns the tool speed sent."""
    set_command(ctx, CRUISE)
    supervisor.guard(ctx)
    return speed(ctx)


def clear(reason: str) -> str | None:
    """A reset check that says every cause is gone."""
    del reason
    return None


def test_comes_up_idle_with_drives_off_and_sends_zero() -> None:
    """A new supervisor (every restart) is IDLE with drives disabled and outputs zero."""
    supervisor, ctx = make_supervisor(), nominal_context()
    assert supervisor.state is SupervisorState.IDLE
    assert supervisor.state == "IDLE"
    assert not supervisor.drives_enabled
    for _ in range(3):
        set_command(ctx, CRUISE)
        supervisor.guard(ctx)
        assert ctx.command.is_zero()
    assert supervisor.is_stopped()


def test_start_enables_the_drives_and_lets_commands_through() -> None:
    """start: IDLE -> RUNNING, drives enabled, commands pass the limits."""
    supervisor, _ = running()
    assert supervisor.state is SupervisorState.RUNNING
    assert supervisor.drives_enabled
    assert supervisor.record.stop_scale == 1.0
    kinds = [event.kind for event in supervisor.drain_events()]
    assert kinds[0] == EVENT_STATE


@pytest.mark.parametrize("category", [1, 2])
def test_controlled_stop_reaches_zero_within_the_ramp_time(category: int) -> None:
    """Categories 1 and 2 ramp the velocity linearly to zero within stop_ramp_s at 120 Hz."""
    supervisor, ctx = running(safety_config(stop_ramp_s=0.5))
    v0 = speed(ctx)
    supervisor.trip(SafetyTrip("sensor_stale", category, "test"))
    assert supervisor.state is SupervisorState.STOPPING
    speeds = []
    while supervisor.state is SupervisorState.STOPPING:
        speeds.append(cycle(supervisor, ctx))
        assert supervisor.drives_enabled or supervisor.state is not SupervisorState.STOPPING
        assert len(speeds) <= 0.5 * RATE_HZ
    assert speeds[-1] == 0.0
    assert len(speeds) * DT <= 0.5 + 1e-9
    expected = [v0 * max(0.0, 1.0 - (k + 1) * DT / 0.5) for k in range(len(speeds))]
    assert np.allclose(speeds, expected, atol=1e-9)
    assert supervisor.state is SupervisorState.FAULT


def test_category_1_disables_the_drives_after_the_ramp() -> None:
    """Category 1: drives stay enabled during the ramp and are disabled once it reaches zero."""
    supervisor, ctx = running()
    supervisor.trip(SafetyTrip(reasons.SENSOR_STALE, 1, "test"))
    during = []
    while supervisor.state is SupervisorState.STOPPING:
        during.append(supervisor.drives_enabled)
        cycle(supervisor, ctx)
    assert all(during) and len(during) > 1
    assert not supervisor.drives_enabled


def test_category_2_keeps_the_drives_enabled() -> None:
    """Category 2: after the ramp the drives stay enabled, holding zero velocity, also in FAULT."""
    supervisor, ctx = running()
    supervisor.trip(SafetyTrip(reasons.CONTACT_LOST, 2, "test"))
    while supervisor.state is SupervisorState.STOPPING:
        cycle(supervisor, ctx)
    assert supervisor.state is SupervisorState.FAULT
    assert supervisor.drives_enabled
    assert cycle(supervisor, ctx) == 0.0


def test_category_0_zeroes_and_disables_at_once() -> None:
    """Category 0: the very cycle of the trip sends zero with the drives disabled."""
    supervisor, ctx = running()
    ctx.force[2] = -1000.0  # force ceiling, category 0 by default
    set_command(ctx, CRUISE)
    supervisor.guard(ctx)
    assert ctx.command.is_zero()
    assert not supervisor.drives_enabled
    assert supervisor.state is SupervisorState.FAULT
    assert supervisor.record.trip_reason == reasons.FORCE_CEILING


def test_a_shorter_ramp_is_honoured() -> None:
    """stop_ramp_s = 0.2 s reaches zero within 24 cycles at 120 Hz."""
    supervisor, ctx = running(safety_config(stop_ramp_s=0.2))
    supervisor.stop(category=1)
    n = 0
    while supervisor.state is SupervisorState.STOPPING:
        cycle(supervisor, ctx)
        n += 1
    assert n == math.ceil(0.2 * RATE_HZ)
    assert ctx.command.is_zero()


def test_stale_sensor_trips_within_three_cycles_through_the_supervisor() -> None:
    """A sensor that stops delivering trips sensor_stale on the third stale cycle."""
    supervisor, ctx = running()
    ctx.sensor_fresh = False
    states = []
    for _ in range(3):
        cycle(supervisor, ctx)
        states.append(supervisor.record.trip_reason)
    assert states == ["", "", reasons.SENSOR_STALE]
    assert supervisor.state is SupervisorState.STOPPING


def test_latched_fault_refuses_start_until_reset_and_reset_refuses_while_the_cause_persists() -> (
    None
):
    """FAULT refuses start; reset refuses while the force is still above the ceiling, then clears
    the fault once it is gone; start works again."""
    supervisor, ctx = running()
    ctx.force[2] = -1000.0
    cycle(supervisor, ctx)
    assert supervisor.state is SupervisorState.FAULT

    def check(reason: str) -> str | None:
        return supervisor.pipeline.persisting_cause(reason, ctx)

    with pytest.raises(CommandRefused, match=r"start refused.*force_ceiling"):
        supervisor.start()
    with pytest.raises(CommandRefused, match=r"reset refused.*force_ceiling.*Fz") as refusal:
        supervisor.reset(check)
    assert isinstance(refusal.value, Irb6Error)
    assert supervisor.state is SupervisorState.FAULT
    ctx.force[2] = -5.0
    supervisor.reset(check)
    assert supervisor.state is SupervisorState.IDLE
    supervisor.start()
    assert supervisor.state is SupervisorState.RUNNING


def test_reset_needs_every_latched_cause_gone() -> None:
    """Two causes latched in one stop: reset refuses until both are gone."""
    supervisor, ctx = running()
    ctx.sensor_fresh = False
    ctx.driver_fault, ctx.driver_reason = False, ""
    for _ in range(3):
        cycle(supervisor, ctx)  # sensor_stale (category 1): ramping
    ctx.driver_fault, ctx.driver_reason = True, "axis 3 in fault"
    cycle(supervisor, ctx)  # driver_fault (category 0): escalates, FAULT at once
    assert supervisor.state is SupervisorState.FAULT
    assert [t.reason for t in supervisor.latched] == [reasons.SENSOR_STALE, reasons.DRIVER_FAULT]

    def check(reason: str) -> str | None:
        return supervisor.pipeline.persisting_cause(reason, ctx)

    ctx.sensor_fresh = True
    with pytest.raises(CommandRefused, match="driver_fault"):
        supervisor.reset(check)
    ctx.driver_fault = False
    supervisor.reset(check)
    assert supervisor.state is SupervisorState.IDLE
    assert not supervisor.latched


def test_reset_is_refused_while_running_or_stopping_and_a_noop_when_idle() -> None:
    """Nothing is latched while RUNNING or STOPPING: reset refuses; IDLE: reset does nothing."""
    supervisor = make_supervisor()
    supervisor.reset(clear)
    assert supervisor.state is SupervisorState.IDLE
    supervisor, _ = running()
    with pytest.raises(CommandRefused, match="RUNNING"):
        supervisor.reset(clear)
    supervisor.stop(category=2)
    with pytest.raises(CommandRefused, match="STOPPING"):
        supervisor.reset(clear)
    with pytest.raises(CommandRefused, match="stop is in progress"):
        supervisor.start()


def test_operator_stop_ends_idle_and_is_not_a_trip() -> None:
    """A requested stop ramps with the configured category and ends IDLE: no fault, no trip."""
    supervisor, ctx = running()
    supervisor.drain_events()
    supervisor.stop()
    while supervisor.state is SupervisorState.STOPPING:
        cycle(supervisor, ctx)
    assert supervisor.state is SupervisorState.IDLE
    assert not supervisor.drives_enabled  # operator_stop is category 1 by default
    assert supervisor.trips_by_reason == {}
    events = supervisor.drain_events()
    assert events[0].kind == EVENT_STOP and events[0].category == 1
    supervisor.start()  # no reset needed
    assert supervisor.state is SupervisorState.RUNNING


def test_a_more_severe_trip_escalates_a_running_stop() -> None:
    """A category 0 trip during a category 2 stop zeroes and disables at once, and latches."""
    supervisor, ctx = running()
    supervisor.stop(category=2)
    cycle(supervisor, ctx)
    assert supervisor.state is SupervisorState.STOPPING
    ctx.force[0] = 500.0
    cycle(supervisor, ctx)
    assert supervisor.state is SupervisorState.FAULT
    assert not supervisor.drives_enabled
    assert ctx.command.is_zero()


def test_a_repeated_cause_during_a_stop_is_counted_once() -> None:
    """A cause that persists over the ramp is one trip, one event."""
    supervisor, ctx = running()
    ctx.sensor_ok, ctx.sensor_status = False, 0x4000
    supervisor.drain_events()
    while supervisor.state is not SupervisorState.FAULT:
        cycle(supervisor, ctx)
    assert supervisor.trips_by_reason == {reasons.SENSOR_FAULT: 1}
    trips = [e for e in supervisor.drain_events() if e.kind == EVENT_TRIP]
    assert len(trips) == 1
    assert trips[0].reason == reasons.SENSOR_FAULT and trips[0].category == 1
    assert "0x4000" in trips[0].message


def test_a_trip_while_idle_latches_a_fault() -> None:
    """A trip the loop reports while IDLE (a driver error at start-up) latches FAULT."""
    supervisor = make_supervisor()
    supervisor.trip(SafetyTrip(reasons.DRIVER_ERROR, 0, "bus off"))
    assert supervisor.state is SupervisorState.FAULT
    with pytest.raises(CommandRefused):
        supervisor.start()
    supervisor.reset(clear)
    supervisor.start()
    assert supervisor.state is SupervisorState.RUNNING


def test_a_non_finite_command_never_reaches_the_output() -> None:
    """filter() trips on a non-finite command while RUNNING and sends the ramp from the last safe
    output instead."""
    supervisor, ctx = running()
    v_last = speed(ctx)
    ctx.command.motor_velocity[2] = math.nan
    supervisor.filter(ctx.command, DT)
    assert ctx.command.is_finite()
    assert supervisor.state is SupervisorState.STOPPING
    assert supervisor.last_trip is not None and supervisor.last_trip.reason == reasons.NON_FINITE
    assert speed(ctx) == pytest.approx(v_last * (1.0 - DT / 0.5))


def test_an_invalid_category_is_treated_as_category_0() -> None:
    """A SafetyTrip with a category outside 0..2 stops as category 0."""
    supervisor, _ = running()
    supervisor.trip(SafetyTrip(reasons.CONTROL_ERROR, 7, "bad"))
    assert supervisor.state is SupervisorState.FAULT
    assert not supervisor.drives_enabled
    assert StopCategory.UNCONTROLLED == 0


def test_clamps_are_counted_and_reported_on_their_edges() -> None:
    """Clamps count cycles per limit name; an event marks when a clamp starts and when it ends."""
    supervisor, ctx = make_supervisor(), nominal_context()
    supervisor.start()
    supervisor.drain_events()
    for _ in range(5):
        set_command(ctx, (0.0, 0.1, 0.0))  # 25 mm/s per cycle: 4 cycles of acceleration clamp
        supervisor.guard(ctx)
    assert supervisor.clamps_by_limit[reasons.CLAMP_ACCELERATION] == 3
    events = supervisor.drain_events()
    assert [(e.kind, e.reason) for e in events] == [
        (EVENT_CLAMP_STARTED, reasons.CLAMP_ACCELERATION),
        (EVENT_CLAMP_ENDED, reasons.CLAMP_ACCELERATION),
    ]
    assert events[1].cycles == 3
    assert events[1].fields()["cycles"] == 3


def test_a_trip_raised_between_cycles_is_in_the_next_record() -> None:
    """A trip the loop raises before guard() (a control error) appears in that cycle's record,
    and only there."""
    supervisor, ctx = running()
    supervisor.trip(SafetyTrip(reasons.CONTROL_ERROR, 1, "controller refused its input"))
    cycle(supervisor, ctx)
    assert supervisor.record.trip_reason == reasons.CONTROL_ERROR
    cycle(supervisor, ctx)
    assert supervisor.record.trip_reason == ""


def test_record_and_snapshot_show_state_trips_and_clamps() -> None:
    """The cycle record and the status snapshot carry state, clamps, trips; the snapshot is JSON."""
    supervisor, ctx = make_supervisor(), nominal_context()
    supervisor.start()
    set_command(ctx, (0.0, 0.1, 0.0))
    supervisor.guard(ctx)
    assert supervisor.record.clamp_mask == reasons.clamp_bit(reasons.CLAMP_ACCELERATION)
    assert supervisor.record.state == "RUNNING" and supervisor.record.drives_enabled
    ctx.force[1] = 200.0
    supervisor.guard(ctx)
    snapshot = json.loads(json.dumps(supervisor.snapshot()))
    assert snapshot["state"] == "FAULT"
    assert snapshot["latched"] == [reasons.FORCE_CEILING]
    assert snapshot["last_trip"]["reason"] == reasons.FORCE_CEILING
    assert snapshot["trips_by_reason"] == {reasons.FORCE_CEILING: 1}
    assert snapshot["clamps_by_limit"][reasons.CLAMP_ACCELERATION] == 1
    assert supervisor.record.clamp_mask == 0 and supervisor.record.stop_scale == 0.0


def test_state_events_trace_every_transition() -> None:
    """Each transition queues one state event with the previous and the new state."""
    supervisor, ctx = running()
    supervisor.trip(SafetyTrip(reasons.DEADLINE_MISS, 1, "late"))
    while supervisor.state is SupervisorState.STOPPING:
        cycle(supervisor, ctx)
    supervisor.reset(clear)
    transitions = [
        (e.previous_state, e.state) for e in supervisor.drain_events() if e.kind == EVENT_STATE
    ]
    assert transitions == [
        ("IDLE", "RUNNING"),
        ("RUNNING", "STOPPING"),
        ("STOPPING", "FAULT"),
        ("FAULT", "IDLE"),
    ]


def test_the_event_queue_is_bounded_and_counts_drops() -> None:
    """Nobody draining: the queue keeps the newest events and counts the dropped ones."""
    config = SafetyConfig()
    supervisor = Supervisor(config, make_supervisor(config).pipeline, event_capacity=4)
    for _ in range(5):
        supervisor.start()
        supervisor.stop(category=0)
    assert len(supervisor.events) == 4
    assert supervisor.events.dropped == 11
    assert supervisor.snapshot()["events_dropped"] == 11
