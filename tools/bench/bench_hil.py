"""HIL speed on loopback: the step round trip between the simulator and the autopilot, and the largest lockstep
rate the pair sustains.

The simulator (``HilSimulator``, the same code ``autopilot sim`` runs) steps in this process as fast as the
autopilot answers (``--speed max``); the autopilot is ``autopilot hil`` in a process of its own, as on the Pi,
hovering at 2.5 m in HOLD (a scenario), no ground-station link. After a warm-up (take-off to the hold), each
window of ``steps`` steps gives:

- the round trip per step, measured at the simulator: HIL_SENSOR (and the step's other messages) sent ->
  the HIL_ACTUATOR_CONTROLS answering it received, i.e. both network legs and the autopilot's whole tick;
  median and 99th percentile;
- the lockstep rate: steps / wall second, which includes the simulator's own step (JSBSim, sensor models,
  encoding); as a real-time factor at the simulator's 250 Hz (LOOP_HZ's default).

    python -m tools.bench.bench_hil        (this table alone; ``python -m tools.bench`` has it as section 7)
"""

from __future__ import annotations

import math
import os
import socket
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import NamedTuple

from autopilot.hil.link import HilStats, percentile
from autopilot.hil.transport import HilSocket
from autopilot.sim.hil_simulator import HilSimulator

REPO = Path(__file__).resolve().parents[2]
RATE_HZ = 250
HOVER = "wait prearm 10\narm\ntakeoff 2.5\nwait mode HOLD 20\nsleep 1000000\n"
WARM_UP_S = 6.0  # simulated: gyro calibration, take-off, settled in the hold


class Window(NamedTuple):
    rtt_median_s: float
    rtt_p99_s: float
    steps_per_s: float


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _autopilot(url: str, scenario: Path, state: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen([sys.executable, "-m", "autopilot", "hil", "--sim", url, "--no-mavlink", "--quiet",
                             "--scenario", str(scenario), "--state-dir", str(state)],
                            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def measure(transport: str, windows: int, steps: int) -> list[Window]:
    """``windows`` measurements of ``steps`` lockstep steps each, over ``transport`` ('tcp' or 'udp')."""
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "hover.txt"
        scenario.write_text(HOVER)
        if transport == "tcp":
            listener = HilSocket.tcp_listen("127.0.0.1", 0)
            proc = _autopilot(f"tcp:127.0.0.1:{listener.getsockname()[1]}", scenario, Path(tmp) / "state")
            try:
                conn = HilSocket.tcp_accept(listener, 60.0)
            finally:
                listener.close()
            if conn is None:
                proc.kill()
                raise RuntimeError("autopilot hil did not connect within 60 s")
        else:
            port = _free_udp_port()
            proc = _autopilot(f"udp:127.0.0.1:{port}", scenario, Path(tmp) / "state")
            conn = HilSocket.udp_to("127.0.0.1", port)
        try:
            sim = HilSimulator(conn, rate_hz=RATE_HZ, timeout_s=10.0, log=lambda s: print(s, file=sys.stderr))
            sim.run(math.inf, WARM_UP_S)
            out = []
            for _ in range(windows):
                sim.stats = stats = HilStats()
                start = sim._wall()
                sim.run(math.inf, steps / RATE_HZ)
                wall = sim._wall() - start
                rtt = list(stats.round_trip_s)
                out.append(Window(percentile(rtt, 0.5), percentile(rtt, 0.99), stats.steps / wall))
            return out
        finally:
            conn.close()
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


def rows(repeats: int = 7, quick: bool = False) -> list[tuple[str, float, float, str, str]]:
    """Rows for the benchmark table: (measurement, median, best, unit, note); medians over the windows."""
    steps = 500 if quick else 1250
    out = []
    for transport in ("tcp", "udp"):
        w = measure(transport, repeats, min(steps, HilStats.KEEP))
        med = [x.rtt_median_s * 1e3 for x in w]
        p99 = [x.rtt_p99_s * 1e3 for x in w]
        rate = [x.steps_per_s for x in w]
        where = f"{transport.upper()} loopback, hover"
        out += [
            (f"HIL step round trip, {where}: median", statistics.median(med), min(med), "ms",
             "HIL_SENSOR out -> HIL_ACTUATOR_CONTROLS in: both legs + the autopilot's tick"),
            (f"HIL step round trip, {where}: 99th percentile", statistics.median(p99), min(p99), "ms",
             f"per window of {steps} steps"),
            (f"largest lockstep rate, {where}", statistics.median(rate), max(rate), "steps/s",
             f"= {statistics.median(rate) / RATE_HZ:.1f} x real time at {RATE_HZ} Hz (LOOP_HZ); sim and autopilot "
             f"in two processes"),
        ]
    return out


def main() -> None:
    print("| measurement | median | best | unit | note |\n|---|--:|--:|---|---|")
    for name, median, best, unit, note in rows():
        print(f"| {name} | {median:.2f} | {best:.2f} | {unit} | {note} |")


if __name__ == "__main__":
    main()
