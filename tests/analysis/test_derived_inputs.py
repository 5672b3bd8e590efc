"""Replay inputs logged as XOR residuals against the drivers' conversions; derived signals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from irb6_hil.analysis.loader import load_log
from irb6_hil.composition import load_config
from irb6_hil.record.derived import LazyColumns, robot_model
from irb6_hil.record.replay_inputs import conversions_at, rebuild_period, rebuild_wrench
from irb6_hil.record.signals import CARTESIAN, COMMAND, JOINTS, MOTORS, SENSOR, TIMING
from irb6_hil.robot.motors import MotorMap
from irb6_hil.runtime.cycle_factory import offline_cycle
from irb6_hil.units import apply_xor, counts_to_wrench, xor_bits


def _run(config_dir: Path, directory: Path) -> tuple[Path, dict[str, list[Any]]]:
    """300 cycles of the paper task on sim-daq, a tare at cycle 5; what the loop saw per cycle."""
    config = load_config(config_dir / "sim.yaml", [f"record.directory={directory}"])
    cycle, stepper = offline_cycle(config)
    seen: dict[str, list[Any]] = {"joints": [], "motors": [], "wrench": []}
    cycle.open()
    assert cycle.drivers is not None
    sensor, actuator = cycle.drivers.force_sensor, cycle.drivers.actuator
    reads = (sensor.read, actuator.read)

    def sensor_read() -> Any:
        sample = reads[0]()
        seen["wrench"].append(sample.wrench.copy())
        return sample

    def actuator_read() -> Any:
        state = reads[1]()
        seen["motors"].append(state.position_rad.copy())
        return state

    sensor.read, actuator.read = sensor_read, actuator_read  # type: ignore[method-assign]
    try:
        for k in range(300):
            if k == 5:
                cycle.command("tare", {})
            if k == 10:
                cycle.command("start", {})
            stepper.step()
            seen["joints"].append(cycle.pose.joints_rad.copy())
        assert cycle.recorder is not None
        run_dir = cycle.recorder.run_dir
    finally:
        cycle.close()
    return run_dir, seen


def test_sim_daq_residuals_are_zero_and_rebuild_the_drivers_floats(
    config_dir: Path, tmp_path: Path
) -> None:
    """sim-daq converts counts as irb6_hil.units does: every residual of the wrench and the
    motor angles is zero, the period is the nominal one, and the wrench and motor angles rebuilt
    from the counts equal the driver's bits, across a tare that changes the offset; the logged
    joint angles equal the loop's and the motor map of the rebuilt motor angles to within half
    their 1 urad digit."""
    run_dir, seen = _run(config_dir, tmp_path)
    run = load_log(run_dir)
    sensor, motors, timing = run.channels[SENSOR], run.channels[MOTORS], run.channels[TIMING]
    assert not sensor["wrench_residual"].any()
    assert not motors["position_residual"].any()
    # sim-daq is a simulated plant: the loop's period is the nominal one in whole nanoseconds,
    # which on-time wake-ups predict exactly.
    assert not timing["period_residual"][1:].any()
    wake = timing["deadline"] + timing["wake_latency"]
    periods = rebuild_period(wake, timing["period_residual"])
    assert (periods[1:] == round(1e9 / 120) / 1e9).all()
    events = [(e.log_time_ns, e.message) for e in run.events if e.name == "sensor_conversion"]
    assert len(events) == 2  # the first cycle and after the tare
    scale, offset = conversions_at(sensor["log_time_ns"], events)
    wrench = rebuild_wrench(sensor["counts"], sensor["wrench_residual"], scale, offset)
    assert wrench.tobytes() == np.array(seen["wrench"]).tobytes()
    assert motors["position"].tobytes() == np.array(seen["motors"]).tobytes()
    joints = run.channels[JOINTS]
    assert np.abs(joints["position"] - np.array(seen["joints"])).max() < 5e-7
    from_counts = MotorMap(robot_model(run.metadata["config"]["json"])).motors_to_joints(
        motors["position"]
    )
    assert np.abs(joints["position"] - from_counts).max() < 5e-7
    assert np.isfinite(joints["velocity"]).all()
    assert run.channels[CARTESIAN]["velocity"].shape == (300, 3)
    offset = int(run.metadata["irb6-hil"]["log_time_offset_ns"])
    assert np.array_equal(timing["deadline"] + offset, timing["log_time_ns"])  # one offset a run
    command = run.channels[COMMAND]
    assert np.array_equal(command["motor_raw"] == command["motor"], command["motor_clamp"] == 0)


def test_residual_of_a_float_not_from_counts_is_its_bits() -> None:
    """A driver float that is not the conversion of its counts is carried exactly by the XOR."""
    rng = np.random.default_rng(3)
    counts = rng.integers(-30000, 30000, size=(50, 6))
    scale, offset = rng.uniform(0.001, 0.01, 6), rng.normal(size=6)
    actual = rng.normal(size=(50, 6))
    actual[7, 2] = np.nan
    residual = xor_bits(actual, counts_to_wrench(counts, scale, offset)).reshape(50, 12)
    rebuilt = apply_xor(counts_to_wrench(counts, scale, offset), residual)
    assert rebuilt.tobytes() == actual.tobytes()
    exact = counts_to_wrench(counts, scale, offset)
    assert not xor_bits(exact, counts_to_wrench(counts, scale, offset)).any()


def test_lazy_columns_compute_on_first_read_of_a_missing_column() -> None:
    """Columns already there are read without computing; a missing one or iteration computes the
    deferred ones once."""
    calls: list[int] = []

    def compute() -> dict[str, np.ndarray]:
        calls.append(1)
        return {"velocity": np.ones(3)}

    columns = LazyColumns({"log_time_ns": np.arange(3)})
    columns.defer(compute)
    assert columns["log_time_ns"].size == 3
    assert calls == []
    assert "velocity" in columns
    assert sorted(columns) == ["log_time_ns", "velocity"]
    assert calls == [1]
