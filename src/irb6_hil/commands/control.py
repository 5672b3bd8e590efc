"""`irb6-hil status|start|stop|reset|recover|tare`: talk to a running daemon over its control
socket."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

_HELP = {
    "status": "show the daemon's state, phase, timing and last trip",
    "start": "start the configured task, or the task in TASK (a YAML file of at most 32 KiB, "
    "read here with your permissions and sent to the daemon as text)",
    "stop": "controlled stop of the running task",
    "reset": "clear a latched fault once its cause is gone",
    "recover": "after a force trip that leaves the tool pressed in: back it off slowly until the"
    " force is relieved (then reset)",
    "tare": "zero the force/torque sensor",
}
SOCKET_ENV = "IRB6_HIL_SOCKET"


def register(subparsers: Any) -> None:
    """Add one subcommand per control-socket command."""
    for name, help_text in _HELP.items():
        parser = subparsers.add_parser(name, help=help_text, description=help_text)
        if name == "start":
            parser.add_argument("task", nargs="?", type=Path, metavar="TASK")
        where = parser.add_mutually_exclusive_group()
        where.add_argument("--socket", metavar="PATH", help=f"socket path (or ${SOCKET_ENV})")
        where.add_argument(
            "--config", type=Path, metavar="FILE", help="take runtime.socket_path from FILE"
        )
        parser.add_argument("--json", action="store_true", help="print the raw JSON reply")
        parser.add_argument("--timeout", type=float, default=5.0, metavar="S")
        parser.set_defaults(handler=_handle, control_cmd=name)


def resolve_socket(args: argparse.Namespace) -> str:
    """--socket, else the config's runtime.socket_path, else $IRB6_HIL_SOCKET, else the default."""
    from irb6_hil.runtime.config import RuntimeConfig

    if args.socket:
        return str(args.socket)
    if args.config is not None:
        from irb6_hil.composition import load_config

        # only the socket's path: the closed-loop stability is the daemon's to check, at start
        return load_config(args.config, check_stability=False).runtime.socket_path
    return os.environ.get(SOCKET_ENV) or RuntimeConfig().socket_path


def _handle(args: argparse.Namespace) -> int:
    from irb6_hil.runtime.control_client import send_request

    fields: dict[str, Any] = {}
    if args.control_cmd == "start" and args.task is not None:
        from irb6_hil.runtime.task_text import read_task_file

        # the daemon opens no file an operator names: the text is read here, with the
        # operator's own permissions, and sent
        task = read_task_file(args.task)
        fields["task"] = {"name": task.name, "yaml": task.text}
    reply = send_request(resolve_socket(args), args.control_cmd, args.timeout, **fields)
    if args.json:
        print(json.dumps(reply, sort_keys=True))
    elif not reply.get("ok"):
        print(f"irb6-hil {args.control_cmd}: refused: {reply.get('error')}", file=sys.stderr)
    elif args.control_cmd == "status":
        print(format_status(reply))
    else:
        print(format_reply(args.control_cmd, reply))
    return 0 if reply.get("ok") else 1


def _us(summary: Any, key: str) -> str:
    if not isinstance(summary, dict) or key not in summary:
        return "?"
    return f"{summary[key]:.0f} us"


def last_trip(reply: dict[str, Any]) -> Any:
    """The last trip: top-level ``last_trip`` or the safety section's."""
    trip = reply.get("last_trip")
    safety = reply.get("safety")
    if trip is None and isinstance(safety, dict):
        trip = safety.get("last_trip")
    return trip


def _trip_text(trip: Any) -> str:
    if not trip:
        return "none"
    if isinstance(trip, dict):
        reason, message = trip.get("reason", "?"), trip.get("message", "")
        category = trip.get("category")
        cat = f" (category {category})" if category is not None else ""
        return f"{reason}{cat}: {message}" if message else f"{reason}{cat}"
    return str(trip)


def _command_lines(reply: dict[str, Any]) -> list[str]:
    """The commanded tool speed (m/s) and the largest motor velocity (rad/s): two units, so
    neither is shown under the other's name."""
    parts = []
    tool = reply.get("command", {}).get("cartesian_velocity_m_per_s")
    if tool is not None:
        parts.append(f"tool {math.hypot(*tool):.4g} m/s")
    if "max_abs_command" in reply:  # max |motor velocity|
        parts.append(f"motors max |v| {reply['max_abs_command']:.4g} rad/s")
    return [f"command        {', '.join(parts)}"] if parts else []


def format_status(reply: dict[str, Any]) -> str:
    """Readable lines for a status reply."""
    runtime = reply.get("runtime", {})
    state = reply.get("state", "?")
    phase = reply.get("phase")
    latency, compute = runtime.get("latency", {}), runtime.get("compute", {})
    lines = [
        f"state          {state}" + (f" ({phase})" if phase else ""),
        f"cycles         {runtime.get('cycles', '?')} at {runtime.get('rate_hz', 0):g} Hz, "
        f"up {runtime.get('uptime_s', 0):.1f} s",
        f"skipped slots  {runtime.get('skipped_slots', '?')} "
        f"in {runtime.get('overruns', '?')} overruns",
        f"latency        p50 {_us(latency, 'p50_us')}  p99 {_us(latency, 'p99_us')}  "
        f"max {_us(latency, 'max_us')}",
        f"compute        p50 {_us(compute, 'p50_us')}  p99 {_us(compute, 'p99_us')}  "
        f"max {_us(compute, 'max_us')}",
        f"last trip      {_trip_text(last_trip(reply))}",
    ]
    lines += _command_lines(reply)
    lines += _process_lines(reply)
    shown = {"ok", "state", "phase", "runtime", "last_trip", "max_abs_command", "command",
             "control_plane"}  # fmt: skip
    for key, value in reply.items():
        if key in shown:
            continue
        if isinstance(value, str | int | float | bool):
            lines.append(f"{key:<14} {value}")
        elif isinstance(value, dict) and isinstance(value.get("state"), str):
            lines.append(f"{key:<14} {value['state']}")  # a subsystem's own state
    realtime = runtime.get("realtime", {})
    if realtime.get("warnings"):
        lines.append("real-time      not applied: " + ", ".join(realtime["warnings"]))
    return "\n".join(lines)


def _process_lines(reply: dict[str, Any]) -> list[str]:
    """Which process runs the loop and which answered, and what each knows of the other."""
    plane = reply.get("control_plane")
    if not isinstance(plane, dict):
        return []
    text = (
        f"processes      loop {plane.get('loop_pid', '?')}, control plane {plane.get('pid', '?')}"
    )
    if plane.get("loop_alive") is False:
        text += ": THE LOOP'S PROCESS HAS ENDED"
    elif plane.get("loop_stalled"):
        text += f": the loop has published nothing for {plane.get('loop_status_age_s', '?')} s"
    return [text]


def format_reply(cmd: str, reply: dict[str, Any]) -> str:
    """One line: the command, ok, and the reply's other fields."""
    extra = " ".join(f"{key}={value}" for key, value in reply.items() if key not in ("ok", "id"))
    return f"{cmd}: ok" + (f" ({extra})" if extra else "")
