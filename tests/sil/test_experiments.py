"""The paper's five experiments, end to end as ``python -m tools.experiments`` runs them: every PNG and
both tables are written, and every experiment meets the issue's "must" with Madgwick in the loop."""

from __future__ import annotations

import json

from tools.experiments.__main__ import main
from tools.experiments.paper import EXPERIMENTS, TARGETS


def test_experiments_write_plots_and_tables_and_meet_every_must(tmp_path):
    assert main(["--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "results.json").read_text())
    assert [r["experiment"] for r in rows] == list(EXPERIMENTS)
    for r in rows:
        unit, paper, must, goal = TARGETS[r["experiment"]]
        assert r["unit"] == unit and r["must"] == must
        assert 0.0 <= r["steady_state_error"] < must, r
        assert r["pass"] is True
    square = next(r for r in rows if r["experiment"] == "square_trajectory")
    assert square["max_cross_track_m"] == square["steady_state_error"]
    for name in EXPERIMENTS:
        for suffix in ("", "_gps", "_wind"):
            png = tmp_path / f"{name}{suffix}.png"
            assert png.stat().st_size > 10_000, png  # a drawn figure, not an empty canvas
    md = (tmp_path / "results.md").read_text()
    assert "gps, no wind" in md and "3 m/s wind" in md
    tables = json.loads((tmp_path / "results_tables.json").read_text())
    assert len(tables["gps, no wind (no thresholds yet)"]) == len(EXPERIMENTS)
