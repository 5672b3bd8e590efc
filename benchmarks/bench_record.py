"""Recorder and loader benchmark: a one-hour synthetic log (432,000 cycles at 120 Hz).

Measures, and writes to benchmarks/results_record.md:

* the loop-thread cost of ``Recorder.record()`` (median, p99, max; wall and thread CPU time), once
  while the hour is generated as fast as the writer thread takes it, once paced at 120 Hz for 10 s;
* the writer thread's cost per cycle (the mcap library's Writer) and the log size per hour;
* the loader's throughput in cycles per second (best of three, and its CPU time), beside the plain
  reader path an analyst writes without the project: the mcap library's ``make_reader`` and
  ``json.loads`` of every message into numpy arrays per signal (timed on the first ten minutes).

``python -m benchmarks.bench_record [--hours H] [--keep DIR]``
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import subprocess
import tempfile
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import mcap
import numpy as np
import structlog
import zstandard
from mcap.reader import NonSeekingReader, make_reader
from tests.synthetic import WrittenRun, write_run

from benchmarks.notes import hand_notes
from irb6_hil.analysis.loader import load_log
from irb6_hil.composition import load_config
from irb6_hil.record import CYCLE_TOPICS, RecordConfig
from irb6_hil.runtime.cycle_factory import offline_cycle

RATE_HZ = 120.0
CYCLES_PER_HOUR = int(3600 * RATE_HZ)
RESULTS = Path(__file__).resolve().parent / "results_record.md"
CONFIG = Path(__file__).resolve().parents[1] / "config" / "sim.yaml"
DAEMON_S = 120.0  # simulated seconds of the daemon-path log
PLAIN_CYCLES = 72_000  # ten minutes: the plain reader path reads about 6k cycles/s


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


def daemon_path_log(run_dir: Path, seconds: float, overrides: Sequence[str] = ()) -> Path:
    """A log written by the daemon's data path (config/sim.yaml, sim-daq, stepped offline): the
    paper task back to back (slide shortened to 30 mm so that the tool stays in the workspace),
    with ``overrides`` (``--set`` strings) on top."""
    config = load_config(
        CONFIG,
        [f"record.directory={run_dir}", "task.slide_distance_m=0.03", *overrides],
    )
    cycle, stepper = offline_cycle(config)
    cycle.open()
    try:
        while stepper.index < seconds * RATE_HZ:
            if cycle.state == "IDLE":
                cycle.command("start", {})
            stepper.step()
        assert cycle.recorder is not None
        return cycle.recorder.run_dir
    finally:
        cycle.close()


def _per_channel(paths: list[Path], cycles: int) -> tuple[dict[str, tuple[float, float]], float]:
    """Per channel: uncompressed and zstd bytes per message (each channel alone, 0.5 s chunks)
    over the first ``cycles``; and the file bytes per cycle."""
    per_topic: dict[str, list[bytes]] = {}
    for path in paths:
        with path.open("rb") as stream:
            for _schema, channel, message in NonSeekingReader(stream).iter_messages(
                log_time_order=False
            ):
                messages = per_topic.setdefault(channel.topic, [])
                if len(messages) < cycles:
                    messages.append(message.data)
    out: dict[str, tuple[float, float]] = {}
    step = int(RATE_HZ / 2)
    for topic in CYCLE_TOPICS:
        messages = per_topic[topic]
        packed = sum(
            len(zstandard.compress(b"".join(messages[i : i + step])))
            for i in range(0, len(messages), step)
        )
        out[topic] = (sum(map(len, messages)) / len(messages), packed / len(messages))
    n = len(per_topic[CYCLE_TOPICS[-1]])
    return out, sum(p.stat().st_size for p in paths) / n


def _size_breakdown(path: Path, cycles: int, daemon_dir: Path) -> tuple[list[str], float]:
    """The per-channel table (synthetic and daemon log side by side); the daemon file's bytes
    per cycle."""
    synthetic, _ = _per_channel([path], cycles)
    daemon, daemon_file = _per_channel(sorted(daemon_dir.glob("*.mcap")), cycles)
    rows = [
        f"| {topic} | {synthetic[topic][0]:.0f} | {synthetic[topic][1]:.1f} | "
        f"{daemon[topic][0]:.0f} | {daemon[topic][1]:.1f} |"
        for topic in CYCLE_TOPICS
    ]
    return rows, daemon_file


def _plain(path: Path, cycles: int) -> tuple[float, int]:
    """The path without the project: ``make_reader`` (CRCs on), ``json.loads`` of each message,
    lists per signal turned into numpy arrays at the end. Wall seconds and cycles read."""
    started = time.perf_counter()
    values: dict[str, dict[str, list[object]]] = {}
    times: dict[str, list[int]] = {}
    read = 0
    with path.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        for _schema, channel, message in reader.iter_messages(topics=list(CYCLE_TOPICS)):
            decoded = json.loads(message.data)
            columns = values.setdefault(channel.topic, {})
            for key, value in decoded.items():
                columns.setdefault(key, []).append(value)
            times.setdefault(channel.topic, []).append(message.log_time)
            if channel.topic == CYCLE_TOPICS[-1]:
                read += 1
                if read >= cycles:
                    break
    arrays = {
        topic: {key: np.asarray(column) for key, column in columns.items() if key != "nonfinite"}
        for topic, columns in values.items()
    }
    assert all(len(times[t]) >= read for t in arrays)
    return time.perf_counter() - started, read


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
        plain_wall, plain_cycles = _plain(written.files[0], min(PLAIN_CYCLES, cycles))
        daemon_dir = daemon_path_log(base / "daemon", DAEMON_S)
        breakdown, daemon_per_cycle = _size_breakdown(
            written.files[0], int(DAEMON_S * RATE_HZ), daemon_dir
        )
    per_hour_mb = size / 1e6 * CYCLES_PER_HOUR / cycles
    rows = [
        ("record() while generating flat out, wall", _us(written.record_ns)),
        ("record() while generating flat out, thread CPU", _us(written.record_cpu_ns)),
        ("record() paced at 120 Hz for 10 s, wall", _us(paced.record_ns)),
        ("record() paced at 120 Hz for 10 s, thread CPU", _us(paced.record_cpu_ns)),
    ]
    load_avg = " ".join(f"{x:.2f}" for x in os.getloadavg())
    plain_rate = f"{plain_cycles / plain_wall:,.0f}"
    daemon_mb = daemon_per_cycle * CYCLES_PER_HOUR / 1e6
    writer_us = write_s / cycles * 1e6
    text = (
        f"""# bench_record results

