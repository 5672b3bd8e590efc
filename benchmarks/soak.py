"""`make soak` (issue 7): the daemon on the simulator in real time, the paper task over and over
under a random fault schedule; every cycle logged, no trip but the injected ones, memory flat.

The daemon runs as a subprocess (``irb6-hil run --config config/sim.yaml``, socket and logs in a
temporary directory, no mlockall) with a seeded ``random_schedule`` as ``--fault`` specs. Every
task is the paper's: it begins with the move back to the start position and slides the full
300 mm. This process is the operator: it polls ``status`` every ``POLL_S``: IDLE -> ``start``,
FAULT -> ``reset`` until the cause is gone (a ``drive_fault``: until its window has ended and
the drive's fault reset succeeds), and ``recover`` when the reset is refused and the latched trip
is force-caused (a ``surface_step`` in contact leaves the tool pressed into the surface, see
``irb6_hil.safety.recovery``). At the end SIGTERM, and the daemon must exit 0. The MCAP log is
loaded with the project's loader and every trip in it is classified (``classify``):

* **injected**: a fault whose kind can cause that reason (``INJECTED_TRIPS``) started at most
  ``EARLY_S`` after the trip and ended (a one-shot: started) at most ``GRACE_S`` before it; or
  a contact_lost whose force phase began with a contact detected inside a ``force_noise_burst``
  (the noise looked like the surface, the controller found none below it: a false contact);
* **deadline_miss from host stalls**: a ``deadline_miss`` without such a fault, where the timing
  channel shows skipped slots in the tripping cycle or the ``STALL_LOOKBACK_CYCLES`` before it,
  and either every one of those cycles computed within one period (the loop was ready but not
  scheduled; a wait for the GIL on waking would look the same) or the VM's steal time around
  them covers ``STEAL_SHARE`` of the skipped time (the hypervisor ran something else): a real,
  expected safety reaction;
* **unexpected**: anything else (a trip soon after another one is marked as following it).

Every recovery in the log (``recovery:`` events) is paired with its outcome (relieved, tripped,
stopped) and the trip it backed off from (``classify_recoveries``).

What the schedule leaves out, and why:

* ``heartbeat_loss``: sim-daq has no heartbeat (the daemon would list it as unsupported); the
  kind is dropped with that reason printed (``--kinds`` can still name it);
* surface steps and drops add up (the plant keeps every offset): one that would take the summed
  offset below ``-SURFACE_FLOOR_M`` (the measured workspace floor) or above
  ``SURFACE_CEILING_M`` (the start position is 20 mm above the table: the move there and the
  approach need room) is left out.

Exit status 1 if the cycles logged differ from the cycles run, a trip was unexpected, the
daemon's VmRSS grew by ``MAX_GROWTH_MB`` or more from warm (the first task ended) to the end
(before SIGTERM), or the daemon did not exit 0; everything is printed and written first.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from benchmarks.bench_runtime import steal_seconds
from benchmarks.notes import hand_notes
from irb6_hil.analysis.loader import RunLog, load_log
from irb6_hil.composition import load_config
from irb6_hil.errors import ControlSocketError
from irb6_hil.runtime.control_client import ControlClient
from irb6_hil.safety import reasons as r
from irb6_hil.sim.faults import FAULT_KINDS, Fault, FaultSchedule, random_schedule

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results_soak.md"
SIM_CONFIG = HERE.parent / "config" / "sim.yaml"
LEFT_OUT: Final[Mapping[str, str]] = {
    "heartbeat_loss": "sim-daq has no heartbeat (the bus peer's drives have one)",
}
SOAK_KINDS: Final = tuple(k for k in FAULT_KINDS if k not in LEFT_OUT)
INJECTED_TRIPS: Final[Mapping[str, frozenset[str]]] = {
    "nan_force": frozenset({r.NON_FINITE}),
    "freeze_force": frozenset({r.SENSOR_FAULT, r.SENSOR_STALE}),  # the stuck-channel check
    "drop_sensor_sample": frozenset({r.SENSOR_FAULT, r.SENSOR_STALE}),
    "force_noise_burst": frozenset({r.FORCE_RATE, r.FORCE_CEILING}),
    "drop_tpdo": frozenset({r.DRIVER_FAULT, r.DRIVER_ERROR}),
    "drive_fault": frozenset({r.DRIVER_FAULT}),
    "encoder_glitch": frozenset({r.DRIVER_ERROR, r.DRIVER_FAULT}),  # the encoder-jump check
    "stall_cycle": frozenset({r.DEADLINE_MISS}),
    "surface_step": frozenset({r.FORCE_CEILING, r.FORCE_RATE}),
    "surface_drop": frozenset({r.CONTACT_LOST}),
    "heartbeat_loss": frozenset({r.DRIVER_FAULT}),
}
EARLY_S: Final = 0.05  # log time vs fault time: a cycle apart, plus rounding
GRACE_S: Final = 3.0  # the slowest defined reaction: contact_lost within 240 cycles (2 s)
STALL_LOOKBACK_CYCLES: Final = 4  # three late cycles in a row trip, and the one before
HOST_STALL: Final = "deadline_miss from host stalls"
STEAL_SHARE: Final = 0.5  # steal time that makes a stall inside a cycle the host's: half of it
MAX_GROWTH_MB: Final = 1.0
POLL_S: Final = 0.1
RSS_EVERY_S: Final = 5.0  # often enough to place a step in memory beside the events
SURFACE_FLOOR_M: Final = 0.025  # the measured-workspace floor is 40 mm below the table
SURFACE_CEILING_M: Final = 0.010  # the start is 20 mm above the table; keep half for the approach


@dataclass(frozen=True)
class SoakOptions:
    """What one soak run does."""

    duration_s: float
    seed: int
    config: Path = SIM_CONFIG
    mean_interval_s: float = 20.0
    first_s: float = 5.0
    kinds: tuple[str, ...] = SOAK_KINDS
    results: Path | None = RESULTS
    keep_logs: bool = False
    slide_m: float | None = None  # None: the config's (the paper's 0.3 m)
    overrides: tuple[str, ...] = ()  # extra daemon --set KEY=VALUE (experiments)


@dataclass
class Trip:
    """One trip from the cycle log and what caused it."""

    t_s: float  # log time since the first cycle
    reason: str
    message: str
    verdict: str = "unexpected"  # or "injected" or HOST_STALL
    cause: str = ""


@dataclass
class Recovery:
    """One ``recover`` from the cycle log: when, how it ended, and the trip it backed off."""

    t_s: float
    outcome: str = "unfinished"  # relieved, tripped, stopped (safety.events.RECOVERY_OUTCOMES)
    detail: str = ""  # the outcome's message: the distance, or the trip that ended it
    after: str = ""  # the trip it recovered from, with that trip's verdict
    took_s: float = math.nan


@dataclass
class Tally:
    """What the soak saw while it steered the daemon."""

    starts: int = 0
    start_refusals: int = 0
    completed: int = 0
    failed: int = 0  # approach without contact (task phase "failed")
    resets: int = 0
    reset_refusals: int = 0
    recovers: int = 0  # recover accepted
    recover_refusals: int = 0
    pending: bool = False  # a start was accepted and its task not yet seen done
    ended: int = 0  # tasks seen to end, however they ended
    rss_start_kb: int | None = None  # the first task just started
    rss_warm_kb: int | None = None  # the first task ended: warm
    rss_end_kb: int | None = None  # just before SIGTERM
    rss_kb: list[tuple[float, int]] = field(default_factory=list)  # (s since spawn, VmRSS kB)
    steal: list[tuple[int, float]] = field(default_factory=list)  # (monotonic ns, steal s)
    last_status: dict[str, Any] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)


@dataclass
class SoakReport:
    """The soak's numbers."""

    options: SoakOptions
    specs: tuple[str, ...]
    slide_m: float
    tally: Tally
    exit_code: int | None
    cycles_run: int  # the daemon's own count at exit (daemon.stopped)
    cycles_logged: int  # messages on the log's timing channel
    skipped_slots: int
    lost_cycles: int
    trips: list[Trip]
    recoveries: list[Recovery]
    trips_by_reason: dict[str, int]  # the daemon's status counters
    longest_fault_s: float
    steal_s: float
    wall_s: float = 0.0
    log_dir: Path | None = None

    @property
    def growth_mb(self) -> float | None:
        """End minus warm VmRSS in MB (1 MB = 1024 kB, as /proc counts)."""
        warm, end = self.tally.rss_warm_kb, self.tally.rss_end_kb
        return None if warm is None or end is None else (end - warm) / 1024.0

    def failures(self) -> list[str]:
        """Why the soak failed; empty when it passed."""
        out = [f"control socket: {e}" for e in self.tally.errors]
        if self.exit_code != 0:
            out.append(f"daemon exit code {self.exit_code} (expected 0)")
        if self.cycles_logged != self.cycles_run:
            out.append(f"cycles logged {self.cycles_logged} != cycles run {self.cycles_run}")
        out += [f"unexpected trip {t.reason} at {t.t_s:.2f} s" for t in self.trips
                if t.verdict == "unexpected"]  # fmt: skip
        growth = self.growth_mb
        if growth is None or growth >= MAX_GROWTH_MB:
            out.append(f"memory growth {growth} MB (target < {MAX_GROWTH_MB} MB)")
        return out


