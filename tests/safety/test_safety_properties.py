"""Property tests: for random command and measurement sequences, non-finite ones included, every
output of the pipeline and of the supervisor respects every limit, or a trip is raised."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from safety_helpers import (
    JOINT_PER_CART,
    MOTOR_MAX,
    MOTOR_PER_CART,
    N_JOINTS,
    START,
    consistent,
    make_pipeline,
    make_supervisor,
    nominal_context,
)

from irb6_hil.errors import SafetyTrip
from irb6_hil.safety import SafetyConfig, SafetyContext, SupervisorState, reasons

CONFIG = SafetyConfig()
SPEED = CONFIG.cartesian_speed_limit_m_per_s
ACCEL = CONFIG.cartesian_accel_limit_m_per_s2
RTOL = 1e-9
# No shrink phase: shrinking a failing sequence of cycles takes minutes (measured 6-7 min with a
# limit deliberately removed); the unshrunk failing sequence is reported at once instead.
PROPERTY = settings(
    max_examples=150,
    derandomize=True,
    deadline=None,
    phases=(Phase.explicit, Phase.reuse, Phase.generate),
    report_multiple_bugs=False,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

SPECIAL = [math.nan, math.inf, -math.inf, 1e300, -1e300, 5e-324]
POISONED_FIELDS = ["velocity", "joint", "motor", "measured", "commanded", "force", "joints", "dt"]
CONSISTENT_POISON_FIELDS = ["velocity", "measured", "commanded", "force", "joints", "dt"]


def _rare(ordinary: st.SearchStrategy[Any], special: list[Any], per_mille: int) -> Any:
    """``ordinary``, or one of ``special`` with a probability of about ``per_mille`` / 1000."""
    return st.tuples(st.integers(0, 999), ordinary, st.sampled_from(special)).map(
        lambda t: t[2] if t[0] < per_mille else t[1]
    )


def _vector(n: int, lo: float, hi: float) -> st.SearchStrategy[list[float]]:
    element = st.floats(lo, hi, allow_nan=False, allow_infinity=False)
    return st.lists(element, min_size=n, max_size=n)


@dataclass
class Step:
    """One cycle's inputs."""

    velocity: list[float]
    joint_noise: list[float] | None  # None: joint and motor commands are the images of velocity
    motor_noise: list[float] | None
    measured: list[float]
    commanded: list[float]
    force: list[float]
    joints: list[float]
    dt: float
    flags: list[int]  # one roll in 0..999 per FLAG_RATES entry
    poison: tuple[str, int, float] | None  # (field, index, special value) written last


FLAG_RATES: dict[str, tuple[Any, Any, int]] = {  # flag: (rare value, usual value, rate per mille)
    "sensor_fresh": (False, True, 150),
    "sensor_ok": (False, True, 5),
    "driver_fault": (True, False, 5),
    "overrun": (True, False, 60),
    "skipped": ((1, 2, 4, 12), 0, 40),  # below and above the setpoints' TTL, and a long stall
    "in_contact": (True, False, 500),
    "force_phase": (True, False, 500),
    "at_bound": (True, False, 150),
}


def steps(independent: bool) -> st.SearchStrategy[list[Step]]:
    """Sequences of up to 120 cycles; ``independent``: joint and motor commands unrelated to the
    tool velocity."""
    # With consistent commands a special tool velocity goes into the images too (fill), so the
    # joint and motor vectors are not poisoned on their own.
    fields = (
        POISONED_FIELDS
        if independent
        else [f for f in POISONED_FIELDS if f in CONSISTENT_POISON_FIELDS]
    )
    poison = st.tuples(
        st.sampled_from(fields), st.integers(0, N_JOINTS - 1), st.sampled_from(SPECIAL)
    )
    step = st.builds(
        Step,
        velocity=st.tuples(st.sampled_from([0.01, 0.1, 1.0]), _vector(3, -1.0, 1.0)).map(
            lambda t: [t[0] * x for x in t[1]]  # slow, moderate and fast commands
        ),
        joint_noise=_vector(N_JOINTS, -3.0, 3.0) if independent else st.none(),
        motor_noise=_vector(N_JOINTS, -200.0, 200.0) if independent else st.none(),
        measured=_vector(3, -0.08, 0.08),
        commanded=_vector(3, -0.12, 0.12),
        force=_vector(3, -40.0, 40.0),
        joints=_vector(N_JOINTS, -1.97, 1.97),
        dt=_rare(st.floats(0.002, 0.05), [0.0, -0.008], 10),
        flags=st.lists(st.integers(0, 999), min_size=len(FLAG_RATES), max_size=len(FLAG_RATES)),
        poison=st.tuples(st.integers(0, 999), poison).map(lambda t: t[1] if t[0] < 80 else None),
    )
    # Segments of one step held for 1..15 cycles, so that commands persist long enough to build up
    # speed against the acceleration limit.
    segment = st.tuples(step, st.integers(1, 15)).map(lambda t: [t[0]] * t[1])
    return st.lists(segment, min_size=1, max_size=8).map(lambda s: [x for seg in s for x in seg])


