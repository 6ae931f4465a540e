"""``autopilot sim`` (the simulator on PX4's simulator MAVLink API) and ``autopilot hil`` (the autopilot
flying a simulator over that link): their options and their commands. Registered by ``autopilot.cli``."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from autopilot.cli.common import (
    EXIT_FAILED,
    EXIT_OK,
    add_gcs_options,
    add_plugin_options,
    apply_instance,
    ground_station_urls,
    instance_arg,
    load_params,
    plugin_selection,
    positive_seconds,
    sigterm_as_interrupt,
    speed_arg,
    vector3_arg,
)
from autopilot.core.topics import T_STATUS
from autopilot.runtime.assemble import assemble

if TYPE_CHECKING:
    from collections.abc import Callable

# --- HIL: `autopilot sim` (the simulator) and `autopilot hil` (the autopilot flying it) ---------------------


def _address(text: str) -> tuple[str, int]:
    from autopilot.hil.transport import parse_address

    try:
        return parse_address(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _host_port(text: str) -> tuple[str, int]:
    if ":" not in text:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return _address(text)


def _sim_url(text: str) -> tuple[str, str, int]:
    from autopilot.hil.transport import parse_sim_url

    try:
        return parse_sim_url(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _origin(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT (degrees, degrees, m), got {text!r}") from None
    if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
        raise argparse.ArgumentTypeError(f"origin out of range: {text!r}")
    return lat, lon, alt


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sim = sub.add_parser("sim", help="the simulator (JSBSim) on PX4's simulator MAVLink API, for HIL")
    where = sim.add_mutually_exclusive_group()
    where.add_argument("--tcp", type=_address, metavar="[HOST:]PORT", default=None,
                       help="listen here for the autopilot, as PX4's simulators do (default 0.0.0.0:4560+N)")
    where.add_argument("--udp", type=_host_port, metavar="HOST:PORT",
                       help="send to the autopilot listening at HOST:PORT over UDP instead (autopilot hil --sim udp:)")
    sim.add_argument("--instance", type=instance_arg, default=0, metavar="N",
                     help="PX4 SITL's instance N: the simulator port is 4560+N and its system id N+1 (the "
                          "autopilot's --instance N)")
    sim.add_argument("--speed", type=speed_arg, default=1.0, help="times real time, or 'max' (default 1)")
    sim.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    sim.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    sim.add_argument("--profile", choices=("mocap", "gps"), default="mocap",
                     help="position sensor: motion capture (ODOMETRY, 100 Hz) or GPS (HIL_GPS, 10 Hz)")
    sim.add_argument("--wind", type=vector3_arg, default=(0.0, 0.0, 0.0), help="steady wind N,E,D m/s")
    sim.add_argument("--rate", type=int, default=250, help="steps per second: the autopilot's LOOP_HZ (default 250)")
    sim.add_argument("--timeout-s", type=positive_seconds, default=1.0,
                     help="report the autopilot silent after this long without an answer (default 1)")
    sim.add_argument("--sensors", choices=("ideal", "legacy", "datasheet"), default="legacy",
                     help="sensor grade (default legacy; datasheet: the chips as specified, for the autopilot to "
                          "calibrate)")
    sim.add_argument("--no-gps", action="store_true", help="send no position (a minimal simulator)")
    sim.add_argument("--no-mag", action="store_true", help="send no magnetometer in HIL_SENSOR")
    sim.add_argument("--no-baro", action="store_true", help="send no barometer in HIL_SENSOR")
    sim.add_argument("--truth-out", type=Path, metavar="FILE",
                     help="write the ground truth of every step (CSV) on exit")
    sim.add_argument("--quiet", action="store_true", help="print only errors")
    sim.set_defaults(func=cmd_sim)
    hil = sub.add_parser("hil", help="fly a simulator over PX4's simulator MAVLink API (HIL)")
    hil.add_argument("--sim", type=_sim_url, required=True, metavar="URL",
                     help="tcp:HOST:PORT (the simulator listens there, e.g. tcp:192.168.1.10:4560) or udp:HOST:PORT "
                          "(listen here; the simulator sends to it, e.g. udp:0.0.0.0:4560)")
    hil.add_argument("--scenario", type=Path, help="fly this scenario file, then exit")
    hil.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    hil.add_argument("--seed", type=int, default=0, help="noise seed of the sensors derived from the ground truth")
    hil.add_argument("--timeout-s", type=positive_seconds, default=1.0,
                     help="report the simulator silent after this long without a step (default 1)")
    hil.add_argument("--origin", type=_origin, metavar="LAT,LON,ALT",
                     help="the local frame's origin (default: the simulator's first reported position)")
    add_gcs_options(hil, "hil", instances=True)
    add_plugin_options(hil)
    hil.set_defaults(func=cmd_hil)


def cmd_sim(args: argparse.Namespace) -> int:
    with sigterm_as_interrupt():
        return _sim(args)


def cmd_hil(args: argparse.Namespace) -> int:
    with sigterm_as_interrupt():
        return _hil(args)


def _sim(args: argparse.Namespace) -> int:
    from autopilot.hil.transport import HilClosed, HilSocket
    from autopilot.sim.hil_simulator import HilSimulator

    say: Callable[[str], None] = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    warn = lambda s: print(f"simulator: {s}", file=sys.stderr, flush=True)  # noqa: E731
    # No connection yet: it is made below, before the first step (HilSimulator's own callers pass one).
    sim = HilSimulator(None,  # type: ignore[arg-type]
                       seed=args.seed, position_profile=args.profile, wind_ned_m_s=args.wind, rate_hz=args.rate,
                       send_gps=not args.no_gps, send_mag=not args.no_mag, send_baro=not args.no_baro,
                       timeout_s=args.timeout_s, log=warn, record=args.truth_out is not None, sensors=args.sensors)
    try:
        if args.udp:
            host, port = args.udp
            sim.connection = HilSocket.udp_to(host, port, system=args.instance + 1)
            say(f"simulator: stepping the autopilot at udp:{host}:{port} (autopilot hil --sim udp:0.0.0.0:{port})")
        else:
            listener = HilSocket.tcp_listen(*sim_listen_address(args))
            try:
                host, port = listener.getsockname()[:2]
                say(f"simulator: listening on tcp:{host}:{port}; waiting for the autopilot "
                    f"(autopilot hil --sim tcp:THIS_HOST:{port})")
                conn = HilSocket.tcp_accept(listener, system=args.instance + 1)
                assert conn is not None and conn.peer is not None  # no timeout: it waits; an accepted one has a peer
                sim.connection = conn
            finally:
                listener.close()
            say(f"simulator: the autopilot connected from {conn.peer[0]}:{conn.peer[1]}")
        sim.run(args.speed, args.duration, every_s=0.0 if args.quiet else 5.0, status=lambda: say(sim.status_line()))
    except HilClosed:
        say(f"simulator: the autopilot closed the connection at t={sim.now_s:.2f} s")
    except KeyboardInterrupt:
        pass
    finally:
        if sim.connection is not None:
            sim.connection.close()
        if args.truth_out is not None:
            sim.write_truth(args.truth_out)
        if sim.stats.steps:
            say(f"simulator: {sim.stats.summary()}")
    return EXIT_OK


def sim_listen_address(args: argparse.Namespace) -> tuple[str, int]:
    """Where ``autopilot sim`` listens: ``--tcp``, else PX4's simulator port of instance N, 4560+N."""
    from autopilot.hil.transport import DEFAULT_PORT

    return args.tcp if args.tcp is not None else ("0.0.0.0", DEFAULT_PORT + args.instance)