def slide_distance_m(options: SoakOptions) -> float:
    """The task's slide: ``--slide-mm`` or the configured one (every task starts at the start
    position, so back-to-back tasks stay in the workspace)."""
    if options.slide_m is not None:
        return options.slide_m
    return load_config(options.config).task.slide_distance_m


def soak_schedule(options: SoakOptions) -> FaultSchedule:
    """The seeded random schedule, less surface steps and drops that would take their sum below
    ``-SURFACE_FLOOR_M`` or above ``SURFACE_CEILING_M``."""
    schedule = random_schedule(
        options.seed, options.duration_s, options.kinds,
        mean_interval_s=options.mean_interval_s, first_s=options.first_s,
    )  # fmt: skip
    kept, offset = [], 0.0
    for config in schedule.configs:
        if config.kind in ("surface_step", "surface_drop"):
            change = (config.value or 0.0) * (1.0 if config.kind == "surface_step" else -1.0)
            if not -SURFACE_FLOOR_M <= offset + change <= SURFACE_CEILING_M:
                continue
            offset += change
        kept.append(config)
    return FaultSchedule(kept)


def vm_rss_kb(pid: int) -> int | None:
    """VmRSS of ``pid`` in kB (/proc/<pid>/status), None once the process is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


def _spawn(
    work: Path, options: SoakOptions, specs: Sequence[str], slide_m: float
) -> subprocess.Popen[bytes]:
    command = [
        sys.executable, "-m", "irb6_hil.cli", "run", "--config", str(options.config),
        "--set", f"runtime.socket_path={work / 'ctl.sock'}",
        "--set", "runtime.realtime.mlockall=false",
        "--set", f"record.directory={work / 'logs'}",
        "--set", f"task.slide_distance_m={slide_m!r}",
        "--log-format", "json",
    ]  # fmt: skip
    for item in options.overrides:
        command += ["--set", item]
    for spec in specs:
        command += ["--fault", spec]
    env = {k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"}
    with (work / "daemon.err").open("wb") as err:
        return subprocess.Popen(command, cwd=work, env=env, stdout=subprocess.DEVNULL, stderr=err)


def _wait_ready(client: ControlClient, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if client.request("status")["runtime"]["ready"]:
                return
        except ControlSocketError:
            client.close()
        time.sleep(0.05)
    raise RuntimeError(f"the daemon did not become ready (exit code {proc.poll()})")


def _step(client: ControlClient, status: dict[str, Any], tally: Tally) -> None:
    """One poll's reaction: IDLE -> start, FAULT -> reset (refused while the cause persists),
    then recover when the refused fault is force-caused (the tool is still pressed in)."""
    state = status["state"]
    if state in ("IDLE", "FAULT") and tally.pending:
        tally.pending = False  # the task ended: done, failed or tripped
        tally.ended += 1
        done = status.get("task_done") and state == "IDLE"
        failed = status.get("metrics", {}).get("task_phase") == "failed"
        tally.completed += int(bool(done) and not failed)
        tally.failed += int(bool(done) and failed)
    if state == "IDLE":
        tally.pending = bool(client.request("start")["ok"])
        tally.starts += int(tally.pending)
        tally.start_refusals += int(not tally.pending)
    elif state == "FAULT":
        ok = bool(client.request("reset")["ok"])
        tally.resets += int(ok)
        tally.reset_refusals += int(not ok)
        latched = status.get("safety", {}).get("latched", [])
        if not ok and any(reason in r.FORCE_REASONS for reason in latched):
            recovering = bool(client.request("recover")["ok"])
            tally.recovers += int(recovering)
            tally.recover_refusals += int(not recovering)


def _sample_rss(tally: Tally, pid: int, now_s: float, next_s: float) -> float:
    """RSS at the first start, at the first task's end, then every RSS_EVERY_S."""
    first_start = tally.starts == 1 and tally.rss_start_kb is None
    first_end = tally.ended >= 1 and tally.rss_warm_kb is None
    if not (first_start or first_end or (tally.rss_warm_kb is not None and now_s >= next_s)):
        return next_s
    rss = vm_rss_kb(pid)
    if rss is None:
        return next_s
    tally.rss_kb.append((now_s, rss))
    if first_start:
        tally.rss_start_kb = rss
    elif first_end:
        tally.rss_warm_kb = rss
    return now_s + RSS_EVERY_S


