"""Honest metrics: saturation, the true peak, no settling for a run that never settles, the
friction ratio in the surface's frame, time at the adaptive bounds, and the f bound's cap."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from irb6_hil.analysis.predictions import f_bound_slide_limit_m, predicted_ramp_error_n
from irb6_hil.cli import main
from irb6_hil.composition import load_config
from irb6_hil.metrics import (
    SETTLE_HOLD_S,
    MetricsInput,
    compute_metrics,
    format_table,
)

RATE_HZ = 120.0
F_REF = -40.0


def _series(fz: np.ndarray, slide_from: int, **extra: object) -> MetricsInput:
    """A run engaged from cycle 10 on, sliding from ``slide_from``, with the given Fz."""
    n = fz.size
    force = np.zeros((n, 3))
    force[:, 2] = fz
    phase = np.array(
        ["approach"] * 10 + ["settle"] * (slide_from - 10) + ["slide"] * (n - slide_from)
    )
    engaged = np.arange(n) >= 10
    return MetricsInput(np.arange(n) / RATE_HZ, force, F_REF, phase, engaged, **extra)  # type: ignore[arg-type]


def test_a_run_that_never_settles_has_no_settling_time() -> None:
    """A force that swings through the band and is inside it only for a few cycles before the
    slide starts has not settled: no settling time, rather than the time of the last crossing."""
    n, slide_from = 1200, 1000
    t = np.arange(n) / RATE_HZ
    fz = F_REF + 30.0 * np.sin(2 * np.pi * 3.0 * t)  # never stays within 2 N
    fz[slide_from - 5 : slide_from] = F_REF  # in the band for 5 cycles just before the slide
    assert math.isnan(compute_metrics(_series(fz, slide_from)).settling_time_s)
    settled = fz.copy()
    hold = int(SETTLE_HOLD_S * RATE_HZ) + 1
    settled[slide_from - hold : slide_from] = F_REF
    expected = t[slide_from - hold] - t[10]
    assert compute_metrics(_series(settled, slide_from)).settling_time_s == pytest.approx(expected)


def test_saturation_and_true_peak_are_reported() -> None:
    """Saturated cycles are counted as time, the true peak is the force behind the sensor, and
    the table says 'yes'; without saturation flags the metric is unknown, not 'no'."""
    n, slide_from = 600, 400
    fz = np.full(n, F_REF)
    fz[20:24] = -400.0
    true = np.zeros((n, 3))
    true[:, 2] = fz
    true[21, 2] = -453.0
    flags = np.zeros(n, dtype=bool)
    flags[20:24] = True
    metrics = compute_metrics(_series(fz, slide_from, sensor_saturated=flags, force_true_n=true))
    assert metrics.sensor_saturated is True
    assert metrics.sensor_saturated_s == pytest.approx(4 / RATE_HZ)
    assert metrics.impact_peak_n == pytest.approx(400.0)
    assert metrics.impact_peak_true_n == pytest.approx(453.0)
    assert "yes" in format_table(metrics)
    unknown = compute_metrics(_series(fz, slide_from))
    assert unknown.sensor_saturated is None and unknown.as_dict()["impact_peak_true_n"] is None


def test_friction_ratio_in_the_surface_frame() -> None:
    """On a 10 degree incline, a contact force of normal N and friction mu N along the surface
    gives the ratio mu, where Fy / |Fz| in the base frame would not."""
    angle, mu, normal_force = math.radians(10.0), 0.3, 40.0
    normal = np.array([0.0, -math.sin(angle), math.cos(angle)])
    tangent = np.array([0.0, math.cos(angle), math.sin(angle)])
    force = -normal * normal_force + mu * normal_force * tangent
    n, slide_from = 400, 200
    series = _series(np.full(n, force[2]), slide_from, surface_normal=tuple(normal))
    series.force_n[:] = force
    metrics = compute_metrics(series)
    assert metrics.friction_ratio == pytest.approx(mu)
    assert abs(force[1] / force[2]) != pytest.approx(mu, abs=0.02)


def test_time_at_bound_per_parameter_and_axis() -> None:
    """Time at bound counts each parameter on each axis separately, and f at its bound on z
    during the slide is reported as how far into the slide it happened."""
    n, slide_from = 600, 300
    at_bound = np.zeros((n, 3, 3), dtype=bool)
    at_bound[20:140, 1, 2] = True  # kp on z: 1 s
    at_bound[20:32, 2, 2] = True  # kd on z: 0.1 s
    at_bound[420:, 0, 2] = True  # f on z from 1 s into the slide
    metrics = compute_metrics(_series(np.full(n, F_REF), slide_from, at_bound=at_bound))
    assert metrics.kp_at_bound_s == pytest.approx((0.0, 0.0, 1.0))
    assert metrics.kd_at_bound_s == pytest.approx((0.0, 0.0, 0.1))
    assert metrics.f_at_bound_s == pytest.approx((0.0, 0.0, 180 / RATE_HZ))
    assert metrics.f_bound_reached_slide_s == pytest.approx(1.0)


@pytest.mark.parametrize("incline_deg", [3.0, -3.0])
def test_ramp_prediction_for_both_slope_directions(
    config_dir: Path, incline_deg: float, capsys: pytest.CaptureFixture[str]
) -> None:
    """sim prints the ramp error prediction for a surface rising and falling under the tool, and
    the simulated error of the last second of sliding agrees with it in sign and within 3 %; the
    f bound's slide limit is the same both ways; the friction ratio in the surface's frame is
    the configured mu either way."""
    result = _sim_json(
        capsys, config_dir / "paper-incline.yaml", f"plant.environment.incline_deg={incline_deg}"
    )
    predicted, measured = result["predicted_ramp_error_n"], result["slide_last_second_mean_error_n"]
    assert isinstance(predicted, float) and isinstance(measured, float)
    assert math.copysign(1.0, predicted) == math.copysign(1.0, incline_deg)
    assert measured == pytest.approx(predicted, rel=0.03)
    config = load_config(config_dir / "paper-incline.yaml", check_stability=False)
    assert result["f_bound_slide_limit_m"] == pytest.approx(f_bound_slide_limit_m(config))
    assert result["friction_ratio"] == pytest.approx(config.plant.environment.friction_mu, rel=0.02)


def _sim_json(
    capsys: pytest.CaptureFixture[str], config: Path, *sets: str, fast: bool = False
) -> dict[str, object]:
    """`sim --json` with these --set overrides (on the fast path: no safety layer), exit 0."""
    argv = ["sim", "--config", str(config), "--json", *(["--path", "fast"] if fast else [])]
    for item in sets:
        argv += ["--set", item]
    assert main(argv) == 0
    result: dict[str, object] = json.loads(capsys.readouterr().out)
    return result


def test_sim_reports_saturation_on_a_stiff_surface(
    config_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """robust.yaml at kE = 1e6 N/m hits the sensor's 400 N count limit at impact on the fast
    path (no safety layer): sim --json says sensor_saturated and gives the true peak above it;
    paper-flat at 1e5 N/m does not saturate. The daemon's path trips force_ceiling (category 0)
    at that impact instead, on its way past 150 N."""
    stiff_kE = "plant.environment.stiffness_n_per_m=1e6"
    stiff = _sim_json(capsys, config_dir / "robust.yaml", stiff_kE, fast=True)
    assert stiff["sensor_saturated"] is True
    assert isinstance(stiff["sensor_saturated_s"], float) and stiff["sensor_saturated_s"] > 0.0
    assert stiff["impact_peak_n"] == pytest.approx(400.0, abs=0.05)
    assert isinstance(stiff["impact_peak_true_n"], float) and stiff["impact_peak_true_n"] > 420.0
    flat = _sim_json(capsys, config_dir / "paper-flat.yaml", fast=True)
    assert flat["sensor_saturated"] is False and flat["sensor_saturated_s"] == 0.0
    kp_z = flat["kp_at_bound_s"]
    assert isinstance(kp_z, list) and kp_z[2] > 1.0  # kp sits at its bound through the contact
    assert main(["sim", "--config", str(config_dir / "robust.yaml"), "--json", "--set",
                 stiff_kE]) == 1  # fmt: skip
    trips = json.loads(capsys.readouterr().out)["trips"]
    assert [(t["reason"], t["category"]) for t in trips] == [("force_ceiling", 0)]


def test_sim_reports_the_f_bound_capping_an_incline_slide(
    config_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 1 m slide up the 3 degree incline outruns the f bound (5 cm from f(0)): sim reports how
    far into the slide f reached it, at the distance the prediction gives (f carries the rise
    plus the impedance filter's lead B r / K); the shipped 0.3 m slide never reaches it. The
    long slide runs on the fast path: on the daemon's, the growing force error ends it in a
    sensor trip near its end, which is the safety layer's job, not this metric's."""
    incline = config_dir / "paper-incline.yaml"
    long = _sim_json(
        capsys,
        incline,
        "task.slide_distance_m=1.0",
        "task.start_position_m=[0.75,-0.5,0.70]",
        # the paper cell's boxes end at y = +-0.3 m: a 1 m slide needs a longer cell
        "safety.workspace_measured.min_m=[0.5,-0.6,0.66]",
        "safety.workspace_measured.max_m=[1.0,0.6,1.1]",
        "safety.workspace_commanded.min_m=[0.5,-0.6,0.60]",
        "safety.workspace_commanded.max_m=[1.0,0.6,1.1]",
        fast=True,
    )
    reached, limit = long["f_bound_reached_slide_s"], long["f_bound_slide_limit_m"]
    assert isinstance(reached, float) and isinstance(limit, float)
    assert 0.7 < limit < 0.05 / math.tan(math.radians(3.0))
    config = load_config(incline, check_stability=False)
    ramp_s = config.task.slide_ramp_s  # the slide speed ramps up: half of it is lost distance
    travelled = config.task.slide_speed_m_per_s * (reached - 0.5 * ramp_s)
    assert travelled == pytest.approx(limit, rel=0.03)
    last_error = long["slide_last_second_mean_error_n"]
    assert isinstance(last_error, float) and last_error > 5 * predicted_ramp_error_n(config)
    short = _sim_json(capsys, incline)
    assert short["f_bound_reached_slide_s"] is None


