"""Driver benchmarks: CAN frames and bus load per cycle, per-cycle driver time on each backend.

Bus load: every frame of a real run (the CAN backend and the bus peer on python-can's virtual bus)
is recorded and its length on the wire computed bit by bit: a CAN 2.0A data frame is 47 + 8 n bits
(SOF, identifier, RTR, IDE, r0, DLC, data, CRC, delimiters, ACK, EOF, intermission) plus the stuff
bits that the bit stream from SOF to the end of the CRC actually needs (the CRC-15 is computed, so
the count is exact for these frames); the worst case adds floor((34 + 8 n - 1) / 4) stuff bits.

Driver time: wall time of one cycle of driver calls (actuator.read, force_sensor.read,
actuator.write) on the fake plant of the tests, median and p99; on the virtual bus the cycle
includes the in-process peer answering the SYNC (same process, same GIL), so it is an upper bound of
the daemon's own share.

    python -m benchmarks.bench_drivers [--cycles N]
"""

from __future__ import annotations

import argparse
import datetime
import platform
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import can
import numpy as np
from tests.drivers.fakes import config_with, fake_plant_factory

from irb6_hil.drivers.registry import Drivers, open_drivers

RESULTS = Path(__file__).resolve().parent / "results_drivers.md"
BITRATE = 1_000_000
RATE_HZ = 120.0
FIXED_BITS = 47  # everything but the data and the stuff bits
STUFFED_FIXED = 34  # SOF .. CRC without data: subject to bit stuffing
SYNC = 0x080


def crc15(bits: Sequence[int]) -> int:
    """The CAN CRC-15 (polynomial 0x4599) of a bit sequence."""
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= 0x4599
    return crc


