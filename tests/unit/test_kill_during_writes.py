"""Nothing persisted is ever half-written: a process that writes parameters and a mission file over and over is
killed (SIGKILL, no clean-up) at 200 random moments, and every restart finds the old state or the new, whole."""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from autopilot.core.params import Params

REPO = Path(__file__).resolve().parents[2]
KILLS = 200

WRITER = r"""
import json, sys
from pathlib import Path
from autopilot.core.params import Params, atomic_write_text
state = Path(sys.argv[1])
p = Params(state / "params.params")
k = int(p["SDLOG_DIRS_MAX"])
print("ready", flush=True)
while True:
    k += 1
    # Two values that must travel together in one file: the file is whole only if they agree.
    p.set_many({"SDLOG_DIRS_MAX": k % 1000, "MPC_XY_CRUISE": 1.0 + (k % 1000) / 100.0})
    items = [{"seq": i, "x_m": float(k), "y_m": float(i)} for i in range(1 + k % 40)]
    atomic_write_text(state / "mission.json", json.dumps({"k": k, "count": len(items), "items": items}))
"""


def check_whole(state: Path) -> tuple[int, int]:
    if not (state / "params.params").exists():
        return -1, -1  # killed before its first write finished: the old state is no file, and none is there
    params = Params(state / "params.params")
    assert params.warnings == [], params.warnings
    k = int(params["SDLOG_DIRS_MAX"])
    assert abs(params["MPC_XY_CRUISE"] - (1.0 + k / 100.0)) < 1e-9, "params from two different writes"
    mission = state / "mission.json"
    if not mission.exists():
        return k, -1
    doc = json.loads(mission.read_text())
    assert doc["count"] == len(doc["items"]) and all(i["x_m"] == doc["k"] for i in doc["items"])
    return k, doc["k"]


def test_every_restart_after_a_kill_finds_a_whole_state(tmp_path):
    rng = random.Random(1)
    seen = set()
    for _ in range(KILLS):
        proc = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path)], cwd=REPO, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
            time.sleep(rng.uniform(0.0, 0.03))  # somewhere inside a write, or between two
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
        seen.add(check_whole(tmp_path))
        for stale in tmp_path.glob(".*.tmp"):  # a killed writer's temp file: never read, safe to sweep
            stale.unlink()
    assert len(seen) > KILLS // 2, "the kills must land at many different points of the writes"
