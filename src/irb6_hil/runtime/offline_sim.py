"""`irb6-hil sim` on the daemon's path: the data-path cycle over simulated drivers, stepped offline.

The same :class:`~irb6_hil.runtime.cycle.DataPathCycle` as `irb6-hil run` (estimator,
controller, safety pipeline, supervisor) runs over the configuration's drivers (sim-daq by
default: the simulated A/D card in front of the joint-space plant), slot after slot on the
:class:`~irb6_hil.runtime.offline.OfflineStepper`'s simulated clock, as fast as the CPU allows.
So `sim` trips where the daemon trips and reports the metrics the daemon would. What only the
simulator knows (the true force behind the sensor, the surface's normal) is added to the metrics.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from irb6_hil.metrics import PaperMetrics, compute_metrics
from irb6_hil.record.codec import quantize
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.cycle_factory import offline_cycle
from irb6_hil.runtime.settings import CycleSettings
from irb6_hil.sim.runner import surface_normal

# Backends that never leave this process (CAN counts only on the virtual bus with its in-process
# peer: see simulated_backends).
SIMULATED_BACKENDS = frozenset({"sim-daq", "jr3-mock"})

# Cycles past the task's longest expected duration before the run is cut short (a stop ramp).
STOP_MARGIN_S = 2.0


@dataclass(frozen=True, slots=True)
class Trip:
    """One trip of the supervisor, as the daemon logs it."""

    cycle: int  # the supervisor's cycle count (1 for the first cycle)
    time_s: float  # from the first cycle, at the nominal period
    reason: str
    category: int  # IEC 60204-1 stop category
    message: str

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON values."""
        return dataclasses.asdict(self)


@dataclass(frozen=True, slots=True)
class DaemonPathRun:
    """What a run of the daemon's path gave."""

    metrics: PaperMetrics  # of the task's cycles, also when a trip ended the task early
    trips: tuple[Trip, ...]
    state: str  # the supervisor's state at the end: IDLE after the task, FAULT after a trip
    task_done: bool
    cycles: int
    log_dir: Path | None  # the MCAP run directory when recorded


def simulated_backends(config: CycleSettings) -> bool:
    """Both configured backends stay inside this process: sim-daq, jr3-mock, or CAN on
    python-can's virtual bus with the in-process bus peer playing the drives."""
    drivers = config.drivers
    can = drivers.can
    in_process_can = can.interface == "virtual" and can.in_process_peer
    return all(
        name in SIMULATED_BACKENDS or (name == "can" and in_process_can)
        for name in (drivers.force_sensor, drivers.actuator)
    )


def _for_simulation(config: CycleSettings, record_dir: Path | None) -> CycleSettings:
    """Simulated backends only (a robot's configuration gets sim-daq in place of its drivers:
    `sim` must never move a real robot); record only when asked to, and never serve the live
    view (its port is the daemon's)."""
    update: dict[str, Any] = {
        "enabled": record_dir is not None,
        "live": config.record.live.model_copy(update={"enabled": False}),
    }
    if record_dir is not None:
        update["directory"] = str(record_dir)
    sections: dict[str, Any] = {"record": config.record.model_copy(update=update)}
    if not simulated_backends(config):
        sections["drivers"] = config.drivers.model_copy(
            update={"force_sensor": "sim-daq", "actuator": "sim-daq"}
        )
    return config.model_copy(update=sections)


def run_daemon_path(
    config: CycleSettings, config_path: Path | None = None, record_dir: Path | None = None
) -> DaemonPathRun:
    """Open the data path on ``config``'s drivers, start its task, step until the task has ended
    (done, or stopped by a trip) and no motion is commanded; close. ``record_dir``: also write
    the run's MCAP log there, as the daemon does (replayable)."""
    config = _for_simulation(config, record_dir)
    rate_hz = config.runtime.rate_hz
    cycle, stepper = offline_cycle(config, config_path)
    trace = cycle.metrics_trace
    cycle.open()
    try:
        log_dir = cycle.recorder.run_dir if cycle.recorder is not None else None
        truth = _TrueForce(cycle)
        stepper.step()
        cycle.command("start", {})
        max_cycles = math.ceil((trace.capacity * cycle.period_s + STOP_MARGIN_S) * rate_hz)
        stepper.run_until(cycle.is_stopped, max_cycles, truth.before_step, truth.after_step)
        trips = tuple(_trip(fields, cycle.period_s) for fields in cycle.trips)
        series = trace.metrics_input(config.task.force_setpoint_n)
        metrics = _metrics(config, series, truth.kept())
        return DaemonPathRun(metrics, trips, cycle.state, cycle.task_done(), stepper.index, log_dir)
    finally:
        cycle.close()


class _TrueForce:
    """The plant's contact force (base frame) beside each cycle the task's metrics keep.

    The simulated sensor reads what the plant's last step left, so the true force of a cycle is
    the plant's before that cycle steps it. None where the drivers have no such plant (a bus peer
    in another process)."""

    def __init__(self, cycle: DataPathCycle) -> None:
        world = cycle.drivers.world if cycle.drivers is not None else None
        self._read = getattr(getattr(world, "plant", None), "contact_force_base", None)
        self._trace = cycle.metrics_trace
        self._values = np.full((self._trace.capacity, 3), np.nan)
        self._before = np.zeros(3)
        self._count = 0

    def before_step(self, _index: int) -> int:
        if self._read is not None:
            self._before[:] = self._read()
        return 0  # no slots skipped

    def after_step(self, _index: int) -> None:
        count = self._trace.count
        if count > self._count:
            self._count = count
            self._values[count - 1] = self._before

    def kept(self) -> np.ndarray | None:
        return self._values[: self._count].copy() if self._read is not None else None


def _trip(fields: dict[str, str | int], period_s: float) -> Trip:
    cycle = int(fields.get("cycle", 0))
    return Trip(
        cycle=cycle,
        time_s=round((cycle - 1) * period_s, 6),
        reason=str(fields.get("reason", "")),
        category=int(fields.get("category", -1)),
        message=str(fields.get("message", "")),
    )


def _metrics(config: CycleSettings, series: Any, force_true_n: np.ndarray | None) -> PaperMetrics:
    """The task's metrics from the force as a log stores it (1 mN, so that ``analyze`` on the
    recorded run prints the same numbers), with the simulator's true force and surface."""
    return compute_metrics(
        dataclasses.replace(
            series,
            force_n=quantize("sensor_wrench", series.force_n),
            force_true_n=force_true_n,
            surface_normal=surface_normal(config),
        )
    )
