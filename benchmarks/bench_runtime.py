"""Issue 4 benchmark: the daemon's loop timing next to cyclictest, its CPU use, and 1 kHz.

1. For 60 s at 120 Hz the daemon (real scheduler, control socket served, real-time set-up, a cheap
   FakeCycle) runs in this process while ``cyclictest`` runs at the same period and priority in a
   child process, at the same time: wake-up latency p50/p99/max of both and their ratio; the
   loop's per-cycle compute p50/p99 (wake to end of the cycle's work: step, command drain,
   snapshot publish, notifications); CPU use of this process as a percentage of one core
   (getrusage, all threads, over the loop's wall time).
2. The same loop at 1 kHz for 10 s: skipped slots.

``--quick`` shortens both runs (smoke test). Results go to benchmarks/results_runtime.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from irb6_hil.config.loader import validate
from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.runtime.daemon import Daemon, DaemonOptions
from irb6_hil.runtime.fake_cycle import FakeCycle
from irb6_hil.runtime.sd_notify import SdNotifier

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results_runtime.md"


@dataclass
class LoopRun:
    """What one daemon run measured."""

    rate_hz: float
    seconds: float
    stats: dict[str, Any]
    cpu_percent: float
    realtime: dict[str, Any]
    steal_s: float  # hypervisor steal time on all vCPUs during the measured window


@dataclass
class CyclictestRun:
    """cyclictest's histogram summary (microseconds)."""

    cycles: int
    p50_us: float
    p99_us: float
    max_us: float
    overflows: int
    command: str
    late_by_a_period: int  # wake-ups at least one period late (a loop would have skipped)


WARM_UP_S = 1.0


def steal_seconds() -> float:
    """Time the hypervisor ran something else instead of this VM's CPUs (/proc/stat, all CPUs)."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def run_loop(
    rate_hz: float, seconds: float, priority: int, socket_dir: Path, cpu: int | None
) -> LoopRun:
    """Run the daemon with a cheap FakeCycle; measure ``seconds`` of steady state.

    Start-up (opening, mlockall populating the address space, the full collection before the GC
    is frozen) and a 1 s warm-up are excluded: the histograms are cleared and the CPU clock read
    after it; the daemon then runs ``seconds`` more and is stopped.
    """
    config = validate(
        RuntimeConfig,
        {
            "rate_hz": rate_hz,
            "socket_path": str(socket_dir / f"bench-{int(rate_hz)}.sock"),
            "realtime": {
                "priority": priority,
                "mlockall": True,
                "cpu_affinity": [] if cpu is None else [cpu],
            },
        },
        "bench",
    )
    cycle = FakeCycle(task_cycles=10**12, keep_slots=16)
    daemon = Daemon(cycle, config, DaemonOptions(autostart=True), notifier=SdNotifier({}))
    results: list[Any] = []
    runner = threading.Thread(target=lambda: results.append(daemon.run()), name="bench-daemon")
    runner.start()
    if not daemon.wait_ready(30.0):
        raise RuntimeError("the daemon did not start")
    time.sleep(WARM_UP_S)
    sched = daemon.scheduler
    sched.latency.reset()
    sched.compute.reset()
    cycles_before, skipped_before, overruns_before = (
        sched.cycles,
        sched.skipped_total,
        sched.overruns,
    )
    usage_before = resource.getrusage(resource.RUSAGE_SELF)
    steal_before = steal_seconds()
    wall_before = time.monotonic()
    time.sleep(seconds)
    usage_after = resource.getrusage(resource.RUSAGE_SELF)
    wall = time.monotonic() - wall_before
    steal = steal_seconds() - steal_before
    stats = sched.stats()
    stats["cycles"] = int(stats["cycles"]) - cycles_before  # type: ignore[call-overload]
    stats["skipped_slots"] = int(stats["skipped_slots"]) - skipped_before  # type: ignore[call-overload]
    stats["overruns"] = int(stats["overruns"]) - overruns_before  # type: ignore[call-overload]
    realtime = daemon.status()["runtime"]["realtime"]
    daemon.request_stop("benchmark")
    runner.join(30.0)
    cpu_s = (usage_after.ru_utime - usage_before.ru_utime) + (
        usage_after.ru_stime - usage_before.ru_stime
    )
    return LoopRun(
        rate_hz=rate_hz,
        seconds=wall,
        stats=stats,
        cpu_percent=100.0 * cpu_s / wall,
        realtime=realtime,
        steal_s=steal,
    )


def start_cyclictest(
    period_us: int, seconds: float, priority: int, json_path: Path, cpu: int | None
) -> Any:
    """Start cyclictest (one thread, SCHED_FIFO, mlockall) in the background."""
    command = [
        "cyclictest", "-t1", f"-p{priority}", f"-i{period_us}", f"-D{int(seconds)}",
        "-m", "-q", "-h20000", f"--json={json_path}",
    ]  # fmt: skip
    if cpu is not None:
        command.append(f"-a{cpu}")
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def read_cyclictest(json_path: Path, command: str, period_us: int) -> CyclictestRun:
    """Percentiles from cyclictest's per-microsecond histogram."""
    data = json.loads(json_path.read_text())
    thread = data["thread"]["0"]
    hist = {int(k): int(v) for k, v in thread["histogram"].items()}
    values = np.array(sorted(hist))
    counts = np.array([hist[v] for v in values])
    cumulative = np.cumsum(counts)
    total = int(cumulative[-1])

    def percentile(q: float) -> float:
        rank = max(1, int(np.ceil(q / 100.0 * total)))
        return float(values[int(np.searchsorted(cumulative, rank))])

    return CyclictestRun(
        cycles=int(thread["cycles"]),
        p50_us=percentile(50),
        p99_us=percentile(99),
        max_us=float(thread["max"]),
        overflows=int(thread["cycles"]) - total,
        command=command,
        late_by_a_period=int(counts[values >= period_us].sum()) + int(thread["cycles"]) - total,
    )


