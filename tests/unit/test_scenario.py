"""Scenario files: parsing, and running against a stand-in SIL (a real Vehicle and Commander, no physics)."""

from __future__ import annotations

from pathlib import Path

import pytest

from autopilot.core.messages import AttitudeEstimate, FlightMode, LocalPosition
from autopilot.core.params import Params
from autopilot.core.topics import Readings
from autopilot.runtime import scenario
from autopilot.runtime.scenario import ScenarioError, Step, parse
from autopilot.vehicle import Vehicle

SQUARE = Path(__file__).resolve().parents[2] / "tools" / "scenarios" / "square.txt"


# --- parsing ------------------------------------------------------------------------------------------


def test_parse_keeps_file_line_numbers_and_drops_comments():
    steps = parse("# a flight\n\narm   # go\n  TAKEOFF 2.5\nwait mode HOLD 20\n", "f.txt")
    assert steps == [Step(3, "arm", ()), Step(4, "takeoff", ("2.5",)), Step(5, "wait", ("mode", "HOLD", "20"))]


def test_unknown_command_names_file_line_and_the_known_ones():
    with pytest.raises(ScenarioError) as info:
        parse("arm\ntakeoff\njump 3\nland\n", "flight.txt")
    message = str(info.value)
    assert message.startswith("flight.txt:3: unknown command 'jump'")
    assert "takeoff" in message and "\n" not in message


@pytest.mark.parametrize("line", ["wait", "wait forever 10", "wait Mode HOLD"])
def test_wait_needs_a_known_condition(line):
    with pytest.raises(ScenarioError, match=r"^s:2: wait needs a condition"):
        parse(f"arm\n{line}\n", "s")


def test_load_reads_a_file_and_names_it_in_errors(tmp_path):
    f = tmp_path / "bad.txt"
    f.write_text("arm\n\nfly\n")
    with pytest.raises(ScenarioError, match=rf"^{f}:3: unknown command 'fly'"):
        scenario.load(f)


def test_load_of_a_missing_file_says_so(tmp_path):
    missing = tmp_path / "nope.txt"
    with pytest.raises(ScenarioError) as info:
        scenario.load(missing)
    assert str(info.value) == f"{missing}: No such file or directory"


def test_the_shipped_square_scenario_parses():
    steps = scenario.load(SQUARE)
    verbs = [s.verb for s in steps]
    assert verbs[:4] == ["param", "wait", "arm", "takeoff"] and "mission" in verbs and verbs[-1] == "wait"
    assert steps[0].args == ("MPC_XY_CRUISE", "2.0")  # the paper's square speed, whatever the table's default
    mission = next(s for s in steps if s.verb == "mission")
    assert len(mission.args) == 5


# --- running against a stand-in SIL --------------------------------------------------------------------


class NoSensors:
    def read(self, now_s: float) -> Readings:
        return Readings(None, None, None, None)


class NoMotors:
    def write(self, motors) -> None:
        pass


class FakeSil:
    """What scenario.run touches: time, stepping, the vehicle's bus and commands, params and services; no
    physics, and the vehicle is never stepped."""

    def __init__(self) -> None:
        self.params = Params()
        self.vehicle = Vehicle(self.params, NoSensors(), NoMotors())
        self.bus, self.commands = self.vehicle.bus, self.vehicle.commands
        self.services = []
        self.now_s = 0.0
        self.calls = []

    def run_for(self, seconds: float) -> None:
        self.calls.append(("run_for", seconds))
        self.now_s += seconds
        for service in self.services:
            service(self.now_s)

    def run_until(self, condition, timeout_s: float) -> bool:
        self.calls.append(("run_until", timeout_s))
        return condition()


def _run(text: str, sil: FakeSil | None = None) -> FakeSil:
    sil = sil or FakeSil()
    scenario.run(sil, parse(text, "t.txt"), "t.txt")
    return sil