def fill(ctx: SafetyContext, step: Step) -> None:
    """Write one step into the context, as the loop would."""
    v = np.array(step.velocity)
    if step.poison is not None and step.poison[0] == "velocity":
        v[step.poison[1] % 3] = step.poison[2]
    ctx.command.cart_velocity[:] = v
    if step.joint_noise is None or step.motor_noise is None:
        with np.errstate(all="ignore"):  # inf * 0 in an image is a NaN: it trips, as it should
            ctx.command.joint_velocity[:] = JOINT_PER_CART @ v
            ctx.command.motor_velocity[:] = MOTOR_PER_CART @ v
    else:
        ctx.command.joint_velocity[:] = step.joint_noise
        ctx.command.motor_velocity[:] = step.motor_noise
    ctx.measured_position[:] = START + np.array(step.measured)
    ctx.commanded_position[:] = START + np.array(step.commanded)
    ctx.force[:] = step.force
    ctx.joint_positions[:] = step.joints
    ctx.dt = step.dt
    flag = {
        name: (rare[roll % len(rare)] if isinstance(rare, tuple) else rare)
        if roll < rate
        else usual
        for (name, (rare, usual, rate)), roll in zip(FLAG_RATES.items(), step.flags, strict=True)
    }
    ctx.sensor_fresh, ctx.sensor_ok = bool(flag["sensor_fresh"]), bool(flag["sensor_ok"])
    ctx.driver_fault, ctx.driver_reason = bool(flag["driver_fault"]), "test"
    ctx.overrun, ctx.skipped = bool(flag["overrun"]), int(flag["skipped"])
    ctx.in_contact, ctx.force_phase = bool(flag["in_contact"]), bool(flag["force_phase"])
    ctx.adapt_at_bound[:] = bool(flag["at_bound"])
    if step.poison is not None:
        _poison(ctx, *step.poison)


def _poison(ctx: SafetyContext, field: str, index: int, value: float) -> None:
    """Write a special value into one element of one field."""
    if field == "dt":
        ctx.dt = value
        return
    target = {
        "velocity": ctx.command.cart_velocity,
        "joint": ctx.command.joint_velocity,
        "motor": ctx.command.motor_velocity,
        "measured": ctx.measured_position,
        "commanded": ctx.commanded_position,
        "force": ctx.force,
        "joints": ctx.joint_positions,
    }[field]
    target[index % target.shape[0]] = value


def assert_within_limits(ctx: SafetyContext, previous: np.ndarray, dt: float) -> None:
    """The output meets every static limit and the acceleration limit against ``previous``."""
    command = ctx.command
    assert command.is_finite()
    assert np.linalg.norm(command.cart_velocity) <= SPEED * (1 + RTOL)
    assert (np.abs(command.motor_velocity) <= MOTOR_MAX * (1 + RTOL)).all()
    change = np.linalg.norm(command.cart_velocity - previous)
    assert change <= ACCEL * dt * (1 + RTOL) + 1e-15


def run_pipeline_sequence(sequence: list[Step], check_consistency: bool) -> None:
    pipeline, ctx = make_pipeline(CONFIG), nominal_context()
    previous = np.zeros(3)
    for step in sequence:
        fill(ctx, step)
        try:
            pipeline.run(ctx)
        except SafetyTrip as trip:
            assert trip.reason in reasons.TRIP_REASONS
            assert trip.category in (0, 1, 2)
            pipeline.reset()  # what start() does after a reset
            previous = np.zeros(3)
            continue
        if ctx.skipped >= CONFIG.command_ttl_slots:
            # The stall outlived the setpoints' time to live: the drives already went to zero on
            # their own, so the command the next output changes from is zero, not the last one.
            previous = np.zeros(3)
        assert_within_limits(ctx, previous, step.dt)
        if check_consistency:
            assert consistent(ctx, rtol=1e-7)
        previous = ctx.command.cart_velocity.copy()


@PROPERTY
@given(steps(independent=False))
def test_pipeline_output_respects_every_limit_and_keeps_the_motion_consistent(
    sequence: list[Step],
) -> None:
    """With joint and motor commands that are images of the tool velocity: every output is finite,
    within the speed, motor and acceleration limits, and still the same motion on all three levels
    (the limits only scale or blend the whole command); otherwise a known trip is raised."""
    run_pipeline_sequence(sequence, check_consistency=True)


@PROPERTY
@given(steps(independent=True))
def test_pipeline_output_respects_every_limit_with_unrelated_motor_commands(
    sequence: list[Step],
) -> None:
    """With arbitrary joint and motor vectors (a broken robot step), the output still meets every
    limit or a known trip is raised."""
    run_pipeline_sequence(sequence, check_consistency=False)


OPERATIONS = st.sampled_from(["cycle"] * 12 + ["start", "stop", "reset"])


@PROPERTY
@given(steps(independent=False), st.lists(OPERATIONS, min_size=40, max_size=40))
def test_supervisor_never_sends_a_command_outside_the_limits(
    sequence: list[Step], operations: list[str]
) -> None:
    """Through the supervisor, with starts, stops and resets in between: what reaches a driver is
    always finite and within the speed and motor limits, zero unless RUNNING or STOPPING, never
    faster than the cycle before while stopping, and zero whenever the drives are off."""
    supervisor, ctx = make_supervisor(CONFIG), nominal_context()
    last_sent = 0.0
    for step, operation in zip(sequence, operations, strict=False):
        if operation == "start" and supervisor.state is SupervisorState.IDLE:
            supervisor.start()
        elif operation == "stop":
            supervisor.stop()
        elif operation == "reset" and supervisor.state is SupervisorState.FAULT:
            supervisor.reset(lambda reason: None)
        fill(ctx, step)
        supervisor.guard(ctx)
        command = ctx.command
        sent = float(np.linalg.norm(command.cart_velocity))
        assert command.is_finite()
        assert sent <= SPEED * (1 + RTOL)
        assert (np.abs(command.motor_velocity) <= MOTOR_MAX * (1 + RTOL)).all()
        state = supervisor.state
        if state not in (SupervisorState.RUNNING, SupervisorState.STOPPING):
            assert command.is_zero()
        if not supervisor.drives_enabled:
            assert command.is_zero()
        if state is SupervisorState.STOPPING:
            assert sent <= last_sent * (1 + RTOL)
        last_sent = sent
        assert supervisor.record.state == state.value
