"""The threads beside the loop in its process: the drivers' bus receive threads run SCHED_FIFO just
below the loop, the thread that waits for the loop (signals, supervision) two below."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import uuid

import can
from runtime_helpers import wait_for

from irb6_hil.drivers.can.link import CanLink
from irb6_hil.drivers.can_config import CanConfig
from irb6_hil.runtime.realtime import (
    RealtimeReport,
    raise_receive_threads,
    raise_waiting_thread,
    undo_process_wide,
)


def test_a_can_link_names_its_receive_thread_and_the_loop_raises_it() -> None:
    """python-can's receive thread of an open link (the real canopen/python-can stack on a
    virtual bus) is listed, and ends up SCHED_FIFO at the loop's priority minus one; where this
    process may not use SCHED_FIFO, the refusal is reported, never raised."""
    channel = f"irb6-rx-{uuid.uuid4().hex}"
    link = CanLink(CanConfig(interface="virtual", channel=channel), 1 / 120,
                   bus_factory=lambda: can.Bus(interface="virtual", channel=channel))  # fmt: skip
    link.open()
    try:
        threads = link.receive_threads()
        assert len(threads) == 1 and threads[0].is_alive()
        report = RealtimeReport(sched_fifo=True, priority=40)
        raise_receive_threads(threads, report)
        native = threads[0].native_id
        assert native is not None
        if report.warnings:
            assert report.warnings == ["realtime.receive_thread_refused"]
            assert report.receive_threads == 0
        else:
            assert report.receive_threads == 1
            assert os.sched_getscheduler(native) == os.SCHED_FIFO
            assert os.sched_getparam(native).sched_priority == 39
    finally:
        link.close()
    assert link.receive_threads() == []


def test_nothing_is_raised_when_the_loop_itself_is_not_sched_fifo() -> None:
    """A loop that runs SCHED_OTHER (refused) leaves its receive threads as they are: a receive
    thread above the loop would take its CPU."""
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait)
    thread.start()
    try:
        report = RealtimeReport(sched_fifo=False, priority=0)
        raise_receive_threads([thread], report)
        assert thread.native_id is not None
        assert os.sched_getscheduler(thread.native_id) == os.SCHED_OTHER
        assert report.receive_threads == 0 and report.warnings == []
    finally:
        stop.set()
        thread.join()


def _policy(native_id: int) -> tuple[int, int, bool]:
    """(policy without the reset-on-fork flag, priority, whether the flag is set)."""
    raw = os.sched_getscheduler(native_id)
    flag = os.SCHED_RESET_ON_FORK
    return raw & ~flag, os.sched_getparam(native_id).sched_priority, bool(raw & flag)


def test_the_waiting_thread_runs_below_the_loop_and_what_it_starts_does_not() -> None:
    """The thread that waits for the loop (the daemon's main thread) is raised to SCHED_FIFO two
    below the loop with SCHED_RESET_ON_FORK: a thread it starts and a process it spawns begin
    SCHED_OTHER; ``undo_process_wide`` puts it back as it was. Where SCHED_FIFO is refused the
    refusal is a warning and nothing changes."""
    ready, stop = threading.Event(), threading.Event()
    seen: dict[str, tuple[int, int, bool]] = {}

    def waiter() -> None:
        ready.wait()
        child = threading.Thread(
            target=lambda: seen.update(thread=_policy(threading.get_native_id()))
        )
        child.start()
        child.join()
        spawned = subprocess.run(
            [sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        seen["process"] = (int(spawned.stdout), 0, False)
        stop.wait()

    thread = threading.Thread(target=waiter)
    thread.start()
    try:
        native = thread.native_id
        assert native is not None
        report = RealtimeReport(sched_fifo=True, priority=40)
        raise_waiting_thread(native, report)
        if report.warnings:
            assert report.warnings == ["realtime.waiting_thread_refused"]
            assert report.waiting_thread == 0
            assert _policy(native)[0] == os.SCHED_OTHER
            return
        assert _policy(native) == (os.SCHED_FIFO, 38, True)
        assert report.as_dict()["waiting_thread_raised"] is True
        ready.set()
        assert wait_for(lambda: "process" in seen, 30.0)
        assert seen["thread"][0] == os.SCHED_OTHER
        assert seen["process"][0] == os.SCHED_OTHER
        undo_process_wide(report)
        assert _policy(native) == (os.SCHED_OTHER, 0, False)
        assert report.waiting_thread == 0
    finally:
        ready.set()
        stop.set()
        thread.join()


def test_the_waiting_thread_stays_as_it_is_when_the_loop_is_not_sched_fifo() -> None:
    """A loop refused SCHED_FIFO leaves the waiting thread SCHED_OTHER (never above the loop)."""
    report = RealtimeReport(sched_fifo=False, priority=0)
    raise_waiting_thread(threading.get_native_id(), report)
    assert _policy(threading.get_native_id())[0] == os.SCHED_OTHER
    assert report.waiting_thread == 0 and report.warnings == []
