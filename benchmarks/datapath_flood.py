"""bench_datapath part 2: the daemon's data path with its control plane flooded beside two CPU
burners, in windows interleaved with quiet ones and with windows of the two burners alone.

One `irb6-hil run` on config/sim.yaml for all windows. Every window starts the paper task over
the control socket (it runs about 8 s, then the daemon idles), then runs cyclictest over the
window's span. A flooded window has, besides, another process (its own interpreter, as a real
client) sending at once: 10,000 pipelined status requests on one connection, start requests whose
task text is a 340-byte YAML alias bomb, and ten clients trickling a byte each (bench_socket's
attack clients); and two processes spinning at SCHED_OTHER on both CPUs. A burners window has
the two spinning processes and no flood: beside it, a flooded window shows what the flood alone
costs the loop, apart from what busy CPUs cost any thread that wakes on them (cyclictest's p99 in
the same windows shows the host's share).

Per window, from the MCAP log's timing channel: skipped slots, wake-up latency, compute, deadline
trips logged (and what the default limit would raise had the first not latched). Host stalls
are counted apart: hypervisor steal in the window (/proc/stat) and cyclictest's wake-ups a period
late or more in the same window (the host delayed a SCHED_FIFO thread of another process too). A
trip in a window with such a stall is explained; the target is 0 unexplained trips, and a
flooded window's wake-up p99 within 1.2x of the quiet windows' median p99.
"""

from __future__ import annotations

import json
import multiprocessing
import socket
import statistics
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.bench_socket import ALIAS_BOMB, _send_all, _tricklers
from benchmarks.datapath_results import processes_text, stamp, table, triple
from benchmarks.datapath_run import (
    Burners,
    Cyclictest,
    CyclictestSpan,
    DataPathDaemon,
    free_port,
    load_text,
    percentiles_us,
    timing_between,
    wake_latency_slept_ns,
    would_trip,
)

P99_RATIO = 1.2  # issue 22: flooded wake-up p99 within this of the quiet windows' median p99
QUIET, BURNERS, FLOODED = "quiet", "2 burners", "flooded + 2 burners"
KINDS = (QUIET, BURNERS, FLOODED)  # the windows' order, repeated
CONNECT_S = 0.5  # the flood's clients connect before the window opens
BOMB_LINE = json.dumps({"cmd": "start", "task": {"name": "bomb.yaml", "yaml": ALIAS_BOMB}})


def _status_pipeline(path: str, counts: dict[str, int], stop: threading.Event) -> None:
    """10,000 status requests written at once on one connection, again when it closes; counts
    the replies read (``sent``: reply lines) and OSErrors."""
    while not stop.is_set():
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
                sock.settimeout(1.0)
                sock.connect(path)
                payload = b'{"cmd":"status"}\n' * 10_000
                threading.Thread(target=_send_all, args=(sock, payload), daemon=True).start()
                while not stop.is_set():
                    try:
                        chunk = sock.recv(65536)
                    except TimeoutError:
                        continue
                    if not chunk:
                        break
                    counts["sent"] += chunk.count(b"\n")
        except OSError:
            counts["errors"] += 1


def _alias_bombs(path: str, counts: dict[str, int], stop: threading.Event) -> None:
    """Start requests carrying the alias bomb as task text, each on a new connection."""
    while not stop.is_set():
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
                sock.settimeout(5.0)
                sock.connect(path)
                sock.sendall(BOMB_LINE.encode() + b"\n")
                sock.shutdown(socket.SHUT_WR)
                while sock.recv(65536):
                    pass
            counts["sent"] += 1
        except OSError:
            counts["errors"] += 1


def flooder(path: str, ready: Any, stop: Any, result: Any) -> None:
    """The flood process: the three clients (``ready`` set once they run) until ``stop`` is set;
    their counts into ``result``."""
    own = {name: {"sent": 0, "errors": 0} for name in ("status", "bombs", "tricklers")}
    flag = threading.Event()
    targets = {"status": _status_pipeline, "bombs": _alias_bombs, "tricklers": _tricklers}
    threads = [
        threading.Thread(target=targets[name], args=(path, own[name], flag), daemon=True)
        for name in own
    ]
    for thread in threads:
        thread.start()
    ready.set()
    stop.wait()
    flag.set()
    for thread in threads:
        thread.join(10.0)
    result.put(own)


@dataclass
class FloodWindow:
    """One window: what ran beside the daemon and what both saw."""

    kind: str  # QUIET, BURNERS or FLOODED
    span: CyclictestSpan
    start_reply: dict[str, Any]
    reset_before: bool
    requests: dict[str, dict[str, int]] = field(default_factory=dict)
    timing: dict[str, Any] = field(default_factory=dict)
    trips: list[str] = field(default_factory=list)

    @property
    def flooded(self) -> bool:
        return self.kind == FLOODED

    @property
    def unexplained_trips(self) -> int:
        return 0 if self.span.host_stall else len(self.trips)


