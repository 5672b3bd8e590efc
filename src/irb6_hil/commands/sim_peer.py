"""`irb6-hil sim-peer`: play the five CiA 402 drives, the force sensor and the plant on a CAN
bus."""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any

from irb6_hil.commands import add_set_option

DEFAULT_CONFIG = Path("config/socketcan.yaml")
_POLL_S = 0.2  # how often the main thread looks at the stop event


def register(subparsers: Any) -> None:
    """Add the ``sim-peer`` subcommand."""
    parser = subparsers.add_parser(
        "sim-peer",
        help="simulated CANopen drives, force sensor and plant on a CAN bus (the bus peer)",
        description="Serve the drives (CiA 402, the EDS of drivers.can.eds_file), the CAN force "
        "sensor and the plant on one CAN channel, so that the daemon's CAN backend runs without "
        "hardware. Simulated time advances one period per SYNC frame. Prints 'sim-peer: ready' "
        "once the drives have booted; stops on SIGTERM or SIGINT.",
    )
    parser.add_argument("--interface", default="socketcan", help="python-can interface")
    parser.add_argument("--channel", default="vcan0", help="python-can channel")
    parser.add_argument(
        "--config",
        type=Path,
        default=DEFAULT_CONFIG,
        help=f"configuration (default {DEFAULT_CONFIG})",
    )
    add_set_option(parser)
    parser.add_argument(
        "--plant-factory",
        default=None,
        metavar="MODULE:CALLABLE",
        help="callable(config, period_s) -> plant (default: the project's joint-space plant)",
    )
    parser.add_argument(
        "--idle-exit-s",
        type=float,
        default=0.0,
        help="exit when no SYNC came for this long after the first one (0: never)",
    )
    strict = parser.add_argument_group("strict drives (CiA 301/402 defaults, for tests)")
    strict.add_argument(
        "--strict",
        action="store_true",
        help="drives as the standards' defaults make them: no setpoint time to live, 0x1016 and "
        "0x6007 honoured when written, OD re-initialised by NMT reset (irb6_hil.sim.strict_peer)",
    )
    strict.add_argument(
        "--control",
        choices=("none", "stdio"),
        default="none",
        help="stdio: fault-injection requests as JSON lines on stdin, replies on stdout "
        "(irb6_hil.sim.peer_control); needs --strict",
    )
    strict.add_argument(
        "--mode-display-delay-ms", type=float, default=0.0, help="0x6061 follows 0x6060 this late"
    )
    strict.add_argument(
        "--velocity-unit", choices=("counts_per_s", "rpm"), default="counts_per_s", help="0x60A9"
    )
    strict.add_argument(
        "--velocity-prefix", type=int, default=0, help="0x60A9 power of ten (-3: milli-rpm)"
    )
    strict.add_argument(
        "--encoder-counts", type=int, default=None, help="0x608F/0x6090 increments per rev"
    )
    strict.add_argument(
        "--gear-ratio",
        type=int,
        nargs=2,
        default=(1, 1),
        metavar=("MOTOR", "SHAFT"),
        help="0x6091: motor revolutions per shaft revolutions",
    )
    strict.add_argument("--extra-tpdo", action="store_true", help="TPDO3 enabled at boot")
    strict.add_argument(
        "--other-node", type=int, default=None, help="another node id sending heartbeat + TPDO"
    )
    parser.set_defaults(handler=run)


def _plant_factory(spec: str | None) -> Any:
    from irb6_hil.errors import ConfigError
    from irb6_hil.sim.world import default_plant_factory

    if spec is None:
        return default_plant_factory
    module_name, _, attribute = spec.partition(":")
    try:
        return getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as err:
        raise ConfigError(f"--plant-factory {spec!r}: {err}") from err


def _make_peer(args: argparse.Namespace, config: Any, world: Any) -> Any:
    from irb6_hil.errors import ConfigError
    from irb6_hil.sim.bus_peer import BusPeer
    from irb6_hil.sim.strict_drive import StrictOptions
    from irb6_hil.sim.strict_peer import StrictBusPeer

    where = {"interface": args.interface, "channel": args.channel}
    if not args.strict:
        if args.control != "none":
            raise ConfigError("sim-peer: --control needs --strict")
        return BusPeer(config, world, **where)
    options = StrictOptions(
        mode_display_delay_s=args.mode_display_delay_ms / 1000.0,
        velocity_unit=args.velocity_unit,
        velocity_prefix=args.velocity_prefix,
        encoder_counts_per_rev=args.encoder_counts,
        gear_ratio=tuple(args.gear_ratio),
        extra_tpdo=args.extra_tpdo,
    )
    return StrictBusPeer(config, world, options=options, other_node=args.other_node, **where)


def _start_control(peer: Any, lock: threading.Lock) -> None:
    from irb6_hil.sim.peer_control import serve

    thread = threading.Thread(
        target=serve, args=(peer, sys.stdin, sys.stdout, lock), name="peer-control", daemon=True
    )
    thread.start()


def run(args: argparse.Namespace) -> int:
    """Handler of ``irb6-hil sim-peer``."""
    from irb6_hil.composition import load_config
    from irb6_hil.sim.world import SimWorld

    config = load_config(args.config, args.overrides, check_stability=False)
    period_s = 1.0 / config.runtime.rate_hz
    make_plant = _plant_factory(args.plant_factory)
    world = SimWorld(
        make_plant(config, period_s), period_s, restart=lambda: make_plant(config, period_s)
    )
    stop = threading.Event()
    out_lock = threading.Lock()  # the control thread writes replies on the same stdout

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    peer = _make_peer(args, config, world)
    with peer:
        nodes = ", ".join(str(node) for node in config.drivers.can.node_ids)
        with out_lock:
            print(f"sim-peer: ready on {args.interface} {args.channel} (nodes {nodes})", flush=True)
        if args.control == "stdio":
            _start_control(peer, out_lock)
        seen, progress = 0, time.monotonic()
        while not stop.is_set():  # short waits: a signal only sets the event
            if peer.wait_syncs(seen + 1, _POLL_S):
                seen, progress = peer.syncs, time.monotonic()
            elif args.idle_exit_s and seen and time.monotonic() - progress > args.idle_exit_s:
                with out_lock:
                    print(f"sim-peer: no SYNC for {args.idle_exit_s} s, exiting", flush=True)
                break
    print(f"sim-peer: stopped after {peer.syncs} SYNCs", file=sys.stderr, flush=True)
    return 0
