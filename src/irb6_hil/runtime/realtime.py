"""Real-time set-up of the loop thread: SCHED_FIFO, CPU affinity, mlockall, a frozen GC.

Call :func:`apply_realtime` from the loop thread itself after start-up (the scheduling policy and
the affinity are per thread on Linux; threads created later by that thread inherit them, so create
socket and writer threads from another thread). Each step the OS refuses is logged once as a
warning that says what to grant, and skipped: the daemon still runs, only with worse timing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import structlog

from irb6_hil.runtime.config import RealtimeConfig

MCL_CURRENT = 1
MCL_FUTURE = 2
MCL_ONFAULT = 4
PR_SET_NAME = 15

_log = structlog.get_logger("irb6_hil.runtime.realtime")


@dataclass(slots=True)
class RealtimeReport:
    """What was applied; ``warnings`` lists what was refused."""

    sched_fifo: bool = False
    priority: int = 0
    cpu_affinity: tuple[int, ...] = ()
    mlockall: bool = False
    gc_frozen: bool = False
    warnings: list[str] = field(default_factory=list)
    previous_switch_interval_s: float = 0.0  # to restore when the loop ends
    receive_threads: int = 0  # driver receive threads raised to SCHED_FIFO priority - 1
    waiting_thread: int = 0  # native id of the thread raised by raise_waiting_thread, 0: none
    waiting_thread_before: tuple[int, int] = (os.SCHED_OTHER, 0)  # its policy and priority

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON values (for status)."""
        return {
            "sched_fifo": self.sched_fifo,
            "priority": self.priority,
            "cpu_affinity": list(self.cpu_affinity),
            "mlockall": self.mlockall,
            "gc_frozen": self.gc_frozen,
            "receive_threads": self.receive_threads,
            "waiting_thread_raised": self.waiting_thread != 0,
            "warnings": list(self.warnings),
        }


def _warn(report: RealtimeReport, event: str, **fields: Any) -> None:
    report.warnings.append(event)
    _log.warning(event, **fields)


def _set_fifo(config: RealtimeConfig, report: RealtimeReport) -> None:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(config.priority))
    except OSError as err:
        _warn(
            report,
            "realtime.sched_fifo_refused",
            priority=config.priority,
            error=err.strerror,
            hint="grant CAP_SYS_NICE or LimitRTPRIO (the systemd unit does); the loop runs "
            "under SCHED_OTHER and its latency is not bounded",
        )
        return
    report.sched_fifo = True
    report.priority = config.priority