def machine_description() -> str:
    """`lscpu | head` and the kernel."""
    lscpu = shutil.which("lscpu")
    text = ""
    if lscpu:
        out = subprocess.run([lscpu], capture_output=True, text=True, check=False).stdout
        text = "\n".join(out.splitlines()[:12])
    return f"{text}\nkernel: {platform.release()} ({platform.version()})"


def machine_block() -> list[str]:
    """The machine description as the closing lines of a results file."""
    return ["Machine (`lscpu | head`):", "", "```", machine_description(), "```", ""]


def _row(name: str, value: str, target: str = "", verdict: str = "") -> str:
    return f"| {name} | {value} | {target} | {verdict} |"


def _ok(good: bool) -> str:
    return "met" if good else "**missed**"


def write_results(
    path: Path,
    loop: LoopRun,
    fast: LoopRun,
    cyclic: CyclictestRun | None,
    fast_cyclic: CyclictestRun | None,
    *,
    quick: bool,
) -> str:
    """The markdown table, written to ``path`` and returned."""
    lat, comp = loop.stats["latency"], loop.stats["compute"]
    rows = [
        "| measurement | result | target | |",
        "|---|---|---|---|",
    ]
    if cyclic is not None:
        ratio = lat["p99_us"] / max(cyclic.p99_us, 1.0)
        rows += [
            _row(
                "wake-up latency p50 / p99 / max, daemon loop",
                f"{lat['p50_us']:.0f} / {lat['p99_us']:.0f} / {lat['max_us']:.0f} us",
            ),
            _row(
                "wake-up latency p50 / p99 / max, cyclictest",
                f"{cyclic.p50_us:.0f} / {cyclic.p99_us:.0f} / {cyclic.max_us:.0f} us",
            ),
            _row(
                "ratio daemon / cyclictest, p50 / p99 / max",
                f"{lat['p50_us'] / max(cyclic.p50_us, 1.0):.2f} / {ratio:.2f} / "
                f"{lat['max_us'] / max(cyclic.max_us, 1.0):.2f}",
                "p99 <= 1.5",
                _ok(ratio <= 1.5),
            ),
        ]
    else:
        rows.append(
            _row(
                "wake-up latency p50 / p99 / max, daemon loop",
                f"{lat['p50_us']:.0f} / {lat['p99_us']:.0f} / {lat['max_us']:.0f} us",
                "cyclictest not run",
            )
        )
    rows += [
        _row(
            "per-cycle compute p50 / p99 / max (cheap FakeCycle)",
            f"{comp['p50_us']:.0f} / {comp['p99_us']:.0f} / {comp['max_us']:.0f} us",
            "p99 <= 200 us",
            _ok(comp["p99_us"] <= 200),
        ),
        _row(
            "CPU, % of one core (whole process, steady state)",
            f"{loop.cpu_percent:.2f} %",
            "<= 5 %",
            _ok(loop.cpu_percent <= 5.0),
        ),
        _row(
            f"{loop.rate_hz:g} Hz run: cycles, skipped slots",
            f"{loop.stats['cycles']}, {loop.stats['skipped_slots']}",
        ),
        _row(
            f"{fast.rate_hz:g} Hz for {fast.seconds:.0f} s: skipped slots, in overrun events "
            "(cycles run)",
            f"{fast.stats['skipped_slots']}, in {fast.stats['overruns']} ({fast.stats['cycles']})",
            "0 skipped",
            _ok(fast.stats["skipped_slots"] == 0),
        ),
        _row(
            f"{fast.rate_hz:g} Hz: latency p99 / max, compute p99",
            f"{fast.stats['latency']['p99_us']:.0f} / {fast.stats['latency']['max_us']:.0f} us, "
            f"{fast.stats['compute']['p99_us']:.0f} us",
        ),
        _row(f"{fast.rate_hz:g} Hz: CPU, % of one core", f"{fast.cpu_percent:.2f} %"),
    ]
    if fast_cyclic is not None:
        rows.append(
            _row(
                "cyclictest at 1 kHz alongside: wake-ups >= 1 period late (events), p99 / max",
                f"{fast_cyclic.late_by_a_period} of {fast_cyclic.cycles}, "
                f"{fast_cyclic.p99_us:.0f} / {fast_cyclic.max_us:.0f} us",
                "",
                "(the machine's own share of misses)",
            )
        )
    rt = loop.realtime
    load = os.getloadavg()
    notes = [
        f"- Date: {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; Python "
        f"{platform.python_version()}; {'QUICK smoke run, not the real numbers' if quick else ''}",
        f"- Loop: {loop.seconds:.0f} s at {loop.rate_hz:g} Hz measured after start-up and a "
        f"{WARM_UP_S:g} s warm-up; SCHED_FIFO "
        f"{'priority ' + str(rt['priority']) if rt['sched_fifo'] else 'refused'}, mlockall "
        f"{'on' if rt['mlockall'] else 'refused'}, GC frozen {rt['gc_frozen']}; control socket "
        "served (idle); cyclictest ran at the same time in its own process.",
        f"- cyclictest: `{cyclic.command}`" if cyclic is not None else "- cyclictest: absent",
        "- Latency = wake time - slot start (both on CLOCK_MONOTONIC); percentiles of the loop "
        "are bin lower edges (1 us bins below 1 ms); cyclictest's are its 1 us histogram.",
        f"- Load average at the end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (shared machine); "
        f"hypervisor steal time during the measured windows: {loop.steal_s:.2f} s "
        f"(120 Hz run), {fast.steal_s:.2f} s (1 kHz run), summed over all vCPUs.",
        "- CPU pinning of the loop thread and cyclictest: "
        f"{loop.realtime['cpu_affinity'] or 'none (both free to run on any CPU)'}.",
    ]
    text = "\n".join(
        [
            "# bench_runtime results",
            "",
            *rows,
            "",
            *notes,
            "",
            *machine_block(),
        ]
    )
    path.write_text(text)
    return text


