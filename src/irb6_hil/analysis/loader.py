"""Load a recorder log into numpy arrays: one file, a rotated set, or a truncated file.

``load_log(path_or_paths) -> RunLog``; ``run.channels["/irb6/controller"]["kp"]`` is an (n, 3)
array, ``run.channels[topic]["t"]`` the time in seconds since the run's first cycle,
``run.channels[topic]["log_time_ns"]`` the MCAP log time (wall-clock ns since 1970),
``run.events`` the foxglove.Log events, ``run.gaps`` the lost cycles. Signals that are exact
functions of logged ones (motor angles, the joint channel, the tool velocity, the commands before
safety) are derived here: see ``record.derived``. Files are read through the mcap library
(``record.mcap_read``); logs written before the recorder's layout 4 are not read.
"""

from __future__ import annotations

import importlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from irb6_hil.metrics import MetricsInput
from irb6_hil.record.decode import loads
from irb6_hil.record.derived import COMPONENTS as DERIVED_COMPONENTS
from irb6_hil.record.derived import add_derived
from irb6_hil.record.mcap_read import FileScan, LogFormatError, scan_file
from irb6_hil.record.signals import (
    ANALYSIS_TOPICS,
    CHANNEL_CLAMPS_KEY,
    CHANNELS,
    COMMAND,
    CONTROLLER,
    EVENTS,
    GAP,
    LOG_ERROR,
    META_CONFIG,
    META_FLUSH,
    META_REPAIR,
    META_RUN,
    NAMESPACE,
    SENSOR,
    SETPOINT,
    SUPERVISOR,
    TIMING,
)

PathLike = str | os.PathLike[str]
Columns = dict[str, npt.NDArray[Any]]

__all__ = ["Gap", "LogEvent", "LogFormatError", "RunLog", "load_log", "log_files"]


@dataclass(frozen=True, slots=True)
class LogEvent:
    """One foxglove.Log event (trip, state change, operator command)."""

    t: float
    log_time_ns: int
    level: int
    message: str
    name: str
    file: str = ""
    line: int = 0


@dataclass(frozen=True, slots=True)
class Gap:
    """Cycles the recorder reported lost."""

    t: float
    log_time_ns: int
    lost: int
    first_cycle: int
    last_cycle: int
    reason: str


_METRICS_TOPICS = (SENSOR, CONTROLLER, SETPOINT, SUPERVISOR)  # what metrics_input reads