def _drive(client: ControlClient, proc: subprocess.Popen[bytes], options: SoakOptions) -> Tally:
    """Steer the daemon for the run's duration; sample its RSS and the host's steal time."""
    tally = Tally()
    spawned = time.monotonic()
    next_rss = 0.0
    while time.monotonic() - spawned < options.duration_s and proc.poll() is None:
        tally.steal.append((time.monotonic_ns(), steal_seconds()))
        try:
            status = client.request("status")
            _step(client, status, tally)
            tally.last_status = status
        except ControlSocketError as err:
            tally.errors.append(str(err))
            client.close()
        next_rss = _sample_rss(tally, proc.pid, time.monotonic() - spawned, next_rss)
        time.sleep(POLL_S)
    tally.rss_end_kb = vm_rss_kb(proc.pid)
    if tally.rss_end_kb is not None:
        tally.rss_kb.append((time.monotonic() - spawned, tally.rss_end_kb))
    return tally


def _terminate(proc: subprocess.Popen[bytes], timeout_s: float = 30.0) -> int | None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None


def _last_event(path: Path, name: str) -> dict[str, Any]:
    """The daemon's last JSON log event called ``name`` ({} if none)."""
    found: dict[str, Any] = {}
    for line in path.read_text(errors="replace").splitlines():
        if line.startswith("{") and f'"{name}"' in line:
            found = json.loads(line)
    return found


