"""Sequential, truncation-tolerant reading of a recorder MCAP file into decoded columns.

The file is read front to back without the summary section, so a file from a killed daemon (no
summary, no footer, a half-written last chunk) loads up to its last complete chunk. Chunks are
decompressed in batches on a thread pool and their record streams concatenated. Because the recorder
writes each cycle's per-cycle messages in a fixed channel order and, when regular, with a fixed
length, a run of cycles is a 2-D byte array: the framer verifies every record header of a run with
numpy and decodes the columns in place (``record.decode``). Anything else (events, gaps, irregular
messages, schema and channel records) goes through a per-record path.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import Attachment, Channel, Metadata, Schema

from irb6_hil.errors import Irb6Error
from irb6_hil.record.codec import ChannelLayout
from irb6_hil.record.decode import ChannelStore
from irb6_hil.record.signals import CHANNEL_LAYOUT_KEY, CHANNEL_SLOT_KEY

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_ATTACHMENT, OP_METADATA, OP_DATA_END = 9, 12, 15
MAX_OPCODE = 15
BATCH_BYTES = 32 * 1024 * 1024  # uncompressed bytes framed at once
MESSAGE_HEADER = 31  # opcode 1, length 8, channel 2, sequence 4, log time 8, publish time 8
Columns = dict[str, npt.NDArray[Any]]


class LogFormatError(Irb6Error):
    """A file is not an MCAP log this project can read (bad magic, corrupt chunk, CRC mismatch)."""


@dataclass(slots=True)
class _CycleChannel:
    topic: str
    channel_id: int
    layout: ChannelLayout
    slot: int  # position among the cycle's messages


@dataclass
class FileScan:
    """What one file held, decoded."""

    path: Path
    columns: dict[str, Columns] = field(default_factory=dict)  # per-cycle topic -> arrays
    sparse: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)  # topic -> messages
    layouts: dict[str, ChannelLayout] = field(default_factory=dict)
    channel_metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = False  # the footer was reached
    truncated_at: int | None = None  # byte offset where an incomplete record began


class _Framer:
    """Frames and decodes concatenated chunk record streams of one file."""

    def __init__(self, scan: FileScan, expected_bytes: int) -> None:
        self.scan = scan
        self.expected_bytes = expected_bytes  # uncompressed chunk bytes of the file: sizes stores
        self.stores: dict[str, ChannelStore] = {}
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.cycle: list[_CycleChannel] = []
        self.block = 0
        self.header_cols: npt.NDArray[np.intp] = np.zeros(0, dtype=np.intp)
        self.header_vals: npt.NDArray[np.uint8] = np.zeros(0, dtype=np.uint8)
        self.static_cols: npt.NDArray[np.intp] = np.zeros(0, dtype=np.intp)
        self.static_vals: npt.NDArray[np.uint8] = np.zeros(0, dtype=np.uint8)
        self.headers: list[tuple[int, bytes]] = []
        self._offsets: list[int] = []
        self.pending: dict[str, list[tuple[int, bytes]]] = {}

    def add_channel(self, channel: Channel) -> None:
        self.channels[channel.id] = channel
        text = channel.metadata.get(CHANNEL_LAYOUT_KEY)
        if text is None:
            return
        try:
            layout = ChannelLayout.from_json(text)
            slot = int(channel.metadata.get(CHANNEL_SLOT_KEY, "-1"))
        except (ValueError, TypeError, IndexError) as err:
            raise LogFormatError(f"{self.scan.path}: channel {channel.topic}: bad layout") from err
        self.scan.layouts[channel.topic] = layout
        self.scan.channel_metadata[channel.topic] = dict(channel.metadata)
        if slot >= 0:
            self.cycle.append(_CycleChannel(channel.topic, channel.id, layout, slot))
            self.cycle.sort(key=lambda c: c.slot)
            self._pattern()

    def _pattern(self) -> None:
        """Byte positions (within one cycle block) every regular cycle shares, and their values."""
        cols: list[npt.NDArray[np.intp]] = []
        vals: list[npt.NDArray[np.uint8]] = []
        static_cols: list[npt.NDArray[np.intp]] = []
        static_vals: list[npt.NDArray[np.uint8]] = []
        self.headers = []
        offset = 0
        for c in self.cycle:
            header = bytes([OP_MESSAGE]) + (c.layout.length + 22).to_bytes(8, "little")
            header += c.channel_id.to_bytes(2, "little")
            self.headers.append((offset, header))
            static_pos, static_val = c.layout.static_bytes()
            cols.append(np.arange(offset, offset + 11))
            vals.append(np.frombuffer(header, dtype=np.uint8))
            static_cols.append(static_pos + offset + MESSAGE_HEADER)
            static_vals.append(static_val)
            offset += MESSAGE_HEADER + c.layout.length
        self._offsets = [h for h, _ in self.headers]
        self.block = offset
        self.header_cols = np.concatenate(cols).astype(np.intp)
        self.header_vals = np.concatenate(vals).astype(np.uint8)
        self.static_cols = np.concatenate(static_cols).astype(np.intp)
        self.static_vals = np.concatenate(static_vals).astype(np.uint8)

    def frame(self, buf: bytes | memoryview) -> None:
        """Decode one concatenated record stream (whole chunks)."""
        u = np.frombuffer(buf, dtype=np.uint8)
        pos, end = 0, len(buf)
        while pos < end:
            n = self._regular_run(u, buf, pos, end)
            if n:
                self._emit_rows(buf, pos, n)
                pos += n * self.block
                continue
            if pos + 9 > end:
                raise LogFormatError(f"{self.scan.path}: chunk records end mid-record")
            length = int.from_bytes(buf[pos + 1 : pos + 9], "little")
            self._record(buf[pos], buf[pos + 9 : pos + 9 + length])
            pos += 9 + length

    def _regular_run(
        self, u: npt.NDArray[np.uint8], buf: bytes | memoryview, pos: int, end: int
    ) -> int:
        if not self.block:
            return 0
        block = self.block
        available = (end - pos) // block
        if available == 0:
            return 0
        for offset, header in self.headers:
            if buf[pos + offset : pos + offset + 11] != header:
                return 0
        done, window = 0, 64
        while done < available:
            m = min(window, available - done)
            start = pos + done * block
            rows = u[start : start + m * block].reshape(m, block)
            # every record header of every row; keys and brackets of the window's first and last
            # row (all rows only when a sample fails: the writer never varies them otherwise)
            good = np.all(rows[:, self.header_cols] == self.header_vals, axis=1)
            sample = rows[[0, -1]][:, self.static_cols] == self.static_vals
            if not sample.all():
                good &= np.all(rows[:, self.static_cols] == self.static_vals, axis=1)
            if good.all():
                done += m
                window *= 2
                continue
            return done + int(np.argmin(good))
        return done

    def _store(self, topic: str) -> ChannelStore:
        store = self.stores.get(topic)
        if store is None:
            capacity = self.expected_bytes // max(self.block, 1) + 16
            store = self.stores[topic] = ChannelStore(self.scan.layouts[topic], capacity)
        return store

    def _emit_rows(self, buf: bytes | memoryview, pos: int, n: int) -> None:
        for c, offset in zip(self.cycle, self._offsets, strict=True):
            self._flush_pending(c.topic)
            stamp = np.ndarray(
                (n,), dtype="<i8", buffer=buf, offset=pos + offset + 15, strides=(self.block,)
            )  # the log time in each message header, read in place
            first = pos + offset + MESSAGE_HEADER
            self._store(c.topic).append_block(buf, first, n, self.block, stamp)

    def _record(self, opcode: int, body: bytes | memoryview) -> None:
        if opcode == OP_MESSAGE:
            channel_id = int.from_bytes(body[0:2], "little")
            log_time = int.from_bytes(body[6:14], "little")
            channel = self.channels.get(channel_id)
            if channel is None:
                raise LogFormatError(f"{self.scan.path}: message on unknown channel {channel_id}")
            data = bytes(body[22:])
            if channel.topic in self.scan.layouts:
                self.pending.setdefault(channel.topic, []).append((log_time, data))
            else:
                self.scan.sparse.setdefault(channel.topic, []).append((log_time, data))
        elif opcode == OP_SCHEMA:
            schema = Schema.read(ReadDataStream(io.BytesIO(body)))
            self.schemas[schema.id] = schema
        elif opcode == OP_CHANNEL:
            self.add_channel(Channel.read(ReadDataStream(io.BytesIO(body))))

    def _flush_pending(self, topic: str) -> None:
        messages = self.pending.pop(topic, None)
        if not messages:
            return
        stamps = np.array([t for t, _ in messages], dtype=np.int64)
        self._store(topic).append_json([m for _, m in messages], stamps)

    def finish(self) -> None:
        for topic in list(self.pending):
            self._flush_pending(topic)
        for topic, store in self.stores.items():
            self.scan.columns[topic] = store.columns()


def _records(data: bytes, scan: FileScan) -> Iterator[tuple[int, memoryview]]:
    """Top-level records; stops (and notes where) at an incomplete or invalid record."""
    view = memoryview(data)
    pos, end = len(MAGIC), len(data)
    while True:
        if pos + 9 > end:  # no footer: the writer did not finish this file
            scan.truncated_at = pos
            return
        opcode = data[pos]
        length = int.from_bytes(data[pos + 1 : pos + 9], "little")
        if opcode == 0 or opcode > MAX_OPCODE or pos + 9 + length > end:
            scan.truncated_at = pos
            return
        yield opcode, view[pos + 9 : pos + 9 + length]
        if opcode == OP_FOOTER:
            scan.complete = True
            return
        pos += 9 + length


def _chunk(body: memoryview) -> tuple[str, memoryview, int, int]:
    uncompressed_size = int.from_bytes(body[16:24], "little")
    crc = int.from_bytes(body[24:28], "little")
    name_len = int.from_bytes(body[28:32], "little")
    compression = bytes(body[32 : 32 + name_len]).decode()
    start = 32 + name_len
    records_len = int.from_bytes(body[start : start + 8], "little")
    return compression, body[start + 8 : start + 8 + records_len], uncompressed_size, crc


def _decompress(item: tuple[str, memoryview, int, int]) -> bytes:
    compression, payload, size, _crc = item
    if compression == "":
        return bytes(payload)
    if compression != "zstd":
        raise LogFormatError(f"unsupported chunk compression {compression!r}")
    data: bytes = zstandard.ZstdDecompressor().decompress(payload, max_output_size=size)
    return data


def _decompress_batch(batch: list[tuple[str, memoryview, int, int]], validate_crcs: bool) -> bytes:
    """The concatenated record streams of a batch of chunks (runs on a worker thread).

    ``multi_decompress_to_buffer`` decompresses all frames in one call without the GIL, so the
    main thread can frame the previous batch meanwhile.
    """
    dctx = zstandard.ZstdDecompressor()
    sizes = [item[2] for item in batch]
    try:
        if all(item[0] == "zstd" for item in batch) and hasattr(dctx, "multi_decompress_to_buffer"):
            collection = dctx.multi_decompress_to_buffer(
                [item[1] for item in batch],
                decompressed_sizes=struct.pack(f"<{len(sizes)}Q", *sizes),
                threads=1,
            )
            parts: list[Any] = [collection[i] for i in range(len(collection))]
        else:
            parts = [_decompress(item) for item in batch]
    except zstandard.ZstdError as err:
        raise LogFormatError(f"corrupt chunk: {err}") from err
    for item, part in zip(batch, parts, strict=True):
        if len(part) != item[2]:
            raise LogFormatError(f"chunk decompressed to {len(part)} bytes, expected {item[2]}")
        if validate_crcs and item[3] and zlib.crc32(part) != item[3]:
            raise LogFormatError("chunk CRC mismatch")
    return b"".join(parts)


def scan_file(path: Path, pool: ThreadPoolExecutor, validate_crcs: bool = False) -> FileScan:
    """Read one file (complete or truncated) into decoded columns."""
    try:
        data = path.read_bytes()
    except OSError as err:
        raise LogFormatError(f"{path}: cannot read: {err.strerror}") from err
    scan = FileScan(path)
    if len(data) < len(MAGIC) and MAGIC.startswith(data):  # killed before the header was out
        scan.truncated_at = 0
        return scan
    if data[: len(MAGIC)] != MAGIC:
        raise LogFormatError(f"{path}: not an MCAP file")
    expected = sum(_chunk(b)[2] for op, b in _records(data, FileScan(path)) if op == OP_CHUNK)
    framer = _Framer(scan, expected)
    in_flight: deque[Future[bytes]] = deque()
    batch: list[tuple[str, memoryview, int, int]] = []
    batch_bytes = 0

    def frame_done(keep: int) -> None:
        """Frame decompressed batches in order until at most ``keep`` are still in flight."""
        while len(in_flight) > keep:
            try:
                buffer = in_flight.popleft().result()
            except LogFormatError as err:
                raise LogFormatError(f"{path}: {err}") from err
            framer.frame(memoryview(buffer))

    def submit() -> None:
        nonlocal batch, batch_bytes
        if batch:
            in_flight.append(pool.submit(_decompress_batch, batch, validate_crcs))
            batch, batch_bytes = [], 0
        frame_done(keep=1)  # one batch decompresses while the previous one is framed

    data_ended = False
    for opcode, body in _records(data, scan):
        if opcode == OP_CHUNK and not data_ended:
            batch.append(_chunk(body))
            batch_bytes += batch[-1][2]
            if batch_bytes >= BATCH_BYTES:
                submit()
        elif opcode == OP_DATA_END:
            data_ended = True
        elif data_ended:
            continue  # the summary repeats what the data section held
        elif opcode in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
            submit()
            frame_done(keep=0)
            record = bytes([opcode]) + len(body).to_bytes(8, "little") + bytes(body)
            framer.frame(memoryview(record))
        elif opcode == OP_METADATA:
            scan.metadata.append(Metadata.read(ReadDataStream(io.BytesIO(body))))
        elif opcode == OP_ATTACHMENT:
            scan.attachments.append(Attachment.read(ReadDataStream(io.BytesIO(body))))
    submit()
    frame_done(keep=0)
    framer.finish()
    return scan