def test_sleep_param_and_waits_reach_the_sil():
    sil = _run("sleep 2.5\nparam MPC_XY_CRUISE 1.5\nwait disarmed\nwait landed 4\n")
    assert sil.calls == [("run_for", 2.5), ("run_until", scenario.DEFAULT_WAIT_S), ("run_until", 4.0)]
    assert sil.params["MPC_XY_CRUISE"] == 1.5


def test_sticks_are_set_and_repeated_with_fresh_timestamps():
    sil = FakeSil()
    seen = []
    sil.services.append(lambda now: seen.append(sil.vehicle.manual))
    _run("sticks 0.1 -0.2 0.3 0.4\nsleep 1\nsticks 0 0 0 0.5\nsleep 1\n", sil)
    first, second = seen
    assert (first.roll, first.pitch, first.yaw, first.throttle) == (0.1, -0.2, 0.3, 0.4)
    m = sil.vehicle.manual
    assert (m.roll, m.pitch, m.yaw, m.throttle) == (0.0, 0.0, 0.0, 0.5)
    assert m.timestamp_s == 2.0  # re-stamped by the repeater during the sleep
    assert len(sil.services) == 2  # one repeater however many sticks lines


def test_a_timed_out_wait_names_line_condition_and_state():
    with pytest.raises(ScenarioError) as info:
        _run("sleep 1\nwait armed 0.5\n")
    assert str(info.value) == "t.txt:2: wait armed 0.5: not true after 0.5 s (mode HOLD, armed False, landed True)"


def test_a_refused_command_names_line_and_the_commanders_reason():
    with pytest.raises(ScenarioError, match=r"^t\.txt:2: arm ?: Preflight Fail: no sensor data yet$"):
        _run("sleep 1\narm\n")


def test_steps_before_the_failure_took_effect_and_none_after():
    sil = FakeSil()
    with pytest.raises(ScenarioError):
        _run("param MPC_XY_P 0.5\nmode WARP\nparam POS_XY_D 1.0\n", sil)
    assert sil.params["MPC_XY_P"] == 0.5
    assert sil.params["POS_XY_D"] == Params()["POS_XY_D"]


@pytest.mark.parametrize(
    ("line", "words"),
    [
        ("takeoff high", "takeoff: expected numbers, got 'high'"),
        ("sticks 0 0 0", "sticks: expected 4 numbers, got 3"),
        ("goto 1 nan -2", "goto: numbers must be finite"),
        ("sleep", "sleep: expected 1 numbers, got 0"),
        ("mode WARP", "name one of ACRO, STABILIZED"),
        ("mode", "name one of"),
        ("param MPC_XY_CRUISE 99", "MPC_XY_CRUISE: 99 is outside 0.1..20 m/s"),
        ("param MPC_XY_CRUISE", "param NAME VALUE"),
        ("param NOT_A_PARAM 1", "unknown parameter 'NOT_A_PARAM'"),
        ("mission", "give at least one x,y,z waypoint"),
        ("mission 1,2 3,4,5", "mission: expected 3 numbers, got 2"),
        ("wait mode", "wait mode NAME [timeout]"),
        ("wait landed soon", "wait: expected numbers, got 'soon'"),
        ("mode STABILIZED", "STABILIZED: no stick input"),
    ],
)
def test_bad_arguments_fail_with_file_line_and_why(line, words):
    sil = FakeSil()
    # One tick's worth of state so that mode requests are judged on their merits, not "not ready".
    c = sil.vehicle.commander
    c.update(0.0, AttitudeEstimate(0.0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0),
             LocalPosition(0.0, 0, 0, 0, 0, 0, 0, xy_valid=True, z_valid=True), None, 0.0, 0.004)
    with pytest.raises(ScenarioError) as info:
        _run(f"sleep 1\nsleep 1\n{line}\n", sil)
    message = str(info.value)
    assert message.startswith("t.txt:3: ")
    assert words in message
    assert "\n" not in message
    assert c.mode.name is FlightMode.HOLD