@dataclass
class RunLog:
    """A loaded run. ``channels[topic][key]`` arrays have one row per message of that channel."""

    files: list[Path]
    channels: dict[str, Columns]
    events: list[LogEvent] = field(default_factory=list)
    gaps: list[Gap] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[tuple[str, str, bytes]] = field(default_factory=list)  # name, type, data
    channel_metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truncated: bool = False  # the last file has no footer (killed writer), or was repaired
    t0_ns: int = 0
    flush_interval_s: float | None = None  # as recorded: the most log time a killed writer loses

    @property
    def cycles(self) -> int:
        """Cycles in the log (messages on the timing channel)."""
        timing = self.channels.get(TIMING)
        return int(timing["log_time_ns"].size) if timing else 0

    def config(self) -> dict[str, Any] | None:
        """The resolved configuration the run used, if it was recorded."""
        text = self.metadata.get(META_CONFIG, {}).get("json")
        return json.loads(text) if text else None

    def clamp_names(self) -> tuple[str, ...]:
        """Clamp names behind the bits of ``channels[COMMAND]["clamps"]``."""
        text = self.channel_metadata.get(COMMAND, {}).get(CHANNEL_CLAMPS_KEY, "[]")
        return tuple(json.loads(text))

    def table(self, topics: Sequence[str] | None = None) -> Columns:
        """A wide per-cycle table: flat 1-D columns ``sensor.wrench.fz``, ``timing.cycle``, ...

        Channels are aligned on the log time; a cycle missing from any channel is left out.
        """
        topics = [t for t in (topics or ANALYSIS_TOPICS) if t in self.channels]
        if not topics:
            return {}
        stamps = [self.channels[t]["log_time_ns"] for t in topics]
        common = stamps[0]
        for stamp in stamps[1:]:
            if stamp.shape != common.shape or not np.array_equal(stamp, common):
                common = np.intersect1d(common, stamp)
        out: Columns = {"log_time_ns": common, "t": (common - self.t0_ns) * 1e-9}
        for topic, stamp in zip(topics, stamps, strict=True):
            take = None if stamp.shape == common.shape else np.searchsorted(stamp, common)
            for name, column in flat_columns(topic, self.channels[topic]).items():
                out[name] = column if take is None else column[take]
        return out

    def metrics_input(self, force_setpoint_z_n: float | None = None) -> MetricsInput:
        """The series ``irb6_hil.metrics.compute_metrics`` needs, from the logged channels.

        The force setpoint is the configured ``task.force_setpoint_n`` when the resolved config was
        recorded, otherwise the logged setpoint on z at the first engaged cycle.
        """
        table = self.table(_METRICS_TOPICS)
        engaged = table["controller.engaged.z"] != 0
        if force_setpoint_z_n is None:
            force_setpoint_z_n = self._force_setpoint(table, engaged)
        force = np.column_stack([table[f"sensor.wrench.f{a}"] for a in "xyz"])
        return MetricsInput(
            time_s=table["t"],
            force_n=force,
            force_setpoint_z_n=force_setpoint_z_n,
            phase=table["supervisor.phase"].astype(str),
            engaged_z=engaged,
        )

    def logged_force_setpoint_z(self) -> npt.NDArray[np.float64] | None:
        """The logged z force setpoint per cycle, row for row with :meth:`metrics_input` (each
        task's own: a task given with a start command may have another than the config's);
        None for a log without the setpoint channel."""
        column = self.table(_METRICS_TOPICS).get("setpoint.force.z")
        return None if column is None else np.asarray(column, dtype=np.float64)

    def _force_setpoint(self, table: Columns, engaged: npt.NDArray[np.bool_]) -> float:
        config = self.config() or {}
        value = config.get("task", {}).get("force_setpoint_n")
        if isinstance(value, (int, float)):
            return float(value)
        setpoint = table["setpoint.force.z"]
        index = int(np.argmax(engaged)) if engaged.any() else 0
        return float(setpoint[index]) if setpoint.size else float("nan")

    def timing_summary(self) -> dict[str, Any]:
        """Wake-up latency and compute time percentiles (us), skipped slots, overruns, losses."""
        timing = self.channels.get(TIMING)
        out: dict[str, Any] = {"cycles": self.cycles}
        if timing is None or not timing["log_time_ns"].size:
            return out
        for key, name in (("wake_latency", "wake_latency_us"), ("compute", "compute_us")):
            values = timing[key] / 1e3
            out[name] = {f"p{q:g}": float(np.percentile(values, q)) for q in (50, 90, 99, 99.9)} | {
                "max": float(values.max())
            }
        out["skipped_slots"] = int(timing["skipped"].sum())
        out["overruns"] = int(timing["overrun"].sum())
        out["lost_cycles"] = sum(g.lost for g in self.gaps)
        out["tail"] = self.tail()
        return out

    def tail(self) -> dict[str, Any]:
        """What is known of the run after its last logged cycle.

        A finished file ends with the run: nothing is lost after its last cycle (``lost_s`` 0).
        A file whose writer was killed (truncated, or repaired since) lost the cycles it had not
        flushed yet: how many is not in the file, at most one flush interval of log time
        (``lost_max_s``) plus the cycles still in the queue.
        """
        timing = self.channels.get(TIMING)
        last = float(timing["t"][-1]) if timing is not None and timing["t"].size else None
        if not self.truncated:
            return {"finished": True, "last_cycle_t": last, "lost_s": 0.0, "lost_max_s": 0.0}
        return {"finished": False, "last_cycle_t": last, "lost_s": None,
                "lost_max_s": self.flush_interval_s}  # fmt: skip

    def trips(self) -> list[LogEvent]:
        """Safety trips (events named ``safety`` at ERROR or worse)."""
        return [e for e in self.events if e.name == "safety" and e.level >= LOG_ERROR]

    def to_dataframe(self, topics: Sequence[str] | None = None) -> Any:
        """The wide table as a pandas DataFrame (needs pandas)."""
        try:
            pandas = importlib.import_module("pandas")
        except ImportError as err:
            raise ImportError("to_dataframe needs pandas: pip install pandas") from err
        return pandas.DataFrame(self.table(topics))


