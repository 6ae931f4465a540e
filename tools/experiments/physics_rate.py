"""What the simulated physics rate changes: the paper's roll-angle step and square flown at each JSBSim rate.

``python -m tools.experiments.physics_rate [--rates 1000,500] [--seeds 0,1,2] [--json FILE]`` flies, for every seed
and rate, the paper's roll-angle step (figure 7) and square (figure 9) on ``Sil(physics_hz=RATE)`` (motion capture,
the table's parameters, the paper's cruise speed) and a landing (``run_landing``: touchdown to disarm), and prints a
Markdown table: per rate the experiments' figures
(mean over the seeds, and the largest difference from the first rate's seed by seed), the flight's speed (simulated
s per process CPU s, the same run), and how far the truth flown departs from the first rate's (the largest
horizontal distance between the two trajectories, tick by tick). The flight stack runs at LOOP_HZ whatever the
rate: JSBSim steps RATE / LOOP_HZ times a tick (4 at 1000 Hz, 2 at 500 Hz).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from autopilot.core.messages import FlightMode
from autopilot.runtime.sil import Sil, profile_params
from tools.experiments import paper

FIGURES = {
    "roll_angle_step": ("overshoot_pct", "rise_time_s", "settling_time_s"),
    "square_trajectory": ("max_cross_track_m", "rms_cross_track_m", "final_hold_error_m", "mission_time_s"),
    "landing": ("land_to_landed_s", "land_to_disarmed_s", "ground_vz_rms_m_s"),
}


def run_landing(seed: int = 0, setup: paper.Setup | None = None) -> paper.Flight:
    """Take off to 2 m, hold 2 s, LAND: how long until the land detector says landed and the vehicle disarms
    (COM_DISARM_LAND), and how still the airframe sits on its legs (RMS of the truth's vertical speed over the
    second after the detector said landed: the legs' spring-damper contact at the physics step)."""
    sil = setup.sil if setup is not None and setup.sil is not None else Sil(seed=seed)
    c = sil.vehicle.commander
    if not sil.run_until(lambda: c.prearm_check().ok, 10.0):
        raise RuntimeError(f"not ready to arm: {c.prearm_check().reason}")
    if not (c.arm().ok and c.takeoff(2.0).ok):
        raise RuntimeError("take-off refused")
    if not sil.run_until(lambda: c.mode is c.modes[FlightMode.HOLD], 20.0):
        raise RuntimeError("the take-off did not finish")
    sil.run_for(2.0)
    c.set_mode(FlightMode.LAND)
    t0 = sil.now_s
    if not sil.run_until(lambda: c.landed, 60.0):
        raise RuntimeError("never landed")
    t_landed = sil.now_s
    vz = []
    for _ in range(sil.loop_hz):
        sil.step()
        vz.append(sil.truth.vz_m_s)
    if not sil.run_until(lambda: not c.armed, 60.0):
        raise RuntimeError("never disarmed")
    flight = paper.Flight("landing", np.array([t0, sil.now_s]), {})
    flight.figures.update({"land_to_landed_s": t_landed - t0, "land_to_disarmed_s": sil.now_s - t0,
                           "ground_vz_rms_m_s": float(np.sqrt(np.mean(np.square(vz))))})
    return flight


RUNS = {"roll_angle_step": paper.run_roll_angle_step, "square_trajectory": paper.run_square_trajectory,
        "landing": run_landing}


def fly(experiment: str, seed: int, rate_hz: int) -> tuple[paper.Flight, float]:
    """One experiment at one physics rate: the flight and its speed (simulated s / CPU s, construction included)."""
    t0 = time.process_time()
    sil = Sil(profile_params("mocap"), seed=seed, position_profile="mocap", physics_hz=rate_hz)
    flight = RUNS[experiment](seed=seed, setup=paper.Setup(sil=sil))
    return flight, sil.now_s / (time.process_time() - t0)


def _track(flight: paper.Flight) -> np.ndarray:
    s = flight.series
    return np.column_stack([s["x_truth"], s["y_truth"]])


def compare(rates: list[int], seeds: list[int]) -> dict:
    out: dict = {"rates_hz": rates, "seeds": seeds, "experiments": {}}
    for experiment, names in FIGURES.items():
        per_rate: dict[int, dict] = {}
        reference: dict[int, paper.Flight] = {}
        for rate in rates:
            figures: dict[str, list[float]] = {n: [] for n in names}
            diffs: dict[str, list[float]] = {n: [] for n in names}
            speeds, departs = [], []
            for seed in seeds:
                flight, speed = fly(experiment, seed, rate)
                speeds.append(speed)
                ref = reference.setdefault(seed, flight)
                for n in names:
                    figures[n].append(flight.figures[n])
                    diffs[n].append(abs(flight.figures[n] - ref.figures[n]))
                if experiment == "square_trajectory":
                    a, b = _track(flight), _track(ref)
                    k = min(len(a), len(b))
                    departs.append(float(np.max(np.hypot(*(a[:k] - b[:k]).T))))
            per_rate[rate] = {
                "figures_mean": {n: statistics.fmean(v) for n, v in figures.items()},
                "largest_difference_from_first_rate": {n: max(v) for n, v in diffs.items()},
                "speed_x_real_time": statistics.median(speeds),
                "truth_departs_from_first_rate_m": max(departs) if departs else math.nan,
            }
        out["experiments"][experiment] = per_rate
    return out


def markdown(result: dict) -> str:
    first = result["rates_hz"][0]
    lines = [f"Seeds {', '.join(map(str, result['seeds']))}; differences are from {first} Hz, seed by seed.", "",
             "| experiment | physics | speed (x real time) | figure: mean (largest difference) | truth departs |",
             "|---|--:|--:|---|--:|"]
    for experiment, per_rate in result["experiments"].items():
        for rate, r in per_rate.items():
            figs = "; ".join(f"{n} {r['figures_mean'][n]:.4g} ({r['largest_difference_from_first_rate'][n]:.3g})"
                             for n in r["figures_mean"])
            d = r["truth_departs_from_first_rate_m"]
            lines.append(f"| {experiment} | {rate} Hz | {r['speed_x_real_time']:.1f} | {figs} | "
                         f"{'' if math.isnan(d) else f'{d:.3f} m'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.experiments.physics_rate",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--rates", default="1000,500", help="physics rates, Hz, comma-separated (default 1000,500)")
    parser.add_argument("--seeds", default="0,1,2", help="seeds, comma-separated (default 0,1,2)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the result as JSON")
    args = parser.parse_args(argv)
    rates = [int(r) for r in args.rates.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    result = compare(rates, seeds)
    print(markdown(result))
    if args.json is not None:
        by_name = {e: {str(k): v for k, v in r.items()} for e, r in result["experiments"].items()}
        doc = {**result, "experiments": by_name}
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
