"""The parameter table and the store: validation, all-or-nothing changes, listeners, .params files."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

from autopilot.core import params as params_module
from autopilot.core.params import BY_NAME, INT32, MAV_PARAM_TYPE, REAL32, TABLE, Param, ParamError, Params

# --- the table ---------------------------------------------------------------------------------------


def test_names_fit_mavlink_and_are_unique():
    names = [p.name for p in TABLE]
    assert len(names) == len(set(names))
    assert all(0 < len(n) <= 16 for n in names)
    assert all(n == n.upper() and n.isascii() and " " not in n for n in names)
    assert set(BY_NAME) == set(names)


@pytest.mark.parametrize("p", TABLE, ids=lambda p: p.name)
def test_every_entry_is_well_formed(p: Param):
    assert p.type in (INT32, REAL32)
    assert p.type in MAV_PARAM_TYPE
    assert p.min <= p.default <= p.max
    assert all(math.isfinite(v) for v in (p.default, p.min, p.max))
    if p.type == INT32:
        assert p.default == int(p.default) and p.min == int(p.min) and p.max == int(p.max)
    assert p.doc.strip() and p.doc == p.doc.strip()
    assert isinstance(p.unit, str) and p.unit == p.unit.strip()
    # The default must pass the store's own check, unchanged.
    assert Params().validate(p.name, p.default) == p.default


@pytest.mark.parametrize(("suffix", "unit"), [("_HZ", "Hz"), ("_TIME", "s"), ("_SPEED", "m/s"), ("_ALT", "m")])
def test_names_that_say_a_quantity_carry_its_unit(suffix, unit):
    matching = [p for p in TABLE if p.name.endswith(suffix)]
    assert matching, f"no parameter ends with {suffix}"
    assert {p.name: p.unit for p in matching} == {p.name: unit for p in matching}


def test_position_loop_divides_main_loop_by_default():
    assert BY_NAME["LOOP_HZ"].default % BY_NAME["POS_LOOP_HZ"].default == 0


def test_fresh_store_holds_the_defaults_in_table_order():
    p = Params()
    assert p.names() == [q.name for q in TABLE]
    assert p.items() == [(q.name, q.default) for q in TABLE]
    assert p["MPC_XY_CRUISE"] == p.get("MPC_XY_CRUISE") == BY_NAME["MPC_XY_CRUISE"].default
    assert p.index("LOOP_HZ") == 0
    assert p.spec("ATT_BETA") is BY_NAME["ATT_BETA"]


# --- validation --------------------------------------------------------------------------------------


def test_validate_converts_text_and_whole_numbers():
    p = Params()
    assert p.validate("MPC_XY_CRUISE", "1.5") == 1.5
    v = p.validate("LOOP_HZ", "500")
    assert v == 500 and isinstance(v, int)
    assert p.validate("LOOP_HZ", 400.0) == 400  # a whole REAL is a fine INT32


@pytest.mark.parametrize(
    ("name", "value", "words"),
    [
        ("NO_SUCH_PARAM", 1.0, "unknown parameter"),
        ("MPC_XY_CRUISE", "fast", "not a number"),
        ("MPC_XY_CRUISE", None, "not a number"),
        ("MPC_XY_CRUISE", math.nan, "not finite"),
        ("MPC_XY_CRUISE", math.inf, "not finite"),
        ("LOOP_HZ", 250.5, "not a whole number"),
        ("LOOP_HZ", 10, "outside 50..1000 Hz"),
        ("MPC_XY_CRUISE", 25.0, "outside 0.1..20 m/s"),
        ("MPC_THR_HOVER", 0.05, "outside"),
    ],
)
def test_refusals_say_why_and_keep_the_old_value(name, value, words):
    p = Params()
    before = p.items()
    heard = []
    p.subscribe(lambda n, v: heard.append((n, v)))
    with pytest.raises(ParamError, match=words):
        p.set(name, value)
    assert p.items() == before
    assert heard == []


def test_range_ends_are_accepted():
    p = Params()
    spec = p.spec("MPC_XY_CRUISE")
    assert p.set("MPC_XY_CRUISE", spec.max) == spec.max
    assert p.set("MPC_XY_CRUISE", spec.min) == spec.min
    assert p["MPC_XY_CRUISE"] == spec.min


def test_set_stores_the_converted_value():
    p = Params()
    assert p.set("LOOP_HZ", "500") == 500
    assert p["LOOP_HZ"] == 500 and isinstance(p["LOOP_HZ"], int)


# --- set_many and listeners -------------------------------------------------------------------------


def test_set_many_is_all_or_nothing():
    p = Params()
    heard = []
    p.subscribe(lambda n, v: heard.append(n))
    with pytest.raises(ParamError, match="MPC_THR_MAX"):
        p.set_many({"MPC_XY_CRUISE": 3.0, "MPC_THR_MAX": 2.0})
    assert p["MPC_XY_CRUISE"] == BY_NAME["MPC_XY_CRUISE"].default
    assert heard == []


def test_listener_hears_each_change_once_and_not_repeats():
    p = Params()
    heard = []
    p.subscribe(lambda n, v: heard.append((n, v)))
    p.set("MPC_XY_CRUISE", 3.0)
    p.set("MPC_XY_CRUISE", 3.0)  # no change: nothing to announce
    p.set_many({"MPC_XY_CRUISE": 3.0, "MPC_XY_P": 0.5, "LOOP_HZ": 500})
    assert heard == [("MPC_XY_CRUISE", 3.0), ("MPC_XY_P", 0.5), ("LOOP_HZ", 500)]


def test_every_listener_hears_and_sees_the_new_value():
    p = Params()
    seen = []
    p.subscribe(lambda n, v: seen.append(("a", n, v, p[n])))
    p.subscribe(lambda n, v: seen.append(("b", n, v, p[n])))
    p.set("POS_Z_P", 1.0)
    assert seen == [("a", "POS_Z_P", 1.0, 1.0), ("b", "POS_Z_P", 1.0, 1.0)]


def test_a_listener_sees_all_values_of_a_set_many_already_applied():
    p = Params()
    seen = []
    p.subscribe(lambda n, v: seen.append((p["MPC_XY_P"], p["POS_XY_D"])))
    p.set_many({"MPC_XY_P": 1.0, "POS_XY_D": 2.0})
    assert seen == [(1.0, 2.0), (1.0, 2.0)]


# --- persistence -----------------------------------------------------------------------------------------


def _data_lines(path: Path) -> list[list[str]]:
    return [line.split("\t") for line in path.read_text().splitlines() if line and not line.startswith("#")]


def test_save_writes_qgc_format(tmp_path):
    path = tmp_path / "out.params"
    p = Params()
    p.set("MPC_XY_CRUISE", 1.25)
    p.save(path, sysid=3, compid=7)
    rows = _data_lines(path)
    assert len(rows) == len(TABLE)
    by_name = {r[2]: r for r in rows}
    assert by_name["MPC_XY_CRUISE"] == ["3", "7", "MPC_XY_CRUISE", "1.25", "9"]
    assert by_name["LOOP_HZ"] == ["3", "7", "LOOP_HZ", "250", "6"]


def test_changes_persist_and_a_new_store_reads_them_back(tmp_path):
    path = tmp_path / "state" / "params.params"
    p = Params(path)
    assert not path.exists()  # nothing written until something changes
    p.set_many({"MPC_XY_CRUISE": 0.1 + 0.2, "LOOP_HZ": 500, "ATT_MAG_DECL": -2.5})
    assert path.exists()
    q = Params(path)
    assert q["MPC_XY_CRUISE"] == 0.1 + 0.2  # exactly: repr round-trips a float
    assert q["LOOP_HZ"] == 500
    assert q["ATT_MAG_DECL"] == -2.5
    assert q.items() == p.items()


def test_load_imports_and_announces(tmp_path):
    src = Params()
    src.set_many({"MPC_XY_P": 0.75, "MIS_TAKEOFF_ALT": 4.0})
    file = tmp_path / "tuned.params"
    src.save(file)
    dst = Params()
    heard = []
    dst.subscribe(lambda n, v: heard.append((n, v)))
    dst.load(file)
    assert dst["MPC_XY_P"] == 0.75 and dst["MIS_TAKEOFF_ALT"] == 4.0
    assert sorted(heard) == [("MIS_TAKEOFF_ALT", 4.0), ("MPC_XY_P", 0.75)]


def test_load_ignores_other_firmwares_names_comments_and_spaces(tmp_path):
    file = tmp_path / "px4.params"
    file.write_text(
        "# exported by QGroundControl\n"
        "\n"
        "1\t1\tSYS_AUTOSTART\t4001\t6\n"
        "1 1 MPC_XY_CRUISE 3.5 9\n"  # space separated, as hand-written files are
        "   # indented comment\n"
        "1\t1\tA_VERY_LONG_UNKNOWN_NAME\tnot-even-a-number\t9\n"
    )
    p = Params()
    p.load(file)
    assert p["MPC_XY_CRUISE"] == 3.5
    assert [n for n, v in p.items() if v != BY_NAME[n].default] == ["MPC_XY_CRUISE"]


@pytest.mark.parametrize(
    ("bad_line", "words"),
    [
        ("1\t1\tMPC_XY_CRUISE\t99.0\t9", "outside"),
        ("1\t1\tMPC_XY_CRUISE\tfast\t9", "not a number"),
        ("1\t1\tLOOP_HZ\t250.5\t6", "not a whole number"),
        ("1\t1\tMPC_XY_CRUISE\t1.0", "expected 5 fields"),
    ],
)
def test_malformed_file_names_the_line_and_changes_nothing(tmp_path, bad_line, words):
    state = tmp_path / "params.params"
    p = Params(state)
    p.set("MPC_XY_P", 0.5)
    saved = state.read_text()
    heard = []
    p.subscribe(lambda n, v: heard.append(n))
    file = tmp_path / "bad.params"
    file.write_text(f"# header\n1\t1\tPOS_Z_P\t1.5\t9\n{bad_line}\n1\t1\tPOS_XY_D\t1.0\t9\n")
    with pytest.raises(ParamError) as info:
        p.load(file)
    message = str(info.value)
    assert f"{file}:3:" in message
    assert words in message
    assert p["POS_Z_P"] == BY_NAME["POS_Z_P"].default  # line 2 was fine, but nothing is applied
    assert p["MPC_XY_P"] == 0.5
    assert heard == []
    assert state.read_text() == saved


def test_a_bad_state_file_boots_on_the_defaults_for_what_is_bad_and_says_so(tmp_path):
    state = tmp_path / "params.params"
    state.write_text("1\t1\tLOOP_HZ\t5\t6\n"  # out of range
                     "1\t1\tMPC_XY_CRUISE\t3.5\t9\n"  # fine
                     "garbage line\n"
                     "1\t1\tMPC_THR_MAX\t0.5\t9\n")  # in range, but below the hover thrust
    p = Params(state)
    assert p["LOOP_HZ"] == BY_NAME["LOOP_HZ"].default and p["MPC_THR_MAX"] == BY_NAME["MPC_THR_MAX"].default
    assert p["MPC_XY_CRUISE"] == 3.5
    assert len(p.warnings) == 3
    assert p.warnings[0].startswith(f"{state}:1: LOOP_HZ: 5 is outside 50..1000")
    assert p.warnings[1].startswith(f"{state}:3: expected 5 fields")
    assert p.warnings[2].startswith(f"{state}:4: MPC_THR_MAX 0.5 not loaded: the set needs MPC_THR_MIN <= ")
    assert state.read_text().count("MPC_THR_MAX") == 1  # the file is not rewritten until a change is accepted
    p.set("MPC_XY_P", 0.3)  # the first accepted change writes a whole, consistent file
    again = Params(state)
    assert again.warnings == [] and again["MPC_THR_MAX"] == BY_NAME["MPC_THR_MAX"].default
    assert again["MPC_XY_P"] == 0.3 and again["MPC_XY_CRUISE"] == 3.5


def test_an_unreadable_state_file_boots_on_every_default(tmp_path):
    state = tmp_path / "params.params"
    state.write_bytes(b"\xff\xfe\x00 not text")
    p = Params(state)
    assert p.items() == Params().items()
    assert len(p.warnings) == 1 and "cannot read it" in p.warnings[0]


# --- rules on several parameters together ----------------------------------------------------------------------


@pytest.mark.parametrize(("changes", "words"), [
    ({"MPC_THR_MAX": 0.5}, "MPC_THR_MIN <= MPC_THR_HOVER <= MPC_THR_MAX"),
    ({"MPC_THR_MIN": 0.5, "MPC_THR_HOVER": 0.45}, "MPC_THR_MIN <= MPC_THR_HOVER <= MPC_THR_MAX"),
    ({"POS_LOOP_HZ": 100}, "LOOP_HZ to be POS_LOOP_HZ times a whole number"),
    ({"LOOP_HZ": 275}, "LOOP_HZ to be POS_LOOP_HZ times a whole number"),
    ({"IMU_RATE_HZ": 200}, "LOOP_HZ to be IMU_RATE_HZ times a whole number"),
    ({"PWM_MAIN_DISARM": 1100}, "PWM_MAIN_DISARM at most PWM_MAIN_MIN"),
    ({"PCA_CH_MOT2": 0}, "four different channels"),
])
def test_a_set_that_breaks_a_rule_is_refused_and_changes_nothing(tmp_path, changes, words):
    state = tmp_path / "params.params"
    p = Params(state)
    p.set("MPC_XY_P", 0.5)
    saved = state.read_text()
    heard = []
    p.subscribe(lambda n, v: heard.append(n))
    with pytest.raises(ParamError, match="refused, the set needs") as info:
        p.set_many(changes)
    assert words in str(info.value)
    assert heard == [] and state.read_text() == saved
    assert all(p[n] == BY_NAME[n].default for n in changes)


def test_a_set_that_keeps_the_rules_may_move_several_parameters_at_once():
    p = Params()
    p.set_many({"LOOP_HZ": 500, "POS_LOOP_HZ": 100, "IMU_RATE_HZ": 500})
    p.set_many({"MPC_THR_HOVER": 0.45, "MPC_THR_MAX": 0.5})
    assert (p["LOOP_HZ"], p["MPC_THR_MAX"]) == (500, 0.5)


def test_the_defaults_keep_every_rule():
    assert Params().broken_rule(dict(Params().items())) is None


def _fail_replace(*args, **kwargs):
    raise OSError("disk pulled out")


def test_crash_during_save_keeps_the_old_file_and_leaves_no_temp(tmp_path, monkeypatch):
    state = tmp_path / "params.params"
    p = Params(state)
    p.set("MPC_XY_CRUISE", 1.5)
    before = state.read_bytes()
    monkeypatch.setattr(params_module.os, "replace", _fail_replace)
    with pytest.raises(OSError, match="disk pulled out"):
        p.set("MPC_XY_CRUISE", 2.5)
    monkeypatch.undo()
    assert state.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["params.params"]
    assert Params(state)["MPC_XY_CRUISE"] == 1.5


def test_crash_while_writing_the_temp_file_keeps_the_old_file(tmp_path, monkeypatch):
    state = tmp_path / "params.params"
    p = Params(state)
    p.set("MPC_XY_P", 0.5)
    before = state.read_bytes()

    def fsync_dies(fd):
        raise OSError("power cut")

    monkeypatch.setattr(params_module.os, "fsync", fsync_dies)
    with pytest.raises(OSError, match="power cut"):
        p.save(state)
    monkeypatch.undo()
    assert state.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["params.params"]


def test_save_replaces_atomically_from_a_temp_file_in_the_same_directory(tmp_path, monkeypatch):
    # os.replace is only atomic within one filesystem: the temp file must sit beside the target.
    state = tmp_path / "params.params"
    calls = []
    real_replace = os.replace

    def spy(src, dst):
        calls.append((Path(src), Path(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(params_module.os, "replace", spy)
    Params().save(state)
    assert len(calls) == 1
    src, dst = calls[0]
    assert dst == state and src.parent == state.parent and src != state
    assert not src.exists()


def test_a_change_the_disk_refuses_changes_nothing_in_memory(tmp_path, monkeypatch):
    store = Params(tmp_path / "p.params")
    heard = []
    store.subscribe(lambda name, value: heard.append(name))
    old = store["MC_ROLL_P"]

    def refuse(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(params_module.os, "replace", refuse)
    with pytest.raises(OSError):
        store.set("MC_ROLL_P", old + 1.0)
    assert store["MC_ROLL_P"] == old
    assert heard == []
    assert list(tmp_path.iterdir()) == []  # neither a new file nor a temp file left behind


def test_mpc_xy_p_is_px4s_speed_per_metre_and_keeps_the_papers_tilt_gain():
    """PX4's MPC_XY_P (m/s of speed asked per m of error) times our velocity gain POS_XY_D (rad per m/s) is the tilt
    per metre the paper's position PID uses: 0.25 rad/m at the defaults, to the 7 digits a float32 parameter keeps."""
    p = Params()
    spec = p.spec("MPC_XY_P")
    assert spec.unit == "1/s" and (spec.min, spec.max) == (0.0, 2.0)
    assert p["MPC_XY_P"] * p["POS_XY_D"] == pytest.approx(0.25, rel=1e-7)
    assert "POS_XY_P" not in p.names()
