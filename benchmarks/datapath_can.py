"""bench_datapath part 3: the CAN data path on the cross-process test bus beside two CPU burners.

The strict bus peer (`irb6-hil sim-peer --strict`: CiA 402 drives, the force sensor and the plant)
runs in its own process on python-can's udp_multicast bus on loopback; the daemon (`irb6-hil run`,
config/socketcan.yaml on that bus) in another, with the robot's CAN timing where the test config
relaxes it: read() waits only the feedback time derived from the bus (not the lock-step 2 s), each
drive's consumer heartbeat 200 ms and RPDO deadline 3 periods, the deadline limit at its defaults.
The plant's time still advances per SYNC (``clock: sync``), as every peer run does. Two processes
spin at SCHED_OTHER throughout. The peer's threads are raised to SCHED_FIFO 70, below the loop's
80, by default: real drives are other hardware that no burner slows, and a starved peer's late
TPDOs would be counted against the daemon (``--peer-priority 0`` leaves it SCHED_OTHER).

The benchmark starts the paper task whenever the daemon is idle, resets a fault (``recover``
first after a force trip) and counts every trip the log records: a false TPDO trip (``no TPDO
for N cycles``), a sensor trip (stale or faulted sample), a deadline trip, a drive's RPDO
deadline (EMCY 0x8250: the daemon's setpoint came too late for the drive). Nothing here injects
a fault, so every trip is a false one.

Host stalls are counted apart: cyclictest at the loop's period and priority runs in back-to-back
spans of ``SPAN_S``, and each span's steal time is read from /proc/stat; a trip in a span (or
the span before it) where cyclictest woke a period late or steal reached 0.1 s is explained.
cyclictest's one thread sees one vCPU at a time and a span's steal sums ten seconds, so per-vCPU
steal is also sampled every 20 ms: a trip is explained too when one vCPU lost at least a loop
period to the hypervisor in the ``BURST_WINDOW_S`` before it (a TPDO trip needs three SYNCs
unanswered, a sensor trip two, so a stall that causes one precedes it by a few periods).
"""

from __future__ import annotations

import json
import os
import re
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tests.sim.peer_processes import Peer, udp_multicast_skip_reason

from benchmarks.datapath_results import processes_text, stamp, table, triple
from benchmarks.datapath_run import (
    PRIORITY,
    REPO,
    Burners,
    Cyclictest,
    CyclictestSpan,
    DataPathDaemon,
    StealSampler,
    fifo_permitted,
    load_text,
    percentiles_us,
    wake_latency_slept_ns,
)
from irb6_hil.analysis.loader import LogEvent, RunLog
from irb6_hil.drivers.can.bus import loopback_channel
from irb6_hil.errors import ControlSocketError
from irb6_hil.record.signals import TIMING
from irb6_hil.safety.reasons import DEADLINE_MISS, FORCE_REASONS, SENSOR_FAULT, SENSOR_STALE

CAN_CONFIG = REPO / "config" / "socketcan.yaml"
SPAN_S = 10  # cyclictest's spans: a trip is matched with the host stalls of its span
POLL_S = 0.5  # how often the benchmark looks at the daemon's state (one status request)
ENABLING = "deadline, within 1 s of a start, reset or recover"
ENABLE_S = 1.0  # enable() runs on the loop thread, about a period per SYNC (issue 17)
KINDS = ("tpdo", "sensor", "deadline", ENABLING, "rpdo deadline (drive EMCY 0x8250)")
BURST_WINDOW_S = 0.5  # a vCPU's steal this long before a trip explains it
BURST_NS = round(1e9 / 120)  # ... when it reaches one loop period
PEER_PRIORITY = 70  # below the loop's 80: the drives are other hardware, not the burners' prey


def raise_peer(pid: int, priority: int) -> int:
    """Every thread of the peer process to SCHED_FIFO ``priority`` (0: leave it SCHED_OTHER), so
    that the burners delay the daemon, not the drives; how many threads were set."""
    if priority <= 0:
        return 0
    tids = [int(t.name) for t in Path(f"/proc/{pid}/task").iterdir()]
    for tid in tids:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    return len(tids)


def robot_timing(channel: str) -> dict[str, str]:
    """config/socketcan.yaml on the udp_multicast bus with the robot's CAN timing."""
    return {
        "drivers.actuator": "can",
        "drivers.force_sensor": "can",
        "drivers.can.interface": "udp_multicast",
        "drivers.can.channel": channel,
        "drivers.can.feedback_timeout_s": "null",  # derived from the bus, as on the robot
        "drivers.can.consumer_heartbeat_ms": "200",
        "drivers.can.rpdo_deadline_periods": "3",
        "safety.deadline_miss_trip_count": "3",
        "safety.deadline_skipped_trip_slots": "12",
    }


@dataclass
class CanRun:
    """What part 3 counted (``skipped``: why it did not run)."""

    seconds: float
    spans: list[CyclictestSpan]
    log: RunLog | None
    status: dict[str, Any]
    ids: dict[str, Any]
    actions: Counter[str]
    exit_code: int
    load: str
    peer: str = ""  # how the peer was scheduled
    skipped: str = ""
    steal: StealSampler | None = None


