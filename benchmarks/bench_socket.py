"""Does hammering the control socket cost the loop deadlines? Quiet and hammered, side by side.

One daemon (real scheduler and real-time set-up, a cheap FakeCycle, 120 Hz, task running) is
measured in three windows of equal length, one after the other: quiet, hammered, quiet. While
hammered, two client threads in this process throw garbage, 65 kB lines, unknown commands, half
requests, status and tare requests at the socket as fast as they can, and some clients leave
without reading the reply (``hammer``). Per window: cycles, skipped slots, wake-up latency
p50/p99/max, per-cycle compute p99, the VM's steal time and the requests sent. The quiet windows
are this machine's own share of misses; a socket that disturbed the loop would show in the middle
window only. Unit tests check what the hammering must not change (the daemon answers, only
valid commands reach the cycle); the deadlines are measured here because on this shared VM a
single second can lose a slot to the hypervisor.

``python -m benchmarks.bench_socket [--seconds S]``; results in benchmarks/results_socket.md.
"""

from __future__ import annotations

import argparse
import datetime
import logging
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import structlog

from benchmarks.bench_runtime import WARM_UP_S, machine_block, steal_seconds
from irb6_hil import __version__
from irb6_hil.config.loader import validate
from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.runtime.control_client import send_request
from irb6_hil.runtime.daemon import Daemon, DaemonOptions
from irb6_hil.runtime.fake_cycle import FakeCycle
from irb6_hil.runtime.sd_notify import SdNotifier

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results_socket.md"

# What a misbehaving client sends: bytes, unknown and half requests, a line over the limit.
HAMMER_PAYLOADS = (
    b"\x00\x01\x02garbage\n",
    b'{"cmd": "selfdestruct"}\n',
    b"z" * (65 * 1024) + b"\n",
    b'{"cmd": "status"}\n',
    b'{"cmd": "tare"}\n',
    b'{"cmd": "sta',  # disconnect mid-request
)


def hammer(
    path: str, counts: dict[str, int], stop: threading.Event | None = None, requests: int = 0
) -> None:
    """Send ``HAMMER_PAYLOADS`` in turn, each on a new connection, until ``stop`` is set or
    ``requests`` have been sent; every third client leaves without reading the reply. Counts
    ``sent`` and ``errors`` (OSError on connect, send or receive) in ``counts``, which must be
    this thread's own (``+=`` on a shared dict can lose counts between threads)."""
    i = 0
    while (stop is None or not stop.is_set()) and (requests == 0 or i < requests):
        payload = HAMMER_PAYLOADS[i % len(HAMMER_PAYLOADS)]
        i += 1
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
                sock.settimeout(2.0)
                sock.connect(path)
                sock.sendall(payload)
                if i % 3 == 0:
                    counts["sent"] += 1
                    continue  # vanish without reading the reply
                sock.shutdown(socket.SHUT_WR)
                while sock.recv(65536):
                    pass
            counts["sent"] += 1
        except OSError:
            counts["errors"] += 1


@dataclass
class Window:
    """One measured window."""

    name: str
    seconds: float
    cycles: int
    skipped: int
    latency: dict[str, float]
    compute: dict[str, float]
    steal_s: float
    requests: dict[str, int]


def measure(daemon: Daemon, name: str, seconds: float, hammered: bool) -> Window:
    """``seconds`` of the running daemon, with two hammering clients if ``hammered``."""
    sched = daemon.scheduler
    sched.latency.reset()
    sched.compute.reset()
    cycles, skipped = sched.cycles, sched.skipped_total
    counts = [{"sent": 0, "errors": 0} for _ in range(2 if hammered else 0)]
    stop = threading.Event()
    clients = [
        threading.Thread(target=hammer, args=(daemon.socket_path, own, stop), name="hammer")
        for own in counts
    ]
    steal, wall = steal_seconds(), time.monotonic()
    for client in clients:
        client.start()
    time.sleep(seconds)  # the window's length, not a wait for something
    stop.set()
    for client in clients:
        client.join(10.0)
    stats = sched.stats()
    return Window(
        name,
        time.monotonic() - wall,
        sched.cycles - cycles,
        sched.skipped_total - skipped,
        stats["latency"],  # type: ignore[arg-type]
        stats["compute"],  # type: ignore[arg-type]
        steal_seconds() - steal,
        {key: sum(own[key] for own in counts) for key in ("sent", "errors")},
    )


def run(seconds: float, priority: int, socket_dir: Path) -> list[Window]:
    """Quiet, hammered, quiet: ``seconds`` each, one daemon, after start-up and a warm-up."""
    config = validate(
        RuntimeConfig,
        {
            "rate_hz": 120.0,
            "socket_path": str(socket_dir / "bench-socket.sock"),
            "realtime": {"priority": priority, "mlockall": True},
        },
        "bench",
    )
    daemon = Daemon(
        FakeCycle(task_cycles=10**12, keep_slots=16),
        config,
        DaemonOptions(autostart=True),
        notifier=SdNotifier({}),
    )
    results: list[Any] = []
    runner = threading.Thread(target=lambda: results.append(daemon.run()), name="bench-daemon")
    runner.start()
    try:
        if not daemon.wait_ready(30.0):
            raise RuntimeError("the daemon did not start")
        time.sleep(WARM_UP_S)
        windows = [
            measure(daemon, "quiet", seconds, hammered=False),
            measure(daemon, "hammered", seconds, hammered=True),
            measure(daemon, "quiet again", seconds, hammered=False),
        ]
        status = send_request(daemon.socket_path, "status")
        if status.get("state") != "RUNNING":
            raise RuntimeError(f"the daemon left RUNNING: {status.get('state')}")
    finally:
        daemon.request_stop("benchmark")
        runner.join(30.0)
    return windows


def write_results(path: Path, windows: list[Window], priority: int) -> str:
    """The markdown table, written to ``path`` and returned."""
    rows = [
        "| window | cycles | skipped slots | latency p50 / p99 / max (us) | compute p99 (us) "
        "| steal (s) | requests sent / errors |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for w in windows:
        lat = w.latency
        rows.append(
            f"| {w.name} | {w.cycles} | {w.skipped} "
            f"| {lat['p50_us']:.0f} / {lat['p99_us']:.0f} / {lat['max_us']:.0f} "
            f"| {w.compute['p99_us']:.0f} | {w.steal_s:.2f} "
            f"| {w.requests['sent']} / {w.requests['errors']} |"
        )
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    text = "\n".join(
        [
            "# bench_socket results",
            "",
            *rows,
            "",
            f"- Date: {now}; irb6-hil {__version__}; Python {sys.version.split()[0]}; "
            f"`python -m benchmarks.bench_socket --seconds {windows[0].seconds:.0f}`.",
            f"- One daemon at 120 Hz (SCHED_FIFO priority {priority}, mlockall on, FakeCycle, "
            "task running), the three windows one after the other after a 1 s warm-up.",
            "- Steal: hypervisor steal time during the window, summed over all vCPUs (/proc/stat).",
            "",
            *machine_block(),
        ]
    )
    path.write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    """Run the three windows, print the table, write benchmarks/results_socket.md."""
    parser = argparse.ArgumentParser(prog="bench_socket", description=__doc__)
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each window")
    parser.add_argument("--priority", type=int, default=80)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    # the socket logs every command at INFO: thousands of tares while hammered
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    with tempfile.TemporaryDirectory(prefix="irb6-bench-") as tmp:
        windows = run(args.seconds, args.priority, Path(tmp))
    print(write_results(args.out, windows, args.priority))
    return 0


if __name__ == "__main__":
    sys.exit(main())
