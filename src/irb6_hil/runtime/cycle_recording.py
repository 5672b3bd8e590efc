"""The data path's flight-recorder side: open the recorder, fill the cycle's record after the
drives have their command, and pass the supervisor's events to the log and the recorder.

Everything here but :func:`open_recorder` runs on the loop thread inside ``step``: copies into
the preallocated ``CycleRecord`` and a ring-buffer write (the recorder's own thread writes the
file).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from irb6_hil import __version__
from irb6_hil.drivers.base import ForceSensor
from irb6_hil.record import RecordLayout
from irb6_hil.record.recorder import Recorder, WriterHost
from irb6_hil.record.replay_inputs import InputResiduals
from irb6_hil.runtime.cycle_data import CycleResults
from irb6_hil.runtime.settings import CycleSettings
from irb6_hil.safety import SafetyEvent, reasons
from irb6_hil.safety.events import EVENT_STATE, EVENT_TRIP

# Trips kept in ``trips`` for ``irb6-hil sim`` and tests; the log holds every one. The supervisor
# latches a fault on the first trip and ignores repeats, so a run has few.
MAX_KEPT_TRIPS = 64


def open_recorder(
    config: CycleSettings,
    config_path: Path | None,
    loop_clock_ns: Callable[[], int],
    writer_host: WriterHost | None = None,
) -> Recorder:
    """The flight recorder for ``config``, opened (start-up: creates the run directory). Its
    writer half runs on a thread here, or wherever ``writer_host`` puts it."""
    layout = RecordLayout(n_motors=5, n_joints=5, clamp_names=reasons.CLAMP_NAMES)
    recorder = Recorder(
        config.record,
        layout,
        rate_hz=config.runtime.rate_hz,
        resolved_config_json=config.model_dump_json(),
        config_file=config_path,
        run_metadata={"software_version": __version__},
        loop_clock_ns=loop_clock_ns,
        writer_host=writer_host,
    )
    recorder.open()
    return recorder


class EventLog:
    """The supervisor's events to the structured log and the recorder; the first trips kept."""

    def __init__(self, log: Any) -> None:
        self._log = log  # a structlog logger
        self.trips: list[dict[str, str | int]] = []  # the first MAX_KEPT_TRIPS, as logged

    def write(self, events: list[SafetyEvent], recorder: Recorder | None) -> None:
        """Log ``events`` (real-time in the common case: no events, nothing done)."""
        for event in events:
            fields = event.fields()
            getattr(self._log, event.log_level)(f"safety.{event.kind}", **fields)
            if event.kind == EVENT_TRIP and len(self.trips) < MAX_KEPT_TRIPS:
                self.trips.append(fields)
            if recorder is None:
                continue
            if event.kind == EVENT_TRIP:
                recorder.log_trip(event.reason, event.category, event.message)
            elif event.kind == EVENT_STATE:
                recorder.log_state(event.previous_state, event.state)
            else:
                recorder.log(3, f"{event.kind}: {event.reason} {event.message}".strip())


class CycleRecording:
    """Fills the recorder's ``CycleRecord`` from one cycle's :class:`CycleResults`."""

    def __init__(self, recorder: Recorder, sensor: ForceSensor, counts_per_rev: int) -> None:
        self._recorder = recorder
        self._rec = recorder.new_record()
        self._sensor = sensor  # the residuals ask it how it turned counts into floats
        self._inputs = InputResiduals(counts_per_rev)
        self._counts_per_rad = counts_per_rev / (2.0 * math.pi)
        self._counts_f = np.zeros(5)  # encoder counts as floats, scratch

    def record(self, r: CycleResults, started_ns: int) -> bool:
        """The cycle into the ring (real-time). True when the recorder asks for a trip because
        it is losing cycles."""
        recorder, rec, slot = self._recorder, self._rec, r.slot
        sample, motors, out, setpoint = r.sample, r.motors, r.control, r.setpoint
        rec.cycle_index = slot.index
        rec.log_time_ns = slot.deadline_ns
        rec.sensor_counts[:] = sample.raw
        rec.sensor_wrench[:3] = r.force_n
        rec.sensor_wrench[3:] = r.moment_n_m
        rec.sensor_fresh = bool(sample.fresh)
        rec.sensor_status = int(sample.status)
        rec.motor_velocity[:] = motors.velocity_rad_s
        np.rint(motors.position_rad * self._counts_per_rad, out=self._counts_f)
        rec.motor_counts[:] = self._counts_f
        rec.motor_flags[0] = motors.fresh
        rec.motor_flags[1] = motors.enabled
        rec.motor_flags[2] = motors.fault
        rec.joint_position[:] = r.pose.joints_rad
        rec.tool_position[:] = r.pose.tool_m
        # Replay inputs: the XOR of the floats the data path consumed with what the logged
        # integers give (zero for our drivers); joint and tool velocities the loader derives.
        self._inputs.fill(
            rec,
            recorder,
            self._sensor,
            sample.wrench,
            motors.position_rad,
            slot.period_s,
            slot.wake_ns,
        )
        rec.ctl_e[:] = out.e
        rec.ctl_e_dot[:] = out.e_dot
        rec.ctl_em[:] = out.em
        rec.ctl_em_dot[:] = out.em_dot
        rec.ctl_q[:] = out.q
        rec.ctl_f[:] = out.f
        rec.ctl_kp[:] = out.kp
        rec.ctl_kd[:] = out.kd
        rec.ctl_xr[:] = out.xr
        rec.ctl_xc[:] = out.xc
        rec.ctl_engaged[:] = out.engaged
        rec.setpoint_position[:] = setpoint.path_position
        rec.setpoint_force[:] = setpoint.force_setpoint
        rec.cmd_cartesian_raw[:] = r.raw.cartesian_m_per_s
        rec.cmd_cartesian[:] = r.command.cart_velocity
        rec.cmd_motor_raw[:] = r.raw.motor_rad_s
        rec.cmd_motor[:] = r.command.motor_velocity
        rec.safety_clamps = r.clamps
        rec.deadline_ns = slot.deadline_ns
        rec.wake_latency_ns = slot.wake_ns - slot.deadline_ns
        rec.skipped_slots = slot.skipped
        rec.overrun = slot.overrun
        rec.supervisor_state = r.state
        rec.task_phase = r.phase
        rec.compute_ns = time.perf_counter_ns() - started_ns
        recorder.record(rec)
        return recorder.loss_trip_requested
