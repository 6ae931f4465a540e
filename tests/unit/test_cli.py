"""The command line: a headless scenario flight end to end in a subprocess, and its error contract:
one readable line on stderr and exit code 1, or argparse's usage error and exit code 2."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.cli import main as common
from autopilot.core.params import TABLE

REPO = Path(__file__).resolve().parents[2]

FLIGHT = """\
# take off to 1.5 m, hold, land
wait prearm 10
arm
param MPC_LAND_SPEED 1.0
takeoff 1.5
wait mode HOLD 20
land
wait disarmed 30
"""


def _autopilot(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "autopilot", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


def _one_line(stderr: str) -> str:
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


def test_headless_scenario_flies_lands_and_exits_0(tmp_path):
    scenario = tmp_path / "hop.txt"
    scenario.write_text(FLIGHT)
    state = tmp_path / "state"
    r = _autopilot("sil", "--speed", "max", "--scenario", str(scenario), "--state-dir", str(state))
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    last = r.stdout.splitlines()[-1]
    # Disarmed after the landing, it is back in the last mode it could arm in (PX4's mode after disarming).
    m = re.fullmatch(r"scenario done at ([\d.]+) s: position N (\S+) E (\S+) D (\S+) m, mode HOLD", last)
    assert m, last
    t, north, east, down = map(float, m.groups())
    # Took off at ~1 s (gyro calibration), climbed 1.5 m, landed at 1 m/s, disarmed 2 s after touching down.
    assert 4.0 < t < 15.0
    assert abs(north) < 0.3 and abs(east) < 0.3 and abs(down) < 0.05
    # The default profile is GPS (as PX4 SITL): ready once the gyro is calibrated and the GPS and baro agree.
    assert re.search(r"\[    1\.0\ds\] takeoff 1\.5", r.stdout), r.stdout
    # The scenario's parameter change persisted in the state directory.
    saved = (state / "params.params").read_text()
    assert "\tMPC_LAND_SPEED\t1.0\t9" in saved


def test_unknown_command_fails_before_flying_with_file_and_line(tmp_path):
    scenario = tmp_path / "typo.txt"
    scenario.write_text("wait prearm 10\narm\nlaunch 2\nland\n")
    r = _autopilot("sil", "--speed", "max", "--scenario", str(scenario), "--state-dir", str(tmp_path))
    assert r.returncode == 1
    line = _one_line(r.stderr)
    assert line.startswith(f"autopilot: {scenario}:3: unknown command 'launch'")
    assert r.stdout == ""


def test_missing_scenario_file_fails_with_its_name(tmp_path):
    missing = tmp_path / "nowhere.txt"
    r = _autopilot("sil", "--scenario", str(missing), "--state-dir", str(tmp_path))
    assert r.returncode == 1
    assert _one_line(r.stderr) == f"autopilot: {missing}: No such file or directory"


def test_bad_wind_is_a_usage_error_naming_the_option(tmp_path):
    r = _autopilot("sil", "--wind", "1,2", "--state-dir", str(tmp_path))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.splitlines()[-1] == (
        "autopilot sil: error: argument --wind: expected three numbers N,E,D in m/s, got '1,2'"
    )


# --- in-process: the same main(), cheaper ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["sil", "--speed", "0"], "speed must be positive"),
        (["sil", "--speed", "fast"], "speed must be a number or 'max'"),
        (["sil", "--wind", "1,nan,0"], "expected three numbers"),
        (["sil", "--profile", "radar"], "invalid choice: 'radar'"),
        (["fly"], "invalid choice: 'fly'"),
        ([], "required: command"),
    ],
)
def test_usage_errors_exit_2(argv, words, capsys, tmp_path):
    with pytest.raises(SystemExit) as info:
        common.main([*argv, "--state-dir", str(tmp_path)] if argv[:1] == ["sil"] else argv)
    assert info.value.code == 2
    assert words in capsys.readouterr().err.splitlines()[-1]


def test_refused_command_in_flight_names_the_line_and_reason(tmp_path, capsys):
    scenario = tmp_path / "hasty.txt"
    scenario.write_text("# no waiting for the gyro calibration\narm\n")
    code = common.main(["sil", "--speed", "max", "--scenario", str(scenario), "--state-dir", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1
    line = _one_line(err)
    assert line.startswith(f"autopilot: {scenario}:2: arm")
    assert "Preflight Fail" in line


def test_a_wait_that_times_out_fails(tmp_path, capsys):
    scenario = tmp_path / "wait.txt"
    scenario.write_text("wait airborne 0.2\n")
    code = common.main(["sil", "--speed", "max", "--scenario", str(scenario), "--state-dir", str(tmp_path), "--quiet"])
    out, err = capsys.readouterr()
    assert code == 1
    assert out == ""  # --quiet
    assert _one_line(err).startswith(f"autopilot: {scenario}:1: wait airborne 0.2: not true after 0.2 s")


def test_params_prints_the_table_with_the_stored_values(tmp_path, capsys):
    (tmp_path / "params.params").write_text("1\t1\tMPC_XY_CRUISE\t3.25\t9\n")
    assert common.main(["params", "--state-dir", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in lines] == [p.name for p in TABLE]
    cruise = next(ln for ln in lines if ln.startswith("MPC_XY_CRUISE"))
    assert cruise.split()[1] == "3.25"


def test_a_corrupt_state_file_is_named_with_its_line_and_the_rest_of_it_still_loads(tmp_path, capsys):
    state = tmp_path / "params.params"
    state.write_text("# ok\n1\t1\tMPC_XY_CRUISE\t3.25\t9\n1\t1\tLOOP_HZ\t12\t6\n")
    assert common.main(["params", "--state-dir", str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    assert _one_line(err).startswith(f"autopilot: {state}:3: LOOP_HZ: 12 is outside 50..1000")
    rows = {line.split()[0]: line.split()[1] for line in out.splitlines()}
    assert rows["MPC_XY_CRUISE"] == "3.25" and rows["LOOP_HZ"] == "250"


def test_sil_profile_mocap_flies_with_vision_as_height_reference_unless_the_state_file_chose(tmp_path):
    from autopilot.cli.common import load_params
    from autopilot.cli.sil import _profile_height_reference

    fresh = tmp_path
    params = load_params(fresh, stderr=False)
    _profile_height_reference(params, "mocap")
    assert params["EKF2_HGT_REF"] == 3
    assert not (tmp_path / "params.params").exists()  # a per-run choice: nothing written
    gps = load_params(fresh, stderr=False)
    _profile_height_reference(gps, "gps")
    assert gps["EKF2_HGT_REF"] == 0  # the table's default, the baro
    chosen = load_params(fresh, stderr=False)
    chosen.set("EKF2_HGT_REF", 1)  # persisted: someone chose GNSS
    again = load_params(fresh, stderr=False)
    _profile_height_reference(again, "mocap")
    assert again["EKF2_HGT_REF"] == 1


def test_sil_physics_hz_sets_jsbsims_rate_and_a_rate_loop_hz_does_not_divide_is_refused(tmp_path, capsys):
    from autopilot.cli import sil as cli_sil
    from autopilot.cli.main import build_parser

    args = build_parser().parse_args(["sil", "--speed", "max", "--quiet", "--state-dir", str(tmp_path),
                                      "--physics-hz", "500", "--duration", "0.1"])
    sil, parts, _steps, _say = cli_sil.build(args)
    try:
        assert sil.sim.physics_hz == 500
        assert sil.sim._fdm.get_delta_t() == pytest.approx(0.002)  # JSBSim's own step: 2 of them a 4 ms tick
        sil.run_for(0.1)
        assert sil.sim.time_s == pytest.approx(0.1)
    finally:
        parts.close()
    assert common.main(["sil", "--speed", "max", "--quiet", "--state-dir", str(tmp_path), "--physics-hz", "300",
                        "--duration", "0.1"]) == 1
    assert capsys.readouterr().err.strip() == "autopilot: physics rate 300 Hz must be a multiple of LOOP_HZ 250 Hz"
