"""The paper's performance metrics, computed from per-cycle time series.

One implementation serves the simulator (``irb6-hil sim``) and the offline analysis of MCAP logs
(``irb6-hil analyze``), so both print the same numbers for the same run.

Definitions (force is what the tool exerts on the environment, base frame; fR,z < 0):

* impact: the first cycle the z axis is engaged in force control (contact detected);
* impact peak: the largest |Fz| from impact until sliding starts;
* overshoot: how far that peak goes beyond |fR|, in newtons (0 if it never does);
* settling time: from impact to the last cycle before sliding at which |Fz - fR| > band;
* sliding: the cycles of the slide phase; the force error is fR - Fz;
* last second of sliding: the final second of the slide phase (the ramp error on an incline);
* friction: the mean of Fy over the slide phase, and its ratio to the mean |Fz| there.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

SETTLE_BAND_N = 2.0
SLIDE_PHASE = "slide"


@dataclass(frozen=True, slots=True)
class MetricsInput:
    """The series the metrics need; every array has one entry per cycle."""

    time_s: FloatArray
    force_n: FloatArray  # (n, 3) measured force
    force_setpoint_z_n: float
    phase: npt.NDArray[np.str_]  # task phase per cycle
    engaged_z: npt.NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class PaperMetrics:
    """The metrics table of one run. NaN marks a metric the run did not reach."""

    impact_time_s: float
    impact_peak_n: float
    overshoot_n: float
    settling_time_s: float
    slide_mean_error_n: float
    slide_std_error_n: float
    slide_last_second_mean_error_n: float
    slide_last_second_std_error_n: float
    slide_mean_fz_n: float
    friction_y_mean_n: float
    friction_ratio: float
    cycles: int

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-ready: NaN becomes None."""
        out: dict[str, float | int | None] = {}
        for key, value in asdict(self).items():
            is_nan = isinstance(value, float) and math.isnan(value)
            out[key] = None if is_nan else value
        return out


ROWS: tuple[tuple[str, str, str], ...] = (
    ("impact_time_s", "impact time", "s"),
    ("impact_peak_n", "impact peak |Fz|", "N"),
    ("overshoot_n", "overshoot beyond |fR|", "N"),
    ("settling_time_s", f"settling time (within {SETTLE_BAND_N:g} N of fR)", "s"),
    ("slide_mean_fz_n", "sliding mean Fz", "N"),
    ("slide_mean_error_n", "sliding mean force error", "N"),
    ("slide_std_error_n", "sliding std of force error", "N"),
    ("slide_last_second_mean_error_n", "last second of sliding: mean error", "N"),
    ("slide_last_second_std_error_n", "last second of sliding: std of error", "N"),
    ("friction_y_mean_n", "sliding mean friction Fy", "N"),
    ("friction_ratio", "friction ratio Fy / |Fz|", ""),
    ("cycles", "cycles", ""),
)


def format_table(metrics: PaperMetrics, title: str = "") -> str:
    """A fixed-width text table of the metrics."""
    values = metrics.as_dict()
    lines = [title] if title else []
    for key, label, unit in ROWS:
        value = values[key]
        if value is None:
            text = "-"
        elif isinstance(value, int):
            text = f"{value:d}"
        else:
            text = f"{value:.3f}"
        lines.append(f"  {label:<42} {text:>10} {unit}")
    return "\n".join(lines)


def _mean(values: FloatArray) -> float:
    return float(np.mean(values)) if values.size else math.nan


def _std(values: FloatArray) -> float:
    return float(np.std(values)) if values.size else math.nan


def compute_metrics(series: MetricsInput) -> PaperMetrics:
    """Compute the paper's metrics from one run's series."""
    t = series.time_s
    fz = series.force_n[:, 2]
    fy = series.force_n[:, 1]
    f_ref = series.force_setpoint_z_n
    cycles = int(t.size)
    nan = math.nan
    engaged_idx = np.flatnonzero(series.engaged_z)
    sliding = series.phase == SLIDE_PHASE
    slide_idx = np.flatnonzero(sliding)
    if engaged_idx.size == 0:
        return PaperMetrics(nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, cycles)
    impact = int(engaged_idx[0])
    slide_start = int(slide_idx[0]) if slide_idx.size else cycles
    window = np.abs(fz[impact:slide_start])
    peak = float(window.max()) if window.size else nan
    overshoot = max(peak - abs(f_ref), 0.0) if window.size else nan
    outside = np.flatnonzero(np.abs(fz[impact:slide_start] - f_ref) > SETTLE_BAND_N)
    if window.size == 0:
        settling = nan
    elif outside.size == 0:
        settling = 0.0
    elif outside[-1] + 1 >= window.size:
        settling = nan  # still outside the band when sliding began
    else:
        settling = float(t[impact + outside[-1] + 1] - t[impact])

    error = f_ref - fz[sliding]
    if slide_idx.size:
        last = sliding & (t >= t[slide_idx[-1]] - 1.0)
        last_error = f_ref - fz[last]
    else:
        last_error = np.zeros(0)
    fz_slide = fz[sliding]
    friction = _mean(fy[sliding])
    mean_abs_fz = _mean(np.abs(fz_slide))
    ratio = friction / mean_abs_fz if fz_slide.size and mean_abs_fz > 0 else nan
    return PaperMetrics(
        impact_time_s=float(t[impact]),
        impact_peak_n=peak,
        overshoot_n=overshoot,
        settling_time_s=settling,
        slide_mean_error_n=_mean(error),
        slide_std_error_n=_std(error),
        slide_last_second_mean_error_n=_mean(last_error),
        slide_last_second_std_error_n=_std(last_error),
        slide_mean_fz_n=_mean(fz_slide),
        friction_y_mean_n=friction,
        friction_ratio=ratio,
        cycles=cycles,
    )
