"""Recorder and loader benchmark: a one-hour synthetic log (432,000 cycles at 120 Hz).

Measures, and writes to benchmarks/results_record.md:

* the loop-thread cost of ``Recorder.record()`` (median, p99, max; wall and thread CPU time), once
  while the hour is generated as fast as the writer thread takes it, once paced at 120 Hz for 10 s;
* the writer thread's throughput and the log size per hour;
* the loader's throughput in cycles per second (best of three, and its CPU time).

``python -m benchmarks.bench_record [--hours H] [--keep DIR]``
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import subprocess
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import structlog
import zstandard
from mcap.reader import NonSeekingReader

from irb6_hil.analysis.loader import load_log
from irb6_hil.record import CYCLE_TOPICS, RecordConfig
from irb6_hil.record.mcap_scan import OP_CHUNK, FileScan, _chunk, _decompress, _records
from irb6_hil.record.synthetic import WrittenRun, write_run

RATE_HZ = 120.0
CYCLES_PER_HOUR = int(3600 * RATE_HZ)
RESULTS = Path(__file__).resolve().parent / "results_record.md"


def _us(values: np.ndarray) -> str:
    v = values / 1e3
    return f"{np.median(v):.1f} | {np.percentile(v, 99):.1f} | {np.max(v):.1f}"


def _machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return platform.processor()
    return "\n".join(out.splitlines()[:10])


def _write_hour(run_dir: Path, cycles: int) -> tuple[WrittenRun, float]:
    config = RecordConfig(directory=str(run_dir), per_run_directory=False, max_file_mb=4096.0)
    started = time.perf_counter()
    written = write_run(run_dir, cycles, config=config)
    return written, time.perf_counter() - started


def _size_breakdown(path: Path, cycles: int) -> tuple[list[str], dict[int, float]]:
    """Per channel: uncompressed and zstd bytes per message (each channel alone, 0.5 s chunks)
    over the first ``cycles``; and the size of the file's chunks at other zstd levels, relative
    to level 3."""
    per_topic: dict[str, list[bytes]] = {}
    with path.open("rb") as stream:
        for _schema, channel, message in NonSeekingReader(stream).iter_messages(
            log_time_order=False
        ):
            messages = per_topic.setdefault(channel.topic, [])
            if len(messages) < cycles:
                messages.append(message.data)
            elif all(len(v) >= cycles for v in per_topic.values()) and len(per_topic) > 9:
                break
    rows = []
    step = int(RATE_HZ / 2)
    for topic in CYCLE_TOPICS:
        messages = per_topic[topic]
        packed = sum(
            len(zstandard.compress(b"".join(messages[i : i + step])))
            for i in range(0, len(messages), step)
        )
        raw = sum(map(len, messages)) / len(messages)
        z = packed / len(messages)
        rows.append(f"| {topic} | {raw:.0f} | {z:.1f} | {z * CYCLES_PER_HOUR / 1e6:.1f} |")
    data = path.read_bytes()
    scan = FileScan(path)
    chunks = [_chunk(body) for op, body in _records(data, scan) if op == OP_CHUNK][:600]
    raw_chunks = [_decompress(c) for c in chunks]
    sizes = {}
    for level in (3, 9, 19):
        ctx = zstandard.ZstdCompressor(level=level)
        sizes[level] = sum(len(ctx.compress(c)) for c in raw_chunks)
    return rows, {level: size / sizes[3] for level, size in sizes.items()}


def _load(run_dir: Path, repeats: int = 3) -> tuple[float, float, int]:
    best_wall, best_cpu, cycles = float("inf"), float("inf"), 0
    for _ in range(repeats):
        cpu0, wall0 = time.process_time(), time.perf_counter()
        run = load_log(run_dir)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        cycles = run.cycles
        best_wall, best_cpu = min(best_wall, wall), min(best_cpu, cpu)
        del run
    return best_wall, best_cpu, cycles


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the results file."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--hours", type=float, default=1.0, help="log length (default 1 h)")
    parser.add_argument("--keep", type=Path, help="write the log here and keep it")
    args = parser.parse_args(argv)
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    cycles = int(args.hours * CYCLES_PER_HOUR)
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        hour_dir, paced_dir = base / "hour", base / "paced"
        hour_dir.mkdir(parents=True, exist_ok=True)
        paced_dir.mkdir(parents=True, exist_ok=True)
        written, write_s = _write_hour(hour_dir, cycles)
        size = sum(p.stat().st_size for p in written.files)
        paced = write_run(paced_dir, int(10 * RATE_HZ), pace=True)
        load_wall, load_cpu, loaded = _load(hour_dir)
        breakdown, levels = _size_breakdown(written.files[0], int(300 * RATE_HZ))
    per_hour_mb = size / 1e6 * CYCLES_PER_HOUR / cycles
    rows = [
        ("record() while generating flat out, wall", _us(written.record_ns)),
        ("record() while generating flat out, thread CPU", _us(written.record_cpu_ns)),
        ("record() paced at 120 Hz for 10 s, wall", _us(paced.record_ns)),
        ("record() paced at 120 Hz for 10 s, thread CPU", _us(paced.record_cpu_ns)),
    ]
    load_avg = " ".join(f"{x:.2f}" for x in os.getloadavg())
    text = (
        f"""# bench_record results

