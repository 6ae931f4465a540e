"""``autopilot campaign compare DIR_A DIR_B``: two folders of one spec, row for row (the machine's times aside), and
each one's runs per CPU-hour; journals written here as the campaign writes them (a header, one JSON row a line)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from autopilot.cli.main import main
from autopilot.runtime.campaign import Comparison, cpu_throughput, read_journal
from autopilot.runtime.campaign_spec import SpecError


def row(run: int, **changes: object) -> dict:
    r = {"run": run, "seed": run, "outcome": "completed", "track_xy_rms_m": 0.1 + run / 1000, "touchdown_max_m_s":
         math.nan, "truth_sha256": f"{run:064x}", "wall_time_s": 1.0, "cpu_time_s": 0.9}
    r.update(changes)
    return r


def journal(folder: Path, rows: list[dict], digest: str = "abc", cut: str = "") -> Path:
    folder.mkdir()
    header = {"campaign": "c", "spec_sha256": digest, "runs": 4}
    # NaN as the campaign's json.dumps writes it (NaN, not valid JSON but what json.loads reads back)
    (folder / "journal.jsonl").write_text("".join(json.dumps(x) + "\n" for x in [header, *rows]) + cut)
    return folder


def test_the_same_rows_with_other_machine_times_are_the_same(tmp_path, capsys):
    a = journal(tmp_path / "pool", [row(k) for k in range(4)])
    b = journal(tmp_path / "ray", [row(k, wall_time_s=3.0, cpu_time_s=1.8) for k in (3, 1, 0, 2)],
                cut='{"run": 5, "se')  # a last line cut by a kill: left out
    assert main(["campaign", "compare", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert "the same 4 rows, run for run" in out
    assert f"{a}: 4 of 4 runs; 4 s of CPU in its runs, 4000 runs per CPU-hour" in out  # 3600 x 4 / 3.6
    assert f"{b}: 4 of 4 runs; 7 s of CPU in its runs, 2000 runs per CPU-hour" in out


def test_a_differing_column_or_a_missing_run_is_told_and_fails(tmp_path, capsys):
    a = journal(tmp_path / "a", [row(k) for k in range(4)])
    b = journal(tmp_path / "b", [row(0), row(1, track_xy_rms_m=0.5, truth_sha256="f" * 64), row(2)])
    assert main(["campaign", "compare", str(a), str(b)]) == 1
    err = capsys.readouterr().err
    assert "  run 1: track_xy_rms_m, truth_sha256 differ" in err
    assert f"  only {a} has runs 3" in err
    assert "NOT the same: 1 of 3 common runs differ" in err
    c = Comparison(read_journal(a)[1], read_journal(b)[1])
    assert not c.identical and c.only_a == [3] and c.only_b == [] and list(c.differ) == [1]


def test_another_spec_or_no_journal_is_refused(tmp_path, capsys):
    a = journal(tmp_path / "a", [row(0)])
    b = journal(tmp_path / "b", [row(0)], digest="other")
    assert main(["campaign", "compare", str(a), str(b)]) == 1
    assert "hold different campaigns" in capsys.readouterr().err
    with pytest.raises(SpecError, match="no campaign journal"):
        read_journal(tmp_path / "nowhere")


def test_cpu_throughput_leaves_out_runs_without_a_time():
    assert cpu_throughput([row(0, cpu_time_s=1.0), row(1, cpu_time_s=math.nan), row(2, cpu_time_s=2.0)]) == (
        2, 3.0, 2400.0)
