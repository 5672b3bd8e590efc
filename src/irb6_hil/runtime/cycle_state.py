"""What the data path's parts share: the attributes :class:`~irb6_hil.runtime.cycle.DataPathCycle`
sets up and its operator commands (``cycle_commands``) and status (``cycle_status``) use.

Declarations only: the cycle's ``__init__`` gives every one of them its value. They are kept in
one place so that each part says what it reads and changes, and mypy checks that against the
cycle.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from irb6_hil.control.controller import AdaptiveImpedanceController
from irb6_hil.drivers.registry import Drivers
from irb6_hil.record import CycleRecord, Recorder
from irb6_hil.record.recorder import WriterHost
from irb6_hil.record.replay_inputs import InputResiduals
from irb6_hil.runtime.settings import CycleSettings
from irb6_hil.runtime.task_metrics import TaskMetricsTrace
from irb6_hil.safety import SafetyContext, Supervisor, SupervisorState
from irb6_hil.safety.pipeline import LimitPipeline
from irb6_hil.safety.recovery import RecoveryMotion
from irb6_hil.sensing.estimator import WrenchEstimator
from irb6_hil.sensing.health import StuckChannelDetector
from irb6_hil.task.runner import TaskRunner


class CycleState:
    """The data path's shared state (see the module docstring)."""

    config: CycleSettings
    config_path: Path | None
    drivers: Drivers | None
    recorder: Recorder | None
    writer_host: WriterHost | None
    loop_clock_ns: Callable[[], int]
    supervisor: Supervisor
    pipeline: LimitPipeline
    recovery: RecoveryMotion
    controller: AdaptiveImpedanceController
    estimator: WrenchEstimator
    task: TaskRunner
    metrics_trace: TaskMetricsTrace
    trips: list[dict[str, str | int]]  # the run's first MAX_KEPT_TRIPS trips, as logged
    ctx: SafetyContext
    _stuck: StuckChannelDetector
    _log: Any  # a structlog logger
    _rec: CycleRecord | None  # the record the loop fills every cycle (the recorder's)
    _inputs: InputResiduals
    _counts_per_rad: float
    _counts_f: np.ndarray  # encoder counts as floats, the record's scratch
    _joints: np.ndarray  # joint angles (rad)
    _cart_command: np.ndarray  # the Cartesian command before safety (m/s)
    _motor_command_raw: np.ndarray  # the motor command before safety (rad/s)
    _tool: np.ndarray  # measured tool position (m), base frame
    _cycles: int
    _task_time_s: float
    _task_active: bool
    _task_done: bool
    _metrics: dict[str, Any] | None  # the last finished task's metrics
    _driver_error: str  # an error only the loop saw (a failed write, an encoder jump)
    _detail: dict[str, Any] | None  # the slower status fields, refreshed by cycle_status
    _detail_cycle: int
    _detail_state: SupervisorState
