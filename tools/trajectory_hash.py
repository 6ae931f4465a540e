"""``python -m tools.trajectory_hash [--seed N] [--profile mocap|gps] [--scenario FILE] [--physics-hz HZ]``: a
lockstep SIL flight's fingerprint, the simulator's truth hashed tick by tick (every field of every VehicleTruth).

A refactor or a speed-up that must not change the flight (a moved module, a compiled hot loop) prints the same
line before and after; any change to the physics, the sensors or the flight stack changes the hash.
"""

from __future__ import annotations

import argparse
import hashlib
import struct
from pathlib import Path

from autopilot.core.topics import T_TRUTH
from autopilot.runtime import scenario
from autopilot.runtime.sil import Sil

SQUARE = Path(__file__).resolve().parent / "scenarios" / "square.txt"


def fingerprint(seed: int, profile: str, scenario_file: Path,
                physics_hz: int = 1000) -> tuple[int, str, tuple[float, float, float]]:
    """(ticks, sha256 hex of the truth stream, final N/E/D in metres)."""
    digest = hashlib.sha256()
    ticks = 0

    def record(truth) -> None:
        nonlocal ticks
        digest.update(struct.pack("<20d?", *truth))
        ticks += 1

    sil = Sil(seed=seed, position_profile=profile, physics_hz=physics_hz)
    sil.bus.subscribe(T_TRUTH, record)
    scenario.run(sil, scenario.load(scenario_file), str(scenario_file), log=lambda line: None)
    t = sil.truth
    return ticks, digest.hexdigest(), (t.x_m, t.y_m, t.z_m)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.trajectory_hash", description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", choices=("mocap", "gps"), default="mocap")
    parser.add_argument("--scenario", type=Path, default=SQUARE)
    parser.add_argument("--physics-hz", type=int, default=1000, help="JSBSim's rate (default 1000)")
    args = parser.parse_args(argv)
    ticks, digest, (x, y, z) = fingerprint(args.seed, args.profile, args.scenario, args.physics_hz)
    print(f"seed {args.seed} {args.profile} {args.scenario.name}: {ticks} ticks, sha256 {digest[:16]}, "
          f"end N {x:.6f} E {y:.6f} D {z:.6f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
