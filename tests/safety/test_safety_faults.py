"""The fault-injection schedule (sim/faults.py): parsing, validation, activation windows, one-shot
starts, surface offsets, YAML files and the random soak schedule."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

from irb6_hil.errors import ConfigError
from irb6_hil.sim.faults import (
    CONSUMER_KINDS,
    FAULT_KINDS,
    KIND_SPECS,
    FaultConfig,
    FaultSchedule,
    faults_from_mapping,
    load_fault_file,
    parse_fault_spec,
    parse_fault_specs,
    random_schedule,
)


def test_the_issue_examples_parse() -> None:
    """Example specs, written as parse_fault_spec's docstring writes them, parse to their faults."""
    freeze = parse_fault_spec("3.2:freeze_force:z")
    assert (freeze.at_s, freeze.kind, freeze.target, freeze.duration_s) == (
        3.2,
        "freeze_force",
        "z",
        None,
    )
    tpdo = parse_fault_spec("5+0.04:drop_tpdo:2")
    assert (tpdo.at_s, tpdo.duration_s, tpdo.target) == (5.0, 0.04, 2)
    step = parse_fault_spec("4:surface_step=0.005")
    assert (step.kind, step.value) == ("surface_step", 0.005)
    assert parse_fault_spec("1:nan_force:z").target == "z"
    assert parse_fault_spec("2:stall_cycle=30").value == 30.0
    assert parse_fault_spec("6:encoder_glitch:3=-200").value == -200.0


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("3.2:freeze", "unknown kind 'freeze'; known: freeze_force"),
        ("3.2", "expected AT"),
        ("x:freeze_force", "AT 'x' is not a number"),
        ("nan:freeze_force", "finite"),
        ("1:drop_tpdo", "needs a target"),
        ("1:drop_tpdo:z", "motor axis number"),
        ("1:freeze_force:w", "one of x, y, z"),
        ("1+0.5:surface_step", "happens once: duration_s does not apply"),
        ("1:surface_step:z", "takes no target"),
        ("1:drive_fault:2=3", "takes no value"),
        ("1:surface_drop=2", "outside"),
        ("1:drop_sensor_sample=1.5", "whole number"),
        ("-1:surface_drop", "at_s"),
        ("1+0:drop_tpdo:2", "duration_s"),
    ],
)
def test_bad_specs_are_refused_with_a_clear_message(spec: str, message: str) -> None:
    """A malformed or inconsistent spec is a ConfigError that names the spec and the problem."""
    with pytest.raises(ConfigError) as err:
        parse_fault_spec(spec)
    assert message in str(err.value)
    assert repr(spec) in str(err.value)


def test_spec_round_trips() -> None:
    """Fault.spec() writes a spec that parses back to the same resolved fault."""
    schedule = parse_fault_specs(
        "3.2:freeze_force:z, 5+0.04:drop_tpdo:2, 4:surface_drop=0.01,"
        " 7+0.25:force_noise_burst:x=2.5,"
        "9:heartbeat_loss"
    )
    again = parse_fault_specs(list(schedule.specs()))
    assert again.faults == schedule.faults
    assert schedule.specs()[1] == "5+0.04:drop_tpdo:2"


def test_defaults_are_resolved_per_kind() -> None:
    """Omitted values and durations take the kind's defaults; windows without one last forever."""
    schedule = parse_fault_specs(
        ["5:drop_tpdo:2", "1:freeze_force", "2:surface_drop", "3:stall_cycle"]
    )
    tpdo, freeze, drop, stall = schedule.faults
    assert tpdo.end_s == pytest.approx(5.04)
    assert freeze.end_s == math.inf and freeze.target is None and freeze.axis_index is None
    assert drop.value == 0.010 and drop.one_shot and drop.end_s == drop.start_s
    assert stall.value == 30.0
    assert tpdo.axis_index == 1
    assert parse_fault_specs("1:nan_force:y").faults[0].axis_index == 1


def test_active_windows_are_half_open_and_may_overlap() -> None:
    """active(t) holds every windowed fault with start <= t < end, in start order."""
    schedule = parse_fault_specs(
        ["1+1:freeze_force:z", "1.5+1:drop_tpdo:2", "2:surface_step", "3:nan_force:x"]
    )
    freeze, tpdo, _, nan = schedule.faults

    def kinds(t: float) -> list[str]:
        return [f.kind for f in schedule.active(t)]

    assert kinds(0.999) == []
    assert kinds(1.0) == ["freeze_force"]
    assert kinds(1.5) == ["freeze_force", "drop_tpdo"]
    assert kinds(2.0) == ["drop_tpdo"]  # the freeze ended; the surface step is one-shot
    assert kinds(2.5) == []
    assert kinds(3.0) == ["nan_force"]
    assert kinds(1e9) == ["nan_force"]
    assert schedule.active(1.7) == (freeze, tpdo)
    assert nan.active_at(100.0) and not freeze.active_at(2.0)