def _injected_by(t_fault: float, reason: str, schedule: FaultSchedule) -> Fault | None:
    for fault in schedule.faults:
        window = fault.start_s - EARLY_S <= t_fault <= fault.end_s + GRACE_S
        if window and reason in INJECTED_TRIPS[fault.kind]:
            return fault
    return None


def _false_contact_by(run: RunLog, t_trip: float, schedule: FaultSchedule) -> Fault | None:
    """The force-noise burst inside which the contact that a contact_lost trip's force phase began
    with was detected, if any. The burst's noise looked like the surface (a false contact), the
    controller found none below it, and contact_lost stopped the slide: the injected fault's own
    consequence, however long the settle phase between them took (seen in the one-hour soak)."""
    supervisor = run.channels.get("/irb6/supervisor")
    if supervisor is None:
        return None
    t, phase = supervisor["t"], supervisor["phase"].astype(str)
    approaching = np.nonzero((phase == "approach") & (t <= t_trip))[0]
    if approaching.size == 0 or approaching[-1] + 1 >= t.size:
        return None
    t_contact = float(t[approaching[-1] + 1])  # the first cycle after the approach: contact
    for fault in schedule.faults:
        if fault.kind != "force_noise_burst":
            continue
        if fault.start_s - EARLY_S <= t_contact <= fault.end_s + EARLY_S:
            return fault
    return None


