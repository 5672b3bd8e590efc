"""Where does the daemon's resident memory go? (issue 7's soak memory target; not part of make test)

Runs ``irb6-hil run --config config/sim.yaml`` as a subprocess the way ``benchmarks/soak.py``
does (sim-daq, socket and logs in a temporary directory, no mlockall) and samples, every
``--sample-s``: VmRSS, RssAnon and RssFile (/proc/<pid>/status), the Rss of every mapping
(/proc/<pid>/smaps), and the thread count. At the end it prints a least-squares slope in MB/min
of each series from ``--warm-s`` on, and the mappings that grew most (by start address: glibc's
main arena is ``[heap]``, a thread arena is an anonymous mapping inside a 64 MB reservation, a
large malloc is its own anonymous mapping).

Controlled experiments, one daemon at a time (short runs; the slope is what counts):

* ``--poll-hz 0`` no control-socket traffic at all; ``--poll-hz 50`` to accelerate anything per
  request, ``--reconnect`` for a new connection per request (``send_request``), else one
  persistent connection as the soak's ``ControlClient``;
* ``--tasks`` reacts like the soak (IDLE -> ``start``, FAULT -> ``reset``), ``--faults`` adds the
  soak's seeded random fault schedule; without ``--tasks`` the daemon idles;
* ``--set KEY=VALUE`` goes to the daemon (``record.flush_interval_s=1``,
  ``runtime.realtime.heap_trim_interval_s=0``, ``record.enabled=false`` for no recorder at
  all), ``--env`` to its environment (``MALLOC_ARENA_MAX=1``,
  ``MALLOC_MMAP_THRESHOLD_=16384``);
* ``--inspect`` runs the daemon through a small in-process wrapper that appends, every sample,
  ``sys.getallocatedblocks()`` (live Python objects' blocks), the GC generation counts and the
  number of objects in generation 2 (never collected while the loop runs: see
  ``runtime.realtime.SlackCollector``) to a JSON-lines file; ``--trim`` makes it call glibc's
  ``malloc_trim(0)`` before each sample, ``--collect`` a full ``gc.collect()``. Both perturb the
  loop (the GIL); they are experiments, not the daemon's behaviour.

Example: ``python -m benchmarks.memprobe --seconds 240 --warm-s 60 --tasks --faults --inspect``
(what results_soak.md's Notes report). Noise on the shared machine is about 0.03 MB/min.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.soak import SIM_CONFIG, SoakOptions, slide_distance_m, soak_schedule
from irb6_hil.errors import ControlSocketError
from irb6_hil.runtime.control_client import ControlClient, send_request

# The wrapper for --inspect: the daemon's own CLI in this process plus a sampling thread.
_INSPECT = r"""
import ctypes, gc, json, sys, threading, time
out, every, trim, collect = sys.argv[1], float(sys.argv[2]), sys.argv[3] == "1", sys.argv[4] == "1"
trace_frames, trace_warm_s = int(sys.argv[5]), float(sys.argv[6])
libc = ctypes.CDLL("libc.so.6")
def sample():
    with open(out, "a") as f:
        while True:
            if collect:
                gc.collect()
            t_trim = time.perf_counter()
            if trim:
                libc.malloc_trim(0)
            t_trim = time.perf_counter() - t_trim
            row = {"t": time.monotonic(), "trim_ms": round(t_trim * 1e3, 3),
                   "blocks": sys.getallocatedblocks(), "gc": gc.get_count(),
                   "gen2": len(gc.get_objects(2)), "frozen": gc.get_freeze_count(),
                   "threads": threading.active_count()}
            f.write(json.dumps(row) + "\n"); f.flush()
            time.sleep(every)
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
thread_run = threading.Thread.run
def run_and_tell(self):
    # glibc keeps a thread on the arena of its first malloc: note its 64 MB heap's base
    p = libc.malloc(1000); libc.free(p)
    row = {"t": time.monotonic(), "thread": self.name, "arena": "%x" % (p & ~(64 * 2**20 - 1))}
    with open(out, "a") as f:
        f.write(json.dumps(row) + "\n")
    thread_run(self)
threading.Thread.run = run_and_tell
threading.Thread(target=sample, name="memprobe", daemon=True).start()
if trace_frames:
    import atexit, tracemalloc
    tracemalloc.start(trace_frames)
    def snap(name):
        tracemalloc.take_snapshot().dump(out + "." + name)
    def warm_snapshot():
        time.sleep(trace_warm_s); snap("warm")
    threading.Thread(target=warm_snapshot, name="memprobe-trace", daemon=True).start()
    atexit.register(snap, "end")
