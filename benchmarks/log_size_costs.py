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
import json
import logging
import re
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import structlog
import zstandard
from mcap.reader import make_reader

from benchmarks.bench_record import RATE_HZ, daemon_path_log
from irb6_hil.drivers.config import SimSensorConfig
from irb6_hil.record import CYCLE_TOPICS, RecordConfig
from irb6_hil.record.codec import ChannelLayout, FieldLayout
from irb6_hil.record.mcap_writer import (
    CHUNK_PARAMS_INPUT_BYTES as PARAMS_BYTES,
)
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
    cycles: Sequence[Cycle],
    variant: Variant,
    *,
    headers: bool = True,
    chunk: int = CHUNK_CYCLES,
    grouped: bool = False,
    compressor: Callable[[int], zstandard.ZstdCompressor] | None = None,
) -> float:
    """Compressed bytes per cycle of ``cycles`` re-packed through ``variant``: ``grouped`` writes
    each chunk's messages channel by channel instead of cycle by cycle; ``compressor(size)``
    gives the compressor for a chunk of ``size`` bytes (default: the recorder's)."""
    recorders = chunk_compressor(RecordConfig().zstd_level)
    total = 0
    for start in range(0, len(cycles), chunk):
        messages = [m for cycle in cycles[start : start + chunk] for m in variant(cycle)]
        if grouped:
            messages.sort(key=lambda m: (m.channel_id, m.log_time))
        records = bytearray()
        for m in messages:
            if headers:
                # the recorder writes the log time as the publish time
                records += message_header(
                    m.channel_id, m.cycle, m.log_time, m.log_time, len(m.data)
                )
            records += m.data
        zstd = compressor(len(records)) if compressor is not None else recorders
        total += len(zstd.compress(bytes(records))) + CHUNK_RECORD_BYTES
    return total / len(cycles)


def zstd_for(
    level: int, fixed_size: int | None = None
) -> Callable[[int], zstandard.ZstdCompressor]:
    """Compressors at ``level`` with parameters for ``fixed_size`` bytes (the recorder's way) or,
    if None, for each chunk's own size."""

    def make(size: int) -> zstandard.ZstdCompressor:
        params = zstandard.ZstdCompressionParameters.from_level(
            level, source_size=fixed_size or size
        )
        return zstandard.ZstdCompressor(compression_params=params)

    return make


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


