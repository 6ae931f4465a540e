"""``mavgcs logs list``, ``mavgcs logs download ID|latest [-o FILE]``, ``mavgcs plot LOG [-o DIR]``.

``register(subparsers)`` adds them to the ``mavgcs`` parser; each handler returns the exit code: 0 done,
1 refused or failed (no such log on the vehicle), 2 usage or file error, 3 timeout or no vehicle. The
global options (``--url``, ``--timeout``, ``--json``) are accepted before or after the command.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from mavlink_gcs.cli_options import add_global_options
from mavlink_gcs.errors import GcsError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_TIMEOUT = 0, 1, 2, 3


def register(subparsers) -> None:
    logs = subparsers.add_parser("logs", help="flight logs on the vehicle: list, download",
                                 description="Flight logs on the vehicle, over MAVLink's log protocol.")
    logs_sub = logs.add_subparsers(dest="logs_command", required=True, metavar="ACTION")
    p = logs_sub.add_parser("list", help="the vehicle's logs: id, start (UTC), size",
                            description="List the vehicle's flight logs: id, start time (UTC) and size.")
    add_global_options(p, suppress=True)
    p.set_defaults(func=cmd_logs_list)
    p = logs_sub.add_parser("download", help="download a log (an id from `logs list`, or 'latest')",
                            description="Download one flight log over MAVLink (LOG_REQUEST_DATA).")
    p.add_argument("log", type=_log_id, metavar="ID|latest", help="the log's id (see `logs list`), or 'latest'")
    p.add_argument("-o", "--output", type=Path, metavar="FILE",
                   help="where to write it (default: log_<id>_<UTC start>.ulg here, as QGroundControl names it)")
    add_global_options(p, suppress=True)
    p.set_defaults(func=cmd_logs_download)
    p = subparsers.add_parser("plot", help="plot a flight log (ULog) as PNG figures",
                              description="Plot a ULog flight log: attitude, rates, position and XY track, "
                                          "altitude, motors, loop timing, and a one-page summary (PNG).")
    p.add_argument("log", type=Path, metavar="LOG", help="a .ulg file (from `mavgcs logs download`)")
    p.add_argument("-o", "--out-dir", type=Path, metavar="DIR", help="where the PNGs go (default: LOG's name "
                                                                     "without .ulg, plus _plots)")
    p.add_argument("--mission", type=Path, metavar="FILE",
                   help="draw these points (north east [down] per line, or YAML) instead of the log's mission")
    add_global_options(p, suppress=True)
    p.set_defaults(func=cmd_plot)


def _log_id(text: str) -> int | str:
    if text == "latest":
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a log id (0, 1, ...) or 'latest', got {text!r}") from None
    if not 0 <= value <= 0xFFFF:
        raise argparse.ArgumentTypeError(f"a log id is 0..65535, got {value}")
    return value


# --- output -------------------------------------------------------------------------------------------


def _as_json(args) -> bool:
    return bool(getattr(args, "json", False))


def _emit(args, result: dict, text: str) -> None:
    print(json.dumps({"ok": True, **result}) if _as_json(args) else text, flush=True)


def _fail(args, message: str, code: int) -> int:
    print(f"mavgcs: {message}", file=sys.stderr, flush=True)
    if _as_json(args):
        print(json.dumps({"ok": False, "error": message, "exit_code": code}), flush=True)
    return code


def _utc(time_utc: int) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(time_utc)) if time_utc > 0 else "unknown"


def _default_name(log_id: int, time_utc: int) -> str:
    """QGroundControl's name for a downloaded PX4 log: log_<id>_<Y-M-D-hh-mm-ss>.ulg."""
    t = time.gmtime(time_utc)
    when = f"{t.tm_year}-{t.tm_mon}-{t.tm_mday}-{t.tm_hour:02d}-{t.tm_min:02d}-{t.tm_sec:02d}"
    return f"log_{log_id}_{when if time_utc > 0 else 'UnknownDate'}.ulg"


def _connect(args):
    from mavlink_gcs.vehicle import DEFAULT_TIMEOUT_S, DEFAULT_URL, connect

    return connect(getattr(args, "url", None) or DEFAULT_URL, getattr(args, "timeout", None) or DEFAULT_TIMEOUT_S)


# --- handlers -----------------------------------------------------------------------------------------


def cmd_logs_list(args) -> int:
    from mavlink_gcs import logs

    try:
        with _connect(args) as vehicle:
            entries = logs.list_logs(vehicle, vehicle.timeout_s)
    except GcsError as e:
        return _fail(args, f"logs list: {e}", e.exit_code)
    rows = [{"id": e.id, "time_utc": e.time_utc, "start": _utc(e.time_utc), "size": e.size} for e in entries]
    text = "\n".join([f"{'id':>4}  {'start (UTC)':19}  {'bytes':>10}"]
                     + [f"{r['id']:>4}  {r['start']:19}  {r['size']:>10}" for r in rows]) if rows else "no logs"
    _emit(args, {"logs": rows}, text)
    return EXIT_OK


def cmd_logs_download(args) -> int:
    from mavlink_gcs import logs
    from mavlink_gcs.progress import Progress

    path = args.output
    try:
        with _connect(args) as vehicle:
            entries = logs.list_logs(vehicle, vehicle.timeout_s)
            if not entries:
                return _fail(args, "logs download: the vehicle has no logs", EXIT_FAILED)
            log_id = entries[-1].id if args.log == "latest" else args.log
            if log_id >= len(entries):
                return _fail(args, f"logs download: no log {log_id} on the vehicle (ids 0..{len(entries) - 1})",
                             EXIT_FAILED)
            entry = entries[log_id]
            path = args.output or Path(_default_name(entry.id, entry.time_utc))
            if path.is_dir():
                path = path / _default_name(entry.id, entry.time_utc)
            with Progress(f"log {log_id}", enabled=False if _as_json(args) else None) as bar:
                result = logs.download(vehicle, log_id, path, entry.size, vehicle.timeout_s, progress=bar.update)
    except GcsError as e:
        return _fail(args, f"logs download: {e}", e.exit_code)
    except OSError as e:
        return _fail(args, f"logs download: {e.filename or path or 'link'}: {e.strerror or e}", EXIT_USAGE)
    _emit(args, {"id": result.log_id, "path": str(result.path), "size": result.size,
                 "seconds": round(result.seconds, 3), "rate_bytes_s": round(result.rate_bytes_s),
                 "requests": result.requests},
          f"{result.path}  ({result.size} bytes in {result.seconds:.1f} s, {result.rate_bytes_s / 1000:.0f} kB/s)")
    return EXIT_OK


def cmd_plot(args) -> int:
    from mavlink_gcs.plot import PlotError, load_points, plot_log
    from mavlink_gcs.ulog import ULogError

    log: Path = args.log
    out_dir = args.out_dir or log.with_name(log.stem + "_plots")
    try:
        mission = load_points(args.mission) if args.mission is not None else None
        result = plot_log(log, out_dir, mission)
    except (ULogError, PlotError) as e:
        return _fail(args, f"plot: {e}", EXIT_USAGE)
    except OSError as e:
        return _fail(args, f"plot: {e.filename or out_dir}: {e.strerror or e}", EXIT_USAGE)
    files = {name: str(path) for name, path in result.files.items()}
    summary = {k: (list(v) if isinstance(v, tuple) else v) for k, v in result.summary.items()}
    _emit(args, {"files": files, "summary": _finite(summary)}, "\n".join(files.values()))
    return EXIT_OK


def _finite(value):
    """NaN and inf -> None: JSON has neither."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value
