"""The drivers' bus receive threads run SCHED_FIFO just below the loop, in the loop's process."""

from __future__ import annotations

import os
import threading
import uuid

import can

from irb6_hil.drivers.can.link import CanLink
from irb6_hil.drivers.can_config import CanConfig
from irb6_hil.runtime.realtime import RealtimeReport, raise_receive_threads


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