@dataclass
class FloodRun:
    """Every window, the daemon's processes and how it ended."""

    windows: list[FloodWindow]
    ids: dict[str, Any]
    exit_code: int
    load: str


def _window(daemon: DataPathDaemon, kind: str, seconds: int, work: Path, **kw: Any) -> FloodWindow:
    """One window; the flood process and the burners exist only inside it."""
    reset = daemon.status()["state"] == "FAULT"
    if reset:
        daemon.request("reset")
    reply = daemon.request("start")
    if kind == QUIET:
        span = Cyclictest(seconds, work, **kw).finish()
        return FloodWindow(kind, span, reply, reset)
    if kind == BURNERS:
        with Burners(2, seconds + 90):
            time.sleep(CONNECT_S)  # as a flooded window waits for its clients
            span = Cyclictest(seconds, work, **kw).finish()
        return FloodWindow(kind, span, reply, reset)
    ctx = multiprocessing.get_context("spawn")
    ready, stop, result = ctx.Event(), ctx.Event(), ctx.Queue()
    proc = ctx.Process(target=flooder, args=(daemon.socket_path, ready, stop, result))
    with Burners(2, seconds + 90):
        proc.start()
        if not ready.wait(60):  # its imports take seconds on a loaded host
            raise RuntimeError("the flood process did not start")
        time.sleep(CONNECT_S)  # its clients connect and send before the window opens
        span = Cyclictest(seconds, work, **kw).finish()
        stop.set()
        requests = result.get(timeout=60)
        proc.join(30)
    return FloodWindow(kind, span, reply, reset, requests)


def run(work: Path, seconds: int, count: int, cyclictest: bool, priority: int) -> FloodRun:
    """``count`` windows of ``seconds``: quiet, burners, flooded, quiet, ..."""
    daemon = DataPathDaemon(work, {"record.live.port": str(free_port())})
    try:
        daemon.wait_ready()
        windows = [
            _window(daemon, KINDS[i % 3], seconds, work, enabled=cyclictest, priority=priority)
            for i in range(count)
        ]
        status = daemon.status()
        ids, load = daemon.process_ids(status), load_text()
    finally:
        code = daemon.stop()
    log = daemon.log()
    for w in windows:
        w.timing = timing_between(log, w.span.start_ns, w.span.end_ns)
        w.trips = [
            e.message for e in log.trips() if w.span.start_ns <= e.log_time_ns < w.span.end_ns
        ]
    return FloodRun(windows, ids, code, load)


def _requests(w: FloodWindow) -> str:
    if not w.flooded:
        return "-"
    return ", ".join(f"{k} {v['sent']}/{v['errors']}" for k, v in w.requests.items())


def _row(w: FloodWindow) -> list[str]:
    timing = w.timing
    late = "-" if w.span.late is None else str(w.span.late)
    meter = w.span.run
    return [
        w.kind,
        str(timing["cycle"].size),
        str(int(timing["skipped"].sum())),
        triple(percentiles_us(timing["wake_latency"])),
        f"{percentiles_us(wake_latency_slept_ns(timing))[1]:.0f}",
        triple(percentiles_us(timing["compute"])),
        f"{len(w.trips)} ({w.unexplained_trips}); limit {would_trip(timing)}",
        f"{w.span.steal_s:.2f}",
        "-" if meter is None else f"{meter.p99_us:.0f}",
        late,
        _requests(w),
    ]


def _median_p99(windows: list[FloodWindow], kind: str, cyclictest: bool = False) -> float:
    """The median over the windows of one kind of their wake-up p99 (the daemon's or
    cyclictest's), nan for none."""
    values = [
        (w.span.run.p99_us if w.span.run is not None else float("nan"))
        if cyclictest
        else percentiles_us(w.timing["wake_latency"])[1]
        for w in windows
        if w.kind == kind
    ]
    return statistics.median(values) if values else float("nan")


def flood_share(windows: list[FloodWindow]) -> str:
    """The flood's own cost, met or missed: the flooded windows' median wake-up p99 within
    ``P99_RATIO`` of the burners windows' (the same busy CPUs without the flood)."""
    flooded, burners = _median_p99(windows, FLOODED), _median_p99(windows, BURNERS)
    ratio = flooded / burners
    return f"{flooded:.0f} against {burners:.0f} us = {ratio:.2f}x: " + (
        "met" if ratio <= P99_RATIO else "**missed**"
    )


