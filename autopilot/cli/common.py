"""What the ``autopilot`` commands share: option types, the ground-station options, SIGTERM, parameters."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from autopilot.core.params import Params

if TYPE_CHECKING:
    from types import FrameType


def default_state_dir(vehicle: str, instance: int = 0) -> Path:
    """Where a vehicle keeps its parameters, mission, logs and keys unless told (``--state-dir``): one directory
    per vehicle, ``$XDG_STATE_HOME/pyquad/<vehicle>`` (``~/.local/state/pyquad/<vehicle>``), whatever directory
    it is started from. ``vehicle``: ``sil``, ``hil`` or ``hardware``. Instance N > 0 (``--instance``, a swarm's
    vehicles) has its own, ``<vehicle>-N``: instance 0's is the one a single vehicle always had."""
    base = os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state"
    return Path(base) / "pyquad" / (vehicle if instance == 0 else f"{vehicle}-{instance}")


def instance_arg(text: str) -> int:
    from autopilot.mavlink.transport import MAX_INSTANCE

    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= MAX_INSTANCE:
        raise argparse.ArgumentTypeError(f"instance must be a whole number 0..{MAX_INSTANCE}, got {text!r}")
    return value


def set_unless_chosen(params: Params, name: str, value: float) -> None:
    """``name`` = ``value`` in memory (not written to the state file) unless that file chose a value: what follows
    from how a vehicle is started (its profile, its instance) gives way to what someone set."""
    path = params.path
    if path is not None and path.exists() and name in params._parse_file(path):
        return
    params.path = None
    try:
        params.set(name, value)
    finally:
        params.path = path


def apply_instance(params: Params, instance: int) -> None:
    """PX4 SITL's instance N is MAVLink system N+1 (its rcS sets MAV_SYS_ID from the instance); here it is the
    default, so a MAV_SYS_ID in the instance's own state file still wins."""
    set_unless_chosen(params, "MAV_SYS_ID", instance + 1)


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
    return values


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


def add_gcs_options(p: argparse.ArgumentParser, vehicle: str, instances: bool = False) -> None:
    """The ground-station link and state options, as ``autopilot sil`` has them; ``instances``: and ``--instance``
    (PX4 SITL's multi-vehicle numbering: system id, ports and state directory)."""
    if instances:
        p.add_argument("--instance", type=instance_arg, default=0, metavar="N",
                       help="PX4 SITL's instance N: MAVLink system N+1 (MAV_SYS_ID, unless the state file sets it), "
                            "links to 14550 and 14540+N (14549 from N=10 on, as PX4), payload link 14280+N, state "
                            f"directory {default_state_dir(vehicle, 1).parent}/{vehicle}-N (0: the default, {vehicle})")
    p.add_argument("--state-dir", type=Path, default=None,
                   help=f"parameters, mission, flight logs (default {default_state_dir(vehicle)}"
                        f"{', or ' + vehicle + '-N for --instance N' if instances else ''})")
    p.add_argument("--quiet", action="store_true", help="print only errors")
    links = p.add_mutually_exclusive_group()
    links.add_argument("--mavlink", action="append", type=mavlink_url, metavar="URL",
                       help="a ground-station MAVLink link (pymavlink URL), repeatable; default udpout:127.0.0.1:14550 "
                            "and :14540 (+N for --instance N) as PX4 SITL (a --scenario run opens none unless given)")
    links.add_argument("--no-mavlink", action="store_true", help="open no ground-station links")
    p.add_argument("--signing-setup-link", type=mavlink_url, metavar="URL",
                   help="the MAVLink link that takes a signing key (SETUP_SIGNING), one of the links (default: the "
                        "first); a link given as URL?signing=off stays unsigned")
    parse = p.parse_known_args

    # A setup link that is no link is a usage error, at once.
    def parse_and_check(args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
                        ) -> tuple[argparse.Namespace, list[str]]:
        ns, rest = parse(args, namespace)
        if ns.state_dir is None:
            ns.state_dir = default_state_dir(vehicle, getattr(ns, "instance", 0))
        try:
            ground_station_urls(ns, headless=getattr(ns, "scenario", None) is not None)
        except ValueError as e:
            p.error(str(e))
        return ns, rest

    p.parse_known_args = parse_and_check  # type: ignore[method-assign, assignment]  # (argparse's overloads)


def ground_station_urls(args: argparse.Namespace, headless: bool) -> tuple[str, ...]:
    """The MAVLink links asked for; by default PX4 SITL's two, unless flying a scenario (headless); the one
    ``--signing-setup-link`` names is marked ``?signing=setup`` (ValueError if it is none of them)."""
    from autopilot.mavlink.transport import instance_urls, mark_signing_setup

    defaults = instance_urls(getattr(args, "instance", 0))
    urls = () if args.no_mavlink else tuple(args.mavlink or (() if headless else defaults))
    setup = getattr(args, "signing_setup_link", None)
    return mark_signing_setup(urls, setup) if setup is not None else urls


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM (kill, a systemd stop) ends a run as Ctrl-C does, so the finally blocks run: motors stopped,
    truth file and link report written."""
    import signal
    import threading

    def interrupt(signum: int, frame: FrameType | None) -> NoReturn:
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


def plugin_selection(args: argparse.Namespace) -> dict[str, str]:
    """The slots and names asked for, each loaded once to check it (PluginError, one line, if one cannot fly)."""
    from autopilot.runtime.plugins import resolve, selection_from_args

    selection = selection_from_args(getattr(args, "plugin", None), getattr(args, "plugins", None))
    resolve(selection)
    return selection
