"""The recorder's queue: cycles and events in one shared-memory block, one producer, one consumer.

The loop (producer) copies each cycle into a fixed-size slot and each event into a byte ring; the
writer (consumer) takes them, writes them to the MCAP file, and *releases* them only once the
file holds them durably (its chunk flushed) or they are counted lost. So a writer that dies,
killed or crashed, loses nothing the loop queued: a new writer attached to the same block starts
at the last release and writes what the dead one had not made durable.

The block is a memfd (``memfd_create``): no name under /dev/shm, nothing to clean up, and it can be
handed to another process as a file descriptor. Both sides map it; the loop's side never
allocates, blocks or makes a system call per cycle. Ordering: the producer writes a slot, then
advances ``head``; the consumer reads ``head``, then the slots. x86-64 and AArch64 both keep
aligned 8-byte stores whole; x86-64 also keeps stores in order. On weaker memory models a
consumer could see ``head`` before the slot, so only those two are supported (checked at import).

Strings in the cycle scalars (supervisor state, task phase) are small sets: each distinct value is
stored once in a table in the block and the slot holds its index.
"""

from __future__ import annotations

import contextlib
import json
import mmap
import os
import platform
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from irb6_hil.record.cycle_record import SCALAR_ATTRS, CycleRecord, RecordLayout

if platform.machine() not in ("x86_64", "AMD64", "aarch64", "arm64"):  # pragma: no cover
    raise ImportError(f"record.ring: shared-memory ordering not verified on {platform.machine()}")

Event = tuple[int, int, str, str, str, int]  # loop time (ns), level, message, name, file, line

# Header words (int64).
HEAD = 0  # cycles produced
RELEASED = 1  # cycles the consumer has made durable or counted lost: their slots are free
EV_HEAD = 2  # event bytes produced
EV_RELEASED = 3
LOSS = 4  # bumped by the consumer each time it counts cycles lost (record.on_loss: stop)
CLOSED = 5  # the producer will add nothing more
EV_DROPPED = 6  # events the producer dropped (ring full, too long)
N_STRINGS = 7
FINAL_LOST = 8  # 8..11: a lost run still open at close: count, first cycle, first time, last
QUEUE_LOST = 12  # cycles lost on a full queue (the producer counts)
RECORD_ERRORS = 13
CONSUMER_BEAT = 14  # bumped by the consumer on every pass: a stuck writer stops bumping it
# The writer's counters, published by the consumer after every pass (Recorder.stats reads them).
W_CYCLES_WRITTEN = 16
W_CYCLES_LOST = 17  # on write errors
W_ERRORS = 18
W_EVENTS_WRITTEN = 19
W_EVENTS_LOST = 20
W_FILE_OPEN = 21
W_LIVE_PORT = 22  # 0: no live view
W_LIVE_SENT = 23
W_LIVE_DROPPED = 24
W_N_FILES = 25
W_STATE = 26  # WRITER_* below
_HEADER_WORDS = 32
WRITER_NONE, WRITER_RUNNING, WRITER_FAILED, WRITER_DONE = 0, 1, 2, 3
MAX_FILES = 4096  # file indices kept for ``files`` (a year of hourly files is 8760: the first ones)
ERROR_BYTES = 512

MAX_STRINGS = 64
STRING_BYTES = 32
EVENT_BYTES = 4 << 20  # 4 MiB: thousands of events, or a few tasks' worth of command arguments
MAX_EVENT_BYTES = 256 << 10
_LEN = struct.Struct("<I")

_STRING_FIELDS = tuple(
    i for i, name in enumerate(SCALAR_ATTRS) if name in ("supervisor_state", "task_phase")
)
_BOOL_FIELDS = tuple(
    i for i, name in enumerate(SCALAR_ATTRS) if name in ("sensor_fresh", "overrun")
)
_N_SCALARS = len(SCALAR_ATTRS)


@dataclass(frozen=True, slots=True)
class RingShape:
    """The block's geometry: all a second process needs (with the fd) to attach."""

    capacity: int
    n_float: int
    n_int: int

    @classmethod
    def of(cls, layout: RecordLayout, capacity: int) -> RingShape:
        float_slices, int_slices = layout.array_slices()
        n_float = max((s.stop for s in float_slices.values()), default=0)
        n_int = max((s.stop for s in int_slices.values()), default=0)
        return cls(capacity, n_float, n_int)

    def _sizes(self) -> list[tuple[str, int, int]]:
        """(name, element count, item size) of every region, in order."""
        cap = self.capacity
        return [
            ("header", _HEADER_WORDS, 8),
            ("floats", cap * self.n_float, 8),
            ("ints", cap * self.n_int, 8),
            ("scalars", cap * _N_SCALARS, 8),
            ("lost", cap * 4, 8),
            ("strings", MAX_STRINGS * STRING_BYTES, 1),
            ("file_indices", MAX_FILES, 8),
            ("last_error", ERROR_BYTES, 1),
            ("events", EVENT_BYTES, 1),
        ]

    @property
    def nbytes(self) -> int:
        return sum(n * size for _, n, size in self._sizes())


