"""Every recorded channel and field in one place: topics, units, fixed-width number formats.

A per-cycle message is JSON (so Foxglove opens the file) written in a fixed layout: the keys in a
fixed order, every number right-aligned in a field of fixed width (JSON allows the padding spaces),
floats with a fixed number of decimals. All regular messages of a channel therefore have the same
length, which lets the loader decode a whole run with vectorised numpy instead of parsing JSON
message by message. A value that does not fit its field (out of range, NaN, infinity) makes that one
message "irregular": it is written as ordinary compact JSON (a value that is not finite as 0, named
in the message's ``nonfinite`` list: see ``record.codec``) and decoded the slow way.

Resolutions follow the physics, not float64: forces and force errors to 1 mN (a JR3 count is
6-12 mN, the sim-daq A/D's 3-6 mN), force rates to 0.1 N/s, the adaptation signal q to 0.01 (its
noise in contact is about 1), tool, path, f, xR and xC positions to 1 um (one
encoder count moves the tool by a few um, the measured tool position's noise is about 2 um), kp to
1e-9 m/N and kd to 1e-10 m s/N (kp's last digit times 40 N, kd's times
1000 N/s is at most 0.1 um of xR), motor velocities to 1e-3 rad/s (a CAN drive's count/s is
0.77 mrad/s), compute time to 1 us (Python's own jitter is larger). Every noisy
decimal digit costs about 0.45 bytes per cycle after zstd, and every message about 6 bytes of
compressed MCAP record header, so these choices and the number of channels set the log size. Code
that must print the same numbers from its own series as ``analyze`` prints from the log (the
simulator's metrics) rounds them first with ``record.codec.quantize``.

The loader derives what is an exact function of logged fields (``record.derived``): motor angles
(encoder counts through the drivers' conversion), joint velocities (motor map), the tool velocity
(Jacobian) and the commands before safety (logged as what safety took off, in units of the last
digit: zero unless a clamp or a stop acts). Joint angles are logged on ``/irb6/joints`` (a
Foxglove user looking at a joint-limit trip has no motor map), to 1 urad: one encoder count is
13-26 urad at a joint, and 1 urad at the arm's reach of about 1 m is the tool position's 1 um.

Every message's MCAP log time is wall-clock (CLOCK_REALTIME, ns since 1970) at the cycle's
deadline: the loop's deadline plus one offset per run (``Recorder``), so consecutive cycles are
exactly one period apart; the loop's own (monotonic) deadline is the timing channel's
``deadline``.

Replay inputs are logged as the integers they come from (sensor counts, encoder counts, wake-up
times in ns) and, per float, the XOR of its bits with the drivers' conversion of those integers
(``record.replay_inputs``): zero for the project's drivers, the exact bits for any other. The
command sent to the drives is checked bit for bit through ``digest``, a CRC-32 of its float64
bytes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

NAMESPACE = "/irb6"

# Per-cycle channels, one message each per cycle, written in this order.
SENSOR = f"{NAMESPACE}/sensor"
MOTORS = f"{NAMESPACE}/motors"
JOINTS = f"{NAMESPACE}/joints"
CARTESIAN = f"{NAMESPACE}/cartesian"
CONTROLLER = f"{NAMESPACE}/controller"
SETPOINT = f"{NAMESPACE}/setpoint"
COMMAND = f"{NAMESPACE}/command"
TIMING = f"{NAMESPACE}/timing"
SUPERVISOR = f"{NAMESPACE}/supervisor"


SENSOR_CONVERSION = "sensor_conversion"  # event name: the force sensor's (scale, offset) as JSON

# Sparse channels.
EVENTS = f"{NAMESPACE}/events"  # foxglove.Log: trips, state changes, operator commands
GAP = f"{NAMESPACE}/gap"  # cycles the recorder lost (full queue, disk error)

# MCAP metadata record names and keys.
META_RUN = "irb6-hil"  # version, run id, file index, layout, rate
META_CONFIG = "config"  # the resolved configuration as JSON under key "json"
META_SOURCE = "source"  # META_RUN key: what wrote the log, when not the daemon
SIM_TRACE_SOURCE = "irb6-hil sim"  # a simulator trace: no data-path inputs or commands
CHANNEL_LAYOUT_KEY = "irb6.layout"  # channel metadata: the fixed-width layout of its messages
CHANNEL_SLOT_KEY = "irb6.cycle_slot"  # channel metadata: position within a cycle's messages
CHANNEL_CLAMPS_KEY = "irb6.clamp_bits"  # command channel metadata: bit i -> clamp name
LAYOUT_VERSION = "4"
META_CLOCK_OFFSET = "log_time_offset_ns"  # META_RUN key: log time minus the loop's clock
META_FLUSH = "flush_interval_s"  # META_RUN key: the longest span of log time a kill may lose
META_REPAIR = "irb6-hil repair"  # metadata record of a file rebuilt by `irb6-hil log repair`

MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"

Kind = Literal["f", "i", "s"]  # float with fixed decimals, integer, short string
Size = int | Literal["motors", "joints"] | None  # None: a scalar

WRENCH = ("fx", "fy", "fz", "tx", "ty", "tz")
XYZ = ("x", "y", "z")


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """One JSON field of a per-cycle message and the CycleRecord attribute it comes from."""

    key: str
    attr: str
    kind: Kind
    size: Size
    width: int  # characters of one value (strings: characters of the name, without quotes)
    decimals: int = 0
    unit: str = ""
    description: str = ""
    components: tuple[str, ...] = ()  # element names for export columns; default 0, 1, ...
    digest_of: str | None = None  # integer CRC-32 of this attribute's float64 bytes
    # an integer: round(attr) - round(delta_of) in units of 10**-decimals (attr is a float array)
    delta_of: str | None = None
    quantum: int = 1  # an integer rounded to a multiple of this


@dataclass(frozen=True, slots=True)
class ChannelSpec:
    """A per-cycle channel: topic, schema name and its fields."""

    topic: str
    schema_name: str
    description: str
    fields: tuple[FieldSpec, ...]


def _f(  # noqa: PLR0917 - a compact row of the table below
    key: str,
    attr: str,
    size: Size,
    width: int,
    decimals: int,
    unit: str,
    text: str,
    components: tuple[str, ...] = (),
) -> FieldSpec:
    return FieldSpec(key, attr, "f", size, width, decimals, unit, text, components)


def _i(  # noqa: PLR0917 - a compact row of the table below
    key: str,
    attr: str,
    size: Size,
    width: int,
    unit: str,
    text: str,
    components: tuple[str, ...] = (),
) -> FieldSpec:
    return FieldSpec(key, attr, "i", size, width, 0, unit, text, components)


N, NS, M, MS, RAD, RADS = "N", "ns", "m", "m/s", "rad", "rad/s"

# fmt: off
CHANNELS: tuple[ChannelSpec, ...] = (
    ChannelSpec(SENSOR, "irb6.Sensor", "Force/torque sensor sample of this cycle", (
        _f("wrench", "sensor_wrench", 6, 8, 3, "N, N m",
           "filtered wrench in the base frame (forces then torques)", WRENCH),
        _i("counts", "sensor_counts", 6, 7, "counts", "raw sensor counts (replay input)", WRENCH),
        _i("fresh", "sensor_fresh", None, 1, "bool", "1 if a new sample arrived this cycle"),
        _i("status", "sensor_status", None, 10, "bits", "sensor status/error bits"),
        _i("wrench_residual", "sensor_wrench_residual", 12, 11, "xor bits",
           "the driver's float64 wrench (sensor frame) XOR counts_to_wrench(counts, conversion), "
           "int32 halves; 0 when the driver computed exactly that (replay input)"),
    )),
    ChannelSpec(MOTORS, "irb6.Motors", "Motor state read from the drives", (
        _f("velocity", "motor_velocity", "motors", 8, 3, RADS, "motor shaft velocity"),
        _i("counts", "motor_counts", "motors", 11, "counts", "encoder counts (replay input)"),
        _i("position_residual", "motor_position_residual", 10, 11, "xor bits",
           "the driver's float64 motor angles XOR counts / counts_per_rad, int32 halves; 0 when "
           "the driver computed exactly that (replay input)"),
        _i("flags", "motor_flags", 3, 1, "bool", "feedback fresh, drives enabled, fault",
           ("fresh", "enabled", "fault")),
    )),
    ChannelSpec(JOINTS, "irb6.Joints", "Joint angles (the motor map of the encoder angles)", (
        _f("position", "joint_position", "joints", 9, 6, RAD, "joint angle"),
    )),
    ChannelSpec(CARTESIAN, "irb6.Cartesian", "Tool state in the base frame (forward kinematics)", (
        _f("position", "tool_position", 3, 9, 6, M, "tool position", XYZ),
    )),
    ChannelSpec(CONTROLLER, "irb6.Controller", "Per-axis adaptive impedance controller internals", (
        _f("e", "ctl_e", 3, 8, 3, N, "force error e = fR - F (eq 5)", XYZ),
        _f("e_dot", "ctl_e_dot", 3, 8, 1, "N/s", "filtered derivative of e", XYZ),
        _f("em", "ctl_em", 3, 8, 3, N, "reference model output em (eq 11)", XYZ),
        _f("em_dot", "ctl_em_dot", 3, 8, 1, "N/s", "reference model derivative", XYZ),
        _f("q", "ctl_q", 3, 8, 2, N, "adaptation signal q", XYZ),
        _f("f", "ctl_f", 3, 9, 6, M, "adaptive offset f(t)", XYZ),
        _f("kp", "ctl_kp", 3, 12, 9, "m/N", "adaptive proportional gain kp(t)", XYZ),
        _f("kd", "ctl_kd", 3, 13, 10, "m s/N", "adaptive derivative gain kd(t)", XYZ),
        _f("xR", "ctl_xr", 3, 9, 6, M, "reference position xR (eq 9)", XYZ),
        _f("xC", "ctl_xc", 3, 9, 6, M, "commanded position xC (impedance filter, eq 3)", XYZ),
        _i("engaged", "ctl_engaged", 3, 1, "bool", "axis in force control (contact)", XYZ),
    )),
    ChannelSpec(SETPOINT, "irb6.Setpoint", "Task setpoint of this cycle", (
        _f("position", "setpoint_position", 3, 9, 6, M, "free-space path position f0(t)", XYZ),
        _f("force", "setpoint_force", 3, 8, 3, N, "force setpoint fR", XYZ),
    )),
    ChannelSpec(COMMAND, "irb6.Command", "Commands before and after the safety pipeline", (
        _f("cartesian", "cmd_cartesian", 3, 8, 5, MS, "Cartesian velocity after safety", XYZ),
        _f("motor", "cmd_motor", "motors", 8, 3, RADS, "motor velocity sent to the drives"),
        FieldSpec("cartesian_clamp", "cmd_cartesian_raw", "i", 3, 7, 5, "1e-5 m/s",
                  "what safety took off the Cartesian command: before minus after, in units of "
                  "the last logged digit (0 unless clamped or stopping)", XYZ,
                  delta_of="cmd_cartesian"),
        FieldSpec("motor_clamp", "cmd_motor_raw", "i", "motors", 7, 3, "1e-3 rad/s",
                  "what safety took off the motor command: before minus after, in units of the "
                  "last logged digit", delta_of="cmd_motor"),
        _i("clamps", "safety_clamps", None, 10, "bits", "active clamps, bit i: see metadata"),
        FieldSpec("digest", "cmd_motor", "i", None, 10, 0, "crc32",
                  "CRC-32 of the float64 bytes of motor (bit-exact replay check)",
                  digest_of="cmd_motor"),
    )),
    ChannelSpec(TIMING, "irb6.Timing", "Scheduler timing of this cycle", (
        _i("cycle", "cycle_index", None, 12, "", "cycle index since start"),
        _i("deadline", "deadline_ns", None, 19, NS,
           "the slot's deadline on the loop's monotonic clock (the log time is wall-clock)"),
        _i("wake_latency", "wake_latency_ns", None, 10, NS, "wake-up time minus deadline"),
        FieldSpec("compute", "compute_ns", "i", None, 10, 0, NS,
                  "time spent in the cycle's work (to 1 us)", quantum=1000),
        _i("skipped", "skipped_slots", None, 6, "", "whole slots skipped before this one"),
        _i("overrun", "overrun", None, 1, "bool", "previous cycle missed this slot's deadline"),
        _i("period_residual", "period_residual", 2, 11, "xor bits",
           "the scheduler's float64 period XOR (wake - previous wake) / 1e9 (replay input)"),
    )),
    ChannelSpec(SUPERVISOR, "irb6.Supervisor", "Supervisor state and task phase", (
        FieldSpec("state", "supervisor_state", "s", None, 12, 0, "",
                  "IDLE, RUNNING, STOPPING or FAULT"),
        FieldSpec("phase", "task_phase", "s", None, 16, 0, "", "task phase name"),
    )),
)
# fmt: on

CYCLE_TOPICS: tuple[str, ...] = tuple(channel.topic for channel in CHANNELS)
# What a loaded run has per cycle (a layout-2 log's joint channel is derived).
ANALYSIS_TOPICS: tuple[str, ...] = CYCLE_TOPICS

# foxglove.Log levels (the schema's enum)
LOG_UNKNOWN, LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR, LOG_FATAL = 0, 1, 2, 3, 4, 5

FOXGLOVE_LOG_SCHEMA: dict[str, object] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
            "required": ["sec", "nsec"],
            "description": "Timestamp of log message",
        },
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": name, "const": value}
                for value, name in enumerate(
                    ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")
                )
            ],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}

GAP_SCHEMA: dict[str, object] = {
    "title": "irb6.Gap",
    "description": "Cycles the recorder could not write",
    "type": "object",
    "properties": {
        "lost": {"type": "integer", "description": "number of cycles lost"},
        "first_cycle": {"type": "integer", "description": "index of the first lost cycle"},
        "last_cycle": {"type": "integer", "description": "index of the last lost cycle"},
        "reason": {"type": "string", "description": "queue_full or write_error"},
    },
    "required": ["lost", "first_cycle", "last_cycle", "reason"],
}
