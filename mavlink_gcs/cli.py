"""``mavgcs``: a command-line ground station for PX4-identity vehicles (and this project's autopilot).

    mavgcs [--url URL] [--timeout S] [--sysid N] [--json] COMMAND ...

    status | telemetry [--count N]            what the vehicle is doing
    params list|get NAME|set NAME VALUE|save FILE|load FILE
    mode NAME | arm | disarm | takeoff [H] | land | rtl | goto N E D (or --lat --lon --alt/--height)
    rates R P Y THRUST --for S | angles R P Y THRUST --for S | hold N E D    the paper's modes (offboard)
    trajectory FILE                            fly a points file (.csv/.yaml) as a mission
    mission upload|download FILE | clear | start | fly FILE [--land]
    watch                                      live attitude view (attitude_view)
    logs ...                                   flight logs (log_commands)

Exit codes: 0 done; 1 the vehicle refused or failed (its result's name is printed); 2 usage or file
error (file:line); 3 timeout, no vehicle or no link. An error is one line on stderr; with --json the
result (or the error) is also one JSON object on stdout, so a script reads stdout and the exit code.
Global options may come before or after the command.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time

from mavlink_gcs import attitude_view, log_commands, mission_files, modes, params_file
from mavlink_gcs.cli_options import add_global_options, number, positive_number
from mavlink_gcs.errors import FileFormatError, GcsError, MissionRefused, UsageError
from mavlink_gcs.progress import Progress
from mavlink_gcs.telemetry import as_dict
from mavlink_gcs.vehicle import connect

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_TIMEOUT = 0, 1, 2, 3
NAN = math.nan


# --- helpers for every handler (cli_options has what log_commands and attitude_view share) ---------------

def open_vehicle(args):
    """The vehicle at ``args.url`` (system ``args.sysid``, or the first heard), waited for ``args.timeout`` s."""
    return connect(args.url, args.timeout, target_system=getattr(args, "sysid", None))


def emit(args, result: dict, text: str | None = None) -> None:
    """A command's result: one JSON object on stdout with --json, else ``text`` (if any) on stdout."""
    if args.json:
        print(json.dumps({"ok": True, **result}, default=_json_default), flush=True)
    elif text:
        print(text, flush=True)


def _json_default(value):
    if hasattr(value, "_asdict"):
        return as_dict(value)
    raise TypeError(f"not JSON: {type(value).__name__}")


