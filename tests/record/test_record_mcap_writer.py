"""The recorder's own MCAP writer: what the mcap library's seeking reader expects of a file."""

from __future__ import annotations

import io
import struct
import tracemalloc
import zlib

import numpy as np
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader

from irb6_hil.record.mcap_writer import MAGIC, ChunkedWriter, chunk_compressor


def _file(level: int, cycles: int = 600) -> bytes:
    stream = io.BytesIO()
    writer = ChunkedWriter(stream, chunk_compressor(level))
    writer.start("test")
    schema = writer.register_schema("s", "jsonschema", b'{"type":"object"}')
    a = writer.register_channel("/a", "json", schema, {"k": "v"})
    b = writer.register_channel("/b", "json", schema, {})
    writer.add_metadata("run", {"x": "1"})
    writer.add_attachment(create_time=1, log_time=2, name="c.yaml", media_type="text/yaml",
                          data=b"a: 1\n")  # fmt: skip
    for k in range(cycles):
        t = 1_000_000_000 + k * 8_333_333
        writer.add_message(a, t, b'{"v":%6d}' % (k * 7919 % 100000), t, k)
        writer.add_message(b, t, b'{"w":%6d}' % (k % 13), t, k)
        if k % 60 == 59:
            writer.flush()
    writer.finish()
    return stream.getvalue()


def test_summary_indexes_and_messages_read_back_with_crcs() -> None:
    """Statistics, chunk, metadata and attachment indexes are right and every message comes back
    in order through the summary, with the chunk CRCs validated."""
    reader = make_reader(io.BytesIO(_file(15)), validate_crcs=True)
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 1200
    assert summary.statistics.channel_message_counts == {1: 600, 2: 600}
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) == 10
    assert [m.name for m in reader.iter_metadata()] == ["run"]
    assert [a.name for a in reader.iter_attachments()] == ["c.yaml"]
    times = [m.log_time for _, c, m in reader.iter_messages(topics=["/a"])]
    assert len(times) == 600 and times == sorted(times)
    assert summary.channels[1].metadata == {"k": "v"}


@pytest.mark.parametrize("level", [3, 15])
def test_the_zstd_level_is_the_one_asked_for(level: int) -> None:
    """Level 15 gives a smaller file than level 3 from the same messages (both read back)."""
    size = len(_file(level))
    assert len(list(make_reader(io.BytesIO(_file(level))).iter_messages())) == 1200
    assert (size < len(_file(3))) == (level == 15)


def test_the_compressor_workspace_keeps_one_size_whatever_the_chunk_length() -> None:
    """The chunk compressor's workspace is allocated at its final size before the first chunk, so
    that no chunk longer than those before it makes zstd re-make it (the soak's memory steps).
    zstd's own level-based choice grows it with the longest input."""
    rng = np.random.default_rng(7)
    chunks = [
        rng.integers(32, 58, n, dtype=np.uint8).tobytes()
        for n in (44_000, 118_000, 119_000, 131_000, 300_000)
    ]
    fixed = chunk_compressor(15)
    before = fixed.memory_size()
    by_level = zstandard.ZstdCompressor(level=15)
    level_sizes = []
    for chunk in chunks:
        fixed.compress(chunk)
        by_level.compress(chunk)
        assert fixed.memory_size() == before
        level_sizes.append(by_level.memory_size())
    assert level_sizes == sorted(level_sizes) and level_sizes[-1] > level_sizes[0]


def test_chunk_indexes_are_the_mcap_librarys_records_and_the_summary_crc_holds() -> None:
    """The summary's Chunk Index records, packed without record objects in slices of 1024, are
    byte for byte what the mcap library writes; a file of 2100 chunks (three slices) reads back
    with every index, and the footer's summary CRC is the CRC of the summary as written."""
    data = _file(15, cycles=2100 * 60)
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    assert summary is not None
    indexes = summary.chunk_indexes
    assert len(indexes) == 2100
    starts = [i.message_start_time for i in indexes]
    assert starts == sorted(starts) and len(set(starts)) == 2100
    expected = RecordBuilder()
    for index in indexes:
        index.write(expected)  # the records as the mcap library encodes them
    packed = expected.end()  # type: ignore[no-untyped-call]
    assert packed in data
    footer = data[-len(MAGIC) - 29 : -len(MAGIC)]  # opcode, length, three u64 fields
    opcode, _length, summary_start, summary_offset_start, crc = struct.unpack("<BQQQI", footer)
    assert opcode == Opcode.FOOTER and summary_offset_start > summary_start
    summary_and_head = data[summary_start : len(data) - len(MAGIC) - 4]
    assert zlib.crc32(summary_and_head) == crc


class _Discard(io.RawIOBase):
    """A stream that takes every write and keeps nothing (the file's bytes are not measured)."""

    def writable(self) -> bool:
        return True

    def write(self, data: object) -> int:
        return len(memoryview(data))  # type: ignore[arg-type]


def test_finishing_an_hours_file_makes_no_large_transient() -> None:
    """The summary of a file with an hour's 7200 chunk indexes is written in slices: the peak of
    traced Python memory while finishing stays under 1 MB (one ChunkIndex object per chunk and a
    summary buffer, as before, peaked at 2.8 MB; the soak's RSS rose at each file rotation)."""
    writer = ChunkedWriter(_Discard(), chunk_compressor(3))
    writer.start("test")
    schema = writer.register_schema("s", "jsonschema", b'{"type":"object"}')
    channel = writer.register_channel("/a", "json", schema, {})
    for k in range(7200):
        writer.add_message(channel, k, b'{"v":1}', k, k)
        writer.flush()
    tracemalloc.start()
    try:
        writer.finish()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000, peak