def _hil(args: argparse.Namespace) -> int:
    from autopilot.hil.link import HilError
    from autopilot.hil.transport import HilClosed, HilSocket
    from autopilot.runtime import scenario
    from autopilot.runtime.hil import HilRunner

    plugins = plugin_selection(args)  # refused before the simulator is even dialled
    steps = scenario.load(args.scenario) if args.scenario else None
    say: Callable[[str], None] = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    scheme, host, port = args.sim
    params = load_params(args.state_dir, stderr=args.quiet)
    apply_instance(params, args.instance)
    try:
        if scheme == "tcp":
            say(f"HIL: connecting to the simulator at tcp:{host}:{port} (retrying until it listens)")
            conn = HilSocket.tcp_connect(host, port, system=int(params["MAV_SYS_ID"]))
        else:
            conn = HilSocket.udp_bind(host, port, system=int(params["MAV_SYS_ID"]))
            say(f"HIL: waiting for the simulator on udp:{host}:{conn.local_address[1]}")
    except KeyboardInterrupt:
        return EXIT_OK
    runner = HilRunner(conn, params, seed=args.seed, origin=args.origin, timeout_s=args.timeout_s, plugins=plugins)
    parts = None
    try:
        lat, lon, alt = runner.wait_for_origin()
        say(f"HIL: simulator connected; local origin {lat:.7f}, {lon:.7f}, {alt:.2f} m")
        urls = ground_station_urls(args, headless=steps is not None)
        parts = assemble(runner, urls=urls, origin=runner.origin, state_dir=args.state_dir,
                         say=None if args.quiet else say, report_every_s=None if steps is not None else 5.0)
        if urls:
            say(f"MAVLink (system {int(params['MAV_SYS_ID'])}, PX4 quadrotor): {', '.join(urls)}")
        if steps is not None:
            scenario.run(runner, steps, str(args.scenario), log=say)
            say(f"scenario done at {runner.now_s:.2f} s, mode {runner.bus.latest(T_STATUS).mode}")
        else:
            runner.run(duration_s=args.duration)
    except HilClosed:
        if steps is not None:
            print(f"autopilot: the simulator closed the connection at t={runner.now_s:.2f} s, before the scenario "
                  f"{args.scenario} was flown", file=sys.stderr)
            return EXIT_FAILED
        say(f"HIL: the simulator closed the connection at t={runner.now_s:.2f} s")
    except HilError as e:
        print(f"autopilot: {e}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        pass
    finally:
        if parts is not None:
            parts.close()
        conn.close()
        say(runner.report())
    return EXIT_OK
