"""The data path's flight-recorder side: open the recorder, fill the cycle's record after the
drives have their command, and pass the supervisor's events to the log and the recorder.

Everything here but ``_open_recorder`` runs on the loop thread inside ``step``: copies into the
preallocated ``CycleRecord`` and a ring-buffer write (the recorder's own thread writes the file).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from irb6_hil import __version__
from irb6_hil.errors import SafetyTrip
from irb6_hil.record import Recorder, RecordLayout
from irb6_hil.runtime.cycle_api import SlotInfo
from irb6_hil.runtime.cycle_state import CycleState
from irb6_hil.safety import SupervisorState, reasons
from irb6_hil.safety.events import EVENT_STATE, EVENT_TRIP

# Trips kept in ``trips`` for ``irb6-hil sim`` and tests; the log holds every one. The supervisor
# latches a fault on the first trip and ignores repeats, so a run has few.
MAX_KEPT_TRIPS = 64


class CycleRecording(CycleState):
    """The recording part of :class:`~irb6_hil.runtime.cycle.DataPathCycle`."""

    def _open_recorder(self) -> None:
        layout = RecordLayout(n_motors=5, n_joints=5, clamp_names=reasons.CLAMP_NAMES)
        self.recorder = Recorder(
            self.config.record,
            layout,
            rate_hz=self.config.runtime.rate_hz,
            resolved_config_json=self.config.model_dump_json(),
            config_file=self.config_path,
            run_metadata={"software_version": __version__},
            loop_clock_ns=self.loop_clock_ns,
            writer_host=self.writer_host,
        )
        self.recorder.open()
        self._rec = self.recorder.new_record()

    def _drain_events(self) -> None:
        events = self.supervisor.drain_events()
        if not events:
            return
        recorder = self.recorder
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

    def _record(self, slot: SlotInfo, sample: Any, motors: Any, started_ns: int) -> None:
        recorder, rec = self.recorder, self._rec
        if recorder is None or rec is None:
            return
        out = self.controller.out
        command = self.ctx.command
        rec.cycle_index = slot.index
        rec.log_time_ns = slot.deadline_ns
        rec.sensor_counts[:] = sample.raw
        rec.sensor_wrench[:3] = self.estimator.force_n
        rec.sensor_wrench[3:] = self.estimator.moment_n_m
        rec.sensor_fresh = bool(sample.fresh)
        rec.sensor_status = int(sample.status)
        rec.motor_velocity[:] = motors.velocity_rad_s
        np.rint(motors.position_rad * self._counts_per_rad, out=self._counts_f)
        rec.motor_counts[:] = self._counts_f
        rec.motor_flags[0] = motors.fresh
        rec.motor_flags[1] = motors.enabled
        rec.motor_flags[2] = motors.fault
        rec.joint_position[:] = self._joints
        rec.tool_position[:] = self._tool
        # Replay inputs: the XOR of the floats the data path consumed with what the logged
        # integers give (zero for our drivers); joint and tool velocities the loader derives.
        sensor = self.drivers.force_sensor if self.drivers is not None else None
        self._inputs.fill(
            rec, recorder, sensor, sample.wrench, motors.position_rad, slot.period_s, slot.wake_ns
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
        setpoint = self.task.setpoint
        rec.setpoint_position[:] = setpoint.path_position
        rec.setpoint_force[:] = setpoint.force_setpoint
        rec.cmd_cartesian_raw[:] = self._cart_command
        rec.cmd_cartesian[:] = command.cart_velocity
        rec.cmd_motor_raw[:] = self._motor_command_raw
        rec.cmd_motor[:] = command.motor_velocity
        rec.safety_clamps = self.supervisor.record.clamp_mask
        rec.deadline_ns = slot.deadline_ns
        rec.wake_latency_ns = slot.wake_ns - slot.deadline_ns
        rec.skipped_slots = slot.skipped
        rec.overrun = slot.overrun
        rec.supervisor_state = self.supervisor.state.value
        rec.task_phase = self.task.phase.value if self._task_active else "idle"
        rec.compute_ns = time.perf_counter_ns() - started_ns
        recorder.record(rec)
        if recorder.loss_trip_requested and self.supervisor.state is SupervisorState.RUNNING:
            self.supervisor.trip(
                SafetyTrip(
                    reasons.RECORDER_LOSS,
                    self.config.safety.categories.recorder_loss,
                    "the flight recorder is losing cycles",
                )
            )
