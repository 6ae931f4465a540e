"""What a paced swarm costs: CPU share and sim time / wall time for 1, 5, 10, 20 vehicles.

    python -m tools.swarm_bench [--counts 1,5,10,20] [--seconds S] [--speed X] [--batch B] [--processes P]

For each count, ``autopilot swarm COUNT``'s vehicles (GPS profile, datasheet sensors, on the ground, disarmed), each
with its MAVLink server on PX4's three links (moved to high ports nobody listens on, so no ground station on this
machine gets the traffic), paced at ``--speed`` for ``--seconds`` of simulated time. Prints per count: the CPU
time the processes used (user + system, summed) per wall second, as a share of one core; the per-vehicle share; and sim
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


def measure(count: int, seconds: float, speed: float, state_root: Path, batch: int = 1, first: int = 0,
            sync=None) -> dict:
    """Vehicles ``first .. first+count-1`` paced for ``seconds``; with ``sync`` (barrier, shared start), from the
    same wall-clock start as the other processes'."""
    tables = []
    for n in range(first, first + count):
        p = profile_params("gps")
        p.set("MAV_SYS_ID", n + 1)
        tables.append(p)
    swarm = Swarm(count, tables, position_profile="gps", sensors="datasheet", first_instance=first)
    parts = [assemble(v, urls=instance_urls(n, GCS_PORT, API_BASE, PAYLOAD_BASE), origin=v.origin,
                      state_dir=state_root / f"v{n}", say=None, report_every_s=None)
             for n, v in zip(swarm.instances, swarm.vehicles, strict=True)]
    start = None
    if sync is not None:
        barrier, shared = sync
        barrier.wait(timeout=300)
        if first == 0:
            shared.value = time.monotonic() + 0.05
        barrier.wait(timeout=300)
        start = shared.value
    try:
        if speed == 0:  # lockstep, unpaced: what 1x would need, in CPU seconds per simulated second
            swarm.run_for(1.0)
            cpu0, sim0 = _cpu(), swarm.now_s
            swarm.run_for(seconds)
            cpu, sim = _cpu() - cpu0, swarm.now_s - sim0
            return {"count": count, "cpu_s": cpu, "wall_s": sim, "sim_s": sim, "loop_hz": swarm.vehicles[0].loop_hz}
        swarm.run_paced(1.0, speed, batch_ticks=batch, start_wall_s=start)  # start-up out of the figure
        cpu0, wall0, sim0 = _cpu(), time.monotonic(), swarm.now_s
        swarm.run_paced(seconds, speed, batch_ticks=batch, start_wall_s=None if start is None else start + 1.0 / speed)
        cpu, wall, sim = _cpu() - cpu0, time.monotonic() - wall0, swarm.now_s - sim0
    finally:
        for part in parts:
            part.close()
    return {"count": count, "cpu_s": cpu, "wall_s": wall, "sim_s": sim, "loop_hz": swarm.vehicles[0].loop_hz}


def _worker(args: tuple, out) -> None:
    out.put(measure(*args))


def measure_split(count: int, processes: int, seconds: float, speed: float, root: Path, batch: int) -> dict:
    """``count`` vehicles over ``processes`` processes on one wall clock: CPU summed, sim/wall the slowest's."""
    if processes == 1:
        results = [measure(count, seconds, speed, root, batch)]
    else:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        sync, out = (ctx.Barrier(processes), ctx.Value("d", 0.0)), ctx.Queue()
        size, extra = divmod(count, processes)
        blocks, first = [], 0
        for k in range(processes):
            n = size + (1 if k < extra else 0)
            blocks.append((n, first))
            first += n
        procs = [ctx.Process(target=_worker, args=((n, seconds, speed, root, batch, f, sync), out))
                 for n, f in blocks]
        for proc in procs:
            proc.start()
        results = [out.get(timeout=600) for _ in procs]
        for proc in procs:
            proc.join(timeout=30)
    cpu = sum(r["cpu_s"] for r in results)
    wall = max(r["wall_s"] for r in results)
    rtf = min(r["sim_s"] / r["wall_s"] for r in results)
    sim = min(r["sim_s"] for r in results)
    return {"count": count, "cpu_share": cpu / wall, "per_vehicle": cpu / wall / count, "rtf": rtf,
            "tick_us": cpu / (sim * results[0]["loop_hz"]) / count * 1e6}


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.swarm_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="1,5,10,20")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--speed", type=float, default=1.0,
                        help="times real time; 0: lockstep unpaced, the CPU share printed is then what 1x needs "
                             "(CPU seconds per simulated second) and sim/wall is 1 by definition")
    parser.add_argument("--batch", type=int, default=5, help="ticks run back to back per wake-up (Swarm.run_paced)")
    parser.add_argument("--processes", type=int, default=1, help="split the vehicles over this many processes")
    args = parser.parse_args(argv)
    print(f"{'vehicles':>8} {'CPU (1 core = 100 %)':>21} {'per vehicle':>12} {'tick/vehicle':>13} {'sim/wall':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for count in (int(c) for c in args.counts.split(",")):
            r = measure_split(count, min(args.processes, count), args.seconds, args.speed, Path(tmp) / str(count),
                              args.batch)
            print(f"{r['count']:>8} {100 * r['cpu_share']:>19.1f} % {100 * r['per_vehicle']:>10.2f} % "
                  f"{r['tick_us']:>10.0f} us {r['rtf']:>9.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
