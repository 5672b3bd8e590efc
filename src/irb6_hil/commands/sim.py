"""`irb6-hil sim`: run the configured task in simulation as fast as the CPU allows.

Two paths: ``daemon`` (the default) steps the daemon's own data path (estimator, controller,
safety pipeline, supervisor) over the simulated drivers on a simulated clock, so it trips where
the daemon trips; ``fast`` runs the controller straight on the Cartesian plant, without sensing
or safety, for sweeps (tests/sim/test_sim_paths.py pins it to the daemon's path on the paper
tasks).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from irb6_hil.commands import add_set_option

PATHS = ("daemon", "fast")


def register(subparsers: Any) -> None:
    """Add the ``sim`` subcommand."""
    parser = subparsers.add_parser(
        "sim",
        help="run the configured task in simulation and print the metrics",
        description="Run the configured task on the simulator (no real time) and print the "
        "paper's metrics: impact peak, settling, sliding force error, friction, and the safety "
        "trips the daemon would hit (exit code 1 when one ended the task).",
    )
    parser.add_argument("--config", required=True, type=Path, help="configuration YAML file")
    add_set_option(parser)
    parser.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    parser.add_argument("--plot", type=Path, metavar="FILE.png", help="draw the paper's figure")
    parser.add_argument(
        "--record", type=Path, metavar="DIR", help="also write the run as an MCAP log under DIR"
    )
    parser.add_argument(
        "--path",
        choices=PATHS,
        default="daemon",
        help="daemon: the daemon's data path with safety (default); fast: the controller on the "
        "Cartesian plant, no safety layer (for sweeps)",
    )
    parser.add_argument(
        "--allow-unstable",
        action="store_true",
        help="run even when the stability check (check-config) says the run would be unstable",
    )
    parser.set_defaults(handler=run)


def _check_stability(config: Any, source: Path, allow_unstable: bool) -> None:
    """Refuse a run the linearised loop says is unstable, unless the user asked for it."""
    from irb6_hil.composition.stability import analyse_config
    from irb6_hil.errors import StabilityError

    failures = analyse_config(config, simulated=True).failures()
    if not failures:
        return
    if allow_unstable:
        for failure in failures:
            print(f"{source}: warning (--allow-unstable): {failure}", file=sys.stderr)
        return
    raise StabilityError(f"{source}: " + "; ".join(failures) + " (--allow-unstable runs it anyway)")


def run(args: argparse.Namespace) -> int:
    """Handler of ``irb6-hil sim``: 0, or 1 when a trip ended the task on the daemon's path."""
    from irb6_hil.analysis.predictions import (
        f_bound_slide_limit_m,
        predicted_ramp_error_n,
        ramp_speed_m_per_s,
    )
    from irb6_hil.composition import load_config

    config = load_config(args.config, args.overrides, check_stability=False)
    _check_stability(config, args.config, args.allow_unstable)
    if args.record is not None or args.path == "daemon":
        from irb6_hil.logging_setup import configure_logging

        # Events go to stderr, stdout is the report: the recorder's warnings when recording;
        # else errors only (the cycle warns that nothing is recorded, which sim means).
        configure_logging("warning" if args.record is not None else "error")
    metrics, trips = _run_daemon(config, args) if args.path == "daemon" else _run_fast(config, args)
    result: dict[str, Any] = dict(metrics.as_dict())
    result["path"] = args.path
    result["trips"] = trips  # None on the fast path: it has no safety layer to trip
    if ramp_speed_m_per_s(config) != 0.0:  # rising (e > 0) or falling (e < 0) under the tool
        result["predicted_ramp_error_n"] = predicted_ramp_error_n(config)
        result["f_bound_slide_limit_m"] = f_bound_slide_limit_m(config)
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        _print_table(args, metrics, result)
    return 1 if trips else 0


