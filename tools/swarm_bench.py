"""``python -m tools.swarm_bench [--counts 1,5,10,20] [--seconds S] [--speed X]``: what a paced swarm costs.

For each count, ``autopilot swarm COUNT``'s vehicles (GPS profile, datasheet sensors, on the ground, disarmed), each
with its MAVLink server on PX4's three links (moved to high ports nobody listens on, so no ground station on this
machine gets the traffic), paced at ``--speed`` for ``--seconds`` of simulated time. Prints per count: the CPU
time this process used (user + system) per wall second, as a share of one core; the per-vehicle share; and sim
time / wall time (1.00: it keeps real time). CPU time, not wall time: the machine may be shared.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from autopilot.mavlink.transport import instance_urls
from autopilot.runtime.assemble import assemble
from autopilot.runtime.sil import profile_params
from autopilot.runtime.swarm import Swarm

GCS_PORT, API_BASE, PAYLOAD_BASE = 45550, 45540, 45280  # the scheme, moved off PX4's ports


def measure(count: int, seconds: float, speed: float, state_root: Path, batch: int = 1) -> dict:
    tables = []
    for n in range(count):
        p = profile_params("gps")
        p.set("MAV_SYS_ID", n + 1)
        tables.append(p)
    swarm = Swarm(count, tables, position_profile="gps", sensors="datasheet")
    parts = [assemble(v, urls=instance_urls(n, GCS_PORT, API_BASE, PAYLOAD_BASE), origin=v.origin,
                      state_dir=state_root / f"v{n}", say=None, report_every_s=None)
             for n, v in enumerate(swarm.vehicles)]
    try:
        swarm.run_paced(1.0, speed, batch_ticks=batch)  # start-up (first packets, log files) out of the figure
        cpu0, wall0, sim0 = _cpu(), time.monotonic(), swarm.now_s
        swarm.run_paced(seconds, speed, batch_ticks=batch)
        cpu, wall, sim = _cpu() - cpu0, time.monotonic() - wall0, swarm.now_s - sim0
    finally:
        for part in parts:
            part.close()
    return {"count": count, "cpu_share": cpu / wall, "per_vehicle": cpu / wall / count, "rtf": sim / wall,
            "tick_us": cpu / (sim * swarm.vehicles[0].loop_hz) / count * 1e6}


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.swarm_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="1,5,10,20")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--speed", type=float, default=1.0)
    parser.add_argument("--batch", type=int, default=1, help="ticks run back to back per wake-up (Swarm.run_paced)")
    args = parser.parse_args(argv)
    print(f"{'vehicles':>8} {'CPU (1 core = 100 %)':>21} {'per vehicle':>12} {'tick/vehicle':>13} {'sim/wall':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for count in (int(c) for c in args.counts.split(",")):
            r = measure(count, args.seconds, args.speed, Path(tmp) / str(count), args.batch)
            print(f"{r['count']:>8} {100 * r['cpu_share']:>19.1f} % {100 * r['per_vehicle']:>10.2f} % "
                  f"{r['tick_us']:>10.0f} us {r['rtf']:>9.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
