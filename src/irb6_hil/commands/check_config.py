"""`irb6-hil check-config FILE` (or `--config FILE`): validate a config, print its margins."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from irb6_hil.commands import add_set_option


def register(subparsers: Any) -> None:
    """Add the ``check-config`` subcommand."""
    parser = subparsers.add_parser(
        "check-config",
        help="validate a config and check that the run it describes is stable",
        description="Validate a configuration file, check eq (21) and the closed-loop stability "
        "over the configured environment stiffness range and, when the plant is simulated, on "
        "the simulated surface; print the slowest mode and the largest stable kE for the "
        "configured gains and servo. Exits 1 when the configuration is invalid or the run "
        "would be unstable.",
    )
    parser.add_argument("file", type=Path, nargs="?", help="configuration YAML file")
    # Every other command takes --config FILE; accept it here too rather than fail on it.
    parser.add_argument("--config", type=Path, dest="config_file", metavar="FILE",
                        help="the same as FILE")  # fmt: skip
    parser.add_argument(
        "--verbose",
        "-v",
        action="store_true",
        help="also print the resolved configuration and the worst mode at every kE of the range",
    )
    add_set_option(parser)
    parser.set_defaults(handler=run, parser=parser)


def run(args: argparse.Namespace) -> int:
    """Handler of ``irb6-hil check-config``."""
    import yaml

    from irb6_hil.composition import load_config, stability_report
    from irb6_hil.errors import ConfigError

    if (args.file is None) == (args.config_file is None):
        args.parser.error("give the configuration file once: FILE or --config FILE")
    args.file = args.file or args.config_file
    try:
        config = load_config(args.file, args.overrides, check_stability=False)
        report = stability_report(config, str(args.file))
    except ConfigError as err:
        print(f"invalid configuration:\n{err}", file=sys.stderr)
        return 1
    report = stability_report(config, str(args.file), bound_margin=True)
    if args.verbose:
        print("# resolved configuration")
        print(yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False).rstrip())
        print("\n# stability over the configured kE range (worst kp, kd bound corner)")
        print("\n".join(report.table_lines()))
        print()
    print("\n".join(report.summary_lines()))
    failures = report.failures()
    for failure in failures:
        print(f"{args.file}: FAILED: {failure}", file=sys.stderr)
    if failures:
        return 1
    print(f"{args.file}: ok")
    return 0
