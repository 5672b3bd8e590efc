"""Replay a recorded run: its logged sensor and encoder inputs through the controller and safety.

The recorder logs the data path's inputs as the integers they come from (sensor and encoder counts,
wake-up times in ns) plus, per float, the XOR of its bits with what the drivers' conversion gives
from those integers (``record.replay_inputs``), next to the sensor status, the motor flags and
the slot timing, and the operator commands as ``command`` events. Replay serves those inputs
through two small drivers to a fresh :class:`~irb6_hil.runtime.cycle.DataPathCycle`,
cycle by cycle, applying each command between the same two cycles. With the logged configuration
the motor commands come out bit for bit as logged (checked against the command channel's CRC-32
digest); with another configuration the same inputs show what those gains would have commanded.

Replay is open loop: the plant is not simulated again, so with another configuration the inputs
are still those the original commands produced.
"""

from __future__ import annotations

import contextlib
import json
import tempfile
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from irb6_hil.analysis.loader import RunLog, load_log
from irb6_hil.drivers.base import (
    Actuator,
    ActuatorFault,
    ForceSample,
    ForceSensor,
    MotorState,
    SensorStatus,
)
from irb6_hil.drivers.registry import DriverContext, Drivers
from irb6_hil.errors import ConfigError, DriverError, Irb6Error
from irb6_hil.record.replay_inputs import conversions_at, rebuild_period, rebuild_wrench
from irb6_hil.record.signals import (
    COMMAND,
    META_RUN,
    META_SOURCE,
    MOTORS,
    SENSOR,
    SENSOR_CONVERSION,
    SIM_TRACE_SOURCE,
    TIMING,
)
from irb6_hil.runtime.cycle import DataPathCycle
from irb6_hil.runtime.cycle_api import SlotInfo
from irb6_hil.runtime.settings import CycleSettings

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ReplayInputs:
    """One run's per-cycle inputs, as the data path consumed them."""

    wrench: FloatArray  # (n, 6) sensor frame
    raw: npt.NDArray[np.int64]  # (n, 6)
    sensor_fresh: npt.NDArray[np.int64]
    sensor_status: npt.NDArray[np.int64]
    motor_position: FloatArray  # (n, motors)
    motor_flags: npt.NDArray[np.int64]  # (n, 3) fresh, enabled, fault
    period_s: FloatArray  # (n,)
    deadline_ns: npt.NDArray[np.int64]
    log_time_ns: npt.NDArray[np.int64]  # wall-clock, as the logged events
    wake_latency_ns: npt.NDArray[np.int64]
    skipped: npt.NDArray[np.int64]
    overrun: npt.NDArray[np.int64]
    cycle_index: npt.NDArray[np.int64]
    digest: npt.NDArray[np.int64]  # CRC-32 of the logged motor command

    conversion_scale: FloatArray | None = None  # (n, 6) the sensor's conversion per cycle
    conversion_offset: FloatArray | None = None

    @classmethod
    def from_log(cls, run: RunLog) -> ReplayInputs:
        """The inputs of ``run``; a ConfigError if the log has no replay inputs."""
        if run.metadata.get(META_RUN, {}).get(META_SOURCE) == SIM_TRACE_SOURCE:
            # A trace of `irb6-hil sim` holds no data-path inputs and no motor commands: a
            # replay would run the idle cycle and "match" the zero commands, which proves nothing.
            raise ConfigError(
                "this log was written by `irb6-hil sim --path fast --record` (a simulator trace, "
                "without the daemon's sensor and encoder inputs or its motor commands): it cannot "
                "be replayed; record a run of the daemon's path (`irb6-hil run`, or `irb6-hil sim "
                "--record` on its default path) to replay it"
            )
        sensor, timing = run.channels[SENSOR], run.channels[TIMING]
        motors = run.channels.get(MOTORS)
        if "wrench_residual" not in sensor or motors is None or "position" not in motors:
            version = run.metadata.get(META_RUN, {}).get("layout_version", "?")
            raise ConfigError(
                f"this log (layout {version}) has no replay inputs (or no robot configuration "
                "to convert its encoder counts): it cannot be replayed"
            )
        events = [(e.log_time_ns, e.message) for e in run.events if e.name == SENSOR_CONVERSION]
        scale, offset = conversions_at(sensor["log_time_ns"], events)
        wake = timing["deadline"] + timing["wake_latency"]
        return cls(
            wrench=rebuild_wrench(sensor["counts"], sensor["wrench_residual"], scale, offset),
            motor_position=motors["position"],
            motor_flags=motors["flags"],
            period_s=rebuild_period(wake, timing["period_residual"]),
            **_logged_as_is(run),
            conversion_scale=scale,
            conversion_offset=offset,
        )


