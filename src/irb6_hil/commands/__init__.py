"""One module per `irb6-hil` subcommand; each defines ``register(subparsers)``.

A module's ``register`` adds its parser and sets ``handler`` to a function ``(args) -> int``. Heavy
imports happen inside the handler so that ``irb6-hil --help`` stays fast.
"""