Date: {datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")}. Python {platform.python_version()},
numpy {np.__version__}. Produced by `python -m benchmarks.bench_record`.
Synthetic signals from `irb6_hil.record.synthetic` (a repeated 10 s contact task with the sensor
model's 0.1 N noise and FS/16384 quantisation), written through the real `Recorder`
(zstd chunks closed every 0.5 s of log time, fsync on), {cycles} cycles = {cycles / RATE_HZ:.0f} s.

| measurement | result | target |
|---|---:|---:|
| loader throughput, best of 3 (wall) | {loaded / load_wall:,.0f} cycles/s | >= 200,000 |
| loader CPU time per cycle (all threads) | {load_cpu / loaded * 1e6:.2f} us | |
| log size per hour | {per_hour_mb:.1f} MB | <= 40 |
| writer thread, whole pipeline | {write_s / cycles * 1e6:.0f} us/cycle | |
| cycles written / lost | {written.stats["cycles_written"]} / {written.stats["cycles_lost"]} | |

Loop-thread cost of `Recorder.record()`:

| case | median (us) | p99 (us) | max (us) |
|---|---:|---:|---:|
"""
        + "\n".join(f"| {name} | {cells} |" for name, cells in rows)
        + f"""

Target for the median: <= 30 us. Flat out, the producer thread competes with the writer
thread for the GIL, so p99/max there include GIL hand-overs; paced at 120 Hz the loop thread
sleeps while the writer works, as in the daemon. Max values include interference from other
processes on this shared machine (load average at the end: {load_avg}). GC stays enabled here
(the daemon is meant to freeze and disable it), so CPU-time outliers include collections.

## Where the bytes go

Each channel's messages of the first 300 s compressed alone in 0.5 s chunks (an underestimate of
the file, which interleaves the channels):

| channel | uncompressed B/msg | zstd B/msg | MB/h |
|---|---:|---:|---:|
"""
        + "\n".join(breakdown)
        + f"""

The file's first 600 chunks recompressed at zstd level 9 would make {per_hour_mb * levels[9]:.1f}
MB/h, at level 19 {per_hour_mb * levels[19]:.1f} MB/h (the mcap writer always uses level 3).

The cost is entropy, not layout: about 100 numbers per cycle, half of them carrying sensor noise
(it propagates through e, q, xR, xC, the commands and the motor states). zstd spends about 0.45
byte per noisy decimal digit, and the digits kept are the physical resolutions listed in
`record/signals.py` (1 mN, 1 um, 0.1 mrad, ...). 40 MB/h needs fewer or coarser noisy fields,
or a binary delta encoding instead of JSON.

Machine (`lscpu | head`):

```
{_machine()}
```
"""
    )
    RESULTS.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
