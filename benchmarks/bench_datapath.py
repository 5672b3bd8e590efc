"""Issue 22: the real data path, measured from outside the daemon.

Every part runs `irb6-hil run` as a subprocess and measures it only through what a user has: the
CLI, the control socket, the MCAP log (per-cycle wake-up latency and compute from the timing
channel), process ids and /proc. So the same benchmark measures the daemon before and after the
loop moves into a process of its own.

1. **Beside cyclictest**: config/sim.yaml (sim-daq, the full safety pipeline, recording on, the
   live view on a free port with nobody watching), the paper task started over the control socket,
   then idle, for ``--seconds``; cyclictest at the same period (8333 us) and priority over the same
   span. Wake-up latency p50/p99/max of both, compute p50/p99/max of the daemon.
2. **Control plane flooded beside two CPU burners** (datapath_flood): interleaved windows, quiet,
   two burners alone and flooded, each starting the paper task; per window skipped slots, wake-up
   p99 (the daemon's and cyclictest's), deadline trips, and host stalls counted apart.
3. **CAN on the cross-process test bus** (datapath_can): the strict bus peer in its own process on
   python-can's udp_multicast bus on loopback, two burners, paper tasks back to back for
   ``--can-seconds`` (default ``$BENCH_CAN_MINUTES`` minutes, else 10): false TPDO, sensor and
   deadline trips, host stalls apart.

    python -m benchmarks.bench_datapath [--parts 1,2,3] [--seconds 38] [--window-seconds 12]
        [--windows 15] [--can-seconds 600] [--no-cyclictest] [--keep DIR]

``--keep DIR`` works in DIR and leaves the daemons' logs, MCAP files and cyclictest output there
for analysis (``irb6-hil analyze DIR/p3/logs/...``); without it a temporary directory is removed.

Results in benchmarks/results_datapath.md (one section per part; a part run alone keeps the
others' sections).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from math import nan
from pathlib import Path
from typing import Any

from benchmarks import datapath_can, datapath_flood
from benchmarks.datapath_results import (
    RESULTS,
    command_line,
    processes_text,
    stamp,
    table,
    triple,
    write_part,
)
from benchmarks.datapath_run import (
    PRIORITY,
    Cyclictest,
    CyclictestSpan,
    DataPathDaemon,
    fifo_permitted,
    free_port,
    load_text,
    percentiles_us,
    timing_between,
    wake_latency_slept_ns,
    would_trip,
)

WARM_UP_S = 1.0  # after ready: the first cycles' page faults and caches are not the steady state


@dataclass
class WakeupRun:
    """Part 1's measurements."""

    span: CyclictestSpan
    timing: dict[str, Any]
    trips: list[str]
    status: dict[str, Any]
    ids: dict[str, Any]
    exit_code: int
    load: str


def run_wakeup(work: Path, seconds: int, *, cyclictest: bool, priority: int) -> WakeupRun:
    """The daemon on sim.yaml, the paper task then idle, cyclictest over the same span."""
    daemon = DataPathDaemon(work, {"record.live.port": str(free_port())})
    try:
        daemon.wait_ready()
        time.sleep(WARM_UP_S)
        meter = Cyclictest(seconds, work, enabled=cyclictest, priority=priority)
        reply = daemon.request("start")
        if not reply.get("ok"):
            raise RuntimeError(f"the paper task did not start: {reply}")
        span = meter.finish()
        status = daemon.status()
        ids = daemon.process_ids(status)
        load = load_text()
    finally:
        code = daemon.stop()
    log = daemon.log()
    trips = [e.message for e in log.trips() if span.start_ns <= e.log_time_ns < span.end_ns]
    timing = timing_between(log, span.start_ns, span.end_ns)
    return WakeupRun(span, timing, trips, status, ids, code, load)


LATENCY_NOTE = (
    "- Daemon latency: per cycle from the MCAP timing channel, over the cycles whose deadline "
    "lies in cyclictest's span (numpy percentiles, linear); cyclictest's from its 1 us "
    "histogram. The log's field is wake-up minus the deadline of the slot the cycle ran: a "
    "wake-up a period late or more moves the cycle to the latest slot begun and shows as skipped "
    "slots, so it never exceeds a period. The second row counts that lateness too (against the "
    "first slot after the previous cycle's wake-up plus logged compute), but also any work after "
    "the record that crossed a slot (command application, the status snapshot). The status "
    "histogram is the scheduler's own, against the slot slept for as cyclictest measures, over "
    "the whole run."
)


def wakeup_rows(run: WakeupRun) -> list[list[str]]:
    """Part 1's table: the daemon's latencies, cyclictest's, their ratio, the compute."""
    timing, span = run.timing, run.span
    wake = percentiles_us(timing["wake_latency"])
    own = run.status["runtime"].get("latency") or dict.fromkeys(("p50_us", "p99_us", "max_us"), nan)
    rows = [
        ["daemon wake-up latency (the log's wake_latency: against the slot run)", triple(wake)],
        [
            "daemon, the cycle's start against the first slot after its predecessor's logged end",
            triple(percentiles_us(wake_latency_slept_ns(timing))),
        ],
        [
            "daemon's own histogram, against the slot slept for, start-up to the span's end "
            "(status runtime.latency)",
            triple((own["p50_us"], own["p99_us"], own["max_us"])),
        ],
    ]
    if span.run is not None:
        ct = (span.run.p50_us, span.run.p99_us, span.run.max_us)
        ratios = " / ".join(f"{d / max(c, 1.0):.2f}" for d, c in zip(wake, ct, strict=True))
        rows += [
            ["cyclictest wake-up latency", triple(ct)],
            ["ratio daemon (first row) / cyclictest", ratios],
        ]
    compute = percentiles_us(timing["compute"])
    return [*rows, ["daemon per-cycle compute (the log's compute field)", triple(compute)]]


