"""`irb6-hil run`: the control daemon in the foreground (systemd runs exactly this)."""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from irb6_hil.commands import add_set_option
from irb6_hil.errors import ConfigError, Irb6Error


def register(subparsers: Any) -> None:
    """Add the ``run`` subcommand."""
    parser = subparsers.add_parser(
        "run",
        help="run the control daemon (comes up idle; steer it with status/start/stop/...)",
        description="Open the drivers, come up IDLE, run the control loop at runtime.rate_hz "
        "until SIGTERM/SIGINT or --duration; a stop is always a controlled one.",
    )
    parser.add_argument("--config", required=True, type=Path, metavar="FILE")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--autostart", action="store_true", help="start the configured task")
    parser.add_argument(
        "--exit-when-done",
        action="store_true",
        help="stop once the task has finished and print its metrics",
    )
    add_set_option(parser)
    parser.add_argument(
        "--fault",
        dest="faults",
        action="append",
        default=[],
        metavar="SPEC",
        help="inject a fault on the simulated backend: AT[+DURATION]:KIND[:TARGET][=VALUE], "
        "for example 3.2:freeze_force:z or 5+0.04:drop_tpdo:2 (repeatable)",
    )
    parser.add_argument("--log-level", default="info", choices=("debug", "info", "warning"))
    parser.add_argument(
        "--log-format",
        default="auto",
        choices=("auto", "json", "console", "journal"),
        help="auto: journal (JSON lines with a <N> syslog priority prefix) when stderr is "
        "systemd's journal stream, console on a terminal, JSON lines otherwise",
    )
    parser.set_defaults(handler=_run)


def _build_cycle(config: Any, config_path: Path) -> Any:
    try:
        cycle_factory = importlib.import_module("irb6_hil.runtime.cycle_factory")
    except ModuleNotFoundError as err:
        if err.name != "irb6_hil.runtime.cycle_factory":
            raise
        raise Irb6Error(
            "this build has no data-path cycle (irb6_hil.runtime.cycle_factory)"
        ) from err
    return cycle_factory.build_cycle(config, config_path)  # the daemon's ControlCycle


def _run(args: argparse.Namespace) -> int:
    from irb6_hil.composition import load_config
    from irb6_hil.logging_setup import configure_logging, shutdown_logging
    from irb6_hil.runtime.daemon import Daemon, DaemonOptions
    from irb6_hil.runtime.instance_lock import InstanceLock, lock_targets

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration {args.duration}: must be a positive number of seconds")
    configure_logging(args.log_level, args.log_format)
    try:
        config = _with_faults(load_config(args.config, args.overrides), args.faults)
        locks = lock_targets(config.drivers, config.record, Path(config.runtime.lock_directory))
        with InstanceLock(locks):  # before anything opens: a second daemon touches nothing
            cycle = _build_cycle(config, args.config)
            options = DaemonOptions(
                duration_s=args.duration,
                autostart=args.autostart,
                exit_when_done=args.exit_when_done,
                log_level=args.log_level,
                log_format=args.log_format,
            )
            result = Daemon(cycle, config.runtime, options).run()
    finally:
        shutdown_logging()
    if args.exit_when_done:
        metrics = result.final_snapshot.get("metrics")
        if isinstance(metrics, Mapping) and metrics:
            print(format_metrics(metrics))
        elif result.task_done:
            print("task done; the cycle reported no metrics", file=sys.stderr)
        else:
            cause = f": {result.error}" if result.error else ""
            print(f"the task did not finish (stop: {result.reason}{cause})", file=sys.stderr)
    return result.exit_code


def _with_faults(config: Any, specs: list[str]) -> Any:
    """``config`` with the ``--fault`` specs added, each checked against the robot's motor axes
    (and the CAN drives' nodes) as it is parsed."""
    if not specs:
        return config
    from irb6_hil.composition.consistency import CAN_ACTUATORS, motor_axes
    from irb6_hil.sim.faults import parse_fault_spec

    nodes = config.drivers.can.node_ids if config.drivers.actuator in CAN_ACTUATORS else None
    extra = tuple(parse_fault_spec(spec, motor_axes(config), nodes) for spec in specs)
    return config.model_copy(update={"faults": (*config.faults, *extra)})


def _flatten(metrics: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            rows.extend(_flatten(value, name + "."))
        else:
            rows.append((name, value))
    return rows


def _format_value(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_format_value(v) for v in value) + "]"
    return str(value)


def format_metrics(metrics: Mapping[str, Any]) -> str:
    """A two-column table of (nested) metrics: name, value."""
    rows = _flatten(metrics)
    width = max((len(name) for name, _ in rows), default=6)
    lines = [f"{'metric':<{width}}  value", f"{'-' * width}  {'-' * 12}"]
    lines += [f"{name:<{width}}  {_format_value(value)}" for name, value in rows]
    return "\n".join(lines)