def _lateness(run: RunLog, log_time_ns: int, tally: Tally) -> tuple[int, float, float, float]:
    """Around a deadline_miss logged at ``log_time_ns``: the skipped slots and the longest cycle
    compute (ms) in the tripping cycle and the STALL_LOOKBACK_CYCLES before it, the period (ms)
    and the host's steal time around them (s)."""
    timing = run.channels["/irb6/timing"]
    stamps = timing["log_time_ns"]
    trip = int(np.searchsorted(stamps, log_time_ns, side="right"))  # events carry the last stamp
    near = slice(max(0, trip - STALL_LOOKBACK_CYCLES), trip + 1)
    period_ms = float(np.median(np.diff(timing["deadline"][:1000]))) / 1e6
    compute_ms = float(timing["compute"][near].max(initial=0)) / 1e6
    first, last = int(stamps[near][0]), int(stamps[near][-1])
    margin_ns = 2 * POLL_S * 1e9
    steal = [s for ns, s in tally.steal if first - margin_ns <= ns <= last + margin_ns]
    stolen = max(steal) - min(steal) if len(steal) > 1 else 0.0
    return int(timing["skipped"][near].sum()), compute_ms, period_ms, stolen


def classify(run: RunLog, schedule: FaultSchedule, tally: Tally, period_s: float) -> list[Trip]:
    """Every trip of the log with its verdict (the rule: see the module docstring)."""
    trips: list[Trip] = []
    for event in run.trips():
        reason, _, message = event.message.partition(" ")
        trip = Trip(event.t, reason, message)
        fault = _injected_by(event.t + period_s, reason, schedule)
        false_contact = None
        if reason == r.CONTACT_LOST:
            false_contact = _false_contact_by(run, event.t, schedule)
        if fault is not None:
            trip.verdict, trip.cause = "injected", fault.spec()
        elif false_contact is not None:
            trip.verdict = "injected"
            trip.cause = f"{false_contact.spec()}, a false contact during the approach"
        elif trips and event.t - trips[-1].t_s <= GRACE_S:
            last = trips[-1]
            trip.cause = f"{event.t - last.t_s:.2f} s after the {last.verdict} {last.reason} trip"
        if reason == r.DEADLINE_MISS:
            skipped, compute_ms, period_ms, stolen = _lateness(run, event.log_time_ns, tally)
            evidence = (f"{skipped} slots skipped, longest cycle compute {compute_ms:.1f} ms, "
                        f"host steal {stolen:.2f} s")  # fmt: skip
            trip.cause = f"{trip.cause}; {evidence}" if trip.cause else evidence
            stalled_s = skipped * period_ms / 1e3
            host = compute_ms < period_ms or stolen >= STEAL_SHARE * stalled_s
            if fault is None and skipped and host:
                trip.verdict = HOST_STALL
        trips.append(trip)
    return trips