def _outcome(cmd: str, reply: dict[str, Any]) -> str:
    """``start ok``, or ``start refused (<why>)`` with node numbers folded."""
    if reply.get("ok"):
        return f"{cmd} ok"
    why = re.sub(r"node \d+", "node N", str(reply.get("error", "")))[:80]
    return f"{cmd} refused ({why})"


def _step(daemon: DataPathDaemon, actions: Counter[str]) -> None:
    """Start a task when idle; after a trip, recover (force trips) or reset."""
    status = daemon.status()
    state = status["state"]
    if state == "IDLE":
        actions[_outcome("start", daemon.request("start"))] += 1
    elif state == "FAULT":
        last = status["safety"]["last_trip"] or {}
        if last.get("reason") in FORCE_REASONS and status["phase"] != "recover":
            actions[_outcome("recover", daemon.request("recover"))] += 1
        actions[_outcome("reset", daemon.request("reset"))] += 1


def _drive(
    daemon: DataPathDaemon, seconds: float, work: Path, cyclictest: bool
) -> tuple[list[CyclictestSpan], Counter[str]]:
    """Tasks back to back for ``seconds``, cyclictest in spans beside them."""
    actions: Counter[str] = Counter()
    spans: list[CyclictestSpan] = []
    priority = PRIORITY if fifo_permitted() else 0
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) >= 1.0:
        meter = Cyclictest(min(SPAN_S, int(left)), work, enabled=cyclictest, priority=priority)
        span_end = time.monotonic() + meter.seconds
        while time.monotonic() < span_end:
            try:
                _step(daemon, actions)
            except ControlSocketError as err:  # a loaded host: count it, look again
                actions[f"request failed ({str(err).split(': ', 1)[-1][:60]})"] += 1
            time.sleep(POLL_S)  # the benchmark's own pace, not a wait for the daemon
        spans.append(meter.finish())
    return spans, actions


def run(work: Path, seconds: float, cyclictest: bool, peer_priority: int) -> CanRun:
    """The peer, the daemon and two burners for ``seconds``."""
    reason = udp_multicast_skip_reason()
    if reason:
        print(f"part 3 not run: {reason}")
        return CanRun(seconds, [], None, {}, {}, Counter(), 0, load_text(), skipped=reason)
    channel = loopback_channel()
    peer = Peer(channel)
    try:
        if not fifo_permitted():
            peer_priority = 0
        threads = raise_peer(peer.process.pid, peer_priority)
        how = f"SCHED_FIFO {peer_priority} ({threads} threads)" if threads else "SCHED_OTHER"
        daemon = DataPathDaemon(work, robot_timing(channel), config=CAN_CONFIG)
        try:
            daemon.wait_ready()
            with Burners(2, seconds + 120), StealSampler() as steal:
                spans, actions = _drive(daemon, seconds, work, cyclictest)
            status = daemon.status()
            ids, load = daemon.process_ids(status), load_text()
        finally:
            code = daemon.stop()
    finally:
        peer.stop()
    return CanRun(seconds, spans, daemon.log(), status, ids, actions, code, load, how, steal=steal)


def enabling_times(log: RunLog) -> list[int]:
    """Log times of the start, reset and recover commands (each may run the enable sequence)."""
    commands = [(e.log_time_ns, json.loads(e.message)) for e in log.events if e.name == "command"]
    return [t for t, data in commands if data.get("command") in ("start", "reset", "recover")]


def kind(trip: LogEvent, enabling: list[int]) -> str:
    """What a logged trip was: tpdo, rpdo deadline (a drive's EMCY 0x8250, CiA 301: it saw no
    RPDO within its 0x1400:05 event timer), sensor, deadline (apart: within ``ENABLE_S`` after a
    command that enables the drives, which blocks the loop) or its reason."""
    reason = trip.message.split(" ", 1)[0]
    if "no TPDO" in trip.message:
        return "tpdo"
    if "EMCY 0x8250" in trip.message:
        return "rpdo deadline (drive EMCY 0x8250)"
    if reason in (SENSOR_STALE, SENSOR_FAULT):
        return "sensor"
    if reason != DEADLINE_MISS:
        return reason
    near = any(0 <= trip.log_time_ns - t < ENABLE_S * 1e9 for t in enabling)
    return ENABLING if near else "deadline"


def burst_ns(trip: LogEvent, steal: StealSampler | None) -> int:
    """The most steal one vCPU had in the ``BURST_WINDOW_S`` before the trip."""
    if steal is None:
        return 0
    return steal.worst_ns(trip.log_time_ns - round(BURST_WINDOW_S * 1e9), trip.log_time_ns)