def _logged_as_is(run: RunLog) -> dict[str, npt.NDArray[Any]]:
    """The inputs the log holds as they were: counts, sensor flags, slot timing, digest."""
    sensor, timing = run.channels[SENSOR], run.channels[TIMING]
    return {
        "raw": sensor["counts"],
        "sensor_fresh": sensor["fresh"],
        "sensor_status": sensor["status"],
        "deadline_ns": timing["deadline"],
        "log_time_ns": timing["log_time_ns"],
        "wake_latency_ns": timing["wake_latency"],
        "skipped": timing["skipped"],
        "overrun": timing["overrun"],
        "cycle_index": timing["cycle"],
        "digest": run.channels[COMMAND]["digest"],
    }


class _ReplayClock:
    def __init__(self) -> None:
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns


class ReplayForceSensor(ForceSensor):
    """Serves the logged force samples, one per cycle."""

    backend = "replay"

    def __init__(self, config: CycleSettings, inputs: ReplayInputs, clock: _ReplayClock) -> None:
        super().__init__(config.drivers.sensor, clock)
        self._inputs = inputs
        self.index = 0

    def _open(self) -> None:
        pass

    def _read(self) -> ForceSample:
        k, inputs = self.index, self._inputs
        return ForceSample(
            inputs.wrench[k].copy(),
            inputs.raw[k].copy(),
            self._clock(),
            bool(inputs.sensor_fresh[k]),
            SensorStatus(int(inputs.sensor_status[k])),
            "",
        )

    def _tare(self) -> None:
        pass  # the logged wrench already contains the tare of the original run

    @property
    def conversion(self) -> tuple[FloatArray, FloatArray]:
        """The logged (scale, offset) of this cycle, so that the replay's own log stays small."""
        scale, offset = self._inputs.conversion_scale, self._inputs.conversion_offset
        if scale is None or offset is None:
            return np.zeros(6), np.zeros(6)
        return scale[self.index], offset[self.index]


class ReplayActuator(Actuator):
    """Serves the logged motor angles and keeps the setpoints the cycle writes."""

    backend = "replay"

    def __init__(self, inputs: ReplayInputs, clock: _ReplayClock) -> None:
        super().__init__(inputs.motor_position.shape[1], clock)
        self._inputs = inputs
        self.index = 0
        self.written: list[FloatArray] = []
        self.refusal = ""  # while a logged refused command is replayed: why the drives refused

    def _open(self) -> None:
        pass

    def _read(self) -> MotorState:
        k, inputs = self.index, self._inputs
        fresh, _, fault = (bool(v) for v in inputs.motor_flags[k])
        if fault and not self.status.faults:
            self.set_fault(ActuatorFault.DRIVE_FAULT, "fault replayed from the log")
        position = inputs.motor_position[k].copy()
        return MotorState(position, np.zeros_like(position), self._clock(), fresh, True, fault, "")

    def _write(self, setpoints_rad_s: FloatArray, deadline_ns: int) -> None:
        self.written.append(setpoints_rad_s.copy())

    def _expire(self) -> None:
        pass

    def _enable(self) -> None:
        self._refuse()

    def _reset_faults(self) -> None:
        self._refuse()

    def _refuse(self) -> None:
        if self.refusal:
            raise DriverError(f"refused as logged: {self.refusal}")

    def _disable(self) -> None:
        pass

    def _quick_stop(self) -> None:
        pass


@dataclass(frozen=True)
class LoggedCommand:
    """One operator command of a run, as the recorder logged it."""

    log_time_ns: int
    name: str
    args: dict[str, Any]
    refused: str = ""  # the refusal's message; empty when the command was accepted


def logged_commands(run: RunLog) -> list[LoggedCommand]:
    """Operator commands of the run (accepted and refused), in order."""
    commands = []
    for event in run.events:
        if event.name != "command":
            continue
        try:
            data = json.loads(event.message)
        except ValueError:
            continue
        commands.append(
            LoggedCommand(
                event.log_time_ns,
                str(data["command"]),
                dict(data.get("args", {})),
                str(data.get("refused", "")),
            )
        )
    return commands


