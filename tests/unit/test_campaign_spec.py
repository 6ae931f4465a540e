"""Campaign specs: the runs a TOML spec expands to, the one mapping onto Sil, and one readable line for a bad spec."""

from __future__ import annotations

import json

import pytest

from autopilot.runtime.campaign import Journal
from autopilot.runtime.campaign_spec import SpecError, factor_value, parse_spec, sil_keywords

HOP = "wait prearm 10\narm\ntakeoff 1.5\nland\nwait disarmed 30\n"
FILES = {"hop.txt": HOP, "other.txt": "arm\n", "bad.txt": "arm\nfly away\n"}
SIL = ("params", "seed", "position_profile", "wind_ned_m_s", "sensors")  # a Sil without airframes and plug-ins


def spec(text: str, sil_keywords=SIL):
    def read(name):
        if name not in FILES:
            raise FileNotFoundError(2, "No such file or directory")
        return FILES[name]

    return parse_spec(text, "c.toml", read, sil_keywords)


def error(text: str, sil_keywords=SIL) -> str:
    with pytest.raises(SpecError) as e:
        spec(text, sil_keywords)
    message = str(e.value)
    assert "\n" not in message  # one line
    return message


def test_a_grid_flies_every_combination_the_last_factor_fastest():
    s = spec('scenario = "hop.txt"\nseed = [0, 1]\nprofile = ["mocap", "gps"]\nparams.ATT_BETA = [0.02, 0.05]\n')
    assert len(s.runs) == 8
    assert [r.index for r in s.runs] == list(range(8))
    first = s.runs[0].values
    assert first == {"scenario": "hop.txt", "seed": 0, "profile": "mocap", "sensors": "legacy", "wind_n_m_s": 0.0,
                     "wind_e_m_s": 0.0, "wind_d_m_s": 0.0, "params.ATT_BETA": 0.02}
    assert [r.values["params.ATT_BETA"] for r in s.runs[:2]] == [0.02, 0.05]
    assert [r.values["seed"] for r in s.runs] == [0, 0, 0, 0, 1, 1, 1, 1]
    assert s.varied == ("seed", "profile", "params.ATT_BETA")
    assert s.runs[0].scenario_text == HOP  # the scenario travels with the run
    names = [c for c, _ in s.columns()]
    assert names[:2] == ["run", "scenario"] and "params.ATT_BETA" in names
    assert names[-2:] == ["wall_time_s", "cpu_time_s"]


def test_a_seed_range_and_a_list_of_winds():
    s = spec('scenario = "hop.txt"\nseed = { start = 10, count = 3 }\nwind = [[0, 0, 0], [2, -1, 0.5]]\n')
    assert [r.values["seed"] for r in s.runs] == [10, 10, 11, 11, 12, 12]
    assert factor_value(s.runs[1].values, "wind") == (2.0, -1.0, 0.5)
    assert s.varied == ("seed", "wind")


def test_a_random_sample_is_the_same_for_the_same_sample_seed_and_stays_in_its_ranges():
    text = ('scenario = "hop.txt"\nseed = { start = 0, count = 1000 }\nparams.ATT_BETA = { uniform = [0.01, 0.1] }\n'
            'sensors = ["legacy", "ideal"]\n[campaign]\nsample = "random"\nruns = 50\nsample_seed = SEED\n')
    a, again, other = (spec(text.replace("SEED", s)) for s in ("7", "7", "8"))
    assert len(a.runs) == 50
    assert a.runs == again.runs and a.digest == again.digest
    assert a.runs != other.runs and a.digest != other.digest
    betas = [r.values["params.ATT_BETA"] for r in a.runs]
    assert all(0.01 <= b <= 0.1 for b in betas) and len(set(betas)) == 50
    assert {r.values["sensors"] for r in a.runs} == {"legacy", "ideal"}


def test_the_inputs_map_onto_sil_through_one_function():
    inputs = {"scenario": "hop.txt", "seed": 3, "profile": "gps", "sensors": "datasheet", "wind_n_m_s": 1.0,
              "wind_e_m_s": 2.0, "wind_d_m_s": 0.0, "params.ATT_BETA": 0.05, "airframe.mass": 1.7,
              "plugin.attitude_estimator": "mahony"}
    kwargs, params = sil_keywords(inputs)
    assert kwargs == {"seed": 3, "position_profile": "gps", "sensors": "datasheet", "wind_ned_m_s": (1.0, 2.0, 0.0),
                      "airframe": {"mass": 1.7}, "plugins": {"attitude_estimator": "mahony"}}
    assert params == {"ATT_BETA": 0.05}


def test_airframes_and_plug_ins_are_refused_until_sil_takes_them_and_accepted_when_it_does():
    text = 'scenario = "hop.txt"\nseed = 0\nplugin.attitude_estimator = ["madgwick", "mahony"]\n'
    assert error(text) == ("c.toml:3: plugin.attitude_estimator: needs plug-in slots (Sil(..., plugins=...)), "
                           "which this build does not have yet")
    assert "c.toml:2: airframe.mass: needs airframe variation" in error(
        'scenario = "hop.txt"\nairframe.mass = [1.4, 1.6]\n')
    s = spec(text, (*SIL, "plugins"))
    assert [r.values["plugin.attitude_estimator"] for r in s.runs] == ["madgwick", "mahony"]