def _collect(proc: Any, json_path: Path, timeout_s: float, period_us: int) -> CyclictestRun | None:
    if proc is None:
        return None
    try:
        _, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    if proc.returncode == 0 and json_path.exists():
        return read_cyclictest(json_path, " ".join(proc.args), period_us)
    print(f"cyclictest failed ({proc.returncode}): {err.strip()[-500:]}")
    return None


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the table, write benchmarks/results_runtime.md."""
    parser = argparse.ArgumentParser(prog="bench_runtime", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="5 s + 2 s smoke run")
    parser.add_argument("--priority", type=int, default=80)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--no-cyclictest", action="store_true")
    parser.add_argument(
        "--cpu",
        type=int,
        default=-1,
        help="pin both the loop and cyclictest to this CPU (default -1: no pinning, as the "
        "daemon's default config; on a shared VM one pinned vCPU makes both hostage to it)",
    )
    parser.add_argument("--seconds", type=float, help="override the 120 Hz run's length")
    parser.add_argument("--fast-seconds", type=float, help="override the 1 kHz run's length")
    args = parser.parse_args(argv)
    seconds, fast_seconds = (5.0, 2.0) if args.quick else (60.0, 10.0)
    cpu = None if args.cpu < 0 else args.cpu
    seconds = args.seconds or seconds
    fast_seconds = args.fast_seconds or fast_seconds
    rate = 120.0
    period_us = round(1e6 / rate)
    use_cyclictest = not args.no_cyclictest and shutil.which("cyclictest") is not None
    if not args.no_cyclictest and not use_cyclictest:
        print("cyclictest not found (Debian package rt-tests): the loop is measured alone")
    with tempfile.TemporaryDirectory(prefix="irb6-bench-") as tmp:
        tmp_path = Path(tmp)
        slow_json, fast_json = tmp_path / "ct-120.json", tmp_path / "ct-1000.json"
        # cyclictest runs a little longer than the measured window, which lies inside it
        span = seconds + WARM_UP_S + 2
        proc = (
            start_cyclictest(period_us, span, args.priority, slow_json, cpu)
            if use_cyclictest
            else None
        )
        loop = run_loop(rate, seconds, args.priority, tmp_path, cpu)
        cyclic = _collect(proc, slow_json, span + 30, period_us)
        span = fast_seconds + WARM_UP_S + 2
        proc = (
            start_cyclictest(1000, span, args.priority, fast_json, cpu) if use_cyclictest else None
        )
        fast = run_loop(1000.0, fast_seconds, args.priority, tmp_path, cpu)
        fast_cyclic = _collect(proc, fast_json, span + 30, 1000)
    print(write_results(args.out, loop, fast, cyclic, fast_cyclic, quick=args.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
