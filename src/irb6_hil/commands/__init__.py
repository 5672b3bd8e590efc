"""One module per `irb6-hil` subcommand; each defines ``register(subparsers)``.

A module's ``register`` adds its parser and sets ``handler`` to a function ``(args) -> int``. Heavy
imports happen inside the handler so that ``irb6-hil --help`` stays fast.
"""

from __future__ import annotations

import argparse


def add_set_option(parser: argparse.ArgumentParser) -> None:
    """The shared ``--set KEY.PATH=VALUE`` option: one config override, repeatable, validated
    like the file (``args.overrides``)."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        help="override one config value for this run, e.g. runtime.rate_hz=250 (repeatable); "
        "validated like the file",
    )
