"""The paper's figure layout (figures 4 and 5): positions on the left, forces on the right, one row
per Cartesian axis. Shared by ``irb6-hil sim --plot`` and ``irb6-hil analyze --plot``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
AXES = ("x", "y", "z")


def draw_paper_figure(
    time_s: FloatArray,
    position_m: FloatArray,
    force_n: FloatArray,
    path: Path,
    *,
    title: str = "",
    commanded_m: FloatArray | None = None,
) -> Path:
    """Write the figure to ``path`` (PNG); positions in mm, forces in N."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, grid = plt.subplots(3, 2, figsize=(10, 8), sharex=True, constrained_layout=True)
    for row, name in enumerate(AXES):
        left, right = grid[row, 0], grid[row, 1]
        left.plot(time_s, position_m[:, row] * 1e3, label="measured", linewidth=1.2)
        if commanded_m is not None:
            left.plot(time_s, commanded_m[:, row] * 1e3, label="commanded", linewidth=0.8)
        left.set_ylabel(f"{name} [mm]")
        right.plot(time_s, force_n[:, row], linewidth=1.0, color="tab:red")
        right.set_ylabel(f"F{name} [N]")
        for ax in (left, right):
            ax.grid(True, alpha=0.4)
    grid[0, 0].legend(loc="best", fontsize="small")
    grid[2, 0].set_xlabel("time [s]")
    grid[2, 1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
