"""``autopilot sil``: the simulated quadrotor (JSBSim, lockstep), paced for a ground station or headless."""

from __future__ import annotations

import argparse
import gc
import math
from pathlib import Path
from typing import TYPE_CHECKING

from autopilot.cli.common import (
    EXIT_OK,
    add_gcs_options,
    add_plugin_options,
    apply_instance,
    ground_station_urls,
    load_params,
    plugin_selection,
    set_unless_chosen,
    speed_arg,
    vector3_arg,
)
from autopilot.core.topics import T_STATUS
from autopilot.runtime.assemble import assemble
from autopilot.sim.airframe import NOMINAL, Airframe
from autopilot.sim.sensors import SENSOR_GRADES

if TYPE_CHECKING:
    from collections.abc import Callable

    from autopilot.core.params import Params
    from autopilot.runtime.assemble import Assembly
    from autopilot.runtime.scenario import Step
    from autopilot.runtime.sil import Sil


def airframe_arg(text: str) -> Airframe:
    try:
        return Airframe.parse(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sil = sub.add_parser("sil", help="fly the simulated quadrotor (JSBSim, lockstep)")
    sil.add_argument("--speed", type=speed_arg, default=1.0, help="times real time, or 'max' (default 1)")
    sil.add_argument("--scenario", type=Path, help="fly this scenario file headless, then exit")
    sil.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    sil.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0)")
    sil.add_argument("--profile", choices=("mocap", "gps"), default="gps",
                     help="position sensor: gps (default, with baro and mag, as PX4 SITL) or mocap (the paper's)")
    sil.add_argument("--wind", type=vector3_arg, default=(0.0, 0.0, 0.0), help="steady wind N,E,D m/s")
    sil.add_argument("--sensors", choices=sorted(SENSOR_GRADES), default="datasheet",
                     help="sensor grade: datasheet (default: the chips as specified, for the vehicle's own "
                          "calibrations: mavgcs calibrate accel|level|mag), calibrated (datasheet after those "
                          "calibrations, run at start), legacy (the model the paper's tables were first made "
                          "with), ideal")
    sil.add_argument("--airframe", type=airframe_arg, default=NOMINAL, metavar="NAME=VALUE,...",
                     help="fly an imperfect airframe the flight stack is not told about, e.g. "
                          "mass=1.7,cg_x_m=0.02,motor2_thrust=0.95 (mass, ixx/iyy/izz kg m^2, cg_x_m/cg_y_m/cg_z_m "
                          "FRD from the rotors' centre, motorN_thrust / motorN_tau per-motor scales, N 1-4 "
                          "front-left clockwise; default the paper's 1.5 kg quadrotor)")
    sil.add_argument("--gusts", type=float, default=0.0, metavar="X",
                     help="Dryden gusts on top of --wind at X times the standard's intensity (default 0: steady)")
    sil.add_argument("--physics-hz", type=int, default=1000, metavar="HZ",
                     help="JSBSim steps per second, a whole multiple of LOOP_HZ (default 1000: 4 a tick at 250 Hz; "
                          "500 flies faster and differently: tools/experiments/physics_rate.py)")
    sil.add_argument("--hands", choices=("off", "auto"), default=None,
                     help="auto: the simulator's hands turn the airframe as the ground calibrations ask (accel "
                          "six sides, level, compass), so a ground station's calibration runs unattended, as PX4 "
                          "SITL's does (default auto; off with --scenario, whose 'hands' steps say); a ground "
                          "station that turns it itself (MAV_CMD_USER_1, mavgcs calibrate --turn) takes over")
    add_gcs_options(sil, "sil", instances=True)
    add_plugin_options(sil)
    sil.set_defaults(func=cmd_sil)


def cmd_sil(args: argparse.Namespace) -> int:
    sil, parts, steps, say = build(args)
    freeze_built()
    try:
        return _fly(sil, args, steps, say)
    finally:
        parts.close()