def _clean(value):
    """NaN/inf -> None, recursively (JSON has no NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def progress(args, label: str) -> Progress:
    return Progress(label, enabled=False if args.json else None)


def _non_negative(text: str) -> float:
    value = number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def _thrust(text: str) -> float | None:
    if text.lower() in ("hold", "alt", "nan"):
        return None  # altitude hold
    value = number(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"thrust is 0..1 (or 'hold' for altitude hold), got {text!r}")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text!r}")
    return value


# --- status and telemetry ---------------------------------------------------------------------------------

def _wait_landed_state(v, args) -> None:
    """EXTENDED_SYS_STATE (the landed state) comes at 1 Hz: wait a moment for it after connecting."""
    if v.latest("EXTENDED_SYS_STATE") is None:
        with contextlib.suppress(GcsError):
            v.wait_for("EXTENDED_SYS_STATE", timeout_s=min(args.timeout, 3.0))


def cmd_status(args) -> int:
    with open_vehicle(args) as v:
        _wait_landed_state(v, args)
        s = v.status()
        gp = v.global_position()
        result = {"system": v.target_system, "component": v.target_component, "status": as_dict(s),
                  "global_position": as_dict(gp), "battery": as_dict(v.battery())}
        text = (f"vehicle {v.target_system}:{v.target_component} ({s.autopilot} {s.vehicle_type}): "
                f"{s.mode}, {'ARMED' if s.armed else 'disarmed'}, {s.landed_state.lower().replace('_', ' ')}, "
                f"{s.system_status.lower()}")
        if gp is not None:
            text += f"; {gp.height_above_home_m:.2f} m above home"
        emit(args, result, text)
    return EXIT_OK


def cmd_telemetry(args) -> int:
    with open_vehicle(args) as v:
        for i in range(args.count):
            if i:
                time.sleep(args.interval)
            else:
                _wait_landed_state(v, args)
                if v.latest("ATTITUDE") is None:
                    v.wait_for("ATTITUDE", what="no ATTITUDE from the vehicle")
            t = v.telemetry()
            if args.json:
                emit(args, {"telemetry": as_dict(t)})
                continue
            parts = [f"{t.status.mode} {'ARMED' if t.status.armed else 'disarmed'} {t.status.landed_state}"]
            if t.attitude is not None:
                r, p, y = t.attitude.degrees()
                parts.append(f"roll {r:6.1f} pitch {p:6.1f} yaw {y:6.1f} deg")
            if t.local_position is not None:
                lp = t.local_position
                parts.append(f"N {lp.x_m:6.2f} E {lp.y_m:6.2f} D {lp.z_m:6.2f} m")
            if t.battery is not None and math.isfinite(t.battery.voltage_v):
                parts.append(f"{t.battery.voltage_v:.2f} V")
            print("  ".join(parts), flush=True)
    return EXIT_OK


# --- parameters -----------------------------------------------------------------------------------------

def cmd_params_list(args) -> int:
    with open_vehicle(args) as v, progress(args, "params") as bar:
        params = v.params(bar.update)
    shown = [p for p in params.values() if not args.filter or args.filter.upper() in p.name.upper()]
    if args.json:
        emit(args, {"params": {p.name: _clean(p.value) for p in shown}})
    else:
        for p in shown:
            print(f"{p.name:16} {params_file.format_value(p.value, p.type):>14}  {p.type_name}")
    return EXIT_OK


def cmd_params_get(args) -> int:
    with open_vehicle(args) as v:
        p = v.get_param(args.name)
    emit(args, {"name": p.name, "value": _clean(p.value), "type": p.type_name},
         params_file.format_value(p.value, p.type))
    return EXIT_OK


def cmd_params_set(args) -> int:
    with open_vehicle(args) as v:
        p = v.set_param(args.name, args.value)
    emit(args, {"name": p.name, "value": _clean(p.value), "type": p.type_name},
         f"{p.name} = {params_file.format_value(p.value, p.type)}")
    return EXIT_OK


def cmd_params_save(args) -> int:
    with open_vehicle(args) as v, progress(args, "params") as bar:
        params = v.params(bar.update)
        system, component = v.target_system, v.target_component
    params_file.write(args.file, params.values(), system, component,
                      title=f"Onboard parameters for Vehicle {system}, saved by mavgcs")
    emit(args, {"file": args.file, "count": len(params)}, f"{len(params)} parameters saved to {args.file}")
    return EXIT_OK


def cmd_params_load(args) -> int:
    lines = params_file.read(args.file)  # every line checked before the vehicle is touched
    with open_vehicle(args) as v:
        with progress(args, "params") as bar:
            onboard = v.params(bar.update)
        skipped = []
        for line in lines:
            p = onboard.get(line.name)
            if p is None:
                if not args.skip_unknown:
                    raise FileFormatError(args.file, line.line, f"{line.name}: the vehicle has no such parameter "
                                                                "(nothing was set; --skip-unknown skips these)")
                skipped.append(line.name)
            elif p.type != line.type:
                raise FileFormatError(args.file, line.line, f"{line.name}: type {line.type} in the file, "
                                                            f"{p.type} ({p.type_name}) on the vehicle (nothing set)")
        changed = []
        with progress(args, "load") as bar:
            todo = [line for line in lines if line.name in onboard]
            for i, line in enumerate(todo, 1):
                p = onboard[line.name]
                if not _same(p.value, line.value, p.type):
                    v.set_param(line.name, line.value, p.type)
                    changed.append(line.name)
                bar.update(i, len(todo))
    emit(args, {"file": args.file, "changed": changed, "skipped": skipped},
         f"{len(changed)} parameters changed, {len(lines) - len(changed) - len(skipped)} already so"
         + (f", {len(skipped)} unknown skipped" if skipped else ""))
    return EXIT_OK


def _same(a, b, param_type) -> bool:
    from mavlink_gcs.params_protocol import same_value

    return same_value(a, b, param_type)


# --- calibrations ---------------------------------------------------------------------------------------------

def cmd_calibrate(args) -> int:
    from mavlink_gcs.calibration import calibrate

    with open_vehicle(args) as v:
        lines = calibrate(v, args.sensor, turn=args.turn, timeout_s=args.wait,
                          on_line=(lambda line: None) if args.json else (lambda line: print(line, flush=True)))
    emit(args, {"sensor": args.sensor, "lines": lines}, f"{args.sensor} calibration done")
    return EXIT_OK


# --- modes, arming, simple flight -------------------------------------------------------------------------

def cmd_mode(args) -> int:
    if args.name is None:
        with open_vehicle(args) as v:
            mode = v.status().mode
        emit(args, {"mode": mode, "modes": list(modes.NAMES)}, f"{mode}\n(modes: {', '.join(modes.NAMES)})")
        return EXIT_OK
    modes.from_name(args.name)  # an unknown name is a usage error before connecting
    with open_vehicle(args) as v:
        v.set_mode(args.name)
        mode = v.status().mode
    emit(args, {"mode": mode}, f"mode {mode}")
    return EXIT_OK


def cmd_arm(args) -> int:
    with open_vehicle(args) as v:
        v.arm(force=args.force)
    emit(args, {"armed": True}, "armed")
    return EXIT_OK


def cmd_disarm(args) -> int:
    with open_vehicle(args) as v:
        v.disarm(force=args.force)
    emit(args, {"armed": False}, "disarmed")
    return EXIT_OK


def cmd_takeoff(args) -> int:
    with open_vehicle(args) as v:
        v.takeoff(args.height, wait=not args.no_wait, timeout_s=args.wait)
        gp = v.global_position()
    height = gp.height_above_home_m if gp is not None else NAN
    emit(args, {"height_above_home_m": _clean(height)},
         "taking off" if args.no_wait else f"holding at {height:.2f} m above home")
    return EXIT_OK


def cmd_land(args) -> int:
    with open_vehicle(args) as v:
        v.land(wait=not args.no_wait, timeout_s=args.wait)
    emit(args, {"landed": not args.no_wait}, "landing" if args.no_wait else "landed")
    return EXIT_OK


def cmd_rtl(args) -> int:
    with open_vehicle(args) as v:
        v.rtl(wait=not args.no_wait, timeout_s=args.wait)
    emit(args, {"landed": not args.no_wait}, "returning" if args.no_wait else "returned and landed")
    return EXIT_OK


def cmd_goto(args) -> int:
    local = args.north is not None
    if local == (args.lat is not None or args.lon is not None):
        raise UsageError("goto takes N E D (local metres) or --lat and --lon (with --alt or --height), not both")
    with open_vehicle(args) as v:
        yaw = NAN if args.yaw is None else args.yaw
        if local:
            v.goto_local(args.north, args.east, args.down, yaw, wait=not args.no_wait,
                         tolerance_m=args.tolerance, timeout_s=args.wait)
        else:
            if args.lat is None or args.lon is None or (args.alt is None) == (args.height is None):
                raise UsageError("goto --lat LAT --lon LON needs one of --alt (AMSL m) or --height (above home m)")
            alt = args.alt if args.alt is not None else v.home().alt_amsl_m + args.height
            v.goto_global(args.lat, args.lon, alt, yaw)
            v.set_message_rate("GLOBAL_POSITION_INT", 10.0)
            v.set_message_rate("LOCAL_POSITION_NED", 10.0)
            if not args.no_wait:
                gp_ok = lambda: _near_global(v, args.lat, args.lon, alt, args.tolerance)  # noqa: E731
                v.wait_until(gp_ok, args.wait, f"goto {args.lat}, {args.lon}: not within {args.tolerance:g} m")
        lp = v.local_position()
    emit(args, {"local_position": as_dict(lp)},
         "on its way" if args.no_wait or lp is None else f"at N {lp.x_m:.2f} E {lp.y_m:.2f} D {lp.z_m:.2f} m")
    return EXIT_OK


def _near_global(v, lat: float, lon: float, alt: float, tolerance_m: float) -> bool:
    gp = v.global_position()
    if gp is None:
        return False
    north = math.radians(gp.lat_deg - lat) * 6_371_000.0
    east = math.radians(gp.lon_deg - lon) * 6_371_000.0 * math.cos(math.radians(lat))
    return math.sqrt(north**2 + east**2 + (gp.alt_amsl_m - alt) ** 2) <= tolerance_m


# --- the paper's modes ----------------------------------------------------------------------------------

def cmd_rates(args) -> int:
    with open_vehicle(args) as v:
        att = v.fly_rates(args.roll, args.pitch, args.yaw, args.thrust, args.duration, then=args.then)
    emit(args, {"attitude": as_dict(att)}, _attitude_text("rates flown; at the end", att))
    return EXIT_OK


def cmd_angles(args) -> int:
    with open_vehicle(args) as v:
        att = v.fly_angles(args.roll, args.pitch, args.yaw, args.thrust, args.duration, then=args.then)
    emit(args, {"attitude": as_dict(att)}, _attitude_text("angles flown; at the end", att))
    return EXIT_OK


def _attitude_text(prefix: str, att) -> str:
    if att is None:
        return prefix
    r, p, y = att.degrees()
    return f"{prefix}: roll {r:.1f} pitch {p:.1f} yaw {y:.1f} deg"


def cmd_hold(args) -> int:
    with open_vehicle(args) as v:
        lp = v.hold_position(args.north, args.east, args.down, NAN if args.yaw is None else args.yaw,
                             args.duration, args.tolerance, args.wait, then=args.then)
    emit(args, {"local_position": as_dict(lp)},
         None if lp is None else f"held at N {lp.x_m:.2f} E {lp.y_m:.2f} D {lp.z_m:.2f} m")
    return EXIT_OK


# --- missions ---------------------------------------------------------------------------------------------

def _read_plan(path: str) -> mission_files.MissionPlan:
    plan = mission_files.read(path)
    for note in plan.ignored:
        print(f"mavgcs: note: {path}: {note}", file=sys.stderr)
    return plan


def _upload(args, v, plan: mission_files.MissionPlan) -> mission_files.MissionPlan:
    """Upload (local points moved to global coordinates first with --global); returns what was uploaded."""
    if getattr(args, "global_frame", False):
        plan = plan._replace(items=v.globalize(plan.items))
    try:
        with progress(args, "upload") as bar:
            v.upload_mission(plan.items, bar.update)
    except MissionRefused as e:
        if e.item_seq is not None and plan.line_of(e.item_seq):
            e.args = (f"{plan.path}:{plan.line_of(e.item_seq)}: the vehicle refused item {e.item_seq}: "
                      f"{e.result}" + (f" ({e.reason})" if e.reason else ""),)
        raise
    return plan


def cmd_mission_upload(args) -> int:
    plan = _read_plan(args.file)  # a bad file stops here: nothing is sent
    with open_vehicle(args) as v:
        _upload(args, v, plan)
    emit(args, {"file": args.file, "count": len(plan.items)}, f"{len(plan.items)} items uploaded from {args.file}")
    return EXIT_OK


def cmd_mission_download(args) -> int:
    kind = mission_files.format_of(args.file)
    with open_vehicle(args) as v:
        with progress(args, "download") as bar:
            items = v.download_mission(bar.update)
        home = None
        if kind in ("wpl", "plan"):
            try:
                h = v.home()
                home = (h.lat_deg, h.lon_deg, h.alt_amsl_m)
            except GcsError:
                home = None  # the file gets a zero home, as QGC writes one it does not know
    mission_files.write(args.file, items, home)
    emit(args, {"file": args.file, "count": len(items)}, f"{len(items)} items saved to {args.file}")
    return EXIT_OK


def cmd_mission_clear(args) -> int:
    with open_vehicle(args) as v:
        v.clear_mission()
    emit(args, {"cleared": True}, "mission cleared")
    return EXIT_OK


def cmd_mission_start(args) -> int:
    with open_vehicle(args) as v:
        v.start_mission(args.from_seq)
    emit(args, {"started": True, "from": args.from_seq}, f"mission started from item {args.from_seq}")
    return EXIT_OK


def _fly(args, v, plan: mission_files.MissionPlan, label: str) -> int:
    total = len(plan.items)
    bar = progress(args, label)
    seen: list[int] = []

    def on_event(event) -> None:
        if event.kind == "reached" and event.seq not in seen:
            seen.append(event.seq)
        bar.update(len(seen), total, f"item {event.seq} {event.kind}")

    start = time.monotonic()
    with bar:
        reached = v.fly_mission(plan.items, land=args.land, on_event=on_event, timeout_s=args.wait)
    lp = v.local_position()
    emit(args, {"file": plan.path, "count": total, "reached": reached, "wall_s": round(time.monotonic() - start, 2),
                "local_position": as_dict(lp), "landed": v.status().landed},
         f"{plan.path}: {len(reached)} of {total} items reached" + (", landed" if v.status().landed else ""))
    return EXIT_OK


def _hold_if_in_mission(v) -> None:
    """A vehicle flying a mission may begin a new one as soon as it is uploaded: stop it first, so the flight
    starts where we start it."""
    if v.status().mode == "Mission":
        v.set_mode("Hold")


def cmd_mission_fly(args) -> int:
    plan = _read_plan(args.file)
    with open_vehicle(args) as v:
        _hold_if_in_mission(v)
        return _fly(args, v, _upload(args, v, plan), "mission")


def cmd_trajectory(args) -> int:
    if mission_files.format_of(args.file) != "points":
        raise UsageError(f"{args.file}: a trajectory is a points file (.csv, .yaml); "
                         "fly a .plan or .waypoints with 'mission fly'")
    plan = _read_plan(args.file)
    with open_vehicle(args) as v:
        _hold_if_in_mission(v)
        return _fly(args, v, _upload(args, v, plan), "trajectory")


# --- the parser -------------------------------------------------------------------------------------------

class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (and --help for the rest), exit code 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mavgcs", description="A MAVLink ground station for PX4-identity "
                                     "vehicles.", epilog="Exit codes: 0 ok, 1 refused by the vehicle, "
                                     "2 usage or file error, 3 timeout or no vehicle.")
    add_global_options(parser, suppress=False)
    common = _Parser(add_help=False)
    add_global_options(common, suppress=True)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, handler, help_text: str, parent=sub) -> argparse.ArgumentParser:
        p = parent.add_parser(name, help=help_text, description=help_text, parents=[common])
        p.set_defaults(func=handler)
        return p

    def wait_options(p, default_s: float, what: str) -> None:
        p.add_argument("--no-wait", action="store_true", help=f"return once the vehicle accepts; do not wait {what}")
        p.add_argument("--wait", type=positive_number, default=default_s, metavar="S",
                       help=f"longest wait {what} (default {default_s:g} s)")

    add("status", cmd_status, "mode, arming, landed state, position, battery")
    p = add("telemetry", cmd_telemetry, "print telemetry snapshots (attitude, position, battery)")
    p.add_argument("--count", type=_count, default=1, metavar="N", help="how many (default 1)")
    p.add_argument("--interval", type=positive_number, default=1.0, metavar="S", help="seconds between (default 1)")

    params = sub.add_parser("params", help="list, get, set, save, load parameters")
    psub = params.add_subparsers(dest="params_command", required=True, metavar="ACTION")
    p = add("list", cmd_params_list, "every parameter and its value", psub)
    p.add_argument("--filter", metavar="TEXT", help="only names containing TEXT")
    p = add("get", cmd_params_get, "one parameter's value", psub)
    p.add_argument("name")
    p = add("set", cmd_params_set, "set a parameter (confirmed by the vehicle)", psub)
    p.add_argument("name")
    p.add_argument("value", type=number)
    p = add("save", cmd_params_save, "save every parameter to a QGroundControl .params file", psub)
    p.add_argument("file")
    p = add("load", cmd_params_load, "set the parameters of a .params file (only those that differ)", psub)
    p.add_argument("file")
    p.add_argument("--skip-unknown", action="store_true", help="skip names the vehicle does not have")

    p = add("calibrate", cmd_calibrate, "a ground calibration as QGroundControl's sensor page runs it on a PX4: "
                                        "gyro, accel (six sides), level (horizon), mag (six sides, each turned "
                                        "round), baro (to the GNSS altitude); prints PX4's [cal] lines")
    p.add_argument("sensor", choices=("gyro", "accel", "level", "mag", "baro"))
    p.add_argument("--turn", action="store_true",
                   help="simulated vehicle: turn it onto each side the vehicle asks for (MAV_CMD_USER_1)")
    p.add_argument("--wait", type=positive_number, default=180.0, metavar="S",
                   help="longest calibration (default 180 s)")

    p = add("mode", cmd_mode, "switch flight mode by name (Hold, Position, Mission, Return, ...); "
                              "without a name, print the current one")
    p.add_argument("name", nargs="?")
    p = add("arm", cmd_arm, "arm (retries while the vehicle says it is not ready yet)")
    p.add_argument("--force", action="store_true", help="skip the vehicle's pre-arm checks (PX4's 21196)")
    p = add("disarm", cmd_disarm, "disarm")
    p.add_argument("--force", action="store_true", help="disarm even in the air")
    p = add("takeoff", cmd_takeoff, "arm if needed and take off; waits until it holds at the height")
    p.add_argument("height", nargs="?", type=positive_number, metavar="H",
                   help="metres above home (default: the vehicle's MIS_TAKEOFF_ALT)")
    wait_options(p, 60.0, "for the height")
    p = add("land", cmd_land, "land where it is")
    wait_options(p, 60.0, "for touchdown")
    p = add("rtl", cmd_rtl, "return to launch and land")
    wait_options(p, 120.0, "for the landing")
    p = add("goto", cmd_goto, "fly to a point and hold: N E D local metres (z down: 2.5 m up is -2.5), "
                              "or --lat --lon with --alt/--height")
    for name in ("north", "east", "down"):
        p.add_argument(name, nargs="?", type=number)
    p.add_argument("--lat", type=number)
    p.add_argument("--lon", type=number)
    p.add_argument("--alt", type=number, help="altitude AMSL, m")
    p.add_argument("--height", type=number, help="height above home, m")
    p.add_argument("--yaw", type=number, metavar="DEG", help="heading, degrees from north (default: keep)")
    p.add_argument("--tolerance", type=positive_number, default=0.3, metavar="M", help="arrived within (default 0.3 m)")
    wait_options(p, 60.0, "for arrival")

    for name, handler, unit, what in (("rates", cmd_rates, "deg/s", "body rates"),
                                      ("angles", cmd_angles, "deg", "roll, pitch and heading")):
        p = add(name, handler, f"the paper's {'rate' if name == 'rates' else 'angle'} mode: {what} "
                               f"({unit}) and thrust via SET_ATTITUDE_TARGET in offboard")
        for axis in ("roll", "pitch", "yaw"):
            p.add_argument(axis, type=number, metavar=axis.upper())
        p.add_argument("thrust", type=_thrust, metavar="THRUST",
                       help="collective thrust 0..1, or 'hold' for the vehicle's altitude hold")
        p.add_argument("--for", dest="duration", type=_non_negative, required=True, metavar="S",
                       help="seconds of the vehicle's time")
        p.add_argument("--then", default="Hold", metavar="MODE", help="mode afterwards (default Hold)")
    p = add("hold", cmd_hold, "the paper's position hold: stream a local NED point in offboard until there")
    for name in ("north", "east", "down"):
        p.add_argument(name, type=number)
    p.add_argument("--yaw", type=number, metavar="DEG", help="heading, degrees from north (default: keep)")
    p.add_argument("--for", dest="duration", type=_non_negative, default=0.0, metavar="S",
                   help="seconds to stay once there (vehicle time; default 0)")
    p.add_argument("--tolerance", type=positive_number, default=0.3, metavar="M", help="there within (default 0.3 m)")
    p.add_argument("--wait", type=positive_number, default=60.0, metavar="S", help="longest wait (default 60 s)")
    p.add_argument("--then", default="Hold", metavar="MODE", help="mode afterwards (default Hold)")
    p = add("trajectory", cmd_trajectory, "the paper's trajectory mode: fly a points file (.csv, .yaml) "
                                          "as a mission (the vehicle's own trajectory follower)")
    p.add_argument("file")
    p.add_argument("--land", action="store_true", help="land after the last point")
    p.add_argument("--global", dest="global_frame", action="store_true",
                   help="send the points as latitude/longitude/height above home (PX4 flies no local frames)")
    p.add_argument("--wait", type=positive_number, default=300.0, metavar="S", help="longest flight (default 300 s)")

    mission = sub.add_parser("mission", help="upload, download, clear, start, fly missions from files")
    msub = mission.add_subparsers(dest="mission_command", required=True, metavar="ACTION")
    kinds = "QGC WPL (.waypoints, .txt), QGroundControl .plan, or local points (.csv, .yaml)"
    def global_option(p) -> None:
        p.add_argument("--global", dest="global_frame", action="store_true",
                       help="send local points as latitude/longitude/height above home (PX4 flies no local frames)")

    p = add("upload", cmd_mission_upload, f"upload a mission file: {kinds}", msub)
    p.add_argument("file")
    global_option(p)
    p = add("download", cmd_mission_download, f"save the vehicle's mission: {kinds}, by extension", msub)
    p.add_argument("file")
    add("clear", cmd_mission_clear, "clear the vehicle's mission", msub)
    p = add("start", cmd_mission_start, "start the uploaded mission (the vehicle arms for it)", msub)
    p.add_argument("--from", dest="from_seq", type=int, default=0, metavar="SEQ", help="first item (default 0)")
    p = add("fly", cmd_mission_fly, "upload, take off if on the ground, start, and follow until the last item",
            msub)
    p.add_argument("file")
    global_option(p)
    p.add_argument("--land", action="store_true", help="land after the last item")
    p.add_argument("--wait", type=positive_number, default=300.0, metavar="S", help="longest flight (default 300 s)")

    log_commands.register(sub)
    attitude_view.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except GcsError as e:
        return _fail(args, str(e), e.exit_code)
    except OSError as e:  # writing a file we were asked to write
        return _fail(args, f"{getattr(e, 'filename', '') or ''}: {e.strerror or e}".lstrip(": "), EXIT_USAGE)
    except KeyboardInterrupt:
        return _fail(args, "interrupted", 130)


def _fail(args, message: str, code: int) -> int:
    print(f"mavgcs: {message}", file=sys.stderr, flush=True)
    if getattr(args, "json", False):
        print(json.dumps({"ok": False, "error": message, "exit_code": code}), flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