def short_name(topic: str) -> str:
    """``/irb6/sensor`` -> ``sensor``."""
    return topic.removeprefix(NAMESPACE + "/").strip("/").replace("/", ".")


def components(topic: str, key: str, count: int) -> tuple[str, ...]:
    """Element names of an array field for table columns."""
    derived = DERIVED_COMPONENTS.get((topic, key))
    if isinstance(derived, tuple) and len(derived) == count:
        return derived
    if derived in ("motors", "joints"):
        return tuple(f"{str(derived)[0]}{i + 1}" for i in range(count))
    for channel in CHANNELS:
        if channel.topic != topic:
            continue
        for spec in channel.fields:
            if spec.key == key and len(spec.components) == count:
                return spec.components
            if spec.key == key and spec.size in ("motors", "joints"):
                prefix = "m" if spec.size == "motors" else "j"
                return tuple(f"{prefix}{i + 1}" for i in range(count))
    return tuple(str(i) for i in range(count))


def flat_columns(topic: str, columns: Columns) -> Columns:
    """One channel's columns flattened to 1-D, named ``<short topic>.<key>[.<component>]``."""
    base = short_name(topic)
    out: Columns = {}
    for key, column in columns.items():
        if key in ("t", "log_time_ns"):
            continue
        if column.ndim == 1:
            out[f"{base}.{key}"] = column
            continue
        for j, name in enumerate(components(topic, key, column.shape[1])):
            out[f"{base}.{key}.{name}"] = column[:, j]
    return out


def log_files(paths: PathLike | Sequence[PathLike]) -> list[Path]:
    """The MCAP files of a run: a file, a directory of a rotated set, or a list of either.

    In a directory, a file repaired by ``irb6-hil log repair`` (``X.repaired.mcap``) stands for
    its truncated source ``X.mcap``.
    """
    items = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    files: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(path.glob("*.mcap"))
            suffix = ".repaired.mcap"
            fixed = [p.name.removesuffix(suffix) for p in found if p.name.endswith(suffix)]
            replaced = {stem + ".mcap" for stem in fixed}
            found = [p for p in found if p.name not in replaced]
            if not found:
                raise LogFormatError(f"{path}: no .mcap files in this directory")
            files += found
        elif path.exists():
            files.append(path)
        else:
            raise LogFormatError(f"{path}: no such file or directory")
    if not files:
        raise LogFormatError("no log files given")
    return files


def _run_metadata(scan: FileScan) -> dict[str, dict[str, str]]:
    return {m.name: dict(m.metadata) for m in scan.metadata}


def _order(scans: list[FileScan]) -> list[FileScan]:
    def key(scan: FileScan) -> tuple[int, str]:
        index = _run_metadata(scan).get(META_RUN, {}).get("file_index", "")
        return (int(index) if index.isdigit() else 1 << 30, scan.path.name)

    ordered = sorted(scans, key=key)
    run_ids = {_run_metadata(s).get(META_RUN, {}).get("run_id") for s in ordered}
    if len(run_ids) > 1:
        raise LogFormatError(f"files from different runs: {sorted(str(r) for r in run_ids)}")
    return ordered


def _after(columns: Columns, last_ns: int | None) -> Columns:
    """A file's cycles after the previous files' last one. A writer that takes over from a
    killed one starts at what that one had made durable (record.ring); a chunk flushed in the
    instant before the kill may be in both files."""
    times = columns["log_time_ns"]
    if last_ns is None or not times.size or times[0] > last_ns:
        return columns
    keep = times > last_ns
    return {key: value[keep] for key, value in columns.items()}


