"""``autopilot swarm COUNT``: COUNT simulated quadrotors in one process on one clock, each PX4 SITL's instance N.

Vehicle N (0 .. COUNT-1) is what ``autopilot sil --instance N`` is: MAVLink system N+1, links to 14550 and
14540+N (14549 from N=10 on, as PX4) and a payload link on 14280+N, its own state directory (``sil`` for N=0,
``sil-N`` after it); it starts ``--spacing-m`` * N metres north of the first, with sensor seed ``--seed`` + N.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING

from autopilot.cli.common import (
    EXIT_OK,
    apply_instance,
    default_state_dir,
    load_params,
    set_unless_chosen,
    sigterm_as_interrupt,
    speed_arg,
    vector3_arg,
)
from autopilot.runtime.assemble import assemble
from autopilot.sim.sensors import SENSOR_GRADES

if TYPE_CHECKING:
    from collections.abc import MutableSequence
    from typing import Any

    from autopilot.runtime.swarm import Swarm, TickGate

    # cmd_swarm's (barrier, shared start time, the processes' tick counts): multiprocessing's objects.
    SwarmSync = tuple[Any, Any, MutableSequence[int]]
    from collections.abc import Callable


def _count(text: str) -> int:
    from autopilot.mavlink.transport import MAX_INSTANCE

    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= MAX_INSTANCE + 1:
        raise argparse.ArgumentTypeError(f"COUNT must be a whole number 1..{MAX_INSTANCE + 1}, got {text!r}")
    return value


def _spacing(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"spacing must be a distance >= 0 in metres, got {text!r}")
    return value


def _port(text: str) -> int:
    if not (text.isdigit() and 1 <= int(text) <= 65535 - 250):
        raise argparse.ArgumentTypeError(f"expected a UDP port 1..65285, got {text!r}")
    return int(text)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("swarm", help="fly COUNT simulated quadrotors on one clock, each PX4 SITL's instance N")
    p.add_argument("count", type=_count, metavar="COUNT", help="how many vehicles (instances 0 .. COUNT-1)")
    p.add_argument("--speed", type=speed_arg, default=1.0, help="times real time, or 'max' (default 1)")
    p.add_argument("--spacing-m", type=_spacing, default=3.0,
                   help="metres between spawn points, on a line northward as PX4's multi-vehicle SITL (default 3)")
    p.add_argument("--profile", choices=("mocap", "gps"), default="gps",
                   help="position sensor of every vehicle: gps (default, as PX4 SITL) or mocap")
    p.add_argument("--sensors", choices=sorted(SENSOR_GRADES), default="datasheet",
                   help="sensor grade of every vehicle (default datasheet, as autopilot sil)")
    p.add_argument("--seed", type=int, default=0, help="vehicle N's sensor-noise seed is SEED+N (default 0)")
    p.add_argument("--wind", type=vector3_arg, default=(0.0, 0.0, 0.0), help="steady wind N,E,D m/s")
    p.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    p.add_argument("--state-root", type=Path, default=None,
                   help=f"where the vehicles' state directories are (sil, sil-1, ...; default "
                        f"{default_state_dir('sil').parent})")
    p.add_argument("--gcs-port", type=_port, default=14550,
                   help="the ground station's UDP port on 127.0.0.1 every vehicle sends to (default 14550)")
    p.add_argument("--api-port", type=_port, default=14540,
                   help="vehicle N's API link goes to this port + N (+9 at most, as PX4; default 14540)")
    p.add_argument("--payload-port", type=_port, default=14280,
                   help="vehicle N listens for a payload or companion on this port + N (default 14280)")
    p.add_argument("--processes", type=_count, default=1,
                   help="split the vehicles over this many processes, paced to one wall clock (one per core: 2 "
                        "cores fly twice the vehicles at 1x; default 1)")
    p.add_argument("--batch-ticks", type=_count, default=5,
                   help="paced: ticks run back to back per wake-up, the clock lagging the wall by at most that "
                        "many (default 5: 20 ms at 250 Hz; 1: wake for every tick)")
    p.add_argument("--no-mavlink", action="store_true", help="open no MAVLink links (a CPU benchmark)")
    p.add_argument("--quiet", action="store_true", help="print only errors")
    p.set_defaults(func=cmd_swarm)


def state_dir(root: Path | None, instance: int) -> Path:
    if root is None:
        return default_state_dir("sil", instance)
    return root / default_state_dir("sil", instance).name


def cmd_swarm(args: argparse.Namespace) -> int:
    if args.processes > 1 and math.isinf(args.speed):
        raise ValueError("--processes shares the wall clock between processes: it needs a paced --speed, not max")
    processes = min(args.processes, args.count)
    blocks = _blocks(args.count, processes)
    if processes == 1:
        return _run_part(args, blocks[0], None)
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # a fresh interpreter each: no JSBSim state crosses a fork
    sync = (ctx.Barrier(processes), ctx.Value("d", math.nan), ctx.Array("q", processes, lock=False))
    children = [ctx.Process(target=_run_part, args=(args, block, sync, k), name=f"swarm-{block[0]}", daemon=True)
                for k, block in enumerate(blocks[1:], start=1)]
    for child in children:
        child.start()
    try:
        return _run_part(args, blocks[0], sync, 0)
    finally:
        for child in children:  # a normal end: they end with us; a Ctrl-C or SIGTERM here: they are told
            child.join(timeout=2.0)
            if child.is_alive():
                child.terminate()  # SIGTERM: its links and logs close as ours did
            child.join(timeout=10.0)


def _blocks(count: int, parts: int) -> list[range]:
    """Instances 0..count-1 in ``parts`` contiguous blocks, as even as can be."""
    size, extra = divmod(count, parts)
    blocks, start = [], 0
    for k in range(parts):
        n = size + (1 if k < extra else 0)
        blocks.append(range(start, start + n))
        start += n
    return blocks


def _run_part(args: argparse.Namespace, instances: range, sync: SwarmSync | None, index: int = 0) -> int:
    """Fly the swarm's vehicles ``instances`` in this process; with ``sync`` (a barrier, a shared start time, the
    processes' tick counts) on one clock with the other processes' vehicles (process ``index``)."""
    from autopilot.mavlink.transport import instance_urls
    from autopilot.runtime.sil import PROFILE_HGT_REF
    from autopilot.runtime.swarm import Swarm, TickGate

    say: Callable[[str], None] = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    dirs = [state_dir(args.state_root, n) for n in instances]
    tables = []
    for n, d in zip(instances, dirs, strict=True):
        params = load_params(d, stderr=args.quiet)
        if args.profile in PROFILE_HGT_REF:
            set_unless_chosen(params, "EKF2_HGT_REF", PROFILE_HGT_REF[args.profile])
        apply_instance(params, n)
        tables.append(params)
    swarm = Swarm(len(instances), tables, seed=args.seed, position_profile=args.profile, wind_ned_m_s=args.wind,
                  sensors=args.sensors, spacing_m=args.spacing_m, first_instance=instances.start)
    parts = []
    try:
        for n, vehicle, d in zip(instances, swarm.vehicles, dirs, strict=True):
            urls = () if args.no_mavlink else instance_urls(n, args.gcs_port, args.api_port, args.payload_port)
            sysid = int(vehicle.params["MAV_SYS_ID"])
            parts.append(assemble(vehicle, urls=urls, origin=vehicle.origin, state_dir=d,
                                  say=None if args.quiet else _prefixed(say, f"system {sysid}: "),
                                  report_every_s=None))
            if urls:
                say(f"vehicle {n}: MAVLink system {sysid}, {', '.join(urls)}; state {d}")
        with sigterm_as_interrupt():
            start_wall_s = _start_together(sync, first=instances.start == 0)
            gate = None if sync is None else TickGate(sync[2], index, args.batch_ticks)
            try:
                _fly(swarm, args, say, start_wall_s, leader=instances.start == 0, keep_up=gate)
            finally:
                if gate is not None:
                    gate.done()
    except KeyboardInterrupt:
        pass
    finally:
        for part in parts:
            part.close()
    return EXIT_OK


def _prefixed(say: Callable[[str], None], prefix: str) -> Callable[[str], None]:
    return lambda s: say(prefix + s)


def _start_together(sync: SwarmSync | None, first: bool) -> float | None:
    """The wall-clock instant every process's simulated time 0 is due (None: one process, now)."""
    if sync is None:
        return None
    import time

    barrier, start, _ = sync
    barrier.wait(timeout=120.0)  # every process has built its vehicles
    if first:
        start.value = time.monotonic() + 0.05  # CLOCK_MONOTONIC: one clock for every process on the machine
    barrier.wait(timeout=120.0)
    start_s: float = start.value  # (a shared multiprocessing double)
    return start_s


def _fly(swarm: Swarm, args: argparse.Namespace, say: Callable[[str], None], start_wall_s: float | None = None,
         leader: bool = True, keep_up: TickGate | None = None) -> None:
    speed = "max" if math.isinf(args.speed) else args.speed
    if leader:
        say(f"{args.count} simulated quadrotors on one clock at {speed} x real time"
            f"{f' in {args.processes} processes' if args.processes > 1 else ''}; Ctrl-C stops")
    next_report = [0.0]

    def report() -> bool:  # every 5 s of simulated time, between ticks
        if args.quiet or swarm.now_s < next_report[0]:
            return False
        next_report[0] = swarm.now_s + 5.0
        say(swarm.status_line(swarm.now_s))
        return False

    try:
        if math.isinf(args.speed):
            end = math.inf if args.duration is None else swarm.now_s + args.duration
            while swarm.now_s < end - 0.5 * swarm.dt_s:
                swarm.step()
                report()
        else:
            swarm.run_paced(args.duration, args.speed, stop=report, batch_ticks=args.batch_ticks,
                            start_wall_s=start_wall_s, keep_up=keep_up)
    except KeyboardInterrupt:
        pass
    if not args.quiet:
        say(swarm.status_line(swarm.now_s))