Date: {datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")}. Python {platform.python_version()},
numpy {np.__version__}, mcap {mcap.__version__}, zstandard {zstandard.__version__}. Produced by
`python -m benchmarks.bench_record`. Synthetic signals from `tests/synthetic.py` (a repeated 10 s
contact task with the sensor model's 0.1 N noise and FS/32768 quantisation), written through the
real `Recorder` and the mcap library's `Writer` (zstd at the library's level 3, a chunk closed
every 0.5 s of log time with its message indexes, CRCs on, fsync on), {cycles} cycles =
{cycles / RATE_HZ:.0f} s.

| measurement | result | target |
|---|---:|---:|
| loader (`load_log`), best of 3 (wall) | {loaded / load_wall:,.0f} cycles/s | >= 50,000 |
| loader CPU time per cycle | {load_cpu / loaded * 1e6:.2f} us | |
| plain reader (make_reader, json.loads), first {plain_cycles} cycles | {plain_rate} cycles/s | |
| MB per hour: synthetic; daemon data path | {per_hour_mb:.1f} MB; {daemon_mb:.1f} MB | <= 150 |
| writer thread (encode, mcap Writer, zstd, fsync) | {writer_us:.0f} us/cycle | < 8,333 us |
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

Per channel, bytes per message: uncompressed, and zstd (level 3) with each channel's messages of
the first {DAEMON_S:.0f} s compressed alone in 0.5 s chunks (the file interleaves the channels and
adds MCAP record headers and a 16-byte message index entry per message). "daemon" is a log
written by the daemon's data path (`DataPathCycle` on config/sim.yaml, sim-daq backend, stepped
offline, the paper task back to back with a 30 mm slide), to check that the synthetic signals are
representative. Whole file: synthetic {size / cycles:.1f} B/cycle, daemon {daemon_per_cycle:.1f}
B/cycle.

| channel | synthetic raw B | synthetic zstd B | daemon raw B | daemon zstd B |
|---|---:|---:|---:|---:|
"""
        + "\n".join(breakdown)
        + f"""

Machine (`lscpu | head`):

```
{_machine()}
```
"""
    )
    notes = hand_notes(RESULTS)  # kept below the generated part
    RESULTS.write_text(text + ("\n" + notes if notes else ""))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
