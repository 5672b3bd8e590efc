"""The fast path of `irb6-hil sim --path fast`: the controller straight on a simulated plant.

The cycle keeps the daemon's order (read the sensor -> task -> controller -> plant) but has no
sensing pipeline, safety layer or drivers, so it never trips; it is for sweeps, and
tests/sim/test_sim_paths.py keeps its metrics on the paper tasks close to the daemon's path
(:mod:`irb6_hil.runtime.offline_sim`), which `sim` runs by default. Every cycle's signals land
in preallocated arrays (:class:`SimTrace`), from which the metrics are computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from irb6_hil.control.controller import AdaptiveImpedanceController
from irb6_hil.jit import njit
from irb6_hil.metrics import MetricsInput, PaperMetrics, compute_metrics
from irb6_hil.sim.cartesian_plant import CartesianPlant
from irb6_hil.sim.joint_chain import JointChainPlant
from irb6_hil.sim.sensor_model import COUNT_LIMIT, JR3_COUNTS_FULL_SCALE
from irb6_hil.sim.settings import SimSettings
from irb6_hil.task.runner import Phase, TaskRunner

FloatArray = npt.NDArray[np.float64]

TAIL_S = 0.5  # keep simulating this long after the task ends, to show the retract settle


@dataclass(slots=True)
class SimTrace:
    """Per-cycle signals of a simulated run (arrays of shape (n,) or (n, 3))."""

    time_s: FloatArray
    position_m: FloatArray
    force_true_n: FloatArray
    force_n: FloatArray  # as measured by the sensor model
    xc_m: FloatArray
    xr_m: FloatArray
    path_m: FloatArray
    e_n: FloatArray
    em_n: FloatArray
    f_m: FloatArray
    kp: FloatArray
    kd: FloatArray
    engaged: npt.NDArray[np.bool_]
    at_bound: npt.NDArray[np.bool_]  # (n, 3, 3): [cycle, f/kp/kd, axis] held at its bound
    phase: npt.NDArray[np.str_]


def expected_duration_s(config: SimSettings) -> float:
    """An upper bound on how long the simulation runs (the task, its tail and a second's
    margin), for preallocating the trace."""
    return config.task.longest_duration_s() + TAIL_S + 1.0


# The trace buffer: one row per cycle, the time, then three columns for each of these signals
# in this order (the order of the tuple run_experiment passes to _record). The flag buffer holds
# three columns for each flag: engaged, then f, kp and kd at their bounds.
_SIGNALS = ("position_m", "force_true_n", "force_n", "xc_m", "xr_m", "path_m", "e_n", "em_n",
            "f_m", "kp", "kd")  # fmt: skip
_WIDTH = 1 + 3 * len(_SIGNALS)


_FLAGS = 4


@njit
def _record(  # noqa: PLR0917 (a kernel: positional on the hot path)
    buffer: FloatArray,
    flag_buffer: npt.NDArray[np.bool_],
    cycle: int,
    time_s: float,
    signals: tuple[FloatArray, ...],
    flags: tuple[npt.NDArray[np.bool_], ...],
) -> None:
    """Write one cycle's row: the time, then three columns per signal, in the buffer's order."""
    row = buffer[cycle]
    row[0] = time_s
    column = 1
    for signal in signals:
        for axis in range(3):
            row[column + axis] = signal[axis]
        column += 3
    column = 0
    for flag in flags:
        for axis in range(3):
            flag_buffer[cycle, column + axis] = flag[axis]
        column += 3


def _trace_from(
    buffer: FloatArray, flags: npt.NDArray[np.bool_], phase: npt.NDArray[np.str_]
) -> SimTrace:
    signals = {
        name: np.ascontiguousarray(buffer[:, 1 + 3 * i : 4 + 3 * i])
        for i, name in enumerate(_SIGNALS)
    }
    return SimTrace(
        time_s=buffer[:, 0].copy(),
        engaged=flags[:, :3].copy(),
        at_bound=flags[:, 3:].reshape(-1, 3, 3).copy(),
        phase=phase,
        **signals,
    )


def _phases(changes: list[tuple[int, Phase]], cycles: int) -> npt.NDArray[np.str_]:
    """The phase of every cycle from the cycles at which it changed."""
    phase = np.full(cycles, Phase.IDLE.value, dtype="<U8")
    for start, value in changes:
        phase[start:] = value.value
    return phase


def run_experiment(config: SimSettings) -> SimTrace:
    """Run the configured task on the Cartesian simulator and return every cycle's signals."""
    dt = 1.0 / config.runtime.rate_hz
    start = np.asarray(config.task.start_position_m, dtype=np.float64)
    plant: CartesianPlant | JointChainPlant
    if config.plant.chain == "joint":
        plant = JointChainPlant(config.robot, config.plant, dt, start)
    else:
        plant = CartesianPlant(
            config.plant, dt, start, config.robot.position_loop.position_gain_per_s
        )
    controller = AdaptiveImpedanceController(config.controller, dt)
    controller.reset(start)
    task = TaskRunner(config.task)
    task.start(0.0, start)
    max_cycles = math.ceil(expected_duration_s(config) / dt)
    buffer = np.zeros((max_cycles, _WIDTH))
    flag_buffer = np.zeros((max_cycles, 3 * _FLAGS), dtype=np.bool_)
    changes: list[tuple[int, Phase]] = []
    phase = Phase.IDLE
    tail_cycles = round(TAIL_S / dt)
    end_cycle = max_cycles
    cycle = 0
    out = controller.out
    while cycle < end_cycle:
        time_s = cycle * dt
        force_true = plant.true_force()
        force = plant.measure_force(force_true)
        setpoint = task.update(time_s, out.engaged, out.xc)
        controller.update(force, setpoint, dt)
        signals = (plant.position, force_true, force, out.xc, out.xr, setpoint.path_position,
                   out.e, out.em, out.f, out.kp, out.kd)  # fmt: skip
        flags = (out.engaged, out.f_at_bound, out.kp_at_bound, out.kd_at_bound)
        _record(buffer, flag_buffer, cycle, time_s, signals, flags)
        if task.phase is not phase:
            phase = task.phase
            changes.append((cycle, phase))
        plant.step(out.xc, out.xc_dot)
        cycle += 1
        if end_cycle == max_cycles and task.finished:
            end_cycle = min(max_cycles, cycle + tail_cycles)
    return _trace_from(buffer[:cycle], flag_buffer[:cycle], _phases(changes, cycle))