def test_an_unstable_run_reports_no_settling(
    config_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """paper-flat on a 5e5 N/m surface, beyond its loop's boundary, run anyway: the force keeps
    swinging far outside the band, so no settling time is reported; sim warned that it ran a
    configuration the check calls unstable. On the fast path: on the daemon's, the force ceiling
    trips at the impact, so there is no slide to judge."""
    argv = ["sim", "--config", str(config_dir / "paper-flat.yaml"), "--json", "--allow-unstable",
            "--path", "fast",
            "--set", "plant.environment.stiffness_n_per_m=5e5"]  # fmt: skip
    assert main(argv) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["settling_time_s"] is None
    assert isinstance(result["slide_std_error_n"], float) and result["slide_std_error_n"] > 10.0
    assert "--allow-unstable" in captured.err and "unstable" in captured.err


def test_analyze_reports_the_saturation_of_a_recorded_run(
    config_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The log of the stiff run (sim --path fast --record: without the safety layer that would
    trip first) carries the sensor's saturation in its status bits: analyze reports
    sensor_saturated and the same saturated time as sim, and its text table says so."""
    stiff = "plant.environment.stiffness_n_per_m=1e6"
    printed = _sim_json(capsys, config_dir / "robust.yaml", stiff, fast=True)
    argv = ["sim", "--config", str(config_dir / "robust.yaml"), "--set", stiff, "--path", "fast",
            "--record", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    capsys.readouterr()
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert main(["analyze", "--json", str(run_dir)]) == 0
    analyzed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert analyzed["sensor_saturated"] is True
    assert analyzed["sensor_saturated_s"] == pytest.approx(printed["sensor_saturated_s"])
    assert main(["analyze", str(run_dir)]) == 0
    table = capsys.readouterr().out
    assert any("sensor saturated" in line and "yes" in line for line in table.splitlines())
