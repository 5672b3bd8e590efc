"""Where a log's bytes go, field by field: the measurements behind issue 5's size target.

Writes a daemon-path log (``bench_record.daemon_path_log``: config/sim.yaml, sim-daq, stepped
offline, the paper task back to back), then re-packs its messages the way the recorder does (the
MCAP message header of every message, chunks of 0.5 s of cycles, the recorder's chunk
compressor) with one thing changed at a time, and prints how many compressed bytes per cycle each
change saves:

* every MCAP message header left out (what the per-message header costs in all);
* one field's characters blanked in every regular message (what the field costs), and only its
  last digit set to 0 (what one decimal of resolution costs);
* merged topics, a 16-bit command digest, no cycle field (the MCAP sequence has the cycle
  index), 1 s chunks.

The costs overlap (zstd finds matches across fields), so they do not add up exactly.
``python -m benchmarks.log_size_costs [--seconds S]``; not part of ``make bench`` (a few minutes).
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import structlog
from mcap.reader import make_reader

from benchmarks.bench_record import RATE_HZ, daemon_path_log
from irb6_hil.record import CYCLE_TOPICS, RecordConfig
from irb6_hil.record.codec import ChannelLayout, FieldLayout
from irb6_hil.record.mcap_writer import chunk_compressor, message_header
from irb6_hil.record.signals import (
    CHANNEL_LAYOUT_KEY,
    COMMAND,
    CONTROLLER,
    JOINTS,
    MOTORS,
    SETPOINT,
)

CHUNK_CYCLES = round(RecordConfig().flush_interval_s * RATE_HZ)  # 60: the recorder's chunks
CHUNK_RECORD_BYTES = 80  # a chunk's record, its index in the summary: about this, per chunk


@dataclass(frozen=True)
class Message:
    """One per-cycle message as the recorder wrote it."""

    topic: str
    channel_id: int
    cycle: int
    log_time: int
    data: bytes


Cycle = list[Message]  # one cycle's messages, in CYCLE_TOPICS order
Variant = Callable[[Cycle], Cycle]


def read_cycles(run_dir: Path) -> tuple[list[Cycle], dict[str, ChannelLayout]]:
    """The per-cycle messages grouped by cycle, and every channel's fixed-width layout."""
    by_cycle: dict[int, dict[str, Message]] = {}
    layouts: dict[str, ChannelLayout] = {}
    for path in sorted(run_dir.glob("*.mcap")):
        with path.open("rb") as stream:
            for _schema, channel, m in make_reader(stream).iter_messages(log_time_order=False):
                if channel.topic not in CYCLE_TOPICS:
                    continue
                layouts[channel.topic] = ChannelLayout.from_json(
                    channel.metadata[CHANNEL_LAYOUT_KEY]
                )
                message = Message(channel.topic, channel.id, m.sequence, m.log_time, m.data)
                by_cycle.setdefault(m.sequence, {})[channel.topic] = message
    cycles = [[c[t] for t in CYCLE_TOPICS] for _, c in sorted(by_cycle.items())]
    return cycles, layouts


def packed_bytes_per_cycle(
    cycles: Sequence[Cycle], variant: Variant, *, headers: bool = True, chunk: int = CHUNK_CYCLES
) -> float:
    """Compressed bytes per cycle of ``cycles`` re-packed through ``variant``."""
    compressor = chunk_compressor(RecordConfig().zstd_level)
    total = 0
    for start in range(0, len(cycles), chunk):
        records = bytearray()
        for cycle in cycles[start : start + chunk]:
            for m in variant(cycle):
                if headers:
                    # the recorder writes the log time as the publish time
                    records += message_header(
                        m.channel_id, m.cycle, m.log_time, m.log_time, len(m.data)
                    )
                records += m.data
        total += len(compressor.compress(bytes(records))) + CHUNK_RECORD_BYTES
    return total / len(cycles)


def unchanged(cycle: Cycle) -> Cycle:
    return cycle


def field_edit(topic: str, layout: ChannelLayout, field: FieldLayout, last_digit: bool) -> Variant:
    """Blank a field's values (or only their last digit) in the regular messages of ``topic``."""

    def edit(cycle: Cycle) -> Cycle:
        out = []
        for m in cycle:
            if m.topic == topic and len(m.data) == layout.length:
                data = bytearray(m.data)
                for j in range(field.count):
                    start = field.offset + j * field.stride
                    if last_digit:
                        data[start + field.slot - 1] = ord("0")
                    else:
                        data[start : start + field.slot] = b" " * (field.slot - 1) + b"0"
                out.append(replace(m, data=bytes(data)))
            else:
                out.append(m)
        return out

    return edit


