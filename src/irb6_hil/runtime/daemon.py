"""The daemon: a ControlCycle run at a fixed rate on its own thread, steered through a socket.

Threads: the caller's (main) thread installs the signal handlers, starts the control-socket thread
and the loop thread, then only waits. The loop thread opens the cycle, applies the real-time set-up
to itself, and runs ``wait -> step -> commands -> publish -> notify`` every slot until a stop has
run to its end; then it closes the cycle. Every ControlCycle call comes from the loop thread.

Lifecycle: the cycle comes up IDLE; READY=1 goes to systemd after the first cycle; SIGTERM,
SIGINT, SIGHUP, ``duration_s`` or (with ``exit_when_done``) the end of the task begin a controlled
stop, which the loop keeps stepping until ``cycle.is_stopped()``; exit code 0, or 1 if the cycle
failed, the task ended in a trip (``exit_when_done``) or the stop took longer than
``stop_timeout_s``.

Every ending is a controlled stop. An exception out of a cycle is logged with its traceback and
begins the same controlled stop as SIGTERM (exit code 1); only if the cycle fails again while
stopping does the loop give up and close the cycle, whose ``close()`` takes the drives' power off.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

import structlog

from irb6_hil.errors import Irb6Error
from irb6_hil.logging_setup import ThrottledEvent
from irb6_hil.runtime.clock import Clock, MonotonicClock
from irb6_hil.runtime.commands import CommandQueue
from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.runtime.control_socket import ControlSocketServer
from irb6_hil.runtime.cycle_api import ControlCycle, SlotInfo
from irb6_hil.runtime.loop_notifier import LoopNotifier, status_text
from irb6_hil.runtime.plane_link import PlaneLink
from irb6_hil.runtime.plane_supervisor import PlaneSupervisor
from irb6_hil.runtime.realtime import (
    HeapTrimmer,
    RealtimeReport,
    SlackCollector,
    apply_realtime,
    raise_receive_threads,
    raise_waiting_thread,
    set_thread_name,
    undo_process_wide,
)
from irb6_hil.runtime.scheduler import FixedRateScheduler
from irb6_hil.runtime.sd_notify import SdNotifier

_log = structlog.get_logger("irb6_hil.runtime.daemon")

# Each begins a controlled stop. SIGHUP is what a closed terminal or a lost SSH session sends: its
# default action would kill the daemon mid-motion, with the log unfinished and the socket left.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)


@dataclass(frozen=True, slots=True)
class DaemonOptions:
    """Command-line choices of `irb6-hil run`."""

    duration_s: float | None = None  # begin a controlled stop after this long
    autostart: bool = False  # send "start" right after the first cycle
    exit_when_done: bool = False  # begin a controlled stop once cycle.task_done()
    control_socket: bool = True  # serve the control socket (tests may run without)
    log_level: str = "info"  # for the control-plane process's own log lines
    log_format: str = "auto"


@dataclass(slots=True)
class DaemonResult:
    """How a run ended."""

    exit_code: int = 0
    # SIGTERM, SIGINT, SIGHUP, duration, task-done, trip, request, error, autostart-refused
    reason: str = ""
    error: str = ""  # the exception that ended the run (reason "error"), as logged
    final_snapshot: dict[str, Any] = field(default_factory=dict)  # taken just before close()
    stats: dict[str, Any] = field(default_factory=dict)
    task_done: bool = False


class Daemon:
    """Runs one ControlCycle; ``run()`` blocks until the daemon has stopped."""

    def __init__(
        self,
        cycle: ControlCycle,
        config: RuntimeConfig,
        options: DaemonOptions | None = None,
        *,
        clock: Clock | None = None,
        notifier: SdNotifier | None = None,
        apply_realtime_setup: bool = True,
    ) -> None:
        self._cycle = cycle
        self._config = config
        self._options = options or DaemonOptions()
        self._clock = clock or MonotonicClock()
        self._notifier = notifier or SdNotifier()
        self._apply_rt = apply_realtime_setup
        self.scheduler = FixedRateScheduler(config.period_ns, self._clock)
        self.commands = CommandQueue(config.control_socket.max_queued_commands)
        self._server: ControlSocketServer | None = None
        self._link: PlaneLink | None = None  # runtime.control_plane 'process'
        self._plane: PlaneSupervisor | None = None
        self._stop_reason: str | None = None  # set from any thread; the loop acts on it
        self._ready = threading.Event()
        self._before_first_snapshot: dict[str, Any] = {"state": "STARTING"}
        self._published: dict[str, Any] = self._before_first_snapshot
        self._stopping = False
        self._realtime = RealtimeReport()
        self._loop_notifier: LoopNotifier | None = None
        self._result = DaemonResult()
        self._started_ns = 0
        self._waiting_thread = 0  # native id of the thread in run(), raised below the loop
        self._trimmer = HeapTrimmer(config.realtime.heap_trim_interval_s)
        self._overrun_log = ThrottledEvent(
            _log, "loop.overrun", config.overrun.log_interval_s, clock=self._clock.now_ns
        )

    # -- control from other threads ----------------------------------------------------------

    def request_stop(self, reason: str = "request") -> None:
        """Begin a controlled stop (thread-safe, async-signal-safe: sets one attribute)."""
        if self._stop_reason is None:
            self._stop_reason = reason

    def wait_ready(self, timeout_s: float) -> bool:
        """True once the first cycle has run (for tests and embedding)."""
        return self._ready.wait(timeout_s)

    @property
    def socket_path(self) -> str:
        """Where the control socket listens."""
        return self._config.socket_path

    def status(self) -> dict[str, Any]:
        """The last published snapshot merged with timing statistics (any thread)."""
        published = self._published
        reply = dict(published)
        runtime = self.scheduler.stats()
        runtime.update(
            uptime_s=(self._clock.now_ns() - self._started_ns) / 1e9 if self._started_ns else 0.0,
            # ready once the loop has published a snapshot too: a ready status always carries one
            ready=self._ready.is_set() and published is not self._before_first_snapshot,
            stopping=self._stopping,
            pid=os.getpid(),
            realtime=self._realtime.as_dict(),
            watchdog_pings=self._loop_notifier.watchdog_sent if self._loop_notifier else 0,
            commands_applied=self.commands.applied + (self._link.applied if self._link else 0),
            control_plane=self._control_plane_status(),
            heap_trims=self._trimmer.trims,
            heap_trim_longest_ms=round(self._trimmer.longest_s * 1e3, 3),
        )
        reply["runtime"] = runtime
        return reply

    def _control_plane_status(self) -> dict[str, Any]:
        link, plane = self._link, self._plane
        if link is None or plane is None:
            return {"mode": "thread" if self._server is not None else "none"}
        return {"mode": "process", "pid": plane.pid, "starts": plane.starts,
                "lost": link.lost, "losses": link.losses, "expired_commands": link.expired,
                "status_dropped": link.status_dropped}  # fmt: skip

    # -- the caller's thread -----------------------------------------------------------------

    def run(self) -> DaemonResult:
        """Serve the socket, run the loop thread, wait for it; returns how the run ended."""
        restore = self._install_signal_handlers()
        try:
            if self._options.control_socket:
                self._start_control_plane()  # here, not on the loop thread: no SCHED_FIFO
            self._waiting_thread = threading.get_native_id()
            loop = threading.Thread(target=self._loop_main, name="irb6-loop")
            loop.start()
            while loop.is_alive():
                # a signal sent to the process is delivered to this (waiting) thread and
                # interrupts the wait at once; the timeout bounds how soon a lost control
                # plane is replaced
                loop.join(0.1 if self._plane is not None else 1.0)
                if self._plane is not None:
                    self._plane.watch()
                else:  # the log writer runs here: its arena creeps up unless trimmed
                    self._trimmer.maybe_trim()  # this idle thread may wait on malloc's locks
        finally:
            if self._server is not None:
                self._server.stop()
            if self._link is not None and self._plane is not None:
                self._link.close()  # the loop has ended: the plane finishes and exits
                self._plane.stop()
                self._link.dispose()
            self.commands.close()
            restore()
        self._notifier.close()
        return self._result

    def _start_control_plane(self) -> None:
        if self._config.control_plane == "thread":
            self._server = ControlSocketServer(self._config, self.status, self.commands)
            self._server.start()
            return
        self._link = PlaneLink(self._config, self._clock.now_ns)
        self._plane = PlaneSupervisor(self._config, self._link,
                                      log_level=self._options.log_level,
                                      log_format=self._options.log_format)  # fmt: skip
        self._plane.start()
        if hasattr(self._cycle, "writer_host"):  # its recorder's writer runs in the plane too
            self._cycle.writer_host = self._link

    def _install_signal_handlers(self) -> Any:
        if threading.current_thread() is not threading.main_thread():
            return lambda: None

        def handler(signum: int, _frame: FrameType | None) -> None:
            self.request_stop(signal.Signals(signum).name)

        previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}

        def restore() -> None:
            for sig, old in previous.items():
                signal.signal(sig, old)

        return restore

    # -- the loop thread ---------------------------------------------------------------------

    def _loop_main(self) -> None:
        set_thread_name("irb6-loop")
        cycle = self._cycle
        try:
            cycle.open()
        except Exception as err:
            _log.error(
                "daemon.open_failed", error=str(err), exc_info=not isinstance(err, Irb6Error)
            )
            self._result.exit_code, self._result.reason = 1, "error"
            self._close_cycle()
            return
        try:
            if self._apply_rt:
                self._realtime = apply_realtime(self._config.realtime)
                receive_threads = getattr(cycle, "receive_threads", None)
                if receive_threads is not None:
                    raise_receive_threads(receive_threads(), self._realtime)
                if self._waiting_thread:
                    raise_waiting_thread(self._waiting_thread, self._realtime)
            self._loop()
        except Exception as err:
            # outside a cycle (set-up, the scheduler): nothing steps any more, close at once
            self._fail(err, "daemon.loop_failed")
        finally:
            self._finish()

    def _fail(self, err: Exception, event: str) -> None:
        """Log ``err`` with its traceback and mark the run failed (exit code 1)."""
        try:
            state = self._cycle.state
        except Exception:  # a cycle this broken still gets its error logged
            state = "unknown"
        _log.error(event, error=repr(err), state=state, exc_info=True)
        self._result.exit_code = 1
        self._result.reason = "error"
        self._result.error = self._result.error or repr(err)

    def _finish(self) -> None:
        undo_process_wide(self._realtime)
        try:
            self._result.final_snapshot = self._cycle.snapshot()
            self._result.task_done = self._cycle.task_done()
        except Exception as err:
            _log.error("daemon.final_snapshot_failed", error=str(err), exc_info=True)
        self._close_cycle()
        self._result.stats = self.scheduler.stats()
        self._overrun_log.flush()
        _log.info(
            "daemon.stopped",
            reason=self._result.reason,
            exit_code=self._result.exit_code,
            state=self._result.final_snapshot.get("state"),
            cycles=self.scheduler.cycles,
            skipped_slots=self.scheduler.skipped_total,
        )

    def _close_cycle(self) -> None:
        try:
            self._cycle.close()
        except Exception as err:
            _log.error("daemon.close_failed", error=str(err), exc_info=True)
            self._result.exit_code = 1

    def _loop(self) -> None:
        """The fixed-rate loop. Real-time from ``wait()`` to ``end()``."""
        cfg, sched, cycle, commands = self._config, self.scheduler, self._cycle, self.commands
        per_cycle = cfg.control_socket.commands_per_cycle
        collector = SlackCollector(int(sched.period_ns * cfg.realtime.gc_min_slack_fraction))
        notify = self._loop_notifier = LoopNotifier(self._notifier, cfg, sched)
        ending = _EndCheck(self, cfg, self._options)
        sched.start()
        self._started_ns = sched.start_ns
        while True:
            slot = sched.wait()
            if self._stop_reason is not None and not self._stopping:
                ending.stop_began_ns = slot.wake_ns
                self._begin_stop()
            try:
                cycle.step(slot)
            except Exception as err:
                if self._stopping:
                    self._fail(err, "daemon.cycle_failed_while_stopping")
                    return  # the cycle cannot even stop: close() takes the drives' power off
                self._fail(err, "daemon.cycle_failed")
                self._stop_reason = self._stop_reason or "error"
                continue  # the next slot begins the controlled stop
            if slot.overrun:
                self._on_overrun(slot)
            else:
                self._overrun_log.poll()
            if not self._ready.is_set():
                self._first_cycle_done()
            link = self._link
            if link is not None:
                link.poll(self._apply_command, per_cycle)
                self._watch_plane(link, notify)
            else:
                commands.drain(self._apply_command, per_cycle)
                if self._server is not None and self._server.dead and not notify.control_plane_lost:
                    self._on_control_plane_lost(notify, "the control socket thread ended")
            snapshot = cycle.snapshot()
            self._published = snapshot
            if link is not None:
                link.publish(self.status)  # then the replies: after the status showing them
            else:
                commands.release()  # replies after the status that shows their effect
            notify.after_cycle(slot, snapshot)
            if ending.reached(slot, snapshot):
                break
            sched.end()
            collector.maybe_collect(sched.time_left_ns())

    def _begin_stop(self) -> None:
        self._stopping = True
        if self._result.reason != "error":
            self._result.reason = self._stop_reason or "request"
        self._cycle.request_stop(self._result.reason)
        self._notifier.stopping()
        _log.info("daemon.stopping", reason=self._result.reason, state=self._cycle.state)

    def _first_cycle_done(self) -> None:
        self._ready.set()
        self._notifier.ready(status_text((self._cycle.state, None)))
        _log.info(
            "daemon.ready",
            rate_hz=self._config.rate_hz,
            socket=self._config.socket_path if self._options.control_socket else None,
            state=self._cycle.state,
        )
        if self._options.autostart:
            reply = self._apply_command("start", {})
            if not reply["ok"]:
                _log.error("daemon.autostart_refused", error=reply["error"])
                self._result.exit_code = 1
                self.request_stop("autostart-refused")

    def _watch_plane(self, link: PlaneLink, notify: LoopNotifier) -> None:
        """React to the control-plane process's loss once, and to a new one serving."""
        if link.lost is not None and not notify.control_plane_lost:
            self._on_control_plane_lost(notify, link.lost)
        elif link.lost is None and notify.control_plane_lost:
            notify.control_plane_lost = False  # a new plane serves: the watchdog is fed again
            _log.warning("daemon.control_plane_restored", state=self._cycle.state,
                         cycle=self.scheduler.cycles)  # fmt: skip
            self._notifier.status(status_text((self._cycle.state, None)))

    def _on_control_plane_lost(self, notify: LoopNotifier, reason: str) -> None:
        """The control plane is gone: nobody can stop or steer the robot through the socket,
        and with control_plane 'process' the log writer went with it. The watchdog is not fed
        until a new control plane serves (in thread mode, never: systemd restarts the daemon,
        which comes up IDLE); with on_control_plane_loss 'stop' the motion ends now in a
        category 2 stop."""
        notify.control_plane_lost = True
        action = self._config.on_control_plane_loss
        _log.error("daemon.control_plane_lost", action=action, reason=reason,
                   state=self._cycle.state, cycle=self.scheduler.cycles)  # fmt: skip
        self._notifier.status("control plane lost")
        if action == "stop":
            message = f"control plane lost: {reason}"
            self._apply_command("stop", {"category": 2, "message": message})

    def _on_overrun(self, slot: SlotInfo) -> None:
        self._overrun_log(
            slot=slot.index,
            skipped=slot.skipped,
            late_ms=round(
                (slot.wake_ns - slot.deadline_ns + slot.skipped * self.scheduler.period_ns) / 1e6, 3
            ),
            consecutive=self.scheduler.consecutive_overruns,
            skipped_total=self.scheduler.skipped_total,
        )

    def _apply_command(self, name: str, args: Mapping[str, Any]) -> dict[str, Any]:
        """Run one command on the loop thread; refusals become error replies."""
        try:
            fields = self._cycle.command(name, args)
        except Irb6Error as err:
            return {"ok": False, "error": str(err)}
        except Exception as err:  # a bug in the cycle: log it loudly, keep the loop alive
            _log.error("daemon.command_failed", cmd=name, error=repr(err), exc_info=True)
            return {"ok": False, "error": f"internal error in {name}: {err!r}"}
        return {**fields, "ok": True}


