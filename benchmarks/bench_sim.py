"""Issue 2 benchmark: the flat experiment's speed and the controller's own cost per cycle.

* simulated seconds per wall-clock second of ``run_experiment`` on config/paper-flat.yaml (one
  process, one core), best of several repetitions and the median;
* the same run split into its setup (plant, controller with its discretisations and kernel
  warm-up, task, trace buffers) and the loop's cost per cycle;
* ``AdaptiveImpedanceController.update`` per cycle in contact (force axis engaged, adapting),
  median and p99 over many cycles, timed one call at a time with perf_counter_ns;
* numba's one-time cost per process, in fresh interpreters with an empty cache (cold: compile)
  and again with that cache (warm: load): import time and the first run_experiment.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from irb6_hil.composition import load_config
from irb6_hil.control.controller import AdaptiveImpedanceController, ControlSetpoint
from irb6_hil.sim.cartesian_plant import CartesianPlant
from irb6_hil.sim.runner import expected_duration_s, run_experiment
from irb6_hil.task.runner import TaskRunner

REPO = Path(__file__).resolve().parents[1]


def sim_speed(repetitions: int, chain: str) -> tuple[float, float, int, float, float]:
    """(best, median) simulated/wall ratio, cycle count, (best, median) wall time per run (s).

    One untimed run first: numba's once-per-process load is reported by first_run_cost.
    """
    config = load_config(REPO / "config" / "paper-flat.yaml", [f"plant.chain={chain}"])
    run_experiment(config)
    walls = []
    cycles = 0
    for _ in range(repetitions):
        started = time.perf_counter()
        trace = run_experiment(config)
        walls.append(time.perf_counter() - started)
        cycles = trace.time_s.size
    simulated = cycles / config.runtime.rate_hz
    best, median = min(walls), statistics.median(walls)
    return simulated / best, simulated / median, cycles, best, median


def setup_cost(repetitions: int) -> tuple[float, float]:
    """Best and median (us) of what run_experiment builds before its first Cartesian cycle."""
    config = load_config(REPO / "config" / "paper-flat.yaml")
    dt = 1.0 / config.runtime.rate_hz
    start = np.asarray(config.task.start_position_m, dtype=np.float64)
    gain = config.robot.position_loop.position_gain_per_s
    samples = []
    for _ in range(repetitions):
        started = time.perf_counter()
        CartesianPlant(config.plant, dt, start, gain)
        AdaptiveImpedanceController(config.controller, dt).reset(start)
        TaskRunner(config.task).start(0.0, start)
        cycles = math.ceil(expected_duration_s(config) / dt)
        np.zeros((cycles, 34)), np.zeros((cycles, 3), dtype=np.bool_)  # the trace buffers
        samples.append(time.perf_counter() - started)
    return min(samples) * 1e6, statistics.median(samples) * 1e6


_FIRST_RUN = """
import json, time
started = time.perf_counter()
from irb6_hil.composition import load_config
from irb6_hil.sim.runner import run_experiment
config = load_config("config/paper-flat.yaml")
imported = time.perf_counter()
run_experiment(config)
first = time.perf_counter()
run_experiment(config)
second = time.perf_counter()
print(json.dumps([imported - started, first - imported, second - first]))
"""


def first_run_cost() -> dict[str, list[float]]:
    """[import, first run, second run] seconds in a fresh process: cold cache, then warm."""
    results = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold", "warm"):
            output = subprocess.run(
                [sys.executable, "-c", _FIRST_RUN], cwd=REPO, env=env,
                capture_output=True, text=True, check=True,
            ).stdout  # fmt: skip
            results[label] = json.loads(output)
    return results


def controller_cost(cycles: int) -> tuple[float, float]:
    """Median and p99 of one update() in microseconds, engaged and adapting."""
    config = load_config(REPO / "config" / "paper-flat.yaml")
    dt = 1.0 / config.runtime.rate_hz
    controller = AdaptiveImpedanceController(config.controller, dt)
    setpoint = ControlSetpoint()
    setpoint.force_axes[2] = True
    setpoint.force_setpoint[2] = -40.0
    rng = np.random.default_rng(0)
    forces = np.array([0.0, 0.0, -38.0]) + rng.normal(0.0, 0.2, (cycles, 3))
    samples = np.empty(cycles)
    for index in range(cycles):
        started = time.perf_counter_ns()
        controller.update(forces[index], setpoint, dt)
        samples[index] = time.perf_counter_ns() - started
    return float(np.median(samples)) / 1e3, float(np.percentile(samples, 99)) / 1e3


def main(argv: list[str] | None = None) -> int:
    """Print and write the results table."""
    parser = argparse.ArgumentParser(prog="bench_sim")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    reps = 3 if args.quick else 15
    best_c, median_c, cycles, wall_best, wall_median = sim_speed(reps, "cartesian")
    best_j, median_j, _, _, _ = sim_speed(max(2, reps // 3), "joint")
    setup_best, setup_median = setup_cost(reps)
    loop_best = (wall_best * 1e6 - setup_best) / cycles
    loop_median = (wall_median * 1e6 - setup_median) / cycles
    ctrl_median, ctrl_p99 = controller_cost(2_000 if args.quick else 50_000)
    first = first_run_cost()
    cold, warm = first["cold"], first["warm"]
    rows = [
        (f"flat experiment, Cartesian chain: simulated s per wall s (best / median of {reps})",
         f"{best_c:.0f}x / {median_c:.0f}x",
         f"{cycles} cycles; {wall_best * 1e3:.1f} / {wall_median * 1e3:.1f} ms per run"),
        ("  of that: setup (plant, controller, task, trace buffers), best / median",
         f"{setup_best:.0f} / {setup_median:.0f} us", "once per run"),
        ("  of that: the loop per cycle (run minus setup), best / median",
         f"{loop_best:.2f} / {loop_median:.2f} us", "500x needs <= 16.7 us per cycle"),
        (f"flat experiment, full joint chain: simulated s per wall s (best / median of "
         f"{max(2, reps // 3)})", f"{best_j:.0f}x / {median_j:.0f}x", ""),
        ("controller update per cycle, median / p99", f"{ctrl_median:.1f} / {ctrl_p99:.1f} us",
         "engaged, adapting"),
        ("numba, once per process, cold cache (compile): imports / first run / second run",
         f"{cold[0]:.2f} / {cold[1]:.2f} / {cold[2]:.3f} s", "fresh interpreter, empty cache"),
        ("numba, once per process, warm cache (load): imports / first run / second run",
         f"{warm[0]:.2f} / {warm[1]:.2f} / {warm[2]:.3f} s", "the same cache, next process"),
    ]  # fmt: skip
    machine = f"{platform.processor() or platform.machine()}, Python {platform.python_version()}"
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    lines = [
        f"# bench_sim results ({time.strftime('%Y-%m-%d %H:%M')}, {machine}, load {load})",
        "",
        "| measurement | result | note |",
        "|---|---|---|",
        *[f"| {a} | {b} | {c} |" for a, b, c in rows],
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        (REPO / "benchmarks" / "results_sim.md").write_text(text + "\n")
    return 0
