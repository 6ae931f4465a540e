"""``autopilot params``: print the parameter table."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from autopilot.cli.common import EXIT_OK, default_state_dir, load_params

if TYPE_CHECKING:
    import argparse


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    params = sub.add_parser("params", help="print the parameter table")
    params.add_argument("--state-dir", type=Path, default=default_state_dir("sil"),
                        help=f"the vehicle's state directory (default the simulated one's, {default_state_dir('sil')})")
    params.set_defaults(func=cmd_params)


def cmd_params(args: argparse.Namespace) -> int:
    p = load_params(args.state_dir)
    for spec in p.table:
        print(f"{spec.name:16} {p[spec.name]!s:>10} {spec.unit:10} [{spec.min:g}..{spec.max:g}]  {spec.doc}")
    return EXIT_OK
