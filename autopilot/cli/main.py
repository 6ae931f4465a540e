"""``autopilot``: run the flight stack.

    autopilot sil [--speed 1|N|max] [--scenario FILE] [--seed N] [--profile mocap|gps] [--wind N,E,D]
                  [--instance N] [--mavlink URL ... | --no-mavlink]
    autopilot swarm COUNT [--speed 1|N|max] [--spacing-m D] [--profile mocap|gps] [--seed N]
                                            COUNT simulated vehicles on one clock, instance N = system N+1
    autopilot sim [--tcp [HOST:]PORT | --udp HOST:PORT] [--speed 1|N|max] [--seed N] [--profile mocap|gps]
                  [--wind N,E,D] [--timeout-s S] [--no-gps] [--no-mag] [--no-baro] [--truth-out FILE]
                                            the simulator on PX4's simulator MAVLink API (HIL)
    autopilot hil --sim tcp:HOST:PORT|udp:HOST:PORT [--scenario FILE] [--mavlink URL ... | --no-mavlink]
                                            the autopilot flying a simulator over that link
    autopilot run [--bus N] [--mavlink URL ... | --no-mavlink]
                                            fly the Pi's hardware (MPU-6050, PCA9685; autopilot/cli/run.py)
    autopilot params [--state-dir DIR]      print the parameter table
    autopilot campaign run SPEC --out DIR [--workers N] [--ray [ADDRESS]]
    autopilot campaign replay SPEC --run K [--out DIR]
                                            many SIL runs from a TOML spec, one row each (cli/campaign.py)

Every command is a module of ``autopilot.cli`` with ``register(subparsers)``, and a subparser whose
``func(args)`` returns the exit code; the options they share are in ``autopilot.cli.common``.

Errors end the program with one readable line and a non-zero exit code.
"""

from __future__ import annotations

import argparse
import sys

from autopilot.cli import campaign, hil, params, run, sil, swarm
from autopilot.cli.common import EXIT_FAILED
from autopilot.core.params import ParamError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="autopilot", description="A quadcopter autopilot in Python.")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in (sil, swarm, params, hil, run, campaign):
        command.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from autopilot.runtime.scenario import ScenarioError  # noqa: I001

    try:
        code: int = args.func(args)  # (argparse's Namespace is Any: each command returns its exit code)
        return code
    except (ScenarioError, ParamError, ValueError, OSError) as e:
        print(f"autopilot: {e}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
