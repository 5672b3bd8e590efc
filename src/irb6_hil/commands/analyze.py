"""`irb6-hil analyze LOG... [--json] [--plot DIR]`: the paper's metrics and loop timing of runs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    """Add the ``analyze`` subcommand."""
    parser = subparsers.add_parser(
        "analyze",
        help="metrics, timing and trips of recorded runs",
        description="For every LOG (a .mcap file or the directory of a rotated run) print the "
        "paper's metrics (computed by the same code as `irb6-hil sim`), the loop timing "
        "percentiles, skipped slots, lost cycles and safety trips.",
    )
    parser.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="one run per argument")
    parser.add_argument(
        "--json", action="store_true", help="one JSON object per run and line (JSON Lines)"
    )
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write PNG figures into DIR")
    parser.add_argument("--validate-crcs", action="store_true", help="check chunk CRCs")
    parser.set_defaults(handler=run)


def analyse(path: Path, plot_dir: Path | None, validate_crcs: bool) -> dict[str, Any]:
    """Everything ``analyze`` reports about one run, as JSON values."""
    from irb6_hil.analysis.loader import load_log
    from irb6_hil.analysis.log_metrics import log_metrics_input
    from irb6_hil.analysis.tasks import split_tasks
    from irb6_hil.metrics import compute_metrics

    log = load_log(path, validate_crcs=validate_crcs)
    result: dict[str, Any] = {"log": str(path), "truncated": log.truncated}
    trips = log.trips()
    if log.cycles:
        series = log_metrics_input(log)
        result.update(compute_metrics(series).as_dict())
        setpoint_z = log.logged_force_setpoint_z()
        result["tasks"] = [task.as_dict() for task in split_tasks(series, trips, setpoint_z)]
    result["timing"] = log.timing_summary()
    result["trips"] = [{"t": e.t, "message": e.message} for e in trips]
    if plot_dir is not None and log.cycles:
        from irb6_hil.analysis.plots import write_plots

        stem = path.stem if path.is_file() else path.name
        result["plots"] = [str(p) for p in write_plots(log, plot_dir, stem)]
    return result


def format_text(result: dict[str, Any]) -> str:
    """The metrics table (as ``sim`` prints it), then timing and trips."""
    from irb6_hil.metrics import format_table

    lines = []
    title = result["log"] + (" (truncated)" if result["truncated"] else "")
    if "cycles" in result:
        lines.append(format_table(result, title=title))
    else:
        lines.append(f"{title}: no cycles")
    lines += format_tasks(result.get("tasks", []))
    timing = result["timing"]
    for key, label in (("wake_latency_us", "wake-up latency"), ("compute_us", "compute time")):
        if key in timing:
            p = timing[key]
            text = "  ".join(f"{q} {p[q]:.0f}" for q in ("p50", "p99", "p99.9", "max"))
            lines.append(f"  {label + ' [us]':<42} {text}")
    for key, label in (("skipped_slots", "skipped slots"), ("overruns", "overruns")):
        if key in timing:
            lines.append(f"  {label:<42} {timing[key]:>10d}")
    lines += format_loss(timing)
    lines.append(f"  {'safety trips':<42} {len(result['trips']):>10d}")
    lines += [f"    {trip['t']:9.3f} s  {trip['message']}" for trip in result["trips"]]
    return "\n".join(lines)


def format_loss(timing: dict[str, Any]) -> list[str]:
    """Cycles lost in gaps, and what is known of the run's tail after the last logged cycle.

    A file whose recorder was killed never says "0 lost": its tail is gone, how much is not in
    the file, at most the recorded flush interval.
    """
    if "lost_cycles" not in timing:
        return []
    label = "cycles lost by the recorder"
    tail = timing.get("tail", {})
    if tail.get("finished", True):
        return [f"  {label:<42} {timing['lost_cycles']:>10d}"]
    bound = tail.get("lost_max_s")
    up_to = f"up to {bound:.2f} s" if bound is not None else "an unknown span"
    last = tail.get("last_cycle_t")
    after = f" after the last logged cycle at {last:.3f} s" if last is not None else ""
    return [
        f"  {label:<42} {timing['lost_cycles']:>10d} in gaps, and the tail",
        f"    the recorder did not finish the file (killed?): {up_to} lost{after}",
    ]


# A single task that starts within this of the log's start is what the run-wide table shows.
TASK_AT_LOG_START_S = 0.05
# (heading, key, width, format) of the per-task table's metric columns
TASK_COLUMNS = (
    ("impact s", "impact_time_s", 9, ".3f"),
    ("peak N", "impact_peak_n", 8, ".2f"),
    ("settle s", "settling_time_s", 9, ".3f"),
    ("slide Fz N", "slide_mean_fz_n", 11, ".3f"),
    ("err std N", "slide_std_error_n", 10, ".3f"),
    ("Fy/|Fz|", "friction_ratio", 8, ".3f"),
)


def format_tasks(tasks: list[dict[str, Any]]) -> list[str]:
    """One line per task, when the run-wide table does not already say it all: several tasks,
    or one that started after the log did (the run-wide times count from the log's start)."""
    if not tasks or (len(tasks) == 1 and tasks[0]["start_t"] <= TASK_AT_LOG_START_S):
        return []
    heading = f"    {'#':>3} {'start s':>9}  {'last phase':<22}" + "".join(
        f" {title:>{width}}" for title, _key, width, _fmt in TASK_COLUMNS
    )
    lines = [f"  tasks: {len(tasks)} (times from each task's start, the move left out)", heading]
    for task in tasks:
        ended = task["last_phase"]
        if task["trips"]:
            ended += ", " + task["trips"][0].split(" ", 1)[0]  # the trip's reason
        elif task["log_ends"]:
            ended += ", log ends"
        cells = "".join(
            f" {'-' if task[key] is None else format(task[key], fmt):>{width}}"
            for _title, key, width, fmt in TASK_COLUMNS
        )
        lines.append(f"    {task['index']:>3} {task['start_t']:>9.3f}  {ended:<22}{cells}")
    return lines


def run(args: argparse.Namespace) -> int:
    """Handler of ``irb6-hil analyze``."""
    from irb6_hil.commands.progress import Progress

    progress = Progress(len(args.logs), "logs")
    try:
        for done, path in enumerate(args.logs, start=1):
            result = analyse(path, args.plot, args.validate_crcs)
            progress.step(done, path.name)
            if args.json:
                print(json.dumps(result, sort_keys=True))
            else:
                print(format_text(result))
    finally:
        progress.close()
    return 0