def classify_recoveries(run: RunLog, trips: Sequence[Trip]) -> list[Recovery]:
    """Every recovery of the log (events ``recovery: <outcome> <message>``), with its outcome
    and the trip it followed."""
    recoveries: list[Recovery] = []
    for event in run.events:
        kind, _, rest = event.message.partition(": ")
        if kind != "recovery":
            continue
        outcome, _, detail = rest.partition(" ")
        if outcome == "started":
            before = [t for t in trips if t.t_s <= event.t]
            after = f"{before[-1].reason} ({before[-1].verdict})" if before else "no trip logged"
            recoveries.append(Recovery(event.t, after=after))
        elif recoveries and recoveries[-1].outcome == "unfinished":
            last = recoveries[-1]
            last.outcome, last.detail, last.took_s = outcome, detail, event.t - last.t_s
    return recoveries


def longest_fault_s(run: RunLog) -> float:
    """The longest stay in FAULT (s), from the supervisor events ``A -> FAULT``, ``FAULT -> B``."""
    longest, since = 0.0, None
    for event in run.events:
        if event.name != "supervisor":
            continue
        if event.message.endswith("-> FAULT") and since is None:
            since = event.t
        elif event.message.startswith("FAULT ->") and since is not None:
            longest, since = max(longest, event.t - since), None
    end = float(run.channels["/irb6/timing"]["t"][-1])
    return max(longest, end - since) if since is not None else longest


def run_soak(options: SoakOptions) -> SoakReport:
    """Run the daemon for the soak's duration and gather the report."""
    schedule, slide_m = soak_schedule(options), slide_distance_m(options)
    work = Path(tempfile.mkdtemp(prefix="irb6-soak-"))
    started, steal0 = time.monotonic(), steal_seconds()
    proc = _spawn(work, options, schedule.specs(), slide_m)
    client = ControlClient(str(work / "ctl.sock"), timeout_s=5.0)  # connects on first request
    try:
        _wait_ready(client, proc, 60.0)
        tally = _drive(client, proc, options)
    finally:
        client.close()
        exit_code = _terminate(proc)
    stopped = _last_event(work / "daemon.err", "daemon.stopped")
    # the run's own subdirectory (beside it: the simulated daemon's instance lock)
    run = load_log(next(p for p in (work / "logs").iterdir() if p.is_dir()))
    runtime = tally.last_status.get("runtime", {})
    trips = classify(run, schedule, tally, 1.0 / float(runtime.get("rate_hz", 120.0)))
    report = SoakReport(
        options, schedule.specs(), slide_m, tally, exit_code,
        cycles_run=int(stopped.get("cycles", -1)),
        cycles_logged=run.cycles,
        skipped_slots=int(stopped.get("skipped_slots", -1)),
        lost_cycles=sum(g.lost for g in run.gaps),
        trips=trips,
        recoveries=classify_recoveries(run, trips),
        trips_by_reason=dict(tally.last_status.get("safety", {}).get("trips_by_reason", {})),
        longest_fault_s=longest_fault_s(run),
        steal_s=steal_seconds() - steal0,
        wall_s=time.monotonic() - started,
    )  # fmt: skip
    if options.keep_logs or report.failures():
        report.log_dir = work
    else:
        shutil.rmtree(work, ignore_errors=True)
    return report


def _mb(kb: int | None) -> str:
    return "n/a" if kb is None else f"{kb / 1024:.2f} MB"


def _met(ok: bool) -> str:
    return "met" if ok else "MISSED"


