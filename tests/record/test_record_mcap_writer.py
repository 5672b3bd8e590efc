"""The recorder's own MCAP writer: what the mcap library's seeking reader expects of a file."""

from __future__ import annotations

import io

import numpy as np
import pytest
import zstandard
from mcap.reader import make_reader

from irb6_hil.record.mcap_writer import ChunkedWriter, chunk_compressor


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
