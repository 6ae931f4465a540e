"""``python -m tools.bench --json FILE``: the table as JSON, checked on a short run (two sections, one repeat).
Nothing here judges a speed; the test checks the document's shape and that its figures are the table's."""

from __future__ import annotations

import json
import re

import pytest

from tools.bench import __main__ as bench


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "bench.json"
    argv = ["--quick", "--repeats", "1", "--sections", "1,3", "--json", str(path)]
    assert bench.main(argv) == 0
    return argv, json.loads(path.read_text())


def test_the_document_says_what_ran_where_and_on_which_commit(short_run):
    argv, doc = short_run
    assert doc["schema"] == "pyquad-bench/1"
    assert doc["command"] == "python -m tools.bench " + " ".join(argv)
    assert re.fullmatch(r"[0-9a-f]{40}(-dirty)?", doc["commit"])
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", doc["date_utc"])
    machine = doc["machine"]
    assert isinstance(machine["cpu_count"], int) and machine["cpu_count"] >= 1
    assert re.fullmatch(r"3\.\d+\.\d+", machine["python"])
    assert isinstance(machine["load_average_1m"], float)
    assert doc["repeats"] == 1 and doc["quick"] is True and doc["duration_s"] > 0


def test_every_row_has_its_figures_and_unit(short_run):
    _argv, doc = short_run
    rows = doc["rows"]
    assert {r["section"] for r in rows} == {"1", "3"}  # only the sections asked for
    for r in rows:
        assert set(r) == {"section", "name", "median", "best", "unit", "note", "key"}
        assert isinstance(r["name"], str) and r["name"]
        assert isinstance(r["median"], float) and r["median"] > 0
        assert isinstance(r["best"], float) and r["best"] > 0
        assert isinstance(r["unit"], str)


def test_the_summary_has_the_headline_figures_measured_in_this_run(short_run):
    _argv, doc = short_run
    summary = doc["summary"]
    assert set(summary) == {"vehicle_step_median_us", "sil_rtf", "jsbsim_rtf", "sil_over_jsbsim"}
    assert summary["vehicle_step_median_us"]["unit"] == "us/call"
    assert summary["sil_rtf"]["unit"] == summary["jsbsim_rtf"]["unit"] == "x real time"
    # The ratio is of the two speeds measured in the same run (one repeat: median and best are that run's).
    ratio = summary["sil_rtf"]["median"] / summary["jsbsim_rtf"]["median"]
    assert summary["sil_over_jsbsim"]["median"] == pytest.approx(ratio, rel=1e-9)
    assert 0.0 < ratio < 1.0  # the SIL steps JSBSim and does more: never faster than JSBSim alone
    by_key = {r["key"]: r for r in doc["rows"] if r["key"]}
    assert by_key["sil_rtf"]["median"] == summary["sil_rtf"]["median"]


def test_an_unknown_section_is_a_usage_error(tmp_path):
    with pytest.raises(SystemExit) as e:
        bench.main(["--sections", "1,12", "--json", str(tmp_path / "x.json")])
    assert e.value.code == 2
    assert not (tmp_path / "x.json").exists()