def test_airframe_names_and_plug_in_names_are_checked_before_any_run():
    full = (*SIL, "plugins", "airframe")
    assert error('scenario = "hop.txt"\nairframe.mass = [1.5, -1.0]\n', full).startswith(
        "c.toml:2: airframe.mass: airframe mass_kg must be a positive number")
    assert error('scenario = "hop.txt"\nairframe.motor5_thrust = 0.9\n', full).startswith(
        "c.toml:2: airframe.motor5_thrust: airframe: unknown name 'motor5_thrust'")
    assert error('scenario = "hop.txt"\nplugin.attitude_estimator = "nope"\n', full).startswith(
        "c.toml:2: plugin.attitude_estimator: ")
    assert error('scenario = "hop.txt"\nplugin.no_such_slot = "x"\n', full).startswith(
        "c.toml:2: plugin.no_such_slot: no plug-in slot 'no_such_slot'")
    s = spec('scenario = "hop.txt"\nairframe.mass = [1.5, 1.8]\nairframe.motor2_thrust = 0.95\n', full)
    assert [r.values["airframe.mass"] for r in s.runs] == [1.5, 1.8]


@pytest.mark.parametrize("text, expected", [
    ('scenario = "hop.txt"\nseed = = 1\n', "c.toml: "),  # TOML's own error: it names line and column
    ('scenario = "hop.txt"\nseeds = [0, 1]\n', "c.toml:2: seeds: unknown key"),
    ('scenario = "hop.txt"\n\nparams.ATT_BETTA = 0.1\n', "c.toml:3: params.ATT_BETTA: unknown parameter 'ATT_BETTA'"),
    ('scenario = "hop.txt"\nparams.ATT_BETA = [0.01, 7]\n', "c.toml:2: params.ATT_BETA: ATT_BETA: 7 is outside 0..0.1"),
    ('scenario = "hop.txt"\n[params]\nMPC_THR_HOVER = 0.3\nMPC_THR_MIN = [0.1, 0.4]\n',
     "c.toml:3: params.MPC_THR_HOVER: MPC_THR_HOVER, MPC_THR_MIN: refused, the set needs MPC_THR_MIN <= MPC_THR_HOVER"),
    ('scenario = "nope.txt"\n', "c.toml:1: scenario: cannot read nope.txt: No such file or directory"),
    ('scenario = "bad.txt"\n', "c.toml:1: scenario: bad.txt:2: unknown command 'fly'"),
    ('seed = 1\n', "c.toml: scenario: missing"),
    ('scenario = "hop.txt"\nprofile = "vicon"\n', "c.toml:2: profile: 'vicon' is not one of mocap, gps"),
    ('scenario = "hop.txt"\nsensors = ["legacy", "legacy"]\n', "c.toml:2: sensors: a value is listed twice"),
    ('scenario = "hop.txt"\nwind = [1, 2]\n', "c.toml:2: wind: expected [north, east, down]"),
    ('scenario = "hop.txt"\nseed = -1\n', "c.toml:2: seed: seeds are whole numbers >= 0"),
    ('scenario = "hop.txt"\nparams.ATT_BETA = { uniform = [0.01, 0.1] }\n',
     'c.toml:2: params.ATT_BETA: uniform = [lo, hi] needs sample = "random"'),
    ('scenario = "hop.txt"\n[campaign]\nsample = "random"\n', 'c.toml:2: campaign.runs: sample = "random" needs runs'),
    ('[campaign]\nname = "x"\nscenario = "hop.txt"\n', "c.toml:3: campaign.scenario: a factor inside [campaign]"),
])
def test_a_bad_spec_is_one_line_naming_the_toml_line_and_key(text, expected):
    message = error(text)
    assert message.startswith(expected), message
    if expected == "c.toml: ":
        assert "line 2" in message


def test_a_killed_write_leaves_a_cut_last_line_that_the_journal_drops_and_the_rest_it_keeps(tmp_path):
    s = spec('scenario = "hop.txt"\nseed = [0, 1, 2]\n')
    j = Journal(tmp_path, s)
    j.append({"run": 0, "outcome": "completed", "x": 1.5})
    j.close()
    with open(tmp_path / "journal.jsonl", "a") as f:
        f.write('{"run": 1, "outco')  # what a kill -9 in the middle of a write leaves
    again = Journal(tmp_path, s)
    again.append({"run": 2, "outcome": "failed", "x": float("nan")})
    again.close()
    assert set(again.rows) == {0, 2}
    lines = (tmp_path / "journal.jsonl").read_text().splitlines()
    assert [json.loads(line).get("run") for line in lines] == [None, 0, 2]  # the header, then whole rows
    assert set(Journal(tmp_path, s).rows) == {0, 2}


def test_a_journal_of_another_spec_is_not_resumed(tmp_path):
    Journal(tmp_path, spec('scenario = "hop.txt"\nseed = [0, 1]\n')).close()
    with pytest.raises(SpecError, match="holds another campaign"):
        Journal(tmp_path, spec('scenario = "hop.txt"\nseed = [0, 2]\n'))