def _tail_cut(scans: list[FileScan]) -> bool:
    """Whether the run's end is missing: its last file's writer was killed (the file is
    unfinished, or repaired since). An unfinished file before the last one lost nothing: the
    writer that followed it logged what it had not flushed, or a gap record says what is lost."""
    if not scans:
        return False
    last = scans[-1]
    return not last.complete or META_REPAIR in _run_metadata(last)


def _concat(parts: list[npt.NDArray[Any]]) -> npt.NDArray[Any]:
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def load_log(paths: PathLike | Sequence[PathLike], validate_crcs: bool = False) -> RunLog:
    """Load a run (see :func:`log_files`). Truncated files load up to their last complete chunk."""
    files = log_files(paths)
    scans = _order([scan_file(p, validate_crcs) for p in files])
    channels: dict[str, Columns] = {}
    pieces: dict[str, list[Columns]] = {}
    last_time: dict[str, int] = {}
    for scan in scans:
        for topic, in_file in scan.columns.items():
            columns = _after(in_file, last_time.get(topic))
            if columns["log_time_ns"].size:
                last_time[topic] = int(columns["log_time_ns"][-1])
            pieces.setdefault(topic, []).append(columns)
    for topic, parts in pieces.items():
        channels[topic] = {k: _concat([p[k] for p in parts]) for k in parts[0]}
    metadata = _run_metadata(scans[0]) if scans else {}
    add_derived(channels, metadata.get(META_CONFIG, {}).get("json"))
    starts = [c["log_time_ns"][0] for c in channels.values() if c["log_time_ns"].size]
    t0 = int(channels[TIMING]["log_time_ns"][0]) if channels.get(TIMING, {}).get(
        "log_time_ns", np.zeros(0)).size else int(min(starts, default=0))  # fmt: skip
    for columns in channels.values():
        columns["t"] = (columns["log_time_ns"] - t0) * 1e-9
    timing = channels.get(TIMING)
    if timing is not None and timing["log_time_ns"].size:
        # not logged: the scheduler passes (wake - previous wake) / 1e9, wake = deadline + latency
        wake = timing["deadline"] + timing["wake_latency"]
        period = np.empty(wake.size)
        period[1:] = np.diff(wake) / 1e9
        period[0] = np.nan
        timing["period"] = period
    run = RunLog(
        files=[s.path for s in scans],
        channels=channels,
        metadata=metadata,
        attachments=[(a.name, a.media_type, a.data) for a in scans[0].attachments],
        truncated=_tail_cut(scans),
        t0_ns=t0,
        flush_interval_s=_float_or_none(metadata.get(META_RUN, {}).get(META_FLUSH)),
    )
    earlier: set[tuple[int, bytes]] = set()  # events of the files before, by time and content
    for scan in scans:
        run.channel_metadata.update(scan.channel_metadata)
        _sparse(run, scan, earlier)
    return run


def _float_or_none(text: str | None) -> float | None:
    try:
        return float(text) if text is not None else None
    except ValueError:
        return None


def _sparse(run: RunLog, scan: FileScan, earlier: set[tuple[int, bytes]]) -> None:
    """The file's events and gaps into ``run``; an event already in an earlier file (the
    overlap of a writer that took over from a killed one, see ``_after``) is skipped."""
    mine: set[tuple[int, bytes]] = set()
    for log_time, data in scan.sparse.get(EVENTS, []):
        key = (log_time, bytes(data))
        mine.add(key)
        if key in earlier:
            continue
        d = loads(data)
        run.events.append(LogEvent((log_time - run.t0_ns) * 1e-9, log_time, int(d.get("level", 0)),
                                   str(d.get("message", "")), str(d.get("name", "")),
                                   str(d.get("file", "")), int(d.get("line", 0))))  # fmt: skip
    for log_time, data in scan.sparse.get(GAP, []):
        d = loads(data)
        t = (log_time - run.t0_ns) * 1e-9
        first, last = int(d["first_cycle"]), int(d["last_cycle"])
        run.gaps.append(Gap(t, log_time, int(d["lost"]), first, last, str(d["reason"])))
    earlier |= mine