def _rows(report: SoakReport) -> list[tuple[str, str, str]]:
    t, o, growth = report.tally, report.options, report.growth_mb
    verdicts = Counter(x.verdict for x in report.trips)
    outcomes = Counter(x.outcome for x in report.recoveries)
    by_reason = Counter(f"{x.reason} ({x.verdict})" for x in report.trips)
    status = ", ".join(f"{k}: {v}" for k, v in sorted(report.trips_by_reason.items()))
    return [
        ("duration, seed, faults", f"{o.duration_s:g} s, {o.seed}, {len(report.specs)}", ""),
        ("task slide (paper: 300 mm)", f"{report.slide_m * 1e3:.1f} mm", ""),
        ("cycles run (daemon) / logged (MCAP)", f"{report.cycles_run} / {report.cycles_logged}",
         _met(report.cycles_run == report.cycles_logged)),
        ("skipped slots; cycles lost (recorder)",
         f"{report.skipped_slots}; {report.lost_cycles}", ""),
        ("tasks started / completed / failed; start refusals",
         f"{t.starts} / {t.completed} / {t.failed}; {t.start_refusals}", ""),
        ("resets accepted / refused; longest time in FAULT",
         f"{t.resets} / {t.reset_refusals}; {report.longest_fault_s:.1f} s", ""),
        ("recover accepted / refused; recoveries relieved / tripped / stopped",
         f"{t.recovers} / {t.recover_refusals}; " + " / ".join(
             str(outcomes[k]) for k in ("relieved", "tripped", "stopped")), ""),
        ("trips injected / host stalls / unexpected",
         f"{verdicts['injected']} / {verdicts[HOST_STALL]} / {verdicts['unexpected']}",
         _met(not verdicts["unexpected"])),
        ("trips by reason (log)",
         ", ".join(f"{k}: {v}" for k, v in sorted(by_reason.items())) or "none", ""),
        ("trips by reason (daemon status)", status or "none", ""),
        ("VmRSS first start / warm / end",
         f"{_mb(t.rss_start_kb)} / {_mb(t.rss_warm_kb)} / {_mb(t.rss_end_kb)}", ""),
        ("VmRSS growth warm -> end", "n/a" if growth is None else f"{growth:+.2f} MB",
         f"< {MAX_GROWTH_MB:g} MB: {_met(growth is not None and growth < MAX_GROWTH_MB)}"),
        ("daemon exit code after SIGTERM", str(report.exit_code), _met(report.exit_code == 0)),
        ("host steal time during the run (all vCPUs)", f"{report.steal_s:.2f} s", ""),
    ]  # fmt: skip


