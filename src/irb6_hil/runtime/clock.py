"""Clocks for the fixed-rate scheduler: the real monotonic clock and a fake one for tests.

The real clock sleeps to an absolute deadline with
``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` from libc through ctypes (Python's ``time``
module does not expose it). Where that call is not available the fallback computes the remaining
time just before sleeping and uses ``time.sleep``, which on Linux is itself a monotonic
``clock_nanosleep``; a deadline that has passed returns at once.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import time
from typing import Protocol

CLOCK_MONOTONIC = 1  # <linux/time.h>
TIMER_ABSTIME = 1


class Clock(Protocol):
    """Monotonic time in integer nanoseconds and a sleep to an absolute deadline."""

    def now_ns(self) -> int:
        """The current time on the monotonic clock."""

    def sleep_until_ns(self, deadline_ns: int) -> None:
        """Return at or after ``deadline_ns``; return at once if it has passed."""


class _Timespec(ctypes.Structure):
    _fields_ = (("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long))


def _load_clock_nanosleep() -> ctypes._CFuncPtr | None:  # type: ignore[name-defined]
    name = ctypes.util.find_library("c") or "libc.so.6"
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        func = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    func.argtypes = (ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p)
    func.restype = ctypes.c_int
    return func


class MonotonicClock:
    """``time.monotonic_ns`` and an absolute-deadline sleep (libc ``clock_nanosleep`` if any)."""

    def __init__(self, use_libc: bool = True) -> None:
        self._nanosleep = _load_clock_nanosleep() if use_libc else None
        self._request = _Timespec()
        self._request_ref = ctypes.byref(self._request)
        self.now_ns = time.monotonic_ns  # the bound builtin: no extra Python frame per call

    @property
    def uses_clock_nanosleep(self) -> bool:
        """True when sleeps go through libc's clock_nanosleep with TIMER_ABSTIME."""
        return self._nanosleep is not None

    def sleep_until_ns(self, deadline_ns: int) -> None:
        """Sleep to an absolute monotonic deadline. Real-time: one syscall, retried on EINTR."""
        if self._nanosleep is None:
            remaining = deadline_ns - time.monotonic_ns()
            if remaining > 0:
                time.sleep(remaining / 1e9)
            return
        request = self._request
        request.tv_sec, request.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        while True:
            result = self._nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, self._request_ref, None)
            if result != errno.EINTR:
                return


class FakeClock:
    """A clock that only moves when told to. Sleeping jumps to the deadline; tests ``advance``."""

    def __init__(self, start_ns: int = 1_000_000_000) -> None:
        self._now = start_ns
        self.sleeps: list[int] = []  # every deadline slept to, in order

    def now_ns(self) -> int:
        """The fake current time."""
        return self._now

    def sleep_until_ns(self, deadline_ns: int) -> None:
        """Jump to the deadline if it is in the future; record it."""
        self.sleeps.append(deadline_ns)
        self._now = max(self._now, deadline_ns)

    def advance(self, delta_ns: int) -> None:
        """Let time pass (for example a cycle's compute time or a stall)."""
        if delta_ns < 0:
            raise ValueError("a monotonic clock does not go back")
        self._now += delta_ns
