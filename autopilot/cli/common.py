"""What the ``autopilot`` commands share: option types, the ground-station options, SIGTERM, parameters."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from pathlib import Path

from autopilot.core.params import Params


def default_state_dir(vehicle: str) -> Path:
    """Where a vehicle keeps its parameters, mission, logs and keys unless told (``--state-dir``): one directory
    per vehicle, ``$XDG_STATE_HOME/pyquad/<vehicle>`` (``~/.local/state/pyquad/<vehicle>``), whatever directory
    it is started from. ``vehicle``: ``sil``, ``hil`` or ``hardware``."""
    base = os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state"
    return Path(base) / "pyquad" / vehicle


EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def speed_arg(text: str) -> float:
    if text == "max":
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"speed must be a number or 'max', got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"speed must be positive, got {text!r}")
    return value


def vector3_arg(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected three numbers N,E,D in m/s, got {text!r}")
    return values  # type: ignore[return-value]


def mavlink_url(text: str) -> str:
    from autopilot.mavlink.transport import check_url

    try:
        return check_url(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def add_gcs_options(p: argparse.ArgumentParser, vehicle: str) -> None:
    """The ground-station link and state options, as ``autopilot sil`` has them."""
    p.add_argument("--state-dir", type=Path, default=default_state_dir(vehicle),
                   help=f"parameters, mission, flight logs (default {default_state_dir(vehicle)})")
    p.add_argument("--quiet", action="store_true", help="print only errors")
    links = p.add_mutually_exclusive_group()
    links.add_argument("--mavlink", action="append", type=mavlink_url, metavar="URL",
                       help="a ground-station MAVLink link (pymavlink URL), repeatable; default udpout:127.0.0.1:14550 "
                            "and :14540 as PX4 SITL (a --scenario run opens none unless given)")
    links.add_argument("--no-mavlink", action="store_true", help="open no ground-station links")
    p.add_argument("--signing-setup-link", type=mavlink_url, metavar="URL",
                   help="the MAVLink link that takes a signing key (SETUP_SIGNING), one of the links (default: the "
                        "first); a link given as URL?signing=off stays unsigned")
    parse = p.parse_known_args

    def parse_and_check(args=None, namespace=None):  # a setup link that is no link is a usage error, at once
        ns, rest = parse(args, namespace)
        try:
            ground_station_urls(ns, headless=getattr(ns, "scenario", None) is not None)
        except ValueError as e:
            p.error(str(e))
        return ns, rest

    p.parse_known_args = parse_and_check  # type: ignore[method-assign]


def ground_station_urls(args, headless: bool) -> tuple[str, ...]:
    """The MAVLink links asked for; by default PX4 SITL's two, unless flying a scenario (headless); the one
    ``--signing-setup-link`` names is marked ``?signing=setup`` (ValueError if it is none of them)."""
    from autopilot.mavlink.transport import DEFAULT_URLS, mark_signing_setup

    urls = () if args.no_mavlink else tuple(args.mavlink or (() if headless else DEFAULT_URLS))
    setup = getattr(args, "signing_setup_link", None)
    return mark_signing_setup(urls, setup) if setup is not None else urls


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM (kill, a systemd stop) ends a run as Ctrl-C does, so the finally blocks run: motors stopped,
    truth file and link report written."""
    import signal
    import threading

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def load_params(state_dir: Path, stderr: bool = True) -> Params:
    """The vehicle's parameters from ``<state_dir>/params.params``. What a bad file had wrong stays at the default;
    each such line goes to stderr if ``stderr`` (the running commands also announce them: console, STATUSTEXT)."""
    params = Params(state_dir / "params.params")
    if stderr:
        for warning in params.warnings:
            print(f"autopilot: {warning}", file=sys.stderr)
    return params


def add_plugin_options(p: argparse.ArgumentParser) -> None:
    """``--plugin SLOT=NAME`` (repeatable) and ``--plugins FILE.toml``: the algorithms the vehicle flies
    (``autopilot.runtime.plugins``)."""
    from autopilot.core.slots import SLOTS

    p.add_argument("--plugin", action="append", metavar="SLOT=NAME",
                   help=f"fly plug-in NAME in SLOT ({', '.join(SLOTS)}), repeatable; e.g. attitude_estimator=mahony")
    p.add_argument("--plugins", type=Path, action="append", metavar="FILE",
                   help="a TOML file whose [plugins] table names slot = \"name\" (a --plugin wins over it)")


def plugin_selection(args) -> dict[str, str]:
    """The slots and names asked for, each loaded once to check it (PluginError, one line, if one cannot fly)."""
    from autopilot.runtime.plugins import resolve, selection_from_args

    selection = selection_from_args(getattr(args, "plugin", None), getattr(args, "plugins", None))
    resolve(selection)
    return selection