def frame_bits(arbitration_id: int, data: bytes) -> int:
    """Bits on the wire of a standard data frame, with the stuff bits it really needs."""
    bits = [0]  # SOF
    bits += [(arbitration_id >> (10 - i)) & 1 for i in range(11)]
    bits += [0, 0, 0]  # RTR (data frame), IDE (standard), r0
    bits += [(len(data) >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = crc15(bits)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    stuffed, run, last = 0, 0, -1
    for bit in bits:
        if bit == last:
            run += 1
            if run == 5:
                stuffed += 1
                last, run = 1 - bit, 1  # the stuff bit starts a new run
                continue
        else:
            last, run = bit, 1
    return FIXED_BITS + 8 * len(data) + stuffed


def worst_case_bits(length: int) -> int:
    """Bits of a frame with ``length`` data bytes and the most stuff bits possible."""
    return FIXED_BITS + 8 * length + (STUFFED_FIXED + 8 * length - 1) // 4


class _Recorder(can.Listener):
    """Collects every frame seen on the virtual bus and counts the SYNCs."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, bytes]] = []
        self.syncs = threading.Condition()
        self.sync_count = 0

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            return
        self.frames.append((msg.arbitration_id, bytes(msg.data)))
        if msg.arbitration_id == SYNC:
            with self.syncs:
                self.sync_count += 1
                self.syncs.notify_all()

    def wait_syncs(self, count: int) -> None:
        with self.syncs:
            if not self.syncs.wait_for(lambda: self.sync_count >= count, 10.0):
                raise RuntimeError("the spy missed SYNC frames")


def _can_drivers(channel: str) -> Drivers:
    section = {
        "force_sensor": "can",
        "actuator": "can",
        "can": {
            "interface": "virtual",
            "channel": channel,
            "in_process_peer": True,
            "clock": "sync",
            "feedback_timeout_s": 1.0,
        },
    }
    return open_drivers(config_with(section), plant_factory=fake_plant_factory)


def _cycle_times(drivers: Drivers, cycles: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall time of whole cycles of driver calls, and of the write() alone."""
    actuator, sensor = drivers.actuator, drivers.force_sensor
    actuator.enable()
    setpoint = np.array([1.0, -2.0, 3.0, 0.5, 0.0])
    times, writes = np.empty(cycles), np.empty(cycles)
    for index in range(cycles):
        started = time.perf_counter()
        actuator.read()
        sensor.read()
        written = time.perf_counter()
        actuator.write(setpoint, 0.02)
        ended = time.perf_counter()
        times[index], writes[index] = ended - started, ended - written
    return times, writes


def _window(frames: list[tuple[int, bytes]], first: int, last: int) -> list[tuple[int, bytes]]:
    """The frames from SYNC number ``first`` up to (not including) SYNC number ``last``."""
    positions = [index for index, (cob, _) in enumerate(frames) if cob == SYNC]
    return frames[positions[first] : positions[last]]


def bus_load(cycles: int) -> dict[str, float]:
    """Frames and bits per cycle of a recorded run (after start-up), and the load at 1 Mbit/s."""
    spy = can.Bus(interface="virtual", channel="bench-load")
    recorder = _Recorder()
    notifier = can.Notifier(spy, [recorder], timeout=0.05)
    drivers = _can_drivers("bench-load")
    try:
        _cycle_times(drivers, cycles + 20)
        link_syncs = drivers.actuator._link.sync_count  # type: ignore[attr-defined]
        recorder.wait_syncs(link_syncs)
        frames = list(recorder.frames)
    finally:
        drivers.close()
        notifier.stop()
        spy.shutdown()
    measured = _window(frames, link_syncs - cycles - 10, link_syncs - 10)  # skip start-up
    syncs = cycles
    bits = sum(frame_bits(cob, data) for cob, data in measured)
    worst = sum(worst_case_bits(len(data)) for _, data in measured)
    per_cycle = len(measured) / syncs
    return {
        "syncs": syncs,
        "frames_per_cycle": per_cycle,
        "bits_per_cycle": bits / syncs,
        "worst_bits_per_cycle": worst / syncs,
        "load": bits / syncs * RATE_HZ / BITRATE,
        "worst_load": worst / syncs * RATE_HZ / BITRATE,
    }


def driver_times(cycles: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per-cycle driver time of every in-process backend."""
    results = {}
    for name, section in (
        ("sim-daq", {"force_sensor": "sim-daq", "actuator": "sim-daq"}),
        ("jr3-mock + sim-daq", {"force_sensor": "jr3-mock", "actuator": "sim-daq"}),
    ):
        drivers = open_drivers(config_with(section), plant_factory=fake_plant_factory)
        try:
            results[name] = _cycle_times(drivers, cycles)
        finally:
            drivers.close()
    drivers = _can_drivers("bench-time")
    try:
        results["can (virtual bus, in-process peer)"] = _cycle_times(drivers, cycles)
    finally:
        drivers.close()
    return results


def _machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {platform.system()} {platform.release()}, Python {platform.python_version()}"


def main(argv: list[str] | None = None) -> int:
    """Run both measurements and write benchmarks/results_drivers.md."""
    parser = argparse.ArgumentParser(prog="bench_drivers")
    parser.add_argument("--cycles", type=int, default=2000)
    args = parser.parse_args(argv)
    load = bus_load(min(args.cycles, 600))
    times = driver_times(args.cycles)
    date = datetime.date.today().isoformat()
    lines = [
        f"# bench_drivers results ({date}, {_machine()})",
        "",
        "CAN traffic of the `can` backend with five drives and the CAN force sensor, recorded on",
        f"python-can's virtual bus over {load['syncs']:.0f} cycles, bits computed per frame:",
        "",
        "| measurement | result | note |",
        "|---|---|---|",
        f"| frames per cycle | {load['frames_per_cycle']:.2f} | 5 RPDO1, SYNC, 5 TPDO1, 5 TPDO2, "
        "2 sensor, heartbeats (5 x 10 Hz) |",
        f"| bits per cycle (actual stuffing) | {load['bits_per_cycle']:.0f} | CRC-15 computed |",
        f"| bits per cycle (worst-case stuffing) | {load['worst_bits_per_cycle']:.0f} | |",
        f"| bus load at 1 Mbit/s, 120 Hz | {100 * load['load']:.1f} % | worst case "
        f"{100 * load['worst_load']:.1f} % |",
        "",
        f"Per-cycle driver time (actuator.read + force_sensor.read + actuator.write), "
        f"{args.cycles} cycles:",
        "",
        "| backend | cycle median | cycle p99 | write() median | write() p99 |",
        "|---|---|---|---|---|",
    ]
    for name, (values, writes) in times.items():
        median, p99 = np.percentile(values, [50, 99]) * 1e6
        write_median, write_p99 = np.percentile(writes, [50, 99]) * 1e6
        lines.append(
            f"| {name} | {median:.0f} us | {p99:.0f} us | {write_median:.0f} us "
            f"| {write_p99:.0f} us |"
        )
    lines += [
        "",
        "On the virtual bus the cycle includes the in-process bus peer's work for each SYNC",
        "(5 drive state machines, the plant step, 12 frames back) in the same process; write() is",
        "the daemon's own sending of 5 RPDOs and the SYNC. With sim-daq and jr3-mock, write()",
        "steps the plant (and the emulated JR3 DSP). The plant is the tests' fake plant, so the",
        "numbers are the drivers' cost, not the simulator's.",
    ]
    text = "\n".join(lines) + "\n"
    RESULTS.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