def _join(a: Message, b: Message) -> Message:
    return replace(a, data=a.data[:-1] + b"," + b.data[1:])


def merged_topics(cycle: Cycle) -> Cycle:
    """Seven topics: joints into /irb6/motors ("motor and joint state"), setpoint into
    /irb6/controller."""
    by_topic = {m.topic: m for m in cycle}
    out = []
    for m in cycle:
        if m.topic in (JOINTS, SETPOINT):
            continue
        if m.topic == MOTORS:
            out.append(_join(m, by_topic[JOINTS]))
        elif m.topic == CONTROLLER:
            out.append(_join(m, by_topic[SETPOINT]))
        else:
            out.append(m)
    return out


def one_topic(cycle: Cycle) -> Cycle:
    """Every channel's object under one key of a single message."""
    body = b",".join(b'"%d":' % i + m.data for i, m in enumerate(cycle))
    return [replace(cycle[0], data=b"{" + body + b"}")]


_DIGEST = re.compile(rb'"digest":( *)(\d+)')
_CYCLE_FIELD = re.compile(rb'"cycle": *\d+,')


def digest_16_bits(cycle: Cycle) -> Cycle:
    """The command digest cut to its low 16 bits (same field width)."""

    def cut(match: re.Match[bytes]) -> bytes:
        width = len(match.group(1)) + len(match.group(2))
        return b'"digest":' + str(int(match.group(2)) & 0xFFFF).rjust(width).encode()

    return [replace(m, data=_DIGEST.sub(cut, m.data)) if m.topic == COMMAND else m for m in cycle]


def no_cycle_field(cycle: Cycle) -> Cycle:
    """/irb6/timing without its cycle field (the message sequence carries the cycle index)."""
    return [replace(m, data=_CYCLE_FIELD.sub(b"", m.data)) for m in cycle]


def report(cycles: Sequence[Cycle], layouts: dict[str, ChannelLayout]) -> str:
    """The markdown tables."""
    base = packed_bytes_per_cycle(cycles, unchanged)

    def saved(variant: Variant, *, headers: bool = True, chunk: int = CHUNK_CYCLES) -> float:
        return base - packed_bytes_per_cycle(cycles, variant, headers=headers, chunk=chunk)

    mb_h = RATE_HZ * 3600 / 1e6
    lines = [
        f"{len(cycles)} cycles; as written: {base:.1f} B/cycle = {base * mb_h:.1f} MB/h",
        "",
        "| change | B/cycle saved |",
        "|---|---:|",
        f"| every MCAP message header left out | {saved(unchanged, headers=False):.1f} |",
        f"| 7 topics: joints into motors, setpoint into controller | {saved(merged_topics):.1f} |",
        f"| one topic for all per-cycle channels | {saved(one_topic):.1f} |",
        f"| command digest 16 instead of 32 bits | {saved(digest_16_bits):.1f} |",
        f"| no cycle field on /irb6/timing | {saved(no_cycle_field):.1f} |",
        f"| 1 s chunks instead of 0.5 s | {saved(unchanged, chunk=2 * CHUNK_CYCLES):.1f} |",
        "",
        "| topic | field | values | B/cycle of the field | B/cycle of its last digit |",
        "|---|---|---:|---:|---:|",
    ]
    rows = []
    for topic in CYCLE_TOPICS:
        layout = layouts[topic]
        for field in layout.fields:
            whole = saved(field_edit(topic, layout, field, last_digit=False))
            digit = ""
            if field.kind == "f" and field.decimals > 0:
                digit = f"{saved(field_edit(topic, layout, field, last_digit=True)):.1f}"
            rows.append(
                (whole, f"| {topic} | {field.key} | {field.count} | {whole:.1f} | {digit} |")
            )
    lines += [row for _, row in sorted(rows, key=lambda r: -r[0])]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Write the log, print the tables."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.log_size_costs")
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of log")
    args = parser.parse_args(argv)
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.ERROR))
    with tempfile.TemporaryDirectory(prefix="irb6-size-") as tmp:
        cycles, layouts = read_cycles(daemon_path_log(Path(tmp), args.seconds))
    print(report(cycles, layouts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