class _EndCheck:
    """Decides after each cycle whether to begin a stop (duration, task done) or to end the loop."""

    __slots__ = (
        "_daemon",
        "_duration_ns",
        "_exit_when_done",
        "_timeout_ns",
        "_timeout_s",
        "stop_began_ns",
    )

    def __init__(self, daemon: Daemon, config: RuntimeConfig, options: DaemonOptions) -> None:
        self._daemon = daemon
        self._duration_ns = int(options.duration_s * 1e9) if options.duration_s else 0
        self._exit_when_done = options.exit_when_done
        self._timeout_s = config.stop_timeout_s
        self._timeout_ns = int(config.stop_timeout_s * 1e9)
        self.stop_began_ns = 0

    def reached(self, slot: SlotInfo, snapshot: Mapping[str, Any]) -> bool:
        """True when the loop should end now. Real-time."""
        daemon = self._daemon
        cycle = daemon._cycle
        if daemon._stopping:
            if cycle.is_stopped():
                return True
            if slot.wake_ns - self.stop_began_ns > self._timeout_ns:
                _log.error("daemon.stop_timeout", timeout_s=self._timeout_s, state=cycle.state)
                daemon._result.exit_code = 1
                return True
        elif self._duration_ns and slot.wake_ns - daemon.scheduler.start_ns >= self._duration_ns:
            daemon.request_stop("duration")
        elif self._exit_when_done and cycle.task_done():
            daemon.request_stop("task-done")
        elif self._exit_when_done and cycle.state == "FAULT":
            # the task cannot finish without a reset nobody will send: end, and say why
            self._tripped(snapshot)
        return False

    def _tripped(self, snapshot: Mapping[str, Any]) -> None:
        daemon = self._daemon
        trip = trip_of(snapshot)
        daemon._result.exit_code = 1
        daemon._result.error = trip
        _log.error("daemon.task_tripped", trip=trip)
        daemon.request_stop("trip")


def trip_of(snapshot: Mapping[str, Any]) -> str:
    """The last trip of a cycle snapshot as one line: reason (category N): message."""
    safety = snapshot.get("safety")
    last = safety.get("last_trip") if isinstance(safety, Mapping) else None
    if last is None:
        last = snapshot.get("last_trip")
    if isinstance(last, str) and last:
        return last
    if not isinstance(last, Mapping):
        return "a fault is latched (no trip reported)"
    return f"{last.get('reason')} (category {last.get('category')}): {last.get('message')}"