@dataclass(slots=True)
class Batch:
    """Cycles and events taken by the consumer, in the writer's format."""

    floats: npt.NDArray[np.float64]
    ints: npt.NDArray[np.int64]
    metas: list[tuple[Any, ...]]
    events: list[Event]
    event_ends: list[int]  # the byte position after each event, for release


class RecordRing:
    """One mapping of the block. ``create`` makes a new one; ``attach`` maps one by its fd."""

    def __init__(self, shape: RingShape, fd: int, buffer: mmap.mmap) -> None:
        self.shape = shape
        self.fd = fd
        self._map = buffer
        views: dict[str, Any] = {}
        offset = 0
        for name, count, size in shape._sizes():
            dtype: type[np.generic] = np.int64 if size == 8 else np.uint8
            if name == "floats":
                dtype = np.float64
            views[name] = np.frombuffer(buffer, dtype=dtype, count=count, offset=offset)
            offset += count * size
        cap = shape.capacity
        self.header: npt.NDArray[np.int64] = views["header"]
        self.floats = views["floats"].reshape(cap, shape.n_float)
        self.ints = views["ints"].reshape(cap, shape.n_int)
        self.scalars = views["scalars"].reshape(cap, _N_SCALARS)
        self.lost = views["lost"].reshape(cap, 4)
        self._strings = views["strings"].reshape(MAX_STRINGS, STRING_BYTES)
        self._file_indices: npt.NDArray[np.int64] = views["file_indices"]
        self._last_error: npt.NDArray[np.uint8] = views["last_error"]
        self._events: npt.NDArray[np.uint8] = views["events"]
        self._codes: dict[str, int] = {}  # producer side: string -> index
        self._names: list[str] = []  # consumer side: index -> string

    @classmethod
    def create(cls, layout: RecordLayout, capacity: int) -> RecordRing:
        """A new, zeroed block; every page written now, so none faults in the loop later."""
        shape = RingShape.of(layout, capacity)
        fd = os.memfd_create("irb6-record-ring", os.MFD_CLOEXEC)
        try:
            os.ftruncate(fd, shape.nbytes)
            buffer = mmap.mmap(fd, shape.nbytes)
        except OSError:
            os.close(fd)
            raise
        ring = cls(shape, fd, buffer)
        for region in (ring.floats, ring.ints, ring.scalars, ring.lost, ring._events):
            region.fill(0)
        return ring

    @classmethod
    def attach(cls, shape: RingShape, fd: int) -> RecordRing:
        """Map a block another process created (``fd`` is this process's copy; it is kept)."""
        if os.fstat(fd).st_size < shape.nbytes:
            raise ValueError(f"record ring: the block holds {os.fstat(fd).st_size} bytes, "
                             f"its shape needs {shape.nbytes}")  # fmt: skip
        return cls(shape, fd, mmap.mmap(fd, shape.nbytes))

    def close(self) -> None:
        """Unmap and close this side's fd (the block lives while any side holds it)."""
        with contextlib.suppress(BufferError):  # views still alive: the GC unmaps it later
            self._map.close()
        with contextlib.suppress(OSError):
            os.close(self.fd)

    # -- producer (the loop) ---------------------------------------------------------------------

    def free_slots(self) -> int:
        h = self.header
        return self.shape.capacity - int(h[HEAD] - h[RELEASED])

    def put(self, rec: CycleRecord, scalars: tuple[Any, ...], lost: Sequence[int]) -> None:
        """Copy one cycle into the next slot and publish it. The caller checked ``free_slots``.

        Raises ValueError for a record of another layout (nothing published)."""
        head = int(self.header[HEAD])
        slot = head % self.shape.capacity
        self.floats[slot] = rec.floats
        self.ints[slot] = rec.ints
        row = list(scalars)
        for i in _STRING_FIELDS:
            row[i] = self._code(row[i])
        self.scalars[slot] = row
        self.lost[slot] = lost
        self.header[HEAD] = head + 1  # after the slot: the consumer never sees half a cycle

    def _code(self, text: str) -> int:
        code = self._codes.get(text)
        if code is not None:
            return code
        count = int(self.header[N_STRINGS])
        raw = text.encode()[:STRING_BYTES]
        if count >= MAX_STRINGS:
            return -1  # the consumer shows "?"; states and phases are far fewer
        self._strings[count, :] = 0
        self._strings[count, : len(raw)] = np.frombuffer(raw, dtype=np.uint8)
        self.header[N_STRINGS] = count + 1
        self._codes[text] = count
        return count

    def put_event(self, event: Event) -> bool:
        """Queue one event; False (counted) when it is too long or the ring is full."""
        payload = json.dumps(event, separators=(",", ":")).encode()
        size = _LEN.size + len(payload)
        h = self.header
        head = int(h[EV_HEAD])
        if len(payload) > MAX_EVENT_BYTES or head + size - int(h[EV_RELEASED]) > EVENT_BYTES:
            h[EV_DROPPED] += 1
            return False
        self._write_bytes(head, _LEN.pack(len(payload)) + payload)
        h[EV_HEAD] = head + size
        return True

    def _write_bytes(self, position: int, data: bytes) -> None:
        start = position % EVENT_BYTES
        first = min(len(data), EVENT_BYTES - start)
        src = np.frombuffer(data, dtype=np.uint8)
        self._events[start : start + first] = src[:first]
        if first < len(data):
            self._events[: len(data) - first] = src[first:]

    # -- consumer (the writer) -------------------------------------------------------------------

    def take(self, taken: int, ev_taken: int) -> Batch:
        """Everything published after the cursors ``taken`` (cycles) and ``ev_taken`` (bytes)."""
        head = int(self.header[HEAD])
        ev_head = int(self.header[EV_HEAD])
        index = np.arange(taken, head) % self.shape.capacity
        floats = self.floats[index]
        ints = self.ints[index]
        scalars = self.scalars[index].tolist()
        lost = self.lost[index].tolist()
        metas = [self._meta(s, lost_row) for s, lost_row in zip(scalars, lost, strict=True)]
        events, ends = self._take_events(ev_taken, ev_head)
        return Batch(floats, ints, metas, events, ends)

    def _meta(self, values: list[int], lost: list[int]) -> tuple[Any, ...]:
        row: list[Any] = list(values)
        for i in _STRING_FIELDS:
            row[i] = self._name(row[i])
        for i in _BOOL_FIELDS:
            row[i] = bool(row[i])
        if lost[0]:
            return (tuple(row), lost[0], lost[1], lost[2], lost[3])
        return (tuple(row), 0)

    def _name(self, code: int) -> str:
        while len(self._names) < int(self.header[N_STRINGS]):
            raw = bytes(self._strings[len(self._names)])
            self._names.append(raw.rstrip(b"\0").decode(errors="replace"))
        return self._names[code] if 0 <= code < len(self._names) else "?"

    def _take_events(self, position: int, end: int) -> tuple[list[Event], list[int]]:
        events: list[Event] = []
        ends: list[int] = []
        while position < end:
            (size,) = _LEN.unpack(self._read_bytes(position, _LEN.size))
            payload = self._read_bytes(position + _LEN.size, size)
            position += _LEN.size + size
            when, level, message, name, file, line = json.loads(payload)
            events.append((int(when), int(level), str(message), str(name), str(file), int(line)))
            ends.append(position)
        return events, ends

    def _read_bytes(self, position: int, size: int) -> bytes:
        start = position % EVENT_BYTES
        first = min(size, EVENT_BYTES - start)
        data = self._events[start : start + first].tobytes()
        if first < size:
            data += self._events[: size - first].tobytes()
        return data

    def release(self, cycles: int, event_bytes: int) -> None:
        """Free the slots and event bytes before these positions (durable or counted lost)."""
        self.header[RELEASED] = cycles
        self.header[EV_RELEASED] = event_bytes

    # -- the writer's status (consumer writes, producer reads) -----------------------------------

    def publish_file(self, index: int) -> None:
        """A file was opened (consumer)."""
        count = int(self.header[W_N_FILES])
        if count < MAX_FILES:
            self._file_indices[count] = index
            self.header[W_N_FILES] = count + 1

    def publish_error(self, message: str | None) -> None:
        """The writer's last error (consumer); written before the error count that announces it."""
        raw = (message or "").encode()[:ERROR_BYTES]
        self._last_error[:] = 0
        self._last_error[: len(raw)] = np.frombuffer(raw, dtype=np.uint8)

    def file_indices(self) -> list[int]:
        return [int(i) for i in self._file_indices[: int(self.header[W_N_FILES])]]

    def last_error(self) -> str | None:
        raw = self._last_error.tobytes().rstrip(b"\0")
        return raw.decode(errors="replace") if raw else None