def _zigzag_varint(value: int) -> bytes:
    """Protobuf's signed varint: zigzag, then 7 bits a byte."""
    n = (value << 1) ^ (value >> 63)
    out = bytearray()
    while n > 0x7F:
        out.append(n & 0x7F | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def packed_varints(layouts: dict[str, ChannelLayout]) -> Variant:
    """An estimate of a binary encoding (protobuf-like): every field as a one-byte tag, a length,
    and its values at the same resolution as zigzag varints (strings as bytes)."""

    def encode(m: Message) -> Message:
        values = json.loads(m.data)
        out = bytearray()
        for i, field in enumerate(layouts[m.topic].fields):
            value = values[field.key]
            body = bytearray()
            for x in value if isinstance(value, list) else [value]:
                if isinstance(x, str):
                    body += x.encode()
                elif x is None:
                    body.append(0)
                else:
                    scaled = x * 10**field.decimals if field.kind == "f" else x
                    body += _zigzag_varint(round(scaled))
            out += bytes([(i + 1) << 3 | 2]) + _zigzag_varint(len(body)) + body
        return replace(m, data=bytes(out))

    return lambda cycle: [encode(m) for m in cycle]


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


def sequence_zero(cycle: Cycle) -> Cycle:
    """Every message header's sequence 0 (MCAP: optional) instead of the cycle index."""
    return [replace(m, cycle=0) for m in cycle]


def no_cycle_field(cycle: Cycle) -> Cycle:
    """/irb6/timing without its cycle field (the message sequence carries the cycle index)."""
    return [replace(m, data=_CYCLE_FIELD.sub(b"", m.data)) for m in cycle]


def report(cycles: Sequence[Cycle], layouts: dict[str, ChannelLayout]) -> str:
    """The markdown tables."""
    base = packed_bytes_per_cycle(cycles, unchanged)

    def saved(variant: Variant, **packing: Any) -> float:
        return base - packed_bytes_per_cycle(cycles, variant, **packing)

    mb_h = RATE_HZ * 3600 / 1e6
    binary = saved(packed_varints(layouts))
    long_chunks = saved(unchanged, chunk=round(30 * RATE_HZ), compressor=zstd_for(19))
    lines = [
        f"{len(cycles)} cycles; as written: {base:.1f} B/cycle = {base * mb_h:.1f} MB/h",
        "",
        "| change | B/cycle saved |",
        "|---|---:|",
        f"| every MCAP message header left out | {saved(unchanged, headers=False):.1f} |",
        f"| 7 topics: joints into motors, setpoint into controller | {saved(merged_topics):.1f} |",
        f"| one topic for all per-cycle channels | {saved(one_topic):.1f} |",
        f"| binary estimate: packed zigzag varints, same resolution | {binary:.1f} |",
        f"| command digest 16 instead of 32 bits | {saved(digest_16_bits):.1f} |",
        f"| no cycle field on /irb6/timing | {saved(no_cycle_field):.1f} |",
        f"| 1 s chunks instead of 0.5 s | {saved(unchanged, chunk=2 * CHUNK_CYCLES):.1f} |",
        f"| MCAP sequence 0 in every message | {saved(sequence_zero):.1f} |",
        f"| each chunk's messages channel by channel | {saved(unchanged, grouped=True):.1f} |",
        f"| zstd level 19 | {saved(unchanged, compressor=zstd_for(19, PARAMS_BYTES)):.1f} |",
        f"| zstd level 22 | {saved(unchanged, compressor=zstd_for(22, PARAMS_BYTES)):.1f} |",
        f"| 30 s chunks, zstd level 19 for their size | {long_chunks:.1f} |",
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
    lines += ["", "| levers together | B/cycle | MB/h |", "|---|---:|---:|"]
    for name, variant in combinations(layouts[CONTROLLER]).items():
        packed = packed_bytes_per_cycle(cycles, variant)
        lines.append(f"| {name} | {packed:.1f} | {packed * mb_h:.1f} |")
    return "\n".join(lines)


def chain(*variants: Variant) -> Variant:
    """The variants applied one after the other."""

    def run(cycle: Cycle) -> Cycle:
        for variant in variants:
            cycle = variant(cycle)
        return cycle

    return run


def combinations(controller: ChannelLayout) -> dict[str, Variant]:
    """The levers that keep every listed field, and what dropping e and e' adds to them."""
    no_e = chain(
        *(field_edit(CONTROLLER, controller, field, last_digit=False)
          for field in controller.fields if field.key in ("e", "e_dot"))
    )  # fmt: skip
    return {
        "7 topics, sequence 0": chain(merged_topics, sequence_zero),
        "7 topics, sequence 0, 16-bit digest": chain(merged_topics, sequence_zero, digest_16_bits),
        "7 topics, sequence 0, 16-bit digest, e and e' out": chain(
            no_e, merged_topics, sequence_zero, digest_16_bits
        ),
        "one topic, sequence 0": chain(one_topic, sequence_zero),
        "one topic, sequence 0, 16-bit digest, e and e' out": chain(
            no_e, digest_16_bits, one_topic, sequence_zero
        ),
    }


def noise_report(seconds: float, force_noise_n: Sequence[float]) -> str:
    """File size against the simulated sensor's noise (moment noise scaled alike): how much of
    the log is the noise of one sensor model."""
    default = SimSensorConfig()
    lines = [
        "| force noise (N rms) | file B/cycle | MB/h | fields alone B/cycle |",
        "|---:|---:|---:|---:|",
    ]
    for noise in force_noise_n:
        moment = default.moment_noise_std_nm * noise / default.force_noise_std_n
        overrides = (f"drivers.sim.force_noise_std_n={noise}",
                     f"drivers.sim.moment_noise_std_nm={moment}")  # fmt: skip
        with tempfile.TemporaryDirectory(prefix="irb6-size-") as tmp:
            run_dir = daemon_path_log(Path(tmp), seconds, overrides)
            size = sum(path.stat().st_size for path in run_dir.glob("*.mcap"))
            cycles, _ = read_cycles(run_dir)
        fields = packed_bytes_per_cycle(cycles, unchanged, headers=False)
        per_cycle = size / len(cycles)
        lines.append(
            f"| {noise:g} | {per_cycle:.1f} | {per_cycle * RATE_HZ * 3600 / 1e6:.1f} "
            f"| {fields:.1f} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Write the log, print the tables."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.log_size_costs")
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of log")
    parser.add_argument(
        "--noise", type=float, nargs="+", metavar="N",
        help="instead: one log per force-sensor noise (N rms), file size against noise",
    )  # fmt: skip
    args = parser.parse_args(argv)
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.ERROR))
    if args.noise:
        print(noise_report(args.seconds, args.noise))
        return 0
    with tempfile.TemporaryDirectory(prefix="irb6-size-") as tmp:
        cycles, layouts = read_cycles(daemon_path_log(Path(tmp), args.seconds))
    print(report(cycles, layouts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
