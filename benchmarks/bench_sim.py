"""Issue 2 benchmark: the flat experiment's speed and the controller's own cost per cycle.

* simulated seconds per wall-clock second of ``run_experiment`` on config/paper-flat.yaml (one
  process, one core), best of several repetitions and the median;
* ``AdaptiveImpedanceController.update`` per cycle in contact (force axis engaged, adapting),
  median and p99 over many cycles, timed one call at a time with perf_counter_ns.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from irb6_hil.config import load_config
from irb6_hil.control.controller import AdaptiveImpedanceController, ControlSetpoint
from irb6_hil.sim.runner import run_experiment

REPO = Path(__file__).resolve().parents[1]


def sim_speed(repetitions: int, chain: str) -> tuple[float, float, int]:
    """(best, median) simulated/wall ratio and the cycle count of the flat experiment."""
    config = load_config(REPO / "config" / "paper-flat.yaml", [f"plant.chain={chain}"])
    ratios = []
    cycles = 0
    for _ in range(repetitions):
        started = time.perf_counter()
        trace = run_experiment(config)
        wall = time.perf_counter() - started
        cycles = trace.time_s.size
        ratios.append(cycles / config.runtime.rate_hz / wall)
    return max(ratios), statistics.median(ratios), cycles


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
    best_c, median_c, cycles = sim_speed(reps, "cartesian")
    best_j, median_j, _ = sim_speed(max(2, reps // 3), "joint")
    ctrl_median, ctrl_p99 = controller_cost(2_000 if args.quick else 50_000)
    rows = [
        ("flat experiment, Cartesian chain: simulated s per wall s (best / median)",
         f"{best_c:.0f}x / {median_c:.0f}x", f"{cycles} cycles"),
        ("flat experiment, full joint chain: simulated s per wall s (best / median)",
         f"{best_j:.0f}x / {median_j:.0f}x", ""),
        ("controller update per cycle, median / p99", f"{ctrl_median:.1f} / {ctrl_p99:.1f} us", ""),
    ]  # fmt: skip
    machine = f"{platform.processor() or platform.machine()}, Python {platform.python_version()}"
    lines = [
        f"# bench_sim results ({time.strftime('%Y-%m-%d')}, {machine})",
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
