"""`irb6-hil replay LOG [--config OTHER]`: feed a recorded run's inputs through the controller."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from irb6_hil.commands import add_set_option


def register(subparsers: Any) -> None:
    """Add the ``replay`` subcommand."""
    parser = subparsers.add_parser(
        "replay",
        help="feed a recorded run's sensor and encoder inputs through the controller again",
        description="Replay the logged sensor and encoder inputs of a run (an .mcap file or a "
        "run directory) through the controller and the safety layer. With the run's own "
        "configuration the motor commands must match the log bit for bit; with --config OTHER "
        "a new log is written and the metrics of both are printed side by side.",
    )
    parser.add_argument("log", nargs="+", type=Path, metavar="LOG")
    parser.add_argument("--config", type=Path, metavar="OTHER", help="replay with this config")
    add_set_option(parser)
    parser.add_argument("--out", type=Path, metavar="DIR", help="where the replay's log goes")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Handler of ``irb6-hil replay``."""
    from irb6_hil.analysis.loader import load_log
    from irb6_hil.analysis.replay import replay
    from irb6_hil.commands.progress import Progress
    from irb6_hil.composition import load_config, logged_config
    from irb6_hil.logging_setup import configure_logging
    from irb6_hil.metrics import compute_metrics

    configure_logging("warning")  # events go to stderr; stdout is the report
    other = load_config(args.config, args.overrides) if args.config is not None else None
    logged = load_log(list(args.log))
    config = other if other is not None else logged_config(logged, str(args.log[0]))
    progress = Progress(logged.cycles, "cycles")
    try:
        result = replay(
            list(args.log),
            config,
            args.out,
            run=logged,
            on_progress=lambda done, _n: progress.step(done),
        )
    finally:
        progress.close()
    original = compute_metrics(logged.metrics_input()).as_dict()
    replayed = compute_metrics(load_log([result.log_dir]).metrics_input()).as_dict()
    report = {
        "cycles": result.cycles,
        "matching_cycles": result.matching_cycles,
        "exact": result.exact,
        "first_mismatch": result.first_mismatch,
        "replay_log": str(result.log_dir),
        "lost_input_cycles": result.lost_input_cycles,
        "first_lost_cycle": result.first_lost_cycle,
        "original": original,
        "replayed": replayed,
    }
    if args.json:
        print(json.dumps(report, sort_keys=True))
    else:
        verdict = (
            "bit for bit" if result.exact else f"first differs at cycle {result.first_mismatch}"
        )
        print(f"replayed {result.cycles} cycles; {result.matching_cycles} commands as logged "
              f"({verdict}); new log: {result.log_dir}")  # fmt: skip
        if result.lost_input_cycles:
            print(f"  the log lost {result.lost_input_cycles} cycles (the first was cycle "
                  f"{result.first_lost_cycle}); commands after that depend on inputs it does "
                  "not hold")  # fmt: skip
        print(f"  {'metric':<34} {'original':>12} {'replayed':>12}")
        for key, value in original.items():
            print(f"  {key:<34} {_text(value):>12} {_text(replayed.get(key)):>12}")
    return 0 if (result.exact or other is not None) else 1


def _text(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)
