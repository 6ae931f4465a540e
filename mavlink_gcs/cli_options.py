"""What ``cli`` and the command modules it registers (``log_commands``, ``attitude_view``) share: the global
options (``--url``, ``--timeout``, ``--sysid``, ``--json``) and the argparse number types.

It imports neither ``cli`` nor a command module, so each of them imports it at the top and the package's
imports have no cycle.
"""

from __future__ import annotations

import argparse
import math

from mavlink_gcs.vehicle import DEFAULT_TIMEOUT_S, DEFAULT_URL


def number(text: str) -> float:
    """argparse type: a finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def positive_number(text: str) -> float:
    """argparse type: a finite float > 0."""
    value = number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def system_id(text: str) -> int:
    """argparse type: a MAVLink system id of a vehicle, 1..255."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"a system id is a whole number 1..255, got {text!r}")
    return value


def add_global_options(parser: argparse.ArgumentParser, suppress: bool) -> None:
    """The global options, on the main parser (with defaults) and on each command (without, so that a
    value given before the command is not overwritten)."""
    default = (lambda value: argparse.SUPPRESS) if suppress else (lambda value: value)
    parser.add_argument("--url", default=default(DEFAULT_URL),
                        help=f"MAVLink link, pymavlink syntax (default {DEFAULT_URL}, where PX4 SITL and "
                             "`autopilot sil` send)")
    parser.add_argument("--timeout", type=positive_number, default=default(DEFAULT_TIMEOUT_S), metavar="S",
                        help=f"seconds to wait for the vehicle and for each answer (default {DEFAULT_TIMEOUT_S:g})")
    parser.add_argument("--sysid", type=system_id, default=default(None), metavar="N",
                        help="the vehicle with this MAVLink system id (default: the first vehicle heard); "
                             "`autopilot sil --instance N` and `autopilot swarm` vehicle N are system N+1")
    parser.add_argument("--json", action="store_true", default=default(False),
                        help="print results as JSON on stdout (one object per result)")
