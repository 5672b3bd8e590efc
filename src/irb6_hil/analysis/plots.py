"""Figures of a logged run (matplotlib, Agg): the paper's layout, adaptive parameters, timing.

The paper figure (positions left, forces right, one row per axis) is ``analysis.paper_figure``,
shared with ``irb6-hil sim --plot`` so both draw the same picture.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from irb6_hil.analysis.loader import RunLog
from irb6_hil.analysis.paper_figure import draw_paper_figure
from irb6_hil.record.signals import CARTESIAN, CONTROLLER, SENSOR, TIMING

AXES = ("x", "y", "z")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def paper_figure(run: RunLog, path: Path, title: str = "") -> Path:
    """Tool position (measured and commanded xC) and measured force per axis."""
    table = run.table([SENSOR, CARTESIAN, CONTROLLER])
    position = np.column_stack([table[f"cartesian.position.{a}"] for a in AXES])
    force = np.column_stack([table[f"sensor.wrench.f{a}"] for a in AXES])
    commanded = np.column_stack([table[f"controller.xC.{a}"] for a in AXES])
    return draw_paper_figure(table["t"], position, force, path, title=title, commanded_m=commanded)


def adaptive_figure(run: RunLog, path: Path, title: str = "") -> Path:
    """The adaptive parameters f(t), kp(t), kd(t), one row per axis."""
    plt = _pyplot()
    ctl = run.channels[CONTROLLER]
    fig, grid = plt.subplots(3, 3, figsize=(12, 8), sharex=True, constrained_layout=True)
    units = {"f": ("f", 1e3, "mm"), "kp": ("kp", 1e3, "mm/N"), "kd": ("kd", 1e3, "mm s/N")}
    for col, key in enumerate(("f", "kp", "kd")):
        label, scale, unit = units[key]
        for row, axis in enumerate(AXES):
            ax = grid[row, col]
            ax.plot(ctl["t"], ctl[key][:, row] * scale, linewidth=1.0)
            ax.set_ylabel(f"{label} {axis} [{unit}]")
            ax.grid(True, alpha=0.4)
        grid[2, col].set_xlabel("time [s]")
    fig.suptitle(title or "adaptive parameters")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def timing_figure(run: RunLog, path: Path, title: str = "") -> Path:
    """Histograms of the wake-up latency and the compute time, log counts."""
    plt = _pyplot()
    timing = run.channels[TIMING]
    fig, grid = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for ax, key, label in ((grid[0], "wake_latency", "wake-up latency"),
                           (grid[1], "compute", "compute time")):  # fmt: skip
        values = timing[key] / 1e3
        ax.hist(values, bins=100, log=True)
        ax.set_xlabel(f"{label} [us]")
        ax.set_ylabel("cycles")
        p99 = float(np.percentile(values, 99)) if values.size else float("nan")
        ax.axvline(p99, color="tab:red", linewidth=0.8, label=f"p99 {p99:.0f} us")
        ax.legend(loc="upper right", fontsize="small")
        ax.grid(True, alpha=0.4)
    skipped = int(timing["skipped"].sum()) if timing["skipped"].size else 0
    fig.suptitle(title or f"loop timing ({run.cycles} cycles, {skipped} skipped slots)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_plots(run: RunLog, directory: Path, stem: str) -> list[Path]:
    """All three figures of one run as ``<stem>-paper.png``, ``-adaptive.png``, ``-timing.png``."""
    return [
        paper_figure(run, directory / f"{stem}-paper.png", f"{stem}: positions and forces"),
        adaptive_figure(run, directory / f"{stem}-adaptive.png", f"{stem}: adaptive parameters"),
        timing_figure(run, directory / f"{stem}-timing.png"),
    ]
