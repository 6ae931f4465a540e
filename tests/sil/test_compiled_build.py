"""The optional compiled build (``python -m tools.build_compiled``, mypyc over the same sources into build/compiled)
flies the seeded square bit-identically to the pure-Python stack, and seeded Gymnasium episodes (whose resets
unpickle a snapshot of the flight stack) give the same observations: the two runs are subprocesses, one with the
build on PYTHONPATH and one without.

Skipped when no current build exists (a developer's worktree); CI builds it and sets PYQUAD_REQUIRE_COMPILED=1, so
that a missing or stale build fails there instead.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tools.build_compiled import DEFAULT_OUT, stale

ROOT = Path(__file__).resolve().parents[2]
_why = stale(DEFAULT_OUT)
if _why and os.environ.get("PYQUAD_REQUIRE_COMPILED") == "1":
    raise RuntimeError(f"PYQUAD_REQUIRE_COMPILED=1 but {_why}")
# Only where the optional build is absent or stale (a developer's worktree without it): the reason names the
# command that builds it, and CI, which builds it first, runs these tests (and with PYQUAD_REQUIRE_COMPILED=1 a
# missing build fails instead of skipping).
pytestmark = pytest.mark.skipif(_why is not None, reason=f"{_why}: the optional compiled build; CI builds and runs it")


def _run(compiled: bool, *args: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if compiled:
        env["PYTHONPATH"] = str(DEFAULT_OUT)
    done = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.strip()


def test_the_build_on_pythonpath_is_what_imports_and_without_it_the_sources_are():
    probe = ("import autopilot.vehicle, autopilot.control.rate, autopilot.runtime.sil; "
             "print(autopilot.vehicle.__file__); print(autopilot.control.rate.__file__); "
             "print(autopilot.runtime.sil.__file__)")
    vehicle, rate, sil = _run(True, "-c", probe).splitlines()
    assert vehicle.startswith(str(DEFAULT_OUT)) and vehicle.endswith(".so")
    assert rate.startswith(str(DEFAULT_OUT)) and rate.endswith(".so")
    assert sil == str(DEFAULT_OUT / "autopilot" / "runtime" / "sil.py")  # not compiled: interpreted from the copy
    pure = _run(False, "-c", probe).splitlines()
    assert pure == [str(ROOT / "autopilot" / p) for p in ("vehicle.py", "control/rate.py", "runtime/sil.py")]


@pytest.mark.parametrize("args", [(), ("--seed", "3", "--profile", "gps")], ids=["seed0-mocap", "seed3-gps"])
def test_the_compiled_stack_flies_the_seeded_square_to_the_bit(args):
    pure = _run(False, "-m", "tools.trajectory_hash", *args)
    compiled = _run(True, "-m", "tools.trajectory_hash", *args)
    assert "ticks, sha256 " in pure
    assert compiled == pure


@pytest.mark.parametrize("task", ["pyquad/Hover-v0", "pyquad/HoverTorque-v0"])
def test_seeded_gym_episodes_give_the_same_observations_compiled_to_the_bit(task):
    """Two seeds, each from a reset (the snapshot restored), 250 steps each: every observation, reward and end."""
    pure = _run(False, "-m", "tools.gym_hash", "--task", task, "--seeds", "0,1", "--steps", "250")
    compiled = _run(True, "-m", "tools.gym_hash", "--task", task, "--seeds", "0,1", "--steps", "250")
    assert f"{task} seeds 0,1: 500 steps, sha256 " in pure  # both episodes flew their 250 steps
    assert compiled == pure
