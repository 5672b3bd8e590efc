"""Write a simulated run (``irb6-hil sim --record DIR``) as an MCAP log like the daemon's.

The trace goes through the real :class:`~irb6_hil.record.recorder.Recorder` with log times from the
simulated clock, so ``irb6-hil analyze`` reads it like any daemon log and reports the same metrics
``sim`` printed (both compute them from the force as the log stores it).

The flat simulation moves the tool, not an arm. The log's joint angles and encoder counts are
those of the arm pose that holds the tool at the logged position pointing down, the orientation
the daemon's position loop holds (closed-form inverse kinematics and the motor map), so that a
simulated log shows in Foxglove like a daemon's; motor velocities stay 0.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt

from irb6_hil import __version__
from irb6_hil.drivers.records import SensorStatus
from irb6_hil.record import RecordLayout
from irb6_hil.record.recorder import Recorder
from irb6_hil.record.signals import META_SOURCE, SIM_TRACE_SOURCE
from irb6_hil.robot.config import RobotConfig
from irb6_hil.robot.kinematics import Kinematics
from irb6_hil.robot.motors import MotorMap
from irb6_hil.safety import reasons
from irb6_hil.sim.runner import SimTrace, saturated_cycles
from irb6_hil.sim.settings import SimSettings


def arm_pose(
    robot: RobotConfig, tool_position_m: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Joint angles (n, 5) and encoder counts (n, 5) that put the tool at each of the (n, 3)
    positions pointing down; NaN angles and 0 counts where a position is out of reach."""
    loop = robot.position_loop
    orientation = np.broadcast_to(
        (math.radians(loop.hand_pitch_deg), math.radians(loop.roll_deg)),
        (tool_position_m.shape[0], 2),
    )
    joints = Kinematics(robot).inverse(np.hstack((tool_position_m, orientation)))
    motors = MotorMap(robot)
    motor_rad = motors.joints_to_motors(joints)
    reachable = np.isfinite(motor_rad)
    counts = np.rint(np.where(reachable, motor_rad, 0.0) / motors.rad_per_count)
    return joints, counts.astype(np.int64)


def write_trace_log(
    config: SimSettings, trace: SimTrace, directory: Path, config_path: Path | None = None
) -> Path:
    """Record every cycle of ``trace`` under ``directory``; returns the run's log directory."""
    cycles = trace.time_s.shape[0]
    record_config = config.record.model_copy(update={"directory": str(directory)})
    recorder = Recorder(
        record_config,
        RecordLayout(n_motors=5, n_joints=5, clamp_names=reasons.CLAMP_NAMES),
        rate_hz=config.runtime.rate_hz,
        resolved_config_json=config.model_dump_json(),
        config_file=config_path,
        run_metadata={"software_version": __version__, META_SOURCE: SIM_TRACE_SOURCE},
        loop_clock_ns=lambda: 0,  # the trace's clock starts at 0 as the recorder opens
    )
    period_ns = round(1e9 / config.runtime.rate_hz)
    joints, counts = arm_pose(config.robot, trace.position_m)
    saturated = saturated_cycles(config, trace.force_n)
    recorder.open()
    try:
        rec = recorder.new_record()
        for k in range(cycles):
            rec.cycle_index = k
            rec.log_time_ns = rec.deadline_ns = k * period_ns
            rec.sensor_wrench[:3] = trace.force_n[k]
            rec.sensor_fresh = True
            rec.sensor_status = int(SensorStatus.SATURATED) if saturated[k] else 0
            rec.tool_position[:] = trace.position_m[k]
            rec.joint_position[:] = joints[k]
            rec.motor_counts[:] = counts[k]
            rec.ctl_e[:] = trace.e_n[k]
            rec.ctl_em[:] = trace.em_n[k]
            rec.ctl_f[:] = trace.f_m[k]
            rec.ctl_kp[:] = trace.kp[k]
            rec.ctl_kd[:] = trace.kd[k]
            rec.ctl_xr[:] = trace.xr_m[k]
            rec.ctl_xc[:] = trace.xc_m[k]
            rec.ctl_engaged[:] = trace.engaged[k]
            rec.setpoint_position[:] = trace.path_m[k]
            rec.setpoint_force[:] = np.where(
                trace.engaged[k], (0.0, 0.0, config.task.force_setpoint_n), 0.0
            )
            rec.supervisor_state = "RUNNING"
            rec.task_phase = str(trace.phase[k])
            # handed over faster than real time: wait for the writer rather than lose a cycle
            recorder.wait_for_room()
            recorder.record(rec)
        run_dir = recorder.run_dir
    finally:
        recorder.close()
    return run_dir