def raise_receive_threads(threads: Sequence[threading.Thread], report: RealtimeReport) -> None:
    """SCHED_FIFO one below the loop for the drivers' receive threads (in the loop's process).

    A CAN frame due before a deadline (a TPDO after SYNC) is taken by python-can's receive
    thread; under SCHED_OTHER an ordinary process can delay that thread past the deadline and
    the loop trips on a missing TPDO. Just below the loop, they run whenever the loop waits."""
    if not report.sched_fifo or not threads:
        return
    priority = max(report.priority - 1, 1)
    for thread in threads:
        native = thread.native_id
        if native is None or not thread.is_alive():
            continue
        try:
            os.sched_setscheduler(native, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as err:
            _warn(report, "realtime.receive_thread_refused", thread=thread.name,
                  error=err.strerror)  # fmt: skip
            continue
        report.receive_threads += 1


def raise_waiting_thread(native_id: int, report: RealtimeReport) -> None:
    """SCHED_FIFO two below the loop for the thread that waits for the loop in its process (the
    daemon's main thread: signals, the control plane's supervision), with SCHED_RESET_ON_FORK so
    that the threads it starts and the processes it spawns (the control plane) begin SCHED_OTHER.

    Why: every Python thread of the loop's process takes the interpreter lock the loop needs, and
    CPython's lock has no priority inheritance. A SCHED_OTHER holder that the kernel preempts (a
    FIFO thread woke on its CPU, then any busy process took the CPU back) keeps the loop and the
    receive threads waiting until the fair scheduler runs it again. Raised, its few microseconds
    of work per wake-up finish at once; below the receive threads, it never delays a frame.
    :func:`undo_process_wide` puts it back as it was (tests run daemons in their own main
    thread)."""
    if not report.sched_fifo:
        return
    try:
        before = (os.sched_getscheduler(native_id), os.sched_getparam(native_id).sched_priority)
        policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        os.sched_setscheduler(native_id, policy, os.sched_param(max(report.priority - 2, 1)))
    except OSError as err:
        _warn(report, "realtime.waiting_thread_refused", error=err.strerror)
        return
    report.waiting_thread, report.waiting_thread_before = native_id, before


def _set_affinity(config: RealtimeConfig, report: RealtimeReport) -> None:
    try:
        os.sched_setaffinity(0, config.cpu_affinity)
    except (OSError, ValueError) as err:
        _warn(
            report,
            "realtime.cpu_affinity_refused",
            cpus=list(config.cpu_affinity),
            available=sorted(os.sched_getaffinity(0)),
            error=str(err),
            hint="list CPUs that exist and that the cgroup allows",
        )
        return
    report.cpu_affinity = tuple(sorted(os.sched_getaffinity(0)))


def _lock_memory(config: RealtimeConfig, report: RealtimeReport) -> None:
    flags = MCL_CURRENT | MCL_FUTURE | (MCL_ONFAULT if config.mlock_on_fault else 0)
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        result = libc.mlockall(ctypes.c_int(flags))
        error = ctypes.get_errno() if result != 0 else 0
    except (OSError, AttributeError) as err:
        _warn(report, "realtime.mlockall_unavailable", error=str(err))
        return
    if error:
        _warn(
            report,
            "realtime.mlockall_refused",
            error=os.strerror(error),
            hint="grant CAP_IPC_LOCK or LimitMEMLOCK=infinity (the systemd unit does); pages "
            "may be swapped out and a cycle may stall on a page fault",
        )
        return
    report.mlockall = True


def set_thread_name(name: str) -> bool:
    """Name the calling OS thread (``ps -L``, ``top -H``, ``chrt``); at most 15 bytes are kept."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return int(libc.prctl(PR_SET_NAME, name.encode()[:15], 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def freeze_gc() -> None:
    """Collect everything once, move the survivors to the permanent generation, stop the GC."""
    gc.collect()
    gc.freeze()
    gc.disable()


def apply_realtime(config: RealtimeConfig) -> RealtimeReport:
    """Apply the configured set-up to the calling thread (and the process for mlockall and GC)."""
    report = RealtimeReport(previous_switch_interval_s=sys.getswitchinterval())
    sys.setswitchinterval(config.gil_switch_interval_s)
    if config.cpu_affinity:
        _set_affinity(config, report)
    if config.mlockall:
        _lock_memory(config, report)
    if config.sched_fifo:
        _set_fifo(config, report)
    if config.gc_freeze:
        freeze_gc()
        report.gc_frozen = True
    _log.info("realtime.applied", **report.as_dict())
    return report


class SlackCollector:
    """Runs the young generations' garbage collection only where the loop has time to spare.

    With the GC disabled nothing is collected automatically. After each cycle the loop calls
    :meth:`maybe_collect` with the time left before the next slot: generation 0 is collected once
    its allocation count passes the threshold, generation 1 once it holds enough collections, and
    only when at least ``min_slack_ns`` remain. Older generations are never collected while the loop
    runs (they hold start-up objects, frozen). Real-time: one ``gc.get_count`` when nothing is due.
    """

    __slots__ = ("_gen0_threshold", "_gen1_threshold", "_min_slack_ns", "collections")

    def __init__(self, min_slack_ns: int) -> None:
        thresholds = gc.get_threshold()
        self._gen0_threshold = thresholds[0] or 700
        self._gen1_threshold = thresholds[1] or 10
        self._min_slack_ns = min_slack_ns
        self.collections = 0

    def maybe_collect(self, slack_ns: int) -> bool:
        """Collect if due and there is slack; returns True if it collected."""
        if slack_ns < self._min_slack_ns:
            return False
        gen0, gen1, _ = gc.get_count()
        if gen1 >= self._gen1_threshold:
            gc.collect(1)
        elif gen0 >= self._gen0_threshold:
            gc.collect(0)
        else:
            return False
        self.collections += 1
        return True


class HeapTrimmer:
    """Hands the C heap's free pages back to the OS every ``interval_s`` (glibc ``malloc_trim``).

    Why: glibc keeps a freed page of a malloc arena resident unless it lies at the arena's top.
    The recorder's writer thread builds, compresses and copies each MCAP chunk (tens of kB, twice
    a second) in its own arena; long-lived blocks land between those buffers, so the arena's
    resident size ratchets up by 0.1-0.4 MB/min although nothing is leaked (measured with
    ``benchmarks/memprobe.py``: the growth is all in that arena, and ``malloc_trim`` removes it).
    ``malloc_trim(0)`` also returns free pages from the middle of every arena.

    Not real-time: it locks each arena in turn while it trims it (the whole call took at most
    0.7 ms here; ``longest_s``), so call :meth:`maybe_trim` from a thread that may wait, never
    from the loop thread. Where the C library has no ``malloc_trim`` (not glibc) it does nothing.
    Pages locked by mlockall cannot be released this way (madvise refuses locked pages), nor need
    they be: under mlockall an arena is resident whole from the start, and a 240 s probe with tasks
    and faults grew 0.01-0.03 MB/min (2026-12-13), so fragmentation cannot raise the RSS there.
    """

    __slots__ = ("_clock", "_interval_s", "_next_s", "_trim", "longest_s", "trims")

    def __init__(
        self,
        interval_s: float,
        clock: Callable[[], float] = time.monotonic,
        trim: Callable[[int], int] | None = None,  # default: glibc's malloc_trim
    ) -> None:
        self._interval_s = interval_s
        self._clock = clock
        self._next_s = clock() + interval_s
        self._trim = trim if interval_s > 0 else None
        if interval_s > 0 and trim is None:
            try:
                libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                self._trim = libc.malloc_trim
            except (OSError, AttributeError):
                _log.info("realtime.heap_trim_unavailable")
        self.trims = 0
        self.longest_s = 0.0

    def maybe_trim(self) -> bool:
        """Trim if the interval has passed; True if it trimmed."""
        now = self._clock()
        if self._trim is None or now < self._next_s:
            return False
        self._next_s = now + self._interval_s
        started = time.perf_counter()
        self._trim(0)
        self.longest_s = max(self.longest_s, time.perf_counter() - started)
        self.trims += 1
        return True


def restore_gc() -> None:
    """Undo :func:`freeze_gc` (tests and the end of a run)."""
    gc.unfreeze()
    gc.enable()


def undo_process_wide(report: RealtimeReport) -> None:
    """At the end of a run: the GC, the GIL switch interval and the waiting thread's scheduling as
    they were (memory stays locked; SCHED_FIFO and affinity ended with the loop thread)."""
    if report.waiting_thread:
        policy, priority = report.waiting_thread_before
        try:
            os.sched_setscheduler(report.waiting_thread, policy, os.sched_param(priority))
        except OSError as err:  # the thread has ended, or the policy may not be set back
            _log.warning("realtime.waiting_thread_not_restored", error=err.strerror)
        report.waiting_thread = 0
    if report.gc_frozen:
        restore_gc()
    if report.previous_switch_interval_s > 0:
        sys.setswitchinterval(report.previous_switch_interval_s)
