"""``python -m tools.bench.bench_gym``: env steps per second, pure beside compiled. Nothing here judges a speed:
one short run in this interpreter (``--one``) counts its steps and episodes and says which build it measured."""

from __future__ import annotations

import math

import pytest

import autopilot.vehicle
from tools.bench import bench_gym

COMPILED_BUILD = (autopilot.vehicle.__file__ or "").endswith(".so")


def test_one_run_counts_its_steps_and_episodes_and_names_its_build():
    r = bench_gym.measure("pyquad/Hover-v0", steps=30)
    assert r["build"] == ("compiled" if COMPILED_BUILD else "pure")
    assert r["steps"] == 30 and r["episodes"] == 1
    for key in ("steps_per_s", "x_real_time", "cpu_us_per_step", "reset_ms"):
        assert math.isfinite(r[key]) and r[key] > 0.0, key
    assert r["x_real_time"] == pytest.approx(r["steps_per_s"] / 50.0, rel=1e-12)  # the task's 50 Hz action rate
