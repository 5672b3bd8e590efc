"""Cost of one cycle of the robot path, and of one joint-plant step.

The robot path per cycle is what the loop runs between reading the encoders and writing the motor
setpoints: encoder counts -> joints, then ``PositionLoop.update`` (forward kinematics and task
Jacobian, damped least-squares solve, motor map, limits). Measured with ``time.perf_counter_ns``
around each call over 20,000 cycles along a sliding path (the poses change every cycle), after a
warm-up, with the garbage collector disabled as the daemon runs it. Writes
``benchmarks/results_robot.md``.

Run: ``.venv/bin/python -m benchmarks.bench_robot`` (or ``benchmarks/bench_robot.py``).
"""

from __future__ import annotations

import argparse
import datetime as dt
import gc
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from irb6_hil.robot import LimitOutcome, PositionLoop, RobotConfig
from irb6_hil.sim.config import PlantConfig
from irb6_hil.sim.joint_plant import JointPlant

CYCLES = 20_000
WARMUP = 1_000
DT_S = 1.0 / 120.0
RESULTS = Path(__file__).resolve().parent / "results_robot.md"


def _percentiles(samples_ns: np.ndarray) -> tuple[float, float, float]:
    us = samples_ns / 1000.0
    return float(np.median(us)), float(np.percentile(us, 99)), float(us.max())


def _time(fn: Callable[[int], object], cycles: int) -> np.ndarray:
    for i in range(WARMUP):
        fn(i)
    samples = np.empty(cycles, dtype=np.int64)
    clock = time.perf_counter_ns
    gc.disable()
    try:
        for i in range(cycles):
            start = clock()
            fn(i)
            samples[i] = clock() - start
    finally:
        gc.enable()
    return samples


def measure(cycles: int = CYCLES) -> dict[str, tuple[float, float, float]]:
    """Median, p99 and max in microseconds of each measured piece."""
    robot = RobotConfig()
    plant = JointPlant(robot, PlantConfig(), DT_S, np.array([0.67, -0.15, 0.6]))
    loop = PositionLoop(robot)
    kin, motor_map, solver = loop.kinematics, loop.motor_map, loop.kinematics.inverse_solver
    # A recorded trajectory: the position loop slides the tool along +y at 100 mm/s.
    n = cycles + WARMUP
    counts = np.empty((n, 5), dtype=np.int64)
    targets = np.empty((n, 3))
    velocity = np.array([0.0, 0.1, 0.0])
    q = np.zeros(5)
    for i in range(n):
        counts[i] = plant.encoder_counts()
        targets[i] = (0.67, -0.15 + 0.1 * i * DT_S % 0.3, 0.6)
        motor_map.counts_to_joints_into(counts[i], q)
        plant.step(loop.update(q, targets[i], velocity).motor_velocity_rad_s)
    joints = motor_map.counts_to_joints(counts)

    def robot_path(i: int) -> object:
        motor_map.counts_to_joints_into(counts[i], q)
        return loop.update(q, targets[i], velocity)

    task, jac = np.zeros(5), kin.new_jacobian_buffer()
    jacobians = kin.jacobian(joints)
    manipulability = kin.manipulability(joints)
    rhs = np.tile([0.0, 0.1, 0.0, 0.0, 0.0], (n, 1))
    out = np.zeros(5)
    motor_jac = motor_map.new_jacobian_buffer()
    position, rotation = np.zeros(3), np.zeros((3, 3))
    # a pose 3 cm from axis 1, where the damping is active (the np.linalg.solve branch)
    phi2 = np.radians(120.0)
    q_sing = np.array(
        [0.0, phi2, -np.arccos((0.03 - kin.a2 * np.cos(phi2)) / kin.a3), -np.pi / 2, 0]
    )
    jac_sing, w_sing = kin.jacobian(q_sing), float(kin.manipulability(q_sing))
    qdot, mdot, outcome = np.zeros(5), np.zeros(5), LimitOutcome()
    mdots = np.einsum("nij,j->ni", motor_map.jacobian(joints), np.full(5, 0.5))

    def limit(i: int) -> None:
        qdot.fill(0.5)
        mdot[:] = mdots[i]
        loop.limits.apply_into(joints[i], qdot, mdot, outcome)

    pieces: dict[str, Callable[[int], object]] = {
        "robot path (encoders -> joints + PositionLoop.update)": robot_path,
        "PositionLoop.update alone": lambda i: loop.update(joints[i], targets[i], velocity),
        "  FK + task Jacobian (evaluate_into)": lambda i: kin.evaluate_into(joints[i], task, jac),
        "  damped solve (solve_into)": lambda i: solver.solve_into(
            jacobians[i], rhs[i], float(manipulability[i]), out
        ),
        "  damped solve, damping active (w = 0.0012 < w0)": lambda i: solver.solve_into(
            jac_sing, rhs[i], w_sing, out
        ),
        "  motor Jacobian (jacobian_into)": lambda i: motor_map.jacobian_into(joints[i], motor_jac),
        "  limits (apply_into)": limit,
        "encoders -> joints (counts_to_joints_into)": lambda i: motor_map.counts_to_joints_into(
            counts[i], q
        ),
        "sensor pose for the force pipeline (sensor_pose_into)": lambda i: kin.sensor_pose_into(
            joints[i], position, rotation
        ),
    }
    results = {name: _percentiles(_time(fn, cycles)) for name, fn in pieces.items()}
    setpoints = np.zeros(5)
    results["JointPlant.step (simulator, not on the robot PC)"] = _percentiles(
        _time(lambda i: plant.step(setpoints), cycles)
    )
    return results


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text(encoding="ascii").split()[:3])
    except OSError:
        return "unknown"


def _machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return platform.processor() or platform.machine()
    return "\n".join(out.splitlines()[:10])


def write_results(results: dict[str, tuple[float, float, float]], cycles: int = CYCLES) -> str:
    """Write the results table to ``results_robot.md`` and return it."""
    lines = [
        "# Robot path benchmark",
        "",
        f"Date: {dt.datetime.now(dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}. "
        f"Python {platform.python_version()}, numpy {np.__version__}. "
        f"{cycles} timed cycles after {WARMUP} warm-up, GC disabled, `time.perf_counter_ns` "
        "around each call, poses from a 100 mm/s slide on the joint plant. "
        "Produced by `benchmarks/bench_robot.py`.",
        "",
        "| piece | median (us) | p99 (us) | max (us) |",
        "|---|---:|---:|---:|",
    ]
    for name, (median, p99, worst) in results.items():
        lines.append(f"| {name} | {median:.1f} | {p99:.1f} | {worst:.1f} |")
    lines += [
        "",
        "The loop period at 120 Hz is 8333 us. The max column includes interference from other",
        "processes on this shared 2-core machine and is not a worst-case bound; load average",
        f"when the run ended: {_load()}. The indented rows are parts of `PositionLoop.update`",
        "(the limits row includes refilling its inputs).",
        "",
        "Machine (`lscpu | head`):",
        "",
        "```",
        _machine(),
        "```",
        "",
    ]
    text = "\n".join(lines)
    RESULTS.write_text(text, encoding="utf-8")
    return text


def main(argv: list[str] | None = None) -> int:
    """Measure, print and write the results table (``make bench`` calls this with ``[]``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=CYCLES, help="timed cycles per piece")
    args = parser.parse_args(argv)
    print(write_results(measure(args.cycles), args.cycles))
    return 0


if __name__ == "__main__":
    sys.exit(main())
