"""Campaigns end to end in lockstep SIL: the shipped example on the process pool (the CLI) and on a local Ray with the
same rows, a replay that reflies a run to the bit with its flight log, a kill -9 of the CLI mid-campaign that the
next start resumes, and runs that raise or kill their worker recorded while the campaign goes on."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autopilot.runtime import campaign
from autopilot.runtime.campaign import SIL_KEYWORDS, fly_row, replay, run_campaign, same_row
from autopilot.runtime.campaign_spec import SpecError, load_spec
from tools.trajectory_hash import SQUARE, fingerprint

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "campaign.toml"
HOP = Path(__file__).resolve().parent / "campaign_hop.txt"


def _autopilot(*args: str, timeout: float = 600.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "autopilot", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


def _journal(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()[1:]]


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """The shipped example (two attitude estimators x four seeds of the paper's square) flown by the CLI on a 2-worker
    pool."""
    out = tmp_path_factory.mktemp("example")
    r = _autopilot("campaign", "run", str(EXAMPLE), "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stderr
    return out, r


def test_the_example_flies_its_eight_squares_on_the_pool_and_writes_rows_report_and_plots(example):
    import pyarrow.parquet as pq

    out, r = example
    rows = _journal(out)
    assert sorted(row["run"] for row in rows) == list(range(8))
    assert {row["outcome"] for row in rows} == {"completed"}
    for row in rows:
        assert row["targets_reached"] == 5  # the square's five waypoints, each reached
        times = json.loads(row["target_times_s"])
        assert times == sorted(times) and times[-1] < row["sim_time_s"]
        assert 0.05 < row["track_xy_rms_m"] < 1.0 and row["track_xy_max_m"] < 2.0
        assert row["pos_est_err_max_m"] < 0.2  # motion capture
        assert row["att_est_err_max_rad"] < math.radians(10.0)
        assert not row["vehicle_crashed"] and row["failsafes"] == 0 and 0.0 < row["touchdown_max_m_s"] < 1.5
    # Each seed flew twice, once per estimator, and the plug-in really flew: the two flights of a seed differ.
    by_seed = {}
    for row in rows:
        by_seed.setdefault(row["seed"], {})[row["plugin.attitude_estimator"]] = row["truth_sha256"]
    assert sorted(by_seed) == [0, 1, 2, 3]
    assert all(set(f) == {"madgwick", "mahony"} and f["madgwick"] != f["mahony"] for f in by_seed.values())
    # The progress bar: runs, rate and ETA on stderr, one line per run when stderr is no terminal.
    progress = [line for line in r.stderr.splitlines() if "/8 runs" in line]
    assert progress[-1].startswith("[" + "#" * 30 + "] 8/8 runs") and "runs/s" in progress[-1] and "ETA" in progress[-1]
    # Parquet and CSV hold the journal's rows, column for column, by run index.
    table = pq.read_table(out / "runs.parquet").to_pylist()
    by_run = sorted(rows, key=lambda row: row["run"])
    assert [same_row(a, b) for a, b in zip(table, by_run, strict=True)] == [[]] * 8
    assert [a["wall_time_s"] for a in table] == [b["wall_time_s"] for b in by_run]
    csv_lines = (out / "runs.csv").read_text().splitlines()
    assert len(csv_lines) == 9 and csv_lines[0].split(",")[:3] == ["run", "scenario", "seed"]
    column = csv_lines[0].split(",").index("track_xy_rms_m")
    assert float(csv_lines[1].split(",")[column]) == by_run[0]["track_xy_rms_m"]  # repr: the same float
    report = (out / "report.md").read_text()
    assert "8 runs: 8 completed, 0 failed, 0 crashed" in report
    assert "| plugin.attitude_estimator | mahony | 4 | 100.0 % |" in report
    assert "## Worst runs by track_xy_max_m" in report
    for png in ("metrics.png", "success_by_factor.png", "worst_runs.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"]({png})" in report


def test_a_run_of_the_example_is_the_flight_of_the_trajectory_hash_and_its_replay_is_the_same_row(example, tmp_path):
    out, _ = example
    spec = load_spec(EXAMPLE, SIL_KEYWORDS)
    row0 = next(row for row in _journal(out) if row["run"] == 0)  # seed 0, madgwick (the default), mocap, legacy
    assert row0["truth_sha256"].startswith(fingerprint(0, "mocap", SQUARE)[1])
    # The CLI's replay flies it again, compares with the campaign's row and says so.
    r = _autopilot("campaign", "replay", str(EXAMPLE), "--run", "0", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "the campaign's row, every column but the machine's wall_time_s and cpu_time_s identical" in r.stdout
    assert f"  truth_sha256: {row0['truth_sha256']!r}" in r.stdout
    from pyulog import ULog

    (log,) = list((out / "replay-0" / "log").rglob("*.ulg"))
    assert f"flight log: {log}" in r.stdout
    ulog = ULog(str(log))
    truth = ulog.get_dataset("sim_truth").data
    assert len(truth["timestamp"]) > 1000 and ulog.initial_parameters["ATT_BETA"] == pytest.approx(0.015)
    with pytest.raises(SpecError, match="run 8 does not exist"):
        replay(spec, 8, tmp_path)


def test_the_example_on_a_local_ray_gives_the_pools_rows(example, tmp_path):
    out, _ = example
    spec = load_spec(EXAMPLE, SIL_KEYWORDS)
    rows = run_campaign(spec, tmp_path, workers=2, executor="ray", progress=io.StringIO())
    pool = sorted(_journal(out), key=lambda row: row["run"])
    assert [row["run"] for row in rows] == list(range(8))
    assert [same_row(a, b) for a, b in zip(rows, pool, strict=True)] == [[]] * 8
    assert (tmp_path / "runs.parquet").exists() and (tmp_path / "report.md").exists()
    # The CLI's check of the same: what the README tells a newcomer to run after the two campaigns.
    r = _autopilot("campaign", "compare", str(out), str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "the same 8 rows, run for run, every column but the machine's wall_time_s and cpu_time_s" in r.stdout


def _hop_spec(tmp_path: Path, seeds: int) -> Path:
    spec = tmp_path / "hop.toml"
    spec.write_text(f'scenario = "{HOP}"\nseed = {{ start = 0, count = {seeds} }}\n')
    return spec


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def test_a_campaign_killed_with_sigkill_resumes_where_it_stopped(tmp_path):
    spec_file, out = _hop_spec(tmp_path, 4), tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "autopilot", "campaign", "run", str(spec_file), "--out", str(out),
                             "--workers", "1"], cwd=REPO, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stderr, selectors.EVENT_READ)
        deadline, seen = time.monotonic() + 300.0, ""
        while "1/4 runs" not in seen:
            assert time.monotonic() < deadline, f"no run within 300 s: {seen!r}"
            if sel.select(timeout=1.0):
                line = proc.stderr.readline()
                assert line, f"the campaign ended before it was killed: {seen!r}"
                seen += line
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=10) == -signal.SIGKILL
        # Its pool's worker notices and ends too (it would otherwise wait for work forever).
        deadline = time.monotonic() + 30.0
        while _group_alive(proc.pid):
            assert time.monotonic() < deadline, "the pool's worker outlived the killed campaign by 30 s"
            time.sleep(0.2)
    finally:
        with contextlib.suppress(ProcessLookupError):  # whatever is left if an assertion failed
            os.killpg(proc.pid, signal.SIGKILL)
        proc.stderr.close()
    before = _journal(out)
    assert 1 <= len(before) < 4 and not (out / "runs.csv").exists()
    r = _autopilot("campaign", "run", str(spec_file), "--out", str(out), "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert r.stderr.splitlines()[0].startswith(f"[{'#' * (30 * len(before) // 4)}{'.' * (30 - 30 * len(before) // 4)}] "
                                               f"{len(before)}/4 runs")
    after = _journal(out)
    assert after[:len(before)] == before  # append-only: the old rows untouched
    assert sorted(row["run"] for row in after) == list(range(4))  # each run once
    assert {row["outcome"] for row in after} == {"completed"}
    spec = load_spec(spec_file, SIL_KEYWORDS)
    assert same_row(fly_row(spec.runs[3]), next(row for row in after if row["run"] == 3)) == []
    assert len((out / "runs.csv").read_text().splitlines()) == 5


def _raise_on_seed_0(run, log_dir=None):
    if run.values["seed"] == 0:
        raise ZeroDivisionError("a plug-in divided by zero")
    return _real_fly(run, log_dir)


def _die_on_seed_0(run, log_dir=None):
    if run.values["seed"] == 0:
        os._exit(3)
    return _real_fly(run, log_dir)


_real_fly = campaign._fly


@pytest.mark.parametrize("fly, why", [(_raise_on_seed_0, "ZeroDivisionError: a plug-in divided by zero"),
                                      (_die_on_seed_0, "the worker process died")])
def test_a_run_that_raises_or_kills_its_worker_is_a_crashed_row_and_the_campaign_goes_on(tmp_path, monkeypatch, fly,
                                                                                        why):
    monkeypatch.setattr(campaign, "_fly", fly)  # a forked pool inherits it
    spec = load_spec(_hop_spec(tmp_path, 2), SIL_KEYWORDS)
    rows = run_campaign(spec, tmp_path / "out", workers=1, progress=io.StringIO(), mp_context="fork")
    assert [row["outcome"] for row in rows] == ["crashed", "completed"]
    assert why in rows[0]["error"] and math.isnan(rows[0]["track_xy_rms_m"])
    if fly is _raise_on_seed_0:
        assert rows[0]["error"].startswith("Traceback (most recent call last)")
    assert rows[1]["targets_reached"] == 1
    report = (tmp_path / "out" / "report.md").read_text()
    assert "2 runs: 1 completed, 0 failed, 1 crashed" in report and "## Runs that did not complete" in report


def test_a_scenario_that_fails_is_a_failed_row_with_its_line(tmp_path):
    scenario = tmp_path / "short.txt"
    scenario.write_text("wait prearm 10\narm\ntakeoff 1.5\nwait mode LAND 2\n")
    spec = tmp_path / "s.toml"
    spec.write_text(f'scenario = "{scenario}"\n')
    (row,) = run_campaign(load_spec(spec, SIL_KEYWORDS), tmp_path / "out", workers=1,
                          progress=io.StringIO(), mp_context="fork")
    assert row["outcome"] == "failed"
    assert row["error"].startswith(f"{scenario}:4: wait mode LAND 2: not true after 2 s")
    assert row["sim_time_s"] == pytest.approx(3.0, abs=0.1)  # the failure's time: 1 s to arm, 2 s of waiting


def test_a_bad_spec_an_airframe_name_or_a_plug_in_is_one_line_and_a_non_zero_exit(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(f'scenario = "{HOP}"\nseed = [0, 1]\nairframe.mass_scale = [0.9, 1.1]\n')
    r = _autopilot("campaign", "run", str(spec), "--out", str(tmp_path / "out"), timeout=60.0)
    assert r.returncode == 1 and r.stdout == ""
    assert r.stderr.startswith(f"autopilot: {spec}:3: airframe.mass_scale: airframe: unknown name 'mass_scale'")
    assert len(r.stderr.splitlines()) == 1
    spec.write_text(f'scenario = "{HOP}"\nplugin.attitude_estimator = ["madgwick", "kalmann"]\n')
    r = _autopilot("campaign", "run", str(spec), "--out", str(tmp_path / "o"), timeout=60)
    assert r.returncode == 1 and len(r.stderr.splitlines()) == 1
    assert r.stderr.startswith(f"autopilot: {spec}:2: plugin.attitude_estimator: ") and "kalmann" in r.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "o").exists()  # nothing flown, nothing written


def test_an_airframe_factor_flies_the_heavier_vehicle(tmp_path):
    spec = tmp_path / "a.toml"
    spec.write_text(f'scenario = "{HOP}"\nairframe.mass = [1.5, 1.8]\n')
    rows = run_campaign(load_spec(spec, SIL_KEYWORDS), tmp_path / "out", workers=1, progress=io.StringIO(),
                        mp_context="fork")
    assert [row["airframe.mass"] for row in rows] == [1.5, 1.8]
    assert {row["outcome"] for row in rows} == {"completed"}
    # The same seed and scenario on another airframe is another flight (the controller is not told of it).
    assert rows[0]["truth_sha256"] != rows[1]["truth_sha256"]
