"""The fault-injection matrix: each injected fault in the paper task and its defined reaction.

Every case runs the paper's flat task through the daemon's data path (DataPathCycle on the
simulated backends, stepped offline on a simulated clock) with one scheduled fault, and checks:
which trip (or none), its stop category, how many cycles after the fault it came, that a
category 1 or 2 stop ramped the velocity to zero within 0.5 s, that no commanded Cartesian speed
ever exceeded the limit, and that no non-finite value ever reached a driver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tests.offline import CAN_VIRTUAL_BUS, open_offline_cycle

from irb6_hil.composition import load_config
from irb6_hil.composition.schema import Irb6Config
from irb6_hil.drivers.registry import Drivers, open_drivers
from irb6_hil.errors import Irb6Error
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.cycle_factory import offline_cycle
from irb6_hil.sim.faults import parse_fault_spec

FAULT_AT_S = 3.2  # in the settle phase (contact at about 1.0 s, sliding from about 3.5 s)
SLIDING_AT_S = 4.5
CAN = CAN_VIRTUAL_BUS
JR3 = ["drivers.force_sensor=jr3-mock"]


@dataclass(frozen=True)
class Case:
    """One injected fault and the reaction the safety layer must show."""

    spec: str
    trip: str | None  # expected trip reason; None: tolerated, the task completes
    category: int | None
    within_cycles: int  # the trip must come this many cycles after the fault at most
    overrides: tuple[str, ...] = ()
    also: tuple[str, ...] = ()  # other acceptable reasons (a fault that trips two ways)


MATRIX = [
    Case(f"{FAULT_AT_S}:nan_force:z", "non_finite", 1, 1),
    # just before contact: the controlled stop must not carry the approach into the table
    Case("0.9+0.05:nan_force:x", "non_finite", 1, 1),
    Case(f"{SLIDING_AT_S}+0.1:nan_force:y", "non_finite", 1, 1),
    Case(f"{FAULT_AT_S}:freeze_force:z", "sensor_fault", 1, 26),
    Case(f"{FAULT_AT_S}:drop_sensor_sample=10", "sensor_fault", 1, 2),
    Case(
        f"{FAULT_AT_S}:drop_sensor_sample=10", "sensor_stale", 1, 3, tuple(JR3), ("sensor_fault",)
    ),
    Case(f"{FAULT_AT_S}:drive_fault:1", "driver_fault", 0, 2),
    Case(f"{FAULT_AT_S}+0.2:drive_fault:3", "driver_fault", 0, 2),  # the cause ends, still latched
    Case(f"{FAULT_AT_S}+0.04:drop_tpdo:2", "driver_fault", 0, 5),
    Case(f"{FAULT_AT_S}:encoder_glitch:2=4000", "driver_error", 0, 2),
    Case(f"{FAULT_AT_S}:stall_cycle=200", "deadline_miss", 1, 1),
    Case(f"{FAULT_AT_S}:stall_cycle=30", None, None, 0),
    Case(f"{FAULT_AT_S}+0.3:force_noise_burst:z=2", None, None, 0),
    Case(f"{SLIDING_AT_S}:surface_step=0.005", "force_ceiling", 0, 3),
    Case(f"{SLIDING_AT_S}:surface_drop=0.01", "contact_lost", 2, 240),
    Case(f"{FAULT_AT_S}+1:heartbeat_loss:1", "driver_fault", 0, 50, tuple(CAN)),
    Case(f"{FAULT_AT_S}+0.1:drop_tpdo:3", "driver_fault", 0, 5, tuple(CAN)),
    Case(f"{FAULT_AT_S}:drive_fault:4", "driver_fault", 0, 3, tuple(CAN)),
    Case(f"{FAULT_AT_S}:malformed_pdo:2=3", "driver_fault", 0, 2, tuple(CAN)),
]


@dataclass
class Observation:
    """What the matrix checks, gathered cycle by cycle."""

    states: list[str] = field(default_factory=list)
    trip_cycle: int | None = None
    trip_reason: str | None = None
    trip_category: int | None = None
    max_cart_speed: float = 0.0
    speeds: list[float] = field(default_factory=list)
    down_speeds: list[float] = field(default_factory=list)  # towards the surface (-z)
    contact: list[bool] = field(default_factory=list)
    motor_peaks: list[float] = field(default_factory=list)
    written: list[np.ndarray] = field(default_factory=list)
    fault_cycle: int | None = None
    first_over_ceiling: int | None = None


def _recording_drivers(observation: Observation) -> Any:
    """A drivers factory whose actuator records every setpoint that reaches it."""

    def factory(config: Irb6Config) -> Drivers:
        drivers = open_drivers(config)
        actuator = drivers.actuator
        original = actuator.write

        def write(setpoints: Any, ttl_s: float) -> None:
            observation.written.append(np.array(setpoints, dtype=float))
            original(setpoints, ttl_s)

        actuator.write = write  # type: ignore[method-assign,assignment]
        return drivers

    return factory


def _run(config_dir: Path, tmp_path: Path, case: Case) -> tuple[Observation, DataPathCycle]:
    config = load_config(
        config_dir / "paper-flat.yaml",
        [*case.overrides, f"record.directory={tmp_path}"],
    )
    config = config.model_copy(update={"faults": (parse_fault_spec(case.spec),)})
    observation = Observation()
    cycle, stepper = offline_cycle(config, drivers_factory=_recording_drivers(observation))
    fault_at = parse_fault_spec(case.spec).at_s
    ceiling = np.array(config.safety.force_ceiling_n)

    def observe(index: int) -> None:
        record = cycle.supervisor.record
        observation.states.append(record.state)
        speed = float(np.linalg.norm(cycle.ctx.command.cart_velocity))
        observation.max_cart_speed = max(observation.max_cart_speed, speed)
        observation.speeds.append(speed)
        observation.down_speeds.append(max(0.0, -float(cycle.ctx.command.cart_velocity[2])))
        observation.contact.append(bool(cycle.controller.out.contact[2]))
        observation.motor_peaks.append(float(np.max(np.abs(cycle.ctx.command.motor_velocity))))
        if observation.fault_cycle is None and stepper.clock.elapsed_s >= fault_at:
            observation.fault_cycle = index
        over = bool(np.any(np.abs(cycle.ctx.force) > ceiling))
        if over and observation.first_over_ceiling is None:
            observation.first_over_ceiling = index
        if record.trip_reason and observation.trip_cycle is None:
            observation.trip_cycle = index
            observation.trip_reason = record.trip_reason
            last = cycle.supervisor.last_trip
            observation.trip_category = last.category if last is not None else None

    cycle.open()
    try:
        stepper.step()
        cycle.command("start", {})
        stepper.run_until(
            lambda: (
                cycle.is_stopped() and (cycle.task_done() or observation.trip_cycle is not None)
            ),
            round(20.0 * config.runtime.rate_hz),
            after_step=observe,
        )
        stepper.run_until(lambda: False, 10, after_step=observe)  # a few idle cycles after
    finally:
        cycle.close()
    return observation, cycle


@pytest.mark.parametrize(
    "case", MATRIX, ids=[f"{c.spec}{'-' + c.overrides[0] if c.overrides else ''}" for c in MATRIX]
)
def test_fault_reaction(config_dir: Path, tmp_path: Path, case: Case) -> None:
    """The injected fault leads to its defined trip, category and timing, with a safe stop."""
    observation, cycle = _run(config_dir, tmp_path, case)
    config = cycle.config
    limit = config.safety.cartesian_speed_limit_m_per_s
    assert observation.max_cart_speed <= limit * (1 + 1e-9), observation.max_cart_speed
    assert all(np.isfinite(w).all() for w in observation.written), "non-finite setpoint written"
    if case.trip is None:
        assert observation.trip_reason is None, cycle.supervisor.last_trip
        assert cycle.task_done()
        return
    assert observation.trip_reason in (case.trip, *case.also), cycle.supervisor.last_trip
    # ... and nothing else: a safe stop causes no second trip (a stop ramp pushing on into the
    # surface would add force_ceiling, for instance)
    latched = {trip.reason for trip in cycle.supervisor.latched}
    assert latched <= {case.trip, *case.also}, latched
    if observation.trip_reason == case.trip:
        assert observation.trip_category == case.category
    assert observation.fault_cycle is not None and observation.trip_cycle is not None
    delay = observation.trip_cycle - observation.fault_cycle
    if case.trip == "force_ceiling":
        # "within one cycle" of the force crossing the ceiling, whenever the step makes it do so
        assert observation.first_over_ceiling is not None
        assert observation.trip_cycle - observation.first_over_ceiling <= 1
    assert 0 <= delay <= case.within_cycles, (delay, cycle.supervisor.last_trip)
    peaks = observation.motor_peaks[observation.trip_cycle :]
    ramp_cycles = math.ceil(0.5 * config.runtime.rate_hz) + 1
    if observation.trip_category in (1, 2):
        assert max(peaks[ramp_cycles:], default=0.0) == 0.0, "not at rest 0.5 s after the trip"
    else:
        assert max(peaks[1:], default=0.0) == 0.0, "category 0 did not remove the command at once"
    assert observation.states[-1] == "FAULT"


def test_contact_lost_does_not_chase_the_surface(config_dir: Path, tmp_path: Path) -> None:
    """The surface drops away 10 mm mid-slide: from the first cycle without contact the tool
    never moves towards the lost surface faster than the re-approach speed (the slide itself is
    slowed to it within the acceleration limit), and it trips once it has gone the configured
    distance without finding the surface again."""
    case = Case(f"{SLIDING_AT_S}:surface_drop=0.01", "contact_lost", 2, 240)
    observation, cycle = _run(config_dir, tmp_path, case)
    safety = cycle.config.safety
    assert observation.fault_cycle is not None and observation.trip_cycle is not None
    lost = next(
        i for i in range(observation.fault_cycle, len(observation.contact))
        if not observation.contact[i]
    )  # fmt: skip
    chasing = observation.down_speeds[lost : observation.trip_cycle]
    assert chasing, "no cycles between losing contact and the trip"
    assert max(chasing) <= safety.contact_lost_speed_m_per_s * (1 + 1e-9)
    # The whole motion is down to the re-approach speed as fast as the acceleration limit allows.
    ramp = math.ceil(0.1 / (safety.cartesian_accel_limit_m_per_s2 / cycle.config.runtime.rate_hz))
    settled = observation.speeds[lost + ramp : observation.trip_cycle]
    assert max(settled) <= safety.contact_lost_speed_m_per_s * (1 + 1e-9)
    assert observation.trip_reason == "contact_lost"
    # It trips only after covering the distance: at the speeds it was allowed, that takes at least
    # distance / (fastest speed seen) seconds.
    seconds = (observation.trip_cycle - lost) / cycle.config.runtime.rate_hz
    assert seconds * max(observation.speeds[lost:]) >= safety.contact_lost_distance_m


def test_latched_fault_refuses_start_until_reset(config_dir: Path, tmp_path: Path) -> None:
    """After a trip, start is refused; reset is refused while the cause persists (the force
    channel still stuck), and accepted once it is gone; then start works again."""
    cycle, stepper = open_offline_cycle(
        config_dir / "paper-flat.yaml",
        [f"record.directory={tmp_path}"],
        [f"{FAULT_AT_S}+1.5:freeze_force:z"],
    )
    try:
        stepper.step()
        cycle.command("start", {})
        stepper.run_until(lambda: cycle.state == "FAULT", 2000)
        assert cycle.state == "FAULT"
        assert cycle.supervisor.last_trip is not None
        assert cycle.supervisor.last_trip.reason == "sensor_fault"
        with pytest.raises(Irb6Error, match="start refused"):
            cycle.command("start", {})
        with pytest.raises(Irb6Error, match="reset refused"):
            cycle.command("reset", {})
        assert cycle.state == "FAULT"
        stepper.run_until(lambda: stepper.clock.elapsed_s > FAULT_AT_S + 1.7, 400)
        assert cycle.command("reset", {})["state"] == "IDLE"
        assert cycle.command("start", {})["state"] == "RUNNING"
    finally:
        cycle.close()


def test_stall_writes_the_safe_command_then_resumes(config_dir: Path, tmp_path: Path) -> None:
    """A 30 ms stall mid-slide (4 slots, longer than the setpoints' time to live): the cycle after
    it writes zero (the drives already stopped on their own), the task then resumes and ends."""
    case = Case(f"{SLIDING_AT_S}:stall_cycle=30", None, None, 0)
    observation, cycle = _run(config_dir, tmp_path, case)
    assert observation.trip_reason is None and cycle.task_done()
    assert observation.fault_cycle is not None
    # written[i] is the setpoint of cycle i (every cycle writes; cycle 0 ran before start: zero)
    assert np.all(observation.written[0] == 0.0)
    after_stall = observation.written[observation.fault_cycle + 1]
    before_stall = observation.written[observation.fault_cycle - 1]
    assert np.any(before_stall != 0.0)
    assert np.all(after_stall == 0.0), after_stall
    assert np.any(observation.written[observation.fault_cycle + 6] != 0.0)
