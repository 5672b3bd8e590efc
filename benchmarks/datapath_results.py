"""benchmarks/results_datapath.md: one section per part of bench_datapath, each rewritten only by
its own part, so that re-running one part keeps the others' numbers; the hand-written
``## Notes`` at the end are kept too."""

from __future__ import annotations

import datetime
import platform
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from benchmarks.bench_runtime import machine_description
from benchmarks.notes import NOTES, hand_notes
from irb6_hil import __version__

RESULTS = Path(__file__).resolve().parent / "results_datapath.md"
TITLE = "# bench_datapath results: the real data path (issue 22)"
PART = re.compile(r"^## Part (\d+)\b", re.MULTILINE)
MACHINE = "Machine (`lscpu | head`):"


def stamp() -> str:
    """Date, version and interpreter, for a section's first line."""
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return f"{now}; irb6-hil {__version__}; Python {platform.python_version()}"


def command_line(argv: list[str]) -> str:
    """How this run was started."""
    return "`" + " ".join(["python -m benchmarks.bench_datapath", *argv]) + "`"


def _sections(text: str) -> dict[int, str]:
    body = text.split(NOTES, 1)[0].split(MACHINE, 1)[0]
    starts = [(int(m.group(1)), m.start()) for m in PART.finditer(body)]
    ends = [start for _, start in starts[1:]] + ([len(body)] if starts else [])
    return {n: body[s:e].strip() for (n, s), e in zip(starts, ends, strict=True)}


def write_part(number: int, text: str, path: Path = RESULTS) -> None:
    """Replace part ``number``'s section of ``path`` with ``text`` (which starts with its
    ``## Part N`` heading), keep the other parts and the notes."""
    sections = _sections(path.read_text()) if path.exists() else {}
    sections[number] = text.strip()
    notes = hand_notes(path)
    parts = [sections[n] for n in sorted(sections)]
    machine = [MACHINE, "", "```", machine_description(), "```"]
    out = "\n\n".join([TITLE, *parts, "\n".join(machine)])
    path.write_text(out + "\n" + ("\n" + notes if notes else ""))


def table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def triple(values: tuple[float, float, float]) -> str:
    """``p50 / p99 / max`` rounded to microseconds."""
    return " / ".join(f"{v:.0f}" for v in values)


def processes_text(ids: Mapping[str, Any]) -> str:
    """Which PID served the socket and which the status names as the runtime's."""
    fifo = ids.get("fifo_threads", {})
    described = []
    for pid, name in ids["processes"].items():
        threads = ", ".join(fifo.get(pid, []))
        described.append(f"{pid} `{name}`" + (f" (SCHED_FIFO: {threads})" if threads else ""))
    procs = ", ".join(described)
    return (
        f"started PID {ids['started']}; control socket held by PID(s) "
        f"{', '.join(map(str, ids['socket'])) or 'none found'}; status runtime.pid "
        f"{ids['status_runtime_pid']}; processes: {procs}"
    )