from irb6_hil.cli import main
sys.exit(main(sys.argv[7:]))
"""


@dataclass(frozen=True)
class ProbeOptions:
    """One probe run."""

    seconds: float = 120.0
    sample_s: float = 5.0
    warm_s: float = 30.0
    poll_hz: float = 10.0
    reconnect: bool = False
    tasks: bool = False
    faults: bool = False
    seed: int = 1
    overrides: tuple[str, ...] = ()
    env: tuple[str, ...] = ()
    inspect: bool = False
    trim: bool = False
    collect: bool = False
    trace_frames: int = 0  # > 0: tracemalloc with this many frames, snapshots at warm and end


@dataclass
class Sample:
    """One look at the daemon."""

    t_s: float
    status_kb: dict[str, int]
    maps_kb: dict[str, int]  # mapping key -> Rss kB
    requests: int


@dataclass
class Probe:
    """Everything a run saw."""

    samples: list[Sample] = field(default_factory=list)
    inspect_rows: list[dict[str, Any]] = field(default_factory=list)
    arenas: dict[str, list[str]] = field(default_factory=dict)  # heap base (hex) -> threads
    stopped: dict[str, Any] = field(default_factory=dict)  # the daemon.stopped log event
    runtime: dict[str, Any] = field(default_factory=dict)  # the last status' runtime section
    requests: int = 0
    errors: int = 0
    starts: int = 0
    resets: int = 0
    trace_diff: list[str] = field(default_factory=list)  # tracemalloc growth warm -> end


def read_status_kb(pid: int) -> dict[str, int]:
    """The kB fields of /proc/<pid>/status we track, plus Threads."""
    wanted = ("VmRSS", "RssAnon", "RssFile", "Threads")
    out: dict[str, int] = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in wanted:
            out[key] = int(rest.split()[0])
    return out


def read_maps_kb(pid: int) -> dict[str, int]:
    """Rss (kB) of every mapping, keyed ``start name`` (name: path, [heap], anon); the start
    address, not the range, since an arena's mapping grows at its end."""
    maps: dict[str, int] = {}
    key = ""
    for line in Path(f"/proc/{pid}/smaps").read_text().splitlines():
        head = line.split(maxsplit=5)
        if "-" in head[0] and len(head) >= 5 and not head[0].endswith(":"):
            name = head[5] if len(head) > 5 else "anon"
            key = f"{head[0].split('-')[0]} {name}"
        elif head[0] == "Rss:":
            maps[key] = maps.get(key, 0) + int(head[1])
    return maps


def map_class(key: str) -> str:
    """heap (main arena), anon (thread arenas, large mallocs, stacks), file, or the [name]."""
    name = key.split(maxsplit=1)[1]
    if name == "anon":
        return "anon"
    return name if name.startswith("[") else "file"


def slope_mb_min(points: Sequence[tuple[float, float]]) -> float:
    """Least-squares slope of (s, kB) points in MB/min; NaN with fewer than 3 points."""
    if len(points) < 3:
        return float("nan")
    t, v = np.array(points, dtype=float).T
    return float(np.polyfit(t, v, 1)[0]) * 60.0 / 1024.0


def _command(work: Path, options: ProbeOptions) -> list[str]:
    soak = SoakOptions(duration_s=max(options.seconds, 60.0), seed=options.seed)
    command = ["run", "--config", str(SIM_CONFIG),
               "--set", f"runtime.socket_path={work / 'ctl.sock'}",
               "--set", "runtime.realtime.mlockall=false",
               "--set", f"record.directory={work / 'logs'}",
               "--set", f"task.slide_distance_m={slide_distance_m(soak)!r}",
               "--log-format", "json"]  # fmt: skip
    for item in options.overrides:
        command += ["--set", item]
    if options.faults:
        for spec in soak_schedule(soak).specs():
            command += ["--fault", spec]
    if options.inspect:
        flags = [str(int(options.trim)), str(int(options.collect)),
                 str(options.trace_frames), str(options.warm_s)]  # fmt: skip
        wrapper = [str(work / "inspect.jsonl"), str(options.sample_s), *flags]
        return [sys.executable, "-c", _INSPECT, *wrapper, *command]
    return [sys.executable, "-m", "irb6_hil.cli", *command]


