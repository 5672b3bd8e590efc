"""The parts bench_datapath measures with, seen only through public interfaces: `irb6-hil run` as
a subprocess, its control socket, its MCAP log, /proc (process ids, steal time) and cyclictest.

Nothing here imports the daemon's internals, so the benchmark measures the same way whether the
loop runs in the process that serves the socket or in a process of its own.
"""

from __future__ import annotations

import bisect
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from benchmarks.bench_runtime import CyclictestRun, read_cyclictest, start_cyclictest
from irb6_hil.analysis.loader import RunLog, load_log
from irb6_hil.errors import ControlSocketError
from irb6_hil.record.signals import TIMING
from irb6_hil.runtime.control_client import send_request

REPO = Path(__file__).resolve().parents[1]
SIM_CONFIG = REPO / "config" / "sim.yaml"
RATE_HZ = 120.0
PERIOD_US = round(1e6 / RATE_HZ)
PRIORITY = 80  # runtime.realtime.priority's default: cyclictest runs at the daemon's priority
START_S = 120.0  # a first start-up compiles the numba kernels (cached afterwards)
TRIP_CONSECUTIVE = 3  # safety.deadline_miss_trip_count's default
TRIP_SKIPPED = 12  # safety.deadline_skipped_trip_slots's default
STEAL_EXPLAINS_S = 0.1  # steal in a window at or above this counts as a host stall
NOT_RUN = "not run (--no-cyclictest, or not installed: Debian package rt-tests)"
BURN = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end: pass\n"


def free_port() -> int:
    """A TCP port on loopback that nothing listens on now (for the live view)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def load_text() -> str:
    """The load average, 1 / 5 / 15 min."""
    return " / ".join(f"{value:.2f}" for value in os.getloadavg())


class DataPathDaemon:
    """`irb6-hil run --config <config>` in ``work``, recording to ``work/logs``, steered over its
    control socket, stopped with SIGTERM."""

    def __init__(self, work: Path, sets: Mapping[str, str], config: Path = SIM_CONFIG) -> None:
        work.mkdir(parents=True, exist_ok=True)
        self.work = work
        self.socket_path = str(work / "ctl.sock")
        all_sets = {
            "runtime.socket_path": self.socket_path,
            "record.directory": str(work / "logs"),
            **sets,
        }
        command = [sys.executable, "-m", "irb6_hil.cli", "run", "--config", str(config)]
        for key, value in all_sets.items():
            command += ["--set", f"{key}={value}"]
        env = {k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"}
        self._stderr = (work / "daemon.log").open("wb")
        self.process = subprocess.Popen(
            [*command, "--log-format", "json"], cwd=work, env=env,
            stdout=subprocess.DEVNULL, stderr=self._stderr,
        )  # fmt: skip

    def request(self, cmd: str, timeout_s: float = 10.0, **fields: Any) -> dict[str, Any]:
        """One request on a new connection and its reply (``ok`` may be false)."""
        return send_request(self.socket_path, cmd, timeout_s=timeout_s, **fields)

    def status(self) -> dict[str, Any]:
        """The status reply; a refused status is an error."""
        reply = self.request("status")
        if not reply.get("ok"):
            raise RuntimeError(f"status refused: {reply}")
        return reply

    def wait_ready(self, timeout_s: float = START_S) -> dict[str, Any]:
        """Until the status says ready (imports, numba, drivers opened); that status."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                code = self.process.returncode
                raise RuntimeError(f"the daemon exited with {code}: {self.tail()}")
            try:
                status = self.status()
                if status["runtime"]["ready"]:
                    return status
            except (ControlSocketError, RuntimeError):
                pass
            try:
                self.process.wait(timeout=0.1)
            except subprocess.TimeoutExpired:
                continue
        raise RuntimeError(f"the daemon was not ready within {timeout_s:g} s")

    def tail(self) -> str:
        """The end of the daemon's stderr."""
        return (self.work / "daemon.log").read_text(errors="replace")[-2000:]

    def stop(self) -> int:
        """SIGTERM (a controlled stop), then the exit code; SIGKILL after 60 s."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._stderr.close()
        return self.process.returncode

    def log(self) -> RunLog:
        """The run's MCAP log (every file of its one run directory)."""
        runs = sorted(p for p in (self.work / "logs").iterdir() if p.is_dir())
        return load_log(runs[-1])

    def process_ids(self, status: Mapping[str, Any]) -> dict[str, Any]:
        """Which process is which: the one started, its descendants, the one that holds the
        control socket's listening file descriptor, and the PID the status reply names as the
        runtime's."""
        tree = [self.process.pid, *descendants(self.process.pid)]
        return {
            "started": self.process.pid,
            "processes": {pid: command_name(pid) for pid in tree},
            "socket": socket_holders(self.socket_path, tree),
            "status_runtime_pid": status.get("runtime", {}).get("pid"),
            "fifo_threads": {pid: fifo_threads(pid) for pid in tree},
        }