def _run_daemon(config: Any, args: argparse.Namespace) -> tuple[Any, list[dict[str, Any]]]:
    """The daemon's data path; --record keeps its MCAP log, --plot draws from that log."""
    import tempfile

    from irb6_hil.runtime.offline_sim import run_daemon_path, simulated_backends

    if not simulated_backends(config):
        drivers = config.drivers
        print(f"{args.config}: sim runs on sim-daq in place of the configured drivers "
              f"({drivers.force_sensor}, {drivers.actuator}): it never opens real hardware",
              file=sys.stderr)  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="irb6-sim-") as scratch:
        record_dir = args.record
        if record_dir is None and args.plot is not None:
            record_dir = Path(scratch)  # the figure is drawn from the run's log
        run = run_daemon_path(config, args.config, record_dir)
        if args.record is not None:
            print(f"log written to {run.log_dir}", file=sys.stderr)
        if args.plot is not None and run.log_dir is not None:
            from irb6_hil.analysis.loader import load_log
            from irb6_hil.analysis.paper_figure import draw_paper_figure
            from irb6_hil.analysis.plots import paper_figure_data

            data = paper_figure_data(load_log([run.log_dir]))
            draw_paper_figure(data, args.plot, title=_figure_title(args))
    return run.metrics, [trip.as_dict() for trip in run.trips]


def _run_fast(config: Any, args: argparse.Namespace) -> tuple[Any, None]:
    """The controller on the Cartesian (or joint-chain) plant: no sensing, no safety."""
    from irb6_hil.sim.runner import experiment_metrics, run_experiment

    trace = run_experiment(config)
    if args.record is not None:
        from irb6_hil.sim.recording import write_trace_log

        run_dir = write_trace_log(config, trace, args.record, args.config)
        print(f"log written to {run_dir}", file=sys.stderr)
    if args.plot is not None:
        from irb6_hil.analysis.paper_figure import draw_paper_figure

        draw_paper_figure(figure_data(config, trace), args.plot, title=_figure_title(args))
    return experiment_metrics(config, trace), None


def _figure_title(args: argparse.Namespace) -> str:
    return f"{args.config.name}: positions (left), forces (right), adaptation of z (bottom)"


def _print_table(args: argparse.Namespace, metrics: Any, result: dict[str, Any]) -> None:
    from irb6_hil.metrics import format_table

    print(format_table(metrics, title=f"{args.config}: simulated run ({args.path} path)"))
    if "predicted_ramp_error_n" in result:
        label = "predicted ramp error (linearised loop)"
        print(f"  {label:<42} {result['predicted_ramp_error_n']:>10.3f} N")
        label = "slide the f bound allows on this incline"
        print(f"  {label:<42} {result['f_bound_slide_limit_m']:>10.3f} m")
    if result["f_bound_reached_slide_s"] is not None:
        print(
            f"  warning: f reached its bound {result['f_bound_reached_slide_s']:.2f} s into "
            "the slide: from there the bound, not the controller, set the force "
            "(controller.adaptation.bounds.f_offset_m)"
        )
    if result["sensor_saturated"]:
        print(
            f"  warning: the force sensor was saturated for "
            f"{result['sensor_saturated_s']:.3f} s: the measured peak is its limit"
        )
    for trip in result["trips"] or ():
        print(f"  TRIP at cycle {trip['cycle']} ({trip['time_s']:.3f} s): {trip['reason']} "
              f"(category {trip['category']}): {trip['message']}")  # fmt: skip
    if args.plot is not None:
        print(f"figure written to {args.plot}", file=sys.stderr)


def figure_data(config: Any, trace: Any) -> Any:
    """The paper figure's series of a simulated run (``SimTrace``) with its configuration."""
    import math

    import numpy as np

    from irb6_hil.analysis.paper_figure import Bounds, PaperFigureData

    env = config.plant.environment
    slope = math.tan(math.radians(env.incline_deg))
    setpoint = np.where(trace.engaged, (0.0, 0.0, config.task.force_setpoint_n), 0.0)
    return PaperFigureData(
        time_s=trace.time_s,
        position_m=trace.position_m,
        force_n=trace.force_n,
        commanded_m=trace.xc_m,
        force_setpoint_n=setpoint,
        em_n=trace.em_n,
        f_m=trace.f_m,
        kp=trace.kp,
        kd=trace.kd,
        engaged=trace.engaged,
        path_m=trace.path_m,
        phase=trace.phase,
        surface_z_m=env.height_m + trace.position_m[:, 1] * slope,
        bounds=Bounds(**config.controller.adaptation.bounds.model_dump()),
        force_true_n=trace.force_true_n,
    )
