"""A chunked MCAP writer with a zstd level of our choice, built from the mcap library's records.

The mcap package's ``Writer`` compresses chunks at zstd's default level 3 and has no option for
it; at level 15 the recorder's chunks come out about a quarter smaller for about 0.3 ms of
writer-thread CPU per cycle (benchmarks/results_record.md). This writer does what the recorder
needs and no more: schemas and channels once at the top of the data section, metadata and
attachments, messages in chunks that the caller closes (``flush``), and a summary with schemas,
channels, statistics, chunk, metadata and attachment indexes and summary offsets (no message
indexes: see ``record.mcap_file``). Chunks carry the CRC of their records. Record layouts are the
mcap library's (``mcap.records``); messages are packed here, the only per-cycle path.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from collections.abc import Iterable, Iterator
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish time
_MESSAGE_FIELDS_BYTES = _MESSAGE.size - 9  # record length counts these, not opcode and length
# A file's chunk indexes wait for its summary, one per flush (7200 an hour): packed they take 48
# bytes each instead of a ChunkIndex object's ~430 (benchmarks/memprobe.py, the soak's RSS).
_CHUNK_INDEX = struct.Struct("<6Q")  # start, end time; offset, length; compressed, uncompressed
# The summary's Chunk Index record as the spec lays it out, for chunks without message indexes:
# opcode, record length (68), start and end time, chunk offset and length, message index offsets
# (an empty map: its byte length 0), message index length (0), compression ("zstd" with its
# length), compressed and uncompressed size. Packed from _CHUNK_INDEX without building objects.
_CHUNK_INDEX_RECORD = struct.Struct("<BQ4QIQI4s2Q")
_CHUNK_INDEX_RECORD_LENGTH = _CHUNK_INDEX_RECORD.size - 9  # the opcode and length not counted
_CHUNK_INDEXES_PER_WRITE = 1024  # records packed and written at a time: about 79 kB


# zstd picks its tables from each input's length, and re-makes its workspace (about 3 MB at level
# 15) whenever a chunk needs a little more than any chunk before. In the soak every such step
# freed the old workspace inside the writer thread's malloc arena and put the new one above it,
# which left about 2 MB more resident each time (benchmarks/results_soak.md, Notes). Parameters
# fixed for a 128 kB input, what 0.5 s of cycles make, give the same bytes for those chunks
# (smaller ones for 1 s chunks) and a workspace of one size, allocated once by a warm-up.
CHUNK_PARAMS_INPUT_BYTES = 128 * 1024
_WARM_UP_INPUT = bytes(range(256)) * (CHUNK_PARAMS_INPUT_BYTES // 256 + 64)


def message_header(
    channel_id: int, sequence: int, log_time: int, publish_time: int, data_bytes: int
) -> bytes:
    """The MCAP Message record's bytes before its data."""
    return _MESSAGE.pack(
        Opcode.MESSAGE, _MESSAGE_FIELDS_BYTES + data_bytes, channel_id, sequence, log_time,
        publish_time,
    )  # fmt: skip


def chunk_compressor(zstd_level: int) -> zstandard.ZstdCompressor:
    """A zstd compressor for chunks whose workspace has its final size already: make one per
    writer thread and keep it for every file."""
    params = zstandard.ZstdCompressionParameters.from_level(
        zstd_level, source_size=CHUNK_PARAMS_INPUT_BYTES
    )
    compressor = zstandard.ZstdCompressor(compression_params=params)
    compressor.compress(_WARM_UP_INPUT)
    return compressor