def format_report(report: SoakReport) -> str:
    """The table, the trips, the schedule and the RSS samples as markdown."""
    lines = ["| measurement | result | target |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in _rows(report)]
    lines += ["", "Trips (log time since the first cycle):", ""]
    lines += [
        f"- {x.t_s:.2f} s {x.reason} {x.message}: **{x.verdict}**"
        f"{' (' + x.cause + ')' if x.cause else ''}"
        for x in report.trips
    ] or ["- none"]
    lines += ["", "Recoveries (`recover` after a force trip):", ""]
    lines += [
        f"- {x.t_s:.2f} s after {x.after}: **{x.outcome}** after {x.took_s:.2f} s"
        f"{' (' + x.detail + ')' if x.detail else ''}"
        for x in report.recoveries
    ] or ["- none"]
    lines += ["", f"Fault schedule: `{' '.join(report.specs) or 'none'}`", "",
              "VmRSS samples (s since spawn: MB): " + ", ".join(
                  f"{s:.0f}: {kb / 1024:.2f}" for s, kb in report.tally.rss_kb)]  # fmt: skip
    return "\n".join(lines)


def write_results(report: SoakReport, path: Path) -> None:
    """The results file: the report, how it was measured, the machine; a ``## Notes`` section
    written by hand at the end of an existing file is kept."""
    notes = hand_notes(path)
    machine = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    o = report.options
    rule = "; ".join(f"{k}: {', '.join(sorted(v))}" for k, v in INJECTED_TRIPS.items())
    text = [
        "# soak results (`make soak`)", "", format_report(report), "",
        f"- Date: {now}; wall time {report.wall_s:.0f} s; Python {sys.version.split()[0]}; "
        f"`python -m benchmarks.soak --seconds {o.duration_s:g} --seed {o.seed}` on "
        f"{o.config.name} in real time (mlockall off), faults about every "
        f"{o.mean_interval_s:g} s from {o.first_s:g} s, kinds: {', '.join(o.kinds)}.",
        f"- Injected: a scheduled fault whose kind can cause the trip's reason started at most "
        f"{EARLY_S:g} s after the trip and ended (one-shot: started) at most {GRACE_S:g} s "
        f"before it. Kinds and the reasons they can cause: {rule}.",
        f"- {HOST_STALL}: a deadline_miss without such a fault, with skipped slots in the "
        f"timing channel in the tripping cycle or the {STALL_LOOKBACK_CYCLES} before it and "
        "either every one of them computed within one period (the loop waited, it was not "
        "scheduled; a GIL wait on waking would look the same) or the VM's steal time "
        f"(/proc/stat, 10 ms ticks, sampled every poll) around them covers {STEAL_SHARE:g} of "
        "the skipped time. Anything else is unexpected.",
        "- VmRSS of the daemon process (/proc/<pid>/status): when the first task started, when "
        "it ended (warm) and just before SIGTERM (end); the growth is end - warm.",
        f"- The paper task as configured ({report.slide_m * 1e3:g} mm slide), each task moving "
        "back to the start position first; the operator resets, and recovers when the refused "
        "fault is force-caused. Left out of the kinds: "
        + "; ".join(f"{k} ({why})" for k, why in LEFT_OUT.items())
        + f". Surface steps and drops in sum stay within -{SURFACE_FLOOR_M * 1e3:g} .. "
        f"+{SURFACE_CEILING_M * 1e3:g} mm.",
        "", "Machine (`lscpu | head -3`):", "", "```", *machine.splitlines()[:3], "```", "",
    ]  # fmt: skip
    path.write_text("\n".join(text) + notes)


def parse_args(argv: Sequence[str] | None) -> SoakOptions:
    """Command-line options (see --help)."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.soak",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--minutes", type=float, default=10.0, help="soak length (default 10)")
    length.add_argument("--seconds", type=float, help="soak length in seconds instead")
    parser.add_argument("--seed", type=int, help="fault schedule seed (default: random, printed)")
    parser.add_argument("--mean-interval", type=float, default=20.0, metavar="S")
    parser.add_argument("--first", type=float, default=5.0, metavar="S", help="first fault at S")
    parser.add_argument("--kinds", default=",".join(SOAK_KINDS), help="comma-separated kinds")
    parser.add_argument("--slide-mm", type=float, help="task slide (default: the config's)")
    parser.add_argument("--config", type=Path, default=SIM_CONFIG)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="extra config override for the daemon (repeatable)")  # fmt: skip
    parser.add_argument("--results", type=Path, default=RESULTS, help="results markdown file")
    parser.add_argument("--no-results", action="store_true", help="write no results file")
    parser.add_argument("--keep-logs", action="store_true", help="keep the temporary directory")
    args = parser.parse_args(argv)
    return SoakOptions(
        duration_s=args.seconds if args.seconds is not None else args.minutes * 60.0,
        seed=args.seed if args.seed is not None else random.SystemRandom().randrange(1 << 31),
        config=args.config,
        mean_interval_s=args.mean_interval,
        first_s=args.first,
        kinds=tuple(k.strip() for k in args.kinds.split(",") if k.strip()),
        results=None if args.no_results else args.results,
        keep_logs=args.keep_logs,
        slide_m=None if args.slide_mm is None else args.slide_mm / 1000.0,
        overrides=tuple(args.set),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the soak, print and write the report; 1 if a target was missed."""
    options = parse_args(argv)
    for kind, why in LEFT_OUT.items():
        if kind not in options.kinds:
            print(f"soak: {kind} left out: {why}", flush=True)
    specs = soak_schedule(options).specs()
    print(f"soak: {options.duration_s:g} s, seed {options.seed}, {len(specs)} faults: "
          f"{' '.join(specs)}", flush=True)  # fmt: skip
    report = run_soak(options)
    print(format_report(report))
    if options.results is not None:
        write_results(report, options.results)
        print(f"\nwritten: {options.results}")
    if report.log_dir is not None:
        print(f"logs kept in {report.log_dir}")
    failures = report.failures()
    for failure in failures:
        print(f"FAILED: {failure}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