def saturated_cycles(config: SimSettings, force_n: FloatArray) -> npt.NDArray[np.bool_]:
    """Cycles at which a force channel of the simulated sensor sat at its count limit."""
    newtons_per_count = np.asarray(config.plant.sensor.full_scale_n) / JR3_COUNTS_FULL_SCALE
    counts = np.rint(force_n / newtons_per_count)
    return np.asarray(((counts >= COUNT_LIMIT - 1) | (counts <= -COUNT_LIMIT)).any(axis=1))


def surface_normal(config: SimSettings) -> tuple[float, float, float]:
    """The outward unit normal of the simulated surface (a plane rising along +y)."""
    angle = math.radians(config.plant.environment.incline_deg)
    return (0.0, -math.sin(angle), math.cos(angle))


def experiment_metrics(config: SimSettings, trace: SimTrace) -> PaperMetrics:
    """The paper metrics of a simulated run, from the force as a log would store it.

    Rounding the force to the log's resolution first (1 mN) makes ``analyze`` on the run's log
    (``sim --record``) print the same numbers; it changes them by far less than they show. The
    simulator also knows what a log does not: the true force behind the sensor (its peak) and
    the controller's own at-bound flags.
    """
    from irb6_hil.record.codec import quantize

    return compute_metrics(
        MetricsInput(
            time_s=trace.time_s,
            force_n=quantize("sensor_wrench", trace.force_n),
            force_setpoint_z_n=config.task.force_setpoint_n,
            phase=trace.phase,
            engaged_z=trace.engaged[:, 2],
            sensor_saturated=saturated_cycles(config, trace.force_n),
            force_true_n=trace.force_true_n,
            at_bound=trace.at_bound & trace.engaged[:, None, :],
            surface_normal=surface_normal(config),
        )
    )