class ChunkedWriter:
    """Writes one MCAP file to ``stream``; every method may raise OSError from the stream."""

    def __init__(self, stream: IO[bytes], compressor: zstandard.ZstdCompressor) -> None:
        self._stream = stream
        self._compressor = compressor
        self._position = 0  # bytes written: record offsets, without relying on tell()
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes = bytearray()  # _CHUNK_INDEX entries
        self._metadata_indexes: list[MetadataIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._counts: defaultdict[int, int] = defaultdict(int)
        self._chunk = bytearray()
        self._chunk_start = self._chunk_end = 0
        self._first_time: int | None = None
        self._last_time = 0
        self._stats = {"messages": 0, "chunks": 0, "metadata": 0, "attachments": 0}

    def _write(self, data: bytes | bytearray) -> None:
        self._stream.write(data)
        self._position += len(data)

    def _record(self, record: McapRecord) -> int:
        """Write one record at the top level; returns its length."""
        builder = RecordBuilder()
        record.write(builder)
        data: bytes = builder.end()  # type: ignore[no-untyped-call]
        self._write(data)
        return len(data)

    def start(self, library: str) -> None:
        """Magic and header."""
        self._write(MAGIC)
        self._record(Header(profile="", library=library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A schema record now; returns its id."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._record(schema)
        return schema.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        """A channel record now; returns its id."""
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            metadata=metadata,
            schema_id=schema_id,
        )
        self._channels.append(channel)
        self._record(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record, indexed in the summary."""
        offset = self._position
        length = self._record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))
        self._stats["metadata"] += 1

    def add_attachment(
        self, *, create_time: int, log_time: int, name: str, media_type: str, data: bytes
    ) -> None:
        """An attachment record, indexed in the summary."""
        offset = self._position
        length = self._record(
            Attachment(
                create_time=create_time,
                log_time=log_time,
                name=name,
                media_type=media_type,
                data=data,
            )
        )
        self._attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=length,
                create_time=create_time,
                log_time=log_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )
        self._stats["attachments"] += 1

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int
    ) -> None:
        """Append a message to the open chunk (nothing reaches the stream before ``flush``)."""
        if not self._chunk:
            self._chunk_start = log_time
            self._chunk_end = log_time
        self._chunk_start = min(self._chunk_start, log_time)
        self._chunk_end = max(self._chunk_end, log_time)
        self._chunk += message_header(channel_id, sequence, log_time, publish_time, len(data))
        self._chunk += data
        self._counts[channel_id] += 1
        self._stats["messages"] += 1
        if self._first_time is None:
            self._first_time = log_time
        self._first_time = min(self._first_time, log_time)
        self._last_time = max(self._last_time, log_time)

    def flush(self) -> None:
        """Compress and write the open chunk (if it has messages), then flush the stream."""
        if self._chunk:
            records = bytes(self._chunk)
            self._chunk = bytearray()
            compressed = self._compressor.compress(records)
            chunk = Chunk(
                compression="zstd",
                data=compressed,
                message_start_time=self._chunk_start,
                message_end_time=self._chunk_end,
                uncompressed_crc=zlib.crc32(records),
                uncompressed_size=len(records),
            )
            offset = self._position
            length = self._record(chunk)
            self._chunk_indexes += _CHUNK_INDEX.pack(
                self._chunk_start, self._chunk_end, offset, length, len(compressed), len(records)
            )
            self._stats["chunks"] += 1
        self._stream.flush()

    def finish(self) -> None:
        """The open chunk, the data end, the summary and the footer.

        The summary is written group by group and the chunk indexes a slice at a time, with the
        summary CRC kept running. An hour's file has 7200 chunk indexes; building them all as
        record objects plus one summary buffer peaked at 2.8 MB of Python memory on the writer
        thread at every rotation (0.36 MB this way), and the soak's RSS rose by 0.75 MB at a
        rotation.
        """
        self.flush()
        self._record(DataEnd(data_section_crc=0))
        summary_start = self._position
        crc = 0

        def emit(data: bytes) -> None:
            nonlocal crc
            crc = zlib.crc32(data, crc)
            self._write(data)

        groups: list[tuple[int, Iterable[bytes]]] = [
            (Opcode.SCHEMA, [_encoded(self._schemas)]),
            (Opcode.CHANNEL, [_encoded(self._channels)]),
            (Opcode.STATISTICS, [_encoded([self._statistics()])]),
            (Opcode.CHUNK_INDEX, self._chunk_index_blocks()),
            (Opcode.ATTACHMENT_INDEX, [_encoded(self._attachment_indexes)]),
            (Opcode.METADATA_INDEX, [_encoded(self._metadata_indexes)]),
        ]
        offsets: list[McapRecord] = []
        for opcode, blocks in groups:
            group_start = self._position
            for block in blocks:
                emit(block)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=group_start,
                    group_length=self._position - group_start,
                )
            )
        summary_offset_start = self._position
        emit(_encoded(offsets))
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start)
        self._record(
            Footer(
                summary_start=summary_start,
                summary_offset_start=summary_offset_start,
                summary_crc=zlib.crc32(footer_head, crc),
            )
        )
        self._write(MAGIC)
        self._stream.flush()

    def _chunk_index_blocks(self) -> Iterator[bytes]:
        """The Chunk Index records, ``_CHUNK_INDEXES_PER_WRITE`` at a time."""
        step = _CHUNK_INDEXES_PER_WRITE * _CHUNK_INDEX.size
        head = (Opcode.CHUNK_INDEX, _CHUNK_INDEX_RECORD_LENGTH)
        for at in range(0, len(self._chunk_indexes), step):
            rows = _CHUNK_INDEX.iter_unpack(self._chunk_indexes[at : at + step])
            yield b"".join(
                _CHUNK_INDEX_RECORD.pack(
                    *head, start, end, offset, length, 0, 0, 4, b"zstd", *sizes
                )
                for start, end, offset, length, *sizes in rows
            )

    def _statistics(self) -> Statistics:
        return Statistics(
            attachment_count=self._stats["attachments"],
            channel_count=len(self._channels),
            channel_message_counts=dict(self._counts),
            chunk_count=self._stats["chunks"],
            message_count=self._stats["messages"],
            message_end_time=self._last_time,
            message_start_time=self._first_time or 0,
            metadata_count=self._stats["metadata"],
            schema_count=len(self._schemas),
        )


def _encoded(records: Iterable[McapRecord]) -> bytes:
    """Records as the mcap library writes them."""
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    data: bytes = builder.end()  # type: ignore[no-untyped-call]
    return data