def wakeup_text(run: WakeupRun, seconds: int, command: str) -> str:
    """Part 1's section of the results file."""
    timing, span = run.timing, run.span
    rt = run.status["runtime"].get("realtime", {})
    fifo = "SCHED_FIFO refused"
    if rt.get("sched_fifo"):
        fifo = f"SCHED_FIFO priority {rt.get('priority')}"
    ct_text = f"`{span.run.command.split(' --json')[0]}`" if span.run else span.error
    late = "-" if span.late is None else str(span.late)
    lines = [
        f"## Part 1: the data path beside cyclictest ({stamp()})",
        "",
        table(["measurement", "p50 / p99 / max (us)"], wakeup_rows(run)),
        "",
        f"- {command}: `irb6-hil run --config config/sim.yaml` as a subprocess (sim-daq, "
        "full safety pipeline, recording on, live view on a free port, nobody watching); the paper "
        f"task started over the control socket at the span's start, then idle; span {seconds} s "
        f"after ready + {WARM_UP_S:g} s.",
        f"- Daemon (status runtime.realtime): {fifo}, mlockall {rt.get('mlockall')}, GC frozen "
        f"{rt.get('gc_frozen')}; "
        f"{timing['cycle'].size} cycles in the span, {int(timing['skipped'].sum())} slots skipped, "
        f"{int(timing['overrun'].sum())} late cycles, {would_trip(timing)} deadline trips by the "
        f"default limit, trips logged: {run.trips or 'none'}; exit code after SIGTERM "
        f"{run.exit_code}.",
        f"- cyclictest: {ct_text}; wake-ups a period late or more: {late}.",
        f"- Host: load average {run.load} (1 / 5 / 15 min) at the end; hypervisor steal in the "
        f"span {span.steal_s:.2f} s (all vCPUs).",
        f"- Processes: {processes_text(run.ids)}.",
        LATENCY_NOTE,
    ]
    return "\n".join(lines)


def _can_seconds(value: float | None) -> float:
    if value is not None:
        return value
    return 60.0 * float(os.environ.get("BENCH_CAN_MINUTES", "10"))


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bench_datapath", description=__doc__.split("\n\n")[0])
    parser.add_argument("--parts", default="1,2,3", help="which parts, e.g. 1,3")
    parser.add_argument("--seconds", type=int, default=38, help="part 1's span")
    parser.add_argument(
        "--window-seconds", type=int, default=12, help="part 2's windows (short: the host drifts)"
    )
    parser.add_argument(
        "--windows", type=int, default=15, help="part 2: quiet, burners, flooded, quiet, ..."
    )
    parser.add_argument(
        "--can-seconds", type=float, help="part 3's length (default $BENCH_CAN_MINUTES or 10 min)"
    )
    parser.add_argument(
        "--peer-priority",
        type=int,
        default=datapath_can.PEER_PRIORITY,
        help="part 3: the bus peer's SCHED_FIFO priority (0: SCHED_OTHER, beside the burners)",
    )
    parser.add_argument("--no-cyclictest", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS, help="the results file")
    parser.add_argument(
        "--keep", type=Path, help="work in this directory and keep it (logs for analysis)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the parts asked for, print each section, write benchmarks/results_datapath.md."""
    args = _parser().parse_args(argv)
    command = command_line(sys.argv[1:] if argv is None else argv)
    parts = {int(p) for p in args.parts.split(",") if p.strip()}
    cyclictest = not args.no_cyclictest and shutil.which("cyclictest") is not None
    if not args.no_cyclictest and not cyclictest:
        print("cyclictest not found (Debian package rt-tests): host stalls from steal time only")
    priority = PRIORITY if fifo_permitted() else 0
    if priority == 0:
        print("SCHED_FIFO is refused here: cyclictest runs at SCHED_OTHER, the daemon warns")
    with contextlib.ExitStack() as stack:
        if args.keep is not None:
            args.keep.mkdir(parents=True, exist_ok=True)
            work = args.keep.resolve()
        else:
            work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="irb6-bench-")))
        if 1 in parts:
            run = run_wakeup(work / "p1", args.seconds, cyclictest=cyclictest, priority=priority)
            _write(1, wakeup_text(run, args.seconds, command), args.out)
        if 2 in parts:
            windows = datapath_flood.run(
                work / "p2", args.window_seconds, args.windows, cyclictest, priority
            )
            _write(2, datapath_flood.section(windows, args.window_seconds, command), args.out)
        if 3 in parts:
            result = datapath_can.run(
                work / "p3", _can_seconds(args.can_seconds), cyclictest, args.peer_priority
            )
            _write(3, datapath_can.section(result, command), args.out)
    return 0


def _write(number: int, text: str, path: Path) -> None:
    print(text, flush=True)
    write_part(number, text, path)


if __name__ == "__main__":
    sys.exit(main())