def build(args: argparse.Namespace) -> tuple[Sil, Assembly, list[Step] | None, Callable[[str], None]]:
    """What ``autopilot sil`` flies, from its parsed arguments: ``(sil, parts, steps, say)`` (the ``Sil``, its
    ``assemble`` surroundings to close, the scenario's steps or None, the console). ``tools.bench`` builds its SIL
    row with this, so it measures the SIL as the command runs it."""
    from autopilot.runtime import scenario
    from autopilot.runtime.sil import Sil

    plugins = plugin_selection(args)  # a plug-in that cannot fly is refused before anything starts
    steps = scenario.load(args.scenario) if args.scenario else None
    params = load_params(args.state_dir, stderr=args.quiet)
    _profile_height_reference(params, args.profile)
    apply_instance(params, args.instance)
    sil = Sil(params, seed=args.seed, position_profile=args.profile, wind_ned_m_s=args.wind, sensors=args.sensors,
              plugins=plugins, airframe=args.airframe, gusts=args.gusts, physics_hz=args.physics_hz)
    # Unattended by default, as PX4 SITL's calibrations pass with nobody turning the vehicle (MAVSDK's calibrate_*,
    # QGroundControl's sensor page); a scenario is a script that handles the airframe in its own steps.
    hands = args.hands if args.hands is not None else ("off" if steps is not None else "auto")
    sil.handling.set_auto(hands == "auto")
    say: Callable[[str], None] = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    urls = ground_station_urls(args, headless=steps is not None)
    # A status line every 5 s only when flying free: a scenario prints its own progress.
    parts = assemble(sil, urls=urls, origin=sil.origin, state_dir=args.state_dir, say=None if args.quiet else say,
                     report_every_s=None if steps is not None else 5.0)
    if urls:
        say(f"MAVLink (system {int(params['MAV_SYS_ID'])}, PX4 quadrotor): {', '.join(urls)}")
    return sil, parts, steps, say


def freeze_built() -> None:
    """What is built before the flight (the flight stack, JSBSim's model, the parameter table, the imported modules)
    lives as long as the command: frozen out of the garbage collector's passes, which otherwise walk all of it again
    and again while the loop makes its messages (about 3 % of the samples in a perf profile of the compiled build's
    square flight). Only for a process that flies one vehicle to its end (``cmd_sil``; ``tools.bench`` as it): a frozen
    object's cycles are never collected, so a caller that builds again must ``gc.unfreeze()`` after each."""
    gc.collect()
    gc.freeze()


def _profile_height_reference(params: Params, profile: str) -> None:
    """The profile's height reference (vision for mocap, see ``PROFILE_HGT_REF``) unless the state file chose one;
    not written to the file: it follows the profile of each run."""
    from autopilot.runtime.sil import PROFILE_HGT_REF

    if profile in PROFILE_HGT_REF:
        set_unless_chosen(params, "EKF2_HGT_REF", PROFILE_HGT_REF[profile])


def _fly(sil: Sil, args: argparse.Namespace, steps: list[Step] | None, say: Callable[[str], None]) -> int:
    from autopilot.runtime import scenario

    if steps is not None:
        scenario.run(sil, steps, str(args.scenario), log=say)
        t = sil.truth
        say(f"scenario done at {sil.now_s:.2f} s: position N {t.x_m:.2f} E {t.y_m:.2f} D {t.z_m:.2f} m, "
            f"mode {sil.bus.latest(T_STATUS).mode}")
        return EXIT_OK
    say(f"simulated quadrotor running at {'max' if math.isinf(args.speed) else args.speed} x real time; Ctrl-C stops")
    try:
        if math.isinf(args.speed) and args.duration is not None:
            sil.run_for(args.duration)
        elif math.isinf(args.speed):
            while True:
                sil.step()
        else:
            sil.run_paced(args.duration, args.speed)
    except KeyboardInterrupt:
        pass
    return EXIT_OK


