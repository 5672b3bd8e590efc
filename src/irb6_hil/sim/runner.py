"""Run the paper's experiment in simulation as fast as the CPU allows.

The cycle is the daemon's order: read the sensor -> task -> controller -> plant. Every cycle's
signals land in preallocated arrays (:class:`SimTrace`), from which the metrics are computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from irb6_hil.analysis.metrics import MetricsInput, PaperMetrics, compute_metrics
from irb6_hil.config.schema import Irb6Config
from irb6_hil.control.controller import AdaptiveImpedanceController
from irb6_hil.sim.cartesian_plant import CartesianPlant
from irb6_hil.sim.joint_chain import JointChainPlant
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
    phase: npt.NDArray[np.str_]

    def metrics_input(self, force_setpoint_z_n: float) -> MetricsInput:
        """The view of this trace that the metrics need."""
        return MetricsInput(
            time_s=self.time_s,
            force_n=self.force_n,
            force_setpoint_z_n=force_setpoint_z_n,
            phase=self.phase,
            engaged_z=self.engaged[:, 2],
        )


def expected_duration_s(config: Irb6Config) -> float:
    """An upper bound on how long the task can take, for preallocating the trace."""
    task = config.task
    approach = task.approach_max_distance_m / task.approach_speed_m_per_s
    slide = task.slide_distance_m / task.slide_speed_m_per_s + 2.0 * task.slide_ramp_s
    retract = task.retract_distance_m / task.retract_speed_m_per_s + 0.2
    return approach + task.settle_s + slide + retract + TAIL_S + 1.0


def _allocate(cycles: int) -> SimTrace:
    def triple() -> FloatArray:
        return np.zeros((cycles, 3))

    return SimTrace(
        time_s=np.zeros(cycles),
        position_m=triple(),
        force_true_n=triple(),
        force_n=triple(),
        xc_m=triple(),
        xr_m=triple(),
        path_m=triple(),
        e_n=triple(),
        em_n=triple(),
        f_m=triple(),
        kp=triple(),
        kd=triple(),
        engaged=np.zeros((cycles, 3), dtype=bool),
        phase=np.full(cycles, Phase.IDLE.value, dtype="<U8"),
    )


def _truncate(trace: SimTrace, cycles: int) -> SimTrace:
    fields = {name: getattr(trace, name)[:cycles] for name in SimTrace.__slots__}
    return SimTrace(**fields)


def run_experiment(config: Irb6Config) -> SimTrace:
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
    trace = _allocate(max_cycles)
    tail_cycles = round(TAIL_S / dt)
    end_cycle = max_cycles
    cycle = 0
    while cycle < end_cycle:
        time_s = cycle * dt
        force_true = plant.true_force()
        force = plant.measure_force(force_true)
        setpoint = task.update(time_s, controller.out.engaged, controller.out.xc)
        out = controller.update(force, setpoint, dt)
        trace.time_s[cycle] = time_s
        trace.position_m[cycle] = plant.position
        trace.force_true_n[cycle] = force_true
        trace.force_n[cycle] = force
        trace.xc_m[cycle] = out.xc
        trace.xr_m[cycle] = out.xr
        trace.path_m[cycle] = setpoint.path_position
        trace.e_n[cycle] = out.e
        trace.em_n[cycle] = out.em
        trace.f_m[cycle] = out.f
        trace.kp[cycle] = out.kp
        trace.kd[cycle] = out.kd
        trace.engaged[cycle] = out.engaged
        trace.phase[cycle] = task.phase.value
        plant.step(out.xc, out.xc_dot)
        cycle += 1
        if task.finished and end_cycle == max_cycles:
            end_cycle = min(max_cycles, cycle + tail_cycles)
    return _truncate(trace, cycle)


def experiment_metrics(config: Irb6Config, trace: SimTrace) -> PaperMetrics:
    """The paper metrics of a simulated run, from the force as a log would store it.

    Rounding the force to the log's resolution first (1 mN) makes ``analyze`` on the run's log
    (``sim --record``) print exactly these numbers; it changes them by far less than they show.
    """
    from irb6_hil.record.codec import quantize

    series = trace.metrics_input(config.task.force_setpoint_n)
    quantized = MetricsInput(
        time_s=series.time_s,
        force_n=quantize("sensor_wrench", series.force_n),
        force_setpoint_z_n=series.force_setpoint_z_n,
        phase=series.phase,
        engaged_z=series.engaged_z,
    )
    return compute_metrics(quantized)
