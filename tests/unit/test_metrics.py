"""Experiment metrics on signals with known answers, and the report files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tools.experiments import metrics
from tools.experiments.report import ResultRow, TimePanel, TrackPanel, plot_experiment, write_results

ts = np.arange(0.0, 20.0, 0.001)


def first_order(tau: float, t_step: float = 1.0, y0: float = 0.0, y1: float = 2.0):
    sp = np.where(ts >= t_step, y1, y0)
    y = np.where(ts >= t_step, y1 + (y0 - y1) * np.exp(-(ts - t_step) / tau), y0)
    return sp, y


def second_order(zeta: float, wn: float, t_step: float = 1.0, y0: float = 0.0, y1: float = 1.0):
    tt = np.clip(ts - t_step, 0.0, None)
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    s = 1.0 - np.exp(-zeta * wn * tt) * np.sin(wd * tt + phi) / math.sqrt(1 - zeta**2)
    return np.where(ts >= t_step, y1, y0), y0 + (y1 - y0) * s


# --- step metrics ---------------------------------------------------------------------------------


def test_first_order_rise_time_is_2_2_tau_and_no_overshoot():
    tau = 0.5
    sp, y = first_order(tau)
    assert metrics.rise_time(ts, y, sp) == pytest.approx(tau * math.log(9.0), rel=1e-3)  # 2.197 tau
    assert metrics.overshoot(ts, y, sp) == 0.0
    # Inside 5 % from -tau ln 0.05 = 3.0 tau after the step.
    assert metrics.settling_time(ts, y, sp) == pytest.approx(-tau * math.log(0.05), abs=2e-3)


def test_step_down_is_measured_mirrored():
    tau = 0.3
    sp, y = first_order(tau, y0=1.0, y1=-1.0)
    assert metrics.rise_time(ts, y, sp) == pytest.approx(tau * math.log(9.0), rel=1e-3)
    sp2, y2 = second_order(0.5, 4.0, y0=3.0, y1=1.0)
    assert metrics.overshoot(ts, y2, sp2) == pytest.approx(100 * math.exp(-math.pi * 0.5 / math.sqrt(0.75)), rel=1e-3)


def test_known_overshoot_of_a_second_order_response():
    zeta = 0.5
    sp, y = second_order(zeta, wn=4.0)
    expected = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))  # 16.3 %
    assert metrics.overshoot(ts, y, sp) == pytest.approx(expected, rel=1e-3)
    # 2 % settling of this response is about 4 / (zeta wn) = 2 s; 5 % sooner.
    st5 = metrics.settling_time(ts, y, sp)
    st2 = metrics.settling_time(ts, y, sp, band_frac=0.02)
    assert 0.8 < st5 < st2 < 2.3


def test_settling_band_is_the_larger_of_fraction_and_absolute():
    sp, y = first_order(0.5)  # step of 2: 5 % is 0.1
    wide = metrics.settling_time(ts, y, sp, band_abs=0.5)  # 0.5 > 0.1
    assert wide == pytest.approx(-0.5 * math.log(0.25), abs=2e-3)
    assert metrics.settling_time(ts, y, sp, band_abs=0.01) == pytest.approx(-0.5 * math.log(0.05), abs=2e-3)


def test_not_settled_is_nan_and_never_reaching_90_percent_is_nan():
    sp, y = first_order(50.0)
    assert math.isnan(metrics.settling_time(ts, y, sp))
    assert math.isnan(metrics.rise_time(ts, y, sp))


def test_window_cuts_one_step_out_of_a_longer_run():
    sp_up, y_up = first_order(0.2, t_step=1.0, y0=0.0, y1=1.0)
    sp_dn, y_dn = first_order(0.4, t_step=10.0, y0=1.0, y1=0.0)
    sp = np.where(ts < 10.0, sp_up, sp_dn)
    y = np.where(ts < 10.0, y_up, y_dn)
    assert metrics.rise_time(ts, y, sp, window=(0.0, 9.99)) == pytest.approx(0.2 * math.log(9.0), rel=1e-3)
    assert metrics.rise_time(ts, y, sp, window=(9.0, 20.0)) == pytest.approx(0.4 * math.log(9.0), rel=1e-3)
    with pytest.raises(ValueError):
        metrics.rise_time(ts, y, sp, window=(3.0, 9.0))  # no step in there


def test_steady_state_error_is_the_worst_of_the_last_five_seconds_of_the_hold():
    sp = np.full_like(ts, 2.0)
    y = 2.0 + 0.05 * np.sin(ts)
    y[ts < 9.0] += 1.0  # the transient, outside the window
    y[(ts > 16.0) & (ts < 16.01)] += 0.3  # after the segment ends at 15 s
    assert metrics.steady_state_error(ts, y, sp, segment=(0.0, 15.0)) == pytest.approx(0.05, abs=1e-4)
    assert metrics.steady_state_error(ts, y, sp, segment=(0.0, 20.0)) == pytest.approx(0.3, abs=0.06)
    # A segment shorter than the window is used whole.
    assert metrics.steady_state_error(ts, y, sp, segment=(8.0, 10.0)) == pytest.approx(1.0, abs=0.06)


# --- paths -------------------------------------------------------------------------------------------


def test_track_offset_from_the_path_gives_the_offset():
    x = np.linspace(1.0, 9.0, 200)
    track = metrics.cross_track_error(x, np.full_like(x, 0.3), [(10.0, 0.0), (10.0, 10.0)], start_xy=(0.0, 0.0))
    assert track.max_m == pytest.approx(0.3) and track.rms_m == pytest.approx(0.3)
    y = np.where(np.arange(x.size) % 2 == 0, 0.3, -0.1)
    track = metrics.cross_track_error(x, y, [(10.0, 0.0), (10.0, 10.0)], start_xy=(0.0, 0.0))
    assert track.max_m == pytest.approx(0.3) and track.rms_m == pytest.approx(math.sqrt((0.09 + 0.01) / 2))


def test_cross_track_counts_the_start_leg_and_the_nearest_leg():
    square = [(2.0, 2.0), (-2.0, 2.0), (-2.0, -2.0), (2.0, -2.0), (2.0, 2.0)]
    on_diagonal = metrics.cross_track_error([1.0], [1.0], square, start_xy=(0.0, 0.0))
    assert on_diagonal.max_m == pytest.approx(0.0, abs=1e-12)
    outside_corner = metrics.cross_track_error([-2.3], [-2.4], square, start_xy=(0.0, 0.0))
    assert outside_corner.max_m == pytest.approx(0.5)  # to the corner (-2, -2)


def test_all_points_passed_in_order():
    s = np.linspace(0.0, 1.0, 100)[:, None]
    track = np.vstack([s * [2.0, 0.0], [2.0, 0.0] + s * [0.0, 2.0]])  # (0,0) -> (2,0) -> (2,2)
    assert metrics.all_points_passed(track, [(2.0, 0.0), (2.0, 2.0)], radius_m=0.1)
    assert not metrics.all_points_passed(track, [(2.0, 2.0), (2.0, 0.0)], radius_m=0.1)
    assert metrics.all_points_passed(track, [(2.0, 2.0), (2.0, 0.0)], radius_m=0.1, in_order=False)
    assert not metrics.all_points_passed(track, [(1.0, 1.0)], radius_m=0.3)


# --- report -------------------------------------------------------------------------------------------


def test_plot_experiment_writes_a_png(tmp_path):
    t = np.linspace(0.0, 10.0, 500)
    path = plot_experiment(
        tmp_path / "square.png",
        "square trajectory",
        TrackPanel(
            "top-down", np.cos(t), np.sin(t), path_xy=[(0, 0), (1, 1)], estimate_x=np.cos(t), estimate_y=np.sin(t)
        ),
        TimePanel("x(t)", t, np.cos(t), setpoint=1.0, estimate=np.cos(t) + 0.01, ylabel="m"),
        TimePanel("y(t)", t, np.sin(t)),
    )
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_write_results_json_and_markdown(tmp_path):
    rows = [
        ResultRow("roll_rate_step", 0.0021, "rad/s", paper=0.0035, must=0.005, goal=0.0035, overshoot_pct=4.2),
        {
            "experiment": "square_trajectory",
            "steady_state_error": 0.5,
            "unit": "m",
            "must": 0.4,
            "max_cross_track_m": 0.31,
        },
    ]
    wind = [{"wind_m_s": 0.0, "error_m": 0.1}, {"wind_m_s": 5.0, "error_m": 0.3, "note": "gusts"}]
    md_path = write_results(tmp_path, rows, {"Wind": wind})
    md = md_path.read_text()
    assert "| experiment | steady_state_error | unit | paper | must | goal | overshoot_pct |" in md
    assert "| roll_rate_step | 0.0021 | rad/s | 0.0035 | 0.005 | 0.0035 | 4.2 | — | — | — | PASS |" in md
    assert "| square_trajectory | 0.5 | m | — | 0.4 | — | — | — | — | 0.31 | FAIL |" in md
    assert "## Wind" in md and "| wind_m_s | error_m | note |" in md and "| 5 | 0.3 | gusts |" in md
    saved = json.loads((tmp_path / "results.json").read_text())
    assert [r["experiment"] for r in saved] == ["roll_rate_step", "square_trajectory"]
    assert saved[0]["pass"] is True and saved[1]["pass"] is False
    assert saved[0]["rise_time_s"] is None  # NaN is not JSON
    assert json.loads((tmp_path / "results_tables.json").read_text())["Wind"][1]["note"] == "gusts"


def test_unknown_experiment_is_refused():
    with pytest.raises(ValueError, match="unknown experiment"):
        ResultRow("loop_the_loop", 0.1, "m")
