"""examples/simple_attitude, as its README walks a newcomer through it: installed as a package of its own, flown
through ``autopilot sil --plugin attitude_controller=simple``, compared with the built-in controller by
``python -m tools.experiments --attitude-controller euler,simple`` -- each step a real subprocess, the numbers
checked.

The install: the example's files laid out in a temporary directory exactly as ``pip install --target`` lays out a
pure-Python package (the package, and a ``<name>-<version>.dist-info`` with METADATA and entry_points.txt made from
its pyproject.toml), then put on PYTHONPATH. Not pip itself: building offline without build isolation needs the
``wheel`` package, which the test environment does not have, and with isolation pip would go to an index. The
test environment is not modified: the test process never sees the plug-in.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "simple_attitude"
SQUARE = REPO / "tools" / "scenarios" / "square.txt"


def install_into(target: Path, project: Path) -> str:
    """What ``pip install --no-deps --target TARGET PROJECT`` leaves for a pure package; returns the dist name."""
    meta = tomllib.loads((project / "pyproject.toml").read_text())
    p = meta["project"]
    for package in meta["tool"]["setuptools"]["packages"]:
        shutil.copytree(project / package, target / package)
    info = target / f"{p['name'].replace('-', '_')}-{p['version']}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {p['name']}\nVersion: {p['version']}\n")
    groups = p.get("entry-points", {})
    (info / "entry_points.txt").write_text("".join(
        f"[{group}]\n" + "".join(f"{name} = {value}\n" for name, value in eps.items()) + "\n"
        for group, eps in groups.items()))
    return p["name"]


def run(args, tmp_path, target, timeout_s=300.0):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(target), str(REPO)])
    env["XDG_STATE_HOME"] = str(tmp_path / "xdg")
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=timeout_s,
                          cwd=REPO)


def installed_here() -> set[str]:
    return {ep.name for ep in importlib.metadata.entry_points(group="pyquad.attitude_controller")}


def test_the_example_installs_flies_and_compares_with_the_built_in(tmp_path):
    assert "simple" not in installed_here()
    target = tmp_path / "site"
    target.mkdir()
    assert install_into(target, EXAMPLE) == "pyquad-simple-attitude"

    # The README's second step: fly it.
    r = run(["-m", "autopilot", "sil", "--plugin", "attitude_controller=simple", "--scenario", str(SQUARE),
             "--speed", "max", "--no-mavlink", "--profile", "mocap", "--sensors", "legacy", "--state-dir",
             str(tmp_path / "state")], tmp_path, target)
    assert r.returncode == 0, r.stderr
    assert "] Plug-in attitude_controller: simple" in r.stdout
    m = re.search(r"scenario done at [\d.]+ s: position N (-?[\d.]+) E (-?[\d.]+) D (-?[\d.]+) m", r.stdout)
    assert m, r.stdout[-2000:]
    n, e, d = map(float, m.groups())
    assert abs(n - 2.0) < 0.3 and abs(e - 2.0) < 0.3 and abs(d) < 0.05

    # The third: compare it with the built-in one on the same seeds.
    out = tmp_path / "compare"
    r = run(["-m", "tools.experiments", "--out", str(out), "--attitude-controller", "euler,simple", "--seeds", "0,1",
             "--experiments", "roll_angle_step,square_trajectory"], tmp_path, target, timeout_s=600.0)
    assert r.returncode == 0, r.stderr
    rows = {(row["experiment"], row["plugin"]): row for row in json.loads((out / "comparison.json").read_text())}
    assert set(rows) == {(x, p) for x in ("roll_angle_step", "square_trajectory") for p in ("euler", "simple")}
    for row in rows.values():
        assert row["seeds"] == [0, 1] and len(row["per_seed"]) == 2
    # The small-angle law flies these as well as the exact one (measured: roll step 0.10-0.25 deg for both,
    # square 0.13-0.15 m against 0.13-0.14 m): within the paper's "must" and 0.25 m.
    assert rows[("roll_angle_step", "simple")]["worst_error"] < 0.35
    assert rows[("square_trajectory", "simple")]["worst_error"] < 0.25
    assert rows[("roll_angle_step", "euler")]["worst_error"] < 0.35
    md = (out / "comparison.md").read_text()
    assert "| roll_angle_step | simple |" in md and "| roll_angle_step | euler |" in md

    # The fourth: the campaign, as the README's spec flies it, on two of its 500 seeds (same file, seed line cut).
    spec = (EXAMPLE / "campaign.toml").read_text()
    assert "seed = { start = 0, count = 500 }" in spec and 'plugin.attitude_controller = ["euler", "simple"]' in spec
    small = EXAMPLE / f".test-campaign-{os.getpid()}.toml"  # beside the original: its scenario path is relative
    small.write_text(spec.replace("seed = { start = 0, count = 500 }", "seed = [0, 1]"))
    try:
        r = run(["-m", "autopilot", "campaign", "run", str(small), "--out", str(tmp_path / "campaign"),
                 "--workers", "2"], tmp_path, target, timeout_s=600.0)
    finally:
        small.unlink()
    assert r.returncode == 0, r.stderr
    runs = [json.loads(line) for line in (tmp_path / "campaign" / "journal.jsonl").read_text().splitlines()[1:]]
    assert sorted((row["seed"], row["plugin.attitude_controller"]) for row in runs) == [
        (0, "euler"), (0, "simple"), (1, "euler"), (1, "simple")]
    for row in runs:
        assert row["outcome"] == "completed" and row["targets_reached"] == 5 and row["track_xy_max_m"] < 2.0
    # The campaign's cross-track includes the square's corners (0.8 m with the built-in controller): the example's
    # law flies the same track, seed for seed, within 0.2 m of it.
    track = {(row["seed"], row["plugin.attitude_controller"]): row["track_xy_max_m"] for row in runs}
    assert all(abs(track[(seed, "simple")] - track[(seed, "euler")]) < 0.2 for seed in (0, 1)), track
    assert "| plugin.attitude_controller | simple | 2 | 100.0 % |" in (tmp_path / "campaign" / "report.md").read_text()
    assert "simple" not in installed_here()  # the test environment never had it