def explanation(trip: LogEvent, spans: list[CyclictestSpan], steal: StealSampler | None) -> str:
    """Which host stall explains the trip: ``span`` (cyclictest late or 0.1 s of steal in its
    span or the one before), ``vcpu`` (a period of one vCPU's steal just before it), or ""."""
    for index, span in enumerate(spans):
        inside = span.start_ns <= trip.log_time_ns < span.end_ns
        if inside and (span.host_stall or (index > 0 and spans[index - 1].host_stall)):
            return "span"
    # between spans (a few ms each) cyclictest measured nothing; the sampler did
    return "vcpu" if burst_ns(trip, steal) >= BURST_NS else ""


def explained(trip: LogEvent, spans: list[CyclictestSpan], steal: StealSampler | None) -> bool:
    """A host stall explains the trip (:func:`explanation`)."""
    return bool(explanation(trip, spans, steal))


def _trip_lines(run: CanRun) -> list[str]:
    """One line per trip: when, what, its explanation and the loop's timing just before it."""
    assert run.log is not None
    timing = run.log.channels[TIMING]
    stamps = timing["log_time_ns"]
    lines = []
    for trip in run.log.trips():
        why = explanation(trip, run.spans, run.steal) or "unexplained"
        before = (stamps <= trip.log_time_ns) & (stamps > trip.log_time_ns - 5 * BURST_NS)
        wake = timing["wake_latency"][before]
        worst = f"{wake.max() / 1e3:.0f}" if wake.size else "-"
        lines.append(
            f"  - {trip.t:.1f} s, {why}: {trip.message[:90]} (one vCPU's steal in the "
            f"{BURST_WINDOW_S} s before: {burst_ns(trip, run.steal) / 1e6:.0f} ms; the 5 cycles "
            f"before: {int(timing['skipped'][before].sum())} slots skipped, wake-up max {worst} us)"
        )
    return lines


def _messages(trips: list[LogEvent]) -> str:
    """Distinct trip messages (node numbers folded) with their counts, most frequent first."""
    folded = Counter(re.sub(r"node \d+", "node N", t.message.split(": ", 1)[-1]) for t in trips)
    return "; ".join(f"{n}x {m}" for m, n in folded.most_common(8)) or "none"


def _trip_rows(run: CanRun) -> list[list[str]]:
    assert run.log is not None
    enabling = enabling_times(run.log)
    counts: Counter[str] = Counter()
    unexplained: Counter[str] = Counter()
    for trip in run.log.trips():
        name = kind(trip, enabling)
        counts[name] += 1
        unexplained[name] += int(not explained(trip, run.spans, run.steal))
    names = [*KINDS, *sorted(set(counts) - set(KINDS))]
    return [[name, str(counts[name]), str(unexplained[name]), "0"] for name in names]


def section(run: CanRun, command: str) -> str:
    """Part 3's section of the results file."""
    head = f"## Part 3: CAN on the cross-process test bus, two burners ({stamp()})"
    if run.log is None:
        return f"{head}\n\nNot run: {run.skipped}."
    timing = run.log.channels[TIMING]
    stalls = [s for s in run.spans if s.host_stall]
    late = [s.late for s in run.spans if s.late is not None]
    trips = run.log.trips()
    rows = _trip_rows(run)
    unexplained = sum(int(row[2]) for row in rows)
    first = "; ".join(f"{t.t:.1f} s {t.message}" for t in trips[:5]) or "none"
    lines = [
        head,
        "",
        table(["false trips", "logged", "not explained by a host stall", "target"], rows),
        "",
        f"- Target: 0 trips not explained by a host stall: {unexplained}: "
        + ("met" if unexplained == 0 else "**missed**")
        + f". First trips (time since the log's first cycle): {first}.",
        f"- {command}: {run.seconds:.0f} s, {run.log.cycles} cycles logged, "
        f"{int(timing['skipped'].sum())} slots skipped; wake-up p50 / p99 / max "
        f"{triple(percentiles_us(timing['wake_latency']))} us (with lateness: "
        f"{triple(percentiles_us(wake_latency_slept_ns(timing)))}), compute "
        f"{triple(percentiles_us(timing['compute']))} us (whole run, MCAP timing channel); "
        f"benchmark actions {dict(sorted(run.actions.items()))}; trips by reason in the final "
        f"status {run.status['safety']['trips_by_reason']}; exit code after SIGTERM "
        f"{run.exit_code}.",
        f"- Host stalls: {len(stalls)} of {len(run.spans)} cyclictest spans of {SPAN_S} s had one; "
        f"cyclictest wake-ups a period late: {sum(late)} in all; steal "
        f"{sum(s.steal_s for s in run.spans):.2f} s in all. Load average {run.load} at the end.",
        f"- Trip messages: {_messages(trips)}."
        + (
            f" Each trip (explained by: span, a host stall in its cyclictest span or the one "
            f"before; vcpu, a loop period of one vCPU's steal in the {BURST_WINDOW_S} s before it):"
            if trips
            else ""
        ),
        *_trip_lines(run),
        f"- Daemon: {robot_timing('<channel>')}; the peer `irb6-hil sim-peer --strict` in its "
        f"own process, {run.peer}.",
        f"- Processes: {processes_text(run.ids)}.",
    ]
    return "\n".join(lines)
