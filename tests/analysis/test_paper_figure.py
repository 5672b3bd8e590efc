"""The paper's figure: force panels with fR, the reference model and the measured force; the
adaptive parameters of z with their bounds; phase shading; the surface; honest axis scaling."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from irb6_hil.analysis.loader import load_log
from irb6_hil.analysis.paper_figure import (
    FORCE_MIN_SPAN_N,
    POSITION_MIN_SPAN_MM,
    PaperFigureData,
    build_paper_figure,
    draw_paper_figure,
)
from irb6_hil.analysis.plots import paper_figure_data
from irb6_hil.commands.sim import figure_data
from irb6_hil.composition import Irb6Config, load_config
from irb6_hil.sim.recording import write_trace_log
from irb6_hil.sim.runner import SimTrace, run_experiment


@pytest.fixture(scope="module")
def flat_run(config_dir: Path) -> tuple[Irb6Config, SimTrace]:
    """paper-flat simulated once for the module."""
    config = load_config(config_dir / "paper-flat.yaml")
    return config, run_experiment(config)


def _axes_by_label(fig: Any) -> dict[str, Any]:
    return {ax.get_ylabel(): ax for ax in fig.axes if ax.get_ylabel()}


def _data_lines(ax: Any) -> dict[str, np.ndarray]:
    """The labelled lines of a panel that carry finite data, by label."""
    out = {}
    for line in ax.get_lines():
        y = np.asarray(line.get_ydata(), dtype=float)
        if np.isfinite(y).any():
            out[line.get_label()] = y
    return out


def _check_figure(data: PaperFigureData) -> None:
    fig = build_paper_figure(data, "test")
    try:
        axes = _axes_by_label(fig)
        expected = {"x [mm]", "y [mm]", "z [mm]", "Fx [N]", "Fy [N]", "Fz [N]",
                    "f - f(0) z [mm]", "kp z [um/N]", "kd z [um s/N]"}  # fmt: skip
        assert expected <= set(axes)
        fz = _data_lines(axes["Fz [N]"])
        assert {"measured F", "setpoint fR", "reference fR - em"} <= set(fz)
        assert np.nanmin(fz["setpoint fR"]) == pytest.approx(-40.0)
        # em starts at the impact error and decays: the reference force starts near 0 N.
        assert np.nanmax(np.abs(fz["reference fR - em"] + 40.0)) > 10.0
        assert "surface" in _data_lines(axes["z [mm]"])
        for label, upper in (("kp z [um/N]", 10.0), ("kd z [um s/N]", 1.0),
                             ("f - f(0) z [mm]", 50.0)):  # fmt: skip
            lines = _data_lines(axes[label])
            assert "bound" in lines, label
            assert np.nanmax(lines["bound"]) == pytest.approx(upper), label
            parameter = next(v for k, v in lines.items() if k != "bound")
            assert np.isfinite(parameter).sum() > 100, label
        for ax in fig.axes:
            assert len(ax.patches) >= 3, ax.get_ylabel()  # approach, settle, slide, retract
            ax.figure.canvas.draw()
            assert ax.yaxis.get_major_formatter().get_offset() == "", ax.get_ylabel()
        low, high = axes["x [mm]"].get_ylim()
        assert high - low >= POSITION_MIN_SPAN_MM  # the constant x is not stretched noise
        low, high = axes["Fx [N]"].get_ylim()
        assert high - low >= FORCE_MIN_SPAN_N
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_sim_figure_has_the_new_panels(flat_run: tuple[Irb6Config, SimTrace]) -> None:
    """The figure of a simulated run has the force references, the bounded adaptive parameters,
    the phases and the surface, with axes that carry data and show their scale."""
    config, trace = flat_run
    data = figure_data(config, trace)
    _check_figure(data)
    fig = build_paper_figure(data)
    fz = _data_lines(_axes_by_label(fig)["Fz [N]"])
    assert np.array_equal(fz["true F (simulator)"], trace.force_true_n[:, 2])


def test_log_figure_has_the_new_panels(
    flat_run: tuple[Irb6Config, SimTrace], tmp_path: Path
) -> None:
    """The same panels come out of a log (``analyze --plot``), the bounds and the surface from
    the recorded configuration; the PNG is written."""
    config, trace = flat_run
    run_dir = write_trace_log(config, trace, tmp_path)
    data = paper_figure_data(load_log(run_dir))
    _check_figure(data)
    png = draw_paper_figure(data, tmp_path / "paper.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