@dataclass
class ReplayResult:
    """What a replay produced."""

    cycles: int
    matching_cycles: int  # motor command bit for bit as logged (the digest agrees)
    first_mismatch: int | None
    log_dir: Path
    snapshot: dict[str, Any]
    # Cycles the original run's recorder lost (gap records). The controller's state after a gap
    # depends on inputs the log does not hold, so commands after one need not match.
    lost_input_cycles: int = 0
    first_lost_cycle: int | None = None  # the loop's cycle index of the first lost cycle

    @property
    def exact(self) -> bool:
        """Every cycle's motor command matched the log."""
        return self.matching_cycles == self.cycles


# How often (in cycles) replay reports progress: often enough for a bar, too rarely to cost.
PROGRESS_EVERY = 1000


def replay(
    paths: list[Path],
    config: CycleSettings,
    out_dir: Path | None = None,
    run: RunLog | None = None,
    on_progress: Callable[[int, int], None] | None = None,
) -> ReplayResult:
    """Replay the run in ``paths`` with ``config``: the one the run recorded
    (``irb6_hil.composition.logged_config``, which the whole configuration's schema validates)
    for a bit-exact replay, or another to see what it would have commanded.

    ``run`` is the already loaded log of ``paths`` (loaded here when not given); ``on_progress``
    is called with (cycles done, cycles in all) every ``PROGRESS_EVERY`` cycles and at the end.
    """
    if run is None:
        run = load_log(paths)
    source = str(paths[0])
    try:
        inputs = ReplayInputs.from_log(run)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from err
    directory = out_dir if out_dir is not None else Path(tempfile.mkdtemp(prefix="irb6-replay-"))
    use = config.model_copy(
        update={
            "record": config.record.model_copy(update={"directory": str(directory)}),
            "faults": (),  # the faults are in the logged inputs already
        }
    )
    clock = _ReplayClock()
    sensor = ReplayForceSensor(use, inputs, clock)
    actuator = ReplayActuator(inputs, clock)

    def drivers_factory(cfg: CycleSettings) -> Drivers:
        actuator.open()
        sensor.open()
        return Drivers(sensor, actuator, DriverContext(cfg))

    n = inputs.deadline_ns.shape[0]
    loop_clock_ns: Callable[[], int] = time.monotonic_ns
    if n:  # the replay's own log starts at wall-clock now
        first_deadline = int(inputs.deadline_ns[0])
        loop_clock_ns = lambda: first_deadline  # noqa: E731
    cycle = DataPathCycle(use, drivers_factory=drivers_factory, loop_clock_ns=loop_clock_ns)
    commands = logged_commands(run)
    matching = 0
    first_mismatch: int | None = None
    cycle.open()
    log_dir = cycle.recorder.run_dir if cycle.recorder is not None else directory
    try:
        next_command = 0
        for k in range(n):
            deadline = int(inputs.deadline_ns[k])
            logged_at = int(inputs.log_time_ns[k])
            while next_command < len(commands) and commands[next_command].log_time_ns < logged_at:
                logged = commands[next_command]
                next_command += 1
                # A refusal is replayed as it happened: the replay drives refuse what the real
                # ones refused (enable, fault reset), and the cycle does what it did then.
                actuator.refusal = logged.refused
                with contextlib.suppress(Irb6Error):
                    cycle.command(logged.name, logged.args)
                actuator.refusal = ""
            sensor.index = actuator.index = k
            clock.now_ns = deadline
            slot = SlotInfo(
                index=int(inputs.cycle_index[k]),
                deadline_ns=deadline,
                wake_ns=deadline + int(inputs.wake_latency_ns[k]),
                period_s=float(inputs.period_s[k]),
                skipped=int(inputs.skipped[k]),
                overrun=bool(inputs.overrun[k]),
            )
            if cycle.recorder is not None:  # the replay's own log is whole, however slow the disk
                cycle.recorder.wait_for_room()
            cycle.step(slot)
            digest = zlib.crc32(np.ascontiguousarray(cycle.ctx.command.motor_velocity).tobytes())
            if digest == int(inputs.digest[k]):
                matching += 1
            elif first_mismatch is None:
                first_mismatch = k
            if on_progress is not None and (k + 1) % PROGRESS_EVERY == 0:
                on_progress(k + 1, n)
        if on_progress is not None:
            on_progress(n, n)
        snapshot = cycle.snapshot()
    finally:
        cycle.close()
    lost = sum(gap.lost for gap in run.gaps)
    first_lost = min((gap.first_cycle for gap in run.gaps), default=None)
    return ReplayResult(n, matching, first_mismatch, log_dir, snapshot, lost, first_lost)