def spawn(work: Path, options: ProbeOptions) -> subprocess.Popen[bytes]:
    """The daemon, its stderr in ``work/daemon.err``."""
    env = {k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"}
    env.update(item.split("=", 1) for item in options.env)
    with (work / "daemon.err").open("wb") as err:
        return subprocess.Popen(
            _command(work, options), cwd=work, env=env, stdout=subprocess.DEVNULL, stderr=err
        )


def _request(client: ControlClient, options: ProbeOptions, cmd: str) -> dict[str, Any]:
    if options.reconnect:
        return send_request(client.path, cmd, client.timeout_s)
    return client.request(cmd)


def _poll(client: ControlClient, options: ProbeOptions, probe: Probe) -> None:
    """One status request and, with --tasks, the soak's reaction to it."""
    try:
        status = _request(client, options, "status")
        state = status["state"]
        probe.runtime = status.get("runtime", {})
        probe.requests += 1
        if options.tasks and state in ("IDLE", "FAULT"):
            cmd = "start" if state == "IDLE" else "reset"
            ok = bool(_request(client, options, cmd)["ok"])
            probe.requests += 1
            probe.starts += int(ok and cmd == "start")
            probe.resets += int(ok and cmd == "reset")
    except ControlSocketError:
        probe.errors += 1
        client.close()


def _wait_ready(path: str, proc: subprocess.Popen[bytes], timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if send_request(path, "status", 2.0)["runtime"]["ready"]:
                return
        except ControlSocketError:
            pass
        time.sleep(0.1)
    raise RuntimeError(f"the daemon did not become ready (exit code {proc.poll()})")


def drive(proc: subprocess.Popen[bytes], work: Path, options: ProbeOptions) -> Probe:
    """Poll (if asked) and sample until the run's time is up."""
    probe = Probe()
    client = ControlClient(str(work / "ctl.sock"), timeout_s=5.0)
    _wait_ready(client.path, proc)
    t0 = time.monotonic()
    next_sample = next_poll = t0
    try:
        while (now := time.monotonic()) - t0 < options.seconds and proc.poll() is None:
            if now >= next_sample:
                probe.samples.append(Sample(now - t0, read_status_kb(proc.pid),
                                            read_maps_kb(proc.pid), probe.requests))  # fmt: skip
                next_sample += options.sample_s
            if options.poll_hz > 0 and now >= next_poll:
                _poll(client, options, probe)
                next_poll += 1.0 / options.poll_hz
            due = min(next_sample, next_poll if options.poll_hz > 0 else next_sample)
            time.sleep(max(0.0, min(due - time.monotonic(), 0.5)))
    finally:
        client.close()
    return probe


def stop(proc: subprocess.Popen[bytes]) -> int | None:
    """SIGTERM and wait; kill after 30 s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(30.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


def run_probe(options: ProbeOptions) -> tuple[Probe, int | None]:
    """One daemon, sampled; the temporary directory is removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="irb6-memprobe-") as tmp:
        work = Path(tmp)
        proc = spawn(work, options)
        try:
            probe = drive(proc, work, options)
        finally:
            code = stop(proc)
        rows = work / "inspect.jsonl"
        if rows.exists():
            for row in (json.loads(x) for x in rows.read_text().splitlines() if x):
                if "thread" in row:
                    probe.arenas.setdefault(row["arena"], []).append(row["thread"])
                else:
                    probe.inspect_rows.append(row)
        probe.trace_diff = trace_growth(work / "inspect.jsonl.warm", work / "inspect.jsonl.end")
        err = (work / "daemon.err").read_text(errors="replace")
        if code != 0:
            print(err[-2000:], file=sys.stderr)
        stopped = [x for x in err.splitlines() if '"daemon.stopped"' in x]
        probe.stopped = json.loads(stopped[-1]) if stopped else {}
    return probe, code


def trace_growth(warm: Path, end: Path, n: int = 12) -> list[str]:
    """The tracebacks whose traced memory grew most between the two tracemalloc snapshots."""
    if not (warm.exists() and end.exists()):
        return []
    import tracemalloc

    diff = tracemalloc.Snapshot.load(str(end)).compare_to(
        tracemalloc.Snapshot.load(str(warm)), "traceback"
    )
    lines = []
    for stat in diff[:n]:
        lines.append(f"  {stat.size_diff / 1024:+9.1f} kB {stat.count_diff:+7d} blocks")
        lines += [f"      {frame}" for frame in stat.traceback.format()[-12:]]
    return lines


def _series_slopes(probe: Probe, warm_s: float) -> dict[str, float]:
    warm = [s for s in probe.samples if s.t_s >= warm_s]
    series: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for s in warm:
        for key in ("VmRSS", "RssAnon", "RssFile"):
            series[key].append((s.t_s, s.status_kb.get(key, 0)))
        by_class: dict[str, int] = defaultdict(int)
        for key, kb in s.maps_kb.items():
            by_class[map_class(key)] += kb
        for name in ("[heap]", "anon", "file"):
            series[f"maps {name}"].append((s.t_s, by_class[name]))
    if probe.inspect_rows:
        t0 = probe.inspect_rows[0]["t"]
        rows = [r for r in probe.inspect_rows if r["t"] - t0 >= warm_s]
        # blocks are mostly 16-512 byte objects: shown as "k blocks per minute" on the MB axis
        series["py blocks (k/min)"] = [(r["t"] - t0, r["blocks"] * 1.024) for r in rows]
        series["gc gen2 objects (k/min)"] = [(r["t"] - t0, r["gen2"] * 1.024) for r in rows]
    return {k: slope_mb_min(v) for k, v in series.items()}


def top_growers(probe: Probe, warm_s: float, n: int = 8) -> list[tuple[str, int]]:
    """Mappings whose Rss grew most from the first warm sample to the last (kB)."""
    warm = [s for s in probe.samples if s.t_s >= warm_s]
    if len(warm) < 2:
        return []
    first, last = warm[0].maps_kb, warm[-1].maps_kb
    growth = {k: last.get(k, 0) - first.get(k, 0) for k in set(first) | set(last)}
    return sorted(growth.items(), key=lambda kv: -kv[1])[:n]


def report(options: ProbeOptions, probe: Probe, code: int | None) -> str:
    """A plain-text summary."""
    stopped = probe.stopped
    lines = [f"options: {options}", f"exit code {code}; requests {probe.requests}, errors "
             f"{probe.errors}, starts {probe.starts}, resets {probe.resets}; daemon cycles "
             f"{stopped.get('cycles')}, skipped slots {stopped.get('skipped_slots')}"]  # fmt: skip
    if "heap_trims" in probe.runtime:
        lines.append(f"daemon heap trims {probe.runtime['heap_trims']}, longest "
                     f"{probe.runtime['heap_trim_longest_ms']} ms")  # fmt: skip
    if probe.samples:
        a, b = probe.samples[0], probe.samples[-1]
        lines.append(f"VmRSS {a.status_kb['VmRSS'] / 1024:.2f} MB at {a.t_s:.0f} s -> "
                     f"{b.status_kb['VmRSS'] / 1024:.2f} MB at {b.t_s:.0f} s; threads "
                     f"{a.status_kb.get('Threads')} -> {b.status_kb.get('Threads')}")  # fmt: skip
    lines.append(f"slopes from {options.warm_s:g} s (MB/min):")
    lines += [f"  {k:26s} {v:+.4f}" for k, v in _series_slopes(probe, options.warm_s).items()]
    lines.append("mappings that grew most (kB, first warm sample -> last):")
    for key, kb in top_growers(probe, options.warm_s):
        threads = probe.arenas.get(key.split()[0].lstrip("0"), [])
        arena = f"  (malloc arena of {', '.join(threads)})" if threads else ""
        lines += [f"  {kb:+6d}  {key}{arena}"] if kb else []
    if probe.arenas:
        lines.append(f"thread arenas: {probe.arenas}")
    if probe.inspect_rows:
        lines.append(f"inspect first / last: {probe.inspect_rows[0]} / {probe.inspect_rows[-1]}")
    if probe.trace_diff:
        lines += ["tracemalloc growth, warm -> end (largest first):", *probe.trace_diff]
    lines.append("VmRSS samples (s: MB): " + ", ".join(
        f"{s.t_s:.0f}: {s.status_kb['VmRSS'] / 1024:.2f}" for s in probe.samples))  # fmt: skip
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None) -> ProbeOptions:
    """Command-line options (see the module docstring)."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.memprobe", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--seconds", type=float, default=120.0)
    p.add_argument("--sample-s", type=float, default=5.0)
    p.add_argument("--warm-s", type=float, default=30.0, help="slopes from this time on")
    p.add_argument("--poll-hz", type=float, default=10.0, help="status requests/s; 0: none")
    p.add_argument("--reconnect", action="store_true", help="a new connection per request")
    p.add_argument("--tasks", action="store_true", help="IDLE -> start, FAULT -> reset")
    p.add_argument("--faults", action="store_true", help="the soak's random fault schedule")
    p.add_argument("--seed", type=int, default=1, help="fault schedule seed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--env", action="append", default=[], metavar="NAME=VALUE")
    p.add_argument("--inspect", action="store_true", help="in-process Python heap/GC samples")
    p.add_argument("--trim", action="store_true", help="--inspect: malloc_trim(0) each sample")
    p.add_argument("--collect", action="store_true", help="--inspect: gc.collect() each sample")
    p.add_argument("--tracemalloc", type=int, default=0, metavar="FRAMES",
                   help="--inspect: tracemalloc, snapshots at --warm-s and at exit")  # fmt: skip
    a = p.parse_args(argv)
    return ProbeOptions(
        seconds=a.seconds, sample_s=a.sample_s, warm_s=a.warm_s, poll_hz=a.poll_hz,
        reconnect=a.reconnect, tasks=a.tasks, faults=a.faults, seed=a.seed,
        overrides=tuple(a.set), env=tuple(a.env),
        inspect=a.inspect or a.trim or a.collect or a.tracemalloc > 0, trim=a.trim,
        collect=a.collect, trace_frames=a.tracemalloc,
    )  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    """Run one probe and print the summary."""
    options = parse_args(argv)
    probe, code = run_probe(options)
    print(report(options, probe, code), flush=True)
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
