"""Accuracy as a distribution (issue 11 items 6-7): the altitude hold on 8 seeds with the datasheet sensors through
the product's own ground calibrations, on a pool of 2, as ``python -m tools.experiments --seeds`` flies them; and a
forked flight (one calibration per seed) is the same flight, bit for bit, as calibrating before it.

The altitude hold because it is the cheapest flight and its must holds with a margin on every seed (0.011-0.014 m
against the paper's 0.05 m, seeds 0-7); the other four meet theirs over these seeds too since the magnetometer
calibration measures the gyro's scale (the angle step closest: p95 0.34 deg against 0.35; see the README).
The gyro-scale calibration itself has its own test (tests/sil/test_gyro_scale_calibration.py). The cost is the
calibrations (about 4.5 s of CPU a seed), not the flights (about 1 s)"""

from __future__ import annotations

import csv
import json

import pytest

from tools.experiments import paper
from tools.experiments.__main__ import main
from tools.experiments.seeds import LIMITS

SEEDS = list(range(8))


@pytest.fixture(scope="module")
def distribution(tmp_path_factory):
    out = tmp_path_factory.mktemp("seeds")
    code = main(["--seeds", "0:8", "--out", str(out), "--workers", "2", "--configs", "mocap",
                 "--experiments", "altitude_hold"])
    return code, out


def test_eight_calibrated_seeds_beat_the_paper_on_the_altitude_hold(distribution):
    code, out = distribution
    assert code == 0  # every p95 within its must
    results = json.loads((out / "results.json").read_text())
    assert results["grade"] == "calibrated" and results["seeds"] == SEEDS
    s = results["experiments"]["altitude_hold"]
    unit, ref, must, goal = LIMITS["altitude_hold"]
    assert (s["unit"], s["paper"], s["must"], s["goal"]) == (unit, ref, must, goal)
    assert s["runs"] == 8 and s["failed"] == 0
    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert sorted(int(r["seed"]) for r in rows) == SEEDS
    errors = {int(r["seed"]): float(r["error"]) for r in rows}
    assert s["worst"] == max(errors.values()) and errors[s["worst_seed"]] == s["worst"]
    assert s["median"] <= s["p95"] <= s["worst"]
    assert s["p95"] < must, s  # 0.05 m, the paper's figure
    assert all(float(r["calibration_cpu_s"]) > 0.5 for r in rows)  # each seed really calibrated
    assert (out / "distribution_mocap.png").stat().st_size > 10_000


def test_a_forked_flight_is_the_flight_that_calibrated_itself(distribution):
    _, out = distribution
    rows = {int(r["seed"]): r for r in csv.DictReader((out / "runs.csv").open())}
    inline = paper.run_altitude_hold(seed=3, sensors="calibrated")  # a fresh Sil: calibrates, then flies
    assert float(rows[3]["error"]) == inline.figures["steady_state_error"]