def shares(windows: list[FloodWindow]) -> str:
    """What the burners and the flood each cost at p99, the daemon's beside cyclictest's."""
    daemon = {kind: _median_p99(windows, kind) for kind in KINDS}
    meter = {kind: _median_p99(windows, kind, cyclictest=True) for kind in KINDS}

    def ratios(p99: dict[str, float]) -> str:
        burners, flood = p99[BURNERS] / p99[QUIET], p99[FLOODED] / p99[BURNERS]
        return (
            f"{p99[QUIET]:.0f} / {p99[BURNERS]:.0f} / {p99[FLOODED]:.0f} us: burners "
            f"{burners:.2f}x quiet, flood + burners {flood:.2f}x burners"
        )

    return f"daemon {ratios(daemon)}; cyclictest {ratios(meter)}"


def verdicts(windows: list[FloodWindow]) -> tuple[str, str]:
    """The two targets, met or missed, with the numbers behind them."""
    p99 = {id(w): percentiles_us(w.timing["wake_latency"])[1] for w in windows}
    quiet = statistics.median(p99[id(w)] for w in windows if w.kind == QUIET)
    flooded = [p99[id(w)] for w in windows if w.flooded]
    worst = max(flooded, default=float("nan"))
    ratio_ok = bool(flooded) and worst <= P99_RATIO * quiet
    unexplained = sum(w.unexplained_trips for w in windows)
    trips = f"{unexplained} unexplained of {sum(len(w.trips) for w in windows)} logged: " + (
        "met" if unexplained == 0 else "**missed**"
    )
    median = statistics.median(flooded) if flooded else float("nan")
    ratio = (
        f"worst flooded p99 {worst:.0f} us = {worst / quiet:.2f}x the quiet median {quiet:.0f} us "
        f"(flooded: {', '.join(f'{v:.0f}' for v in flooded)}; their median {median / quiet:.2f}x): "
        + ("met" if ratio_ok else "**missed**")
    )
    return trips, ratio


def section(run: FloodRun, seconds: int, command: str) -> str:
    """Part 2's section of the results file."""
    header = [
        "window", "cycles", "skipped slots", "wake-up p50 / p99 / max (us)",
        "p99 with lateness (us)", "compute p50 / p99 / max (us)",
        "trips logged (unexplained); limit would raise",
        "steal (s)", "cyclictest p99 (us)", "cyclictest late", "requests sent/errors",
    ]  # fmt: skip
    trips, ratio = verdicts(run.windows)
    starts = [w.start_reply.get("ok") for w in run.windows]
    resets = sum(w.reset_before for w in run.windows)
    lines = [
        f"## Part 2: control plane flooded beside two CPU burners ({stamp()})",
        "",
        table(header, [_row(w) for w in run.windows]),
        "",
        f"- Targets: 0 deadline trips not explained by a host stall: {trips}; flooded wake-up "
        f"p99 within {P99_RATIO}x of the quiet windows' median p99: {ratio}.",
        f"- The flood's own cost (proposed target, see the notes): the flooded windows' median "
        f"wake-up p99 within {P99_RATIO}x of the burners windows' median: "
        f"{flood_share(run.windows)}.",
        f"- Median wake-up p99 of the quiet / burners / flooded windows: {shares(run.windows)}.",
        f"- {command}: {len(run.windows)} windows of {seconds} s, in the order shown, one "
        "daemon (config/sim.yaml, recording, live view on a free port); each window starts the "
        f"paper task (started: {starts}); {resets} resets from FAULT between windows; exit code "
        f"after SIGTERM {run.exit_code}.",
        "- Flooded: one process sending 10,000 pipelined status requests per connection, start "
        "requests with the 340-byte alias bomb as task text, ten one-byte trickling clients "
        "(requests: status replies read, bomb requests answered, trickling connections opened "
        "/ OSErrors of each), and two spinning processes (SCHED_OTHER).",
        "- Trips: safety trips logged in the window's span (MCAP events); unexplained: in a "
        "window without 0.1 s of steal or a cyclictest wake-up a period late. 'limit would "
        "raise': the default deadline limit (3 late cycles in a row or a 12-slot stall) applied "
        "to every cycle of the window, counting on past a latched first trip.",
        "- Wake-up latency: the log's field (against the slot the cycle ran; the targets use "
        "its p99); 'with lateness': against the first slot after the previous cycle's logged "
        "end, so that a wake-up a period late counts in full (part 1's notes).",
        f"- Host: load average {run.load} (1 / 5 / 15 min) at the end; steal per window above.",
        f"- Processes: {processes_text(run.ids)}.",
    ]
    return "\n".join(lines)