def descendants(pid: int) -> list[int]:
    """Every live descendant of ``pid`` (/proc/<pid>/task/*/children)."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            children = [int(c) for c in (task / "children").read_text().split()]
        except (OSError, ValueError):
            continue
        for child in children:
            found += [child, *descendants(child)]
    return found


def fifo_threads(pid: int) -> list[str]:
    """``name:priority`` of the process's threads that run SCHED_FIFO (/proc/<pid>/task/*/stat:
    fields 40 rt_priority and 41 policy; 1 is SCHED_FIFO)."""
    found = []
    for task in sorted(Path(f"/proc/{pid}/task").glob("*")):
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[38]) == os.SCHED_FIFO:
            found.append(f"{name}:{fields[37]}")
    return found


def command_name(pid: int) -> str:
    """The process's command line, shortened (empty if it is gone)."""
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return ""
    words = [w.decode(errors="replace") for w in raw.split(b"\0") if w]
    return " ".join(Path(w).name if w.startswith("/") else w for w in words[:6])


def socket_holders(path: str, pids: list[int]) -> list[int]:
    """Which of ``pids`` hold the Unix socket listening at ``path`` (by its inode, from
    /proc/net/unix and each process's file descriptors)."""
    inodes = set()
    for line in Path("/proc/net/unix").read_text().splitlines()[1:]:
        fields = line.split()
        if len(fields) >= 8 and fields[7] == path:
            inodes.add(f"socket:[{fields[6]}]")
    holders = []
    for pid in pids:
        try:
            links = {os.readlink(fd) for fd in Path(f"/proc/{pid}/fd").iterdir()}
        except OSError:
            continue
        if links & inodes:
            holders.append(pid)
    return holders


def fifo_permitted() -> bool:
    """Whether a process started here may take SCHED_FIFO (tried in a throwaway child)."""
    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    probe = subprocess.run([sys.executable, "-c", code], capture_output=True, check=False)
    return probe.returncode == 0


def steal_per_cpu_ns() -> list[int]:
    """Hypervisor steal time so far, per vCPU (/proc/stat's cpuN lines), nanoseconds."""
    tick_ns = 1_000_000_000 // os.sysconf("SC_CLK_TCK")
    lines = Path("/proc/stat").read_text().splitlines()
    return [
        int(line.split()[8]) * tick_ns for line in lines if line[:3] == "cpu" and line[3:4] != " "
    ]


class StealSampler:
    """Per-vCPU steal sampled every ``interval_s`` on a thread of the benchmark, to say when a host
    stall happened, not only in which span: a trip is explained by one vCPU losing a period to
    the hypervisor just before it (the kernel counts steal in ticks of 10 ms; a late sample only
    widens the interval its increment is given to)."""

    def __init__(self, interval_s: float = 0.02) -> None:
        self._interval_s = interval_s
        self.samples: list[tuple[int, list[int]]] = []  # (wall-clock ns, per-vCPU steal ns)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="steal-sampler", daemon=True)

    def __enter__(self) -> StealSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((time.time_ns(), steal_per_cpu_ns()))
            self._stop.wait(self._interval_s)

    def worst_ns(self, start_ns: int, end_ns: int) -> int:
        """The most steal one vCPU had between the last sample before ``start_ns`` and the first
        after ``end_ns``; 0 where no samples cover the interval."""
        times = [t for t, _ in self.samples]
        first = max(bisect.bisect_right(times, start_ns) - 1, 0)
        last = min(bisect.bisect_left(times, end_ns), len(times) - 1)
        if last <= first:
            return 0
        before, after = self.samples[first][1], self.samples[last][1]
        return max((b - a for a, b in zip(before, after, strict=True)), default=0)


