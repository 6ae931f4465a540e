"""Plug-ins side by side: the same experiments on the same seeds, one slot varied.

``python -m tools.experiments --out DIR --attitude-estimator madgwick,mahony,vqf [--seeds 0,1,2]`` (or
``--attitude-controller euler,quat``, or ``--plugin-slot SLOT --plugins-compared A,B`` for any slot) flies each
named plug-in through the paper's experiments (``--experiments``, default the roll-angle step and the square)
on every seed, and writes ``comparison.md`` / ``comparison.json``: per experiment and plug-in, the steady-state
error (the paper's figure) as mean / worst over the seeds and per seed, and, where the flight records both, the
estimate's error against the truth (RMS over the hold: what separates attitude estimators).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from autopilot.sim.sensors import DEFAULT_GRADE
from tools.experiments import paper

DEFAULT_EXPERIMENTS = ("roll_angle_step", "square_trajectory")


def estimate_error(flight: paper.Flight) -> float:
    """RMS of estimate - truth over the hold (deg for the steps, m of horizontal distance for the position
    flights); NaN when the flight does not record an estimate."""
    s, t = flight.series, flight.t
    t0, t1 = flight.hold
    w = (t >= t0) & (t <= t1)
    if not w.any():
        return math.nan
    if "estimate" in s and "truth" in s:
        d = (s["estimate"] - s["truth"])[w]
    elif "x_estimate" in s:
        d = np.hypot(s["x_estimate"] - s["x_truth"], s["y_estimate"] - s["y_truth"])[w]
    else:
        return math.nan
    return float(np.sqrt(np.mean(d * d)))


def compare(out: Path, slot: str, names: Sequence[str], seeds: Sequence[int],
            experiments: Sequence[str] = DEFAULT_EXPERIMENTS, profile: str = "mocap", sensors: str = DEFAULT_GRADE,
            say: Callable[[str], None] = print) -> list[dict]:
    """Fly every (experiment, plug-in, seed); write the tables into ``out``; return the rows."""
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in experiments:
        unit = paper.TARGETS[name][0]
        for plugin in names:
            errors, est, per_seed = [], [], {}
            for seed in seeds:
                start = time.perf_counter()
                flight = paper.EXPERIMENTS[name](seed=seed, profile=profile, sensors=sensors,
                                                 setup=paper.Setup(plugins={slot: plugin}))
                e = float(flight.figures["steady_state_error"])
                ee = estimate_error(flight)
                errors.append(e)
                est.append(ee)
                per_seed[seed] = e
                say(f"{name:18} {slot}={plugin:10} seed {seed}: error {e:.3f} {unit}, estimate error {ee:.3f}"
                    f"  ({time.perf_counter() - start:.1f} s)")
            rows.append({"experiment": name, "slot": slot, "plugin": plugin, "unit": unit, "profile": profile,
                         "sensors": sensors, "seeds": list(seeds), "mean_error": float(np.mean(errors)),
                         "worst_error": float(np.max(errors)), "per_seed": per_seed,
                         "mean_estimate_error": float(np.mean(est)) if est else math.nan})
    (out / "comparison.json").write_text(json.dumps(rows, indent=2, default=str) + "\n")
    md = out / "comparison.md"
    md.write_text(markdown(rows) + "\n")
    say(f"wrote {md}")
    return rows


def markdown(rows: list[dict]) -> str:
    if not rows:
        return ""
    r0 = rows[0]
    lines = [f"# {r0['slot']} compared ({r0['profile']}, {r0['sensors']} sensors, seeds "
             f"{', '.join(map(str, r0['seeds']))})", "",
             "Steady-state error: the paper's figure for the experiment (truth against setpoint over the hold; "
             "the square: its largest cross-track error). Estimate error: RMS of estimate - truth over the hold.",
             "", "| experiment | plug-in | mean error | worst error | per seed | estimate error (RMS) | unit |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        seeds = ", ".join(f"{v:.3f}" for v in r["per_seed"].values())
        lines.append(f"| {r['experiment']} | {r['plugin']} | {r['mean_error']:.3f} | {r['worst_error']:.3f} | "
                     f"{seeds} | {r['mean_estimate_error']:.3f} | {r['unit']} |")
    return "\n".join(lines)