def test_each_start_is_reported_in_exactly_one_cycle() -> None:
    """Stepping time at 120 Hz, started_between(t_prev, t) returns each fault exactly once, in the
    cycle whose interval holds its start."""
    schedule = random_schedule(seed=3, duration_s=60.0, mean_interval_s=2.0)
    seen: list[int] = []
    dt = 1.0 / 120.0
    for k in range(int(61.0 / dt)):
        t0, t1 = k * dt, (k + 1) * dt
        for fault in schedule.started_between(t0, t1):
            assert t0 <= fault.start_s < t1
            seen.append(fault.index)
    assert sorted(seen) == list(range(len(schedule)))
    assert schedule.started_between(100.0, 200.0) == ()


def test_surface_offset_sums_steps_and_drops() -> None:
    """surface_offset_m(t) is the sum of steps (+) and drops (-) started by t."""
    schedule = parse_fault_specs(["1:surface_step=0.005", "2:surface_drop=0.010", "0.5:nan_force"])
    assert schedule.surface_offset_m(0.9) == 0.0
    assert schedule.surface_offset_m(1.0) == pytest.approx(0.005)
    assert schedule.surface_offset_m(5.0) == pytest.approx(-0.005)


def test_only_keeps_a_consumers_kinds() -> None:
    """only(kinds) filters once; an unknown kind is refused with the known ones listed."""
    schedule = parse_fault_specs(["1:nan_force:z", "2:drop_tpdo:1", "3:drive_fault:4"])
    drives = schedule.only(CONSUMER_KINDS["drives"])
    assert [f.kind for f in drives.faults] == ["drop_tpdo", "drive_fault"]
    assert drives.active(2.01)[0].kind == "drop_tpdo"
    assert schedule.only(CONSUMER_KINDS["sensor"]).active(1.0)[0].kind == "nan_force"
    with pytest.raises(ConfigError, match="known: freeze_force"):
        schedule.only({"bogus"})


def test_every_kind_has_a_spec_and_exactly_one_consumer() -> None:
    """The kind table covers every kind, and each kind has one consumer."""
    assert set(KIND_SPECS) == set(FAULT_KINDS)
    consumers = [kind for kinds in CONSUMER_KINDS.values() for kind in kinds]
    assert sorted(consumers) == sorted(FAULT_KINDS)


def test_yaml_file_with_a_faults_list(tmp_path: Path) -> None:
    """A YAML file's ``faults:`` list loads; an error names the file and the key path."""
    good = tmp_path / "faults.yaml"
    good.write_text(
        "faults:\n"
        "  - {at_s: 3.2, kind: freeze_force, target: z}\n"
        "  - {at_s: 5, kind: drop_tpdo, target: 2, duration_s: 0.04}\n"
        "  - {at_s: 6, kind: surface_drop, value: 0.01}\n"
    )
    schedule = load_fault_file(good)
    assert [f.kind for f in schedule.faults] == ["freeze_force", "drop_tpdo", "surface_drop"]
    assert schedule.configs[1] == FaultConfig(at_s=5.0, kind="drop_tpdo", target=2, duration_s=0.04)
    bad = tmp_path / "bad.yaml"
    bad.write_text("faults:\n  - {at_s: 1, kind: freeze_force}\n  - {at_s: 2, kind: melt}\n")
    with pytest.raises(ConfigError) as err:
        load_fault_file(bad)
    assert str(bad) in str(err.value) and "faults.1.kind" in str(err.value)
    with pytest.raises(ConfigError, match="unknown key"):
        faults_from_mapping({"faults": [{"at_s": 1, "kind": "nan_force", "axis": "z"}]}, "x")
    with pytest.raises(ConfigError, match="at_s"):
        faults_from_mapping({"faults": [{"at_s": "1", "kind": "nan_force"}]}, "x")


def test_random_schedule_is_reproducible_and_valid() -> None:
    """The same seed gives the same schedule; another seed another; every fault validates, starts
    after first_s, stays within the run and uses only the requested kinds."""
    a = random_schedule(seed=11, duration_s=600.0)
    b = random_schedule(seed=11, duration_s=600.0)
    c = random_schedule(seed=12, duration_s=600.0)
    assert a.specs() == b.specs()
    assert a.specs() != c.specs()
    assert 20 <= len(a) <= 60  # about one fault per 20 s
    starts = [f.start_s for f in a.faults]
    assert starts == sorted(starts) and starts[0] == 5.0 and starts[-1] < 600.0
    assert min(b - a for a, b in itertools.pairwise(starts)) >= 10.0 - 1e-3
    assert len({f.kind for f in a.faults}) >= 8  # a mix of kinds, not one
    for fault in a.faults:
        parse_fault_spec(fault.spec())  # every random fault is a valid spec
    some = random_schedule(seed=1, duration_s=300.0, kinds=["surface_drop", "nan_force"])
    assert {f.kind for f in some.faults} <= {"surface_drop", "nan_force"}
    with pytest.raises(ConfigError):
        random_schedule(seed=1, duration_s=10.0, kinds=["melt"])


def test_an_empty_schedule_is_cheap_and_quiet() -> None:
    """No faults: nothing is ever active or started, the surface never moves."""
    schedule = FaultSchedule()
    assert len(schedule) == 0
    assert schedule.active(1.0) == ()
    assert schedule.started_between(0.0, 1e9) == ()
    assert schedule.surface_offset_m(10.0) == 0.0