def steal_s() -> float:
    """Hypervisor steal time so far, all vCPUs (/proc/stat), seconds."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()
    return int(fields[8]) / os.sysconf("SC_CLK_TCK")


@dataclass
class CyclictestSpan:
    """cyclictest over one span of wall time, and what it saw (None: it failed, ``error``)."""

    start_ns: int
    end_ns: int
    steal_s: float
    run: CyclictestRun | None
    error: str = ""

    @property
    def late(self) -> int | None:
        """Its wake-ups at least a period late (the host, not our process, delayed them)."""
        return None if self.run is None else self.run.late_by_a_period

    @property
    def host_stall(self) -> bool:
        """Steal or a cyclictest wake-up a period late in this span."""
        return self.steal_s >= STEAL_EXPLAINS_S or bool(self.late)


class Cyclictest:
    """cyclictest at the daemon's period and priority (0, SCHED_OTHER, where SCHED_FIFO is refused)
    for ``seconds`` (whole seconds), started now; ``finish()`` waits for it. The span it measured
    starts here and lasts ``seconds``."""

    def __init__(
        self, seconds: int, work: Path, *, enabled: bool = True, priority: int = PRIORITY
    ) -> None:
        self.seconds = seconds
        self.json_path = work / f"cyclictest-{time.monotonic_ns()}.json"
        self._steal = steal_s()
        self.start_ns = time.time_ns()
        self.proc = None
        if enabled:
            self.proc = start_cyclictest(PERIOD_US, seconds, priority, self.json_path, None)

    def finish(self) -> CyclictestSpan:
        """Wait for it to end (or, without cyclictest, for its span to pass) and read it."""
        end_ns = self.start_ns + self.seconds * 1_000_000_000
        if self.proc is None:
            time.sleep(max(0.0, (end_ns - time.time_ns()) / 1e9))  # the span's length
            return CyclictestSpan(self.start_ns, end_ns, steal_s() - self._steal, None, NOT_RUN)
        try:
            _, err = self.proc.communicate(timeout=self.seconds + 30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        steal = steal_s() - self._steal
        if self.proc.returncode != 0 or not self.json_path.exists():
            error = f"cyclictest exited {self.proc.returncode}: {err.strip()[-300:]}"
            return CyclictestSpan(self.start_ns, end_ns, steal, None, error)
        run = read_cyclictest(self.json_path, " ".join(self.proc.args), PERIOD_US)
        return CyclictestSpan(self.start_ns, end_ns, steal, run)


def timing_between(log: RunLog, start_ns: int, end_ns: int) -> dict[str, npt.NDArray[Any]]:
    """The timing channel's columns for cycles whose deadline (log time, wall clock) lies in
    [start_ns, end_ns)."""
    timing = log.channels[TIMING]
    stamps = timing["log_time_ns"]
    keep = (stamps >= start_ns) & (stamps < end_ns)
    return {key: column[keep] for key, column in timing.items()}


def wake_latency_slept_ns(timing: Mapping[str, npt.NDArray[Any]]) -> npt.NDArray[Any]:
    """Each cycle's wake-up against the first slot after the previous cycle's logged end.

    The log's ``wake_latency`` is against the slot the cycle ran: a wake-up a period late or more
    moves the cycle to the latest slot begun and counts the others as skipped, so it never shows
    a latency above a period. The slot the loop slept for is the first one after the previous
    cycle ended; the log has that cycle's wake-up plus its compute up to the record, not the
    work after it (commands applied, the status snapshot), so a tail that crossed a slot's start
    counts here as latency too. The first cycle and cycles after a gap in the log are left out."""
    deadline = timing["deadline"].astype(np.int64)
    wake = deadline + timing["wake_latency"].astype(np.int64)
    if deadline.size < 2:
        return np.zeros(0)
    follows = np.diff(timing["cycle"]) == 1
    if not follows.any():
        return np.zeros(0)
    steps = np.diff(deadline) // (timing["skipped"][1:].astype(np.int64) + 1)
    period = int(np.median(steps[follows]))
    prev_end = wake[:-1] + timing["compute"][:-1].astype(np.int64)
    first = deadline[:-1] + period
    behind = np.maximum(0, -(-(prev_end - first) // period))  # slots begun before the sleep
    slept_for = first + behind * period
    return (wake[1:] - slept_for)[follows]


def percentiles_us(values_ns: npt.NDArray[Any]) -> tuple[float, float, float]:
    """p50, p99, max in microseconds (nan for no values)."""
    if values_ns.size == 0:
        return (float("nan"),) * 3  # type: ignore[return-value]
    us = values_ns / 1e3
    return float(np.percentile(us, 50)), float(np.percentile(us, 99)), float(us.max())


def would_trip(timing: Mapping[str, npt.NDArray[Any]]) -> int:
    """Deadline trips the default limit raises over these cycles (3 late cycles in a row, late
    meaning overrun or slots skipped, or one stall of 12 skipped slots), counted on past the
    first (the daemon latches the first), the streak starting again."""
    trips = streak = 0
    for overrun, skipped in zip(timing["overrun"], timing["skipped"], strict=True):
        streak = streak + 1 if (overrun or skipped > 0) else 0
        if skipped >= TRIP_SKIPPED or streak >= TRIP_CONSECUTIVE:
            trips += 1
            streak = 0
    return trips


class Burners:
    """``count`` processes spinning at normal priority (SCHED_OTHER) while the block runs."""

    def __init__(self, count: int, seconds: float) -> None:
        self.count, self.seconds = count, seconds
        self.procs: list[subprocess.Popen[bytes]] = []

    def __enter__(self) -> Burners:
        code = BURN.format(s=self.seconds)
        self.procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(self.count)]
        return self

    def __exit__(self, *exc: object) -> None:
        for proc in self.procs:
            proc.kill()
            proc.wait()

    @property
    def pids(self) -> Iterator[int]:
        return (proc.pid for proc in self.procs)
