"""Plots of a real (lockstep SIL) mission flight's log: what is drawn is what was logged; our reader agrees
with pyulog on every topic; mission files; the plot command's refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyulog import ULog

from autopilot.core.messages import FlightMode
from autopilot.navigation.mission import Command, Mission, MissionItem
from autopilot.runtime.assemble import flight_logger
from autopilot.runtime.sil import Sil
from mavlink_gcs import log_commands
from mavlink_gcs import ulog as reader
from mavlink_gcs.plot import FIGURES, PlotError, load_points, plot_log

WAYPOINTS = [(0.0, 0.0, -2.0), (3.0, 0.0, -2.0), (3.0, 3.0, -2.0)]


@pytest.fixture(scope="module")
def mission_log(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mission")
    sil = Sil(seed=1)
    logger = flight_logger(sil, tmp / "log", lambda: 1_700_000_000.0)
    c = sil.vehicle.commander
    items = [MissionItem(0, Command.TAKEOFF, *WAYPOINTS[0])]
    items += [MissionItem(i, Command.WAYPOINT, *p) for i, p in enumerate(WAYPOINTS[1:], start=1)]
    items.append(MissionItem(len(items), Command.LAND, *WAYPOINTS[-1][:2]))
    assert sil.commands.set_mission(Mission(items)).ok
    assert sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    assert c.set_mode(FlightMode.MISSION).ok and c.arm().ok
    assert sil.run_until(lambda: not c.armed, timeout_s=60)
    sil.run_for(0.1)
    logger.close()
    return logger.logs_written[0]


def test_the_plotted_track_and_curves_are_the_logged_ones(mission_log, tmp_path):
    plots = plot_log(mission_log, tmp_path / "plots")
    assert set(plots.files) == set(FIGURES)
    for path in plots.files.values():
        assert path.read_bytes()[:4] == b"\x89PNG" and path.stat().st_size > 10_000
    theirs = ULog(str(mission_log))
    truth = theirs.get_dataset("sim_truth").data
    track = plots.data["track"]
    np.testing.assert_array_equal(track["x_m"], truth["x_m"].astype(float))
    np.testing.assert_array_equal(track["y_m"], truth["y_m"].astype(float))
    est = theirs.get_dataset("vehicle_attitude").data
    np.testing.assert_allclose(plots.data["attitude"]["roll_estimate"], np.degrees(est["roll_rad"].astype(float)),
                               rtol=1e-12)
    motors = theirs.get_dataset("actuator_motors").data
    np.testing.assert_array_equal(plots.data["motors"]["m_rl"], motors["m_rl"].astype(float))
    timing = theirs.get_dataset("loop_timing").data
    np.testing.assert_allclose(plots.data["timing"]["compute_ms"], timing["compute_s"].astype(float) * 1e3,
                               rtol=1e-12)
    np.testing.assert_array_equal(plots.data["position"]["mission"][:3], np.array(WAYPOINTS))
    fixes = theirs.get_dataset("sensor_position").data  # the mocap fixes the estimator fused, drawn as dots
    np.testing.assert_array_equal(plots.data["position"]["x_m_fix"], fixes["x_m"].astype(float))
    assert abs(float(np.mean(fixes["x_m"][-50:])) - float(np.mean(truth["x_m"][-200:]))) < 0.05
    s = plots.summary
    assert s["max_altitude_m"] == pytest.approx(float(-truth["z_m"].min()))
    assert s["ticks"] == len(timing["compute_s"])
    assert s["modes"].startswith("MISSION")
    assert math.hypot(s["end_xy_m"][0] - 3.0, s["end_xy_m"][1] - 3.0) < 0.5  # the mission's last point


def test_our_reader_agrees_with_pyulog_on_a_flight(mission_log):
    ours, theirs = reader.read(mission_log), ULog(str(mission_log))
    assert not ours.truncated and not ours.corrupt and not theirs.file_corruption
    assert {d.name for d in theirs.data_list} == {n for n in ours.data if ours.has(n)}
    for ds in theirs.data_list:
        for field, column in ds.data.items():
            if "[" not in field:  # char arrays: ours are strings, pyulog's one int8 column per character
                np.testing.assert_array_equal(ours.data[ds.name][field].astype(column.dtype), column,
                                              err_msg=f"{ds.name}.{field}")
    assert ours.params == theirs.initial_parameters
    assert [m.text for m in ours.messages] == [m.message for m in theirs.logged_messages]


def test_a_mission_file_replaces_the_logs_mission(mission_log, tmp_path):
    points = tmp_path / "square.txt"
    points.write_text("# north east down\n0 0 -2\n4, 0, -2\n4 4\n")
    assert load_points(points)[:2] == [(0.0, 0.0, -2.0), (4.0, 0.0, -2.0)]
    plots = plot_log(mission_log, tmp_path / "p", mission=load_points(points))
    np.testing.assert_array_equal(plots.data["position"]["mission"][:, :2], [[0, 0], [4, 0], [4, 4]])
    yaml_file = tmp_path / "points.yaml"
    yaml_file.write_text("points:\n  - [1, 2, -3]\n  - {x: 4, y: 5, z: -6}\n")
    assert load_points(yaml_file) == [(1.0, 2.0, -3.0), (4.0, 5.0, -6.0)]


def test_bad_mission_files_name_the_file_and_line(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("0 0 -2\n1 two 3\n")
    with pytest.raises(PlotError, match=r"bad\.txt:2:"):
        load_points(bad)
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("points:\n  - [1, 2]\n  - [1, 2, 3, 4]\n")
    with pytest.raises(PlotError, match=r"bad\.yaml: point 2"):
        load_points(bad_yaml)


def _run(argv) -> int:
    import argparse

    parser = argparse.ArgumentParser()
    log_commands.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_the_plot_command_refuses_what_is_not_a_log_in_one_line(mission_log, tmp_path, capsys):
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"\0" * 100)
    assert _run(["plot", str(junk)]) == 2
    assert capsys.readouterr().err.strip() == f"mavgcs: plot: {junk}: not a ULog file (no ULog header)"
    assert _run(["plot", str(tmp_path / "none.ulg")]) == 2
    assert "No such file" in capsys.readouterr().err
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3 4\n")
    assert _run(["plot", str(mission_log), "--mission", str(bad), "-o", str(tmp_path / "x")]) == 2
    assert f"{bad}:1:" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing written on a refusal
    assert _run(["plot", str(mission_log), "-o", str(tmp_path / "ok"), "--json"]) == 0
    assert '"ok": true' in capsys.readouterr().out
